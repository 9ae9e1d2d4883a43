//! Cable tensions of one HMCM (paper §VII).
//!
//! - [`normalized_tensions`]: the paper's eq. (23) with point-like pulleys in the
//!   normalized variables of Fig. 7 (`s`, `d = d_L / 2c_d`, tensions over `m g`).
//! - [`max_t1`]: Fig. 8, the maximum of `T1/mg` over the span and where it lies.
//! - [`tensions_for_force`] / [`dynamic_tensions`]: `T1·u1 + T2·u2 = m (a − g)`
//!   (DESIGN.md §3.6) with the exact cable directions (tangent points on pulleys
//!   of radius `r`). Linear in the acceleration at a given position, which is what
//!   makes "both cables taut" a linear constraint for the planner.
//!
//! Eq. (23) as printed, `T2 = L / (sinθ2 cotθ1 + cosθ2)`, `T1 = T2 sinθ2/sinθ1`,
//! equals the form used here, `T1 = mg sinθ2/sin(θ1+θ2)`, `T2 = mg sinθ1/sin(θ1+θ2)`;
//! the latter has no `0/0` when the load is under a pulley (`θ1 = 0`).

use crate::hmcm::{Cable, Hmcm};
use crate::num::Num;
use thiserror::Error;

/// Standard gravity (m/s²).
pub const G_M_PER_S2: f64 = 9.80665;

/// Errors of the tension computations.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum StaticsError {
    /// `d` outside its range.
    #[error("d = {} is not allowed: d = d_L / (2 c_d) must be a finite number > 0", Num(*.0))]
    BadDepth(f64),
    /// `s` outside the span.
    #[error("s = {} is outside the span: s must lie in [0, 1]", Num(*.0))]
    BadPosition(f64),
    /// The two cables are parallel: no static solution.
    #[error("the cables are parallel at x = {} m: the tensions are undetermined", Num(*.0))]
    Degenerate(f64),
}

fn check_d(d: f64) -> Result<(), StaticsError> {
    if d.is_finite() && d > 0.0 {
        Ok(())
    } else {
        Err(StaticsError::BadDepth(d))
    }
}

/// `(T1/mg, T2/mg)` at normalized position `s ∈ [0, 1]` for depth ratio `d > 0`,
/// point-like pulleys (paper eq. (23), Fig. 7). `θ1 = atan(s/d)`, `θ2 = atan((1−s)/d)`.
pub fn normalized_tensions(s: f64, d: f64) -> Result<(f64, f64), StaticsError> {
    check_d(d)?;
    if !(s.is_finite() && (0.0..=1.0).contains(&s)) {
        return Err(StaticsError::BadPosition(s));
    }
    let th1 = (s / d).atan();
    let th2 = ((1.0 - s) / d).atan();
    let den = (th1 + th2).sin();
    Ok((th2.sin() / den, th1.sin() / den))
}

/// The maximum of `T1/mg` over `s ∈ [0, 1]` and the `s` where it lies (Fig. 8):
/// a scan on `grid` points refined by golden-section search around the best one.
pub fn max_t1(d: f64, grid: usize) -> Result<(f64, f64), StaticsError> {
    check_d(d)?;
    let grid = grid.max(16);
    let t1 = |s: f64| normalized_tensions(s, d).map(|t| t.0).unwrap_or(f64::NEG_INFINITY);
    let (mut best_s, mut best) = (0.0, t1(0.0));
    for i in 1..=grid {
        let s = i as f64 / grid as f64;
        let v = t1(s);
        if v > best {
            best = v;
            best_s = s;
        }
    }
    let h = 1.0 / grid as f64;
    let (mut a, mut b) = ((best_s - h).max(0.0), (best_s + h).min(1.0));
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..80 {
        let c = b - phi * (b - a);
        let e = a + phi * (b - a);
        if t1(c) >= t1(e) {
            b = e;
        } else {
            a = c;
        }
    }
    let s = 0.5 * (a + b);
    let v = t1(s);
    Ok(if v > best { (v, s) } else { (best, best_s) })
}

/// The depth ratio `d*` at which Fig. 8's maximum jumps: for `d < d*` the maximum of
/// `T1/mg` lies inside the span and exceeds 1; from `d*` on it is 1, at the span end
/// under `P_b1`. Found by bisection on "the maximum exceeds 1".
pub fn critical_depth_ratio() -> f64 {
    let interior = |d: f64| max_t1(d, 400).map(|(m, _)| m > 1.0 + 1e-12).unwrap_or(false);
    let (mut lo, mut hi) = (0.05, 1.0);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if interior(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Tensions `(T1, T2)` (N) that make the two cables at load position `(x, z)` supply
/// the in-plane force `(f_x, f_z)` (N) on the load: solves `T1·u1 + T2·u2 = f`.
/// Negative results mean a cable would have to push: the caller decides (slack).
pub fn tensions_for_force(geom: &Hmcm, load_m: [f64; 2], force_n: [f64; 2]) -> Result<(f64, f64), StaticsError> {
    let u1 = geom.cable_line(Cable::One, load_m).unit;
    let u2 = geom.cable_line(Cable::Two, load_m).unit;
    let det = u1[0] * u2[1] - u1[1] * u2[0];
    if det.abs() < 1e-12 {
        return Err(StaticsError::Degenerate(load_m[0]));
    }
    let t1 = (force_n[0] * u2[1] - force_n[1] * u2[0]) / det;
    let t2 = (u1[0] * force_n[1] - u1[1] * force_n[0]) / det;
    Ok((t1, t2))
}

/// Tensions `(T1, T2)` (N) with the load of mass `mass_kg` at `x` on its line
/// `z = −d_L`, accelerating at `(a_x, a_z)` (m/s²): `T1·u1 + T2·u2 = m (a − g)`.
/// With `a = 0` this is eq. (23) with the exact cable directions.
pub fn dynamic_tensions(geom: &Hmcm, x_m: f64, accel_m_s2: [f64; 2], mass_kg: f64) -> Result<(f64, f64), StaticsError> {
    let f = [mass_kg * accel_m_s2[0], mass_kg * (accel_m_s2[1] + G_M_PER_S2)];
    tensions_for_force(geom, [x_m, -geom.d_l_m], f)
}

/// Tensions with the module's plane tilted by an out-of-plane swing: the load
/// swings by `phi_rad` about the line through the pulleys at rate `phi_dot_rad_s`,
/// on a pendulum of length `ell_m`. In the tilted plane the cables carry
/// `m (g cos φ + ℓ φ̇²)` along the plane's "down" direction (gravity's in-plane part
/// plus the centripetal term) and `m a_x` along the pulley line.
pub fn swinging_tensions(
    geom: &Hmcm,
    x_m: f64,
    accel_x_m_s2: f64,
    phi_rad: f64,
    phi_dot_rad_s: f64,
    ell_m: f64,
    mass_kg: f64,
) -> Result<(f64, f64), StaticsError> {
    let f = [mass_kg * accel_x_m_s2, mass_kg * (G_M_PER_S2 * phi_rad.cos() + ell_m * phi_dot_rad_s.powi(2))];
    tensions_for_force(geom, [x_m, -geom.d_l_m], f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mid_span_closed_form() {
        for &d in &[0.1, 0.3, 0.5, 1.0, 2.0] {
            let (t1, t2) = normalized_tensions(0.5, d).unwrap();
            let theta = (0.5f64 / d).atan();
            assert!((t1 - 1.0 / (2.0 * theta.cos())).abs() < 1e-14);
            assert!((t1 - t2).abs() < 1e-14);
        }
    }

    #[test]
    fn printed_form_of_eq23_agrees() {
        for i in 1..20 {
            let s = i as f64 / 20.0;
            let d = 0.37;
            let (th1, th2) = ((s / d).atan(), ((1.0 - s) / d).atan());
            let t2 = 1.0 / (th2.sin() * th1.cos() / th1.sin() + th2.cos());
            let t1 = t2 * th2.sin() / th1.sin();
            let (a, b) = normalized_tensions(s, d).unwrap();
            assert!((a - t1).abs() < 1e-12 && (b - t2).abs() < 1e-12);
        }
    }

    #[test]
    fn symmetric_about_mid_span() {
        for i in 0..=50 {
            let s = i as f64 / 50.0;
            let (t1, _) = normalized_tensions(s, 0.4).unwrap();
            let (_, t2m) = normalized_tensions(1.0 - s, 0.4).unwrap();
            assert!((t1 - t2m).abs() < 1e-12);
        }
    }

    /// Fig. 8 against a brute-force search on a fine grid (independent of the refinement).
    #[test]
    fn max_t1_matches_brute_force_and_jumps_near_0_30() {
        let mut last_s = None;
        let mut jump_at = None;
        for k in 0..=60 {
            let d = 0.05 + k as f64 * 0.01;
            let (m, s) = max_t1(d, 400).unwrap();
            let brute =
                (0..=200_000).map(|i| normalized_tensions(i as f64 / 200_000.0, d).unwrap().0).fold(f64::MIN, f64::max);
            assert!((m - brute).abs() < 1e-8, "d={d}: {m} vs {brute}");
            if let Some(prev) = last_s {
                if prev > 0.2 && s < 1e-9 && jump_at.is_none() {
                    jump_at = Some(d);
                }
            }
            last_s = Some(s);
            if d < 0.29 {
                assert!(m > 1.0 && s > 0.3 && s < 0.5, "d={d}: max {m} at {s}");
            }
            if d > 0.31 {
                assert!((m - 1.0).abs() < 1e-12 && s == 0.0, "d={d}: max {m} at {s}");
            }
        }
        let j = jump_at.expect("the maximum's position jumps");
        assert!((j - 0.30).abs() <= 0.011, "jump at d = {j}");
    }

    #[test]
    fn critical_depth_ratio_is_about_0_30() {
        let d = critical_depth_ratio();
        assert!((d - 0.30).abs() < 0.006, "d* = {d}");
        // Brute force on both sides: an interior maximum above 1 just below, none just above.
        let brute =
            |d: f64| (1..=100_000).map(|i| normalized_tensions(i as f64 / 100_000.0, d).unwrap().0).fold(0.0, f64::max);
        assert!(brute(d - 1e-3) > 1.0);
        assert!(brute(d + 1e-3) <= 1.0 + 1e-12);
    }

    #[test]
    fn dynamic_tensions_static_limit_and_linearity() {
        let g = Hmcm { pulley_radius_m: 0.0, ..Hmcm::PROTOTYPE };
        let m = 0.55;
        for &x in &[-0.35, -0.1, 0.0, 0.2, 0.35] {
            let (t1, t2) = dynamic_tensions(&g, x, [0.0, 0.0], m).unwrap();
            let s = g.normalized_s(x);
            let (n1, n2) = normalized_tensions(s, g.d_l_m / (2.0 * g.c_d_m)).unwrap();
            assert!((t1 / (m * G_M_PER_S2) - n1).abs() < 1e-12, "x={x}");
            assert!((t2 / (m * G_M_PER_S2) - n2).abs() < 1e-12, "x={x}");
            // Linear in acceleration: T(a) = T(0) + a·∂T/∂a.
            let (a1, a2) = dynamic_tensions(&g, x, [1.0, 0.0], m).unwrap();
            let (b1, b2) = dynamic_tensions(&g, x, [2.0, 0.0], m).unwrap();
            assert!(((b1 - t1) - 2.0 * (a1 - t1)).abs() < 1e-12 && ((b2 - t2) - 2.0 * (a2 - t2)).abs() < 1e-12);
            // Accelerating towards P_b1 (−x) loads cable 1.
            let (c1, c2) = dynamic_tensions(&g, x, [-1.0, 0.0], m).unwrap();
            assert!(c1 > t1 && c2 < t2);
        }
    }

    #[test]
    fn force_balance_with_real_pulleys() {
        let g = Hmcm::PROTOTYPE;
        let x = 0.12;
        let f = [0.7, 5.2];
        let (t1, t2) = tensions_for_force(&g, [x, -g.d_l_m], f).unwrap();
        let u1 = g.cable_line(Cable::One, [x, -g.d_l_m]).unit;
        let u2 = g.cable_line(Cable::Two, [x, -g.d_l_m]).unit;
        assert!((t1 * u1[0] + t2 * u2[0] - f[0]).abs() < 1e-12);
        assert!((t1 * u1[1] + t2 * u2[1] - f[1]).abs() < 1e-12);
    }

    #[test]
    fn bad_input() {
        assert!(normalized_tensions(0.5, -1.0).is_err());
        assert!(normalized_tensions(0.5, 0.0).is_err());
        assert!(normalized_tensions(1.5, 0.5).is_err());
        assert!(normalized_tensions(f64::NAN, 0.5).is_err());
        assert!(max_t1(f64::INFINITY, 10).is_err());
    }
}
