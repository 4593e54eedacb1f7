//! The safety supervisor between a task controller (the grasp) and a real body.
//!
//! A robot that is switched on is limp; a robot that runs hot or pushes against something must
//! stop; a person must be able to stop it with the chest button. The [`Supervisor`] wraps any
//! [`Task`] and owns those rules, so the task (and its tests) stay about the task:
//!
//! * **Start**: it holds the posture measured at the first cycle while the stiffness ramps from
//!   the measured stiffness to [`SafetyConfig::stiffness`] at `stiffness / ramp_s` per second
//!   (about [`SafetyConfig::ramp_s`]); only then does the task run.
//! * **Stiffness never steps**: whatever the task asks, every joint's stiffness moves at most
//!   `1 / ramp_s` per second from the previous command.
//! * **Finish**: once the task has been done for [`SafetyConfig::done_hold_s`], the head and arm
//!   stiffness ramps down to [`SafetyConfig::hold_stiffness`] (the hands keep the object, the
//!   legs keep standing): [`SafetyPhase::Finished`].
//! * **Stop** ([`StopReason`]): the chest button, a joint over [`SafetyConfig::max_temperature_c`]
//!   (that joint is unloaded: its stiffness ramps to 0), a current over the joint's
//!   [`SafetyConfig::max_current_a`] for [`SafetyConfig::current_cycles`] cycles in a row (the arm
//!   pushing against something), a request from outside (a signal, a time limit), or a gap in the
//!   states longer than [`SafetyConfig::resume_gap_s`]. The arms hold where the stop found them
//!   for [`SafetyConfig::stop_hold_s`], then move to [`SafetyConfig::safe_posture`] at
//!   [`SafetyConfig::safe_speed`] — each arm turns its roll, elbow and wrist first, then swings
//!   down; the hands close — and hold there: [`SafetyPhase::Stopped`]. The task is not run
//!   again.
//! * **The link rule**: a gap up to `resume_gap_s` (LoLA stalled for a few cycles; its HAL keeps
//!   the last command) is ridden out: the task resumes. A longer gap means the HAL has probably
//!   made the robot limp and the world may have changed unseen: the grasp is aborted as above,
//!   with the stiffness ramping back up from what the robot measures.
//!
//! Everything is a pure function of the inputs (no clock, no allocation), so a recorded run
//! replays bit for bit.
//!
//! ```
//! use grab_core::controller::{Controller, FrameInput};
//! use grab_core::robot::{JointCommand, JointState};
//! use grab_core::safety::{SafetyConfig, SafetyPhase, Supervisor, Task};
//! use grab_core::time::Instant;
//!
//! /// Holds the measured posture; done at once.
//! struct Hold;
//! impl Controller for Hold {
//!     fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
//!         JointCommand::hold(input.joints, 0.8)
//!     }
//! }
//! impl Task for Hold {
//!     fn done(&self) -> bool { true }
//! }
//! let mut sup = Supervisor::new(SafetyConfig::default()).unwrap();
//! let mut state = JointState::zeroed();
//! let mut previous = JointCommand::hold_measured(&state);
//! let mut first = None;
//! for k in 0..400u64 {
//!     state.time = Instant::from_micros(k * 12_000);
//!     let input = FrameInput { now: state.time, joints: &state, stereo: None, previous: &previous };
//!     previous = sup.step(&input, &mut Hold);
//!     state.stiffness = previous.stiffness;
//!     first.get_or_insert(previous.stiffness[0]);
//! }
//! assert!(first.unwrap() < 0.02); // no step at the start
//! assert_eq!(sup.phase(), SafetyPhase::Finished);
//! ```

use crate::controller::{Controller, FrameInput};
use crate::joints::{Arm, Joint, ALL_JOINTS, JOINT_COUNT, POSITION_LIMITS, SPEED_LIMITS};
use crate::robot::JointCommand;
use crate::time::Instant;

/// A controller with an end: the supervisor finishes when it is done.
pub trait Task: Controller {
    /// Whether the task has reached its goal (for the grasp: holding the object up).
    fn done(&self) -> bool;
}

impl<T: Task + ?Sized> Task for &mut T {
    fn done(&self) -> bool {
        (**self).done()
    }
}

/// Why the supervisor stopped the task.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// Someone pressed the chest button.
    ChestButton,
    /// A joint ran hotter than the limit (it is unloaded).
    Overheated(Joint),
    /// A joint drew more current than its limit for several cycles in a row.
    Overcurrent(Joint),
    /// Asked from outside (a signal).
    Requested,
    /// The task did not finish in the time it was given.
    GaveUp,
    /// No state for longer than the resume gap.
    LinkGap,
}

impl StopReason {
    /// A short name (`chest_button`, `overheated`, `overcurrent`, `requested`, `gave_up`,
    /// `link_gap`).
    pub const fn name(&self) -> &'static str {
        match self {
            StopReason::ChestButton => "chest_button",
            StopReason::Overheated(_) => "overheated",
            StopReason::Overcurrent(_) => "overcurrent",
            StopReason::Requested => "requested",
            StopReason::GaveUp => "gave_up",
            StopReason::LinkGap => "link_gap",
        }
    }

    /// The joint concerned, if any.
    pub const fn joint(&self) -> Option<Joint> {
        match self {
            StopReason::Overheated(j) | StopReason::Overcurrent(j) => Some(*j),
            _ => None,
        }
    }
}

/// Where the supervisor is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SafetyPhase {
    /// Ramping the stiffness up, holding the posture found at the start.
    Starting,
    /// The task runs.
    Running,
    /// The task is done; head and arm stiffness ramp down to the hold.
    Finishing,
    /// At the hold stiffness, the task's last posture held.
    Finished,
    /// Stopped: holding where the stop found the body.
    Stopping(StopReason),
    /// Stopped: moving head and arms to the safe posture.
    Retreating(StopReason),
    /// Stopped: at the safe posture.
    Stopped(StopReason),
}

impl SafetyPhase {
    /// A short name (`starting`, `running`, `finishing`, `finished`, `stopping`, `retreating`,
    /// `stopped`).
    pub const fn name(&self) -> &'static str {
        match self {
            SafetyPhase::Starting => "starting",
            SafetyPhase::Running => "running",
            SafetyPhase::Finishing => "finishing",
            SafetyPhase::Finished => "finished",
            SafetyPhase::Stopping(_) => "stopping",
            SafetyPhase::Retreating(_) => "retreating",
            SafetyPhase::Stopped(_) => "stopped",
        }
    }

    /// The stop reason, if stopping or stopped.
    pub const fn stop_reason(&self) -> Option<StopReason> {
        match self {
            SafetyPhase::Stopping(r) | SafetyPhase::Retreating(r) | SafetyPhase::Stopped(r) => {
                Some(*r)
            }
            _ => None,
        }
    }

    /// Whether nothing will change any more (finished or stopped at the safe posture).
    pub const fn is_final(&self) -> bool {
        matches!(self, SafetyPhase::Finished | SafetyPhase::Stopped(_))
    }

    const fn task_may_run(&self) -> bool {
        matches!(
            self,
            SafetyPhase::Running | SafetyPhase::Finishing | SafetyPhase::Finished
        )
    }
}

/// The supervisor's limits. [`Default`] is for a NAO grasping while standing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyConfig {
    /// Working stiffness of every joint (the task's commands are rate-limited toward theirs).
    pub stiffness: f32,
    /// Head and arm stiffness held at the end (legs keep [`stiffness`](Self::stiffness)).
    pub hold_stiffness: f32,
    /// Time for the stiffness to go from 0 to [`stiffness`](Self::stiffness), s.
    pub ramp_s: f32,
    /// A joint hotter than this is unloaded and the task stops, °C.
    pub max_temperature_c: f32,
    /// Per joint, a current above this for [`current_cycles`](Self::current_cycles) cycles in a
    /// row stops the task, A.
    pub max_current_a: [f32; JOINT_COUNT],
    /// Cycles in a row over the current limit that stop the task (a single spike does not).
    pub current_cycles: u16,
    /// Longest gap between cycles after which the task resumes, s.
    pub resume_gap_s: f32,
    /// How long a stop holds where it found the body before retreating, s.
    pub stop_hold_s: f32,
    /// Speed of the retreat to the safe posture, rad/s (each joint at most its own limit).
    pub safe_speed: f32,
    /// Where head and arms go when stopped (legs are not moved; hands close).
    pub safe_posture: [f32; JOINT_COUNT],
    /// How long the task must report done before the supervisor finishes, s.
    pub done_hold_s: f32,
}

/// The default safe posture: head straight, arms hanging at the sides, slightly bent.
pub const SAFE_POSTURE: [f32; JOINT_COUNT] = {
    let mut p = [0.0f32; JOINT_COUNT];
    p[Joint::LShoulderPitch as usize] = 1.5;
    p[Joint::LShoulderRoll as usize] = 0.15;
    p[Joint::LElbowYaw as usize] = -1.2;
    p[Joint::LElbowRoll as usize] = -0.5;
    p[Joint::RShoulderPitch as usize] = 1.5;
    p[Joint::RShoulderRoll as usize] = -0.15;
    p[Joint::RElbowYaw as usize] = 1.2;
    p[Joint::RElbowRoll as usize] = 0.5;
    p
};

/// The joints the supervisor moves when it retreats and softens when it finishes.
const fn upper_body(i: usize) -> bool {
    !is_leg(i) && !is_hand(i)
}

const fn is_leg(i: usize) -> bool {
    i >= Joint::LHipYawPitch as usize && i <= Joint::RAnkleRoll as usize
}

const fn is_hand(i: usize) -> bool {
    i == Joint::LHand as usize || i == Joint::RHand as usize
}

impl Default for SafetyConfig {
    fn default() -> Self {
        // Arm and head motors draw well under 0.5 A following the planner's slow motions; a
        // stalled arm pushing at full stiffness draws more than 1 A. Legs carry the standing body.
        let mut max_current_a = [1.2f32; JOINT_COUNT];
        for (i, c) in max_current_a.iter_mut().enumerate() {
            if is_leg(i) {
                *c = 2.5;
            }
        }
        SafetyConfig {
            stiffness: 0.8,
            hold_stiffness: 0.5,
            ramp_s: 1.0,
            max_temperature_c: 75.0,
            max_current_a,
            current_cycles: 3,
            resume_gap_s: 0.3,
            stop_hold_s: 0.5,
            safe_speed: 0.5,
            safe_posture: SAFE_POSTURE,
            done_hold_s: 0.5,
        }
    }
}

/// A setting of [`SafetyConfig`] that cannot work.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SafetyConfigError {
    /// A stiffness outside 0..1 (or the hold above the working stiffness).
    Stiffness,
    /// A time that is not finite and positive (`ramp_s`, `stop_hold_s`, `resume_gap_s`,
    /// `done_hold_s`; the last may be 0).
    Time,
    /// A temperature or current limit that is NaN or not positive.
    Limit,
    /// A safe speed that is not finite and positive.
    Speed,
    /// A safe-posture angle outside its joint's limits (or not finite).
    Posture(Joint),
}

impl core::fmt::Display for SafetyConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SafetyConfigError::Stiffness => {
                f.write_str("stiffness must be in 0..1 and the hold not above the working one")
            }
            SafetyConfigError::Time => f.write_str("times must be finite and positive"),
            SafetyConfigError::Limit => {
                f.write_str("temperature and current limits must be positive")
            }
            SafetyConfigError::Speed => f.write_str("the safe speed must be finite and positive"),
            SafetyConfigError::Posture(j) => {
                write!(f, "the safe posture of {j:?} is outside its limits")
            }
        }
    }
}

impl SafetyConfig {
    fn check(&self) -> Result<(), SafetyConfigError> {
        let unit = |s: f32| (0.0..=1.0).contains(&s);
        if !unit(self.stiffness)
            || !unit(self.hold_stiffness)
            || self.hold_stiffness > self.stiffness
        {
            return Err(SafetyConfigError::Stiffness);
        }
        let positive = |t: f32| t.is_finite() && t > 0.0;
        let times_ok = positive(self.ramp_s)
            && positive(self.stop_hold_s)
            && positive(self.resume_gap_s)
            && self.done_hold_s.is_finite()
            && self.done_hold_s >= 0.0;
        if !times_ok {
            return Err(SafetyConfigError::Time);
        }
        // Infinity is allowed: "no limit".
        // NaN is neither above nor below: `> 0.0` is false for it.
        let above_zero = |x: f32| x > 0.0;
        if !above_zero(self.max_temperature_c)
            || !self.max_current_a.iter().all(|c| above_zero(*c))
            || self.current_cycles == 0
        {
            return Err(SafetyConfigError::Limit);
        }
        if !positive(self.safe_speed) {
            return Err(SafetyConfigError::Speed);
        }
        for (i, p) in self.safe_posture.iter().enumerate() {
            let (lo, hi) = POSITION_LIMITS[i];
            if !(p.is_finite() && *p >= lo && *p <= hi) {
                return Err(SafetyConfigError::Posture(ALL_JOINTS[i]));
            }
        }
        Ok(())
    }
}

/// Counters of what the supervisor did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SafetyStats {
    /// Cycles supervised.
    pub cycles: u64,
    /// Cycles in which the task ran.
    pub task_cycles: u64,
    /// Gaps between cycles longer than one 12 ms period by half, ridden out.
    pub gaps_ridden_out: u64,
    /// Joints unloaded for their temperature.
    pub unloaded: u32,
}

/// The safety supervisor (see the [module documentation](self)).
#[derive(Clone, Debug)]
pub struct Supervisor {
    config: SafetyConfig,
    phase: SafetyPhase,
    since: Instant,
    hold: [f32; JOINT_COUNT],
    last: Option<JointCommand>,
    last_now: Option<Instant>,
    over_current: [u16; JOINT_COUNT],
    unloaded: [bool; JOINT_COUNT],
    done_since: Option<Instant>,
    requested: Option<StopReason>,
    stats: SafetyStats,
}

/// A stopped hand closes at half its speed limit: open fingers swung down beside the body touch the
/// thigh, and a hand that holds the object is closed already.
fn close_hands(out: &mut JointCommand, previous: &JointCommand, dt: f32) {
    for j in [Joint::LHand, Joint::RHand] {
        let i = j.index();
        // Half the limit: `dt` may be two periods long.
        out.position[i] = toward(previous.position[i], 0.0, 0.5 * SPEED_LIMITS[i] * dt);
    }
}

/// Move `from` toward `to` by at most `step`.
fn toward(from: f32, to: f32, step: f32) -> f32 {
    if to > from {
        (from + step).min(to)
    } else {
        (from - step).max(to)
    }
}

impl Supervisor {
    /// A supervisor that has not seen the robot yet.
    pub fn new(config: SafetyConfig) -> Result<Self, SafetyConfigError> {
        config.check()?;
        Ok(Supervisor {
            config,
            phase: SafetyPhase::Starting,
            since: Instant::ZERO,
            hold: [0.0; JOINT_COUNT],
            last: None,
            last_now: None,
            over_current: [0; JOINT_COUNT],
            unloaded: [false; JOINT_COUNT],
            done_since: None,
            requested: None,
            stats: SafetyStats::default(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// Where the supervisor is.
    pub fn phase(&self) -> SafetyPhase {
        self.phase
    }

    /// Counters so far.
    pub fn stats(&self) -> SafetyStats {
        self.stats
    }

    /// Whether `joint` was unloaded for its temperature.
    pub fn is_unloaded(&self, joint: Joint) -> bool {
        self.unloaded[joint.index()]
    }

    /// Stop at the next cycle (a signal, a time limit). Ignored once stopping or finished.
    pub fn request_stop(&mut self, reason: StopReason) {
        self.requested.get_or_insert(reason);
    }

    fn stop(&mut self, reason: StopReason, now: Instant, body: &[f32; JOINT_COUNT]) {
        if matches!(
            self.phase,
            SafetyPhase::Starting | SafetyPhase::Running | SafetyPhase::Finishing
        ) {
            self.phase = SafetyPhase::Stopping(reason);
            self.since = now;
            self.hold = *body;
        }
    }

    /// One cycle: check the body, run `task` if it may run, and return the command to send.
    pub fn step<T: Task + ?Sized>(&mut self, input: &FrameInput<'_>, task: &mut T) -> JointCommand {
        let now = input.now;
        let state = input.joints;
        let c = self.config;
        self.stats.cycles += 1;
        let dt = self
            .last_now
            .map_or(0.0, |t| now.saturating_micros_since(t) as f32 * 1e-6);
        // Ramps and the retreat advance by at most two LoLA periods per cycle, however long the
        // cycle took: a late cycle must not become a jump.
        let step_dt = dt.min(0.024);
        if self.last.is_none() {
            self.since = now;
            self.hold = state.position;
        }
        // Where a stop holds: what the previous command asked for (the body is heading there),
        // or the measured body when the link was lost.
        let heading = self.last.map_or(state.position, |l| l.position);
        // After a long gap the robot's HAL has probably dropped the stiffness: ramp from what
        // it measures, not from what was sent before the gap.
        let resync = self.last_now.is_some() && dt > c.resume_gap_s;
        if self.last_now.is_some() {
            if resync {
                // Hold where the last command was heading (the robot's HAL kept it): a jump back to
                // the measured posture would be as large as the body lagged its target.
                self.stop(StopReason::LinkGap, now, &heading);
            } else if dt > 0.018 {
                self.stats.gaps_ridden_out += 1;
            }
        }
        self.last_now = Some(now);

        for i in 0..JOINT_COUNT {
            // NaN readings are not evidence of heat or load; the checks skip them.
            if state.temperature[i] > c.max_temperature_c && !self.unloaded[i] {
                self.unloaded[i] = true;
                self.stats.unloaded += 1;
                self.stop(StopReason::Overheated(ALL_JOINTS[i]), now, &heading);
            }
            if state.current[i] > c.max_current_a[i] {
                self.over_current[i] = self.over_current[i].saturating_add(1);
                if self.over_current[i] >= c.current_cycles {
                    self.stop(StopReason::Overcurrent(ALL_JOINTS[i]), now, &heading);
                }
            } else {
                self.over_current[i] = 0;
            }
        }
        if state.chest_button() {
            self.stop(StopReason::ChestButton, now, &heading);
        }
        if let Some(r) = self.requested.take() {
            self.stop(r, now, &heading);
        }

        let previous = self.last.unwrap_or(JointCommand::hold_measured(state));
        let mut target_stiffness = [c.stiffness; JOINT_COUNT];
        let mut out = JointCommand::hold(state, c.stiffness);
        match self.phase {
            SafetyPhase::Starting => {
                out.position = self.hold;
                let ramped = (0..JOINT_COUNT).all(|i| {
                    self.unloaded[i] || (previous.stiffness[i] - c.stiffness).abs() <= 1e-6
                });
                if ramped && self.last.is_some() {
                    self.phase = SafetyPhase::Running;
                    self.since = now;
                }
            }
            SafetyPhase::Running | SafetyPhase::Finishing | SafetyPhase::Finished => {}
            SafetyPhase::Stopping(r) => {
                out.position = self.hold;
                close_hands(&mut out, &previous, step_dt);
                if now.seconds_since(self.since) >= c.stop_hold_s as f64 {
                    self.phase = SafetyPhase::Retreating(r);
                    self.since = now;
                }
            }
            SafetyPhase::Retreating(r) | SafetyPhase::Stopped(r) => {
                // An arm first turns its roll, elbow and wrist to the safe posture where it is,
                // then swings down: a hand low in front of the body swung down with the roll
                // still inward sweeps through the thigh.
                let mut pitch_waits = [false; JOINT_COUNT];
                for arm in [Arm::Left, Arm::Right] {
                    let [pitch, rest @ ..] = arm.joints();
                    pitch_waits[pitch.index()] = rest.iter().any(|j| {
                        (previous.position[j.index()] - c.safe_posture[j.index()]).abs() > 1e-4
                    });
                }
                let mut arrived = true;
                for i in 0..JOINT_COUNT {
                    let from = previous.position[i];
                    out.position[i] = if pitch_waits[i] {
                        arrived = false;
                        from
                    } else if upper_body(i) {
                        let step = c.safe_speed.min(SPEED_LIMITS[i]) * step_dt;
                        let p = toward(from, c.safe_posture[i], step);
                        arrived &= (p - c.safe_posture[i]).abs() <= 1e-4;
                        p
                    } else {
                        self.hold[i]
                    };
                }
                close_hands(&mut out, &previous, step_dt);
                if arrived && matches!(self.phase, SafetyPhase::Retreating(_)) {
                    self.phase = SafetyPhase::Stopped(r);
                    self.since = now;
                }
            }
        }
        if self.phase.task_may_run() {
            self.stats.task_cycles += 1;
            let cmd = task.step(input);
            out.position = cmd.position;
            target_stiffness = cmd.stiffness;
            if task.done() {
                let since = *self.done_since.get_or_insert(now);
                if self.phase == SafetyPhase::Running
                    && now.seconds_since(since) >= c.done_hold_s as f64
                {
                    self.phase = SafetyPhase::Finishing;
                    self.since = now;
                }
            } else {
                self.done_since = None;
            }
            if matches!(self.phase, SafetyPhase::Finishing | SafetyPhase::Finished) {
                for (i, s) in target_stiffness.iter_mut().enumerate() {
                    if upper_body(i) {
                        *s = s.min(c.hold_stiffness);
                    }
                }
            }
        }
        // Stiffness: toward the target, never faster than the ramp; unloaded joints to 0.
        let rate = c.stiffness.max(1e-3) / c.ramp_s;
        let step = if self.last.is_some() {
            rate * step_dt
        } else {
            0.0
        };
        let mut settled = true;
        for i in 0..JOINT_COUNT {
            let want = if self.unloaded[i] {
                0.0
            } else if target_stiffness[i].is_finite() {
                target_stiffness[i].clamp(0.0, 1.0)
            } else {
                0.0
            };
            let from = if self.last.is_some() && !resync {
                previous.stiffness[i]
            } else {
                state.stiffness[i].clamp(0.0, 1.0)
            };
            let from = if from.is_finite() { from } else { 0.0 };
            out.stiffness[i] = toward(from, want, step);
            settled &= out.stiffness[i] == want;
        }
        if self.phase == SafetyPhase::Finishing && settled {
            self.phase = SafetyPhase::Finished;
            self.since = now;
        }
        self.last = Some(out);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{JointState, TOUCH_CHEST};
    use std::vec::Vec;

    /// A task that moves LShoulderPitch slowly and reports done after `done_after` steps.
    struct Reach {
        steps: u32,
        done_after: u32,
    }

    impl Controller for Reach {
        fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
            self.steps += 1;
            let mut c = JointCommand::hold(input.joints, 0.8);
            c.position[Joint::LShoulderPitch.index()] = 1.5 - 0.001 * self.steps as f32;
            c
        }
    }

    impl Task for Reach {
        fn done(&self) -> bool {
            self.steps >= self.done_after
        }
    }

    /// A body that follows its commands exactly; `poke` changes the state before each cycle.
    fn run(
        sup: &mut Supervisor,
        task: &mut Reach,
        cycles: u64,
        mut poke: impl FnMut(u64, &mut JointState),
    ) -> Vec<(JointCommand, SafetyPhase)> {
        let mut state = JointState::zeroed();
        state.position = SAFE_POSTURE;
        state.position[Joint::LShoulderPitch.index()] = 1.2;
        let mut previous = JointCommand::hold_measured(&state);
        let mut out = Vec::new();
        for k in 0..cycles {
            state.time = Instant::from_micros(k * 12_000);
            poke(k, &mut state);
            let input = FrameInput {
                now: state.time,
                joints: &state,
                stereo: None,
                previous: &previous,
            };
            previous = sup.step(&input, task);
            state.position = previous.position;
            state.stiffness = previous.stiffness;
            out.push((previous, sup.phase()));
        }
        out
    }

    fn max_stiffness_step(run: &[(JointCommand, SafetyPhase)]) -> f32 {
        run.windows(2)
            .flat_map(|w| {
                (0..JOINT_COUNT).map(move |i| (w[1].0.stiffness[i] - w[0].0.stiffness[i]).abs())
            })
            .fold(0.0, f32::max)
    }

    #[test]
    fn stiffness_ramps_up_over_about_a_second_holding_the_posture() {
        let mut sup = Supervisor::new(SafetyConfig::default()).unwrap();
        let mut task = Reach {
            steps: 0,
            done_after: u32::MAX,
        };
        let r = run(&mut sup, &mut task, 200, |_, _| {});
        assert!(
            r[0].0.stiffness[0] <= 0.0 + 1e-6,
            "starts at the measured 0"
        );
        let running = r
            .iter()
            .position(|(_, p)| *p == SafetyPhase::Running)
            .unwrap();
        let t = running as f32 * 0.012;
        assert!((0.75..1.1).contains(&t), "ramp took {t} s");
        // The posture is held while ramping: the task did not move the shoulder.
        let i = Joint::LShoulderPitch.index();
        assert!(r[..running].iter().all(|(c, _)| c.position[i] == 1.2));
        assert!(max_stiffness_step(&r) <= 0.8 * 0.012 + 1e-6);
        assert!(task.steps > 0);
    }

    #[test]
    fn a_done_task_ramps_down_to_the_hold_without_a_step() {
        let mut sup = Supervisor::new(SafetyConfig::default()).unwrap();
        let mut task = Reach {
            steps: 0,
            done_after: 50,
        };
        let r = run(&mut sup, &mut task, 400, |_, _| {});
        assert_eq!(sup.phase(), SafetyPhase::Finished);
        let last = r.last().unwrap().0;
        assert_eq!(last.stiffness[Joint::LShoulderPitch.index()], 0.5);
        assert_eq!(
            last.stiffness[Joint::LKneePitch.index()],
            0.8,
            "legs keep standing"
        );
        assert_eq!(
            last.stiffness[Joint::LHand.index()],
            0.8,
            "the hand keeps the object"
        );
        assert!(max_stiffness_step(&r) <= 0.8 * 0.012 + 1e-6);
    }

    #[test]
    fn the_chest_button_holds_then_retreats_to_the_safe_posture() {
        let mut sup = Supervisor::new(SafetyConfig::default()).unwrap();
        let mut task = Reach {
            steps: 0,
            done_after: u32::MAX,
        };
        let r = run(&mut sup, &mut task, 600, |k, s| {
            s.touch[TOUCH_CHEST] = if k == 150 { 1.0 } else { 0.0 };
        });
        let steps_at_press = task.steps;
        assert_eq!(r[150].1, SafetyPhase::Stopping(StopReason::ChestButton));
        assert_eq!(r[150].0.position, r[149].0.position, "holds at once");
        assert_eq!(task.steps, steps_at_press, "the task does not run again");
        assert_eq!(sup.phase(), SafetyPhase::Stopped(StopReason::ChestButton));
        let last = r.last().unwrap().0;
        for i in 0..JOINT_COUNT {
            if upper_body(i) {
                assert!((last.position[i] - SAFE_POSTURE[i]).abs() < 1e-4, "{i}");
            }
        }
        // The retreat keeps to the safe speed.
        let i = Joint::LShoulderPitch.index();
        for w in r[150..].windows(2) {
            assert!((w[1].0.position[i] - w[0].0.position[i]).abs() <= 0.5 * 0.012 + 1e-5);
        }
    }

    #[test]
    fn a_hot_joint_is_unloaded_and_the_task_stops() {
        let mut sup = Supervisor::new(SafetyConfig::default()).unwrap();
        let mut task = Reach {
            steps: 0,
            done_after: u32::MAX,
        };
        let j = Joint::LElbowRoll;
        let r = run(&mut sup, &mut task, 400, |k, s| {
            s.temperature = [40.0; JOINT_COUNT];
            if k >= 120 {
                s.temperature[j.index()] = 76.0;
            }
        });
        assert_eq!(r[120].1, SafetyPhase::Stopping(StopReason::Overheated(j)));
        assert!(sup.is_unloaded(j));
        assert_eq!(r.last().unwrap().0.stiffness[j.index()], 0.0);
        assert!(
            max_stiffness_step(&r) <= 0.8 * 0.012 + 1e-6,
            "unloading is a ramp too"
        );
        assert_eq!(sup.phase(), SafetyPhase::Stopped(StopReason::Overheated(j)));
    }

    #[test]
    fn a_sustained_overcurrent_stops_but_a_spike_does_not() {
        let mut sup = Supervisor::new(SafetyConfig::default()).unwrap();
        let mut task = Reach {
            steps: 0,
            done_after: u32::MAX,
        };
        let j = Joint::RShoulderPitch.index();
        let r = run(&mut sup, &mut task, 300, |k, s| {
            s.current = [0.2; JOINT_COUNT];
            if k == 100 || (200..210).contains(&k) {
                s.current[j] = 2.0;
            }
        });
        assert!(
            r[150].1 == SafetyPhase::Running,
            "a one-cycle spike is ridden out"
        );
        assert_eq!(
            r[202].1,
            SafetyPhase::Stopping(StopReason::Overcurrent(Joint::RShoulderPitch))
        );
    }

    #[test]
    fn short_gaps_resume_and_long_gaps_abort() {
        let cfg = SafetyConfig::default();
        let mut sup = Supervisor::new(cfg).unwrap();
        let mut task = Reach {
            steps: 0,
            done_after: u32::MAX,
        };
        // Cycles whose time jumps: 0.2 s at cycle 150 (resume), 1 s at 250 (abort).
        let mut offset = 0u64;
        let r = run(&mut sup, &mut task, 300, |k, s| {
            if k == 150 {
                offset += 200_000;
            }
            if k == 250 {
                offset += 1_000_000;
                s.stiffness = [0.0; JOINT_COUNT]; // the HAL went limp
            }
            s.time = s.time.add_micros(offset);
        });
        assert_eq!(r[150].1, SafetyPhase::Running);
        assert_eq!(sup.stats().gaps_ridden_out, 1);
        assert_eq!(r[250].1, SafetyPhase::Stopping(StopReason::LinkGap));
        assert!(
            r[250].0.stiffness[0] < 0.05,
            "ramps up again from the limp body"
        );
    }

    #[test]
    fn a_requested_stop_and_bad_configs() {
        let mut sup = Supervisor::new(SafetyConfig::default()).unwrap();
        let mut task = Reach {
            steps: 0,
            done_after: u32::MAX,
        };
        run(&mut sup, &mut task, 100, |_, _| {});
        sup.request_stop(StopReason::Requested);
        run(&mut sup, &mut task, 1, |_, _| {});
        assert_eq!(sup.phase(), SafetyPhase::Stopping(StopReason::Requested));

        let bad = |f: fn(&mut SafetyConfig)| {
            let mut c = SafetyConfig::default();
            f(&mut c);
            Supervisor::new(c).unwrap_err()
        };
        assert_eq!(bad(|c| c.stiffness = 1.5), SafetyConfigError::Stiffness);
        assert_eq!(
            bad(|c| c.hold_stiffness = 0.9),
            SafetyConfigError::Stiffness
        );
        assert_eq!(bad(|c| c.ramp_s = 0.0), SafetyConfigError::Time);
        assert_eq!(bad(|c| c.resume_gap_s = f32::NAN), SafetyConfigError::Time);
        assert_eq!(
            bad(|c| c.max_temperature_c = f32::NAN),
            SafetyConfigError::Limit
        );
        assert_eq!(bad(|c| c.max_current_a[3] = -1.0), SafetyConfigError::Limit);
        assert_eq!(bad(|c| c.safe_speed = 0.0), SafetyConfigError::Speed);
        assert_eq!(
            bad(|c| c.safe_posture[2] = 9.0),
            SafetyConfigError::Posture(Joint::LShoulderPitch)
        );
    }
}
