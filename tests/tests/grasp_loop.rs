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

fn placement(shared: &Shared, seed: u64) -> Pose {
    shared
        .sampler
        .sample(&mut Rng::new(seed), 1_000_000)
        .expect("a graspable pose")
        .cup_in_torso
}

#[test]
fn cups_in_the_graspable_workspace_are_grasped_and_lifted() {
    let shared = Shared::new().unwrap();
    for seed in [1u64, 2, 3] {
        let cup = placement(&shared, seed);
        let r = run_trial(&shared, cup, &TrialOptions::new(seed)).unwrap();
        assert!(
            r.success,
            "seed {seed}: cup at {:?} not grasped: phase {}, {}",
            cup.translation,
            r.final_phase.name(),
            r.account
        );
        assert_eq!((r.collisions, r.limit_violations), (0, 0), "seed {seed}");
        let t = r.time_to_grasp_s.expect("a success has a grasp time");
        assert!((1.0..20.0).contains(&t), "seed {seed}: {t} s");
        assert!(r.stats.first_detection.is_some());
    }
}

#[test]
fn a_cup_out_of_reach_is_reported_and_the_arms_stay_put() {
    let shared = Shared::new().unwrap();
    // In full view of both cameras, handle sideways, but beyond either arm's reach.
    let cup = Pose::new(Mat3::from_rotation_z(1.6), Vec3::new(0.29, 0.0, -0.04));
    assert!(shared.sampler.in_view(&cup) && shared.sampler.grasp(&cup).is_none());
    let r = run_trial(
        &shared,
        cup,
        &TrialOptions {
            max_seconds: 4.0,
            record: true,
            ..TrialOptions::new(9)
        },
    )
    .unwrap();
    assert!(!r.success);
    assert_eq!(r.final_phase, Phase::Unreachable, "{:?}", r.stats);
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
    let shared = Shared::new().unwrap();
    for seed in [4u64, 5] {
        let cup = placement(&shared, seed);
        let r = run_trial(
            &shared,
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
    let shared = Shared::new().unwrap();
    let cup = placement(&shared, 6);
    let run = || {
        let r = run_trial(
            &shared,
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
