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
    // Separable and exact: the vertical [1 3 3 1] sums (≤ 8·255) of a tile of columns, then the
    // horizontal ones (≤ 64·255, fits u16), rounded once. Plain loops over the interior so the
    // compiler vectorises them; border columns clamp.
    const TILE: usize = 256;
    let clamp_row = |y: isize| y.clamp(0, h as isize - 1) as usize;
    let mut v = [0u16; 2 * TILE + 2];
    for oy in 0..hh {
        let y0 = 2 * oy as isize - 1;
        let rows = [0, 1, 2, 3].map(|t| src.row(clamp_row(y0 + t)));
        let line = &mut out[oy * hw..(oy + 1) * hw];
        let mut ox0 = 0;
        while ox0 < hw {
            let n = (hw - ox0).min(TILE);
            // Input columns 2·ox0 − 1 ..= 2·(ox0 + n − 1) + 2, clamped.
            let x0 = 2 * ox0 as isize - 1;
            let cols = 2 * n + 2;
            let vt = &mut v[..cols];
            // Columns inside the image directly; the (at most one) column past each border
            // takes the border column's sum.
            let lo = (-x0).max(0) as usize;
            let hi = cols.min((w as isize - x0) as usize);
            let xs = (x0 + lo as isize) as usize;
            let [r0, r1, r2, r3] = rows.map(|r| &r[xs..xs + (hi - lo)]);
            for ((((vk, &a), &b), &c), &d) in vt[lo..hi].iter_mut().zip(r0).zip(r1).zip(r2).zip(r3)
            {
                *vk = a as u16 + 3 * (b as u16 + c as u16) + d as u16;
            }
            let (first, last) = (vt[lo], vt[hi - 1]);
            vt[..lo].fill(first);
            vt[hi..].fill(last);
            let pairs = vt.chunks_exact(2);
            for ((px, p), q) in line[ox0..ox0 + n]
                .iter_mut()
                .zip(pairs.clone())
                .zip(pairs.skip(1))
            {
                let acc = p[0] + 3 * (p[1] + q[0]) + q[1];
                *px = ((acc as u32 + 32) >> 6) as u8;
            }
            ox0 += n;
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
    use proptest::prelude::*;

    /// The filter as its definition: 16 taps per output pixel, borders clamped.
    fn half_reference(src: &GrayImage<'_>, out: &mut [u8]) {
        const W: [u32; 4] = [1, 3, 3, 1];
        let (w, h) = (src.width(), src.height());
        let (hw, hh) = half_size(w, h);
        let tap = |o: usize, n: usize, t: usize| (2 * o + t).saturating_sub(1).min(n - 1);
        for oy in 0..hh {
            for ox in 0..hw {
                let mut acc = 0u32;
                for (ty, wy) in W.iter().enumerate() {
                    let row = src.row(tap(oy, h, ty));
                    for (tx, wx) in W.iter().enumerate() {
                        acc += wy * wx * row[tap(ox, w, tx)] as u32;
                    }
                }
                out[oy * hw + ox] = ((acc + 32) >> 6) as u8;
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn separable_filter_equals_the_definition(
            w in 2usize..700, h in 2usize..12, pad in 0usize..5, seed in any::<u64>(),
        ) {
            let stride = w + pad;
            let mut x = seed | 1;
            let src: std::vec::Vec<u8> = (0..stride * h).map(|_| {
                x ^= x << 13; x ^= x >> 7; x ^= x << 17;
                if x % 7 == 0 { 255 } else { (x >> 24) as u8 }
            }).collect();
            let img = GrayImage::new_checked(&src, w, h, stride).unwrap();
            let (hw, hh) = half_size(w, h);
            let mut got = std::vec![0u8; hw * hh];
            let mut want = std::vec![0u8; hw * hh];
            half_image(&img, &mut got).unwrap();
            half_reference(&img, &mut want);
            prop_assert_eq!(got, want);
        }
    }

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
