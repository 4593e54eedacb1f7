//! The stereo object detector (paper III.B–III.C): local refinement and tracking, the global
//! search heuristic, and the search/track state machine.
//!
//! The detector only needs to *score* poses: [`StereoScorer`] returns the stereo contour response
//! of a pose for a whole block of image shifts at once (the response kernels' 8×8 blocks). The
//! concrete scorer rasterizes a model and evaluates the CNS images; tests can use any smooth
//! function with a known maximum.
#![forbid(unsafe_code)]

pub mod decision;
pub mod global;
pub mod local;
pub mod model_scorer;
pub mod pose_ops;
pub mod tracker;

use crate::geometry::{Pose, StereoRig};
use glam::Vec3;

/// Which version of the object to score.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// The full model (with handle).
    Full,
    /// The rotationally symmetric proxy about the up axis (no handle), for the global search.
    Proxy,
}

/// Side of the shift blocks the detector asks for.
pub const BLOCK: usize = 8;

/// Scores object poses against the current stereo pair.
pub trait StereoScorer {
    /// The calibration of the current pair.
    fn rig(&self) -> &StereoRig;
    /// The object's up axis in the model frame (unit).
    fn up_in_model(&self) -> Vec3;
    /// The object's radius about its origin (for step sizes), m.
    fn radius(&self) -> f32;
    /// Resolution levels this scorer has: 1 (full resolution), or 2 with a half-resolution
    /// level (see [`crate::vision::pyramid`]).
    fn levels(&self) -> u32 {
        1
    }
    /// Score at `level` (0 = full resolution, 1 = half) from now on, as far as the scorer has
    /// it; [`StereoScorer::rig`] describes the cameras of that level. Poses are the same at
    /// every level.
    fn set_level(&mut self, level: u32) {
        let _ = level;
    }
    /// Stereo responses (0..1) of `shape` at `model_in_left`, its contours shifted by
    /// `(ox + i, oy + j)` pixels in both images, for `i, j ∈ 0..8`, into `out[j·8 + i]`.
    /// A pose that cannot be rasterized scores 0 everywhere.
    ///
    /// Returns the number of contour points the responses are a mean over (both cameras,
    /// including points off the images; 0 when nothing could be scored), so that poses showing
    /// different numbers of edges can be compared by [`evidence`].
    fn block(
        &mut self,
        shape: Shape,
        model_in_left: &Pose,
        ox: i32,
        oy: i32,
        out: &mut [f32; BLOCK * BLOCK],
    ) -> u32;

    /// [`StereoScorer::block`] with each camera's contour thinned evenly to at most
    /// `max_points` (fewer points, less work per block: tracking uses it). The default ignores
    /// `max_points`.
    fn block_thinned(
        &mut self,
        shape: Shape,
        model_in_left: &Pose,
        ox: i32,
        oy: i32,
        max_points: usize,
        out: &mut [f32; BLOCK * BLOCK],
    ) -> u32 {
        let _ = max_points;
        self.block(shape, model_in_left, ox, oy, out)
    }

    /// Responses of `shape` at `model_in_left` for a window of `cols × rows` blocks: block
    /// `(c, r)` holds the shifts from `(ox + 8c, oy + 8r)`, and `visit` receives each block's
    /// origin and its responses (as [`StereoScorer::block`]). The global search scores whole
    /// patches this way, as `scan` says: scorers that rasterize should rasterize once per window
    /// and may score the left camera alone and a thinned contour. The default scores both
    /// cameras with [`StereoScorer::block`], block by block.
    fn window<F: FnMut(i32, i32, &[f32; BLOCK * BLOCK])>(
        &mut self,
        shape: Shape,
        model_in_left: &Pose,
        origin: (i32, i32),
        blocks: (u32, u32),
        scan: Scan,
        mut visit: F,
    ) {
        let _ = scan;
        let mut grid = [0.0f32; BLOCK * BLOCK];
        for (x, y) in block_origins(origin, blocks) {
            let _ = self.block(shape, model_in_left, x, y, &mut grid);
            visit(x, y, &grid);
        }
    }

    /// The orientation contrast of `shape` at `pose` (no shift) per sector of its outline
    /// ([`model_scorer::SECTORS`] sectors by direction from the contour's centroid, both cameras;
    /// NaN where a sector has too few points), for [`decision`]. The default gives every sector
    /// the left camera's contrast over the whole contour ([`decision::orientation_contrast`]).
    fn sector_contrast(&mut self, shape: Shape, pose: &Pose) -> [f32; model_scorer::SECTORS] {
        [decision::orientation_contrast(self, shape, pose); model_scorer::SECTORS]
    }

    /// [`StereoScorer::window`], but `visit(ox, oy, index, value)` receives only each block's
    /// best shift (as [`block_max`] of its responses). Scorers may rank the shifts without
    /// making every response (the patch scan needs only the maxima); the default does what
    /// [`window_max_by_blocks`] does.
    fn window_max<F: FnMut(i32, i32, usize, f32)>(
        &mut self,
        shape: Shape,
        model_in_left: &Pose,
        origin: (i32, i32),
        blocks: (u32, u32),
        scan: Scan,
        visit: F,
    ) {
        window_max_by_blocks(self, shape, model_in_left, origin, blocks, scan, visit);
    }
}

/// [`StereoScorer::window`] reduced to each block's best shift, as [`block_max`] finds it:
/// `visit(ox, oy, index, value)`. Kept apart from the trait so implementors can override
/// [`StereoScorer::window_max`] and still reach the plain version.
pub fn window_max_by_blocks<S: StereoScorer + ?Sized, F: FnMut(i32, i32, usize, f32)>(
    scorer: &mut S,
    shape: Shape,
    model_in_left: &Pose,
    origin: (i32, i32),
    blocks: (u32, u32),
    scan: Scan,
    mut visit: F,
) {
    scorer.window(shape, model_in_left, origin, blocks, scan, |x, y, g| {
        let (i, v) = block_max(g);
        visit(x, y, i, v)
    });
}

/// The block origins of a window of `blocks = (cols, rows)` blocks from `origin`, row by row.
pub fn block_origins(origin: (i32, i32), blocks: (u32, u32)) -> impl Iterator<Item = (i32, i32)> {
    let b = BLOCK as i32;
    (0..blocks.1 as i32)
        .flat_map(move |r| (0..blocks.0 as i32).map(move |c| (origin.0 + c * b, origin.1 + r * b)))
}

/// How [`StereoScorer::window`] may score a window.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Scan {
    /// Score the left camera alone. The patch scan does: its few depths cannot match the
    /// disparity anyway (one pixel of disparity is 5 mm of depth at 0.4 m), so the right image
    /// would only add noise; the depth sweep after it brings the right camera in.
    pub left_only: bool,
    /// Thin each camera's contour to at most this many points (evenly by index).
    pub max_points: usize,
    /// Score the *orientation contrast* `mean((n·cns)²) − mean((n⊥·cns)²)` instead of the mean
    /// response (left camera alone only). The CNS image is contrast-normalised, so textured
    /// ground has |cns| ≈ 1 everywhere in random directions and gives any contour a mean response
    /// of about ½ — small contours often more than a slightly misplaced real one. The contrast
    /// is ≈ 0 on such texture and ≈ the response on true edges.
    pub orientation_contrast: bool,
}

impl Scan {
    /// Both cameras, every point.
    pub const FULL: Scan = Scan {
        left_only: false,
        max_points: usize::MAX,
        orientation_contrast: false,
    };
}

/// How much a pose's contour is supported by the images: `points · (mean − threshold)`, each
/// point counting for its response above `threshold`. The mean alone cannot choose between
/// poses that show different parts of an object: a mug turned so that its handle hides behind the
/// body scores the body's mean, and any handle edge weaker than the body's average would lose
/// to it. The evidence grows with every contour point that lies on a matching edge.
///
/// ```
/// use grab_core::detect::evidence;
/// // The body alone (100 points at 0.8) against body and handle (130 points, the handle at 0.6).
/// let body = evidence(0.8, 100, 0.3);
/// let with_handle = evidence((80.0 + 18.0) / 130.0, 130, 0.3);
/// assert!(with_handle > body);
/// ```
pub fn evidence(mean: f32, points: u32, threshold: f32) -> f32 {
    points as f32 * (mean - threshold)
}

/// The best entry of a block: `(index, value)`; the first one wins ties, NaN never wins.
pub fn block_max(grid: &[f32; BLOCK * BLOCK]) -> (usize, f32) {
    let mut best = (0, f32::MIN);
    for (i, v) in grid.iter().enumerate() {
        if *v > best.1 {
            best = (i, *v);
        }
    }
    best
}
