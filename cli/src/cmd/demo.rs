//! `grab demo`: the whole grasp, closed-loop, on the simulated NAO — and, with `--trials`, the
//! paper's system experiment (V.C).

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use clap::Args;
use grab_core::detect::pose_ops::pose_errors;
use grab_core::grasp_controller::Stage;
use grab_core::joints::Arm;
use grab_hal_mock::faults::Faults;
use grab_hal_mock::rng::Rng;
use serde_json::{json, Value};

use super::CmdResult;
use crate::cli_err;
use crate::figures::{histogram_svg, line_plot_svg, write_text, Series, Shape};
use crate::grasp_trial::{run_trial, Shared, TrialOptions, TrialResult};

/// Arguments of `grab demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Seed of everything random (cup placement, noise, faults): the same seed gives the same run.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder for the pictures (and, with --trials, the detailed report `trials.json`).
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Inject faults: 5 % dropped frames, 5 % skewed pairs, 2 % bus timeouts, 2 % stale states.
    #[arg(long)]
    faults: bool,
    /// Print JSON instead of the readable account (with --trials: exactly the contract's keys).
    #[arg(long)]
    json: bool,
    /// Give up a grasp after this many seconds of simulated time.
    #[arg(long, default_value_t = 30.0)]
    max_seconds: f64,
    /// Run the system experiment: N grasps of cups placed at random in the graspable workspace;
    /// reports the success rate, the time from first detection to the lift and the compute per
    /// frame, and draws the histogram of grasp times (the paper's Fig. 13).
    #[arg(long)]
    trials: Option<usize>,
    /// Trials run in parallel (default: the number of CPUs). Each trial's compute is timed on its
    /// own thread; use 1 for timings free of a neighbour.
    #[arg(long)]
    jobs: Option<usize>,
    /// Without --trials: run trial I of the seed's experiment instead of trial 0, e.g. one that
    /// `trials.json` lists as failed (`grab demo --seed S --trial I` repeats it exactly, with
    /// pictures).
    #[arg(long, default_value_t = 0, conflicts_with = "trials")]
    trial: u64,
}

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
    let shared = Shared::new()?;
    match args.trials {
        Some(0) => Err(cli_err!("--trials must be at least 1")),
        Some(n) => run_trials(args, &shared, n, faults),
        None => run_one(args, &shared, faults),
    }
}

/// Where trial `i` of seed `seed` puts its cup and how it seeds the simulation.
fn trial_setup(shared: &Shared, seed: u64, i: u64) -> CmdResult<(grab_core::geometry::Pose, u64)> {
    placement(&shared.sampler, seed, i)
}

/// Where trial `i` of seed `seed` puts its cup and how it seeds the simulation (also what
/// `grab robot --sim --seed S` puts in front of the robot).
pub fn placement(
    sampler: &crate::trials::WorkspaceSampler,
    seed: u64,
    i: u64,
) -> CmdResult<(grab_core::geometry::Pose, u64)> {
    let mut rng = Rng::new(seed).fork(i);
    let sim_seed = rng.next_u64();
    let placement = sampler
        .sample(&mut rng, 1_000_000)
        .ok_or_else(|| cli_err!("no graspable cup pose in 10⁶ draws: the workspace is empty"))?;
    Ok((placement.cup_in_torso, sim_seed))
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn sorted(v: &[f64]) -> Vec<f64> {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s
}

fn median_p99(v: &[f64]) -> Value {
    let s = sorted(v);
    json!({"median": percentile(&s, 0.5), "p99": percentile(&s, 0.99)})
}

fn run_one(args: &DemoArgs, shared: &Shared, faults: Faults) -> CmdResult {
    let (cup, sim_seed) = trial_setup(shared, args.seed, args.trial)?;
    let opts = TrialOptions {
        faults,
        max_seconds: args.max_seconds,
        record: true,
        ..TrialOptions::new(sim_seed)
    };
    let r = run_trial(shared, cup, &opts)?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| cli_err!("cannot create {}: {e}", args.out.display()))?;
    let mut pictures: Vec<(PathBuf, &str)> = Vec::new();
    let model_blob = &shared.model_blob;
    let model = grab_core::model::blob::Model::from_bytes(model_blob)
        .map_err(|e| cli_err!("built-in mug: {e}"))?;
    let mut detection_json = Value::Null;
    if let Some(d) = &r.detection {
        let path = args.out.join("detection.png");
        super::detect::draw_detection(&model, d.rig, (&d.left, &d.right), &d.in_left, true, &path)?;
        pictures.push((path, "the first detection over both images"));
        let e = pose_errors(&cup, &d.in_torso, model.up());
        detection_json = json!({
            "frame": d.frame,
            "response": d.response,
            "translation_error_mm": e.translation * 1e3,
            "up_error_deg": e.up.to_degrees(),
            "about_up_error_deg": e.about_up.to_degrees(),
        });
    }
    if let Some(mut fig) = r.plan_figure.clone() {
        if let Some(arm) = r.arm {
            fig.shapes.push(palm_track(arm, &r.samples));
        }
        let path = args.out.join("plan.svg");
        fig.write(&path)?;
        pictures.push((
            path,
            "the first plan, top view (the palm as it moved in green)",
        ));
    }
    let path = args.out.join("arm_motion.svg");
    write_text(&path, &motion_svg(&r))?;
    pictures.push((path, "the arm's joints and the hand over time"));

    let stages: serde_json::Map<String, Value> = Stage::ALL
        .iter()
        .enumerate()
        .map(|(i, s)| (s.name().to_string(), median_p99(&r.stage_ms_per_frame[i])))
        .collect();
    if args.json {
        let v = json!({
            "seed": args.seed,
            "success": r.success,
            "collisions": r.collisions,
            "limit_violations": r.limit_violations,
            "time_to_grasp_s": r.time_to_grasp_s,
            "final_phase": r.final_phase.name(),
            "arm": r.arm.map(|a| format!("{a:?}").to_lowercase()),
            "cup_in_torso": crate::formats::calib::pose_json(&cup),
            "detection": detection_json,
            "phases": r.phases.iter().map(|p| json!({"phase": p.name, "cycles": p.cycles, "frames": p.frames, "seconds": p.seconds, "compute_ms": p.compute_ms})).collect::<Vec<_>>(),
            "compute_ms_per_frame": median_p99(&r.compute_ms_per_frame),
            "stages_ms_per_frame": stages,
            "simulated_s": r.simulated_s,
            "pictures": pictures.iter().map(|(p, _)| p.display().to_string()).collect::<Vec<_>>(),
        });
        println!("{v}");
        return Ok(());
    }
    let t = cup.translation;
    let handle = cup.rotation.x_axis;
    println!(
        "grab demo — the whole grasp on the simulated NAO, seed {}{}",
        args.seed,
        if args.trial > 0 {
            format!(", trial {}", args.trial)
        } else {
            String::new()
        }
    );
    println!(
        "  cup at ({:.3}, {:.3}, {:.3}) m in the torso frame, handle toward {:.0}° (0 = forward, 90 = left){}",
        t.x,
        t.y,
        t.z,
        handle.y.atan2(handle.x).to_degrees(),
        if args.faults { "; faults injected" } else { "" }
    );
    for p in &r.phases {
        println!(
            "  phase {:<12} {:>5} bus cycles {:>4} stereo frames {:6.2} s simulated {:8.1} ms compute",
            p.name, p.cycles, p.frames, p.seconds, p.compute_ms
        );
    }
    if let Value::Object(d) = &detection_json {
        println!(
            "  first detection after {} frames, response {:.2}; error against the truth: {:.1} mm, up {:.1}°, about up {:.1}°",
            d["frame"], d["response"].as_f64().unwrap_or(0.0),
            d["translation_error_mm"].as_f64().unwrap_or(0.0),
            d["up_error_deg"].as_f64().unwrap_or(0.0),
            d["about_up_error_deg"].as_f64().unwrap_or(0.0)
        );
    }
    match (r.success, r.time_to_grasp_s) {
        (true, Some(s)) => println!(
            "  result: grasped with the {} arm and lifted, {:.2} s after the first detection; {} collisions, {} limit violations",
            r.arm.map_or("?", arm_name),
            s,
            r.collisions,
            r.limit_violations
        ),
        _ => println!(
            "  result: NOT grasped (final phase {}); {} collisions, {} limit violations; the mock says: {}",
            r.final_phase.name(),
            r.collisions,
            r.limit_violations,
            r.account
        ),
    }
    let f = sorted(&r.compute_ms_per_frame);
    println!(
        "  compute per stereo frame (all stages): median {:.2} ms, p99 {:.2} ms; per stage (median): {}",
        percentile(&f, 0.5),
        percentile(&f, 0.99),
        Stage::ALL
            .iter()
            .enumerate()
            .map(|(i, s)| format!("{} {:.2}", s.name(), percentile(&sorted(&r.stage_ms_per_frame[i]), 0.5)))
            .collect::<Vec<_>>()
            .join(", ")
    );
    for (p, what) in &pictures {
        println!("  picture: {} ({what})", p.display());
    }
    if !r.success {
        return Err(cli_err!(
            "the grasp failed (seed {}, trial {})",
            args.seed,
            args.trial
        ));
    }
    Ok(())
}

fn arm_name(a: Arm) -> &'static str {
    match a {
        Arm::Left => "left",
        Arm::Right => "right",
    }
}

/// The palm's path in the top view of a plan figure (green).
pub fn palm_track(arm: Arm, samples: &[crate::grasp_trial::CycleSample]) -> Shape {
    let points: Vec<(f32, f32)> = samples
        .iter()
        .filter_map(|s| {
            let q: [f32; 5] = std::array::from_fn(|k| s.joints[arm.joints()[k].index()]);
            grab_core::kinematics::forward(arm, &q)
                .ok()
                .map(|p| (-p.palm.y, p.palm.x))
        })
        .collect();
    Shape::Polyline {
        points,
        width: 1.0,
        color: [30, 160, 60],
    }
}

/// The grasping arm's joints and its hand over time, phases marked in the title.
fn motion_svg(r: &TrialResult) -> String {
    motion_svg_of(r.arm, &r.samples, &r.phases, "simulated time [s]")
}

/// The arm's joints and hand over time (`samples`), phases marked in the title.
pub fn motion_svg_of(
    arm: Option<Arm>,
    samples: &[crate::grasp_trial::CycleSample],
    phases: &[crate::grasp_trial::PhaseSpan],
    time_label: &str,
) -> String {
    let arm = arm.unwrap_or(Arm::Left);
    let colors = [
        "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#111111",
    ];
    let mut joints: Vec<grab_core::joints::Joint> = arm.joints().to_vec();
    joints.push(arm.hand());
    let series: Vec<Series> = joints
        .iter()
        .zip(colors)
        .map(|(j, c)| Series {
            name: j.name(),
            color: c,
            points: samples
                .iter()
                .map(|s| (s.t, s.joints[j.index()] as f64))
                .collect(),
        })
        .collect();
    let mut t = 0.0;
    let marks: Vec<String> = phases
        .iter()
        .map(|p| {
            let m = format!("{} {:.1}s", p.name, t);
            t += p.seconds;
            m
        })
        .collect();
    line_plot_svg(
        &format!(
            "{} arm during the grasp — {}",
            arm_name(arm),
            marks.join(", ")
        ),
        time_label,
        "angle [rad] / hand opening (1 = open)",
        &series,
    )
}

fn run_trials(args: &DemoArgs, shared: &Shared, n: usize, faults: Faults) -> CmdResult {
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |p| p.get()))
        .clamp(1, n);
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<CmdResult<TrialResult>>>> =
        Mutex::new((0..n).map(|_| None).collect());
    let done = AtomicUsize::new(0);
    let quiet = args.json;
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= n {
                    break;
                }
                let result =
                    trial_setup(shared, args.seed, i as u64).and_then(|(cup, sim_seed)| {
                        run_trial(
                            shared,
                            cup,
                            &TrialOptions {
                                faults,
                                max_seconds: args.max_seconds,
                                ..TrialOptions::new(sim_seed)
                            },
                        )
                    });
                results.lock().expect("no panics while locked")[i] = Some(result);
                let k = done.fetch_add(1, Ordering::Relaxed) + 1;
                if !quiet && (k % (n / 10).max(1) == 0 || k == n) {
                    eprintln!("  {k}/{n} trials done");
                }
            });
        }
    });
    let results: Vec<TrialResult> = results
        .into_inner()
        .expect("threads joined")
        .into_iter()
        .map(|r| r.expect("every trial ran"))
        .collect::<CmdResult<_>>()?;
    let successes = results.iter().filter(|r| r.success).count();
    let collisions: u64 = results.iter().map(|r| r.collisions as u64).sum();
    let violations: u64 = results.iter().map(|r| r.limit_violations).sum();
    let times: Vec<f64> = results.iter().filter_map(|r| r.time_to_grasp_s).collect();
    let mean = times.iter().sum::<f64>() / times.len().max(1) as f64;
    let std =
        (times.iter().map(|t| (t - mean).powi(2)).sum::<f64>() / times.len().max(1) as f64).sqrt();
    let frames: Vec<f64> = results
        .iter()
        .flat_map(|r| r.compute_ms_per_frame.iter().copied())
        .collect();
    let contract = json!({
        "trials": n,
        "successes": successes,
        "collisions": collisions,
        "limit_violations": violations,
        "time_to_grasp_s": {"mean": mean, "std": std},
        "compute_ms_per_frame": median_p99(&frames),
    });
    std::fs::create_dir_all(&args.out)
        .map_err(|e| cli_err!("cannot create {}: {e}", args.out.display()))?;
    let hist = args.out.join("time_to_grasp.svg");
    write_text(
        &hist,
        &histogram_svg(
            &format!(
                "Time from first detection to grasp, {successes} of {n} trials (seed {})",
                args.seed
            ),
            "time [s]",
            "trials",
            &times,
            0.5,
        ),
    )?;
    let stages: serde_json::Map<String, Value> = Stage::ALL
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let v: Vec<f64> = results
                .iter()
                .flat_map(|r| r.stage_ms_per_frame[k].iter().copied())
                .collect();
            (s.name().to_string(), median_p99(&v))
        })
        .collect();
    let failures: Vec<Value> = results
        .iter()
        .enumerate()
        .filter(|(_, r)| !r.success)
        .map(|(i, r)| {
            json!({
                "trial": i,
                "repeat_with": format!("grab demo --seed {} --trial {i}{}", args.seed, if args.faults { " --faults" } else { "" }),
                "final_phase": r.final_phase.name(),
                "collisions": r.collisions,
                "limit_violations": r.limit_violations,
                "cup_in_torso": crate::formats::calib::pose_json(&r.cup_in_torso),
                "losses": r.stats.losses,
                "replan_failures": r.stats.replan_failures,
                "mock": r.account,
                "reachable_from": r.stats.reachable_from.map(|(a, p)| format!("{} arm, {}", arm_name(a), p.name())),
                "estimate_error": r.estimate.map(|e| {
                    let err = pose_errors(&r.cup_in_torso, &e, glam::Vec3::Z);
                    json!({"translation_mm": err.translation * 1e3, "up_deg": err.up.to_degrees(), "about_up_deg": err.about_up.to_degrees()})
                }),
            })
        })
        .collect();
    let report = args.out.join("trials.json");
    let detail = json!({
        "contract": contract,
        "seed": args.seed,
        "faults": args.faults,
        "jobs": jobs,
        "stages_ms_per_frame": stages,
        "frames": frames.len(),
        "failures": failures,
    });
    write_text(
        &report,
        &serde_json::to_string_pretty(&detail).map_err(|e| cli_err!("{e}"))?,
    )?;
    if args.json {
        println!("{contract}");
        return Ok(());
    }
    println!(
        "grab demo --trials {n} --seed {} — the system experiment (paper V.C) on the simulated NAO",
        args.seed
    );
    println!(
        "  success: {successes} of {n} ({:.1} %); collisions {collisions}; joint-limit violations {violations}",
        100.0 * successes as f64 / n as f64
    );
    println!("  time from first detection to grasp: mean {mean:.2} s, std {std:.2} s");
    let f = sorted(&frames);
    println!(
        "  compute per stereo frame (all stages, {} frames, {jobs} parallel trials): median {:.2} ms, p99 {:.2} ms",
        frames.len(),
        percentile(&f, 0.5),
        percentile(&f, 0.99)
    );
    for (name, v) in &stages {
        println!(
            "    {name:<7} median {:.3} ms, p99 {:.3} ms",
            v["median"].as_f64().unwrap_or(0.0),
            v["p99"].as_f64().unwrap_or(0.0)
        );
    }
    println!(
        "  picture: {} (histogram of grasp times, Fig. 13)",
        hist.display()
    );
    println!("  report:  {} (per stage, failures)", report.display());
    Ok(())
}
