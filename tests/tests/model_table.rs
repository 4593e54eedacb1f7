//! The occlusion-aware contour-edge table against brute force: for random views, the table cell's
//! edges are exactly the edges that the paper's rule selects from the cell's camera and that an
//! independent (no BVH) ray caster finds unoccluded.

use std::collections::BTreeSet;
use std::sync::OnceLock;

use glam::{DVec3, Vec3};
use grab_cli::model_build::{build_model, BuildOptions, Built, T_MIN};
use grab_core::model::blob::{MeshPart, Model, NO_FACE};
use grab_core::model::raster::is_contour_edge;
use proptest::prelude::*;

/// The mug with a coarse table (fast to build in debug test builds).
fn mug() -> &'static Built {
    static B: OnceLock<Built> = OnceLock::new();
    B.get_or_init(|| {
        let opts = BuildOptions {
            bins: 5,
            shells: 2,
            ..BuildOptions::default()
        };
        build_model(&grab_hal_mock::mug::mug(), &opts).unwrap()
    })
}

fn tri(part: &MeshPart<'_>, f: usize) -> [DVec3; 3] {
    part.face(f)
        .vertices
        .map(|v| part.vertex(v as usize).as_dvec3())
}

/// Möller–Trumbore over every face: the reference ray caster.
fn occluded_naive(part: &MeshPart<'_>, from: DVec3, to: DVec3, skip: [u16; 2]) -> bool {
    let d = to - from;
    (0..part.face_count()).any(|f| {
        if skip.contains(&(f as u16)) {
            return false;
        }
        let t = tri(part, f);
        let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
        let p = d.cross(e2);
        let det = e1.dot(p);
        if det.abs() < 1e-18 {
            return false;
        }
        let s = from - t[0];
        let u = s.dot(p) / det;
        let q = s.cross(e1);
        let v = d.dot(q) / det;
        let tt = e2.dot(q) / det;
        (0.0..=1.0).contains(&u) && v >= 0.0 && u + v <= 1.0 && tt > T_MIN && tt < 1.0
    })
}

type EdgeSet = BTreeSet<(u16, u16)>;

fn key(a: u16, b: u16) -> (u16, u16) {
    (a.min(b), a.max(b))
}

/// (table edges, brute-force unoccluded contour edges, brute-force occluded contour edges).
fn compare(part: &MeshPart<'_>, model: &Model<'_>, cam: Vec3) -> (EdgeSet, EdgeSet, usize) {
    let cell_idx = model.table().cell_of(cam).unwrap();
    let rep = model.table().cell_camera(cell_idx);
    let cell = part.cell(cell_idx);
    let table: BTreeSet<_> = (0..cell.edge_count())
        .map(|i| {
            let (a, b) = cell.edge_vertices(i);
            key(a, b)
        })
        .collect();
    assert_eq!(table.len(), cell.edge_count(), "no edge listed twice");
    let mut visible = BTreeSet::new();
    let mut hidden = 0;
    for e in 0..part.edge_count() {
        if !is_contour_edge(part, e, rep) {
            continue;
        }
        let edge = part.edge(e);
        let m = 0.5
            * (part.vertex(edge.vertices[0] as usize) + part.vertex(edge.vertices[1] as usize))
                .as_dvec3();
        let skip = [
            edge.faces[0],
            if edge.faces[1] == NO_FACE {
                u16::MAX
            } else {
                edge.faces[1]
            },
        ];
        if occluded_naive(part, m, rep.as_dvec3(), skip) {
            hidden += 1;
        } else {
            visible.insert(key(edge.vertices[0], edge.vertices[1]));
        }
    }
    (table, visible, hidden)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn table_equals_brute_force_with_ray_casting(
        az in 0.0f32..std::f32::consts::TAU, el in -1.4f32..1.4, dist in 0.15f32..0.45, proxy in proptest::bool::ANY,
    ) {
        let b = mug();
        let model = Model::from_bytes(&b.blob).unwrap();
        let part = if proxy { model.proxy() } else { model.full() };
        let cam = model.table().centre() + dist * Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let (table, visible, _) = compare(part, &model, cam);
        prop_assert_eq!(table, visible);
    }
}

#[test]
fn every_cell_matches_and_occlusion_removes_many_edges() {
    let b = mug();
    let model = Model::from_bytes(&b.blob).unwrap();
    let mut hidden_total = 0;
    for cell in 0..model.table().cell_count() {
        let cam = model.table().cell_camera(cell);
        let (table, visible, hidden) = compare(model.full(), &model, cam);
        assert_eq!(table, visible, "cell {cell}");
        hidden_total += hidden;
    }
    // The handle behind the body, the inner wall behind the outer one: occlusion matters.
    eprintln!("occluded contour edges over all cells: {hidden_total}");
    assert!(
        hidden_total > 1000,
        "only {hidden_total} occluded contour edges in all cells"
    );
}

#[test]
fn the_table_matches_the_true_view_closely_inside_a_cell() {
    // At a random camera (not the cell's representative), the cell's edges should still be most
    // of the true contour edges: cells are small enough.
    let b = build_model(&grab_hal_mock::mug::mug(), &BuildOptions::default()).unwrap();
    let model = Model::from_bytes(&b.blob).unwrap();
    let mut rng = grab_hal_mock::rng::Rng::new(5);
    let (mut inter, mut union) = (0usize, 0usize);
    for _ in 0..40 {
        let az = rng.uniform(0.0, std::f64::consts::TAU) as f32;
        let el = rng.uniform(0.2, 1.0) as f32;
        let d = rng.uniform(0.16, 0.44) as f32;
        let cam = model.table().centre()
            + d * Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let part = model.full();
        let cell = part.cell(model.table().cell_of(cam).unwrap());
        let table: BTreeSet<_> = (0..cell.edge_count())
            .map(|i| {
                let (a, b) = cell.edge_vertices(i);
                key(a, b)
            })
            .collect();
        let truth: BTreeSet<_> = (0..part.edge_count())
            .filter(|&e| is_contour_edge(part, e, cam))
            .filter(|&e| {
                let edge = part.edge(e);
                let m = 0.5
                    * (part.vertex(edge.vertices[0] as usize)
                        + part.vertex(edge.vertices[1] as usize))
                    .as_dvec3();
                !occluded_naive(part, m, cam.as_dvec3(), [edge.faces[0], edge.faces[1]])
            })
            .map(|e| {
                let v = part.edge(e).vertices;
                key(v[0], v[1])
            })
            .collect();
        inter += table.intersection(&truth).count();
        union += table.union(&truth).count();
    }
    let jaccard = inter as f64 / union as f64;
    eprintln!("table cell vs true contour at random cameras: Jaccard {jaccard:.3}");
    assert!(jaccard > 0.8, "table vs true contour Jaccard {jaccard}");
}
