//! Fixed per-frame work for instruction counts on the robot's builds (`scripts/instructions`
//! runs this under `valgrind --tool=callgrind --collect-atstart=no --toggle-collect=*stage_*`).
//!
//! `stage_counts STAGE` sets up deterministic inputs (seed 2026: the simulated NAO's first
//! stereo pair, the Table I scenes, the committed maps), then calls one `#[inline(never)]`
//! function named `stage_<STAGE>` the stated number of times, and prints
//! `{"stage": .., "calls": N}`; the script divides callgrind's total by `calls`. Stages:
//!
//! | stage | what one call does |
//! |---|---|
//! | `cns_vga_<kernel>` | the CNS image of one 640×480 camera image with that kernel (scalar, sse2, ssse3, avx2) |
//! | `cns_half` | the half-resolution level: `half_image` and its CNS (best kernel) |
//! | `patch_scan` | one patch of the global search's scan (all its distances, 8×8 blocks, half resolution) on a rendered VGA scene with the mug fully visible (the first of `grab bench`'s detector scenes): every patch but the last, whose call also finishes the search |
//! | `track_refine` | one tracking refinement (`refine` with the tracking parameters, full model) on that scene from the true pose 3 mm off, as `grab bench`'s `detect_track_frame`: calls = 4 |
//! | `plan_table_i` | one Table I row-1 plan (A* alone) of each of the 9 scenes: calls = 9 |
//! | `replan` | one `PlanSession::replan` (grasp selection, A*, waypoints, spline) from rest |
//! | `frames` | the closed loop (`GraspController` on the simulated NAO) until the cup is lifted: `stage_search_frame` for every cycle with a new pair while searching, `stage_track_frame` while approaching (tracking, re-plan when due, motion), `stage_motion_cycle` for the cycles between pairs |
//!
//! Nothing here reads a clock: the counts are the same on every run.

use glam::{Mat3, Vec3};
use grab_cli::bench::plan::{case_params, case_requests, cases, TABLE_I};
use grab_cli::cmd::detect::CnsLevels;
use grab_cli::formats::image::GrayBuf;
use grab_cli::grasp_trial::{sim_config, Shared};
use grab_cli::plan_scenario::LEFT_MAP;
use grab_core::controller::{Controller, FrameInput};
use grab_core::detect::global::{GlobalParams, GlobalSearch, SearchProgress};
use grab_core::detect::local::{refine, LocalParams};
use grab_core::detect::tracker::DetectorParams;
use grab_core::detect::{Shape, StereoScorer};
use grab_core::geometry::Pose;
use grab_core::grasp::{leg_obstacles, object_obstacle, MapSpace, MUG_BODY, MUG_RULES};
use grab_core::grasp_controller::{stereo_cns::CnsLayout, GraspController, GraspResources, Phase};
use grab_core::image::GrayImage;
use grab_core::joints::Arm;
use grab_core::model::blob::Model;
use grab_core::plan::astar::{HandModel, Planner};
use grab_core::plan::session::{GraspScene, MapPlanSession, SessionConfig};
use grab_core::plan::spline::Waypoint;
use grab_core::reach::{ReachMap, ShoulderPosition};
use grab_core::robot::JointCommand;
use grab_core::vision::cns::{cns_len, compute_cns_with, CnsConfig};
use grab_core::vision::kernels::Kernel;
use grab_core::vision::pyramid::half_image;
use grab_hal::camera::StereoCamera;
use grab_hal::frame_loop::FrameLoop;
use grab_hal_mock::render::RandomScene;
use grab_hal_mock::sim::{SimConfig, SimNao};
use std::hint::black_box;

const SEED: u64 = 2026;

fn usage() -> ! {
    eprintln!(
        "usage: stage_counts cns_vga_scalar|cns_vga_sse2|cns_vga_ssse3|cns_vga_avx2|cns_half|patch_scan|track_refine|plan_table_i|replan|frames"
    );
    std::process::exit(2)
}

fn main() {
    let stage = std::env::args().nth(1).unwrap_or_else(|| usage());
    let calls: Vec<(&str, u32)> = match stage.as_str() {
        s if s.starts_with("cns_vga_") => {
            let kernel = Kernel::from_name(&s["cns_vga_".len()..]).unwrap_or_else(|| usage());
            if kernel.or_scalar() != kernel {
                eprintln!("this CPU cannot run the {} kernel", kernel.name());
                std::process::exit(3);
            }
            let (img, w, h) = first_image();
            let mut out = vec![0u8; cns_len(w, h).unwrap()];
            let view = GrayImage::new_checked(&img, w, h, w).unwrap();
            stage_cns_vga(kernel, &view, &mut out);
            vec![("cns_vga", 1)]
        }
        "cns_half" => {
            let (img, w, h) = first_image();
            let view = GrayImage::new_checked(&img, w, h, w).unwrap();
            let mut half = vec![0u8; (w / 2) * (h / 2)];
            let mut out = vec![0u8; cns_len(w / 2, h / 2).unwrap()];
            stage_cns_half(&view, &mut half, &mut out);
            vec![("cns_half", 1)]
        }
        "patch_scan" => vec![("patch_scan", patch_scan())],
        "track_refine" => vec![("track_refine", track_refine())],
        "plan_table_i" => vec![("plan_table_i", plan_table_i())],
        "replan" => {
            replan();
            vec![("replan", 1)]
        }
        "frames" => frames(),
        _ => usage(),
    };
    let calls: Vec<String> = calls
        .iter()
        .map(|(name, n)| format!("\"{name}\": {n}"))
        .collect();
    println!(
        "{{\"stage\": \"{stage}\", \"calls\": {{{}}}}}",
        calls.join(", ")
    );
}

/// The simulated NAO's first left image (VGA), as a packed buffer.
fn first_image() -> (Vec<u8>, usize, usize) {
    let shared = Shared::new().expect("built-in mug and maps");
    let sim = SimNao::new(SimConfig {
        seed: SEED,
        ..SimConfig::default()
    });
    let cup = placement(&shared);
    grab_cli::cup_world::install(&sim, cup, SEED).expect("cup world");
    let mut cam = sim.camera();
    let pair = cam.read_pair().expect("a pair");
    let img = pair.left.image;
    let (w, h) = (img.width(), img.height());
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        data.extend_from_slice(img.row(y));
    }
    (data, w, h)
}

fn placement(shared: &Shared) -> Pose {
    shared
        .sampler
        .sample(&mut grab_hal_mock::rng::Rng::new(SEED), 10_000_000)
        .expect("a graspable pose")
        .cup_in_torso
}

#[inline(never)]
fn stage_cns_vga(kernel: Kernel, img: &GrayImage<'_>, out: &mut [u8]) {
    black_box(compute_cns_with(kernel, black_box(img), &CnsConfig::default(), out).is_ok());
}

#[inline(never)]
fn stage_cns_half(img: &GrayImage<'_>, half: &mut [u8], out: &mut [u8]) {
    let (w, h) = half_image(black_box(img), half).expect("half level");
    let view = GrayImage::new_checked(half, w, h, w).expect("packed");
    black_box(compute_cns_with(Kernel::best(), &view, &CnsConfig::default(), out).is_ok());
}

/// The first rendered scene with the mug fully visible in both cameras (seeds from 501, as
/// `grab bench`'s detector stages), its CNS levels and the true pose (model in left camera).
fn detector_scene() -> (RandomScene, CnsLevels, Pose) {
    let mesh = grab_hal_mock::mug::mug();
    let mut seed = 500u64;
    loop {
        seed += 1;
        let s = RandomScene::generate(seed, &mesh, Vec3::Z, true);
        let v = s.object_visibility().expect("a positive scene");
        if !(v.in_view && v.left >= 0.95 && v.right >= 0.95) {
            continue;
        }
        let (w, h) = (s.rig.left.width as usize, s.rig.left.height as usize);
        let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
        s.render(0, &mut l, &mut r);
        let buf = |data| GrayBuf {
            data,
            width: w,
            height: h,
        };
        let levels = CnsLevels::compute(&buf(l), &buf(r)).expect("VGA");
        let truth = s.model_in_left().expect("a positive scene");
        return (s, levels, truth);
    }
}

fn patch_scan() -> u32 {
    let (scene, levels, _) = detector_scene();
    let blob = grab_cli::cmd::model::builtin_mug_model().expect("the mug builds");
    let model = Model::from_bytes(&blob).expect("valid blob");
    let mut scorer = levels.scorer(&model, scene.rig).expect("scorer");
    let params = DetectorParams::default();
    let mut search: Box<GlobalSearch<8>> = Box::new(GlobalSearch::new());
    let mut calls = 0;
    // A step of 0 patches reports progress; the last patch is left (its call also finishes).
    loop {
        match search.step(scorer.as_mut(), &params.global, 0) {
            SearchProgress::Scanning { done, total } if done + 1 < total => {}
            _ => break,
        }
        stage_patch_scan(&mut search, scorer.as_mut(), &params.global);
        calls += 1;
    }
    calls
}

#[inline(never)]
fn stage_patch_scan<S: StereoScorer>(
    search: &mut GlobalSearch<8>,
    scorer: &mut S,
    params: &GlobalParams,
) {
    black_box(search.step(black_box(scorer), params, 1));
}

fn track_refine() -> u32 {
    let (scene, levels, truth) = detector_scene();
    let blob = grab_cli::cmd::model::builtin_mug_model().expect("the mug builds");
    let model = Model::from_bytes(&blob).expect("valid blob");
    let mut scorer = levels.scorer(&model, scene.rig).expect("scorer");
    let params = DetectorParams::default();
    // Tracking from last frame's pose, 3 mm off.
    let start = Pose::new(
        truth.rotation,
        truth.translation + Vec3::new(0.003, -0.002, 0.002),
    );
    const CALLS: u32 = 4;
    for _ in 0..CALLS {
        stage_track_refine(scorer.as_mut(), &start, &params.track);
    }
    CALLS
}

#[inline(never)]
fn stage_track_refine<S: StereoScorer>(scorer: &mut S, start: &Pose, params: &LocalParams) {
    black_box(refine(black_box(scorer), Shape::Full, start, params));
}

fn plan_table_i() -> u32 {
    let map = ReachMap::<13824>::parse(LEFT_MAP).expect("committed map");
    let space = MapSpace::new(&map, ShoulderPosition::Stand);
    let hand_model = HandModel::nao_open();
    let cases = cases(&map);
    let params = case_params(&cases, TABLE_I[0].1);
    let requests = case_requests(&cases, &params, &hand_model);
    let mut planner = Box::new(Planner::<13824, 216, 8192>::new());
    let mut path = heapless::Vec::<Waypoint, 128>::new();
    for r in &requests {
        stage_plan_table_i(&mut planner, &space, r, &mut path);
    }
    requests.len() as u32
}

#[inline(never)]
fn stage_plan_table_i(
    planner: &mut Planner<13824, 216, 8192>,
    space: &MapSpace<'_, '_, 13824>,
    request: &grab_core::plan::astar::PlanRequest<'_>,
    path: &mut heapless::Vec<Waypoint, 128>,
) {
    black_box(planner.plan(space, black_box(request), path).is_ok());
}

fn replan() {
    let map = ReachMap::<13824>::parse(LEFT_MAP).expect("committed map");
    let mug = Pose::new(Mat3::from_rotation_z(1.0), Vec3::new(0.12, 0.08, -0.06));
    let [l, r] = leg_obstacles();
    let obstacles = [object_obstacle(&mug, Vec3::Z, MUG_BODY.0, MUG_BODY.1), l, r];
    let mut session = Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default()));
    let scene = GraspScene {
        object_in_torso: mug,
        rules: &MUG_RULES,
        shoulder: ShoulderPosition::Stand,
        joints: [1.5, 0.15, -1.2, -0.5, 0.0],
        obstacles: &obstacles,
    };
    stage_replan(&mut session, &map, &scene);
}

#[inline(never)]
fn stage_replan(session: &mut MapPlanSession, map: &ReachMap<'_, 13824>, scene: &GraspScene<'_>) {
    black_box(session.replan(map, black_box(scene)).is_ok());
}

/// The controller, its cycles sorted by what they do.
struct Counted<'c, 'a> {
    controller: &'c mut GraspController<'a>,
    search: u32,
    track: u32,
    motion: u32,
}

impl Controller for Counted<'_, '_> {
    fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
        match (input.stereo.is_some(), self.controller.phase()) {
            (true, Phase::Search) => {
                self.search += 1;
                stage_search_frame(self.controller, input)
            }
            (true, Phase::Approach { .. }) => {
                self.track += 1;
                stage_track_frame(self.controller, input)
            }
            (false, Phase::Approach { .. }) => {
                self.motion += 1;
                stage_motion_cycle(self.controller, input)
            }
            _ => self.controller.step(input),
        }
    }
}

#[inline(never)]
fn stage_search_frame(c: &mut GraspController<'_>, input: &FrameInput<'_>) -> JointCommand {
    // A distinct constant keeps LLVM from merging the three identical wrappers into one symbol.
    black_box(1u8);
    c.step(black_box(input))
}

#[inline(never)]
fn stage_track_frame(c: &mut GraspController<'_>, input: &FrameInput<'_>) -> JointCommand {
    // A distinct constant keeps LLVM from merging the three identical wrappers into one symbol.
    black_box(2u8);
    c.step(black_box(input))
}

#[inline(never)]
fn stage_motion_cycle(c: &mut GraspController<'_>, input: &FrameInput<'_>) -> JointCommand {
    // A distinct constant keeps LLVM from merging the three identical wrappers into one symbol.
    black_box(3u8);
    c.step(black_box(input))
}

fn frames() -> Vec<(&'static str, u32)> {
    let shared = Shared::new().expect("built-in mug and maps");
    let cup = placement(&shared);
    let model = Model::from_bytes(&shared.model_blob).expect("built-in mug");
    let sim = SimNao::new(SimConfig {
        seed: SEED,
        ..SimConfig::default()
    });
    let _world = grab_cli::cup_world::install(&sim, cup, SEED).expect("cup world");
    let maps = [
        *shared.sampler.map(Arm::Left),
        *shared.sampler.map(Arm::Right),
    ];
    let mut left = Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default()));
    let mut right = Box::new(MapPlanSession::new(Arm::Right, SessionConfig::default()));
    let size = (SimConfig::default().width, SimConfig::default().height);
    let config = sim_config(size);
    let layout = CnsLayout::new(size.0, size.1).expect("camera size");
    let mut cns = vec![0u8; layout.buffer_len()];
    let resources = GraspResources {
        model: &model,
        rules: &MUG_RULES,
        maps: [Some(&maps[0]), Some(&maps[1])],
        sessions: [&mut *left, &mut *right],
        cns_buffer: &mut cns,
        extra_obstacles: &[],
    };
    let mut controller = GraspController::new(resources, config).expect("controller");
    let mut counted = Counted {
        controller: &mut controller,
        search: 0,
        track: 0,
        motion: 0,
    };
    let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
    // 20 simulated seconds at most; the grasp takes about 5.
    for _ in 0..1700 {
        let _ = lp.cycle(&mut counted);
        if matches!(
            counted.controller.phase(),
            Phase::Close { .. } | Phase::Lift { .. }
        ) {
            break;
        }
    }
    vec![
        ("search_frame", counted.search),
        ("track_frame", counted.track),
        ("motion_cycle", counted.motion),
    ]
}
