//! The hardware abstraction layer: backends (simulated crane, serial MCU),
//! the safety supervisor and the control loop.
//!
//! Not built yet: the [stack] and [hardware] issues fill this crate. Nothing
//! here pretends to work.
