//! Variable-radius drum (VRD): profile synthesis from a wound-cable law, and the
//! direct kinematics (paper eq. 5) of any given drum profile.
//!
//! # Geometry and conventions
//!
//! One HMCM, inertial frame: the drum axis at `O = (0, 0)`, `x` to the right, `z` up
//! (written `(x, y)` in the code). The idle pulley `P_b1` has its centre at `(−c, 0)`,
//! `c = c_d > 0`. The cable *centreline* wraps the pulley on a circle of radius `r ≥ 0`
//! (groove radius plus half the cable thickness; `r = 0` is the paper's point-like
//! pulley). The cable has half-thickness `f ≥ 0`: the drum *surface* is the centreline
//! curve offset inwards by `f`. The drum turns clockwise by `α` (`α` growing winds cable).
//! The cable leaves the top of the drum towards the left, runs to the top of the pulley
//! (open belt), wraps the pulley counter-clockwise and goes down to the load.
//!
//! The drum frame coincides with the inertial frame at `α = 0`; a drum-fixed point with
//! drum coordinates `q` is at inertial `R(−α)·q`, `R(θ)` the counter-clockwise rotation.
//!
//! The law `g(α)` is the cable length wound in (taken from the load side) as the drum
//! turns, given as a closure returning a [`Jet`] (`g`, `g'`, `g''` at `α`, in m, m/rad,
//! m/rad²).
//!
//! # Synthesis (envelope of the cable lines)
//!
//! - Lever arm of the cable centreline about `O`: `h = g'(α)` (virtual work).
//! - Inertial unit normal of the cable line, from `O` towards the line,
//!   `N = (cos ν, sin ν)`, tangent to the pulley with the pulley centre on the drum's
//!   side: `P_b1·N = h − r`, so `cos ν = (r − h)/c`, `ν ∈ (0, π)`,
//!   `c·sin ν = sqrt(c² − (r − h)²)`, `ν' = g''/(c·sin ν)`.
//! - In the drum frame the line is `q·n(ψ) = h`, `n = (cos ψ, sin ψ)`, `ψ = ν + α`,
//!   tangent `t = (−sin ψ, cos ψ)` (pointing along the free cable, towards the pulley).
//! - Centreline contact point `Q = h·n + q_t·t`, `q_t = h'/ψ' = g''/(1 + ν')`.
//! - Drum surface point `S = Q − f·n`; its polar coordinates `(ρ, β)` are the paper's
//!   `ρ(β_r)`, with `β = ψ + atan2(q_t, h − f)` unwrapped (continuous over many turns).
//! - Free length from `Q` to the pulley tangent point `D` (`D = P_b1 + r·N` inertial):
//!   `l_t = c·sin ν − q_t`. For `r = f = 0` this is the paper's `l_t = c_d sinγ/(1 − dγ/dα)`.
//! - Winding rate along the centreline `ds/dα = h·ψ' + q_t'`, centreline radius of
//!   curvature `ρ_c = (ds/dα)/ψ'`. `q_t'` needs `g'''`, which the law does not provide:
//!   it is taken by a fourth-order central finite difference of `g''` (step
//!   [`THIRD_DERIVATIVE_STEP_RAD`]; one-sided near the edge of the law's domain). Only
//!   `ds/dα`, `ρ_c` and their feasibility checks use it; the profile points do not.
//! - Length identity (the round trip checks it): `g(α) − g(α0)` = wound centreline arc
//!   length from `α0` to `α` + `l_t(α) − l_t(α0)` − `r·(ν(α) − ν(α0))`, because
//!   `g' = h·ψ' + q_t' + ((r − h)·ν' − q_t') − r·ν' = h`.
//!
//! Feasibility at `α` ([`Infeasibility`]): finite `g'`, `g''`, `g'''`; `|h − r| < c`;
//! `ψ' > 0`; `l_t > 0`; `ds/dα > 0`; `ρ_c > f`; `h − f > 0` (so `|S| > 0` and `β`
//! increases with `α`). Crossing of successive turns in the plane is *not* a defect: the
//! real drum is a helical cone (paper §VIII, see `drum_export`).
//!
//! # Corrections to the paper (its print, Appendix A/B and eq. 8)
//!
//! - **Appendix B is wrong about the pulley radius.** It claims that with a pulley radius
//!   `r` and cable half-thickness `f`, eqs. (8) and (9) are unchanged, i.e.
//!   `c_d·cos γ = g'`. But the lever arm of the cable centreline is `g'` whatever `r` and
//!   `f` are (virtual work: torque = tension × lever arm = tension × dg/dα), and the line
//!   tangent to a pulley of radius `r` at distance `g'` from `O` has `c_d·cos γ = g' − r`
//!   (here: `cos ν = (r − g')/c`, `ν = π − γ`). Keeping (9) puts the cable line at
//!   `g' + r` from the axis, a lever-arm error of `r` (15 mm on the prototype, on a drum
//!   of 3–30 mm radius). This module uses the corrected relation; the cable thickness
//!   enters only through the inward offset `S = Q − f·n` of the surface.
//! - Eq. (34) offsets the cable thickness at the angle `γ + α`; the offset is along the
//!   same line normal as the pulley radius (here `−f·n`).
//! - Below (31) the print has `c_d·sin γ = sqrt(c_d² + l_a²)`; it is `sqrt(c_d² − l_a²)`.
//! - Printed eq. (8) is garbled; from (7) and (32), `l_t = c_d·sin γ/(1 − dγ/dα)` with
//!   `dγ/dα = −g''/sqrt(c_d² − g'²)`.
//!
//! # Direct kinematics
//!
//! [`direct_kinematics`] takes only samples `(β_i, ρ_i)` of the drum surface and the
//! geometry; it does not use any synthesis formula. It interpolates `ρ(β)` with a
//! not-a-knot C² cubic spline, offsets the surface outwards by `f` to the centreline,
//! finds for each `α` the contact where the centreline's tangent line is tangent to the
//! pulley circle (a scalar root solve in `β`, bracketed and refined with Brent's method,
//! tracking the previous contact), and sums the changes of the wound arc length
//! (Gauss–Legendre quadrature per spline interval), the free length and the pulley arc.

#![warn(missing_docs)]
// `!(x > 0.0)` is deliberate throughout: it rejects NaN together with the failing values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::jet::Jet;
use std::f64::consts::{FRAC_PI_2, PI};

/// Step (rad) of the finite difference of `g''` that estimates `g'''`.
pub const THIRD_DERIVATIVE_STEP_RAD: f64 = 1e-3;

/// Number of `α` values (uniform over the range, both ends included) at which
/// [`round_trip`] compares the direct kinematics with the law.
pub const ROUND_TRIP_CHECKS: usize = 500;

/// Geometry of one VRD and its idle pulley `P_b1`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DrumGeometry {
    /// Distance `c_d` (m) from the drum axis `O` to the idle pulley centre `P_b1 = (−c_d, 0)`; > 0.
    pub c_d_m: f64,
    /// Radius `r` (m) of the circle on which the cable *centreline* wraps the idle pulley
    /// (pulley groove radius plus half the cable thickness); ≥ 0, 0 is a point-like pulley.
    pub pulley_radius_m: f64,
    /// Half the cable thickness `f` (m): the drum surface lies `f` inside the centreline; ≥ 0.
    pub cable_half_thickness_m: f64,
}

impl DrumGeometry {
    /// Checks that `c_d > 0`, `r ≥ 0`, `f ≥ 0` and that all are finite.
    pub fn validate(&self) -> Result<(), VrdError> {
        let bad = |field: &'static str, value: f64, requirement: &'static str| {
            Err(VrdError::InvalidGeometry { field, value, requirement })
        };
        if !(self.c_d_m.is_finite() && self.c_d_m > 0.0) {
            return bad("c_d_m", self.c_d_m, "finite and > 0");
        }
        if !(self.pulley_radius_m.is_finite() && self.pulley_radius_m >= 0.0) {
            return bad("pulley_radius_m", self.pulley_radius_m, "finite and >= 0");
        }
        if !(self.cable_half_thickness_m.is_finite() && self.cable_half_thickness_m >= 0.0) {
            return bad("cable_half_thickness_m", self.cable_half_thickness_m, "finite and >= 0");
        }
        Ok(())
    }

    /// The idle pulley centre in drum coordinates (m) when the drum is at `alpha_rad`:
    /// `R(α)·(−c_d, 0)`.
    pub fn pulley_centre_in_drum_frame(&self, alpha_rad: f64) -> [f64; 2] {
        let (s, c) = alpha_rad.sin_cos();
        [-self.c_d_m * c, -self.c_d_m * s]
    }
}

/// Why the synthesis fails at one `α` (the numbers are the offending values).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Infeasibility {
    /// The law or its derivatives are not finite (`g` is not C¹ there).
    #[error("the law is not finite: g = {g_m} m, g' = {dg_m_per_rad} m/rad, g'' = {ddg_m_per_rad2} m/rad²")]
    LawNotFinite {
        /// `g(α)` (m).
        g_m: f64,
        /// `g'(α)` (m/rad).
        dg_m_per_rad: f64,
        /// `g''(α)` (m/rad²).
        ddg_m_per_rad2: f64,
    },
    /// `g'''`, estimated by finite differences of `g''`, is not finite.
    #[error("g''' (finite differences of g'') is not finite: {dddg_m_per_rad3} m/rad³")]
    ThirdDerivativeNotFinite {
        /// The estimate of `g'''(α)` (m/rad³).
        dddg_m_per_rad3: f64,
    },
    /// No line at distance `h` from `O` is tangent to the pulley: `|h − r| ≥ c_d`
    /// (the paper's `g' < c_d` for `r = 0`).
    #[error("no cable line tangent to the pulley: |h − r| = |{lever_arm_m} − {pulley_radius_m}| m >= c_d = {c_d_m} m")]
    PulleyOutOfReach {
        /// Lever arm `h = g'` (m).
        lever_arm_m: f64,
        /// Pulley radius `r` (m).
        pulley_radius_m: f64,
        /// `c_d` (m).
        c_d_m: f64,
    },
    /// The cable line's polar angle in the drum frame does not advance: `ψ' = 1 + ν' ≤ 0`.
    #[error("the cable line does not advance on the drum: dψ/dα = 1 + dν/dα = {psi_rate} <= 0")]
    LineNotAdvancing {
        /// `dψ/dα` (dimensionless).
        psi_rate: f64,
    },
    /// The contact lies at or beyond the pulley tangent point: `l_t ≤ 0`.
    #[error("free length l_t = {free_length_m} m <= 0")]
    FreeLengthNotPositive {
        /// `l_t` (m).
        free_length_m: f64,
    },
    /// The contact moves backwards along the centreline (the cable would unwrap).
    #[error("winding rate ds/dα = {ds_dalpha_m_per_rad} m/rad <= 0")]
    WindingRateNotPositive {
        /// `ds/dα` (m/rad).
        ds_dalpha_m_per_rad: f64,
    },
    /// The centreline bends tighter than the cable half-thickness: the surface offset
    /// would self-intersect.
    #[error("centreline radius of curvature {radius_of_curvature_m} m <= cable half-thickness {half_thickness_m} m")]
    CurvatureTooTight {
        /// `ρ_c` (m).
        radius_of_curvature_m: f64,
        /// `f` (m).
        half_thickness_m: f64,
    },
    /// The cable line passes within `f` of the axis: the surface would reach or cross the axis.
    #[error("lever arm h = {lever_arm_m} m <= cable half-thickness f = {half_thickness_m} m")]
    LeverArmBelowHalfThickness {
        /// `h` (m).
        lever_arm_m: f64,
        /// `f` (m).
        half_thickness_m: f64,
    },
    /// The surface point is at the axis (implied by `h > f`; kept as a guard).
    #[error("surface radius |S| = {radius_m} m is not positive")]
    SurfaceAtAxis {
        /// `|S|` (m).
        radius_m: f64,
    },
    /// The surface polar angle does not increase from one sample to the next (an
    /// infeasible stretch between samples).
    #[error("surface polar angle does not increase between samples: {previous_beta_rad} rad -> {beta_rad} rad")]
    PolarAngleNotIncreasing {
        /// `β` of the previous sample (rad).
        previous_beta_rad: f64,
        /// `β` of this sample (rad).
        beta_rad: f64,
    },
}

/// Errors of the VRD synthesis and direct kinematics.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VrdError {
    /// A [`DrumGeometry`] field is out of its domain.
    #[error("drum geometry: {field} = {} is invalid (must be {requirement})", crate::num::Num(*.value))]
    InvalidGeometry {
        /// The field name.
        field: &'static str,
        /// Its value (m).
        value: f64,
        /// What it must satisfy.
        requirement: &'static str,
    },
    /// The `α` range is not finite or not increasing.
    #[error("α range [{start_rad}, {end_rad}] rad is invalid (both finite, start < end)")]
    InvalidRange {
        /// Start (rad).
        start_rad: f64,
        /// End (rad).
        end_rad: f64,
    },
    /// Too few sample or grid points.
    #[error("{points} points requested, at least {min} needed")]
    TooFewPoints {
        /// Requested.
        points: usize,
        /// Minimum.
        min: usize,
    },
    /// The synthesis is infeasible at `alpha_rad`.
    #[error("VRD synthesis infeasible at α = {alpha_rad} rad: {reason}")]
    Infeasible {
        /// Drum angle (rad).
        alpha_rad: f64,
        /// Which condition fails, with its numbers.
        reason: Infeasibility,
    },
    /// A polar profile sample is invalid.
    #[error("polar profile sample {index} (β = {beta_rad} rad, ρ = {rho_m} m) is invalid: {problem}")]
    InvalidProfile {
        /// Sample index.
        index: usize,
        /// Its `β` (rad).
        beta_rad: f64,
        /// Its `ρ` (m).
        rho_m: f64,
        /// What is wrong.
        problem: &'static str,
    },
    /// A drum angle given to the direct kinematics is not finite.
    #[error("α[{index}] = {alpha_rad} rad is not finite")]
    InvalidAlpha {
        /// Index in the input.
        index: usize,
        /// The value (rad).
        alpha_rad: f64,
    },
    /// No contact of the cable with the profile was found at `alpha_rad`.
    #[error(
        "no cable contact on the profile at α = {alpha_rad} rad (searched β in [{beta_lo_rad}, {beta_hi_rad}] rad)"
    )]
    NoContact {
        /// Drum angle (rad).
        alpha_rad: f64,
        /// Lower end of the searched `β` window (rad).
        beta_lo_rad: f64,
        /// Upper end of the searched `β` window (rad).
        beta_hi_rad: f64,
    },
    /// The surface is concave where the cable lies on it (the cable would bridge it).
    #[error("profile is concave at β = {beta_rad} rad (curvature {curvature_per_m} 1/m) where the cable lies")]
    ProfileNotConvex {
        /// Polar angle (rad).
        beta_rad: f64,
        /// Signed curvature of the surface (1/m), negative = concave.
        curvature_per_m: f64,
    },
    /// The law winds no cable over the range (relative errors undefined).
    #[error("the law winds no cable over [{start_rad}, {end_rad}] rad: g(end) − g(start) = {delta_m} m")]
    DegenerateLaw {
        /// Start (rad).
        start_rad: f64,
        /// End (rad).
        end_rad: f64,
        /// `g(end) − g(start)` (m).
        delta_m: f64,
    },
}

/// One synthesized sample of the VRD at drum angle `alpha_rad`. Vectors are in the
/// drum frame (m), see the module docs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VrdSample {
    /// Drum angle `α` (rad, clockwise).
    pub alpha_rad: f64,
    /// Wound cable length `g(α)` (m).
    pub g_m: f64,
    /// Lever arm of the cable centreline about the axis, `h = g'(α)` (m, = m/rad).
    pub lever_arm_m: f64,
    /// `h' = g''(α)` (m/rad).
    pub lever_arm_rate_m_per_rad: f64,
    /// Inertial polar angle `ν` of the cable line's normal (rad, in (0, π)).
    pub nu_rad: f64,
    /// Drum-frame polar angle of the cable line's normal, `ψ = ν + α` (rad, unwrapped).
    pub psi_rad: f64,
    /// `dψ/dα = 1 + dν/dα` (dimensionless).
    pub psi_rate: f64,
    /// Tangential coordinate of the contact along the line, `q_t = g''/ψ'` (m).
    pub tangential_offset_m: f64,
    /// Free cable length from the contact `Q` to the pulley tangent point `D`, `l_t` (m).
    pub free_length_m: f64,
    /// Cable centreline contact point `Q` (drum frame, m).
    pub centreline_m: [f64; 2],
    /// Unwrapped polar angle of `Q` (drum frame, rad): `ψ + atan2(q_t, h)`.
    pub centreline_polar_angle_rad: f64,
    /// Drum surface point `S = Q − f·n` (drum frame, m): the profile to manufacture.
    pub surface_m: [f64; 2],
    /// Polar radius `ρ = |S|` of the surface point (m).
    pub rho_m: f64,
    /// Unwrapped polar angle `β` of the surface point (drum frame, rad).
    pub beta_rad: f64,
    /// Pulley tangent point `D` in the drum frame (m).
    pub pulley_tangent_point_m: [f64; 2],
    /// Winding rate along the centreline, `ds/dα` (m/rad).
    pub ds_dalpha_m_per_rad: f64,
    /// Radius of curvature of the centreline at `Q`, `ρ_c` (m).
    pub centreline_curvature_radius_m: f64,
}

/// A synthesized VRD: the geometry and samples at uniformly spaced `α` (at least two,
/// all feasible, `β` strictly increasing).
#[derive(Debug, Clone, PartialEq)]
pub struct VrdProfile {
    geometry: DrumGeometry,
    samples: Vec<VrdSample>,
}

impl VrdProfile {
    /// The geometry the profile was synthesized for.
    pub fn geometry(&self) -> &DrumGeometry {
        &self.geometry
    }

    /// The samples, in increasing `α` (at least two).
    pub fn samples(&self) -> &[VrdSample] {
        &self.samples
    }

    /// The drum surface as polar samples `(β, ρ)` (rad, m): the only input of
    /// [`direct_kinematics`].
    pub fn surface_polar(&self) -> PolarProfile {
        PolarProfile {
            beta_rad: self.samples.iter().map(|s| s.beta_rad).collect(),
            rho_m: self.samples.iter().map(|s| s.rho_m).collect(),
        }
    }

    /// `(min, max)` of the surface radius `|S|` over the samples (m).
    pub fn radius_range_m(&self) -> (f64, f64) {
        min_max(self.samples.iter().map(|s| s.rho_m))
    }

    /// `(min, max)` of the lever arm `h = g'` over the samples (m).
    pub fn lever_arm_range_m(&self) -> (f64, f64) {
        min_max(self.samples.iter().map(|s| s.lever_arm_m))
    }

    /// `(first, last)` drum angle of the samples (rad).
    pub fn alpha_range_rad(&self) -> (f64, f64) {
        (self.samples[0].alpha_rad, self.samples[self.samples.len() - 1].alpha_rad)
    }
}

/// Samples `(β_i, ρ_i)` of a drum surface in the drum frame: `β` (rad) strictly
/// increasing and unwrapped, `ρ` (m) positive, at least two samples.
///
/// Turn convention (used by [`direct_kinematics`] to pick the turn of a many-turn
/// profile): the drum frame coincides with the inertial frame at `α = 0`, and at drum
/// angle `α` the cable touches the turn whose `β − α` lies near `π/2` (the top of the
/// drum, within `±π`). Profiles from [`synthesize`] follow it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PolarProfile {
    beta_rad: Vec<f64>,
    rho_m: Vec<f64>,
}

impl PolarProfile {
    /// Builds a profile, checking lengths, finiteness, `ρ > 0` and strictly increasing `β`.
    pub fn new(beta_rad: Vec<f64>, rho_m: Vec<f64>) -> Result<Self, VrdError> {
        if beta_rad.len() != rho_m.len() {
            let index = beta_rad.len().min(rho_m.len());
            return Err(VrdError::InvalidProfile {
                index,
                beta_rad: beta_rad.get(index).copied().unwrap_or(f64::NAN),
                rho_m: rho_m.get(index).copied().unwrap_or(f64::NAN),
                problem: "β and ρ have different lengths",
            });
        }
        if beta_rad.len() < 2 {
            return Err(VrdError::TooFewPoints { points: beta_rad.len(), min: 2 });
        }
        for (i, (&b, &r)) in beta_rad.iter().zip(&rho_m).enumerate() {
            let bad = |problem| Err(VrdError::InvalidProfile { index: i, beta_rad: b, rho_m: r, problem });
            if !b.is_finite() || !r.is_finite() {
                return bad("not finite");
            }
            if r <= 0.0 {
                return bad("ρ must be > 0");
            }
            if i > 0 && b <= beta_rad[i - 1] {
                return bad("β must be strictly increasing");
            }
        }
        Ok(Self { beta_rad, rho_m })
    }

    /// Polar angles `β_i` (rad).
    pub fn beta_rad(&self) -> &[f64] {
        &self.beta_rad
    }

    /// Polar radii `ρ_i` (m).
    pub fn rho_m(&self) -> &[f64] {
        &self.rho_m
    }
}

/// Feasible `α` intervals of a law inside a requested range.
#[derive(Debug, Clone, PartialEq)]
pub struct FeasibleRange {
    /// Requested lower end (rad).
    pub lo_rad: f64,
    /// Requested upper end (rad).
    pub hi_rad: f64,
    /// Number of grid points scanned.
    pub grid: usize,
    /// Maximal feasible intervals `(start, end)` (rad), increasing; interior ends refined
    /// by bisection to ~1e-12 rad (the reported ends are feasible points). A defect
    /// narrower than the grid spacing between two feasible grid points can be missed.
    pub intervals: Vec<(f64, f64)>,
    /// `(min, max)` surface radius `|S|` over the feasible grid points and interval ends (m).
    pub radius_range_m: Option<(f64, f64)>,
    /// `(min, max)` lever arm `h = g'` over the feasible grid points and interval ends (m).
    pub lever_arm_range_m: Option<(f64, f64)>,
}

impl FeasibleRange {
    /// The longest feasible interval (rad), if any.
    pub fn largest(&self) -> Option<(f64, f64)> {
        self.intervals.iter().copied().max_by(|a, b| (a.1 - a.0).total_cmp(&(b.1 - b.0)))
    }

    /// The (maximal) feasible interval that contains the whole range `[a_rad, b_rad]`
    /// (either order), if any.
    pub fn containing(&self, a_rad: f64, b_rad: f64) -> Option<(f64, f64)> {
        let (lo, hi) = if a_rad <= b_rad { (a_rad, b_rad) } else { (b_rad, a_rad) };
        self.intervals.iter().copied().find(|&(s, e)| s <= lo && hi <= e)
    }
}

/// Result of [`round_trip`]: the direct kinematics of the synthesized surface against the law.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundTrip {
    /// Synthesis sample points.
    pub points: usize,
    /// Number of `α` values compared ([`ROUND_TRIP_CHECKS`]).
    pub checks: usize,
    /// `g(α_end) − g(α_start)` (m).
    pub wound_m: f64,
    /// `max |Δg_dk − Δg|` (m).
    pub max_abs_err_m: f64,
    /// `max |Δg_dk − Δg| / |g(α_end) − g(α_start)|`.
    pub max_rel_err: f64,
    /// Where the largest error occurs (rad).
    pub worst_alpha_rad: f64,
    /// Surface radius range of the synthesized profile (m).
    pub radius_range_m: (f64, f64),
    /// Lever-arm range of the synthesized profile (m).
    pub lever_arm_range_m: (f64, f64),
}

fn min_max(it: impl Iterator<Item = f64>) -> (f64, f64) {
    it.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
}

fn check_range(start: f64, end: f64) -> Result<(), VrdError> {
    if start.is_finite() && end.is_finite() && start < end {
        Ok(())
    } else {
        Err(VrdError::InvalidRange { start_rad: start, end_rad: end })
    }
}

fn uniform(start: f64, end: f64, n: usize, i: usize) -> f64 {
    if i + 1 == n {
        end
    } else {
        start + (end - start) * (i as f64 / (n - 1) as f64)
    }
}

/// `g'''(α)` from finite differences of `g''`: central fourth-order, else one-sided
/// fourth-order when the law is not finite on one side.
fn third_derivative(law: &impl Fn(f64) -> Jet, alpha: f64, ddg0: f64) -> f64 {
    let d = THIRD_DERIVATIVE_STEP_RAD;
    let e = |k: f64| law(alpha + k * d).d2;
    let (p1, m1, p2, m2) = (e(1.0), e(-1.0), e(2.0), e(-2.0));
    if p1.is_finite() && m1.is_finite() && p2.is_finite() && m2.is_finite() {
        return (-p2 + 8.0 * p1 - 8.0 * m1 + m2) / (12.0 * d);
    }
    let one_sided = |s: f64, f1: f64, f2: f64| {
        let (f3, f4) = (e(3.0 * s), e(4.0 * s));
        s * (-25.0 * ddg0 + 48.0 * f1 - 36.0 * f2 + 16.0 * f3 - 3.0 * f4) / (12.0 * d)
    };
    if p1.is_finite() && p2.is_finite() {
        let v = one_sided(1.0, p1, p2);
        if v.is_finite() {
            return v;
        }
    }
    if m1.is_finite() && m2.is_finite() {
        return one_sided(-1.0, m1, m2);
    }
    f64::NAN
}

/// The synthesis at one drum angle: every quantity of [`VrdSample`] and the feasibility checks.
fn evaluate(geom: &DrumGeometry, law: &impl Fn(f64) -> Jet, alpha: f64) -> Result<VrdSample, Infeasibility> {
    let (c, r, f) = (geom.c_d_m, geom.pulley_radius_m, geom.cable_half_thickness_m);
    let j = law(alpha);
    if !(j.v.is_finite() && j.d1.is_finite() && j.d2.is_finite()) {
        return Err(Infeasibility::LawNotFinite { g_m: j.v, dg_m_per_rad: j.d1, ddg_m_per_rad2: j.d2 });
    }
    let (h, h1) = (j.d1, j.d2);
    let u = r - h; // c·cos ν
    if !(u.abs() < c) {
        return Err(Infeasibility::PulleyOutOfReach { lever_arm_m: h, pulley_radius_m: r, c_d_m: c });
    }
    let cs = ((c - u) * (c + u)).sqrt(); // c·sin ν > 0
    let nu = cs.atan2(u);
    let nu1 = h1 / cs;
    let psi1 = 1.0 + nu1;
    if !(psi1 > 0.0) {
        return Err(Infeasibility::LineNotAdvancing { psi_rate: psi1 });
    }
    let qt = h1 / psi1;
    let lt = cs - qt;
    if !(lt > 0.0) {
        return Err(Infeasibility::FreeLengthNotPositive { free_length_m: lt });
    }
    let h2 = third_derivative(law, alpha, h1);
    if !h2.is_finite() {
        return Err(Infeasibility::ThirdDerivativeNotFinite { dddg_m_per_rad3: h2 });
    }
    // d(c sin ν)/dα = u·h1/cs; ν'' = h2/cs − h1·(u·h1/cs)/cs².
    let nu2 = h2 / cs - h1 * h1 * u / (cs * cs * cs);
    let qt1 = (h2 * psi1 - h1 * nu2) / (psi1 * psi1);
    let ds = h * psi1 + qt1;
    if !(ds > 0.0) {
        return Err(Infeasibility::WindingRateNotPositive { ds_dalpha_m_per_rad: ds });
    }
    let rho_c = ds / psi1;
    if !(rho_c > f) {
        return Err(Infeasibility::CurvatureTooTight { radius_of_curvature_m: rho_c, half_thickness_m: f });
    }
    if !(h - f > 0.0) {
        return Err(Infeasibility::LeverArmBelowHalfThickness { lever_arm_m: h, half_thickness_m: f });
    }
    let psi = nu + alpha;
    let (sp, cp) = psi.sin_cos();
    let n = [cp, sp];
    let t = [-sp, cp];
    let q = [h * n[0] + qt * t[0], h * n[1] + qt * t[1]];
    let s = [q[0] - f * n[0], q[1] - f * n[1]];
    let rho = (h - f).hypot(qt);
    if !(rho > 0.0) {
        return Err(Infeasibility::SurfaceAtAxis { radius_m: rho });
    }
    let p = geom.pulley_centre_in_drum_frame(alpha);
    Ok(VrdSample {
        alpha_rad: alpha,
        g_m: j.v,
        lever_arm_m: h,
        lever_arm_rate_m_per_rad: h1,
        nu_rad: nu,
        psi_rad: psi,
        psi_rate: psi1,
        tangential_offset_m: qt,
        free_length_m: lt,
        centreline_m: q,
        centreline_polar_angle_rad: psi + qt.atan2(h),
        surface_m: s,
        rho_m: rho,
        beta_rad: psi + qt.atan2(h - f),
        pulley_tangent_point_m: [p[0] + r * n[0], p[1] + r * n[1]],
        ds_dalpha_m_per_rad: ds,
        centreline_curvature_radius_m: rho_c,
    })
}

/// The synthesis at a single drum angle `alpha_rad` (rad) for the law `law`
/// (`g`, `g'`, `g''` in m, m/rad, m/rad²).
pub fn sample_at(geom: &DrumGeometry, law: impl Fn(f64) -> Jet, alpha_rad: f64) -> Result<VrdSample, VrdError> {
    geom.validate()?;
    if !alpha_rad.is_finite() {
        return Err(VrdError::InvalidAlpha { index: 0, alpha_rad });
    }
    evaluate(geom, &law, alpha_rad).map_err(|reason| VrdError::Infeasible { alpha_rad, reason })
}

/// Synthesizes the VRD for the law `g(α)` (closure returning `g`, `g'`, `g''` in m,
/// m/rad, m/rad²) at `points ≥ 2` uniformly spaced drum angles from `alpha_start_rad` to
/// `alpha_end_rad` (rad, start < end, both included). Fails with
/// [`VrdError::Infeasible`] at the first infeasible sample.
pub fn synthesize(
    geom: &DrumGeometry,
    law: impl Fn(f64) -> Jet,
    alpha_start_rad: f64,
    alpha_end_rad: f64,
    points: usize,
) -> Result<VrdProfile, VrdError> {
    geom.validate()?;
    check_range(alpha_start_rad, alpha_end_rad)?;
    if points < 2 {
        return Err(VrdError::TooFewPoints { points, min: 2 });
    }
    let mut samples: Vec<VrdSample> = Vec::with_capacity(points);
    for i in 0..points {
        let alpha_rad = uniform(alpha_start_rad, alpha_end_rad, points, i);
        let s = evaluate(geom, &law, alpha_rad).map_err(|reason| VrdError::Infeasible { alpha_rad, reason })?;
        if let Some(prev) = samples.last() {
            if !(s.beta_rad > prev.beta_rad) {
                return Err(VrdError::Infeasible {
                    alpha_rad,
                    reason: Infeasibility::PolarAngleNotIncreasing {
                        previous_beta_rad: prev.beta_rad,
                        beta_rad: s.beta_rad,
                    },
                });
            }
        }
        samples.push(s);
    }
    Ok(VrdProfile { geometry: *geom, samples })
}

/// Scans `grid ≥ 2` uniformly spaced drum angles in `[lo_rad, hi_rad]` (rad) for the
/// pointwise feasibility of the synthesis, refines the interior ends of each feasible run
/// by bisection, and reports the feasible intervals with the surface-radius and lever-arm
/// ranges over them. No feasible point gives empty intervals, not an error.
pub fn feasible_range(
    geom: &DrumGeometry,
    law: impl Fn(f64) -> Jet,
    lo_rad: f64,
    hi_rad: f64,
    grid: usize,
) -> Result<FeasibleRange, VrdError> {
    geom.validate()?;
    check_range(lo_rad, hi_rad)?;
    if grid < 2 {
        return Err(VrdError::TooFewPoints { points: grid, min: 2 });
    }
    let alphas: Vec<f64> = (0..grid).map(|i| uniform(lo_rad, hi_rad, grid, i)).collect();
    let evals: Vec<Option<VrdSample>> = alphas.iter().map(|&a| evaluate(geom, &law, a).ok()).collect();
    let mut feasible_samples: Vec<VrdSample> = evals.iter().flatten().copied().collect();
    // Bisection between a feasible and an infeasible angle; returns the last feasible one.
    let mut refine = |mut good: f64, mut bad: f64| {
        let mut best = None;
        for _ in 0..200 {
            let mid = 0.5 * (good + bad);
            if mid == good || mid == bad || (good - bad).abs() <= 1e-12 * (1.0 + good.abs()) {
                break;
            }
            match evaluate(geom, &law, mid) {
                Ok(s) => {
                    good = mid;
                    best = Some(s);
                }
                Err(_) => bad = mid,
            }
        }
        if let Some(s) = best {
            feasible_samples.push(s);
        }
        good
    };
    let mut intervals = Vec::new();
    let mut i = 0;
    while i < grid {
        if evals[i].is_none() {
            i += 1;
            continue;
        }
        let first = i;
        while i + 1 < grid && evals[i + 1].is_some() {
            i += 1;
        }
        let last = i;
        let start = if first == 0 { lo_rad } else { refine(alphas[first], alphas[first - 1]) };
        let end = if last + 1 == grid { hi_rad } else { refine(alphas[last], alphas[last + 1]) };
        intervals.push((start, end));
        i += 1;
    }
    let (radius_range_m, lever_arm_range_m) = if feasible_samples.is_empty() {
        (None, None)
    } else {
        (
            Some(min_max(feasible_samples.iter().map(|s| s.rho_m))),
            Some(min_max(feasible_samples.iter().map(|s| s.lever_arm_m))),
        )
    };
    Ok(FeasibleRange { lo_rad, hi_rad, grid, intervals, radius_range_m, lever_arm_range_m })
}

// ---------------------------------------------------------------------------------------
// Direct kinematics: independent of the synthesis formulas above.

/// C² cubic spline with not-a-knot ends (a parabola for 3 knots, a line for 2), in the
/// second-derivative ("moment") form. Evaluation outside the knots extends the end cubics.
#[derive(Debug, Clone)]
struct CubicSpline {
    x: Vec<f64>,
    y: Vec<f64>,
    m: Vec<f64>,
}

impl CubicSpline {
    /// `x` strictly increasing, same length as `y`, at least 2 (checked by the caller).
    fn not_a_knot(x: &[f64], y: &[f64]) -> Self {
        let n = x.len();
        let h: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
        let d: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
        let mut m = vec![0.0; n];
        if n == 3 {
            let mm = 2.0 * (d[1] - d[0]) / (h[0] + h[1]);
            m.fill(mm);
        } else if n >= 4 {
            let k = n - 2; // unknowns M_1..M_{n-2}
            let mut sub = vec![0.0; k];
            let mut diag = vec![0.0; k];
            let mut sup = vec![0.0; k];
            let mut rhs = vec![0.0; k];
            for j in 0..k {
                let i = j + 1;
                sub[j] = h[i - 1];
                diag[j] = 2.0 * (h[i - 1] + h[i]);
                sup[j] = h[i];
                rhs[j] = 6.0 * (d[i] - d[i - 1]);
            }
            // Not-a-knot at x_1: M_0 = M_1 (1 + h0/h1) − M_2 h0/h1.
            let (h0, h1) = (h[0], h[1]);
            diag[0] = (h0 + h1) * (h0 + 2.0 * h1) / h1;
            sup[0] = (h1 * h1 - h0 * h0) / h1;
            // Not-a-knot at x_{n-2}: M_{n-1} = M_{n-2} (1 + B/A) − M_{n-3} B/A.
            let (a, b) = (h[n - 3], h[n - 2]);
            sub[k - 1] = (a * a - b * b) / a;
            diag[k - 1] = (a + b) * (2.0 * a + b) / a;
            // Thomas algorithm.
            for j in 1..k {
                let w = sub[j] / diag[j - 1];
                diag[j] -= w * sup[j - 1];
                rhs[j] -= w * rhs[j - 1];
            }
            let mut sol = vec![0.0; k];
            sol[k - 1] = rhs[k - 1] / diag[k - 1];
            for j in (0..k - 1).rev() {
                sol[j] = (rhs[j] - sup[j] * sol[j + 1]) / diag[j];
            }
            m[1..n - 1].copy_from_slice(&sol);
            m[0] = m[1] * (1.0 + h0 / h1) - m[2] * h0 / h1;
            m[n - 1] = m[n - 2] * (1.0 + b / a) - m[n - 3] * b / a;
        }
        Self { x: x.to_vec(), y: y.to_vec(), m }
    }

    /// Index `i` of the interval `[x_i, x_{i+1}]` used at `t` (end intervals extended).
    fn interval(&self, t: f64) -> usize {
        self.x.partition_point(|&xi| xi <= t).saturating_sub(1).min(self.x.len() - 2)
    }

    /// Value, first and second derivative at `t`.
    fn eval(&self, t: f64) -> (f64, f64, f64) {
        let i = self.interval(t);
        let h = self.x[i + 1] - self.x[i];
        let a = (self.x[i + 1] - t) / h;
        let b = (t - self.x[i]) / h;
        let (mi, mj) = (self.m[i], self.m[i + 1]);
        let y = a * self.y[i] + b * self.y[i + 1] + ((a * a * a - a) * mi + (b * b * b - b) * mj) * h * h / 6.0;
        let dy =
            (self.y[i + 1] - self.y[i]) / h - (3.0 * a * a - 1.0) / 6.0 * h * mi + (3.0 * b * b - 1.0) / 6.0 * h * mj;
        let ddy = a * mi + b * mj;
        (y, dy, ddy)
    }
}

/// Five-point Gauss–Legendre nodes and weights on [−1, 1].
const GL5: [(f64, f64); 5] = [
    (0.0, 0.568_888_888_888_888_9),
    (-0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (-0.906_179_845_938_664, 0.236_926_885_056_189_1),
    (0.906_179_845_938_664, 0.236_926_885_056_189_1),
];

/// What the direct kinematics knows at one trial contact angle `β`.
struct Trial {
    /// Signed distance residual of the pulley centre from the tangent line plus `r` (m).
    residual: f64,
    /// Free length from the centreline point to the pulley tangent point (m).
    free_length: f64,
    /// Outward unit normal of the surface / centreline (drum frame).
    n_out: [f64; 2],
}

/// The spline of a surface profile with its centreline arc-length table.
struct ProfileCurve {
    spline: CubicSpline,
    /// Centreline arc length from `β_0` to each knot (m).
    cum_arc: Vec<f64>,
    /// Smallest signed surface curvature (1/m) at the quadrature nodes of each interval, with its `β`.
    min_curvature: Vec<(f64, f64)>,
    f: f64,
}

impl ProfileCurve {
    fn new(surface: &PolarProfile, f: f64) -> Self {
        let spline = CubicSpline::not_a_knot(&surface.beta_rad, &surface.rho_m);
        let n = spline.x.len();
        let mut cum_arc = vec![0.0; n];
        let mut min_curvature = Vec::with_capacity(n - 1);
        let mut curve = Self { spline, cum_arc: Vec::new(), min_curvature: Vec::new(), f };
        for i in 0..n - 1 {
            let (a, b) = (curve.spline.x[i], curve.spline.x[i + 1]);
            cum_arc[i + 1] = cum_arc[i] + curve.arc_between(a, b);
            let mut worst = (f64::INFINITY, a);
            for &(xi, _) in &GL5 {
                let beta = 0.5 * (a + b) + 0.5 * (b - a) * xi;
                let k = curve.curvature(beta);
                if k < worst.0 {
                    worst = (k, beta);
                }
            }
            min_curvature.push(worst);
        }
        curve.cum_arc = cum_arc;
        curve.min_curvature = min_curvature;
        curve
    }

    /// Signed curvature of the surface (1/m, positive = convex, turning counter-clockwise).
    fn curvature(&self, beta: f64) -> f64 {
        let (r, r1, r2) = self.spline.eval(beta);
        let q = r * r + r1 * r1;
        (r * r + 2.0 * r1 * r1 - r * r2) / (q * q.sqrt())
    }

    /// `|C'(β)|` of the centreline `C = S + f·n_out` (m/rad):
    /// `|S'| + f·κ·|S'|`, `|S'| = sqrt(ρ² + ρ'²)`, `κ|S'| = (ρ² + 2ρ'² − ρρ'')/(ρ² + ρ'²)`.
    fn centreline_speed(&self, beta: f64) -> f64 {
        let (r, r1, r2) = self.spline.eval(beta);
        let q = r * r + r1 * r1;
        (q.sqrt() + self.f * (r * r + 2.0 * r1 * r1 - r * r2) / q).abs()
    }

    /// Centreline arc length from `a` to `b` (m) inside one spline interval, Gauss–Legendre.
    fn arc_between(&self, a: f64, b: f64) -> f64 {
        let (mid, half) = (0.5 * (a + b), 0.5 * (b - a));
        half * GL5.iter().map(|&(x, w)| w * self.centreline_speed(mid + half * x)).sum::<f64>()
    }

    /// Centreline arc length from `β_0` to `beta` (m).
    fn arc_to(&self, beta: f64) -> f64 {
        let i = self.spline.interval(beta);
        self.cum_arc[i] + self.arc_between(self.spline.x[i], beta)
    }

    /// Tangency residual and free length at trial angle `beta` for pulley centre `p` (drum frame).
    fn trial(&self, beta: f64, p: [f64; 2], r: f64) -> Option<Trial> {
        let (rho, rho1, _) = self.spline.eval(beta);
        if !(rho > 0.0) {
            return None;
        }
        let (sb, cb) = beta.sin_cos();
        // S' = ρ' e_r + ρ e_β.
        let sp = [rho1 * cb - rho * sb, rho1 * sb + rho * cb];
        let len = sp[0].hypot(sp[1]);
        let tau = [sp[0] / len, sp[1] / len];
        let n_out = [tau[1], -tau[0]];
        let c = [rho * cb + self.f * n_out[0], rho * sb + self.f * n_out[1]];
        let d = [p[0] - c[0], p[1] - c[1]];
        let residual = d[0] * n_out[0] + d[1] * n_out[1] + r;
        let free_length = d[0] * tau[0] + d[1] * tau[1];
        (residual.is_finite() && free_length.is_finite()).then_some(Trial { residual, free_length, n_out })
    }
}

/// Brent's method on a bracket `[a, b]` with `f(a)·f(b) ≤ 0`; `None` if `f` fails.
fn brent(f: impl Fn(f64) -> Option<f64>, mut a: f64, mut b: f64, mut fa: f64, mut fb: f64) -> Option<f64> {
    if fa == 0.0 {
        return Some(a);
    }
    if fb == 0.0 {
        return Some(b);
    }
    let (mut c, mut fc) = (a, fa);
    let mut d = b - a;
    let mut e = d;
    for _ in 0..200 {
        if (fb > 0.0) == (fc > 0.0) {
            c = a;
            fc = fa;
            d = b - a;
            e = d;
        }
        if fc.abs() < fb.abs() {
            a = b;
            b = c;
            c = a;
            fa = fb;
            fb = fc;
            fc = fa;
        }
        let tol1 = 4.0 * f64::EPSILON * b.abs() + 1e-15;
        let xm = 0.5 * (c - b);
        if xm.abs() <= tol1 || fb == 0.0 {
            return Some(b);
        }
        if e.abs() >= tol1 && fa.abs() > fb.abs() {
            let s = fb / fa;
            let (mut p, mut q);
            if a == c {
                p = 2.0 * xm * s;
                q = 1.0 - s;
            } else {
                let qq = fa / fc;
                let rr = fb / fc;
                p = s * (2.0 * xm * qq * (qq - rr) - (b - a) * (rr - 1.0));
                q = (qq - 1.0) * (rr - 1.0) * (s - 1.0);
            }
            if p > 0.0 {
                q = -q;
            } else {
                p = -p;
            }
            let min1 = 3.0 * xm * q - (tol1 * q).abs();
            let min2 = (e * q).abs();
            if 2.0 * p < min1.min(min2) {
                e = d;
                d = p / q;
            } else {
                d = xm;
                e = d;
            }
        } else {
            d = xm;
            e = d;
        }
        a = b;
        fa = fb;
        b += if d.abs() > tol1 { d } else { tol1.copysign(xm) };
        fb = f(b)?;
    }
    Some(b)
}

/// The contact found at one drum angle.
struct Contact {
    beta: f64,
    free_length: f64,
    nu: f64,
}

/// Finds the contact at `alpha` near the predicted `beta` (`tracking`: the prediction
/// comes from the previous contact, so a local bracket is tried first).
fn find_contact(
    curve: &ProfileCurve,
    geom: &DrumGeometry,
    alpha: f64,
    predicted: f64,
    tracking: bool,
) -> Result<Contact, VrdError> {
    let x = &curve.spline.x;
    let n = x.len();
    let lo = x[0] - 0.5 * (x[1] - x[0]);
    let hi = x[n - 1] + 0.5 * (x[n - 1] - x[n - 2]);
    let p = geom.pulley_centre_in_drum_frame(alpha);
    let r = geom.pulley_radius_m;
    let trial = |b: f64| curve.trial(b, p, r);
    let residual = |b: f64| trial(b).map(|t| t.residual);
    let accept = |b: f64| -> Option<Contact> {
        let t = trial(b)?;
        if !(t.free_length > 0.0 && (lo..=hi).contains(&b)) {
            return None;
        }
        // Inertial normal N = R(−α) n_out; its angle ν in (−π/2, 3π/2].
        let (sa, ca) = alpha.sin_cos();
        let nn = [ca * t.n_out[0] + sa * t.n_out[1], -sa * t.n_out[0] + ca * t.n_out[1]];
        let raw = nn[1].atan2(nn[0]);
        let nu = if raw < -FRAC_PI_2 { raw + 2.0 * PI } else { raw };
        Some(Contact { beta: b, free_length: t.free_length, nu })
    };
    let upward = |a: f64, b: f64| -> Option<Contact> {
        let (ta, tb) = (trial(a)?, trial(b)?);
        if ta.residual < 0.0 && tb.residual >= 0.0 {
            accept(brent(residual, a, b, ta.residual, tb.residual)?)
        } else {
            None
        }
    };
    if tracking {
        let mut w = 0.02;
        while w <= FRAC_PI_2 {
            let (a, b) = ((predicted - w).max(lo), (predicted + w).min(hi));
            if a >= b {
                break;
            }
            if let (Some(ta), Some(tb)) = (trial(a), trial(b)) {
                if ta.free_length > 0.0 && tb.free_length > 0.0 {
                    if let Some(c) = upward(a, b) {
                        return Ok(c);
                    }
                }
            }
            w *= 2.0;
        }
    }
    // Full scan of a 3π window around the prediction for upward crossings.
    let (wlo, whi) = ((predicted - 1.5 * PI).max(lo), (predicted + 1.5 * PI).min(hi));
    let none =
        VrdError::NoContact { alpha_rad: alpha, beta_lo_rad: predicted - 1.5 * PI, beta_hi_rad: predicted + 1.5 * PI };
    if !(whi > wlo) {
        return Err(none);
    }
    let steps = (((whi - wlo) / (PI / 48.0)).ceil() as usize).max(1);
    let mut best: Option<Contact> = None;
    let mut prev = wlo;
    for k in 1..=steps {
        let b = uniform(wlo, whi, steps + 1, k);
        if let Some(c) = upward(prev, b) {
            if best.as_ref().is_none_or(|o| (c.beta - predicted).abs() < (o.beta - predicted).abs()) {
                best = Some(c);
            }
        }
        prev = b;
    }
    best.ok_or(none)
}

/// Direct kinematics (paper eq. 5) of a drum surface given only as polar samples
/// `(β_i, ρ_i)` (drum frame, rad and m, see [`PolarProfile`] for the turn convention):
/// returns, for each drum angle in `alphas` (rad), the cable length pulled in from the
/// load side (m) relative to `alphas[0]`:
/// Δ(centreline arc length from `β_0` to the contact) + Δ(free length from the contact to
/// the pulley tangent point) − `r`·Δ(angle of the pulley tangent point).
///
/// The surface is interpolated by a not-a-knot cubic spline `ρ(β)`; the centreline is its
/// outward offset by `f`. The contact at each `α` is where the centreline's tangent line
/// touches the pulley circle (centre `R(α)·P_b1`, radius `r`) with the pulley on the drum's
/// side and ahead of the contact; the first contact is sought near `β = α + π/2`, the
/// following ones near the previous contact advanced by the change of `α`. The profile may be
/// extrapolated by half an end interval. Fails if no contact is found, or if the surface is
/// concave between the extreme contacts.
pub fn direct_kinematics(surface: &PolarProfile, geom: &DrumGeometry, alphas: &[f64]) -> Result<Vec<f64>, VrdError> {
    geom.validate()?;
    if let Some((index, &alpha_rad)) = alphas.iter().enumerate().find(|(_, a)| !a.is_finite()) {
        return Err(VrdError::InvalidAlpha { index, alpha_rad });
    }
    if alphas.is_empty() {
        return Ok(Vec::new());
    }
    let curve = ProfileCurve::new(surface, geom.cable_half_thickness_m);
    let mut contacts: Vec<Contact> = Vec::with_capacity(alphas.len());
    let mut prev: Option<(f64, f64)> = None;
    for &alpha in alphas {
        let (predicted, tracking) = match prev {
            Some((a0, b0)) => (b0 + (alpha - a0), true),
            None => (alpha + FRAC_PI_2, false),
        };
        let c = find_contact(&curve, geom, alpha, predicted, tracking)?;
        prev = Some((alpha, c.beta));
        contacts.push(c);
    }
    // The surface must be convex where the cable lies (between the extreme contacts).
    let (bmin, bmax) = min_max(contacts.iter().map(|c| c.beta));
    let (imin, imax) = (curve.spline.interval(bmin), curve.spline.interval(bmax));
    for &(k, beta) in &curve.min_curvature[imin..=imax] {
        let (rho, _, _) = curve.spline.eval(beta);
        if k * rho < -1e-9 {
            return Err(VrdError::ProfileNotConvex { beta_rad: beta, curvature_per_m: k });
        }
    }
    let r = geom.pulley_radius_m;
    let total = |c: &Contact| curve.arc_to(c.beta) + c.free_length - r * c.nu;
    let base = total(&contacts[0]);
    Ok(contacts.iter().map(|c| total(c) - base).collect())
}

/// Synthesizes the VRD for `law` over `[alpha_start_rad, alpha_end_rad]` with `points`
/// samples, feeds only the surface polar samples to [`direct_kinematics`] at
/// [`ROUND_TRIP_CHECKS`] uniformly spaced angles (both ends included; the others fall
/// between synthesis samples), and compares with `g(α) − g(α_start)`.
pub fn round_trip(
    geom: &DrumGeometry,
    law: impl Fn(f64) -> Jet,
    alpha_start_rad: f64,
    alpha_end_rad: f64,
    points: usize,
) -> Result<RoundTrip, VrdError> {
    let profile = synthesize(geom, &law, alpha_start_rad, alpha_end_rad, points)?;
    let g0 = law(alpha_start_rad).v;
    let wound_m = law(alpha_end_rad).v - g0;
    if !(wound_m.abs() > 0.0) {
        return Err(VrdError::DegenerateLaw { start_rad: alpha_start_rad, end_rad: alpha_end_rad, delta_m: wound_m });
    }
    let alphas: Vec<f64> =
        (0..ROUND_TRIP_CHECKS).map(|i| uniform(alpha_start_rad, alpha_end_rad, ROUND_TRIP_CHECKS, i)).collect();
    let dk = direct_kinematics(&profile.surface_polar(), geom, &alphas)?;
    let (mut max_abs_err_m, mut worst_alpha_rad) = (0.0_f64, alpha_start_rad);
    for (&a, &d) in alphas.iter().zip(&dk) {
        let err = (d - (law(a).v - g0)).abs();
        if err > max_abs_err_m || err.is_nan() {
            max_abs_err_m = err;
            worst_alpha_rad = a;
        }
    }
    Ok(RoundTrip {
        points,
        checks: ROUND_TRIP_CHECKS,
        wound_m,
        max_abs_err_m,
        max_rel_err: max_abs_err_m / wound_m.abs(),
        worst_alpha_rad,
        radius_range_m: profile.radius_range_m(),
        lever_arm_range_m: profile.lever_arm_range_m(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const C: f64 = 0.5;
    const D_L: f64 = 0.5;
    const R_LAW: f64 = 0.015;
    const R1: f64 = 0.01;

    /// The HMCM wound-cable law with the idle-pulley arcs neglected (prototype values).
    fn prototype_law(alpha: f64) -> Jet {
        let a = Jet::variable(alpha);
        let k = D_L * D_L - R_LAW * R_LAW;
        let l = ((a * R1 + k.sqrt()).sq() - k).sqrt();
        Jet::constant((4.0 * C * C + k).sqrt()) - ((2.0 * C - l).sq() + k).sqrt()
    }

    /// Drum angle at load distance `l_l` (m) under the same law.
    fn alpha_at(l_l: f64) -> f64 {
        let k = D_L * D_L - R_LAW * R_LAW;
        ((l_l * l_l + k).sqrt() - k.sqrt()) / R1
    }

    fn point_like() -> DrumGeometry {
        DrumGeometry { c_d_m: C, pulley_radius_m: 0.0, cable_half_thickness_m: 0.0 }
    }

    fn thick() -> DrumGeometry {
        DrumGeometry { c_d_m: C, pulley_radius_m: 0.015, cable_half_thickness_m: 0.0005 }
    }

    fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    #[test]
    fn geometry_validation_names_field_and_value() {
        let mut g = thick();
        assert!(g.validate().is_ok());
        g.c_d_m = 0.0;
        assert!(matches!(g.validate(), Err(VrdError::InvalidGeometry { field: "c_d_m", value, .. }) if value == 0.0));
        g = thick();
        g.pulley_radius_m = -0.01;
        assert!(
            matches!(g.validate(), Err(VrdError::InvalidGeometry { field: "pulley_radius_m", value, .. }) if value == -0.01)
        );
        g = thick();
        g.cable_half_thickness_m = f64::NAN;
        assert!(matches!(g.validate(), Err(VrdError::InvalidGeometry { field: "cable_half_thickness_m", .. })));
        let law = |a: f64| Jet::variable(a) * 0.02;
        assert!(matches!(synthesize(&thick(), law, 1.0, 1.0, 10), Err(VrdError::InvalidRange { .. })));
        assert!(matches!(synthesize(&thick(), law, 0.0, 1.0, 1), Err(VrdError::TooFewPoints { points: 1, .. })));
    }

    #[test]
    fn spline_reproduces_cubics_exactly() {
        let x = [0.0, 0.3, 0.45, 1.0, 1.7, 1.9, 2.6];
        let p = |t: f64| 0.5 - 0.2 * t + 0.7 * t * t - 0.3 * t * t * t;
        let y: Vec<f64> = x.iter().map(|&t| p(t)).collect();
        let s = CubicSpline::not_a_knot(&x, &y);
        for k in 0..=100 {
            let t = -0.1 + 2.8 * k as f64 / 100.0;
            let (v, d1, d2) = s.eval(t);
            assert!((v - p(t)).abs() < 1e-12, "value at {t}");
            assert!((d1 - (-0.2 + 1.4 * t - 0.9 * t * t)).abs() < 1e-11, "slope at {t}");
            assert!((d2 - (1.4 - 1.8 * t)).abs() < 1e-10, "curvature at {t}");
        }
    }

    #[test]
    fn constant_law_gives_a_circle_of_radius_k_minus_f() {
        let k = 0.02;
        let law = |a: f64| Jet::variable(a) * k;
        let g = thick();
        let p = synthesize(&g, law, 0.0, 20.0, 400).unwrap();
        let f = g.cable_half_thickness_m;
        for s in p.samples() {
            assert!((s.rho_m - (k - f)).abs() < 1e-15);
            assert!((dist(s.centreline_m, [0.0, 0.0]) - k).abs() < 1e-15);
            assert!((s.ds_dalpha_m_per_rad - k).abs() < 1e-12);
            assert!((s.centreline_curvature_radius_m - k).abs() < 1e-12);
            let cs = (C * C - (g.pulley_radius_m - k).powi(2)).sqrt();
            assert!((s.free_length_m - cs).abs() < 1e-15);
        }
        let rt = round_trip(&g, law, 0.0, 20.0, 400).unwrap();
        assert!(rt.max_rel_err < 1e-10, "{rt:?}");
        // An independent hand-made circle, not from the synthesis.
        let n = 300;
        let beta: Vec<f64> = (0..n).map(|i| -1.0 + 30.0 * i as f64 / (n - 1) as f64).collect();
        let rho = vec![k - f; n];
        let surf = PolarProfile::new(beta, rho).unwrap();
        let alphas = [0.0, 1.0, 5.5, 13.25, 2.0];
        let dk = direct_kinematics(&surf, &g, &alphas).unwrap();
        for (a, d) in alphas.iter().zip(dk) {
            assert!((d - k * a).abs() < 1e-12, "α = {a}: {d} vs {}", k * a);
        }
    }

    /// Checks the synthesis against finite differences of its own points and against the
    /// length identity integrated numerically.
    fn check_synthesis_consistency(g: &DrumGeometry, law: impl Fn(f64) -> Jet, a0: f64, a1: f64) {
        let n = 2001;
        let p = synthesize(g, &law, a0, a1, n).unwrap();
        let s = p.samples();
        let da = (a1 - a0) / (n - 1) as f64;
        for i in (1..n - 1).step_by(50) {
            let c = &s[i];
            // dQ/dα (central difference, step δ) is along the line tangent t with speed ds/dα.
            let delta = 1e-5;
            let m = sample_at(g, &law, c.alpha_rad - delta).unwrap();
            let q = sample_at(g, &law, c.alpha_rad + delta).unwrap();
            let dq = [
                (q.centreline_m[0] - m.centreline_m[0]) / (2.0 * delta),
                (q.centreline_m[1] - m.centreline_m[1]) / (2.0 * delta),
            ];
            let t = [-c.psi_rad.sin(), c.psi_rad.cos()];
            let along = dq[0] * t[0] + dq[1] * t[1];
            let across = dq[0] * t[1] - dq[1] * t[0];
            assert!((along - c.ds_dalpha_m_per_rad).abs() < 1e-6 * c.ds_dalpha_m_per_rad, "ds at {}", c.alpha_rad);
            assert!(across.abs() < 1e-6 * c.ds_dalpha_m_per_rad, "envelope at {}", c.alpha_rad);
            // Free length is the distance Q → D, and the line Q–D is tangent to the pulley.
            assert!((dist(c.centreline_m, c.pulley_tangent_point_m) - c.free_length_m).abs() < 1e-12);
            let pc = g.pulley_centre_in_drum_frame(c.alpha_rad);
            assert!((dist(pc, c.pulley_tangent_point_m) - g.pulley_radius_m).abs() < 1e-12);
            // Lever arm of the line about the axis is g'.
            let n_vec = [c.psi_rad.cos(), c.psi_rad.sin()];
            let lever = c.centreline_m[0] * n_vec[0] + c.centreline_m[1] * n_vec[1];
            assert!((lever - law(c.alpha_rad).d1).abs() < 1e-15);
            // The surface is f inside the centreline.
            assert!((dist(c.surface_m, c.centreline_m) - g.cable_half_thickness_m).abs() < 1e-15);
        }
        // Length identity with the arc length from Simpson's rule on ds/dα.
        let mut arc = 0.0;
        for i in (0..n - 1).step_by(2) {
            arc += da / 3.0
                * (s[i].ds_dalpha_m_per_rad + 4.0 * s[i + 1].ds_dalpha_m_per_rad + s[i + 2].ds_dalpha_m_per_rad);
        }
        let (first, last) = (&s[0], &s[n - 1]);
        let lhs = last.g_m - first.g_m;
        let rhs = arc + (last.free_length_m - first.free_length_m) - g.pulley_radius_m * (last.nu_rad - first.nu_rad);
        assert!((lhs - rhs).abs() < 1e-9 * lhs.abs(), "{lhs} vs {rhs}");
    }

    #[test]
    fn archimedean_law_is_consistent_and_round_trips() {
        let law = |a: f64| {
            let x = Jet::variable(a);
            x * 0.01 + x.sq() * 0.0005
        };
        for g in [point_like(), thick()] {
            check_synthesis_consistency(&g, law, 0.0, 20.0);
            let rt = round_trip(&g, law, 0.0, 20.0, 4000).unwrap();
            assert!(rt.max_rel_err < 1e-8, "{rt:?}");
        }
    }

    #[test]
    fn prototype_law_synthesis_is_consistent() {
        let (a0, a1) = (alpha_at(0.15), alpha_at(0.85));
        check_synthesis_consistency(&point_like(), prototype_law, a0, a1);
        check_synthesis_consistency(&thick(), prototype_law, a0, a1);
    }

    #[test]
    fn point_like_case_matches_the_papers_corrected_formulas() {
        let g = point_like();
        let (a0, a1) = (alpha_at(0.15), alpha_at(0.85));
        let p = synthesize(&g, prototype_law, a0, a1, 200).unwrap();
        for s in p.samples() {
            let j = prototype_law(s.alpha_rad);
            let gamma = (j.d1 / C).acos();
            let dgamma = -j.d2 / (C * C - j.d1 * j.d1).sqrt();
            let lt = C * gamma.sin() / (1.0 - dgamma);
            assert!((s.free_length_m - lt).abs() < 1e-13);
            assert!((s.nu_rad - (PI - gamma)).abs() < 1e-13);
        }
    }

    #[test]
    fn prototype_round_trip_point_like_and_thick() {
        let (a0, a1) = (alpha_at(0.15), alpha_at(0.85));
        for g in [point_like(), thick()] {
            let t = std::time::Instant::now();
            let rt = round_trip(&g, prototype_law, a0, a1, 8000).unwrap();
            eprintln!("{g:?}: α ∈ [{a0:.4}, {a1:.4}] rad, {rt:?}, {:?}", t.elapsed());
            assert!(rt.max_rel_err < 1e-8, "{rt:?}");
        }
    }

    #[test]
    fn round_trip_converges_with_the_sample_count_and_sees_perturbations() {
        // The direct kinematics is not tautological: coarse profiles give visible errors
        // that shrink like the spline's h⁴.
        let (a0, a1) = (alpha_at(0.15), alpha_at(0.85));
        let coarse = round_trip(&thick(), prototype_law, a0, a1, 40).unwrap().max_rel_err;
        let finer = round_trip(&thick(), prototype_law, a0, a1, 160).unwrap().max_rel_err;
        let fine = round_trip(&thick(), prototype_law, a0, a1, 640).unwrap().max_rel_err;
        assert!(coarse > 1e-5 && finer < coarse / 50.0 && fine < finer / 50.0, "{coarse} {finer} {fine}");
        // Scaling the surface radius by 1 + 1e-6 changes the wound length by about 1e-6 of it.
        let p = synthesize(&thick(), prototype_law, a0, a1, 2000).unwrap();
        let sp = p.surface_polar();
        let scaled =
            PolarProfile::new(sp.beta_rad().to_vec(), sp.rho_m().iter().map(|r| r * (1.0 + 1e-6)).collect()).unwrap();
        let d = direct_kinematics(&sp, &thick(), &[a0, a1]).unwrap()[1];
        let ds = direct_kinematics(&scaled, &thick(), &[a0, a1]).unwrap()[1];
        assert!((ds - d) > 0.5e-6 * d && (ds - d) < 1.5e-6 * d, "{d} {ds}");
    }

    #[test]
    fn direct_kinematics_does_not_depend_on_the_order_of_alphas() {
        let (a0, a1) = (alpha_at(0.15), alpha_at(0.85));
        let p = synthesize(&thick(), prototype_law, a0, a1, 4000).unwrap();
        let sp = p.surface_polar();
        // Forward, then scrambled with jumps of several turns.
        let fwd: Vec<f64> = (0..40).map(|i| a0 + (a1 - a0) * i as f64 / 39.0).collect();
        let scrambled: Vec<f64> = [0, 39, 7, 30, 1, 22, 15, 38, 3].iter().map(|&i| fwd[i]).collect();
        let d_fwd = direct_kinematics(&sp, &thick(), &fwd).unwrap();
        let d_scr = direct_kinematics(&sp, &thick(), &scrambled).unwrap();
        for (k, &i) in [0usize, 39, 7, 30, 1, 22, 15, 38, 3].iter().enumerate() {
            assert!((d_scr[k] - d_fwd[i]).abs() < 1e-13, "α = {}", fwd[i]);
            assert!((d_fwd[i] - (prototype_law(fwd[i]).v - prototype_law(a0).v)).abs() < 1e-12);
        }
    }

    #[test]
    fn infeasible_law_reports_condition_and_numbers() {
        let law = |a: f64| Jet::variable(a) * 0.6;
        let err = synthesize(&point_like(), law, 0.0, 1.0, 10).unwrap_err();
        assert!(matches!(
            err,
            VrdError::Infeasible { alpha_rad, reason: Infeasibility::PulleyOutOfReach { lever_arm_m, c_d_m, .. } }
                if alpha_rad == 0.0 && lever_arm_m == 0.6 && c_d_m == C
        ));
        // Lever arm below the half-thickness.
        let law = |a: f64| {
            let x = Jet::variable(a);
            x * 0.0004 + x * x * x * 0.001
        };
        let err = synthesize(&thick(), law, 0.0, 1.0, 10).unwrap_err();
        assert!(matches!(err, VrdError::Infeasible { reason: Infeasibility::LeverArmBelowHalfThickness { .. }, .. }));
        // A law not finite (sqrt of a negative number) beyond α = 1.
        let law = |a: f64| (1.0 - Jet::variable(a)).sqrt() * -0.1;
        let err = synthesize(&point_like(), law, 0.0, 2.0, 11).unwrap_err();
        assert!(matches!(err, VrdError::Infeasible { reason: Infeasibility::LawNotFinite { .. }, .. }), "{err}");
    }

    #[test]
    fn feasible_range_finds_the_reach_limit() {
        // h = 0.1 + 0.05 α reaches c = 0.5 at α = 8 (r = 0).
        let law = |a: f64| {
            let x = Jet::variable(a);
            x * 0.1 + x.sq() * 0.025
        };
        let fr = feasible_range(&point_like(), law, 0.0, 10.0, 101).unwrap();
        assert_eq!(fr.intervals.len(), 1, "{fr:?}");
        let (s, e) = fr.intervals[0];
        assert_eq!(s, 0.0);
        assert!((e - 8.0).abs() < 1e-9, "{e}");
        assert!(fr.containing(1.0, 7.9).is_some());
        assert!(fr.containing(1.0, 8.1).is_none());
        assert_eq!(fr.largest(), Some((s, e)));
        let (lo, hi) = fr.lever_arm_range_m.unwrap();
        assert!((lo - 0.1).abs() < 1e-12 && (hi - 0.5).abs() < 1e-9);
        // With a pulley of radius r the reach is |h − r| < c: h < 0.5 + r.
        let g = DrumGeometry { pulley_radius_m: 0.02, ..point_like() };
        let fr = feasible_range(&g, law, 0.0, 10.0, 101).unwrap();
        assert!((fr.intervals[0].1 - 8.4).abs() < 1e-9, "{fr:?}");
    }

    #[test]
    fn prototype_feasible_range_covers_the_working_area() {
        let (a0, a1) = (alpha_at(0.15), alpha_at(0.85));
        let fr = feasible_range(&thick(), prototype_law, 0.0, 70.0, 1401).unwrap();
        let (s, e) = fr.containing(a0, a1).expect("working area feasible");
        // Below: the line stops advancing (ψ' → 0, the contact runs off to infinity);
        // above: the centreline bends tighter than the cable half-thickness.
        assert!(s > 0.0 && s < a0 && e > a1 && e < 70.0, "{fr:?}");
        assert!(matches!(
            sample_at(&thick(), prototype_law, 0.5 * s),
            Err(VrdError::Infeasible { reason: Infeasibility::LineNotAdvancing { .. }, .. })
        ));
        assert!(matches!(
            sample_at(&thick(), prototype_law, 0.5 * (e + 70.0)),
            Err(VrdError::Infeasible {
                reason: Infeasibility::CurvatureTooTight { .. } | Infeasibility::WindingRateNotPositive { .. },
                ..
            })
        ));
        // Over the working area the drum radius runs from about 3 mm to 30 mm.
        let p = synthesize(&thick(), prototype_law, a0, a1, 1000).unwrap();
        let (rmin, rmax) = p.radius_range_m();
        assert!(rmin > 0.002 && rmin < 0.004 && rmax > 0.025 && rmax < 0.035, "{rmin} {rmax}");
    }

    #[test]
    fn direct_kinematics_rejects_bad_input() {
        assert!(matches!(
            PolarProfile::new(vec![0.0, 1.0, 1.0], vec![0.1, 0.1, 0.1]),
            Err(VrdError::InvalidProfile { index: 2, .. })
        ));
        assert!(matches!(
            PolarProfile::new(vec![0.0, 1.0], vec![0.1, -0.1]),
            Err(VrdError::InvalidProfile { index: 1, .. })
        ));
        assert!(matches!(PolarProfile::new(vec![0.0], vec![0.1]), Err(VrdError::TooFewPoints { .. })));
        assert!(matches!(PolarProfile::new(vec![0.0, 1.0], vec![0.1]), Err(VrdError::InvalidProfile { .. })));
        let surf = PolarProfile::new(vec![0.0, 1.0, 2.0, 3.0], vec![0.02; 4]).unwrap();
        assert!(matches!(
            direct_kinematics(&surf, &thick(), &[0.5, f64::NAN]),
            Err(VrdError::InvalidAlpha { index: 1, .. })
        ));
        // The profile does not reach the contact at α = 10.
        assert!(matches!(direct_kinematics(&surf, &thick(), &[0.5, 10.0]), Err(VrdError::NoContact { .. })));
        assert_eq!(direct_kinematics(&surf, &thick(), &[]).unwrap(), Vec::<f64>::new());
    }
}
