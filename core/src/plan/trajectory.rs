//! The trajectory-following motion engine: a Bezier path sampled at the motion rate, each sample
//! turned into arm joints by inverse kinematics, with the path's speed lowered wherever a joint
//! would exceed its speed limit.

use glam::Vec3;

use super::spline::{BezierPath, Waypoint};
use crate::joints::Arm;

/// Inverse kinematics as the motion engine needs it: palm point and lower-arm direction (torso
/// frame) to the five arm joints, preferring the solution nearest `near`, within joint limits.
pub trait ArmSolver {
    /// Joints (ShoulderPitch, ShoulderRoll, ElbowYaw, ElbowRoll, WristYaw), or `None` if unreachable.
    fn solve(&self, arm: Arm, target: &Waypoint, near: &[f32; 5]) -> Option<[f32; 5]>;
}

/// Limits of a trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionLimits {
    /// Largest palm speed, m/s.
    pub max_palm_speed: f32,
    /// Largest joint speed as a fraction of each joint's speed limit.
    pub speed_fraction: f32,
    /// Motion period, s (LoLA: 0.012).
    pub dt: f32,
    /// Largest jump of a position joint, rad, that the follower closes by moving the joints
    /// toward the new solution at their speed limits while the path waits (see
    /// [`TrajectoryFollower::step`]); a larger jump stalls.
    pub max_catch_up: f32,
}

impl Default for MotionLimits {
    /// 0.15 m/s, 50 % of the joint speed limits, 12 ms, catch-up jumps of up to 0.15 rad.
    fn default() -> Self {
        MotionLimits {
            max_palm_speed: 0.15,
            speed_fraction: 0.5,
            dt: 0.012,
            max_catch_up: 0.15,
        }
    }
}

/// Why a trajectory step failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrajectoryError {
    /// No inverse-kinematics solution at path parameter `u`.
    Unreachable {
        /// Where on the path.
        u: f32,
    },
    /// The path could not advance within the joint speed limits (a singular or folded pose).
    Stalled {
        /// Where on the path.
        u: f32,
    },
}

/// Follows a path one motion period at a time.
///
/// ```
/// use grab_core::plan::spline::{BezierPath, Waypoint};
/// use grab_core::plan::trajectory::{ArmSolver, MotionLimits, TrajectoryFollower};
/// use grab_core::joints::Arm;
/// use glam::Vec3;
/// /// A toy arm whose "joints" are the palm coordinates (enough to show the follower).
/// struct Toy;
/// impl ArmSolver for Toy {
///     fn solve(&self, _: Arm, t: &Waypoint, _: &[f32; 5]) -> Option<[f32; 5]> {
///         Some([t.reference.x, t.reference.y, t.reference.z, 0.0, 0.0])
///     }
/// }
/// let wp = |x| Waypoint { reference: Vec3::new(x, 0.0, 0.0), dir: Vec3::X };
/// let path: BezierPath<4> = BezierPath::from_waypoints(&[wp(0.0), wp(0.1)]).unwrap();
/// let mut f = TrajectoryFollower::new(Arm::Left, MotionLimits::default(), [0.0; 5]);
/// let mut steps = 0;
/// while !f.is_done(&path) {
///     f.step(&path, &Toy).unwrap();
///     steps += 1;
/// }
/// assert!((f.joints()[0] - 0.1).abs() < 1e-6);
/// assert!(steps as f32 * 0.012 >= 0.1 / 0.15); // never faster than 0.15 m/s
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectoryFollower {
    arm: Arm,
    limits: MotionLimits,
    u: f32,
    joints: [f32; 5],
    /// Catch-up steps in a row (see [`TrajectoryFollower::step`]).
    catch_up_steps: u16,
}

/// Most catch-up steps in a row before the follower gives up: a jump of
/// [`MotionLimits::max_catch_up`] takes a few steps at NAO's joint speeds, so more means the
/// solution it chases keeps moving away.
const MAX_CATCH_UP_STEPS: u16 = 32;

impl TrajectoryFollower {
    /// Start at the beginning of a path with the arm at `joints`.
    pub fn new(arm: Arm, limits: MotionLimits, joints: [f32; 5]) -> Self {
        TrajectoryFollower {
            arm,
            limits,
            u: 0.0,
            joints,
            catch_up_steps: 0,
        }
    }

    /// Where on the path (knot parameter).
    pub fn u(&self) -> f32 {
        self.u
    }

    /// The joints of the last step.
    pub fn joints(&self) -> [f32; 5] {
        self.joints
    }

    /// Whether the end of `path` has been reached.
    pub fn is_done<const N: usize>(&self, path: &BezierPath<N>) -> bool {
        self.u >= path.total()
    }

    /// Override the WristYaw of the last step (WristYaw moves neither palm nor direction, so a
    /// caller may steer it by its own plan).
    pub fn set_wrist_yaw(&mut self, wrist_yaw: f32) {
        if wrist_yaw.is_finite() {
            self.joints[4] = wrist_yaw;
        }
    }

    /// Continue on a new path (after re-planning) from its start, keeping the current joints.
    pub fn restart(&mut self) {
        self.u = 0.0;
        self.catch_up_steps = 0;
    }

    /// Advance one motion period and return the joints to command.
    ///
    /// The step along the path shrinks until every joint stays within its speed limit. Where
    /// the solution nearest the current joints jumps instead (an arm held at a joint limit is
    /// solved only approximately, and that solution can change abruptly along the path), no
    /// step is small enough: if the jump is at most [`MotionLimits::max_catch_up`], the
    /// joints move toward the solution of the smallest step at their speed limits while the
    /// path waits, and the path goes on once they have reached it. A larger jump, or one that
    /// is not closed within a few steps, is [`TrajectoryError::Stalled`].
    pub fn step<const N: usize, S: ArmSolver>(
        &mut self,
        path: &BezierPath<N>,
        solver: &S,
    ) -> Result<[f32; 5], TrajectoryError> {
        if self.is_done(path) {
            return Ok(self.joints);
        }
        let (here, rate) = path.eval(self.u);
        let max_step = self.limits.max_palm_speed * self.limits.dt;
        // First guess from the palm's rate; where it is near zero (the path starts and ends at
        // rest) a generous guess that the cheap palm check below halves to size.
        let floor = (path.total() * 1e-4).max(1e-7);
        let mut du = if rate.length() * path.total() > max_step {
            (max_step / rate.length()).max(floor)
        } else {
            path.total()
        };
        let speed_limits = self
            .arm
            .joints()
            .map(|j| j.max_speed() * self.limits.speed_fraction * self.limits.dt);
        let mut solves = 0;
        // The last solution tried and where: the catch-up target if no step fits.
        let mut smallest: Option<(f32, [f32; 5])> = None;
        for _ in 0..48 {
            let u_next = (self.u + du).min(path.total());
            let (target, _) = path.eval(u_next);
            // The palm's step is checked first (no IK needed), then the joints' speeds on the
            // actual step; either shrinks the step.
            if (target.reference - here.reference).length() > max_step * 1.0001 && du > floor {
                du *= 0.5;
                continue;
            }
            let q = solver
                .solve(self.arm, &target, &self.joints)
                .ok_or(TrajectoryError::Unreachable { u: u_next })?;
            // The four position joints must follow the path within their limits; WristYaw only turns
            // the hand about the forearm (it moves neither palm nor direction), so it heads for its
            // target at its own speed limit instead of holding the path back (the paper handles the
            // wrist after the other four).
            let mut worst = 0.0f32;
            for k in 0..4 {
                worst = worst.max((q[k] - self.joints[k]).abs() / speed_limits[k]);
            }
            if worst <= 1.0 {
                let mut q = q;
                q[4] = crate::motion::step_toward(self.joints[4], q[4], speed_limits[4]);
                self.u = u_next;
                self.joints = q;
                self.catch_up_steps = 0;
                return Ok(q);
            }
            smallest = Some((u_next, q));
            solves += 1;
            if solves >= 12 || du <= floor {
                break;
            }
            // Joint motion is about proportional to the step: aim a little inside the limit.
            du *= (0.9 / worst).clamp(0.05, 0.5);
        }
        match smallest {
            Some((u_next, q))
                if self.catch_up_steps < MAX_CATCH_UP_STEPS
                    && super::realise::max_jump(&q, &self.joints) <= self.limits.max_catch_up =>
            {
                let mut next = q;
                for k in 0..5 {
                    next[k] = crate::motion::step_toward(self.joints[k], q[k], speed_limits[k]);
                }
                if (0..4).all(|k| next[k] == q[k]) {
                    self.u = u_next;
                }
                self.joints = next;
                self.catch_up_steps += 1;
                Ok(next)
            }
            _ => Err(TrajectoryError::Stalled { u: self.u }),
        }
    }
}

/// The palm speed between two samples (for checks and figures).
pub fn palm_speed(a: Vec3, b: Vec3, dt: f32) -> f32 {
    (b - a).length() / dt
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A toy arm whose ShoulderPitch is the palm's x; ShoulderRoll is `roll(x, near)`.
    struct Jumpy<F: Fn(f32, f32) -> f32>(F);
    impl<F: Fn(f32, f32) -> f32> ArmSolver for Jumpy<F> {
        fn solve(&self, _: Arm, t: &Waypoint, near: &[f32; 5]) -> Option<[f32; 5]> {
            Some([
                t.reference.x,
                (self.0)(t.reference.x, near[1]),
                0.0,
                0.0,
                0.0,
            ])
        }
    }

    fn line() -> BezierPath<4> {
        let wp = |x| Waypoint {
            reference: Vec3::new(x, 0.0, 0.0),
            dir: Vec3::X,
        };
        BezierPath::from_waypoints(&[wp(0.0), wp(0.1)]).unwrap()
    }

    /// Follow to the end (or the first error), checking every step's joint speeds.
    fn follow<S: ArmSolver>(solver: &S) -> Result<(usize, [f32; 5]), TrajectoryError> {
        let limits = MotionLimits::default();
        let path = line();
        let mut f = TrajectoryFollower::new(Arm::Left, limits, [0.0; 5]);
        let mut prev = f.joints();
        for steps in 1..1000 {
            let q = f.step(&path, solver)?;
            for (k, j) in Arm::Left.joints().iter().enumerate() {
                let lim = j.max_speed() * limits.speed_fraction * limits.dt;
                assert!((q[k] - prev[k]).abs() <= lim * 1.0001, "joint {k} too fast");
            }
            prev = q;
            if f.is_done(&path) {
                return Ok((steps, q));
            }
        }
        panic!("never done");
    }

    #[test]
    fn a_small_jump_of_the_solution_is_caught_up_with() {
        // ShoulderRoll jumps by 0.1 rad at x = 0.05: no step along the path is small enough.
        let solver = Jumpy(|x, _| if x < 0.05 { 0.0 } else { 0.1 });
        let (steps, end) = follow(&solver).unwrap();
        assert!((end[0] - 0.1).abs() < 1e-6 && end[1] == 0.1);
        // The path waits a few steps while the joint moves.
        let smooth = follow(&Jumpy(|_, _| 0.0)).unwrap().0;
        assert!(steps > smooth && steps < smooth + 8, "{steps} vs {smooth}");
    }

    #[test]
    fn a_large_jump_stalls() {
        let solver = Jumpy(|x, _| if x < 0.05 { 0.0 } else { 0.3 });
        let e = follow(&solver).unwrap_err();
        assert!(
            matches!(e, TrajectoryError::Stalled { u } if u > 0.0),
            "{e:?}"
        );
    }

    #[test]
    fn a_solution_that_runs_away_stalls() {
        // Past x = 0.05 the solution is always 0.1 rad beyond the joints: never caught up with.
        let solver = Jumpy(|x, near| if x < 0.05 { 0.0 } else { near + 0.1 });
        let e = follow(&solver).unwrap_err();
        assert!(matches!(e, TrajectoryError::Stalled { .. }), "{e:?}");
    }

    #[test]
    fn no_catch_up_when_it_is_off() {
        let limits = MotionLimits {
            max_catch_up: 0.0,
            ..MotionLimits::default()
        };
        let path = line();
        let solver = Jumpy(|x, _| if x < 0.05 { 0.0 } else { 0.1 });
        let mut f = TrajectoryFollower::new(Arm::Left, limits, [0.0; 5]);
        let e = loop {
            match f.step(&path, &solver) {
                Ok(_) => assert!(!f.is_done(&path)),
                Err(e) => break e,
            }
        };
        assert!(matches!(e, TrajectoryError::Stalled { .. }));
    }
}
