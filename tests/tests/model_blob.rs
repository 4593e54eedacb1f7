//! Model blobs: round trip through `grab model build`'s writer and core's validating reader;
//! truncated or corrupted blobs are rejected with typed errors, never a panic; messy meshes
//! (open boundaries, non-manifold edges, degenerate faces, one group) still build.

use std::sync::OnceLock;

use glam::Vec3;
use grab_cli::formats::obj::parse_obj;
use grab_cli::model_build::{build_model, BuildOptions};
use grab_core::crc32::crc32;
use grab_core::model::blob::{BlobError, Model, BLOCK, HEADER_LEN};
use grab_hal_mock::render::Mesh;
use proptest::prelude::*;

fn opts() -> BuildOptions {
    BuildOptions {
        bins: 3,
        shells: 2,
        ..BuildOptions::default()
    }
}

fn blob() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| {
        build_model(&grab_hal_mock::mug::mug(), &opts())
            .unwrap()
            .blob
    })
}

fn refresh_crc(b: &mut [u8]) {
    let c = crc32(&b[16..]);
    b[12..16].copy_from_slice(&c.to_le_bytes());
}

#[test]
fn the_blob_round_trips() {
    let mug = grab_hal_mock::mug::mug();
    let built = build_model(&mug, &opts()).unwrap();
    let m = Model::from_bytes(&built.blob).unwrap();
    assert_eq!(m.full().vertex_count(), mug.vertices.len());
    assert_eq!(m.full().face_count(), mug.faces.len());
    assert_eq!(m.full().edge_count(), built.full.edges.len());
    assert_eq!(
        m.label_names().collect::<Vec<_>>(),
        ["body", "rim", "inside", "handle", "proxy side", "proxy cap"]
    );
    assert_eq!(m.up(), Vec3::Z);
    for (i, v) in built.full.vertices.iter().enumerate() {
        assert_eq!(m.full().vertex(i), *v);
    }
    for (c, cl) in built.full.cells.iter().enumerate() {
        let cell = m.full().cell(c);
        // The list is padded to whole blocks with copies of its last vertex, and the blocks
        // hold the listed vertices' coordinates.
        assert_eq!(
            cell.vertex_count(),
            cl.vertices.len().next_multiple_of(BLOCK)
        );
        for i in 0..cell.vertex_count() {
            let want = cl.vertices[i.min(cl.vertices.len() - 1)];
            assert_eq!(cell.vertex(i), want);
            assert_eq!(cell.position(i), m.full().vertex(want as usize));
        }
        let blocks: Vec<[[f32; 4]; 3]> = cell.vertex_blocks().collect();
        assert_eq!(blocks.len(), cell.vertex_count() / BLOCK);
        assert_eq!(
            (0..cell.edge_count())
                .map(|i| cell.edge(i))
                .collect::<Vec<_>>(),
            cl.edges
        );
    }
    // Unaligned: the reader copies bytes, so any offset works (as with include_bytes!).
    let mut shifted = vec![0u8; built.blob.len() + 1];
    shifted[1..].copy_from_slice(&built.blob);
    let m2 = Model::from_bytes(&shifted[1..]).unwrap();
    assert_eq!(m2.full().vertex(7), m.full().vertex(7));
}

#[test]
fn specific_corruptions_give_specific_errors() {
    let good = blob().to_vec();
    let mut b = good.clone();
    b[0] = b'X';
    assert_eq!(Model::from_bytes(&b).err(), Some(BlobError::BadMagic));
    for v in [1u8, 3] {
        // Version 1 had no cell vertex blocks; a future one is unknown.
        let mut b = good.clone();
        b[8] = v;
        assert_eq!(
            Model::from_bytes(&b).err(),
            Some(BlobError::UnsupportedVersion(v as u32))
        );
    }
    let mut b = good.clone();
    b[HEADER_LEN + 3] ^= 1;
    assert!(matches!(
        Model::from_bytes(&b),
        Err(BlobError::Checksum { .. })
    ));
    assert!(matches!(
        Model::from_bytes(&good[..good.len() - 1]),
        Err(BlobError::Truncated { .. })
    ));
    let mut longer = good.clone();
    longer.push(0);
    assert!(matches!(
        Model::from_bytes(&longer),
        Err(BlobError::LengthMismatch { .. })
    ));
    // Consistent checksum but an out-of-range face index: validation beyond the CRC.
    let mut b = good.clone();
    let faces_off = u32::from_le_bytes(b[128 + 32..128 + 36].try_into().unwrap()) as usize;
    b[faces_off..faces_off + 2].copy_from_slice(&0xFFF0u16.to_le_bytes());
    refresh_crc(&mut b);
    assert_eq!(
        Model::from_bytes(&b).err(),
        Some(BlobError::BadIndex { part: 0 })
    );
    // Fuzz finding (fuzz/FINDINGS.md): an edge whose first face is past the faces (but not
    // `NO_FACE`) was accepted, and `is_contour_edge` then read a face that is not there.
    let edges_off = u32::from_le_bytes(b[128 + 36..128 + 40].try_into().unwrap()) as usize;
    let faces = u32::from_le_bytes(b[128 + 4..128 + 8].try_into().unwrap());
    for first in [faces as u16, 0xFFFE] {
        let mut b = good.clone();
        b[edges_off + 4..edges_off + 6].copy_from_slice(&first.to_le_bytes());
        refresh_crc(&mut b);
        assert_eq!(
            Model::from_bytes(&b).err(),
            Some(BlobError::BadIndex { part: 0 }),
            "edge 0 with first face {first} of {faces}"
        );
    }
    // A NaN vertex.
    let mut b = good.clone();
    let v_off = u32::from_le_bytes(b[128 + 28..128 + 32].try_into().unwrap()) as usize;
    b[v_off..v_off + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    refresh_crc(&mut b);
    assert_eq!(
        Model::from_bytes(&b).err(),
        Some(BlobError::BadVertex { part: 0 })
    );
    // A cell vertex block that disagrees with the vertex it stands for.
    let mut b = good.clone();
    let blocks_off = u32::from_le_bytes(b[128 + 56..128 + 60].try_into().unwrap()) as usize;
    b[blocks_off + 4] ^= 0x40;
    refresh_crc(&mut b);
    assert_eq!(
        Model::from_bytes(&b).err(),
        Some(BlobError::BadVertex { part: 0 })
    );
    // Shell count out of range.
    let mut b = good.clone();
    b[52..56].copy_from_slice(&9u32.to_le_bytes());
    refresh_crc(&mut b);
    assert!(matches!(Model::from_bytes(&b), Err(BlobError::Table(_))));
    assert!(Model::from_bytes(&good).is_ok());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn truncated_blobs_are_rejected(len in 0usize..4096) {
        let b = blob();
        let len = len * (b.len() / 4096).max(1) % b.len();
        prop_assert!(Model::from_bytes(&b[..len]).is_err());
    }

    #[test]
    fn corrupted_bytes_are_rejected(pos in proptest::num::usize::ANY, flip in 1u8..=255) {
        let mut b = blob().to_vec();
        let pos = pos % b.len();
        b[pos] ^= flip;
        prop_assert!(Model::from_bytes(&b).is_err(), "byte {} changed and still accepted", pos);
    }

    /// With the checksum fixed up, random corruption may be accepted (a coordinate changed) or
    /// rejected, but reading never panics and accepted blobs stay in range.
    #[test]
    fn corruption_behind_a_valid_checksum_never_panics(pos in 16usize..4096, value in proptest::num::u8::ANY) {
        let mut b = blob().to_vec();
        let pos = pos.min(b.len() - 1);
        b[pos] = value;
        refresh_crc(&mut b);
        if let Ok(m) = Model::from_bytes(&b) {
            let p = m.full();
            for c in 0..p.cell_count() {
                let cell = p.cell(c);
                for i in 0..cell.edge_count() {
                    let (x, y) = cell.edge_vertices(i);
                    prop_assert!((x as usize) < p.vertex_count() && (y as usize) < p.vertex_count());
                }
            }
        }
    }
}

#[test]
fn messy_meshes_build() {
    // One group, an open boundary (a bowl without a lid), duplicated corners, a degenerate
    // face and a non-manifold fin.
    let mut text = String::from("o bowl\n");
    let n = 12;
    for ring in 0..3 {
        for j in 0..n {
            let a = j as f32 / n as f32 * std::f32::consts::TAU;
            let r = 0.03 + 0.01 * ring as f32;
            text += &format!("v {} {} {}\n", r * a.cos(), r * a.sin(), 0.02 * ring as f32);
        }
    }
    text += "v 0 0 0\n";
    let c = 3 * n + 1;
    for j in 0..n {
        let k = (j + 1) % n;
        text += &format!("f {} {} {}\n", c, k + 1, j + 1);
        for ring in 0..2 {
            let (a, b) = (ring * n + j + 1, ring * n + k + 1);
            text += &format!("f {} {} {} {}\n", a, b, b + n, a + n);
        }
    }
    // Duplicated corner positions (as exporters write per-face vertices), a degenerate face and
    // a fin on an existing edge.
    text += "v 0.03 0 0\nv 0.1 0 0.05\nf -2 -1 2\nf 1 1 2\n";
    let (mesh, _) = parse_obj(&text).unwrap();
    let built = build_model(&mesh, &opts()).unwrap();
    let r = &built.report;
    assert_eq!(r["degenerate_faces"], 1);
    assert!(r["boundary_edges"].as_u64().unwrap() >= n as u64, "{r}");
    assert_eq!(r["non_manifold_edges"], 1);
    assert_eq!(r["welded_away"], 1);
    assert_eq!(r["proxy"]["source"], "all faces");
    let m = Model::from_bytes(&built.blob).unwrap();
    // The open rim is seen from above: its boundary edges are in the table.
    let cell = m.full().cell(
        m.table()
            .cell_of(m.table().centre() + Vec3::new(0.0, 0.0, 0.3))
            .unwrap(),
    );
    assert!(cell.edge_count() >= n, "{} edges", cell.edge_count());
}

#[test]
fn capacity_errors_are_clear() {
    // 70 000 distinct vertices: more than a model holds.
    let mut m = Mesh::default();
    for i in 0..70_000u32 {
        let x = i as f32 * 1e-3;
        m.vertices.push(Vec3::new(x, 0.0, 0.0));
        m.vertices.push(Vec3::new(x, 1.0, 0.0));
        m.vertices.push(Vec3::new(x, 0.0, 1.0));
        m.faces.push([3 * i, 3 * i + 1, 3 * i + 2]);
    }
    let e = build_model(&m, &opts()).err().unwrap();
    assert!(e.contains("too many vertices"), "{e}");
    assert!(build_model(
        &grab_hal_mock::mug::mug(),
        &BuildOptions { bins: 65, ..opts() }
    )
    .is_err());
    assert!(build_model(
        &grab_hal_mock::mug::mug(),
        &BuildOptions {
            near: 0.5,
            far: 0.2,
            ..opts()
        }
    )
    .is_err());
    let e = build_model(
        &grab_hal_mock::mug::mug(),
        &BuildOptions {
            proxy_label: Some("lid".into()),
            ..opts()
        },
    )
    .err()
    .unwrap();
    assert!(e.contains("lid"), "{e}");
}
