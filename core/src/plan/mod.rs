//! Grasp motion planning: collision geometry, the bounded open list and A*, realisable waypoints,
//! Bezier trajectories, and the per-frame re-planning session that ties them together.
#![forbid(unsafe_code)]

pub mod astar;
pub mod collision;
pub mod open_list;
pub mod realise;
pub mod session;
pub mod spline;
pub mod trajectory;
