//! Experiment (not used by the stack): the cables' ringing after one motor step, and a
//! phase-aware step timing that tries to keep it from building up. A diagnostic for work on
//! the planner's tension margin; what it showed is in the README's planning section.
//!
//! `step_timing ring` prints, for one step of each axis from rest at a few positions, each
//! cable's tension minima (ms after the step, and the drop below the settled value in N). On
//! the prototype each axis rings in one dominant mode ([`FX`], [`FY`]), losing about 23 % of
//! its amplitude per period (ζ ≈ 0.04); the y mode also shows, weaker, in HMCM 3's cables
//! away from y = 0, and the x mode in HMCM 1/2's.
//!
//! `step_timing [FACTOR] [LAG_STEPS] [--robust]` plans the benchmark set with
//! `step_ripple_factor = FACTOR` (default 1) and runs each plan on the plant twice: with the
//! count rounded every millisecond, as the HAL does, and with each step moved by up to
//! `LAG_STEPS` (default 1) from the rounded count when that leaves less modelled ringing. The
//! model is one damped oscillator per axis at the mode's frequency for the axis' position,
//! driven by the count's error against the planned count (the response to the smooth motion
//! is the planner's tension model). A step is never taken away from the planned count, and
//! never delayed by more than one period of the mode. It prints each move's lowest tension
//! both ways. `MAX_RATE=R` (steps/s) times only the steps of an axis slower than `R`;
//! `ONLY=i` runs benchmark move `i` alone; `DUMP=FILE` writes the rounded run's rows
//! `t, T(hmcm1.cable1), T(hmcm3.cable1), q_x, q̇_x/ω_x, q_y, q̇_y/ω_y` (N; steps) every
//! millisecond, to compare the oscillators' ringing with the cells' cables.

use cbrc_model::config::{Axis, CraneConfig};
use cbrc_model::plant::{self, Plant, PlantParams, Start};
use cbrc_planner::bench::{move_positions_for, MOVES};
use cbrc_planner::plant_eval::{plant_params, snap_to_steps};
use cbrc_planner::trajectory::Trajectory;
use cbrc_planner::{CraneState, PlanMode, PlanRequest, Planner, PlannerParams};
use std::f64::consts::TAU;

/// Frequency of x's mode (Hz, on HMCM 3's cables) against x (m), from `ring`: the period
/// between successive minima of hmcm3.cable1 after an x step (it does not change with y).
const FX: [(f64, f64); 6] = [(-0.25, 23.8), (-0.15, 24.4), (0.0, 25.4), (0.1, 24.4), (0.15, 23.0), (0.2, 22.0)];
/// Frequency of y's mode (Hz, on HMCM 1/2's cables) against y (m), as [`FX`] from
/// hmcm1.cable2 after a y step. At (0.2, 0.24) m the ringing beats (two modes); 16 Hz is a guess.
const FY: [(f64, f64); 7] =
    [(-0.3, 18.8), (-0.15, 18.9), (0.0, 19.6), (0.1, 18.7), (0.15, 17.2), (0.2, 16.6), (0.24, 16.0)];
/// Damping ratio of both modes (the amplitude falls by about 23 % per period).
const ZETA: f64 = 0.04;
/// Control period (s).
const DT_S: f64 = 1e-3;

/// Linear interpolation in a table sorted by its first column, held at the ends.
fn interp(table: &[(f64, f64)], x: f64) -> f64 {
    let (first, last) = (table[0], table[table.len() - 1]);
    if x <= first.0 {
        return first.1;
    }
    for w in table.windows(2) {
        if x <= w[1].0 {
            let f = (x - w[0].0) / (w[1].0 - w[0].0);
            return w[0].1 + f * (w[1].1 - w[0].1);
        }
    }
    last.1
}

/// The drum-angle step counts of a state at rest at `(x, y)`.
fn counts_at(planner: &Planner, pp: &PlantParams, x: f64, y: f64) -> Result<[i64; 2], Box<dyn std::error::Error>> {
    let st = CraneState::at_rest(planner.model(), x, y)?;
    let spr = [pp.steps_per_rad(plant::Axis::X), pp.steps_per_rad(plant::Axis::Y)];
    Ok([(st.alpha.x.alpha_rad * spr[0]).round() as i64, (st.alpha.y.alpha_rad * spr[1]).round() as i64])
}

/// One step of `axis` after 2 s at rest at `(x, y)`: each cable's minima over 0.4 s.
fn ring(planner: &Planner, pp: &PlantParams, x: f64, y: f64, axis: usize) -> Result<(), Box<dyn std::error::Error>> {
    let steps = counts_at(planner, pp, x, y)?;
    let mut p = Plant::new(pp, 0, Start::at_rest(steps))?;
    for _ in 0..2000 {
        p.step(DT_S, steps)?;
    }
    let settled = p.truth().tensions_n;
    let mut target = steps;
    target[axis] += 1;
    let mut rows = Vec::new();
    for _ in 0..400 {
        p.step(DT_S, target)?;
        rows.push(p.truth().tensions_n);
    }
    for (c, &at_rest) in settled.iter().enumerate() {
        let d: Vec<f64> = rows.iter().map(|r| r[c] - at_rest).collect();
        let minima: Vec<String> = (1..d.len() - 1)
            .filter(|&i| d[i] < d[i - 1] && d[i] <= d[i + 1] && d[i] < -0.05)
            .take(8)
            .map(|i| format!("{}:{:.2}", i + 1, d[i]))
            .collect();
        println!("  {} step, cable {c}: settled {at_rest:.3} N, minima (ms:N) {}", ["x", "y"][axis], minima.join(" "));
    }
    Ok(())
}

/// Where the count is moved from the rounded one: its limits.
struct Timing {
    lag_steps: f64,
    max_rate_steps_s: f64,
}

/// Runs `traj` on the plant from rest with each count rounded (`timing` `None`) or timed;
/// the lowest tension (N), its time (s) and cable, the largest count error (steps).
fn run(
    planner: &Planner,
    pp: &PlantParams,
    traj: &Trajectory,
    timing: Option<&Timing>,
) -> Result<(f64, f64, usize, f64), Box<dyn std::error::Error>> {
    let spr = [pp.steps_per_rad(plant::Axis::X), pp.steps_per_rad(plant::Axis::Y)];
    let ideal_at = |t: f64| {
        let a = traj.sample(t);
        ([a.x.alpha_rad * spr[0], a.y.alpha_rad * spr[1]], [a.x.dalpha_rad_s * spr[0], a.y.dalpha_rad_s * spr[1]])
    };
    let (start, _) = ideal_at(0.0);
    let mut n = start.map(|v| v.round() as i64);
    let mut p = Plant::new(pp, 0, Start::at_rest(n))?;
    // Per axis: the ringing phasor (q, q̇/ω) in steps, the previous ideal count, since when the
    // count has been off the rounded one.
    let mut z = [(0.0f64, 0.0f64); 2];
    let mut prev = start;
    let mut off_since: [Option<f64>; 2] = [None; 2];
    let (mut tmin, mut tmin_at, mut tmin_cable, mut max_err) = (f64::INFINITY, 0.0, 0, 0.0f64);
    let ticks = ((traj.duration_s() + 1.0) / DT_S).ceil() as u64;
    let mut dump = match (timing, std::env::var("DUMP")) {
        (None, Ok(path)) => Some(std::io::BufWriter::new(std::fs::File::create(path)?)),
        _ => None,
    };
    for k in 1..=ticks {
        let t = k as f64 * DT_S;
        let (ideal, rate) = ideal_at(t);
        for ax in 0..2 {
            let r = ideal[ax].round() as i64;
            let axis = if ax == 0 { Axis::X } else { Axis::Y };
            let pos = planner.model().axis(axis).position_of(ideal[ax] / spr[ax])?;
            let omega = TAU * interp(if ax == 0 { &FX } else { &FY }, pos);
            let (c, s) = ((omega * DT_S).cos(), (omega * DT_S).sin());
            let d = (-ZETA * omega * DT_S).exp();
            let (re, im) = z[ax];
            z[ax] = (d * (re * c + im * s), d * (im * c - re * s));
            z[ax].0 -= ideal[ax] - prev[ax];
            prev[ax] = ideal[ax];
            let Some(tm) = timing else {
                z[ax].0 += (r - n[ax]) as f64;
                n[ax] = r;
                continue;
            };
            if n[ax] == r {
                off_since[ax] = None;
            } else if off_since[ax].is_none() {
                off_since[ax] = Some(t);
            }
            let overdue = off_since[ax].is_some_and(|t0| t - t0 > TAU / omega);
            let target = if overdue || (r - n[ax]).abs() > 1 || rate[ax].abs() > tm.max_rate_steps_s {
                r
            } else {
                // Wait, or step towards the rounded count, or (moving) one ahead of it.
                let toward = if r != n[ax] {
                    n[ax] + (r - n[ax]).signum()
                } else if rate[ax].abs() > 1.0 {
                    n[ax] + rate[ax].signum() as i64
                } else {
                    n[ax]
                };
                let mut best = (f64::INFINITY, r);
                for cand in [n[ax], toward] {
                    let e = cand as f64 - ideal[ax];
                    if e.abs() > tm.lag_steps && cand != r {
                        continue;
                    }
                    let re = z[ax].0 + (cand - n[ax]) as f64;
                    let cost = re * re + z[ax].1 * z[ax].1 + 0.05 * e * e;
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
        p.step(DT_S, n)?;
        if let Some(f) = dump.as_mut() {
            use std::io::Write;
            let tr = p.truth().tensions_n;
            writeln!(f, "{t:.3},{},{},{},{},{},{}", tr[0], tr[4], z[0].0, z[0].1, z[1].0, z[1].1)?;
        }
        for (c, &tn) in p.truth().tensions_n.iter().enumerate() {
            if tn < tmin {
                (tmin, tmin_at, tmin_cable) = (tn, t, c);
            }
        }
    }
    let (end, _) = ideal_at(traj.duration_s());
    let goal = end.map(|v| v.round() as i64);
    if n != goal {
        return Err(format!("ended at {n:?} steps, the goal is {goal:?}").into());
    }
    Ok((tmin, tmin_at, tmin_cable, max_err))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let cfg = CraneConfig::prototype();
    let pp = plant_params(&cfg)?;
    if args.first().map(String::as_str) == Some("ring") {
        let planner = Planner::new(&cfg, PlannerParams::default())?;
        for (x, y) in
            [(0.0, 0.0), (-0.25, 0.0), (0.1, 0.0), (0.2, 0.0), (0.0, -0.3), (0.0, 0.2), (0.15, 0.15), (0.2, 0.24)]
        {
            println!("at ({x}, {y}) m");
            ring(&planner, &pp, x, y, 0)?;
            ring(&planner, &pp, x, y, 1)?;
        }
        return Ok(());
    }
    let plain: Vec<&String> = args.iter().filter(|a| !a.starts_with("--")).collect();
    let factor: f64 = plain.first().map_or(Ok(1.0), |a| a.parse())?;
    let timing = Timing {
        lag_steps: plain.get(1).map_or(Ok(1.0), |a| a.parse())?,
        max_rate_steps_s: std::env::var("MAX_RATE").map_or(Ok(f64::INFINITY), |v| v.parse())?,
    };
    let mode = if args.iter().any(|a| a == "--robust") { PlanMode::Robust } else { PlanMode::SwingFree };
    let planner = Planner::new(&cfg, PlannerParams { step_ripple_factor: factor, ..PlannerParams::default() })?;
    let (mut worst_rounded, mut worst_timed) = (f64::INFINITY, f64::INFINITY);
    println!("move  rounded: lowest N (t s, cable)   timed: lowest N (t s, cable), largest count error (steps)");
    let only: Option<usize> = std::env::var("ONLY").ok().map(|v| v.parse()).transpose()?;
    for (i, mv) in MOVES.iter().enumerate() {
        if only.is_some_and(|o| o != i) {
            continue;
        }
        let (from, to) = move_positions_for(&planner, mv, mode);
        let start = snap_to_steps(&pp, &CraneState::at_rest(planner.model(), from[0], from[1])?);
        let plan = planner.plan(&PlanRequest { start, goal_m: to, mode })?;
        let rounded = run(&planner, &pp, &plan.trajectory, None)?;
        let timed = run(&planner, &pp, &plan.trajectory, Some(&timing)).map_err(|e| format!("move {i}: {e}"))?;
        worst_rounded = worst_rounded.min(rounded.0);
        worst_timed = worst_timed.min(timed.0);
        println!(
            "{i:4}  {:.3} ({:.3}, {})   {:.3} ({:.3}, {}), {:.2}",
            rounded.0, rounded.1, rounded.2, timed.0, timed.1, timed.2, timed.3
        );
    }
    println!("lowest over the set: rounded {worst_rounded:.3} N, timed {worst_timed:.3} N");
    Ok(())
}
