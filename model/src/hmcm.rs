//! One horizontal moving cable mechanism (HMCM, paper §V–VI, Fig. 4–5).
//!
//! Frame (DESIGN.md §2): origin at the shaft `O`, `x` right, `z` up; idle
//! pulleys `P_b1 = (−c_d, 0)` (cable 1, to the VRD) and `P_b2 = (+c_d, 0)`
//! (cable 2, to the constant-radius drum of radius `r1`); the load at
//! `(x, −d_L)`; `l_L = c_d − x`; `α = 0` with the load under `P_b2`, `α` grows
//! clockwise and moves the load towards `P_b1`.
//!
//! Both cables run over the top of their idle pulley and down its outer side
//! to the load. `r` is the pulley radius to the cable centreline.
//!
//! # Corrections to the paper's print
//! - Eq. (17) prints the divisor `1/r`; eq. (16) shows it is `1/r1`, the CRD
//!   radius: `α = (sqrt(l_L² + d_L² − r²) − sqrt(d_L² − r²) + ε3·r) / r1`.
//! - Eq. (14)'s second line subtracts the arc on pulley 2 while its first line
//!   and eq. (16) add it; the arc grows as the load moves away from under
//!   `P_b2`, so it is added (this is what eq. (16)–(17) use).
//!
//! Derivatives come from [`Jet`] evaluation of the same formulas, so `dx/dα`,
//! `d²x/dα²`, `g'` and `g''` can never disagree with the values; the tests
//! check them against finite differences and the paper's eq. (22).

use crate::jet::Jet;
use crate::num::Num;
use thiserror::Error;

/// Whether the cable arcs on the idle pulleys are kept in the kinematics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArcModel {
    /// Arcs on the idle pulleys neglected (the paper's numerics, eq. (14) remark).
    Neglected,
    /// Arcs included (eq. (15)–(17)); the physically exact model.
    Exact,
}

/// Errors of the HMCM kinematics; each names the offending value and what is allowed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum HmcmError {
    /// A geometry parameter is out of its range.
    #[error("invalid HMCM geometry: {name} = {} ({allowed})", Num(*.value))]
    Geometry {
        /// Parameter name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// What is allowed.
        allowed: String,
    },
    /// A position outside the span between the pulleys.
    #[error(
        "x = {} m is outside the span [{}, {}] m between the idle pulleys",
        Num(*.x_m),
        Num(*.min_m),
        Num(*.max_m)
    )]
    OutsideSpan {
        /// Requested position (m).
        x_m: f64,
        /// Lowest position (m).
        min_m: f64,
        /// Highest position (m).
        max_m: f64,
    },
    /// A drum angle outside the range that the span maps to.
    #[error("alpha = {} rad is outside [0, {}] rad, the drum angles of the span", Num(*.alpha_rad), Num(*.max_rad))]
    OutsideAngleRange {
        /// Requested angle (rad).
        alpha_rad: f64,
        /// Largest angle (rad), load under `P_b1`.
        max_rad: f64,
    },
}

/// Geometry of one HMCM (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hmcm {
    /// Distance from the shaft to each idle pulley's centre (m).
    pub c_d_m: f64,
    /// Depth of the load's line below the pulley centres (m).
    pub d_l_m: f64,
    /// Idle pulley radius to the cable centreline, the paper's `r` (m).
    pub pulley_radius_m: f64,
    /// Constant-radius drum radius to the cable centreline, the paper's `r1` (m).
    pub crd_radius_m: f64,
}

/// Unit vector and tangent point of one cable at a load position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CableLine {
    /// Unit vector from the load towards the cable's tangent point on its pulley `(x, z)`.
    pub unit: [f64; 2],
    /// The tangent point on the pulley `(x, z)` (m).
    pub tangent_point_m: [f64; 2],
    /// Straight length from the load to the tangent point (m).
    pub straight_m: f64,
    /// Wrap angle on the pulley from its top to the tangent point (rad).
    pub wrap_rad: f64,
}

impl Hmcm {
    /// The paper's prototype module (§VIII): `c_d = d_L = 0.5 m`, `r = 15 mm`, `r1 = 10 mm`.
    pub const PROTOTYPE: Hmcm = Hmcm { c_d_m: 0.5, d_l_m: 0.5, pulley_radius_m: 0.015, crd_radius_m: 0.010 };

    /// Checks the geometry: all finite, `c_d > 0`, `r1 > 0`, `0 ≤ r < d_L`.
    pub fn validate(&self) -> Result<(), HmcmError> {
        let bad = |name, value, allowed: &str| Err(HmcmError::Geometry { name, value, allowed: allowed.to_string() });
        if !(self.c_d_m.is_finite() && self.c_d_m > 0.0) {
            return bad("c_d_m", self.c_d_m, "must be > 0");
        }
        if !(self.crd_radius_m.is_finite() && self.crd_radius_m > 0.0) {
            return bad("crd_radius_m", self.crd_radius_m, "must be > 0");
        }
        if !(self.pulley_radius_m.is_finite() && self.pulley_radius_m >= 0.0) {
            return bad("pulley_radius_m", self.pulley_radius_m, "must be >= 0");
        }
        if !(self.d_l_m.is_finite() && self.d_l_m > self.pulley_radius_m) {
            return bad("d_l_m", self.d_l_m, &format!("must exceed the pulley radius {} m", self.pulley_radius_m));
        }
        Ok(())
    }

    /// Span of the load's `x` (m): `[−c_d, +c_d]`.
    pub fn span_m(&self) -> (f64, f64) {
        (-self.c_d_m, self.c_d_m)
    }

    /// `s = (x + c_d) / (2 c_d)`: 0 under `P_b1`, 1 under `P_b2`.
    pub fn normalized_s(&self, x_m: f64) -> f64 {
        (x_m + self.c_d_m) / (2.0 * self.c_d_m)
    }

    /// Inverse of [`Self::normalized_s`].
    pub fn x_from_s(&self, s: f64) -> f64 {
        s * 2.0 * self.c_d_m - self.c_d_m
    }

    /// Drum angle as a function of `l_L` (eq. (16)–(17) with the `r1` correction), with
    /// its derivatives with respect to `l_L`.
    fn alpha_of_l(&self, l: Jet, arcs: ArcModel) -> Jet {
        let (d, r, r1) = (self.d_l_m, self.pulley_radius_m, self.crd_radius_m);
        let straight = (l.sq() + (d * d - r * r)).sqrt() - (d * d - r * r).sqrt();
        match arcs {
            ArcModel::Neglected => straight / r1,
            ArcModel::Exact => {
                // ε3 = π/2 − asin(r/d) − ε2 with ε2 = π/2 − asin(r/|LP_b2|) − ε1 (eq. 15).
                let eps1 = (l / d).atan();
                let lp = (l.sq() + d * d).sqrt();
                let eps3 = eps1 + (r / lp).asin() - (r / d).asin();
                (straight + eps3 * r) / r1
            }
        }
    }

    /// Inverse kinematics `α = f(x)` with `dα/dx` and `d²α/dx²`.
    pub fn inverse_kinematics(&self, x_m: f64, arcs: ArcModel) -> Result<Jet, HmcmError> {
        self.check_x(x_m)?;
        let l = self.c_d_m - x_m;
        // dl/dx = −1.
        let a = self.alpha_of_l(Jet::variable(l), arcs);
        Ok(Jet { v: a.v, d1: -a.d1, d2: a.d2 })
    }

    /// Largest drum angle of the span, the load under `P_b1` (rad).
    pub fn alpha_max_rad(&self, arcs: ArcModel) -> f64 {
        self.alpha_of_l(Jet::constant(2.0 * self.c_d_m), arcs).v
    }

    /// `l_L(α)` with derivatives in `α`: a safeguarded Newton solve of eq. (17)
    /// on `[0, 2 c_d]` (the map is strictly increasing).
    pub fn l_of_alpha(&self, alpha_rad: f64, arcs: ArcModel) -> Result<Jet, HmcmError> {
        let max = self.alpha_max_rad(arcs);
        if !(alpha_rad.is_finite() && (-1e-12..=max + 1e-12).contains(&alpha_rad)) {
            return Err(HmcmError::OutsideAngleRange { alpha_rad, max_rad: max });
        }
        let (mut lo, mut hi) = (0.0, 2.0 * self.c_d_m);
        // Start from the straight-segment closed form, which ignores only the arc term.
        let (d, r, r1) = (self.d_l_m, self.pulley_radius_m, self.crd_radius_m);
        let base = (d * d - r * r).sqrt();
        let mut l = (((r1 * alpha_rad + base).powi(2) - base * base).max(0.0)).sqrt().clamp(lo, hi);
        for _ in 0..100 {
            let f = self.alpha_of_l(Jet::variable(l), arcs);
            let resid = f.v - alpha_rad;
            if resid > 0.0 {
                hi = l;
            } else {
                lo = l;
            }
            if resid.abs() <= 1e-13 * (1.0 + alpha_rad.abs()) {
                break;
            }
            let mut next = l - resid / f.d1;
            if !(next > lo && next < hi && next.is_finite()) {
                next = 0.5 * (lo + hi);
            }
            if (next - l).abs() < 1e-16 {
                break;
            }
            l = next;
        }
        Ok(self.alpha_of_l(Jet::variable(l), arcs).inverse(l))
    }

    /// Forward kinematics `x = f⁻¹(α)` with `dx/dα` and `d²x/dα²`.
    pub fn forward_kinematics(&self, alpha_rad: f64, arcs: ArcModel) -> Result<Jet, HmcmError> {
        let l = self.l_of_alpha(alpha_rad, arcs)?;
        Ok(self.c_d_m - l)
    }

    fn check_x(&self, x_m: f64) -> Result<(), HmcmError> {
        let (min_m, max_m) = self.span_m();
        if !(x_m.is_finite() && x_m >= min_m - 1e-12 && x_m <= max_m + 1e-12) {
            return Err(HmcmError::OutsideSpan { x_m, min_m, max_m });
        }
        Ok(())
    }

    /// Cable-1 length beyond a fixed point on pulley 1 (its top), as a function of `l_L`:
    /// straight part plus, with exact arcs, the wrapped arc from the top.
    fn cable1_beyond_top(&self, l: Jet, arcs: ArcModel) -> Jet {
        let (c, d, r) = (self.c_d_m, self.d_l_m, self.pulley_radius_m);
        let h = 2.0 * c - l; // horizontal distance from P_b1 to the load
        let straight = (h.sq() + (d * d - r * r)).sqrt();
        match arcs {
            ArcModel::Neglected => straight,
            ArcModel::Exact => {
                let wrap = (h / d).atan() + (r / (h.sq() + d * d).sqrt()).asin();
                straight + wrap * r
            }
        }
    }

    /// The wound-cable law `g(α)` of the HMCM (eq. (10)–(14)): the cable length that
    /// the VRD must wind in from `α = 0` so that the load stays on `z = −d_L`, with
    /// `g'(α)` (the VRD's lever arm) and `g''(α)`. With [`ArcModel::Neglected`] both
    /// the kinematics `l_L(α)` and the cable-1 length ignore the pulley arcs, as the
    /// paper's numerics do.
    pub fn wound_cable(&self, alpha_rad: f64, arcs: ArcModel) -> Result<Jet, HmcmError> {
        let l = self.l_of_alpha(alpha_rad, arcs)?;
        let at = |l: Jet| self.cable1_beyond_top(l, arcs);
        let g_of_l = at(Jet::constant(0.0)) - at(Jet::variable(l.v));
        Ok(g_of_l.compose(l))
    }

    /// Transmission ratios of eq. (19): `(τ_α,θ2, τ_α,θ1, τ_α,x)`: idle pulley 2,
    /// idle pulley 1 (`g'(α)/r`, equal to eq. (22)) and the load (`dx/dα`, m/rad).
    /// The pulley ratios are `NaN`-free only for `r > 0`; with a point-like pulley they are infinite.
    pub fn transmission_ratios(&self, alpha_rad: f64) -> Result<TransmissionRatios, HmcmError> {
        let r = self.pulley_radius_m;
        let x = self.forward_kinematics(alpha_rad, ArcModel::Exact)?;
        let g = self.wound_cable(alpha_rad, ArcModel::Exact)?;
        Ok(TransmissionRatios { pulley2: self.crd_radius_m / r, pulley1: g.d1 / r, load_m_per_rad: x.d1 })
    }

    /// Reduced inertia on the drum shaft, eq. (18) (kg·m²):
    /// `I = I_VRD + I_P τ_θ2² + I_P τ_θ1² + m τ_x²`.
    pub fn reduced_inertia(
        &self,
        alpha_rad: f64,
        drum_inertia_kg_m2: f64,
        pulley_inertia_kg_m2: f64,
        load_mass_kg: f64,
    ) -> Result<f64, HmcmError> {
        let t = self.transmission_ratios(alpha_rad)?;
        Ok(drum_inertia_kg_m2
            + pulley_inertia_kg_m2 * (t.pulley2.powi(2) + t.pulley1.powi(2))
            + load_mass_kg * t.load_m_per_rad.powi(2))
    }

    /// Geometry of cable `i` (1 or 2) from a load at `load = (x, z)` to its pulley:
    /// tangent on the pulley's outer side (DESIGN.md §2; point-like when `r = 0`).
    pub fn cable_line(&self, cable: Cable, load: [f64; 2]) -> CableLine {
        let r = self.pulley_radius_m;
        let (cx, side) = match cable {
            Cable::One => (-self.c_d_m, -1.0),
            Cable::Two => (self.c_d_m, 1.0),
        };
        let (dx, dz) = (load[0] - cx, load[1]);
        let dist = dx.hypot(dz);
        let phi = dz.atan2(dx);
        let off = (r / dist).clamp(-1.0, 1.0).acos();
        // Outer side: rotate from the load's direction towards the outside.
        let ang = phi + side * off;
        let tp = [cx + r * ang.cos(), r * ang.sin()];
        let (ux, uz) = (tp[0] - load[0], tp[1] - load[1]);
        let straight = ux.hypot(uz);
        // Wrap from the top (angle π/2) over the outer side down to the tangent point.
        let wrap = match cable {
            Cable::Two => std::f64::consts::FRAC_PI_2 - ang,
            Cable::One => ang - std::f64::consts::FRAC_PI_2,
        };
        let wrap = wrap.rem_euclid(std::f64::consts::TAU);
        CableLine { unit: [ux / straight, uz / straight], tangent_point_m: tp, straight_m: straight, wrap_rad: wrap }
    }
}

/// The two cables of an HMCM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Cable {
    /// Cable 1: over `P_b1` (left) to the VRD.
    One,
    /// Cable 2: over `P_b2` (right) to the constant-radius drum.
    Two,
}

/// Transmission ratios of eq. (19).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransmissionRatios {
    /// `τ_α,θ2 = r1 / r`: idle pulley 2 per drum radian.
    pub pulley2: f64,
    /// `τ_α,θ1 = g'(α) / r`: idle pulley 1 per drum radian (eq. (22)).
    pub pulley1: f64,
    /// `τ_α,x = dx/dα` (m/rad).
    pub load_m_per_rad: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: Hmcm = Hmcm::PROTOTYPE;

    #[test]
    fn prototype_alpha_range_is_about_63_5_rad() {
        let max = P.alpha_max_rad(ArcModel::Exact);
        assert!((max - 63.45).abs() < 0.05, "alpha_max = {max}");
        assert!(P.inverse_kinematics(P.c_d_m, ArcModel::Exact).unwrap().v.abs() < 1e-12);
        // Hand computation of eq. (17) at l_L = 1 m.
        let (d, r, r1): (f64, f64, f64) = (0.5, 0.015, 0.01);
        let lp = (1.0f64 + d * d).sqrt();
        let eps3 = (1.0f64 / d).atan() + (r / lp).asin() - (r / d).asin();
        let by_hand = ((1.0 + d * d - r * r).sqrt() - (d * d - r * r).sqrt() + eps3 * r) / r1;
        assert!((max - by_hand).abs() < 1e-12);
    }

    #[test]
    fn forward_inverts_inverse() {
        for arcs in [ArcModel::Exact, ArcModel::Neglected] {
            for i in 0..=200 {
                let x = -0.5 + i as f64 * 0.005;
                let a = P.inverse_kinematics(x, arcs).unwrap().v;
                let back = P.forward_kinematics(a, arcs).unwrap().v;
                assert!((back - x).abs() < 1e-11, "x={x} a={a} back={back}");
            }
        }
    }

    #[test]
    fn fk_derivatives_match_finite_differences() {
        let h = 1e-4;
        for &a in &[0.5, 3.0, 20.0, 40.0, 60.0] {
            let j = P.forward_kinematics(a, ArcModel::Exact).unwrap();
            let f = |a| P.forward_kinematics(a, ArcModel::Exact).unwrap().v;
            let d1 = (f(a + h) - f(a - h)) / (2.0 * h);
            let d2 = (f(a + h) - 2.0 * f(a) + f(a - h)) / (h * h);
            assert!((j.d1 - d1).abs() < 1e-9 * (1.0 + d1.abs()), "a={a}: {} vs {d1}", j.d1);
            assert!((j.d2 - d2).abs() < 1e-5 * (1.0 + d2.abs()), "a={a}: {} vs {d2}", j.d2);
            // dx/dα is negative: α grows towards P_b1.
            assert!(j.d1 < 0.0);
        }
    }

    #[test]
    fn wound_cable_derivatives_match_finite_differences() {
        let h = 1e-4;
        for arcs in [ArcModel::Exact, ArcModel::Neglected] {
            for &a in &[1.0, 10.0, 30.0, 55.0] {
                let j = P.wound_cable(a, arcs).unwrap();
                let f = |a| P.wound_cable(a, arcs).unwrap().v;
                let d1 = (f(a + h) - f(a - h)) / (2.0 * h);
                let d2 = (f(a + h) - 2.0 * f(a) + f(a - h)) / (h * h);
                assert!((j.d1 - d1).abs() < 1e-9, "{arcs:?} a={a}: {} vs {d1}", j.d1);
                assert!((j.d2 - d2).abs() < 1e-6, "{arcs:?} a={a}: {} vs {d2}", j.d2);
            }
        }
    }

    /// Independent check of the wound-cable law: build the cable-1 length from the
    /// tangent geometry of [`Hmcm::cable_line`] (no eq. (10)–(14)) and difference it.
    #[test]
    fn wound_cable_matches_tangent_geometry() {
        for &a in &[2.0, 15.0, 35.0, 60.0] {
            let x = P.forward_kinematics(a, ArcModel::Exact).unwrap().v;
            let len = |x: f64| {
                let c = P.cable_line(Cable::One, [x, -P.d_l_m]);
                c.straight_m + P.pulley_radius_m * c.wrap_rad
            };
            let g = len(P.c_d_m) - len(x);
            let model = P.wound_cable(a, ArcModel::Exact).unwrap().v;
            assert!((g - model).abs() < 1e-12, "a={a}: {g} vs {model}");
            // The CRD side the same way: cable 2 released = r1·α.
            let len2 = |x: f64| {
                let c = P.cable_line(Cable::Two, [x, -P.d_l_m]);
                c.straight_m + P.pulley_radius_m * c.wrap_rad
            };
            let released = len2(x) - len2(P.c_d_m);
            assert!((released - P.crd_radius_m * a).abs() < 1e-12, "a={a}: {released}");
        }
    }

    #[test]
    fn pulley1_ratio_equals_paper_eq22() {
        // eq. (22): τ_α,θ1 = (r1/r) f'(−x)/f'(x).
        for &a in &[5.0, 20.0, 31.0, 50.0] {
            let t = P.transmission_ratios(a).unwrap();
            let x = P.forward_kinematics(a, ArcModel::Exact).unwrap().v;
            let fp = |x| P.inverse_kinematics(x, ArcModel::Exact).unwrap().d1;
            let eq22 = P.crd_radius_m / P.pulley_radius_m * fp(-x) / fp(x);
            assert!((t.pulley1 - eq22).abs() < 1e-9 * eq22.abs(), "{} vs {eq22}", t.pulley1);
        }
    }

    #[test]
    fn arc_models_differ_by_millimetres() {
        let mut worst: f64 = 0.0;
        for i in 1..100 {
            let x = P.x_from_s(0.15 + 0.7 * i as f64 / 100.0);
            let ae = P.inverse_kinematics(x, ArcModel::Exact).unwrap().v;
            let an = P.inverse_kinematics(x, ArcModel::Neglected).unwrap().v;
            let ge = P.wound_cable(ae, ArcModel::Exact).unwrap().v;
            let gn = P.wound_cable(an, ArcModel::Neglected).unwrap().v;
            worst = worst.max((ge - gn).abs());
        }
        assert!(worst > 1e-4 && worst < 0.05, "worst = {worst}");
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(matches!(P.inverse_kinematics(0.6, ArcModel::Exact), Err(HmcmError::OutsideSpan { .. })));
        assert!(P.inverse_kinematics(f64::NAN, ArcModel::Exact).is_err());
        assert!(P.forward_kinematics(-1.0, ArcModel::Exact).is_err());
        assert!(P.forward_kinematics(100.0, ArcModel::Exact).is_err());
        let bad = Hmcm { pulley_radius_m: -0.01, ..P };
        assert!(bad.validate().is_err());
        let bad = Hmcm { d_l_m: 0.01, ..P };
        assert!(bad.validate().is_err());
    }
}
