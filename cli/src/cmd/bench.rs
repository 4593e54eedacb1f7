//! `grab bench`: time every stage with its peer and limit in one run.

use clap::Args;

use super::CmdResult;
use crate::bench::{cpu_name, run_all, Bench};
use crate::cli_err;

/// Arguments of `grab bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Print JSON (the contract format) instead of a table.
    #[arg(long)]
    json: bool,
    /// Time only the stages whose name contains this text.
    #[arg(long)]
    only: Option<String>,
    /// Time spent collecting samples per measurement, ms.
    #[arg(long, default_value_t = 300)]
    budget_ms: u64,
}

/// Run the benchmarks.
pub fn run(args: &BenchArgs) -> CmdResult {
    if cfg!(debug_assertions) {
        eprintln!("grab bench: warning: this is a debug build; use `cargo run --release -- bench`");
    }
    let mut bench = Bench::new(args.only.clone(), args.budget_ms.max(1));
    run_all(&mut bench);
    if bench.results.is_empty() {
        return Err(cli_err!(
            "no stage matches --only {:?}",
            args.only.as_deref().unwrap_or("")
        ));
    }
    if args.json {
        let v = serde_json::json!({ "cpu": cpu_name(), "results": bench.results });
        println!("{v}");
        return Ok(());
    }
    println!("cpu: {}", cpu_name());
    println!(
        "{:<36} {:>12} {:>12}  {:<40} {:<40}",
        "stage", "median", "p90", "peer (ratio)", "limit (ratio)"
    );
    for r in &bench.results {
        let rel = |x: &Option<crate::bench::Reference>| match x {
            Some(p) => format!("{} {:.3} ({:.2}x)", p.name, p.median, r.median / p.median),
            None => String::new(),
        };
        println!(
            "{:<36} {:>9.3} {:<2} {:>9.3} {:<2}  {:<40} {:<40}",
            r.name,
            r.median,
            r.unit,
            r.p90,
            r.unit,
            rel(&r.peer),
            rel(&r.limit)
        );
    }
    Ok(())
}
