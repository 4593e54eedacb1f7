//! The planner against the `pathfinding` crate's A* (the benchmark's peer) on the same graph: equal
//! cost for the admissible parameter sets of Table I, on the benchmark's scenarios and with random
//! extra posts in the way; for the greedy sets both find a path where the other does.

use glam::Vec3;
use grab_cli::bench::plan::{cases, peer_astar, Case, TABLE_I};
use grab_core::grasp::MapSpace;
use grab_core::plan::astar::{HandModel, PlanRequest, PlanStatus, Planner, PlannerParams};
use grab_core::plan::collision::Cylinder;
use grab_core::plan::spline::Waypoint;
use grab_core::reach::{ReachMap, ShoulderPosition};
use proptest::prelude::*;

static LEFT: &[u8] = include_bytes!("../../cli/assets/reach/left_20mm.reach");

fn compare(case: &Case, extra: &[Cylinder], planner: &mut Planner<13824, 216, 8192>) -> u32 {
    let map = ReachMap::<13824>::parse(LEFT).unwrap();
    let space = MapSpace::new(&map, ShoulderPosition::Stand);
    let hand = HandModel::nao_open();
    let mut obstacles = case.obstacles.clone();
    obstacles.extend_from_slice(extra);
    let mut compared = 0;
    for (name, factors) in TABLE_I {
        let params = PlannerParams {
            hand_up: case.hand_up,
            ..PlannerParams::with_factors(factors)
        };
        let req = PlanRequest {
            grasp: case.grasp,
            hand: case.hand,
            obstacles: &obstacles,
            hand_model: &hand,
            params: &params,
        };
        let mut path = heapless::Vec::<Waypoint, 128>::new();
        let ours = planner.plan(&space, &req, &mut path).unwrap();
        let peer = peer_astar(&space, &req);
        match (ours.status, &peer) {
            (PlanStatus::Found { optimal }, Some(p)) => {
                if params.is_admissible() {
                    assert!(optimal, "{name}: not proven optimal");
                    assert!(
                        (ours.cost - p.cost).abs() <= 1e-4 * p.cost.max(1.0),
                        "{name}: cost {} vs the peer's {}",
                        ours.cost,
                        p.cost
                    );
                    compared += 1;
                }
                // An inadmissible heuristic may pick another path than the peer's (both are
                // valid answers of a greedier search), so only an optimal path must match it
                // cell for cell in length.
                if params.is_admissible() {
                    assert_eq!(
                        path.len(),
                        p.path.len().max(1),
                        "{name}: one waypoint per cell"
                    );
                } else {
                    assert!(!path.is_empty(), "{name}: a found path has waypoints");
                }
            }
            (PlanStatus::NoPath { proven: true }, None) => {}
            (s, p) => panic!(
                "{name}: ours {s:?}, the peer {:?}",
                p.as_ref().map(|p| p.cost)
            ),
        }
    }
    compared
}

#[test]
fn admissible_sets_cost_the_same_as_the_peer_on_the_bench_scenarios() {
    let map = ReachMap::<13824>::parse(LEFT).unwrap();
    let cases = cases(&map);
    assert!(cases.len() >= 6, "only {} scenarios", cases.len());
    let mut planner = Box::new(Planner::<13824, 216, 8192>::new());
    let compared: u32 = cases.iter().map(|c| compare(c, &[], &mut planner)).sum();
    assert!(compared as usize >= cases.len(), "{compared} comparisons");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    /// With a random post somewhere in front of the robot.
    #[test]
    fn admissible_sets_cost_the_same_as_the_peer_with_random_posts(
        case_index in 0usize..6, x in 0.05f32..0.22, y in 0.0f32..0.2, r in 0.005f32..0.03,
    ) {
        let map = ReachMap::<13824>::parse(LEFT).unwrap();
        let cases = cases(&map);
        let post = Cylinder::upright(Vec3::new(x, y, -0.25), 0.35, r);
        let mut planner = Box::new(Planner::<13824, 216, 8192>::new());
        compare(&cases[case_index % cases.len()], &[post], &mut planner);
    }
}

/// The planner's fast paths into the map space give the plain answers: a hinted direction lookup
/// (with good, poor and absent hints) finds the same direction as the plain lookup, and the grid's
/// axes give the cells' centres.
#[test]
fn map_space_hinted_lookups_and_grid_agree_with_the_plain_ones() {
    use grab_core::plan::astar::CellSpace;
    let map = ReachMap::<13824>::parse(LEFT).unwrap();
    for shoulder in [ShoulderPosition::Stand, ShoulderPosition::LeanLeft] {
        let space = MapSpace::new(&map, shoulder);
        let (origin, axes) = space.grid().expect("the map is a grid");
        let mut compared = 0;
        for k in 0..4000u32 {
            let cell = [k * 7 % 24, k * 11 % 24, k * 13 % 24];
            let grid_centre = origin
                + axes[0] * cell[0] as f32
                + axes[1] * cell[1] as f32
                + axes[2] * cell[2] as f32;
            assert!((grid_centre - space.center(cell)).length() < 1e-5);
            let t = k as f32 * 0.618;
            let wanted = Vec3::new(t.cos(), (1.7 * t).sin(), (0.9 * t).cos()).normalize();
            let max_angle = 0.2 + (k % 7) as f32 * 0.3;
            let plain = space.nearest_direction(cell, wanted, max_angle);
            let (_, good) = space
                .nearest_direction_hinted(cell, wanted, max_angle, u32::MAX)
                .unwrap_or((Vec3::ZERO, u32::MAX));
            // The answer itself, a neighbour index, an arbitrary index, none, one past the end.
            for hint in [good, good.wrapping_add(1), k * 37 % 512, u32::MAX, 512] {
                let hinted = space
                    .nearest_direction_hinted(cell, wanted, max_angle, hint)
                    .map(|(d, _)| d);
                match (plain, hinted) {
                    (Some(a), Some(b)) => {
                        assert!(
                            (a.dot(wanted) - b.dot(wanted)).abs() < 1e-6,
                            "cell {cell:?} hint {hint}"
                        );
                        compared += 1;
                    }
                    (None, None) => {}
                    (a, b) => panic!("cell {cell:?} hint {hint}: plain {a:?}, hinted {b:?}"),
                }
            }
        }
        assert!(compared > 1000, "{compared}");
    }
}
