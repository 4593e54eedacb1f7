//! Pose changes the optimizer makes: image shifts as rotations about the camera, depth along the
//! viewing ray, and rotations about object-aligned axes through the object's origin.

use glam::{Mat3, Quat, Vec2, Vec3};

use crate::geometry::{Intrinsics, Pose};

/// Move the object so that its origin's image moves by `(dx, dy)` pixels in camera `k`, by rotating
/// it about the camera centre (the paper's approximation of an image translation).
///
/// ```
/// use grab_core::detect::pose_ops::shift_in_image;
/// use grab_core::geometry::{Intrinsics, Pose};
/// use glam::Vec3;
/// let k = Intrinsics { width: 640, height: 480, fx: 500.0, fy: 500.0, cx: 320.0, cy: 240.0 };
/// let p = Pose::from_translation(Vec3::new(0.0, 0.0, 0.3));
/// let q = shift_in_image(&p, &k, 10.0, -5.0);
/// let px = k.project(q.translation).unwrap();
/// assert!((px.x - 330.0).abs() < 1e-3 && (px.y - 235.0).abs() < 1e-3);
/// assert!((q.translation.length() - 0.3).abs() < 1e-6); // distance kept
/// ```
pub fn shift_in_image(pose: &Pose, k: &Intrinsics, dx: f32, dy: f32) -> Pose {
    let c = pose.translation;
    let Some(px) = k.project(c) else { return *pose };
    let from = c.normalize_or(Vec3::Z);
    let to = k.ray(px + Vec2::new(dx, dy));
    let r = Mat3::from_quat(Quat::from_rotation_arc(from, to));
    Pose::new(r * pose.rotation, r * c)
}

/// Move the object by `dz` metres along its viewing ray (away from the camera for `dz > 0`).
pub fn move_along_ray(pose: &Pose, dz: f32) -> Pose {
    let c = pose.translation;
    let n = c.length();
    if n.is_nan() || n <= 1e-6 {
        return *pose;
    }
    Pose::new(pose.rotation, c * ((n + dz).max(0.01) / n))
}

/// Rotate the object by `angle` about `axis` (camera frame, unit) through its own origin.
pub fn rotate_about_origin(pose: &Pose, axis: Vec3, angle: f32) -> Pose {
    let r = Mat3::from_axis_angle(axis, angle);
    Pose::new(r * pose.rotation, pose.translation)
}

/// The three object-aligned rotation axes in the camera frame: the object's up axis (its
/// symmetry axis), a tilt axis perpendicular to up and the viewing ray, and a second tilt axis
/// perpendicular to both.
pub fn object_axes(pose: &Pose, up_in_model: Vec3) -> [Vec3; 3] {
    let up = (pose.rotation * up_in_model).normalize_or(Vec3::NEG_Y);
    let view = pose.translation.normalize_or(Vec3::Z);
    let mut t1 = up.cross(view);
    if t1.length_squared() < 1e-8 {
        t1 = up.any_orthonormal_vector();
    }
    let t1 = t1.normalize();
    let t2 = t1.cross(up).normalize();
    [up, t1, t2]
}

/// A pose whose model up axis points along `up_in_camera`, with its origin at `position`, turned
/// by `yaw` about up from a fixed reference (the model's own x axis projected on the horizontal).
pub fn upright_pose(up_in_model: Vec3, up_in_camera: Vec3, position: Vec3, yaw: f32) -> Pose {
    let align = Mat3::from_quat(Quat::from_rotation_arc(
        up_in_model.normalize_or(Vec3::Z),
        up_in_camera.normalize_or(Vec3::NEG_Y),
    ));
    let spin = Mat3::from_axis_angle(up_in_camera.normalize_or(Vec3::NEG_Y), yaw);
    Pose::new(spin * align, position)
}

/// Angle between two rotations, rad.
pub fn rotation_angle_between(a: &Mat3, b: &Mat3) -> f32 {
    let r = a.transpose() * *b;
    let c = ((r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0) * 0.5).clamp(-1.0, 1.0);
    libm::acosf(c)
}

/// How far an estimated pose is from the true one, split as a grasp cares about it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseErrors {
    /// Distance between the two origins, m.
    pub translation: f32,
    /// Angle between the two up axes, rad.
    pub up: f32,
    /// Turn about the true up axis between the two (the model's x axes projected on the plane
    /// perpendicular to up), rad in −π..π.
    pub about_up: f32,
}

/// The errors of `estimate` against `truth` for an object whose up axis is `up_in_model`.
///
/// ```
/// use grab_core::detect::pose_ops::{pose_errors, upright_pose};
/// use glam::Vec3;
/// let up = Vec3::new(0.0, -1.0, 0.0);
/// let a = upright_pose(Vec3::Z, up, Vec3::new(0.0, 0.0, 0.3), 0.0);
/// let b = upright_pose(Vec3::Z, up, Vec3::new(0.003, 0.0, 0.3), 0.2);
/// let e = pose_errors(&a, &b, Vec3::Z);
/// assert!((e.translation - 0.003).abs() < 1e-6);
/// assert!(e.up < 1e-3);
/// assert!((e.about_up.abs() - 0.2).abs() < 1e-4);
/// ```
pub fn pose_errors(truth: &Pose, estimate: &Pose, up_in_model: Vec3) -> PoseErrors {
    let up_m = up_in_model.normalize_or(Vec3::Z);
    let (ut, ue) = (truth.rotation * up_m, estimate.rotation * up_m);
    let up = libm::acosf(ut.dot(ue).clamp(-1.0, 1.0));
    // A model axis perpendicular to up, projected on the true up's plane in both poses.
    let side = up_m.any_orthonormal_vector();
    let side = if up_m.dot(Vec3::X).abs() < 0.9 {
        (Vec3::X - up_m * up_m.dot(Vec3::X)).normalize()
    } else {
        side
    };
    let (xt, xe) = (truth.rotation * side, estimate.rotation * side);
    let (pt, pe) = (xt - ut * xt.dot(ut), xe - ut * xe.dot(ut));
    let about_up = libm::atan2f(pt.cross(pe).dot(ut), pt.dot(pe));
    PoseErrors {
        translation: (truth.translation - estimate.translation).length(),
        up,
        about_up,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_are_orthonormal_and_ops_keep_rigidity() {
        let p = upright_pose(
            Vec3::Z,
            Vec3::new(0.0, -0.8, 0.6),
            Vec3::new(0.02, 0.05, 0.3),
            0.7,
        );
        let [u, a, b] = object_axes(&p, Vec3::Z);
        assert!((u.dot(a)).abs() < 1e-6 && (u.dot(b)).abs() < 1e-6 && (a.dot(b)).abs() < 1e-6);
        assert!((p.rotation * Vec3::Z - Vec3::new(0.0, -0.8, 0.6)).length() < 1e-5);
        let q = rotate_about_origin(&move_along_ray(&p, 0.01), a, 0.1);
        assert!(q.is_valid(1e-4));
        assert!((q.translation.length() - p.translation.length() - 0.01).abs() < 1e-6);
        assert!((rotation_angle_between(&p.rotation, &q.rotation) - 0.1).abs() < 1e-4);
    }
}
