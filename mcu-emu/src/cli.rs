//! The `cbrc-mcu-emu` process (its binary is a thin wrapper in the `cbrc` crate): the MCU protocol on a pseudo-terminal, its motors driving the plant simulator,
//! and one OpenScale emulator per configured load cell on its own pseudo-terminal.
//!
//! Prints `MCU <path>`, then `SCALE <cell> <path>` lines, then `READY` on stdout (flushed), then
//! runs until SIGTERM/SIGINT. With `--instance` it publishes the plant's truth on `sim/truth` of
//! that instance (as the sim backend does), so evaluations see the same crane. SIGUSR1 resets the emulated MCU (as the UNO does when its port is opened):
//! queues, positions and the link's sync are lost; the crane itself stays where it is.
//!
//! The emulator's loop can be stalled by the machine (a VM stalls processes for tens of ms).
//! A real MCU receives by interrupt whatever its main loop does, so after a stall the bytes
//! that came meanwhile are taken as received when the stall began, and then the steps that
//! came due run at their own ticks (the plant sees them on time, as from an MCU that never
//! stalls). Answers go out after the stall, so to the host it looks like a link that answered
//! late. A segment that the host itself sent after its first step was due is still started
//! late and says so in `Queued`.
//! `--trace FILE` writes one line per `QueueStep` (tick, axis, queue depth, lead, start delay)
//! and per loop stall over 5 ms.

use crate::faults::{FaultRates, FaultyPipe};
use crate::openscale::{self, Unit};
use crate::pty::Pty;
use crate::Emulator;
use anyhow::{anyhow, Context, Result};
use cbrc_hal::sim_backend::SimBackend;
use cbrc_mcu_proto::CLOCK_HZ;
use cbrc_model::config::CraneConfig;
use clap::Parser;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The cbrc MCU and OpenScale emulator.
#[derive(Debug, Parser)]
#[command(name = "cbrc-mcu-emu", version)]
struct Args {
    /// Crane configuration (TOML); default: the embedded prototype.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Start position `X,Y` (m, crane frame).
    #[arg(long, default_value = "0,0", allow_hyphen_values = true)]
    start: String,
    /// Seed of the plant's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Unit the OpenScale boards print: kg or lbs.
    #[arg(long, default_value = "kg")]
    unit: String,
    /// Print the raw HX711 field in the OpenScale lines.
    #[arg(long)]
    raw: bool,
    /// Frames dropped, per mille, each direction.
    #[arg(long, default_value_t = 0)]
    drop: u32,
    /// Frames duplicated, per mille, each direction.
    #[arg(long, default_value_t = 0)]
    duplicate: u32,
    /// Frames with a flipped bit, per mille, each direction.
    #[arg(long, default_value_t = 0)]
    corrupt: u32,
    /// Frames held back behind the next one (reordered), per mille, each direction.
    #[arg(long, default_value_t = 0)]
    reorder: u32,
    /// Garbage bytes sent when the host first talks (as a bootloader's noise).
    #[arg(long, default_value_t = 0)]
    garbage: usize,
    /// Seed of the link faults.
    #[arg(long, default_value_t = 7)]
    fault_seed: u64,
    /// Publish the plant's truth on `cbrc/<instance>/sim/truth`.
    #[arg(long)]
    instance: Option<String>,
    /// Real-time priority (SCHED_FIFO, 1 to 99; 0: the normal scheduler): the emulator stands in
    /// for a microcontroller, which never waits for a CPU. Needs CAP_SYS_NICE or root.
    #[arg(long, default_value_t = 0)]
    rt_priority: i32,
    /// Diagnosis: write every QueueStep taken (MCU tick, axis, segments queued before it, lead
    /// of the queue in ms, start delay in ticks) and every loop stall over 5 ms to FILE.
    #[arg(long, value_name = "FILE")]
    trace: Option<PathBuf>,
}

/// A loop gap longer than this is a stall of the process (its loop sleeps 0.2 ms).
const STALL_GAP: Duration = Duration::from_millis(2);

/// The MCU clock's tick at `t` since the start.
fn ticks_of(t: Duration) -> u64 {
    (t.as_nanos() * CLOCK_HZ as u128 / 1_000_000_000) as u64
}

static STOP: AtomicBool = AtomicBool::new(false);
static RESET: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}
extern "C" fn on_reset(_: libc::c_int) {
    RESET.store(true, Ordering::Relaxed);
}

fn parse_xy(s: &str) -> Result<[f64; 2]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow!("--start {s:?}: {e}; expected X,Y in metres"))?;
    match v.as_slice() {
        [x, y] if x.is_finite() && y.is_finite() => Ok([*x, *y]),
        _ => Err(anyhow!("--start {s:?}: expected X,Y in metres")),
    }
}

/// Runs the emulator with the command line of this process; exit code 2 for bad input.
pub fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("cbrc-mcu-emu: error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run() -> Result<()> {
    let args = Args::parse();
    let unit = match args.unit.as_str() {
        "kg" => Unit::Kg,
        "lbs" => Unit::Lbs,
        u => return Err(anyhow!("--unit {u:?}: allowed kg or lbs")),
    };
    for (name, v) in [
        ("--drop", args.drop),
        ("--duplicate", args.duplicate),
        ("--corrupt", args.corrupt),
        ("--reorder", args.reorder),
    ] {
        if v > 1000 {
            return Err(anyhow!("{name} {v}: per mille, allowed 0 to 1000"));
        }
    }
    let cfg = match &args.config {
        None => CraneConfig::prototype(),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read config {}", p.display()))?;
            CraneConfig::from_toml(&text, &p.display().to_string())?
        }
    };
    if !(0..=99).contains(&args.rt_priority) {
        return Err(anyhow!("--rt-priority {}: allowed 0 (off) to 99", args.rt_priority));
    }
    if args.rt_priority > 0 {
        if let Err(e) = cbrc_hal::timing::request_realtime(args.rt_priority) {
            eprintln!("cbrc-mcu-emu: running without real-time scheduling: {e}");
        }
    }
    let dt_s = 0.001;
    let mut plant = SimBackend::new(&cfg, parse_xy(&args.start)?, dt_s, args.seed)?;
    // SAFETY: the handlers only store to atomics.
    unsafe {
        libc::signal(libc::SIGTERM, on_stop as *const () as libc::sighandler_t);
        libc::signal(libc::SIGINT, on_stop as *const () as libc::sighandler_t);
        libc::signal(libc::SIGUSR1, on_reset as *const () as libc::sighandler_t);
    }
    let truth = match &args.instance {
        Some(i) => {
            let node = cbrc_ipc::node("cbrc-mcu-emu")?;
            let p = cbrc_ipc::publisher::<cbrc_shm_schema::SimTruth>(&node, i, cbrc_shm_schema::topic::SIM_TRUTH)?;
            Some((node, p))
        }
        None => None,
    };
    let mut truth_seq = 0u64;
    let mcu_pty = Pty::open().context("cannot open a pseudo-terminal")?;
    let scales: Vec<Pty> =
        (0..cfg.load_cells.len()).map(|_| Pty::open()).collect::<std::io::Result<_>>().context("pseudo-terminal")?;
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "MCU {}", mcu_pty.path())?;
        for (i, s) in scales.iter().enumerate() {
            writeln!(out, "SCALE {i} {}", s.path())?;
        }
        writeln!(out, "READY")?;
        out.flush()?;
    }
    let rates = FaultRates { drop: args.drop, duplicate: args.duplicate, corrupt: args.corrupt, reorder: args.reorder };
    let mut pipe_in = FaultyPipe::new(rates, args.fault_seed);
    let mut pipe_out = FaultyPipe::new(rates, args.fault_seed.rotate_left(21));
    let mut trace = match &args.trace {
        Some(p) => {
            Some(std::io::BufWriter::new(std::fs::File::create(p).with_context(|| format!("--trace {}", p.display()))?))
        }
        None => None,
    };
    let mut mcu = Emulator::new();
    mcu.set_tracing(trace.is_some());
    let mut base_steps = plant.steps();
    let mut last_loop = Duration::ZERO;
    let t0 = Instant::now();
    let mut buf = [0u8; 1024];
    let (mut raw_in, mut faulty_in, mut out, mut faulty_out) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut garbage_left = args.garbage;
    let mut rng = args.fault_seed | 1;
    for s in &scales {
        s.write(openscale::banner(unit).as_bytes())?;
    }
    let mut next_plant = Duration::ZERO;
    // A board that received `x` shows its menu and stops streaming (as the real one does).
    let mut in_menu = vec![false; scales.len()];
    while !STOP.load(Ordering::Relaxed) {
        if RESET.swap(false, Ordering::Relaxed) {
            mcu = Emulator::new();
            mcu.set_tracing(trace.is_some());
            base_steps = plant.steps();
            eprintln!("cbrc-mcu-emu: MCU reset");
        }
        let elapsed = t0.elapsed();
        let now_ticks = ticks_of(elapsed);
        if let Some(f) = &mut trace {
            let gap = elapsed.saturating_sub(last_loop);
            if gap > Duration::from_millis(5) {
                writeln!(f, "stall {:.1} ms until tick {now_ticks}", gap.as_secs_f64() * 1e3)?;
            }
        }
        // A real MCU's UART takes bytes by interrupt as they come, whatever its main loop does.
        // After a stall of this process (not of an MCU: of the machine), the bytes that came
        // meanwhile count as received when the stall began (the earliest they can have come),
        // and only then are the stall's periods run: a segment the host sent in time is queued
        // before its first step is due, as on the real board. Otherwise the plant first, then
        // the link at the current tick.
        let stalled = elapsed.saturating_sub(last_loop) > STALL_GAP;
        let io_ticks = if stalled { ticks_of(last_loop) } else { now_ticks };
        last_loop = elapsed;
        for phase in 0..2 {
            if (phase == 0) != stalled {
                // The plant in 1 ms steps up to now, the MCU's steps executed up to each step's instant
                // (a late loop catches up without bunching the steps).
                while next_plant <= elapsed {
                    let plant_ticks = ticks_of(next_plant);
                    mcu.advance(plant_ticks, |_, _, _| {});
                    next_plant += Duration::from_secs_f64(dt_s);
                    let p = mcu.positions();
                    let targets = [base_steps[0] + p[0] as i64, base_steps[1] + p[1] as i64];
                    if let Err(e) = plant.step(dt_s, targets) {
                        eprintln!("cbrc-mcu-emu: plant: {e}");
                    }
                    if let Some((_, p)) = &truth {
                        truth_seq += 1;
                        let _ = p.send_copy(plant.truth_msg(cbrc_hal::timing::monotonic_ns(), truth_seq));
                    }
                    for s in plant.samples() {
                        if in_menu.get(s.cell).copied().unwrap_or(true) {
                            continue;
                        }
                        if let Some(pty) = scales.get(s.cell) {
                            let raw = args.raw.then_some(s.raw_counts);
                            pty.write(
                                openscale::line(next_plant.as_millis() as u64, s.value_n, unit, raw, 24.5).as_bytes(),
                            )?;
                        }
                    }
                }
            } else {
                raw_in.clear();
                loop {
                    let n = mcu_pty.read(&mut buf)?;
                    if n == 0 {
                        break;
                    }
                    raw_in.extend_from_slice(&buf[..n]);
                }
                if !raw_in.is_empty() && garbage_left > 0 {
                    let g: Vec<u8> = (0..garbage_left)
                        .map(|_| {
                            rng ^= rng << 13;
                            rng ^= rng >> 7;
                            rng ^= rng << 17;
                            (rng >> 24) as u8
                        })
                        .collect();
                    mcu_pty.write(&g)?;
                    garbage_left = 0;
                }
                faulty_in.clear();
                pipe_in.pass(&raw_in, &mut faulty_in);
                if raw_in.is_empty() {
                    pipe_in.flush(&mut faulty_in);
                }
                out.clear();
                // Steps due by then first, so an answer's positions are those at its clock.
                mcu.advance(io_ticks, |_, _, _| {});
                mcu.receive(&faulty_in, io_ticks, &mut out);
                if let Some(last) = mcu.watchdog(io_ticks) {
                    eprintln!("cbrc-mcu-emu: watchdog: no valid frame from tick {last} to {io_ticks}: motors off");
                }
                if let Some(f) = &mut trace {
                    for q in mcu.take_trace() {
                        let lead_ms =
                            q.end_before.map_or(f64::NAN, |e| (e as f64 - q.now_ticks as f64) * 1e3 / CLOCK_HZ as f64);
                        writeln!(
                            f,
                            "queue tick {} axis {} queued {} lead {lead_ms:.1} ms start_delay {}",
                            q.now_ticks, q.axis, q.queued_before, q.start_delay_ticks
                        )?;
                    }
                }
                faulty_out.clear();
                pipe_out.pass(&out, &mut faulty_out);
                if out.is_empty() {
                    pipe_out.flush(&mut faulty_out);
                }
                if !faulty_out.is_empty() {
                    mcu_pty.write(&faulty_out)?;
                }
            }
        }
        for (i, pty) in scales.iter().enumerate() {
            let n = pty.read(&mut buf)?;
            if !in_menu[i] && buf[..n].contains(&b'x') {
                in_menu[i] = true;
                eprintln!("cbrc-mcu-emu: scale {i} received x: menu open, stream stopped");
                pty.write(openscale::MENU.as_bytes())?;
            }
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    if let Some(f) = &mut trace {
        f.flush()?;
    }
    eprintln!(
        "cbrc-mcu-emu: stopped; steps executed {:?}, late starts {}, link faults in {:?} out {:?}",
        mcu.steps_executed, mcu.late_starts, pipe_in.counts, pipe_out.counts
    );
    Ok(())
}
