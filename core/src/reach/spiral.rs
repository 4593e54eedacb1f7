//! The 512 lower-arm directions of the map: the spiral points of Saff & Kuijlaars, and the
//! direction → nearest index lookup.
//!
//! Point `k` (0-based, `N = 512`) has height `h_k = −1 + 2k/(N−1)` and longitude
//! `φ_k = φ_{k−1} + 3.6/√N · 1/√(1 − h_k²)` (mod 2π), with `φ_0 = φ_{N−1} = 0` ("Distributing many
//! points on a sphere", Math. Intelligencer 19, 1997). The table is computed at compile time in
//! f64 by the `const fn`s below, so it is the same on every target; heights grow with the index.
//!
//! The lookup needs no scan of all 512: the height of a unit vector changes no faster than the
//! vector itself (`|z − z'| ≤ |v − v'|`), so starting at the index of the query's own height and
//! widening the window until the height gap exceeds the best chord found proves the nearest point
//! after ~50 dot products.

use glam::Vec3;

/// Number of directions.
pub const DIRECTION_COUNT: usize = 512;

const N: usize = DIRECTION_COUNT;
const PI: f64 = core::f64::consts::PI;
const TAU: f64 = core::f64::consts::TAU;

/// √x for `x ≥ 0` (Newton from the halved-exponent guess, exact to the last bits).
const fn const_sqrt(x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let mut y = f64::from_bits((x.to_bits() >> 1) + (1023u64 << 51));
    let mut i = 0;
    while i < 8 {
        y = 0.5 * (y + x / y);
        i += 1;
    }
    y
}

/// `(sin x, cos x)` for `x ∈ [0, 2π)`: reduced to `[−π/4, π/4]` and Taylor series to 1e-17.
const fn const_sin_cos(x: f64) -> (f64, f64) {
    // Quadrant q: x = q·π/2 + r, |r| ≤ π/4.
    let q = ((x / (PI / 2.0)) + 0.5) as i64; // x ≥ 0, so truncation is floor
    let r = x - q as f64 * (PI / 2.0);
    let r2 = r * r;
    // Taylor series of sin and cos.
    let mut s = r;
    let mut c = 1.0;
    let mut ts = r;
    let mut tc = 1.0;
    let mut k = 1;
    while k < 14 {
        ts = -ts * r2 / ((2 * k) as f64 * (2 * k + 1) as f64);
        tc = -tc * r2 / ((2 * k - 1) as f64 * (2 * k) as f64);
        s += ts;
        c += tc;
        k += 1;
    }
    match q & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

const fn spiral() -> [[f64; 3]; N] {
    let mut out = [[0.0; 3]; N];
    let mut phi = 0.0;
    let mut k = 0;
    while k < N {
        let h = -1.0 + 2.0 * k as f64 / (N - 1) as f64;
        let rho = const_sqrt(1.0 - h * h);
        if k == 0 || k == N - 1 {
            phi = 0.0;
        } else {
            phi += 3.6 / const_sqrt(N as f64) / rho;
            while phi >= TAU {
                phi -= TAU;
            }
        }
        let (s, c) = const_sin_cos(phi);
        out[k] = [rho * c, rho * s, h];
        k += 1;
    }
    out
}

const SPIRAL_F64: [[f64; 3]; N] = spiral();

const fn to_f32() -> [Vec3; N] {
    let mut out = [Vec3::ZERO; N];
    let mut k = 0;
    while k < N {
        let p = SPIRAL_F64[k];
        out[k] = Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32);
        k += 1;
    }
    out
}

/// How many other directions [`NEAREST_OTHERS`] lists per direction.
pub const NEAR_COUNT: usize = 24;

/// Per direction, the [`NEAR_COUNT`] other directions nearest to it (nearest first), and a radius
/// (a chord) within which every other direction is listed: the chord to the next nearest,
/// shrunk by 0.1 % for the f32 table's rounding. Computed at compile time in f64.
const fn nearest_others() -> ([[u16; NEAR_COUNT]; N], [f32; N]) {
    let mut lists = [[0u16; NEAR_COUNT]; N];
    let mut radius = [0f32; N];
    let mut i = 0;
    while i < N {
        // The NEAR_COUNT + 1 smallest squared chords, increasing, by insertion.
        let mut d2 = [f64::INFINITY; NEAR_COUNT + 1];
        let mut idx = [0u16; NEAR_COUNT + 1];
        let a = SPIRAL_F64[i];
        let mut j = 0;
        while j < N {
            let b = SPIRAL_F64[j];
            let e = (a[0] - b[0]) * (a[0] - b[0])
                + (a[1] - b[1]) * (a[1] - b[1])
                + (a[2] - b[2]) * (a[2] - b[2]);
            if j != i && e < d2[NEAR_COUNT] {
                let mut p = NEAR_COUNT;
                while p > 0 && d2[p - 1] > e {
                    d2[p] = d2[p - 1];
                    idx[p] = idx[p - 1];
                    p -= 1;
                }
                d2[p] = e;
                idx[p] = j as u16;
            }
            j += 1;
        }
        let mut k = 0;
        while k < NEAR_COUNT {
            lists[i][k] = idx[k];
            k += 1;
        }
        radius[i] = (const_sqrt(d2[NEAR_COUNT]) * 0.999) as f32;
        i += 1;
    }
    (lists, radius)
}

const NEAREST_OTHERS_AND_RADIUS: ([[u16; NEAR_COUNT]; N], [f32; N]) = nearest_others();

/// Per direction, the [`NEAR_COUNT`] other directions nearest to it, nearest first.
pub static NEAREST_OTHERS: [[u16; NEAR_COUNT]; N] = NEAREST_OTHERS_AND_RADIUS.0;

/// Per direction, a chord within which every other direction is in its [`NEAREST_OTHERS`] list.
pub static NEAREST_OTHERS_RADIUS: [f32; N] = NEAREST_OTHERS_AND_RADIUS.1;

const fn nearest_others_masks() -> [[u64; 8]; N] {
    let mut out = [[0u64; 8]; N];
    let mut i = 0;
    while i < N {
        let mut k = 0;
        while k < NEAR_COUNT {
            let j = NEAREST_OTHERS_AND_RADIUS.0[i][k] as usize;
            out[i][j / 64] |= 1 << (j % 64);
            k += 1;
        }
        i += 1;
    }
    out
}

/// The chord from direction `i` to entry `k` of its list, in f64, shrunk by 0.1 %.
const fn listed_chord(i: usize, k: usize) -> f64 {
    let a = SPIRAL_F64[i];
    let b = SPIRAL_F64[NEAREST_OTHERS_AND_RADIUS.0[i][k] as usize];
    let e = (a[0] - b[0]) * (a[0] - b[0])
        + (a[1] - b[1]) * (a[1] - b[1])
        + (a[2] - b[2]) * (a[2] - b[2]);
    const_sqrt(e) * 0.999
}

const fn nearest_others_chords() -> [[f32; NEAR_COUNT]; N] {
    let mut out = [[0f32; NEAR_COUNT]; N];
    let mut i = 0;
    while i < N {
        let mut k = 0;
        while k < NEAR_COUNT {
            out[i][k] = listed_chord(i, k) as f32;
            k += 1;
        }
        i += 1;
    }
    out
}

/// Per direction, the chord to each direction of its [`NEAREST_OTHERS`] list (so not
/// decreasing), shrunk by 0.1 % for the f32 table's rounding: a lower bound of each chord.
pub static NEAREST_OTHERS_CHORD: [[f32; NEAR_COUNT]; N] = nearest_others_chords();

/// `((r − 1e-4) / 2)²` of a chord `r` in f64 (0 for `r ≤ 1e-4`), rounded down to f32: the
/// largest squared chord `c²` for which `2c + 1e-4 ≤ r` still holds.
const fn half_reach_sq(r: f64) -> f32 {
    let t = if r > 1e-4 { (r - 1e-4) * 0.5 } else { 0.0 };
    // Shrunk by 1e-6 so that the f32 rounding cannot raise it.
    (t * t * (1.0 - 1e-6)) as f32
}

const fn nearest_others_half_reach_sq() -> ([[f32; NEAR_COUNT]; N], [f32; N]) {
    let mut lists = [[0f32; NEAR_COUNT]; N];
    let mut radius = [0f32; N];
    let mut i = 0;
    while i < N {
        let mut k = 0;
        while k < NEAR_COUNT {
            lists[i][k] = half_reach_sq(listed_chord(i, k));
            k += 1;
        }
        radius[i] = half_reach_sq(NEAREST_OTHERS_AND_RADIUS.1[i] as f64);
        i += 1;
    }
    (lists, radius)
}

const NEAREST_OTHERS_HALF_REACH_SQ_AND_RADIUS: ([[f32; NEAR_COUNT]; N], [f32; N]) =
    nearest_others_half_reach_sq();

/// Per direction `s` and entry `k` of its [`NEAREST_OTHERS`] list, the largest `c²` for which
/// that entry lies at least `2c + 1e-4` from `s` (from the chord lower bound
/// [`NEAREST_OTHERS_CHORD`]; not decreasing along a list). A lookup whose best candidate `s` lies
/// at chord `c` from the query compares `c²` with it instead of taking a square root: once
/// `c² ≤` the entry's value, no later entry can be nearer to the query than `s`.
pub static NEAREST_OTHERS_HALF_REACH_SQ: [[f32; NEAR_COUNT]; N] =
    NEAREST_OTHERS_HALF_REACH_SQ_AND_RADIUS.0;

/// Per direction, the same for [`NEAREST_OTHERS_RADIUS`]: while `c²` is below it, `2c + 1e-4`
/// stays inside the radius, so the list holds every direction that could be nearer.
pub static NEAREST_OTHERS_RADIUS_HALF_REACH_SQ: [f32; N] =
    NEAREST_OTHERS_HALF_REACH_SQ_AND_RADIUS.1;

/// [`NEAREST_OTHERS`] as sets (bit `j` of word `j / 64`), to intersect with a cell's set.
pub static NEAREST_OTHERS_MASK: [[u64; 8]; N] = nearest_others_masks();

/// The 512 unit directions, by increasing z.
pub static DIRECTIONS: [Vec3; N] = to_f32();

/// The directions in f64 (what offline tools bin with).
pub static DIRECTIONS_F64: [[f64; 3]; N] = SPIRAL_F64;

/// Direction `i` (`i < 512`), `None` past the end.
pub fn direction(i: usize) -> Option<Vec3> {
    DIRECTIONS.get(i).copied()
}

/// The index of the spiral direction nearest to `v` (any non-zero finite length), `None` for zero
/// or non-finite `v`. Ties go to the lower index.
///
/// ```
/// use grab_core::reach::spiral::{nearest, DIRECTIONS};
/// use glam::Vec3;
/// assert_eq!(nearest(DIRECTIONS[300] * 2.0), Some(300));
/// assert_eq!(nearest(Vec3::new(0.0, 0.0, -1.0)), Some(0));
/// assert_eq!(nearest(Vec3::ZERO), None);
/// ```
pub fn nearest(v: Vec3) -> Option<usize> {
    let n = v.length();
    if !(n.is_finite() && n > 1e-20) {
        return None;
    }
    let v = v / n;
    let start = (((v.z + 1.0) * 0.5 * (N - 1) as f32 + 0.5) as usize).min(N - 1);
    let mut best = start;
    let mut best_dot = DIRECTIONS[start].dot(v);
    let (mut up, mut down) = (start + 1, start as isize - 1);
    let (mut up_open, mut down_open) = (true, true);
    while up_open || down_open {
        // Squared chord to the best so far, with a little slack for rounding.
        let bound = 2.0 - 2.0 * best_dot + 1e-6;
        if up_open {
            if up >= N || {
                let dz = DIRECTIONS[up].z - v.z;
                dz * dz > bound
            } {
                up_open = false;
            } else {
                let d = DIRECTIONS[up].dot(v);
                if d > best_dot {
                    best_dot = d;
                    best = up;
                }
                up += 1;
            }
        }
        if down_open {
            if down < 0 || {
                let dz = DIRECTIONS[down as usize].z - v.z;
                dz * dz > bound
            } {
                down_open = false;
            } else {
                let i = down as usize;
                let d = DIRECTIONS[i].dot(v);
                if d > best_dot || (d == best_dot && i < best) {
                    best_dot = d;
                    best = i;
                }
                down -= 1;
            }
        }
    }
    Some(best)
}

/// [`nearest`] by scanning all 512 (the reference the fast lookup is tested against).
pub fn nearest_brute_force(v: Vec3) -> Option<usize> {
    let n = v.length();
    if !(n.is_finite() && n > 1e-20) {
        return None;
    }
    let v = v / n;
    let mut best = 0;
    let mut best_dot = f32::NEG_INFINITY;
    for (i, d) in DIRECTIONS.iter().enumerate() {
        let x = d.dot(v);
        if x > best_dot {
            best_dot = x;
            best = i;
        }
    }
    Some(best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn half_reach_squares_keep_twice_their_root_plus_margin_inside_the_chord() {
        // `c² ≤ T` must imply `2c + 1e-4 ≤ chord` (the lookup's stop and radius tests), and T must
        // be close to the largest such value, or the lookup would scan more than it needs.
        let check = |t: f32, chord: f32, what: &str| {
            let c = (t as f64).sqrt();
            assert!(
                2.0 * c + 1e-4 <= chord as f64,
                "{what}: T {t} chord {chord}"
            );
            let tight = ((chord as f64 - 1e-4) / 2.0).powi(2);
            assert!(
                t as f64 >= 0.999 * tight,
                "{what}: T {t} loose for chord {chord}"
            );
        };
        for i in 0..N {
            let t = &NEAREST_OTHERS_HALF_REACH_SQ[i];
            for k in 0..NEAR_COUNT {
                check(t[k], NEAREST_OTHERS_CHORD[i][k], &std::format!("{i} {k}"));
                if k > 0 {
                    assert!(t[k] >= t[k - 1], "{i} {k}: not sorted");
                }
            }
            check(
                NEAREST_OTHERS_RADIUS_HALF_REACH_SQ[i],
                NEAREST_OTHERS_RADIUS[i],
                &std::format!("radius {i}"),
            );
        }
    }

    #[test]
    fn nearest_others_chords_are_sorted_lower_bounds_at_least_0_08() {
        // The hinted lookup stops at the first listed direction at or beyond twice its chord to
        // the query, and relies on the spacing for its rounding margin.
        for i in 0..N {
            let chords = &NEAREST_OTHERS_CHORD[i];
            for k in 0..NEAR_COUNT {
                let j = NEAREST_OTHERS[i][k] as usize;
                let exact = (DIRECTIONS[i] - DIRECTIONS[j]).length();
                assert!(chords[k] <= exact, "{i} {k}: {} > {exact}", chords[k]);
                assert!(chords[k] >= 0.998 * exact, "{i} {k}");
                assert!(chords[k] >= 0.08, "{i} {k}: {}", chords[k]);
                if k > 0 {
                    assert!(chords[k] >= chords[k - 1], "{i} {k}");
                }
            }
            assert!(chords[NEAR_COUNT - 1] <= NEAREST_OTHERS_RADIUS[i] * 1.001 + 1e-6);
        }
    }

    #[test]
    fn nearest_others_lists_every_direction_within_its_radius() {
        for i in 0..N {
            let list = &NEAREST_OTHERS[i];
            let r = NEAREST_OTHERS_RADIUS[i];
            assert!(r > 0.3, "{i}: {r}");
            let mut last = 0.0;
            let mask = NEAREST_OTHERS_MASK[i];
            assert_eq!(
                mask.iter().map(|w| w.count_ones()).sum::<u32>(),
                NEAR_COUNT as u32
            );
            for &j in list {
                assert!(mask[j as usize / 64] >> (j % 64) & 1 == 1);
                let c = (DIRECTIONS[j as usize] - DIRECTIONS[i]).length();
                assert!(
                    j as usize != i && c + 1e-6 >= last,
                    "{i}: not nearest first"
                );
                last = c;
            }
            for j in 0..N {
                let c = (DIRECTIONS[j] - DIRECTIONS[i]).length();
                if j != i && c < r {
                    assert!(
                        list.contains(&(j as u16)),
                        "{i}: {j} at {c} < {r} not listed"
                    );
                }
            }
        }
    }

    #[test]
    fn table_matches_libm() {
        let mut phi = 0.0f64;
        for k in 0..N {
            let h = -1.0 + 2.0 * k as f64 / (N - 1) as f64;
            let theta = libm::acos(h);
            if k == 0 || k == N - 1 {
                phi = 0.0;
            } else {
                phi = libm::fmod(
                    phi + 3.6 / libm::sqrt(N as f64) / libm::sqrt(1.0 - h * h),
                    TAU,
                );
            }
            let want = [
                libm::sin(theta) * libm::cos(phi),
                libm::sin(theta) * libm::sin(phi),
                h,
            ];
            for a in 0..3 {
                assert!((SPIRAL_F64[k][a] - want[a]).abs() < 1e-12, "k={k}");
            }
            assert!((DIRECTIONS[k].length() - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn spread_is_even() {
        // Every direction's nearest neighbour is 6–12° away (area per point: 80.6 deg²).
        for i in 0..N {
            let mut best = -1.0f32;
            for j in 0..N {
                if i != j {
                    best = best.max(DIRECTIONS[i].dot(DIRECTIONS[j]));
                }
            }
            let deg = libm::acosf(best.min(1.0)).to_degrees();
            assert!(
                (5.0..12.0).contains(&deg),
                "point {i}: nearest neighbour {deg}°"
            );
        }
    }

    #[test]
    fn every_table_point_is_its_own_nearest() {
        for i in 0..N {
            assert_eq!(nearest(DIRECTIONS[i]), Some(i));
        }
        assert_eq!(nearest(Vec3::splat(f32::NAN)), None);
        assert_eq!(nearest(Vec3::new(f32::INFINITY, 0.0, 0.0)), None);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        #[test]
        fn fast_lookup_agrees_with_brute_force(v in proptest::array::uniform3(-1.0f32..1.0)) {
            let v = Vec3::from_array(v);
            prop_assume!(v.length() > 1e-3);
            let fast = nearest(v).unwrap();
            let slow = nearest_brute_force(v).unwrap();
            let vn = v.normalize();
            // Equal, or an exact tie in f32.
            prop_assert!(fast == slow || DIRECTIONS[fast].dot(vn) == DIRECTIONS[slow].dot(vn),
                "fast {fast} slow {slow}");
        }
    }
}
