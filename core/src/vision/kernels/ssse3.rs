//! SSSE3 kernels (NAO V4/V5 Atom, NAO V6): the response as in the paper — one `pmaddubsw` of the
//! unsigned CNS bytes with the signed normal bytes gives `n·cns + 128·(nx + ny)` for 8 shifts, a
//! subtraction removes the offset, `pmulhrsw` squares (rounded, 1.0 ≙ 2048), `paddw` accumulates.
//! The CNS image is the SSE2 kernel's, with the fixed-point quantisation's `pmulhrsw` native
//! instead of built from SSE2 multiplies (four instructions).
#![allow(unsafe_code)]

#[cfg(target_arch = "x86")]
use core::arch::x86::*;
#[cfg(target_arch = "x86_64")]
use core::arch::x86_64::*;

use super::{has_ssse3, scalar, sse2, HRow, PreparedPoint};

/// Vertical pass (see [`super::vpass`]; the dispatcher checked the bounds).
pub(super) fn vpass(rows: [&HRow; 3], n: usize, reg: f32, out: &mut [u8]) {
    if n < 8 || !has_ssse3() {
        return sse2::vpass(rows, n, reg, out);
    }
    // SAFETY: SSSE3 (so SSE2) is available (checked above); the dispatcher asserted `n ≤ STRIP`
    // and `out.len() ≥ 2n`, which `vpass_ssse3` relies on.
    unsafe { vpass_ssse3(rows, n, reg, out) }
}

#[target_feature(enable = "ssse3")]
unsafe fn vpass_ssse3(rows: [&HRow; 3], n: usize, reg: f32, out: &mut [u8]) {
    // SAFETY: SSSE3 is available (inherited); the bounds are the caller's contract.
    unsafe {
        if scalar::fixed_point(reg) {
            sse2::vpass_body::<true, true>(rows, n, reg, out)
        } else {
            // The float quantisation has no use for SSSE3.
            sse2::vpass_body::<false, false>(rows, n, reg, out)
        }
    }
}

/// Add the 8×8 response terms (see [`super::accumulate_8x8`]; bounds checked there).
pub(super) fn accumulate_8x8(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    group_len: usize,
    base: usize,
    sums: &mut [u32; 64],
) {
    if !has_ssse3() {
        return scalar::accumulate::<8>(data, stride, pts, base, sums);
    }
    // SAFETY: SSSE3 is available; the dispatcher checked every point's 8×8 block is in `data`.
    unsafe { accumulate_ssse3::<8>(data, stride, pts, group_len, base, sums) }
}

/// Add the 16×16 response terms (see [`super::accumulate_16x16`]; bounds checked there).
pub(super) fn accumulate_16x16(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    group_len: usize,
    base: usize,
    sums: &mut [u32; 256],
) {
    if !has_ssse3() {
        return scalar::accumulate::<16>(data, stride, pts, base, sums);
    }
    // SAFETY: SSSE3 is available; the dispatcher checked every point's 16×16 block is in `data`.
    unsafe { accumulate_ssse3::<16>(data, stride, pts, group_len, base, sums) }
}

#[target_feature(enable = "ssse3")]
unsafe fn accumulate_ssse3<const B: usize>(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    group_len: usize,
    base: usize,
    sums: &mut [u32],
) {
    let zero = _mm_setzero_si128();
    let mut wide = [[_mm_setzero_si128(); 4]; 16];
    for group in pts.chunks(group_len) {
        let mut acc = [[_mm_setzero_si128(); 2]; 16];
        for p in group {
            let normal = _mm_set1_epi32(p.normal as i32);
            let corr = _mm_set1_epi32(p.correction as i32);
            for dy in 0..B {
                for v in 0..B / 8 {
                    // SAFETY: the block of `p` lies in `data` (caller), so the 16 bytes at
                    // `base + offset + dy·stride + 16v` (v < B/8, dy < B) are readable.
                    let bytes = unsafe {
                        _mm_loadu_si128(data.as_ptr().add(base + p.offset + dy * stride + 16 * v)
                            as *const __m128i)
                    };
                    // |nx|, |ny| ≤ 64: the pair sum stays within ±32640, no saturation.
                    let d = _mm_sub_epi16(_mm_maddubs_epi16(bytes, normal), corr);
                    acc[dy][v] = _mm_add_epi16(acc[dy][v], _mm_mulhrs_epi16(d, d));
                }
            }
        }
        for dy in 0..B {
            for v in 0..B / 8 {
                wide[dy][2 * v] =
                    _mm_add_epi32(wide[dy][2 * v], _mm_unpacklo_epi16(acc[dy][v], zero));
                wide[dy][2 * v + 1] =
                    _mm_add_epi32(wide[dy][2 * v + 1], _mm_unpackhi_epi16(acc[dy][v], zero));
            }
        }
    }
    for dy in 0..B {
        for q in 0..B / 4 {
            let mut lanes = [0u32; 4];
            // SAFETY: stores 16 bytes into a local `[u32; 4]`.
            unsafe { _mm_storeu_si128(lanes.as_mut_ptr() as *mut __m128i, wide[dy][q]) };
            for (j, l) in lanes.iter().enumerate() {
                sums[dy * B + 4 * q + j] += l;
            }
        }
    }
}
