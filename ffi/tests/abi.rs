//! The ABI called from Rust: every object through its extern functions against the Rust API on
//! the same inputs (bit for bit), and every kind of bad argument answered by its error code.

mod common;

use std::ffi::CStr;
use std::ptr::{null, null_mut};

use glam::{Mat3, Vec3};
use grab_cli::grasp_trial::{render_pairs, sim_config, Shared};
use grab_core::controller::{Controller, FrameInput};
use grab_core::detect::tracker::{Detector, DetectorParams, Mode};
use grab_core::geometry::Pose;
use grab_core::grasp::{MUG_BODY, MUG_RULES};
use grab_core::grasp_controller::stereo_cns::CnsLayout;
use grab_core::grasp_controller::{
    scene_obstacles, GraspController, GraspResources, Phase, SCORER_POINTS, SCORER_VERTICES,
    SEARCH_CANDIDATES,
};
use grab_core::image::{CameraImage, GrayImage, StereoPair};
use grab_core::joints::Arm;
use grab_core::model::blob::Model;
use grab_core::plan::session::{GraspScene, MapPlanSession, SessionConfig};
use grab_core::reach::{ReachMap, ShoulderPosition};
use grab_core::robot::{JointCommand, JointState};
use grab_core::time::Instant;
use grab_core::vision::cns::CnsConfig;
use grab_ffi::*;
use grab_hal_mock::render::RandomScene;
use grab_hal_mock::rng::Rng;
use grab_hal_mock::world::initial_posture;

use common::abi::*;

fn pair<'a>(l: &'a [u8], r: &'a [u8], w: usize, h: usize, t: u64) -> StereoPair<'a> {
    let cam = |d| CameraImage {
        image: GrayImage::new_checked(d, w, h, w).unwrap(),
        time: Instant::from_micros(t),
        exposure_us: 8000,
    };
    StereoPair {
        left: cam(l),
        right: cam(r),
    }
}

#[test]
fn names_of_statuses_and_phases() {
    assert_eq!(name(GRAB_OK), "ok");
    assert_eq!(name(GRAB_E_NULL), "null pointer");
    assert_eq!(name(-7), "unknown status");
    let phase = |k| {
        // SAFETY: static NUL-terminated strings.
        unsafe { CStr::from_ptr(grab_phase_name(k)) }
            .to_str()
            .unwrap()
            .to_string()
    };
    let phases = [
        Phase::Gaze,
        Phase::Search,
        Phase::Approach { arm: Arm::Left },
        Phase::Close {
            arm: Arm::Right,
            since: Instant::from_micros(5),
        },
        Phase::Lift { arm: Arm::Left },
        Phase::Holding { arm: Arm::Left },
        Phase::Unreachable,
        Phase::Blocked { arm: Arm::Right },
    ];
    for (k, p) in phases.into_iter().enumerate() {
        assert_eq!(phase(k as u32), p.name());
    }
    assert_eq!(phase(8), "unknown");
    assert_eq!(grab_abi_version(), GRAB_ABI_VERSION);
}

#[test]
fn storage_figures_and_storage_errors() {
    let (mut c, mut d) = (0usize, 0usize);
    // SAFETY: writable sizes.
    unsafe {
        ok(grab_controller_storage_size(640, 480, &mut c));
        ok(grab_detector_storage_size(640, 480, &mut d));
        assert_eq!(
            grab_controller_storage_size(11, 480, &mut c),
            GRAB_E_BAD_IMAGE
        );
        assert_eq!(grab_detector_storage_size(0, 0, &mut d), GRAB_E_BAD_IMAGE);
        assert_eq!(
            grab_detector_storage_size(640, 480, null_mut()),
            GRAB_E_NULL
        );
        ok(grab_controller_storage_size(640, 480, &mut c));
        ok(grab_detector_storage_size(640, 480, &mut d));
    }
    let layout = CnsLayout::new(640, 480).unwrap().buffer_len();
    eprintln!(
        "storage for 640x480: controller {c} bytes (align {}), detector {d} bytes (align {}), \
         planner {} bytes (align {}); of which the CNS pyramid {layout} bytes",
        grab_controller_storage_align(),
        grab_detector_storage_align(),
        grab_planner_storage_size(),
        grab_planner_storage_align()
    );
    for a in [
        grab_controller_storage_align(),
        grab_detector_storage_align(),
        grab_planner_storage_align(),
    ] {
        assert!(a.is_power_of_two() && a <= 64, "{a}");
    }
    assert!(c > layout && d > layout);

    // Misaligned, short and NULL storage are refused before anything is written.
    let model = grab_cli::cmd::model::builtin_mug_model().unwrap();
    let storage = Storage::new(d, grab_detector_storage_align());
    let mut h = null_mut();
    // SAFETY: `storage` holds d + 64 bytes; the model outlives the calls.
    unsafe {
        let init = |p, len, h: *mut *mut GrabDetector| {
            grab_detector_init(p, len, model.as_ptr(), model.len(), 640, 480, h)
        };
        assert_eq!(init(storage.offset(1), d, &mut h), GRAB_E_MISALIGNED);
        assert_eq!(init(storage.ptr(), d - 1, &mut h), GRAB_E_STORAGE_TOO_SMALL);
        assert_eq!(init(null_mut(), d, &mut h), GRAB_E_NULL);
        assert_eq!(init(storage.ptr(), d, null_mut()), GRAB_E_NULL);
        assert!(h.is_null());
        assert_eq!(
            grab_detector_init(storage.ptr(), d, null(), 10, 640, 480, &mut h),
            GRAB_E_NULL
        );
        assert_eq!(
            grab_detector_init(storage.ptr(), d, model.as_ptr(), 100, 640, 480, &mut h),
            GRAB_E_BAD_MODEL
        );
        assert_eq!(
            grab_detector_init(
                storage.ptr(),
                d,
                model.as_ptr(),
                usize::MAX,
                640,
                480,
                &mut h
            ),
            GRAB_E_BAD_ARGUMENT
        );
        assert!(h.is_null());
        ok(init(storage.ptr(), d, &mut h));
        assert_eq!(h.cast(), storage.ptr());
    }
}

/// A rendered scene with the whole mug in both views.
fn visible_scene() -> RandomScene {
    let mesh = grab_hal_mock::mug::mug();
    (1u64..)
        .map(|seed| RandomScene::generate(seed, &mesh, Vec3::Z, true))
        .find(|s| {
            let v = s.object_visibility().unwrap();
            v.in_view && v.left >= 0.95 && v.right >= 0.95
        })
        .unwrap()
}

#[test]
fn detector_search_and_track_equal_the_rust_detector() {
    let model_blob = grab_cli::cmd::model::builtin_mug_model().unwrap();
    let model = Model::from_bytes(&model_blob).unwrap();
    let scene = visible_scene();
    let (w, h) = (
        scene.rig.left.width as usize,
        scene.rig.left.height as usize,
    );
    let frames: Vec<(Vec<u8>, Vec<u8>)> = (0..3)
        .map(|f| {
            let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
            scene.render(f, &mut l, &mut r);
            (l, r)
        })
        .collect();

    // The Rust detector: the whole search in the first frame, then tracking.
    let layout = CnsLayout::new(w, h).unwrap();
    let mut cns = vec![0u8; layout.buffer_len()];
    let mut detector: Box<Detector<SEARCH_CANDIDATES>> = Box::new(Detector::new(DetectorParams {
        patches_per_frame: u32::MAX,
        ..DetectorParams::default()
    }));
    let mut want = Vec::new();
    for (l, r) in &frames {
        layout
            .compute(&pair(l, r, w, h, 0), &CnsConfig::default(), &mut cns)
            .unwrap();
        let mut scorer = layout
            .scorer::<SCORER_VERTICES, SCORER_POINTS>(&cns, &model, scene.rig)
            .unwrap();
        want.push(detector.frame(&mut scorer));
    }
    assert!(
        want.iter().all(|d| matches!(d.mode, Mode::Tracking { .. })),
        "{want:?}"
    );

    // The same through the ABI.
    let mut size = 0;
    // SAFETY: writable.
    ok(unsafe { grab_detector_storage_size(w as u32, h as u32, &mut size) });
    let storage = Storage::new(size, grab_detector_storage_align());
    let mut det = null_mut();
    let rig = rig_of(&scene.rig);
    let empty = GrabDetection {
        found: false,
        response: -1.0,
        model_in_left: GrabPose::IDENTITY,
        blocks: 0,
        contrast: 0.0,
        turn_known: false,
    };
    // SAFETY: storage of the asked size and alignment; the model blob outlives the detector;
    // every other pointer is to a local.
    unsafe {
        ok(grab_detector_init(
            storage.ptr(),
            size,
            model_blob.as_ptr(),
            model_blob.len(),
            w as u32,
            h as u32,
            &mut det,
        ));
        let mut out = empty;
        assert_eq!(grab_detector_search(det, &rig, &mut out), GRAB_E_NO_PAIR);
        let mut previous: Option<GrabPose> = None;
        for (i, (l, r)) in frames.iter().enumerate() {
            ok(grab_detector_set_pair(det, &pair_of(&pair(l, r, w, h, 0))));
            let mut got = empty;
            match previous {
                None => ok(grab_detector_search(det, &rig, &mut got)),
                Some(p) => ok(grab_detector_track(det, &rig, &p, &mut got)),
            }
            let d = &want[i];
            let pose = pose_of(d.pose.as_ref().unwrap());
            assert_eq!(got.response.to_bits(), d.response.to_bits(), "frame {i}");
            assert_eq!(pose_bits(&got.model_in_left), pose_bits(&pose), "frame {i}");
            assert_eq!(got.blocks, d.blocks, "frame {i}");
            assert!(got.found);
            previous = Some(got.model_in_left);
        }
        eprintln!(
            "detector through the ABI: search {} blocks, response {:.3}; tracking {} and {} blocks",
            want[0].blocks, want[0].response, want[1].blocks, want[2].blocks
        );
        // A far-off start: tracking says so, no crash.
        let far = GrabPose {
            translation: [0.5, -0.4, 2.0],
            ..GrabPose::IDENTITY
        };
        let mut got = empty;
        ok(grab_detector_track(det, &rig, &far, &mut got));
        assert!(!got.found, "{got:?}");
    }
}

#[test]
fn detector_errors() {
    let model_blob = grab_cli::cmd::model::builtin_mug_model().unwrap();
    let scene = visible_scene();
    let (w, h) = (
        scene.rig.left.width as usize,
        scene.rig.left.height as usize,
    );
    let mut size = 0;
    // SAFETY: writable.
    ok(unsafe { grab_detector_storage_size(w as u32, h as u32, &mut size) });
    let storage = Storage::new(size, grab_detector_storage_align());
    let mut det = null_mut();
    let pixels = vec![100u8; w * h + 64];
    let good = pair_of(&pair(&pixels[..w * h], &pixels[..w * h], w, h, 0));
    let rig = rig_of(&scene.rig);
    let mut out = GrabDetection {
        found: false,
        response: 0.0,
        model_in_left: GrabPose::IDENTITY,
        blocks: 0,
        contrast: 0.0,
        turn_known: false,
    };
    // SAFETY: as in the test above; the images point into `pixels` with the lengths given, or
    // are NULL.
    unsafe {
        ok(grab_detector_init(
            storage.ptr(),
            size,
            model_blob.as_ptr(),
            model_blob.len(),
            w as u32,
            h as u32,
            &mut det,
        ));
        assert_eq!(grab_detector_set_pair(det, null()), GRAB_E_NULL);
        assert_eq!(grab_detector_set_pair(null_mut(), &good), GRAB_E_NULL);
        // A short buffer, a NULL image, a stride below the width, a zero height.
        let mut bad = good;
        bad.left.len = w * h - 1;
        assert_eq!(grab_detector_set_pair(det, &bad), GRAB_E_BAD_IMAGE);
        let mut bad = good;
        bad.right.data = null();
        assert_eq!(grab_detector_set_pair(det, &bad), GRAB_E_NULL);
        let mut bad = good;
        bad.left.stride = w as u32 - 1;
        assert_eq!(grab_detector_set_pair(det, &bad), GRAB_E_BAD_IMAGE);
        let mut bad = good;
        bad.left.height = 0;
        assert_eq!(grab_detector_set_pair(det, &bad), GRAB_E_BAD_IMAGE);
        // A valid image of another size.
        let mut other = good;
        other.left.width = w as u32 / 2;
        other.left.stride = w as u32;
        other.right = other.left;
        assert_eq!(grab_detector_set_pair(det, &other), GRAB_E_IMAGE_SIZE);
        // A stride with padding is fine.
        let mut padded = good;
        padded.left.stride = w as u32 + 8;
        padded.left.height = h as u32;
        padded.left.len = (w + 8) * (h - 1) + w;
        padded.left.data = pixels.as_ptr();
        let big = vec![7u8; (w + 8) * h];
        padded.left.data = big.as_ptr();
        ok(grab_detector_set_pair(det, &padded));
        // Bad calibrations.
        let mut bad_rig = rig;
        bad_rig.left.fx = -1.0;
        assert_eq!(
            grab_detector_search(det, &bad_rig, &mut out),
            GRAB_E_BAD_CALIBRATION
        );
        let mut bad_rig = rig;
        bad_rig.up_in_left = [0.0; 3];
        assert_eq!(
            grab_detector_search(det, &bad_rig, &mut out),
            GRAB_E_BAD_CALIBRATION
        );
        let mut bad_rig = rig;
        bad_rig.right.width += 2;
        assert_eq!(
            grab_detector_search(det, &bad_rig, &mut out),
            GRAB_E_BAD_CALIBRATION
        );
        let mut small_rig = rig;
        small_rig.left.width /= 2;
        small_rig.right.width /= 2;
        assert_eq!(
            grab_detector_search(det, &small_rig, &mut out),
            GRAB_E_IMAGE_SIZE
        );
        assert_eq!(grab_detector_search(det, null(), &mut out), GRAB_E_NULL);
        assert_eq!(grab_detector_search(det, &rig, null_mut()), GRAB_E_NULL);
        // A pose that is no rotation.
        let mut skew = GrabPose::IDENTITY;
        skew.rotation[1] = 0.5;
        assert_eq!(
            grab_detector_track(det, &rig, &skew, &mut out),
            GRAB_E_BAD_ARGUMENT
        );
        skew.rotation[1] = f32::NAN;
        assert_eq!(
            grab_detector_track(det, &rig, &skew, &mut out),
            GRAB_E_BAD_ARGUMENT
        );
        assert_eq!(out.response, 0.0, "nothing written on errors");
        // Another kind's handle, or storage that holds no detector.
        let planner_storage =
            Storage::new(grab_planner_storage_size(), grab_planner_storage_align());
        planner_storage.ptr().cast::<u8>().write_bytes(0, 64);
        assert_eq!(
            grab_detector_search(planner_storage.ptr().cast(), &rig, &mut out),
            GRAB_E_BAD_HANDLE
        );
        assert_eq!(
            grab_detector_search(storage.offset(4).cast(), &rig, &mut out),
            GRAB_E_BAD_HANDLE
        );
    }
}

#[test]
fn planner_equals_the_plan_session() {
    on_big_stack(planner_equals_the_session);
}

fn planner_equals_the_session() {
    let map_blob = grab_cli::plan_scenario::LEFT_MAP;
    let map = ReachMap::<13824>::parse(map_blob).unwrap();
    // The mug of `MapPlanSession`'s example, in front of the left hand.
    let mug = Pose::new(Mat3::from_rotation_z(1.0), Vec3::new(0.12, 0.08, -0.06));
    let joints = [1.5, 0.15, -1.2, -0.5, 0.0];
    // The mug's body and the legs (no support under it: the hand comes from below).
    let obstacles = scene_obstacles(&mug, Vec3::Z, MUG_BODY, 0.0, &[]);
    let mut session = Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default()));
    let scene = GraspScene {
        object_in_torso: mug,
        rules: &MUG_RULES,
        shoulder: ShoulderPosition::Stand,
        joints,
        obstacles: &obstacles,
    };
    let report = session.replan(&map, &scene).expect("a plan");

    let storage = Storage::new(grab_planner_storage_size(), grab_planner_storage_align());
    let mut p = null_mut();
    // SAFETY: storage of the asked size and alignment; the map is static; locals otherwise.
    unsafe {
        ok(grab_planner_init(
            storage.ptr(),
            grab_planner_storage_size(),
            map_blob.as_ptr(),
            map_blob.len(),
            &mut p,
        ));
        let mut arm = 9;
        ok(grab_planner_arm(p, &mut arm));
        assert_eq!(arm, GRAB_ARM_LEFT);
        let mut step = GrabPlanStep {
            joints: [0.0; 5],
            done: false,
        };
        assert_eq!(grab_planner_step(p, &mut step), GRAB_E_NO_TRAJECTORY);
        let mut q = std::mem::zeroed::<GrabPlanRequest>();
        ok(grab_plan_request_default(&mut q));
        q.object_in_torso = pose_of(&mug);
        q.joints = joints;
        q.support_depth = 0.0;
        let mut r = std::mem::zeroed::<GrabPlanResult>();
        ok(grab_planner_plan(p, &q, &mut r));
        let g = report.grasp.unwrap();
        assert!(r.has_grasp && r.has_search);
        assert_eq!(r.rule as usize, g.choice.rule);
        assert_eq!(r.palm, g.choice.palm.to_array());
        assert_eq!(r.reference, g.choice.reference.to_array());
        assert_eq!(r.direction, g.choice.direction.to_array());
        assert_eq!(r.score.to_bits(), g.choice.score.to_bits());
        assert_eq!(r.grasp_joints, g.joints);
        assert_eq!(r.waypoints, report.waypoints);
        assert_eq!(r.path_length.to_bits(), report.path_length.to_bits());
        let plan = report.plan.unwrap();
        assert_eq!(
            (r.nodes_expanded, r.nodes_evaluated, r.nodes_dropped),
            (plan.expanded, plan.evaluated, plan.dropped)
        );
        assert_eq!(r.cost.to_bits(), plan.cost.to_bits());
        let mut n = 0;
        ok(grab_planner_waypoints(p, null_mut(), 0, &mut n));
        assert_eq!(n, session.waypoints().len());
        let mut w = vec![
            GrabWaypoint {
                reference: [0.0; 3],
                direction: [0.0; 3]
            };
            n
        ];
        ok(grab_planner_waypoints(p, w.as_mut_ptr(), n, &mut n));
        for (a, b) in w.iter().zip(session.waypoints()) {
            assert_eq!(a.reference, b.reference.to_array());
            assert_eq!(a.direction, b.dir.to_array());
        }
        assert_eq!(
            grab_planner_waypoints(p, null_mut(), 3, &mut n),
            GRAB_E_NULL
        );
        // The follower, step by step, to the grasp.
        let mut steps = 0;
        loop {
            let want = session.step().unwrap();
            ok(grab_planner_step(p, &mut step));
            assert_eq!(step.joints, want.joints, "step {steps}");
            assert_eq!(step.done, want.done);
            steps += 1;
            if want.done || steps > 5000 {
                break;
            }
        }
        assert!(step.done);
        eprintln!(
            "planner through the ABI: {} waypoints, {:.3} m, {} nodes expanded, {steps} steps",
            r.waypoints, r.path_length, r.nodes_expanded
        );

        // Failures are codes, with the report written.
        let mut far = q;
        far.object_in_torso.translation = [0.6, 0.5, 0.4];
        let mut r2 = std::mem::zeroed::<GrabPlanResult>();
        let s = grab_planner_plan(p, &far, &mut r2);
        assert!(
            [GRAB_E_NOT_IN_MAP, GRAB_E_OUT_OF_REACH, GRAB_E_OUTSIDE_MAP].contains(&s),
            "{}",
            name(s)
        );
        assert!(!r2.has_grasp);
        assert_eq!(grab_planner_step(p, &mut step), GRAB_E_NO_TRAJECTORY);
        // Bad arguments: no report.
        let mut bad = q;
        bad.shoulder = 4;
        assert_eq!(grab_planner_plan(p, &bad, &mut r2), GRAB_E_BAD_ARGUMENT);
        let mut bad = q;
        bad.object_up = [0.0, 0.0, 2.0];
        assert_eq!(grab_planner_plan(p, &bad, &mut r2), GRAB_E_BAD_ARGUMENT);
        let mut bad = q;
        bad.joints[2] = f32::NAN;
        assert_eq!(grab_planner_plan(p, &bad, &mut r2), GRAB_E_BAD_INPUT);
        let cyl = GrabCylinder {
            a: [0.1, 0.2, -0.2],
            b: [0.1, 0.2, 0.0],
            radius: 0.01,
        };
        let many = [cyl; GRAB_MAX_OBSTACLES + 1];
        let mut bad = q;
        bad.obstacles = many.as_ptr();
        bad.obstacle_count = many.len();
        assert_eq!(grab_planner_plan(p, &bad, &mut r2), GRAB_E_TOO_MANY);
        bad.obstacle_count = 2;
        bad.obstacles = null();
        assert_eq!(grab_planner_plan(p, &bad, &mut r2), GRAB_E_NULL);
        let mut neg = [cyl];
        neg[0].radius = -1.0;
        bad.obstacles = neg.as_ptr();
        bad.obstacle_count = 1;
        assert_eq!(grab_planner_plan(p, &bad, &mut r2), GRAB_E_BAD_ARGUMENT);
        let rule = GrabGraspRule {
            point: [0.062, 0.02, 0.05],
            direction: [0.0, -1.0, 0.0],
            max_angle: 0.5,
            hand_up: [0.0, 0.0, 0.0],
        };
        let mut bad = q;
        bad.rules = &rule;
        bad.rule_count = 1;
        assert_eq!(grab_planner_plan(p, &bad, &mut r2), GRAB_E_BAD_ARGUMENT);
        // The right map is not a left one, and a truncated map is no map.
        let right = grab_cli::plan_scenario::RIGHT_MAP;
        let mut p2 = null_mut();
        ok(grab_planner_init(
            storage.ptr(),
            grab_planner_storage_size(),
            right.as_ptr(),
            right.len(),
            &mut p2,
        ));
        ok(grab_planner_arm(p2, &mut arm));
        assert_eq!(arm, GRAB_ARM_RIGHT);
        assert_eq!(
            grab_planner_init(
                storage.ptr(),
                grab_planner_storage_size(),
                right.as_ptr(),
                right.len() - 1,
                &mut p2
            ),
            GRAB_E_BAD_MAP
        );
    }
}

/// Run `f` on a thread with a large stack (the Rust API's sessions and the ABI's are built on the
/// stack side by side here).
fn on_big_stack(f: impl FnOnce() + Send + 'static) {
    let t = std::thread::Builder::new()
        .stack_size(64 << 20)
        .spawn(f)
        .unwrap();
    if let Err(e) = t.join() {
        std::panic::resume_unwind(e);
    }
}

/// The Rust controller and the ABI's, side by side, through a whole grasp on a perfect body (the
/// joints are where they were commanded), as in `tests/tests/no_alloc_grasp.rs`.
#[test]
fn controller_equals_the_rust_controller_through_the_grasp() {
    on_big_stack(controller_equals_the_rust_controller);
}

fn controller_equals_the_rust_controller() {
    let size = (640, 480);
    let shared = Shared::new().unwrap();
    let placement = shared.sampler.sample(&mut Rng::new(11), 1_000_000).unwrap();
    let config = sim_config(size);
    let pairs = render_pairs(placement.cup_in_torso, 11, size, config.gaze, 8).unwrap();
    let model = Model::from_bytes(&shared.model_blob).unwrap();
    let maps = [
        *shared.sampler.map(Arm::Left),
        *shared.sampler.map(Arm::Right),
    ];
    let mut left = Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default()));
    let mut right = Box::new(MapPlanSession::new(Arm::Right, SessionConfig::default()));
    let mut cns = vec![0u8; CnsLayout::new(size.0, size.1).unwrap().buffer_len()];
    let k = config.cameras.left;
    let gaze = config.gaze;
    let mut rust = GraspController::new(
        GraspResources {
            model: &model,
            rules: &MUG_RULES,
            maps: [Some(&maps[0]), Some(&maps[1])],
            sessions: [&mut *left, &mut *right],
            cns_buffer: &mut cns,
            extra_obstacles: &[],
        },
        config,
    )
    .unwrap();
    let setup = controller_setup(
        &shared.model_blob,
        grab_cli::plan_scenario::LEFT_MAP,
        grab_cli::plan_scenario::RIGHT_MAP,
        k,
    );
    let mut ffi = FfiController::new(&setup);
    let mut state = JointState::zeroed();
    state.position = initial_posture();
    state.position[0] = gaze[0];
    state.position[1] = gaze[1];
    let mut previous = JointCommand::hold(&state, 0.8);
    let mut seen = [false; 4];
    for cycle in 0..900u64 {
        let now = Instant::from_micros(12_000 * (cycle + 1));
        state.time = now;
        let stereo = (cycle % 3 == 0).then(|| {
            let (l, r) = &pairs[(cycle / 3) as usize % pairs.len()];
            pair(l, r, size.0, size.1, now.as_micros())
        });
        let want = rust.step(&FrameInput {
            now,
            joints: &state,
            stereo,
            previous: &previous,
        });
        let (got, phase) = ffi.step(now.as_micros(), &state, stereo.as_ref(), &previous);
        assert_eq!(got, want, "cycle {cycle}");
        assert_eq!(phase, GrabPhase::from(rust.phase()), "cycle {cycle}");
        match rust.phase() {
            Phase::Search => seen[0] = true,
            Phase::Approach { .. } => seen[1] = true,
            Phase::Close { .. } => seen[2] = true,
            Phase::Lift { .. } | Phase::Holding { .. } => seen[3] = true,
            _ => {}
        }
        state.position = want.position;
        previous = want;
    }
    assert_eq!(seen, [true; 4], "the run should go through the whole grasp");
    // The getters agree too.
    let mut est = std::mem::MaybeUninit::<GrabObjectEstimate>::uninit();
    let mut stats = std::mem::MaybeUninit::<GrabControllerStats>::uninit();
    // SAFETY: a live handle, writable outputs.
    let (est, stats) = unsafe {
        ok(grab_controller_object(ffi.handle, est.as_mut_ptr()));
        ok(grab_controller_stats(ffi.handle, stats.as_mut_ptr()));
        (est.assume_init(), stats.assume_init())
    };
    let o = rust.object().unwrap();
    assert_eq!(pose_bits(&est.in_torso), pose_bits(&pose_of(&o.in_torso)));
    assert_eq!(est.time_us, o.time.as_micros());
    let s = rust.stats();
    assert_eq!(
        (
            stats.frames,
            stats.detections,
            stats.replans,
            stats.cns_pixels
        ),
        (s.frames, s.detections, s.replans, s.cns_pixels)
    );
    assert_eq!(stats.close_started_us, s.close_started.unwrap().as_micros());
    eprintln!(
        "controller through the ABI: 900 cycles equal the Rust controller; {} frames, {} detections, {} replans, final phase {}",
        stats.frames,
        stats.detections,
        stats.replans,
        rust.phase().name()
    );
}

#[test]
fn controller_errors() {
    let shared = Shared::new().unwrap();
    let k = sim_config((640, 480)).cameras.left;
    let (lm, rm) = (
        grab_cli::plan_scenario::LEFT_MAP,
        grab_cli::plan_scenario::RIGHT_MAP,
    );
    let setup = controller_setup(&shared.model_blob, lm, rm, k);
    let mut size = 0;
    // SAFETY: writable.
    ok(unsafe { grab_controller_storage_size(k.width, k.height, &mut size) });
    let storage = Storage::new(size, grab_controller_storage_align());
    let mut h = null_mut();
    let init = |s: &GrabControllerSetup, h: &mut *mut GrabController| {
        // SAFETY: storage of the asked size; the blobs live for the test.
        unsafe { grab_controller_init(storage.ptr(), size, s, h) }
    };
    // Setups that are refused.
    let mut s = setup;
    s.left_map = setup.right_map;
    assert_eq!(init(&s, &mut h), GRAB_E_ARM_MISMATCH);
    let mut s = setup;
    s.left_map.data = null();
    s.right_map.data = null();
    assert_eq!(init(&s, &mut h), GRAB_E_NO_MAP);
    let mut s = setup;
    s.right_map.len -= 4;
    assert_eq!(init(&s, &mut h), GRAB_E_BAD_MAP);
    let mut corrupt = shared.model_blob.clone();
    corrupt[300] ^= 1;
    let mut s = setup;
    s.model = blob(&corrupt);
    assert_eq!(init(&s, &mut h), GRAB_E_BAD_MODEL);
    let mut s = setup;
    s.cameras.right.height = 240;
    assert_eq!(init(&s, &mut h), GRAB_E_BAD_CALIBRATION);
    let mut s = setup;
    s.cameras.mount.head_from_left.rotation[0] = 2.0;
    assert_eq!(init(&s, &mut h), GRAB_E_BAD_CALIBRATION);
    let mut cfg = std::mem::MaybeUninit::<GrabControllerConfig>::uninit();
    // SAFETY: writable.
    ok(unsafe { grab_controller_config_default(cfg.as_mut_ptr()) });
    // SAFETY: written by the call above.
    let cfg = unsafe { cfg.assume_init() };
    assert_eq!(cfg.gaze, [0.0, 0.5]);
    for bad in [
        GrabControllerConfig {
            lift: f32::INFINITY,
            ..cfg
        },
        GrabControllerConfig {
            lift_speed: 0.0,
            ..cfg
        },
        GrabControllerConfig {
            gaze: [0.0, 1.5],
            ..cfg
        },
        GrabControllerConfig {
            stiffness: f32::NAN,
            ..cfg
        },
        GrabControllerConfig {
            replan_angle: -0.1,
            ..cfg
        },
    ] {
        let mut s = setup;
        s.config = &bad;
        assert_eq!(init(&s, &mut h), GRAB_E_BAD_ARGUMENT, "{bad:?}");
    }
    let cyl = GrabCylinder {
        a: [0.1, 0.2, -0.2],
        b: [0.1, 0.2, 0.0],
        radius: 0.01,
    };
    let many = [cyl; GRAB_MAX_OBSTACLES + 1];
    let mut s = setup;
    s.obstacles = many.as_ptr();
    s.obstacle_count = many.len();
    assert_eq!(init(&s, &mut h), GRAB_E_TOO_MANY);
    let rules = [GrabGraspRule {
        point: [0.0; 3],
        direction: [1.0, 0.0, 0.0],
        max_angle: 0.3,
        hand_up: [0.0, 0.0, 1.0],
    }; GRAB_MAX_RULES + 1];
    let mut s = setup;
    s.rules = rules.as_ptr();
    s.rule_count = rules.len();
    assert_eq!(init(&s, &mut h), GRAB_E_TOO_MANY);
    // SAFETY: a NULL setup is refused.
    assert_eq!(
        unsafe { grab_controller_init(storage.ptr(), size, null(), &mut h) },
        GRAB_E_NULL
    );
    assert!(h.is_null());
    // A failed init leaves no controller behind.
    let mut cmd = command_of(&JointCommand::zeroed());
    let state = state_of(&JointState::zeroed());
    // SAFETY: the storage is live (the magic check refuses it: the last init failed).
    assert_eq!(
        unsafe {
            grab_controller_step(
                storage.ptr().cast(),
                0,
                &state,
                null(),
                null(),
                &mut cmd,
                null_mut(),
            )
        },
        GRAB_E_BAD_HANDLE
    );

    // A controller with its own rules and obstacles, then bad steps.
    let mut s = setup;
    let mine: Vec<GrabGraspRule> = MUG_RULES
        .iter()
        .map(|r| GrabGraspRule {
            point: r.point.to_array(),
            direction: r.direction.to_array(),
            max_angle: r.max_angle,
            hand_up: r.hand_up.to_array(),
        })
        .collect();
    s.rules = mine.as_ptr();
    s.rule_count = mine.len();
    s.obstacles = &cyl;
    s.obstacle_count = 1;
    s.config = &cfg;
    ok(init(&s, &mut h));
    drop(mine); // copied during init
    let mut phase = GrabPhase {
        kind: 99,
        arm: 0,
        since_us: 0,
    };
    let pixels = vec![90u8; 640 * 480];
    let good = pair_of(&pair(&pixels, &pixels, 640, 480, 0));
    // SAFETY: a live handle; locals or NULL otherwise.
    unsafe {
        assert_eq!(
            grab_controller_step(h, 0, null(), null(), null(), &mut cmd, &mut phase),
            GRAB_E_NULL
        );
        assert_eq!(
            grab_controller_step(h, 0, &state, null(), null(), null_mut(), &mut phase),
            GRAB_E_NULL
        );
        assert_eq!(
            grab_controller_step(null_mut(), 0, &state, null(), null(), &mut cmd, &mut phase),
            GRAB_E_NULL
        );
        let mut bad = good;
        bad.left.len = 10;
        assert_eq!(
            grab_controller_step(h, 0, &state, &bad, null(), &mut cmd, &mut phase),
            GRAB_E_BAD_IMAGE
        );
        let mut small = good;
        small.left.width = 320;
        small.right.width = 320;
        assert_eq!(
            grab_controller_step(h, 0, &state, &small, null(), &mut cmd, &mut phase),
            GRAB_E_IMAGE_SIZE
        );
        assert_eq!(phase.kind, 99, "nothing written on errors");
        // `previous` NULL, the phase not wanted, `command` the same struct as `previous`.
        ok(grab_controller_step(
            h,
            1000,
            &state,
            &good,
            null(),
            &mut cmd,
            null_mut(),
        ));
        let prev: *mut GrabJointCommand = &mut cmd;
        ok(grab_controller_step(
            h,
            13000,
            &state,
            null(),
            prev,
            prev,
            &mut phase,
        ));
        assert_eq!(phase.kind, GRAB_PHASE_GAZE);
        ok(grab_controller_phase(h, &mut phase));
        let mut est = std::mem::zeroed::<GrabObjectEstimate>();
        assert_eq!(grab_controller_object(h, &mut est), GRAB_E_NONE);
        // The limiter.
        let mut wanted = cmd;
        wanted.position[2] += 1.0;
        wanted.position[3] = f32::NAN;
        let mut n = 0;
        ok(grab_limit_command(&cmd, &mut wanted, 0.012, &mut n));
        assert!(n >= 2, "{n}");
        assert_eq!(wanted.position[3], cmd.position[3]);
        assert!(wanted.position[2] - cmd.position[2] < 0.1);
        assert_eq!(
            grab_limit_command(null(), &mut wanted, 0.012, &mut n),
            GRAB_E_NULL
        );
        // A detector's handle is not a controller's.
        let mut d = 0;
        ok(grab_detector_storage_size(640, 480, &mut d));
        let ds = Storage::new(d, grab_detector_storage_align());
        let mut det = null_mut();
        ok(grab_detector_init(
            ds.ptr(),
            d,
            shared.model_blob.as_ptr(),
            shared.model_blob.len(),
            640,
            480,
            &mut det,
        ));
        assert_eq!(
            grab_controller_step(det.cast(), 0, &state, null(), null(), &mut cmd, &mut phase),
            GRAB_E_BAD_HANDLE
        );
        assert_eq!(
            grab_controller_phase(storage.offset(8).cast(), &mut phase),
            GRAB_E_BAD_HANDLE
        );
    }
}
