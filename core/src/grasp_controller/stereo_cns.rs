//! The CNS images of a stereo pair at the detector's three resolutions, in one caller-provided
//! buffer.
//!
//! Each frame the controller halves both images twice ([`half_image`]) and computes the CNS image
//! of every level ([`compute_cns`]); the detector's [`ModelScorer`] then borrows them for that
//! frame. The buffer is laid out once for an image size ([`CnsLayout`]) and reused every frame.

use crate::detect::model_scorer::ModelScorer;
use crate::geometry::StereoRig;
use crate::image::{GrayImage, ImageError, StereoPair};
use crate::model::blob::Model;
use crate::vision::cns::{cns_len, compute_cns, compute_cns_rect, CnsConfig, CnsImage, Rect};
use crate::vision::pyramid::{half_image, half_size};

/// Resolution levels: full, half, quarter.
pub const LEVELS: usize = 3;

/// Smallest image the pyramid accepts: the quarter level must still be 3×3 for the CNS filter.
pub const MIN_SIZE: (usize, usize) = (12, 12);

/// Where each part of the pyramid lives in the buffer, for one image size.
///
/// ```
/// use grab_core::grasp_controller::stereo_cns::CnsLayout;
/// let layout = CnsLayout::new(640, 480).unwrap();
/// assert_eq!(layout.size(1), (320, 240));
/// // Two halved gray images plus six CNS images (2 bytes per pixel).
/// assert_eq!(layout.buffer_len(), 320 * 240 + 160 * 120 + 2 * 2 * (640 * 480 + 320 * 240 + 160 * 120));
/// assert!(CnsLayout::new(8, 8).is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CnsLayout {
    sizes: [(usize, usize); LEVELS],
    /// Offsets of the halved gray images (levels 1 and 2).
    gray: [usize; 2],
    /// Offsets of the CNS images, `[level][camera]`.
    cns: [[usize; 2]; LEVELS],
    len: usize,
}

impl CnsLayout {
    /// The layout for `width × height` images; images under [`MIN_SIZE`] (or so large the sizes
    /// overflow) are an error.
    pub fn new(width: usize, height: usize) -> Result<Self, ImageError> {
        if width == 0 || height == 0 {
            return Err(ImageError::ZeroSize);
        }
        if width < MIN_SIZE.0 || height < MIN_SIZE.1 {
            return Err(ImageError::TooSmall {
                min_width: MIN_SIZE.0,
                min_height: MIN_SIZE.1,
            });
        }
        let s1 = half_size(width, height);
        let sizes = [(width, height), s1, half_size(s1.0, s1.1)];
        let too_large = ImageError::BufferTooShort {
            needed: usize::MAX,
            got: 0,
        };
        let mut at = 0usize;
        let mut take = |n: Option<usize>| -> Result<usize, ImageError> {
            let n = n.ok_or(too_large)?;
            let start = at;
            at = at.checked_add(n).ok_or(too_large)?;
            Ok(start)
        };
        let gray = [
            take(s1.0.checked_mul(s1.1))?,
            take(sizes[2].0.checked_mul(sizes[2].1))?,
        ];
        let mut cns = [[0; 2]; LEVELS];
        for (level, &(w, h)) in sizes.iter().enumerate() {
            for cam in 0..2 {
                cns[level][cam] = take(cns_len(w, h))?;
            }
        }
        Ok(CnsLayout {
            sizes,
            gray,
            cns,
            len: at,
        })
    }

    /// Image size at `level` (0 = full, 1 = half, 2 = quarter; clamped).
    pub fn size(&self, level: usize) -> (usize, usize) {
        self.sizes[level.min(LEVELS - 1)]
    }

    /// Bytes the buffer must hold.
    pub fn buffer_len(&self) -> usize {
        self.len
    }

    fn cns_range(&self, level: usize, cam: usize) -> core::ops::Range<usize> {
        let (w, h) = self.sizes[level];
        let at = self.cns[level][cam];
        at..at + 2 * w * h
    }

    /// Both images of `pair`, if they have this layout's size and `buffer` is long enough; checked
    /// before anything is written.
    fn check<'p, 'd>(
        &self,
        pair: &'p StereoPair<'d>,
        buffer: &[u8],
    ) -> Result<[&'p GrayImage<'d>; 2], ImageError> {
        if buffer.len() < self.len {
            return Err(ImageError::BufferTooShort {
                needed: self.len,
                got: buffer.len(),
            });
        }
        let (w, h) = self.sizes[0];
        let images = [&pair.left.image, &pair.right.image];
        if images.iter().any(|i| i.width() != w || i.height() != h) {
            // (The image error type has no "wrong size": report the size this layout needs.)
            return Err(ImageError::TooSmall {
                min_width: w,
                min_height: h,
            });
        }
        Ok(images)
    }

    /// Compute all six CNS images of `pair` into `buffer` (at least [`Self::buffer_len`] bytes).
    /// The pair must have this layout's size.
    pub fn compute(
        &self,
        pair: &StereoPair<'_>,
        config: &CnsConfig,
        buffer: &mut [u8],
    ) -> Result<(), ImageError> {
        let images = self.check(pair, buffer)?;
        for (cam, image) in images.into_iter().enumerate() {
            let r = self.cns_range(0, cam);
            compute_cns(image, config, &mut buffer[r])?;
            self.half_level(cam, image, config, buffer)?;
            // Halve the half (in its gray slot, before the CNS slots: source and destination
            // never overlap), then its CNS.
            let (w1, h1) = self.sizes[1];
            let (w2, h2) = self.sizes[2];
            let (g1, rest) = buffer.split_at_mut(self.gray[1]);
            let half =
                GrayImage::new_checked(&g1[self.gray[0]..self.gray[0] + w1 * h1], w1, h1, w1)?;
            half_image(&half, &mut rest[..w2 * h2])?;
            let r = self.cns_range(2, cam);
            let (grays, cns) = buffer.split_at_mut(r.start);
            let quarter =
                GrayImage::new_checked(&grays[self.gray[1]..self.gray[1] + w2 * h2], w2, h2, w2)?;
            compute_cns(&quarter, config, &mut cns[..r.len()])?;
        }
        Ok(())
    }

    /// Halve camera `cam`'s `image` into its gray slot and compute that level's CNS.
    fn half_level(
        &self,
        cam: usize,
        image: &GrayImage<'_>,
        config: &CnsConfig,
        buffer: &mut [u8],
    ) -> Result<(), ImageError> {
        let (w1, h1) = self.sizes[1];
        half_image(image, &mut buffer[self.gray[0]..self.gray[0] + w1 * h1])?;
        let r = self.cns_range(1, cam);
        let (grays, cns) = buffer.split_at_mut(r.start);
        let half =
            GrayImage::new_checked(&grays[self.gray[0]..self.gray[0] + w1 * h1], w1, h1, w1)?;
        compute_cns(&half, config, &mut cns[..r.len()])?;
        Ok(())
    }

    /// Only the half-resolution CNS images (and the half images they come from): what a frame
    /// of the global search that only scans reads ([`crate::detect::tracker::Detector::scans_only`];
    /// the scan runs at half resolution). The other levels keep what an earlier frame left
    /// there, so the scorer must not read them this frame.
    pub fn compute_half(
        &self,
        pair: &StereoPair<'_>,
        config: &CnsConfig,
        buffer: &mut [u8],
    ) -> Result<(), ImageError> {
        let images = self.check(pair, buffer)?;
        for (cam, image) in images.into_iter().enumerate() {
            self.half_level(cam, image, config, buffer)?;
        }
        Ok(())
    }

    /// Only the full-resolution CNS images, and only inside `regions` (`[left, right]`, clipped):
    /// what tracking reads. Everything else in `buffer` keeps what an earlier frame left there,
    /// so the scorer must not read outside the regions (nor the coarse levels) this frame.
    pub fn compute_regions(
        &self,
        pair: &StereoPair<'_>,
        config: &CnsConfig,
        regions: [Rect; 2],
        buffer: &mut [u8],
    ) -> Result<(), ImageError> {
        let images = self.check(pair, buffer)?;
        for (cam, image) in images.into_iter().enumerate() {
            let r = self.cns_range(0, cam);
            compute_cns_rect(image, config, regions[cam], &mut buffer[r])?;
        }
        Ok(())
    }

    /// The CNS image of `cam` (0 left, 1 right) at `level` in a buffer filled by
    /// [`Self::compute`].
    pub fn image<'b>(
        &self,
        buffer: &'b [u8],
        level: usize,
        cam: usize,
    ) -> Result<CnsImage<'b>, ImageError> {
        let level = level.min(LEVELS - 1);
        let r = self.cns_range(level, cam.min(1));
        let (w, h) = self.sizes[level];
        let data = buffer.get(r).ok_or(ImageError::BufferTooShort {
            needed: self.len,
            got: buffer.len(),
        })?;
        CnsImage::new_checked(data, w, h)
    }

    /// A scorer of `model` on the pyramid in `buffer` (all three levels), for a pair taken with
    /// `rig` (full-resolution cameras).
    pub fn scorer<'b, const V: usize, const P: usize>(
        &self,
        buffer: &'b [u8],
        model: &'b Model<'b>,
        rig: StereoRig,
    ) -> Result<ModelScorer<'b, V, P>, ImageError> {
        let img = |level, cam| self.image(buffer, level, cam);
        Ok(ModelScorer::new(model, rig, img(0, 0)?, img(0, 1)?)
            .with_coarse(img(1, 0)?, img(1, 1)?)
            .with_coarser(img(2, 0)?, img(2, 1)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::CameraImage;
    use crate::time::Instant;
    use std::vec;

    fn pair<'a>(l: &'a [u8], r: &'a [u8], w: usize, h: usize) -> StereoPair<'a> {
        let cam = |d| CameraImage {
            image: GrayImage::new_checked(d, w, h, w).unwrap(),
            time: Instant::ZERO,
            exposure_us: 0,
        };
        StereoPair {
            left: cam(l),
            right: cam(r),
        }
    }

    #[test]
    fn levels_equal_the_separate_computation() {
        let (w, h) = (37, 29);
        let l: std::vec::Vec<u8> = (0..w * h).map(|i| (i * 31 % 253) as u8).collect();
        let r: std::vec::Vec<u8> = (0..w * h).map(|i| (i * 17 % 241) as u8).collect();
        let layout = CnsLayout::new(w, h).unwrap();
        let mut buf = vec![0u8; layout.buffer_len()];
        let config = CnsConfig::default();
        layout
            .compute(&pair(&l, &r, w, h), &config, &mut buf)
            .unwrap();
        for (cam, src) in [&l, &r].into_iter().enumerate() {
            let mut cur = src.clone();
            for level in 0..LEVELS {
                let (lw, lh) = layout.size(level);
                if level > 0 {
                    let (pw, ph) = layout.size(level - 1);
                    let prev = GrayImage::new_checked(&cur, pw, ph, pw).unwrap();
                    let mut next = vec![0u8; lw * lh];
                    half_image(&prev, &mut next).unwrap();
                    cur = next;
                }
                let g = GrayImage::new_checked(&cur, lw, lh, lw).unwrap();
                let mut want = vec![0u8; 2 * lw * lh];
                compute_cns(&g, &config, &mut want).unwrap();
                let got = layout.image(&buf, level, cam).unwrap();
                assert_eq!(got.data(), &want[..], "level {level} camera {cam}");
            }
        }
    }

    #[test]
    fn regions_equal_the_whole_image_inside() {
        let (w, h) = (40, 30);
        let l: std::vec::Vec<u8> = (0..w * h).map(|i| (i * 13 % 249) as u8).collect();
        let layout = CnsLayout::new(w, h).unwrap();
        let config = CnsConfig::default();
        let mut full = vec![0u8; layout.buffer_len()];
        layout
            .compute(&pair(&l, &l, w, h), &config, &mut full)
            .unwrap();
        let mut part = vec![0u8; layout.buffer_len()];
        let rect = Rect::new(5, 4, 20, 10);
        layout
            .compute_regions(
                &pair(&l, &l, w, h),
                &config,
                [rect, Rect::new(0, 0, 100, 100)],
                &mut part,
            )
            .unwrap();
        let (a, b) = (
            layout.image(&full, 0, 0).unwrap(),
            layout.image(&part, 0, 0).unwrap(),
        );
        for y in 0..h {
            for x in 0..w {
                let inside = (5..25).contains(&x) && (4..14).contains(&y);
                if inside {
                    assert_eq!(a.get(x, y), b.get(x, y), "({x}, {y})");
                } else {
                    assert_eq!(b.get(x, y), Some([0, 0]));
                }
            }
        }
        assert_eq!(
            layout.image(&full, 0, 1).unwrap().data(),
            layout.image(&part, 0, 1).unwrap().data()
        );
    }

    #[test]
    fn bad_sizes_and_buffers_are_errors() {
        assert_eq!(CnsLayout::new(0, 10), Err(ImageError::ZeroSize));
        assert!(matches!(
            CnsLayout::new(11, 40),
            Err(ImageError::TooSmall { .. })
        ));
        assert!(CnsLayout::new(usize::MAX / 2, 1 << 20).is_err());
        let layout = CnsLayout::new(16, 16).unwrap();
        let img = vec![9u8; 16 * 16];
        let mut short = vec![0u8; layout.buffer_len() - 1];
        assert!(matches!(
            layout.compute(&pair(&img, &img, 16, 16), &CnsConfig::default(), &mut short),
            Err(ImageError::BufferTooShort { .. })
        ));
        let other = vec![9u8; 20 * 16];
        let mut buf = vec![0u8; layout.buffer_len()];
        assert!(layout
            .compute(
                &pair(&other, &other, 20, 16),
                &CnsConfig::default(),
                &mut buf
            )
            .is_err());
        assert!(layout.image(&short[..10], 0, 0).is_err());
    }
}
