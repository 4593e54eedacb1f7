//! The concrete [`StereoScorer`]: a model blob rasterized into both cameras and evaluated on their
//! CNS images with the response kernels.

use glam::Vec3;

use super::{block_origins, Scan, Shape, StereoScorer, BLOCK};
use crate::geometry::{Pose, StereoRig};
use crate::model::blob::{Model, Part};
use crate::model::raster::{RasterCount, Rasterizer};
use crate::vision::cns::CnsImage;
use crate::vision::contour::ContourPoint;
use crate::vision::kernels::{first_max_index, Kernel};
use crate::vision::response::{response_8x8_prepared, PreparedContour, TERM_ONE};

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
    /// Edges of the last rasterization skipped in both cameras (midpoint off the image).
    skipped: usize,
    /// The levels: `[full, half, quarter resolution]`, each its rig and CNS pair.
    levels: [Option<Level<'a>>; MAX_LEVELS],
    level: u32,
    prep_left: PreparedContour<P>,
    prep_right: PreparedContour<P>,
    /// `prep_right` holds the left contour with turned normals, to be subtracted on the left image.
    contrast: bool,
}

#[derive(Clone, Copy)]
struct Level<'a> {
    rig: StereoRig,
    left: CnsImage<'a>,
    right: CnsImage<'a>,
}

/// Resolution levels a scorer holds: full, half and quarter.
pub const MAX_LEVELS: usize = 3;

/// Sectors of [`ModelScorer::sector_contrast`].
pub const SECTORS: usize = 8;
/// Fewest points of a camera in a sector for it to count.
pub const MIN_SECTOR_POINTS: u32 = 3;

/// Fewest contour points (both cameras) that say anything about a pose.
pub const MIN_POINTS: usize = 8;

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
            skipped: 0,
            levels: [Some(Level { rig, left, right }), None, None],
            level: 0,
            prep_left: PreparedContour::new(&[], 0).expect("empty fits"),
            prep_right: PreparedContour::new(&[], 0).expect("empty fits"),
            contrast: false,
        }
    }

    /// Also score at half resolution, on the CNS images of the halved pair
    /// ([`half_image`](crate::vision::pyramid::half_image)); the rig is halved to match.
    pub fn with_coarse(mut self, left: CnsImage<'a>, right: CnsImage<'a>) -> Self {
        self.set_coarse_images(left, right);
        self
    }

    /// Replace the images (the next stereo pair), keeping the scratch; the coarse level is
    /// dropped until [`ModelScorer::set_coarse_images`] gives the new one.
    pub fn set_images(&mut self, left: CnsImage<'a>, right: CnsImage<'a>) {
        if let Some(l) = self.levels[0].as_mut() {
            l.left = left;
            l.right = right;
        }
        self.levels[1] = None;
        self.levels[2] = None;
        self.set_level(0);
    }

    /// Replace the half-resolution images (and drop the quarter-resolution ones).
    pub fn set_coarse_images(&mut self, left: CnsImage<'a>, right: CnsImage<'a>) {
        self.levels[2] = None;
        self.set_level_images(1, left, right);
    }

    /// Also score at quarter resolution (the CNS images of the pair halved twice); needs the
    /// half-resolution level first.
    pub fn with_coarser(mut self, left: CnsImage<'a>, right: CnsImage<'a>) -> Self {
        self.set_level_images(2, left, right);
        self
    }

    /// Give level `i` (≥ 1) its images; its rig is the level above halved. Ignored without that level.
    pub fn set_level_images(&mut self, i: usize, left: CnsImage<'a>, right: CnsImage<'a>) {
        if i == 0 || i >= MAX_LEVELS {
            return;
        }
        let Some(above) = self.levels[i - 1] else {
            return;
        };
        self.levels[i] = Some(Level {
            rig: crate::vision::pyramid::half_rig(&above.rig),
            left,
            right,
        });
        let level = self.level;
        self.set_level(level);
    }

    /// Stereo rasterizations so far.
    pub fn rasterizations(&self) -> u32 {
        self.rasterizations
    }

    /// The model part that `shape` scores.
    fn part(&self, shape: Shape) -> &'a crate::model::blob::MeshPart<'a> {
        self.model.part(match shape {
            Shape::Full => Part::Full,
            Shape::Proxy => Part::Proxy,
        })
    }

    /// Rasterize `shape` at `pose` into both cameras' point buffers; returns the rasterizer's
    /// counts per camera (and records the skipped points), or `None` if the pose cannot be
    /// rasterized.
    fn rasterize_both(&mut self, shape: Shape, pose: &Pose) -> Option<(RasterCount, RasterCount)> {
        let part = self.part(shape);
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
        self.skipped = l.skipped + r.skipped;
        Some((l, r))
    }

    /// The contours of `shape` at `pose` in both cameras (for pictures), or `None` if the pose cannot
    /// be rasterized.
    pub fn contours(
        &mut self,
        shape: Shape,
        pose: &Pose,
    ) -> Option<(&[ContourPoint], &[ContourPoint])> {
        let (l, r) = self.rasterize_both(shape, pose)?;
        Some((&self.left_pts[..l.written], &self.right_pts[..r.written]))
    }

    /// [`StereoScorer::sector_contrast`]: how evenly `shape`'s outline at `pose` is supported: each camera's contour points are
    /// split into [`SECTORS`] sectors by their direction from the contour's centroid, and each
    /// sector's mean orientation contrast `(n·cns)² − (n⊥·cns)²` is averaged over the cameras
    /// that have points there. Returns the sectors' values (NaN where no camera has
    /// [`MIN_SECTOR_POINTS`]: cut off by the border or too small to say). A mug fitted to the
    /// straight edges of a box matches its sides but not its round bottom; a real mug's outline
    /// is supported all round.
    fn sectors(&mut self, shape: Shape, pose: &Pose) -> [f32; SECTORS] {
        let mut sum = [0.0f32; SECTORS];
        let mut cams = [0u32; SECTORS];
        let Some((l, r)) = self.rasterize_both(shape, pose) else {
            return [f32::NAN; SECTORS];
        };
        for (pts, cns) in [
            (&self.left_pts[..l.written], &self.left),
            (&self.right_pts[..r.written], &self.right),
        ] {
            if pts.is_empty() {
                continue;
            }
            let n = pts.len() as f32;
            let (cx, cy) = pts.iter().fold((0.0f32, 0.0f32), |(a, b), p| {
                (a + p.x as f32 / n, b + p.y as f32 / n)
            });
            let mut acc = [0.0f32; SECTORS];
            let mut count = [0u32; SECTORS];
            for p in pts {
                let Some([vx, vy]) = cns.vector(p.x.max(0) as usize, p.y.max(0) as usize) else {
                    continue;
                };
                let scale = 1.0 / crate::vision::contour::NORMAL_SCALE as f32;
                let (nx, ny) = (p.nx as f32 * scale, p.ny as f32 * scale);
                let along = nx * vx + ny * vy;
                let across = -ny * vx + nx * vy;
                let a = libm::atan2f(p.y as f32 - cy, p.x as f32 - cx);
                let t = (a + core::f32::consts::PI) / core::f32::consts::TAU;
                let i = ((t * SECTORS as f32) as usize).min(SECTORS - 1);
                acc[i] += along * along - across * across;
                count[i] += 1;
            }
            for i in 0..SECTORS {
                if count[i] >= MIN_SECTOR_POINTS {
                    sum[i] += acc[i] / count[i] as f32;
                    cams[i] += 1;
                }
            }
        }
        let mut out = [f32::NAN; SECTORS];
        for i in 0..SECTORS {
            if cams[i] > 0 {
                out[i] = sum[i] / cams[i] as f32;
            }
        }
        out
    }

    /// Rasterize and prepare both contours (into `prep_left`/`prep_right`), each thinned to at
    /// most `max_points`; `None` when there is nothing to score. Returns the number of contour
    /// points in all, including those off the images (thinned alike): the response is a mean
    /// over *all* of them, so a pose mostly outside the images cannot score high on the few
    /// points that remain.
    fn prepared(&mut self, shape: Shape, pose: &Pose, max_points: usize) -> Option<usize> {
        let width = self.left.width();
        let (l, r) = self.rasterize_both(shape, pose)?;
        self.contrast = false;
        if l.written + r.written < MIN_POINTS {
            return None;
        }
        let (lw, ls) = thin(&mut self.left_pts, l.written, max_points);
        let (rw, rs) = thin(&mut self.right_pts, r.written, max_points);
        self.prep_left.prepare(&self.left_pts[..lw], width).ok()?;
        self.prep_right.prepare(&self.right_pts[..rw], width).ok()?;
        Some(lw + rw + l.skipped / ls + r.skipped / rs)
    }

    /// The left contour alone, thinned to at most `max_points`; the right slot is empty. With
    /// `contrast` the scores are the orientation contrast: the left contour's minus that of the
    /// same points with normals turned by 90°. Returns the point total (off-image points thinned
    /// alike).
    fn prepared_left(
        &mut self,
        shape: Shape,
        pose: &Pose,
        max_points: usize,
        contrast: bool,
    ) -> Option<usize> {
        let part = self.part(shape);
        let k = self.rig.left;
        let c = self
            .raster
            .rasterize(part, self.model.table(), pose, &k, &mut self.left_pts)
            .ok()?;
        self.rasterizations += 1;
        let (kept, stride) = thin(&mut self.left_pts, c.written, max_points);
        if kept < MIN_POINTS / 2 {
            return None;
        }
        let width = self.left.width();
        self.prep_left.prepare(&self.left_pts[..kept], width).ok()?;
        self.contrast = contrast;
        // (With `contrast` the turned normals are scored in the same pass as the left contour:
        // `PreparedContour::contrast_sums_8x8`.)
        self.prep_right.prepare(&[], width).ok()?;
        Some(kept + c.skipped / stride)
    }

    /// The best of the 8×8 shifts from `origin` of the prepared contours: `(index, response)`,
    /// the response as [`ModelScorer::score_prepared`] gives it. The shifts are ranked by their
    /// integer term sums (the responses are those sums over one common divisor, up to the cap
    /// of a camera's mean at 1 and float rounding), so only the winner is divided.
    fn best_prepared(&self, total: usize, origin: (i32, i32)) -> (usize, f32) {
        let (l, r) = (&self.prep_left, &self.prep_right);
        let (mut a, mut b) = ([0u32; 64], [0u32; 64]);
        let scored = if self.contrast {
            l.add_contrast_sums_8x8_with(Kernel::best(), &self.left, origin, &mut a, &mut b)
        } else {
            // An empty contour adds nothing (whatever its width).
            let add = |c: &PreparedContour<P>, cns: &CnsImage<'_>, sums: &mut [u32; 64]| {
                if c.is_empty() {
                    Ok(())
                } else {
                    c.add_sums_8x8(cns, origin, sums)
                }
            };
            add(l, &self.left, &mut a).and_then(|()| add(r, &self.right, &mut b))
        };
        if scored.is_err() {
            return (0, 0.0);
        }
        let bi = first_max_index(&a, &b, self.contrast, l.len() + r.len());
        let mean = |sum: u32, n: usize| {
            if n == 0 {
                0.0
            } else {
                (sum as f32 / (TERM_ONE as f32 * n as f32)).min(1.0)
            }
        };
        // In contrast mode the turned sums belong to the left contour's points.
        let (nr, wr) = if self.contrast {
            (l.len(), -(l.len() as f32))
        } else {
            (r.len(), r.len() as f32)
        };
        let inv = 1.0 / total.max(1) as f32;
        (
            bi,
            (mean(a[bi], l.len()) * l.len() as f32 + mean(b[bi], nr) * wr) * inv,
        )
    }

    /// Rasterize and prepare for a window scored as `scan` says.
    fn prepared_window(&mut self, shape: Shape, pose: &Pose, scan: Scan) -> Option<usize> {
        if scan.left_only {
            self.prepared_left(shape, pose, scan.max_points, scan.orientation_contrast)
        } else {
            self.prepared(shape, pose, scan.max_points)
        }
    }

    /// The responses of the prepared contours for the 8×8 shifts from `origin`, as a mean over
    /// `total` points.
    fn score_prepared(&self, total: usize, origin: (i32, i32), out: &mut [f32; BLOCK * BLOCK]) {
        let (l, r) = (&self.prep_left, &self.prep_right);
        let (a, b) = if self.contrast {
            match l.contrast_response_8x8(&self.left, origin) {
                Ok((a, b)) => (Ok(a), Ok(b)),
                Err(e) => (Err(e), Err(e)),
            }
        } else {
            (
                if l.is_empty() {
                    Ok([[0.0; 8]; 8])
                } else {
                    response_8x8_prepared(&self.left, l, origin)
                },
                if r.is_empty() {
                    Ok([[0.0; 8]; 8])
                } else {
                    response_8x8_prepared(&self.right, r, origin)
                },
            )
        };
        let (Ok(a), Ok(b)) = (a, b) else {
            *out = [0.0; BLOCK * BLOCK];
            return;
        };
        let (wl, wr) = if self.contrast {
            (l.len() as f32, -(l.len() as f32))
        } else {
            (l.len() as f32, r.len() as f32)
        };
        let inv = 1.0 / total.max(1) as f32;
        for j in 0..BLOCK {
            for i in 0..BLOCK {
                out[j * BLOCK + i] = (a[j][i] * wl + b[j][i] * wr) * inv;
            }
        }
    }
}

/// Keep every `stride`-th of the first `written` points (in place) so that at most `max_points`
/// remain; returns the points kept and the stride.
fn thin(pts: &mut [ContourPoint], written: usize, max_points: usize) -> (usize, usize) {
    let stride = written.div_ceil(max_points.max(1)).max(1);
    if stride == 1 {
        return (written, 1);
    }
    let mut kept = 0;
    for i in (0..written).step_by(stride) {
        pts[kept] = pts[i];
        kept += 1;
    }
    (kept, stride)
}

impl<const V: usize, const P: usize> StereoScorer for ModelScorer<'_, V, P> {
    fn rig(&self) -> &StereoRig {
        &self.rig
    }

    fn levels(&self) -> u32 {
        self.levels.iter().take_while(|l| l.is_some()).count() as u32
    }

    fn set_level(&mut self, level: u32) {
        let i = (level.min(self.levels() - 1)) as usize;
        if let Some(l) = self.levels[i] {
            self.rig = l.rig;
            self.left = l.left;
            self.right = l.right;
            self.level = i as u32;
        }
    }

    fn up_in_model(&self) -> Vec3 {
        self.model.up()
    }

    fn sector_contrast(&mut self, shape: Shape, pose: &Pose) -> [f32; SECTORS] {
        self.sectors(shape, pose)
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
    ) -> u32 {
        self.block_thinned(shape, model_in_left, ox, oy, usize::MAX, out)
    }

    fn block_thinned(
        &mut self,
        shape: Shape,
        model_in_left: &Pose,
        ox: i32,
        oy: i32,
        max_points: usize,
        out: &mut [f32; BLOCK * BLOCK],
    ) -> u32 {
        match self.prepared(shape, model_in_left, max_points) {
            Some(n) => {
                self.score_prepared(n, (ox, oy), out);
                n as u32
            }
            None => {
                *out = [0.0; BLOCK * BLOCK];
                0
            }
        }
    }

    fn window_max<F: FnMut(i32, i32, usize, f32)>(
        &mut self,
        shape: Shape,
        model_in_left: &Pose,
        origin: (i32, i32),
        blocks: (u32, u32),
        scan: Scan,
        mut visit: F,
    ) {
        let prepared = self.prepared_window(shape, model_in_left, scan);
        for (x, y) in block_origins(origin, blocks) {
            let (i, v) = match prepared {
                Some(n) => self.best_prepared(n, (x, y)),
                None => (0, 0.0),
            };
            visit(x, y, i, v);
        }
    }

    fn window<F: FnMut(i32, i32, &[f32; BLOCK * BLOCK])>(
        &mut self,
        shape: Shape,
        model_in_left: &Pose,
        origin: (i32, i32),
        blocks: (u32, u32),
        scan: Scan,
        mut visit: F,
    ) {
        let mut grid = [0.0f32; BLOCK * BLOCK];
        let prepared = self.prepared_window(shape, model_in_left, scan);
        for (x, y) in block_origins(origin, blocks) {
            match prepared {
                Some(n) => self.score_prepared(n, (x, y), &mut grid),
                None => grid = [0.0; BLOCK * BLOCK],
            }
            visit(x, y, &grid);
        }
    }
}
