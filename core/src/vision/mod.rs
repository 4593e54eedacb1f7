//! Vision: the CNS image, the contour representation and the contour response.
//!
//! * [`cns`] — the contrast-normalised Sobel image of both camera images (once per frame),
//! * [`contour`] — rasterized contour points with quantised normals,
//! * [`response`] — how much a CNS image supports a contour, for 8×8 or 16×16 shifts at once,
//! * [`pyramid`] — the half-resolution level the detector searches first,
//! * [`kernels`] — the scalar reference and the SSE2 / SSSE3 / AVX2 kernels behind both.
//!
//! Only the SIMD modules inside [`kernels`] contain `unsafe` code.
#![deny(unsafe_code)]

pub mod cns;
pub mod contour;
pub mod kernels;
pub mod pyramid;
pub mod response;
