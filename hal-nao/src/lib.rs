//! # grab-hal-nao
//!
//! The NAO implementation of the `grab-hal` traits:
//!
//! * [`bus::LolaBus`] — the LoLA joint bus (MessagePack over the Unix socket `/tmp/robocup`),
//!   with the wire format in [`lola`];
//! * [`v4l2::V4l2Stereo`] — two V4L2 cameras as one stereo camera;
//! * [`replay`] — record stereo frames and joint states to a file and play them back through the
//!   same traits;
//! * [`clock::MonotonicClock`] — the robot's monotonic clock.
//!
//! `unsafe` is denied crate-wide and allowed only in the V4L2 device module (ioctl and mmap).
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod bus;
pub mod clock;
pub mod lola;
pub mod replay;
pub mod v4l2;
