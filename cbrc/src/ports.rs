//! `cbrc ports`: the serial ports with USB vendor and product, to find the UNO and the
//! OpenScale boards (`--port`, `--load-cell` of the serial backend).

use anyhow::Result;
use serde_json::json;

/// Prints the ports (a table, or one JSON object with `--json`).
pub fn run(json: bool) -> Result<()> {
    let ports = cbrc_hal::ports::list().map_err(|e| crate::SystemError(format!("cannot list serial ports: {e}")))?;
    if json {
        let v: Vec<_> = ports
            .iter()
            .map(|p| {
                json!({
                    "path": p.path, "kind": p.kind,
                    "vid": p.vid.map(|v| format!("{v:04x}")), "pid": p.pid.map(|v| format!("{v:04x}")),
                    "manufacturer": p.manufacturer, "product": p.product, "serial_number": p.serial_number,
                    "guess": p.guess(),
                })
            })
            .collect();
        println!("{}", json!({ "ports": v }));
        return Ok(());
    }
    if ports.is_empty() {
        println!("no serial ports found");
        return Ok(());
    }
    println!("{:<20} {:<9} {:<9} {:<40} likely", "port", "kind", "vid:pid", "manufacturer / product");
    for p in &ports {
        let ids = match (p.vid, p.pid) {
            (Some(v), Some(d)) => format!("{v:04x}:{d:04x}"),
            _ => "-".into(),
        };
        let names =
            [p.manufacturer.as_deref(), p.product.as_deref()].into_iter().flatten().collect::<Vec<_>>().join(" ");
        println!("{:<20} {:<9} {:<9} {:<40} {}", p.path, p.kind, ids, names, p.guess().unwrap_or(""));
    }
    Ok(())
}
