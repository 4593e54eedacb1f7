//! Direction → nearest spiral index, exactly and fast: a cube map for any direction
//! ([`DirectionBins`]) and, for the ShoulderPitch sweep, a latitude × longitude table
//! ([`LatitudeBins`]). Both keep, where a table cell is not certain, the few candidates that can be
//! nearest and compare their f64 dot products, so the answer is always the true f64 argmax.

use grab_core::reach::spiral::{DIRECTIONS_F64, DIRECTION_COUNT};
use rayon::prelude::*;

/// Direction → nearest spiral index, by a cube map of `G × G` cells per face. A table cell whose
/// region can touch several Voronoi regions lists every candidate; the lookup compares those.
pub struct DirectionBins {
    g: usize,
    entries: Vec<u32>,
    candidates: Vec<u16>,
    /// Per direction `b`, the unit normals `(v_b − v_j)/|v_b − v_j|` of the bisector planes to every
    /// `v_j` that can share a Voronoi edge with `b` (all within twice the covering radius): a
    /// direction is nearest to `b` exactly when it is on `b`'s side of all of them.
    normals: Vec<[f64; 3]>,
    normal_offsets: Vec<usize>,
    /// Per direction, the cosine of (a hair less than) half the angle to its nearest neighbour: a
    /// unit vector at least this close (by dot product) is certainly nearest to that direction.
    pub(super) inner_cos: Vec<f64>,
}

pub(super) const AMBIGUOUS: u32 = 1 << 31;

fn face_point(face: usize, u: f64, v: f64) -> [f64; 3] {
    match face {
        0 => [1.0, u, v],
        1 => [-1.0, u, v],
        2 => [u, 1.0, v],
        3 => [u, -1.0, v],
        4 => [u, v, 1.0],
        _ => [u, v, -1.0],
    }
}

fn normalized(p: [f64; 3]) -> [f64; 3] {
    let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    [p[0] / n, p[1] / n, p[2] / n]
}

#[inline]
pub(super) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl DirectionBins {
    /// Build the table (`g` cells per face edge).
    pub fn new(g: usize) -> Self {
        let cells: Vec<(u32, Vec<u16>, f64)> = (0..6 * g * g)
            .into_par_iter()
            .map(|e| {
                let (face, iv, iu) = (e / (g * g), e / g % g, e % g);
                let uv = |i: usize| -1.0 + 2.0 * i as f64 / g as f64;
                let c = normalized(face_point(
                    face,
                    0.5 * (uv(iu) + uv(iu + 1)),
                    0.5 * (uv(iv) + uv(iv + 1)),
                ));
                // Angular radius of the table cell: its farthest corner.
                let mut r: f64 = 0.0;
                for (a, b) in [(iu, iv), (iu + 1, iv), (iu, iv + 1), (iu + 1, iv + 1)] {
                    let p = normalized(face_point(face, uv(a), uv(b)));
                    r = r.max(libm::acos(dot(p, c).min(1.0)));
                }
                let dots: Vec<f64> = DIRECTIONS_F64.iter().map(|&d| dot(d, c)).collect();
                let best = dots.iter().cloned().fold(f64::MIN, f64::max);
                let limit = libm::cos((libm::acos(best.min(1.0)) + 2.0 * r + 1e-6).min(PI));
                let cands: Vec<u16> = (0..DIRECTION_COUNT)
                    .filter(|&i| dots[i] >= limit)
                    .map(|i| i as u16)
                    .collect();
                // No point of this table cell is further than this from its nearest direction.
                let cover = libm::acos(best.min(1.0)) + r;
                if cands.len() == 1 {
                    (cands[0] as u32, Vec::new(), cover)
                } else {
                    (AMBIGUOUS, cands, cover)
                }
            })
            .collect();
        let mut entries = Vec::with_capacity(cells.len());
        let mut candidates = Vec::new();
        let covering = cells.iter().map(|c| c.2).fold(0.0, f64::max);
        for (e, c, _) in cells {
            if e == AMBIGUOUS {
                entries.push(AMBIGUOUS | ((candidates.len() as u32) << 8) | c.len() as u32);
                candidates.extend_from_slice(&c);
            } else {
                entries.push(e);
            }
        }
        // Voronoi neighbours are at most twice the covering radius apart.
        let reach = libm::cos((2.0 * covering + 1e-6).min(PI));
        let mut normals = Vec::new();
        let mut normal_offsets = vec![0];
        for b in 0..DIRECTION_COUNT {
            let vb = DIRECTIONS_F64[b];
            for (j, &vj) in DIRECTIONS_F64.iter().enumerate() {
                if j != b && dot(vb, vj) >= reach {
                    normals.push(normalized([vb[0] - vj[0], vb[1] - vj[1], vb[2] - vj[2]]));
                }
            }
            normal_offsets.push(normals.len());
        }
        let inner_cos = (0..DIRECTION_COUNT)
            .map(|i| {
                let nearest = (0..DIRECTION_COUNT)
                    .filter(|&j| j != i)
                    .map(|j| dot(DIRECTIONS_F64[i], DIRECTIONS_F64[j]))
                    .fold(f64::MIN, f64::max);
                libm::cos(0.5 * libm::acos(nearest.min(1.0)) - 1e-9)
            })
            .collect();
        DirectionBins {
            g,
            entries,
            candidates,
            normals,
            normal_offsets,
            inner_cos,
        }
    }

    /// How far a unit `d` is inside the Voronoi cell of direction `b`: the smallest distance to the
    /// cell's bisector planes, positive inside (a rotation of `d` by an angle below this keeps it
    /// nearest to `b`); negative or zero when `b` is not (certainly) the nearest. `b` past 511: −1.
    #[inline]
    pub fn margin(&self, b: usize, d: [f64; 3]) -> f64 {
        if b >= DIRECTION_COUNT {
            return -1.0;
        }
        let mut m = f64::INFINITY;
        for n in &self.normals[self.normal_offsets[b]..self.normal_offsets[b + 1]] {
            m = m.min(dot(*n, d));
        }
        m
    }

    /// Fraction of table cells that need a comparison.
    pub fn ambiguous_fraction(&self) -> f64 {
        self.entries.iter().filter(|&&e| e & AMBIGUOUS != 0).count() as f64
            / self.entries.len() as f64
    }

    /// Mean number of bisector planes per direction.
    pub fn mean_neighbours(&self) -> f64 {
        self.normals.len() as f64 / DIRECTION_COUNT as f64
    }

    /// The nearest spiral index to a non-zero `d` (any length); ties go to the lower index.
    #[inline]
    pub fn lookup(&self, d: [f64; 3]) -> usize {
        let (ax, ay, az) = (d[0].abs(), d[1].abs(), d[2].abs());
        let (face, u, v, m) = if ax >= ay && ax >= az {
            (usize::from(d[0] < 0.0), d[1], d[2], ax)
        } else if ay >= az {
            (2 + usize::from(d[1] < 0.0), d[0], d[2], ay)
        } else {
            (4 + usize::from(d[2] < 0.0), d[0], d[1], az)
        };
        let s = 0.5 * self.g as f64 / m;
        let gm = self.g - 1;
        let iu = ((u * s + 0.5 * self.g as f64) as usize).min(gm);
        let iv = ((v * s + 0.5 * self.g as f64) as usize).min(gm);
        let e = self.entries[(face * self.g + iv) * self.g + iu];
        if e & AMBIGUOUS == 0 {
            return e as usize;
        }
        let off = ((e & !AMBIGUOUS) >> 8) as usize;
        let n = (e & 0xFF) as usize;
        let mut best = 0usize;
        let mut best_dot = f64::NEG_INFINITY;
        for &i in &self.candidates[off..off + n] {
            let x = dot(DIRECTIONS_F64[i as usize], d);
            if x > best_dot {
                best_dot = x;
                best = i as usize;
            }
        }
        best
    }
}

const PI: f64 = std::f64::consts::PI;

/// Cube-map resolution of the generator's direction bins.
pub const BIN_TABLE_SIZE: usize = 128;

pub(super) const TAU: f64 = std::f64::consts::TAU;

/// Latitude rows of the generator's [`LatitudeBins`].
pub const LATITUDE_ROWS: usize = 1024;
/// Longitude buckets per row of the generator's [`LatitudeBins`] (a power of two).
pub const LONGITUDE_BUCKETS: usize = 2048;

/// How far (rad) the latitude or longitude the sweep computes for a direction may be from the true
/// one: rounding is ~1e-15, this leaves six orders of magnitude to spare.
const ANGLE_SLACK: f64 = 1e-9;

/// Direction → nearest spiral index for the ShoulderPitch sweep, without a search. ShoulderPitch
/// turns the lower arm about the torso's y axis, so along a sweep its y component (latitude) is
/// fixed and its longitude about y is the sweep's start plus the pitch angle. The table has
/// latitude rows (even in angle) × longitude buckets; a bucket holds the one direction that is
/// nearest to every point of the bucket — proven by the bucket lying inside that direction's
/// Voronoi cell with a margin — or, for buckets on a Voronoi edge, the few candidates that can be
/// nearest, which the sweep compares exactly as [`DirectionBins::lookup`] does. So a sweep looks
/// up one row once and then per sample only adds its angle and reads a bucket.
pub struct LatitudeBins {
    rows: usize,
    pub(super) cols: usize,
    /// Per bucket (row-major): a spiral index, or [`AMBIGUOUS`] | index into `candidates`.
    entries: Vec<u32>,
    /// The candidates of an ambiguous bucket, increasing, padded with the last.
    candidates: Vec<[u16; MAX_CANDIDATES]>,
}

/// Most directions that can be nearest within one bucket of [`LatitudeBins`] (at the table sizes
/// used, at most four meet near a bucket).
const MAX_CANDIDATES: usize = 4;

impl LatitudeBins {
    /// Build the table: `rows` latitude rows, `cols` longitude buckets per row (a power of two).
    pub fn new(rows: usize, cols: usize, bins: &DirectionBins) -> Self {
        assert!(rows > 0 && cols.is_power_of_two(), "table shape");
        let dphi = PI / rows as f64;
        let dlam = TAU / cols as f64;
        // Each bucket widened by the slack, and the deviation of n·x from its bilinear
        // interpolation between the corners of that (second derivatives of n·x are ≤ 1).
        let (h_phi, h_lam) = (dphi + 2.0 * ANGLE_SLACK, dlam + 2.0 * ANGLE_SLACK);
        let bow = (h_phi * h_phi + h_lam * h_lam) / 8.0 + 1e-9;
        // (cos, sin) of the low, middle and high latitude of each row and of the low, middle and
        // high longitude of each column.
        let sc = |a: f64| (libm::cos(a), libm::sin(a));
        let lat: Vec<[(f64, f64); 3]> = (0..rows)
            .map(|r| {
                let phi0 = -0.5 * PI + dphi * r as f64;
                [
                    sc(phi0 - ANGLE_SLACK),
                    sc(phi0 + 0.5 * dphi),
                    sc(phi0 + dphi + ANGLE_SLACK),
                ]
            })
            .collect();
        let lon: Vec<[(f64, f64); 3]> = (0..cols)
            .map(|q| {
                let lam = dlam * (q as f64 + 0.5);
                [sc(lam - 0.5 * h_lam), sc(lam), sc(lam + 0.5 * h_lam)]
            })
            .collect();
        // The unit vector at latitude (cos φ, sin φ) and longitude (cos λ, sin λ).
        let point = |(cp, sp): (f64, f64), (cl, sl): (f64, f64)| [cp * sl, sp, cp * cl];
        let buckets: Vec<(u32, Vec<u16>)> = (0..rows * cols)
            .into_par_iter()
            .map(|e| {
                let (r, q) = (e / cols, e % cols);
                let (la, lo) = (&lat[r], &lon[q]);
                let c = point(la[1], lo[1]);
                let b = bins.lookup(c);
                // The widened bucket is inside b's Voronoi cell when every bisector plane leaves
                // all four corners on b's side by more than the bow.
                let certain = [(0, 0), (0, 2), (2, 0), (2, 2)]
                    .iter()
                    .all(|&(i, k)| bins.margin(b, point(la[i], lo[k])) > bow);
                if certain {
                    return (b as u32, Vec::new());
                }
                // Radius (chord) of a ball around the centre that holds the widened bucket: half
                // its longitude span on the widest parallel plus half its meridian arc.
                let rho_max = if la[0].1 <= 0.0 && la[2].1 >= 0.0 {
                    1.0
                } else {
                    la[0].0.max(la[2].0)
                };
                let radius = rho_max * 0.5 * h_lam + 0.5 * h_phi;
                // Every direction that can be nearest to a point within `theta` of the centre.
                let theta = 2.0 * libm::asin((0.5 * radius).min(1.0));
                let best = libm::acos(dot(DIRECTIONS_F64[b], c).min(1.0));
                let limit = libm::cos((best + 2.0 * theta + 1e-6).min(PI));
                let cands = (0..DIRECTION_COUNT)
                    .filter(|&i| dot(DIRECTIONS_F64[i], c) >= limit)
                    .map(|i| i as u16)
                    .collect();
                (AMBIGUOUS, cands)
            })
            .collect();
        let mut entries = Vec::with_capacity(buckets.len());
        let mut candidates = Vec::new();
        for (e, c) in buckets {
            if e == AMBIGUOUS {
                assert!(
                    (2..=MAX_CANDIDATES).contains(&c.len()),
                    "a bucket with {} candidates: make the table finer",
                    c.len()
                );
                entries.push(AMBIGUOUS | candidates.len() as u32);
                candidates.push(core::array::from_fn(|k| c[k.min(c.len() - 1)]));
            } else {
                entries.push(e);
            }
        }
        LatitudeBins {
            rows,
            cols,
            entries,
            candidates,
        }
    }

    /// The row of directions whose y component is `y` (clamped to ±1).
    #[inline]
    pub fn row_of(&self, y: f64) -> usize {
        let phi = libm::asin(y.clamp(-1.0, 1.0));
        (((phi + 0.5 * PI) * (self.rows as f64 / PI)) as usize).min(self.rows - 1)
    }

    /// The buckets of row `r`.
    #[inline]
    pub(super) fn row(&self, r: usize) -> &[u32] {
        &self.entries[r * self.cols..(r + 1) * self.cols]
    }

    /// Buckets per radian of longitude.
    #[inline]
    pub(super) fn col_scale(&self) -> f64 {
        self.cols as f64 / TAU
    }

    /// The nearest direction to `d` for an ambiguous entry: the largest dot product among the
    /// candidates (increasing index, so ties go to the lower), exactly as [`DirectionBins::lookup`].
    #[inline(always)]
    pub(super) fn resolve(&self, e: u32, d: [f64; 3]) -> u32 {
        let cands = &self.candidates[(e & !AMBIGUOUS) as usize];
        let mut best = cands[0];
        let mut best_dot = dot(DIRECTIONS_F64[best as usize], d);
        for &i in &cands[1..] {
            let x = dot(DIRECTIONS_F64[i as usize], d);
            if x > best_dot {
                best_dot = x;
                best = i;
            }
        }
        best as u32
    }

    /// The nearest spiral index to a non-zero `d` of (about) unit length, through the table (what
    /// the sweep does, with the longitude from `atan2`); ties go to the lower index.
    pub fn lookup(&self, d: [f64; 3]) -> usize {
        let row = self.row(self.row_of(d[1]));
        let lam = libm::atan2(d[0], d[2]) + 2.0 * TAU;
        // ⌊λ·cols/2π⌋ (rounding at a bucket edge may give the neighbour: within the slack).
        let q = ((lam * self.col_scale() - 0.5) + ROUND_MAGIC).to_bits() as usize;
        let e = row[q & (self.cols - 1)];
        if e & AMBIGUOUS == 0 {
            e as usize
        } else {
            self.resolve(e, d) as usize
        }
    }

    /// Fraction of buckets that need a comparison.
    pub fn ambiguous_fraction(&self) -> f64 {
        self.entries.iter().filter(|&&e| e & AMBIGUOUS != 0).count() as f64
            / self.entries.len() as f64
    }

    /// Mean number of candidates of the ambiguous buckets.
    pub fn mean_candidates(&self) -> f64 {
        let distinct =
            |c: &[u16; MAX_CANDIDATES]| 1 + c.windows(2).filter(|w| w[0] != w[1]).count();
        self.candidates.iter().map(distinct).sum::<usize>() as f64
            / self.candidates.len().max(1) as f64
    }
}

/// Adding this to an f64 `x` with `|x| < 2⁵¹` leaves `x` rounded to an integer in the low
/// mantissa bits (two's complement in the low 32 bits).
pub(super) const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 · 2⁵²

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_agree_with_brute_force() {
        let bins = DirectionBins::new(32);
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..20_000 {
            let d = [rnd(), rnd(), rnd()];
            let brute = (0..DIRECTION_COUNT)
                .max_by(|&i, &j| {
                    dot(DIRECTIONS_F64[i], d)
                        .total_cmp(&dot(DIRECTIONS_F64[j], d))
                        .then(j.cmp(&i))
                })
                .unwrap();
            assert_eq!(bins.lookup(d), brute, "{d:?}");
            let unit = normalized(d);
            // The margin is positive for the nearest direction only.
            assert!(bins.margin(brute, unit) >= 0.0);
            let other = (brute + 1) % DIRECTION_COUNT;
            assert!(bins.margin(other, unit) <= 0.0);
        }
        // Face edges and corners.
        for d in [
            [1.0, 1.0, 0.0],
            [1.0, 1.0, 1.0],
            [0.0, -1.0, 1.0],
            [0.0, 0.0, -1.0],
        ] {
            let brute = (0..DIRECTION_COUNT)
                .max_by(|&i, &j| {
                    dot(DIRECTIONS_F64[i], d)
                        .total_cmp(&dot(DIRECTIONS_F64[j], d))
                        .then(j.cmp(&i))
                })
                .unwrap();
            assert_eq!(bins.lookup(d), brute);
        }
    }

    /// The nearest direction by a scan of all 512, ties to the lower index.
    fn brute(d: [f64; 3]) -> usize {
        (0..DIRECTION_COUNT)
            .max_by(|&i, &j| {
                dot(DIRECTIONS_F64[i], d)
                    .total_cmp(&dot(DIRECTIONS_F64[j], d))
                    .then(j.cmp(&i))
            })
            .unwrap()
    }

    #[test]
    fn latitude_bins_agree_with_brute_force() {
        let (_, lat) = crate::reach_gen::direction_tables();
        assert!(
            lat.ambiguous_fraction() < 0.06,
            "{}",
            lat.ambiguous_fraction()
        );
        let mut state = 777u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut probes: Vec<[f64; 3]> = Vec::new();
        // Random directions.
        for _ in 0..20_000 {
            let d = [rnd(), rnd(), rnd()];
            if dot(d, d) > 1e-6 {
                probes.push(normalized(d));
            }
        }
        // Points on Voronoi edges (exact ties in real numbers): midpoints of neighbours.
        for i in 0..DIRECTION_COUNT {
            for j in i + 1..DIRECTION_COUNT {
                let (a, b) = (DIRECTIONS_F64[i], DIRECTIONS_F64[j]);
                if dot(a, b) > 0.97 {
                    probes.push(normalized([a[0] + b[0], a[1] + b[1], a[2] + b[2]]));
                }
            }
        }
        // Bucket corners and the poles of the table (y = ±1), and a y a hair past 1.
        for r in (0..=LATITUDE_ROWS).step_by(37) {
            let phi = -0.5 * PI + PI * r as f64 / LATITUDE_ROWS as f64;
            for q in (0..LONGITUDE_BUCKETS).step_by(53) {
                let lam = TAU * q as f64 / LONGITUDE_BUCKETS as f64;
                probes.push([
                    libm::cos(phi) * libm::sin(lam),
                    libm::sin(phi),
                    libm::cos(phi) * libm::cos(lam),
                ]);
            }
        }
        probes.extend([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [1e-17, 1.0 + 2e-16, 0.0]]);
        for d in probes {
            assert_eq!(lat.lookup(d), brute(d), "{d:?}");
        }
    }

    #[test]
    fn rows_cover_the_sphere() {
        let (_, lat) = crate::reach_gen::direction_tables();
        assert_eq!(lat.row_of(-1.0), 0);
        assert_eq!(lat.row_of(-2.0), 0);
        assert_eq!(lat.row_of(1.0), LATITUDE_ROWS - 1);
        assert_eq!(lat.row_of(f64::INFINITY), LATITUDE_ROWS - 1);
        assert_eq!(lat.row_of(0.0), LATITUDE_ROWS / 2);
        // Rows are even in latitude angle.
        let r = lat.row_of(libm::sin(0.25 * PI + 1e-6));
        assert_eq!(r, 3 * LATITUDE_ROWS / 4);
        assert!(lat.mean_candidates() >= 2.0 && lat.mean_candidates() <= 4.0);
    }
}
