//! Forward and inverse kinematics of the NAO's arms.
//!
//! The left arm's chain (NAO.md), from the torso frame: translate to the shoulder, ShoulderPitch
//! about y, ShoulderRoll about z, translate by the upper arm (105 mm forward, 15 mm elbow offset),
//! ElbowYaw about x, ElbowRoll about z — this is the *forearm frame*, whose x axis is the lower-arm
//! direction — then WristYaw about x, which turns only the hand.
//!
//! The palm point sits at `PALM_IN_FOREARM` in the forearm frame: the lower arm (55.95 mm) plus the
//! hand offset (57.75 mm along x, −12.31 mm along z). NAO.md states that WristYaw changes neither the
//! palm point nor the lower-arm direction, so the hand offset is applied before WristYaw; this is
//! what lets the reachability map get by with four joints. With all angles zero both conventions
//! agree and the left palm is at (0.2187, 0.113, 0.08769).
//!
//! The right arm is the mirror image (y → −y): its joints `(sp, sr, ey, er, wy)` give the mirror of
//! the left arm at `(sp, −sr, −ey, −er, −wy)`, and its roll limits are the mirrored left ones.
//!
//! Inverse kinematics: a palm point and a lower-arm direction are five numbers, the four position
//! joints only four, so the pair is in general only approximately reachable (the paper: for a fixed
//! hand position only one degree of freedom is left for the lower arm). [`inverse`] therefore puts
//! the palm exactly where it was asked (analytically, for each ElbowYaw) and chooses ElbowYaw by a
//! one-dimensional search so that the lower arm points as close as possible to the wanted direction.
//! Every solution is checked by forward kinematics before it is returned.

use glam::{Mat3, Vec3};

use super::{KinematicsError, LIMIT_TOLERANCE};
use crate::geometry::Pose;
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
/// Palm offset below the lower-arm axis, metres.
pub const HAND_OFFSET_Z: f32 = -0.01231;
/// The palm point in the (left) forearm frame, whose origin is the elbow.
pub const PALM_IN_FOREARM: Vec3 = Vec3::new(LOWER_ARM_LENGTH + HAND_OFFSET_X, 0.0, HAND_OFFSET_Z);
/// The elbow in the (left) upper-arm frame, whose origin is the shoulder.
pub const ELBOW_IN_UPPER_ARM: Vec3 = Vec3::new(UPPER_ARM_LENGTH, ELBOW_OFFSET_Y, 0.0);

/// The largest possible distance from the shoulder to the palm, metres (triangle inequality over
/// the two rigid links): every palm point lies within this ball around the shoulder.
pub const MAX_PALM_DISTANCE: f32 = 0.106_066_02 + 0.114_362_9;

/// [`IkRequest::max_dir_error`] unless set: 10°, about the spacing of the map's 512 directions.
pub const DEFAULT_MAX_DIR_ERROR: f32 = 0.174_532_92;
/// [`IkRequest::max_palm_error`] unless set: 0.5 mm.
pub const DEFAULT_MAX_PALM_ERROR: f32 = 5e-4;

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
    /// The palm point.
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
/// WristYaw]` (radians) to elbow, palm, lower-arm direction and hand frame in the torso frame.
///
/// Rejects non-finite angles and angles outside the joint limits.
///
/// ```
/// use grab_core::joints::Arm;
/// use grab_core::kinematics::forward;
/// // Zero is outside ElbowRoll's limits; use the nearest limit, −0.0349 rad (left) / +0.0349 (right).
/// let left = forward(Arm::Left, &[0.0, 0.0, 0.0, -0.0349066, 0.0]).unwrap();
/// assert!((left.elbow - glam::Vec3::new(0.105, 0.113, 0.100)).length() < 1e-6);
/// let right = forward(Arm::Right, &[0.0, 0.0, 0.0, 0.0349066, 0.0]).unwrap();
/// assert!((right.palm.y + left.palm.y).abs() < 1e-6);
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
    let palm = elbow + forearm * PALM_IN_FOREARM;
    let hand = forearm * Mat3::from_rotation_x(q[4]);
    let pose = ArmPose {
        elbow,
        wrist,
        palm,
        lower_arm_dir: forearm.x_axis,
        hand: Pose::new(hand, wrist),
    };
    match arm {
        Arm::Left => pose,
        Arm::Right => ArmPose {
            elbow: mirror(pose.elbow),
            wrist: mirror(pose.wrist),
            palm: mirror(pose.palm),
            lower_arm_dir: mirror(pose.lower_arm_dir),
            hand: Pose::new(
                mirror_rotation(pose.hand.rotation),
                mirror(pose.hand.translation),
            ),
        },
    }
}

/// What [`inverse`] is asked for (torso frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkRequest {
    /// Wanted palm point.
    pub palm: Vec3,
    /// Wanted lower-arm direction (any length but zero).
    pub lower_arm_dir: Vec3,
    /// Wanted "up" of the hand: the hand frame's z axis (straight up when the arm points forward
    /// with all angles zero). WristYaw turns the hand so that its z axis comes as close to this as
    /// the limits allow. `None`: WristYaw = 0.
    pub hand_up: Option<Vec3>,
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
    /// Distance of the forward-kinematics palm from the wanted palm, metres.
    pub palm_error: f32,
    /// Angle between the forward-kinematics lower-arm direction and the wanted one, rad.
    pub dir_error: f32,
}

/// Up to two solutions of [`inverse`], best direction first.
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
const L: f32 = PALM_IN_FOREARM.x;
const H: f32 = PALM_IN_FOREARM.z;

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

/// WristYaw that turns the hand's z axis closest to `up` (left frame), clamped to the limits.
fn wrist_yaw(q: &[f32; 4], up: Option<Vec3>, limit: (f32, f32)) -> f32 {
    let Some(up) = up else {
        return 0.0_f32.clamp(limit.0, limit.1);
    };
    let forearm = Mat3::from_rotation_y(q[0])
        * Mat3::from_rotation_z(q[1])
        * Mat3::from_rotation_x(q[2])
        * Mat3::from_rotation_z(q[3]);
    let local = forearm.transpose() * up;
    // Rx(wy)·ẑ = (0, −sin wy, cos wy).
    if libm::hypotf(local.y, local.z) < 1e-6 {
        return 0.0_f32.clamp(limit.0, limit.1);
    }
    libm::atan2f(-local.y, local.z).clamp(limit.0, limit.1)
}

/// Analytic inverse kinematics: joints that put the palm at `req.palm` with the lower arm as close
/// as possible to `req.lower_arm_dir`, and WristYaw from `req.hand_up`.
///
/// Returns up to two solutions (different elbow configurations), best direction first, each
/// within the joint limits and checked by [`forward`]; none when the palm is out of reach or no
/// configuration comes within `req.max_dir_error` of the direction. Non-finite input and a zero
/// direction are errors.
///
/// ```
/// use grab_core::joints::Arm;
/// use grab_core::kinematics::{forward, inverse, IkRequest};
/// let q = [0.3, 0.4, -1.0, -0.8, 0.2];
/// let pose = forward(Arm::Left, &q).unwrap();
/// let sols = inverse(Arm::Left, &IkRequest::new(pose.palm, pose.lower_arm_dir)).unwrap();
/// let best = sols[0];
/// assert!(best.palm_error < 1e-4 && best.dir_error < 1e-3);
/// let back = forward(Arm::Left, &best.joints).unwrap();
/// assert!((back.palm - pose.palm).length() < 1e-4);
/// // Far out of reach: no solution, not an error.
/// let far = IkRequest::new(glam::Vec3::new(1.0, 0.0, 0.0), glam::Vec3::X);
/// assert!(inverse(Arm::Left, &far).unwrap().is_empty());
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
    // Solve for the left arm in its shoulder frame; mirror in and out for the right one.
    let (m_in, right) = match arm {
        Arm::Left => (Vec3::ONE, false),
        Arm::Right => (Vec3::new(1.0, -1.0, 1.0), true),
    };
    let p = req.palm * m_in - LEFT_SHOULDER_IN_TORSO;
    let d = req.lower_arm_dir * m_in / n;
    let up = req.hand_up.map(|u| u * m_in);
    let limits = arm_limits(Arm::Left);
    let mut out = IkSolutions::new();
    if p.length() > MAX_PALM_DISTANCE + 1e-3 {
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
        let wy = wrist_yaw(&q4, up, limits[4]);
        let mut joints = [q4[0], q4[1], q4[2], q4[3], wy];
        for (x, lim) in joints.iter_mut().zip(limits) {
            *x = x.clamp(lim.0, lim.1);
        }
        if right {
            joints = [joints[0], -joints[1], -joints[2], -joints[3], -joints[4]];
        }
        // The check by forward kinematics, in the caller's frame.
        let pose = forward_unchecked(arm, &joints);
        let palm_error = (pose.palm - req.palm).length();
        let cos = (pose.lower_arm_dir.dot(req.lower_arm_dir) / n).clamp(-1.0, 1.0);
        let dir_error = libm::acosf(cos);
        if palm_error <= req.max_palm_error && dir_error <= req.max_dir_error {
            let dup = candidates.iter().any(|s| {
                s.joints
                    .iter()
                    .zip(joints.iter())
                    .all(|(a, b)| (a - b).abs() < 1e-3)
            });
            if !dup {
                let _ = candidates.push(IkSolution {
                    joints,
                    palm_error,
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
        assert!((a.palm - b.palm).length() < 1e-6);
        assert!((a.lower_arm_dir - b.lower_arm_dir).length() < 1e-6);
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
        let sols = inverse(Arm::Left, &IkRequest::new(pose.palm, pose.lower_arm_dir)).unwrap();
        assert!(!sols.is_empty());
        assert!(sols[0].palm_error <= 1e-4, "{:?}", sols[0]);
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
            let sols = inverse(arm, &IkRequest::new(pose.palm, pose.lower_arm_dir)).unwrap();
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
            let p = forward_unchecked(Arm::Left, &q).palm - LEFT_SHOULDER_IN_TORSO;
            let limits = arm_limits(Arm::Left);
            let mut solved = 0;
            for branch in 0..4 {
                if let Some((q4, dir)) = palm_branch(p, q[2], branch, &limits) {
                    let fk = forward_unchecked(Arm::Left, &[q4[0], q4[1], q4[2], q4[3], 0.0]);
                    prop_assert!((fk.lower_arm_dir - dir).length() < 1e-5, "{q:?} branch {branch}");
                    prop_assert!((fk.palm - LEFT_SHOULDER_IN_TORSO - p).length() < 1e-4);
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
            let p = pose.palm - LEFT_SHOULDER_IN_TORSO;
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
            let sols = inverse(Arm::Left, &IkRequest::new(pose.palm, pose.lower_arm_dir)).unwrap();
            prop_assert!(!sols.is_empty(), "no solution for {q:?}");
            prop_assert!(sols[0].palm_error <= 1e-4, "{:?}", sols[0]);
            prop_assert!(sols[0].dir_error <= 2e-3, "{:?}", sols[0]);
        }

        #[test]
        fn ik_inverts_fk_right(q in config(Arm::Right)) {
            let pose = forward(Arm::Right, &q).unwrap();
            let sols = inverse(Arm::Right, &IkRequest::new(pose.palm, pose.lower_arm_dir)).unwrap();
            prop_assert!(!sols.is_empty(), "no solution for {q:?}");
            prop_assert!(sols[0].palm_error <= 1e-4, "{:?}", sols[0]);
            prop_assert!(sols[0].dir_error <= 2e-3, "{:?}", sols[0]);
        }

        #[test]
        fn ik_never_panics(p in proptest::array::uniform3(-1.0f32..1.0), d in proptest::array::uniform3(-1.0f32..1.0)) {
            let _ = inverse(Arm::Left, &IkRequest::new(Vec3::from_array(p), Vec3::from_array(d)));
        }
    }
}
