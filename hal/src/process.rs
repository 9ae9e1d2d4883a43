//! The `cbrc-hal` process (its binary is a thin wrapper in the `cbrc` crate). Owns the control loop (default 1 kHz, absolute-deadline
//! sleeps), executes the planner's trajectories on the backend (the simulated crane by
//! default), publishes `hal/steps`, `hal/tension`, `hal/status` and `sim/truth`, serves
//! `cmd/hal` (reset, stop, e-stop) and keeps the lifecycle and safety rules of DESIGN.md §4.
//!
//! Hot path: everything is created before the loop; a cycle polls the ports, runs the
//! controller, steps the backend and publishes, without allocating or blocking. Its lines
//! (lifecycle changes and faults, which are rare) are queued to a thread that writes stderr
//! ([`cbrc_ipc::stderr_log`]): a stderr nobody reads drops lines, counted, instead of stopping the
//! loop. On SIGTERM or SIGINT the axes
//! are brought to rest within the limits first; with the serial backend the MCU is then
//! disabled (coils off on purpose, waiting at most [`EXIT_DISABLE_TIMEOUT`] for its answer, so
//! it is not left to trip its watchdog and latch WATCHDOG), then the process exits.
//!
//! Fault lines name the bits ([`crate::fault_names::hal_fault_names`]) and, for the serial
//! backend, say why ([`SerialBackend::diagnosis`]). When the serial backend rebases its schedule
//! on the MCU (a reconnection, an MCU reset, a disable, an e-stop, a reset) the controller is
//! rebased with it ([`Controller::rebase`]), so it holds where the crane is.
//!
//! A HAL restarted by the supervisor (`--restarted`) does not know where the crane is: it
//! assumes the last step counts the previous HAL published (`--last-steps`, which the supervisor
//! passes when it read them; the sim backend's plant is recreated there), or `--start` when
//! they are not known, and comes up in `Fault` with `POSITION_UNVERIFIED`. With the serial
//! backend the MCU is asked first: one that has not reset went on executing the queue the
//! previous HAL left, and its own counters, read once it is idle, are where the motors are
//! ([`crate::serial_backend::RestartPosition`]); one that reset cannot tell, and the previous
//! HAL's counts are assumed with the bound of the motion it may have queued. Only an operator's
//! `reset` clears the fault (refused until the MCU has answered), and its reply says what
//! position is taken.

use crate::control::{ControlParams, Controller};
use crate::fault_names::hal_fault_names;
use crate::interp::AxisState;
use crate::lifecycle::Event;
use crate::openscale::Calibration;
use crate::serial_backend::{RestartPosition, SerialBackend, SerialConfig};
use crate::sim_backend::SimBackend;
use crate::stop::BrakeLimits;
use crate::timing::{monotonic_ns, Deadline, PeriodStats, SlotCounter};
use anyhow::{anyhow, Result};
use cbrc_ipc::say;
use cbrc_ipc::stderr_log::with_logger;
use cbrc_model::config::{Axis, CraneConfig};
use cbrc_model::hmcm::ArcModel;
use cbrc_shm_schema::{
    command, fault, put_cut_text, topic, CommandRecord, CommandReply, HalState, HalStatus, HalSteps, HalTension,
    PlannerStatus, SimTruth, Trajectory, REPLY_TEXT_BYTES,
};
use clap::Parser;
use std::path::PathBuf;

/// The cbrc HAL process.
#[derive(Debug, Parser)]
#[command(name = "cbrc-hal", version)]
struct Args {
    /// Instance name (services `cbrc/<instance>/...`); default $CBRC_INSTANCE or crane0.
    #[arg(long)]
    instance: Option<String>,
    /// Crane configuration (TOML); default: the embedded prototype.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Backend: "sim" (the simulated crane) or "serial" (the MCU on --port, OpenScale boards on --load-cell).
    #[arg(long, default_value = "sim")]
    backend: String,
    /// Serial backend: the MCU's port (e.g. /dev/ttyACM0, or a pty of cbrc-mcu-emu).
    #[arg(long, value_name = "PATH")]
    port: Option<PathBuf>,
    /// Serial backend: the MCU's baud rate.
    #[arg(long, default_value_t = cbrc_mcu_proto::BAUD)]
    baud: u32,
    /// Serial backend: wait after opening the MCU port (ms); the UNO resets on open (1500), a pty needs 0.
    #[arg(long, default_value_t = 1500)]
    open_delay_ms: u64,
    /// Serial backend: an OpenScale board's port, one per configured load cell, in order.
    #[arg(long = "load-cell", value_name = "PATH")]
    load_cells: Vec<PathBuf>,
    /// Serial backend: the OpenScale boards' baud rate.
    #[arg(long, default_value_t = 9600)]
    load_cell_baud: u32,
    /// Serial backend: the OpenScale reading with the cable unloaded (board units), for every
    /// cell; default: each cell's `tare` in the configuration.
    #[arg(long, allow_hyphen_values = true)]
    load_cell_tare: Option<f64>,
    /// Serial backend: newtons per board unit, for every cell; default: each cell's
    /// `scale_n_per_unit` in the configuration (else the unit's weight, 9.80665 N/kg or 4.448 N/lb).
    #[arg(long, allow_hyphen_values = true)]
    load_cell_scale: Option<f64>,
    /// Control rate (Hz), 100 to 5000.
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Start position of the sim backend `X,Y` (m, crane frame).
    #[arg(long, default_value = "0,0", allow_hyphen_values = true)]
    start: String,
    /// Started again after this instance's HAL died (the supervisor says so): the position is
    /// not known, the HAL comes up in fault POSITION_UNVERIFIED until a reset.
    #[arg(long)]
    restarted: bool,
    /// With --restarted: the last step counts `X,Y` the previous HAL published; the crane is
    /// assumed there (instead of at --start).
    #[arg(long, value_name = "X,Y", allow_hyphen_values = true, requires = "restarted")]
    last_steps: Option<String>,
    /// Seed of the sim backend's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Planner heartbeat timeout (ms): moving without planner status this long brings the axes to rest.
    #[arg(long, default_value_t = 500)]
    planner_timeout_ms: u64,
    /// Real-time priority of the control loop (SCHED_FIFO, 1 to 99; 0: the normal scheduler).
    /// Needs CAP_SYS_NICE or root; without it the loop runs normally and says so once.
    #[arg(long, default_value_t = 80)]
    rt_priority: i32,
}

fn load_config(path: Option<&std::path::Path>) -> Result<CraneConfig> {
    match path {
        None => Ok(CraneConfig::prototype()),
        Some(p) => {
            let text = cbrc_ipc::read_config_text(p)?;
            Ok(CraneConfig::from_toml(&text, &p.display().to_string())?)
        }
    }
}

/// The calibration of each configured load cell's OpenScale board: the configuration's `tare`
/// and `scale_n_per_unit`, each overridden for every cell by the command line when given.
fn load_cell_calibrations(cfg: &CraneConfig, tare: Option<f64>, scale: Option<f64>) -> Result<Vec<Calibration>> {
    cfg.load_cells
        .iter()
        .map(|c| {
            let cal = Calibration { tare: tare.unwrap_or(c.tare), scale_n_per_unit: scale.or(c.scale_n_per_unit) };
            cal.validate()?;
            Ok(cal)
        })
        .collect()
}

/// `X,Y` of option `opt`: two values, `unit` naming them in the error.
fn parse_pair<T: std::str::FromStr + Copy>(opt: &str, s: &str, unit: &str) -> Result<[T; 2]>
where
    T::Err: std::fmt::Display,
{
    let v: Vec<T> = s
        .split(',')
        .map(|p| p.trim().parse::<T>())
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow!("{opt} {s:?}: {e}"))?;
    match v.as_slice() {
        [x, y] => Ok([*x, *y]),
        _ => Err(anyhow!("{opt} {s:?}: expected X,Y in {unit}")),
    }
}

fn parse_xy(s: &str) -> Result<[f64; 2]> {
    match parse_pair::<f64>("--start", s, "metres")? {
        [x, y] if x.is_finite() && y.is_finite() => Ok([x, y]),
        _ => Err(anyhow!("--start {s:?}: expected X,Y in metres")),
    }
}

/// The reply to a `stop` that has nothing to start: braking already (a second `stop`), or at
/// rest. `None` while moving: the stop brings the axes to rest.
fn stop_needs_no_event(state: HalState) -> Option<&'static str> {
    match state {
        HalState::Moving => None,
        HalState::Stopping => Some("already stopping: the axes are braking to rest"),
        _ => Some("already at rest"),
    }
}

/// `--last-steps X,Y`: two step counts.
fn parse_steps(s: &str) -> Result<[i64; 2]> {
    parse_pair("--last-steps", s, "motor steps")
}

/// Checks `--start` (as given: `text`) against the working range of each module.
fn check_start(cfg: &CraneConfig, text: &str, start_m: [f64; 2]) -> Result<()> {
    for (i, axis) in [Axis::X, Axis::Y].into_iter().enumerate() {
        let m = cfg.modules.get(axis);
        let v = start_m[i];
        if !(m.working_min_m..=m.working_max_m).contains(&v) {
            return Err(anyhow!(
                "--start {text:?}: {} = {v} m is out of range: allowed [{}, {}] m (modules.{}.working_min_m to \
                 working_max_m of the configuration)",
                axis.name(),
                m.working_min_m,
                m.working_max_m,
                axis.name()
            ));
        }
    }
    Ok(())
}

/// The control parameters of a configuration at a control period (the HAL process's; also
/// used by lockstep simulations that run the same control logic).
pub fn control_params(cfg: &CraneConfig, period_s: f64) -> Result<ControlParams> {
    let mut rad_per_step = [0.0; 2];
    let mut brake = [BrakeLimits { jerk_max_rad_s3: 1.0, accel_max_rad_s2: 1.0 }; 2];
    let mut alpha_range_rad = [(0.0, 0.0); 2];
    for (i, axis) in [Axis::X, Axis::Y].into_iter().enumerate() {
        let a = cfg.axes.get(axis);
        let m = cfg.modules.get(axis);
        rad_per_step[i] = a.drum_rad_per_step();
        brake[i] = BrakeLimits { jerk_max_rad_s3: a.jerk_max_rad_s3, accel_max_rad_s2: a.ddalpha_max_rad_s2 };
        let g = m.hmcm();
        // α grows towards −x: the working maximum is the smallest angle.
        let lo = g.inverse_kinematics(m.working_max_m, ArcModel::Exact)?.v;
        let hi = g.inverse_kinematics(m.working_min_m, ArcModel::Exact)?.v;
        alpha_range_rad[i] = (lo, hi);
    }
    Ok(ControlParams {
        period_s,
        rad_per_step,
        brake,
        alpha_range_rad,
        start_tolerance_rad: 0.6 * rad_per_step[0].max(rad_per_step[1]),
    })
}

/// The crane behind the HAL.
enum Backend {
    Sim(Box<SimBackend>),
    Serial(Box<SerialBackend>),
}

/// The commanded drum states on their way to the crane: the serial backend's controller runs
/// the lead ahead of the crane, so what it commanded for `sched` is executed at `sched`; this
/// delay line gives `hal/steps` the state commanded for now (the executed steps' time). The
/// estimator's tracking law compares them: with the MCU queue's lead in between, it would take
/// the lag for a swing (with a 500 ms lead, a serial-emu demo's move was refused for a swing
/// estimate of 5.8 rad).
/// Fixed capacity, allocated once: no allocation in the loop.
struct CommandDelay {
    ring: std::collections::VecDeque<(u64, [AxisState; 2])>,
    /// Before anything commanded is due: the state at the start.
    initial: [AxisState; 2],
}

impl CommandDelay {
    fn new(lead_ns: u64, period_ns: u64, initial: [AxisState; 2]) -> Self {
        let cap = (2 * (lead_ns / period_ns.max(1)) + MAX_CATCH_UP_PERIODS + 16) as usize;
        Self { ring: std::collections::VecDeque::with_capacity(cap), initial }
    }

    /// `cmd` is executed at `at_ns` (times never go back).
    fn push(&mut self, at_ns: u64, cmd: [AxisState; 2]) {
        if self.ring.len() == self.ring.capacity() {
            self.ring.pop_front();
        }
        self.ring.push_back((at_ns, cmd));
    }

    /// Forgets what was commanded: from now on the state is `initial` (after a rebase).
    fn reset(&mut self, initial: [AxisState; 2]) {
        self.ring.clear();
        self.initial = initial;
    }

    /// The last state commanded for `now_ns` or before.
    fn at(&mut self, now_ns: u64) -> [AxisState; 2] {
        while self.ring.len() > 1 && self.ring[1].0 <= now_ns {
            self.ring.pop_front();
        }
        match self.ring.front() {
            Some(&(t, c)) if t <= now_ns => c,
            _ => self.initial,
        }
    }
}

/// The line of a restarted HAL once the MCU has answered: where the crane is taken to be and
/// why. `told`: the previous HAL's counts were given (else `--start` was assumed);
/// `queued_steps`: the most steps per axis the previous HAL may have queued.
fn say_restart_position(r: RestartPosition, told: bool, queued_steps: [i64; 2]) {
    let what = if told { "the previous HAL's last published step counts" } else { "--start" };
    match r {
        RestartPosition::McuCounts { counts, assumed } => say!(
            "cbrc-hal: restarted: the MCU has not reset (it kept the counters a host set): the crane is at the MCU's \
             step counts {},{}, not at {what} {},{} (it executed {},{} steps after them, the queue the previous HAL \
             left); fault POSITION_UNVERIFIED until a reset",
            counts[0],
            counts[1],
            assumed[0],
            assumed[1],
            counts[0] - assumed[0],
            counts[1] - assumed[1]
        ),
        RestartPosition::McuReset { assumed } => say!(
            "cbrc-hal: restarted: the MCU has reset since (its counters count from its boot): assuming {what} \
             {},{}, up to ±{},{} steps off (what the previous HAL may have queued: {} ms at the drums' top speed; more \
             if a drum turned with the coils off): check it; fault POSITION_UNVERIFIED until a reset",
            assumed[0],
            assumed[1],
            queued_steps[0],
            queued_steps[1],
            crate::serial_backend::QUEUED_AHEAD_NS / 1_000_000
        ),
    }
}

/// The longest wait for the MCU's answer to `Disable` on the way out.
pub const EXIT_DISABLE_TIMEOUT: std::time::Duration = std::time::Duration::from_millis(200);

/// Consecutive out-of-band samples of one load cell that make a slack or over-tension fault.
const SLACK_SAMPLES: u32 = 3;
/// Most missed control periods run after a late cycle (1 s at 1 kHz); a longer stall ends in
/// one long step of the simulated crane, or one long window of the MCU's schedule.
const MAX_CATCH_UP_PERIODS: u64 = 1000;

/// A command reply whose text is formatted straight into the message's fixed field: the
/// control loop answers commands without allocating (text past the field is cut).
fn reply(request_id: u64, accepted: bool, text: std::fmt::Arguments) -> CommandReply {
    /// The reply's text field, filled without allocating; a text that does not fit is cut at a
    /// character boundary and ends with the cut mark ([`put_cut_text`], as `put_text` does for
    /// the planner's).
    struct Field {
        bytes: [u8; REPLY_TEXT_BYTES],
        len: usize,
        cut: bool,
    }
    impl std::fmt::Write for Field {
        fn write_str(&mut self, s: &str) -> std::fmt::Result {
            for ch in s.chars() {
                let mut buf = [0u8; 4];
                let enc = ch.encode_utf8(&mut buf).as_bytes();
                if self.cut || self.len + enc.len() > self.bytes.len() {
                    self.cut = true;
                    return Ok(());
                }
                self.bytes[self.len..self.len + enc.len()].copy_from_slice(enc);
                self.len += enc.len();
            }
            Ok(())
        }
    }
    let mut f = Field { bytes: [0; REPLY_TEXT_BYTES], len: 0, cut: false };
    let _ = std::fmt::write(&mut f, text);
    if f.cut {
        // Whole characters only were written: the bytes are UTF-8.
        f.bytes = put_cut_text(std::str::from_utf8(&f.bytes[..f.len]).unwrap_or(""));
    }
    CommandReply { request_id, accepted: accepted as u64, code: 0, value: 0.0, text: f.bytes }
}

/// Runs the HAL process with the command line of this process; the exit code is 2 for
/// bad input and failures to start.
pub fn main() -> std::process::ExitCode {
    // Every line of the process goes through the logger, in order, so that neither the control
    // loop nor the MCU link's thread blocks on a stderr nobody reads.
    with_logger("cbrc-hal", || match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            say!("cbrc-hal: error: {e:#}");
            std::process::ExitCode::from(2)
        }
    })
}

fn run() -> Result<()> {
    let args = Args::parse();
    let terminating = cbrc_ipc::install_termination_flag();
    let serial = match args.backend.as_str() {
        "sim" => false,
        "serial" => true,
        b => return Err(anyhow!("--backend {b:?} is not available: allowed \"sim\" or \"serial\"")),
    };
    if serial && args.port.is_none() {
        return Err(anyhow!("--backend serial needs --port PATH (the MCU's serial port)"));
    }
    if !serial && (args.port.is_some() || !args.load_cells.is_empty()) {
        return Err(anyhow!("--port and --load-cell are for --backend serial"));
    }
    if !(100.0..=5000.0).contains(&args.rate_hz) {
        return Err(anyhow!("--rate-hz {} is out of range: allowed 100 to 5000", args.rate_hz));
    }
    if !(0..=99).contains(&args.rt_priority) {
        return Err(anyhow!("--rt-priority {} is out of range: allowed 0 (off) to 99", args.rt_priority));
    }
    if serial {
        let range = (crate::serial_backend::BAUD_MIN, crate::serial_backend::BAUD_MAX);
        for (flag, baud) in [("--baud", args.baud), ("--load-cell-baud", args.load_cell_baud)] {
            if crate::serial_backend::check_baud("", baud).is_err() {
                return Err(anyhow!("{flag} {baud} is out of range: allowed {} to {}", range.0, range.1));
            }
        }
    }
    let cfg = load_config(args.config.as_deref())?;
    let instance = cbrc_ipc::instance(args.instance.as_deref())?;
    let period_ns = (1e9 / args.rate_hz).round() as u64;
    let period_s = period_ns as f64 * 1e-9;
    let params = control_params(&cfg, period_s)?;
    let start_m = parse_xy(&args.start)?;
    check_start(&cfg, &args.start, start_m)?;
    let mut start_steps = SimBackend::start_steps(&cfg, start_m)?;
    let last_steps = args.last_steps.as_deref().map(parse_steps).transpose()?;
    if let Some(last) = last_steps {
        start_steps = last;
    }
    // Everything is checked before the scheduling changes (and says so): the serial backend's
    // ports too, a port that cannot be opened is an error here, not a link down for ever.
    let serial_config = if serial {
        let calibrations = load_cell_calibrations(&cfg, args.load_cell_tare, args.load_cell_scale)?;
        let cable_codes =
            cfg.load_cells.iter().map(|c| c.cable_id().map_or(0, |(m, k)| cbrc_shm_schema::cable_code(m, k))).collect();
        let sc = SerialConfig {
            port: args.port.clone().unwrap_or_default(),
            baud: args.baud,
            open_delay_ms: args.open_delay_ms,
            load_cells: args.load_cells.clone(),
            load_cell_baud: args.load_cell_baud,
            calibrations,
            cable_codes,
        };
        SerialBackend::check_config(&sc)?;
        Some(sc)
    } else {
        None
    };
    // Before the backend starts its threads: the serial backend's I/O threads (the MCU link, the
    // load cells) inherit the control loop's SCHED_FIFO priority, so a busy machine cannot keep
    // them from the port for longer than the MCU queue's lead. They block on their ports between
    // bytes, as the loop sleeps between cycles.
    if args.rt_priority > 0 {
        match crate::timing::request_realtime(args.rt_priority) {
            Ok(()) => say!(
                "cbrc-hal: control loop (and the serial backend's I/O threads) at SCHED_FIFO priority {}, memory locked",
                args.rt_priority
            ),
            Err(e) => say!("cbrc-hal: running without real-time scheduling: {e}"),
        }
    }
    let mut backend = match &serial_config {
        Some(sc) => {
            // The MCU must step as configured (the firmware has one mode for both axes).
            let (x, y) = (cfg.axes.x.step_mode, cfg.axes.y.step_mode);
            let mode = (x == y).then(|| x.steps_per_full_step() as u8);
            Backend::Serial(Box::new(SerialBackend::with_step_mode(sc, mode, start_steps, monotonic_ns())?))
        }
        None => match last_steps {
            // The simulated crane restarts where the previous HAL left it.
            Some(last) => Backend::Sim(Box::new(SimBackend::at_steps(&cfg, last, period_s, args.seed)?)),
            None => Backend::Sim(Box::new(SimBackend::new(&cfg, start_m, period_s, args.seed)?)),
        },
    };
    let initial_steps = match &backend {
        Backend::Sim(s) => s.steps(),
        Backend::Serial(s) => s.planned(),
    };
    // A restarted HAL's serial backend takes the MCU's own counters when it kept them.
    if let (Backend::Serial(s), true) = (&mut backend, args.restarted) {
        s.set_restarted();
    }
    // The most steps the previous HAL may have queued beyond its last published counts: its
    // queue's reach at the drums' maximum speed.
    let queued_steps: [i64; 2] = [Axis::X, Axis::Y].map(|a| {
        let reach_s = crate::serial_backend::QUEUED_AHEAD_NS as f64 * 1e-9;
        (cfg.axes.get(a).dalpha_max_rad_s * reach_s / cfg.axes.get(a).drum_rad_per_step()).ceil() as i64
    });
    let mut restart_said = false;
    let mut ctl = Controller::new(params, initial_steps);
    // Restarted: the position is an assumption until an operator resets (and is told which).
    let mut unverified = args.restarted.then_some(last_steps);
    if let Some(last) = unverified {
        let _ = ctl.command(Event::Fault(fault::POSITION_UNVERIFIED));
        match last {
            Some(s) if serial => say!(
                "cbrc-hal: restarted: the previous HAL's last step counts were {},{}; the MCU's own counters are \
                 read once its axes are idle (the queue the previous HAL left runs out) and taken if it has not reset \
                 (unverified): fault POSITION_UNVERIFIED until a reset",
                s[0],
                s[1]
            ),
            Some(s) => say!(
                "cbrc-hal: restarted: assuming the crane is at the previous HAL's last step counts {},{} \
                 (unverified): fault POSITION_UNVERIFIED until a reset",
                s[0],
                s[1]
            ),
            None => say!(
                "cbrc-hal: restarted without the previous HAL's step counts: assuming the crane is at --start {} \
                 (unverified): fault POSITION_UNVERIFIED until a reset",
                args.start
            ),
        }
    }
    let mut delay = CommandDelay::new(crate::serial_backend::LEAD_NS, period_ns, ctl.commanded());
    let slack_n = 0.5 * cfg.limits.tension_min_n;
    let over_n = cfg.limits.tension_max_n;

    let node = cbrc_ipc::node("cbrc-hal")?;
    cbrc_ipc::cleanup_dead_nodes(&node);
    let pub_steps = cbrc_ipc::publisher::<HalSteps>(&node, &instance, topic::HAL_STEPS)?;
    let pub_tension = cbrc_ipc::publisher::<HalTension>(&node, &instance, topic::HAL_TENSION)?;
    let pub_status = cbrc_ipc::publisher::<HalStatus>(&node, &instance, topic::HAL_STATUS)?;
    let pub_truth = cbrc_ipc::publisher::<SimTruth>(&node, &instance, topic::SIM_TRUTH)?;
    let pub_commands = cbrc_ipc::publisher::<CommandRecord>(&node, &instance, topic::HAL_COMMANDS)?;
    let sub_traj = cbrc_ipc::subscriber::<Trajectory>(&node, &instance, topic::PLANNER_TRAJECTORY)?;
    let sub_planner = cbrc_ipc::subscriber::<PlannerStatus>(&node, &instance, topic::PLANNER_STATUS)?;
    let server = cbrc_ipc::command_server(&node, &instance, topic::CMD_HAL)?;
    // A trajectory published before this HAL started is not for it: drop the history.
    while let Ok(Some(_)) = sub_traj.receive() {}

    let mut stats = PeriodStats::default();
    let mut deadline = Deadline::new(period_ns);
    let start_ns = monotonic_ns();
    let (mut seq_steps, mut seq_tension, mut seq_status, mut seq_truth) = (0u64, 0u64, 0u64, 0u64);
    let mut seq_commands = 0u64;
    let mut estopped_in_motion = false;
    let (mut cycles, mut overruns, mut overrun_streak, mut rejected) = (0u64, 0u64, 0u64, 0u64);
    let mut last_woke = 0u64;
    let mut longest_gap_ns = 0u64;
    let mut last_status_ns = 0u64;
    let mut last_planner_ns = start_ns;
    let mut last_state = ctl.state();
    let mut stopping_for_exit = false;
    let mut out_of_band = [0u32; 8];
    let mut prev_cycle_ns = 0u64;
    let mut slots = SlotCounter::default();
    let mut busy_until_ns = 0u64;
    say!("cbrc-hal: instance {instance}, {} Hz, {} backend, state {}", args.rate_hz, args.backend, last_state.name());

    // Fault bits already reported on stderr since the last reset.
    let mut reported_faults = 0u64;
    loop {
        let tick = deadline.wait();
        let now = tick.woke_ns;
        // The serial backend's controller runs ahead of the clock by the queue's lead: what it
        // commands for `sched` is queued on the MCU now and executed then.
        let sched = if let Backend::Serial(s) = &mut backend {
            s.poll(now);
            if let Some(at) = s.take_rebase() {
                ctl.rebase(at);
                delay.reset(ctl.commanded());
            }
            if let (Some(r), false) = (s.restart_position(), restart_said) {
                restart_said = true;
                say_restart_position(r, last_steps.is_some(), queued_steps);
            }
            let bits = s.take_faults();
            if matches!(ctl.state(), HalState::Idle | HalState::Moving | HalState::Stopping) {
                // Running again after a reset: a fault seen again is news again.
                reported_faults = 0;
            }
            if bits != 0 {
                // One stderr line per new kind of fault (an off-path allocation), not one per
                // report: a dead port reports every 0.5 s, in Fault and in EStop alike.
                if bits & !reported_faults != 0 {
                    say!("cbrc-hal: serial backend fault {bits:#x} {} ({})", hal_fault_names(bits), s.diagnosis());
                    reported_faults |= bits;
                }
                let _ = ctl.command(Event::Fault(bits));
            }
            SerialBackend::schedule_time(now)
        } else {
            now
        };
        if last_woke != 0 {
            stats.record(now - last_woke);
            longest_gap_ns = longest_gap_ns.max(now - last_woke);
        }
        last_woke = now;
        if tick.overrun {
            overruns += 1;
            overrun_streak += 1;
            if overrun_streak == 20 {
                let _ = ctl.command(Event::Fault(fault::OVERRUN_STREAK));
            }
        } else {
            overrun_streak = 0;
        }

        // Commands take effect at this cycle boundary.
        while let Ok(Some(req)) = server.receive() {
            let c = *req;
            let (event, what) = match c.kind {
                command::RESET => (Some(Event::Reset), "reset"),
                command::STOP => (Some(Event::Stop), "stop"),
                command::ESTOP => (Some(Event::EStop), "estop"),
                _ => (None, "unknown"),
            };
            let stop_said = stop_needs_no_event(ctl.state());
            let r = match event {
                Some(Event::Stop) if stop_said.is_some() => {
                    reply(c.request_id, true, format_args!("{}", stop_said.unwrap_or_default()))
                }
                Some(Event::Reset)
                    if unverified.is_some()
                        && matches!(&backend, Backend::Serial(s) if s.restart_position().is_none()) =>
                {
                    reply(
                        c.request_id,
                        false,
                        format_args!(
                            "not reset: the MCU's step counters are not read yet (link down, or the old queue still \
                             runs): reset again"
                        ),
                    )
                }
                Some(ev) => {
                    let in_motion = matches!(ctl.state(), HalState::Moving | HalState::Stopping);
                    match ctl.command(ev) {
                        Ok(s) => {
                            if let Backend::Serial(b) = &mut backend {
                                match ev {
                                    Event::EStop => b.estop(),
                                    Event::Reset => b.reset_mcu(),
                                    _ => {}
                                }
                            }
                            // Steppers halted at speed can slip: the count may no longer be the
                            // position (the live tester's e-stop cost 24 steps, unflagged).
                            if ev == Event::EStop && in_motion {
                                estopped_in_motion = true;
                            }
                            let restart = match &backend {
                                Backend::Serial(b) => b.restart_position(),
                                Backend::Sim(_) => None,
                            };
                            if ev == Event::Reset && unverified.is_some() {
                                let assumed = unverified.take().flatten();
                                estopped_in_motion = false;
                                match (restart, assumed) {
                                    // Killed at rest: the MCU's counters are the last published ones.
                                    (Some(RestartPosition::McuCounts { counts, .. }), Some(st)) if counts == st => {
                                        reply(
                                            c.request_id,
                                            true,
                                            format_args!(
                                                "{what}: {}; after the restart the crane is assumed at the last step counts \
                                                 {},{} (the MCU's counters agree)",
                                                s.name(),
                                                st[0],
                                                st[1]
                                            ),
                                        )
                                    }
                                    (Some(RestartPosition::McuCounts { counts, .. }), _) => reply(
                                        c.request_id,
                                        true,
                                        format_args!(
                                            "{what}: {}; after the restart the crane is at the MCU's step counts {},{} (it had \
                                             not reset)",
                                            s.name(),
                                            counts[0],
                                            counts[1]
                                        ),
                                    ),
                                    (Some(RestartPosition::McuReset { assumed: a }), _) => reply(
                                        c.request_id,
                                        true,
                                        format_args!(
                                            "{what}: {}; after the restart the crane is assumed at the last step counts {},{} \
                                             (MCU reset: ±{},{} steps)",
                                            s.name(),
                                            a[0],
                                            a[1],
                                            queued_steps[0],
                                            queued_steps[1]
                                        ),
                                    ),
                                    (None, Some(st)) => reply(
                                        c.request_id,
                                        true,
                                        format_args!(
                                            "{what}: {}; after the restart the crane is assumed at the last step counts {},{}",
                                            s.name(),
                                            st[0],
                                            st[1]
                                        ),
                                    ),
                                    (None, None) => reply(
                                        c.request_id,
                                        true,
                                        format_args!(
                                            "{what}: {}; after the restart the crane is assumed at --start {} (counts unknown)",
                                            s.name(),
                                            args.start
                                        ),
                                    ),
                                }
                            } else if ev == Event::Reset && estopped_in_motion {
                                estopped_in_motion = false;
                                reply(
                                    c.request_id,
                                    true,
                                    format_args!(
                                        "{what}: {}; e-stopped in motion: steps may be lost (the estimator's step_loss flags say what it finds)",
                                        s.name()
                                    ),
                                )
                            } else {
                                reply(c.request_id, true, format_args!("{what}: {}", s.name()))
                            }
                        }
                        Err(e) => reply(c.request_id, false, format_args!("{e}")),
                    }
                }
                None => {
                    reply(c.request_id, false, format_args!("unknown command for the HAL: allowed reset, stop, estop"))
                }
            };
            let _ = req.send_copy(r);
            seq_commands += 1;
            let _ = pub_commands.send_copy(CommandRecord { t_ns: now, seq: seq_commands, request: c, reply: r });
        }
        while let Ok(Some(_)) = sub_planner.receive() {
            last_planner_ns = now;
        }
        let mut newest: Option<iceoryx2::sample::Sample<cbrc_ipc::Svc, Trajectory, ()>> = None;
        while let Ok(Some(t)) = sub_traj.receive() {
            newest = Some(t);
        }
        if let Some(t) = newest {
            let loaded = if stopping_for_exit {
                say!("cbrc-hal: plan {} refused: the HAL is stopping to exit", t.plan_id);
                false
            } else {
                match ctl.load_trajectory(&t, t.start_t_ns.max(sched)) {
                    Ok(()) => true,
                    Err(e) => {
                        // Queued to the logger thread, formatted in place: no allocation, no blocking.
                        say!("cbrc-hal: plan {} refused: {e}", t.plan_id);
                        false
                    }
                }
            };
            if !loaded {
                rejected += 1;
            }
        }
        if ctl.state() == HalState::Moving && now.saturating_sub(last_planner_ns) > args.planner_timeout_ms * 1_000_000
        {
            let _ = ctl.command(Event::Stop);
        }
        if terminating() && !stopping_for_exit {
            stopping_for_exit = true;
            if ctl.state() == HalState::Moving {
                let _ = ctl.command(Event::Stop);
            }
        }

        // When this loop was late (a stall of the host), the periods it missed are run now, one
        // by one at their own times. The sim backend is the MCU too: it executes them as an MCU
        // would have executed its queue meanwhile, so the simulated crane moves as it would
        // have without the stall. The serial backend schedules them `lead` ahead as usual, so a
        // stall shorter than the lead changes nothing of the motion (without this, the MCU got
        // one segment across the whole stall: a straight line through the trajectory, a jump in
        // speed at each end, and slips of the motors). Only the periods' messages are late.
        // The periods are the deadlines' grid slots (`SlotCounter`): the missed ones run at their
        // grid times, after the previous cycle and before `now`.
        let due = slots.wake(tick.scheduled_ns, now, period_ns, MAX_CATCH_UP_PERIODS);
        let catch_up = due.missed;
        for sub in 0..=catch_up {
            let (now, sched) = if sub < catch_up {
                let t = due.first_missed_ns + sub * period_ns;
                match &backend {
                    Backend::Sim(_) => (t, t),
                    Backend::Serial(_) => (t, SerialBackend::schedule_time(t)),
                }
            } else {
                (now, sched)
            };
            // Control periods executed, the sim backend's caught-up ones included.
            cycles += 1;
            let targets = ctl.cycle(sched);
            let held = ctl.state() == HalState::EStop || ctl.state() == HalState::Disabled;
            let dt_s = if prev_cycle_ns == 0 { period_s } else { (now - prev_cycle_ns) as f64 * 1e-9 };
            prev_cycle_ns = now;
            let executed = match &mut backend {
                Backend::Sim(sim) => {
                    let targets = if held { sim.steps() } else { targets };
                    if sim.step(dt_s, targets).is_err() {
                        let _ = ctl.command(Event::Fault(fault::OUTSIDE_WORKSPACE));
                    }
                    sim.steps()
                }
                Backend::Serial(s) => {
                    if ctl.state() == HalState::EStop {
                        s.estop();
                    } else {
                        s.set_enabled(!held);
                    }
                    if !held {
                        s.schedule(sched, targets);
                    }
                    s.steps(now)
                }
            };

            // This cycle's load-cell samples go out before its step message: the estimator applies
            // a cycle's samples before its step (cbrc_estimator::stream), in a replay too.
            // Load-cell samples as (cell, tension); a slack or over-tensioned cable is a fault when it
            // persists for SLACK_SAMPLES samples of its cell: single low readings are the steppers'
            // ringing, not slack. With the serial backend the crane still moves for the lead after
            // the controller is idle: the check holds until the queued motion is executed.
            let crane_moving = now < busy_until_ns;
            let mut check = |cell: usize, value_n: f64, ctl: &mut Controller| {
                let run = &mut out_of_band[cell.min(out_of_band.len() - 1)];
                let bad = value_n < slack_n || value_n > over_n;
                *run = if bad { run.saturating_add(1) } else { 0 };
                if (ctl.state() == HalState::Moving || crane_moving) && *run >= SLACK_SAMPLES {
                    let bits = if value_n < slack_n { fault::SLACK_CABLE } else { fault::OVER_TENSION };
                    let _ = ctl.command(Event::Fault(bits));
                }
            };
            match &backend {
                Backend::Sim(sim) => {
                    for s in sim.samples() {
                        seq_tension += 1;
                        // The sample's time on this process's clock: as far before now as it was before
                        // the end of the simulated period.
                        let sample_t = now.saturating_sub(sim.time_ns().saturating_sub(s.t_ns));
                        let _ = pub_tension.send_copy(SimBackend::tension_msg(s, now, seq_tension, sample_t));
                        check(s.cell, s.value_n, &mut ctl);
                    }
                }
                // The boards' readings of this real cycle, once (in its last period): counted once
                // per period caught up after a stall, one low reading made a slack fault.
                Backend::Serial(s) if sub == catch_up => {
                    seq_tension = s.tension_msgs(now, seq_tension, |m| {
                        let _ = pub_tension.send_copy(m);
                        check(m.cell_index as usize, m.tension_n, &mut ctl);
                    });
                }
                Backend::Serial(_) => {}
            }

            let cmd = match &backend {
                Backend::Sim(_) => ctl.commanded(),
                Backend::Serial(_) => {
                    delay.push(sched, ctl.commanded());
                    delay.at(now)
                }
            };
            seq_steps += 1;
            let _ = pub_steps.send_copy(HalSteps {
                t_ns: now,
                seq: seq_steps,
                steps: executed,
                commanded_alpha_rad: [cmd[0].alpha_rad, cmd[1].alpha_rad],
                commanded_dalpha_rad_s: [cmd[0].dalpha_rad_s, cmd[1].dalpha_rad_s],
                commanded_ddalpha_rad_s2: [cmd[0].ddalpha_rad_s2, cmd[1].ddalpha_rad_s2],
                hal_state: ctl.state() as u64,
                plan_id: ctl.plan_id(),
            });
            if let Backend::Sim(sim) = &backend {
                seq_truth += 1;
                let _ = pub_truth.send_copy(sim.truth_msg(now, seq_truth));
            }
        }
        // With the serial backend the controller runs `lead` ahead of the crane: the state
        // published says Moving until the queued motion has been executed.
        if matches!(ctl.state(), HalState::Moving | HalState::Stopping) {
            busy_until_ns = sched;
        }
        let state = if ctl.state() == HalState::Idle && now < busy_until_ns { HalState::Moving } else { ctl.state() };
        if state != last_state || now.saturating_sub(last_status_ns) >= 100_000_000 {
            seq_status += 1;
            let p50 = stats.quantile_ns(0.5);
            let jitter = stats.max_ns().saturating_sub(period_ns).max(period_ns.saturating_sub(stats.quantile_ns(0.0)));
            let _ = pub_status.send_copy(HalStatus {
                t_ns: now,
                seq: seq_status,
                schema_version: cbrc_shm_schema::SCHEMA_VERSION,
                state: state as u64,
                faults: ctl.faults(),
                plan_id: ctl.plan_id(),
                queue_knots: ctl.remaining_knots(now),
                cycles,
                overruns,
                period_p50_ns: p50,
                jitter_max_ns: jitter,
                jitter_p99_ns: stats
                    .quantile_ns(0.99)
                    .saturating_sub(period_ns)
                    .max(period_ns.saturating_sub(stats.quantile_ns(0.01))),
                pid: std::process::id() as u64,
                rejected_plans: rejected,
                sim_time_ns: match &backend {
                    Backend::Sim(sim) => sim.time_ns(),
                    Backend::Serial(_) => 0,
                },
            });
            stats.clear();
            last_status_ns = now;
            if state != last_state {
                if state == HalState::Fault {
                    let f = ctl.faults();
                    say!("cbrc-hal: {} -> {} ({f:#x} {})", last_state.name(), state.name(), hal_fault_names(f));
                } else {
                    say!("cbrc-hal: {} -> {}", last_state.name(), state.name());
                }
                last_state = state;
            }
        }
        if stopping_for_exit && !matches!(state, HalState::Moving | HalState::Stopping) {
            break;
        }
    }
    say!(
        "cbrc-hal: axes at rest, exiting ({}, {}, longest loop gap {:.1} ms)",
        cbrc_model::num::count(cycles, "cycle"),
        cbrc_model::num::count(overruns, "overrun"),
        longest_gap_ns as f64 * 1e-6
    );
    if let Backend::Serial(s) = &mut backend {
        // Coils off on purpose (not by the MCU's watchdog, which would latch WATCHDOG).
        if s.disable_and_wait(EXIT_DISABLE_TIMEOUT) {
            say!("cbrc-hal: MCU disabled (coils off)");
        } else {
            say!(
                "cbrc-hal: the MCU did not confirm Disable within {} ms (link down?): its watchdog switches the coils off",
                EXIT_DISABLE_TIMEOUT.as_millis()
            );
        }
        say!("cbrc-hal: serial backend at exit: {}", s.diagnosis());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbrc_shm_schema::CUT_MARK;

    /// A reply longer than its field is cut at a character boundary and ends with the mark (it
    /// was cut silently); one that fits is kept whole.
    #[test]
    fn a_long_reply_is_cut_with_a_mark() {
        let r = reply(7, false, format_args!("{}", "é".repeat(100)));
        let text = cbrc_shm_schema::get_text(&r.text);
        assert!(text.ends_with(CUT_MARK), "{text}");
        assert!(text.len() <= REPLY_TEXT_BYTES && text.len() > REPLY_TEXT_BYTES - 2 - CUT_MARK.len());
        assert!(text.trim_end_matches(CUT_MARK).chars().all(|c| c == 'é'));
        let r = reply(7, true, format_args!("{} and {}", "a".repeat(60), "b".repeat(60)));
        assert!(cbrc_shm_schema::get_text(&r.text).ends_with(&format!("bbb{CUT_MARK}")));
        let r = reply(8, true, format_args!("reset: {}", "idle"));
        assert_eq!(cbrc_shm_schema::get_text(&r.text), "reset: idle");
    }

    #[test]
    fn the_command_delay_gives_what_was_commanded_for_now() {
        let st = |a: f64| [AxisState { alpha_rad: a, ..Default::default() }; 2];
        let mut d = CommandDelay::new(5_000_000, 1_000_000, st(-1.0));
        assert_eq!(d.at(0), st(-1.0), "nothing due yet: the initial state");
        // Commanded 5 ms ahead every 1 ms.
        for k in 0..20u64 {
            let now = k * 1_000_000;
            d.push(now + 5_000_000, st(k as f64));
            let want = if k < 5 { st(-1.0) } else { st((k - 5) as f64) };
            assert_eq!(d.at(now), want, "at {k} ms");
        }
        // Between two entries: the older one.
        assert_eq!(d.at(19_500_000), st(14.0));
        // A full ring forgets its oldest entries, not the newest.
        let cap = d.ring.capacity();
        for k in 0..(2 * cap as u64) {
            d.push(30_000_000 + k, st(k as f64));
        }
        assert_eq!(d.ring.len(), cap);
        assert_eq!(d.at(u64::MAX), st((2 * cap - 1) as f64));
    }

    #[test]
    fn a_second_stop_while_braking_says_it_is_stopping_not_at_rest() {
        assert_eq!(stop_needs_no_event(HalState::Moving), None);
        assert_eq!(stop_needs_no_event(HalState::Stopping), Some("already stopping: the axes are braking to rest"));
        for s in [HalState::Idle, HalState::Disabled, HalState::Fault, HalState::EStop] {
            assert_eq!(stop_needs_no_event(s), Some("already at rest"), "{s:?}");
        }
    }

    #[test]
    fn last_steps_are_two_counts() {
        assert_eq!(parse_steps("12,-34").unwrap(), [12, -34]);
        for bad in ["1", "1,2,3", "1.5,2", "x,y"] {
            assert!(parse_steps(bad).unwrap_err().to_string().starts_with("--last-steps"), "{bad}");
        }
    }

    #[test]
    fn the_start_must_lie_in_the_working_range() {
        let cfg = CraneConfig::prototype();
        check_start(&cfg, "0,0", [0.0, 0.0]).unwrap();
        check_start(&cfg, "0.35,-0.35", [0.35, -0.35]).unwrap();
        let e = check_start(&cfg, "5,5", [5.0, 5.0]).unwrap_err().to_string();
        assert!(e.starts_with("--start \"5,5\": x = 5 m is out of range: allowed [-0.35, 0.35] m"), "{e}");
        let e = check_start(&cfg, "0,-0.4", [0.0, -0.4]).unwrap_err().to_string();
        assert!(e.contains("y = -0.4 m is out of range: allowed [-0.35, 0.35] m"), "{e}");
    }

    #[test]
    fn load_cell_calibrations_come_from_the_config_and_the_command_line_overrides_them() {
        let mut cfg = CraneConfig::prototype();
        cfg.load_cells[0].tare = 0.25;
        cfg.load_cells[1].scale_n_per_unit = Some(4.4482);
        cfg.validate("test").unwrap();
        let c = load_cell_calibrations(&cfg, None, None).unwrap();
        assert_eq!(c[0], Calibration { tare: 0.25, scale_n_per_unit: None });
        assert_eq!(c[1], Calibration { tare: 0.0, scale_n_per_unit: Some(4.4482) });
        let c = load_cell_calibrations(&cfg, Some(-0.5), Some(9.0)).unwrap();
        assert!(c.iter().all(|c| *c == Calibration { tare: -0.5, scale_n_per_unit: Some(9.0) }));
        assert!(load_cell_calibrations(&cfg, None, Some(0.0)).is_err());
        // The configuration refuses what the board could not use, naming the key.
        cfg.load_cells[1].scale_n_per_unit = Some(0.0);
        let e = cfg.validate("test").unwrap_err().to_string();
        assert!(e.contains("load_cells[1].scale_n_per_unit"), "{e}");
        cfg.load_cells[1].scale_n_per_unit = None;
        cfg.load_cells[0].tare = f64::NAN;
        assert!(cfg.validate("test").unwrap_err().to_string().contains("load_cells[0].tare"));
    }
}
