//! The grasp as it runs on a robot, shared by `grab robot` (live) and `grab replay` (from a log):
//! the setup that a log records, the controller stack built from it, the safety supervisor
//! around the grasp controller, and the per-cycle observer that collects phases, compute times
//! and the material for pictures.
//!
//! Both commands build the controller through [`with_stack`] from a [`RunSetup`], so a replay
//! builds exactly what the robot ran; everything the controller reads during a run goes through
//! the hal traits and is recorded by hal-nao's recording wrappers, so the replay is bit-exact.

use std::time::Instant as WallInstant;

use glam::Vec3;
use grab_core::controller::{Controller, FrameInput};
use grab_core::geometry::{Intrinsics, Pose, StereoRig};
use grab_core::grasp::MUG_RULES;
use grab_core::grasp_controller::stereo_cns::CnsLayout;
use grab_core::grasp_controller::{
    CameraSetup, GraspConfig, GraspController, GraspResources, Phase, Stage, StageTimer,
};
use grab_core::joints::{Arm, JOINT_COUNT};
use grab_core::kinematics::head::{head_cameras, EyeMount};
use grab_core::model::blob::Model;
use grab_core::plan::session::{MapPlanSession, SessionConfig};
use grab_core::reach::ReachMap;
use grab_core::robot::{JointCommand, JointState};
use grab_core::safety::{SafetyConfig, SafetyPhase, Supervisor, Task};
use grab_core::time::Instant;
use serde_json::{json, Value};

use crate::cli_err;
use crate::cmd::CmdResult;
use crate::formats::image::GrayBuf;
use crate::grasp_trial::{CycleSample, DetectionSnapshot, PhaseSpan};

/// Version of the setup record's JSON.
pub const SETUP_FORMAT: u64 = 1;

/// What a run was set up with: everything `grab replay` needs to build the same controller.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSetup {
    /// Left camera intrinsics.
    pub left: Intrinsics,
    /// Right camera intrinsics.
    pub right: Intrinsics,
    /// The supervisor's limits.
    pub safety: SafetyConfig,
    /// Give up (a supervised stop) after this long without a grasp, s.
    pub max_seconds: f64,
    /// CRC-32 of the model blob (the blob itself is its own log record).
    pub model_crc32: u32,
    /// CRC-32 of the left and right reachability maps.
    pub maps_crc32: [u32; 2],
    /// The simulated world, when the robot was `--sim` (seed and cup pose), for the record.
    pub sim: Option<Value>,
}

fn intrinsics_json(k: &Intrinsics) -> Value {
    json!({"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy})
}

fn f32_of(v: &Value, key: &str) -> Result<f32, String> {
    v.get(key)
        .and_then(Value::as_f64)
        .map(|x| x as f32)
        .ok_or_else(|| format!("setup: missing number {key:?}"))
}

fn f32s_of(v: &Value, key: &str) -> Result<[f32; JOINT_COUNT], String> {
    let a = v
        .get(key)
        .and_then(Value::as_array)
        .filter(|a| a.len() == JOINT_COUNT)
        .ok_or_else(|| format!("setup: {key:?} must be {JOINT_COUNT} numbers"))?;
    let mut out = [0.0; JOINT_COUNT];
    for (o, x) in out.iter_mut().zip(a) {
        *o = x
            .as_f64()
            .ok_or_else(|| format!("setup: {key:?} must be numbers"))? as f32;
    }
    Ok(out)
}

fn parse_intrinsics(v: &Value) -> Result<Intrinsics, String> {
    let size = |k: &str| {
        v.get(k)
            .and_then(Value::as_u64)
            .and_then(|x| u32::try_from(x).ok())
            .ok_or_else(|| format!("setup: camera {k:?} must be a positive integer"))
    };
    Ok(Intrinsics {
        width: size("width")?,
        height: size("height")?,
        fx: f32_of(v, "fx")?,
        fy: f32_of(v, "fy")?,
        cx: f32_of(v, "cx")?,
        cy: f32_of(v, "cy")?,
    })
}

impl RunSetup {
    /// The setup record's JSON (f32 values print back to the same bits).
    pub fn to_json(&self) -> Value {
        let s = &self.safety;
        json!({
            "format": SETUP_FORMAT,
            "program": format!("grab {}", env!("CARGO_PKG_VERSION")),
            "left": intrinsics_json(&self.left),
            "right": intrinsics_json(&self.right),
            "mount": "default",
            "safety": {
                "stiffness": s.stiffness, "hold_stiffness": s.hold_stiffness, "ramp_s": s.ramp_s,
                "max_temperature_c": s.max_temperature_c, "max_current_a": s.max_current_a.to_vec(),
                "current_cycles": s.current_cycles, "resume_gap_s": s.resume_gap_s,
                "stop_hold_s": s.stop_hold_s, "safe_speed": s.safe_speed,
                "safe_posture": s.safe_posture.to_vec(), "done_hold_s": s.done_hold_s,
            },
            "max_seconds": self.max_seconds,
            "model_crc32": self.model_crc32,
            "maps_crc32": self.maps_crc32.to_vec(),
            "sim": self.sim.clone().unwrap_or(Value::Null),
        })
    }

    /// Read a setup record back.
    pub fn parse(text: &str) -> Result<RunSetup, String> {
        let v: Value =
            serde_json::from_str(text).map_err(|e| format!("setup is not valid JSON: {e}"))?;
        match v.get("format").and_then(Value::as_u64) {
            Some(SETUP_FORMAT) => {}
            Some(f) => return Err(format!("setup format {f} (this grab reads {SETUP_FORMAT})")),
            None => return Err("setup has no \"format\"".into()),
        }
        if v.get("mount").and_then(Value::as_str) != Some("default") {
            return Err("setup: only the default eye mount is known".into());
        }
        let s = v.get("safety").ok_or("setup: missing \"safety\"")?;
        let safety = SafetyConfig {
            stiffness: f32_of(s, "stiffness")?,
            hold_stiffness: f32_of(s, "hold_stiffness")?,
            ramp_s: f32_of(s, "ramp_s")?,
            max_temperature_c: f32_of(s, "max_temperature_c")?,
            max_current_a: f32s_of(s, "max_current_a")?,
            current_cycles: s
                .get("current_cycles")
                .and_then(Value::as_u64)
                .and_then(|x| u16::try_from(x).ok())
                .ok_or("setup: \"current_cycles\" must be a small integer")?,
            resume_gap_s: f32_of(s, "resume_gap_s")?,
            stop_hold_s: f32_of(s, "stop_hold_s")?,
            safe_speed: f32_of(s, "safe_speed")?,
            safe_posture: f32s_of(s, "safe_posture")?,
            done_hold_s: f32_of(s, "done_hold_s")?,
        };
        let crc = |x: &Value| x.as_u64().and_then(|c| u32::try_from(c).ok());
        let maps = v
            .get("maps_crc32")
            .and_then(Value::as_array)
            .filter(|a| a.len() == 2)
            .and_then(|a| Some([crc(&a[0])?, crc(&a[1])?]))
            .ok_or("setup: \"maps_crc32\" must be two CRC-32 values")?;
        Ok(RunSetup {
            left: parse_intrinsics(v.get("left").ok_or("setup: missing \"left\"")?)?,
            right: parse_intrinsics(v.get("right").ok_or("setup: missing \"right\"")?)?,
            safety,
            max_seconds: v
                .get("max_seconds")
                .and_then(Value::as_f64)
                .ok_or("setup: missing \"max_seconds\"")?,
            model_crc32: v
                .get("model_crc32")
                .and_then(crc)
                .ok_or("setup: missing \"model_crc32\"")?,
            maps_crc32: maps,
            sim: v.get("sim").filter(|s| !s.is_null()).cloned(),
        })
    }

    /// The controller's settings for this setup.
    pub fn grasp_config(&self) -> GraspConfig {
        let mut c = GraspConfig::new(CameraSetup {
            left: self.left,
            right: self.right,
            mount: EyeMount::DEFAULT,
        });
        // The supervisor ramps toward the controller's stiffness: one number for both.
        c.stiffness = self.safety.stiffness;
        c
    }

    /// The stereo rig of the head at `joints` (for pictures).
    pub fn rig_at(&self, joints: &[f32; JOINT_COUNT]) -> Option<StereoRig> {
        let cams = head_cameras(joints[0], joints[1], &EyeMount::DEFAULT).ok()?;
        Some(StereoRig {
            left: self.left,
            right: self.right,
            right_from_left: cams.right_from_left,
            up_in_left: cams.up_in_left(Vec3::Z)?,
        })
    }
}

/// Stage timer on the wall clock: controller compute only (not the waits for the bus).
#[derive(Default)]
pub struct WallTimer {
    last: Option<WallInstant>,
    /// Accumulated per stage, seconds (`Stage::ALL` order).
    pub acc: [f64; 4],
}

impl StageTimer for WallTimer {
    fn begin(&mut self) {
        self.last = Some(WallInstant::now());
    }
    fn end(&mut self, stage: Stage) {
        let now = WallInstant::now();
        if let Some(t) = self.last {
            let i = Stage::ALL.iter().position(|s| *s == stage).unwrap_or(3);
            self.acc[i] += (now - t).as_secs_f64();
        }
        self.last = Some(now);
    }
}

/// The grasp controller as the supervisor's task, timed.
pub struct TimedGrasp<'c, 'a> {
    /// The grasp controller.
    pub controller: &'c mut GraspController<'a>,
    /// Its compute time.
    pub timer: WallTimer,
}

impl Controller for TimedGrasp<'_, '_> {
    fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
        self.controller.step_timed(input, &mut self.timer)
    }
}

impl Task for TimedGrasp<'_, '_> {
    fn done(&self) -> bool {
        Task::done(&*self.controller)
    }
}

/// The supervisor around the timed grasp: the controller of the frame loop.
pub struct Supervised<'s, 'c, 'a> {
    /// The safety supervisor.
    pub supervisor: &'s mut Supervisor,
    /// The grasp.
    pub grasp: TimedGrasp<'c, 'a>,
    /// The joint state of the last cycle (for pictures).
    pub last_joints: JointState,
}

impl<'s, 'c, 'a> Supervised<'s, 'c, 'a> {
    /// `controller` under `supervisor`, timed.
    pub fn new(supervisor: &'s mut Supervisor, controller: &'c mut GraspController<'a>) -> Self {
        Supervised {
            supervisor,
            grasp: TimedGrasp {
                controller,
                timer: WallTimer::default(),
            },
            last_joints: JointState::zeroed(),
        }
    }
}

impl Controller for Supervised<'_, '_, '_> {
    fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
        self.last_joints = *input.joints;
        self.supervisor.step(input, &mut self.grasp)
    }
}

/// Everything the grasp controller borrows, owned.
pub struct Stack {
    /// The object model blob.
    pub model_blob: Vec<u8>,
    /// Left and right reachability maps.
    pub maps: [ReachMap<'static, 13824>; 2],
    sessions: [Box<MapPlanSession>; 2],
    cns: Vec<u8>,
    config: GraspConfig,
}

impl Stack {
    /// The stack for `setup` with this model and the committed maps (their CRCs must match the
    /// setup's).
    pub fn new(setup: &RunSetup, model_blob: Vec<u8>) -> CmdResult<Self> {
        let maps = committed_maps()?;
        let crc = grab_core::crc32::crc32(&model_blob);
        if crc != setup.model_crc32 {
            return Err(cli_err!(
                "the model's CRC-32 is {crc:08x}, the setup says {:08x}",
                setup.model_crc32
            ));
        }
        for ((arm, got), want) in [Arm::Left, Arm::Right]
            .iter()
            .zip(committed_maps_crc32())
            .zip(setup.maps_crc32)
        {
            if got != want {
                return Err(cli_err!(
                    "the {arm:?} reachability map's CRC-32 is {got:08x}, the run used {want:08x}: replay with the grab that recorded it"
                ));
            }
        }
        let config = setup.grasp_config();
        let layout = CnsLayout::new(
            config.cameras.left.width as usize,
            config.cameras.left.height as usize,
        )
        .map_err(|e| cli_err!("camera size: {e:?}"))?;
        Ok(Stack {
            model_blob,
            maps,
            sessions: [
                Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default())),
                Box::new(MapPlanSession::new(Arm::Right, SessionConfig::default())),
            ],
            cns: vec![0u8; layout.buffer_len()],
            config,
        })
    }
}

/// The committed reachability maps (the ones `grab demo` uses).
pub fn committed_maps() -> CmdResult<[ReachMap<'static, 13824>; 2]> {
    let map = |arm| {
        ReachMap::parse(crate::plan_scenario::default_map(arm))
            .map_err(|e| cli_err!("built-in {arm:?} map: {e:?}"))
    };
    Ok([map(Arm::Left)?, map(Arm::Right)?])
}

/// CRC-32 of the committed maps' bytes (left, right).
pub fn committed_maps_crc32() -> [u32; 2] {
    [Arm::Left, Arm::Right].map(|a| grab_core::crc32::crc32(crate::plan_scenario::default_map(a)))
}

/// Build the grasp controller on `stack` and hand it to `f`.
pub fn with_stack<R>(
    stack: &mut Stack,
    f: impl FnOnce(&mut GraspController<'_>) -> CmdResult<R>,
) -> CmdResult<R> {
    let model = Model::from_bytes(&stack.model_blob).map_err(|e| cli_err!("model: {e}"))?;
    let [left, right] = &mut stack.sessions;
    let resources = GraspResources {
        model: &model,
        rules: &MUG_RULES,
        maps: [Some(&stack.maps[0]), Some(&stack.maps[1])],
        sessions: [&mut **left, &mut **right],
        cns_buffer: &mut stack.cns,
        extra_obstacles: &[],
    };
    let mut controller = GraspController::new(resources, stack.config.clone())
        .map_err(|e| cli_err!("grasp controller: {e}"))?;
    f(&mut controller)
}

/// What the observer collects over a run.
#[derive(Default)]
pub struct Observation {
    /// Phases of the grasp as they happened (time from the first cycle, s).
    pub phases: Vec<PhaseSpan>,
    /// The supervisor's phases: (time s, name).
    pub safety_phases: Vec<(f64, String)>,
    /// Controller compute per stereo frame (that frame's cycle and the cycles up to the next), ms.
    pub compute_ms_per_frame: Vec<f64>,
    /// Per-cycle samples (measured joints, phase) when pictures are wanted.
    pub samples: Vec<CycleSample>,
    /// The first detection's pair and pose.
    pub detection: Option<DetectionSnapshot>,
    /// The top view of the first plan.
    pub plan_figure: Option<crate::figures::Plot2d>,
    /// The time the grasp reached holding, s from the first cycle.
    pub holding_at: Option<Instant>,
    /// Stereo frames the controller got.
    pub frames: u64,
    /// The longest cycle's controller compute, ms, and the grasp phase after it.
    pub longest_cycle: (f64, &'static str),
    first: Option<Instant>,
    last_phase: Option<&'static str>,
    last_safety: Option<&'static str>,
    span_start: Option<Instant>,
    acc_frame: f64,
    acc_before: f64,
    frames_seen: u64,
    pictures: bool,
    maps: Option<[ReachMap<'static, 13824>; 2]>,
    /// Print phase changes to stderr.
    pub verbose: bool,
}

impl Observation {
    /// An observer; with `maps` it keeps samples and snapshots for pictures.
    pub fn new(maps: Option<[ReachMap<'static, 13824>; 2]>, verbose: bool) -> Self {
        Observation {
            pictures: maps.is_some(),
            maps,
            verbose,
            ..Observation::default()
        }
    }

    /// Seconds from the first cycle to `t`.
    pub fn since_start(&self, t: Instant) -> f64 {
        self.first.map_or(0.0, |f| t.seconds_since(f))
    }

    /// After a cycle at `now` (a new stereo frame if `new_frame`); `pair` gives the images of
    /// that frame if a snapshot is wanted.
    pub fn after_cycle(
        &mut self,
        now: Instant,
        new_frame: bool,
        sup: &Supervised<'_, '_, '_>,
        setup: &RunSetup,
        pair: impl FnOnce() -> Option<(GrayBuf, GrayBuf)>,
    ) {
        let first = *self.first.get_or_insert(now);
        let t = now.seconds_since(first);
        let controller = &sup.grasp.controller;
        let total: f64 = sup.grasp.timer.acc.iter().sum();
        let cycle_s = total - self.acc_before;
        self.acc_before = total;
        if new_frame {
            self.frames += 1;
            if self.frames_seen > 0 {
                self.compute_ms_per_frame.push(self.acc_frame * 1e3);
            }
            self.acc_frame = 0.0;
            self.frames_seen += 1;
        }
        self.acc_frame += cycle_s;
        let phase = controller.phase();
        if cycle_s * 1e3 > self.longest_cycle.0 {
            self.longest_cycle = (cycle_s * 1e3, phase.name());
        }
        if matches!(phase, Phase::Holding { .. }) && self.holding_at.is_none() {
            self.holding_at = Some(now);
        }
        if self.last_phase != Some(phase.name()) {
            if let (Some(span), Some(start)) = (self.phases.last_mut(), self.span_start) {
                span.seconds = now.seconds_since(start);
            }
            self.phases.push(PhaseSpan {
                name: phase.name(),
                cycles: 0,
                frames: 0,
                seconds: 0.0,
                compute_ms: 0.0,
            });
            self.span_start = Some(now);
            self.last_phase = Some(phase.name());
            if self.verbose {
                eprintln!("[{t:7.2} s] grasp: {}", phase.name());
            }
        }
        if let Some(span) = self.phases.last_mut() {
            span.cycles += 1;
            span.frames += new_frame as u64;
            span.compute_ms += cycle_s * 1e3;
            if let Some(start) = self.span_start {
                span.seconds = now.seconds_since(start);
            }
        }
        let sp = sup.supervisor.phase();
        if self.last_safety != Some(sp.name()) {
            let name = match sp.stop_reason() {
                Some(r) => format!("{} ({}{})", sp.name(), r.name(), joint_suffix(&sp)),
                None => sp.name().to_string(),
            };
            if self.verbose {
                eprintln!("[{t:7.2} s] safety: {name}");
            }
            self.safety_phases.push((t, name));
            self.last_safety = Some(sp.name());
        }
        if !self.pictures {
            return;
        }
        self.samples.push(CycleSample {
            t,
            joints: sup.last_joints.position,
            phase,
        });
        if self.detection.is_none() && new_frame {
            if let (Some(o), Some(rig), Some((left, right))) = (
                controller.object(),
                setup.rig_at(&sup.last_joints.position),
                pair(),
            ) {
                self.detection = Some(DetectionSnapshot {
                    left,
                    right,
                    in_left: o.in_left,
                    in_torso: o.in_torso,
                    rig,
                    response: o.response,
                    frame: controller.stats().frames,
                });
            }
        }
        if self.plan_figure.is_none() {
            if let Some(grab_core::grasp_controller::PlanOutcome::Planned(arm)) =
                controller.last_plan()
            {
                if let Some(o) = controller.object() {
                    let obstacles = controller.obstacles(&o.in_torso);
                    let view = crate::cmd::plan::FigureScene {
                        name: "the grasp",
                        shoulder: grab_core::reach::ShoulderPosition::Stand,
                        obstacles: &obstacles,
                    };
                    let map = self.maps.as_ref().map(|m| match arm {
                        Arm::Left => &m[0],
                        Arm::Right => &m[1],
                    });
                    if let Some(map) = map {
                        self.plan_figure = Some(crate::cmd::plan::plan_figure(
                            &view,
                            map,
                            controller.session(arm),
                            &[],
                            &format!("{arm:?} arm, first plan"),
                        ));
                    }
                }
            }
        }
    }
}

fn joint_suffix(p: &SafetyPhase) -> String {
    match p.stop_reason().and_then(|r| r.joint()) {
        Some(j) => format!(", {}", j.name()),
        None => String::new(),
    }
}

/// Median and 99th percentile of `v` as the contracts print them.
pub fn median_p99(v: &[f64]) -> Value {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let q = |p: f64| {
        if s.is_empty() {
            0.0
        } else {
            s[((s.len() - 1) as f64 * p).round() as usize]
        }
    };
    json!({"median": q(0.5), "p99": q(0.99)})
}

/// A pose as JSON (for the setup's record of the simulated world).
pub fn pose_value(p: &Pose) -> Value {
    crate::formats::calib::pose_json(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> RunSetup {
        let k = crate::trials::intrinsics_for(640, 480);
        let mut safety = SafetyConfig {
            max_temperature_c: 71.5,
            ..SafetyConfig::default()
        };
        safety.max_current_a[3] = 0.1 + 0.2; // a value whose f32 bits are not "round"
        RunSetup {
            left: k,
            right: Intrinsics {
                fx: k.fx * 1.01,
                ..k
            },
            safety,
            max_seconds: 42.5,
            model_crc32: 0xdead_beef,
            maps_crc32: committed_maps_crc32(),
            sim: Some(json!({"seed": 3})),
        }
    }

    #[test]
    fn the_setup_record_reads_back_bit_for_bit() {
        let s = setup();
        let text = s.to_json().to_string();
        let back = RunSetup::parse(&text).unwrap();
        assert_eq!(back, s);
        assert_eq!(
            back.safety.max_current_a[3].to_bits(),
            s.safety.max_current_a[3].to_bits()
        );
    }

    #[test]
    fn bad_setups_are_clear_errors() {
        let good = setup().to_json();
        let with = |f: &dyn Fn(&mut Value)| {
            let mut v = good.clone();
            f(&mut v);
            RunSetup::parse(&v.to_string()).unwrap_err()
        };
        assert!(RunSetup::parse("{").unwrap_err().contains("not valid JSON"));
        assert!(with(&|v| v["format"] = json!(7)).contains("format 7"));
        assert!(with(&|v| v["mount"] = json!("custom")).contains("eye mount"));
        assert!(with(&|v| v["safety"]["max_current_a"] = json!([1, 2])).contains("25 numbers"));
        assert!(with(&|v| v["left"]["fx"] = json!("x")).contains("\"fx\""));
        assert!(with(&|v| v["maps_crc32"] = json!([1])).contains("maps_crc32"));
    }

    #[test]
    fn a_stack_refuses_another_model_or_other_maps() {
        let mut s = setup();
        let blob = vec![1u8, 2, 3];
        let e = Stack::new(&s, blob.clone()).err().unwrap();
        assert!(e.0.contains("model's CRC-32"), "{e}");
        s.model_crc32 = grab_core::crc32::crc32(&blob);
        s.maps_crc32[1] ^= 1;
        let e = Stack::new(&s, blob).err().unwrap();
        assert!(e.0.contains("Right reachability map"), "{e}");
    }
}
