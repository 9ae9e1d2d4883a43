//! The short axis of a long synchronised move runs on its own minimum-time horizon and then
//! holds still at its goal, instead of creeping for the whole move: on the plant it no longer
//! steps for long in the 20–28 steps/s band where slow stepping pumps HMCM 3's axial cable
//! mode, and the cables stay taut. Benchmark move 10 (`cbrc bench planner`), with the step
//! ripple kept above `tension_min_n` (`step_ripple_factor = 1`).

use cbrc_model::config::{Axis, CraneConfig};
use cbrc_model::plant;
use cbrc_planner::bench::{move_positions, MOVES};
use cbrc_planner::plant_eval::{plant_params, run_on_plant, snap_to_steps};
use cbrc_planner::{CraneState, PlanMode, PlanRequest, Planner, PlannerParams};

#[test]
fn short_axis_of_a_long_move_finishes_early_and_holds_still() {
    let cfg = CraneConfig::prototype();
    let params = PlannerParams { step_ripple_factor: 1.0, ..PlannerParams::default() };
    let planner = Planner::new(&cfg, params).unwrap();
    let pp = plant_params(&cfg).unwrap();
    let (from, to) = move_positions(&planner, &MOVES[10]);
    // A long move along y, a short one along x.
    assert!((to[1] - from[1]).abs() > 5.0 * (to[0] - from[0]).abs(), "{from:?} -> {to:?}");
    let start = snap_to_steps(&pp, &CraneState::at_rest(planner.model(), from[0], from[1]).unwrap());
    let plan = planner.plan(&PlanRequest { start, goal_m: to, mode: PlanMode::SwingFree }).unwrap();
    let traj = &plan.trajectory;

    // x at rest at its goal from a knot well before the end, and for good from there.
    let goal = plan.goal_alpha_rad.x;
    let moving = |k: &cbrc_planner::trajectory::AxisSample| {
        (k.alpha_rad - goal).abs() > 1e-6 || k.dalpha_rad_s.abs() > 1e-6 || k.ddalpha_rad_s2.abs() > 1e-5
    };
    let held_from = traj.knots.iter().rposition(|k| moving(&k.x)).map_or(0, |k| k + 1);
    let held_at_s = held_from as f64 * traj.dt_s;
    assert!(held_at_s < 0.7 * plan.duration_s, "x at rest from {held_at_s:.3} s of {:.3} s", plan.duration_s);
    // y moves to the end.
    let y_goal = plan.goal_alpha_rad.y;
    let k_end = traj.knots.len() - 1;
    assert!((traj.knots[k_end - 2].y.alpha_rad - y_goal).abs() > 1e-4);

    // x's step rate: up to well above the band, and only passing through it.
    let spr = pp.steps_per_rad(plant::Axis::X);
    let (mut peak, mut in_band) = (0.0f64, 0.0);
    let dt = 1e-3;
    for i in 0..=((plan.duration_s / dt) as usize) {
        let rate = traj.sample(i as f64 * dt).get(Axis::X).dalpha_rad_s.abs() * spr;
        peak = peak.max(rate);
        if (20.0..=28.0).contains(&rate) {
            in_band += dt;
        }
    }
    assert!(peak > 4.0 * 25.0, "x peak {peak:.0} steps/s");
    assert!(in_band < 0.1, "x steps at 20-28 steps/s for {in_band:.3} s");

    // On the plant: no slack cable, swing-free.
    let r = run_on_plant(&pp, traj, &start, 5.0, None).unwrap();
    let tmin = planner.model().tension_min_n;
    assert!(r.min_tension_n >= tmin, "plant tension {:.3} N at {:?} (min {tmin} N)", r.min_tension_n, r.min_tension_at);
    assert_eq!(r.slack_events, 0);
    assert!(r.residual_swing_m <= 1e-3, "residual {} m", r.residual_swing_m);
    assert_eq!(r.steps_lost, [0, 0]);
}

/// An axis at rest less than half a motor step from its goal (the start snapped to whole
/// steps, the goal not) while the other makes a long move keeps its start angle: the HAL
/// commands whole steps, so it would take none whatever the plan. The plan is the same move
/// with that axis' goal exactly at its start: same QP solves, same horizon, and the axis never
/// moves. (Until 2026-12-24 it was moved the fraction of a step, without a search of its own.)
#[test]
fn an_axis_a_sub_step_from_its_goal_holds_still() {
    let cfg = CraneConfig::prototype();
    let planner = Planner::new(&cfg, PlannerParams::default()).unwrap();
    let pp = plant_params(&cfg).unwrap();
    let (from, to) = move_positions(&planner, &MOVES[7]);
    let start = snap_to_steps(&pp, &CraneState::at_rest(planner.model(), from[0], from[1]).unwrap());
    let x_goal = planner.model().axis(Axis::X).alpha_of(to[0], "goal").unwrap();
    let gap = (x_goal - start.alpha.x.alpha_rad).abs();
    let step_rad = 1.0 / pp.steps_per_rad(plant::Axis::X);
    assert!(gap > 1e-6 && gap < 0.5 * step_rad, "x is {gap} rad from its goal (a step is {step_rad} rad)");
    let req = PlanRequest { start, goal_m: to, mode: PlanMode::SwingFree };
    let sub_step = planner.plan(&req).unwrap();
    assert_eq!(sub_step.goal_alpha_rad.x, start.alpha.x.alpha_rad, "x keeps its start angle");

    let x_start_m = planner.model().axis(Axis::X).position_of(start.alpha.x.alpha_rad).unwrap();
    let at_start = planner.plan(&PlanRequest { goal_m: [x_start_m, to[1]], ..req }).unwrap();
    assert_eq!(sub_step.qp_solves, at_start.qp_solves);
    assert!(
        (sub_step.duration_s - at_start.duration_s).abs() < 1e-9,
        "{} s against {} s",
        sub_step.duration_s,
        at_start.duration_s
    );
    let n = (sub_step.duration_s / 1e-3).ceil() as usize;
    for i in 0..=n {
        let x = sub_step.trajectory.sample(i as f64 * 1e-3).x;
        assert_eq!((x.alpha_rad, x.dalpha_rad_s), (start.alpha.x.alpha_rad, 0.0), "x moves at {} ms", i);
    }
}
