//! The state estimator of cbrc: fuses stepper step counts with load-cell tensions (DESIGN.md
//! §3.8, §4). The library is pure and deterministic (no clock, no I/O, no allocation per
//! update), so the same code runs online in the `cbrc-estimator` process and in replay.
//!
//! - [`filter`]: the [`filter::Estimator`] (an EKF with window-averaged tension measurements,
//!   late/out-of-order samples, gating, missing-cell fallback, step-loss detection).
//! - [`model`]: parameters, state vector, process and measurement models.
//! - [`observability`]: which states a load-cell placement observes (linearized Gramian).
//! - [`stream`]: the filter on `hal/steps` and `hal/tension` messages, in a processing order
//!   fixed by the messages (not their arrival): what the process and `cbrc replay` both run.
//! - [`eval`]: scenarios against the plant simulator in lockstep (`cbrc eval estimator`) and
//!   the speed benchmark.
//! - [`kin`], [`dual`]: the kinematics tables and forward-mode derivatives the model uses.

// Index loops over fixed-size state vectors read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod dual;
pub mod eval;
pub mod filter;
pub mod kin;
pub mod model;
pub mod observability;
pub mod stream;
