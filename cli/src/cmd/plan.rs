//! `grab plan --scenario FILE.json [--figure OUT]`: one grasp plan for a scenario (the format is in
//! the README, "Planning scenarios"), as JSON, and a top view like the paper's Fig. 10–12.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use glam::Vec3;
use grab_core::grasp::MapSpace;
use grab_core::kinematics::forward;
use grab_core::plan::astar::{
    CellSpace, HandModel, PlanRequest, PlanStatus, Planner, PlannerParams,
};
use grab_core::plan::session::{
    GraspScene, PlanSession, ReplanError, ReplanReport, SessionConfig, StepError,
};
use grab_core::plan::spline::Waypoint;
use grab_core::reach::ReachMap;
use serde_json::{json, Value};

use super::CmdResult;
use crate::cli_err;
use crate::figures::{Plot2d, Shape};
use crate::plan_scenario::{default_map, parse_scenario, Scenario, MAX_OPEN_LIST};

/// Cells the command holds: the committed 20 mm maps (24³).
pub const CELLS: usize = 13824;
/// Bitset words over the cells.
pub const WORDS: usize = CELLS.div_ceil(64);
/// Waypoints a path may have.
pub const PATH: usize = 128;

/// The session the command plans with.
pub type CliSession = PlanSession<CELLS, WORDS, MAX_OPEN_LIST, PATH>;

/// Arguments of `grab plan`.
#[derive(Args, Debug)]
pub struct PlanArgs {
    /// The scenario, JSON (format in the README, section "Planning scenarios").
    #[arg(long)]
    scenario: PathBuf,
    /// Write a top view of the plan (evaluated and expanded cells, the path, the lower-arm
    /// directions, the obstacles) like the paper's Fig. 10–12: `.svg` or `.png`.
    #[arg(long)]
    figure: Option<PathBuf>,
}

fn v3(v: Vec3) -> Value {
    json!([v.x, v.y, v.z])
}

fn waypoints_json(w: &[Waypoint]) -> Value {
    Value::Array(
        w.iter()
            .map(|w| json!({"reference": v3(w.reference), "dir": v3(w.dir)}))
            .collect(),
    )
}

/// Why there is no plan, in words.
pub fn reason(e: &ReplanError, report: &ReplanReport, params: &PlannerParams) -> String {
    use grab_core::grasp::NoGrasp;
    match e {
        ReplanError::BadInput => "bad input: joints or pose not finite or outside the limits".into(),
        ReplanError::NoGrasp(NoGrasp::NotInMap) => {
            "no grasp: no rule's point and cone match the reachability map at this shoulder position".into()
        }
        ReplanError::NoGrasp(NoGrasp::OutOfReach) => {
            "no grasp: the map matches, but inverse kinematics reaches no rule's point inside its cone".into()
        }
        ReplanError::NoGrasp(NoGrasp::Collides) => {
            "no grasp: the open hand touches an obstacle at every reachable grasp".into()
        }
        ReplanError::NoGrasp(NoGrasp::NoApproach) => {
            "no grasp: no reachable grasp has a clear straight approach".into()
        }
        ReplanError::Plan(p) => format!("the planner cannot start: {p:?}"),
        ReplanError::PathTooLong => format!("the path has more than {PATH} waypoints"),
        ReplanError::NoPath { proven: true } => {
            "proven: no path through the usable cells (the whole reachable graph was searched)".into()
        }
        ReplanError::NoPath { proven: false } => match report.plan {
            Some(p) if p.expanded >= params.max_expansions => {
                format!("budget: {} expansions ran out", params.max_expansions)
            }
            Some(p) if matches!(p.status, PlanStatus::NoPath { .. }) && p.dropped > 0 => format!(
                "budget: the open list was full ({} nodes dropped), so no path is not proven",
                p.dropped
            ),
            _ if report.blocked > 0 => format!(
                "budget: {} cells were not realisable by inverse kinematics and blocked in {} attempts",
                report.blocked, report.attempts
            ),
            _ => "budget ran out".into(),
        },
    }
}

/// Run `grab plan`.
pub fn run(args: &PlanArgs) -> CmdResult {
    if let Some(f) = &args.figure {
        if !matches!(f.extension().and_then(|e| e.to_str()), Some("svg" | "png")) {
            return Err(cli_err!(
                "{}: the figure must end in .svg or .png",
                f.display()
            ));
        }
    }
    let text = std::fs::read_to_string(&args.scenario)
        .map_err(|e| cli_err!("cannot read {}: {e}", args.scenario.display()))?;
    let sc = parse_scenario(&text).map_err(|e| cli_err!("{}: {e}", args.scenario.display()))?;
    let owned;
    let bytes: &[u8] = match &sc.map {
        None => default_map(sc.arm),
        Some(m) => {
            let p = Path::new(m);
            let p = if p.is_relative() {
                args.scenario.parent().unwrap_or(Path::new(".")).join(p)
            } else {
                p.to_path_buf()
            };
            owned =
                std::fs::read(&p).map_err(|e| cli_err!("cannot read map {}: {e}", p.display()))?;
            &owned
        }
    };
    let map = ReachMap::<CELLS>::parse(bytes).map_err(|e| cli_err!("bad map: {e}"))?;
    if map.arm() != sc.arm {
        return Err(cli_err!("the map is for the other arm"));
    }
    let (out, figure) = plan(&sc, &map)?;
    println!("{out}");
    if let Some(path) = &args.figure {
        figure.write(path)?;
    }
    Ok(())
}

/// Plan a scenario: the JSON answer and the figure.
pub fn plan(sc: &Scenario, map: &ReachMap<'_, CELLS>) -> CmdResult<(Value, Plot2d)> {
    let config = SessionConfig {
        params: sc.params,
        approach: sc.approach,
        ..SessionConfig::default()
    };
    let mut session = Box::new(CliSession::new(sc.arm, config));
    session.set_open_limit(sc.open_list);
    let scene = GraspScene {
        object_in_torso: sc.object,
        rules: &sc.rules,
        shoulder: sc.shoulder,
        joints: sc.joints,
        obstacles: &sc.obstacles,
    };
    let t = Instant::now();
    let result = session.replan(map, &scene);
    let replan_us = t.elapsed().as_secs_f64() * 1e6;
    let report = *session.last_report();
    if result == Err(ReplanError::BadInput) {
        return Err(cli_err!(
            "{}",
            reason(&ReplanError::BadInput, &report, &sc.params)
        ));
    }

    // The planner alone on the same request (first attempt, nothing blocked), timed.
    let mut astar = Value::Null;
    if let Some(g) = report.grasp {
        let space = MapSpace::new(map, sc.shoulder);
        let fk = forward(sc.arm, &sc.joints).map_err(|e| cli_err!("hand: {e:?}"))?;
        let st = sc.shoulder.standing_from_torso();
        let hand_model = HandModel::nao_open();
        let params = PlannerParams {
            hand_up: g.choice.hand_up,
            ..sc.params
        };
        let req = PlanRequest {
            grasp: g.approach[0].waypoint,
            hand: Waypoint {
                reference: st.transform_point(fk.reference),
                dir: st.transform_vector(fk.lower_arm_dir),
            },
            obstacles: &sc.obstacles,
            hand_model: &hand_model,
            params: &params,
        };
        let mut planner = Box::new(Planner::<CELLS, WORDS, MAX_OPEN_LIST>::new());
        planner.set_open_limit(sc.open_list);
        let mut path = heapless::Vec::<Waypoint, PATH>::new();
        let mut times = Vec::new();
        let mut last = None;
        for _ in 0..5 {
            let t = Instant::now();
            last = Some(planner.plan(&space, &req, &mut path));
            times.push(t.elapsed().as_secs_f64() * 1e6);
        }
        times.sort_by(|a, b| a.total_cmp(b));
        if let Some(Ok(r)) = last {
            astar = json!({
                "time_us": times[times.len() / 2],
                "nodes_expanded": r.expanded,
                "status": format!("{:?}", r.status),
                "cost": r.cost,
            });
        }
    }

    // Follow the trajectory to its end.
    let mut followed = Vec::new();
    let mut trajectory = Value::Null;
    if result.is_ok() {
        let mut steps = 0usize;
        let mut error = Value::Null;
        loop {
            match session.step() {
                Ok(s) => {
                    steps += 1;
                    let fk = forward(sc.arm, &s.joints).map_err(|e| cli_err!("{e:?}"))?;
                    followed.push(
                        sc.shoulder
                            .standing_from_torso()
                            .transform_point(fk.reference),
                    );
                    if s.done {
                        break;
                    }
                }
                Err(e) => {
                    error = Value::String(match e {
                        StepError::NoTrajectory => "no trajectory".into(),
                        StepError::Trajectory(t) => format!("{t:?}"),
                        StepError::Collision { u } => format!("collision at u = {u}"),
                    });
                    break;
                }
            }
            if steps > 20_000 {
                error = Value::String("more than 20000 steps".into());
                break;
            }
        }
        let dt = config.limits.dt as f64;
        trajectory = json!({
            "steps": steps,
            "duration_s": steps as f64 * dt,
            "reached_grasp": error.is_null(),
            "error": error,
        });
    }

    let plan = report.plan;
    let status = match &result {
        Ok(_) => "found",
        Err(ReplanError::NoGrasp(_)) => "no_grasp",
        Err(_) => "no_path",
    };
    let grasp = report.grasp.map(|g| {
        json!({
            "rule": g.choice.rule,
            "shoulder": g.choice.shoulder.name(),
            "palm": v3(g.choice.palm),
            "reference": v3(g.choice.reference),
            "direction": v3(g.choice.direction),
            "angle_deg": g.choice.angle.to_degrees(),
            "joints": g.joints,
            "pre_grasp": v3(g.approach[0].waypoint.reference),
        })
    });
    let out = json!({
        "found": result.is_ok(),
        "status": status,
        "optimal": result.is_ok() && matches!(plan.map(|p| p.status), Some(PlanStatus::Found { optimal: true }) | None),
        "reason": match &result {
            Ok(_) => Value::Null,
            Err(e) => Value::String(reason(e, &report, &sc.params)),
        },
        "params": {
            "name": sc.params_name,
            "f_c0": sc.params.f_c0, "f_c1": sc.params.f_c1, "f_h0": sc.params.f_h0, "f_h1": sc.params.f_h1,
            "admissible": sc.params.is_admissible(),
        },
        "grasp": grasp,
        "waypoints": waypoints_json(session.waypoints()),
        "planned_waypoints": waypoints_json(session.planned_waypoints()),
        "nodes_expanded": plan.map(|p| p.expanded).unwrap_or(0),
        "nodes_evaluated": plan.map(|p| p.evaluated).unwrap_or(0),
        "nodes_dropped": plan.map(|p| p.dropped).unwrap_or(0),
        "cost": plan.map(|p| p.cost).unwrap_or(0.0),
        "path_length_m": report.path_length,
        "attempts": report.attempts,
        "blocked_cells": report.blocked,
        "ik_calls": report.ik_calls,
        "open_list": sc.open_list,
        "time_us": {"replan": replan_us, "astar_alone": astar},
        "trajectory": trajectory,
    });
    let view = FigureScene {
        name: &sc.params_name,
        shoulder: sc.shoulder,
        obstacles: &sc.obstacles,
    };
    let figure = plan_figure(&view, map, &session, &followed, status);
    Ok((out, figure))
}

/// What a plan figure shows besides the session.
pub struct FigureScene<'a> {
    /// The parameter set's name (for the title).
    pub name: &'a str,
    /// The torso posture planned for.
    pub shoulder: grab_core::reach::ShoulderPosition,
    /// The obstacles (standing torso frame).
    pub obstacles: &'a [grab_core::plan::collision::Cylinder],
}

/// The top view of a session's last plan (paper Fig. 10–12): u = −y (the robot's right to the
/// right), v = x (forward up); evaluated and expanded cells, the waypoints with their lower-arm
/// directions, the Bezier path, the followed reference point and the obstacles.
pub fn plan_figure<const OPEN: usize>(
    sc: &FigureScene<'_>,
    map: &ReachMap<'_, CELLS>,
    session: &grab_core::plan::session::PlanSession<CELLS, WORDS, OPEN, PATH>,
    followed: &[Vec3],
    status: &str,
) -> Plot2d {
    let top = |p: Vec3| (-p.y, p.x);
    let space = MapSpace::new(map, sc.shoulder);
    let [nx, ny, nz] = space.dims();
    let planner = session.planner();
    let mut shapes = Vec::new();
    let mut pts: Vec<(f32, f32)> = Vec::new();
    let (c_unusable, c_usable, c_expanded, c_blocked) =
        ([200, 200, 200], [150, 190, 235], [40, 90, 200], [0, 0, 0]);
    let mut evaluated = 0;
    for id in 0..nx * ny * nz {
        if !planner.was_evaluated(id) {
            continue;
        }
        evaluated += 1;
        let c = [id % nx, (id / nx) % ny, id / (nx * ny)];
        let p = top(space.center(c));
        pts.push(p);
        let (color, r) = if session.was_blocked(id) {
            (c_blocked, 2.5)
        } else if planner.was_expanded(id) {
            (c_expanded, 2.0)
        } else if planner.was_usable(id) {
            (c_usable, 1.5)
        } else {
            (c_unusable, 1.5)
        };
        shapes.push(Shape::Dot { at: p, r, color });
    }
    let c_obstacle = [235, 140, 30];
    for o in sc.obstacles {
        for end in [o.axis.a, o.axis.b] {
            shapes.push(Shape::Circle {
                at: top(end),
                r: o.radius,
                color: c_obstacle,
                fill: true,
            });
            let (u, v) = top(end);
            pts.push((u - o.radius, v - o.radius));
            pts.push((u + o.radius, v + o.radius));
        }
    }
    let c_path = [40, 110, 220];
    if let Some(path) = session.path() {
        let n = 200;
        let points: Vec<(f32, f32)> = (0..=n)
            .map(|k| top(path.eval(path.total() * k as f32 / n as f32).0.reference))
            .collect();
        pts.extend(points.iter().copied());
        shapes.push(Shape::Polyline {
            points,
            width: 2.0,
            color: c_path,
        });
    }
    let c_planned = [120, 0, 0];
    for w in session.planned_waypoints() {
        shapes.push(Shape::Dot {
            at: top(w.reference),
            r: 2.0,
            color: c_planned,
        });
    }
    let c_dir = [220, 30, 30];
    for w in session.waypoints() {
        // The lower arm: from the reference point back toward the elbow.
        shapes.push(Shape::Line {
            a: top(w.reference),
            b: top(w.reference - w.dir * 0.06),
            width: 1.5,
            color: c_dir,
        });
        shapes.push(Shape::Dot {
            at: top(w.reference),
            r: 2.5,
            color: c_dir,
        });
        pts.push(top(w.reference));
    }
    let c_followed = [30, 160, 60];
    if followed.len() > 1 {
        shapes.push(Shape::Polyline {
            points: followed.iter().map(|p| top(*p)).collect(),
            width: 1.0,
            color: c_followed,
        });
    }
    if let Some(g) = session.last_report().grasp {
        shapes.push(Shape::Dot {
            at: top(g.choice.reference),
            r: 4.0,
            color: c_followed,
        });
        pts.push(top(g.choice.reference));
    }
    let (mut u0, mut u1, mut v0, mut v1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for (u, v) in &pts {
        u0 = u0.min(*u);
        u1 = u1.max(*u);
        v0 = v0.min(*v);
        v1 = v1.max(*v);
    }
    if u0 > u1 {
        (u0, u1, v0, v1) = (-0.2, 0.2, -0.1, 0.3);
    }
    let m = 0.01;
    let (u_range, v_range) = ((u0 - m, u1 + m), (v0 - m, v1 + m));
    let extent = (u_range.1 - u_range.0).max(v_range.1 - v_range.0);
    let title = format!(
        "grab plan: {} ({}), {} cells evaluated, {} expanded",
        sc.name,
        status,
        evaluated,
        session.last_report().plan.map(|p| p.expanded).unwrap_or(0)
    );
    Plot2d {
        title,
        u_range,
        v_range,
        scale: (700.0 / extent).clamp(500.0, 4000.0),
        shapes,
        legend: vec![
            ("evaluated, unusable".into(), c_unusable),
            ("evaluated, usable".into(), c_usable),
            ("expanded".into(), c_expanded),
            ("blocked (not realisable)".into(), c_blocked),
            ("A* waypoints (cell centres)".into(), c_planned),
            ("waypoints + lower arm".into(), c_dir),
            ("Bezier path".into(), c_path),
            ("followed reference point, grasp".into(), c_followed),
            ("obstacles (cylinder ends)".into(), c_obstacle),
        ],
        axes: ("−y (right)".into(), "x (forward)".into()),
    }
}
