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
use crate::kinematics::arm::shoulder_in_torso;
use crate::plan::astar::CellSpace;
use crate::reach::map::{CellIndex, ReachMap};
use crate::reach::shoulder::ShoulderPosition;
use crate::reach::spiral::DIRECTIONS;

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

/// The default rules of our mug (z up, origin at the bottom centre, handle along +x, handle centre
/// about 52 mm out and 50 mm up): the palm at the handle, the forearm coming from outside the
/// handle toward the mug — level, or from slightly above or below.
pub const MUG_RULES: [GraspRule; 3] = [
    GraspRule {
        point: Vec3::new(0.056, 0.0, 0.050),
        direction: Vec3::new(-1.0, 0.0, 0.0),
        max_angle: 0.6,
        hand_up: Vec3::Z,
    },
    GraspRule {
        point: Vec3::new(0.056, 0.0, 0.050),
        direction: Vec3::new(-0.906, 0.0, -0.423),
        max_angle: 0.5,
        hand_up: Vec3::Z,
    },
    GraspRule {
        point: Vec3::new(0.056, 0.0, 0.050),
        direction: Vec3::new(-0.906, 0.0, 0.423),
        max_angle: 0.5,
        hand_up: Vec3::Z,
    },
];

/// Penalty of moving the torso away from standing, rad-equivalent.
pub const POSTURE_PENALTY: f32 = 0.15;

/// A selected grasp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspChoice {
    /// Which rule.
    pub rule: usize,
    /// At which shoulder position.
    pub shoulder: ShoulderPosition,
    /// Palm point, standing torso frame.
    pub palm: Vec3,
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

/// Choose the best grasp for an object at `object_in_torso` (standing torso frame).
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
        let palm = object_in_torso.transform_point(rule.point);
        let wanted = object_in_torso
            .transform_vector(rule.direction)
            .normalize_or_zero();
        if !palm.is_finite() || wanted == Vec3::ZERO {
            continue;
        }
        let cos_max = libm::cosf(rule.max_angle);
        for &shoulder in shoulders {
            let Some((_, set)) = map.directions_at(palm, shoulder) else {
                continue;
            };
            let w = map.dir_to_shoulder(wanted, shoulder);
            let mut matches = 0u32;
            let mut top: Option<(usize, f32)> = None;
            for i in set.iter() {
                let c = DIRECTIONS[i].dot(w);
                if c >= cos_max {
                    matches += 1;
                    if top.is_none_or(|(_, b)| c > b) {
                        top = Some((i, c));
                    }
                }
            }
            let Some((index, c)) = top else { continue };
            let angle = libm::acosf(c.clamp(-1.0, 1.0));
            let penalty = if shoulder == ShoulderPosition::Stand {
                0.0
            } else {
                POSTURE_PENALTY
            };
            let score = angle + penalty - 0.001 * matches as f32;
            if best.is_none_or(|b| score < b.score) {
                best = Some(GraspChoice {
                    rule: ri,
                    shoulder,
                    palm,
                    direction: map.direction_in_standing(index, shoulder),
                    angle,
                    matches,
                    score,
                    hand_up: object_in_torso
                        .transform_vector(rule.hand_up)
                        .normalize_or(Vec3::Z),
                });
            }
        }
    }
    best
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
        let set = self.map.cell(CellIndex {
            i: cell[0],
            j: cell[1],
            k: cell[2],
        });
        let w = self.standing_from_map.rotation.transpose() * wanted;
        let mut top: Option<(usize, f32)> = None;
        for i in set.iter() {
            let c = DIRECTIONS[i].dot(w);
            if top.is_none_or(|(_, b)| c > b) {
                top = Some((i, c));
            }
        }
        let (i, c) = top?;
        (c >= libm::cosf(max_angle)).then(|| self.standing_from_map.rotation * DIRECTIONS[i])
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
    /// at the cell centre, so palm points are honoured exactly and directions as closely as the arm allows.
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
        let req = crate::kinematics::arm::IkRequest {
            hand_up: self.hand_up,
            max_dir_error: self.max_dir_error,
            ..crate::kinematics::arm::IkRequest::new(target.palm, target.dir)
        };
        let sols = crate::kinematics::arm::inverse(arm, &req).ok()?;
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
