//! The generic frame loop against the simulated NAO: pacing, faults, safety limits, determinism.

use grab_core::controller::{Controller, FrameInput, KeyPosture, PostureController, PosturePhase};
use grab_core::joints::{Arm, JOINT_COUNT, POSITION_LIMITS, SPEED_LIMITS};
use grab_core::robot::JointCommand;
use grab_hal::bus;
use grab_hal::camera;
use grab_hal::frame_loop::{CommandSource, CycleError, FrameLoop, StereoStatus};
use grab_hal_mock::faults::Faults;
use grab_hal_mock::sim::{SimConfig, SimNao};
use proptest::prelude::*;

const SCRIPT: [KeyPosture; 3] = [
    KeyPosture {
        arm: [0.35, 0.25, -1.0, -0.7, 0.0],
        hand: 1.0,
        dwell_us: 100_000,
    },
    KeyPosture {
        arm: [0.35, 0.25, -1.0, -0.7, 0.0],
        hand: 0.0,
        dwell_us: 100_000,
    },
    KeyPosture {
        arm: [1.5, 0.15, -1.2, -0.5, 0.0],
        hand: 0.0,
        dwell_us: 0,
    },
];

fn small(seed: u64, faults: Faults) -> SimConfig {
    SimConfig {
        seed,
        width: 32,
        height: 24,
        faults,
        ..SimConfig::default()
    }
}

/// A controller with a bug: it asks for absurd positions. The loop must keep the robot safe.
struct Wild(u32);
impl Controller for Wild {
    fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
        self.0 += 1;
        let mut c = JointCommand::hold(input.joints, 1.0);
        for (i, p) in c.position.iter_mut().enumerate() {
            *p = match (self.0 + i as u32) % 4 {
                0 => 100.0,
                1 => -100.0,
                2 => f32::NAN,
                _ => *p,
            };
        }
        c.stiffness[0] = 7.0;
        c
    }
}

#[test]
fn script_completes_and_frames_arrive_at_thirty_hertz() {
    let sim = SimNao::new(small(1, Faults::none()));
    let mut ctl = PostureController::new(Arm::Left, &SCRIPT, 0.5);
    let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
    let mut n = 0;
    while ctl.phase() != PosturePhase::Done && n < 2000 {
        lp.cycle(&mut ctl).unwrap();
        n += 1;
    }
    assert_eq!(ctl.phase(), PosturePhase::Done);
    let s = lp.stats();
    let secs = sim.time().as_micros() as f64 * 1e-6;
    let rate = s.frames as f64 / secs;
    assert!((28.0..=31.0).contains(&rate), "{rate} frames/s");
    assert_eq!(s.cycles, n as u64);
    assert_eq!(sim.counters().commands, n as u64);
    let b = sim.body();
    assert!((b.position[Arm::Left.joints()[0].index()] - 1.5).abs() < 0.01);
}

#[test]
fn a_wild_controller_never_moves_a_joint_past_its_limits_or_speed() {
    let sim = SimNao::new(small(2, Faults::none()));
    let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
    let mut ctl = Wild(0);
    let mut prev = sim.body().position;
    for _ in 0..300 {
        let r = lp.cycle(&mut ctl).unwrap();
        assert!(!r.limits.is_clean());
        let cmd = *lp.last_command().unwrap();
        assert!(cmd.is_within_limits());
        let b = sim.body();
        for i in 0..JOINT_COUNT {
            let (lo, hi) = POSITION_LIMITS[i];
            assert!(b.position[i] >= lo && b.position[i] <= hi);
            // Measured over one 12 ms bus period (plus encoder-noise-free truth).
            assert!((b.position[i] - prev[i]).abs() <= SPEED_LIMITS[i] * 0.012 + 1e-5);
        }
        prev = b.position;
    }
}

#[test]
fn faults_are_reported_and_survived() {
    let faults = Faults {
        drop_frame: 0.2,
        skew: 0.2,
        skew_us: 20_000,
        bus_timeout: 0.1,
        stale_state: 0.1,
    };
    let sim = SimNao::new(small(3, faults));
    let mut ctl = PostureController::new(Arm::Left, &SCRIPT, 0.5);
    let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
    let (mut timeouts, mut repeated, mut skewed, mut dropped) = (0, 0, 0, 0);
    for _ in 0..3000 {
        match lp.cycle(&mut ctl) {
            Ok(r) => {
                if r.source == CommandSource::Repeated {
                    repeated += 1;
                }
                match r.stereo {
                    StereoStatus::Failed(camera::ErrorKind::Skew) => skewed += 1,
                    StereoStatus::Failed(camera::ErrorKind::Dropped) => dropped += 1,
                    _ => {}
                }
            }
            Err(e) => {
                assert!(matches!(e, CycleError::Bus(_)));
                assert_eq!(e.bus_kind(), Some(bus::ErrorKind::Timeout));
                timeouts += 1;
            }
        }
        if ctl.phase() == PosturePhase::Done {
            break;
        }
    }
    assert_eq!(
        ctl.phase(),
        PosturePhase::Done,
        "the script must finish despite faults"
    );
    let c = sim.counters();
    assert!(timeouts > 0 && repeated > 0 && skewed > 0 && dropped > 0);
    assert_eq!(timeouts, c.bus_timeouts);
    assert_eq!(repeated, c.stale_states);
    assert_eq!(skewed, c.skewed_frames);
    assert_eq!(dropped, c.dropped_frames);
    let s = lp.stats();
    assert_eq!(s.stale_states, c.stale_states);
    assert_eq!(s.camera_skew + s.camera_dropped, skewed + dropped);
}

#[test]
fn the_same_seed_gives_the_same_run() {
    let run = |seed| {
        let sim = SimNao::new(small(seed, Faults::rough()));
        let mut ctl = PostureController::new(Arm::Left, &SCRIPT, 0.5);
        let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
        let mut trace = Vec::new();
        for _ in 0..400 {
            let r = lp
                .cycle(&mut ctl)
                .map(|r| (r.now, r.stereo, r.source))
                .map_err(|e| e.bus_kind());
            trace.push((r, sim.body().position));
        }
        trace
    };
    assert_eq!(run(9), run(9));
    assert_ne!(run(9), run(10));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Whatever the faults and the controller, the simulated joints stay within limits and speeds.
    #[test]
    fn limits_hold_under_random_faults(
        seed in 0u64..1000,
        drop in 0.0f64..0.5, skew in 0.0f64..0.5, timeout in 0.0f64..0.3, stale in 0.0f64..0.3,
        wild in any::<bool>(),
    ) {
        let faults = Faults { drop_frame: drop, skew, skew_us: 15_000, bus_timeout: timeout, stale_state: stale };
        let sim = SimNao::new(small(seed, faults));
        let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
        let mut posture = PostureController::new(Arm::Right, &SCRIPT, 1.0);
        let mut wild_ctl = Wild(seed as u32);
        let mut prev = sim.body().position;
        for _ in 0..150 {
            let _ = if wild { lp.cycle(&mut wild_ctl) } else { lp.cycle(&mut posture) };
            let b = sim.body();
            for i in 0..JOINT_COUNT {
                let (lo, hi) = POSITION_LIMITS[i];
                prop_assert!(b.position[i] >= lo && b.position[i] <= hi);
                prop_assert!((b.position[i] - prev[i]).abs() <= SPEED_LIMITS[i] * 0.012 + 1e-5);
            }
            prev = b.position;
        }
    }
}
