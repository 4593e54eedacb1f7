//! The model blob reader (`grab model info`, `grab detect --model X.model`, the zero-copy view
//! the core's detector reads every frame): `Model::from_bytes` on the bytes as given, and on a
//! copy with length and CRC-32 fixed so that mutations reach the checks behind the checksum.
//! A blob that validates has every index in range (faces, edges, cells, cell edges, labels),
//! finite vertices, cell blocks equal to the indexed vertices; `grab model info` summarises it
//! and the rasterizer draws it from several views.
#![no_main]

use glam::Vec3;
use grab_cli::cmd::model::model_json;
use grab_core::model::blob::{MeshPart, Model, BLOCK, NO_FACE};
use grab_core::model::raster::Rasterizer;
use grab_core::vision::contour::ContourPoint;
use grab_fuzz::fix_model_blob;
use grab_hal_mock::render::{look_along, nao_rig};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let as_given = Model::from_bytes(data);
    if let Some(fixed) = fix_model_blob(data) {
        if let Ok(m) = Model::from_bytes(&fixed) {
            check(&m);
        }
        if as_given.is_ok() {
            assert_eq!(
                fixed, data,
                "a blob that validates has its own length and CRC"
            );
        }
    }
    if let Ok(m) = as_given {
        check(&m);
    }
});

fn check(m: &Model<'_>) {
    assert!(m.up().is_finite() && (m.up().length() - 1.0).abs() < 1e-3);
    assert_eq!(m.label_names().count(), m.label_count());
    for part in [m.full(), m.proxy()] {
        check_part(part, m.table().cell_count(), m.label_count());
    }
    let info = model_json(m);
    assert!(serde_json::to_string(&info).is_ok());

    // The per-frame reader: rasterize both parts from views around the table centre.
    let k = nao_rig(Vec3::Z).left;
    let mut r = Box::new(Rasterizer::<4096>::new());
    let mut out = vec![ContourPoint::default(); 2048];
    let centre = m.table().centre();
    for (i, fwd) in [Vec3::X, -Vec3::Y, Vec3::new(0.3, 0.8, -0.5), -Vec3::Z]
        .into_iter()
        .enumerate()
    {
        let fwd = fwd.normalize();
        let cam = look_along(centre - fwd * (0.2 + 0.1 * i as f32), fwd, 0.3 * i as f32);
        for part in [m.full(), m.proxy()] {
            if let Ok(c) = r.rasterize(part, m.table(), &cam, &k, &mut out) {
                assert!(c.written <= out.len());
                assert!(c.cell < m.table().cell_count());
            }
        }
    }
}

fn check_part(p: &MeshPart<'_>, cells: usize, labels: usize) {
    let (nv, nf) = (p.vertex_count(), p.face_count());
    let h = *p.header();
    assert!(nv <= u16::MAX as usize && nf <= u16::MAX as usize);
    for i in 0..nv {
        assert!(p.vertex(i).is_finite());
    }
    for i in 0..nf {
        let f = p.face(i);
        assert!(f.vertices.iter().all(|&v| (v as usize) < nv));
        assert!((f.label as usize) < labels.max(1));
    }
    for i in 0..p.edge_count() {
        let e = p.edge(i);
        assert!(e.vertices.iter().all(|&v| (v as usize) < nv));
        assert!((e.faces[0] as usize) < nf);
        assert!(e.faces[1] == NO_FACE || (e.faces[1] as usize) < nf);
    }
    assert_eq!(p.cell_count(), cells);
    let (mut tv, mut te) = (0usize, 0usize);
    for c in 0..cells {
        let cell = p.cell(c);
        let n = cell.vertex_count();
        assert_eq!(n % BLOCK, 0);
        assert!(n <= h.max_cell_vertices as usize);
        assert!(cell.edge_count() <= h.max_cell_edges as usize);
        assert_eq!(cell.vertex_blocks().count() * BLOCK, n);
        for i in 0..n {
            let v = cell.vertex(i) as usize;
            assert!(v < nv);
            assert_eq!(
                cell.position(i).to_array().map(f32::to_bits),
                p.vertex(v).to_array().map(f32::to_bits)
            );
        }
        for i in 0..cell.edge_count() {
            let (a, b) = cell.edge(i);
            assert!((a as usize) < n && (b as usize) < n);
            let (va, vb) = cell.edge_vertices(i);
            assert!((va as usize) < nv && (vb as usize) < nv);
        }
        tv += n;
        te += cell.edge_count();
    }
    assert_eq!(tv, h.cell_vertex_total as usize);
    assert_eq!(te, h.cell_edge_total as usize);
    // Past the end: empty, not a panic.
    assert_eq!(p.cell(cells).vertex_count(), 0);
}
