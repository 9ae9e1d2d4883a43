//! Drum-angle trajectories: knots on a uniform time grid, piecewise-constant jerk in between.
//!
//! The QP's solution is exactly of this form (jerk is its input, held over each grid
//! step). Baselines are sampled onto a fine grid (1 ms) and carried in the same type.

use crate::error::PlannerError;
use crate::model::CraneModel;
use cbrc_model::config::{Axis, PerAxis};
use serde::{Deserialize, Serialize};

/// State of one drum at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AxisSample {
    /// Drum angle (rad).
    pub alpha_rad: f64,
    /// Drum speed (rad/s).
    pub dalpha_rad_s: f64,
    /// Drum acceleration (rad/s²).
    pub ddalpha_rad_s2: f64,
}

impl AxisSample {
    /// At rest at `alpha_rad`.
    pub fn rest(alpha_rad: f64) -> Self {
        Self { alpha_rad, dalpha_rad_s: 0.0, ddalpha_rad_s2: 0.0 }
    }

    /// The state after `tau_s` of constant jerk `jerk_rad_s3`.
    pub fn advance(&self, tau_s: f64, jerk_rad_s3: f64) -> Self {
        let t = tau_s;
        Self {
            alpha_rad: self.alpha_rad
                + t * (self.dalpha_rad_s + t * (0.5 * self.ddalpha_rad_s2 + t * jerk_rad_s3 / 6.0)),
            dalpha_rad_s: self.dalpha_rad_s + t * (self.ddalpha_rad_s2 + 0.5 * t * jerk_rad_s3),
            ddalpha_rad_s2: self.ddalpha_rad_s2 + t * jerk_rad_s3,
        }
    }
}

/// A two-axis drum-angle trajectory on a uniform grid, starting at `t = 0`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Grid step (s).
    pub dt_s: f64,
    /// Knots at `t = k·dt_s`, `k = 0..=N`.
    pub knots: Vec<PerAxis<AxisSample>>,
}

/// One row of a sampled trajectory (the `cbrc plan --trajectory-out` CSV).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryRow {
    /// Time (s).
    pub t_s: f64,
    /// Drum states.
    pub alpha: PerAxis<AxisSample>,
    /// Kinematic crane-frame position `(x, y)` that the drum angles command (m).
    pub position_m: [f64; 2],
    /// Kinematic crane-frame acceleration `(ẍ, ÿ)` (m/s²).
    pub accel_m_s2: [f64; 2],
}

impl Trajectory {
    /// Duration (s).
    pub fn duration_s(&self) -> f64 {
        self.dt_s * self.knots.len().saturating_sub(1) as f64
    }

    /// Jerk of axis `axis` over step `k` (rad/s³).
    pub fn jerk(&self, axis: Axis, k: usize) -> f64 {
        match (self.knots.get(k), self.knots.get(k + 1)) {
            (Some(a), Some(b)) => (b.get(axis).ddalpha_rad_s2 - a.get(axis).ddalpha_rad_s2) / self.dt_s,
            _ => 0.0,
        }
    }

    /// The state at time `t_s`; before 0 the first knot, after the end the last knot
    /// (a plan ends at rest).
    pub fn sample(&self, t_s: f64) -> PerAxis<AxisSample> {
        let n = self.knots.len();
        if n == 0 {
            return PerAxis::default();
        }
        if t_s.is_nan() || t_s <= 0.0 {
            return self.knots[0];
        }
        let u = t_s / self.dt_s;
        if u >= (n - 1) as f64 {
            return self.knots[n - 1];
        }
        let k = (u.floor() as usize).min(n - 2);
        let tau = t_s - k as f64 * self.dt_s;
        let a = &self.knots[k];
        PerAxis { x: a.x.advance(tau, self.jerk(Axis::X, k)), y: a.y.advance(tau, self.jerk(Axis::Y, k)) }
    }

    /// Samples every `dt_s` (and the end) with the commanded crane-frame kinematics.
    pub fn rows(&self, model: &CraneModel, dt_s: f64) -> Result<Vec<TrajectoryRow>, PlannerError> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(PlannerError::Parameter { name: "dt_s", value: dt_s, allowed: "a finite number > 0 s".into() });
        }
        let total = self.duration_s();
        let count = (total / dt_s).ceil() as usize;
        if count > 10_000_000 {
            return Err(PlannerError::Parameter {
                name: "dt_s",
                value: dt_s,
                allowed: format!("at most 1e7 samples over {} s", cbrc_model::num::Num(total)),
            });
        }
        let mut rows = Vec::with_capacity(count + 1);
        for i in 0..=count {
            let t = (i as f64 * dt_s).min(total);
            let s = self.sample(t);
            let kx = model.axis(Axis::X).kin(s.x.alpha_rad)?;
            let ky = model.axis(Axis::Y).kin(s.y.alpha_rad)?;
            rows.push(TrajectoryRow {
                t_s: t,
                alpha: s,
                position_m: [kx.x_m, ky.x_m],
                accel_m_s2: [
                    kx.accel(s.x.dalpha_rad_s, s.x.ddalpha_rad_s2),
                    ky.accel(s.y.dalpha_rad_s, s.y.ddalpha_rad_s2),
                ],
            });
            if t >= total {
                break;
            }
        }
        Ok(rows)
    }

    /// Largest magnitudes over the knots and steps: `(|α̇|, |α̈|, |jerk|)` of one axis.
    pub fn peaks(&self, axis: Axis) -> (f64, f64, f64) {
        let mut p = (0.0f64, 0.0f64, 0.0f64);
        for (k, s) in self.knots.iter().enumerate() {
            let s = s.get(axis);
            p.0 = p.0.max(s.dalpha_rad_s.abs());
            p.1 = p.1.max(s.ddalpha_rad_s2.abs());
            if k + 1 < self.knots.len() {
                p.2 = p.2.max(self.jerk(axis, k).abs());
            }
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_jerk_interpolation_is_consistent() {
        let j = 3.0;
        let s0 = AxisSample { alpha_rad: 1.0, dalpha_rad_s: 0.5, ddalpha_rad_s2: -0.2 };
        let dt = 0.1;
        let mut knots = vec![PerAxis { x: s0, y: s0 }];
        for _ in 0..10 {
            let last = knots.last().unwrap().x;
            let n = last.advance(dt, j);
            knots.push(PerAxis { x: n, y: n });
        }
        let tr = Trajectory { dt_s: dt, knots };
        assert!((tr.duration_s() - 1.0).abs() < 1e-12);
        let mid = tr.sample(0.55);
        let direct = s0.advance(0.55, j);
        assert!((mid.x.alpha_rad - direct.alpha_rad).abs() < 1e-12);
        assert!((mid.x.dalpha_rad_s - direct.dalpha_rad_s).abs() < 1e-12);
        assert!((tr.jerk(Axis::Y, 3) - j).abs() < 1e-9);
        assert_eq!(tr.sample(-1.0), tr.knots[0]);
        assert_eq!(tr.sample(5.0), tr.knots[10]);
        assert_eq!(tr.sample(f64::NAN), tr.knots[0]);
    }
}
