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
    /// Time every stage with its peer and its limit in one run.
    Bench(cmd::bench::BenchArgs),
    /// The contrast-normalised Sobel image of an image, as NumPy float32 (H, W, 2).
    Cns(cmd::cns::CnsArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => cmd::demo::run(&args),
        Command::Bench(args) => cmd::bench::run(&args),
        Command::Cns(args) => cmd::cns::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("grab: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
