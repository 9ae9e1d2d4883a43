//! The `cbrc-mcu-emu` process (its binary is a thin wrapper in the `cbrc` crate): the MCU protocol on a pseudo-terminal, its motors driving the plant simulator,
//! and one OpenScale emulator per configured load cell on its own pseudo-terminal.
//!
//! Prints `MCU <path>`, then `SCALE <cell> <path>` lines, then `READY` on stdout (flushed), then
//! runs until SIGTERM/SIGINT. With `--instance` it publishes the plant's truth on `sim/truth` of
//! that instance (as the sim backend does), so evaluations see the same crane. SIGUSR1 resets the emulated MCU (as the UNO does when its port is opened):
//! queues, positions and the link's sync are lost; the crane itself stays where it is.
//!
//! The emulator's loop can be stalled by the machine (a VM stalls processes for tens of ms).
//! A real MCU receives by interrupt whatever its main loop does, so after a stall the steps
//! that came due run at their own ticks (the plant sees them on time, as from an MCU that never
//! stalls) and the bytes that came meanwhile are received during those periods at the line's
//! rate from the stall's start. Answers go out after the stall, so to the host it looks like a
//! link that answered late. A segment that the host itself sent after its first step was due is still started
//! late and says so in `Queued`.
//! `--trace FILE` writes one line per `QueueStep` (tick, axis, queue depth, lead, start delay)
//! and per loop stall over 5 ms; the file is created before `READY` (a trace that cannot be
//! written fails the start, not the running emulator). A SIGUSR1 reset prints the step counters
//! it lost on stderr (as the host reads them, and as steps since boot), and the exit line the
//! crane's motor steps (the plant's: the truth) beside the counters.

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

/// Bytes the serial line carries in 1 ms at the protocol's 250000 baud (10 bits a byte).
const LINE_BYTES_PER_MS: usize = 25;

/// Reads what the host sent, injects the configured garbage and link faults, and appends the
/// bytes the MCU is to receive to `to_mcu`.
fn read_link(
    pty: &Pty,
    buf: &mut [u8],
    raw_in: &mut Vec<u8>,
    garbage_left: &mut usize,
    rng: &mut u64,
    pipe_in: &mut FaultyPipe,
    to_mcu: &mut Vec<u8>,
) -> Result<()> {
    raw_in.clear();
    loop {
        let n = pty.read(buf)?;
        if n == 0 {
            break;
        }
        raw_in.extend_from_slice(&buf[..n]);
    }
    if !raw_in.is_empty() && *garbage_left > 0 {
        let g: Vec<u8> = (0..*garbage_left)
            .map(|_| {
                *rng ^= *rng << 13;
                *rng ^= *rng >> 7;
                *rng ^= *rng << 17;
                (*rng >> 24) as u8
            })
            .collect();
        pty.write(&g)?;
        *garbage_left = 0;
    }
    pipe_in.pass(raw_in, to_mcu);
    if raw_in.is_empty() {
        pipe_in.flush(to_mcu);
    }
    Ok(())
}

/// The MCU's side of the serial line.
struct Link<'a> {
    mcu: &'a mut Emulator,
    pty: &'a Pty,
    pipe_out: &'a mut FaultyPipe,
    out: &'a mut Vec<u8>,
    faulty_out: &'a mut Vec<u8>,
    trace: Option<&'a mut std::io::BufWriter<std::fs::File>>,
}

impl Link<'_> {
    /// The MCU at `ticks`: executes the steps due by then (so an answer's positions are those
    /// at its clock), receives `bytes`, checks its watchdog, and sends its answers.
    fn answer(&mut self, bytes: &[u8], ticks: u64) -> Result<()> {
        self.out.clear();
        self.mcu.advance(ticks, |_, _, _| {});
        self.mcu.receive(bytes, ticks, self.out);
        if let Some(last) = self.mcu.watchdog(ticks) {
            eprintln!("cbrc-mcu-emu: watchdog: no valid frame from tick {last} to {ticks}: motors off");
        }
        if let Some(f) = self.trace.as_deref_mut() {
            for q in self.mcu.take_trace() {
                let lead_ms =
                    q.end_before.map_or(f64::NAN, |e| (e as f64 - q.now_ticks as f64) * 1e3 / CLOCK_HZ as f64);
                writeln!(
                    f,
                    "queue tick {} axis {} queued {} lead {lead_ms:.1} ms start_delay {}",
                    q.now_ticks, q.axis, q.queued_before, q.start_delay_ticks
                )?;
            }
        }
        self.faulty_out.clear();
        self.pipe_out.pass(self.out, self.faulty_out);
        if self.out.is_empty() {
            self.pipe_out.flush(self.faulty_out);
        }
        if !self.faulty_out.is_empty() {
            self.pty.write(self.faulty_out)?;
        }
        Ok(())
    }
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
            let text = cbrc_ipc::read_config_text(p)?;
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
    // Everything that can fail is done before READY: a supervisor that reads READY may take the
    // emulator for up.
    let mut trace = match &args.trace {
        Some(p) => {
            Some(std::io::BufWriter::new(std::fs::File::create(p).with_context(|| format!("--trace {}", p.display()))?))
        }
        None => None,
    };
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
    // The emulated MCU steps as its simulated crane does (the configuration's mode).
    let step_mode = cfg.axes.x.step_mode.steps_per_full_step() as u8;
    let mut mcu = Emulator::new();
    mcu.set_step_mode(step_mode);
    mcu.set_tracing(trace.is_some());
    let mut base_steps = plant.steps();
    let mut last_loop = Duration::ZERO;
    let t0 = Instant::now();
    let mut buf = [0u8; 1024];
    let (mut raw_in, mut pending, mut out, mut faulty_out) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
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
            // Where the motors were, for a test to compare with what the host makes of it: the
            // counters as `Position` read them (in the host's frame once it set them), and the
            // steps since boot (the counters without `SetPosition`'s offset: what the reset
            // loses, in the emulator's own count; the line tests parse).
            let (counters, set, motors) = (mcu.positions(), mcu.position_set(), mcu.motor_steps());
            mcu = Emulator::new();
            mcu.set_step_mode(step_mode);
            mcu.set_tracing(trace.is_some());
            base_steps = plant.steps();
            eprintln!(
                "cbrc-mcu-emu: MCU reset with its counters at {counters:?} ({}), the crane at motor steps {base_steps:?}",
                if set { "set by the host" } else { "from its boot" }
            );
            eprintln!("cbrc-mcu-emu: MCU reset; step counters were [{}, {}]", motors[0], motors[1]);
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
        // After a stall of this process (of the machine, not of an MCU), the bytes that came
        // meanwhile are handed to the MCU during the stall's periods at the line's rate from
        // the stall's start (the earliest they can have come), each period's steps executed
        // first: a segment the host sent in time is queued before its first step is due, and
        // the queue frees as it would have. Otherwise the plant first, then the link now.
        let stalled = elapsed.saturating_sub(last_loop) > STALL_GAP;
        last_loop = elapsed;
        let mut link = Link {
            mcu: &mut mcu,
            pty: &mcu_pty,
            pipe_out: &mut pipe_out,
            out: &mut out,
            faulty_out: &mut faulty_out,
            trace: trace.as_mut(),
        };
        pending.clear();
        if stalled {
            read_link(&mcu_pty, &mut buf, &mut raw_in, &mut garbage_left, &mut rng, &mut pipe_in, &mut pending)?;
        }
        let mut delivered = 0;
        // The plant in 1 ms steps up to now, the MCU's steps executed up to each step's instant
        // (a late loop catches up without bunching the steps).
        while next_plant <= elapsed {
            let plant_ticks = ticks_of(next_plant);
            if stalled {
                let chunk = &pending[delivered..(delivered + LINE_BYTES_PER_MS).min(pending.len())];
                delivered += chunk.len();
                link.answer(chunk, plant_ticks)?;
            }
            link.mcu.advance(plant_ticks, |_, _, _| {});
            next_plant += Duration::from_secs_f64(dt_s);
            // The motors' own steps drive the crane (`SetPosition` sets the counters only).
            let p = link.mcu.motor_steps();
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
                    pty.write(openscale::line(next_plant.as_millis() as u64, s.value_n, unit, raw, 24.5).as_bytes())?;
                }
            }
        }
        if !stalled {
            read_link(&mcu_pty, &mut buf, &mut raw_in, &mut garbage_left, &mut rng, &mut pipe_in, &mut pending)?;
        }
        link.answer(&pending[delivered..], now_ticks)?;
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
    // The crane's step position (the plant's, the truth) and the MCU's counters: a test compares
    // them with what the host made of them.
    let motors = plant.steps();
    eprintln!(
        "cbrc-mcu-emu: stopped; steps executed {:?}, motor steps [{}, {}], step counters {:?}, late starts {}, link \
         faults in {:?} out {:?}",
        mcu.steps_executed,
        motors[0],
        motors[1],
        mcu.positions(),
        mcu.late_starts,
        pipe_in.counts,
        pipe_out.counts
    );
    Ok(())
}
