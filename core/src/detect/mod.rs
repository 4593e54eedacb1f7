//! The stereo object detector (paper III.B–III.C): local refinement and tracking, the global
//! search heuristic, and the search/track state machine.
//!
//! The detector only needs to *score* poses: [`StereoScorer`] returns the stereo contour response
//! of a pose for a whole block of image shifts at once (the response kernels' 8×8 blocks). The
//! concrete scorer rasterizes a model and evaluates the CNS images; tests can use any smooth
//! function with a known maximum.
#![forbid(unsafe_code)]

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
    /// Stereo responses (0..1) of `shape` at `model_in_left`, its contours shifted by
    /// `(ox + i, oy + j)` pixels in both images, for `i, j ∈ 0..8`, into `out[j·8 + i]`.
    /// A pose that cannot be rasterized scores 0 everywhere.
    fn block(
        &mut self,
        shape: Shape,
        model_in_left: &Pose,
        ox: i32,
        oy: i32,
        out: &mut [f32; BLOCK * BLOCK],
    );
}
