//! The precomputed reachability map (paper section IV.B).
//!
//! A cube of equal cells around the shoulder; each cell holds the set of lower-arm directions (out
//! of the 512 of [`spiral`]) with which the palm can be in that cell. The map is built offline
//! (`grab reach build`) and read here zero-copy from a validated blob ([`map::ReachMap`]). Queries
//! take a shoulder position ([`shoulder::ShoulderPosition`]): the map's origin is the shoulder, so
//! leaning or sitting moves the map relative to the standing robot without any inverse kinematics.

pub mod map;
pub mod shoulder;
pub mod spiral;

pub use map::{BlobError, CellIndex, DirectionSet, MapGeometry, ReachMap};
pub use shoulder::ShoulderPosition;
