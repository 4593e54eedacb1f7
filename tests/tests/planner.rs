//! The A* planner against an independent Dijkstra on the same graph, and its bounded-storage reports.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use glam::Vec3;
use grab_core::plan::astar::{
    usable_direction, CellSpace, HandModel, PlanRequest, PlanStatus, Planner, PlannerParams,
};
use grab_core::plan::collision::Cylinder;
use grab_core::plan::spline::Waypoint;
use proptest::prelude::*;

const N: u32 = 10;

/// A 10×10×10 grid of 20 mm cells whose reachable directions vary from cell to cell.
struct Grid {
    origin: Vec3,
    cell: f32,
    dirs: Vec<Vec3>,
}

impl Grid {
    fn new() -> Self {
        let mut dirs = Vec::new();
        for k in 0..40 {
            // A spiral of directions over the forward hemisphere.
            let z = 1.0 - (k as f32 + 0.5) / 40.0;
            let r = (1.0 - z * z).sqrt();
            let a = k as f32 * 2.399_963;
            dirs.push(Vec3::new(z, r * a.cos(), r * a.sin()));
        }
        Grid {
            origin: Vec3::new(0.05, -0.1, -0.1),
            cell: 0.02,
            dirs,
        }
    }
}

impl CellSpace for Grid {
    fn dims(&self) -> [u32; 3] {
        [N, N, N]
    }
    fn center(&self, c: [u32; 3]) -> Vec3 {
        self.origin + (Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32) + 0.5) * self.cell
    }
    fn cell_of(&self, p: Vec3) -> Option<[u32; 3]> {
        let q = (p - self.origin) / self.cell;
        if q.min_element() < 0.0 || q.max_element() >= N as f32 || !q.is_finite() {
            return None;
        }
        Some([q.x as u32, q.y as u32, q.z as u32])
    }
    fn nearest_direction(&self, c: [u32; 3], wanted: Vec3, max_angle: f32) -> Option<Vec3> {
        // Each cell holds every third spiral direction, starting at an offset from its index.
        let off = ((c[0] * 7 + c[1] * 3 + c[2]) % 3) as usize;
        let best = self
            .dirs
            .iter()
            .skip(off)
            .step_by(3)
            .max_by(|a, b| a.dot(wanted).total_cmp(&b.dot(wanted)))?;
        (best.dot(wanted) >= max_angle.cos()).then_some(*best)
    }
}

#[derive(PartialEq)]
struct Entry(f32, u32);
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0)
    }
}

/// Textbook Dijkstra over the planner's graph: same usable cells, same directions, same edges.
fn dijkstra(space: &Grid, req: &PlanRequest<'_>) -> Option<f32> {
    let id = |c: [u32; 3]| (c[0] + N * (c[1] + N * c[2])) as usize;
    let start = space.cell_of(req.grasp.reference)?;
    let goal = space.cell_of(req.hand.reference)?;
    let mut dir = vec![None; (N * N * N) as usize];
    for z in 0..N {
        for y in 0..N {
            for x in 0..N {
                dir[id([x, y, z])] = usable_direction(space, req, [x, y, z]);
            }
        }
    }
    dir[id(start)] = Some(req.grasp.dir.normalize());
    dir[id(goal)] = Some(req.hand.dir.normalize());
    let p = req.params;
    let mut dist = vec![f32::INFINITY; dir.len()];
    let mut heap = BinaryHeap::new();
    dist[id(start)] = 0.0;
    heap.push(Entry(0.0, id(start) as u32));
    while let Some(Entry(d, i)) = heap.pop() {
        let i = i as usize;
        if d > dist[i] {
            continue;
        }
        if i == id(goal) {
            return Some(d);
        }
        let c = [i as u32 % N, (i as u32 / N) % N, i as u32 / (N * N)];
        let (xc, dc) = (space.center(c), dir[i].unwrap());
        for dz in -1i32..=1 {
            for dy in -1i32..=1 {
                for dx in -1i32..=1 {
                    let n = [c[0] as i32 + dx, c[1] as i32 + dy, c[2] as i32 + dz];
                    if (dx, dy, dz) == (0, 0, 0) || n.iter().any(|&v| v < 0 || v >= N as i32) {
                        continue;
                    }
                    let nc = [n[0] as u32, n[1] as u32, n[2] as u32];
                    let Some(dn) = dir[id(nc)] else { continue };
                    if dn.dot(dc) < p.max_turn.cos() {
                        continue;
                    }
                    let xn = space.center(nc);
                    let nd = d + p.f_c0 * (xn - xc).length() + p.f_c1 * (dn - dc).length();
                    if nd < dist[id(nc)] {
                        dist[id(nc)] = nd;
                        heap.push(Entry(nd, id(nc) as u32));
                    }
                }
            }
        }
    }
    None
}

type BigPlanner = Planner<1000, 16, 4096>;

fn cyl() -> impl Strategy<Value = Cylinder> {
    (0.05f32..0.25, -0.1f32..0.1, 0.005f32..0.03)
        .prop_map(|(x, y, r)| Cylinder::upright(Vec3::new(x, y, -0.12), 0.25, r))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// Admissible settings (Table I rows 1 and 2) give exactly Dijkstra's cost.
    #[test]
    fn admissible_astar_equals_dijkstra(
        obstacles in proptest::collection::vec(cyl(), 0..4),
        s in (0u32..N, 0u32..N, 0u32..N), g in (0u32..N, 0u32..N, 0u32..N),
        row in 0usize..2,
    ) {
        let grid = Grid::new();
        let factors = [PlannerParams::TABLE_I_1, PlannerParams::TABLE_I_2][row];
        let params = PlannerParams { max_turn: 40f32.to_radians(), max_deviation: 45f32.to_radians(), ..PlannerParams::with_factors(factors) };
        let hand = HandModel::nao_open();
        let at = |c: (u32, u32, u32)| grid.center([c.0, c.1, c.2]);
        let req = dijkstra_case_request(at(s), at(g), &obstacles, &hand, &params);
        let mut planner = Box::new(BigPlanner::new());
        let mut path = heapless::Vec::<Waypoint, 1000>::new();
        let report = planner.plan(&grid, &req, &mut path).unwrap();
        match (report.status, dijkstra(&grid, &req)) {
            (PlanStatus::Found { optimal }, Some(best)) => {
                prop_assert!(optimal);
                prop_assert!((report.cost - best).abs() <= 1e-4 * best.max(1.0), "A* {} vs Dijkstra {}", report.cost, best);
                // The path starts at the hand and ends at the grasp, and each step respects the turn limit.
                prop_assert_eq!(path[0].reference, req.hand.reference);
                prop_assert_eq!(path[path.len() - 1].reference, req.grasp.reference);
                for w in path.windows(2) {
                    prop_assert!(w[0].dir.dot(w[1].dir) >= params.max_turn.cos() - 1e-5);
                    prop_assert!((w[0].reference - w[1].reference).length() <= 0.02 * 3f32.sqrt() + 1e-5 + 0.02);
                }
                // No waypoint between the ends lets a finger touch an obstacle.
                // (Start and goal in one cell give the one-waypoint path.)
                for w in path.iter().skip(1).take(path.len().saturating_sub(2)) {
                    prop_assert!(!hand.collides(w.reference, w.dir, params.hand_up, &obstacles));
                }
            }
            (PlanStatus::NoPath { proven }, None) => prop_assert!(proven),
            (status, best) => prop_assert!(false, "A* says {:?}, Dijkstra {:?}", status, best),
        }
    }
}

/// The request of the Dijkstra comparison: grasp at `grasp`, hand at `hand`, fixed directions.
fn dijkstra_case_request<'a>(
    grasp: Vec3,
    hand: Vec3,
    obstacles: &'a [Cylinder],
    hand_model: &'a HandModel,
    params: &'a PlannerParams,
) -> PlanRequest<'a> {
    PlanRequest {
        grasp: Waypoint {
            reference: grasp,
            dir: Vec3::new(1.0, 0.2, 0.0).normalize(),
        },
        hand: Waypoint {
            reference: hand,
            dir: Vec3::new(0.8, -0.3, 0.4).normalize(),
        },
        obstacles,
        hand_model,
        params,
    }
}

fn simple_request<'a>(
    grid: &Grid,
    obstacles: &'a [Cylinder],
    hand: &'a HandModel,
    params: &'a PlannerParams,
) -> PlanRequest<'a> {
    PlanRequest {
        grasp: Waypoint {
            reference: grid.center([1, 1, 1]),
            dir: Vec3::X,
        },
        hand: Waypoint {
            reference: grid.center([8, 8, 8]),
            dir: Vec3::X,
        },
        obstacles,
        hand_model: hand,
        params,
    }
}

#[test]
fn a_full_open_list_is_reported_as_not_provably_optimal() {
    let grid = Grid::new();
    let hand = HandModel::nao_open();
    let params = PlannerParams {
        max_turn: 40f32.to_radians(),
        max_deviation: 45f32.to_radians(),
        ..PlannerParams::default()
    };
    let req = simple_request(&grid, &[], &hand, &params);
    let mut tiny = Planner::<1000, 16, 3>::new();
    let mut path = heapless::Vec::<Waypoint, 64>::new();
    let r = tiny.plan(&grid, &req, &mut path).unwrap();
    assert!(r.dropped > 0);
    match r.status {
        PlanStatus::Found { optimal } => {
            assert!(!optimal || r.cost <= dijkstra(&grid, &req).unwrap() + 1e-5)
        }
        PlanStatus::NoPath { proven } => assert!(
            !proven,
            "a search that dropped nodes cannot prove there is no path"
        ),
    }
    // With room, the same request is solved optimally.
    let mut big = Box::new(BigPlanner::new());
    let r = big.plan(&grid, &req, &mut path).unwrap();
    assert_eq!(r.status, PlanStatus::Found { optimal: true });
}

#[test]
fn a_walled_off_goal_is_proven_unreachable_and_a_budget_is_not() {
    let grid = Grid::new();
    let hand = HandModel::nao_open();
    let params = PlannerParams {
        max_turn: 40f32.to_radians(),
        max_deviation: 45f32.to_radians(),
        ..PlannerParams::default()
    };
    // A wall of fat cylinders across x = 0.15 m.
    let wall: Vec<Cylinder> = (0..12)
        .map(|k| Cylinder::upright(Vec3::new(0.15, -0.11 + 0.02 * k as f32, -0.2), 0.4, 0.03))
        .collect();
    let req = simple_request(&grid, &wall, &hand, &params);
    let mut planner = Box::new(BigPlanner::new());
    let mut path = heapless::Vec::<Waypoint, 64>::new();
    let r = planner.plan(&grid, &req, &mut path).unwrap();
    assert_eq!(r.status, PlanStatus::NoPath { proven: true });
    assert!(path.is_empty());
    let few = PlannerParams {
        max_expansions: 5,
        ..params
    };
    let req = simple_request(&grid, &[], &hand, &few);
    let r = planner.plan(&grid, &req, &mut path).unwrap();
    assert_eq!(r.status, PlanStatus::NoPath { proven: false });
    assert_eq!(r.expanded, 5);
}

#[test]
fn bad_requests_are_errors() {
    use grab_core::plan::astar::PlanError;
    let grid = Grid::new();
    let hand = HandModel::nao_open();
    let params = PlannerParams::default();
    let mut planner = Box::new(BigPlanner::new());
    let mut path = heapless::Vec::<Waypoint, 8>::new();
    let mut req = simple_request(&grid, &[], &hand, &params);
    req.grasp.reference = Vec3::new(5.0, 0.0, 0.0);
    assert_eq!(
        planner.plan(&grid, &req, &mut path),
        Err(PlanError::StartOutside)
    );
    req.grasp.reference = Vec3::NAN;
    assert_eq!(
        planner.plan(&grid, &req, &mut path),
        Err(PlanError::NotFinite)
    );
    let mut small = Box::new(Planner::<100, 2, 16>::new());
    let req = simple_request(&grid, &[], &hand, &params);
    assert!(matches!(
        small.plan(&grid, &req, &mut path),
        Err(PlanError::StorageTooSmall { .. })
    ));
}

/// A case the property test found while the open list's entries lost their `g`: two exact
/// entries of one cell with the same key (their costs differed in the last bit), the first of
/// which failed its finger check; the second must not expand the cell.
#[test]
fn an_entry_left_from_before_a_failed_finger_check_does_not_expand_the_cell() {
    let obstacles = [Cylinder::upright(
        Vec3::new(0.154_659_69, -0.055_085_056, -0.12),
        0.25,
        0.024_002_055,
    )];
    let grid = Grid::new();
    let params = PlannerParams {
        max_turn: 40f32.to_radians(),
        max_deviation: 45f32.to_radians(),
        ..PlannerParams::with_factors(PlannerParams::TABLE_I_1)
    };
    let hand = HandModel::nao_open();
    let req = dijkstra_case_request(
        grid.center([1, 1, 9]),
        grid.center([1, 1, 2]),
        &obstacles,
        &hand,
        &params,
    );
    let mut planner = Box::new(BigPlanner::new());
    let mut path = heapless::Vec::<Waypoint, 1000>::new();
    let report = planner.plan(&grid, &req, &mut path).unwrap();
    let best = dijkstra(&grid, &req).expect("a path");
    assert_eq!(report.status, PlanStatus::Found { optimal: true });
    assert!(
        (report.cost - best).abs() <= 1e-4 * best.max(1.0),
        "A* {} vs Dijkstra {best}",
        report.cost
    );
    for w in &path[1..path.len() - 1] {
        assert!(!hand.collides(w.reference, w.dir, params.hand_up, &obstacles));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// A planner reused over a sequence of requests gives each one exactly the report, path and
    /// cell states a fresh planner gives: nothing of one plan leaks into the next.
    #[test]
    fn a_reused_planner_answers_as_a_fresh_one(
        plans in proptest::collection::vec(
            (
                proptest::collection::vec(cyl(), 0..3),
                (0u32..N, 0u32..N, 0u32..N),
                (0u32..N, 0u32..N, 0u32..N),
                0usize..4,
            ),
            1..5,
        ),
    ) {
        let grid = Grid::new();
        let hand = HandModel::nao_open();
        let mut reused = Box::new(BigPlanner::new());
        let mut path = heapless::Vec::<Waypoint, 1000>::new();
        let mut fresh_path = heapless::Vec::<Waypoint, 1000>::new();
        for (obstacles, s, g, row) in &plans {
            let factors = [
                PlannerParams::TABLE_I_1,
                PlannerParams::TABLE_I_2,
                PlannerParams::TABLE_I_3,
                PlannerParams::TABLE_I_4,
            ][*row];
            let params = PlannerParams {
                max_turn: 40f32.to_radians(),
                max_deviation: 45f32.to_radians(),
                ..PlannerParams::with_factors(factors)
            };
            let at = |c: &(u32, u32, u32)| grid.center([c.0, c.1, c.2]);
            let req = dijkstra_case_request(at(s), at(g), obstacles, &hand, &params);
            let got = reused.plan(&grid, &req, &mut path).unwrap();
            let mut fresh = Box::new(BigPlanner::new());
            let want = fresh.plan(&grid, &req, &mut fresh_path).unwrap();
            prop_assert_eq!(got, want);
            prop_assert_eq!(&path, &fresh_path);
            for id in 0..N * N * N {
                prop_assert_eq!(reused.was_evaluated(id), fresh.was_evaluated(id), "{}", id);
                prop_assert_eq!(reused.was_expanded(id), fresh.was_expanded(id), "{}", id);
                prop_assert_eq!(reused.was_checked(id), fresh.was_checked(id), "{}", id);
                prop_assert_eq!(reused.was_usable(id), fresh.was_usable(id), "{}", id);
            }
        }
    }
}
