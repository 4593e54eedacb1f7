//! `grab dataset --out DIR --n N --seed S [--negatives]`: rendered stereo scenes with ground truth.
//!
//! Each scene `DIR/NNN/` holds `left.pgm`, `right.pgm`, `calib.json` (the contract's calibration
//! format) and `truth.json` (`{"found":true,"model_in_left":{...}}` like `grab detect`'s output,
//! or `{"found":false}` for negatives). A positive's truth also says how much of the object each
//! camera sees: `"visible": {"left": 0.93, "right": 1.0, "in_view": true}` (the unhidden fraction
//! of its pixels, and whether all of it projects inside both images). With `--overlay`, also `overlay.png`: the pair with the
//! true pose's rasterized contour drawn over it.
//!
//! `--style NAME` draws the scenes in another look (`grab_hal_mock::style`: `smooth`, `shadows`,
//! `glossy`, `light` (white on white), `dark`, `textured`, `camera` (exposure, noise, blur),
//! `mixed`); `--cut F` turns the cameras so that the fraction F of the object falls off the
//! image border, `--hide F` stands a board in front of it hiding F; `--other-mugs` draws each
//! scene's mug from other shapes (other proportions, thin handles, faceted), writing its mesh as
//! `NNN/mesh.obj` (`grab eval` uses it). `truth.json` then also holds `"style"`, the visible
//! fractions in the images (`in_image_left`/`_right`), `seen` (the least fraction either camera
//! sees) and `handle_px` (handle pixels seen per camera).

use std::path::PathBuf;

use clap::Args;
use glam::Vec3;
use grab_core::model::blob::Model;
use grab_core::model::raster::Rasterizer;
use grab_core::vision::contour::ContourPoint;
use grab_hal_mock::mug::{mug_shaped, MugShape};
use grab_hal_mock::style::{SceneStyle, STYLE_NAMES};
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
    /// The look of the scenes: default, smooth, shadows, glossy, light, dark, textured, camera
    /// or mixed.
    #[arg(long, default_value = "default")]
    pub style: String,
    /// Fraction of the object cut off by the image border (0..0.9).
    #[arg(long, default_value_t = 0.0)]
    pub cut: f32,
    /// Fraction of the object hidden behind a board (0..0.95).
    #[arg(long, default_value_t = 0.0)]
    pub hide: f32,
    /// Draw each scene's mug from other shapes (writes `NNN/mesh.obj`; ignores `--mesh`).
    #[arg(long)]
    pub other_mugs: bool,
}

/// The style's name as `truth.json` records it: the look, and the cut or hidden fraction.
pub fn style_label(style: &str, cut: f32, hide: f32, other_mugs: bool) -> String {
    let mut s = style.to_string();
    if other_mugs {
        s += "+mugs";
    }
    if cut > 0.0 {
        s += &format!("+cut{:.0}", cut * 100.0);
    }
    if hide > 0.0 {
        s += &format!("+hide{:.0}", hide * 100.0);
    }
    s
}

/// Run `grab dataset`.
pub fn run(a: &DatasetArgs) -> CmdResult {
    let up: Vec3 = parse_up_axis(&a.up_axis).map_err(|e| cli_err!("--up-axis: {e}"))?;
    let style = SceneStyle::named(&a.style).ok_or_else(|| {
        cli_err!(
            "--style {}: unknown (one of {})",
            a.style,
            STYLE_NAMES.join(", ")
        )
    })?;
    if !(0.0..=0.9).contains(&a.cut) || !(0.0..=0.95).contains(&a.hide) {
        return Err(cli_err!("--cut must lie in 0..0.9 and --hide in 0..0.95"));
    }
    let style = SceneStyle {
        cut: a.cut,
        hide: a.hide,
        ..style
    };
    let label = style_label(&a.style, a.cut, a.hide, a.other_mugs);
    let up = if a.other_mugs { Vec3::Z } else { up };
    let mesh = match &a.mesh {
        Some(p) if !a.other_mugs => super::model::read_mesh(p)?,
        _ => grab_hal_mock::mug::mug(),
    };
    let others: Vec<_> = MugShape::OTHERS.iter().map(mug_shaped).collect();
    let blob = if a.overlay && !a.negatives && !a.other_mugs {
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
        let mesh = if a.other_mugs {
            &others[(seed % others.len() as u64) as usize]
        } else {
            &mesh
        };
        let s = style.generate(seed, mesh, up, !a.negatives);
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
        let mut truth = match (s.model_in_left(), s.object_visibility()) {
            (Some(p), Some(v)) => json!({
                "found": true,
                "model_in_left": pose_json(&p),
                "seed": seed,
                "visible": {"left": v.left, "right": v.right, "in_view": v.in_view,
                    "in_image_left": v.in_image_left, "in_image_right": v.in_image_right,
                    "seen": v.seen(), "handle_px": v.handle_px},
            }),
            _ => json!({"found": false, "seed": seed}),
        };
        truth["style"] = json!(label);
        if a.other_mugs {
            write_text(
                &dir.join("mesh.obj"),
                &crate::formats::obj::write_obj(mesh, "grab dataset --other-mugs"),
            )?;
            truth["mesh"] = json!("mesh.obj");
        }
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
        json!({"scenes": a.n, "negatives": a.negatives, "seed": a.seed, "style": label, "out": a.out.display().to_string(), "dirs": scenes})
    );
    Ok(())
}
