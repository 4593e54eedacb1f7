//! The NAO's body as the simulated world sees it: the robot's URDF (`assets/nao.urdf`, written
//! from the numbers in NAO.md) parsed by `urdf-rs` and computed by the `k` crate (nalgebra,
//! `f64`), independently of `grab_core`'s kinematics. The world decides contacts, grasps and
//! the held cup with this body, so that an error in the core's kinematics shows up as a missed
//! grasp or a collision instead of being shared by controller and simulation.
//!
//! Only the core's joint *types* (the LoLA order of [`JOINT_COUNT`] entries, [`Arm`]) are used
//! here: the URDF's joints carry the LoLA names (`HeadYaw` … `RHand`), and every joint with a
//! `<mimic>` follows its LoLA joint (the phalanges follow `LHand`/`RHand` with multiplier
//! 0.999899, `RHipYawPitch` follows `LHipYawPitch`). Angles are set unchecked: a pose outside
//! the joint limits (ElbowRoll 0, a hand value past 0 … 1) is computed, not refused.
//!
//! The chain is built once; an evaluation sets the joints and lets `k` recompute the frames of
//! the moved sub-trees (`Chain::update_transforms`).
//!
//! ```
//! use grab_hal_mock::urdf_body::UrdfBody;
//! use grab_core::joints::Arm;
//! use glam::Vec3;
//! let body = UrdfBody::nao();
//! // All angles zero (ElbowRoll 0 is outside its limits, computed anyway): the arm straight ahead.
//! let arm = body.arm(Arm::Left, &[0.0; 5], 1.0);
//! assert!((arm.palm - Vec3::new(0.2187, 0.113, 0.08769)).length() < 1e-6);
//! assert!((arm.lower_arm_dir - Vec3::X).length() < 1e-6);
//! ```

use std::cell::OnceCell;
use std::fmt;
use std::rc::Rc;

use glam::{Mat3, Vec3};
use grab_core::geometry::Pose;
use grab_core::joints::{Arm, JOINT_COUNT, JOINT_NAMES};
use k::nalgebra as na;

/// The NAO's URDF, as embedded in this crate.
pub const NAO_URDF: &str = include_str!("../assets/nao.urdf");

/// Number of phalanges of one hand: three per finger, two of the thumb.
pub const PHALANX_COUNT: usize = 8;

/// The URDF's root link: the torso frame (x forward, y left, z up).
pub const ROOT_LINK: &str = "torso";

/// Why a URDF text does not make a NAO body.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum UrdfBodyError {
    /// The text is not a URDF robot (the parser's message).
    Parse(String),
    /// The links and joints do not form one tree under [`ROOT_LINK`].
    Tree(String),
    /// A joint or link the body needs is missing (its name).
    Missing(String),
    /// A movable joint that is neither a LoLA joint nor follows one by `<mimic>`.
    Undriven(String),
    /// A `<mimic>` that does not follow a LoLA joint: (follower, leader).
    Mimic(String, String),
}

impl fmt::Display for UrdfBodyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            UrdfBodyError::Parse(m) => write!(f, "not a URDF robot: {m}"),
            UrdfBodyError::Tree(m) => {
                write!(f, "the URDF is not one tree under `{ROOT_LINK}`: {m}")
            }
            UrdfBodyError::Missing(name) => {
                write!(f, "the URDF has no `{name}`, which the NAO body needs")
            }
            UrdfBodyError::Undriven(name) => write!(
                f,
                "joint `{name}` moves but is neither a LoLA joint nor a <mimic> of one"
            ),
            UrdfBodyError::Mimic(follower, leader) => write!(
                f,
                "joint `{follower}` mimics `{leader}`, which is not a LoLA joint of the URDF"
            ),
        }
    }
}

impl std::error::Error for UrdfBodyError {}

/// One arm of the URDF body, in the torso frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UrdfArm {
    /// The ElbowRoll joint's origin.
    pub elbow: Vec3,
    /// The WristYaw joint's origin.
    pub wrist: Vec3,
    /// The gripper point (`l_gripper` / `r_gripper`): the palm.
    pub palm: Vec3,
    /// Unit x axis of the ElbowRoll link (the forearm).
    pub lower_arm_dir: Vec3,
    /// `torso_from_wrist`: the wrist link after WristYaw (the hand frame).
    pub hand: Pose,
    /// The phalanges, each from its joint's origin to the next joint's origin (or its tip):
    /// Finger11, Finger12, Finger13, Finger21, Finger22, Finger23, Thumb1, Thumb2.
    pub phalanges: [(Vec3, Vec3); PHALANX_COUNT],
}

/// The whole URDF body for one joint vector, in the torso frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UrdfPose {
    /// Left arm, right arm.
    pub arms: [UrdfArm; 2],
    /// The left stereo camera's optical frame (OpenCV axes: x right, y down, z forward).
    pub torso_from_left_camera: Pose,
    /// The right stereo camera's optical frame.
    pub torso_from_right_camera: Pose,
    /// Left leg, right leg: hip (HipYawPitch origin), knee, ankle (AnklePitch origin), sole.
    pub legs: [[Vec3; 4]; 2],
}

type Node = k::Node<f64>;

/// A joint driven by a LoLA joint through `<mimic>`: position = multiplier × leader + offset.
struct Follower {
    node: Node,
    multiplier: f64,
    offset: f64,
}

/// The nodes (joints) of one arm whose frames the body reads.
struct ArmNodes {
    /// LoLA indices of ShoulderPitch … WristYaw and of the hand.
    joints: [usize; 5],
    hand: usize,
    elbow: Node,
    wrist: Node,
    gripper: Node,
    /// Frame origins of the hand: Finger11, 12, 13, tip 1, Finger21, 22, 23, tip 2, Thumb1,
    /// Thumb2, thumb tip.
    hand_points: [Node; 11],
}

/// Phalanx `i` runs from `hand_points[SEGMENTS[i].0]` to `hand_points[SEGMENTS[i].1]`.
const SEGMENTS: [(usize, usize); PHALANX_COUNT] = [
    (0, 1),
    (1, 2),
    (2, 3),
    (4, 5),
    (5, 6),
    (6, 7),
    (8, 9),
    (9, 10),
];

/// The NAO's URDF as a `k` chain, with the frames the world reads found once.
pub struct UrdfBody {
    chain: k::Chain<f64>,
    /// The node of each LoLA joint.
    lola: [Node; JOINT_COUNT],
    /// The joints that follow each LoLA joint.
    followers: [Vec<Follower>; JOINT_COUNT],
    arms: [ArmNodes; 2],
    cameras: [Node; 2],
    legs: [[Node; 4]; 2],
}

impl fmt::Debug for UrdfBody {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("UrdfBody")
            .field("nodes", &self.chain.iter().count())
            .field("dof", &self.chain.dof())
            .finish()
    }
}

fn slot(arm: Arm) -> usize {
    match arm {
        Arm::Left => 0,
        Arm::Right => 1,
    }
}

fn vec3(v: &na::Vector3<f64>) -> Vec3 {
    Vec3::new(v.x as f32, v.y as f32, v.z as f32)
}

fn pose(iso: &na::Isometry3<f64>) -> Pose {
    let r = iso.rotation.to_rotation_matrix();
    let m = r.matrix();
    let col = |c: usize| Vec3::new(m[(0, c)] as f32, m[(1, c)] as f32, m[(2, c)] as f32);
    Pose::new(
        Mat3::from_cols(col(0), col(1), col(2)),
        vec3(&iso.translation.vector),
    )
}

/// The world transform of a node after `update_transforms`.
fn frame(node: &Node) -> na::Isometry3<f64> {
    node.world_transform()
        .expect("update_transforms computes every node of the chain")
}

fn origin(node: &Node) -> Vec3 {
    vec3(&frame(node).translation.vector)
}

/// Links and joints form one tree under [`ROOT_LINK`]; every mimic follows a declared joint
/// (checked here: `k` panics on a mimic of a missing joint, and attaches a joint with an unknown
/// parent to the root).
fn check_tree(robot: &urdf_rs::Robot) -> Result<(), UrdfBodyError> {
    use std::collections::{HashMap, HashSet};
    let links: HashSet<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
    if links.len() != robot.links.len() {
        return Err(UrdfBodyError::Tree("a link is declared twice".into()));
    }
    if !links.contains(ROOT_LINK) {
        return Err(UrdfBodyError::Missing(ROOT_LINK.into()));
    }
    let mut parent_of: HashMap<&str, &str> = HashMap::new();
    let mut joints = HashSet::new();
    for j in &robot.joints {
        if !joints.insert(j.name.as_str()) {
            return Err(UrdfBodyError::Tree(format!("joint `{}` twice", j.name)));
        }
        for l in [&j.parent.link, &j.child.link] {
            if !links.contains(l.as_str()) {
                return Err(UrdfBodyError::Tree(format!(
                    "joint `{}` names the undeclared link `{l}`",
                    j.name
                )));
            }
        }
        if parent_of
            .insert(j.child.link.as_str(), j.parent.link.as_str())
            .is_some()
        {
            return Err(UrdfBodyError::Tree(format!(
                "link `{}` is the child of two joints",
                j.child.link
            )));
        }
    }
    for &l in &links {
        let mut at = l;
        for _ in 0..=links.len() {
            match parent_of.get(at) {
                Some(p) => at = p,
                None => break,
            }
        }
        if at != ROOT_LINK {
            return Err(UrdfBodyError::Tree(format!(
                "link `{l}` does not hang from `{ROOT_LINK}`"
            )));
        }
    }
    for j in &robot.joints {
        if let Some(m) = &j.mimic {
            if !joints.contains(m.joint.as_str()) {
                return Err(UrdfBodyError::Mimic(j.name.clone(), m.joint.clone()));
            }
        }
    }
    Ok(())
}

impl UrdfBody {
    /// The NAO of [`NAO_URDF`]. Panics only if the embedded file is broken (a unit test parses
    /// it).
    pub fn nao() -> Self {
        UrdfBody::from_urdf_str(NAO_URDF).expect("the embedded NAO URDF is a NAO body")
    }

    /// One NAO body per thread, built at the first call: for callers that evaluate the body
    /// often but are created often too (each evaluation sets every joint it reads, so sharing
    /// it is invisible).
    pub fn shared() -> Rc<UrdfBody> {
        thread_local! {
            static NAO: OnceCell<Rc<UrdfBody>> = const { OnceCell::new() };
        }
        NAO.with(|c| c.get_or_init(|| Rc::new(UrdfBody::nao())).clone())
    }

    /// A NAO body from URDF text: it must hold the 25 LoLA joints by name, the frames the body
    /// reads (`l_gripper`, the phalanges and their tips, the eye cameras' optical frames, the
    /// soles …), and drive every other movable joint by a `<mimic>` of a LoLA joint.
    pub fn from_urdf_str(text: &str) -> Result<Self, UrdfBodyError> {
        let robot =
            urdf_rs::read_from_string(text).map_err(|e| UrdfBodyError::Parse(e.to_string()))?;
        check_tree(&robot)?;
        let chain = k::Chain::<f64>::from(&robot);
        let joint = |name: &str| -> Result<Node, UrdfBodyError> {
            chain
                .find(name)
                .cloned()
                .ok_or_else(|| UrdfBodyError::Missing(name.to_string()))
        };
        let link = |name: &str| -> Result<Node, UrdfBodyError> {
            chain
                .find_link(name)
                .cloned()
                .ok_or_else(|| UrdfBodyError::Missing(name.to_string()))
        };
        let mut lola = Vec::with_capacity(JOINT_COUNT);
        for name in JOINT_NAMES {
            let node = joint(name)?;
            if !node.joint().is_movable() {
                return Err(UrdfBodyError::Missing(format!("{name} (movable)")));
            }
            lola.push(node);
        }
        let lola: [Node; JOINT_COUNT] = lola.try_into().map_err(|_| {
            UrdfBodyError::Missing("a LoLA joint".into()) // unreachable: one per name
        })?;
        let mut followers: [Vec<Follower>; JOINT_COUNT] = Default::default();
        for j in &robot.joints {
            let movable = !matches!(
                j.joint_type,
                urdf_rs::JointType::Fixed | urdf_rs::JointType::Floating
            );
            let is_lola = JOINT_NAMES.contains(&j.name.as_str());
            match &j.mimic {
                Some(m) => {
                    let leader = JOINT_NAMES
                        .iter()
                        .position(|&n| n == m.joint)
                        .ok_or_else(|| UrdfBodyError::Mimic(j.name.clone(), m.joint.clone()))?;
                    followers[leader].push(Follower {
                        node: joint(&j.name)?,
                        multiplier: m.multiplier.unwrap_or(1.0),
                        offset: m.offset.unwrap_or(0.0),
                    });
                }
                None if movable && !is_lola => {
                    return Err(UrdfBodyError::Undriven(j.name.clone()));
                }
                None => {}
            }
        }
        let arm = |arm: Arm| -> Result<ArmNodes, UrdfBodyError> {
            let (s, g) = match arm {
                Arm::Left => ("L", "l"),
                Arm::Right => ("R", "r"),
            };
            let hp = [
                "Finger11_link",
                "Finger12_link",
                "Finger13_link",
                "Finger1_tip",
                "Finger21_link",
                "Finger22_link",
                "Finger23_link",
                "Finger2_tip",
                "Thumb1_link",
                "Thumb2_link",
                "Thumb_tip",
            ];
            let mut hand_points = Vec::with_capacity(hp.len());
            for l in hp {
                hand_points.push(link(&format!("{s}{l}"))?);
            }
            Ok(ArmNodes {
                joints: arm.joints().map(|j| j.index()),
                hand: arm.hand().index(),
                elbow: joint(&format!("{s}ElbowRoll"))?,
                wrist: joint(&format!("{s}WristYaw"))?,
                gripper: link(&format!("{g}_gripper"))?,
                hand_points: hand_points
                    .try_into()
                    .map_err(|_| UrdfBodyError::Missing("a phalanx".into()))?,
            })
        };
        let leg = |s: &str, g: &str| -> Result<[Node; 4], UrdfBodyError> {
            Ok([
                joint(&format!("{s}HipYawPitch"))?,
                joint(&format!("{s}KneePitch"))?,
                joint(&format!("{s}AnklePitch"))?,
                link(&format!("{g}_sole"))?,
            ])
        };
        let body = UrdfBody {
            arms: [arm(Arm::Left)?, arm(Arm::Right)?],
            cameras: [link("LEyeCamera_optical")?, link("REyeCamera_optical")?],
            legs: [leg("L", "l")?, leg("R", "r")?],
            lola,
            followers,
            chain,
        };
        body.chain.update_transforms();
        Ok(body)
    }

    /// Set LoLA joint `index` and the joints that follow it (unchecked).
    fn set(&self, index: usize, value: f32) {
        let v = value as f64;
        self.lola[index].set_joint_position_unchecked(v);
        for f in &self.followers[index] {
            f.node
                .set_joint_position_unchecked(f.multiplier * v + f.offset);
        }
    }

    fn read_arm(&self, arm: Arm) -> UrdfArm {
        let n = &self.arms[slot(arm)];
        let points = n.hand_points.each_ref().map(origin);
        let forearm = frame(&n.elbow);
        UrdfArm {
            elbow: vec3(&forearm.translation.vector),
            wrist: origin(&n.wrist),
            palm: origin(&n.gripper),
            lower_arm_dir: vec3(&(forearm.rotation * na::Vector3::x())),
            hand: pose(&frame(&n.wrist)),
            phalanges: SEGMENTS.map(|(a, b)| (points[a], points[b])),
        }
    }

    /// One arm: `joints` are `[ShoulderPitch, ShoulderRoll, ElbowYaw, ElbowRoll, WristYaw]`
    /// (radians), `hand` the hand value (0 closed … 1 open).
    pub fn arm(&self, arm: Arm, joints: &[f32; 5], hand: f32) -> UrdfArm {
        let n = &self.arms[slot(arm)];
        for (&i, &v) in n.joints.iter().zip(joints) {
            self.set(i, v);
        }
        self.set(n.hand, hand);
        self.chain.update_transforms();
        self.read_arm(arm)
    }

    /// Both arms for a joint vector in LoLA order (its arm and hand entries).
    pub fn arms(&self, q: &[f32; JOINT_COUNT]) -> [UrdfArm; 2] {
        for n in &self.arms {
            for &i in n.joints.iter().chain([&n.hand]) {
                self.set(i, q[i]);
            }
        }
        self.chain.update_transforms();
        [self.read_arm(Arm::Left), self.read_arm(Arm::Right)]
    }

    /// `(torso_from_left_camera, torso_from_right_camera)` for the head joints, in OpenCV axes.
    pub fn cameras(&self, head_yaw: f32, head_pitch: f32) -> (Pose, Pose) {
        self.set(0, head_yaw);
        self.set(1, head_pitch);
        self.chain.update_transforms();
        (
            pose(&frame(&self.cameras[0])),
            pose(&frame(&self.cameras[1])),
        )
    }

    /// The whole body for a joint vector in LoLA order.
    pub fn pose(&self, q: &[f32; JOINT_COUNT]) -> UrdfPose {
        for (i, &v) in q.iter().enumerate() {
            self.set(i, v);
        }
        self.chain.update_transforms();
        UrdfPose {
            arms: [self.read_arm(Arm::Left), self.read_arm(Arm::Right)],
            torso_from_left_camera: pose(&frame(&self.cameras[0])),
            torso_from_right_camera: pose(&frame(&self.cameras[1])),
            legs: self.legs.each_ref().map(|l| l.each_ref().map(origin)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use grab_core::joints::Joint;

    fn near(a: Vec3, b: Vec3, tol: f32) -> bool {
        (a - b).length() <= tol
    }

    /// A point of the torso frame in the hand (wrist) frame.
    fn in_wrist(arm: &UrdfArm, p: Vec3) -> Vec3 {
        arm.hand.inverse().transform_point(p)
    }

    /// A link's x axis in the wrist frame.
    fn x_axis_in_wrist(body: &UrdfBody, arm: &UrdfArm, link: &str) -> Vec3 {
        let n = body.chain.find_link(link).unwrap();
        let x = vec3(&(frame(n).rotation * na::Vector3::x()));
        arm.hand.inverse().transform_vector(x)
    }

    #[test]
    fn the_embedded_urdf_is_a_nao() {
        let body = UrdfBody::nao();
        // 25 LoLA joints, 2 × 8 phalanges and RHipYawPitch move; the rest is fixed.
        assert_eq!(body.chain.dof(), 25 + 16 + 1);
        assert_eq!(body.followers[Joint::LHand.index()].len(), 8);
        assert_eq!(body.followers[Joint::RHand.index()].len(), 8);
        assert_eq!(body.followers[Joint::LHipYawPitch.index()].len(), 1);
        // The URDF's limits are the core's (LoLA) limits.
        for (i, node) in body.lola.iter().enumerate() {
            let j = node.joint();
            let r = j.limits.as_ref().unwrap();
            let (lo, hi) = Joint::from_index(i).unwrap().limits();
            assert!(
                (r.min - lo as f64).abs() < 1e-6 && (r.max - hi as f64).abs() < 1e-6,
                "{}: {:?} vs {:?}",
                j.name,
                (r.min, r.max),
                (lo, hi)
            );
        }
    }

    #[test]
    fn palm_of_the_left_arm_matches_the_nao_urdf() {
        let body = UrdfBody::nao();
        let zero = body.arm(Arm::Left, &[0.0; 5], 1.0);
        assert!(near(zero.palm, Vec3::new(0.2187, 0.113, 0.08769), 1e-6));
        assert!(near(zero.elbow, Vec3::new(0.105, 0.113, 0.100), 1e-6));
        assert!(near(zero.wrist, Vec3::new(0.16095, 0.113, 0.100), 1e-6));
        let q = [0.3, 0.5, -1.0, -0.8, 1.0];
        let a = body.arm(Arm::Left, &q, 1.0);
        assert!(
            near(a.palm, Vec3::new(0.19219, 0.16288, 0.10227), 5e-5),
            "{:?}",
            a.palm
        );
        let mut turned = q;
        turned[4] = -1.5;
        let b = body.arm(Arm::Left, &turned, 1.0);
        assert!(
            near(b.palm, Vec3::new(0.18510, 0.15189, 0.12163), 5e-5),
            "{:?}",
            b.palm
        );
        // WristYaw turns the hand about the forearm: elbow, wrist and direction stay, the palm
        // moves on a circle of 12.31 mm radius around the lower-arm axis.
        assert!(near(a.elbow, b.elbow, 1e-7) && near(a.wrist, b.wrist, 1e-7));
        assert!(near(a.lower_arm_dir, b.lower_arm_dir, 1e-7));
        let off = |p: Vec3| {
            let d = p - a.wrist;
            (d - a.lower_arm_dir * d.dot(a.lower_arm_dir)).length()
        };
        assert!((off(a.palm) - 0.01231).abs() < 1e-6 && (off(b.palm) - 0.01231).abs() < 1e-6);
        assert!(((a.wrist - a.elbow).length() - 0.05595).abs() < 1e-6);
    }

    #[test]
    fn the_right_arm_is_the_mirror_image() {
        let body = UrdfBody::nao();
        let m = |v: Vec3| Vec3::new(v.x, -v.y, v.z);
        for q in [
            [0.3f32, 0.5, -1.0, -0.8, 1.0],
            [0.3, 0.5, -1.0, -0.8, -1.5],
            [-1.2, 1.1, 1.7, -1.5, 0.4],
        ] {
            let l = body.arm(Arm::Left, &q, 0.6);
            let r = body.arm(Arm::Right, &[q[0], -q[1], -q[2], -q[3], -q[4]], 0.6);
            assert!(near(r.palm, m(l.palm), 1e-6), "{:?} {:?}", r.palm, l.palm);
            assert!(near(r.elbow, m(l.elbow), 1e-6));
            assert!(near(r.wrist, m(l.wrist), 1e-6));
            assert!(near(r.lower_arm_dir, m(l.lower_arm_dir), 1e-6));
        }
        let r = body.arm(Arm::Right, &[0.3, -0.5, 1.0, 0.8, -1.0], 1.0);
        assert!(near(r.palm, Vec3::new(0.19219, -0.16288, 0.10227), 5e-5));
    }

    #[test]
    fn an_open_hand_has_straight_fingers_and_the_thumb_pointing_down_forward() {
        let body = UrdfBody::nao();
        for q in [[0.0f32; 5], [0.3, 0.5, -1.0, -0.8, 1.0]] {
            let a = body.arm(Arm::Left, &q, 1.0);
            let p = a.phalanges.map(|(s, e)| (in_wrist(&a, s), in_wrist(&a, e)));
            // Finger 1: joints at x = 69.07, 83.43, 97.79 mm, tip 112.15 mm; y 11.57, z -3.04 mm.
            let xs = [0.06907, 0.08343, 0.09779, 0.11215];
            for (i, &x) in xs.iter().enumerate() {
                let at = if i < 3 { p[i].0 } else { p[2].1 };
                assert!(
                    near(at, Vec3::new(x, 0.01157, -0.00304), 5e-6),
                    "{i}: {at:?}"
                );
                let at2 = if i < 3 { p[3 + i].0 } else { p[5].1 };
                assert!(
                    near(at2, Vec3::new(x, -0.01157, -0.00304), 5e-6),
                    "{i}: {at2:?}"
                );
            }
            // The thumb's first phalanx: at (48.95, 0, -26.38) mm, its x axis 60° below the
            // hand's x.
            assert!(near(p[6].0, Vec3::new(0.04895, 0.0, -0.02638), 1e-6));
            let t = x_axis_in_wrist(&body, &a, "LThumb1_link");
            assert!(near(t, Vec3::new(0.5, 0.0, -0.866), 1e-3), "{t:?}");
            // Thumb2 lies straight on: the thumb tip 12.36 mm further along the same x axis.
            let t2 = x_axis_in_wrist(&body, &a, "LThumb2_link");
            assert!(near(t2, t, 1e-5));
            assert!((p[7].1 - p[7].0 - t * 0.01236).length() < 1e-6);
        }
    }

    #[test]
    fn a_closed_hand_curls_its_fingers() {
        let body = UrdfBody::nao();
        let a = body.arm(Arm::Left, &[0.3, 0.5, -1.0, -0.8, 1.0], 0.0);
        let x = x_axis_in_wrist(&body, &a, "LFinger11_link");
        assert!(near(x, Vec3::new(0.54, 0.146, -0.829), 1e-3), "{x:?}");
        let tip = in_wrist(&a, a.phalanges[2].1);
        assert!(
            near(tip, Vec3::new(0.05664, 0.01629, -0.02980), 1e-4),
            "{tip:?}"
        );
        // Each phalanx keeps its length whatever the hand value.
        for h in [0.0, 0.3, 1.0] {
            let a = body.arm(Arm::Left, &[0.3, 0.5, -1.0, -0.8, 1.0], h);
            for (i, (s, e)) in a.phalanges.iter().enumerate() {
                let len = if i < 6 { 0.01436 } else { 0.01236 };
                let got = (*e - *s).length();
                let want = if i == 6 {
                    (len * len + 0.0015f32 * 0.0015).sqrt()
                } else {
                    len
                };
                assert!((got - want).abs() < 1e-6, "{h} {i}: {got}");
            }
        }
    }

    #[test]
    fn cameras_are_optical_frames_on_the_head() {
        let body = UrdfBody::nao();
        let (l, r) = body.cameras(0.0, 0.0);
        assert!(near(l.translation, Vec3::new(0.056, 0.030, 0.1715), 1e-6));
        assert!(near(r.translation, Vec3::new(0.056, -0.030, 0.1715), 1e-6));
        // OpenCV axes: x right (-y), y down (-z), z forward (x).
        for c in [l, r] {
            assert!(near(c.transform_vector(Vec3::X), -Vec3::Y, 1e-6));
            assert!(near(c.transform_vector(Vec3::Y), -Vec3::Z, 1e-6));
            assert!(near(c.transform_vector(Vec3::Z), Vec3::X, 1e-6));
        }
        // Pitching the head down tilts the view down; yawing left turns it to +y.
        let (l, _) = body.cameras(0.0, 0.4);
        assert!(l.transform_vector(Vec3::Z).z < -0.38);
        let (l, _) = body.cameras(0.5, 0.0);
        assert!(l.transform_vector(Vec3::Z).y > 0.47);
    }

    #[test]
    fn pose_agrees_with_the_parts_and_has_the_legs() {
        let body = UrdfBody::nao();
        let mut q = crate::world::initial_posture();
        q[0] = 0.3;
        q[1] = -0.2;
        q[Joint::LHand.index()] = 0.4;
        let p = body.pose(&q);
        let arms = body.arms(&q);
        assert_eq!(p.arms, arms);
        let left = body.arm(Arm::Left, &Arm::Left.joints().map(|j| q[j.index()]), 0.4);
        assert_eq!(left, arms[0]);
        assert_eq!(body.cameras(0.3, -0.2).0, p.torso_from_left_camera);
        // Straight legs: hip, knee 100 mm, ankle 102.9 mm and sole 45.19 mm below each other.
        let p = body.pose(&[0.0; JOINT_COUNT]);
        for (leg, y) in p.legs.iter().zip([0.05, -0.05]) {
            let z = [-0.085, -0.185, -0.2879, -0.33309];
            for (pt, z) in leg.iter().zip(z) {
                assert!(near(*pt, Vec3::new(0.0, y, z), 1e-6), "{pt:?}");
            }
        }
        // HipYawPitch turns both legs (RHipYawPitch mimics it): the knees move symmetrically.
        let mut q = [0.0; JOINT_COUNT];
        q[Joint::LHipYawPitch.index()] = -0.5;
        q[Joint::LHipPitch.index()] = -0.5;
        q[Joint::RHipPitch.index()] = -0.5;
        let p = body.pose(&q);
        let (l, r) = (p.legs[0][1], p.legs[1][1]);
        assert!(near(l, Vec3::new(r.x, -r.y, r.z), 1e-6), "{l:?} {r:?}");
    }

    #[test]
    fn bad_urdf_text_is_a_clear_error() {
        let e = UrdfBody::from_urdf_str("<robot name=\"nao\"><link name=").unwrap_err();
        assert!(matches!(e, UrdfBodyError::Parse(_)), "{e}");
        let e = UrdfBody::from_urdf_str("not xml at all").unwrap_err();
        assert!(matches!(e, UrdfBodyError::Parse(_)), "{e}");
        // A robot, but not a NAO.
        let e = UrdfBody::from_urdf_str("<robot name=\"r\"><link name=\"torso\"/></robot>")
            .unwrap_err();
        assert_eq!(e, UrdfBodyError::Missing("HeadYaw".into()));
        assert!(e.to_string().contains("HeadYaw"));
        // A phalanx that mimics a joint the file does not have (k itself would panic).
        let broken = NAO_URDF.replace(
            "<mimic joint=\"LHand\" multiplier=\"0.999899\" offset=\"0\"/>",
            "<mimic joint=\"LHnad\" multiplier=\"0.999899\" offset=\"0\"/>",
        );
        let e = UrdfBody::from_urdf_str(&broken).unwrap_err();
        assert!(
            matches!(e, UrdfBodyError::Mimic(_, ref l) if l == "LHnad"),
            "{e}"
        );
        // A joint hanging from a link that is not declared.
        let broken = NAO_URDF.replacen("<parent link=\"LElbow\"/>", "<parent link=\"LElbo\"/>", 1);
        let e = UrdfBody::from_urdf_str(&broken).unwrap_err();
        assert!(matches!(e, UrdfBodyError::Tree(_)), "{e}");
        // A gripper frame missing.
        let broken = NAO_URDF.replace("l_gripper", "l_grip");
        assert_eq!(
            UrdfBody::from_urdf_str(&broken).unwrap_err(),
            UrdfBodyError::Missing("l_gripper".into())
        );
    }

    #[test]
    fn the_shared_body_is_one_per_thread() {
        let a = UrdfBody::shared();
        let b = UrdfBody::shared();
        assert!(Rc::ptr_eq(&a, &b));
    }
}
