//! The plant simulator: the 3-D crane of DESIGN.md §1 and §3.8 with its steppers, cable
//! elasticity, swing and load cells. Pure and deterministic: no I/O, no threads, no clock;
//! the same parameters, seed and inputs give bit-identical outputs.
//!
//! # Use
//! [`Plant::new`] builds the crane at a start position ([`Start`], at the static
//! equilibrium by default). Each control period, [`Plant::step`] takes the time step and the
//! commanded step targets of both axes; then [`Plant::step_counts`] and
//! [`Plant::load_cell_samples`] are what the hardware would report, and [`Plant::truth`] is
//! everything else (true rotor angles, lost steps, swing, positions, all six tensions, slack).
//! [`run_trajectory`] drives a whole [`Trajectory`] followed by the 5 s observation window
//! and returns the trace and the [`SimMetrics`] of `cbrc sim`.
//!
//! # Model
//! **Bodies.** The lower frame (with HMCM 3, motor 2 and the gears) is a point mass `m_f` at
//! its centre `F`, the load a point mass `m_l` at `L`; both move in 3-D (crane frame: origin
//! at the midpoint of HMCM 1/2's pulley line at its height, `x` along HMCM 3, `y` along
//! HMCMs 1/2, `z` up). The frame translates without turning: its two end-effector
//! attachments (HMCM 1 at `x = −w`, HMCM 2 at `x = +w`) are assumed to hold its attitude.
//!
//! **Swing.** Each module's cables lie in the module's plane, and that plane turns rigidly
//! about the line through the module's pulley centres. So a module's cable lengths depend
//! only on the body's position along that line and its distance from it: HMCMs 1/2 see
//! `(F_y, ρ_f = √(F_x² + F_z²))`, HMCM 3 (pulleys on the frame, level with `F`) sees
//! `(R_x, ρ_l = √(R_y² + R_z²))` with `R = L − F`. Written this way, the equations of
//! motion of the two point masses in Cartesian coordinates contain the full nonlinear
//! pendulum motion of both bodies in both directions: the load swings along y about HMCM 3's
//! pulley line (angle `φ`, length `ρ_l ≈ d_L3`), excited by the frame's y acceleration; the
//! frame and the load together swing along x about HMCM 1/2's pulley line (angle `ψ`, length
//! `ρ_f ≈ d_L12`), excited by the reaction of the load's x acceleration. The pivot is the
//! pulley centre line (the cable leaves a pulley of radius `r` within `r` of it). Swing
//! damping is viscous on the out-of-plane rates, `c = 2 ζ m ω₀` with `ω₀` the mode's angular
//! frequency (`√(g/d_L)`, or the measured one) and `ζ` the mode's ratio
//! ([`PlantParams::mode_damping_ratio`]) (load: `m_l`, frame: `m_f + m_l`), reacting on the frame.
//!
//! **Cables.** Each cable's length beyond its pulley's top (straight part plus wrapped
//! arc, the exact tangent geometry of [`crate::hmcm::Hmcm::cable_line`]) is compared with its
//! unstretched length, which the drum sets: `U1(α) = S1(α=0) − g(α)` (VRD winds `g`, the
//! exact-arc wound-cable law) and `U2(α) = S2(α=0) + r1 α` (CRD pays out). The nominal
//! kinematics `x(α)` is thus the *unstretched* geometry, as on the real crane, and the load
//! hangs lower by the static stretch (0.5 mm for the load, 0.7 mm for the frame). Tension
//! `T = EA/L0 · (s + τ ṡ)` with stretch `s`, `L0 = U + c_d` (free length drum → pulley →
//! load; the drum-to-pulley part is taken as `c_d`) and the Kelvin–Voigt time constant `τ`.
//! A cable whose stretch is not positive or whose tension would be negative carries
//! nothing: it is **slack**, flagged, and every taut→slack transition counts as a slack
//! event; tensions are never negative. Modules 1 and 2 are identical and driven by the same
//! shaft, so they share one in-plane elastic state (each carries half of the frame's
//! support). The split of that support between them is then resolved quasi-statically for
//! the reported tensions: the frame's roll and yaw balance (moments about its centre of the
//! HMCM 3 cable forces at their tangent points, HMCM 1/2 supports at `x = ∓w`) gives the
//! difference of the two modules' in-plane forces. At a centred load (`x = 0`) both carry
//! exactly half of frame + load; off-centre the nearer module carries more (the lever rule). A
//! module-1/2 cable that the split would take below zero is reported slack with zero tension,
//! but the frame's motion uses the shared state (its roll and yaw are not modelled).
//!
//! **Drums and steppers.** Each axis is a drum angle `α` with inertia `G² J_rotor +
//! n (J_drum + J_P (g'² + r1²)/r²)` (eq. 18's pulley terms; `n` = 2 modules on the y shaft, 1
//! on x; `G` the x gear ratio; the load's `m τ_x²` term of eq. 18 is not lumped in but
//! arises through the cables, which are elastic). The cable torque on the drum is
//! `−T1 g'(α) + T2 r1` per module (the energy-consistent form, with a second-order term of
//! the free length's change). The motor torque on its shaft is
//! `−A'(ω) |i| sin(N_r θ − θ_i) − c_e (ω − ω_cmd)` with `N_r` rotor teeth (50 for 200
//! steps/rev), `i` the phase currents as a vector (direction `θ_i` = the field's electrical
//! angle), `c_e` the electrical damping of the rotor's motion relative to the commanded step
//! rate `ω_cmd`. The commanded step position sets the currents' target pattern (π/2 electrical
//! a full step, π/4 a half step; one-phase-on half-step positions have `|i| = 1/√2` of
//! two-phases-on); the L293D drives voltage, so the currents follow that pattern through a
//! first-order lag of `τ_e = L/R` ([`StepperParams::electrical_time_constant_s`]), integrated
//! exactly between step events. That lag smooths each step and makes the field lag at speed;
//! it also shrinks the currents' fundamental by `1/√(1 + (N_r ω τ_e)²)`, which
//! `A'(ω) = A(ω) √(1 + (N_r ω τ_e)²)` undoes, so that the largest torque the motor sustains
//! at speed `ω` is the configured pull-out torque `A(ω)` ([`StepperParams::pull_out_curve`]).
//! While the torque the axis needs (inertia, cable torques through the drum's lever arms,
//! friction) stays below `A(ω)` the rotor follows; beyond it the rotor slips and falls into
//! another stable detent, a whole electrical cycle (4 full steps) away per slip, as real
//! steppers do. The step count does not see this; [`Truth::lost_steps`] does. Friction on
//! each drum shaft: viscous plus a Coulomb term ramped over a small speed. Detent torque and
//! back-EMF's effect on the current's phase are neglected (the pull-out curve carries the
//! speed dependence of the torque).
//!
//! **Commands.** The targets of a control period are executed as evenly spaced steps over
//! the period (like an MCU step queue): step `j` of `n` at `(j − ½)/n` of the period, at its
//! exact time (the field's lag is integrated across the step event inside a physics sub-step).
//!
//! **Integration.** Velocity Verlet (kick–drift–kick) with equal sub-steps of at most
//! [`PlantParams::physics_dt_max_s`] per control period; velocity-dependent forces (damping,
//! friction, the speed-dependent pull-out torque) use the predicted velocity `v + h a` at the
//! end of the sub-step, so they are second order too. The stiffest motion is the rotor
//! against its magnetic stiffness and the cables (up to about 1600 rad/s near the span ends);
//! the in-plane elastic modes are about 120–140 rad/s (20 Hz) and the swing 4.4 rad/s.
//! Verlet is symplectic: without damping the energy does not drift (measured over 60 s).
//! A push's force enters as the impulse of its exact overlap with each sub-step, split
//! between the sub-step's two half kicks, so the momentum it gives is `F·duration` for any
//! duration and start, shorter than a sub-step or off the sub-steps' grid.
//! **Default step 0.2 ms** (5 sub-steps per 1 ms control period), chosen by a convergence
//! study against 12.5 µs: over naive moves, positions agree within 1 µm, residual and peak
//! swing within 1e-5 relative, tensions within 0.01 N (below the load cells' noise); lost
//! steps and slack events are the same; during slips and slack snaps the tension peaks agree
//! within about 0.1–0.2 N. 0.1 ms halves those tension errors at half the speed.
//!
//! **Load cells.** See [`LoadCellParams`] and the `loadcell` module.
//!
//! # What the model shows that DESIGN.md does not say
//! - DESIGN §3.8 says a load cell on HMCM 1/2 sees the frame's x swing only to second
//!   order. That holds for the *sum* of HMCMs 1 and 2. A single module's cable sees it to
//!   first order: the load's inertial force along x acts a pendulum length below the frame,
//!   and that roll moment shifts support between HMCM 1 and HMCM 2 (at 3° of frame swing,
//!   ±0.10 N on `hmcm1.cable1`, against ±0.20 N on `hmcm3.cable1`). So the default placement
//!   (`hmcm1.cable1`, `hmcm3.cable1`) sees both swings to first order through HMCM 1.
//! - Half steps at low step rates ring the rotor-and-load mode of each axis (about 20–30 Hz,
//!   2–5 % damped with the default electrical damping): the cable tensions ripple by up to
//!   about ±2 N at the start and end of a move, and near the `P_b2` end (where HMCM 3's
//!   cable 1 carries little) a default naive move can slacken it for a millisecond. The
//!   damping values behind this are assumptions (see [`StepperParams`]).

// The numeric kernels index several parallel per-axis and per-component arrays at once.
#![allow(clippy::needless_range_loop)]

mod loadcell;
pub mod metrics;
mod params;
mod rng;
mod run;
mod table;
#[cfg(test)]
mod tests;
pub mod trajectory;

pub use loadcell::LoadCellSample;
pub use metrics::{residual_swing_m, swing_magnitude_rad, SimMetrics, RESIDUAL_WINDOW_S};
pub use params::{
    AveragingMode, Axis, CableId, Hx711Rate, LoadCellParams, NaiveMoveLimits, PlantError, PlantParams, PullOutPoint,
    StepMode, StepperParams, DEFAULT_PHYSICS_DT_S, STANDARD_GRAVITY_M_S2,
};
pub use run::{bench_realtime_factor, run_trajectory, RunError, RunOptions, RunOutput, TraceRow};
pub use trajectory::{naive_move, SCurve, Trajectory, TrajectoryError};

use crate::hmcm::ArcModel;
use crate::num::Num;
use loadcell::LoadCell;
use std::f64::consts::{FRAC_1_SQRT_2, TAU};
use table::{cable_geo, ModuleTable};

type V3 = [f64; 3];

/// The body an external push acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Body {
    /// The load.
    Load,
    /// The lower frame.
    Frame,
}

/// An external push: a constant force on a body from `start_s` for `duration_s` (simulated time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Push {
    /// Which body.
    pub body: Body,
    /// Start (s of simulated time since the plant was built).
    pub start_s: f64,
    /// Duration (s).
    pub duration_s: f64,
    /// Force in the crane frame `(x, y, z)` (N).
    pub force_n: [f64; 3],
}

impl Push {
    fn validate(&self) -> Result<(), PlantError> {
        let bad =
            |field, value: f64, allowed| Err(PlantError::BadPush { field, value: Num(value).to_string(), allowed });
        if !(self.start_s.is_finite() && self.start_s >= 0.0) {
            return bad("start_s", self.start_s, "finite, >= 0 s");
        }
        if !(self.duration_s.is_finite() && self.duration_s >= 0.0 && self.duration_s <= 1e6) {
            return bad("duration_s", self.duration_s, "finite, 0 to 1e6 s");
        }
        for &f in &self.force_n {
            if !(f.is_finite() && f.abs() <= 1e4) {
                return bad("force_n", f, "finite, |F| <= 1e4 N per component");
            }
        }
        Ok(())
    }
}

/// Where and how the plant starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Start {
    /// Step positions of the axes `[x, y]` (motor steps); the field is there and the rotors at its detents.
    pub steps: [i64; 2],
    /// `true`: at the static equilibrium (cables stretched by the weights, rotors offset by the
    /// static torque). `false`: on the unstretched nominal line, rotors exactly at the detents
    /// (the load then drops into its equilibrium and rings).
    pub settled: bool,
    /// Initial out-of-plane angle of the load about HMCM 3's pulley line (rad, + towards +y).
    pub load_swing_rad: f64,
    /// Initial rate of that angle (rad/s).
    pub load_swing_rate_rad_s: f64,
    /// Initial out-of-plane angle of the frame about HMCM 1/2's pulley line (rad, + towards +x).
    pub frame_swing_rad: f64,
    /// Initial rate of that angle (rad/s).
    pub frame_swing_rate_rad_s: f64,
}

impl Start {
    /// At rest at the static equilibrium of the step positions `[x, y]`.
    pub fn at_rest(steps: [i64; 2]) -> Self {
        Self {
            steps,
            settled: true,
            load_swing_rad: 0.0,
            load_swing_rate_rad_s: 0.0,
            frame_swing_rad: 0.0,
            frame_swing_rate_rad_s: 0.0,
        }
    }
}

/// Everything the simulator knows at one instant (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Simulated time since the start (ns).
    pub t_ns: u64,
    /// True drum angles `[α_x, α_y]` from the rotors (rad).
    pub alpha_rad: [f64; 2],
    /// True drum speeds (rad/s).
    pub omega_rad_s: [f64; 2],
    /// The drum angles of the commanded step positions (rad).
    pub commanded_alpha_rad: [f64; 2],
    /// Lost steps per axis (motor steps, whole electrical cycles): commanded minus true rotor
    /// position, positive when the rotor is behind in the positive direction.
    pub lost_steps: [i64; 2],
    /// Out-of-plane angle of the load about HMCM 3's pulley line, `atan2(R_y, −R_z)` (rad).
    pub load_swing_rad: f64,
    /// Its rate (rad/s).
    pub load_swing_rate_rad_s: f64,
    /// Out-of-plane angle of the frame about HMCM 1/2's pulley line, `atan2(F_x, −F_z)` (rad).
    pub frame_swing_rad: f64,
    /// Its rate (rad/s).
    pub frame_swing_rate_rad_s: f64,
    /// Load position in the crane frame `(x, y, z)` (m).
    pub load_pos_m: [f64; 3],
    /// Load velocity (m/s).
    pub load_vel_m_s: [f64; 3],
    /// Frame centre position (m).
    pub frame_pos_m: [f64; 3],
    /// Frame velocity (m/s).
    pub frame_vel_m_s: [f64; 3],
    /// Distance of the load from HMCM 3's pulley line, its pendulum length (m).
    pub load_pendulum_length_m: f64,
    /// Distance of the frame from HMCM 1/2's pulley line, its pendulum length (m).
    pub frame_pendulum_length_m: f64,
    /// Tensions of the six cables in [`CableId::ALL`] order (N), never negative.
    pub tensions_n: [f64; 6],
    /// Slack flags in the same order.
    pub slack: [bool; 6],
    /// Taut→slack transitions of any cable since the start.
    pub slack_events: u64,
}

#[derive(Debug, Clone, Copy, Default)]
struct State {
    alpha: [f64; 2],
    omega: [f64; 2],
    fp: V3,
    fv: V3,
    lp: V3,
    lv: V3,
}

/// Forces and derived quantities at one state.
#[derive(Debug, Clone, Copy, Default)]
struct Eval {
    acc_f: V3,
    acc_l: V3,
    /// Cable torque on each drum axis (N·m).
    torque: [f64; 2],
    /// Inverse axis inertia and the inertia's derivative in α.
    inv_j: [f64; 2],
    jp: [f64; 2],
    /// `m sin(N_r θ − θ_field)` per axis: the field's strength times the sine of the load angle.
    sin_lag: [f64; 2],
    tensions: [f64; 6],
    slack: [bool; 6],
    elastic_j: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct ModOut {
    /// In-plane force on the body from one module's two cables `(x, z)` (N).
    force: [f64; 2],
    tension: [f64; 2],
    unit: [[f64; 2]; 2],
    tangent_x: [f64; 2],
    torque: f64,
    elastic_j: f64,
    gp: f64,
    gpp: f64,
}

/// Constants derived from the parameters once.
#[derive(Debug, Clone)]
struct Derived {
    /// Index by axis: X → HMCM 3, Y → HMCMs 1/2.
    tab: [ModuleTable; 2],
    n_mod: [f64; 2],
    gear: [f64; 2],
    rotor_teeth: f64,
    /// Electrical angle of one motor step (rad).
    step_e: f64,
    /// Mechanical motor-shaft angle of one motor step (rad).
    step_m: f64,
    half: bool,
    j_const: [f64; 2],
    /// `n J_P / r²` per axis (0 for point pulleys).
    jp_coef: [f64; 2],
    m_f: f64,
    m_l: f64,
    inv_m_f: f64,
    inv_m_l: f64,
    grav: f64,
    ea: f64,
    tau_d: f64,
    c_load: f64,
    c_frame: f64,
    /// The horizontal stiffness per swinging mass that makes a measured frequency,
    /// `[κ_x, κ_y] = ω² − g/ρ₀` (1/s², ρ₀ the pendulum's length at the start's rest; `None`
    /// where none was measured, [`PlantParams::swing_frequency_hz`]): mode y a spring `m κ_y`
    /// between frame and load along y, mode x one `(m_f + m) κ_x` between the frame and HMCM 1/2's pulley line along x. Conservative
    /// (energy `½ m κ h²`); the frequency is the measured one at ρ₀ (the static sag's change
    /// across the span moves it by a few 1e-4).
    swing_kappa: [Option<f64>; 2],
    inv_half_width: f64,
    /// `A'(ω)` sampled every `amp_dw` rad/s of motor speed (linear in between), and `A(0)`.
    amp_table: Vec<f64>,
    inv_amp_dw: f64,
    holding_n_m: f64,
    /// Electrical speed per motor speed times τ_e (s).
    nr_tau: f64,
    c_em: f64,
    tau_e: f64,
    c_visc: f64,
    tau_c: f64,
    inv_w_c: f64,
    steps_per_rad: [f64; 2],
    step_min: [i64; 2],
    step_max: [i64; 2],
    alpha_cmd_lim: [(f64, f64); 2],
    position_limit_m: f64,
}

/// The crane simulator. See the module documentation for the model.
#[derive(Debug, Clone)]
pub struct Plant {
    params: PlantParams,
    d: Derived,
    t_ns: u64,
    s: State,
    ev: Eval,
    /// Step counts: commanded steps executed so far.
    field: [i64; 2],
    /// Commanded step rate on the motor shaft over the current control period (rad/s).
    field_rate: [f64; 2],
    /// The phase currents' field vector and strength per axis, and their targets.
    coil: [Coil; 2],
    coil_target: [Coil; 2],
    /// Step events of the current control period: start (ns), spacing (ns), total, done, sign.
    ev_t0_ns: u64,
    ev_spacing_ns: [f64; 2],
    ev_total: [i64; 2],
    ev_done: [i64; 2],
    ev_sign: [i64; 2],
    /// Cached `exp(−h/τ_e)` for the last full sub-step length (ns).
    decay_cache: (u64, f64),
    slack_events: u64,
    tension_min_n: f64,
    tension_max_n: f64,
    pushes: Vec<Push>,
    cells: Vec<LoadCell>,
    samples: Vec<LoadCellSample>,
}

#[inline]
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Room for every load-cell sample one [`Plant::step`] can complete: a step lasts at most
/// 1 s, so each cell completes at most `1 s / period + 1` samples. Reserved once, so that
/// stepping (the HAL's simulated crane, every control period) never allocates.
fn sample_capacity(params: &PlantParams) -> usize {
    params.load_cells.iter().map(|c| (1_000_000_000 / c.rate.period_ns()) as usize + 2).sum()
}

impl Plant {
    /// Builds the plant at `start` with the noise seed `seed`. Errors: invalid parameters,
    /// start steps outside the range, or a static load the motors cannot hold.
    pub fn new(params: &PlantParams, seed: u64, start: Start) -> Result<Self, PlantError> {
        params.validate()?;
        let d = Self::derive(params)?;
        for axis in Axis::BOTH {
            check_target(&d, axis, start.steps[axis as usize])?;
        }
        for (name, v) in [
            ("start.load_swing_rad", start.load_swing_rad),
            ("start.frame_swing_rad", start.frame_swing_rad),
            ("start.load_swing_rate_rad_s", start.load_swing_rate_rad_s),
            ("start.frame_swing_rate_rad_s", start.frame_swing_rate_rad_s),
        ] {
            if !(v.is_finite() && v.abs() < 1.5) {
                return Err(PlantError::InvalidParam {
                    field: name.into(),
                    value: Num(v).to_string(),
                    allowed: "finite, |value| < 1.5".into(),
                });
            }
        }
        let mut p = Plant {
            params: params.clone(),
            d,
            t_ns: 0,
            s: State::default(),
            ev: Eval::default(),
            field: start.steps,
            field_rate: [0.0; 2],
            coil: [Coil::default(); 2],
            coil_target: [Coil::default(); 2],
            ev_t0_ns: 0,
            ev_spacing_ns: [0.0; 2],
            ev_total: [0; 2],
            ev_done: [0; 2],
            ev_sign: [0; 2],
            decay_cache: (0, 0.0),
            slack_events: 0,
            tension_min_n: f64::INFINITY,
            tension_max_n: 0.0,
            pushes: Vec::new(),
            cells: params.load_cells.iter().enumerate().map(|(i, c)| LoadCell::new(c, i, seed, 0)).collect(),
            samples: Vec::with_capacity(sample_capacity(params)),
        };
        for a in 0..2 {
            p.coil_target[a] = coil_target(&p.d, start.steps[a]);
            p.coil[a] = p.coil_target[a];
        }
        let eq = if start.settled { p.equilibrium(start.steps, None)? } else { p.unstretched(start.steps)? };
        let (sp, cp) = start.frame_swing_rad.sin_cos();
        let (sl, cl) = start.load_swing_rad.sin_cos();
        let (rf, rl) = (eq.rho_f, eq.rho_l);
        let g = p.d.grav;
        let w2 = params.swing_frequency_hz.map(|f| f.map(|f| (TAU * f).powi(2)));
        p.d.swing_kappa = [w2[0].map(|w2| w2 - g / rf), w2[1].map(|w2| w2 - g / rl)];
        p.s.alpha = eq.alpha;
        p.s.fp = [rf * sp, eq.u_f, -rf * cp];
        let r = [eq.u_l, rl * sl, -rl * cl];
        p.s.lp = [p.s.fp[0] + r[0], p.s.fp[1] + r[1], p.s.fp[2] + r[2]];
        let vf = rf * start.frame_swing_rate_rad_s;
        p.s.fv = [vf * cp, 0.0, vf * sp];
        let vl = rl * start.load_swing_rate_rad_s;
        p.s.lv = [p.s.fv[0], p.s.fv[1] + vl * cl, p.s.fv[2] + vl * sl];
        p.ev = p.eval(&p.s);
        p.slack_events = 0;
        Ok(p)
    }

    fn derive(params: &PlantParams) -> Result<Derived, PlantError> {
        let lim = params.position_limit_m;
        // Tabulate beyond the command range so that a rotor slipping a few cycles stays inside.
        let tab_lim = |h: &crate::hmcm::Hmcm| (lim + 0.5 * (0.98 * h.c_d_m - lim)).min(0.98 * h.c_d_m);
        let tab = [
            ModuleTable::new(&params.hmcm3, tab_lim(&params.hmcm3), "hmcm3")?,
            ModuleTable::new(&params.hmcm12, tab_lim(&params.hmcm12), "hmcm12")?,
        ];
        let st = &params.stepper;
        let n_mod = [1.0, 2.0];
        let gear = [params.gear_ratio_x, 1.0];
        let mut j_const = [0.0; 2];
        let mut jp_coef = [0.0; 2];
        let mut steps_per_rad = [0.0; 2];
        let mut step_min = [0; 2];
        let mut step_max = [0; 2];
        let mut alpha_cmd_lim = [(0.0, 0.0); 2];
        for axis in Axis::BOTH {
            let a = axis as usize;
            let h = params.hmcm(axis);
            j_const[a] = gear[a] * gear[a] * st.rotor_inertia_kg_m2 + n_mod[a] * params.drum_inertia_kg_m2;
            let r = h.pulley_radius_m;
            jp_coef[a] = if r > 1e-9 { n_mod[a] * params.pulley_inertia_kg_m2 / (r * r) } else { 0.0 };
            steps_per_rad[a] = params.steps_per_rad(axis);
            let r = command_range(params, axis)?;
            alpha_cmd_lim[a] = r.alpha_rad;
            (step_min[a], step_max[a]) = r.steps;
        }
        let fs_per_rad = f64::from(st.full_steps_per_rev) / TAU;
        let nr_tau = st.rotor_teeth() * st.electrical_time_constant_s;
        let w_last = st.pull_out_curve.last().map_or(0.0, |p| p.speed_full_steps_per_s) / fs_per_rad;
        let amp_dw = (2.0 * w_last).max(1.0) / AMP_TABLE as f64;
        let amp_table = (0..=AMP_TABLE)
            .map(|i| {
                let w = i as f64 * amp_dw;
                st.pull_out_torque_n_m(w * fs_per_rad) * (1.0 + (nr_tau * w).powi(2)).sqrt()
            })
            .collect();
        let g = params.gravity_m_s2;
        let swing_w2 = params.swing_frequency_hz.map(|f| f.map(|f| (TAU * f).powi(2)));
        // The modes' frequencies: measured, else the rope's √(g/d_L).
        let w_x = swing_w2[0].unwrap_or(g / params.hmcm12.d_l_m).sqrt();
        let w_y = swing_w2[1].unwrap_or(g / params.hmcm3.d_l_m).sqrt();
        let half = st.step_mode == StepMode::Half;
        let step_e = if half { std::f64::consts::FRAC_PI_4 } else { std::f64::consts::FRAC_PI_2 };
        Ok(Derived {
            tab,
            n_mod,
            gear,
            rotor_teeth: st.rotor_teeth(),
            step_e,
            step_m: TAU / f64::from(st.steps_per_rev()),
            half,
            j_const,
            jp_coef,
            m_f: params.frame_mass_kg,
            m_l: params.load_mass_kg,
            inv_m_f: 1.0 / params.frame_mass_kg,
            inv_m_l: 1.0 / params.load_mass_kg,
            grav: g,
            ea: params.cable_ea_n,
            tau_d: params.cable_damping_s,
            c_load: 2.0 * params.mode_damping_ratio(1) * params.load_mass_kg * w_y,
            c_frame: 2.0 * params.mode_damping_ratio(0) * (params.frame_mass_kg + params.load_mass_kg) * w_x,
            swing_kappa: [None; 2],
            inv_half_width: 1.0 / params.frame_half_width_m,
            amp_table,
            inv_amp_dw: 1.0 / amp_dw,
            holding_n_m: st.holding_torque_n_m(),
            nr_tau,
            c_em: st.electrical_damping_n_m_s_per_rad,
            tau_e: st.electrical_time_constant_s,
            c_visc: params.viscous_friction_n_m_s_per_rad,
            tau_c: params.coulomb_friction_n_m,
            inv_w_c: 1.0 / params.coulomb_smoothing_rad_s,
            steps_per_rad,
            step_min,
            step_max,
            alpha_cmd_lim,
            position_limit_m: lim,
        })
    }

    /// The parameters the plant was built with.
    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    /// Simulated time since the start (ns).
    pub fn time_ns(&self) -> u64 {
        self.t_ns
    }

    /// Simulated time since the start (s).
    pub fn time_s(&self) -> f64 {
        self.t_ns as f64 * 1e-9
    }

    /// The lowest and highest step targets of `axis` the plant accepts (motor steps): the
    /// drum angles of `|position| ≤ position_limit_m`.
    pub fn step_range(&self, axis: Axis) -> (i64, i64) {
        (self.d.step_min[axis as usize], self.d.step_max[axis as usize])
    }

    /// Schedules an external push (simulated time since the start).
    pub fn schedule_push(&mut self, push: Push) -> Result<(), PlantError> {
        push.validate()?;
        self.pushes.push(push);
        Ok(())
    }

    /// Sensor output: the step count of each axis `[x, y]` (motor steps executed as
    /// commanded; slips are not seen).
    pub fn step_counts(&self) -> [i64; 2] {
        self.field
    }

    /// Sensor output: the load-cell samples completed during the last [`Plant::step`], in time order per cell.
    pub fn load_cell_samples(&self) -> &[LoadCellSample] {
        &self.samples
    }

    /// Lowest and highest tension of any of the six cables over every physics sub-step
    /// since the start or the last [`Plant::reset_tension_extrema`] (N).
    pub fn tension_extrema_n(&self) -> (f64, f64) {
        (self.tension_min_n, self.tension_max_n)
    }

    /// Restarts the tension extrema.
    pub fn reset_tension_extrema(&mut self) {
        self.tension_min_n = f64::INFINITY;
        self.tension_max_n = 0.0;
    }

    /// Advances by one control period `dt_s` (1 µs to 1 s), the axes' step positions moving
    /// from their present values to `targets = [x, y]` (motor steps) evenly over the period.
    /// The period is split into equal physics sub-steps of at most `physics_dt_max_s`.
    pub fn step(&mut self, dt_s: f64, targets: [i64; 2]) -> Result<(), PlantError> {
        if !(dt_s.is_finite() && (1e-6..=1.0).contains(&dt_s)) {
            return Err(PlantError::BadTimeStep { dt_s });
        }
        for axis in Axis::BOTH {
            check_target(&self.d, axis, targets[axis as usize])?;
        }
        let dt_ns = (dt_s * 1e9).round() as u64;
        let n_sub = ((dt_s / self.params.physics_dt_max_s) - 1e-9).ceil().max(1.0) as u64;
        let t0 = self.t_ns;
        self.ev_t0_ns = t0;
        for a in 0..2 {
            let delta = targets[a] - self.field[a];
            self.field_rate[a] = delta as f64 * self.d.step_m / dt_s;
            self.ev_total[a] = delta.abs();
            self.ev_sign[a] = delta.signum();
            self.ev_done[a] = 0;
            self.ev_spacing_ns[a] = if delta == 0 { 0.0 } else { dt_ns as f64 / delta.abs() as f64 };
        }
        self.samples.clear();
        let mut t_prev = t0;
        for i in 1..=n_sub {
            let t_end = t0 + dt_ns * i / n_sub;
            let h = (t_end - t_prev) as f64 * 1e-9;
            self.substep(h, t_prev, t_end);
            for c in &mut self.cells {
                c.advance(t_end, h, &self.ev.tensions, &mut self.samples);
            }
            t_prev = t_end;
        }
        self.t_ns = t0 + dt_ns;
        self.check_state()
    }

    fn check_state(&self) -> Result<(), PlantError> {
        let s = &self.s;
        let t_s = self.time_s();
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        for (what, ok) in [
            ("drum angle", finite(&s.alpha) && finite(&s.omega)),
            ("frame state", finite(&s.fp) && finite(&s.fv)),
            ("load state", finite(&s.lp) && finite(&s.lv)),
        ] {
            if !ok {
                return Err(PlantError::Diverged { t_s, what });
            }
        }
        for axis in Axis::BOTH {
            let t = &self.d.tab[axis as usize];
            let a = s.alpha[axis as usize];
            if !t.contains(a) {
                return Err(PlantError::RotorOutOfRange {
                    axis: axis.name(),
                    alpha_rad: a,
                    min_rad: t.alpha_lo_rad,
                    max_rad: t.alpha_hi_rad,
                });
            }
        }
        Ok(())
    }

    /// `exp(−Δt/τ_e)` for `dt_ns` nanoseconds.
    #[inline]
    fn decay(&mut self, dt_ns: f64, cache: bool) -> f64 {
        if self.d.tau_e <= 0.0 {
            return 0.0;
        }
        if cache && self.decay_cache.0 as f64 == dt_ns {
            return self.decay_cache.1;
        }
        let v = (-dt_ns * 1e-9 / self.d.tau_e).exp();
        if cache {
            self.decay_cache = (dt_ns as u64, v);
        }
        v
    }

    /// Advances the phase currents from `t_from_ns` to `t_to_ns`, executing the step events in between.
    #[inline]
    fn advance_coils(&mut self, t_from_ns: u64, t_to_ns: u64) {
        for a in 0..2 {
            let mut t = t_from_ns as f64;
            let mut partial = false;
            while self.ev_done[a] < self.ev_total[a] {
                let te = self.ev_t0_ns as f64 + (self.ev_done[a] as f64 + 0.5) * self.ev_spacing_ns[a];
                if te > t_to_ns as f64 {
                    break;
                }
                let k = self.decay(te - t, false);
                self.coil[a].relax(&self.coil_target[a], k);
                t = te;
                partial = true;
                self.field[a] += self.ev_sign[a];
                self.ev_done[a] += 1;
                self.coil_target[a] = coil_target(&self.d, self.field[a]);
            }
            let k = self.decay(t_to_ns as f64 - t, !partial);
            self.coil[a].relax(&self.coil_target[a], k);
        }
    }

    /// The velocity changes `[opening, closing]` (each `[frame, load]`, m/s) that the pushes
    /// give in the sub-step from `t_start_ns` to `t_end_ns`, to be added to its two half kicks.
    ///
    /// The momentum given is exactly `∫ F dt` over the part of each push inside the sub-step,
    /// whatever the push's start and duration (not rounded to whole sub-steps). It is split
    /// between the two kicks with the weights `(t_end − t)/h` and `(t − t_start)/h` over that
    /// part: an impulse at time `t` inside the sub-step then also moves the body by
    /// `(t_end − t) J/m` by the sub-step's end, as it would exactly (for the push alone), and a
    /// push over whole sub-steps acts as a constant force over them in velocity Verlet.
    fn push_kicks(&self, t_start_ns: u64, t_end_ns: u64) -> [[V3; 2]; 2] {
        let mut dv = [[[0.0; 3]; 2]; 2];
        let h = (t_end_ns - t_start_ns) as f64 * 1e-9;
        let t_a = t_start_ns as f64 * 1e-9;
        for p in &self.pushes {
            // The push's interval relative to the sub-step's start.
            let rel0 = p.start_s - t_a;
            let rel1 = rel0 + p.duration_s;
            if !(rel1 > 0.0 && rel0 < h) || p.duration_s <= 0.0 {
                continue;
            }
            let (lo, hi) = (rel0.max(0.0), rel1.min(h));
            // Inside the sub-step: the duration itself (no cancellation for short pushes).
            let overlap = if rel0 >= 0.0 && rel1 <= h { p.duration_s } else { hi - lo };
            let closing = overlap * (0.5 * (lo + hi) / h).clamp(0.0, 1.0);
            let (body, inv_m) = if p.body == Body::Load { (1, self.d.inv_m_l) } else { (0, self.d.inv_m_f) };
            for (kick, w) in [(0, overlap - closing), (1, closing)] {
                for k in 0..3 {
                    dv[kick][body][k] += p.force_n[k] * w * inv_m;
                }
            }
        }
        dv
    }

    /// One velocity-Verlet sub-step of `h` seconds from `t_start_ns` to `t_end_ns`. The
    /// velocity-dependent forces at the end of the step use the predicted velocity
    /// `v_n + h a_n` (second order), the conservative ones are those of plain Verlet. The
    /// pushes' impulses ([`Self::push_kicks`]) are added to the two half kicks.
    #[inline]
    fn substep(&mut self, h: f64, t_start_ns: u64, t_end_ns: u64) {
        let hh = 0.5 * h;
        let mut s = self.s;
        let kicks = if self.pushes.is_empty() { None } else { Some(self.push_kicks(t_start_ns, t_end_ns)) };
        let e0 = &self.ev;
        let mut wdot = [0.0; 2];
        for a in 0..2 {
            let tq = e0.torque[a] + self.rotor_torque(a, e0.sin_lag[a], s.omega[a]);
            wdot[a] = (tq - 0.5 * e0.jp[a] * s.omega[a] * s.omega[a]) * e0.inv_j[a];
            s.omega[a] += hh * wdot[a];
        }
        for k in 0..3 {
            s.fv[k] += hh * e0.acc_f[k];
            s.lv[k] += hh * e0.acc_l[k];
        }
        if let Some([[f, l], _]) = kicks {
            for k in 0..3 {
                s.fv[k] += f[k];
                s.lv[k] += l[k];
            }
        }
        for a in 0..2 {
            s.alpha[a] += h * s.omega[a];
        }
        for k in 0..3 {
            s.fp[k] += h * s.fv[k];
            s.lp[k] += h * s.lv[k];
        }
        let mut pred = s;
        for a in 0..2 {
            pred.omega[a] += hh * wdot[a];
        }
        for k in 0..3 {
            pred.fv[k] += hh * e0.acc_f[k];
            pred.lv[k] += hh * e0.acc_l[k];
        }
        if let Some([_, [f, l]]) = kicks {
            for k in 0..3 {
                pred.fv[k] += f[k];
                pred.lv[k] += l[k];
            }
        }
        self.advance_coils(t_start_ns, t_end_ns);
        let ev = self.eval(&pred);
        for a in 0..2 {
            let w = pred.omega[a];
            let tq = ev.torque[a] + self.rotor_torque(a, ev.sin_lag[a], w);
            s.omega[a] += hh * (tq - 0.5 * ev.jp[a] * w * w) * ev.inv_j[a];
        }
        for k in 0..3 {
            s.fv[k] += hh * ev.acc_f[k];
            s.lv[k] += hh * ev.acc_l[k];
        }
        if let Some([_, [f, l]]) = kicks {
            for k in 0..3 {
                s.fv[k] += f[k];
                s.lv[k] += l[k];
            }
        }
        for i in 0..6 {
            if ev.slack[i] && !self.ev.slack[i] {
                self.slack_events += 1;
            }
            self.tension_min_n = self.tension_min_n.min(ev.tensions[i]);
            self.tension_max_n = self.tension_max_n.max(ev.tensions[i]);
        }
        self.s = s;
        self.ev = ev;
    }

    /// Motor and friction torque on the drum of axis `a` (N·m) for `sin_lag` (see [`Eval`])
    /// and drum speed `omega`.
    #[inline]
    fn rotor_torque(&self, a: usize, sin_lag: f64, omega: f64) -> f64 {
        let d = &self.d;
        let g = d.gear[a];
        let w = g * omega;
        let motor = -self.pull_out(w.abs()) * sin_lag - d.c_em * (w - self.field_rate[a]);
        g * motor - d.c_visc * omega - d.tau_c * (omega * d.inv_w_c).clamp(-1.0, 1.0)
    }

    /// Field strength `A'(w)` per unit current at motor speed `w` ≥ 0 (rad/s), N·m.
    #[inline]
    fn pull_out(&self, w: f64) -> f64 {
        let d = &self.d;
        let x = w * d.inv_amp_dw;
        if x < AMP_TABLE as f64 {
            let i = x as usize;
            let f = x - i as f64;
            d.amp_table[i] + f * (d.amp_table[i + 1] - d.amp_table[i])
        } else {
            let fs = w * f64::from(self.params.stepper.full_steps_per_rev) / TAU;
            self.params.stepper.pull_out_torque_n_m(fs) * (1.0 + (d.nr_tau * w).powi(2)).sqrt()
        }
    }

    /// Cable forces and torque of one module (axis `a`) at in-plane point `p`, velocity `pd`.
    #[inline]
    fn module(&self, a: usize, alpha: f64, omega: f64, p: [f64; 2], pd: [f64; 2]) -> ModOut {
        let tab = &self.d.tab[a];
        let gj = tab.g(alpha);
        let hm = &tab.hmcm;
        let r1 = hm.crd_radius_m;
        let mut out = ModOut { gp: gj.d1, gpp: gj.d2, ..ModOut::default() };
        let us = [(tab.s1_at_zero_m - gj.g, -gj.d1), (tab.s2_at_zero_m + r1 * alpha, r1)];
        let l0 = [us[0].0 + hm.c_d_m, us[1].0 + hm.c_d_m];
        let inv_both = 1.0 / (l0[0] * l0[1]);
        let inv_l0s = [inv_both * l0[1], inv_both * l0[0]];
        for c in 0..2 {
            let geo = cable_geo(hm, c as u8 + 1, p);
            let (u, du) = us[c];
            let inv_l0 = inv_l0s[c];
            let k = self.d.ea * inv_l0;
            let s = geo.length_m - u;
            let sdot = -(geo.unit[0] * pd[0] + geo.unit[1] * pd[1]) - du * omega;
            let traw = k * (s + self.d.tau_d * sdot);
            let t = if s > 0.0 && traw > 0.0 { traw } else { 0.0 };
            if s > 0.0 {
                let e = 0.5 * k * s * s;
                out.elastic_j += e;
                if t > 0.0 {
                    out.torque += du * (t + e * inv_l0);
                }
            }
            out.tension[c] = t;
            out.unit[c] = geo.unit;
            out.tangent_x[c] = geo.tangent_x_m;
            out.force[0] += t * geo.unit[0];
            out.force[1] += t * geo.unit[1];
        }
        out
    }

    /// Forces, tensions and inertias at state `s` (without the pushes: [`Self::push_kicks`]).
    fn eval(&self, s: &State) -> Eval {
        let d = &self.d;
        // HMCMs 1/2: the frame in their (turned) plane.
        let fp = s.fp;
        let rho_f = (fp[0] * fp[0] + fp[2] * fp[2]).sqrt();
        let r = [s.lp[0] - fp[0], s.lp[1] - fp[1], s.lp[2] - fp[2]];
        let rho_l = (r[1] * r[1] + r[2] * r[2]).sqrt();
        // One division for 1/ρ_f and 1/ρ_l.
        let inv_both = 1.0 / (rho_f * rho_l);
        let inv = inv_both * rho_l;
        let er = [fp[0] * inv, 0.0, fp[2] * inv];
        let m12 = self.module(1, s.alpha[1], s.omega[1], [fp[1], -rho_f], [s.fv[1], -dot(er, s.fv)]);
        let f12 = [-2.0 * m12.force[1] * er[0], 2.0 * m12.force[0], -2.0 * m12.force[1] * er[2]];
        // HMCM 3: the load relative to the frame in HMCM 3's (turned) plane.
        let rv = [s.lv[0] - s.fv[0], s.lv[1] - s.fv[1], s.lv[2] - s.fv[2]];
        let inv = inv_both * rho_f;
        let e3 = [0.0, r[1] * inv, r[2] * inv];
        let m3 = self.module(0, s.alpha[0], s.omega[0], [r[0], -rho_l], [rv[0], -dot(e3, rv)]);
        let f3 = [m3.force[0], -m3.force[1] * e3[1], -m3.force[1] * e3[2]];
        // Swing damping on the out-of-plane rates.
        let ephi = [0.0, -e3[2], e3[1]];
        let dl = -d.c_load * dot(ephi, rv);
        let epsi = [-er[2], 0.0, er[0]];
        let df = -d.c_frame * dot(epsi, s.fv);
        let mut ev = Eval::default();
        for k in 0..3 {
            let fl = f3[k] + dl * ephi[k];
            ev.acc_l[k] = fl * d.inv_m_l;
            ev.acc_f[k] = (f12[k] - f3[k] - dl * ephi[k] + df * epsi[k]) * d.inv_m_f;
        }
        ev.acc_l[2] -= d.grav;
        ev.acc_f[2] -= d.grav;
        // Measured swing frequencies: the horizontal springs of `swing_kappa` (the frame carries
        // the load along x, so mode x's spring acts on both bodies' mass, as its damping does).
        if let Some(kappa) = d.swing_kappa[1] {
            let f = d.m_l * kappa * r[1];
            ev.acc_l[1] -= f * d.inv_m_l;
            ev.acc_f[1] += f * d.inv_m_f;
        }
        if let Some(kappa) = d.swing_kappa[0] {
            ev.acc_f[0] -= (d.m_f + d.m_l) * kappa * fp[0] * d.inv_m_f;
        }
        ev.torque = [m3.torque, 2.0 * m12.torque];
        for (a, m) in [(0usize, &m3), (1, &m12)] {
            let r1 = d.tab[a].hmcm.crd_radius_m;
            ev.inv_j[a] = 1.0 / (d.j_const[a] + d.jp_coef[a] * (m.gp * m.gp + r1 * r1));
            ev.jp[a] = d.jp_coef[a] * 2.0 * m.gp * m.gpp;
            let (sn, cs) = (d.rotor_teeth * d.gear[a] * s.alpha[a]).sin_cos();
            let f = &self.coil[a].f;
            ev.sin_lag[a] = sn * f[0] - cs * f[1];
        }
        ev.elastic_j = m3.elastic_j + 2.0 * m12.elastic_j;
        // Reported tensions: HMCM 3 directly; HMCMs 1/2 split by the frame's roll/yaw balance.
        ev.tensions[4] = m3.tension[0];
        ev.tensions[5] = m3.tension[1];
        let mut dd = [0.0; 3];
        for j in 0..2 {
            let u = m3.unit[j];
            let u3 = [u[0], -u[1] * e3[1], -u[1] * e3[2]];
            let w = m3.tension[j] * m3.tangent_x[j] * d.inv_half_width;
            for k in 0..3 {
                dd[k] += w * u3[k];
            }
        }
        // Only the y (yaw) and z (roll) components are set by the moment balance; the in-plane
        // components follow from the plane's orientation (e_ρz = −cos ψ).
        let (u1, u2) = (m12.unit[0], m12.unit[1]);
        let det = u1[0] * u2[1] - u2[0] * u1[1];
        let inv = 1.0 / (det * er[2]);
        let (du, dw) = (0.5 * dd[1], -0.5 * dd[2] * inv * det);
        let inv_det = inv * er[2];
        let dt1 = (du * u2[1] - u2[0] * dw) * inv_det;
        let dt2 = (u1[0] * dw - du * u1[1]) * inv_det;
        let split = [-dt1, -dt2, dt1, dt2];
        for (i, &dt) in split.iter().enumerate() {
            let base = m12.tension[i % 2];
            let t = base + dt;
            ev.tensions[i] = if base > 0.0 && t > 0.0 { t } else { 0.0 };
        }
        for i in 0..6 {
            ev.slack[i] = ev.tensions[i] <= 0.0;
        }
        ev
    }

    /// The truth at the present instant.
    pub fn truth(&self) -> Truth {
        let s = &self.s;
        let d = &self.d;
        let r = [s.lp[0] - s.fp[0], s.lp[1] - s.fp[1], s.lp[2] - s.fp[2]];
        let rv = [s.lv[0] - s.fv[0], s.lv[1] - s.fv[1], s.lv[2] - s.fv[2]];
        let rho_l = (r[1] * r[1] + r[2] * r[2]).sqrt();
        let rho_f = (s.fp[0] * s.fp[0] + s.fp[2] * s.fp[2]).sqrt();
        let mut lost = [0; 2];
        let mut cmd = [0.0; 2];
        for a in 0..2 {
            let (c, f) = (&self.coil_target[a].f, &self.coil[a].f);
            let field_e =
                self.field[a] as f64 * d.step_e + (c[0] * f[1] - c[1] * f[0]).atan2(c[0] * f[0] + c[1] * f[1]);
            let lag_e = field_e - d.rotor_teeth * d.gear[a] * s.alpha[a];
            let cycle_steps = (TAU / d.step_e).round() as i64;
            lost[a] = (lag_e / TAU).round() as i64 * cycle_steps;
            cmd[a] = self.field[a] as f64 / d.steps_per_rad[a];
        }
        Truth {
            t_ns: self.t_ns,
            alpha_rad: s.alpha,
            omega_rad_s: s.omega,
            commanded_alpha_rad: cmd,
            lost_steps: lost,
            load_swing_rad: r[1].atan2(-r[2]),
            load_swing_rate_rad_s: (-r[2] * rv[1] + r[1] * rv[2]) / (rho_l * rho_l),
            frame_swing_rad: s.fp[0].atan2(-s.fp[2]),
            frame_swing_rate_rad_s: (-s.fp[2] * s.fv[0] + s.fp[0] * s.fv[2]) / (rho_f * rho_f),
            load_pos_m: s.lp,
            load_vel_m_s: s.lv,
            frame_pos_m: s.fp,
            frame_vel_m_s: s.fv,
            load_pendulum_length_m: rho_l,
            frame_pendulum_length_m: rho_f,
            tensions_n: self.ev.tensions,
            slack: self.ev.slack,
            slack_events: self.slack_events,
        }
    }

    /// Total mechanical energy (J): kinetic energy of the bodies and drums, gravity (zero at
    /// HMCM 1/2's pulley height), cable strain energy, and the steppers' magnetic potential
    /// `A₀/N_r (1 − cos(N_r θ − θ_field))` at the holding amplitude, and with measured swing
    /// frequencies their springs' `½ m κ h²`. Conserved when all damping and friction are zero
    /// and the commands do not change.
    pub fn energy_j(&self) -> f64 {
        let s = &self.s;
        let d = &self.d;
        let ev = self.eval(s);
        let mut e = 0.5 * d.m_f * dot(s.fv, s.fv) + 0.5 * d.m_l * dot(s.lv, s.lv);
        e += d.grav * (d.m_f * s.fp[2] + d.m_l * s.lp[2]);
        e += ev.elastic_j;
        let ry = s.lp[1] - s.fp[1];
        let [kx, ky] = d.swing_kappa.map(|k| k.unwrap_or(0.0));
        e += 0.5 * (d.m_l * ky * ry * ry + (d.m_f + d.m_l) * kx * s.fp[0] * s.fp[0]);
        for a in 0..2 {
            e += 0.5 * s.omega[a] * s.omega[a] / ev.inv_j[a];
            let (sn, cs) = (d.rotor_teeth * d.gear[a] * s.alpha[a]).sin_cos();
            let f = &self.coil[a].f;
            e += self.d.holding_n_m / d.rotor_teeth * (f[0].hypot(f[1]) - (cs * f[0] + sn * f[1]));
        }
        e
    }

    /// Where the load comes to rest `(x, y, z)` (m) if the commands stay as they are: the
    /// static equilibrium for the present step positions, each rotor in the detent of the
    /// electrical cycle it is in now (so lost steps are accounted for).
    pub fn rest_position_m(&self) -> Result<[f64; 3], PlantError> {
        let mut cycles = [0.0; 2];
        for (a, c) in cycles.iter_mut().enumerate() {
            let el = self.d.rotor_teeth * self.d.gear[a] * self.s.alpha[a] - self.field[a] as f64 * self.d.step_e;
            *c = (el / TAU).round();
        }
        let eq = self.equilibrium(self.field, Some(cycles))?;
        Ok([eq.u_l, eq.u_f, -eq.rho_f - eq.rho_l])
    }

    /// The unstretched nominal configuration at `steps` (rotors at the detents).
    fn unstretched(&self, steps: [i64; 2]) -> Result<Equilibrium, PlantError> {
        let mut e = Equilibrium::default();
        for a in 0..2 {
            e.alpha[a] = steps[a] as f64 * self.d.step_e / (self.d.rotor_teeth * self.d.gear[a]);
        }
        let t = &self.d.tab;
        let x = |a: usize| {
            t[a].hmcm.forward_kinematics(e.alpha[a], ArcModel::Exact).map_err(|err| PlantError::NoEquilibrium {
                module: if a == 0 { "hmcm3" } else { "hmcm12" },
                alpha_rad: e.alpha[a],
                detail: err.to_string(),
            })
        };
        e.u_l = x(0)?.v;
        e.u_f = x(1)?.v;
        e.rho_l = t[0].hmcm.d_l_m;
        e.rho_f = t[1].hmcm.d_l_m;
        Ok(e)
    }

    /// The static equilibrium at the step positions `steps`, the rotors `cycles` electrical
    /// cycles from the field (0 when `None`).
    fn equilibrium(&self, steps: [i64; 2], cycles: Option<[f64; 2]>) -> Result<Equilibrium, PlantError> {
        let d = &self.d;
        let weights = [d.m_l * d.grav, 0.5 * (d.m_f + d.m_l) * d.grav];
        let mut e = Equilibrium::default();
        for a in 0..2 {
            let axis = Axis::BOTH[a];
            let field_e = steps[a] as f64 * d.step_e + TAU * cycles.map_or(0.0, |c| c[a]);
            let n_g = d.rotor_teeth * d.gear[a];
            let mut amp = d.holding_n_m;
            if d.half && steps[a] & 1 != 0 {
                amp *= FRAC_1_SQRT_2;
            }
            let mut alpha = field_e / n_g;
            let mut p = [0.0; 2];
            for _ in 0..50 {
                let (pp, torque) = module_equilibrium(&d.tab[a], d.ea, alpha, weights[a], &p)?;
                p = pp;
                let q = torque * d.n_mod[a] / d.gear[a];
                if q.abs() > amp {
                    return Err(PlantError::HoldingTorqueExceeded {
                        axis: axis.name(),
                        required_n_m: q.abs(),
                        available_n_m: amp,
                    });
                }
                let next = (field_e + (q / amp).asin()) / n_g;
                let done = (next - alpha).abs() < 1e-15 * (1.0 + alpha.abs());
                alpha = next;
                if done {
                    break;
                }
            }
            e.alpha[a] = alpha;
            let (u, rho) = (p[0], -p[1]);
            if a == 0 {
                (e.u_l, e.rho_l) = (u, rho);
            } else {
                (e.u_f, e.rho_f) = (u, rho);
            }
        }
        Ok(e)
    }
}

/// The phase currents of one motor as a vector `f` in the field's frame: its direction is
/// the field's electrical angle, its length the strength (1 with two phases on at the rated
/// current, 1/√2 with one).
#[derive(Debug, Clone, Copy, Default)]
struct Coil {
    f: [f64; 2],
}

impl Coil {
    /// First-order relaxation towards `target` with `decay = exp(−Δt/τ)`.
    #[inline]
    fn relax(&mut self, target: &Coil, decay: f64) {
        self.f[0] = target.f[0] + (self.f[0] - target.f[0]) * decay;
        self.f[1] = target.f[1] + (self.f[1] - target.f[1]) * decay;
    }
}

/// Samples of the pull-out amplitude table.
const AMP_TABLE: usize = 512;

/// The phase-current target of step position `n`: `n` steps of electrical angle, strength 1/√2
/// at one-phase-on half-step positions.
fn coil_target(d: &Derived, n: i64) -> Coil {
    let k = if d.half { n.rem_euclid(8) } else { 2 * n.rem_euclid(4) };
    let h = FRAC_1_SQRT_2;
    let dirs = [[1.0, 0.0], [h, h], [0.0, 1.0], [-h, h], [-1.0, 0.0], [-h, -h], [0.0, -1.0], [h, -h]];
    let m = if d.half && n & 1 != 0 { FRAC_1_SQRT_2 } else { 1.0 };
    let [x, y] = dirs[k as usize];
    Coil { f: [m * x, m * y] }
}

/// The commands an axis accepts: drum angles and motor steps of `|position| ≤ position_limit_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandRange {
    /// Lowest and highest drum angle (rad).
    pub alpha_rad: (f64, f64),
    /// Lowest and highest step target (motor steps), inside the angles.
    pub steps: (i64, i64),
}

/// The commands `axis` accepts with `params` (which are not validated here).
pub fn command_range(params: &PlantParams, axis: Axis) -> Result<CommandRange, PlantError> {
    let lim = params.position_limit_m;
    let h = params.hmcm(axis);
    let err = |e: crate::hmcm::HmcmError| PlantError::InvalidParam {
        field: "position_limit_m".into(),
        value: Num(lim).to_string(),
        allowed: e.to_string(),
    };
    let lo = h.inverse_kinematics(lim, ArcModel::Exact).map_err(err)?.v;
    let hi = h.inverse_kinematics(-lim, ArcModel::Exact).map_err(err)?.v;
    let spr = params.steps_per_rad(axis);
    Ok(CommandRange { alpha_rad: (lo, hi), steps: ((lo * spr).ceil() as i64, (hi * spr).floor() as i64) })
}

/// A static configuration: drum angles, in-plane positions of the load (`u_l` along HMCM 3,
/// `rho_l` below its pulley line) and of the frame.
#[derive(Debug, Clone, Copy, Default)]
struct Equilibrium {
    alpha: [f64; 2],
    u_l: f64,
    rho_l: f64,
    u_f: f64,
    rho_f: f64,
}

/// Newton solve of one module's in-plane equilibrium carrying `weight_n` at drum angle
/// `alpha`; `guess` is the previous solution or zeros. Returns the point `(x, z)` and the
/// cable torque on the drum (N·m, one module).
fn module_equilibrium(
    tab: &ModuleTable,
    ea: f64,
    alpha: f64,
    weight_n: f64,
    guess: &[f64; 2],
) -> Result<([f64; 2], f64), PlantError> {
    let hm = &tab.hmcm;
    let fail = |detail: String| PlantError::NoEquilibrium { module: tab.name, alpha_rad: alpha, detail };
    let mut p = if guess[1] < 0.0 {
        *guess
    } else {
        let x = hm.forward_kinematics(alpha, ArcModel::Exact).map_err(|e| fail(e.to_string()))?.v;
        [x, -hm.d_l_m - 1e-4]
    };
    let gj = tab.g(alpha);
    let us = [(tab.s1_at_zero_m - gj.g, -gj.d1), (tab.s2_at_zero_m + hm.crd_radius_m * alpha, hm.crd_radius_m)];
    for _ in 0..100 {
        let mut f = [0.0, -weight_n];
        let mut jac = [[0.0; 2]; 2];
        let mut torque = 0.0;
        let mut all_taut = true;
        for (c, &(u, du)) in us.iter().enumerate() {
            let g = cable_geo(hm, c as u8 + 1, p);
            let l0 = u + hm.c_d_m;
            let k = ea / l0;
            let s = g.length_m - u;
            all_taut &= s > 0.0;
            let t = k * s.max(0.0);
            torque += du * (t + 0.5 * k * s.max(0.0).powi(2) / l0);
            let n = g.unit;
            for i in 0..2 {
                f[i] += t * n[i];
                for j in 0..2 {
                    let id = if i == j { 1.0 } else { 0.0 };
                    jac[i][j] += -k * n[i] * n[j] - t / g.straight_m * (id - n[i] * n[j]);
                }
            }
        }
        if f[0].abs().max(f[1].abs()) <= 1e-12 * weight_n {
            if !all_taut {
                return Err(fail("a cable is slack at the equilibrium".into()));
            }
            return Ok((p, torque));
        }
        let det = jac[0][0] * jac[1][1] - jac[0][1] * jac[1][0];
        if !(det.is_finite() && det != 0.0) {
            return Err(fail(format!("singular stiffness (det = {det})")));
        }
        let dx = -(jac[1][1] * f[0] - jac[0][1] * f[1]) / det;
        let dz = -(-jac[1][0] * f[0] + jac[0][0] * f[1]) / det;
        // Keep the step small while a cable is slack (the stiffness there is one-sided).
        let lim = if all_taut { 0.01 } else { 1e-4 };
        let scale = (lim / dx.abs().max(dz.abs())).min(1.0);
        p = [p[0] + scale * dx, p[1] + scale * dz];
    }
    Err(fail("Newton iteration did not converge in 100 steps".into()))
}

fn check_target(d: &Derived, axis: Axis, target: i64) -> Result<(), PlantError> {
    let a = axis as usize;
    if target < d.step_min[a] || target > d.step_max[a] {
        return Err(PlantError::TargetOutOfRange {
            axis: axis.name(),
            target,
            alpha_rad: target as f64 / d.steps_per_rad[a],
            min: d.step_min[a],
            max: d.step_max[a],
            alpha_min_rad: d.alpha_cmd_lim[a].0,
            alpha_max_rad: d.alpha_cmd_lim[a].1,
            limit_m: d.position_limit_m,
        });
    }
    Ok(())
}

#[cfg(test)]
mod push_tests {
    use super::*;

    /// The step counts of the middle of both axes' command ranges.
    fn centre(p: &PlantParams) -> [i64; 2] {
        Axis::BOTH.map(|axis| {
            let (lo, hi) = command_range(p, axis).unwrap().steps;
            (lo + hi) / 2
        })
    }

    /// The load's y position over 2.5 s at 1 ms control periods from rest, the commands held,
    /// with `push` if any.
    fn response(p: &PlantParams, push: Option<Push>) -> Vec<f64> {
        let st = centre(p);
        let mut pl = Plant::new(p, 0, Start::at_rest(st)).unwrap();
        if let Some(push) = push {
            pl.schedule_push(push).unwrap();
        }
        (0..2500)
            .map(|_| {
                pl.step(1e-3, st).unwrap();
                pl.truth().load_pos_m[1]
            })
            .collect()
    }

    /// Peak of the response to `push` relative to the run without it (m).
    fn amplitude(p: &PlantParams, base: &[f64], push: Push) -> f64 {
        response(p, Some(push)).iter().zip(base).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
    }

    /// The swing a short push starts from rest is linear in its impulse F·duration, whatever the
    /// duration (down to far below a 0.2 ms physics sub-step) and wherever it starts on the
    /// sub-steps' grid, and matches the impulse–momentum estimate J/(m ω).
    #[test]
    fn push_impulse_is_force_times_duration() {
        let p = PlantParams { swing_damping_ratio: 0.0, ..PlantParams::default() };
        let base = response(&p, None);
        let load = |start_s, duration_s, f| Push { body: Body::Load, start_s, duration_s, force_n: [0.0, f, 0.0] };
        let truth = Plant::new(&p, 0, Start::at_rest(centre(&p))).unwrap().truth();
        let w = (p.gravity_m_s2 / truth.load_pendulum_length_m).sqrt();
        let expect = 1.0 / (p.load_mass_kg * w);
        let reference = amplitude(&p, &base, load(0.5, 1e-3, 1.0)) / 1e-3;
        assert!((reference / expect - 1.0).abs() < 0.02, "{reference} vs {expect}");
        // Starts on the grid, inside a sub-step, and 50 µs before a sub-step's end.
        for start in [0.5, 0.500_037, 0.500_15] {
            for dur in [1e-6, 1e-4, 2e-4, 4e-4, 1e-3] {
                let per_s = amplitude(&p, &base, load(start, dur, 1.0)) / dur;
                eprintln!(
                    "1 N at {start} s for {dur:e} s: amplitude/(F·duration) {per_s:.6} m/(N·s), J/(m ω) {expect:.6}"
                );
                assert!((per_s / reference - 1.0).abs() < 1e-3, "{start} {dur}: {per_s} vs {reference}");
            }
        }
        // The same impulse 1e-5 N·s from 1e4 N over 1 ns and from 0.01 N over 1 ms.
        let short = amplitude(&p, &base, load(0.500_037, 1e-9, 1e4));
        let long = amplitude(&p, &base, load(0.5, 1e-3, 1e-2));
        eprintln!("1e-5 N·s over 1 ns: {short:e} m, over 1 ms: {long:e} m");
        assert!((short / long - 1.0).abs() < 0.01, "{short} vs {long}");
    }
}
