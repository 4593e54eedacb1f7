//! Grasp motion planning: collision geometry, the bounded open list, and Bezier trajectories.
#![forbid(unsafe_code)]

pub mod astar;
pub mod collision;
pub mod open_list;
pub mod spline;
pub mod trajectory;
