//! `cbrc-estimator`: the estimator process (in the `cbrc` crate next to the supervisor;
//! the filter is `cbrc_estimator`, the same code that `cbrc eval` and replays run).
//! Subscribes `hal/steps` (step counts and the commanded drum state, the filter's input)
//! and `hal/tension` (load-cell samples, applied by their sample time; late ones are
//! re-processed by the filter), publishes `estimator/state` after every step message.
//! A new HAL (its sequence numbers restart) re-initializes the filter.

use anyhow::{anyhow, Result};
use cbrc_estimator::filter::Estimator;
use cbrc_estimator::model::{Command, EstimatorParams};
use cbrc_model::plant::PlantParams;
use cbrc_shm_schema::{topic, EstimatorState, HalSteps, HalTension, ESTIMATOR_STATES};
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

fn message(e: &cbrc_estimator::filter::StateEstimate, seq: u64, outliers: u64) -> EstimatorState {
    let mut cov = [0.0; ESTIMATOR_STATES];
    for (c, s) in cov.iter_mut().zip(e.sigma.iter()) {
        *c = s * s;
    }
    let f = &e.flags;
    let mut flags = 0u64;
    for i in 0..2 {
        flags |= (f.step_loss_suspected[i] as u64) << i;
        flags |= (f.step_loss[i] as u64) << (2 + i);
    }
    for (i, &m) in f.cell_missing.iter().enumerate() {
        flags |= (m as u64) << (4 + i);
    }
    flags |= (f.open_loop as u64) << 12;
    flags |= (f.out_of_range as u64) << 13;
    EstimatorState {
        t_ns: e.t_ns,
        seq,
        alpha_rad: e.alpha_rad,
        dalpha_rad_s: e.alpha_rate_rad_s,
        load_pos_m: [e.load_pos_m[0], e.load_pos_m[1]],
        load_vel_m_s: [e.load_vel_m_s[0], e.load_vel_m_s[1]],
        frame_pos_m: [e.frame_pos_m[0], e.frame_pos_m[1]],
        frame_vel_m_s: [e.frame_vel_m_s[0], e.frame_vel_m_s[1]],
        swing_rad: e.swing_rad,
        swing_rate_rad_s: e.swing_rate_rad_s,
        step_loss_steps: e.step_offset_steps,
        load_mass_kg: e.load_mass_kg,
        cov_diag: cov,
        flags,
        outliers,
    }
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("cbrc-estimator: error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run() -> Result<()> {
    let args = Args::parse();
    let terminating = cbrc_ipc::install_termination_flag();
    let cfg = config_file::load(args.config.as_deref())?;
    let plant = PlantParams::from_config(&cfg)?;
    let params = EstimatorParams::from_plant(&plant).map_err(|e| anyhow!("estimator parameters: {e}"))?;
    let instance = cbrc_ipc::instance(args.instance.as_deref())?;
    let node = cbrc_ipc::node("cbrc-estimator")?;
    let sub_steps = cbrc_ipc::subscriber::<HalSteps>(&node, &instance, topic::HAL_STEPS)?;
    let sub_tension = cbrc_ipc::subscriber::<HalTension>(&node, &instance, topic::HAL_TENSION)?;
    let pub_state = cbrc_ipc::publisher::<EstimatorState>(&node, &instance, topic::ESTIMATOR_STATE)?;
    eprintln!("cbrc-estimator: instance {instance}, ready");

    let mut est: Option<Estimator> = None;
    let mut last_seq = 0u64;
    let mut seq = 0u64;
    while !terminating() {
        let mut idle = true;
        // Tension samples first: they are older than the step message that announced them.
        while let Ok(Some(t)) = sub_tension.receive() {
            idle = false;
            if let Some(e) = est.as_mut() {
                let _ = e.tension(t.sample_t_ns, t.cell_index as usize, t.tension_n);
            }
        }
        while let Ok(Some(s)) = sub_steps.receive() {
            idle = false;
            if est.is_none() || s.seq <= last_seq {
                est = Some(Estimator::new(params.clone(), s.t_ns, s.steps).map_err(|e| anyhow!("estimator: {e}"))?);
            }
            last_seq = s.seq;
            let e = est.as_mut().expect("created above");
            let cmd = Command {
                alpha_rad: s.commanded_alpha_rad,
                rate_rad_s: s.commanded_dalpha_rad_s,
                accel_rad_s2: s.commanded_ddalpha_rad_s2,
            };
            if e.step(s.t_ns, s.steps, cmd).is_ok() {
                seq += 1;
                let c = e.counters();
                let _ = pub_state.send_copy(message(&e.estimate(), seq, c.samples_gated + c.samples_invalid));
            }
        }
        if idle {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    eprintln!("cbrc-estimator: exiting");
    Ok(())
}
