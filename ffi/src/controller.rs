//! The whole grasp, closed-loop: the core's `GraspController` (gaze → search → approach with
//! re-planning → close → lift) in caller storage, stepped once per joint-bus cycle.

use core::ffi::{c_char, c_void};
use core::ptr::{addr_of, addr_of_mut};

use grab_core::controller::{Controller, FrameInput};
use grab_core::grasp::GraspRule;
use grab_core::grasp_controller::stereo_cns::CnsLayout;
use grab_core::grasp_controller::{
    CameraSetup, GraspConfig, GraspController, GraspResources, Phase, MAP_CELLS,
};
use grab_core::joints::{Arm, Joint};
use grab_core::kinematics::head::EyeMount;
use grab_core::model::blob::Model;
use grab_core::motion::limit_command;
use grab_core::plan::collision::Cylinder;
use grab_core::plan::session::MapPlanSession;
use grab_core::reach::ReachMap;
use grab_core::robot::{JointCommand, JointState};
use grab_core::time::Instant;

use crate::planner::{length, obstacles_in, rules_in, GRAB_MAX_OBSTACLES, GRAB_MAX_RULES};
use crate::status::*;
use crate::types::*;
use crate::util::{self, Arena};

/// A grasp controller in caller storage (opaque; the handle is the storage's address).
pub struct GrabController {
    _opaque: [u8; 0],
}

/// Phase `kind`s: turning the head to the gaze posture.
pub const GRAB_PHASE_GAZE: u32 = 0;
/// Looking for the object; the arms hold.
pub const GRAB_PHASE_SEARCH: u32 = 1;
/// Moving the hand to the grasp.
pub const GRAB_PHASE_APPROACH: u32 = 2;
/// Closing the hand at the grasp.
pub const GRAB_PHASE_CLOSE: u32 = 3;
/// Lifting the object.
pub const GRAB_PHASE_LIFT: u32 = 4;
/// Done: the hand holds the object up.
pub const GRAB_PHASE_HOLDING: u32 = 5;
/// The object is seen but no arm has a reachable grasp; the arms hold (tried again when it moves).
pub const GRAB_PHASE_UNREACHABLE: u32 = 6;
/// A grasp exists but no path to it was found for a while (tried again every frame).
pub const GRAB_PHASE_BLOCKED: u32 = 7;

/// Where the grasp is.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GrabPhase {
    /// `GRAB_PHASE_*`.
    pub kind: u32,
    /// The arm of the phase (`GRAB_ARM_*`; `GRAB_ARM_NONE` in gaze, search and unreachable).
    pub arm: i32,
    /// When closing began, µs (`GRAB_PHASE_CLOSE` only; `GRAB_NO_TIME` otherwise).
    pub since_us: u64,
}

impl From<Phase> for GrabPhase {
    fn from(p: Phase) -> Self {
        GrabPhase::from_core(p)
    }
}

impl GrabPhase {
    pub(crate) fn from_core(p: Phase) -> Self {
        let (kind, arm, since) = match p {
            Phase::Gaze => (GRAB_PHASE_GAZE, None, None),
            Phase::Search => (GRAB_PHASE_SEARCH, None, None),
            Phase::Approach { arm } => (GRAB_PHASE_APPROACH, Some(arm), None),
            Phase::Close { arm, since } => (GRAB_PHASE_CLOSE, Some(arm), Some(since)),
            Phase::Lift { arm } => (GRAB_PHASE_LIFT, Some(arm), None),
            Phase::Holding { arm } => (GRAB_PHASE_HOLDING, Some(arm), None),
            Phase::Unreachable => (GRAB_PHASE_UNREACHABLE, None, None),
            Phase::Blocked { arm } => (GRAB_PHASE_BLOCKED, Some(arm), None),
        };
        GrabPhase {
            kind,
            arm: arm_code(arm),
            since_us: time_code(since),
        }
    }
}

/// The phase's name as `grab demo` prints it ("gaze", "search", "approach", "close", "lift",
/// "holding", "unreachable", "blocked"; "unknown" for another number): a static NUL-terminated
/// string, never NULL.
#[no_mangle]
pub extern "C" fn grab_phase_name(kind: u32) -> *const c_char {
    let s: &[u8] = match kind {
        GRAB_PHASE_GAZE => b"gaze\0",
        GRAB_PHASE_SEARCH => b"search\0",
        GRAB_PHASE_APPROACH => b"approach\0",
        GRAB_PHASE_CLOSE => b"close\0",
        GRAB_PHASE_LIFT => b"lift\0",
        GRAB_PHASE_HOLDING => b"holding\0",
        GRAB_PHASE_UNREACHABLE => b"unreachable\0",
        GRAB_PHASE_BLOCKED => b"blocked\0",
        _ => b"unknown\0",
    };
    s.as_ptr().cast()
}

/// The cameras: both intrinsics (same size) and where they sit in the head.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabCameraSetup {
    /// The left camera.
    pub left: GrabIntrinsics,
    /// The right camera.
    pub right: GrabIntrinsics,
    /// The eye mount (`grab_eye_mount_default` until calibrated).
    pub mount: GrabEyeMount,
}

/// Settings of the controller; `grab_controller_config_default` fills in the defaults (those of
/// the Rust API and `grab demo`: the mug, the head pitched down 0.5 rad, 4 mm / 3° re-plan
/// thresholds, a 5 cm lift at 5 cm/s). Out-of-range values make init fail with
/// `GRAB_E_BAD_ARGUMENT`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabControllerConfig {
    /// HeadYaw and HeadPitch while grasping, rad (within the head's limits).
    pub gaze: [f32; 2],
    /// How close the measured head must be to the gaze before images are used, rad (0..0.5].
    pub gaze_tolerance: f32,
    /// Head speed as a fraction of its speed limits (0..1].
    pub head_speed_fraction: f32,
    /// Stiffness of every joint (0..1).
    pub stiffness: f32,
    /// The object's body as an upright cylinder in its model frame: height, m (0..1).
    pub object_height: f32,
    /// Its radius, m (0..1).
    pub object_radius: f32,
    /// The object stands on a support of its radius reaching this far below its bottom, m
    /// (0..2; 0: none).
    pub support_depth: f32,
    /// Plan anew when the object moved this far, m (0..1).
    pub replan_distance: f32,
    /// Or turned this much, rad (0..π).
    pub replan_angle: f32,
    /// The arm starts along its trajectory once the hand is at least this open (0..1).
    pub hand_open_to_move: f32,
    /// The hand counts as closed below this opening (0..1).
    pub hand_closed_below: f32,
    /// Give up waiting for the hand to close after this long, µs (then lift anyway).
    pub close_timeout_us: u64,
    /// How far the held object is lifted, m (0..0.2).
    pub lift: f32,
    /// Lift speed, m/s (0..1], not 0.
    pub lift_speed: f32,
    /// Frames without a path before the phase says blocked.
    pub blocked_frames: u32,
    /// Frames an object stays unreachable before the detector searches again.
    pub search_again_after: u32,
}

impl GrabControllerConfig {
    fn from_core(c: &GraspConfig) -> Self {
        GrabControllerConfig {
            gaze: c.gaze,
            gaze_tolerance: c.gaze_tolerance,
            head_speed_fraction: c.head_speed_fraction,
            stiffness: c.stiffness,
            object_height: c.object_body.0,
            object_radius: c.object_body.1,
            support_depth: c.support_depth,
            replan_distance: c.replan_distance,
            replan_angle: c.replan_angle,
            hand_open_to_move: c.hand_open_to_move,
            hand_closed_below: c.hand_closed_below,
            close_timeout_us: c.close_timeout_us,
            lift: c.lift,
            lift_speed: c.lift_speed,
            blocked_frames: c.blocked_frames,
            search_again_after: c.search_again_after,
        }
    }

    /// Onto `c`, every value checked.
    fn apply(&self, c: &mut GraspConfig) -> Result<(), GrabStatus> {
        for (k, j) in [Joint::HeadYaw, Joint::HeadPitch].into_iter().enumerate() {
            let (lo, hi) = j.limits();
            if !(lo..=hi).contains(&self.gaze[k]) {
                return Err(GRAB_E_BAD_ARGUMENT);
            }
        }
        let positive = |x: f32, max: f32| {
            if x > 0.0 && x <= max {
                Ok(x)
            } else {
                Err(GRAB_E_BAD_ARGUMENT)
            }
        };
        c.gaze = self.gaze;
        c.gaze_tolerance = positive(self.gaze_tolerance, 0.5)?;
        c.head_speed_fraction = positive(self.head_speed_fraction, 1.0)?;
        c.stiffness = length(self.stiffness, 1.0)?;
        c.object_body = (
            length(self.object_height, 1.0)?,
            length(self.object_radius, 1.0)?,
        );
        c.support_depth = length(self.support_depth, 2.0)?;
        c.replan_distance = length(self.replan_distance, 1.0)?;
        c.replan_angle = length(self.replan_angle, core::f32::consts::PI)?;
        c.hand_open_to_move = length(self.hand_open_to_move, 1.0)?;
        c.hand_closed_below = length(self.hand_closed_below, 1.0)?;
        c.close_timeout_us = self.close_timeout_us;
        c.lift = length(self.lift, 0.2)?;
        c.lift_speed = positive(self.lift_speed, 1.0)?;
        c.blocked_frames = self.blocked_frames;
        c.search_again_after = self.search_again_after;
        Ok(())
    }
}

/// Everything the controller is built from.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct GrabControllerSetup {
    /// The object's model blob (`grab model build`): **borrowed** for the controller's whole life.
    pub model: GrabBlob,
    /// The left arm's reachability map (`cli/assets/reach/left_20mm.reach`): **borrowed** for
    /// the controller's whole life; `data` NULL: the left arm is never used.
    pub left_map: GrabBlob,
    /// The right arm's map, likewise.
    pub right_map: GrabBlob,
    /// The cameras (their width × height is the size the storage was asked for).
    pub cameras: GrabCameraSetup,
    /// The object's grasp rules, model frame, `rule_count` of them (at most `GRAB_MAX_RULES`;
    /// copied during init); NULL with 0: the mug's.
    pub rules: *const GrabGraspRule,
    /// Entries of `rules`.
    pub rule_count: usize,
    /// More obstacles for the hand, standing torso frame (at most `GRAB_MAX_OBSTACLES`; copied
    /// during init); NULL with 0: none. The object, its support and the legs are always obstacles.
    pub obstacles: *const GrabCylinder,
    /// Entries of `obstacles`.
    pub obstacle_count: usize,
    /// Settings (read during init); NULL: `grab_controller_config_default`.
    pub config: *const GrabControllerConfig,
}

/// What the controller knows about the object.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabObjectEstimate {
    /// Model frame in the standing torso frame.
    pub in_torso: GrabPose,
    /// Model frame in the left camera at capture time.
    pub in_left: GrabPose,
    /// The detector's response.
    pub response: f32,
    /// Capture time of the pair it came from, µs.
    pub time_us: u64,
}

/// Counters over the controller's life.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GrabControllerStats {
    /// Stereo pairs processed.
    pub frames: u32,
    /// Pairs whose CNS or head kinematics failed.
    pub bad_frames: u32,
    /// Frames with an object pose.
    pub detections: u32,
    /// Times tracking lost the object.
    pub losses: u32,
    /// Times the object stayed unreachable and the detector searched again.
    pub searches_again: u32,
    /// Plans made (per arm tried).
    pub replans: u32,
    /// Plans that failed.
    pub replan_failures: u32,
    /// Follower steps refused because the open hand would touch an obstacle.
    pub refused_steps: u32,
    /// Pixels whose CNS the last frame computed (both cameras, all levels).
    pub cns_pixels: u32,
    /// For the last unreachable object: an arm (`GRAB_ARM_*`, `GRAB_ARM_NONE` if none) and a
    /// shoulder position (`reachable_from_shoulder`) from which it has a reachable grasp.
    pub reachable_from_arm: i32,
    /// See `reachable_from_arm` (`GRAB_SHOULDER_*`, valid with an arm).
    pub reachable_from_shoulder: u32,
    /// When the object was first detected, µs (`GRAB_NO_TIME`: not yet).
    pub first_detection_us: u64,
    /// When the hand began to close, µs (`GRAB_NO_TIME`: not yet).
    pub close_started_us: u64,
    /// When the lift was done, µs (`GRAB_NO_TIME`: not yet).
    pub lifted_us: u64,
}

#[repr(C)]
struct ControllerArena {
    magic: u64,
    width: u32,
    height: u32,
    buffer_len: usize,
    model: Model<'static>,
    maps: [Option<ReachMap<'static, MAP_CELLS>>; 2],
    rules: [GraspRule; GRAB_MAX_RULES],
    rule_count: usize,
    obstacles: [Cylinder; GRAB_MAX_OBSTACLES],
    obstacle_count: usize,
    sessions: [MapPlanSession; 2],
    controller: GraspController<'static>,
    last_command: Option<JointCommand>,
}

impl Arena for ControllerArena {
    const MAGIC: u64 = u64::from_le_bytes(*b"GRABCTL1");
}

const BUFFER_OFFSET: usize = match util::round_up(core::mem::size_of::<ControllerArena>(), 64) {
    Some(n) => n,
    None => panic!("arena size"),
};
const ALIGN: usize = core::mem::align_of::<ControllerArena>();

fn needed(width: u32, height: u32) -> Result<(CnsLayout, usize), GrabStatus> {
    let layout = CnsLayout::new(width as usize, height as usize).map_err(|_| GRAB_E_BAD_IMAGE)?;
    let total = BUFFER_OFFSET
        .checked_add(layout.buffer_len())
        .filter(|n| *n <= isize::MAX as usize)
        .ok_or(GRAB_E_BAD_IMAGE)?;
    Ok((layout, total))
}

/// Bytes of storage a controller for `width × height` stereo pairs needs, to `*size`: the two
/// planning sessions, the CNS pyramid of both cameras, the detector and the state — one arena
/// (2.9 MB for 640×480). `GRAB_E_BAD_IMAGE` for images under 12×12.
///
/// # Safety
/// `size` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_controller_storage_size(
    width: u32,
    height: u32,
    size: *mut usize,
) -> GrabStatus {
    util::status((|| {
        let out = util::out(size)?;
        let (_, n) = needed(width, height)?;
        // SAFETY: checked non-null; writable by the contract.
        unsafe { out.write(n) };
        Ok(())
    })())
}

/// The alignment a controller's storage needs (a power of two).
#[no_mangle]
pub extern "C" fn grab_controller_storage_align() -> usize {
    ALIGN
}

/// The default settings.
///
/// # Safety
/// `config` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_controller_config_default(
    config: *mut GrabControllerConfig,
) -> GrabStatus {
    util::status((|| {
        let out = util::out(config)?;
        let k = grab_core::geometry::Intrinsics {
            width: 640,
            height: 480,
            fx: 1.0,
            fy: 1.0,
            cx: 0.0,
            cy: 0.0,
        };
        let c = GraspConfig::new(CameraSetup {
            left: k,
            right: k,
            mount: EyeMount::DEFAULT,
        });
        // SAFETY: checked non-null; writable by the contract.
        unsafe { out.write(GrabControllerConfig::from_core(&c)) };
        Ok(())
    })())
}

/// The eye mount assumed until the head is calibrated (NAO.md): eyes at (0.056, ±0.030, 0.045)
/// in the head frame, both looking along head x (baseline 60 mm).
///
/// # Safety
/// `mount` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_eye_mount_default(mount: *mut GrabEyeMount) -> GrabStatus {
    util::status((|| {
        let out = util::out(mount)?;
        // SAFETY: checked non-null; writable by the contract.
        unsafe { out.write(GrabEyeMount::from_core(&EyeMount::DEFAULT)) };
        Ok(())
    })())
}

/// Build a grasp controller in `storage` and write its handle to `*controller`. It starts in the
/// gaze phase; the first `grab_controller_step` fixes the posture the arms rest in.
///
/// * `storage`: `storage_len` bytes, at least `grab_controller_storage_size(width, height)` for
///   the cameras' size, aligned to `grab_controller_storage_align()`. Owned by the caller; the
///   controller lives in it until the caller frees or reuses it (there is nothing to release:
///   no heap, no threads, no files). It must not move (the controller points into itself).
/// * The blobs in `setup` (model, maps) are **borrowed, not copied**: the caller keeps those
///   bytes alive and unchanged for as long as the controller is used. Everything else in
///   `setup` (rules, obstacles, config) is copied during the call.
///
/// On an error nothing is written to `*controller` and the storage holds no controller.
/// Init builds each planning session (600 KB) on the stack before moving it into the storage:
/// it needs up to 2 MB of stack (`GRAB_STACK_BYTES` is safe). It zeroes the CNS buffer and
/// checks the model's CRC: about 25 ms on the development machine.
///
/// # Safety
/// `storage` writable for `storage_len` bytes; `setup` readable, its blobs readable for their
/// lengths for the controller's life, its arrays for their counts; `controller` writable.
#[no_mangle]
pub unsafe extern "C" fn grab_controller_init(
    storage: *mut c_void,
    storage_len: usize,
    setup: *const GrabControllerSetup,
    controller: *mut *mut GrabController,
) -> GrabStatus {
    // SAFETY: the caller's contract, passed on.
    util::status(unsafe { init(storage, storage_len, setup, controller) })
}

/// A map blob of the caller, if given.
///
/// # Safety
/// `b.data` NULL or readable for `b.len` bytes for the controller's life.
unsafe fn map_in(
    b: GrabBlob,
    arm: Arm,
) -> Result<Option<ReachMap<'static, MAP_CELLS>>, GrabStatus> {
    if b.data.is_null() {
        return Ok(None);
    }
    // SAFETY: the contract, passed on.
    let blob: &'static [u8] = unsafe { util::bytes(b.data, b.len)? };
    let map = ReachMap::<MAP_CELLS>::parse(blob).map_err(|_| GRAB_E_BAD_MAP)?;
    if map.arm() != arm {
        return Err(GRAB_E_ARM_MISMATCH);
    }
    Ok(Some(map))
}

unsafe fn init(
    storage: *mut c_void,
    storage_len: usize,
    setup: *const GrabControllerSetup,
    controller: *mut *mut GrabController,
) -> Result<(), GrabStatus> {
    let out = util::out(controller)?;
    // Everything is read and checked before the storage is touched.
    // SAFETY: the contract, passed on (also for the reads below).
    let s = unsafe { util::read_in(setup)? };
    let (left, right) = GrabIntrinsics::pair(s.cameras.left, s.cameras.right)?;
    let mount = s.cameras.mount.to_core()?;
    let mut config = GraspConfig::new(CameraSetup { left, right, mount });
    if !s.config.is_null() {
        // SAFETY: non-null, readable.
        unsafe { util::read_in(s.config)? }.apply(&mut config)?;
    }
    let (layout, total) = needed(left.width, left.height)?;
    let base = util::check_storage(storage, storage_len, total, ALIGN)?;
    // SAFETY: readable for the controller's life.
    let model_blob: &'static [u8] = unsafe { util::bytes(s.model.data, s.model.len)? };
    let model = Model::from_bytes(model_blob).map_err(|_| GRAB_E_BAD_MODEL)?;
    // SAFETY: as above.
    let maps = unsafe {
        [
            map_in(s.left_map, Arm::Left)?,
            map_in(s.right_map, Arm::Right)?,
        ]
    };
    if maps.iter().all(Option::is_none) {
        return Err(GRAB_E_NO_MAP);
    }
    // SAFETY: readable for their counts.
    let (rules, rule_count) = unsafe { rules_in(s.rules, s.rule_count)? };
    // SAFETY: as above.
    let (obstacles, obstacle_count) = unsafe { obstacles_in(s.obstacles, s.obstacle_count)? };

    let a = base.cast::<ControllerArena>();
    let buffer_len = layout.buffer_len();
    // SAFETY: `base` is aligned for the arena and has `total` = BUFFER_OFFSET + buffer_len
    // writable bytes (checked). Each field is written through its raw place before anything
    // refers to it. The controller then borrows the model, maps, rules, obstacles, sessions and
    // the CNS buffer inside this same storage for 'static: that is the storage's life, which the
    // caller guarantees (it must not move or be freed while the handle is used), and from here
    // on those fields are reached only through the controller (the arena is never borrowed as a
    // whole), so its `&mut` borrows stay unique.
    unsafe {
        addr_of_mut!((*a).magic).write(0);
        addr_of_mut!((*a).width).write(left.width);
        addr_of_mut!((*a).height).write(left.height);
        addr_of_mut!((*a).buffer_len).write(buffer_len);
        addr_of_mut!((*a).model).write(model);
        addr_of_mut!((*a).maps).write(maps);
        addr_of_mut!((*a).rules).write(rules);
        addr_of_mut!((*a).rule_count).write(rule_count);
        addr_of_mut!((*a).obstacles).write(obstacles);
        addr_of_mut!((*a).obstacle_count).write(obstacle_count);
        let sessions = addr_of_mut!((*a).sessions).cast::<MapPlanSession>();
        crate::planner::write_session(sessions, Arm::Left);
        crate::planner::write_session(sessions.add(1), Arm::Right);
        addr_of_mut!((*a).last_command).write(None);
        let buffer = base.add(BUFFER_OFFSET);
        buffer.write_bytes(0, buffer_len);

        let maps: &'static [Option<ReachMap<'static, MAP_CELLS>>; 2] = &*addr_of!((*a).maps);
        let rules: &'static [GraspRule; GRAB_MAX_RULES] = &*addr_of!((*a).rules);
        let extra: &'static [Cylinder; GRAB_MAX_OBSTACLES] = &*addr_of!((*a).obstacles);
        let resources = GraspResources {
            model: &*addr_of!((*a).model),
            rules: &rules[..rule_count],
            maps: [maps[0].as_ref(), maps[1].as_ref()],
            sessions: [&mut *sessions, &mut *sessions.add(1)],
            cns_buffer: core::slice::from_raw_parts_mut(buffer, buffer_len),
            extra_obstacles: &extra[..obstacle_count],
        };
        let c = GraspController::new(resources, config).map_err(setup_status)?;
        addr_of_mut!((*a).controller).write(c);
        addr_of_mut!((*a).magic).write(ControllerArena::MAGIC);
        out.write(a.cast());
    }
    Ok(())
}

/// One bus cycle (83 Hz): the newest joint state, the newest stereo pair if one arrived since
/// the last call, the time; writes the joint command for all 25 joints to `*command` and the
/// phase after the cycle to `*phase`.
///
/// * `now_us`: this cycle's time, µs, monotonic, on the same clock as the state and images.
/// * `joints`: the newest measured state (read during the call).
/// * `stereo`: NULL when no new pair arrived; otherwise both images (read during the call only:
///   the CNS images are computed from them inside the storage), of the cameras' size.
/// * `previous`: the command actually sent last cycle (after any limiting of your own); NULL:
///   the command this controller returned last (at the first cycle: hold the measured posture).
///   May point to the same struct as `command`: all inputs are read before anything is written.
/// * `phase`: may be NULL.
///
/// The command never asks a joint to move faster than its speed limit; pass it through
/// `grab_limit_command` as well before it reaches the robot (as the Rust frame loop does). On an
/// error nothing is written and the controller did not run: hold the robot this cycle.
/// Stack use: a few hundred KB per call (the detector's contour scorer, 130 KB, lives on the
/// stack). Compute: below 1 ms for most cycles, up to about 40 ms for a frame that plans (on
/// the development machine; `grab bench` for the stages).
///
/// # Safety
/// `controller` a live handle or NULL; `joints`, `stereo`, `previous` readable or NULL (the
/// images readable for their `len` bytes); `command` and `phase` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_controller_step(
    controller: *mut GrabController,
    now_us: u64,
    joints: *const GrabJointState,
    stereo: *const GrabStereoPair,
    previous: *const GrabJointCommand,
    command: *mut GrabJointCommand,
    phase: *mut GrabPhase,
) -> GrabStatus {
    util::status((|| {
        let cmd_out = util::out(command)?;
        let phase_out = util::out_opt(phase);
        // SAFETY: the contract, passed on (also for the reads below).
        let a = unsafe { util::arena::<ControllerArena, _>(controller)? };
        // SAFETY: as above.
        let state: JointState = unsafe { util::read_in(joints)? }.to_core();
        let previous = if previous.is_null() {
            // SAFETY: the arena is initialised (magic); this field is not borrowed elsewhere.
            unsafe { addr_of!((*a).last_command).read() }
                .unwrap_or_else(|| JointCommand::hold_measured(&state))
        } else {
            // SAFETY: non-null, readable.
            unsafe { util::read_in(previous)? }.to_core()
        };
        let pair = if stereo.is_null() {
            None
        } else {
            // SAFETY: non-null, readable, images readable for their lengths during the call.
            let p = unsafe { util::read_in(stereo)?.to_core()? };
            // SAFETY: initialised plain fields, not borrowed elsewhere.
            let size = unsafe { ((*a).width as usize, (*a).height as usize) };
            for img in [&p.left.image, &p.right.image] {
                if (img.width(), img.height()) != size {
                    return Err(GRAB_E_IMAGE_SIZE);
                }
            }
            Some(p)
        };
        // SAFETY: the controller field, reached only here and in the read-only getters below,
        // never while another borrow of it lives (one thread per handle).
        let ctl = unsafe { &mut *addr_of_mut!((*a).controller) };
        let cmd = ctl.step(&FrameInput {
            now: Instant::from_micros(now_us),
            joints: &state,
            stereo: pair,
            previous: &previous,
        });
        let p = GrabPhase::from_core(ctl.phase());
        // SAFETY: the field is initialised and not borrowed; the outputs are writable (checked
        // non-null) and every input was read above.
        unsafe {
            addr_of_mut!((*a).last_command).write(Some(cmd));
            cmd_out.write(GrabJointCommand::from_core(&cmd));
            if let Some(o) = phase_out {
                o.write(p);
            }
        }
        Ok(())
    })())
}

/// # Safety
/// `c` NULL or a live controller handle.
unsafe fn controller_ref<'a>(
    c: *mut GrabController,
) -> Result<&'a GraspController<'static>, GrabStatus> {
    // SAFETY: the contract; a shared borrow of the controller field only, for this call.
    unsafe {
        let a = util::arena::<ControllerArena, _>(c)?;
        Ok(&*addr_of!((*a).controller))
    }
}

/// The phase now, to `*phase`.
///
/// # Safety
/// `controller` a live handle or NULL; `phase` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_controller_phase(
    controller: *mut GrabController,
    phase: *mut GrabPhase,
) -> GrabStatus {
    util::status((|| {
        let out = util::out(phase)?;
        // SAFETY: the contract, passed on.
        let c = unsafe { controller_ref(controller)? };
        // SAFETY: checked non-null, writable.
        unsafe { out.write(GrabPhase::from_core(c.phase())) };
        Ok(())
    })())
}

/// The last object estimate, to `*estimate`; `GRAB_E_NONE` (and nothing written) while the
/// controller has none.
///
/// # Safety
/// `controller` a live handle or NULL; `estimate` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_controller_object(
    controller: *mut GrabController,
    estimate: *mut GrabObjectEstimate,
) -> GrabStatus {
    util::status((|| {
        let out = util::out(estimate)?;
        // SAFETY: the contract, passed on.
        let c = unsafe { controller_ref(controller)? };
        let o = c.object().ok_or(GRAB_E_NONE)?;
        let e = GrabObjectEstimate {
            in_torso: GrabPose::from_core(&o.in_torso),
            in_left: GrabPose::from_core(&o.in_left),
            response: o.response,
            time_us: o.time.as_micros(),
        };
        // SAFETY: checked non-null, writable.
        unsafe { out.write(e) };
        Ok(())
    })())
}

/// The counters, to `*stats`.
///
/// # Safety
/// `controller` a live handle or NULL; `stats` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_controller_stats(
    controller: *mut GrabController,
    stats: *mut GrabControllerStats,
) -> GrabStatus {
    util::status((|| {
        let out = util::out(stats)?;
        // SAFETY: the contract, passed on.
        let c = unsafe { controller_ref(controller)? };
        let s = c.stats();
        let (arm, shoulder) = match s.reachable_from {
            Some((arm, sh)) => (arm_code(Some(arm)), shoulder_code(sh)),
            None => (GRAB_ARM_NONE, GRAB_SHOULDER_STAND),
        };
        let v = GrabControllerStats {
            frames: s.frames,
            bad_frames: s.bad_frames,
            detections: s.detections,
            losses: s.losses,
            searches_again: s.searches_again,
            replans: s.replans,
            replan_failures: s.replan_failures,
            refused_steps: s.refused_steps,
            cns_pixels: s.cns_pixels,
            reachable_from_arm: arm,
            reachable_from_shoulder: shoulder,
            first_detection_us: time_code(s.first_detection),
            close_started_us: time_code(s.close_started),
            lifted_us: time_code(s.lifted),
        };
        // SAFETY: checked non-null, writable.
        unsafe { out.write(v) };
        Ok(())
    })())
}

/// The frame loop's guard, for callers that run their own loop: limit `*command` in place to the
/// joints' position limits and to their speed limits over `dt_s` seconds since `*previous` (the
/// command sent before); a non-finite target keeps the previous one. Writes how many joints
/// were clamped to `*clamped` (may be NULL).
///
/// # Safety
/// `previous` readable or NULL; `command` readable and writable or NULL; `clamped` writable or
/// NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_limit_command(
    previous: *const GrabJointCommand,
    command: *mut GrabJointCommand,
    dt_s: f32,
    clamped: *mut u32,
) -> GrabStatus {
    util::status((|| {
        let cmd_out = util::out(command)?;
        let n_out = util::out_opt(clamped);
        // SAFETY: the contract, passed on.
        let prev = unsafe { util::read_in(previous)? }.to_core();
        // SAFETY: as above.
        let mut cmd = unsafe { util::read_in(command.cast_const())? }.to_core();
        let r = limit_command(&prev, &mut cmd, dt_s);
        // SAFETY: checked non-null, writable.
        unsafe {
            cmd_out.write(GrabJointCommand::from_core(&cmd));
            if let Some(o) = n_out {
                o.write(r.position_clamped + r.speed_clamped);
            }
        }
        Ok(())
    })())
}
