//! A fixed amount of planning work for instruction-count profiles (`valgrind --tool=callgrind`):
//! `plan_rows ROW REPS [peer|list]` plans every Table I scenario of row ROW (1–4) REPS times with
//! the planner (or, with `peer`, the benchmark's `pathfinding` peer) and prints the summed costs;
//! `list` prints each scenario's report and path instead (to compare two builds' answers).

use grab_cli::bench::plan::{case_params, case_requests, cases, peer_astar, TABLE_I};
use grab_cli::plan_scenario::LEFT_MAP;
use grab_core::grasp::MapSpace;
use grab_core::plan::astar::{HandModel, Planner};
use grab_core::plan::spline::Waypoint;
use grab_core::reach::{ReachMap, ShoulderPosition};
use std::hint::black_box;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: plan_rows ROW(1-4) REPS [peer]";
    let row: usize = args.get(1).and_then(|s| s.parse().ok()).expect(usage);
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).expect(usage);
    let peer = args.get(3).is_some_and(|s| s == "peer");
    let list = args.get(3).is_some_and(|s| s == "list");
    let factors = TABLE_I.get(row.wrapping_sub(1)).expect(usage).1;
    let map = ReachMap::<13824>::parse(LEFT_MAP).expect("committed map");
    let space = MapSpace::new(&map, ShoulderPosition::Stand);
    let hand_model = HandModel::nao_open();
    let cases = cases(&map);
    let params = case_params(&cases, factors);
    let requests = case_requests(&cases, &params, &hand_model);
    let mut planner = Box::new(Planner::<13824, 216, 8192>::new());
    let mut path = heapless::Vec::<Waypoint, 128>::new();
    if list {
        for (i, r) in requests.iter().enumerate() {
            let rep = planner.plan(&space, r, &mut path).expect("valid request");
            let cells: Vec<String> = path
                .iter()
                .map(|w| format!("{:08x}{:08x}", w.reference.x.to_bits(), w.dir.x.to_bits()))
                .collect();
            println!(
                "case {i}: {:?} cost {:08x} expanded {} evaluated {} dropped {} path {}",
                rep.status,
                rep.cost.to_bits(),
                rep.expanded,
                rep.evaluated,
                rep.dropped,
                cells.join(",")
            );
        }
        return;
    }
    let mut total = 0.0f64;
    for _ in 0..reps {
        for r in &requests {
            total += if peer {
                peer_astar(&space, black_box(r)).map_or(0.0, |p| p.cost as f64)
            } else {
                planner
                    .plan(&space, black_box(r), &mut path)
                    .map_or(0.0, |p| p.cost as f64)
            };
        }
    }
    println!("{} plans, cost sum {total:.6}", reps * requests.len());
}
