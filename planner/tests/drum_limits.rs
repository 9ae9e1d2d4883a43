//! A plan keeps every axis within its drum-speed and drum-acceleration limits at every instant,
//! not only at the QP's knots. Between knots the jerk is constant, so the speed is quadratic in
//! time: bounded at the knots alone it bulged over `dalpha_max_rad_s` between them, by 0.2 % on
//! the long diagonals of the benchmark set and 1.6 % on a 10-step grid (`cbrc sim` warned about
//! the plan's own CSV). The acceleration is linear between knots, so its knots bound it.

use cbrc_model::config::{Axis, CraneConfig};
use cbrc_planner::bench::{move_positions_for, MOVES};
use cbrc_planner::plant_eval::{plant_params, snap_to_steps};
use cbrc_planner::{CraneState, Plan, PlanMode, PlanRequest, Planner, PlannerParams};

/// Largest `|α̇|` and `|α̈|` of `axis`, sampled every 0.1 ms (rad/s, rad/s²).
fn peaks(plan: &Plan, axis: Axis) -> (f64, f64) {
    let dt = 1e-4;
    let n = (plan.trajectory.duration_s() / dt).ceil() as usize;
    (0..=n).fold((0.0f64, 0.0f64), |(v, a), i| {
        let s = plan.trajectory.sample(i as f64 * dt);
        let s = s.get(axis);
        (v.max(s.dalpha_rad_s.abs()), a.max(s.ddalpha_rad_s2.abs()))
    })
}

fn assert_within_limits(planner: &Planner, params: PlannerParams, moves: &[usize], mode: PlanMode) {
    let cfg = CraneConfig::prototype();
    let pp = plant_params(&cfg).unwrap();
    let planner_here = Planner::new(&cfg, params).unwrap();
    for &i in moves {
        let (from, to) = move_positions_for(planner, &MOVES[i], mode);
        let start = snap_to_steps(&pp, &CraneState::at_rest(planner_here.model(), from[0], from[1]).unwrap());
        let plan = planner_here.plan(&PlanRequest { start, goal_m: to, mode }).unwrap();
        for axis in [Axis::X, Axis::Y] {
            let l = planner_here.model().axis(axis).limits;
            let (v, a) = peaks(&plan, axis);
            assert!(
                v <= l.dalpha_max_rad_s * (1.0 + 1e-6),
                "move {i} {mode:?}: {} drum speed {v:.5} rad/s over the limit {} rad/s",
                axis.name(),
                l.dalpha_max_rad_s
            );
            assert!(
                a <= l.ddalpha_max_rad_s2 * (1.0 + 1e-6),
                "move {i} {mode:?}: {} drum acceleration {a:.5} rad/s² over the limit {} rad/s²",
                axis.name(),
                l.ddalpha_max_rad_s2
            );
        }
    }
}

#[test]
fn speed_limited_moves_stay_within_the_drum_speed_between_knots() {
    let cfg = CraneConfig::prototype();
    let planner = Planner::new(&cfg, PlannerParams::default()).unwrap();
    // The long diagonals and the x span-end moves cruise at the speed limit.
    assert_within_limits(&planner, PlannerParams::default(), &[0, 1, 4], PlanMode::SwingFree);
    assert_within_limits(&planner, PlannerParams::default(), &[0], PlanMode::Robust);
}

#[test]
fn a_coarse_grid_stays_within_the_drum_speed_between_knots() {
    let cfg = CraneConfig::prototype();
    let planner = Planner::new(&cfg, PlannerParams::default()).unwrap();
    let coarse = PlannerParams { grid_steps: 10, search_grid_steps: 10, ..PlannerParams::default() };
    assert_within_limits(&planner, coarse, &[0], PlanMode::SwingFree);
}
