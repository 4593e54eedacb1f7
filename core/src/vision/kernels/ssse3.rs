//! SSSE3 kernels (NAO V4/V5 Atom, NAO V6): the response as in the paper — one `pmaddubsw` of the
//! unsigned CNS bytes with the signed normal bytes gives `n·cns + 128·(nx + ny)` for 8 shifts, a
//! subtraction removes the offset, `pmulhrsw` squares (rounded, 1.0 ≙ 2048), `paddw` accumulates.
//!
//! **CNS** (fixed-point quantisation, σ ≥ 0.75: [`cns_interior`]): its own row passes, written
//! for the Atom's eight XMM registers and two-operand instructions (the float quantisation of
//! smaller σ runs the SSE2 row passes with native `pmulhrsw`). Per 8 pixels:
//!
//! - *Horizontal*, per input row: `X²` sums from `pmaddwd` of the *same* widened loads that give
//!   the `(1 2 1)` and `(−1 0 1)` sums (the AVX2 kernel's trick): a 32-bit lane of the load at
//!   `x−1` is the pair `(X[x−1], X[x])`, so `madd(A,A) + madd(B,B)` is `X[x−1]² + 2X[x]² + X[x+1]²`
//!   of the even pixels and `madd(B,B) + madd(C,C)` of the odd ones: three multiplies and no
//!   unpacks, the 32-bit sums in even/odd order. Every row array is kept in 8-pixel chunk
//!   slots (slot `c` holds chunk `c` even where the strip's last chunk overlaps the one before),
//!   so all loads of the vertical pass are aligned and fold into the arithmetic.
//! - *Vertical and normaliser*: `D` in even/odd order (`(M∗X)²` from the even and odd 16-bit
//!   words of `M∗X`), the reciprocal square root with the Newton step's sign flipped —
//!   `y·(h·y² − kc)` is exactly `−y·(kc − h·y²)` in IEEE arithmetic, which saves a register
//!   copy of `kc` — so `cvtps2dq` gives `−K`; one pack and one byte shuffle put `−K` in pixel
//!   order, and the Sobel sums are negated for free (`X[x−1] − X[x+1]` is stored, and
//!   `h0 − h2`), so `pmulhrsw(−2⁴·S, −K)` is the reference's `pmulhrsw(2⁴·S, K)` bit for bit.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86")]
use core::arch::x86::*;
#[cfg(target_arch = "x86_64")]
use core::arch::x86_64::*;

use super::scalar::{RSQRT_KC_FIXED, RSQRT_KH_FIXED, RSQRT_MAGIC};
use super::{has_ssse3, scalar, sse2, HRow, Interior, Kernel, PreparedPoint, STRIP};
use crate::image::GrayImage;

/// One input row's horizontal sums for a strip, in 8-pixel chunk slots (see the module text).
#[repr(C, align(16))]
struct Row {
    /// `X[x−1] + 2·X[x] + X[x+1]`, pixel order within a slot.
    h121: [i16; STRIP],
    /// `X[x−1] − X[x+1]` (the Sobel `x` part negated), pixel order within a slot.
    hneg: [i16; STRIP],
    /// `X[x−1]² + 2·X[x]² + X[x+1]²`: a slot's even pixels, then its odd ones.
    hsq: [i32; STRIP],
}

impl Row {
    const ZERO: Row = Row {
        h121: [0; STRIP],
        hneg: [0; STRIP],
        hsq: [0; STRIP],
    };
}

/// The CNS bytes of `region` (see [`super::cns_interior`], which checked it): this kernel's row
/// passes for the fixed-point quantisation, else the SSE2 row passes with native `pmulhrsw`.
pub(super) fn cns_interior(img: &GrayImage<'_>, reg: f32, region: Interior, out: &mut [u8]) {
    let (x0, x1, ..) = region;
    if !has_ssse3() || !scalar::fixed_point(reg) || x1 - x0 < 8 {
        return super::per_row_passes(Kernel::Ssse3, img, reg, region, out);
    }
    // SAFETY: SSSE3 is available (checked above); the region lies in the interior and `out`
    // holds the image (asserted by the caller), and it is at least 8 pixels wide.
    unsafe { interior_ssse3(img, reg, region, out) }
}

/// Contract: SSSE3; `1 ≤ x0`, `x0 + 8 ≤ x1 ≤ w − 1`, `1 ≤ y0 < y1 ≤ h − 1`, `out.len() ≥ 2·w·h`.
#[target_feature(enable = "ssse3")]
unsafe fn interior_ssse3(
    img: &GrayImage<'_>,
    reg: f32,
    (x0, x1, y0, y1): Interior,
    out: &mut [u8],
) {
    let w = img.width();
    let mut ring = [Row::ZERO, Row::ZERO, Row::ZERO];
    let mut sx = x0;
    while sx < x1 {
        // Strips of at most STRIP columns, none narrower than one chunk.
        let left = x1 - sx;
        let n = if left > STRIP && left - STRIP < 8 {
            STRIP - 8
        } else {
            left.min(STRIP)
        };
        for r in y0 - 1..=y1 {
            // SAFETY: `sx ≥ 1`, `sx + n ≤ x1 < w` (the row's length) and `8 ≤ n ≤ STRIP`.
            unsafe { hpass(img.row(r), sx, n, &mut ring[r % 3]) };
            if r > y0 {
                let y = r - 1;
                let start = 2 * (y * w + sx);
                let rows = [&ring[(r + 1) % 3], &ring[y % 3], &ring[r % 3]];
                // SAFETY: `8 ≤ n ≤ STRIP`; the 2n bytes at `start` are row y's pixels
                // `sx .. sx + n`, inside `out` (2·w·h bytes).
                unsafe { vpass_fixed(rows, n, reg, &mut out[start..start + 2 * n]) };
            }
        }
        sx += n;
    }
}

/// Horizontal sums of columns `x0 .. x0 + n` of `src` into `out`'s chunk slots.
/// Contract: SSSE3; `x0 ≥ 1`, `x0 + n < src.len()`, `8 ≤ n ≤ STRIP`.
#[target_feature(enable = "ssse3")]
unsafe fn hpass(src: &[u8], x0: usize, n: usize, out: &mut Row) {
    let full = n / 8;
    for c in 0..full {
        // SAFETY: chunk `c < n/8` starts at `8c` (the contract of `hpass_chunk`).
        unsafe { hpass_chunk(src, x0, 8 * c, c, out) };
    }
    if n % 8 != 0 {
        // The last chunk ends at `n`, overlapping the one before; its own slot.
        // SAFETY: `n − 8 ≥ 0` and slot `n/8 < ⌈n/8⌉`.
        unsafe { hpass_chunk(src, x0, n - 8, full, out) };
    }
}

/// One chunk of [`hpass`]: columns `x0 + i .. x0 + i + 8` into slot `slot`.
/// Contract: SSSE3; `x0 ≥ 1`, `x0 + i + 8 < src.len()`, `8·slot + 8 ≤ STRIP`.
#[inline(always)]
unsafe fn hpass_chunk(src: &[u8], x0: usize, i: usize, slot: usize, out: &mut Row) {
    // SAFETY: reads bytes `x0+i−1 ..= x0+i+8` (in `src` by the contract). Stores slot `slot`
    // (8 lanes at `8·slot`, within STRIP) of arrays of STRIP lanes, 16-byte aligned (the
    // struct's alignment, a multiple of 8 lanes from its start). SSSE3 is the contract.
    unsafe {
        let zero = _mm_setzero_si128();
        let p = src.as_ptr().add(x0 + i - 1);
        let a = _mm_unpacklo_epi8(_mm_loadl_epi64(p as *const __m128i), zero);
        let b = _mm_unpacklo_epi8(_mm_loadl_epi64(p.add(1) as *const __m128i), zero);
        let c = _mm_unpacklo_epi8(_mm_loadl_epi64(p.add(2) as *const __m128i), zero);
        let h121 = _mm_add_epi16(_mm_add_epi16(a, c), _mm_add_epi16(b, b));
        let hneg = _mm_sub_epi16(a, c);
        let bb = _mm_madd_epi16(b, b);
        let even = _mm_add_epi32(_mm_madd_epi16(a, a), bb);
        let odd = _mm_add_epi32(bb, _mm_madd_epi16(c, c));
        let s = 8 * slot;
        _mm_store_si128(out.h121.as_mut_ptr().add(s) as *mut __m128i, h121);
        _mm_store_si128(out.hneg.as_mut_ptr().add(s) as *mut __m128i, hneg);
        _mm_store_si128(out.hsq.as_mut_ptr().add(s) as *mut __m128i, even);
        _mm_store_si128(out.hsq.as_mut_ptr().add(s + 4) as *mut __m128i, odd);
    }
}

/// `−K` ([`scalar::fixed_k`] negated) of 4 pixels from `D` (32-bit lanes): the reference's
/// float operations, the Newton step's sign flipped (exact, see the module text).
#[target_feature(enable = "ssse3")]
fn neg_fixed_k4(dsum: __m128i, reg: __m128) -> __m128i {
    let d = _mm_add_ps(_mm_cvtepi32_ps(dsum), reg);
    let h = _mm_mul_ps(d, _mm_set1_ps(RSQRT_KH_FIXED));
    let y = _mm_castsi128_ps(_mm_sub_epi32(
        _mm_set1_epi32(RSQRT_MAGIC),
        _mm_srli_epi32(_mm_castps_si128(d), 1),
    ));
    let t = _mm_sub_ps(_mm_mul_ps(_mm_mul_ps(y, y), h), _mm_set1_ps(RSQRT_KC_FIXED));
    _mm_cvtps_epi32(_mm_mul_ps(t, y))
}

/// Vertical pass and fixed-point quantisation of `n` pixels from three rows' slots.
/// Contract: SSSE3; `8 ≤ n ≤ STRIP`, `out.len() ≥ 2n`, [`scalar::fixed_point`]`(reg)`.
#[target_feature(enable = "ssse3")]
unsafe fn vpass_fixed(rows: [&Row; 3], n: usize, reg: f32, out: &mut [u8]) {
    let full = n / 8;
    for c in 0..full {
        // SAFETY: chunk `c < n/8` starts at `8c` (the contract of `vpass_chunk`).
        unsafe { vpass_chunk(rows, 8 * c, c, reg, out) };
    }
    if n % 8 != 0 {
        // SAFETY: the last chunk ends at `n` (`2n ≤ out.len()`), slot `n/8 < ⌈n/8⌉`.
        unsafe { vpass_chunk(rows, n - 8, full, reg, out) };
    }
}

/// One chunk of [`vpass_fixed`]: pixels `i .. i + 8` from slot `slot` of the three rows.
/// Contract: SSSE3; `8·slot + 8 ≤ STRIP`, `2i + 16 ≤ out.len()`, [`scalar::fixed_point`]`(reg)`.
#[inline(always)]
unsafe fn vpass_chunk(rows: [&Row; 3], i: usize, slot: usize, reg: f32, out: &mut [u8]) {
    let [r0, r1, r2] = rows;
    let s = 8 * slot;
    // SAFETY: loads slot `slot` (within STRIP, 16-byte aligned as in `hpass_chunk`) of each
    // row; stores 16 bytes at `2i` (in `out` by the contract). SSSE3 is the contract.
    unsafe {
        macro_rules! ld {
            ($a:expr, $j:expr) => {
                _mm_load_si128($a.as_ptr().add(s + $j) as *const __m128i)
            };
        }
        let (h0, h1, h2) = (ld!(r0.h121, 0), ld!(r1.h121, 0), ld!(r2.h121, 0));
        let mx = _mm_add_epi16(_mm_add_epi16(h0, h2), _mm_add_epi16(h1, h1));
        // (M∗X)² of the odd pixels, and of the even ones as the pair sum minus it (mx ≤ 4080:
        // positive words; no mask constant for the Atom's eight registers).
        let mx_odd = _mm_srli_epi32(mx, 16);
        let sq_odd = _mm_madd_epi16(mx_odd, mx_odd);
        let sq_even = _mm_sub_epi32(_mm_madd_epi16(mx, mx), sq_odd);
        macro_rules! mx2 {
            ($j:expr) => {{
                let q1 = ld!(r1.hsq, $j);
                _mm_add_epi32(
                    _mm_add_epi32(ld!(r0.hsq, $j), ld!(r2.hsq, $j)),
                    _mm_add_epi32(q1, q1),
                )
            }};
        }
        let regv = _mm_set1_ps(reg);
        // D = 16·(M∗X²) − (M∗X)² (< 2²⁴), as in `scalar::cns_pixel`.
        let k_even = neg_fixed_k4(_mm_sub_epi32(_mm_slli_epi32(mx2!(0), 4), sq_even), regv);
        let k_odd = neg_fixed_k4(_mm_sub_epi32(_mm_slli_epi32(mx2!(4), 4), sq_odd), regv);
        // −K ≥ −30915 fits the pack; then words (e0 e1 e2 e3 o0 o1 o2 o3) to pixel order.
        let to_pixels = _mm_setr_epi8(0, 1, 8, 9, 2, 3, 10, 11, 4, 5, 12, 13, 6, 7, 14, 15);
        let k = _mm_shuffle_epi8(_mm_packs_epi32(k_even, k_odd), to_pixels);
        let sy = _mm_slli_epi16(_mm_sub_epi16(h0, h2), scalar::FIXED_S_SHIFT as i32);
        let (d0, d1, d2) = (ld!(r0.hneg, 0), ld!(r1.hneg, 0), ld!(r2.hneg, 0));
        let sx = _mm_slli_epi16(
            _mm_add_epi16(_mm_add_epi16(d0, d2), _mm_add_epi16(d1, d1)),
            scalar::FIXED_S_SHIFT as i32,
        );
        // (−2⁴·S)·(−K) = 2⁴·S·K: the reference's rounding multiply.
        let x = _mm_mulhrs_epi16(sx, k);
        let y = _mm_mulhrs_epi16(sy, k);
        // Interleave x and y, saturate to −128..=127; flipping the top bit adds 128.
        let q = _mm_packs_epi16(_mm_unpacklo_epi16(x, y), _mm_unpackhi_epi16(x, y));
        let bytes = _mm_xor_si128(q, _mm_set1_epi8(-128));
        _mm_storeu_si128(out.as_mut_ptr().add(2 * i) as *mut __m128i, bytes);
    }
}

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
