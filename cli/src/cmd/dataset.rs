//! `grab dataset --out DIR --n N --seed S [--negatives]`: rendered stereo scenes with ground truth.
//!
//! Each scene `DIR/NNN/` holds `left.pgm`, `right.pgm`, `calib.json` (the contract's calibration
//! format) and `truth.json` (`{"found":true,"model_in_left":{...}}` like `grab detect`'s output,
//! or `{"found":false}` for negatives). A positive's truth also says how much of the object each
//! camera sees: `"visible": {"left": 0.93, "right": 1.0, "in_view": true}` (the unhidden fraction
//! of its pixels, and whether all of it projects inside both images). With `--overlay`, also `overlay.png`: the pair with the
//! true pose's rasterized contour drawn over it.

use std::path::PathBuf;

use clap::Args;
use glam::Vec3;
use grab_core::model::blob::Model;
use grab_core::model::raster::Rasterizer;
use grab_core::vision::contour::ContourPoint;
use grab_hal_mock::render::RandomScene;
use serde_json::json;

use super::CmdResult;
use crate::cli_err;
use crate::figures::{draw_contour, write_text, Rgb};
use crate::formats::calib::{calibration_json, pose_json};
use crate::formats::image::write_pgm;
use crate::model_build::{build_model, parse_up_axis, BuildOptions};

/// Arguments of `grab dataset`.
#[derive(Args, Debug)]
pub struct DatasetArgs {
    /// Folder to write the scenes into (`DIR/000/`, `DIR/001/`, ...).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of scenes.
    #[arg(long, default_value_t = 10)]
    pub n: usize,
    /// Seed: the same seed gives the same bytes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Leave the object out (negative scenes; everything else is drawn the same).
    #[arg(long)]
    pub negatives: bool,
    /// The object (OBJ); default: the built-in mug (`cli/assets/mug.obj`).
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// The mesh axis that points up when the object stands.
    #[arg(long, default_value = "z")]
    pub up_axis: String,
    /// Also write `overlay.png`: the pair with the true pose's rasterized contour.
    #[arg(long)]
    pub overlay: bool,
}

/// Run `grab dataset`.
pub fn run(a: &DatasetArgs) -> CmdResult {
    let up: Vec3 = parse_up_axis(&a.up_axis).map_err(|e| cli_err!("--up-axis: {e}"))?;
    let mesh = match &a.mesh {
        Some(p) => super::model::read_mesh(p)?,
        None => grab_hal_mock::mug::mug(),
    };
    let blob = if a.overlay && !a.negatives {
        let opts = BuildOptions {
            up,
            ..BuildOptions::default()
        };
        Some(build_model(&mesh, &opts).map_err(|e| cli_err!("{e}"))?.blob)
    } else {
        None
    };
    let model = blob
        .as_deref()
        .map(Model::from_bytes)
        .transpose()
        .map_err(|e| cli_err!("{e}"))?;
    let mut raster = Box::new(Rasterizer::<4096>::new());
    let mut scenes = Vec::new();
    for i in 0..a.n {
        let seed = a.seed.wrapping_mul(1_000_003).wrapping_add(i as u64);
        let s = RandomScene::generate(seed, &mesh, up, !a.negatives);
        let (w, h) = (s.rig.left.width as usize, s.rig.left.height as usize);
        let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
        s.render(0, &mut l, &mut r);
        let dir = a.out.join(format!("{i:03}"));
        std::fs::create_dir_all(&dir)
            .map_err(|e| cli_err!("cannot create {}: {e}", dir.display()))?;
        write_pgm(&dir.join("left.pgm"), &l, w, h)?;
        write_pgm(&dir.join("right.pgm"), &r, w, h)?;
        write_text(
            &dir.join("calib.json"),
            &serde_json::to_string_pretty(&calibration_json(&s.rig)).expect("JSON"),
        )?;
        let truth = match (s.model_in_left(), s.object_visibility()) {
            (Some(p), Some(v)) => json!({
                "found": true,
                "model_in_left": pose_json(&p),
                "seed": seed,
                "visible": {"left": v.left, "right": v.right, "in_view": v.in_view},
            }),
            _ => json!({"found": false, "seed": seed}),
        };
        write_text(
            &dir.join("truth.json"),
            &serde_json::to_string_pretty(&truth).expect("JSON"),
        )?;
        if let (Some(m), Some(pose)) = (&model, s.model_in_left()) {
            let mut lp = vec![ContourPoint::default(); 4096];
            let mut rp = vec![ContourPoint::default(); 4096];
            let (nl, nr) = raster
                .rasterize_stereo(m.full(), m.table(), &s.rig, &pose, &mut lp, &mut rp)
                .map_err(|e| cli_err!("{e}"))?;
            let mut img =
                Rgb::side_by_side(&Rgb::from_gray(&l, w, h), &Rgb::from_gray(&r, w, h), 8);
            draw_contour(&mut img, &lp[..nl.written], 0.0, [255, 40, 40]);
            draw_contour(&mut img, &rp[..nr.written], (w + 8) as f32, [255, 40, 40]);
            img.write_png(&dir.join("overlay.png"))?;
        }
        scenes.push(dir.display().to_string());
    }
    println!(
        "{}",
        json!({"scenes": a.n, "negatives": a.negatives, "seed": a.seed, "out": a.out.display().to_string(), "dirs": scenes})
    );
    Ok(())
}
