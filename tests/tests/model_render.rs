//! The mock stereo renderer and `grab dataset`: same seed, same bytes; the truth pose puts the
//! rasterized contour on the rendered object's edges; negatives leave the object out.

use glam::Vec3;
use grab_cli::cmd::dataset::{run, DatasetArgs};
use grab_cli::formats::calib::{parse_calibration, parse_pose};
use grab_cli::formats::image::read_gray;
use grab_cli::model_build::{build_model, BuildOptions};
use grab_core::model::blob::Model;
use grab_core::model::raster::Rasterizer;
use grab_core::time::Instant;
use grab_core::vision::contour::ContourPoint;
use grab_hal_mock::render::{RandomScene, RenderedScene};
use grab_hal_mock::scene::{FrameRequest, SceneSource};

fn gradient_at(img: &[u8], w: usize, x: usize, y: usize, nx: f32, ny: f32) -> f32 {
    let at = |x: usize, y: usize| img[y * w + x] as f32;
    let gx = at(x + 1, y) - at(x - 1, y);
    let gy = at(x, y + 1) - at(x, y - 1);
    (gx * nx + gy * ny).abs()
}

#[test]
fn contours_of_the_truth_pose_lie_on_image_edges() {
    let mug = grab_hal_mock::mug::mug();
    let blob = build_model(
        &mug,
        &BuildOptions {
            bins: 6,
            shells: 2,
            ..BuildOptions::default()
        },
    )
    .unwrap()
    .blob;
    let model = Model::from_bytes(&blob).unwrap();
    let mut raster = Rasterizer::<1024>::new();
    let (mut on, mut off) = (0f32, 0f32);
    for seed in 0..6 {
        let s = RandomScene::generate(seed, &mug, Vec3::Z, true);
        let (w, h) = (640, 480);
        let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
        s.render(0, &mut l, &mut r);
        let mut pts = [ContourPoint::default(); 1024];
        let n = raster
            .rasterize(
                model.full(),
                model.table(),
                &s.model_in_left().unwrap(),
                &s.rig.left,
                &mut pts,
            )
            .unwrap();
        for p in &pts[..n.written] {
            let (x, y) = (p.x as usize, p.y as usize);
            if x < 8 || y < 8 || x + 8 >= w || y + 8 >= h {
                continue;
            }
            let (nx, ny) = (p.nx as f32 / 64.0, p.ny as f32 / 64.0);
            on += gradient_at(&l, w, x, y, nx, ny);
            // Six pixels away along the normal: usually inside a face or the background.
            let (ox, oy) = (
                (x as f32 + 6.0 * nx).round() as usize,
                (y as f32 + 6.0 * ny).round() as usize,
            );
            off += gradient_at(&l, w, ox, oy, nx, ny);
        }
    }
    eprintln!("gradient along the normal: on the contour {on:.0}, 6 px beside it {off:.0}");
    assert!(
        on > 2.0 * off,
        "gradient on the contour {on} vs beside it {off}"
    );
}

#[test]
fn same_seed_same_bytes_and_negatives_differ_only_by_the_object() {
    let mug = grab_hal_mock::mug::mug();
    let render = |seed, with| {
        let s = RandomScene::generate(seed, &mug, Vec3::Z, with);
        let (mut l, mut r) = (vec![0u8; 640 * 480], vec![0u8; 640 * 480]);
        s.render(0, &mut l, &mut r);
        (l, r)
    };
    let a = render(11, true);
    assert_eq!(a, render(11, true));
    assert_ne!(a.0, render(12, true).0);
    let neg = render(11, false);
    let changed =
        a.0.iter()
            .zip(&neg.0)
            .filter(|(x, y)| (**x as i32 - **y as i32).abs() > 20)
            .count();
    // The mug covers a few thousand pixels at 0.15–0.4 m.
    assert!(
        changed > 1000 && changed < 640 * 480 / 2,
        "{changed} pixels changed"
    );
}

#[test]
fn the_rendered_scene_is_a_scene_source() {
    let mug = grab_hal_mock::mug::mug();
    let s = RandomScene::generate(2, &mug, Vec3::Z, true);
    let mut src = RenderedScene {
        scene: s.scene.clone(),
        view: s.view,
        world_from_torso: None,
    };
    let joints = [0.0; 25];
    let (mut l, mut r) = (vec![0u8; 320 * 240], vec![0u8; 320 * 240]);
    let req = FrameRequest {
        time: Instant::ZERO,
        index: 3,
        width: 320,
        height: 240,
        joints: &joints,
    };
    src.render(&req, &mut l, &mut r);
    let (mut l2, mut r2) = (vec![0u8; 320 * 240], vec![0u8; 320 * 240]);
    src.render(&req, &mut l2, &mut r2);
    assert_eq!((&l, &r), (&l2, &r2));
    let next = FrameRequest { index: 4, ..req };
    src.render(&next, &mut l2, &mut r2);
    assert_ne!(l, l2, "noise differs per frame");
    let mean = l.iter().map(|&v| v as f64).sum::<f64>() / l.len() as f64;
    assert!(mean > 10.0 && mean < 245.0);
    // Mounted on a head: turning the head changes the picture.
    let mut head = RenderedScene {
        world_from_torso: Some(grab_core::geometry::Pose::from_translation(Vec3::new(
            -0.3, 0.0, 0.0,
        ))),
        ..src
    };
    let mut turned = joints;
    turned[0] = 0.4;
    head.render(&req, &mut l, &mut r);
    head.render(
        &FrameRequest {
            joints: &turned,
            ..req
        },
        &mut l2,
        &mut r2,
    );
    assert_ne!(l, l2);
}

#[test]
fn grab_dataset_writes_the_contract_files() {
    let dir = std::env::temp_dir().join(format!("grab-dataset-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let args = |out: &std::path::Path, negatives| DatasetArgs {
        out: out.to_path_buf(),
        n: 2,
        seed: 9,
        negatives,
        mesh: None,
        up_axis: "z".into(),
        overlay: !negatives,
        style: "default".into(),
        cut: 0.0,
        hide: 0.0,
        other_mugs: false,
    };
    run(&args(&dir.join("a"), false)).unwrap();
    run(&args(&dir.join("b"), false)).unwrap();
    run(&args(&dir.join("neg"), true)).unwrap();
    for i in ["000", "001"] {
        let a = dir.join("a").join(i);
        for f in ["left.pgm", "right.pgm", "calib.json", "truth.json"] {
            let x = std::fs::read(a.join(f)).unwrap();
            assert_eq!(
                x,
                std::fs::read(dir.join("b").join(i).join(f)).unwrap(),
                "{f} differs between runs"
            );
        }
        assert!(a.join("overlay.png").exists());
        let rig =
            parse_calibration(&std::fs::read_to_string(a.join("calib.json")).unwrap()).unwrap();
        assert_eq!((rig.left.width, rig.left.height), (640, 480));
        let truth: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(a.join("truth.json")).unwrap()).unwrap();
        assert_eq!(truth["found"], true);
        let pose = parse_pose(&truth["model_in_left"]).unwrap();
        let d = pose.translation.length();
        assert!((0.1..0.5).contains(&d), "{d}");
        assert_eq!(read_gray(&a.join("left.pgm")).unwrap().width, 640);
        let neg: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join("neg").join(i).join("truth.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(neg["found"], false);
        assert!(neg.get("model_in_left").is_none());
    }
    // A styled set: other mugs (each scene's mesh written), half hidden behind a board.
    let styled = DatasetArgs {
        style: "mixed".into(),
        hide: 0.5,
        other_mugs: true,
        overlay: false,
        ..args(&dir.join("styled"), false)
    };
    run(&styled).unwrap();
    assert!(run(&DatasetArgs {
        style: "nope".into(),
        ..args(&dir.join("bad"), false)
    })
    .is_err());
    for i in ["000", "001"] {
        let s = dir.join("styled").join(i);
        let truth: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(s.join("truth.json")).unwrap()).unwrap();
        assert_eq!(truth["style"], "mixed+mugs+hide50");
        assert_eq!(truth["mesh"], "mesh.obj");
        let mesh = grab_cli::cmd::model::read_mesh(&s.join("mesh.obj")).unwrap();
        assert!(mesh.label_names.iter().any(|n| n == "handle"));
        let seen = truth["visible"]["seen"].as_f64().unwrap();
        assert!((0.25..0.6).contains(&seen), "{seen}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
