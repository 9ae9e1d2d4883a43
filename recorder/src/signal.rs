//! The stop request of the recorder process: SIGINT, SIGTERM and SIGHUP set a flag that the polling
//! loop reads; a second signal exits at once (the file stays recoverable up to its last flush),
//! except a repeat of the parent-death SIGTERM (see [`install_stop_handler`]).
//! [`Parent`] tells whether the process that started the recorder (the supervisor, `cbrc up`)
//! is gone, which decides how a stop ends (see `cbrc-recorder`'s `main`).
//!
//! The recorder installs its own handler and creates its iceoryx2 node with
//! `SignalHandlingMode::Disabled`, because iceoryx2 0.10 installs its handler lazily, on the
//! first `Node::wait`: a SIGTERM that arrives before that kills the process.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);
/// The parent's pid at start ([`Parent::pid_at_start`]), for the handler.
static PARENT_PID: AtomicI32 = AtomicI32::new(0);

/// A second stop signal exits at once, except a repeat of the parent-death SIGTERM: the kernel
/// sends `PR_SET_PDEATHSIG` each time the thread the recorder is a child of exits, and a
/// multi-threaded supervisor killed at once ends its threads one after the other (measured:
/// two SIGTERMs from the dead supervisor's pid, which ended the recorder before the HAL had
/// braked, its file unfinished). Those are one stop, not a user's second Ctrl-C.
extern "C" fn on_signal(signal: libc::c_int, info: *mut libc::siginfo_t, _context: *mut libc::c_void) {
    // SAFETY: the kernel passes a valid siginfo with SA_SIGINFO; reading its pid is a plain load.
    let sender = if info.is_null() { 0 } else { unsafe { (*info).si_pid() } };
    let parent_death = signal == libc::SIGTERM && sender != 0 && sender == PARENT_PID.load(Ordering::SeqCst);
    if STOP.swap(true, Ordering::SeqCst) && !parent_death {
        // SAFETY: `_exit` is async-signal-safe.
        unsafe { libc::_exit(1) };
    }
}

/// Installs the SIGINT/SIGTERM/SIGHUP handler and returns the flag it sets; a second signal
/// exits at once unless it repeats the parent-death SIGTERM (`on_signal`). (SIGHUP, which a
/// closed terminal or an orphaned process group sends, would otherwise end the recorder at once
/// with its file unfinished).
pub fn install_stop_handler(parent: &Parent) -> std::io::Result<&'static AtomicBool> {
    PARENT_PID.store(parent.pid_at_start(), Ordering::SeqCst);
    for signal in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        // SAFETY: a zeroed `sigaction` is a valid starting value; the handler only touches an
        // atomic and calls `_exit`, both async-signal-safe.
        let rc = unsafe {
            let mut action: libc::sigaction = core::mem::zeroed();
            action.sa_sigaction =
                on_signal as extern "C" fn(libc::c_int, *mut libc::siginfo_t, *mut libc::c_void) as libc::sighandler_t;
            action.sa_flags = libc::SA_RESTART | libc::SA_SIGINFO;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, core::ptr::null_mut())
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(&STOP)
}

/// Whether a stop was requested.
pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// The parent process the recorder had when it started, to tell later whether it is gone.
///
/// The test is "`getppid()` differs from its value at start": when a parent dies, the kernel
/// reparents its children to the nearest child subreaper (systemd's user manager, a container's
/// init, a test harness) or to init, and sends them their `PR_SET_PDEATHSIG` signal. A parent
/// with several threads sends that signal as each thread ends and the children move to it only
/// after the last, so `getppid()` may change shortly after the first signal (the recorder's
/// `main` gives it 100 ms). Testing for 1 would
/// miss every subreaper; comparing with the pid at start needs no knowledge of who adopts us,
/// and the new parent is a live ancestor, never a process that reused the old parent's pid. A
/// recorder whose parent died before [`Parent::at_start`] ran takes its adopter for its parent
/// and stops as if signalled by it (at once).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Parent {
    at_start: libc::pid_t,
}

impl Parent {
    /// The parent now, as the one to compare with later (call it first thing in `main`).
    pub fn at_start() -> Parent {
        Parent { at_start: current_parent() }
    }

    /// The parent's pid at start.
    pub fn pid_at_start(&self) -> libc::pid_t {
        self.at_start
    }

    /// Whether the parent at start is gone: the recorder has another parent now (the new
    /// parent's pid when it has, else `None`).
    pub fn gone(&self) -> Option<libc::pid_t> {
        let now = current_parent();
        (now != self.at_start).then_some(now)
    }
}

fn current_parent() -> libc::pid_t {
    // SAFETY: getppid has no preconditions and cannot fail.
    unsafe { libc::getppid() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_parent_is_not_gone() {
        let p = Parent::at_start();
        assert_eq!(p.gone(), None);
        // SAFETY: getppid cannot fail.
        assert_eq!(p.pid_at_start(), unsafe { libc::getppid() });
        let other = Parent { at_start: p.pid_at_start() + 1 };
        assert_eq!(other.gone(), Some(p.pid_at_start()));
    }
}
