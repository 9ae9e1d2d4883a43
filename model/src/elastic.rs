//! Cable elasticity and scale errors of one HMCM (paper §VIII eq. (24)–(26), Fig. 10),
//! and stretch compensation in the inverse kinematics.
//!
//! Each cable stretches by `ΔL = T·L0/(EA)` (eq. 24). `L0` is the whole free length
//! that carries the tension: drum → idle pulley → load. The idle pulleys turn
//! freely, so all of the stretch appears beyond the pulley: the stretched load sits
//! where both cables' lengths beyond their pulleys equal the nominal lengths plus
//! their stretch — the intersection of the two "circles" of DESIGN.md §3.7, here
//! with the pulley arcs included. Tensions are evaluated at the stretched position
//! (a fixed point, solved by Newton's method).
//!
//! # Corrections to the paper's print
//! Eq. (26) divides by `2L²`; the circle intersection `x = (l1² − l2² + L²)/(2L)`
//! gives `e_x = ((K1²−1) l1² − (K2²−1) l2²) / (2L)` in metres (the printed form is
//! that error relative to `L`). [`scale_error_m`] returns metres.

use crate::hmcm::{ArcModel, Cable, Hmcm, HmcmError};
use crate::statics::{tensions_for_force, StaticsError, G_M_PER_S2};
use thiserror::Error;

/// Errors of the elasticity computations.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ElasticError {
    /// Kinematics failed (position or angle outside the span).
    #[error(transparent)]
    Kinematics(#[from] HmcmError),
    /// Statics failed.
    #[error(transparent)]
    Statics(#[from] StaticsError),
    /// A parameter out of range.
    #[error("{name} = {} is not allowed ({allowed})", crate::num::Num(*.value))]
    Parameter {
        /// Parameter name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
    /// The fixed point did not converge (a cable would go slack under its own load).
    #[error("stretched position did not converge at alpha = {} rad", crate::num::Num(*.alpha_rad))]
    NoConvergence {
        /// Drum angle (rad).
        alpha_rad: f64,
    },
    /// Stretch compensation cannot put the stretched load at the target within
    /// [`COMPENSATION_TOLERANCE_M`]: the drum angle it needs is outside the drum's range, or
    /// the iteration did not converge.
    #[error(
        "stretch compensation cannot reach x = {x_target_m:.4} m: {why}; the nearest the search came is \
         x = {x_reached_m:.4} m (residual {residual_m:.3e} m, tolerance {COMPENSATION_TOLERANCE_M:e} m) at alpha = \
         {alpha_rad:.4} rad"
    )]
    NotCompensable {
        /// The target position (m).
        x_target_m: f64,
        /// The stretched position nearest to it that the search reached (m).
        x_reached_m: f64,
        /// `x_reached_m − x_target_m` (m).
        residual_m: f64,
        /// The drum angle there (rad).
        alpha_rad: f64,
        /// Why.
        why: CompensationFailure,
    },
}

/// Why [`compensated_alpha`] could not reach its target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CompensationFailure {
    /// Over the drum's whole range `[0, max_rad]` the stretched load stays between `x_min_m`
    /// and `x_max_m` (sampled), short of the target: the angle it needs is beyond the range.
    OutOfReach {
        /// The drum's range is `[0, max_rad]` (rad).
        max_rad: f64,
        /// Lowest stretched position over the range (m).
        x_min_m: f64,
        /// Highest stretched position over the range (m).
        x_max_m: f64,
    },
    /// The iteration did not converge within `iterations` (the secant's, then the bisection's
    /// of a bracket found by sampling the drum's range).
    NoConvergence {
        /// Iterations made.
        iterations: usize,
    },
}

impl std::fmt::Display for CompensationFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::OutOfReach { max_rad, x_min_m, x_max_m } => write!(
                f,
                "over the drum's range [0, {max_rad:.4}] rad the stretched load only reaches x = {x_min_m:.4} to {x_max_m:.4} m"
            ),
            Self::NoConvergence { iterations } => {
                write!(f, "the iteration did not converge in {iterations} iterations")
            }
        }
    }
}

/// The largest horizontal error (m) that [`compensated_alpha`] accepts as compensated. Its
/// iteration stops at 1e-12 m; this is the bound for the cases where it stalls just short of that.
pub const COMPENSATION_TOLERANCE_M: f64 = 1e-9;

/// Elastic properties of a module's cables.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CableElasticity {
    /// Axial stiffness `E·A` (N); the prototype's plastic cable ≈ 13 kN.
    pub ea_n: f64,
}

impl CableElasticity {
    fn validate(&self) -> Result<(), ElasticError> {
        if self.ea_n.is_finite() && self.ea_n > 0.0 {
            Ok(())
        } else {
            Err(ElasticError::Parameter { name: "ea_n", value: self.ea_n, allowed: "must be > 0" })
        }
    }
}

/// Length of cable `i` beyond the top of its pulley, to a load at `p` (m).
fn beyond_pulley_m(geom: &Hmcm, cable: Cable, p: [f64; 2]) -> f64 {
    let c = geom.cable_line(cable, p);
    c.straight_m + geom.pulley_radius_m * c.wrap_rad
}

/// Free length `L0` of each cable, drum → pulley → load, at a nominal load position (m).
/// The drum-to-pulley segments are the open-belt tangents: `sqrt(c_d² − (r − r1)²)` to
/// the CRD and `sqrt(c_d² − (r − g')²)` to the VRD (lever arm `g'`).
pub fn free_lengths_m(geom: &Hmcm, alpha_rad: f64) -> Result<(f64, f64), ElasticError> {
    let x = geom.forward_kinematics(alpha_rad, ArcModel::Exact)?.v;
    let p = [x, -geom.d_l_m];
    let (c, r) = (geom.c_d_m, geom.pulley_radius_m);
    let lever = geom.wound_cable(alpha_rad, ArcModel::Exact)?.d1;
    let seg1 = (c * c - (r - lever).powi(2)).max(0.0).sqrt();
    let seg2 = (c * c - (r - geom.crd_radius_m).powi(2)).max(0.0).sqrt();
    Ok((seg1 + beyond_pulley_m(geom, Cable::One, p), seg2 + beyond_pulley_m(geom, Cable::Two, p)))
}

/// The stretched static position `(x, z)` of a load of `mass_kg` when the drum is at
/// `alpha_rad` (nominal position `(f⁻¹(α), −d_L)`), and the tensions there `(T1, T2)`.
pub fn stretched_position(
    geom: &Hmcm,
    elastic: &CableElasticity,
    alpha_rad: f64,
    mass_kg: f64,
) -> Result<([f64; 2], (f64, f64)), ElasticError> {
    elastic.validate()?;
    if !(mass_kg.is_finite() && mass_kg >= 0.0) {
        return Err(ElasticError::Parameter { name: "mass_kg", value: mass_kg, allowed: "must be >= 0" });
    }
    let x0 = geom.forward_kinematics(alpha_rad, ArcModel::Exact)?.v;
    let nominal = [x0, -geom.d_l_m];
    let (l01, l02) = free_lengths_m(geom, alpha_rad)?;
    let b1 = beyond_pulley_m(geom, Cable::One, nominal);
    let b2 = beyond_pulley_m(geom, Cable::Two, nominal);
    let weight = [0.0, mass_kg * G_M_PER_S2];
    let resid = |p: [f64; 2]| -> Result<[f64; 2], ElasticError> {
        let (t1, t2) = tensions_for_force(geom, p, weight)?;
        Ok([
            beyond_pulley_m(geom, Cable::One, p) - b1 - t1 * l01 / elastic.ea_n,
            beyond_pulley_m(geom, Cable::Two, p) - b2 - t2 * l02 / elastic.ea_n,
        ])
    };
    let mut p = nominal;
    let h = 1e-7;
    for _ in 0..30 {
        let r0 = resid(p)?;
        if r0[0].abs().max(r0[1].abs()) < 1e-14 {
            return Ok((p, tensions_for_force(geom, p, weight)?));
        }
        let rx = resid([p[0] + h, p[1]])?;
        let rz = resid([p[0], p[1] + h])?;
        let j = [[(rx[0] - r0[0]) / h, (rz[0] - r0[0]) / h], [(rx[1] - r0[1]) / h, (rz[1] - r0[1]) / h]];
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        if det.abs() < 1e-300 {
            break;
        }
        p[0] -= (r0[0] * j[1][1] - r0[1] * j[0][1]) / det;
        p[1] -= (j[0][0] * r0[1] - j[1][0] * r0[0]) / det;
    }
    let r0 = resid(p)?;
    if r0[0].abs().max(r0[1].abs()) < 1e-12 {
        Ok((p, tensions_for_force(geom, p, weight)?))
    } else {
        Err(ElasticError::NoConvergence { alpha_rad })
    }
}

/// The accuracy errors of eq. (25) relative to the payload: `(Λx, Λz)` in m/N,
/// `|x_E − x_L| / (m g)` and `|z_E − z_L| / (m g)` (the paper's `Λy` is this
/// module's vertical, `z` here).
pub fn accuracy_errors_m_per_n(
    geom: &Hmcm,
    elastic: &CableElasticity,
    x_m: f64,
    mass_kg: f64,
) -> Result<(f64, f64), ElasticError> {
    let alpha = geom.inverse_kinematics(x_m, ArcModel::Exact)?.v;
    let (p, _) = stretched_position(geom, elastic, alpha, mass_kg)?;
    let w = mass_kg * G_M_PER_S2;
    Ok(((p[0] - x_m).abs() / w, (p[1] + geom.d_l_m).abs() / w))
}

/// The drum angle that puts the *stretched* load at `x_target_m`, found by a secant
/// iteration on the stretched position; returns the angle and the stretched position
/// reached there `(x, z)`. One motor fixes one coordinate: the sag in `z` remains.
///
/// Should the secant iteration fail (clamped at an end of the drum's range `[0, alpha_max]`,
/// stalled, or not converged), the range is sampled for an angle bracketing the target,
/// nearest the nominal angle (or, with none, a golden-section search for the extremum next to
/// the nearest sample finds one), and that bracket bisected. [`ElasticError::NotCompensable`]
/// when the stretched load cannot be put within [`COMPENSATION_TOLERANCE_M`] of the target
/// that way either: out of reach over the drum's range, or no convergence.
pub fn compensated_alpha(
    geom: &Hmcm,
    elastic: &CableElasticity,
    x_target_m: f64,
    mass_kg: f64,
) -> Result<(f64, [f64; 2]), ElasticError> {
    const ITERATIONS: usize = 40;
    const SCAN_POINTS: usize = 256;
    const BISECTIONS: usize = 200;
    const GOLDEN_SECTIONS: usize = 80;
    let a0 = geom.inverse_kinematics(x_target_m, ArcModel::Exact)?;
    let err = |a: f64| -> Result<(f64, [f64; 2]), ElasticError> {
        let (p, _) = stretched_position(geom, elastic, a, mass_kg)?;
        Ok((p[0] - x_target_m, p))
    };
    // Newton-like start: dα/dx from the nominal kinematics.
    let (mut a_prev, (mut e_prev, p0)) = (a0.v, err(a0.v)?);
    // The iterate closest to the target: (angle, error, position).
    let mut best = (a0.v, e_prev, p0);
    let mut a = a0.v - e_prev * a0.d1;
    let max = geom.alpha_max_rad(ArcModel::Exact);
    let mut iterations = 0;
    while iterations < ITERATIONS {
        iterations += 1;
        a = a.clamp(0.0, max);
        let (e, p) = err(a)?;
        if e.abs() < 1e-12 {
            return Ok((a, p));
        }
        if e.abs() < best.1.abs() {
            best = (a, e, p);
        }
        let slope = (e - e_prev) / (a - a_prev);
        if !slope.is_finite() || slope == 0.0 {
            // Stalled: accepted within the tolerance.
            if e.abs() <= COMPENSATION_TOLERANCE_M {
                return Ok((a, p));
            }
            break;
        }
        (a_prev, e_prev) = (a, e);
        a -= e / slope;
    }
    if best.1.abs() <= COMPENSATION_TOLERANCE_M {
        return Ok((best.0, best.2));
    }
    // Sample the drum's range: the span of stretched positions, and the brackets of the target.
    let (mut x_min, mut x_max) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut bracket: Option<(f64, f64, f64, f64)> = None;
    let mut last: Option<(f64, f64)> = None;
    for k in 0..=SCAN_POINTS {
        let ak = max * k as f64 / SCAN_POINTS as f64;
        // An angle where the stretched position has no solution breaks the sampled curve.
        let Ok((e, p)) = err(ak) else {
            last = None;
            continue;
        };
        if e == 0.0 {
            return Ok((ak, p));
        }
        if e.abs() < best.1.abs() {
            best = (ak, e, p);
        }
        (x_min, x_max) = (x_min.min(p[0]), x_max.max(p[0]));
        if let Some((al, el)) = last {
            let nearer = |b: &(f64, f64, f64, f64)| (0.5 * (al + ak) - a0.v).abs() < (0.5 * (b.0 + b.2) - a0.v).abs();
            if (el < 0.0) != (e < 0.0) && bracket.as_ref().is_none_or(nearer) {
                bracket = Some((al, el, ak, e));
            }
        }
        last = Some((ak, e));
    }
    if bracket.is_none() {
        // No sign change at the samples: the stretched position's extremum towards the target
        // may lie between them. Golden-section search around the nearest sample for it.
        let step = max / SCAN_POINTS as f64;
        let toward = -best.1.signum();
        let (ab, eb) = (best.0, best.1);
        let (mut lo, mut hi) = ((ab - step).max(0.0), (ab + step).min(max));
        let r = 0.5 * (5f64.sqrt() - 1.0);
        for _ in 0..GOLDEN_SECTIONS {
            iterations += 1;
            let (c, d) = (hi - r * (hi - lo), lo + r * (hi - lo));
            let (Ok((ec, pc)), Ok((ed, pd))) = (err(c), err(d)) else { break };
            for (a, e, p) in [(c, ec, pc), (d, ed, pd)] {
                (x_min, x_max) = (x_min.min(p[0]), x_max.max(p[0]));
                if e.abs() < best.1.abs() {
                    best = (a, e, p);
                }
                if (e < 0.0) != (eb < 0.0) && bracket.is_none() {
                    bracket = Some((ab.min(a), if a < ab { e } else { eb }, ab.max(a), if a < ab { eb } else { e }));
                }
            }
            if bracket.is_some() {
                break;
            }
            // Keep the side where the error goes further towards the target.
            if toward * ec > toward * ed {
                hi = d;
            } else {
                lo = c;
            }
        }
    }
    if let Some((mut lo, mut e_lo, mut hi, _)) = bracket {
        for _ in 0..BISECTIONS {
            iterations += 1;
            let mid = 0.5 * (lo + hi);
            let Ok((e, p)) = err(mid) else { break };
            if e.abs() < best.1.abs() {
                best = (mid, e, p);
            }
            if e.abs() < 1e-12 || mid <= lo || mid >= hi {
                break;
            }
            if (e < 0.0) == (e_lo < 0.0) {
                (lo, e_lo) = (mid, e);
            } else {
                hi = mid;
            }
        }
        if best.1.abs() <= COMPENSATION_TOLERANCE_M {
            return Ok((best.0, best.2));
        }
    }
    let (alpha_rad, residual_m, p_best) = best;
    let why = if bracket.is_none() && x_min <= x_max {
        CompensationFailure::OutOfReach { max_rad: max, x_min_m: x_min, x_max_m: x_max }
    } else {
        CompensationFailure::NoConvergence { iterations }
    };
    Err(ElasticError::NotCompensable { x_target_m, x_reached_m: p_best[0], residual_m, alpha_rad, why })
}

/// Scale error of eq. (26) in metres: the error in `x` when the cable lengths to the
/// load are read with scale factors `k1`, `k2` (e.g. from pulley-radius errors);
/// point-like pulleys, `l_i` the distances from the pulley centres to the load.
pub fn scale_error_m(geom: &Hmcm, x_m: f64, k1: f64, k2: f64) -> Result<f64, ElasticError> {
    if !(x_m.is_finite() && x_m.abs() <= geom.c_d_m) {
        return Err(HmcmError::OutsideSpan { x_m, min_m: -geom.c_d_m, max_m: geom.c_d_m }.into());
    }
    let big_l = 2.0 * geom.c_d_m;
    let l1sq = (x_m + geom.c_d_m).powi(2) + geom.d_l_m.powi(2);
    let l2sq = (geom.c_d_m - x_m).powi(2) + geom.d_l_m.powi(2);
    Ok(((k1 * k1 - 1.0) * l1sq - (k2 * k2 - 1.0) * l2sq) / (2.0 * big_l))
}

#[cfg(test)]
mod tests {
    use super::*;

    const EA: CableElasticity = CableElasticity { ea_n: 13_000.0 };

    #[test]
    fn stretch_lowers_the_load_by_the_expected_amount() {
        // At mid-span, by symmetry the load drops straight down; with point-like
        // pulleys each cable stretches by T·L0/EA and, the straight length being
        // l = sqrt(c² + d²), the drop is ΔL·l/d to first order.
        let g = Hmcm { pulley_radius_m: 0.0, ..Hmcm::PROTOTYPE };
        let m = 0.55;
        let a = g.inverse_kinematics(0.0, ArcModel::Exact).unwrap().v;
        let (p, (t1, t2)) = stretched_position(&g, &EA, a, m).unwrap();
        assert!(p[0].abs() < 1e-12);
        let (l01, _) = free_lengths_m(&g, a).unwrap();
        let l = (0.5f64 * 0.5 + 0.5 * 0.5).sqrt();
        let dl = t1 * l01 / EA.ea_n;
        let drop = -(p[1] + g.d_l_m);
        assert!((drop - dl * l / g.d_l_m).abs() < 1e-3 * drop, "drop {drop} vs {}", dl * l / g.d_l_m);
        assert!((t1 - t2).abs() < 1e-9);
    }

    #[test]
    fn stretched_position_satisfies_both_cable_lengths() {
        // Independent check: the circle intersection of DESIGN §3.7 with point-like pulleys.
        let g = Hmcm { pulley_radius_m: 0.0, ..Hmcm::PROTOTYPE };
        let m = 2.0;
        for &x in &[-0.3, 0.1, 0.33] {
            let a = g.inverse_kinematics(x, ArcModel::Exact).unwrap().v;
            let (p, (t1, t2)) = stretched_position(&g, &EA, a, m).unwrap();
            let (l01, l02) = free_lengths_m(&g, a).unwrap();
            let r1 = ((x + 0.5).powi(2) + 0.25).sqrt() + t1 * l01 / EA.ea_n;
            let r2 = ((0.5 - x).powi(2) + 0.25).sqrt() + t2 * l02 / EA.ea_n;
            // Intersection of circles centred at (−c,0) radius r1 and (c,0) radius r2.
            let xi = (r1 * r1 - r2 * r2) / (4.0 * 0.5);
            let zi = -(r1 * r1 - (xi + 0.5).powi(2)).sqrt();
            assert!((p[0] - xi).abs() < 1e-9 && (p[1] - zi).abs() < 1e-9, "x={x}: {p:?} vs ({xi}, {zi})");
        }
    }

    #[test]
    fn lambdas_are_sub_millimetre_per_newton_and_symmetric() {
        let g = Hmcm::PROTOTYPE;
        let (lx, lz) = accuracy_errors_m_per_n(&g, &EA, 0.0, 0.55).unwrap();
        assert!(lx < 1e-5, "lx={lx}");
        assert!(lz > 1e-5 && lz < 1e-3, "lz={lz}");
        let (ax, az) = accuracy_errors_m_per_n(&g, &EA, 0.25, 0.55).unwrap();
        let (bx, bz) = accuracy_errors_m_per_n(&g, &EA, -0.25, 0.55).unwrap();
        assert!(ax > 0.0 && (ax - bx).abs() < 0.05 * ax, "{ax} {bx}");
        assert!((az - bz).abs() < 0.05 * az);
    }

    #[test]
    fn compensation_reaches_the_target() {
        let g = Hmcm::PROTOTYPE;
        for &x in &[-0.35, -0.2, 0.15, 0.35] {
            let a_nom = g.inverse_kinematics(x, ArcModel::Exact).unwrap().v;
            let (p_nom, _) = stretched_position(&g, &EA, a_nom, 5.0).unwrap();
            let (a, p) = compensated_alpha(&g, &EA, x, 5.0).unwrap();
            if x.abs() < 0.3 {
                assert!((p_nom[0] - x).abs() > 1e-4, "uncompensated error should be visible at 5 kg");
            }
            assert!((p[0] - x).abs() < 1e-10, "x={x}: reached {}", p[0]);
            assert!(a != a_nom);
        }
    }

    /// Where the stretched load cannot reach the target (cables of EA = 1 N, or 10 t on the
    /// prototype's cables), compensation is an error naming the target, the residual and why,
    /// not a "compensated" angle; where it can, the result is reached within 1e-12 m.
    #[test]
    fn unreachable_compensation_is_an_error() {
        let g = Hmcm::PROTOTYPE;
        let soft = CableElasticity { ea_n: 1.0 };
        let (mut refused, mut reached) = (0, 0);
        for (elastic, mass) in [(soft, 0.55), (EA, 10_000.0)] {
            for i in 0..=18 {
                let x = g.x_from_s(0.05 + 0.05 * i as f64);
                match compensated_alpha(&g, &elastic, x, mass) {
                    Ok((a, p)) => {
                        reached += 1;
                        assert!((p[0] - x).abs() < 1e-12, "x={x}: reached {}", p[0]);
                        assert!((0.0..=g.alpha_max_rad(ArcModel::Exact)).contains(&a));
                        // Independent check: the stretched position at the angle returned.
                        let (q, _) = stretched_position(&g, &elastic, a, mass).unwrap();
                        assert!((q[0] - x).abs() < 1e-12);
                    }
                    Err(e) => {
                        refused += 1;
                        eprintln!("EA {} N, {mass} kg, x = {x:.4} m: {e}", elastic.ea_n);
                        let ElasticError::NotCompensable { x_target_m, x_reached_m, residual_m, alpha_rad, why } = e
                        else {
                            panic!("x={x}: {e}");
                        };
                        assert_eq!(x_target_m, x);
                        assert!(residual_m.abs() > COMPENSATION_TOLERANCE_M);
                        assert_eq!(x_reached_m - x_target_m, residual_m);
                        let (q, _) = stretched_position(&g, &elastic, alpha_rad, mass).unwrap();
                        assert_eq!(q[0], x_reached_m);
                        let CompensationFailure::OutOfReach { max_rad, x_min_m, x_max_m } = why else {
                            panic!("x={x}: {e}");
                        };
                        assert_eq!(max_rad, g.alpha_max_rad(ArcModel::Exact));
                        assert!(x < x_min_m || x > x_max_m, "x={x}: {x_min_m} to {x_max_m}");
                        // Brute force: no angle of the range reaches the target (the sampled search's
                        // residual is within a factor 2 of the nearest).
                        let nearest = (0..=3000)
                            .filter_map(|k| stretched_position(&g, &elastic, max_rad * k as f64 / 3000.0, mass).ok())
                            .fold(f64::INFINITY, |m, (q, _)| m.min((q[0] - x).abs()));
                        assert!(nearest >= 0.5 * residual_m.abs(), "x={x}: {nearest} vs {residual_m}");
                    }
                }
            }
        }
        assert!(refused > 0 && reached > 0, "{refused} refused, {reached} reached");
    }

    #[test]
    fn scale_error_equals_circle_intersection() {
        let g = Hmcm { pulley_radius_m: 0.0, ..Hmcm::PROTOTYPE };
        for &(x, k1, k2) in &[(0.1, 1.01, 1.0), (-0.3, 0.995, 1.004), (0.3, 1.0, 1.02)] {
            let l1 = ((x + 0.5f64).powi(2) + 0.25).sqrt() * k1;
            let l2 = ((0.5 - x).powi(2) + 0.25).sqrt() * k2;
            let x_read = (l1 * l1 - l2 * l2) / 2.0; // 4c = 2
            let e = scale_error_m(&g, x, k1, k2).unwrap();
            assert!((x_read - x - e).abs() < 1e-12, "{} vs {e}", x_read - x);
        }
    }

    #[test]
    fn bad_parameters() {
        let g = Hmcm::PROTOTYPE;
        assert!(stretched_position(&g, &CableElasticity { ea_n: -1.0 }, 10.0, 0.5).is_err());
        assert!(stretched_position(&g, &EA, 10.0, f64::NAN).is_err());
        assert!(scale_error_m(&g, 0.7, 1.0, 1.0).is_err());
        assert!(accuracy_errors_m_per_n(&g, &EA, 0.9, 0.5).is_err());
    }
}
