//! Re-planning every frame: grasp selection, the bounded A*, realisable waypoints, the Bezier path
//! and the trajectory follower in one allocation-free state machine that keeps its storage.
//!
//! Each frame the caller hands in the object's pose, the arm's joints and the obstacles
//! ([`GraspScene`]); [`PlanSession::replan`] then
//!
//! 1. selects a grasp the arm can really take ([`select_reachable_grasp`]: map match, then inverse
//!    kinematics at the exact grasp point, fingers clear),
//! 2. plans with A* through the map's cells from the grasp to the hand (paper IV.D),
//! 3. realises every waypoint by inverse kinematics ([`realise`]); a cell whose waypoint is not
//!    realisable is blocked and A* runs again — at most [`SessionConfig::max_attempts`] times,
//! 4. splines the realised waypoints (centripetal Catmull-Rom → cubic Bezier) and restarts the
//!    follower at the hand,
//!
//! and [`PlanSession::step`] yields the arm's joint targets for each motion period (12 ms), checking
//! the open hand against the obstacles at every sample.
//!
//! Frames: the object, the obstacles, the waypoints and the path are in the *standing* torso
//! frame (the map's reference); the joints are for the torso posture [`GraspScene::shoulder`]
//! (which the caller must hold: the session only moves the arm).

use glam::Vec3;
use heapless::Vec;

use super::astar::{
    cell_id, BitSet, HandModel, PlanError, PlanReport, PlanRequest, PlanStatus, Planner,
    PlannerParams,
};
use super::collision::Cylinder;
use super::realise::{
    check_sample, max_jump, realise, sample_key, ArmContext, RealiseCache, RealiseParams,
    SampleCache,
};
use super::spline::{BezierPath, SplineError, Waypoint};
use super::trajectory::{ArmSolver, MotionLimits, TrajectoryError, TrajectoryFollower};
use crate::geometry::Pose;
use crate::grasp::{
    hand_collides, select_reachable_grasp, wrist_yaw_toward, GraspCheck, GraspRule, MapSpace,
    NoGrasp, ReachableGrasp,
};
use crate::joints::Arm;
use crate::kinematics::arm::{forward, inverse_reference, ReferenceIkRequest};
use crate::plan::astar::CellSpace;
use crate::reach::{MapGeometry, ReachMap, ShoulderPosition};

/// What the session needs to know each frame.
#[derive(Clone, Copy, Debug)]
pub struct GraspScene<'a> {
    /// The object's pose in the standing torso frame.
    pub object_in_torso: Pose,
    /// Its grasp rules (for example [`crate::grasp::MUG_RULES`]).
    pub rules: &'a [GraspRule],
    /// The torso posture now (the map is used from this shoulder position).
    pub shoulder: ShoulderPosition,
    /// The arm's joints now (measured, or the last command), torso frame of the posture.
    pub joints: [f32; 5],
    /// Everything the open hand must not touch, standing torso frame: usually the object
    /// ([`crate::grasp::object_obstacle`]), the legs ([`crate::grasp::leg_obstacles`]) and extra
    /// cylinders.
    pub obstacles: &'a [Cylinder],
}

/// Settings of a session.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SessionConfig {
    /// Factors and limits of A* (its `hand_up` is replaced by the grasp rule's).
    pub params: PlannerParams,
    /// Tolerances of waypoint realisation.
    pub realise: RealiseParams,
    /// Speeds and the motion period of the follower.
    pub limits: MotionLimits,
    /// The open hand.
    pub hand_model: HandModel,
    /// A* runs per re-plan: the first plus re-plans after blocking an unrealisable cell.
    pub max_attempts: u32,
    /// Length of the straight final approach into the grasp along the lower arm, m (see
    /// [`crate::grasp::GraspCheck::approach`]); A* plans to its start, the pre-grasp pose.
    pub approach: f32,
    /// Extra finger radius for the checks made while planning (waypoints and path samples), m, so
    /// that the samples between the checked ones keep clear too.
    pub clearance: f32,
    /// Extra finger radius for the grasp pose and its approach poses, m: the object is where the
    /// detector put it, a millimetre or so from where it is, and a grasp that only just clears
    /// the body by the estimate touches the real one.
    pub grasp_clearance: f32,
}

impl SessionConfig {
    /// The hand model for the grasp pose and its approach: [`Self::hand_model`] with its fingers
    /// [`Self::grasp_clearance`] thicker.
    pub fn grasp_hand_model(&self) -> HandModel {
        HandModel {
            finger_radius: self.hand_model.finger_radius + self.grasp_clearance.max(0.0),
            ..self.hand_model
        }
    }
}

impl Default for SessionConfig {
    /// Table I row 1, the default tolerances and limits, the NAO's open hand, 8 attempts, a 30 mm
    /// approach, 3 mm clearance while planning, 1.5 mm at the grasp.
    fn default() -> Self {
        SessionConfig {
            params: PlannerParams::default(),
            realise: RealiseParams::default(),
            limits: MotionLimits::default(),
            hand_model: HandModel::nao_open(),
            max_attempts: 8,
            approach: 0.03,
            clearance: 0.003,
            grasp_clearance: 0.0015,
        }
    }
}

/// Why [`PlanSession::replan`] has no trajectory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReplanError {
    /// Non-finite joints or pose, or joints outside the limits.
    BadInput,
    /// No grasp the arm can take at this shoulder position.
    NoGrasp(NoGrasp),
    /// The hand is outside the map's cube.
    Plan(PlanError),
    /// No path: `proven` when A* searched the whole graph and no cell had been blocked; otherwise
    /// a budget ran out (expansions, open list, attempts).
    NoPath {
        /// Provably none.
        proven: bool,
    },
    /// The path has more waypoints than the session holds.
    PathTooLong,
}

/// What the last [`PlanSession::replan`] did, also when it failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReplanReport {
    /// The grasp, if one was selected.
    pub grasp: Option<ReachableGrasp>,
    /// The last A* run.
    pub plan: Option<PlanReport>,
    /// A* runs.
    pub attempts: u32,
    /// Cells blocked because their waypoint was not realisable.
    pub blocked: u32,
    /// Inverse-kinematics calls (cache misses included, grasp selection excluded).
    pub ik_calls: u32,
    /// Waypoints of the trajectory (0 without one).
    pub waypoints: u32,
    /// Palm path length along the waypoints, m.
    pub path_length: f32,
}

impl ReplanReport {
    const EMPTY: ReplanReport = ReplanReport {
        grasp: None,
        plan: None,
        attempts: 0,
        blocked: 0,
        ik_calls: 0,
        waypoints: 0,
        path_length: 0.0,
    };
}

/// Why a [`PlanSession::step`] gave no joints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepError {
    /// There is no trajectory (no re-plan yet, or the last one failed).
    NoTrajectory,
    /// The follower failed.
    Trajectory(TrajectoryError),
    /// The open hand at this sample would touch an obstacle, coming from a sample where it was
    /// clear (the follower has advanced to `u`).
    Collision {
        /// Where on the path.
        u: f32,
    },
}

/// One step of the follower.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// Arm joints to command, torso frame of the posture.
    pub joints: [f32; 5],
    /// Whether the trajectory's end (the grasp) is reached.
    pub done: bool,
}

/// Samples per segment checked with the planning clearance at re-planning (inverse kinematics
/// near the sample before, the open hand clear by the clearance). Before, between and after them
/// one more sample each is checked as `step` checks (no clearance), each by the solution nearest
/// the one before: two samples alone missed a 7 mm stretch out of reach just before a pre-grasp
/// pose and an IK branch ending between them (proptest cases of `tests/grasp_trajectory.rs`),
/// while more samples with the clearance blocked cells the follower passes. All are cached per
/// segment shape, so re-planning an unchanged path costs no inverse kinematics.
pub const SAMPLES_PER_SEGMENT: usize = 2;

/// Halvings of a sample step where the solution jumps by more than the follower catches up with
/// ([`MotionLimits::max_catch_up`]): six take a sixth of a segment down to about a tenth of a
/// millimetre, where a jump that is still there is where an IK branch ends.
const MAX_SAMPLE_HALVINGS: u32 = 6;

/// How much farther (sum of the four position joints' differences, rad) the best-direction IK
/// solution of a sample may be than the nearest one for the follower to take it instead.
const BACK_TO_BEST: f32 = 0.03;

fn spline_error(e: SplineError) -> ReplanError {
    match e {
        SplineError::TooManyWaypoints => ReplanError::PathTooLong,
        _ => ReplanError::BadInput,
    }
}

/// How far (m) a sample's palm may be pulled toward the shoulder (positive) or pushed away from
/// it (negative), tried in this order, when the spline leaves the workspace: between two
/// realisable waypoints on the edge of the workspace the curve can bulge a millimetre or two
/// outward, and between two near the inner edge (the elbow bent to its limit) it can dip inside
/// it (a count over 3000 random scenes found a 1.5 mm stretch so, which the follower could not
/// pass).
const SAMPLE_PULL: [f32; 6] = [0.0015, 0.003, 0.006, -0.0015, -0.003, -0.006];

/// Inverse kinematics per sample in the posture's torso frame, nearest to the current joints, the
/// wrist toward the rule's hand "up"; a sample just out of reach is moved toward the shoulder or
/// away from it ([`SAMPLE_PULL`]).
#[derive(Clone, Copy, Debug)]
struct PostureSolver {
    to_torso: Pose,
    hand_up: Vec3,
    wrist_ref: f32,
    shoulder: Vec3,
}

impl PostureSolver {
    fn solve_at(&self, arm: Arm, reference: Vec3, dir: Vec3, near: &[f32; 5]) -> Option<[f32; 5]> {
        let req = ReferenceIkRequest {
            max_dir_error: core::f32::consts::PI,
            ..ReferenceIkRequest::new(reference, dir)
        };
        let sols = inverse_reference(arm, &req).ok()?;
        let dist = |q: &[f32; 5]| (0..4).map(|k| (q[k] - near[k]).abs()).sum::<f32>();
        let nearest = sols
            .iter()
            .map(|s| s.joints)
            .min_by(|a, b| dist(a).total_cmp(&dist(b)))?;
        // The best direction comes first. Where it is about as near as the nearest, take it: an
        // approximate solution (a joint held at its limit) must not keep the follower once the
        // exact one is back within reach of a step, or the follower rides it to where it ends
        // (a proptest case of `tests/grasp_trajectory.rs` stalled so on the approach).
        let best = sols[0].joints;
        let mut q = if dist(&best) <= dist(&nearest) + BACK_TO_BEST {
            best
        } else {
            nearest
        };
        q[4] = wrist_yaw_toward(arm, &q, self.hand_up, self.wrist_ref);
        Some(q)
    }
}

impl ArmSolver for PostureSolver {
    fn solve(&self, arm: Arm, target: &Waypoint, near: &[f32; 5]) -> Option<[f32; 5]> {
        let reference = self.to_torso.transform_point(target.reference);
        let dir = self.to_torso.transform_vector(target.dir);
        if let Some(q) = self.solve_at(arm, reference, dir, near) {
            return Some(q);
        }
        let inward = (self.shoulder - reference).normalize_or_zero();
        SAMPLE_PULL
            .iter()
            .find_map(|&d| self.solve_at(arm, reference + inward * d, dir, near))
    }
}

/// The planner sized for the committed 20 mm maps (24³ cells), an open list of 8192 and paths of
/// up to 128 waypoints.
pub type MapPlanSession = PlanSession<13824, 216, 8192, 128>;

/// The per-frame grasp planner and trajectory follower with its fixed storage: `C` cells (`W` =
/// ⌈C/64⌉ bitset words), an open list of `OPEN` entries, paths of up to `P` waypoints. About
/// 30 bytes per cell plus 12 per open-list entry: keep it in a `static` or a `Box`.
///
/// ```
/// use glam::{Mat3, Vec3};
/// use grab_core::geometry::Pose;
/// use grab_core::grasp::{leg_obstacles, object_obstacle, MUG_BODY, MUG_RULES};
/// use grab_core::plan::session::{GraspScene, MapPlanSession, SessionConfig};
/// use grab_core::reach::{ReachMap, ShoulderPosition};
/// # let blob = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../cli/assets/reach/left_20mm.reach")).unwrap();
/// let map = ReachMap::<13824>::parse(&blob).unwrap();
/// // A mug in front of the left hand, its handle to the robot's left.
/// let mug = Pose::new(Mat3::from_rotation_z(1.0), Vec3::new(0.12, 0.08, -0.06));
/// let [left_leg, right_leg] = leg_obstacles();
/// let obstacles = [object_obstacle(&mug, Vec3::Z, MUG_BODY.0, MUG_BODY.1), left_leg, right_leg];
/// let mut session = Box::new(MapPlanSession::new(map.arm(), SessionConfig::default()));
/// let mut joints = [1.5, 0.15, -1.2, -0.5, 0.0]; // the arm hanging at the side
/// let scene = GraspScene { object_in_torso: mug, rules: &MUG_RULES, shoulder: ShoulderPosition::Stand, joints, obstacles: &obstacles };
/// let report = session.replan(&map, &scene).expect("a reachable grasp and a path");
/// assert!(report.waypoints >= 2);
/// // Every 12 ms: the next joint targets, until the hand is at the grasp.
/// for _ in 0..2000 {
///     let step = session.step().unwrap();
///     joints = step.joints;
///     if step.done { break; }
/// }
/// assert!(session.is_done());
/// ```
pub struct PlanSession<const C: usize, const W: usize, const OPEN: usize, const P: usize> {
    arm: Arm,
    config: SessionConfig,
    planner: Planner<C, W, OPEN>,
    blocked: BitSet<W>,
    cache: RealiseCache,
    cache_for: Option<(MapGeometry, ShoulderPosition)>,
    samples: SampleCache,
    raw: Vec<Waypoint, P>,
    waypoints: Vec<Waypoint, P>,
    cells: Vec<Option<u32>, P>,
    joints: Vec<[f32; 5], P>,
    path: Option<BezierPath<P>>,
    follower: TrajectoryFollower,
    solver: PostureSolver,
    shoulder: ShoulderPosition,
    hand_up: Vec3,
    obstacles: Vec<Cylinder, MAX_OBSTACLES>,
    /// The open hand touched an obstacle where the trajectory started and has not been clear
    /// since: `step` lets it move out instead of refusing every sample.
    in_contact: bool,
    report: ReplanReport,
}

/// Obstacles a session keeps for checking its samples (further ones are ignored by `step`'s check
/// but still avoided by the plan).
pub const MAX_OBSTACLES: usize = 32;

impl<const C: usize, const W: usize, const OPEN: usize, const P: usize> PlanSession<C, W, OPEN, P> {
    /// A session for `arm` (the map's arm).
    pub fn new(arm: Arm, config: SessionConfig) -> Self {
        PlanSession {
            arm,
            config,
            planner: Planner::new(),
            blocked: BitSet::new(),
            cache: RealiseCache::new(),
            cache_for: None,
            samples: SampleCache::new(),
            raw: Vec::new(),
            waypoints: Vec::new(),
            cells: Vec::new(),
            joints: Vec::new(),
            path: None,
            follower: TrajectoryFollower::new(arm, config.limits, [0.0; 5]),
            solver: PostureSolver {
                to_torso: Pose::IDENTITY,
                hand_up: Vec3::Z,
                wrist_ref: 0.0,
                shoulder: Vec3::ZERO,
            },
            shoulder: ShoulderPosition::Stand,
            hand_up: Vec3::Z,
            obstacles: Vec::new(),
            in_contact: false,
            report: ReplanReport::EMPTY,
        }
    }

    /// The arm this session plans for.
    pub fn arm(&self) -> Arm {
        self.arm
    }

    /// The settings.
    pub fn config(&self) -> &SessionConfig {
        &self.config
    }

    /// Change the settings (takes effect at the next re-plan).
    pub fn set_config(&mut self, config: SessionConfig) {
        self.config = config;
    }

    /// Limit A*'s open list to `n` entries (see [`Planner::set_open_limit`]).
    pub fn set_open_limit(&mut self, n: usize) {
        self.planner.set_open_limit(n);
    }

    /// Plan anew from the hand at `scene.joints` to the best reachable grasp of the object. On
    /// success the follower restarts at the hand; on failure there is no trajectory until the next
    /// successful re-plan ([`Self::step`] says [`StepError::NoTrajectory`]) and
    /// [`Self::last_report`] tells how far it got.
    pub fn replan<const CAP: usize>(
        &mut self,
        map: &ReachMap<'_, CAP>,
        scene: &GraspScene<'_>,
    ) -> Result<ReplanReport, ReplanError> {
        self.path = None;
        self.waypoints.clear();
        self.report = ReplanReport::EMPTY;
        let calls = |s: &Self| s.cache.ik_calls().wrapping_add(s.samples.ik_calls());
        let calls_before = calls(self);
        let result = self.replan_inner(map, scene);
        self.report.ik_calls = calls(self).wrapping_sub(calls_before);
        result.map(|()| self.report)
    }

    fn replan_inner<const CAP: usize>(
        &mut self,
        map: &ReachMap<'_, CAP>,
        scene: &GraspScene<'_>,
    ) -> Result<(), ReplanError> {
        let arm = self.arm;
        if map.arm() != arm || !scene.object_in_torso.translation.is_finite() {
            return Err(ReplanError::BadInput);
        }
        let hand_now = forward(arm, &scene.joints).map_err(|_| ReplanError::BadInput)?;
        let shoulder = scene.shoulder;
        if self.cache_for != Some((*map.geometry(), shoulder)) {
            self.cache.clear();
            self.samples.clear();
            self.cache_for = Some((*map.geometry(), shoulder));
        }
        let hm = self.config.hand_model;
        let approach = self.config.approach.max(0.0);
        let grasp_hm = self.config.grasp_hand_model();
        let check = GraspCheck {
            hand_model: &grasp_hm,
            obstacles: scene.obstacles,
            approach,
            realise: self.config.realise,
            wrist_yaw: scene.joints[4],
        };
        let grasp =
            select_reachable_grasp(map, scene.rules, &scene.object_in_torso, shoulder, &check)
                .map_err(ReplanError::NoGrasp)?;
        self.report.grasp = Some(grasp);
        let standing_from_torso = shoulder.standing_from_torso();
        let hand = Waypoint {
            reference: standing_from_torso.transform_point(hand_now.reference),
            dir: standing_from_torso.transform_vector(hand_now.lower_arm_dir),
        };
        let grasp_wp = Waypoint {
            reference: grasp.choice.reference,
            dir: grasp.choice.direction,
        };
        let [pre, mid] = grasp.approach;
        // A hand already on the approach (or at the grasp) goes straight in.
        let d = grasp.choice.direction;
        let along = (hand.reference - pre.waypoint.reference).dot(d);
        let lateral = (hand.reference - pre.waypoint.reference - d * along).length();
        let on_approach = along > 0.0
            && along <= approach + 0.002
            && lateral <= 0.01
            && hand.dir.dot(d) >= libm::cosf(20f32.to_radians());
        if on_approach || (hand.reference - grasp_wp.reference).length() < 0.005 {
            self.waypoints.clear();
            self.cells.clear();
            self.joints.clear();
            for (w, q) in [(hand, scene.joints), (grasp_wp, grasp.joints)] {
                let _ = self.waypoints.push(w);
                let _ = self.cells.push(None);
                let _ = self.joints.push(q);
            }
            return self.start_following(arm, shoulder, &grasp, scene);
        }
        let params = PlannerParams {
            hand_up: grasp.choice.hand_up,
            ..self.config.params
        };
        let space = MapSpace::new(map, shoulder);
        let request = PlanRequest {
            grasp: pre.waypoint,
            hand,
            obstacles: scene.obstacles,
            hand_model: &hm,
            params: &params,
        };
        // Checks during planning keep a clearance; the samples of `step` are checked without.
        let inflated = HandModel {
            finger_radius: hm.finger_radius + self.config.clearance.max(0.0),
            ..hm
        };
        let check_ctx = ArmContext {
            arm,
            shoulder,
            hand_up: grasp.choice.hand_up,
            wrist_ref: grasp.joints[4],
            hand_model: &inflated,
            obstacles: scene.obstacles,
        };
        self.blocked.clear();
        let mut attempts = 0;
        loop {
            if attempts >= self.config.max_attempts.max(1) {
                return Err(ReplanError::NoPath { proven: false });
            }
            attempts += 1;
            self.report.attempts = attempts;
            let plan = self
                .planner
                .plan_avoiding(&space, &request, Some(&self.blocked), &mut self.raw)
                .map_err(ReplanError::Plan)?;
            self.report.plan = Some(plan);
            if let PlanStatus::NoPath { proven } = plan.status {
                return Err(ReplanError::NoPath {
                    proven: proven && self.report.blocked == 0,
                });
            }
            // (A hand in the pre-grasp pose's cell gets the one-waypoint path [hand].)
            if self.raw.len() > 1
                && self.raw.last().map(|w| w.reference) != Some(pre.waypoint.reference)
            {
                return Err(ReplanError::PathTooLong);
            }
            // Realise the waypoints between the hand (exact: its own joints) and the approach
            // (checked at selection); remember each one's cell (to block) and joints.
            self.waypoints.clear();
            self.cells.clear();
            self.joints.clear();
            let _ = self.waypoints.push(hand);
            let _ = self.cells.push(None);
            let _ = self.joints.push(scene.joints);
            let mut prev = scene.joints;
            let mut failed: Option<u32> = None;
            let n = self.raw.len();
            for i in 1..n.saturating_sub(1) {
                let w = self.raw[i];
                let Some(c) = space.cell_of(w.reference) else {
                    return Err(ReplanError::BadInput);
                };
                let id = cell_id(&space, c);
                match realise(
                    &mut self.cache,
                    &check_ctx,
                    id,
                    w.reference,
                    w.dir,
                    &prev,
                    &self.config.realise,
                ) {
                    Some(r) => {
                        let _ = self.waypoints.push(r.waypoint);
                        let _ = self.cells.push(Some(id));
                        let _ = self.joints.push(r.joints);
                        prev = r.joints;
                    }
                    None => {
                        failed = Some(id);
                        break;
                    }
                }
            }
            if failed.is_none() {
                let jump = max_jump(&pre.joints, &prev);
                if jump > self.config.realise.max_joint_jump {
                    // Arrive from another cell (or give up if the hand is next to the grasp).
                    match self.cells.last().copied().flatten() {
                        Some(id) => failed = Some(id),
                        None => return Err(ReplanError::NoPath { proven: false }),
                    }
                }
            }
            if let Some(id) = failed {
                self.blocked.set(id);
                self.report.blocked += 1;
                continue;
            }
            let ends: &[(Waypoint, [f32; 5])] = if approach > 0.0 {
                &[
                    (pre.waypoint, pre.joints),
                    (mid.waypoint, mid.joints),
                    (grasp_wp, grasp.joints),
                ]
            } else {
                &[(grasp_wp, grasp.joints)]
            };
            for (w, q) in ends {
                if self.waypoints.push(*w).is_err()
                    || self.cells.push(None).is_err()
                    || self.joints.push(*q).is_err()
                {
                    return Err(ReplanError::PathTooLong);
                }
            }
            // Samples between the waypoints, as the follower will meet them.
            let exact_ctx = ArmContext {
                hand_model: &hm,
                ..check_ctx
            };
            match self.check_samples(&check_ctx, &exact_ctx, ends.len())? {
                None => break,
                Some(id) => {
                    self.blocked.set(id);
                    self.report.blocked += 1;
                }
            }
        }
        self.start_following(arm, shoulder, &grasp, scene)
    }

    /// Check [`SAMPLES_PER_SEGMENT`] samples with the planning clearance, and the ones before,
    /// between and after them and the segment's end as `step` will (more between them where the
    /// solution jumps), of every segment of the spline through the
    /// waypoints whose shape the path decides: all up to the pre-grasp pose, and the first
    /// approach segment (the last `fixed` waypoints, the approach, were checked at selection).
    /// `Ok(Some(cell))`: a sample failed, block that cell; `Ok(None)`: all passed.
    fn check_samples(
        &mut self,
        ctx: &ArmContext<'_>,
        exact_ctx: &ArmContext<'_>,
        fixed: usize,
    ) -> Result<Option<u32>, ReplanError> {
        let path = BezierPath::<P>::from_waypoints(&self.waypoints).map_err(spline_error)?;
        let n = self.waypoints.len();
        // Segments 0 ..= n − fixed − 1 end at or before the pre-grasp pose; with an approach
        // (pre-grasp, mid, grasp) the one after it is shaped by the path too: Catmull-Rom's
        // tangent at the pre-grasp pose depends on the last planned waypoint.
        let checked = n.saturating_sub(fixed) + usize::from(fixed >= 3);
        // Each sample's solution must be near the one before it, as the follower moves
        // continuously, so the chain of solutions runs on across waypoints from the hand's
        // joints: only the solution nearest the one before counts (`check_sample`), within half
        // the waypoints' jump limit (the samples are a sixth of a segment apart).
        let chained = RealiseParams {
            max_joint_jump: self.config.realise.max_joint_jump * 0.5,
            ..self.config.realise
        };
        let catch_up = self.config.limits.max_catch_up;
        let mut near = self.joints[0];
        for i in 0..checked.min(n.saturating_sub(1)) {
            // The segment from waypoint i to i+1 depends on waypoints i-1 ..= i+2.
            let lo = i.saturating_sub(1);
            let hi = (i + 3).min(n);
            let shape = &self.waypoints[lo..hi];
            let (u0, u1) = (path.knot(i), path.knot(i + 1));
            let (w0, w1) = (self.joints[i][4], self.joints[i + 1][4]);
            // The approach segment's poses were checked without a clearance at selection.
            let approach = i + fixed >= n;
            // The full samples at k/(S+1) (the even ones of 2S+1 at j/(2S+2)) keep the planning
            // clearance; the ones between them, the approach's and the segment's end are
            // checked as `step` checks.
            let parts = 2 * SAMPLES_PER_SEGMENT + 2;
            let mut from = 0.0f32;
            for j in 1..=parts {
                let target = j as f32 / parts as f32;
                let clearance = j % 2 == 0 && j < parts && !approach;
                // Where the solution jumps by more than the follower catches up with, halve the
                // step until it does not (a branch that bends fast) or the step is tiny (an IK
                // branch that ends: the follower would stall there).
                let mut to = target;
                let mut halvings = 0;
                loop {
                    let (sample, _) = path.eval(u0 + (u1 - u0) * to);
                    let key = sample_key(shape, to);
                    // WristYaw as `step` will move it: interpolated between the waypoints'.
                    let wrist = w0 + (w1 - w0) * to;
                    let at = if clearance && to == target {
                        ctx
                    } else {
                        exact_ctx
                    };
                    let solution = check_sample(
                        &mut self.samples,
                        at,
                        key,
                        &sample,
                        &near,
                        wrist,
                        &SAMPLE_PULL,
                        &chained,
                    );
                    let jump = solution.map(|q| max_jump(&q, &near));
                    match (solution, jump) {
                        (Some(q), Some(jump)) if jump <= catch_up => {
                            near = q;
                            from = to;
                            if to == target {
                                break;
                            }
                            to = target;
                            halvings = 0;
                        }
                        (Some(_), _) if halvings < MAX_SAMPLE_HALVINGS => {
                            to = 0.5 * (from + to);
                            halvings += 1;
                        }
                        _ => {
                            // Block the segment's later planned end, or else the planned
                            // waypoint before it (for the approach segment: the one that set
                            // its tangent).
                            return match self.cells[..=i + 1].iter().rev().find_map(|c| *c) {
                                Some(id) => Ok(Some(id)),
                                None => Err(ReplanError::NoPath { proven: false }),
                            };
                        }
                    }
                }
            }
        }
        Ok(None)
    }

    /// Spline the waypoints and restart the follower at the hand.
    fn start_following(
        &mut self,
        arm: Arm,
        shoulder: ShoulderPosition,
        grasp: &ReachableGrasp,
        scene: &GraspScene<'_>,
    ) -> Result<(), ReplanError> {
        let standing_from_torso = shoulder.standing_from_torso();
        let path = BezierPath::from_waypoints(&self.waypoints).map_err(spline_error)?;
        self.report.waypoints = self.waypoints.len() as u32;
        self.report.path_length = self
            .waypoints
            .windows(2)
            .map(|w| (w[1].reference - w[0].reference).length())
            .sum();
        self.path = Some(path);
        self.follower = TrajectoryFollower::new(arm, self.config.limits, scene.joints);
        let to_torso = standing_from_torso.inverse();
        self.solver = PostureSolver {
            to_torso,
            hand_up: to_torso.transform_vector(grasp.choice.hand_up),
            wrist_ref: grasp.joints[4],
            shoulder: crate::kinematics::arm::shoulder_in_torso(arm),
        };
        self.shoulder = shoulder;
        self.hand_up = grasp.choice.hand_up;
        self.obstacles.clear();
        for o in scene.obstacles.iter().take(MAX_OBSTACLES) {
            let _ = self.obstacles.push(*o);
        }
        self.in_contact = hand_collides(
            arm,
            &scene.joints,
            shoulder,
            &self.config.hand_model,
            &self.obstacles,
        );
        Ok(())
    }

    /// The joints for the next motion period, along the trajectory of the last re-plan.
    ///
    /// WristYaw follows the waypoints' wrist angles interpolated along the path (from the hand's
    /// own at the start), as the re-plan checked the samples, at most at its speed limit.
    ///
    /// A sample that brings the open hand into an obstacle is refused ([`StepError::Collision`]);
    /// but a hand that already touched one where the trajectory started (an object placed
    /// against the resting fingers) may move on while it is still in contact, on its way out.
    pub fn step(&mut self) -> Result<Step, StepError> {
        let path = self.path.as_ref().ok_or(StepError::NoTrajectory)?;
        let before = self.follower.joints()[4];
        let mut joints = self
            .follower
            .step(path, &self.solver)
            .map_err(StepError::Trajectory)?;
        let u = self.follower.u();
        let mut i = 0;
        while i + 2 < self.joints.len() && u >= path.knot(i + 1) {
            i += 1;
        }
        if i + 1 < self.joints.len() {
            let (k0, k1) = (path.knot(i), path.knot(i + 1));
            let s = if k1 > k0 {
                ((u - k0) / (k1 - k0)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let planned = self.joints[i][4] + (self.joints[i + 1][4] - self.joints[i][4]) * s;
            let limit = self.arm.joints()[4].max_speed()
                * self.config.limits.speed_fraction
                * self.config.limits.dt;
            joints[4] = crate::motion::step_toward(before, planned, limit);
            self.follower.set_wrist_yaw(joints[4]);
        }
        let touches = hand_collides(
            self.arm,
            &joints,
            self.shoulder,
            &self.config.hand_model,
            &self.obstacles,
        );
        if touches && !self.in_contact {
            return Err(StepError::Collision {
                u: self.follower.u(),
            });
        }
        self.in_contact &= touches;
        Ok(Step {
            joints,
            done: self.follower.is_done(path),
        })
    }

    /// Whether the trajectory's end (the grasp) is reached; false without a trajectory.
    pub fn is_done(&self) -> bool {
        self.path.as_ref().is_some_and(|p| self.follower.is_done(p))
    }

    /// Whether there is a trajectory to follow.
    pub fn has_trajectory(&self) -> bool {
        self.path.is_some()
    }

    /// The joints of the last step (the re-plan's start joints before the first step).
    pub fn joints(&self) -> [f32; 5] {
        self.follower.joints()
    }

    /// The realised waypoints of the trajectory, hand first, grasp last (empty without one).
    pub fn waypoints(&self) -> &[Waypoint] {
        &self.waypoints
    }

    /// A*'s waypoints of its last run (cell centres with map directions), hand first.
    pub fn planned_waypoints(&self) -> &[Waypoint] {
        &self.raw
    }

    /// The Bezier path of the trajectory.
    pub fn path(&self) -> Option<&BezierPath<P>> {
        self.path.as_ref()
    }

    /// The follower's place on the path (knot parameter).
    pub fn progress(&self) -> f32 {
        self.follower.u()
    }

    /// What the last re-plan did.
    pub fn last_report(&self) -> &ReplanReport {
        &self.report
    }

    /// The planner of the last A* run (which cells it evaluated and expanded, for figures).
    pub fn planner(&self) -> &Planner<C, W, OPEN> {
        &self.planner
    }

    /// Whether `cell` (id in the map at the last posture) was blocked in the last re-plan.
    pub fn was_blocked(&self, id: u32) -> bool {
        self.blocked.get(id)
    }
}
