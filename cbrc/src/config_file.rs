//! Loading the crane configuration named on a command line: the one place the `cbrc`
//! binary and the process binaries of this crate read a configuration file (`model`
//! itself does no I/O). A file that cannot be read is an input error naming its path.
//!
//! At most 16 MiB are read ([`cbrc_ipc::read_config_text`], which every process uses): a larger
//! input, or one that never ends (`/dev/zero`), is refused naming the file and the cap, after
//! reading no more than that. Any readable file is taken, pipes too (`--config /dev/stdin`).
//!
//! The optional tables that `model` keeps unparsed (`[planner]`, the fields of
//! [`cbrc_planner::params::PlannerParams`]) are checked here too, so every command that takes
//! `--config` refuses an unknown key or a value out of range with the same message, naming
//! the file, the key, the value and what is allowed — not only the commands that plan.

use anyhow::{bail, Result};
use cbrc_model::config::CraneConfig;
use cbrc_model::num::Num;
use cbrc_planner::error::PlannerError;
use cbrc_planner::params::PlannerParams;
use std::path::Path;

/// The configuration at `path`, or the embedded prototype when there is none.
pub fn load(path: Option<&Path>) -> Result<CraneConfig> {
    match path {
        None => Ok(CraneConfig::prototype()),
        Some(p) => {
            let text = read_text(p)?;
            let source = p.display().to_string();
            let cfg = CraneConfig::from_toml(&text, &source)?;
            check_tables(&cfg, &source)?;
            Ok(cfg)
        }
    }
}

/// The text of the configuration file `p`: at most 16 MiB, UTF-8
/// ([`cbrc_ipc::read_config_text`]). Every failure is an input error naming the file.
pub fn read_text(p: &Path) -> Result<String> {
    Ok(cbrc_ipc::read_config_text(p)?)
}

/// Checks the optional tables of a configuration read from `source` (a file name for the
/// messages): every `[planner]` key is a planner parameter of the right type whose value lies
/// in its range.
pub fn check_tables(cfg: &CraneConfig, source: &str) -> Result<()> {
    let names = || PlannerParams::NAMES.join(", ");
    for (key, value) in &cfg.planner {
        if !PlannerParams::NAMES.contains(&key.as_str()) {
            bail!("{source}: unknown key planner.{key}: allowed {}", names());
        }
        let ok = match value {
            toml::Value::Integer(i) => !PlannerParams::is_integer(key) || *i >= 0,
            toml::Value::Float(_) => !PlannerParams::is_integer(key),
            _ => false,
        };
        if !ok {
            let kind = if PlannerParams::is_integer(key) { "a whole number" } else { "a number" };
            let allowed = PlannerParams::allowed(key).map_or(String::new(), |a| format!(" in {a}"));
            // A float as people read it (TOML would print 1e300 with all its digits).
            let value = match value {
                toml::Value::Float(f) => Num(*f).to_string(),
                v => v.to_string(),
            };
            bail!("{source}: planner.{key} = {value} is not allowed: {key} is {kind}{allowed}");
        }
    }
    match PlannerParams::from_table(&cfg.planner) {
        Ok(_) => Ok(()),
        Err(PlannerError::Parameter { name, value, allowed }) => {
            bail!("{source}: planner.{name} = {} is out of range: allowed {allowed}", Num(value))
        }
        Err(e) => bail!("{source}: [planner]: {e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_planner(table: &str) -> CraneConfig {
        let mut cfg = CraneConfig::prototype();
        cfg.planner = toml::from_str(table).unwrap();
        cfg
    }

    #[test]
    fn the_planner_table_is_checked_naming_file_key_value_and_range() {
        check_tables(&CraneConfig::prototype(), "c.toml").unwrap();
        check_tables(&with_planner("grid_steps = 30\nswing_max_rad = 0.1\ntension_margin_n = 1"), "c.toml").unwrap();
        let e = check_tables(&with_planner("grid_steps = 5"), "c.toml").unwrap_err().to_string();
        assert_eq!(e, "c.toml: planner.grid_steps = 5 is out of range: allowed [10, 1000]");
        let e = check_tables(&with_planner("swing_max_rad = 0.0"), "c.toml").unwrap_err().to_string();
        assert_eq!(e, "c.toml: planner.swing_max_rad = 0 is out of range: allowed (0, 0.6]");
        let e = check_tables(&with_planner("grid_stepz = 40"), "c.toml").unwrap_err().to_string();
        assert!(e.starts_with("c.toml: unknown key planner.grid_stepz: allowed grid_steps, search_grid_steps"), "{e}");
        assert_eq!(e.matches("search_grid_steps").count(), 1, "the keys listed once: {e}");
        let e = check_tables(&with_planner("grid_steps = 40.5"), "c.toml").unwrap_err().to_string();
        assert_eq!(e, "c.toml: planner.grid_steps = 40.5 is not allowed: grid_steps is a whole number in [10, 1000]");
        let e = check_tables(&with_planner("grid_steps = -3"), "c.toml").unwrap_err().to_string();
        assert!(e.contains("planner.grid_steps = -3 is not allowed"), "{e}");
        let e = check_tables(&with_planner("time_tol_s = \"fast\""), "c.toml").unwrap_err().to_string();
        assert!(
            e.contains("planner.time_tol_s = \"fast\" is not allowed: time_tol_s is a number in [0.0001, 1]"),
            "{e}"
        );
        let e = check_tables(&with_planner("time_tol_s = 1e300"), "c.toml").unwrap_err().to_string();
        assert_eq!(e, "c.toml: planner.time_tol_s = 1e300 is out of range: allowed [0.0001, 1]");
        let e = check_tables(&with_planner("grid_steps = 1e300"), "c.toml").unwrap_err().to_string();
        assert_eq!(e, "c.toml: planner.grid_steps = 1e300 is not allowed: grid_steps is a whole number in [10, 1000]");
        let e = check_tables(&with_planner("time_tol_s = nan"), "c.toml").unwrap_err().to_string();
        assert!(e.contains("planner.time_tol_s = NaN is out of range"), "{e}");
    }
}
