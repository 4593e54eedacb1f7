//! # grab-hal-nao
//!
//! The NAO implementation of the `grab-hal` traits: the LoLA joint bus, V4L2 stereo capture and
//! log replay. This crate currently provides the monotonic clock; the bus and camera adapters
//! arrive with their own issue.
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod clock;
