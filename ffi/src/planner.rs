//! The planner alone: grasp selection, A* through one arm's reachability map, realised waypoints,
//! the Bezier trajectory and its follower — for teams that keep their own behaviour and only want
//! the arm's motion to a grasp of an object whose pose they know.

use core::ffi::c_void;
use core::ptr::addr_of_mut;

use glam::Vec3;
use grab_core::grasp::{GraspRule, MUG_BODY, MUG_RULES};
use grab_core::grasp_controller::{scene_obstacles, MAP_CELLS, MAX_EXTRA_OBSTACLES};
use grab_core::plan::collision::Cylinder;
use grab_core::plan::session::{GraspScene, MapPlanSession, ReplanReport, SessionConfig};
use grab_core::reach::ReachMap;

use crate::status::*;
use crate::types::*;
use crate::util::{self, Arena};

/// Grasp rules a call takes at most.
pub const GRAB_MAX_RULES: usize = 16;
/// Extra obstacles a call takes at most (beyond the object's body, its support and the legs).
pub const GRAB_MAX_OBSTACLES: usize = 8;
const _: () = assert!(GRAB_MAX_OBSTACLES == MAX_EXTRA_OBSTACLES);

/// A planner for one arm in caller storage (opaque; the handle is the storage's address).
pub struct GrabPlanner {
    _opaque: [u8; 0],
}

/// What to plan for. `grab_plan_request_default` fills in the defaults (the mug).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct GrabPlanRequest {
    /// The object's pose: its model frame in the standing torso frame (x forward, y left, z up).
    pub object_in_torso: GrabPose,
    /// The arm's five joints now (ShoulderPitch, ShoulderRoll, ElbowYaw, ElbowRoll, WristYaw),
    /// measured or last commanded, in the torso frame of `shoulder`.
    pub joints: [f32; 5],
    /// The torso posture now, `GRAB_SHOULDER_*` (the planner only moves the arm).
    pub shoulder: u32,
    /// The object's grasp rules in its model frame, `rule_count` of them (at most
    /// `GRAB_MAX_RULES`, read during the call); NULL with 0: the mug's.
    pub rules: *const GrabGraspRule,
    /// Entries of `rules`.
    pub rule_count: usize,
    /// The model axis that points up when the object stands (unit).
    pub object_up: [f32; 3],
    /// The object's body as an upright cylinder from its origin along `object_up`: height, m.
    pub object_height: f32,
    /// Its radius, m.
    pub object_radius: f32,
    /// The object stands on a support of its radius reaching this far below its bottom, m (the
    /// hand must not pass under it); 0: none.
    pub support_depth: f32,
    /// More obstacles for the hand, standing torso frame, `obstacle_count` of them (at most
    /// `GRAB_MAX_OBSTACLES`, read during the call); the legs are always obstacles.
    pub obstacles: *const GrabCylinder,
    /// Entries of `obstacles`.
    pub obstacle_count: usize,
}

/// What a plan found (written also when planning fails, as far as it got).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabPlanResult {
    /// Whether a grasp was selected (the fields up to `grasp_joints` are valid).
    pub has_grasp: bool,
    /// Which rule (index into the request's rules).
    pub rule: u32,
    /// At which shoulder position, `GRAB_SHOULDER_*`.
    pub shoulder: u32,
    /// The palm point of the grasp, standing torso frame.
    pub palm: [f32; 3],
    /// The map's reference point (on the lower-arm axis) of the grasp: where the path ends.
    pub reference: [f32; 3],
    /// The lower-arm direction at the grasp.
    pub direction: [f32; 3],
    /// The wanted wrist z axis.
    pub hand_up: [f32; 3],
    /// Angle between `direction` and the rule's preferred direction, rad.
    pub angle: f32,
    /// The grasp's score (smaller is better).
    pub score: f32,
    /// The arm's joints at the grasp.
    pub grasp_joints: [f32; 5],
    /// Waypoints of the trajectory (0 without one).
    pub waypoints: u32,
    /// Palm path length along the waypoints, m.
    pub path_length: f32,
    /// A* runs.
    pub attempts: u32,
    /// Cells blocked because their waypoint was not realisable.
    pub blocked: u32,
    /// Inverse-kinematics calls.
    pub ik_calls: u32,
    /// Whether A* ran (the next four fields are valid).
    pub has_search: bool,
    /// A* nodes expanded (last run).
    pub nodes_expanded: u32,
    /// Cells evaluated.
    pub nodes_evaluated: u32,
    /// Nodes dropped because the open list was full.
    pub nodes_dropped: u32,
    /// Path cost (equation 9 of the paper).
    pub cost: f32,
}

/// A waypoint of the trajectory: the map's reference point and the lower-arm direction, standing
/// torso frame.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabWaypoint {
    /// The reference point (on the lower-arm axis, 57.75 mm past the wrist), m.
    pub reference: [f32; 3],
    /// The lower-arm direction (unit).
    pub direction: [f32; 3],
}

/// One step of the follower: the arm's joint targets for the next motion period (12 ms).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabPlanStep {
    /// The five arm joints to command, torso frame of the plan's shoulder position.
    pub joints: [f32; 5],
    /// Whether the grasp (the trajectory's end) is reached.
    pub done: bool,
}

#[repr(C)]
struct PlannerArena {
    magic: u64,
    map: ReachMap<'static, MAP_CELLS>,
    session: MapPlanSession,
}

impl Arena for PlannerArena {
    const MAGIC: u64 = u64::from_le_bytes(*b"GRABPLN1");
}

const SIZE: usize = core::mem::size_of::<PlannerArena>();
const ALIGN: usize = core::mem::align_of::<PlannerArena>();

/// Bytes of storage a planner needs (600 KB: the A* graph over the map's 13 824 cells, its open
/// list, the caches).
#[no_mangle]
pub extern "C" fn grab_planner_storage_size() -> usize {
    SIZE
}

/// The alignment a planner's storage needs (a power of two).
#[no_mangle]
pub extern "C" fn grab_planner_storage_align() -> usize {
    ALIGN
}

/// Build a planner for the arm of a reachability map in `storage` and write its handle to
/// `*planner`.
///
/// * `storage`: at least `grab_planner_storage_size()` bytes aligned to
///   `grab_planner_storage_align()`, owned by the caller; the planner lives in it until the caller
///   frees or reuses it (nothing to release). It must not move while the planner is used.
/// * `map`, `map_len`: a reachability-map blob (`grab reach build`, or the committed
///   `cli/assets/reach/left_20mm.reach` or `right_20mm.reach`), **borrowed, not copied**: the caller keeps those bytes
///   alive and unchanged for as long as the planner is used. The map says which arm.
///
/// # Safety
/// `storage` writable for `storage_len` bytes; `map` readable for `map_len` bytes for the
/// planner's life; `planner` writable.
#[no_mangle]
pub unsafe extern "C" fn grab_planner_init(
    storage: *mut c_void,
    storage_len: usize,
    map: *const u8,
    map_len: usize,
    planner: *mut *mut GrabPlanner,
) -> GrabStatus {
    util::status((|| {
        let out = util::out(planner)?;
        // SAFETY: readable for the planner's life (the contract).
        let blob: &'static [u8] = unsafe { util::bytes(map, map_len)? };
        let base = util::check_storage(storage, storage_len, SIZE, ALIGN)?;
        let map = ReachMap::<MAP_CELLS>::parse(blob).map_err(|_| GRAB_E_BAD_MAP)?;
        let a = base.cast::<PlannerArena>();
        // SAFETY: aligned, SIZE writable bytes (checked); fields written through raw places.
        // (The session is built on the stack first: init needs up to 2 MB of stack.)
        unsafe {
            addr_of_mut!((*a).magic).write(0);
            addr_of_mut!((*a).map).write(map);
            write_session(addr_of_mut!((*a).session), map.arm());
            addr_of_mut!((*a).magic).write(PlannerArena::MAGIC);
            out.write(a.cast());
        }
        Ok(())
    })())
}

/// Write a new planning session for `arm` to `dst`. Not inlined, so that the session (600 KB)
/// exists at most once on the stack, in this function's frame, before it is moved into the
/// storage.
///
/// # Safety
/// `dst` must be valid for writing a `MapPlanSession` and aligned for it.
#[inline(never)]
pub(crate) unsafe fn write_session(dst: *mut MapPlanSession, arm: grab_core::joints::Arm) {
    // SAFETY: the caller's contract.
    unsafe { dst.write(MapPlanSession::new(arm, SessionConfig::default())) }
}

/// # Safety
/// `p` NULL or a live planner handle.
unsafe fn arena<'a>(p: *mut GrabPlanner) -> Result<&'a mut PlannerArena, GrabStatus> {
    // SAFETY: the contract; the magic says init built the arena, and nothing else refers to it
    // during the call (one thread per handle).
    unsafe { Ok(&mut *util::arena::<PlannerArena, _>(p)?) }
}

/// The arm the planner plans for, `GRAB_ARM_LEFT` or `GRAB_ARM_RIGHT`, to `*arm`.
///
/// # Safety
/// `planner` a live handle or NULL; `arm` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_planner_arm(planner: *mut GrabPlanner, arm: *mut i32) -> GrabStatus {
    util::status((|| {
        let out = util::out(arm)?;
        // SAFETY: the contract, passed on.
        let a = unsafe { arena(planner)? };
        // SAFETY: checked non-null, writable.
        unsafe { out.write(arm_code(Some(a.map.arm()))) };
        Ok(())
    })())
}

/// The defaults of a request: the object at the torso origin (set `object_in_torso`), the arm's
/// joints zero (set `joints`), standing, the mug's rules and body (z up, 95 mm high, 37.5 mm
/// radius) on a 0.3 m support, no extra obstacles.
///
/// # Safety
/// `request` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_plan_request_default(request: *mut GrabPlanRequest) -> GrabStatus {
    util::status((|| {
        let out = util::out(request)?;
        let r = GrabPlanRequest {
            object_in_torso: GrabPose::IDENTITY,
            joints: [0.0; 5],
            shoulder: GRAB_SHOULDER_STAND,
            rules: core::ptr::null(),
            rule_count: 0,
            object_up: [0.0, 0.0, 1.0],
            object_height: MUG_BODY.0,
            object_radius: MUG_BODY.1,
            support_depth: 0.3,
            obstacles: core::ptr::null(),
            obstacle_count: 0,
        };
        // SAFETY: checked non-null, writable.
        unsafe { out.write(r) };
        Ok(())
    })())
}

/// A unit vector of the caller (within 1e-3).
pub(crate) fn unit(v: [f32; 3]) -> Result<Vec3, GrabStatus> {
    let v = Vec3::from_array(v);
    if v.is_finite() && (v.length() - 1.0).abs() <= 1e-3 {
        Ok(v)
    } else {
        Err(GRAB_E_BAD_ARGUMENT)
    }
}

/// A length of the caller: finite, 0..=max.
pub(crate) fn length(x: f32, max: f32) -> Result<f32, GrabStatus> {
    if (0.0..=max).contains(&x) {
        Ok(x)
    } else {
        Err(GRAB_E_BAD_ARGUMENT)
    }
}

/// Rules of the caller (NULL with 0: the mug's), copied.
///
/// # Safety
/// `rules` NULL or readable for `count` entries.
pub(crate) unsafe fn rules_in(
    rules: *const GrabGraspRule,
    count: usize,
) -> Result<([GraspRule; GRAB_MAX_RULES], usize), GrabStatus> {
    if count == 0 {
        let mut buf = [MUG_RULES[0]; GRAB_MAX_RULES];
        buf[..MUG_RULES.len()].copy_from_slice(&MUG_RULES);
        return Ok((buf, MUG_RULES.len()));
    }
    // SAFETY: the contract, passed on.
    unsafe { util::read_array(rules, count, MUG_RULES[0], GrabGraspRule::to_core) }
}

/// Obstacles of the caller, copied.
///
/// # Safety
/// `obstacles` NULL or readable for `count` entries.
pub(crate) unsafe fn obstacles_in(
    obstacles: *const GrabCylinder,
    count: usize,
) -> Result<([Cylinder; GRAB_MAX_OBSTACLES], usize), GrabStatus> {
    let fill = Cylinder {
        axis: grab_core::plan::collision::Segment {
            a: Vec3::ZERO,
            b: Vec3::ZERO,
        },
        radius: 0.0,
    };
    // SAFETY: the contract, passed on.
    unsafe { util::read_array(obstacles, count, fill, GrabCylinder::to_core) }
}

fn result_of(report: &ReplanReport) -> GrabPlanResult {
    let mut r = GrabPlanResult {
        has_grasp: false,
        rule: 0,
        shoulder: GRAB_SHOULDER_STAND,
        palm: [0.0; 3],
        reference: [0.0; 3],
        direction: [0.0; 3],
        hand_up: [0.0; 3],
        angle: 0.0,
        score: 0.0,
        grasp_joints: [0.0; 5],
        waypoints: report.waypoints,
        path_length: report.path_length,
        attempts: report.attempts,
        blocked: report.blocked,
        ik_calls: report.ik_calls,
        has_search: false,
        nodes_expanded: 0,
        nodes_evaluated: 0,
        nodes_dropped: 0,
        cost: 0.0,
    };
    if let Some(g) = &report.grasp {
        let c = &g.choice;
        r.has_grasp = true;
        r.rule = c.rule as u32;
        r.shoulder = shoulder_code(c.shoulder);
        r.palm = c.palm.to_array();
        r.reference = c.reference.to_array();
        r.direction = c.direction.to_array();
        r.hand_up = c.hand_up.to_array();
        r.angle = c.angle;
        r.score = c.score;
        r.grasp_joints = g.joints;
    }
    if let Some(p) = &report.plan {
        r.has_search = true;
        r.nodes_expanded = p.expanded;
        r.nodes_evaluated = p.evaluated;
        r.nodes_dropped = p.dropped;
        r.cost = p.cost;
    }
    r
}

/// Plan anew: select a grasp of the object the arm can take, A* from it to the hand through the
/// map, realise the waypoints by inverse kinematics, spline them, and restart the follower at
/// the hand. `GRAB_OK` when there is a trajectory; otherwise the reason (`GRAB_E_NOT_IN_MAP`,
/// `GRAB_E_OUT_OF_REACH`, `GRAB_E_GRASP_COLLIDES`, `GRAB_E_NO_APPROACH`, `GRAB_E_OUTSIDE_MAP`,
/// `GRAB_E_NO_PATH`, `GRAB_E_BUDGET`, `GRAB_E_PATH_TOO_LONG`, `GRAB_E_BAD_INPUT`) and no
/// trajectory until the next successful plan. `*result` (if not NULL) is written in both cases
/// — not on argument errors (NULL pointers, bad numbers, too many rules or obstacles).
///
/// # Safety
/// `planner` a live handle or NULL; `request` readable or NULL, its arrays readable for their
/// counts; `result` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_planner_plan(
    planner: *mut GrabPlanner,
    request: *const GrabPlanRequest,
    result: *mut GrabPlanResult,
) -> GrabStatus {
    util::status((|| {
        let out = util::out_opt(result);
        // SAFETY: the contract, passed on.
        let a = unsafe { arena(planner)? };
        // SAFETY: as above.
        let q = unsafe { util::read_in(request)? };
        let pose = q.object_in_torso.to_valid()?;
        let shoulder = shoulder_from(q.shoulder)?;
        let up = unit(q.object_up)?;
        let body = (length(q.object_height, 1.0)?, length(q.object_radius, 1.0)?);
        let support = length(q.support_depth, 2.0)?;
        // SAFETY: as above.
        let (rules, n_rules) = unsafe { rules_in(q.rules, q.rule_count)? };
        // SAFETY: as above.
        let (extra, n_extra) = unsafe { obstacles_in(q.obstacles, q.obstacle_count)? };
        let obstacles = scene_obstacles(&pose, up, body, support, &extra[..n_extra]);
        let scene = GraspScene {
            object_in_torso: pose,
            rules: &rules[..n_rules],
            shoulder,
            joints: q.joints,
            obstacles: &obstacles,
        };
        let outcome = a.session.replan(&a.map, &scene);
        if let Some(out) = out {
            // SAFETY: non-null, writable by the contract.
            unsafe { out.write(result_of(a.session.last_report())) };
        }
        outcome.map(|_| ()).map_err(replan_status)
    })())
}

/// The realised waypoints of the trajectory (hand first, grasp last): writes the first
/// `min(capacity, count)` to `waypoints` and their number to `*count`. `waypoints` may be NULL
/// with `capacity` 0 to ask for the count.
///
/// # Safety
/// `planner` a live handle or NULL; `waypoints` writable for `capacity` entries (or NULL with 0);
/// `count` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_planner_waypoints(
    planner: *mut GrabPlanner,
    waypoints: *mut GrabWaypoint,
    capacity: usize,
    count: *mut usize,
) -> GrabStatus {
    util::status((|| {
        let n_out = util::out(count)?;
        if capacity > 0 && waypoints.is_null() {
            return Err(GRAB_E_NULL);
        }
        // SAFETY: the contract, passed on.
        let a = unsafe { arena(planner)? };
        let w = a.session.waypoints();
        for (i, p) in w.iter().take(capacity).enumerate() {
            let v = GrabWaypoint {
                reference: p.reference.to_array(),
                direction: p.dir.to_array(),
            };
            // SAFETY: i < capacity: inside the caller's array (the contract); unaligned write.
            unsafe { waypoints.add(i).write_unaligned(v) };
        }
        // SAFETY: checked non-null, writable.
        unsafe { n_out.write(w.len()) };
        Ok(())
    })())
}

/// The follower's next step along the trajectory (one motion period, 12 ms): the arm's joints to
/// command. `GRAB_E_NO_TRAJECTORY` without a plan; `GRAB_E_COLLISION` when the open hand would
/// touch an obstacle at the next sample (hold the arm and plan again).
///
/// # Safety
/// `planner` a live handle or NULL; `step` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_planner_step(
    planner: *mut GrabPlanner,
    step: *mut GrabPlanStep,
) -> GrabStatus {
    util::status((|| {
        let out = util::out(step)?;
        // SAFETY: the contract, passed on.
        let a = unsafe { arena(planner)? };
        let s = a.session.step().map_err(step_status)?;
        // SAFETY: checked non-null, writable.
        unsafe {
            out.write(GrabPlanStep {
                joints: s.joints,
                done: s.done,
            })
        };
        Ok(())
    })())
}
