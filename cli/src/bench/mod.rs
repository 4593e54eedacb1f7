//! `grab bench`: every stage timed in one run, with its peer and its limit where an issue names them.
//!
//! Each stage lives in its own module with a `register(&mut Bench)` function; [`run_all`] calls them
//! all. Timings are medians and 90th percentiles over many repetitions of wall-clock time on this
//! machine, so compare a stage with the peer and limit measured *in the same run* (as ratios), never
//! with numbers from another run. The CNS kernels and the Table I planner rows are timed in
//! alternation with their peer and limit ([`time_interleaved`]), so that a change of the machine's
//! speed during the run cannot land on one side of a ratio only.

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
    let [t] = time_interleaved(budget_ms, [&mut f]);
    t
}

/// Time several functions in alternation, each batched as [`time`] batches it, for about
/// `budget_ms` per function (at least 11 samples each). This shared machine changes speed within
/// a second (the clock stays; code that issues many instructions per cycle slows, as if another
/// thread shared the core), and not every stage feels it alike: timed one after the other, a
/// stage and its peer can be measured in different states and their ratio is then the machine's,
/// not theirs. In alternation both see the same mixture.
/// A turn lasts [`TURN_MS`]: one unrecorded batch that brings the function's data back into the
/// caches the others used, then recorded ones (long enough for the caches to be as warm as in
/// [`time`]; short against the machine's changes of speed).
pub fn time_interleaved<const N: usize>(
    budget_ms: u64,
    mut fs: [&mut dyn FnMut(); N],
) -> [Timing; N] {
    let batches = fs.each_mut().map(|f| batch_size(&mut **f));
    let mut samples: [Vec<f64>; N] = core::array::from_fn(|_| Vec::new());
    let sample = |f: &mut dyn FnMut(), batch: u64| {
        let t = Instant::now();
        for _ in 0..batch {
            f();
        }
        t.elapsed().as_nanos() as f64 / batch as f64
    };
    let start = Instant::now();
    let budget = budget_ms.saturating_mul(N as u64);
    while samples.iter().any(|s| s.len() < 11) || (start.elapsed().as_millis() as u64) < budget {
        for ((f, &batch), s) in fs.iter_mut().zip(&batches).zip(samples.iter_mut()) {
            if N == 1 {
                s.push(sample(&mut **f, batch));
                continue;
            }
            let turn = Instant::now();
            sample(&mut **f, batch); // back into the caches
            loop {
                s.push(sample(&mut **f, batch));
                if turn.elapsed().as_millis() >= TURN_MS {
                    break;
                }
            }
        }
        if samples.iter().any(|s| s.len() >= 10_000) {
            break;
        }
    }
    samples.map(|mut s| {
        s.sort_by(|a, b| a.total_cmp(b));
        let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
        Timing {
            median_ns: q(0.5),
            p90_ns: q(0.9),
        }
    })
}

/// How long each function runs per turn of [`time_interleaved`], ms.
const TURN_MS: u128 = 30;

/// Warm `f` up and choose its batch: calls per sample for a sample of at least ~200 µs.
fn batch_size(f: &mut dyn FnMut()) -> u64 {
    let mut batch = 1u64;
    loop {
        let t = Instant::now();
        for _ in 0..batch {
            f();
        }
        let e = t.elapsed().as_nanos() as u64;
        if e >= 200_000 || batch >= 1 << 24 {
            return batch;
        }
        batch = (batch * 2).max(batch * 200_000 / e.max(1)).min(1 << 24);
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    #[test]
    fn interleaved_timing_samples_every_function_and_orders_its_quantiles() {
        let (a, b) = (Cell::new(0u64), Cell::new(0u64));
        let spin = |n: u64| (0..n).fold(0u64, |s, i| std::hint::black_box(s ^ i));
        let [ta, tb] = time_interleaved(
            5,
            [
                &mut || {
                    a.set(a.get() + 1);
                    spin(100);
                },
                &mut || {
                    b.set(b.get() + 1);
                    spin(1000);
                },
            ],
        );
        // Each ran: its warm-up, and at least 11 recorded samples of at least one call.
        assert!(
            a.get() > 11 && b.get() > 11,
            "calls: {} and {}",
            a.get(),
            b.get()
        );
        for t in [ta, tb] {
            assert!(t.median_ns.is_finite() && t.median_ns > 0.0);
            assert!(t.p90_ns >= t.median_ns);
        }
    }

    #[test]
    fn single_timing_is_the_interleaved_one_of_one_function() {
        let calls = Cell::new(0u64);
        let t = time(1, || calls.set(calls.get() + 1));
        assert!(calls.get() >= 11);
        assert!(t.p90_ns >= t.median_ns && t.median_ns >= 0.0);
    }
}
