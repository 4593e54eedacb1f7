//! AVX2 kernels (development machines): CNS 16 pixels per step, two output rows per pass;
//! response 16 shifts per instruction (8×8: two rows per register; 16×16: one row).
//!
//! **CNS.** Per strip of columns (a VGA row) and per pair of output rows, three loops over
//! 16-pixel chunks (all scratch, ≈ 22 KiB, stays in L1); with the fixed-point quantisation the
//! second and third are one loop:
//!
//! 1. *Integer filter.* The two new input rows are widened to 16 bits (`Z`); three unaligned
//!    loads at columns `x−1, x, x+1` give every horizontal sum without a shuffle. `X²` sums use
//!    `pmaddwd` of the *same* loads: a 32-bit lane of the load at `x−1` is the pair
//!    `(X[x−1], X[x])`, so `madd(A,A) + madd(B,B)` is `X[x−1]² + 2X[x]² + X[x+1]²` for the even
//!    pixels of a chunk and `madd(B,B) + madd(C,C)` for the odd ones: the 32-bit part of the
//!    filter lives in an even/odd lane order. Of the rows above, the lower one (`b`) and its sum
//!    with the upper one (`a + b`) are kept, so with the new rows `c`, `e` both vertical
//!    `(1 2 1)` sums take one add each: `(b + c) + (a + b)` and `(b + c) + (c + e)`. Out come
//!    `D = 16·(M∗X²) − (M∗X)²` (even/odd, 32 bits) and the Sobel sums (16 bits, pixel order).
//! 2. *Normaliser.* `k` = [`scalar::scaled_rsqrt`]`(D + 256σ²)` in 8 lanes, written over `D`.
//!    For σ ≥ 0.75 ([`scalar::fixed_point`]) it is rounded by `cvtps2dq` to the 16-bit factor
//!    `K = round(2¹¹·k)` ([`scalar::fixed_k`]; `2¹¹` folded exactly into the Newton constants),
//!    and the even and odd pixels' `K` are merged into one register of 16-bit words in pixel
//!    order (the even/odd split lies inside 32-bit lanes, so a shift and an or do it).
//! 3. *Quantisation.* Fixed point ([`scalar::quantize_fixed`]): `pmulhrsw(2⁴·S, K)` =
//!    `(2⁴·S·K + 2¹⁴) >> 15` per Sobel sum, one saturating 16 → 8 pack (clamps to −128..=127),
//!    a byte shuffle to pixel order, flipping the top bit adds 128: 9 instructions per chunk
//!    (+2 conversions in the normaliser) where the float quantisation takes 21. Float (σ < 0.75):
//!    the Sobel sums are taken from the high half of each 32-bit lane, i.e. as `2¹⁶·S` (a shift
//!    for the even pixels, a blend for the odd ones), with `2⁻¹⁶` folded into `k`'s constants —
//!    exact, so each product is the reference's float `S·k`; `cvtps2dq` rounds it ties to even
//!    like [`scalar::round_ties_even`]; two saturating 32 → 16 packs and one 16 → 8 pack clamp,
//!    a byte shuffle restores pixel order and flipping the top bit adds 128. This loop also
//!    widens an input row of the next pair, filling the store port it leaves idle.
//!
//! Fused into one loop (as this kernel first was), each chunk's dependency chain of about 50
//! cycles — loads, filter, reciprocal square root, quantisation — kept the out-of-order window
//! full; split, the loops overlap many independent chunks (13 % faster, the same bytes). The
//! fixed-point quantisation is short enough to share the normaliser's loop (its `K` is neither
//! stored nor loaded again: 5 % fewer instructions, ≈ 4 % faster than three loops). No fused
//! multiply-add anywhere: it would skip the product's rounding that the reference does.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86")]
use core::arch::x86::*;
#[cfg(target_arch = "x86_64")]
use core::arch::x86_64::*;

use crate::image::GrayImage;

use super::scalar::{RSQRT_KC, RSQRT_KC_FIXED, RSQRT_KH, RSQRT_KH_FIXED, RSQRT_MAGIC};
use super::{has_avx2, scalar, Interior, Kernel, PreparedPoint};

/// Columns per strip of this kernel: a whole VGA row. The scratch (≈ 22 KiB) still fits the
/// L1 of CPUs with AVX2, and fewer, longer strips start fewer loops (3 % faster on VGA than the
/// row-pass kernels' [`super::STRIP`] of 256, which suits the Atom's smaller L1).
const COLS: usize = 640;
const _: () = assert!(COLS % 16 == 0, "chunk slots need a multiple of 16");

/// Horizontal results of one row of a strip, chunk slots of 16 columns: `(1 2 1)`,
/// `(−1 0 1)` (16 bits, pixel order) and `(1 2 1)` of squares (32 bits, even/odd order).
#[repr(C, align(32))]
struct HRow {
    h121: [i16; COLS],
    hdiff: [i16; COLS],
    hsq: [i32; COLS],
}

impl HRow {
    const ZERO: HRow = HRow {
        h121: [0; COLS],
        hdiff: [0; COLS],
        hsq: [0; COLS],
    };
}

/// One input row of a strip widened to 16 bits, `z[j] = X[sx − 1 + j]`.
#[repr(C, align(32))]
struct Widened {
    z: [i16; COLS + 16],
}

/// What the next pair of output rows needs of the input rows above it, per column slot: the
/// horizontal results of the lowest row (`last`) and their sum with the row above it (`pair`;
/// the upper row's `(1 2 1)`, for `Sy`, is `pair − last`). Each slot is read and then rewritten
/// by the same chunk of every pass, so one copy suffices.
struct Above {
    pair: HRow,
    last: HRow,
}

/// The CNS kernel's scratch (≈ 22 KiB, all in L1).
struct Scratch {
    above: Above,
    wide: [Widened; 2],
    pending: [[Pending; COLS / 16]; 2],
}

/// A chunk's integer results waiting for the float stages: `D = 16·(M∗X²) − (M∗X)²` of the even
/// and the odd pixels (32 bits; [`normaliser`] replaces them by `2⁻¹⁶·k`) and the Sobel sums
/// (16 bits, pixel order).
#[derive(Clone, Copy)]
#[repr(C, align(32))]
struct Pending {
    d_even: __m256i,
    d_odd: __m256i,
    sx: __m256i,
    sy: __m256i,
}

/// The CNS bytes of the interior region (see [`super::cns_interior`], which checked it).
pub(super) fn cns_interior(img: &GrayImage<'_>, reg: f32, region: Interior, out: &mut [u8]) {
    if !has_avx2() {
        return super::per_row_passes(Kernel::Scalar, img, reg, region, out);
    }
    let (x0, x1, y0, y1) = region;
    let mut scratch = Scratch {
        above: Above {
            pair: HRow::ZERO,
            last: HRow::ZERO,
        },
        wide: [Widened { z: [0; COLS + 16] }, Widened { z: [0; COLS + 16] }],
        // SAFETY: an all-zero `__m256i` is a valid value.
        pending: unsafe { core::mem::zeroed() },
    };
    let mut sx = x0;
    while sx < x1 {
        let n = (x1 - sx).min(COLS);
        if n < 16 {
            // Too narrow for one chunk (small tracking rectangles): SSSE3 gives the same bytes.
            super::per_row_passes(Kernel::Ssse3, img, reg, (sx, sx + n, y0, y1), out);
        } else {
            let strip = Strip { sx, n, y0, y1 };
            // SAFETY: AVX2 is available. `cns_interior` checked `1 ≤ x0 < x1 ≤ w − 1`,
            // `1 ≤ y0 < y1 ≤ h − 1` and `out.len() ≥ 2·w·h`, so the strip `[sx, sx + n) × [y0, y1)`
            // with `16 ≤ n ≤ COLS` is interior, as `strip_avx2` needs.
            unsafe {
                if scalar::fixed_point(reg) {
                    strip_avx2::<true>(img, reg, strip, out, &mut scratch)
                } else {
                    strip_avx2::<false>(img, reg, strip, out, &mut scratch)
                }
            };
        }
        sx += n;
    }
}

/// Columns `[sx, sx + n)` and rows `[y0, y1)` of the interior, `16 ≤ n ≤ COLS`.
#[derive(Clone, Copy)]
struct Strip {
    sx: usize,
    n: usize,
    y0: usize,
    y1: usize,
}

/// Chunk `c` of a strip of `n ≥ 16` columns starts at column `min(16c, n − 16)` (the last one
/// overlaps its neighbour instead of running past the strip) and owns slot `16c` of the rows of
/// [`Above`] (`16c + 16 ≤ COLS` because COLS is a multiple of 16).
#[inline(always)]
fn chunk_pos(c: usize, n: usize) -> usize {
    (16 * c).min(n - 16)
}

/// One strip (see the module notes). Contract: AVX2 available; `s` is interior with
/// `16 ≤ n ≤ COLS`; `out` holds `2·w·h` bytes; `FIXED` is [`scalar::fixed_point`]`(reg)`.
#[target_feature(enable = "avx2")]
unsafe fn strip_avx2<const FIXED: bool>(
    img: &GrayImage<'_>,
    reg: f32,
    s: Strip,
    out: &mut [u8],
    b: &mut Scratch,
) {
    let w = img.width();
    let chunks = s.n.div_ceil(16);
    let regv = _mm256_set1_ps(reg);
    let row = |y: usize| img.row(y).as_ptr().add(s.sx - 1);
    // SAFETY (whole body): rows `y0 − 1 ..= y1` exist (`y0 ≥ 1`, `y1 ≤ h − 1`) and every row
    // widened is one of them; `widen_block` reads `sx − 1 .. sx + n + 1` of a row, inside it
    // since `sx ≥ 1` and `sx + n ≤ w − 1`. Chunk loads of the widened rows read `z[i .. i + 18]`
    // with `i + 18 ≤ n + 2`, and slots `16c .. 16c + 16 ≤ COLS` of `above`. Output stores
    // write 32 bytes at `2·(y·w + sx + i)` with `i + 16 ≤ n`, inside row `y < h` of `out`.
    unsafe {
        widen(row(s.y0 - 1), s.n, &mut b.wide[0]);
        widen(row(s.y0), s.n, &mut b.wide[1]);
        for c in 0..chunks {
            let (i, slot) = (chunk_pos(c, s.n), 16 * c);
            let (ha, hb) = (hpass16(&b.wide[0], i), hpass16(&b.wide[1], i));
            store_above(&mut b.above, slot, &add_h(&ha, &hb), &hb);
        }
        // The first pair's new rows (or the single row of a one-row strip).
        widen(row(s.y0 + 1), s.n, &mut b.wide[0]);
        if s.y0 + 2 <= s.y1 {
            widen(row(s.y0 + 2), s.n, &mut b.wide[1]);
        }
        let mut y = s.y0;
        while y + 1 < s.y1 {
            // Input rows a, b above (in `above`) and the new rows c, e.
            let [w0, w1] = &b.wide;
            let [p_top, p_bottom] = &mut b.pending;
            for (c, (top, bottom)) in p_top.iter_mut().zip(p_bottom.iter_mut()).enumerate() {
                if c == chunks {
                    break;
                }
                let (i, slot) = (chunk_pos(c, s.n), 16 * c);
                // In this order (the top row first, the rows above stored as soon as they
                // are known) the values live at any time fit the 16 registers.
                let hc = hpass16(w0, i);
                let (ab, hb, a121) = load_above(&b.above, slot);
                let mid = add_h(&hb, &hc);
                *top = integer(vertical(&mid, &ab, a121, hc.h121));
                let he = hpass16(w1, i);
                let ce = add_h(&hc, &he);
                store_above(&mut b.above, slot, &ce, &he);
                *bottom = integer(vertical(&mid, &ce, hb.h121, he.h121));
            }
            for r in 0..2 {
                let pend = &mut b.pending[r][..chunks];
                // (The fixed point normalises in the quantisation loop.)
                if !FIXED {
                    for p in pend.iter_mut() {
                        normaliser::<FIXED>(p, regv);
                    }
                }
                // Row r of the next pair (or the last row of an odd count) goes to wide[r].
                let next = y + 3 + r;
                let (src, dst) = (row(next.min(s.y1)), &mut b.wide[r]);
                let o = out.as_mut_ptr().add(2 * ((y + r) * w + s.sx));
                for (c, p) in pend.iter().enumerate() {
                    let i = chunk_pos(c, s.n);
                    let bytes = if FIXED {
                        let mut q = *p;
                        normaliser::<FIXED>(&mut q, regv);
                        quantise::<FIXED>(&q)
                    } else {
                        quantise::<FIXED>(p)
                    };
                    _mm256_storeu_si256(o.add(2 * i) as *mut __m256i, bytes);
                    if next <= s.y1 {
                        widen_block(src, s.n, c, dst);
                    }
                }
                if next <= s.y1 {
                    for j in chunks..widen_blocks(s.n) {
                        widen_block(src, s.n, j, dst);
                    }
                }
            }
            y += 2;
        }
        if y < s.y1 {
            // The last output row of an odd count; wide[0] holds row y + 1.
            for c in 0..chunks {
                let (i, slot) = (chunk_pos(c, s.n), 16 * c);
                let hc = hpass16(&b.wide[0], i);
                let (ab, hb, a121) = load_above(&b.above, slot);
                let mut p = integer(vertical(&add_h(&hb, &hc), &ab, a121, hc.h121));
                normaliser::<FIXED>(&mut p, regv);
                let o = out.as_mut_ptr().add(2 * (y * w + s.sx + i));
                _mm256_storeu_si256(o as *mut __m256i, quantise::<FIXED>(&p));
            }
        }
    }
}

/// Number of 16-value blocks [`widen`] writes for a strip of `n` columns (`n + 2` values).
#[inline(always)]
fn widen_blocks(n: usize) -> usize {
    (n + 2).div_ceil(16)
}

/// Widen block `j` of a row: `src[q .. q + 16]` with `q = min(16j, n + 2 − 16)` (the last block
/// overlaps its neighbour) into `dst.z[q ..]`. Needs
/// `src` = the row's byte `sx − 1` with `n + 2` readable bytes, `16 ≤ n ≤ COLS`, AVX2.
#[inline(always)]
unsafe fn widen_block(src: *const u8, n: usize, j: usize, dst: &mut Widened) {
    let q = (16 * j).min(n + 2 - 16);
    // SAFETY: reads `src[q .. q + 16]` with `q + 16 ≤ n + 2`; writes `dst.z[q .. q + 16]`,
    // `q + 16 ≤ COLS + 2 ≤ COLS + 16`.
    unsafe {
        let v = _mm256_cvtepu8_epi16(_mm_loadu_si128(src.add(q) as *const __m128i));
        _mm256_storeu_si256(dst.z.as_mut_ptr().add(q) as *mut __m256i, v);
    }
}

/// Widen a whole row (see [`widen_block`]).
#[inline(always)]
unsafe fn widen(src: *const u8, n: usize, dst: &mut Widened) {
    for j in 0..widen_blocks(n) {
        // SAFETY: the caller's contract is `widen_block`'s.
        unsafe { widen_block(src, n, j, dst) };
    }
}

/// Horizontal results of 16 columns: `(1 2 1)` and `(−1 0 1)` in pixel order (16 bits), the
/// `(1 2 1)` of squares in even/odd order (32 bits).
#[derive(Clone, Copy)]
struct H {
    h121: __m256i,
    hdiff: __m256i,
    sq_even: __m256i,
    sq_odd: __m256i,
}

/// The horizontal pass of the chunk at widened column `i` (`i + 18 ≤ n + 2`).
#[inline(always)]
unsafe fn hpass16(src: &Widened, i: usize) -> H {
    // SAFETY: the caller guarantees `z[i .. i + 18]` are initialised and in bounds.
    unsafe {
        let ld = |p: *const i16| _mm256_loadu_si256(p as *const __m256i);
        let z = src.z.as_ptr().add(i);
        let (a, b, c) = (ld(z), ld(z.add(1)), ld(z.add(2)));
        let mb = _mm256_madd_epi16(b, b);
        H {
            h121: _mm256_add_epi16(_mm256_add_epi16(a, c), _mm256_add_epi16(b, b)),
            hdiff: _mm256_sub_epi16(c, a),
            sq_even: _mm256_add_epi32(_mm256_madd_epi16(a, a), mb),
            sq_odd: _mm256_add_epi32(mb, _mm256_madd_epi16(c, c)),
        }
    }
}

/// Store a chunk's horizontal results in `r` at `slot` (`slot + 16 ≤ COLS`).
#[inline(always)]
unsafe fn store_h(r: &mut HRow, slot: usize, h: &H) {
    // SAFETY: `slot + 16 ≤ COLS`, the length of every array of `r`.
    unsafe {
        _mm256_storeu_si256(r.h121.as_mut_ptr().add(slot) as *mut __m256i, h.h121);
        _mm256_storeu_si256(r.hdiff.as_mut_ptr().add(slot) as *mut __m256i, h.hdiff);
        _mm256_storeu_si256(r.hsq.as_mut_ptr().add(slot) as *mut __m256i, h.sq_even);
        _mm256_storeu_si256(r.hsq.as_mut_ptr().add(slot + 8) as *mut __m256i, h.sq_odd);
    }
}

/// Load what [`store_h`] stored.
#[inline(always)]
unsafe fn load_h(r: &HRow, slot: usize) -> H {
    // SAFETY: `slot + 16 ≤ COLS`, the length of every array of `r`.
    unsafe {
        H {
            h121: _mm256_loadu_si256(r.h121.as_ptr().add(slot) as *const __m256i),
            hdiff: _mm256_loadu_si256(r.hdiff.as_ptr().add(slot) as *const __m256i),
            sq_even: _mm256_loadu_si256(r.hsq.as_ptr().add(slot) as *const __m256i),
            sq_odd: _mm256_loadu_si256(r.hsq.as_ptr().add(slot + 8) as *const __m256i),
        }
    }
}

/// Store a chunk of [`Above`] at `slot` (`slot + 16 ≤ COLS`).
#[inline(always)]
unsafe fn store_above(r: &mut Above, slot: usize, pair: &H, last: &H) {
    // SAFETY: `slot + 16 ≤ COLS`, the length of every array of `r`.
    unsafe {
        store_h(&mut r.pair, slot, pair);
        store_h(&mut r.last, slot, last);
    }
}

/// Load what [`store_above`] stored, with the upper row's `(1 2 1)`: `(pair, last, up121)`.
#[inline(always)]
unsafe fn load_above(r: &Above, slot: usize) -> (H, H, __m256i) {
    // SAFETY: `slot + 16 ≤ COLS`, the length of every array of `r`.
    unsafe {
        let (pair, last) = (load_h(&r.pair, slot), load_h(&r.last, slot));
        let up121 = _mm256_sub_epi16(pair.h121, last.h121);
        (pair, last, up121)
    }
}

/// The vertical sums of one output row: `Sx`, `Sy`, `M∗X` (16 bits) and `M∗X²` (32 bits,
/// even/odd).
#[derive(Clone, Copy)]
struct V {
    sx: __m256i,
    sy: __m256i,
    mx: __m256i,
    mx2_even: __m256i,
    mx2_odd: __m256i,
}

/// The vertical sums of an output row from `mid` (its own input row plus the one below) and
/// `pair` (the row above plus its own): `(1 2 1)` is `mid + pair`; `Sy = down121 − up121`.
#[inline(always)]
unsafe fn vertical(mid: &H, pair: &H, up121: __m256i, down121: __m256i) -> V {
    // SAFETY: AVX2 is available (the caller's contract).
    unsafe {
        V {
            sx: _mm256_add_epi16(mid.hdiff, pair.hdiff),
            sy: _mm256_sub_epi16(down121, up121),
            mx: _mm256_add_epi16(mid.h121, pair.h121),
            mx2_even: _mm256_add_epi32(mid.sq_even, pair.sq_even),
            mx2_odd: _mm256_add_epi32(mid.sq_odd, pair.sq_odd),
        }
    }
}

/// The sum of two rows' horizontal results.
#[inline(always)]
unsafe fn add_h(b: &H, c: &H) -> H {
    // SAFETY: AVX2 is available (the caller's contract).
    unsafe {
        H {
            h121: _mm256_add_epi16(b.h121, c.h121),
            hdiff: _mm256_add_epi16(b.hdiff, c.hdiff),
            sq_even: _mm256_add_epi32(b.sq_even, c.sq_even),
            sq_odd: _mm256_add_epi32(b.sq_odd, c.sq_odd),
        }
    }
}

/// `2⁻¹⁶`: the kernel converts the Sobel sums from the high half of 32-bit lanes, i.e. as
/// `2¹⁶·S`, and folds the inverse into the normaliser's constants. Scaling by a power of two is
/// exact for these normal floats, so every product `(2¹⁶·S)·(2⁻¹⁶·k)` is the very float `S·k`
/// of the reference.
const UNSCALE: f32 = 1.0 / 65536.0;

/// [`scalar::rsqrt_step`] with the constants `kh`, `kc` in 8 lanes: the reference's IEEE
/// operations in its order.
#[inline(always)]
unsafe fn rsqrt_step8(d: __m256, kh: f32, kc: f32) -> __m256 {
    // SAFETY: AVX2 is available (the caller's contract).
    unsafe {
        let h = _mm256_mul_ps(_mm256_set1_ps(kh), d);
        let guess = _mm256_sub_epi32(
            _mm256_set1_epi32(RSQRT_MAGIC),
            _mm256_srli_epi32(_mm256_castps_si256(d), 1),
        );
        let y = _mm256_castsi256_ps(guess);
        _mm256_mul_ps(
            y,
            _mm256_sub_ps(_mm256_set1_ps(kc), _mm256_mul_ps(h, _mm256_mul_ps(y, y))),
        )
    }
}

/// The float stage, first half: replace `D` by the normaliser of `D + reg`. With `FIXED`,
/// [`scalar::fixed_k`] of all 16 pixels as 16-bit words in pixel order in `d_even` (the even
/// pixel's `K` in the low word of each 32-bit lane, the odd one's in the high word; `K ≤ 30915`
/// leaves the high word of the even one zero); else `2⁻¹⁶ ·` [`scalar::scaled_rsqrt`] (see
/// [`UNSCALE`]) in both.
#[inline(always)]
unsafe fn normaliser<const FIXED: bool>(p: &mut Pending, reg: __m256) {
    // SAFETY: AVX2 is available (the caller's contract).
    unsafe {
        // D < 2²⁴: exact in f32, as in `scalar::cns_pixel`.
        let dr = |d: __m256i| _mm256_add_ps(_mm256_cvtepi32_ps(d), reg);
        if FIXED {
            let k = |d| _mm256_cvtps_epi32(rsqrt_step8(dr(d), RSQRT_KH_FIXED, RSQRT_KC_FIXED));
            let (even, odd) = (k(p.d_even), k(p.d_odd));
            p.d_even = _mm256_or_si256(even, _mm256_slli_epi32(odd, 16));
        } else {
            let k = |d| {
                let kh = RSQRT_KH * UNSCALE;
                _mm256_castps_si256(rsqrt_step8(dr(d), kh, RSQRT_KC * UNSCALE))
            };
            p.d_even = k(p.d_even);
            p.d_odd = k(p.d_odd);
        }
    }
}

/// Keep the even / odd pixel of each 16-bit pair, zero the other word (a blend bit takes the
/// zero word).
#[inline(always)]
unsafe fn even_words(a: __m256i) -> __m256i {
    // SAFETY: AVX2 is available (the caller's contract).
    unsafe { _mm256_blend_epi16(a, _mm256_setzero_si256(), 0xAA) }
}

/// See [`even_words`].
#[inline(always)]
unsafe fn odd_words(a: __m256i) -> __m256i {
    // SAFETY: AVX2 is available (the caller's contract).
    unsafe { _mm256_blend_epi16(a, _mm256_setzero_si256(), 0x55) }
}

/// The end of the integer stage: `D` of the even and the odd pixels from the vertical sums.
#[inline(always)]
unsafe fn integer(v: V) -> Pending {
    // SAFETY: AVX2 is available (the caller's contract).
    unsafe {
        // (M∗X)² of the even / odd pixels.
        let mxsq_even = _mm256_madd_epi16(v.mx, even_words(v.mx));
        let mxsq_odd = _mm256_madd_epi16(v.mx, odd_words(v.mx));
        Pending {
            d_even: _mm256_sub_epi32(_mm256_slli_epi32(v.mx2_even, 4), mxsq_even),
            d_odd: _mm256_sub_epi32(_mm256_slli_epi32(v.mx2_odd, 4), mxsq_odd),
            sx: v.sx,
            sy: v.sy,
        }
    }
}

/// [`scalar::FIXED_S_SHIFT`] as a shift count.
const S_SHIFT: i32 = scalar::FIXED_S_SHIFT as i32;

/// The float stage, second half: the 32 CNS bytes (x, y per pixel, pixel order) of a chunk
/// whose `D` lanes [`normaliser`] replaced by the normaliser.
#[inline(always)]
unsafe fn quantise<const FIXED: bool>(p: &Pending) -> __m256i {
    // SAFETY: AVX2 is available (the caller's contract).
    unsafe {
        let (bytes, order) = if FIXED {
            // [`scalar::quantize_fixed`]: `(2ᵖ·S·K + 2¹⁴) >> 15` is `pmulhrsw` (|2ᵖ·S| ≤ 16320
            // and K ≤ 30915 fit 16 bits, the result too).
            let k = p.d_even;
            let x = _mm256_mulhrs_epi16(_mm256_slli_epi16(p.sx, S_SHIFT), k);
            let y = _mm256_mulhrs_epi16(_mm256_slli_epi16(p.sy, S_SHIFT), k);
            // Per 128-bit lane the pack gives x0..x7 y0..y7, saturated to −128..=127.
            let order = _mm_setr_epi8(0, 8, 1, 9, 2, 10, 3, 11, 4, 12, 5, 13, 6, 14, 7, 15);
            (_mm256_packs_epi16(x, y), order)
        } else {
            // `round(S·k)` of 8 pixels from `2¹⁶·S` (high halves of the lanes, low halves zero,
            // at most 11 significant bits: exact in f32) and `2⁻¹⁶·k`; `cvtps2dq` rounds ties
            // to even, as [`scalar::round_ties_even`].
            let round = |s: __m256i, k: __m256i| {
                _mm256_cvtps_epi32(_mm256_mul_ps(_mm256_cvtepi32_ps(s), _mm256_castsi256_ps(k)))
            };
            let (ke, ko) = (p.d_even, p.d_odd);
            let xe = round(_mm256_slli_epi32(p.sx, 16), ke);
            let ye = round(_mm256_slli_epi32(p.sy, 16), ke);
            let xo = round(odd_words(p.sx), ko);
            let yo = round(odd_words(p.sy), ko);
            // Per 128-bit lane (pixels 0..8, and 8..16 alike) the packs give the bytes
            // x0 x2 x4 x6 y0 y2 y4 y6 x1 x3 x5 x7 y1 y3 y5 y7, saturated to −128..=127.
            let bytes = _mm256_packs_epi16(_mm256_packs_epi32(xe, ye), _mm256_packs_epi32(xo, yo));
            let order = _mm_setr_epi8(0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15);
            (bytes, order)
        };
        // The byte shuffle puts them in pixel order and flipping the top bit adds 128, so each
        // byte is `q + 128` clamped to 0..=255.
        let order = _mm256_broadcastsi128_si256(order);
        _mm256_xor_si256(_mm256_shuffle_epi8(bytes, order), _mm256_set1_epi8(-128))
    }
}

/// Add the 8×8 response terms (see [`super::accumulate_8x8`]; bounds checked there).
pub(super) fn accumulate_8x8(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    group_len: usize,
    base: usize,
    sums: &mut [u32; 64],
) {
    if !has_avx2() {
        return scalar::accumulate::<8>(data, stride, pts, base, sums);
    }
    // SAFETY: AVX2 is available; the dispatcher checked every point's 8×8 block is in `data`.
    unsafe { accumulate_8x8_avx2(data, stride, pts, group_len, base, sums) }
}

/// Add the 8×8 response terms of `pts` to `sums` and of the turned points to `turned` (see
/// [`super::accumulate_8x8_pair_checked`]; bounds checked there).
pub(super) fn accumulate_8x8_pair(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    group_len: usize,
    base: usize,
    sums: &mut [u32; 64],
    turned: &mut [u32; 64],
) {
    if !has_avx2() {
        scalar::accumulate::<8>(data, stride, pts, base, sums);
        for p in pts {
            scalar::accumulate::<8>(data, stride, &[p.turned()], base, turned);
        }
        return;
    }
    // SAFETY: AVX2 is available; the dispatcher checked every point's 8×8 block is in `data`.
    unsafe { accumulate_8x8_pair_avx2(data, stride, pts, group_len, base, sums, turned) }
}

/// Add the 16×16 response terms (see [`super::accumulate_16x16`]; bounds checked there).
pub(super) fn accumulate_16x16(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    group_len: usize,
    base: usize,
    sums: &mut [u32; 256],
) {
    if !has_avx2() {
        return scalar::accumulate::<16>(data, stride, pts, base, sums);
    }
    // SAFETY: AVX2 is available; the dispatcher checked every point's 16×16 block is in `data`.
    unsafe { accumulate_16x16_avx2(data, stride, pts, group_len, base, sums) }
}

/// `(n·cns)²` terms of 16 shifts from 32 CNS bytes.
#[target_feature(enable = "avx2")]
fn terms16(bytes: __m256i, normal: __m256i, corr: __m256i) -> __m256i {
    let d = _mm256_sub_epi16(_mm256_maddubs_epi16(bytes, normal), corr);
    _mm256_mulhrs_epi16(d, d)
}

/// Add the low four 32-bit lanes of `v` to `sums[lo_at..lo_at + 4]` and the high four to
/// `sums[hi_at..hi_at + 4]`.
#[target_feature(enable = "avx2")]
fn add_lanes(v: __m256i, sums: &mut [u32], lo_at: usize, hi_at: usize) {
    let mut lanes = [0u32; 8];
    // SAFETY: stores 32 bytes into a local `[u32; 8]`.
    unsafe { _mm256_storeu_si256(lanes.as_mut_ptr() as *mut __m256i, v) };
    for j in 0..4 {
        sums[lo_at + j] += lanes[j];
        sums[hi_at + j] += lanes[4 + j];
    }
}

#[target_feature(enable = "avx2")]
unsafe fn accumulate_8x8_avx2(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    group_len: usize,
    base: usize,
    sums: &mut [u32],
) {
    let zero = _mm256_setzero_si256();
    // Register r holds rows 2r (low lane) and 2r+1 (high lane), 8 shifts each.
    let mut wide = [[zero; 2]; 4];
    for group in pts.chunks(group_len) {
        let mut acc = [zero; 4];
        for p in group {
            // 32-bit broadcasts from memory: pure loads, no shuffle port.
            let normal = _mm256_set1_epi32(p.normal as i32);
            let corr = _mm256_set1_epi32(p.correction as i32);
            for (r, a) in acc.iter_mut().enumerate() {
                // SAFETY: the 8×8 block of `p` lies in `data` (caller): rows 2r and 2r+1
                // (< 8) have 16 readable bytes at `base + offset + row·stride`.
                let bytes = unsafe {
                    let row = data.as_ptr().add(base + p.offset + 2 * r * stride);
                    _mm256_loadu2_m128i(row.add(stride) as *const __m128i, row as *const __m128i)
                };
                *a = _mm256_add_epi16(*a, terms16(bytes, normal, corr));
            }
        }
        for r in 0..4 {
            wide[r][0] = _mm256_add_epi32(wide[r][0], _mm256_unpacklo_epi16(acc[r], zero));
            wide[r][1] = _mm256_add_epi32(wide[r][1], _mm256_unpackhi_epi16(acc[r], zero));
        }
    }
    for r in 0..4 {
        let (y0, y1) = (16 * r, 16 * r + 8);
        // unpacklo: [row 2r shifts 0..4 | row 2r+1 shifts 0..4]; unpackhi: shifts 4..8.
        add_lanes(wide[r][0], sums, y0, y1);
        add_lanes(wide[r][1], sums, y0 + 4, y1 + 4);
    }
}

/// Widen the 16-bit sums of a group (`acc[r]`: rows 2r and 2r+1) into `wide`.
#[target_feature(enable = "avx2")]
fn widen_8x8(acc: &[__m256i; 4], wide: &mut [[__m256i; 2]; 4]) {
    let zero = _mm256_setzero_si256();
    for r in 0..4 {
        wide[r][0] = _mm256_add_epi32(wide[r][0], _mm256_unpacklo_epi16(acc[r], zero));
        wide[r][1] = _mm256_add_epi32(wide[r][1], _mm256_unpackhi_epi16(acc[r], zero));
    }
}

/// Add widened 8×8 sums to `sums` in row order.
#[target_feature(enable = "avx2")]
fn store_8x8(wide: &[[__m256i; 2]; 4], sums: &mut [u32]) {
    for r in 0..4 {
        let (y0, y1) = (16 * r, 16 * r + 8);
        add_lanes(wide[r][0], sums, y0, y1);
        add_lanes(wide[r][1], sums, y0 + 4, y1 + 4);
    }
}

#[target_feature(enable = "avx2")]
unsafe fn accumulate_8x8_pair_avx2(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    group_len: usize,
    base: usize,
    sums: &mut [u32],
    turned: &mut [u32],
) {
    let zero = _mm256_setzero_si256();
    // The normal bytes (nx, ny) become (ny, nx), then the first is negated: (−ny, nx).
    let swap = _mm256_set1_epi32(0x0203_0001);
    let negate_first = _mm256_set1_epi32(0x01FF_01FF);
    let offset = _mm256_set1_epi8(-128);
    let mut wide = [[zero; 2]; 4];
    let mut wide_t = [[zero; 2]; 4];
    for group in pts.chunks(group_len) {
        let mut acc = [zero; 4];
        let mut acc_t = [zero; 4];
        for p in group {
            let normal = _mm256_set1_epi32(p.normal as i32);
            let corr = _mm256_set1_epi32(p.correction as i32);
            let normal_t = _mm256_sign_epi8(_mm256_shuffle_epi8(normal, swap), negate_first);
            // `128·(nx' + ny')` of the turned normal, as `PreparedPoint::new` makes it (exact:
            // at most 2·128·64 in size).
            let corr_t = _mm256_maddubs_epi16(offset, normal_t);
            for r in 0..4 {
                // SAFETY: the 8×8 block of `p` lies in `data` (caller): rows 2r and 2r+1
                // (< 8) have 16 readable bytes at `base + offset + row·stride`.
                let bytes = unsafe {
                    let row = data.as_ptr().add(base + p.offset + 2 * r * stride);
                    _mm256_loadu2_m128i(row.add(stride) as *const __m128i, row as *const __m128i)
                };
                acc[r] = _mm256_add_epi16(acc[r], terms16(bytes, normal, corr));
                acc_t[r] = _mm256_add_epi16(acc_t[r], terms16(bytes, normal_t, corr_t));
            }
        }
        widen_8x8(&acc, &mut wide);
        widen_8x8(&acc_t, &mut wide_t);
    }
    store_8x8(&wide, sums);
    store_8x8(&wide_t, turned);
}

#[target_feature(enable = "avx2")]
unsafe fn accumulate_16x16_avx2(
    data: &[u8],
    stride: usize,
    pts: &[PreparedPoint],
    group_len: usize,
    base: usize,
    sums: &mut [u32],
) {
    let zero = _mm256_setzero_si256();
    let mut wide = [[zero; 2]; 16];
    for group in pts.chunks(group_len) {
        let mut acc = [zero; 16];
        for p in group {
            // 32-bit broadcasts from memory: pure loads, no shuffle port.
            let normal = _mm256_set1_epi32(p.normal as i32);
            let corr = _mm256_set1_epi32(p.correction as i32);
            for (dy, a) in acc.iter_mut().enumerate() {
                // SAFETY: the 16×16 block of `p` lies in `data` (caller): row dy (< 16) has 32
                // readable bytes at `base + offset + dy·stride`.
                let bytes = unsafe {
                    _mm256_loadu_si256(
                        data.as_ptr().add(base + p.offset + dy * stride) as *const __m256i
                    )
                };
                *a = _mm256_add_epi16(*a, terms16(bytes, normal, corr));
            }
        }
        for dy in 0..16 {
            wide[dy][0] = _mm256_add_epi32(wide[dy][0], _mm256_unpacklo_epi16(acc[dy], zero));
            wide[dy][1] = _mm256_add_epi32(wide[dy][1], _mm256_unpackhi_epi16(acc[dy], zero));
        }
    }
    for dy in 0..16 {
        // unpacklo: shifts [0..4 | 8..12]; unpackhi: [4..8 | 12..16].
        add_lanes(wide[dy][0], sums, 16 * dy, 16 * dy + 8);
        add_lanes(wide[dy][1], sums, 16 * dy + 4, 16 * dy + 12);
    }
}

/// [`super::first_max_key32`] in one register: eight lanes of running maxima of the keys
/// `v·64 + 63 − i`, then the largest lane.
pub(super) fn first_max_key(a: &[u32; 64], b: &[u32; 64], subtract: bool) -> i32 {
    if !has_avx2() {
        return super::first_max_key32(Kernel::Scalar, a, b, subtract);
    }
    // SAFETY: AVX2 is available.
    unsafe { first_max_key_avx2(a, b, subtract) }
}

#[target_feature(enable = "avx2")]
fn first_max_key_avx2(a: &[u32; 64], b: &[u32; 64], subtract: bool) -> i32 {
    // `63 − i` of the lanes of row 0; each row is 8 lower.
    let low = _mm256_setr_epi32(63, 62, 61, 60, 59, 58, 57, 56);
    let mut m = _mm256_set1_epi32(i32::MIN);
    for r in 0..8 {
        // SAFETY: row r is `a[8r .. 8r + 8]` (and of `b`), inside the 64 sums.
        let (va, vb) = unsafe {
            (
                _mm256_loadu_si256(a.as_ptr().add(8 * r) as *const __m256i),
                _mm256_loadu_si256(b.as_ptr().add(8 * r) as *const __m256i),
            )
        };
        let v = if subtract {
            _mm256_sub_epi32(va, vb)
        } else {
            _mm256_add_epi32(va, vb)
        };
        // The low six bits of `v·64` are zero: the index goes in by an or.
        let index = _mm256_sub_epi32(low, _mm256_set1_epi32(8 * r as i32));
        m = _mm256_max_epi32(m, _mm256_or_si256(_mm256_slli_epi32(v, 6), index));
    }
    let half = _mm_max_epi32(_mm256_castsi256_si128(m), _mm256_extracti128_si256(m, 1));
    let pairs = _mm_max_epi32(half, _mm_shuffle_epi32(half, 0b01_00_11_10));
    _mm_cvtsi128_si32(_mm_max_epi32(
        pairs,
        _mm_shuffle_epi32(pairs, 0b10_11_00_01),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::kernels::per_row_passes;

    /// xorshift64: deterministic test values.
    fn next(z: &mut u64) -> u64 {
        *z ^= *z << 13;
        *z ^= *z >> 7;
        *z ^= *z << 17;
        *z
    }

    /// The float stages on their own, with sums far beyond what images produce (`|S·k|` up to
    /// 2·10⁵, or 1.5·10⁴ in fixed point, so the saturating packs clamp) as well as the extremes
    /// of `D`, against the reference's [`scalar::cns_bytes`], both quantisations.
    #[test]
    fn float_stages_equal_the_reference_on_arbitrary_sums() {
        if !has_avx2() {
            return;
        }
        let mut z = 0x5DEE_CE66_D1CE_4E5Bu64;
        // σ = 1/16, just below and at the fixed-point minimum 0.75, 1, 3.3 (not an integer
        // regulariser), 255.
        for reg in [1.0f32, 143.99, 144.0, 256.0, 2787.84, 16_646_400.0] {
            for round in 0..4000 {
                let (mut d, mut sx, mut sy) = ([0i32; 16], [0i16; 16], [0i16; 16]);
                for p in 0..16 {
                    let r = next(&mut z);
                    d[p] = match (round + p) % 4 {
                        0 => (r % 64) as i32,
                        1 => 4_161_600 - (r % 64) as i32,
                        _ => (r % 4_161_601) as i32,
                    };
                    let small = round % 2 == 0;
                    let span = if small { 64 } else { 2041 };
                    sx[p] = ((r >> 32) % span) as i16 - (span / 2) as i16;
                    sy[p] = ((r >> 48) % span) as i16 - (span / 2) as i16;
                }
                let even: [i32; 8] = core::array::from_fn(|j| d[2 * j]);
                let odd: [i32; 8] = core::array::from_fn(|j| d[2 * j + 1]);
                let mut got = [0u8; 32];
                // SAFETY: AVX2 is available (checked above); the loads and the store read
                // and write local arrays of 32 bytes.
                unsafe {
                    let ld = |p: *const i32| _mm256_loadu_si256(p as *const __m256i);
                    let mut pend = Pending {
                        d_even: ld(even.as_ptr()),
                        d_odd: ld(odd.as_ptr()),
                        sx: ld(sx.as_ptr() as *const i32),
                        sy: ld(sy.as_ptr() as *const i32),
                    };
                    let bytes = if scalar::fixed_point(reg) {
                        normaliser::<true>(&mut pend, _mm256_set1_ps(reg));
                        quantise::<true>(&pend)
                    } else {
                        normaliser::<false>(&mut pend, _mm256_set1_ps(reg));
                        quantise::<false>(&pend)
                    };
                    _mm256_storeu_si256(got.as_mut_ptr() as *mut __m256i, bytes);
                }
                for p in 0..16 {
                    let (x, y) = (sx[p] as i32, sy[p] as i32);
                    let want = scalar::cns_bytes(x, y, d[p] as f32 + reg, reg);
                    assert_eq!(
                        got[2 * p..2 * p + 2],
                        want,
                        "reg {reg}, pixel {p}: D {} S ({}, {})",
                        d[p],
                        sx[p],
                        sy[p]
                    );
                }
            }
        }
    }

    /// The quantisation relies on `cvtps2dq` rounding exactly like the reference, ties to even.
    #[test]
    fn cvtps2dq_rounds_like_the_reference() {
        if !has_avx2() {
            return;
        }
        for m in 1..1000 {
            // m/2 and its float neighbours (`next_up` is newer than the crate's MSRV), both signs.
            let half = m as f32 * 0.5;
            let (above, below) = (
                f32::from_bits(half.to_bits() + 1),
                f32::from_bits(half.to_bits() - 1),
            );
            let v: [f32; 8] = [half, above, below, half + 0.25, -half, -above, -below, 0.0];
            let mut got = [0i32; 8];
            // SAFETY: AVX2 is available (checked above); 32-byte local arrays.
            unsafe {
                let x = _mm256_loadu_ps(v.as_ptr());
                _mm256_storeu_si256(got.as_mut_ptr() as *mut __m256i, _mm256_cvtps_epi32(x));
            }
            for (g, x) in got.iter().zip(v) {
                assert_eq!(*g, scalar::round_ties_even(x), "{x}");
            }
        }
    }

    /// Every path through a strip — one row, a pair, a pair and a last odd row, full and
    /// partial strips, the narrow last strip the SSE2 code takes — against the reference.
    #[test]
    fn strips_of_every_shape_equal_the_reference() {
        if !has_avx2() {
            return;
        }
        const W: usize = COLS + 16 + 2 + 7;
        let (w, h) = (W, 9);
        let mut z = 0x1234_5678_9ABC_DEF1u64;
        let px: [u8; W * 9] = core::array::from_fn(|_| next(&mut z) as u8);
        let img = GrayImage::new_checked(&px, w, h, w).unwrap();
        let regions = [
            (1, w - 1, 1, h - 1),
            (1, w - 1, 1, 2),
            (1, w - 1, 2, 4),
            (1, w - 1, 3, 6),
            (1, 17, 1, 8),
            (5, 5 + 16 + COLS, 1, 7),
            (1, COLS + 1 + 15, 2, 5),
            (3, 3 + 100, 1, 8),
            (2, 20, 4, 8),
        ];
        for reg in [1.0f32, 143.99, 144.0, 256.0, 2787.84, 16_646_400.0] {
            for region in regions {
                let mut want = [0u8; 2 * W * 9];
                let mut got = [0u8; 2 * W * 9];
                per_row_passes(Kernel::Scalar, &img, reg, region, &mut want);
                cns_interior(&img, reg, region, &mut got);
                assert!(want == got, "reg {reg}, region {region:?}");
            }
        }
    }
}
