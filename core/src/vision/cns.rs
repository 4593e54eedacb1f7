//! The contrast-normalised Sobel (CNS) image of equation (3) of the paper:
//!
//! `cns = √2·[Sx, Sy] / √(16·(M∗X²) − (M∗X)² + 256·σ²)`, `M = (1 2 1)ᵀ(1 2 1)`,
//!
//! with Sobel `Sx` positive where brightness grows to the right and `Sy` where it grows downwards.
//! The denominator is 16× the Sobel mask's weighted standard deviation, so `|cns| ≤ 1`: it measures
//! how *pure* a gradient the 3×3 neighbourhood is, independent of contrast and brightness. σ
//! (default 1 intensity unit) keeps flat regions at 0 instead of 0/0.
//!
//! Storage: two bytes per pixel, x then y, each `round(128·c) + 128` clamped to 0..=255, so that an
//! unsigned × signed `pmaddubsw` with a contour normal evaluates `n·cns` (see
//! [`response`](super::response)). The 1-pixel border is `(128, 128)`, i.e. zero.
//!
//! Implementation (the paper's section II.D): separable filters in 16 bits — one horizontal
//! `(1 2 1)` / `(−1 0 1)` pass per row whose `(1 2 1)` result serves both `Sy` and `M∗X`, then a
//! vertical pass; `X²` needs 32 bits (`M∗X² ≤ 16·255²`). Only the reciprocal square root is in
//! float (one modified Newton step from a bit-level guess), computed by a fixed sequence of IEEE
//! operations so every kernel gives the same bytes (see [`super::kernels::scalar`]). For σ ≥ 0.75
//! (the default 1 included) it is rounded to a 16-bit fixed-point factor and the bytes are one
//! rounding multiply of it with the Sobel sums (`pmulhrsw`); smaller σ make that factor too
//! large for 16 bits and keep a float multiply. Either way each byte is within one step of the
//! exact `128 + 128·cns` (at most 0.84 away, 0.59 for the float quantisation).
//! The image is processed in column strips of [`super::kernels::STRIP`] pixels with a few
//! rows of intermediates on the stack: no allocation, no scratch buffer from the caller.
//!
//! ```
//! use grab_core::image::GrayImage;
//! use grab_core::vision::cns::{compute_cns, CnsConfig};
//!
//! // A vertical step edge: dark left, bright right.
//! let mut px = [0u8; 8 * 4];
//! for (i, p) in px.iter_mut().enumerate() {
//!     *p = if i % 8 >= 4 { 200 } else { 20 };
//! }
//! let img = GrayImage::new_checked(&px, 8, 4, 8).unwrap();
//! let mut buf = [0u8; 2 * 8 * 4];
//! let cns = compute_cns(&img, &CnsConfig::default(), &mut buf).unwrap();
//! let [cx, cy] = cns.get(4, 1).unwrap();
//! assert!(cx > 200 && cy == 128); // points right, no vertical component
//! assert_eq!(cns.get(0, 0), Some([128, 128])); // border
//! assert_eq!(cns.get(1, 1), Some([128, 128])); // flat region
//! ```

use crate::image::{buffer_len, GrayImage, ImageError};

use super::kernels::{cns_interior, Kernel};

/// Parameters of the CNS image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CnsConfig {
    sigma: f32,
}

/// Why a σ was rejected: it must be finite and within [`CnsConfig::SIGMA_RANGE`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InvalidSigma(pub f32);

impl core::fmt::Display for InvalidSigma {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let (lo, hi) = CnsConfig::SIGMA_RANGE;
        write!(f, "CNS sigma {} is not within {lo}..={hi}", self.0)
    }
}

impl Default for CnsConfig {
    fn default() -> Self {
        CnsConfig { sigma: 1.0 }
    }
}

impl CnsConfig {
    /// Accepted σ (intensity units). Below 1/16 flat regions become noise amplifiers; above
    /// 255 every edge is suppressed. (From 0.75 up the kernels quantise in fixed point, below it
    /// in float: see [`super::kernels::scalar::FIXED_MIN_REG`].)
    pub const SIGMA_RANGE: (f32, f32) = (0.0625, 255.0);

    /// A configuration with regulariser σ (intensity units; the paper uses 1).
    ///
    /// ```
    /// use grab_core::vision::cns::CnsConfig;
    /// assert_eq!(CnsConfig::with_sigma(2.0).unwrap().regularizer(), 1024.0);
    /// assert!(CnsConfig::with_sigma(0.0).is_err());
    /// assert!(CnsConfig::with_sigma(f32::NAN).is_err());
    /// ```
    pub fn with_sigma(sigma: f32) -> Result<Self, InvalidSigma> {
        let (lo, hi) = Self::SIGMA_RANGE;
        if sigma.is_finite() && (lo..=hi).contains(&sigma) {
            Ok(CnsConfig { sigma })
        } else {
            Err(InvalidSigma(sigma))
        }
    }

    /// σ in intensity units.
    pub fn sigma(&self) -> f32 {
        self.sigma
    }

    /// The term `256·σ²` added under the square root.
    pub fn regularizer(&self) -> f32 {
        256.0 * self.sigma * self.sigma
    }
}

/// A pixel rectangle `[x, x + width) × [y, y + height)`. Rectangles are clipped to the image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Rect {
    /// Left column.
    pub x: usize,
    /// Top row.
    pub y: usize,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
}

impl Rect {
    /// A rectangle from its corner and size.
    pub const fn new(x: usize, y: usize, width: usize, height: usize) -> Self {
        Rect {
            x,
            y,
            width,
            height,
        }
    }

    /// `[x0, x1) × [y0, y1)` clipped to `w × h`, as `(x0, x1, y0, y1)` with `x0 ≤ x1`, `y0 ≤ y1`.
    fn clip(&self, w: usize, h: usize) -> (usize, usize, usize, usize) {
        let x0 = self.x.min(w);
        let y0 = self.y.min(h);
        let x1 = self.x.saturating_add(self.width).min(w);
        let y1 = self.y.saturating_add(self.height).min(h);
        (x0, x1, y0, y1)
    }
}

/// Bytes a CNS image of `width × height` needs (`2·width·height`), `None` on overflow.
pub fn cns_len(width: usize, height: usize) -> Option<usize> {
    width.checked_mul(height)?.checked_mul(2)
}

/// A borrowed CNS image: `height` rows of `width` pixels of two bytes (x, y), rows packed
/// (`2·width` bytes apart). Construct with [`CnsImage::new_checked`] or get one from
/// [`compute_cns`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CnsImage<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
}

impl<'a> CnsImage<'a> {
    /// Validate sizes against the buffer (at least `2·width·height` bytes).
    ///
    /// ```
    /// use grab_core::image::ImageError;
    /// use grab_core::vision::cns::CnsImage;
    /// let buf = [128u8; 2 * 4 * 3];
    /// assert!(CnsImage::new_checked(&buf, 4, 3).is_ok());
    /// assert_eq!(CnsImage::new_checked(&buf, 0, 3), Err(ImageError::ZeroSize));
    /// assert!(matches!(CnsImage::new_checked(&buf, 5, 3), Err(ImageError::BufferTooShort { .. })));
    /// ```
    pub fn new_checked(data: &'a [u8], width: usize, height: usize) -> Result<Self, ImageError> {
        let needed = packed_len(width, height, data.len())?;
        Ok(CnsImage {
            data: &data[..needed],
            width,
            height,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Bytes from one row to the next (`2·width`).
    pub fn stride(&self) -> usize {
        2 * self.width
    }

    /// The `2·width·height` bytes.
    pub fn data(&self) -> &'a [u8] {
        self.data
    }

    /// The two bytes (x, y) at `(x, y)`, `None` outside.
    pub fn get(&self, x: usize, y: usize) -> Option<[u8; 2]> {
        if x < self.width && y < self.height {
            let i = 2 * (y * self.width + x);
            Some([self.data[i], self.data[i + 1]])
        } else {
            None
        }
    }

    /// The dequantised vector `(b − 128) / 128` at `(x, y)`, `None` outside.
    pub fn vector(&self, x: usize, y: usize) -> Option<[f32; 2]> {
        self.get(x, y).map(|[a, b]| [dequantize(a), dequantize(b)])
    }
}

/// A CNS byte as the value it stands for: `(b − 128) / 128`.
pub fn dequantize(b: u8) -> f32 {
    (b as f32 - 128.0) / 128.0
}

/// The bytes of a packed CNS image (`2·width` bytes a row) in a buffer of `got` bytes, by the
/// image views' one size rule ([`buffer_len`]).
fn packed_len(width: usize, height: usize, got: usize) -> Result<usize, ImageError> {
    let row = width.checked_mul(2).ok_or(ImageError::BufferTooShort {
        needed: usize::MAX,
        got,
    })?;
    buffer_len(row, height, row, got)
}

fn check(img: &GrayImage<'_>, out_len: usize) -> Result<usize, ImageError> {
    img.require_at_least(3, 3)?;
    packed_len(img.width(), img.height(), out_len)
}

/// The CNS image of `img` into `out` (at least `2·width·height` bytes) with the fastest kernel
/// ([`Kernel::best`]). Returns the view of `out`.
///
/// Errors: images under 3×3 ([`ImageError::TooSmall`]), `out` too short
/// ([`ImageError::BufferTooShort`]). (Zero sizes and short strides cannot reach here:
/// [`GrayImage::new_checked`] rejects them.)
pub fn compute_cns<'o>(
    img: &GrayImage<'_>,
    config: &CnsConfig,
    out: &'o mut [u8],
) -> Result<CnsImage<'o>, ImageError> {
    compute_cns_with(Kernel::best(), img, config, out)
}

/// [`compute_cns`] with an explicit kernel (one the CPU lacks runs as the scalar reference,
/// which gives the same bytes).
pub fn compute_cns_with<'o>(
    kernel: Kernel,
    img: &GrayImage<'_>,
    config: &CnsConfig,
    out: &'o mut [u8],
) -> Result<CnsImage<'o>, ImageError> {
    let needed = check(img, out.len())?;
    let (w, h) = (img.width(), img.height());
    fill_interior(kernel, img, config.regularizer(), (1, w - 1, 1, h - 1), out);
    write_border(w, h, (0, w, 0, h), out);
    CnsImage::new_checked(&out[..needed], w, h)
}

/// The CNS image only inside `rects` (clipped to the image; for tracking), into the full-size
/// `out`; pixels outside every rectangle are left as they were. Border pixels inside a rectangle
/// get `(128, 128)`. Same errors as [`compute_cns`].
///
/// ```
/// use grab_core::image::GrayImage;
/// use grab_core::vision::cns::{compute_cns, compute_cns_rects, CnsConfig, Rect};
/// let px: [u8; 64] = core::array::from_fn(|i| (i * 37 % 251) as u8);
/// let img = GrayImage::new_checked(&px, 8, 8, 8).unwrap();
/// let (mut full, mut part) = ([0u8; 128], [7u8; 128]);
/// compute_cns(&img, &CnsConfig::default(), &mut full).unwrap();
/// compute_cns_rects(&img, &CnsConfig::default(), &[Rect::new(2, 3, 4, 2)], &mut part).unwrap();
/// assert_eq!(part[2 * (3 * 8 + 2)..2 * (3 * 8 + 6)], full[2 * (3 * 8 + 2)..2 * (3 * 8 + 6)]);
/// assert_eq!(part[0], 7); // untouched outside
/// ```
pub fn compute_cns_rects(
    img: &GrayImage<'_>,
    config: &CnsConfig,
    rects: &[Rect],
    out: &mut [u8],
) -> Result<(), ImageError> {
    compute_cns_rects_with(Kernel::best(), img, config, rects, out)
}

/// [`compute_cns_rects`] for a single rectangle.
pub fn compute_cns_rect(
    img: &GrayImage<'_>,
    config: &CnsConfig,
    rect: Rect,
    out: &mut [u8],
) -> Result<(), ImageError> {
    compute_cns_rects_with(Kernel::best(), img, config, &[rect], out)
}

/// [`compute_cns_rects`] with an explicit kernel.
pub fn compute_cns_rects_with(
    kernel: Kernel,
    img: &GrayImage<'_>,
    config: &CnsConfig,
    rects: &[Rect],
    out: &mut [u8],
) -> Result<(), ImageError> {
    check(img, out.len())?;
    let (w, h) = (img.width(), img.height());
    for r in rects {
        let (x0, x1, y0, y1) = r.clip(w, h);
        let interior = (x0.max(1), x1.min(w - 1), y0.max(1), y1.min(h - 1));
        fill_interior(kernel, img, config.regularizer(), interior, out);
        write_border(w, h, (x0, x1, y0, y1), out);
    }
    Ok(())
}

/// Set the border pixels of a `w × h` image that lie in `[x0, x1) × [y0, y1)` to (128, 128).
fn write_border(
    w: usize,
    h: usize,
    (x0, x1, y0, y1): (usize, usize, usize, usize),
    out: &mut [u8],
) {
    if x0 >= x1 || y0 >= y1 {
        return;
    }
    for y in y0..y1 {
        let row = &mut out[2 * y * w..2 * (y + 1) * w];
        if y == 0 || y == h - 1 {
            row[2 * x0..2 * x1].fill(128);
        } else {
            if x0 == 0 {
                row[..2].fill(128);
            }
            if x1 == w {
                row[2 * (w - 1)..].fill(128);
            }
        }
    }
}

/// Compute the CNS pixels of `[x0, x1) × [y0, y1)`, a part of the interior `[1, w−1) × [1, h−1)`
/// (nothing when empty).
fn fill_interior(
    kernel: Kernel,
    img: &GrayImage<'_>,
    reg: f32,
    (x0, x1, y0, y1): (usize, usize, usize, usize),
    out: &mut [u8],
) {
    if x0 < x1 && y0 < y1 {
        cns_interior(kernel, img, reg, (x0, x1, y0, y1), out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A test image stored with a stride.
    struct Img {
        w: usize,
        h: usize,
        stride: usize,
        px: [u8; 80 * 40],
    }

    impl Img {
        fn from_fn(w: usize, h: usize, stride: usize, f: impl Fn(usize, usize) -> u8) -> Img {
            assert!(stride >= w && stride * h <= 80 * 40);
            let mut px = [0xAA; 80 * 40];
            for y in 0..h {
                for x in 0..w {
                    px[y * stride + x] = f(x, y);
                }
            }
            Img { w, h, stride, px }
        }
        fn view(&self) -> GrayImage<'_> {
            GrayImage::new_checked(&self.px, self.w, self.h, self.stride).unwrap()
        }
    }

    /// Equation (3) in f64, straight from the 3×3 masks.
    fn reference(img: &GrayImage<'_>, x: usize, y: usize, sigma: f64) -> [f64; 2] {
        let p = |dx: isize, dy: isize| {
            img.get((x as isize + dx) as usize, (y as isize + dy) as usize)
                .unwrap() as f64
        };
        let m = [1.0, 2.0, 1.0];
        let (mut sx, mut sy, mut mx, mut mx2) = (0.0, 0.0, 0.0, 0.0);
        for j in 0..3 {
            for i in 0..3 {
                let v = p(i as isize - 1, j as isize - 1);
                sx += (i as f64 - 1.0) * m[j] * v;
                sy += (j as f64 - 1.0) * m[i] * v;
                mx += m[i] * m[j] * v;
                mx2 += m[i] * m[j] * v * v;
            }
        }
        let d = libm::sqrt(16.0 * mx2 - mx * mx + 256.0 * sigma * sigma);
        [
            core::f64::consts::SQRT_2 * sx / d,
            core::f64::consts::SQRT_2 * sy / d,
        ]
    }

    fn cns_of(kernel: Kernel, img: &GrayImage<'_>, cfg: &CnsConfig) -> [u8; 2 * 80 * 40] {
        let mut out = [0u8; 2 * 80 * 40];
        compute_cns_with(kernel, img, cfg, &mut out).unwrap();
        out
    }

    fn assert_all_kernels_equal(img: &GrayImage<'_>, cfg: &CnsConfig) {
        let n = 2 * img.width() * img.height();
        let want = cns_of(Kernel::Scalar, img, cfg);
        for k in Kernel::available() {
            let got = cns_of(k, img, cfg);
            if let Some(i) = (0..n).find(|&i| got[i] != want[i]) {
                panic!(
                    "{k:?} differs at pixel {} ({}, {}) of {}x{}: {} vs {}",
                    i / 2,
                    (i / 2) % img.width(),
                    (i / 2) / img.width(),
                    img.width(),
                    img.height(),
                    got[i],
                    want[i]
                );
            }
        }
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let px = [0u8; 64];
        let cfg = CnsConfig::default();
        let mut out = [0u8; 128];
        for (w, h) in [(2, 8), (8, 2), (1, 1), (2, 2)] {
            let img = GrayImage::new_checked(&px, w, h, w).unwrap();
            assert_eq!(
                compute_cns(&img, &cfg, &mut out),
                Err(ImageError::TooSmall {
                    min_width: 3,
                    min_height: 3
                })
            );
            assert!(compute_cns_rects(&img, &cfg, &[Rect::new(0, 0, 9, 9)], &mut out).is_err());
        }
        let img = GrayImage::new_checked(&px, 8, 8, 8).unwrap();
        assert_eq!(
            compute_cns(&img, &cfg, &mut out[..127]),
            Err(ImageError::BufferTooShort {
                needed: 128,
                got: 127
            })
        );
        assert!(compute_cns_rect(&img, &cfg, Rect::new(1, 1, 2, 2), &mut out[..10]).is_err());
        // Zero sizes and short strides are stopped by the image view itself.
        assert_eq!(
            GrayImage::new_checked(&px, 0, 8, 8),
            Err(ImageError::ZeroSize)
        );
        assert_eq!(
            GrayImage::new_checked(&px, 8, 8, 7),
            Err(ImageError::StrideTooShort)
        );
        assert!(CnsImage::new_checked(&out, 9, 8).is_err());
        assert!(CnsImage::new_checked(&out, usize::MAX, 3).is_err());
        for bad in [0.0, -1.0, 1e-3, 300.0, f32::INFINITY, f32::NAN] {
            assert!(CnsConfig::with_sigma(bad).is_err(), "{bad}");
        }
    }

    /// σ of both quantisations: the float one (below 0.75), the fixed point from its smallest σ
    /// (the largest normaliser) up to the largest σ.
    const SIGMAS: [f32; 7] = [0.0625, 0.5, 0.7499, 0.75, 1.0, 30.0, 255.0];

    #[test]
    fn constant_images_are_zero_everywhere() {
        for sigma in SIGMAS {
            let cfg = CnsConfig::with_sigma(sigma).unwrap();
            for v in [0u8, 1, 128, 254, 255] {
                let img = Img::from_fn(37, 9, 40, |_, _| v);
                let out = cns_of(Kernel::best(), &img.view(), &cfg);
                assert!(
                    out[..2 * 37 * 9].iter().all(|&b| b == 128),
                    "value {v}, σ {sigma}"
                );
                assert_all_kernels_equal(&img.view(), &cfg);
            }
        }
    }

    #[test]
    fn axis_aligned_steps_have_the_known_answer() {
        // Full-contrast step between columns 4|5: at x = 4 and x = 5 the neighbourhood is
        // (0, 0, 255) / (0, 255, 255): cns_x = 1020·√2 / √(16·4·255² − 1020² + 256) = 0.81646,
        // 128·c = 104.51 → 233 exactly rounded; the kernels' one-step 1/√ and 16-bit fixed
        // point may land one step off, never more.
        let cfg = CnsConfig::default();
        let right = Img::from_fn(10, 6, 10, |x, _| if x >= 5 { 255 } else { 0 });
        let left = Img::from_fn(10, 6, 10, |x, _| if x >= 5 { 0 } else { 255 });
        let down = Img::from_fn(6, 10, 6, |_, y| if y >= 5 { 255 } else { 0 });
        let r = cns_of(Kernel::Scalar, &right.view(), &cfg);
        let l = cns_of(Kernel::Scalar, &left.view(), &cfg);
        let d = cns_of(Kernel::Scalar, &down.view(), &cfg);
        for y in 1..5 {
            for x in [4, 5] {
                let i = 2 * (y * 10 + x);
                let near = |b: u8, want: i32| (b as i32 - want).abs() <= 1;
                assert!(near(r[i], 233) && r[i + 1] == 128, "{:?}", &r[i..i + 2]);
                assert!(near(l[i], 23) && l[i + 1] == 128, "{:?}", &l[i..i + 2]);
                let j = 2 * (x * 6 + y);
                assert!(d[j] == 128 && near(d[j + 1], 233), "{:?}", &d[j..j + 2]);
                // Mirror symmetry is exact: right and left steps are 128 ± the same value.
                assert_eq!(r[i] as i32 - 128, 128 - l[i] as i32);
            }
            for x in [1, 2, 3, 6, 7, 8] {
                assert_eq!(&r[2 * (y * 10 + x)..][..2], &[128, 128]);
            }
        }
    }

    #[test]
    fn step_edges_point_along_the_gradient_at_every_angle() {
        // Anti-aliased half plane (16× supersampled) through the image centre, bright side
        // in direction θ. Along the edge the CNS direction must be θ and its length near the
        // ideal-ramp value.
        let cfg = CnsConfig::default();
        for deg in [0.0f64, 20.0, 45.0, 70.0, 90.0, 135.0, 180.0, 250.0, 315.0] {
            let th = deg.to_radians();
            let (c, s) = (libm::cos(th), libm::sin(th));
            let img = Img::from_fn(31, 31, 31, |x, y| {
                let mut acc = 0.0;
                for k in 0..16 {
                    let sx = x as f64 - 15.0 + ((k % 4) as f64 - 1.5) / 4.0;
                    let sy = y as f64 - 15.0 + ((k / 4) as f64 - 1.5) / 4.0;
                    acc += if sx * c + sy * s > 0.0 { 230.0 } else { 20.0 };
                }
                libm::round(acc / 16.0) as u8
            });
            let out = cns_of(Kernel::Scalar, &img.view(), &cfg);
            let mut checked = 0;
            for y in 5..26 {
                for x in 5..26 {
                    let dist = (x as f64 - 15.0) * c + (y as f64 - 15.0) * s;
                    if dist.abs() > 0.3 {
                        continue;
                    }
                    let i = 2 * (y * 31 + x);
                    let v = [dequantize(out[i]) as f64, dequantize(out[i + 1]) as f64];
                    let ang = libm::atan2(v[1], v[0]);
                    let mut diff = (ang - th).abs() % core::f64::consts::TAU;
                    if diff > core::f64::consts::PI {
                        diff = core::f64::consts::TAU - diff;
                    }
                    let len = libm::sqrt(v[0] * v[0] + v[1] * v[1]);
                    assert!(
                        diff < 6f64.to_radians(),
                        "{deg}°: at ({x},{y}) angle {}",
                        ang.to_degrees()
                    );
                    assert!(
                        (0.6..=1.0).contains(&len),
                        "{deg}°: at ({x},{y}) |cns| = {len}"
                    );
                    checked += 1;
                }
            }
            assert!(checked >= 10, "{deg}°: only {checked} edge pixels");
            assert_all_kernels_equal(&img.view(), &cfg);
        }
    }

    #[test]
    fn maximum_contrast_patterns_agree_across_kernels() {
        for sigma in SIGMAS {
            maximum_contrast_patterns(sigma);
        }
    }

    /// Extreme `D` and `|S|` up to 1020: every kernel equals the reference, within one step of
    /// f64.
    fn maximum_contrast_patterns(sigma: f32) {
        let cfg = CnsConfig::with_sigma(sigma).unwrap();
        let pats: [fn(usize, usize) -> u8; 6] = [
            |x, _| if x >= 5 { 255 } else { 0 },
            |x, y| if (x + y) % 2 == 0 { 255 } else { 0 },
            |x, _| if x % 2 == 0 { 255 } else { 0 },
            |_, y| if y % 2 == 0 { 0 } else { 255 },
            |x, y| if (x / 2 + y / 3) % 2 == 0 { 255 } else { 0 },
            |x, y| if x == y || x == 20 - y { 255 } else { 0 },
        ];
        for f in pats {
            for (w, h) in [(3, 3), (17, 5), (33, 7), (80, 4), (71, 3)] {
                let img = Img::from_fn(w, h, w, f);
                assert_all_kernels_equal(&img.view(), &cfg);
                let out = cns_of(Kernel::Scalar, &img.view(), &cfg);
                for y in 1..h - 1 {
                    for x in 1..w - 1 {
                        let r = reference(&img.view(), x, y, sigma as f64);
                        for c in 0..2 {
                            let q = out[2 * (y * w + x) + c] as f64 - 128.0;
                            let want = (128.0 * r[c]).clamp(-128.0, 127.0);
                            assert!((q - want).abs() <= 1.0, "σ {sigma} ({x},{y}) {q} vs {want}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn whole_image_equals_union_of_rects() {
        let img = Img::from_fn(75, 20, 77, |x, y| ((x * 31 + y * 17) ^ (x * y)) as u8);
        let cfg = CnsConfig::with_sigma(3.0).unwrap();
        for k in Kernel::available() {
            let full = cns_of(k, &img.view(), &cfg);
            let mut parts = [0u8; 2 * 80 * 40];
            let rects = [
                Rect::new(0, 0, 30, 11),
                Rect::new(30, 0, 100, 11),
                Rect::new(0, 11, 75, 100),
            ];
            compute_cns_rects_with(k, &img.view(), &cfg, &rects, &mut parts).unwrap();
            assert_eq!(parts[..2 * 75 * 20], full[..2 * 75 * 20], "{k:?}");
        }
    }

    /// Images wider than one strip ([`super::super::kernels::STRIP`] columns), including
    /// interiors that leave a last strip narrower than one 8-pixel chunk, and rectangles of
    /// every width near a chunk's: every kernel gives the reference's bytes.
    #[test]
    fn wide_images_and_narrow_rects_equal_scalar_with_every_kernel() {
        extern crate std;
        use std::vec;
        for (w, h) in [
            (258, 4),
            (259, 5),
            (263, 4),
            (265, 3),
            (266, 4),
            (520, 5),
            (640, 4),
        ] {
            for sigma in [0.5f32, 1.0, 40.0] {
                let px: std::vec::Vec<u8> = (0..w * h)
                    .map(|i| ((i * 7919) ^ (i / w * 31) ^ (i >> 3)) as u8)
                    .collect();
                let img = GrayImage::new_checked(&px, w, h, w).unwrap();
                let cfg = CnsConfig::with_sigma(sigma).unwrap();
                let mut want = vec![0u8; 2 * w * h];
                compute_cns_with(Kernel::Scalar, &img, &cfg, &mut want).unwrap();
                for k in Kernel::available() {
                    let mut got = vec![0u8; 2 * w * h];
                    compute_cns_with(k, &img, &cfg, &mut got).unwrap();
                    assert!(got == want, "{k:?} {w}x{h} σ {sigma}");
                    for (x, rw) in [(1, 7), (1, 8), (3, 9), (250, 15), (100, 17)] {
                        let mut part = vec![7u8; 2 * w * h];
                        let r = Rect::new(x, 0, rw, h);
                        compute_cns_rects_with(k, &img, &cfg, &[r], &mut part).unwrap();
                        for y in 0..h {
                            let row = 2 * y * w;
                            let (a, b) = (row + 2 * x, row + 2 * (x + rw).min(w));
                            assert!(part[a..b] == want[a..b], "{k:?} {w}x{h} rect {r:?}");
                        }
                    }
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn kernels_equal_scalar_and_scalar_is_within_one_step_of_f64(
            w in 3usize..=80, h in 3usize..=12, pad in 0usize..3,
            seed in any::<u64>(), smooth in any::<bool>(),
            // Both quantisations; the fixed point most often, from its smallest σ.
            sigma in prop_oneof![
                1 => 0.0625f32..0.75,
                2 => 0.75f32..1.5,
                1 => 1.5f32..=255.0,
            ],
        ) {
            let stride = (w + pad).min(80);
            let hash = |x: usize, y: usize| {
                let mut z = seed ^ ((x as u64) << 32 | y as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
                z ^= z >> 29;
                z = z.wrapping_mul(0xBF58_476D_1CE4_E5B9);
                (z ^ (z >> 32)) as u8
            };
            let img = Img::from_fn(w, h, stride, |x, y| {
                if smooth { ((x * 9 + y * 5) as u8).wrapping_add(hash(x, y) % 8) } else { hash(x, y) }
            });
            let cfg = CnsConfig::with_sigma(sigma).unwrap();
            assert_all_kernels_equal(&img.view(), &cfg);
            let out = cns_of(Kernel::Scalar, &img.view(), &cfg);
            for y in 0..h {
                for x in 0..w {
                    let i = 2 * (y * w + x);
                    if x == 0 || y == 0 || x == w - 1 || y == h - 1 {
                        prop_assert_eq!(&out[i..i + 2], &[128, 128]);
                        continue;
                    }
                    let r = reference(&img.view(), x, y, sigma as f64);
                    prop_assert!(r[0] * r[0] + r[1] * r[1] <= 1.0 + 1e-9);
                    for c in 0..2 {
                        let q = out[i + c] as f64 - 128.0;
                        prop_assert!((q - (128.0 * r[c]).clamp(-128.0, 127.0)).abs() <= 1.0);
                    }
                }
            }
        }

        #[test]
        fn rects_equal_the_whole_image_inside(
            w in 3usize..=80, h in 3usize..=10, x in 0usize..90, y in 0usize..12,
            rw in 0usize..90, rh in 0usize..12, seed in any::<u8>(),
        ) {
            let img = Img::from_fn(w, h, w, |i, j| ((i * 13 + j * 29) as u8) ^ seed.rotate_left(i as u32));
            let cfg = CnsConfig::default();
            for k in Kernel::available() {
                let full = cns_of(k, &img.view(), &cfg);
                let mut part = [7u8; 2 * 80 * 40];
                compute_cns_rects_with(k, &img.view(), &cfg, &[Rect::new(x, y, rw, rh)], &mut part).unwrap();
                for j in 0..h {
                    for i in 0..w {
                        let inside = i >= x && i < x + rw && j >= y && j < y + rh;
                        let p = 2 * (j * w + i);
                        if inside {
                            prop_assert_eq!(&part[p..p + 2], &full[p..p + 2]);
                        } else {
                            prop_assert_eq!(&part[p..p + 2], &[7, 7]);
                        }
                    }
                }
            }
        }
    }
}
