//! # grab-hal
//!
//! Small fallible traits between grab's core and a robot, in the style of embedded-hal 1.0:
//!
//! * [`camera::StereoCamera`] — the newest stereo pair, borrowed from the driver's buffers;
//! * [`bus::JointBus`] — the newest joint state in, one joint command out;
//! * [`clock::Clock`] — monotonic microseconds;
//!
//! each with its own `Error` trait (`fn kind(&self) -> ErrorKind`) and `#[non_exhaustive]`
//! `ErrorKind`, so generic code can react to *what* went wrong without knowing the driver.
//!
//! [`frame_loop::FrameLoop`] is the one generic loop that reads a robot through these traits,
//! steps a [`grab_core::controller::Controller`] and writes the limited command back. It is the
//! same code on the NAO (`grab-hal-nao`) and on the simulated NAO (`grab-hal-mock`).
//!
//! ```
//! use grab_hal::clock::Clock;
//! use grab_core::time::Instant;
//!
//! /// A clock that advances 12 ms per reading.
//! struct Ticks(u64);
//! impl Clock for Ticks {
//!     type Error = core::convert::Infallible;
//!     fn now(&mut self) -> Result<Instant, Self::Error> {
//!         self.0 += 12_000;
//!         Ok(Instant::from_micros(self.0))
//!     }
//! }
//! let mut c = Ticks(0);
//! assert_eq!(c.now().unwrap().as_micros(), 12_000);
//! ```
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod bus;
pub mod camera;
pub mod clock;
pub mod frame_loop;
