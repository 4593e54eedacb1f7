//! The frame loop's own overhead: one cycle of the generic loop with the posture controller on the
//! simulated NAO (no images), against the cost of the simulated bus alone.

use grab_core::controller::{KeyPosture, PostureController};
use grab_core::joints::Arm;
use grab_hal::bus::JointBus;
use grab_hal::frame_loop::FrameLoop;
use grab_hal_mock::sim::{SimConfig, SimNao};

use super::{time, Bench};

const SCRIPT: [KeyPosture; 2] = [
    KeyPosture {
        arm: [0.3, 0.2, -0.5, -0.8, 0.0],
        hand: 1.0,
        dwell_us: 0,
    },
    KeyPosture {
        arm: [1.4, 0.1, -1.2, -0.4, 0.0],
        hand: 0.0,
        dwell_us: 0,
    },
];

/// Register the frame-loop stages.
pub fn register(b: &mut Bench) {
    if !b.wants("frame_loop_cycle") {
        return;
    }
    // Tiny images: this measures the loop, not the renderer.
    let config = SimConfig {
        width: 8,
        height: 8,
        frame_period_us: u64::MAX,
        ..SimConfig::default()
    };
    let sim = SimNao::new(config);
    let mut controller = PostureController::new(Arm::Left, &SCRIPT, 0.5);
    let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
    let t = time(b.budget_ms, || {
        let _ = lp.cycle(&mut controller);
    });
    let bus_sim = SimNao::new(config);
    let mut bus = bus_sim.bus();
    let peer = time(b.budget_ms, || {
        let _ = bus.read_state();
    });
    b.push_ns("frame_loop_cycle", t)
        .limit("sim_bus_read_only", peer.median_ns);
}
