//! Forward and inverse kinematics of the NAO's arms and hands.
//!
//! The left arm's chain (NAO.md, the NAO's URDF), from the torso frame: translate to the shoulder,
//! ShoulderPitch about y, ShoulderRoll about z, translate by the upper arm (105 mm forward, 15 mm
//! elbow offset), ElbowYaw about x, ElbowRoll about z — this is the *forearm frame*, whose x axis
//! is the lower-arm direction — then 55.95 mm along it to the wrist and WristYaw about x: the
//! *hand frame* (`ArmPose::hand`, origin at the wrist). The fingers hang off the hand frame.
//!
//! Two points of the hand matter, and they are kept apart:
//!
//! * The **palm** is the URDF's gripper point (`l_gripper`/`r_gripper`), [`PALM_IN_HAND`] =
//!   (57.75, 0, −12.31) mm in the hand frame. It lies 12.31 mm *off* the lower-arm axis, so
//!   WristYaw moves it on a circle of that radius: it depends on all five joints. This is the
//!   point that touches the cup, that grasp rules place and that `grab fk`/`grab ik` speak of.
//! * The **reference** point is the reachability map's point: on the lower-arm axis,
//!   [`HAND_OFFSET_X`] past the wrist ([`REFERENCE_IN_FOREARM`] in the forearm frame). WristYaw
//!   turns the hand about that axis, so the reference point and the lower-arm direction are
//!   functions of the four position joints only — the paper's four-joint map. Given the hand's z
//!   axis (a unit vector across the lower arm, which WristYaw chooses), the two points are one
//!   fixed offset apart: `palm = reference + HAND_OFFSET_Z · hand_z` ([`palm_from_reference`]),
//!   whatever the arm's configuration. That is why the map stores this point and not the palm:
//!   the palm of a (cell, direction) pair is not fixed until the hand's roll is chosen, the
//!   reference point is.
//!
//! The right arm is the mirror image (y → −y): its joints `(sp, sr, ey, er, wy)` give the mirror of
//! the left arm at `(sp, −sr, −ey, −er, −wy)`, and its roll limits are the mirrored left ones. The
//! right hand's fingers have the same numbers as the left's in its own hand frame (URDF).
//!
//! Inverse kinematics:
//! * [`inverse_reference`] (the planner's, at the motion rate): a reference point and a lower-arm
//!   direction are five numbers, the four position joints only four, so the pair is in general
//!   only approximately reachable (the paper: for a fixed hand position only one degree of freedom
//!   is left for the lower arm). It puts the reference point exactly where asked (analytically,
//!   for each ElbowYaw) and chooses ElbowYaw by a one-dimensional search so that the lower arm
//!   points as close as possible to the wanted direction; WristYaw then turns the hand toward a
//!   wanted "up".
//! * [`inverse`] (the palm's): with no wanted hand roll, a palm point and a lower-arm direction
//!   are five equations in five joints, solved in closed form (the elbow lies on a sphere about the
//!   shoulder and on a circle about the palm); with a wanted hand "up", the reference point that
//!   puts the palm there is found by a few corrections of [`inverse_reference`].
//!
//! Every solution is checked by forward kinematics before it is returned.

use glam::{Mat3, Vec3};

use super::{KinematicsError, LIMIT_TOLERANCE};
use crate::geometry::{Pose, Segment};
use crate::joints::Arm;

/// The left shoulder joint in the torso frame (the right one mirrors y).
pub const LEFT_SHOULDER_IN_TORSO: Vec3 = Vec3::new(0.0, 0.098, 0.100);
/// Shoulder to elbow along the upper arm, metres.
pub const UPPER_ARM_LENGTH: f32 = 0.105;
/// Sideways elbow offset of the left arm (mirrored for the right), metres.
pub const ELBOW_OFFSET_Y: f32 = 0.015;
/// Elbow to wrist along the lower arm, metres.
pub const LOWER_ARM_LENGTH: f32 = 0.05595;
/// Wrist to palm along the hand, metres.
pub const HAND_OFFSET_X: f32 = 0.05775;
/// Palm offset along the hand frame's z axis (below the lower-arm axis when the hand's z is up),
/// metres.
pub const HAND_OFFSET_Z: f32 = -0.01231;
/// The palm point (URDF gripper) in the hand frame (after WristYaw, origin at the wrist).
pub const PALM_IN_HAND: Vec3 = Vec3::new(HAND_OFFSET_X, 0.0, HAND_OFFSET_Z);
/// The reachability map's reference point in the (left) forearm frame, whose origin is the elbow:
/// on the lower-arm axis, [`HAND_OFFSET_X`] past the wrist.
pub const REFERENCE_IN_FOREARM: Vec3 = Vec3::new(LOWER_ARM_LENGTH + HAND_OFFSET_X, 0.0, 0.0);
/// The elbow in the (left) upper-arm frame, whose origin is the shoulder.
pub const ELBOW_IN_UPPER_ARM: Vec3 = Vec3::new(UPPER_ARM_LENGTH, ELBOW_OFFSET_Y, 0.0);

/// The largest possible distance from the shoulder to the palm, metres (triangle inequality over
/// the two rigid links): every palm point lies within this ball around the shoulder.
pub const MAX_PALM_DISTANCE: f32 = 0.106_066_02 + 0.114_362_9;
/// The largest possible distance from the shoulder to the reference point, metres.
pub const MAX_REFERENCE_DISTANCE: f32 = 0.106_066_02 + 0.1137;

/// [`IkRequest::max_dir_error`] unless set: 10°, about the spacing of the map's 512 directions.
pub const DEFAULT_MAX_DIR_ERROR: f32 = 0.174_532_92;
/// [`ReferenceIkRequest::max_reference_error`] unless set: 0.5 mm.
pub const DEFAULT_MAX_REFERENCE_ERROR: f32 = 5e-4;
/// [`IkRequest::max_palm_error`] unless set: 0.1 mm.
pub const DEFAULT_MAX_PALM_ERROR: f32 = 1e-4;

/// The shoulder joint of an arm in the torso frame: the origin of its reachability map.
pub const fn shoulder_in_torso(arm: Arm) -> Vec3 {
    Vec3::new(
        LEFT_SHOULDER_IN_TORSO.x,
        arm.sign() * LEFT_SHOULDER_IN_TORSO.y,
        LEFT_SHOULDER_IN_TORSO.z,
    )
}

/// Position limits `(min, max)` of the five joints of an arm.
pub fn arm_limits(arm: Arm) -> [(f32, f32); 5] {
    let j = arm.joints();
    [
        j[0].limits(),
        j[1].limits(),
        j[2].limits(),
        j[3].limits(),
        j[4].limits(),
    ]
}

/// Where an arm is, in the torso frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmPose {
    /// The elbow joint (origin of the forearm frame).
    pub elbow: Vec3,
    /// The wrist joint (on the lower-arm axis, 55.95 mm past the elbow).
    pub wrist: Vec3,
    /// The reachability map's reference point: on the lower-arm axis, 57.75 mm past the wrist
    /// (independent of WristYaw).
    pub reference: Vec3,
    /// The palm point: the URDF's gripper point, [`PALM_IN_HAND`] in the hand frame (depends on
    /// all five joints).
    pub palm: Vec3,
    /// Unit x axis of the forearm frame.
    pub lower_arm_dir: Vec3,
    /// `torso_from_hand`: the hand frame after WristYaw, with its origin at the wrist (finger
    /// positions in NAO.md are given in this frame).
    pub hand: Pose,
}

#[inline]
fn mirror(v: Vec3) -> Vec3 {
    Vec3::new(v.x, -v.y, v.z)
}

#[inline]
fn mirror_rotation(r: Mat3) -> Mat3 {
    // M·R·M with M = diag(1, −1, 1).
    Mat3::from_cols(mirror(r.x_axis), -mirror(r.y_axis), mirror(r.z_axis))
}

/// The left-arm joints that mirror an arm's joints (identity for the left arm).
#[inline]
fn to_left(arm: Arm, q: &[f32; 5]) -> [f32; 5] {
    match arm {
        Arm::Left => *q,
        Arm::Right => [q[0], -q[1], -q[2], -q[3], -q[4]],
    }
}

fn check_joints(arm: Arm, q: &[f32; 5]) -> Result<(), KinematicsError> {
    if q.iter().any(|x| !x.is_finite()) {
        return Err(KinematicsError::NonFinite);
    }
    for (index, (&x, (lo, hi))) in q.iter().zip(arm_limits(arm)).enumerate() {
        if x < lo - LIMIT_TOLERANCE || x > hi + LIMIT_TOLERANCE {
            return Err(KinematicsError::OutOfLimits { index });
        }
    }
    Ok(())
}

/// Forward kinematics of an arm: joints `[ShoulderPitch, ShoulderRoll, ElbowYaw, ElbowRoll,
/// WristYaw]` (radians) to elbow, wrist, reference point, palm, lower-arm direction and hand frame
/// in the torso frame.
///
/// Rejects non-finite angles and angles outside the joint limits.
///
/// ```
/// use grab_core::joints::Arm;
/// use grab_core::kinematics::forward;
/// use glam::Vec3;
/// // Zero is outside ElbowRoll's limits; use the nearest limit, −0.0349 rad (left) / +0.0349 (right).
/// let left = forward(Arm::Left, &[0.0, 0.0, 0.0, -0.0349066, 0.0]).unwrap();
/// assert!((left.elbow - Vec3::new(0.105, 0.113, 0.100)).length() < 1e-6);
/// let right = forward(Arm::Right, &[0.0, 0.0, 0.0, 0.0349066, 0.0]).unwrap();
/// assert!((right.palm.y + left.palm.y).abs() < 1e-6);
/// // WristYaw moves the palm (12.31 mm off the lower-arm axis), not the map's reference point.
/// let turned = forward(Arm::Left, &[0.0, 0.0, 0.0, -0.0349066, 1.0]).unwrap();
/// assert!((turned.palm - left.palm).length() > 0.01);
/// assert!((turned.reference - left.reference).length() < 1e-6);
/// assert!(forward(Arm::Left, &[f32::NAN; 5]).is_err());
/// ```
pub fn forward(arm: Arm, joints: &[f32; 5]) -> Result<ArmPose, KinematicsError> {
    check_joints(arm, joints)?;
    Ok(forward_unchecked(arm, joints))
}

/// [`forward`] without the finiteness and limit checks (the chain is defined for any angles).
pub fn forward_unchecked(arm: Arm, joints: &[f32; 5]) -> ArmPose {
    let q = to_left(arm, joints);
    let upper = Mat3::from_rotation_y(q[0]) * Mat3::from_rotation_z(q[1]);
    let forearm = upper * Mat3::from_rotation_x(q[2]) * Mat3::from_rotation_z(q[3]);
    let elbow = LEFT_SHOULDER_IN_TORSO + upper * ELBOW_IN_UPPER_ARM;
    let wrist = elbow + forearm.x_axis * LOWER_ARM_LENGTH;
    let reference = elbow + forearm.x_axis * REFERENCE_IN_FOREARM.x;
    let hand = forearm * Mat3::from_rotation_x(q[4]);
    let palm = wrist + hand * PALM_IN_HAND;
    let pose = ArmPose {
        elbow,
        wrist,
        reference,
        palm,
        lower_arm_dir: forearm.x_axis,
        hand: Pose::new(hand, wrist),
    };
    match arm {
        Arm::Left => pose,
        Arm::Right => ArmPose {
            elbow: mirror(pose.elbow),
            wrist: mirror(pose.wrist),
            reference: mirror(pose.reference),
            palm: mirror(pose.palm),
            lower_arm_dir: mirror(pose.lower_arm_dir),
            hand: Pose::new(
                mirror_rotation(pose.hand.rotation),
                mirror(pose.hand.translation),
            ),
        },
    }
}

/// The hand frame's axes `(x, y, z)` for a lower-arm direction `dir` and a wanted hand "up": x
/// along the lower arm, z the component of `up` across it (as close to `up` as WristYaw can turn
/// the hand about the lower arm), normalised. A degenerate `up` (along `dir`) falls back to the
/// torso's z (or y when the arm points up or down). The planner's hand model and the palm ↔
/// reference conversions use these axes.
pub fn hand_axes(dir: Vec3, up: Vec3) -> (Vec3, Vec3, Vec3) {
    let x = dir.normalize_or(Vec3::X);
    let mut z = up - x * up.dot(x);
    if z.length_squared() < 1e-8 {
        let alt = if x.z.abs() < 0.9 { Vec3::Z } else { Vec3::Y };
        z = alt - x * alt.dot(x);
    }
    let z = z.normalize();
    (x, z.cross(x), z)
}

/// The palm of a hand whose reference point is `reference` and whose hand-frame z axis is
/// `hand_z` (unit, across the lower arm; [`hand_axes`]): exact for every arm configuration.
#[inline]
pub fn palm_from_reference(reference: Vec3, hand_z: Vec3) -> Vec3 {
    reference + hand_z * HAND_OFFSET_Z
}

/// The reference point of a hand whose palm is `palm` and whose hand-frame z axis is `hand_z`
/// (the inverse of [`palm_from_reference`]).
#[inline]
pub fn reference_from_palm(palm: Vec3, hand_z: Vec3) -> Vec3 {
    palm - hand_z * HAND_OFFSET_Z
}

/// Each finger joint's angle per unit of hand opening (URDF: the finger joints mimic LHand/RHand
/// with this multiplier; 1 = open, 0 = closed).
pub const FINGER_MIMIC: f32 = 0.999_899;
/// Length of a finger phalanx (joint to joint, and the last one to its tip), metres.
pub const FINGER_PHALANX: f32 = 0.014_36;
/// Length of a thumb phalanx, metres.
pub const THUMB_PHALANX: f32 = 0.012_36;
/// How many phalanges [`fingers`] gives: three per finger, two for the thumb.
pub const PHALANX_COUNT: usize = 8;

/// One finger of the URDF: its first joint's origin (xyz, rpy) in the hand frame, the origin of
/// each further joint in the previous phalanx, and the number and length of its phalanges.
struct FingerChain {
    origin: Vec3,
    rpy: [f32; 3],
    next: Vec3,
    phalanges: usize,
    length: f32,
}

/// The URDF's fingers: Finger1 (y > 0), Finger2 (y < 0), Thumb (NAO.md's finger table).
// −1.5708 is the URDF's own rounding of −π/2; kept as published.
#[allow(clippy::approx_constant)]
const FINGER_CHAINS: [FingerChain; 3] = [
    FingerChain {
        origin: Vec3::new(0.069_07, 0.011_57, -0.003_04),
        rpy: [1.8862, 0.976_662, 0.264_067],
        next: Vec3::new(FINGER_PHALANX, 0.0, 0.0),
        phalanges: 3,
        length: FINGER_PHALANX,
    },
    FingerChain {
        origin: Vec3::new(0.069_07, -0.011_57, -0.003_04),
        rpy: [1.255_39, 0.976_662, -0.264_067],
        next: Vec3::new(FINGER_PHALANX, 0.0, 0.0),
        phalanges: 3,
        length: FINGER_PHALANX,
    },
    FingerChain {
        origin: Vec3::new(0.048_95, 0.0, -0.026_38),
        rpy: [-1.5708, 0.047_298_4, 0.0],
        next: Vec3::new(THUMB_PHALANX, -0.0015, 0.0),
        phalanges: 2,
        length: THUMB_PHALANX,
    },
];

/// URDF rpy (fixed-axis roll, pitch, yaw): `Rz(yaw)·Ry(pitch)·Rx(roll)`.
fn rpy(r: [f32; 3]) -> Mat3 {
    Mat3::from_rotation_z(r[2]) * Mat3::from_rotation_y(r[1]) * Mat3::from_rotation_x(r[0])
}

/// The phalanges of a hand in its own hand frame for a hand opening (0 = closed … 1 = open;
/// clamped): each from its joint to the next joint (the last to its tip), in the order Finger11,
/// Finger12, Finger13, Finger21, Finger22, Finger23, Thumb1, Thumb2. Both hands have the same
/// numbers. Open (1), each finger's phalanges are collinear along the hand's x axis; closed, each
/// joint bends by about −1 rad.
///
/// ```
/// use grab_core::kinematics::arm::fingers_in_hand;
/// let open = fingers_in_hand(1.0);
/// // The first finger's tip, straight ahead of its base at x = 69.07 mm.
/// assert!((open[2].b.x - (0.06907 + 3.0 * 0.01436)).abs() < 1e-6);
/// let closed = fingers_in_hand(0.0);
/// assert!(closed[2].b.z < -0.02, "closed fingers curl down under the palm");
/// ```
pub fn fingers_in_hand(opening: f32) -> [Segment; PHALANX_COUNT] {
    let opening = if opening.is_nan() {
        opening
    } else {
        opening.clamp(0.0, 1.0)
    };
    let bend = Mat3::from_rotation_z(opening * FINGER_MIMIC);
    let fixed = Mat3::from_rotation_z(-FINGER_MIMIC);
    let mut out = [Segment {
        a: Vec3::ZERO,
        b: Vec3::ZERO,
    }; PHALANX_COUNT];
    let mut k = 0;
    for chain in &FINGER_CHAINS {
        let mut r = rpy(chain.rpy) * bend;
        let mut at = chain.origin;
        for i in 0..chain.phalanges {
            let step = if i + 1 < chain.phalanges {
                chain.next
            } else {
                Vec3::new(chain.length, 0.0, 0.0)
            };
            let end = at + r * step;
            out[k] = Segment { a: at, b: end };
            k += 1;
            at = end;
            r = r * fixed * bend;
        }
    }
    out
}

/// The phalanges of an arm's hand in the torso frame ([`fingers_in_hand`] placed by the hand
/// frame of [`forward_unchecked`]).
pub fn fingers(arm: Arm, joints: &[f32; 5], opening: f32) -> [Segment; PHALANX_COUNT] {
    let hand = forward_unchecked(arm, joints).hand;
    fingers_in_hand(opening).map(|s| Segment {
        a: hand.transform_point(s.a),
        b: hand.transform_point(s.b),
    })
}

/// What [`inverse_reference`] is asked for (torso frame): the planner's request, in the
/// reachability map's terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceIkRequest {
    /// Wanted reference point ([`ArmPose::reference`]).
    pub reference: Vec3,
    /// Wanted lower-arm direction (any length but zero).
    pub lower_arm_dir: Vec3,
    /// Wanted "up" of the hand: the hand frame's z axis (straight up when the arm points forward
    /// with all angles zero). WristYaw turns the hand so that its z axis comes as close to this as
    /// the limits allow. `None`: WristYaw = 0.
    pub hand_up: Option<Vec3>,
    /// WristYaw toward `hand_up` is taken modulo 2π nearest to this before it is clamped to the
    /// limits (see [`wrist_yaw_toward`]); 0 unless set.
    pub wrist_near: f32,
    /// Solutions whose lower arm is further than this from the wanted direction are dropped, rad.
    pub max_dir_error: f32,
    /// Solutions whose reference point (by forward kinematics) is further than this from the
    /// wanted one are dropped, metres.
    pub max_reference_error: f32,
}

impl ReferenceIkRequest {
    /// A request with no wanted hand orientation and the default tolerances.
    pub const fn new(reference: Vec3, lower_arm_dir: Vec3) -> Self {
        ReferenceIkRequest {
            reference,
            lower_arm_dir,
            hand_up: None,
            wrist_near: 0.0,
            max_dir_error: DEFAULT_MAX_DIR_ERROR,
            max_reference_error: DEFAULT_MAX_REFERENCE_ERROR,
        }
    }
}

/// What [`inverse`] is asked for (torso frame): the palm, as `grab ik` and grasp rules speak of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkRequest {
    /// Wanted palm point ([`ArmPose::palm`], the URDF gripper).
    pub palm: Vec3,
    /// Wanted lower-arm direction (any length but zero).
    pub lower_arm_dir: Vec3,
    /// Wanted "up" of the hand (its frame's z axis), as in [`ReferenceIkRequest::hand_up`]. `None`:
    /// the hand's roll is free, and the five joints are solved for palm and direction exactly.
    /// A wanted roll is a preference: when no solution with it puts the palm on the point, the
    /// roll is left free.
    pub hand_up: Option<Vec3>,
    /// As [`ReferenceIkRequest::wrist_near`] (used with `hand_up`).
    pub wrist_near: f32,
    /// Solutions whose lower arm is further than this from the wanted direction are dropped, rad.
    pub max_dir_error: f32,
    /// Solutions whose palm (by forward kinematics) is further than this from the wanted one are
    /// dropped, metres.
    pub max_palm_error: f32,
}

impl IkRequest {
    /// A request with no wanted hand orientation and the default tolerances.
    pub const fn new(palm: Vec3, lower_arm_dir: Vec3) -> Self {
        IkRequest {
            palm,
            lower_arm_dir,
            hand_up: None,
            wrist_near: 0.0,
            max_dir_error: DEFAULT_MAX_DIR_ERROR,
            max_palm_error: DEFAULT_MAX_PALM_ERROR,
        }
    }
}

/// One inverse-kinematics solution, checked by forward kinematics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkSolution {
    /// `[ShoulderPitch, ShoulderRoll, ElbowYaw, ElbowRoll, WristYaw]`, within the limits.
    pub joints: [f32; 5],
    /// Distance of the forward-kinematics point from the wanted one, metres: the palm for
    /// [`inverse`], the reference point for [`inverse_reference`].
    pub position_error: f32,
    /// Angle between the forward-kinematics lower-arm direction and the wanted one, rad.
    pub dir_error: f32,
}

/// Up to two solutions of [`inverse`] or [`inverse_reference`], best direction first.
pub type IkSolutions = heapless::Vec<IkSolution, 2>;

/// Samples of ElbowYaw over its range before refinement.
const EY_SAMPLES: usize = 256;
/// Sampled local minima refined per branch. Samples next to an invalid stretch count as minima
/// when the cost rises away from it, so a branch cut into pieces by limits has several.
const TOP_MINIMA: usize = 3;
/// Golden-section iterations per refined minimum (shrinks a 2-sample bracket to ~1e-7 rad).
const REFINE_ITERATIONS: usize = 48;

const A: f32 = UPPER_ARM_LENGTH;
const B: f32 = ELBOW_OFFSET_Y;
const L: f32 = REFERENCE_IN_FOREARM.x;
// The reference point's offset from the lower-arm axis (zero: it lies on the axis). The equations
// below keep it, as they were written for a point off the axis.
const H: f32 = REFERENCE_IN_FOREARM.z;

#[inline]
fn wrap(a: f32) -> f32 {
    let tau = core::f32::consts::TAU;
    let mut a = a;
    if a > core::f32::consts::PI {
        a -= tau;
    } else if a < -core::f32::consts::PI {
        a += tau;
    }
    a
}

#[inline]
fn within(x: f32, (lo, hi): (f32, f32)) -> bool {
    x >= lo - LIMIT_TOLERANCE && x <= hi + LIMIT_TOLERANCE
}

/// Solve `A·cos x + B·sin x = C` for the branch `sign` (±1); `None` when there is no solution.
#[inline]
fn solve_trig(a: f32, b: f32, c: f32, sign: f32) -> Option<f32> {
    let (base, delta) = solve_trig_parts(a, b, c)?;
    Some(trig_branch(base, delta, sign))
}

/// What both branches of [`solve_trig`] share: `(atan2(b, a), acos(c / hypot(a, b)))`.
#[inline]
fn solve_trig_parts(a: f32, b: f32, c: f32) -> Option<(f32, f32)> {
    let r = libm::hypotf(a, b);
    if r.is_nan() || r <= 1e-12 {
        return None;
    }
    let x = c / r;
    if x.is_nan() || x.abs() > 1.0 + 1e-5 {
        return None;
    }
    let delta = libm::acosf(x.clamp(-1.0, 1.0));
    Some((libm::atan2f(b, a), delta))
}

/// The branch `sign` of [`solve_trig`] from its shared parts.
#[inline]
fn trig_branch(base: f32, delta: f32, sign: f32) -> f32 {
    wrap(base + sign * delta)
}

/// The sine and cosine of an angle.
type SinCos = (f32, f32);

/// What an elbow configuration gives: ElbowRoll, the palm in the upper-arm frame (after
/// ShoulderRoll), and the sines and cosines of ElbowYaw and ElbowRoll.
type Elbow = (f32, Vec3, SinCos, SinCos);

/// ElbowRoll for this ElbowYaw and ElbowRoll branch (`branch & 1`) within its limits, and the palm
/// in the upper-arm frame (after ShoulderRoll) that they give; with the sines and cosines of
/// ElbowYaw and ElbowRoll.
fn elbow(p: Vec3, ey: f32, branch: usize, limits: &[(f32, f32); 5]) -> Option<Elbow> {
    let sc_ey = libm::sincosf(ey);
    let (base, delta) = elbow_parts(p, sc_ey)?;
    elbow_from(trig_branch(base, delta, er_sign(branch)), sc_ey, limits)
}

/// The sign of ElbowRoll's [`solve_trig`] branch in `branch`.
#[inline]
fn er_sign(branch: usize) -> f32 {
    if branch & 1 == 0 {
        -1.0
    } else {
        1.0
    }
}

/// The sign of ShoulderRoll's [`solve_trig`] branch in `branch`.
#[inline]
fn sr_sign(branch: usize) -> f32 {
    if branch & 2 == 0 {
        1.0
    } else {
        -1.0
    }
}

/// The parts of ElbowRoll's equation both of its branches share ([`solve_trig_parts`]).
#[inline]
fn elbow_parts(p: Vec3, (s_ey, c_ey): SinCos) -> Option<(f32, f32)> {
    // |p|² = a² + b² + L² + h² + 2aL·cos er + 2bL·cos ey·sin er − 2bh·sin ey.
    let k0 = A * A + B * B + L * L + H * H;
    solve_trig_parts(
        2.0 * A * L,
        2.0 * B * L * c_ey,
        p.length_squared() - k0 + 2.0 * B * H * s_ey,
    )
}

/// [`elbow`] from its ElbowRoll.
#[inline]
fn elbow_from(er: f32, (s_ey, c_ey): SinCos, limits: &[(f32, f32); 5]) -> Option<Elbow> {
    if !within(er, limits[3]) {
        return None;
    }
    let (s_er, c_er) = libm::sincosf(er);
    let pl = Vec3::new(
        A + L * c_er,
        B + L * c_ey * s_er - H * s_ey,
        L * s_ey * s_er + H * c_ey,
    );
    Some((er, pl, (s_ey, c_ey), (s_er, c_er)))
}

/// How far the ShoulderRoll equation of [`palm_branch`] is from having no solution:
/// `hypot(pl.x, pl.y) − |p.y|`, negative where it has none, NaN where the elbow has none.
fn sr_margin(p: Vec3, ey: f32, er_branch: usize, limits: &[(f32, f32); 5]) -> f32 {
    match elbow(p, ey, er_branch, limits) {
        Some((_, pl, ..)) => libm::hypotf(pl.x, pl.y) - p.y.abs(),
        None => f32::NAN,
    }
}

/// The left arm's position joints `[sp, sr, ey, er]` that put the palm at `p` (shoulder frame) for
/// this ElbowYaw and branch, within the limits, with the lower-arm direction they give.
fn palm_branch(
    p: Vec3,
    ey: f32,
    branch: usize,
    limits: &[(f32, f32); 5],
) -> Option<([f32; 4], Vec3)> {
    let e = elbow(p, ey, branch, limits)?;
    // ShoulderPitch keeps y: (Rz(sr)·pl).y = p.y.
    let sr = solve_trig(e.1.y, e.1.x, p.y, sr_sign(branch))?;
    shoulder_from(p, ey, &e, sr, limits)
}

/// [`palm_branch`] from its elbow and ShoulderRoll.
#[inline]
fn shoulder_from(
    p: Vec3,
    ey: f32,
    &(er, pl, (s_ey, c_ey), (s_er, c_er)): &Elbow,
    sr: f32,
    limits: &[(f32, f32); 5],
) -> Option<([f32; 4], Vec3)> {
    if !within(sr, limits[1]) {
        return None;
    }
    let (s_sr, c_sr) = libm::sincosf(sr);
    let w = Vec3::new(c_sr * pl.x - s_sr * pl.y, s_sr * pl.x + c_sr * pl.y, pl.z);
    let (num, den) = (w.z * p.x - w.x * p.z, w.x * p.x + w.z * p.z);
    let sp = libm::atan2f(num, den);
    if !within(sp, limits[0]) {
        return None;
    }
    // The lower arm is Ry(sp)·Rz(sr)·Rx(ey)·Rz(er)·x̂, from the sines and cosines at hand (those
    // of sp from its atan2's arguments) instead of four more sincos and three matrix products:
    // the search below evaluates this some hundred times per solution.
    let v = Vec3::new(c_er, c_ey * s_er, s_ey * s_er);
    let u = Vec3::new(c_sr * v.x - s_sr * v.y, s_sr * v.x + c_sr * v.y, v.z);
    let r = libm::hypotf(num, den);
    let (s_sp, c_sp) = if r > 0.0 {
        (num / r, den / r)
    } else {
        libm::sincosf(sp) // both zero: atan2's choice of angle
    };
    let dir = Vec3::new(c_sp * u.x + s_sp * u.z, u.y, c_sp * u.z - s_sp * u.x);
    Some(([sp, sr, ey, er], dir))
}

/// [`branch_cost`] of all four branches (index = branch) and [`sr_margin`] of both ElbowRoll
/// branches at one ElbowYaw, the same values as one call each: they share ElbowYaw's sine and
/// cosine, each ElbowRoll branch its elbow and the parts of its ShoulderRoll equation, so this
/// takes 26 trigonometric calls instead of the 56 of six separate calls (the sampling of
/// [`inverse`] makes a few hundred such calls per solution).
fn sample_branches(p: Vec3, d: Vec3, ey: f32, limits: &[(f32, f32); 5]) -> ([f32; 4], [f32; 2]) {
    let mut costs = [f32::INFINITY; 4];
    let mut margins = [f32::NAN; 2];
    let sc_ey = libm::sincosf(ey);
    let Some((base, delta)) = elbow_parts(p, sc_ey) else {
        return (costs, margins);
    };
    for er_branch in 0..2 {
        let er = trig_branch(base, delta, er_sign(er_branch));
        let Some(e) = elbow_from(er, sc_ey, limits) else {
            continue;
        };
        let pl = e.1;
        margins[er_branch] = libm::hypotf(pl.x, pl.y) - p.y.abs();
        let Some((sr_base, sr_delta)) = solve_trig_parts(pl.y, pl.x, p.y) else {
            continue;
        };
        for branch in [er_branch, er_branch | 2] {
            let sr = trig_branch(sr_base, sr_delta, sr_sign(branch));
            if let Some((_, dir)) = shoulder_from(p, ey, &e, sr, limits) {
                costs[branch] = (dir - d).length_squared();
            }
        }
    }
    (costs, margins)
}

fn branch_cost(p: Vec3, d: Vec3, ey: f32, branch: usize, limits: &[(f32, f32); 5]) -> f32 {
    match palm_branch(p, ey, branch, limits) {
        // Squared chord between the lower arm and the wanted unit direction.
        Some((_, dir)) => (dir - d).length_squared(),
        None => f32::INFINITY,
    }
}

/// Where a branch valid at ElbowYaw `valid` and invalid at `invalid` ends (bisected, on the valid
/// side).
fn valid_end(
    p: Vec3,
    d: Vec3,
    branch: usize,
    limits: &[(f32, f32); 5],
    mut valid: f32,
    mut invalid: f32,
) -> f32 {
    for _ in 0..24 {
        let mid = 0.5 * (valid + invalid);
        if branch_cost(p, d, mid, branch, limits).is_finite() {
            valid = mid;
        } else {
            invalid = mid;
        }
    }
    valid
}

/// Golden-section search for the minimum of a branch's cost over `[lo, hi]`.
fn refine(
    p: Vec3,
    d: Vec3,
    branch: usize,
    limits: &[(f32, f32); 5],
    mut lo: f32,
    mut hi: f32,
) -> f32 {
    const INV_PHI: f32 = 0.618_034;
    let f = |x: f32| branch_cost(p, d, x, branch, limits);
    let mut x1 = hi - INV_PHI * (hi - lo);
    let mut x2 = lo + INV_PHI * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..REFINE_ITERATIONS {
        if f1 <= f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - INV_PHI * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + INV_PHI * (hi - lo);
            f2 = f(x2);
        }
    }
    if f1 <= f2 {
        x1
    } else {
        x2
    }
}

/// WristYaw that turns the hand's z axis closest to `up` (left frame), taken modulo 2π nearest
/// to `near` and clamped to the limits.
fn wrist_yaw(q: &[f32; 4], up: Option<Vec3>, limit: (f32, f32), near: f32) -> f32 {
    let Some(up) = up else {
        return 0.0_f32.clamp(limit.0, limit.1);
    };
    let forearm = Mat3::from_rotation_y(q[0])
        * Mat3::from_rotation_z(q[1])
        * Mat3::from_rotation_x(q[2])
        * Mat3::from_rotation_z(q[3]);
    let local = forearm.transpose() * up;
    // Rx(wy)·ẑ = (0, −sin wy, cos wy).
    if !local.is_finite() || libm::hypotf(local.y, local.z) < 1e-6 {
        return 0.0_f32.clamp(limit.0, limit.1);
    }
    let ideal = libm::atan2f(-local.y, local.z);
    let near = if near.is_finite() { near } else { 0.0 };
    let tau = core::f32::consts::TAU;
    let k = libm::roundf((near - ideal) / tau);
    (ideal + k * tau).clamp(limit.0, limit.1)
}

/// WristYaw that turns the hand's z axis as close to `up` (the arm's torso frame) as the limits
/// allow, for the position joints `q` (`q[4]` is ignored). The ideal angle is taken modulo 2π
/// nearest to `near` before it is clamped, so that a wanted orientation beyond the limits (the
/// NAO's wrist turns ±104°) does not flip the wrist from one limit to the other as it passes
/// ±180°.
pub fn wrist_yaw_toward(arm: Arm, q: &[f32; 5], up: Vec3, near: f32) -> f32 {
    let (m, sign) = match arm {
        Arm::Left => (Vec3::ONE, 1.0),
        Arm::Right => (Vec3::new(1.0, -1.0, 1.0), -1.0),
    };
    let l = to_left(arm, q);
    let limits = arm_limits(Arm::Left)[4];
    sign * wrist_yaw(&[l[0], l[1], l[2], l[3]], Some(up * m), limits, sign * near)
}

/// Analytic inverse kinematics of the reference point: joints that put the reference point
/// ([`ArmPose::reference`]) at `req.reference` with the lower arm as close as possible to
/// `req.lower_arm_dir`, and WristYaw from `req.hand_up`. This is the planner's solver: map cells
/// and waypoints are reference points.
///
/// Returns up to two solutions (different elbow configurations), best direction first, each
/// within the joint limits and checked by [`forward`]; none when the point is out of reach or no
/// configuration comes within `req.max_dir_error` of the direction. Non-finite input and a zero
/// direction are errors.
///
/// ```
/// use grab_core::joints::Arm;
/// use grab_core::kinematics::{forward, inverse_reference, ReferenceIkRequest};
/// let q = [0.3, 0.4, -1.0, -0.8, 0.2];
/// let pose = forward(Arm::Left, &q).unwrap();
/// let req = ReferenceIkRequest::new(pose.reference, pose.lower_arm_dir);
/// let best = inverse_reference(Arm::Left, &req).unwrap()[0];
/// assert!(best.position_error < 1e-4 && best.dir_error < 1e-3);
/// let back = forward(Arm::Left, &best.joints).unwrap();
/// assert!((back.reference - pose.reference).length() < 1e-4);
/// // Far out of reach: no solution, not an error.
/// let far = ReferenceIkRequest::new(glam::Vec3::new(1.0, 0.0, 0.0), glam::Vec3::X);
/// assert!(inverse_reference(Arm::Left, &far).unwrap().is_empty());
/// ```
pub fn inverse_reference(
    arm: Arm,
    req: &ReferenceIkRequest,
) -> Result<IkSolutions, KinematicsError> {
    let up_finite = req.hand_up.is_none_or(|u| u.is_finite());
    if !(req.reference.is_finite()
        && req.lower_arm_dir.is_finite()
        && up_finite
        && !req.max_dir_error.is_nan()
        && !req.max_reference_error.is_nan())
    {
        return Err(KinematicsError::NonFinite);
    }
    let n = req.lower_arm_dir.length();
    if n.is_nan() || n <= 1e-9 {
        return Err(KinematicsError::ZeroDirection);
    }
    // Solve for the left arm in its shoulder frame; mirror in and out for the right one.
    let (m_in, right) = match arm {
        Arm::Left => (Vec3::ONE, false),
        Arm::Right => (Vec3::new(1.0, -1.0, 1.0), true),
    };
    let p = req.reference * m_in - LEFT_SHOULDER_IN_TORSO;
    let d = req.lower_arm_dir * m_in / n;
    let up = req.hand_up.map(|u| u * m_in);
    let limits = arm_limits(Arm::Left);
    let mut out = IkSolutions::new();
    if p.length() > MAX_REFERENCE_DISTANCE + 1e-3 {
        return Ok(out);
    }

    // Samples of ElbowYaw: an even grid, plus the ElbowYaw values at which ElbowRoll reaches a
    // limit (a branch can be valid on an interval narrower than the grid spacing there).
    let (ey_lo, ey_hi) = limits[2];
    let step = (ey_hi - ey_lo) / (EY_SAMPLES - 1) as f32;
    let mut samples = [0.0f32; EY_SAMPLES + 20];
    let mut count = 0;
    for i in 0..EY_SAMPLES {
        samples[count] = ey_lo + step * i as f32;
        count += 1;
    }
    let k0 = A * A + B * B + L * L + H * H;
    for er in [limits[3].0, limits[3].1] {
        let (s_er, c_er) = libm::sincosf(er);
        // |p|² − k0 − 2aL·cos er = 2bL·sin er·cos ey − 2bh·sin ey.
        let c = p.length_squared() - k0 - 2.0 * A * L * c_er;
        for sign in [-1.0, 1.0] {
            if let Some(ey) = solve_trig(2.0 * B * L * s_er, -2.0 * B * H, c, sign) {
                for nudge in [-1e-3, 0.0, 1e-3] {
                    let x = ey + nudge;
                    if x > ey_lo && x < ey_hi && count < samples.len() {
                        samples[count] = x;
                        count += 1;
                    }
                }
            }
        }
    }
    // Where the two ShoulderRoll solutions of an ElbowRoll branch meet (the palm's circle about
    // the shoulder's y axis just touches the plane y = p.y), both start to exist. A joint limit can
    // cut them off again within a stretch narrower than the grid spacing, so no grid sample sees
    // them: put a sample just inside each meeting point (found by bisecting the circle's margin).
    let grid = count;
    // Each sample's branch costs and both ElbowRoll branches' margins, together (they share the
    // trigonometry); the samples added below get their costs when they are added.
    let mut sample_costs = [[f32::INFINITY; 4]; EY_SAMPLES + 20];
    let mut margins = [[f32::NAN; EY_SAMPLES + 20]; 2];
    for (i, &ey) in samples[..grid].iter().enumerate() {
        let [m0, m1];
        (sample_costs[i], [m0, m1]) = sample_branches(p, d, ey, &limits);
        (margins[0][i], margins[1][i]) = (m0, m1);
    }
    for (er_branch, row) in margins.iter().enumerate() {
        let mut prev = row[0];
        for i in 1..grid {
            let m = row[i];
            if prev.is_finite() && m.is_finite() && (prev >= 0.0) != (m >= 0.0) {
                let (mut inside, mut outside) = if m >= 0.0 {
                    (samples[i], samples[i - 1])
                } else {
                    (samples[i - 1], samples[i])
                };
                for _ in 0..24 {
                    let mid = 0.5 * (inside + outside);
                    if sr_margin(p, mid, er_branch, &limits) >= 0.0 {
                        inside = mid;
                    } else {
                        outside = mid;
                    }
                }
                if count < samples.len() {
                    samples[count] = inside;
                    sample_costs[count] = sample_branches(p, d, inside, &limits).0;
                    count += 1;
                }
            }
            prev = m;
        }
    }
    let samples = &mut samples[..count];
    // Insertion sort (the grid is sorted; at most 20 values join it), costs alongside.
    for i in 1..samples.len() {
        let mut j = i;
        while j > 0 && samples[j] < samples[j - 1] {
            samples.swap(j, j - 1);
            sample_costs.swap(j, j - 1);
            j -= 1;
        }
    }
    // Costs of every sample on every branch, a row per branch.
    let mut costs = [[f32::INFINITY; EY_SAMPLES + 20]; 4];
    for (i, c4) in sample_costs[..samples.len()].iter().enumerate() {
        for (row, &c) in costs.iter_mut().zip(c4) {
            row[i] = c;
        }
    }
    // Brackets to refine, per branch: around its best sampled local minima (a branch's cost
    // can have more than one valley), and between each limit boundary (found by bisection where
    // the branch becomes valid or invalid between two samples) and the valid neighbour — near a
    // joint limit the valid stretch can be narrower than the sample spacing.
    let mut brackets: heapless::Vec<(usize, f32, f32, f32), 32> = heapless::Vec::new();
    let ns = samples.len();
    for (branch, row) in costs.iter().enumerate() {
        let mut top = [(f32::INFINITY, usize::MAX); TOP_MINIMA];
        for i in 0..ns {
            let c = row[i];
            let left = if i > 0 { row[i - 1] } else { f32::INFINITY };
            let right = if i + 1 < ns {
                row[i + 1]
            } else {
                f32::INFINITY
            };
            if c.is_finite() && c <= left && c <= right {
                // Keep the lowest TOP_MINIMA, sorted.
                let mut j = TOP_MINIMA;
                while j > 0 && c < top[j - 1].0 {
                    j -= 1;
                }
                if j < TOP_MINIMA {
                    top.copy_within(j..TOP_MINIMA - 1, j + 1);
                    top[j] = (c, i);
                }
            }
        }
        for (c, i) in top {
            if c.is_finite() {
                // Up to the neighbouring samples, or to where the branch ends before them: the
                // golden section cannot tell which way to go between two invalid points.
                let end = |j: usize| {
                    if row[j].is_finite() {
                        samples[j]
                    } else {
                        valid_end(p, d, branch, &limits, samples[i], samples[j])
                    }
                };
                let lo = end(i.saturating_sub(1));
                let hi = end((i + 1).min(ns - 1));
                let _ = brackets.push((branch, lo, hi, samples[i]));
            }
        }
        for i in 0..ns.saturating_sub(1) {
            let (a, b) = (row[i].is_finite(), row[i + 1].is_finite());
            if a == b {
                continue;
            }
            let valid = if a {
                valid_end(p, d, branch, &limits, samples[i], samples[i + 1])
            } else {
                valid_end(p, d, branch, &limits, samples[i + 1], samples[i])
            };
            let other = if a { samples[i] } else { samples[i + 1] };
            let (lo, hi) = if valid < other {
                (valid, other)
            } else {
                (other, valid)
            };
            let _ = brackets.push((branch, lo, hi, valid));
        }
    }

    let mut candidates: heapless::Vec<IkSolution, 16> = heapless::Vec::new();
    for &(branch, lo, hi, fallback) in brackets.iter() {
        let mut ey = refine(p, d, branch, &limits, lo, hi);
        if branch_cost(p, d, ey, branch, &limits) > branch_cost(p, d, fallback, branch, &limits) {
            ey = fallback;
        }
        let Some((q4, _)) = palm_branch(p, ey, branch, &limits) else {
            continue;
        };
        let near = if right {
            -req.wrist_near
        } else {
            req.wrist_near
        };
        let wy = wrist_yaw(&q4, up, limits[4], near);
        let mut joints = [q4[0], q4[1], q4[2], q4[3], wy];
        for (x, lim) in joints.iter_mut().zip(limits) {
            *x = x.clamp(lim.0, lim.1);
        }
        if right {
            joints = [joints[0], -joints[1], -joints[2], -joints[3], -joints[4]];
        }
        // The check by forward kinematics, in the caller's frame.
        let pose = forward_unchecked(arm, &joints);
        let position_error = (pose.reference - req.reference).length();
        let cos = (pose.lower_arm_dir.dot(req.lower_arm_dir) / n).clamp(-1.0, 1.0);
        let dir_error = libm::acosf(cos);
        if position_error <= req.max_reference_error && dir_error <= req.max_dir_error {
            let dup = candidates.iter().any(|s| {
                s.joints
                    .iter()
                    .zip(joints.iter())
                    .all(|(a, b)| (a - b).abs() < 1e-3)
            });
            if !dup {
                let _ = candidates.push(IkSolution {
                    joints,
                    position_error,
                    dir_error,
                });
            }
        }
    }
    // Best direction first (insertion sort of at most sixteen).
    for i in 1..candidates.len() {
        let mut j = i;
        while j > 0 && candidates[j].dir_error < candidates[j - 1].dir_error {
            candidates.swap(j, j - 1);
            j -= 1;
        }
    }
    for s in candidates.iter().take(2) {
        let _ = out.push(*s);
    }
    Ok(out)
}

/// Corrections of the reference point [`inverse`] makes at most when a hand "up" is wanted (each
/// one [`inverse_reference`]); the palm's error shrinks about tenfold per correction.
const PALM_CORRECTIONS: usize = 6;
/// [`inverse`] stops correcting a solution once its palm is this close, metres.
const PALM_CONVERGED: f32 = 2e-6;

/// Inverse kinematics of the palm (the URDF gripper point, [`ArmPose::palm`]): joints whose
/// forward kinematics put the palm at `req.palm` with the lower arm along `req.lower_arm_dir`.
///
/// * No `hand_up`: the hand's roll is free, so palm and direction are five equations in the five
///   joints, solved in closed form (the elbow lies on the sphere its upper arm allows about the
///   shoulder and on the 12.31 mm circle about the point `palm − 113.7 mm · dir`): exact
///   solutions, best WristYaw-centred first. Where no exact solution lies within the limits,
///   the hand is tried at four rolls about the lower arm as below, and the best direction wins.
/// * With `hand_up`: the reference point that puts the palm there with the hand's z axis toward
///   `hand_up` ([`reference_from_palm`]) is solved by [`inverse_reference`], then corrected by the
///   palm's remaining error (the direction is only approximately reachable, and WristYaw may stop
///   at a limit) until the palm is within a few µm.
///
/// Solutions whose palm is further than `req.max_palm_error` (default 0.1 mm) or whose lower arm
/// is further than `req.max_dir_error` from the wanted one are dropped; none left means the pose
/// is out of reach (not an error). Non-finite input and a zero direction are errors.
///
/// ```
/// use grab_core::joints::Arm;
/// use grab_core::kinematics::{forward, inverse, IkRequest};
/// let q = [0.3, 0.5, -1.0, -0.8, 1.0];
/// let pose = forward(Arm::Left, &q).unwrap();
/// let best = inverse(Arm::Left, &IkRequest::new(pose.palm, pose.lower_arm_dir)).unwrap()[0];
/// assert!(best.position_error < 1e-4 && best.dir_error < 1e-3);
/// let back = forward(Arm::Left, &best.joints).unwrap();
/// assert!((back.palm - pose.palm).length() < 1e-4);
/// // With the hand's roll given, the palm still lands where asked.
/// let req = IkRequest { hand_up: Some(pose.hand.rotation.z_axis), ..IkRequest::new(pose.palm, pose.lower_arm_dir) };
/// let s = inverse(Arm::Left, &req).unwrap()[0];
/// assert!((forward(Arm::Left, &s.joints).unwrap().palm - pose.palm).length() < 1e-4);
/// assert!(inverse(Arm::Left, &IkRequest::new(glam::Vec3::new(1.0, 0.0, 0.0), glam::Vec3::X)).unwrap().is_empty());
/// ```
pub fn inverse(arm: Arm, req: &IkRequest) -> Result<IkSolutions, KinematicsError> {
    let up_finite = req.hand_up.is_none_or(|u| u.is_finite());
    if !(req.palm.is_finite()
        && req.lower_arm_dir.is_finite()
        && up_finite
        && !req.max_dir_error.is_nan()
        && !req.max_palm_error.is_nan())
    {
        return Err(KinematicsError::NonFinite);
    }
    let n = req.lower_arm_dir.length();
    if n.is_nan() || n <= 1e-9 {
        return Err(KinematicsError::ZeroDirection);
    }
    let d = req.lower_arm_dir / n;
    let mut out = IkSolutions::new();
    if (req.palm - shoulder_in_torso(arm)).length() > MAX_PALM_DISTANCE + 1e-3 {
        return Ok(out);
    }
    let mut candidates: heapless::Vec<IkSolution, 8> = heapless::Vec::new();
    if let Some(up) = req.hand_up {
        palm_with_hand_up(arm, req, d, up, &mut candidates)?;
    }
    // Without a wanted roll, or when the wanted one cannot put the palm on the point (the
    // wrist's yaw at its limit): the palm matters more than the roll.
    if candidates.is_empty() {
        for joints in exact_palm_joints(arm, req.palm, d) {
            push_checked(arm, req, d, joints, &mut candidates);
        }
    }
    if candidates.is_empty() {
        // No exact solution within the limits: the best approximate direction over a few
        // hand rolls.
        let (x, y, z) = hand_axes(d, Vec3::Z);
        for up in [z, y, -z, -y] {
            palm_with_hand_up(arm, req, x, up, &mut candidates)?;
        }
    }
    // Best direction first, then the least twisted wrist (insertion sort of at most eight).
    let key = |s: &IkSolution| (s.dir_error, s.joints[4].abs());
    for i in 1..candidates.len() {
        let mut j = i;
        while j > 0 && key(&candidates[j]) < key(&candidates[j - 1]) {
            candidates.swap(j, j - 1);
            j -= 1;
        }
    }
    for s in candidates.iter().take(2) {
        let _ = out.push(*s);
    }
    Ok(out)
}

/// Keeps `joints` (clamped to the limits) as a solution of `req` if forward kinematics puts the
/// palm and the lower arm within the request's tolerances and no kept solution has the same
/// joints.
fn push_checked(
    arm: Arm,
    req: &IkRequest,
    d: Vec3,
    mut joints: [f32; 5],
    out: &mut heapless::Vec<IkSolution, 8>,
) {
    for (x, lim) in joints.iter_mut().zip(arm_limits(arm)) {
        *x = x.clamp(lim.0, lim.1);
    }
    let pose = forward_unchecked(arm, &joints);
    let position_error = (pose.palm - req.palm).length();
    let dir_error = libm::acosf(pose.lower_arm_dir.dot(d).clamp(-1.0, 1.0));
    if !(position_error <= req.max_palm_error && dir_error <= req.max_dir_error) {
        return;
    }
    let dup = out.iter().any(|s| {
        s.joints
            .iter()
            .zip(joints.iter())
            .all(|(a, b)| (a - b).abs() < 1e-3)
    });
    if !dup {
        let _ = out.push(IkSolution {
            joints,
            position_error,
            dir_error,
        });
    }
}

/// [`inverse`] with a wanted hand "up": solve the reference point, correct it by the palm's error.
fn palm_with_hand_up(
    arm: Arm,
    req: &IkRequest,
    d: Vec3,
    up: Vec3,
    out: &mut heapless::Vec<IkSolution, 8>,
) -> Result<(), KinematicsError> {
    let (_, _, z) = hand_axes(d, up);
    let first = ReferenceIkRequest {
        reference: reference_from_palm(req.palm, z),
        lower_arm_dir: d,
        hand_up: Some(up),
        wrist_near: req.wrist_near,
        max_dir_error: req.max_dir_error,
        max_reference_error: DEFAULT_MAX_REFERENCE_ERROR,
    };
    for start in inverse_reference(arm, &first)? {
        let mut joints = start.joints;
        let mut reference = first.reference;
        for _ in 0..PALM_CORRECTIONS {
            let error = req.palm - forward_unchecked(arm, &joints).palm;
            if error.length() <= PALM_CONVERGED {
                break;
            }
            reference += error;
            let again = ReferenceIkRequest { reference, ..first };
            // The solution nearest the one being corrected (the same elbow configuration).
            let near = inverse_reference(arm, &again)?.into_iter().min_by(|a, b| {
                joint_distance(&a.joints, &joints).total_cmp(&joint_distance(&b.joints, &joints))
            });
            match near {
                Some(s) => joints = s.joints,
                None => break,
            }
        }
        push_checked(arm, req, d, joints, out);
    }
    Ok(())
}

fn joint_distance(a: &[f32; 5], b: &[f32; 5]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The exact solutions (up to four, within the limits or not yet clamped) of palm `palm` and unit
/// lower-arm direction `d` with the hand's roll free, in the caller's arm and frame.
fn exact_palm_joints(arm: Arm, palm: Vec3, d: Vec3) -> heapless::Vec<[f32; 5], 4> {
    let mut out = heapless::Vec::new();
    let m = match arm {
        Arm::Left => Vec3::ONE,
        Arm::Right => Vec3::new(1.0, -1.0, 1.0),
    };
    let p = palm * m - LEFT_SHOULDER_IN_TORSO;
    let d = d * m;
    let limits = arm_limits(Arm::Left);
    // palm = elbow + (lower arm + hand)·d + HAND_OFFSET_Z·n, n the hand's z axis (across d):
    // the elbow is q − h·n, on the circle of radius |h| about q, and at |elbow| = |(A, B)| from
    // the shoulder. So q·n = (|q|² + h² − A² − B²) / 2h: one trigonometric equation in n's angle.
    let h = HAND_OFFSET_Z;
    let q = p - d * REFERENCE_IN_FOREARM.x;
    let c = (q.length_squared() + h * h - A * A - B * B) / (2.0 * h);
    let (u1, u2) = d.any_orthonormal_pair();
    let Some((base, delta)) = solve_trig_parts(q.dot(u1), q.dot(u2), c) else {
        return out;
    };
    for sign in [-1.0, 1.0] {
        let (s_phi, c_phi) = libm::sincosf(base + sign * delta);
        let n = u1 * c_phi + u2 * s_phi;
        let e = q - n * h;
        // The elbow is Ry(sp)·Rz(sr)·(A, B, 0): its y is A·sin sr + B·cos sr.
        let Some((sr_base, sr_delta)) = solve_trig_parts(B, A, e.y) else {
            continue;
        };
        for sr_sign in [1.0, -1.0] {
            let sr = trig_branch(sr_base, sr_delta, sr_sign);
            if !within(sr, limits[1]) {
                continue;
            }
            let (s_sr, c_sr) = libm::sincosf(sr);
            let xp = A * c_sr - B * s_sr;
            if xp.abs() < 1e-9 {
                continue;
            }
            // Ry(sp)·(xp, y, 0) = (xp·cos sp, y, −xp·sin sp).
            let sp = libm::atan2f(-e.z / xp, e.x / xp);
            let upper = Mat3::from_rotation_y(sp) * Mat3::from_rotation_z(sr);
            // The lower arm in the upper-arm frame is Rx(ey)·Rz(er)·x̂ = (cos er, cos ey·sin er,
            // sin ey·sin er); the left ElbowRoll is negative.
            let dl = upper.transpose() * d;
            let er = -libm::acosf(dl.x.clamp(-1.0, 1.0));
            let s_er = libm::sinf(er);
            if s_er.abs() < 1e-6 {
                continue;
            }
            let ey = libm::atan2f(dl.z / s_er, dl.y / s_er);
            let forearm = upper * Mat3::from_rotation_x(ey) * Mat3::from_rotation_z(er);
            // The hand's z axis in the forearm frame is Rx(wy)·ẑ = (0, −sin wy, cos wy).
            let nl = forearm.transpose() * n;
            let wy = libm::atan2f(-nl.y, nl.z);
            let q5 = [sp, sr, ey, er, wy];
            if q5.iter().zip(limits).all(|(&x, lim)| within(x, lim)) {
                let joints = match arm {
                    Arm::Left => q5,
                    Arm::Right => [sp, -sr, -ey, -er, -wy],
                };
                let _ = out.push(joints);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn zero_palm_matches_nao_md() {
        // NAO.md's check value is for all angles zero (ElbowRoll's limit excludes zero, so unchecked).
        let p = forward_unchecked(Arm::Left, &[0.0; 5]).palm;
        assert!(
            (p - Vec3::new(0.2187, 0.113, 0.08769)).length() < 1e-6,
            "{p}"
        );
        let r = forward_unchecked(Arm::Right, &[0.0; 5]).palm;
        assert!(
            (r - Vec3::new(0.2187, -0.113, 0.08769)).length() < 1e-6,
            "{r}"
        );
    }

    #[test]
    fn limits_are_enforced() {
        assert_eq!(
            forward(Arm::Left, &[0.0, 0.0, 0.0, 0.5, 0.0]).err(),
            Some(KinematicsError::OutOfLimits { index: 3 })
        );
        assert!(forward(Arm::Right, &[0.0, 0.0, 0.0, 0.5, 0.0]).is_ok());
        assert_eq!(
            forward(Arm::Left, &[0.0, f32::INFINITY, 0.0, -0.5, 0.0]).err(),
            Some(KinematicsError::NonFinite)
        );
    }

    #[test]
    fn wrist_yaw_moves_only_the_hand() {
        let a = forward(Arm::Left, &[0.2, 0.3, -0.4, -0.9, -1.0]).unwrap();
        let b = forward(Arm::Left, &[0.2, 0.3, -0.4, -0.9, 1.2]).unwrap();
        assert!((a.reference - b.reference).length() < 1e-6);
        assert!((a.lower_arm_dir - b.lower_arm_dir).length() < 1e-6);
        // The palm turns with the hand on a circle of 12.31 mm about the lower-arm axis.
        for p in [a.palm, b.palm] {
            let off = p - a.reference;
            assert!(off.dot(a.lower_arm_dir).abs() < 1e-6);
            assert!((off.length() - 0.01231).abs() < 1e-6);
        }
        assert!((a.palm - b.palm).length() > 0.015);
        assert!((a.hand.rotation.z_axis - b.hand.rotation.z_axis).length() > 0.1);
    }

    #[test]
    fn bad_ik_input_is_an_error() {
        let mut r = IkRequest::new(Vec3::new(0.15, 0.1, 0.1), Vec3::X);
        r.lower_arm_dir = Vec3::ZERO;
        assert_eq!(
            inverse(Arm::Left, &r).err(),
            Some(KinematicsError::ZeroDirection)
        );
        r.lower_arm_dir = Vec3::new(f32::NAN, 0.0, 0.0);
        assert_eq!(
            inverse(Arm::Left, &r).err(),
            Some(KinematicsError::NonFinite)
        );
        let mut r = IkRequest::new(Vec3::new(0.15, 0.1, 0.1), Vec3::X);
        r.hand_up = Some(Vec3::splat(f32::INFINITY));
        assert_eq!(
            inverse(Arm::Right, &r).err(),
            Some(KinematicsError::NonFinite)
        );
    }

    #[test]
    fn hand_up_sets_wrist_yaw() {
        let q = [0.1, 0.2, -0.7, -1.0, 0.9];
        let pose = forward(Arm::Right, &[q[0], -q[1], -q[2], -q[3], q[4]]).unwrap();
        let mut req = IkRequest::new(pose.palm, pose.lower_arm_dir);
        req.hand_up = Some(pose.hand.rotation.z_axis);
        let s = inverse(Arm::Right, &req).unwrap()[0];
        let back = forward(Arm::Right, &s.joints).unwrap();
        assert!(back.hand.rotation.z_axis.dot(pose.hand.rotation.z_axis) > 0.999);
    }

    #[test]
    fn palm_is_the_urdf_gripper() {
        // Values of the NAO's published URDF (l_gripper), from the issue that found the old palm
        // ignoring WristYaw.
        let at = |wy: f32| {
            forward(Arm::Left, &[0.3, 0.5, -1.0, -0.8, wy])
                .unwrap()
                .palm
        };
        for (wy, urdf) in [
            (1.0, Vec3::new(0.19219, 0.16288, 0.10227)),
            (-1.5, Vec3::new(0.18510, 0.15189, 0.12163)),
        ] {
            assert!((at(wy) - urdf).length() < 1e-5, "{wy}: {}", at(wy));
        }
        // The right arm is the mirror image.
        let r = forward(Arm::Right, &[0.3, -0.5, 1.0, 0.8, -1.0])
            .unwrap()
            .palm;
        assert!((r - Vec3::new(0.19219, -0.16288, 0.10227)).length() < 1e-5);
    }

    #[test]
    fn fingers_follow_the_urdf_chain() {
        let open = fingers_in_hand(1.0);
        // Open: each finger's phalanges are collinear along the hand's x axis.
        for f in 0..2 {
            for p in &open[3 * f..3 * f + 3] {
                let d = (p.b - p.a).normalize();
                assert!((d - Vec3::X).length() < 1e-5, "{p:?}");
                assert!(((p.b - p.a).length() - FINGER_PHALANX).abs() < 1e-6);
            }
        }
        assert!((open[2].b - Vec3::new(0.11215, 0.01157, -0.00304)).length() < 1e-5);
        // The open thumb points forward and down: its second joint sits 12.36 mm along its
        // first phalanx's x axis, (0.5, 0, −0.866), and 1.5 mm across it.
        assert!(
            (open[6].b - Vec3::new(0.05643, 0.0, -0.03633)).length() < 2e-5,
            "{:?}",
            open[6]
        );
        // Closed: the first finger's tip curls back under the palm (URDF chain evaluated by hand).
        let closed = fingers_in_hand(0.0);
        assert!(
            (closed[2].b - Vec3::new(0.05664, 0.01629, -0.0298)).length() < 5e-5,
            "{:?}",
            closed[2]
        );
        // Placed by the hand frame, the segments move with WristYaw.
        let q = [0.3, 0.5, -1.0, -0.8, 1.0];
        let pose = forward(Arm::Left, &q).unwrap();
        let placed = fingers(Arm::Left, &q, 1.0);
        assert!((placed[0].a - pose.hand.transform_point(open[0].a)).length() < 1e-7);
        assert!(fingers_in_hand(f32::NAN)[0].b.is_nan());
    }

    #[test]
    fn exact_palm_ik_recovers_a_turned_wrist() {
        for arm in [Arm::Left, Arm::Right] {
            let s = arm.sign();
            let q = [0.3, 0.5 * s, -s, -0.8 * s, 1.2 * s];
            let pose = forward(arm, &q).unwrap();
            let sols = inverse(arm, &IkRequest::new(pose.palm, pose.lower_arm_dir)).unwrap();
            assert!(!sols.is_empty(), "{arm:?}");
            for sol in &sols {
                let back = forward(arm, &sol.joints).unwrap();
                assert!((back.palm - pose.palm).length() < 2e-5, "{arm:?} {sol:?}");
                assert!(back.lower_arm_dir.dot(pose.lower_arm_dir) > 1.0 - 1e-6);
            }
            assert!(sols
                .iter()
                .any(|sol| joint_distance(&sol.joints, &q) < 1e-3));
        }
    }

    fn config(arm: Arm) -> impl Strategy<Value = [f32; 5]> {
        let l = arm_limits(arm);
        (
            l[0].0..l[0].1,
            l[1].0..l[1].1,
            l[2].0..l[2].1,
            l[3].0..l[3].1,
            l[4].0..l[4].1,
        )
            .prop_map(|(a, b, c, d, e)| [a, b, c, d, e])
    }

    #[test]
    fn ik_finds_a_branch_cut_short_by_shoulder_roll_limit() {
        // ShoulderRoll 0.4 mrad below its limit: this elbow branch is valid on only 2.3 mrad of
        // ElbowYaw (from where the two ShoulderRoll solutions meet to where the limit cuts it),
        // narrower than the 16 mrad sample spacing. Found by the proptest below.
        let q = [0.0, 1.326_054_7, 1.767_166_7, -0.976_738_2, 0.0];
        let pose = forward(Arm::Left, &q).unwrap();
        let sols = inverse_reference(
            Arm::Left,
            &ReferenceIkRequest::new(pose.reference, pose.lower_arm_dir),
        )
        .unwrap();
        assert!(!sols.is_empty());
        assert!(sols[0].position_error <= 1e-4, "{:?}", sols[0]);
        assert!(sols[0].dir_error <= 2e-3, "{:?}", sols[0]);
    }

    #[test]
    #[ignore = "known miss: a valid stretch of ElbowYaw narrower than the sample spacing, cut off \
                by ShoulderPitch/ShoulderRoll limits on both sides (about 1 in 20 000 random \
                configurations); needs samples where those limits are crossed"]
    fn ik_finds_slivers_between_two_limits() {
        for (arm, q) in [
            (
                Arm::Left,
                [2.080_205_7, 1.321_049_7, 1.926_026, -1.094_213, 0.0],
            ),
            (
                Arm::Right,
                [0.0, -1.201_483_7, -2.005_565, 1.027_356_1, 0.0],
            ),
        ] {
            let pose = forward(arm, &q).unwrap();
            let sols = inverse_reference(
                arm,
                &ReferenceIkRequest::new(pose.reference, pose.lower_arm_dir),
            )
            .unwrap();
            assert!(!sols.is_empty(), "{q:?}");
            assert!(sols[0].dir_error <= 2e-3, "{q:?}: {:?}", sols[0]);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// The lower-arm direction a branch's solve computes from its sines and cosines is that
        /// of forward kinematics of its joints, on every branch that has a solution.
        #[test]
        fn branch_direction_is_that_of_forward_kinematics(q in config(Arm::Left)) {
            let p = forward_unchecked(Arm::Left, &q).reference - LEFT_SHOULDER_IN_TORSO;
            let limits = arm_limits(Arm::Left);
            let mut solved = 0;
            for branch in 0..4 {
                if let Some((q4, dir)) = palm_branch(p, q[2], branch, &limits) {
                    let fk = forward_unchecked(Arm::Left, &[q4[0], q4[1], q4[2], q4[3], 0.0]);
                    prop_assert!((fk.lower_arm_dir - dir).length() < 1e-5, "{q:?} branch {branch}");
                    prop_assert!((fk.reference - LEFT_SHOULDER_IN_TORSO - p).length() < 1e-4);
                    solved += 1;
                }
            }
            // The configuration itself is one of the branches (within its joint limits).
            prop_assert!(solved >= 1, "{q:?}: no branch");
        }

        /// The four branches computed together are the four computed one by one (and the two
        /// ShoulderRoll margins likewise), at configurations' ElbowYaws and at ElbowYaws across the
        /// whole range (where most branches have no solution), for wanted directions that fit or
        /// not.
        #[test]
        fn sampled_branches_are_the_branch_costs_and_margins(
            q in config(Arm::Left),
            ey in -2.1f32..2.1,
            d in proptest::array::uniform3(-1.0f32..1.0),
        ) {
            let pose = forward_unchecked(Arm::Left, &q);
            let p = pose.reference - LEFT_SHOULDER_IN_TORSO;
            let limits = arm_limits(Arm::Left);
            let d = Vec3::from(d).normalize_or(Vec3::X);
            // Bit for bit where f32 arithmetic rounds every operation (SSE); the x87 of the
            // no-SSE target keeps some intermediates wider where the compiler inlined them, so
            // there the same expressions may differ in the last bits.
            let same = |a: f32, b: f32| {
                if cfg!(any(target_arch = "x86_64", target_feature = "sse2")) {
                    a.to_bits() == b.to_bits()
                } else {
                    (a.is_nan() && b.is_nan())
                        || a == b
                        || (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0)
                }
            };
            for (ey, d) in [(q[2], pose.lower_arm_dir), (q[2], d), (ey, d)] {
                let (together, together_margins) = sample_branches(p, d, ey, &limits);
                let margins: [f32; 2] = core::array::from_fn(|b| sr_margin(p, ey, b, &limits));
                prop_assert!(
                    together_margins.iter().zip(&margins).all(|(&a, &b)| same(a, b)),
                    "{:?} ey {} d {}: margins {:?} one by one {:?}", q, ey, d, together_margins, margins
                );
                let one_by_one: [f32; 4] =
                    core::array::from_fn(|b| branch_cost(p, d, ey, b, &limits));
                prop_assert!(
                    together.iter().zip(&one_by_one).all(|(&a, &b)| same(a, b)),
                    "{:?} ey {} d {}: costs {:?} one by one {:?}", q, ey, d, together, one_by_one
                );
            }
        }

        #[test]
        fn ik_inverts_fk_left(q in config(Arm::Left)) {
            let pose = forward(Arm::Left, &q).unwrap();
            let sols = inverse_reference(Arm::Left, &ReferenceIkRequest::new(pose.reference, pose.lower_arm_dir)).unwrap();
            prop_assert!(!sols.is_empty(), "no solution for {q:?}");
            prop_assert!(sols[0].position_error <= 1e-4, "{:?}", sols[0]);
            prop_assert!(sols[0].dir_error <= 2e-3, "{:?}", sols[0]);
        }

        #[test]
        fn ik_inverts_fk_right(q in config(Arm::Right)) {
            let pose = forward(Arm::Right, &q).unwrap();
            let sols = inverse_reference(Arm::Right, &ReferenceIkRequest::new(pose.reference, pose.lower_arm_dir)).unwrap();
            prop_assert!(!sols.is_empty(), "no solution for {q:?}");
            prop_assert!(sols[0].position_error <= 1e-4, "{:?}", sols[0]);
            prop_assert!(sols[0].dir_error <= 2e-3, "{:?}", sols[0]);
        }

        /// The palm's inverse returns to the palm (and the direction) of any configuration, with
        /// the hand's roll free and with it given.
        #[test]
        fn palm_ik_inverts_fk(q in config(Arm::Left), right in any::<bool>(), roll in any::<bool>()) {
            let (arm, q) = if right {
                (Arm::Right, [q[0], -q[1], -q[2], -q[3], -q[4]])
            } else {
                (Arm::Left, q)
            };
            let pose = forward(arm, &q).unwrap();
            let req = IkRequest {
                hand_up: roll.then_some(pose.hand.rotation.z_axis),
                ..IkRequest::new(pose.palm, pose.lower_arm_dir)
            };
            let sols = inverse(arm, &req).unwrap();
            prop_assert!(!sols.is_empty(), "no solution for {arm:?} {q:?}");
            let back = forward(arm, &sols[0].joints).unwrap();
            prop_assert!((back.palm - pose.palm).length() <= 1e-4, "{:?}", sols[0]);
            prop_assert!(sols[0].dir_error <= 2e-3, "{:?}", sols[0]);
        }

        #[test]
        fn ik_never_panics(p in proptest::array::uniform3(-1.0f32..1.0), d in proptest::array::uniform3(-1.0f32..1.0)) {
            let _ = inverse(Arm::Left, &IkRequest::new(Vec3::from_array(p), Vec3::from_array(d)));
            let req = ReferenceIkRequest::new(Vec3::from_array(p), Vec3::from_array(d));
            let _ = inverse_reference(Arm::Left, &req);
        }
    }
}
