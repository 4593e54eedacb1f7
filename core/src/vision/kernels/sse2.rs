//! SSE2 kernels: the x86_64 baseline. CNS 8 pixels per step; the response has no `pmaddubsw`
//! here, so `n·cns` is a `pmaddwd` of the widened bytes, and `pmulhrsw` is emulated exactly.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86")]
use core::arch::x86::*;
#[cfg(target_arch = "x86_64")]
use core::arch::x86_64::*;

use super::scalar::{RSQRT_KC, RSQRT_KC_FIXED, RSQRT_KH, RSQRT_KH_FIXED, RSQRT_MAGIC};
use super::{has_sse2, scalar, HRow, PreparedPoint};

/// Horizontal pass (see [`super::hpass`]; the dispatcher checked the bounds).
pub(super) fn hpass(src: &[u8], x0: usize, n: usize, out: &mut HRow) {
    if n < 8 || !has_sse2() {
        return scalar::hpass(src, x0, n, out);
    }
    // SAFETY: SSE2 is available (checked above). Bounds: the dispatcher asserted `x0 ≥ 1`,
    // `x0 + n < src.len()` and `n ≤ STRIP`, which `hpass_sse2` relies on.
    unsafe { hpass_sse2(src, x0, n, out) }
}

#[target_feature(enable = "sse2")]
unsafe fn hpass_sse2(src: &[u8], x0: usize, n: usize, out: &mut HRow) {
    let zero = _mm_setzero_si128();
    let mut i = 0;
    loop {
        // The last chunk may overlap the previous one; it stores the same values again.
        if i + 8 > n {
            i = n - 8;
        }
        // SAFETY: reads bytes `x0+i−1 .. x0+i+9`; `x0 ≥ 1` and `x0 + i + 8 ≤ x0 + n < src.len()`.
        // Stores 8 lanes at `i` with `i + 8 ≤ n ≤ STRIP`, the length of every `HRow` array.
        unsafe {
            let p = src.as_ptr().add(x0 + i - 1);
            let a = _mm_unpacklo_epi8(_mm_loadl_epi64(p as *const __m128i), zero);
            let b = _mm_unpacklo_epi8(_mm_loadl_epi64(p.add(1) as *const __m128i), zero);
            let c = _mm_unpacklo_epi8(_mm_loadl_epi64(p.add(2) as *const __m128i), zero);
            let h121 = _mm_add_epi16(_mm_add_epi16(a, c), _mm_add_epi16(b, b));
            let hdiff = _mm_sub_epi16(c, a);
            // (a, b)·(a, b) + (b, c)·(b, c) = a² + 2b² + c² in 32 bits.
            let (ab_lo, ab_hi) = (_mm_unpacklo_epi16(a, b), _mm_unpackhi_epi16(a, b));
            let (bc_lo, bc_hi) = (_mm_unpacklo_epi16(b, c), _mm_unpackhi_epi16(b, c));
            let sq_lo = _mm_add_epi32(_mm_madd_epi16(ab_lo, ab_lo), _mm_madd_epi16(bc_lo, bc_lo));
            let sq_hi = _mm_add_epi32(_mm_madd_epi16(ab_hi, ab_hi), _mm_madd_epi16(bc_hi, bc_hi));
            _mm_storeu_si128(out.h121.as_mut_ptr().add(i) as *mut __m128i, h121);
            _mm_storeu_si128(out.hdiff.as_mut_ptr().add(i) as *mut __m128i, hdiff);
            _mm_storeu_si128(out.hsq.as_mut_ptr().add(i) as *mut __m128i, sq_lo);
            _mm_storeu_si128(out.hsq.as_mut_ptr().add(i + 4) as *mut __m128i, sq_hi);
        }
        i += 8;
        if i >= n {
            break;
        }
    }
}

/// Vertical pass (see [`super::vpass`]; the dispatcher checked the bounds).
pub(super) fn vpass(rows: [&HRow; 3], n: usize, reg: f32, out: &mut [u8]) {
    if n < 8 || !has_sse2() {
        return scalar::vpass(rows, n, reg, out);
    }
    // SAFETY: SSE2 is available (checked above); the dispatcher asserted `n ≤ STRIP` and
    // `out.len() ≥ 2n`, which `vpass_sse2` relies on.
    unsafe { vpass_sse2(rows, n, reg, out) }
}

#[target_feature(enable = "sse2")]
unsafe fn vpass_sse2(rows: [&HRow; 3], n: usize, reg: f32, out: &mut [u8]) {
    // SAFETY: SSE2 is available (inherited); the bounds are the caller's contract.
    unsafe {
        if scalar::fixed_point(reg) {
            vpass_body::<true, false>(rows, n, reg, out)
        } else {
            vpass_body::<false, false>(rows, n, reg, out)
        }
    }
}

/// `128·√2/√d` exactly as [`scalar::rsqrt_step`] with the constants `kh`, `kc`, 4 lanes.
#[target_feature(enable = "sse2")]
fn rsqrt4(d: __m128, kh: f32, kc: f32) -> __m128 {
    let h = _mm_mul_ps(_mm_set1_ps(kh), d);
    let guess = _mm_sub_epi32(
        _mm_set1_epi32(RSQRT_MAGIC),
        _mm_srli_epi32(_mm_castps_si128(d), 1),
    );
    let y = _mm_castsi128_ps(guess);
    _mm_mul_ps(
        y,
        _mm_sub_ps(_mm_set1_ps(kc), _mm_mul_ps(h, _mm_mul_ps(y, y))),
    )
}

/// `D + reg` of 4 pixels as floats from `mx` as `(mx, 0)` 16-bit pairs and `mx2`.
#[target_feature(enable = "sse2")]
fn denominator4(mx: __m128i, mx2: __m128i, reg: __m128) -> __m128 {
    let mxsq = _mm_madd_epi16(mx, mx); // (mx, 0)·(mx, 0) = mx²
                                       // D < 2²⁴: exact in f32, as in `scalar::cns_pixel`.
    _mm_add_ps(
        _mm_cvtepi32_ps(_mm_sub_epi32(_mm_slli_epi32(mx2, 4), mxsq)),
        reg,
    )
}

/// `round(s·k)` of 4 Sobel values (ties to even, `cvtps2dq`), as [`scalar::quantize`] before
/// the +128 and the clamp (done on 16-bit lanes after the saturating pack).
#[target_feature(enable = "sse2")]
fn quantize4(s: __m128i, k: __m128) -> __m128i {
    _mm_cvtps_epi32(_mm_mul_ps(_mm_cvtepi32_ps(s), k))
}

/// 4 pixels, float quantisation: `round(128·c)` of x and y in 32-bit lanes (before +128 and the
/// clamp).
#[target_feature(enable = "sse2")]
fn cns4(sx: __m128i, sy: __m128i, mx: __m128i, mx2: __m128i, reg: __m128) -> (__m128i, __m128i) {
    let k = rsqrt4(denominator4(mx, mx2, reg), RSQRT_KH, RSQRT_KC);
    (quantize4(sx, k), quantize4(sy, k))
}

/// [`scalar::fixed_k`] of 4 pixels in 32-bit lanes (at most 30915).
#[target_feature(enable = "sse2")]
fn fixed_k4(mx: __m128i, mx2: __m128i, reg: __m128) -> __m128i {
    let k = rsqrt4(denominator4(mx, mx2, reg), RSQRT_KH_FIXED, RSQRT_KC_FIXED);
    _mm_cvtps_epi32(k)
}

/// Sign-extend the low 4 lanes 16 → 32 bits: `(s, s)` pairs shifted right arithmetically by 16.
#[target_feature(enable = "sse2")]
fn sext_lo(v: __m128i) -> __m128i {
    _mm_srai_epi32(_mm_unpacklo_epi16(v, v), 16)
}

/// Sign-extend the high 4 lanes 16 → 32 bits.
#[target_feature(enable = "sse2")]
fn sext_hi(v: __m128i) -> __m128i {
    _mm_srai_epi32(_mm_unpackhi_epi16(v, v), 16)
}

/// [`scalar::FIXED_S_SHIFT`] as a shift count.
const S_SHIFT: i32 = scalar::FIXED_S_SHIFT as i32;

/// `pmulhrsw(a, b)` of the fixed-point quantisation (`a = 2ᵖ·S`), given `a2 = 2·a` (which fits
/// 16 bits: `|2ᵖ⁺¹·S| ≤ 32640`): the native instruction with `NATIVE` (SSSE3), else from SSE2's
/// multiplies. With `P = a·b`, `(P + 2¹⁴) >> 15` is `⌊P/2¹⁵⌋` — the high word of `a2·b` — plus
/// bit 14 of `P`, the top bit of the low word of `a2·b`: four instructions instead of the
/// general emulation's seven.
#[inline(always)]
unsafe fn mulhrs_fixed<const NATIVE: bool>(a: __m128i, a2: __m128i, b: __m128i) -> __m128i {
    // SAFETY: SSE2 is available, and SSSE3 with `NATIVE` (the caller's contract).
    unsafe {
        if NATIVE {
            _mm_mulhrs_epi16(a, b)
        } else {
            let round = _mm_srli_epi16(_mm_mullo_epi16(a2, b), 15);
            _mm_add_epi16(_mm_mulhi_epi16(a2, b), round)
        }
    }
}

/// The vertical pass of 8 pixels at a time: float quantisation, or with `FIXED` the 16-bit
/// fixed point of [`scalar::quantize_fixed`] (with `pmulhrsw` when `NATIVE_MULHRS`, else
/// [`mulhrs_fixed`]'s SSE2 form).
///
/// Contract: SSE2 (and SSSE3 with `NATIVE_MULHRS`) available; `8 ≤ n ≤ STRIP`, `out.len() ≥
/// 2n`; `FIXED` is [`scalar::fixed_point`]`(reg)`.
#[inline(always)]
pub(super) unsafe fn vpass_body<const FIXED: bool, const NATIVE_MULHRS: bool>(
    rows: [&HRow; 3],
    n: usize,
    reg: f32,
    out: &mut [u8],
) {
    let [r0, r1, r2] = rows;
    let mut i = 0;
    // SAFETY (whole body): the instruction sets are the caller's contract.
    unsafe {
        let zero = _mm_setzero_si128();
        let regv = _mm_set1_ps(reg);
        loop {
            if i + 8 > n {
                i = n - 8;
            }
            // Loads 8 lanes at `i` with `i + 8 ≤ n ≤ STRIP` (the row arrays' length) and stores
            // 16 bytes at `2i` with `2i + 16 ≤ 2n ≤ out.len()`.
            // Macros rather than closures: closures would not inherit the target feature.
            macro_rules! ld {
                ($a:expr) => {
                    _mm_loadu_si128($a.as_ptr().add(i) as *const __m128i)
                };
                ($a:expr, $j:expr) => {
                    _mm_loadu_si128($a.as_ptr().add(i + $j) as *const __m128i)
                };
            }
            let (h0, h1, h2) = (ld!(r0.h121), ld!(r1.h121), ld!(r2.h121));
            let (d0, d1, d2) = (ld!(r0.hdiff), ld!(r1.hdiff), ld!(r2.hdiff));
            let sx = _mm_add_epi16(_mm_add_epi16(d0, d2), _mm_add_epi16(d1, d1));
            let sy = _mm_sub_epi16(h2, h0);
            let mx = _mm_add_epi16(_mm_add_epi16(h0, h2), _mm_add_epi16(h1, h1));
            macro_rules! mx2 {
                ($j:expr) => {{
                    let q1 = ld!(r1.hsq, $j);
                    _mm_add_epi32(
                        _mm_add_epi32(ld!(r0.hsq, $j), ld!(r2.hsq, $j)),
                        _mm_add_epi32(q1, q1),
                    )
                }};
            }
            let (mx_lo, mx_hi) = (_mm_unpacklo_epi16(mx, zero), _mm_unpackhi_epi16(mx, zero));
            let bytes = if FIXED {
                // K ≤ 30915: the pack keeps it, in pixel order like the Sobel sums.
                let k = _mm_packs_epi32(
                    fixed_k4(mx_lo, mx2!(0), regv),
                    fixed_k4(mx_hi, mx2!(4), regv),
                );
                // (Only one of each pair of shifts is left once the constant `NATIVE_MULHRS`
                // has picked a branch.)
                let (sx4, sx5) = (_mm_slli_epi16(sx, S_SHIFT), _mm_slli_epi16(sx, S_SHIFT + 1));
                let (sy4, sy5) = (_mm_slli_epi16(sy, S_SHIFT), _mm_slli_epi16(sy, S_SHIFT + 1));
                let x = mulhrs_fixed::<NATIVE_MULHRS>(sx4, sx5, k);
                let y = mulhrs_fixed::<NATIVE_MULHRS>(sy4, sy5, k);
                // Interleave x and y, saturate to −128..=127; flipping the top bit adds 128.
                let q = _mm_packs_epi16(_mm_unpacklo_epi16(x, y), _mm_unpackhi_epi16(x, y));
                _mm_xor_si128(q, _mm_set1_epi8(-128))
            } else {
                let (x_lo, y_lo) = cns4(sext_lo(sx), sext_lo(sy), mx_lo, mx2!(0), regv);
                let (x_hi, y_hi) = cns4(sext_hi(sx), sext_hi(sy), mx_hi, mx2!(4), regv);
                // +128, then the saturating byte pack clamps to 0..=255; unpack interleaves x
                // and y.
                let c128 = _mm_set1_epi16(128);
                let x = _mm_add_epi16(_mm_packs_epi32(x_lo, x_hi), c128);
                let y = _mm_add_epi16(_mm_packs_epi32(y_lo, y_hi), c128);
                _mm_packus_epi16(_mm_unpacklo_epi16(x, y), _mm_unpackhi_epi16(x, y))
            };
            _mm_storeu_si128(out.as_mut_ptr().add(2 * i) as *mut __m128i, bytes);
            i += 8;
            if i >= n {
                break;
            }
        }
    }
}

/// `pmulhrsw(a, b)` = `(a·b + 2¹⁴) >> 15` from SSE2's 16-bit multiplies: with
/// `a·b = hi·2¹⁶ + lo` (`lo` unsigned), the result is `2·hi + ⌊(⌊lo/2⌋ + 2¹³) / 2¹⁴⌋` (all
/// intermediate values fit 16 bits; the sum wraps exactly where `pmulhrsw` does).
#[target_feature(enable = "sse2")]
fn mulhrs_emulated(a: __m128i, b: __m128i) -> __m128i {
    let hi = _mm_mulhi_epi16(a, b);
    let lo = _mm_mullo_epi16(a, b);
    let carry = _mm_srli_epi16(
        _mm_add_epi16(_mm_srli_epi16(lo, 1), _mm_set1_epi16(1 << 13)),
        14,
    );
    _mm_add_epi16(_mm_slli_epi16(hi, 1), carry)
}

/// Response terms of 8 shifts (16 CNS bytes at `p`).
#[target_feature(enable = "sse2")]
unsafe fn terms8(p: *const u8, normal: __m128i, corr: __m128i) -> __m128i {
    let zero = _mm_setzero_si128();
    // SAFETY: the caller guarantees 16 readable bytes at `p`.
    let v = unsafe { _mm_loadu_si128(p as *const __m128i) };
    let m = _mm_packs_epi32(
        _mm_madd_epi16(_mm_unpacklo_epi8(v, zero), normal),
        _mm_madd_epi16(_mm_unpackhi_epi8(v, zero), normal),
    );
    let d = _mm_sub_epi16(m, corr);
    mulhrs_emulated(d, d)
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
    if !has_sse2() {
        return scalar::accumulate::<8>(data, stride, pts, base, sums);
    }
    // SAFETY: SSE2 is available; the dispatcher checked that every point's 8×8 block is in `data`.
    unsafe { accumulate_sse2::<8>(data, stride, pts, group_len, base, sums) }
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
    if !has_sse2() {
        return scalar::accumulate::<16>(data, stride, pts, base, sums);
    }
    // SAFETY: SSE2 is available; the dispatcher checked every point's 16×16 block is in `data`.
    unsafe { accumulate_sse2::<16>(data, stride, pts, group_len, base, sums) }
}

/// Shared by 8×8 and 16×16: `B / 8` vectors of 8 shifts per row, 16-bit accumulators for a
/// group of points ([`U16Groups`]), then widened to 32 bits.
#[target_feature(enable = "sse2")]
unsafe fn accumulate_sse2<const B: usize>(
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
            let (nx, ny) = p.nx_ny();
            let normal = _mm_set1_epi32((ny << 16) | (nx & 0xffff));
            let corr = _mm_set1_epi32(p.correction as i32);
            for dy in 0..B {
                for v in 0..B / 8 {
                    // SAFETY: the block of `p` lies in `data` (caller), so the 16 bytes at
                    // `base + offset + dy·stride + 16v` (v < B/8, dy < B) are readable.
                    let t = unsafe {
                        terms8(
                            data.as_ptr().add(base + p.offset + dy * stride + 16 * v),
                            normal,
                            corr,
                        )
                    };
                    acc[dy][v] = _mm_add_epi16(acc[dy][v], t);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// `pmulhrsw`'s definition on 16-bit lanes.
    fn mulhrs_reference(a: i16, b: i16) -> i16 {
        ((a as i32 * b as i32 + (1 << 14)) >> 15) as i16
    }

    /// The emulation equals the definition (and the SSSE3 instruction, where there is one) on
    /// the extremes and on random pairs, including the fixed-point quantisation's operands.
    #[test]
    fn emulated_pmulhrsw_is_exact() {
        if !has_sse2() {
            return;
        }
        let edge = [i16::MIN, -16320, -1, 0, 1, 2, 16383, 16384, 30915, i16::MAX];
        let mut pairs = [(0i16, 0i16); 8 * 400];
        let mut z = 0x2545_F491_4F6C_DD1Du64;
        for (i, p) in pairs.iter_mut().enumerate() {
            z ^= z << 13;
            z ^= z >> 7;
            z ^= z << 17;
            *p = if i < edge.len() * edge.len() {
                (edge[i / edge.len()], edge[i % edge.len()])
            } else {
                (z as i16, (z >> 16) as i16)
            };
        }
        for chunk in pairs.chunks(8) {
            let a: [i16; 8] = core::array::from_fn(|j| chunk[j].0);
            let b: [i16; 8] = core::array::from_fn(|j| chunk[j].1);
            let (mut got, mut native) = ([0i16; 8], [0i16; 8]);
            // SAFETY: SSE2 is available (checked above), SSSE3 where used (checked); 16-byte
            // local arrays.
            unsafe {
                let ld = |p: &[i16; 8]| _mm_loadu_si128(p.as_ptr() as *const __m128i);
                let (va, vb) = (ld(&a), ld(&b));
                let e = mulhrs_emulated(va, vb);
                _mm_storeu_si128(got.as_mut_ptr() as *mut __m128i, e);
                if super::super::has_ssse3() {
                    let n = mulhrs_ssse3(va, vb);
                    _mm_storeu_si128(native.as_mut_ptr() as *mut __m128i, n);
                }
            }
            for j in 0..8 {
                assert_eq!(got[j], mulhrs_reference(a[j], b[j]), "{} · {}", a[j], b[j]);
                if super::super::has_ssse3() {
                    assert_eq!(native[j], got[j], "{} · {}", a[j], b[j]);
                }
            }
        }
    }

    /// The fixed-point quantisation's SSE2 `pmulhrsw` (from `2·a`) equals the definition for
    /// every Sobel sum and normalisers from 0 to the largest.
    #[test]
    fn fixed_point_pmulhrsw_is_exact() {
        if !has_sse2() {
            return;
        }
        let mut ks: [i16; 64] = core::array::from_fn(|i| (i as i16) * 487);
        ks[..6].copy_from_slice(&[0, 1, 2, 1023, 1024, 30915]);
        for k in ks {
            for s0 in (-1020i16..=1020).step_by(8) {
                let s: [i16; 8] = core::array::from_fn(|j| (s0 + j as i16).min(1020));
                let mut got = [0i16; 8];
                // SAFETY: SSE2 is available (checked above); 16-byte local arrays.
                unsafe {
                    let v = _mm_loadu_si128(s.as_ptr() as *const __m128i);
                    let (a, a2) = (_mm_slli_epi16(v, S_SHIFT), _mm_slli_epi16(v, S_SHIFT + 1));
                    let q = mulhrs_fixed::<false>(a, a2, _mm_set1_epi16(k));
                    _mm_storeu_si128(got.as_mut_ptr() as *mut __m128i, q);
                }
                for j in 0..8 {
                    assert_eq!(
                        got[j],
                        mulhrs_reference(s[j] << S_SHIFT, k),
                        "S {} K {k}",
                        s[j]
                    );
                }
            }
        }
    }

    #[target_feature(enable = "ssse3")]
    fn mulhrs_ssse3(a: __m128i, b: __m128i) -> __m128i {
        _mm_mulhrs_epi16(a, b)
    }
}
