//! Zero allocation, proven: the core's per-frame functions run under a counting global allocator
//! and must not allocate once. Grows with the core.

use grab_core::controller::{Controller, FrameInput, KeyPosture, PostureController};
use grab_core::image::{CameraImage, GrayImage, StereoPair};
use grab_core::joints::Arm;
use grab_core::motion::limit_command;
use grab_core::robot::{JointCommand, JointState};
use grab_core::time::Instant;
use grab_tests::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// The counter itself works: an allocation inside the closure is seen. Without this, a broken
/// counter would make every other test here pass vacuously.
#[test]
fn the_counter_sees_a_vec() {
    let (v, n) = count_allocations(|| vec![1u8; 100]);
    assert_eq!(v.len(), 100);
    assert!(n >= 1, "the counting allocator missed a Vec allocation");
}

const SCRIPT: [KeyPosture; 2] = [
    KeyPosture {
        arm: [0.3, 0.2, -0.5, -0.8, 0.0],
        hand: 1.0,
        dwell_us: 50_000,
    },
    KeyPosture {
        arm: [1.4, 0.1, -1.2, -0.4, 0.0],
        hand: 0.0,
        dwell_us: 0,
    },
];

#[test]
fn controller_cycle_and_limiter_do_not_allocate() {
    let pixels = vec![128u8; 640 * 480];
    let mut state = JointState::zeroed();
    let mut previous = JointCommand::hold(&state, 0.8);
    let mut controller = PostureController::new(Arm::Left, &SCRIPT, 0.5);
    let ((), n) = count_allocations(|| {
        for k in 0..500u64 {
            let now = Instant::from_micros(k * 12_000);
            state.time = now;
            let image = GrayImage::new_checked(&pixels, 640, 480, 640).unwrap();
            let cam = CameraImage {
                image,
                time: now,
                exposure_us: 8_000,
            };
            let stereo = (k % 3 == 0).then_some(StereoPair {
                left: cam,
                right: cam,
            });
            let mut cmd = controller.step(&FrameInput {
                now,
                joints: &state,
                stereo,
                previous: &previous,
            });
            limit_command(&previous, &mut cmd, 0.012);
            state.position = cmd.position;
            previous = cmd;
        }
    });
    assert_eq!(n, 0, "the core allocated {n} times in 500 cycles");
}

/// The whole generic frame loop (hal) over the simulated NAO, after its buffers exist: no
/// allocation per cycle, with faults switched on.
#[test]
fn frame_loop_cycles_do_not_allocate() {
    use grab_hal::frame_loop::FrameLoop;
    use grab_hal_mock::faults::Faults;
    use grab_hal_mock::sim::{SimConfig, SimNao};
    let sim = SimNao::new(SimConfig {
        width: 64,
        height: 48,
        faults: Faults::rough(),
        ..SimConfig::default()
    });
    let mut controller = PostureController::new(Arm::Right, &SCRIPT, 0.5);
    let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
    let _ = lp.cycle(&mut controller);
    let ((), n) = count_allocations(|| {
        for _ in 0..500 {
            let _ = lp.cycle(&mut controller);
        }
    });
    assert_eq!(n, 0, "the frame loop allocated {n} times in 500 cycles");
}
