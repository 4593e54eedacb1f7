//! The library behind the `grab` command: subcommands, file formats, figures and benchmarks.
//!
//! The binary (`src/main.rs`) only parses arguments and dispatches to [`cmd`].
#![forbid(unsafe_code)]

pub mod bench;
pub mod cmd;
pub mod cup_world;
pub mod figures;
pub mod formats;
pub mod grasp_trial;
pub mod hil;
pub mod model_build;
pub mod plan_scenario;
pub mod reach_gen;
pub mod robot_run;
pub mod trials;
