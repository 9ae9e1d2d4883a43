//! Output files of the commands: the checks made before the work (the directory exists, the
//! path is not a directory, no output is one of the command's inputs or another output, under
//! any name) and a write after which a file holds either all of its new content or what it held
//! before, failures and Ctrl-C included. Shared by `sim`, `plan`, `tune`, `calibrate`, `log` and
//! `replay`.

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

/// Checks that an SVG output `opt path` has a name ending in `.svg` (any case), or is a device
/// or FIFO that exists (`/dev/stdout`): a plot written to `plot.png` would be SVG all the same.
pub fn check_svg_name(opt: &str, path: &Path) -> Result<()> {
    let svg = path.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("svg"));
    let special = std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir());
    if !svg && !special {
        bail!("{opt} {}: the plot is SVG: give a file name ending in .svg", path.display());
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

/// The error of an output `opt` that could not be written, reported after the command has
/// printed its results (a failure of the machine, exit 1: the cause stays in the chain).
pub fn not_written(opt: &str, e: anyhow::Error) -> anyhow::Error {
    e.context(format!("{opt} not written (the results are printed on stdout)"))
}

/// Writes an output with `write`, which writes `path`, so that `path` ends with either all of
/// the new content or what it held before:
///
/// - a regular file that existed (through a symlink too) is first renamed aside to
///   `.NAME.cbrc-backup-PID` in its directory; when `write` succeeds the new file takes the old
///   one's permissions and the backup is removed; when it fails, what it left is removed and the
///   backup renamed back (a full disk loses nothing: a rename needs no space); in a directory
///   that cannot be written the file is written in place;
/// - a file that did not exist is removed when `write` fails;
/// - a special file (`/dev/null`, a FIFO, a terminal) and this process's own descriptors
///   (`/dev/stdout`, `/dev/fd/N`, also when redirected to a regular file) are written in place.
///
/// The same holds when SIGINT, SIGTERM or SIGHUP ends the process during the write (a Ctrl-C
/// in a long `replay -o`): for that time a handler that restores or removes the file with
/// async-signal-safe calls only, then dies of the signal, stands in for each signal whose
/// disposition was the default one (a command with its own handling keeps it).
pub fn write_output<T>(path: &Path, write: impl FnOnce() -> Result<T>) -> Result<T> {
    let target = match path.symlink_metadata() {
        Ok(m) if m.file_type().is_symlink() => path.canonicalize().ok(),
        Ok(_) => Some(path.to_path_buf()),
        Err(_) => None,
    };
    let before = match target {
        // An open descriptor of this process (`/dev/stdout` redirected to a file): renaming its
        // file aside would leave the descriptor writing into the backup, then removed.
        Some(_) if names_a_descriptor(path) => Before::Special,
        Some(t) if t.is_file() => Before::File(t),
        Some(_) => Before::Special,
        None => Before::Nothing,
    };
    let backup = match &before {
        Before::File(t) => {
            let name = t.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let backup = t.with_file_name(format!(".{name}.cbrc-backup-{}", std::process::id()));
            // A directory this process may not write (a writable file in it) is written in place.
            std::fs::rename(t, &backup).ok().map(|()| backup)
        }
        _ => None,
    };
    let guard = match (&before, &backup) {
        (Before::File(t), Some(b)) => on_signal::Guard::install(t, Some(b)),
        (Before::Nothing, _) => on_signal::Guard::install(path, None),
        _ => None,
    };
    let result = write();
    match (&before, &backup) {
        (Before::File(t), Some(b)) => {
            if result.is_ok() {
                if let Ok(m) = std::fs::metadata(b) {
                    let _ = std::fs::set_permissions(t, m.permissions());
                }
                let _ = std::fs::remove_file(b);
            } else {
                let _ = std::fs::remove_file(t);
                let _ = std::fs::rename(b, t);
            }
        }
        (Before::Nothing, _) if result.is_err() && path.symlink_metadata().is_ok_and(|m| m.is_file()) => {
            let _ = std::fs::remove_file(path);
        }
        _ => {}
    }
    drop(guard);
    result
}

/// Whether `path` names one of this process's open descriptors (`/dev/stdout`, `/dev/stderr`,
/// `/dev/fd/N`, `/proc/self/fd/N`, or a symlink to one): written in place, like a device.
fn names_a_descriptor(path: &Path) -> bool {
    let fd_dir =
        |p: &Path| p.starts_with("/dev/fd") || p.starts_with("/proc/self/fd") || p.starts_with("/proc/thread-self/fd");
    let std_name = |p: &Path| ["/dev/stdout", "/dev/stderr", "/dev/stdin"].iter().any(|n| p == Path::new(n));
    if fd_dir(path) || std_name(path) {
        return true;
    }
    // One level of symlink (`/dev/stdout -> /proc/self/fd/1`), and the fd directory itself.
    let link = std::fs::read_link(path).ok();
    link.as_deref()
        .is_some_and(|l| fd_dir(l) || std_name(l) || l.starts_with(format!("/proc/{}/fd", std::process::id())))
}

/// What an output's path held before it was written.
enum Before {
    /// A regular file (the symlink's target when the path is one).
    File(PathBuf),
    /// Something else that exists: a device, a FIFO, a socket.
    Special,
    /// Nothing.
    Nothing,
}

/// The signal handling of [`write_output`]: while a [`Guard`] lives, SIGINT, SIGTERM and SIGHUP
/// (those of them whose disposition is the default) restore the backup over the output, or
/// remove the output that did not exist, and end the process by the same signal.
mod on_signal {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    use std::path::Path;
    use std::ptr::null_mut;
    use std::sync::atomic::{AtomicPtr, Ordering};

    /// The output being written (a C string), null when none.
    static OUTPUT: AtomicPtr<libc::c_char> = AtomicPtr::new(null_mut());
    /// Its backup, null when it did not exist.
    static BACKUP: AtomicPtr<libc::c_char> = AtomicPtr::new(null_mut());
    const SIGNALS: [libc::c_int; 3] = [libc::SIGINT, libc::SIGTERM, libc::SIGHUP];

    /// Installed handlers and the paths they use; uninstalled on drop.
    pub struct Guard {
        installed: Vec<libc::c_int>,
        output: *mut libc::c_char,
        backup: *mut libc::c_char,
    }

    extern "C" fn handler(sig: libc::c_int) {
        let output = OUTPUT.load(Ordering::SeqCst);
        let backup = BACKUP.load(Ordering::SeqCst);
        // SAFETY: unlink, rename, signal and raise are async-signal-safe; the strings live until
        // the guard has restored the default dispositions.
        unsafe {
            if !output.is_null() {
                libc::unlink(output);
                if !backup.is_null() {
                    libc::rename(backup, output);
                }
            }
            libc::signal(sig, libc::SIG_DFL);
            libc::raise(sig);
        }
    }

    impl Guard {
        /// Installs the handler for the signals left at their default disposition, with
        /// `output` and its `backup`; `None` when a path has an interior NUL (nothing installed).
        pub fn install(output: &Path, backup: Option<&Path>) -> Option<Guard> {
            let c = |p: &Path| CString::new(p.as_os_str().as_bytes()).ok();
            let output = c(output)?.into_raw();
            let backup = match backup.map(c) {
                Some(Some(b)) => b.into_raw(),
                Some(None) => {
                    // SAFETY: made by into_raw just above.
                    drop(unsafe { CString::from_raw(output) });
                    return None;
                }
                None => null_mut(),
            };
            OUTPUT.store(output, Ordering::SeqCst);
            BACKUP.store(backup, Ordering::SeqCst);
            let mut installed = Vec::new();
            for sig in SIGNALS {
                // SAFETY: plain sigaction calls; the handler only uses async-signal-safe calls.
                unsafe {
                    let mut old: libc::sigaction = std::mem::zeroed();
                    if libc::sigaction(sig, std::ptr::null(), &mut old) == 0 && old.sa_sigaction == libc::SIG_DFL {
                        let mut new: libc::sigaction = std::mem::zeroed();
                        new.sa_sigaction = handler as extern "C" fn(libc::c_int) as libc::sighandler_t;
                        libc::sigemptyset(&mut new.sa_mask);
                        if libc::sigaction(sig, &new, std::ptr::null_mut()) == 0 {
                            installed.push(sig);
                        }
                    }
                }
            }
            Some(Guard { installed, output, backup })
        }
    }

    impl Drop for Guard {
        fn drop(&mut self) {
            for &sig in &self.installed {
                // SAFETY: back to the default disposition these signals had.
                unsafe { libc::signal(sig, libc::SIG_DFL) };
            }
            OUTPUT.store(null_mut(), Ordering::SeqCst);
            BACKUP.store(null_mut(), Ordering::SeqCst);
            // SAFETY: made by into_raw in install; no handler uses them any more.
            unsafe {
                drop(CString::from_raw(self.output));
                if !self.backup.is_null() {
                    drop(CString::from_raw(self.backup));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `f` in a forked child and returns how it ended (`waitpid`'s status).
    fn in_child(f: impl FnOnce()) -> libc::c_int {
        // SAFETY: the child runs `f` (file writes and a signal) and exits; glibc's fork keeps
        // malloc usable in the child.
        unsafe {
            let pid = libc::fork();
            assert!(pid >= 0, "fork");
            if pid == 0 {
                f();
                libc::_exit(0);
            }
            let mut status = 0;
            assert_eq!(libc::waitpid(pid, &mut status, 0), pid);
            status
        }
    }

    #[test]
    fn a_failed_rewrite_keeps_the_old_content_and_permissions() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        std::fs::write(&p, "old\n").unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
        let r: Result<()> = write_output(&p, || {
            std::fs::write(&p, "half")?;
            bail!("disk full")
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old\n");
        write_output(&p, || Ok(std::fs::write(&p, "new\n")?)).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new\n");
        assert_eq!(std::fs::metadata(&p).unwrap().permissions().mode() & 0o777, 0o600, "permissions kept");
        // Through a symlink: the target is restored, the link stays a link.
        let link = dir.path().join("link.toml");
        std::os::unix::fs::symlink(&p, &link).unwrap();
        let r: Result<()> = write_output(&link, || {
            std::fs::write(&link, "half")?;
            bail!("disk full")
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new\n");
        assert!(link.symlink_metadata().unwrap().file_type().is_symlink());
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left.len(), 2, "no backup left: {left:?}");
        // A device is written in place and left.
        write_output(Path::new("/dev/null"), || Ok(std::fs::write("/dev/null", "x")?)).unwrap();
        // This process's own descriptor on a regular file (`-o /dev/stdout > file`): written
        // through, not renamed aside (it was: the descriptor wrote into the backup, then removed).
        let through = dir.path().join("through-fd.csv");
        std::fs::write(&through, "old\n").unwrap();
        let f = std::fs::OpenOptions::new().write(true).open(&through).unwrap();
        let fd_path = PathBuf::from(format!("/proc/self/fd/{}", std::os::fd::AsRawFd::as_raw_fd(&f)));
        write_output(&fd_path, || Ok(std::fs::write(&fd_path, "new\n")?)).unwrap();
        drop(f);
        assert_eq!(std::fs::read_to_string(&through).unwrap(), "new\n");
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert!(!left.iter().any(|n| n.to_string_lossy().contains("cbrc-backup")), "{left:?}");
        assert!(Path::new("/dev/null").exists());
    }

    #[test]
    fn a_signal_during_the_write_restores_or_removes_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let old = dir.path().join("old.csv");
        let new = dir.path().join("new.csv");
        std::fs::write(&old, "old\n").unwrap();
        for (p, sig) in [(&old, libc::SIGINT), (&new, libc::SIGTERM), (&old, libc::SIGHUP)] {
            let status = in_child(|| {
                // The signal's default action, whatever this process inherited: under `nohup`
                // SIGHUP is ignored, and `write_output` rightly keeps an ignored signal ignored.
                // SAFETY: a plain signal-disposition call in the single-threaded child.
                unsafe { libc::signal(sig, libc::SIG_DFL) };
                let _: Result<()> = write_output(p, || {
                    std::fs::write(p, "half").unwrap();
                    // SAFETY: raising a signal at this process.
                    unsafe { libc::raise(sig) };
                    Ok(())
                });
            });
            assert!(libc::WIFSIGNALED(status) && libc::WTERMSIG(status) == sig, "died of {sig}: status {status}");
        }
        assert_eq!(std::fs::read_to_string(&old).unwrap(), "old\n", "the old content is back");
        assert!(!new.exists(), "the unfinished new file is removed");
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left.len(), 1, "no backup left: {left:?}");
    }
}
