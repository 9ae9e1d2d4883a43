//! Experiment (not used by the stack): the cables' ringing after one motor step, and a
//! phase-aware step timing that tries to keep it from building up.
//!
//! `step_timing ring` prints, for one step of each axis from rest, each cable's tension minima
//! (ms after the step: its drop below the settled value, N). On the prototype each axis rings in
//! one dominant mode: x (HMCM 3's cables) about 25 Hz at the centre and 22.7 Hz at (0.15, 0.15) m,
//! y (HMCMs 1/2) about 19.6 Hz, each losing about 23 % of its amplitude per period (ζ ≈ 0.04).
//!
//! `step_timing [FACTOR] [LAG_STEPS] [--robust]` plans the benchmark set with
//! `step_ripple_factor = FACTOR` and runs each plan on the plant twice: with the count rounded
//! every millisecond (as the HAL does) and with a step moved by up to `LAG_STEPS` from the
//! rounded count when that leaves a smaller ringing phasor (a fixed 24 Hz / 19.6 Hz mode per
//! axis). It prints each move's lowest tension both ways. Result on 2026-12-23 (factor 1,
//! swing-free): most moves' lowest tension rises by 0.2–1.2 N, but some fall (one to 0.14 N)
//! and the worst case over the set jumps about with `LAG_STEPS` (0.06, 0.42, 0.14, 0.38 N at
//! 0.6, 0.8, 1.0, 1.2 against 0.49 N rounded): a fixed-frequency phasor is not good enough.
//! Next: the mode's frequency from the position, and a look-ahead instead of a greedy choice.

use cbrc_model::config::CraneConfig;
use cbrc_model::plant::{self, Plant, Start};
use cbrc_planner::bench::{move_positions_for, MOVES};
use cbrc_planner::plant_eval::{plant_params, snap_to_steps};
use cbrc_planner::{CraneState, PlanMode, PlanRequest, Planner, PlannerParams};

fn ring(x: f64, y: f64, axis: usize) -> Result<(), Box<dyn std::error::Error>> {
    let cfg = CraneConfig::prototype();
    let pp = plant_params(&cfg)?;
    let m = Planner::new(&cfg, PlannerParams::default())?;
    let st = CraneState::at_rest(m.model(), x, y)?;
    let spr = [pp.steps_per_rad(plant::Axis::X), pp.steps_per_rad(plant::Axis::Y)];
    let steps = [(st.alpha.x.alpha_rad * spr[0]).round() as i64, (st.alpha.y.alpha_rad * spr[1]).round() as i64];
    let mut p = Plant::new(&pp, 0, Start::at_rest(steps))?;
    for _ in 0..2000 {
        p.step(1e-3, steps)?;
    }
    let settled = p.truth().tensions_n;
    let mut target = steps;
    target[axis] += 1;
    let mut rows = Vec::new();
    for k in 0..400 {
        p.step(1e-3, target)?;
        rows.push((k as f64 * 1e-3, p.truth().tensions_n));
    }
    for (c, &at_rest) in settled.iter().enumerate() {
        let d: Vec<f64> = rows.iter().map(|r| r.1[c] - at_rest).collect();
        // local minima times
        let mins: Vec<String> = (1..d.len() - 1)
            .filter(|&i| d[i] < d[i - 1] && d[i] <= d[i + 1] && d[i] < -0.05)
            .take(8)
            .map(|i| format!("{}:{:.2}", i, d[i]))
            .collect();
        println!("axis {axis} cable {c}: settled {at_rest:.3} N, minima (ms:N) {}", mins.join(" "));
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("ring") {
        ring(0.0, 0.0, 0)?;
        ring(0.0, 0.0, 1)?;
        ring(0.15, 0.15, 0)?;
        return Ok(());
    }
    let factor: f64 = args.first().map_or(Ok(1.0), |a| a.parse())?;
    let robust = args.iter().any(|a| a == "--robust");
    let lag: f64 = args.get(1).map_or(Ok(1.0), |a| a.parse())?;
    let mode = if robust { PlanMode::Robust } else { PlanMode::SwingFree };
    let cfg = CraneConfig::prototype();
    let planner = Planner::new(&cfg, PlannerParams { step_ripple_factor: factor, ..PlannerParams::default() })?;
    let pp = plant_params(&cfg)?;
    let spr = [pp.steps_per_rad(plant::Axis::X), pp.steps_per_rad(plant::Axis::Y)];
    let (mut worst_round, mut worst_shaped) = (f64::INFINITY, f64::INFINITY);
    for (i, mv) in MOVES.iter().enumerate() {
        let (from, to) = move_positions_for(&planner, mv, mode);
        let start = snap_to_steps(&pp, &CraneState::at_rest(planner.model(), from[0], from[1])?);
        let plan = planner.plan(&PlanRequest { start, goal_m: to, mode })?;
        let mut out = Vec::new();
        for shaped in [false, true] {
            let traj = &plan.trajectory;
            let s0 = traj.sample(0.0);
            let n0 = [(s0.x.alpha_rad * spr[0]).round() as i64, (s0.y.alpha_rad * spr[1]).round() as i64];
            let mut p = Plant::new(&pp, 0, Start::at_rest(n0))?;
            let mut n = n0;
            let omega = [std::f64::consts::TAU * 24.0, std::f64::consts::TAU * 19.6];
            let zeta = 0.04;
            let dt = 1e-3;
            let mut z = [(0.0f64, 0.0f64); 2];
            let mut tmin = f64::INFINITY;
            let mut max_err = 0.0f64;
            let steps_n = ((traj.duration_s() + 1.0) / dt).ceil() as u64;
            for k in 1..=steps_n {
                let t = k as f64 * dt;
                let a = traj.sample(t);
                let ideal = [a.x.alpha_rad * spr[0], a.y.alpha_rad * spr[1]];
                for ax in 0..2 {
                    // rotate and decay the ring phasor
                    let (c, s) = ((omega[ax] * dt).cos(), (omega[ax] * dt).sin());
                    let d = (-zeta * omega[ax] * dt).exp();
                    let (re, im) = z[ax];
                    z[ax] = (d * (re * c - im * s), d * (re * s + im * c));
                    let r = ideal[ax].round() as i64;
                    let target = if !shaped || (r - n[ax]).abs() > 1 {
                        r
                    } else {
                        let mut best = (f64::INFINITY, n[ax]);
                        for cand in [n[ax] - 1, n[ax], n[ax] + 1] {
                            let e = cand as f64 - ideal[ax];
                            if e.abs() > lag && cand != r {
                                continue;
                            }
                            let dz = (cand - n[ax]) as f64;
                            let (re, im) = (z[ax].0 + dz, z[ax].1);
                            let cost = re * re + im * im + 0.05 * e * e;
                            if cost < best.0 {
                                best = (cost, cand);
                            }
                        }
                        best.1
                    };
                    z[ax].0 += (target - n[ax]) as f64;
                    n[ax] = target;
                    max_err = max_err.max((n[ax] as f64 - ideal[ax]).abs());
                }
                p.step(dt, n)?;
                tmin = tmin.min(p.truth().tensions_n.iter().cloned().fold(f64::INFINITY, f64::min));
            }
            out.push((tmin, max_err, p.truth().slack_events));
        }
        worst_round = worst_round.min(out[0].0);
        worst_shaped = worst_shaped.min(out[1].0);
        println!(
            "{i:2}  round: Tmin {:.3} N slack {}   shaped: Tmin {:.3} N slack {} max lag {:.2} steps",
            out[0].0, out[0].2, out[1].0, out[1].2, out[1].1
        );
    }
    println!("worst: round {worst_round:.3} N, shaped {worst_shaped:.3} N");
    Ok(())
}
