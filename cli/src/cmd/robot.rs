//! `grab robot`: run on the NAO through hal-nao (LoLA joint bus, V4L2 stereo cameras).
//!
//! * `grab robot --lola SOCKET --no-camera --cycles N` — the link check any LoLA peer can run:
//!   answer N state messages, each with a command holding the measured posture at the measured
//!   stiffness, and print `{"cycles":N,"late":k,"latency_us":{"median":..,"p999":..}}` (plus a few
//!   extra counters). `late` counts states answered by the bus's safe command because the answer
//!   missed its budget.
//! * `grab robot [--lola SOCKET] [--left DEV --right DEV] [--calib CAL.json] [--model MESH]` —
//!   the grasp: the core's grasp controller under the safety supervisor
//!   ([`grab_core::safety`]) in the frame loop over `LolaBus`, `V4l2Stereo` and
//!   `MonotonicClock`. Phases are printed (stderr) as they change; exit 0 holding the object,
//!   non-zero with the reason otherwise. `--record LOG` writes everything the controller saw
//!   (`grab replay LOG` re-runs it bit for bit).
//! * `--sim [--seed S]`: hardware in the loop without hardware ([`crate::hil`]): the simulated
//!   NAO serves the LoLA socket at the robot's 12 ms period and feeds the cameras' V4L2 queues;
//!   this side runs exactly the robot's code. `--json` prints the contract's summary:
//!   `{"result":"grasped","time_to_grasp_s":..,"cycles":..,"late":0,"frames":..,
//!   "compute_ms_per_frame":{"median":..,"p99":..}}`.

use std::cell::RefCell;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Args;
use grab_core::robot::JointCommand;
use grab_core::safety::{SafetyConfig, SafetyPhase, StopReason, Supervisor};
use grab_hal::bus::{Error as _, ErrorKind, JointBus};
use grab_hal::camera::{StereoCamera, StereoConfig};
use grab_hal::clock::Clock;
use grab_hal::frame_loop::{FrameLoop, StereoStatus};
use grab_hal_mock::lola_sim::{LolaSim, LolaSimConfig, SimFault};
use grab_hal_nao::bus::{LolaBus, LolaConfig, DEFAULT_SOCKET};
use grab_hal_nao::clock::MonotonicClock;
use grab_hal_nao::replay::{
    Recorder, RecordingBus, RecordingCamera, RecordingClock, EVENT_STOP_REQUESTED, EVENT_TIME_LIMIT,
};
use grab_hal_nao::v4l2::device::V4l2Device;
use grab_hal_nao::v4l2::{Camera, CameraConfig, CaptureDevice, V4l2Stereo};
use serde_json::{json, Value};

use super::CmdResult;
use crate::cli_err;
use crate::hil::{FeedDevice, Hil, HilSetup};
use crate::robot_run::{
    committed_maps_crc32, median_p99, pose_value, with_stack, Observation, RunSetup, Stack,
    Supervised,
};

/// Arguments of `grab robot`.
#[derive(Args, Debug)]
#[command(after_help = "On a robot:\n  \
    grab robot --calib stereo.json --record run.grablog\n  \
  grasps the object in front of it (the built-in mug unless --model), printing the phases.\n  \
  The chest button stops it at once (the arms hold, then go to the safe posture); so do a joint\n  \
  over --max-temperature, a current over --max-current for 3 cycles, SIGINT/SIGTERM (twice: exit\n  \
  at once) and a LoLA gap over 0.3 s. Without a robot:\n  \
    grab robot --sim --seed 3 --json\n  \
  runs the same code against the simulated NAO behind the real socket and capture code.\n  \
    grab replay run.grablog --out replay/\n  \
  re-runs a recorded run at a desk and checks every command bit for bit.")]
pub struct RobotArgs {
    /// The LoLA Unix socket of the robot.
    #[arg(long, default_value = DEFAULT_SOCKET)]
    lola: PathBuf,
    /// Do not open the cameras (joint bus only; with --cycles: the link check).
    #[arg(long)]
    no_camera: bool,
    /// Link check: answer this many states holding the measured posture, print the summary.
    #[arg(long)]
    cycles: Option<u64>,
    /// Left camera device.
    #[arg(long, default_value = "/dev/video0")]
    left: PathBuf,
    /// Right camera device.
    #[arg(long, default_value = "/dev/video1")]
    right: PathBuf,
    /// Stereo calibration (the contracts' JSON; its intrinsics and image size are used, the eyes
    /// are mounted as `EyeMount::DEFAULT`). Default: the NAO's nominal 640×480 intrinsics.
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Object model: an OBJ mesh (built at start) or a model blob. Default: the built-in mug.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Up axis of an OBJ --model (x, y, z, -x, -y, -z).
    #[arg(long, default_value = "z")]
    up_axis: String,
    /// Largest accepted time-stamp difference of a stereo pair, µs.
    #[arg(long, default_value_t = 5_000)]
    max_skew_us: u64,
    /// Fixed exposure of both cameras, µs (default: the driver's automatic exposure).
    #[arg(long)]
    exposure_us: Option<u32>,
    /// Fixed gain of both cameras (default: automatic gain).
    #[arg(long)]
    gain: Option<i32>,
    /// Record everything the controller saw to this log (`grab replay LOG` re-runs it).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Hardware in the loop without hardware: the simulated NAO serves the LoLA socket and the
    /// cameras' V4L2 queues (the socket path is then created by this process).
    #[arg(long)]
    sim: bool,
    /// Seed of the simulated world with --sim (where the cup stands, noise, clutter): the same
    /// placement as `grab demo --seed S`.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Speed-up of the simulator (with --sim): 1 = the robot's 12 ms period.
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
    /// Give up when no state arrives for this many seconds.
    #[arg(long, default_value_t = 5.0)]
    give_up_s: f64,
    /// Stop (supervised) when the object is not held after this many seconds.
    #[arg(long, default_value_t = 60.0)]
    max_seconds: f64,
    /// A joint hotter than this (°C) is unloaded and the grasp stops.
    #[arg(long, default_value_t = 75.0)]
    max_temperature: f32,
    /// A head or arm joint drawing more than this (A) for 3 cycles stops the grasp.
    #[arg(long, default_value_t = 1.2)]
    max_current: f32,
    /// Print the summary as JSON (phases still go to stderr).
    #[arg(long)]
    json: bool,
    /// With --sim: inject a fault or event at LoLA state N (repeatable): `N:chest[:STATES]` (the
    /// chest button), `N:heat:JOINT:CELSIUS`, `N:load:JOINT:AMPS` (a current from then on),
    /// `N:stall:SECONDS`, `N:restart:SECONDS`, `N:truncate:BYTES`, `N:garbage`. JOINT is a LoLA
    /// name (`RShoulderPitch`) or index.
    #[arg(long = "sim-fault", value_name = "N:KIND[:ARGS]")]
    sim_faults: Vec<String>,
}

/// Parse a `--sim-fault` (see [`RobotArgs`]).
pub fn parse_sim_fault(text: &str) -> Result<(u64, SimFault), String> {
    let parts: Vec<&str> = text.split(':').collect();
    let bad = || {
        format!("--sim-fault {text:?}: expected N:KIND[:ARGS], e.g. 400:chest or 300:heat:RElbowRoll:80")
    };
    let n: u64 = parts
        .first()
        .and_then(|p| p.parse().ok())
        .filter(|n| *n > 0)
        .ok_or_else(bad)?;
    let num = |i: usize| -> Result<f64, String> {
        parts
            .get(i)
            .and_then(|p| p.parse::<f64>().ok())
            .filter(|x| x.is_finite() && *x >= 0.0)
            .ok_or_else(bad)
    };
    let joint = |i: usize| -> Result<usize, String> {
        let p = parts.get(i).ok_or_else(bad)?;
        if let Ok(k) = p.parse::<usize>() {
            return (k < grab_core::joints::JOINT_COUNT)
                .then_some(k)
                .ok_or_else(|| format!("--sim-fault {text:?}: joint index {k} is not below 25"));
        }
        grab_core::joints::ALL_JOINTS
            .iter()
            .position(|j| j.name() == *p)
            .ok_or_else(|| format!("--sim-fault {text:?}: no joint named {p:?}"))
    };
    let secs = |i: usize| num(i).map(Duration::from_secs_f64);
    let fault = match (parts.get(1).copied(), parts.len()) {
        (Some("chest"), 2) => SimFault::Press {
            index: 0,
            states: 25,
        },
        (Some("chest"), 3) => SimFault::Press {
            index: 0,
            states: num(2)? as u64,
        },
        (Some("heat"), 4) => SimFault::Heat {
            joint: joint(2)?,
            celsius: num(3)? as f32,
        },
        (Some("load"), 4) => SimFault::Load {
            joint: joint(2)?,
            amps: num(3)? as f32,
        },
        (Some("stall"), 3) => SimFault::Stall(secs(2)?),
        (Some("restart"), 3) => SimFault::Restart(secs(2)?),
        (Some("truncate"), 3) => SimFault::Truncate(num(2)? as usize),
        (Some("garbage"), 2) => SimFault::Garbage,
        _ => return Err(bad()),
    };
    Ok((n, fault))
}

/// Run `grab robot`.
pub fn run(args: &RobotArgs) -> CmdResult {
    if !(args.time_scale.is_finite() && args.time_scale >= 1.0) {
        return Err(cli_err!("--time-scale must be a number >= 1"));
    }
    if !(args.give_up_s.is_finite() && args.give_up_s > 0.0) {
        return Err(cli_err!("--give-up-s must be a positive number of seconds"));
    }
    if !(args.max_seconds.is_finite() && args.max_seconds > 0.0) {
        return Err(cli_err!(
            "--max-seconds must be a positive number of seconds"
        ));
    }
    if args.cycles == Some(0) {
        return Err(cli_err!("--cycles must be at least 1"));
    }
    if args.no_camera != args.cycles.is_some() {
        return Err(cli_err!(
            "--no-camera and --cycles go together (the link check); the grasp needs the cameras"
        ));
    }
    if args.no_camera {
        return link_check(args);
    }
    grasp(args)
}

/// The link check: hold the measured posture for `--cycles` states.
fn link_check(args: &RobotArgs) -> CmdResult {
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
    let clock = MonotonicClock::new();
    let bus = LolaBus::with_clock(LolaConfig::time_scaled(&args.lola, scale), clock)
        .map_err(|e| cli_err!("cannot start the LoLA bus: {e}"))?;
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
    drop(sim);
    println!("{v}");
    Ok(())
}

/// How a grasp run ended.
enum Ending {
    /// The supervisor reached a final phase (finished, or stopped at the safe posture).
    Final(SafetyPhase),
    /// No state from the robot for `--give-up-s`.
    LostRobot(String),
}

/// Head and arm joints (not legs): what `--max-current` applies to.
fn is_leg(i: usize) -> bool {
    use grab_core::joints::Joint;
    (Joint::LHipYawPitch.index()..=Joint::RAnkleRoll.index()).contains(&i)
}

/// The supervisor's settings from the command line.
fn safety_config(args: &RobotArgs) -> CmdResult<SafetyConfig> {
    if !(args.max_temperature.is_finite() && args.max_temperature > 0.0) {
        return Err(cli_err!(
            "--max-temperature must be a positive number of °C"
        ));
    }
    if !(args.max_current.is_finite() && args.max_current > 0.0) {
        return Err(cli_err!("--max-current must be a positive number of A"));
    }
    let mut s = SafetyConfig {
        max_temperature_c: args.max_temperature,
        ..SafetyConfig::default()
    };
    for (i, c) in s.max_current_a.iter_mut().enumerate() {
        if !is_leg(i) {
            *c = args.max_current;
        }
    }
    Supervisor::new(s).map_err(|e| cli_err!("safety settings: {e}"))?;
    Ok(s)
}

/// SIGINT/SIGTERM set the returned flag (the grasp stops, supervised); a second one exits at
/// once with status 130.
fn stop_on_signals() -> CmdResult<Arc<AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(sig, 130, flag.clone())
            .and_then(|_| signal_hook::flag::register(sig, flag.clone()))
            .map_err(|e| cli_err!("cannot watch signal {sig}: {e}"))?;
    }
    Ok(flag)
}

/// The grasp on the robot (or on the simulated NAO behind the real interfaces with `--sim`).
fn grasp(args: &RobotArgs) -> CmdResult {
    let (left, right) = match &args.calib {
        Some(p) => {
            let rig = crate::formats::calib::read_calibration(p)?;
            (rig.left, rig.right)
        }
        None => {
            let k = crate::trials::intrinsics_for(640, 480);
            (k, k)
        }
    };
    let model_blob = match &args.model {
        Some(p) => {
            let up = crate::model_build::parse_up_axis(&args.up_axis)
                .map_err(|e| cli_err!("--up-axis: {e}"))?;
            super::model::model_bytes(p, up)?
        }
        None => super::model::builtin_mug_model()?,
    };
    let safety = safety_config(args)?;
    if !args.sim_faults.is_empty() && !args.sim {
        return Err(cli_err!("--sim-fault needs --sim"));
    }
    let size = (left.width as usize, left.height as usize);
    let hil = if args.sim {
        let sampler = crate::trials::WorkspaceSampler::new(Default::default())?;
        let (cup, sim_seed) = super::demo::placement(&sampler, args.seed, 0)?;
        let setup = HilSetup {
            cup_in_torso: cup,
            sim_seed,
            size,
            time_scale: args.time_scale,
        };
        let mut lola = LolaSimConfig::new(&args.lola, args.time_scale);
        for f in &args.sim_faults {
            let (n, fault) = parse_sim_fault(f).map_err(|e| cli_err!("{e}"))?;
            lola.faults.insert(n, fault);
        }
        let h = Hil::spawn(lola, setup).map_err(|e| {
            cli_err!(
                "cannot start the simulated NAO on {}: {e}",
                args.lola.display()
            )
        })?;
        Some((h, cup, sim_seed))
    } else {
        None
    };
    let setup = RunSetup {
        left,
        right,
        safety,
        max_seconds: args.max_seconds,
        model_crc32: grab_core::crc32::crc32(&model_blob),
        maps_crc32: committed_maps_crc32(),
        sim: hil.as_ref().map(|(_, cup, sim_seed)| {
            json!({"seed": args.seed, "sim_seed": sim_seed, "cup_in_torso": pose_value(cup)})
        }),
    };
    let mut stack = Stack::new(&setup, model_blob.clone())?;
    let stop = stop_on_signals()?;
    let clock = MonotonicClock::new();
    let scale = if args.sim { args.time_scale } else { 1.0 };
    let bus = LolaBus::with_clock(LolaConfig::time_scaled(&args.lola, scale), clock)
        .map_err(|e| cli_err!("cannot start the LoLA bus: {e}"))?;
    let camera_config = CameraConfig {
        width: left.width,
        height: left.height,
        exposure_us: args.exposure_us,
        gain: args.gain,
        ..CameraConfig::default()
    };
    let stereo = StereoConfig {
        max_skew_us: args.max_skew_us,
    };
    let run = Run {
        args,
        setup: &setup,
        model_blob: &model_blob,
        stop: &stop,
    };
    let (ending, mut summary) = match &hil {
        Some((h, _, _)) => {
            let open = |feed| {
                Camera::open(FeedDevice::new(feed), camera_config)
                    .map_err(|e| cli_err!("simulated camera: {e}"))
            };
            let eyes = V4l2Stereo::new(
                open(h.feeds[0].clone())?,
                open(h.feeds[1].clone())?,
                stereo,
                clock.origin_raw_us(),
            );
            run.go(&mut stack, eyes, bus, clock)?
        }
        None => {
            let open = |path: &PathBuf| -> CmdResult<Camera<V4l2Device>> {
                let dev = V4l2Device::open(path)
                    .map_err(|e| cli_err!("cannot open {}: {e}", path.display()))?;
                Camera::open(dev, camera_config).map_err(|e| cli_err!("{}: {e}", path.display()))
            };
            let eyes = V4l2Stereo::new(
                open(&args.left)?,
                open(&args.right)?,
                stereo,
                clock.origin_raw_us(),
            );
            run.go(&mut stack, eyes, bus, clock)?
        }
    };
    if let Some((h, _, _)) = hil {
        let w = h.report();
        let lola = h.lola.stop();
        summary["world"] = json!({
            "grasped": w.success, "collisions": w.collisions,
            "limit_violations": w.limit_violations, "account": w.account,
            "frames_rendered": w.frames, "simulated_s": w.simulated_s,
            "lost_frames": [h.feeds[0].lost(), h.feeds[1].lost()],
        });
        summary["lola_sim"] = json!({
            "states_sent": lola.states_sent, "answered": lola.answered, "missed": lola.missed,
        });
    }
    if args.json {
        println!("{summary}");
    } else {
        print_summary(&summary);
    }
    match ending {
        Ending::Final(SafetyPhase::Finished) => Ok(()),
        Ending::Final(p) => Err(cli_err!(
            "not grasped: stopped ({})",
            summary["reason"].as_str().unwrap_or(p.name())
        )),
        Ending::LostRobot(why) => Err(cli_err!("not grasped: {why}")),
    }
}

fn print_summary(v: &Value) {
    println!(
        "grab robot — {}{}",
        v["result"].as_str().unwrap_or("?"),
        v["reason"]
            .as_str()
            .map(|r| format!(" ({r})"))
            .unwrap_or_default()
    );
    if let Some(t) = v["time_to_grasp_s"].as_f64() {
        println!("  time to grasp {t:.2} s after the first detection");
    }
    println!(
        "  {} bus cycles, {} late; {} stereo frames; compute per frame median {:.2} ms, p99 {:.2} ms",
        v["cycles"],
        v["late"],
        v["frames"],
        v["compute_ms_per_frame"]["median"].as_f64().unwrap_or(0.0),
        v["compute_ms_per_frame"]["p99"].as_f64().unwrap_or(0.0)
    );
    if let Some(w) = v.get("world") {
        println!(
            "  the simulated world says: grasped {}, {} collisions, {} limit violations",
            w["grasped"], w["collisions"], w["limit_violations"]
        );
    }
    if let Some(r) = v.get("recorded") {
        println!(
            "  recorded to {} (grab replay re-runs it)",
            r["path"].as_str().unwrap_or("?")
        );
    }
}

/// One grasp run's fixed inputs.
struct Run<'r> {
    args: &'r RobotArgs,
    setup: &'r RunSetup,
    model_blob: &'r [u8],
    stop: &'r AtomicBool,
}

impl Run<'_> {
    /// Build the controller and drive the frame loop (recording if asked).
    fn go<D: CaptureDevice>(
        &self,
        stack: &mut Stack,
        eyes: V4l2Stereo<D>,
        bus: LolaBus,
        clock: MonotonicClock,
    ) -> CmdResult<(Ending, Value)> {
        with_stack(stack, |controller| {
            let mut supervisor =
                Supervisor::new(self.setup.safety).map_err(|e| cli_err!("safety settings: {e}"))?;
            let mut adapter = Supervised::new(&mut supervisor, controller);
            match &self.args.record {
                Some(path) => {
                    let mut rec = open_recorder(path)?;
                    rec.setup(&self.setup.to_json().to_string())
                        .and_then(|()| rec.model(self.model_blob))
                        .map_err(|e| cli_err!("{}: {e}", path.display()))?;
                    let rec = Rc::new(RefCell::new(rec));
                    let mut lp = FrameLoop::new(
                        RecordingCamera::new(eyes, rec.clone()),
                        RecordingBus::new(bus, rec.clone()),
                        RecordingClock::new(clock, rec.clone()),
                    );
                    let mut event = |t, code| {
                        let _ = rec.borrow_mut().event(t, code);
                    };
                    let (ending, mut v) = self.drive(&mut lp, &mut adapter, &mut event, |b| {
                        b.inner_mut().last_latency_us()
                    })?;
                    let lola = lp.bus_mut().inner_mut().stats();
                    add_bus_stats(&mut v, &lola);
                    let mut r = rec.borrow_mut();
                    r.flush().map_err(|e| cli_err!("{}: {e}", path.display()))?;
                    v["recorded"] =
                        json!({"path": path.display().to_string(), "records": r.records()});
                    Ok((ending, v))
                }
                None => {
                    let mut lp = FrameLoop::new(eyes, bus, clock);
                    let (ending, mut v) =
                        self.drive(&mut lp, &mut adapter, &mut |_, _| {}, |b| {
                            b.last_latency_us()
                        })?;
                    let lola = lp.bus_mut().stats();
                    add_bus_stats(&mut v, &lola);
                    Ok((ending, v))
                }
            }
        })
    }

    /// The frame loop until the supervisor is final or the robot is gone.
    fn drive<C: StereoCamera, B: JointBus, K: Clock>(
        &self,
        lp: &mut FrameLoop<C, B, K>,
        adapter: &mut Supervised<'_, '_, '_>,
        event: &mut dyn FnMut(grab_core::time::Instant, u8),
        latency_us: impl Fn(&mut B) -> Option<u64>,
    ) -> CmdResult<(Ending, Value)> {
        let mut latencies: Vec<u64> = Vec::new();
        let give_up = Duration::from_secs_f64(self.args.give_up_s);
        let mut obs = Observation::new(None, true);
        let mut errors = serde_json::Map::new();
        let mut last_good = Instant::now();
        let (mut first_now, mut last_now) = (None, None);
        let (mut signalled, mut timed_out) = (false, false);
        let ending = loop {
            let at = last_now.unwrap_or(grab_core::time::Instant::ZERO);
            if !signalled && self.stop.load(Ordering::SeqCst) {
                signalled = true;
                eprintln!("stop requested: the arms hold, then go to the safe posture (again: exit at once)");
                adapter.supervisor.request_stop(StopReason::Requested);
                event(at, EVENT_STOP_REQUESTED);
            }
            if let (Some(f), Some(n), false) = (first_now, last_now, timed_out) {
                let n: grab_core::time::Instant = n;
                if n.seconds_since(f) > self.setup.max_seconds
                    && adapter.supervisor.phase() == SafetyPhase::Running
                {
                    timed_out = true;
                    adapter.supervisor.request_stop(StopReason::GaveUp);
                    event(n, EVENT_TIME_LIMIT);
                }
            }
            match lp.cycle(adapter) {
                Ok(report) => {
                    last_good = Instant::now();
                    if let Some(l) = latency_us(lp.bus_mut()) {
                        latencies.push(l);
                    }
                    first_now.get_or_insert(report.now);
                    last_now = Some(report.now);
                    if report.source == grab_hal::frame_loop::CommandSource::Controller {
                        let new = report.stereo == StereoStatus::New;
                        obs.after_cycle(report.now, new, adapter, self.setup, || None);
                    }
                    let phase = adapter.supervisor.phase();
                    if phase.is_final() {
                        break Ending::Final(phase);
                    }
                }
                Err(e) => {
                    if let Some(k) = e.bus_kind() {
                        count(&mut errors, k);
                        if k == ErrorKind::Disconnected {
                            // The I/O thread reconnects; do not spin on the lock meanwhile.
                            std::thread::sleep(Duration::from_millis(2));
                        }
                    }
                    if last_good.elapsed() > give_up {
                        break Ending::LostRobot(format!(
                            "no state from the robot for {} s ({e:?})",
                            self.args.give_up_s
                        ));
                    }
                }
            }
        };
        let mut v = summary_json(&ending, &obs, adapter, lp.stats(), errors);
        latencies.sort_unstable();
        let q = |p: f64| {
            latencies
                .get(((latencies.len().max(1) - 1) as f64 * p).round() as usize)
                .copied()
        };
        // State received → command written (the bus's own measure), µs.
        v["latency_us"] = json!({"median": q(0.5), "p99": q(0.99), "max": latencies.last()});
        Ok((ending, v))
    }
}

fn add_bus_stats(v: &mut Value, s: &grab_hal_nao::bus::LolaStats) {
    v["late"] = json!(s.late);
    v["bus"] = json!({
        "skipped": s.skipped, "overdue": s.overdue, "bad_messages": s.bad_messages,
        "reconnects": s.connects.saturating_sub(1), "late_commands": s.late_commands,
    });
}

/// The summary of a run (without the bus counters, which the caller adds).
pub fn summary_json_of(
    result: &str,
    reason: Option<String>,
    obs: &Observation,
    adapter: &Supervised<'_, '_, '_>,
    loop_stats: grab_hal::frame_loop::LoopStats,
    errors: serde_json::Map<String, Value>,
) -> Value {
    let stats = adapter.grasp.controller.stats();
    let time_to_grasp = match (result, stats.first_detection, obs.holding_at) {
        ("grasped", Some(first), Some(held)) => Some(held.seconds_since(first)),
        _ => None,
    };
    let sup = adapter.supervisor.stats();
    json!({
        "result": result,
        "reason": reason,
        "time_to_grasp_s": time_to_grasp,
        "cycles": loop_stats.cycles,
        "frames": obs.frames,
        "compute_ms_per_frame": median_p99(&obs.compute_ms_per_frame),
        "longest_cycle": {"compute_ms": obs.longest_cycle.0, "phase_after": obs.longest_cycle.1},
        "phases": obs.phases.iter().map(|p| json!({"phase": p.name, "cycles": p.cycles, "frames": p.frames, "seconds": p.seconds, "compute_ms": p.compute_ms})).collect::<Vec<_>>(),
        "safety": {
            "phases": obs.safety_phases.iter().map(|(t, n)| json!({"at_s": t, "phase": n})).collect::<Vec<_>>(),
            "gaps_ridden_out": sup.gaps_ridden_out,
            "unloaded_joints": sup.unloaded,
        },
        "grasp": {
            "detections": stats.detections, "replans": stats.replans,
            "replan_failures": stats.replan_failures, "arm": adapter.grasp.controller.arm().map(|a| format!("{a:?}").to_lowercase()),
        },
        "camera": {
            "stale_states": loop_stats.stale_states, "dropped": loop_stats.camera_dropped,
            "skew": loop_stats.camera_skew, "other": loop_stats.camera_other,
        },
        "limited": loop_stats.limited,
        "errors": errors,
    })
}

fn summary_json(
    ending: &Ending,
    obs: &Observation,
    adapter: &Supervised<'_, '_, '_>,
    loop_stats: grab_hal::frame_loop::LoopStats,
    errors: serde_json::Map<String, Value>,
) -> Value {
    let (result, reason) = ending_names(ending);
    summary_json_of(result, reason, obs, adapter, loop_stats, errors)
}

fn ending_names(ending: &Ending) -> (&'static str, Option<String>) {
    match ending {
        Ending::Final(SafetyPhase::Finished) => ("grasped", None),
        Ending::Final(p) => (
            "stopped",
            p.stop_reason().map(|r| match r.joint() {
                Some(j) => format!("{} {}", r.name(), j.name()),
                None => r.name().to_string(),
            }),
        ),
        Ending::LostRobot(why) => ("lost_robot", Some(why.clone())),
    }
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

#[cfg(test)]
mod fault_tests {
    use super::*;

    #[test]
    fn sim_faults_parse_and_bad_ones_say_why() {
        assert_eq!(
            parse_sim_fault("400:chest").unwrap(),
            (
                400,
                SimFault::Press {
                    index: 0,
                    states: 25
                }
            )
        );
        assert_eq!(
            parse_sim_fault("3:heat:RElbowRoll:80").unwrap(),
            (
                3,
                SimFault::Heat {
                    joint: 21,
                    celsius: 80.0
                }
            )
        );
        assert_eq!(
            parse_sim_fault("3:load:18:2.5").unwrap(),
            (
                3,
                SimFault::Load {
                    joint: 18,
                    amps: 2.5
                }
            )
        );
        assert_eq!(
            parse_sim_fault("9:stall:0.5").unwrap(),
            (9, SimFault::Stall(Duration::from_millis(500)))
        );
        for (bad, why) in [
            ("chest", "expected N:KIND"),
            ("0:chest", "expected N:KIND"),
            ("5:heat:Elbow:80", "no joint named"),
            ("5:heat:25:80", "not below 25"),
            ("5:stall:-1", "expected N:KIND"),
            ("5:stall:NaN", "expected N:KIND"),
            ("5:sneeze", "expected N:KIND"),
        ] {
            let e = parse_sim_fault(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }
}
