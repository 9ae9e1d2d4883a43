//! Planner parameters and plan modes.

use crate::error::PlannerError;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// How to plan a move.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlanMode {
    /// Minimum-time QP plan with zero residual swing for the nominal pendulum.
    SwingFree,
    /// Minimum-time QP plan whose residual swing stays small over a range of pendulum
    /// lengths and load masses (several models in one QP).
    Robust,
    /// Time-optimal jerk-limited move (rsruckig), no swing control.
    TimeOptimal,
    /// The time-optimal move shaped by a ZV shaper per axis.
    Zv,
    /// The time-optimal move shaped by a ZVD shaper per axis.
    Zvd,
}

impl PlanMode {
    /// Every mode.
    pub const ALL: [PlanMode; 5] =
        [PlanMode::SwingFree, PlanMode::Robust, PlanMode::TimeOptimal, PlanMode::Zv, PlanMode::Zvd];

    /// The mode's name on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            PlanMode::SwingFree => "swing-free",
            PlanMode::Robust => "robust",
            PlanMode::TimeOptimal => "time-optimal",
            PlanMode::Zv => "zv",
            PlanMode::Zvd => "zvd",
        }
    }

    /// Whether the mode solves QPs.
    pub fn uses_qp(self) -> bool {
        matches!(self, PlanMode::SwingFree | PlanMode::Robust)
    }
}

impl fmt::Display for PlanMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PlanMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        PlanMode::ALL
            .iter()
            .copied()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown mode {s:?}: allowed swing-free, robust, time-optimal, zv, zvd"))
    }
}

/// Tunable parameters of the QP planner (defaults in [`Default`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerParams {
    /// Grid steps `N` of the QP horizon (fixed: the horizon changes the step). Default 40. Range [10, 1000].
    pub grid_steps: usize,
    /// Grid steps of the minimum-time search (a coarser grid: the search's solves are many,
    /// the final plan is on `grid_steps`). Default 20. Range [10, 1000].
    pub search_grid_steps: usize,
    /// Bound on every swing angle during the motion (rad). Default 0.2. Range (0, 0.6].
    pub swing_max_rad: f64,
    /// Margin of the QP's tension rows inside `[T_min, T_max]` (N). Default 0.05. Range [0, 100].
    pub tension_margin_n: f64,
    /// Nonlinear check: largest free-swing amplitude at the end, swing-free mode (m). Default 2e-4. Range (0, 0.1].
    pub residual_tol_m: f64,
    /// Robust mode: relative pendulum-length error covered (±). Default 0.15. Range [0, 0.5].
    pub robust_length_fraction: f64,
    /// Robust mode: relative load-mass error covered by the tension rows (±). Default 0.2. Range [0, 0.9].
    pub robust_mass_fraction: f64,
    /// Robust mode: bound on the residual amplitude of the off-nominal models (m). Default 0.003. Range (0, 0.1].
    pub robust_residual_m: f64,
    /// Resolution of the minimum-time search (s). Default 0.01. Range [1e-4, 1].
    pub time_tol_s: f64,
    /// Most SCP iterations at one horizon. Default 8. Range [1, 100].
    pub max_scp_iterations: usize,
}

impl Default for PlannerParams {
    fn default() -> Self {
        Self {
            grid_steps: 40,
            search_grid_steps: 20,
            swing_max_rad: 0.2,
            tension_margin_n: 0.05,
            residual_tol_m: 2e-4,
            robust_length_fraction: 0.15,
            robust_mass_fraction: 0.2,
            robust_residual_m: 0.003,
            time_tol_s: 0.01,
            max_scp_iterations: 8,
        }
    }
}

impl PlannerParams {
    /// Checks every parameter against its range.
    pub fn validate(&self) -> Result<(), PlannerError> {
        let check = |name: &'static str, v: f64, lo: f64, lo_incl: bool, hi: f64| {
            let ok = v.is_finite() && (if lo_incl { v >= lo } else { v > lo }) && v <= hi;
            if ok {
                Ok(())
            } else {
                Err(PlannerError::Parameter {
                    name,
                    value: v,
                    allowed: format!("{}{lo}, {hi}]", if lo_incl { "[" } else { "(" }),
                })
            }
        };
        check("grid_steps", self.grid_steps as f64, 10.0, true, 1000.0)?;
        check("search_grid_steps", self.search_grid_steps as f64, 10.0, true, 1000.0)?;
        check("swing_max_rad", self.swing_max_rad, 0.0, false, 0.6)?;
        check("tension_margin_n", self.tension_margin_n, 0.0, true, 100.0)?;
        check("residual_tol_m", self.residual_tol_m, 0.0, false, 0.1)?;
        check("robust_length_fraction", self.robust_length_fraction, 0.0, true, 0.5)?;
        check("robust_mass_fraction", self.robust_mass_fraction, 0.0, true, 0.9)?;
        check("robust_residual_m", self.robust_residual_m, 0.0, false, 0.1)?;
        check("time_tol_s", self.time_tol_s, 1e-4, true, 1.0)?;
        check("max_scp_iterations", self.max_scp_iterations as f64, 1.0, true, 100.0)?;
        Ok(())
    }
}
