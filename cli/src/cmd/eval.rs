//! `grab eval --dataset DIR`: the detector's evaluation (paper V.A) on scenes written by
//! `grab dataset` (or any folder of scenes in that layout).
//!
//! Each scene `DIR/NNN/` holds `left.pgm`, `right.pgm` (or `.png`), `calib.json` and
//! `truth.json` (`{"found":true,"model_in_left":{...}}`, or `{"found":false}` for a scene without
//! the object; an optional `"visible":{"left":f,"right":f,"in_view":b}` says how much of the object
//! each camera sees). A detection is *correct* when it passes the response threshold and its
//! origin lies within `--max-error-mm` of the truth. Reports (JSON on stdout):
//! - the detection rate over the scenes where the object is fully visible (in view in both images,
//!   at least `--min-visible` of its pixels unhidden; scenes without `visible` count as fully
//!   visible) and over all scenes with the object;
//! - median and 90th percentile of the translation, up-axis and rotation-about-up errors of the
//!   detections of fully visible scenes;
//! - per scene with the object, the global search's candidates against the truth (image distance
//!   of each kept scan position, error and response after its depth sweep and proxy refinement):
//!   where a miss was lost;
//! - precision and recall over the response threshold (fully visible positives against the
//!   negatives: the paper's Fig. 8), written as an SVG;
//! - the probability that refinement converges from start poses offset by Δangle and
//!   Δtranslation (the paper's Fig. 9), written as an SVG table;
//! - per style (`truth.json`'s `"style"`, written by `grab dataset --style`): the ROC of the
//!   calibrated decision (its orientation contrast, `grab_core::detect::decision`) over fully
//!   visible positives and the style's negatives, as `roc.svg` (the paper's Fig. 8 per style);
//!   the operating point chosen *leave one style out* (the lowest contrast threshold that keeps
//!   precision ≥ 97 % on all other styles) and at it, on the style left out: fully visible found
//!   rate and precision, partly hidden (seen ≥ 50 %) found rate, position errors, and how often
//!   the turn is known and within 15° where the handle is visible;
//! - `worst.png`: a contact sheet of the worst scenes, the detected contour over each left image
//!   and the true one beside it.
//!
//! Scenes with a `mesh.obj` (`grab dataset --other-mugs`) are searched for that mesh.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use glam::{Mat3, Vec3};
use grab_core::detect::local::{refine, LocalParams};
use grab_core::detect::model_scorer::ModelScorer;
use grab_core::detect::pose_ops::pose_errors;
use grab_core::detect::tracker::DetectorParams;
use grab_core::detect::Shape;
use grab_core::geometry::{Pose, StereoRig};
use grab_core::model::blob::Model;
use grab_core::vision::cns::{cns_len, CnsImage};
use serde_json::{json, Value};

use super::detect::{
    check_sizes, detect_pair, draw_detection, CnsLevels, MAX_POINTS, MAX_VERTICES,
};
use super::model::model_bytes;
use super::CmdResult;
use crate::cli_err;
use crate::figures::{draw_contour, line_plot_svg, write_text, xml, Rgb, Series};
use crate::formats::calib::{parse_pose, read_calibration};
use crate::formats::image::{read_gray, GrayBuf};
use crate::model_build::parse_up_axis;

/// Arguments of `grab eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Folder of scenes (`DIR/NNN/{left.pgm,right.pgm,calib.json,truth.json}`), positives and
    /// negatives mixed as their `truth.json` says; repeat for more folders.
    #[arg(long, required = true)]
    dataset: Vec<PathBuf>,
    /// More folders of scenes, typically negatives from `grab dataset --negatives`.
    #[arg(long)]
    negatives: Vec<PathBuf>,
    /// The object: OBJ mesh or model blob; default: the built-in mug.
    #[arg(long)]
    model: Option<PathBuf>,
    /// The mesh axis that points up when the object stands (OBJ input only).
    #[arg(long, default_value = "z")]
    up_axis: String,
    /// Response floor of a detection (the orientation contrast decides; see `--min-contrast`).
    #[arg(long, default_value_t = grab_core::detect::tracker::ACCEPT_RESPONSE)]
    threshold: f32,
    /// Orientation contrast threshold of a detection (the operating point; default: the
    /// detector's calibrated one).
    #[arg(long)]
    min_contrast: Option<f32>,
    /// Scenes on the contact sheet of the worst.
    #[arg(long, default_value_t = 8)]
    worst: usize,
    /// Largest origin error of a correct detection, mm.
    #[arg(long, default_value_t = 10.0)]
    max_error_mm: f32,
    /// Smallest unhidden fraction of the object in each image for "fully visible".
    #[arg(long, default_value_t = 0.95)]
    min_visible: f32,
    /// Folder for the pictures (PR curve, convergence, per-scene detections).
    #[arg(long, default_value = "out/eval")]
    out: PathBuf,
    /// Refinement starts per cell of the convergence table and scene (0: skip the table).
    #[arg(long, default_value_t = 10)]
    convergence_tries: u32,
    /// Fully visible scenes used for the convergence table.
    #[arg(long, default_value_t = 10)]
    convergence_scenes: usize,
    /// The convergence table's refinement: the search's full refinement with this start scan
    /// (`LocalParams::start_scan_blocks`: blocks each way scanned before refining, and a restart
    /// from the unscanned start; 0: none, as the search itself).
    #[arg(long, default_value_t = 3)]
    start_scan_blocks: u32,
    /// The convergence table's refinement also restarts from the start turned upright (its up
    /// axis along the calibration's, `LocalParams::upright_restart`: the prior the global search
    /// uses), the better by evidence wins.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    upright_restart: bool,
    /// The convergence table's rotation offsets (rows), degrees, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = ANGLES_DEG)]
    convergence_angles: Vec<f32>,
    /// The convergence table's translation offsets (columns), mm, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = OFFSETS_MM)]
    convergence_offsets: Vec<f32>,
    /// Also write each convergence start as a JSON line to this file: its scene, offsets,
    /// the errors of the start and of the refined pose, and the refined response.
    #[arg(long)]
    convergence_log: Option<PathBuf>,
    /// Also write `OUT/scenes/NNN.png`, each detection over its pair.
    #[arg(long)]
    pictures: bool,
}

struct Scene {
    name: String,
    rig: StereoRig,
    left: GrayBuf,
    right: GrayBuf,
    truth: Option<Pose>,
    fully_visible: bool,
    /// The least fraction of the object either camera sees (1 without `visible`).
    seen: f32,
    /// Handle pixels seen in the camera that sees fewer (`None`: not recorded).
    handle_px: Option<u32>,
    /// The style (`truth.json`'s, or the folder's name).
    style: String,
    /// The scene's own mesh, if it has one.
    mesh: Option<PathBuf>,
}

fn read_scene(dir: &Path, min_visible: f32) -> CmdResult<Scene> {
    let rig = read_calibration(&dir.join("calib.json"))?;
    let image = |name: &str| -> CmdResult<GrayBuf> {
        let pgm = dir.join(format!("{name}.pgm"));
        if pgm.exists() {
            read_gray(&pgm)
        } else {
            read_gray(&dir.join(format!("{name}.png")))
        }
    };
    let (left, right) = (image("left")?, image("right")?);
    check_sizes(&rig, [(&left, dir), (&right, dir)])?;
    let path = dir.join("truth.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| cli_err!("cannot read {}: {e}", path.display()))?;
    let v: Value = serde_json::from_str(&text).map_err(|e| cli_err!("{}: {e}", path.display()))?;
    let found = v
        .get("found")
        .and_then(Value::as_bool)
        .ok_or_else(|| cli_err!("{}: no boolean \"found\"", path.display()))?;
    let truth = if found {
        let p = v
            .get("model_in_left")
            .ok_or_else(|| cli_err!("{}: \"found\" without \"model_in_left\"", path.display()))?;
        Some(parse_pose(p).map_err(|e| cli_err!("{}: model_in_left: {e}", path.display()))?)
    } else {
        None
    };
    let vis = v.get("visible");
    let f = |k: &str| {
        vis.and_then(|vis| vis.get(k))
            .and_then(Value::as_f64)
            .unwrap_or(1.0) as f32
    };
    let in_view = vis
        .and_then(|vis| vis.get("in_view"))
        .and_then(Value::as_bool)
        .unwrap_or(true);
    let fully_visible = in_view && f("left") >= min_visible && f("right") >= min_visible;
    let seen = (f("left") * f("in_image_left")).min(f("right") * f("in_image_right"));
    let handle_px = vis
        .and_then(|vis| vis.get("handle_px"))
        .and_then(Value::as_array)
        .and_then(|a| a.iter().map(Value::as_u64).collect::<Option<Vec<_>>>())
        .and_then(|a| a.into_iter().min())
        .map(|m| m as u32);
    let style = v
        .get("style")
        .and_then(Value::as_str)
        .map(String::from)
        .unwrap_or_else(|| {
            dir.parent()
                .and_then(|p| p.file_name())
                .map_or("default".into(), |n| n.to_string_lossy().into_owned())
        });
    let mesh = v.get("mesh").and_then(Value::as_str).map(|m| dir.join(m));
    Ok(Scene {
        name: dir.display().to_string(),
        rig,
        left,
        right,
        truth,
        fully_visible,
        seen,
        handle_px,
        style,
        mesh,
    })
}

/// The scene folders of `root` (sub-folders holding a `truth.json`), sorted by name.
fn scene_dirs(root: &Path) -> CmdResult<Vec<PathBuf>> {
    let entries =
        std::fs::read_dir(root).map_err(|e| cli_err!("cannot read {}: {e}", root.display()))?;
    let mut dirs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("truth.json").is_file())
        .collect();
    dirs.sort();
    if dirs.is_empty() {
        return Err(cli_err!(
            "{}: no scenes (sub-folders with truth.json; `grab dataset` writes them)",
            root.display()
        ));
    }
    Ok(dirs)
}

/// Median and 90th percentile (nearest rank) of `v`; `null`s when empty.
fn stats(v: &[f64]) -> Value {
    if v.is_empty() {
        return json!({"median": null, "p90": null, "n": 0});
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let q = |p: f64| s[((p * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
    json!({"median": q(0.5), "p90": q(0.9), "n": s.len()})
}

struct Outcome {
    response: f32,
    correct: bool,
    fully_visible: bool,
    positive: bool,
}

/// What `grab eval` keeps of a scene for the per-style tables.
#[derive(Clone, Debug)]
struct Scored {
    style: String,
    positive: bool,
    fully_visible: bool,
    seen: f32,
    /// The decision's score: the orientation contrast (−1 below the response floor).
    score: f32,
    /// Position within the limit (ignoring the decision).
    located: bool,
    translation_mm: f32,
    turn_known: bool,
    /// |turn error|, degrees.
    turn_deg: f32,
    handle_visible: bool,
}

/// Handle pixels (in the camera that sees fewer) from which the handle counts as visible.
const HANDLE_VISIBLE_PX: u32 = 150;

/// True-positive and false-positive rates over the thresholds of `scored` (fully visible
/// positives, correct only where located, against negatives): `(threshold, tpr, fpr)`, from the
/// strictest threshold down.
fn roc(scored: &[&Scored]) -> Vec<(f32, f64, f64)> {
    let pos = scored
        .iter()
        .filter(|s| s.positive && s.fully_visible)
        .count();
    let neg = scored.iter().filter(|s| !s.positive).count();
    let mut t: Vec<f32> = scored.iter().map(|s| s.score).collect();
    t.sort_by(|a, b| b.total_cmp(a));
    t.dedup();
    let mut out = vec![(f32::INFINITY, 0.0, 0.0)];
    for &th in &t {
        let tp = scored
            .iter()
            .filter(|s| s.positive && s.fully_visible && s.located && s.score >= th)
            .count();
        let fp = scored
            .iter()
            .filter(|s| !s.positive && s.score >= th)
            .count();
        out.push((
            th,
            tp as f64 / pos.max(1) as f64,
            fp as f64 / neg.max(1) as f64,
        ));
    }
    out
}

/// Area under an ROC curve (trapezoids).
fn auc(curve: &[(f32, f64, f64)]) -> f64 {
    let mut a = 0.0;
    for w in curve.windows(2) {
        a += (w[1].2 - w[0].2) * (w[1].1 + w[0].1) * 0.5;
    }
    // Close the curve at (1, last tpr).
    if let Some(l) = curve.last() {
        a += (1.0 - l.2) * l.1;
    }
    a
}

/// Precision of detections at `th`: correct (located positives) over all above it. Positives
/// that are not located count as false detections, as partly hidden positives do not count.
fn precision_at(scored: &[&Scored], th: f32) -> Option<f64> {
    let above: Vec<&&Scored> = scored
        .iter()
        .filter(|s| s.score >= th && (!s.positive || s.fully_visible))
        .collect();
    if above.is_empty() {
        return None;
    }
    let ok = above.iter().filter(|s| s.positive && s.located).count();
    Some(ok as f64 / above.len() as f64)
}

/// Precision the leave-one-style-out operating point keeps on the other styles.
const LOSO_PRECISION: f64 = 0.97;

/// The lowest threshold at which `scored` keeps [`LOSO_PRECISION`] (and every stricter one too).
fn operating_point(scored: &[&Scored]) -> f32 {
    let mut t: Vec<f32> = scored.iter().map(|s| s.score).collect();
    t.sort_by(|a, b| b.total_cmp(a));
    t.dedup();
    let mut best = t.first().copied().unwrap_or(0.0);
    for &th in &t {
        match precision_at(scored, th) {
            Some(p) if p >= LOSO_PRECISION => best = th,
            Some(_) => break,
            None => {}
        }
    }
    best
}

/// The rates of `scored` at threshold `th`.
fn rates_at(scored: &[&Scored], th: f32) -> Value {
    let frac = |hit: usize, n: usize| {
        if n == 0 {
            Value::Null
        } else {
            json!(hit as f64 / n as f64)
        }
    };
    let fully: Vec<&&Scored> = scored
        .iter()
        .filter(|s| s.positive && s.fully_visible)
        .collect();
    let partly: Vec<&&Scored> = scored
        .iter()
        .filter(|s| s.positive && !s.fully_visible && s.seen >= 0.5)
        .collect();
    let found = |v: &[&&Scored]| v.iter().filter(|s| s.located && s.score >= th).count();
    let detected: Vec<&&Scored> = scored
        .iter()
        .filter(|s| s.positive && s.located && s.score >= th)
        .collect();
    let err: Vec<f64> = detected
        .iter()
        .filter(|s| s.fully_visible)
        .map(|s| s.translation_mm as f64)
        .collect();
    let handle: Vec<&&&Scored> = detected.iter().filter(|s| s.handle_visible).collect();
    let known = handle.iter().filter(|s| s.turn_known).count();
    let within = handle
        .iter()
        .filter(|s| s.turn_known && s.turn_deg <= 15.0)
        .count();
    let hidden: Vec<&&&Scored> = detected.iter().filter(|s| !s.handle_visible).collect();
    let hidden_known = hidden.iter().filter(|s| s.turn_known).count();
    let hidden_known_wrong = hidden
        .iter()
        .filter(|s| s.turn_known && s.turn_deg > 15.0)
        .count();
    let negatives = scored.iter().filter(|s| !s.positive).count();
    let false_alarms = scored
        .iter()
        .filter(|s| !s.positive && s.score >= th)
        .count();
    json!({
        "threshold": th,
        "fully_visible": fully.len(),
        "found_fully_visible": frac(found(&fully), fully.len()),
        "precision": precision_at(scored, th),
        "partly_hidden": partly.len(),
        "found_partly_hidden": frac(found(&partly), partly.len()),
        "negatives": negatives,
        "false_alarms": false_alarms,
        "translation_mm": stats(&err),
        "handle_visible": handle.len(),
        "turn_known_handle_visible": frac(known, handle.len()),
        "turn_within_15deg_of_known": frac(within, known),
        "turn_within_15deg_handle_visible": frac(within, handle.len()),
        "handle_hidden": hidden.len(),
        "turn_known_handle_hidden": frac(hidden_known, hidden.len()),
        "turn_known_wrong_handle_hidden": hidden_known_wrong,
    })
}

/// Precision and recall at every distinct threshold (fully visible positives and negatives).
fn pr_curve(outcomes: &[Outcome]) -> Vec<(f32, f64, f64)> {
    let relevant: Vec<&Outcome> = outcomes
        .iter()
        .filter(|o| !o.positive || o.fully_visible)
        .collect();
    let positives = relevant.iter().filter(|o| o.positive).count();
    let mut thresholds: Vec<f32> = relevant.iter().map(|o| o.response).collect();
    thresholds.sort_by(f32::total_cmp);
    thresholds.dedup();
    thresholds
        .iter()
        .map(|&t| {
            let above: Vec<&&Outcome> = relevant.iter().filter(|o| o.response >= t).collect();
            let tp = above.iter().filter(|o| o.positive && o.correct).count();
            let precision = if above.is_empty() {
                1.0
            } else {
                tp as f64 / above.len() as f64
            };
            let recall = if positives == 0 {
                0.0
            } else {
                tp as f64 / positives as f64
            };
            (t, precision, recall)
        })
        .collect()
}

/// A random unit vector from a small deterministic generator.
fn unit(state: &mut u64) -> Vec3 {
    loop {
        let mut c = [0.0f32; 3];
        for x in c.iter_mut() {
            *state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            *x = ((*state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0;
        }
        let v = Vec3::from_array(c);
        let l = v.length();
        if l > 0.05 && l <= 1.0 {
            return v / l;
        }
    }
}

/// Δangle (deg) and Δtranslation (mm) of the default convergence table.
const ANGLES_DEG: [f32; 6] = [0.0, 5.0, 10.0, 20.0, 30.0, 45.0];
const OFFSETS_MM: [f32; 7] = [0.0, 5.0, 10.0, 20.0, 30.0, 40.0, 50.0];
/// A refinement has converged when it ends this close to the truth.
const CONVERGED_MM: f32 = 5.0;
const CONVERGED_UP_DEG: f32 = 5.0;

/// The rows and columns of a convergence table and where to log its starts.
struct ConvergenceCells<'a> {
    angles_deg: &'a [f32],
    offsets_mm: &'a [f32],
    log: Option<&'a mut dyn std::io::Write>,
}

/// Errors of `pose` against `truth` for the convergence log: translation (and its part along
/// the viewing ray), up and turn about up.
fn log_errors(truth: &Pose, pose: &Pose, up: Vec3) -> Value {
    let e = pose_errors(truth, pose, up);
    let ray = truth.translation.normalize_or(Vec3::Z);
    json!({
        "translation_mm": e.translation * 1000.0,
        "along_ray_mm": (pose.translation - truth.translation).dot(ray) * 1000.0,
        "up_deg": e.up.to_degrees(),
        "about_up_deg": e.about_up.to_degrees(),
    })
}

/// Success counts `[angle][offset]` of refinements started around the truth of `scene`. Each
/// cell draws its starts from its own generator (seeded by `seed` and the cell's offsets), so a
/// cell's starts do not depend on which other cells are in the table.
fn convergence(
    model: &Model<'_>,
    scene: &Scene,
    tries: u32,
    refine_params: &LocalParams,
    seed: u64,
    cells: &mut ConvergenceCells<'_>,
) -> CmdResult<Vec<Vec<u32>>> {
    let truth = scene.truth.expect("positives only");
    let levels = CnsLevels::compute(&scene.left, &scene.right)?;
    let mut scorer = levels.scorer(model, scene.rig)?;
    let mut table = vec![vec![0u32; cells.offsets_mm.len()]; cells.angles_deg.len()];
    for (ai, &a) in cells.angles_deg.iter().enumerate() {
        for (oi, &o) in cells.offsets_mm.iter().enumerate() {
            let mut state = seed
                ^ (u64::from(a.to_bits()) << 32 | u64::from(o.to_bits()))
                    .wrapping_mul(0x9E37_79B9_7F4A_7C15);
            for t in 0..tries {
                let axis = unit(&mut state);
                let dir = unit(&mut state);
                let rot = Mat3::from_axis_angle(axis, a.to_radians());
                let start = Pose::new(rot * truth.rotation, truth.translation + dir * (o / 1000.0));
                let got = refine(scorer.as_mut(), Shape::Full, &start, refine_params);
                let e = pose_errors(&truth, &got.pose, model.up());
                let converged =
                    e.translation * 1000.0 <= CONVERGED_MM && e.up.to_degrees() <= CONVERGED_UP_DEG;
                if converged {
                    table[ai][oi] += 1;
                }
                if let Some(w) = cells.log.as_mut() {
                    let line = json!({
                        "scene": scene.name,
                        "angle_deg": a,
                        "offset_mm": o,
                        "try": t,
                        "start": log_errors(&truth, &start, model.up()),
                        "refined": log_errors(&truth, &got.pose, model.up()),
                        "response": got.response,
                        "points": got.points,
                        "converged": converged,
                    });
                    writeln!(w, "{line}")?;
                }
            }
        }
    }
    Ok(table)
}

/// The convergence table as an SVG: one coloured cell per (Δangle, Δtranslation).
fn convergence_svg(
    prob: &[Vec<f64>],
    angles_deg: &[f32],
    offsets_mm: &[f32],
    tries: u32,
    scenes: usize,
) -> String {
    let (cw, ch, ml, mt) = (70.0, 36.0, 90.0, 60.0);
    let (w, h) = (
        ml + cw * offsets_mm.len() as f64 + 20.0,
        mt + ch * angles_deg.len() as f64 + 50.0,
    );
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"10\" y=\"22\" font-size=\"15\">{}</text>\n",
        xml(&format!(
            "Refinement converges (≤{CONVERGED_MM} mm, up ≤{CONVERGED_UP_DEG}°): {tries} starts × {scenes} scenes per cell"
        ))
    );
    for (oi, o) in offsets_mm.iter().enumerate() {
        s += &format!(
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{o} mm</text>\n",
            ml + cw * (oi as f64 + 0.5),
            mt - 8.0
        );
    }
    for (ai, a) in angles_deg.iter().enumerate() {
        let y = mt + ch * ai as f64;
        s += &format!(
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{a}°</text>\n",
            ml - 8.0,
            y + ch * 0.6
        );
        for (oi, p) in prob[ai].iter().enumerate() {
            let x = ml + cw * oi as f64;
            let g = (255.0 * p) as u8;
            let r = (255.0 * (1.0 - p)) as u8;
            s += &format!(
                "<rect x=\"{x}\" y=\"{y}\" width=\"{cw}\" height=\"{ch}\" fill=\"rgb({r},{g},80)\" stroke=\"white\"/>\n<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{:.0}%</text>\n",
                x + cw * 0.5,
                y + ch * 0.6,
                p * 100.0
            );
        }
    }
    s += &format!(
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">start offset: translation (columns), rotation about a random axis (rows)</text>\n</svg>\n",
        w / 2.0,
        h - 15.0
    );
    s
}

/// A model blob per mesh: the default (`None`) and each scene's own `mesh.obj`.
struct Models {
    blobs: std::collections::HashMap<Option<PathBuf>, Vec<u8>>,
}

impl Models {
    fn blob(&mut self, mesh: &Option<PathBuf>) -> CmdResult<&[u8]> {
        if !self.blobs.contains_key(mesh) {
            let p = mesh.as_ref().expect("the default model is made first");
            let bytes = model_bytes(p, Vec3::Z)?;
            self.blobs.insert(mesh.clone(), bytes);
        }
        Ok(&self.blobs[mesh])
    }
}

/// A contact sheet tile: the left image with a contour, halved.
fn tile(model: &Model<'_>, scene: &Scene, pose: &Pose, color: [u8; 3]) -> CmdResult<Rgb> {
    let l = &scene.left;
    let n = cns_len(l.width, l.height).ok_or_else(|| cli_err!("image too large"))?;
    let flat = vec![128u8; n];
    let cns = CnsImage::new_checked(&flat, l.width, l.height).map_err(|e| cli_err!("{e}"))?;
    let mut scorer: Box<ModelScorer<'_, MAX_VERTICES, MAX_POINTS>> =
        Box::new(ModelScorer::new(model, scene.rig, cns, cns));
    let mut img = Rgb::from_gray(&l.data, l.width, l.height);
    if let Some((lp, _)) = scorer.contours(Shape::Full, pose) {
        draw_contour(&mut img, lp, 0.0, color);
    }
    Ok(img.halved())
}

/// Run `grab eval`.
pub fn run(a: &EvalArgs) -> CmdResult {
    let up = parse_up_axis(&a.up_axis).map_err(|e| cli_err!("--up-axis: {e}"))?;
    let bytes = match &a.model {
        Some(p) => model_bytes(p, up)?,
        None => super::model::builtin_mug_model()?,
    };
    let mut models = Models {
        blobs: [(None, bytes)].into_iter().collect(),
    };
    let mut dirs = Vec::new();
    for d in a.dataset.iter().chain(&a.negatives) {
        dirs.extend(scene_dirs(d)?);
    }
    std::fs::create_dir_all(&a.out)
        .map_err(|e| cli_err!("cannot create {}: {e}", a.out.display()))?;
    if a.pictures {
        std::fs::create_dir_all(a.out.join("scenes"))?;
    }
    let mut params = DetectorParams::default();
    if let Some(c) = a.min_contrast {
        params.decision.min_contrast = c;
    }
    let min_contrast = params.decision.min_contrast;
    let mut outcomes = Vec::new();
    let mut scored = Vec::new();
    let mut per_scene = Vec::new();
    let (mut et, mut eu, mut ey) = (Vec::new(), Vec::new(), Vec::new());
    let mut search_us = Vec::new();
    let mut convergence_pool = Vec::new();
    // (badness, scene index, detected pose) of positives, for the contact sheet.
    let mut worst: Vec<(f32, usize, Pose)> = Vec::new();
    let pb = progress(dirs.len() as u64, "grab eval: scenes");
    for (i, dir) in dirs.iter().enumerate() {
        let scene = read_scene(dir, a.min_visible)?;
        // A scene with its own mesh is searched for it (the default model otherwise).
        let key = if a.model.is_none() {
            scene.mesh.clone()
        } else {
            None
        };
        let blob = models.blob(&key)?;
        let model = Model::from_bytes(blob).map_err(|e| cli_err!("model: {e}"))?;
        let d = detect_pair(&model, scene.rig, &scene.left, &scene.right, &params)?;
        search_us.push(d.search_us);
        let score = if d.response >= a.threshold {
            d.contrast
        } else {
            -1.0
        };
        let found = score >= min_contrast;
        let mut entry = json!({
            "scene": dir.display().to_string(),
            "style": scene.style,
            "response": d.response,
            "contrast": d.contrast,
            "turn_known": d.turn_known,
            "turn_margin": d.turn_margin,
            "sectors": d.sectors.iter().map(|v| if v.is_nan() { Value::Null } else { json!(v) }).collect::<Vec<_>>(),
            "found": found,
            "search_us": d.search_us,
        });
        let mut correct = false;
        let mut item = Scored {
            style: scene.style.clone(),
            positive: scene.truth.is_some(),
            fully_visible: scene.fully_visible,
            seen: scene.seen,
            score,
            located: false,
            translation_mm: f32::NAN,
            turn_known: d.turn_known,
            turn_deg: f32::NAN,
            handle_visible: false,
        };
        if let Some(truth) = scene.truth {
            let e = pose_errors(&truth, &d.pose, model.up());
            let located = e.translation * 1000.0 <= a.max_error_mm;
            correct = found && located;
            item.located = located;
            item.translation_mm = e.translation * 1000.0;
            item.turn_deg = e.about_up.to_degrees().abs();
            item.handle_visible = scene.handle_px.is_some_and(|p| p >= HANDLE_VISIBLE_PX);
            entry["fully_visible"] = json!(scene.fully_visible);
            entry["seen"] = json!(scene.seen);
            entry["handle_px"] = json!(scene.handle_px);
            entry["correct"] = json!(correct);
            entry["translation_error_mm"] = json!(e.translation * 1000.0);
            entry["up_error_deg"] = json!(e.up.to_degrees());
            entry["about_up_error_deg"] = json!(e.about_up.to_degrees());
            // Where the search's candidates were against the truth: is the object among the
            // scan's kept positions, and does its depth sweep and proxy refinement find it?
            let k = scene.rig.left;
            let truth_px = k.project(truth.translation);
            entry["candidates"] = d
                .candidates
                .iter()
                .map(|(c, r)| {
                    json!({
                        "pixel": [c.pixel.x, c.pixel.y],
                        "pixels_from_truth": truth_px.map(|t| (t - c.pixel).length()),
                        "response": c.response,
                        "refined_error_mm": r.map(|r| (r.pose.translation - truth.translation).length() * 1000.0),
                        "refined_response": r.map(|r| r.response),
                    })
                })
                .collect::<Vec<_>>()
                .into();
            if found && scene.fully_visible {
                et.push((e.translation * 1000.0) as f64);
                eu.push(e.up.to_degrees() as f64);
                ey.push(e.about_up.to_degrees().abs() as f64);
            }
            // Worst first: missed (by how little contrast), then by position error, then a known
            // turn that is wrong.
            let badness = if !correct {
                1000.0 + (min_contrast - score).max(0.0) + item.translation_mm.min(500.0)
            } else {
                item.translation_mm + if d.turn_known { item.turn_deg } else { 0.0 }
            };
            if scene.seen >= 0.5 {
                worst.push((badness, i, d.pose));
            }
        }
        if a.pictures {
            let path = a.out.join("scenes").join(format!("{i:03}.png"));
            draw_detection(
                &model,
                scene.rig,
                (&scene.left, &scene.right),
                &d.pose,
                found,
                &path,
            )?;
        }
        outcomes.push(Outcome {
            response: score,
            correct,
            fully_visible: scene.fully_visible,
            positive: scene.truth.is_some(),
        });
        scored.push(item);
        per_scene.push(entry);
        if scene.truth.is_some()
            && scene.fully_visible
            && key.is_none()
            && convergence_pool.len() < a.convergence_scenes
        {
            convergence_pool.push(scene);
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let default_bytes = models.blobs[&None].clone();
    let model = Model::from_bytes(&default_bytes).map_err(|e| cli_err!("model: {e}"))?;
    let count = |f: &dyn Fn(&Outcome) -> bool| outcomes.iter().filter(|o| f(o)).count();
    let positives = count(&|o| o.positive);
    let fully = count(&|o| o.positive && o.fully_visible);
    let negatives = count(&|o| !o.positive);
    let rate = |hit: usize, n: usize| {
        if n == 0 {
            Value::Null
        } else {
            json!(hit as f64 / n as f64)
        }
    };
    let th = min_contrast;
    let hits_fully = count(&|o| o.positive && o.fully_visible && o.correct);
    let hits_all = count(&|o| o.positive && o.correct);
    let false_alarms = count(&|o| o.response >= th && !o.correct);
    let above = count(&|o| o.response >= th && (!o.positive || o.fully_visible));
    let fp_relevant =
        count(&|o| o.response >= th && !o.correct && (!o.positive || o.fully_visible));
    let precision = if above == 0 {
        Value::Null
    } else {
        json!(1.0 - fp_relevant as f64 / above as f64)
    };

    // Per style: ROC, and the leave-one-style-out operating point.
    let mut styles: Vec<String> = scored.iter().map(|s| s.style.clone()).collect();
    styles.sort();
    styles.dedup();
    const COLORS: [&str; 10] = [
        "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
        "#bcbd22", "#17becf",
    ];
    let mut per_style = Vec::new();
    let mut curves = Vec::new();
    for st in &styles {
        let own: Vec<&Scored> = scored.iter().filter(|s| &s.style == st).collect();
        let others: Vec<&Scored> = scored.iter().filter(|s| &s.style != st).collect();
        let curve = roc(&own);
        let loso = if others.iter().any(|s| !s.positive) && !others.is_empty() {
            Some(operating_point(&others))
        } else {
            None
        };
        per_style.push(json!({
            "style": st,
            "scenes": own.len(),
            "auc": if own.iter().any(|s| !s.positive) { json!(auc(&curve)) } else { Value::Null },
            "at_default": rates_at(&own, th),
            "leave_one_out": loso.map(|t| rates_at(&own, t)),
        }));
        curves.push((st.clone(), curve));
    }
    let roc_path = a.out.join("roc.svg");
    let series: Vec<Series<'_>> = curves
        .iter()
        .enumerate()
        .filter(|(_, (st, _))| scored.iter().any(|s| &s.style == st && !s.positive))
        .map(|(i, (st, c))| Series {
            name: st,
            color: COLORS[i % COLORS.len()],
            points: c.iter().map(|&(_, tpr, fpr)| (fpr, tpr)).collect(),
        })
        .collect();
    write_text(
        &roc_path,
        &line_plot_svg(
            "ROC per style: orientation-contrast decision (fully visible mugs found at the right place vs scenes without one)",
            "false positive rate (scenes without the mug)",
            "true positive rate (fully visible mugs)",
            &series,
        ),
    )?;

    // The contact sheet of the worst scenes: detected (green found / red not) | truth (blue).
    worst.sort_by(|x, y| y.0.total_cmp(&x.0));
    worst.truncate(a.worst);
    let sheet_path = a.out.join("worst.png");
    if !worst.is_empty() {
        let mut rows = Vec::new();
        for &(_, i, pose) in &worst {
            let scene = read_scene(&dirs[i], a.min_visible)?;
            let key = if a.model.is_none() {
                scene.mesh.clone()
            } else {
                None
            };
            let blob = models.blob(&key)?;
            let m = Model::from_bytes(blob).map_err(|e| cli_err!("model: {e}"))?;
            let found = scored[i].score >= th && scored[i].located;
            let color = if found { [40, 220, 40] } else { [230, 60, 40] };
            let det = tile(&m, &scene, &pose, color)?;
            let truth = tile(&m, &scene, &scene.truth.expect("positive"), [60, 120, 255])?;
            rows.push(Rgb::side_by_side(&det, &truth, 4));
        }
        Rgb::stacked(&rows, 4).write_png(&sheet_path)?;
    }

    // Fig. 8: precision over recall.
    let curve = pr_curve(&outcomes);
    let pr_path = a.out.join("precision_recall.svg");
    let points: Vec<(f64, f64)> = curve.iter().map(|&(_, p, r)| (r, p)).collect();
    write_text(
        &pr_path,
        &line_plot_svg(
            &format!(
                "Precision over recall ({fully} fully visible scenes, {negatives} without the object)"
            ),
            "recall",
            "precision",
            &[Series {
                name: "threshold sweep",
                color: "#1f77b4",
                points,
            }],
        ),
    )?;

    // Fig. 9: convergence of refinement.
    let mut conv = Value::Null;
    if a.convergence_tries > 0 && !convergence_pool.is_empty() {
        let t = Instant::now();
        let refine_params = LocalParams {
            start_scan_blocks: a.start_scan_blocks,
            upright_restart: a.upright_restart,
            ..params.global.full_refine
        };
        let mut sum = vec![vec![0u32; a.convergence_offsets.len()]; a.convergence_angles.len()];
        let mut log_file = match &a.convergence_log {
            Some(p) => Some(std::io::BufWriter::new(
                std::fs::File::create(p)
                    .map_err(|e| cli_err!("cannot create {}: {e}", p.display()))?,
            )),
            None => None,
        };
        let pb = progress(convergence_pool.len() as u64, "grab eval: convergence");
        for (si, scene) in convergence_pool.iter().enumerate() {
            let table = convergence(
                &model,
                scene,
                a.convergence_tries,
                &refine_params,
                0x9E37_79B9 ^ si as u64,
                &mut ConvergenceCells {
                    angles_deg: &a.convergence_angles,
                    offsets_mm: &a.convergence_offsets,
                    log: log_file.as_mut().map(|w| w as &mut dyn std::io::Write),
                },
            )?;
            for (row, trow) in sum.iter_mut().zip(table) {
                for (c, tc) in row.iter_mut().zip(trow) {
                    *c += tc;
                }
            }
            pb.inc(1);
        }
        pb.finish_and_clear();
        if let Some(w) = log_file.as_mut() {
            w.flush()?;
        }
        let total = (a.convergence_tries as usize * convergence_pool.len()) as f64;
        let prob: Vec<Vec<f64>> = sum
            .iter()
            .map(|r| r.iter().map(|&c| c as f64 / total).collect())
            .collect();
        let path = a.out.join("convergence.svg");
        write_text(
            &path,
            &convergence_svg(
                &prob,
                &a.convergence_angles,
                &a.convergence_offsets,
                a.convergence_tries,
                convergence_pool.len(),
            ),
        )?;
        conv = json!({
            "angles_deg": a.convergence_angles,
            "offsets_mm": a.convergence_offsets,
            "probability": prob,
            "scenes": convergence_pool.len(),
            "tries_per_cell_and_scene": a.convergence_tries,
            "start_scan_blocks": a.start_scan_blocks,
            "upright_restart": a.upright_restart,
            "converged_if": {"translation_mm": CONVERGED_MM, "up_deg": CONVERGED_UP_DEG},
            "figure": path.display().to_string(),
            "seconds": t.elapsed().as_secs_f64(),
        });
    }
    let v = json!({
        "scenes": dirs.len(),
        "positives": positives,
        "fully_visible": fully,
        "negatives": negatives,
        "threshold": a.threshold,
        "min_contrast": th,
        "correct_if_error_mm_below": a.max_error_mm,
        "detection_rate_fully_visible": rate(hits_fully, fully),
        "detection_rate_all_positives": rate(hits_all, positives),
        "false_alarms": false_alarms,
        "precision_at_threshold": precision,
        "errors_fully_visible": {
            "translation_mm": stats(&et),
            "up_deg": stats(&eu),
            "about_up_deg": stats(&ey),
        },
        "search_us": stats(&search_us),
        "precision_recall": {
            "figure": pr_path.display().to_string(),
            "points": curve.iter().map(|&(t, p, r)| json!({"threshold": t, "precision": p, "recall": r})).collect::<Vec<_>>(),
        },
        "convergence": conv,
        "roc": {
            "figure": roc_path.display().to_string(),
            "leave_one_out_precision": LOSO_PRECISION,
            "per_style": per_style,
        },
        "worst": {
            "figure": (!worst.is_empty()).then(|| sheet_path.display().to_string()),
            "scenes": worst.iter().map(|w| dirs[w.1].display().to_string()).collect::<Vec<_>>(),
        },
        "per_scene": per_scene,
    });
    println!("{v}");
    eprintln!(
        "grab eval: wrote {} (ROC per style), {} (precision/recall), {}{}",
        roc_path.display(),
        pr_path.display(),
        if conv.is_null() {
            String::new()
        } else {
            format!(
                "{} (convergence), ",
                a.out.join("convergence.svg").display()
            )
        },
        if worst.is_empty() {
            "no contact sheet (no positives)".to_string()
        } else {
            format!("{} (worst scenes)", sheet_path.display())
        }
    );
    Ok(())
}

/// A progress bar on stderr like the reachability map build's (hidden when stderr is not a
/// terminal, so logs stay clean).
fn progress(n: u64, what: &str) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(n);
    pb.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{what} [{{elapsed_precise}}] {{bar:40}} {{pos}}/{{len}} eta {{eta}}"
        ))
        .expect("valid template"),
    );
    pb
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_of_known_values() {
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        let s = stats(&v);
        assert_eq!(s["median"], json!(5.0));
        assert_eq!(s["p90"], json!(9.0));
        assert_eq!(stats(&[])["median"], Value::Null);
    }

    #[test]
    fn pr_curve_counts_false_alarms_and_misses() {
        let o = |response, correct, positive| Outcome {
            response,
            correct,
            fully_visible: true,
            positive,
        };
        let outcomes = [
            o(0.9, true, true),
            o(0.8, false, false),
            o(0.7, true, true),
            o(0.3, false, true),
        ];
        let c = pr_curve(&outcomes);
        // Threshold 0.9: one true positive, precision 1, recall 1/3.
        let at = |t: f32| c.iter().find(|p| p.0 == t).copied().unwrap();
        assert_eq!(at(0.9), (0.9, 1.0, 1.0 / 3.0));
        assert_eq!(at(0.8), (0.8, 0.5, 1.0 / 3.0));
        assert_eq!(at(0.7), (0.7, 2.0 / 3.0, 2.0 / 3.0));
        assert_eq!(at(0.3), (0.3, 0.5, 2.0 / 3.0));
    }

    fn item(positive: bool, score: f32, located: bool) -> Scored {
        Scored {
            style: "s".into(),
            positive,
            fully_visible: true,
            seen: 1.0,
            score,
            located,
            translation_mm: 1.0,
            turn_known: true,
            turn_deg: 3.0,
            handle_visible: true,
        }
    }

    #[test]
    fn roc_and_the_operating_point_count_what_they_should() {
        let v = [
            item(true, 0.9, true),
            item(true, 0.8, true),
            item(false, 0.7, false),
            item(true, 0.6, false),
            item(true, 0.5, true),
            item(false, 0.2, false),
        ];
        let r: Vec<&Scored> = v.iter().collect();
        let c = roc(&r);
        // From the strictest: nothing, then 1/4 and 2/4 of the positives, then a negative.
        assert_eq!(c[0], (f32::INFINITY, 0.0, 0.0));
        assert_eq!(c[2], (0.8, 0.5, 0.0));
        assert_eq!(c[3], (0.7, 0.5, 0.5));
        // A positive found at the wrong place is no true positive.
        assert_eq!(c[4], (0.6, 0.5, 0.5));
        assert_eq!(c[5], (0.5, 0.75, 0.5));
        assert!((auc(&c) - 0.625).abs() < 1e-9, "{}", auc(&c));
        // Precision at 0.7: two right of three; at 0.8: all right.
        assert_eq!(precision_at(&r, 0.7), Some(2.0 / 3.0));
        assert_eq!(operating_point(&r), 0.8);
        let at = rates_at(&r, 0.5);
        assert_eq!(at["found_fully_visible"], json!(0.75));
        assert_eq!(at["false_alarms"], json!(1));
    }

    #[test]
    fn bad_dataset_folders_are_errors() {
        let dir = std::env::temp_dir().join(format!("grab-eval-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = scene_dirs(&dir).err().unwrap();
        assert!(e.0.contains("no scenes"), "{e}");
        let scene = dir.join("000");
        std::fs::create_dir_all(&scene).unwrap();
        std::fs::write(scene.join("truth.json"), "{\"found\": 3}").unwrap();
        let e = read_scene(&scene, 0.95).err().unwrap();
        assert!(e.0.contains("calib.json"), "{e}");
        assert!(scene_dirs(&dir.join("missing")).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
