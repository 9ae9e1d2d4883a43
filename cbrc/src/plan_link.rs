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

/// Why a move must not be planned from this estimate (`None`: it can be).
///
/// A plan starts from the HAL's commanded drum angles and the estimator's swing, and the HAL
/// executes it open loop: an estimate that cannot be trusted makes a plan that cancels a
/// swing that is not there, or misses one that is. Refused, with the reason:
/// - any value the plan or the operator's view uses is not finite (drum angles and rates, load
///   and frame positions, swing angles and rates, their variances): a diverged filter. This is
///   checked with `is_finite`, never with a comparison (`NaN > limit` is false);
/// - `OUT_OF_RANGE`: the estimated drum angle left the modelled range (the filter clamps it, or
///   its state is not finite): the estimate is not where the crane is;
/// - `STEP_LOSS_SUSPECTED_X/Y`: a slip-like transient is being resolved; until it is, the
///   estimator does not know the drum angle (and the swing it infers from it) of that axis;
/// - `SWING_UNRESOLVED`: a swing angle's σ is above the estimator's threshold (after its start
///   in a move, or its re-start of a diverged estimate, until the tensions have the swing): a
///   plan would cancel a swing the estimator does not know.
///
/// Not refused: `STEP_LOSS_X/Y` (confirmed, resolved to a whole number of electrical cycles:
/// the estimate has converged again; the HAL executes in its own step frame, and the offset is
/// in `step_loss_steps` for the operator), `OPEN_LOOP` and a missing load cell (a crane may run
/// without load cells; the swing is then predicted, its variance grows, and a move uses it only
/// where it is significant).
// Used by the cbrc-planner process; `cbrc`'s own copy of this module only tests it.
#[allow(dead_code)]
pub fn estimate_refusal(est: &EstimatorState) -> Option<String> {
    use cbrc_estimator::stream::flag;
    let fields: [(&str, &[f64]); 8] = [
        ("alpha_rad", &est.alpha_rad),
        ("dalpha_rad_s", &est.dalpha_rad_s),
        ("load_pos_m", &est.load_pos_m),
        ("load_vel_m_s", &est.load_vel_m_s),
        ("frame_pos_m", &est.frame_pos_m),
        ("swing_rad", &est.swing_rad),
        ("swing_rate_rad_s", &est.swing_rate_rad_s),
        ("cov_diag", &est.cov_diag),
    ];
    for (name, values) in fields {
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Some(format!("the estimate is not valid ({name} is {v}): moves are refused until it is"));
        }
    }
    if est.flags & flag::OUT_OF_RANGE != 0 {
        return Some(
            "the estimator flags OUT_OF_RANGE (its position left the modelled range): moves are refused".into(),
        );
    }
    if est.flags & flag::SWING_UNRESOLVED != 0 {
        return Some(
            "the estimator has not resolved the swing yet (SWING_UNRESOLVED): moves are refused until it has".into(),
        );
    }
    for (i, axis) in ["x", "y"].into_iter().enumerate() {
        if est.flags & (flag::STEP_LOSS_SUSPECTED_X << i) != 0 {
            return Some(format!(
                "the estimator suspects a step loss on axis {axis} (being resolved, or ending unresolved): moves are refused until then"
            ));
        }
    }
    None
}

/// [`significant_swing`] on the values: swings `[ψ, φ]` (rad), their rates (rad/s) and the
/// variances `[ψ, ψ̇, φ, φ̇]` (rad², rad²/s²).
pub fn significant_swing_of(swing_rad: [f64; 2], rate_rad_s: [f64; 2], var: [f64; 4], always: bool) -> SwingState {
    let keep = |angle: f64, rate: f64, var_a: f64, var_r: f64| {
        let nis = angle * angle / var_a.max(1e-12) + rate * rate / var_r.max(1e-12);
        // NaN is kept (`NaN > 11.8` is false, so it is asked for): a non-finite estimate must
        // reach the planner's start-state check and be refused, never be read as "no swing".
        always || nis.is_nan() || nis > 11.8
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

#[cfg(test)]
mod tests {
    use super::*;
    use cbrc_estimator::stream::flag;

    #[test]
    fn an_estimate_that_cannot_be_trusted_is_refused_with_its_reason() {
        let ok = EstimatorState::default();
        assert_eq!(estimate_refusal(&ok), None);
        let with = |f: &dyn Fn(&mut EstimatorState)| {
            let mut e = ok;
            f(&mut e);
            estimate_refusal(&e).expect("refused")
        };
        let r = with(&|e| e.load_pos_m[1] = f64::NAN);
        assert!(r.contains("load_pos_m is NaN"), "{r}");
        let r = with(&|e| e.swing_rate_rad_s[0] = f64::INFINITY);
        assert!(r.contains("swing_rate_rad_s is inf"), "{r}");
        let r = with(&|e| e.flags = flag::OUT_OF_RANGE);
        assert!(r.contains("OUT_OF_RANGE"), "{r}");
        let r = with(&|e| e.flags = flag::STEP_LOSS_SUSPECTED_X << 1);
        assert!(r.contains("step loss on axis y"), "{r}");
        let r = with(&|e| e.flags = flag::SWING_UNRESOLVED);
        assert!(r.contains("SWING_UNRESOLVED"), "{r}");
        // Confirmed or unresolved step loss, open loop and a missing cell do not refuse.
        let mut e = ok;
        e.flags = flag::STEP_LOSS_X | flag::OPEN_LOOP | flag::CELL_MISSING_0 | (flag::STEP_LOSS_UNRESOLVED_X << 1);
        assert_eq!(estimate_refusal(&e), None);
        // Every refusal fits a command reply whole.
        for r in [
            with(&|e| e.flags = flag::STEP_LOSS_SUSPECTED_X),
            with(&|e| e.flags = flag::OUT_OF_RANGE),
            with(&|e| e.flags = flag::SWING_UNRESOLVED),
            with(&|e| e.cov_diag[15] = f64::NEG_INFINITY),
        ] {
            assert!(r.len() <= cbrc_shm_schema::REPLY_TEXT_BYTES, "{} bytes: {r}", r.len());
        }
    }

    #[test]
    fn a_nan_swing_is_kept_for_the_planner_to_refuse_never_read_as_no_swing() {
        let s = significant_swing_of([f64::NAN, 0.0], [0.0, f64::NAN], [1e-6; 4], false);
        assert!(s.phi_x_rad.is_nan() && s.dphi_y_rad_s.is_nan(), "{s:?}");
        // An insignificant finite swing is still dropped.
        let s = significant_swing_of([1e-4, 0.0], [0.0, 0.0], [1e-6; 4], false);
        assert_eq!(s, SwingState::default());
    }
}
