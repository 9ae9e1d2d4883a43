//! The stop request of the recorder process: SIGINT and SIGTERM set a flag that the polling
//! loop reads; a second signal exits at once (the file stays recoverable up to its last flush).
//!
//! The recorder installs its own handler and creates its iceoryx2 node with
//! `SignalHandlingMode::Disabled`, because iceoryx2 0.10 installs its handler lazily, on the
//! first `Node::wait`: a SIGTERM that arrives before that kills the process.

use std::sync::atomic::{AtomicBool, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_signal: libc::c_int) {
    if STOP.swap(true, Ordering::SeqCst) {
        // SAFETY: `_exit` is async-signal-safe.
        unsafe { libc::_exit(1) };
    }
}

/// Installs the SIGINT/SIGTERM handler and returns the flag it sets.
pub fn install_stop_handler() -> std::io::Result<&'static AtomicBool> {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed `sigaction` is a valid starting value; the handler only touches an
        // atomic and calls `_exit`, both async-signal-safe.
        let rc = unsafe {
            let mut action: libc::sigaction = core::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            action.sa_flags = libc::SA_RESTART;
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
