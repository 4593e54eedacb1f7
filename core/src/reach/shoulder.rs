//! Shoulder positions: torso postures relative to the standing robot (paper Fig. 4 right).
//!
//! The reachability map lives in the shoulder's frame, so a query for a point given in the standing
//! torso frame first moves it into the torso frame of the posture. Each posture is a rigid
//! `standing_from_torso` pose, a plausible whole-body posture of the NAO rather than a measured one:
//!
//! * **stand** — the reference: the torso frame of the upright robot (identity).
//! * **sit** — a deep crouch: the torso 0.10 m lower (knees and hips bent), pitched 0.2 rad forward
//!   about the hip centre.
//! * **lean-left** / **lean-right** — the torso rolled 0.25 rad (~14°, within the hip roll limits of
//!   0.38 rad) to the robot's left / right about the hip centre (0, 0, −0.085).

use glam::{Mat3, Vec3};

use crate::geometry::Pose;

/// The hip centre in the torso frame: the pivot of leaning.
pub const HIP_CENTRE: Vec3 = Vec3::new(0.0, 0.0, -0.085);
/// How far sitting lowers the torso, metres.
pub const SIT_DROP: f32 = 0.10;
/// How far sitting pitches the torso forward, rad.
pub const SIT_PITCH: f32 = 0.2;
/// How far leaning rolls the torso, rad.
pub const LEAN_ROLL: f32 = 0.25;

/// A torso posture that moves the shoulders.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ShoulderPosition {
    /// Upright (the reference frame of all queries).
    Stand,
    /// Crouched: lower and tilted forward.
    Sit,
    /// Torso rolled to the robot's left.
    LeanLeft,
    /// Torso rolled to the robot's right.
    LeanRight,
}

impl ShoulderPosition {
    /// All four, in the order of the contract's names.
    pub const ALL: [ShoulderPosition; 4] = [
        ShoulderPosition::Stand,
        ShoulderPosition::Sit,
        ShoulderPosition::LeanLeft,
        ShoulderPosition::LeanRight,
    ];

    /// The contract's name: `stand`, `sit`, `lean-left`, `lean-right`.
    pub const fn name(self) -> &'static str {
        match self {
            ShoulderPosition::Stand => "stand",
            ShoulderPosition::Sit => "sit",
            ShoulderPosition::LeanLeft => "lean-left",
            ShoulderPosition::LeanRight => "lean-right",
        }
    }

    /// Parse a contract name.
    ///
    /// ```
    /// use grab_core::reach::ShoulderPosition;
    /// assert_eq!(ShoulderPosition::from_name("lean-left"), Some(ShoulderPosition::LeanLeft));
    /// assert_eq!(ShoulderPosition::from_name("squat"), None);
    /// ```
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// `standing_from_torso`: where the torso of this posture is in the standing torso frame.
    pub fn standing_from_torso(self) -> Pose {
        let about_hip = |r: Mat3, drop: f32| {
            // Rotate about the hip centre, then lower.
            Pose::new(r, HIP_CENTRE - r * HIP_CENTRE - Vec3::new(0.0, 0.0, drop))
        };
        match self {
            ShoulderPosition::Stand => Pose::IDENTITY,
            ShoulderPosition::Sit => about_hip(Mat3::from_rotation_y(SIT_PITCH), SIT_DROP),
            // Rx(−a) tips the torso's z axis toward +y (left).
            ShoulderPosition::LeanLeft => about_hip(Mat3::from_rotation_x(-LEAN_ROLL), 0.0),
            ShoulderPosition::LeanRight => about_hip(Mat3::from_rotation_x(LEAN_ROLL), 0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn postures_move_the_shoulders_as_named() {
        let shoulder = Vec3::new(0.0, 0.098, 0.1);
        let at = |p: ShoulderPosition| p.standing_from_torso().transform_point(shoulder);
        assert_eq!(at(ShoulderPosition::Stand), shoulder);
        assert!(at(ShoulderPosition::Sit).z < shoulder.z - 0.09);
        assert!(at(ShoulderPosition::Sit).x > shoulder.x);
        assert!(at(ShoulderPosition::LeanLeft).y > shoulder.y + 0.02);
        assert!(at(ShoulderPosition::LeanRight).y < shoulder.y - 0.02);
        for p in ShoulderPosition::ALL {
            assert!(p.standing_from_torso().is_valid(1e-6));
            assert_eq!(ShoulderPosition::from_name(p.name()), Some(p));
            // The hip centre stays put when leaning.
            if matches!(p, ShoulderPosition::LeanLeft | ShoulderPosition::LeanRight) {
                let h = p.standing_from_torso().transform_point(HIP_CENTRE);
                assert!((h - HIP_CENTRE).length() < 1e-6);
            }
        }
    }
}
