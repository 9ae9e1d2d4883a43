//! The SparkFun OpenScale board's serial output (firmware 1.2, NOTES.md): a banner ending in
//! `Readings:`, then one line per reading, `millis,weight,unit,[raw,]localC,remoteC,` with CRLF,
//! every field comma-terminated, units `lbs` or `kg`.

/// Standard gravity (m/s²): the board reports mass; the emulated board is calibrated in kg or lbs.
pub const G_M_S2: f64 = 9.80665;
/// Pounds per kilogram.
pub const LBS_PER_KG: f64 = 2.204_622_621_8;

/// The unit the board prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    Kg,
    Lbs,
}

impl Unit {
    /// The text on the wire.
    pub fn name(self) -> &'static str {
        match self {
            Unit::Kg => "kg",
            Unit::Lbs => "lbs",
        }
    }
}

/// The banner the board prints after reset.
pub fn banner(unit: Unit) -> String {
    format!(
        "\r\nSerial Load Cell Converter version 1.2\r\nBy SparkFun Electronics\r\nNo remote sensor found\r\n\
         System scale: -7050.00\r\nSystem zero: 8421804\r\nUnits: {}\r\nReadings:\r\n",
        unit.name()
    )
}

/// One reading line: `weight` in the board's unit, a tension `tension_n` shown as mass.
pub fn line(millis: u64, tension_n: f64, unit: Unit, raw: Option<i64>, local_c: f64) -> String {
    let kg = tension_n / G_M_S2;
    let w = match unit {
        Unit::Kg => kg,
        Unit::Lbs => kg * LBS_PER_KG,
    };
    match raw {
        Some(r) => format!("{millis},{w:.3},{},{r},{local_c:.2},0.00,\r\n", unit.name()),
        None => format!("{millis},{w:.3},{},{local_c:.2},0.00,\r\n", unit.name()),
    }
}

/// What the board prints when it receives `x` (its menu); it stops streaming.
pub const MENU: &str = "\r\n\r\nSystem Configuration\r\n1) Tare scale to zero [8421804]\r\n\
2) Calibrate scale [-7050.00]\r\n3) Timestamp [On]\r\n4) Set report rate [80]\r\nx) Exit\r\n>";
