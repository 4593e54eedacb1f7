//! The controller interface between the frame loop and the core, and a simple posture controller.
//!
//! A controller is a state machine: each call of [`Controller::step`] takes what the robot measured
//! (joint state, the newest stereo pair if a new one arrived, the time) and returns a joint command.
//! It never reads a clock and never allocates. The frame loop in `grab-hal` passes the command through
//! [`crate::motion::limit_command`] before it reaches the robot.

use crate::image::StereoPair;
use crate::joints::{Arm, JOINT_COUNT, SPEED_LIMITS};
use crate::motion::step_toward;
use crate::robot::{JointCommand, JointState};
use crate::time::Instant;

/// Everything a controller sees in one cycle.
#[derive(Clone, Copy, Debug)]
pub struct FrameInput<'a> {
    /// The time of this cycle (from the robot's clock).
    pub now: Instant,
    /// The newest joint state.
    pub joints: &'a JointState,
    /// A stereo pair, if a new one arrived since the last cycle.
    pub stereo: Option<StereoPair<'a>>,
    /// The command sent in the previous cycle (what the joints are heading to).
    pub previous: &'a JointCommand,
}

/// A per-cycle state machine that turns measurements into joint commands.
///
/// ```
/// use grab_core::controller::{Controller, FrameInput};
/// use grab_core::robot::{JointCommand, JointState};
/// use grab_core::time::Instant;
///
/// /// Holds whatever posture the robot is in.
/// struct Hold;
/// impl Controller for Hold {
///     fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
///         JointCommand::hold(input.joints, 0.7)
///     }
/// }
/// let state = JointState::zeroed();
/// let prev = JointCommand::zeroed();
/// let cmd = Hold.step(&FrameInput { now: Instant::ZERO, joints: &state, stereo: None, previous: &prev });
/// assert_eq!(cmd.stiffness[0], 0.7);
/// ```
pub trait Controller {
    /// One cycle: measurements in, command out.
    fn step(&mut self, input: &FrameInput<'_>) -> JointCommand;
}

impl<C: Controller + ?Sized> Controller for &mut C {
    fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
        (**self).step(input)
    }
}

/// One key posture of a [`PostureController`] script: arm angles and hand opening to reach.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeyPosture {
    /// Target angles of the five arm joints.
    pub arm: [f32; 5],
    /// Hand opening, 0 = closed, 1 = open.
    pub hand: f32,
    /// How long to stay once reached, µs.
    pub dwell_us: u64,
}

/// Phase of a [`PostureController`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PosturePhase {
    /// Moving toward key posture `n`.
    Moving(usize),
    /// Holding key posture `n` until the given time.
    Dwelling(usize, Instant),
    /// The script is over; the arm holds the last posture.
    Done,
}

/// Drives one arm through a fixed list of key postures at a fraction of the speed limits,
/// holding everything else where it was at the first cycle. Useful to check a robot link
/// (the hal's frame loop, the mock, the NAO adapter) before the full grasp controller runs.
///
/// ```
/// use grab_core::controller::{KeyPosture, PostureController, PosturePhase};
/// use grab_core::joints::Arm;
/// const SCRIPT: [KeyPosture; 1] = [KeyPosture { arm: [0.0, 0.3, 0.0, -0.5, 0.0], hand: 1.0, dwell_us: 0 }];
/// let c = PostureController::new(Arm::Left, &SCRIPT, 0.5);
/// assert_eq!(c.phase(), PosturePhase::Moving(0));
/// ```
#[derive(Clone, Debug)]
pub struct PostureController<'s> {
    arm: Arm,
    script: &'s [KeyPosture],
    speed_fraction: f32,
    phase: PosturePhase,
    base: Option<JointCommand>,
    last_time: Option<Instant>,
}

impl<'s> PostureController<'s> {
    /// A controller for `arm` running `script` at `speed_fraction` (0..1] of the speed limits.
    pub fn new(arm: Arm, script: &'s [KeyPosture], speed_fraction: f32) -> Self {
        let speed_fraction = if speed_fraction.is_finite() {
            speed_fraction.clamp(0.01, 1.0)
        } else {
            0.5
        };
        PostureController {
            arm,
            script,
            speed_fraction,
            phase: if script.is_empty() {
                PosturePhase::Done
            } else {
                PosturePhase::Moving(0)
            },
            base: None,
            last_time: None,
        }
    }

    /// Where in the script the controller is.
    pub fn phase(&self) -> PosturePhase {
        self.phase
    }
}

impl Controller for PostureController<'_> {
    fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
        let base = *self
            .base
            .get_or_insert_with(|| JointCommand::hold(input.joints, 0.8));
        let dt = match self.last_time {
            Some(t) => input.now.seconds_since(t).clamp(0.0, 0.1) as f32,
            None => 0.0,
        };
        self.last_time = Some(input.now);
        let mut cmd = *input.previous;
        if input.previous.stiffness.iter().all(|s| *s == 0.0) {
            cmd = base;
        }
        cmd.stiffness = base.stiffness;
        let target = match self.phase {
            PosturePhase::Moving(n) | PosturePhase::Dwelling(n, _) => self.script[n],
            PosturePhase::Done => match self.script.last() {
                Some(k) => *k,
                None => return cmd,
            },
        };
        let mut reached = true;
        for (k, j) in self.arm.joints().iter().enumerate() {
            let i = j.index();
            let step = SPEED_LIMITS[i] * self.speed_fraction * dt;
            cmd.position[i] = step_toward(cmd.position[i], target.arm[k], step);
            reached &= (input.joints.position[i] - target.arm[k]).abs() < 0.02;
        }
        let h = self.arm.hand().index();
        cmd.position[h] = step_toward(cmd.position[h], target.hand, SPEED_LIMITS[h] * dt);
        reached &= (input.joints.position[h] - target.hand).abs() < 0.05;
        self.phase = match self.phase {
            PosturePhase::Moving(n) if reached => {
                PosturePhase::Dwelling(n, input.now.add_micros(target.dwell_us))
            }
            PosturePhase::Dwelling(n, until) if input.now >= until => {
                if n + 1 < self.script.len() {
                    PosturePhase::Moving(n + 1)
                } else {
                    PosturePhase::Done
                }
            }
            p => p,
        };
        debug_assert_eq!(cmd.position.len(), JOINT_COUNT);
        cmd
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn script_runs_to_done_against_a_perfect_robot() {
        const SCRIPT: [KeyPosture; 2] = [
            KeyPosture {
                arm: [0.2, 0.3, -0.4, -0.6, 0.1],
                hand: 1.0,
                dwell_us: 24_000,
            },
            KeyPosture {
                arm: [1.4, 0.2, -1.2, -0.4, 0.0],
                hand: 0.0,
                dwell_us: 0,
            },
        ];
        let mut c = PostureController::new(Arm::Left, &SCRIPT, 0.5);
        let mut state = JointState::zeroed();
        state.position[Arm::Left.joints()[3].index()] = -0.1;
        let mut prev = JointCommand::zeroed();
        let mut t = Instant::ZERO;
        for _ in 0..2000 {
            let cmd = c.step(&FrameInput {
                now: t,
                joints: &state,
                stereo: None,
                previous: &prev,
            });
            state.position = cmd.position; // a robot that follows exactly
            prev = cmd;
            t = t.add_micros(12_000);
            if c.phase() == PosturePhase::Done {
                break;
            }
        }
        assert_eq!(c.phase(), PosturePhase::Done);
        assert!((state.get(crate::joints::Joint::LShoulderPitch) - 1.4).abs() < 1e-4);
    }
}
