//! The trajectory planner of cbrc: swing-free, tension-safe, minimum-time drum-angle
//! trajectories for a cable-based robotic crane with variable-radius drums, and the
//! baselines it is compared with.
//!
//! - [`model`]: the crane as the planner sees it (kinematics, limits, swing modes).
//! - [`dynamics`]: the nonlinear reference model of swing and tensions (the check).
//! - [`discretize`]: exact discretization of a swing mode (first-order hold).
//! - [`trajectory`]: knots on a uniform grid with piecewise-constant jerk.
//! - [`baseline`]: time-optimal (rsruckig) and ZV/ZVD-shaped moves.
//! - [`evaluate`]: a trajectory through the nonlinear model: swing, residual, tensions.
//! - [`planner`]: the QP planner (clarabel), minimum-time search, SCP.
//! - [`params`]: modes and tunable parameters.
//! - [`plant_eval`]: plans run on the plant simulator (`cbrc_model::plant`).
//! - [`bench`]: the fixed benchmark set of moves and its statistics.
//! - [`error`]: every failure as a value.

pub mod baseline;
pub mod bench;
pub mod discretize;
pub mod dynamics;
pub mod error;
pub mod evaluate;
pub mod model;
pub mod params;
pub mod planner;
pub mod plant_eval;
pub(crate) mod qp;
pub mod trajectory;

pub use error::PlannerError;
pub use params::{PlanMode, PlannerParams};
pub use planner::{Baselines, CraneState, Plan, PlanRequest, Planner};
