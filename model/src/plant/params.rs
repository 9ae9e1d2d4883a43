//! Parameters of the plant simulator ([`PlantParams`]) with their defaults (the paper's
//! prototype, §VIII, plus documented assumptions for what the paper does not give) and
//! their validation: every error names the field, the offending value and the allowed range.
//!
//! # Assumed values (not in the paper)
//! | field | default | why |
//! |---|---|---|
//! | `frame_mass_kg` | 1.0 kg | aluminium-profile lower frame with HMCM 3, motor 2 and gears |
//! | `frame_half_width_m` | 0.5 m | HMCM 1/2 planes at the ends of HMCM 3's span (its pulleys sit at the attachment points) |
//! | `drum_inertia_kg_m2` | 2e-5 kg·m² | VRD + CRD + shaft share per module, 3-D printed PLA |
//! | `pulley_inertia_kg_m2` | 1e-6 kg·m² | one 30 mm PLA idle pulley with bearing |
//! | `gear_ratio_x` | 1.0 | motor-2 angle per HMCM-3 drum angle (gear pair of Fig. 9; ratio not given) |
//! | `cable_damping_s` | 3e-4 s | Kelvin–Voigt time constant of the plastic cable: about 2 % of critical on the in-plane elastic mode |
//! | `swing_damping_ratio` | 0.002 | pulley friction and air drag on the swing: "lasts for minutes" (DESIGN §3.8) |
//! | stepper | see [`StepperParams`] | a 12 V NEMA 17 on an L293D (0.6 A a phase, no current control) |
//! | friction | 1e-5 N·m·s/rad, 2e-3 N·m | bearing drag and a small Coulomb friction on each drum shaft |
//! | load cells | `hmcm1.cable1`, `hmcm3.cable1` | DESIGN §3.8's recommended placement |

use crate::config::{Axis as CfgAxis, CraneConfig};
use crate::hmcm::Hmcm;
use crate::num::Num;
use std::fmt;
use std::str::FromStr;
use thiserror::Error;

/// Standard gravity (m/s²), the default of [`PlantParams::gravity_m_s2`].
pub const STANDARD_GRAVITY_M_S2: f64 = 9.80665;

/// Errors of the plant's parameters, inputs and state. Each names what was wrong, the value
/// and what is allowed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlantError {
    /// A parameter is out of its range.
    #[error("invalid plant parameter {field} = {value} (allowed: {allowed})")]
    InvalidParam {
        /// The field's path, e.g. `stepper.rotor_inertia_kg_m2`.
        field: String,
        /// The offending value, formatted.
        value: String,
        /// The allowed range.
        allowed: String,
    },
    /// A load-cell cable name that is not `hmcm<1..3>.cable<1..2>`.
    #[error("unknown cable name {name:?}: expected hmcm<1..3>.cable<1..2>, e.g. \"hmcm1.cable1\"")]
    BadCableName {
        /// The name given.
        name: String,
    },
    /// A control time step that is not finite, not positive or above 1 s.
    #[error("invalid control time step dt = {} s (allowed: 1 µs to 1 s)", Num(*.dt_s))]
    BadTimeStep {
        /// The time step given (s).
        dt_s: f64,
    },
    /// A step target outside the drum angles the plant models.
    #[error(
        "step target {target} of axis {axis} (alpha = {} rad) is outside the steps {min}..={max} \
         (alpha {}..={} rad, |position| <= {} m)",
        Num(*.alpha_rad),
        Num(*.alpha_min_rad),
        Num(*.alpha_max_rad),
        Num(*.limit_m)
    )]
    TargetOutOfRange {
        /// `"x"` or `"y"`.
        axis: &'static str,
        /// The target (motor steps).
        target: i64,
        /// The drum angle it stands for (rad).
        alpha_rad: f64,
        /// Lowest allowed target (motor steps).
        min: i64,
        /// Highest allowed target (motor steps).
        max: i64,
        /// Lowest allowed drum angle (rad).
        alpha_min_rad: f64,
        /// Highest allowed drum angle (rad).
        alpha_max_rad: f64,
        /// Largest allowed |position| in the module frame (m).
        limit_m: f64,
    },
    /// The true rotor left the tabulated drum-angle range (it slipped past the span).
    #[error(
        "axis {axis}: the rotor reached alpha = {} rad, outside the modelled range {}..={} rad",
        Num(*.alpha_rad),
        Num(*.min_rad),
        Num(*.max_rad)
    )]
    RotorOutOfRange {
        /// `"x"` or `"y"`.
        axis: &'static str,
        /// The rotor's drum angle (rad).
        alpha_rad: f64,
        /// Lowest modelled drum angle (rad).
        min_rad: f64,
        /// Highest modelled drum angle (rad).
        max_rad: f64,
    },
    /// The motor cannot hold the static load at the start position.
    #[error("axis {axis}: the static cable torque {required_n_m} N·m exceeds the holding torque {available_n_m} N·m")]
    HoldingTorqueExceeded {
        /// `"x"` or `"y"`.
        axis: &'static str,
        /// Static torque needed on the motor shaft (N·m).
        required_n_m: f64,
        /// Holding torque available (N·m).
        available_n_m: f64,
    },
    /// The static equilibrium of a module was not found.
    #[error("no static equilibrium for {module} at alpha = {alpha_rad} rad: {detail}")]
    NoEquilibrium {
        /// `"hmcm12"` or `"hmcm3"`.
        module: &'static str,
        /// Drum angle (rad).
        alpha_rad: f64,
        /// What failed.
        detail: String,
    },
    /// A disturbance that is not well formed.
    #[error("invalid push: {field} = {value} (allowed: {allowed})")]
    BadPush {
        /// The field.
        field: &'static str,
        /// The value, formatted.
        value: String,
        /// The allowed range.
        allowed: &'static str,
    },
    /// The state became non-finite (a parameter set far outside what the integrator's step supports).
    #[error("the simulation diverged at t = {} s ({what} is not finite)", Num(*.t_s))]
    Diverged {
        /// Simulated time (s).
        t_s: f64,
        /// Which state.
        what: &'static str,
    },
}

fn invalid(field: impl Into<String>, value: impl fmt::Display, allowed: impl Into<String>) -> PlantError {
    PlantError::InvalidParam { field: field.into(), value: value.to_string(), allowed: allowed.into() }
}

/// Checks `lo <(=) v <(=) hi` for a finite `v`; `open_lo` makes the lower bound exclusive.
fn check(field: &str, v: f64, lo: f64, open_lo: bool, hi: f64) -> Result<(), PlantError> {
    let ok = v.is_finite() && if open_lo { v > lo } else { v >= lo } && v <= hi;
    if ok {
        Ok(())
    } else {
        Err(invalid(field, Num(v), format!("{}{}, {}]", if open_lo { "(" } else { "[" }, Num(lo), Num(hi))))
    }
}

/// Step mode of the L293D bridge: the configuration's type (one definition).
pub use crate::config::StepMode;

/// One point of the pull-out torque–speed curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PullOutPoint {
    /// Rotor speed (full steps per second).
    pub speed_full_steps_per_s: f64,
    /// Largest torque the motor sustains at that speed, its peak of the sinusoidal torque–angle curve (N·m).
    pub torque_n_m: f64,
}

/// One stepper motor with its driver (both axes use the same model).
///
/// Defaults (assumptions, DESIGN §1): a 12 V NEMA 17 with 200 full steps a revolution on an
/// L293D bridge at about 0.6 A a phase, half stepping. Holding torque with two phases on
/// 0.2 N·m; pull-out torque falling linearly to 0.05 N·m at 1000 full steps/s (back-EMF
/// against a fixed 12 V, less the L293D's 2.6–3.6 V) and to nothing at 2000 full steps/s;
/// rotor inertia 5.4e-6 kg·m²; electrical damping 5e-3 N·m·s/rad (back-EMF currents in the
/// low-impedance bridge, about 10–15 % of critical on the rotor mode); phase-current time
/// constant L/R = 1 ms (the L293D drives voltage, so the currents, and the field's direction,
/// follow each step with this lag; 12 V NEMA 17 windings have 1–3 ms).
#[derive(Debug, Clone, PartialEq)]
pub struct StepperParams {
    /// Full steps per revolution; a multiple of 4 (a two-phase hybrid motor has a quarter as many rotor teeth).
    pub full_steps_per_rev: u32,
    /// Full or half stepping.
    pub step_mode: StepMode,
    /// Rotor inertia (kg·m²).
    pub rotor_inertia_kg_m2: f64,
    /// Pull-out torque against speed, linear between the points, the last torque held beyond
    /// the last point. The first point is at speed 0 (its torque is the holding torque);
    /// speeds strictly increase; torques are ≥ 0.
    pub pull_out_curve: Vec<PullOutPoint>,
    /// Damping of the rotor's speed relative to the field's speed (N·m·s/rad on the motor shaft).
    pub electrical_damping_n_m_s_per_rad: f64,
    /// Time constant `L/R` of the phase currents (s): the field's direction and strength follow
    /// the commanded step pattern through a first-order lag; 0 makes the field jump with each step.
    pub electrical_time_constant_s: f64,
}

impl Default for StepperParams {
    fn default() -> Self {
        Self {
            full_steps_per_rev: 200,
            step_mode: StepMode::Half,
            rotor_inertia_kg_m2: 5.4e-6,
            pull_out_curve: vec![
                PullOutPoint { speed_full_steps_per_s: 0.0, torque_n_m: 0.20 },
                PullOutPoint { speed_full_steps_per_s: 1000.0, torque_n_m: 0.05 },
                PullOutPoint { speed_full_steps_per_s: 2000.0, torque_n_m: 0.0 },
            ],
            electrical_damping_n_m_s_per_rad: 5e-3,
            electrical_time_constant_s: 1e-3,
        }
    }
}

impl StepperParams {
    /// Motor steps per revolution of the motor shaft (full or half steps).
    pub fn steps_per_rev(&self) -> u32 {
        self.full_steps_per_rev * self.step_mode.steps_per_full_step()
    }

    /// Rotor teeth `N_r` (= full steps per revolution / 4): the electrical angle is `N_r` times the mechanical.
    pub fn rotor_teeth(&self) -> f64 {
        f64::from(self.full_steps_per_rev) / 4.0
    }

    /// Holding torque with two phases on: the curve at speed 0 (N·m).
    pub fn holding_torque_n_m(&self) -> f64 {
        self.pull_out_curve.first().map_or(0.0, |p| p.torque_n_m)
    }

    /// Pull-out torque at `speed_full_steps_per_s` (its absolute value is used), N·m.
    pub fn pull_out_torque_n_m(&self, speed_full_steps_per_s: f64) -> f64 {
        let s = speed_full_steps_per_s.abs();
        let c = &self.pull_out_curve;
        match c.iter().position(|p| p.speed_full_steps_per_s > s) {
            None => c.last().map_or(0.0, |p| p.torque_n_m),
            Some(0) => c[0].torque_n_m,
            Some(i) => {
                let (a, b) = (c[i - 1], c[i]);
                let f = (s - a.speed_full_steps_per_s) / (b.speed_full_steps_per_s - a.speed_full_steps_per_s);
                a.torque_n_m + f * (b.torque_n_m - a.torque_n_m)
            }
        }
    }

    fn validate(&self) -> Result<(), PlantError> {
        let n = self.full_steps_per_rev;
        if n < 4 || !n.is_multiple_of(4) || n > 100_000 {
            return Err(invalid("stepper.full_steps_per_rev", n, "a multiple of 4 from 4 to 100000"));
        }
        check("stepper.rotor_inertia_kg_m2", self.rotor_inertia_kg_m2, 0.0, true, 1.0)?;
        check("stepper.electrical_damping_n_m_s_per_rad", self.electrical_damping_n_m_s_per_rad, 0.0, false, 10.0)?;
        check("stepper.electrical_time_constant_s", self.electrical_time_constant_s, 0.0, false, 0.1)?;
        let c = &self.pull_out_curve;
        if c.is_empty() || c.len() > 64 {
            return Err(invalid("stepper.pull_out_curve", format!("{} points", c.len()), "1 to 64 points"));
        }
        if c[0].speed_full_steps_per_s != 0.0 {
            return Err(invalid(
                "stepper.pull_out_curve[0].speed_full_steps_per_s",
                Num(c[0].speed_full_steps_per_s),
                "0",
            ));
        }
        for (i, p) in c.iter().enumerate() {
            check(&format!("stepper.pull_out_curve[{i}].torque_n_m"), p.torque_n_m, 0.0, false, 100.0)?;
            if i > 0 {
                let prev = c[i - 1].speed_full_steps_per_s;
                if !(p.speed_full_steps_per_s.is_finite() && p.speed_full_steps_per_s > prev) {
                    return Err(invalid(
                        format!("stepper.pull_out_curve[{i}].speed_full_steps_per_s"),
                        Num(p.speed_full_steps_per_s),
                        format!("finite and > the previous point's {}", Num(prev)),
                    ));
                }
            }
        }
        if c[0].torque_n_m <= 0.0 {
            return Err(invalid("stepper.pull_out_curve[0].torque_n_m", c[0].torque_n_m, "> 0 (the holding torque)"));
        }
        Ok(())
    }
}

/// A cable of the crane: module 1..=3 (HMCM 1 and 2 move the frame along y, HMCM 3 the
/// load along x), cable 1 (over `P_b1` to the VRD) or 2 (over `P_b2` to the CRD). Written
/// and parsed as `hmcm<module>.cable<cable>`, e.g. `hmcm1.cable1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CableId {
    /// Module 1, 2 or 3.
    pub module: u8,
    /// Cable 1 or 2.
    pub cable: u8,
}

impl CableId {
    /// All six cables in the order of [`crate::plant::Truth::tensions_n`].
    pub const ALL: [CableId; 6] = [
        CableId { module: 1, cable: 1 },
        CableId { module: 1, cable: 2 },
        CableId { module: 2, cable: 1 },
        CableId { module: 2, cable: 2 },
        CableId { module: 3, cable: 1 },
        CableId { module: 3, cable: 2 },
    ];

    /// Index into the six tensions: `2 (module − 1) + cable − 1`.
    pub fn index(self) -> usize {
        2 * (usize::from(self.module) - 1) + usize::from(self.cable) - 1
    }

    fn is_valid(self) -> bool {
        (1..=3).contains(&self.module) && (1..=2).contains(&self.cable)
    }
}

impl fmt::Display for CableId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "hmcm{}.cable{}", self.module, self.cable)
    }
}

impl FromStr for CableId {
    type Err = PlantError;
    fn from_str(s: &str) -> Result<Self, PlantError> {
        let bad = || PlantError::BadCableName { name: s.to_string() };
        let rest = s.trim().strip_prefix("hmcm").ok_or_else(bad)?;
        let (m, c) = rest.split_once(".cable").ok_or_else(bad)?;
        let id = CableId { module: m.parse().map_err(|_| bad())?, cable: c.parse().map_err(|_| bad())? };
        if id.is_valid() {
            Ok(id)
        } else {
            Err(bad())
        }
    }
}

/// HX711 conversion rate: 10 samples/s (RATE pin low, the OpenScale default) or 80 (jumper).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hx711Rate {
    /// 10 conversions per second.
    Sps10,
    /// 80 conversions per second.
    Sps80,
}

impl Hx711Rate {
    /// Conversion period (ns).
    pub fn period_ns(self) -> u64 {
        match self {
            Hx711Rate::Sps10 => 100_000_000,
            Hx711Rate::Sps80 => 12_500_000,
        }
    }
}

/// How the OpenScale board averages HX711 conversions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AveragingMode {
    /// One output per `n` conversions, their mean (OpenScale firmware 1.2's `get_units(n)`:
    /// it blocks for `n` conversions, so the output rate is the conversion rate / `n`).
    Block,
    /// One output per conversion, the mean of the last `n` conversions (fewer at the start).
    Moving,
}

/// One load cell on a cable, read by an HX711 through an OpenScale-like board.
///
/// Each conversion is the mean tension over its conversion period (the HX711's
/// sigma-delta integrates), times `1 + gain_error`, plus `offset_n` and white Gaussian noise
/// of `noise_sigma_n`, quantized to counts of `lsb_n` (a 24-bit signed count, saturating).
/// The output is the average of `averaging_n` conversions as described by `averaging`.
/// Defaults: 10 SPS, block averaging of 4, no gain or offset error, σ = 0.02 N, LSB 1 mN
/// (assumed for a Phidgets micro load cell on a 24-bit HX711 at gain 128; the real count is
/// finer, the OpenScale's printed 2 decimals of kg are coarser, 0.098 N).
#[derive(Debug, Clone, PartialEq)]
pub struct LoadCellParams {
    /// The cable the cell measures.
    pub cable: CableId,
    /// HX711 conversion rate.
    pub rate: Hx711Rate,
    /// Conversions averaged per output, 1..=64 (OpenScale default 4).
    pub averaging_n: u32,
    /// Block or moving average.
    pub averaging: AveragingMode,
    /// Relative gain error of the calibration (0.01 = reads 1 % high), in (−0.5, 0.5).
    pub gain_error: f64,
    /// Offset error (N), |offset| ≤ 1000.
    pub offset_n: f64,
    /// Standard deviation of the white noise of one conversion (N), ≥ 0.
    pub noise_sigma_n: f64,
    /// Size of one count (N), > 0.
    pub lsb_n: f64,
    /// End of the first conversion after the start (s), in [0, period): the phase of the HX711's clock.
    pub phase_s: f64,
}

impl LoadCellParams {
    /// A cell on `cable` with the default converter settings.
    pub fn on(cable: CableId) -> Self {
        Self {
            cable,
            rate: Hx711Rate::Sps10,
            averaging_n: 4,
            averaging: AveragingMode::Block,
            gain_error: 0.0,
            offset_n: 0.0,
            noise_sigma_n: 0.02,
            lsb_n: 1e-3,
            phase_s: 0.0,
        }
    }

    fn validate(&self, i: usize) -> Result<(), PlantError> {
        let f = |name: &str| format!("load_cells[{i}].{name}");
        if !self.cable.is_valid() {
            return Err(invalid(f("cable"), self.cable, "hmcm<1..3>.cable<1..2>"));
        }
        if !(1..=64).contains(&self.averaging_n) {
            return Err(invalid(f("averaging_n"), self.averaging_n, "1 to 64"));
        }
        let g = self.gain_error;
        if !(g.is_finite() && g > -0.5 && g < 0.5) {
            return Err(invalid(f("gain_error"), g, "(-0.5, 0.5)"));
        }
        check(&f("offset_n"), self.offset_n, -1000.0, false, 1000.0)?;
        check(&f("noise_sigma_n"), self.noise_sigma_n, 0.0, false, 1000.0)?;
        check(&f("lsb_n"), self.lsb_n, 0.0, true, 100.0)?;
        let period = self.rate.period_ns() as f64 * 1e-9;
        let p = self.phase_s;
        if !(p.is_finite() && p >= 0.0 && p < period) {
            return Err(invalid(f("phase_s"), p, format!("[0, {period})")));
        }
        Ok(())
    }
}

/// Limits of the naive (unshaped) move of `cbrc sim --from/--to`, per axis in drum angle.
/// Defaults: 12 rad/s (382 full steps/s, about 0.19 m/s mid-span), 30 rad/s² (about
/// 0.47 m/s²), 300 rad/s³: well inside the motors' torque, and a real swing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NaiveMoveLimits {
    /// Largest drum speed (rad/s).
    pub v_max_rad_s: f64,
    /// Largest drum acceleration (rad/s²).
    pub a_max_rad_s2: f64,
    /// Largest drum jerk (rad/s³).
    pub j_max_rad_s3: f64,
}

impl Default for NaiveMoveLimits {
    fn default() -> Self {
        Self { v_max_rad_s: 12.0, a_max_rad_s2: 30.0, j_max_rad_s3: 300.0 }
    }
}

impl NaiveMoveLimits {
    /// Checks that all three limits are finite and positive (`prefix` names the field).
    pub fn validate(&self, prefix: &str) -> Result<(), PlantError> {
        check(&format!("{prefix}.v_max_rad_s"), self.v_max_rad_s, 0.0, true, 1e4)?;
        check(&format!("{prefix}.a_max_rad_s2"), self.a_max_rad_s2, 0.0, true, 1e7)?;
        check(&format!("{prefix}.j_max_rad_s3"), self.j_max_rad_s3, 0.0, true, 1e10)?;
        Ok(())
    }
}

/// Everything the plant simulator needs (SI units). `Default` is the prototype.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantParams {
    /// Geometry of HMCMs 1 and 2 (identical, joined by the y shaft; their module `x` is the crane's `y`).
    pub hmcm12: Hmcm,
    /// Geometry of HMCM 3 on the frame (its module `x` is the crane's `x`).
    pub hmcm3: Hmcm,
    /// Mass of the lower frame with HMCM 3, motor 2 and the gears (kg).
    pub frame_mass_kg: f64,
    /// Mass of the load (kg).
    pub load_mass_kg: f64,
    /// Distance of the planes of HMCMs 1 (at −x) and 2 (at +x) from the frame's centre (m).
    pub frame_half_width_m: f64,
    /// Gravitational acceleration (m/s²).
    pub gravity_m_s2: f64,
    /// Axial stiffness `EA` of every cable (N).
    pub cable_ea_n: f64,
    /// Kelvin–Voigt damping time constant of the cables: tension = EA/L0 · (stretch + τ · stretch rate) (s).
    pub cable_damping_s: f64,
    /// Damping ratio of the two swing modes (viscous, on the out-of-plane rates), in [0, 1); a
    /// mode with a measured ratio in [`Self::swing_damping_ratio_by_mode`] has that instead.
    pub swing_damping_ratio: f64,
    /// Measured damping ratios `[mode x, mode y]` (`damping_ratio` of `[swing.x]`, `[swing.y]`);
    /// `None`: [`Self::swing_damping_ratio`]. Range [0, 1).
    pub swing_damping_ratio_by_mode: [Option<f64>; 2],
    /// Measured swing frequencies `[mode x, mode y]` (Hz); `None`: the rope's pendulum. Mode x is
    /// the frame (with the load) swinging along x about HMCM 1/2's pulley line, mode y the load
    /// swinging along y about HMCM 3's (`[swing.x]`, `[swing.y]` of a calibrated configuration).
    /// A measured `f` makes the mode's out-of-plane restoring force `−m (2π f)² ρ sin θ` in place
    /// of gravity's `−m g sin θ` (`ρ` the pendulum's length, `m` the swinging mass): a crane whose
    /// hook, pulleys or ropes swing other than the rope's pendulum, with the configured
    /// kinematics. Range (0, 100] Hz.
    pub swing_frequency_hz: [Option<f64>; 2],
    /// Inertia of one module's drums (VRD + CRD + its shaft share) about the drum axis (kg·m²).
    pub drum_inertia_kg_m2: f64,
    /// Inertia of one idle pulley (kg·m²); it enters through eq. (18)'s transmission ratios.
    pub pulley_inertia_kg_m2: f64,
    /// Motor-2 angle per HMCM-3 drum angle (gear pair), > 0.
    pub gear_ratio_x: f64,
    /// Both steppers.
    pub stepper: StepperParams,
    /// Viscous friction on each drum shaft (N·m·s/rad).
    pub viscous_friction_n_m_s_per_rad: f64,
    /// Coulomb friction on each drum shaft (N·m), rising linearly to its full value at ±`coulomb_smoothing_rad_s`.
    pub coulomb_friction_n_m: f64,
    /// Speed over which the Coulomb friction rises to its full value (rad/s), > 0.
    pub coulomb_smoothing_rad_s: f64,
    /// The load cells, any number (0 to 16).
    pub load_cells: Vec<LoadCellParams>,
    /// Largest physics time step (s), default 0.2 ms: each control step is split into equal
    /// sub-steps no longer than this (see the accuracy study in the [`crate::plant`] docs).
    pub physics_dt_max_s: f64,
    /// Largest |position| of commanded targets in each module frame (m): the working span of the simulator.
    pub position_limit_m: f64,
    /// Limits of the naive move of `cbrc sim --from/--to`.
    pub naive_move_limits: NaiveMoveLimits,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            hmcm12: Hmcm::PROTOTYPE,
            hmcm3: Hmcm::PROTOTYPE,
            frame_mass_kg: 1.0,
            load_mass_kg: 0.55,
            frame_half_width_m: 0.5,
            gravity_m_s2: STANDARD_GRAVITY_M_S2,
            cable_ea_n: 13_000.0,
            cable_damping_s: 3e-4,
            swing_damping_ratio: 0.002,
            swing_damping_ratio_by_mode: [None, None],
            swing_frequency_hz: [None, None],
            drum_inertia_kg_m2: 2e-5,
            pulley_inertia_kg_m2: 1e-6,
            gear_ratio_x: 1.0,
            stepper: StepperParams::default(),
            viscous_friction_n_m_s_per_rad: 1e-5,
            coulomb_friction_n_m: 2e-3,
            coulomb_smoothing_rad_s: 0.05,
            load_cells: vec![
                LoadCellParams::on(CableId { module: 1, cable: 1 }),
                LoadCellParams::on(CableId { module: 3, cable: 1 }),
            ],
            physics_dt_max_s: DEFAULT_PHYSICS_DT_S,
            position_limit_m: 0.45,
            naive_move_limits: NaiveMoveLimits::default(),
        }
    }
}

/// Default largest physics step (s); see the module docs of [`crate::plant`] for how it was chosen.
pub const DEFAULT_PHYSICS_DT_S: f64 = 2e-4;

impl PlantParams {
    /// The damping ratio of swing mode `mode` (0: x, 1: y): its measured one, else
    /// [`Self::swing_damping_ratio`].
    pub fn mode_damping_ratio(&self, mode: usize) -> f64 {
        self.swing_damping_ratio_by_mode[mode].unwrap_or(self.swing_damping_ratio)
    }

    /// Checks every field; the first error names the field, its value and the allowed range.
    pub fn validate(&self) -> Result<(), PlantError> {
        for (name, h) in [("hmcm12", &self.hmcm12), ("hmcm3", &self.hmcm3)] {
            h.validate().map_err(|e| invalid(name, format!("{h:?}"), e.to_string()))?;
            // The table of the wound-cable law needs a margin inside the span.
            if h.c_d_m < 0.05 {
                return Err(invalid(format!("{name}.c_d_m"), h.c_d_m, ">= 0.05 m"));
            }
        }
        check("frame_mass_kg", self.frame_mass_kg, 0.0, true, 1000.0)?;
        check("load_mass_kg", self.load_mass_kg, 0.0, true, 1000.0)?;
        check("frame_half_width_m", self.frame_half_width_m, 0.0, true, 100.0)?;
        check("gravity_m_s2", self.gravity_m_s2, 0.0, true, 100.0)?;
        check("cable_ea_n", self.cable_ea_n, 0.0, true, 1e9)?;
        check("cable_damping_s", self.cable_damping_s, 0.0, false, 0.1)?;
        let ratios = [("swing_damping_ratio".to_string(), Some(self.swing_damping_ratio))].into_iter().chain(
            ["x", "y"]
                .into_iter()
                .zip(self.swing_damping_ratio_by_mode)
                .map(|(mode, z)| (format!("swing_damping_ratio_by_mode.{mode}"), z)),
        );
        for (name, z) in ratios {
            if let Some(z) = z {
                if !(z.is_finite() && (0.0..1.0).contains(&z)) {
                    return Err(invalid(name, z, "[0, 1)"));
                }
            }
        }
        for (mode, f) in ["x", "y"].into_iter().zip(self.swing_frequency_hz) {
            if let Some(f) = f {
                check(&format!("swing_frequency_hz.{mode}"), f, 0.0, true, 100.0)?;
            }
        }
        check("drum_inertia_kg_m2", self.drum_inertia_kg_m2, 0.0, false, 1.0)?;
        check("pulley_inertia_kg_m2", self.pulley_inertia_kg_m2, 0.0, false, 1.0)?;
        check("gear_ratio_x", self.gear_ratio_x, 0.0, true, 1000.0)?;
        self.stepper.validate()?;
        check("viscous_friction_n_m_s_per_rad", self.viscous_friction_n_m_s_per_rad, 0.0, false, 10.0)?;
        check("coulomb_friction_n_m", self.coulomb_friction_n_m, 0.0, false, 10.0)?;
        check("coulomb_smoothing_rad_s", self.coulomb_smoothing_rad_s, 0.0, true, 100.0)?;
        if self.load_cells.len() > 16 {
            return Err(invalid("load_cells", format!("{} cells", self.load_cells.len()), "0 to 16 cells"));
        }
        for (i, c) in self.load_cells.iter().enumerate() {
            c.validate(i)?;
        }
        check("physics_dt_max_s", self.physics_dt_max_s, 1e-6, false, 1e-3)?;
        for (name, h) in [("hmcm12", &self.hmcm12), ("hmcm3", &self.hmcm3)] {
            let max = 0.96 * h.c_d_m;
            if !(self.position_limit_m.is_finite() && self.position_limit_m > 0.0 && self.position_limit_m <= max) {
                return Err(invalid(
                    "position_limit_m",
                    self.position_limit_m,
                    format!("(0, {max}] m (96 % of {name}.c_d_m)"),
                ));
            }
        }
        self.naive_move_limits.validate("naive_move_limits")?;
        Ok(())
    }

    /// Motor steps per radian of the drum of `axis` (the x axis includes the gear ratio).
    pub fn steps_per_rad(&self, axis: Axis) -> f64 {
        let gear = match axis {
            Axis::X => self.gear_ratio_x,
            Axis::Y => 1.0,
        };
        f64::from(self.stepper.steps_per_rev()) * gear / std::f64::consts::TAU
    }

    /// The motor step nearest to the drum angle `alpha_rad` of `axis`.
    pub fn steps_from_alpha(&self, axis: Axis, alpha_rad: f64) -> i64 {
        (alpha_rad * self.steps_per_rad(axis)).round() as i64
    }

    /// The drum angle (rad) of `steps` motor steps of `axis`.
    pub fn alpha_from_steps(&self, axis: Axis, steps: i64) -> f64 {
        steps as f64 / self.steps_per_rad(axis)
    }

    /// The module geometry an axis moves (x: HMCM 3, y: HMCMs 1/2).
    pub fn hmcm(&self, axis: Axis) -> &Hmcm {
        match axis {
            Axis::X => &self.hmcm3,
            Axis::Y => &self.hmcm12,
        }
    }
}

/// The two axes: `X` (motor 2, HMCM 3's drum `α_x`, moves the load along x) and `Y`
/// (motor 1, the shaft `α_y` of HMCMs 1 and 2, moves the frame along y). As an array index: X = 0, Y = 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    /// Motor 2, HMCM 3.
    X = 0,
    /// Motor 1, HMCMs 1 and 2.
    Y = 1,
}

impl Axis {
    /// Both axes, in index order.
    pub const BOTH: [Axis; 2] = [Axis::X, Axis::Y];

    /// `"x"` or `"y"`.
    pub fn name(self) -> &'static str {
        match self {
            Axis::X => "x",
            Axis::Y => "y",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        PlantParams::default().validate().unwrap();
    }

    #[test]
    fn errors_name_field_value_and_range() {
        let p = PlantParams { load_mass_kg: -1.0, ..Default::default() };
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("load_mass_kg") && e.contains("-1") && e.contains("(0, 1000]"), "{e}");
        let mut p = PlantParams::default();
        p.stepper.full_steps_per_rev = 198;
        assert!(p.validate().unwrap_err().to_string().contains("stepper.full_steps_per_rev = 198"));
        let mut p = PlantParams::default();
        p.stepper.pull_out_curve[1].speed_full_steps_per_s = f64::NAN;
        assert!(p.validate().unwrap_err().to_string().contains("pull_out_curve[1].speed_full_steps_per_s"));
        let mut p = PlantParams::default();
        p.load_cells[1].phase_s = 0.2;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("load_cells[1].phase_s = 0.2") && e.contains("[0, 0.1)"), "{e}");
        let mut p = PlantParams::default();
        p.hmcm3.d_l_m = 0.01;
        assert!(p.validate().unwrap_err().to_string().contains("hmcm3"));
        let p = PlantParams { position_limit_m: 0.49, ..Default::default() };
        assert!(p.validate().unwrap_err().to_string().contains("position_limit_m = 0.49"));
        let p = PlantParams { swing_damping_ratio: 1.0, ..Default::default() };
        assert!(p.validate().is_err());
    }

    #[test]
    fn cable_names_round_trip_and_bad_names_are_errors() {
        for c in CableId::ALL {
            assert_eq!(c.to_string().parse::<CableId>().unwrap(), c);
            assert_eq!(CableId::ALL[c.index()], c);
        }
        for bad in ["hmcm4.cable1", "hmcm1.cable3", "hmcm0.cable1", "cable1", "hmcm1", "hmcmx.cable1", ""] {
            assert!(matches!(bad.parse::<CableId>(), Err(PlantError::BadCableName { .. })), "{bad}");
        }
    }

    #[test]
    fn pull_out_curve_interpolates() {
        let s = StepperParams::default();
        assert_eq!(s.pull_out_torque_n_m(0.0), 0.2);
        assert!((s.pull_out_torque_n_m(500.0) - 0.125).abs() < 1e-15);
        assert!((s.pull_out_torque_n_m(-500.0) - 0.125).abs() < 1e-15);
        assert!((s.pull_out_torque_n_m(1500.0) - 0.025).abs() < 1e-15);
        assert_eq!(s.pull_out_torque_n_m(5000.0), 0.0);
        assert_eq!(s.holding_torque_n_m(), 0.2);
        assert_eq!(s.rotor_teeth(), 50.0);
        assert_eq!(s.steps_per_rev(), 400);
    }

    #[test]
    fn steps_alpha_round_trip() {
        let p = PlantParams { gear_ratio_x: 3.0, ..Default::default() };
        for axis in Axis::BOTH {
            for &a in &[0.0, 1.234, 31.7, 60.0] {
                let n = p.steps_from_alpha(axis, a);
                assert!((p.alpha_from_steps(axis, n) - a).abs() <= 0.5 / p.steps_per_rad(axis) + 1e-12);
            }
        }
        assert!((p.steps_per_rad(Axis::X) / p.steps_per_rad(Axis::Y) - 3.0).abs() < 1e-12);
    }
}

/// The simulator's span for a configuration (m): 90 % of the shorter module span `c_d`, or
/// the working range's largest |position| plus 2 % of that span if that is more, and at
/// most the 96 % [`PlantParams::validate`] allows (0.45 m on the prototype).
fn position_limit_for(cfg: &CraneConfig) -> f64 {
    let (mx, my) = (&cfg.modules.x, &cfg.modules.y);
    let span = mx.c_d_m.min(my.c_d_m);
    let working = [mx.working_min_m, mx.working_max_m, my.working_min_m, my.working_max_m]
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    (0.9 * span).max(working + 0.02 * span).min(0.96 * span)
}

impl PlantParams {
    /// The simulated crane of a configuration: geometry, masses, cable stiffness, inertias,
    /// steppers, gear ratio and the naive move's limits (the axes' drum limits) from `cfg`, the
    /// frame's half width HMCM 3's `c_d`, the span [`position_limit_for`]; the rest (damping, friction,
    /// the pull-out curve, load cells, physics step) are the documented defaults.
    ///
    /// A calibrated crane is simulated as measured: the measured swing frequencies of
    /// `[swing.x]`, `[swing.y]` (`cbrc calibrate swing`) become `swing_frequency_hz`, the measured
    /// damping ratios each mode's damping (`swing_damping_ratio_by_mode`; `swing_damping_ratio`,
    /// the one ratio of the estimator's model, becomes their mean). So the planner's swing model, the plant a plan is checked on, the HAL's
    /// simulated crane and the estimator agree on the swing.
    ///
    /// The simulator models one value of some quantities for both modules or both motors;
    /// a configuration that gives them different values is refused, naming both keys,
    /// rather than silently simulating something else.
    pub fn from_config(cfg: &CraneConfig) -> Result<Self, PlantError> {
        let (mx, my) = (&cfg.modules.x, &cfg.modules.y);
        let (ax, ay) = (&cfg.axes.x, &cfg.axes.y);
        let same = |what: &str, x: f64, y: f64| -> Result<(), PlantError> {
            if x == y {
                Ok(())
            } else {
                Err(invalid(
                    format!("modules.x.{what} / modules.y.{what}"),
                    format!("{} / {}", Num(x), Num(y)),
                    "equal values: the simulator models one value for all modules",
                ))
            }
        };
        same("cable_ea_n", mx.cable_ea_n, my.cable_ea_n)?;
        same("drum_inertia_kg_m2", mx.drum_inertia_kg_m2, my.drum_inertia_kg_m2)?;
        same("pulley_inertia_kg_m2", mx.pulley_inertia_kg_m2, my.pulley_inertia_kg_m2)?;
        if ax.steps_per_rev != ay.steps_per_rev || ax.step_mode != ay.step_mode {
            return Err(invalid(
                "axes.x / axes.y steps_per_rev and step_mode",
                format!("{} {:?} / {} {:?}", ax.steps_per_rev, ax.step_mode, ay.steps_per_rev, ay.step_mode),
                "equal values: the simulator models one stepper type",
            ));
        }
        if ay.gear_ratio != 1.0 {
            return Err(invalid(
                "axes.y.gear_ratio",
                Num(ay.gear_ratio),
                "1.0: motor 1 drives the shaft of HMCMs 1 and 2 directly",
            ));
        }
        let d = PlantParams::default();
        let lim = |a: CfgAxis| cfg.axes.get(a);
        let mut p = PlantParams {
            hmcm12: my.hmcm(),
            hmcm3: mx.hmcm(),
            frame_mass_kg: cfg.frame.mass_kg,
            load_mass_kg: cfg.load.mass_kg,
            // HMCMs 1/2's planes at the ends of HMCM 3's span (its pulleys at the attachment points).
            frame_half_width_m: mx.c_d_m,
            position_limit_m: position_limit_for(cfg),
            cable_ea_n: mx.cable_ea_n,
            drum_inertia_kg_m2: mx.drum_inertia_kg_m2,
            pulley_inertia_kg_m2: mx.pulley_inertia_kg_m2,
            gear_ratio_x: ax.gear_ratio,
            stepper: StepperParams {
                full_steps_per_rev: ax.steps_per_rev,
                step_mode: ax.step_mode,
                ..d.stepper.clone()
            },
            // The naive move uses the crane's drum limits (the tighter of the two axes).
            naive_move_limits: NaiveMoveLimits {
                v_max_rad_s: lim(CfgAxis::X).dalpha_max_rad_s.min(lim(CfgAxis::Y).dalpha_max_rad_s),
                a_max_rad_s2: lim(CfgAxis::X).ddalpha_max_rad_s2.min(lim(CfgAxis::Y).ddalpha_max_rad_s2),
                j_max_rad_s3: lim(CfgAxis::X).jerk_max_rad_s3.min(lim(CfgAxis::Y).jerk_max_rad_s3),
            },
            load_cells: cfg
                .load_cells
                .iter()
                .map(|c| {
                    let (module, cable) = c.cable_id().unwrap_or((1, 1));
                    LoadCellParams {
                        rate: if c.rate_sps == 80 { Hx711Rate::Sps80 } else { Hx711Rate::Sps10 },
                        averaging_n: c.averaging,
                        ..LoadCellParams::on(CableId { module, cable })
                    }
                })
                .collect(),
            ..d
        };
        p.swing_frequency_hz = [cfg.swing.x.frequency_hz, cfg.swing.y.frequency_hz];
        let zetas = [cfg.swing.x.damping_ratio, cfg.swing.y.damping_ratio];
        p.swing_damping_ratio_by_mode = zetas;
        let measured = zetas.iter().flatten().count();
        if measured > 0 {
            p.swing_damping_ratio = zetas.iter().flatten().sum::<f64>() / measured as f64;
        }
        p.validate()?;
        Ok(p)
    }
}

#[cfg(test)]
mod from_config_tests {
    use super::*;

    #[test]
    fn the_prototype_configuration_is_the_default_plant() {
        let p = PlantParams::from_config(&CraneConfig::prototype()).unwrap();
        let d = PlantParams::default();
        assert_eq!(p.hmcm12, d.hmcm12);
        assert_eq!(p.hmcm3, d.hmcm3);
        assert_eq!(p.load_mass_kg, d.load_mass_kg);
        assert_eq!(p.cable_ea_n, d.cable_ea_n);
        assert_eq!(p.stepper.step_mode, StepMode::Half);
        // The configuration's load cells: DESIGN §3.8's placement at 80 samples/s.
        assert_eq!(p.load_cells.len(), 2);
        assert_eq!(
            (p.load_cells[0].cable, p.load_cells[1].cable),
            (CableId { module: 1, cable: 1 }, CableId { module: 3, cable: 1 })
        );
        assert!(p.load_cells.iter().all(|c| c.rate == Hx711Rate::Sps80 && c.averaging_n == 1));
        assert_eq!(p.naive_move_limits.a_max_rad_s2, 50.0);
    }

    /// The span and the frame's width follow the configured crane (they were the prototype's
    /// 0.45 m and 0.5 m for any crane: a small one could not be simulated, a big one's moves
    /// past 0.45 m were clamped).
    #[test]
    fn the_span_and_the_frame_follow_the_configuration() {
        let p = PlantParams::from_config(&CraneConfig::prototype()).unwrap();
        assert_eq!((p.position_limit_m, p.frame_half_width_m), (0.45, 0.5));
        let big = crate::config::PROTOTYPE_TOML
            .replace("c_d_m = 0.5", "c_d_m = 1.25")
            .replace("working_min_m = -0.35", "working_min_m = -1.2")
            .replace("working_max_m = 0.35", "working_max_m = 1.2");
        let cfg = CraneConfig::from_toml(&big, "big").unwrap();
        assert_eq!(cfg.modules.x.c_d_m, 1.25, "the test's edit took");
        let p = PlantParams::from_config(&cfg).unwrap();
        assert!((p.position_limit_m - 1.2).abs() < 1e-12 && p.frame_half_width_m == 1.25, "{p:?}");
        for axis in crate::plant::Axis::BOTH {
            let r = crate::plant::command_range(&p, axis).unwrap();
            let a = p.hmcm(axis).inverse_kinematics(1.19, crate::hmcm::ArcModel::Exact).unwrap().v;
            assert!(r.alpha_rad.0 < a && a < r.alpha_rad.1, "the working range is commandable on {axis:?}");
        }
        let small = crate::config::PROTOTYPE_TOML
            .replace("c_d_m = 0.5", "c_d_m = 0.12")
            .replace("d_l_m = 0.5", "d_l_m = 0.1")
            .replace("working_min_m = -0.35", "working_min_m = -0.08")
            .replace("working_max_m = 0.35", "working_max_m = 0.08");
        let cfg = CraneConfig::from_toml(&small, "small").unwrap();
        let p = PlantParams::from_config(&cfg).unwrap();
        assert!((p.position_limit_m - 0.108).abs() < 1e-12, "{}", p.position_limit_m);
    }

    #[test]
    fn unrepresentable_configurations_are_refused_by_name() {
        let mut c = CraneConfig::prototype();
        c.modules.y.cable_ea_n = 12_000.0;
        let e = PlantParams::from_config(&c).unwrap_err().to_string();
        assert!(e.contains("cable_ea_n") && e.contains("12000"), "{e}");
        let mut c = CraneConfig::prototype();
        c.axes.y.gear_ratio = 2.0;
        assert!(PlantParams::from_config(&c).unwrap_err().to_string().contains("axes.y.gear_ratio"));
        let mut c = CraneConfig::prototype();
        c.load.mass_kg = 2.0;
        c.modules.x.d_l_m = 0.4;
        let p = PlantParams::from_config(&c).unwrap();
        assert_eq!((p.load_mass_kg, p.hmcm3.d_l_m), (2.0, 0.4));
    }
}
