//! The text of a configuration file, read the one way the cbrc processes read it (`cbrc`,
//! `cbrc-hal`, `cbrc-mcu-emu`; `cbrc-recorder`, which does not depend on this crate, checks
//! the same cap and encoding itself): at most [`MAX_CONFIG_BYTES`], so an input
//! that is too large or never ends (`/dev/zero`) is refused after reading no more than that;
//! UTF-8; any readable file, pipes too. Parsing is `cbrc_model::config`'s (which does no I/O).

use std::io::Read;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The largest configuration read, in bytes: 16 MiB (the prototype's file is a few kB).
pub const MAX_CONFIG_BYTES: u64 = 16 * 1024 * 1024;

/// Why a configuration file's text could not be read; each names the file.
#[derive(Debug, Error)]
pub enum ConfigTextError {
    /// It cannot be opened or read.
    #[error("cannot read config {}: {error}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What the system said.
        error: std::io::Error,
    },
    /// It holds more than [`MAX_CONFIG_BYTES`].
    #[error("config {} is larger than {} MiB, the most a configuration may be", path.display(), MAX_CONFIG_BYTES >> 20)]
    TooLarge {
        /// The file.
        path: PathBuf,
    },
    /// It is not UTF-8 text.
    #[error("config {} is not UTF-8 text (byte {at}): a configuration is a TOML file", path.display())]
    NotUtf8 {
        /// The file.
        path: PathBuf,
        /// The offset of the first byte that is not UTF-8.
        at: usize,
    },
}

/// The text of the configuration file `path` (see the module's header).
pub fn read_config_text(path: &Path) -> Result<String, ConfigTextError> {
    let read_error = |error| ConfigTextError::Read { path: path.to_path_buf(), error };
    let file = std::fs::File::open(path).map_err(read_error)?;
    let mut bytes = Vec::new();
    file.take(MAX_CONFIG_BYTES + 1).read_to_end(&mut bytes).map_err(read_error)?;
    if bytes.len() as u64 > MAX_CONFIG_BYTES {
        return Err(ConfigTextError::TooLarge { path: path.to_path_buf() });
    }
    String::from_utf8(bytes)
        .map_err(|e| ConfigTextError::NotUtf8 { path: path.to_path_buf(), at: e.utf8_error().valid_up_to() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_size_cap_and_encoding_are_checked_naming_the_file() {
        let dir = std::env::temp_dir().join(format!("cbrc-config-text-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ok = dir.join("ok.toml");
        std::fs::write(&ok, "a = 1\n").unwrap();
        assert_eq!(read_config_text(&ok).unwrap(), "a = 1\n");
        let bin = dir.join("bin.toml");
        std::fs::write(&bin, b"a = 1\n\xff").unwrap();
        let e = read_config_text(&bin).unwrap_err().to_string();
        assert_eq!(e, format!("config {} is not UTF-8 text (byte 6): a configuration is a TOML file", bin.display()));
        let e = read_config_text(Path::new("/dev/zero")).unwrap_err().to_string();
        assert_eq!(e, "config /dev/zero is larger than 16 MiB, the most a configuration may be");
        let e = read_config_text(&dir.join("none.toml")).unwrap_err().to_string();
        assert!(e.starts_with("cannot read config ") && e.contains("none.toml: No such file"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
