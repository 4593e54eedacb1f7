//! The whole grasp, closed-loop: the controller that runs the paper's procedure every cycle.
//!
//! Each joint-bus cycle (83 Hz) [`GraspController`] takes the newest joint state, the newest stereo
//! pair if one arrived (30 Hz) and the time, and returns a joint command:
//!
//! 1. **Gaze** — turn the head to the configured gaze posture (the stereo overlap in front of the
//!    robot); the arms hold the posture they had at the first cycle.
//! 2. **Search** — per pair: CNS images of both cameras at three resolutions ([`stereo_cns`]),
//!    the detector's global search spread over frames, then tracking ([`Detector`]).
//! 3. **Approach** — the tracked pose goes through head kinematics into the torso frame; grasp
//!    selection, A* and the Bezier trajectory ([`MapPlanSession::replan`]) for each arm that has
//!    a map; the better grasp wins. The hand opens; once it is open the arm follows the trajectory
//!    one motion period per bus cycle. When the object moves (more than
//!    [`GraspConfig::replan_distance`] or [`GraspConfig::replan_angle`]) the plan is made anew
//!    from where the arm is.
//! 4. **Close** — at the grasp the hand closes (0 = closed) and the arm holds.
//! 5. **Lift** — the held object (its pose when the hand closed, carried by the hand) rises
//!    [`GraspConfig::lift`] metres: the palm moves along the line (straight up, or up and toward
//!    the shoulder, or up and back) that the 5-DOF arm follows on one branch and that raises the
//!    object most with the least tilt, inverse kinematics per period; then **Holding**.
//!
//! What goes wrong is a phase, not a panic: a lost object sends the controller back to
//! **Search** with the arm holding where it is; no reachable grasp for any arm is
//! **Unreachable** (the arm holds, the detector keeps watching and the grasp is tried again when
//! the object moves; after [`GraspConfig::search_again_after`] frames the detector searches
//! again, in case it took the object turned wrongly about up; [`GraspStats::reachable_from`] says
//! whether sitting or leaning would bring it into reach — this controller moves only the arms and
//! the head); a grasp without a path is **Blocked** (tried again every frame); frames
//! that do not come (dropped, skewed, a bus timeout) only mean fewer detector updates — the arm
//! goes on along its last checked trajectory. The arm only ever moves along trajectories whose
//! samples were checked against the obstacles and joint limits, at most at the follower's speeds;
//! the frame loop's limiter ([`crate::motion::limit_command`]) is a second guard, not the first.
//!
//! The controller owns no heap and reads no clock: maps, sessions, the CNS buffer and the model
//! are borrowed ([`GraspResources`]); time comes with each [`FrameInput`]. A caller that wants
//! per-stage compute times passes a [`StageTimer`] to [`GraspController::step_timed`] — the
//! caller reads its own clock there. Stack use per cycle is about the size of a
//! [`ModelScorer`] (`size_of::<Scorer>()`, ~120 KiB): run it on a thread with a few hundred KiB
//! of stack.

pub mod stereo_cns;

use glam::Vec3;
use heapless::Vec as HVec;

use crate::controller::{Controller, FrameInput};
use crate::detect::model_scorer::ModelScorer;
use crate::detect::pose_ops::rotation_angle_between;
use crate::detect::tracker::{Detection, Detector, DetectorParams, Mode};
use crate::geometry::{Intrinsics, Pose, StereoRig};
use crate::grasp::{
    leg_obstacles, object_obstacle, select_reachable_grasp, GraspCheck, GraspRule, MUG_BODY,
};
use crate::image::{ImageError, StereoPair};
use crate::joints::{Arm, Joint, JOINT_COUNT, SPEED_LIMITS};
use crate::kinematics::arm::{forward, forward_unchecked, inverse_reference, ReferenceIkRequest};
use crate::kinematics::head::{head_cameras, EyeMount};
use crate::model::blob::Model;
use crate::motion::step_toward;
use crate::plan::collision::{Cylinder, Segment};
use crate::plan::session::{GraspScene, MapPlanSession, ReplanError, SessionConfig, StepError};
use crate::reach::{ReachMap, ShoulderPosition};
use crate::robot::{JointCommand, JointState};
use crate::time::Instant;
use crate::vision::cns::{CnsConfig, Rect};
use stereo_cns::CnsLayout;

/// Cells of the committed 20 mm reachability maps (24³), the size [`MapPlanSession`] is built for.
pub const MAP_CELLS: usize = 13824;
/// Vertices of a view cell the controller's scorer holds.
pub const SCORER_VERTICES: usize = 2048;
/// Contour points per camera the controller's scorer holds.
pub const SCORER_POINTS: usize = 2048;
/// Candidates of the detector's global search.
pub const SEARCH_CANDIDATES: usize = 8;
/// Pixels around the object's projected bounding box that tracking may read: the block of
/// shifts (±8), the refinement's steps and the motion between frames.
pub const TRACKING_MARGIN_PX: f32 = 20.0;
/// Obstacles beyond the object, its support and the legs that the caller may add.
pub const MAX_EXTRA_OBSTACLES: usize = 8;

/// The scorer the controller builds each frame.
pub type Scorer<'b> = ModelScorer<'b, SCORER_VERTICES, SCORER_POINTS>;

/// The cameras: intrinsics of both and where they sit in the head.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraSetup {
    /// Left camera.
    pub left: Intrinsics,
    /// Right camera.
    pub right: Intrinsics,
    /// The eye mount (the calibration's extrinsics).
    pub mount: EyeMount,
}

/// Settings of a [`GraspController`].
#[derive(Clone, Debug, PartialEq)]
pub struct GraspConfig {
    /// The detector (global search spread over frames, tracking).
    pub detector: DetectorParams,
    /// The planner, the waypoint checks and the follower.
    pub session: SessionConfig,
    /// The CNS filter.
    pub cns: CnsConfig,
    /// The cameras.
    pub cameras: CameraSetup,
    /// HeadYaw and HeadPitch while grasping, rad.
    pub gaze: [f32; 2],
    /// How close the measured head must be to the gaze before images are used, rad.
    pub gaze_tolerance: f32,
    /// Head speed as a fraction of its speed limits.
    pub head_speed_fraction: f32,
    /// Stiffness of every joint.
    pub stiffness: f32,
    /// The object's body as an upright cylinder in its model frame: (height, radius).
    pub object_body: (f32, f32),
    /// The object stands on a support of its radius reaching this far below its bottom, m (a
    /// post or a table's edge: the hand must not pass under the object). 0: no support.
    pub support_depth: f32,
    /// The object moved this far (m) from the pose of the plan: plan anew.
    pub replan_distance: f32,
    /// Or turned this much, rad.
    pub replan_angle: f32,
    /// The arm starts along its trajectory once the hand is at least this open (0..1).
    pub hand_open_to_move: f32,
    /// The hand counts as closed below this opening.
    pub hand_closed_below: f32,
    /// Give up waiting for the hand to close after this long, µs (then lift anyway).
    pub close_timeout_us: u64,
    /// How far the held object is lifted after closing, m.
    pub lift: f32,
    /// Lift speed, m/s.
    pub lift_speed: f32,
    /// Frames without a path before the phase says [`Phase::Blocked`].
    pub blocked_frames: u32,
    /// Frames an object stays [`Phase::Unreachable`] before the detector searches again (its
    /// turn about up may be wrong).
    pub search_again_after: u32,
}

impl GraspConfig {
    /// The defaults for our mug seen by `cameras`: the paper's detector settings, Table I row 1,
    /// the head pitched down as far as it goes (0.5 rad), 4 mm / 3° re-plan thresholds, a 5 cm
    /// lift at 5 cm/s.
    pub fn new(cameras: CameraSetup) -> Self {
        GraspConfig {
            detector: DetectorParams::default(),
            session: SessionConfig::default(),
            cns: CnsConfig::default(),
            cameras,
            gaze: [0.0, 0.5],
            gaze_tolerance: 0.01,
            head_speed_fraction: 0.5,
            stiffness: 0.8,
            object_body: MUG_BODY,
            support_depth: 0.3,
            replan_distance: 0.004,
            replan_angle: 0.05,
            hand_open_to_move: 0.9,
            hand_closed_below: 0.05,
            close_timeout_us: 1_200_000,
            lift: 0.05,
            lift_speed: 0.05,
            blocked_frames: 30,
            search_again_after: 45,
        }
    }
}

/// What the controller borrows: none of it is copied, all of it outlives the controller.
pub struct GraspResources<'a> {
    /// The object's model (contours for the detector, its up axis).
    pub model: &'a Model<'a>,
    /// The object's grasp rules (model frame).
    pub rules: &'a [GraspRule],
    /// Reachability maps, `[left, right]`; an arm without a map is never used.
    pub maps: [Option<&'a ReachMap<'a, MAP_CELLS>>; 2],
    /// A planning session per arm, `[left, right]` (each a few hundred KiB: a `static` or a `Box`).
    pub sessions: [&'a mut MapPlanSession; 2],
    /// The CNS pyramid's buffer, at least [`CnsLayout::buffer_len`] bytes for the camera size.
    pub cns_buffer: &'a mut [u8],
    /// More obstacles for the hand (standing torso frame), at most [`MAX_EXTRA_OBSTACLES`].
    pub extra_obstacles: &'a [Cylinder],
}

/// Why a controller could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SetupError {
    /// The camera size cannot hold the pyramid, or the CNS buffer is too short.
    Image(ImageError),
    /// No arm has a map.
    NoMap,
    /// A map belongs to the other arm, or a session plans for the other arm.
    ArmMismatch,
    /// More extra obstacles than [`MAX_EXTRA_OBSTACLES`].
    TooManyObstacles,
    /// No grasp rules.
    NoRules,
}

impl core::fmt::Display for SetupError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SetupError::Image(e) => write!(f, "camera images: {e:?}"),
            SetupError::NoMap => f.write_str("no arm has a reachability map"),
            SetupError::ArmMismatch => f.write_str("a map or a session is for the other arm"),
            SetupError::TooManyObstacles => {
                write!(f, "more than {MAX_EXTRA_OBSTACLES} extra obstacles")
            }
            SetupError::NoRules => f.write_str("no grasp rules"),
        }
    }
}

/// Where the grasp is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Phase {
    /// Turning the head to the gaze posture.
    Gaze,
    /// Looking for the object; the arm holds.
    Search,
    /// Moving the hand to the grasp.
    Approach {
        /// The arm that grasps.
        arm: Arm,
    },
    /// Closing the hand at the grasp.
    Close {
        /// The arm.
        arm: Arm,
        /// When closing began.
        since: Instant,
    },
    /// Lifting the object.
    Lift {
        /// The arm.
        arm: Arm,
    },
    /// Done: the hand holds the object up.
    Holding {
        /// The arm.
        arm: Arm,
    },
    /// The object is seen but no arm has a reachable grasp; the arms hold.
    Unreachable,
    /// A grasp exists but no path to it was found for [`GraspConfig::blocked_frames`] frames.
    Blocked {
        /// The arm of the grasp.
        arm: Arm,
    },
}

impl Phase {
    /// A short name (`gaze`, `search`, `approach`, `close`, `lift`, `holding`, `unreachable`,
    /// `blocked`).
    pub const fn name(&self) -> &'static str {
        match self {
            Phase::Gaze => "gaze",
            Phase::Search => "search",
            Phase::Approach { .. } => "approach",
            Phase::Close { .. } => "close",
            Phase::Lift { .. } => "lift",
            Phase::Holding { .. } => "holding",
            Phase::Unreachable => "unreachable",
            Phase::Blocked { .. } => "blocked",
        }
    }

    /// The arm of the phase, if one is chosen.
    pub const fn arm(&self) -> Option<Arm> {
        match *self {
            Phase::Approach { arm }
            | Phase::Close { arm, .. }
            | Phase::Lift { arm }
            | Phase::Holding { arm }
            | Phase::Blocked { arm } => Some(arm),
            _ => None,
        }
    }

    /// Whether the detector runs in this phase.
    const fn watches(&self) -> bool {
        matches!(
            self,
            Phase::Search | Phase::Approach { .. } | Phase::Unreachable | Phase::Blocked { .. }
        )
    }
}

/// The stages of a cycle, for [`StageTimer`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// CNS images of both cameras, all levels.
    Cns,
    /// Global search or tracking.
    Detect,
    /// Grasp selection, A*, waypoints and the spline.
    Plan,
    /// The follower, the lift and the command.
    Motion,
}

impl Stage {
    /// All stages in cycle order.
    pub const ALL: [Stage; 4] = [Stage::Cns, Stage::Detect, Stage::Plan, Stage::Motion];

    /// `cns`, `detect`, `plan`, `motion`.
    pub const fn name(self) -> &'static str {
        match self {
            Stage::Cns => "cns",
            Stage::Detect => "detect",
            Stage::Plan => "plan",
            Stage::Motion => "motion",
        }
    }
}

/// Hooks a caller can use to time the stages of a cycle with its own clock: [`Self::begin`] at the
/// start of the cycle, [`Self::end`] after each stage that ran (the time since the previous call
/// belongs to that stage).
pub trait StageTimer {
    /// The cycle starts.
    fn begin(&mut self) {}
    /// `stage` just finished.
    fn end(&mut self, _stage: Stage) {}
}

/// A [`StageTimer`] that times nothing.
pub struct NoTimer;
impl StageTimer for NoTimer {}

/// Counters over the controller's life.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GraspStats {
    /// Stereo pairs processed (CNS and detector).
    pub frames: u32,
    /// Pairs whose CNS failed (wrong size).
    pub bad_frames: u32,
    /// Frames with an object pose.
    pub detections: u32,
    /// Times tracking lost the object.
    pub losses: u32,
    /// Times the object stayed unreachable and the detector searched again.
    pub searches_again: u32,
    /// Searches that found the object but could not decide its turn about up (the handle not
    /// seen): the controller does not grasp on them and searches again.
    pub turn_unknown: u32,
    /// For the last unreachable object: an arm and another shoulder position (sit, lean) from
    /// which it has a reachable grasp, `None` if none has. The controller only moves the arms
    /// and the head, so it reports this instead of taking the posture.
    pub reachable_from: Option<(Arm, ShoulderPosition)>,
    /// Plans made (per arm tried).
    pub replans: u32,
    /// Plans that failed.
    pub replan_failures: u32,
    /// Follower steps refused because the open hand would touch an obstacle.
    pub refused_steps: u32,
    /// Pixels whose CNS the last frame computed (both cameras, all levels): whole pyramids while
    /// searching, the object's regions while tracking.
    pub cns_pixels: u32,
    /// When the object was first detected.
    pub first_detection: Option<Instant>,
    /// When the hand began to close.
    pub close_started: Option<Instant>,
    /// When the lift was done.
    pub lifted: Option<Instant>,
}

/// What the controller knows about the object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectEstimate {
    /// Pose in the (standing) torso frame.
    pub in_torso: Pose,
    /// Pose in the left camera at capture time.
    pub in_left: Pose,
    /// The detector's response.
    pub response: f32,
    /// Capture time of the pair it came from.
    pub time: Instant,
}

/// The outcome of the last plan, for reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlanOutcome {
    /// A trajectory for this arm.
    Planned(Arm),
    /// No arm had a trajectory; the error of the last arm tried.
    Failed(ReplanError),
}

/// The closed-loop grasp controller (see the module docs).
///
/// ```no_run
/// use grab_core::grasp_controller::{stereo_cns::CnsLayout, CameraSetup, GraspConfig, GraspController, GraspResources};
/// use grab_core::grasp::MUG_RULES;
/// use grab_core::kinematics::EyeMount;
/// use grab_core::model::blob::Model;
/// use grab_core::plan::session::{MapPlanSession, SessionConfig};
/// use grab_core::reach::ReachMap;
/// use grab_core::joints::Arm;
/// # fn get(_: &str) -> Vec<u8> { unimplemented!() }
/// # let k = grab_core::geometry::Intrinsics { width: 640, height: 480, fx: 543.6, fy: 543.6, cx: 319.5, cy: 239.5 };
/// let (model_blob, left_blob, right_blob) = (get("mug.model"), get("left.reach"), get("right.reach"));
/// let model = Model::from_bytes(&model_blob).unwrap();
/// let (left, right) = (ReachMap::parse(&left_blob).unwrap(), ReachMap::parse(&right_blob).unwrap());
/// let mut sessions = [Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default())),
///                     Box::new(MapPlanSession::new(Arm::Right, SessionConfig::default()))];
/// let mut cns = vec![0u8; CnsLayout::new(640, 480).unwrap().buffer_len()];
/// let [l, r] = &mut sessions;
/// let resources = GraspResources { model: &model, rules: &MUG_RULES, maps: [Some(&left), Some(&right)],
///     sessions: [&mut **l, &mut **r], cns_buffer: &mut cns, extra_obstacles: &[] };
/// let config = GraspConfig::new(CameraSetup { left: k, right: k, mount: EyeMount::DEFAULT });
/// let mut controller = GraspController::new(resources, config).unwrap();
/// // Then, every bus cycle: `controller.step(&input)` (it implements `Controller`).
/// ```
pub struct GraspController<'a> {
    model: &'a Model<'a>,
    rules: &'a [GraspRule],
    maps: [Option<&'a ReachMap<'a, MAP_CELLS>>; 2],
    sessions: [&'a mut MapPlanSession; 2],
    buffer: &'a mut [u8],
    layout: CnsLayout,
    extra: &'a [Cylinder],
    config: GraspConfig,
    detector: Detector<SEARCH_CANDIDATES>,
    phase: Phase,
    /// The posture commanded last cycle (all joints).
    command: Option<[f32; JOINT_COUNT]>,
    /// The posture of the first cycle: where the arms rest.
    rest: [f32; JOINT_COUNT],
    last_now: Option<Instant>,
    object: Option<ObjectEstimate>,
    /// The object pose the current trajectory was planned for.
    planned_for: Option<Pose>,
    /// Where the last failed plan was tried (not tried again until the object moves).
    failed_for: Option<Pose>,
    no_path_frames: u32,
    unreachable_frames: u32,
    last_plan: Option<PlanOutcome>,
    last_detection: Option<Detection>,
    /// The lift: start reference point, lower-arm direction, height so far, and the line's direction.
    lift_from: Option<(Vec3, Vec3, f32, Vec3)>,
    /// The held object in the hand frame, and its height when the hand closed.
    lift_carry: Option<(Pose, f32)>,
    stats: GraspStats,
    /// The model's bounding box (model frame).
    bounds: (Vec3, Vec3),
}

/// The obstacles of one grasp scene.
pub type Obstacles = HVec<Cylinder, { 4 + MAX_EXTRA_OBSTACLES }>;

/// Everything the open hand must keep clear of, standing torso frame: the object's body (an
/// upright cylinder of `body = (height, radius)` along `up_in_model`), its support (the same
/// radius, `support_depth` below its bottom; none for 0), both legs, and the first
/// [`MAX_EXTRA_OBSTACLES`] of `extra`.
///
/// ```
/// use glam::Vec3;
/// use grab_core::geometry::Pose;
/// use grab_core::grasp::MUG_BODY;
/// use grab_core::grasp_controller::scene_obstacles;
/// let mug = Pose::from_translation(Vec3::new(0.15, 0.1, -0.05));
/// let obstacles = scene_obstacles(&mug, Vec3::Z, MUG_BODY, 0.3, &[]);
/// assert_eq!(obstacles.len(), 4); // body, support, two legs
/// assert!((obstacles[1].axis.b.z - (-0.35)).abs() < 1e-6);
/// ```
pub fn scene_obstacles(
    object_in_torso: &Pose,
    up_in_model: Vec3,
    body: (f32, f32),
    support_depth: f32,
    extra: &[Cylinder],
) -> Obstacles {
    let (height, radius) = body;
    let mut v = HVec::new();
    let _ = v.push(object_obstacle(
        object_in_torso,
        up_in_model,
        height,
        radius,
    ));
    if support_depth > 0.0 {
        let bottom = object_in_torso.translation;
        let _ = v.push(Cylinder {
            axis: Segment {
                a: bottom,
                b: bottom - object_in_torso.transform_vector(up_in_model) * support_depth,
            },
            radius,
        });
    }
    for leg in leg_obstacles() {
        let _ = v.push(leg);
    }
    for o in extra.iter().take(MAX_EXTRA_OBSTACLES) {
        let _ = v.push(*o);
    }
    v
}

/// The bounding box of the model's full contour vertices (a 0.1 m cube without any).
fn model_bounds(model: &Model<'_>) -> (Vec3, Vec3) {
    let full = model.full();
    let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
    for i in 0..full.vertex_count() {
        let v = full.vertex(i);
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo.x <= hi.x {
        (lo, hi)
    } else {
        (Vec3::splat(-0.05), Vec3::splat(0.05))
    }
}

/// Inverse kinematics for a lift sample: the reference point at `reference`, the lower arm within
/// 0.3 rad of `dir`, the solution nearest to `q`, the wrist kept at `q`'s WristYaw (the hand
/// holds its roll about the forearm while it lifts, so the palm moves with the reference point).
fn lift_ik(arm: Arm, reference: Vec3, dir: Vec3, q: &[f32; 5]) -> Option<[f32; 5]> {
    let request = ReferenceIkRequest {
        max_dir_error: 0.3,
        ..ReferenceIkRequest::new(reference, dir)
    };
    let sols = inverse_reference(arm, &request).ok()?;
    let dist = |s: &[f32; 5]| (0..4).map(|k| (s[k] - q[k]).abs()).sum::<f32>();
    sols.iter()
        .map(|s| [s.joints[0], s.joints[1], s.joints[2], s.joints[3], q[4]])
        .min_by(|a, b| dist(a).total_cmp(&dist(b)))
}

/// The line the palm lifts along from the arm at `q`: of straight up, up and toward the
/// shoulder, and up and back, the one the arm follows `lift` metres on one branch that raises
/// the held object most (it was at `object` when the hand closed and moves with the hand;
/// tilting it counts against the rise). Straight up if the arm follows none.
fn lift_line(
    arm: Arm,
    q: &[f32; 5],
    lift: f32,
    object: Option<&Pose>,
) -> Option<(Vec3, Vec3, f32, Vec3)> {
    let p = forward(arm, q).ok()?;
    let hand_from_object = object.map(|o| p.hand.inverse().compose(o));
    let inward = (crate::kinematics::arm::shoulder_in_torso(arm) - p.reference)
        .with_z(0.0)
        .normalize_or_zero();
    let candidates = [
        Vec3::Z,
        (Vec3::Z + inward * 0.7).normalize_or_zero(),
        (Vec3::Z - Vec3::X * 0.7).normalize_or_zero(),
        (Vec3::Z + inward * 1.5).normalize_or_zero(),
        (Vec3::Z - inward * 0.7).normalize_or_zero(),
        (Vec3::Z + Vec3::X * 0.7).normalize_or_zero(),
    ];
    // The rise of the object along a line (the palm's if no object is known), `None` if the
    // arm cannot follow it on one branch (every 10 mm within 0.25 rad of the step before).
    let rise = |u: Vec3| -> Option<f32> {
        let mut prev = *q;
        let steps = libm::ceilf(lift / 0.01).max(1.0) as u32;
        for k in 1..=steps {
            let h = lift * k as f32 / steps as f32;
            let n = lift_ik(arm, p.reference + u * h, p.lower_arm_dir, &prev)?;
            if (0..4).any(|j| (n[j] - prev[j]).abs() >= 0.25) {
                return None;
            }
            prev = n;
        }
        Some(match (hand_from_object, object) {
            (Some(hfo), Some(start)) => {
                let end = forward_unchecked(arm, &prev).hand.compose(&hfo);
                let tilt = rotation_angle_between(&end.rotation, &start.rotation);
                // Tilting spills: each 0.1 rad counts as 5 mm less rise.
                end.translation.z - start.translation.z - 0.05 * tilt
            }
            _ => u.z * lift,
        })
    };
    let mut best: Option<(Vec3, f32)> = None;
    for u in candidates {
        if let Some(r) = rise(u) {
            if best.is_none_or(|(_, b)| r > b) {
                best = Some((u, r));
            }
        }
    }
    let up = best.map_or(Vec3::Z, |(u, _)| u);
    Some((p.reference, p.lower_arm_dir, 0.0, up))
}

/// Arm → slot in the `[left, right]` arrays.
const fn slot(arm: Arm) -> usize {
    match arm {
        Arm::Left => 0,
        Arm::Right => 1,
    }
}

const ARMS: [Arm; 2] = [Arm::Left, Arm::Right];

impl<'a> GraspController<'a> {
    /// A controller over `resources`, starting in [`Phase::Gaze`].
    pub fn new(resources: GraspResources<'a>, config: GraspConfig) -> Result<Self, SetupError> {
        let k = config.cameras.left;
        let layout =
            CnsLayout::new(k.width as usize, k.height as usize).map_err(SetupError::Image)?;
        if resources.cns_buffer.len() < layout.buffer_len() {
            return Err(SetupError::Image(ImageError::BufferTooShort {
                needed: layout.buffer_len(),
                got: resources.cns_buffer.len(),
            }));
        }
        if resources.maps.iter().all(Option::is_none) {
            return Err(SetupError::NoMap);
        }
        for (i, arm) in ARMS.into_iter().enumerate() {
            if resources.maps[i].is_some_and(|m| m.arm() != arm) {
                return Err(SetupError::ArmMismatch);
            }
            if resources.sessions[i].arm() != arm {
                return Err(SetupError::ArmMismatch);
            }
        }
        if resources.extra_obstacles.len() > MAX_EXTRA_OBSTACLES {
            return Err(SetupError::TooManyObstacles);
        }
        if resources.rules.is_empty() {
            return Err(SetupError::NoRules);
        }
        let mut sessions = resources.sessions;
        for s in sessions.iter_mut() {
            s.set_config(config.session);
        }
        Ok(GraspController {
            model: resources.model,
            rules: resources.rules,
            maps: resources.maps,
            sessions,
            buffer: resources.cns_buffer,
            layout,
            extra: resources.extra_obstacles,
            detector: Detector::new(config.detector.clone()),
            config,
            phase: Phase::Gaze,
            command: None,
            rest: [0.0; JOINT_COUNT],
            last_now: None,
            object: None,
            planned_for: None,
            failed_for: None,
            no_path_frames: 0,
            unreachable_frames: 0,
            last_plan: None,
            last_detection: None,
            lift_from: None,
            lift_carry: None,
            stats: GraspStats::default(),
            bounds: model_bounds(resources.model),
        })
    }

    /// The phase now.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The counters.
    pub fn stats(&self) -> &GraspStats {
        &self.stats
    }

    /// The settings.
    pub fn config(&self) -> &GraspConfig {
        &self.config
    }

    /// The last object estimate.
    pub fn object(&self) -> Option<&ObjectEstimate> {
        self.object.as_ref()
    }

    /// The detector's outcome of the last processed frame.
    pub fn last_detection(&self) -> Option<&Detection> {
        self.last_detection.as_ref()
    }

    /// The outcome of the last plan.
    pub fn last_plan(&self) -> Option<PlanOutcome> {
        self.last_plan
    }

    /// The planning session of `arm` (its waypoints, path and planner, for figures).
    pub fn session(&self, arm: Arm) -> &MapPlanSession {
        self.sessions[slot(arm)]
    }

    /// The arm of the phase, if one is chosen.
    pub fn arm(&self) -> Option<Arm> {
        self.phase.arm()
    }

    /// The obstacles of an object pose: its body, its support, the legs and the extra ones
    /// ([`scene_obstacles`] with this controller's settings).
    pub fn obstacles(&self, object_in_torso: &Pose) -> Obstacles {
        let (height, radius) = self.config.object_body;
        scene_obstacles(
            object_in_torso,
            self.model.up(),
            (height, radius),
            self.config.support_depth,
            self.extra,
        )
    }

    /// One cycle, with per-stage timing hooks (see [`StageTimer`]).
    pub fn step_timed<T: StageTimer>(
        &mut self,
        input: &FrameInput<'_>,
        timer: &mut T,
    ) -> JointCommand {
        timer.begin();
        let joints = input.joints;
        let mut cmd = *self.command.get_or_insert_with(|| {
            self.rest = joints.position;
            joints.position
        });
        // The time since the command before: what the joints may have moved since.
        let since_previous = self
            .last_now
            .map_or(0, |t| input.now.saturating_micros_since(t));
        let dt_us = since_previous.clamp(1, 100_000);
        self.last_now = Some(input.now);
        let dt = dt_us as f32 * 1e-6;
        let periods =
            (libm::roundf(dt_us as f32 / (self.config.session.limits.dt * 1e6)) as u32).clamp(1, 4);

        // The head: to the gaze posture, within its speed limits.
        for (k, j) in [Joint::HeadYaw, Joint::HeadPitch].into_iter().enumerate() {
            let i = j.index();
            let (lo, hi) = j.limits();
            let target = self.config.gaze[k].clamp(lo, hi);
            cmd[i] = step_toward(
                cmd[i],
                target,
                SPEED_LIMITS[i] * self.config.head_speed_fraction * dt,
            );
        }
        let head_ready = [Joint::HeadYaw, Joint::HeadPitch]
            .into_iter()
            .enumerate()
            .all(|(k, j)| {
                (joints.position[j.index()] - self.config.gaze[k]).abs()
                    <= self.config.gaze_tolerance
            });
        if self.phase == Phase::Gaze && head_ready {
            self.phase = Phase::Search;
        }

        if let Some(pair) = input.stereo.as_ref() {
            if head_ready && self.phase.watches() {
                self.frame(pair, joints, &cmd, timer);
            }
        }

        self.motion(input.now, joints, &mut cmd, periods, dt);
        // Never ask a joint to move faster than its limit since the previous command (the hand's
        // open/close jumps become ramps; the follower is slower than this already).
        // At most one motion period: a stale state answered by a repeat of the previous command
        // (which this controller does not see) leaves one period since the robot got it.
        let allowed = (since_previous as f32 * 1e-6).min(self.config.session.limits.dt);
        for i in 0..JOINT_COUNT {
            let from = input.previous.position[i];
            if from.is_finite() {
                cmd[i] = step_toward(from, cmd[i], SPEED_LIMITS[i] * allowed * 0.98);
            }
        }
        timer.end(Stage::Motion);
        self.command = Some(cmd);
        let mut out = JointCommand::zeroed();
        out.position = cmd;
        out.stiffness = [self.config.stiffness.clamp(0.0, 1.0); JOINT_COUNT];
        out
    }

    /// CNS, detection and (re)planning for one stereo pair.
    fn frame<T: StageTimer>(
        &mut self,
        pair: &StereoPair<'_>,
        joints: &JointState,
        cmd: &[f32; JOINT_COUNT],
        timer: &mut T,
    ) {
        self.stats.frames += 1;
        let yaw = joints.position[Joint::HeadYaw.index()];
        let pitch = joints.position[Joint::HeadPitch.index()];
        let Ok(cams) = head_cameras(yaw, pitch, &self.config.cameras.mount) else {
            self.stats.bad_frames += 1;
            return;
        };
        // Tracking reads only the full-resolution images near the object: compute just there.
        let regions = self
            .detector
            .tracked_pose()
            .and_then(|p| self.tracking_regions(&p, &cams.right_from_left));
        let scan_only = regions.is_none() && self.detector.scans_only();
        let computed = match regions {
            Some(r) => {
                self.stats.cns_pixels = r.iter().map(|r| (r.width * r.height) as u32).sum();
                self.layout
                    .compute_regions(pair, &self.config.cns, r, self.buffer)
            }
            // A search frame that only scans reads the half-resolution level alone.
            None if scan_only => {
                let (w, h) = self.layout.size(1);
                self.stats.cns_pixels = 2 * (w * h) as u32;
                self.layout
                    .compute_half(pair, &self.config.cns, self.buffer)
            }
            None => {
                self.stats.cns_pixels = (0..stereo_cns::LEVELS)
                    .map(|l| 2 * (self.layout.size(l).0 * self.layout.size(l).1) as u32)
                    .sum();
                self.layout.compute(pair, &self.config.cns, self.buffer)
            }
        };
        timer.end(Stage::Cns);
        if computed.is_err() {
            self.stats.bad_frames += 1;
            return;
        }
        let Some(up_in_left) = cams.up_in_left(Vec3::Z) else {
            return;
        };
        let rig = StereoRig {
            left: self.config.cameras.left,
            right: self.config.cameras.right,
            right_from_left: cams.right_from_left,
            up_in_left,
        };
        let detection = {
            let Ok(mut scorer) = self.layout.scorer::<SCORER_VERTICES, SCORER_POINTS>(
                &*self.buffer,
                self.model,
                rig,
            ) else {
                self.stats.bad_frames += 1;
                return;
            };
            if scan_only {
                self.detector.frame_scan(&mut scorer)
            } else {
                self.detector.frame(&mut scorer)
            }
        };
        timer.end(Stage::Detect);
        self.last_detection = Some(detection);
        match detection.pose {
            // Weak tracked frames (below the loss threshold) keep the last good estimate.
            Some(_) if detection.response < self.config.detector.lost => return,
            // Every grasp rule holds the handle: a pose whose turn the images did not decide is
            // not grasped on. Before an approach, look again (a new search, on new images); an
            // approach already under way keeps the turn it started with.
            Some(_) if !detection.turn_known && self.object.is_none() => {
                self.stats.turn_unknown += 1;
                self.detector.reset();
                return;
            }
            Some(in_left) => {
                self.stats.detections += 1;
                self.stats.first_detection.get_or_insert(pair.left.time);
                self.object = Some(ObjectEstimate {
                    in_torso: cams.left_cam_in_torso.compose(&in_left),
                    in_left,
                    response: detection.response,
                    time: pair.left.time,
                });
            }
            None => {
                if matches!(detection.mode, Mode::Searching { .. }) && self.object.is_some() {
                    // Lost: the arm holds where it is; search again.
                    self.stats.losses += 1;
                    self.object = None;
                    self.planned_for = None;
                    self.failed_for = None;
                    self.phase = Phase::Search;
                }
                return;
            }
        }
        self.plan(cmd);
        // An object that stays unreachable may be seen turned wrongly about its up axis (a
        // handle is easy to mistake): look again from scratch now and then.
        if self.phase == Phase::Unreachable {
            self.unreachable_frames += 1;
            if self.unreachable_frames >= self.config.search_again_after {
                self.unreachable_frames = 0;
                self.stats.searches_again += 1;
                self.detector.reset();
                self.object = None;
                self.failed_for = None;
                self.phase = Phase::Search;
            }
        } else {
            self.unreachable_frames = 0;
        }
        timer.end(Stage::Plan);
    }

    /// The image rectangles (left, right) tracking from `pose` (in the left camera) can read: the
    /// object's bounding box projected, plus [`TRACKING_MARGIN_PX`]. `None` when the box reaches
    /// behind a camera (then the whole image is computed).
    fn tracking_regions(&self, pose: &Pose, right_from_left: &Pose) -> Option<[Rect; 2]> {
        let (lo, hi) = self.bounds;
        let mut out = [Rect::default(); 2];
        let right_from_model = right_from_left.compose(pose);
        for (cam, (k, cam_from_model)) in [
            (&self.config.cameras.left, *pose),
            (&self.config.cameras.right, right_from_model),
        ]
        .into_iter()
        .enumerate()
        {
            let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
            for corner in 0..8 {
                let v = Vec3::new(
                    if corner & 1 == 0 { lo.x } else { hi.x },
                    if corner & 2 == 0 { lo.y } else { hi.y },
                    if corner & 4 == 0 { lo.z } else { hi.z },
                );
                let c = cam_from_model.transform_point(v);
                // (NaN fails this too.)
                if c.z.partial_cmp(&0.02) != Some(core::cmp::Ordering::Greater) {
                    return None;
                }
                let p = k.project(c)?;
                (x0, y0, x1, y1) = (x0.min(p.x), y0.min(p.y), x1.max(p.x), y1.max(p.y));
            }
            let m = TRACKING_MARGIN_PX;
            let (x0, y0) = ((x0 - m).max(0.0), (y0 - m).max(0.0));
            let (x1, y1) = ((x1 + m).min(k.width as f32), (y1 + m).min(k.height as f32));
            if x1 <= x0 || y1 <= y0 {
                return None;
            }
            out[cam] = Rect::new(
                x0 as usize,
                y0 as usize,
                (x1 - x0) as usize + 1,
                (y1 - y0) as usize + 1,
            );
        }
        Some(out)
    }

    /// The first arm and non-standing shoulder position with a reachable grasp of the object.
    fn other_posture(
        &self,
        object: &Pose,
        obstacles: &[Cylinder],
        cmd: &[f32; JOINT_COUNT],
    ) -> Option<(Arm, ShoulderPosition)> {
        let hand_model = self.config.session.grasp_hand_model();
        for shoulder in ShoulderPosition::ALL {
            if shoulder == ShoulderPosition::Stand {
                continue;
            }
            for arm in ARMS {
                let Some(map) = self.maps[slot(arm)] else {
                    continue;
                };
                let check = GraspCheck {
                    hand_model: &hand_model,
                    obstacles,
                    approach: self.config.session.approach,
                    realise: self.config.session.realise,
                    wrist_yaw: cmd[arm.joints()[4].index()],
                };
                if select_reachable_grasp(map, self.rules, object, shoulder, &check).is_ok() {
                    return Some((arm, shoulder));
                }
            }
        }
        None
    }

    /// Plan when there is no trajectory or the object moved.
    fn plan(&mut self, cmd: &[f32; JOINT_COUNT]) {
        let Some(object) = self.object else { return };
        let pose = object.in_torso;
        let moved = |from: &Option<Pose>| match from {
            None => true,
            Some(p) => {
                (p.translation - pose.translation).length() > self.config.replan_distance
                    || rotation_angle_between(&p.rotation, &pose.rotation)
                        > self.config.replan_angle
            }
        };
        let current = match self.phase {
            Phase::Approach { arm } | Phase::Blocked { arm } => Some(arm),
            Phase::Search | Phase::Unreachable => None,
            _ => return,
        };
        let has_trajectory = current.is_some_and(|a| self.sessions[slot(a)].has_trajectory());
        if has_trajectory && !moved(&self.planned_for) {
            return;
        }
        if !has_trajectory
            && self.failed_for.is_some()
            && !moved(&self.failed_for)
            && !matches!(self.phase, Phase::Blocked { .. } | Phase::Approach { .. })
        {
            return;
        }
        let obstacles = self.obstacles(&pose);
        // An arm that has left its rest posture keeps the grasp; otherwise both arms compete.
        let away = |arm: Arm| {
            let a = arm.joints();
            a.iter()
                .any(|j| (cmd[j.index()] - self.rest[j.index()]).abs() > 0.02)
        };
        let mut best: Option<(Arm, f32)> = None;
        let mut last_err = ReplanError::BadInput;
        for arm in ARMS {
            if current.is_some_and(|c| c != arm && away(c)) {
                continue;
            }
            let Some(map) = self.maps[slot(arm)] else {
                continue;
            };
            let mut q = [0.0f32; 5];
            for (k, j) in arm.joints().iter().enumerate() {
                q[k] = cmd[j.index()];
            }
            let scene = GraspScene {
                object_in_torso: pose,
                rules: self.rules,
                shoulder: ShoulderPosition::Stand,
                joints: q,
                obstacles: &obstacles,
            };
            self.stats.replans += 1;
            match self.sessions[slot(arm)].replan(map, &scene) {
                Ok(report) => {
                    let score =
                        report.grasp.map_or(f32::MAX, |g| g.choice.score) + report.path_length;
                    if best.is_none_or(|(_, s)| score < s) {
                        best = Some((arm, score));
                    }
                }
                Err(e) => {
                    self.stats.replan_failures += 1;
                    last_err = e;
                }
            }
        }
        match best {
            Some((arm, _)) => {
                self.planned_for = Some(pose);
                self.failed_for = None;
                self.no_path_frames = 0;
                self.phase = Phase::Approach { arm };
                self.last_plan = Some(PlanOutcome::Planned(arm));
            }
            None => {
                self.planned_for = None;
                self.failed_for = Some(pose);
                self.last_plan = Some(PlanOutcome::Failed(last_err));
                let grasp_exists = matches!(
                    last_err,
                    ReplanError::NoPath { .. } | ReplanError::PathTooLong
                );
                match (current, grasp_exists) {
                    (Some(arm), _) => {
                        self.no_path_frames += 1;
                        if self.no_path_frames >= self.config.blocked_frames {
                            self.phase = Phase::Blocked { arm };
                        }
                    }
                    (None, _) => {
                        self.phase = Phase::Unreachable;
                        self.stats.reachable_from = self.other_posture(&pose, &obstacles, cmd);
                    }
                }
            }
        }
    }

    /// The arm and the hand for this cycle.
    fn motion(
        &mut self,
        now: Instant,
        joints: &JointState,
        cmd: &mut [f32; JOINT_COUNT],
        periods: u32,
        dt: f32,
    ) {
        match self.phase {
            Phase::Approach { arm } => {
                let hand = arm.hand().index();
                cmd[hand] = 1.0;
                let session = &mut *self.sessions[slot(arm)];
                if joints.position[hand] < self.config.hand_open_to_move
                    || !session.has_trajectory()
                {
                    return;
                }
                for _ in 0..periods {
                    match session.step() {
                        Ok(step) => {
                            for (k, j) in arm.joints().iter().enumerate() {
                                cmd[j.index()] = step.joints[k];
                            }
                            if step.done {
                                self.phase = Phase::Close { arm, since: now };
                                self.stats.close_started = Some(now);
                                break;
                            }
                        }
                        Err(StepError::Collision { .. }) => {
                            // Hold here; the next frame plans anew from this pose.
                            self.stats.refused_steps += 1;
                            self.planned_for = None;
                            break;
                        }
                        Err(_) => {
                            self.planned_for = None;
                            break;
                        }
                    }
                }
            }
            Phase::Close { arm, since } => {
                let hand = arm.hand().index();
                cmd[hand] = 0.0;
                let closed = joints.position[hand] <= self.config.hand_closed_below;
                if closed || now.saturating_micros_since(since) >= self.config.close_timeout_us {
                    let mut q = [0.0f32; 5];
                    for (k, j) in arm.joints().iter().enumerate() {
                        q[k] = cmd[j.index()];
                    }
                    let object = self.object.map(|o| o.in_torso);
                    self.lift_from = lift_line(arm, &q, self.config.lift, object.as_ref());
                    self.lift_carry = object.map(|o| {
                        (
                            forward_unchecked(arm, &q).hand.inverse().compose(&o),
                            o.translation.z,
                        )
                    });
                    self.phase = Phase::Lift { arm };
                }
            }
            Phase::Lift { arm } => {
                cmd[arm.hand().index()] = 0.0;
                let Some((reference, dir, done, up)) = self.lift_from else {
                    self.phase = Phase::Holding { arm };
                    return;
                };
                // The palm goes on until the held object (as the hand carries it) has risen
                // `lift`, at most three times that far.
                let h = (done + self.config.lift_speed * dt).min(3.0 * self.config.lift);
                let mut q = [0.0f32; 5];
                for (k, j) in arm.joints().iter().enumerate() {
                    q[k] = cmd[j.index()];
                }
                let next = lift_ik(arm, reference + up * h, dir, &q);
                let limits = &self.config.session.limits;
                match next {
                    Some(mut target) if (0..4).all(|k| (target[k] - q[k]).abs() < 0.2) => {
                        target[4] = q[4];
                        for (k, j) in arm.joints().iter().enumerate() {
                            let max = j.max_speed() * limits.speed_fraction * dt;
                            cmd[j.index()] = step_toward(q[k], target[k], max);
                        }
                        self.lift_from = Some((reference, dir, h, up));
                        let risen = match self.lift_carry {
                            Some((hand_from_object, z0)) => {
                                forward_unchecked(arm, &target)
                                    .hand
                                    .compose(&hand_from_object)
                                    .translation
                                    .z
                                    - z0
                            }
                            None => h,
                        };
                        if risen >= self.config.lift || h >= 3.0 * self.config.lift {
                            self.stats.lifted = Some(now);
                            self.phase = Phase::Holding { arm };
                        }
                    }
                    // Out of reach (or a jump to another branch): hold the object where it is.
                    _ => {
                        self.stats.lifted = Some(now);
                        self.phase = Phase::Holding { arm };
                    }
                }
            }
            Phase::Holding { arm } => cmd[arm.hand().index()] = 0.0,
            Phase::Gaze | Phase::Search | Phase::Unreachable | Phase::Blocked { .. } => {}
        }
    }
}

impl Controller for GraspController<'_> {
    fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
        self.step_timed(input, &mut NoTimer)
    }
}

impl crate::safety::Task for GraspController<'_> {
    /// Done when the hand holds the object up.
    fn done(&self) -> bool {
        matches!(self.phase, Phase::Holding { .. })
    }
}
