//! The whole grasp, closed-loop, against the simulated NAO: the core's `GraspController` behind
//! the hal's `FrameLoop`, the mock's `CupWorld` judging the outcome physically (fingers against
//! the cup, pedestal and legs; the palm at a rule's point and direction when the hand closes; the
//! cup carried up). A handful of seeded trials here; the 1000-trial run is
//! `grab demo --trials 1000`.

use glam::{Mat3, Vec3};
use grab_cli::grasp_trial::{run_trial, Shared, TrialOptions};
use grab_core::geometry::Pose;
use grab_core::grasp_controller::Phase;
use grab_core::joints::{Arm, POSITION_LIMITS};
use grab_hal_mock::faults::Faults;
use grab_hal_mock::rng::Rng;
use grab_hal_mock::world::initial_posture;
use proptest::prelude::*;

/// The model and maps, built once for all tests of this file.
fn shared() -> &'static Shared {
    static SHARED: std::sync::OnceLock<Shared> = std::sync::OnceLock::new();
    SHARED.get_or_init(|| Shared::new().unwrap())
}

fn placement(shared: &Shared, seed: u64) -> Pose {
    shared
        .sampler
        .sample(&mut Rng::new(seed), 1_000_000)
        .expect("a graspable pose")
        .cup_in_torso
}

/// Cups drawn from the graspable workspace (six seeded draws): every trial is safe (no finger
/// contact, no command beyond the joint or speed limits), and nearly every one grasps and lifts
/// the cup. The rate itself is `grab demo --trials 1000`'s measure; a draw at the workspace's
/// edge can end blocked when the tracked handle turn is a few degrees off (see
/// `a_cup_at_the_edge_seen_turned_is_left_alone_safely`), so five of six must succeed.
#[test]
fn cups_in_the_graspable_workspace_are_grasped_and_lifted() {
    let shared = shared();
    let mut failures = Vec::new();
    for seed in 0u64..6 {
        if let Err(e) = grasped(shared, seed) {
            failures.push(e);
        }
    }
    assert!(failures.len() <= 1, "{failures:#?}");
}

/// A regression draw (seed 812547): the cup 4 mm inside the edge of the graspable turns, its
/// handle tracked 5.5° off, so that at the estimate no grasp has a clear approach. The
/// controller may grasp it or give up; either way no finger touches anything and no joint
/// passes a limit.
#[test]
fn a_cup_at_the_edge_seen_turned_is_left_alone_safely() {
    let shared = shared();
    let cup = placement(shared, 812_547);
    let r = run_trial(shared, cup, &TrialOptions::new(812_547)).unwrap();
    assert_eq!((r.collisions, r.limit_violations), (0, 0), "{}", r.account);
    assert!(
        r.success
            || matches!(
                r.final_phase,
                Phase::Blocked { .. } | Phase::Unreachable | Phase::Search
            ),
        "{:?}: {}",
        r.final_phase,
        r.account
    );
}

/// One trial from the workspace draw `seed`: panics if it was unsafe, `Err` if it did not grasp.
fn grasped(shared: &Shared, seed: u64) -> Result<(), String> {
    let cup = placement(shared, seed);
    let r = run_trial(shared, cup, &TrialOptions::new(seed)).unwrap();
    assert_eq!(
        (r.collisions, r.limit_violations),
        (0, 0),
        "seed {seed}: {}",
        r.account
    );
    if !r.success {
        return Err(format!(
            "seed {seed}: cup at {:?} not grasped: phase {}, {}",
            cup.translation,
            r.final_phase.name(),
            r.account
        ));
    }
    let t = r.time_to_grasp_s.expect("a success has a grasp time");
    assert!((1.0..20.0).contains(&t), "seed {seed}: {t} s");
    assert!(r.stats.first_detection.is_some());
    Ok(())
}

#[test]
fn a_cup_pushed_during_the_approach_is_replanned_and_grasped() {
    let shared = shared();
    let cup = placement(shared, 8);
    // The hand opens for 0.7 s before the arm moves; push the cup 6 mm once the arm is on its way.
    for offset in [Vec3::new(0.0, 0.006, 0.0), Vec3::new(0.006, 0.0, 0.0)] {
        let r = run_trial(
            shared,
            cup,
            &TrialOptions {
                nudge: Some((1.2, offset)),
                ..TrialOptions::new(8)
            },
        )
        .unwrap();
        assert!(r.stats.replans >= 3, "{:?}", r.stats);
        assert!(
            r.success,
            "pushed by {offset}: phase {}, {}",
            r.final_phase.name(),
            r.account
        );
        assert_eq!((r.collisions, r.limit_violations), (0, 0));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3))]
    /// Cups in full view but beyond either arm's reach: the controller says so and no arm joint
    /// moves (so none can reach a limit).
    #[test]
    fn cups_out_of_reach_are_reported_and_the_arms_stay_put(
        x in 0.275f32..0.30, y in -0.03f32..0.03, yaw in 0.0f32..std::f32::consts::TAU, seed in 0u64..1000,
    ) {
        let shared = shared();
        let cup = Pose::new(Mat3::from_rotation_z(yaw), Vec3::new(x, y, -0.04));
        prop_assume!(shared.sampler.in_view(&cup) && shared.sampler.grasp(&cup).is_none());
        out_of_reach(shared, cup, seed);
    }
}

fn out_of_reach(shared: &Shared, cup: Pose, seed: u64) {
    let r = run_trial(
        shared,
        cup,
        &TrialOptions {
            max_seconds: 4.0,
            record: true,
            ..TrialOptions::new(seed)
        },
    )
    .unwrap();
    assert!(!r.success);
    // Unreachable, then (after 1.5 s of it) a fresh search in case the turn was misread, and so on.
    assert!(
        matches!(r.final_phase, Phase::Unreachable | Phase::Search),
        "{:?} {:?}",
        r.final_phase,
        r.stats
    );
    // Said unreachable — or, where the images do not show the handle (a cup turned with its
    // handle away), never taken for a grasp: the controller keeps looking instead of guessing.
    assert!(
        r.samples.iter().any(|s| s.phase == Phase::Unreachable) || r.stats.turn_unknown > 0,
        "{:?}",
        r.stats
    );
    assert_eq!((r.collisions, r.limit_violations), (0, 0));
    let rest = initial_posture();
    for s in &r.samples {
        for arm in [Arm::Left, Arm::Right] {
            for j in arm.joints() {
                let i = j.index();
                assert!(
                    (s.joints[i] - rest[i]).abs() < 0.01,
                    "{} moved to {} at {} s",
                    j.name(),
                    s.joints[i],
                    s.t
                );
            }
        }
        for (i, &(lo, hi)) in POSITION_LIMITS.iter().enumerate() {
            assert!((lo..=hi).contains(&s.joints[i]));
        }
    }
}

#[test]
fn under_faults_the_grasp_recovers_or_stops_safely() {
    let shared = shared();
    for seed in [4u64, 5] {
        let cup = placement(shared, seed);
        let r = run_trial(
            shared,
            cup,
            &TrialOptions {
                faults: Faults::rough(),
                ..TrialOptions::new(seed)
            },
        )
        .unwrap();
        // Dropped and skewed pairs, bus timeouts and stale states never make a joint jump or
        // a finger touch; with these rates the grasp still succeeds.
        assert_eq!((r.collisions, r.limit_violations), (0, 0), "seed {seed}");
        assert!(
            r.success,
            "seed {seed}: phase {}, {}",
            r.final_phase.name(),
            r.account
        );
    }
}

#[test]
fn the_same_seed_gives_the_same_grasp() {
    let shared = shared();
    let cup = placement(shared, 6);
    let run = || {
        let r = run_trial(
            shared,
            cup,
            &TrialOptions {
                record: true,
                max_seconds: 3.0,
                ..TrialOptions::new(6)
            },
        )
        .unwrap();
        r.samples.iter().map(|s| s.joints).collect::<Vec<_>>()
    };
    assert_eq!(run(), run());
}
