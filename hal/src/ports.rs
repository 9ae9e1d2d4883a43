//! Serial ports of this machine, with USB vendor and product where the port is USB (for
//! `cbrc ports`): which one is the UNO, which the OpenScale board.

/// One serial port.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortInfo {
    pub path: String,
    /// "usb", "pci", "bluetooth" or "unknown".
    pub kind: &'static str,
    pub vid: Option<u16>,
    pub pid: Option<u16>,
    pub manufacturer: Option<String>,
    pub product: Option<String>,
    pub serial_number: Option<String>,
}

impl PortInfo {
    /// What the USB ids suggest the device is (the prototype's parts).
    pub fn guess(&self) -> Option<&'static str> {
        match (self.vid?, self.pid?) {
            (0x2341 | 0x2a03, _) => Some("Arduino (the MCU)"),
            (0x1a86, 0x7523) => Some("CH340 (an UNO clone: the MCU)"),
            (0x0403, 0x6015) => Some("FTDI FT231X (SparkFun OpenScale)"),
            (0x0403, _) => Some("FTDI serial adapter"),
            _ => None,
        }
    }
}

/// The serial ports found.
pub fn list() -> Result<Vec<PortInfo>, serialport::Error> {
    let mut v: Vec<PortInfo> = serialport::available_ports()?
        .into_iter()
        .map(|p| {
            let mut info = PortInfo {
                path: p.port_name,
                kind: "unknown",
                vid: None,
                pid: None,
                manufacturer: None,
                product: None,
                serial_number: None,
            };
            match p.port_type {
                serialport::SerialPortType::UsbPort(u) => {
                    info.kind = "usb";
                    info.vid = Some(u.vid);
                    info.pid = Some(u.pid);
                    info.manufacturer = u.manufacturer;
                    info.product = u.product;
                    info.serial_number = u.serial_number;
                }
                serialport::SerialPortType::PciPort => info.kind = "pci",
                serialport::SerialPortType::BluetoothPort => info.kind = "bluetooth",
                serialport::SerialPortType::Unknown => {}
            }
            info
        })
        .collect();
    v.sort_by(|a, b| a.path.cmp(&b.path));
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn guesses_the_prototype_parts() {
        let mut p = PortInfo {
            path: "/dev/ttyACM0".into(),
            kind: "usb",
            vid: Some(0x2341),
            pid: Some(0x0043),
            manufacturer: None,
            product: None,
            serial_number: None,
        };
        assert_eq!(p.guess(), Some("Arduino (the MCU)"));
        p.vid = Some(0x0403);
        p.pid = Some(0x6015);
        assert_eq!(p.guess(), Some("FTDI FT231X (SparkFun OpenScale)"));
        p.vid = None;
        assert_eq!(p.guess(), None);
        // Listing works on a machine without serial hardware (an empty list, not an error).
        assert!(list().is_ok());
    }
}
