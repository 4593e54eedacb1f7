//! The offline generator of the reachability map (`grab reach build`).
//!
//! Forward kinematics at every `step` (default 0.5°) of the four position joints of an arm within
//! their limits — ≈7.5·10⁹ configurations at 0.5° — marks the cell of the palm and the direction
//! bin of the lower arm. To be fast the forward kinematics is incremental: the joint angles are
//! sampled once into sine/cosine tables, and for each (ShoulderRoll, ElbowYaw, ElbowRoll) the palm
//! and lower-arm direction *before* ShoulderPitch are computed once; the innermost loop over
//! ShoulderPitch is then a rotation about y (four multiply-adds each for palm and direction, whose
//! y components and hence the cell's y index stay fixed), a cell index and a direction bin from a
//! cube-map table that is exact (ambiguous table cells keep the few candidates that can be nearest).
//!
//! Work is spread over all cores with rayon; every worker fills its own bit map and the maps are
//! OR-ed, so the bytes do not depend on the number of threads or the order of work. All arithmetic
//! is IEEE f64 with sines and cosines from the `libm` crate (not the platform's), so the bytes do
//! not depend on the platform either.

use std::time::Instant;

use grab_core::joints::Arm;
use grab_core::kinematics::arm::{arm_limits, ELBOW_IN_UPPER_ARM, PALM_IN_FOREARM};
use grab_core::reach::spiral::{DIRECTIONS_F64, DIRECTION_COUNT};
use grab_core::reach::{DirectionSet, MapGeometry};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use crate::cli_err;
use crate::cmd::CmdResult;

/// What to generate.
#[derive(Clone, Copy, Debug)]
pub struct GenConfig {
    /// Which arm.
    pub arm: Arm,
    /// Joint-angle step, rad.
    pub step: f64,
    /// Cell edge, metres.
    pub cell_size: f32,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// Worker threads (`None`: all cores).
    pub threads: Option<usize>,
}

/// A generated map.
#[derive(Clone, Debug)]
pub struct Generated {
    /// The cube.
    pub geometry: MapGeometry,
    /// One direction set per cell, payload order.
    pub cells: Vec<DirectionSet>,
    /// Configurations evaluated.
    pub configurations: u64,
    /// Samples per joint (ShoulderPitch, ShoulderRoll, ElbowYaw, ElbowRoll).
    pub samples: [usize; 4],
    /// Wall-clock time of the generation, s.
    pub seconds: f64,
}

impl Generated {
    /// The blob (the format of `grab_core::reach::map`).
    pub fn to_blob(&self) -> Vec<u8> {
        let mut out = vec![0u8; self.geometry.blob_len()];
        self.geometry
            .write_blob(&self.cells, &mut out)
            .expect("cells and buffer are sized from the geometry");
        out
    }
}

/// The angles `lo, …, hi` evenly spaced, at most `step` apart.
pub fn joint_angles(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let n = (((hi - lo) / step) - 1e-9).ceil().max(0.0) as usize + 1;
    (0..n)
        .map(|i| {
            if n == 1 {
                lo
            } else {
                lo + (hi - lo) * i as f64 / (n - 1) as f64
            }
        })
        .collect()
}

/// [`joint_angles`] as `(sin, cos)`.
pub fn joint_samples(lo: f64, hi: f64, step: f64) -> Vec<(f64, f64)> {
    joint_angles(lo, hi, step)
        .into_iter()
        .map(|a| (libm::sin(a), libm::cos(a)))
        .collect()
}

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
    inner_cos: Vec<f64>,
}

const AMBIGUOUS: u32 = 1 << 31;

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
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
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

const TAU: f64 = std::f64::consts::TAU;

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
    cols: usize,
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
    fn row(&self, r: usize) -> &[u32] {
        &self.entries[r * self.cols..(r + 1) * self.cols]
    }

    /// Buckets per radian of longitude.
    #[inline]
    fn col_scale(&self) -> f64 {
        self.cols as f64 / TAU
    }

    /// The nearest direction to `d` for an ambiguous entry: the largest dot product among the
    /// candidates (increasing index, so ties go to the lower), exactly as [`DirectionBins::lookup`].
    #[inline(always)]
    fn resolve(&self, e: u32, d: [f64; 3]) -> u32 {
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
        let e = row[bucket(lam * self.col_scale() - 0.5) & (self.cols - 1)];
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
        let distinct = |c: &[u16; MAX_CANDIDATES]| 1 + c.windows(2).filter(|w| w[0] != w[1]).count();
        self.candidates.iter().map(distinct).sum::<usize>() as f64
            / self.candidates.len().max(1) as f64
    }
}

/// `x + 0.5` rounded to an integer, for `−0.5 ≤ x < 2⁵¹`, without a saturating conversion: adding
/// 2⁵² leaves the integer in the low mantissa bits. Within rounding (far below the table slack)
/// this is ⌊x + 0.5⌋; callers pass `x − 0.5` to get ⌊x⌋.
#[inline(always)]
fn bucket(x: f64) -> usize {
    const MAGIC: f64 = 4_503_599_627_370_496.0; // 2⁵²
    ((x + MAGIC).to_bits() - MAGIC.to_bits()) as usize
}

/// Cell boundaries of the cube along each axis (f64, from the f32 geometry). A coordinate `x`
/// is in slab `i` when `b[i] ≤ x < b[i + 1]`.
struct Grid {
    bounds: [Vec<f64>; 3],
    n: [usize; 3],
    origin: [f64; 3],
    inv_cell: f64,
}

impl Grid {
    fn new(g: &MapGeometry) -> Self {
        let n = g.cells.map(|c| c as usize);
        let origin = g.origin.to_array().map(|x| x as f64);
        let cs = g.cell_size as f64;
        Grid {
            bounds: [0, 1, 2].map(|a| (0..=n[a]).map(|i| origin[a] + i as f64 * cs).collect()),
            n,
            origin,
            inv_cell: 1.0 / cs,
        }
    }

    /// The slab of `x` along `axis`, `None` outside.
    #[inline(always)]
    fn cell(&self, axis: usize, x: f64) -> Option<usize> {
        let b = &self.bounds[axis];
        if !(x >= b[0] && x < b[self.n[axis]]) {
            return None;
        }
        let mut i = (((x - self.origin[axis]) * self.inv_cell) as usize).min(self.n[axis] - 1);
        while x < b[i] {
            i -= 1;
        }
        while x >= b[i + 1] {
            i += 1;
        }
        Some(i)
    }
}

/// The samples of the innermost joint, ShoulderPitch.
struct PitchSamples {
    /// Sine per sample.
    sin: Vec<f64>,
    /// Cosine per sample.
    cos: Vec<f64>,
    /// The angle per sample in longitude buckets of [`LatitudeBins`] (`angle · cols / 2π`).
    buckets: Vec<f64>,
    /// `(sin, cos)` per sample (for the per-sample reference).
    sc: Vec<(f64, f64)>,
}

/// Scratch arrays of one sweep, reused from sweep to sweep.
#[derive(Default)]
struct Scratch {
    /// Per sample: the cell `<< 9` and the longitude bucket, each as `value + 1.5·2⁵²` (an f64
    /// whose low mantissa bits are the value).
    cell: Vec<f64>,
    bucket: Vec<f64>,
    /// Distinct consecutive keys (cell << 9 | direction).
    keys: Vec<u32>,
}

/// Adding this to an f64 `x` with `|x| < 2⁵¹` leaves `x` rounded to an integer in the low
/// mantissa bits (two's complement in the low 32 bits).
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 · 2⁵²

/// How close (in cells) a palm coordinate may come to a slab bound before the fast sweep leaves
/// the sample to the exact comparison: rounding moves it by ~1e-14 cells.
const SLAB_SLACK: f64 = 1e-9;

/// The innermost loop: ShoulderPitch turns the palm `w` and the lower arm `u` (both as they are
/// before ShoulderPitch) about y, through the samples of `sp`; every sample's (cell, direction) is
/// marked. The cell's y slab `j` is fixed, and so is the lower arm's latitude, so the direction
/// comes from one row of `lat` indexed by the sample's longitude: the start longitude of `u` plus
/// the pitch angle, one addition.
///
/// Two passes over the samples. The first is straight-line f64 arithmetic (the compiler
/// vectorises it): the palm, its x and z slabs as rounded multiples of the cell size, how close
/// the palm comes to a slab bound, and the longitude bucket. The second reads the buckets,
/// compares dot products in the rare ambiguous ones, and appends each sample's (cell, direction)
/// key, advancing only when the key changed — no branch on the data but the one to ambiguous
/// buckets. The bits are then set from the few distinct keys.
///
/// The slab from rounding equals the exact comparison with the bounds unless the palm is within
/// [`SLAB_SLACK`] of a bound or outside the cube; then the sweep returns `false` having marked
/// nothing, and the caller runs [`sweep_pitch_per_sample`] (a handful of the ~16 million sweeps).
/// So the result equals [`sweep_pitch_per_sample`] exactly: the palm and, in ambiguous buckets,
/// the direction's dot products are computed with the same f64 operations.
#[inline(never)]
fn sweep_pitch(
    bits: &mut [u64],
    scratch: &mut Scratch,
    sp: &PitchSamples,
    w: [f64; 3],
    u: [f64; 3],
    j: usize,
    grid: &Grid,
    lat: &LatitudeBins,
) -> bool {
    let n = sp.sin.len();
    let [nx, ny, nz] = grid.n;
    let (ox, oz, inv) = (grid.origin[0], grid.origin[2], grid.inv_cell);
    // Slab index i is fine when |i − (n − 1)/2| ≤ (n − 1)/2.
    let (cx, cz) = (0.5 * (nx - 1) as f64, 0.5 * (nz - 1) as f64);
    let row = lat.row(lat.row_of(u[1]));
    let mask = lat.cols - 1;
    // Longitude about y (x = ρ·sin λ, z = ρ·cos λ) grows with the pitch angle; shifted by 2 turns
    // so that start plus angle is positive, and by half a bucket so that rounding is ⌊·⌋.
    let base = (libm::atan2(u[0], u[2]) + 2.0 * TAU) * lat.col_scale() - 0.5;

    // Pass 1: arithmetic only.
    scratch.cell.resize(n, 0.0);
    scratch.bucket.resize(n, 0.0);
    let (cells, qs) = (&mut scratch.cell[..n], &mut scratch.bucket[..n]);
    let (sin, cos, buckets) = (&sp.sin[..n], &sp.cos[..n], &sp.buckets[..n]);
    // The cell is i + nx·(j + ny·k); times 512 for the direction's bits.
    let row_key = (nx * j) as f64 * 512.0;
    let (x_key, z_key) = (512.0, (nx * ny) as f64 * 512.0);
    // Whether some sample is near a slab bound (its fraction further than ½ − slack from ½) or
    // outside the cube (its slab further than the half-width from the middle); NaN counts too.
    let mut doubt = false;
    for k in 0..n {
        let (s, c) = (sin[k], cos[k]);
        let px = c * w[0] + s * w[2];
        let pz = c * w[2] - s * w[0];
        let gx = (px - ox) * inv;
        let gz = (pz - oz) * inv;
        // The slabs ⌊g⌋ (exact integers in f64).
        let rx = ((gx - 0.5) + ROUND_MAGIC) - ROUND_MAGIC;
        let rz = ((gz - 0.5) + ROUND_MAGIC) - ROUND_MAGIC;
        let certain = (((gx - rx) - 0.5).abs() < 0.5 - SLAB_SLACK)
            & (((gz - rz) - 0.5).abs() < 0.5 - SLAB_SLACK)
            & ((rx - cx).abs() <= cx)
            & ((rz - cz).abs() <= cz);
        doubt |= !certain;
        // Exact: integers below 2³².
        cells[k] = ((rx * x_key + rz * z_key) + row_key) + ROUND_MAGIC;
        qs[k] = (base + buckets[k]) + ROUND_MAGIC;
    }
    if doubt {
        return false;
    }

    // Pass 2: directions and keys.
    scratch.keys.resize(n, 0);
    let keys = &mut scratch.keys[..n];
    let mut m = 0usize;
    let mut prev = u32::MAX;
    for k in 0..n {
        let e = row[qs[k].to_bits() as usize & mask];
        let bin = if e & AMBIGUOUS == 0 {
            e
        } else {
            let (s, c) = (sin[k], cos[k]);
            let d = [c * u[0] + s * u[2], u[1], c * u[2] - s * u[0]];
            lat.resolve(e, d)
        };
        let key = cells[k].to_bits() as u32 | bin;
        keys[m] = key;
        m += usize::from(key != prev);
        prev = key;
    }
    for &key in &keys[..m] {
        let (cell, bin) = ((key >> 9) as usize, key & 511);
        bits[cell * 8 + (bin >> 6) as usize] |= 1u64 << (bin & 63);
    }
    true
}

/// The per-sample sweep (the previous generator, kept as the reference of [`sweep_pitch`]): the
/// direction bin from [`DirectionBins::lookup`] whenever the lower arm leaves the disc around the
/// current bin's direction in which that bin is certainly the nearest.
#[inline(never)]
fn sweep_pitch_per_sample(
    bits: &mut [u64],
    sp: &PitchSamples,
    w: [f64; 3],
    u: [f64; 3],
    j: usize,
    grid: &Grid,
    bins: &DirectionBins,
) {
    let [nx, ny, _] = grid.n;
    let (bx, bz) = (&grid.bounds[0], &grid.bounds[2]);
    // Current cell's slab bounds (empty: recompute at the first sample).
    let (mut xlo, mut xhi, mut zlo, mut zhi) = (1.0, 0.0, 1.0, 0.0);
    let mut cell = 0usize;
    let mut bin = 0usize;
    let mut vb = [0.0f64; 3];
    // A dot product above 1: the first sample always looks the bin up.
    let mut cb = 2.0;
    for &(s, c) in &sp.sc {
        let px = c * w[0] + s * w[2];
        let pz = c * w[2] - s * w[0];
        let d = [c * u[0] + s * u[2], u[1], c * u[2] - s * u[0]];
        let mut changed = false;
        if !(px >= xlo && px < xhi && pz >= zlo && pz < zhi) {
            let (Some(ci), Some(ck)) = (grid.cell(0, px), grid.cell(2, pz)) else {
                (xlo, xhi) = (1.0, 0.0);
                continue;
            };
            (xlo, xhi, zlo, zhi) = (bx[ci], bx[ci + 1], bz[ck], bz[ck + 1]);
            cell = ci + nx * (j + ny * ck);
            changed = true;
        }
        if dot(vb, d) <= cb {
            let b = bins.lookup(d);
            if b != bin || cb > 1.0 {
                bin = b;
                vb = DIRECTIONS_F64[b];
                cb = bins.inner_cos[b];
                changed = true;
            }
        }
        if changed {
            bits[cell * 8 + (bin >> 6)] |= 1u64 << (bin & 63);
        }
    }
}

/// Which innermost loop a generation runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Sweep {
    Fast,
    PerSample,
}

/// Generate a map.
pub fn generate(cfg: &GenConfig) -> CmdResult<Generated> {
    generate_with(cfg, Sweep::Fast)
}

/// Generate a map with the per-sample reference sweep (slower; the same bytes as [`generate`]).
pub fn generate_per_sample(cfg: &GenConfig) -> CmdResult<Generated> {
    generate_with(cfg, Sweep::PerSample)
}

fn generate_with(cfg: &GenConfig, sweep: Sweep) -> CmdResult<Generated> {
    if !(cfg.step.is_finite() && cfg.step >= 1e-4 && cfg.step <= 0.5) {
        return Err(cli_err!(
            "step must be between 0.0057° and 28.6°, got {} rad",
            cfg.step
        ));
    }
    let geometry = MapGeometry::around_shoulder(cfg.arm, cfg.cell_size, cfg.step as f32)
        .ok_or_else(|| cli_err!("cell size must be at least 1 mm, got {} m", cfg.cell_size))?;
    let run = || generate_in_pool(cfg, geometry, sweep);
    match cfg.threads {
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build()
            .map_err(|e| cli_err!("cannot start {n} threads: {e}"))?
            .install(run),
        None => run(),
    }
}

fn generate_in_pool(cfg: &GenConfig, geometry: MapGeometry, sweep: Sweep) -> CmdResult<Generated> {
    let start = Instant::now();
    let lim = arm_limits(Arm::Left).map(|(lo, hi)| (lo as f64, hi as f64));
    let sp_angles = joint_angles(lim[0].0, lim[0].1, cfg.step);
    let sr = joint_samples(lim[1].0, lim[1].1, cfg.step);
    let ey = joint_samples(lim[2].0, lim[2].1, cfg.step);
    let er = joint_samples(lim[3].0, lim[3].1, cfg.step);
    let bins = DirectionBins::new(BIN_TABLE_SIZE);
    let lat = (sweep == Sweep::Fast)
        .then(|| LatitudeBins::new(LATITUDE_ROWS, LONGITUDE_BUCKETS, &bins));
    let col_scale = lat.as_ref().map_or(0.0, |t| t.col_scale());
    let sc: Vec<(f64, f64)> = sp_angles
        .iter()
        .map(|&a| (libm::sin(a), libm::cos(a)))
        .collect();
    let sp = PitchSamples {
        sin: sc.iter().map(|p| p.0).collect(),
        cos: sc.iter().map(|p| p.1).collect(),
        buckets: sp_angles.iter().map(|&a| a * col_scale).collect(),
        sc,
    };
    // The right arm is the mirror image of the left one: y → −y.
    let ys = match cfg.arm {
        Arm::Left => 1.0,
        Arm::Right => -1.0,
    };
    let (a, b) = (ELBOW_IN_UPPER_ARM.x as f64, ELBOW_IN_UPPER_ARM.y as f64);
    let (l, h) = (PALM_IN_FOREARM.x as f64, PALM_IN_FOREARM.z as f64);
    let grid = Grid::new(&geometry);
    let words = geometry.cell_count() * 8;

    let pairs = sr.len() * ey.len();
    let pb = if cfg.progress {
        let pb = ProgressBar::new(pairs as u64);
        pb.set_style(
            ProgressStyle::with_template(
                "reach map [{elapsed_precise}] {bar:40} {percent:>3}% eta {eta}",
            )
            .expect("valid template"),
        );
        pb
    } else {
        ProgressBar::hidden()
    };

    let bits = (0..pairs)
        .into_par_iter()
        .fold(
            || (vec![0u64; words], Scratch::default()),
            |(mut bits, mut scratch), pair| {
                let (s_sr, c_sr) = sr[pair / ey.len()];
                let (s_ey, c_ey) = ey[pair % ey.len()];
                for &(s_er, c_er) in &er {
                    // Forearm frame, then ElbowYaw: the palm relative to the upper-arm frame.
                    let f = [l * c_er, l * s_er, h];
                    let fy = c_ey * f[1] - s_ey * f[2];
                    let fz = s_ey * f[1] + c_ey * f[2];
                    let q = [a + f[0], b + fy, fz];
                    let dl = [c_er, c_ey * s_er, s_ey * s_er];
                    // ShoulderRoll about z.
                    let w = [c_sr * q[0] - s_sr * q[1], s_sr * q[0] + c_sr * q[1], q[2]];
                    let u = [
                        c_sr * dl[0] - s_sr * dl[1],
                        s_sr * dl[0] + c_sr * dl[1],
                        dl[2],
                    ];
                    let (wy, uy) = (ys * w[1], ys * u[1]);
                    let Some(j) = grid.cell(1, wy) else {
                        continue;
                    };
                    let u = [u[0], uy, u[2]];
                    let done = match &lat {
                        Some(lat) => {
                            sweep_pitch(&mut bits, &mut scratch, &sp, w, u, j, &grid, lat)
                        }
                        None => false,
                    };
                    if !done {
                        sweep_pitch_per_sample(&mut bits, &sp, w, u, j, &grid, &bins);
                    }
                }
                pb.inc(1);
                (bits, scratch)
            },
        )
        .map(|(bits, _)| bits)
        .reduce(
            || vec![0u64; words],
            |mut x, y| {
                for (a, b) in x.iter_mut().zip(y) {
                    *a |= b;
                }
                x
            },
        );
    pb.finish_and_clear();
    let cells = bits
        .chunks_exact(8)
        .map(|w| DirectionSet(w.try_into().expect("chunks of 8")))
        .collect();
    Ok(Generated {
        geometry,
        cells,
        configurations: (sp.sc.len() * sr.len() * ey.len() * er.len()) as u64,
        samples: [sp.sc.len(), sr.len(), ey.len(), er.len()],
        seconds: start.elapsed().as_secs_f64(),
    })
}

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

    #[test]
    fn samples_cover_the_limits() {
        let s = joint_samples(-1.0, 1.0, 0.5);
        assert_eq!(s.len(), 5);
        assert!((s[0].0 - libm::sin(-1.0)).abs() < 1e-15);
        assert!((s[4].0 - libm::sin(1.0)).abs() < 1e-15);
        assert_eq!(joint_samples(0.0, 1.0, 0.3).len(), 5);
    }
}
