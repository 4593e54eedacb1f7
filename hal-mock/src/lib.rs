//! # grab-hal-mock
//!
//! A deterministic simulated NAO behind the `grab-hal` traits. Same seed, same bytes: nothing here
//! reads a wall clock; simulated time advances by one joint-bus period (12 ms) each time the bus is
//! read, as a LoLA client waits for the next state on the robot.
//!
//! * the arm follows commanded positions within the NAO's joint limits and speed limits, the hand
//!   opens and closes over 0.7 s ([`world`]);
//! * the stereo camera serves 30 Hz pairs from a [`scene::SceneSource`] ([`sim::SimCamera`]);
//! * [`grasp_world::CupWorld`] puts a cup on a pedestal in front of the robot, renders it for
//!   the head cameras and decides physically whether the hand took it (collisions, grasp, lift);
//!   the simulation also counts commands that break a joint's position or speed limit;
//! * [`urdf_body::UrdfBody`] is the body the world judges with: the NAO's URDF computed by the
//!   `k` crate, independent of the core's kinematics;
//! * [`faults::Faults`] injects dropped frames, stereo skew, bus timeouts and stale states;
//! * [`lola_sim::LolaSim`] serves the same body over a LoLA Unix socket (MessagePack at 83 Hz, or
//!   time-scaled faster), the robot the NAO adapter `grab-hal-nao` is tested against. It runs on
//!   its own thread against the wall clock, so unlike the rest of this crate it is not
//!   bit-for-bit deterministic in timing (the states it sends are, for a given command sequence).
//!
//! ```
//! use grab_hal_mock::sim::{SimConfig, SimNao};
//! use grab_hal::frame_loop::FrameLoop;
//! use grab_core::controller::{Controller, FrameInput};
//! use grab_core::robot::JointCommand;
//!
//! struct Hold;
//! impl Controller for Hold {
//!     fn step(&mut self, i: &FrameInput<'_>) -> JointCommand { JointCommand::hold(i.joints, 0.8) }
//! }
//! let sim = SimNao::new(SimConfig::default());
//! let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
//! for _ in 0..10 {
//!     lp.cycle(&mut Hold).unwrap();
//! }
//! assert_eq!(sim.time().as_micros(), 10 * 12_000);
//! assert!(lp.stats().frames >= 3);
//! ```
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod faults;
pub mod grasp_world;
pub mod lola_sim;
pub mod mug;
pub mod render;
pub mod rng;
pub mod scene;
pub mod sim;
pub mod style;
pub mod urdf_body;
pub mod world;
