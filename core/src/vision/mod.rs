//! Vision: the contour representation shared by rasterization and the response kernels.
#![forbid(unsafe_code)]

pub mod contour;
