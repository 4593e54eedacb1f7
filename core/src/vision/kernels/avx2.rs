//! AVX2 kernels (development machines): CNS 16 pixels per step (16-bit lanes, two 8-lane float
//! halves), response 16 shifts per instruction (8×8: two rows per register; 16×16: one row).
//!
//! AVX2's pack/unpack work within 128-bit lanes. Rather than permuting back to column order
//! (the shuffle port is the bottleneck), the horizontal pass stores each 16-column chunk in its
//! own slot in unpack order, the vertical pass widens in the same order, and the 32 → 16 packs
//! restore column order for free. The last chunk of a row overlaps its neighbour in the image
//! but has its own slot.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86")]
use core::arch::x86::*;
#[cfg(target_arch = "x86_64")]
use core::arch::x86_64::*;

use super::scalar::{RSQRT_KC, RSQRT_KH, RSQRT_MAGIC};
use super::{has_avx2, scalar, HRow, PreparedPoint, POINTS_PER_U16_GROUP};

/// Horizontal pass (see [`super::hpass`]; the dispatcher checked the bounds).
pub(super) fn hpass(src: &[u8], x0: usize, n: usize, out: &mut HRow) {
    if n < 16 || !has_avx2() {
        return scalar::hpass(src, x0, n, out);
    }
    // SAFETY: AVX2 is available (checked above). Bounds: the dispatcher asserted `x0 ≥ 1`,
    // `x0 + n < src.len()` and `n ≤ STRIP`, which `hpass_avx2` relies on.
    unsafe { hpass_avx2(src, x0, n, out) }
}

/// Chunk `c` of a strip row of `n ≥ 16` columns: slot `16c` of the [`HRow`] arrays, image
/// columns `x0 + min(16c, n − 16)` onwards (the last chunk overlaps its neighbour instead of
/// running past the row). Both passes walk the same chunks, so the slots stay consistent.
fn chunk_pos(c: usize, n: usize) -> usize {
    (16 * c).min(n - 16)
}

#[target_feature(enable = "avx2")]
unsafe fn hpass_avx2(src: &[u8], x0: usize, n: usize, out: &mut HRow) {
    for c in 0..n.div_ceil(16) {
        let (i, slot) = (chunk_pos(c, n), 16 * c);
        // SAFETY: reads bytes `x0+i−1 .. x0+i+17`; `x0 ≥ 1` and `x0 + i + 16 ≤ x0 + n < src.len()`.
        // Stores 16 lanes at `slot = 16c < n + 15`, and `slot + 16 ≤ STRIP` since STRIP is a
        // multiple of 16 and `n ≤ STRIP`.
        unsafe {
            let p = src.as_ptr().add(x0 + i - 1);
            let a = _mm256_cvtepu8_epi16(_mm_loadu_si128(p as *const __m128i));
            let b = _mm256_cvtepu8_epi16(_mm_loadu_si128(p.add(1) as *const __m128i));
            let c = _mm256_cvtepu8_epi16(_mm_loadu_si128(p.add(2) as *const __m128i));
            let h121 = _mm256_add_epi16(_mm256_add_epi16(a, c), _mm256_add_epi16(b, b));
            let hdiff = _mm256_sub_epi16(c, a);
            let (ab_lo, ab_hi) = (_mm256_unpacklo_epi16(a, b), _mm256_unpackhi_epi16(a, b));
            let (bc_lo, bc_hi) = (_mm256_unpacklo_epi16(b, c), _mm256_unpackhi_epi16(b, c));
            // Columns [0..4 | 8..12] and [4..8 | 12..16] of the chunk: stored in this unpack
            // order, which is the order the vertical pass widens its 16-bit sums in.
            let sq_lo = _mm256_add_epi32(
                _mm256_madd_epi16(ab_lo, ab_lo),
                _mm256_madd_epi16(bc_lo, bc_lo),
            );
            let sq_hi = _mm256_add_epi32(
                _mm256_madd_epi16(ab_hi, ab_hi),
                _mm256_madd_epi16(bc_hi, bc_hi),
            );
            _mm256_storeu_si256(out.h121.as_mut_ptr().add(slot) as *mut __m256i, h121);
            _mm256_storeu_si256(out.hdiff.as_mut_ptr().add(slot) as *mut __m256i, hdiff);
            _mm256_storeu_si256(out.hsq.as_mut_ptr().add(slot) as *mut __m256i, sq_lo);
            _mm256_storeu_si256(out.hsq.as_mut_ptr().add(slot + 8) as *mut __m256i, sq_hi);
        }
    }
}

/// Vertical pass (see [`super::vpass`]; the dispatcher checked the bounds).
pub(super) fn vpass(rows: [&HRow; 3], n: usize, reg: f32, out: &mut [u8]) {
    if n < 16 || !has_avx2() {
        return scalar::vpass(rows, n, reg, out);
    }
    // SAFETY: AVX2 is available (checked above); the dispatcher asserted `n ≤ STRIP` and
    // `out.len() ≥ 2n`, which `vpass_avx2` relies on.
    unsafe { vpass_avx2(rows, n, reg, out) }
}

/// `128·√2/√d` exactly as [`scalar::scaled_rsqrt`], 8 lanes.
#[target_feature(enable = "avx2")]
fn scaled_rsqrt8(d: __m256) -> __m256 {
    let h = _mm256_mul_ps(_mm256_set1_ps(RSQRT_KH), d);
    let guess = _mm256_sub_epi32(
        _mm256_set1_epi32(RSQRT_MAGIC),
        _mm256_srli_epi32(_mm256_castps_si256(d), 1),
    );
    let y = _mm256_castsi256_ps(guess);
    _mm256_mul_ps(
        y,
        _mm256_sub_ps(
            _mm256_set1_ps(RSQRT_KC),
            _mm256_mul_ps(h, _mm256_mul_ps(y, y)),
        ),
    )
}

/// `round(s·k)` of 8 Sobel values (ties to even, `cvtps2dq`), as [`scalar::quantize`] before
/// the +128 and the clamp (done on 16-bit lanes after the saturating pack).
#[target_feature(enable = "avx2")]
fn quantize8(s: __m256i, k: __m256) -> __m256i {
    _mm256_cvtps_epi32(_mm256_mul_ps(_mm256_cvtepi32_ps(s), k))
}

/// 8 pixels from 32-bit `sx`, `sy`, `mx` and `mx2`: `round(128·c)` of x and y in 32-bit lanes
/// (before +128 and the clamp).
#[target_feature(enable = "avx2")]
fn cns8(sx: __m256i, sy: __m256i, mx: __m256i, mx2: __m256i, reg: __m256) -> (__m256i, __m256i) {
    let mxsq = _mm256_madd_epi16(mx, mx); // (mx, 0)·(mx, 0) = mx²
    let d = _mm256_add_ps(
        _mm256_cvtepi32_ps(_mm256_sub_epi32(_mm256_slli_epi32(mx2, 4), mxsq)),
        reg,
    );
    let k = scaled_rsqrt8(d);
    (quantize8(sx, k), quantize8(sy, k))
}

/// Sign-extend 16 → 32 bits in unpack order: `(s, s)` pairs shifted right arithmetically.
#[target_feature(enable = "avx2")]
fn sext_lo(v: __m256i) -> __m256i {
    _mm256_srai_epi32(_mm256_unpacklo_epi16(v, v), 16)
}

/// See [`sext_lo`].
#[target_feature(enable = "avx2")]
fn sext_hi(v: __m256i) -> __m256i {
    _mm256_srai_epi32(_mm256_unpackhi_epi16(v, v), 16)
}

#[target_feature(enable = "avx2")]
unsafe fn vpass_avx2(rows: [&HRow; 3], n: usize, reg: f32, out: &mut [u8]) {
    let [r0, r1, r2] = rows;
    let regv = _mm256_set1_ps(reg);
    let zero = _mm256_setzero_si256();
    let c128 = _mm256_set1_epi16(128);
    for c in 0..n.div_ceil(16) {
        let (i, slot) = (chunk_pos(c, n), 16 * c);
        // SAFETY: loads 16 lanes at `slot` with `slot + 16 ≤ STRIP` (see `hpass_avx2`) and
        // stores 32 bytes at `2i` with `2i + 32 ≤ 2n ≤ out.len()`.
        unsafe {
            macro_rules! ld {
                ($a:expr) => {
                    _mm256_loadu_si256($a.as_ptr().add(slot) as *const __m256i)
                };
                ($a:expr, $j:expr) => {
                    _mm256_loadu_si256($a.as_ptr().add(slot + $j) as *const __m256i)
                };
            }
            let (h0, h1, h2) = (ld!(r0.h121), ld!(r1.h121), ld!(r2.h121));
            let (d0, d1, d2) = (ld!(r0.hdiff), ld!(r1.hdiff), ld!(r2.hdiff));
            let sx = _mm256_add_epi16(_mm256_add_epi16(d0, d2), _mm256_add_epi16(d1, d1));
            let sy = _mm256_sub_epi16(h2, h0);
            let mx = _mm256_add_epi16(_mm256_add_epi16(h0, h2), _mm256_add_epi16(h1, h1));
            macro_rules! mx2 {
                ($j:expr) => {{
                    let q1 = ld!(r1.hsq, $j);
                    _mm256_add_epi32(
                        _mm256_add_epi32(ld!(r0.hsq, $j), ld!(r2.hsq, $j)),
                        _mm256_add_epi32(q1, q1),
                    )
                }};
            }
            // Unpack order: columns [0..4 | 8..12] and [4..8 | 12..16], as `hsq` is stored.
            let (x_lo, y_lo) = cns8(
                sext_lo(sx),
                sext_lo(sy),
                _mm256_unpacklo_epi16(mx, zero),
                mx2!(0),
                regv,
            );
            let (x_hi, y_hi) = cns8(
                sext_hi(sx),
                sext_hi(sy),
                _mm256_unpackhi_epi16(mx, zero),
                mx2!(8),
                regv,
            );
            // The 32 → 16 packs restore column order; +128; unpack interleaves x and y per
            // lane; the saturating byte pack clamps to 0..=255 and keeps the order.
            let x = _mm256_add_epi16(_mm256_packs_epi32(x_lo, x_hi), c128);
            let y = _mm256_add_epi16(_mm256_packs_epi32(y_lo, y_hi), c128);
            let bytes =
                _mm256_packus_epi16(_mm256_unpacklo_epi16(x, y), _mm256_unpackhi_epi16(x, y));
            _mm256_storeu_si256(out.as_mut_ptr().add(2 * i) as *mut __m256i, bytes);
        }
    }
}

/// Add the 8×8 response terms (see [`super::accumulate_8x8`]; bounds checked there).
pub(super) fn accumulate_8x8(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    base: usize,
    sums: &mut [u32; 64],
) {
    if !has_avx2() {
        return scalar::accumulate::<8>(data, stride, pts, base, sums);
    }
    // SAFETY: AVX2 is available; the dispatcher checked every point's 8×8 block is in `data`.
    unsafe { accumulate_8x8_avx2(data, stride, pts, base, sums) }
}

/// Add the 16×16 response terms (see [`super::accumulate_16x16`]; bounds checked there).
pub(super) fn accumulate_16x16(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    base: usize,
    sums: &mut [u32; 256],
) {
    if !has_avx2() {
        return scalar::accumulate::<16>(data, stride, pts, base, sums);
    }
    // SAFETY: AVX2 is available; the dispatcher checked every point's 16×16 block is in `data`.
    unsafe { accumulate_16x16_avx2(data, stride, pts, base, sums) }
}

/// `(n·cns)²` terms of 16 shifts from 32 CNS bytes.
#[target_feature(enable = "avx2")]
fn terms16(bytes: __m256i, normal: __m256i, corr: __m256i) -> __m256i {
    let d = _mm256_sub_epi16(_mm256_maddubs_epi16(bytes, normal), corr);
    _mm256_mulhrs_epi16(d, d)
}

/// Add the low four 32-bit lanes of `v` to `sums[lo_at..lo_at + 4]` and the high four to
/// `sums[hi_at..hi_at + 4]`.
#[target_feature(enable = "avx2")]
fn add_lanes(v: __m256i, sums: &mut [u32], lo_at: usize, hi_at: usize) {
    let mut lanes = [0u32; 8];
    // SAFETY: stores 32 bytes into a local `[u32; 8]`.
    unsafe { _mm256_storeu_si256(lanes.as_mut_ptr() as *mut __m256i, v) };
    for j in 0..4 {
        sums[lo_at + j] += lanes[j];
        sums[hi_at + j] += lanes[4 + j];
    }
}

#[target_feature(enable = "avx2")]
unsafe fn accumulate_8x8_avx2(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    base: usize,
    sums: &mut [u32],
) {
    let zero = _mm256_setzero_si256();
    // Register r holds rows 2r (low lane) and 2r+1 (high lane), 8 shifts each.
    let mut wide = [[zero; 2]; 4];
    for group in pts.chunks(POINTS_PER_U16_GROUP) {
        let mut acc = [zero; 4];
        for p in group {
            // 32-bit broadcasts from memory: pure loads, no shuffle port.
            let normal = _mm256_set1_epi32(p.normal as i32);
            let corr = _mm256_set1_epi32(p.correction as i32);
            for (r, a) in acc.iter_mut().enumerate() {
                // SAFETY: the 8×8 block of `p` lies in `data` (caller): rows 2r and 2r+1
                // (< 8) have 16 readable bytes at `base + offset + row·stride`.
                let bytes = unsafe {
                    let row = data.as_ptr().add(base + p.offset + 2 * r * stride);
                    _mm256_loadu2_m128i(row.add(stride) as *const __m128i, row as *const __m128i)
                };
                *a = _mm256_add_epi16(*a, terms16(bytes, normal, corr));
            }
        }
        for r in 0..4 {
            wide[r][0] = _mm256_add_epi32(wide[r][0], _mm256_unpacklo_epi16(acc[r], zero));
            wide[r][1] = _mm256_add_epi32(wide[r][1], _mm256_unpackhi_epi16(acc[r], zero));
        }
    }
    for r in 0..4 {
        let (y0, y1) = (16 * r, 16 * r + 8);
        // unpacklo: [row 2r shifts 0..4 | row 2r+1 shifts 0..4]; unpackhi: shifts 4..8.
        add_lanes(wide[r][0], sums, y0, y1);
        add_lanes(wide[r][1], sums, y0 + 4, y1 + 4);
    }
}

#[target_feature(enable = "avx2")]
unsafe fn accumulate_16x16_avx2(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    base: usize,
    sums: &mut [u32],
) {
    let zero = _mm256_setzero_si256();
    let mut wide = [[zero; 2]; 16];
    for group in pts.chunks(POINTS_PER_U16_GROUP) {
        let mut acc = [zero; 16];
        for p in group {
            // 32-bit broadcasts from memory: pure loads, no shuffle port.
            let normal = _mm256_set1_epi32(p.normal as i32);
            let corr = _mm256_set1_epi32(p.correction as i32);
            for (dy, a) in acc.iter_mut().enumerate() {
                // SAFETY: the 16×16 block of `p` lies in `data` (caller): row dy (< 16) has 32
                // readable bytes at `base + offset + dy·stride`.
                let bytes = unsafe {
                    _mm256_loadu_si256(
                        data.as_ptr().add(base + p.offset + dy * stride) as *const __m256i
                    )
                };
                *a = _mm256_add_epi16(*a, terms16(bytes, normal, corr));
            }
        }
        for dy in 0..16 {
            wide[dy][0] = _mm256_add_epi32(wide[dy][0], _mm256_unpacklo_epi16(acc[dy], zero));
            wide[dy][1] = _mm256_add_epi32(wide[dy][1], _mm256_unpackhi_epi16(acc[dy], zero));
        }
    }
    for dy in 0..16 {
        // unpacklo: shifts [0..4 | 8..12]; unpackhi: [4..8 | 12..16].
        add_lanes(wide[dy][0], sums, 16 * dy, 16 * dy + 8);
        add_lanes(wide[dy][1], sums, 16 * dy + 4, 16 * dy + 12);
    }
}
