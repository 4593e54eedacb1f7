//! The half-resolution level of an image and of its camera: the detector's coarse level.
//!
//! Contour responses are sharp: the CNS image of a step edge is strong within about one pixel
//! of it, so a contour a few pixels off scores little. On an image halved with a smoothing
//! filter a pixel covers two, and the same contour is found from twice as far — and there are a
//! quarter as many shifts to score. The global search and the first refinement passes run there;
//! the last passes run at full resolution.

use crate::geometry::{Intrinsics, StereoRig};
use crate::image::{GrayImage, ImageError};

/// Size of the half-resolution image of a `width × height` image.
pub const fn half_size(width: usize, height: usize) -> (usize, usize) {
    (width / 2, height / 2)
}

/// Halve `src` into `out` (`half_size` pixels, packed rows): each output pixel is the
/// `[1 3 3 1] ⊗ [1 3 3 1] / 64` weighted mean of the 4×4 input pixels around its 2×2 block
/// (borders clamped), rounded to nearest. Returns the output size.
///
/// ```
/// use grab_core::image::GrayImage;
/// use grab_core::vision::pyramid::half_image;
/// let src: Vec<u8> = (0..8 * 4).map(|i| if i % 8 < 4 { 20 } else { 220 }).collect();
/// let img = GrayImage::new_checked(&src, 8, 4, 8).unwrap();
/// let mut out = [0u8; 4 * 2];
/// assert_eq!(half_image(&img, &mut out), Ok((4, 2)));
/// assert_eq!(out[0], 20);
/// assert_eq!(out[3], 220);
/// assert!(out[1] > 20 && out[2] < 220); // the edge is smoothed across the middle
/// ```
pub fn half_image(src: &GrayImage<'_>, out: &mut [u8]) -> Result<(usize, usize), ImageError> {
    let (w, h) = (src.width(), src.height());
    let (hw, hh) = half_size(w, h);
    if hw == 0 || hh == 0 {
        return Err(ImageError::TooSmall {
            min_width: 2,
            min_height: 2,
        });
    }
    if out.len() < hw * hh {
        return Err(ImageError::BufferTooShort {
            needed: hw * hh,
            got: out.len(),
        });
    }
    const W: [u32; 4] = [1, 3, 3, 1];
    // Column indices of the four taps of each output column, clamped at the borders.
    let tap = |o: usize, n: usize, t: usize| (2 * o + t).saturating_sub(1).min(n - 1);
    for oy in 0..hh {
        let rows = [0, 1, 2, 3].map(|t| src.row(tap(oy, h, t)));
        let line = &mut out[oy * hw..(oy + 1) * hw];
        for (ox, px) in line.iter_mut().enumerate() {
            let mut acc = 0u32;
            for (ty, row) in rows.iter().enumerate() {
                let mut s = 0u32;
                for (tx, wx) in W.iter().enumerate() {
                    s += wx * row[tap(ox, w, tx)] as u32;
                }
                acc += W[ty] * s;
            }
            *px = ((acc + 32) >> 6) as u8;
        }
    }
    Ok((hw, hh))
}

/// The camera of the half-resolution image: pixel `(x, y)` there is the centre of pixels
/// `(2x, 2y)…(2x+1, 2y+1)` here, so `c' = (c − 0.5) / 2` and `f' = f / 2`.
pub fn half_intrinsics(k: &Intrinsics) -> Intrinsics {
    Intrinsics {
        width: k.width / 2,
        height: k.height / 2,
        fx: k.fx * 0.5,
        fy: k.fy * 0.5,
        cx: (k.cx - 0.5) * 0.5,
        cy: (k.cy - 0.5) * 0.5,
    }
}

/// The stereo rig of the half-resolution images (same poses, halved cameras).
pub fn half_rig(rig: &StereoRig) -> StereoRig {
    StereoRig {
        left: half_intrinsics(&rig.left),
        right: half_intrinsics(&rig.right),
        ..*rig
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn constant_images_stay_constant_and_odd_sizes_round_down() {
        let src = [77u8; 7 * 5];
        let img = GrayImage::new_checked(&src, 7, 5, 7).unwrap();
        let mut out = [0u8; 3 * 2];
        assert_eq!(half_image(&img, &mut out), Ok((3, 2)));
        assert!(out.iter().all(|&v| v == 77));
    }

    #[test]
    fn bad_sizes_are_errors() {
        let src = [0u8; 4];
        let img = GrayImage::new_checked(&src, 4, 1, 4).unwrap();
        assert!(half_image(&img, &mut [0u8; 8]).is_err());
        let src = [0u8; 16];
        let img = GrayImage::new_checked(&src, 4, 4, 4).unwrap();
        assert!(matches!(
            half_image(&img, &mut [0u8; 3]),
            Err(ImageError::BufferTooShort { .. })
        ));
    }

    #[test]
    fn a_point_projects_to_half_its_pixel_coordinates() {
        let k = Intrinsics {
            width: 640,
            height: 480,
            fx: 543.6,
            fy: 540.0,
            cx: 319.5,
            cy: 239.5,
        };
        let h = half_intrinsics(&k);
        for p in [Vec3::new(0.03, -0.02, 0.3), Vec3::new(-0.1, 0.05, 0.5)] {
            let (a, b) = (k.project(p).unwrap(), h.project(p).unwrap());
            // Full-resolution pixel x covers half-resolution x/2 − 0.25.
            assert!((b.x - (a.x * 0.5 - 0.25)).abs() < 1e-4, "{a} {b}");
            assert!((b.y - (a.y * 0.5 - 0.25)).abs() < 1e-4, "{a} {b}");
        }
    }
}
