//! Status codes: every function of the ABI returns one ([`GRAB_OK`] or an error), and
//! [`grab_status_name`] names it.

use core::ffi::c_char;

use grab_core::grasp::NoGrasp;
use grab_core::grasp_controller::SetupError;
use grab_core::image::ImageError;
use grab_core::plan::session::{ReplanError, StepError};

/// What a call of the ABI did: `GRAB_OK` (0) or why it did nothing. On an error no output was
/// written unless the function says otherwise.
pub type GrabStatus = i32;

/// Done.
pub const GRAB_OK: GrabStatus = 0;
/// A pointer the function needs is NULL.
pub const GRAB_E_NULL: GrabStatus = 1;
/// The storage is not aligned to the function's `*_storage_align()`.
pub const GRAB_E_MISALIGNED: GrabStatus = 2;
/// The storage is shorter than the function's `*_storage_size()`.
pub const GRAB_E_STORAGE_TOO_SMALL: GrabStatus = 3;
/// The handle was not made by this kind's `*_init` (or its init failed).
pub const GRAB_E_BAD_HANDLE: GrabStatus = 4;
/// A number or an enumeration value is out of its range (see the field's comment), or not finite.
pub const GRAB_E_BAD_ARGUMENT: GrabStatus = 5;
/// An image's pointer, length, width, height and stride do not fit together (the buffer is
/// shorter than `stride * (height - 1) + width`, the stride is below the width, a size is 0), or
/// the image is too small for the detector (12×12 at least).
pub const GRAB_E_BAD_IMAGE: GrabStatus = 6;
/// An image is not of the size the storage was laid out for (the calibration's width × height).
pub const GRAB_E_IMAGE_SIZE: GrabStatus = 7;
/// The camera intrinsics or extrinsics are invalid (size 0, focal length not positive, pose not
/// a rotation, up direction zero, left and right sizes differ).
pub const GRAB_E_BAD_CALIBRATION: GrabStatus = 8;
/// The model blob is invalid (truncated, corrupted, another version): see `grab model info`.
pub const GRAB_E_BAD_MODEL: GrabStatus = 9;
/// A reachability-map blob is invalid (truncated, corrupted, another version, too many cells).
pub const GRAB_E_BAD_MAP: GrabStatus = 10;
/// A map or a planning session belongs to the other arm.
pub const GRAB_E_ARM_MISMATCH: GrabStatus = 11;
/// No arm has a reachability map.
pub const GRAB_E_NO_MAP: GrabStatus = 12;
/// More obstacles or grasp rules than the ABI holds (`GRAB_MAX_OBSTACLES`, `GRAB_MAX_RULES`).
pub const GRAB_E_TOO_MANY: GrabStatus = 13;
/// The detector has no CNS images yet: call `grab_detector_set_pair` first.
pub const GRAB_E_NO_PAIR: GrabStatus = 14;
/// Planning: non-finite joints or pose, or joints outside their limits.
pub const GRAB_E_BAD_INPUT: GrabStatus = 15;
/// Planning: no grasp rule's point and cone match the map at the shoulder position.
pub const GRAB_E_NOT_IN_MAP: GrabStatus = 16;
/// Planning: the map matched, but inverse kinematics reaches no rule's point within its cone.
pub const GRAB_E_OUT_OF_REACH: GrabStatus = 17;
/// Planning: reachable, but the open hand there touches an obstacle.
pub const GRAB_E_GRASP_COLLIDES: GrabStatus = 18;
/// Planning: reachable and clear, but the straight approach into the grasp is not.
pub const GRAB_E_NO_APPROACH: GrabStatus = 19;
/// Planning: the hand or the grasp lies outside the map's cube.
pub const GRAB_E_OUTSIDE_MAP: GrabStatus = 20;
/// Planning: A* searched the whole graph and found no path.
pub const GRAB_E_NO_PATH: GrabStatus = 21;
/// Planning: a budget ran out (expansions, open list, re-plan attempts) before a path was found.
pub const GRAB_E_BUDGET: GrabStatus = 22;
/// Planning: the path has more waypoints than the session holds.
pub const GRAB_E_PATH_TOO_LONG: GrabStatus = 23;
/// Following: there is no trajectory (no plan yet, or the last plan failed).
pub const GRAB_E_NO_TRAJECTORY: GrabStatus = 24;
/// Following: the open hand at the next sample would touch an obstacle; the arm must hold.
pub const GRAB_E_COLLISION: GrabStatus = 25;
/// Following: the trajectory could not be followed (inverse kinematics failed along it).
pub const GRAB_E_TRAJECTORY: GrabStatus = 26;
/// There is nothing to report (no object estimate yet).
pub const GRAB_E_NONE: GrabStatus = 27;

/// One past the last status code.
const COUNT: usize = 28;

/// Names of the codes, NUL-terminated, in code order.
static NAMES: [&[u8]; COUNT] = [
    b"ok\0",
    b"null pointer\0",
    b"storage misaligned\0",
    b"storage too small\0",
    b"bad handle\0",
    b"bad argument\0",
    b"bad image\0",
    b"image size differs from the calibration\0",
    b"bad calibration\0",
    b"bad model blob\0",
    b"bad reachability map\0",
    b"map or session for the other arm\0",
    b"no arm has a reachability map\0",
    b"too many obstacles or rules\0",
    b"no stereo pair set\0",
    b"bad joints or pose\0",
    b"no grasp: not in the map\0",
    b"no grasp: out of reach\0",
    b"no grasp: the hand collides\0",
    b"no grasp: no clear approach\0",
    b"outside the map\0",
    b"no path (proven)\0",
    b"no path (budget ran out)\0",
    b"path too long\0",
    b"no trajectory\0",
    b"collision ahead\0",
    b"trajectory failed\0",
    b"nothing to report\0",
];

/// A short English name of `status` (a static NUL-terminated string; never NULL): "ok",
/// "null pointer", …; "unknown status" for a code this library does not know.
#[no_mangle]
pub extern "C" fn grab_status_name(status: GrabStatus) -> *const c_char {
    let name: &[u8] = usize::try_from(status)
        .ok()
        .and_then(|i| NAMES.get(i).copied())
        .unwrap_or(b"unknown status\0");
    name.as_ptr().cast()
}

/// The code of a setup error of the controller.
pub(crate) fn setup_status(e: SetupError) -> GrabStatus {
    match e {
        SetupError::Image(ImageError::BufferTooShort { .. }) => GRAB_E_STORAGE_TOO_SMALL,
        SetupError::Image(_) => GRAB_E_BAD_IMAGE,
        SetupError::NoMap => GRAB_E_NO_MAP,
        SetupError::ArmMismatch => GRAB_E_ARM_MISMATCH,
        SetupError::TooManyObstacles => GRAB_E_TOO_MANY,
        SetupError::NoRules => GRAB_E_BAD_ARGUMENT,
    }
}

/// The code of a planning error.
pub(crate) fn replan_status(e: ReplanError) -> GrabStatus {
    match e {
        ReplanError::BadInput => GRAB_E_BAD_INPUT,
        ReplanError::NoGrasp(NoGrasp::NotInMap) => GRAB_E_NOT_IN_MAP,
        ReplanError::NoGrasp(NoGrasp::OutOfReach) => GRAB_E_OUT_OF_REACH,
        ReplanError::NoGrasp(NoGrasp::Collides) => GRAB_E_GRASP_COLLIDES,
        ReplanError::NoGrasp(NoGrasp::NoApproach) => GRAB_E_NO_APPROACH,
        ReplanError::Plan(_) => GRAB_E_OUTSIDE_MAP,
        ReplanError::NoPath { proven: true } => GRAB_E_NO_PATH,
        ReplanError::NoPath { proven: false } => GRAB_E_BUDGET,
        ReplanError::PathTooLong => GRAB_E_PATH_TOO_LONG,
    }
}

/// The code of a follower error.
pub(crate) fn step_status(e: StepError) -> GrabStatus {
    match e {
        StepError::NoTrajectory => GRAB_E_NO_TRAJECTORY,
        StepError::Collision { .. } => GRAB_E_COLLISION,
        StepError::Trajectory(_) => GRAB_E_TRAJECTORY,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_code_has_a_name_and_unknown_ones_say_so() {
        for code in 0..COUNT as GrabStatus {
            // SAFETY: the names are static NUL-terminated strings.
            let s = unsafe { core::ffi::CStr::from_ptr(grab_status_name(code)) };
            let s = s.to_str().unwrap();
            assert!(!s.is_empty() && s != "unknown status", "{code}: {s}");
        }
        for code in [-1, COUNT as GrabStatus, i32::MAX, i32::MIN] {
            // SAFETY: as above.
            let s = unsafe { core::ffi::CStr::from_ptr(grab_status_name(code)) };
            assert_eq!(s.to_str().unwrap(), "unknown status");
        }
        assert!(NAMES.iter().all(|n| n.ends_with(b"\0")));
    }
}
