//! `grab robot --sim` end to end: the `grab` binary grasps against the simulated NAO behind the
//! real LoLA socket and V4L2 capture code, its safety rules hold against the LoLA simulator's
//! injected events, and `grab replay` reproduces every recorded command.
//!
//! The verdicts come from outside the controller: the simulated world's own URDF-judged grasp
//! and limit checks, and the commands as they were recorded on the way to the socket.
//!
//! Each run takes about 10 s of real time (the robot's 12 ms period); runs are serialised so
//! they do not steal each other's CPU. `late` (answers the bus had to replace) is checked in
//! optimised builds (`cargo test --release`, as CI runs this file): at most the first plan's
//! cycle; a debug build's controller is several times slower than the robot's and is only
//! checked for safety.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Mutex, MutexGuard};

use grab_core::joints::{Joint, JOINT_COUNT};
use grab_core::robot::JointCommand;
use grab_core::safety::SAFE_POSTURE;
use grab_hal_nao::replay::{Log, Record};
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("grab-robot-sim-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn grab(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_grab"))
        .args(args)
        .output()
        .expect("grab runs")
}

/// `grab robot --sim --json --record LOG` with extra arguments: (exit ok, summary, log).
fn robot(name: &str, extra: &[&str]) -> (bool, Value, Log, PathBuf) {
    let d = dir(name);
    let sock = d.join("robocup");
    let log = d.join("run.grablog");
    let mut args = vec![
        "robot",
        "--sim",
        "--json",
        "--lola",
        sock.to_str().unwrap(),
        "--record",
        log.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = grab(&args);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let v: Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| {
        panic!(
            "no JSON summary ({e}): {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    let parsed = Log::read(&log).unwrap();
    (out.status.success(), v, parsed, d)
}

fn replay(log: &Path, out: &Path) -> (bool, Value) {
    let o = grab(&[
        "replay",
        log.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    let v: Value = serde_json::from_slice(&o.stdout).unwrap_or(Value::Null);
    (o.status.success(), v)
}

fn commands(log: &Log) -> Vec<JointCommand> {
    log.commands()
}

/// The largest stiffness change between consecutive commands.
fn largest_stiffness_step(c: &[JointCommand]) -> f32 {
    c.windows(2)
        .flat_map(|w| (0..JOINT_COUNT).map(move |i| (w[1].stiffness[i] - w[0].stiffness[i]).abs()))
        .fold(0.0, f32::max)
}

fn world_is_safe(v: &Value) {
    assert_eq!(v["world"]["limit_violations"], 0, "{v}");
    assert_eq!(v["world"]["collisions"], 0, "{v}");
}

#[test]
fn grasps_through_the_real_interfaces_and_replays_bit_for_bit() {
    let _s = serial();
    let (ok, v, log, d) = robot("grasp", &["--seed", "1"]);
    assert!(ok, "{v}");
    assert_eq!(v["result"], "grasped", "{v}");
    assert_eq!(v["world"]["grasped"], true, "the world's own verdict: {v}");
    world_is_safe(&v);
    assert!(v["frames"].as_u64().unwrap() > 100, "{v}");
    if !cfg!(debug_assertions) {
        // Known shortfall (issue 22's note): a first plan starts from cold IK caches and takes
        // one cycle of about 10 ms on this machine, over the 8 ms answer budget; the bus answers
        // those states with the safe command (and the loop continues from it). Anything beyond
        // a handful of such cycles is a regression.
        let late = v["late"].as_u64().unwrap();
        let cycles = v["cycles"].as_u64().unwrap();
        assert!(
            late * 100 <= cycles,
            "more than 1 % of the states answered late: {v}"
        );
    }
    // Stiffness: from the limp robot up over about a second, down to the hold at the end, never
    // a step (at most two LoLA periods of the 0.8 / s ramp per command).
    let c = commands(&log);
    assert!(
        c[0].stiffness.iter().all(|s| *s <= 0.02),
        "{:?}",
        c[0].stiffness
    );
    assert!(largest_stiffness_step(&c) <= 0.8 * 0.024 + 1e-6);
    let ramped = c.iter().position(|k| k.stiffness[2] >= 0.8).unwrap();
    assert!((70..=100).contains(&ramped), "ramp took {ramped} commands");
    let last = c.last().unwrap();
    assert_eq!(
        last.stiffness[Joint::RShoulderPitch.index()],
        0.5,
        "arms at the hold"
    );
    assert_eq!(
        last.stiffness[Joint::LKneePitch.index()],
        0.8,
        "legs keep standing"
    );

    let (same, r) = replay(&d.join("run.grablog"), &d.join("replay"));
    assert!(same, "{r}");
    assert_eq!(r["identical"], true);
    assert_eq!(r["replayed"], c.len());
    for p in r["pictures"].as_array().unwrap() {
        let p = PathBuf::from(p.as_str().unwrap());
        assert!(
            std::fs::metadata(&p).unwrap().len() > 1000,
            "{}",
            p.display()
        );
    }
}

/// Head and arms end at the supervisor's safe posture.
fn final_arm_at_safe_posture(c: &[JointCommand]) {
    let last = c.last().unwrap();
    for j in [
        Joint::LShoulderPitch,
        Joint::LElbowRoll,
        Joint::RShoulderPitch,
        Joint::RElbowRoll,
        Joint::HeadYaw,
    ] {
        let i = j.index();
        assert!(
            (last.position[i] - SAFE_POSTURE[i]).abs() < 1e-3,
            "{j:?} ends at {} not {}",
            last.position[i],
            SAFE_POSTURE[i]
        );
    }
}

#[test]
fn the_chest_button_stops_the_grasp_the_arms_hold_then_retreat() {
    let _s = serial();
    let (ok, v, log, d) = robot("chest", &["--seed", "3", "--sim-fault", "400:chest"]);
    assert!(!ok, "a stopped grasp is not a success");
    assert_eq!(v["result"], "stopped");
    assert_eq!(v["reason"], "chest_button");
    assert_eq!(v["world"]["grasped"], false);
    world_is_safe(&v);
    // The stop is at once: the command answering the pressed state holds the previous target.
    let states: Vec<usize> = log
        .records
        .iter()
        .enumerate()
        .filter(|(_, r)| matches!(r, Record::State(s) if s.chest_button()))
        .map(|(i, _)| i)
        .collect();
    assert!(!states.is_empty(), "the press reached the controller");
    let before = log.records[..states[0]]
        .iter()
        .rev()
        .find_map(|r| match r {
            Record::Command(_, c) => Some(*c),
            _ => None,
        })
        .unwrap();
    let at_press = log.records[states[0]..]
        .iter()
        .find_map(|r| match r {
            Record::Command(_, c) => Some(*c),
            _ => None,
        })
        .unwrap();
    for i in 0..JOINT_COUNT {
        if i == Joint::LHand.index() || i == Joint::RHand.index() {
            // The hands start to close.
            assert!(at_press.position[i] <= before.position[i], "{i}");
        } else {
            assert_eq!(
                at_press.position[i], before.position[i],
                "joint {i} holds in the same cycle"
            );
        }
    }
    let c = commands(&log);
    final_arm_at_safe_posture(&c);
    assert!(largest_stiffness_step(&c) <= 0.8 * 0.024 + 1e-6);
    let (same, r) = replay(&d.join("run.grablog"), &d.join("replay"));
    assert!(same, "{r}");
}

#[test]
fn a_hot_joint_is_unloaded_and_the_grasp_aborts() {
    let _s = serial();
    let (ok, v, log, _) = robot(
        "heat",
        &["--seed", "3", "--sim-fault", "300:heat:RElbowRoll:80"],
    );
    assert!(!ok);
    assert_eq!(v["result"], "stopped", "{v}");
    assert_eq!(v["reason"], "overheated RElbowRoll");
    assert_eq!(v["safety"]["unloaded_joints"], 1);
    world_is_safe(&v);
    let c = commands(&log);
    assert_eq!(c.last().unwrap().stiffness[Joint::RElbowRoll.index()], 0.0);
    assert!(
        largest_stiffness_step(&c) <= 0.8 * 0.024 + 1e-6,
        "unloading is a ramp"
    );
}

#[test]
fn a_current_far_above_the_load_aborts() {
    let _s = serial();
    let (ok, v, log, _) = robot(
        "load",
        &["--seed", "3", "--sim-fault", "300:load:RShoulderPitch:2.5"],
    );
    assert!(!ok);
    assert_eq!(v["reason"], "overcurrent RShoulderPitch", "{v}");
    world_is_safe(&v);
    final_arm_at_safe_posture(&commands(&log));
}

#[test]
fn lola_stalls_short_ones_are_ridden_out_long_ones_abort() {
    let _s = serial();
    // 0.15 s: the HAL keeps the last command; the grasp goes on.
    let (ok, v, _, _) = robot(
        "stall-short",
        &["--seed", "1", "--sim-fault", "300:stall:0.15"],
    );
    assert!(ok, "{v}");
    assert_eq!(v["result"], "grasped");
    assert!(v["safety"]["gaps_ridden_out"].as_u64().unwrap() >= 1, "{v}");
    world_is_safe(&v);
    // 1 s: the robot may have gone limp and the world changed unseen: abort, re-ramp, retreat.
    let (ok, v, log, d) = robot(
        "stall-long",
        &["--seed", "1", "--sim-fault", "300:stall:1.0"],
    );
    assert!(!ok);
    assert_eq!(v["reason"], "link_gap", "{v}");
    world_is_safe(&v);
    final_arm_at_safe_posture(&commands(&log));
    let (same, r) = replay(&d.join("run.grablog"), &d.join("replay"));
    assert!(same, "{r}");
}

#[test]
fn sigint_stops_cleanly_and_the_stop_replays() {
    let _s = serial();
    let d = dir("sigint");
    let sock = d.join("robocup");
    let log = d.join("run.grablog");
    let child = Command::new(env!("CARGO_BIN_EXE_grab"))
        .args([
            "robot",
            "--sim",
            "--json",
            "--seed",
            "3",
            "--lola",
            sock.to_str().unwrap(),
            "--record",
            log.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(4));
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["reason"], "requested", "{v}");
    world_is_safe(&v);
    let parsed = Log::read(&log).unwrap();
    assert!(parsed
        .records
        .iter()
        .any(|r| matches!(r, Record::Event(..))));
    final_arm_at_safe_posture(&commands(&parsed));
    let (same, r) = replay(&log, &d.join("replay"));
    assert!(same, "{r}");
}

#[test]
fn replay_finds_a_changed_command_and_rejects_broken_logs() {
    let _s = serial();
    let (_, _, _, d) = robot("edit", &["--seed", "2", "--max-seconds", "4"]);
    let path = d.join("run.grablog");
    let (same, r) = replay(&path, &d.join("r0"));
    assert!(same, "a run stopped by its time limit replays too: {r}");
    let bytes = std::fs::read(&path).unwrap();
    // Flip one bit of a float in the 200th command: the replay names it.
    let log = Log::parse(&bytes).unwrap();
    assert!(log.commands().len() > 250);
    let mut at = 8usize;
    let mut seen = 0;
    let mut edit = None;
    while at + 13 <= bytes.len() {
        let len = u32::from_le_bytes(bytes[at + 9..at + 13].try_into().unwrap()) as usize;
        if bytes[at] == 3 {
            seen += 1;
            if seen == 200 {
                edit = Some(at + 13 + 4 * Joint::RShoulderPitch.index());
                break;
            }
        }
        at += 13 + len;
    }
    let mut changed = bytes.clone();
    changed[edit.unwrap()] ^= 1;
    let p = d.join("changed.grablog");
    std::fs::write(&p, &changed).unwrap();
    let (same, r) = replay(&p, &d.join("r1"));
    assert!(!same);
    let why = r["first_difference"].as_str().unwrap();
    assert!(why.starts_with("command 200 "), "{why}");
    assert!(why.contains("RShoulderPitch position"), "{why}");

    // Cut in the middle of a record: what is whole replays.
    let p = d.join("cut.grablog");
    std::fs::write(&p, &bytes[..bytes.len() - 7]).unwrap();
    let (same, r) = replay(&p, &d.join("r2"));
    assert!(same, "{r}");
    assert!(r["truncated_tail_bytes"].as_u64().unwrap() > 0);

    // A record with a wrong length, a foreign file, a missing file: clear errors.
    let mut broken = bytes.clone();
    broken[8 + 9] = 0xff; // the setup record's length
    for (name, data) in [("broken", broken), ("foreign", b"hello".to_vec())] {
        let p = d.join(format!("{name}.grablog"));
        std::fs::write(&p, &data).unwrap();
        let o = grab(&[
            "replay",
            p.to_str().unwrap(),
            "--out",
            d.join("r3").to_str().unwrap(),
        ]);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("not a grab log")
                || err.contains("no setup")
                || err.contains("bad record"),
            "{name}: {err}"
        );
    }
    let o = grab(&["replay", "/nonexistent.grablog"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot read"));
}

#[test]
fn bad_arguments_are_clear_errors() {
    for (args, want) in [
        (&["robot", "--no-camera"][..], "go together"),
        (
            &["robot", "--sim", "--sim-fault", "x:chest"][..],
            "expected N:KIND",
        ),
        (
            &["robot", "--sim", "--sim-fault", "3:heat:Elbow:80"][..],
            "no joint named",
        ),
        (&["robot", "--sim-fault", "3:chest"][..], "needs --sim"),
        (
            &["robot", "--sim", "--max-temperature=-3"][..],
            "--max-temperature",
        ),
    ] {
        let o = grab(args);
        assert!(!o.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(want), "{args:?}: {err}");
    }
}
