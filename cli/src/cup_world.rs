//! The cup world of a trial: hal-mock's physical [`CupWorld`] (the cup on its pedestal, finger
//! collisions, the grasp judged against the rules, the lift) installed into a simulated NAO.

use grab_core::geometry::Pose;
use grab_core::time::Instant;
use grab_hal_mock::grasp_world::{CupWorld, CupWorldConfig};
use grab_hal_mock::sim::SimNao;

use crate::cmd::CmdResult;

/// The mock's verdict on a trial.
#[derive(Clone, Debug)]
pub struct Verdict {
    /// Held and lifted, no collision (the mock's own judgement).
    pub success: bool,
    /// Finger contact episodes.
    pub collisions: u32,
    /// Commands outside the joint or speed limits, counted by the simulated robot.
    pub limit_violations: u64,
    /// When the cup was lifted.
    pub lifted_at: Option<Instant>,
    /// The mock's account (cup state, closes that missed, the last close's errors).
    pub account: String,
}

/// The installed world.
pub struct World {
    /// The mock's cup world (to look at or to move the cup).
    pub cup: CupWorld,
}

impl World {
    /// The verdict so far.
    pub fn verdict(&self, sim: &SimNao) -> Verdict {
        let o = self.cup.outcome();
        Verdict {
            success: self.cup.success(),
            collisions: o.collisions,
            limit_violations: sim.counters().limit_violations,
            lifted_at: o.lifted_at,
            account: format!(
                "cup {:?}; {} missed closes; last close {:?}; first collision {:?}",
                o.state, o.missed_closes, o.last_close_errors, o.first_collision
            ),
        }
    }
}

/// Put the cup at `cup_in_torso` (standing torso frame) on its pedestal in front of the sim's
/// NAO, with seeded clutter behind it.
pub fn install(sim: &SimNao, cup_in_torso: Pose, seed: u64) -> CmdResult<World> {
    let cup = CupWorld::new(CupWorldConfig {
        cup_in_torso,
        seed,
        ..CupWorldConfig::default()
    });
    cup.install(sim);
    Ok(World { cup })
}
