//! Plans run on the nonlinear plant simulator of `cbrc_model::plant` (steppers, elastic
//! cables, 3-D frame and load pendulums): residual swing, swing, tensions, lost steps, as the
//! plant measures them. This is the evaluation the acceptance figures of the planner use;
//! the planner's own [`crate::evaluate`] is its internal check.
//!
//! The control loop is the HAL's: every control period (1 ms) the trajectory is sampled at
//! the period's end and rounded to whole motor steps. A plan's start is snapped to whole
//! steps ([`snap_to_steps`]) so the plant starts exactly where the plan does.

use crate::error::PlannerError;
use crate::planner::CraneState;
use crate::trajectory::Trajectory;
use cbrc_model::config::{Axis, CraneConfig};
use cbrc_model::plant::{self, residual_swing_m, swing_magnitude_rad, Plant, PlantParams, Start, RESIDUAL_WINDOW_S};
use serde::{Deserialize, Serialize};

/// What the plant measured for one plan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlantReport {
    /// Peak horizontal displacement of the load from its rest point over the 5 s after the
    /// commanded motion ends (m).
    pub residual_swing_m: f64,
    /// Largest swing magnitude `√(φ² + ψ²)` over the run (rad).
    pub max_swing_rad: f64,
    /// Largest swing magnitude during the commanded motion only (rad).
    pub max_swing_motion_rad: f64,
    /// Lowest tension of any cable (N).
    pub min_tension_n: f64,
    /// Highest tension (N).
    pub max_tension_n: f64,
    /// Taut→slack transitions.
    pub slack_events: u64,
    /// Lost motor steps `[x, y]` at the end.
    pub steps_lost: [i64; 2],
    /// Swing magnitude when the commanded motion ends (rad).
    pub end_swing_rad: f64,
    /// Largest swing magnitude over the window `[duration, duration + observe]` (rad).
    pub residual_swing_rad: f64,
    /// When the lowest tension sampled at the control rate occurred (s), and its cable index
    /// (plant order: HMCM 1 cables 1, 2; HMCM 2 cables 1, 2; HMCM 3 cables 1, 2).
    pub min_tension_at: (f64, usize),
}

/// Plant parameters for a crane configuration (`PlantParams::from_config`: the geometry,
/// masses, cable stiffness, inertias, gear ratio and stepping mode of `cfg`; the plant's
/// documented defaults for the rest).
pub fn plant_params(cfg: &CraneConfig) -> Result<PlantParams, PlannerError> {
    PlantParams::from_config(cfg).map_err(plant_err)
}

/// The plant with both pendulum lengths scaled by `length_scale` (the depth `d_L` of every
/// module, so the swing modes' lengths change; the plan is not told).
pub fn with_length_scale(params: &PlantParams, length_scale: f64) -> PlantParams {
    let mut p = params.clone();
    p.hmcm12.d_l_m *= length_scale;
    p.hmcm3.d_l_m *= length_scale;
    p
}

/// The plant's axis (motor) for a crane axis.
pub fn plant_axis(axis: Axis) -> plant::Axis {
    match axis {
        Axis::X => plant::Axis::X,
        Axis::Y => plant::Axis::Y,
    }
}

/// The state with its drum angles moved to the nearest whole motor step of the plant.
pub fn snap_to_steps(params: &PlantParams, state: &CraneState) -> CraneState {
    let mut s = *state;
    for axis in [Axis::X, Axis::Y] {
        let pa = plant_axis(axis);
        let a = match axis {
            Axis::X => &mut s.alpha.x,
            Axis::Y => &mut s.alpha.y,
        };
        a.alpha_rad = params.alpha_from_steps(pa, params.steps_from_alpha(pa, a.alpha_rad));
    }
    s
}

/// One motor step of `axis` (`+1` or `−1`) on the plant from rest at `state`'s drum angles
/// (rounded to steps) after 2 s of settling: each cable's settled tension and its lowest
/// over the 0.5 s after the step (N, plant order). What one step alone does to the cables,
/// whatever the plan (the check of [`crate::model::CraneModel::step_ripple_n`]).
pub fn one_step_from_rest(
    params: &PlantParams,
    state: &CraneState,
    axis: Axis,
    direction: i64,
) -> Result<([f64; 6], [f64; 6]), PlannerError> {
    check_direction(direction)?;
    let dt = 1e-3;
    let (mut p, counts) = settled_at(params, state, dt)?;
    let settled = p.truth().tensions_n;
    let mut target = counts;
    target[plant_axis(axis) as usize] += direction;
    let mut lowest = settled;
    for _ in 0..500 {
        p.step(dt, target).map_err(plant_err)?;
        for (l, t) in lowest.iter_mut().zip(p.truth().tensions_n) {
            *l = l.min(t);
        }
    }
    Ok((settled, lowest))
}

/// Seconds of steady stepping before [`constant_rate_lowest`] starts watching: the ringing of
/// the start (a jump of the step rate) decays to about 15 % by then (its amplitude's decay time
/// is about 0.25 s on the prototype).
pub const RATE_SETTLE_S: f64 = 0.5;
/// Seconds [`constant_rate_lowest`] watches the cables while the motor keeps its rate.
pub const RATE_WATCH_S: f64 = 0.5;

/// The plant stepping one motor at a constant rate: from rest at `state`'s drum angles (after
/// 2 s of settling), motor `axis` steps at `rate_steps_s` motor steps per second in
/// `direction` (`+1` or `−1`) while the other holds, for [`RATE_SETTLE_S`] and then
/// [`RATE_WATCH_S`]. Returns each cable's lowest tension over the second part (N, plant
/// order): what steady stepping at that rate does to the cables once the start's ringing has
/// died down. A rate near a cable mode's frequency (or a simple fraction of it) pumps the mode
/// step after step; one step alone rings it only once ([`one_step_from_rest`]).
pub fn constant_rate_lowest(
    params: &PlantParams,
    state: &CraneState,
    axis: Axis,
    direction: i64,
    rate_steps_s: f64,
) -> Result<[f64; 6], PlannerError> {
    check_direction(direction)?;
    if !(rate_steps_s.is_finite() && rate_steps_s > 0.0 && rate_steps_s <= 10_000.0) {
        return Err(PlannerError::Parameter {
            name: "rate_steps_s",
            value: rate_steps_s,
            allowed: "(0, 10000] motor steps per second".into(),
        });
    }
    let dt = 1e-3;
    let (mut p, counts) = settled_at(params, state, dt)?;
    let stepped = plant_axis(axis) as usize;
    let settle = (RATE_SETTLE_S / dt).round() as usize;
    let total = settle + (RATE_WATCH_S / dt).round() as usize;
    let mut lowest = [f64::INFINITY; 6];
    for k in 1..=total {
        let mut target = counts;
        // The count the HAL would command: the steps due by the end of this period.
        target[stepped] += direction * (rate_steps_s * k as f64 * dt).floor() as i64;
        p.step(dt, target).map_err(plant_err)?;
        if k > settle {
            for (l, t) in lowest.iter_mut().zip(p.truth().tensions_n) {
                *l = l.min(t);
            }
        }
    }
    Ok(lowest)
}

fn check_direction(direction: i64) -> Result<(), PlannerError> {
    if direction.abs() == 1 {
        Ok(())
    } else {
        Err(PlannerError::Parameter { name: "direction", value: direction as f64, allowed: "+1 or -1".into() })
    }
}

/// The plant at rest at `state`'s drum angles (rounded to steps) after 2 s of settling in
/// periods of `dt` seconds, and those step counts.
fn settled_at(params: &PlantParams, state: &CraneState, dt: f64) -> Result<(Plant, [i64; 2]), PlannerError> {
    let counts = [
        params.steps_from_alpha(plant::Axis::X, state.alpha.x.alpha_rad),
        params.steps_from_alpha(plant::Axis::Y, state.alpha.y.alpha_rad),
    ];
    let mut p = Plant::new(params, 0, Start::at_rest(counts)).map_err(plant_err)?;
    for _ in 0..(2.0 / dt).round() as usize {
        p.step(dt, counts).map_err(plant_err)?;
    }
    Ok((p, counts))
}

fn plant_err(e: impl std::fmt::Display) -> PlannerError {
    PlannerError::Plant(e.to_string())
}

/// Runs `traj` on the plant from `start` (its drum angles rounded to steps, its swing as the
/// plant's initial swing), then holds the last point for `observe_s` seconds.
/// `trace` receives `(t_s, swing magnitude rad)` every control period when given.
pub fn run_on_plant(
    params: &PlantParams,
    traj: &Trajectory,
    start: &CraneState,
    observe_s: f64,
    mut trace: Option<&mut Vec<(f64, f64)>>,
) -> Result<PlantReport, PlannerError> {
    if !(observe_s.is_finite() && (0.0..=600.0).contains(&observe_s)) {
        return Err(PlannerError::Parameter { name: "observe_s", value: observe_s, allowed: "[0, 600] s".into() });
    }
    let dt = 1e-3;
    let spr = [params.steps_per_rad(plant::Axis::X), params.steps_per_rad(plant::Axis::Y)];
    let to_steps = |a: [f64; 2]| [(a[0] * spr[0]).round() as i64, (a[1] * spr[1]).round() as i64];
    let s0 = traj.sample(0.0);
    let st = Start {
        steps: to_steps([s0.x.alpha_rad, s0.y.alpha_rad]),
        settled: true,
        load_swing_rad: start.swing.phi_y_rad,
        load_swing_rate_rad_s: start.swing.dphi_y_rad_s,
        frame_swing_rad: start.swing.phi_x_rad,
        frame_swing_rate_rad_s: start.swing.dphi_x_rad_s,
    };
    let mut p = Plant::new(params, 0, st).map_err(plant_err)?;
    let dur = traj.duration_s();
    let n = (((dur + observe_s) / dt) - 1e-9).ceil().max(1.0) as u64;
    let mut window = Vec::new();
    let (mut tmin_seen, mut tmin_at) = (f64::INFINITY, (0.0, 0));
    let (mut max_swing, mut max_motion, mut end_swing, mut resid_rad) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for k in 1..=n {
        let t = k as f64 * dt;
        let a = traj.sample(t);
        p.step(dt, to_steps([a.x.alpha_rad, a.y.alpha_rad])).map_err(plant_err)?;
        let tr = p.truth();
        let sw = swing_magnitude_rad(tr.load_swing_rad, tr.frame_swing_rad);
        for (c, &tn) in tr.tensions_n.iter().enumerate() {
            if tn < tmin_seen {
                tmin_seen = tn;
                tmin_at = (t, c);
            }
        }
        max_swing = max_swing.max(sw);
        if t <= dur + 1e-9 {
            max_motion = max_motion.max(sw);
            end_swing = sw;
        } else {
            resid_rad = resid_rad.max(sw);
        }
        if t > dur && t <= dur + RESIDUAL_WINDOW_S + 1e-9 {
            window.push((t, [tr.load_pos_m[0], tr.load_pos_m[1]]));
        }
        if let Some(v) = trace.as_deref_mut() {
            v.push((t, sw));
        }
    }
    let rest = p.rest_position_m().map_err(plant_err)?;
    let tr = p.truth();
    let (tmin, tmax) = p.tension_extrema_n();
    Ok(PlantReport {
        residual_swing_m: residual_swing_m(window, dur, [rest[0], rest[1]]),
        max_swing_rad: max_swing,
        max_swing_motion_rad: max_motion,
        min_tension_n: tmin,
        max_tension_n: tmax,
        slack_events: tr.slack_events,
        steps_lost: tr.lost_steps,
        end_swing_rad: end_swing,
        residual_swing_rad: resid_rad,
        min_tension_at: tmin_at,
    })
}
