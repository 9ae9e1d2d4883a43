//! `cbrc`: the command line of the cbrc crane control stack.
//!
//! Errors leave through one place ([`main`]): bad input (arguments, configuration,
//! infeasible geometry) exits with code 2 and one line on stderr; failures of the
//! machine (I/O) exit with code 1. `--json` output is one JSON object on stdout and
//! nothing else on stdout.

mod bench_ipc;
mod calibrate;
mod closed_loop;
mod cmd_eval;
mod cmd_log;
mod cmd_plan;
mod cmd_sim;
mod config_file;
mod demo;
mod design;
mod hang;
mod inputs;
mod moves;
mod outputs;
#[allow(dead_code)] // `significant_swing` is for the planner process, which includes the module too
mod plan_link;
mod plot;
mod ports;
mod preflight;
mod replay;
mod scratch;
mod services;
mod stack;
mod swing_id;
mod tune;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// cbrc: control stack for cable-based robotic cranes with variable-radius drums.
#[derive(Debug, Parser)]
#[command(name = "cbrc", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Design a crane from the paper's analyses: kinematics, tensions, VRD profile, errors.
    #[command(subcommand)]
    Design(design::DesignCommand),
    /// Plan a swing-free, tension-safe, minimum-time move (and compare with the baselines).
    Plan(cmd_plan::PlanArgs),
    /// Run a trajectory or a naive move on the simulated crane and report swing and tensions.
    Sim(SimCommand),
    /// The main job: the stack on the simulated crane, a pick-and-place sequence, a table and a plot.
    Demo(demo::DemoArgs),
    /// Start the stack (HAL, estimator, planner, recorder) and supervise it until Ctrl-C.
    Up(stack::UpArgs),
    /// Stop a running stack and wait until it is gone.
    Down {
        #[command(flatten)]
        inst: stack::InstanceArgs,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Processes, HAL state, loop timing and the last plan of a running stack.
    Status {
        #[command(flatten)]
        inst: stack::InstanceArgs,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Move the load to (--x, --y) with a planned trajectory.
    Move(stack::MoveArgs),
    /// Bring the axes to rest within the limits.
    Stop(HalCmdArgs),
    /// Emergency stop: the motors stop within one control period.
    Estop(HalCmdArgs),
    /// Clear a fault, an e-stop or the disabled state.
    Reset(HalCmdArgs),
    /// Live planner parameters of a running stack: list, get, set.
    #[command(subcommand)]
    Param(stack::ParamCommand),
    /// systemd unit files for a permanent install.
    #[command(subcommand)]
    Services(ServicesCommand),
    /// Evaluate a part of the stack against the simulator's truth.
    #[command(subcommand)]
    Eval(EvalCommand),
    /// Serial ports with USB vendor and product (find the UNO and the OpenScale boards).
    Ports {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Benchmarks, printing JSON with --json.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Tools on recorded MCAP logs: info, plot, export, recover.
    #[command(subcommand)]
    Log(cmd_log::LogCommand),
    /// Replay a log's sensor topics through the estimator (lockstep, deterministic) and compare
    /// with the recorded estimates and the simulator's truth; or republish it into a stack.
    Replay(replay::ReplayArgs),
    /// Tune planner parameters in closed loop on the simulated crane over a move set.
    Tune(tune::TuneArgs),
    /// Identify the crane from a test: the swing modes' frequency and damping.
    #[command(subcommand)]
    Calibrate(calibrate::CalibrateCommand),
}

/// `cbrc sim` with the configuration option.
#[derive(Debug, clap::Args)]
struct SimCommand {
    /// Crane configuration (TOML); default: the paper's prototype, embedded.
    #[arg(long, value_name = "FILE")]
    config: Option<std::path::PathBuf>,
    #[command(flatten)]
    sim: cmd_sim::SimArgs,
}

/// Options of the HAL commands.
#[derive(Debug, clap::Args)]
struct HalCmdArgs {
    #[command(flatten)]
    inst: stack::InstanceArgs,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Subcommand)]
enum ServicesCommand {
    /// Write one unit per process and a target grouping them.
    Install(services::InstallArgs),
}

#[derive(Debug, Subcommand)]
enum EvalCommand {
    /// Run the plant through scenarios, feed the estimator in lockstep, compare with the truth.
    Estimator(EvalEstimatorCommand),
}

#[derive(Debug, clap::Args)]
struct EvalEstimatorCommand {
    /// Crane configuration (TOML); default: the paper's prototype, embedded. Its geometry, masses,
    /// motors and limits are used; the load cells are each scenario's own (DESIGN.md §3.8's two,
    /// or the single_* scenarios' one, at 80 SPS), not the file's [[load_cells]].
    #[arg(long, value_name = "FILE")]
    config: Option<std::path::PathBuf>,
    #[command(flatten)]
    eval: cmd_eval::EvalEstimatorArgs,
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// Simulated seconds per wall second of the plant at a 1 kHz control rate, one core.
    Sim(BenchSimArgs),
    /// Plan times, durations against the baselines, residual swing and tension margins over a fixed move set.
    Planner(cmd_plan::BenchPlannerArgs),
    /// Cross-process latency of hal/steps (busy poll and event) and the HAL loop's jitter with the stack running.
    Ipc(bench_ipc::BenchIpcArgs),
    /// Replay of a simulated log through the estimator: messages per second and speed-up.
    Replay(replay::BenchReplayArgs),
    /// Closed-loop tuning candidates evaluated per second on the default move set.
    Tune(tune::BenchTuneArgs),
}

#[derive(Debug, clap::Args)]
struct BenchSimArgs {
    /// Crane configuration (TOML); default: the paper's prototype, embedded.
    #[arg(long, value_name = "FILE")]
    config: Option<std::path::PathBuf>,
    /// Simulated seconds per repetition.
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// Repetitions (the median is reported).
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

fn plant_params(config: Option<&std::path::Path>) -> anyhow::Result<cbrc_model::plant::PlantParams> {
    let cfg = design::load_config(config)?;
    Ok(cbrc_model::plant::PlantParams::from_config(&cfg)?)
}

fn bench_sim(a: &BenchSimArgs) -> anyhow::Result<()> {
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 3600.0 && (1..=100).contains(&a.repeat)) {
        anyhow::bail!(
            "--seconds must lie in (0, 3600] and --repeat in 1..=100 (got {} and {})",
            cbrc_model::num::Num(a.seconds),
            a.repeat
        );
    }
    let params = plant_params(a.config.as_deref())?;
    let mut runs = Vec::with_capacity(a.repeat);
    for _ in 0..a.repeat {
        runs.push(cbrc_model::plant::bench_realtime_factor(&params, a.seconds)?);
    }
    runs.sort_by(f64::total_cmp);
    let median = runs[runs.len() / 2];
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "realtime_factor_median": median, "realtime_factor_runs": runs,
                "simulated_s_per_run": a.seconds, "control_rate_hz": 1000.0,
                "physics_dt_s": params.physics_dt_max_s,
            })
        );
    } else {
        println!(
            "plant: {median:.0}x real time (median of {} of {} s simulated; 1 kHz control, physics step {} ms)",
            cbrc_model::num::count(a.repeat, "run"),
            cbrc_model::num::Num(a.seconds),
            params.physics_dt_max_s * 1e3
        );
    }
    Ok(())
}

/// An error caused by the machine rather than by the input (exit code 1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct SystemError(pub String);

/// The exit code of a failed command: 1 for a failure of the machine (an I/O error, a
/// [`SystemError`]), 2 for bad input. A log the user named that does not exist, cannot be
/// opened for lack of permission or is a directory is bad input, as a configuration, moves or
/// trajectory file is; an output that cannot be written is a failure (its results are printed).
fn exit_code_of(err: &anyhow::Error) -> u8 {
    use std::io::ErrorKind;
    let system = err.chain().any(|e| {
        e.is::<std::io::Error>()
            || e.is::<SystemError>()
            || match e.downcast_ref() {
                Some(cbrc_recorder::ReadError::Io { error, .. }) => {
                    !matches!(error.kind(), ErrorKind::NotFound | ErrorKind::PermissionDenied | ErrorKind::IsADirectory)
                }
                Some(cbrc_recorder::ReadError::Write { .. }) => true,
                _ => false,
            }
            || matches!(e.downcast_ref(), Some(cbrc_recorder::RecordError::Io { .. }))
    });
    if system {
        1
    } else {
        2
    }
}

/// Whether `err` is a write to a pipe whose reader has closed it (EPIPE).
fn reader_is_gone(err: &anyhow::Error) -> bool {
    err.chain()
        .any(|e| e.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe))
}

/// Whether a panic is the standard library's `print!` failing on a closed stdout pipe (`cbrc ... |
/// head`): the reader is gone, which is not an error of the command.
fn is_broken_pipe(payload: &(dyn std::any::Any + Send)) -> bool {
    let text = payload.downcast_ref::<String>().map(String::as_str).or_else(|| payload.downcast_ref::<&str>().copied());
    text.is_some_and(|t| t.starts_with("failed printing to stdout") && t.contains("Broken pipe"))
}

fn main() -> ExitCode {
    // Rust ignores SIGPIPE, so printing to a closed pipe panics. Such a panic is silenced and
    // ends the command with status 0 after unwinding (every guard still runs: child processes
    // stopped, scratch directories removed); any other panic is reported as before.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !is_broken_pipe(info.payload()) {
            default_hook(info);
        }
    }));
    match std::panic::catch_unwind(run) {
        Ok(code) => code,
        Err(payload) if is_broken_pipe(payload.as_ref()) => ExitCode::SUCCESS,
        Err(payload) => std::panic::resume_unwind(payload),
    }
}

fn run() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if matches!(e.kind(), clap::error::ErrorKind::DisplayHelp | clap::error::ErrorKind::DisplayVersion) => {
            e.exit()
        }
        Err(e) if e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => e.exit(),
        Err(e) => {
            // One line: clap's first line names the argument and the value; the rest is a hint.
            let text = e.render().to_string();
            let first: Vec<&str> = text.lines().map(str::trim).take_while(|l| !l.is_empty()).collect();
            eprintln!("{} (see --help)", first.join(" "));
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Design(cmd) => design::run(cmd),
        Command::Sim(c) => {
            plant_params(c.config.as_deref()).and_then(|p| cmd_sim::run(&c.sim, &p, c.config.as_deref()))
        }
        Command::Bench(BenchCommand::Sim(a)) => bench_sim(&a),
        Command::Bench(BenchCommand::Ipc(a)) => bench_ipc::run(&a),
        Command::Bench(BenchCommand::Replay(a)) => replay::bench(&a),
        Command::Bench(BenchCommand::Tune(a)) => tune::bench(&a),
        Command::Tune(a) => tune::run(&a),
        Command::Calibrate(calibrate::CalibrateCommand::Swing(a)) => calibrate::run_swing(&a),
        Command::Bench(BenchCommand::Planner(a)) => {
            design::load_config(a.config.as_deref()).and_then(|cfg| cmd_plan::run_bench(&a, &cfg))
        }
        Command::Plan(a) => design::load_config(a.config.as_deref()).and_then(|cfg| cmd_plan::run_plan(&a, &cfg)),
        Command::Demo(a) => demo::run(&a),
        Command::Log(c) => cmd_log::run(&c),
        Command::Replay(a) => replay::run(&a),
        Command::Ports { json } => ports::run(json),
        // The supervisor's lines go through a logger thread: a stderr nobody reads (`cbrc up 2>&1 |
        // less` left on its first page) does not stop it supervising.
        Command::Up(a) => cbrc_ipc::stderr_log::with_logger("cbrc up", || stack::up(&a)),
        Command::Param(c) => stack::param(&c),
        Command::Services(ServicesCommand::Install(a)) => services::install(&a),
        Command::Down { inst, json } => stack::down(&inst, json),
        Command::Status { inst, json } => stack::status(&inst, json),
        Command::Move(a) => stack::move_to(&a),
        Command::Stop(a) => stack::hal_command(&a.inst, stack::HalCommand::Stop, a.json),
        Command::Estop(a) => stack::hal_command(&a.inst, stack::HalCommand::EStop, a.json),
        Command::Reset(a) => stack::hal_command(&a.inst, stack::HalCommand::Reset, a.json),
        Command::Eval(EvalCommand::Estimator(c)) => {
            design::load_config(c.config.as_deref()).and_then(|cfg| cmd_eval::run(&c.eval, &cfg))
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // An output whose reader is gone (`log export -o /dev/stdout | head`): as a closed
        // stdout, not an error of the command.
        Err(err) if reader_is_gone(&err) => ExitCode::SUCCESS,
        Err(err) => {
            let msg = err.chain().map(|e| e.to_string()).collect::<Vec<_>>().join(": ");
            eprintln!("error: {}", msg.replace('\n', " "));
            ExitCode::from(exit_code_of(&err))
        }
    }
}
