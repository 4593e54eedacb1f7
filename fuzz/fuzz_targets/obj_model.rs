//! The OBJ reader (`grab model build`, `grab detect --model X.obj`, `grab demo --mesh`) and, for
//! small meshes, the model build behind it (`build_model`, as `grab model build --bins 1
//! --shells 1` runs it: the same welding, edges, proxy, occlusion and blob writing as the default
//! 600-cell table, over 6 cells — with the default table even a 4-triangle mesh costs 0.4 s in a
//! release build, 5 s instrumented, almost all of it the 32-sector proxy's table). A mesh that
//! parses is well-formed and survives a write/read round trip; a model that builds is one
//! `grab_core::model::blob::Model::from_bytes` accepts, with the build's counts.
#![no_main]

use grab_cli::formats::obj::{parse_obj, write_obj, MAX_OBJ_VERTICES};
use grab_cli::model_build::{build_model, BuildOptions};
use grab_core::model::blob::Model;
use libfuzzer_sys::fuzz_target;

/// Meshes up to this many triangles are also built into a model (the per-input timeout bounds
/// the build).
const BUILD_FACES: usize = 48;

fuzz_target!(|data: &[u8]| {
    // `read_mesh` reads the file with `read_to_string`: non-UTF-8 is an I/O error before parsing.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let (mesh, stats) = match parse_obj(text) {
        Ok(m) => m,
        Err(e) => {
            assert!(e.line >= 1 && e.line <= text.lines().count().max(1), "{e}");
            assert!(!e.message.is_empty());
            return;
        }
    };
    let nv = mesh.vertices.len();
    assert!(nv <= MAX_OBJ_VERTICES);
    assert!(!mesh.faces.is_empty());
    assert_eq!(mesh.faces.len(), mesh.labels.len());
    assert!(stats.polygons <= mesh.faces.len() && stats.triangulated <= stats.polygons);
    assert!(mesh.vertices.iter().all(|v| v.is_finite()));
    for (f, &l) in mesh.faces.iter().zip(&mesh.labels) {
        assert!(
            f.iter().all(|&i| (i as usize) < nv),
            "face {f:?} of {nv} vertices"
        );
        assert!((l as usize) < mesh.label_names.len());
    }

    // Written and read again: the same vertices (bit for bit), faces and face labels.
    let (back, _) = parse_obj(&write_obj(&mesh, "fuzz")).expect("written OBJ parses");
    assert_eq!(back.faces, mesh.faces);
    assert_eq!(back.vertices.len(), nv);
    for (a, b) in back.vertices.iter().zip(&mesh.vertices) {
        assert_eq!(
            a.to_array().map(f32::to_bits),
            b.to_array().map(f32::to_bits)
        );
    }
    for (i, (&la, &lb)) in back.labels.iter().zip(&mesh.labels).enumerate() {
        assert_eq!(
            back.label_names[la as usize], mesh.label_names[lb as usize],
            "label of face {i}"
        );
    }

    if mesh.faces.len() > BUILD_FACES {
        return;
    }
    let opts = BuildOptions {
        bins: 1,
        shells: 1,
        ..BuildOptions::default()
    };
    match build_model(&mesh, &opts) {
        Ok(built) => {
            // `grab model build` checks its own output the same way ("internal: built blob
            // invalid" would be a bug).
            let m = Model::from_bytes(&built.blob)
                .unwrap_or_else(|e| panic!("built blob is invalid: {e}"));
            assert_eq!(m.full().vertex_count(), built.full.vertices.len());
            assert_eq!(m.full().face_count(), built.full.faces.len());
            assert_eq!(m.proxy().face_count(), built.proxy.faces.len());
            assert_eq!(m.table().cell_count(), built.table.cell_count());
            assert!(m.label_count() >= 2, "the proxy's two labels");
        }
        Err(e) => assert!(!e.is_empty()),
    }
});
