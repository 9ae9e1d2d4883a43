//! Pseudo-terminals: the emulator holds the master side (non-blocking, raw) and prints the slave's
//! path; the host opens the slave by path as it would open `/dev/ttyACM0`.

use std::ffi::CStr;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};

/// The master side of a pseudo-terminal.
pub struct Pty {
    master: OwnedFd,
    /// Kept open so the master does not see a hang-up while no host has the slave open.
    _slave: OwnedFd,
    path: String,
}

impl Pty {
    /// A new raw pseudo-terminal pair.
    pub fn open() -> io::Result<Self> {
        let (mut m, mut s) = (-1, -1);
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: openpty writes two fds and the slave's name (less than 128 bytes on Linux).
        let r = unsafe { libc::openpty(&mut m, &mut s, name.as_mut_ptr(), std::ptr::null(), std::ptr::null()) };
        if r != 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: both fds were just returned by openpty and are owned here.
        let (master, slave) = unsafe { (OwnedFd::from_raw_fd(m), OwnedFd::from_raw_fd(s)) };
        // SAFETY: termios is plain data; the fds are valid.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(s, &mut t) == 0 {
                libc::cfmakeraw(&mut t);
                libc::tcsetattr(s, libc::TCSANOW, &t);
            }
            let fl = libc::fcntl(m, libc::F_GETFL);
            libc::fcntl(m, libc::F_SETFL, fl | libc::O_NONBLOCK);
        }
        // SAFETY: openpty NUL-terminates the name.
        let path = unsafe { CStr::from_ptr(name.as_ptr()) }.to_string_lossy().into_owned();
        Ok(Self { master, _slave: slave, path })
    }

    /// The slave's path (`/dev/pts/N`).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Reads what is available (0 when nothing is).
    pub fn read(&self, buf: &mut [u8]) -> io::Result<usize> {
        // SAFETY: buf is valid for buf.len() bytes.
        let n = unsafe { libc::read(self.master.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
        if n < 0 {
            let e = io::Error::last_os_error();
            return match e.kind() {
                io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => Ok(0),
                // EIO: no process has the slave open right now.
                _ if e.raw_os_error() == Some(libc::EIO) => Ok(0),
                _ => Err(e),
            };
        }
        Ok(n as usize)
    }

    /// Writes all of `bytes` (dropping them if the host does not read: a pty buffer holds 4 kB).
    pub fn write(&self, bytes: &[u8]) -> io::Result<usize> {
        let mut done = 0;
        while done < bytes.len() {
            // SAFETY: the slice is valid.
            let n = unsafe { libc::write(self.master.as_raw_fd(), bytes[done..].as_ptr().cast(), bytes.len() - done) };
            if n <= 0 {
                break;
            }
            done += n as usize;
        }
        Ok(done)
    }
}
