//! When the plan keeps the motor steps' ringing above `tension_min_n` (`step_ripple_factor >
//! 0`), an axis moving from rest is not turned back where that can be helped: a reversal passes
//! slowly through standstill, where the steps come one by one and ring the cables deepest.
//! - Robust mode never reverses. Benchmark move 22 (a short move in the taut box's corner)
//!   showed why: its robust plan turned each axis back and forth and rang HMCM 3's cable slack.
//! - Swing-free mode prefers, at its minimum time, a final plan without reversals. Benchmark
//!   move 8's smoothest plan turned both axes back mid-move and took a cable to 0.47 N; one of
//!   the same duration without reversals exists. The short moves keep theirs: they need them
//!   to beat ZV.
//! - Robust mode with the ripple off keeps its reversals.

use cbrc_model::config::{Axis, CraneConfig};
use cbrc_model::plant::PlantParams;
use cbrc_planner::bench::{move_positions_for, MOVES};
use cbrc_planner::plant_eval::{plant_axis, plant_params, run_on_plant, snap_to_steps};
use cbrc_planner::trajectory::Trajectory;
use cbrc_planner::{CraneState, Plan, PlanMode, PlanRequest, Planner, PlannerParams};

/// How far `axis` ever falls back behind the farthest it has gone in the direction
/// `goal − start`, sampled every millisecond (rad, ≥ 0). The QP bounds the speed at its knots
/// and half way between them; in between the speed may still dip a little below zero, by a
/// few hundredths of a motor step.
fn largest_retreat_rad(traj: &Trajectory, axis: Axis, direction: f64) -> f64 {
    let n = (traj.duration_s() / 1e-3).ceil() as usize;
    let mut farthest = f64::NEG_INFINITY;
    let mut retreat = 0.0f64;
    for i in 0..=n {
        let along = direction * traj.sample(i as f64 * 1e-3).get(axis).alpha_rad;
        farthest = farthest.max(along);
        retreat = retreat.max(farthest - along);
    }
    retreat
}

/// Times the motor step count the HAL commands (`α` rounded to steps every millisecond)
/// changes direction.
fn count_reversals(traj: &Trajectory, axis: Axis, steps_per_rad: f64) -> usize {
    let n = (traj.duration_s() / 1e-3).ceil() as usize;
    let counts: Vec<i64> =
        (0..=n).map(|i| (traj.sample(i as f64 * 1e-3).get(axis).alpha_rad * steps_per_rad).round() as i64).collect();
    let moves: Vec<i64> = counts.windows(2).map(|w| (w[1] - w[0]).signum()).filter(|&d| d != 0).collect();
    moves.windows(2).filter(|w| w[0] != w[1]).count()
}

/// Neither axis falls back by more than 5 % of a motor step, and the HAL's counts never step back.
fn assert_never_steps_back(pp: &PlantParams, start: &CraneState, plan: &Plan) {
    for axis in [Axis::X, Axis::Y] {
        let step_rad = 1.0 / pp.steps_per_rad(plant_axis(axis));
        let direction = (plan.goal_alpha_rad.get(axis) - start.alpha.get(axis).alpha_rad).signum();
        let back = largest_retreat_rad(&plan.trajectory, axis, direction);
        assert!(back < 0.05 * step_rad, "{} falls back {back:.2e} rad (a step is {step_rad:.2e} rad)", axis.name());
        assert_eq!(count_reversals(&plan.trajectory, axis, 1.0 / step_rad), 0, "{} steps back", axis.name());
    }
}

fn plan(factor: f64, mode: PlanMode) -> (Planner, CraneState, Plan) {
    plan_move(22, factor, mode)
}

fn plan_move(index: usize, factor: f64, mode: PlanMode) -> (Planner, CraneState, Plan) {
    let cfg = CraneConfig::prototype();
    let planner = Planner::new(&cfg, PlannerParams { step_ripple_factor: factor, ..PlannerParams::default() }).unwrap();
    let pp = plant_params(&cfg).unwrap();
    let (from, to) = move_positions_for(&planner, &MOVES[index], mode);
    let start = snap_to_steps(&pp, &CraneState::at_rest(planner.model(), from[0], from[1]).unwrap());
    let plan = planner.plan(&PlanRequest { start, goal_m: to, mode }).unwrap();
    (planner, start, plan)
}

#[test]
fn robust_plans_with_the_ripple_on_never_reverse_and_stay_taut_on_the_plant() {
    let (planner, start, plan) = plan(1.0, PlanMode::Robust);
    let pp = plant_params(&CraneConfig::prototype()).unwrap();
    assert_never_steps_back(&pp, &start, &plan);
    assert!(plan.duration_s <= plan.baselines.zvd_s, "{} s against ZVD {} s", plan.duration_s, plan.baselines.zvd_s);
    let r = run_on_plant(&pp, &plan.trajectory, &start, 5.0, None).unwrap();
    let tmin = planner.model().tension_min_n;
    assert!(r.min_tension_n >= tmin, "plant tension {:.3} N at {:?} (min {tmin} N)", r.min_tension_n, r.min_tension_at);
    assert_eq!(r.slack_events, 0);
}

#[test]
fn swing_free_plans_prefer_no_reversal_at_their_minimum_time() {
    let (planner, start, plan) = plan_move(8, 1.0, PlanMode::SwingFree);
    let pp = plant_params(&CraneConfig::prototype()).unwrap();
    assert_never_steps_back(&pp, &start, &plan);
    // Still well within 0.9 x ZV, and taut on the plant.
    assert!(plan.duration_s <= 0.9 * plan.baselines.zv_s, "{} s against ZV {} s", plan.duration_s, plan.baselines.zv_s);
    let r = run_on_plant(&pp, &plan.trajectory, &start, 5.0, None).unwrap();
    let tmin = planner.model().tension_min_n;
    assert!(r.min_tension_n >= tmin, "plant tension {:.3} N at {:?} (min {tmin} N)", r.min_tension_n, r.min_tension_at);
    assert!(r.residual_swing_m <= 1e-3, "residual {} m", r.residual_swing_m);
}

#[test]
fn short_swing_free_plans_and_robust_plans_with_the_ripple_off_may_reverse() {
    // A short move: the optimum turns at least one axis back in both (what makes the
    // swing-free one shorter than ZV, and no plan of that duration does without).
    for (factor, mode) in [(1.0, PlanMode::SwingFree), (0.0, PlanMode::Robust)] {
        let (_, start, plan) = plan(factor, mode);
        let back = [Axis::X, Axis::Y]
            .map(|axis| {
                let direction = (plan.goal_alpha_rad.get(axis) - start.alpha.get(axis).alpha_rad).signum();
                largest_retreat_rad(&plan.trajectory, axis, direction)
            })
            .into_iter()
            .fold(0.0, f64::max);
        // More than a motor step back (the prototype's steps are 1/64 rad or less).
        assert!(back > 0.02, "factor {factor}, {mode:?}: an axis falls back at most {back:.4} rad");
    }
}
