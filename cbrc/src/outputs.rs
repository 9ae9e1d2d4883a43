//! Output files of the commands: the checks made before the work (the directory exists, the
//! path is not a directory, no output is one of the command's inputs or another output, under
//! any name) and a write that leaves no partial file it created. Shared by `sim`, `plan`,
//! `tune`, `calibrate`, `log` and `replay`.

use anyhow::{bail, Result};
use std::path::{Path, PathBuf};

/// Checks before a long run that `path` (given with option `opt`) can be written: its directory
/// exists and is a directory, and the path itself is not a directory.
pub fn check_output_path(opt: &str, path: &Path) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.exists() {
        bail!("{opt} {}: the directory {} does not exist (create it first)", path.display(), dir.display());
    }
    if !dir.is_dir() {
        bail!("{opt} {}: {} is not a directory", path.display(), dir.display());
    }
    if path.is_dir() {
        bail!("{opt} {}: is a directory: give a file name", path.display());
    }
    Ok(())
}

/// Where `path` leads: canonicalized when it exists; a dangling symlink followed to its target;
/// otherwise its canonicalized directory joined with its file name (as given when even the
/// directory cannot be resolved).
fn resolve(path: &Path) -> PathBuf {
    let mut p = path.to_path_buf();
    // At most 40 links, as the kernel follows.
    for _ in 0..40 {
        if let Ok(c) = p.canonicalize() {
            return c;
        }
        match std::fs::read_link(&p) {
            Ok(target) => p = p.parent().map_or_else(|| target.clone(), |d| d.join(&target)),
            Err(_) => break,
        }
    }
    let dir = match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    match (dir.canonicalize(), p.file_name()) {
        (Ok(d), Some(name)) => d.join(name),
        _ => p,
    }
}

/// Whether `a` and `b` name the same regular file: the same device and inode when both exist
/// (through symlinks and hard links), else the same resolved path (files not yet created). A
/// device or other special file (`/dev/null`) is never the same: writing it destroys nothing.
pub fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(ma), Ok(mb)) => ma.is_file() && (ma.dev(), ma.ino()) == (mb.dev(), mb.ino()),
        _ => resolve(a) == resolve(b),
    }
}

/// Refuses an output `opt path` that is the same file as one of `inputs` (each `(name, path)`,
/// the name as the message says it, e.g. `"the input log"`): writing it would destroy the input.
pub fn check_not_input(opt: &str, path: &Path, inputs: &[(&str, &Path)]) -> Result<()> {
    for (name, input) in inputs {
        if same_file(path, input) {
            let shown = if path == *input { String::new() } else { format!(" {}", input.display()) };
            bail!("{opt} {} is {name}{shown}: choose another output file", path.display());
        }
    }
    Ok(())
}

/// Refuses two of a command's `outputs` (each `(option, path)`) that are the same file: one
/// would replace the other.
pub fn check_distinct_outputs(outputs: &[(&str, &Path)]) -> Result<()> {
    for (i, (opt, path)) in outputs.iter().enumerate() {
        if let Some((other, q)) = outputs[..i].iter().find(|(_, q)| same_file(path, q)) {
            let shown = if path == q { String::new() } else { format!(" {}", q.display()) };
            bail!("{opt} {} is the same file as {other}{shown}: give each output its own file", path.display());
        }
    }
    Ok(())
}

/// The checks of a command's `outputs` (each `(option, path)`) before its work:
/// [`check_output_path`] for each, none of them one of `inputs` ([`check_not_input`]), no two
/// the same file ([`check_distinct_outputs`]).
pub fn check_outputs(outputs: &[(&str, &Path)], inputs: &[(&str, &Path)]) -> Result<()> {
    for (opt, path) in outputs {
        check_output_path(opt, path)?;
        check_not_input(opt, path, inputs)?;
    }
    check_distinct_outputs(outputs)
}

/// Writes an output with `write` and, when that fails, removes what it left at `path` if this
/// command created it (nothing was there before and a regular file is there now), so a file
/// reported as not written is not left half-written. A file that existed is left alone.
pub fn write_output<T>(path: &Path, write: impl FnOnce() -> Result<T>) -> Result<T> {
    let existed = path.symlink_metadata().is_ok();
    let result = write();
    if result.is_err() && !existed && path.symlink_metadata().is_ok_and(|m| m.is_file()) {
        let _ = std::fs::remove_file(path);
    }
    result
}
