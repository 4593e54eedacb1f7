//! # grab-core
//!
//! The allocation-free, `#![no_std]` core of **grab**, an online grasping system for the NAO robot
//! after "Grab a Mug" (Müller, Frese, Röfer).
//!
//! Everything here is a pure function or a state machine over caller-provided, fixed-size storage:
//!
//! * it never allocates (there is no `alloc` crate in the dependency graph),
//! * it never reads a clock — time is an input ([`time::Instant`], microseconds),
//! * it never panics on input it did not create: bad input is a typed error.
//!
//! `unsafe` is denied crate-wide; only the SIMD kernel modules opt out, each `unsafe` block carrying a
//! `// SAFETY:` comment.
//!
//! ```
//! use grab_core::joints::{Joint, JOINT_COUNT};
//! use grab_core::robot::JointCommand;
//!
//! let mut cmd = JointCommand::zeroed();
//! cmd.position[Joint::LShoulderPitch as usize] = 0.5;
//! assert_eq!(cmd.position.len(), JOINT_COUNT);
//! ```
#![no_std]
#![deny(unsafe_code)]
#![warn(missing_docs)]

#[cfg(test)]
extern crate std;

pub mod controller;
pub mod crc32;
pub mod detect;
pub mod geometry;
pub mod grasp;
pub mod grasp_controller;
pub mod image;
pub mod joints;
pub mod kinematics;
pub mod lanes;
pub mod model;
pub mod motion;
pub mod plan;
pub mod reach;
pub mod robot;
pub mod safety;
pub mod time;
pub mod vision;
