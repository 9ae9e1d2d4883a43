//! The hardware abstraction layer of cbrc: what the `cbrc-hal` process runs.
//!
//! - [`fault_names`]: the names of the HAL's and the MCU's fault bits, for stderr and `cbrc status`.
//! - [`lifecycle`]: the HAL's states and the rules between them (DESIGN.md §4 "Safety").
//! - [`interp`]: the planner's knots turned into drum angles at any instant.
//! - [`stop`]: bringing moving axes to rest within the jerk and acceleration limits.
//! - [`timing`]: absolute-deadline sleeps and the loop's period statistics.
//! - [`mcu_io`]: the serial I/O thread of the MCU link (port, protocol, reconnects).
//! - [`openscale`]: the OpenScale load-cell reader (banner, CSV lines, calibration).
//! - [`serial_backend`]: the MCU over a serial port and the OpenScale boards behind the HAL.
//! - [`ports`]: the serial ports with their USB vendor and product (`cbrc ports`).
//! - [`sim_backend`]: the simulated crane behind the HAL.
//! - [`process`]: the `cbrc-hal` process: ports, the control loop, commands, faults.
//!
//! Everything here that the control loop calls is allocation-free and non-blocking
//! (except the deadline sleep itself, which is the loop's clock).

pub mod control;
pub mod fault_names;
pub mod interp;
pub mod lifecycle;
pub mod mcu_io;
pub mod openscale;
pub mod ports;
pub mod process;
pub mod serial_backend;
pub mod sim_backend;
pub mod stop;
pub mod timing;
