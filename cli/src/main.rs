//! `grab`: offline tools, file formats, benchmarks, figures and the demo of the grab grasping stack.
//!
//! Every command prints JSON (or, for `grab demo` without `--json`, a readable account) on stdout
//! and errors on stderr with a non-zero exit code.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use grab_cli::cmd;

/// grab — stereo object detection and grasp planning for the NAO robot.
///
/// `grab demo` runs the whole job on a simulated NAO with no hardware and no files.
#[derive(Parser, Debug)]
#[command(name = "grab", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the main job on the simulated NAO and write pictures of what happened.
    Demo(cmd::demo::DemoArgs),
    /// Find a model (OBJ mesh or model blob) in a stereo pair: its 6D pose in the left camera.
    Detect(cmd::detect::DetectArgs),
    /// Evaluate the detector on a folder of scenes: detection rate, pose errors, precision–recall
    /// (Fig. 8) and convergence of refinement (Fig. 9), with pictures.
    Eval(cmd::eval::EvalArgs),
    /// Time every stage with its peer and its limit in one run.
    Bench(cmd::bench::BenchArgs),
    /// Grasp on the NAO through LoLA and V4L2, under the safety supervisor (`--sim`: against the
    /// simulated NAO behind the real socket and capture code; `--no-camera --cycles N`: the link
    /// check, holding the posture for N states).
    Robot(cmd::robot::RobotArgs),
    /// Re-run the controller on a log recorded by `grab robot --record` and check every command
    /// bit for bit; writes the pictures `grab demo` writes.
    Replay(cmd::replay::ReplayArgs),
    /// Forward kinematics of an arm: palm, lower-arm direction and elbow in the torso frame.
    Fk(cmd::kin::FkArgs),
    /// Inverse kinematics of an arm: the five joints for a palm point and lower-arm direction.
    Ik(cmd::kin::IkArgs),
    /// The reachability map: build, query, plot.
    Reach(cmd::reach::ReachArgs),
    /// Build or inspect object models (contour-edge tables, symmetric proxies).
    Model(cmd::model::ModelArgs),
    /// Render stereo scenes with ground truth from the simulated cameras.
    Dataset(cmd::dataset::DatasetArgs),
    /// The contrast-normalised Sobel image of an image, as NumPy float32 (H, W, 2).
    Cns(cmd::cns::CnsArgs),
    /// Plan a grasp for a scenario file: grasp, A* waypoints, trajectory (JSON), and a top view.
    Plan(cmd::plan::PlanArgs),
}

fn main() -> ExitCode {
    default_sigpipe();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => cmd::demo::run(&args),
        Command::Detect(args) => cmd::detect::run(&args),
        Command::Eval(args) => cmd::eval::run(&args),
        Command::Bench(args) => cmd::bench::run(&args),
        Command::Robot(args) => cmd::robot::run(&args),
        Command::Replay(args) => cmd::replay::run(&args),
        Command::Fk(args) => cmd::kin::run_fk(&args),
        Command::Ik(args) => cmd::kin::run_ik(&args),
        Command::Reach(args) => cmd::reach::run(&args),
        Command::Model(args) => cmd::model::run(&args),
        Command::Dataset(args) => cmd::dataset::run(&args),
        Command::Cns(args) => cmd::cns::run(&args),
        Command::Plan(args) => cmd::plan::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("grab: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Let a closed stdout (`grab reach query … | head`) end the process quietly, as it does any Unix
/// tool, instead of `println!` panicking on EPIPE: Rust starts programs with SIGPIPE ignored.
/// Sockets are not affected (std writes them with `MSG_NOSIGNAL`, so the LoLA bus still sees
/// `BrokenPipe` and reconnects).
fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: runs first in `main`, before any other thread exists; SIG_DFL is a valid disposition
    // for SIGPIPE and installs no handler code.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
