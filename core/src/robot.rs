//! What a robot reports and what it is told: joint states and joint commands.
//!
//! Both are plain fixed-size arrays in LoLA's 25-joint order (see [`crate::joints`]), so they
//! cross the hardware boundary without conversion or allocation.

use crate::joints::{Arm, Joint, JOINT_COUNT, POSITION_LIMITS};
use crate::time::Instant;

/// The newest measured state of all joints.
///
/// ```
/// use grab_core::robot::JointState;
/// use grab_core::joints::Joint;
/// let s = JointState::zeroed();
/// assert_eq!(s.position[Joint::HeadYaw as usize], 0.0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointState {
    /// When the robot measured this state.
    pub time: Instant,
    /// Measured positions, rad (hands: 0 = closed, 1 = open).
    pub position: [f32; JOINT_COUNT],
    /// Current stiffness, 0..1.
    pub stiffness: [f32; JOINT_COUNT],
    /// Motor temperatures, °C.
    pub temperature: [f32; JOINT_COUNT],
    /// Motor currents, A.
    pub current: [f32; JOINT_COUNT],
    /// LoLA's touch sensors and buttons (1 = pressed), in LoLA's order: [`TOUCH_CHEST`] first.
    pub touch: [f32; TOUCH_COUNT],
}

/// Number of LoLA touch sensors and buttons.
pub const TOUCH_COUNT: usize = 14;
/// Index of the chest button in [`JointState::touch`].
pub const TOUCH_CHEST: usize = 0;

impl JointState {
    /// All zeros at time 0.
    pub const fn zeroed() -> Self {
        JointState {
            time: Instant::ZERO,
            position: [0.0; JOINT_COUNT],
            stiffness: [0.0; JOINT_COUNT],
            temperature: [0.0; JOINT_COUNT],
            current: [0.0; JOINT_COUNT],
            touch: [0.0; TOUCH_COUNT],
        }
    }

    /// Whether the chest button is pressed.
    pub fn chest_button(&self) -> bool {
        self.touch[TOUCH_CHEST] > 0.5
    }

    /// The five arm angles (ShoulderPitch, ShoulderRoll, ElbowYaw, ElbowRoll, WristYaw).
    pub fn arm(&self, arm: Arm) -> [f32; 5] {
        arm.joints().map(|j| self.position[j.index()])
    }

    /// Position of one joint.
    pub fn get(&self, joint: Joint) -> f32 {
        self.position[joint.index()]
    }
}

/// A command for all joints.
///
/// ```
/// use grab_core::robot::{JointCommand, JointState};
/// use grab_core::joints::{Arm, Joint};
/// let state = JointState::zeroed();
/// let mut cmd = JointCommand::hold(&state, 0.8);
/// cmd.set_hand(Arm::Left, 1.0);
/// assert_eq!(cmd.position[Joint::LHand as usize], 1.0);
/// assert_eq!(cmd.stiffness[Joint::HeadYaw as usize], 0.8);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointCommand {
    /// Target positions, rad (hands: 0 = closed, 1 = open).
    pub position: [f32; JOINT_COUNT],
    /// Stiffness, 0..1.
    pub stiffness: [f32; JOINT_COUNT],
}

impl JointCommand {
    /// Zero positions, zero stiffness (limp).
    pub const fn zeroed() -> Self {
        JointCommand {
            position: [0.0; JOINT_COUNT],
            stiffness: [0.0; JOINT_COUNT],
        }
    }

    /// Hold the measured positions at the given stiffness.
    pub fn hold(state: &JointState, stiffness: f32) -> Self {
        JointCommand {
            position: state.position,
            stiffness: [stiffness; JOINT_COUNT],
        }
    }

    /// Hold the measured posture at the measured stiffness (what a late controller answers with).
    pub fn hold_measured(state: &JointState) -> Self {
        JointCommand {
            position: state.position,
            stiffness: state.stiffness,
        }
    }

    /// Set the five arm angles.
    pub fn set_arm(&mut self, arm: Arm, angles: [f32; 5]) {
        for (j, a) in arm.joints().iter().zip(angles) {
            self.position[j.index()] = a;
        }
    }

    /// The five arm angles.
    pub fn arm(&self, arm: Arm) -> [f32; 5] {
        arm.joints().map(|j| self.position[j.index()])
    }

    /// Set a hand opening (0 = closed, 1 = open), clamped to 0..1.
    pub fn set_hand(&mut self, arm: Arm, opening: f32) {
        let v = if opening.is_nan() {
            0.0
        } else {
            opening.clamp(0.0, 1.0)
        };
        self.position[arm.hand().index()] = v;
    }

    /// Whether every position is finite and within its joint's limits, and every stiffness in 0..1.
    pub fn is_within_limits(&self) -> bool {
        self.position
            .iter()
            .zip(POSITION_LIMITS.iter())
            .all(|(p, (lo, hi))| p.is_finite() && *p >= *lo && *p <= *hi)
            && self.stiffness.iter().all(|s| (0.0..=1.0).contains(s))
    }
}
