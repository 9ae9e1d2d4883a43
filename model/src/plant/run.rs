//! Running a whole trajectory on the plant (what `cbrc sim` does), its trace, and the
//! real-time benchmark.

use super::metrics::{residual_swing_m, swing_magnitude_rad, SimMetrics, RESIDUAL_WINDOW_S};
use super::params::{Axis, CableId, NaiveMoveLimits, PlantError, PlantParams};
use super::trajectory::{naive_move, Trajectory, TrajectoryError};
use super::{command_range, LoadCellSample, Plant, Push, Start, Truth};
use std::fmt::Write as _;
use thiserror::Error;

/// Errors of a run.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RunError {
    /// From the plant.
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// From the trajectory.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// A run option out of range.
    #[error("invalid run option {option} = {} (allowed: {allowed})", crate::num::Num(*.value))]
    BadOption {
        /// The option.
        option: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range.
        allowed: String,
    },
}

/// How to run a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// Control period (s), default 1 ms (1 kHz).
    pub control_dt_s: f64,
    /// Observation after the motion (s), default [`RESIDUAL_WINDOW_S`]; the residual swing
    /// uses at most the first 5 s of it.
    pub observe_s: f64,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Keep one [`TraceRow`] per control period.
    pub record_trace: bool,
    /// Disturbances (times since the start of the run).
    pub pushes: Vec<Push>,
}

impl RunOptions {
    /// Longest simulated phase (s): the trajectory's duration, the observation window after it
    /// and a benchmark run each lie within this (an hour; minutes of wall time at the plant's
    /// real-time factor).
    pub const MAX_SIMULATED_S: f64 = 3600.0;
}

impl Default for RunOptions {
    fn default() -> Self {
        Self { control_dt_s: 1e-3, observe_s: RESIDUAL_WINDOW_S, seed: 0, record_trace: true, pushes: Vec::new() }
    }
}

/// One control period of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    /// Time at the end of the period (s).
    pub t_s: f64,
    /// Commanded drum angles of the trajectory at `t_s` (rad), before rounding to steps.
    pub trajectory_alpha_rad: [f64; 2],
    /// Step counts, the sensor output (motor steps).
    pub step_counts: [i64; 2],
    /// The truth at `t_s`.
    pub truth: Truth,
}

/// Everything a run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutput {
    /// One row per control period (empty unless `record_trace`).
    pub trace: Vec<TraceRow>,
    /// All load-cell samples, in time order.
    pub samples: Vec<LoadCellSample>,
    /// The scores.
    pub metrics: SimMetrics,
    /// Where the load came to rest `(x, y, z)` (m), the residual swing's reference.
    pub rest_position_m: [f64; 3],
    /// The cables of the load cells, in cell order.
    pub load_cells: Vec<CableId>,
}

impl RunOutput {
    /// The trace as CSV: a header, then one line per control period. Columns: `t_s`, the
    /// trajectory's `traj_alpha_x_rad`/`_y`, `steps_x`/`_y`, true `alpha_x_rad`/`_y`,
    /// `omega_x_rad_s`/`_y`, `lost_steps_x`/`_y`, `load_x_m`..`load_z_m`,
    /// `load_vx_m_s`..`load_vz_m_s`, `frame_x_m`..`frame_z_m`, `load_swing_rad`,
    /// `load_swing_rate_rad_s`, `frame_swing_rad`, `frame_swing_rate_rad_s`, the six tensions
    /// `T_hmcm1_cable1_n`.., the six slack flags `slack_hmcm1_cable1` (0/1), and per load cell
    /// `lc<i>_<cable>_n`: the value of a sample completed in that period (empty otherwise).
    pub fn trace_csv(&self) -> String {
        let mut out = String::with_capacity(400 * (self.trace.len() + 1));
        out.push_str(
            "t_s,traj_alpha_x_rad,traj_alpha_y_rad,steps_x,steps_y,alpha_x_rad,alpha_y_rad,omega_x_rad_s,omega_y_rad_s,\
             lost_steps_x,lost_steps_y,load_x_m,load_y_m,load_z_m,load_vx_m_s,load_vy_m_s,load_vz_m_s,\
             frame_x_m,frame_y_m,frame_z_m,load_swing_rad,load_swing_rate_rad_s,frame_swing_rad,frame_swing_rate_rad_s",
        );
        for c in CableId::ALL {
            let _ = write!(out, ",T_hmcm{}_cable{}_n", c.module, c.cable);
        }
        for c in CableId::ALL {
            let _ = write!(out, ",slack_hmcm{}_cable{}", c.module, c.cable);
        }
        for (i, c) in self.load_cells.iter().enumerate() {
            let _ = write!(out, ",lc{i}_hmcm{}_cable{}_n", c.module, c.cable);
        }
        out.push('\n');
        let mut cursor = 0usize;
        let mut prev_ns = 0u64;
        let mut cells: Vec<Option<f64>> = vec![None; self.load_cells.len()];
        for r in &self.trace {
            let t = &r.truth;
            let _ = write!(
                out,
                "{},{},{},{},{},{},{},{},{},{},{}",
                r.t_s,
                r.trajectory_alpha_rad[0],
                r.trajectory_alpha_rad[1],
                r.step_counts[0],
                r.step_counts[1],
                t.alpha_rad[0],
                t.alpha_rad[1],
                t.omega_rad_s[0],
                t.omega_rad_s[1],
                t.lost_steps[0],
                t.lost_steps[1]
            );
            for v in t.load_pos_m.iter().chain(&t.load_vel_m_s).chain(&t.frame_pos_m) {
                let _ = write!(out, ",{v}");
            }
            let _ = write!(
                out,
                ",{},{},{},{}",
                t.load_swing_rad, t.load_swing_rate_rad_s, t.frame_swing_rad, t.frame_swing_rate_rad_s
            );
            for v in &t.tensions_n {
                let _ = write!(out, ",{v}");
            }
            for &s in &t.slack {
                out.push_str(if s { ",1" } else { ",0" });
            }
            cells.iter_mut().for_each(|c| *c = None);
            while cursor < self.samples.len() && self.samples[cursor].t_ns <= t.t_ns {
                let s = &self.samples[cursor];
                if s.t_ns > prev_ns || prev_ns == 0 {
                    if let Some(c) = cells.get_mut(s.cell) {
                        *c = Some(s.value_n);
                    }
                }
                cursor += 1;
            }
            for c in &cells {
                match c {
                    Some(v) => {
                        let _ = write!(out, ",{v}");
                    }
                    None => out.push(','),
                }
            }
            out.push('\n');
            prev_ns = t.t_ns;
        }
        out
    }
}

/// Runs `traj` on a plant built from `params`, starting at rest at the trajectory's first
/// point, then holds the last point for `observe_s`. Each control period the trajectory is
/// sampled at the period's end and rounded to whole steps.
pub fn run_trajectory(params: &PlantParams, traj: &Trajectory, opts: &RunOptions) -> Result<RunOutput, RunError> {
    let dt = opts.control_dt_s;
    if !(dt.is_finite() && (1e-5..=0.1).contains(&dt)) {
        return Err(RunError::BadOption { option: "control_dt_s", value: dt, allowed: "1e-5 to 0.1 s".into() });
    }
    let max_s = RunOptions::MAX_SIMULATED_S;
    if !(opts.observe_s.is_finite() && (0.0..=max_s).contains(&opts.observe_s)) {
        return Err(RunError::BadOption {
            option: "observe_s",
            value: opts.observe_s,
            allowed: format!("0 to {max_s} s"),
        });
    }
    if !(traj.duration_s().is_finite() && traj.duration_s() <= max_s) {
        return Err(RunError::BadOption {
            option: "trajectory duration_s",
            value: traj.duration_s(),
            allowed: format!("at most {max_s} s"),
        });
    }
    params.validate()?;
    let spr = [params.steps_per_rad(Axis::X), params.steps_per_rad(Axis::Y)];
    let first = traj.sample(0.0);
    for axis in Axis::BOTH {
        let (lo, hi) = command_range(params, axis)?.steps;
        let a = axis as usize;
        // Angles that round to an accepted step.
        traj.check_range(a, (lo as f64 - 0.5) / spr[a], (hi as f64 + 0.5 - 1e-9) / spr[a])?;
    }
    let start = [(first[0] * spr[0]).round() as i64, (first[1] * spr[1]).round() as i64];
    let mut plant = Plant::new(params, opts.seed, Start::at_rest(start))?;
    for p in &opts.pushes {
        plant.schedule_push(*p)?;
    }
    let dur = traj.duration_s();
    let total = dur + opts.observe_s;
    let n = ((total / dt) - 1e-9).ceil().max(1.0) as u64;
    let mut trace = Vec::with_capacity(if opts.record_trace { n as usize } else { 0 });
    let mut samples = Vec::new();
    let mut window = Vec::with_capacity((RESIDUAL_WINDOW_S / dt) as usize + 2);
    let mut max_swing: f64 = 0.0;
    for k in 1..=n {
        let t = k as f64 * dt;
        let a = traj.sample(t);
        let targets = [(a[0] * spr[0]).round() as i64, (a[1] * spr[1]).round() as i64];
        plant.step(dt, targets)?;
        let truth = plant.truth();
        max_swing = max_swing.max(swing_magnitude_rad(truth.load_swing_rad, truth.frame_swing_rad));
        if t > dur && t <= dur + RESIDUAL_WINDOW_S + 1e-9 {
            window.push((t, [truth.load_pos_m[0], truth.load_pos_m[1]]));
        }
        samples.extend_from_slice(plant.load_cell_samples());
        if opts.record_trace {
            trace.push(TraceRow { t_s: t, trajectory_alpha_rad: a, step_counts: plant.step_counts(), truth });
        }
    }
    let rest = plant.rest_position_m()?;
    let truth = plant.truth();
    let (tmin, tmax) = plant.tension_extrema_n();
    let metrics = SimMetrics {
        duration_s: dur,
        max_swing_rad: max_swing,
        residual_swing_m: residual_swing_m(window, dur, [rest[0], rest[1]]),
        min_tension_n: tmin,
        max_tension_n: tmax,
        slack_events: truth.slack_events,
        steps_lost: truth.lost_steps,
        simulated_s: n as f64 * dt,
    };
    Ok(RunOutput {
        trace,
        samples,
        metrics,
        rest_position_m: rest,
        load_cells: params.load_cells.iter().map(|c| c.cable).collect(),
    })
}

/// Simulated seconds per wall-clock second (one thread) of the plant at a 1 kHz control
/// rate and the physics step of `params`, over `simulated_s` seconds (in
/// `(0, RunOptions::MAX_SIMULATED_S]`, at least one control period is run) of naive
/// moves back and forth across the working area (both axes, ±0.3 m) with the default load
/// cells. Includes reading the truth and the sensors every control period, as a HAL would.
pub fn bench_realtime_factor(params: &PlantParams, simulated_s: f64) -> Result<f64, RunError> {
    let max_s = RunOptions::MAX_SIMULATED_S;
    if !(simulated_s.is_finite() && simulated_s > 0.0 && simulated_s <= max_s) {
        return Err(RunError::BadOption {
            option: "simulated_s",
            value: simulated_s,
            allowed: format!("(0, {max_s}] s"),
        });
    }
    let ik = |axis: Axis, x: f64| -> Result<f64, RunError> {
        params.hmcm(axis).inverse_kinematics(x, crate::hmcm::ArcModel::Exact).map(|j| j.v).map_err(|e| {
            RunError::Plant(PlantError::InvalidParam {
                field: "bench position".into(),
                value: crate::num::Num(x).to_string(),
                allowed: e.to_string(),
            })
        })
    };
    let a = [ik(Axis::X, 0.3)?, ik(Axis::Y, -0.3)?];
    let b = [ik(Axis::X, -0.3)?, ik(Axis::Y, 0.3)?];
    // Limits under which the motors never slip (the configured naive limits swing the load
    // hard enough that a long run's slips walked a rotor out of the modelled range), so any
    // length of run simulates the same back-and-forth.
    let limits = NaiveMoveLimits { v_max_rad_s: 10.0, a_max_rad_s2: 15.0, j_max_rad_s3: 150.0 };
    let (go, _) = naive_move(a, b, &limits, 1e-3)?;
    let (back, _) = naive_move(b, a, &limits, 1e-3)?;
    let spr = [params.steps_per_rad(Axis::X), params.steps_per_rad(Axis::Y)];
    let steps = |al: [f64; 2]| [(al[0] * spr[0]).round() as i64, (al[1] * spr[1]).round() as i64];
    let mut plant = Plant::new(params, 1, Start::at_rest(steps(a)))?;
    let dt = 1e-3;
    let n = ((simulated_s / dt).round() as u64).max(1);
    let leg = go.duration_s() + 1.0;
    let started = std::time::Instant::now();
    let mut guard = 0.0;
    for k in 1..=n {
        let t = k as f64 * dt;
        let phase = t % (2.0 * leg);
        let al = if phase < leg { go.sample(phase) } else { back.sample(phase - leg) };
        plant.step(dt, steps(al))?;
        let tr = plant.truth();
        guard += tr.tensions_n[0] + plant.load_cell_samples().len() as f64;
    }
    let wall = started.elapsed().as_secs_f64();
    std::hint::black_box(guard);
    Ok(n as f64 * dt / wall.max(1e-9))
}
