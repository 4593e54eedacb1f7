//! Table I of the paper: the planner with each of the four parameter sets on a fixed set of mug
//! scenarios — nodes expanded, time per plan, path length — against the `pathfinding` crate's
//! `astar` on the same graph with the same costs and heuristic (the peer), and the whole per-frame
//! re-plan of [`grab_core::plan::session::PlanSession`].

use std::cell::RefCell;
use std::cmp::Ordering;
use std::hint::black_box;
use std::ops::Add;

use glam::{Mat3, Vec3};
use grab_core::geometry::Pose;
use grab_core::grasp::{
    leg_obstacles, object_obstacle, select_reachable_grasp, GraspCheck, MapSpace, MUG_BODY,
    MUG_RULES,
};
use grab_core::joints::Arm;
use grab_core::kinematics::forward;
use grab_core::plan::astar::{
    cell_id, usable_direction, CellSpace, HandModel, PlanRequest, PlanStatus, Planner,
    PlannerParams,
};
use grab_core::plan::collision::Cylinder;
use grab_core::plan::realise::RealiseParams;
use grab_core::plan::session::{GraspScene, MapPlanSession, SessionConfig};
use grab_core::plan::spline::Waypoint;
use grab_core::reach::{ReachMap, ShoulderPosition};
use pathfinding::num_traits::Zero;

use super::{time, time_interleaved, Bench, Timing};
use crate::plan_scenario::{rest_joints, LEFT_MAP};

/// The factors `(f_c0, f_c1, f_h0, f_h1)` of one row of Table I.
pub type Factors = (f32, f32, f32, f32);

/// The four parameter sets of Table I, with their names.
pub const TABLE_I: [(&str, Factors); 4] = [
    ("plan_table_i_1", PlannerParams::TABLE_I_1),
    ("plan_table_i_2", PlannerParams::TABLE_I_2),
    ("plan_table_i_3", PlannerParams::TABLE_I_3),
    ("plan_table_i_4", PlannerParams::TABLE_I_4),
];

/// One scenario: the mug, the obstacles, and the planner's two ends.
#[derive(Clone, Debug)]
pub struct Case {
    /// The mug in the standing torso frame.
    pub object: Pose,
    /// The mug's body, the legs, extra cylinders.
    pub obstacles: Vec<Cylinder>,
    /// A*'s start: the pre-grasp pose of the selected grasp.
    pub grasp: Waypoint,
    /// A*'s goal: the hand hanging at the side.
    pub hand: Waypoint,
    /// The grasp rule's hand "up".
    pub hand_up: Vec3,
}

/// Each case's planner parameters for one row of Table I (the factors, the case's hand-up).
pub fn case_params(cases: &[Case], factors: Factors) -> Vec<PlannerParams> {
    cases
        .iter()
        .map(|c| PlannerParams {
            hand_up: c.hand_up,
            ..PlannerParams::with_factors(factors)
        })
        .collect()
}

/// Each case's plan request with its parameters from [`case_params`].
pub fn case_requests<'a>(
    cases: &'a [Case],
    params: &'a [PlannerParams],
    hand_model: &'a HandModel,
) -> Vec<PlanRequest<'a>> {
    cases
        .iter()
        .zip(params)
        .map(|(c, p)| PlanRequest {
            grasp: c.grasp,
            hand: c.hand,
            obstacles: &c.obstacles,
            hand_model,
            params: p,
        })
        .collect()
}

/// The fixed scenarios: mugs in front of the left hand at several places and turns (those with a
/// reachable grasp), one with an extra post in the way (like the paper's Fig. 12). The places
/// and the post moved when the hand became the URDF's (session 10): the true hand, its roll
/// required, grasps our mug only nearer the body (x 0.10–0.16 m) and turned 0.6–1.8 rad.
pub fn cases(map: &ReachMap<'_, 13824>) -> Vec<Case> {
    let hand_model = HandModel::nao_open();
    let rest = forward(Arm::Left, &rest_joints(Arm::Left)).expect("rest within limits");
    let hand = Waypoint {
        reference: rest.reference,
        dir: rest.lower_arm_dir,
    };
    let mut out = Vec::new();
    let places: [(f32, f32, f32, f32, Option<Vec3>); 9] = [
        (0.12, 0.08, -0.06, 1.0, None),
        (0.10, 0.04, -0.06, 0.6, None),
        (0.12, 0.00, -0.04, 0.6, None),
        (0.12, 0.12, -0.06, 1.2, None),
        (0.12, 0.16, -0.06, 1.6, None),
        (0.14, 0.02, -0.06, 0.8, None),
        (0.12, 0.20, -0.06, 1.8, None),
        (0.14, -0.02, -0.04, 0.6, None),
        (0.12, 0.08, -0.06, 1.0, Some(Vec3::new(0.08, 0.18, -0.2))),
    ];
    for (x, y, z, yaw, post) in places {
        let object = Pose::new(Mat3::from_rotation_z(yaw), Vec3::new(x, y, z));
        let mut obstacles = vec![object_obstacle(&object, Vec3::Z, MUG_BODY.0, MUG_BODY.1)];
        obstacles.extend(leg_obstacles());
        if let Some(base) = post {
            obstacles.push(Cylinder::upright(base, 0.25, 0.012));
        }
        let check = GraspCheck {
            hand_model: &hand_model,
            obstacles: &obstacles,
            approach: 0.03,
            realise: RealiseParams::default(),
            wrist_yaw: 0.0,
        };
        if let Ok(g) =
            select_reachable_grasp(map, &MUG_RULES, &object, ShoulderPosition::Stand, &check)
        {
            out.push(Case {
                object,
                obstacles,
                grasp: g.approach[0].waypoint,
                hand,
                hand_up: g.choice.hand_up,
            });
        }
    }
    out
}

/// A path cost for `pathfinding`, which needs a totally ordered cost with a zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cost(pub f32);

impl Eq for Cost {}

impl PartialOrd for Cost {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Cost {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0.total_cmp(&other.0)
    }
}

impl Add for Cost {
    type Output = Cost;
    fn add(self, o: Cost) -> Cost {
        Cost(self.0 + o.0)
    }
}

impl Zero for Cost {
    fn zero() -> Self {
        Cost(0.0)
    }
    fn is_zero(&self) -> bool {
        self.0 == 0.0
    }
}

/// What the peer found.
#[derive(Clone, Debug)]
pub struct PeerResult {
    /// Cells from the start (grasp) to the goal (hand).
    pub path: Vec<u32>,
    /// The path's cost (9).
    pub cost: f32,
    /// Nodes whose successors were asked for (expansions).
    pub expanded: u32,
}

/// The `pathfinding` crate's A* on the planner's graph: the same usable cells and directions
/// ([`usable_direction`], evaluated lazily as the planner does, with the two ends usable with the
/// request's directions), the same 26-neighbour edges under the turn limit, the same cost (9) and
/// heuristic (6).
pub fn peer_astar<S: CellSpace>(space: &S, req: &PlanRequest<'_>) -> Option<PeerResult> {
    let [nx, ny, nz] = space.dims();
    let start_c = space.cell_of(req.grasp.reference)?;
    let goal_c = space.cell_of(req.hand.reference)?;
    let (start, goal) = (cell_id(space, start_c), cell_id(space, goal_c));
    let cells = (nx * ny * nz) as usize;
    // 0 = not evaluated, 1 = usable, 2 = unusable.
    let memo = RefCell::new((vec![0u8; cells], vec![Vec3::ZERO; cells]));
    {
        let mut m = memo.borrow_mut();
        for (c, d) in [(start, req.grasp.dir), (goal, req.hand.dir)] {
            m.0[c as usize] = 1;
            m.1[c as usize] = d.normalize();
        }
    }
    let unid = |i: u32| [i % nx, (i / nx) % ny, i / (nx * ny)];
    let p = req.params;
    let x_goal = space.center(goal_c);
    let d_goal = req.hand.dir.normalize();
    let cos_turn = p.max_turn.cos();
    let mut expanded = 0u32;
    let result = pathfinding::prelude::astar(
        &start,
        |&n| {
            expanded += 1;
            let c = unid(n);
            let mut m = memo.borrow_mut();
            let (x_c, d_c) = (space.center(c), m.1[n as usize]);
            let mut out = Vec::with_capacity(26);
            for dz in -1i32..=1 {
                for dy in -1i32..=1 {
                    for dx in -1i32..=1 {
                        let q = [c[0] as i32 + dx, c[1] as i32 + dy, c[2] as i32 + dz];
                        if (dx, dy, dz) == (0, 0, 0)
                            || q[0] < 0
                            || q[1] < 0
                            || q[2] < 0
                            || q[0] >= nx as i32
                            || q[1] >= ny as i32
                            || q[2] >= nz as i32
                        {
                            continue;
                        }
                        let qc = [q[0] as u32, q[1] as u32, q[2] as u32];
                        let qi = cell_id(space, qc) as usize;
                        if m.0[qi] == 0 {
                            match usable_direction(space, req, qc) {
                                Some(d) => {
                                    m.0[qi] = 1;
                                    m.1[qi] = d;
                                }
                                None => m.0[qi] = 2,
                            }
                        }
                        if m.0[qi] != 1 || m.1[qi].dot(d_c) < cos_turn {
                            continue;
                        }
                        let cost = p.f_c0 * (space.center(qc) - x_c).length()
                            + p.f_c1 * (m.1[qi] - d_c).length();
                        out.push((qi as u32, Cost(cost)));
                    }
                }
            }
            out
        },
        |&n| {
            let m = memo.borrow();
            Cost(
                p.f_h0 * (space.center(unid(n)) - x_goal).length()
                    + p.f_h1 * (m.1[n as usize] - d_goal).length(),
            )
        },
        |&n| n == goal,
    );
    result.map(|(path, cost)| PeerResult {
        path,
        cost: cost.0,
        expanded,
    })
}

type BenchPlanner = Planner<13824, 216, 8192>;

fn per_case(t: Timing, n: usize) -> Timing {
    Timing {
        median_ns: t.median_ns / n as f64,
        p90_ns: t.p90_ns / n as f64,
    }
}

/// Register the Table I and re-planning stages.
pub fn register(b: &mut Bench) {
    if !b.wants("plan_") {
        return;
    }
    let map = ReachMap::<13824>::parse(LEFT_MAP).expect("committed map");
    let space = MapSpace::new(&map, ShoulderPosition::Stand);
    let cases = cases(&map);
    let n = cases.len();
    let hand_model = HandModel::nao_open();
    let mut planner = Box::new(BenchPlanner::new());
    for (name, factors) in TABLE_I {
        if !b.wants(name) {
            continue;
        }
        let params = case_params(&cases, factors);
        let requests = case_requests(&cases, &params, &hand_model);
        // One untimed run for the figures of merit.
        let (mut expanded, mut length, mut found, mut optimal) = (0u64, 0f64, 0, 0);
        let mut evaluated = 0u64;
        let (mut cost_equal, mut peer_expanded) = (true, 0u64);
        let mut path = heapless::Vec::<Waypoint, 128>::new();
        for r in &requests {
            let rep = planner.plan(&space, r, &mut path).expect("valid request");
            expanded += rep.expanded as u64;
            evaluated += rep.evaluated as u64;
            let peer = peer_astar(&space, r);
            peer_expanded += peer.as_ref().map_or(0, |p| p.expanded as u64);
            if let PlanStatus::Found { optimal: o } = rep.status {
                found += 1;
                optimal += o as u32;
                length += path
                    .windows(2)
                    .map(|w| (w[1].reference - w[0].reference).length() as f64)
                    .sum::<f64>();
                if let Some(p) = &peer {
                    cost_equal &= (p.cost - rep.cost).abs() <= 1e-4 * rep.cost.max(1.0);
                } else {
                    cost_equal = false;
                }
            } else {
                cost_equal &= peer.is_none();
            }
        }
        let [t, peer] = time_interleaved(
            b.budget_ms,
            [
                &mut || {
                    for r in &requests {
                        black_box(planner.plan(&space, black_box(r), &mut path).ok());
                    }
                },
                &mut || {
                    for r in &requests {
                        black_box(peer_astar(&space, black_box(r)));
                    }
                },
            ],
        );
        let (t, peer) = (per_case(t, n), per_case(peer, n));
        let admissible = params[0].is_admissible();
        b.push_us(name, t)
            .peer("pathfinding_astar", peer.us().0)
            .limit("target_0_5_ms_per_plan", 500.0)
            .extra(
                "factors_c0_c1_h0_h1",
                vec![factors.0, factors.1, factors.2, factors.3],
            )
            .extra("scenarios", n)
            .extra("found", found)
            .extra("optimal", optimal)
            .extra("nodes_expanded_mean", expanded as f64 / n as f64)
            .extra("peer_nodes_expanded_mean", peer_expanded as f64 / n as f64)
            .extra("cells_evaluated_mean", evaluated as f64 / n as f64)
            .extra("path_length_m_mean", length / found.max(1) as f64)
            .extra("admissible", admissible)
            .extra("cost_equal_to_peer", cost_equal)
            .extra("speedup_vs_peer", peer.median_ns / t.median_ns);
    }
    if b.wants("plan_session_replan") {
        // The whole re-plan of one frame while the mug drifts 0.5 mm per frame: grasp selection
        // (inverse kinematics), A*, waypoint realisation and path checks (cached), the spline.
        let mut session = Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default()));
        let base = cases[0].object;
        let frames: Vec<(Pose, Vec<Cylinder>)> = (0..40)
            .map(|k| {
                let o = Pose::new(
                    base.rotation,
                    base.translation + Vec3::new(0.0, 0.0005 * k as f32, 0.0),
                );
                let mut obs = vec![object_obstacle(&o, Vec3::Z, MUG_BODY.0, MUG_BODY.1)];
                obs.extend(leg_obstacles());
                (o, obs)
            })
            .collect();
        let mut k = 0;
        let mut ok = 0u64;
        let mut total = 0u64;
        let t = time(b.budget_ms, || {
            let (o, obs) = &frames[k % frames.len()];
            k += 1;
            let scene = GraspScene {
                object_in_torso: *o,
                rules: &MUG_RULES,
                shoulder: ShoulderPosition::Stand,
                joints: rest_joints(Arm::Left),
                obstacles: obs,
            };
            total += 1;
            ok += session.replan(&map, black_box(&scene)).is_ok() as u64;
        });
        b.push_us("plan_session_replan", t)
            .extra("frames_planned_fraction", ok as f64 / total.max(1) as f64);
    }
}
