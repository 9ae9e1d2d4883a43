//! The HAL's control loop does not stop when nobody reads its stderr: a stack whose stderr is a
//! pipe that is full (a supervisor run as `cbrc up 2>&1 | less` and left on its first page) keeps
//! honouring e-stops and resets, and its loop keeps its period; the lines it could not write are
//! dropped, counted, and said to be dropped once stderr is read again.

use cbrc_shm_schema::{topic, HalState, HalSteps};
use std::io::Read;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::time::{Duration, Instant};

mod common;
use common::{json, Stack, ONE_AT_A_TIME};

/// The smallest pipe Linux gives (one page): a few dozen lines fill it.
const PIPE_BYTES: libc::c_int = 4096;

/// Bytes waiting in the pipe whose read end is `fd`.
fn queued_bytes(fd: &impl AsRawFd) -> usize {
    let mut n: libc::c_int = 0;
    // SAFETY: FIONREAD writes one c_int.
    unsafe { libc::ioctl(fd.as_raw_fd(), libc::FIONREAD, &mut n) };
    n as usize
}

/// The pipe's read end; dropped (before the stack, even when the test fails), it starts a thread
/// that reads the pipe until every writer is gone, so that nothing blocks the stack's exit.
struct Reader(Option<std::fs::File>);

impl Reader {
    fn file(&mut self) -> &mut std::fs::File {
        self.0.as_mut().unwrap()
    }
}

impl Drop for Reader {
    fn drop(&mut self) {
        let Some(mut file) = self.0.take() else { return };
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(60) {
                match file.read(&mut buf) {
                    Ok(0) => break,
                    Ok(_) => {}
                    Err(_) => std::thread::sleep(Duration::from_millis(20)),
                }
            }
        });
    }
}

#[test]
fn a_full_stderr_pipe_does_not_stop_the_hal_loop() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("stderr.fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: plain libc calls on a path and descriptors we own.
    let reader = unsafe {
        assert_eq!(libc::mkfifo(c.as_ptr(), 0o600), 0, "mkfifo");
        let fd = libc::open(c.as_ptr(), libc::O_RDONLY | libc::O_NONBLOCK | libc::O_CLOEXEC);
        assert!(fd >= 0, "open the fifo for reading");
        assert!(libc::fcntl(fd, libc::F_SETPIPE_SZ, PIPE_BYTES) >= PIPE_BYTES, "shrink the pipe");
        OwnedFd::from_raw_fd(fd)
    };
    let capacity = unsafe { libc::fcntl(reader.as_raw_fd(), libc::F_GETPIPE_SZ) } as usize;
    let stack = Stack::start_logged("stderr", &[], &fifo);
    // Declared after the stack: dropped first.
    let mut reader = Reader(Some(std::fs::File::from(reader)));
    let node = cbrc_ipc::node(&format!("stderr-observer-{}", std::process::id())).unwrap();
    let steps = cbrc_ipc::subscriber::<HalSteps>(&node, &stack.instance, topic::HAL_STEPS).unwrap();

    // E-stops and resets until the pipe is full, then as many again: each is two HAL lines.
    let mut cycles = 0;
    let mut full_at = None;
    while cycles < 400 {
        json(&stack.args(&["estop", "--json"]));
        json(&stack.args(&["reset", "--json"]));
        cycles += 1;
        if full_at.is_none() && queued_bytes(reader.file()) + 256 >= capacity {
            full_at = Some(cycles);
        }
        if full_at.is_some_and(|f| cycles >= 2 * f + 10) {
            break;
        }
    }
    let full_at = full_at.unwrap_or_else(|| panic!("the {capacity}-byte pipe did not fill in {cycles} cycles"));
    assert!(queued_bytes(reader.file()) + 256 >= capacity, "the pipe stays full");

    // With the pipe full, the loop still runs at its period and still honours an e-stop.
    while let Ok(Some(_)) = steps.receive() {}
    json(&stack.args(&["estop", "--json"]));
    let t0 = Instant::now();
    let mut seen = Vec::new();
    while t0.elapsed() < Duration::from_millis(500) {
        while let Ok(Some(s)) = steps.receive() {
            seen.push((s.t_ns, s.hal_state));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(seen.len() > 300, "steps messages in 0.5 s with stderr full: {} (the loop stopped)", seen.len());
    assert_eq!(seen.last().unwrap().1, HalState::EStop as u64, "the e-stop was honoured");
    let longest_gap_ms = seen.windows(2).map(|w| w[1].0.saturating_sub(w[0].0)).max().unwrap() as f64 * 1e-6;
    assert!(longest_gap_ms < 100.0, "longest gap between steps messages {longest_gap_ms} ms");
    let r = json(&stack.args(&["reset", "--json"]));
    assert_eq!(r["accepted"], true, "{r}");

    // Read stderr again: the HAL says how many lines it dropped.
    let mut text = Vec::new();
    let file = reader.file();
    let t0 = Instant::now();
    let mut buf = [0u8; 4096];
    while t0.elapsed() < Duration::from_secs(10) {
        match file.read(&mut buf) {
            Ok(n) if n > 0 => text.extend_from_slice(&buf[..n]),
            _ => std::thread::sleep(Duration::from_millis(20)),
        }
        if String::from_utf8_lossy(&text).contains("stderr line(s) dropped") {
            break;
        }
        // Something for the HAL to say after the drops, so that it reports them.
        if t0.elapsed() > Duration::from_secs(1) && text.len() < 64 * 1024 {
            json(&stack.args(&["estop", "--json"]));
            json(&stack.args(&["reset", "--json"]));
        }
    }
    let text = String::from_utf8_lossy(&text).into_owned();
    eprintln!("pipe full after {full_at} e-stop/reset cycles of {cycles}");
    assert!(text.contains("cbrc-hal: ") && text.contains("stderr line(s) dropped"), "stderr after draining:\n{text}");
    drop(steps);
    drop(node);
    drop(reader);
    drop(stack);
}
