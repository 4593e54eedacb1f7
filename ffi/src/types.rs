//! The plain C structs of the ABI and their conversions to and from the core's types.
//!
//! Every struct here is `#[repr(C)]` with fields whose every bit pattern is valid (numbers and
//! pointers; no `bool` and no Rust `enum` in anything the caller hands in), so reading one the
//! caller filled in cannot be undefined behaviour; enumerations travel as `uint32_t`/`int32_t`
//! and are range-checked.

use glam::Vec3;
use grab_core::geometry::{Intrinsics, Pose};
use grab_core::grasp::GraspRule;
use grab_core::image::{CameraImage, GrayImage, ImageError, StereoPair};
use grab_core::joints::{Arm, JOINT_COUNT};
use grab_core::kinematics::head::EyeMount;
use grab_core::plan::collision::{Cylinder, Segment};
use grab_core::reach::ShoulderPosition;
use grab_core::robot::{JointCommand, JointState};
use grab_core::time::Instant;

use crate::status::*;

/// Entries of the per-joint arrays, in LoLA's order (HeadYaw, HeadPitch, LShoulderPitch, …,
/// LHand, RHand; see NAO.md).
pub const GRAB_JOINT_COUNT: usize = 25;
const _: () = assert!(GRAB_JOINT_COUNT == JOINT_COUNT);

/// The left arm (`arm` fields and arguments).
pub const GRAB_ARM_LEFT: i32 = 0;
/// The right arm.
pub const GRAB_ARM_RIGHT: i32 = 1;
/// No arm (`arm` outputs only).
pub const GRAB_ARM_NONE: i32 = -1;

/// Torso postures of the reachability map (`shoulder` fields): standing, the reference frame.
pub const GRAB_SHOULDER_STAND: u32 = 0;
/// Crouched: lower and tilted forward.
pub const GRAB_SHOULDER_SIT: u32 = 1;
/// Torso rolled to the robot's left.
pub const GRAB_SHOULDER_LEAN_LEFT: u32 = 2;
/// Torso rolled to the robot's right.
pub const GRAB_SHOULDER_LEAN_RIGHT: u32 = 3;

/// A time stamp that is not there (`*_us` outputs).
pub const GRAB_NO_TIME: u64 = u64::MAX;

/// A rigid pose `a_from_b`: `p_a = R·p_b + t`, metres.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabPose {
    /// The rotation, row-major: `rotation[3 * row + column]`.
    pub rotation: [f32; 9],
    /// The translation (B's origin in A).
    pub translation: [f32; 3],
}

impl GrabPose {
    /// The identity.
    pub const IDENTITY: GrabPose = GrabPose {
        rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        translation: [0.0; 3],
    };

    pub(crate) fn to_core(self) -> Pose {
        let r = self.rotation;
        Pose::from_rows(
            [[r[0], r[1], r[2]], [r[3], r[4], r[5]], [r[6], r[7], r[8]]],
            self.translation,
        )
    }

    pub(crate) fn from_core(p: &Pose) -> Self {
        let [a, b, c] = p.rotation_rows();
        GrabPose {
            rotation: [a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]],
            translation: p.translation.to_array(),
        }
    }

    /// The pose, if every entry is finite and the rotation is one (within 1e-3).
    pub(crate) fn to_valid(self) -> Result<Pose, GrabStatus> {
        let p = self.to_core();
        if p.is_valid(1e-3) {
            Ok(p)
        } else {
            Err(GRAB_E_BAD_ARGUMENT)
        }
    }
}

/// Pinhole intrinsics without distortion, pixels (pixel centres at integer coordinates).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabIntrinsics {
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

impl GrabIntrinsics {
    pub(crate) fn to_core(self) -> Intrinsics {
        Intrinsics {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
        }
    }

    /// Both cameras, validated, of the same size.
    pub(crate) fn pair(left: Self, right: Self) -> Result<(Intrinsics, Intrinsics), GrabStatus> {
        let (l, r) = (left.to_core(), right.to_core());
        if l.validate().is_err()
            || r.validate().is_err()
            || (l.width, l.height) != (r.width, r.height)
        {
            return Err(GRAB_E_BAD_CALIBRATION);
        }
        Ok((l, r))
    }
}

/// A stereo calibration, as in the calibration file of the contracts (DESIGN.md).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabStereoRig {
    /// The left camera.
    pub left: GrabIntrinsics,
    /// The right camera (same width and height as the left).
    pub right: GrabIntrinsics,
    /// Maps points of the left camera frame into the right camera frame.
    pub right_from_left: GrabPose,
    /// The world's up direction in the left camera frame (normalised here; not zero).
    pub up_in_left: [f32; 3],
}

impl GrabStereoRig {
    pub(crate) fn to_core(self) -> Result<grab_core::geometry::StereoRig, GrabStatus> {
        let (l, r) = GrabIntrinsics::pair(self.left, self.right)?;
        grab_core::geometry::StereoRig::new_checked(
            l,
            r,
            self.right_from_left.to_core(),
            Vec3::from_array(self.up_in_left),
        )
        .map_err(|_| GRAB_E_BAD_CALIBRATION)
    }
}

/// One camera image: 8-bit luminance, row `y` starting at `data + y * stride`. Borrowed for the
/// call only.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct GrabImage {
    /// The first pixel (row 0, column 0).
    pub data: *const u8,
    /// Bytes readable from `data`: at least `stride * (height - 1) + width`.
    pub len: usize,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Bytes from one row to the next (≥ width).
    pub stride: u32,
    /// Exposure, µs (informational).
    pub exposure_us: u32,
    /// Capture time stamp, µs, on the clock of the joint states.
    pub time_us: u64,
}

/// A stereo pair, borrowed for the call only.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct GrabStereoPair {
    /// The left camera's image.
    pub left: GrabImage,
    /// The right camera's image.
    pub right: GrabImage,
}

impl GrabImage {
    /// # Safety
    /// `data` must point to `len` readable bytes that stay unchanged for `'a` (or be NULL).
    pub(crate) unsafe fn to_core<'a>(self) -> Result<CameraImage<'a>, GrabStatus> {
        // SAFETY: the caller's contract, passed on.
        let data = unsafe { crate::util::bytes(self.data, self.len)? };
        let image = GrayImage::new_checked(
            data,
            self.width as usize,
            self.height as usize,
            self.stride as usize,
        )
        .map_err(|_: ImageError| GRAB_E_BAD_IMAGE)?;
        Ok(CameraImage {
            image,
            time: Instant::from_micros(self.time_us),
            exposure_us: self.exposure_us,
        })
    }
}

impl GrabStereoPair {
    /// The pair as the core sees it, both images checked.
    ///
    /// # Safety
    /// Both images' `data` must point to `len` readable bytes that stay unchanged for `'a`.
    pub(crate) unsafe fn to_core<'a>(self) -> Result<StereoPair<'a>, GrabStatus> {
        // SAFETY: the caller's contract, passed on.
        let (left, right) = unsafe { (self.left.to_core()?, self.right.to_core()?) };
        Ok(StereoPair { left, right })
    }
}

/// The measured state of all joints.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabJointState {
    /// When the robot measured it, µs (the same clock as `now_us` and the images).
    pub time_us: u64,
    /// Positions, rad (hands: 0 = closed, 1 = open).
    pub position: [f32; GRAB_JOINT_COUNT],
    /// Stiffness, 0..1.
    pub stiffness: [f32; GRAB_JOINT_COUNT],
    /// Motor temperatures, °C.
    pub temperature: [f32; GRAB_JOINT_COUNT],
    /// Motor currents, A.
    pub current: [f32; GRAB_JOINT_COUNT],
}

impl GrabJointState {
    pub(crate) fn to_core(self) -> JointState {
        JointState {
            time: Instant::from_micros(self.time_us),
            position: self.position,
            stiffness: self.stiffness,
            temperature: self.temperature,
            current: self.current,
            // The C ABI has no touch sensors yet: the caller's supervisor watches the buttons.
            touch: [0.0; grab_core::robot::TOUCH_COUNT],
        }
    }
}

/// A command for all joints.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabJointCommand {
    /// Target positions, rad (hands: 0 = closed, 1 = open).
    pub position: [f32; GRAB_JOINT_COUNT],
    /// Stiffness, 0..1.
    pub stiffness: [f32; GRAB_JOINT_COUNT],
}

impl GrabJointCommand {
    pub(crate) fn to_core(self) -> JointCommand {
        JointCommand {
            position: self.position,
            stiffness: self.stiffness,
        }
    }

    pub(crate) fn from_core(c: &JointCommand) -> Self {
        GrabJointCommand {
            position: c.position,
            stiffness: c.stiffness,
        }
    }
}

/// An obstacle for the hand: a capsule (cylinder with round ends) around the segment `a`–`b`,
/// standing torso frame, metres.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabCylinder {
    /// One end of the axis.
    pub a: [f32; 3],
    /// The other end.
    pub b: [f32; 3],
    /// Radius (≥ 0).
    pub radius: f32,
}

impl GrabCylinder {
    pub(crate) fn to_core(self) -> Result<Cylinder, GrabStatus> {
        let finite = self.a.iter().chain(&self.b).all(|x| x.is_finite());
        if !finite || !self.radius.is_finite() || self.radius < 0.0 {
            return Err(GRAB_E_BAD_ARGUMENT);
        }
        Ok(Cylinder {
            axis: Segment {
                a: Vec3::from_array(self.a),
                b: Vec3::from_array(self.b),
            },
            radius: self.radius,
        })
    }
}

/// A grasp rule in the object's model frame (see `grasp::GraspRule` of the core): where the
/// palm goes, the preferred lower-arm direction with its cone, and the wanted wrist z axis.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabGraspRule {
    /// Where the palm point goes, m.
    pub point: [f32; 3],
    /// The preferred lower-arm direction (unit, within 1e-3).
    pub direction: [f32; 3],
    /// Half-angle of the cone of accepted directions, rad, 0..π.
    pub max_angle: f32,
    /// The wanted wrist z axis (unit, within 1e-3).
    pub hand_up: [f32; 3],
}

impl GrabGraspRule {
    pub(crate) fn to_core(self) -> Result<GraspRule, GrabStatus> {
        let unit = |v: [f32; 3]| {
            let v = Vec3::from_array(v);
            v.is_finite() && (v.length() - 1.0).abs() <= 1e-3
        };
        let point = Vec3::from_array(self.point);
        if !point.is_finite()
            || !unit(self.direction)
            || !unit(self.hand_up)
            || !(0.0..=core::f32::consts::PI).contains(&self.max_angle)
        {
            return Err(GRAB_E_BAD_ARGUMENT);
        }
        Ok(GraspRule {
            point,
            direction: Vec3::from_array(self.direction),
            max_angle: self.max_angle,
            hand_up: Vec3::from_array(self.hand_up),
        })
    }
}

/// Where the two cameras sit in the head frame (after HeadPitch): the calibration's extrinsics.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabEyeMount {
    /// `head_from_left_camera` (camera frame: OpenCV's, x right, y down, z forward).
    pub head_from_left: GrabPose,
    /// `head_from_right_camera`.
    pub head_from_right: GrabPose,
}

impl GrabEyeMount {
    pub(crate) fn to_core(self) -> Result<EyeMount, GrabStatus> {
        let (left, right) = (
            self.head_from_left.to_core(),
            self.head_from_right.to_core(),
        );
        if !left.is_valid(1e-3) || !right.is_valid(1e-3) {
            return Err(GRAB_E_BAD_CALIBRATION);
        }
        Ok(EyeMount { left, right })
    }

    pub(crate) fn from_core(m: &EyeMount) -> Self {
        GrabEyeMount {
            head_from_left: GrabPose::from_core(&m.left),
            head_from_right: GrabPose::from_core(&m.right),
        }
    }
}

/// A borrowed byte blob (a model or a reachability map): the library keeps `data` and reads it
/// for as long as the object built from it lives; it never copies, writes or frees it.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct GrabBlob {
    /// The first byte (no alignment needed).
    pub data: *const u8,
    /// Its length in bytes.
    pub len: usize,
}

/// The `int32_t` of an arm.
pub(crate) fn arm_code(arm: Option<Arm>) -> i32 {
    match arm {
        Some(Arm::Left) => GRAB_ARM_LEFT,
        Some(Arm::Right) => GRAB_ARM_RIGHT,
        None => GRAB_ARM_NONE,
    }
}

/// The shoulder position of a `uint32_t` argument.
pub(crate) fn shoulder_from(i: u32) -> Result<ShoulderPosition, GrabStatus> {
    match i {
        GRAB_SHOULDER_STAND => Ok(ShoulderPosition::Stand),
        GRAB_SHOULDER_SIT => Ok(ShoulderPosition::Sit),
        GRAB_SHOULDER_LEAN_LEFT => Ok(ShoulderPosition::LeanLeft),
        GRAB_SHOULDER_LEAN_RIGHT => Ok(ShoulderPosition::LeanRight),
        _ => Err(GRAB_E_BAD_ARGUMENT),
    }
}

/// The `uint32_t` of a shoulder position.
pub(crate) fn shoulder_code(s: ShoulderPosition) -> u32 {
    match s {
        ShoulderPosition::Stand => GRAB_SHOULDER_STAND,
        ShoulderPosition::Sit => GRAB_SHOULDER_SIT,
        ShoulderPosition::LeanLeft => GRAB_SHOULDER_LEAN_LEFT,
        ShoulderPosition::LeanRight => GRAB_SHOULDER_LEAN_RIGHT,
    }
}

/// A time stamp or [`GRAB_NO_TIME`].
pub(crate) fn time_code(t: Option<Instant>) -> u64 {
    t.map_or(GRAB_NO_TIME, Instant::as_micros)
}
