//! Rasterized contours: what the rasterizer produces and the response kernels consume.
//!
//! A contour is a list of image points, each with the unit normal of the contour at that point,
//! quantized to signed bytes so an unsigned × signed multiply-add (`pmaddubsw`) of a CNS pixel
//! `(128 + 128·cx, 128 + 128·cy)` with `(nx, ny)` evaluates `n·cns` directly.

/// Scale of the quantized normals: `nx = round(NORMAL_SCALE · cos θ)`, `ny = round(NORMAL_SCALE · sin θ)`.
///
/// 64 keeps one `pmaddubsw` pair below int16 saturation for every direction:
/// `255·64 + 255·64 = 32640 ≤ 32767`.
pub const NORMAL_SCALE: i32 = 64;

/// One contour point: integer pixel position (pixel centres at integers) and quantized normal.
///
/// ```
/// use grab_core::vision::contour::{ContourPoint, NORMAL_SCALE};
/// let p = ContourPoint::new(10, 20, 0.6, 0.8);
/// assert_eq!((p.nx as i32, p.ny as i32), ((0.6 * NORMAL_SCALE as f32).round() as i32, (0.8 * NORMAL_SCALE as f32).round() as i32));
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[repr(C)]
pub struct ContourPoint {
    /// Column.
    pub x: i16,
    /// Row.
    pub y: i16,
    /// `round(NORMAL_SCALE · cos θ)` of the contour normal θ.
    pub nx: i8,
    /// `round(NORMAL_SCALE · sin θ)`.
    pub ny: i8,
}

impl ContourPoint {
    /// A point from a position and a unit normal `(cos θ, sin θ)` (clamped to ±1 each).
    pub fn new(x: i16, y: i16, cos: f32, sin: f32) -> Self {
        let q = |c: f32| {
            let c = if c.is_finite() {
                c.clamp(-1.0, 1.0)
            } else {
                0.0
            };
            libm::roundf(c * NORMAL_SCALE as f32) as i8
        };
        ContourPoint {
            x,
            y,
            nx: q(cos),
            ny: q(sin),
        }
    }
}
