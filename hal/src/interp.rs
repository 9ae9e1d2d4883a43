//! Interpolation of the planner's knots: drum angle, speed and acceleration of each
//! axis at any instant of a plan.
//!
//! Between two knots each axis is the quintic Hermite polynomial matching angle, speed
//! and acceleration at both ends. The planner's trajectories are piecewise cubic in
//! time (constant jerk between knots), which a quintic Hermite reproduces exactly; any
//! other knot sequence is followed with continuous acceleration. Evaluation is
//! allocation-free; a cursor makes the usual forward-in-time lookups O(1).

use cbrc_shm_schema::{Knot, Trajectory, MAX_KNOTS};
use thiserror::Error;

/// Drum state of one axis.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisState {
    /// Angle (rad).
    pub alpha_rad: f64,
    /// Speed (rad/s).
    pub dalpha_rad_s: f64,
    /// Acceleration (rad/s²).
    pub ddalpha_rad_s2: f64,
}

/// A trajectory message that cannot be executed.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum TrajectoryError {
    /// Fewer than 2 knots, or more than the message holds.
    #[error("trajectory has {0} knots: it needs 2 to {MAX_KNOTS}")]
    KnotCount(u64),
    /// A knot with a non-finite value.
    #[error("knot {0} has a value that is not a finite number")]
    NotFinite(usize),
    /// Knot times not strictly increasing from 0.
    #[error("knot {index} at t = {t_s} s does not follow the previous knot in time (times start at 0 and increase)")]
    Time {
        /// Knot index.
        index: usize,
        /// Its time (s).
        t_s: f64,
    },
}

/// Checks a trajectory before it is executed.
pub fn validate(traj: &Trajectory) -> Result<(), TrajectoryError> {
    let n = traj.n_knots;
    if !(2..=MAX_KNOTS as u64).contains(&n) {
        return Err(TrajectoryError::KnotCount(n));
    }
    let knots = &traj.knots[..n as usize];
    for (i, k) in knots.iter().enumerate() {
        let finite = k.t_s.is_finite()
            && k.alpha_rad.iter().chain(&k.dalpha_rad_s).chain(&k.ddalpha_rad_s2).all(|v| v.is_finite());
        if !finite {
            return Err(TrajectoryError::NotFinite(i));
        }
        let ok_time = if i == 0 { k.t_s == 0.0 } else { k.t_s > knots[i - 1].t_s };
        if !ok_time {
            return Err(TrajectoryError::Time { index: i, t_s: k.t_s });
        }
    }
    Ok(())
}

/// Quintic Hermite on `[0, h]` through the `start` and `end` states, evaluated at `s`.
fn hermite5(start: AxisState, end: AxisState, h: f64, s: f64) -> AxisState {
    // p(s) = c0 + c1 s + c2 s² + c3 s³ + c4 s⁴ + c5 s⁵
    let (p1, v1, a1) = (end.alpha_rad, end.dalpha_rad_s, end.ddalpha_rad_s2);
    let (c0, c1, c2) = (start.alpha_rad, start.dalpha_rad_s, 0.5 * start.ddalpha_rad_s2);
    let h2 = h * h;
    let h3 = h2 * h;
    let dp = p1 - c0 - c1 * h - c2 * h2;
    let dv = v1 - c1 - 2.0 * c2 * h;
    let da = a1 - 2.0 * c2;
    let c3 = (10.0 * dp - 4.0 * dv * h + 0.5 * da * h2) / h3;
    let c4 = (-15.0 * dp + 7.0 * dv * h - da * h2) / (h3 * h);
    let c5 = (6.0 * dp - 3.0 * dv * h + 0.5 * da * h2) / (h3 * h2);
    let p = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))));
    let v = c1 + s * (2.0 * c2 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5)));
    let a = 2.0 * c2 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5));
    AxisState { alpha_rad: p, dalpha_rad_s: v, ddalpha_rad_s2: a }
}

/// Evaluates a validated trajectory; keeps a cursor on the current segment.
#[derive(Debug, Clone, Copy, Default)]
pub struct Interpolator {
    segment: usize,
}

impl Interpolator {
    /// The state of both axes at `t_s` seconds after the plan's start, and whether the plan
    /// has ended (`t_s` at or past the last knot: the last knot is held).
    pub fn sample(&mut self, traj: &Trajectory, t_s: f64) -> ([AxisState; 2], bool) {
        let n = traj.n_knots.clamp(2, MAX_KNOTS as u64) as usize;
        let knots: &[Knot] = &traj.knots[..n];
        let last = &knots[n - 1];
        if t_s >= last.t_s {
            let hold = |i: usize| AxisState {
                alpha_rad: last.alpha_rad[i],
                dalpha_rad_s: last.dalpha_rad_s[i],
                ddalpha_rad_s2: last.ddalpha_rad_s2[i],
            };
            return ([hold(0), hold(1)], true);
        }
        let t_s = t_s.max(0.0);
        if self.segment >= n - 1 || knots[self.segment].t_s > t_s {
            self.segment = 0;
        }
        while knots[self.segment + 1].t_s <= t_s {
            self.segment += 1;
        }
        let (k0, k1) = (&knots[self.segment], &knots[self.segment + 1]);
        let h = k1.t_s - k0.t_s;
        let s = t_s - k0.t_s;
        let at = |k: &Knot, i: usize| AxisState {
            alpha_rad: k.alpha_rad[i],
            dalpha_rad_s: k.dalpha_rad_s[i],
            ddalpha_rad_s2: k.ddalpha_rad_s2[i],
        };
        let axis = |i: usize| hermite5(at(k0, i), at(k1, i), h, s);
        ([axis(0), axis(1)], false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A constant-jerk trajectory sampled into knots, reproduced exactly between them.
    #[test]
    fn reproduces_piecewise_cubic_motion() {
        let mut traj = Trajectory::default();
        let jerk = |t: f64| {
            if t < 0.5 {
                20.0
            } else if t < 1.5 {
                -20.0
            } else {
                20.0
            }
        };
        let (mut p, mut v, mut a) = (1.0, 0.0, 0.0);
        let dt = 0.05;
        let n = 41;
        let mut exact = Vec::new();
        for i in 0..n {
            let t = i as f64 * dt;
            traj.knots[i] = Knot { t_s: t, alpha_rad: [p, -p], dalpha_rad_s: [v, -v], ddalpha_rad_s2: [a, -a] };
            exact.push((t, p, v, a));
            let j = jerk(t + 1e-9);
            p += v * dt + a * dt * dt / 2.0 + j * dt.powi(3) / 6.0;
            v += a * dt + j * dt * dt / 2.0;
            a += j * dt;
        }
        traj.n_knots = n as u64;
        validate(&traj).unwrap();
        let mut it = Interpolator::default();
        for &(t0, p0, v0, a0) in &exact[..n - 1] {
            let s = 0.3 * dt;
            let j = jerk(t0 + 1e-9);
            let (st, done) = it.sample(&traj, t0 + s);
            assert!(!done);
            let pe = p0 + v0 * s + a0 * s * s / 2.0 + j * s.powi(3) / 6.0;
            assert!((st[0].alpha_rad - pe).abs() < 1e-12, "t={t0}");
            assert!((st[1].alpha_rad + pe).abs() < 1e-12);
            assert!((st[0].dalpha_rad_s - (v0 + a0 * s + j * s * s / 2.0)).abs() < 1e-10);
            assert!((st[0].ddalpha_rad_s2 - (a0 + j * s)).abs() < 1e-8);
        }
        let (st, done) = it.sample(&traj, 99.0);
        assert!(done && st[0].alpha_rad == traj.knots[n - 1].alpha_rad[0]);
        // Going back in time resets the cursor.
        let (st, _) = it.sample(&traj, 0.0);
        assert_eq!(st[0].alpha_rad, 1.0);
    }

    #[test]
    fn bad_trajectories_are_refused() {
        let mut t = Trajectory::default();
        assert_eq!(validate(&t), Err(TrajectoryError::KnotCount(0)));
        t.n_knots = 3;
        t.knots[1].t_s = 1.0;
        t.knots[2].t_s = 1.0;
        assert!(matches!(validate(&t), Err(TrajectoryError::Time { index: 2, .. })));
        t.knots[2].t_s = 2.0;
        t.knots[1].alpha_rad[1] = f64::NAN;
        assert_eq!(validate(&t), Err(TrajectoryError::NotFinite(1)));
        t.n_knots = MAX_KNOTS as u64 + 1;
        assert!(validate(&t).is_err());
    }
}
