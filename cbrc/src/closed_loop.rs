//! Closed-loop lockstep evaluation of one planner parameter set on a move set: the plant
//! simulator behind the HAL's sim backend, the HAL's control logic, the estimator and the
//! planner library, stepped together in one thread at the control rate, faster than real
//! time, bit-for-bit deterministic for a seed.
//!
//! # One control period (1 ms), as the processes do it
//! 1. [`cbrc_hal::control::Controller::cycle`] interpolates the loaded trajectory (quintic
//!    Hermite between the planner's knots) into step targets.
//! 2. [`cbrc_hal::sim_backend::SimBackend::step`] steps the plant towards them.
//! 3. The period's load-cell samples go to [`Estimator::tension`], then the step counts and the
//!    commanded drum state to [`Estimator::step`] (the `hal/tension`, `hal/steps` order).
//!
//! # One move
//! With the HAL idle, the planner plans from the HAL's commanded drum angles and the
//! estimator's swing, kept only where significant ([`crate::plan_link::significant_swing_of`],
//! the planner process's rule); the plan becomes a `planner/trajectory` message
//! ([`crate::plan_link::to_message`]) that the controller loads at the next cycle. Planning
//! takes no simulated time (the process plans for a start a few tens of ms ahead and
//! propagates the swing to it; here the start is the next cycle). The move is executed until
//! the HAL is idle, then the crane is observed for [`RESIDUAL_WINDOW_S`] before the next move,
//! so a swing left behind is what the next plan starts from. A move whose `from` is not where
//! the crane is gets a positioning move first (planned the same way, not scored).
//!
//! # Scores per move (the plant's truth)
//! - `duration_s`: from the plan's start to the HAL's `Idle`.
//! - `residual_swing_m`: [`cbrc_model::plant::residual_swing_m`] over the observation window,
//!   about the plant's rest position (the definition of `cbrc sim` and `plant_eval`).
//! - `peak_tension_n`, `min_tension_n`: extrema of the six cable tensions over the move and
//!   its window; `min_tension_margin_n = min(T_min − T_min_limit, T_max_limit − T_max)` with
//!   the configuration's `[limits]` (negative: a cable left the allowed band).
//!
//! Not modelled here: the HAL process's fault supervision (slack, over-tension), the
//! planner's heartbeat and the lead time; a plan the planner refuses is a failed move.

use crate::plan_link::{significant_swing_of, to_message};
use anyhow::{anyhow, Result};
use cbrc_estimator::filter::Estimator;
use cbrc_estimator::model::{Command, EstimatorParams};
use cbrc_hal::control::Controller;
use cbrc_hal::lifecycle::Event;
use cbrc_hal::sim_backend::SimBackend;
use cbrc_model::config::{Axis, CraneConfig, PerAxis};
use cbrc_model::plant::{residual_swing_m, PlantParams, RESIDUAL_WINDOW_S};
use cbrc_planner::plant_eval::with_length_scale;
use cbrc_planner::trajectory::AxisSample;
use cbrc_planner::{CraneState, PlanMode, PlanRequest, Planner, PlannerParams};
use cbrc_shm_schema::HalState;
use serde::Serialize;

use crate::moves::Move;

/// Control period of the lockstep loop (s): the HAL's default 1 kHz.
pub const CONTROL_DT_S: f64 = 1e-3;
/// Time at rest before the first move, for the estimator to settle (s).
pub const SETTLE_S: f64 = 1.0;
/// Longest a trajectory may take to finish beyond its planned duration (s) before the move
/// is counted as failed.
const OVERRUN_S: f64 = 2.0;

/// How to run a move set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopOptions {
    /// Plan mode of every move.
    pub mode: PlanMode,
    /// Seed of the plant's noise.
    pub seed: u64,
    /// The plant's pendulum lengths relative to the configuration (1: nominal); the planner
    /// and the estimator are not told.
    pub length_scale: f64,
}

impl Default for LoopOptions {
    fn default() -> Self {
        Self { mode: PlanMode::SwingFree, seed: 1, length_scale: 1.0 }
    }
}

/// The score of one move.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MoveScore {
    /// The move's name.
    pub name: String,
    /// Duration from the plan's start to the HAL's idle (s); NaN when not planned.
    pub duration_s: f64,
    /// Residual swing over the observation window (m).
    pub residual_swing_m: f64,
    /// Highest cable tension over the move and its window (N).
    pub peak_tension_n: f64,
    /// Lowest cable tension (N).
    pub min_tension_n: f64,
    /// `min(T_min − limit_min, limit_max − T_max)` (N).
    pub min_tension_margin_n: f64,
    /// Taut→slack transitions during the move and its window.
    pub slack_events: u64,
    /// Why the move failed (planner refusal, HAL refusal, overrun), if it did.
    pub error: Option<String>,
}

/// The scores of a whole set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SetScore {
    /// Per move.
    pub moves: Vec<MoveScore>,
    /// Mean duration of the moves that were executed (s).
    pub duration_s_mean: f64,
    /// Worst residual swing (m).
    pub residual_swing_m_max: f64,
    /// Highest tension (N).
    pub peak_tension_n: f64,
    /// Worst tension margin (N).
    pub min_tension_margin_n: f64,
    /// Moves that failed.
    pub failures: usize,
    /// Slack events over the set.
    pub slack_events: u64,
    /// Simulated time (s).
    pub simulated_s: f64,
}

impl SetScore {
    /// Summarizes move scores.
    pub fn of(moves: Vec<MoveScore>, simulated_s: f64) -> Self {
        let ok: Vec<&MoveScore> = moves.iter().filter(|m| m.error.is_none()).collect();
        let duration_s_mean =
            if ok.is_empty() { f64::NAN } else { ok.iter().map(|m| m.duration_s).sum::<f64>() / ok.len() as f64 };
        Self {
            duration_s_mean,
            residual_swing_m_max: moves.iter().map(|m| m.residual_swing_m).fold(0.0, f64::max),
            peak_tension_n: moves.iter().map(|m| m.peak_tension_n).fold(0.0, f64::max),
            min_tension_margin_n: moves.iter().map(|m| m.min_tension_margin_n).fold(f64::INFINITY, f64::min),
            failures: moves.len() - ok.len(),
            slack_events: moves.iter().map(|m| m.slack_events).sum(),
            simulated_s,
            moves,
        }
    }
}

/// The lockstep loop: plant (through the sim backend), controller, estimator, planner.
pub struct Lockstep<'a> {
    cfg: &'a CraneConfig,
    planner: Planner,
    sim: SimBackend,
    ctl: Controller,
    est: Estimator,
    t_ns: u64,
    dt_ns: u64,
    next_plan_id: u64,
    mode: PlanMode,
}

impl<'a> Lockstep<'a> {
    /// The crane `cfg` at rest at `start_m`, planner parameters `params`, the plant's
    /// pendulum lengths scaled by `opts.length_scale`.
    pub fn new(cfg: &'a CraneConfig, params: &PlannerParams, start_m: [f64; 2], opts: &LoopOptions) -> Result<Self> {
        if !(opts.length_scale.is_finite() && (0.5..=1.5).contains(&opts.length_scale)) {
            anyhow::bail!("pendulum length scale {} is outside [0.5, 1.5]", cbrc_model::num::Num(opts.length_scale));
        }
        Self::with_plant(
            cfg,
            params,
            &with_length_scale(&PlantParams::from_config(cfg)?, opts.length_scale),
            start_m,
            opts,
        )
    }

    /// As [`Lockstep::new`] with the plant's parameters given (`opts.length_scale` is not applied).
    pub fn with_plant(
        cfg: &'a CraneConfig,
        params: &PlannerParams,
        plant: &PlantParams,
        start_m: [f64; 2],
        opts: &LoopOptions,
    ) -> Result<Self> {
        let planner = Planner::new(cfg, params.clone()).map_err(|e| anyhow!("{e}"))?;
        let sim = SimBackend::with_params(plant, start_m, CONTROL_DT_S, opts.seed)?;
        let mut ctl = Controller::new(cbrc_hal::process::control_params(cfg, CONTROL_DT_S)?, sim.steps());
        ctl.command(Event::Reset).map_err(|e| anyhow!("HAL reset refused: {e}"))?;
        let ep = estimator_params(cfg)?;
        let t_ns = sim.time_ns();
        let est = Estimator::new(ep, t_ns, sim.steps()).map_err(|e| anyhow!("estimator: {e}"))?;
        let dt_ns = (CONTROL_DT_S * 1e9).round() as u64;
        Ok(Self { cfg, planner, sim, ctl, est, t_ns, dt_ns, next_plan_id: 1, mode: opts.mode })
    }

    /// Simulated time (s).
    pub fn time_s(&self) -> f64 {
        self.t_ns as f64 * 1e-9
    }

    /// The plant (tests that look inside a run).
    #[cfg(test)]
    pub fn sim(&self) -> &SimBackend {
        &self.sim
    }

    /// The estimator (tests that look inside a run).
    #[cfg(test)]
    pub fn estimator(&self) -> &Estimator {
        &self.est
    }

    /// One control period.
    pub fn cycle(&mut self) -> Result<()> {
        self.t_ns += self.dt_ns;
        let targets = self.ctl.cycle(self.t_ns);
        self.sim.step(CONTROL_DT_S, targets)?;
        for s in self.sim.samples() {
            let _ = self.est.tension(s.t_ns, s.cell, s.value_n);
        }
        let c = self.ctl.commanded();
        let cmd = Command {
            alpha_rad: [c[0].alpha_rad, c[1].alpha_rad],
            rate_rad_s: [c[0].dalpha_rad_s, c[1].dalpha_rad_s],
            accel_rad_s2: [c[0].ddalpha_rad_s2, c[1].ddalpha_rad_s2],
        };
        let _ = self.est.step(self.t_ns, self.sim.steps(), cmd);
        Ok(())
    }

    /// Runs for `seconds`, calling `each` after every period.
    pub fn run_for(&mut self, seconds: f64, mut each: impl FnMut(&Self)) -> Result<()> {
        let n = (seconds / CONTROL_DT_S).round() as u64;
        for _ in 0..n {
            self.cycle()?;
            each(self);
        }
        Ok(())
    }

    /// Whether the HAL is idle (no move in progress).
    #[cfg(test)]
    pub fn idle(&self) -> bool {
        self.ctl.state() == HalState::Idle
    }

    /// Where the HAL commands the load (m).
    pub fn commanded_position_m(&self) -> [f64; 2] {
        let m = self.planner.model();
        let c = self.ctl.commanded();
        [
            m.axis(Axis::X).position_of(c[0].alpha_rad).unwrap_or(f64::NAN),
            m.axis(Axis::Y).position_of(c[1].alpha_rad).unwrap_or(f64::NAN),
        ]
    }

    /// Plans a move to `goal_m` from the present state and loads it into the controller at
    /// the next cycle; returns the planned duration (s).
    pub fn start_move(&mut self, goal_m: [f64; 2]) -> Result<f64> {
        if self.ctl.state() != HalState::Idle {
            anyhow::bail!("the HAL is {}: moves start when it is idle", self.ctl.state().name());
        }
        let c = self.ctl.commanded();
        let e = self.est.estimate();
        let var = |i: usize| e.sigma[i] * e.sigma[i];
        let swing = significant_swing_of(e.swing_rad, e.swing_rate_rad_s, [var(3), var(4), var(8), var(9)], false);
        let start = CraneState {
            alpha: PerAxis { x: AxisSample::rest(c[0].alpha_rad), y: AxisSample::rest(c[1].alpha_rad) },
            swing,
        };
        let plan = self.planner.plan(&PlanRequest { start, goal_m, mode: self.mode }).map_err(|e| anyhow!("{e}"))?;
        let id = self.next_plan_id;
        self.next_plan_id += 1;
        let start_ns = self.t_ns + self.dt_ns;
        let msg = to_message(&plan, id, start_ns, self.t_ns, id);
        self.ctl.load_trajectory(&msg, start_ns).map_err(|e| anyhow!("the HAL refused plan {id}: {e}"))?;
        Ok(plan.duration_s)
    }

    /// Plans and executes one move, observes the window after it and scores it.
    pub fn scored_move(&mut self, name: &str, goal_m: [f64; 2]) -> Result<MoveScore> {
        let (lo, hi) = (self.cfg.limits.tension_min_n, self.cfg.limits.tension_max_n);
        self.sim.plant_mut().reset_tension_extrema();
        let slack0 = self.sim.plant().truth().slack_events;
        let failed = |error: String, s: &Self| MoveScore {
            name: name.to_string(),
            duration_s: f64::NAN,
            residual_swing_m: 0.0,
            peak_tension_n: s.sim.plant().tension_extrema_n().1,
            min_tension_n: s.sim.plant().tension_extrema_n().0,
            min_tension_margin_n: f64::INFINITY,
            slack_events: 0,
            error: Some(error),
        };
        let planned_s = match self.start_move(goal_m) {
            Ok(d) => d,
            Err(e) => return Ok(failed(e.to_string(), self)),
        };
        let t0 = self.time_s();
        let limit = planned_s + OVERRUN_S;
        while self.ctl.state() != HalState::Idle {
            self.cycle()?;
            if self.time_s() - t0 > limit {
                return Ok(failed(format!("the trajectory did not finish within {limit:.2} s"), self));
            }
        }
        let end_s = self.time_s();
        let mut window = Vec::with_capacity((RESIDUAL_WINDOW_S / CONTROL_DT_S) as usize + 1);
        self.run_for(RESIDUAL_WINDOW_S, |s| {
            let p = s.sim.plant().truth().load_pos_m;
            window.push((s.time_s(), [p[0], p[1]]));
        })?;
        let rest = self.sim.plant().rest_position_m()?;
        let (tmin, tmax) = self.sim.plant().tension_extrema_n();
        Ok(MoveScore {
            name: name.to_string(),
            duration_s: end_s - t0,
            residual_swing_m: residual_swing_m(window, end_s, [rest[0], rest[1]]),
            peak_tension_n: tmax,
            min_tension_n: tmin,
            min_tension_margin_n: (tmin - lo).min(hi - tmax),
            slack_events: self.sim.plant().truth().slack_events - slack0,
            error: None,
        })
    }
}

/// The estimator's parameters for a configuration, as the `cbrc-estimator` process builds
/// them (from the simulated crane's parameters, which have the measured swing modes).
pub fn estimator_params(cfg: &CraneConfig) -> Result<EstimatorParams> {
    let plant = PlantParams::from_config(cfg)?;
    EstimatorParams::from_plant(&plant).map_err(|e| anyhow!("estimator parameters: {e}"))
}

/// Runs a move set in closed loop and scores it. Moves are executed in order, each from
/// where the crane is (a positioning move first when that is not the move's `from`).
pub fn run_set(cfg: &CraneConfig, params: &PlannerParams, moves: &[Move], opts: &LoopOptions) -> Result<SetScore> {
    let first = moves.first().ok_or_else(|| anyhow!("the move set is empty"))?;
    let mut ls = Lockstep::new(cfg, params, first.from_m, opts)?;
    ls.run_for(SETTLE_S, |_| {})?;
    let mut scores = Vec::with_capacity(moves.len());
    for mv in moves {
        let here = ls.commanded_position_m();
        if (here[0] - mv.from_m[0]).hypot(here[1] - mv.from_m[1]) > 1e-3 {
            // Positioning move, not scored (if it fails, the move starts from where the crane is).
            ls.scored_move("positioning", mv.from_m)?;
        }
        scores.push(ls.scored_move(&mv.name, mv.to_m)?);
    }
    Ok(SetScore::of(scores, ls.time_s()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::moves::default_moves;

    fn two_moves() -> Vec<Move> {
        vec![
            Move { name: "a".into(), from_m: [-0.2, -0.2], to_m: [0.2, 0.1] },
            Move { name: "b".into(), from_m: [0.2, 0.1], to_m: [0.0, 0.25] },
        ]
    }

    #[test]
    fn a_swing_free_set_ends_nearly_still_and_is_deterministic() {
        let cfg = CraneConfig::prototype();
        let p = PlannerParams::default();
        let a = run_set(&cfg, &p, &two_moves(), &LoopOptions::default()).unwrap();
        let b = run_set(&cfg, &p, &two_moves(), &LoopOptions::default()).unwrap();
        assert_eq!(a, b, "same seed, same bits");
        assert_eq!(a.failures, 0, "{a:?}");
        assert!(a.residual_swing_m_max < 5e-3, "{a:?}");
        // The plant's stepper ripple takes the lowest tension a little below the planner's
        // T_min (its model has no ripple): no slack, and within 0.3 N of the band.
        assert!(a.slack_events == 0 && a.min_tension_margin_n > -0.3, "{a:?}");
        assert!(a.peak_tension_n < cfg.limits.tension_max_n, "{a:?}");
        // The duration is the plan's, executed by the HAL (within a cycle or two).
        assert!(a.moves.iter().all(|m| m.duration_s > 0.5 && m.duration_s < 5.0), "{a:?}");
    }

    #[test]
    fn a_time_optimal_move_leaves_a_swing_the_swing_free_one_does_not() {
        // An independent check of the residual swing: the unshaped time-optimal move must
        // leave centimetres (the load is a 0.5 m pendulum accelerated at about 1 m/s^2).
        let cfg = CraneConfig::prototype();
        let p = PlannerParams::default();
        let mv = &two_moves()[..1];
        let to = run_set(&cfg, &p, mv, &LoopOptions { mode: PlanMode::TimeOptimal, ..Default::default() }).unwrap();
        let sf = run_set(&cfg, &p, mv, &LoopOptions::default()).unwrap();
        assert!(to.residual_swing_m_max > 10.0 * sf.residual_swing_m_max.max(1e-4), "{to:?} vs {sf:?}");
        assert!(to.duration_s_mean < sf.duration_s_mean);
    }

    #[test]
    fn the_default_set_runs() {
        let cfg = CraneConfig::prototype();
        let s = run_set(&cfg, &PlannerParams::default(), &default_moves(&cfg), &LoopOptions::default()).unwrap();
        assert_eq!(s.moves.len(), 8);
        assert_eq!(s.failures, 0, "{s:#?}");
        eprintln!("default set: {s:#?}");
    }
}
