//! `cbrc bench ipc`: cross-process latency of the `hal/steps` message through iceoryx2,
//! busy-polled and event-driven, and the HAL loop's period jitter with the whole stack
//! running. Figures as JSON with `--json`.
//!
//! Latency: this process publishes `HalSteps` messages stamped with `CLOCK_MONOTONIC` (a
//! clock all processes share); a child (`cbrc bench ipc --echo`, the same binary) receives
//! them — busy-polling, or woken by an iceoryx2 event — and records now − stamp, one way.
//! Sender and receiver run under SCHED_FIFO when permitted (`--rt-priority`), as the HAL's
//! loop does: otherwise the figure measures the machine's other load, not the transport.
//! Machine floor: before them, on the same thread and policy, 3000 absolute 1 ms sleeps (how
//! late they wake) and 2 s of spinning on the clock (how often the thread loses the CPU), with
//! the hypervisor's steal time and the kernel's preemption model: what no program could beat
//! here.
//! Jitter: `cbrc up` runs the stack for `--jitter-s`; the HAL's status carries each 100 ms
//! interval's median period, 99th percentile and largest deviation from nominal; reported are
//! the median over intervals of the interval p99 and the largest deviation seen.

use anyhow::{anyhow, bail, Context, Result};
use cbrc_shm_schema::{topic, HalStatus, HalSteps};
use clap::Args;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use serde_json::json;
use std::io::{BufRead, BufReader};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// Arguments of `cbrc bench ipc`.
#[derive(Debug, Args)]
pub struct BenchIpcArgs {
    /// Messages per latency run.
    #[arg(long, default_value_t = 20_000)]
    messages: usize,
    /// Seconds of the stack's loop-jitter measurement (0 skips it).
    #[arg(long, default_value_t = 60.0)]
    jitter_s: f64,
    /// Real-time priority (SCHED_FIFO) of the latency runs' sender and receiver, as the HAL's
    /// control loop has; 0: the normal scheduler. Needs CAP_SYS_NICE or root.
    #[arg(long, default_value_t = 80)]
    rt_priority: i32,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Internal: run as the receiving child (`busy` or `event`) of instance `--echo-instance`.
    #[arg(long, hide = true)]
    echo: Option<String>,
    /// Internal: the instance of the echo child.
    #[arg(long, hide = true)]
    echo_instance: Option<String>,
}

fn now_ns() -> u64 {
    cbrc_hal::timing::monotonic_ns()
}

fn percentiles(mut v: Vec<u64>) -> (f64, f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    v.sort_unstable();
    let q = |p: f64| v[((p * v.len() as f64) as usize).min(v.len() - 1)] as f64 * 1e-3;
    (q(0.5), q(0.99), q(0.999))
}

fn event_service(
    node: &cbrc_ipc::CbrcNode,
    instance: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<cbrc_ipc::Svc>> {
    let name = cbrc_shm_schema::service_name(instance, "bench/wake")?;
    let sn: ServiceName = name.as_str().try_into().map_err(|e| anyhow!("{e:?}"))?;
    node.service_builder(&sn).event().open_or_create().map_err(|e| anyhow!("event service {name}: {e:?}"))
}

/// Busy mode starts spinning this long after the previous message (the period is 1 ms).
const SPIN_FROM_NS: u64 = 500_000;
/// ... and stops spinning this long after it.
const SPIN_MAX_NS: u64 = 5_000_000;

/// The receiving child: prints `ready`, then one line with the latencies in ns.
fn echo(mode: &str, instance: &str, n: usize) -> Result<()> {
    let node = cbrc_ipc::node(&format!("cbrc-bench-echo-{}", std::process::id()))?;
    let sub = cbrc_ipc::subscriber::<HalSteps>(&node, instance, "bench/steps")?;
    let ev = event_service(&node, instance)?;
    let listener = ev.listener_builder().create().map_err(|e| anyhow!("{e:?}"))?;
    println!("ready");
    let mut lat = Vec::with_capacity(n);
    let deadline = Instant::now() + Duration::from_secs(120);
    // Busy mode spins from shortly before each message is due (the sender's period is 1 ms)
    // until it arrives, and sleeps in between: a real-time thread spinning without a pause
    // would be throttled by the kernel (sched_rt_runtime_us) for tens of ms each second.
    let mut last_ns = now_ns();
    while lat.len() < n && Instant::now() < deadline {
        if mode == "event" {
            let _ = listener.timed_wait(|_| {}, Duration::from_millis(100));
        } else {
            let now = now_ns();
            if now < last_ns + SPIN_FROM_NS {
                cbrc_hal::timing::sleep_until_ns(last_ns + SPIN_FROM_NS);
            } else if now > last_ns + SPIN_MAX_NS {
                // The sender is late or gone: poll gently.
                std::thread::sleep(Duration::from_micros(100));
            }
        }
        while let Ok(Some(s)) = sub.receive() {
            let t = now_ns();
            last_ns = t;
            if s.seq > 0 {
                lat.push(t.saturating_sub(s.t_ns));
            }
        }
    }
    let text: Vec<String> = lat.iter().map(u64::to_string).collect();
    println!("{}", text.join(" "));
    Ok(())
}

fn latency_run(mode: &str, n: usize) -> Result<(f64, f64, f64)> {
    let instance = format!("bench{}{}", std::process::id(), &mode[..1]);
    let node = cbrc_ipc::node(&format!("cbrc-bench-{}", std::process::id()))?;
    let publ = cbrc_ipc::publisher::<HalSteps>(&node, &instance, "bench/steps")?;
    let ev = event_service(&node, &instance)?;
    let notifier = ev.notifier_builder().create().map_err(|e| anyhow!("{e:?}"))?;
    let mut child = OwnedChild {
        child: crate::stack::supervised_command(&std::env::current_exe()?)
            .args(["bench", "ipc", "--echo", mode, "--echo-instance", &instance, "--messages", &n.to_string()])
            .stdout(Stdio::piped())
            .spawn()
            .context("cannot start the echo child")?,
        grace: Duration::from_secs(2),
    };
    let mut out = BufReader::new(child.child.stdout.take().context("child stdout")?);
    let mut line = String::new();
    out.read_line(&mut line)?;
    if line.trim() != "ready" {
        bail!("echo child did not start: {line:?}");
    }
    // Let the publisher connect to the child's subscriber.
    let t0 = Instant::now();
    while publ.update_connections().is_ok() && t0.elapsed() < Duration::from_millis(300) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut deadline = cbrc_hal::timing::Deadline::new(1_000_000);
    for k in 0..=n {
        // seq 0 is a warm-up message.
        let _ = publ.send_copy(HalSteps { t_ns: now_ns(), seq: k as u64, ..Default::default() });
        if mode == "event" {
            let _ = notifier.notify();
        }
        // 1 kHz like the control loop (absolute-deadline sleeps, as the HAL does), so the child's
        // buffer never overflows and only the receiver occupies a core.
        deadline.wait();
    }
    let mut lat = String::new();
    out.read_line(&mut lat)?;
    let _ = child.child.wait();
    let v: Vec<u64> = lat.split_whitespace().filter_map(|x| x.parse().ok()).collect();
    if v.len() < n / 2 {
        bail!("echo child received {} of {n} messages", v.len());
    }
    Ok(percentiles(v))
}

/// What the machine itself allows a real-time thread, measured with the latency runs' policy:
/// the floor under both figures of this benchmark.
struct MachineFloor {
    /// Lateness of absolute-deadline 1 ms sleeps (µs): p50, p99, p99.9, max.
    timer_wake_us: (f64, f64, f64, f64),
    /// A thread spinning on the clock: share of 1 ms windows in which it lost the CPU for over
    /// 50 µs (%), and the longest such gap (µs).
    spin_windows_gap_over_50us_percent: f64,
    spin_gap_max_us: f64,
    /// Time stolen by the hypervisor during these measurements (% of all CPU time).
    steal_percent: Option<f64>,
    /// The kernel's preemption model as the kernel states it.
    kernel: String,
}

/// Steal and total jiffies of all CPUs, from `/proc/stat`.
fn steal_and_total() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let v: Vec<u64> = stat.lines().next()?.split_whitespace().skip(1).filter_map(|x| x.parse().ok()).collect();
    Some((*v.get(7)?, v.iter().sum()))
}

/// The kernel's preemption model: the live one where debugfs shows it, else the build's
/// `CONFIG_PREEMPT*` choice from `/proc/config.gz`, else the version string.
fn preemption_model() -> String {
    if let Ok(m) = std::fs::read_to_string("/sys/kernel/debug/sched/preempt") {
        return format!("preempt {}", m.trim());
    }
    let version = std::fs::read_to_string("/proc/sys/kernel/version").unwrap_or_default().trim().to_string();
    let mut config = String::new();
    let read = std::fs::File::open("/proc/config.gz")
        .and_then(|f| std::io::Read::read_to_string(&mut flate2::read::GzDecoder::new(f), &mut config));
    if read.is_err() {
        return if version.is_empty() { "unknown".into() } else { version };
    }
    let chosen: Vec<&str> = config
        .lines()
        .filter(|l| {
            ["CONFIG_PREEMPT_NONE=y", "CONFIG_PREEMPT_VOLUNTARY=y", "CONFIG_PREEMPT=y", "CONFIG_PREEMPT_RT=y"]
                .contains(l)
                || *l == "CONFIG_PREEMPT_DYNAMIC=y"
        })
        .map(|l| l.trim_start_matches("CONFIG_").trim_end_matches("=y"))
        .collect();
    format!("{} ({version})", chosen.join(" + "))
}

/// Measures [`MachineFloor`]: `wakeups` 1 ms sleeps, then `spin_s` of spinning in 200 ms
/// bursts with 50 ms pauses (a real-time thread that never pauses is throttled by the kernel).
fn machine_floor(wakeups: usize, spin_s: f64) -> MachineFloor {
    let st0 = steal_and_total();
    let mut late = Vec::with_capacity(wakeups);
    let mut due = now_ns();
    for _ in 0..wakeups {
        due += 1_000_000;
        cbrc_hal::timing::sleep_until_ns(due);
        late.push(now_ns().saturating_sub(due));
    }
    let max = late.iter().max().copied().unwrap_or(0) as f64 * 1e-3;
    let (p50, p99, p999) = percentiles(late);
    let (mut windows, mut bad, mut gap_max) = (0u64, 0u64, 0u64);
    let bursts = (spin_s / 0.2).ceil().max(1.0) as usize;
    for _ in 0..bursts {
        let start = now_ns();
        let (mut prev, mut window_start, mut window_bad) = (start, start, false);
        while prev - start < 200_000_000 {
            let t = now_ns();
            let gap = t - prev;
            gap_max = gap_max.max(gap);
            window_bad |= gap > 50_000;
            if t - window_start >= 1_000_000 {
                windows += 1;
                bad += u64::from(window_bad);
                window_bad = false;
                window_start = t;
            }
            prev = t;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let steal_percent = match (st0, steal_and_total()) {
        (Some((s0, t0)), Some((s1, t1))) if t1 > t0 => Some(100.0 * (s1 - s0) as f64 / (t1 - t0) as f64),
        _ => None,
    };
    let kernel = preemption_model();
    MachineFloor {
        timer_wake_us: (p50, p99, p999, max),
        spin_windows_gap_over_50us_percent: if windows > 0 { 100.0 * bad as f64 / windows as f64 } else { f64::NAN },
        spin_gap_max_us: gap_max as f64 * 1e-3,
        steal_percent,
        kernel,
    }
}

/// CPU time (utime + stime) of process `pid` so far (s), from `/proc/<pid>/stat`.
fn cpu_time_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which is in parentheses and may contain spaces).
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    Some(ticks / hz.max(1) as f64)
}

/// CPU time of every process of the instance's stack, by name.
fn stack_cpu(instance: &str) -> Vec<(String, u32, f64)> {
    match crate::stack::running(instance) {
        Ok(st) => st.processes.iter().filter_map(|p| Some((p.name.clone(), p.pid, cpu_time_s(p.pid)?))).collect(),
        Err(_) => Vec::new(),
    }
}

/// What the 60-s run of the whole stack measured.
struct JitterRun {
    period_p50_us: f64,
    jitter_p99_us: f64,
    jitter_max_us: f64,
    overruns: u64,
    /// Per process: CPU share of one core over the window (%).
    cpu_percent: Vec<(String, f64)>,
}

/// A child process that is stopped (SIGTERM, then SIGKILL after `grace`) and reaped when this
/// is dropped, on every way out of the code that started it: an error or an interrupt too.
struct OwnedChild {
    child: Child,
    grace: Duration,
}

impl OwnedChild {
    fn stop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            // SAFETY: signalling our own child, not yet reaped.
            unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
            let t0 = Instant::now();
            while matches!(self.child.try_wait(), Ok(None)) && t0.elapsed() < self.grace {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

impl Drop for OwnedChild {
    fn drop(&mut self) {
        self.stop();
    }
}

fn jitter_run(seconds: f64) -> Result<JitterRun> {
    // SIGINT/SIGTERM end the run through the normal path: the stack is stopped and the
    // temporary directory removed (only SIGKILL leaves it behind).
    let terminating = cbrc_ipc::install_termination_flag();
    let instance = format!("benchj{}", std::process::id());
    // Dropped last (declared first): after the stack that records into it has stopped.
    let dir = crate::scratch::ScratchDir::create("cbrc-bench-ipc")?;
    let log = dir.path().join("bench.mcap");
    let mut up = OwnedChild {
        child: crate::stack::supervised_command(&std::env::current_exe()?)
            .args(["up", "--quiet", "--instance", &instance, "--record", &log.display().to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .context("cannot start cbrc up")?,
        grace: Duration::from_secs(30),
    };
    let node = cbrc_ipc::node(&format!("cbrc-bench-j-{}", std::process::id()))?;
    let sub = cbrc_ipc::subscriber::<HalStatus>(&node, &instance, topic::HAL_STATUS)?;
    let (mut p50, mut p99, mut max) = (Vec::new(), Vec::new(), 0u64);
    let mut first_overruns = None;
    let mut last_overruns = 0;
    let start = Instant::now();
    let mut begun: Option<Instant> = None;
    let mut cpu0 = Vec::new();
    while start.elapsed() < Duration::from_secs_f64(seconds + 20.0) {
        if terminating() {
            up.stop();
            bail!("interrupted: the stack is stopped and {} removed", dir.path().display());
        }
        while let Ok(Some(s)) = sub.receive() {
            // Skip the first 2 s (start-up of the other processes).
            if s.cycles < 2000 {
                continue;
            }
            if begun.is_none() {
                begun = Some(Instant::now());
                cpu0 = stack_cpu(&instance);
            }
            first_overruns.get_or_insert(s.overruns);
            last_overruns = s.overruns;
            p50.push(s.period_p50_ns);
            p99.push(s.jitter_p99_ns);
            max = max.max(s.jitter_max_ns);
        }
        if begun.is_some_and(|b| b.elapsed().as_secs_f64() >= seconds) {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let window_s = begun.map_or(0.0, |b| b.elapsed().as_secs_f64());
    let cpu1 = stack_cpu(&instance);
    let cpu_percent = cpu1
        .iter()
        .filter_map(|(name, pid, t1)| {
            let (_, _, t0) = cpu0.iter().find(|(n, p, _)| n == name && p == pid)?;
            Some((name.clone(), 100.0 * (t1 - t0) / window_s.max(1e-9)))
        })
        .collect();
    up.stop();
    drop(dir);
    if p99.is_empty() {
        bail!("no HAL status received: the stack did not run");
    }
    p50.sort_unstable();
    p99.sort_unstable();
    let med = |v: &Vec<u64>| v[v.len() / 2] as f64 * 1e-3;
    Ok(JitterRun {
        period_p50_us: med(&p50),
        jitter_p99_us: med(&p99),
        jitter_max_us: max as f64 * 1e-3,
        overruns: last_overruns - first_overruns.unwrap_or(0),
        cpu_percent,
    })
}

/// Runs the benchmark (or the echo child).
pub fn run(a: &BenchIpcArgs) -> Result<()> {
    if let (Some(mode), Some(inst)) = (&a.echo, &a.echo_instance) {
        return echo(mode, inst, a.messages);
    }
    if !(100..=1_000_000).contains(&a.messages) || !(a.jitter_s == 0.0 || (1.0..=3600.0).contains(&a.jitter_s)) {
        bail!(
            "--messages must be 100 to 1000000 and --jitter-s 0 or 1 to 3600 (got {} and {})",
            a.messages,
            cbrc_model::num::Num(a.jitter_s)
        );
    }
    if !(0..=99).contains(&a.rt_priority) {
        bail!("--rt-priority must be 0 (off) to 99, got {}", a.rt_priority);
    }
    // The latency runs on their own thread: its real-time policy is inherited by the receiving
    // child it starts, not by the stack the jitter run starts from the main thread.
    let (floor, busy, event, realtime) = std::thread::scope(|sc| {
        sc.spawn(|| -> Result<_> {
            let realtime = a.rt_priority > 0 && cbrc_hal::timing::request_realtime(a.rt_priority).is_ok();
            let floor = machine_floor(3000, 2.0);
            Ok((floor, latency_run("busy", a.messages)?, latency_run("event", a.messages)?, realtime))
        })
        .join()
        .map_err(|_| anyhow!("the latency thread panicked"))?
    })?;
    let jitter = if a.jitter_s > 0.0 { Some(jitter_run(a.jitter_s)?) } else { None };
    if a.json {
        let j = jitter
            .as_ref()
            .map(|j| json!({ "p50": j.period_p50_us - 1000.0, "p99": j.jitter_p99_us, "max": j.jitter_max_us }));
        let cpu = jitter.as_ref().map(|j| j.cpu_percent.iter().cloned().collect::<std::collections::BTreeMap<_, _>>());
        println!(
            "{}",
            json!({
                "latency_us": { "busy": { "p50": busy.0, "p99": busy.1, "p999": busy.2 },
                                "event": { "p50": event.0, "p99": event.1, "p999": event.2 } },
                "loop_jitter_us": j, "overruns": jitter.as_ref().map(|j| j.overruns), "cpu_percent": cpu,
                "latency_realtime": realtime,
                "machine": {
                    "timer_wake_us": { "p50": floor.timer_wake_us.0, "p99": floor.timer_wake_us.1,
                                       "p999": floor.timer_wake_us.2, "max": floor.timer_wake_us.3 },
                    "spin_windows_gap_over_50us_percent": floor.spin_windows_gap_over_50us_percent,
                    "spin_gap_max_us": floor.spin_gap_max_us,
                    "steal_percent": floor.steal_percent,
                    "kernel": floor.kernel,
                },
                "messages": a.messages, "jitter_s": a.jitter_s,
            })
        );
    } else {
        let how = if realtime { "SCHED_FIFO" } else { "normal scheduler" };
        println!("latency runs under the {how}");
        let w = floor.timer_wake_us;
        println!(
            "machine floor: 1 ms sleeps wake late by p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs; \
             a spinning thread lost the CPU for over 50 µs in {:.2} % of 1 ms windows (longest {:.1} µs); \
             steal {}; kernel {}",
            w.0,
            w.1,
            w.2,
            w.3,
            floor.spin_windows_gap_over_50us_percent,
            floor.spin_gap_max_us,
            floor.steal_percent.map_or("unknown".into(), |p| format!("{p:.2} %")),
            floor.kernel
        );
        println!("hal/steps latency, busy poll: p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs", busy.0, busy.1, busy.2);
        println!("hal/steps latency, event:     p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs", event.0, event.1, event.2);
        if let Some(j) = &jitter {
            println!(
                "HAL loop: median period {:.1} µs, jitter p99 {:.1} µs (median of 100 ms intervals), max {:.1} µs, \
                 {} in {} s",
                j.period_p50_us,
                j.jitter_p99_us,
                j.jitter_max_us,
                cbrc_model::num::count(j.overruns, "overrun"),
                a.jitter_s
            );
            let cpu: Vec<String> = j.cpu_percent.iter().map(|(n, p)| format!("{n} {p:.1} %")).collect();
            println!("CPU (share of one core, stack recording to MCAP): {}", cpu.join(", "));
        }
    }
    Ok(())
}
