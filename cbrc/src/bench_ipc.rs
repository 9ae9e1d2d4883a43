//! `cbrc bench ipc`: cross-process latency of the `hal/steps` message through iceoryx2,
//! busy-polled and event-driven, and the HAL loop's period jitter with the whole stack
//! running. Figures as JSON with `--json`.
//!
//! Latency: this process publishes `HalSteps` messages stamped with `CLOCK_MONOTONIC` (a
//! clock all processes share); a child (`cbrc bench ipc --echo`, the same binary) receives
//! them — busy-polling, or woken by an iceoryx2 event — and records now − stamp, one way.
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
use std::process::{Command, Stdio};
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

/// The receiving child: prints `ready`, then one line with the latencies in ns.
fn echo(mode: &str, instance: &str, n: usize) -> Result<()> {
    let node = cbrc_ipc::node(&format!("cbrc-bench-echo-{}", std::process::id()))?;
    let sub = cbrc_ipc::subscriber::<HalSteps>(&node, instance, "bench/steps")?;
    let ev = event_service(&node, instance)?;
    let listener = ev.listener_builder().create().map_err(|e| anyhow!("{e:?}"))?;
    println!("ready");
    let mut lat = Vec::with_capacity(n);
    let deadline = Instant::now() + Duration::from_secs(120);
    while lat.len() < n && Instant::now() < deadline {
        if mode == "event" {
            let _ = listener.timed_wait(|_| {}, Duration::from_millis(100));
        }
        while let Ok(Some(s)) = sub.receive() {
            let t = now_ns();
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
    let mut child = Command::new(std::env::current_exe()?)
        .args(["bench", "ipc", "--echo", mode, "--echo-instance", &instance, "--messages", &n.to_string()])
        .stdout(Stdio::piped())
        .spawn()
        .context("cannot start the echo child")?;
    let mut out = BufReader::new(child.stdout.take().context("child stdout")?);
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
    for k in 0..=n {
        // seq 0 is a warm-up message.
        let _ = publ.send_copy(HalSteps { t_ns: now_ns(), seq: k as u64, ..Default::default() });
        if mode == "event" {
            let _ = notifier.notify();
        }
        // 1 kHz like the control loop, so the child's buffer never overflows.
        let until = Instant::now() + Duration::from_micros(1000);
        while Instant::now() < until {
            std::hint::spin_loop();
        }
    }
    let mut lat = String::new();
    out.read_line(&mut lat)?;
    let _ = child.wait();
    let v: Vec<u64> = lat.split_whitespace().filter_map(|x| x.parse().ok()).collect();
    if v.len() < n / 2 {
        bail!("echo child received {} of {n} messages", v.len());
    }
    Ok(percentiles(v))
}

fn jitter_run(seconds: f64) -> Result<(f64, f64, f64, u64)> {
    let instance = format!("benchj{}", std::process::id());
    let mut up = Command::new(std::env::current_exe()?)
        .args(["up", "--quiet", "--instance", &instance])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .context("cannot start cbrc up")?;
    let node = cbrc_ipc::node(&format!("cbrc-bench-j-{}", std::process::id()))?;
    let sub = cbrc_ipc::subscriber::<HalStatus>(&node, &instance, topic::HAL_STATUS)?;
    let (mut p50, mut p99, mut max) = (Vec::new(), Vec::new(), 0u64);
    let mut first_overruns = None;
    let mut last_overruns = 0;
    let start = Instant::now();
    let mut begun: Option<Instant> = None;
    while start.elapsed() < Duration::from_secs_f64(seconds + 20.0) {
        while let Ok(Some(s)) = sub.receive() {
            // Skip the first 2 s (start-up of the other processes).
            if s.cycles < 2000 {
                continue;
            }
            begun.get_or_insert_with(Instant::now);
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
    // SAFETY: stopping our own child.
    unsafe { libc::kill(up.id() as libc::pid_t, libc::SIGTERM) };
    let _ = up.wait();
    if p99.is_empty() {
        bail!("no HAL status received: the stack did not run");
    }
    p50.sort_unstable();
    p99.sort_unstable();
    let med = |v: &Vec<u64>| v[v.len() / 2] as f64 * 1e-3;
    Ok((med(&p50), med(&p99), max as f64 * 1e-3, last_overruns - first_overruns.unwrap_or(0)))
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
            a.jitter_s
        );
    }
    let busy = latency_run("busy", a.messages)?;
    let event = latency_run("event", a.messages)?;
    let jitter = if a.jitter_s > 0.0 { Some(jitter_run(a.jitter_s)?) } else { None };
    if a.json {
        let j = jitter.map(|(_p50_period, p99, max, _)| json!({ "p50": _p50_period - 1000.0, "p99": p99, "max": max }));
        println!(
            "{}",
            json!({
                "latency_us": { "busy": { "p50": busy.0, "p99": busy.1, "p999": busy.2 },
                                "event": { "p50": event.0, "p99": event.1, "p999": event.2 } },
                "loop_jitter_us": j, "overruns": jitter.map(|j| j.3), "messages": a.messages, "jitter_s": a.jitter_s,
            })
        );
    } else {
        println!("hal/steps latency, busy poll: p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs", busy.0, busy.1, busy.2);
        println!("hal/steps latency, event:     p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs", event.0, event.1, event.2);
        if let Some((p50, p99, max, ov)) = jitter {
            println!("HAL loop: median period {p50:.1} µs, jitter p99 {p99:.1} µs (median of 100 ms intervals), max {max:.1} µs, {ov} overruns in {} s", a.jitter_s);
        }
    }
    Ok(())
}
