//! The simulated NAO and its three hal adapters (camera, bus, clock) over one shared world.

use std::cell::RefCell;
use std::rc::Rc;

use grab_core::image::{CameraImage, GrayImage, StereoPair};
use grab_core::joints::{JOINT_COUNT, POSITION_LIMITS, SPEED_LIMITS};
use grab_core::robot::{JointCommand, JointState};
use grab_core::time::Instant;
use grab_hal::bus::{self, JointBus};
use grab_hal::camera::{self, check_skew, StereoCamera, StereoConfig};
use grab_hal::clock::Clock;

use crate::faults::Faults;
use crate::rng::Rng;
use crate::scene::{FrameRequest, PlainScene, SceneSource};
use crate::world::Body;

/// Settings of a simulated NAO.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimConfig {
    /// Seed of every random draw (noise, faults, scene).
    pub seed: u64,
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Joint-bus period, µs (LoLA: 12 000).
    pub bus_period_us: u64,
    /// Camera frame period, µs (30 Hz: 33 333).
    pub frame_period_us: u64,
    /// Exposure reported with each image, µs.
    pub exposure_us: u32,
    /// The camera's skew check.
    pub stereo: StereoConfig,
    /// Faults to inject.
    pub faults: Faults,
}

impl Default for SimConfig {
    /// Seed 1, VGA, LoLA's 12 ms, 30 Hz, no faults.
    fn default() -> Self {
        SimConfig {
            seed: 1,
            width: 640,
            height: 480,
            bus_period_us: 12_000,
            frame_period_us: 33_333,
            exposure_us: 8_000,
            stereo: StereoConfig::default(),
            faults: Faults::none(),
        }
    }
}

/// Counts of what the simulation injected and served.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimCounters {
    /// States served by the bus.
    pub states: u64,
    /// Commands received.
    pub commands: u64,
    /// Injected bus timeouts.
    pub bus_timeouts: u64,
    /// Injected stale states.
    pub stale_states: u64,
    /// Pairs rendered and served.
    pub frames: u64,
    /// Injected dropped frames.
    pub dropped_frames: u64,
    /// Injected skewed pairs.
    pub skewed_frames: u64,
    /// Commands the simulation itself found unsafe (see [`LIMIT_TOLERANCE`]): a target outside
    /// the position limits, not finite, or further from the previous command's target than the
    /// joint's speed limit allows in the simulated time since that command (at least one bus
    /// period). Counted once per command, however many joints are off. The frame loop's limiter
    /// should keep this at 0; the simulation does not trust it.
    pub limit_violations: u64,
}

/// Slack of the limit-violation check, rad (float rounding in the limiter).
pub const LIMIT_TOLERANCE: f32 = 1e-4;

/// A model of the world around the robot, stepped with the body: every bus read and every
/// [`SimNao::advance`] steps the body, then the physics sees the true body state at the new time.
pub trait Physics {
    /// The body has just moved for `dt_s` seconds and it is now `time`.
    fn step(&mut self, body: &Body, time: Instant, dt_s: f32);
}

/// What the previous command asked for, to check the next one against the speed limits.
#[derive(Clone, Copy, Debug)]
struct LastCommand {
    time: Instant,
    position: [f32; JOINT_COUNT],
}

struct World {
    config: SimConfig,
    time: Instant,
    body: Body,
    bus_rng: Rng,
    camera_rng: Rng,
    measure_rng: Rng,
    last_state: Option<JointState>,
    counters: SimCounters,
    scene: Box<dyn SceneSource>,
    physics: Option<Box<dyn Physics>>,
    last_command: Option<LastCommand>,
}

impl World {
    /// Let `us` microseconds pass: the body moves, then the physics sees it.
    fn step(&mut self, us: u64) {
        let dt = us as f32 * 1e-6;
        self.body.step(dt);
        self.time = self.time.add_micros(us);
        if let Some(p) = self.physics.as_mut() {
            p.step(&self.body, self.time, dt);
        }
    }

    /// Whether `cmd` breaks a position or speed limit (see [`SimCounters::limit_violations`]).
    fn violates_limits(&self, cmd: &JointCommand) -> bool {
        let (from, elapsed_us) = match self.last_command {
            Some(last) => (last.position, self.time.saturating_micros_since(last.time)),
            None => (self.body.position, 0),
        };
        let elapsed = elapsed_us.max(self.config.bus_period_us) as f32 * 1e-6;
        (0..JOINT_COUNT).any(|i| {
            let (lo, hi) = POSITION_LIMITS[i];
            let p = cmd.position[i];
            !p.is_finite()
                || p < lo - LIMIT_TOLERANCE
                || p > hi + LIMIT_TOLERANCE
                || (p - from[i]).abs() > SPEED_LIMITS[i] * elapsed + LIMIT_TOLERANCE
        })
    }
}

/// A simulated NAO. Cheap to clone (a handle to the same world).
///
/// Hand out its parts with [`camera`](SimNao::camera), [`bus`](SimNao::bus) and
/// [`clock`](SimNao::clock) and keep the handle to look at the world (true joint positions,
/// counters) or change the scene.
#[derive(Clone)]
pub struct SimNao {
    world: Rc<RefCell<World>>,
}

impl SimNao {
    /// A NAO standing with zero stiffness at time 0, looking at a [`PlainScene`].
    pub fn new(config: SimConfig) -> Self {
        let root = Rng::new(config.seed);
        let world = World {
            config,
            time: Instant::ZERO,
            body: Body::new(),
            bus_rng: root.fork(1),
            camera_rng: root.fork(2),
            measure_rng: root.fork(3),
            last_state: None,
            counters: SimCounters::default(),
            scene: Box::new(PlainScene::new(config.seed)),
            physics: None,
            last_command: None,
        };
        SimNao {
            world: Rc::new(RefCell::new(world)),
        }
    }

    /// Replace what the cameras see.
    pub fn set_scene(&self, scene: Box<dyn SceneSource>) {
        self.world.borrow_mut().scene = scene;
    }

    /// Install a physics model, stepped after the body from now on (replaces any earlier one).
    pub fn set_physics(&self, physics: Box<dyn Physics>) {
        self.world.borrow_mut().physics = Some(physics);
    }

    /// Change the faults from now on.
    pub fn set_faults(&self, faults: Faults) {
        self.world.borrow_mut().config.faults = faults;
    }

    /// The settings.
    pub fn config(&self) -> SimConfig {
        self.world.borrow().config
    }

    /// Simulated time.
    pub fn time(&self) -> Instant {
        self.world.borrow().time
    }

    /// A copy of the true body state.
    pub fn body(&self) -> Body {
        self.world.borrow().body.clone()
    }

    /// What was injected and served so far.
    pub fn counters(&self) -> SimCounters {
        self.world.borrow().counters
    }

    /// Let simulated time pass without a bus read (for example while nobody talks to the robot).
    pub fn advance(&self, us: u64) {
        self.world.borrow_mut().step(us);
    }

    /// The stereo camera.
    pub fn camera(&self) -> SimCamera {
        let c = self.config();
        SimCamera {
            world: self.world.clone(),
            left: vec![0; c.width * c.height],
            right: vec![0; c.width * c.height],
            last_index: None,
        }
    }

    /// The joint bus.
    pub fn bus(&self) -> SimBus {
        SimBus {
            world: self.world.clone(),
        }
    }

    /// The clock.
    pub fn clock(&self) -> SimClock {
        SimClock {
            world: self.world.clone(),
        }
    }
}

/// The simulated joint bus. Each read waits one bus period of simulated time, as on LoLA.
pub struct SimBus {
    world: Rc<RefCell<World>>,
}

impl JointBus for SimBus {
    type Error = bus::ErrorKind;

    fn read_state(&mut self) -> Result<JointState, bus::ErrorKind> {
        let mut w = self.world.borrow_mut();
        let w = &mut *w;
        w.step(w.config.bus_period_us);
        if w.bus_rng.chance(w.config.faults.bus_timeout) {
            w.counters.bus_timeouts += 1;
            return Err(bus::ErrorKind::Timeout);
        }
        if let Some(old) = w.last_state {
            if w.bus_rng.chance(w.config.faults.stale_state) {
                // A driver that hands out the previous state again: the loop must notice.
                w.counters.stale_states += 1;
                return Ok(old);
            }
        }
        let s = w.body.measure(w.time, &mut w.measure_rng);
        w.last_state = Some(s);
        w.counters.states += 1;
        Ok(s)
    }

    fn write_command(&mut self, command: &JointCommand) -> Result<(), bus::ErrorKind> {
        let mut w = self.world.borrow_mut();
        if w.violates_limits(command) {
            w.counters.limit_violations += 1;
        }
        // Non-finite targets are ignored by the body: the next command is checked against the
        // target it kept.
        let mut position = w.last_command.map_or(w.body.position, |l| l.position);
        for (kept, &p) in position.iter_mut().zip(&command.position) {
            if p.is_finite() {
                *kept = p;
            }
        }
        w.last_command = Some(LastCommand {
            time: w.time,
            position,
        });
        w.body.command(command);
        w.counters.commands += 1;
        Ok(())
    }
}

/// The simulated clock: simulated time, never the wall clock.
pub struct SimClock {
    world: Rc<RefCell<World>>,
}

impl Clock for SimClock {
    type Error = core::convert::Infallible;

    fn now(&mut self) -> Result<Instant, Self::Error> {
        Ok(self.world.borrow().time)
    }
}

/// The simulated stereo camera: a new pair every frame period, rendered on demand into buffers
/// allocated once.
pub struct SimCamera {
    world: Rc<RefCell<World>>,
    left: Vec<u8>,
    right: Vec<u8>,
    last_index: Option<u64>,
}

impl StereoCamera for SimCamera {
    type Error = camera::ErrorKind;

    fn read_pair(&mut self) -> Result<StereoPair<'_>, camera::ErrorKind> {
        let mut w = self.world.borrow_mut();
        let w = &mut *w;
        let c = w.config;
        let index = w.time.as_micros() / c.frame_period_us.max(1);
        if self.last_index.is_some_and(|last| index <= last) {
            return Err(camera::ErrorKind::NoNewFrame);
        }
        self.last_index = Some(index);
        if w.camera_rng.chance(c.faults.drop_frame) {
            w.counters.dropped_frames += 1;
            return Err(camera::ErrorKind::Dropped);
        }
        let left_time = Instant::from_micros(index * c.frame_period_us);
        let mut right_time = left_time;
        if c.faults.skew_us > 0 && w.camera_rng.chance(c.faults.skew) {
            w.counters.skewed_frames += 1;
            right_time = right_time.add_micros(c.faults.skew_us);
        }
        let request = FrameRequest {
            time: left_time,
            index,
            width: c.width,
            height: c.height,
            joints: &w.body.position,
        };
        w.scene.render(&request, &mut self.left, &mut self.right);
        w.counters.frames += 1;
        let left = GrayImage::new_checked(&self.left, c.width, c.height, c.width)
            .map_err(|_| camera::ErrorKind::Device)?;
        let right = GrayImage::new_checked(&self.right, c.width, c.height, c.width)
            .map_err(|_| camera::ErrorKind::Device)?;
        let pair = StereoPair {
            left: CameraImage {
                image: left,
                time: left_time,
                exposure_us: c.exposure_us,
            },
            right: CameraImage {
                image: right,
                time: right_time,
                exposure_us: c.exposure_us,
            },
        };
        check_skew(&pair, &c.stereo)?;
        Ok(pair)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_serves_thirty_hertz_and_reports_no_new_frame_between() {
        let sim = SimNao::new(SimConfig {
            width: 32,
            height: 24,
            ..SimConfig::default()
        });
        let mut cam = sim.camera();
        let mut new = 0;
        for _ in 0..250 {
            sim.advance(12_000); // 3 s
            match cam.read_pair() {
                Ok(_) => new += 1,
                Err(e) => assert_eq!(e, camera::ErrorKind::NoNewFrame),
            }
        }
        assert!((88..=91).contains(&new), "{new}");
    }

    #[test]
    fn skew_beyond_the_limit_is_an_error() {
        let faults = Faults {
            skew: 1.0,
            skew_us: 20_000,
            ..Faults::none()
        };
        let sim = SimNao::new(SimConfig {
            width: 8,
            height: 8,
            faults,
            ..SimConfig::default()
        });
        let mut cam = sim.camera();
        sim.advance(40_000);
        assert_eq!(cam.read_pair().err(), Some(camera::ErrorKind::Skew));
    }

    #[test]
    fn commands_beyond_position_or_speed_limits_are_counted() {
        let sim = SimNao::new(small_config());
        let mut bus = sim.bus();
        let state = bus.read_state().unwrap();
        let mut cmd = JointCommand::hold(&state, 1.0);
        bus.write_command(&cmd).unwrap();
        assert_eq!(sim.counters().limit_violations, 0, "holding is fine");
        // Just within one bus period's reach: fine. A bit more: a violation.
        bus.read_state().unwrap();
        let i = grab_core::joints::Joint::LShoulderPitch.index();
        cmd.position[i] -= SPEED_LIMITS[i] * 0.012 * 0.99;
        bus.write_command(&cmd).unwrap();
        assert_eq!(sim.counters().limit_violations, 0);
        bus.read_state().unwrap();
        cmd.position[i] -= SPEED_LIMITS[i] * 0.012 * 1.05;
        bus.write_command(&cmd).unwrap();
        assert_eq!(sim.counters().limit_violations, 1);
        // After a longer pause a longer move is allowed.
        sim.advance(100_000);
        bus.read_state().unwrap();
        cmd.position[i] -= SPEED_LIMITS[i] * 0.1;
        bus.write_command(&cmd).unwrap();
        assert_eq!(sim.counters().limit_violations, 1);
        // Two commands within one read: the elapsed time counts as one bus period.
        cmd.position[i] -= SPEED_LIMITS[i] * 0.011;
        bus.write_command(&cmd).unwrap();
        assert_eq!(sim.counters().limit_violations, 1);
        // Outside the position limits (by more than the tolerance), or not finite.
        bus.read_state().unwrap();
        let mut out = cmd;
        let (_, hi) = POSITION_LIMITS[0];
        out.position[0] = hi + 2.0 * LIMIT_TOLERANCE;
        bus.write_command(&out).unwrap();
        assert_eq!(sim.counters().limit_violations, 2);
        bus.read_state().unwrap();
        let mut nan = cmd;
        nan.position[3] = f32::NAN;
        bus.write_command(&nan).unwrap();
        assert_eq!(sim.counters().limit_violations, 3);
        // The body kept the last finite target: holding it again is fine.
        bus.read_state().unwrap();
        bus.write_command(&cmd).unwrap();
        assert_eq!(sim.counters().limit_violations, 3);
        assert_eq!(sim.counters().commands, 8);
    }

    #[test]
    fn physics_is_stepped_with_every_bus_read_and_advance() {
        struct Log(Rc<RefCell<Vec<(u64, f32, f32)>>>);
        impl Physics for Log {
            fn step(&mut self, body: &Body, time: Instant, dt_s: f32) {
                self.0
                    .borrow_mut()
                    .push((time.as_micros(), dt_s, body.position[23]));
            }
        }
        let sim = SimNao::new(small_config());
        let log = Rc::new(RefCell::new(Vec::new()));
        sim.set_physics(Box::new(Log(log.clone())));
        let mut bus = sim.bus();
        let state = bus.read_state().unwrap();
        let mut cmd = JointCommand::hold(&state, 1.0);
        cmd.position[23] = 1.0;
        bus.write_command(&cmd).unwrap();
        bus.read_state().unwrap();
        sim.advance(5_000);
        let log = log.borrow();
        assert_eq!(log.len(), 3);
        assert_eq!((log[0].0, log[1].0, log[2].0), (12_000, 24_000, 29_000));
        assert!((log[2].1 - 0.005).abs() < 1e-9);
        // The physics sees the true body after it moved: the hand opening at its speed.
        assert!((log[1].2 - 0.012 / 0.7).abs() < 1e-5, "{}", log[1].2);
        assert_eq!(log[2].2, sim.body().position[23]);
    }

    fn small_config() -> SimConfig {
        SimConfig {
            width: 8,
            height: 8,
            ..SimConfig::default()
        }
    }

    #[test]
    fn same_seed_same_states() {
        let run = |seed| {
            let sim = SimNao::new(SimConfig {
                seed,
                faults: Faults::rough(),
                ..SimConfig::default()
            });
            let mut bus = sim.bus();
            (0..50)
                .map(|_| bus.read_state().map(|s| s.position))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(4), run(4));
        assert_ne!(run(4), run(5));
    }
}
