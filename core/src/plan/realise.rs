//! Making planned waypoints realisable by the arm.
//!
//! The planner's waypoints are cell centres with one of the cell's map directions. The map marks a
//! direction when *some* configuration puts the palm *somewhere* in the 20 mm cell with its lower arm
//! in that direction's bin, so the pair (centre, direction) is not always reachable: near the edge
//! of the workspace the centre can lie out of reach, and elsewhere the arm may only come within a
//! few degrees of the direction. [`realise`] checks a waypoint by inverse kinematics and returns the
//! nearest pose the arm really takes — the palm at the centre (or, failing that, nudged toward the
//! shoulder, where reach is larger) and the lower arm where the joints put it, within
//! [`RealiseParams::max_dir_error`] of the planned direction — with the open hand clear of the
//! obstacles and no large joint jump from the previous waypoint (a jump means the arm would have to
//! change elbow configuration between two waypoints, which the trajectory cannot follow).
//!
//! Inverse kinematics costs about 0.1 ms, so results are kept in a [`RealiseCache`] keyed by cell
//! and planned direction: re-planning every frame mostly meets the same cells again.

use glam::Vec3;

use super::astar::HandModel;
use super::collision::Cylinder;
use super::spline::Waypoint;
use crate::geometry::Pose;
use crate::joints::Arm;
use crate::kinematics::arm::{
    inverse_reference, wrist_yaw_toward, ReferenceIkRequest, MAX_REFERENCE_DISTANCE,
};
use crate::reach::ShoulderPosition;

/// Tolerances of [`realise`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RealiseParams {
    /// Largest angle between the planned and the realised lower-arm direction, rad.
    pub max_dir_error: f32,
    /// Largest change of any of the four position joints from the previous waypoint, rad.
    pub max_joint_jump: f32,
    /// How far the second palm candidate moves from the cell centre toward the shoulder, m.
    pub nudge: f32,
    /// How far inside full stretch ([`MAX_REFERENCE_DISTANCE`] from the shoulder) a planned waypoint
    /// must be, m.
    pub stretch_margin: f32,
}

impl Default for RealiseParams {
    /// 15°, 0.8 rad, 7 mm (about a third of a 20 mm cell), 5 mm.
    fn default() -> Self {
        RealiseParams {
            max_dir_error: 15f32.to_radians(),
            max_joint_jump: 0.8,
            nudge: 0.007,
            stretch_margin: 0.005,
        }
    }
}

/// The arm, its posture and what its hand must not touch.
#[derive(Clone, Copy, Debug)]
pub struct ArmContext<'a> {
    /// Which arm.
    pub arm: Arm,
    /// The torso posture the joints are for.
    pub shoulder: ShoulderPosition,
    /// The wanted wrist z axis, standing torso frame.
    pub hand_up: Vec3,
    /// The WristYaw the wanted orientation is unwrapped toward (see
    /// [`crate::kinematics::arm::wrist_yaw_toward`]): the grasp's, so that the whole path turns the wrist
    /// the same way round as the grasp.
    pub wrist_ref: f32,
    /// The open hand.
    pub hand_model: &'a HandModel,
    /// Obstacles, standing torso frame.
    pub obstacles: &'a [Cylinder],
}

/// A realisable waypoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Realised {
    /// Palm and lower-arm direction the joints give, standing torso frame.
    pub waypoint: Waypoint,
    /// The arm joints, torso frame of the posture.
    pub joints: [f32; 5],
}

/// Position-joint solutions at one palm candidate.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Candidate {
    tried: bool,
    count: u8,
    joints: [[f32; 4]; 2],
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Entry {
    used: bool,
    cell: u32,
    dir: [u32; 3],
    candidates: [Candidate; 2],
}

/// Entries of a [`RealiseCache`].
pub const CACHE_ENTRIES: usize = 512;

/// Inverse-kinematics results per (cell, planned direction), direct-mapped, for one map at one
/// posture (clear it when either changes; [`crate::plan::session::PlanSession`] does).
#[derive(Clone, Debug)]
pub struct RealiseCache {
    entries: [Entry; CACHE_ENTRIES],
    ik_calls: u32,
}

impl Default for RealiseCache {
    fn default() -> Self {
        Self::new()
    }
}

impl RealiseCache {
    /// Empty.
    pub const fn new() -> Self {
        const E: Entry = Entry {
            used: false,
            cell: 0,
            dir: [0; 3],
            candidates: [Candidate {
                tried: false,
                count: 0,
                joints: [[0.0; 4]; 2],
            }; 2],
        };
        RealiseCache {
            entries: [E; CACHE_ENTRIES],
            ik_calls: 0,
        }
    }

    /// Forget every result (the call counter runs on).
    pub fn clear(&mut self) {
        for e in self.entries.iter_mut() {
            e.used = false;
        }
    }

    /// Inverse-kinematics calls made so far (wrapping).
    pub fn ik_calls(&self) -> u32 {
        self.ik_calls
    }

    fn entry(&mut self, cell: u32, dir: Vec3) -> &mut Entry {
        let bits = dir.to_array().map(f32::to_bits);
        let h = cell
            .wrapping_mul(0x9E37_79B9)
            .wrapping_add(bits[0] ^ bits[1].rotate_left(11) ^ bits[2].rotate_left(22));
        let e = &mut self.entries[(h >> 7) as usize % CACHE_ENTRIES];
        if !(e.used && e.cell == cell && e.dir == bits) {
            *e = Entry {
                used: true,
                cell,
                dir: bits,
                ..Entry::default()
            };
        }
        e
    }
}

/// Whether the open hand of the arm at `joints` (torso frame of `shoulder`) touches one of the
/// `obstacles` (standing torso frame), by forward kinematics.
pub fn hand_collides(
    arm: Arm,
    joints: &[f32; 5],
    shoulder: ShoulderPosition,
    hand_model: &HandModel,
    obstacles: &[Cylinder],
) -> bool {
    let fk = crate::kinematics::arm::forward_unchecked(arm, joints);
    let hand = shoulder.standing_from_torso().compose(&fk.hand);
    hand_model.collides_at(&hand, obstacles)
}

/// The largest change of the four position joints between `a` and `b` (WristYaw, which moves
/// neither palm nor direction, left out), rad.
pub(crate) fn max_jump(a: &[f32; 5], b: &[f32; 5]) -> f32 {
    (0..4).map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max)
}

/// Realise a pose without the cache: one inverse-kinematics call at exactly `palm` (standing
/// torso frame), the lower arm within the tolerance of `dir`, the solution nearest `prev` that
/// passes the joint-jump and finger checks.
pub fn realise_at(
    ctx: &ArmContext<'_>,
    reference: Vec3,
    dir: Vec3,
    prev: &[f32; 5],
    params: &RealiseParams,
) -> Option<Realised> {
    if !(reference.is_finite() && dir.is_finite()) || dir.length_squared() < 1e-12 {
        return None;
    }
    let standing_from_torso = ctx.shoulder.standing_from_torso();
    let to_torso: Pose = standing_from_torso.inverse();
    let req = ReferenceIkRequest {
        max_dir_error: params.max_dir_error,
        ..ReferenceIkRequest::new(
            to_torso.transform_point(reference),
            to_torso.transform_vector(dir),
        )
    };
    let sols = inverse_reference(ctx.arm, &req).ok()?;
    let mut cand = Candidate {
        tried: true,
        ..Candidate::default()
    };
    for s in sols.iter().take(2) {
        let j = s.joints;
        cand.joints[cand.count as usize] = [j[0], j[1], j[2], j[3]];
        cand.count += 1;
    }
    pick(
        &cand,
        ctx,
        prev,
        params,
        &standing_from_torso,
        &to_torso,
        None,
    )
}

/// The candidate's solution nearest `prev` that passes the checks, its WristYaw `wrist` if given,
/// else toward the hand's "up".
fn pick(
    cand: &Candidate,
    ctx: &ArmContext<'_>,
    prev: &[f32; 5],
    params: &RealiseParams,
    standing_from_torso: &Pose,
    to_torso: &Pose,
    wrist: Option<f32>,
) -> Option<Realised> {
    let up = to_torso.transform_vector(ctx.hand_up);
    let mut order = [0usize, 1];
    if cand.count == 2 {
        let d = |q: &[f32; 4]| (0..4).map(|i| (q[i] - prev[i]).abs()).sum::<f32>();
        if d(&cand.joints[1]) < d(&cand.joints[0]) {
            order = [1, 0];
        }
    }
    for &i in order.iter().take(cand.count as usize) {
        let q4 = cand.joints[i];
        let mut q = [q4[0], q4[1], q4[2], q4[3], 0.0];
        q[4] = match wrist {
            Some(w) => w,
            None => wrist_yaw_toward(ctx.arm, &q, up, ctx.wrist_ref),
        };
        if max_jump(&q, prev) > params.max_joint_jump
            || hand_collides(ctx.arm, &q, ctx.shoulder, ctx.hand_model, ctx.obstacles)
        {
            continue;
        }
        let fk = crate::kinematics::arm::forward_unchecked(ctx.arm, &q);
        return Some(Realised {
            waypoint: Waypoint {
                reference: standing_from_torso.transform_point(fk.reference),
                dir: standing_from_torso.transform_vector(fk.lower_arm_dir),
            },
            joints: q,
        });
    }
    None
}

/// Realise the waypoint planned at `palm` (the centre of cell `cell`, any id unique within the map)
/// with direction `dir` (both standing torso frame), coming from joints `prev`; `None` if neither
/// palm candidate gives a pose within the tolerances.
pub fn realise(
    cache: &mut RealiseCache,
    ctx: &ArmContext<'_>,
    cell: u32,
    reference: Vec3,
    dir: Vec3,
    prev: &[f32; 5],
    params: &RealiseParams,
) -> Option<Realised> {
    if !(reference.is_finite() && dir.is_finite()) || dir.length_squared() < 1e-12 {
        return None;
    }
    let standing_from_torso = ctx.shoulder.standing_from_torso();
    let to_torso: Pose = standing_from_torso.inverse();
    let shoulder =
        standing_from_torso.transform_point(crate::kinematics::arm::shoulder_in_torso(ctx.arm));
    let inward = (shoulder - reference).normalize_or_zero() * params.nudge;
    let dir_torso = to_torso.transform_vector(dir);
    let mut calls = 0;
    let entry = cache.entry(cell, dir);
    let mut found = None;
    for (k, at) in [reference, reference + inward].into_iter().enumerate() {
        let cand = &mut entry.candidates[k];
        if !cand.tried {
            cand.tried = true;
            calls += 1;
            let at_torso = to_torso.transform_point(at);
            // Keep clear of full stretch, where the arm is singular and the spline between two
            // waypoints can leave the workspace.
            let stretch = (at_torso - crate::kinematics::arm::shoulder_in_torso(ctx.arm)).length();
            let req = ReferenceIkRequest {
                max_dir_error: params.max_dir_error,
                ..ReferenceIkRequest::new(at_torso, dir_torso)
            };
            if stretch <= MAX_REFERENCE_DISTANCE - params.stretch_margin {
                if let Ok(sols) = inverse_reference(ctx.arm, &req) {
                    for s in sols.iter().take(2) {
                        let j = s.joints;
                        cand.joints[cand.count as usize] = [j[0], j[1], j[2], j[3]];
                        cand.count += 1;
                    }
                }
            }
        }
        found = pick(
            cand,
            ctx,
            prev,
            params,
            &standing_from_torso,
            &to_torso,
            None,
        );
        if found.is_some() {
            break;
        }
    }
    cache.ik_calls = cache.ik_calls.wrapping_add(calls);
    found
}

/// Entries of a [`SampleCache`].
pub const SAMPLE_ENTRIES: usize = 256;

/// Inverse-kinematics results of path samples, keyed by a hash of the waypoints that shape the
/// sample's segment and the sample's place in it (direct-mapped).
#[derive(Clone, Debug)]
pub struct SampleCache {
    keys: [u64; SAMPLE_ENTRIES],
    values: [Candidate; SAMPLE_ENTRIES],
    ik_calls: u32,
}

impl Default for SampleCache {
    fn default() -> Self {
        Self::new()
    }
}

impl SampleCache {
    /// Empty.
    pub const fn new() -> Self {
        SampleCache {
            keys: [0; SAMPLE_ENTRIES],
            values: [Candidate {
                tried: false,
                count: 0,
                joints: [[0.0; 4]; 2],
            }; SAMPLE_ENTRIES],
            ik_calls: 0,
        }
    }

    /// Forget every result (the call counter runs on).
    pub fn clear(&mut self) {
        self.keys = [0; SAMPLE_ENTRIES];
        for v in self.values.iter_mut() {
            v.tried = false;
        }
    }

    /// Inverse-kinematics calls made so far (wrapping).
    pub fn ik_calls(&self) -> u32 {
        self.ik_calls
    }
}

/// A 64-bit FNV-1a hash of waypoints and a sample parameter: the key of a [`SampleCache`] entry.
pub fn sample_key(waypoints: &[Waypoint], s: f32) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: f32| {
        for b in x.to_bits().to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for w in waypoints {
        for x in w.reference.to_array().into_iter().chain(w.dir.to_array()) {
            eat(x);
        }
    }
    eat(s);
    h | 1 // never 0, the empty key
}

/// Check one sample of a path as the follower will meet it: inverse kinematics at the sample's
/// palm (moved toward the shoulder by the first of `pulls` that reaches, away where negative)
/// with its lower arm as close as the arm allows to the sample's direction, the solution nearest `near` (the joints of
/// the sample before) within the joint-jump limit, the open hand — its wrist at `wrist` —
/// clear; not the other solution, which the follower would not switch to. Returns the joints.
pub fn check_sample(
    cache: &mut SampleCache,
    ctx: &ArmContext<'_>,
    key: u64,
    sample: &Waypoint,
    near: &[f32; 5],
    wrist: f32,
    pulls: &[f32],
    params: &RealiseParams,
) -> Option<[f32; 5]> {
    let standing_from_torso = ctx.shoulder.standing_from_torso();
    let to_torso: Pose = standing_from_torso.inverse();
    let mut cand = sample_candidates(cache, ctx, key, sample, pulls);
    // The follower stays on the solution branch nearest its joints: only that one counts (the
    // other may be clear where the follower's is not; a proptest case collided so).
    if cand.count == 2 {
        let d = |q: &[f32; 4]| (0..4).map(|i| (q[i] - near[i]).abs()).sum::<f32>();
        if d(&cand.joints[1]) < d(&cand.joints[0]) {
            cand.joints[0] = cand.joints[1];
        }
        cand.count = 1;
    }
    pick(
        &cand,
        ctx,
        near,
        params,
        &standing_from_torso,
        &to_torso,
        Some(wrist),
    )
    .map(|r| r.joints)
}

/// The inverse-kinematics solutions of a sample (cached under `key`): at the palm, or pulled
/// toward the shoulder (away where negative) by the first of `pulls` that has any.
fn sample_candidates(
    cache: &mut SampleCache,
    ctx: &ArmContext<'_>,
    key: u64,
    sample: &Waypoint,
    pulls: &[f32],
) -> Candidate {
    let to_torso: Pose = ctx.shoulder.standing_from_torso().inverse();
    let slot = (key >> 40) as usize % SAMPLE_ENTRIES;
    if cache.keys[slot] != key || !cache.values[slot].tried {
        cache.keys[slot] = key;
        let mut cand = Candidate {
            tried: true,
            ..Candidate::default()
        };
        let reference = to_torso.transform_point(sample.reference);
        let dir = to_torso.transform_vector(sample.dir);
        let inward =
            (crate::kinematics::arm::shoulder_in_torso(ctx.arm) - reference).normalize_or_zero();
        for &pull in core::iter::once(&0.0).chain(pulls.iter()) {
            cache.ik_calls = cache.ik_calls.wrapping_add(1);
            let req = ReferenceIkRequest {
                max_dir_error: core::f32::consts::PI,
                ..ReferenceIkRequest::new(reference + inward * pull, dir)
            };
            if let Ok(sols) = inverse_reference(ctx.arm, &req) {
                if !sols.is_empty() {
                    for s in sols.iter().take(2) {
                        let j = s.joints;
                        cand.joints[cand.count as usize] = [j[0], j[1], j[2], j[3]];
                        cand.count += 1;
                    }
                    break;
                }
            }
        }
        cache.values[slot] = cand;
    }
    cache.values[slot]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::arm::forward;

    #[test]
    fn a_reachable_pose_is_kept_and_cached() {
        let hand = HandModel::nao_open();
        let ctx = ArmContext {
            arm: Arm::Left,
            shoulder: ShoulderPosition::Stand,
            hand_up: Vec3::Z,
            wrist_ref: 0.0,
            hand_model: &hand,
            obstacles: &[],
        };
        let q = [0.3, 0.2, -1.0, -0.9, 0.0];
        let fk = forward(Arm::Left, &q).unwrap();
        let mut cache = RealiseCache::new();
        let p = RealiseParams::default();
        let r = realise(&mut cache, &ctx, 7, fk.reference, fk.lower_arm_dir, &q, &p).unwrap();
        assert!((r.waypoint.reference - fk.reference).length() < 1e-3);
        assert!(r.waypoint.dir.dot(fk.lower_arm_dir) > 0.999);
        assert!(max_jump(&r.joints, &q) < 1e-2);
        let calls = cache.ik_calls();
        assert_eq!(calls, 1);
        let again = realise(&mut cache, &ctx, 7, fk.reference, fk.lower_arm_dir, &q, &p).unwrap();
        assert_eq!(again, r);
        assert_eq!(
            cache.ik_calls(),
            calls,
            "the second call is served from the cache"
        );
        // A joint jump from far away is refused.
        let far = [-1.5, 1.2, 1.5, -0.1, 0.0];
        assert!(realise(
            &mut cache,
            &ctx,
            7,
            fk.reference,
            fk.lower_arm_dir,
            &far,
            &p
        )
        .is_none());
        // Out of reach and bad input are refused.
        let out = Vec3::new(0.5, 0.0, 0.0);
        assert!(realise(&mut cache, &ctx, 8, out, Vec3::X, &q, &p).is_none());
        assert!(realise(&mut cache, &ctx, 9, Vec3::NAN, Vec3::X, &q, &p).is_none());
        assert!(realise(&mut cache, &ctx, 9, fk.reference, Vec3::ZERO, &q, &p).is_none());
    }

    #[test]
    fn a_pose_whose_fingers_touch_an_obstacle_is_refused() {
        let hand = HandModel::nao_open();
        let q = [0.3, 0.2, -1.0, -0.9, 0.0];
        let fk = forward(Arm::Left, &q).unwrap();
        let tip = fk.reference + fk.lower_arm_dir * 0.03;
        let obstacles = [Cylinder::upright(tip - Vec3::Z * 0.1, 0.2, 0.02)];
        let ctx = ArmContext {
            arm: Arm::Left,
            shoulder: ShoulderPosition::Stand,
            hand_up: Vec3::Z,
            wrist_ref: 0.0,
            hand_model: &hand,
            obstacles: &obstacles,
        };
        let mut cache = RealiseCache::new();
        let p = RealiseParams::default();
        assert!(realise(&mut cache, &ctx, 1, fk.reference, fk.lower_arm_dir, &q, &p).is_none());
    }
}
