//! `grab replay LOG [--out DIR] [--json]`: re-run the controller of a recorded `grab robot` run
//! and check that every command is bit-identical to the one the robot was sent.
//!
//! The log (hal-nao's `.grablog`, written by `grab robot --record`) holds the setup, the model,
//! every state, clock reading, failed read, stereo pair, command the bus substituted for a late
//! answer, outside event (a signal, the time limit) and command. The replay builds the same
//! controller from the setup (through [`crate::robot_run::with_stack`], as the robot does), plays
//! the log through the same frame loop and supervisor, and compares. Exit 0 only when every
//! command matches; at the first difference it prints the cycle, the time and the joint.
//! It writes the pictures `grab demo` writes: the first detection over both images, the first
//! plan (with the palm's measured path), and the arm's joints over time.

use std::path::PathBuf;

use clap::Args;
use grab_core::robot::JointCommand;
use grab_core::safety::{StopReason, Supervisor};
use grab_hal::frame_loop::{CommandSource, FrameLoop, StereoStatus};
use grab_hal_nao::replay::{Log, EVENT_STOP_REQUESTED, EVENT_TIME_LIMIT};
use serde_json::json;

use super::CmdResult;
use crate::cli_err;
use crate::figures::write_text;
use crate::formats::image::GrayBuf;
use crate::robot_run::{committed_maps, with_stack, Observation, RunSetup, Stack, Supervised};

/// Arguments of `grab replay`.
#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The recorded log (`grab robot --record LOG`).
    log: PathBuf,
    /// Where the pictures go.
    #[arg(long, default_value = "replay")]
    out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// The first joint where two commands differ in their bits, and how.
fn first_difference(a: &JointCommand, b: &JointCommand) -> Option<String> {
    let names = grab_core::joints::ALL_JOINTS;
    for i in 0..a.position.len() {
        if a.position[i].to_bits() != b.position[i].to_bits() {
            return Some(format!(
                "{} position {:?} (replayed) vs {:?} (recorded)",
                names[i].name(),
                a.position[i],
                b.position[i]
            ));
        }
        if a.stiffness[i].to_bits() != b.stiffness[i].to_bits() {
            return Some(format!(
                "{} stiffness {:?} (replayed) vs {:?} (recorded)",
                names[i].name(),
                a.stiffness[i],
                b.stiffness[i]
            ));
        }
    }
    None
}

/// Run `grab replay`.
pub fn run(args: &ReplayArgs) -> CmdResult {
    let bytes = std::fs::read(&args.log)
        .map_err(|e| cli_err!("cannot read {}: {e}", args.log.display()))?;
    let log = Log::parse(&bytes).map_err(|e| cli_err!("{}: {e}", args.log.display()))?;
    if log.truncated_tail > 0 {
        eprintln!(
            "{}: the last record is cut short ({} bytes, the robot stopped while writing): replaying what is whole",
            args.log.display(),
            log.truncated_tail
        );
    }
    let setup_text = log.setup().ok_or_else(|| {
        cli_err!(
            "{}: no setup record: not written by `grab robot` (the link check's logs hold states and commands only)",
            args.log.display()
        )
    })?;
    let setup = RunSetup::parse(setup_text).map_err(|e| cli_err!("{}: {e}", args.log.display()))?;
    let model = log
        .model()
        .ok_or_else(|| cli_err!("{}: no model record", args.log.display()))?
        .to_vec();
    let recorded = log.commands();
    let mut stack = Stack::new(&setup, model.clone())?;
    let maps = committed_maps()?;
    let (mut obs, replayed, mismatch, final_phase) = with_stack(&mut stack, |controller| {
        let mut supervisor =
            Supervisor::new(setup.safety).map_err(|e| cli_err!("setup's safety: {e}"))?;
        let mut adapter = Supervised::new(&mut supervisor, controller);
        let (bus, camera, clock) = log.player();
        let mut lp = FrameLoop::new(camera, bus, clock);
        let mut obs = Observation::new(Some(maps), false);
        let mut checked = 0usize;
        let mut mismatch: Option<String> = None;
        let mut cut_short = false;
        loop {
            for code in lp.bus_mut().take_events() {
                match code {
                    EVENT_STOP_REQUESTED => adapter.supervisor.request_stop(StopReason::Requested),
                    EVENT_TIME_LIMIT => adapter.supervisor.request_stop(StopReason::GaveUp),
                    _ => {}
                }
            }
            if lp.bus_mut().at_end() {
                break;
            }
            let report = lp.cycle(&mut adapter);
            if let Ok(r) = &report {
                if r.source == CommandSource::Controller {
                    let cam = lp.camera_mut();
                    let pair = || {
                        cam.current().map(|p| {
                            let g = |d: &Vec<u8>| GrayBuf {
                                data: d.clone(),
                                width: p.width,
                                height: p.height,
                            };
                            (g(&p.left), g(&p.right))
                        })
                    };
                    obs.after_cycle(r.now, r.stereo == StereoStatus::New, &adapter, &setup, pair);
                }
            }
            let sent = lp.bus_mut().commands();
            while checked < sent.len() {
                let Some(want) = recorded.get(checked) else {
                    if log.truncated_tail > 0 {
                        // The robot stopped while writing: the cut record was the last one.
                        cut_short = true;
                        break;
                    }
                    mismatch = Some(format!(
                        "the replay sent command {} but the log has only {}",
                        checked + 1,
                        recorded.len()
                    ));
                    break;
                };
                if let Some(d) = first_difference(&sent[checked], want) {
                    let at = report.as_ref().map(|r| r.now.as_micros()).unwrap_or(0);
                    mismatch = Some(format!(
                        "command {} (cycle at {:.3} s) differs: {d}",
                        checked + 1,
                        at as f64 * 1e-6
                    ));
                    break;
                }
                checked += 1;
            }
            if mismatch.is_some() || cut_short {
                break;
            }
        }
        if mismatch.is_none() && checked < recorded.len() {
            mismatch = Some(format!(
                "the replay sent {checked} commands, the log has {}",
                recorded.len()
            ));
        }
        Ok((obs, checked, mismatch, adapter.supervisor.phase()))
    })?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| cli_err!("cannot create {}: {e}", args.out.display()))?;
    let pictures = write_pictures(&args.out, &model, &mut obs)?;
    let v = json!({
        "log": args.log.display().to_string(),
        "commands": recorded.len(),
        "replayed": replayed,
        "identical": mismatch.is_none(),
        "first_difference": mismatch,
        "states": log.states(),
        "pairs": log.pairs(),
        "truncated_tail_bytes": log.truncated_tail,
        "final_safety_phase": final_phase.name(),
        "grasp_phases": obs.phases.iter().map(|p| json!({"phase": p.name, "cycles": p.cycles, "seconds": p.seconds})).collect::<Vec<_>>(),
        "pictures": pictures.iter().map(|(p, _)| p.display().to_string()).collect::<Vec<_>>(),
    });
    if args.json {
        println!("{v}");
    } else {
        println!(
            "grab replay — {}: {} commands, {} states, {} stereo pairs",
            args.log.display(),
            recorded.len(),
            log.states(),
            log.pairs()
        );
        for p in &obs.phases {
            println!(
                "  phase {:<12} {:>5} cycles {:6.2} s",
                p.name, p.cycles, p.seconds
            );
        }
        match &mismatch {
            None => println!("  every command is bit-identical to the recorded one"),
            Some(m) => println!("  DIFFERENT: {m}"),
        }
        for (p, what) in &pictures {
            println!("  picture: {} ({what})", p.display());
        }
    }
    match mismatch {
        None => Ok(()),
        Some(m) => Err(cli_err!("{}: {m}", args.log.display())),
    }
}

fn write_pictures(
    out: &std::path::Path,
    model_blob: &[u8],
    obs: &mut Observation,
) -> CmdResult<Vec<(PathBuf, &'static str)>> {
    let model = grab_core::model::blob::Model::from_bytes(model_blob)
        .map_err(|e| cli_err!("model: {e}"))?;
    let mut pictures = Vec::new();
    if let Some(d) = &obs.detection {
        let path = out.join("detection.png");
        super::detect::draw_detection(&model, d.rig, (&d.left, &d.right), &d.in_left, true, &path)?;
        pictures.push((path, "the first detection over both images"));
    }
    let arm = grasp_arm(obs);
    if let Some(mut fig) = obs.plan_figure.take() {
        if let Some(arm) = arm {
            fig.shapes.push(super::demo::palm_track(arm, &obs.samples));
        }
        let path = out.join("plan.svg");
        fig.write(&path)?;
        pictures.push((
            path,
            "the first plan, top view (the measured palm in green)",
        ));
    }
    let path = out.join("arm_motion.svg");
    write_text(
        &path,
        &super::demo::motion_svg_of(
            arm,
            &obs.samples,
            &obs.phases,
            "time since the first cycle [s]",
        ),
    )?;
    pictures.push((path, "the arm's measured joints and the hand over time"));
    Ok(pictures)
}

/// The arm the grasp used, from the phases the samples went through.
fn grasp_arm(obs: &Observation) -> Option<grab_core::joints::Arm> {
    obs.samples.iter().find_map(|s| s.phase.arm())
}
