//! A cup on a pedestal in front of the standing NAO, whose fate the simulation decides
//! physically: the fingers may touch it, knock it over, close around its handle, lift it.
//!
//! The world frame is the standing torso frame (x forward, y left, z up): the robot stands still.
//! The cup (`mug::mug()`, z up, origin at the bottom centre, handle along +x) stands on a
//! pedestal, an upright cylinder from its bottom down to the floor at [`FLOOR_Z`], 25 mm in radius
//! (narrower than the cup's 37.5 mm, so its outline does not continue the cup's walls). There is
//! no table: a table top would block the hand, which hangs below the cup at the start.
//!
//! [`CupWorld::install`] makes a [`SimNao`] see this world through its head cameras
//! ([`view::CupView`]) and steps its physics with the body:
//!
//! The robot's body is the NAO's URDF computed by the `k` crate ([`UrdfBody`]), not the core's
//! kinematics, so that the world judges the controller instead of sharing its arithmetic:
//!
//! * **Collisions.** The 8 phalanges of both hands at each hand's actual opening (the URDF's
//!   finger joints follow the hand value: straight when open, curled when closed; capsules of
//!   the planner's finger radius, `HandModel::nao_open().finger_radius`, 7 mm) against the cup's
//!   body (a solid cylinder, 37.5 mm × 95 mm along its up axis; only while the cup is not held),
//!   the pedestal and both legs (`grasp::leg_obstacles()`), by this module's own
//!   segment–cylinder distance ([`contact`]). A collision counts once per contact episode of an
//!   arm with an obstacle (the rising edge). A phalanx more than [`KNOCK_DEPTH`] inside the cup
//!   knocks it off the pedestal ([`CupState::Knocked`]; it can no longer be grasped).
//! * **Grasp.** When a hand's opening falls below `close_below` after having been above
//!   [`OPEN_ABOVE`], its palm point (the URDF's gripper point, which WristYaw moves) and
//!   lower-arm direction (the URDF forearm's x axis) are compared with every rule moved by the
//!   cup's current pose: the palm within `palm_tolerance` of the rule's point and the lower-arm
//!   direction at most `direction_tolerance` outside the rule's cone makes the cup
//!   [`CupState::Held`], if the hand's roll about the forearm is also within `roll_tolerance`
//!   of the rule's `hand_up` (the handle's bar lies between the fingers and the thumb only when
//!   the hand is turned about right); otherwise the close is recorded as missed.
//! * **Held.** The cup follows the URDF's hand frame (its pose in the wrist frame is frozen at
//!   the grasp); [`CupState::Lifted`] once its bottom is `lift_height` above where it rested. A
//!   holding hand that opens above `close_below` again drops it ([`CupState::Dropped`]).
//!
//! The body is stepped in bus periods (12 ms), in which a fast arm moves the fingers a few
//! centimetres; the physics therefore interpolates the joints between steps in sub-steps of at
//! most [`MAX_SUBSTEP_RAD`] per joint (about 2.5 mm at the fingertips), so a finger cannot pass
//! through the cup's wall unseen. One sub-step evaluates the URDF body's two arms once (a few
//! µs).
//!
//! ```
//! use grab_hal_mock::grasp_world::{CupState, CupWorld, CupWorldConfig};
//! use grab_hal_mock::sim::{SimConfig, SimNao};
//! use grab_hal::bus::JointBus;
//! let sim = SimNao::new(SimConfig::default());
//! let world = CupWorld::new(CupWorldConfig::default());
//! world.install(&sim);
//! let mut bus = sim.bus();
//! for _ in 0..10 {
//!     bus.read_state().unwrap();
//! }
//! assert_eq!(world.state(), CupState::Resting);
//! assert_eq!(world.outcome().collisions, 0, "the hanging arms touch nothing");
//! assert!(!world.success());
//! ```

pub mod contact;
pub mod view;

use std::cell::RefCell;
use std::rc::Rc;

use glam::{Mat3, Vec3};
use grab_core::geometry::Pose;
use grab_core::grasp::{leg_obstacles, GraspRule, MUG_BODY, MUG_RULES};
use grab_core::joints::{Arm, JOINT_COUNT};
use grab_core::plan::astar::HandModel;
use grab_core::time::Instant;

use crate::sim::{Physics, SimNao};
use crate::urdf_body::{UrdfArm, UrdfBody};
use crate::world::Body;
use contact::{capsule_depth, SolidCylinder};

/// The floor in the standing torso frame: the soles of the standing NAO (hip −85 mm, thigh and
/// tibia 202.9 mm, foot 45.19 mm).
pub const FLOOR_Z: f32 = -0.333;
/// Radius of the pedestal under the cup, m.
pub const PEDESTAL_RADIUS: f32 = 0.025;
/// A finger this far inside the cup's body (its surface, not its axis) knocks the cup over, m.
pub const KNOCK_DEPTH: f32 = 0.010;
/// A hand counts as opened (ready to grasp) above this opening.
pub const OPEN_ABOVE: f32 = 0.8;
/// Largest joint change per physics sub-step, rad.
pub const MAX_SUBSTEP_RAD: f32 = 0.01;
/// Most sub-steps per body step (beyond this the sub-steps get coarser).
pub const MAX_SUBSTEPS: usize = 256;
/// Collisions kept in [`CupWorld::collision_log`]; later ones are only counted.
pub const COLLISION_LOG: usize = 64;

/// How the cup world is set up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CupWorldConfig {
    /// The cup's model frame in the standing torso frame (where it rests on its pedestal).
    pub cup_in_torso: Pose,
    /// Grasp rules in the cup's model frame.
    pub rules: [GraspRule; 4],
    /// How far the palm point may be from a rule's point at the close, m.
    pub palm_tolerance: f32,
    /// How far the lower-arm direction may be outside a rule's cone at the close, rad. The cone
    /// is the rule's own acceptance; this slack covers a small error of the estimated cup pose
    /// (default 0.35 rad, 20°). Fingers that would not fit are caught by the collision check, not
    /// by this angle.
    pub direction_tolerance: f32,
    /// How far the hand's roll about the forearm may be from the rule's `hand_up`, rad (default
    /// 0.6 rad, 34°): rolled further, the fingers and the thumb no longer close on opposite
    /// sides of the bar.
    pub roll_tolerance: f32,
    /// A hand opening below this counts as closed (0 closed, 1 open).
    pub close_below: f32,
    /// Lifted once the cup's bottom is this far above where it rested, m.
    pub lift_height: f32,
    /// Seed of the scene's textures, lighting, noise and clutter.
    pub seed: u64,
    /// Whether to put a few seeded objects behind the cup.
    pub clutter: bool,
}

impl CupWorldConfig {
    /// The default cup placement: upright, handle to the left (+y), 20 cm ahead and 5 cm left of
    /// the torso origin, 1 cm below it, where the left arm takes the handle with the forearm
    /// coming from 25° above (rule 2) and the hand turned as the rule wants (the true hand cannot
    /// take rule 0 there: its wrist does not roll that far), in view of both head cameras.
    pub fn default_cup_in_torso() -> Pose {
        Pose::new(
            Mat3::from_rotation_z(core::f32::consts::FRAC_PI_2),
            Vec3::new(0.20, 0.05, -0.01),
        )
    }
}

impl Default for CupWorldConfig {
    /// [`CupWorldConfig::default_cup_in_torso`], `MUG_RULES`, 12 mm, 0.35 rad, 0.6 rad roll, closed below 0.3,
    /// lifted at 30 mm, seed 1, with clutter.
    fn default() -> Self {
        CupWorldConfig {
            cup_in_torso: CupWorldConfig::default_cup_in_torso(),
            rules: MUG_RULES,
            palm_tolerance: 0.012,
            direction_tolerance: 0.35,
            roll_tolerance: 0.6,
            close_below: 0.3,
            lift_height: 0.03,
            seed: 1,
            clutter: true,
        }
    }
}

/// What the cup is doing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CupState {
    /// On its pedestal (or where [`CupWorld::set_cup_in_torso`] put it).
    Resting,
    /// In a closed hand; `hand_from_cup` is the cup's pose in that hand's wrist frame.
    Held {
        /// The holding arm.
        arm: Arm,
        /// The cup in the wrist frame (frozen at the grasp).
        hand_from_cup: Pose,
    },
    /// Held and raised at least `lift_height` above its resting place.
    Lifted {
        /// The holding arm.
        arm: Arm,
        /// The cup in the wrist frame.
        hand_from_cup: Pose,
    },
    /// Pushed off its pedestal by a finger: lying on the floor, it can no longer be grasped.
    Knocked,
    /// Let go of by an opening hand: it fell to the floor.
    Dropped,
}

impl CupState {
    /// The holding arm and the cup in its wrist frame, if held (lifted or not).
    pub fn holder(&self) -> Option<(Arm, Pose)> {
        match *self {
            CupState::Held { arm, hand_from_cup } | CupState::Lifted { arm, hand_from_cup } => {
                Some((arm, hand_from_cup))
            }
            _ => None,
        }
    }
}

/// What a finger touched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Obstacle {
    /// The cup's body.
    Cup,
    /// The pedestal under it.
    Pedestal,
    /// The robot's left leg.
    LeftLeg,
    /// The robot's right leg.
    RightLeg,
}

impl Obstacle {
    /// All obstacles, in the order of [`Obstacle::index`].
    pub const ALL: [Obstacle; 4] = [
        Obstacle::Cup,
        Obstacle::Pedestal,
        Obstacle::LeftLeg,
        Obstacle::RightLeg,
    ];

    /// Position in [`Obstacle::ALL`].
    pub const fn index(self) -> usize {
        match self {
            Obstacle::Cup => 0,
            Obstacle::Pedestal => 1,
            Obstacle::LeftLeg => 2,
            Obstacle::RightLeg => 3,
        }
    }

    /// A lower-case name.
    pub const fn name(self) -> &'static str {
        match self {
            Obstacle::Cup => "cup",
            Obstacle::Pedestal => "pedestal",
            Obstacle::LeftLeg => "left leg",
            Obstacle::RightLeg => "right leg",
        }
    }
}

/// The start of one contact episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// Whose hand.
    pub arm: Arm,
    /// Which phalanx ([`UrdfArm::phalanges`]): 0–2 the first finger (Finger11–13), 3–5 the
    /// second (Finger21–23), 6 and 7 the thumb.
    pub finger: usize,
    /// What it touched.
    pub obstacle: Obstacle,
    /// How deep the finger's surface was inside the obstacle, m.
    pub depth: f32,
    /// The hand's opening then (0 closed, 1 open): a closing hand sweeps its fingers inward.
    pub hand: f32,
}

/// How a close of a hand compared with the rules (the accepted rule, or the nearest one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CloseErrors {
    /// Which hand closed.
    pub arm: Arm,
    /// Index of the rule compared.
    pub rule: usize,
    /// Distance of the palm point from the rule's point, m.
    pub palm_error: f32,
    /// Angle of the lower-arm direction outside the rule's cone, rad (0 inside it).
    pub direction_error: f32,
    /// Angle between the lower-arm direction and the rule's preferred direction, rad.
    pub direction_angle: f32,
    /// The hand's roll about the forearm away from the rule's `hand_up`: the angle between the
    /// wrist's z axis and `hand_up` made square to the forearm, rad.
    pub hand_up_error: f32,
    /// Whether the close took the cup.
    pub accepted: bool,
}

/// The result of a trial so far.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspOutcome {
    /// The cup's state now.
    pub state: CupState,
    /// When a hand took the cup (the last time, if it was dropped and taken again).
    pub grasped_at: Option<Instant>,
    /// When the held cup reached `lift_height`.
    pub lifted_at: Option<Instant>,
    /// When the cup was knocked over.
    pub knocked_at: Option<Instant>,
    /// When a hand dropped the cup.
    pub dropped_at: Option<Instant>,
    /// Contact episodes so far (all obstacles, both arms).
    pub collisions: u32,
    /// The first one.
    pub first_collision: Option<(Instant, Contact)>,
    /// Closes of a hand that did not take the cup.
    pub missed_closes: u32,
    /// The errors of the last close.
    pub last_close_errors: Option<CloseErrors>,
}

/// The shared state behind a [`CupWorld`] handle.
struct Inner {
    config: CupWorldConfig,
    /// The robot's body (the URDF's kinematics).
    body: Rc<UrdfBody>,
    /// Radius of a phalanx's capsule, m.
    finger_radius: f32,
    /// Where the cup rested: the pedestal stands under it; lift is measured from it.
    rest: Pose,
    cup: Pose,
    /// Bumped whenever the static scene (pedestal) changes.
    generation: u64,
    outcome: GraspOutcome,
    log: Vec<(Instant, Contact)>,
    /// Per arm: the hand was open since its last close.
    armed: [bool; 2],
    /// Per arm and obstacle: touching in the last sub-step.
    touching: [[bool; 4]; 2],
    last_joints: Option<[f32; JOINT_COUNT]>,
}

/// A cup on a pedestal, its physics and its pictures. Cheap to clone (a handle to the same
/// world), like [`SimNao`].
#[derive(Clone)]
pub struct CupWorld {
    inner: Rc<RefCell<Inner>>,
}

const ARMS: [Arm; 2] = [Arm::Left, Arm::Right];

fn arm_slot(arm: Arm) -> usize {
    match arm {
        Arm::Left => 0,
        Arm::Right => 1,
    }
}

/// Angle between two directions, rad (0 for a zero vector).
fn angle_between(a: Vec3, b: Vec3) -> f32 {
    let (a, b) = (a.normalize_or_zero(), b.normalize_or_zero());
    if a == Vec3::ZERO || b == Vec3::ZERO {
        return core::f32::consts::PI;
    }
    a.dot(b).clamp(-1.0, 1.0).acos()
}

impl CupWorld {
    /// A cup resting at `config.cup_in_torso`.
    pub fn new(config: CupWorldConfig) -> Self {
        let inner = Inner {
            config,
            body: UrdfBody::shared(),
            finger_radius: HandModel::nao_open().finger_radius,
            rest: config.cup_in_torso,
            cup: config.cup_in_torso,
            generation: 0,
            outcome: GraspOutcome {
                state: CupState::Resting,
                grasped_at: None,
                lifted_at: None,
                knocked_at: None,
                dropped_at: None,
                collisions: 0,
                first_collision: None,
                missed_closes: 0,
                last_close_errors: None,
            },
            log: Vec::new(),
            armed: [false; 2],
            touching: [[false; 4]; 2],
            last_joints: None,
        };
        CupWorld {
            inner: Rc::new(RefCell::new(inner)),
        }
    }

    /// Make `sim` see this world through its head cameras and step its physics with the body
    /// (replaces the sim's scene and physics).
    pub fn install(&self, sim: &SimNao) {
        sim.set_scene(Box::new(view::CupView::new(self.clone())));
        sim.set_physics(Box::new(self.clone()));
    }

    /// The settings.
    pub fn config(&self) -> CupWorldConfig {
        self.inner.borrow().config
    }

    /// The cup's model frame in the standing torso frame, now.
    pub fn cup_in_torso(&self) -> Pose {
        self.inner.borrow().cup
    }

    /// Where the cup rested (on top of the pedestal).
    pub fn rest_in_torso(&self) -> Pose {
        self.inner.borrow().rest
    }

    /// The cup's state.
    pub fn state(&self) -> CupState {
        self.inner.borrow().outcome.state
    }

    /// The result so far.
    pub fn outcome(&self) -> GraspOutcome {
        self.inner.borrow().outcome
    }

    /// The first [`COLLISION_LOG`] collisions: when, and what touched what.
    pub fn collision_log(&self) -> Vec<(Instant, Contact)> {
        self.inner.borrow().log.clone()
    }

    /// Success: the cup is lifted (and still held) and no finger collided with anything.
    pub fn success(&self) -> bool {
        let o = self.outcome();
        matches!(o.state, CupState::Lifted { .. }) && o.collisions == 0
    }

    /// Put the cup down at `pose` (standing torso frame) on a pedestal of its own: it rests
    /// there from now on, whatever it was doing (for re-planning tests). The counters stay.
    pub fn set_cup_in_torso(&self, pose: Pose) {
        let mut w = self.inner.borrow_mut();
        w.rest = pose;
        w.cup = pose;
        w.outcome.state = CupState::Resting;
        w.generation += 1;
    }

    /// The obstacles a finger can hit now, as solid cylinders (standing torso frame), with
    /// whether each is active (the cup only while not held, knocked or dropped).
    pub fn obstacles(&self) -> [(Obstacle, SolidCylinder, bool); 4] {
        self.inner.borrow().obstacles()
    }

    /// Generation of the static scene (changes when the pedestal moves).
    pub(crate) fn generation(&self) -> u64 {
        self.inner.borrow().generation
    }
}

impl Inner {
    fn obstacles(&self) -> [(Obstacle, SolidCylinder, bool); 4] {
        let (height, radius) = MUG_BODY;
        let cup = SolidCylinder {
            base: self.cup.translation,
            up: self.cup.transform_vector(Vec3::Z).normalize_or(Vec3::Z),
            height,
            radius,
        };
        let base = self.rest.translation;
        let pedestal =
            SolidCylinder::between(Vec3::new(base.x, base.y, FLOOR_Z), base, PEDESTAL_RADIUS);
        let legs = leg_obstacles().map(|c| SolidCylinder::between(c.axis.a, c.axis.b, c.radius));
        let resting = self.outcome.state == CupState::Resting;
        [
            (Obstacle::Cup, cup, resting),
            (Obstacle::Pedestal, pedestal, true),
            (Obstacle::LeftLeg, legs[0], true),
            (Obstacle::RightLeg, legs[1], true),
        ]
    }

    fn substep(&mut self, q: &[f32; JOINT_COUNT], time: Instant) {
        let obstacles = self.obstacles();
        let body = self.body.arms(q);
        for arm in ARMS {
            let slot = arm_slot(arm);
            let fk = body[slot];
            // Collisions of the phalanges at the hand's opening.
            let fingers = fk.phalanges;
            for (obstacle, cyl, active) in obstacles {
                let mut deepest: Option<(usize, f32)> = None;
                if active {
                    for (i, &(a, b)) in fingers.iter().enumerate() {
                        if let Some(depth) = capsule_depth(&cyl, a, b, self.finger_radius) {
                            if depth > 0.0 && deepest.is_none_or(|(_, d)| depth > d) {
                                deepest = Some((i, depth));
                            }
                        }
                    }
                }
                let was = self.touching[slot][obstacle.index()];
                self.touching[slot][obstacle.index()] = deepest.is_some();
                let Some((finger, depth)) = deepest else {
                    continue;
                };
                if !was {
                    let contact = Contact {
                        arm,
                        finger,
                        obstacle,
                        depth,
                        hand: q[arm.hand().index()],
                    };
                    self.outcome.collisions += 1;
                    if self.outcome.first_collision.is_none() {
                        self.outcome.first_collision = Some((time, contact));
                    }
                    if self.log.len() < COLLISION_LOG {
                        self.log.push((time, contact));
                    }
                }
                if obstacle == Obstacle::Cup && depth > KNOCK_DEPTH {
                    let (a, b) = fingers[finger];
                    let (_, t) = cyl.segment_distance(a, b);
                    self.knock(a + (b - a) * t, time);
                }
            }

            // The hand: open, close, hold, drop.
            let opening = q[arm.hand().index()];
            if opening > OPEN_ABOVE {
                self.armed[slot] = true;
            }
            let holder = self.outcome.state.holder();
            if self.armed[slot] && opening < self.config.close_below {
                self.armed[slot] = false;
                if self.outcome.state == CupState::Resting {
                    self.close(arm, &fk, time);
                }
            }
            if let Some((holding, hand_from_cup)) = holder {
                if holding == arm {
                    if opening > self.config.close_below {
                        self.drop_cup(time);
                    } else {
                        self.cup = fk.hand.compose(&hand_from_cup);
                        let risen = self.cup.translation.z - self.rest.translation.z;
                        if matches!(self.outcome.state, CupState::Held { .. })
                            && risen >= self.config.lift_height
                        {
                            self.outcome.state = CupState::Lifted { arm, hand_from_cup };
                            self.outcome.lifted_at = Some(time);
                        }
                    }
                }
            }
        }
    }

    /// Compare a closing hand with every rule; take the cup if one fits.
    fn close(&mut self, arm: Arm, fk: &UrdfArm, time: Instant) {
        let c = self.config;
        let wrist_z = fk.hand.transform_vector(Vec3::Z);
        let mut best: Option<(f32, CloseErrors)> = None;
        for (i, rule) in c.rules.iter().enumerate() {
            let point = self.cup.transform_point(rule.point);
            let dir = self.cup.transform_vector(rule.direction);
            let palm_error = (fk.palm - point).length();
            let direction_angle = angle_between(fk.lower_arm_dir, dir);
            let direction_error = (direction_angle - rule.max_angle).max(0.0);
            let up = self.cup.transform_vector(rule.hand_up);
            let up_square = up - fk.lower_arm_dir * up.dot(fk.lower_arm_dir);
            let hand_up_error = angle_between(wrist_z, up_square);
            let accepted = palm_error <= c.palm_tolerance
                && direction_error <= c.direction_tolerance
                && hand_up_error <= c.roll_tolerance;
            // Accepted rules first, then the nearest in tolerance units.
            let score = if accepted { 0.0 } else { 1.0 }
                + palm_error / c.palm_tolerance.max(1e-6)
                + direction_error / c.direction_tolerance.max(1e-6);
            let errors = CloseErrors {
                arm,
                rule: i,
                palm_error,
                direction_error,
                direction_angle,
                hand_up_error,
                accepted,
            };
            if best.is_none_or(|(s, _)| score < s) {
                best = Some((score, errors));
            }
        }
        let Some((_, errors)) = best else {
            return;
        };
        self.outcome.last_close_errors = Some(errors);
        if errors.accepted {
            self.outcome.state = CupState::Held {
                arm,
                hand_from_cup: fk.hand.inverse().compose(&self.cup),
            };
            self.outcome.grasped_at = Some(time);
        } else {
            self.outcome.missed_closes += 1;
        }
    }

    /// A finger pushed into the cup at `at`: it tips over away from the finger and falls off
    /// the pedestal, lying on its side on the floor.
    fn knock(&mut self, at: Vec3, time: Instant) {
        let up = self.cup.transform_vector(Vec3::Z);
        let centre = self.cup.translation + up * (0.5 * MUG_BODY.0);
        let mut push = (centre - at).with_z(0.0);
        if push.length_squared() < 1e-10 {
            push = Vec3::X;
        }
        let push = push.normalize();
        // Up axis turned down to the push direction (a 90° tip about the horizontal axis).
        let axis = Vec3::Z.cross(push).normalize_or(Vec3::Y);
        let tip = Mat3::from_axis_angle(axis, core::f32::consts::FRAC_PI_2);
        let rotation = tip * self.cup.rotation;
        let base = self.rest.translation.with_z(0.0) + push * (PEDESTAL_RADIUS + 0.02);
        self.cup = Pose::new(rotation, base.with_z(FLOOR_Z + MUG_BODY.1));
        self.outcome.state = CupState::Knocked;
        self.outcome.knocked_at = Some(time);
    }

    /// The holding hand opened: the cup falls straight down to the floor and stands there.
    fn drop_cup(&mut self, time: Instant) {
        // It keeps its heading (the handle's direction seen from above).
        let x = self.cup.transform_vector(Vec3::X).with_z(0.0);
        let heading = x.y.atan2(x.x);
        self.cup = Pose::new(
            Mat3::from_rotation_z(heading),
            self.cup.translation.with_z(FLOOR_Z),
        );
        self.outcome.state = CupState::Dropped;
        self.outcome.dropped_at = Some(time);
    }
}

impl Physics for CupWorld {
    fn step(&mut self, body: &Body, time: Instant, dt_s: f32) {
        let mut w = self.inner.borrow_mut();
        let now = body.position;
        let before = w.last_joints.unwrap_or(now);
        w.last_joints = Some(now);
        let moved = (0..JOINT_COUNT)
            .map(|i| (now[i] - before[i]).abs())
            .fold(0.0f32, f32::max);
        let n = ((moved / MAX_SUBSTEP_RAD).ceil() as usize).clamp(1, MAX_SUBSTEPS);
        let dt_us = (dt_s.max(0.0) as f64 * 1e6).round() as u64;
        for k in 1..=n {
            let s = k as f32 / n as f32;
            let mut q = [0.0f32; JOINT_COUNT];
            for i in 0..JOINT_COUNT {
                q[i] = before[i] + (now[i] - before[i]) * s;
            }
            let back = dt_us * (n - k) as u64 / n as u64;
            let t = Instant::from_micros(time.as_micros().saturating_sub(back));
            w.substep(&q, t);
        }
    }
}

#[cfg(test)]
mod tests;
