//! Errors, not panics: requests that cannot be served give errors that name the constraint.

use cbrc_model::config::CraneConfig;
use cbrc_planner::{CraneState, PlanMode, PlanRequest, Planner, PlannerError, PlannerParams};
use proptest::prelude::*;

fn planner() -> Planner {
    Planner::new(&CraneConfig::prototype(), PlannerParams::default()).unwrap()
}

#[test]
fn goal_outside_the_workspace() {
    let p = planner();
    let start = CraneState::at_rest(p.model(), 0.0, 0.0).unwrap();
    let e = p.plan(&PlanRequest { start, goal_m: [0.5, 0.0], mode: PlanMode::SwingFree }).unwrap_err();
    assert!(matches!(e, PlannerError::OutsideWorkspace { which: "goal", axis: "x", .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.contains("goal x = 0.5 m") && msg.contains("[-0.35, 0.35]"), "{msg}");
    let e = p.plan(&PlanRequest { start, goal_m: [0.0, f64::NAN], mode: PlanMode::Robust }).unwrap_err();
    assert!(matches!(e, PlannerError::OutsideWorkspace { axis: "y", .. }), "{e}");
    assert!(CraneState::at_rest(p.model(), -0.36, 0.0).is_err());
}

#[test]
fn tension_limits_that_cannot_be_met_at_rest() {
    let mut cfg = CraneConfig::prototype();
    cfg.limits.tension_min_n = 2.0;
    let p = Planner::new(&cfg, PlannerParams::default()).unwrap();
    // At x = 0.35 cable 1 of HMCM 3 carries about 1.7 N at rest.
    let start = CraneState::at_rest(p.model(), 0.0, 0.0).unwrap();
    let e = p.plan(&PlanRequest { start, goal_m: [0.35, 0.0], mode: PlanMode::SwingFree }).unwrap_err();
    match &e {
        PlannerError::StaticTension { module, cable, min_n, .. } => {
            assert_eq!((*module, *cable, *min_n), ("HMCM 3", 1, 2.0), "{e}")
        }
        other => panic!("unexpected {other}"),
    }
    assert!(e.to_string().contains("tension_min_n") && e.to_string().contains("step ripple 0.000 N"), "{e}");
}

#[test]
fn swing_bound_too_small_is_named() {
    // Any bound can be met by moving slowly enough; 0.1 mrad needs more than the longest
    // horizon searched (the time-optimal duration × 3 plus 4 swing periods).
    let params = PlannerParams { swing_max_rad: 1e-4, ..PlannerParams::default() };
    let p = Planner::new(&CraneConfig::prototype(), params).unwrap();
    let start = CraneState::at_rest(p.model(), -0.3, 0.0).unwrap();
    let e = match p.plan(&PlanRequest { start, goal_m: [0.3, 0.0], mode: PlanMode::SwingFree }) {
        Ok(plan) => panic!("planned {} s", plan.duration_s),
        Err(e) => e,
    };
    match &e {
        PlannerError::Infeasible { constraint, .. } => assert_eq!(constraint, "swing bound", "{e}"),
        other => panic!("unexpected {other}"),
    }
}

/// A start value that is not finite (a diverged estimate) is refused as such, naming the field
/// and axis, in every mode: no comparison-based limit check lets a NaN through or calls it
/// "outside a limit".
#[test]
fn a_start_state_that_is_not_finite_names_its_field() {
    let p = planner();
    let at_rest = CraneState::at_rest(p.model(), 0.0, 0.0).unwrap();
    type Set = dyn Fn(&mut CraneState);
    let cases: [(&Set, &str, &str); 5] = [
        (&|s| s.alpha.x.alpha_rad = f64::NAN, "x", "alpha (rad)"),
        (&|s| s.alpha.y.dalpha_rad_s = f64::INFINITY, "y", "dalpha (rad/s)"),
        (&|s| s.alpha.x.ddalpha_rad_s2 = f64::NEG_INFINITY, "x", "ddalpha (rad/s^2)"),
        (&|s| s.swing.phi_y_rad = f64::NAN, "y", "swing angle (rad)"),
        (&|s| s.swing.dphi_x_rad_s = f64::NAN, "x", "swing rate (rad/s)"),
    ];
    for (set, axis, field) in cases {
        let mut start = at_rest;
        set(&mut start);
        for mode in PlanMode::ALL {
            let e = p.plan(&PlanRequest { start, goal_m: [0.1, 0.0], mode }).unwrap_err();
            match &e {
                PlannerError::StartNotFinite { axis: a, field: f, value } => {
                    assert_eq!((*a, *f), (axis, field), "{mode:?}: {e}");
                    assert!(!value.is_finite());
                }
                other => panic!("{mode:?}: {field} on {axis}: unexpected {other}"),
            }
            assert!(e.to_string().contains(field) && e.to_string().contains("not a finite number"), "{e}");
        }
    }
}

#[test]
fn bad_start_states_and_parameters() {
    let p = planner();
    let mut start = CraneState::at_rest(p.model(), 0.0, 0.0).unwrap();
    start.alpha.x.dalpha_rad_s = 1e3;
    let e = p.plan(&PlanRequest { start, goal_m: [0.1, 0.0], mode: PlanMode::SwingFree }).unwrap_err();
    assert!(matches!(e, PlannerError::StartOutsideLimits { axis: "x", .. }), "{e}");
    // Shaping needs a start at rest.
    start.alpha.x.dalpha_rad_s = 1.0;
    let e = p.plan(&PlanRequest { start, goal_m: [0.1, 0.0], mode: PlanMode::Zv }).unwrap_err();
    assert!(matches!(e, PlannerError::Unsupported { .. }), "{e}");
    let mut s2 = CraneState::at_rest(p.model(), 0.0, 0.0).unwrap();
    s2.swing.phi_y_rad = 1.0;
    let e = p.plan(&PlanRequest { start: s2, goal_m: [0.1, 0.0], mode: PlanMode::SwingFree }).unwrap_err();
    assert!(e.to_string().contains("swing angle"), "{e}");
    // Below the bound now, but swinging through it: refused whatever the phase.
    let omega = p.model().axis(cbrc_model::config::Axis::Y).swing.omega_rad_s();
    for phase in [0.4, 1.5, 2.5] {
        let mut s3 = CraneState::at_rest(p.model(), 0.0, 0.0).unwrap();
        let amplitude = 1.05 * PlannerParams::default().swing_max_rad;
        s3.swing.phi_y_rad = amplitude * f64::cos(phase);
        s3.swing.dphi_y_rad_s = -amplitude * omega * f64::sin(phase);
        let e = p.plan(&PlanRequest { start: s3, goal_m: [0.1, 0.0], mode: PlanMode::SwingFree }).unwrap_err();
        assert!(matches!(e, PlannerError::StartSwingAmplitude { axis: "y", .. }), "phase {phase}: {e}");
        // It reaches the operator whole in a command reply (cbrc_shm_schema::REPLY_TEXT_BYTES, 120).
        assert!(e.to_string().len() <= 120, "{} bytes: {e}", e.to_string().len());
    }
    for bad in [
        PlannerParams { grid_steps: 3, ..PlannerParams::default() },
        PlannerParams { swing_max_rad: f64::NAN, ..PlannerParams::default() },
        PlannerParams { robust_length_fraction: -0.1, ..PlannerParams::default() },
    ] {
        let e = Planner::new(&CraneConfig::prototype(), bad).unwrap_err();
        assert!(matches!(e, PlannerError::Parameter { .. }), "{e}");
    }
}

/// At rest at the goal without swing: the empty plan, no QP.
#[test]
fn nothing_to_do() {
    let p = planner();
    let start = CraneState::at_rest(p.model(), 0.1, -0.1).unwrap();
    let plan = p.plan(&PlanRequest { start, goal_m: [0.1, -0.1], mode: PlanMode::SwingFree }).unwrap();
    assert_eq!(plan.qp_solves, 0);
    assert!(plan.duration_s < 0.01);
    assert!(plan.evaluation.residual_swing_m < 1e-9);
}

fn limits_scaled(scale: [f64; 3]) -> CraneConfig {
    let mut cfg = CraneConfig::prototype();
    for a in [&mut cfg.axes.x, &mut cfg.axes.y] {
        a.dalpha_max_rad_s *= scale[0];
        a.ddalpha_max_rad_s2 *= scale[1];
        a.jerk_max_rad_s3 *= scale[2];
    }
    cfg
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    /// Random starts, goals (some outside the workspace) and limits: every mode returns a
    /// plan that ends at rest at the goal within the limits, or an error; never a panic.
    #[test]
    fn no_panic_on_random_requests(
        from in prop::array::uniform2(-0.4f64..0.4),
        to in prop::array::uniform2(-0.4f64..0.4),
        scale in prop::array::uniform3(0.05f64..3.0),
        mode_i in 0usize..5,
    ) {
        let cfg = limits_scaled(scale);
        let p = Planner::new(&cfg, PlannerParams::default()).unwrap();
        let mode = PlanMode::ALL[mode_i];
        let Ok(start) = CraneState::at_rest(p.model(), from[0], from[1]) else { return Ok(()) };
        match p.plan(&PlanRequest { start, goal_m: to, mode }) {
            Ok(plan) => {
                let last = plan.trajectory.knots.last().copied().unwrap();
                for (axis, s) in [(cbrc_model::config::Axis::X, last.x), (cbrc_model::config::Axis::Y, last.y)] {
                    let goal = p.model().axis(axis).alpha_of(if axis == cbrc_model::config::Axis::X { to[0] } else { to[1] }, "goal").unwrap();
                    prop_assert!((s.alpha_rad - goal).abs() < 1e-3, "{mode}: end {} vs goal {goal}", s.alpha_rad);
                    prop_assert!(s.dalpha_rad_s.abs() < 1e-3 && s.ddalpha_rad_s2.abs() < 1e-2);
                }
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}
