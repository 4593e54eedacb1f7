//! One closed-loop grasp on the simulated NAO: the core's [`GraspController`] behind the hal's
//! [`FrameLoop`], a cup placed by [`crate::trials`], the mock judging the outcome.

use grab_core::controller::{Controller, FrameInput};
use grab_core::geometry::Pose;
use grab_core::grasp::MUG_RULES;
use grab_core::grasp_controller::stereo_cns::CnsLayout;
use grab_core::grasp_controller::{
    CameraSetup, GraspConfig, GraspController, GraspResources, GraspStats, Phase,
};
use grab_core::image::{CameraImage, GrayImage, StereoPair};
use grab_core::joints::{Arm, JOINT_COUNT};
use grab_core::kinematics::head::EyeMount;
use grab_core::model::blob::Model;
use grab_core::plan::session::{MapPlanSession, SessionConfig};
use grab_core::reach::ReachMap;
use grab_core::robot::JointCommand;
use grab_hal::camera::StereoCamera;
use grab_hal::frame_loop::{FrameLoop, StereoStatus};
use grab_hal_mock::faults::Faults;
use grab_hal_mock::sim::{SimConfig, SimNao};

use crate::cli_err;
use crate::cmd::CmdResult;
use crate::trials::{intrinsics_for, WorkspaceSampler};

/// How a trial runs.
#[derive(Clone, Copy, Debug)]
pub struct TrialOptions {
    /// Seed of the simulation (noise, faults, scene).
    pub seed: u64,
    /// Inject faults.
    pub faults: Faults,
    /// Stop after this much simulated time, s.
    pub max_seconds: f64,
    /// Keep per-cycle samples (joints, phase) for pictures.
    pub record: bool,
    /// Camera image size (VGA on the robot; smaller for quick tests).
    pub size: (usize, usize),
    /// Move the resting cup by this much (torso frame, m) once the arm has approached for this
    /// many seconds: the controller must re-plan.
    pub nudge: Option<(f64, glam::Vec3)>,
}

impl TrialOptions {
    /// VGA, no faults, 30 s, not recorded.
    pub fn new(seed: u64) -> Self {
        TrialOptions {
            seed,
            faults: Faults::none(),
            max_seconds: 30.0,
            record: false,
            size: (640, 480),
            nudge: None,
        }
    }
}

/// One cycle's record (with [`TrialOptions::record`]).
#[derive(Clone, Copy, Debug)]
pub struct CycleSample {
    /// Simulated time, s.
    pub t: f64,
    /// True joint positions.
    pub joints: [f32; JOINT_COUNT],
    /// The controller's phase after the cycle.
    pub phase: Phase,
}

/// A phase as it happened.
#[derive(Clone, Debug)]
pub struct PhaseSpan {
    /// The phase's name.
    pub name: &'static str,
    /// Bus cycles in it.
    pub cycles: u64,
    /// Stereo frames in it.
    pub frames: u64,
    /// Simulated time, s.
    pub seconds: f64,
    /// Controller compute, ms.
    pub compute_ms: f64,
}

/// The pair the object was first detected in, for the demo's picture.
#[derive(Clone, Debug)]
pub struct DetectionSnapshot {
    /// Left image.
    pub left: crate::formats::image::GrayBuf,
    /// Right image.
    pub right: crate::formats::image::GrayBuf,
    /// The detected pose in the left camera.
    pub in_left: Pose,
    /// The detected pose in the torso frame.
    pub in_torso: Pose,
    /// The cameras of that frame (head kinematics).
    pub rig: grab_core::geometry::StereoRig,
    /// The detector's response.
    pub response: f32,
    /// Frames the search took.
    pub frame: u32,
}

/// What a trial did.
#[derive(Clone, Debug)]
pub struct TrialResult {
    /// Where the cup stood.
    pub cup_in_torso: Pose,
    /// The mock's verdict: held and lifted with no collision.
    pub success: bool,
    /// Finger contacts counted by the mock.
    pub collisions: u32,
    /// Commands the mock saw outside the joint or speed limits.
    pub limit_violations: u64,
    /// From the first detection to the lift, s (successes only).
    pub time_to_grasp_s: Option<f64>,
    /// The final phase.
    pub final_phase: Phase,
    /// The controller's counters.
    pub stats: GraspStats,
    /// Controller compute per stereo frame (all cycles from one frame to the next), ms.
    pub compute_ms_per_frame: Vec<f64>,
    /// Per stage, compute per frame, ms (`Stage::ALL` order).
    pub stage_ms_per_frame: [Vec<f64>; 4],
    /// The phases in order.
    pub phases: Vec<PhaseSpan>,
    /// Simulated time used, s.
    pub simulated_s: f64,
    /// Per-cycle samples (empty unless recorded).
    pub samples: Vec<CycleSample>,
    /// The arm that grasped, if one was chosen.
    pub arm: Option<Arm>,
    /// The mock's account of the cup.
    pub account: String,
    /// The controller's last estimate of the cup (torso frame).
    pub estimate: Option<Pose>,
    /// The first detection's pair (recorded trials only).
    pub detection: Option<DetectionSnapshot>,
    /// The top view of the first plan (recorded trials only).
    pub plan_figure: Option<crate::figures::Plot2d>,
}

/// A camera that keeps a copy of the last pair it handed out (for pictures).
struct RecordingCamera<C> {
    inner: C,
    left: Vec<u8>,
    right: Vec<u8>,
    size: (usize, usize),
}

impl<C: StereoCamera> StereoCamera for RecordingCamera<C> {
    type Error = C::Error;

    fn read_pair(&mut self) -> Result<StereoPair<'_>, C::Error> {
        let pair = self.inner.read_pair()?;
        let (w, h) = (pair.left.image.width(), pair.left.image.height());
        let (tl, tr, el) = (pair.left.time, pair.right.time, pair.left.exposure_us);
        self.left.resize(w * h, 0);
        self.right.resize(w * h, 0);
        for y in 0..h {
            self.left[y * w..(y + 1) * w].copy_from_slice(pair.left.image.row(y));
            self.right[y * w..(y + 1) * w].copy_from_slice(pair.right.image.row(y));
        }
        self.size = (w, h);
        let image = |d| GrayImage::new_checked(d, w, h, w).expect("packed copy");
        Ok(StereoPair {
            left: CameraImage {
                image: image(&self.left),
                time: tl,
                exposure_us: el,
            },
            right: CameraImage {
                image: image(&self.right),
                time: tr,
                exposure_us: el,
            },
        })
    }
}

/// The resources every trial shares (read only): the model and the maps.
pub struct Shared {
    /// The mug model blob.
    pub model_blob: Vec<u8>,
    /// The sampler (maps, workspace).
    pub sampler: WorkspaceSampler,
}

impl Shared {
    /// The built-in mug and the committed maps.
    pub fn new() -> CmdResult<Self> {
        Ok(Shared {
            model_blob: crate::cmd::model::builtin_mug_model()?,
            sampler: WorkspaceSampler::new(Default::default())?,
        })
    }
}

use crate::robot_run::WallTimer;

struct Timed<'c, 'a> {
    controller: &'c mut GraspController<'a>,
    timer: WallTimer,
}

impl Controller for Timed<'_, '_> {
    fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
        self.controller.step_timed(input, &mut self.timer)
    }
}

/// The cameras at the simulated head's current posture (the rig the controller used).
fn lp_rig(sim: &SimNao, size: (usize, usize)) -> Option<grab_core::geometry::StereoRig> {
    let j = sim.body().position;
    let cams = grab_core::kinematics::head::head_cameras(j[0], j[1], &EyeMount::DEFAULT).ok()?;
    let k = intrinsics_for(size.0, size.1);
    Some(grab_core::geometry::StereoRig {
        left: k,
        right: k,
        right_from_left: cams.right_from_left,
        up_in_left: cams.up_in_left(glam::Vec3::Z)?,
    })
}

/// The controller's settings for the simulated NAO with `size` images.
pub fn sim_config(size: (usize, usize)) -> GraspConfig {
    let k = intrinsics_for(size.0, size.1);
    GraspConfig::new(CameraSetup {
        left: k,
        right: k,
        mount: EyeMount::DEFAULT,
    })
}

/// Run one grasp of the cup at `cup_in_torso`. `install` puts the cup world into the sim and
/// returns a judge of the outcome.
pub fn run_trial(
    shared: &Shared,
    cup_in_torso: Pose,
    opts: &TrialOptions,
) -> CmdResult<TrialResult> {
    let model = Model::from_bytes(&shared.model_blob).map_err(|e| cli_err!("built-in mug: {e}"))?;
    let sim = SimNao::new(SimConfig {
        seed: opts.seed,
        faults: opts.faults,
        width: opts.size.0,
        height: opts.size.1,
        ..SimConfig::default()
    });
    let world = crate::cup_world::install(&sim, cup_in_torso, opts.seed)?;
    let maps: [ReachMap<'static, 13824>; 2] = [
        *shared.sampler.map(Arm::Left),
        *shared.sampler.map(Arm::Right),
    ];
    let mut left = Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default()));
    let mut right = Box::new(MapPlanSession::new(Arm::Right, SessionConfig::default()));
    let config = sim_config(opts.size);
    let layout = CnsLayout::new(
        config.cameras.left.width as usize,
        config.cameras.left.height as usize,
    )
    .map_err(|e| cli_err!("camera size: {e:?}"))?;
    let mut cns = vec![0u8; layout.buffer_len()];
    let resources = GraspResources {
        model: &model,
        rules: &MUG_RULES,
        maps: [Some(&maps[0]), Some(&maps[1])],
        sessions: [&mut *left, &mut *right],
        cns_buffer: &mut cns,
        extra_obstacles: &[],
    };
    let mut controller =
        GraspController::new(resources, config).map_err(|e| cli_err!("grasp controller: {e}"))?;
    let mut timed = Timed {
        controller: &mut controller,
        timer: WallTimer::default(),
    };
    let camera = RecordingCamera {
        inner: sim.camera(),
        left: Vec::new(),
        right: Vec::new(),
        size: (0, 0),
    };
    let mut lp = FrameLoop::new(camera, sim.bus(), sim.clock());
    let mut detection: Option<DetectionSnapshot> = None;
    let mut plan_figure: Option<crate::figures::Plot2d> = None;
    let mut frame_ms: Vec<f64> = Vec::new();
    let mut stage_ms: [Vec<f64>; 4] = Default::default();
    let mut phases: Vec<PhaseSpan> = Vec::new();
    let mut samples = Vec::new();
    let mut phase = timed.controller.phase();
    let mut span = PhaseSpan {
        name: phase.name(),
        cycles: 0,
        frames: 0,
        seconds: 0.0,
        compute_ms: 0.0,
    };
    let mut span_start = sim.time();
    let mut frames_seen = 0u64;
    let mut acc_frame = [0.0f64; 4];
    let max_us = (opts.max_seconds * 1e6) as u64;
    let mut holding_since: Option<grab_core::time::Instant> = None;
    let mut nudge = opts.nudge;
    let mut approach_since: Option<grab_core::time::Instant> = None;
    loop {
        let before = timed.timer.acc;
        let report = lp.cycle(&mut timed);
        let after = timed.timer.acc;
        let cycle_s: f64 = (0..4).map(|i| after[i] - before[i]).sum();
        let new_frame = matches!(report, Ok(r) if r.stereo == StereoStatus::New);
        if new_frame {
            // A frame's compute: its own cycle and the motion cycles up to the next frame.
            if frames_seen > 0 {
                frame_ms.push(acc_frame.iter().sum::<f64>() * 1e3);
                for i in 0..4 {
                    stage_ms[i].push(acc_frame[i] * 1e3);
                }
            }
            acc_frame = [0.0; 4];
            frames_seen += 1;
        }
        for i in 0..4 {
            acc_frame[i] += after[i] - before[i];
        }
        span.cycles += 1;
        span.frames += new_frame as u64;
        span.compute_ms += cycle_s * 1e3;
        let now_phase = timed.controller.phase();
        if opts.record && detection.is_none() && new_frame {
            if let (Some(o), Some(rig)) = (timed.controller.object(), lp_rig(&sim, opts.size)) {
                let cam = lp.camera_mut();
                let gray = |d: &Vec<u8>| crate::formats::image::GrayBuf {
                    data: d.clone(),
                    width: cam.size.0,
                    height: cam.size.1,
                };
                detection = Some(DetectionSnapshot {
                    left: gray(&cam.left),
                    right: gray(&cam.right),
                    in_left: o.in_left,
                    in_torso: o.in_torso,
                    rig,
                    response: o.response,
                    frame: timed.controller.stats().frames,
                });
            }
        }
        if opts.record && plan_figure.is_none() {
            if let Some(grab_core::grasp_controller::PlanOutcome::Planned(arm)) =
                timed.controller.last_plan()
            {
                if let Some(o) = timed.controller.object() {
                    let obstacles = timed.controller.obstacles(&o.in_torso);
                    let view = crate::cmd::plan::FigureScene {
                        name: "Table I row 1",
                        shoulder: grab_core::reach::ShoulderPosition::Stand,
                        obstacles: &obstacles,
                    };
                    plan_figure = Some(crate::cmd::plan::plan_figure(
                        &view,
                        shared.sampler.map(arm),
                        timed.controller.session(arm),
                        &[],
                        &format!("{arm:?} arm, first plan"),
                    ));
                }
            }
        }
        if opts.record {
            samples.push(CycleSample {
                t: sim.time().as_micros() as f64 * 1e-6,
                joints: sim.body().position,
                phase: now_phase,
            });
        }
        if now_phase.name() != phase.name() {
            span.seconds = sim.time().seconds_since(span_start);
            phases.push(span);
            span = PhaseSpan {
                name: now_phase.name(),
                cycles: 0,
                frames: 0,
                seconds: 0.0,
                compute_ms: 0.0,
            };
            span_start = sim.time();
        }
        phase = now_phase;
        if let Some((after, offset)) = nudge {
            if matches!(phase, Phase::Approach { .. }) {
                let since = *approach_since.get_or_insert(sim.time());
                if sim.time().seconds_since(since) >= after
                    && world.cup.state() == grab_hal_mock::grasp_world::CupState::Resting
                {
                    let mut p = world.cup.cup_in_torso();
                    p.translation += offset;
                    world.cup.set_cup_in_torso(p);
                    nudge = None;
                }
            }
        }
        // Hold the cup half a second after the lift, so the mock sees it stay in the hand.
        if matches!(phase, Phase::Holding { .. }) && holding_since.is_none() {
            holding_since = Some(sim.time());
        }
        let held_long =
            holding_since.is_some_and(|t| sim.time().saturating_micros_since(t) >= 500_000);
        if held_long || sim.time().as_micros() >= max_us {
            break;
        }
    }
    span.seconds = sim.time().seconds_since(span_start);
    phases.push(span);
    let stats = *timed.controller.stats();
    let verdict = world.verdict(&sim);
    let time_to_grasp_s = match (verdict.success, stats.first_detection, verdict.lifted_at) {
        (true, Some(first), Some(lifted)) => Some(lifted.seconds_since(first)),
        _ => None,
    };
    Ok(TrialResult {
        cup_in_torso,
        success: verdict.success,
        collisions: verdict.collisions,
        limit_violations: verdict.limit_violations,
        time_to_grasp_s,
        final_phase: phase,
        stats,
        compute_ms_per_frame: frame_ms,
        stage_ms_per_frame: stage_ms,
        phases,
        simulated_s: sim.time().as_micros() as f64 * 1e-6,
        samples,
        arm: timed.controller.arm(),
        account: verdict.account.clone(),
        estimate: timed.controller.object().map(|o| o.in_torso),
        detection,
        plan_figure,
    })
}

/// `n` stereo pairs of the cup world at `cup_in_torso` as the simulated NAO sees it with its head
/// at `gaze` (for tests that drive a controller without the frame loop): `(left, right)` packed
/// `size` images, one frame period apart.
pub fn render_pairs(
    cup_in_torso: Pose,
    seed: u64,
    size: (usize, usize),
    gaze: [f32; 2],
    n: usize,
) -> CmdResult<Vec<(Vec<u8>, Vec<u8>)>> {
    use grab_hal::bus::JointBus;
    let sim = SimNao::new(SimConfig {
        seed,
        width: size.0,
        height: size.1,
        ..SimConfig::default()
    });
    let _world = crate::cup_world::install(&sim, cup_in_torso, seed)?;
    let mut bus = sim.bus();
    let state = bus.read_state().map_err(|e| cli_err!("sim bus: {e:?}"))?;
    let mut cmd = JointCommand::hold(&state, 1.0);
    cmd.position[0] = gaze[0];
    cmd.position[1] = gaze[1];
    bus.write_command(&cmd)
        .map_err(|e| cli_err!("sim bus: {e:?}"))?;
    sim.advance(2_000_000);
    let mut camera = sim.camera();
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        sim.advance(sim.config().frame_period_us);
        let pair = camera
            .read_pair()
            .map_err(|e| cli_err!("sim camera: {e:?}"))?;
        let copy = |img: &GrayImage<'_>| {
            (0..img.height())
                .flat_map(|y| img.row(y).iter().copied())
                .collect::<Vec<u8>>()
        };
        out.push((copy(&pair.left.image), copy(&pair.right.image)));
    }
    Ok(out)
}
