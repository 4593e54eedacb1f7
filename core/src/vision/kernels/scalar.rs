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
    let h = RSQRT_KH * d;
    let y = f32::from_bits((RSQRT_MAGIC - ((d.to_bits() >> 1) as i32)) as u32);
    y * (RSQRT_KC - h * (y * y))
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
/// `round(s·k) + 128` (ties to even), clamped to 0..=255 as the saturating packs do.
#[inline]
pub fn quantize(s: i32, k: f32) -> u8 {
    (round_ties_even((s as f32) * k) + 128).clamp(0, 255) as u8
}

/// The CNS of one pixel from its vertical-pass sums: `sx`, `sy` (Sobel), `mx = M∗X`,
/// `mx2 = M∗X²`, `reg = 256σ²`. Returns the two bytes (x, y).
#[inline]
pub fn cns_pixel(sx: i32, sy: i32, mx: i32, mx2: i32, reg: f32) -> [u8; 2] {
    // 16·(M∗X²) − (M∗X)² is 256× a weighted variance: ≥ 0 and below 2²⁴, exact in i32 and f32.
    let d = (16 * mx2 - mx * mx) as f32 + reg;
    let k = scaled_rsqrt(d);
    [quantize(sx, k), quantize(sy, k)]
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
