//! The SIMD kernels behind [`cns`](super::cns) and [`response`](super::response), and how one is
//! chosen.
//!
//! Every kernel computes *exactly* the same integers and floats as the [`scalar`] reference (the
//! tests check this bit for bit), so the choice only changes speed:
//!
//! | kernel | ISA | who runs it |
//! |---|---|---|
//! | [`Kernel::Scalar`] | none | NAO V3 (Geode), other architectures, the `scalar` feature |
//! | [`Kernel::Sse2`] | SSE2 | the x86_64 baseline |
//! | [`Kernel::Ssse3`] | SSSE3 (`pmaddubsw`, `pmulhrsw`) | NAO V4/V5 Atom, NAO V6 |
//! | [`Kernel::Avx2`] | AVX2 | development machines |
//!
//! [`Kernel::best`] picks the fastest kernel the CPU has: at compile time from
//! `cfg(target_feature)` (which works in `no_std`), and with the crate's `std` feature also at run
//! time (`is_x86_feature_detected!`; the `static-dispatch` feature turns that off again, so a
//! build for one robot CPU runs exactly the kernels `-C target-cpu` enabled). The `scalar` feature makes [`Kernel::best`] return the
//! reference. Every kernel can also be called explicitly through the `*_with` functions, which is
//! how the tests and `grab bench` compare them; a kernel the CPU lacks is never run (the `*_with`
//! functions fall back to the reference for it, see [`Kernel::or_scalar`]).
//!
//! The SIMD modules are the only place in the crate with `unsafe` code.

#[cfg(feature = "std")]
extern crate std;

pub mod scalar;

// The SIMD modules are private: their entry points check that the CPU has the instructions
// (falling back to the reference) so nothing outside can reach an instruction the CPU lacks.
#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
mod avx2;
#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
mod sse2;
#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
mod ssse3;

/// Number of contour points a 16-bit accumulator lane can always take before it is widened to
/// 32 bits: one point adds at most `(16384² + 2¹⁴) >> 15 = 8192`, and `7·8192 = 57344 ≤ 65535`.
/// The kernels group by each point's own bound ([`term_bound`], see [`U16Groups`]), which for
/// unit normals allows 15 or more.
pub const POINTS_PER_U16_GROUP: usize = 7;

/// The largest response term a point can add, whatever the CNS bytes: `|dot| ≤ 128·s` with
/// `s = |nx| + |ny|`, so the term `(dot² + 2¹⁴) >> 15` is at most `(s² + 1) >> 1` (8192 for the
/// clamp's corner `(±64, ±64)`, 2048–4141 for unit normals).
///
/// ```
/// use grab_core::vision::kernels::{response_term, term_bound, PreparedPoint};
/// let p = PreparedPoint::new(0, 64, -64);
/// assert_eq!(term_bound(&p), 8192);
/// assert!(response_term(0, 255, 64, -64) <= term_bound(&p));
/// ```
#[inline]
pub fn term_bound(p: &PreparedPoint) -> u32 {
    let (nx, ny) = p.nx_ny();
    let s = nx.unsigned_abs() + ny.unsigned_abs();
    (s * s + 1) >> 1
}

/// Prepared points with the two facts the block kernels need about them, found in one pass:
/// the largest offset (for the bounds check) and how many consecutive points a 16-bit
/// accumulator lane can take before it is widened ([`CheckedPoints::group`]: `65535` over the
/// largest [`term_bound`], at least [`POINTS_PER_U16_GROUP`]; 15 or more for unit normals).
///
/// ```
/// use grab_core::vision::kernels::{CheckedPoints, PreparedPoint};
/// let pts = [PreparedPoint::new(40, 64, 0), PreparedPoint::new(8, 45, 45)];
/// let c = CheckedPoints::new(&pts);
/// // |nx| + |ny| = 90 bounds a term by 4050: 16 points per group.
/// assert_eq!((c.max_offset(), c.group()), (40, 16));
/// ```
#[derive(Clone, Copy, Debug)]
pub struct CheckedPoints<'a> {
    pts: &'a [PreparedPoint],
    max_offset: usize,
    group: usize,
}

impl<'a> CheckedPoints<'a> {
    /// Scan `pts` once.
    pub fn new(pts: &'a [PreparedPoint]) -> Self {
        let (max_offset, max_bound) = Self::scan(pts);
        CheckedPoints {
            pts,
            max_offset,
            group: group_for(max_bound),
        }
    }

    /// The largest offset and the largest [`term_bound`] of `pts` (0 and 1 when empty).
    #[inline]
    pub(crate) fn scan(pts: &[PreparedPoint]) -> (usize, u32) {
        pts.iter()
            .fold((0, 1), |(o, b), p| (o.max(p.offset), b.max(term_bound(p))))
    }

    /// `pts` with the result of [`CheckedPoints::scan`] of the very same points, kept by an
    /// owner that never changes them (a prepared contour scans once, not per evaluation).
    pub(crate) fn from_scan(
        pts: &'a [PreparedPoint],
        (max_offset, max_bound): (usize, u32),
    ) -> Self {
        debug_assert_eq!(Self::scan(pts), (max_offset, max_bound));
        CheckedPoints {
            pts,
            max_offset,
            group: group_for(max_bound),
        }
    }

    /// The points.
    pub fn points(&self) -> &'a [PreparedPoint] {
        self.pts
    }

    /// The largest offset.
    pub fn max_offset(&self) -> usize {
        self.max_offset
    }

    /// Points per 16-bit accumulation group: their terms add up to at most 65535.
    pub fn group(&self) -> usize {
        self.group
    }
}

/// Points per group when no term exceeds `max_bound` (≤ 8192, so at least 7).
fn group_for(max_bound: u32) -> usize {
    (u16::MAX as u32 / max_bound.clamp(1, 8192)) as usize
}

/// Column strip width of the row-pass CNS driver ([`per_row_passes`]): 3 rows × 256 columns ×
/// 8 bytes of intermediates (6 KiB) of stack, which stays in L1 (the Atom's is 24 KiB). The
/// AVX2 kernel has its own, wider strips.
pub const STRIP: usize = 256;

/// Interior pixels `[x0, x1) × [y0, y1)` of a CNS computation, as `(x0, x1, y0, y1)`.
pub(crate) type Interior = (usize, usize, usize, usize);

/// The CNS bytes of the non-empty interior region `[x0, x1) × [y0, y1)` (`1 ≤ x0 < x1 ≤ w − 1`,
/// `1 ≤ y0 < y1 ≤ h − 1`) of `img` into `out` (`2·w·h` bytes, rows `2·w` apart); `reg` = 256·σ².
/// Panics on a region or buffer that breaks this (a caller bug).
pub(crate) fn cns_interior(
    kernel: Kernel,
    img: &crate::image::GrayImage<'_>,
    reg: f32,
    region: Interior,
    out: &mut [u8],
) {
    let (x0, x1, y0, y1) = region;
    let (w, h) = (img.width(), img.height());
    assert!(
        1 <= x0 && x0 < x1 && x1 < w && 1 <= y0 && y0 < y1 && y1 < h,
        "cns_interior region"
    );
    assert!(out.len() >= 2 * w * h, "cns_interior output");
    match kernel.or_scalar() {
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Kernel::Avx2 => avx2::cns_interior(img, reg, region, out),
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Kernel::Ssse3 => ssse3::cns_interior(img, reg, region, out),
        k => per_row_passes(k, img, reg, region, out),
    }
}

/// The CNS driver of the row-pass kernels (scalar, SSE2; SSSE3 for the float quantisation):
/// strip by strip, each input row's
/// horizontal pass once into a 3-row ring, then the vertical pass of the row above it.
/// Same contract as [`cns_interior`] (checked there).
pub(crate) fn per_row_passes(
    kernel: Kernel,
    img: &crate::image::GrayImage<'_>,
    reg: f32,
    (x0, x1, y0, y1): Interior,
    out: &mut [u8],
) {
    let w = img.width();
    let mut ring = [HRow::ZERO, HRow::ZERO, HRow::ZERO];
    let mut sx = x0;
    while sx < x1 {
        let n = (x1 - sx).min(STRIP);
        for r in y0 - 1..=y1 {
            hpass(kernel, img.row(r), sx, n, &mut ring[r % 3]);
            if r > y0 {
                let y = r - 1;
                let rows = [&ring[(r + 1) % 3], &ring[y % 3], &ring[r % 3]];
                let start = 2 * (y * w + sx);
                vpass(kernel, rows, n, reg, &mut out[start..start + 2 * n]);
            }
        }
        sx += n;
    }
}

/// One implementation of the CNS and response kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// The plain reference (any CPU).
    Scalar,
    /// SSE2, 8 pixels (CNS) or 8 shifts (response) per instruction.
    Sse2,
    /// SSSE3: `pmaddubsw` evaluates `n·cns` of 8 shifts in one instruction.
    Ssse3,
    /// AVX2: 16 pixels / shifts per instruction.
    Avx2,
}

impl Kernel {
    /// All kernels, slowest first.
    pub const ALL: [Kernel; 4] = [Kernel::Scalar, Kernel::Sse2, Kernel::Ssse3, Kernel::Avx2];

    /// Lower-case name (`scalar`, `sse2`, `ssse3`, `avx2`), as used in benchmark names.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Scalar => "scalar",
            Kernel::Sse2 => "sse2",
            Kernel::Ssse3 => "ssse3",
            Kernel::Avx2 => "avx2",
        }
    }

    /// The kernel of that [`name`](Kernel::name), if any.
    pub fn from_name(name: &str) -> Option<Kernel> {
        Kernel::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether this CPU can run the kernel (compile-time features, plus run-time detection with
    /// the `std` feature).
    ///
    /// ```
    /// use grab_core::vision::kernels::Kernel;
    /// assert!(Kernel::Scalar.is_available());
    /// assert!(Kernel::available().contains(&Kernel::best()));
    /// ```
    pub fn is_available(self) -> bool {
        match self {
            Kernel::Scalar => true,
            Kernel::Sse2 => has_sse2(),
            Kernel::Ssse3 => has_ssse3(),
            Kernel::Avx2 => has_avx2(),
        }
    }

    /// The kernels this CPU can run, slowest first (always starts with [`Kernel::Scalar`]).
    pub fn available() -> heapless::Vec<Kernel, 4> {
        let mut v = heapless::Vec::new();
        for k in Kernel::ALL {
            if k.is_available() {
                // Capacity 4 holds all of `ALL`.
                let _ = v.push(k);
            }
        }
        v
    }

    /// The fastest available kernel; [`Kernel::Scalar`] with the `scalar` feature.
    pub fn best() -> Kernel {
        if cfg!(feature = "scalar") {
            return Kernel::Scalar;
        }
        let mut best = Kernel::Scalar;
        for k in Kernel::ALL {
            if k.is_available() {
                best = k;
            }
        }
        best
    }

    /// `self` if the CPU can run it, else the scalar reference (which computes the same values).
    pub fn or_scalar(self) -> Kernel {
        if self.is_available() {
            self
        } else {
            Kernel::Scalar
        }
    }
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
fn has_sse2() -> bool {
    #[cfg(all(feature = "std", not(feature = "static-dispatch")))]
    {
        cfg!(target_feature = "sse2") || std::is_x86_feature_detected!("sse2")
    }
    #[cfg(any(not(feature = "std"), feature = "static-dispatch"))]
    {
        cfg!(target_feature = "sse2")
    }
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
fn has_ssse3() -> bool {
    #[cfg(all(feature = "std", not(feature = "static-dispatch")))]
    {
        cfg!(target_feature = "ssse3") || std::is_x86_feature_detected!("ssse3")
    }
    #[cfg(any(not(feature = "std"), feature = "static-dispatch"))]
    {
        cfg!(target_feature = "ssse3")
    }
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
fn has_avx2() -> bool {
    #[cfg(all(feature = "std", not(feature = "static-dispatch")))]
    {
        cfg!(target_feature = "avx2") || std::is_x86_feature_detected!("avx2")
    }
    #[cfg(any(not(feature = "std"), feature = "static-dispatch"))]
    {
        cfg!(target_feature = "avx2")
    }
}

#[cfg(not(any(target_arch = "x86", target_arch = "x86_64")))]
fn has_sse2() -> bool {
    false
}

#[cfg(not(any(target_arch = "x86", target_arch = "x86_64")))]
fn has_ssse3() -> bool {
    false
}

#[cfg(not(any(target_arch = "x86", target_arch = "x86_64")))]
fn has_avx2() -> bool {
    false
}

/// One row of horizontal-pass results of the CNS filter, for the columns of one strip: the
/// scalar and SSE2 row passes store column `x0 + i` at index `i` (natural order, so an
/// overlapping last chunk rewrites the same values).
#[repr(C, align(32))]
pub struct HRow {
    /// `X[x−1] + 2·X[x] + X[x+1]` (≤ 1020).
    pub h121: [i16; STRIP],
    /// `X[x+1] − X[x−1]` (±255).
    pub hdiff: [i16; STRIP],
    /// `X[x−1]² + 2·X[x]² + X[x+1]²` (≤ 260100: 32 bits).
    pub hsq: [i32; STRIP],
}

impl HRow {
    /// A zeroed row.
    pub const ZERO: HRow = HRow {
        h121: [0; STRIP],
        hdiff: [0; STRIP],
        hsq: [0; STRIP],
    };
}

/// A contour point ready for a block kernel: its byte offset in the CNS image (position of the
/// block's shift (0, 0)), its clamped normal packed as the two bytes `(nx, ny)` and the offset
/// correction `128·(nx + ny)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PreparedPoint {
    /// Byte offset of the point's shift-(0, 0) pixel in the CNS data.
    pub offset: usize,
    /// The bytes `nx, ny, nx, ny` (each in −64..=64), little-endian: a 32-bit broadcast from
    /// memory (a pure load on x86) gives the `pmaddubsw` operand.
    pub normal: u32,
    /// `128·(nx + ny)` in both 16-bit halves: what `pmaddubsw` adds because the CNS bytes carry
    /// +128.
    pub correction: u32,
}

impl PreparedPoint {
    /// Prepare a point at `offset` with normal `(nx, ny)`: clamps both to ±64, so
    /// `pmaddubsw` never saturates (`2·255·64 = 32640`) and `|n·cns| ≤ 16384`.
    #[inline]
    pub fn new(offset: usize, nx: i8, ny: i8) -> Self {
        let nx = nx.clamp(-64, 64);
        let ny = ny.clamp(-64, 64);
        // Both bytes twice, and `128·(nx + ny)` twice, by one multiply each.
        let pair = (nx as u8 as u32) | ((ny as u8 as u32) << 8);
        let corr = (128 * (nx as i32 + ny as i32)) as u16 as u32;
        PreparedPoint {
            offset,
            normal: pair * 0x0001_0001,
            correction: corr * 0x0001_0001,
        }
    }

    /// The clamped normal.
    #[inline]
    pub fn nx_ny(&self) -> (i32, i32) {
        (
            self.normal as u8 as i8 as i32,
            (self.normal >> 8) as u8 as i8 as i32,
        )
    }

    /// The same point with its (clamped) normal turned by 90°: `(nx, ny) → (−ny, nx)`.
    ///
    /// ```
    /// use grab_core::vision::kernels::PreparedPoint;
    /// let p = PreparedPoint::new(7, 100, -20).turned();
    /// assert_eq!((p.offset, p.nx_ny()), (7, (20, 64)));
    /// ```
    #[inline]
    pub fn turned(&self) -> PreparedPoint {
        let (nx, ny) = self.nx_ny();
        PreparedPoint::new(self.offset, (-ny) as i8, nx as i8)
    }
}

/// The per-point, per-shift term of the response, as every kernel computes it: `dot = n·(cns −
/// 128)` (exact, `|dot| ≤ 16384`), then `(dot² + 2¹⁴) >> 15` (`pmulhrsw`), so 1.0 ≙ 2048.
#[inline]
pub fn response_term(bx: u8, by: u8, nx: i32, ny: i32) -> u32 {
    let dot = nx * (bx as i32 - 128) + ny * (by as i32 - 128);
    ((dot * dot + (1 << 14)) >> 15) as u32
}

/// Horizontal pass of one strip row: columns `x0 .. x0 + n` of `src` into `out[0 .. n]`.
/// Needs `1 ≤ x0`, `x0 + n < src.len()`, `n ≤ STRIP`. (The AVX2 kernel fuses both passes in
/// [`cns_interior`]; asked for a single row pass it uses SSE2, which gives the same values.)
pub fn hpass(kernel: Kernel, src: &[u8], x0: usize, n: usize, out: &mut HRow) {
    assert!(x0 >= 1 && x0 + n < src.len() && n <= STRIP, "hpass bounds");
    match kernel.or_scalar() {
        Kernel::Scalar => scalar::hpass(src, x0, n, out),
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Kernel::Sse2 | Kernel::Ssse3 | Kernel::Avx2 => sse2::hpass(src, x0, n, out),
        #[cfg(not(any(target_arch = "x86", target_arch = "x86_64")))]
        _ => scalar::hpass(src, x0, n, out),
    }
}

/// Vertical pass and normalisation of one strip row from the horizontal results of the rows
/// above, at and below it: `n` CNS pixels (2·n bytes) into `out`. `reg` = 256·σ². (AVX2: as
/// [`hpass`].)
pub fn vpass(kernel: Kernel, rows: [&HRow; 3], n: usize, reg: f32, out: &mut [u8]) {
    assert!(n <= STRIP && out.len() >= 2 * n, "vpass bounds");
    match kernel.or_scalar() {
        Kernel::Scalar => scalar::vpass(rows, n, reg, out),
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Kernel::Sse2 => sse2::vpass(rows, n, reg, out),
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Kernel::Ssse3 | Kernel::Avx2 => ssse3::vpass(rows, n, reg, out),
        #[cfg(not(any(target_arch = "x86", target_arch = "x86_64")))]
        _ => scalar::vpass(rows, n, reg, out),
    }
}

/// Whether every point's `b × b` block (at `base + offset`, rows `stride` bytes apart, `2·b`
/// bytes each) lies inside `data`: the largest offset decides. The SIMD kernels rely on it.
fn blocks_in_bounds(
    data: &[u8],
    stride: usize,
    pts: &CheckedPoints<'_>,
    base: usize,
    b: usize,
) -> bool {
    if pts.pts.is_empty() {
        return true;
    }
    stride
        .checked_mul(b - 1)
        .and_then(|s| s.checked_add(2 * b))
        .and_then(|span| base.checked_add(pts.max_offset)?.checked_add(span))
        .is_some_and(|end| end <= data.len())
}

/// Add the response terms of `pts` for the 8×8 shifts to `sums[dy·8 + dx]`; point `p`'s
/// shift (0, 0) is at byte `base + p.offset` of `data`. Every point's block must lie inside
/// `data` (checked; panics otherwise — a caller bug). Scans the points first; see
/// [`accumulate_8x8_checked`] to do that once for many calls.
pub fn accumulate_8x8(
    kernel: Kernel,
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    base: usize,
    sums: &mut [u32; 64],
) {
    accumulate_8x8_checked(kernel, data, stride, &CheckedPoints::new(pts), base, sums);
}

/// [`accumulate_8x8`] of points scanned beforehand.
pub fn accumulate_8x8_checked(
    kernel: Kernel,
    data: &[u8],
    stride: usize,
    pts: &CheckedPoints<'_>,
    base: usize,
    sums: &mut [u32; 64],
) {
    assert!(
        blocks_in_bounds(data, stride, pts, base, 8),
        "accumulate_8x8 bounds"
    );
    // (The group size only steers the SIMD kernels.)
    #[cfg_attr(
        not(any(target_arch = "x86", target_arch = "x86_64")),
        allow(unused_variables)
    )]
    let (g, p) = (pts.group, pts.pts);
    match kernel.or_scalar() {
        Kernel::Scalar => scalar::accumulate::<8>(data, stride, p, base, sums),
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Kernel::Sse2 => sse2::accumulate_8x8(data, stride, p, g, base, sums),
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Kernel::Ssse3 => ssse3::accumulate_8x8(data, stride, p, g, base, sums),
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Kernel::Avx2 => avx2::accumulate_8x8(data, stride, p, g, base, sums),
        #[cfg(not(any(target_arch = "x86", target_arch = "x86_64")))]
        _ => scalar::accumulate::<8>(data, stride, p, base, sums),
    }
}

/// [`accumulate_8x8_checked`] of `pts` into `sums` and, in the same pass, of the same points
/// with their normals turned by 90° ([`PreparedPoint::turned`]) into `turned`: the two halves of
/// the orientation contrast, sharing every CNS load (AVX2; the other kernels make two passes).
/// Same bounds contract (checked; panics otherwise — a caller bug).
pub fn accumulate_8x8_pair_checked(
    kernel: Kernel,
    data: &[u8],
    stride: usize,
    pts: &CheckedPoints<'_>,
    base: usize,
    sums: &mut [u32; 64],
    turned: &mut [u32; 64],
) {
    assert!(
        blocks_in_bounds(data, stride, pts, base, 8),
        "accumulate_8x8_pair bounds"
    );
    #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
    if kernel.or_scalar() == Kernel::Avx2 {
        return avx2::accumulate_8x8_pair(data, stride, pts.pts, pts.group, base, sums, turned);
    }
    // Two passes: the points, then the turned points a chunk at a time (a turned normal has
    // the same term bound, so the same group size).
    accumulate_8x8_checked(kernel, data, stride, pts, base, sums);
    let mut chunk = [PreparedPoint::default(); 64];
    for part in pts.pts.chunks(chunk.len()) {
        for (q, p) in chunk.iter_mut().zip(part) {
            *q = p.turned();
        }
        let c = CheckedPoints {
            pts: &chunk[..part.len()],
            max_offset: pts.max_offset,
            group: pts.group,
        };
        accumulate_8x8_checked(kernel, data, stride, &c, base, turned);
    }
}

/// Add the response terms of `pts` for the 16×16 shifts to `sums[dy·16 + dx]`; point `p`'s
/// shift (0, 0) is at byte `base + p.offset` of `data`. Every point's block must lie inside
/// `data` (checked; panics otherwise — a caller bug). Scans the points first; see
/// [`accumulate_16x16_checked`].
pub fn accumulate_16x16(
    kernel: Kernel,
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    base: usize,
    sums: &mut [u32; 256],
) {
    accumulate_16x16_checked(kernel, data, stride, &CheckedPoints::new(pts), base, sums);
}

/// [`accumulate_16x16`] of points scanned beforehand.
pub fn accumulate_16x16_checked(
    kernel: Kernel,
    data: &[u8],
    stride: usize,
    pts: &CheckedPoints<'_>,
    base: usize,
    sums: &mut [u32; 256],
) {
    assert!(
        blocks_in_bounds(data, stride, pts, base, 16),
        "accumulate_16x16 bounds"
    );
    // (The group size only steers the SIMD kernels.)
    #[cfg_attr(
        not(any(target_arch = "x86", target_arch = "x86_64")),
        allow(unused_variables)
    )]
    let (g, p) = (pts.group, pts.pts);
    match kernel.or_scalar() {
        Kernel::Scalar => scalar::accumulate::<16>(data, stride, p, base, sums),
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Kernel::Sse2 => sse2::accumulate_16x16(data, stride, p, g, base, sums),
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Kernel::Ssse3 => ssse3::accumulate_16x16(data, stride, p, g, base, sums),
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Kernel::Avx2 => avx2::accumulate_16x16(data, stride, p, g, base, sums),
        #[cfg(not(any(target_arch = "x86", target_arch = "x86_64")))]
        _ => scalar::accumulate::<16>(data, stride, p, base, sums),
    }
}

/// The first index of the largest `a[i] + b[i]` (or `a[i] − b[i]` with `subtract`) over a
/// block's 64 sums — the best shift of an 8×8 block, ties to the first as a plain loop makes
/// them. `points` bounds the sums: `a[i] + b[i] ≤ 8192·points` (a point adds at most 8192 to
/// each, see [`term_bound`]).
///
/// Branchless: the value and `63 − i` share one key (`v·64 + 63 − i`), so the largest key is
/// the largest value at its smallest index, found by a max reduction (a compare-and-branch per
/// shift mispredicts often on the patch scan's noisy sums). Below 4096 points the keys fit 32
/// bits: eight lanes, with AVX2 one register.
///
/// ```
/// use grab_core::vision::kernels::first_max_index;
/// let mut a = [3u32; 64];
/// a[9] = 7;
/// a[20] = 7;
/// let mut b = [0u32; 64];
/// b[9] = 1;
/// assert_eq!(first_max_index(&a, &b, false, 1), 9);
/// assert_eq!(first_max_index(&a, &b, true, 1), 20);
/// ```
pub fn first_max_index(a: &[u32; 64], b: &[u32; 64], subtract: bool, points: usize) -> usize {
    let key = if points < 4096 {
        first_max_key32(Kernel::best(), a, b, subtract) as i64
    } else {
        // |v| < 2³³: `v·64 + 63` fits an i64.
        let sign = if subtract { -1 } else { 1 };
        (0..64)
            .map(|i| (a[i] as i64 + sign * b[i] as i64) * 64 + (63 - i as i64))
            .max()
            .unwrap_or(i64::MIN)
    };
    (63 - key.rem_euclid(64)) as usize
}

/// The largest 32-bit key `v·64 + 63 − i` of [`first_max_index`] (sums below `4096·8192`).
fn first_max_key32(kernel: Kernel, a: &[u32; 64], b: &[u32; 64], subtract: bool) -> i32 {
    #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
    if kernel.or_scalar() == Kernel::Avx2 {
        return avx2::first_max_key(a, b, subtract);
    }
    let _ = kernel;
    // |v| ≤ 4095·8192 < 2²⁵: `v·64 + 63` fits an i32. Eight running maxima vectorise.
    let s = if subtract { -1 } else { 1 };
    let mut m = [i32::MIN; 8];
    for row in 0..8 {
        for (j, m) in m.iter_mut().enumerate() {
            let i = 8 * row + j;
            let v = a[i] as i32 + s * b[i] as i32;
            *m = (*m).max(v * 64 + (63 - i as i32));
        }
    }
    m.into_iter().max().unwrap_or(i32::MIN)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_the_best_kernel_is_available() {
        for k in Kernel::ALL {
            assert_eq!(Kernel::from_name(k.name()), Some(k));
            assert!(k.or_scalar().is_available());
        }
        assert_eq!(Kernel::from_name("neon"), None);
        let avail = Kernel::available();
        assert_eq!(avail[0], Kernel::Scalar);
        assert!(avail.contains(&Kernel::best()));
        if cfg!(feature = "scalar") {
            assert_eq!(Kernel::best(), Kernel::Scalar);
        } else {
            assert_eq!(Kernel::best(), *avail.last().unwrap());
        }
    }

    /// The compile-time features are honoured, so a CI run with `-C target-feature=+ssse3`
    /// really exercises that kernel.
    #[test]
    fn compile_time_features_make_kernels_available() {
        let x86 = cfg!(any(target_arch = "x86", target_arch = "x86_64"));
        if x86 && cfg!(target_feature = "sse2") {
            assert!(Kernel::Sse2.is_available());
        }
        if x86 && cfg!(target_feature = "ssse3") {
            assert!(Kernel::Ssse3.is_available());
        }
        if x86 && cfg!(target_feature = "avx2") {
            assert!(Kernel::Avx2.is_available());
        }
        if !x86 {
            assert_eq!(Kernel::available().len(), 1);
        }
    }

    #[cfg(all(feature = "std", any(target_arch = "x86", target_arch = "x86_64")))]
    #[test]
    fn run_time_detection_matches_the_cpu() {
        assert_eq!(
            Kernel::Sse2.is_available(),
            std::is_x86_feature_detected!("sse2")
        );
        assert_eq!(
            Kernel::Ssse3.is_available(),
            std::is_x86_feature_detected!("ssse3")
        );
        assert_eq!(
            Kernel::Avx2.is_available(),
            std::is_x86_feature_detected!("avx2")
        );
    }

    #[test]
    fn groups_never_overflow_16_bits_and_hold_at_least_seven_points() {
        let mut z = 0x9E37_79B9_7F4A_7C15u64;
        let mut pts = [PreparedPoint::default(); 300];
        for (i, p) in pts.iter_mut().enumerate() {
            z ^= z << 13;
            z ^= z >> 7;
            z ^= z << 17;
            let (nx, ny) = if i < 150 {
                (z as i8, (z >> 8) as i8) // anything, clamped
            } else {
                let a = (z % 6283) as f32 / 1000.0; // unit normals
                ((64.0 * libm::cosf(a)) as i8, (64.0 * libm::sinf(a)) as i8)
            };
            *p = PreparedPoint::new(i, nx, ny);
        }
        for pts in [&pts[..], &pts[150..], &pts[..1]] {
            let c = CheckedPoints::new(pts);
            assert!(c.group() >= POINTS_PER_U16_GROUP);
            assert_eq!(c.max_offset(), pts.iter().map(|p| p.offset).max().unwrap());
            for g in pts.chunks(c.group()) {
                // The worst CNS bytes for every point of a group still fit a 16-bit lane.
                let worst: u32 = g
                    .iter()
                    .map(|p| {
                        let (nx, ny) = p.nx_ny();
                        let bx = if nx >= 0 { 0 } else { 255 };
                        let by = if ny >= 0 { 0 } else { 255 };
                        let t = response_term(bx, by, nx, ny);
                        assert!(t <= term_bound(p));
                        t
                    })
                    .sum();
                assert!(worst <= 65535, "{worst}");
            }
        }
        // Unit normals pack more than the worst-case seven.
        assert!(CheckedPoints::new(&pts[150..]).group() >= 15);
        assert_eq!(CheckedPoints::new(&[]).group(), 65535);
    }

    /// The plain first-maximum loop [`first_max_index`] replaces.
    fn first_max_reference(a: &[u32; 64], b: &[u32; 64], subtract: bool) -> usize {
        let sign = if subtract { -1 } else { 1 };
        let (mut bi, mut bv) = (0usize, i64::MIN);
        for i in 0..64 {
            let v = a[i] as i64 + sign * b[i] as i64;
            if v > bv {
                (bi, bv) = (i, v);
            }
        }
        bi
    }

    #[test]
    fn first_max_index_takes_the_first_of_equal_maxima_and_extremes() {
        for points in [1, 4095, 4096] {
            let (mut a, b) = ([7u32; 64], [0u32; 64]);
            assert_eq!(first_max_index(&a, &b, false, points), 0);
            a[40] = 9;
            a[50] = 9;
            assert_eq!(first_max_index(&a, &b, false, points), 40);
            // The largest sums that many points can make (`a[i] + b[i] ≤ 8192·points`).
            let top = (points * 8192) as u32;
            let (a, mut b) = ([top; 64], [0u32; 64]);
            assert_eq!(first_max_index(&a, &b, true, points), 0);
            b[63] = top;
            assert_eq!(first_max_index(&[0; 64], &b, false, points), 63);
            assert_eq!(first_max_index(&[0; 64], &b, true, points), 0);
            let (mut a, mut b) = ([top / 2; 64], [0u32; 64]);
            b[63] = top / 2;
            a[0] = top / 2 - 1;
            assert_eq!(first_max_index(&a, &b, false, points), 63);
            assert_eq!(first_max_index(&a, &b, true, points), 1);
        }
        let (a, b) = ([u32::MAX; 64], [u32::MAX; 64]);
        assert_eq!(first_max_index(&a, &b, false, 1 << 20), 0);
        assert_eq!(first_max_index(&a, &b, true, 1 << 20), 0);
    }

    proptest::proptest! {
        /// Every kernel's keys pick the first maximum, as the plain loop does.
        #[test]
        fn first_max_index_equals_the_first_maximum_with_every_kernel(
            a in proptest::collection::vec(proptest::prelude::any::<u32>(), 64),
            b in proptest::collection::vec(proptest::prelude::any::<u32>(), 64),
            small: bool,
            subtract: bool,
        ) {
            // Sums of a few points (below 2000: ties are likely; the 32-bit keys) or any sums
            // at all (standing for a million points: the 64-bit keys).
            let (mut x, mut y) = ([0u32; 64], [0u32; 64]);
            for i in 0..64 {
                (x[i], y[i]) = if small { (a[i] % 2000, b[i] % 2000) } else { (a[i], b[i]) };
            }
            let want = first_max_reference(&x, &y, subtract);
            if small {
                for k in Kernel::available() {
                    let key = first_max_key32(k, &x, &y, subtract) as i64;
                    proptest::prop_assert_eq!((63 - key.rem_euclid(64)) as usize, want, "{:?}", k);
                }
            }
            let points = if small { 1 } else { 1 << 20 };
            proptest::prop_assert_eq!(first_max_index(&x, &y, subtract, points), want);
        }
    }

    #[test]
    fn prepared_points_clamp_normals_and_pack_them() {
        let p = PreparedPoint::new(10, -128, 127);
        assert_eq!(p.nx_ny(), (-64, 64));
        assert_eq!(p.correction, 0);
        assert_eq!(p.normal.to_le_bytes(), [192, 64, 192, 64]);
        let p = PreparedPoint::new(0, 45, -20);
        assert_eq!(p.nx_ny(), (45, -20));
        assert_eq!(p.normal.to_le_bytes(), [45, 236, 45, 236]);
        assert_eq!(p.correction, 3200 * 0x0001_0001);
        // The extremes of the term.
        assert_eq!(response_term(0, 0, 64, 64), 8192);
        assert_eq!(response_term(128, 128, 64, 64), 0);
        assert_eq!(
            response_term(255, 128, 64, 0),
            ((8128 * 8128 + 16384) >> 15) as u32
        );
    }
}
