//! Bringing moving axes to rest within the jerk and acceleration limits.
//!
//! When a trajectory runs out, the planner's heartbeat stops or a stop is asked
//! for, the HAL brakes each axis on its own: the jerk is chosen every control cycle
//! so that the state follows the time-optimal switching curve of a jerk-limited
//! double integrator, `v + a|a|/(2 J) = 0`, which reaches `v = a = 0` together.
//! The jerk that stays on the curve over one cycle is found by bisection (the
//! curve residual is monotone in the jerk); off the curve the jerk saturates at
//! `±J`. Acceleration is kept within `±A`. Allocation-free, a few hundred
//! nanoseconds per axis.

use crate::interp::AxisState;

/// Limits of the braking of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrakeLimits {
    /// Largest jerk (rad/s³), > 0.
    pub jerk_max_rad_s3: f64,
    /// Largest acceleration (rad/s²), > 0.
    pub accel_max_rad_s2: f64,
}

/// Exact constant-jerk propagation over `dt`.
fn propagate(s: AxisState, jerk: f64, dt: f64) -> AxisState {
    AxisState {
        alpha_rad: s.alpha_rad + s.dalpha_rad_s * dt + s.ddalpha_rad_s2 * dt * dt / 2.0 + jerk * dt.powi(3) / 6.0,
        dalpha_rad_s: s.dalpha_rad_s + s.ddalpha_rad_s2 * dt + jerk * dt * dt / 2.0,
        ddalpha_rad_s2: s.ddalpha_rad_s2 + jerk * dt,
    }
}

/// One control cycle of braking; returns the next state. At rest it stays.
pub fn brake_step(s: AxisState, lim: BrakeLimits, dt_s: f64) -> AxisState {
    let j_max = lim.jerk_max_rad_s3;
    // Within one cycle of rest (reachable with |jerk| ≤ J): finish there.
    if s.ddalpha_rad_s2.abs() <= j_max * dt_s && s.dalpha_rad_s.abs() <= 0.5 * j_max * dt_s * dt_s {
        let alpha_rad = s.alpha_rad + 0.5 * s.dalpha_rad_s * dt_s;
        return AxisState { alpha_rad, dalpha_rad_s: 0.0, ddalpha_rad_s2: 0.0 };
    }
    let residual = |j: f64| {
        let n = propagate(s, j, dt_s);
        n.dalpha_rad_s + n.ddalpha_rad_s2 * n.ddalpha_rad_s2.abs() / (2.0 * j_max)
    };
    let (lo, hi) = (residual(-j_max), residual(j_max));
    let mut jerk = if lo > 0.0 {
        -j_max
    } else if hi < 0.0 {
        j_max
    } else {
        let (mut a, mut b) = (-j_max, j_max);
        for _ in 0..60 {
            let m = 0.5 * (a + b);
            if residual(m) > 0.0 {
                b = m;
            } else {
                a = m;
            }
        }
        0.5 * (a + b)
    };
    // Keep the acceleration within its limit.
    let a_next = s.ddalpha_rad_s2 + jerk * dt_s;
    if a_next.abs() > lim.accel_max_rad_s2 {
        jerk = (a_next.signum() * lim.accel_max_rad_s2 - s.ddalpha_rad_s2) / dt_s;
        jerk = jerk.clamp(-j_max, j_max);
    }
    propagate(s, jerk, dt_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(mut s: AxisState, lim: BrakeLimits) -> (AxisState, f64, f64, f64) {
        let dt = 1e-3;
        let (mut t, mut max_a, mut max_j) = (0.0, 0.0f64, 0.0f64);
        while (s.dalpha_rad_s != 0.0 || s.ddalpha_rad_s2 != 0.0) && t < 30.0 {
            let n = brake_step(s, lim, dt);
            max_j = max_j.max(((n.ddalpha_rad_s2 - s.ddalpha_rad_s2) / dt).abs());
            max_a = max_a.max(n.ddalpha_rad_s2.abs());
            s = n;
            t += dt;
        }
        (s, t, max_a, max_j)
    }

    #[test]
    fn brakes_to_rest_within_limits_near_the_time_optimum() {
        let lim = BrakeLimits { jerk_max_rad_s3: 1500.0, accel_max_rad_s2: 150.0 };
        for &(v, a) in &[(20.0, 0.0), (-20.0, 100.0), (5.0, -150.0), (0.3, 40.0), (30.0, 150.0)] {
            let (end, t, max_a, max_j) = run(AxisState { alpha_rad: 1.0, dalpha_rad_s: v, ddalpha_rad_s2: a }, lim);
            assert_eq!((end.dalpha_rad_s, end.ddalpha_rad_s2), (0.0, 0.0), "v={v} a={a}");
            assert!(max_a <= 150.0 + 1e-9, "v={v} a={a}: |a| {max_a}");
            assert!(max_j <= 1500.0 * (1.0 + 1e-9), "v={v} a={a}: |j| {max_j}");
            // A lower bound on the stopping time: |v|/A + A/J-ish; the brake is within 20 % of
            // the time-optimal value for v ≥ 5 from a = 0.
            if a == 0.0 {
                let topt = v.abs() / 150.0 + 150.0 / 1500.0;
                assert!(t <= 1.2 * topt + 0.01, "v={v}: {t} vs {topt}");
            }
        }
    }

    #[test]
    fn at_rest_stays_at_rest() {
        let lim = BrakeLimits { jerk_max_rad_s3: 100.0, accel_max_rad_s2: 10.0 };
        let s = AxisState { alpha_rad: 3.0, dalpha_rad_s: 0.0, ddalpha_rad_s2: 0.0 };
        assert_eq!(brake_step(s, lim, 1e-3), s);
    }
}
