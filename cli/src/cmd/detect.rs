//! `grab detect`: find a model in a stereo pair (global search, then refinement).

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use grab_core::detect::decision::judge;
use grab_core::detect::global::{Candidate, GlobalSearch, SearchProgress};
use grab_core::detect::model_scorer::ModelScorer;
use grab_core::detect::tracker::DetectorParams;
use grab_core::detect::Shape;
use grab_core::geometry::{Pose, StereoRig};
use grab_core::image::GrayImage;
use grab_core::model::blob::Model;
use grab_core::vision::cns::{cns_len, compute_cns, CnsConfig, CnsImage};
use grab_core::vision::pyramid::{half_image, half_size};
use serde_json::json;

use super::model::model_bytes;
use super::CmdResult;
use crate::cli_err;
use crate::figures::{draw_contour, Rgb};
use crate::formats::calib::{pose_json, read_calibration};
use crate::formats::image::{read_gray, GrayBuf};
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
    /// Response the object must reach to count as found (a floor: the orientation contrast
    /// decides, see `--min-contrast`).
    #[arg(long, default_value_t = grab_core::detect::tracker::ACCEPT_RESPONSE)]
    threshold: f32,
    /// Orientation contrast above which the object counts as found (the calibrated decision;
    /// default: the detector's).
    #[arg(long)]
    min_contrast: Option<f32>,
    /// Also write a picture of the detected contour over both images.
    #[arg(long)]
    figure: Option<PathBuf>,
    /// Print the global search's candidates (before and after their depth sweep and refinement)
    /// to stderr.
    #[arg(long)]
    verbose: bool,
}

/// Contour points per camera the scorer holds.
pub const MAX_POINTS: usize = 2048;
/// Projected vertices per view cell the rasterizer holds.
pub const MAX_VERTICES: usize = 2048;

/// Search candidates kept by `grab detect`.
pub const CANDIDATES: usize = 8;

/// What one detection on a stereo pair found.
#[derive(Clone, Debug)]
pub struct PairDetection {
    /// The best pose (model in left camera), whether or not it passed the threshold.
    pub pose: Pose,
    /// Its stereo response.
    pub response: f32,
    /// Its orientation contrast (the calibrated decision's score).
    pub contrast: f32,
    /// Whether its turn about up is decided by the images.
    pub turn_known: bool,
    /// The turn check's margin per contour point.
    pub turn_margin: f32,
    /// [`ModelScorer::sector_contrast`] of the result, ascending (NaN sectors last).
    pub sectors: [f32; grab_core::detect::model_scorer::SECTORS],
    /// Blocks of 8×8 shifts scored.
    pub blocks: u32,
    /// Time of both CNS images, µs.
    pub cns_us: f64,
    /// Time of the global search with its refinement, µs.
    pub search_us: f64,
    /// The search's candidates, each with its result after the depth sweep and refinement.
    pub candidates: Vec<(Candidate, Option<Candidate>)>,
}

/// The CNS images of a pair at full, half and quarter resolution (the detector's levels).
pub struct CnsLevels {
    sizes: [(usize, usize); 3],
    cns: [[Vec<u8>; 2]; 3],
}

impl CnsLevels {
    /// CNS of both images, and of both halved once and twice with [`half_image`].
    pub fn compute(left: &GrayBuf, right: &GrayBuf) -> CmdResult<Self> {
        let config = CnsConfig::default();
        let s0 = (left.width, left.height);
        let s1 = half_size(s0.0, s0.1);
        let s2 = half_size(s1.0, s1.1);
        let sizes = [s0, s1, s2];
        let mut cns: [[Vec<u8>; 2]; 3] = Default::default();
        for (level, &(w, h)) in sizes.iter().enumerate() {
            let n = cns_len(w, h).ok_or_else(|| cli_err!("image too small or too large"))?;
            cns[level] = [vec![0u8; n], vec![0u8; n]];
        }
        for (i, (img, name)) in [(left, "left"), (right, "right")].into_iter().enumerate() {
            let mut cur = img.data.clone();
            for (level, &(w, h)) in sizes.iter().enumerate() {
                if level > 0 {
                    let (pw, ph) = sizes[level - 1];
                    let prev = GrayImage::new_checked(&cur, pw, ph, pw)
                        .map_err(|e| cli_err!("{name} image: {e}"))?;
                    let mut small = vec![0u8; w * h];
                    half_image(&prev, &mut small).map_err(|e| cli_err!("{name} image: {e}"))?;
                    cur = small;
                }
                let g = GrayImage::new_checked(&cur, w, h, w)
                    .map_err(|e| cli_err!("{name} image: {e}"))?;
                compute_cns(&g, &config, &mut cns[level][i])
                    .map_err(|e| cli_err!("{name} image (level {level}): {e}"))?;
            }
        }
        Ok(CnsLevels { sizes, cns })
    }

    /// A scorer of `model` on these images (all levels).
    pub fn scorer<'a>(
        &'a self,
        model: &'a Model<'a>,
        rig: StereoRig,
    ) -> CmdResult<Box<ModelScorer<'a, MAX_VERTICES, MAX_POINTS>>> {
        let cns = |level: usize, i: usize| {
            let (w, h) = self.sizes[level];
            CnsImage::new_checked(&self.cns[level][i], w, h).map_err(|e| cli_err!("{e}"))
        };
        Ok(Box::new(
            ModelScorer::new(model, rig, cns(0, 0)?, cns(0, 1)?)
                .with_coarse(cns(1, 0)?, cns(1, 1)?)
                .with_coarser(cns(2, 0)?, cns(2, 1)?),
        ))
    }
}

/// Check that both images match the calibration's size.
pub fn check_sizes(rig: &StereoRig, images: [(&GrayBuf, &std::path::Path); 2]) -> CmdResult {
    for (img, name) in images {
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
    Ok(())
}

/// Run the whole detector (CNS of both images, global search, refinement) on one pair.
pub fn detect_pair(
    model: &Model<'_>,
    rig: StereoRig,
    left: &GrayBuf,
    right: &GrayBuf,
    params: &DetectorParams,
) -> CmdResult<PairDetection> {
    let t1 = Instant::now();
    let levels = CnsLevels::compute(left, right)?;
    let cns_us = t1.elapsed().as_secs_f64() * 1e6;
    let mut scorer = levels.scorer(model, rig)?;
    let mut search: Box<GlobalSearch<CANDIDATES>> = Box::new(GlobalSearch::new());
    let t2 = Instant::now();
    let SearchProgress::Finished(result) = search.step(scorer.as_mut(), &params.global, u32::MAX)
    else {
        return Err(cli_err!("the search did not finish"));
    };
    let j = judge(
        scorer.as_mut(),
        result,
        &params.global.full_refine,
        &params.decision,
    );
    let result = j.refined;
    let search_us = t2.elapsed().as_secs_f64() * 1e6;
    let mut sectors = grab_core::detect::StereoScorer::sector_contrast(
        scorer.as_mut(),
        Shape::Full,
        &result.pose,
    );
    sectors.sort_by(|a, b| match (a.is_nan(), b.is_nan()) {
        (false, false) => a.total_cmp(b),
        (x, y) => x.cmp(&y),
    });
    let candidates = search
        .candidates()
        .iter()
        .enumerate()
        .map(|(i, c)| (*c, search.refined_candidates().get(i).copied()))
        .collect();
    Ok(PairDetection {
        pose: result.pose,
        response: result.response,
        contrast: j.contrast,
        turn_known: j.turn.known,
        turn_margin: j.turn.margin,
        sectors,
        blocks: result.blocks,
        cns_us,
        search_us,
        candidates,
    })
}

/// Write `path`: both images side by side with the full model's contour at `pose` (green when
/// `found`, red otherwise).
pub fn draw_detection(
    model: &Model<'_>,
    rig: StereoRig,
    images: (&GrayBuf, &GrayBuf),
    pose: &Pose,
    found: bool,
    path: &std::path::Path,
) -> CmdResult {
    let (l, r) = images;
    let n = cns_len(l.width, l.height).ok_or_else(|| cli_err!("image too large"))?;
    let (lc, rc) = (vec![128u8; n], vec![128u8; n]);
    let cns = |b| CnsImage::new_checked(b, l.width, l.height).map_err(|e| cli_err!("{e}"));
    // Only the contours are drawn: flat CNS images will do.
    let mut scorer: Box<ModelScorer<'_, MAX_VERTICES, MAX_POINTS>> =
        Box::new(ModelScorer::new(model, rig, cns(&lc[..])?, cns(&rc[..])?));
    let mut left = Rgb::from_gray(&l.data, l.width, l.height);
    let mut right = Rgb::from_gray(&r.data, r.width, r.height);
    let color = if found { [40, 220, 40] } else { [230, 60, 40] };
    if let Some((lp, rp)) = scorer.contours(Shape::Full, pose) {
        draw_contour(&mut left, lp, 0.0, color);
        draw_contour(&mut right, rp, 0.0, color);
    }
    Rgb::side_by_side(&left, &right, 8).write_png(path)
}

/// Run `grab detect`.
pub fn run(a: &DetectArgs) -> CmdResult {
    let up = parse_up_axis(&a.up_axis).map_err(|e| cli_err!("--up-axis: {e}"))?;
    let t0 = Instant::now();
    let bytes = model_bytes(&a.model, up)?;
    let model = Model::from_bytes(&bytes).map_err(|e| cli_err!("{}: {e}", a.model.display()))?;
    let t_model = t0.elapsed();
    let rig = read_calibration(&a.calib)?;
    let (l, r) = (read_gray(&a.left)?, read_gray(&a.right)?);
    check_sizes(&rig, [(&l, &a.left), (&r, &a.right)])?;
    let mut params = DetectorParams::default();
    if let Some(c) = a.min_contrast {
        params.decision.min_contrast = c;
    }
    let d = detect_pair(&model, rig, &l, &r, &params)?;
    let found = d.response >= a.threshold && d.contrast >= params.decision.min_contrast;
    if a.verbose {
        for (i, (c, r)) in d.candidates.iter().enumerate() {
            eprintln!(
                "candidate {i}: pixel ({:.0}, {:.0}) depth {:.3} m response {:.3} -> pixel ({:.0}, {:.0}) depth {:.3} m response {:.3}",
                c.pixel.x,
                c.pixel.y,
                c.pose.translation.length(),
                c.response,
                r.map_or(f32::NAN, |r| r.pixel.x),
                r.map_or(f32::NAN, |r| r.pixel.y),
                r.map_or(f32::NAN, |r| r.pose.translation.length()),
                r.map_or(f32::NAN, |r| r.response),
            );
        }
    }
    if let Some(path) = &a.figure {
        draw_detection(&model, rig, (&l, &r), &d.pose, found, path)?;
        eprintln!("grab detect: wrote {}", path.display());
    }
    let v = json!({
        "found": found,
        "response": d.response,
        "contrast": d.contrast,
        "turn_known": d.turn_known,
        "model_in_left": pose_json(&d.pose),
        "timings_us": {
            "model": t_model.as_secs_f64() * 1e6,
            "cns_both": d.cns_us,
            "search_and_refine": d.search_us,
        },
        "blocks": d.blocks,
    });
    println!("{v}");
    Ok(())
}
