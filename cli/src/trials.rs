//! The graspable workspace of the system experiment (paper V.C): cup poses that the robot can
//! both see (the whole mug inside both images at the gaze posture) and grasp (a reachable,
//! collision-free grasp for one arm at the standing posture), drawn at random.
//!
//! The paper notes that the overlap of what the NAO can detect and what it can grasp is small
//! (the head cannot pitch down far enough to see right in front of the body); this module
//! finds that overlap by rejection sampling from a box in front of the robot.

use glam::{Mat3, Vec3};
use grab_core::geometry::{Intrinsics, Pose};
use grab_core::grasp::{select_reachable_grasp, GraspCheck, ReachableGrasp, MUG_BODY, MUG_RULES};
use grab_core::grasp_controller::scene_obstacles;
use grab_core::joints::Arm;
use grab_core::kinematics::head::{head_cameras, EyeMount};
use grab_core::plan::realise::RealiseParams;
use grab_core::plan::session::SessionConfig;
use grab_core::reach::{ReachMap, ShoulderPosition};
use grab_hal_mock::rng::Rng;

use crate::plan_scenario::{default_map, rest_joints};

/// The box cup poses are drawn from (standing torso frame, the mug's bottom centre), and the
/// checks a drawn pose must pass.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Workspace {
    /// x range of the bottom centre, m.
    pub x: (f32, f32),
    /// y range, m.
    pub y: (f32, f32),
    /// z range (height of the mug's bottom; the pedestal reaches down to the floor), m.
    pub z: (f32, f32),
    /// Head yaw and pitch the robot looks with (the controller's gaze).
    pub gaze: [f32; 2],
    /// Margin the whole mug must keep from the image borders, pixels.
    pub margin_px: f32,
    /// Support below the mug (as the controller models it), m.
    pub support_depth: f32,
    /// Smallest angle between the handle's direction and the line of sight (both horizontal),
    /// degrees: a handle pointing at the camera is seen against the mug's own body and one
    /// pointing away is hidden behind it, and then no camera can tell which way it points. The
    /// handle must show in silhouette: between this angle and 180° minus it.
    pub handle_side_deg: f32,
    /// The pose must stay graspable when off by this much (m) along x and y...
    pub tolerance_m: f32,
    /// ...or turned by this much (rad) about up.
    pub tolerance_rad: f32,
}

impl Default for Workspace {
    /// A box in front of the robot that covers the whole reachable-and-visible overlap (found by
    /// sampling a box 0.08–0.30 × ±0.22 × −0.12–0.08 m: the overlap lies within x 0.21–0.25,
    /// y ±0.03, z −0.02–0.03); the
    /// controller's default gaze (straight ahead, pitched down 0.5 rad); 4 px margin.
    fn default() -> Self {
        Workspace {
            x: (0.19, 0.28),
            y: (-0.08, 0.08),
            z: (-0.05, 0.05),
            gaze: [0.0, 0.5],
            margin_px: 4.0,
            support_depth: 0.3,
            handle_side_deg: 50.0,
            tolerance_m: 0.003,
            tolerance_rad: 0.04,
        }
    }
}

/// The NAO stereo head's intrinsics (the simulated cameras).
pub fn nao_intrinsics() -> Intrinsics {
    grab_hal_mock::render::nao_rig(Vec3::Z).left
}

/// The NAO stereo head's intrinsics for images of `width × height` (scaled as the simulated
/// cameras scale them).
pub fn intrinsics_for(width: usize, height: usize) -> Intrinsics {
    let k = nao_intrinsics();
    let (sx, sy) = (
        width as f32 / k.width as f32,
        height as f32 / k.height as f32,
    );
    Intrinsics {
        width: width as u32,
        height: height as u32,
        fx: k.fx * sx,
        fy: k.fy * sy,
        cx: (k.cx + 0.5) * sx - 0.5,
        cy: (k.cy + 0.5) * sy - 0.5,
    }
}

/// A drawn cup pose that passed all checks.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    /// The mug in the standing torso frame.
    pub cup_in_torso: Pose,
    /// Which arm could grasp it, and how (the first that could: left, then right).
    pub grasp: (Arm, ReachableGrasp),
    /// Draws it took.
    pub draws: u32,
}

/// Samples and checks cup poses.
pub struct WorkspaceSampler {
    ws: Workspace,
    maps: [ReachMap<'static, 13824>; 2],
    mesh: Vec<Vec3>,
}

impl WorkspaceSampler {
    /// A sampler over the committed reachability maps and the built-in mug.
    pub fn new(ws: Workspace) -> crate::cmd::CmdResult<Self> {
        let map = |arm| {
            ReachMap::parse(default_map(arm))
                .map_err(|e| crate::cli_err!("built-in {arm:?} map: {e:?}"))
        };
        Ok(WorkspaceSampler {
            ws,
            maps: [map(Arm::Left)?, map(Arm::Right)?],
            mesh: grab_hal_mock::mug::mug().vertices,
        })
    }

    /// The workspace.
    pub fn workspace(&self) -> &Workspace {
        &self.ws
    }

    /// The committed map of `arm`.
    pub fn map(&self, arm: Arm) -> &ReachMap<'static, 13824> {
        match arm {
            Arm::Left => &self.maps[0],
            Arm::Right => &self.maps[1],
        }
    }

    /// Whether the handle shows beside the body, not in front of or behind it (see
    /// [`Workspace::handle_side_deg`]), seen from the left camera.
    pub fn handle_in_silhouette(&self, cup: &Pose) -> bool {
        let Ok(cams) = head_cameras(self.ws.gaze[0], self.ws.gaze[1], &EyeMount::DEFAULT) else {
            return false;
        };
        let sight = (cup.translation - cams.left_cam_in_torso.translation).truncate();
        let handle = cup.rotation.x_axis.truncate();
        if sight.length() < 1e-6 || handle.length() < 1e-6 {
            return false;
        }
        let c = sight.normalize().dot(handle.normalize()).abs();
        c <= self.ws.handle_side_deg.to_radians().cos()
    }

    /// Whether every vertex of the mug at `cup` projects inside both images with the margin.
    pub fn in_view(&self, cup: &Pose) -> bool {
        let Ok(cams) = head_cameras(self.ws.gaze[0], self.ws.gaze[1], &EyeMount::DEFAULT) else {
            return false;
        };
        let k = nao_intrinsics();
        let m = self.ws.margin_px;
        [cams.left_cam_in_torso, cams.right_cam_in_torso]
            .iter()
            .all(|cam| {
                let cam_from_cup = cam.inverse().compose(cup);
                self.mesh.iter().all(|&v| {
                    k.project(cam_from_cup.transform_point(v)).is_some_and(|p| {
                        p.x >= m
                            && p.y >= m
                            && p.x <= k.width as f32 - 1.0 - m
                            && p.y <= k.height as f32 - 1.0 - m
                    })
                })
            })
    }

    /// A reachable grasp for the first arm (left, then right) that has one, with the hand
    /// starting from its rest posture.
    pub fn grasp(&self, cup: &Pose) -> Option<(Arm, ReachableGrasp)> {
        let obstacles = scene_obstacles(cup, Vec3::Z, MUG_BODY, self.ws.support_depth, &[]);
        // The hand as the controller checks its grasps (open, 1.5 mm clearance).
        let hm = SessionConfig::default().grasp_hand_model();
        [Arm::Left, Arm::Right].into_iter().find_map(|arm| {
            let check = GraspCheck {
                hand_model: &hm,
                obstacles: &obstacles,
                approach: 0.03,
                realise: RealiseParams::default(),
                wrist_yaw: rest_joints(arm)[4],
            };
            select_reachable_grasp(
                self.map(arm),
                &MUG_RULES,
                cup,
                ShoulderPosition::Stand,
                &check,
            )
            .ok()
            .map(|g| (arm, g))
        })
    }

    /// A pose drawn uniformly from the box (position and turn about up; the mug stands upright).
    pub fn draw(&self, rng: &mut Rng) -> Pose {
        let ws = &self.ws;
        let mut u = |(lo, hi): (f32, f32)| rng.uniform(lo as f64, hi as f64) as f32;
        let p = Vec3::new(u(ws.x), u(ws.y), u(ws.z));
        let yaw = u((0.0, std::f32::consts::TAU));
        Pose::new(Mat3::from_rotation_z(yaw), p)
    }

    /// Draw until a pose passes both checks (at most `max_draws`).
    pub fn sample(&self, rng: &mut Rng, max_draws: u32) -> Option<Placement> {
        (1..=max_draws).find_map(|draws| {
            let cup = self.draw(rng);
            if !self.in_view(&cup) || !self.handle_in_silhouette(&cup) {
                return None;
            }
            let grasp = self.grasp(&cup)?;
            self.robustly_graspable(&cup).then_some(Placement {
                cup_in_torso: cup,
                grasp,
                draws,
            })
        })
    }

    /// Whether the cup stays graspable when seen a little off (perception errors): moved by
    /// [`Workspace::tolerance_m`] along ±x and ±y, turned by ±[`Workspace::tolerance_rad`].
    pub fn robustly_graspable(&self, cup: &Pose) -> bool {
        let (d, a) = (self.ws.tolerance_m, self.ws.tolerance_rad);
        let shifts = [
            (Vec3::new(d, 0.0, 0.0), 0.0),
            (Vec3::new(-d, 0.0, 0.0), 0.0),
            (Vec3::new(0.0, d, 0.0), 0.0),
            (Vec3::new(0.0, -d, 0.0), 0.0),
            (Vec3::ZERO, a),
            (Vec3::ZERO, -a),
        ];
        shifts.iter().all(|&(t, yaw)| {
            let p = Pose::new(
                Mat3::from_rotation_z(yaw) * cup.rotation,
                cup.translation + t,
            );
            self.grasp(&p).is_some()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_placements_pass_every_check_and_lie_in_the_overlap() {
        let s = WorkspaceSampler::new(Workspace::default()).unwrap();
        let mut rng = Rng::new(5);
        for _ in 0..3 {
            let p = s
                .sample(&mut rng, 1_000_000)
                .expect("the overlap is not empty");
            let c = &p.cup_in_torso;
            assert!(s.in_view(c) && s.handle_in_silhouette(c) && s.robustly_graspable(c));
            let t = c.translation;
            assert!((0.19..0.28).contains(&t.x) && t.y.abs() < 0.08, "{t}");
        }
    }

    #[test]
    fn poses_out_of_view_or_reach_are_rejected() {
        let s = WorkspaceSampler::new(Workspace::default()).unwrap();
        // Right in front of the chest: reachable, but under the cameras' view.
        let near = Pose::from_translation(Vec3::new(0.12, 0.05, -0.05));
        assert!(!s.in_view(&near));
        // Far ahead: in view, out of reach.
        let far = Pose::from_translation(Vec3::new(0.29, 0.0, -0.05));
        assert!(s.grasp(&far).is_none());
        // The handle pointing at the camera.
        let at_camera = Pose::new(
            Mat3::from_rotation_z(std::f32::consts::PI),
            Vec3::new(0.23, 0.0, 0.0),
        );
        assert!(!s.handle_in_silhouette(&at_camera));
        let sideways = Pose::new(Mat3::from_rotation_z(1.6), Vec3::new(0.23, 0.0, 0.0));
        assert!(s.handle_in_silhouette(&sideways));
    }
}
