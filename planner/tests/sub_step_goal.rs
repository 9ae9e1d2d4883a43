//! A goal less than half a motor step from a start at rest is where the axis already is: the
//! HAL commands whole steps, so no plan could take a step there. The planner keeps that axis
//! still instead of planning a fraction of a step (a move from a point to itself used to plan
//! as a 0.27 s move that turned back below its start, in every mode).

use cbrc_model::config::{Axis, CraneConfig};
use cbrc_planner::plant_eval::{plant_params, snap_to_steps};
use cbrc_planner::{CraneState, PlanMode, PlanRequest, Planner, PlannerParams};

fn planner_and_start(x: f64, y: f64) -> (Planner, CraneState) {
    let cfg = CraneConfig::prototype();
    let planner = Planner::new(&cfg, PlannerParams::default()).unwrap();
    let pp = plant_params(&cfg).unwrap();
    let start = snap_to_steps(&pp, &CraneState::at_rest(planner.model(), x, y).unwrap());
    (planner, start)
}

#[test]
fn a_move_to_the_start_itself_is_empty_in_every_mode() {
    let (planner, start) = planner_and_start(0.0, 0.0);
    for mode in [PlanMode::SwingFree, PlanMode::Robust, PlanMode::TimeOptimal, PlanMode::Zv, PlanMode::Zvd] {
        let plan = planner.plan(&PlanRequest { start, goal_m: [0.0, 0.0], mode }).unwrap();
        // The empty plan: two equal knots one control period apart, or none at all.
        assert!(plan.duration_s <= 1e-3, "{mode:?}: {} s", plan.duration_s);
        assert_eq!(plan.baselines.time_optimal_s, 0.0, "{mode:?}");
        assert_eq!(plan.baselines.zv_s, 0.0, "{mode:?}");
        for axis in [Axis::X, Axis::Y] {
            assert_eq!(*plan.goal_alpha_rad.get(axis), start.alpha.get(axis).alpha_rad, "{mode:?} {}", axis.name());
        }
    }
}

#[test]
fn a_sub_step_axis_holds_while_the_other_moves() {
    let (planner, start) = planner_and_start(0.0, 0.0);
    let plan = planner.plan(&PlanRequest { start, goal_m: [0.1, 0.0], mode: PlanMode::SwingFree }).unwrap();
    assert!(plan.duration_s > 0.5);
    let y0 = start.alpha.y.alpha_rad;
    let n = (plan.duration_s / 1e-3).ceil() as usize;
    let worst = (0..=n).map(|i| (plan.trajectory.sample(i as f64 * 1e-3).y.alpha_rad - y0).abs()).fold(0.0, f64::max);
    assert_eq!(worst, 0.0, "y moved by {worst:e} rad on a move along x");
}

#[test]
fn a_swinging_load_is_still_brought_to_rest_at_its_own_position() {
    let (planner, mut start) = planner_and_start(0.0, 0.0);
    start.swing.phi_y_rad = 0.05;
    let plan = planner.plan(&PlanRequest { start, goal_m: [0.0, 0.0], mode: PlanMode::SwingFree }).unwrap();
    assert!(plan.duration_s > 0.5, "a swinging load needs a move to damp it: {} s", plan.duration_s);
    assert!(plan.evaluation.end_amplitude_m <= planner.params().residual_tol_m, "{:?}", plan.evaluation);
}
