//! The cup world of a trial, on top of the mock (TEMPORARY adapter until hal-mock's physical
//! grasp world lands: renders the cup on its pedestal; the verdict is not physical yet).

use glam::{Mat3, Vec3};
use grab_core::geometry::Pose;
use grab_core::time::Instant;
use grab_hal_mock::render::{Material, Mesh, Object, RenderedScene, Scene, StereoView, Texture};
use grab_hal_mock::sim::SimNao;

use crate::cmd::CmdResult;

/// The mock's verdict on a trial.
#[derive(Clone, Copy, Debug)]
pub struct Verdict {
    /// Held and lifted, no collision.
    pub success: bool,
    /// Finger contacts.
    pub collisions: u32,
    /// Commands outside the limits.
    pub limit_violations: u64,
    /// When the cup was lifted.
    pub lifted_at: Option<Instant>,
}

/// A handle on the installed world.
pub struct World;

impl World {
    /// The verdict so far.
    pub fn verdict(&self, sim: &SimNao) -> Verdict {
        let _ = sim;
        Verdict {
            success: false,
            collisions: 0,
            limit_violations: 0,
            lifted_at: None,
        }
    }
}

/// Put the cup at `cup_in_torso` (standing torso frame) on a pedestal in front of the sim's NAO.
pub fn install(sim: &SimNao, cup_in_torso: Pose, seed: u64) -> CmdResult<World> {
    let mug = grab_hal_mock::mug::mug();
    let floor_z = -0.33;
    let post_h = (cup_in_torso.translation.z - floor_z).max(0.01);
    let mut post = Mesh::cylinder(0.025, post_h, 24);
    post.vertices.iter_mut().for_each(|v| v.z -= post_h);
    let objects = vec![
        Object {
            mesh: Mesh::cuboid(Vec3::new(2.0, 2.0, 0.01)),
            world_from_object: Pose::from_translation(Vec3::new(0.0, 0.0, floor_z - 0.01)),
            material: Material {
                albedo: 0.4,
                texture: Texture::Checker {
                    scale: 0.05,
                    contrast: 0.3,
                },
            },
        },
        Object {
            mesh: post,
            world_from_object: Pose::from_translation(cup_in_torso.translation),
            material: Material {
                albedo: 0.3,
                texture: Texture::Flat,
            },
        },
        Object {
            mesh: mug,
            world_from_object: cup_in_torso,
            material: Material {
                albedo: 0.85,
                texture: Texture::Flat,
            },
        },
    ];
    let scene = Scene {
        objects,
        light: Vec3::new(0.3, 0.2, 0.9).normalize(),
        ambient: 0.35,
        gain: 1.0,
        noise: 2.0,
        background: 140.0,
        seed,
    };
    let rig = grab_hal_mock::render::nao_rig(Vec3::Z);
    sim.set_scene(Box::new(RenderedScene {
        scene,
        view: StereoView {
            rig,
            left_from_world: Pose::new(Mat3::IDENTITY, Vec3::ZERO),
        },
        world_from_torso: Some(Pose::IDENTITY),
    }));
    Ok(World)
}
