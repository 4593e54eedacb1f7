//! End-to-end checks of the vision kernels on camera-sized images: every available kernel gives
//! the scalar reference's bytes and responses on a VGA-like image with odd dimensions (tails of
//! every vector width), tracking regions reproduce the whole image, and a contour placed on a
//! rendered object scores higher at its true shift than anywhere else in the block.
//!
//! (Which kernels run depends on the build: compile-time `target_feature`s, plus run-time
//! detection when grab-core's `std` feature is on, as in a workspace build with grab-cli.)

use grab_core::image::GrayImage;
use grab_core::vision::cns::{compute_cns_rects_with, compute_cns_with, CnsConfig, CnsImage, Rect};
use grab_core::vision::contour::ContourPoint;
use grab_core::vision::kernels::Kernel;
use grab_core::vision::response::{response_16x16_with, response_8x8_with};

const W: usize = 641;
const H: usize = 479;
const CENTRE: (f32, f32, f32, f32) = (300.0, 250.0, 60.0, 85.0);

/// A dark, noisy, shaded scene with a bright ellipse.
fn scene() -> Vec<u8> {
    let (cx, cy, a, b) = CENTRE;
    let mut z = 0x9E37_79B9_7F4A_7C15u64;
    (0..W * H)
        .map(|i| {
            let (x, y) = ((i % W) as f32, (i / W) as f32);
            z ^= z << 13;
            z ^= z >> 7;
            z ^= z << 17;
            let (u, v) = ((x - cx) / a, (y - cy) / b);
            let base = if u * u + v * v <= 1.0 {
                190.0
            } else {
                50.0 + 0.1 * x
            };
            (base + (z % 23) as f32 - 11.0).clamp(0.0, 255.0) as u8
        })
        .collect()
}

fn ellipse_contour(n: usize, shift: (i16, i16)) -> Vec<ContourPoint> {
    let (cx, cy, a, b) = CENTRE;
    (0..n)
        .map(|i| {
            let t = i as f32 / n as f32 * std::f32::consts::TAU;
            let (nx, ny) = (t.cos() / a, t.sin() / b);
            let l = (nx * nx + ny * ny).sqrt();
            ContourPoint::new(
                (cx + a * t.cos()).round() as i16 + shift.0,
                (cy + b * t.sin()).round() as i16 + shift.1,
                nx / l,
                ny / l,
            )
        })
        .collect()
}

#[test]
fn kernels_agree_on_a_camera_image_and_the_true_shift_wins() {
    let px = scene();
    let img = GrayImage::new_checked(&px, W, H, W).unwrap();
    let config = CnsConfig::default();
    let mut want = vec![0u8; 2 * W * H];
    compute_cns_with(Kernel::Scalar, &img, &config, &mut want).unwrap();
    let cns = CnsImage::new_checked(&want, W, H).unwrap();
    let contour = ellipse_contour(400, (-5, -3));
    let r8 = response_8x8_with(Kernel::Scalar, &cns, &contour, (0, 0)).unwrap();
    let r16 = response_16x16_with(Kernel::Scalar, &cns, &contour, (-3, -6)).unwrap();

    // The contour was moved by (−5, −3): shift (5, 3) puts it back.
    let best = (0..64)
        .max_by(|&a, &b| r8[a / 8][a % 8].total_cmp(&r8[b / 8][b % 8]))
        .unwrap();
    assert_eq!((best % 8, best / 8), (5, 3), "{r8:?}");
    assert!(r8[3][5] > 0.4, "{}", r8[3][5]);
    assert!(r8[0][0] < r8[3][5] / 2.0);

    let mut got = vec![0u8; 2 * W * H];
    for k in Kernel::available() {
        got.fill(0);
        compute_cns_with(k, &img, &config, &mut got).unwrap();
        assert!(
            got == want,
            "{k:?}: CNS bytes differ from the scalar reference"
        );
        got.fill(7);
        let tiles: Vec<Rect> = (0..H.div_ceil(48))
            .flat_map(|j| (0..W.div_ceil(64)).map(move |i| Rect::new(64 * i, 48 * j, 64, 48)))
            .collect();
        compute_cns_rects_with(k, &img, &config, &tiles, &mut got).unwrap();
        assert!(got == want, "{k:?}: tiled CNS differs from the whole image");
        assert_eq!(
            response_8x8_with(k, &cns, &contour, (0, 0)).unwrap(),
            r8,
            "{k:?}"
        );
        assert_eq!(
            response_16x16_with(k, &cns, &contour, (-3, -6)).unwrap(),
            r16,
            "{k:?}"
        );
    }
}
