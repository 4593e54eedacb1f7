//! Model stages: contour rasterization per pose per camera (paper: 28 µs on its Atom; target
//! ≤ 1 µs), against the paper's per-pose scan over all edges (the peer, without table or
//! occlusion) and a pass that only reads the cell's bytes (the limit); and the occlusion-aware
//! edge-table build of our mug against the same build without occlusion.

use std::hint::black_box;

use glam::{Mat3, Vec2, Vec3};
use grab_core::geometry::{Intrinsics, Pose};
use grab_core::model::blob::{MeshPart, Model};
use grab_core::model::raster::{camera_in_model, is_contour_edge, Rasterizer};
use grab_core::model::table::ViewTable;
use grab_core::vision::contour::ContourPoint;

use super::{time, Bench};
use crate::model_build::{build_cells, build_model, view_table, weld, BuildOptions};

/// 64 poses of the mug 0.15–0.40 m in front of the camera, looking down 15–55°, any yaw.
fn poses(centre: Vec3) -> Vec<Pose> {
    let mut rng = grab_hal_mock::rng::Rng::new(17);
    (0..64)
        .map(|_| {
            let down = rng.uniform(15.0, 55.0).to_radians() as f32;
            let yaw = rng.uniform(0.0, std::f64::consts::TAU) as f32;
            let d = rng.uniform(0.15, 0.40) as f32;
            // Camera x right, y down, z forward; the mug's z axis points up (−y) tilted by `down`.
            let rot = Mat3::from_rotation_x(-std::f32::consts::FRAC_PI_2 - down)
                * Mat3::from_rotation_z(yaw);
            let shift = Vec3::new(
                rng.uniform(-0.05, 0.05) as f32,
                rng.uniform(-0.03, 0.03) as f32,
                d,
            );
            Pose::new(rot, shift - rot * centre)
        })
        .collect()
}

/// The paper's rasterization without a table: test every edge's faces, project its vertices.
fn scan_all_edges(
    part: &MeshPart<'_>,
    pose: &Pose,
    k: &Intrinsics,
    out: &mut [ContourPoint],
) -> usize {
    let cam = camera_in_model(pose);
    let mut n = 0;
    for e in 0..part.edge_count() {
        if !is_contour_edge(part, e, cam) {
            continue;
        }
        let ed = part.edge(e);
        let pa = k.project(pose.transform_point(part.vertex(ed.vertices[0] as usize)));
        let pb = k.project(pose.transform_point(part.vertex(ed.vertices[1] as usize)));
        if let (Some(a), Some(b)) = (pa, pb) {
            let m: Vec2 = 0.5 * (a + b);
            let d = (b - a).normalize_or_zero();
            if k.contains(m) && n < out.len() {
                out[n] = ContourPoint::new(m.x.round() as i16, m.y.round() as i16, -d.y, d.x);
                n += 1;
            }
        }
    }
    n
}

/// Read every byte the rasterizer needs for a cell (its vertex blocks and edges), once.
fn read_cell(part: &MeshPart<'_>, table: &ViewTable, pose: &Pose) -> f32 {
    let cell = part.cell(table.cell_of(camera_in_model(pose)).unwrap_or(0));
    let mut acc = [0.0f32; 4];
    for [xs, ys, zs] in cell.vertex_blocks() {
        for l in 0..4 {
            acc[l] += xs[l] + ys[l] + zs[l];
        }
    }
    let mut e = 0u16;
    for i in 0..cell.edge_count() {
        let (a, b) = cell.edge(i);
        e ^= a ^ b;
    }
    acc.iter().sum::<f32>() + e as f32
}

/// Register the model stages.
pub fn register(b: &mut Bench) {
    let names = [
        "raster_mug_per_camera",
        "raster_proxy_per_camera",
        "model_table_build_mug",
    ];
    if !names.iter().any(|n| b.wants(n)) {
        return;
    }
    let mug = grab_hal_mock::mug::mug();
    let built = build_model(&mug, &BuildOptions::default()).expect("the mug builds");
    let model = Model::from_bytes(&built.blob).expect("valid blob");
    let k = grab_hal_mock::render::nao_rig(Vec3::Z).left;
    let ps = poses(model.table().centre());
    let mut raster = Box::new(Rasterizer::<1024>::new());
    let mut out = vec![ContourPoint::default(); 1024];
    for (name, part) in [
        ("raster_mug_per_camera", model.full()),
        ("raster_proxy_per_camera", model.proxy()),
    ] {
        if !b.wants(name) {
            continue;
        }
        let mut i = 0;
        let mut points = 0usize;
        let mut calls = 0usize;
        let t = time(b.budget_ms, || {
            let n = raster
                .rasterize(part, model.table(), &ps[i % ps.len()], &k, &mut out)
                .map(|c| c.written)
                .unwrap_or(0);
            points += n;
            calls += 1;
            black_box(&out);
            i += 1;
        });
        let mut j = 0;
        let peer = time(b.budget_ms, || {
            black_box(scan_all_edges(part, &ps[j % ps.len()], &k, &mut out));
            j += 1;
        });
        let mut l = 0;
        let limit = time(b.budget_ms, || {
            black_box(read_cell(part, model.table(), &ps[l % ps.len()]));
            l += 1;
        });
        b.push_ns(name, t)
            .peer("paper_scan_all_edges", peer.median_ns)
            .limit("read_cell_bytes", limit.median_ns)
            .extra("points_per_call", points as f64 / calls.max(1) as f64)
            .extra("edges", part.edge_count() as u64)
            .extra(
                "simd",
                "glam Vec4 + sqrtps (SSE2 on x86, scalar fallback elsewhere); cell vertex blocks",
            );
    }
    if b.wants("model_table_build_mug") {
        let opts = BuildOptions::default();
        let (part, _) = weld(&mug).expect("welds");
        let table = view_table(&opts, built.table.centre()).expect("table");
        let t = time(b.budget_ms, || {
            let mut p = part.clone();
            build_cells(&mut p, &table, true);
            black_box(&p.cells);
        });
        let peer = time(b.budget_ms, || {
            let mut p = part.clone();
            build_cells(&mut p, &table, false);
            black_box(&p.cells);
        });
        b.push_us("model_table_build_mug", t)
            .peer("table_build_without_occlusion", peer.median_ns * 1e-3)
            .extra("cells", table.cell_count() as u64)
            .extra("faces", part.faces.len() as u64);
    }
}
