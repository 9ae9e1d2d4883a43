//! Diagnostics of the estimator's evaluation scenarios: where a scenario's position error comes
//! from, and what a tuning change does to every scenario. A development tool (the figures in
//! the README's Estimation section and in the commit messages were measured with it); the
//! evaluation itself is `cbrc eval estimator`.
//!
//! ```sh
//! cargo run --release -p cbrc-estimator --example diag -- push        # decomposition of one scenario
//! cargo run --release -p cbrc-estimator --example diag -- push 50     # and a trace row every 50 ms
//! SWEEP=std cargo run --release -p cbrc-estimator --example diag      # one line per scenario
//! TABLE=1 cargo run --release -p cbrc-estimator --example diag        # the issue's table (markdown)
//! ```
//!
//! Environment (all optional, for every mode):
//! - `TUNE=key=value,...`: overrides of [`Tuning`] fields (any of its numeric fields, by name),
//!   applied before the filter is built (its parameters are then validated as usual).
//! - `RING_SCALE=amplitude:time`: both axes' [`RingScale`] (the step mode's ringing factors)
//!   instead of the configured step mode's.
//! - `SEED=n`: the plant's noise seed instead of the scenario's.
//! - `CONFIG=FILE`: a crane configuration instead of the prototype's.
//! - `SWEEP=std|all|name,name,...`: one line per scenario (`std`: the five of the issue and the
//!   single-cell ones; `all`: every scenario): position RMSE and largest error (mm), swing RMSE
//!   (°), mass error (%), slip detection and resolution (ms), false step-loss alarms, gated
//!   samples, NIS disturbances, swing jumps, NEES and its 95 % bounds.
//! - `TABLE=1`: the five standard scenarios as `| name | pos_3d_rmse_m | swing_rmse_rad |
//!   mass_err_rel | step_loss_detect_ms | NEES | false alarms | swing jumps | disturbances |`.
//! - `SLIP=t0:t1`: with a scenario, every period between t0 and t1 (s): the step-loss offsets
//!   (estimated and true, rad), their σ, the flags and both cells' innovations.
//!
//! The decomposition splits the squared 3-D position error per second of the run into the frame
//! swing (`ℓ_f Δψ`), the drum angles (x and y, through the kinematics) and the load swing
//! (`ℓ_l Δφ`); a trace row shows the error components (mm), the offsets' errors (rad), both
//! cells' innovations and their σ (N), the true swings (°) and the filter's σ of the swings (rad)
//! and of the horizontal position (mm).

use cbrc_estimator::eval::{all_scenarios, run_scenario_with, scenario, standard_scenarios, Scenario, SETTLE_S};
use cbrc_estimator::model::{EstimatorParams, RingScale, Tuning};
use cbrc_model::config::CraneConfig;

/// Sets the numeric [`Tuning`] field `key` to `v`.
fn set(t: &mut Tuning, key: &str, v: f64) -> Result<(), String> {
    macro_rules! fields {
        ($($f:ident),* ; $($u:ident),*) => {
            match key {
                $(stringify!($f) => t.$f = v,)*
                $(stringify!($u) => t.$u = v as u32,)*
                _ => return Err(format!("unknown tuning field {key:?}")),
            }
        };
    }
    fields!(count_sigma_steps, tracking_hz, tracking_zeta, tracking_lag_s, q_drum_accel, q_swing_accel, q_offset,
        q_mass, model_sigma_n, model_sigma_per_rate_n, model_sigma_per_accel_n, ring_n_per_m, ring_time_s,
        ring_corner_hz, ring_cross_coupling, slip_innovation_n, slip_min_rate_rad_s, slip_min_rate_fraction,
        slip_min_step_rate_hz, slip_confirm_s, slip_confirm_n,
        slip_attribution_s, slip_mean_cycles, slip_sigma_cycles, slip_nis_threshold, disturbance_nis_threshold,
        disturbance_nis_cap, disturbance_ringing_factor, disturbance_holdoff_s, disturbance_reopen_rel, jump_window_s,
        jump_threshold, jump_sample_sigma, jump_min_age_s, jump_swing_sigma_rad, jump_swing_rate_sigma_rad_s,
        gate_sigma, initial_swing_sigma_rad, initial_swing_rate_sigma_rad_s, initial_mass_sigma_rel,
        initial_offset_sigma_steps, command_jump_min_rad_s, command_jump_rel_sigma, command_jump_ring_n_per_m_s,
        halt_min_rate_rad_s, halt_sigma_cycles_per_rad_s,
        restart_swing_sigma_rad, swing_unresolved_sigma_rad;
        slip_run_samples);
    Ok(())
}

/// The `TUNE` overrides.
fn overrides() -> Result<Vec<(String, f64)>, String> {
    let Ok(spec) = std::env::var("TUNE") else {
        return Ok(Vec::new());
    };
    spec.split(',')
        .filter(|s| !s.is_empty())
        .map(|kv| {
            let (k, v) = kv.split_once('=').ok_or_else(|| format!("TUNE entry {kv:?} is not key=value"))?;
            let v: f64 = v.parse().map_err(|e| format!("TUNE {k}: {e}"))?;
            set(&mut Tuning::default(), k, v)?;
            Ok((k.to_string(), v))
        })
        .collect()
}

/// The `RING_SCALE=amplitude:time` override of both axes' [`RingScale`].
fn ring_scale() -> Result<Option<RingScale>, String> {
    let Ok(spec) = std::env::var("RING_SCALE") else {
        return Ok(None);
    };
    let (a, t) = spec.split_once(':').ok_or_else(|| format!("RING_SCALE {spec:?} is not amplitude:time"))?;
    let num = |v: &str| v.parse::<f64>().map_err(|e| format!("RING_SCALE {v:?}: {e}"));
    Ok(Some(RingScale { amplitude: num(a)?, time: num(t)? }))
}

/// Runs `s` (with `SEED` and the overrides), keeping the trace if asked.
fn run(
    cfg: &CraneConfig,
    mut s: Scenario,
    tune: &[(String, f64)],
    trace: bool,
) -> Result<(cbrc_estimator::eval::ScenarioResult, Vec<cbrc_estimator::eval::TraceRow>), String> {
    if let Ok(seed) = std::env::var("SEED") {
        s.seed = seed.parse().map_err(|e| format!("SEED: {e}"))?;
    }
    let scale = ring_scale()?;
    let adjust = |p: &mut EstimatorParams| {
        for (k, v) in tune {
            // Checked in `overrides`.
            let _ = set(&mut p.tuning, k, *v);
        }
        if let Some(r) = scale {
            p.ring_scale = [r; 2];
        }
    };
    let (r, tr, _) = run_scenario_with(cfg, &s, trace, adjust).map_err(|e| e.to_string())?;
    Ok((r, tr))
}

fn main() {
    if let Err(e) = real_main() {
        eprintln!("diag: {e}");
        std::process::exit(2);
    }
}

fn real_main() -> Result<(), String> {
    let cfg = match std::env::var("CONFIG") {
        Ok(path) => CraneConfig::from_toml(&std::fs::read_to_string(&path).expect("CONFIG: readable"), &path)
            .expect("CONFIG: a valid configuration"),
        Err(_) => CraneConfig::prototype(),
    };
    let tune = overrides()?;
    if std::env::var("TABLE").is_ok() {
        for s in standard_scenarios() {
            let (r, _) = run(&cfg, s, &tune, false)?;
            println!(
                "| {} | {:.6} | {:.6} | {:.5} | {} | {:.2} | {} | {} | {} |",
                r.name,
                r.pos_3d_rmse_m,
                r.swing_rmse_rad,
                r.mass_err_rel,
                r.step_loss_detect_ms.map_or("null".into(), |v| format!("{v:.0}")),
                r.nees.mean,
                r.false_alarms,
                r.counters.swing_jumps,
                r.counters.disturbances
            );
        }
        return Ok(());
    }
    if let Ok(list) = std::env::var("SWEEP") {
        let scenarios: Vec<Scenario> = match list.as_str() {
            "all" => all_scenarios(),
            "std" => {
                let mut v = standard_scenarios();
                v.push(scenario("single_hmcm1").map_err(|e| e.to_string())?);
                v.push(scenario("single_hmcm3").map_err(|e| e.to_string())?);
                v
            }
            _ => list.split(',').map(|n| scenario(n).map_err(|e| e.to_string())).collect::<Result<_, _>>()?,
        };
        for s in scenarios {
            let (r, _) = run(&cfg, s, &tune, false)?;
            println!(
                "{:<20} pos {:6.3} max {:6.2} swing {:.3} mass {:.3}% det {:?} res {:?} fa {} gated {} dist {} jump {} \
                 NEES {:.1} [{:.1},{:.1}]",
                r.name,
                r.pos_3d_rmse_m * 1e3,
                r.pos_3d_max_err_m * 1e3,
                r.swing_rmse_rad.to_degrees(),
                r.mass_err_rel * 100.0,
                r.step_loss_detect_ms.map(|v| v.round()),
                r.step_loss_resolve_ms.map(|v| v.round()),
                r.false_alarms,
                r.counters.samples_gated,
                r.counters.disturbances,
                r.counters.swing_jumps,
                r.nees.mean,
                r.nees.lower_95,
                r.nees.upper_95
            );
        }
        return Ok(());
    }
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map_or("push", |s| s.as_str());
    let every_ms: usize = match args.get(2) {
        Some(v) => v.parse().map_err(|e| format!("trace period {v:?}: {e}"))?,
        None => 0,
    };
    let (r, trace) = run(&cfg, scenario(name).map_err(|e| e.to_string())?, &tune, true)?;
    println!(
        "{name}: pos RMSE {:.3} mm (max {:.2} mm), swing RMSE {:.3}°",
        r.pos_3d_rmse_m * 1e3,
        r.pos_3d_max_err_m * 1e3,
        r.swing_rmse_rad.to_degrees()
    );
    if let Ok(win) = std::env::var("SLIP") {
        let (lo, hi) = win
            .split_once(':')
            .and_then(|(a, b)| Some((a.parse::<f64>().ok()?, b.parse::<f64>().ok()?)))
            .ok_or_else(|| format!("SLIP={win:?} is not t0:t1"))?;
        for row in trace.iter().filter(|r| r.t_s > lo && r.t_s < hi) {
            let e = &row.est;
            println!(
                "{:7.3} offset est {:8.4} {:8.4} true {:8.4} {:8.4} sd {:.4} {:.4} suspected {:?} lost {:?} \
                 nu {:7.3} {:7.3} sd {:.3} {:.3}",
                row.t_s,
                e.step_offset_rad[0],
                e.step_offset_rad[1],
                row.true_offset_rad[0],
                row.true_offset_rad[1],
                e.sigma[2],
                e.sigma[7],
                e.flags.step_loss_suspected,
                e.flags.step_loss,
                row.innovation[0].0,
                row.innovation[1].0,
                row.innovation[0].1.sqrt(),
                row.innovation[1].1.sqrt()
            );
        }
    }
    // The filter's pendulum lengths, for the swing components.
    let mut pp = cbrc_estimator::eval::plant_params(&cfg, scenario(name).map_err(|e| e.to_string())?.placement, 1.0)
        .map_err(|e| e.to_string())?;
    pp.load_mass_kg = cfg.load.mass_kg;
    let ell = cbrc_estimator::model::Physics::new(EstimatorParams::from_plant(&pp).map_err(|e| e.to_string())?)
        .map_err(|e| e.to_string())?
        .ell_m;
    if every_ms > 0 {
        println!(
            "     t  ex ey ez (mm) | l_f dpsi, drum x, drum y, l_l dphi (mm) | offset errors x y (rad) | \
             nu0 sd0 nu1 sd1 (N) | true psi phi (deg) | sd psi phi (rad) | sd x y (mm)"
        );
    }
    let secs = trace.last().map_or(0, |r| r.t_s.ceil() as usize);
    let mut bins = vec![[0.0f64; 6]; secs + 1];
    for (k, row) in trace.iter().enumerate() {
        let (e, tr) = (&row.est, &row.truth);
        let err: [f64; 3] = std::array::from_fn(|i| e.load_pos_m[i] - tr.load_pos_m[i]);
        let epsi = (e.swing_rad[0] - tr.frame_swing_rad) * ell[0];
        let ephi = (e.swing_rad[1] - tr.load_swing_rad) * ell[1];
        let (eax, eay) = (err[0] - epsi, err[1] - ephi);
        if row.t_s >= SETTLE_S {
            let b = &mut bins[row.t_s as usize];
            b[0] += err.iter().map(|v| v * v).sum::<f64>();
            b[1] += epsi * epsi;
            b[2] += eax * eax;
            b[3] += eay * eay;
            b[4] += ephi * ephi;
            b[5] += 1.0;
        }
        if every_ms > 0 && k % every_ms == 0 {
            println!(
                "{:6.2} {:7.3} {:7.3} {:7.3} | {:7.3} {:7.3} {:7.3} {:7.3} | {:7.4} {:7.4} | {:7.3} {:6.3} {:7.3} {:6.3} \
                 | {:7.3} {:7.3} | {:.4} {:.4} | {:.3} {:.3}",
                row.t_s,
                err[0] * 1e3,
                err[1] * 1e3,
                err[2] * 1e3,
                epsi * 1e3,
                eax * 1e3,
                eay * 1e3,
                ephi * 1e3,
                e.step_offset_rad[0] - row.true_offset_rad[0],
                e.step_offset_rad[1] - row.true_offset_rad[1],
                row.innovation[0].0,
                row.innovation[0].1.sqrt(),
                row.innovation[1].0,
                row.innovation[1].1.sqrt(),
                tr.frame_swing_rad.to_degrees(),
                tr.load_swing_rad.to_degrees(),
                e.sigma[3],
                e.sigma[8],
                e.load_pos_sigma_m[0] * 1e3,
                e.load_pos_sigma_m[1] * 1e3
            );
        }
    }
    let total: f64 = bins.iter().map(|b| b[0]).sum();
    println!("per second: t, share of the squared error, RMS position, frame swing, drum x, drum y, load swing (mm)");
    for (i, b) in bins.iter().enumerate().filter(|(_, b)| b[5] > 0.0) {
        let rms = |v: f64| (v / b[5]).sqrt() * 1e3;
        println!(
            "{i:3} {:5.1} % {:7.3} | {:7.3} {:7.3} {:7.3} {:7.3}",
            100.0 * b[0] / total.max(f64::MIN_POSITIVE),
            rms(b[0]),
            rms(b[1]),
            rms(b[2]),
            rms(b[3]),
            rms(b[4])
        );
    }
    Ok(())
}
