//! Grasp rules and grasp selection (paper IV.C), and the reachability map as the planner's cell space.
//!
//! A rule is a grasp point and a cone of lower-arm directions relative to the object (paper
//! Fig. 5), plus the hand orientation about the forearm it wants. Selection moves each rule by the
//! detected object pose into the standing torso frame and matches it against the map at each
//! shoulder position: the map's cell of the grasp point must hold a direction inside the rule's
//! cone.
//!
//! **Scoring ("best").** Among all (rule, shoulder position) pairs with a match, the one with the
//! smallest score wins:
//! `score = angle(best reachable direction, rule's preferred direction) + posture penalty − 0.001·matches`,
//! where `matches` counts the reachable directions inside the cone (a cell that offers many
//! directions is robust to small pose errors) and the posture penalty (0 for stand, 0.15 rad
//! otherwise) prefers not moving the torso.

use glam::Vec3;

use crate::geometry::Pose;
use crate::geometry::Segment;
use crate::joints::Arm;
use crate::kinematics::arm::{
    hand_axes, inverse, reference_from_palm, shoulder_in_torso, IkRequest,
};
use crate::plan::astar::{AngleLimit, CellSpace, HandModel};
use crate::plan::collision::{finger_hits, Cylinder};
use crate::plan::realise::{realise_at, ArmContext, RealiseParams, Realised};
use crate::reach::map::{CellIndex, ReachMap};
use crate::reach::shoulder::ShoulderPosition;
use crate::reach::spiral::{
    DIRECTIONS, NEAREST_OTHERS, NEAREST_OTHERS_HALF_REACH_SQ, NEAREST_OTHERS_RADIUS_HALF_REACH_SQ,
};

/// One grasp rule, in the object's model frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspRule {
    /// Where the palm point goes.
    pub point: Vec3,
    /// The preferred lower-arm direction (unit).
    pub direction: Vec3,
    /// Half-angle of the cone of accepted directions, rad.
    pub max_angle: f32,
    /// The wanted wrist z axis (palm side up/down), used to set the wrist yaw and to place fingers.
    pub hand_up: Vec3,
}

/// The default rules of our mug (z up, origin at the bottom centre, handle along +x: a "C" in the
/// xz-plane from the wall out to x ≈ 62 mm, z 20–80 mm, handle centre 50 mm up).
///
/// The open NAO hand holds a bar between its two fingers (wrist z ≈ −3 mm) and its thumb (wrist
/// z ≈ −26 mm), just ahead of the palm point. So the hand comes along the handle's outer bar's
/// tangent (±y), the fingers through the handle's loop and the thumb outside it: the palm 20 mm
/// before the handle's plane at the bar (x = 62 mm), the forearm level or coming from 25° above,
/// the wrist's z axis pointing at the mug (−x). Every rule keeps the open fingers clear of the
/// mug's body (radius 37.5 mm): a forearm pointing at the body (radially) would put the
/// fingertips inside it. Two sides, so that any handle orientation has a rule for either arm.
pub const MUG_RULES: [GraspRule; 4] = [
    GraspRule {
        point: Vec3::new(0.062, 0.020, 0.050),
        direction: Vec3::new(0.0, -1.0, 0.0),
        max_angle: 0.5,
        hand_up: Vec3::new(-1.0, 0.0, 0.0),
    },
    GraspRule {
        point: Vec3::new(0.062, -0.020, 0.050),
        direction: Vec3::new(0.0, 1.0, 0.0),
        max_angle: 0.5,
        hand_up: Vec3::new(-1.0, 0.0, 0.0),
    },
    GraspRule {
        point: Vec3::new(0.062, 0.020, 0.050),
        direction: Vec3::new(0.0, -0.906_307_8, -0.422_618_3),
        max_angle: 0.4,
        hand_up: Vec3::new(-1.0, 0.0, 0.0),
    },
    GraspRule {
        point: Vec3::new(0.062, -0.020, 0.050),
        direction: Vec3::new(0.0, 0.906_307_8, -0.422_618_3),
        max_angle: 0.4,
        hand_up: Vec3::new(-1.0, 0.0, 0.0),
    },
];

/// The mug's body as an upright cylinder (model frame: from the origin up `z`), for
/// [`object_obstacle`]: 95 mm tall, 37.5 mm in radius.
pub const MUG_BODY: (f32, f32) = (0.095, 0.0375);

/// Penalty of moving the torso away from standing, rad-equivalent.
pub const POSTURE_PENALTY: f32 = 0.15;

/// A selected grasp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspChoice {
    /// Which rule.
    pub rule: usize,
    /// At which shoulder position.
    pub shoulder: ShoulderPosition,
    /// Palm point (the rule's point), standing torso frame.
    pub palm: Vec3,
    /// The map's reference point that puts the palm there with the lower arm along `direction`
    /// and the hand's z axis toward `hand_up` ([`reference_from_palm`]), standing torso frame:
    /// where the planner's path ends.
    pub reference: Vec3,
    /// The reachable lower-arm direction chosen, standing torso frame.
    pub direction: Vec3,
    /// Angle between it and the rule's preferred direction, rad.
    pub angle: f32,
    /// Reachable directions inside the rule's cone.
    pub matches: u32,
    /// The score (smaller is better).
    pub score: f32,
    /// The wanted wrist z axis, standing torso frame.
    pub hand_up: Vec3,
}

/// The map's best match for one rule at one shoulder position (see the module docs for the
/// score), or `None` if the map's cell of the grasp point holds no direction in the rule's cone.
pub fn match_rule<const CAP: usize>(
    map: &ReachMap<'_, CAP>,
    rule_index: usize,
    rule: &GraspRule,
    object_in_torso: &Pose,
    shoulder: ShoulderPosition,
) -> Option<GraspChoice> {
    let palm = object_in_torso.transform_point(rule.point);
    let wanted = object_in_torso
        .transform_vector(rule.direction)
        .normalize_or_zero();
    if !palm.is_finite() || wanted == Vec3::ZERO || rule.max_angle.is_nan() {
        return None;
    }
    let hand_up = object_in_torso
        .transform_vector(rule.hand_up)
        .normalize_or(Vec3::Z);
    let cos_max = libm::cosf(rule.max_angle);
    let w = map.dir_to_shoulder(wanted, shoulder);
    // The map holds reference points, and the reference point of the palm depends on the lower
    // arm's direction (the hand's z axis lies across it): a direction counts where the cell of
    // its own reference point holds it. The cell of the preferred direction's reference point is
    // tried first; if none of its directions stays in it, the cell the best of them moves to.
    let reference_of = |i: usize| {
        let d = map.direction_in_standing(i, shoulder);
        reference_from_palm(palm, hand_axes(d, hand_up).2)
    };
    let mut at = reference_from_palm(palm, hand_axes(wanted, hand_up).2);
    let mut matches = 0u32;
    let mut top: Option<(usize, f32)> = None;
    for _pass in 0..2 {
        let (cell, set) = map.directions_at(at, shoulder)?;
        let mut moved: Option<(usize, f32)> = None;
        for i in set.iter() {
            let c = DIRECTIONS[i].dot(w);
            if c < cos_max {
                continue;
            }
            if map.cell_of(reference_of(i), shoulder) != Some(cell) {
                if moved.is_none_or(|(_, b)| c > b) {
                    moved = Some((i, c));
                }
                continue;
            }
            matches += 1;
            if top.is_none_or(|(_, b)| c > b) {
                top = Some((i, c));
            }
        }
        match (top, moved) {
            (None, Some((i, _))) => at = reference_of(i),
            _ => break,
        }
    }
    let (index, c) = top?;
    let angle = libm::acosf(c.clamp(-1.0, 1.0));
    let penalty = if shoulder == ShoulderPosition::Stand {
        0.0
    } else {
        POSTURE_PENALTY
    };
    let direction = map.direction_in_standing(index, shoulder);
    Some(GraspChoice {
        rule: rule_index,
        shoulder,
        palm,
        reference: reference_of(index),
        direction,
        angle,
        matches,
        score: angle + penalty - 0.001 * matches as f32,
        hand_up,
    })
}

/// Choose the best grasp for an object at `object_in_torso` (standing torso frame), judged by the
/// map alone (no inverse kinematics; see [`select_reachable_grasp`] for the checked choice).
///
/// Returns `None` when no rule matches at any of the given shoulder positions.
pub fn select_grasp<const CAP: usize>(
    map: &ReachMap<'_, CAP>,
    rules: &[GraspRule],
    object_in_torso: &Pose,
    shoulders: &[ShoulderPosition],
) -> Option<GraspChoice> {
    let mut best: Option<GraspChoice> = None;
    for (ri, rule) in rules.iter().enumerate() {
        for &shoulder in shoulders {
            if let Some(c) = match_rule(map, ri, rule, object_in_torso, shoulder) {
                if best.is_none_or(|b| c.score < b.score) {
                    best = Some(c);
                }
            }
        }
    }
    best
}

/// Rules [`select_reachable_grasp`] looks at (further ones are ignored).
pub const MAX_RULES: usize = 16;

/// A grasp the arm can take: checked by inverse kinematics at the exact grasp point, with the open
/// hand clear of every obstacle, and with a straight final approach along the lower arm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReachableGrasp {
    /// The choice; its `direction` is the lower-arm direction the joints realise and `angle` its
    /// angle to the rule's preferred direction.
    pub choice: GraspChoice,
    /// Arm joints at the grasp, in the torso frame of the choice's shoulder position.
    pub joints: [f32; 5],
    /// The approach: the pre-grasp pose [`GraspCheck::approach`] back along the lower arm, then
    /// the pose halfway to the grasp, both realised (equal to the grasp without an approach).
    pub approach: [Realised; 2],
}

/// What [`select_reachable_grasp`] checks besides reachability.
#[derive(Clone, Copy, Debug)]
pub struct GraspCheck<'a> {
    /// The open hand.
    pub hand_model: &'a HandModel,
    /// Obstacles, standing torso frame.
    pub obstacles: &'a [Cylinder],
    /// Length of the straight final approach, m: the hand slides the last stretch into the grasp
    /// along its lower arm, fingers first (through the handle's loop), so the fingers sweep
    /// nothing but where they end. 0: no approach.
    pub approach: f32,
    /// Tolerances for the approach poses.
    pub realise: RealiseParams,
    /// The wrist's yaw now: the grasp's wrist yaw is chosen continuous with it (see
    /// [`wrist_yaw_toward`]).
    pub wrist_yaw: f32,
}

/// Why [`select_reachable_grasp`] found no grasp.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoGrasp {
    /// No rule's point and cone match the map at the shoulder position.
    NotInMap,
    /// The map matched, but inverse kinematics puts the palm on no matching rule's point with the
    /// lower arm inside its cone (the map's cells are 20 mm wide: a cell is marked when any point
    /// of it is reachable).
    OutOfReach,
    /// Reachable, but the open hand there touches an obstacle.
    Collides,
    /// Reachable and clear, but the straight approach into it is not.
    NoApproach,
}

/// The posture's torso frame from the standing torso frame.
fn torso_from_standing(shoulder: ShoulderPosition) -> Pose {
    shoulder.standing_from_torso().inverse()
}

pub use crate::kinematics::arm::wrist_yaw_toward;
pub use crate::plan::realise::hand_collides;

/// The largest roll of the hand about the forearm away from a rule's `hand_up` that a grasp
/// accepts, rad (0.5 rad, 29°): the hand holds the bar between its fingers and its thumb, which a
/// hand rolled much further does not. Inverse kinematics treats the roll as a preference (it
/// leaves it free when the wrist cannot reach it); this is where it becomes a requirement.
pub const MAX_HAND_ROLL: f32 = 0.5;
/// `cos(MAX_HAND_ROLL)`.
const MIN_ROLL_COS: f32 = 0.877_582_6;

/// Openings at which [`closing_hand_collides`] checks the closing hand (1 open, 0 closed). The
/// fingers curl inward as the hand closes round the handle, and their tips sweep toward the
/// object's body: a grasp whose open hand clears the body can still brush it while closing.
pub const CLOSING_OPENINGS: [f32; 3] = [0.8, 0.6, 0.4];

/// Whether the hand at `joints`, closing through [`CLOSING_OPENINGS`], touches an obstacle
/// (standing torso frame): all eight phalanges of the true hand, each a capsule of
/// `finger_radius`.
pub fn closing_hand_collides(
    arm: Arm,
    joints: &[f32; 5],
    shoulder: ShoulderPosition,
    finger_radius: f32,
    obstacles: &[Cylinder],
) -> bool {
    let standing_from_torso = shoulder.standing_from_torso();
    CLOSING_OPENINGS.iter().any(|&opening| {
        crate::kinematics::arm::fingers(arm, joints, opening)
            .iter()
            .any(|s| {
                let s = Segment {
                    a: standing_from_torso.transform_point(s.a),
                    b: standing_from_torso.transform_point(s.b),
                };
                obstacles.iter().any(|o| finger_hits(&s, finger_radius, o))
            })
    })
}

/// Choose the best grasp the arm can really take at the current shoulder position `shoulder`.
///
/// The map ranks the rules cheaply ([`match_rule`]); then, best score first, inverse kinematics
/// puts the palm exactly on the rule's point with the lower arm as close to the rule's preferred
/// direction as the arm allows (within the cone), and the open hand, its wrist turned toward the
/// rule's hand "up", must be clear of the obstacles (standing torso frame), at the grasp (open and
/// closing, [`closing_hand_collides`]) and at the two approach poses. The first that passes wins. At most [`MAX_RULES`] rules; up to six inverse
/// kinematics calls (~0.1 ms each) per candidate tried.
pub fn select_reachable_grasp<const CAP: usize>(
    map: &ReachMap<'_, CAP>,
    rules: &[GraspRule],
    object_in_torso: &Pose,
    shoulder: ShoulderPosition,
    check: &GraspCheck<'_>,
) -> Result<ReachableGrasp, NoGrasp> {
    let (hand_model, obstacles) = (check.hand_model, check.obstacles);
    let mut candidates: heapless::Vec<GraspChoice, MAX_RULES> = heapless::Vec::new();
    for (ri, rule) in rules.iter().enumerate().take(MAX_RULES) {
        if let Some(c) = match_rule(map, ri, rule, object_in_torso, shoulder) {
            let _ = candidates.push(c);
        }
    }
    // Best score first (insertion sort of at most MAX_RULES).
    for i in 1..candidates.len() {
        let mut j = i;
        while j > 0 && candidates[j].score < candidates[j - 1].score {
            candidates.swap(j, j - 1);
            j -= 1;
        }
    }
    if candidates.is_empty() {
        return Err(NoGrasp::NotInMap);
    }
    let arm = map.arm();
    let to_torso = torso_from_standing(shoulder);
    let mut reason = NoGrasp::OutOfReach;
    for c in candidates.iter() {
        let rule = &rules[c.rule];
        let wanted = object_in_torso.transform_vector(rule.direction);
        let up = to_torso.transform_vector(c.hand_up);
        // The palm exactly on the rule's point, the hand turned toward the rule's "up" (its
        // WristYaw continuous with the wrist's now).
        let req = IkRequest {
            max_dir_error: rule.max_angle,
            hand_up: Some(up),
            wrist_near: check.wrist_yaw,
            ..IkRequest::new(
                to_torso.transform_point(c.palm),
                to_torso.transform_vector(wanted),
            )
        };
        let Ok(sols) = inverse(arm, &req) else {
            continue;
        };
        for s in sols.iter() {
            let fk = crate::kinematics::arm::forward_unchecked(arm, &s.joints);
            let (_, _, wanted_z) = hand_axes(fk.lower_arm_dir, up);
            if fk.hand.rotation.z_axis.dot(wanted_z) < MIN_ROLL_COS {
                // The wrist cannot turn the hand far enough: the bar would not lie between the
                // fingers and the thumb.
                continue;
            }
            if hand_collides(arm, &s.joints, shoulder, hand_model, obstacles)
                || closing_hand_collides(
                    arm,
                    &s.joints,
                    shoulder,
                    hand_model.finger_radius,
                    obstacles,
                )
            {
                reason = NoGrasp::Collides;
                continue;
            }
            let standing_from_torso = shoulder.standing_from_torso();
            let direction = standing_from_torso.transform_vector(fk.lower_arm_dir);
            let reference = standing_from_torso.transform_point(fk.reference);
            let at_grasp = Realised {
                waypoint: crate::plan::spline::Waypoint {
                    reference,
                    dir: direction,
                },
                joints: s.joints,
            };
            let mut approach = [at_grasp; 2];
            if check.approach > 0.0 {
                let ctx = ArmContext {
                    arm,
                    shoulder,
                    hand_up: c.hand_up,
                    wrist_ref: s.joints[4],
                    hand_model,
                    obstacles,
                };
                // From the grasp back: halfway, then the pre-grasp pose.
                let mut prev = s.joints;
                let mut ok = true;
                for (k, back) in [(1, 0.5 * check.approach), (0, check.approach)] {
                    match realise_at(
                        &ctx,
                        reference - direction * back,
                        direction,
                        &prev,
                        &check.realise,
                    ) {
                        Some(r) => {
                            approach[k] = r;
                            prev = r.joints;
                        }
                        None => {
                            ok = false;
                            break;
                        }
                    }
                }
                if !ok {
                    reason = NoGrasp::NoApproach;
                    continue;
                }
            }
            let penalty = c.score - c.angle + 0.001 * c.matches as f32;
            return Ok(ReachableGrasp {
                choice: GraspChoice {
                    direction,
                    reference,
                    angle: s.dir_error,
                    score: s.dir_error + penalty - 0.001 * c.matches as f32,
                    ..*c
                },
                joints: s.joints,
                approach,
            });
        }
    }
    Err(reason)
}

/// The reachability map at one shoulder position as the planner's cell space (standing torso frame).
pub struct MapSpace<'m, 'a, const CAP: usize> {
    map: &'m ReachMap<'a, CAP>,
    shoulder: ShoulderPosition,
    standing_from_map: Pose,
}

impl<'m, 'a, const CAP: usize> MapSpace<'m, 'a, CAP> {
    /// The map seen from `shoulder`.
    pub fn new(map: &'m ReachMap<'a, CAP>, shoulder: ShoulderPosition) -> Self {
        let standing_from_torso = shoulder.standing_from_torso();
        let torso_from_map = Pose::from_translation(shoulder_in_torso(map.arm()));
        MapSpace {
            map,
            shoulder,
            standing_from_map: standing_from_torso.compose(&torso_from_map),
        }
    }
}

impl<const CAP: usize> CellSpace for MapSpace<'_, '_, CAP> {
    fn dims(&self) -> [u32; 3] {
        self.map.geometry().cells
    }

    #[inline]
    fn center(&self, cell: [u32; 3]) -> Vec3 {
        let c = CellIndex {
            i: cell[0],
            j: cell[1],
            k: cell[2],
        };
        self.standing_from_map
            .transform_point(self.map.geometry().cell_centre(c))
    }

    fn cell_of(&self, p: Vec3) -> Option<[u32; 3]> {
        self.map.cell_of(p, self.shoulder).map(|c| [c.i, c.j, c.k])
    }

    fn nearest_direction(&self, cell: [u32; 3], wanted: Vec3, max_angle: f32) -> Option<Vec3> {
        self.nearest_direction_hinted(cell, wanted, max_angle, u32::MAX)
            .map(|(d, _)| d)
    }

    fn grid(&self) -> Option<(Vec3, [Vec3; 3])> {
        let r = self.standing_from_map.rotation;
        let s = self.map.geometry().cell_size;
        Some((
            self.center([0, 0, 0]),
            [r.x_axis * s, r.y_axis * s, r.z_axis * s],
        ))
    }

    /// The index is the spiral's ([`DIRECTIONS`]). A hint in the set and within `max_angle` (or,
    /// for a hint not in the set, its nearest neighbour in the set) bounds the answer's chord: if
    /// the hint's list of nearest directions ([`NEAREST_OTHERS`]) reaches twice as far, only the
    /// set's members in it are tried; otherwise the walk starts with that chord as the bound. A
    /// good hint leaves few directions to try.
    fn nearest_direction_hinted(
        &self,
        cell: [u32; 3],
        wanted: Vec3,
        max_angle: f32,
        hint: u32,
    ) -> Option<(Vec3, u32)> {
        self.nearest_direction_limited(cell, wanted, &AngleLimit::new(max_angle), hint)
    }

    fn nearest_direction_limited(
        &self,
        cell: [u32; 3],
        wanted: Vec3,
        limit: &AngleLimit,
        hint: u32,
    ) -> Option<(Vec3, u32)> {
        let set = self.map.cell(CellIndex {
            i: cell[0],
            j: cell[1],
            k: cell[2],
        });
        let w = self.standing_from_map.rotation.transpose() * wanted;
        // A unit `wanted` (as the planner passes) stays unit to rounding under the rotation: its
        // square root and division are skipped (dots then differ by at most 1e-6 relative, well
        // inside the walks' margins).
        let w = if (w.length_squared() - 1.0).abs() <= 1e-6 {
            w
        } else {
            w.normalize_or_zero()
        };
        if w == Vec3::ZERO || set.is_empty() || limit.angle().is_nan() {
            return None;
        }
        // The spiral's heights grow with the index: walk out from the wanted height over the
        // set's members only (word-wise bit scans skip the absent directions), always taking the
        // side whose next member is nearer in height; a direction whose height differs by more
        // than the chord to the best so far (at first, the chord of `max_angle`) cannot be
        // nearer, so the walk stops there.
        const N: usize = crate::reach::spiral::DIRECTION_COUNT;
        let cos_max = limit.cos();
        let mut best: Option<usize> = None;
        let mut best_dot = cos_max;
        let h = hint as usize;
        if set.contains(h) {
            let d = DIRECTIONS[h].dot(w);
            if d >= best_dot {
                best_dot = d;
                best = Some(h);
            }
        } else if let Some(list) = NEAREST_OTHERS.get(h) {
            // A hint not in the set: its nearest neighbour in the set, if near enough, instead.
            if let Some(&j) = list.iter().find(|&&j| set.contains(j as usize)) {
                let d = DIRECTIONS[j as usize].dot(w);
                if d >= best_dot {
                    best_dot = d;
                    best = Some(j as usize);
                }
            }
        }
        if let Some(s) = best {
            // Any member nearer to `w` than `s` (chord c) lies within 2c of `s` (triangle
            // inequality): when `s`'s list holds every direction that near, the answer is `s` or
            // one of the set's members in it. With a margin, "within 2c + 1e-4", compared as
            // `c²` against precomputed squares (no square root on this path).
            let c2 = (2.0 - 2.0 * best_dot).max(0.0);
            if c2 < NEAREST_OTHERS_RADIUS_HALF_REACH_SQ[s] {
                // The list is nearest first: only its prefix within that reach of `s` can hold
                // a member nearer to `w` (a member farther from `s` is at least as far from `w`
                // as `s`; the 1e-4 covers the f32 dots many times over, since a member is at
                // ≥ 0.08 from `s`). The answer is the one the scan of every listed member in
                // index order finds: the largest dot, `s` on a tie with it, else the lowest
                // index.
                let mut b = s;
                for (&j, &stop) in NEAREST_OTHERS[s]
                    .iter()
                    .zip(&NEAREST_OTHERS_HALF_REACH_SQ[s])
                {
                    if c2 <= stop {
                        break; // this member and all after it lie at ≥ 2c + 1e-4 from `s`
                    }
                    let j = j as usize;
                    if set.contains(j) {
                        let d = DIRECTIONS[j].dot(w);
                        if d > best_dot || (d == best_dot && b != s && j < b) {
                            best_dot = d;
                            b = j;
                        }
                    }
                }
                return Some((self.standing_from_map.rotation * DIRECTIONS[b], b as u32));
            }
        }
        let start = (((w.z + 1.0) * 0.5 * (N - 1) as f32 + 0.5) as usize).min(N - 1);
        let mut bound = 2.0 - 2.0 * best_dot + 1e-6;
        if let Some(mut b) = best {
            // A hint was accepted: the band of heights it leaves (|Δz| below its chord) is
            // narrow, so scan the set's members in it in index order, word by word, narrowing
            // the band's top as better members turn up. Heights are `−1 + 2k/(N−1)`; the index
            // range is widened by one for rounding (members outside the band fail the dot test).
            let to_index = |z: f32| (z + 1.0) * 0.5 * (N - 1) as f32;
            let reach = libm::sqrtf(bound);
            let lo = (to_index(w.z - reach) as isize - 1).max(0) as usize;
            let mut hi = ((to_index(w.z + reach) + 1.0) as usize + 1).min(N - 1);
            let mut word = lo >> 6;
            let mut bits = set.0[word] & (u64::MAX << (lo & 63));
            loop {
                while bits == 0 {
                    word += 1;
                    if word > hi >> 6 {
                        return Some((self.standing_from_map.rotation * DIRECTIONS[b], b as u32));
                    }
                    bits = set.0[word];
                }
                let i = word * 64 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                if i > hi {
                    return Some((self.standing_from_map.rotation * DIRECTIONS[b], b as u32));
                }
                let d = DIRECTIONS[i].dot(w);
                if d > best_dot {
                    best_dot = d;
                    b = i;
                    let reach = libm::sqrtf(2.0 - 2.0 * best_dot + 1e-6);
                    hi = hi.min((to_index(w.z + reach) + 1.0) as usize + 1);
                }
            }
        }
        let mut up = set.next_at_or_above(start);
        let mut down = start.checked_sub(1).and_then(|i| set.prev_at_or_below(i));
        let gap = |i: Option<usize>| {
            i.map_or(f32::INFINITY, |i| {
                let dz = DIRECTIONS[i].z - w.z;
                dz * dz
            })
        };
        let (mut gap_up, mut gap_down) = (gap(up), gap(down));
        loop {
            let take_up = gap_up <= gap_down;
            let (i, g) = match (take_up, up, down) {
                (true, Some(i), _) => (i, gap_up),
                (false, _, Some(i)) => (i, gap_down),
                _ => break,
            };
            if g > bound {
                break;
            }
            let d = DIRECTIONS[i].dot(w);
            if d > best_dot || (best.is_none() && d >= best_dot) {
                best_dot = d;
                best = Some(i);
                bound = 2.0 - 2.0 * best_dot + 1e-6;
            }
            if take_up {
                up = set.next_at_or_above(i + 1);
                gap_up = gap(up);
            } else {
                down = i.checked_sub(1).and_then(|j| set.prev_at_or_below(j));
                gap_down = gap(down);
            }
        }
        best.map(|i| (self.standing_from_map.rotation * DIRECTIONS[i], i as u32))
    }
}

/// The NAO's inverse kinematics as the trajectory follower's [`ArmSolver`]: the solution nearest
/// the current joints, with the wrist turned toward `hand_up`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NaoArmSolver {
    /// The wanted wrist z axis (torso frame), or `None` for WristYaw = 0.
    pub hand_up: Option<Vec3>,
    /// Largest accepted lower-arm direction error, rad.
    pub max_dir_error: f32,
}

impl Default for NaoArmSolver {
    /// No wanted hand orientation; any direction error (the nearest is taken). The map is discrete (20 mm cells, 512
    /// directions): a waypoint's direction is realisable somewhere in its cell, not always exactly
    /// at the cell centre, so reference points are honoured exactly and directions as closely as
    /// the arm allows.
    fn default() -> Self {
        NaoArmSolver {
            hand_up: None,
            max_dir_error: core::f32::consts::PI,
        }
    }
}

impl crate::plan::trajectory::ArmSolver for NaoArmSolver {
    fn solve(
        &self,
        arm: crate::joints::Arm,
        target: &crate::plan::spline::Waypoint,
        near: &[f32; 5],
    ) -> Option<[f32; 5]> {
        let req = crate::kinematics::arm::ReferenceIkRequest {
            hand_up: self.hand_up,
            max_dir_error: self.max_dir_error,
            ..crate::kinematics::arm::ReferenceIkRequest::new(target.reference, target.dir)
        };
        let sols = crate::kinematics::arm::inverse_reference(arm, &req).ok()?;
        let dist = |q: &[f32; 5]| q.iter().zip(near).map(|(a, b)| (a - b).abs()).sum::<f32>();
        sols.iter()
            .map(|s| s.joints)
            .min_by(|a, b| dist(a).total_cmp(&dist(b)))
    }
}

/// The legs as planner obstacles (standing torso frame): a cylinder from each hip joint
/// (0, ±0.050, −0.085) down the thigh and tibia (100 + 102.9 mm), 35 mm in radius.
pub fn leg_obstacles() -> [crate::plan::collision::Cylinder; 2] {
    let leg = |y: f32| crate::plan::collision::Cylinder {
        axis: crate::plan::collision::Segment {
            a: Vec3::new(0.0, y, -0.085),
            b: Vec3::new(0.0, y, -0.085 - 0.2029),
        },
        radius: 0.035,
    };
    [leg(0.05), leg(-0.05)]
}

/// An upright cylindrical obstacle for an object: its up axis from the model origin, `height`
/// long, `radius` wide, placed by `object_in_torso`.
pub fn object_obstacle(
    object_in_torso: &Pose,
    up_in_model: Vec3,
    height: f32,
    radius: f32,
) -> crate::plan::collision::Cylinder {
    crate::plan::collision::Cylinder {
        axis: crate::plan::collision::Segment {
            a: object_in_torso.translation,
            b: object_in_torso.transform_point(up_in_model * height),
        },
        radius,
    }
}
