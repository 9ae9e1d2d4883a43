//! Fast evaluation of one module's geometry for the integrator: the wound-cable law `g(α)`
//! tabulated once as a quintic Hermite spline (values, `g'` and `g''` at the nodes from the
//! exact [`Hmcm::wound_cable`]), and the tangent geometry of a cable at a load point with
//! one `atan2` and two square roots (the same construction as [`Hmcm::cable_line`], which
//! the tests compare it with).
//!
//! The spline is C², so the drum's lever arm `g'` is exactly the derivative of the
//! tabulated `g` the cable lengths use: the cable forces and torques stay the gradient of
//! one elastic potential, which is what keeps the energy of the simulation conserved.

use super::params::PlantError;
use crate::hmcm::{ArcModel, Hmcm};
use std::f64::consts::FRAC_PI_2;

/// Intervals of the spline over the tabulated range.
const INTERVALS: usize = 1024;

/// The tabulated wound-cable law of one module, and its cable constants.
#[derive(Debug, Clone)]
pub(crate) struct ModuleTable {
    /// The geometry.
    pub hmcm: Hmcm,
    /// `"hmcm12"` or `"hmcm3"`, for errors.
    pub name: &'static str,
    /// Lowest tabulated drum angle (rad).
    pub alpha_lo_rad: f64,
    /// Highest tabulated drum angle (rad).
    pub alpha_hi_rad: f64,
    /// Branch point of `l_L(α)` beyond the `P_b2` end (rad), and the tabulation variable's start.
    alpha_star_rad: f64,
    u_lo: f64,
    inv_h: f64,
    /// Polynomial coefficients of `g` on each interval in the local variable `t ∈ [0, 1]`.
    coef: Vec<[f64; 6]>,
    /// Cable-1 length beyond the top of pulley 1 with the load at `α = 0` (m).
    pub s1_at_zero_m: f64,
    /// Cable-2 length beyond the top of pulley 2 with the load at `α = 0` (m).
    pub s2_at_zero_m: f64,
}

/// `g`, `g'`, `g''` at one drum angle (m, m/rad, m/rad²).
#[derive(Debug, Clone, Copy)]
pub(crate) struct GJet {
    pub g: f64,
    pub d1: f64,
    pub d2: f64,
}

/// Tangent geometry of one cable at an in-plane load point.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CableGeo {
    /// Cable length beyond the pulley's top: straight part + wrapped arc (m).
    pub length_m: f64,
    /// Unit vector from the load towards the tangent point, in the module plane `(x, z)`.
    pub unit: [f64; 2],
    /// The straight part's length (m).
    pub straight_m: f64,
    /// The tangent point's `x` in the module frame (m).
    pub tangent_x_m: f64,
}

impl ModuleTable {
    /// Tabulates `g` of `hmcm` over the drum angles of `|x| ≤ x_limit_m`.
    ///
    /// The load distance `l_L(α)` has a square-root branch point just beyond the `P_b2`
    /// end of the span (where `dα/dl_L = 0`, at `l_L ≈ −r`), so `g` is tabulated in
    /// `u = √(α − α*)`, in which it is smooth up to the end.
    pub fn new(hmcm: &Hmcm, x_limit_m: f64, module: &'static str) -> Result<Self, PlantError> {
        let err = |alpha_rad: f64, detail: String| PlantError::NoEquilibrium { module, alpha_rad, detail };
        let a_lo = hmcm.inverse_kinematics(x_limit_m, ArcModel::Exact).map_err(|e| err(0.0, e.to_string()))?.v;
        let a_hi = hmcm.inverse_kinematics(-x_limit_m, ArcModel::Exact).map_err(|e| err(0.0, e.to_string()))?.v;
        let a_star = branch_point_rad(hmcm);
        let (u_lo, u_hi) = ((a_lo - a_star).sqrt(), (a_hi - a_star).sqrt());
        let h = (u_hi - u_lo) / INTERVALS as f64;
        let mut nodes = Vec::with_capacity(INTERVALS + 1);
        for i in 0..=INTERVALS {
            let u = if i == INTERVALS { u_hi } else { u_lo + h * i as f64 };
            let a = (a_star + u * u).clamp(a_lo, a_hi);
            let g = hmcm.wound_cable(a, ArcModel::Exact).map_err(|e| err(a, e.to_string()))?;
            // g(α(u)) and its u-derivatives.
            nodes.push([g.v, 2.0 * u * g.d1, 2.0 * g.d1 + 4.0 * u * u * g.d2]);
        }
        let coef = nodes
            .windows(2)
            .map(|w| {
                let (y0, v0, a0) = (w[0][0], h * w[0][1], h * h * w[0][2]);
                let (y1, v1, a1) = (w[1][0], h * w[1][1], h * h * w[1][2]);
                [
                    y0,
                    v0,
                    0.5 * a0,
                    -10.0 * y0 - 6.0 * v0 - 1.5 * a0 + 0.5 * a1 - 4.0 * v1 + 10.0 * y1,
                    15.0 * y0 + 8.0 * v0 + 1.5 * a0 - a1 + 7.0 * v1 - 15.0 * y1,
                    -6.0 * y0 - 3.0 * v0 - 0.5 * a0 + 0.5 * a1 - 3.0 * v1 + 6.0 * y1,
                ]
            })
            .collect();
        let load0 = [hmcm.c_d_m, -hmcm.d_l_m];
        let s1 = cable_geo(hmcm, 1, load0).length_m;
        let s2 = cable_geo(hmcm, 2, load0).length_m;
        Ok(Self {
            hmcm: *hmcm,
            name: module,
            alpha_lo_rad: a_lo,
            alpha_hi_rad: a_hi,
            alpha_star_rad: a_star,
            u_lo,
            inv_h: 1.0 / h,
            coef,
            s1_at_zero_m: s1,
            s2_at_zero_m: s2,
        })
    }

    /// `g`, `g'`, `g''` at `alpha_rad` (clamped to the tabulated range; callers check the range).
    #[inline]
    pub fn g(&self, alpha_rad: f64) -> GJet {
        let u = (alpha_rad - self.alpha_star_rad).max(1e-300).sqrt();
        let x = (u - self.u_lo) * self.inv_h;
        let i = (x.max(0.0) as usize).min(INTERVALS - 1);
        let t = x - i as f64;
        let c = &self.coef[i];
        let v = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
        let d1 = (c[1] + t * (2.0 * c[2] + t * (3.0 * c[3] + t * (4.0 * c[4] + t * 5.0 * c[5])))) * self.inv_h;
        let d2 = (2.0 * c[2] + t * (6.0 * c[3] + t * (12.0 * c[4] + t * 20.0 * c[5]))) * self.inv_h * self.inv_h;
        // Back from u to α: dα = 2u du.
        let inv_2u = 0.5 / u;
        let g1 = d1 * inv_2u;
        GJet { g: v, d1: g1, d2: (d2 - 2.0 * g1) * inv_2u * inv_2u }
    }

    /// Whether `alpha_rad` lies in the tabulated range.
    #[inline]
    pub fn contains(&self, alpha_rad: f64) -> bool {
        alpha_rad >= self.alpha_lo_rad && alpha_rad <= self.alpha_hi_rad
    }

    /// The spline's node spacing in `u = √(α − α*)` (√rad).
    #[cfg(test)]
    pub fn spacing(&self) -> f64 {
        1.0 / self.inv_h
    }
}

/// The drum angle `α*` where `dα/dl_L = 0` just beyond the `P_b2` end (`l_L < 0`), from
/// eq. (16)–(17) continued to negative `l_L`; `α(l_L) ≈ α* + a (l_L − l*)²` there. For a
/// point pulley (`r = 0`) it is the span end itself, `α* = 0`.
fn branch_point_rad(h: &Hmcm) -> f64 {
    let (d, r, r1) = (h.d_l_m, h.pulley_radius_m, h.crd_radius_m);
    let alpha = |l: f64| {
        let q = l * l + d * d;
        ((q - r * r).sqrt() - (d * d - r * r).sqrt() + r * ((l / d).atan() + (r / q.sqrt()).asin() - (r / d).asin()))
            / r1
    };
    let slope = |l: f64| {
        let q = l * l + d * d;
        let s = (q - r * r).sqrt();
        l / s + r * (d / q - r * l / (q * s))
    };
    // slope(0) = r/d ≥ 0, slope(−d/2) < 0: bisect.
    let (mut lo, mut hi) = (-0.5 * d, 0.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if slope(mid) > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    alpha(0.5 * (lo + hi)).min(0.0)
}

/// `atan2(y, x)` (rad) in pure arithmetic, about twice as fast as libm's here: octant
/// reduction to `z ∈ [0, 1]`, then `atan z = π/6 + atan((√3 z − 1)/(√3 + z))` above
/// `tan(π/12)`, and the odd Taylor series to `z¹⁷` on `|z| ≤ tan(π/12)` (truncation below
/// 1e-12 rad, i.e. 1.5e-14 m of cable on a 15 mm pulley). Same result on every platform (no libm).
#[inline]
pub(crate) fn atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_6, PI};
    const SQRT3: f64 = 1.732_050_807_568_877_2;
    const TAN_PI_12: f64 = 0.267_949_192_431_122_7;
    let (ax, ay) = (x.abs(), y.abs());
    let (num, den, swap) = if ay <= ax { (ay, ax, false) } else { (ax, ay, true) };
    if den == 0.0 {
        return 0.0;
    }
    let (w, base) =
        if num <= TAN_PI_12 * den { (num / den, 0.0) } else { ((SQRT3 * num - den) / (SQRT3 * den + num), FRAC_PI_6) };
    // atan w = w (1 − w²/3 + w⁴/5 − … + w¹⁶/17), Estrin's scheme in w² (short dependency chains).
    let w2 = w * w;
    let w4 = w2 * w2;
    let w8 = w4 * w4;
    let q0 = 1.0 - w2 * (1.0 / 3.0);
    let q1 = 1.0 / 5.0 - w2 * (1.0 / 7.0);
    let q2 = 1.0 / 9.0 - w2 * (1.0 / 11.0);
    let q3 = 1.0 / 13.0 - w2 * (1.0 / 15.0);
    let p = (q0 + w4 * q1) + w8 * ((q2 + w4 * q3) + w8 * (1.0 / 17.0));
    let mut a = base + w * p;
    if swap {
        a = FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    if y < 0.0 {
        -a
    } else {
        a
    }
}

/// Tangent geometry of cable `cable` (1 or 2) of `hmcm` at the in-plane load point `p = (x, z)`
/// (module frame), over the outer side of its pulley. Cheap form of [`Hmcm::cable_line`].
#[inline]
pub(crate) fn cable_geo(hmcm: &Hmcm, cable: u8, p: [f64; 2]) -> CableGeo {
    let r = hmcm.pulley_radius_m;
    let (cx, side) = if cable == 1 { (-hmcm.c_d_m, -1.0) } else { (hmcm.c_d_m, 1.0) };
    let (dx, dz) = (p[0] - cx, p[1]);
    let d2 = dx * dx + dz * dz;
    let t = (d2 - r * r).max(0.0).sqrt();
    // One division for both 1/D² and 1/t.
    let inv = 1.0 / (d2 * t);
    let inv_d2 = inv * t;
    // Unit normal of the pulley at the tangent point: the load's direction turned outwards
    // by acos(r/D), written without trigonometry.
    let nx = (dx * r - side * dz * t) * inv_d2;
    let nz = (dz * r + side * dx * t) * inv_d2;
    // Wrap from the pulley's top over its outer side to the tangent point.
    let wrap = if cable == 1 { atan2(-nx, nz) } else { atan2(nx, nz) };
    let wrap = if wrap < -FRAC_PI_2 { wrap + std::f64::consts::TAU } else { wrap };
    let (tx, tz) = (cx + r * nx, r * nz);
    let inv_t = inv * d2;
    CableGeo {
        length_m: t + r * wrap,
        unit: [(tx - p[0]) * inv_t, (tz - p[1]) * inv_t],
        straight_m: t,
        tangent_x_m: tx,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hmcm::Cable;

    const P: Hmcm = Hmcm::PROTOTYPE;

    /// The table against the exact wound-cable law at points between the nodes.
    #[test]
    fn table_matches_exact_wound_cable_law() {
        let t = ModuleTable::new(&P, 0.48, "hmcm3").unwrap();
        let (mut e0, mut e1, mut e2) = (0.0f64, 0.0f64, 0.0f64);
        let n = 3001;
        for k in 0..n {
            let a = t.alpha_lo_rad + (t.alpha_hi_rad - t.alpha_lo_rad) * (k as f64 + 0.37) / n as f64;
            let exact = P.wound_cable(a, ArcModel::Exact).unwrap();
            let tab = t.g(a);
            e0 = e0.max((tab.g - exact.v).abs());
            e1 = e1.max((tab.d1 - exact.d1).abs());
            e2 = e2.max((tab.d2 - exact.d2).abs());
        }
        eprintln!("table spacing {} √rad: |Δg| {e0:e} m, |Δg'| {e1:e} m/rad, |Δg''| {e2:e} m/rad²", t.spacing());
        assert!(e0 < 1e-12, "{e0}");
        assert!(e1 < 1e-10, "{e1}");
        assert!(e2 < 1e-6, "{e2}");
        // The spline's derivative is its own: a finite difference of the table gives g'.
        let a = 20.123;
        let h = 1e-5;
        let fd = (t.g(a + h).g - t.g(a - h).g) / (2.0 * h);
        assert!((fd - t.g(a).d1).abs() < 1e-9);
    }

    #[test]
    fn fast_atan2_matches_libm() {
        let mut worst: f64 = 0.0;
        let n = 20_000;
        for i in 0..n {
            let th = -3.2 + 6.4 * i as f64 / n as f64;
            for r in [1e-3, 0.7, 1.0, 35.0] {
                let (y, x) = (r * th.sin(), r * th.cos());
                worst = worst.max((atan2(y, x) - y.atan2(x)).abs());
            }
        }
        for (y, x) in [(0.0, 1.0), (1.0, 0.0), (0.0, -1.0), (-1.0, 0.0), (1e-300, 1.0), (1.0, 1.0), (-2.0, -2.0)] {
            worst = worst.max((atan2(y, x) - f64::atan2(y, x)).abs());
        }
        eprintln!("largest |atan2 − libm| {worst:e} rad");
        assert!(worst < 1e-12, "{worst}");
    }

    #[test]
    fn cable_geometry_matches_hmcm_cable_line() {
        for &(x, z) in &[(0.3, -0.5), (-0.44, -0.52), (0.0, -0.3), (0.47, -0.499), (-0.2, -0.8)] {
            for (c, id) in [(Cable::One, 1u8), (Cable::Two, 2u8)] {
                let a = P.cable_line(c, [x, z]);
                let b = cable_geo(&P, id, [x, z]);
                let len = a.straight_m + P.pulley_radius_m * a.wrap_rad;
                assert!((len - b.length_m).abs() < 1e-14, "({x},{z}) {id}: {len} vs {}", b.length_m);
                assert!((a.unit[0] - b.unit[0]).abs() < 1e-14 && (a.unit[1] - b.unit[1]).abs() < 1e-14);
                assert!((a.tangent_point_m[0] - b.tangent_x_m).abs() < 1e-14);
                assert!((a.straight_m - b.straight_m).abs() < 1e-14);
            }
        }
    }

    /// The unstretched lengths `S1(0) − g(α)` and `S2(0) + r1 α` equal the geometric lengths
    /// at the nominal position `x(α)`: zero stretch on the nominal line.
    #[test]
    fn nominal_position_has_zero_stretch() {
        let t = ModuleTable::new(&P, 0.48, "hmcm3").unwrap();
        for &a in &[t.alpha_lo_rad, 3.0, 17.5, 40.0, 61.0] {
            let x = P.forward_kinematics(a, ArcModel::Exact).unwrap().v;
            let p = [x, -P.d_l_m];
            let s1 = cable_geo(&P, 1, p).length_m - (t.s1_at_zero_m - t.g(a).g);
            let s2 = cable_geo(&P, 2, p).length_m - (t.s2_at_zero_m + P.crd_radius_m * a);
            assert!(s1.abs() < 1e-12 && s2.abs() < 1e-12, "a={a}: {s1} {s2}");
        }
    }

    /// The derivative of the cable length with respect to the load point is minus the unit vector.
    #[test]
    fn length_gradient_is_minus_unit() {
        let h = 1e-6;
        for &(x, z) in &[(0.3, -0.5), (-0.2, -0.51)] {
            for id in [1u8, 2] {
                let g = cable_geo(&P, id, [x, z]);
                let dx = (cable_geo(&P, id, [x + h, z]).length_m - cable_geo(&P, id, [x - h, z]).length_m) / (2.0 * h);
                let dz = (cable_geo(&P, id, [x, z + h]).length_m - cable_geo(&P, id, [x, z - h]).length_m) / (2.0 * h);
                assert!((dx + g.unit[0]).abs() < 1e-8 && (dz + g.unit[1]).abs() < 1e-8);
            }
        }
    }
}
