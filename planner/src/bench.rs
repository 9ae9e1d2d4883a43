//! The fixed benchmark set of moves and its statistics (`cbrc bench planner`).
//!
//! 24 moves across the working area, given as fractions of each axis' half range around its
//! centre so that they follow the configuration: long diagonals, moves to and from the span
//! ends (where the tensions are critical), single-axis moves, medium moves and short ones.
//! Every plan is run on the plant simulator; robust plans also on plants whose pendulum
//! lengths are off by ±`robust_length_fraction`. Plan times are wall clock, the best of
//! three runs of each request (the machine is shared; the plans are deterministic).

use crate::baseline::{shaped_within_limits, Shaper};
use crate::error::PlannerError;
use crate::params::PlanMode;
use crate::planner::{CraneState, PlanRequest, Planner};
use crate::plant_eval::{run_on_plant, snap_to_steps, with_length_scale, PlantReport};
use cbrc_model::config::Axis;
use cbrc_model::plant::PlantParams;
use serde::{Deserialize, Serialize};

/// One benchmark move, as fractions of the half working range (−1 … 1) of each axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BenchMove {
    /// What kind of move.
    pub label: &'static str,
    /// Start `(x, y)` fractions.
    pub from: [f64; 2],
    /// Goal `(x, y)` fractions.
    pub to: [f64; 2],
}

/// The fixed set.
pub const MOVES: [BenchMove; 24] = [
    BenchMove { label: "diagonal", from: [-0.86, -0.86], to: [0.86, 0.86] },
    BenchMove { label: "diagonal", from: [0.86, 0.86], to: [-0.86, -0.86] },
    BenchMove { label: "diagonal", from: [0.86, -0.86], to: [-0.86, 0.86] },
    BenchMove { label: "diagonal", from: [-0.86, 0.86], to: [0.86, -0.86] },
    BenchMove { label: "span end", from: [1.0, 0.0], to: [-1.0, 0.0] },
    BenchMove { label: "span end", from: [-1.0, 0.0], to: [1.0, 0.0] },
    BenchMove { label: "span end", from: [0.0, 1.0], to: [0.0, -1.0] },
    BenchMove { label: "span end", from: [0.0, -1.0], to: [0.0, 1.0] },
    BenchMove { label: "span end", from: [0.6, 0.6], to: [1.0, 1.0] },
    BenchMove { label: "span end", from: [-1.0, -1.0], to: [-0.6, -0.6] },
    BenchMove { label: "span end", from: [1.0, -1.0], to: [0.9, 1.0] },
    BenchMove { label: "single axis", from: [-0.7, 0.0], to: [0.7, 0.0] },
    BenchMove { label: "single axis", from: [0.0, -0.6], to: [0.0, 0.3] },
    BenchMove { label: "medium", from: [0.0, 0.0], to: [0.57, -0.29] },
    BenchMove { label: "medium", from: [-0.29, 0.57], to: [0.29, -0.57] },
    BenchMove { label: "medium", from: [0.57, -0.86], to: [-0.29, 0.29] },
    BenchMove { label: "medium", from: [-0.86, 0.0], to: [0.0, 0.86] },
    BenchMove { label: "medium", from: [0.29, 1.0], to: [0.86, -0.29] },
    BenchMove { label: "short", from: [0.0, 0.0], to: [0.06, 0.03] },
    BenchMove { label: "short", from: [0.29, 0.29], to: [0.34, 0.29] },
    BenchMove { label: "short", from: [-0.57, 0.86], to: [-0.57, 0.8] },
    BenchMove { label: "short", from: [0.86, 0.86], to: [0.94, 0.86] },
    BenchMove { label: "short", from: [0.94, 0.94], to: [1.0, 1.0] },
    BenchMove { label: "short", from: [-1.0, 0.29], to: [-0.94, 0.29] },
];

/// Statistics of one mode over the set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeStats {
    /// Median plan time (ms, wall clock, best of three runs per move).
    pub plan_ms_p50: f64,
    /// 99th percentile of the plan time (ms; with 24 moves, the largest).
    pub plan_ms_p99: f64,
    /// Mean of duration / time-optimal duration.
    pub duration_ratio_to_time_optimal: f64,
    /// Mean of duration / ZV-shaped duration.
    pub duration_ratio_to_zv: f64,
    /// Mean of duration / ZVD-shaped duration.
    pub duration_ratio_to_zvd: f64,
    /// Fraction of moves with duration ≤ 0.9 × ZV.
    pub fraction_within_0_9_zv: f64,
    /// Fraction of moves with duration ≤ 0.9 × the ZV move that cancels the swing within the
    /// same drum limits ([`crate::baseline::shaped_within_limits`], a little longer than the ZV
    /// baseline: shaping the position bends the drum limits, see [`crate::baseline`]).
    pub fraction_within_0_9_zv_within_limits: f64,
    /// Fraction of moves with duration ≤ ZVD.
    pub fraction_within_zvd: f64,
    /// Worst residual swing on the nominal plant (m).
    pub residual_swing_m_max: f64,
    /// Worst residual swing on the plants with the pendulum lengths off (robust mode; else 0) (m).
    pub residual_swing_off_nominal_m_max: f64,
    /// Worst tension margin on the plant: min over moves of `min(T − T_min, T_max − T)` (N);
    /// negative means a cable left `[T_min, T_max]`.
    pub min_tension_margin_n: f64,
    /// The same on the planner's nonlinear model (N).
    pub model_min_tension_margin_n: f64,
    /// Largest swing magnitude on the plant during the motion (rad).
    pub max_swing_rad: f64,
    /// Moves on which the plant reported slack events.
    pub moves_with_slack: usize,
    /// Moves that could not be planned, with the error.
    pub failures: Vec<String>,
}

/// One move's result in one mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MoveResult {
    /// The move.
    pub index: usize,
    /// Plan time (ms).
    pub plan_ms: f64,
    /// Duration (s).
    pub duration_s: f64,
    /// Baselines (s): time-optimal, ZV, ZVD.
    pub baselines_s: [f64; 3],
    /// Duration of the ZV-shaped move within the drum limits (s).
    pub zv_within_limits_s: f64,
    /// The nominal plant.
    pub plant: PlantReport,
    /// Plants with the pendulum lengths scaled by `1 ∓ robust_length_fraction` (robust mode).
    pub plant_off_nominal: Vec<PlantReport>,
    /// Lowest tension on the planner's model (N).
    pub model_min_tension_n: f64,
    /// Highest tension on the planner's model (N).
    pub model_max_tension_n: f64,
}

/// The benchmark's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    /// Number of moves.
    pub moves: usize,
    /// Per mode, its statistics and per-move results.
    pub modes: Vec<(PlanMode, ModeStats, Vec<MoveResult>)>,
}

/// Start and goal of move `mv` in metres: its fractions of the half ranges of the planner's
/// taut box ([`Planner::taut_box_m`]: where every cable stays taut at rest, step ripple
/// included), or of the working range when no box is found.
pub fn move_positions(planner: &Planner, mv: &BenchMove) -> ([f64; 2], [f64; 2]) {
    move_positions_for(planner, mv, PlanMode::SwingFree)
}

/// [`move_positions`] in the taut box of `mode` ([`Planner::taut_box_for_m`]: robust mode's
/// covers its lightest and heaviest load).
pub fn move_positions_for(planner: &Planner, mv: &BenchMove, mode: PlanMode) -> ([f64; 2], [f64; 2]) {
    let m = planner.model();
    let taut = planner.taut_box_for_m(mode).ok().flatten();
    let at = |axis: Axis, f: f64| {
        let a = m.axis(axis);
        let [lo, hi] = taut.map_or([a.working_min_m, a.working_max_m], |b| b[usize::from(axis == Axis::Y)]);
        let c = 0.5 * (lo + hi);
        let h = 0.5 * (hi - lo);
        (c + f * h).clamp(lo, hi)
    };
    ([at(Axis::X, mv.from[0]), at(Axis::Y, mv.from[1])], [at(Axis::X, mv.to[0]), at(Axis::Y, mv.to[1])])
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1);
    sorted[i]
}

/// A start snapped to motor steps, moved one step inwards on an axis where the rounding took
/// it past the working range's end (a move from the end itself: up to half a step out, which
/// the planner refuses).
fn inside(m: &crate::model::CraneModel, mut s: CraneState) -> CraneState {
    for axis in [Axis::X, Axis::Y] {
        let l = m.axis(axis).limits;
        let step = m.axis(axis).step_rad;
        let a = match axis {
            Axis::X => &mut s.alpha.x,
            Axis::Y => &mut s.alpha.y,
        };
        if a.alpha_rad < l.alpha_min_rad {
            a.alpha_rad += step;
        } else if a.alpha_rad > l.alpha_max_rad {
            a.alpha_rad -= step;
        }
    }
    s
}

/// Runs the set in each of `modes`; `plant` evaluates every plan.
pub fn run(planner: &Planner, plant: &PlantParams, modes: &[PlanMode]) -> Result<BenchReport, PlannerError> {
    let m = planner.model();
    let lf = planner.params().robust_length_fraction;
    let mut out = Vec::new();
    for &mode in modes {
        let mut results = Vec::new();
        let mut failures = Vec::new();
        for (i, mv) in MOVES.iter().enumerate() {
            let (from, to) = move_positions_for(planner, mv, mode);
            let start = inside(m, snap_to_steps(plant, &CraneState::at_rest(m, from[0], from[1])?));
            let req = PlanRequest { start, goal_m: to, mode };
            // Plan time: the best of three runs of the same request (the plans are identical;
            // the other runs filter out the machine's other load).
            let mut best_ms = f64::INFINITY;
            let mut last = planner.plan(&req);
            for _ in 0..2 {
                if let Ok(p) = &last {
                    best_ms = best_ms.min(p.solve_ms);
                    last = planner.plan(&req);
                }
            }
            if let Ok(p) = &last {
                best_ms = best_ms.min(p.solve_ms);
            }
            match last {
                Ok(p) => {
                    let nominal = run_on_plant(plant, &p.trajectory, &start, 5.0, None)?;
                    let zv_within_limits_s =
                        shaped_within_limits(m, &start.alpha, &p.goal_alpha_rad, Shaper::Zv)?.duration_s();
                    let off = if mode == PlanMode::Robust {
                        [1.0 - lf, 1.0 + lf]
                            .iter()
                            .map(|&f| run_on_plant(&with_length_scale(plant, f), &p.trajectory, &start, 5.0, None))
                            .collect::<Result<Vec<_>, _>>()?
                    } else {
                        Vec::new()
                    };
                    results.push(MoveResult {
                        index: i,
                        plan_ms: best_ms,
                        duration_s: p.duration_s,
                        baselines_s: [p.baselines.time_optimal_s, p.baselines.zv_s, p.baselines.zvd_s],
                        zv_within_limits_s,
                        plant: nominal,
                        plant_off_nominal: off,
                        model_min_tension_n: p.evaluation.min_tension_n,
                        model_max_tension_n: p.evaluation.max_tension_n,
                    });
                }
                Err(e) => failures.push(format!("move {i} ({} {from:?} -> {to:?}): {e}", mv.label)),
            }
        }
        let mut times: Vec<f64> = results.iter().map(|r| r.plan_ms).collect();
        times.sort_by(|a, b| a.total_cmp(b));
        let mean = |f: &dyn Fn(&MoveResult) -> f64| {
            let v: Vec<f64> = results.iter().map(f).filter(|v| v.is_finite()).collect();
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        let ratio = |d: f64, b: f64| if b > 0.0 { d / b } else { f64::NAN };
        let frac = |f: &dyn Fn(&MoveResult) -> bool| {
            if results.is_empty() {
                0.0
            } else {
                results.iter().filter(|r| f(r)).count() as f64 / results.len() as f64
            }
        };
        let (tmin, tmax) = (m.tension_min_n, m.tension_max_n);
        let stats = ModeStats {
            plan_ms_p50: percentile(&times, 0.5),
            plan_ms_p99: percentile(&times, 0.99),
            duration_ratio_to_time_optimal: mean(&|r| ratio(r.duration_s, r.baselines_s[0])),
            duration_ratio_to_zv: mean(&|r| ratio(r.duration_s, r.baselines_s[1])),
            duration_ratio_to_zvd: mean(&|r| ratio(r.duration_s, r.baselines_s[2])),
            fraction_within_0_9_zv: frac(&|r| r.duration_s <= 0.9 * r.baselines_s[1] + 1e-9),
            fraction_within_0_9_zv_within_limits: frac(&|r| r.duration_s <= 0.9 * r.zv_within_limits_s + 1e-9),
            fraction_within_zvd: frac(&|r| r.duration_s <= r.baselines_s[2] + 1e-9),
            residual_swing_m_max: results.iter().map(|r| r.plant.residual_swing_m).fold(0.0, f64::max),
            residual_swing_off_nominal_m_max: results
                .iter()
                .flat_map(|r| r.plant_off_nominal.iter().map(|p| p.residual_swing_m))
                .fold(0.0, f64::max),
            min_tension_margin_n: results
                .iter()
                .map(|r| (r.plant.min_tension_n - tmin).min(tmax - r.plant.max_tension_n))
                .fold(f64::INFINITY, f64::min),
            model_min_tension_margin_n: results
                .iter()
                .map(|r| (r.model_min_tension_n - tmin).min(tmax - r.model_max_tension_n))
                .fold(f64::INFINITY, f64::min),
            max_swing_rad: results.iter().map(|r| r.plant.max_swing_motion_rad).fold(0.0, f64::max),
            moves_with_slack: results.iter().filter(|r| r.plant.slack_events > 0).count(),
            failures,
        };
        out.push((mode, stats, results));
    }
    Ok(BenchReport { moves: MOVES.len(), modes: out })
}
