//! The concrete [`StereoScorer`]: a model blob rasterized into both cameras and evaluated on their
//! CNS images with the response kernels.

use glam::Vec3;

use super::{Shape, StereoScorer, BLOCK};
use crate::geometry::{Pose, StereoRig};
use crate::model::blob::{Model, Part};
use crate::model::raster::Rasterizer;
use crate::vision::cns::CnsImage;
use crate::vision::contour::ContourPoint;
use crate::vision::response::{stereo_response_8x8, View};

/// Scores poses of one model on one stereo pair. `V` bounds the projected vertices of a view
/// cell, `P` the contour points per camera. Holds only borrowed data and fixed scratch.
pub struct ModelScorer<'a, const V: usize, const P: usize> {
    model: &'a Model<'a>,
    rig: StereoRig,
    left: CnsImage<'a>,
    right: CnsImage<'a>,
    raster: Rasterizer<V>,
    left_pts: [ContourPoint; P],
    right_pts: [ContourPoint; P],
    radius: f32,
    rasterizations: u32,
}

impl<'a, const V: usize, const P: usize> ModelScorer<'a, V, P> {
    /// A scorer for `model` on the CNS images of a pair taken with `rig`.
    pub fn new(
        model: &'a Model<'a>,
        rig: StereoRig,
        left: CnsImage<'a>,
        right: CnsImage<'a>,
    ) -> Self {
        // Half the bounding-box diagonal: the object's size for step lengths.
        let full = model.full();
        let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
        for i in 0..full.vertex_count() {
            let v = full.vertex(i);
            lo = lo.min(v);
            hi = hi.max(v);
        }
        let radius = if lo.x <= hi.x {
            0.5 * (hi - lo).length()
        } else {
            0.05
        };
        ModelScorer {
            model,
            rig,
            left,
            right,
            raster: Rasterizer::new(),
            left_pts: [ContourPoint::default(); P],
            right_pts: [ContourPoint::default(); P],
            radius,
            rasterizations: 0,
        }
    }

    /// Replace the images (the next stereo pair), keeping the scratch.
    pub fn set_images(&mut self, left: CnsImage<'a>, right: CnsImage<'a>) {
        self.left = left;
        self.right = right;
    }

    /// Stereo rasterizations so far.
    pub fn rasterizations(&self) -> u32 {
        self.rasterizations
    }

    /// The contours of `shape` at `pose` in both cameras (for pictures), or `None` if the pose cannot
    /// be rasterized.
    pub fn contours(
        &mut self,
        shape: Shape,
        pose: &Pose,
    ) -> Option<(&[ContourPoint], &[ContourPoint])> {
        let part = self.model.part(match shape {
            Shape::Full => Part::Full,
            Shape::Proxy => Part::Proxy,
        });
        let (l, r) = self
            .raster
            .rasterize_stereo(
                part,
                self.model.table(),
                &self.rig,
                pose,
                &mut self.left_pts,
                &mut self.right_pts,
            )
            .ok()?;
        self.rasterizations += 1;
        Some((&self.left_pts[..l.written], &self.right_pts[..r.written]))
    }
}

impl<const V: usize, const P: usize> StereoScorer for ModelScorer<'_, V, P> {
    fn rig(&self) -> &StereoRig {
        &self.rig
    }

    fn up_in_model(&self) -> Vec3 {
        self.model.up()
    }

    fn radius(&self) -> f32 {
        self.radius
    }

    fn block(
        &mut self,
        shape: Shape,
        model_in_left: &Pose,
        ox: i32,
        oy: i32,
        out: &mut [f32; BLOCK * BLOCK],
    ) {
        *out = [0.0; BLOCK * BLOCK];
        let (left, right) = (self.left, self.right);
        let Some((lc, rc)) = self.contours(shape, model_in_left) else {
            return;
        };
        // Too few points say nothing about a pose (an object almost outside both images).
        if lc.len() + rc.len() < 8 {
            return;
        }
        let views = (
            View {
                cns: &left,
                contour: lc,
                origin: (ox, oy),
            },
            View {
                cns: &right,
                contour: rc,
                origin: (ox, oy),
            },
        );
        if let Ok(r) = stereo_response_8x8(views.0, views.1) {
            for (j, row) in r.iter().enumerate() {
                out[j * BLOCK..(j + 1) * BLOCK].copy_from_slice(row);
            }
        }
    }
}
