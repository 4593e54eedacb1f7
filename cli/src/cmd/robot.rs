//! `grab robot`: run on the NAO through hal-nao (LoLA joint bus, V4L2 stereo cameras).
//!
//! * `grab robot --lola SOCKET --no-camera --cycles N` — the link check any LoLA peer can run:
//!   answer N state messages, each with a command holding the measured posture at the measured
//!   stiffness, and print `{"cycles":N,"late":k,"latency_us":{"median":..,"p999":..}}` (plus a few
//!   extra counters). `late` counts states answered by the bus's safe command because the answer
//!   missed its budget.
//! * Without `--no-camera` and `--cycles` it runs the frame loop on the robot (cameras, bus,
//!   clock). The grasp controller is not in the core yet: for now the loop runs a controller that
//!   holds the posture, so the cameras, pairing, bus and limiter run for real.
//! * `--sim` starts hal-mock's LoLA simulator on SOCKET in this process first (no robot needed).

use std::cell::RefCell;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::rc::Rc;
use std::time::{Duration, Instant};

use clap::Args;
use grab_core::controller::{Controller, FrameInput};
use grab_core::image::StereoPair;
use grab_core::robot::JointCommand;
use grab_hal::bus::{Error as _, ErrorKind, JointBus};
use grab_hal::camera::{self, StereoCamera, StereoConfig};
use grab_hal::frame_loop::FrameLoop;
use grab_hal_mock::lola_sim::{LolaSim, LolaSimConfig};
use grab_hal_nao::bus::{LolaBus, LolaConfig, DEFAULT_SOCKET};
use grab_hal_nao::clock::MonotonicClock;
use grab_hal_nao::replay::{Recorder, RecordingBus, RecordingCamera};
use grab_hal_nao::v4l2::device::V4l2Device;
use grab_hal_nao::v4l2::{Camera, CameraConfig, V4l2Stereo};

use super::CmdResult;
use crate::cli_err;

/// Arguments of `grab robot`.
#[derive(Args, Debug)]
pub struct RobotArgs {
    /// The LoLA Unix socket of the robot.
    #[arg(long, default_value = DEFAULT_SOCKET)]
    lola: PathBuf,
    /// Do not open the cameras (joint bus only).
    #[arg(long)]
    no_camera: bool,
    /// Answer this many states, then stop and print the summary. Without it the loop runs until
    /// the robot goes away.
    #[arg(long)]
    cycles: Option<u64>,
    /// Left camera device.
    #[arg(long, default_value = "/dev/video0")]
    left: PathBuf,
    /// Right camera device.
    #[arg(long, default_value = "/dev/video1")]
    right: PathBuf,
    /// Largest accepted time-stamp difference of a stereo pair, µs.
    #[arg(long, default_value_t = 5_000)]
    max_skew_us: u64,
    /// Fixed exposure of both cameras, µs (default: the driver's automatic exposure).
    #[arg(long)]
    exposure_us: Option<u32>,
    /// Fixed gain of both cameras (default: automatic gain).
    #[arg(long)]
    gain: Option<i32>,
    /// Record states, commands and stereo pairs to this log (replayable, see hal-nao's README).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Start hal-mock's LoLA simulator on the socket first (testing without a robot).
    #[arg(long)]
    sim: bool,
    /// Speed-up of the simulator (with --sim): 1 = the robot's 12 ms period.
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
    /// Give up when no state arrives for this many seconds.
    #[arg(long, default_value_t = 5.0)]
    give_up_s: f64,
}

/// The controller of the frame loop until the grasp controller lands: hold the measured posture.
pub struct HoldPosture;

impl Controller for HoldPosture {
    fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
        JointCommand::hold_measured(input.joints)
    }
}

/// Run `grab robot`.
pub fn run(args: &RobotArgs) -> CmdResult {
    if !(args.time_scale.is_finite() && args.time_scale >= 1.0) {
        return Err(cli_err!("--time-scale must be a number >= 1"));
    }
    if !(args.give_up_s.is_finite() && args.give_up_s > 0.0) {
        return Err(cli_err!("--give-up-s must be a positive number of seconds"));
    }
    if args.cycles == Some(0) {
        return Err(cli_err!("--cycles must be at least 1"));
    }
    let sim = if args.sim {
        Some(
            LolaSim::spawn(LolaSimConfig::new(&args.lola, args.time_scale)).map_err(|e| {
                cli_err!("cannot start the simulator on {}: {e}", args.lola.display())
            })?,
        )
    } else {
        None
    };
    let scale = if args.sim { args.time_scale } else { 1.0 };
    let config = LolaConfig::time_scaled(&args.lola, scale);
    let clock = MonotonicClock::new();
    let bus = LolaBus::with_clock(config, clock)
        .map_err(|e| cli_err!("cannot start the LoLA bus: {e}"))?;
    let summary = if args.no_camera && args.cycles.is_some() {
        let mut recorder = match &args.record {
            Some(path) => Some(open_recorder(path)?),
            None => None,
        };
        let mut v = hold_cycles(
            bus,
            args.cycles.unwrap_or(1),
            args.give_up_s,
            recorder.as_mut(),
        )?;
        if let (Some(r), Some(path)) = (recorder.as_mut(), &args.record) {
            r.flush().map_err(|e| cli_err!("{}: {e}", path.display()))?;
            v["recorded"] =
                serde_json::json!({"path": path.display().to_string(), "records": r.records()});
        }
        v
    } else {
        frame_loop(args, bus, clock)?
    };
    drop(sim);
    println!("{summary}");
    Ok(())
}

fn open_recorder(path: &PathBuf) -> CmdResult<Recorder<BufWriter<File>>> {
    let file = File::create(path).map_err(|e| cli_err!("cannot create {}: {e}", path.display()))?;
    Recorder::new(BufWriter::new(file)).map_err(|e| cli_err!("{}: {e}", path.display()))
}

/// Answer `cycles` states with the measured posture (recording states and commands if asked);
/// the contract's JSON.
pub fn hold_cycles(
    mut bus: LolaBus,
    cycles: u64,
    give_up_s: f64,
    mut recorder: Option<&mut Recorder<BufWriter<File>>>,
) -> CmdResult<serde_json::Value> {
    let give_up = Duration::from_secs_f64(give_up_s);
    let mut latencies: Vec<u64> = Vec::with_capacity(cycles as usize);
    let mut last_good = Instant::now();
    let mut errors = serde_json::Map::new();
    while (latencies.len() as u64) < cycles {
        match bus.read_state() {
            Ok(s) => {
                last_good = Instant::now();
                let command = JointCommand::hold_measured(&s);
                match bus.write_command(&command) {
                    Ok(()) => latencies.push(bus.last_latency_us().unwrap_or(0)),
                    Err(e) => count(&mut errors, e.kind()),
                }
                if let Some(r) = recorder.as_mut() {
                    // After the answer: recording never delays the robot.
                    r.state(&s)
                        .and_then(|()| r.command(s.time, &command))
                        .map_err(|e| cli_err!("recording failed: {e}"))?;
                }
            }
            Err(e) => {
                count(&mut errors, e.kind());
                if last_good.elapsed() > give_up {
                    return Err(cli_err!(
                        "no state from {} for {give_up_s} s: {e}",
                        bus.config().socket.display()
                    ));
                }
            }
        }
    }
    let stats = bus.stats();
    // A late answer (dropped after the safe command went out) counts with the time it came.
    latencies.sort_unstable();
    let q = |p: f64| latencies[((latencies.len() - 1) as f64 * p).round() as usize];
    Ok(serde_json::json!({
        "cycles": cycles,
        "late": stats.late,
        "latency_us": {"median": q(0.5), "p999": q(0.999), "max": latencies[latencies.len() - 1]},
        "skipped": stats.skipped,
        "overdue": stats.overdue,
        "bad_messages": stats.bad_messages,
        "reconnects": stats.connects.saturating_sub(1),
        "errors": errors,
    }))
}

fn count(errors: &mut serde_json::Map<String, serde_json::Value>, kind: ErrorKind) {
    let key = format!("{kind:?}").to_lowercase();
    let n = errors.get(&key).and_then(|v| v.as_u64()).unwrap_or(0);
    errors.insert(key, (n + 1).into());
}

/// The camera slot of the frame loop: the stereo head, or none.
enum Eyes {
    Stereo(Box<V4l2Stereo<V4l2Device>>),
    Blind,
}

impl StereoCamera for Eyes {
    type Error = camera::ErrorKind;
    fn read_pair(&mut self) -> Result<StereoPair<'_>, camera::ErrorKind> {
        match self {
            Eyes::Stereo(s) => s.read_pair(),
            Eyes::Blind => Err(camera::ErrorKind::NoNewFrame),
        }
    }
}

fn open_eyes(args: &RobotArgs, clock: MonotonicClock) -> CmdResult<Eyes> {
    if args.no_camera {
        return Ok(Eyes::Blind);
    }
    let config = CameraConfig {
        exposure_us: args.exposure_us,
        gain: args.gain,
        ..CameraConfig::default()
    };
    let open = |path: &PathBuf| -> CmdResult<Camera<V4l2Device>> {
        let dev =
            V4l2Device::open(path).map_err(|e| cli_err!("cannot open {}: {e}", path.display()))?;
        Camera::open(dev, config).map_err(|e| cli_err!("{}: {e}", path.display()))
    };
    let left = open(&args.left)?;
    let right = open(&args.right)?;
    Ok(Eyes::Stereo(Box::new(V4l2Stereo::new(
        left,
        right,
        StereoConfig {
            max_skew_us: args.max_skew_us,
        },
        clock.origin_raw_us(),
    ))))
}

fn frame_loop(
    args: &RobotArgs,
    bus: LolaBus,
    clock: MonotonicClock,
) -> CmdResult<serde_json::Value> {
    let eyes = open_eyes(args, clock)?;
    let give_up = Duration::from_secs_f64(args.give_up_s);
    match &args.record {
        Some(path) => {
            let file = File::create(path)
                .map_err(|e| cli_err!("cannot create {}: {e}", path.display()))?;
            let rec = Rc::new(RefCell::new(
                Recorder::new(BufWriter::new(file))
                    .map_err(|e| cli_err!("{}: {e}", path.display()))?,
            ));
            let mut lp = FrameLoop::new(
                RecordingCamera::new(eyes, rec.clone()),
                RecordingBus::new(bus, rec.clone()),
                clock,
            );
            let mut v = drive(&mut lp, args.cycles, give_up)?;
            let mut r = rec.borrow_mut();
            r.flush().map_err(|e| cli_err!("{}: {e}", path.display()))?;
            v["recorded"] =
                serde_json::json!({"path": path.display().to_string(), "records": r.records()});
            Ok(v)
        }
        None => {
            let mut lp = FrameLoop::new(eyes, bus, clock);
            drive(&mut lp, args.cycles, give_up)
        }
    }
}

fn drive<C: StereoCamera, B: JointBus>(
    lp: &mut FrameLoop<C, B, MonotonicClock>,
    cycles: Option<u64>,
    give_up: Duration,
) -> CmdResult<serde_json::Value> {
    let mut controller = HoldPosture;
    let mut last_good = Instant::now();
    let mut errors = serde_json::Map::new();
    while cycles.is_none_or(|n| lp.stats().cycles < n) {
        match lp.cycle(&mut controller) {
            Ok(_) => last_good = Instant::now(),
            Err(e) => {
                if let Some(k) = e.bus_kind() {
                    count(&mut errors, k);
                }
                if last_good.elapsed() > give_up {
                    if cycles.is_none() && lp.stats().cycles > 0 {
                        break; // the robot went away after a run: report it
                    }
                    return Err(cli_err!("the robot stopped answering: {e:?}"));
                }
            }
        }
    }
    let s = lp.stats();
    Ok(serde_json::json!({
        "cycles": s.cycles,
        "frames": s.frames,
        "stale_states": s.stale_states,
        "camera_dropped": s.camera_dropped,
        "camera_skew": s.camera_skew,
        "camera_other": s.camera_other,
        "limited": s.limited,
        "errors": errors,
        "controller": "hold posture (the grasp controller plugs in here)",
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hold_cycles_against_the_simulator_prints_the_contract() {
        let dir = std::env::temp_dir().join(format!("grab-robot-cmd-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let sock = dir.join("robocup");
        let sim = LolaSim::spawn(LolaSimConfig::new(&sock, 3.0)).unwrap();
        let bus = LolaBus::connect(LolaConfig::time_scaled(&sock, 3.0)).unwrap();
        let v = hold_cycles(bus, 200, 5.0, None).unwrap();
        let stats = sim.stop();
        let hiccups = v["overdue"].as_u64().unwrap() + v["skipped"].as_u64().unwrap();
        assert_eq!(v["cycles"], 200);
        assert!(v["late"].as_u64().is_some());
        let med = v["latency_us"]["median"].as_u64().unwrap();
        let p999 = v["latency_us"]["p999"].as_u64().unwrap();
        assert!(med <= p999);
        assert!(stats.missed <= hiccups, "{stats:?} {v}");
        assert!(stats.commands >= 200);
    }

    #[test]
    fn the_frame_loop_runs_blind_on_the_simulator_and_records_a_replayable_log() {
        let dir = std::env::temp_dir().join(format!("grab-robot-loop-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("run.grablog");
        let args = RobotArgs {
            lola: dir.join("robocup"),
            no_camera: true,
            cycles: Some(60),
            left: PathBuf::from("/dev/null"),
            right: PathBuf::from("/dev/null"),
            max_skew_us: 5_000,
            exposure_us: None,
            gain: None,
            record: Some(log.clone()),
            sim: true,
            time_scale: 3.0,
            give_up_s: 5.0,
        };
        let sim = LolaSim::spawn(LolaSimConfig::new(&args.lola, 3.0)).unwrap();
        let clock = MonotonicClock::new();
        let bus = LolaBus::with_clock(LolaConfig::time_scaled(&args.lola, 3.0), clock).unwrap();
        let v = frame_loop(&args, bus, clock).unwrap();
        let stats = sim.stop();
        assert_eq!(v["cycles"], 60);
        assert_eq!(v["frames"], 0);
        // Scheduling hiccups only (see lola_soak: up to 3 % of periods on a loaded 2-core VM;
        // 4 of 60 seen here once while other jobs ran).
        assert!(stats.missed <= 6, "{stats:?}");
        let parsed = grab_hal_nao::replay::Log::read(&log).unwrap();
        assert_eq!(parsed.states(), 60);
        assert_eq!(parsed.records.len(), 120);
    }

    #[test]
    fn no_robot_is_an_error_not_a_hang() {
        let bus = LolaBus::connect(LolaConfig {
            read_timeout: Duration::from_millis(20),
            ..LolaConfig::time_scaled("/nonexistent/robocup", 1.0)
        })
        .unwrap();
        let e = hold_cycles(bus, 5, 0.2, None).unwrap_err();
        assert!(e.0.contains("no state"), "{e}");
    }
}
