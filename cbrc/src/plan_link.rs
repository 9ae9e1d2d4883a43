//! What passes from the estimator to the planner and from the planner to the HAL, as the
//! planner process computes it: the swing a move plans from, and a plan as a
//! `planner/trajectory` message. One copy of each, used by the `cbrc-planner` process
//! (through `#[path]`) and by the lockstep simulation of `cbrc tune` (`closed_loop`), so
//! both do exactly the same.

use cbrc_model::config::PerAxis;
use cbrc_planner::dynamics::SwingState;
use cbrc_planner::trajectory::AxisSample;
use cbrc_shm_schema::{EstimatorState, Knot, Trajectory, MAX_KNOTS};

/// The estimated swing to plan from. A move uses a swing mode's estimate only when it is
/// significant (its normalized squared amplitude above 11.8, the 99.7 % point of a
/// chi-square with 2 degrees of freedom): planning to cancel estimation noise would
/// excite a swing that is not there. A damping request always uses the estimate.
pub fn significant_swing(est: &EstimatorState, always: bool) -> SwingState {
    // Covariance diagonal order of the estimator: ψ at 3, ψ̇ at 4, φ at 8, φ̇ at 9.
    let c = &est.cov_diag;
    significant_swing_of(est.swing_rad, est.swing_rate_rad_s, [c[3], c[4], c[8], c[9]], always)
}

/// [`significant_swing`] on the values: swings `[ψ, φ]` (rad), their rates (rad/s) and the
/// variances `[ψ, ψ̇, φ, φ̇]` (rad², rad²/s²).
pub fn significant_swing_of(swing_rad: [f64; 2], rate_rad_s: [f64; 2], var: [f64; 4], always: bool) -> SwingState {
    let keep = |angle: f64, rate: f64, var_a: f64, var_r: f64| {
        let nis = angle * angle / var_a.max(1e-12) + rate * rate / var_r.max(1e-12);
        always || nis > 11.8
    };
    let (px, dpx) = (swing_rad[0], rate_rad_s[0]);
    let (py, dpy) = (swing_rad[1], rate_rad_s[1]);
    let (px, dpx) = if keep(px, dpx, var[0], var[1]) { (px, dpx) } else { (0.0, 0.0) };
    let (py, dpy) = if keep(py, dpy, var[2], var[3]) { (py, dpy) } else { (0.0, 0.0) };
    SwingState { phi_x_rad: px, dphi_x_rad_s: dpx, phi_y_rad: py, dphi_y_rad_s: dpy }
}

/// The `planner/trajectory` message of a plan (knots resampled to at most `MAX_KNOTS`).
pub fn to_message(plan: &cbrc_planner::Plan, plan_id: u64, start_t_ns: u64, now: u64, seq: u64) -> Box<Trajectory> {
    let mut msg: Box<Trajectory> = Box::default();
    let traj = &plan.trajectory;
    let n = traj.knots.len();
    let knot = |t_s: f64, s: PerAxis<AxisSample>| Knot {
        t_s,
        alpha_rad: [s.x.alpha_rad, s.y.alpha_rad],
        dalpha_rad_s: [s.x.dalpha_rad_s, s.y.dalpha_rad_s],
        ddalpha_rad_s2: [s.x.ddalpha_rad_s2, s.y.ddalpha_rad_s2],
    };
    if n <= MAX_KNOTS {
        for (k, s) in traj.knots.iter().enumerate() {
            msg.knots[k] = knot(k as f64 * traj.dt_s, *s);
        }
        msg.n_knots = n as u64;
    } else {
        // Too many knots (a baseline on a 1 ms grid): resample uniformly; the HAL's quintic
        // Hermite follows the piecewise-cubic motion between them closely.
        let dur = traj.duration_s();
        for k in 0..MAX_KNOTS {
            let t = dur * k as f64 / (MAX_KNOTS - 1) as f64;
            msg.knots[k] = knot(t, traj.sample(t));
        }
        msg.n_knots = MAX_KNOTS as u64;
    }
    msg.t_ns = now;
    msg.seq = seq;
    msg.plan_id = plan_id;
    msg.start_t_ns = start_t_ns;
    msg
}
