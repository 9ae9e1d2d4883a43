//! The `cbrc-hal` process (its binary is a thin wrapper in the `cbrc` crate). Owns the control loop (default 1 kHz, absolute-deadline
//! sleeps), executes the planner's trajectories on the backend (the simulated crane by
//! default), publishes `hal/steps`, `hal/tension`, `hal/status` and `sim/truth`, serves
//! `cmd/hal` (reset, stop, e-stop) and keeps the lifecycle and safety rules of DESIGN.md §4.
//!
//! Hot path: everything is created before the loop; a cycle polls the ports, runs the
//! controller, steps the backend and publishes, without allocating or blocking (stderr
//! is written only on lifecycle changes, which are rare). On SIGTERM or SIGINT the axes
//! are brought to rest within the limits first, then the process exits.

use crate::control::{ControlParams, Controller};
use crate::lifecycle::Event;
use crate::sim_backend::SimBackend;
use crate::stop::BrakeLimits;
use crate::timing::{monotonic_ns, Deadline, PeriodStats};
use anyhow::{anyhow, Context, Result};
use cbrc_model::config::{Axis, CraneConfig};
use cbrc_model::hmcm::ArcModel;
use cbrc_shm_schema::{
    command, fault, topic, CommandRecord, CommandReply, HalState, HalStatus, HalSteps, HalTension, PlannerStatus,
    SimTruth, Trajectory, REPLY_TEXT_BYTES,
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
    /// Backend: "sim" (the simulated crane).
    #[arg(long, default_value = "sim")]
    backend: String,
    /// Control rate (Hz), 100 to 5000.
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Start position of the sim backend `X,Y` (m, crane frame).
    #[arg(long, default_value = "0,0", allow_hyphen_values = true)]
    start: String,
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
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read config {}", p.display()))?;
            Ok(CraneConfig::from_toml(&text, &p.display().to_string())?)
        }
    }
}

fn parse_xy(s: &str) -> Result<[f64; 2]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow!("--start {s:?}: {e}"))?;
    match v.as_slice() {
        [x, y] if x.is_finite() && y.is_finite() => Ok([*x, *y]),
        _ => Err(anyhow!("--start {s:?}: expected X,Y in metres")),
    }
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

/// Consecutive out-of-band samples of one load cell that make a slack or over-tension fault.
const SLACK_SAMPLES: u32 = 3;

/// A command reply whose text is formatted straight into the message's fixed field: the
/// control loop answers commands without allocating (text past the field is cut).
fn reply(request_id: u64, accepted: bool, text: std::fmt::Arguments) -> CommandReply {
    struct Field {
        bytes: [u8; REPLY_TEXT_BYTES],
        len: usize,
    }
    impl std::fmt::Write for Field {
        fn write_str(&mut self, s: &str) -> std::fmt::Result {
            for ch in s.chars() {
                let mut buf = [0u8; 4];
                let enc = ch.encode_utf8(&mut buf).as_bytes();
                if self.len + enc.len() > self.bytes.len() {
                    break;
                }
                self.bytes[self.len..self.len + enc.len()].copy_from_slice(enc);
                self.len += enc.len();
            }
            Ok(())
        }
    }
    let mut f = Field { bytes: [0; REPLY_TEXT_BYTES], len: 0 };
    let _ = std::fmt::write(&mut f, text);
    CommandReply { request_id, accepted: accepted as u64, code: 0, value: 0.0, text: f.bytes }
}

/// Runs the HAL process with the command line of this process; the exit code is 2 for
/// bad input and failures to start.
pub fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("cbrc-hal: error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run() -> Result<()> {
    let args = Args::parse();
    let terminating = cbrc_ipc::install_termination_flag();
    if args.backend != "sim" {
        return Err(anyhow!(
            "--backend {:?} is not available: allowed \"sim\" (the serial backend comes with the hardware path)",
            args.backend
        ));
    }
    if !(100.0..=5000.0).contains(&args.rate_hz) {
        return Err(anyhow!("--rate-hz {} is out of range: allowed 100 to 5000", args.rate_hz));
    }
    let cfg = load_config(args.config.as_deref())?;
    let instance = cbrc_ipc::instance(args.instance.as_deref())?;
    let period_ns = (1e9 / args.rate_hz).round() as u64;
    let period_s = period_ns as f64 * 1e-9;
    let params = control_params(&cfg, period_s)?;
    let mut sim = SimBackend::new(&cfg, parse_xy(&args.start)?, period_s, args.seed)?;
    let mut ctl = Controller::new(params, sim.steps());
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

    if !(0..=99).contains(&args.rt_priority) {
        return Err(anyhow!("--rt-priority {} is out of range: allowed 0 (off) to 99", args.rt_priority));
    }
    if args.rt_priority > 0 {
        match crate::timing::request_realtime(args.rt_priority) {
            Ok(()) => eprintln!("cbrc-hal: control loop at SCHED_FIFO priority {}, memory locked", args.rt_priority),
            Err(e) => eprintln!("cbrc-hal: running without real-time scheduling: {e}"),
        }
    }
    let mut stats = PeriodStats::default();
    let mut deadline = Deadline::new(period_ns);
    let start_ns = monotonic_ns();
    let (mut seq_steps, mut seq_tension, mut seq_status, mut seq_truth) = (0u64, 0u64, 0u64, 0u64);
    let mut seq_commands = 0u64;
    let (mut cycles, mut overruns, mut overrun_streak, mut rejected) = (0u64, 0u64, 0u64, 0u64);
    let mut last_woke = 0u64;
    let mut last_status_ns = 0u64;
    let mut last_planner_ns = start_ns;
    let mut last_state = ctl.state();
    let mut stopping_for_exit = false;
    let mut out_of_band = [0u32; 8];
    let mut prev_cycle_ns = 0u64;
    eprintln!("cbrc-hal: instance {instance}, {} Hz, sim backend, state {}", args.rate_hz, last_state.name());

    loop {
        let tick = deadline.wait();
        let now = tick.woke_ns;
        cycles += 1;
        if last_woke != 0 {
            stats.record(now - last_woke);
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
            let r = match event {
                Some(Event::Stop) if ctl.state() != HalState::Moving => {
                    reply(c.request_id, true, format_args!("already at rest"))
                }
                Some(ev) => match ctl.command(ev) {
                    Ok(s) => reply(c.request_id, true, format_args!("{what}: {}", s.name())),
                    Err(e) => reply(c.request_id, false, format_args!("{e}")),
                },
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
            if stopping_for_exit || ctl.load_trajectory(&t, t.start_t_ns.max(now)).is_err() {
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

        let targets = ctl.cycle(now);
        let targets =
            if ctl.state() == HalState::EStop || ctl.state() == HalState::Disabled { sim.steps() } else { targets };
        let dt_s = if prev_cycle_ns == 0 { period_s } else { (now - prev_cycle_ns) as f64 * 1e-9 };
        prev_cycle_ns = now;
        if sim.step(dt_s, targets).is_err() {
            let _ = ctl.command(Event::Fault(fault::OUTSIDE_WORKSPACE));
        }

        // This cycle's load-cell samples go out before its step message: the estimator applies
        // a cycle's samples before its step (cbrc_estimator::stream), in a replay too.
        for s in sim.samples() {
            seq_tension += 1;
            // The sample's time on this process's clock: as far before now as it was before the
            // end of the simulated period.
            let sample_t = now.saturating_sub(sim.time_ns().saturating_sub(s.t_ns));
            let _ = pub_tension.send_copy(SimBackend::tension_msg(s, now, seq_tension, sample_t));
            // A slack or over-tensioned cable is a fault when it persists for SLACK_SAMPLES
            // samples of its cell: single low readings are the steppers' ringing, not slack.
            let run = &mut out_of_band[s.cell.min(out_of_band.len() - 1)];
            let bad = s.value_n < slack_n || s.value_n > over_n;
            *run = if bad { run.saturating_add(1) } else { 0 };
            if ctl.state() == HalState::Moving && *run >= SLACK_SAMPLES {
                let bits = if s.value_n < slack_n { fault::SLACK_CABLE } else { fault::OVER_TENSION };
                let _ = ctl.command(Event::Fault(bits));
            }
        }
        let cmd = ctl.commanded();
        seq_steps += 1;
        let _ = pub_steps.send_copy(HalSteps {
            t_ns: now,
            seq: seq_steps,
            steps: sim.steps(),
            commanded_alpha_rad: [cmd[0].alpha_rad, cmd[1].alpha_rad],
            commanded_dalpha_rad_s: [cmd[0].dalpha_rad_s, cmd[1].dalpha_rad_s],
            commanded_ddalpha_rad_s2: [cmd[0].ddalpha_rad_s2, cmd[1].ddalpha_rad_s2],
            hal_state: ctl.state() as u64,
            plan_id: ctl.plan_id(),
        });
        seq_truth += 1;
        let _ = pub_truth.send_copy(sim.truth_msg(now, seq_truth));

        let state = ctl.state();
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
                sim_time_ns: sim.time_ns(),
            });
            stats.clear();
            last_status_ns = now;
            if state != last_state {
                eprintln!("cbrc-hal: {} -> {}", last_state.name(), state.name());
                last_state = state;
            }
        }
        if stopping_for_exit && !matches!(state, HalState::Moving | HalState::Stopping) {
            break;
        }
    }
    eprintln!("cbrc-hal: axes at rest, exiting ({cycles} cycles, {overruns} overruns)");
    Ok(())
}
