//! Measures the cables' step ringing on the plant against the estimator's ringing model: the
//! tension the rigid-cable model leaves unexplained at the plant's true state, averaged over the
//! load cells' conversion windows (12.5 ms at 80 SPS), against the modelled ringing σ
//! (`update_ringing` / `model_var` of the filter, replayed on the true drum angles). A
//! development tool, as `diag`: the per-step-mode ringing factors of
//! [`cbrc_estimator::model::RingScale`] were measured with it (`RING_SCALE=amplitude:time` replays
//! other factors than the step mode's).
//!
//! ```sh
//! CONFIG=FILE cargo run --release -p cbrc-estimator --example ringing            # workspace scenario
//! CONFIG=FILE cargo run --release -p cbrc-estimator --example ringing -- step_loss
//! ```
//!
//! Environment: `CONFIG=FILE` (a crane configuration instead of the prototype's),
//! `RING_SCALE=amplitude:time`, `TRACE=t0:t1` (every window between t0 and t1, s).
//!
//! Output, per cell: by band of the cell's own axis's commanded step rate (steps/s), the number
//! of windows, the RMS of the unexplained tension (N), the RMS of the modelled σ (N) and their
//! ratio; after the moves (from the command's stop), the RMS per 100 ms, its decay time and its
//! ratio to the modelled σ; then single steps from rest on each axis at x or y = −0.2, 0, +0.2 m
//! (the own cell's unexplained tension in 1 ms samples over 1 s: peak, decay time of the RMS per
//! 100 ms fitted over 100–600 ms) and their means.

// The per-axis and per-cell loops index parallel arrays.
#![allow(clippy::needless_range_loop)]

use cbrc_estimator::eval::{run_scenario, scenario};
use cbrc_estimator::model::{idx, Command, EstimatorParams, Physics, RingScale, N};
use cbrc_model::config::CraneConfig;
use cbrc_model::plant::{Axis, Plant, Start, Truth};

/// The estimator's state vector at the plant's truth (offsets zero: the tension does not use them).
fn state_of(tr: &Truth, mass_kg: f64) -> [f64; N] {
    let mut x = [0.0; N];
    x[idx::ALPHA_X] = tr.alpha_rad[0];
    x[idx::RATE_X] = tr.omega_rad_s[0];
    x[idx::PSI] = tr.frame_swing_rad;
    x[idx::PSI_RATE] = tr.frame_swing_rate_rad_s;
    x[idx::ALPHA_Y] = tr.alpha_rad[1];
    x[idx::RATE_Y] = tr.omega_rad_s[1];
    x[idx::PHI] = tr.load_swing_rad;
    x[idx::PHI_RATE] = tr.load_swing_rate_rad_s;
    x[idx::MASS] = mass_kg;
    x
}

fn main() {
    let cfg = match std::env::var("CONFIG") {
        Ok(path) => CraneConfig::from_toml(&std::fs::read_to_string(&path).expect("CONFIG: readable"), &path)
            .expect("CONFIG: a valid configuration"),
        Err(_) => CraneConfig::prototype(),
    };
    let name = std::env::args().nth(1).unwrap_or_else(|| "workspace".into());
    let s = scenario(&name).expect("a scenario");
    let (_, trace, rec) = run_scenario(&cfg, &s, true).expect("the scenario runs");
    let pp = cbrc_estimator::eval::plant_params(&cfg, s.placement, 1.0).expect("plant parameters");
    let mut ep = EstimatorParams::from_plant(&pp).expect("estimator parameters");
    // `RING_SCALE=amplitude:time`: other factors than the step mode's (studies).
    if let Some((a, b)) = std::env::var("RING_SCALE").ok().as_deref().and_then(|v| v.split_once(':')) {
        let r = RingScale {
            amplitude: a.parse().expect("RING_SCALE amplitude"),
            time: b.parse().expect("RING_SCALE time"),
        };
        ep.ring_scale = [r; 2];
    }
    let t = ep.tuning;
    let ring_scale = ep.ring_scale;
    let rad_per_step = ep.rad_per_step;
    let phys = Physics::new(ep).expect("physics");
    // The true mass (the scenario's factor on the configured one).
    let mass = pp.load_mass_kg * s.mass_factor;
    // Cells: hmcm1.cable1 (axis y, tension 0), hmcm3.cable1 (axis x, tension 4).
    let cells = [(0usize, 1usize), (4, 0)];
    let mut ring_var = [0.0f64; 2];
    let mut last = rec.start_counts;
    let bands = [0.0, 1.0, 50.0, 150.0, 300.0, 500.0, 800.0, 1e9];
    // Per cell, per band: windows, sum of squared residual, sum of modelled variance.
    let mut acc = [[[0.0f64; 3]; 7]; 2];
    let win = 12.5e-3;
    let mut wsum = [0.0f64; 2];
    let mut wvar = [0.0f64; 2];
    let mut wrate = [0.0f64; 2];
    let mut wn = 0.0;
    // After each move: the window residuals' squares per 100 ms since the command stopped, per cell.
    let mut after = [[(0.0f64, 0.0f64, 0.0f64); 15]; 2];
    let mut stopped_at: Option<f64> = None;
    let mut wend = win;
    // `TRACE=t0:t1`: every window between t0 and t1 (s).
    let window = std::env::var("TRACE").ok().and_then(|w| {
        let (a, b) = w.split_once(':')?;
        Some((a.parse::<f64>().ok()?, b.parse::<f64>().ok()?))
    });
    for (row, (_, counts, cmd, _)) in trace.iter().zip(rec.periods.iter()) {
        let dt = 1e-3;
        for a in 0..2 {
            let decay = (-2.0 * dt / (t.ring_time_s * ring_scale[a].time)).exp();
            let steps = counts[a].abs_diff(last[a]) as f64;
            let rate = steps / dt;
            let k = phys.kin[a].eval(row.truth.alpha_rad[a]);
            let amp = t.ring_n_per_m * ring_scale[a].amplitude * k.d1_m_per_rad.abs() * rad_per_step[a];
            let w = 1.0 / (1.0 + (rate / t.ring_corner_hz).powi(2));
            ring_var[a] = ring_var[a] * decay + steps * 0.5 * amp * amp * w;
        }
        last = *counts;
        if cmd.rate_rad_s != [0.0; 2] {
            stopped_at = None;
        } else if stopped_at.is_none() && row.t_s > 2.0 {
            stopped_at = Some(row.t_s);
        }
        let e = phys.eval_values(&state_of(&row.truth, mass), cmd);
        for (c, &(ti, own)) in cells.iter().enumerate() {
            let mut v = t.model_sigma_n.powi(2);
            for a in 0..2 {
                let coupling = if a == own { 1.0 } else { t.ring_cross_coupling };
                v += coupling * ring_var[a] + (t.model_sigma_per_accel_n * cmd.accel_rad_s2[a]).powi(2);
            }
            wsum[c] += row.truth.tensions_n[ti] - e.tensions[ti].v;
            wvar[c] += v;
            wrate[c] += cmd.rate_rad_s[own].abs() / rad_per_step[own];
        }
        wn += 1.0;
        if row.t_s >= wend - 1e-9 {
            wend += win;
            if let Some((lo, hi)) = window {
                if row.t_s > lo && row.t_s < hi {
                    println!(
                        "{:7.3} rate y {:6.0} x {:6.0} steps/s | y cell {:7.3} sd {:6.3} | x cell {:7.3} sd {:6.3}",
                        row.t_s,
                        wrate[0] / wn,
                        wrate[1] / wn,
                        wsum[0] / wn,
                        (wvar[0] / wn).sqrt(),
                        wsum[1] / wn,
                        (wvar[1] / wn).sqrt()
                    );
                }
            }
            if let Some(t0) = stopped_at {
                let b = ((row.t_s - t0) / 0.1) as usize;
                if b < 15 {
                    for c in 0..2 {
                        let r = wsum[c] / wn;
                        after[c][b].0 += r * r;
                        after[c][b].1 += 1.0;
                        after[c][b].2 += wvar[c] / wn;
                    }
                }
            }
            if row.t_s > 1.0 {
                for c in 0..2 {
                    let r = wsum[c] / wn;
                    let rate = wrate[c] / wn;
                    let b = bands.iter().rposition(|&lo| rate >= lo).unwrap_or(0).min(6);
                    acc[c][b][0] += 1.0;
                    acc[c][b][1] += r * r;
                    acc[c][b][2] += wvar[c] / wn;
                }
            }
            wsum = [0.0; 2];
            wvar = [0.0; 2];
            wrate = [0.0; 2];
            wn = 0.0;
        }
    }
    println!("{name}: unexplained tension (window means) against the modelled sigma, by the own axis's step rate");
    for (c, label) in ["hmcm1.cable1 (y)", "hmcm3.cable1 (x)"].iter().enumerate() {
        println!("  {label}");
        for b in 0..7 {
            let [n, r2, v] = acc[c][b];
            if n > 0.0 {
                let (rms, sd) = ((r2 / n).sqrt(), (v / n).sqrt());
                println!(
                    "    {:>5}..{:<5} steps/s  n {:5}  rms {:6.3} N  model {:6.3} N  ratio {:5.2}",
                    bands[b],
                    if bands[b + 1] > 1e8 { f64::INFINITY } else { bands[b + 1] },
                    n,
                    rms,
                    sd,
                    rms / sd
                );
            }
        }
    }
    // The ringing after the moves: RMS per 100 ms since the command stopped, and its decay time
    // (least squares of ln RMS over 0.1..1.0 s), per cell.
    for (c, label) in ["hmcm1.cable1", "hmcm3.cable1"].iter().enumerate() {
        let env: Vec<f64> = after[c].iter().map(|(s2, n, _)| (s2 / n.max(1.0)).sqrt()).collect();
        let ratio: Vec<String> =
            after[c].iter().map(|(s2, n, v)| format!("{:.2}", (s2 / v.max(1e-30)).sqrt() * 1.0f64.min(*n))).collect();
        let pts: Vec<(f64, f64)> = (1..10).map(|w| (0.1 * w as f64 + 0.05, env[w].ln())).collect();
        let n = pts.len() as f64;
        let (mx, my) = (pts.iter().map(|q| q.0).sum::<f64>() / n, pts.iter().map(|q| q.1).sum::<f64>() / n);
        let slope = pts.iter().map(|q| (q.0 - mx) * (q.1 - my)).sum::<f64>()
            / pts.iter().map(|q| (q.0 - mx).powi(2)).sum::<f64>();
        let e: Vec<String> = env.iter().map(|v| format!("{v:.3}")).collect();
        println!("  after the moves, {label}: decay {:.3} s, RMS per 100 ms {}", -1.0 / slope, e.join(" "));
        println!("    RMS / modelled sigma per 100 ms {}", ratio.join(" "));
    }
    // Single steps from rest at several positions, each axis: the own cell's unexplained tension
    // (1 ms samples, no window averaging) over the next second: its peak, the RMS per 100 ms
    // window, and the envelope's decay time (least squares of ln RMS over 100..600 ms).
    let mut p = pp.clone();
    p.load_cells.clear();
    p.load_mass_kg = mass;
    let spr = [p.steps_per_rad(Axis::X), p.steps_per_rad(Axis::Y)];
    let (mut sum_peak, mut sum_tau, mut n_fit) = (0.0, 0.0, 0.0);
    for axis in 0..2 {
        for pos in [-0.2, 0.0, 0.2] {
            let at = [0, 1].map(|a| {
                let h = p.hmcm(if a == 0 { Axis::X } else { Axis::Y });
                let al = h.inverse_kinematics(pos, cbrc_model::hmcm::ArcModel::Exact).expect("ik").v;
                (al * spr[a]).round() as i64
            });
            let mut plant = Plant::new(&p, 1, Start::at_rest(at)).expect("plant");
            for _ in 0..200 {
                plant.step(1e-3, at).expect("step");
            }
            let mut target = at;
            target[axis] += 1;
            let mut hold = Command::hold([at[0] as f64 / spr[0], at[1] as f64 / spr[1]]);
            hold.alpha_rad[axis] = target[axis] as f64 / spr[axis];
            let (ti, _) = cells[1 - axis];
            let mut peak = 0.0f64;
            let mut env = [0.0f64; 10];
            for i in 0..1000 {
                plant.step(1e-3, target).expect("step");
                let tr = plant.truth();
                let r = tr.tensions_n[ti] - phys.eval_values(&state_of(&tr, mass), &hold).tensions[ti].v;
                peak = peak.max(r.abs());
                env[i / 100] += r * r / 100.0;
            }
            let env = env.map(f64::sqrt);
            // ln env = c - t / tau over the windows 1..=5 (their centres, s).
            let pts: Vec<(f64, f64)> = (1..=5).map(|w| (0.1 * w as f64 + 0.05, env[w].ln())).collect();
            let (mx, my) = (pts.iter().map(|q| q.0).sum::<f64>() / 5.0, pts.iter().map(|q| q.1).sum::<f64>() / 5.0);
            let slope = pts.iter().map(|q| (q.0 - mx) * (q.1 - my)).sum::<f64>()
                / pts.iter().map(|q| (q.0 - mx).powi(2)).sum::<f64>();
            let tau = -1.0 / slope;
            sum_peak += peak;
            sum_tau += tau;
            n_fit += 1.0;
            let e: Vec<String> = env.iter().map(|v| format!("{v:.3}")).collect();
            println!(
                "  1 step on {} at {pos:+.1} m: peak {peak:.3} N, decay {tau:.3} s, RMS per 100 ms {}",
                ["x", "y"][axis],
                e.join(" ")
            );
        }
    }
    println!("  mean peak {:.3} N, mean decay time {:.3} s", sum_peak / n_fit, sum_tau / n_fit);
}
