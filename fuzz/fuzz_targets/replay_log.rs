//! The replay log reader (`.grablog`, `Log::parse`, what `grab replay` and the desktop player
//! read; written by `grab robot --record`). A log that parses writes back through the `Recorder`
//! to bytes that parse to the same records, byte for byte again (so nothing is lost but the
//! unknown records, the cut tail and a pair's duplicated time stamp), and plays back through the
//! bus, camera and clock traits: every state once, in order, each pair at most once.
#![no_main]

use grab_core::image::{CameraImage, GrayImage, StereoPair};
use grab_hal::bus::JointBus;
use grab_hal::camera::StereoCamera;
use grab_hal::clock::Clock;
use grab_hal_nao::replay::{Log, Record, Recorder, MAGIC};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let log = match Log::parse(data) {
        Ok(l) => l,
        Err(e) => {
            assert!(!e.to_string().is_empty());
            return;
        }
    };
    assert!(data.starts_with(MAGIC));
    assert!(log.truncated_tail < data.len());
    let canonical = write(&log);
    let again = Log::parse(&canonical).expect("a written log parses");
    assert_eq!((again.truncated_tail, again.unknown), (0, 0));
    assert_eq!(again.records.len(), log.records.len());
    assert!(
        write(&again) == canonical,
        "writing a parsed log is not stable"
    );
    // Writing back loses nothing but what the records do not keep: a pair's duplicated time,
    // the time stamps of setup and model records, the tag of a touch state whose touch is zero.
    let simple = log.unknown == 0
        && log.truncated_tail == 0
        && !log
            .records
            .iter()
            .any(|r| matches!(r, Record::Pair(_) | Record::Setup(_) | Record::Model(_)))
        && !has_zero_touch_state(data);
    if simple {
        assert!(
            canonical == data,
            "states and commands write back to their bytes"
        );
    }

    // Play it back as the frame loop would: events, a state (or a recorded failed read), the
    // substitute, the clock, the camera, then a command.
    let (mut bus, mut camera, mut clock) = log.player();
    let mut states = 0;
    let mut failed = 0;
    let mut pairs = 0;
    loop {
        let _ = bus.take_events();
        if bus.at_end() {
            break;
        }
        match bus.read_state() {
            Ok(s) => {
                states += 1;
                let _ = bus.take_substitute();
                let _ = clock.now().unwrap();
                if let Ok(p) = camera.read_pair() {
                    check_pair(&p);
                    pairs += 1;
                }
                let _ = bus.write_command(&grab_core::robot::JointCommand::hold_measured(&s));
            }
            Err(_) if bus.at_end() => break,
            Err(_) => failed += 1,
        }
    }
    assert_eq!(states, log.states());
    let recorded_failures = log
        .records
        .iter()
        .filter(|r| matches!(r, Record::BusError(..)));
    assert!(failed <= recorded_failures.count());
    assert!(pairs <= log.pairs());
    assert_eq!(bus.commands().len(), states);
});

/// Whether the file holds a touch state (tag 4) whose touch sensors are all zero bits (written
/// back as a plain state, tag 1).
fn has_zero_touch_state(data: &[u8]) -> bool {
    let mut at = MAGIC.len();
    while at + 13 <= data.len() {
        let len = u32::from_le_bytes([data[at + 9], data[at + 10], data[at + 11], data[at + 12]])
            as usize;
        let Some(end) = (at + 13).checked_add(len).filter(|e| *e <= data.len()) else {
            break;
        };
        if data[at] == 4 && len == 456 && data[at + 13 + 400..end].iter().all(|b| *b == 0) {
            return true;
        }
        at = end;
    }
    false
}

fn check_pair(p: &StereoPair<'_>) {
    let (w, h) = (p.left.image.width(), p.left.image.height());
    assert!(w >= 1 && h >= 1);
    assert_eq!((p.right.image.width(), p.right.image.height()), (w, h));
    let _ = p.left.image.get(w - 1, h - 1).expect("last pixel");
}

fn write(log: &Log) -> Vec<u8> {
    let mut rec = Recorder::new(Vec::new()).unwrap();
    for r in &log.records {
        match r {
            Record::State(s) => rec.state(s).unwrap(),
            Record::Command(t, c) => rec.command(*t, c).unwrap(),
            Record::Substitute(t, c) => rec.substitute(*t, c).unwrap(),
            Record::Clock(t) => rec.clock(*t).unwrap(),
            Record::BusError(t, k) => rec.bus_error(*t, *k).unwrap(),
            Record::Event(t, code) => rec.event(*t, *code).unwrap(),
            Record::Setup(text) => rec.setup(text).unwrap(),
            Record::Model(m) => rec.model(m).unwrap(),
            Record::Pair(p) => {
                let (w, h) = (p.width, p.height);
                let img = |px| {
                    GrayImage::new_checked(px, w, h, w)
                        .expect("a parsed pair's planes fit its size")
                };
                rec.pair(&StereoPair {
                    left: CameraImage {
                        image: img(&p.left),
                        time: p.left_time,
                        exposure_us: p.exposure_us,
                    },
                    right: CameraImage {
                        image: img(&p.right),
                        time: p.right_time,
                        exposure_us: p.exposure_us,
                    },
                })
                .unwrap();
            }
        }
    }
    rec.into_inner().unwrap()
}
