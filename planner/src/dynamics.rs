//! The planner's nonlinear reference model of the swing and the cable tensions.
//!
//! This is the model every plan is checked on after each solve (the "nonlinear check")
//! and from which the sequential convex programming takes its linearization points. It
//! keeps what the linear QP model drops: `sin`/`cos` of the swing angles, the
//! centripetal terms, the tilt of each module's cable plane by the swing, and the
//! coupling of the two swing modes.
//!
//! # Equations (DESIGN.md §3.6, §3.8)
//! The frame translates on a circle of radius `ℓ_x` (HMCMs 1/2 are a parallel pair of
//! equal pendulums); the load hangs from HMCM 3 at `(x, ℓ_y sin φ_y, −ℓ_y cos φ_y)`
//! relative to the frame's pulley line. With `c = m/(M_f + m)`:
//!
//! - frame (tangent of its circle, only gravity acts on frame + load along it):
//!   `ℓ_x φ̈_x + c ℓ_y sφx sφy φ̈_y = −g sφx − c (ẍ cφx + ℓ_y φ̇_y² cφy sφx)`;
//! - load (normal to HMCM 3's tilted plane, no cable force along it):
//!   `ℓ_x sφx sφy φ̈_x + ℓ_y φ̈_y = −(g + ℓ_x φ̇_x² cφx) sφy − ÿ cφy`.
//!
//! Each has the viscous damping `−2ζω φ̇` of its mode on the right. Linearized these are the
//! modes of [`crate::model`]. Tensions: the cables of a module
//! supply, in the module's (tilted) plane, the force `Σ m_i (a_i − g)` of the bodies they
//! carry; [`cbrc_model::statics::tensions_for_force`] splits it over the two cables.
//! HMCMs 1 and 2 each carry half of frame + load (the load's x position is not
//! apportioned between them: the configuration has no positions of HMCMs 1/2 along x).

use crate::error::PlannerError;
use crate::model::{CraneModel, SwingMode, G_M_S2};
use cbrc_model::config::Axis;
use cbrc_model::hmcm::Cable;

/// Swing angles and rates of both modes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SwingState {
    /// Frame swing along x (rad).
    pub phi_x_rad: f64,
    /// Its rate (rad/s).
    pub dphi_x_rad_s: f64,
    /// Load swing along y (rad).
    pub phi_y_rad: f64,
    /// Its rate (rad/s).
    pub dphi_y_rad_s: f64,
}

impl SwingState {
    fn add_scaled(&self, k: &[f64; 4], s: f64) -> SwingState {
        SwingState {
            phi_x_rad: self.phi_x_rad + s * k[0],
            dphi_x_rad_s: self.dphi_x_rad_s + s * k[1],
            phi_y_rad: self.phi_y_rad + s * k[2],
            dphi_y_rad_s: self.dphi_y_rad_s + s * k[3],
        }
    }

    /// Angle and rate of one mode.
    pub fn of(&self, axis: Axis) -> (f64, f64) {
        match axis {
            Axis::X => (self.phi_x_rad, self.dphi_x_rad_s),
            Axis::Y => (self.phi_y_rad, self.dphi_y_rad_s),
        }
    }
}

/// The two swing modes' parameters for the nonlinear model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingParams {
    /// Frame swing along x (length `ℓ_x`, gain `c`).
    pub x: SwingMode,
    /// Load swing along y (length `ℓ_y`, gain 1).
    pub y: SwingMode,
}

impl SwingParams {
    /// The nominal modes of a crane model.
    pub fn nominal(model: &CraneModel) -> Self {
        Self { x: model.axis(Axis::X).swing, y: model.axis(Axis::Y).swing }
    }

    /// Angular accelerations `(φ̈_x, φ̈_y)` (rad/s²) for kinematic accelerations `ẍ`, `ÿ` (m/s²).
    pub fn accel(&self, s: &SwingState, xdd_m_s2: f64, ydd_m_s2: f64) -> [f64; 2] {
        let (lx, ly, c) = (self.x.length_m, self.y.length_m, self.x.gain);
        let (sx, cx) = s.phi_x_rad.sin_cos();
        let (sy, cy) = s.phi_y_rad.sin_cos();
        let rx = -G_M_S2 * sx
            - c * (xdd_m_s2 * cx + ly * s.dphi_y_rad_s.powi(2) * cy * sx)
            - lx * 2.0 * self.x.damping_ratio * self.x.omega_rad_s() * s.dphi_x_rad_s;
        let ry = -(G_M_S2 + lx * s.dphi_x_rad_s.powi(2) * cx) * sy
            - self.y.gain * ydd_m_s2 * cy
            - ly * 2.0 * self.y.damping_ratio * self.y.omega_rad_s() * s.dphi_y_rad_s;
        // [[lx, c ly sx sy], [lx sx sy, ly]] [ax, ay] = [rx, ry]
        let k = sx * sy;
        let det = lx * ly * (1.0 - c * k * k);
        let ax = (rx * ly - c * ly * k * ry) / det;
        let ay = (lx * ry - lx * k * rx) / det;
        [ax, ay]
    }

    fn deriv(&self, s: &SwingState, xdd: f64, ydd: f64) -> [f64; 4] {
        let [ax, ay] = self.accel(s, xdd, ydd);
        [s.dphi_x_rad_s, ax, s.dphi_y_rad_s, ay]
    }

    /// One classical Runge–Kutta step of length `dt_s` with the drive `(ẍ, ÿ)` given at the
    /// start, the middle and the end of the step.
    pub fn rk4_step(&self, s: &SwingState, dt_s: f64, drive: [[f64; 2]; 3]) -> SwingState {
        let k1 = self.deriv(s, drive[0][0], drive[0][1]);
        let k2 = self.deriv(&s.add_scaled(&k1, 0.5 * dt_s), drive[1][0], drive[1][1]);
        let k3 = self.deriv(&s.add_scaled(&k2, 0.5 * dt_s), drive[1][0], drive[1][1]);
        let k4 = self.deriv(&s.add_scaled(&k3, dt_s), drive[2][0], drive[2][1]);
        let mut k = [0.0; 4];
        for i in 0..4 {
            k[i] = (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) / 6.0;
        }
        s.add_scaled(&k, dt_s)
    }

    /// Horizontal displacement of the load from its rest point caused by the swing (m):
    /// `(ℓ_x sin φ_x, ℓ_y sin φ_y)`.
    pub fn displacement_m(&self, s: &SwingState) -> [f64; 2] {
        [self.x.length_m * s.phi_x_rad.sin(), self.y.length_m * s.phi_y_rad.sin()]
    }

    /// Peak horizontal displacement of the free (undriven) swing from state `s` (m), from
    /// the energy of each mode (exact for the uncoupled nonlinear pendulums).
    pub fn free_amplitude_m(&self, s: &SwingState) -> f64 {
        let amp = |mode: &SwingMode, phi: f64, dphi: f64| {
            // Energy per unit (m ℓ²): ½ φ̇² + (g/ℓ)(1 − cos φ) = (g/ℓ)(1 − cos φ_max).
            let w2 = G_M_S2 / mode.length_m;
            let cos_max = (1.0 - (0.5 * dphi * dphi + w2 * (1.0 - phi.cos())) / w2).clamp(-1.0, 1.0);
            mode.length_m * cos_max.acos().sin()
        };
        amp(&self.x, s.phi_x_rad, s.dphi_x_rad_s).hypot(amp(&self.y, s.phi_y_rad, s.dphi_y_rad_s))
    }
}

/// Tensions of the six cables (N), in the plant's order: HMCM 1 cables 1, 2; HMCM 2 cables
/// 1, 2; HMCM 3 cables 1, 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tensions {
    /// The six tensions (N).
    pub cables_n: [f64; 6],
}

impl Tensions {
    /// Lowest tension of all cables (N).
    pub fn min_n(&self) -> f64 {
        self.cables_n.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// Highest tension of all cables (N).
    pub fn max_n(&self) -> f64 {
        self.cables_n.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }

    /// Module and cable of index `i` ("HMCM 1", 1) …
    pub fn name(i: usize) -> (&'static str, u8) {
        (["HMCM 1", "HMCM 2", "HMCM 3"][(i / 2).min(2)], (i % 2) as u8 + 1)
    }
}

/// Kinematic state of both axes at one instant, crane frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct KinematicState {
    /// Load position along x relative to the frame (m).
    pub x_m: f64,
    /// Its acceleration (m/s²).
    pub xdd_m_s2: f64,
    /// Frame position along y (m).
    pub y_m: f64,
    /// Its acceleration (m/s²).
    pub ydd_m_s2: f64,
}

/// In-plane forces `[horizontal, up]` (N) that the cables of HMCM 3 and of each of HMCMs 1/2
/// (their mean) must supply, for load mass `load_mass_kg`.
pub fn module_forces(
    model: &CraneModel,
    params: &SwingParams,
    load_mass_kg: f64,
    k: &KinematicState,
    s: &SwingState,
) -> ([f64; 2], [f64; 2]) {
    let (lx, ly) = (params.x.length_m, params.y.length_m);
    let [ddx, ddy] = params.accel(s, k.xdd_m_s2, k.ydd_m_s2);
    let (sx, cx) = s.phi_x_rad.sin_cos();
    let (sy, cy) = s.phi_y_rad.sin_cos();
    let (wx, wy) = (s.dphi_x_rad_s, s.dphi_y_rad_s);
    let m = load_mass_kg;
    let mf = model.frame_mass_kg;
    // Frame acceleration from its swing.
    let frame_xdd = lx * (ddx * cx - wx * wx * sx);
    let frame_zdd = lx * (ddx * sx + wx * wx * cx);
    // HMCM 3, in its plane tilted by φ_y.
    let f3 = [m * (k.xdd_m_s2 + frame_xdd), m * ((G_M_S2 + frame_zdd) * cy + ly * wy * wy - k.ydd_m_s2 * sy)];
    // HMCMs 1/2, in their planes tilted by φ_x.
    let load_ydd = k.ydd_m_s2 + ly * (ddy * cy - wy * wy * sy);
    let rel_zdd = ly * (ddy * sy + wy * wy * cy);
    let fy = mf * k.ydd_m_s2 + m * load_ydd;
    let fup = (mf + m) * (lx * wx * wx + G_M_S2 * cx) + m * (-k.xdd_m_s2 * sx + rel_zdd * cx);
    (f3, [0.5 * fy, 0.5 * fup])
}

/// Cable directions at one position of both axes (computed once, reused for many force
/// evaluations at that position).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CableGeometry {
    /// HMCM 3: unit vectors from the load towards each cable's tangent point `(x, z)`.
    pub u3: [[f64; 2]; 2],
    /// HMCM 3: x of each cable's tangent point on its pulley (m).
    pub tangent_x3_m: [f64; 2],
    /// HMCMs 1/2: unit vectors from the end-effector towards each tangent point `(y, z)`.
    pub u12: [[f64; 2]; 2],
}

impl CableGeometry {
    /// The geometry at load position `x_m` (HMCM 3) and frame position `y_m` (HMCMs 1/2).
    pub fn at(model: &CraneModel, x_m: f64, y_m: f64) -> Self {
        let gx = &model.axis(Axis::X).geom;
        let gy = &model.axis(Axis::Y).geom;
        let l1 = gx.cable_line(Cable::One, [x_m, -gx.d_l_m]);
        let l2 = gx.cable_line(Cable::Two, [x_m, -gx.d_l_m]);
        let m1 = gy.cable_line(Cable::One, [y_m, -gy.d_l_m]);
        let m2 = gy.cable_line(Cable::Two, [y_m, -gy.d_l_m]);
        Self {
            u3: [l1.unit, l2.unit],
            tangent_x3_m: [l1.tangent_point_m[0], l2.tangent_point_m[0]],
            u12: [m1.unit, m2.unit],
        }
    }
}

/// Solves `T1 u1 + T2 u2 = f` (as [`cbrc_model::statics::tensions_for_force`]).
fn split2(u: &[[f64; 2]; 2], f: [f64; 2]) -> Option<[f64; 2]> {
    let det = u[0][0] * u[1][1] - u[0][1] * u[1][0];
    if det.is_nan() || det.abs() < 1e-12 {
        return None;
    }
    Some([(f[0] * u[1][1] - f[1] * u[1][0]) / det, (u[0][0] * f[1] - u[0][1] * f[0]) / det])
}

/// Tensions of every cable from the nonlinear model.
///
/// HMCMs 1 (at `x = −w`) and 2 (at `x = +w`, `w = frame_half_width_m`) share the frame's
/// support; the difference of their in-plane forces follows from the frame's roll and yaw
/// balance: the moments about the frame's centre of HMCM 3's cable forces, which act on the
/// frame at their pulleys' tangent points (the lever rule: the module nearer the load
/// carries more). This is the split the plant simulator reports.
pub fn cable_tensions(
    model: &CraneModel,
    params: &SwingParams,
    load_mass_kg: f64,
    k: &KinematicState,
    s: &SwingState,
    frame_half_width_m: f64,
) -> Result<Tensions, PlannerError> {
    let geo = CableGeometry::at(model, k.x_m, k.y_m);
    cable_tensions_with(&geo, model, params, load_mass_kg, k, s, frame_half_width_m)
}

/// [`cable_tensions`] with the cable geometry at `(k.x_m, k.y_m)` given.
pub fn cable_tensions_with(
    geo: &CableGeometry,
    model: &CraneModel,
    params: &SwingParams,
    load_mass_kg: f64,
    k: &KinematicState,
    s: &SwingState,
    frame_half_width_m: f64,
) -> Result<Tensions, PlannerError> {
    let (f3, f12) = module_forces(model, params, load_mass_kg, k, s);
    let parallel = |axis: Axis, at: f64| PlannerError::Kinematics {
        axis: axis.name(),
        detail: format!("the two cables are parallel at {at} m: the tensions are undetermined"),
    };
    let t3 = split2(&geo.u3, f3).ok_or_else(|| parallel(Axis::X, k.x_m))?;
    let t12 = split2(&geo.u12, f12).ok_or_else(|| parallel(Axis::Y, k.y_m))?;
    // Split between HMCMs 1 and 2.
    let (sy, cy) = s.phi_y_rad.sin_cos();
    let (sx, cx) = s.phi_x_rad.sin_cos();
    let mut dd = [0.0; 3];
    for ((u, t), tx) in geo.u3.iter().zip(t3).zip(geo.tangent_x3_m) {
        let u3 = [u[0], -u[1] * sy, u[1] * cy];
        let w = t * tx / frame_half_width_m;
        for i in 0..3 {
            dd[i] += w * u3[i];
        }
    }
    let er = [sx, -cx];
    let (du, dw) = (0.5 * dd[1], -0.5 * (dd[0] * er[0] + dd[2] * er[1]));
    let d = split2(&geo.u12, [du, dw]).unwrap_or([0.0, 0.0]);
    Ok(Tensions { cables_n: [t12[0] - d[0], t12[1] - d[1], t12[0] + d[0], t12[1] + d[1], t3[0], t3[1]] })
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbrc_model::config::CraneConfig;

    fn model() -> CraneModel {
        CraneModel::from_config(&CraneConfig::prototype()).unwrap()
    }

    /// Small oscillations have the period of the linear mode.
    #[test]
    fn free_swing_period_matches_linear_mode() {
        let m = model();
        let p = SwingParams::nominal(&m);
        let mut s = SwingState { phi_y_rad: 1e-3, ..Default::default() };
        let dt = 1e-3;
        let mut t = 0.0;
        let mut last = s.phi_y_rad;
        let mut crossings = vec![];
        while t < 5.0 {
            s = p.rk4_step(&s, dt, [[0.0; 2]; 3]);
            t += dt;
            if last > 0.0 && s.phi_y_rad <= 0.0 {
                crossings.push(t);
            }
            last = s.phi_y_rad;
        }
        let period = crossings[1] - crossings[0];
        assert!((period - p.y.period_s()).abs() < 2e-3, "{period} vs {}", p.y.period_s());
        // Energy amplitude equals ℓ·φ0 at small angle.
        let a = p.free_amplitude_m(&SwingState { phi_y_rad: 1e-3, ..Default::default() });
        assert!((a - p.y.length_m * 1e-3).abs() < 1e-9, "{a}");
    }

    /// A constant acceleration tilts the pendulum to `atan(gain·a/g)` at equilibrium.
    #[test]
    fn quasi_static_tilt() {
        let m = model();
        let p = SwingParams::nominal(&m);
        let a = 1.0;
        let phi = -(a / G_M_S2).atan();
        let s = SwingState { phi_y_rad: phi, ..Default::default() };
        let acc = p.accel(&s, 0.0, a);
        assert!(acc[1].abs() < 1e-12, "{acc:?}");
    }

    /// At rest the tensions are the static ones: HMCM 3 carries the load, HMCMs 1/2 half of all.
    #[test]
    fn static_tensions_at_rest() {
        let m = model();
        let p = SwingParams::nominal(&m);
        let k = KinematicState { x_m: 0.1, y_m: -0.2, ..Default::default() };
        let t = cable_tensions(&m, &p, 0.55, &k, &SwingState::default(), 0.5).unwrap().cables_n;
        let gx = m.axis(Axis::X).geom;
        let (a, b) = cbrc_model::statics::dynamic_tensions(&gx, 0.1, [0.0, 0.0], 0.55).unwrap();
        assert!((t[4] - a).abs() < 1e-12 && (t[5] - b).abs() < 1e-12);
        let gy = m.axis(Axis::Y).geom;
        let (a, b) = cbrc_model::statics::dynamic_tensions(&gy, -0.2, [0.0, 0.0], 0.5 * 1.55).unwrap();
        // HMCMs 1 and 2 share the support: their mean is half of frame + load ...
        assert!((0.5 * (t[0] + t[2]) - a).abs() < 1e-12 && (0.5 * (t[1] + t[3]) - b).abs() < 1e-12);
        // ... and the module nearer the load (HMCM 2 at +x for x = 0.1) carries more.
        assert!(t[2] > t[0] && t[3] > t[1]);
        // Lever rule, static: vertical support difference = moment of HMCM 3's vertical cable
        // forces about the frame centre over the half width.
        let vert = |i: usize, tn: f64| {
            let c = if i == 0 { Cable::One } else { Cable::Two };
            let l = gx.cable_line(c, [0.1, -gx.d_l_m]);
            tn * l.unit[1] * l.tangent_point_m[0] / 0.5
        };
        let moment = vert(0, t[4]) + vert(1, t[5]);
        let (v1, v2) = (
            gy.cable_line(Cable::One, [-0.2, -gy.d_l_m]).unit[1],
            gy.cable_line(Cable::Two, [-0.2, -gy.d_l_m]).unit[1],
        );
        let support_diff = (t[2] - t[0]) * v1 + (t[3] - t[1]) * v2;
        assert!((support_diff - moment).abs() < 1e-9, "{support_diff} vs {moment}");
    }

    /// Momentum check of the x swing: with the frame swinging freely and the load driven
    /// along x, the horizontal momentum of frame + load changes only by the cables' horizontal
    /// force, which at small angle is `−(M_f+m) g φ_x` (an independent statement of the model).
    #[test]
    fn frame_swing_obeys_momentum_balance() {
        let m = model();
        let mut p = SwingParams::nominal(&m);
        // The balance is of the conservative model: no damping.
        p.x.damping_ratio = 0.0;
        p.y.damping_ratio = 0.0;
        let (mf, ml) = (m.frame_mass_kg, m.load_mass_kg);
        let s = SwingState { phi_x_rad: 0.01, dphi_x_rad_s: 0.02, ..Default::default() };
        let xdd = 0.7;
        let [ax, _] = p.accel(&s, xdd, 0.0);
        let lx = p.x.length_m;
        let frame_xdd = lx * (ax * s.phi_x_rad.cos() - s.dphi_x_rad_s.powi(2) * s.phi_x_rad.sin());
        let total = mf * frame_xdd + ml * (frame_xdd + xdd);
        // Cable force of HMCMs 1/2 is along their tilted "up" direction (−sin φ, cos φ);
        // its magnitude balances the vertical: F_up cos φ = (M_f+m)(g + z̈_f) + ...
        let (_, f12) = module_forces(&m, &p, ml, &KinematicState { xdd_m_s2: xdd, ..Default::default() }, &s);
        let f_up_total = 2.0 * f12[1];
        let horizontal = -f_up_total * s.phi_x_rad.sin();
        assert!((total - horizontal).abs() < 1e-9, "{total} vs {horizontal}");
    }
}
