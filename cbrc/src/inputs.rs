//! Text input files named on a command line (trajectories, moves files): read up to a cap, so
//! an input that is too large or never ends (`/dev/zero`) is refused after reading no more than
//! the cap instead of filling the memory; UTF-8, a byte-order mark dropped. A wrong path (missing,
//! a directory, no permission), too much, or not text is bad input naming the file; another read
//! error a failure of the machine. The configuration has its own reader
//! ([`cbrc_ipc::read_config_text`], shared with the process binaries).

use anyhow::{anyhow, bail, Result};
use std::io::{ErrorKind, Read};
use std::path::Path;

/// The largest trajectory CSV read: 256 MiB (about 37 minutes of a 1 kHz trajectory).
pub const MAX_TRAJECTORY_BYTES: u64 = 256 << 20;
/// The largest moves file read: 16 MiB.
pub const MAX_MOVES_BYTES: u64 = 16 << 20;

/// The text of `path`, a `what` (e.g. "trajectory", "moves file") of `format` (e.g. "a CSV
/// file"), at most `cap` bytes.
pub fn read_text(path: &Path, what: &str, format: &str, cap: u64) -> Result<String> {
    let shown = path.display();
    let failed = |e: std::io::Error| match e.kind() {
        ErrorKind::NotFound | ErrorKind::PermissionDenied | ErrorKind::IsADirectory => {
            anyhow!("cannot read {what} {shown}: {e}")
        }
        _ => anyhow::Error::new(e).context(format!("cannot read {what} {shown}")),
    };
    let file = std::fs::File::open(path).map_err(failed)?;
    let mut bytes = Vec::new();
    file.take(cap + 1).read_to_end(&mut bytes).map_err(failed)?;
    if bytes.len() as u64 > cap {
        bail!("{what} {shown} is larger than {} MiB, the most a {what} may be", cap >> 20);
    }
    let mut text = String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        anyhow!("{what} {shown} is not UTF-8 text (byte {at}): a {what} is {format}")
    })?;
    if text.starts_with('\u{feff}') {
        text.drain(..'\u{feff}'.len_utf8());
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn caps_encoding_and_the_byte_order_mark() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        std::fs::write(&p, "\u{feff}t,alpha_x\n").unwrap();
        assert_eq!(read_text(&p, "trajectory", "a CSV file", 100).unwrap(), "t,alpha_x\n");
        let e = read_text(&p, "trajectory", "a CSV file", 5).unwrap_err().to_string();
        assert_eq!(e, format!("trajectory {} is larger than 0 MiB, the most a trajectory may be", p.display()));
        let e = read_text(Path::new("/dev/zero"), "moves file", "a TOML file", MAX_MOVES_BYTES).unwrap_err();
        assert_eq!(e.to_string(), "moves file /dev/zero is larger than 16 MiB, the most a moves file may be");
        std::fs::write(&p, b"t\n\xfe").unwrap();
        let e = read_text(&p, "trajectory", "a CSV file", 100).unwrap_err().to_string();
        assert_eq!(e, format!("trajectory {} is not UTF-8 text (byte 2): a trajectory is a CSV file", p.display()));
    }
}
