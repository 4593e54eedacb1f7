//! Rigid poses, pinhole cameras and the stereo rig.
//!
//! Conventions (see DESIGN.md): metres and radians; camera frames are OpenCV's (x right, y down,
//! z forward) with pixel centres at integer coordinates; a pose `a_from_b` maps points of frame B
//! into frame A: `p_a = R·p_b + t`.

use glam::{Mat3, Vec2, Vec3};

/// A rigid transform `a_from_b`: rotation then translation.
///
/// ```
/// use grab_core::geometry::Pose;
/// use glam::{Mat3, Vec3};
/// let a_from_b = Pose::new(Mat3::from_rotation_z(core::f32::consts::FRAC_PI_2), Vec3::new(1.0, 0.0, 0.0));
/// let p = a_from_b.transform_point(Vec3::X);
/// assert!((p - Vec3::new(1.0, 1.0, 0.0)).length() < 1e-6);
/// let back = a_from_b.inverse().transform_point(p);
/// assert!((back - Vec3::X).length() < 1e-6);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation (columns are B's axes expressed in A).
    pub rotation: Mat3,
    /// B's origin expressed in A.
    pub translation: Vec3,
}

impl Pose {
    /// The identity.
    pub const IDENTITY: Pose = Pose {
        rotation: Mat3::IDENTITY,
        translation: Vec3::ZERO,
    };

    /// A pose from a rotation and a translation.
    pub const fn new(rotation: Mat3, translation: Vec3) -> Self {
        Pose {
            rotation,
            translation,
        }
    }

    /// A pure translation.
    pub const fn from_translation(translation: Vec3) -> Self {
        Pose {
            rotation: Mat3::IDENTITY,
            translation,
        }
    }

    /// From a row-major 3×3 rotation (as in the JSON contracts) and a translation.
    pub fn from_rows(rows: [[f32; 3]; 3], translation: [f32; 3]) -> Self {
        Pose {
            rotation: Mat3::from_cols_array_2d(&rows).transpose(),
            translation: Vec3::from_array(translation),
        }
    }

    /// The rotation as row-major rows (for the JSON contracts).
    pub fn rotation_rows(&self) -> [[f32; 3]; 3] {
        self.rotation.transpose().to_cols_array_2d()
    }

    /// `p_a = R·p_b + t`.
    #[inline]
    pub fn transform_point(&self, p: Vec3) -> Vec3 {
        self.rotation * p + self.translation
    }

    /// `R·v` (directions do not translate).
    #[inline]
    pub fn transform_vector(&self, v: Vec3) -> Vec3 {
        self.rotation * v
    }

    /// `b_from_a`.
    pub fn inverse(&self) -> Pose {
        let rt = self.rotation.transpose();
        Pose {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// `self ∘ other`: with `self = a_from_b` and `other = b_from_c`, gives `a_from_c`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// Whether every entry is finite and the rotation is orthonormal within `tol`.
    pub fn is_valid(&self, tol: f32) -> bool {
        let r = self.rotation;
        let finite =
            r.to_cols_array().iter().all(|x| x.is_finite()) && self.translation.is_finite();
        finite
            && (r.transpose() * r - Mat3::IDENTITY)
                .to_cols_array()
                .iter()
                .all(|e| e.abs() <= tol)
            && (r.determinant() - 1.0).abs() <= tol * 3.0
    }
}

/// A line segment from `a` to `b` (a finger phalanx, a cylinder's axis).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Start.
    pub a: Vec3,
    /// End.
    pub b: Vec3,
}

/// Pinhole intrinsics without distortion, in pixels.
///
/// ```
/// use grab_core::geometry::Intrinsics;
/// use glam::Vec3;
/// let k = Intrinsics { width: 640, height: 480, fx: 543.6, fy: 543.6, cx: 319.5, cy: 239.5 };
/// let px = k.project(Vec3::new(0.0, 0.0, 1.0)).unwrap();
/// assert_eq!((px.x, px.y), (319.5, 239.5));
/// assert!(k.project(Vec3::new(0.0, 0.0, -1.0)).is_none());
/// let ray = k.ray(px);
/// assert!((ray - Vec3::Z).length() < 1e-6);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length in x, pixels.
    pub fx: f32,
    /// Focal length in y, pixels.
    pub fy: f32,
    /// Principal point x.
    pub cx: f32,
    /// Principal point y.
    pub cy: f32,
}

/// Why a calibration was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CalibrationError {
    /// Width or height is zero.
    ZeroSize,
    /// A focal length is not a positive finite number.
    BadFocalLength,
    /// The principal point is not finite.
    BadPrincipalPoint,
    /// `right_from_left` is not a rigid transform.
    BadExtrinsics,
    /// The up direction is zero or not finite.
    BadUp,
}

impl core::fmt::Display for CalibrationError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            CalibrationError::ZeroSize => "image width or height is zero",
            CalibrationError::BadFocalLength => "focal lengths must be positive and finite",
            CalibrationError::BadPrincipalPoint => "principal point must be finite",
            CalibrationError::BadExtrinsics => {
                "right_from_left is not a rotation and a finite translation"
            }
            CalibrationError::BadUp => "up direction must be finite and non-zero",
        })
    }
}

impl Intrinsics {
    /// Validate.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        if self.width == 0 || self.height == 0 {
            return Err(CalibrationError::ZeroSize);
        }
        if !(self.fx.is_finite() && self.fy.is_finite() && self.fx > 0.0 && self.fy > 0.0) {
            return Err(CalibrationError::BadFocalLength);
        }
        if !(self.cx.is_finite() && self.cy.is_finite()) {
            return Err(CalibrationError::BadPrincipalPoint);
        }
        Ok(())
    }

    /// Project a point in the camera frame; `None` behind (or too close to) the camera.
    #[inline]
    pub fn project(&self, p: Vec3) -> Option<Vec2> {
        if p.z <= 1e-6 {
            return None;
        }
        let iz = 1.0 / p.z;
        Some(Vec2::new(
            self.fx * p.x * iz + self.cx,
            self.fy * p.y * iz + self.cy,
        ))
    }

    /// The unit viewing ray through a pixel.
    pub fn ray(&self, px: Vec2) -> Vec3 {
        Vec3::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy, 1.0).normalize()
    }

    /// Whether a pixel lies inside the image (pixel centres at integers, so `[-0.5, w-0.5)`).
    pub fn contains(&self, px: Vec2) -> bool {
        px.x >= -0.5
            && px.y >= -0.5
            && px.x < self.width as f32 - 0.5
            && px.y < self.height as f32 - 0.5
    }
}

/// A calibrated stereo pair (the contract's calibration file).
///
/// ```
/// use grab_core::geometry::{Intrinsics, Pose, StereoRig};
/// use glam::Vec3;
/// let k = Intrinsics { width: 640, height: 480, fx: 543.6, fy: 543.6, cx: 319.5, cy: 239.5 };
/// let rig = StereoRig::new_checked(k, k, Pose::from_translation(Vec3::new(-0.06, 0.0, 0.0)), Vec3::new(0.0, -0.8, 0.6)).unwrap();
/// // A point 0.3 m ahead of the left camera is 0.06 m to the left in the right camera.
/// let p_right = rig.right_from_left.transform_point(Vec3::new(0.0, 0.0, 0.3));
/// assert!((p_right.x + 0.06).abs() < 1e-6);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoRig {
    /// Left camera intrinsics.
    pub left: Intrinsics,
    /// Right camera intrinsics.
    pub right: Intrinsics,
    /// Maps points of the left camera frame into the right camera frame.
    pub right_from_left: Pose,
    /// The world's up direction in the left camera frame (unit).
    pub up_in_left: Vec3,
}

impl StereoRig {
    /// Validate and normalise the up direction.
    pub fn new_checked(
        left: Intrinsics,
        right: Intrinsics,
        right_from_left: Pose,
        up_in_left: Vec3,
    ) -> Result<Self, CalibrationError> {
        left.validate()?;
        right.validate()?;
        if !right_from_left.is_valid(1e-3) {
            return Err(CalibrationError::BadExtrinsics);
        }
        let n = up_in_left.length();
        if !(n.is_finite() && n > 1e-9) {
            return Err(CalibrationError::BadUp);
        }
        Ok(StereoRig {
            left,
            right,
            right_from_left,
            up_in_left: up_in_left / n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip() {
        let rows = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        let p = Pose::from_rows(rows, [1.0, 2.0, 3.0]);
        assert_eq!(p.rotation_rows(), rows);
        // Row-major: the first row maps x' = -y.
        let q = p.transform_point(Vec3::new(0.0, 1.0, 0.0));
        assert!((q - Vec3::new(0.0, 2.0, 3.0)).length() < 1e-6);
        assert!(p.is_valid(1e-6));
    }

    #[test]
    fn bad_calibrations_are_rejected() {
        let k = Intrinsics {
            width: 640,
            height: 480,
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
        };
        let id = Pose::IDENTITY;
        assert_eq!(
            StereoRig::new_checked(Intrinsics { fx: 0.0, ..k }, k, id, Vec3::Y).err(),
            Some(CalibrationError::BadFocalLength)
        );
        assert_eq!(
            StereoRig::new_checked(Intrinsics { width: 0, ..k }, k, id, Vec3::Y).err(),
            Some(CalibrationError::ZeroSize)
        );
        assert_eq!(
            StereoRig::new_checked(k, k, id, Vec3::ZERO).err(),
            Some(CalibrationError::BadUp)
        );
        let skewed = Pose::new(Mat3::from_diagonal(Vec3::new(2.0, 1.0, 1.0)), Vec3::ZERO);
        assert_eq!(
            StereoRig::new_checked(k, k, skewed, Vec3::Y).err(),
            Some(CalibrationError::BadExtrinsics)
        );
        assert_eq!(
            StereoRig::new_checked(k, Intrinsics { cx: f32::NAN, ..k }, id, Vec3::Y).err(),
            Some(CalibrationError::BadPrincipalPoint)
        );
    }
}
