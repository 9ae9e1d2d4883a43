//! The nonlinear check: a trajectory run through the planner's nonlinear reference model
//! ([`crate::dynamics`]): swing during the motion, the free swing after it (residual swing),
//! and every cable's tension.
//!
//! Residual swing follows the plant simulator's definition: the peak horizontal
//! displacement of the load from its rest point over the `tail_s` seconds after the
//! commanded motion ends (m).

use crate::dynamics::{cable_tensions, KinematicState, SwingParams, SwingState};
use crate::error::PlannerError;
use crate::model::CraneModel;
use crate::trajectory::Trajectory;
use cbrc_model::config::Axis;
use serde::{Deserialize, Serialize};

/// What the nonlinear model says about a trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Largest |φ_x| during the motion (rad).
    pub max_swing_x_rad: f64,
    /// Largest |φ_y| during the motion (rad).
    pub max_swing_y_rad: f64,
    /// Peak horizontal displacement of the load over the tail after the motion (m).
    pub residual_swing_m: f64,
    /// Free-swing amplitude at the end of the motion, from the modes' energy (m).
    pub end_amplitude_m: f64,
    /// Lowest cable tension during the motion and the tail (N).
    pub min_tension_n: f64,
    /// Highest cable tension (N).
    pub max_tension_n: f64,
    /// When the lowest tension occurs (s).
    pub min_tension_at_s: f64,
    /// Lowest cable tension less that cable's step ripple ([`CraneModel::step_ripple_n`]):
    /// how low a motor step's ringing can take a cable (N).
    pub min_rippled_tension_n: f64,
}

impl Evaluation {
    /// Largest swing angle of either mode (rad).
    pub fn max_swing_rad(&self) -> f64 {
        self.max_swing_x_rad.max(self.max_swing_y_rad)
    }
}

/// The simulation along a trajectory: the swing state at every knot and the evaluation.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SimResult {
    pub knots: Vec<SwingState>,
    pub eval: Evaluation,
}

/// RK4 step of the free swing after the motion (s).
const TAIL_STEP_S: f64 = 1e-2;

/// Kinematic state (positions, accelerations) commanded by a trajectory at `t_s`.
pub fn kinematics_at(model: &CraneModel, traj: &Trajectory, t_s: f64) -> Result<KinematicState, PlannerError> {
    let s = traj.sample(t_s);
    let kx = model.axis(Axis::X).kin(s.x.alpha_rad)?;
    let ky = model.axis(Axis::Y).kin(s.y.alpha_rad)?;
    Ok(KinematicState {
        x_m: kx.x_m,
        xdd_m_s2: kx.accel(s.x.dalpha_rad_s, s.x.ddalpha_rad_s2),
        y_m: ky.x_m,
        ydd_m_s2: ky.accel(s.y.dalpha_rad_s, s.y.ddalpha_rad_s2),
    })
}

/// Runs `traj` through the nonlinear model from swing state `start`, `substeps` RK4 steps
/// per trajectory step, then `tail_s` seconds of free swing at rest; the tensions are
/// tracked only `with_tension`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn simulate(
    model: &CraneModel,
    params: &SwingParams,
    load_mass_kg: f64,
    traj: &Trajectory,
    start: SwingState,
    substeps: usize,
    tail_s: f64,
    with_tension: bool,
) -> Result<SimResult, PlannerError> {
    let substeps = substeps.max(1);
    let n = traj.knots.len().saturating_sub(1);
    let dt = traj.dt_s / substeps as f64;
    let mut s = start;
    let mut knots = Vec::with_capacity(n + 1);
    knots.push(s);
    let mut ev = Evaluation {
        max_swing_x_rad: s.phi_x_rad.abs(),
        max_swing_y_rad: s.phi_y_rad.abs(),
        residual_swing_m: 0.0,
        end_amplitude_m: 0.0,
        min_tension_n: f64::INFINITY,
        max_tension_n: f64::NEG_INFINITY,
        min_tension_at_s: 0.0,
        min_rippled_tension_n: f64::INFINITY,
    };
    let track_tension = |ev: &mut Evaluation, k: &KinematicState, s: &SwingState, t: f64| -> Result<(), PlannerError> {
        if !with_tension {
            return Ok(());
        }
        let tn = cable_tensions(model, params, load_mass_kg, k, s, model.frame_half_width_m)?;
        let (lo, hi) = (tn.min_n(), tn.max_n());
        let ripple = model.step_ripple_n(k.x_m, k.y_m);
        let rippled = tn.cables_n.iter().zip(ripple).map(|(t, r)| t - r).fold(f64::INFINITY, f64::min);
        ev.min_rippled_tension_n = ev.min_rippled_tension_n.min(rippled);
        if lo < ev.min_tension_n {
            ev.min_tension_n = lo;
            ev.min_tension_at_s = t;
        }
        ev.max_tension_n = ev.max_tension_n.max(hi);
        Ok(())
    };
    let mut k0 = kinematics_at(model, traj, 0.0)?;
    for k in 0..n {
        let t0 = k as f64 * traj.dt_s;
        for i in 0..substeps {
            let ta = t0 + i as f64 * dt;
            // Evaluate just inside the step so a knot's jerk change is seen by the right step.
            let km = kinematics_at(model, traj, ta + 0.5 * dt)?;
            let tb = if i + 1 == substeps { t0 + traj.dt_s } else { ta + dt };
            let kb = kinematics_at(model, traj, tb - 1e-12 * traj.dt_s)?;
            track_tension(&mut ev, &k0, &s, ta)?;
            s = params.rk4_step(
                &s,
                dt,
                [[k0.xdd_m_s2, k0.ydd_m_s2], [km.xdd_m_s2, km.ydd_m_s2], [kb.xdd_m_s2, kb.ydd_m_s2]],
            );
            ev.max_swing_x_rad = ev.max_swing_x_rad.max(s.phi_x_rad.abs());
            ev.max_swing_y_rad = ev.max_swing_y_rad.max(s.phi_y_rad.abs());
            k0 = if i + 1 == substeps { kinematics_at(model, traj, tb)? } else { kb };
        }
        knots.push(s);
    }
    let end = kinematics_at(model, traj, traj.duration_s())?;
    track_tension(&mut ev, &end, &s, traj.duration_s())?;
    ev.end_amplitude_m = params.free_amplitude_m(&s);
    // Free swing after the motion, axes at rest: undriven, smooth, so RK4 takes TAIL_STEP_S
    // steps (the peak of a 0.7 Hz swing sampled every 10 ms is within 2.5e-4 of the true one).
    let rest = KinematicState { xdd_m_s2: 0.0, ydd_m_s2: 0.0, ..end };
    let steps = (tail_s.max(0.0) / TAIL_STEP_S).ceil() as usize;
    let mut peak = params.displacement_m(&s)[0].hypot(params.displacement_m(&s)[1]);
    for i in 0..steps {
        s = params.rk4_step(&s, TAIL_STEP_S, [[0.0; 2]; 3]);
        let d = params.displacement_m(&s);
        peak = peak.max(d[0].hypot(d[1]));
        track_tension(&mut ev, &rest, &s, traj.duration_s() + (i + 1) as f64 * TAIL_STEP_S)?;
    }
    ev.residual_swing_m = if steps > 0 { peak } else { ev.end_amplitude_m };
    Ok(SimResult { knots, eval: ev })
}

/// Evaluates a trajectory on the nonlinear reference model with the nominal swing modes
/// and load, over the motion and a 5 s tail.
pub fn evaluate(model: &CraneModel, traj: &Trajectory, start: SwingState) -> Result<Evaluation, PlannerError> {
    evaluate_with(model, &SwingParams::nominal(model), model.load_mass_kg, traj, start)
}

/// Evaluates with given swing modes and load mass (e.g. a pendulum-length error).
pub fn evaluate_with(
    model: &CraneModel,
    params: &SwingParams,
    load_mass_kg: f64,
    traj: &Trajectory,
    start: SwingState,
) -> Result<Evaluation, PlannerError> {
    let substeps = ((traj.dt_s / 2.5e-3).ceil() as usize).clamp(1, 64);
    Ok(simulate(model, params, load_mass_kg, traj, start, substeps, 5.0, true)?.eval)
}
