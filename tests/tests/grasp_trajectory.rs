//! From a selected grasp to a followed trajectory through the re-planning session: select a
//! reachable grasp, plan from the hand to the grasp, realise the waypoints, spline them, follow with
//! IK at the motion rate — every waypoint and every sample within joint limits and speed limits,
//! with the open hand clear of the obstacles, the spline through its waypoints with continuous
//! velocity.

use glam::{Mat3, Vec3};
use grab_core::geometry::Pose;
use grab_core::grasp::{leg_obstacles, object_obstacle, wrist_yaw_toward, MUG_BODY, MUG_RULES};
use grab_core::joints::Arm;
use grab_core::kinematics::arm::{arm_limits, forward, inverse_reference, ReferenceIkRequest};
use grab_core::plan::astar::HandModel;
use grab_core::plan::collision::Cylinder;
use grab_core::plan::session::{GraspScene, MapPlanSession, ReplanError, SessionConfig};
use grab_core::reach::{ReachMap, ShoulderPosition};
use proptest::prelude::*;

static LEFT: &[u8] = include_bytes!("../../cli/assets/reach/left_20mm.reach");

/// The arm hanging at the side, as the simulated NAO starts.
const REST: [f32; 5] = [1.5, 0.15, -1.2, -0.5, 0.0];

fn obstacles(object: &Pose) -> Vec<Cylinder> {
    let mut o = leg_obstacles().to_vec();
    o.push(object_obstacle(object, Vec3::Z, MUG_BODY.0, MUG_BODY.1));
    o
}

/// Whether the open hand of the left arm at `q` (standing) touches an obstacle, straight from
/// forward kinematics.
fn touches(q: &[f32; 5], obstacles: &[Cylinder]) -> bool {
    let fk = forward(Arm::Left, q).unwrap();
    HandModel::nao_open().collides_at(&fk.hand, obstacles)
}

fn check_joints(q: &[f32; 5], prev: &[f32; 5]) {
    for (k, (lo, hi)) in arm_limits(Arm::Left).iter().enumerate() {
        assert!(
            q[k] >= *lo - 1e-4 && q[k] <= *hi + 1e-4,
            "joint {k} = {} outside limits",
            q[k]
        );
        let lim = Arm::Left.joints()[k].max_speed() * 0.5 * 0.012;
        assert!(
            (q[k] - prev[k]).abs() <= lim + 1e-5,
            "joint {k} too fast: {} > {lim}",
            (q[k] - prev[k]).abs()
        );
    }
}

/// Plan once and follow to the end, checking everything on the way. `None` when no reachable
/// grasp exists; `Some(Err)` when planning failed; otherwise the number of samples.
fn plan_and_follow(object: Pose) -> Option<Result<usize, ReplanError>> {
    let map = ReachMap::<13824>::parse(LEFT).unwrap();
    let obstacles = obstacles(&object);
    let mut session = Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default()));
    let scene = GraspScene {
        object_in_torso: object,
        rules: &MUG_RULES,
        shoulder: ShoulderPosition::Stand,
        joints: REST,
        obstacles: &obstacles,
    };
    let report = match session.replan(&map, &scene) {
        Ok(r) => r,
        Err(ReplanError::NoGrasp(_)) => return None,
        Err(e) => return Some(Err(e)),
    };
    let grasp = report.grasp.unwrap();
    let rule = &MUG_RULES[grasp.choice.rule];
    assert!((grasp.choice.palm - object.transform_point(rule.point)).length() < 1e-5);
    let wanted = object.transform_vector(rule.direction).normalize();
    assert!(grasp.choice.direction.dot(wanted) >= rule.max_angle.cos() - 1e-4);

    // Every waypoint: an IK solution within limits whose open hand touches nothing.
    let wps = session.waypoints().to_vec();
    assert_eq!(wps.len() as u32, report.waypoints);
    assert!((wps[0].reference - forward(Arm::Left, &REST).unwrap().reference).length() < 1e-6);
    assert_eq!(wps[wps.len() - 1].reference, grasp.choice.reference);
    for (i, w) in wps.iter().enumerate() {
        let sols =
            inverse_reference(Arm::Left, &ReferenceIkRequest::new(w.reference, w.dir)).unwrap();
        assert!(!sols.is_empty(), "waypoint {i} {w:?} has no IK solution");
        let clear = sols.iter().any(|s| {
            let mut q = s.joints;
            q[4] = wrist_yaw_toward(Arm::Left, &q, grasp.choice.hand_up, grasp.joints[4]);
            !touches(&q, &obstacles)
        });
        assert!(clear || i == 0, "waypoint {i} touches an obstacle");
    }
    // The spline passes through its waypoints with continuous velocity.
    let path = session.path().unwrap().clone();
    for (i, w) in wps.iter().enumerate() {
        let (e, _) = path.eval(path.knot(i));
        assert!(
            (e.reference - w.reference).length() < 1e-5,
            "misses waypoint {i}"
        );
    }
    for i in 1..wps.len() - 1 {
        let (a, b) = (&path.segments()[i - 1], &path.segments()[i]);
        let end = (a.reference[3] - a.reference[2]) * (3.0 / a.span);
        let start = (b.reference[1] - b.reference[0]) * (3.0 / b.span);
        assert!((end - start).length() <= 1e-4 * end.length().max(1.0));
    }

    // Follow: every sample within limits and speeds, the open hand clear.
    let mut prev = REST;
    let mut samples = 0;
    // A hand that starts against an obstacle (a mug placed at the resting fingers) may touch it
    // until it is first clear.
    let mut in_contact = touches(&REST, &obstacles);
    loop {
        let step = session.step().unwrap_or_else(|e| {
            panic!(
                "{e:?} after {samples} samples (u {} of {}); waypoints {wps:?}",
                session.progress(),
                path.total()
            )
        });
        check_joints(&step.joints, &prev);
        let touching = touches(&step.joints, &obstacles);
        assert!(!touching || in_contact, "sample {samples} touches");
        in_contact &= touching;
        prev = step.joints;
        samples += 1;
        assert!(samples < 5000);
        if step.done {
            break;
        }
    }
    let end = forward(Arm::Left, &prev).unwrap();
    assert!(
        (end.palm - grasp.choice.palm).length() < 0.002,
        "ends {} mm from the grasp",
        (end.palm - grasp.choice.palm).length() * 1e3
    );
    assert!(end.lower_arm_dir.dot(grasp.choice.direction) > 0.99);
    Some(Ok(samples))
}

#[test]
fn a_mug_in_front_is_grasped_along_a_collision_free_trajectory() {
    // Handle toward the robot's left front, in front of the left hand (the true hand, whose
    // wrist cannot roll it toward a cup farther out, takes it from 25° above).
    let object = Pose::new(Mat3::from_rotation_z(1.0), Vec3::new(0.12, 0.08, -0.06));
    let samples = plan_and_follow(object)
        .expect("graspable")
        .expect("a trajectory");
    assert!(samples > 10);
}

#[test]
fn most_reachable_grasps_get_a_trajectory() {
    let (mut graspable, mut planned) = (0, 0);
    for xi in 0..4 {
        for yi in 0..4 {
            for yaw_i in 0..4 {
                // Where the true hand's grasps are (x 0.10–0.16 m, turns 0.6–1.2 rad).
                let object = Pose::new(
                    Mat3::from_rotation_z(0.6 + 0.2 * yaw_i as f32),
                    Vec3::new(0.10 + 0.02 * xi as f32, 0.0 + 0.04 * yi as f32, -0.06),
                );
                match plan_and_follow(object) {
                    None => {}
                    Some(r) => {
                        graspable += 1;
                        planned += r.is_ok() as u32;
                    }
                }
            }
        }
    }
    assert!(graspable >= 8, "only {graspable} graspable poses");
    assert!(
        planned * 10 >= graspable * 9,
        "{planned} of {graspable} planned"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Wherever a reachable grasp exists and a trajectory is planned, it is valid (checked inside).
    #[test]
    fn planned_trajectories_are_valid(x in 0.10f32..0.24, y in -0.04f32..0.20, z in -0.12f32..0.0, yaw in 0.6f32..3.2) {
        let object = Pose::new(Mat3::from_rotation_z(yaw), Vec3::new(x, y, z));
        let _ = plan_and_follow(object);
    }
}

/// The object drifts while the hand moves: re-planned every frame (30 Hz, every third 12 ms step)
/// from where the hand is, the trajectory follows it and ends at the grasp of where it stopped —
/// across every re-plan within the joint limits and speeds, the open hand clear of the object
/// where it was at that moment.
#[test]
fn replanning_every_frame_follows_a_moving_object() {
    // With the true hand (palm off the lower-arm axis, WristYaw limited to ±104°, the roll
    // required within MAX_HAND_ROLL) the earlier scene, (0.17, 0.06, −0.07) at 1.45 rad, has no
    // grasp; this one keeps a grasp in every frame.
    follow_moving(Vec3::new(0.12, 0.08, -0.06), 0.8);
}

/// The body of the test above for a start position and turn of the mug.
fn follow_moving(start: Vec3, yaw0: f32) {
    let map = ReachMap::<13824>::parse(LEFT).unwrap();
    let mut session = Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default()));
    let pose_at = |frame: usize| {
        // 0.6 mm and 0.004 rad per frame for 40 frames (24 mm, 9°), then still.
        let f = frame.min(40) as f32;
        Pose::new(
            Mat3::from_rotation_z(yaw0 + 0.004 * f),
            start + Vec3::new(0.0, 0.0006, 0.0) * f,
        )
    };
    let mut joints = REST;
    let mut prev = REST;
    let mut grasps = Vec::new();
    let mut frames = 0;
    let mut steps = 0;
    let done = loop {
        let object = pose_at(frames);
        let obstacles = obstacles(&object);
        let scene = GraspScene {
            object_in_torso: object,
            rules: &MUG_RULES,
            shoulder: ShoulderPosition::Stand,
            joints,
            obstacles: &obstacles,
        };
        let report = session
            .replan(&map, &scene)
            .unwrap_or_else(|e| panic!("frame {frames}: {e:?} {:?}", session.last_report()));
        grasps.push(report.grasp.unwrap().choice.palm);
        frames += 1;
        let mut finished = false;
        for _ in 0..3 {
            let step = session
                .step()
                .unwrap_or_else(|e| panic!("frame {frames}: {e:?}"));
            check_joints(&step.joints, &prev);
            assert!(!touches(&step.joints, &obstacles), "frame {frames} touches");
            prev = step.joints;
            joints = step.joints;
            steps += 1;
            if step.done {
                finished = true;
                break;
            }
        }
        if finished && frames > 40 {
            break true;
        }
        if frames > 600 {
            break false;
        }
    };
    assert!(done, "not at the grasp after {frames} frames");
    // The grasp moved with the object, and the hand is at the last one.
    let last = *grasps.last().unwrap();
    assert!(
        (last - grasps[0]).length() > 0.015,
        "the grasp did not follow"
    );
    let final_object = pose_at(frames);
    let rule_point_moves = MUG_RULES
        .iter()
        .any(|r| (final_object.transform_point(r.point) - last).length() < 1e-5);
    assert!(rule_point_moves);
    let end = forward(Arm::Left, &joints).unwrap();
    assert!(
        (end.palm - last).length() < 0.002,
        "ends {} mm from the grasp",
        (end.palm - last).length() * 1e3
    );
    assert!(steps > 30);
}

/// Found by `planned_trajectories_are_valid` (random seed): the path left the workspace for about
/// 7 mm just before the pre-grasp pose (u 1.292–1.337 of 1.64), between the two samples per segment
/// the re-plan used to check, so the follower met a sample without an IK solution.
#[test]
fn regression_follower_unreachable_at_yaw_3_15() {
    let object = Pose::new(
        Mat3::from_rotation_z(3.153_411_6),
        Vec3::new(0.196_397, 0.022_911_882, -0.036_723_18),
    );
    // The re-plan now sees the gap: it either arrives another way or reports no path (here, after
    // its attempts, no path), never a trajectory the follower cannot follow.
    match planned_if_graspable(object) {
        None => {}
        Some(Ok(samples)) => assert!(samples > 10),
        Some(Err(e)) => assert!(matches!(e, ReplanError::NoPath { .. }), "{e:?}"),
    }
}

/// Found by `planned_trajectories_are_valid` (random seed, after the case above was fixed): the
/// follower stalled at u 0.954 of 1.015, on the approach. From u 0.55 it rode an approximate IK
/// solution with ShoulderRoll at its limit (always the nearest to its joints), also once the exact
/// solution was back within the limits; then ElbowYaw reached its limit too, the direction error
/// grew to 0.095 rad, and where that solution ended the exact one was 0.2 rad away, more than a
/// step may move. The follower now returns to the best-direction solution whenever it is about as
/// near as the nearest.
#[test]
fn regression_follower_stalls_where_its_ik_branch_ends() {
    let object = Pose::new(
        Mat3::from_rotation_z(1.674_327_3),
        Vec3::new(0.165_903_9, 0.031_796_172, -0.097_579_695),
    );
    if let Some(samples) = planned_if_graspable(object) {
        assert!(samples.is_ok_and(|n| n > 10), "{samples:?}");
    }
}

/// The regression scenes below were found with the earlier hand, whose palm ignored WristYaw.
/// With the true hand some of them have no reachable grasp any more (the rule's hand roll leaves
/// the wrist's ±104°); there the scene is planned for, and nothing is followed. The random
/// scenes of `planned_trajectories_are_valid` and the 3000-scene follow count of
/// `cli/examples/plan_rows.rs follow` keep guarding the follower.
fn planned_if_graspable(object: Pose) -> Option<Result<usize, ReplanError>> {
    let r = plan_and_follow(object);
    if r.is_none() {
        eprintln!("no reachable grasp with the true hand: {object:?}");
    }
    r
}

/// The mug at `pos` turned by `yaw` about z is planned for and followed to the grasp (if it has
/// a reachable grasp: see [`planned_if_graspable`]).
fn followed(yaw: f32, pos: [f32; 3]) {
    let object = Pose::new(Mat3::from_rotation_z(yaw), Vec3::from_array(pos));
    if let Some(samples) = planned_if_graspable(object) {
        assert!(samples.is_ok_and(|n| n > 10), "{samples:?}");
    }
}

/// As [`followed`], or the re-plan proves there is no path: never a trajectory that fails.
fn followed_or_proven_without_path(yaw: f32, pos: [f32; 3]) {
    let object = Pose::new(Mat3::from_rotation_z(yaw), Vec3::from_array(pos));
    match planned_if_graspable(object) {
        None => {}
        Some(Ok(samples)) => assert!(samples > 10),
        Some(Err(e)) => assert!(matches!(e, ReplanError::NoPath { .. }), "{e:?}"),
    }
}

/// Found by `planned_trajectories_are_valid` (random seed, 1 of 1500 cases): the session stopped
/// the follower with `Collision { u: 1.49 }` (of 1.75), 15 % into the first approach segment
/// (pre-grasp → mid). That segment leaves the pre-grasp pose along Catmull-Rom's tangent, which
/// the path's last waypoint sets, but only its ends had been checked (at selection); and where
/// its samples were checked, the check accepted the arm's other IK solution, which is clear,
/// while the follower rides the one nearest its joints, which is not. The re-plan now checks
/// the approach segment too, each sample by the follower's own solution.
#[test]
fn regression_approach_bent_by_the_path_before_it() {
    // Here no other path passes (after its attempts, no path): never a trajectory into the mug.
    followed_or_proven_without_path(1.135_664, [0.181_275_96, -0.019_683_003, -0.011_799_443]);
}

/// Found by counting failures over 3000 random scenes: a mug placed against the resting
/// fingers. The session refused the very first sample (`Collision { u: 0.018 }`), as the hand
/// still touched the mug; it now lets a hand that starts in contact move out.
#[test]
fn a_hand_starting_against_the_mug_moves_out() {
    let object = Pose::new(
        Mat3::from_rotation_z(1.261_877_5),
        Vec3::new(0.116_106_525, 0.088_729_33, -0.100_227_88),
    );
    assert!(touches(&REST, &obstacles(&object)));
    if let Some(samples) = planned_if_graspable(object) {
        assert!(samples.is_ok_and(|n| n > 10), "{samples:?}");
    }
}

/// Found by counting failures over 3000 random scenes: the follower stalled at u 0.917 of 1.23
/// with ShoulderPitch at its limit, where the IK branch it rode ends; the only solutions left
/// were 0.7 rad away (ShoulderRoll, ElbowYaw). The re-plan's samples now each take the solution
/// nearest the sample before and must stay within half the jump limit of it, so the branch's end
/// shows; here no path avoids it.
#[test]
fn regression_follower_stalls_where_its_branch_ends_at_a_limit() {
    followed_or_proven_without_path(2.448_651_3, [0.120_796_5, 0.162_014_6, -0.108_517_51]);
}

/// Found by counting failures over 3000 random scenes: with ShoulderPitch at its limit the arm is
/// solved only approximately, and that solution jumps by 0.09 rad (ShoulderRoll, ElbowYaw)
/// between two samples 0.1 mm apart, so no step was small enough and the follower stalled at
/// u 0.499 of 1.017. It now moves the joints across such a small jump at their speed limits
/// while the path waits.
#[test]
fn regression_follower_stalls_at_a_small_jump_of_its_solution() {
    followed(2.033, [0.1326, 0.1240, -0.1035]);
}

/// Found by counting failures over another 3000 random scenes: with ShoulderRoll at its limit
/// the follower's solution ended 0.47 rad from the other one (u 1.419 of 1.683), a switch the
/// re-plan's check, 3 mm a sample, let pass within its jump limit. The check now halves its
/// step wherever the solution jumps by more than the follower catches up with, and so finds
/// where the branch ends.
#[test]
fn regression_check_misses_a_branch_end_between_samples() {
    followed_or_proven_without_path(1.632_980_8, [0.162_316_92, 0.139_359_89, -0.019_206_032]);
}

/// Found by counting failures over 3000 random scenes: between two waypoints just outside the
/// arm's inner reach (ElbowRoll bent to its limit) the spline dipped 1.5 mm inside it, where no
/// IK solution exists, and pulling the palm toward the shoulder only goes deeper; the follower
/// stopped `Unreachable` at u 1.035 of 1.311. Samples there are now also pushed away from the
/// shoulder.
#[test]
fn regression_spline_dips_inside_the_inner_reach() {
    followed(0.722_104_67, [0.101_863_92, 0.055_993_468, -0.050_504_44]);
}

/// The follow count: 3000 random scenes (the ranges of `planned_trajectories_are_valid`, SplitMix64
/// seed 0x5eed_2026), each planned for and followed; prints how many had a reachable grasp, how
/// many were followed to the grasp, how many the re-plan proved without a path, and how many
/// failed (fails if any did). Run with `cargo test --release -p grab-tests --test
/// grasp_trajectory follow_count -- --ignored --nocapture`.
#[test]
#[ignore = "a measurement (about 20 s in release): the figure the planner's issues report"]
fn follow_count() {
    let mut state: u64 = 0x5eed_2026;
    let mut next = || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    };
    let (mut reachable, mut ok, mut no_path, mut failed) = (0, 0, 0, Vec::new());
    for _ in 0..3000 {
        let (x, y, z, yaw) = (
            0.10 + 0.14 * next(),
            -0.04 + 0.24 * next(),
            -0.12 + 0.12 * next(),
            0.6 + 2.6 * next(),
        );
        let object = Pose::new(Mat3::from_rotation_z(yaw), Vec3::new(x, y, z));
        match plan_and_follow(object) {
            None => {}
            Some(Ok(_)) => {
                reachable += 1;
                ok += 1
            }
            Some(Err(ReplanError::NoPath { .. })) => {
                reachable += 1;
                no_path += 1
            }
            Some(Err(e)) => {
                reachable += 1;
                failed.push((object, e))
            }
        }
    }
    eprintln!(
        "3000 scenes: {reachable} reachable, {ok} followed, {no_path} without a path, {} failed",
        failed.len()
    );
    assert!(failed.is_empty(), "{failed:?}");
}
