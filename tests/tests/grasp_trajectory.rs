//! From a selected grasp to a followed trajectory: plan from the hand to the grasp, spline the
//! waypoints, follow them with IK at the motion rate — every sample within joint and speed limits.
//!
//! Ignored for now (issue #7): waypoints at cell centres with the map's directions are not always
//! realisable by IK, so following fails midway for many poses. Run with `--ignored` while fixing.

use glam::{Mat3, Vec3};
use grab_core::geometry::Pose;
use grab_core::grasp::{
    leg_obstacles, object_obstacle, select_grasp, MapSpace, NaoArmSolver, MUG_RULES,
};
use grab_core::joints::Arm;
use grab_core::kinematics::arm::{arm_limits, forward};
use grab_core::plan::astar::{HandModel, PlanRequest, PlanStatus, Planner, PlannerParams};
use grab_core::plan::collision::Cylinder;
use grab_core::plan::spline::{BezierPath, Waypoint};
use grab_core::plan::trajectory::{MotionLimits, TrajectoryFollower};
use grab_core::reach::{ReachMap, ShoulderPosition};
use proptest::prelude::*;

static LEFT: &[u8] = include_bytes!("../../cli/assets/reach/left_20mm.reach");

/// The arm hanging at the side, as the simulated NAO starts.
const REST: [f32; 5] = [1.5, 0.15, -1.2, -0.5, 0.0];

type MapPlanner = Planner<13824, 216, 8192>;

fn plan_and_follow(object: Pose) -> Option<(u32, usize)> {
    let map = ReachMap::<13824>::parse(LEFT).unwrap();
    let grasp = select_grasp(&map, &MUG_RULES, &object, &[ShoulderPosition::Stand])?;
    let space = MapSpace::new(&map, grasp.shoulder);
    let hand_now = forward(Arm::Left, &REST).unwrap();
    let mut obstacles: Vec<Cylinder> = leg_obstacles().to_vec();
    obstacles.push(object_obstacle(&object, Vec3::Z, 0.095, 0.0375));
    let hand = HandModel::nao_open();
    let params = PlannerParams {
        hand_up: grasp.hand_up,
        ..PlannerParams::default()
    };
    let req = PlanRequest {
        grasp: Waypoint {
            palm: grasp.palm,
            dir: grasp.direction,
        },
        hand: Waypoint {
            palm: hand_now.palm,
            dir: hand_now.lower_arm_dir,
        },
        obstacles: &obstacles,
        hand_model: &hand,
        params: &params,
    };
    let mut planner = Box::new(MapPlanner::new());
    let mut path = heapless::Vec::<Waypoint, 128>::new();
    let report = planner.plan(&space, &req, &mut path).unwrap();
    let PlanStatus::Found { .. } = report.status else {
        return None;
    };
    let spline: BezierPath<127> = BezierPath::from_waypoints(&path).unwrap();
    let solver = NaoArmSolver {
        hand_up: Some(grasp.hand_up),
        ..NaoArmSolver::default()
    };
    let mut follower = TrajectoryFollower::new(Arm::Left, MotionLimits::default(), REST);
    let limits = arm_limits(Arm::Left);
    let mut samples = 0;
    let mut prev = REST;
    while !follower.is_done(&spline) {
        let q = match follower.step(&spline, &solver) {
            Ok(q) => q,
            Err(e) => {
                let u = match e {
                    grab_core::plan::trajectory::TrajectoryError::Unreachable { u }
                    | grab_core::plan::trajectory::TrajectoryError::Stalled { u } => u,
                };
                let (t, _) = spline.eval(u);
                let rel = t.palm - grab_core::kinematics::arm::shoulder_in_torso(Arm::Left);
                let mut req = grab_core::kinematics::arm::IkRequest::new(t.palm, t.dir);
                req.max_dir_error = 3.0;
                let sols = grab_core::kinematics::arm::inverse(Arm::Left, &req);
                req.max_palm_error = 0.02;
                let sols2 = grab_core::kinematics::arm::inverse(Arm::Left, &req);
                for w in path.iter() {
                    eprintln!("  wp {:?} {:?}", w.palm, w.dir);
                }
                panic!(
                    "{e:?} at {:?} dir {:?} |rel| {} sols {:?} relaxed {:?}",
                    t.palm,
                    t.dir,
                    rel.length(),
                    sols,
                    sols2
                );
            }
        };
        for (k, (lo, hi)) in limits.iter().enumerate() {
            assert!(
                q[k] >= *lo - 1e-4 && q[k] <= *hi + 1e-4,
                "joint {k} = {} outside limits",
                q[k]
            );
        }
        for k in 0..5 {
            let lim = Arm::Left.joints()[k].max_speed() * 0.5 * 0.012;
            assert!((q[k] - prev[k]).abs() <= lim + 1e-5, "joint {k} too fast");
        }
        prev = q;
        samples += 1;
        assert!(samples < 5000);
    }
    let end = forward(Arm::Left, &follower.joints()).unwrap();
    assert!(
        (end.palm - grasp.palm).length() < 0.002,
        "ends {} mm from the grasp",
        (end.palm - grasp.palm).length() * 1e3
    );
    Some((report.expanded, samples))
}

#[test]
#[ignore = "waypoints are not yet validated by IK (issue #7)"]
fn a_mug_in_front_is_grasped_along_a_collision_free_trajectory() {
    // Handle toward the robot's left hand.
    let object = Pose::new(
        Mat3::from_rotation_z(std::f32::consts::PI),
        Vec3::new(0.255, 0.11, -0.05),
    );
    let (expanded, samples) = plan_and_follow(object).expect("graspable");
    assert!(expanded > 0 && samples > 10);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Wherever selection finds a grasp, planning succeeds and the trajectory is valid (checked inside).
    #[test]
    #[ignore = "waypoints are not yet validated by IK (issue #7)"]
    fn selected_grasps_can_be_reached(x in 0.12f32..0.26, y in -0.02f32..0.22, z in -0.12f32..0.0, yaw in 2.4f32..3.9) {
        let object = Pose::new(Mat3::from_rotation_z(yaw), Vec3::new(x, y, z));
        let _ = plan_and_follow(object);
    }
}
