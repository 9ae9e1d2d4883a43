//! Errors of the planner: every failure is a value naming what failed, with the
//! offending numbers, never a panic.

use cbrc_model::num::Num;
use thiserror::Error;

/// Everything that can go wrong while planning.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlannerError {
    /// The crane configuration cannot be used by the planner.
    #[error("configuration: {0}")]
    Config(String),
    /// A planner parameter is out of its range.
    #[error("planner parameter {name} = {} is out of range: {allowed}", Num(*value))]
    Parameter {
        /// Parameter name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// What is allowed.
        allowed: String,
    },
    /// A requested position (start or goal) is outside the working range of its axis.
    #[error(
        "{which} {axis} = {} m is outside the working range [{}, {}] m of axis {axis}",
        Num(*value_m),
        Num(*min_m),
        Num(*max_m)
    )]
    OutsideWorkspace {
        /// "start" or "goal".
        which: &'static str,
        /// Axis name ("x" or "y").
        axis: &'static str,
        /// Requested position (m).
        value_m: f64,
        /// Lower end of the working range (m).
        min_m: f64,
        /// Upper end of the working range (m).
        max_m: f64,
    },
    /// A value of the start state is not a finite number (a diverged estimate): refused before
    /// any limit is compared with it, since `NaN > limit` is false.
    #[error("start state: {field} on axis {axis} is {value}, not a finite number: no plan starts from it")]
    StartNotFinite {
        /// Axis name.
        axis: &'static str,
        /// The field, with its unit (e.g. "swing angle (rad)").
        field: &'static str,
        /// Offending value (NaN or an infinity).
        value: f64,
    },
    /// The start state violates a limit (speed, acceleration, swing) that the plan must respect.
    #[error("start state: {quantity} = {} on axis {axis} is outside its limit ±{}", Num(*value), Num(*limit))]
    StartOutsideLimits {
        /// Axis name.
        axis: &'static str,
        /// Which quantity, with its unit (e.g. "dalpha (rad/s)").
        quantity: &'static str,
        /// Offending value.
        value: f64,
        /// The limit (magnitude).
        limit: f64,
    },
    /// The load swings at the start with a free amplitude `√(φ² + (φ̇/ω)²)` above
    /// `swing_max_rad`: the swing would pass the bound before a plan could damp it, or only at
    /// some phases of the swing, so that the same request was planned or refused by the phase it
    /// came at (a tester's `stop` mid-move, 0.204–0.211 rad against 0.2). Refused whatever the phase.
    #[error(
        "start swing amplitude {} rad on axis {axis} exceeds swing_max_rad {}: wait for it to decay or raise it",
        Num(*amplitude_rad),
        Num(*limit_rad)
    )]
    StartSwingAmplitude {
        /// Axis name (of the swing mode it excites).
        axis: &'static str,
        /// The free swing's amplitude (rad).
        amplitude_rad: f64,
        /// `swing_max_rad` (rad).
        limit_rad: f64,
    },
    /// At rest at a position, a cable's static tension is outside the tension limits:
    /// no plan can start or end there.
    #[error(
        "{which}: cable {cable} of {module} carries {tension_n:.3} N at rest at {axis} = {position_m:.3} m with a \
         {mass_kg:.3} kg load, outside [{min_n} N + its step ripple {ripple_n:.3} N, {max_n} N] (tension_min_n plus \
         the ringing of one motor step, times step_ripple_factor; tension_max_n; robust mode checks the lightest \
         and heaviest load it covers, robust_mass_fraction)"
    )]
    StaticTension {
        /// "start", "path" (the straight line between them) or "goal".
        which: &'static str,
        /// Module name ("HMCM 3" or "HMCMs 1/2").
        module: &'static str,
        /// Cable number (1 or 2).
        cable: u8,
        /// Axis name.
        axis: &'static str,
        /// Position (m).
        position_m: f64,
        /// Static tension (N).
        tension_n: f64,
        /// The load mass of the check (kg): the configured one, or in robust mode the lightest
        /// or heaviest load it covers.
        mass_kg: f64,
        /// The cable's step ripple there, times `step_ripple_factor` (N): the tension must be
        /// at least `min_n` plus this.
        ripple_n: f64,
        /// tension_min_n (N).
        min_n: f64,
        /// tension_max_n (N).
        max_n: f64,
    },
    /// No plan meets every constraint within the longest horizon tried; `constraint`
    /// names the group of constraints that cannot be met (found by relaxing each group).
    #[error("infeasible: no plan within {horizon_s:.3} s meets the {constraint} constraint ({detail})")]
    Infeasible {
        /// Longest horizon tried (s).
        horizon_s: f64,
        /// The binding constraint group, e.g. "tension_min_n", "swing bound", "jerk_max_rad_s3".
        constraint: String,
        /// What was found.
        detail: String,
    },
    /// The QP solver stopped without a usable answer.
    #[error("QP solver (clarabel) returned {status} on axis {axis} at horizon {horizon_s:.3} s ({stage})")]
    Solver {
        /// The clarabel status, as text.
        status: String,
        /// Axis name.
        axis: &'static str,
        /// Horizon of the failed solve (s).
        horizon_s: f64,
        /// Which stage of planning.
        stage: &'static str,
    },
    /// The sequential convex programming did not converge to a plan that passes the nonlinear check.
    #[error("no convergence after {iterations} SCP iterations at {horizon_s:.3} s: {detail}")]
    NoConvergence {
        /// Iterations run.
        iterations: usize,
        /// Horizon (s).
        horizon_s: f64,
        /// What failed in the last nonlinear check.
        detail: String,
    },
    /// The time-optimal baseline (rsruckig) failed.
    #[error("rsruckig: {0}")]
    Ruckig(String),
    /// A kinematics evaluation failed (position outside the span).
    #[error("kinematics on axis {axis}: {detail}")]
    Kinematics {
        /// Axis name.
        axis: &'static str,
        /// The model's message.
        detail: String,
    },
    /// The plant simulator refused or failed a run.
    #[error("plant simulator: {0}")]
    Plant(String),
    /// A request the mode cannot serve (e.g. input shaping from a moving start).
    #[error("mode {mode}: {detail}")]
    Unsupported {
        /// Mode name.
        mode: &'static str,
        /// Why.
        detail: String,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_and_long_numbers_print_short() {
        let e = PlannerError::Parameter { name: "time_tol_s", value: 0.010623456789, allowed: "[0.0001, 1]".into() };
        assert_eq!(e.to_string(), "planner parameter time_tol_s = 0.01062345679 is out of range: [0.0001, 1]");
        let e = PlannerError::OutsideWorkspace { which: "goal", axis: "x", value_m: 1e308, min_m: -0.35, max_m: 0.35 };
        assert_eq!(e.to_string(), "goal x = 1e308 m is outside the working range [-0.35, 0.35] m of axis x");
    }
}
