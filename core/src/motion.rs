//! Motion safety: every command that leaves the core passes [`limit_command`], so no joint is ever
//! told to go past its limits or faster than its speed limit, whatever the controller computed.

use crate::joints::{JOINT_COUNT, POSITION_LIMITS, SPEED_LIMITS};
use crate::robot::JointCommand;

/// What [`limit_command`] had to change.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LimitReport {
    /// Joints whose target was outside the position limits (or not finite).
    pub position_clamped: u32,
    /// Joints whose target moved faster than the speed limit allows.
    pub speed_clamped: u32,
}

impl LimitReport {
    /// Whether nothing had to be changed.
    pub fn is_clean(&self) -> bool {
        self.position_clamped == 0 && self.speed_clamped == 0
    }
}

/// Clamp `wanted` to the joint limits and to what the speed limits allow from `previous` within
/// `dt_s` seconds, in place. Non-finite targets keep the previous target. Stiffness is clamped to 0..1.
///
/// `previous` must itself be within limits (it is, if it came out of this function).
///
/// ```
/// use grab_core::motion::limit_command;
/// use grab_core::robot::JointCommand;
/// use grab_core::joints::Joint;
/// let prev = JointCommand::zeroed();
/// let mut cmd = JointCommand::zeroed();
/// cmd.position[Joint::HeadYaw as usize] = 1.0; // 1 rad in 12 ms is far too fast
/// let report = limit_command(&prev, &mut cmd, 0.012);
/// assert_eq!(report.speed_clamped, 1);
/// assert!((cmd.position[0] - 8.26 * 0.012).abs() < 1e-6);
/// ```
pub fn limit_command(previous: &JointCommand, wanted: &mut JointCommand, dt_s: f32) -> LimitReport {
    let dt = if dt_s.is_finite() && dt_s > 0.0 {
        dt_s
    } else {
        0.0
    };
    let mut report = LimitReport::default();
    for i in 0..JOINT_COUNT {
        let (lo, hi) = POSITION_LIMITS[i];
        let mut p = wanted.position[i];
        if !p.is_finite() {
            p = previous.position[i];
            report.position_clamped += 1;
        } else if p < lo || p > hi {
            p = p.clamp(lo, hi);
            report.position_clamped += 1;
        }
        let step = SPEED_LIMITS[i] * dt;
        let prev = previous.position[i].clamp(lo, hi);
        if p > prev + step {
            p = prev + step;
            report.speed_clamped += 1;
        } else if p < prev - step {
            p = prev - step;
            report.speed_clamped += 1;
        }
        wanted.position[i] = p.clamp(lo, hi);
        let s = wanted.stiffness[i];
        wanted.stiffness[i] = if s.is_finite() {
            s.clamp(0.0, 1.0)
        } else {
            0.0
        };
    }
    report
}

/// Move `current` toward `target` by at most `max_step` (both scalars), exactly reaching it when close.
pub fn step_toward(current: f32, target: f32, max_step: f32) -> f32 {
    let d = target - current;
    if d.abs() <= max_step {
        target
    } else {
        current + max_step.copysign(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn limited_commands_respect_limits_and_speeds(
            targets in proptest::array::uniform25(-10.0f32..10.0),
            dt in 0.0f32..0.1,
        ) {
            let prev = JointCommand { position: [0.0; JOINT_COUNT], stiffness: [1.0; JOINT_COUNT] };
            let mut prev = prev;
            // Start from a valid posture.
            let _ = limit_command(&JointCommand::zeroed(), &mut prev, 1000.0);
            let mut cmd = JointCommand { position: targets, stiffness: [2.0; JOINT_COUNT] };
            let _ = limit_command(&prev, &mut cmd, dt);
            prop_assert!(cmd.is_within_limits());
            for i in 0..JOINT_COUNT {
                prop_assert!((cmd.position[i] - prev.position[i]).abs() <= SPEED_LIMITS[i] * dt + 1e-5);
            }
        }
    }

    #[test]
    fn nan_keeps_previous() {
        let mut prev = JointCommand::zeroed();
        for i in 0..JOINT_COUNT {
            prev.position[i] = 0.0f32.clamp(POSITION_LIMITS[i].0, POSITION_LIMITS[i].1);
        }
        let mut cmd = prev;
        cmd.position[3] = f32::NAN;
        cmd.stiffness[3] = f32::NAN;
        let r = limit_command(&prev, &mut cmd, 0.01);
        assert_eq!(r.position_clamped, 1);
        assert_eq!(cmd.position[3], 0.0);
        assert_eq!(cmd.stiffness[3], 0.0);
    }

    #[test]
    fn step_toward_reaches() {
        assert_eq!(step_toward(0.0, 1.0, 0.3), 0.3);
        assert_eq!(step_toward(0.9, 1.0, 0.3), 1.0);
        assert_eq!(step_toward(0.0, -1.0, 0.3), -0.3);
    }
}
