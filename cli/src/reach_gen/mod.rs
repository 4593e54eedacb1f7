//! The offline generator of the reachability map (`grab reach build`).
//!
//! Forward kinematics at every `step` (default 0.5°) of the four position joints of an arm within
//! their limits — 7.6·10⁹ configurations at 0.5° — marks the cell of the reference point (on the
//! lower-arm axis 57.75 mm past the wrist, `ArmPose::reference`: WristYaw moves the palm about it,
//! not the point itself) and the direction bin of the lower arm. Everything that depends only on the outer joints is hoisted out of the
//! inner loop: the joint angles are sampled once into sine/cosine tables, and for each
//! (ShoulderRoll, ElbowYaw, ElbowRoll) the palm and the lower-arm direction *before*
//! ShoulderPitch are computed once. The innermost loop, over ShoulderPitch, is a rotation about y
//! (module `sweep`): the y components of palm and lower arm stay fixed, so the cell's y slab and the
//! lower arm's latitude are known for the whole sweep and the direction bin is a table read
//! ([`LatitudeBins`]).
//!
//! Work is split over all cores with rayon by the two outer joints; every worker fills its own bit
//! map and the maps are OR-ed, so the bytes do not depend on the number of threads or the order of
//! work. All arithmetic is IEEE f64 with sines and cosines from the `libm` crate (not the
//! platform's), so the bytes do not depend on the platform either. The fast sweep gives exactly
//! the bytes of the per-sample reference ([`generate_per_sample`]): its tables only decide where
//! an exact comparison is needed, never the answer.

mod bins;
mod sweep;

use std::sync::OnceLock;
use std::time::Instant;

use grab_core::joints::Arm;
use grab_core::kinematics::arm::{arm_limits, ELBOW_IN_UPPER_ARM, REFERENCE_IN_FOREARM};
use grab_core::reach::{DirectionSet, MapGeometry};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

pub use bins::{DirectionBins, LatitudeBins, BIN_TABLE_SIZE, LATITUDE_ROWS, LONGITUDE_BUCKETS};
use sweep::{sweep_pitch, sweep_pitch_per_sample, Grid, PitchSamples, Scratch};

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

/// The direction tables of the generator (the same for every arm, step and cell size), built on
/// first use and kept for the process: [`DirectionBins`] of [`BIN_TABLE_SIZE`] and
/// [`LatitudeBins`] of [`LATITUDE_ROWS`] × [`LONGITUDE_BUCKETS`].
pub fn direction_tables() -> &'static (DirectionBins, LatitudeBins) {
    static TABLES: OnceLock<(DirectionBins, LatitudeBins)> = OnceLock::new();
    TABLES.get_or_init(|| {
        let bins = DirectionBins::new(BIN_TABLE_SIZE);
        let lat = LatitudeBins::new(LATITUDE_ROWS, LONGITUDE_BUCKETS, &bins);
        (bins, lat)
    })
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

/// The reference point `w` and the lower-arm direction `u` of the left arm in its shoulder frame, before
/// ShoulderPitch, from `(sin, cos)` of ShoulderRoll, ElbowYaw and ElbowRoll.
#[inline]
fn before_pitch(
    (s_sr, c_sr): (f64, f64),
    (s_ey, c_ey): (f64, f64),
    (s_er, c_er): (f64, f64),
) -> ([f64; 3], [f64; 3]) {
    let (a, b) = (ELBOW_IN_UPPER_ARM.x as f64, ELBOW_IN_UPPER_ARM.y as f64);
    let (l, h) = (REFERENCE_IN_FOREARM.x as f64, REFERENCE_IN_FOREARM.z as f64);
    // Forearm frame, then ElbowYaw: the reference point relative to the upper-arm frame (h = 0:
    // it lies on the lower-arm axis; the formula holds for any point of the forearm frame).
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
    (w, u)
}

fn generate_in_pool(cfg: &GenConfig, geometry: MapGeometry, sweep: Sweep) -> CmdResult<Generated> {
    let start = Instant::now();
    let lim = arm_limits(Arm::Left).map(|(lo, hi)| (lo as f64, hi as f64));
    let sp_angles = joint_angles(lim[0].0, lim[0].1, cfg.step);
    let sr = joint_samples(lim[1].0, lim[1].1, cfg.step);
    let ey = joint_samples(lim[2].0, lim[2].1, cfg.step);
    let er = joint_samples(lim[3].0, lim[3].1, cfg.step);
    let (bins, lat) = direction_tables();
    let lat = (sweep == Sweep::Fast).then_some(lat);
    let col_scale = lat.map_or(0.0, |t| t.col_scale());
    let sp = PitchSamples::new(&sp_angles, col_scale);
    let ys = match cfg.arm {
        Arm::Left => 1.0,
        Arm::Right => -1.0,
    };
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
                for &er in &er {
                    let (w, u) = before_pitch(sr[pair / ey.len()], ey[pair % ey.len()], er);
                    // The right arm is the mirror image of the left one: y → −y.
                    let (wy, uy) = (ys * w[1], ys * u[1]);
                    let Some(j) = grid.cell(1, wy) else {
                        continue;
                    };
                    let u = [u[0], uy, u[2]];
                    let done = match lat {
                        Some(lat) => sweep_pitch(&mut bits, &mut scratch, &sp, w, u, j, &grid, lat),
                        None => false,
                    };
                    if !done {
                        sweep_pitch_per_sample(&mut bits, &sp, w, u, j, &grid, bins);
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
        configurations: (sp.len() * sr.len() * ey.len() * er.len()) as u64,
        samples: [sp.len(), sr.len(), ey.len(), er.len()],
        seconds: start.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_cover_the_limits() {
        let s = joint_samples(-1.0, 1.0, 0.5);
        assert_eq!(s.len(), 5);
        assert!((s[0].0 - libm::sin(-1.0)).abs() < 1e-15);
        assert!((s[4].0 - libm::sin(1.0)).abs() < 1e-15);
        assert_eq!(joint_samples(0.0, 1.0, 0.3).len(), 5);
    }

    #[test]
    fn fast_generation_gives_the_reference_bytes() {
        for (arm, step_deg, cell_mm) in [
            (Arm::Left, 2.0f64, 20.0f32),
            (Arm::Right, 3.0, 40.0),
            (Arm::Left, 4.0, 7.0),
        ] {
            let cfg = GenConfig {
                arm,
                step: step_deg.to_radians(),
                cell_size: cell_mm / 1000.0,
                progress: false,
                threads: Some(2),
            };
            let fast = generate(&cfg).unwrap();
            let reference = generate_per_sample(&cfg).unwrap();
            assert!(fast.cells.iter().any(|c| !c.is_empty()));
            assert!(
                fast.to_blob() == reference.to_blob(),
                "{arm:?} {step_deg}° {cell_mm} mm: the fast generator differs"
            );
        }
    }
}
