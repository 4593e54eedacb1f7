//! `grab demo`: the main job on the simulated NAO.

use std::path::PathBuf;

use clap::Args;
use grab_core::controller::{KeyPosture, PostureController, PosturePhase};
use grab_core::joints::{Arm, Joint};
use grab_hal::camera::StereoCamera;
use grab_hal::frame_loop::{FrameLoop, StereoStatus};
use grab_hal_mock::faults::Faults;
use grab_hal_mock::sim::{SimConfig, SimNao};

use super::CmdResult;
use crate::cli_err;
use crate::figures::{line_plot_svg, write_text, Rgb, Series};

/// Arguments of `grab demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Seed of the simulation (noise, scene, faults): the same seed gives the same run.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder for the pictures.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Inject faults (5 % dropped frames, 5 % skewed pairs, 2 % bus timeouts, 2 % stale states).
    #[arg(long)]
    faults: bool,
    /// Print a JSON summary instead of the readable account.
    #[arg(long)]
    json: bool,
    /// Give up after this many seconds of simulated time.
    #[arg(long, default_value_t = 20.0)]
    max_seconds: f64,
}

/// The arm script of the link check: reach forward with an open hand, close it, come back.
const SCRIPT: [KeyPosture; 3] = [
    KeyPosture {
        arm: [0.35, 0.25, -1.0, -0.7, 0.0],
        hand: 1.0,
        dwell_us: 300_000,
    },
    KeyPosture {
        arm: [0.35, 0.25, -1.0, -0.7, 0.0],
        hand: 0.0,
        dwell_us: 300_000,
    },
    KeyPosture {
        arm: [1.5, 0.15, -1.2, -0.5, 0.0],
        hand: 0.0,
        dwell_us: 0,
    },
];

const PHASE_NAMES: [&str; 3] = ["reach forward, open hand", "close hand", "return to rest"];

/// Run the demo.
pub fn run(args: &DemoArgs) -> CmdResult {
    if !(args.max_seconds.is_finite() && args.max_seconds > 0.0) {
        return Err(cli_err!(
            "--max-seconds must be a positive number of seconds"
        ));
    }
    let faults = if args.faults {
        Faults::rough()
    } else {
        Faults::none()
    };
    let sim = SimNao::new(SimConfig {
        seed: args.seed,
        faults,
        ..SimConfig::default()
    });
    let config = sim.config();

    // The first stereo pair, as the robot sees it.
    let mut probe = sim.camera();
    let first = probe
        .read_pair()
        .map_err(|e| cli_err!("the simulated camera failed: {e:?}"))?;
    let left = Rgb::from_gray(first.left.image.data(), config.width, config.height);
    let right = Rgb::from_gray(first.right.image.data(), config.width, config.height);
    let stereo_png = args.out.join("stereo_pair.png");
    Rgb::side_by_side(&left, &right, 8).write_png(&stereo_png)?;

    let mut controller = PostureController::new(Arm::Left, &SCRIPT, 0.4);
    let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
    let mut lines = Vec::new();
    let mut phase = controller.phase();
    let mut phase_start = (sim.time(), 0u64, 0u64);
    let mut cycles = 0u64;
    let mut frames = 0u64;
    let mut bus_errors = 0u64;
    let mut samples: Vec<(f64, [f32; 3])> = Vec::new();
    let pitch = Joint::LShoulderPitch.index();
    let roll = Joint::LElbowRoll.index();
    let hand = Joint::LHand.index();
    let t0 = std::time::Instant::now();
    while controller.phase() != PosturePhase::Done {
        if sim.time().as_micros() as f64 * 1e-6 > args.max_seconds {
            return Err(cli_err!(
                "the arm did not finish its script within {} s of simulated time",
                args.max_seconds
            ));
        }
        match lp.cycle(&mut controller) {
            Ok(r) => {
                cycles += 1;
                if r.stereo == StereoStatus::New {
                    frames += 1;
                }
            }
            Err(_) => bus_errors += 1,
        }
        let b = sim.body();
        samples.push((
            sim.time().as_micros() as f64 * 1e-6,
            [b.position[pitch], b.position[roll], b.position[hand]],
        ));
        let now_phase = controller.phase();
        if phase_index(now_phase) != phase_index(phase) {
            if let Some(i) = phase_index(phase) {
                let secs = sim.time().seconds_since(phase_start.0);
                lines.push((
                    PHASE_NAMES[i],
                    cycles - phase_start.1,
                    frames - phase_start.2,
                    secs,
                ));
            }
            phase_start = (sim.time(), cycles, frames);
        }
        phase = now_phase;
    }
    let compute = t0.elapsed();
    let body = sim.body();
    let stats = lp.stats();
    let counters = sim.counters();

    let svg = line_plot_svg(
        "Simulated left arm (true positions)",
        "time [s]",
        "angle [rad] / hand opening",
        &[
            Series {
                name: "LShoulderPitch",
                color: "#1f77b4",
                points: series(&samples, 0),
            },
            Series {
                name: "LElbowRoll",
                color: "#d62728",
                points: series(&samples, 1),
            },
            Series {
                name: "LHand",
                color: "#2ca02c",
                points: series(&samples, 2),
            },
        ],
    );
    let motion_svg = args.out.join("arm_motion.svg");
    write_text(&motion_svg, &svg)?;
    let det = detect_in_rendered_scene(args.seed, &args.out)?;

    if args.json {
        let v = serde_json::json!({
            "seed": args.seed,
            "simulated_s": sim.time().as_micros() as f64 * 1e-6,
            "cycles": cycles,
            "frames": frames,
            "bus_errors": bus_errors,
            "stale_states": stats.stale_states,
            "camera_dropped": stats.camera_dropped,
            "camera_skew": stats.camera_skew,
            "limited_cycles": stats.limited,
            "phases": lines.iter().map(|(n, c, f, s)| serde_json::json!({"phase": n, "cycles": c, "frames": f, "seconds": s})).collect::<Vec<_>>(),
            "detection": {
                "scene_seed": det.scene_seed,
                "found": det.found,
                "response": det.response,
                "model_in_left": crate::formats::calib::pose_json(&det.pose),
                "translation_error_mm": det.errors.translation * 1e3,
                "up_error_deg": det.errors.up.to_degrees(),
                "about_up_error_deg": det.errors.about_up.to_degrees(),
                "search_ms": det.search_ms,
            },
            "pictures": [stereo_png.display().to_string(), motion_svg.display().to_string(), det.picture.display().to_string()],
            "compute_ms": compute.as_secs_f64() * 1e3,
        });
        println!("{v}");
        return Ok(());
    }
    println!("grab demo — simulated NAO, seed {}", args.seed);
    println!(
        "  camera: {}x{} stereo at 30 Hz; joint bus at {:.0} Hz{}",
        config.width,
        config.height,
        1e6 / config.bus_period_us as f64,
        if args.faults { "; faults injected" } else { "" }
    );
    println!("  The arm runs a fixed script to check the robot link; the closed grasp loop");
    println!("  (detection → planning → motion in one controller) is issue #9.");
    let t = det.pose.translation;
    println!(
        "  detection (rendered scene {}): {} the mug at ({:.3}, {:.3}, {:.3}) m in the left camera, response {:.2}, in {:.1} ms",
        det.scene_seed,
        if det.found { "found" } else { "did not find" },
        t.x,
        t.y,
        t.z,
        det.response,
        det.search_ms
    );
    println!(
        "    error against the truth: {:.1} mm, up axis {:.1}°, turn about up {:.1}°",
        det.errors.translation * 1e3,
        det.errors.up.to_degrees(),
        det.errors.about_up.to_degrees()
    );
    for (name, c, f, s) in &lines {
        println!("  phase {name:<26} {c:>4} bus cycles, {f:>3} stereo frames, {s:5.2} s");
    }
    println!(
        "  final left arm: pitch {:.3}, elbow roll {:.3}, hand {:.2} (closed = 0)",
        body.position[pitch], body.position[roll], body.position[hand]
    );
    println!(
        "  loop: {} cycles, {} frames, {} bus errors, {} stale states, {} dropped / {} skewed pairs, {} limited cycles",
        stats.cycles,
        stats.frames,
        bus_errors,
        stats.stale_states,
        stats.camera_dropped,
        stats.camera_skew,
        stats.limited
    );
    println!(
        "  simulation served {} states and {} frames in {:.1} s simulated, {:.1} ms of compute",
        counters.states,
        counters.frames,
        sim.time().as_micros() as f64 * 1e-6,
        compute.as_secs_f64() * 1e3
    );
    println!("  pictures: {} (first stereo pair)", stereo_png.display());
    println!("            {} (arm motion)", motion_svg.display());
    println!(
        "            {} (detected contour over both images)",
        det.picture.display()
    );
    Ok(())
}

/// What the demo's detection step found.
struct DemoDetection {
    scene_seed: u64,
    found: bool,
    response: f32,
    pose: grab_core::geometry::Pose,
    errors: grab_core::detect::pose_ops::PoseErrors,
    search_ms: f64,
    picture: PathBuf,
}

/// Render a cluttered scene with the mug fully in view of both cameras (the first such scene
/// from `seed` on), run the detector on it and draw the result into `out/detection.png`.
fn detect_in_rendered_scene(seed: u64, out: &std::path::Path) -> CmdResult<DemoDetection> {
    use grab_core::detect::pose_ops::pose_errors;
    use grab_core::detect::tracker::DetectorParams;
    use grab_core::model::blob::Model;
    use grab_hal_mock::render::RandomScene;
    let mesh = grab_hal_mock::mug::mug();
    let blob = super::model::builtin_mug_model()?;
    let model = Model::from_bytes(&blob).map_err(|e| cli_err!("built-in mug: {e}"))?;
    let mut scene_seed = seed.wrapping_mul(7919);
    let scene = loop {
        let s = RandomScene::generate(scene_seed, &mesh, glam::Vec3::Z, true);
        match s.object_visibility() {
            Some(v) if v.in_view && v.left >= 0.95 && v.right >= 0.95 => break s,
            _ => scene_seed = scene_seed.wrapping_add(1),
        }
    };
    let (w, h) = (
        scene.rig.left.width as usize,
        scene.rig.left.height as usize,
    );
    let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
    scene.render(0, &mut l, &mut r);
    let gray = |data| crate::formats::image::GrayBuf {
        data,
        width: w,
        height: h,
    };
    let (l, r) = (gray(l), gray(r));
    let params = DetectorParams::default();
    let d = super::detect::detect_pair(&model, scene.rig, &l, &r, &params)?;
    let truth = scene.model_in_left().expect("a scene with the mug");
    let found = d.response >= params.accept;
    let picture = out.join("detection.png");
    super::detect::draw_detection(&model, scene.rig, (&l, &r), &d.pose, found, &picture)?;
    Ok(DemoDetection {
        scene_seed,
        found,
        response: d.response,
        pose: d.pose,
        errors: pose_errors(&truth, &d.pose, model.up()),
        search_ms: d.search_us * 1e-3,
        picture,
    })
}

fn phase_index(p: PosturePhase) -> Option<usize> {
    match p {
        PosturePhase::Moving(i) | PosturePhase::Dwelling(i, _) => Some(i),
        PosturePhase::Done => None,
    }
}

fn series(samples: &[(f64, [f32; 3])], k: usize) -> Vec<(f64, f64)> {
    samples.iter().map(|(t, v)| (*t, v[k] as f64)).collect()
}
