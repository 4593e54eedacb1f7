//! Whether a found pose is the object, and whether its turn about up is known.
//!
//! **Is it there?** The stereo response alone does not transfer between looks: the CNS image is
//! contrast-normalised, so any texture or sensor noise has |cns| ≈ 1 in random directions and
//! gives *any* contour a response of about ½, while a faint edge of a white mug on a white table
//! scores little more. What does transfer is whether the edges run *along* the contour: the
//! orientation contrast `(n·cns)² − (n⊥·cns)²` of a contour point (normal `n`, and the same
//! point with the normal turned by 90°) is ≈ 0 on texture and noise of any strength and ≈ the
//! response on real edges, whatever their contrast. And a mug fitted to the straight edges of a
//! box or a stripe texture matches its sides but not its round bottom or rim: so the contrast is
//! taken per sector of the outline (by direction from its centroid, both cameras,
//! [`StereoScorer::sector_contrast`]) and the sectors are averaged — every part of the outline
//! weighs the same, however many points it has; sectors cut off by the image border have no
//! points and do not count, so a partly visible mug is judged on what shows. The decision is
//! `balanced contrast ≥ min_contrast`, the threshold chosen by `grab eval` leaving one style out
//! (`grab eval` on 14 styles of `grab dataset`: ROC area 0.995 over fully visible mugs against
//! scenes without one; the response's was 0.95, the whole-contour contrast's 0.992).
//!
//! **Where is the handle?** A mug's contour only changes with its turn about up where the handle
//! shows. [`turn_check`] scores the full model at turns all round the found pose, and the turn is
//! known only when the best turn beats every turn more than [`DecisionParams::turn_exclude`] away
//! by a clear margin; with the handle hidden behind the body (or cut off, or not matched) every
//! turn scores alike and the turn is *unknown* rather than guessed. A better turn found on the way
//! is handed back for refinement.

use super::local::{refine, LocalParams, Refined};
use super::pose_ops::{object_axes, rotate_about_origin, shift_in_image};
use super::{block_max, evidence, Scan, Shape, StereoScorer, BLOCK};
use crate::geometry::Pose;

/// A search result judged: refined again from a better turn if [`turn_check`] found one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Judged {
    /// The (possibly re-refined) result; its `blocks` include the judging.
    pub refined: Refined,
    /// Its balanced orientation contrast ([`balanced_contrast`]): the decision's score.
    pub contrast: f32,
    /// Its turn.
    pub turn: TurnCheck,
}

impl Judged {
    /// Whether it passes `min_response` and the contrast threshold.
    pub fn accepted(&self, min_response: f32, params: &DecisionParams) -> bool {
        self.refined.response >= min_response && self.contrast >= params.min_contrast
    }
}

/// Judge the global search's result `r`: check its turn, refine from a better turn with `full`
/// (the better by evidence stays, checked again), and score its orientation contrast.
pub fn judge<S: StereoScorer>(
    scorer: &mut S,
    r: Refined,
    full: &LocalParams,
    params: &DecisionParams,
) -> Judged {
    let mut blocks = r.blocks;
    let mut r = r;
    let mut turn = turn_check(scorer, &r.pose, params);
    blocks += turn.blocks;
    if let Some(start) = turn.better {
        let again = refine(scorer, Shape::Full, &start, full);
        blocks += again.blocks;
        let tau = full.evidence_threshold;
        if evidence(again.response, again.points, tau) > evidence(r.response, r.points, tau) {
            r = again;
            turn = turn_check(scorer, &r.pose, params);
            blocks += turn.blocks;
        }
    }
    let contrast = balanced_contrast(&scorer.sector_contrast(Shape::Full, &r.pose));
    blocks += 1;
    Judged {
        refined: Refined { blocks, ..r },
        contrast,
        turn,
    }
}

/// Settings of the decision.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecisionParams {
    /// Least orientation contrast of an accepted detection.
    pub min_contrast: f32,
    /// Turns about up tried by [`turn_check`] (all round).
    pub turn_samples: u32,
    /// Turns closer than this to the best (rad) are its own peak, not rivals.
    pub turn_exclude: f32,
    /// Least margin of the best turn's evidence over the best rival's, per contour point of the
    /// pose, for the turn to count as known.
    pub turn_margin: f32,
    /// Response above which a contour point counts as evidence in [`turn_check`].
    pub evidence_threshold: f32,
}

impl Default for DecisionParams {
    /// Calibrated by `grab eval` over the styles of `grab dataset` (leave one style out; see the
    /// README's figure table): balanced contrast 0.5; 72 turns, rivals beyond 30°, a margin of
    /// 0.02 per point.
    fn default() -> Self {
        DecisionParams {
            min_contrast: 0.5,
            turn_samples: 72,
            turn_exclude: 0.52,
            turn_margin: 0.02,
            evidence_threshold: super::local::EVIDENCE_THRESHOLD,
        }
    }
}

/// The mean of the sectors that have a value (−1 when none has): the decision's score.
///
/// ```
/// use grab_core::detect::decision::balanced_contrast;
/// let s = [0.8, 0.8, f32::NAN, 0.2, 0.8, 0.8, f32::NAN, 0.8];
/// assert!((balanced_contrast(&s) - 0.7).abs() < 1e-6);
/// assert_eq!(balanced_contrast(&[f32::NAN; 8]), -1.0);
/// ```
pub fn balanced_contrast(sectors: &[f32]) -> f32 {
    let (sum, n) = sectors
        .iter()
        .filter(|v| !v.is_nan())
        .fold((0.0, 0u32), |(s, n), v| (s + v, n + 1));
    if n == 0 {
        -1.0
    } else {
        sum / n as f32
    }
}

/// The orientation contrast of `shape` at `pose` (no shift) in the left camera over the whole
/// contour (the default of [`StereoScorer::sector_contrast`]).
pub fn orientation_contrast<S: StereoScorer + ?Sized>(
    scorer: &mut S,
    shape: Shape,
    pose: &Pose,
) -> f32 {
    let half = (BLOCK / 2) as i32;
    let scan = Scan {
        left_only: true,
        max_points: usize::MAX,
        orientation_contrast: true,
    };
    let mut at = 0.0;
    scorer.window(shape, pose, (-half, -half), (1, 1), scan, |_, _, g| {
        at = g[half as usize * BLOCK + half as usize];
    });
    at
}

/// What [`turn_check`] found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TurnCheck {
    /// Whether the turn about up is decided by the images.
    pub known: bool,
    /// The best turn's evidence minus the best rival's, per contour point.
    pub margin: f32,
    /// The best turn (with its best image shift), when it is not the given pose's own peak: a
    /// start to refine from.
    pub better: Option<Pose>,
    /// Blocks scored.
    pub blocks: u32,
}

/// Score the full model at `params.turn_samples` turns about up around `pose` (each at its best
/// 8×8 shift, both cameras) and decide whether the turn is known; see the module's notes.
pub fn turn_check<S: StereoScorer>(
    scorer: &mut S,
    pose: &Pose,
    params: &DecisionParams,
) -> TurnCheck {
    const MAX: usize = 360;
    let n = (params.turn_samples as usize).clamp(4, MAX);
    let up = scorer.up_in_model();
    let [axis, _, _] = object_axes(pose, up);
    let k = scorer.rig().left;
    let half = (BLOCK / 2) as i32;
    let mut grid = [0.0f32; BLOCK * BLOCK];
    let mut e = [f32::MIN; MAX];
    let mut shifted = [(0.0f32, 0.0f32); MAX];
    let mut own_points = 0u32;
    for (s, (slot, sh)) in e.iter_mut().zip(shifted.iter_mut()).enumerate().take(n) {
        let yaw = core::f32::consts::TAU * s as f32 / n as f32;
        let turned = rotate_about_origin(pose, axis, yaw);
        let points = scorer.block(Shape::Full, &turned, -half, -half, &mut grid);
        if s == 0 {
            own_points = points;
        }
        let (bi, bv) = block_max(&grid);
        *sh = (
            ((bi % BLOCK) as i32 - half) as f32,
            ((bi / BLOCK) as i32 - half) as f32,
        );
        *slot = if points == 0 {
            f32::MIN
        } else {
            evidence(bv, points, params.evidence_threshold)
        };
    }
    let best = (0..n).fold(0, |b, i| if e[i] > e[b] { i } else { b });
    let step = core::f32::consts::TAU / n as f32;
    let rival = (0..n)
        .filter(|&i| {
            let d = (i as i64 - best as i64).unsigned_abs() as usize;
            let d = d.min(n - d) as f32 * step;
            d > params.turn_exclude
        })
        .map(|i| e[i])
        .fold(f32::MIN, f32::max);
    let margin = if own_points == 0 || e[best] == f32::MIN {
        0.0
    } else if rival == f32::MIN {
        f32::MAX
    } else {
        (e[best] - rival) / own_points as f32
    };
    let own_peak = {
        let d = best.min(n - best) as f32 * step;
        d <= params.turn_exclude * 0.5
    };
    let better = (!own_peak).then(|| {
        let yaw = step * best as f32;
        let (dx, dy) = shifted[best];
        shift_in_image(&rotate_about_origin(pose, axis, yaw), &k, dx, dy)
    });
    TurnCheck {
        known: margin.is_finite() && margin >= params.turn_margin,
        margin,
        better,
        blocks: n as u32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::local::tests::Bump;
    use glam::Vec3;

    #[test]
    fn a_bump_with_a_handle_has_a_known_turn_and_without_one_does_not() {
        // `Bump` scores poses by closeness to the truth, its handle making the turn matter.
        let mut s = Bump::upright(Vec3::new(0.0, 0.02, 0.3), 0.7);
        let truth = s.truth;
        let p = DecisionParams::default();
        let c = turn_check(&mut s, &truth, &p);
        assert!(c.known && c.margin > p.turn_margin, "{c:?}");
        assert!(c.better.is_none());
        // Started half a turn off, the check hands back the true turn.
        let [axis, _, _] = object_axes(&truth, Vec3::Z);
        let wrong = rotate_about_origin(&truth, axis, 3.0);
        let c = turn_check(&mut s, &wrong, &p);
        let back = c.better.expect("a better turn");
        let e = crate::detect::pose_ops::pose_errors(&truth, &back, Vec3::Z);
        assert!(e.about_up.abs() < 0.1, "{e:?}");
        // A margin that cannot be reached: unknown.
        let strict = DecisionParams {
            turn_margin: 10.0,
            ..p
        };
        assert!(!turn_check(&mut s, &truth, &strict).known);
    }
}
