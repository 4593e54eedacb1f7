//! The head-to-camera chain of the stereo head.
//!
//! torso → HeadYaw (about z, at (0, 0, 0.1265)) → HeadPitch (about y) → the eye cameras. The paper's
//! stereo head mounts two parallel cameras in the eye holes; until calibrated they are assumed at
//! (0.056, ±0.030, 0.045) in the head frame, looking along the head's x axis (NAO.md). Camera frames
//! are OpenCV's: x right (head −y), y down (head −z), z forward (head x).

use glam::{Mat3, Vec3};

use super::{KinematicsError, LIMIT_TOLERANCE};
use crate::geometry::Pose;
use crate::joints::Joint;

/// The HeadYaw joint in the torso frame.
pub const HEAD_YAW_IN_TORSO: Vec3 = Vec3::new(0.0, 0.0, 0.1265);

/// `head_from_camera` rotation of a camera looking along head x, OpenCV axes.
pub const HEAD_FROM_OPENCV: Mat3 = Mat3::from_cols(
    Vec3::new(0.0, -1.0, 0.0),
    Vec3::new(0.0, 0.0, -1.0),
    Vec3::new(1.0, 0.0, 0.0),
);

/// Where the two cameras sit in the head frame (after HeadPitch).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EyeMount {
    /// `head_from_left_camera`.
    pub left: Pose,
    /// `head_from_right_camera`.
    pub right: Pose,
}

impl EyeMount {
    /// The default until calibrated: eyes at (0.056, ±0.030, 0.045), both looking along head x
    /// (baseline 60 mm).
    pub const DEFAULT: EyeMount = EyeMount {
        left: Pose::new(HEAD_FROM_OPENCV, Vec3::new(0.056, 0.030, 0.045)),
        right: Pose::new(HEAD_FROM_OPENCV, Vec3::new(0.056, -0.030, 0.045)),
    };
}

impl Default for EyeMount {
    fn default() -> Self {
        EyeMount::DEFAULT
    }
}

/// The stereo cameras for one head posture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeadCameras {
    /// `torso_from_left_camera`.
    pub left_cam_in_torso: Pose,
    /// `torso_from_right_camera`.
    pub right_cam_in_torso: Pose,
    /// Maps points of the left camera frame into the right camera frame (calibration contract).
    pub right_from_left: Pose,
}

impl HeadCameras {
    /// A direction given in the torso frame (for example the world's up from the IMU; `Vec3::Z` for
    /// an upright torso), expressed in the left camera frame and normalised: the calibration
    /// contract's `up_in_left`. Zero or non-finite input gives `None`.
    pub fn up_in_left(&self, up_in_torso: Vec3) -> Option<Vec3> {
        let n = up_in_torso.length();
        if !(n.is_finite() && n > 1e-9) {
            return None;
        }
        Some(self.left_cam_in_torso.rotation.transpose() * (up_in_torso / n))
    }
}

/// The head-to-camera chain: camera poses in the torso frame for a head posture.
///
/// Rejects non-finite angles and angles outside the head's limits (`index` 0 = yaw, 1 = pitch).
///
/// ```
/// use grab_core::kinematics::{head_cameras, EyeMount};
/// use glam::Vec3;
/// let cams = head_cameras(0.0, 0.0, &EyeMount::DEFAULT).unwrap();
/// // The right camera is 60 mm to the right of the left one: x = −0.06 in the right frame.
/// let t = cams.right_from_left.translation;
/// assert!((t - Vec3::new(-0.06, 0.0, 0.0)).length() < 1e-6);
/// // Looking straight ahead, up is −y (image up) in the camera.
/// assert!((cams.up_in_left(Vec3::Z).unwrap() - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-6);
/// ```
pub fn head_cameras(
    yaw: f32,
    pitch: f32,
    mount: &EyeMount,
) -> Result<HeadCameras, KinematicsError> {
    if !(yaw.is_finite() && pitch.is_finite()) {
        return Err(KinematicsError::NonFinite);
    }
    for (index, (x, j)) in [(yaw, Joint::HeadYaw), (pitch, Joint::HeadPitch)]
        .into_iter()
        .enumerate()
    {
        let (lo, hi) = j.limits();
        if x < lo - LIMIT_TOLERANCE || x > hi + LIMIT_TOLERANCE {
            return Err(KinematicsError::OutOfLimits { index });
        }
    }
    let torso_from_head = Pose::new(
        Mat3::from_rotation_z(yaw) * Mat3::from_rotation_y(pitch),
        HEAD_YAW_IN_TORSO,
    );
    let left = torso_from_head.compose(&mount.left);
    let right = torso_from_head.compose(&mount.right);
    Ok(HeadCameras {
        left_cam_in_torso: left,
        right_cam_in_torso: right,
        right_from_left: right.inverse().compose(&left),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_axes_follow_the_head() {
        let cams = head_cameras(0.5, 0.3, &EyeMount::DEFAULT).unwrap();
        let r = cams.left_cam_in_torso.rotation;
        // Optical axis = head x after yaw then pitch: pitching down (positive) looks down.
        let head_x = Mat3::from_rotation_z(0.5) * Mat3::from_rotation_y(0.3) * Vec3::X;
        assert!((r.z_axis - head_x).length() < 1e-6);
        assert!(r.z_axis.z < 0.0);
        assert!(cams.left_cam_in_torso.is_valid(1e-5));
        // The baseline does not depend on the head posture.
        assert!((cams.right_from_left.translation.length() - 0.06).abs() < 1e-6);
        let up = cams.up_in_left(Vec3::Z).unwrap();
        // Looking down, the world up points back out of the image (negative z) and to image-up.
        assert!((up.length() - 1.0).abs() < 1e-6 && up.y < 0.0 && up.z < 0.0);
    }

    #[test]
    fn bad_head_input_is_an_error() {
        let m = EyeMount::DEFAULT;
        assert_eq!(
            head_cameras(f32::NAN, 0.0, &m).err(),
            Some(KinematicsError::NonFinite)
        );
        assert_eq!(
            head_cameras(0.0, 1.0, &m).err(),
            Some(KinematicsError::OutOfLimits { index: 1 })
        );
        assert_eq!(
            head_cameras(-3.0, 0.0, &m).err(),
            Some(KinematicsError::OutOfLimits { index: 0 })
        );
        let cams = head_cameras(0.0, 0.0, &m).unwrap();
        assert!(cams.up_in_left(Vec3::ZERO).is_none());
    }
}
