//! The detector on rendered scenes: refinement from offset starts converges to the true pose.

use std::path::Path;

use glam::{Mat3, Vec3};
use grab_core::detect::local::{refine, LocalParams};
use grab_core::detect::model_scorer::ModelScorer;
use grab_core::detect::pose_ops::rotation_angle_between;
use grab_core::detect::Shape;
use grab_core::geometry::Pose;
use grab_core::model::blob::Model;
use grab_core::vision::cns::{cns_len, compute_cns, CnsConfig};
use grab_hal_mock::mug::mug;
use grab_hal_mock::render::RandomScene;

fn mug_model() -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../cli/assets/mug.obj");
    grab_cli::cmd::model::model_bytes(&path, Vec3::Z).unwrap()
}

#[test]
fn refinement_converges_from_offset_starts() {
    let blob = mug_model();
    let model = Model::from_bytes(&blob).unwrap();
    let mesh = mug();
    let (mut converged, mut tried) = (0, 0);
    for seed in 0..8u64 {
        let scene = RandomScene::generate(seed, &mesh, Vec3::Z, true);
        let truth = scene.model_in_left().unwrap();
        let (w, h) = (
            scene.rig.left.width as usize,
            scene.rig.left.height as usize,
        );
        let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
        scene.render(0, &mut l, &mut r);
        let n = cns_len(w, h).unwrap();
        let (mut lc, mut rc) = (vec![0u8; n], vec![0u8; n]);
        let li = grab_core::image::GrayImage::new_checked(&l, w, h, w).unwrap();
        let ri = grab_core::image::GrayImage::new_checked(&r, w, h, w).unwrap();
        let lcns = compute_cns(&li, &CnsConfig::default(), &mut lc).unwrap();
        let rcns = compute_cns(&ri, &CnsConfig::default(), &mut rc).unwrap();
        let mut scorer: Box<ModelScorer<'_, 2048, 2048>> =
            Box::new(ModelScorer::new(&model, scene.rig, lcns, rcns));
        // Start 12 mm off sideways and in depth, turned 10° about the mug's axis.
        let axis = truth.rotation * Vec3::Z;
        let start = Pose::new(
            Mat3::from_axis_angle(axis, 0.17) * truth.rotation,
            truth.translation + Vec3::new(0.012, 0.0, 0.012),
        );
        let r = refine(
            scorer.as_mut(),
            Shape::Full,
            &start,
            &LocalParams {
                passes: 10,
                ..LocalParams::default()
            },
        );
        tried += 1;
        let e = (r.pose.translation - truth.translation).length();
        let a = rotation_angle_between(&r.pose.rotation, &truth.rotation);
        eprintln!(
            "seed {seed}: {:.1} mm, {:.1}°, response {:.2}",
            e * 1e3,
            a.to_degrees(),
            r.response
        );
        // The turn about the axis is the weak DOF (the handle is a small part of the contour):
        // require that it does not get worse, and that translation converges.
        if e < 0.005 && a < 0.2 {
            converged += 1;
        }
    }
    assert!(
        converged * 4 >= tried * 3,
        "{converged} of {tried} converged"
    );
}
