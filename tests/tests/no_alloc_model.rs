//! Zero allocation, proven for the model's per-frame functions: blob validation, cell lookup,
//! mono and stereo rasterization.

use glam::{Mat3, Vec3};
use grab_cli::model_build::{build_model, BuildOptions};
use grab_core::geometry::{Intrinsics, Pose, StereoRig};
use grab_core::model::blob::Model;
use grab_core::model::raster::Rasterizer;
use grab_core::vision::contour::ContourPoint;
use grab_tests::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn the_counter_sees_a_vec() {
    let (v, n) = count_allocations(|| vec![1u8; 100]);
    assert_eq!(v.len(), 100);
    assert!(n >= 1);
}

#[test]
fn rasterization_does_not_allocate() {
    let opts = BuildOptions {
        bins: 4,
        shells: 2,
        ..BuildOptions::default()
    };
    let blob = build_model(&grab_hal_mock::mug::mug(), &opts).unwrap().blob;
    let k = Intrinsics {
        width: 640,
        height: 480,
        fx: 543.6,
        fy: 543.6,
        cx: 319.5,
        cy: 239.5,
    };
    let rig = StereoRig::new_checked(
        k,
        k,
        Pose::from_translation(Vec3::new(-0.06, 0.0, 0.0)),
        Vec3::new(0.0, -0.8, 0.6),
    )
    .unwrap();
    let mut raster = Box::new(Rasterizer::<1024>::new());
    let mut left = vec![ContourPoint::default(); 1024];
    let mut right = vec![ContourPoint::default(); 1024];
    let (total, n) = count_allocations(|| {
        let model = Model::from_bytes(&blob).unwrap();
        let mut total = 0;
        for i in 0..200 {
            let yaw = i as f32 * 0.1;
            let rot = Mat3::from_rotation_x(-2.0) * Mat3::from_rotation_z(yaw);
            let pose = Pose::new(
                rot,
                Vec3::new(0.0, 0.0, 0.3) - rot * Vec3::new(0.0, 0.0, 0.05),
            );
            let (l, r) = raster
                .rasterize_stereo(
                    model.full(),
                    model.table(),
                    &rig,
                    &pose,
                    &mut left,
                    &mut right,
                )
                .unwrap();
            let p = raster
                .rasterize(model.proxy(), model.table(), &pose, &k, &mut left)
                .unwrap();
            total += l.written + r.written + p.written;
        }
        total
    });
    assert!(
        total > 200 * 100,
        "rasterization produced only {total} points"
    );
    assert_eq!(n, 0, "the model code allocated {n} times");
}
