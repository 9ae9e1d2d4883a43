//! Baselines: the time-optimal jerk-limited move (rsruckig, both axes synchronized, drum
//! angle limits, no swing or tension constraints) and that move input-shaped by ZV or
//! ZVD shapers tuned to each axis' swing mode. They serve as the comparison of the
//! benchmark, as the lower bound of the minimum-time search, and as fallbacks.
//!
//! The baselines' durations are the time-optimal one plus the shaper's delay (`T/2` ZV, `T`
//! ZVD, the longest of the axes' swing periods), which a shaped copy of the time-optimal
//! drum-angle move has within the same drum limits (a convex combination of it). The shaped
//! *trajectories* (`cbrc plan --mode zv|zvd`) shape the crane-frame position the swing sees
//! instead, `x_s(t) = Σ A_i x(α(t − t_i))` ([`TimeOptimalMove::shaped`]): shaping the drum angle
//! would leave most of the swing on a variable-radius drum. That bends the drum limits (about
//! 5 % over the drum speed on a move across the span, where the gear changes between the
//! copies), so [`shaped_within_limits`] slows the time-optimal move until the shaped one keeps
//! them; it then lasts a little longer than the baseline's duration.

use crate::error::PlannerError;
use crate::model::CraneModel;
use crate::trajectory::{AxisSample, Trajectory};
use cbrc_model::config::{Axis, PerAxis};
use cbrc_model::hmcm::ArcModel;
use rsruckig::prelude::*;
use serde::{Deserialize, Serialize};

/// Sampling step of baseline trajectories (s).
pub const BASELINE_DT_S: f64 = 1e-3;

/// An input shaper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Shaper {
    /// Zero vibration: two impulses, half a period apart.
    Zv,
    /// Zero vibration and derivative: three impulses over one period.
    Zvd,
}

impl Shaper {
    /// Impulses `(time s, amplitude)` for an undamped mode of period `period_s`.
    pub fn impulses(self, period_s: f64) -> Vec<(f64, f64)> {
        match self {
            Shaper::Zv => vec![(0.0, 0.5), (0.5 * period_s, 0.5)],
            Shaper::Zvd => vec![(0.0, 0.25), (0.5 * period_s, 0.5), (period_s, 0.25)],
        }
    }

    /// Time the shaper adds to a move (s): `T/2` (ZV) or `T` (ZVD).
    pub fn added_time_s(self, period_s: f64) -> f64 {
        match self {
            Shaper::Zv => 0.5 * period_s,
            Shaper::Zvd => period_s,
        }
    }
}

/// The time-optimal move of both axes.
#[derive(Debug, Clone)]
pub struct TimeOptimalMove {
    traj: rsruckig::prelude::Trajectory<2>,
    start: PerAxis<AxisSample>,
    /// Duration of the synchronized move (s).
    pub duration_s: f64,
    /// Duration of each axis alone, unsynchronized (s): the lower bound per axis.
    pub independent_s: PerAxis<f64>,
}

fn idx(axis: Axis) -> usize {
    match axis {
        Axis::X => 0,
        Axis::Y => 1,
    }
}

impl TimeOptimalMove {
    /// State of the move at `t_s` (clamped to `[0, duration]`).
    pub fn sample(&self, t_s: f64) -> PerAxis<AxisSample> {
        if self.duration_s <= 0.0 {
            return self.start;
        }
        let t = t_s.clamp(0.0, self.duration_s);
        let mut p = DataArrayOrVec::<f64, 2>::new(None, 0.0);
        let mut v = DataArrayOrVec::<f64, 2>::new(None, 0.0);
        let mut a = DataArrayOrVec::<f64, 2>::new(None, 0.0);
        let mut section = None;
        self.traj.at_time(t, &mut Some(&mut p), &mut Some(&mut v), &mut Some(&mut a), &mut None, &mut section);
        let s = |i: usize| AxisSample { alpha_rad: p[i], dalpha_rad_s: v[i], ddalpha_rad_s2: a[i] };
        PerAxis { x: s(0), y: s(1) }
    }

    /// The move sampled every [`BASELINE_DT_S`].
    pub fn trajectory(&self) -> Trajectory {
        sampled(self.duration_s, |t| self.sample(t))
    }

    /// The move shaped by `shaper` on each axis' own swing period. The shaper convolves the
    /// crane-frame position that the swing sees, `x_s(t) = Σ A_i x(α(t − t_i))`, and the drum
    /// follows it exactly, `α_s = f(x_s)` (with `α̇_s`, `α̈_s` from the chain rule). Shaping the
    /// drum angle instead would leave most of the swing: `ẍ = x' α̈ + x'' α̇²` is far from
    /// linear in α on a variable-radius drum. The price: the drum limits hold only up to the
    /// variation of `dx/dα` between the shaped copies (see [`Self::shaped_limit_excess`]).
    pub fn shaped(&self, model: &CraneModel, shaper: Shaper) -> Result<Trajectory, PlannerError> {
        let imp = PerAxis {
            x: shaper.impulses(model.axis(Axis::X).swing.period_s()),
            y: shaper.impulses(model.axis(Axis::Y).swing.period_s()),
        };
        let total = self.shaped_duration_s(model, shaper);
        let conv = |axis: Axis, t: f64| -> Result<AxisSample, PlannerError> {
            let am = model.axis(axis);
            let (mut x, mut xd, mut xdd) = (0.0, 0.0, 0.0);
            for &(ti, ai) in imp.get(axis) {
                let s = *self.sample(t - ti).get(axis);
                let k = am.kin(s.alpha_rad)?;
                x += ai * k.x_m;
                xd += ai * k.d1 * s.dalpha_rad_s;
                xdd += ai * k.accel(s.dalpha_rad_s, s.ddalpha_rad_s2);
            }
            let inv = am
                .geom
                .inverse_kinematics(x.clamp(-am.geom.c_d_m, am.geom.c_d_m), ArcModel::Exact)
                .map_err(|e| PlannerError::Kinematics { axis: axis.name(), detail: e.to_string() })?;
            Ok(AxisSample {
                alpha_rad: inv.v,
                dalpha_rad_s: inv.d1 * xd,
                ddalpha_rad_s2: inv.d1 * xdd + inv.d2 * xd * xd,
            })
        };
        let n = ((total / BASELINE_DT_S).ceil() as usize).max(1);
        let dt = if total > 0.0 { total / n as f64 } else { BASELINE_DT_S };
        let mut knots = Vec::with_capacity(n + 1);
        for k in 0..=n {
            let t = k as f64 * dt;
            knots.push(PerAxis { x: conv(Axis::X, t)?, y: conv(Axis::Y, t)? });
        }
        Ok(Trajectory { dt_s: dt, knots })
    }

    /// How far a shaped trajectory exceeds the drum limits: the largest ratio of
    /// `|α̇|/α̇_max`, `|α̈|/α̈_max` over both axes (1 = at the limit).
    pub fn shaped_limit_excess(model: &CraneModel, traj: &Trajectory) -> f64 {
        [Axis::X, Axis::Y].into_iter().flat_map(|axis| limit_ratios(model, traj, axis)).fold(0.0, f64::max)
    }

    /// Duration of the shaped move (s): each axis that moves is extended by its shaper.
    pub fn shaped_duration_s(&self, model: &CraneModel, shaper: Shaper) -> f64 {
        let mut d: f64 = 0.0;
        for axis in [Axis::X, Axis::Y] {
            if *self.independent_s.get(axis) > 0.0 {
                d = d.max(self.duration_s + shaper.added_time_s(model.axis(axis).swing.period_s()));
            }
        }
        d.max(self.duration_s)
    }
}

fn sampled(total_s: f64, f: impl Fn(f64) -> PerAxis<AxisSample>) -> Trajectory {
    let n = ((total_s / BASELINE_DT_S).ceil() as usize).max(1);
    let dt = if total_s > 0.0 { total_s / n as f64 } else { BASELINE_DT_S };
    let knots = (0..=n).map(|k| f(k as f64 * dt)).collect();
    Trajectory { dt_s: dt, knots }
}

/// The time-optimal jerk-limited move from `start` to rest at `goal_alpha_rad` (rsruckig,
/// both axes synchronized to finish together, drum limits of `model`).
pub fn time_optimal(
    model: &CraneModel,
    start: &PerAxis<AxisSample>,
    goal_alpha_rad: &PerAxis<f64>,
) -> Result<TimeOptimalMove, PlannerError> {
    time_optimal_scaled(model, start, goal_alpha_rad, PerAxis { x: [1.0; 2], y: [1.0; 2] })
}

/// The move shaped by `shaper` ([`TimeOptimalMove::shaped`]) from a time-optimal move slowed
/// until the shaped one keeps every drum speed and acceleration limit: each limit the shaped
/// move exceeds is lowered for the time-optimal move by the excess (with 1e-4 to spare) and the
/// move planned again, at most [`SHAPED_LIMIT_ITERATIONS`] times (two or three on the
/// prototype's moves).
pub fn shaped_within_limits(
    model: &CraneModel,
    start: &PerAxis<AxisSample>,
    goal_alpha_rad: &PerAxis<f64>,
    shaper: Shaper,
) -> Result<Trajectory, PlannerError> {
    let mut scale = PerAxis { x: [1.0; 2], y: [1.0; 2] };
    let mut worst = 0.0;
    for _ in 0..SHAPED_LIMIT_ITERATIONS {
        let traj = time_optimal_scaled(model, start, goal_alpha_rad, scale)?.shaped(model, shaper)?;
        worst = TimeOptimalMove::shaped_limit_excess(model, &traj);
        if worst <= 1.0 + 1e-9 {
            return Ok(traj);
        }
        // Each limit exceeded is lowered by its excess.
        for axis in [Axis::X, Axis::Y] {
            for (sc, r) in scale.get_mut(axis).iter_mut().zip(limit_ratios(model, &traj, axis)) {
                if r > 1.0 + 1e-9 {
                    *sc /= r * (1.0 + 1e-4);
                }
            }
        }
    }
    Err(PlannerError::Ruckig(format!(
        "the {shaper:?}-shaped move still exceeds a drum limit by {:.2} % after {SHAPED_LIMIT_ITERATIONS} \
         slower time-optimal moves",
        (worst - 1.0) * 100.0
    )))
}

/// The peak drum speed and acceleration of `axis` in `traj` over their limits
/// (`[speed, acceleration]`, 1 = at the limit).
fn limit_ratios(model: &CraneModel, traj: &Trajectory, axis: Axis) -> [f64; 2] {
    let (v, a, _) = traj.peaks(axis);
    let l = model.axis(axis).limits;
    [v / l.dalpha_max_rad_s, a / l.ddalpha_max_rad_s2]
}

/// Most time-optimal moves [`shaped_within_limits`] plans.
pub const SHAPED_LIMIT_ITERATIONS: usize = 8;

/// [`time_optimal`] with each axis' drum speed and acceleration limits multiplied by
/// `scale` (`[speed, acceleration]`, in (0, 1]).
fn time_optimal_scaled(
    model: &CraneModel,
    start: &PerAxis<AxisSample>,
    goal_alpha_rad: &PerAxis<f64>,
    scale: PerAxis<[f64; 2]>,
) -> Result<TimeOptimalMove, PlannerError> {
    for axis in [Axis::X, Axis::Y] {
        let s = start.get(axis);
        let g = goal_alpha_rad.get(axis);
        let finite = [s.alpha_rad, s.dalpha_rad_s, s.ddalpha_rad_s2, *g].iter().all(|v| v.is_finite());
        if !finite {
            return Err(PlannerError::Ruckig(format!("non-finite start or goal on axis {}", axis.name())));
        }
    }
    let at_rest_at_goal = [Axis::X, Axis::Y].iter().all(|&a| {
        let s = start.get(a);
        s.dalpha_rad_s == 0.0 && s.ddalpha_rad_s2 == 0.0 && (s.alpha_rad - goal_alpha_rad.get(a)).abs() < 1e-12
    });
    let mut input = InputParameter::<2>::new(None);
    let mut minp = DataArrayOrVec::<f64, 2>::new(None, 0.0);
    let mut maxp = DataArrayOrVec::<f64, 2>::new(None, 0.0);
    for axis in [Axis::X, Axis::Y] {
        let i = idx(axis);
        let s = start.get(axis);
        let l = model.axis(axis).limits;
        input.current_position[i] = s.alpha_rad;
        input.current_velocity[i] = s.dalpha_rad_s;
        input.current_acceleration[i] = s.ddalpha_rad_s2;
        input.target_position[i] = *goal_alpha_rad.get(axis);
        input.max_velocity[i] = l.dalpha_max_rad_s * scale.get(axis)[0];
        input.max_acceleration[i] = l.ddalpha_max_rad_s2 * scale.get(axis)[1];
        input.max_jerk[i] = l.jerk_max_rad_s3;
        minp[i] = l.alpha_min_rad.min(s.alpha_rad);
        maxp[i] = l.alpha_max_rad.max(s.alpha_rad);
    }
    input.min_position = Some(minp);
    input.max_position = Some(maxp);
    let mut traj = rsruckig::prelude::Trajectory::<2>::new(None);
    if at_rest_at_goal {
        return Ok(TimeOptimalMove { traj, start: *start, duration_s: 0.0, independent_s: PerAxis { x: 0.0, y: 0.0 } });
    }
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let mut otg = Ruckig::<2, ThrowErrorHandler>::new(None, 0.001);
        otg.calculate(&input, &mut traj).map(|r| (r, traj))
    }));
    let (res, traj) = match result {
        Ok(Ok(v)) => v,
        Ok(Err(e)) => return Err(PlannerError::Ruckig(e.to_string())),
        Err(_) => return Err(PlannerError::Ruckig("the time-optimal calculation failed internally".into())),
    };
    match res {
        RuckigResult::Working | RuckigResult::Finished => {}
        RuckigResult::ErrorTrajectoryDuration => {
            return Err(PlannerError::Ruckig(
                "the time-optimal move would last longer than rsruckig computes (about 7600 s) with these limits: \
                 raise the axes' dalpha_max_rad_s, ddalpha_max_rad_s2 and jerk_max_rad_s3, or make the move shorter"
                    .into(),
            ))
        }
        other => return Err(PlannerError::Ruckig(format!("calculation returned {other:?}"))),
    }
    let duration_s = traj.get_duration();
    let ind = traj.get_independent_min_durations();
    let independent_s = PerAxis { x: ind[0], y: ind[1] };
    if !duration_s.is_finite() || duration_s < 0.0 {
        return Err(PlannerError::Ruckig(format!("duration {} s", cbrc_model::num::Num(duration_s))));
    }
    Ok(TimeOptimalMove { traj, start: *start, duration_s, independent_s })
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbrc_model::config::CraneConfig;

    /// NOTES.md's checked figure: 0.7 m at v, a, j = 1, 2, 20 takes 1.30 s.
    #[test]
    fn notes_figure_for_a_linear_axis() {
        let mut cfg = CraneConfig::prototype();
        for a in [&mut cfg.axes.x, &mut cfg.axes.y] {
            a.dalpha_max_rad_s = 1.0;
            a.ddalpha_max_rad_s2 = 2.0;
            a.jerk_max_rad_s3 = 20.0;
        }
        let m = CraneModel::from_config(&cfg).unwrap();
        let lo = m.axis(Axis::X).limits.alpha_min_rad;
        let start = PerAxis { x: AxisSample::rest(lo), y: AxisSample::rest(10.0) };
        let mv = time_optimal(&m, &start, &PerAxis { x: lo + 0.7, y: 10.0 }).unwrap();
        assert!((mv.duration_s - 1.30).abs() < 0.005, "{}", mv.duration_s);
    }

    /// Shaped moves keep the limits, end at the goal and last T/2 (ZV) or T (ZVD) longer.
    #[test]
    fn limits_too_slow_for_rsruckig_say_what_to_change() {
        let mut cfg = CraneConfig::prototype();
        for a in [&mut cfg.axes.x, &mut cfg.axes.y] {
            a.dalpha_max_rad_s = 1e-3;
            a.ddalpha_max_rad_s2 = 1e-3;
            a.jerk_max_rad_s3 = 1e-3;
        }
        let m = CraneModel::from_config(&cfg).unwrap();
        let (ax, ay) = (m.axis(Axis::X).limits, m.axis(Axis::Y).limits);
        let start = PerAxis { x: AxisSample::rest(ax.alpha_min_rad), y: AxisSample::rest(ay.alpha_min_rad) };
        let e = time_optimal(&m, &start, &PerAxis { x: ax.alpha_max_rad, y: ay.alpha_max_rad }).unwrap_err();
        assert!(e.to_string().contains("would last longer than rsruckig computes"), "{e}");
    }

    #[test]
    fn shaped_moves() {
        let m = CraneModel::from_config(&CraneConfig::prototype()).unwrap();
        let (ax, ay) = (m.axis(Axis::X), m.axis(Axis::Y));
        let start = PerAxis {
            x: AxisSample::rest(ax.limits.alpha_min_rad + 1.0),
            y: AxisSample::rest(ay.limits.alpha_max_rad - 2.0),
        };
        let goal = PerAxis { x: ax.limits.alpha_max_rad - 3.0, y: ay.limits.alpha_min_rad + 5.0 };
        let mv = time_optimal(&m, &start, &goal).unwrap();
        let end = mv.sample(mv.duration_s);
        assert!((end.x.alpha_rad - goal.x).abs() < 1e-9 && (end.y.alpha_rad - goal.y).abs() < 1e-9);
        let period = ax.swing.period_s().max(ay.swing.period_s());
        for (sh, add) in [(Shaper::Zv, 0.5), (Shaper::Zvd, 1.0)] {
            let tr = mv.shaped(&m, sh).unwrap();
            assert!((tr.duration_s() - (mv.duration_s + add * period)).abs() < 1e-9);
            let last = tr.knots.last().unwrap();
            assert!((last.x.alpha_rad - goal.x).abs() < 1e-9);
            // Shaping the position bends the drum limits a little, never much.
            let excess = TimeOptimalMove::shaped_limit_excess(&m, &tr);
            assert!(excess < 1.25, "{excess}");
            // The swing on the nonlinear model is small at the nominal frequency.
            let ev = crate::evaluate::evaluate(&m, &tr, Default::default()).unwrap();
            let raw = crate::evaluate::evaluate(&m, &mv.trajectory(), Default::default()).unwrap();
            assert!(
                ev.residual_swing_m < 0.05 * raw.residual_swing_m,
                "{} vs {}",
                ev.residual_swing_m,
                raw.residual_swing_m
            );
        }
        // At rest at the goal: zero duration.
        let none = time_optimal(&m, &start, &PerAxis { x: start.x.alpha_rad, y: start.y.alpha_rad }).unwrap();
        assert_eq!(none.duration_s, 0.0);
        assert_eq!(none.shaped_duration_s(&m, Shaper::Zvd), 0.0);
    }
    /// The shaped moves a plan runs keep the drum speed and acceleration limits (the shaped
    /// position alone exceeds the speed by about 5 % across the span), end at the goal, and last
    /// a little longer than the baseline's duration; their residual swing stays small.
    #[test]
    fn shaped_moves_within_limits() {
        let m = CraneModel::from_config(&CraneConfig::prototype()).unwrap();
        let at = |axis: Axis, x: f64| m.axis(axis).geom.inverse_kinematics(x, ArcModel::Exact).unwrap().v;
        let start = PerAxis { x: AxisSample::rest(at(Axis::X, -0.3)), y: AxisSample::rest(at(Axis::Y, -0.3)) };
        let goal = PerAxis { x: at(Axis::X, 0.3), y: at(Axis::Y, 0.3) };
        let mv = time_optimal(&m, &start, &goal).unwrap();
        for sh in [Shaper::Zv, Shaper::Zvd] {
            let bent = TimeOptimalMove::shaped_limit_excess(&m, &mv.shaped(&m, sh).unwrap());
            let tr = shaped_within_limits(&m, &start, &goal, sh).unwrap();
            let excess = TimeOptimalMove::shaped_limit_excess(&m, &tr);
            let (base, dur) = (mv.shaped_duration_s(&m, sh), tr.duration_s());
            eprintln!("{sh:?}: position-shaped excess {bent:.4}, within limits {excess:.6}, {dur:.4} s vs {base:.4} s");
            assert!(bent > 1.03, "the case bends the limits: {bent}");
            assert!(excess <= 1.0 + 1e-6, "{excess}");
            assert!(dur > base && dur < 1.06 * base, "{dur} vs {base}");
            let last = tr.knots.last().unwrap();
            assert!((last.x.alpha_rad - goal.x).abs() < 1e-9 && (last.y.alpha_rad - goal.y).abs() < 1e-9);
            assert!(last.x.dalpha_rad_s.abs() < 1e-9 && last.y.dalpha_rad_s.abs() < 1e-9);
            let ev = crate::evaluate::evaluate(&m, &tr, Default::default()).unwrap();
            assert!(ev.residual_swing_m < 1e-3, "{}", ev.residual_swing_m);
        }
    }
}
