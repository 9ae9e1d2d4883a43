//! `cbrc plan` and `cbrc bench planner`: the planner library (`cbrc_planner`) on the command
//! line. A thin layer: parse, call the library, print one JSON object (`--json`) or a short
//! human summary, write the plot and the trajectory CSV when asked.
//!
//! The output paths are checked before planning (their directories exist, neither is a
//! directory, the configuration file or the other: [`crate::outputs::check_outputs`]). A write
//! that fails still leaves the results printed, then is reported (exit 1), as `cbrc sim` does,
//! and leaves no partial file it created.
//!
//! Residual swing, swing and tensions are measured by running the plan on the plant
//! simulator (`cbrc_model::plant`), as `cbrc sim` would; the planner's own nonlinear model's
//! figures are under `"model"` in the JSON.

use crate::plot::{LinePlot, Series};
use anyhow::{anyhow, Context, Result};
use cbrc_model::config::{Axis, CraneConfig};
use cbrc_model::num::Num;
use cbrc_model::plant::CableId;
use cbrc_planner::bench::{self, MOVES};
use cbrc_planner::plant_eval::{plant_params, run_on_plant, snap_to_steps, PlantReport};
use cbrc_planner::trajectory::TrajectoryRow;
use cbrc_planner::{CraneState, PlanMode, PlanRequest, Planner, PlannerParams};
use clap::ValueEnum;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A plan mode on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    /// Minimum-time QP plan, zero residual swing.
    SwingFree,
    /// Minimum-time QP plan robust to pendulum-length and load-mass errors ([planner]
    /// robust_length_fraction and robust_mass_fraction: ±15 % and ±20 % by default).
    Robust,
    /// Time-optimal jerk-limited move (rsruckig), no swing control.
    TimeOptimal,
    /// The time-optimal move ZV-shaped.
    Zv,
    /// The time-optimal move ZVD-shaped.
    Zvd,
}

impl From<ModeArg> for PlanMode {
    fn from(m: ModeArg) -> Self {
        match m {
            ModeArg::SwingFree => PlanMode::SwingFree,
            ModeArg::Robust => PlanMode::Robust,
            ModeArg::TimeOptimal => PlanMode::TimeOptimal,
            ModeArg::Zv => PlanMode::Zv,
            ModeArg::Zvd => PlanMode::Zvd,
        }
    }
}

fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        return Err(format!("{s:?} is not X,Y (two numbers in metres separated by a comma)"));
    }
    let num = |p: &str| p.parse::<f64>().map_err(|_| format!("{p:?} in {s:?} is not a number"));
    let v = [num(parts[0])?, num(parts[1])?];
    if !v.iter().all(|x| x.is_finite()) {
        return Err(format!("{s:?}: positions must be finite"));
    }
    Ok(v)
}

/// Arguments of `cbrc plan`.
#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// Start position X,Y in the crane frame (m): x along HMCM 3, y along HMCMs 1 and 2, each in its module frame.
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, allow_hyphen_values = true)]
    pub from: [f64; 2],
    /// Goal position X,Y (m).
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, allow_hyphen_values = true)]
    pub to: [f64; 2],
    /// How to plan.
    #[arg(long, value_enum, default_value = "swing-free")]
    pub mode: ModeArg,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
    /// Write a plot of the commanded positions and the load's swing displacement (plant) to this SVG file.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Write the trajectory as CSV (t,alpha_x,alpha_y,dalpha_x,dalpha_y,ddalpha_x,ddalpha_y,x,y,ddx,ddy).
    #[arg(long, value_name = "FILE.csv")]
    pub trajectory_out: Option<PathBuf>,
    /// Sample period of the CSV (s), from 1e-4 to 1.
    #[arg(long, default_value_t = 0.005)]
    pub dt: f64,
    /// Crane configuration (TOML); default: the paper's prototype, embedded. The caller loads it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Arguments of `cbrc bench planner`.
#[derive(Debug, clap::Args)]
pub struct BenchPlannerArgs {
    /// Print one JSON object on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Crane configuration (TOML); default: the embedded prototype. The caller loads it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

fn limits_json(planner: &Planner) -> Value {
    let l = |axis: Axis| {
        let l = planner.model().axis(axis).limits;
        json!({
            "alpha_min_rad": l.alpha_min_rad, "alpha_max_rad": l.alpha_max_rad,
            "dalpha_max": l.dalpha_max_rad_s, "ddalpha_max": l.ddalpha_max_rad_s2, "jerk_max": l.jerk_max_rad_s3,
        })
    };
    json!({ "x": l(Axis::X), "y": l(Axis::Y) })
}

fn lengths_json(planner: &Planner) -> Value {
    let m = planner.model();
    json!({ "x": m.axis(Axis::X).swing.length_m, "y": m.axis(Axis::Y).swing.length_m })
}

/// `cbrc plan`.
pub fn run_plan(args: &PlanArgs, cfg: &CraneConfig) -> Result<()> {
    if !(args.dt.is_finite() && (1e-4..=1.0).contains(&args.dt)) {
        return Err(anyhow!("--dt = {} is out of range: allowed 1e-4 to 1 s", Num(args.dt)));
    }
    let outputs: Vec<(&str, &Path)> = [("--trajectory-out", &args.trajectory_out), ("--plot", &args.plot)]
        .into_iter()
        .filter_map(|(opt, p)| p.as_deref().map(|p| (opt, p)))
        .collect();
    let inputs: Vec<(&str, &Path)> = args.config.as_deref().map(|c| ("the --config file", c)).into_iter().collect();
    crate::outputs::check_outputs(&outputs, &inputs)?;
    if let Some(p) = &args.plot {
        crate::outputs::check_svg_name("--plot", p)?;
    }
    let mode: PlanMode = args.mode.into();
    let planner = Planner::new(cfg, PlannerParams::from_config(cfg)?)?;
    let pp = plant_params(cfg)?;
    let start = CraneState::at_rest(planner.model(), args.from[0], args.from[1]);
    let plan = start
        .map(|s| snap_to_steps(&pp, &s))
        .and_then(|start| planner.plan(&PlanRequest { start, goal_m: args.to, mode }).map(|p| (start, p)));
    let (start, plan) = match plan {
        Ok(v) => v,
        Err(e) => {
            if args.json {
                println!(
                    "{}",
                    json!({ "mode": mode.name(), "feasible": false, "error": e.to_string(),
                            "pendulum_lengths_m": lengths_json(&planner), "limits": limits_json(&planner) })
                );
            }
            return Err(e.into());
        }
    };
    let mut swing_trace = Vec::new();
    // A plan the plant cannot run (its rotor driven out of the modelled range: steps lost) is
    // still printed, with what the plant said, and the command then fails.
    let plant = run_on_plant(&pp, &plan.trajectory, &start, 5.0, Some(&mut swing_trace));
    let rows = plan.trajectory.rows(planner.model(), args.dt)?;
    // Write the files, then print the results whatever happened to them, then report a failure.
    let title = format!("cbrc plan ({}), {:.3} s", mode.name(), plan.duration_s);
    let len = 0.5 * (planner.model().axis(Axis::X).swing.length_m + planner.model().axis(Axis::Y).swing.length_m);
    let failure = write_files(args, &rows, &title, &swing_trace, len);
    let ev = &plan.evaluation;
    // The plant's figures, null when its check failed.
    let p = plant.as_ref().ok();
    let value = json!({
        "mode": mode.name(),
        "feasible": true,
        "duration_s": plan.duration_s,
        "solve_ms": plan.solve_ms,
        "qp_solves": plan.qp_solves,
        "max_swing_rad": p.map(|p| p.max_swing_motion_rad),
        "residual_swing_m": p.map(|p| p.residual_swing_m),
        "min_tension_n": p.map(|p| p.min_tension_n),
        "max_tension_n": p.map(|p| p.max_tension_n),
        "slack_events": p.map(|p| p.slack_events),
        "min_tension_at_s": p.map(|p| p.min_tension_at.0),
        "min_tension_cable": p.map(|p| cable_name(p.min_tension_at.1)),
        "steps_lost": p.map(|p| p.steps_lost),
        "plant_error": plant.as_ref().err().map(|e| e.to_string()),
        "pendulum_lengths_m": lengths_json(&planner),
        "limits": limits_json(&planner),
        "baselines": {
            "time_optimal_s": plan.baselines.time_optimal_s,
            "zv_s": plan.baselines.zv_s,
            "zvd_s": plan.baselines.zvd_s,
        },
        "model": {
            "max_swing_rad": ev.max_swing_rad(),
            "residual_swing_m": ev.residual_swing_m,
            "min_tension_n": ev.min_tension_n,
            "max_tension_n": ev.max_tension_n,
            "scp_iterations": plan.scp_iterations,
        },
    });
    // On stderr whichever the output: stdout stays one JSON object with --json.
    let mut warnings = Vec::new();
    if let Ok(p) = &plant {
        warnings.extend(low_tension_warning(cfg, &planner, mode, p)?);
        warnings.extend(plant_warnings(&planner, mode, p, ev.residual_swing_m));
    }
    if args.json {
        println!("{value}");
    } else {
        let on_the_plant = match &plant {
            Ok(p) => format!(
                "residual swing {:.2} mm, max swing {:.4} rad, tensions {:.3} to {:.3} N",
                p.residual_swing_m * 1e3,
                p.max_swing_motion_rad,
                p.min_tension_n,
                p.max_tension_n
            ),
            Err(e) => format!("failed: {e}"),
        };
        println!(
            "{}: {:.3} s (time-optimal {:.3} s, ZV {:.3} s, ZVD {:.3} s), planned in {:.1} ms with {} QP solves; \
             on the plant: {on_the_plant}",
            mode.name(),
            plan.duration_s,
            plan.baselines.time_optimal_s,
            plan.baselines.zv_s,
            plan.baselines.zvd_s,
            plan.solve_ms,
            plan.qp_solves,
        );
        if plan.baselines.time_optimal_s == 0.0 {
            println!(
                "(the goal is within half a motor step of the start on both axes: the drums are there already, \
                 and the plan {})",
                if plan.duration_s > 1e-3 { "only brings the swing to rest" } else { "holds them" }
            );
        }
    }
    for w in warnings {
        eprintln!("{w}");
    }
    match (plant, failure) {
        (Err(e), _) => Err(anyhow::Error::from(e).context("the plan failed on the plant simulator")),
        (_, Some(e)) => Err(e),
        _ => Ok(()),
    }
}

/// Residual swing above what a mode promises at its end; lost motor steps (the plan asks more
/// torque than the steppers' pull-out curve gives: the crane would end elsewhere).
fn plant_warnings(planner: &Planner, mode: PlanMode, plant: &PlantReport, model_residual_m: f64) -> Vec<String> {
    let mut w = Vec::new();
    if plant.steps_lost != [0, 0] {
        w.push(format!(
            "warning: on the plant, the motors lost steps (x {}, y {}): the plan asks more than the steppers' \
             pull-out torque gives (lower the drum limits in [axes]); the crane would end elsewhere, and the \
             figures above include that",
            plant.steps_lost[0], plant.steps_lost[1]
        ));
    }
    // The swing-cancelling modes: a residual far above the planner's own tolerance means the
    // plant swings otherwise than the planner's model.
    let promised_m = (5.0 * planner.params().residual_tol_m).max(1e-3);
    if mode != PlanMode::TimeOptimal && plant.steps_lost == [0, 0] && plant.residual_swing_m > promised_m {
        w.push(format!(
            "warning: on the plant, the load still swings {:.2} mm after the move (the planner's model: {:.2} mm; \
             more than {:.2} mm): the plant's swing differs from the planner's model there (its pendulum lengths \
             {:.4} / {:.4} m; a measured [swing] section, or a drum or step size the model resolves poorly)",
            plant.residual_swing_m * 1e3,
            model_residual_m * 1e3,
            promised_m * 1e3,
            planner.model().axis(Axis::X).swing.length_m,
            planner.model().axis(Axis::Y).swing.length_m,
        ));
    }
    w
}

/// Writes `--trajectory-out` and `--plot` (the commanded positions and the plant's swing
/// displacement `len_m`·|φ| of `swing_trace`); returns the first failure, saying what was not
/// written.
fn write_files(
    args: &PlanArgs,
    rows: &[TrajectoryRow],
    title: &str,
    swing_trace: &[(f64, f64)],
    len_m: f64,
) -> Option<anyhow::Error> {
    let not_written =
        |opt: &str, e: anyhow::Error| e.context(format!("{opt} not written (the results are printed on stdout)"));
    let mut failure = None;
    if let Some(path) = &args.trajectory_out {
        let write =
            || std::fs::write(path, trajectory_csv(rows)).with_context(|| format!("cannot write {}", path.display()));
        failure = crate::outputs::write_output(path, write).err().map(|e| not_written("--trajectory-out", e));
    }
    if let Some(path) = &args.plot {
        let plot = LinePlot {
            title,
            x_label: "time  [s]",
            y_label: "position, swing displacement  [m]",
            series: vec![
                Series {
                    name: "x (commanded)".into(),
                    points: rows.iter().map(|r| (r.t_s, r.position_m[0])).collect(),
                },
                Series {
                    name: "y (commanded)".into(),
                    points: rows.iter().map(|r| (r.t_s, r.position_m[1])).collect(),
                },
                Series {
                    name: "swing displacement ℓ·|φ| (plant)".into(),
                    points: swing_trace.iter().step_by(5).map(|&(t, s)| (t, len_m * s)).collect(),
                },
            ],
        };
        let result = plot.write_svg_output(path);
        failure = failure.or_else(|| result.err().map(|e| not_written("--plot", e)));
    }
    failure
}

/// The trajectory as CSV: the header, then one row per sample.
fn trajectory_csv(rows: &[TrajectoryRow]) -> String {
    let mut csv = String::from("t,alpha_x,alpha_y,dalpha_x,dalpha_y,ddalpha_x,ddalpha_y,x,y,ddx,ddy\n");
    for r in rows {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{}",
            r.t_s,
            r.alpha.x.alpha_rad,
            r.alpha.y.alpha_rad,
            r.alpha.x.dalpha_rad_s,
            r.alpha.y.dalpha_rad_s,
            r.alpha.x.ddalpha_rad_s2,
            r.alpha.y.ddalpha_rad_s2,
            r.position_m[0],
            r.position_m[1],
            r.accel_m_s2[0],
            r.accel_m_s2[1]
        );
    }
    csv
}

/// The configuration's name of a cable by its index in the plant's order ([`CableId::ALL`]).
pub(crate) fn cable_name(index: usize) -> String {
    CableId::ALL.get(index).map_or_else(|| format!("cable {index}"), CableId::to_string)
}

/// A warning when a cable fell below `tension_min_n` on the plant, saying why it can and what
/// keeps it taut: the plan keeps its smooth tensions above the margin, the steppers' single
/// steps ring the cables about them.
fn low_tension_warning(
    cfg: &CraneConfig,
    planner: &Planner,
    mode: PlanMode,
    plant: &PlantReport,
) -> Result<Option<String>> {
    let t_min = planner.model().tension_min_n;
    if plant.min_tension_n >= t_min {
        return Ok(None);
    }
    let (at_s, cable) = plant.min_tension_at;
    let mut w = format!(
        "warning: on the plant, cable {} fell to {:.3} N at {at_s:.3} s, below tension_min_n = {t_min} N (slack events: {}).",
        cable_name(cable),
        plant.min_tension_n,
        plant.slack_events
    );
    let factor = planner.params().step_ripple_factor;
    if factor < 1.0 {
        let taut = Planner::new(cfg, PlannerParams { step_ripple_factor: 1.0, ..PlannerParams::from_config(cfg)? })?;
        let region = match taut.taut_box_for_m(mode)? {
            Some([x, y]) => {
                format!("x in [{:.3}, {:.3}] m, y in [{:.3}, {:.3}] m for this mode", x[0], x[1], y[0], y[1])
            }
            None => "empty for this configuration".to_string(),
        };
        let _ = write!(
            w,
            " Each motor step rings the cables about the plan's smooth tensions; with step_ripple_factor = {factor} \
             (in [planner]) the plan does not keep that ringing above tension_min_n. With 1 it does, and it refuses \
             goals where one step alone would take a cable below it: the region left is {region} \
             (`cbrc design taut` shows the margin along each axis)."
        );
    } else {
        let _ = write!(
            w,
            " The plan keeps {factor} x one step's modelled ringing above tension_min_n; the ringing of a train of \
             steps (slow stepping near the cables' axial resonance, steps falling in phase) can go deeper \
             (`cbrc design resonance --x X --y Y` shows the step rates that pump them there)."
        );
    }
    Ok(Some(w))
}

/// `cbrc bench planner`.
pub fn run_bench(args: &BenchPlannerArgs, cfg: &CraneConfig) -> Result<()> {
    let planner = Planner::new(cfg, PlannerParams::from_config(cfg)?)?;
    let pp = plant_params(cfg)?;
    let report = bench::run(&planner, &pp, &[PlanMode::SwingFree, PlanMode::Robust])?;
    let stats = |mode: PlanMode| report.modes.iter().find(|(m, _, _)| *m == mode).map(|(_, s, _)| s.clone());
    let (sf, rb) = match (stats(PlanMode::SwingFree), stats(PlanMode::Robust)) {
        (Some(a), Some(b)) => (a, b),
        _ => return Err(anyhow!("the benchmark produced no statistics")),
    };
    let block = |s: &bench::ModeStats, zvd: bool| {
        let mut v = json!({
            "plan_ms_p50": s.plan_ms_p50,
            "plan_ms_p99": s.plan_ms_p99,
            "duration_ratio_to_time_optimal": s.duration_ratio_to_time_optimal,
            "duration_ratio_to_zv": s.duration_ratio_to_zv,
            "residual_swing_m_max": s.residual_swing_m_max,
            "min_tension_margin_n": s.min_tension_margin_n,
            "fraction_within_0_9_zv": s.fraction_within_0_9_zv,
            "fraction_within_0_9_zv_within_limits": s.fraction_within_0_9_zv_within_limits,
            "model_min_tension_margin_n": s.model_min_tension_margin_n,
            "max_swing_rad": s.max_swing_rad,
            "moves_with_slack": s.moves_with_slack,
            "failures": s.failures,
        });
        if zvd {
            v["duration_ratio_to_zvd"] = json!(s.duration_ratio_to_zvd);
            v["fraction_within_zvd"] = json!(s.fraction_within_zvd);
            v["residual_swing_off_nominal_m_max"] = json!(s.residual_swing_off_nominal_m_max);
        }
        v
    };
    if args.json {
        println!("{}", json!({ "moves": report.moves, "swing_free": block(&sf, false), "robust": block(&rb, true) }));
        return Ok(());
    }
    let mut out = format!("{} moves; plant simulator for swing and tensions\n", MOVES.len());
    for (name, s, robust) in [("swing-free", &sf, false), ("robust", &rb, true)] {
        // The ZVD ratio and the off-nominal residual are robust mode's figures (the JSON's too):
        // swing-free plans are not run off-nominal.
        let robust_part = if robust {
            format!(
                ", / ZVD {:.3} (≤ 1 on {:.0} %); residual max {:.2} mm (off-nominal {:.2} mm)",
                s.duration_ratio_to_zvd,
                100.0 * s.fraction_within_zvd,
                s.residual_swing_m_max * 1e3,
                s.residual_swing_off_nominal_m_max * 1e3
            )
        } else {
            format!("; residual max {:.2} mm", s.residual_swing_m_max * 1e3)
        };
        let _ = writeln!(
            out,
            "{name:>10}: plan p50 {:.1} ms, p99 {:.1} ms; duration / time-optimal {:.3}, / ZV {:.3} (≤ 0.9 on {:.0} %, \
             of the ZV move within the drum limits on {:.0} %){robust_part}; \
             tension margin {:.3} N (model {:.3} N); {} with slack; {}",
            s.plan_ms_p50,
            s.plan_ms_p99,
            s.duration_ratio_to_time_optimal,
            s.duration_ratio_to_zv,
            100.0 * s.fraction_within_0_9_zv,
            100.0 * s.fraction_within_0_9_zv_within_limits,
            s.min_tension_margin_n,
            s.model_min_tension_margin_n,
            cbrc_model::num::count(s.moves_with_slack, "move"),
            cbrc_model::num::count(s.failures.len(), "failure")
        );
        for f in &s.failures {
            let _ = writeln!(out, "            {f}");
        }
    }
    print!("{out}");
    Ok(())
}
