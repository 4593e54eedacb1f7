//! The contour response of equations (1), (4) and (5): how much a CNS image supports a contour.
//!
//! For a contour of points `pᵢ` with unit normals `nᵢ`, shifted by `s`:
//! `cresp(s) = 1/N · Σᵢ (nᵢ · cns(pᵢ + s))²  ∈ [0, 1]`
//! — `cos²` of the angle between normal and observed gradient times `|cns|²`.
//!
//! It is always evaluated for a whole block of shifts at once, `s ∈ origin + [0, B)²` with
//! `B = 8` or `16` (the paper's trick: one SIMD instruction serves 8 or 16 neighbouring pixels).
//! The result `r[dy][dx]` belongs to the shift `origin + (dx, dy)`.
//!
//! **Integer definition** (what every kernel computes, bit for bit): with the normal bytes
//! clamped to ±[`NORMAL_SCALE`] and the CNS bytes `b`, `dot = nx·(bx − 128) + ny·(by − 128)`
//! (exact, `|dot| ≤ 16384`), the per-point term is `(dot² + 2¹⁴) >> 15` (`pmulhrsw`, so 1.0 ≙
//! 2048 with rounding, not truncation), and the response is `Σ terms / (2048·N)`, capped at 1 (a
//! quantised normal and CNS pixel can overshoot 1 by a fraction of a percent).
//!
//! **Points outside the image** (after shifting) contribute 0 but still count in `N`. The
//! alternative — averaging over the visible points only — would reward shifting a contour off
//! the image until only its best few points remain; with 0 the response of a partly visible
//! object is its visible fraction times its support, which never beats a fully visible match.
//! The image border (1 pixel of `(128, 128)`) also gives 0, consistently.
//!
//! **Stereo**: [`stereo_response_8x8`] weights every point of both contours equally (the sum of
//! both contours' terms over the sum of their lengths), which is equation (1) integrated over
//! both contours. A mean of the two responses would give a view in which the rasterizer kept
//! only a handful of points (the object near the image edge) the same weight as a full view,
//! making the estimate noisy; with point weighting each view counts by how much of the object
//! it shows. When both contours have equal length the two definitions agree.
//!
//! ```
//! use grab_core::vision::cns::CnsImage;
//! use grab_core::vision::contour::ContourPoint;
//! use grab_core::vision::response::response_8x8;
//!
//! // A 16×16 CNS image with a perfect rightward gradient (x byte 255 ≈ +1) in column 5.
//! let mut buf = [128u8; 2 * 16 * 16];
//! for y in 0..16 {
//!     buf[2 * (y * 16 + 5)] = 255;
//! }
//! let cns = CnsImage::new_checked(&buf, 16, 16).unwrap();
//! // A vertical contour with rightward normals at x = 2, rows 2..6.
//! let contour: [ContourPoint; 4] = core::array::from_fn(|i| ContourPoint::new(2, 2 + i as i16, 1.0, 0.0));
//! let r = response_8x8(&cns, &contour, (0, 0)).unwrap();
//! assert!(r[0][3] > 0.98); // shift (3, 0) puts the contour on the edge
//! assert_eq!(r[0][0], 0.0);
//! ```

use super::cns::CnsImage;
use super::contour::{ContourPoint, NORMAL_SCALE};
use super::kernels::{
    accumulate_16x16, accumulate_16x16_checked, accumulate_8x8, accumulate_8x8_checked,
    accumulate_8x8_pair_checked, response_term, CheckedPoints, Kernel, PreparedPoint,
};

/// An 8×8 block of responses, `[dy][dx]`.
pub type Block8 = [[f32; 8]; 8];

/// Longest contour accepted: keeps every 32-bit sum below `65536·8192 = 2²⁹`.
pub const MAX_CONTOUR_POINTS: usize = 65536;

/// The value of a per-point term that stands for 1.0.
pub const TERM_ONE: u32 = 2048;

/// Why a response was not computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResponseError {
    /// The contour has more than [`MAX_CONTOUR_POINTS`] points.
    ContourTooLong {
        /// Its length.
        len: usize,
    },
    /// A [`PreparedContour`] was prepared for a CNS image of another width.
    WidthMismatch {
        /// Width it was prepared for.
        prepared: usize,
        /// Width of the CNS image.
        image: usize,
    },
}

impl core::fmt::Display for ResponseError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ResponseError::ContourTooLong { len } => write!(
                f,
                "contour has {len} points, at most {MAX_CONTOUR_POINTS} are supported"
            ),
            ResponseError::WidthMismatch { prepared, image } => write!(
                f,
                "contour prepared for CNS width {prepared}, image is {image} wide"
            ),
        }
    }
}

/// One camera's part of a stereo evaluation: its CNS image, the contour rasterized into it and
/// the block origin (shift of the block's (0, 0) entry).
#[derive(Clone, Copy, Debug)]
pub struct View<'a> {
    /// The CNS image.
    pub cns: &'a CnsImage<'a>,
    /// The contour in this image's pixel coordinates.
    pub contour: &'a [ContourPoint],
    /// Shift of block entry (0, 0), pixels.
    pub origin: (i32, i32),
}

/// How many points are prepared on the stack at a time.
const CHUNK: usize = 64;

/// Bytes of one row of a padded 8×8 tile (8 CNS pixels).
const TILE_ROW: usize = 16;
/// Bytes of one padded 8×8 tile.
const TILE: usize = 8 * TILE_ROW;
/// Tiles filled before they are scored (few points cross the border; a small buffer is quick
/// to initialise).
const TILES: usize = 16;

/// Add the per-point terms of `contour` for the `B × B` shifts from `origin` to `sums[dy·B+dx]`.
fn add_sums<const B: usize>(
    kernel: Kernel,
    cns: &CnsImage<'_>,
    contour: &[ContourPoint],
    origin: (i32, i32),
    sums: &mut [u32],
) -> Result<(), ResponseError> {
    if contour.len() > MAX_CONTOUR_POINTS {
        return Err(ResponseError::ContourTooLong { len: contour.len() });
    }
    let (w, h) = (cns.width() as i64, cns.height() as i64);
    let stride = cns.stride();
    let data = cns.data();
    let bb = B as i64;
    // 8×8 blocks that cross the image border are copied into tiles padded with the CNS bytes
    // (128, 128), whose term is 0 like that of a shift off the image: the kernel then scores
    // them as it scores the inside points (one tile: 8 rows of 8 pixels, 16 bytes a row).
    let mut tiles = [128u8; TILE * TILES];
    for chunk in contour.chunks(CHUNK) {
        let mut prepared = [PreparedPoint::default(); CHUNK];
        let mut tiled = [PreparedPoint::default(); TILES];
        let (mut n, mut nt) = (0, 0);
        for p in chunk {
            let x = p.x as i64 + origin.0 as i64;
            let y = p.y as i64 + origin.1 as i64;
            if x >= 0 && y >= 0 && x + bb <= w && y + bb <= h {
                let offset = (y as usize) * stride + 2 * x as usize;
                prepared[n] = PreparedPoint::new(offset, p.nx, p.ny);
                n += 1;
                continue;
            }
            // Partly (or wholly) outside: only the shifts that land inside the image add.
            let (dx0, dx1) = ((-x).clamp(0, bb), (w - x).clamp(0, bb));
            let (dy0, dy1) = ((-y).clamp(0, bb), (h - y).clamp(0, bb));
            if dx0 >= dx1 || dy0 >= dy1 {
                continue;
            }
            if B == 8 {
                let tile = &mut tiles[nt * TILE..(nt + 1) * TILE];
                fill_tile(tile, cns, (x, y), (dx0, dx1), (dy0, dy1));
                tiled[nt] = PreparedPoint::new(nt * TILE, p.nx, p.ny);
                nt += 1;
                if nt == TILES {
                    let s: &mut [u32; 64] =
                        (&mut sums[..64]).try_into().expect("B = 8 has 64 sums");
                    accumulate_8x8(kernel, &tiles, TILE_ROW, &tiled[..nt], 0, s);
                    nt = 0;
                }
                continue;
            }
            // The scalar definition, shift by shift.
            let (nx, ny) = PreparedPoint::new(0, p.nx, p.ny).nx_ny();
            for dy in dy0..dy1 {
                let row = (y + dy) as usize * stride;
                for dx in dx0..dx1 {
                    let i = row + 2 * (x + dx) as usize;
                    sums[(dy * bb + dx) as usize] += response_term(data[i], data[i + 1], nx, ny);
                }
            }
        }
        let pts = &prepared[..n];
        if B == 8 {
            let s: &mut [u32; 64] = (&mut sums[..64]).try_into().expect("B = 8 has 64 sums");
            accumulate_8x8(kernel, data, stride, pts, 0, s);
            if nt > 0 {
                accumulate_8x8(kernel, &tiles, TILE_ROW, &tiled[..nt], 0, s);
            }
        } else {
            let s: &mut [u32; 256] = (&mut sums[..256]).try_into().expect("B = 16 has 256 sums");
            accumulate_16x16(kernel, data, stride, pts, 0, s);
        }
    }
    Ok(())
}

/// Fill one 8×8 tile for the block at `(x, y)`: the shifts `dx0..dx1` × `dy0..dy1` (the ones
/// inside the image) copied from `cns`, every other shift the neutral bytes (128, 128).
fn fill_tile(
    tile: &mut [u8],
    cns: &CnsImage<'_>,
    (x, y): (i64, i64),
    (dx0, dx1): (i64, i64),
    (dy0, dy1): (i64, i64),
) {
    let (data, stride) = (cns.data(), cns.stride());
    tile.fill(128);
    let len = 2 * (dx1 - dx0) as usize;
    for dy in dy0..dy1 {
        let src = (y + dy) as usize * stride + 2 * (x + dx0) as usize;
        let dst = dy as usize * TILE_ROW + 2 * dx0 as usize;
        tile[dst..dst + len].copy_from_slice(&data[src..src + len]);
    }
}

/// [`add_sums`] for 8×8 blocks of a prepared contour into `sums` and of the contour with turned
/// normals ([`PreparedPoint::turned`]) into `turned`, in one pass over the CNS bytes (the
/// orientation contrast's two halves), for a contour whose box crosses the image border: the
/// points whose blocks lie inside keep their prepared normals (offsets moved by the box's
/// corner `min + origin`), the others go through padded tiles, as in [`add_sums`].
fn add_pair_sums_8x8(
    kernel: Kernel,
    cns: &CnsImage<'_>,
    (contour, prepared): (&[ContourPoint], &[PreparedPoint]),
    min: (i64, i64),
    origin: (i32, i32),
    sums: &mut [u32; 64],
    turned: &mut [u32; 64],
) {
    let (w, h) = (cns.width() as i64, cns.height() as i64);
    let stride = cns.stride();
    let data = cns.data();
    // The byte offset of the box's corner, wrapped when it lies left of or above the image: a
    // prepared offset (from the corner) added to it gives an inside point's offset exactly.
    let (cx, cy) = (min.0 + origin.0 as i64, min.1 + origin.1 as i64);
    let corner = (cy.wrapping_mul(stride as i64)).wrapping_add(2 * cx) as usize;
    // Filled as needed, tile by tile: heapless vectors leave their unused storage
    // uninitialised, where arrays would fill 2 KiB of tiles and 1.5 KiB of points every call
    // (this path runs for most blocks of the patch scan, whose proxies cross the border).
    let mut tiles = heapless::Vec::<u8, { TILE * TILES }>::new();
    let mut inside = heapless::Vec::<PreparedPoint, CHUNK>::new();
    let mut tiled = heapless::Vec::<PreparedPoint, TILES>::new();
    for (chunk, chunk_prepared) in contour.chunks(CHUNK).zip(prepared.chunks(CHUNK)) {
        inside.clear();
        for (p, q) in chunk.iter().zip(chunk_prepared) {
            let x = p.x as i64 + origin.0 as i64;
            let y = p.y as i64 + origin.1 as i64;
            if x >= 0 && y >= 0 && x + 8 <= w && y + 8 <= h {
                // At most CHUNK points per chunk: never full.
                let _ = inside.push(PreparedPoint {
                    offset: corner.wrapping_add(q.offset),
                    ..*q
                });
                continue;
            }
            let (dx0, dx1) = ((-x).clamp(0, 8), (w - x).clamp(0, 8));
            let (dy0, dy1) = ((-y).clamp(0, 8), (h - y).clamp(0, 8));
            if dx0 >= dx1 || dy0 >= dy1 {
                continue;
            }
            let at = tiled.len() * TILE;
            // `tiled` is flushed when full, so `tiles` has room for one more tile.
            let _ = tiles.resize(at + TILE, 128);
            fill_tile(&mut tiles[at..], cns, (x, y), (dx0, dx1), (dy0, dy1));
            let _ = tiled.push(PreparedPoint { offset: at, ..*q });
            if tiled.is_full() {
                let c = CheckedPoints::new(&tiled);
                accumulate_8x8_pair_checked(kernel, &tiles, TILE_ROW, &c, 0, sums, turned);
                tiled.clear();
                tiles.clear();
            }
        }
        let c = CheckedPoints::new(&inside);
        accumulate_8x8_pair_checked(kernel, data, stride, &c, 0, sums, turned);
    }
    if !tiled.is_empty() {
        let c = CheckedPoints::new(&tiled);
        accumulate_8x8_pair_checked(kernel, &tiles, TILE_ROW, &c, 0, sums, turned);
    }
}

/// `sum / (2048·points)` capped at 1; 0 for no points. (A division, not a multiplication by a
/// reciprocal: on x87 targets the reciprocal's excess precision would make a block and a single
/// shift disagree in the last bit. The block's 64 divisions vectorise.)
fn mean(sum: u32, points: usize) -> f32 {
    if points == 0 {
        return 0.0;
    }
    let r = sum as f32 / (TERM_ONE as f32 * points as f32);
    r.min(1.0)
}

fn block<const B: usize>(sums: &[u32], points: usize) -> [[f32; B]; B] {
    let mut out = [[0.0; B]; B];
    for (dy, row) in out.iter_mut().enumerate() {
        for (dx, v) in row.iter_mut().enumerate() {
            *v = mean(sums[dy * B + dx], points);
        }
    }
    out
}

/// The 8×8 block of responses of `contour` on `cns`, shifted by `origin + (dx, dy)` for
/// `dx, dy ∈ 0..8`; `r[dy][dx]`. With the fastest kernel. An empty contour gives zeros.
pub fn response_8x8(
    cns: &CnsImage<'_>,
    contour: &[ContourPoint],
    origin: (i32, i32),
) -> Result<[[f32; 8]; 8], ResponseError> {
    response_8x8_with(Kernel::best(), cns, contour, origin)
}

/// [`response_8x8`] with an explicit kernel.
pub fn response_8x8_with(
    kernel: Kernel,
    cns: &CnsImage<'_>,
    contour: &[ContourPoint],
    origin: (i32, i32),
) -> Result<[[f32; 8]; 8], ResponseError> {
    let mut sums = [0u32; 64];
    add_sums::<8>(kernel, cns, contour, origin, &mut sums)?;
    Ok(block::<8>(&sums, contour.len()))
}

/// The 16×16 block of responses (as [`response_8x8`], `dx, dy ∈ 0..16`).
pub fn response_16x16(
    cns: &CnsImage<'_>,
    contour: &[ContourPoint],
    origin: (i32, i32),
) -> Result<[[f32; 16]; 16], ResponseError> {
    response_16x16_with(Kernel::best(), cns, contour, origin)
}

/// [`response_16x16`] with an explicit kernel.
pub fn response_16x16_with(
    kernel: Kernel,
    cns: &CnsImage<'_>,
    contour: &[ContourPoint],
    origin: (i32, i32),
) -> Result<[[f32; 16]; 16], ResponseError> {
    let mut sums = [0u32; 256];
    add_sums::<16>(kernel, cns, contour, origin, &mut sums)?;
    Ok(block::<16>(&sums, contour.len()))
}

/// The response of `contour` at the single shift `offset` (scalar; for the block search use
/// [`response_8x8`]).
pub fn response_at(
    cns: &CnsImage<'_>,
    contour: &[ContourPoint],
    offset: (i32, i32),
) -> Result<f32, ResponseError> {
    if contour.len() > MAX_CONTOUR_POINTS {
        return Err(ResponseError::ContourTooLong { len: contour.len() });
    }
    let mut sum = 0u32;
    for p in contour {
        let x = p.x as i64 + offset.0 as i64;
        let y = p.y as i64 + offset.1 as i64;
        if x >= 0 && y >= 0 {
            if let Some([bx, by]) = cns.get(x as usize, y as usize) {
                let (nx, ny) = PreparedPoint::new(0, p.nx, p.ny).nx_ny();
                sum += response_term(bx, by, nx, ny);
            }
        }
    }
    Ok(mean(sum, contour.len()))
}

/// The stereo response of one pose: the left and right contours on their CNS images, each
/// shifted by its view's `origin + (dx, dy)`; point-weighted (see the module docs).
///
/// ```
/// use grab_core::vision::cns::CnsImage;
/// use grab_core::vision::contour::ContourPoint;
/// use grab_core::vision::response::{response_8x8, stereo_response_8x8, View};
/// let buf = [200u8; 2 * 16 * 16];
/// let cns = CnsImage::new_checked(&buf, 16, 16).unwrap();
/// let c = [ContourPoint::new(1, 1, 1.0, 0.0)];
/// let v = View { cns: &cns, contour: &c, origin: (0, 0) };
/// let s = stereo_response_8x8(v, v).unwrap();
/// assert_eq!(s, response_8x8(&cns, &c, (0, 0)).unwrap());
/// ```
pub fn stereo_response_8x8(
    left: View<'_>,
    right: View<'_>,
) -> Result<[[f32; 8]; 8], ResponseError> {
    stereo_response_8x8_with(Kernel::best(), left, right)
}

/// [`stereo_response_8x8`] with an explicit kernel.
pub fn stereo_response_8x8_with(
    kernel: Kernel,
    left: View<'_>,
    right: View<'_>,
) -> Result<[[f32; 8]; 8], ResponseError> {
    let mut sums = [0u32; 64];
    add_sums::<8>(kernel, left.cns, left.contour, left.origin, &mut sums)?;
    add_sums::<8>(kernel, right.cns, right.contour, right.origin, &mut sums)?;
    Ok(block::<8>(&sums, left.contour.len() + right.contour.len()))
}

/// The 16×16 stereo response (as [`stereo_response_8x8`]).
pub fn stereo_response_16x16(
    left: View<'_>,
    right: View<'_>,
) -> Result<[[f32; 16]; 16], ResponseError> {
    stereo_response_16x16_with(Kernel::best(), left, right)
}

/// [`stereo_response_16x16`] with an explicit kernel.
pub fn stereo_response_16x16_with(
    kernel: Kernel,
    left: View<'_>,
    right: View<'_>,
) -> Result<[[f32; 16]; 16], ResponseError> {
    let mut sums = [0u32; 256];
    add_sums::<16>(kernel, left.cns, left.contour, left.origin, &mut sums)?;
    add_sums::<16>(kernel, right.cns, right.contour, right.origin, &mut sums)?;
    Ok(block::<16>(&sums, left.contour.len() + right.contour.len()))
}

/// A contour prepared once for many block evaluations on CNS images of one width (the global
/// search evaluates each contour at dozens of block origins): normals clamped and packed,
/// positions turned into byte offsets relative to the contour's bounding box. Where the whole
/// box plus the block lies inside the image — almost always — an evaluation is a single kernel
/// call; otherwise it falls back to the point-by-point path (same values).
///
/// ```
/// use grab_core::vision::cns::CnsImage;
/// use grab_core::vision::contour::ContourPoint;
/// use grab_core::vision::response::{response_8x8, response_8x8_prepared, PreparedContour};
/// let buf: [u8; 2 * 32 * 32] = core::array::from_fn(|i| (i * 7 % 256) as u8);
/// let cns = CnsImage::new_checked(&buf, 32, 32).unwrap();
/// let c: [ContourPoint; 5] = core::array::from_fn(|i| ContourPoint::new(3 + i as i16, 9, 0.6, 0.8));
/// let p = PreparedContour::<16>::new(&c, 32).unwrap();
/// for origin in [(0, 0), (10, 4), (-5, 30)] {
///     assert_eq!(response_8x8_prepared(&cns, &p, origin), response_8x8(&cns, &c, origin));
/// }
/// ```
#[derive(Clone, Debug)]
pub struct PreparedContour<const N: usize> {
    points: heapless::Vec<ContourPoint, N>,
    prepared: heapless::Vec<PreparedPoint, N>,
    /// [`CheckedPoints::scan`] of `prepared`, done once.
    scan: (usize, u32),
    width: usize,
    min: (i64, i64),
    max: (i64, i64),
}

impl<const N: usize> PreparedContour<N> {
    /// Prepare `contour` for CNS images `cns_width` pixels wide. Errors if it has more than
    /// `N` (or [`MAX_CONTOUR_POINTS`]) points.
    pub fn new(contour: &[ContourPoint], cns_width: usize) -> Result<Self, ResponseError> {
        let mut p = PreparedContour {
            points: heapless::Vec::new(),
            prepared: heapless::Vec::new(),
            scan: CheckedPoints::scan(&[]),
            width: cns_width,
            min: (0, 0),
            max: (0, 0),
        };
        p.prepare(contour, cns_width)?;
        Ok(p)
    }

    /// Prepare `contour` in place (as [`PreparedContour::new`], reusing this storage: a
    /// prepared contour of a few thousand points is tens of kilobytes, not worth moving).
    /// On error the contour is left empty.
    pub fn prepare(
        &mut self,
        contour: &[ContourPoint],
        cns_width: usize,
    ) -> Result<(), ResponseError> {
        self.points.clear();
        self.prepared.clear();
        self.width = cns_width;
        if contour.len() > N.min(MAX_CONTOUR_POINTS) {
            return Err(ResponseError::ContourTooLong { len: contour.len() });
        }
        let (mut min, mut max) = ((i64::MAX, i64::MAX), (i64::MIN, i64::MIN));
        for p in contour {
            let (x, y) = (p.x as i64, p.y as i64);
            min = (min.0.min(x), min.1.min(y));
            max = (max.0.max(x), max.1.max(y));
        }
        let stride = cns_width.wrapping_mul(2);
        // Capacity N ≥ len was checked above. Fill by slice, not by `push`: a push per point
        // stores the length each time and keeps the loop from running in registers.
        let _ = self.points.extend_from_slice(contour);
        let _ = self
            .prepared
            .resize(contour.len(), PreparedPoint::default());
        // The scan of `CheckedPoints::scan`, in the same pass: the largest term bound belongs
        // to the largest `|nx| + |ny|` (the bound grows with it).
        let (mut max_offset, mut max_s) = (0usize, 0u32);
        for (q, p) in self.prepared.iter_mut().zip(contour) {
            // Within the box: at most 65535 rows below its top and 2·65535 bytes right of its
            // left edge, so the offset fits as long as the image itself fits in memory; it is
            // only used once the whole box is known to lie inside the image.
            let off = ((p.y as i64 - min.1) as usize)
                .wrapping_mul(stride)
                .wrapping_add(2 * (p.x as i64 - min.0) as usize);
            *q = PreparedPoint::new(off, p.nx, p.ny);
            max_offset = max_offset.max(off);
            let (nx, ny) = (p.nx.clamp(-64, 64), p.ny.clamp(-64, 64));
            max_s = max_s.max(nx.unsigned_abs() as u32 + ny.unsigned_abs() as u32);
        }
        let max_bound = if contour.is_empty() {
            1
        } else {
            (max_s * max_s + 1) >> 1
        };
        self.scan = (max_offset, max_bound.max(1));
        debug_assert_eq!(self.scan, CheckedPoints::scan(&self.prepared));
        self.min = min;
        self.max = max;
        Ok(())
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The contour as given.
    pub fn points(&self) -> &[ContourPoint] {
        &self.points
    }

    /// Add the terms for the `B × B` shifts from `origin`.
    fn add_sums<const B: usize>(
        &self,
        kernel: Kernel,
        cns: &CnsImage<'_>,
        origin: (i32, i32),
        sums: &mut [u32],
    ) -> Result<(), ResponseError> {
        if cns.width() != self.width {
            return Err(ResponseError::WidthMismatch {
                prepared: self.width,
                image: cns.width(),
            });
        }
        if self.is_empty() {
            return Ok(());
        }
        let (w, h, bb) = (cns.width() as i64, cns.height() as i64, B as i64);
        let (x0, y0) = (self.min.0 + origin.0 as i64, self.min.1 + origin.1 as i64);
        let (x1, y1) = (self.max.0 + origin.0 as i64, self.max.1 + origin.1 as i64);
        if x0 < 0 || y0 < 0 || x1 + bb > w || y1 + bb > h {
            return add_sums::<B>(kernel, cns, &self.points, origin, sums);
        }
        let base = y0 as usize * cns.stride() + 2 * x0 as usize;
        let (data, stride) = (cns.data(), cns.stride());
        // `prepare` rescans whenever `prepared` changes, so its scan still holds.
        let pts = CheckedPoints::from_scan(&self.prepared, self.scan);
        if B == 8 {
            let s: &mut [u32; 64] = (&mut sums[..64]).try_into().expect("B = 8 has 64 sums");
            accumulate_8x8_checked(kernel, data, stride, &pts, base, s);
        } else {
            let s: &mut [u32; 256] = (&mut sums[..256]).try_into().expect("B = 16 has 256 sums");
            accumulate_16x16_checked(kernel, data, stride, &pts, base, s);
        }
        Ok(())
    }
}

impl<const N: usize> PreparedContour<N> {
    /// The raw sums of the per-point terms for the 8×8 shifts from `origin`, `sums[dy·8 + dx]`
    /// (a point adds up to about [`TERM_ONE`]): what [`response_8x8_prepared`] divides by
    /// `TERM_ONE · len`, for callers that only rank shifts (no division per shift).
    pub fn sums_8x8(
        &self,
        cns: &CnsImage<'_>,
        origin: (i32, i32),
    ) -> Result<[u32; 64], ResponseError> {
        let mut sums = [0u32; 64];
        self.add_sums_8x8(cns, origin, &mut sums)?;
        Ok(sums)
    }

    /// [`PreparedContour::sums_8x8`], added to `sums`.
    pub fn add_sums_8x8(
        &self,
        cns: &CnsImage<'_>,
        origin: (i32, i32),
        sums: &mut [u32; 64],
    ) -> Result<(), ResponseError> {
        self.add_sums::<8>(Kernel::best(), cns, origin, sums)
    }
}

impl<const N: usize> PreparedContour<N> {
    /// The raw sums of the contour ([`PreparedContour::sums_8x8`]) and of the same contour with
    /// every normal turned by 90° (`(nx, ny) → (−ny, nx)`), for the 8×8 shifts from `origin`:
    /// the two halves of the orientation contrast `Σ(n·cns)² − Σ(n⊥·cns)²`, found in one pass.
    ///
    /// ```
    /// use grab_core::vision::cns::CnsImage;
    /// use grab_core::vision::contour::ContourPoint;
    /// use grab_core::vision::response::PreparedContour;
    /// let buf: [u8; 2 * 32 * 32] = core::array::from_fn(|i| (i * 7 % 256) as u8);
    /// let cns = CnsImage::new_checked(&buf, 32, 32).unwrap();
    /// let c: [ContourPoint; 5] = core::array::from_fn(|i| ContourPoint::new(3 + i as i16, 9, 0.6, 0.8));
    /// let turned = c.map(|p| ContourPoint { nx: p.ny.saturating_neg(), ny: p.nx, ..p });
    /// let (p, t) = (PreparedContour::<8>::new(&c, 32).unwrap(), PreparedContour::<8>::new(&turned, 32).unwrap());
    /// for origin in [(0, 0), (10, 4), (-5, 30)] {
    ///     let (a, b) = p.contrast_sums_8x8(&cns, origin).unwrap();
    ///     assert_eq!((a, b), (p.sums_8x8(&cns, origin).unwrap(), t.sums_8x8(&cns, origin).unwrap()));
    /// }
    /// ```
    pub fn contrast_sums_8x8(
        &self,
        cns: &CnsImage<'_>,
        origin: (i32, i32),
    ) -> Result<([u32; 64], [u32; 64]), ResponseError> {
        self.contrast_sums_8x8_with(Kernel::best(), cns, origin)
    }

    /// [`PreparedContour::contrast_sums_8x8`] with an explicit kernel.
    pub fn contrast_sums_8x8_with(
        &self,
        kernel: Kernel,
        cns: &CnsImage<'_>,
        origin: (i32, i32),
    ) -> Result<([u32; 64], [u32; 64]), ResponseError> {
        let (mut sums, mut turned) = ([0u32; 64], [0u32; 64]);
        self.add_contrast_sums_8x8_with(kernel, cns, origin, &mut sums, &mut turned)?;
        Ok((sums, turned))
    }

    /// [`PreparedContour::contrast_sums_8x8_with`], added to `sums` and `turned` (no arrays
    /// returned by value: the patch scan calls this for every block).
    pub fn add_contrast_sums_8x8_with(
        &self,
        kernel: Kernel,
        cns: &CnsImage<'_>,
        origin: (i32, i32),
        sums: &mut [u32; 64],
        turned: &mut [u32; 64],
    ) -> Result<(), ResponseError> {
        if cns.width() != self.width {
            return Err(ResponseError::WidthMismatch {
                prepared: self.width,
                image: cns.width(),
            });
        }
        if self.is_empty() {
            return Ok(());
        }
        let (w, h) = (cns.width() as i64, cns.height() as i64);
        let (x0, y0) = (self.min.0 + origin.0 as i64, self.min.1 + origin.1 as i64);
        let (x1, y1) = (self.max.0 + origin.0 as i64, self.max.1 + origin.1 as i64);
        if x0 < 0 || y0 < 0 || x1 + 8 > w || y1 + 8 > h {
            let contour = (&self.points[..], &self.prepared[..]);
            add_pair_sums_8x8(kernel, cns, contour, self.min, origin, sums, turned);
            return Ok(());
        }
        let base = y0 as usize * cns.stride() + 2 * x0 as usize;
        // `prepare` rescans whenever `prepared` changes, so its scan still holds.
        let pts = CheckedPoints::from_scan(&self.prepared, self.scan);
        accumulate_8x8_pair_checked(kernel, cns.data(), cns.stride(), &pts, base, sums, turned);
        Ok(())
    }

    /// The responses of the contour and of the contour with turned normals (as
    /// [`PreparedContour::contrast_sums_8x8`], each a mean over the contour's points as
    /// [`response_8x8_prepared`] makes it).
    pub fn contrast_response_8x8(
        &self,
        cns: &CnsImage<'_>,
        origin: (i32, i32),
    ) -> Result<(Block8, Block8), ResponseError> {
        let (a, b) = self.contrast_sums_8x8(cns, origin)?;
        Ok((block::<8>(&a, self.len()), block::<8>(&b, self.len())))
    }
}

/// [`response_8x8`] of a [`PreparedContour`] (same values), with the fastest kernel.
pub fn response_8x8_prepared<const N: usize>(
    cns: &CnsImage<'_>,
    contour: &PreparedContour<N>,
    origin: (i32, i32),
) -> Result<[[f32; 8]; 8], ResponseError> {
    response_8x8_prepared_with(Kernel::best(), cns, contour, origin)
}

/// [`response_8x8_prepared`] with an explicit kernel.
pub fn response_8x8_prepared_with<const N: usize>(
    kernel: Kernel,
    cns: &CnsImage<'_>,
    contour: &PreparedContour<N>,
    origin: (i32, i32),
) -> Result<[[f32; 8]; 8], ResponseError> {
    let mut sums = [0u32; 64];
    contour.add_sums::<8>(kernel, cns, origin, &mut sums)?;
    Ok(block::<8>(&sums, contour.len()))
}

/// [`response_16x16`] of a [`PreparedContour`] (same values), with the fastest kernel.
pub fn response_16x16_prepared<const N: usize>(
    cns: &CnsImage<'_>,
    contour: &PreparedContour<N>,
    origin: (i32, i32),
) -> Result<[[f32; 16]; 16], ResponseError> {
    response_16x16_prepared_with(Kernel::best(), cns, contour, origin)
}

/// [`response_16x16_prepared`] with an explicit kernel.
pub fn response_16x16_prepared_with<const N: usize>(
    kernel: Kernel,
    cns: &CnsImage<'_>,
    contour: &PreparedContour<N>,
    origin: (i32, i32),
) -> Result<[[f32; 16]; 16], ResponseError> {
    let mut sums = [0u32; 256];
    contour.add_sums::<16>(kernel, cns, origin, &mut sums)?;
    Ok(block::<16>(&sums, contour.len()))
}

// Keep the documented relation between the normal scale and the kernels' clamp honest.
const _: () = assert!(NORMAL_SCALE == 64);

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const W: usize = 40;
    const H: usize = 30;

    fn cns_from(buf: &[u8]) -> CnsImage<'_> {
        CnsImage::new_checked(buf, W, H).unwrap()
    }

    /// Equation (4) in f64 from the dequantised values, mean over all points (0 outside).
    fn reference(cns: &CnsImage<'_>, contour: &[ContourPoint], s: (i64, i64)) -> f64 {
        let mut sum = 0.0;
        for p in contour {
            let (x, y) = (p.x as i64 + s.0, p.y as i64 + s.1);
            if x < 0 || y < 0 {
                continue;
            }
            if let Some([bx, by]) = cns.get(x as usize, y as usize) {
                let n = [p.nx as f64 / 64.0, p.ny as f64 / 64.0];
                let c = [(bx as f64 - 128.0) / 128.0, (by as f64 - 128.0) / 128.0];
                let d = n[0] * c[0] + n[1] * c[1];
                sum += d * d;
            }
        }
        if contour.is_empty() {
            0.0
        } else {
            sum / contour.len() as f64
        }
    }

    fn all_kernels_agree(cns: &CnsImage<'_>, contour: &[ContourPoint], origin: (i32, i32)) {
        let want8 = response_8x8_with(Kernel::Scalar, cns, contour, origin).unwrap();
        let want16 = response_16x16_with(Kernel::Scalar, cns, contour, origin).unwrap();
        let prepared = PreparedContour::<128>::new(contour, cns.width()).unwrap();
        for k in Kernel::available() {
            assert_eq!(
                response_8x8_with(k, cns, contour, origin).unwrap(),
                want8,
                "{k:?}"
            );
            assert_eq!(
                response_16x16_with(k, cns, contour, origin).unwrap(),
                want16,
                "{k:?}"
            );
            let p8 = response_8x8_prepared_with(k, cns, &prepared, origin).unwrap();
            let p16 = response_16x16_prepared_with(k, cns, &prepared, origin).unwrap();
            assert_eq!((p8, p16), (want8, want16), "{k:?} prepared");
        }
        // The 8×8 block is the top-left of the 16×16 one, and both match the single shifts.
        for dy in 0..16 {
            for dx in 0..16 {
                let (Some(sx), Some(sy)) = (
                    origin.0.checked_add(dx as i32),
                    origin.1.checked_add(dy as i32),
                ) else {
                    continue;
                };
                assert_eq!(response_at(cns, contour, (sx, sy)).unwrap(), want16[dy][dx]);
                if dx < 8 && dy < 8 {
                    assert_eq!(want8[dy][dx], want16[dy][dx]);
                }
            }
        }
    }

    #[test]
    fn strong_diagonal_edges_on_short_contours_do_not_saturate() {
        // Bytes (255, 255) or (0, 0) — |cns| ≈ √2, beyond what CNS produces — with diagonal
        // normals (45, 45) and the extreme clamped (64, 64) / (−64, −64): |dot| reaches 16384.
        for fill in [0u8, 255] {
            let buf = [fill; 2 * W * H];
            let cns = cns_from(&buf);
            for (nx, ny) in [
                (45i8, 45i8),
                (64, 64),
                (-64, -64),
                (127, 127),
                (-128, -128),
                (64, -64),
            ] {
                for len in 1..=9 {
                    let contour: [ContourPoint; 9] = core::array::from_fn(|i| ContourPoint {
                        x: 3 + i as i16,
                        y: 4,
                        nx,
                        ny,
                    });
                    let c = &contour[..len];
                    all_kernels_agree(&cns, c, (2, 2));
                    let r = response_8x8(&cns, c, (2, 2)).unwrap();
                    let (cx, cy) = (nx.clamp(-64, 64) as f64, ny.clamp(-64, 64) as f64);
                    let v = if fill == 0 { -128.0 } else { 127.0 };
                    let dot = cx * v + cy * v;
                    let want = (((dot * dot) as i64 + 16384) >> 15) as f64 / 2048.0;
                    for row in r {
                        for x in row {
                            assert_eq!(
                                x as f64,
                                want.min(1.0),
                                "fill {fill} n ({nx},{ny}) len {len}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_matching_edge_gives_its_cns_norm_squared() {
        // CNS x byte 233 (≈ 0.82, the full-contrast step) along column 10.
        let mut buf = [128u8; 2 * W * H];
        for y in 0..H {
            buf[2 * (y * W + 10)] = 233;
        }
        let cns = cns_from(&buf);
        let contour: [ContourPoint; 12] =
            core::array::from_fn(|i| ContourPoint::new(5, 3 + i as i16, -1.0, 0.0));
        let r = response_8x8(&cns, &contour, (0, 0)).unwrap();
        let c = 105.0f32 / 128.0;
        for (dy, row) in r.iter().enumerate() {
            for (dx, &v) in row.iter().enumerate() {
                if dx == 5 {
                    assert!((v - c * c).abs() < 2e-3, "({dx},{dy}) {v}");
                } else {
                    assert_eq!(v, 0.0);
                }
            }
        }
        // A normal at 60° to the gradient sees cos² 60° = 1/4 of it.
        let tilted: [ContourPoint; 12] =
            core::array::from_fn(|i| ContourPoint::new(5, 3 + i as i16, 0.5, 0.75f32.sqrt()));
        let r = response_8x8(&cns, &tilted, (0, 0)).unwrap();
        assert!((r[0][5] - c * c / 4.0).abs() < 3e-3, "{}", r[0][5]);
    }

    #[test]
    fn raw_sums_are_the_responses_before_the_division() {
        let buf: [u8; 2 * 40 * 30] = core::array::from_fn(|i| (i * 37 % 251) as u8);
        let cns = cns_from(&buf[..]);
        let c: [ContourPoint; 9] = core::array::from_fn(|i| {
            ContourPoint::new(2 + 4 * i as i16, 1 + 3 * i as i16, 0.6, -0.8)
        });
        let p = PreparedContour::<16>::new(&c, 40).unwrap();
        // Inside, across the border and wholly outside.
        for origin in [(3, 2), (-5, -3), (30, 20), (-60, 0)] {
            let sums = p.sums_8x8(&cns, origin).unwrap();
            let r = response_8x8_prepared(&cns, &p, origin).unwrap();
            for i in 0..64 {
                assert_eq!(mean(sums[i], c.len()), r[i / 8][i % 8], "{origin:?} {i}");
            }
        }
    }

    #[test]
    fn points_outside_count_as_zero() {
        let buf = [255u8; 2 * W * H];
        let cns = cns_from(&buf);
        let contour = [
            ContourPoint::new(0, 0, 1.0, 0.0),
            ContourPoint::new(W as i16 - 1, 0, 1.0, 0.0),
        ];
        let r = response_8x8(&cns, &contour, (-4, 0)).unwrap();
        let one = response_term(255, 255, 64, 0) as f32 / 2048.0;
        // Shift dx moves the first point to x = dx − 4 (inside from dx = 4 on) and the second to
        // x = W − 5 + dx (inside up to dx = 4).
        assert_eq!(r[0][0], one / 2.0);
        assert_eq!(r[0][4], one);
        assert_eq!(r[0][7], one / 2.0);
        let r = response_8x8(&cns, &contour, (-100, 0)).unwrap();
        assert!(r.iter().flatten().all(|&v| v == 0.0));
        let r = response_8x8(&cns, &contour, (i32::MAX, i32::MIN)).unwrap();
        assert!(r.iter().flatten().all(|&v| v == 0.0));
        all_kernels_agree(&cns, &contour, (-4, 0));
        all_kernels_agree(&cns, &contour, (i32::MIN, i32::MAX));
    }

    #[test]
    fn empty_and_too_long_contours() {
        let buf = [200u8; 2 * W * H];
        let cns = cns_from(&buf);
        assert!(response_8x8(&cns, &[], (0, 0))
            .unwrap()
            .iter()
            .flatten()
            .all(|&v| v == 0.0));
        assert_eq!(response_at(&cns, &[], (0, 0)), Ok(0.0));
        static LONG: [ContourPoint; MAX_CONTOUR_POINTS + 1] = [ContourPoint {
            x: 0,
            y: 0,
            nx: 0,
            ny: 0,
        }; MAX_CONTOUR_POINTS + 1];
        let err = Err(ResponseError::ContourTooLong {
            len: MAX_CONTOUR_POINTS + 1,
        });
        assert_eq!(
            response_8x8(&cns, &LONG, (0, 0)),
            err.map(|_: ()| [[0.0; 8]; 8])
        );
        assert!(response_16x16(&cns, &LONG, (0, 0)).is_err());
        assert!(response_at(&cns, &LONG, (0, 0)).is_err());
        let v = View {
            cns: &cns,
            contour: &LONG,
            origin: (0, 0),
        };
        assert!(stereo_response_8x8(v, v).is_err());
        // The longest accepted contour at the largest term stays exact (no 32-bit overflow).
        let full = [0u8; 2 * W * H];
        let cns = cns_from(&full);
        let max = &LONG[..MAX_CONTOUR_POINTS];
        let r = response_8x8(&cns, max, (0, 0)).unwrap();
        assert!(r.iter().flatten().all(|&v| v == 0.0)); // zero normals
    }

    #[test]
    fn prepared_contours_reject_bad_sizes_and_widths() {
        let buf = [200u8; 2 * W * H];
        let cns = cns_from(&buf);
        let c = [ContourPoint::new(1, 1, 1.0, 0.0); 5];
        assert_eq!(
            PreparedContour::<4>::new(&c, W).map(|_| ()),
            Err(ResponseError::ContourTooLong { len: 5 })
        );
        let p = PreparedContour::<8>::new(&c, W + 1).unwrap();
        assert_eq!(
            response_8x8_prepared(&cns, &p, (0, 0)),
            Err(ResponseError::WidthMismatch {
                prepared: W + 1,
                image: W
            })
        );
        let empty = PreparedContour::<8>::new(&[], W).unwrap();
        assert!(empty.is_empty());
        assert_eq!(
            response_16x16_prepared(&cns, &empty, (0, 0)),
            Ok([[0.0; 16]; 16])
        );
    }

    #[test]
    fn stereo_is_point_weighted() {
        let a = [255u8; 2 * W * H];
        let b = [128u8; 2 * W * H];
        let (ca, cb) = (cns_from(&a), cns_from(&b));
        let c3: [ContourPoint; 3] =
            core::array::from_fn(|i| ContourPoint::new(5 + i as i16, 5, 1.0, 0.0));
        let c1 = [ContourPoint::new(5, 5, 1.0, 0.0)];
        let l = View {
            cns: &ca,
            contour: &c3,
            origin: (0, 0),
        };
        let r = View {
            cns: &cb,
            contour: &c1,
            origin: (1, 1),
        };
        let one = response_term(255, 255, 64, 0) as f32 / 2048.0;
        for k in Kernel::available() {
            let s = stereo_response_8x8_with(k, l, r).unwrap();
            let s16 = stereo_response_16x16_with(k, l, r).unwrap();
            assert_eq!(s[3][3], 3.0 * one / 4.0);
            assert_eq!(s16[3][3], s[3][3]);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The one-pass contrast sums are the sums of the contour and of the turned contour,
        /// bit for bit, with every kernel, inside the image and across its border.
        #[test]
        fn contrast_sums_are_the_sums_of_both_normals_with_every_kernel(
            seed in any::<u64>(),
            pts in proptest::collection::vec((-10i16..45, -10i16..35, any::<i8>(), any::<i8>()), 0..70),
            ox in -20i32..30, oy in -20i32..25,
        ) {
            let mut buf = [0u8; 2 * W * H];
            let mut z = seed;
            for b in buf.iter_mut() {
                z = z.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                *b = (z >> 56) as u8;
            }
            let cns = cns_from(&buf);
            let contour: heapless::Vec<ContourPoint, 70> =
                pts.iter().map(|&(x, y, nx, ny)| ContourPoint { x, y, nx, ny }).collect();
            let turned: heapless::Vec<ContourPoint, 70> = contour
                .iter()
                .map(|p| ContourPoint { nx: p.ny.saturating_neg(), ny: p.nx, ..*p })
                .collect();
            let (mut want_a, mut want_b) = ([0u32; 64], [0u32; 64]);
            add_sums::<8>(Kernel::Scalar, &cns, &contour, (ox, oy), &mut want_a).unwrap();
            add_sums::<8>(Kernel::Scalar, &cns, &turned, (ox, oy), &mut want_b).unwrap();
            let prepared = PreparedContour::<70>::new(&contour, W).unwrap();
            for k in Kernel::available() {
                let got = prepared.contrast_sums_8x8_with(k, &cns, (ox, oy)).unwrap();
                prop_assert_eq!(got, (want_a, want_b), "{:?}", k);
            }
            let (ra, rb) = prepared.contrast_response_8x8(&cns, (ox, oy)).unwrap();
            prop_assert_eq!(ra, block::<8>(&want_a, contour.len()));
            prop_assert_eq!(rb, block::<8>(&want_b, contour.len()));
        }

        #[test]
        fn responses_are_in_unit_range_equal_across_kernels_and_near_f64(
            seed in any::<u64>(),
            pts in proptest::collection::vec((-20i16..60, -20i16..50, any::<i8>(), any::<i8>()), 0..80),
            ox in -20i32..40, oy in -20i32..30, real_normals in any::<bool>(),
        ) {
            let mut buf = [0u8; 2 * W * H];
            let mut z = seed;
            for b in buf.iter_mut() {
                z = z.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                *b = (z >> 56) as u8;
            }
            let cns = cns_from(&buf);
            let contour: heapless::Vec<ContourPoint, 80> = pts.iter().map(|&(x, y, nx, ny)| {
                if real_normals {
                    let a = nx as f32 * 0.05 + ny as f32;
                    ContourPoint::new(x, y, libm::cosf(a), libm::sinf(a))
                } else {
                    ContourPoint { x, y, nx, ny }
                }
            }).collect();
            all_kernels_agree(&cns, &contour, (ox, oy));
            let r = response_16x16(&cns, &contour, (ox, oy)).unwrap();
            for dy in 0..16 {
                for dx in 0..16 {
                    let v = r[dy][dx];
                    prop_assert!((0.0..=1.0).contains(&v));
                    if real_normals {
                        let want = reference(&cns, &contour, (ox as i64 + dx as i64, oy as i64 + dy as i64));
                        // Rounded terms: error ≤ ½/2048 per point, plus f32 rounding.
                        prop_assert!((v as f64 - want.min(1.0)).abs() < 3e-4, "{} vs {}", v, want);
                    }
                }
            }
        }
    }
}
