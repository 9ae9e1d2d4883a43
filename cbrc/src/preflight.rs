//! What `cbrc up` checks before it starts a process: that each process of the stack can be
//! built from the configuration. A configuration can be valid as a crane (`CraneConfig`'s
//! ranges) and still be one a part cannot run: the simulator models one stepper type and one
//! cable stiffness, the estimator takes at most two load cells, the planner needs its tables.
//! Without this check the supervisor would start such a process, see it exit with its error,
//! and restart it with backoff for as long as it runs.

use anyhow::{anyhow, Result};
use cbrc_estimator::model::EstimatorParams;
use cbrc_model::config::CraneConfig;
use cbrc_model::plant::PlantParams;
use cbrc_planner::{Planner, PlannerParams};

/// Builds what `cbrc-hal` (sim backend; the emulated MCU's crane too), `cbrc-estimator` and
/// `cbrc-planner` build from `cfg`, and returns the first refusal, naming the process.
pub fn check_stack_config(cfg: &CraneConfig) -> Result<()> {
    let plant = PlantParams::from_config(cfg)
        .map_err(|e| anyhow!("the configuration cannot be run by the simulated crane (cbrc-hal's sim backend): {e}"))?;
    EstimatorParams::from_plant(&plant)
        .and_then(cbrc_estimator::model::Physics::new)
        .map_err(|e| anyhow!("the configuration cannot be run by cbrc-estimator: {e}"))?;
    let params = PlannerParams::from_config(cfg).map_err(|e| anyhow!("cbrc-planner: {e}"))?;
    Planner::new(cfg, params).map_err(|e| anyhow!("the configuration cannot be run by cbrc-planner: {e}"))?;
    Ok(())
}
