//! The simulated body: joints that follow commands within the NAO's limits.

use grab_core::joints::{JOINT_COUNT, POSITION_LIMITS, SPEED_LIMITS};
use grab_core::robot::{JointCommand, JointState};
use grab_core::time::Instant;

use crate::rng::Rng;

/// A stiffness below which a joint no longer follows its command (the robot is limp).
pub const LIMP_STIFFNESS: f32 = 0.05;

/// The standing posture the simulation starts in (arms hanging at the sides, hands closed).
pub fn initial_posture() -> [f32; JOINT_COUNT] {
    let mut p = [0.0f32; JOINT_COUNT];
    // Arms down along the body, slightly bent.
    p[2] = 1.5; // LShoulderPitch
    p[3] = 0.15; // LShoulderRoll
    p[4] = -1.2; // LElbowYaw
    p[5] = -0.5; // LElbowRoll
    p[18] = 1.5; // RShoulderPitch
    p[19] = -0.15; // RShoulderRoll
    p[20] = 1.2; // RElbowYaw
    p[21] = 0.5; // RElbowRoll
                 // Legs in a stand.
    p[9] = -0.4; // LHipPitch
    p[10] = 0.8; // LKneePitch
    p[11] = -0.4; // LAnklePitch
    p[14] = -0.4;
    p[15] = 0.8;
    p[16] = -0.4;
    p
}

/// The joints of the simulated NAO.
#[derive(Clone, Debug)]
pub struct Body {
    /// True positions.
    pub position: [f32; JOINT_COUNT],
    /// The last commanded positions (targets).
    pub target: [f32; JOINT_COUNT],
    /// Commanded stiffness.
    pub stiffness: [f32; JOINT_COUNT],
    /// Joint velocities over the last step, rad/s.
    pub velocity: [f32; JOINT_COUNT],
    /// Motor temperatures, °C.
    pub temperature: [f32; JOINT_COUNT],
    /// Encoder noise (standard deviation, rad) added to measured positions.
    pub encoder_noise: f32,
}

impl Body {
    /// A body standing in [`initial_posture`] with zero stiffness.
    pub fn new() -> Self {
        let p = initial_posture();
        Body {
            position: p,
            target: p,
            stiffness: [0.0; JOINT_COUNT],
            velocity: [0.0; JOINT_COUNT],
            temperature: [32.0; JOINT_COUNT],
            encoder_noise: 0.0005,
        }
    }

    /// Take a command: targets are clamped to the joint limits (as the robot's firmware does).
    pub fn command(&mut self, cmd: &JointCommand) {
        for i in 0..JOINT_COUNT {
            let (lo, hi) = POSITION_LIMITS[i];
            let p = cmd.position[i];
            if p.is_finite() {
                self.target[i] = p.clamp(lo, hi);
            }
            let s = cmd.stiffness[i];
            self.stiffness[i] = if s.is_finite() {
                s.clamp(0.0, 1.0)
            } else {
                0.0
            };
        }
    }

    /// Advance `dt_s` seconds: each stiff joint moves toward its target at most at its speed limit.
    pub fn step(&mut self, dt_s: f32) {
        for i in 0..JOINT_COUNT {
            let before = self.position[i];
            if self.stiffness[i] >= LIMP_STIFFNESS {
                let max = SPEED_LIMITS[i] * dt_s;
                let d = (self.target[i] - before).clamp(-max, max);
                let (lo, hi) = POSITION_LIMITS[i];
                self.position[i] = (before + d).clamp(lo, hi);
            }
            self.velocity[i] = if dt_s > 0.0 {
                (self.position[i] - before) / dt_s
            } else {
                0.0
            };
            // Slow first-order heating with stiffness and load, cooling toward 30 °C.
            let heat = 0.02 * self.stiffness[i] + 0.005 * self.velocity[i].abs();
            self.temperature[i] += dt_s * (heat - 0.001 * (self.temperature[i] - 30.0));
        }
    }

    /// What the robot would report at `time`, with encoder noise from `rng`.
    pub fn measure(&self, time: Instant, rng: &mut Rng) -> JointState {
        let mut s = JointState::zeroed();
        s.time = time;
        for i in 0..JOINT_COUNT {
            let (lo, hi) = POSITION_LIMITS[i];
            let noise = (rng.normal() as f32) * self.encoder_noise;
            s.position[i] = (self.position[i] + noise).clamp(lo, hi);
            s.stiffness[i] = self.stiffness[i];
            s.temperature[i] = self.temperature[i];
            s.current[i] = 0.05 + 0.1 * self.stiffness[i] + 0.02 * self.velocity[i].abs();
        }
        s
    }
}

impl Default for Body {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_within_speed_and_limits() {
        let mut b = Body::new();
        let mut cmd = JointCommand::zeroed();
        cmd.position = [100.0; JOINT_COUNT];
        cmd.stiffness = [1.0; JOINT_COUNT];
        b.command(&cmd);
        let before = b.position;
        b.step(0.012);
        for i in 0..JOINT_COUNT {
            assert!(b.position[i] - before[i] <= SPEED_LIMITS[i] * 0.012 + 1e-6);
            assert!(b.position[i] <= POSITION_LIMITS[i].1);
        }
        for _ in 0..1000 {
            b.step(0.012);
        }
        for i in 0..JOINT_COUNT {
            assert_eq!(b.position[i], POSITION_LIMITS[i].1);
        }
    }

    #[test]
    fn hand_takes_about_point_seven_seconds() {
        let mut b = Body::new();
        let mut cmd = JointCommand::zeroed();
        cmd.position = b.position;
        cmd.position[23] = 1.0;
        cmd.stiffness = [1.0; JOINT_COUNT];
        b.command(&cmd);
        let mut steps = 0;
        while b.position[23] < 1.0 {
            b.step(0.012);
            steps += 1;
        }
        let t = steps as f32 * 0.012;
        assert!((0.65..0.75).contains(&t), "{t}");
    }

    #[test]
    fn limp_joints_do_not_move() {
        let mut b = Body::new();
        let mut cmd = JointCommand::zeroed();
        cmd.position = [1.0; JOINT_COUNT];
        b.command(&cmd);
        let before = b.position;
        b.step(0.1);
        assert_eq!(before, b.position);
    }
}
