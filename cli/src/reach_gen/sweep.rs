//! The innermost loop of the generator: ShoulderPitch turns palm and lower arm about the torso's
//! y axis. [`sweep_pitch`] is the fast one, [`sweep_pitch_per_sample`] the reference it equals.

use grab_core::reach::spiral::DIRECTIONS_F64;
use grab_core::reach::MapGeometry;

use super::bins::{dot, DirectionBins, LatitudeBins, AMBIGUOUS, ROUND_MAGIC, TAU};

/// Cell boundaries of the cube along each axis (f64, from the f32 geometry). A coordinate `x`
/// is in slab `i` when `b[i] ≤ x < b[i + 1]`.
pub(super) struct Grid {
    bounds: [Vec<f64>; 3],
    n: [usize; 3],
    origin: [f64; 3],
    inv_cell: f64,
}

impl Grid {
    pub(super) fn new(g: &MapGeometry) -> Self {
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
    pub(super) fn cell(&self, axis: usize, x: f64) -> Option<usize> {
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
pub(super) struct PitchSamples {
    /// Sine per sample.
    sin: Vec<f64>,
    /// Cosine per sample.
    cos: Vec<f64>,
    /// The angle per sample in longitude buckets of [`LatitudeBins`] (`angle · cols / 2π`).
    buckets: Vec<f64>,
    /// `(sin, cos)` per sample (for the per-sample reference).
    sc: Vec<(f64, f64)>,
}

impl PitchSamples {
    /// The samples at `angles`, with longitude buckets of `col_scale` per radian.
    pub(super) fn new(angles: &[f64], col_scale: f64) -> Self {
        let sc: Vec<(f64, f64)> = angles
            .iter()
            .map(|&a| (libm::sin(a), libm::cos(a)))
            .collect();
        PitchSamples {
            sin: sc.iter().map(|p| p.0).collect(),
            cos: sc.iter().map(|p| p.1).collect(),
            buckets: angles.iter().map(|&a| a * col_scale).collect(),
            sc,
        }
    }

    /// Number of samples.
    pub(super) fn len(&self) -> usize {
        self.sc.len()
    }
}

/// Scratch arrays of one sweep, reused from sweep to sweep.
#[derive(Default)]
pub(super) struct Scratch {
    /// Per sample: the cell `<< 9` and the longitude bucket, each as `value + 1.5·2⁵²` (an f64
    /// whose low mantissa bits are the value).
    cell: Vec<f64>,
    bucket: Vec<f64>,
    /// Distinct consecutive keys (cell << 9 | direction).
    keys: Vec<u32>,
}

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
pub(super) fn sweep_pitch(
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
pub(super) fn sweep_pitch_per_sample(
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reach_gen::{before_pitch, direction_tables, joint_angles};
    use grab_core::joints::Arm;
    use grab_core::kinematics::arm::arm_limits;

    struct Setup {
        grid: Grid,
        sp: PitchSamples,
        words: usize,
    }

    fn setup(angles: &[f64]) -> Setup {
        let g = MapGeometry::around_shoulder(Arm::Left, 0.02, 0.01).unwrap();
        let (_, lat) = direction_tables();
        Setup {
            grid: Grid::new(&g),
            sp: PitchSamples::new(angles, lat.col_scale()),
            words: g.cell_count() * 8,
        }
    }

    /// Whether the fast sweep took `(w, u)`, and what it and the reference marked.
    fn both(s: &Setup, w: [f64; 3], u: [f64; 3], j: usize) -> (bool, Vec<u64>, Vec<u64>) {
        let (bins, lat) = direction_tables();
        let mut fast = vec![0u64; s.words];
        let mut reference = vec![0u64; s.words];
        let mut scratch = Scratch::default();
        let took = sweep_pitch(&mut fast, &mut scratch, &s.sp, w, u, j, &s.grid, lat);
        sweep_pitch_per_sample(&mut reference, &s.sp, w, u, j, &s.grid, bins);
        (took, fast, reference)
    }

    #[test]
    fn fast_sweep_marks_what_the_reference_marks() {
        let l = arm_limits(Arm::Left).map(|(lo, hi)| (lo as f64, hi as f64));
        let mut state = 99u64;
        let mut unit = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for step_deg in [0.5f64, 3.0] {
            let s = setup(&joint_angles(l[0].0, l[0].1, step_deg.to_radians()));
            let (mut took, mut total) = (0, 0);
            for trial in 0..1500 {
                let mut sc = |k: usize| {
                    let a = l[k].0 + (l[k].1 - l[k].0) * unit();
                    (libm::sin(a), libm::cos(a))
                };
                let (w, u) = before_pitch(sc(1), sc(2), sc(3));
                // Both arms: the right one mirrors y.
                let ys = if trial % 2 == 0 { 1.0 } else { -1.0 };
                let Some(j) = s.grid.cell(1, ys * w[1]) else {
                    continue;
                };
                let (fast_took, fast, reference) = both(&s, w, [u[0], ys * u[1], u[2]], j);
                total += 1;
                if fast_took {
                    took += 1;
                    assert!(fast == reference, "step {step_deg}°: {w:?} {u:?}");
                } else {
                    assert!(fast.iter().all(|&x| x == 0), "a declined sweep marked bits");
                }
            }
            // Declined only when a palm comes within 1e-9 cells of a bound: practically never.
            assert!(total > 1000 && took >= total - 2, "{took} of {total}");
        }
    }

    #[test]
    fn a_palm_on_a_slab_bound_is_left_to_the_reference() {
        // At angle 0 the palm is `w` itself.
        let s = setup(&[-0.2, -0.1, 0.0, 0.1, 0.2]);
        let bound = s.grid.bounds[0][10];
        let u = normalized_f64([0.3, 0.2, 0.9]);
        // The bound and its two neighbouring f64 values.
        for x in [
            bound,
            f64::from_bits(bound.to_bits() + 1),
            f64::from_bits(bound.to_bits() - 1),
        ] {
            let (took, fast, reference) = both(&s, [x, 0.0, 0.0511], u, 12);
            assert!(!took && fast.iter().all(|&b| b == 0), "{x}");
            assert!(reference.iter().any(|&b| b != 0));
        }
        // Just clear of the bound (by far more than the slack, far less than a sample's move).
        let (took, fast, reference) = both(&s, [bound + 1e-7, 0.0, 0.0511], u, 12);
        assert!(took && fast == reference);
    }

    #[test]
    fn a_palm_outside_the_cube_is_left_to_the_reference() {
        let s = setup(&[-0.1, 0.0, 0.1]);
        let (took, fast, reference) = both(&s, [0.5, 0.0, 0.01], [1.0, 0.0, 0.0], 3);
        assert!(!took && fast.iter().all(|&b| b == 0));
        // Outside at every sample: the reference marks nothing either.
        assert!(reference.iter().all(|&b| b == 0));
        // Partly outside (x = 0.3·sin a: 0.235 inside, 0.252 and 0.267 outside): the reference
        // marks the sample inside.
        let s = setup(&[0.9, 1.0, 1.1]);
        let (took, _, reference) = both(&s, [0.0, 0.0, 0.3], [0.0, 0.0, 1.0], 3);
        assert!(!took && reference.iter().any(|&b| b != 0));
    }

    fn normalized_f64(p: [f64; 3]) -> [f64; 3] {
        let n = dot(p, p).sqrt();
        [p[0] / n, p[1] / n, p[2] / n]
    }
}
