//! The crane as the planner sees it: per-axis kinematics (tabulated for speed), limits,
//! the swing mode each axis excites, and the masses the modules carry.
//!
//! # Axes and swing modes (DESIGN.md §3.8)
//! - Axis **x**: drum angle `α_x` of HMCM 3 moves the load along x relative to the frame,
//!   `x = f⁻¹₃(α_x)`. It excites the **x swing**: the frame, with the load, swings along x
//!   out of the planes of HMCMs 1/2, a translating pendulum of length `ℓ_x = d_L` of
//!   HMCMs 1/2. Along the pendulum's tangent only gravity acts on frame + load, so
//!   `(M_f + m) ℓ_x φ̈_x = −(M_f + m) g sin φ_x − m ẍ cos φ_x` (plus a second-order term of
//!   the y swing, see [`crate::dynamics`]), i.e. linearized
//!   `φ̈_x = −(g/ℓ_x) φ_x − c ẍ / ℓ_x` with the **gain** `c = m / (M_f + m)`.
//! - Axis **y**: drum angle `α_y` of HMCMs 1/2 moves the frame along y, `y = f⁻¹₁₂(α_y)`.
//!   It excites the **y swing**: the load swings along y out of HMCM 3's plane about the
//!   line through HMCM 3's pulleys, length `ℓ_y = d_L` of HMCM 3, gain 1:
//!   `φ̈_y = −(g/ℓ_y) φ_y − ÿ / ℓ_y`.
//!
//! In this linear model the two axes are independent; they share only the time grid.
//!
//! # Kinematics
//! `x(α)` and its first three derivatives come from a quintic Hermite table built once from
//! the exact kinematics of `cbrc_model::hmcm` (values, `dx/dα`, `d²x/dα²` at the nodes);
//! the tests check it against the exact model and finite differences.
//!
//! # Step ripple
//! The drums turn in motor steps, not smoothly. A step pays a cable out (or in) by its lever
//! arm times the step angle in a millisecond or two, far faster than the load can follow on
//! the stiff cables, so the cable's tension jumps by `EA / L0 · |du/dα| · Δα` and rings about
//! its smooth value with about that amplitude (`|du/dα|` is the VRD's lever arm `g'(α)` for
//! cable 1, the constant drum's radius `r1` for cable 2; `L0` the free length). The planner
//! keeps every cable that much above `tension_min_n` (times `step_ripple_factor`), so that the
//! ringing of a step does not slacken it: [`AxisModel::step_ripple_n`], tabulated by position.

use crate::error::PlannerError;
use cbrc_model::config::{Axis, CraneConfig, PerAxis};
use cbrc_model::hmcm::{ArcModel, Hmcm};
use serde::{Deserialize, Serialize};

/// Standard gravity (m/s²).
pub const G_M_S2: f64 = cbrc_model::statics::G_M_PER_S2;

/// Drum-angle limits of one axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisLimits {
    /// Lowest drum angle of the working range (rad).
    pub alpha_min_rad: f64,
    /// Highest drum angle of the working range (rad).
    pub alpha_max_rad: f64,
    /// Largest drum speed (rad/s).
    pub dalpha_max_rad_s: f64,
    /// Largest drum acceleration (rad/s²).
    pub ddalpha_max_rad_s2: f64,
    /// Largest drum jerk (rad/s³).
    pub jerk_max_rad_s3: f64,
}

/// A swing mode: `φ̈ = −(g/ℓ) φ − 2ζω φ̇ − gain · a / ℓ` with `a` the exciting acceleration (m/s²).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SwingMode {
    /// Pendulum length `ℓ` (m).
    pub length_m: f64,
    /// Dimensionless gain of the exciting acceleration (1 for the load; `m/(M_f+m)` for the frame).
    pub gain: f64,
    /// Viscous damping ratio `ζ` (dimensionless, ≥ 0).
    pub damping_ratio: f64,
}

impl SwingMode {
    /// Natural angular frequency `sqrt(g/ℓ)` (rad/s).
    pub fn omega_rad_s(&self) -> f64 {
        (G_M_S2 / self.length_m).sqrt()
    }

    /// Natural period `2π sqrt(ℓ/g)` (s).
    pub fn period_s(&self) -> f64 {
        std::f64::consts::TAU / self.omega_rad_s()
    }

    /// Horizontal amplitude of the free oscillation of state `(φ, φ̇)` (m), small-angle.
    pub fn amplitude_m(&self, phi_rad: f64, dphi_rad_s: f64) -> f64 {
        self.length_m * phi_rad.hypot(dphi_rad_s / self.omega_rad_s())
    }
}

/// `x(α)` and its derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kin {
    /// Position (m).
    pub x_m: f64,
    /// `dx/dα` (m/rad).
    pub d1: f64,
    /// `d²x/dα²` (m/rad²).
    pub d2: f64,
    /// `d³x/dα³` (m/rad³).
    pub d3: f64,
}

impl Kin {
    /// Kinematic acceleration `ẍ = x' α̈ + x'' α̇²` (m/s²).
    pub fn accel(&self, dalpha_rad_s: f64, ddalpha_rad_s2: f64) -> f64 {
        self.d1 * ddalpha_rad_s2 + self.d2 * dalpha_rad_s * dalpha_rad_s
    }
}

/// Quintic Hermite table of `x(α)` on a uniform α grid.
#[derive(Debug, Clone, PartialEq)]
struct KinTable {
    alpha0_rad: f64,
    step_rad: f64,
    /// Polynomial coefficients in the local variable `t ∈ [0, 1]` of each interval.
    coef: Vec<[f64; 6]>,
}

impl KinTable {
    fn build(geom: &Hmcm, alpha_lo: f64, alpha_hi: f64, intervals: usize) -> Result<Self, String> {
        let step = (alpha_hi - alpha_lo) / intervals as f64;
        let mut nodes = Vec::with_capacity(intervals + 1);
        for i in 0..=intervals {
            let a = alpha_lo + step * i as f64;
            let j = geom.forward_kinematics(a, ArcModel::Exact).map_err(|e| e.to_string())?;
            nodes.push([j.v, j.d1 * step, j.d2 * step * step]);
        }
        let coef = nodes
            .windows(2)
            .map(|w| {
                let ([p0, m0, a0], [p1, m1, a1]) = (w[0], w[1]);
                let dp = p1 - p0;
                [
                    p0,
                    m0,
                    0.5 * a0,
                    10.0 * dp - 6.0 * m0 - 4.0 * m1 - 1.5 * a0 + 0.5 * a1,
                    -15.0 * dp + 8.0 * m0 + 7.0 * m1 + 1.5 * a0 - a1,
                    6.0 * dp - 3.0 * m0 - 3.0 * m1 - 0.5 * a0 + 0.5 * a1,
                ]
            })
            .collect();
        Ok(Self { alpha0_rad: alpha_lo, step_rad: step, coef })
    }

    fn range(&self) -> (f64, f64) {
        (self.alpha0_rad, self.alpha0_rad + self.step_rad * self.coef.len() as f64)
    }

    fn eval(&self, alpha: f64) -> Option<Kin> {
        let u = (alpha - self.alpha0_rad) / self.step_rad;
        if !u.is_finite() || u < -1e-9 || u > self.coef.len() as f64 + 1e-9 {
            return None;
        }
        let i = (u.floor().max(0.0) as usize).min(self.coef.len() - 1);
        let t = u - i as f64;
        let c = &self.coef[i];
        let p = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
        let d1 = c[1] + t * (2.0 * c[2] + t * (3.0 * c[3] + t * (4.0 * c[4] + t * 5.0 * c[5])));
        let d2 = 2.0 * c[2] + t * (6.0 * c[3] + t * (12.0 * c[4] + t * 20.0 * c[5]));
        let d3 = 6.0 * c[3] + t * (24.0 * c[4] + t * 60.0 * c[5]);
        let s = self.step_rad;
        Some(Kin { x_m: p, d1: d1 / s, d2: d2 / (s * s), d3: d3 / (s * s * s) })
    }
}

/// Tension ripple of one motor step of each cable of a module, tabulated over the position
/// (linear interpolation; constant beyond the ends).
#[derive(Debug, Clone, PartialEq)]
struct RippleTable {
    x0_m: f64,
    step_m: f64,
    /// `[cable 1, cable 2]` at each node (N).
    nodes: Vec<[f64; 2]>,
}

/// Intervals of the ripple table over the tabulated position range (the ripple is smooth).
const RIPPLE_INTERVALS: usize = 240;

impl RippleTable {
    /// The immediate tension change of one step of `drum_rad_per_step` at each position of
    /// `[x_lo, x_hi]`: `EA / L0_i · |du_i/dα| · Δα` (see the module's header).
    fn build(geom: &Hmcm, ea_n: f64, drum_rad_per_step: f64, x_lo: f64, x_hi: f64) -> Result<Self, String> {
        let step_m = (x_hi - x_lo) / RIPPLE_INTERVALS as f64;
        let mut nodes = Vec::with_capacity(RIPPLE_INTERVALS + 1);
        for i in 0..=RIPPLE_INTERVALS {
            let x = x_lo + step_m * i as f64;
            let alpha = geom.inverse_kinematics(x, ArcModel::Exact).map_err(|e| e.to_string())?.v;
            let (l1, l2) = cbrc_model::elastic::free_lengths_m(geom, alpha).map_err(|e| e.to_string())?;
            let lever1 = geom.wound_cable(alpha, ArcModel::Exact).map_err(|e| e.to_string())?.d1.abs();
            let lever2 = geom.crd_radius_m;
            nodes.push([ea_n / l1 * lever1 * drum_rad_per_step, ea_n / l2 * lever2 * drum_rad_per_step]);
        }
        Ok(Self { x0_m: x_lo, step_m, nodes })
    }

    fn eval(&self, x_m: f64) -> [f64; 2] {
        let last = self.nodes.len() - 1;
        let u = ((x_m - self.x0_m) / self.step_m).clamp(0.0, last as f64);
        if !u.is_finite() {
            return self.nodes.iter().fold([0.0f64; 2], |m, n| [m[0].max(n[0]), m[1].max(n[1])]);
        }
        let i = (u.floor() as usize).min(last.saturating_sub(1));
        let t = u - i as f64;
        let (a, b) = (self.nodes[i], self.nodes[(i + 1).min(last)]);
        [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
    }
}

/// One axis of the crane as the planner sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisModel {
    /// Which axis.
    pub axis: Axis,
    /// The module geometry that maps the drum angle to the position.
    pub geom: Hmcm,
    /// Lower end of the working range in the module frame (m).
    pub working_min_m: f64,
    /// Upper end of the working range (m).
    pub working_max_m: f64,
    /// Drum-angle limits (the α range is that of the working range).
    pub limits: AxisLimits,
    /// The swing mode this axis excites.
    pub swing: SwingMode,
    /// Drum angle of one motor step (rad).
    pub step_rad: f64,
    table: KinTable,
    ripple: RippleTable,
}

impl AxisModel {
    /// Axis name ("x" or "y").
    pub fn name(&self) -> &'static str {
        self.axis.name()
    }

    /// `x(α)` and its first three derivatives; an error outside the tabulated range
    /// (the working range plus a margin).
    pub fn kin(&self, alpha_rad: f64) -> Result<Kin, PlannerError> {
        self.table.eval(alpha_rad).ok_or_else(|| {
            let (lo, hi) = self.table.range();
            PlannerError::Kinematics {
                axis: self.name(),
                detail: format!(
                    "alpha = {} rad is outside the planner's range [{lo:.4}, {hi:.4}] rad",
                    cbrc_model::num::Num(alpha_rad)
                ),
            }
        })
    }

    /// Tension ripple of one motor step of this axis at position `x_m`, `[cable 1, cable 2]`
    /// of its module(s) (N): the amplitude a step rings each cable's tension by (see the
    /// module's header), not yet scaled by `step_ripple_factor`.
    pub fn step_ripple_n(&self, x_m: f64) -> [f64; 2] {
        self.ripple.eval(x_m)
    }

    /// Drum angle of a position in the working range (exact inverse kinematics, rad).
    pub fn alpha_of(&self, x_m: f64, which: &'static str) -> Result<f64, PlannerError> {
        if !(x_m.is_finite() && x_m >= self.working_min_m - 1e-12 && x_m <= self.working_max_m + 1e-12) {
            return Err(PlannerError::OutsideWorkspace {
                which,
                axis: self.name(),
                value_m: x_m,
                min_m: self.working_min_m,
                max_m: self.working_max_m,
            });
        }
        self.geom
            .inverse_kinematics(x_m, ArcModel::Exact)
            .map(|j| j.v)
            .map_err(|e| PlannerError::Kinematics { axis: self.name(), detail: e.to_string() })
    }

    /// Position of a drum angle (exact forward kinematics, m).
    pub fn position_of(&self, alpha_rad: f64) -> Result<f64, PlannerError> {
        self.geom
            .forward_kinematics(alpha_rad, ArcModel::Exact)
            .map(|j| j.v)
            .map_err(|e| PlannerError::Kinematics { axis: self.name(), detail: e.to_string() })
    }
}

/// The crane as the planner sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct CraneModel {
    /// The two axes.
    pub axes: PerAxis<AxisModel>,
    /// Payload mass `m` (kg).
    pub load_mass_kg: f64,
    /// Frame mass `M_f` (kg).
    pub frame_mass_kg: f64,
    /// Lowest tension of any cable in a plan (N).
    pub tension_min_n: f64,
    /// Highest tension of any cable (N).
    pub tension_max_n: f64,
    /// Scale of the step ripple kept above `tension_min_n` (dimensionless; the planner sets it
    /// from its `step_ripple_factor`; 0 from the configuration alone).
    pub step_ripple_factor: f64,
    /// Distance of HMCMs 1 (at −x) and 2 (at +x) from the frame's centre (m): the lever arm of
    /// the split of the frame's support between them. The configuration has no such key:
    /// default 0.5 m (assumption, the plant simulator's default).
    pub frame_half_width_m: f64,
}

/// Damping ratio of both swing modes: the configuration has no such key; 0.002 (assumption,
/// the plant simulator's default; "swing is damped very little", DESIGN.md §3.8).
pub const DEFAULT_SWING_DAMPING: f64 = 0.002;

/// Effective pendulum length of the bodies hung from the module(s) of `axis` (m): the depth
/// `d_L` plus the static sag of the elastic cables under `mass_kg` per module, at the
/// middle of the working range (about 0.5 mm on the prototype, a 0.1 % shift of the
/// swing frequency, which a zero-residual plan of a long move would otherwise feel).
pub fn effective_length_m(cfg: &CraneConfig, axis: Axis, mass_kg: f64) -> f64 {
    let mc = cfg.modules.get(axis);
    let geom = mc.hmcm();
    let mid = 0.5 * (mc.working_min_m + mc.working_max_m);
    let sag = geom
        .inverse_kinematics(mid, ArcModel::Exact)
        .ok()
        .and_then(|a| cbrc_model::elastic::stretched_position(&geom, &mc.elasticity(), a.v, mass_kg).ok())
        .map(|(p, _)| -p[1] - geom.d_l_m)
        .filter(|s| s.is_finite() && *s >= 0.0 && *s < 0.1 * geom.d_l_m)
        .unwrap_or(0.0);
    geom.d_l_m + sag
}

/// A swing mode with the configuration's measured values (`[swing.x]`, `[swing.y]`, written
/// by `cbrc calibrate swing`) in place of the predicted ones: a measured undamped frequency
/// `f₀` sets the equivalent length `g / (2π f₀)²`, a measured damping ratio replaces the
/// assumed one.
pub fn measured_swing(cfg: &CraneConfig, mode: Axis, predicted: SwingMode) -> SwingMode {
    let m = cfg.swing.get(mode);
    let length_m = m.frequency_hz.map(|f| G_M_S2 / (std::f64::consts::TAU * f).powi(2)).unwrap_or(predicted.length_m);
    SwingMode { length_m, damping_ratio: m.damping_ratio.unwrap_or(predicted.damping_ratio), ..predicted }
}

/// Number of table intervals over the α range of an axis.
const TABLE_INTERVALS: usize = 1200;

impl CraneModel {
    /// Builds the model from a validated configuration.
    pub fn from_config(cfg: &CraneConfig) -> Result<Self, PlannerError> {
        cfg.validate("<planner>").map_err(|e| PlannerError::Config(e.to_string()))?;
        let m = cfg.load.mass_kg;
        let mf = cfg.frame.mass_kg;
        let build = |axis: Axis, swing: SwingMode| -> Result<AxisModel, PlannerError> {
            let mc = cfg.modules.get(axis);
            let ac = cfg.axes.get(axis);
            let geom = mc.hmcm();
            geom.validate().map_err(|e| PlannerError::Config(e.to_string()))?;
            let kin_err =
                |e: cbrc_model::hmcm::HmcmError| PlannerError::Kinematics { axis: axis.name(), detail: e.to_string() };
            // α decreases with x: the working range's upper end is the lowest angle.
            let alpha_min = geom.inverse_kinematics(mc.working_max_m, ArcModel::Exact).map_err(kin_err)?.v;
            let alpha_max = geom.inverse_kinematics(mc.working_min_m, ArcModel::Exact).map_err(kin_err)?.v;
            // Table over the working range plus a margin, kept inside the open span.
            let c = geom.c_d_m;
            let x_hi = (mc.working_max_m + 0.1 * c).min(mc.working_max_m + 0.5 * (c - mc.working_max_m));
            let x_lo = (mc.working_min_m - 0.1 * c).max(mc.working_min_m - 0.5 * (mc.working_min_m + c));
            let a_lo = geom.inverse_kinematics(x_hi, ArcModel::Exact).map_err(kin_err)?.v;
            let a_hi = geom.inverse_kinematics(x_lo, ArcModel::Exact).map_err(kin_err)?.v;
            let table = KinTable::build(&geom, a_lo, a_hi, TABLE_INTERVALS)
                .map_err(|detail| PlannerError::Kinematics { axis: axis.name(), detail })?;
            let ripple = RippleTable::build(&geom, mc.cable_ea_n, ac.drum_rad_per_step(), x_lo, x_hi)
                .map_err(|detail| PlannerError::Kinematics { axis: axis.name(), detail })?;
            Ok(AxisModel {
                axis,
                geom,
                working_min_m: mc.working_min_m,
                working_max_m: mc.working_max_m,
                limits: AxisLimits {
                    alpha_min_rad: alpha_min,
                    alpha_max_rad: alpha_max,
                    dalpha_max_rad_s: ac.dalpha_max_rad_s,
                    ddalpha_max_rad_s2: ac.ddalpha_max_rad_s2,
                    jerk_max_rad_s3: ac.jerk_max_rad_s3,
                },
                swing,
                step_rad: ac.drum_rad_per_step(),
                table,
                ripple,
            })
        };
        // x swing: frame + load on HMCMs 1/2 (length d_L of the y modules plus the static
        // stretch), gain m/(M_f+m).
        let x_swing = measured_swing(
            cfg,
            Axis::X,
            SwingMode {
                length_m: effective_length_m(cfg, Axis::Y, 0.5 * (mf + m)),
                gain: m / (mf + m),
                damping_ratio: DEFAULT_SWING_DAMPING,
            },
        );
        // y swing: the load on HMCM 3 (length d_L of the x module plus the stretch), gain 1.
        let y_swing = measured_swing(
            cfg,
            Axis::Y,
            SwingMode {
                length_m: effective_length_m(cfg, Axis::X, m),
                gain: 1.0,
                damping_ratio: DEFAULT_SWING_DAMPING,
            },
        );
        Ok(Self {
            axes: PerAxis { x: build(Axis::X, x_swing)?, y: build(Axis::Y, y_swing)? },
            load_mass_kg: m,
            frame_mass_kg: mf,
            tension_min_n: cfg.limits.tension_min_n,
            tension_max_n: cfg.limits.tension_max_n,
            step_ripple_factor: 0.0,
            // HMCMs 1/2's planes at the ends of HMCM 3's span (its pulleys at the attachment
            // points), as the simulator and the estimator take them.
            frame_half_width_m: cfg.modules.x.c_d_m,
        })
    }

    /// One axis.
    pub fn axis(&self, axis: Axis) -> &AxisModel {
        self.axes.get(axis)
    }

    /// The modelled step ripple of every cable (in [`crate::dynamics::Tensions`] order: HMCM
    /// 1's cables 1 and 2, HMCM 2's, HMCM 3's) with the x axis at `x_m` and the y axis at `y_m`,
    /// not scaled by `step_ripple_factor` (N).
    pub fn one_step_ripple_n(&self, x_m: f64, y_m: f64) -> [f64; 6] {
        let [y1, y2] = self.axes.y.step_ripple_n(y_m);
        let [x1, x2] = self.axes.x.step_ripple_n(x_m);
        [y1, y2, y1, y2, x1, x2]
    }

    /// [`Self::one_step_ripple_n`] times `step_ripple_factor` (N): what the plans keep above
    /// `tension_min_n`.
    pub fn step_ripple_n(&self, x_m: f64, y_m: f64) -> [f64; 6] {
        self.one_step_ripple_n(x_m, y_m).map(|r| self.step_ripple_factor * r)
    }

    /// The gain of the x swing for a load mass `m` (kg): `m / (M_f + m)`.
    pub fn x_gain_for_mass(&self, load_mass_kg: f64) -> f64 {
        load_mass_kg / (self.frame_mass_kg + load_mass_kg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> CraneModel {
        CraneModel::from_config(&CraneConfig::prototype()).unwrap()
    }

    #[test]
    fn table_matches_exact_kinematics_and_finite_differences() {
        let m = model();
        for axis in [Axis::X, Axis::Y] {
            let a = m.axis(axis);
            let (lo, hi) = (a.limits.alpha_min_rad, a.limits.alpha_max_rad);
            for i in 0..=97 {
                let alpha = lo + (hi - lo) * i as f64 / 97.0;
                let k = a.kin(alpha).unwrap();
                let exact = a.geom.forward_kinematics(alpha, ArcModel::Exact).unwrap();
                assert!((k.x_m - exact.v).abs() < 1e-12, "x at {alpha}: {} vs {}", k.x_m, exact.v);
                assert!((k.d1 - exact.d1).abs() < 1e-10, "d1 at {alpha}");
                assert!(
                    (k.d2 - exact.d2).abs() < 1e-8 * (1.0 + exact.d2.abs()),
                    "d2 at {alpha}: {} vs {}",
                    k.d2,
                    exact.d2
                );
                // Third derivative against a central difference of the exact second derivative.
                let h = 1e-3;
                let d2p = a.geom.forward_kinematics(alpha + h, ArcModel::Exact).unwrap().d2;
                let d2m = a.geom.forward_kinematics(alpha - h, ArcModel::Exact).unwrap().d2;
                let d3 = (d2p - d2m) / (2.0 * h);
                assert!((k.d3 - d3).abs() < 1e-4 * (d3.abs() + 1e-5), "d3 at {alpha}: {} vs {d3}", k.d3);
            }
        }
    }

    #[test]
    fn limits_span_the_working_range() {
        let m = model();
        let a = m.axis(Axis::X);
        assert!((a.position_of(a.limits.alpha_min_rad).unwrap() - 0.35).abs() < 1e-9);
        assert!((a.position_of(a.limits.alpha_max_rad).unwrap() + 0.35).abs() < 1e-9);
        assert!(a.kin(a.limits.alpha_max_rad + 100.0).is_err());
        assert!(a.kin(f64::NAN).is_err());
        assert!(matches!(a.alpha_of(0.4, "goal"), Err(PlannerError::OutsideWorkspace { .. })));
    }

    #[test]
    fn swing_modes_of_the_prototype() {
        let m = model();
        let sx = m.axis(Axis::X).swing;
        let sy = m.axis(Axis::Y).swing;
        // d_L = 0.5 m plus about 0.5 mm of static stretch (the plant measures 1.4201 s).
        assert!((sy.period_s() - 1.4195).abs() < 1e-3, "{}", sy.period_s());
        assert!(sy.length_m > 0.5 && sy.length_m < 0.5015, "{}", sy.length_m);
        assert!((sx.gain - 0.55 / 1.55).abs() < 1e-12);
        assert_eq!(sy.gain, 1.0);
    }
}
