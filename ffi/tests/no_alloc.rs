//! Zero allocation through the ABI, proven: the controller's init and a whole grasp of the
//! simulated NAO, the detector and the planner, each called through its extern functions under a
//! counting global allocator. Storage, blobs and rendered images exist before counting starts.
//! Every test runs on a thread with `GRAB_STACK_BYTES` of stack (the header's advice), so this
//! also checks that figure.

mod common;

use std::ptr::{null, null_mut};

use glam::{Mat3, Vec3};
use grab_cli::grasp_trial::{render_pairs, sim_config, Shared};
use grab_core::geometry::Pose;
use grab_core::image::{CameraImage, GrayImage, StereoPair};
use grab_core::robot::{JointCommand, JointState};
use grab_core::time::Instant;
use grab_ffi::*;
use grab_hal_mock::rng::Rng;
use grab_hal_mock::world::initial_posture;
use grab_tests::{count_allocations, CountingAllocator};

use common::abi::*;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Run `f` on a thread with the stack the header asks for (`GRAB_FFI_TEST_STACK` bytes instead,
/// to measure).
fn on_library_stack(f: impl FnOnce() + Send + 'static) {
    let bytes = std::env::var("GRAB_FFI_TEST_STACK")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(GRAB_STACK_BYTES);
    let t = std::thread::Builder::new()
        .stack_size(bytes)
        .spawn(f)
        .unwrap();
    if let Err(e) = t.join() {
        std::panic::resume_unwind(e);
    }
}

fn cam(d: &[u8], w: usize, h: usize) -> CameraImage<'_> {
    CameraImage {
        image: GrayImage::new_checked(d, w, h, w).unwrap(),
        time: Instant::ZERO,
        exposure_us: 8000,
    }
}

/// Without this, a broken counter would make the other tests pass vacuously.
#[test]
fn the_counter_sees_a_vec() {
    let (v, n) = count_allocations(|| vec![1u8; 100]);
    assert_eq!(v.len(), 100);
    assert!(n >= 1, "the counting allocator missed a Vec allocation");
}

#[test]
fn the_controller_through_the_abi_does_not_allocate() {
    on_library_stack(|| {
        let size = (640usize, 480usize);
        let shared = Shared::new().unwrap();
        let placement = shared.sampler.sample(&mut Rng::new(11), 1_000_000).unwrap();
        let config = sim_config(size);
        let pairs = render_pairs(placement.cup_in_torso, 11, size, config.gaze, 8).unwrap();
        let (lm, rm) = (
            grab_cli::plan_scenario::LEFT_MAP,
            grab_cli::plan_scenario::RIGHT_MAP,
        );
        let setup = controller_setup(&shared.model_blob, lm, rm, config.cameras.left);
        let mut bytes = 0;
        // SAFETY: writable.
        ok(unsafe { grab_controller_storage_size(640, 480, &mut bytes) });
        let storage = Storage::new(bytes, grab_controller_storage_align());
        let mut state = JointState::zeroed();
        state.position = initial_posture();
        state.position[0] = config.gaze[0];
        state.position[1] = config.gaze[1];
        let images: Vec<[GrabImage; 2]> = pairs
            .iter()
            .map(|(l, r)| {
                [
                    image_of(&cam(l, size.0, size.1)),
                    image_of(&cam(r, size.0, size.1)),
                ]
            })
            .collect();
        let (phases, n) = count_allocations(|| {
            let mut ctl = null_mut();
            // SAFETY: storage of the asked size and alignment; the blobs (shared, the static maps)
            // outlive the controller; the images point into `pairs`; every other pointer is to a
            // local.
            unsafe {
                ok(grab_controller_init(storage.ptr(), bytes, &setup, &mut ctl));
                let mut js = state_of(&state);
                let mut previous = command_of(&JointCommand::hold(&state, 0.8));
                let mut cmd = previous;
                let mut phase = GrabPhase {
                    kind: 0,
                    arm: 0,
                    since_us: 0,
                };
                let mut seen = [false; 3];
                for cycle in 0..900u64 {
                    let now = 12_000 * (cycle + 1);
                    js.time_us = now;
                    let pair = (cycle % 3 == 0).then(|| {
                        let [mut l, mut r] = images[(cycle / 3) as usize % images.len()];
                        (l.time_us, r.time_us) = (now, now);
                        GrabStereoPair { left: l, right: r }
                    });
                    let p = pair.as_ref().map_or(null(), |p| p as *const _);
                    ok(grab_controller_step(
                        ctl, now, &js, p, &previous, &mut cmd, &mut phase,
                    ));
                    let mut limited = cmd;
                    ok(grab_limit_command(
                        &previous,
                        &mut limited,
                        0.012,
                        null_mut(),
                    ));
                    // A perfect body.
                    js.position = cmd.position;
                    previous = cmd;
                    match phase.kind {
                        GRAB_PHASE_APPROACH => seen[0] = true,
                        GRAB_PHASE_CLOSE => seen[1] = true,
                        GRAB_PHASE_LIFT | GRAB_PHASE_HOLDING => seen[2] = true,
                        _ => {}
                    }
                }
                let mut stats = std::mem::zeroed::<GrabControllerStats>();
                ok(grab_controller_stats(ctl, &mut stats));
                let mut est = std::mem::zeroed::<GrabObjectEstimate>();
                ok(grab_controller_object(ctl, &mut est));
                seen
            }
        });
        assert_eq!(n, 0, "{n} allocations through the controller's ABI");
        assert_eq!(phases, [true; 3], "the grasp should run to the lift");
    });
}

#[test]
fn the_detector_through_the_abi_does_not_allocate() {
    on_library_stack(|| {
        let model = grab_cli::cmd::model::builtin_mug_model().unwrap();
        let mesh = grab_hal_mock::mug::mug();
        let scene = (1u64..)
            .map(|s| grab_hal_mock::render::RandomScene::generate(s, &mesh, Vec3::Z, true))
            .find(|s| {
                s.object_visibility()
                    .is_some_and(|v| v.in_view && v.left > 0.95 && v.right > 0.95)
            })
            .unwrap();
        let (w, h) = (
            scene.rig.left.width as usize,
            scene.rig.left.height as usize,
        );
        let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
        scene.render(0, &mut l, &mut r);
        let pair = pair_of(&StereoPair {
            left: cam(&l, w, h),
            right: cam(&r, w, h),
        });
        let rig = rig_of(&scene.rig);
        let mut bytes = 0;
        // SAFETY: writable.
        ok(unsafe { grab_detector_storage_size(w as u32, h as u32, &mut bytes) });
        let storage = Storage::new(bytes, grab_detector_storage_align());
        let (found, n) = count_allocations(|| {
            // SAFETY: storage of the asked size; the model outlives the detector; locals.
            unsafe {
                let mut det = null_mut();
                ok(grab_detector_init(
                    storage.ptr(),
                    bytes,
                    model.as_ptr(),
                    model.len(),
                    w as u32,
                    h as u32,
                    &mut det,
                ));
                ok(grab_detector_set_pair(det, &pair));
                let mut d = std::mem::zeroed::<GrabDetection>();
                ok(grab_detector_search(det, &rig, &mut d));
                let mut t = d;
                for _ in 0..5 {
                    ok(grab_detector_track(det, &rig, &t.model_in_left, &mut t));
                }
                d.found && t.found
            }
        });
        assert_eq!(n, 0, "{n} allocations through the detector's ABI");
        assert!(found);
    });
}

#[test]
fn the_planner_through_the_abi_does_not_allocate() {
    on_library_stack(|| {
        let map = grab_cli::plan_scenario::LEFT_MAP;
        let storage = Storage::new(grab_planner_storage_size(), grab_planner_storage_align());
        let mug = Pose::new(Mat3::from_rotation_z(1.0), Vec3::new(0.12, 0.08, -0.06));
        let (steps, n) = count_allocations(|| {
            // SAFETY: storage of the asked size; the map is static; locals.
            unsafe {
                let mut p = null_mut();
                ok(grab_planner_init(
                    storage.ptr(),
                    grab_planner_storage_size(),
                    map.as_ptr(),
                    map.len(),
                    &mut p,
                ));
                let mut q = std::mem::zeroed::<GrabPlanRequest>();
                ok(grab_plan_request_default(&mut q));
                q.object_in_torso = pose_of(&mug);
                q.joints = [1.5, 0.15, -1.2, -0.5, 0.0];
                q.support_depth = 0.0;
                let mut r = std::mem::zeroed::<GrabPlanResult>();
                ok(grab_planner_plan(p, &q, &mut r));
                let mut w = [GrabWaypoint {
                    reference: [0.0; 3],
                    direction: [0.0; 3],
                }; 32];
                let mut count = 0;
                ok(grab_planner_waypoints(
                    p,
                    w.as_mut_ptr(),
                    w.len(),
                    &mut count,
                ));
                let mut step = GrabPlanStep {
                    joints: [0.0; 5],
                    done: false,
                };
                let mut steps = 0;
                while !step.done && steps < 5000 {
                    ok(grab_planner_step(p, &mut step));
                    steps += 1;
                }
                steps
            }
        });
        assert_eq!(n, 0, "{n} allocations through the planner's ABI");
        assert!(steps > 10 && steps < 5000, "{steps}");
    });
}
