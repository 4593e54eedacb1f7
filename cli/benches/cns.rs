//! Criterion benchmarks of the CNS image and the contour response, per available kernel, on the
//! same workload as `grab bench` (`grab_cli::bench::cns`), with imageproc's Sobel as the peer.
//! Run: `cargo bench -p grab-cli --bench cns`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use grab_cli::bench::cns::{cup_contour, vga_scene, CONTOUR_POINTS, VGA_H, VGA_W};
use grab_core::image::GrayImage;
use grab_core::vision::cns::{compute_cns_with, CnsConfig, CnsImage};
use grab_core::vision::kernels::Kernel;
use grab_core::vision::response::{
    response_16x16_prepared_with, response_8x8_prepared_with, response_8x8_with, PreparedContour,
};

fn cns(c: &mut Criterion) {
    let px = vga_scene();
    let img = GrayImage::new_checked(&px, VGA_W, VGA_H, VGA_W).expect("VGA scene");
    let config = CnsConfig::default();
    let mut out = vec![0u8; 2 * VGA_W * VGA_H];
    let mut g = c.benchmark_group("cns_vga");
    g.throughput(Throughput::Elements((VGA_W * VGA_H) as u64));
    for k in Kernel::available() {
        g.bench_function(k.name(), |b| {
            b.iter(|| {
                let _ = black_box(compute_cns_with(k, black_box(&img), &config, &mut out));
            })
        });
    }
    let peer = imageproc::image::GrayImage::from_raw(VGA_W as u32, VGA_H as u32, px.clone())
        .expect("VGA buffer");
    g.bench_function("imageproc_sobel", |b| {
        b.iter(|| {
            let gx = imageproc::gradients::horizontal_sobel(black_box(&peer));
            let gy = imageproc::gradients::vertical_sobel(black_box(&peer));
            black_box((gx, gy))
        })
    });
    let (mut a, mut o) = (vec![0u8; px.len()], vec![0u8; out.len()]);
    let src_out = out.clone();
    g.bench_function("memcpy_same_bytes", |b| {
        b.iter(|| {
            a.copy_from_slice(black_box(&px));
            o.copy_from_slice(black_box(&src_out));
            black_box((&a, &o));
        })
    });
    g.finish();
}

fn response(c: &mut Criterion) {
    let px = vga_scene();
    let img = GrayImage::new_checked(&px, VGA_W, VGA_H, VGA_W).expect("VGA scene");
    let mut buf = vec![0u8; 2 * VGA_W * VGA_H];
    compute_cns_with(Kernel::best(), &img, &CnsConfig::default(), &mut buf).expect("CNS");
    let cns = CnsImage::new_checked(&buf, VGA_W, VGA_H).expect("CNS view");
    let contour = cup_contour(CONTOUR_POINTS);
    let prepared = PreparedContour::<CONTOUR_POINTS>::new(&contour, VGA_W).expect("capacity");
    let mut g = c.benchmark_group("response");
    // Elements = contour points × 8×8 blocks, so criterion's time per element is the figure of
    // `grab bench` (the prepared contour; `8x8_unprepared_*` prepares it in every call).
    for k in Kernel::available() {
        g.throughput(Throughput::Elements(contour.len() as u64));
        g.bench_function(format!("8x8_{}", k.name()), |b| {
            b.iter(|| {
                black_box(response_8x8_prepared_with(
                    k,
                    black_box(&cns),
                    &prepared,
                    (0, 0),
                ))
            })
        });
        g.bench_function(format!("8x8_unprepared_{}", k.name()), |b| {
            b.iter(|| black_box(response_8x8_with(k, black_box(&cns), &contour, (0, 0))))
        });
        g.throughput(Throughput::Elements(4 * contour.len() as u64));
        g.bench_function(format!("16x16_{}", k.name()), |b| {
            b.iter(|| {
                black_box(response_16x16_prepared_with(
                    k,
                    black_box(&cns),
                    &prepared,
                    (0, 0),
                ))
            })
        });
    }
    g.finish();
}

criterion_group!(benches, cns, response);
criterion_main!(benches);
