//! The global search heuristic (paper III.C), resumable so it can be spread over frames.
//!
//! The object is assumed roughly upright (the up direction comes with the calibration). The image
//! is covered by patches (64×48 by default); for each patch the rotationally symmetric proxy is
//! placed at several distances along the ray through the patch centre and all 64×48 shifts are
//! scored (as 8×8 blocks). The best few positions over all patches are re-centred, their distances
//! swept, and refined with the proxy; then the turn about the up axis comes from the full model at
//! several angles; then the full model is refined.

use glam::Vec2;
use heapless::Vec;

use super::local::{refine, start_scan, LocalParams, Refined};
use super::pose_ops::{object_axes, rotate_about_origin, shift_in_image, upright_pose};
use super::{block_max, evidence, Scan, Shape, StereoScorer, BLOCK};
use crate::geometry::Pose;

/// Largest number of search distances.
pub const MAX_DEPTHS: usize = 16;

/// Search distances of the default parameters.
pub const DEFAULT_DEPTHS: usize = 12;

/// Settings of the global search.
#[derive(Clone, Debug, PartialEq)]
pub struct GlobalParams {
    /// Patch width, pixels (a multiple of 8).
    pub patch_width: u32,
    /// Patch height, pixels (a multiple of 8).
    pub patch_height: u32,
    /// Distances from the left camera along each patch's centre ray, m.
    pub depths: Vec<f32, MAX_DEPTHS>,
    /// Refinement of the best proxy positions.
    pub proxy_refine: LocalParams,
    /// Turns about the up axis tried with the full model.
    pub yaw_samples: u32,
    /// Refinement of the full model at the end.
    pub full_refine: LocalParams,
    /// Smallest distance between two kept candidates, pixels.
    pub candidate_separation_px: f32,
    /// Score the patch scan in the left image alone (see [`Scan::left_only`]), by its
    /// orientation contrast ([`Scan::orientation_contrast`]).
    pub scan_left_only: bool,
    /// Contour points per camera in the patch scan (thinned evenly).
    pub scan_points: usize,
    /// Before its depth sweep, each candidate moves to its best image shift within this many
    /// 8×8 blocks each way at the scorer's coarsest level, at its distance and
    /// [`proxy_refine`](Self::proxy_refine)'s [`LocalParams::start_scan_depth`] nearer and
    /// farther (the start scan of [`LocalParams::start_scan_blocks`]); 0: none. The patch scan's
    /// non-maximum suppression keeps the best position within
    /// [`candidate_separation_px`](Self::candidate_separation_px), and near the object that is
    /// often its outline matched at a wrong distance, 20–40 px off the origin: farther than the
    /// sweep's and the refinement's 8×8 blocks reach.
    pub candidate_scan_blocks: u32,
    /// Depth sweep of each candidate: the distance along the candidate's viewing ray (of the
    /// left and of the right camera) is scanned from `1/(1+f)` to `1+f` times its own.
    pub sweep_fraction: f32,
    /// Disparity change between two sweep samples, pixels (at the scan's level).
    pub sweep_step_px: f32,
    /// The best turns about up that are refined with the full model.
    pub yaw_keep: u32,
}

impl Default for GlobalParams {
    /// 64×48 patches, 12 distances 0.15–0.47 m scored in the left image with 32 points, each
    /// candidate re-centred within 2 blocks at the coarsest level, a ±30 % depth sweep in 2 px
    /// disparity steps, 180 turns of which the best 3 are refined.
    fn default() -> Self {
        let mut depths = Vec::new();
        // 12 distances from 0.15 m to 0.47 m, evenly spaced in 1/distance: the outline's size,
        // like the disparity, goes with 1/distance, so each step moves it equally — about 5 px
        // at the rim of a mug, within reach of the half-resolution scan and the depth sweep
        // after it (16 distances found no more mugs on `grab eval`'s scenes and took a third
        // longer).
        let (near, far) = (0.15f32, 0.47f32);
        for i in 0..DEFAULT_DEPTHS {
            let t = i as f32 / (DEFAULT_DEPTHS - 1) as f32;
            let _ = depths.push(1.0 / (1.0 / near + t * (1.0 / far - 1.0 / near)));
        }
        GlobalParams {
            patch_width: 64,
            patch_height: 48,
            depths,
            proxy_refine: LocalParams {
                coarse_passes: 3,
                passes: 1,
                max_step_factor: 3.0,
                ..LocalParams::default()
            },
            yaw_samples: 180,
            full_refine: LocalParams {
                coarse_passes: 4,
                passes: 4,
                max_step_factor: 3.0,
                // No start scan here: the search's starts are already within a few pixels, and
                // the scan (3 blocks each way, `grab eval`'s convergence table: 0.91 instead of
                // 0.35 of the starts 40 mm off converge) would double the refinements' time.
                ..LocalParams::default()
            },
            // About a mug's radius at the far end of the search: with 16 px the 8 candidates
            // of a near scene could all lie on one distractor cylinder (`grab eval`: 34 of 35
            // fully visible mugs found instead of 33; 32 px found 33, 64 px found fewer of the
            // partly visible ones).
            candidate_separation_px: 48.0,
            scan_left_only: true,
            scan_points: 32,
            // 2 blocks: ±16 quarter-resolution pixels, ±64 px at full resolution (`grab eval` on
            // 250 fully visible mugs of 7 seeds: 236 found instead of 228, for 4 % more
            // instructions; 1 block found 233, 3 blocks 237 for 9 %).
            candidate_scan_blocks: 2,
            sweep_fraction: 0.3,
            // 2 px: with the re-centred candidates 238 of the 250 instead of 236, for 2 % more
            // instructions (1.5 px: 237).
            sweep_step_px: 2.0,
            yaw_keep: 3,
        }
    }
}

/// A scored pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// The pose (model in left camera).
    pub pose: Pose,
    /// Its stereo response.
    pub response: f32,
    /// Its origin's image position in the left camera.
    pub pixel: Vec2,
}

/// Progress of a search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SearchProgress {
    /// Patches remain: `done` of `total`.
    Scanning {
        /// Patches scored so far.
        done: u32,
        /// Patches in all.
        total: u32,
    },
    /// The search finished with this result.
    Finished(Refined),
}

/// Keep `c` among the `K` best, best first, with non-maximum suppression: of two candidates
/// closer than `separation` pixels only the better stays.
fn keep<const K: usize>(best: &mut Vec<Candidate, K>, c: Candidate, separation: f32) {
    if !c.response.is_finite() || c.response <= 0.0 {
        return;
    }
    // Non-maximum suppression: a nearby better candidate wins.
    if let Some(i) = best
        .iter()
        .position(|b| (b.pixel - c.pixel).length() < separation)
    {
        if best[i].response >= c.response {
            return;
        }
        best.remove(i);
    }
    let pos = best
        .iter()
        .position(|b| b.response < c.response)
        .unwrap_or(best.len());
    if pos >= K {
        return;
    }
    if best.is_full() {
        best.pop();
    }
    let _ = best.insert(pos, c);
}

/// A resumable global search keeping the `K` best proxy positions.
#[derive(Clone, Debug)]
pub struct GlobalSearch<const K: usize> {
    next_patch: u32,
    /// Patches of the last step's scan (0 before the first): what [`GlobalSearch::scans_only`]
    /// predicts from.
    total: u32,
    best: Vec<Candidate, K>,
    refined: Vec<Candidate, K>,
    blocks: u32,
}

impl<const K: usize> Default for GlobalSearch<K> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const K: usize> GlobalSearch<K> {
    /// A search at its first patch.
    pub const fn new() -> Self {
        GlobalSearch {
            next_patch: 0,
            total: 0,
            best: Vec::new(),
            refined: Vec::new(),
            blocks: 0,
        }
    }

    /// Start over.
    pub fn reset(&mut self) {
        self.next_patch = 0;
        self.best.clear();
        self.refined.clear();
        self.blocks = 0;
    }

    /// The candidates kept so far, best first.
    pub fn candidates(&self) -> &[Candidate] {
        &self.best
    }

    /// After the search finished: each candidate after its depth sweep and proxy refinement, in
    /// the order of [`GlobalSearch::candidates`] (for diagnostics).
    pub fn refined_candidates(&self) -> &[Candidate] {
        &self.refined
    }

    /// Blocks scored since the start.
    pub fn blocks(&self) -> u32 {
        self.blocks
    }

    /// Whether a [`GlobalSearch::step`] of `max_patches` would only scan, not finish, judged by
    /// the patch count of the last step with the same scorer geometry and parameters (`false`
    /// before the first step). A scanning step reads only the scan's level (the coarsest up to
    /// half resolution), so a frame that only scans can leave the other levels uncomputed; see
    /// [`GlobalSearch::step_scan`].
    pub fn scans_only(&self, max_patches: u32) -> bool {
        self.total != 0 && self.next_patch.saturating_add(max_patches) < self.total
    }

    fn patches<S: StereoScorer>(scorer: &S, params: &GlobalParams, level: u32) -> (u32, u32) {
        let k = scorer.rig().left;
        let (pw, ph) = (
            params.patch_width.max(16) >> level,
            params.patch_height.max(16) >> level,
        );
        (k.width.div_ceil(pw), k.height.div_ceil(ph))
    }

    /// Score up to `max_patches` more patches (`u32::MAX` for all), then, once every patch is done,
    /// refine and finish in the same call.
    pub fn step<S: StereoScorer>(
        &mut self,
        scorer: &mut S,
        params: &GlobalParams,
        max_patches: u32,
    ) -> SearchProgress {
        self.step_until(scorer, params, max_patches, true)
    }

    /// [`GlobalSearch::step`] that never finishes: it reads only the scan's level (the scorer's
    /// coarsest up to half resolution), for a frame whose other levels were not computed. With
    /// every patch scored it returns `Scanning { done: total, total }`, and the next
    /// [`GlobalSearch::step`] finishes.
    pub fn step_scan<S: StereoScorer>(
        &mut self,
        scorer: &mut S,
        params: &GlobalParams,
        max_patches: u32,
    ) -> SearchProgress {
        self.step_until(scorer, params, max_patches, false)
    }

    fn step_until<S: StereoScorer>(
        &mut self,
        scorer: &mut S,
        params: &GlobalParams,
        max_patches: u32,
        finish: bool,
    ) -> SearchProgress {
        // The scan runs on the coarsest level the scorer has (patch sizes are full-resolution
        // pixels).
        // (Half resolution at most: at quarter resolution a far mug is a few pixels wide.)
        let level = scorer.levels().clamp(1, 2) - 1;
        scorer.set_level(level);
        let (cols, rows) = Self::patches(scorer, params, level);
        let total = cols * rows;
        self.total = total;
        let k = scorer.rig().left;
        let up_model = scorer.up_in_model();
        let up_cam = scorer.rig().up_in_left;
        let (pw, ph) = (
            (params.patch_width.max(16) >> level) as i32,
            (params.patch_height.max(16) >> level) as i32,
        );
        let (bx, by) = ((pw as usize).div_ceil(BLOCK), (ph as usize).div_ceil(BLOCK));
        let mut scored = 0;
        while self.next_patch < total && scored < max_patches {
            let (col, row) = (self.next_patch % cols, self.next_patch / cols);
            let centre = Vec2::new(
                (col as i32 * pw + pw / 2) as f32,
                (row as i32 * ph + ph / 2) as f32,
            );
            let ray = k.ray(centre);
            for &depth in params.depths.iter() {
                let pose = upright_pose(up_model, up_cam, ray * depth, 0.0);
                let best = &mut self.best;
                let sep = params.candidate_separation_px;
                let scale = (1u32 << level) as f32;
                scorer.window_max(
                    Shape::Proxy,
                    &pose,
                    (-pw / 2, -ph / 2),
                    (bx as u32, by as u32),
                    Scan {
                        left_only: params.scan_left_only,
                        max_points: params.scan_points,
                        orientation_contrast: params.scan_left_only,
                    },
                    |ox, oy, bi, bv| {
                        // `keep` would change nothing (a full list whose worst is at least as
                        // good: no nearby candidate can be worse either): skip making the pose.
                        // (`keep` drops responses that are not positive, NaN among them.)
                        if bv.partial_cmp(&0.0) != Some(core::cmp::Ordering::Greater)
                            || best
                                .last()
                                .is_some_and(|w| best.is_full() && bv <= w.response)
                        {
                            return;
                        }
                        let (dx, dy) = (
                            (ox + (bi % BLOCK) as i32) as f32,
                            (oy + (bi / BLOCK) as i32) as f32,
                        );
                        let shifted = shift_in_image(&pose, &k, dx, dy);
                        // In full-resolution pixels (see `half_intrinsics`).
                        let pixel = k.project(shifted.translation).unwrap_or(centre) * scale
                            + glam::Vec2::splat(0.5 * (scale - 1.0));
                        keep(
                            best,
                            Candidate {
                                pose: shifted,
                                response: bv,
                                pixel,
                            },
                            sep,
                        );
                    },
                );
                self.blocks += (bx * by) as u32;
            }
            self.next_patch += 1;
            scored += 1;
        }
        if self.next_patch < total || !finish {
            scorer.set_level(0);
            return SearchProgress::Scanning {
                done: self.next_patch,
                total,
            };
        }
        let r = self.finish(scorer, params, level);
        scorer.set_level(0);
        SearchProgress::Finished(r)
    }

    fn finish<S: StereoScorer>(
        &mut self,
        scorer: &mut S,
        params: &GlobalParams,
        level: u32,
    ) -> Refined {
        let up = scorer.up_in_model();
        let mut blocks = self.blocks;
        // 1. Sweep each candidate's depth (the patch scan's few depths leave a disparity error that
        //    refinement cannot climb out of), refine it as the proxy; keep the best.
        let mut best: Option<Refined> = None;
        let tau = params.proxy_refine.evidence_threshold;
        self.refined.clear();
        for c in self.best.iter() {
            let r = settle_candidate(scorer, &c.pose, params, level);
            blocks += r.blocks;
            let k = scorer.rig().left;
            let _ = self.refined.push(Candidate {
                pose: r.pose,
                response: r.response,
                pixel: k.project(r.pose.translation).unwrap_or(c.pixel),
            });
            if best.is_none_or(|b| {
                evidence(r.response, r.points, tau) > evidence(b.response, b.points, tau)
            }) {
                best = Some(r);
            }
        }
        let Some(proxy) = best else {
            return Refined {
                pose: Pose::IDENTITY,
                response: 0.0,
                blocks,
                points: 0,
            };
        };
        // 2. The turn about up from the full model at several angles (best over an 8×8 shift
        //    block); the best few distinct turns are refined in full, the best result wins.
        scorer.set_level(0);
        let k = scorer.rig().left;
        let [axis, _, _] = object_axes(&proxy.pose, up);
        let n = params.yaw_samples.clamp(1, MAX_YAW_SAMPLES as u32) as usize;
        let half = (BLOCK / 2) as i32;
        let mut turns = [(proxy.pose, f32::MIN); MAX_YAW_SAMPLES];
        let mut grid = [0.0f32; BLOCK * BLOCK];
        for (s, slot) in turns.iter_mut().enumerate().take(n) {
            let yaw = core::f32::consts::TAU * s as f32 / n as f32;
            let pose = rotate_about_origin(&proxy.pose, axis, yaw);
            let points = scorer.block(Shape::Full, &pose, -half, -half, &mut grid);
            blocks += 1;
            let (bi, bv) = block_max(&grid);
            let (dx, dy) = (
                ((bi % BLOCK) as i32 - half) as f32,
                ((bi / BLOCK) as i32 - half) as f32,
            );
            // By evidence: a turn that hides the handle must not win over one that shows it.
            let e = evidence(bv, points, params.full_refine.evidence_threshold);
            *slot = (shift_in_image(&pose, &k, dx, dy), e);
        }
        let mut result: Option<Refined> = None;
        for _ in 0..params.yaw_keep.max(1) {
            // The best turn left that is a local maximum over its neighbours (distinct turns).
            let mut pick: Option<usize> = None;
            for i in 0..n {
                let v = turns[i].1;
                let (a, b) = (turns[(i + n - 1) % n].1, turns[(i + 1) % n].1);
                if v > f32::MIN && v >= a && v >= b && pick.is_none_or(|p| v > turns[p].1) {
                    pick = Some(i);
                }
            }
            let Some(i) = pick else { break };
            let start = turns[i].0;
            turns[i].1 = f32::MIN;
            let r = refine(scorer, Shape::Full, &start, &params.full_refine);
            blocks += r.blocks;
            let tau = params.full_refine.evidence_threshold;
            if result.is_none_or(|b| {
                evidence(r.response, r.points, tau) > evidence(b.response, b.points, tau)
            }) {
                result = Some(r);
            }
        }
        let r = result.unwrap_or(proxy);
        Refined {
            blocks: blocks + r.blocks,
            ..r
        }
    }
}

/// One candidate of the patch scan as the search takes it on: re-centred
/// ([`GlobalParams::candidate_scan_blocks`]), its distance swept at `level` (the scan's level), then
/// refined as the proxy. [`Refined::blocks`] counts all three.
pub fn settle_candidate<S: StereoScorer>(
    scorer: &mut S,
    pose: &Pose,
    params: &GlobalParams,
    level: u32,
) -> Refined {
    let mut start = *pose;
    let mut blocks = 0;
    if params.candidate_scan_blocks > 0 {
        scorer.set_level(scorer.levels().max(1) - 1);
        let recentre = LocalParams {
            start_scan_blocks: params.candidate_scan_blocks,
            ..params.proxy_refine
        };
        let (scanned, n) = start_scan(scorer, Shape::Proxy, &start, &recentre);
        blocks += n;
        start = scanned;
    }
    scorer.set_level(level);
    let (swept, n) = depth_sweep(scorer, &start, params);
    blocks += n;
    let r = refine(scorer, Shape::Proxy, &swept, &params.proxy_refine);
    Refined {
        blocks: blocks + r.blocks,
        ..r
    }
}

/// Most turns about up the search tries.
pub const MAX_YAW_SAMPLES: usize = 360;

/// Scan the distance of `pose` along the viewing ray of the left and of the right camera (which
/// keeps the object's image in that camera and changes its disparity) in steps of about
/// `sweep_step_px` of disparity; returns the best pose (with its best 8×8 shift) and the blocks scored.
fn depth_sweep<S: StereoScorer>(scorer: &mut S, pose: &Pose, params: &GlobalParams) -> (Pose, u32) {
    let rig = *scorer.rig();
    let k = rig.left;
    let baseline = rig.right_from_left.translation.length().max(1e-3);
    let fb = k.fx.max(1.0) * baseline;
    let f = params.sweep_fraction.clamp(0.0, 4.0);
    let step = params.sweep_step_px.max(0.25);
    let half = (BLOCK / 2) as i32;
    let mut grid = [0.0f32; BLOCK * BLOCK];
    let mut best = (*pose, f32::MIN);
    let mut blocks = 0;
    let left_from_right = rig.right_from_left.inverse();
    for camera in 0..2 {
        // The pose in the camera whose ray is followed.
        let in_cam = if camera == 0 {
            *pose
        } else {
            rig.right_from_left.compose(pose)
        };
        let d0 = in_cam.translation.length();
        if d0.is_nan() || d0 <= 1e-3 {
            continue;
        }
        // Uniform in disparity (∝ 1/z) between d0/(1+f) and d0·(1+f).
        let (inv_near, inv_far) = ((1.0 + f) / d0, 1.0 / (d0 * (1.0 + f)));
        let samples = ((fb * (inv_near - inv_far) / step) as u32).clamp(1, 512);
        for s in 0..=samples {
            let inv = inv_near + (inv_far - inv_near) * s as f32 / samples as f32;
            let moved = Pose::new(in_cam.rotation, in_cam.translation * (1.0 / (inv * d0)));
            let candidate = if camera == 0 {
                moved
            } else {
                left_from_right.compose(&moved)
            };
            let _ = scorer.block(Shape::Proxy, &candidate, -half, -half, &mut grid);
            blocks += 1;
            let (bi, bv) = block_max(&grid);
            if bv > best.1 {
                let (dx, dy) = (
                    ((bi % BLOCK) as i32 - half) as f32,
                    ((bi / BLOCK) as i32 - half) as f32,
                );
                best = (shift_in_image(&candidate, &k, dx, dy), bv);
            }
        }
    }
    (best.0, blocks)
}
