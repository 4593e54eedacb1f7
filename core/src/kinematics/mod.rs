//! Kinematics of the NAO: the arms (forward and analytic inverse) and the head-to-camera chain.
//!
//! All numbers come from `shared/NAO.md`. Frames: the torso frame has x forward, y left, z up;
//! camera frames are OpenCV's (x right, y down, z forward).

pub mod arm;
pub mod head;

pub use arm::{
    fingers, forward, inverse, inverse_reference, ArmPose, IkRequest, IkSolution, IkSolutions,
    ReferenceIkRequest,
};
pub use head::{head_cameras, EyeMount, HeadCameras};

/// Why a kinematics function refused its input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KinematicsError {
    /// An input value is NaN or infinite.
    NonFinite,
    /// A direction vector is (close to) zero.
    ZeroDirection,
    /// Joint `index` (0-based within the chain's joints) lies outside its position limits.
    OutOfLimits {
        /// Which joint of the chain (arm: 0 = ShoulderPitch … 4 = WristYaw; head: 0 = yaw, 1 = pitch).
        index: usize,
    },
}

impl core::fmt::Display for KinematicsError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            KinematicsError::NonFinite => f.write_str("input is not finite"),
            KinematicsError::ZeroDirection => f.write_str("direction vector is zero"),
            KinematicsError::OutOfLimits { index } => {
                write!(f, "joint {index} of the chain is outside its limits")
            }
        }
    }
}

/// Angles a little past a limit (by at most this much, radians) still count as inside: values that
/// were printed and read back, or clamped in f32, must not be rejected.
pub const LIMIT_TOLERANCE: f32 = 1e-4;
