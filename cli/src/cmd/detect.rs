//! `grab detect`: find a model in a stereo pair (global search, then refinement).

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use grab_core::detect::global::{GlobalSearch, SearchProgress};
use grab_core::detect::model_scorer::ModelScorer;
use grab_core::detect::tracker::DetectorParams;
use grab_core::detect::Shape;
use grab_core::model::blob::Model;
use grab_core::vision::cns::{cns_len, compute_cns, CnsConfig};
use serde_json::json;

use super::model::model_bytes;
use super::CmdResult;
use crate::cli_err;
use crate::figures::{draw_contour, Rgb};
use crate::formats::calib::{pose_json, read_calibration};
use crate::formats::image::read_gray;
use crate::model_build::parse_up_axis;

/// Arguments of `grab detect`.
#[derive(Args, Debug)]
pub struct DetectArgs {
    /// The object: a Wavefront OBJ mesh (its own frame) or a model blob from `grab model build`.
    #[arg(long)]
    model: PathBuf,
    /// Stereo calibration (JSON, the contract format).
    #[arg(long)]
    calib: PathBuf,
    /// Left image (binary PGM or PNG).
    #[arg(long)]
    left: PathBuf,
    /// Right image (binary PGM or PNG).
    #[arg(long)]
    right: PathBuf,
    /// The mesh axis that points up when the object stands: x, y, z, -x, -y or -z (OBJ input only).
    #[arg(long, default_value = "z")]
    up_axis: String,
    /// Response above which the object counts as found.
    #[arg(long, default_value_t = 0.65)]
    threshold: f32,
    /// Also write a picture of the detected contour over both images.
    #[arg(long)]
    figure: Option<PathBuf>,
}

/// Contour points per camera the scorer holds.
pub const MAX_POINTS: usize = 2048;
/// Projected vertices per view cell the rasterizer holds.
pub const MAX_VERTICES: usize = 2048;

/// Run `grab detect`.
pub fn run(a: &DetectArgs) -> CmdResult {
    let up = parse_up_axis(&a.up_axis).map_err(|e| cli_err!("--up-axis: {e}"))?;
    let t0 = Instant::now();
    let bytes = model_bytes(&a.model, up)?;
    let model = Model::from_bytes(&bytes).map_err(|e| cli_err!("{}: {e}", a.model.display()))?;
    let t_model = t0.elapsed();
    let rig = read_calibration(&a.calib)?;
    let (l, r) = (read_gray(&a.left)?, read_gray(&a.right)?);
    for (img, name) in [(&l, &a.left), (&r, &a.right)] {
        if img.width != rig.left.width as usize || img.height != rig.left.height as usize {
            return Err(cli_err!(
                "{} is {}x{}, the calibration says {}x{}",
                name.display(),
                img.width,
                img.height,
                rig.left.width,
                rig.left.height
            ));
        }
    }
    let n = cns_len(l.width, l.height).ok_or_else(|| cli_err!("image too large"))?;
    let (mut lc, mut rc) = (vec![0u8; n], vec![0u8; n]);
    let t1 = Instant::now();
    let config = CnsConfig::default();
    let lcns = compute_cns(&l.view(), &config, &mut lc)
        .map_err(|e| cli_err!("{}: {e}", a.left.display()))?;
    let rcns = compute_cns(&r.view(), &config, &mut rc)
        .map_err(|e| cli_err!("{}: {e}", a.right.display()))?;
    let t_cns = t1.elapsed();
    let mut scorer: Box<ModelScorer<'_, MAX_VERTICES, MAX_POINTS>> =
        Box::new(ModelScorer::new(&model, rig, lcns, rcns));
    let params = DetectorParams::default();
    let mut search: GlobalSearch<4> = GlobalSearch::new();
    let t2 = Instant::now();
    let SearchProgress::Finished(result) = search.step(scorer.as_mut(), &params.global, u32::MAX)
    else {
        return Err(cli_err!("the search did not finish"));
    };
    let t_search = t2.elapsed();
    let found = result.response >= a.threshold;
    if let Some(path) = &a.figure {
        let mut left = Rgb::from_gray(&l.data, l.width, l.height);
        let mut right = Rgb::from_gray(&r.data, r.width, r.height);
        let color = if found { [40, 220, 40] } else { [230, 60, 40] };
        if let Some((lp, rp)) = scorer.contours(Shape::Full, &result.pose) {
            draw_contour(&mut left, lp, 0.0, color);
            draw_contour(&mut right, rp, 0.0, color);
        }
        Rgb::side_by_side(&left, &right, 8).write_png(path)?;
        eprintln!("grab detect: wrote {}", path.display());
    }
    let v = json!({
        "found": found,
        "response": result.response,
        "model_in_left": pose_json(&result.pose),
        "timings_us": {
            "model": t_model.as_secs_f64() * 1e6,
            "cns_both": t_cns.as_secs_f64() * 1e6,
            "search_and_refine": t_search.as_secs_f64() * 1e6,
        },
        "blocks": result.blocks,
    });
    println!("{v}");
    Ok(())
}
