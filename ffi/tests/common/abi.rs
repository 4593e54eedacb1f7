//! Rust wrappers over the extern functions, for the tests that call the ABI directly.
#![allow(dead_code)]

use std::alloc::{alloc, dealloc, Layout};
use std::ffi::{c_void, CStr};

use grab_core::image::{CameraImage, StereoPair};
use grab_core::robot::{JointCommand, JointState};
use grab_ffi::*;

/// Caller storage with the library's size and alignment (allocated before any counting starts).
pub struct Storage {
    ptr: *mut u8,
    layout: Layout,
}

impl Storage {
    /// `size` bytes aligned to `align`, plus `extra` bytes (to offset the start in tests).
    pub fn new(size: usize, align: usize) -> Self {
        let layout = Layout::from_size_align(size.max(1) + 64, align.max(64)).unwrap();
        // SAFETY: the layout has a non-zero size.
        let ptr = unsafe { alloc(layout) };
        assert!(!ptr.is_null());
        Storage { ptr, layout }
    }

    /// The start (aligned).
    pub fn ptr(&self) -> *mut c_void {
        self.ptr.cast()
    }

    /// The start plus `bytes` (misaligned for odd offsets; still inside the allocation).
    pub fn offset(&self, bytes: usize) -> *mut c_void {
        assert!(bytes <= 64);
        // SAFETY: the allocation has 64 bytes beyond the requested size.
        unsafe { self.ptr.add(bytes).cast() }
    }
}

impl Drop for Storage {
    fn drop(&mut self) {
        // SAFETY: allocated with this layout in `new`.
        unsafe { dealloc(self.ptr, self.layout) }
    }
}

/// A status's name.
pub fn name(s: GrabStatus) -> String {
    // SAFETY: the library returns static NUL-terminated strings.
    unsafe { CStr::from_ptr(grab_status_name(s)) }
        .to_string_lossy()
        .into_owned()
}

/// Assert `GRAB_OK`, naming the code otherwise.
#[track_caller]
pub fn ok(s: GrabStatus) {
    assert_eq!(s, GRAB_OK, "{}", name(s));
}

/// The ABI's joint state of a core one.
pub fn state_of(s: &JointState) -> GrabJointState {
    GrabJointState {
        time_us: s.time.as_micros(),
        position: s.position,
        stiffness: s.stiffness,
        temperature: s.temperature,
        current: s.current,
    }
}

/// The ABI's command of a core one, and back.
pub fn command_of(c: &JointCommand) -> GrabJointCommand {
    GrabJointCommand {
        position: c.position,
        stiffness: c.stiffness,
    }
}

/// A core command of the ABI's.
pub fn core_command(c: &GrabJointCommand) -> JointCommand {
    JointCommand {
        position: c.position,
        stiffness: c.stiffness,
    }
}

/// The ABI's image of a core one (borrowing its pixels).
pub fn image_of(c: &CameraImage<'_>) -> GrabImage {
    let img = &c.image;
    let data = img.data();
    GrabImage {
        data: data.as_ptr(),
        len: data.len(),
        width: img.width() as u32,
        height: img.height() as u32,
        stride: img.stride() as u32,
        exposure_us: c.exposure_us,
        time_us: c.time.as_micros(),
    }
}

/// The ABI's pair of a core one.
pub fn pair_of(p: &StereoPair<'_>) -> GrabStereoPair {
    GrabStereoPair {
        left: image_of(&p.left),
        right: image_of(&p.right),
    }
}

/// The ABI's rig of a core one.
pub fn rig_of(r: &grab_core::geometry::StereoRig) -> GrabStereoRig {
    let k = |k: &grab_core::geometry::Intrinsics| GrabIntrinsics {
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    };
    GrabStereoRig {
        left: k(&r.left),
        right: k(&r.right),
        right_from_left: pose_of(&r.right_from_left),
        up_in_left: r.up_in_left.to_array(),
    }
}

/// The ABI's pose of a core one.
pub fn pose_of(p: &grab_core::geometry::Pose) -> GrabPose {
    let [a, b, c] = p.rotation_rows();
    GrabPose {
        rotation: [a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]],
        translation: p.translation.to_array(),
    }
}

/// The bits of a pose, for exact comparisons.
pub fn pose_bits(p: &GrabPose) -> Vec<u32> {
    p.rotation
        .iter()
        .chain(&p.translation)
        .map(|x| x.to_bits())
        .collect()
}

/// A blob of the caller.
pub fn blob(b: &[u8]) -> GrabBlob {
    GrabBlob {
        data: b.as_ptr(),
        len: b.len(),
    }
}

/// The controller's setup for the simulated NAO's VGA cameras, both committed maps, the
/// defaults otherwise.
pub fn controller_setup(
    model: &[u8],
    left_map: &[u8],
    right_map: &[u8],
    k: grab_core::geometry::Intrinsics,
) -> GrabControllerSetup {
    let intr = GrabIntrinsics {
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    };
    let mut mount = GrabEyeMount {
        head_from_left: GrabPose::IDENTITY,
        head_from_right: GrabPose::IDENTITY,
    };
    // SAFETY: a writable struct.
    ok(unsafe { grab_eye_mount_default(&mut mount) });
    GrabControllerSetup {
        model: blob(model),
        left_map: blob(left_map),
        right_map: blob(right_map),
        cameras: GrabCameraSetup {
            left: intr,
            right: intr,
            mount,
        },
        rules: std::ptr::null(),
        rule_count: 0,
        obstacles: std::ptr::null(),
        obstacle_count: 0,
        config: std::ptr::null(),
    }
}

/// A controller through the ABI, in its own storage.
pub struct FfiController {
    pub storage: Storage,
    pub handle: *mut GrabController,
}

impl FfiController {
    /// Init (panics on an error).
    pub fn new(setup: &GrabControllerSetup) -> Self {
        let k = setup.cameras.left;
        let mut size = 0;
        // SAFETY: a writable size.
        ok(unsafe { grab_controller_storage_size(k.width, k.height, &mut size) });
        let storage = Storage::new(size, grab_controller_storage_align());
        let mut handle = std::ptr::null_mut();
        // SAFETY: storage of that size and alignment; the setup's blobs outlive the controller
        // (the callers keep them for the test's duration).
        ok(unsafe { grab_controller_init(storage.ptr(), size, setup, &mut handle) });
        FfiController { storage, handle }
    }

    /// One cycle.
    pub fn step(
        &mut self,
        now_us: u64,
        state: &JointState,
        pair: Option<&StereoPair<'_>>,
        previous: &JointCommand,
    ) -> (JointCommand, GrabPhase) {
        let s = state_of(state);
        let p = pair.map(pair_of);
        let prev = command_of(previous);
        let mut cmd = command_of(&JointCommand::zeroed());
        let mut phase = GrabPhase {
            kind: 99,
            arm: 99,
            since_us: 0,
        };
        // SAFETY: a live handle; every pointer is to a local (the pair's pixels live in the
        // caller's buffers for the call).
        ok(unsafe {
            grab_controller_step(
                self.handle,
                now_us,
                &s,
                p.as_ref().map_or(std::ptr::null(), |p| p as *const _),
                &prev,
                &mut cmd,
                &mut phase,
            )
        });
        (core_command(&cmd), phase)
    }
}
