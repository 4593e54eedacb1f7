//! CNS image and contour response, per kernel: `cns_vga_<kernel>` (µs per 640×480 image, peer
//! `imageproc_sobel` = imageproc's horizontal + vertical Sobel of the same image, limit
//! `memcpy_same_bytes` = copying the input and output bytes once) and `response_8x8_<kernel>` /
//! `response_16x16_<kernel>` (ns per contour point per 8×8 block of shifts; a 16×16 block counts
//! as four).
//!
//! The workload (a textured VGA scene with a bright elliptic "cup" and its ~300-point contour)
//! is public so the criterion bench in `cli/benches/cns.rs` measures the same thing.

use std::hint::black_box;

use grab_core::image::GrayImage;
use grab_core::vision::cns::{compute_cns_with, CnsConfig, CnsImage};
use grab_core::vision::contour::ContourPoint;
use grab_core::vision::kernels::Kernel;
use grab_core::vision::response::{
    response_16x16_prepared_with, response_16x16_with, response_8x8_prepared_with,
    response_8x8_with, PreparedContour,
};

use super::{time, time_interleaved, Bench};

/// VGA width.
pub const VGA_W: usize = 640;
/// VGA height.
pub const VGA_H: usize = 480;
/// Centre and radii of the cup ellipse in the scene.
const CUP: (f32, f32, f32, f32) = (320.0, 260.0, 70.0, 90.0);

/// A deterministic VGA scene: a shaded, noisy background with a bright ellipse (the "cup").
pub fn vga_scene() -> Vec<u8> {
    let (cx, cy, a, b) = CUP;
    let mut z = 0x2545_F491_4F6C_DD1Du64;
    let mut px = Vec::with_capacity(VGA_W * VGA_H);
    for y in 0..VGA_H {
        for x in 0..VGA_W {
            z ^= z << 13;
            z ^= z >> 7;
            z ^= z << 17;
            let noise = (z % 17) as f32 - 8.0;
            let (u, v) = ((x as f32 - cx) / a, (y as f32 - cy) / b);
            let base = if u * u + v * v <= 1.0 {
                200.0
            } else {
                60.0 + 60.0 * (x as f32 / VGA_W as f32) + 20.0 * ((y / 40) % 2) as f32
            };
            px.push((base + noise).clamp(0.0, 255.0) as u8);
        }
    }
    px
}

/// The cup's outline as `n` contour points with outward normals, shifted by `(-4, -4)` so the
/// true position is at shift (4, 4) of a block at origin (0, 0).
pub fn cup_contour(n: usize) -> Vec<ContourPoint> {
    let (cx, cy, a, b) = CUP;
    (0..n)
        .map(|i| {
            let t = i as f32 / n as f32 * std::f32::consts::TAU;
            let (c, s) = (t.cos(), t.sin());
            let (nx, ny) = (c / a, s / b);
            let len = (nx * nx + ny * ny).sqrt();
            ContourPoint::new(
                (cx + a * c).round() as i16 - 4,
                (cy + b * s).round() as i16 - 4,
                nx / len,
                ny / len,
            )
        })
        .collect()
}

/// Number of contour points of the response benchmark.
pub const CONTOUR_POINTS: usize = 300;

/// Register the CNS and response stages.
pub fn register(b: &mut Bench) {
    let kernels = Kernel::available();
    let img_px = vga_scene();
    let img = GrayImage::new_checked(&img_px, VGA_W, VGA_H, VGA_W).expect("VGA scene");
    let config = CnsConfig::default();
    let mut out = vec![0u8; 2 * VGA_W * VGA_H];

    if kernels
        .iter()
        .any(|k| b.wants(&format!("cns_vga_{}", k.name())))
    {
        let peer_img =
            imageproc::image::GrayImage::from_raw(VGA_W as u32, VGA_H as u32, img_px.clone())
                .expect("VGA buffer");
        // The limit copies input and output bytes once (its own buffers: the kernel writes `out`
        // meanwhile).
        let out_bytes = out.clone();
        let (mut in_copy, mut out_copy) = (vec![0u8; img_px.len()], vec![0u8; out.len()]);
        for &k in &kernels {
            let name = format!("cns_vga_{}", k.name());
            if !b.wants(&name) {
                continue;
            }
            // The kernel, its peer and its limit in alternation (see `time_interleaved`).
            let [t, peer, limit] = time_interleaved(
                b.budget_ms,
                [
                    &mut || {
                        let _ = black_box(compute_cns_with(k, black_box(&img), &config, &mut out));
                    },
                    &mut || {
                        let gx = imageproc::gradients::horizontal_sobel(black_box(&peer_img));
                        let gy = imageproc::gradients::vertical_sobel(black_box(&peer_img));
                        black_box((gx, gy));
                    },
                    &mut || {
                        in_copy.copy_from_slice(black_box(&img_px));
                        out_copy.copy_from_slice(black_box(&out_bytes));
                        black_box((&in_copy, &out_copy));
                    },
                ],
            );
            b.push_us(&name, t)
                .peer("imageproc_sobel", peer.us().0)
                .limit("memcpy_same_bytes", limit.us().0)
                .extra("bytes_in_out", (img_px.len() + out.len()) as u64);
        }
    }

    let wants_response = kernels.iter().any(|k| {
        b.wants(&format!("response_8x8_{}", k.name()))
            || b.wants(&format!("response_16x16_{}", k.name()))
    });
    if !wants_response {
        return;
    }
    let cns_bytes = {
        let cns = compute_cns_with(Kernel::best(), &img, &config, &mut out).expect("VGA CNS");
        cns.data().to_vec()
    };
    let cns = CnsImage::new_checked(&cns_bytes, VGA_W, VGA_H).expect("VGA CNS view");
    let contour = cup_contour(CONTOUR_POINTS);
    let prepared =
        PreparedContour::<CONTOUR_POINTS>::new(&contour, VGA_W).expect("contour capacity");
    let n = contour.len() as f64;
    for &k in &kernels {
        // The figure is the prepared contour (the search evaluates each contour at many
        // origins); the one-shot call, which prepares the points each time, goes in `extra`.
        let name = format!("response_8x8_{}", k.name());
        if b.wants(&name) {
            let t = time(b.budget_ms, || {
                let _ = black_box(response_8x8_prepared_with(
                    k,
                    black_box(&cns),
                    &prepared,
                    (0, 0),
                ));
            });
            let once = time(b.budget_ms, || {
                let _ = black_box(response_8x8_with(k, black_box(&cns), &contour, (0, 0)));
            });
            let best = response_8x8_with(k, &cns, &contour, (0, 0)).expect("contour length");
            b.push(&name, "ns", t.median_ns / n, t.p90_ns / n)
                .extra("points", contour.len() as u64)
                .extra("unprepared_ns_per_point", once.median_ns / n)
                .extra("response_at_true_shift", best[4][4] as f64);
        }
        let name = format!("response_16x16_{}", k.name());
        if b.wants(&name) {
            let t = time(b.budget_ms, || {
                let _ = black_box(response_16x16_prepared_with(
                    k,
                    black_box(&cns),
                    &prepared,
                    (0, 0),
                ));
            });
            let once = time(b.budget_ms, || {
                let _ = black_box(response_16x16_with(k, black_box(&cns), &contour, (0, 0)));
            });
            b.push(&name, "ns", t.median_ns / n / 4.0, t.p90_ns / n / 4.0)
                .extra("points", contour.len() as u64)
                .extra("ns_per_point_per_16x16_block", t.median_ns / n)
                .extra("unprepared_ns_per_point_per_8x8", once.median_ns / n / 4.0);
        }
    }
}
