//! `cbrc eval estimator`: runs the plant simulator with its sensors through the estimator's
//! evaluation scenarios in lockstep and prints the errors against the simulator's truth (a table,
//! or one JSON object with `--json`), and with `--seeds N` the spreads of each scenario's
//! position RMSEs (crane frame and 3-D) over the plant's noise seeds 1 to N. The logic lives in
//! `cbrc_estimator::eval`; this is the command-line layer.

use anyhow::Context;
use cbrc_estimator::eval::{self, Placement, ScenarioResult};
use cbrc_estimator::observability::{self, ObservabilityReport};
use cbrc_model::config::CraneConfig;
use serde_json::json;

/// Arguments of `cbrc eval estimator`.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalEstimatorArgs {
    /// Scenario to run: one of the standard five (workspace, push, step_loss, noise_x3,
    /// mass_off), a robustness scenario (late_out_of_order, cell_lost, all_cells_lost, outliers,
    /// unknown_swing, push_during_move, workspace_aggressive, mass_light, single_hmcm1,
    /// single_hmcm3, estop_in_move, estop_at_speed), or "all". Default: the standard five.
    #[arg(long, value_name = "NAME")]
    pub scenario: Option<String>,
    /// Print one JSON object on stdout and nothing else there.
    #[arg(long)]
    pub json: bool,
    /// Skip the speed benchmark (`updates_per_s` is then null).
    #[arg(long)]
    pub no_bench: bool,
    /// Also run every scenario with the plant's noise seeds 1 to N (1 to 100) and report the
    /// spread of its position RMSE: one seed's figure can be lucky. Default 1 (the scenario's
    /// own seed only).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub seeds: u64,
}

/// A position RMSE of a scenario over the plant's noise seeds `1..=n` (m).
#[derive(Debug, Clone, Copy, PartialEq)]
struct SeedSpread {
    min: f64,
    median: f64,
    max: f64,
    /// Seeds whose position RMSE is at most 1 mm, the requirement.
    within_1mm: usize,
}

/// The spreads over seeds `1..=n` of scenario `s`, whose run with its own seed gave `own`: of
/// the crane-frame position RMSE and of the 3-D one.
fn seed_spread(cfg: &CraneConfig, s: &eval::Scenario, own: &ScenarioResult, n: u64) -> anyhow::Result<[SeedSpread; 2]> {
    let mut runs = Vec::with_capacity(n as usize);
    for seed in 1..=n {
        if seed == s.seed {
            runs.push([own.pos_rmse_m, own.pos_3d_rmse_m]);
            continue;
        }
        let s = eval::Scenario { seed, ..s.clone() };
        let (r, _, _) =
            eval::run_scenario(cfg, &s, false).with_context(|| format!("scenario {} seed {seed}", s.name))?;
        runs.push([r.pos_rmse_m, r.pos_3d_rmse_m]);
    }
    Ok([0, 1].map(|i| {
        let v: Vec<f64> = runs.iter().map(|r| r[i]).collect();
        SeedSpread {
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            median: crate::replay::median(&v),
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            within_1mm: v.iter().filter(|&&p| p <= 1e-3).count(),
        }
    }))
}

/// The observability report of a scenario's placement (`cbrc design observability`), with
/// the cells the evaluation gives it.
fn placement_report(cfg: &CraneConfig, placement: Placement) -> anyhow::Result<ObservabilityReport> {
    let plant = eval::plant_params(cfg, placement, 1.0)?;
    let params = cbrc_estimator::model::EstimatorParams::from_plant(&plant)?;
    Ok(observability::report(&params, &placement.cables(), 10.0)?)
}

/// A figure in milliseconds rounded to 1e-6 ms (1 ns), as the JSON gives it: a detection time
/// computed from seconds read 38.000000000000256.
fn round_ms(ms: f64) -> f64 {
    (ms * 1e6).round() / 1e6
}

/// Runs the evaluation on the crane `cfg`.
pub fn run(args: &EvalEstimatorArgs, cfg: &CraneConfig) -> anyhow::Result<()> {
    let scenarios = match args.scenario.as_deref() {
        None => eval::standard_scenarios(),
        Some("all") => eval::all_scenarios(),
        Some(name) => vec![eval::scenario(name).map_err(|e| match e {
            // The CLI also takes "all".
            eval::EvalError::UnknownScenario(n, known) => eval::EvalError::UnknownScenario(n, format!("{known}, all")),
            e => e,
        })?],
    };
    let mut results: Vec<ScenarioResult> = Vec::with_capacity(scenarios.len());
    let mut spreads: Vec<Option<[SeedSpread; 2]>> = Vec::with_capacity(scenarios.len());
    for s in &scenarios {
        let (r, _, _) = eval::run_scenario(cfg, s, false).with_context(|| format!("scenario {}", s.name))?;
        spreads.push(if args.seeds > 1 { Some(seed_spread(cfg, s, &r, args.seeds)?) } else { None });
        results.push(r);
    }
    // What each placement cannot observe, once per placement run.
    let mut reports: Vec<(Placement, ObservabilityReport)> = Vec::new();
    for s in &scenarios {
        if !reports.iter().any(|(p, _)| *p == s.placement) {
            reports.push((s.placement, placement_report(cfg, s.placement)?));
        }
    }
    let report_of = |p: Placement| &reports.iter().find(|(q, _)| *q == p).expect("every placement reported").1;
    // A slip the scenario could not inject is not a slip the estimator missed: say so.
    for (r, s) in results.iter().zip(&scenarios).filter(|(r, _)| r.slips_not_injected > 0) {
        let v_max = eval::fitted_to(cfg, s).limits.v_max_rad_s;
        eprintln!(
            "warning: scenario {}: {} of its {} slips not injected (not counted as missed): the axis never turned \
             faster than {} rad/s ({} of the scenario's rate limit of {} rad/s, the configured dalpha_max_rad_s \
             where lower) after the slip's time",
            r.name,
            r.slips_not_injected,
            s.slips.len(),
            eval::SLIP_RATE_FRACTION * v_max,
            eval::SLIP_RATE_FRACTION,
            v_max
        );
    }
    // A slip the estimator does not look for on this crane: say where it watches.
    for (r, s) in results.iter().zip(&scenarios).filter(|(r, _)| r.slips_missed > 0) {
        let v_max = eval::fitted_to(cfg, s).limits.v_max_rad_s;
        let plant = eval::plant_params(cfg, s.placement, s.noise_factor)?;
        let params = cbrc_estimator::model::EstimatorParams::from_plant(&plant)?;
        let watch = params.slip_watch_rate_rad_s();
        if watch.iter().any(|w| *w >= v_max) {
            eprintln!(
                "warning: scenario {}: {} of its slips missed: the step-loss detector watches an axis only above \
                 {:.2} / {:.2} rad/s (x / y: at least {} steps/s, below which a slip rings the cells no more than \
                 the steps), which the scenario's {} rad/s does not exceed",
                r.name, r.slips_missed, watch[0], watch[1], params.tuning.slip_min_step_rate_hz, v_max
            );
        }
    }
    let updates_per_s = if args.no_bench { None } else { Some(eval::bench_updates_per_s()?) };
    if args.json {
        let list: Vec<_> = results
            .iter()
            .zip(&spreads)
            .zip(&scenarios)
            .map(|((r, spread), s)| {
                let obs = report_of(s.placement);
                let mut v = json!({
                    "name": r.name,
                    "cells": obs.cables,
                    "unobservable": obs.unobservable(),
                    "pos_rmse_m": r.pos_rmse_m,
                    "swing_rmse_rad": r.swing_rmse_rad,
                    "mass_err_rel": r.mass_err_rel,
                    "step_loss_detect_ms": r.step_loss_detect_ms.map(round_ms),
                    "pos_max_err_m": r.pos_max_err_m,
                    "pos_3d_rmse_m": r.pos_3d_rmse_m,
                    "pos_3d_max_err_m": r.pos_3d_max_err_m,
                    "frame_swing_rmse_rad": r.frame_swing_rmse_rad,
                    "load_swing_rmse_rad": r.load_swing_rmse_rad,
                    "slips_missed": r.slips_missed,
                    "slips_not_injected": r.slips_not_injected,
                    "step_loss_false_alarms": r.false_alarms,
                    "nees_mean": r.nees.mean,
                    "nees_bounds_95": [r.nees.lower_95, r.nees.upper_95],
                    "samples_gated": r.counters.samples_gated,
                    "samples_invalid": r.counters.samples_invalid,
                    "samples_too_old": r.counters.samples_too_old,
                    "open_loop_at_end": r.open_loop_at_end,
                    "simulated_s": r.simulated_s,
                });
                if let Some([crane, space]) = spread {
                    let of = |sp: &SeedSpread| {
                        json!({
                            "seeds": args.seeds,
                            "min": sp.min,
                            "median": sp.median,
                            "max": sp.max,
                            "within_1mm": sp.within_1mm,
                        })
                    };
                    v["pos_rmse_m_over_seeds"] = of(crane);
                    v["pos_3d_rmse_m_over_seeds"] = of(space);
                }
                v
            })
            .collect();
        println!("{}", json!({ "scenarios": list, "updates_per_s": updates_per_s }));
    } else {
        println!(
            "{:<22} {:>10} {:>10} {:>10} {:>9} {:>10} {:>9} {:>6} {:>7}",
            "scenario", "pos_rmse", "pos_max", "pos3d_rmse", "swing", "mass_err", "slip_det", "gated", "NEES"
        );
        for (r, spread) in results.iter().zip(&spreads) {
            let seeds = spread.map_or(String::new(), |[crane, space]| {
                let of = |sp: SeedSpread| {
                    format!(
                        "{:.3}/{:.3}/{:.3} mm, {} within 1 mm",
                        sp.min * 1e3,
                        sp.median * 1e3,
                        sp.max * 1e3,
                        sp.within_1mm
                    )
                };
                format!("   seeds 1-{} (min/median/max): {}; 3-D {}", args.seeds, of(crane), of(space))
            });
            println!(
                "{:<22} {:>8.3}mm {:>8.2}mm {:>8.3}mm {:>8.3}° {:>9.3}% {:>9} {:>6} {:>7.1}{seeds}",
                r.name,
                r.pos_rmse_m * 1e3,
                r.pos_max_err_m * 1e3,
                r.pos_3d_rmse_m * 1e3,
                r.swing_rmse_rad.to_degrees(),
                r.mass_err_rel * 100.0,
                r.step_loss_detect_ms.map_or("-".to_string(), |v| format!("{v:.0}ms")),
                r.counters.samples_gated,
                r.nees.mean
            );
        }
        for (_, obs) in &reports {
            let un = obs.unobservable();
            println!(
                "load cells on {}: unobservable {} (cbrc design observability)",
                obs.cables.join(" and "),
                if un.is_empty() { "none".to_string() } else { un.join(", ") }
            );
        }
        match updates_per_s {
            Some(u) => println!("estimator: {u:.0} updates/s on one core (replay of the workspace scenario)"),
            None => println!("estimator speed: not measured (--no-bench)"),
        }
    }
    Ok(())
}
