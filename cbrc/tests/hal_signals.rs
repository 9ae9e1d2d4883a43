//! Every signal that stops the HAL brings the axes to rest first: SIGHUP (a closed terminal, an
//! orphaned process group) is a stop like SIGTERM and SIGINT, not the default's death at once.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Kills the HAL on drop unless it has exited: a failing test leaves nothing running.
struct Reap(std::process::Child);

impl Drop for Reap {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

#[test]
fn sighup_stops_the_hal_in_order() {
    let instance = format!("sig{}", std::process::id());
    let mut hal = Reap(
        Command::new(env!("CARGO_BIN_EXE_cbrc-hal"))
            .args(["--instance", &instance, "--backend", "sim"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start cbrc-hal"),
    );
    let mut lines = BufReader::new(hal.0.stderr.take().unwrap()).lines();
    // Up (its loop starts after the line naming the instance; the signal handlers are set before).
    let up = format!("cbrc-hal: instance {instance}");
    let mut before = Vec::new();
    loop {
        let l = lines.next().unwrap_or_else(|| panic!("cbrc-hal ended before coming up: {before:?}")).unwrap();
        if l.contains(&up) {
            break;
        }
        before.push(l);
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(hal.0.id() as libc::pid_t, libc::SIGHUP) };
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = hal.0.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "cbrc-hal did not stop within 10 s of SIGHUP");
        std::thread::sleep(Duration::from_millis(20));
    };
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    assert!(status.success(), "cbrc-hal after SIGHUP: {status} (killed by the signal?); stderr: {rest:?}");
    assert!(rest.iter().any(|l| l.contains("axes at rest, exiting")), "{rest:?}");
    assert!(cbrc_ipc::services_of(&instance).is_empty(), "services of {instance} left");
}
