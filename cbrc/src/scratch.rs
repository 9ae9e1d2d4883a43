//! A scratch directory of this process under the system's temporary directory
//! (`<tmp>/<name>-<pid>`), removed when its guard is dropped: on every way out of a command,
//! errors included. `cbrc bench replay` and `cbrc bench ipc` work in one.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// The guard of a scratch directory (see the module's header).
pub struct ScratchDir(PathBuf);

impl ScratchDir {
    /// Creates `<tmp>/<name>-<pid>`.
    pub fn create(name: &str) -> Result<Self> {
        let dir = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(Self(dir))
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
