//! The sim backend: the HAL drives `cbrc_model::plant` instead of motors, and reads
//! its step counts and load cells as it would read the MCU and the OpenScale board.
//! It also exposes the simulator's truth for `sim/truth`.

use cbrc_model::config::CraneConfig;
use cbrc_model::hmcm::ArcModel;
use cbrc_model::plant::{command_range, Axis, LoadCellSample, Plant, PlantError, PlantParams, Start, Truth};
use cbrc_shm_schema::{HalTension, SimTruth};

/// The simulated crane behind the HAL.
pub struct SimBackend {
    plant: Plant,
    dt_s: f64,
}

impl SimBackend {
    /// A plant from the configuration, at rest at `start_m = [x, y]` (crane frame, m),
    /// stepped every `dt_s`, with noise seeded by `seed`.
    pub fn new(cfg: &CraneConfig, start_m: [f64; 2], dt_s: f64, seed: u64) -> Result<Self, PlantError> {
        Self::with_params(&PlantParams::from_config(cfg)?, start_m, dt_s, seed)
    }

    /// As [`SimBackend::new`] with the plant's parameters given (a plant that differs from
    /// the configuration, e.g. with other pendulum lengths, for lockstep evaluations).
    pub fn with_params(params: &PlantParams, start_m: [f64; 2], dt_s: f64, seed: u64) -> Result<Self, PlantError> {
        let steps = Self::start(params, start_m)?;
        let plant = Plant::new(params, seed, Start::at_rest(steps))?;
        Ok(Self { plant, dt_s })
    }

    /// A plant from the configuration, at rest at the step counts `steps` (a HAL restarted
    /// where the previous one left the simulated crane, `--last-steps`). Counts outside the
    /// plant's accepted range are refused.
    pub fn at_steps(cfg: &CraneConfig, steps: [i64; 2], dt_s: f64, seed: u64) -> Result<Self, PlantError> {
        let params = PlantParams::from_config(cfg)?;
        for axis in Axis::BOTH {
            let (lo, hi) = command_range(&params, axis)?.steps;
            let v = steps[axis as usize];
            if !(lo..=hi).contains(&v) {
                return Err(PlantError::InvalidParam {
                    field: format!("start steps {}", axis.name()),
                    value: v.to_string(),
                    allowed: format!("[{lo}, {hi}] (the plant's range)"),
                });
            }
        }
        let plant = Plant::new(&params, seed, Start::at_rest(steps))?;
        Ok(Self { plant, dt_s })
    }

    /// The simulated crane (its truth, rest position, tension extrema).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The simulated crane, mutable (to reset its tension extrema).
    pub fn plant_mut(&mut self) -> &mut Plant {
        &mut self.plant
    }

    /// The absolute step positions `[x, y]` of the crane at `start_m` (as the sim backend starts).
    pub fn start_steps(cfg: &CraneConfig, start_m: [f64; 2]) -> Result<[i64; 2], PlantError> {
        Self::start(&PlantParams::from_config(cfg)?, start_m)
    }

    fn start(params: &PlantParams, start_m: [f64; 2]) -> Result<[i64; 2], PlantError> {
        let mut steps = [0i64; 2];
        for axis in Axis::BOTH {
            let alpha = params
                .hmcm(axis)
                .inverse_kinematics(start_m[axis as usize], ArcModel::Exact)
                .map_err(|e| PlantError::InvalidParam {
                    field: format!("start.{}", axis.name()),
                    value: start_m[axis as usize].to_string(),
                    allowed: e.to_string(),
                })?
                .v;
            steps[axis as usize] = params.steps_from_alpha(axis, alpha);
        }
        Ok(steps)
    }

    /// Executed step positions `[x, y]` (motor steps).
    pub fn steps(&self) -> [i64; 2] {
        self.plant.step_counts()
    }

    /// Simulated time (ns).
    pub fn time_ns(&self) -> u64 {
        self.plant.time_ns()
    }

    /// One control period of `dt_s` (the time since the previous one: the simulated crane
    /// keeps pace with the HAL's clock, so a late cycle is a longer step, not a burst of
    /// steps in one nominal period) towards `targets`. A target outside the simulator's span is
    /// an error (the HAL faults `OUTSIDE_WORKSPACE`): clamping it would report a move done that
    /// the crane did not make.
    pub fn step(&mut self, dt_s: f64, targets: [i64; 2]) -> Result<(), PlantError> {
        self.plant.step(dt_s.clamp(0.2 * self.dt_s, 0.05), targets)
    }

    /// The load-cell samples completed in the last period.
    pub fn samples(&self) -> &[LoadCellSample] {
        self.plant.load_cell_samples()
    }

    /// A load-cell sample as the `hal/tension` message, taken at `sample_t_ns` on the HAL's clock.
    pub fn tension_msg(s: &LoadCellSample, t_ns: u64, seq: u64, sample_t_ns: u64) -> HalTension {
        HalTension {
            t_ns,
            seq,
            sample_t_ns,
            cell_index: s.cell as u64,
            cable_code: cbrc_shm_schema::cable_code(s.cable.module, s.cable.cable),
            tension_n: s.value_n,
            raw: s.raw_counts as f64,
        }
    }

    /// The simulator's truth as the `sim/truth` message.
    pub fn truth_msg(&self, t_ns: u64, seq: u64) -> SimTruth {
        Self::truth_message(&self.plant.truth(), t_ns, seq)
    }

    /// The `sim/truth` message of a plant truth `tr` (also for logs made from lockstep runs).
    pub fn truth_message(tr: &Truth, t_ns: u64, seq: u64) -> SimTruth {
        let slack_mask = tr.slack.iter().enumerate().fold(0u64, |m, (i, &s)| if s { m | (1 << i) } else { m });
        SimTruth {
            t_ns,
            seq,
            alpha_rad: tr.alpha_rad,
            omega_rad_s: tr.omega_rad_s,
            load_pos_m: tr.load_pos_m,
            load_vel_m_s: tr.load_vel_m_s,
            frame_pos_m: tr.frame_pos_m,
            swing_rad: [tr.frame_swing_rad, tr.load_swing_rad],
            swing_rate_rad_s: [tr.frame_swing_rate_rad_s, tr.load_swing_rate_rad_s],
            tensions_n: tr.tensions_n,
            lost_steps: tr.lost_steps,
            slack_mask,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plant_made_at_step_counts_is_where_they_say_and_counts_outside_its_range_are_refused() {
        let cfg = CraneConfig::prototype();
        let at = SimBackend::new(&cfg, [0.15, -0.1], 1e-3, 1).unwrap();
        let again = SimBackend::at_steps(&cfg, at.steps(), 1e-3, 1).unwrap();
        assert_eq!(again.steps(), at.steps());
        let e = match SimBackend::at_steps(&cfg, [i64::MAX / 4, 0], 1e-3, 1) {
            Ok(_) => panic!("counts outside the range accepted"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains("start steps x"), "{e}");
    }
}
