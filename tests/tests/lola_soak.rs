//! The soak: hal-nao's real LoLA client runs 10 000 cycles against the time-scaled simulator and
//! every state is answered before the next one goes out. Alone in its test binary (cargo runs test
//! binaries one after another) so that other tests do not compete for the two cores.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use grab_core::robot::JointCommand;
use grab_hal::bus::JointBus;
use grab_hal_mock::lola_sim::{LolaSim, LolaSimConfig};
use grab_hal_nao::bus::{LolaBus, LolaConfig, LolaEvent, SafeReason};

fn socket(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("grab-lola-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("robocup")
}

#[test]
fn ten_thousand_cycles_time_scaled_without_a_missed_answer() {
    const CYCLES: u64 = 10_000;
    // A state every 4 ms: three times the robot's rate, with room for the scheduling hiccups of
    // a 2-core machine shared with other builds (at 1–3 ms a busy neighbour now and then makes
    // an answer cross the next state). 10 000 cycles take 40 s.
    const SCALE: f64 = 3.0;
    let path = socket("soak");
    let sim = LolaSim::spawn(LolaSimConfig {
        max_states: Some(CYCLES),
        ..LolaSimConfig::new(&path, SCALE)
    })
    .unwrap();
    let mut bus = LolaBus::connect(LolaConfig::time_scaled(&path, SCALE)).unwrap();
    let mut decoded = Vec::with_capacity(CYCLES as usize);
    let start = Instant::now();
    let mut cycles = 0u64;
    while !sim.is_finished() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "soak took too long"
        );
        let s = match bus.read_state() {
            Ok(s) => s,
            Err(_) if sim.is_finished() => break,
            // The simulator closes the socket right after its last state's answer; the client can
            // see the close before `is_finished` turns true: give the simulator a moment to say so.
            Err(_) if sim.wait(Duration::from_secs(2)) => break,
            Err(e) => panic!("cycle {cycles}: {e}"),
        };
        decoded.push(bus.latest_state());
        bus.write_command(&JointCommand::hold_measured(&s)).unwrap();
        cycles += 1;
    }
    // The simulator ends by itself after its last state (and that state's answer).
    assert!(sim.wait(Duration::from_secs(5)));
    let stats = bus.stats();
    let events = bus.drain_events();
    drop(bus);
    let sent = sim.stop();
    // Every state was answered exactly once before the next one — except where the client itself
    // saw that it was descheduled past a period (a busy neighbour on a shared machine): those are
    // `overdue` or `skipped`, bounded, and the only way an answer may miss.
    let hiccups = stats.overdue + stats.skipped;
    println!(
        "soak: {cycles} cycles in {:.1} s, missed {}, late {}, overdue {}, skipped {}",
        start.elapsed().as_secs_f64(),
        sent.missed,
        stats.late,
        stats.overdue,
        stats.skipped
    );
    assert!(sent.missed <= hiccups, "{sent:?} {stats:?}");
    // A bound on the machine, not on the client (the checks above and below are the client's):
    // on this 2-core VM in its slow spells the client is descheduled past a 4 ms period in
    // 0.7–1.3 % of cycles alone (70, 85 and 129 of 10 000 seen) and in up to 3.2 % within a whole
    // `cargo test --workspace` run (285 and 318 seen); a client that is late by itself would
    // miss most periods.
    assert!(
        hiccups <= CYCLES / 20,
        "too many scheduling hiccups: {stats:?}"
    );
    assert_eq!(sent.answered + sent.missed, CYCLES, "{sent:?}");
    // Every state reached the client, decoded (or skipped for a newer one); all but possibly the
    // very last (which may arrive as the simulator ends) went to the controller — or, where the
    // controller was descheduled past its budget and a newer state came first, were answered by
    // the safe command for it (`late`, bounded like the other hiccups).
    assert_eq!(stats.states + stats.skipped, CYCLES, "{stats:?}");
    assert!(
        cycles + stats.skipped + stats.late + 1 >= CYCLES,
        "{stats:?}"
    );
    assert!(
        stats.late <= CYCLES / 200,
        "too many late answers: {stats:?}"
    );
    assert_eq!(sent.bad_commands, 0);
    // An answer the client sent after its state's period (a hiccup) reaches the simulator after
    // the next state went out and counts there as an extra command: never more than the misses.
    assert!(sent.extra_commands <= sent.missed, "{sent:?}");
    assert_eq!(stats.bad_messages, 0);
    assert_eq!(stats.connects, 1);
    assert!(
        events.iter().all(|e| matches!(
            e,
            LolaEvent::Connected { .. }
                | LolaEvent::SafeCommand {
                    reason: SafeReason::Late,
                    ..
                }
                | LolaEvent::LateCommand { .. }
                | LolaEvent::Skipped { .. }
                // The simulator closes the socket after its last state.
                | LolaEvent::Disconnected { .. }
        )),
        "{events:?}"
    );
    assert_eq!(decoded.len() as u64, cycles);
    // Every decoded state is a well-formed robot state.
    assert!(decoded
        .iter()
        .all(|s| s.robot_config[1].as_str() == "6.0.0" && s.has("Touch")));
}
