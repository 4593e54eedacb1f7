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
            "pictures": [stereo_png.display().to_string(), motion_svg.display().to_string()],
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
    println!("  This build drives the arm through a fixed script to check the robot link;");
    println!("  detection and grasp planning plug into the same frame loop.");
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
    Ok(())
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
