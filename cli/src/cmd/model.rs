//! `grab model build MESH.obj --out M.model [--up-axis z]` and `grab model info M.model`.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use glam::{Mat3, Vec3};
use grab_core::geometry::{Intrinsics, Pose};
use grab_core::model::blob::{MeshPart, Model, MAGIC};
use grab_core::model::raster::Rasterizer;
use grab_core::vision::contour::ContourPoint;
use grab_hal_mock::render::{
    look_along, nao_rig, render_mono, Material, Mesh, Object, Scene, Texture,
};
use serde_json::{json, Value};

use super::CmdResult;
use crate::cli_err;
use crate::figures::{draw_contour, Rgb};
use crate::formats::obj::parse_obj;
use crate::model_build::{build_model, parse_up_axis, BuildOptions, Built};

/// Arguments of `grab model`.
#[derive(Args, Debug)]
pub struct ModelArgs {
    #[command(subcommand)]
    command: ModelCommand,
}

#[derive(Subcommand, Debug)]
enum ModelCommand {
    /// Build a model blob (contour-edge table and symmetric proxy) from an OBJ mesh.
    Build(BuildArgs),
    /// Validate a model blob and print a JSON summary.
    Info(InfoArgs),
}

/// Arguments of `grab model build`.
#[derive(Args, Debug)]
pub struct BuildArgs {
    /// The mesh (Wavefront OBJ; `o`/`g`/`usemtl` names become face labels).
    mesh: PathBuf,
    /// Where to write the model blob.
    #[arg(long)]
    out: PathBuf,
    /// The mesh axis that points up when the object stands: x, -x, y, -y, z or -z.
    #[arg(long, default_value = "z")]
    up_axis: String,
    /// Direction bins per cube-face side of the view table (6·bins² directions).
    #[arg(long, default_value_t = 10)]
    bins: u32,
    /// Camera-distance shells of the view table.
    #[arg(long, default_value_t = 3)]
    shells: u32,
    /// Nearest camera distance the table covers, m.
    #[arg(long, default_value_t = 0.15)]
    near: f32,
    /// Farthest camera distance the table covers, m.
    #[arg(long, default_value_t = 0.45)]
    far: f32,
    /// Keep self-occluded edges (the paper's table, for comparison).
    #[arg(long)]
    no_occlusion: bool,
    /// Derive the symmetric proxy from this label's faces only (default: a label named `body`
    /// if the mesh has one, else all faces).
    #[arg(long)]
    proxy_label: Option<String>,
    /// Write a PNG of the mesh beside its symmetric proxy, with their rasterized contours.
    #[arg(long)]
    figure: Option<PathBuf>,
}

/// Arguments of `grab model info`.
#[derive(Args, Debug)]
pub struct InfoArgs {
    /// The model blob.
    model: PathBuf,
}

/// Run `grab model`.
pub fn run(args: &ModelArgs) -> CmdResult {
    match &args.command {
        ModelCommand::Build(a) => build(a),
        ModelCommand::Info(a) => info(a),
    }
}

/// Read an OBJ mesh, with the file name in errors.
pub fn read_mesh(path: &Path) -> CmdResult<Mesh> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| cli_err!("cannot read {}: {e}", path.display()))?;
    let (mesh, _) = parse_obj(&text).map_err(|e| cli_err!("{}: {e}", path.display()))?;
    Ok(mesh)
}

/// The bytes of a model blob from either a `.model` blob or an OBJ mesh (built with default
/// options and the given up axis). For commands that take `--model` (`grab detect`).
pub fn model_bytes(path: &Path, up: Vec3) -> CmdResult<Vec<u8>> {
    let bytes = std::fs::read(path).map_err(|e| cli_err!("cannot read {}: {e}", path.display()))?;
    let bytes = if bytes.starts_with(&MAGIC) {
        bytes
    } else {
        let mesh = read_mesh(path)?;
        let opts = BuildOptions {
            up,
            ..BuildOptions::default()
        };
        build_model(&mesh, &opts)
            .map_err(|e| cli_err!("{}: {e}", path.display()))?
            .blob
    };
    Model::from_bytes(&bytes).map_err(|e| cli_err!("{}: {e}", path.display()))?;
    Ok(bytes)
}

/// The model blob of the built-in mug (`grab_hal_mock::mug::mug()`, up = +z), built in memory.
pub fn builtin_mug_model() -> CmdResult<Vec<u8>> {
    let opts = BuildOptions {
        up: Vec3::Z,
        ..BuildOptions::default()
    };
    Ok(build_model(&grab_hal_mock::mug::mug(), &opts)
        .map_err(|e| cli_err!("built-in mug: {e}"))?
        .blob)
}

fn build(a: &BuildArgs) -> CmdResult {
    let up = parse_up_axis(&a.up_axis).map_err(|e| cli_err!("--up-axis: {e}"))?;
    let mesh = read_mesh(&a.mesh)?;
    let opts = BuildOptions {
        up,
        bins: a.bins,
        shells: a.shells,
        near: a.near,
        far: a.far,
        occlusion: !a.no_occlusion,
        proxy_label: a.proxy_label.clone(),
    };
    let built = build_model(&mesh, &opts).map_err(|e| cli_err!("{}: {e}", a.mesh.display()))?;
    // Check our own output the way every reader will.
    Model::from_bytes(&built.blob).map_err(|e| cli_err!("internal: built blob invalid: {e}"))?;
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&a.out, &built.blob)
        .map_err(|e| cli_err!("cannot write {}: {e}", a.out.display()))?;
    let mut report = built.report.clone();
    report["out"] = json!(a.out.display().to_string());
    if let Some(fig) = &a.figure {
        proxy_figure(&built, &mesh, up, fig)?;
        report["figure"] = json!(fig.display().to_string());
    }
    println!("{}", serde_json::to_string_pretty(&report).expect("JSON"));
    Ok(())
}

fn part_json(p: &MeshPart<'_>) -> Value {
    let h = p.header();
    let cells = p.cell_count().max(1);
    json!({
        "vertices": h.vertex_count, "faces": h.face_count, "edges": h.edge_count,
        "non_manifold_edges": h.non_manifold_edges,
        "cell_edges_total": h.cell_edge_total, "cell_vertices_total": h.cell_vertex_total,
        "mean_cell_edges": h.cell_edge_total as f64 / cells as f64,
        "max_cell_edges": h.max_cell_edges, "max_cell_vertices": h.max_cell_vertices,
    })
}

/// The JSON summary of a validated model.
pub fn model_json(m: &Model<'_>) -> Value {
    let t = m.table();
    json!({
        "bytes": m.bytes().len(),
        "vertices": m.full().vertex_count(),
        "faces": m.full().face_count(),
        "edges": m.full().edge_count(),
        "labels": m.label_names().collect::<Vec<_>>(),
        "table_cells": t.cell_count(),
        "table": {"bins": t.bins(), "shells": t.shells(), "shell_limits_m": t.limits(),
                  "shell_distances_m": t.distances(), "centre": t.centre().to_array()},
        "up": m.up().to_array(),
        "full": part_json(m.full()),
        "proxy": part_json(m.proxy()),
    })
}

fn info(a: &InfoArgs) -> CmdResult {
    let bytes =
        std::fs::read(&a.model).map_err(|e| cli_err!("cannot read {}: {e}", a.model.display()))?;
    let m = Model::from_bytes(&bytes).map_err(|e| cli_err!("{}: {e}", a.model.display()))?;
    println!(
        "{}",
        serde_json::to_string_pretty(&model_json(&m)).expect("JSON")
    );
    Ok(())
}

/// A camera 0.3 m from the object looking down 30° along +y at its centre (so a handle along
/// +x shows on the right), with the model standing on its up axis.
fn figure_pose(centre: Vec3, up: Vec3) -> (Pose, Pose) {
    let stand = Mat3::from_quat(glam::Quat::from_rotation_arc(up, Vec3::Z));
    let world_from_model = Pose::new(stand, -(stand * centre));
    let down = 30f32.to_radians();
    let fwd = Vec3::new(0.0, down.cos(), -down.sin());
    let cam_from_world = look_along(-fwd * 0.3, fwd, 0.0);
    (cam_from_world, world_from_model)
}

/// Render the mesh and the proxy side by side with their rasterized contours.
fn proxy_figure(built: &Built, mesh: &Mesh, up: Vec3, path: &Path) -> CmdResult {
    let model = Model::from_bytes(&built.blob).map_err(|e| cli_err!("{e}"))?;
    let k: Intrinsics = nao_rig(Vec3::Z).left;
    let centre = built.table.centre();
    let (cam_from_world, world_from_model) = figure_pose(centre, up);
    let mut panels = Vec::new();
    let mut proxy_mesh = Mesh {
        vertices: built.proxy.vertices.clone(),
        faces: built.proxy.faces.clone(),
        ..Mesh::default()
    };
    proxy_mesh.labels = built.proxy.labels.clone();
    for (m, part, color) in [
        (mesh, model.full(), [255, 40, 40]),
        (&proxy_mesh, model.proxy(), [40, 120, 255]),
    ] {
        let scene = Scene {
            objects: vec![Object {
                mesh: m.clone(),
                world_from_object: world_from_model,
                material: Material {
                    albedo: 0.8,
                    texture: Texture::Flat,
                },
            }],
            light: Vec3::new(-0.5, -0.4, 0.8).normalize(),
            ambient: 0.25,
            gain: 1.0,
            noise: 0.0,
            background: 60.0,
            seed: 0,
        };
        let gray = render_mono(&scene, &k, &cam_from_world);
        let mut img = Rgb::from_gray(&gray, k.width as usize, k.height as usize);
        let mut pts = vec![ContourPoint::default(); 4096];
        let mut r = Box::new(Rasterizer::<4096>::new());
        let model_in_cam = cam_from_world.compose(&world_from_model);
        let n = r
            .rasterize(part, model.table(), &model_in_cam, &k, &mut pts)
            .map_err(|e| cli_err!("{e}"))?;
        draw_contour(&mut img, &pts[..n.written], 0.0, color);
        panels.push(img);
    }
    Rgb::side_by_side(&panels[0], &panels[1], 8).write_png(path)
}

/// The comment at the top of `cli/assets/mug.obj`.
pub const MUG_OBJ_COMMENT: &str = "grab's mug: 95 mm tall, 75 mm across, with a handle along +x.\nz up, origin at the centre of the bottom, metres.\nGenerated by grab_hal_mock::mug::mug(); regenerate with GRAB_BLESS=1 cargo test -p grab-cli mug_asset.";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mug_asset_matches_the_code() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/mug.obj");
        let text = crate::formats::obj::write_obj(&grab_hal_mock::mug::mug(), MUG_OBJ_COMMENT);
        if std::env::var_os("GRAB_BLESS").is_some() {
            std::fs::write(&path, &text).unwrap();
        }
        let on_disk = std::fs::read_to_string(&path).expect("cli/assets/mug.obj exists");
        assert!(
            on_disk == text,
            "cli/assets/mug.obj differs from mug(); rerun with GRAB_BLESS=1"
        );
    }
}
