//! The reachability map: sound (set bits are realised by some configuration), complete (forward
//! kinematics lands on set bits), deterministic, and its blob rejects corruption.
//!
//! A coarse map (2° steps, 40 mm cells) is generated here for soundness and determinism; the
//! committed default maps (0.5°, 20 mm) are checked for completeness.

use std::sync::OnceLock;

use glam::Vec3;
use grab_cli::reach_gen::{generate, GenConfig, Generated};
use grab_core::joints::Arm;
use grab_core::kinematics::arm::{arm_limits, shoulder_in_torso};
use grab_core::kinematics::forward;
use grab_core::reach::map::DEFAULT_CAPACITY;
use grab_core::reach::spiral::{nearest, DIRECTIONS};
use grab_core::reach::{BlobError, CellIndex, ReachMap, ShoulderPosition};
use proptest::prelude::*;

static LEFT: &[u8] = include_bytes!("../../cli/assets/reach/left_20mm.reach");
static RIGHT: &[u8] = include_bytes!("../../cli/assets/reach/right_20mm.reach");

const COARSE_STEP_DEG: f64 = 2.0;

fn coarse(arm: Arm, threads: usize) -> Generated {
    generate(&GenConfig {
        arm,
        step: COARSE_STEP_DEG.to_radians(),
        cell_size: 0.04,
        progress: false,
        threads: Some(threads),
    })
    .unwrap()
}

fn coarse_left() -> &'static (Generated, Vec<u8>) {
    static C: OnceLock<(Generated, Vec<u8>)> = OnceLock::new();
    C.get_or_init(|| {
        let g = coarse(Arm::Left, 2);
        let b = g.to_blob();
        (g, b)
    })
}

/// A tiny deterministic generator for the samples.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
    fn config(&mut self, arm: Arm) -> [f32; 5] {
        let l = arm_limits(arm);
        core::array::from_fn(|k| l[k].0 + (l[k].1 - l[k].0) * self.next())
    }
}

/// Whether some (cell, bin) near `(p, d)` is set: the cells of `p` moved by up to `tol_m` along
/// each axis, and every bin whose direction is within `tol_rad` more than the nearest.
fn lands_on_set_bits(
    map: &ReachMap<'_>,
    arm: Arm,
    p: Vec3,
    d: Vec3,
    tol_m: f32,
    tol_rad: f32,
) -> bool {
    let g = map.geometry();
    let p = p - shoulder_in_torso(arm);
    let best = DIRECTIONS[nearest(d).unwrap()].dot(d);
    let limit = (best.clamp(-1.0, 1.0).acos() + tol_rad).cos();
    let bins: Vec<usize> = (0..512)
        .filter(|&i| DIRECTIONS[i].dot(d) >= limit)
        .collect();
    for dx in [-tol_m, 0.0, tol_m] {
        for dy in [-tol_m, 0.0, tol_m] {
            for dz in [-tol_m, 0.0, tol_m] {
                if let Some(c) = g.cell_of(p + Vec3::new(dx, dy, dz)) {
                    let set = map.cell(c);
                    if bins.iter().any(|&b| set.contains(b)) {
                        return true;
                    }
                }
            }
        }
    }
    false
}

#[test]
fn generation_is_deterministic_across_thread_counts() {
    let (_, two) = coarse_left();
    let one = coarse(Arm::Left, 1).to_blob();
    assert!(one == *two, "1 and 2 threads gave different bytes");
    let right = coarse(Arm::Right, 2);
    assert_eq!(right.geometry.arm, Arm::Right);
    assert!(right.to_blob() != *two);
}

#[test]
fn coarse_map_is_complete_on_its_grid() {
    // Forward kinematics at grid configurations of the generator (every 2°, limits included).
    let (g, blob) = coarse_left();
    let map = ReachMap::<DEFAULT_CAPACITY>::parse(blob).unwrap();
    let l = arm_limits(Arm::Left);
    let n: Vec<usize> = g.samples.to_vec();
    let mut rng = Rng(7);
    for _ in 0..2000 {
        let q: [f32; 5] = core::array::from_fn(|k| {
            if k == 4 {
                return 0.0;
            }
            let i = (rng.next() * n[k] as f32) as usize % n[k];
            let (lo, hi) = (l[k].0 as f64, l[k].1 as f64);
            (lo + (hi - lo) * i as f64 / (n[k] - 1) as f64) as f32
        });
        let pose = forward(Arm::Left, &q).unwrap();
        // f32 here, f64 in the generator: allow for a point or direction on a boundary.
        assert!(
            lands_on_set_bits(
                &map,
                Arm::Left,
                pose.reference,
                pose.lower_arm_dir,
                1e-5,
                1e-5
            ),
            "grid configuration {q:?} not in the map"
        );
    }
}

#[test]
fn committed_maps_are_complete_for_random_configurations() {
    for (arm, bytes) in [(Arm::Left, LEFT), (Arm::Right, RIGHT)] {
        let map = ReachMap::<DEFAULT_CAPACITY>::parse(bytes).unwrap();
        assert_eq!(map.arm(), arm);
        assert_eq!(map.geometry().cells, [24, 24, 24]);
        let mut rng = Rng(arm as u64 + 11);
        let (mut exact, total) = (0, 3000);
        for _ in 0..total {
            let q = rng.config(arm);
            let pose = forward(arm, &q).unwrap();
            // Off-grid configurations are within 0.25° per joint of a grid one: the palm within
            // ~2 mm and the lower arm within ~0.6°.
            assert!(
                lands_on_set_bits(&map, arm, pose.reference, pose.lower_arm_dir, 0.0025, 0.012),
                "{arm:?} {q:?} not in the map"
            );
            if lands_on_set_bits(&map, arm, pose.reference, pose.lower_arm_dir, 0.0, 0.0) {
                exact += 1;
            }
        }
        // Almost all land exactly on their own (cell, bin).
        assert!(
            exact * 100 >= total * 97,
            "{arm:?}: only {exact}/{total} exact"
        );
    }
}

#[test]
fn coarse_map_is_sound_and_complete_against_a_naive_grid_search() {
    // An independent grid search at the generator's joint grid: the core's f32 forward kinematics
    // and nearest-direction lookup for every configuration, no incremental tricks. Every set bit of
    // the fast generator must be realised by one of these configurations, and vice versa — exactly,
    // except where f32 and f64 disagree about a point on a cell face or a bin edge.
    let step = 3f64.to_radians();
    let fast = generate(&GenConfig {
        arm: Arm::Left,
        step,
        cell_size: 0.04,
        progress: false,
        threads: Some(2),
    })
    .unwrap();
    let geo = fast.geometry;
    let l = arm_limits(Arm::Left);
    let grid = |k: usize| -> Vec<f32> {
        let n = fast.samples[k];
        (0..n)
            .map(|i| (l[k].0 as f64 + (l[k].1 - l[k].0) as f64 * i as f64 / (n - 1) as f64) as f32)
            .collect()
    };
    let shoulder = shoulder_in_torso(Arm::Left);
    let mut naive = vec![grab_core::reach::DirectionSet::EMPTY; geo.cell_count()];
    for &sp in &grid(0) {
        for &sr in &grid(1) {
            for &ey in &grid(2) {
                for &er in &grid(3) {
                    let pose = forward(Arm::Left, &[sp, sr, ey, er, 0.0]).unwrap();
                    let c = geo.cell_of(pose.reference - shoulder).unwrap();
                    naive[geo.linear(c).unwrap()].insert(nearest(pose.lower_arm_dir).unwrap());
                }
            }
        }
    }
    let (mut same, mut total) = (0usize, 0usize);
    for c in 0..geo.cell_count() {
        let (f, n) = (fast.cells[c], naive[c]);
        same += (0..512).filter(|&b| f.contains(b) && n.contains(b)).count();
        total += f.len().max(n.len());
        // A bit in only one of them must be next to one the other has: a neighbouring cell (face
        // contact) or a neighbouring bin (within 12° of the bin's direction).
        let cell = geo.cell_at(c).unwrap();
        for (a, other) in [(&f, &naive), (&n, &fast.cells)] {
            for b in a.iter() {
                let near = (-1i32..=1).any(|dx| {
                    (-1i32..=1).any(|dy| {
                        (-1i32..=1).any(|dz| {
                            let idx = CellIndex {
                                i: (cell.i as i32 + dx).max(0) as u32,
                                j: (cell.j as i32 + dy).max(0) as u32,
                                k: (cell.k as i32 + dz).max(0) as u32,
                            };
                            geo.linear(idx).is_some_and(|o| {
                                other[o]
                                    .iter()
                                    .any(|x| DIRECTIONS[x].dot(DIRECTIONS[b]) > 0.978)
                            })
                        })
                    })
                });
                assert!(
                    near,
                    "cell {cell:?} bin {b} set in one search only, nothing near in the other"
                );
            }
        }
    }
    eprintln!("fast vs naive grid search: {same} of {total} bits agree exactly");
    assert!(total > 5000);
    assert!(
        same * 1000 >= total * 995,
        "only {same} of {total} bits agree exactly"
    );
}

#[test]
fn shoulder_positions_extend_the_workspace() {
    let map = ReachMap::<DEFAULT_CAPACITY>::parse(LEFT).unwrap();
    // Low in front of the feet: out of reach standing, reachable crouched.
    let mut only_sit = 0;
    let mut stand = 0;
    let mut union = 0;
    for i in 0..40 {
        for k in 0..40 {
            let p = Vec3::new(-0.1 + 0.01 * i as f32, 0.1, -0.25 + 0.015 * k as f32);
            let r: Vec<bool> = ShoulderPosition::ALL
                .iter()
                .map(|&s| map.directions_at(p, s).is_some_and(|(_, d)| !d.is_empty()))
                .collect();
            stand += usize::from(r[0]);
            union += usize::from(r.iter().any(|&x| x));
            only_sit += usize::from(r[1] && !r[0]);
        }
    }
    assert!(
        stand > 100 && only_sit > 20 && union > stand + 20,
        "{stand} {only_sit} {union}"
    );
}

#[test]
fn committed_maps_fit_in_a_mebibyte() {
    for bytes in [LEFT, RIGHT] {
        assert!(bytes.len() <= 1 << 20, "{} bytes", bytes.len());
        assert!(ReachMap::<DEFAULT_CAPACITY>::parse(bytes).is_ok());
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn truncated_blobs_are_rejected(len in 0usize..2000, from_end in proptest::bool::ANY) {
        let (_, blob) = coarse_left();
        let cut = if from_end { blob.len().saturating_sub(len + 1) } else { len.min(blob.len() - 1) };
        let r = ReachMap::<DEFAULT_CAPACITY>::parse(&blob[..cut]);
        prop_assert!(matches!(r, Err(BlobError::TooShort { .. } | BlobError::BadLength { .. })), "{r:?}");
    }

    #[test]
    fn corrupted_blobs_are_rejected(pos in 0usize..1_000_000, flip in 1u8..=255) {
        let (_, blob) = coarse_left();
        let mut b = blob.clone();
        let pos = pos % b.len();
        b[pos] ^= flip;
        prop_assert!(ReachMap::<DEFAULT_CAPACITY>::parse(&b).is_err(), "byte {pos} ^ {flip:#x} accepted");
    }
}
