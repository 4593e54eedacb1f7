//! Zero allocation, proven, for the vision per-frame functions: the CNS image (whole and by
//! regions) and the contour responses (one-shot, prepared, stereo) run under a counting global
//! allocator and must not allocate once, with every kernel this CPU has.

use grab_core::image::GrayImage;
use grab_core::vision::cns::{compute_cns_rects_with, compute_cns_with, CnsConfig, CnsImage, Rect};
use grab_core::vision::contour::ContourPoint;
use grab_core::vision::kernels::Kernel;
use grab_core::vision::response::{
    response_16x16_prepared_with, response_16x16_with, response_8x8_prepared_with,
    response_8x8_with, stereo_response_16x16_with, stereo_response_8x8_with, PreparedContour, View,
};
use grab_tests::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

const W: usize = 640;
const H: usize = 480;

/// The counter itself works in this binary.
#[test]
fn the_counter_sees_a_vec() {
    let (v, n) = count_allocations(|| vec![1u8; 100]);
    assert_eq!(v.len(), 100);
    assert!(n >= 1);
}

#[test]
fn cns_and_responses_do_not_allocate() {
    let pixels: Vec<u8> = (0..W * H).map(|i| ((i % W) ^ (i / W * 3)) as u8).collect();
    let mut cns_buf = vec![0u8; 2 * W * H];
    let contour: Vec<ContourPoint> = (0..300)
        .map(|i| {
            let t = i as f32 * 0.021;
            ContourPoint::new(
                (320.0 + 80.0 * t.cos()) as i16,
                (240.0 + 90.0 * t.sin()) as i16,
                t.cos(),
                t.sin(),
            )
        })
        .collect();
    // Near the border too, so the point-by-point path runs.
    let edge: Vec<ContourPoint> = (0..50)
        .map(|i| ContourPoint::new(i * 13, 2, 0.0, 1.0))
        .collect();
    let img = GrayImage::new_checked(&pixels, W, H, W).unwrap();
    let config = CnsConfig::default();
    for kernel in Kernel::available() {
        let (r, n) = count_allocations(|| {
            compute_cns_with(kernel, &img, &config, &mut cns_buf).map(|_| ())?;
            compute_cns_rects_with(
                kernel,
                &img,
                &config,
                &[Rect::new(100, 50, 64, 48), Rect::new(600, 400, 100, 100)],
                &mut cns_buf,
            )
        });
        r.unwrap();
        assert_eq!(n, 0, "{kernel:?}: CNS allocated {n} times");

        let cns = CnsImage::new_checked(&cns_buf, W, H).unwrap();
        let (r, n) = count_allocations(|| {
            let prepared = PreparedContour::<512>::new(&contour, W)?;
            let mut acc = 0.0f32;
            for origin in [(-4, -4), (0, 0), (-330, 0)] {
                acc += response_8x8_with(kernel, &cns, &contour, origin)?[3][3];
                acc += response_16x16_with(kernel, &cns, &edge, origin)?[3][3];
                acc += response_8x8_prepared_with(kernel, &cns, &prepared, origin)?[0][0];
                acc += response_16x16_prepared_with(kernel, &cns, &prepared, origin)?[0][0];
                let l = View {
                    cns: &cns,
                    contour: &contour,
                    origin,
                };
                let r = View {
                    cns: &cns,
                    contour: &edge,
                    origin,
                };
                acc += stereo_response_8x8_with(kernel, l, r)?[1][1];
                acc += stereo_response_16x16_with(kernel, l, r)?[1][1];
            }
            Ok::<f32, grab_core::vision::response::ResponseError>(acc)
        });
        assert!(r.unwrap().is_finite());
        assert_eq!(n, 0, "{kernel:?}: responses allocated {n} times");
    }
}
