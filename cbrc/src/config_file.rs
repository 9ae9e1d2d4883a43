//! Loading the crane configuration named on a command line: the one place the `cbrc`
//! binary and the process binaries of this crate read a configuration file (`model`
//! itself does no I/O). A file that cannot be read is an input error naming its path.

use anyhow::{anyhow, Result};
use cbrc_model::config::CraneConfig;
use std::path::Path;

/// The configuration at `path`, or the embedded prototype when there is none.
pub fn load(path: Option<&Path>) -> Result<CraneConfig> {
    match path {
        None => Ok(CraneConfig::prototype()),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| anyhow!("cannot read config {}: {e}", p.display()))?;
            Ok(CraneConfig::from_toml(&text, &p.display().to_string())?)
        }
    }
}
