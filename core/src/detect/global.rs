//! The global search heuristic (paper III.C), resumable so it can be spread over frames.
//!
//! The object is assumed roughly upright (the up direction comes with the calibration). The image
//! is covered by patches (64×48 by default); for each patch the rotationally symmetric proxy is
//! placed at several distances along the ray through the patch centre and all 64×48 shifts are
//! scored (as 8×8 blocks). The best few positions over all patches are refined with the proxy; then
//! the turn about the up axis comes from the full model at several angles; then the full model is
//! refined.

use glam::Vec2;
use heapless::Vec;

use super::local::{refine, LocalParams, Refined};
use super::pose_ops::{object_axes, rotate_about_origin, shift_in_image, upright_pose};
use super::{Shape, StereoScorer, BLOCK};
use crate::geometry::Pose;

/// Largest number of search distances.
pub const MAX_DEPTHS: usize = 8;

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
}

impl Default for GlobalParams {
    /// 64×48 patches, distances 0.17–0.40 m, 16 turns.
    fn default() -> Self {
        let mut depths = Vec::new();
        for d in [0.17, 0.21, 0.26, 0.32, 0.39] {
            let _ = depths.push(d);
        }
        GlobalParams {
            patch_width: 64,
            patch_height: 48,
            depths,
            proxy_refine: LocalParams {
                passes: 3,
                ..LocalParams::default()
            },
            yaw_samples: 16,
            full_refine: LocalParams {
                passes: 6,
                ..LocalParams::default()
            },
            candidate_separation_px: 16.0,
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

/// A resumable global search keeping the `K` best proxy positions.
#[derive(Clone, Debug)]
pub struct GlobalSearch<const K: usize> {
    next_patch: u32,
    best: Vec<Candidate, K>,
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
            best: Vec::new(),
            blocks: 0,
        }
    }

    /// Start over.
    pub fn reset(&mut self) {
        self.next_patch = 0;
        self.best.clear();
        self.blocks = 0;
    }

    /// The candidates kept so far, best first.
    pub fn candidates(&self) -> &[Candidate] {
        &self.best
    }

    /// Blocks scored since the start.
    pub fn blocks(&self) -> u32 {
        self.blocks
    }

    fn patches<S: StereoScorer>(scorer: &S, params: &GlobalParams) -> (u32, u32) {
        let k = scorer.rig().left;
        let (pw, ph) = (params.patch_width.max(8), params.patch_height.max(8));
        (k.width.div_ceil(pw), k.height.div_ceil(ph))
    }

    fn keep(&mut self, c: Candidate, separation: f32) {
        if !c.response.is_finite() || c.response <= 0.0 {
            return;
        }
        // Non-maximum suppression: a nearby better candidate wins.
        if let Some(i) = self
            .best
            .iter()
            .position(|b| (b.pixel - c.pixel).length() < separation)
        {
            if self.best[i].response >= c.response {
                return;
            }
            self.best.remove(i);
        }
        let pos = self
            .best
            .iter()
            .position(|b| b.response < c.response)
            .unwrap_or(self.best.len());
        if pos >= K {
            return;
        }
        if self.best.is_full() {
            self.best.pop();
        }
        let _ = self.best.insert(pos, c);
    }

    /// Score up to `max_patches` more patches (`u32::MAX` for all), then, once every patch is done,
    /// refine and finish in the same call.
    pub fn step<S: StereoScorer>(
        &mut self,
        scorer: &mut S,
        params: &GlobalParams,
        max_patches: u32,
    ) -> SearchProgress {
        let (cols, rows) = Self::patches(scorer, params);
        let total = cols * rows;
        let k = scorer.rig().left;
        let up_model = scorer.up_in_model();
        let up_cam = scorer.rig().up_in_left;
        let (pw, ph) = (
            params.patch_width.max(8) as i32,
            params.patch_height.max(8) as i32,
        );
        let (bx, by) = ((pw as usize).div_ceil(BLOCK), (ph as usize).div_ceil(BLOCK));
        let mut scored = 0;
        let mut grid = [0.0f32; BLOCK * BLOCK];
        while self.next_patch < total && scored < max_patches {
            let (col, row) = (self.next_patch % cols, self.next_patch / cols);
            let centre = Vec2::new(
                (col as i32 * pw + pw / 2) as f32,
                (row as i32 * ph + ph / 2) as f32,
            );
            let ray = k.ray(centre);
            for &depth in params.depths.iter() {
                let pose = upright_pose(up_model, up_cam, ray * depth, 0.0);
                for j in 0..by {
                    for i in 0..bx {
                        let (ox, oy) = (-pw / 2 + (i * BLOCK) as i32, -ph / 2 + (j * BLOCK) as i32);
                        scorer.block(Shape::Proxy, &pose, ox, oy, &mut grid);
                        self.blocks += 1;
                        let (bi, bv) =
                            grid.iter().enumerate().fold((0, f32::MIN), |acc, (i, v)| {
                                if *v > acc.1 {
                                    (i, *v)
                                } else {
                                    acc
                                }
                            });
                        let (dx, dy) = (
                            (ox + (bi % BLOCK) as i32) as f32,
                            (oy + (bi / BLOCK) as i32) as f32,
                        );
                        let shifted = shift_in_image(&pose, &k, dx, dy);
                        let pixel = k.project(shifted.translation).unwrap_or(centre);
                        self.keep(
                            Candidate {
                                pose: shifted,
                                response: bv,
                                pixel,
                            },
                            params.candidate_separation_px,
                        );
                    }
                }
            }
            self.next_patch += 1;
            scored += 1;
        }
        if self.next_patch < total {
            return SearchProgress::Scanning {
                done: self.next_patch,
                total,
            };
        }
        SearchProgress::Finished(self.finish(scorer, params))
    }

    fn finish<S: StereoScorer>(&mut self, scorer: &mut S, params: &GlobalParams) -> Refined {
        let up = scorer.up_in_model();
        let mut blocks = self.blocks;
        // 1. Refine the best proxy positions; keep the best.
        let mut best: Option<Refined> = None;
        for c in self.best.iter() {
            let r = refine(scorer, Shape::Proxy, &c.pose, &params.proxy_refine);
            blocks += r.blocks;
            if best.is_none_or(|b| r.response > b.response) {
                best = Some(r);
            }
        }
        let Some(proxy) = best else {
            return Refined {
                pose: Pose::IDENTITY,
                response: 0.0,
                blocks,
            };
        };
        // 2. The turn about up, from the full model at several angles (best over an 8×8 shift block).
        let [axis, _, _] = object_axes(&proxy.pose, up);
        let n = params.yaw_samples.max(1);
        let k = scorer.rig().left;
        let mut grid = [0.0f32; BLOCK * BLOCK];
        let mut best_yaw = (proxy.pose, f32::MIN);
        for s in 0..n {
            let yaw = core::f32::consts::TAU * s as f32 / n as f32;
            let pose = rotate_about_origin(&proxy.pose, axis, yaw);
            let half = (BLOCK / 2) as i32;
            scorer.block(Shape::Full, &pose, -half, -half, &mut grid);
            blocks += 1;
            let (bi, bv) =
                grid.iter().enumerate().fold(
                    (0, f32::MIN),
                    |acc, (i, v)| if *v > acc.1 { (i, *v) } else { acc },
                );
            if bv > best_yaw.1 {
                let (dx, dy) = (
                    ((bi % BLOCK) as i32 - half) as f32,
                    ((bi / BLOCK) as i32 - half) as f32,
                );
                best_yaw = (shift_in_image(&pose, &k, dx, dy), bv);
            }
        }
        // 3. Refine the full model.
        let r = refine(scorer, Shape::Full, &best_yaw.0, &params.full_refine);
        Refined {
            blocks: blocks + r.blocks,
            ..r
        }
    }
}
