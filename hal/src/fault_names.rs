//! Names of fault bits, for the lines people read: the HAL's (`cbrc_shm_schema::fault`, as in
//! `hal/status`) and the MCU's latched ones (`cbrc_mcu_proto::msg::faults`, as in its `Status`).
//! Both are [`std::fmt::Display`] values that format without allocating, so the control loop
//! can print them on its rare stderr lines; `format!("{}", hal_fault_names(bits))` gives a
//! `String` elsewhere.

use cbrc_mcu_proto::msg::faults as mcu;
use cbrc_shm_schema::fault;
use std::fmt;

/// The HAL fault bits with their names, in bit order.
pub const HAL_FAULTS: [(u64, &str); 9] = [
    (fault::SLACK_CABLE, "SLACK_CABLE"),
    (fault::OVER_TENSION, "OVER_TENSION"),
    (fault::OUTSIDE_WORKSPACE, "OUTSIDE_WORKSPACE"),
    (fault::STEP_LOSS, "STEP_LOSS"),
    (fault::MCU_LINK, "MCU_LINK"),
    (fault::LOAD_CELL_LINK, "LOAD_CELL_LINK"),
    (fault::OVERRUN_STREAK, "OVERRUN_STREAK"),
    (fault::PLANNER_LOST, "PLANNER_LOST"),
    (fault::POSITION_UNVERIFIED, "POSITION_UNVERIFIED"),
];

/// The MCU's latched fault bits (`Status.faults`) with their names, in bit order.
pub const MCU_FAULTS: [(u8, &str); 5] = [
    (mcu::WATCHDOG, "WATCHDOG"),
    (mcu::ESTOP, "ESTOP"),
    (mcu::RX_OVERFLOW, "RX_OVERFLOW"),
    (mcu::STEP_LATE, "STEP_LATE"),
    (mcu::OVERRUN, "OVERRUN"),
];

/// HAL fault bits as names joined by `|` (`MCU_LINK|LOAD_CELL_LINK`), `none` for 0, unknown
/// bits as hex (`0x100`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HalFaultNames(pub u64);

/// MCU fault bits as names joined by `|`, `none` for 0, unknown bits as hex.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct McuFaultNames(pub u8);

/// The names of HAL fault bits (`cbrc_shm_schema::fault`, `HalStatus::faults`).
pub fn hal_fault_names(bits: u64) -> HalFaultNames {
    HalFaultNames(bits)
}

/// The names of the MCU's latched fault bits (`Status.faults`).
pub fn mcu_fault_names(bits: u8) -> McuFaultNames {
    McuFaultNames(bits)
}

fn write_names(f: &mut fmt::Formatter<'_>, bits: u64, table: impl Iterator<Item = (u64, &'static str)>) -> fmt::Result {
    if bits == 0 {
        return f.write_str("none");
    }
    let mut rest = bits;
    let mut first = true;
    for (bit, name) in table {
        if bits & bit != 0 {
            if !first {
                f.write_str("|")?;
            }
            f.write_str(name)?;
            first = false;
            rest &= !bit;
        }
    }
    if rest != 0 {
        if !first {
            f.write_str("|")?;
        }
        write!(f, "{rest:#x}")?;
    }
    Ok(())
}

impl fmt::Display for HalFaultNames {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_names(f, self.0, HAL_FAULTS.iter().copied())
    }
}

impl fmt::Display for McuFaultNames {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_names(f, self.0 as u64, MCU_FAULTS.iter().map(|&(b, n)| (b as u64, n)))
    }
}

/// The name of an MCU reject reason code (`Rejected.reason`), `unknown` for others.
pub fn reject_reason_name(code: u8) -> &'static str {
    use cbrc_mcu_proto::msg::RejectReason::*;
    match cbrc_mcu_proto::msg::RejectReason::from_code(code) {
        Some(QueueFull) => "QueueFull",
        Some(BadAxis) => "BadAxis",
        Some(NotEnabled) => "NotEnabled",
        Some(FaultLatched) => "FaultLatched",
        Some(UnknownCommand) => "UnknownCommand",
        Some(BadLength) => "BadLength",
        Some(BadArgument) => "BadArgument",
        Some(Busy) => "Busy",
        None => "unknown",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_bits_are_named() {
        assert_eq!(hal_fault_names(0).to_string(), "none");
        assert_eq!(hal_fault_names(0x30).to_string(), "MCU_LINK|LOAD_CELL_LINK");
        assert_eq!(hal_fault_names(0x1).to_string(), "SLACK_CABLE");
        assert_eq!(hal_fault_names(0x101).to_string(), "SLACK_CABLE|POSITION_UNVERIFIED");
        assert_eq!(hal_fault_names(0x201).to_string(), "SLACK_CABLE|0x200");
        assert_eq!(mcu_fault_names(mcu::WATCHDOG | mcu::OVERRUN).to_string(), "WATCHDOG|OVERRUN");
        assert_eq!(mcu_fault_names(0x40).to_string(), "0x40");
        assert_eq!(reject_reason_name(4), "FaultLatched");
        assert_eq!(reject_reason_name(99), "unknown");
        // Every HAL bit is in the table once.
        assert_eq!(HAL_FAULTS.iter().fold(0, |a, (b, _)| a | b), 0x1ff);
    }
}
