//! The filter's model of the crane: its parameters, its state vector, the process model (drum
//! tracking, the two pendulum modes) and the measurement models (step counts; the tension of any
//! of the six cables, with its Jacobian).
//!
//! # State (SI units, index constants in [`idx`])
//! | index | state | unit |
//! |---|---|---|
//! | 0, 1 | `α_x`, `α̇_x`: HMCM 3's drum angle and rate | rad, rad/s |
//! | 2 | `off_x`: step-loss offset of axis x, `counts·rad_per_step − α_x` | rad |
//! | 3, 4 | `ψ`, `ψ̇`: the frame's (with the load) out-of-plane swing about HMCM 1/2's pulley line, + towards +x | rad, rad/s |
//! | 5, 6 | `α_y`, `α̇_y`: the drum angle and rate of HMCMs 1/2's shaft | rad, rad/s |
//! | 7 | `off_y` | rad |
//! | 8, 9 | `φ`, `φ̇`: the load's swing about HMCM 3's pulley line, + towards +y | rad, rad/s |
//! | 10 | `m`: load mass | kg |
//! | 11, 12 | integral of the modelled tension of load cell 0, 1 over its running conversion window | N·s |
//!
//! # Process model
//! The rotor follows the commanded trajectory `(α_c, α̇_c, α̈_c)`, delayed by the lag `τ` of the
//! phase currents and the load angle ([`Tuning::tracking_lag_s`]), less the offset, through a
//! second-order tracking loop, `α̈ = α̈_c + k_p (α_c − τ α̇_c − off − α) + k_d (α̇_c − τ α̈_c − α̇)`
//! (the stepper's field pulls the rotor towards the commanded detent; `off` shifts the detent by
//! whole electrical cycles when steps are lost). The pendulums are linear, driven by their pivots'
//! accelerations `a = x''(α) α̇² + x'(α) α̈_c` (DESIGN.md §3.8, and the plant's equations):
//! `ℓ_l φ̈ = −g sin φ − 2ζ ω_l ℓ_l φ̇ − a_Fy cos φ` (the frame's y acceleration drives the load)
//! and `ℓ_f ψ̈ = −g sin ψ − 2ζ ω_f ℓ_f ψ̇ − (m/(m_f + m)) a_Rx cos ψ` (the reaction of the load's
//! x acceleration relative to the frame drives the frame and load together). The commanded drum
//! acceleration drives the pendulums: the rotor's following error rings far above the swing.
//!
//! # Tension model
//! In-plane the cables are taken as rigid (the in-plane elastic modes, about 22 Hz, are left to
//! the measurement noise), so each module's cables supply exactly the force its body needs:
//! HMCM 3 the load's `m (a_Lx, g cos φ + ℓ_l φ̇² + ℓ_f ψ̇²)` with `a_Lx = a_Rx + a_Fx`,
//! `a_Fx = ℓ_f ψ̈` (this is how an HMCM-3 cell sees the frame swing to first order), HMCMs 1/2
//! together the total force on frame and load, `(m_f a_Fy + m (a_Fy + ℓ_l φ̈), (m_f + m)(g cos ψ
//! + ℓ_f ψ̇²) + m ℓ_l φ̇²)` (the load's y swing to first order), split between modules 1 and 2 by
//! the frame's roll and yaw balance of HMCM 3's cable forces at their tangent points, as in the
//! plant. `T1 u1 + T2 u2 = f` with the exact tangent directions at the stretched position.

use crate::dual::{Dual, NG, NGRAD};
use crate::kin::{GeoTable, KinError, KinJet, KinTable};
use cbrc_model::config::{CraneConfig, StepMode};
use cbrc_model::hmcm::{ArcModel, Hmcm};
use cbrc_model::plant::{AveragingMode, CableId, PlantParams};
use thiserror::Error;

/// Largest number of load cells the filter fuses (each has one accumulator state).
pub const MAX_CELLS: usize = 2;
/// Dimension of the state vector.
pub const N: usize = 11 + MAX_CELLS;

/// Indices into the state vector.
pub mod idx {
    /// HMCM 3's drum angle `α_x` (rad).
    pub const ALPHA_X: usize = 0;
    /// `α̇_x` (rad/s).
    pub const RATE_X: usize = 1;
    /// Step-loss offset of axis x (rad).
    pub const OFF_X: usize = 2;
    /// Frame swing `ψ` (rad).
    pub const PSI: usize = 3;
    /// `ψ̇` (rad/s).
    pub const PSI_RATE: usize = 4;
    /// Drum angle of HMCMs 1/2 `α_y` (rad).
    pub const ALPHA_Y: usize = 5;
    /// `α̇_y` (rad/s).
    pub const RATE_Y: usize = 6;
    /// Step-loss offset of axis y (rad).
    pub const OFF_Y: usize = 7;
    /// Load swing `φ` (rad).
    pub const PHI: usize = 8;
    /// `φ̇` (rad/s).
    pub const PHI_RATE: usize = 9;
    /// Load mass (kg).
    pub const MASS: usize = 10;
    /// First accumulator (N·s); cell `c` uses `ACC0 + c`.
    pub const ACC0: usize = 11;
    /// Per-axis `[α, α̇, off, swing, swing rate]` indices, axis x then y.
    pub const AXIS: [[usize; 5]; 2] =
        [[ALPHA_X, RATE_X, OFF_X, PSI, PSI_RATE], [ALPHA_Y, RATE_Y, OFF_Y, PHI, PHI_RATE]];
}

/// The state names, in index order (for reports).
pub const STATE_NAMES: [&str; N] = [
    "alpha_x",
    "alpha_rate_x",
    "step_offset_x",
    "frame_swing_psi",
    "frame_swing_rate",
    "alpha_y",
    "alpha_rate_y",
    "step_offset_y",
    "load_swing_phi",
    "load_swing_rate",
    "load_mass",
    "cell0_window_integral",
    "cell1_window_integral",
];

/// Errors of the parameters.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ParamError {
    /// A value out of range.
    #[error("invalid estimator parameter {field} = {value} (allowed: {allowed})")]
    Invalid {
        /// The field.
        field: String,
        /// Its value.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// A module geometry that the kinematics rejects.
    #[error(transparent)]
    Kin(#[from] KinError),
}

fn bad(field: impl Into<String>, value: impl std::fmt::Display, allowed: impl Into<String>) -> ParamError {
    ParamError::Invalid { field: field.into(), value: value.to_string(), allowed: allowed.into() }
}

fn check(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), ParamError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(bad(field, v, format!("finite, [{lo}, {hi}]")))
    }
}

/// One load cell as the filter sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadCellSpec {
    /// The cable it measures.
    pub cable: CableId,
    /// Length of the window each sample averages over (s): block averaging of
    /// `averaging_n` conversions of the HX711's period. Consecutive windows are contiguous.
    pub window_s: f64,
    /// Standard deviation of one sample's noise (N).
    pub noise_sigma_n: f64,
}

/// Noise and robustness tuning: each field documents its unit, default and range, all checked by
/// [`EstimatorParams::validate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tuning {
    /// Standard deviation of a step count as a measure of `α + off` (motor steps): rotor lag and
    /// ringing about the detent. Default 0.3.
    /// Range [1e-3, 100.0].
    pub count_sigma_steps: f64,
    /// Bandwidth of the drum tracking loop (Hz). Default 25.
    /// Range [0.1, 100.0].
    pub tracking_hz: f64,
    /// Damping ratio of the tracking loop. Default 1.0.
    /// Range [0.05, 10.0].
    pub tracking_zeta: f64,
    /// Lag of the rotor behind the commanded trajectory at constant speed (s): the phase currents
    /// follow the step pattern through `L/R` (1 ms on the prototype's drivers) and the rotor trails
    /// the field by its load angle. The tracking law follows `α_c(t − τ)`, and the step counts
    /// (which are the commanded steps) lead the rotor by `τ α̇_c`. Default 1.7 ms (calibrated on the
    /// plant: without it the drum angles carried a bias of about one step at cruise).
    /// Range [0.0, 0.1].
    pub tracking_lag_s: f64,
    /// White drum-acceleration noise density ((rad/s²)²/Hz). Default 10.
    /// Range [0.0, 1e8].
    pub q_drum_accel: f64,
    /// White swing angular-acceleration noise density ((rad/s²)²/Hz): unmodelled forces. Default 4e-6
    /// (calibrated on the plant for a consistent NEES once the tracking lag is modelled).
    /// Range [0.0, 1e3].
    pub q_swing_accel: f64,
    /// Random walk of the step-loss offsets (rad²/s). Default 1e-9.
    /// Range [0.0, 1.0].
    pub q_offset: f64,
    /// Random walk of the load mass (kg²/s). Default 1e-8.
    /// Range [0.0, 1.0].
    pub q_mass: f64,
    /// Tension model error at rest added to each cell's noise (N, standard deviation). Default 0.03.
    /// Range [0.0, 1e3].
    pub model_sigma_n: f64,
    /// Tension model error per drum rate (N per rad/s, standard deviation): the ringing of fast
    /// stepping, beyond the step model. Default 0 (listening to the cells during moves, whose
    /// error is strongly colored, did worse than the open-loop swing prediction).
    /// Range [0.0, 1e3].
    pub model_sigma_per_rate_n: f64,
    /// Tension model error per drum acceleration (N per rad/s², standard deviation). Default 0.002.
    /// Range [0.0, 1e3].
    pub model_sigma_per_accel_n: f64,
    /// In-plane ringing of a cable per metre of the load's step-wise displacement (N/m): each motor
    /// step jerks the load by `x'(α)·rad_per_step` and rings the cables' in-plane mode (about 22 Hz),
    /// which the rigid-cable model does not have; its variance is added to the cells' noise.
    /// Default 20000 (calibrated on the plant: the ringing is colored, so this is about three times
    /// the single-step amplitude of about 1 N a half step on the prototype). A half-step
    /// calibration: each axis scales it by its step mode's [`RingScale::amplitude`].
    /// Range [0.0, 1e9].
    pub ring_n_per_m: f64,
    /// Decay time of the ringing's amplitude (s). Default 0.25 (calibrated; 2 % damping at 22 Hz would be 0.36).
    /// A half-step calibration: each axis scales it by its step mode's [`RingScale::time`].
    /// Range [1e-3, 100.0].
    pub ring_time_s: f64,
    /// Step rate above which successive steps' ringing cancels, as `1/(1 + (f/f_c)²)` (Hz). Default 40.
    /// Range [1e-3, 1e6].
    pub ring_corner_hz: f64,
    /// Fraction of the other axis's ringing variance a cell sees. Default 0.3.
    /// Range [0.0, 1.0].
    pub ring_cross_coupling: f64,
    /// Step-loss detector: a tension innovation this large (N), [`Self::slip_run_samples`] in a row while the cell's
    /// axis moves, is a slip's ringing (newtons; the step ringing at speed stays below). Default 2.5.
    /// Range [1e-3, 1e6].
    pub slip_innovation_n: f64,
    /// Consecutive slip-sized innovations (of one cell) that raise the step-loss flag. Default 1.
    /// Range 1 to 100.
    pub slip_run_samples: u32,
    /// The highest rate the step-loss detector waits for (rad/s, drum): it watches an axis only
    /// while its commanded rate exceeds [`EstimatorParams::slip_watch_rate_rad_s`], which is
    /// [`Self::slip_min_rate_fraction`] of the axis' configured drum speed limit, at least
    /// [`Self::slip_min_step_rate_hz`], and at most this. Slips happen under load at speed, and
    /// near standstill the step ringing is as large as a slip's. Default 5 (the rate the detector
    /// watched from on every crane until it followed the crane's limit: the prototype's
    /// calibration, a quarter of its 20 rad/s; a crane with faster drums watches from here too).
    /// Range [0.0, 1e4].
    pub slip_min_rate_rad_s: f64,
    /// Fraction of the axis' configured drum speed limit (`dalpha_max_rad_s`,
    /// [`EstimatorParams::drum_rate_max_rad_s`]) above which the step-loss detector watches
    /// (dimensionless): a motor slips where its torque margin is smallest, in the upper part of the
    /// speed range its crane is configured for, whatever that range is. Default 0.25 (5 of the
    /// prototype's 20 rad/s, which the detector was calibrated at). The cap
    /// [`Self::slip_min_rate_rad_s`] keeps the prototype's 5 rad/s; the floor
    /// [`Self::slip_min_step_rate_hz`] keeps a slow crane from watching where a slip cannot be told
    /// from the steps. Measured on the step-loss scenario (slips at half the drum limit): a crane
    /// limited to 5 rad/s found no slip at a fixed 5 rad/s (7.39 mm RMSE) and finds its y slip
    /// after 75 ms now (1.39 mm; its x slip, at 2.5–3 rad/s, rings the cells by 2.2 N, below
    /// [`Self::slip_innovation_n`]); one limited to 4 rad/s 8.57 → 1.68 mm, but at its 4 rad/s
    /// cruise the outliers scenario's 3 N spikes are confirmed by the step ringing: 4 false alarms.
    /// Range [0.0, 1.0].
    pub slip_min_rate_fraction: f64,
    /// Step rate (motor steps per second, the axis' own step mode) below which the step-loss
    /// detector never watches, whatever [`Self::slip_min_rate_fraction`] gives (steps/s, converted
    /// per axis with its drum angle per step). A slip rings the cables in proportion to the cable
    /// speed it interrupts (`x'(α) α̇`), the steps in proportion to their size (`x'(α) · rad per
    /// step`) and as a function of the step rate ([`Self::ring_corner_hz`]): both scale with the
    /// load's travel per step, so which one is larger depends on the step rate alone (and the
    /// step mode's [`RingScale`]), not on the gear or the configured limit. On the
    /// plant (1:1 drive, 400 half steps per turn) a slip at 1.6 rad/s (100 steps/s) rang the
    /// cells by 0.8–2.2 N and one at 0.8 rad/s by 0.4–0.75 N, against 1.7–1.9 N of step ringing
    /// while moving at those speeds; at 3.9 rad/s and above 2.9–5.4 N. A crane limited to 2 rad/s
    /// watched from 0.5 or 1.5 rad/s detected no slip and raised false alarms on the outliers
    /// scenario (3 and 1). Default 130 (2.04 rad/s on the prototype's drive).
    /// Range [0.0, 1e6].
    pub slip_min_step_rate_hz: f64,
    /// A slip-sized innovation is a slip only if a later sample of the same cell within this time
    /// (s) has an innovation of at least [`Self::slip_confirm_n`]: a slip rings the cables for a
    /// few tenths of a second, an outlier is one sample. Default 0.05 (four samples at 80 SPS).
    /// Range [0.0, 10.0].
    pub slip_confirm_s: f64,
    /// The innovation (N) that confirms a slip candidate (the ringing after a slip; during a move
    /// the innovations are otherwise about 0.1-0.3 N). Default 1.
    /// Range [0.0, 1e6].
    pub slip_confirm_n: f64,
    /// Cross-axis attribution of a slip (s): a slip on either axis rings the cables of every
    /// module, so a slip-sized innovation is attributed to the axis whose cell shows the larger
    /// normalized innovation (of those moving), and one within this time of a suspicion raised on
    /// the other axis is taken as that slip's ringing, not a second slip. Default 0.25 (the
    /// ringing's decay time).
    /// Range [0.0, 10.0].
    pub slip_attribution_s: f64,
    /// Number of electrical cycles a detected slip is taken to have lost (the mean of the offset's
    /// prior at a detection, in the direction of motion): the tensions resolve the offset only at
    /// rest (during a move the step ringing is about 1 N), so until then this is the estimate.
    /// Default 1.5, calibrated on the plant: a slip at speed cascades (the field resumes at speed
    /// with the rotor behind, and it slips again some 30 ms later), so the plant's slips lose one
    /// or two cycles; 1.5 is half a cycle from either (1 left a whole cycle, about 2 mm, on the
    /// step-loss scenario's position until each move ended: 1.38 mm RMSE against 0.81 mm; 2, what
    /// the scenario's slips lose, gives 0.52 mm there but would be a cycle off for a one-cycle
    /// loss).
    /// Range [0.0, 100.0].
    pub slip_mean_cycles: f64,
    /// Uncertainty of the number of cycles lost at a detection (cycles, standard deviation), about
    /// [`Self::slip_mean_cycles`]. Default 1.
    /// Range [0.01, 100.0].
    pub slip_sigma_cycles: f64,
    /// Step-loss detector threshold on a cell's decaying sum of normalized innovations squared
    /// (`nis_k + 0.6 nis_{k−1} + …`) while its axis moves. Default 400.
    /// Range [1.0, 1e12].
    pub slip_nis_threshold: f64,
    /// Disturbance detector threshold on a cell's longer decaying NIS sum (factor 0.9, each term
    /// capped at [`Self::disturbance_nis_cap`]; its mean is about 10 without a disturbance).
    /// Default 50: the swing-jump test finds the pushes whose swing the cells see weakly, this
    /// detector is left the large ones (a frame push's swing, 5 N/rad on HMCM 3's cell). At 25 it
    /// also fired on the step ringing after moves (mass 30 % off, step loss, and noise ×3 with
    /// seed 8, whose load swing then took 8 s to re-acquire: 3.44 mm RMSE, 0.85 mm at 50).
    /// Range [1.0, 1e12].
    pub disturbance_nis_threshold: f64,
    /// Cap of each sample's NIS in the disturbance detector's sum: a single outlier adds at most
    /// this, a push's run of large innovations passes the threshold in a few samples. Default 12.
    /// Range [1.0, 1e12].
    pub disturbance_nis_cap: f64,
    /// Factor on the disturbance threshold while the modelled step ringing exceeds twice
    /// [`Self::model_sigma_n`] (its NIS is unreliable: the ringing is colored). Default 10.
    /// Range [1.0, 1e6].
    pub disturbance_ringing_factor: f64,
    /// Shortest time between two disturbance re-openings (s). Default 0.3.
    /// Range [0.0, 100.0].
    pub disturbance_holdoff_s: f64,
    /// Swing uncertainty added at a disturbance, relative to [`Self::jump_swing_sigma_rad`] and
    /// [`Self::jump_swing_rate_sigma_rad_s`] (standard deviations).
    /// Default 0.5.
    /// Range [0.0, 100.0].
    pub disturbance_reopen_rel: f64,
    /// Swing-jump detector: time constant of its exponential window (s). The detector is a
    /// generalized likelihood ratio test for a jump of the swing states `[ψ, ψ̇, φ, φ̇]` (a push):
    /// the tension innovations, projected on what a swing error at the present time would have
    /// made them (the free pendulums' transition back to each sample), accumulate coherently over
    /// the window while noise does not. Default 0.7 (half a swing period; 0.5 to 1 s did about
    /// as well on the push scenarios).
    /// Range [0.01, 100.0].
    pub jump_window_s: f64,
    /// Threshold of the swing-jump statistic `bᵀ (M + Λ₀)⁻¹ b` (about χ² with 4 degrees of
    /// freedom, or fewer, without a jump: at most 4 on average); above it the estimated jump is
    /// added to the swing states and its uncertainty `(M + Λ₀)⁻¹` to their covariance. Default 10
    /// (no detection without a push even at 8: the 13 scenarios without one, and five of them with
    /// seeds 2 to 7; 12, 15 and 20 detected the same pushes later).
    /// Range [1.0, 1e12].
    pub jump_threshold: f64,
    /// The swing-jump test takes only samples whose innovation is within this many standard
    /// deviations, and starts afresh after one beyond: a swing error's signature is small per
    /// sample and coherent over the window; a large innovation is something else (a push's force,
    /// the first steps of a move, an outlier), left to the gate and the disturbance detector.
    /// Default 4 (at 3 the frame push's swing, 2 to 3.5 σ per sample on HMCM 3's cell, kept
    /// restarting the test; at 5 it took a push's own ringing for a swing error).
    /// Range [0.5, 1e3].
    pub jump_sample_sigma: f64,
    /// The swing-jump test decides only once its window has collected this long since it started
    /// afresh (s): a few samples fit any four swing states. Default 0.2.
    /// Range [0.0, 100.0].
    pub jump_min_age_s: f64,
    /// Prior standard deviation of a swing jump's angles (rad): the regularization of the
    /// swing-jump test's estimate, and (times [`Self::disturbance_reopen_rel`]) the swing
    /// uncertainty the disturbance detector re-opens. Default 0.05 (a push of about 3°).
    /// Range [1e-6, 1.0].
    pub jump_swing_sigma_rad: f64,
    /// Prior standard deviation of a swing jump's rates (rad/s), as [`Self::jump_swing_sigma_rad`].
    /// Default 0.2.
    /// Range [1e-6, 10.0].
    pub jump_swing_rate_sigma_rad_s: f64,
    /// Innovation gate (standard deviations): samples beyond it are rejected and counted (up to
    /// five in a row; then the sample is used, the disturbance detector having re-opened the
    /// swing). Default 6.
    /// Range [1.0, 1e3].
    pub gate_sigma: f64,
    /// Initial standard deviation of the swing angles (rad). Default 0.005 (0.3°, 2.5 mm at the
    /// load): the stack starts with the load hanging still, and a swing at start-up (a restart
    /// while it still swings, a bump) is found by the swing-jump test as a push is. The cells
    /// see the swing weakly (1 to 2.5 N/rad), so a wide prior is learnt slowly; the README's
    /// Estimation section has the figures of 0.05 against 0.005.
    /// Range [1e-6, 1.0].
    pub initial_swing_sigma_rad: f64,
    /// Initial standard deviation of the swing rates (rad/s). Default 0.02 (the rate amplitude
    /// of a free swing of [`Self::initial_swing_sigma_rad`], `ω σ`).
    /// Range [1e-6, 10.0].
    pub initial_swing_rate_sigma_rad_s: f64,
    /// Initial σ of the swing angles of a filter started in motion (a restarted estimator,
    /// [`crate::filter::Estimator::new_in_motion`]) (rad); the rates' σ is this times each
    /// mode's ω. Default 0.06 (a move's swing; above `swing_unresolved_sigma_rad`, so the start is
    /// flagged; 0.1 let the first innovations swing the estimate further: 16.7 against 13.2 mm at 0.05).
    /// Range [1e-4, 1.0].
    pub restart_swing_sigma_rad: f64,
    /// σ of a swing angle above which the estimate flags the swing unresolved (rad). Default
    /// 0.04 (2.3°: every evaluation scenario stays below 0.026, the e-stop at speed's and the
    /// push detector's reopened swing). Range [1e-4, 10.0].
    pub swing_unresolved_sigma_rad: f64,
    /// A commanded drum rate that changes within one period by more than its commanded
    /// acceleration explains, by more than this (rad/s), is an impulse of the pivot's
    /// acceleration: the HAL's e-stop halts the command at once (its message then says rate 0,
    /// acceleration 0), and the swing the halt starts is applied to the swing rates
    /// ([`Physics::swing_rate_jump`]); smooth commands stay far below it (a 1 kHz command of
    /// 1000 rad/s³ jerk leaves about 1e-4 rad/s). Default 0.05 (a swing of about 0.2 mm).
    /// Range [1e-4, 1e3].
    pub command_jump_min_rad_s: f64,
    /// Uncertainty of such an impulse's effect, relative (standard deviation of the swing-rate
    /// change over its value): the rotors do not halt exactly with the command. Default 0.2.
    /// Range [0.0, 10.0].
    pub command_jump_rel_sigma: f64,
    /// The cables' ringing after such an impulse, per m/s of the pivot's velocity change (N RMS
    /// per m/s, decaying as the step ringing, [`Self::ring_time_s`]): the rotors snap to the
    /// held field and ring the cables' axial modes, which the tension model does not predict.
    /// Default 30 (the plant's halt at 0.13 m/s rings HMCM 1's cell by 3 to 5 N).
    /// Range [0.0, 1e6].
    pub command_jump_ring_n_per_m_s: f64,
    /// A halt (such a command jump) of an axis turning faster than this (rad/s, drum) raises a
    /// step-loss suspicion ([`Self::halt_sigma_cycles_per_rad_s`]). Whether the rotor overshoots
    /// the held field by whole cycles depends on its own speed, not on the crane's configured
    /// limit, so this does not follow the crane as the slip detector's watch rate does: on the
    /// plant the e-stop scenarios' halts at 2, 5, 8 and 10 rad/s lose nothing, the one at 20 rad/s
    /// three cycles. Default 5 (the step-loss detector's fixed rate, which this check shared until
    /// the detector's followed the crane).
    /// Range [0.0, 1e4].
    pub halt_min_rate_rad_s: f64,
    /// A halt of an axis turning faster than [`Self::halt_min_rate_rad_s`] (such a command jump)
    /// raises a step-loss suspicion with an offset prior of zero mean and this many electrical
    /// cycles of standard deviation per rad/s of the halted rate: the rotor overshoots the held
    /// field and may land whole cycles ahead. Default 0.15 (3 cycles at 20 rad/s). 0 turns it
    /// off. Range [0.0, 10.0].
    pub halt_sigma_cycles_per_rad_s: f64,
    /// Longest a step-loss suspicion lasts (s). Only the tensions resolve one, and where a cell
    /// barely sees an axis's position (at rest, its tension changes by a few mN per motor step
    /// there) or no cell delivers, its offset's σ stops above the quarter cycle that confirms a
    /// whole number of cycles: after an e-stop at 20 rad/s at x = 0.2 m on the live stack, 5.4
    /// and 3.0 half steps (0.67 and 0.38 of a cycle) after a minute, against 8 for the eval's
    /// slips resolved within 4.5 s. After this long the suspicion ends unresolved
    /// ([`crate::filter::Flags::step_loss_unresolved`]): the estimate keeps the offset the
    /// tensions gave, with its σ, and is no longer held back from planning. Default 10.
    /// Range [0.1, 1e6].
    pub suspicion_max_s: f64,
    /// Initial standard deviation of the load mass, relative to the configured mass. Default 0.5.
    /// Range [1e-4, 10.0].
    pub initial_mass_sigma_rel: f64,
    /// Initial standard deviation of the step-loss offsets (motor steps). Default 0.5 (homed).
    /// Range [1e-3, 1e4].
    pub initial_offset_sigma_steps: f64,
}

impl Tuning {
    /// The swing-jump test's prior standard deviations of `[ψ, ψ̇, φ, φ̇]`.
    pub fn jump_prior(&self) -> [f64; 4] {
        let (angle, rate) = (self.jump_swing_sigma_rad, self.jump_swing_rate_sigma_rad_s);
        [angle, rate, angle, rate]
    }
}

impl Default for Tuning {
    fn default() -> Self {
        Self {
            count_sigma_steps: 0.3,
            tracking_hz: 25.0,
            tracking_zeta: 1.0,
            tracking_lag_s: 1.7e-3,
            q_drum_accel: 10.0,
            q_swing_accel: 4e-6,
            q_offset: 1e-9,
            q_mass: 1e-8,
            model_sigma_n: 0.03,
            model_sigma_per_rate_n: 0.0,
            model_sigma_per_accel_n: 0.002,
            ring_n_per_m: 20000.0,
            ring_time_s: 0.25,
            ring_corner_hz: 40.0,
            ring_cross_coupling: 0.3,
            slip_innovation_n: 2.5,
            slip_run_samples: 1,
            slip_min_rate_rad_s: 5.0,
            slip_min_rate_fraction: 0.25,
            slip_min_step_rate_hz: 130.0,
            slip_confirm_s: 0.05,
            slip_confirm_n: 1.0,
            slip_attribution_s: 0.25,
            slip_mean_cycles: 1.5,
            slip_sigma_cycles: 1.0,
            slip_nis_threshold: 400.0,
            disturbance_nis_threshold: 50.0,
            disturbance_nis_cap: 12.0,
            disturbance_holdoff_s: 0.3,
            disturbance_ringing_factor: 10.0,
            disturbance_reopen_rel: 0.5,
            jump_window_s: 0.7,
            jump_threshold: 10.0,
            jump_sample_sigma: 4.0,
            jump_min_age_s: 0.2,
            jump_swing_sigma_rad: 0.05,
            jump_swing_rate_sigma_rad_s: 0.2,
            gate_sigma: 6.0,
            initial_swing_sigma_rad: 0.005,
            initial_swing_rate_sigma_rad_s: 0.02,
            restart_swing_sigma_rad: 0.06,
            swing_unresolved_sigma_rad: 0.04,
            initial_mass_sigma_rel: 0.5,
            initial_offset_sigma_steps: 0.5,
            command_jump_min_rad_s: 0.05,
            command_jump_rel_sigma: 0.2,
            command_jump_ring_n_per_m_s: 30.0,
            halt_min_rate_rad_s: 5.0,
            halt_sigma_cycles_per_rad_s: 0.15,
            suspicion_max_s: 10.0,
        }
    }
}

/// How the step ringing of an axis differs from the half-step calibration of [`Tuning`]'s
/// ringing fields ([`Tuning::ring_n_per_m`], [`Tuning::ring_time_s`]), which were calibrated on the
/// half-stepped prototype: dimensionless factors on the ringing amplitude per step and on its
/// decay time, per step mode ([`Self::of`]).
///
/// A full step rings the cables harder and longer than a half step of the same drum angle. The
/// step excites the rotor-and-load mode of the axis (about 20–26 Hz: the cables' in-plane mode
/// with the rotor on its magnetic spring), damped mostly through the electrical damping of the
/// rotor's motion (the plant's `c_e (ω − ω_cmd)`). Full steps hold the rotor with the full field
/// at every position, where half steps alternate the full and the 1/√2 field, and at the same
/// step angle the full-stepped motor has twice the rotor teeth: a stiffer magnetic spring, in
/// which the rotor takes less part in the mode, which is then damped less; and the field jumps
/// by π/2 electrical instead of π/4. That is the likely mechanism; the measurement below, not
/// it, sets the factors (the stiffness alone does not explain them: half steps on the same
/// 400-step motor decay only 12 % slower than the prototype's).
///
/// The factors are measured on the plant (the `ringing` example of this crate: one step from
/// rest at x or y = −0.2, 0 and +0.2 m on the prototype, the tension of the axis's own cell that
/// the rigid-cable model leaves unexplained, 1 ms samples over 1 s: its peak, and the decay time
/// of its RMS per 100 ms, a least-squares fit of its logarithm over 100–600 ms), full steps on a
/// 400-step motor against the prototype's half steps on its 200-step one, the same 0.9° step:
/// mean peak 1.765 N against 1.443 N (×1.22), mean decay time 0.209 s against 0.150 s (×1.39).
/// (Half steps on the 400-step motor, 0.45°: 0.905 N and 0.168 s, the amplitude the model's
/// proportionality to the step angle gives, within the calibration's accuracy, and about the
/// same decay; they keep the factors 1.) With these factors the ratio of the unexplained tension
/// (RMS of window means) to the modelled σ over the workspace scenario, by band of step rate,
/// comes close to the prototype's (at rest 1.52 and 0.47 on HMCM 1's and 3's cell against 1.46
/// and 0.36; below 50 steps/s 1.18 and 0.95 against 1.40 and 1.31; above 500 steps/s 0.10
/// against 0.12); without them it was 2.97 and 0.70 at rest. The ringing after a move decays
/// slower still than after one step (the last steps of the deceleration pump the lighter-damped
/// mode): fitted on the RMS per 100 ms after the moves, a time factor of about 1.7 matches the
/// prototype's ratios there best, but leaves the cells deaf to a push 0.3 s into a hold (push
/// scenario 4.5 mm against 4.0 mm); the single-step factor is kept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RingScale {
    /// Factor on the ringing amplitude per step, [`Tuning::ring_n_per_m`]. Range [0, 100].
    pub amplitude: f64,
    /// Factor on the ringing's decay time, [`Tuning::ring_time_s`]. Range [0.01, 100].
    pub time: f64,
}

impl RingScale {
    /// Half steps: the calibration itself.
    pub const HALF: Self = Self { amplitude: 1.0, time: 1.0 };
    /// Full steps: measured on the plant (see the type's documentation).
    pub const FULL: Self = Self { amplitude: 1.22, time: 1.39 };

    /// The factors of a step mode.
    pub fn of(mode: StepMode) -> Self {
        match mode {
            StepMode::Half => Self::HALF,
            StepMode::Full => Self::FULL,
        }
    }
}

/// Everything the filter needs to know about the crane and its sensors (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorParams {
    /// Geometry of HMCMs 1 and 2 (axis y).
    pub hmcm12: Hmcm,
    /// Geometry of HMCM 3 (axis x).
    pub hmcm3: Hmcm,
    /// Frame mass with HMCM 3 and motor 2 (kg), taken as known.
    pub frame_mass_kg: f64,
    /// The configured load mass (kg): the filter's prior; the filter estimates the true one.
    pub load_mass_kg: f64,
    /// Distance of HMCM 1's and 2's planes from the frame's centre (m).
    pub frame_half_width_m: f64,
    /// Gravity (m/s²).
    pub gravity_m_s2: f64,
    /// Cable axial stiffness `EA` (N), for the static stretch.
    pub cable_ea_n: f64,
    /// Damping ratio of both swing modes.
    pub swing_damping_ratio: f64,
    /// Measured swing frequencies `[mode x: ψ, mode y: φ]` (Hz), `None`: the rope's pendulum
    /// (`[swing.x]`, `[swing.y]` of a calibrated configuration; the plant's
    /// `swing_frequency_hz`). A measured `ω` adds the horizontal stiffness `κ = ω² − g/ℓ` that
    /// the simulator models it with; the geometry stays the configured one.
    pub swing_frequency_hz: [Option<f64>; 2],
    /// Drum angle of one motor step `[x, y]` (rad).
    pub rad_per_step: [f64; 2],
    /// Motor steps per electrical cycle `[x, y]` (8 half steps or 4 full steps): the quantum of step loss.
    pub steps_per_cycle: [u32; 2],
    /// How each axis's step ringing differs from the half-step calibration of [`Tuning`]'s
    /// ringing fields `[x, y]`: [`RingScale::of`] its step mode.
    pub ring_scale: [RingScale; 2],
    /// The configured drum speed limit `[x, y]` (rad/s, `dalpha_max_rad_s` of `[axes]`): where
    /// the step-loss detector watches follows it ([`Self::slip_watch_rate_rad_s`]).
    pub drum_rate_max_rad_s: [f64; 2],
    /// The load cells, at most [`MAX_CELLS`].
    pub cells: Vec<LoadCellSpec>,
    /// Noise and robustness tuning.
    pub tuning: Tuning,
}

impl EstimatorParams {
    /// From a crane configuration and the load cells. The frame's half width is taken as HMCM 3's
    /// `c_d` (its pulleys at the attachment points, the plant's assumption); the swing damping
    /// ratio is 0.002 (DESIGN.md §3.8: the swing lasts for minutes).
    pub fn from_config(cfg: &CraneConfig, cells: Vec<LoadCellSpec>) -> Self {
        let per_cycle = |m: StepMode| match m {
            StepMode::Half => 8,
            StepMode::Full => 4,
        };
        Self {
            hmcm12: cfg.modules.y.hmcm(),
            hmcm3: cfg.modules.x.hmcm(),
            frame_mass_kg: cfg.frame.mass_kg,
            load_mass_kg: cfg.load.mass_kg,
            frame_half_width_m: cfg.modules.x.c_d_m,
            gravity_m_s2: cbrc_model::statics::G_M_PER_S2,
            cable_ea_n: cfg.modules.x.cable_ea_n,
            swing_damping_ratio: 0.002,
            swing_frequency_hz: [cfg.swing.x.frequency_hz, cfg.swing.y.frequency_hz],
            rad_per_step: [cfg.axes.x.drum_rad_per_step(), cfg.axes.y.drum_rad_per_step()],
            steps_per_cycle: [per_cycle(cfg.axes.x.step_mode), per_cycle(cfg.axes.y.step_mode)],
            ring_scale: [RingScale::of(cfg.axes.x.step_mode), RingScale::of(cfg.axes.y.step_mode)],
            drum_rate_max_rad_s: [cfg.axes.x.dalpha_max_rad_s, cfg.axes.y.dalpha_max_rad_s],
            cells,
            tuning: Tuning::default(),
        }
    }

    /// From the simulator's parameters (what a simulated crane is), with its load cells. Only
    /// block averaging is modelled; a moving-average cell is an error. The drum speed limit of
    /// both axes is the plant's `naive_move_limits.v_max_rad_s`, which
    /// [`PlantParams::from_config`] sets to the configuration's tighter `dalpha_max_rad_s`.
    pub fn from_plant(p: &PlantParams) -> Result<Self, ParamError> {
        let mut cells = Vec::new();
        for (i, c) in p.load_cells.iter().enumerate() {
            if c.averaging == AveragingMode::Moving && c.averaging_n > 1 {
                return Err(bad(
                    format!("load_cells[{i}].averaging"),
                    "moving",
                    "block averaging (overlapping windows are not modelled)",
                ));
            }
            let period = c.rate.period_ns() as f64 * 1e-9;
            cells.push(LoadCellSpec {
                cable: c.cable,
                window_s: period * f64::from(c.averaging_n),
                noise_sigma_n: c.noise_sigma_n / f64::from(c.averaging_n).sqrt() + 0.5 * c.lsb_n,
            });
        }
        let per_cycle = 4 * p.stepper.step_mode.steps_per_full_step();
        let spr = |a| 1.0 / p.steps_per_rad(a);
        use cbrc_model::plant::Axis;
        Ok(Self {
            hmcm12: p.hmcm12,
            hmcm3: p.hmcm3,
            frame_mass_kg: p.frame_mass_kg,
            load_mass_kg: p.load_mass_kg,
            frame_half_width_m: p.frame_half_width_m,
            gravity_m_s2: p.gravity_m_s2,
            cable_ea_n: p.cable_ea_n,
            swing_damping_ratio: p.swing_damping_ratio,
            swing_frequency_hz: p.swing_frequency_hz,
            rad_per_step: [spr(Axis::X), spr(Axis::Y)],
            steps_per_cycle: [per_cycle, per_cycle],
            ring_scale: [RingScale::of(p.stepper.step_mode); 2],
            // The plant keeps the configuration's drum speed limit as its naive move's, the
            // tighter of the two axes ([`PlantParams::from_config`]).
            drum_rate_max_rad_s: [p.naive_move_limits.v_max_rad_s; 2],
            cells,
            tuning: Tuning::default(),
        })
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (name, h) in [("hmcm12", &self.hmcm12), ("hmcm3", &self.hmcm3)] {
            h.validate().map_err(|e| bad(name, format!("{h:?}"), e.to_string()))?;
        }
        check("frame_mass_kg", self.frame_mass_kg, 1e-6, 1e5)?;
        check("load_mass_kg", self.load_mass_kg, 1e-6, 1e4)?;
        check("frame_half_width_m", self.frame_half_width_m, 1e-3, 100.0)?;
        check("gravity_m_s2", self.gravity_m_s2, 0.1, 100.0)?;
        check("cable_ea_n", self.cable_ea_n, 1.0, 1e10)?;
        check("swing_damping_ratio", self.swing_damping_ratio, 0.0, 0.99)?;
        for (mode, f) in ["x", "y"].into_iter().zip(self.swing_frequency_hz) {
            if let Some(f) = f {
                check(&format!("swing_frequency_hz.{mode}"), f, 1e-3, 100.0)?;
            }
        }
        for a in 0..2 {
            check(&format!("rad_per_step[{a}]"), self.rad_per_step[a], 1e-7, 1.0)?;
            if !(1..=64).contains(&self.steps_per_cycle[a]) {
                return Err(bad(format!("steps_per_cycle[{a}]"), self.steps_per_cycle[a], "1 to 64"));
            }
        }
        for (a, v) in self.drum_rate_max_rad_s.iter().enumerate() {
            if !(v.is_finite() && *v > 0.0 && *v <= 1e4) {
                return Err(bad(format!("drum_rate_max_rad_s[{a}]"), v, "finite, (0, 1e4]"));
            }
        }
        for (a, r) in self.ring_scale.iter().enumerate() {
            check(&format!("ring_scale[{a}].amplitude"), r.amplitude, 0.0, 100.0)?;
            check(&format!("ring_scale[{a}].time"), r.time, 0.01, 100.0)?;
        }
        if self.cells.len() > MAX_CELLS {
            return Err(bad("cells", format!("{} cells", self.cells.len()), format!("0 to {MAX_CELLS} cells")));
        }
        for (i, c) in self.cells.iter().enumerate() {
            if !CableId::ALL.contains(&c.cable) {
                return Err(bad(format!("cells[{i}].cable"), c.cable, "hmcm<1..3>.cable<1..2>"));
            }
            check(&format!("cells[{i}].window_s"), c.window_s, 1e-4, 10.0)?;
            check(&format!("cells[{i}].noise_sigma_n"), c.noise_sigma_n, 1e-6, 1e3)?;
        }
        let t = &self.tuning;
        for (f, v, lo, hi) in [
            ("tuning.count_sigma_steps", t.count_sigma_steps, 1e-3, 100.0),
            ("tuning.tracking_hz", t.tracking_hz, 0.1, 100.0),
            ("tuning.tracking_zeta", t.tracking_zeta, 0.05, 10.0),
            ("tuning.tracking_lag_s", t.tracking_lag_s, 0.0, 0.1),
            ("tuning.q_drum_accel", t.q_drum_accel, 0.0, 1e8),
            ("tuning.q_swing_accel", t.q_swing_accel, 0.0, 1e3),
            ("tuning.q_offset", t.q_offset, 0.0, 1.0),
            ("tuning.q_mass", t.q_mass, 0.0, 1.0),
            ("tuning.model_sigma_n", t.model_sigma_n, 0.0, 1e3),
            ("tuning.gate_sigma", t.gate_sigma, 1.0, 1e3),
            ("tuning.slip_nis_threshold", t.slip_nis_threshold, 1.0, 1e12),
            ("tuning.slip_innovation_n", t.slip_innovation_n, 1e-3, 1e6),
            ("tuning.slip_min_rate_rad_s", t.slip_min_rate_rad_s, 0.0, 1e4),
            ("tuning.slip_min_rate_fraction", t.slip_min_rate_fraction, 0.0, 1.0),
            ("tuning.slip_min_step_rate_hz", t.slip_min_step_rate_hz, 0.0, 1e6),
            ("tuning.slip_confirm_s", t.slip_confirm_s, 0.0, 10.0),
            ("tuning.slip_confirm_n", t.slip_confirm_n, 0.0, 1e6),
            ("tuning.slip_attribution_s", t.slip_attribution_s, 0.0, 10.0),
            ("tuning.slip_mean_cycles", t.slip_mean_cycles, 0.0, 100.0),
            ("tuning.slip_sigma_cycles", t.slip_sigma_cycles, 0.01, 100.0),
            ("tuning.disturbance_nis_threshold", t.disturbance_nis_threshold, 1.0, 1e12),
            ("tuning.disturbance_nis_cap", t.disturbance_nis_cap, 1.0, 1e12),
            ("tuning.disturbance_holdoff_s", t.disturbance_holdoff_s, 0.0, 100.0),
            ("tuning.disturbance_ringing_factor", t.disturbance_ringing_factor, 1.0, 1e6),
            ("tuning.disturbance_reopen_rel", t.disturbance_reopen_rel, 0.0, 100.0),
            ("tuning.jump_window_s", t.jump_window_s, 0.01, 100.0),
            ("tuning.jump_threshold", t.jump_threshold, 1.0, 1e12),
            ("tuning.jump_sample_sigma", t.jump_sample_sigma, 0.5, 1e3),
            ("tuning.jump_min_age_s", t.jump_min_age_s, 0.0, 100.0),
            ("tuning.model_sigma_per_accel_n", t.model_sigma_per_accel_n, 0.0, 1e3),
            ("tuning.model_sigma_per_rate_n", t.model_sigma_per_rate_n, 0.0, 1e3),
            ("tuning.ring_n_per_m", t.ring_n_per_m, 0.0, 1e9),
            ("tuning.ring_time_s", t.ring_time_s, 1e-3, 100.0),
            ("tuning.ring_corner_hz", t.ring_corner_hz, 1e-3, 1e6),
            ("tuning.ring_cross_coupling", t.ring_cross_coupling, 0.0, 1.0),
            ("tuning.jump_swing_sigma_rad", t.jump_swing_sigma_rad, 1e-6, 1.0),
            ("tuning.jump_swing_rate_sigma_rad_s", t.jump_swing_rate_sigma_rad_s, 1e-6, 10.0),
            ("tuning.initial_swing_sigma_rad", t.initial_swing_sigma_rad, 1e-6, 1.0),
            ("tuning.initial_swing_rate_sigma_rad_s", t.initial_swing_rate_sigma_rad_s, 1e-6, 10.0),
            ("tuning.restart_swing_sigma_rad", t.restart_swing_sigma_rad, 1e-4, 1.0),
            ("tuning.swing_unresolved_sigma_rad", t.swing_unresolved_sigma_rad, 1e-4, 10.0),
            ("tuning.initial_mass_sigma_rel", t.initial_mass_sigma_rel, 1e-4, 10.0),
            ("tuning.initial_offset_sigma_steps", t.initial_offset_sigma_steps, 1e-3, 1e4),
            ("tuning.command_jump_min_rad_s", t.command_jump_min_rad_s, 1e-4, 1e3),
            ("tuning.command_jump_rel_sigma", t.command_jump_rel_sigma, 0.0, 10.0),
            ("tuning.command_jump_ring_n_per_m_s", t.command_jump_ring_n_per_m_s, 0.0, 1e6),
            ("tuning.halt_min_rate_rad_s", t.halt_min_rate_rad_s, 0.0, 1e4),
            ("tuning.halt_sigma_cycles_per_rad_s", t.halt_sigma_cycles_per_rad_s, 0.0, 10.0),
            ("tuning.suspicion_max_s", t.suspicion_max_s, 0.1, 1e6),
        ] {
            check(f, v, lo, hi)?;
        }
        if !(1..=100).contains(&t.slip_run_samples) {
            return Err(bad("tuning.slip_run_samples", t.slip_run_samples, "1 to 100 samples"));
        }
        Ok(())
    }

    /// The commanded drum rate above which the step-loss detector watches each axis `[x, y]`
    /// (rad/s): [`Tuning::slip_min_rate_fraction`] of its drum speed limit
    /// ([`Self::drum_rate_max_rad_s`]), at least [`Tuning::slip_min_step_rate_hz`] of its steps,
    /// and never more than [`Tuning::slip_min_rate_rad_s`] (the cap wins over the floor: no crane
    /// waits for a higher rate than the fixed one of before). The prototype (20 rad/s, 400 half
    /// steps per turn): 5 rad/s exactly, as when the rate was fixed; a crane limited to 5 rad/s:
    /// 2.04 rad/s (the floor, 130 steps/s); one limited to 2 rad/s: 2.04 rad/s too, above its top
    /// speed, so it does not watch (its slips ring the cells no more than its steps do).
    pub fn slip_watch_rate_rad_s(&self) -> [f64; 2] {
        let t = &self.tuning;
        std::array::from_fn(|a| {
            let floor = t.slip_min_step_rate_hz * self.rad_per_step[a];
            (t.slip_min_rate_fraction * self.drum_rate_max_rad_s[a]).max(floor).min(t.slip_min_rate_rad_s)
        })
    }
}

/// The commanded trajectory at one instant, per axis `[x, y]`: the filter's input.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Commanded drum angles (rad).
    pub alpha_rad: [f64; 2],
    /// Commanded drum rates (rad/s).
    pub rate_rad_s: [f64; 2],
    /// Commanded drum accelerations (rad/s²).
    pub accel_rad_s2: [f64; 2],
}

impl Command {
    /// At rest at the drum angles `alpha_rad`.
    pub fn hold(alpha_rad: [f64; 2]) -> Self {
        Self { alpha_rad, rate_rad_s: [0.0; 2], accel_rad_s2: [0.0; 2] }
    }

    /// All fields finite and of plausible size (|α| ≤ 1e6 rad, |α̇| ≤ 1e4 rad/s, |α̈| ≤ 1e7 rad/s²).
    pub fn is_plausible(&self) -> bool {
        (0..2).all(|a| {
            self.alpha_rad[a].is_finite()
                && self.alpha_rad[a].abs() <= 1e6
                && self.rate_rad_s[a].is_finite()
                && self.rate_rad_s[a].abs() <= 1e4
                && self.accel_rad_s2[a].is_finite()
                && self.accel_rad_s2[a].abs() <= 1e7
        })
    }
}

/// The model with its tables and derived constants, built once.
#[derive(Debug, Clone)]
pub struct Physics {
    /// The parameters.
    pub p: EstimatorParams,
    /// Kinematics tables `[HMCM 3, HMCM 1/2]`.
    pub kin: [KinTable; 2],
    /// Cable-geometry tables at the static depth `[HMCM 3, HMCM 1/2]`.
    pub geo: [GeoTable; 2],
    /// Pendulum lengths `[ℓ_f (frame about HMCM 1/2's line), ℓ_l (load about HMCM 3's)]` (m), with the static sag.
    pub ell_m: [f64; 2],
    /// Tracking gains `k_p` (1/s²) and `k_d` (1/s).
    pub kp: f64,
    /// See `kp`.
    pub kd: f64,
    /// `[ω_f, ω_l]` (rad/s), see [`Self::swing_omega_rad_s`].
    swing_omega: [f64; 2],
    /// The horizontal stiffness per swinging mass of a measured frequency `[κ_f, κ_l]`,
    /// `ω² − g/ℓ` (1/s²; 0 where none was measured), as in the simulator.
    swing_kappa: [f64; 2],
}

/// Per-axis kinematic quantities at a state, as duals.
#[derive(Debug, Clone, Copy)]
pub struct AxisKin<const K: usize = NGRAD> {
    /// Position along the module (m): the load's `R_x` for x, the frame's `F_y` for y.
    pub pos: Dual<K>,
    /// Its rate (m/s); a plain value (the filter does not need its gradient).
    pub vel: f64,
    /// Its acceleration (m/s²) from the tracking law.
    pub acc: Dual<K>,
    /// Drum acceleration from the tracking law (rad/s²); a plain value: its Jacobian row is the
    /// tracking law's constant gains, which the filter uses directly.
    pub alpha_acc: f64,
}

/// Everything the tension model computes at one state: with its Jacobian (`K` = [`NGRAD`],
/// [`Physics::eval`]) or values alone (`K` = 0, [`Physics::eval_values`]).
#[derive(Debug, Clone, Copy)]
pub struct ModelEval<const K: usize = NGRAD> {
    /// Axis x and y kinematics.
    pub axis: [AxisKin<K>; 2],
    /// `ψ̈`, `φ̈` (rad/s²).
    pub swing_acc: [Dual<K>; 2],
    /// The six tensions in [`CableId::ALL`] order (N), negative if a cable would have to push.
    pub tensions: [Dual<K>; 6],
}

impl<const K: usize> ModelEval<K> {
    /// The values the filter integrates: each drum's acceleration (rad/s²), `ψ̈`, `φ̈` (rad/s²)
    /// and the six tensions (N).
    pub fn rates(&self) -> ([f64; 2], [f64; 2], [f64; 6]) {
        (self.axis.map(|a| a.alpha_acc), self.swing_acc.map(|d| d.v), self.tensions.map(|d| d.v))
    }
}

impl Physics {
    /// Builds the tables; fails on invalid parameters.
    pub fn new(p: EstimatorParams) -> Result<Self, ParamError> {
        p.validate()?;
        let lim = |h: &Hmcm| 0.97 * h.c_d_m;
        let w3 = p.load_mass_kg * p.gravity_m_s2;
        let w12 = 0.5 * (p.frame_mass_kg + p.load_mass_kg) * p.gravity_m_s2;
        let kin3 = KinTable::new(&p.hmcm3, lim(&p.hmcm3), p.cable_ea_n)?;
        let kin12 = KinTable::new(&p.hmcm12, lim(&p.hmcm12), p.cable_ea_n)?;
        let mid = |h: &Hmcm| h.inverse_kinematics(0.0, ArcModel::Exact).map(|j| j.v).unwrap_or(0.0);
        let sag3 = -kin3.stretch_shift_m(mid(&p.hmcm3), w3)[1];
        let sag12 = -kin12.stretch_shift_m(mid(&p.hmcm12), w12)[1];
        let ell_l = p.hmcm3.d_l_m + sag3;
        let ell_f = p.hmcm12.d_l_m + sag12;
        let geo = [GeoTable::new(&p.hmcm3, lim(&p.hmcm3), -ell_l), GeoTable::new(&p.hmcm12, lim(&p.hmcm12), -ell_f)];
        let w = std::f64::consts::TAU * p.tuning.tracking_hz;
        let kp = w * w;
        let kd = 2.0 * p.tuning.tracking_zeta * w;
        let g = p.gravity_m_s2;
        let measured = p.swing_frequency_hz.map(|f| f.map(|f| std::f64::consts::TAU * f));
        let swing_omega = [measured[0].unwrap_or((g / ell_f).sqrt()), measured[1].unwrap_or((g / ell_l).sqrt())];
        let swing_kappa =
            [measured[0].map_or(0.0, |w| w * w - g / ell_f), measured[1].map_or(0.0, |w| w * w - g / ell_l)];
        Ok(Self { kin: [kin3, kin12], geo, ell_m: [ell_f, ell_l], kp, kd, swing_omega, swing_kappa, p })
    }

    /// The pendulum angular frequencies `[ω_f, ω_l]` (rad/s): measured ones where
    /// `swing_frequency_hz` has them, else `√(g/ℓ)`.
    pub fn swing_omega_rad_s(&self) -> [f64; 2] {
        self.swing_omega
    }

    /// The change of the swing rates `[Δψ̇, Δφ̇]` (rad/s) at the state `x` when the drum rates
    /// change by `d_rate_rad_s` in an instant (an impulse of the drums' acceleration): the swing
    /// equations of [`Self::eval`] integrated over the impulse, `ℓ_f Δψ̇ = −(m/M) Δv_Rx cos ψ` and
    /// `ℓ_l Δφ̇ = −Δv_Fy cos φ` and the swings' coupling, with the pivots' velocity changes
    /// `Δv = x'(α) Δα̇` (the swing angles and the drum angles do not move during the impulse).
    pub fn swing_rate_jump(&self, x: &[f64], d_rate_rad_s: [f64; 2]) -> [f64; 2] {
        let m = x[idx::MASS];
        let gain = m / (m + self.p.frame_mass_kg);
        let dv = [0, 1].map(|a| self.kin[a].eval(x[idx::AXIS[a][0]]).d1_m_per_rad * d_rate_rad_s[a]);
        let [ell_f, ell_l] = self.ell_m;
        let (psi, phi) = (x[idx::PSI], x[idx::PHI]);
        let uncoupled = [-gain * dv[0] * psi.cos() / ell_f, -dv[1] * phi.cos() / ell_l];
        // The swings' coupling of `eval`, integrated over the impulse (its rate terms do not
        // integrate to anything over an instant).
        let s = psi.sin() * phi.sin();
        [uncoupled[0] - gain * s * uncoupled[1] * ell_l / ell_f, uncoupled[1] - s * uncoupled[0] * ell_f / ell_l]
    }

    /// Positions along the modules `[R_x, F_y]` (m) of the drum angles, with the static stretch's
    /// shift for a load of `mass_kg` (plain values).
    pub fn module_positions_m(&self, alpha_rad: [f64; 2], mass_kg: f64) -> [f64; 2] {
        self.module_positions_with(
            &[self.kin[0].eval(alpha_rad[0]), self.kin[1].eval(alpha_rad[1])],
            alpha_rad,
            mass_kg,
        )
    }

    /// [`Self::module_positions_m`] with the kinematics at `alpha_rad` already evaluated (`k`).
    pub fn module_positions_with(&self, k: &[KinJet; 2], alpha_rad: [f64; 2], mass_kg: f64) -> [f64; 2] {
        let g = self.p.gravity_m_s2;
        let w = [mass_kg * g, 0.5 * (self.p.frame_mass_kg + mass_kg) * g];
        let mut out = [0.0; 2];
        for a in 0..2 {
            out[a] = k[a].x_m + self.kin[a].stretch_shift_m(alpha_rad[a], w[a])[0];
        }
        out
    }

    /// One Euler–Cromer step of `h` seconds of the mechanical states (the first [`NG`]): the
    /// rates first, `v += h a(x)`, then the angles with the new rates (the filter's integrator).
    pub fn propagate(&self, x: &[f64; NG], cmd: &Command, h: f64) -> [f64; NG] {
        let e = self.eval_values(x, cmd);
        let mut y = *x;
        for a in 0..2 {
            let [ia, iv, _, is, isr] = idx::AXIS[a];
            y[iv] += h * e.axis[a].alpha_acc;
            y[isr] += h * e.swing_acc[a].v;
            y[ia] += h * y[iv];
            y[is] += h * y[isr];
        }
        y
    }

    /// Evaluates the model at the state `x` (the first [`NG`] entries are used) and the command,
    /// with the gradients.
    pub fn eval(&self, x: &[f64], cmd: &Command) -> ModelEval {
        self.eval_with::<NGRAD>(x, cmd)
    }

    /// [`Self::eval`] without the gradients: the same values, bit for bit (the same operations
    /// on the values), at a fraction of the cost.
    pub fn eval_values(&self, x: &[f64], cmd: &Command) -> ModelEval<0> {
        self.eval_with::<0>(x, cmd)
    }

    fn eval_with<const K: usize>(&self, x: &[f64], cmd: &Command) -> ModelEval<K> {
        let d: [Dual<K>; NG] = std::array::from_fn(|i| Dual::var(x.get(i).copied().unwrap_or(0.0), i));
        let p = &self.p;
        let g = p.gravity_m_s2;
        let m = d[idx::MASS];
        let mf = p.frame_mass_kg;
        let total = m + mf;
        let weights = [m * g, total * (0.5 * g)];
        let mut axis = [AxisKin { pos: Dual::c(0.0), vel: 0.0, acc: Dual::c(0.0), alpha_acc: 0.0 }; 2];
        for a in 0..2 {
            let [ia, iv, io, _, _] = idx::AXIS[a];
            let (al, rate, off) = (d[ia], d[iv], d[io]);
            // The rotor follows the command delayed by the lag τ: α_c(t − τ) ≈ α_c − τ α̇_c.
            let lag = p.tuning.tracking_lag_s;
            let acc = (rate.v - (cmd.rate_rad_s[a] - lag * cmd.accel_rad_s2[a])) * (-self.kd)
                + (al.v + off.v - (cmd.alpha_rad[a] - lag * cmd.rate_rad_s[a])) * (-self.kp)
                + cmd.accel_rad_s2[a];
            let k = self.kin[a].eval(al.v);
            let shift = self.kin[a].stretch_shift_m(al.v, 1.0)[0];
            let pos = Dual { v: k.x_m, g: al.g.map(|v| v * k.d1_m_per_rad) } + weights[a] * shift;
            let x1 = Dual { v: k.d1_m_per_rad, g: al.g.map(|v| v * k.d2_m_per_rad2) };
            let vel = x1.v * rate.v;
            // The pivot's acceleration uses the commanded drum acceleration: the rotor's
            // following error rings far above the swing and the cables' in-plane modes and
            // averages out of both; the tracking law only holds α to the command.
            let accel = rate.sq() * k.d2_m_per_rad2 + x1 * cmd.accel_rad_s2[a];
            axis[a] = AxisKin { pos, vel, acc: accel, alpha_acc: acc };
        }
        let [ell_f, ell_l] = self.ell_m;
        let [wf, wl] = self.swing_omega;
        let z = p.swing_damping_ratio;
        let (psi, dpsi, phi, dphi) = (d[idx::PSI], d[idx::PSI_RATE], d[idx::PHI], d[idx::PHI_RATE]);
        let gain = m / total;
        // ℓ_f ψ̈ = −g sin ψ − 2ζω_f ℓ_f ψ̇ − (m/M) a_Rx cos ψ;
        // ℓ_l φ̈ = −g sin φ − 2ζω_l ℓ_l φ̇ − a_Fy cos φ (a pendulum on a horizontally driven pivot).
        let (sphi, cphi) = phi.sin_cos();
        let (spsi, cpsi) = psi.sin_cos();
        let mut t_psi = spsi * (-g) + dpsi * (-2.0 * z * wf * ell_f) - gain * axis[0].acc * cpsi;
        let mut t_phi = sphi * (-g) + dphi * (-2.0 * z * wl * ell_l) - axis[1].acc * cphi;
        // A measured frequency: the simulator's horizontal spring κ ℓ sin θ, along the swing.
        let [kf, kl] = self.swing_kappa;
        if kf != 0.0 {
            t_psi = t_psi - spsi * cpsi * (kf * ell_f);
        }
        if kl != 0.0 {
            t_phi = t_phi - sphi * cphi * (kl * ell_l);
        }
        let (dpsi2, dphi2) = (dpsi.sq(), dphi.sq());
        // The two swings' coupling: the load's vertical acceleration relative to the frame,
        // `ℓ_l (φ̈ sin φ + φ̇² cos φ)`, loads the frame's pendulum along e_ψ = (cos ψ, 0, sin ψ)
        // with the share m/M, and the frame's vertical acceleration `ℓ_f (ψ̈ sin ψ + ψ̇² cos ψ)`
        // adds to the load's gravity along e_φ = (0, cos φ, sin φ):
        //   ℓ_f ψ̈ = t_ψ − (m/M) ℓ_l (φ̈ sin φ + φ̇² cos φ) sin ψ,
        //   ℓ_l φ̈ = t_φ − ℓ_f (ψ̈ sin ψ + ψ̇² cos ψ) sin φ.
        // Second order in the swings (a 0.1 rad swing on both lengthened the plant's period by
        // 0.2 % more than on one); the accelerations inside the coupling terms are the uncoupled
        // ones (the error is fourth order).
        let (psidd0, phidd0) = (t_psi * (1.0 / ell_f), t_phi * (1.0 / ell_l));
        let t_psi = t_psi - gain * (phidd0 * sphi + dphi2 * cphi) * spsi * ell_l;
        let t_phi = t_phi - (psidd0 * spsi + dpsi2 * cpsi) * sphi * ell_f;
        let swing_acc = [t_psi * (1.0 / ell_f), t_phi * (1.0 / ell_l)];
        // Accelerations of the frame and of the load relative to it, exact for the two pendulums.
        let (psidd, phidd) = (swing_acc[0], swing_acc[1]);
        let a_f = [(psidd * cpsi - dpsi2 * spsi) * ell_f, axis[1].acc, (psidd * spsi + dpsi2 * cpsi) * ell_f];
        let a_l = [
            a_f[0] + axis[0].acc,
            a_f[1] + (phidd * cphi - dphi2 * sphi) * ell_l,
            a_f[2] + (phidd * sphi + dphi2 * cphi) * ell_l,
        ];
        // HMCM 3 supplies m (a_L + g ẑ) in its plane turned by φ: along x and along (0, −sin φ, cos φ).
        let f3 = [m * a_l[0], m * (cphi * (a_l[2] + g) - sphi * a_l[1])];
        let (gv, gd) = self.geo[0].eval(axis[0].pos.v);
        let rx = axis[0].pos;
        let unit3: [[Dual<K>; 2]; 2] = std::array::from_fn(|j| {
            std::array::from_fn(|k| Dual { v: gv.unit[j][k], g: rx.g.map(|v| v * gd.unit[j][k]) })
        });
        let tx3: [Dual<K>; 2] =
            std::array::from_fn(|j| Dual { v: gv.tangent_x_m[j], g: rx.g.map(|v| v * gd.tangent_x_m[j]) });
        let t3 = solve2(&unit3, f3);
        // HMCMs 1/2 supply the total m_f a_F + m a_L + (m_f + m) g ẑ in their plane turned by ψ:
        // along y and along (−sin ψ, 0, cos ψ).
        let f_tot = [mf * a_f[0] + m * a_l[0], mf * a_f[1] + m * a_l[1], mf * (a_f[2] + g) + m * (a_l[2] + g)];
        let f12 = [f_tot[1], f_tot[2] * cpsi - f_tot[0] * spsi];
        let half = [f12[0] * 0.5, f12[1] * 0.5];
        let (hv, hd) = self.geo[1].eval(axis[1].pos.v);
        let fy = axis[1].pos;
        let unit12: [[Dual<K>; 2]; 2] = std::array::from_fn(|j| {
            std::array::from_fn(|k| Dual { v: hv.unit[j][k], g: fy.g.map(|v| v * hd.unit[j][k]) })
        });
        let base = solve2(&unit12, half);
        // Roll/yaw split: dd = Σ T3_j x_tj / w u3_j with u3 = (u_x, −u_z sin φ, u_z cos φ).
        let inv_w = 1.0 / p.frame_half_width_m;
        let mut dd_y = Dual::c(0.0);
        let mut dd_z = Dual::c(0.0);
        for j in 0..2 {
            let wu = t3[j] * tx3[j] * inv_w * unit3[j][1];
            dd_y = dd_y - wu * sphi;
            dd_z = dd_z + wu * cphi;
        }
        // du = dd_y / 2, dw = dd_z / (2 cos ψ) (the plant's in-plane components of the balance).
        let du = dd_y * 0.5;
        let dw = dd_z * 0.5 / cpsi;
        let dt = solve2(&unit12, [du, dw]);
        let tensions = [base[0] - dt[0], base[1] - dt[1], base[0] + dt[0], base[1] + dt[1], t3[0], t3[1]];
        ModelEval { axis, swing_acc, tensions }
    }
}

/// Solves `T1 u1 + T2 u2 = f` on duals.
#[inline]
fn solve2<const K: usize>(u: &[[Dual<K>; 2]; 2], f: [Dual<K>; 2]) -> [Dual<K>; 2] {
    let det = u[0][0] * u[1][1] - u[0][1] * u[1][0];
    let inv = Dual::c(1.0) / det;
    [(f[0] * u[1][1] - f[1] * u[1][0]) * inv, (u[0][0] * f[1] - u[0][1] * f[0]) * inv]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn phys() -> Physics {
        let cells = vec![
            LoadCellSpec { cable: CableId { module: 1, cable: 1 }, window_s: 0.0125, noise_sigma_n: 0.02 },
            LoadCellSpec { cable: CableId { module: 3, cable: 1 }, window_s: 0.0125, noise_sigma_n: 0.02 },
        ];
        Physics::new(EstimatorParams::from_config(&CraneConfig::prototype(), cells)).unwrap()
    }

    /// The swing-rate change of an instant drum-rate change, against the model's own swing
    /// equations integrated through a short pulse of commanded acceleration of the same area
    /// (an independent path: `eval`'s swing accelerations, not the closed form).
    #[test]
    fn swing_rate_jump_is_the_swing_equations_over_an_impulse() {
        let ph = phys();
        let mut x = [0.0; N];
        x[idx::ALPHA_X] = 30.0;
        x[idx::ALPHA_Y] = 45.0;
        x[idx::PSI] = 0.05;
        x[idx::PHI] = -0.08;
        x[idx::MASS] = ph.p.load_mass_kg;
        let d_rate = [-10.0, 6.0];
        let jump = ph.swing_rate_jump(&x, d_rate);
        // The pulse: accel d/h for h; the swing rate changes by the integral of its acceleration
        // (the free terms vanish as h → 0; one substep of 1 µs leaves them below 1e-5 of it).
        let h = 1e-6;
        let at_rest = Command::hold([x[idx::ALPHA_X], x[idx::ALPHA_Y]]);
        let pulse = Command { accel_rad_s2: [d_rate[0] / h, d_rate[1] / h], ..at_rest };
        let free = ph.eval(&x, &at_rest).swing_acc.map(|d| d.v);
        let driven = ph.eval(&x, &pulse).swing_acc.map(|d| d.v);
        for a in 0..2 {
            let integrated = (driven[a] - free[a]) * h;
            assert!(jump[a].abs() > 0.01, "a real jump on axis {a}: {}", jump[a]);
            assert!(
                (jump[a] - integrated).abs() <= 1e-9 * jump[a].abs().max(1.0),
                "axis {a}: {} vs {integrated}",
                jump[a]
            );
        }
    }

    /// A run length of zero would flag every sample as a slip: refused, naming the field.
    #[test]
    fn slip_run_samples_must_be_at_least_one() {
        let mut p = EstimatorParams::from_config(&CraneConfig::prototype(), Vec::new());
        assert!(p.validate().is_ok());
        p.tuning.slip_run_samples = 0;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("tuning.slip_run_samples") && e.contains("1 to 100"), "{e}");
    }

    /// The step-loss detector's watch rate follows each axis' configured drum speed limit (a
    /// quarter of it), never below 130 steps/s of the axis' own steps and never above 5 rad/s: the
    /// prototype keeps the fixed 5 rad/s of before exactly (so its estimates are bit for bit the
    /// same), from its configuration and from its plant's parameters alike.
    #[test]
    fn slip_watch_rate_follows_the_drum_limit_within_the_step_rate_floor_and_the_cap() {
        let crane = |vx: f64, vy: f64, gear_x: f64| {
            let mut c = CraneConfig::prototype();
            (c.axes.x.dalpha_max_rad_s, c.axes.y.dalpha_max_rad_s, c.axes.x.gear_ratio) = (vx, vy, gear_x);
            c
        };
        let watch = |c: &CraneConfig| EstimatorParams::from_config(c, Vec::new()).slip_watch_rate_rad_s();
        assert_eq!(watch(&CraneConfig::prototype()), [5.0, 5.0]);
        let plant = EstimatorParams::from_plant(&PlantParams::from_config(&CraneConfig::prototype()).unwrap()).unwrap();
        assert_eq!((plant.drum_rate_max_rad_s, plant.slip_watch_rate_rad_s()), ([20.0; 2], [5.0, 5.0]));
        // The floor: 130 half steps per second of the prototype's 400 per turn.
        let floor = 130.0 * std::f64::consts::TAU / 400.0;
        let near = |got: [f64; 2], want: [f64; 2]| {
            assert!(got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-12), "{got:?} vs {want:?}");
        };
        near(watch(&crane(12.0, 40.0, 1.0)), [3.0, 5.0]);
        near(watch(&crane(5.0, 5.0, 1.0)), [floor, floor]);
        // Drums limited to 2 rad/s: the floor is above their top speed, so the detector does not
        // watch (a slip there rings the cells no more than the steps do).
        let slow = watch(&crane(2.0, 2.0, 1.0));
        near(slow, [floor, floor]);
        assert!(slow.iter().all(|w| *w > 2.0), "{slow:?}");
        // A 5:1 gear on x: five times the steps per drum radian, a fifth of the floor; the quarter
        // of its 2 rad/s is then the larger.
        near(watch(&crane(2.0, 2.0, 5.0)), [0.5, floor]);
        // The plant keeps the tighter axis' limit (its naive move's), for both axes.
        let pp = PlantParams::from_config(&crane(12.0, 40.0, 1.0)).unwrap();
        assert_eq!(EstimatorParams::from_plant(&pp).unwrap().drum_rate_max_rad_s, [12.0; 2]);
    }

    /// The new watch-rate parameters are validated where the others are, naming the field.
    #[test]
    fn slip_watch_rate_parameters_are_validated() {
        let base = EstimatorParams::from_config(&CraneConfig::prototype(), Vec::new());
        for (field, set) in [
            ("drum_rate_max_rad_s[1]", (|p: &mut EstimatorParams| p.drum_rate_max_rad_s[1] = 0.0) as fn(&mut _)),
            ("tuning.slip_min_rate_fraction", |p| p.tuning.slip_min_rate_fraction = 1.5),
            ("tuning.slip_min_step_rate_hz", |p| p.tuning.slip_min_step_rate_hz = f64::NAN),
            ("tuning.halt_min_rate_rad_s", |p| p.tuning.halt_min_rate_rad_s = -1.0),
        ] {
            let mut p = base.clone();
            set(&mut p);
            let e = p.validate().unwrap_err().to_string();
            assert!(e.contains(field), "{field}: {e}");
        }
    }

    /// The gradient leaves out exactly the step-loss offsets.
    #[test]
    fn gradient_states_are_all_but_the_offsets() {
        let left_out: Vec<usize> = (0..NG).filter(|i| !crate::dual::GRAD_STATES.contains(i)).collect();
        assert_eq!(left_out, [idx::OFF_X, idx::OFF_Y]);
    }

    /// The Jacobian of every tension against central finite differences of the model.
    #[test]
    fn tension_jacobian_matches_finite_differences() {
        let ph = phys();
        let cmd = Command { alpha_rad: [20.0, 40.0], rate_rad_s: [3.0, -5.0], accel_rad_s2: [10.0, -20.0] };
        let x = [20.01, 2.9, 0.002, 0.03, -0.05, 40.02, -5.1, -0.001, -0.04, 0.1, 0.7];
        let e = ph.eval(&x, &cmd);
        for i in 0..NG {
            let h = 1e-6 * (1.0 + x[i].abs());
            let mut a = x;
            let mut b = x;
            a[i] += h;
            b[i] -= h;
            let (ea, eb) = (ph.eval(&a, &cmd), ph.eval(&b, &cmd));
            for c in 0..6 {
                let fd = (ea.tensions[c].v - eb.tensions[c].v) / (2.0 * h);
                let an = e.tensions[c].d(i);
                // The geometry table's slope is piecewise constant: allow its interpolation error.
                assert!((fd - an).abs() < 2e-3 * (1.0 + fd.abs()), "state {i} cable {c}: {an} vs {fd}");
            }
        }
    }

    /// The value-only evaluation the filter runs between Jacobian refreshes gives the values of
    /// the full one bit for bit, over states across the working range, swinging and moving.
    #[test]
    fn value_only_evaluation_equals_the_full_one_bit_for_bit() {
        let ph = phys();
        for k in 0..200 {
            let f = k as f64 / 199.0;
            let w = (7.0 * f).sin();
            let cmd = Command {
                alpha_rad: [10.0 + 25.0 * f, 50.0 - 30.0 * f],
                rate_rad_s: [8.0 * w, -6.0 * w],
                accel_rad_s2: [40.0 * w, 30.0],
            };
            let x = [
                cmd.alpha_rad[0] + 0.01 * w,
                cmd.rate_rad_s[0],
                0.003 * w,
                0.1 * w,
                -0.3 * w,
                cmd.alpha_rad[1] - 0.02,
                cmd.rate_rad_s[1],
                0.0,
                -0.15 * w,
                0.2,
                0.4 + 0.3 * f,
            ];
            let (full, values) = (ph.eval(&x, &cmd), ph.eval_values(&x, &cmd));
            for c in 0..6 {
                assert_eq!(full.tensions[c].v.to_bits(), values.tensions[c].v.to_bits(), "state {k} cable {c}");
            }
            for a in 0..2 {
                assert_eq!(full.swing_acc[a].v.to_bits(), values.swing_acc[a].v.to_bits(), "state {k} swing {a}");
                assert_eq!(full.axis[a].alpha_acc.to_bits(), values.axis[a].alpha_acc.to_bits());
                assert_eq!(full.axis[a].pos.v.to_bits(), values.axis[a].pos.v.to_bits());
            }
        }
    }

    /// At rest the model is the statics of eq. (23) with exact cable directions, and the
    /// modules 1 and 2 share frame + load.
    #[test]
    fn static_tensions_balance_the_weights() {
        let ph = phys();
        let h3 = ph.p.hmcm3;
        let ax = h3.inverse_kinematics(0.1, ArcModel::Exact).unwrap().v;
        let ay = ph.p.hmcm12.inverse_kinematics(-0.2, ArcModel::Exact).unwrap().v;
        let x = [ax, 0.0, 0.0, 0.0, 0.0, ay, 0.0, 0.0, 0.0, 0.0, 0.55];
        let e = ph.eval(&x, &Command::hold([ax, ay]));
        let pos = ph.module_positions_m([ax, ay], 0.55);
        let (t1, t2) =
            cbrc_model::statics::tensions_for_force(&h3, [pos[0], -ph.ell_m[1]], [0.0, 0.55 * 9.80665]).unwrap();
        assert!((e.tensions[4].v - t1).abs() < 1e-6 && (e.tensions[5].v - t2).abs() < 1e-6);
        // The four HMCM 1/2 cables carry frame + load vertically.
        let h12 = ph.p.hmcm12;
        let g1 = crate::kin::cable_geometry(&h12, [pos[1], -ph.ell_m[0]]);
        let up: f64 = (0..4).map(|i| e.tensions[i].v * g1.unit[i % 2][1]).sum();
        assert!((up - 1.55 * 9.80665).abs() < 1e-6, "{up}");
        // Off-centre load towards +x: module 2 carries more.
        assert!(e.tensions[2].v > e.tensions[0].v);
    }
}
