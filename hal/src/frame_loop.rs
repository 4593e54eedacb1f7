//! The generic frame loop: read a robot through the traits, step a controller, write the command.
//!
//! One [`FrameLoop::cycle`] answers one joint-bus state:
//!
//! 1. read the newest joint state (a stale state is answered by repeating the last command,
//!    without running the controller on old data);
//! 2. read the clock;
//! 3. take a new stereo pair if there is one (missing, dropped or skewed pairs are reported and
//!    the controller runs without images);
//! 4. step the controller;
//! 5. pass its command through [`limit_command`] (joint limits, speed limits from the previous
//!    command), so no controller bug can make a joint jump;
//! 6. write it.

use crate::bus::{self, Error as _, JointBus};
use crate::camera::{self, Error as _, StereoCamera};
use crate::clock::Clock;
use grab_core::controller::{Controller, FrameInput};
use grab_core::motion::{limit_command, LimitReport};
use grab_core::robot::JointCommand;
use grab_core::time::Instant;

/// What happened to the camera in one cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StereoStatus {
    /// A new pair went to the controller.
    New,
    /// No pair newer than the last one (normal between 30 Hz frames at the 83 Hz bus rate).
    NoNewFrame,
    /// The camera failed this cycle; the controller ran without images.
    Failed(camera::ErrorKind),
}

/// Where the command written in a cycle came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandSource {
    /// The controller.
    Controller,
    /// The state was stale: the previous command was sent again.
    Repeated,
}

/// The outcome of one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleReport {
    /// Clock reading at the start of the cycle.
    pub now: Instant,
    /// Time stamp of the joint state answered.
    pub state_time: Instant,
    /// The camera's part.
    pub stereo: StereoStatus,
    /// Where the command came from.
    pub source: CommandSource,
    /// What the safety limiter changed.
    pub limits: LimitReport,
}

/// Counters over all cycles.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoopStats {
    /// Cycles that wrote a command.
    pub cycles: u64,
    /// Stereo pairs given to the controller.
    pub frames: u64,
    /// Camera failures by kind: dropped, skew, timeout, other.
    pub camera_dropped: u64,
    /// Pairs rejected for skew.
    pub camera_skew: u64,
    /// Camera timeouts and device errors.
    pub camera_other: u64,
    /// Stale states answered by repeating the last command.
    pub stale_states: u64,
    /// Bus reads or writes that failed.
    pub bus_errors: u64,
    /// Cycles in which the limiter changed the controller's command.
    pub limited: u64,
    /// Commands the bus sent on its own instead of the controller's (a late answer): the next
    /// cycle continues from them.
    pub substituted: u64,
}

/// Why a cycle could not answer the bus.
#[derive(Debug)]
pub enum CycleError<B, K> {
    /// Reading the state or writing the command failed.
    Bus(B),
    /// The clock failed.
    Clock(K),
}

impl<B: bus::Error, K: core::fmt::Debug> CycleError<B, K> {
    /// The bus error kind, if it is a bus error.
    pub fn bus_kind(&self) -> Option<bus::ErrorKind> {
        match self {
            CycleError::Bus(e) => Some(e.kind()),
            CycleError::Clock(_) => None,
        }
    }
}

/// The frame loop over a camera, a bus and a clock.
///
/// ```
/// use grab_hal::frame_loop::{FrameLoop, CommandSource};
/// use grab_hal::{bus::{self, JointBus}, camera::{self, StereoCamera}, clock::Clock};
/// use grab_core::controller::{Controller, FrameInput};
/// use grab_core::image::StereoPair;
/// use grab_core::robot::{JointCommand, JointState};
/// use grab_core::time::Instant;
///
/// struct NoCamera;
/// impl StereoCamera for NoCamera {
///     type Error = camera::ErrorKind;
///     fn read_pair(&mut self) -> Result<StereoPair<'_>, Self::Error> { Err(camera::ErrorKind::NoNewFrame) }
/// }
/// struct Bus(JointState);
/// impl JointBus for Bus {
///     type Error = bus::ErrorKind;
///     fn read_state(&mut self) -> Result<JointState, Self::Error> {
///         self.0.time = self.0.time.add_micros(12_000); Ok(self.0)
///     }
///     fn write_command(&mut self, c: &JointCommand) -> Result<(), Self::Error> { self.0.position = c.position; Ok(()) }
/// }
/// struct BusClock;
/// impl Clock for BusClock {
///     type Error = core::convert::Infallible;
///     fn now(&mut self) -> Result<Instant, Self::Error> { Ok(Instant::ZERO) }
/// }
/// struct Hold;
/// impl Controller for Hold {
///     fn step(&mut self, i: &FrameInput<'_>) -> JointCommand { JointCommand::hold(i.joints, 0.5) }
/// }
/// let mut lp = FrameLoop::new(NoCamera, Bus(JointState::zeroed()), BusClock);
/// let report = lp.cycle(&mut Hold).unwrap();
/// assert_eq!(report.source, CommandSource::Controller);
/// assert_eq!(lp.stats().cycles, 1);
/// ```
pub struct FrameLoop<C, B, K> {
    camera: C,
    bus: B,
    clock: K,
    last_command: Option<JointCommand>,
    last_state_time: Option<Instant>,
    last_now: Option<Instant>,
    stats: LoopStats,
}

impl<C: StereoCamera, B: JointBus, K: Clock> FrameLoop<C, B, K> {
    /// A loop over these three parts.
    pub fn new(camera: C, bus: B, clock: K) -> Self {
        FrameLoop {
            camera,
            bus,
            clock,
            last_command: None,
            last_state_time: None,
            last_now: None,
            stats: LoopStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> LoopStats {
        self.stats
    }

    /// The command written last, if any.
    pub fn last_command(&self) -> Option<&JointCommand> {
        self.last_command.as_ref()
    }

    /// The camera.
    pub fn camera_mut(&mut self) -> &mut C {
        &mut self.camera
    }

    /// The bus.
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    /// Give the parts back.
    pub fn into_parts(self) -> (C, B, K) {
        (self.camera, self.bus, self.clock)
    }

    /// Run one cycle.
    pub fn cycle<R: Controller>(
        &mut self,
        controller: &mut R,
    ) -> Result<CycleReport, CycleError<B::Error, K::Error>> {
        let read = self.bus.read_state();
        // What the robot really got last: a late answer was replaced by the bus's own command,
        // so the limiter and the controller continue from that, not from the dropped one.
        if let Some(sent) = self.bus.take_substitute() {
            self.stats.substituted += 1;
            self.last_command = Some(sent);
        }
        // A state not newer than the last one is stale, whether the driver noticed or not.
        let stale = match &read {
            Ok(s) => self.last_state_time.is_some_and(|t| s.time <= t),
            Err(e) => e.kind() == bus::ErrorKind::Stale,
        };
        if stale {
            // Old data: keep heading where we were heading, but answer the bus.
            self.stats.stale_states += 1;
            let now = self.clock.now().map_err(CycleError::Clock)?;
            if let Some(cmd) = self.last_command {
                self.write(&cmd)?;
                // The repeat is a command too: the next one may move only one period from it.
                self.last_now = Some(now);
                return Ok(CycleReport {
                    now,
                    state_time: self.last_state_time.unwrap_or(now),
                    stereo: StereoStatus::NoNewFrame,
                    source: CommandSource::Repeated,
                    limits: LimitReport::default(),
                });
            }
        }
        let state = match read {
            Ok(s) => s,
            Err(e) => {
                self.stats.bus_errors += 1;
                return Err(CycleError::Bus(e));
            }
        };
        let now = self.clock.now().map_err(CycleError::Clock)?;
        let previous = self
            .last_command
            .unwrap_or_else(|| JointCommand::hold_measured(&state));
        let dt = match self.last_now {
            Some(t) => now.seconds_since(t).clamp(0.0, 0.1) as f32,
            None => 0.0,
        };
        let (mut command, stereo) = match self.camera.read_pair() {
            Ok(pair) => {
                self.stats.frames += 1;
                let input = FrameInput {
                    now,
                    joints: &state,
                    stereo: Some(pair),
                    previous: &previous,
                };
                (controller.step(&input), StereoStatus::New)
            }
            Err(e) => {
                let kind = e.kind();
                let status = match kind {
                    camera::ErrorKind::NoNewFrame => StereoStatus::NoNewFrame,
                    camera::ErrorKind::Dropped => {
                        self.stats.camera_dropped += 1;
                        StereoStatus::Failed(kind)
                    }
                    camera::ErrorKind::Skew => {
                        self.stats.camera_skew += 1;
                        StereoStatus::Failed(kind)
                    }
                    _ => {
                        self.stats.camera_other += 1;
                        StereoStatus::Failed(kind)
                    }
                };
                let input = FrameInput {
                    now,
                    joints: &state,
                    stereo: None,
                    previous: &previous,
                };
                (controller.step(&input), status)
            }
        };
        let limits = limit_command(&previous, &mut command, dt);
        if !limits.is_clean() {
            self.stats.limited += 1;
        }
        self.write(&command)?;
        self.last_state_time = Some(state.time);
        self.last_now = Some(now);
        Ok(CycleReport {
            now,
            state_time: state.time,
            stereo,
            source: CommandSource::Controller,
            limits,
        })
    }

    fn write(&mut self, command: &JointCommand) -> Result<(), CycleError<B::Error, K::Error>> {
        match self.bus.write_command(command) {
            Ok(()) => {
                self.stats.cycles += 1;
                self.last_command = Some(*command);
                Ok(())
            }
            Err(e) => {
                self.stats.bus_errors += 1;
                Err(CycleError::Bus(e))
            }
        }
    }
}
