//! The state estimator: fuses stepper step counts with load-cell tension.
//!
//! Not built yet: the [estimator] issue fills this crate. Nothing here
//! pretends to work.
