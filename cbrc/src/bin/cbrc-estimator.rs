//! `cbrc-estimator`: the estimator process (in the `cbrc` crate next to the supervisor;
//! the filter is `cbrc_estimator`, the same code that `cbrc eval` and replays run).
//! Subscribes `hal/steps` (step counts and the commanded drum state, the filter's input)
//! and `hal/tension` (load-cell samples, applied by their sample time; late ones are
//! re-processed by the filter), publishes `estimator/state` after every step message.
//! A new HAL (its sequence numbers restart) re-initializes the filter, and so does a step
//! message more than `MAX_GAP_S` after the last (a stalled HAL; said once per gap on stderr,
//! through the non-blocking `cbrc_ipc::say!`). The message handling
//! is `cbrc_estimator::stream::StreamEstimator`, which `cbrc replay` runs too.

use anyhow::{anyhow, Result};
use cbrc_estimator::filter::MAX_GAP_S;
use cbrc_estimator::model::EstimatorParams;
use cbrc_estimator::stream::StreamEstimator;
use cbrc_ipc::say;
use cbrc_model::plant::PlantParams;
use cbrc_shm_schema::{topic, EstimatorState, HalSteps, HalTension};
use clap::Parser;

#[path = "../config_file.rs"]
mod config_file;
use std::path::PathBuf;
use std::time::Duration;

/// The cbrc estimator process.
#[derive(Debug, Parser)]
#[command(name = "cbrc-estimator", version)]
struct Args {
    /// Instance name; default $CBRC_INSTANCE or crane0.
    #[arg(long)]
    instance: Option<String>,
    /// Crane configuration (TOML); default: the embedded prototype.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    // Its lines go through a logger thread: a stderr nobody reads does not stop the process.
    cbrc_ipc::stderr_log::with_logger("cbrc-estimator", || match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            say!("cbrc-estimator: error: {e:#}");
            std::process::ExitCode::from(2)
        }
    })
}

fn run() -> Result<()> {
    let args = Args::parse();
    let terminating = cbrc_ipc::install_termination_flag();
    let cfg = config_file::load(args.config.as_deref())?;
    let plant = PlantParams::from_config(&cfg)?;
    let params = EstimatorParams::from_plant(&plant).map_err(|e| anyhow!("estimator parameters: {e}"))?;
    let instance = cbrc_ipc::instance(args.instance.as_deref())?;
    let node = cbrc_ipc::node("cbrc-estimator")?;
    // The filter starts at a step message, and every sample stamped after it must reach this
    // process (the log has them all, and a replay would otherwise differ from the first
    // estimates on: seen under load, 3 of 4565 estimates identical). The HAL publishes a
    // cycle's samples before its step message, and a subscriber without history receives only
    // what was sent after it existed: so the tension subscriber comes first, and every step
    // message received, and every sample stamped after it, was sent after it existed.
    let sub_tension = cbrc_ipc::live_subscriber::<HalTension>(&node, &instance, topic::HAL_TENSION)?;
    let sub_steps = cbrc_ipc::live_subscriber::<HalSteps>(&node, &instance, topic::HAL_STEPS)?;
    let pub_state = cbrc_ipc::publisher::<EstimatorState>(&node, &instance, topic::ESTIMATOR_STATE)?;
    say!("cbrc-estimator: instance {instance}, ready");

    let mut est = StreamEstimator::new(params).map_err(|e| anyhow!("estimator: {e}"))?;
    let mut warned_unknown_cable = false;
    while !terminating() {
        let mut idle = true;
        // Every sample received is queued; each step message applies those of its cycle first
        // (see `cbrc_estimator::stream` for why this order is the same in a replay).
        while let Ok(Some(t)) = sub_tension.receive() {
            idle = false;
            est.on_tension(&t);
        }
        while let Ok(Some(s)) = sub_steps.receive() {
            idle = false;
            // Samples published before this step message are in the tension queue by now.
            while let Ok(Some(t)) = sub_tension.receive() {
                est.on_tension(&t);
            }
            let gap_resets = est.counters().gap_resets;
            let filter_t_ns = est.filter().map_or(0, |f| f.time_ns());
            if let Some(state) = est.on_steps(&s) {
                let _ = pub_state.send_copy(state);
            }
            // Once per gap: the HAL's step messages resumed too long after the last (it was
            // stopped or starved), and the filter started again there.
            let c = est.counters();
            if c.gap_resets > gap_resets {
                say!(
                    "cbrc-estimator: hal/steps resumed {} ms after the last (the filter integrates at most {} ms): \
                     estimate re-initialised at counts {},{} and the commanded rates, swing unresolved until the \
                     tensions resolve it ({} gap reset(s) so far)",
                    s.t_ns.saturating_sub(filter_t_ns) / 1_000_000,
                    (MAX_GAP_S * 1e3) as u64,
                    s.steps[0],
                    s.steps[1],
                    c.gap_resets
                );
            }
            // Once: a HAL configured with other load cells than this estimator (the samples
            // are counted in the states' outliers, not fed).
            if !warned_unknown_cable && est.counters().samples_unknown_cable > 0 {
                warned_unknown_cable = true;
                say!(
                    "cbrc-estimator: warning: hal/tension samples of a cable without a load cell in this \
                     estimator's configuration are not used: give the HAL and the estimator the same --config"
                );
            }
        }
        if idle {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    say!("cbrc-estimator: exiting");
    Ok(())
}
