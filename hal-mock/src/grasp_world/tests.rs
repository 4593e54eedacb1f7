use super::*;
use crate::sim::{SimConfig, SimNao};
use crate::urdf_body::UrdfBody;
use grab_core::joints::Joint;
use grab_core::kinematics::arm::{forward, inverse, IkRequest};
use grab_core::plan::astar::HandModel;

const DT: f32 = 0.012;

/// Drives a [`CupWorld`]'s physics directly with a body posed by the test.
struct Rig {
    world: CupWorld,
    physics: CupWorld,
    body: Body,
    time: Instant,
}

impl Rig {
    fn new(config: CupWorldConfig) -> Self {
        let world = CupWorld::new(config);
        Rig {
            physics: world.clone(),
            world,
            body: Body::new(),
            time: Instant::ZERO,
        }
    }

    fn step(&mut self) {
        self.time = self.time.add_micros(12_000);
        self.physics.step(&self.body, self.time, DT);
    }

    fn set_arm(&mut self, arm: Arm, q: [f32; 5]) {
        for (j, v) in arm.joints().iter().zip(q) {
            self.body.position[j.index()] = v;
        }
    }

    fn arm(&self, arm: Arm) -> [f32; 5] {
        arm.joints().map(|j| self.body.position[j.index()])
    }

    /// Move the arm to `q` in joint space over `steps` body steps.
    fn move_arm(&mut self, arm: Arm, q: [f32; 5], steps: usize) {
        let from = self.arm(arm);
        for s in 1..=steps {
            let f = s as f32 / steps as f32;
            let mut p = [0.0; 5];
            for i in 0..5 {
                p[i] = from[i] + (q[i] - from[i]) * f;
            }
            self.set_arm(arm, p);
            self.step();
        }
    }

    /// Move the hand to `opening` at the hand's speed (0.7 s from closed to open).
    fn set_hand(&mut self, arm: Arm, opening: f32) {
        let j = arm.hand().index();
        while (self.body.position[j] - opening).abs() > 1e-6 {
            let max = DT / 0.7;
            let d = (opening - self.body.position[j]).clamp(-max, max);
            self.body.position[j] += d;
            self.step();
        }
    }
}

/// Joints that put `arm`'s palm at `palm` with the lower arm along `dir` and the wrist's z axis
/// toward `up` (torso frame): the solver's first solution, or the one nearest to `near` in joint
/// space (as a controller moving on from `near` would take).
fn ik(arm: Arm, palm: Vec3, dir: Vec3, up: Vec3, near: Option<&[f32; 5]>) -> Option<[f32; 5]> {
    let req = IkRequest {
        hand_up: Some(up),
        max_dir_error: 0.45,
        ..IkRequest::new(palm, dir)
    };
    // Only hands turned about as wanted (IK leaves the roll free when it cannot reach it).
    let rolled_right = |q: &[f32; 5]| {
        let fk = forward(arm, q).unwrap();
        let d = fk.lower_arm_dir;
        let square = (up - d * up.dot(d)).normalize();
        fk.hand.rotation.z_axis.dot(square) >= grab_core::grasp::MAX_HAND_ROLL.cos()
    };
    let sols = inverse(arm, &req).ok()?;
    let mut sols = sols.iter().map(|s| s.joints).filter(rolled_right);
    let Some(near) = near else {
        return sols.next();
    };
    let dist = |q: &[f32; 5]| q.iter().zip(near).map(|(a, b)| (a - b).abs()).sum::<f32>();
    sols.min_by(|a, b| dist(a).total_cmp(&dist(b)))
}

/// Inverse kinematics for a palm and direction, the roll free: the solution nearest `near`.
fn ik_any_roll(arm: Arm, palm: Vec3, dir: Vec3, near: &[f32; 5]) -> Option<[f32; 5]> {
    let req = IkRequest {
        max_dir_error: 0.45,
        ..IkRequest::new(palm, dir)
    };
    let dist = |q: &[f32; 5]| q.iter().zip(near).map(|(a, b)| (a - b).abs()).sum::<f32>();
    inverse(arm, &req)
        .ok()?
        .iter()
        .map(|s| s.joints)
        .min_by(|a, b| dist(a).total_cmp(&dist(b)))
}

/// The deepest any phalanx of the left hand reaches into an obstacle of `world` (as the world's
/// URDF body sees it; negative: clear by that much) on the straight joint-space path from
/// `from` to `to`, the hand going from opening `h0` to `h1`.
fn path_depth(world: &CupWorld, from: &[f32; 5], to: &[f32; 5], h0: f32, h1: f32) -> f32 {
    let body = UrdfBody::nao();
    let radius = HandModel::nao_open().finger_radius;
    let mut worst = f32::MIN;
    for s in 0..=100 {
        let f = s as f32 / 100.0;
        let q: [f32; 5] = core::array::from_fn(|i| from[i] + (to[i] - from[i]) * f);
        let arm = body.arm(Arm::Left, &q, h0 + (h1 - h0) * f);
        for (_, cyl, _) in world.obstacles() {
            for &(a, b) in &arm.phalanges {
                if let Some(d) = capsule_depth(&cyl, a, b, radius) {
                    worst = worst.max(d);
                }
            }
        }
    }
    worst
}

/// A grasp of the default cup by the left arm: (rule, grasp joints, approach joints 3–6 cm back
/// along the forearm and up to 2 cm out from the cup's axis). The rig's moves touch nothing on
/// the way: from the rest posture to the approach (hand closed), opening the hand there, and on
/// to the grasp (hand open).
fn left_grasp(world: &CupWorld) -> (usize, [f32; 5], [f32; 5]) {
    let cup = world.cup_in_torso();
    let rest = Arm::Left
        .joints()
        .map(|j| crate::world::initial_posture()[j.index()]);
    let axis = cup.transform_point(Vec3::new(0.0, 0.0, 0.05));
    for (i, rule) in world.config().rules.iter().enumerate() {
        let point = cup.transform_point(rule.point);
        let dir = cup.transform_vector(rule.direction);
        let up = cup.transform_vector(rule.hand_up);
        let Some(q) = ik(Arm::Left, point, dir, up, None) else {
            continue;
        };
        let fk = forward(Arm::Left, &q).unwrap();
        let away = (fk.palm - axis).with_z(0.0).normalize();
        for back in [0.06, 0.05, 0.04, 0.03] {
            for side in [0.0, 0.005, 0.01, 0.02] {
                let palm = fk.palm - fk.lower_arm_dir * back + away * side;
                let Some(a) = ik(Arm::Left, palm, fk.lower_arm_dir, up, Some(&q)) else {
                    continue;
                };
                if path_depth(world, &rest, &a, 0.0, 0.0) < 0.0
                    && path_depth(world, &a, &a, 0.0, 1.0) < 0.0
                    && path_depth(world, &a, &q, 1.0, 1.0) < 0.0
                {
                    return (i, q, a);
                }
            }
        }
    }
    panic!("the default cup has no left-arm grasp");
}

#[test]
fn a_palm_at_the_rule_point_with_a_closing_hand_grasps_and_lifts() {
    let mut rig = Rig::new(CupWorldConfig::default());
    let (rule, grasp, approach) = left_grasp(&rig.world);
    rig.set_arm(Arm::Left, approach);
    rig.set_hand(Arm::Left, 1.0);
    rig.move_arm(Arm::Left, grasp, 40);
    assert_eq!(rig.world.state(), CupState::Resting);
    rig.set_hand(Arm::Left, 0.0);
    let o = rig.world.outcome();
    assert!(
        matches!(o.state, CupState::Held { arm: Arm::Left, .. }),
        "{o:?}"
    );
    let e = o.last_close_errors.unwrap();
    assert!(e.accepted && e.rule == rule && e.palm_error < 1e-3, "{e:?}");
    assert!(o.grasped_at.is_some() && o.lifted_at.is_none());
    // Lift 5 cm.
    let fk = forward(Arm::Left, &grasp).unwrap();
    let up = rig
        .world
        .cup_in_torso()
        .transform_vector(rig.world.config().rules[rule].hand_up);
    let lift = ik(
        Arm::Left,
        fk.palm + Vec3::Z * 0.05,
        fk.lower_arm_dir,
        up,
        Some(&grasp),
    )
    .unwrap();
    rig.move_arm(Arm::Left, lift, 40);
    let o = rig.world.outcome();
    assert!(
        matches!(o.state, CupState::Lifted { arm: Arm::Left, .. }),
        "{o:?}"
    );
    assert!(o.lifted_at.unwrap() > o.grasped_at.unwrap());
    assert_eq!(o.collisions, 0, "{:?}", rig.world.collision_log());
    assert!(rig.world.success());
    // The handle point, held at the palm, rose with the palm.
    let point = rig.world.config().rules[rule].point;
    let risen = rig.world.cup_in_torso().transform_point(point).z
        - rig.world.rest_in_torso().transform_point(point).z;
    assert!((risen - 0.05).abs() < 0.002, "{risen}");
}

#[test]
fn a_palm_three_centimetres_off_misses() {
    let mut rig = Rig::new(CupWorldConfig::default());
    let (rule, grasp, approach) = left_grasp(&rig.world);
    let fk = forward(Arm::Left, &grasp).unwrap();
    let up = rig
        .world
        .cup_in_torso()
        .transform_vector(rig.world.config().rules[rule].hand_up);
    // 3 cm short along the forearm: the fingers stop before the handle.
    let short = ik(
        Arm::Left,
        fk.palm - fk.lower_arm_dir * 0.03,
        fk.lower_arm_dir,
        up,
        Some(&grasp),
    )
    .unwrap();
    rig.set_arm(Arm::Left, approach);
    rig.set_hand(Arm::Left, 1.0);
    rig.move_arm(Arm::Left, short, 30);
    rig.set_hand(Arm::Left, 0.0);
    let o = rig.world.outcome();
    assert_eq!(o.state, CupState::Resting);
    assert_eq!(o.missed_closes, 1);
    let e = o.last_close_errors.unwrap();
    assert!(!e.accepted && (e.palm_error - 0.03).abs() < 0.002, "{e:?}");
    // Closing again without opening first is not a new close.
    rig.set_hand(Arm::Left, 0.2);
    rig.set_hand(Arm::Left, 0.0);
    assert_eq!(rig.world.outcome().missed_closes, 1);
    assert!(!rig.world.success());
}

#[test]
fn fingers_driven_through_the_cup_collide_once_and_knock_it_over() {
    let mut rig = Rig::new(CupWorldConfig::default());
    let (rule, grasp, approach) = left_grasp(&rig.world);
    let fk = forward(Arm::Left, &grasp).unwrap();
    let cup = rig.world.cup_in_torso();
    let up = cup.transform_vector(rig.world.config().rules[rule].hand_up);
    // The palm pushed 4 cm sideways toward the cup's axis: the fingers go into its body.
    let axis = cup.transform_point(Vec3::new(0.0, 0.0, 0.05));
    let toward = (axis - fk.palm).with_z(0.0).normalize();
    let into = ik(
        Arm::Left,
        fk.palm + toward * 0.04,
        fk.lower_arm_dir,
        up,
        Some(&grasp),
    )
    .unwrap();
    rig.set_arm(Arm::Left, approach);
    rig.set_hand(Arm::Left, 1.0);
    rig.move_arm(Arm::Left, into, 40);
    let o = rig.world.outcome();
    assert_eq!(o.state, CupState::Knocked, "{o:?}");
    assert_eq!(o.collisions, 1, "{:?}", rig.world.collision_log());
    let (t, c) = o.first_collision.unwrap();
    assert_eq!((c.arm, c.obstacle), (Arm::Left, Obstacle::Cup));
    assert!(t <= o.knocked_at.unwrap());
    // It lies on the floor beside the pedestal and cannot be taken any more.
    let lying = rig.world.cup_in_torso();
    assert!((lying.translation.z - (FLOOR_Z + MUG_BODY.1)).abs() < 1e-4);
    assert!(lying.transform_vector(Vec3::Z).z.abs() < 1e-4);
    rig.move_arm(Arm::Left, grasp, 20);
    rig.set_hand(Arm::Left, 0.0);
    assert_eq!(rig.world.state(), CupState::Knocked);
    assert!(!rig.world.success());
}

#[test]
fn a_touch_that_is_not_deep_counts_but_leaves_the_cup() {
    let mut rig = Rig::new(CupWorldConfig::default());
    let (rule, grasp, approach) = left_grasp(&rig.world);
    let fk = forward(Arm::Left, &grasp).unwrap();
    let cup = rig.world.cup_in_torso();
    let up = cup.transform_vector(rig.world.config().rules[rule].hand_up);
    let axis = cup.transform_point(Vec3::new(0.0, 0.0, 0.05));
    let toward = (axis - fk.palm).with_z(0.0).normalize();
    // Step toward the axis in 1 mm steps until a finger touches, then stop there.
    rig.set_arm(Arm::Left, approach);
    rig.move_arm(Arm::Left, grasp, 20);
    let mut pushed = 0.0;
    while rig.world.outcome().collisions == 0 {
        pushed += 0.001;
        assert!(pushed < 0.05, "never touched");
        let q = ik(
            Arm::Left,
            fk.palm + toward * pushed,
            fk.lower_arm_dir,
            up,
            Some(&grasp),
        )
        .unwrap();
        rig.move_arm(Arm::Left, q, 1);
    }
    rig.step();
    let o = rig.world.outcome();
    assert_eq!(o.state, CupState::Resting);
    assert_eq!(o.collisions, 1);
    assert!(o.first_collision.unwrap().1.depth < 0.003);
}

#[test]
fn legs_count_once_per_contact() {
    let mut rig = Rig::new(CupWorldConfig::default());
    rig.step();
    assert_eq!(
        rig.world.outcome().collisions,
        0,
        "the standing posture is clear"
    );
    let rest = rig.arm(Arm::Left);
    // Arm straight down and turned in: the hand goes into the left thigh.
    let inward = [1.5, -0.3, 0.0, -0.035, 0.0];
    rig.move_arm(Arm::Left, inward, 30);
    rig.move_arm(Arm::Left, inward, 10);
    let o = rig.world.outcome();
    assert_eq!(o.collisions, 1, "{:?}", rig.world.collision_log());
    assert_eq!(o.first_collision.unwrap().1.obstacle, Obstacle::LeftLeg);
    rig.move_arm(Arm::Left, rest, 30);
    rig.move_arm(Arm::Left, inward, 30);
    assert_eq!(rig.world.outcome().collisions, 2);
    // The right arm mirrored hits the right leg.
    rig.move_arm(Arm::Right, [1.5, 0.3, 0.0, 0.035, 0.0], 30);
    let log = rig.world.collision_log();
    assert_eq!(log.len(), 3);
    assert_eq!(
        (log[2].1.arm, log[2].1.obstacle),
        (Arm::Right, Obstacle::RightLeg)
    );
    assert_eq!(rig.world.state(), CupState::Resting);
}

#[test]
fn a_fast_sweep_through_the_cup_in_one_step_is_still_seen() {
    let mut rig = Rig::new(CupWorldConfig::default());
    let (_, grasp, _) = left_grasp(&rig.world);
    let fk = forward(Arm::Left, &grasp).unwrap();
    let cup = rig.world.cup_in_torso();
    let axis = cup.transform_point(Vec3::new(0.0, 0.0, 0.05));
    let toward = (axis - fk.palm).with_z(0.0).normalize();
    // A joint-space move that starts and ends clear of the cup but passes deep through it.
    // The roll does not matter for a sweep.
    let a = ik_any_roll(Arm::Left, fk.palm - toward * 0.03, fk.lower_arm_dir, &grasp).unwrap();
    let mid = ik_any_roll(Arm::Left, fk.palm + toward * 0.06, fk.lower_arm_dir, &grasp).unwrap();
    let mut b = [0.0; 5];
    for i in 0..5 {
        b[i] = 2.0 * mid[i] - a[i];
    }
    // The phalanges as the world sees them: the URDF body at the hand's opening.
    let urdf = UrdfBody::nao();
    let radius = HandModel::nao_open().finger_radius;
    let opening = rig.body.position[Arm::Left.hand().index()];
    let (_, body, _) = rig.world.obstacles()[0];
    let depth = |q: &[f32; 5]| {
        urdf.arm(Arm::Left, q, opening)
            .phalanges
            .iter()
            .map(|&(p, q)| capsule_depth(&body, p, q, radius).unwrap_or(f32::MIN))
            .fold(f32::MIN, f32::max)
    };
    assert!(
        depth(&a) < 0.0 && depth(&b) < 0.0,
        "{} {}",
        depth(&a),
        depth(&b)
    );
    assert!(depth(&mid) > KNOCK_DEPTH);
    rig.set_arm(Arm::Left, a);
    rig.step();
    assert_eq!(rig.world.outcome().collisions, 0);
    // All of it in one body step.
    rig.set_arm(Arm::Left, b);
    rig.step();
    assert_eq!(rig.world.outcome().collisions, 1);
    assert_eq!(rig.world.state(), CupState::Knocked);
}

#[test]
fn a_held_cup_moves_with_the_hand_and_falls_when_it_opens() {
    let mut rig = Rig::new(CupWorldConfig::default());
    let (_, grasp, approach) = left_grasp(&rig.world);
    rig.set_arm(Arm::Left, approach);
    rig.set_hand(Arm::Left, 1.0);
    rig.move_arm(Arm::Left, grasp, 30);
    rig.set_hand(Arm::Left, 0.0);
    let Some((arm, hand_from_cup)) = rig.world.state().holder() else {
        panic!("not held: {:?}", rig.world.outcome());
    };
    assert_eq!(arm, Arm::Left);
    // Swing the arm: shoulder pitch up and the wrist turned.
    let mut q = grasp;
    q[0] -= 0.3;
    q[4] = (q[4] + 0.5).min(1.8);
    rig.move_arm(Arm::Left, q, 20);
    let hand = UrdfBody::nao().arm(Arm::Left, &q, 0.0).hand;
    let expected = hand.compose(&hand_from_cup);
    let cup = rig.world.cup_in_torso();
    assert!((cup.translation - expected.translation).length() < 1e-5);
    assert!((cup.rotation - expected.rotation).abs_diff_eq(Mat3::ZERO, 1e-5));
    assert!((cup.translation - rig.world.rest_in_torso().translation).length() > 0.03);
    // The other hand closing changes nothing.
    rig.set_hand(Arm::Right, 1.0);
    rig.set_hand(Arm::Right, 0.0);
    assert!(rig.world.state().holder().is_some());
    // Opening the holding hand lets go.
    rig.set_hand(Arm::Left, 0.5);
    let o = rig.world.outcome();
    assert_eq!(o.state, CupState::Dropped);
    assert!((rig.world.cup_in_torso().translation.z - FLOOR_Z).abs() < 1e-6);
    assert!(!rig.world.success());
}

#[test]
fn moving_a_resting_cup_moves_its_pedestal() {
    let rig = Rig::new(CupWorldConfig::default());
    let moved = Pose::new(Mat3::IDENTITY, Vec3::new(0.15, -0.05, -0.02));
    rig.world.set_cup_in_torso(moved);
    assert_eq!(rig.world.cup_in_torso(), moved);
    let obstacles = rig.world.obstacles();
    let (o, pedestal, active) = obstacles[1];
    assert_eq!(o, Obstacle::Pedestal);
    assert!(active);
    assert!((pedestal.base - Vec3::new(0.15, -0.05, FLOOR_Z)).length() < 1e-6);
    assert!((pedestal.height - (FLOOR_Z.abs() - 0.02)).abs() < 1e-6);
}

#[test]
fn installed_on_a_sim_the_world_steps_with_the_bus_and_sees_the_true_joints() {
    use grab_hal::bus::JointBus;
    let sim = SimNao::new(SimConfig {
        width: 64,
        height: 48,
        ..SimConfig::default()
    });
    let world = CupWorld::new(CupWorldConfig::default());
    world.install(&sim);
    let mut bus = sim.bus();
    let state = bus.read_state().unwrap();
    // Drive the left arm into the left leg through the bus.
    let mut cmd = grab_core::robot::JointCommand::hold(&state, 1.0);
    cmd.set_arm(Arm::Left, [1.5, -0.3, 0.0, -0.035, 0.0]);
    cmd.position[Joint::LHand.index()] = 1.0;
    bus.write_command(&cmd).unwrap();
    for _ in 0..80 {
        bus.read_state().unwrap();
    }
    assert_eq!(world.outcome().collisions, 1);
    assert_eq!(
        sim.counters().limit_violations,
        1,
        "a jump of the arm in one command"
    );
    // advance() steps the physics too: open the hand, then close it far from the cup.
    cmd.position[Joint::LHand.index()] = 0.0;
    bus.write_command(&cmd).unwrap();
    sim.advance(1_000_000);
    assert_eq!(world.outcome().missed_closes, 1);
}
