//! `grab bench`: every stage timed in one run, with its peer and its limit where an issue names them.
//!
//! Each stage lives in its own module with a `register(&mut Bench)` function; [`run_all`] calls them
//! all. Timings are medians and 90th percentiles over many repetitions of wall-clock time on this
//! machine, so compare a stage with the peer and limit measured *in the same run* (as ratios), never
//! with numbers from another run.

use std::time::Instant;

use serde::Serialize;

/// One timed stage.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    /// Stage name, e.g. `cns_vga_avx2`.
    pub name: String,
    /// `us` or `ns`.
    pub unit: &'static str,
    /// Median per repetition.
    pub median: f64,
    /// 90th percentile per repetition.
    pub p90: f64,
    /// What a user would otherwise reach for, measured in the same run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peer: Option<Reference>,
    /// The physical limit (for example a memcpy of the same bytes), measured in the same run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limit: Option<Reference>,
    /// Anything else worth reporting (counts, sizes, ratios).
    #[serde(skip_serializing_if = "serde_json::Map::is_empty")]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// A peer or limit measurement.
#[derive(Clone, Debug, Serialize)]
pub struct Reference {
    /// What was measured.
    pub name: String,
    /// Its median, in the unit of the result it belongs to.
    pub median: f64,
}

/// Median and 90th percentile of a sample, in nanoseconds per call.
#[derive(Clone, Copy, Debug)]
pub struct Timing {
    /// Median, ns.
    pub median_ns: f64,
    /// 90th percentile, ns.
    pub p90_ns: f64,
}

impl Timing {
    /// In microseconds.
    pub fn us(self) -> (f64, f64) {
        (self.median_ns * 1e-3, self.p90_ns * 1e-3)
    }
}

/// Time `f`: calls are batched so each sample lasts at least ~200 µs, samples are collected for
/// about `budget_ms` (at least 11), and the per-call median and 90th percentile are returned.
pub fn time<F: FnMut()>(budget_ms: u64, mut f: F) -> Timing {
    // Warm up and size the batch.
    let mut batch = 1u64;
    loop {
        let t = Instant::now();
        for _ in 0..batch {
            f();
        }
        let e = t.elapsed().as_nanos() as u64;
        if e >= 200_000 || batch >= 1 << 24 {
            break;
        }
        batch = (batch * 2).max(batch * 200_000 / e.max(1)).min(1 << 24);
    }
    let mut samples = Vec::new();
    let start = Instant::now();
    while samples.len() < 11 || (start.elapsed().as_millis() as u64) < budget_ms {
        let t = Instant::now();
        for _ in 0..batch {
            f();
        }
        samples.push(t.elapsed().as_nanos() as f64 / batch as f64);
        if samples.len() >= 10_000 {
            break;
        }
    }
    samples.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| samples[((samples.len() - 1) as f64 * p).round() as usize];
    Timing {
        median_ns: q(0.5),
        p90_ns: q(0.9),
    }
}

/// The run: which stages to time and what was measured.
pub struct Bench {
    only: Option<String>,
    /// Time budget per measurement, ms.
    pub budget_ms: u64,
    /// Results so far.
    pub results: Vec<BenchResult>,
}

impl Bench {
    /// A run of every stage whose name contains `only` (all if `None`).
    pub fn new(only: Option<String>, budget_ms: u64) -> Self {
        Bench {
            only,
            budget_ms,
            results: Vec::new(),
        }
    }

    /// Whether a stage (or group prefix) is selected.
    pub fn wants(&self, name: &str) -> bool {
        match &self.only {
            None => true,
            Some(o) => name.contains(o.as_str()) || o.contains(name),
        }
    }

    /// Record a result measured in microseconds.
    pub fn push_us(&mut self, name: &str, t: Timing) -> &mut BenchResult {
        let (median, p90) = t.us();
        self.push(name, "us", median, p90)
    }

    /// Record a result measured in nanoseconds.
    pub fn push_ns(&mut self, name: &str, t: Timing) -> &mut BenchResult {
        self.push(name, "ns", t.median_ns, t.p90_ns)
    }

    /// Record a result in any unit.
    pub fn push(
        &mut self,
        name: &str,
        unit: &'static str,
        median: f64,
        p90: f64,
    ) -> &mut BenchResult {
        self.results.push(BenchResult {
            name: name.to_string(),
            unit,
            median,
            p90,
            peer: None,
            limit: None,
            extra: serde_json::Map::new(),
        });
        self.results.last_mut().expect("just pushed")
    }
}

impl BenchResult {
    /// Attach the peer.
    pub fn peer(&mut self, name: &str, median: f64) -> &mut Self {
        self.peer = Some(Reference {
            name: name.to_string(),
            median,
        });
        self
    }

    /// Attach the limit.
    pub fn limit(&mut self, name: &str, median: f64) -> &mut Self {
        self.limit = Some(Reference {
            name: name.to_string(),
            median,
        });
        self
    }

    /// Attach an extra value.
    pub fn extra(&mut self, key: &str, value: impl Into<serde_json::Value>) -> &mut Self {
        self.extra.insert(key.to_string(), value.into());
        self
    }
}

/// The CPU's model name (from /proc/cpuinfo on Linux).
pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|v| v.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// Time every registered stage.
pub fn run_all(bench: &mut Bench) {
    frame_loop::register(bench);
    lola::register(bench);
    reach::register(bench);
    model::register(bench);
    cns::register(bench);
    detect::register(bench);
    plan::register(bench);
}

pub mod cns;
mod detect;
mod frame_loop;
mod lola;
mod model;
pub mod plan;
mod reach;
