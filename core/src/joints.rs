//! The 25 joints of the NAO in LoLA order, with their position and speed limits.
//!
//! Position limits of the arms and head come from `shared/NAO.md`; those of the legs and all speed
//! limits are the public NAO H25 figures (Aldebaran's joint documentation: no-load motor speeds,
//! rounded down). The hands are normalised: `0 = closed`, `1 = open`.

/// Number of entries of LoLA's per-joint arrays.
pub const JOINT_COUNT: usize = 25;

/// A joint, numbered as in LoLA's 25-entry arrays.
///
/// ```
/// use grab_core::joints::Joint;
/// assert_eq!(Joint::LShoulderPitch as usize, 2);
/// assert_eq!(Joint::RHand.index(), 24);
/// assert_eq!(Joint::from_index(23), Some(Joint::LHand));
/// assert_eq!(Joint::from_index(25), None);
/// ```
#[allow(missing_docs)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Joint {
    HeadYaw = 0,
    HeadPitch,
    LShoulderPitch,
    LShoulderRoll,
    LElbowYaw,
    LElbowRoll,
    LWristYaw,
    LHipYawPitch,
    LHipRoll,
    LHipPitch,
    LKneePitch,
    LAnklePitch,
    LAnkleRoll,
    RHipRoll,
    RHipPitch,
    RKneePitch,
    RAnklePitch,
    RAnkleRoll,
    RShoulderPitch,
    RShoulderRoll,
    RElbowYaw,
    RElbowRoll,
    RWristYaw,
    LHand,
    RHand,
}

/// Every joint in LoLA order.
pub const ALL_JOINTS: [Joint; JOINT_COUNT] = [
    Joint::HeadYaw,
    Joint::HeadPitch,
    Joint::LShoulderPitch,
    Joint::LShoulderRoll,
    Joint::LElbowYaw,
    Joint::LElbowRoll,
    Joint::LWristYaw,
    Joint::LHipYawPitch,
    Joint::LHipRoll,
    Joint::LHipPitch,
    Joint::LKneePitch,
    Joint::LAnklePitch,
    Joint::LAnkleRoll,
    Joint::RHipRoll,
    Joint::RHipPitch,
    Joint::RKneePitch,
    Joint::RAnklePitch,
    Joint::RAnkleRoll,
    Joint::RShoulderPitch,
    Joint::RShoulderRoll,
    Joint::RElbowYaw,
    Joint::RElbowRoll,
    Joint::RWristYaw,
    Joint::LHand,
    Joint::RHand,
];

/// Position limits `(min, max)` in radians (hands: normalised 0..1), LoLA order.
pub const POSITION_LIMITS: [(f32, f32); JOINT_COUNT] = [
    (-2.08567, 2.08567),    // HeadYaw
    (-0.671952, 0.514872),  // HeadPitch
    (-2.08567, 2.08567),    // LShoulderPitch
    (-0.314159, 1.32645),   // LShoulderRoll
    (-2.08567, 2.08567),    // LElbowYaw
    (-1.54462, -0.0349066), // LElbowRoll
    (-1.82387, 1.82387),    // LWristYaw
    (-1.145303, 0.740810),  // LHipYawPitch
    (-0.379472, 0.790477),  // LHipRoll
    (-1.535889, 0.484090),  // LHipPitch
    (-0.092346, 2.112528),  // LKneePitch
    (-1.189516, 0.922747),  // LAnklePitch
    (-0.397880, 0.769001),  // LAnkleRoll
    (-0.790477, 0.379472),  // RHipRoll
    (-1.535889, 0.484090),  // RHipPitch
    (-0.103083, 2.120198),  // RKneePitch
    (-1.186448, 0.932056),  // RAnklePitch
    (-0.768992, 0.397935),  // RAnkleRoll
    (-2.08567, 2.08567),    // RShoulderPitch
    (-1.32645, 0.314159),   // RShoulderRoll
    (-2.08567, 2.08567),    // RElbowYaw
    (0.0349066, 1.54462),   // RElbowRoll
    (-1.82387, 1.82387),    // RWristYaw
    (0.0, 1.0),             // LHand
    (0.0, 1.0),             // RHand
];

/// Maximum speeds in rad/s (hands: full strokes per second), LoLA order.
///
/// The hands take about 0.7 s from fully open to closed on a real NAO.
pub const SPEED_LIMITS: [f32; JOINT_COUNT] = [
    8.26,      // HeadYaw
    7.19,      // HeadPitch
    8.26,      // LShoulderPitch
    7.19,      // LShoulderRoll
    8.26,      // LElbowYaw
    7.19,      // LElbowRoll
    24.6,      // LWristYaw
    4.16,      // LHipYawPitch
    4.16,      // LHipRoll
    6.40,      // LHipPitch
    6.40,      // LKneePitch
    6.40,      // LAnklePitch
    4.16,      // LAnkleRoll
    4.16,      // RHipRoll
    6.40,      // RHipPitch
    6.40,      // RKneePitch
    6.40,      // RAnklePitch
    4.16,      // RAnkleRoll
    8.26,      // RShoulderPitch
    7.19,      // RShoulderRoll
    8.26,      // RElbowYaw
    7.19,      // RElbowRoll
    24.6,      // RWristYaw
    1.0 / 0.7, // LHand
    1.0 / 0.7, // RHand
];

/// The names LoLA and NAOqi use, LoLA order.
pub const JOINT_NAMES: [&str; JOINT_COUNT] = [
    "HeadYaw",
    "HeadPitch",
    "LShoulderPitch",
    "LShoulderRoll",
    "LElbowYaw",
    "LElbowRoll",
    "LWristYaw",
    "LHipYawPitch",
    "LHipRoll",
    "LHipPitch",
    "LKneePitch",
    "LAnklePitch",
    "LAnkleRoll",
    "RHipRoll",
    "RHipPitch",
    "RKneePitch",
    "RAnklePitch",
    "RAnkleRoll",
    "RShoulderPitch",
    "RShoulderRoll",
    "RElbowYaw",
    "RElbowRoll",
    "RWristYaw",
    "LHand",
    "RHand",
];

impl Joint {
    /// Index into LoLA's 25-entry arrays.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The joint at a LoLA index, `None` past the end.
    pub const fn from_index(i: usize) -> Option<Joint> {
        if i < JOINT_COUNT {
            Some(ALL_JOINTS[i])
        } else {
            None
        }
    }

    /// LoLA / NAOqi name.
    pub const fn name(self) -> &'static str {
        JOINT_NAMES[self as usize]
    }

    /// Position limits `(min, max)`.
    pub const fn limits(self) -> (f32, f32) {
        POSITION_LIMITS[self as usize]
    }

    /// Maximum speed (rad/s, hands: strokes/s).
    pub const fn max_speed(self) -> f32 {
        SPEED_LIMITS[self as usize]
    }
}

/// Which arm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Arm {
    /// The robot's left arm (+y in the torso frame).
    Left,
    /// The robot's right arm (−y).
    Right,
}

impl Arm {
    /// The five arm joints: ShoulderPitch, ShoulderRoll, ElbowYaw, ElbowRoll, WristYaw.
    pub const fn joints(self) -> [Joint; 5] {
        match self {
            Arm::Left => [
                Joint::LShoulderPitch,
                Joint::LShoulderRoll,
                Joint::LElbowYaw,
                Joint::LElbowRoll,
                Joint::LWristYaw,
            ],
            Arm::Right => [
                Joint::RShoulderPitch,
                Joint::RShoulderRoll,
                Joint::RElbowYaw,
                Joint::RElbowRoll,
                Joint::RWristYaw,
            ],
        }
    }

    /// The hand joint of this arm.
    pub const fn hand(self) -> Joint {
        match self {
            Arm::Left => Joint::LHand,
            Arm::Right => Joint::RHand,
        }
    }

    /// `+1` for the left arm, `−1` for the right (the sign of y).
    pub const fn sign(self) -> f32 {
        match self {
            Arm::Left => 1.0,
            Arm::Right => -1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_and_names_agree() {
        for (i, j) in ALL_JOINTS.iter().enumerate() {
            assert_eq!(j.index(), i);
            assert_eq!(Joint::from_index(i), Some(*j));
        }
        assert_eq!(Joint::LElbowRoll.name(), "LElbowRoll");
        assert_eq!(Joint::RHand.name(), "RHand");
    }

    #[test]
    fn limits_are_ordered_and_arms_mirror() {
        for (lo, hi) in POSITION_LIMITS {
            assert!(lo < hi);
        }
        for k in 0..5 {
            let (l, r) = (Arm::Left.joints()[k], Arm::Right.joints()[k]);
            let (llo, lhi) = l.limits();
            let (rlo, rhi) = r.limits();
            if k == 1 || k == 3 {
                // Roll joints mirror.
                assert_eq!((llo, lhi), (-rhi, -rlo));
            } else {
                assert_eq!((llo, lhi), (rlo, rhi));
            }
            assert_eq!(l.max_speed(), r.max_speed());
        }
    }
}
