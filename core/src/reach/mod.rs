//! The precomputed reachability map (paper section IV.B).
//!
//! A cube of equal cells around the shoulder; each cell holds the set of lower-arm directions (out
//! of the 512 of [`spiral`]) with which the arm's **reference point** can be in that cell: the
//! point on the lower-arm axis 57.75 mm past the wrist
//! ([`crate::kinematics::arm::ArmPose::reference`]), not the palm. The four position joints fix
//! it and the lower arm; WristYaw then turns the hand about that axis, and the palm (12.31 mm off
//! the axis) follows from the hand's roll:
//! `palm = reference − 12.31 mm · hand_z` ([`crate::kinematics::arm::palm_from_reference`]). So a
//! (cell, direction) pair says where the hand can be whatever roll the grasp then chooses. The map is built offline
//! (`grab reach build`) and read here zero-copy from a validated blob ([`map::ReachMap`]). Queries
//! take a shoulder position ([`shoulder::ShoulderPosition`]): the map's origin is the shoulder, so
//! leaning or sitting moves the map relative to the standing robot without any inverse kinematics.

pub mod map;
pub mod shoulder;
pub mod spiral;

pub use map::{BlobError, CellIndex, DirectionSet, MapGeometry, ReachMap};
pub use shoulder::ShoulderPosition;
