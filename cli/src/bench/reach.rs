//! Kinematics and the reachability map: generation time (coarse step) against the naive generator
//! (core forward kinematics and nearest-direction search per configuration; also the generator's
//! own per-sample reference sweep, and the one-off build of its direction tables), map bytes, queries
//! against inverse kinematics (what the map saves) and a plain read of one cell, and the direction
//! lookup against a scan of all 512.

use std::hint::black_box;
use std::time::Instant;

use glam::Vec3;
use grab_core::joints::Arm;
use grab_core::kinematics::arm::arm_limits;
use grab_core::kinematics::arm::forward_unchecked;
use grab_core::kinematics::{forward, inverse, IkRequest};
use grab_core::reach::map::DEFAULT_CAPACITY;
use grab_core::reach::spiral::{nearest, nearest_brute_force};
use grab_core::reach::{DirectionSet, MapGeometry, ReachMap, ShoulderPosition};

use super::{time, Bench, Timing};
use crate::reach_gen::{
    direction_tables, generate, generate_per_sample, joint_samples, DirectionBins, GenConfig,
    LatitudeBins, BIN_TABLE_SIZE, LATITUDE_ROWS, LONGITUDE_BUCKETS,
};

/// The coarse step of the timed generation, degrees.
const BENCH_STEP_DEG: f64 = 4.0;

/// Time `f` once per sample (for runs far longer than the batching of [`time`]).
fn time_runs<F: FnMut()>(runs: usize, mut f: F) -> Timing {
    let mut v: Vec<f64> = (0..runs.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_nanos() as f64
        })
        .collect();
    v.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    Timing {
        median_ns: q(0.5),
        p90_ns: q(0.9),
    }
}

/// The obvious generator: core FK and the spiral lookup for every configuration.
fn naive_generate(step: f64) -> Vec<DirectionSet> {
    let g = MapGeometry::around_shoulder(Arm::Left, 0.02, step as f32).expect("geometry");
    let mut cells = vec![DirectionSet::EMPTY; g.cell_count()];
    let l = arm_limits(Arm::Left);
    let angles = |k: usize| {
        let n = joint_samples(l[k].0 as f64, l[k].1 as f64, step).len();
        (0..n)
            .map(move |i| l[k].0 + (l[k].1 - l[k].0) * i as f32 / (n - 1) as f32)
            .collect::<Vec<f32>>()
    };
    let (a0, a1, a2, a3) = (angles(0), angles(1), angles(2), angles(3));
    let shoulder = grab_core::kinematics::arm::shoulder_in_torso(Arm::Left);
    for &sp in &a0 {
        for &sr in &a1 {
            for &ey in &a2 {
                for &er in &a3 {
                    let p = forward_unchecked(Arm::Left, &[sp, sr, ey, er, 0.0]);
                    if let (Some(c), Some(b)) =
                        (g.cell_of(p.palm - shoulder), nearest(p.lower_arm_dir))
                    {
                        if let Some(i) = g.linear(c) {
                            cells[i].insert(b);
                        }
                    }
                }
            }
        }
    }
    cells
}

/// Register the kinematics and reachability stages.
pub fn register(b: &mut Bench) {
    let step = BENCH_STEP_DEG.to_radians();
    if b.wants("reach_generate_4deg") {
        let cfg = GenConfig {
            arm: Arm::Left,
            step,
            cell_size: 0.02,
            progress: false,
            threads: None,
        };
        // The direction tables are built once per process (here, untimed, before the runs); their
        // build time is reported on its own.
        direction_tables();
        let tables = time_runs(1, || {
            let bins = DirectionBins::new(BIN_TABLE_SIZE);
            black_box(LatitudeBins::new(LATITUDE_ROWS, LONGITUDE_BUCKETS, &bins));
        });
        let mut configs = 0;
        let mut bytes = 0;
        let t = time_runs(7, || {
            let g = generate(&cfg).expect("generation");
            configs = g.configurations;
            bytes = g.to_blob().len();
        });
        let peer = time_runs(3, || {
            black_box(naive_generate(step));
        });
        let per_sample = time_runs(3, || {
            black_box(generate_per_sample(&cfg).expect("generation"));
        });
        b.push_us("reach_generate_4deg", t)
            .peer("naive_core_fk_per_config_1thread", peer.median_ns * 1e-3)
            .extra("per_sample_sweep_us", per_sample.median_ns * 1e-3)
            .extra(
                "direction_tables_once_per_process_ms",
                tables.median_ns * 1e-6,
            )
            .extra("configurations", configs)
            .extra("ns_per_config_all_threads", t.median_ns / configs as f64)
            .extra("threads", rayon::current_num_threads())
            .extra("bytes_per_arm", bytes);
    }

    let g = generate(&GenConfig {
        arm: Arm::Left,
        step,
        cell_size: 0.02,
        progress: false,
        threads: None,
    })
    .expect("generation");
    let blob = g.to_blob();
    if b.wants("reach_map_bytes") {
        let n = blob.len() as f64;
        b.push("reach_map_bytes", "bytes", n, n)
            .limit("one_mebibyte", (1u64 << 20) as f64)
            .extra("cells", g.geometry.cell_count());
    }
    let map = ReachMap::<DEFAULT_CAPACITY>::parse(&blob).expect("valid map");

    // Query points: palms and directions of configurations within reach.
    let queries: Vec<(Vec3, Vec3)> = (0..64)
        .map(|k| {
            let t = k as f32 / 64.0;
            let q = [-1.5 + 3.0 * t, 0.1 + t, -1.8 + 3.6 * t, -1.5 + 1.4 * t, 0.0];
            let p = forward(Arm::Left, &q).expect("within limits");
            (p.palm, p.lower_arm_dir)
        })
        .collect();
    if b.wants("reach_query_nearest") {
        let mut k = 0;
        let t = time(b.budget_ms, || {
            let (p, d) = queries[k % queries.len()];
            k += 1;
            black_box(map.nearest_reachable(black_box(p), d, ShoulderPosition::Stand));
        });
        let mut k = 0;
        let peer = time(b.budget_ms, || {
            let (p, d) = queries[k % queries.len()];
            k += 1;
            black_box(inverse(Arm::Left, &IkRequest::new(black_box(p), d)).ok());
        });
        let mut k = 0;
        let limit = time(b.budget_ms, || {
            k += 1;
            black_box(map.cell_linear(black_box(k % 1000 + 5000)));
        });
        b.push_ns("reach_query_nearest", t)
            .peer("arm_ik", peer.median_ns)
            .limit("read_one_cell_64_bytes", limit.median_ns);
    }
    if b.wants("reach_parse_validate") {
        let t = time(b.budget_ms, || {
            black_box(ReachMap::<{ usize::MAX }>::parse(black_box(&blob)).is_ok());
        });
        let mut out = vec![0u8; blob.len()];
        let limit = time(b.budget_ms, || {
            out.copy_from_slice(black_box(&blob));
            black_box(&out);
        });
        b.push_us("reach_parse_validate", t)
            .limit("memcpy_same_bytes", limit.us().0);
    }
    if b.wants("spiral_nearest") {
        let mut k = 0;
        let t = time(b.budget_ms, || {
            k += 1;
            black_box(nearest(queries[k % queries.len()].1));
        });
        let mut k = 0;
        let peer = time(b.budget_ms, || {
            k += 1;
            black_box(nearest_brute_force(queries[k % queries.len()].1));
        });
        b.push_ns("spiral_nearest", t)
            .peer("scan_all_512", peer.median_ns);
    }
    if b.wants("arm_fk") {
        let mut k = 0;
        let t = time(b.budget_ms, || {
            k += 1;
            let x = (k % 100) as f32 * 0.01;
            black_box(forward(Arm::Left, &[x, 0.2, -x, -0.5, 0.0]).ok());
        });
        b.push_ns("arm_fk", t);
    }
}
