//! The trajectory planner: clarabel QP for swing-free, tension-safe,
//! minimum-time drum-angle trajectories, and its baselines.
//!
//! Not built yet: the [planner] issue fills this crate. Nothing here pretends
//! to work.
