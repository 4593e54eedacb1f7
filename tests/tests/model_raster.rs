//! Rasterization against a reference pinhole: projected vertices to 1e-4 px, contour points
//! (midpoint, normal, image bounds) exactly as computed from the reference, stereo consistency.

use std::sync::OnceLock;

use glam::{Mat3, Vec2, Vec3};
use grab_cli::model_build::{build_model, BuildOptions};
use grab_core::geometry::{Intrinsics, Pose, StereoRig};
use grab_core::model::blob::Model;
use grab_core::model::raster::{RasterError, Rasterizer};
use grab_core::vision::contour::ContourPoint;
use proptest::prelude::*;

fn blob() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| {
        let opts = BuildOptions {
            bins: 6,
            shells: 2,
            ..BuildOptions::default()
        };
        build_model(&grab_hal_mock::mug::mug(), &opts).unwrap().blob
    })
}

const K: Intrinsics = Intrinsics {
    width: 640,
    height: 480,
    fx: 543.6,
    fy: 548.1,
    cx: 319.5,
    cy: 241.2,
};

/// A pose of the mug `dist` m in front of the camera, tilted and yawed, shifted in the image.
fn pose(yaw: f32, pitch: f32, roll: f32, dist: f32, sx: f32, sy: f32) -> Pose {
    let rot =
        Mat3::from_rotation_x(pitch) * Mat3::from_rotation_y(roll) * Mat3::from_rotation_z(yaw);
    let centre = Vec3::new(0.014, 0.0, 0.0475);
    Pose::new(rot, Vec3::new(sx, sy, dist) - rot * centre)
}

/// The f64 pinhole.
fn reference(k: &Intrinsics, p: &Pose, v: Vec3) -> Option<(f64, f64)> {
    let r = p.rotation.as_dmat3();
    let c = r * v.as_dvec3() + p.translation.as_dvec3();
    (c.z > 1e-6).then(|| {
        (
            k.fx as f64 * c.x / c.z + k.cx as f64,
            k.fy as f64 * c.y / c.z + k.cy as f64,
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn projection_and_points_match_the_reference(
        yaw in -3.2f32..3.2, pitch in -2.0f32..-0.4, roll in -0.3f32..0.3,
        dist in 0.12f32..0.5, sx in -0.15f32..0.15, sy in -0.1f32..0.1, proxy in proptest::bool::ANY,
    ) {
        let model = Model::from_bytes(blob()).unwrap();
        let part = if proxy { model.proxy() } else { model.full() };
        let p = pose(yaw, pitch, roll, dist, sx, sy);
        let mut r = Rasterizer::<512>::new();
        let mut out = [ContourPoint::default(); 512];
        let n = r.rasterize(part, model.table(), &p, &K, &mut out).unwrap();
        let cell = part.cell(n.cell);
        prop_assert_eq!(r.projected_count(), cell.vertex_count());
        let mut worst32 = 0f32;
        let mut worst64 = 0f64;
        for i in 0..cell.vertex_count() {
            let v = part.vertex(cell.vertex(i) as usize);
            let got = r.projected(i);
            // The crate's f32 pinhole (Pose::transform_point + Intrinsics::project).
            let want32 = K.project(p.transform_point(v));
            prop_assert_eq!(got.is_some(), want32.is_some());
            if let (Some(g), Some(w)) = (got, want32) {
                worst32 = worst32.max((g - w).abs().max_element());
                let (rx, ry) = reference(&K, &p, v).unwrap();
                worst64 = worst64.max((g.x as f64 - rx).abs().max((g.y as f64 - ry).abs()));
            }
        }
        prop_assert!(worst32 <= 1e-4, "f32 pinhole differs by {} px", worst32);
        // Against exact arithmetic, f32 itself limits the accuracy (an ulp at 640 is 6e-5 px).
        prop_assert!(worst64 <= 1e-3, "f64 pinhole differs by {} px", worst64);

        // Contour points, recomputed from the reference projection of each edge.
        let mut expect = Vec::new();
        let mut skipped = 0;
        for i in 0..cell.edge_count() {
            let (a, b) = cell.edge(i);
            let (pa, pb) = (r.projected(a as usize), r.projected(b as usize));
            let (Some(pa), Some(pb)) = (pa, pb) else { skipped += 1; continue };
            let m = 0.5 * (pa + pb);
            let d = pb - pa;
            if !(K.contains(m) && d.length_squared() > 1e-12) { skipped += 1; continue; }
            let nrm = Vec2::new(-d.y, d.x).normalize();
            expect.push((ContourPoint::new(m.x.round() as i16, m.y.round() as i16, nrm.x, nrm.y), m));
        }
        prop_assert_eq!(n.skipped, skipped);
        prop_assert_eq!(n.written, expect.len());
        for (g, (w, m)) in out[..n.written].iter().zip(&expect) {
            // The rasterizer rounds ties to even, `f32::round` away from zero: an exact .5 may differ by one.
            let tie = |v: f32| (v.fract().abs() - 0.5).abs() < 1e-3;
            prop_assert!(g.x == w.x || (tie(m.x) && (g.x - w.x).abs() == 1), "x {} vs {} at {}", g.x, w.x, m.x);
            prop_assert!(g.y == w.y || (tie(m.y) && (g.y - w.y).abs() == 1), "y {} vs {} at {}", g.y, w.y, m.y);
            prop_assert!((g.nx as i32 - w.nx as i32).abs() <= 1 && (g.ny as i32 - w.ny as i32).abs() <= 1, "{:?} vs {:?}", g, w);
            prop_assert!(g.x >= 0 && g.y >= 0 && (g.x as u32) < K.width && (g.y as u32) < K.height);
            let len = ((g.nx as f32).powi(2) + (g.ny as f32).powi(2)).sqrt();
            prop_assert!((len - 64.0).abs() <= 1.0, "normal length {}", len);
        }
    }
}

#[test]
fn a_mug_ahead_gives_a_full_contour_and_one_behind_gives_none() {
    let model = Model::from_bytes(blob()).unwrap();
    let mut r = Rasterizer::<512>::new();
    let mut out = [ContourPoint::default(); 512];
    let p = pose(0.3, -1.9, 0.0, 0.3, 0.0, 0.0);
    let n = r
        .rasterize(model.full(), model.table(), &p, &K, &mut out)
        .unwrap();
    assert!(n.written > 40 && n.skipped == 0 && n.dropped == 0, "{n:?}");
    // Behind the camera: every edge skipped.
    let behind = Pose::new(p.rotation, -p.translation);
    let n = r
        .rasterize(model.full(), model.table(), &behind, &K, &mut out)
        .unwrap();
    assert_eq!(n.written, 0);
    // A small output keeps what fits and counts the rest.
    let mut small = [ContourPoint::default(); 10];
    let n = r
        .rasterize(model.full(), model.table(), &p, &K, &mut small)
        .unwrap();
    assert_eq!((n.written, n.written + n.dropped > 40), (10, true));
    // Too little scratch for the cell is an error, not a panic.
    let mut tiny = Rasterizer::<4>::new();
    assert!(matches!(
        tiny.rasterize(model.full(), model.table(), &p, &K, &mut out),
        Err(RasterError::CellTooLarge { capacity: 4, .. })
    ));
    // A non-finite pose is an error.
    let bad = Pose::new(p.rotation, Vec3::new(f32::NAN, 0.0, 0.3));
    assert!(matches!(
        r.rasterize(model.full(), model.table(), &bad, &K, &mut out),
        Err(RasterError::BadPose(_))
    ));
}

#[test]
fn stereo_is_two_monocular_rasterizations() {
    let model = Model::from_bytes(blob()).unwrap();
    let rig = StereoRig::new_checked(
        K,
        Intrinsics { cx: 322.0, ..K },
        Pose::from_translation(Vec3::new(-0.06, 0.0, 0.0)),
        Vec3::new(0.0, -0.8, 0.6),
    )
    .unwrap();
    let p = pose(1.0, -2.1, 0.05, 0.25, 0.02, 0.01);
    let mut r = Rasterizer::<512>::new();
    let (mut l, mut rr) = (
        [ContourPoint::default(); 512],
        [ContourPoint::default(); 512],
    );
    let (nl, nr) = r
        .rasterize_stereo(model.full(), model.table(), &rig, &p, &mut l, &mut rr)
        .unwrap();
    let mut mono = [ContourPoint::default(); 512];
    let m = r
        .rasterize(
            model.full(),
            model.table(),
            &rig.right_from_left.compose(&p),
            &rig.right,
            &mut mono,
        )
        .unwrap();
    assert_eq!(nr, m);
    assert_eq!(&rr[..nr.written], &mono[..m.written]);
    let m = r
        .rasterize(model.full(), model.table(), &p, &rig.left, &mut mono)
        .unwrap();
    assert_eq!(&l[..nl.written], &mono[..m.written]);
    // Disparity: the right view's points sit left of the left view's (x smaller), ~fx·b/z.
    let mean =
        |pts: &[ContourPoint]| pts.iter().map(|p| p.x as f64).sum::<f64>() / pts.len() as f64;
    let disparity = mean(&l[..nl.written]) - mean(&rr[..nr.written]) + (322.0 - 319.5);
    let expected = 543.6 * 0.06 / 0.25;
    assert!(
        (disparity - expected).abs() < 0.15 * expected,
        "{disparity} vs {expected}"
    );
}
