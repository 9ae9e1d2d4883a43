//! Hang detection for the supervisor (`cbrc up`): a process that is alive but does not run
//! (stopped by SIGSTOP, hung in a deadlock, spinning where it never publishes) is found by the
//! samples it no longer publishes, and, where it publishes nothing, by its `/proc` state.
//!
//! The rule per process (its sign of life, [`SignOfLife`]):
//!
//! - `cbrc-hal`: `hal/status`, which it publishes at 10 Hz and on every change whatever its
//!   state (fault and disabled included), from the control loop; it carries the HAL's pid, so
//!   only the current HAL's samples count.
//! - `cbrc-estimator`: `estimator/state`, one per `hal/steps` message: its silence is counted only
//!   while the HAL's steps arrive (the supervisor receives one within [`INPUT_GAP`]); a stalled or
//!   restarting HAL silences the estimator too, and that is the HAL's hang, not its.
//! - `cbrc-planner`: `planner/status`, its 100 ms heartbeat (held back only while it plans a
//!   move: tens of milliseconds, `cbrc bench planner`).
//! - `cbrc-recorder`: publishes nothing; only its `/proc/<pid>/stat` state tells, `T` (stopped by a
//!   signal) or `t` (stopped by a tracer). A recorder in a deadlock is not seen (its state is `S`,
//!   sleeping, as when it waits for messages): that would need a heartbeat of its own.
//!
//! For all four, a `/proc` state `T` or `t` held for [`HANG_TIMEOUT`] is a hang too. A process
//! silent for [`HANG_TIMEOUT`] (after its first sample; [`START_TIMEOUT`] before it, so a process
//! still starting is not taken for a hung one) is *not responding*: the supervisor says so once
//! and `cbrc status` shows it; silent for [`HANG_KILL_AFTER`] it is killed and restarted. Samples
//! are timed by their arrival at the supervisor, which drains its subscribers every 50 ms; a
//! sample stamped (`t_ns`) before the process's start is its predecessor's and does not count.
//! A supervisor that did not run for [`SUPERVISOR_STALL`] (the machine stalled, or it was
//! stopped) starts every silence again: it cannot tell a hung process from one starved as it was.

use std::time::Duration;

/// How long a process may publish nothing (or be stopped) before it is *not responding*: 2 s,
/// twenty times the slowest sign of life's period (`hal/status`, `planner/status`: 100 ms), and
/// twice the longest stall the HAL catches up on (1 s of periods) and the estimator integrates
/// across (`MAX_GAP_S`).
pub const HANG_TIMEOUT: Duration = Duration::from_secs(2);

/// How long a process may publish nothing (or be stopped) before the supervisor kills it
/// (SIGKILL) and restarts it: 5 s, [`HANG_TIMEOUT`] and 3 s more for one that resumes on its own
/// (a stall of the machine, a SIGCONT).
pub const HANG_KILL_AFTER: Duration = Duration::from_secs(5);

/// How long a process started (or restarted) may take to its first sign of life before it counts
/// as silent: 10 s. Measured on this 2-core VM at load 5, from the spawn to the
/// supervisor's receipt: the HAL's first `hal/status` 60 ms, the estimator's first estimate
/// 110 ms, the planner's first heartbeat 150 ms.
pub const START_TIMEOUT: Duration = Duration::from_secs(10);

/// How long a SIGKILL may take before the supervisor says the process has not exited: 2 s.
pub const KILL_TAKES: Duration = Duration::from_secs(2);

/// The estimator is judged only while `hal/steps` arrives: at most this long between two.
pub const INPUT_GAP: Duration = Duration::from_millis(500);

/// A supervisor loop that took longer than this (it sleeps 50 ms) was not run: every silence is
/// counted again from its next turn.
pub const SUPERVISOR_STALL: Duration = Duration::from_secs(1);

/// What a process publishes to show it runs (see the module's rule).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SignOfLife {
    /// `hal/status` with its pid.
    HalStatus,
    /// `estimator/state`, while `hal/steps` arrives.
    EstimatorState,
    /// `planner/status`.
    PlannerStatus,
    /// Nothing: only the `/proc` state.
    ProcState,
}

impl SignOfLife {
    /// The sign of life of the supervised binary `name`.
    pub fn of(name: &str) -> SignOfLife {
        match name {
            "cbrc-hal" => SignOfLife::HalStatus,
            "cbrc-estimator" => SignOfLife::EstimatorState,
            "cbrc-planner" => SignOfLife::PlannerStatus,
            _ => SignOfLife::ProcState,
        }
    }
}

/// What the supervisor is to do about a process, from [`Watch::judge`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Nothing new.
    None,
    /// It has just become not responding: say so, silent for this long.
    NotResponding(Duration),
    /// Silent for [`HANG_KILL_AFTER`] (this long): kill it (once).
    Kill(Duration),
    /// Killed [`KILL_TAKES`] ago and not exited yet (this long silent): it is in the kernel
    /// (`/proc` state `D`: blocked on I/O, or frozen), where a signal waits. Said once.
    NotExiting(Duration),
    /// It responds again after it was said not to, silent for this long.
    Responding(Duration),
}

/// The liveness of one supervised process, all times CLOCK_MONOTONIC ns. Pure: the supervisor
/// feeds it what it received and read, with the time.
#[derive(Debug, Clone)]
pub struct Watch {
    sign: SignOfLife,
    /// The current process's start (ns); 0 while none runs.
    started_ns: u64,
    /// Its last sign of life (ns, arrival), `None` before the first.
    last_ns: Option<u64>,
    /// Silence before this is not held against it (its input stopped, the supervisor stalled).
    excused_ns: u64,
    /// Since when `/proc` has shown it stopped, without a break.
    stopped_since_ns: Option<u64>,
    /// Said not responding (and not responding since then).
    said: bool,
    /// The longest silence since it was said not responding.
    longest: Duration,
    /// Killed for it.
    killed: bool,
    /// Said that the kill has not taken yet.
    said_not_exiting: bool,
}

fn dur(ns: u64) -> Duration {
    Duration::from_nanos(ns)
}

impl Watch {
    /// The watch of a process with sign of life `sign`, none running yet.
    pub fn new(sign: SignOfLife) -> Watch {
        Watch {
            sign,
            started_ns: 0,
            last_ns: None,
            excused_ns: 0,
            stopped_since_ns: None,
            said: false,
            longest: Duration::ZERO,
            killed: false,
            said_not_exiting: false,
        }
    }

    /// A new process started at `now_ns`: what was known of its predecessor is dropped.
    pub fn start(&mut self, now_ns: u64) {
        *self = Watch { started_ns: now_ns, excused_ns: now_ns, ..Watch::new(self.sign) };
    }

    /// The process has ended (reaped): nothing to judge until the next [`Watch::start`].
    pub fn end(&mut self) {
        *self = Watch::new(self.sign);
    }

    /// The process's start (ns), the time stamp before which a sample is its predecessor's.
    pub fn started_ns(&self) -> u64 {
        self.started_ns
    }

    /// A sign of life arrived at `now_ns`.
    pub fn heard(&mut self, now_ns: u64) {
        if self.started_ns != 0 {
            self.last_ns = Some(now_ns);
        }
    }

    /// Silence up to `now_ns` is not its fault (its input stopped; the supervisor stalled).
    pub fn excuse(&mut self, now_ns: u64) {
        self.excused_ns = self.excused_ns.max(now_ns);
    }

    /// Its `/proc` state at `now_ns` (`None`: not readable).
    pub fn proc_state(&mut self, state: Option<char>, now_ns: u64) {
        if matches!(state, Some('T' | 't')) {
            self.stopped_since_ns.get_or_insert(now_ns);
        } else {
            self.stopped_since_ns = None;
        }
    }

    /// How long it has been silent at `now_ns` by its samples (0 for a process without any),
    /// and the limit that applies before it is not responding.
    fn sample_silence(&self, now_ns: u64) -> (Duration, Duration) {
        if self.sign == SignOfLife::ProcState {
            return (Duration::ZERO, HANG_TIMEOUT);
        }
        let from = self.last_ns.unwrap_or(self.started_ns).max(self.excused_ns);
        let limit = if self.last_ns.is_some() { HANG_TIMEOUT } else { START_TIMEOUT };
        (dur(now_ns.saturating_sub(from)), limit)
    }

    /// How long it has been stopped at `now_ns` (0 when it is not).
    fn stopped_for(&self, now_ns: u64) -> Duration {
        self.stopped_since_ns.map_or(Duration::ZERO, |t| dur(now_ns.saturating_sub(t)))
    }

    /// Its silence at `now_ns`. A stopped process is judged by the time it has been stopped,
    /// not by a start's grace.
    fn silence(&self, now_ns: u64) -> Silence {
        let (by_samples, limit) = self.sample_silence(now_ns);
        let stopped = self.stopped_for(now_ns);
        // The kill comes as long after the limit as HANG_KILL_AFTER is after HANG_TIMEOUT.
        let grace = HANG_KILL_AFTER - HANG_TIMEOUT;
        Silence {
            over: by_samples >= limit || stopped >= HANG_TIMEOUT,
            kill: by_samples >= limit + grace || stopped >= HANG_KILL_AFTER,
            silent: if by_samples >= limit { by_samples.max(stopped) } else { stopped },
        }
    }

    /// Whether the supervisor has said it is not responding, and since when (ns): its last sign
    /// of life, or the start of its silence.
    pub fn not_responding_since_ns(&self, now_ns: u64) -> Option<u64> {
        self.said.then(|| now_ns.saturating_sub(self.silence(now_ns).silent.as_nanos() as u64))
    }

    /// What to do at `now_ns`, after this turn's samples and `/proc` state.
    pub fn judge(&mut self, now_ns: u64) -> Action {
        if self.started_ns == 0 {
            return Action::None;
        }
        let s = self.silence(now_ns);
        if !s.over {
            if self.said && !self.killed {
                self.said = false;
                return Action::Responding(std::mem::take(&mut self.longest));
            }
            return Action::None;
        }
        self.longest = self.longest.max(s.silent);
        if !self.said {
            self.said = true;
            return Action::NotResponding(s.silent);
        }
        if s.kill && !self.killed {
            self.killed = true;
            return Action::Kill(s.silent);
        }
        // The kill came at HANG_KILL_AFTER of silence (or of a stop).
        if self.killed && !self.said_not_exiting && s.silent >= HANG_KILL_AFTER + KILL_TAKES {
            self.said_not_exiting = true;
            return Action::NotExiting(s.silent);
        }
        Action::None
    }
}

/// A process's silence at one time.
struct Silence {
    /// Not responding.
    over: bool,
    /// Due to be killed.
    kill: bool,
    /// How long it has been silent (by its samples or stopped, whichever made it over).
    silent: Duration,
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;
    const T0: u64 = 1000 * S;

    /// Runs `w` from `from` to `to` (ns) in 50 ms turns, `heard` deciding at each turn whether a
    /// sample arrived and `state` its `/proc` state; returns the actions with their times.
    fn run(
        w: &mut Watch,
        from: u64,
        to: u64,
        heard: impl Fn(u64) -> bool,
        state: impl Fn(u64) -> char,
    ) -> Vec<(f64, Action)> {
        let mut out = Vec::new();
        let mut t = from;
        while t <= to {
            if heard(t) {
                w.heard(t);
            }
            w.proc_state(Some(state(t)), t);
            let a = w.judge(t);
            if a != Action::None {
                out.push(((t - T0) as f64 / S as f64, a));
            }
            t += S / 20;
        }
        out
    }

    fn at(actions: &[(f64, Action)], i: usize) -> f64 {
        actions[i].0
    }

    /// A planner whose heartbeat stops at 3 s: not responding at 5 s, killed at 8 s, once each.
    #[test]
    fn a_silent_process_is_said_not_responding_then_killed_once() {
        let mut w = Watch::new(SignOfLife::PlannerStatus);
        w.start(T0);
        let a = run(&mut w, T0, T0 + 9 * S, |t| t < T0 + 3 * S && (t - T0).is_multiple_of(S / 10), |_| 'S');
        assert_eq!(a.len(), 2, "{a:?}");
        assert!(matches!(a[0].1, Action::NotResponding(d) if d >= HANG_TIMEOUT), "{a:?}");
        assert!((at(&a, 0) - 4.9).abs() < 0.11, "{a:?}");
        assert!(matches!(a[1].1, Action::Kill(d) if d >= HANG_KILL_AFTER), "{a:?}");
        assert!((at(&a, 1) - 7.9).abs() < 0.11, "{a:?}");
        assert!(w.not_responding_since_ns(T0 + 9 * S).is_some_and(|t| t.abs_diff(T0 + 29 * S / 10) <= S / 20));
        // Not reaped 2 s after the kill (SIGKILL waits while a process is in the kernel): said
        // once, nothing more.
        let a = run(&mut w, T0 + 9 * S, T0 + 30 * S, |_| false, |_| 'D');
        assert!(matches!(a[..], [(t, Action::NotExiting(_))] if (t - 9.9).abs() < 0.11), "{a:?}");
    }

    /// A process that has not published yet has [`START_TIMEOUT`]; one that resumes before the
    /// kill is said to respond again, and is not killed.
    #[test]
    fn a_start_has_its_grace_and_a_resumed_process_is_not_killed() {
        let mut w = Watch::new(SignOfLife::HalStatus);
        w.start(T0);
        let a = run(&mut w, T0, T0 + 9 * S, |_| false, |_| 'S');
        assert!(a.is_empty(), "{a:?}");
        let a = run(&mut w, T0 + 9 * S, T0 + 11 * S, |_| false, |_| 'S');
        assert!(matches!(a[..], [(_, Action::NotResponding(_))]), "{a:?}");
        let a = run(&mut w, T0 + 11 * S, T0 + 20 * S, |t| t >= T0 + 12 * S, |_| 'S');
        assert!(matches!(a[..], [(_, Action::Responding(d))] if d >= START_TIMEOUT), "{a:?}");
        assert_eq!(w.not_responding_since_ns(T0 + 20 * S), None);
    }

    /// A stopped process (`/proc` state `T`) is judged by the time it has been stopped, even
    /// before its first sample; the recorder, which publishes nothing, only so.
    #[test]
    fn a_stopped_process_is_not_responding_after_the_timeout() {
        for sign in [SignOfLife::ProcState, SignOfLife::EstimatorState] {
            let mut w = Watch::new(sign);
            w.start(T0);
            let a = run(&mut w, T0, T0 + 7 * S, |_| false, |t| if t >= T0 + S { 'T' } else { 'S' });
            assert_eq!(a.len(), 2, "{sign:?}: {a:?}");
            assert!((at(&a, 0) - 3.0).abs() < 0.11 && (at(&a, 1) - 6.0).abs() < 0.11, "{sign:?}: {a:?}");
        }
        // Running, the recorder is never judged.
        let mut w = Watch::new(SignOfLife::ProcState);
        w.start(T0);
        assert!(run(&mut w, T0, T0 + 30 * S, |_| false, |_| 'S').is_empty());
    }

    /// Silence while excused (the estimator's input stopped, the supervisor stalled) does not
    /// count; it counts again from the end of the excuse.
    #[test]
    fn an_excused_silence_does_not_count() {
        let mut w = Watch::new(SignOfLife::EstimatorState);
        w.start(T0);
        w.heard(T0 + S);
        for i in 0..100 {
            w.excuse(T0 + S + i * S / 10);
            assert_eq!(w.judge(T0 + S + i * S / 10), Action::None);
        }
        let a = run(&mut w, T0 + 11 * S, T0 + 20 * S, |_| false, |_| 'S');
        assert!(matches!(a[0].1, Action::NotResponding(_)) && (at(&a, 0) - 12.9).abs() < 0.11, "{a:?}");
    }

    /// A process ended or not started yet is never judged, and a new start forgets the old.
    #[test]
    fn only_a_running_process_is_judged() {
        let mut w = Watch::new(SignOfLife::PlannerStatus);
        assert!(run(&mut w, T0, T0 + 20 * S, |_| false, |_| 'T').is_empty());
        w.start(T0);
        let a = run(&mut w, T0, T0 + 20 * S, |_| false, |_| 'T');
        assert_eq!(a.len(), 3, "not responding, kill, not exiting: {a:?}");
        w.end();
        assert!(run(&mut w, T0 + 20 * S, T0 + 40 * S, |_| false, |_| 'T').is_empty());
        w.start(T0 + 40 * S);
        w.heard(T0 + 40 * S);
        assert_eq!(w.judge(T0 + 41 * S), Action::None);
    }
}
