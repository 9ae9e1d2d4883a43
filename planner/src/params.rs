//! Planner parameters and plan modes.

use crate::error::PlannerError;
use cbrc_model::num::Num;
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
    /// Grid steps of the minimum-time search's coarse stage (a coarser grid: its solves are
    /// many; its last two or three trials and the final plan are on `grid_steps`). Default 20.
    /// Range [10, 1000].
    pub search_grid_steps: usize,
    /// Bound on every swing angle during the motion (rad). Default 0.2. Range (0, 0.6].
    pub swing_max_rad: f64,
    /// Margin of the QP's tension rows inside `[T_min, T_max]` (N). Default 0.05. Range [0, 100].
    pub tension_margin_n: f64,
    /// Scale of the motor steps' tension ripple kept above `tension_min_n` on every cable
    /// (dimensionless: 1 keeps the modelled ringing of one step, `EA/L0 · |du/dα| · Δα`, above it;
    /// 0 plans the smooth tensions only and lets a step slacken a nearly slack cable; above 0,
    /// moves from rest also avoid turning an axis back: never in robust mode, where possible at
    /// the minimum time in swing-free mode). Default 0
    /// (off: 1 shrinks the prototype's x range to about [−0.25, 0.20] m and lengthens the
    /// moves near the span ends; see the README's planning section). Range [0, 3].
    pub step_ripple_factor: f64,
    /// Nonlinear check: largest free-swing amplitude at the end, swing-free mode (m). Default 2e-4. Range (0, 0.1].
    pub residual_tol_m: f64,
    /// Robust mode: relative pendulum-length error covered (±). Default 0.15. Range [0, 0.5].
    pub robust_length_fraction: f64,
    /// Robust mode: relative load-mass error covered by the tension rows (±). Default 0.2. Range [0, 0.9].
    pub robust_mass_fraction: f64,
    /// Robust mode: bound on the residual amplitude of the off-nominal models (m). Default 0.003. Range (0, 0.1].
    pub robust_residual_m: f64,
    /// Resolution of the minimum-time search's coarse stage, at least (s; it also narrows to
    /// 1.5 % of the horizon). Default 0.01. Range [1e-4, 1].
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
            step_ripple_factor: 0.0,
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
    /// The `[planner]` table of a configuration over the defaults: unknown keys and wrong
    /// types are refused naming the key (and the known keys), every value is validated.
    pub fn from_config(cfg: &cbrc_model::config::CraneConfig) -> Result<Self, PlannerError> {
        Self::from_table(&cfg.planner)
    }

    /// A `[planner]` table over the defaults (see [`PlannerParams::from_config`]).
    pub fn from_table(table: &toml::Table) -> Result<Self, PlannerError> {
        let p: PlannerParams = toml::Value::Table(table.clone()).try_into().map_err(|e: toml::de::Error| {
            let first = e.message().lines().next().unwrap_or("invalid table");
            // serde's unknown-field message lists the keys itself.
            if first.contains("expected one of") {
                PlannerError::Config(format!("[planner]: {first}"))
            } else {
                PlannerError::Config(format!("[planner]: {first}; the keys are {}", Self::NAMES.join(", ")))
            }
        })?;
        p.validate()?;
        Ok(p)
    }

    /// The parameter names (the `[planner]` keys), in declaration order.
    pub const NAMES: [&'static str; 11] = [
        "grid_steps",
        "search_grid_steps",
        "swing_max_rad",
        "tension_margin_n",
        "step_ripple_factor",
        "residual_tol_m",
        "robust_length_fraction",
        "robust_mass_fraction",
        "robust_residual_m",
        "time_tol_s",
        "max_scp_iterations",
    ];

    /// Whether a parameter is a whole number.
    pub fn is_integer(name: &str) -> bool {
        matches!(name, "grid_steps" | "search_grid_steps" | "max_scp_iterations")
    }

    /// The value of a parameter by name (integers as `f64`).
    pub fn get(&self, name: &str) -> Option<f64> {
        Some(match name {
            "grid_steps" => self.grid_steps as f64,
            "search_grid_steps" => self.search_grid_steps as f64,
            "swing_max_rad" => self.swing_max_rad,
            "tension_margin_n" => self.tension_margin_n,
            "step_ripple_factor" => self.step_ripple_factor,
            "residual_tol_m" => self.residual_tol_m,
            "robust_length_fraction" => self.robust_length_fraction,
            "robust_mass_fraction" => self.robust_mass_fraction,
            "robust_residual_m" => self.robust_residual_m,
            "time_tol_s" => self.time_tol_s,
            "max_scp_iterations" => self.max_scp_iterations as f64,
            _ => return None,
        })
    }

    /// Sets a parameter by name (not validated: call [`PlannerParams::validate`]); an
    /// integer parameter must be given a whole, non-negative value.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), PlannerError> {
        let whole = |v: f64| -> Result<usize, PlannerError> {
            // Too large to be a count (1e30 read back as 2^64 once cast): out of range, said
            // with the value given. Other values are checked by `validate`.
            if let Some(allowed) =
                Self::range(name).filter(|r| v.is_finite() && v > r.2 && v >= 9.0e15).and(Self::allowed(name))
            {
                let name = Self::NAMES.iter().copied().find(|n| *n == name).unwrap_or("parameter");
                return Err(PlannerError::Parameter { name, value: v, allowed });
            }
            if v.is_finite() && v >= 0.0 && v.fract() == 0.0 {
                Ok(v as usize)
            } else {
                Err(PlannerError::Config(format!("{name} = {} is not allowed: {name} is a whole number", Num(v))))
            }
        };
        match name {
            "grid_steps" => self.grid_steps = whole(value)?,
            "search_grid_steps" => self.search_grid_steps = whole(value)?,
            "swing_max_rad" => self.swing_max_rad = value,
            "tension_margin_n" => self.tension_margin_n = value,
            "step_ripple_factor" => self.step_ripple_factor = value,
            "residual_tol_m" => self.residual_tol_m = value,
            "robust_length_fraction" => self.robust_length_fraction = value,
            "robust_mass_fraction" => self.robust_mass_fraction = value,
            "robust_residual_m" => self.robust_residual_m = value,
            "time_tol_s" => self.time_tol_s = value,
            "max_scp_iterations" => self.max_scp_iterations = whole(value)?,
            _ => {
                return Err(PlannerError::Config(format!(
                    "unknown planner parameter {name:?}: the parameters are {}",
                    Self::NAMES.join(", ")
                )))
            }
        }
        Ok(())
    }

    /// The allowed range `(lo, lo_inclusive, hi)` of a parameter (the one table
    /// [`PlannerParams::validate`] checks against).
    pub fn range(name: &str) -> Option<(f64, bool, f64)> {
        Some(match name {
            "grid_steps" | "search_grid_steps" => (10.0, true, 1000.0),
            "swing_max_rad" => (0.0, false, 0.6),
            "tension_margin_n" => (0.0, true, 100.0),
            "step_ripple_factor" => (0.0, true, 3.0),
            "residual_tol_m" => (0.0, false, 0.1),
            "robust_length_fraction" => (0.0, true, 0.5),
            "robust_mass_fraction" => (0.0, true, 0.9),
            "robust_residual_m" => (0.0, false, 0.1),
            "time_tol_s" => (1e-4, true, 1.0),
            "max_scp_iterations" => (1.0, true, 100.0),
            _ => return None,
        })
    }

    /// The allowed range of a parameter as shown to people, e.g. `[10, 1000]` or `(0, 0.6]`
    /// ([`PlannerParams::range`], its ends formatted by [`Num`]).
    pub fn allowed(name: &str) -> Option<String> {
        Self::range(name).map(|(lo, incl, hi)| format!("{}{}, {}]", if incl { "[" } else { "(" }, Num(lo), Num(hi)))
    }

    /// A 64-bit FNV-1a hash of the parameter values (their bit patterns, in [`PlannerParams::NAMES`]
    /// order): the same parameters give the same revision in every process.
    pub fn revision(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for name in Self::NAMES {
            for b in self.get(name).unwrap_or(f64::NAN).to_bits().to_le_bytes() {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
        h
    }

    /// Checks every parameter against its range.
    pub fn validate(&self) -> Result<(), PlannerError> {
        for name in Self::NAMES {
            let (lo, lo_incl, hi) = Self::range(name).unwrap_or((f64::NAN, true, f64::NAN));
            let v = self.get(name).unwrap_or(f64::NAN);
            let ok = v.is_finite() && (if lo_incl { v >= lo } else { v > lo }) && v <= hi;
            if !ok {
                return Err(PlannerError::Parameter {
                    name,
                    value: v,
                    allowed: Self::allowed(name).unwrap_or_default(),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_huge_whole_number_is_out_of_range_as_given() {
        let e = PlannerParams::default().set("grid_steps", 1e30).unwrap_err().to_string();
        assert_eq!(e, "planner parameter grid_steps = 1e30 is out of range: [10, 1000]");
    }

    #[test]
    fn names_get_set_and_ranges_agree() {
        let mut fields = serde_names();
        fields.sort();
        let mut names = PlannerParams::NAMES.map(String::from).to_vec();
        names.sort();
        assert_eq!(fields, names, "NAMES lists every field");
        for name in PlannerParams::NAMES {
            let (lo, incl, hi) = PlannerParams::range(name).unwrap();
            let mut p = PlannerParams::default();
            assert!(p.get(name).is_some());
            p.set(name, hi).unwrap();
            assert_eq!(p.get(name), Some(hi));
            p.validate().unwrap();
            p.set(name, (2.0 * hi).ceil()).unwrap();
            let e = p.validate().unwrap_err().to_string();
            assert!(e.contains(name) && e.contains(&format!("{hi}]")), "{e}");
            if !incl {
                p.set(name, lo).unwrap();
                assert!(p.validate().is_err(), "{name} = {lo} is outside its open range");
            }
        }
        let mut p = PlannerParams::default();
        assert!(p.set("grid_steps", 40.5).unwrap_err().to_string().contains("whole number"));
        assert!(p.set("nope", 1.0).unwrap_err().to_string().contains("swing_max_rad"));
    }

    fn serde_names() -> Vec<String> {
        let t = toml::Value::try_from(PlannerParams::default()).unwrap();
        t.as_table().unwrap().keys().cloned().collect()
    }

    #[test]
    fn table_over_defaults_refuses_unknown_keys_and_bad_values() {
        let t: toml::Table = toml::from_str("swing_max_rad = 0.1\ngrid_steps = 30").unwrap();
        let p = PlannerParams::from_table(&t).unwrap();
        assert_eq!((p.swing_max_rad, p.grid_steps, p.time_tol_s), (0.1, 30, 0.01));
        let t: toml::Table = toml::from_str("swing_max = 0.1").unwrap();
        let e = PlannerParams::from_table(&t).unwrap_err().to_string();
        assert!(e.contains("swing_max") && e.contains("swing_max_rad"), "{e}");
        assert_eq!(e.matches("swing_max_rad").count(), 1, "the keys are listed once: {e}");
        let t: toml::Table = toml::from_str("swing_max_rad = 0.9").unwrap();
        let e = PlannerParams::from_table(&t).unwrap_err().to_string();
        assert!(e.contains("swing_max_rad") && e.contains("(0, 0.6]"), "{e}");
    }

    #[test]
    fn revision_changes_with_any_value() {
        let a = PlannerParams::default();
        let mut b = a.clone();
        assert_eq!(a.revision(), b.revision());
        b.tension_margin_n += 1e-9;
        assert_ne!(a.revision(), b.revision());
    }
}
