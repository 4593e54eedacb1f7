//! The detector on rendered scenes: refinement from offset starts converges to the true pose.

use std::path::Path;

use glam::{Mat3, Vec3};
use grab_core::detect::local::refine;
use grab_core::detect::model_scorer::ModelScorer;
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

/// The CNS images of a rendered pair at full and half resolution.
/// The random scenes from seed `first` on whose mug is at least 95 % in both views, with
/// their seeds.
fn fully_visible_scenes(
    mesh: &grab_hal_mock::render::Mesh,
    first: u64,
) -> impl Iterator<Item = (u64, RandomScene)> + '_ {
    (first..).filter_map(move |seed| {
        let scene = RandomScene::generate(seed, mesh, Vec3::Z, true);
        let v = scene.object_visibility().unwrap();
        (v.in_view && v.left >= 0.95 && v.right >= 0.95).then_some((seed, scene))
    })
}

/// Frame 0 of a scene rendered in both cameras, as CNS levels (full and half resolution).
fn rendered_cns_levels(scene: &RandomScene) -> Vec<(Vec<u8>, Vec<u8>)> {
    let (w, h) = (
        scene.rig.left.width as usize,
        scene.rig.left.height as usize,
    );
    let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
    scene.render(0, &mut l, &mut r);
    cns_levels(&l, &r, w, h)
}

fn cns_levels(l: &[u8], r: &[u8], w: usize, h: usize) -> Vec<(Vec<u8>, Vec<u8>)> {
    use grab_core::vision::pyramid::{half_image, half_size};
    let (hw, hh) = half_size(w, h);
    let mut bufs = Vec::new();
    for img in [l, r] {
        let g = grab_core::image::GrayImage::new_checked(img, w, h, w).unwrap();
        let mut full = vec![0u8; cns_len(w, h).unwrap()];
        compute_cns(&g, &CnsConfig::default(), &mut full).unwrap();
        let mut small = vec![0u8; hw * hh];
        half_image(&g, &mut small).unwrap();
        let gs = grab_core::image::GrayImage::new_checked(&small, hw, hh, hw).unwrap();
        let mut half = vec![0u8; cns_len(hw, hh).unwrap()];
        compute_cns(&gs, &CnsConfig::default(), &mut half).unwrap();
        bufs.push((full, half));
    }
    bufs
}

fn scorer<'a>(
    model: &'a Model<'a>,
    rig: grab_core::geometry::StereoRig,
    bufs: &'a [(Vec<u8>, Vec<u8>)],
) -> Box<ModelScorer<'a, 2048, 2048>> {
    use grab_core::vision::cns::CnsImage;
    use grab_core::vision::pyramid::half_size;
    let (w, h) = (rig.left.width as usize, rig.left.height as usize);
    let (hw, hh) = half_size(w, h);
    let c = |b: &'a [u8], w, h| CnsImage::new_checked(b, w, h).unwrap();
    Box::new(
        ModelScorer::new(model, rig, c(&bufs[0].0, w, h), c(&bufs[1].0, w, h))
            .with_coarse(c(&bufs[0].1, hw, hh), c(&bufs[1].1, hw, hh)),
    )
}

#[test]
fn refinement_converges_from_offset_starts() {
    use grab_core::detect::pose_ops::pose_errors;
    let blob = mug_model();
    let model = Model::from_bytes(&blob).unwrap();
    let mesh = mug();
    let params = grab_core::detect::tracker::DetectorParams::default();
    let (mut converged, mut tried) = (0, 0);
    for seed in 0..8u64 {
        let scene = RandomScene::generate(seed, &mesh, Vec3::Z, true);
        let truth = scene.model_in_left().unwrap();
        let bufs = rendered_cns_levels(&scene);
        let mut scorer = scorer(&model, scene.rig, &bufs);
        // Start 12 mm off sideways and in depth, tilted 6° and turned 3° about the mug's axis.
        let axis = truth.rotation * Vec3::Z;
        let tilt = axis.any_orthonormal_vector();
        let start = Pose::new(
            Mat3::from_axis_angle(tilt, 0.105)
                * Mat3::from_axis_angle(axis, 0.052)
                * truth.rotation,
            truth.translation + Vec3::new(0.012, 0.0, 0.012),
        );
        let before = pose_errors(&truth, &start, Vec3::Z);
        let r = refine(
            scorer.as_mut(),
            Shape::Full,
            &start,
            &params.global.full_refine,
        );
        tried += 1;
        let e = pose_errors(&truth, &r.pose, Vec3::Z);
        eprintln!(
            "seed {seed}: {:.1} mm, up {:.1}°, about up {:.1}° (from {:.1}°), response {:.2}",
            e.translation * 1e3,
            e.up.to_degrees(),
            e.about_up.to_degrees(),
            before.about_up.to_degrees(),
            r.response
        );
        // Translation and the up axis converge. The turn about up is left out: only the handle
        // shows it, and in some of these views the handle is hidden or occluded (`grab eval`
        // measures it where the mug is fully visible).
        if e.translation < 0.006 && e.up.to_degrees() < 3.0 {
            converged += 1;
        }
    }
    assert!(
        converged * 4 >= tried * 3,
        "{converged} of {tried} converged"
    );
}

/// The whole global search on rendered scenes where the mug is fully visible: it must find the
/// pose (origin within 1 cm) in nearly all of them.
#[test]
fn global_search_finds_fully_visible_mugs() {
    use grab_core::detect::global::{GlobalSearch, SearchProgress};
    use grab_core::detect::tracker::DetectorParams;
    let blob = mug_model();
    let model = Model::from_bytes(&blob).unwrap();
    let mesh = mug();
    let params = DetectorParams::default();
    let (mut found, mut tried) = (0, 0);
    for (seed, scene) in fully_visible_scenes(&mesh, 101).take(6) {
        tried += 1;
        let truth = scene.model_in_left().unwrap();
        let bufs = rendered_cns_levels(&scene);
        let mut scorer = scorer(&model, scene.rig, &bufs);
        let mut search: Box<GlobalSearch<8>> = Box::new(GlobalSearch::new());
        let SearchProgress::Finished(res) = search.step(scorer.as_mut(), &params.global, u32::MAX)
        else {
            panic!("the search did not finish in one call");
        };
        let e = (res.pose.translation - truth.translation).length();
        eprintln!(
            "seed {seed}: {:.1} mm, response {:.2}",
            e * 1e3,
            res.response
        );
        if e < 0.01 && res.response >= params.accept {
            found += 1;
        }
    }
    assert!(found >= 5, "found {found} of {tried}");
}

/// The patch scan's `window_max` gives each block's best shift and response as `block_max` of
/// the plain `window` does (both cameras and the left-only contrast scan), and thinned blocks
/// are means over fewer points that still peak near the full contour's peak.
#[test]
fn window_maxima_match_the_blocks_and_thinning_keeps_the_peak() {
    use grab_core::detect::{block_max, Scan, StereoScorer, BLOCK};
    let blob = mug_model();
    let model = Model::from_bytes(&blob).unwrap();
    let scene = RandomScene::generate(3, &mug(), Vec3::Z, true);
    let truth = scene.model_in_left().unwrap();
    let bufs = rendered_cns_levels(&scene);
    let mut s = scorer(&model, scene.rig, &bufs);
    let contrast = Scan {
        left_only: true,
        max_points: 40,
        orientation_contrast: true,
    };
    // Windows around the truth and near the image border (the padded-tile path).
    let far = Pose::new(truth.rotation, truth.translation * 0.6);
    for pose in [truth, far] {
        for scan in [Scan::FULL, contrast] {
            for shape in [Shape::Full, Shape::Proxy] {
                let mut plain = Vec::new();
                s.window(shape, &pose, (-300, -200), (70, 50), scan, |x, y, g| {
                    let (i, v) = block_max(g);
                    plain.push((x, y, i, v));
                });
                let mut fast = Vec::new();
                s.window_max(shape, &pose, (-300, -200), (70, 50), scan, |x, y, i, v| {
                    fast.push((x, y, i, v));
                });
                assert_eq!(plain.len(), fast.len());
                for (a, b) in plain.iter().zip(&fast) {
                    assert_eq!((a.0, a.1), (b.0, b.1));
                    // The same value; the index too unless two shifts tie to the last bit.
                    assert!((a.3 - b.3).abs() <= 1e-6, "{a:?} {b:?}");
                    if a.2 != b.2 {
                        assert!((a.3 - b.3).abs() <= 1e-6);
                    }
                }
            }
        }
    }
    // Thinned to 40 points per camera: fewer points, the peak stays within a pixel.
    let (mut full, mut thin) = ([0.0; BLOCK * BLOCK], [0.0; BLOCK * BLOCK]);
    let n_full = s.block(Shape::Full, &truth, -4, -4, &mut full);
    let n_thin = s.block_thinned(Shape::Full, &truth, -4, -4, 40, &mut thin);
    assert!(
        n_thin < n_full && n_thin <= 2 * 40 + 4,
        "{n_thin} of {n_full}"
    );
    let (fi, fv) = block_max(&full);
    let (ti, tv) = block_max(&thin);
    let (dx, dy) = (
        (fi % 8) as i32 - (ti % 8) as i32,
        (fi / 8) as i32 - (ti / 8) as i32,
    );
    assert!(dx.abs() <= 1 && dy.abs() <= 1, "{fi} {ti}");
    assert!((fv - tv).abs() < 0.15, "{fv} {tv}");
}

/// Tracking as the detector does it (2 passes at most, thinned, no re-score) follows the mug
/// from starts a few millimetres off, within the blocks of two passes.
#[test]
fn tracking_refinement_recovers_small_offsets() {
    use grab_core::detect::pose_ops::pose_errors;
    let blob = mug_model();
    let model = Model::from_bytes(&blob).unwrap();
    let params = grab_core::detect::tracker::DetectorParams::default();
    let (mut ok, mut tried) = (0, 0);
    for seed in 0..6u64 {
        let scene = RandomScene::generate(seed, &mug(), Vec3::Z, true);
        let truth = scene.model_in_left().unwrap();
        let bufs = rendered_cns_levels(&scene);
        let mut s = scorer(&model, scene.rig, &bufs);
        let start = Pose::new(
            truth.rotation,
            truth.translation + Vec3::new(0.003, -0.002, 0.002),
        );
        let r = refine(s.as_mut(), Shape::Full, &start, &params.track);
        assert!(r.blocks <= 2 * 12, "{} blocks", r.blocks);
        tried += 1;
        let e = pose_errors(&truth, &r.pose, Vec3::Z);
        if e.translation < 0.003 && e.up.to_degrees() < 2.0 {
            ok += 1;
        }
    }
    assert!(ok * 6 >= tried * 5, "{ok} of {tried}");
}

/// A search candidate 24 px off the mug's origin and 15 % off its distance (the patch scan's
/// non-maximum suppression often keeps such a one: the outline matched at a wrong distance) is
/// brought onto the mug by the candidate scan, depth sweep and proxy refinement; without the
/// candidate scan fewer such starts are.
#[test]
fn settling_a_candidate_recovers_an_offset_scan_position() {
    use grab_core::detect::global::settle_candidate;
    use grab_core::detect::pose_ops::{move_along_ray, shift_in_image};
    let blob = mug_model();
    let model = Model::from_bytes(&blob).unwrap();
    let mesh = mug();
    let params = grab_core::detect::tracker::DetectorParams::default().global;
    assert!(params.candidate_scan_blocks > 0);
    let without = grab_core::detect::global::GlobalParams {
        candidate_scan_blocks: 0,
        ..params.clone()
    };
    let (mut with_scan, mut no_scan, mut tried) = (0, 0, 0);
    for (seed, scene) in fully_visible_scenes(&mesh, 201).take(6) {
        let truth = scene.model_in_left().unwrap();
        let bufs = rendered_cns_levels(&scene);
        let mut s = scorer(&model, scene.rig, &bufs);
        // Off in a different direction each scene.
        let angle = tried as f32 * 1.1;
        let shifted = shift_in_image(
            &truth,
            &scene.rig.left,
            24.0 * angle.cos(),
            24.0 * angle.sin(),
        );
        let start = move_along_ray(&shifted, 0.15 * truth.translation.length());
        tried += 1;
        for (p, count) in [(&params, &mut with_scan), (&without, &mut no_scan)] {
            let r = settle_candidate(s.as_mut(), &start, p, 1);
            let e = (r.pose.translation - truth.translation).length();
            eprintln!(
                "seed {seed}, candidate scan {}: {:.1} mm",
                p.candidate_scan_blocks,
                e * 1e3
            );
            if e < 0.01 {
                *count += 1;
            }
        }
    }
    assert!(with_scan >= 5, "{with_scan} of {tried}");
    assert!(with_scan > no_scan, "{with_scan} against {no_scan}");
}
