//! The scalar reference kernels: plain Rust, one pixel or shift at a time. The SIMD kernels must
//! produce exactly these bytes and sums; the operations (and their order, for the floats) are the
//! ones the SIMD code performs lane by lane.

use super::{response_term, HRow, PreparedPoint};

/// `128·√2`: `round(128·c)` with `c = √2·S/√D` is `S·(K·D^−½)` rounded.
pub const K_SCALE: f32 = 181.019_34;

/// Magic constant of the bit-level initial guess of `1/√d` (Moroz et al. 2016, "InvSqrt" with
/// a modified Newton step: maximum relative error 6.5·10⁻⁴ after one step, 2.7× better than
/// the classic `0x5f3759df` with the plain step, at the same cost).
pub const RSQRT_MAGIC: i32 = 0x5F1F_FFF9;
/// The modified Newton step is `y·(RSQRT_C − (RSQRT_H·d)·y²)`.
pub const RSQRT_H: f32 = 0.703_952_25;
/// See [`RSQRT_H`]: `0.703952253 · 2.38924456`.
pub const RSQRT_C: f32 = 1.681_914_1;

/// [`K_SCALE`]` · `[`RSQRT_H`]: the Newton step's constants with the scale folded in.
pub const RSQRT_KH: f32 = K_SCALE * RSQRT_H;
/// [`K_SCALE`]` · `[`RSQRT_C`].
pub const RSQRT_KC: f32 = K_SCALE * RSQRT_C;

/// `128·√2 / √d` for `d ≥ 1` from the bit-level guess of `1/√d` and one modified Newton step
/// with the scale folded into its constants, using only IEEE-exact operations in a fixed order
/// so every SIMD kernel reproduces it bit for bit (hardware `rsqrtps` differs between CPU
/// vendors). Relative error below 6.6·10⁻⁴, i.e. at most 0.085 of a CNS byte step. (A second
/// step would make the bytes correctly rounded in all but rare cases, at 4 more float operations
/// per 8 pixels: 13 % of the AVX2 kernel's time.)
#[inline]
pub fn scaled_rsqrt(d: f32) -> f32 {
    rsqrt_step(d, RSQRT_KH, RSQRT_KC)
}

/// The guess and Newton step of [`scaled_rsqrt`] with the constants `kh`, `kc` (the SIMD
/// kernels fold powers of two into them: scaling both by `2ᵉ` scales every rounded
/// intermediate, hence the result, by exactly `2ᵉ`).
#[inline]
pub fn rsqrt_step(d: f32, kh: f32, kc: f32) -> f32 {
    let h = kh * d;
    let y = f32::from_bits((RSQRT_MAGIC - ((d.to_bits() >> 1) as i32)) as u32);
    y * (kc - h * (y * y))
}

/// Smallest regulariser `256σ²` (σ = 0.75) for which the CNS bytes are quantised in 16-bit fixed
/// point ([`fixed_k`], [`quantize_fixed`]); below it (σ from [`crate::vision::cns::CnsConfig`]'s
/// 1/16 up) the normaliser can exceed 16 bits and the bytes come from the float [`quantize`].
///
/// Why 0.75: `D ≥ 256σ²`, so `K ≤ 2¹¹·128·√2·(1 + 6.6·10⁻⁴)/(16σ) = 30915` fits `i16` (σ ≥ 0.71
/// would do).
pub const FIXED_MIN_REG: f32 = 144.0;

/// `p`: the fixed-point product takes the Sobel sums as `2ᵖ·S` (`|S| ≤ 1020`, so `|2ᵖ·S| ≤
/// 16320` fits `i16`).
pub const FIXED_S_SHIFT: u32 = 4;

/// `2¹⁵⁻ᵖ`: the fixed-point normaliser is `K = round(2¹⁵⁻ᵖ·k)`, so `(2ᵖ·S·K) / 2¹⁵ ≈ S·k`.
pub const FIXED_K_SCALE: f32 = (1 << (15 - FIXED_S_SHIFT)) as f32;

/// [`RSQRT_KH`]` · `[`FIXED_K_SCALE`]: [`fixed_k`]'s Newton constants (exact: a power of two).
pub const RSQRT_KH_FIXED: f32 = RSQRT_KH * FIXED_K_SCALE;
/// [`RSQRT_KC`]` · `[`FIXED_K_SCALE`].
pub const RSQRT_KC_FIXED: f32 = RSQRT_KC * FIXED_K_SCALE;

/// Whether the regulariser `reg = 256σ²` selects the fixed-point quantisation (every kernel asks
/// this once per call, so all of them quantise alike).
#[inline]
pub fn fixed_point(reg: f32) -> bool {
    reg >= FIXED_MIN_REG
}

/// The fixed-point normaliser `K = round(2¹⁵⁻ᵖ·`[`scaled_rsqrt`]`(d))` (ties to even, as
/// `cvtps2dq`), for `d ≥ `[`FIXED_MIN_REG`]: at most 30915 (see there).
#[inline]
pub fn fixed_k(d: f32) -> i32 {
    round_ties_even(rsqrt_step(d, RSQRT_KH_FIXED, RSQRT_KC_FIXED))
}

/// The CNS byte of a Sobel value `s` (`|s| ≤ 1020`) with the fixed-point normaliser `k`
/// ([`fixed_k`]): `q = (2ᵖ·s·k + 2¹⁴) >> 15` (arithmetic shift: `pmulhrsw`), then `q + 128`
/// clamped to 0..=255 as the saturating packs do.
///
/// Error against the exact `128·√2·s/√d` before the final rounding: rounding `K` moves `q` by at
/// most `|s|·2ᵖ·0.5/2¹⁵ ≤ 0.25`, the reciprocal square root by at most `128·6.6·10⁻⁴ = 0.085`
/// (`|cns| ≤ 1`), so each byte is within `0.5 + 0.34 < 1` of `128 + 128·cns` (the float
/// [`quantize`]: `0.5 + 0.085`; the slack buys a 16-bit multiply instead of float conversions).
#[inline]
pub fn quantize_fixed(s: i32, k: i32) -> u8 {
    let q = ((s << FIXED_S_SHIFT) * k + (1 << 14)) >> 15;
    (q + 128).clamp(0, 255) as u8
}

/// Round to the nearest integer, ties to even — what `cvtps2dq` does in the default rounding
/// mode — with integer steps only, so x87 (i586) extended precision cannot change it.
/// For `|v| < 2³¹`.
#[inline]
pub fn round_ties_even(v: f32) -> i32 {
    let t = v as i32; // toward zero
    let f = v - t as f32; // exact
    let odd = t & 1 != 0;
    if f > 0.5 || (f == 0.5 && odd) {
        t + 1
    } else if f < -0.5 || (f == -0.5 && odd) {
        t - 1
    } else {
        t
    }
}

/// The quantised CNS byte of a Sobel value `s` with `k =` [`scaled_rsqrt`]`(D)`:
/// `round(s·k) + 128` (ties to even), clamped to 0..=255 as the saturating packs do. Used for
/// regularisers below [`FIXED_MIN_REG`].
#[inline]
pub fn quantize(s: i32, k: f32) -> u8 {
    (round_ties_even((s as f32) * k) + 128).clamp(0, 255) as u8
}

/// The CNS of one pixel from its vertical-pass sums: `sx`, `sy` (Sobel), `mx = M∗X`,
/// `mx2 = M∗X²`, `reg = 256σ²`. Returns the two bytes (x, y): fixed-point quantised for
/// `reg ≥ `[`FIXED_MIN_REG`], float-quantised below.
#[inline]
pub fn cns_pixel(sx: i32, sy: i32, mx: i32, mx2: i32, reg: f32) -> [u8; 2] {
    // 16·(M∗X²) − (M∗X)² is 256× a weighted variance: ≥ 0 and below 2²⁴, exact in i32 and f32.
    cns_bytes(sx, sy, (16 * mx2 - mx * mx) as f32 + reg, reg)
}

/// The float stages of [`cns_pixel`]: the two bytes of the Sobel sums `sx`, `sy` with the
/// denominator `d = D + reg` (`d ≥ reg`; `|sx|, |sy| ≤ 1020` for the fixed point).
#[inline]
pub fn cns_bytes(sx: i32, sy: i32, d: f32, reg: f32) -> [u8; 2] {
    if fixed_point(reg) {
        let k = fixed_k(d);
        [quantize_fixed(sx, k), quantize_fixed(sy, k)]
    } else {
        let k = scaled_rsqrt(d);
        [quantize(sx, k), quantize(sy, k)]
    }
}

/// Horizontal pass, columns `x0 .. x0 + n` (see [`super::hpass`]).
pub fn hpass(src: &[u8], x0: usize, n: usize, out: &mut HRow) {
    for i in 0..n {
        let x = x0 + i;
        let (a, b, c) = (src[x - 1] as i32, src[x] as i32, src[x + 1] as i32);
        out.h121[i] = (a + 2 * b + c) as i16;
        out.hdiff[i] = (c - a) as i16;
        out.hsq[i] = a * a + 2 * b * b + c * c;
    }
}

/// Vertical pass of `n` pixels (see [`super::vpass`]).
pub fn vpass(rows: [&HRow; 3], n: usize, reg: f32, out: &mut [u8]) {
    let [r0, r1, r2] = rows;
    for i in 0..n {
        let sx = r0.hdiff[i] as i32 + 2 * r1.hdiff[i] as i32 + r2.hdiff[i] as i32;
        let sy = r2.h121[i] as i32 - r0.h121[i] as i32;
        let mx = r0.h121[i] as i32 + 2 * r1.h121[i] as i32 + r2.h121[i] as i32;
        let mx2 = r0.hsq[i] + 2 * r1.hsq[i] + r2.hsq[i];
        let px = cns_pixel(sx, sy, mx, mx2, reg);
        out[2 * i] = px[0];
        out[2 * i + 1] = px[1];
    }
}

/// Add the response terms of every point for the `B × B` shifts to `sums[dy·B + dx]`.
/// Every block must lie inside `data` (the dispatcher checks).
pub fn accumulate<const B: usize>(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    base: usize,
    sums: &mut [u32],
) {
    for p in pts {
        let (nx, ny) = p.nx_ny();
        for dy in 0..B {
            let row = &data[base + p.offset + dy * stride..][..2 * B];
            for dx in 0..B {
                sums[dy * B + dx] += response_term(row[2 * dx], row[2 * dx + 1], nx, ny);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaled_rsqrt_is_accurate_over_the_cns_range() {
        let mut d = 1.0f32;
        while d < 3.0e8 {
            let want = 128.0 * core::f64::consts::SQRT_2 / libm::sqrt(d as f64);
            let got = scaled_rsqrt(d) as f64;
            assert!(
                ((got - want) / want).abs() < 6.6e-4,
                "d={d}: {got} vs {want}"
            );
            d *= 1.37;
        }
    }

    #[test]
    fn k_scale_is_128_sqrt2() {
        assert!((K_SCALE as f64 - 128.0 * core::f64::consts::SQRT_2).abs() < 1e-4);
    }

    #[test]
    fn quantize_rounds_and_clamps() {
        assert_eq!(quantize(0, 1.0), 128);
        assert_eq!(quantize(10, 0.5), 133);
        assert_eq!(quantize(-10, 0.5), 123);
        assert_eq!(quantize(5, 0.5), 130); // 2.5 → 2
        assert_eq!(quantize(7, 0.5), 132); // 3.5 → 4
        assert_eq!(quantize(-7, 0.5), 124);
        assert_eq!(quantize(1000, 1.0), 255);
        assert_eq!(quantize(-1000, 1.0), 0);
    }

    #[test]
    fn quantize_fixed_rounds_half_up_and_clamps() {
        assert_eq!(quantize_fixed(0, 30915), 128);
        // 16·1·1024 = 2¹⁴: exactly one half rounds up, as pmulhrsw does.
        assert_eq!(quantize_fixed(1, 1024), 129);
        assert_eq!(quantize_fixed(1, 1023), 128);
        // The shift is arithmetic: −½ rounds up to 0, just below it goes to −1.
        assert_eq!(quantize_fixed(-1, 1024), 128);
        assert_eq!(quantize_fixed(-1, 1025), 127);
        assert_eq!(quantize_fixed(10, 2048 / 2), 128 + 5);
        assert_eq!(quantize_fixed(-10, 2048 / 2), 128 - 5);
        assert_eq!(quantize_fixed(1020, 30915), 255);
        assert_eq!(quantize_fixed(-1020, 30915), 0);
        assert_eq!(quantize_fixed(-1020, 256), 1); // q = −127 exactly
        assert_eq!(quantize_fixed(-1020, 257), 0); // q = −127.496 → −128
        assert_eq!(quantize_fixed(1020, 255), 255); // q = 127.5 → 127
        assert_eq!(quantize_fixed(1020, 256), 255); // q = 128, clamped
    }

    /// The fixed-point bytes stay within one step of the exact CNS over the whole range of `D`
    /// from the smallest fixed-point regulariser up, for every Sobel value a pixel with that `D`
    /// can have (`2·S² ≤ D`: `|cns| ≤ 1`), and `K` fits 16 bits.
    #[test]
    fn fixed_point_bytes_are_within_the_error_bound() {
        let mut d = FIXED_MIN_REG;
        let mut worst = 0.0f64;
        while d < 4_161_600.0 + 16_646_400.0 {
            let k = fixed_k(d);
            assert!((0..=i16::MAX as i32).contains(&k), "d={d}: K = {k}");
            let s_max = libm::sqrt(d as f64 / 2.0).min(1020.0) as i32;
            for s in (-s_max..=s_max)
                .step_by(((s_max / 300) as usize).max(1))
                .chain([s_max])
            {
                let exact = 128.0 * core::f64::consts::SQRT_2 * s as f64 / libm::sqrt(d as f64);
                let got = quantize_fixed(s, k) as f64 - 128.0;
                let err = (got - exact.clamp(-128.0, 127.0)).abs();
                worst = worst.max(err);
                assert!(err <= 0.5 + 0.25 + 0.085, "d={d} s={s}: {got} vs {exact}");
            }
            d = d * 1.01 + 0.37;
        }
        // The bound is not vacuous: the rounding alone reaches almost ½.
        assert!(worst > 0.5, "{worst}");
        // At the smallest fixed-point regulariser K is largest, as the bound says.
        assert!(fixed_k(FIXED_MIN_REG) <= 30915);
    }

    /// The folded constants give `2¹¹·scaled_rsqrt(d)` bit for bit.
    #[test]
    fn folded_constants_scale_exactly() {
        let mut d = 1.0f32;
        while d < 3.0e8 {
            assert_eq!(
                rsqrt_step(d, RSQRT_KH_FIXED, RSQRT_KC_FIXED),
                FIXED_K_SCALE * scaled_rsqrt(d),
                "{d}"
            );
            d = d * 1.013 + 0.11;
        }
    }

    #[test]
    fn round_ties_even_matches_the_definition() {
        for (v, r) in [
            (0.0, 0),
            (0.49, 0),
            (0.5, 0),
            (0.51, 1),
            (1.5, 2),
            (2.5, 2),
            (-0.5, 0),
            (-1.5, -2),
            (-2.5, -2),
            (-2.51, -3),
            (127.5, 128),
            (-128.5, -128),
            (1e6 + 0.5, 1_000_000),
        ] {
            assert_eq!(round_ties_even(v), r, "{v}");
        }
    }
}
