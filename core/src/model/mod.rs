//! Object models: the zero-copy model blob, the view-dependent contour-edge table and contour
//! rasterization (paper section III.A).
//!
//! A model blob (built offline by `grab model build`) holds two mesh *parts*: the full object and
//! its rotationally symmetric proxy (the object without its handle, used by the global search).
//! Each part carries, for every cell of a [`table::ViewTable`] over the camera's position relative to
//! the object, the list of contour edges seen from that cell — already cleared of the edges the
//! object hides from itself — sorted so each projected vertex is reused by the edges that share it.
//! [`raster::Rasterizer`] turns a pose and a camera into [`ContourPoint`](crate::vision::contour::ContourPoint)s.
//!
//! ```
//! use grab_core::model::blob::{Model, BlobError};
//! assert_eq!(Model::from_bytes(&[0u8; 8]).err(), Some(BlobError::Truncated { needed: 248, got: 8 }));
//! ```
#![forbid(unsafe_code)]

pub mod blob;

pub mod raster;
pub mod table;
