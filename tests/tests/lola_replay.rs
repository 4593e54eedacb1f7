//! Record a run of the frame loop on the simulated NAO, replay the log through the same traits
//! and get the same commands back.

use std::cell::RefCell;
use std::rc::Rc;

use grab_core::controller::{KeyPosture, PostureController};
use grab_core::joints::Arm;
use grab_hal::frame_loop::FrameLoop;
use grab_hal_mock::sim::{SimConfig, SimNao};
use grab_hal_nao::replay::{Log, Record, Recorder, RecordingBus, RecordingCamera};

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
fn a_recorded_run_replays_to_the_same_commands() {
    let sim = SimNao::new(SimConfig {
        width: 32,
        height: 24,
        ..SimConfig::default()
    });
    let rec = Rc::new(RefCell::new(Recorder::new(Vec::new()).unwrap()));
    let mut lp = FrameLoop::new(
        RecordingCamera::new(sim.camera(), rec.clone()),
        RecordingBus::new(sim.bus(), rec.clone()),
        sim.clock(),
    );
    let mut controller = PostureController::new(Arm::Left, &SCRIPT, 0.5);
    for _ in 0..200 {
        lp.cycle(&mut controller).unwrap();
    }
    let frames = lp.stats().frames;
    drop(lp);
    let bytes = Rc::try_unwrap(rec)
        .ok()
        .unwrap()
        .into_inner()
        .into_inner()
        .unwrap();
    let log = Log::parse(&bytes).unwrap();
    assert_eq!(log.states(), 200);
    assert_eq!(log.pairs() as u64, frames);
    let recorded: Vec<_> = log
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Command(_, c) => Some(*c),
            _ => None,
        })
        .collect();

    let (bus, camera, clock) = log.player();
    let mut replay = FrameLoop::new(camera, bus, clock);
    let mut controller = PostureController::new(Arm::Left, &SCRIPT, 0.5);
    while replay.cycle(&mut controller).is_ok() {}
    assert_eq!(
        replay.stats().frames,
        frames,
        "the same pairs reached the controller"
    );
    let (_, bus, _) = replay.into_parts();
    assert_eq!(bus.commands(), recorded);

    // A log cut anywhere in its last record still replays everything before it.
    let cut = Log::parse(&bytes[..bytes.len() - 7]).unwrap();
    assert!(cut.truncated_tail > 0);
    assert_eq!(cut.states(), 200);
}
