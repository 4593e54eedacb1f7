//! hal-nao's LoLA client against hal-mock's LoLA simulator: decoded states equal to what the
//! simulator sent, and every fault seen, answered and logged. (The 10 000-cycle soak is in
//! `lola_soak.rs`, its own test binary, so it does not share the two cores with these.)

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use grab_core::robot::JointCommand;
use grab_hal::bus::{Error as _, ErrorKind, JointBus};
use grab_hal_mock::lola_sim::{LolaSim, LolaSimConfig, Numbers, SimFault, SimState};
use grab_hal_nao::bus::{LolaBus, LolaConfig, LolaEvent};
use grab_hal_nao::lola::{DecodeError, LolaState};

/// The tests here run against the simulator's real-time clock: one at a time, so two of them
/// never share the two cores of a CI machine (their deadlines are a few milliseconds).
static REAL_TIME: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> MutexGuard<'static, ()> {
    REAL_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn socket(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("grab-lola-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("robocup")
}

fn same(client: &LolaState, sent: &SimState) -> bool {
    let ints = |n: &Numbers| match n {
        Numbers::Ints(v) => v.iter().map(|x| *x as f32).collect::<Vec<_>>(),
        Numbers::Floats(v) => v.clone(),
        Numbers::Texts(_) => Vec::new(),
    };
    sent.positions().as_deref() == Some(&client.position[..])
        && sent.stiffness == client.stiffness
        && sent.temperature == client.temperature
        && sent.current == client.current
        && sent.battery == client.battery
        && sent.accelerometer == client.accelerometer
        && sent.gyroscope == client.gyroscope
        && sent.angles == client.angles
        && sent.sonar == client.sonar
        && sent.fsr == client.fsr
        && sent.touch == client.touch
        && ints(&sent.status) == client.status
        && sent
            .robot_config
            .iter()
            .zip(&client.robot_config)
            .all(|(a, b)| a.as_str() == b.as_str())
}

#[test]
fn decoded_states_round_trip_what_the_simulator_sent() {
    let _real_time = one_at_a_time();
    let path = socket("roundtrip");
    let sim = LolaSim::spawn(LolaSimConfig {
        keep_states: 1_000,
        max_states: Some(300),
        ..LolaSimConfig::new(&path, 6.0)
    })
    .unwrap();
    let mut bus = LolaBus::connect(LolaConfig::time_scaled(&path, 6.0)).unwrap();
    let mut seen = Vec::new();
    let start = Instant::now();
    while seen.len() < 250 && start.elapsed() < Duration::from_secs(30) {
        if let Ok(s) = bus.read_state() {
            seen.push(bus.latest_state());
            // Move the arm so successive states differ.
            let mut cmd = JointCommand::hold_measured(&s);
            cmd.stiffness = [0.8; 25];
            cmd.position[2] = 1.5 - 0.004 * seen.len() as f32;
            bus.write_command(&cmd).unwrap();
        }
    }
    assert!(sim.wait(Duration::from_secs(10)));
    let sent = sim.sent_states();
    assert!(seen.len() >= 250);
    // Every state the client decoded is one the simulator sent, in order.
    let mut k = 0;
    for (n, c) in seen.iter().enumerate() {
        while k < sent.len() && !same(c, &sent[k].1) {
            k += 1;
        }
        assert!(k < sent.len(), "client state {n} matches no sent state");
        k += 1;
    }
    assert_eq!(c_robot(&seen[0]), "P0000073A07S94700017");
    // The arm followed: the body moved toward the commanded shoulder pitch.
    assert!(sim.body().position[2] < 1.3, "{}", sim.body().position[2]);
}

fn c_robot(s: &LolaState) -> &str {
    s.robot_config[0].as_str()
}

#[test]
fn faults_are_errors_answered_with_safe_commands_and_logged() {
    let _real_time = one_at_a_time();
    let scale = 2.0; // 6 ms period: headroom for a shared machine
    let mut faults = BTreeMap::new();
    faults.insert(20, SimFault::Truncate(500));
    faults.insert(40, SimFault::WrongType);
    faults.insert(60, SimFault::MissingKey);
    faults.insert(80, SimFault::ExtraKey);
    faults.insert(100, SimFault::FloatStatus);
    faults.insert(120, SimFault::Garbage);
    faults.insert(140, SimFault::Stall(Duration::from_millis(150)));
    faults.insert(160, SimFault::Restart(Duration::from_millis(100)));
    let path = socket("faults");
    let sim = LolaSim::spawn(LolaSimConfig {
        max_states: Some(220),
        faults,
        ..LolaSimConfig::new(&path, scale)
    })
    .unwrap();
    let config = LolaConfig {
        read_timeout: Duration::from_millis(60),
        backoff_min: Duration::from_millis(5),
        backoff_max: Duration::from_millis(40),
        ..LolaConfig::time_scaled(&path, scale)
    };
    let mut bus = LolaBus::connect(config).unwrap();
    let mut errors: BTreeMap<String, u32> = BTreeMap::new();
    let mut good = 0;
    let start = Instant::now();
    while !sim.is_finished() && start.elapsed() < Duration::from_secs(20) {
        match bus.read_state() {
            Ok(s) => {
                good += 1;
                let _ = bus.write_command(&JointCommand::hold_measured(&s));
            }
            Err(e) => {
                let kind = e.kind();
                assert!(
                    matches!(
                        kind,
                        ErrorKind::Protocol | ErrorKind::Timeout | ErrorKind::Disconnected
                    ),
                    "{e}"
                );
                *errors.entry(format!("{kind:?}")).or_default() += 1;
            }
        }
    }
    assert!(sim.is_finished(), "the simulator did not finish");
    let stats = bus.stats();
    let events = bus.drain_events();
    drop(bus);
    let sim_stats = sim.stop();
    let bad: Vec<DecodeError> = events
        .iter()
        .filter_map(|e| match e {
            LolaEvent::BadMessage { error, .. } => Some(*error),
            _ => None,
        })
        .collect();
    // Each broken message was seen as what it was; the valid odd ones (extra key, float status)
    // were not rejected.
    assert!(bad.contains(&DecodeError::Truncated), "{bad:?}");
    assert!(
        bad.contains(&DecodeError::WrongType { key: "Position" }),
        "{bad:?}"
    );
    assert!(
        bad.contains(&DecodeError::MissingKey { key: "Position" }),
        "{bad:?}"
    );
    assert!(bad.contains(&DecodeError::Malformed), "{bad:?}");
    assert!(bad.len() <= 6, "{bad:?}");
    // Nothing lost in the log: every counted rejection and safe command is an event.
    assert_eq!(stats.events_dropped, 0);
    assert_eq!(bad.len() as u64, stats.bad_messages);
    let safe = events
        .iter()
        .filter(|e| matches!(e, LolaEvent::SafeCommand { .. }))
        .count() as u64;
    assert_eq!(safe, stats.late + stats.bad_message_answers);
    assert!(stats.bad_message_answers >= 3, "{stats:?}");
    // The stall was a timeout, the restart a disconnection followed by a reconnection.
    assert!(
        errors.get("Timeout").copied().unwrap_or(0) >= 1,
        "{errors:?}"
    );
    assert!(
        errors.get("Protocol").copied().unwrap_or(0) >= 3,
        "{errors:?}"
    );
    assert_eq!(stats.connects, 2, "{stats:?}");
    assert!(stats.disconnects >= 1);
    assert!(events
        .iter()
        .any(|e| matches!(e, LolaEvent::Disconnected { .. })));
    assert_eq!(sim_stats.connections, 2);
    assert!(good >= 180, "{good} good states of 220");
    // Every state the client could see was answered, faulty ones with the safe command.
    // (Unless the client saw itself descheduled past a period: overdue or skipped.)
    assert!(
        sim_stats.missed <= stats.overdue + stats.skipped,
        "{sim_stats:?} {stats:?}"
    );
    assert_eq!(sim_stats.bad_commands, 0);
}

#[test]
fn a_late_controller_gets_the_safe_command_sent_for_it() {
    let _real_time = one_at_a_time();
    // Real time (12 ms period, 8 ms answer budget): a faster clock leaves too little slack
    // for a loaded CI machine's scheduling.
    let scale = 1.0;
    let path = socket("late");
    let sim = LolaSim::spawn(LolaSimConfig {
        max_states: Some(120),
        ..LolaSimConfig::new(&path, scale)
    })
    .unwrap();
    let mut bus = LolaBus::connect(LolaConfig::time_scaled(&path, scale)).unwrap();
    let mut cycles = 0;
    let mut slow = 0;
    let start = Instant::now();
    while !sim.is_finished() && start.elapsed() < Duration::from_secs(10) {
        let Ok(s) = bus.read_state() else { continue };
        cycles += 1;
        if cycles % 10 == 0 && cycles <= 100 {
            // Miss the budget (8 ms); the safe command must go out before the next state (12 ms).
            std::thread::sleep(Duration::from_micros(9_000));
            slow += 1;
        }
        bus.write_command(&JointCommand::hold_measured(&s)).unwrap();
    }
    let stats = bus.stats();
    let events = bus.drain_events();
    drop(bus);
    let sim_stats = sim.stop();
    assert!(slow >= 8);
    assert!(stats.late >= slow, "{stats:?}");
    assert!(stats.late_commands >= slow, "{stats:?}");
    assert!(events
        .iter()
        .any(|e| matches!(e, LolaEvent::LateCommand { .. })));
    assert!(
        sim_stats.missed <= stats.overdue + stats.skipped,
        "{sim_stats:?} {stats:?}"
    );
    assert!(stats.overdue + stats.skipped <= 6, "{stats:?}");
    assert_eq!(
        sim_stats.extra_commands, 0,
        "late commands are dropped, not sent twice"
    );
}

#[test]
fn the_bus_waits_for_a_robot_that_comes_up_later() {
    let _real_time = one_at_a_time();
    let path = socket("later");
    let config = LolaConfig {
        read_timeout: Duration::from_millis(30),
        backoff_min: Duration::from_millis(5),
        backoff_max: Duration::from_millis(20),
        ..LolaConfig::time_scaled(&path, 4.0)
    };
    let mut bus = LolaBus::connect(config).unwrap();
    let e = bus.read_state().unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Disconnected);
    let sim = LolaSim::spawn(LolaSimConfig::new(&path, 4.0)).unwrap();
    let start = Instant::now();
    let state = loop {
        assert!(start.elapsed() < Duration::from_secs(5), "never connected");
        if let Ok(s) = bus.read_state() {
            break s;
        }
    };
    bus.write_command(&JointCommand::hold_measured(&state))
        .unwrap();
    let events = bus.drain_events();
    assert!(events
        .iter()
        .any(|e| matches!(e, LolaEvent::ConnectFailed { .. })));
    assert!(events
        .iter()
        .any(|e| matches!(e, LolaEvent::Connected { .. })));
    drop(bus);
    sim.stop();
}
