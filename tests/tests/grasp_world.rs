//! The cup world against the frame loop: a scripted grasp (no grasp controller, only joint
//! targets from inverse kinematics) is judged by the mock's own physics, pictures arrive from
//! the head cameras, and the safety limiter keeps the mock's limit-violation count at zero.

use glam::Vec3;
use grab_core::controller::{Controller, FrameInput};
use grab_core::joints::{Arm, Joint, JOINT_COUNT, SPEED_LIMITS};
use grab_core::kinematics::arm::{forward, inverse, IkRequest};
use grab_core::plan::astar::HandModel;
use grab_core::robot::JointCommand;
use grab_core::time::Instant;
use grab_hal::frame_loop::FrameLoop;
use grab_hal_mock::faults::Faults;
use grab_hal_mock::grasp_world::contact::capsule_depth;
use grab_hal_mock::grasp_world::view::CupView;
use grab_hal_mock::grasp_world::{CupState, CupWorld, CupWorldConfig};
use grab_hal_mock::scene::{FrameRequest, SceneSource};
use grab_hal_mock::sim::{SimConfig, SimNao};
use grab_hal_mock::urdf_body::UrdfBody;
use grab_hal_mock::world::initial_posture;

/// One target of the script: all joints it sets (the others hold).
#[derive(Clone, Copy, Debug)]
struct Target {
    arm: [f32; 5],
    hand: f32,
    head: [f32; 2],
}

/// Moves toward each target in a straight line in joint space, the next one once the measured
/// joints are there. Knows nothing about the cup.
struct Script {
    targets: Vec<Target>,
    next: usize,
    last: Option<Instant>,
    frames: u32,
}

impl Script {
    fn done(&self) -> bool {
        self.next >= self.targets.len()
    }
}

impl Controller for Script {
    fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
        if input.stereo.is_some() {
            self.frames += 1;
        }
        let dt = self.last.map_or(0.0, |t| input.now.seconds_since(t) as f32);
        self.last = Some(input.now);
        let mut cmd = JointCommand {
            position: input.previous.position,
            stiffness: [1.0; JOINT_COUNT],
        };
        let Some(t) = self.targets.get(self.next).copied() else {
            return cmd;
        };
        let mut wanted: Vec<(usize, f32)> = Arm::Left
            .joints()
            .iter()
            .map(|j| j.index())
            .zip(t.arm)
            .collect();
        wanted.push((Joint::LHand.index(), t.hand));
        wanted.push((Joint::HeadYaw.index(), t.head[0]));
        wanted.push((Joint::HeadPitch.index(), t.head[1]));
        // A straight line in joint space: every joint arrives at the same time, the slowest
        // at 60 % of its speed limit.
        let needed = wanted
            .iter()
            .map(|&(i, v)| (v - cmd.position[i]).abs() / (0.6 * SPEED_LIMITS[i]))
            .fold(0.0f32, f32::max);
        let s = if needed > dt { dt / needed } else { 1.0 };
        let mut there = true;
        for (i, v) in wanted {
            cmd.position[i] += (v - cmd.position[i]) * s;
            there &= (input.joints.position[i] - v).abs() < 0.01;
        }
        if there {
            self.next += 1;
        }
        cmd
    }
}

/// The palm at `palm` with the hand toward `up`: the solution nearest `near` (the script moves
/// in straight lines through joint space, so a pose must be on the same elbow branch as the one
/// before it), or the best direction.
fn ik(palm: Vec3, dir: Vec3, up: Vec3, near: Option<&[f32; 5]>) -> Option<[f32; 5]> {
    let req = IkRequest {
        hand_up: Some(up),
        max_dir_error: 0.45,
        ..IkRequest::new(palm, dir)
    };
    let sols = inverse(Arm::Left, &req).ok()?;
    let dist = |q: &[f32; 5]| near.map_or(0.0, |n| (0..5).map(|k| (q[k] - n[k]).abs()).sum());
    sols.iter()
        .map(|s| s.joints)
        .min_by(|a, b| dist(a).total_cmp(&dist(b)))
}

/// The deepest any phalanx of the left hand reaches into an obstacle of `world` (as the world's
/// URDF body sees it; negative: clear by that much) on the straight joint-space path from `from`
/// to `to`, the hand going from opening `h0` to `h1`.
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

/// Approach, grasp, close, lift for the first rule the left arm reaches along a script whose
/// straight joint-space moves the world's URDF body finds clear of the cup (the script is the
/// test's, not the controller's: it must not fail by its own clumsiness).
fn grasp_script(world: &CupWorld) -> Vec<Target> {
    let cup = world.cup_in_torso();
    let centre = cup.transform_point(Vec3::new(0.0, 0.0, 0.05));
    let head = [
        (centre.y).atan2(centre.x),
        Joint::HeadPitch.limits().1 - 0.01,
    ];
    let rest = Arm::Left.joints().map(|j| initial_posture()[j.index()]);
    for rule in world.config().rules {
        let point = cup.transform_point(rule.point);
        let up = cup.transform_vector(rule.hand_up);
        let req = IkRequest {
            hand_up: Some(up),
            max_dir_error: 0.45,
            ..IkRequest::new(point, cup.transform_vector(rule.direction))
        };
        for q in inverse(Arm::Left, &req).unwrap().iter().map(|s| s.joints) {
            if path_depth(world, &q, &q, 1.0, 1.0) >= 0.0 {
                continue;
            }
            let fk = forward(Arm::Left, &q).unwrap();
            // Only a hand turned as the rule wants holds the bar (IK leaves the roll free when
            // the wrist cannot reach it).
            let d = fk.lower_arm_dir;
            let square = (up - d * up.dot(d)).normalize();
            if fk.hand.rotation.z_axis.dot(square) < grab_core::grasp::MAX_HAND_ROLL.cos() {
                continue;
            }
            let dir = fk.lower_arm_dir;
            let Some(lift) = ik(fk.palm + Vec3::Z * 0.05, dir, up, Some(&q)) else {
                continue;
            };
            let away = (fk.palm - centre).with_z(0.0).normalize();
            for back in [0.06, 0.05, 0.04, 0.03, 0.02] {
                for side in [0.0, 0.005, 0.01, 0.02] {
                    let Some(approach) = ik(fk.palm - dir * back + away * side, dir, up, Some(&q))
                    else {
                        continue;
                    };
                    // To the approach with the hand closed, open it there, slide in along the
                    // forearm, close, lift.
                    if path_depth(world, &rest, &approach, 0.0, 0.0) < 0.0
                        && path_depth(world, &approach, &approach, 0.0, 1.0) < 0.0
                        && path_depth(world, &approach, &q, 1.0, 1.0) < 0.0
                    {
                        let t = |arm, hand| Target { arm, hand, head };
                        return vec![
                            t(approach, 0.0),
                            t(approach, 1.0),
                            t(q, 1.0),
                            t(q, 0.0),
                            t(lift, 0.0),
                        ];
                    }
                }
            }
        }
    }
    panic!("no left-arm grasp of the cup");
}

fn run(faults: Faults, width: usize, height: usize) -> (SimNao, CupWorld, Script) {
    let sim = SimNao::new(SimConfig {
        seed: 3,
        faults,
        width,
        height,
        ..SimConfig::default()
    });
    let world = CupWorld::new(CupWorldConfig {
        seed: 3,
        ..CupWorldConfig::default()
    });
    world.install(&sim);
    let mut script = Script {
        targets: grasp_script(&world),
        next: 0,
        last: None,
        frames: 0,
    };
    let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
    let mut cycles = 0;
    while !script.done() && cycles < 2000 {
        // Bus timeouts come back as errors: the loop just goes on with the next state.
        let _ = lp.cycle(&mut script);
        cycles += 1;
    }
    assert!(script.done(), "script stuck at target {}", script.next);
    (sim, world, script)
}

#[test]
fn a_scripted_grasp_through_the_frame_loop_succeeds_physically() {
    let (sim, world, script) = run(Faults::none(), 640, 480);
    let o = world.outcome();
    assert!(world.success(), "{o:?} {:?}", world.collision_log());
    assert!(matches!(o.state, CupState::Lifted { arm: Arm::Left, .. }));
    assert_eq!(o.missed_closes, 0);
    assert_eq!(sim.counters().limit_violations, 0);
    // About 30 pairs a second reached the controller.
    let secs = sim.time().as_micros() as f64 * 1e-6;
    let rate = script.frames as f64 / secs;
    assert!((25.0..=31.0).contains(&rate), "{rate} frames/s");
    // The cup is up, in the hand.
    let up = world.cup_in_torso().translation.z - world.rest_in_torso().translation.z;
    assert!(up > 0.03, "{up}");
}

#[test]
fn under_faults_the_limiter_still_keeps_the_mock_count_at_zero() {
    // A rough day without stale states (see the next test).
    let faults = Faults {
        stale_state: 0.0,
        ..Faults::rough()
    };
    let (sim, world, _) = run(faults, 320, 240);
    let c = sim.counters();
    assert!(
        c.bus_timeouts > 0 && c.dropped_frames + c.skewed_frames > 0,
        "{c:?}"
    );
    assert_eq!(c.limit_violations, 0);
    assert!(world.success(), "{:?}", world.outcome());
}

/// A stale state makes the frame loop repeat its last command; the next cycle's speed limit must
/// count from that repeat (one bus period), not from the cycle before it, or the mock counts a
/// violation.
#[test]
fn stale_states_do_not_let_the_limiter_allow_a_double_step() {
    let faults = Faults {
        stale_state: 0.05,
        ..Faults::none()
    };
    let (sim, _, _) = run(faults, 320, 240);
    let c = sim.counters();
    assert!(c.stale_states > 0);
    assert_eq!(c.limit_violations, 0, "{c:?}");
}

#[test]
fn a_controller_that_closes_far_from_the_handle_misses() {
    let sim = SimNao::new(SimConfig {
        width: 320,
        height: 240,
        ..SimConfig::default()
    });
    let world = CupWorld::new(CupWorldConfig::default());
    world.install(&sim);
    let full = grasp_script(&world);
    // Stop at the approach (5 cm back), close there, lift.
    let mut targets = full[..2].to_vec();
    targets.push(Target {
        hand: 0.0,
        ..full[1]
    });
    targets.push(Target {
        hand: 0.0,
        ..full[4]
    });
    let mut script = Script {
        targets,
        next: 0,
        last: None,
        frames: 0,
    };
    let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
    while !script.done() && sim.time().as_micros() < 20_000_000 {
        lp.cycle(&mut script).unwrap();
    }
    let o = world.outcome();
    assert_eq!(o.state, CupState::Resting);
    assert_eq!(o.missed_closes, 1);
    assert!(o.last_close_errors.unwrap().palm_error > 0.03);
    assert!(!world.success());
}

/// Render time of one VGA pair of the cup world: run with
/// `cargo test --release -p grab-tests --test grasp_world render_speed -- --ignored --nocapture`.
#[test]
#[ignore]
fn render_speed() {
    use grab_hal_mock::sim::Physics;
    let world = CupWorld::new(CupWorldConfig::default());
    let mut view = CupView::new(world.clone());
    let script = grasp_script(&world);
    let mut body = grab_hal_mock::world::Body::new();
    let [yaw, pitch] = script[0].head;
    body.position[0] = yaw;
    body.position[1] = pitch;
    let (mut l, mut r) = (vec![0u8; 640 * 480], vec![0u8; 640 * 480]);
    let mut index = 0u64;
    // `change` moves something before each frame; returns (median, p90) ms per pair.
    let mut time = |view: &mut CupView,
                    body: &mut grab_hal_mock::world::Body,
                    change: &mut dyn FnMut(&mut grab_hal_mock::world::Body),
                    n: usize| {
        let mut samples = Vec::new();
        for _ in 0..n {
            change(body);
            index += 1;
            let req = FrameRequest {
                time: Instant::from_micros(index * 33_333),
                index,
                width: 640,
                height: 480,
                joints: &body.position,
            };
            let t = std::time::Instant::now();
            view.render(&req, &mut l, &mut r);
            samples.push(t.elapsed().as_secs_f64() * 1e3);
        }
        samples.sort_by(f64::total_cmp);
        (samples[n / 2], samples[n * 9 / 10])
    };
    time(&mut view, &mut body, &mut |_| {}, 3);
    let still = time(&mut view, &mut body, &mut |_| {}, 300);
    // Take the cup (the physics, stepped by hand) and move it a little every frame.
    let mut physics = world.clone();
    let mut t = Instant::ZERO;
    let mut set = |body: &mut grab_hal_mock::world::Body, arm: [f32; 5], hand: f32| {
        for (j, v) in Arm::Left.joints().iter().zip(arm) {
            body.position[j.index()] = v;
        }
        body.position[Joint::LHand.index()] = hand;
        t = t.add_micros(12_000);
        physics.step(body, t, 0.012);
    };
    set(&mut body, script[2].arm, 1.0);
    set(&mut body, script[2].arm, 0.0);
    assert!(world.state().holder().is_some());
    let mut arm = script[2].arm;
    let moving_cup = time(
        &mut view,
        &mut body,
        &mut |b| {
            arm[0] -= 0.002;
            set(b, arm, 0.0);
        },
        200,
    );
    let moving_head = time(&mut view, &mut body, &mut |b| b.position[0] += 1e-3, 20);
    // The mesh renderer's full pair of the same scene for comparison (what a frame would cost
    // without the cache).
    let scene = view.full_scene();
    let req = FrameRequest {
        time: Instant::ZERO,
        index: 0,
        width: 640,
        height: 480,
        joints: &body.position,
    };
    let [(k, left), _] = CupView::cameras(&req);
    let sv = grab_hal_mock::render::StereoView {
        rig: grab_hal_mock::render::nao_rig(Vec3::Z),
        left_from_world: left,
    };
    assert_eq!(sv.rig.left, k);
    let start = std::time::Instant::now();
    for f in 0..5 {
        grab_hal_mock::render::render_stereo(&scene, &sv, f, &mut l, &mut r);
    }
    let full = start.elapsed().as_secs_f64() * 1e3 / 5.0;
    println!(
        "cup world VGA pair, ms median (p90): nothing moves {:.2} ({:.2}); held cup moving {:.2} ({:.2}); head moving {:.1} ({:.1}); mesh renderer full pair {full:.1}",
        still.0, still.1, moving_cup.0, moving_cup.1, moving_head.0, moving_head.1
    );
}
