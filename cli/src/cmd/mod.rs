//! One module per `grab` subcommand.

pub mod bench;
pub mod cns;
pub mod dataset;
pub mod demo;
pub mod detect;
pub mod eval;
pub mod kin;
pub mod model;
pub mod plan;
pub mod reach;
pub mod replay;
pub mod robot;

/// The error type of every command: a message for the user.
pub type CmdResult<T = ()> = Result<T, CliError>;

/// An error with context for the user.
#[derive(Debug)]
pub struct CliError(pub String);

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CliError {}

impl From<std::io::Error> for CliError {
    fn from(e: std::io::Error) -> Self {
        CliError(e.to_string())
    }
}

/// Build a [`CliError`] from a format string.
#[macro_export]
macro_rules! cli_err {
    ($($t:tt)*) => { $crate::cmd::CliError(format!($($t)*)) };
}
