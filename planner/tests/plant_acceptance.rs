//! Acceptance on the plant simulator (`cbrc_model::plant`): plans made by the planner, run
//! on the nonlinear plant (steppers, elastic cables, 3-D pendulums), measured there.

use cbrc_model::config::{Axis, CraneConfig};
use cbrc_planner::plant_eval::{plant_params, run_on_plant, snap_to_steps, with_length_scale};
use cbrc_planner::{CraneState, PlanMode, PlanRequest, Planner, PlannerParams};

fn setup() -> (Planner, cbrc_model::plant::PlantParams) {
    let cfg = CraneConfig::prototype();
    (Planner::new(&cfg, PlannerParams::default()).unwrap(), plant_params(&cfg).unwrap())
}

/// Swing-free plans: residual swing ≤ 1 mm on the plant, swing within its bound, no lost
/// steps, the planner's model keeps every cable in `[T_min, T_max]`, and the duration is at
/// most 0.9 × the ZV-shaped move. Moves: a long diagonal, a medium move, a short one.
#[test]
fn swing_free_on_the_plant() {
    let (planner, pp) = setup();
    let bound = planner.params().swing_max_rad;
    let m = planner.model();
    // The long diagonal is limited by the drum speed (with the default 20 rad/s), where the
    // swing-free plan needs about 0.27 of a period more than the time-optimal move and ZV 0.5:
    // it is the tightest of the three (0.898 × ZV; a 160-step grid would give 0.892).
    for (from, to) in [([-0.3, -0.3], [0.3, 0.3]), ([0.0, 0.0], [0.2, -0.1]), ([0.1, 0.1], [0.12, 0.1])] {
        let start = snap_to_steps(&pp, &CraneState::at_rest(m, from[0], from[1]).unwrap());
        let plan = planner.plan(&PlanRequest { start, goal_m: to, mode: PlanMode::SwingFree }).unwrap();
        let r = run_on_plant(&pp, &plan.trajectory, &start, 5.0, None).unwrap();
        assert!(r.residual_swing_m <= 1e-3, "{from:?}->{to:?}: residual {} m", r.residual_swing_m);
        assert!(r.max_swing_motion_rad <= bound * 1.05, "{from:?}->{to:?}: swing {} rad", r.max_swing_motion_rad);
        assert_eq!(r.steps_lost, [0, 0], "{from:?}->{to:?}");
        let ev = plan.evaluation;
        assert!(ev.min_tension_n >= m.tension_min_n && ev.max_tension_n <= m.tension_max_n, "{ev:?}");
        assert!(
            plan.duration_s <= 0.9 * plan.baselines.zv_s,
            "{from:?}->{to:?}: {} vs ZV {}",
            plan.duration_s,
            plan.baselines.zv_s
        );
        assert!(plan.duration_s >= plan.baselines.time_optimal_s - 1e-9);
        // The unshaped time-optimal move swings; the plan does not.
        let to_plan = planner.plan(&PlanRequest { start, goal_m: to, mode: PlanMode::TimeOptimal }).unwrap();
        let r0 = run_on_plant(&pp, &to_plan.trajectory, &start, 5.0, None).unwrap();
        assert!(
            r0.residual_swing_m > 5.0 * r.residual_swing_m.max(1e-4),
            "{} vs {}",
            r0.residual_swing_m,
            r.residual_swing_m
        );
    }
}

/// Robust plan: residual ≤ 5 mm on plants whose pendulum lengths are 15 % shorter or longer
/// (the plan not told), duration ≤ the ZVD-shaped move.
#[test]
fn robust_on_plants_with_length_error() {
    let (planner, pp) = setup();
    let start = snap_to_steps(&pp, &CraneState::at_rest(planner.model(), -0.3, -0.3).unwrap());
    let plan = planner.plan(&PlanRequest { start, goal_m: [0.3, 0.3], mode: PlanMode::Robust }).unwrap();
    assert!(plan.duration_s <= plan.baselines.zvd_s, "{} vs ZVD {}", plan.duration_s, plan.baselines.zvd_s);
    for f in [0.85, 1.0, 1.15] {
        let r = run_on_plant(&with_length_scale(&pp, f), &plan.trajectory, &start, 5.0, None).unwrap();
        assert!(r.residual_swing_m <= 5e-3, "length ×{f}: residual {} m", r.residual_swing_m);
    }
    // The swing-free plan is not robust: at +15 % it leaves centimetres.
    let sf = planner.plan(&PlanRequest { start, goal_m: [0.3, 0.3], mode: PlanMode::SwingFree }).unwrap();
    let r = run_on_plant(&with_length_scale(&pp, 1.15), &sf.trajectory, &start, 5.0, None).unwrap();
    assert!(r.residual_swing_m > 5e-3, "{}", r.residual_swing_m);
}

/// Active damping: a load swinging 5° at rest (along y, and the frame along x) is brought
/// to rest at the same place; on the plant the swing is below 0.5° from two periods on.
#[test]
fn active_damping_of_a_5_degree_swing() {
    let (planner, pp) = setup();
    let m = planner.model();
    let period = m.axis(Axis::Y).swing.period_s();
    for (phi_x, phi_y, x, y) in [(0.0, 5f64.to_radians(), 0.0, 0.0), (5f64.to_radians(), 0.0, 0.1, -0.2)] {
        let mut start = snap_to_steps(&pp, &CraneState::at_rest(m, x, y).unwrap());
        start.swing.phi_x_rad = phi_x;
        start.swing.phi_y_rad = phi_y;
        let goal = [
            m.axis(Axis::X).position_of(start.alpha.x.alpha_rad).unwrap(),
            m.axis(Axis::Y).position_of(start.alpha.y.alpha_rad).unwrap(),
        ];
        let plan = planner.plan(&PlanRequest { start, goal_m: goal, mode: PlanMode::SwingFree }).unwrap();
        assert!(plan.duration_s <= 2.0 * period, "{} s", plan.duration_s);
        let mut trace = Vec::new();
        run_on_plant(&pp, &plan.trajectory, &start, 4.0, Some(&mut trace)).unwrap();
        let late = trace.iter().filter(|(t, _)| *t >= 2.0 * period).map(|(_, s)| *s).fold(0.0, f64::max);
        assert!(late < 0.5f64.to_radians(), "swing {}° after two periods", late.to_degrees());
        // Without the plan (holding still) the swing stays: damping is tiny.
        let hold = cbrc_planner::trajectory::Trajectory { dt_s: plan.duration_s, knots: vec![start.alpha; 2] };
        let mut trace = Vec::new();
        run_on_plant(&pp, &hold, &start, 4.0, Some(&mut trace)).unwrap();
        let late = trace.iter().filter(|(t, _)| *t >= 2.0 * period).map(|(_, s)| *s).fold(0.0, f64::max);
        assert!(late > 4.5f64.to_radians(), "free swing {}°", late.to_degrees());
    }
}
