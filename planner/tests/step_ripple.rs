//! The step-ripple model of the planner (`AxisModel::step_ripple_n`) against an independent
//! finite difference of the cable lengths and against the plant's ringing after one motor
//! step from rest; the planner's use of it (`step_ripple_factor`): the taut box, the refused
//! goals and the plans' tensions less the ripple.

use cbrc_model::config::{Axis, CraneConfig};
use cbrc_model::elastic::free_lengths_m;
use cbrc_model::hmcm::ArcModel;
use cbrc_planner::error::PlannerError;
use cbrc_planner::params::{PlanMode, PlannerParams};
use cbrc_planner::planner::{CraneState, PlanRequest, Planner};
use cbrc_planner::plant_eval::{one_step_from_rest, plant_params};

fn planner(factor: f64) -> Planner {
    let params = PlannerParams { step_ripple_factor: factor, ..PlannerParams::default() };
    Planner::new(&CraneConfig::prototype(), params).unwrap()
}

#[test]
fn ripple_is_the_stretch_change_of_one_step() {
    let cfg = CraneConfig::prototype();
    let p = planner(1.0);
    for axis in [Axis::X, Axis::Y] {
        let a = p.model().axis(axis);
        let mc = cfg.modules.get(axis);
        let da = cfg.axes.get(axis).drum_rad_per_step();
        for x in [-0.3, -0.1, 0.0, 0.17, 0.33] {
            let alpha = a.alpha_of(x, "test").unwrap();
            // Cable 1's free length changes by the wound length g(α ± Δα/2) (a central
            // difference over one step), cable 2's by r1 Δα.
            let g = |al: f64| a.geom.wound_cable(al, ArcModel::Exact).unwrap().v;
            let du1 = (g(alpha + 0.5 * da) - g(alpha - 0.5 * da)).abs();
            let du2 = a.geom.crd_radius_m * da;
            let (l1, l2) = free_lengths_m(&a.geom, alpha).unwrap();
            let want = [mc.cable_ea_n / l1 * du1, mc.cable_ea_n / l2 * du2];
            let got = a.step_ripple_n(x);
            for c in 0..2 {
                assert!(
                    (got[c] - want[c]).abs() < 2e-3 * want[c],
                    "{axis:?} x {x} cable {}: {got:?} vs {want:?}",
                    c + 1
                );
            }
        }
    }
}

/// The lowest tension of each cable over 0.5 s after one step of `axis` from rest at `(x, y)`,
/// below its settled value (N).
fn plant_drop_after_one_step(x: f64, y: f64, axis: usize, dir: i64) -> [f64; 6] {
    let pp = plant_params(&CraneConfig::prototype()).unwrap();
    let st = CraneState::at_rest(planner(0.0).model(), x, y).unwrap();
    let axis = if axis == 0 { Axis::X } else { Axis::Y };
    let (settled, low) = one_step_from_rest(&pp, &st, axis, dir).unwrap();
    std::array::from_fn(|c| settled[c] - low[c])
}

#[test]
fn ripple_bounds_the_plants_ringing_within_its_stated_accuracy() {
    // Where no cable slackens (the drop is not clipped at 0 N): the plant's worst dip over both
    // step directions is 0.6 to 1.15 times the model's ripple, the accuracy the README states.
    let p = planner(1.0);
    for (x, y) in [(-0.2, 0.0), (0.0, 0.0), (0.15, 0.0), (0.0, -0.25), (0.0, 0.2)] {
        let ripple = p.model().step_ripple_n(x, y);
        for (axis, cables) in [(0usize, 4..6), (1, 0..4)] {
            let d = [plant_drop_after_one_step(x, y, axis, 1), plant_drop_after_one_step(x, y, axis, -1)];
            for c in cables {
                let ratio = d[0][c].max(d[1][c]) / ripple[c];
                assert!((0.6..=1.15).contains(&ratio), "({x}, {y}) axis {axis} cable {c}: ratio {ratio:.3}");
            }
        }
    }
}

#[test]
fn taut_box_and_refused_goals_follow_the_factor() {
    let off = planner(0.0).taut_box_m().unwrap().unwrap();
    assert_eq!(off, [[-0.35, 0.35], [-0.35, 0.35]], "without the ripple every static tension is ≥ 1.7 N");
    let p = planner(1.0);
    let [[x_lo, x_hi], [y_lo, y_hi]] = p.taut_box_m().unwrap().unwrap();
    // HMCM 3's cable 1 (the VRD's) carries little near +x and its lever arm grows there.
    assert!(x_hi > 0.15 && x_hi < 0.25 && x_lo < -0.2 && x_lo > -0.35, "x {x_lo}..{x_hi}");
    assert!(y_hi > 0.15 && y_hi < 0.3 && y_lo <= -0.3, "y {y_lo}..{y_hi}");
    let start = CraneState::at_rest(p.model(), 0.0, 0.0).unwrap();
    let e = p.plan(&PlanRequest { start, goal_m: [0.3, 0.0], mode: PlanMode::SwingFree }).unwrap_err();
    match &e {
        PlannerError::StaticTension { module, cable, ripple_n, .. } => {
            assert_eq!((*module, *cable), ("HMCM 3", 1), "{e}");
            assert!(*ripple_n > 2.0, "{e}");
        }
        other => panic!("unexpected {other}"),
    }
    assert!(e.to_string().contains("step ripple"), "{e}");
    // Inside the box the plan keeps every cable its ripple above tension_min_n on the model.
    let plan = p.plan(&PlanRequest { start, goal_m: [x_hi, y_hi], mode: PlanMode::SwingFree }).unwrap();
    assert!(plan.evaluation.min_rippled_tension_n >= p.model().tension_min_n, "{:?}", plan.evaluation);
    // The margin costs time, never saves it.
    let plain = planner(0.0).plan(&PlanRequest { start, goal_m: [x_hi, y_hi], mode: PlanMode::SwingFree }).unwrap();
    assert!(plain.duration_s <= plan.duration_s * (1.0 + 1e-3), "{} vs {}", plain.duration_s, plan.duration_s);
    assert!(plain.evaluation.min_tension_n < plan.evaluation.min_tension_n + 1e-9);
}

/// Robust mode covers a load `robust_mass_fraction` lighter and heavier; the step ripple does
/// not scale with the load, its static tension does. So with the ripple counted its taut box
/// ends earlier towards +x than the swing-free one, a goal between the two is refused at once naming the
/// lighter load (before, the search ran to its longest horizon and gave up on "the tension
/// constraint"), and a move to the robust box's corner plans. Without the ripple both boxes
/// are the whole working area.
#[test]
fn robust_mode_keeps_its_lightest_load_taut() {
    let off = planner(0.0);
    assert_eq!(off.taut_box_for_m(PlanMode::Robust).unwrap(), off.taut_box_m().unwrap());
    let p = planner(1.0);
    let swing_free = p.taut_box_m().unwrap().unwrap();
    let robust = p.taut_box_for_m(PlanMode::Robust).unwrap().unwrap();
    // Near +x, where HMCM 3's cable 1 carries little, the lighter load's box ends earlier.
    // (Each box is grown greedily side by side, so its other sides may differ either way.)
    assert!(robust[0][1] < swing_free[0][1] - 0.02, "{robust:?} against {swing_free:?}");

    let start = CraneState::at_rest(p.model(), 0.0, 0.0).unwrap();
    let between = [swing_free[0][1], 0.0];
    assert!(p.plan(&PlanRequest { start, goal_m: between, mode: PlanMode::SwingFree }).is_ok());
    let e = p.plan(&PlanRequest { start, goal_m: between, mode: PlanMode::Robust }).unwrap_err();
    let light = p.model().load_mass_kg * (1.0 - p.params().robust_mass_fraction);
    match &e {
        PlannerError::StaticTension { which, mass_kg, .. } => {
            assert!(*which == "path" || *which == "goal", "{e}");
            assert!((mass_kg - light).abs() < 1e-12, "{e}");
        }
        other => panic!("unexpected {other}"),
    }
    assert!(e.to_string().contains("kg load"), "{e}");

    let corner = [robust[0][1], robust[1][1]];
    let plan = p.plan(&PlanRequest { start, goal_m: corner, mode: PlanMode::Robust }).unwrap();
    assert!(plan.evaluation.min_rippled_tension_n >= p.model().tension_min_n, "{:?}", plan.evaluation);
}

#[test]
fn taut_profile_is_the_static_tension_less_the_unscaled_ripple() {
    // The profile ignores step_ripple_factor: the same at 0 and 1.
    let (off, on) = (planner(0.0), planner(1.0));
    for axis in [Axis::X, Axis::Y] {
        let a = off.taut_profile(axis, 8).unwrap();
        assert_eq!(a, on.taut_profile(axis, 8).unwrap());
        let m = off.model();
        for p in &a {
            let ripple = m.one_step_ripple_n(p.x_m, p.y_m);
            assert_eq!(p.ripple_n, ripple[p.cable]);
            assert!((p.margin_n - (p.static_n - p.ripple_n - m.tension_min_n)).abs() < 1e-12);
            // The named cable has the least margin of the six.
            let k = cbrc_planner::dynamics::KinematicState { x_m: p.x_m, y_m: p.y_m, ..Default::default() };
            let t = cbrc_planner::dynamics::cable_tensions(
                m,
                &cbrc_planner::dynamics::SwingParams::nominal(m),
                m.load_mass_kg,
                &k,
                &cbrc_planner::dynamics::SwingState::default(),
                m.frame_half_width_m,
            )
            .unwrap();
            for (c, (tc, rc)) in t.cables_n.iter().zip(ripple).enumerate() {
                assert!(tc - rc - m.tension_min_n >= p.margin_n - 1e-12, "cable {c} at {p:?}");
            }
        }
    }
    assert!(matches!(off.taut_profile(Axis::X, 1), Err(PlannerError::Parameter { name: "points", .. })));
}

#[test]
fn constant_rate_stepping_rejects_bad_arguments_and_pumps_the_mode_it_matches() {
    use cbrc_planner::plant_eval::constant_rate_lowest;
    let cfg = CraneConfig::prototype();
    let pp = plant_params(&cfg).unwrap();
    let p = planner(0.0);
    let centre = CraneState::at_rest(p.model(), 0.0, 0.0).unwrap();
    for (direction, rate) in [(0, 10.0), (2, 10.0), (1, 0.0), (1, -5.0), (1, f64::NAN), (1, 2e4)] {
        let err = constant_rate_lowest(&pp, &centre, Axis::X, direction, rate).unwrap_err();
        assert!(matches!(err, PlannerError::Parameter { .. }), "{direction}, {rate}: {err}");
    }
    // x's cable mode rings at about 25 Hz at the centre (`design resonance`'s test measures it):
    // stepping at that rate slackens a cable, at twice it none goes near tension_min_n.
    let (one_step_settled, one_step_lowest) = one_step_from_rest(&pp, &centre, Axis::X, 1).unwrap();
    let resonant = constant_rate_lowest(&pp, &centre, Axis::X, 1, 25.0).unwrap();
    let fast = constant_rate_lowest(&pp, &centre, Axis::X, 1, 50.0).unwrap();
    let min = |t: [f64; 6]| t.iter().copied().fold(f64::INFINITY, f64::min);
    let tmin = p.model().tension_min_n;
    assert!(min(resonant) < tmin, "at 25 steps/s: {resonant:?}");
    assert!(min(fast) > tmin + 1.0 && min(one_step_lowest) > tmin + 1.0, "{fast:?} {one_step_lowest:?}");
    assert!(min(one_step_settled) > min(one_step_lowest));
}

/// A goal where one step can ring a cable below tension_min_n gets a warning naming the cable
/// and how far below (the planner process adds it to a move's reply); a goal with margin none.
/// The warning is the taut profile's sign, and the plant agrees: one step from rest at the
/// warned goal takes that cable below tension_min_n.
#[test]
fn a_goal_where_one_step_can_slacken_a_cable_is_warned_about() {
    let p = planner(0.0);
    assert_eq!(p.goal_step_warning([0.0, 0.0]).unwrap(), None);
    let end = [p.model().axis(Axis::X).working_max_m, 0.0];
    let point = p.taut_point(end[0], end[1]).unwrap();
    assert!(point.margin_n < 0.0, "{point:?}");
    let w = p.goal_step_warning(end).unwrap().expect("a warning at the x span end");
    assert!(w.contains("HMCM 3 cable") && w.contains(&format!("{:.2} N below tension_min_n", -point.margin_n)), "{w}");
    // Every point of the profile agrees with taut_point, and the warning with its sign.
    for q in p.taut_profile(Axis::X, 9).unwrap() {
        assert_eq!(q, p.taut_point(q.x_m, q.y_m).unwrap());
        assert_eq!(p.goal_step_warning([q.x_m, q.y_m]).unwrap().is_some(), q.margin_n < 0.0, "{q:?}");
    }
    // On the plant, one x step from rest there takes the warned cable below tension_min_n.
    let pp = plant_params(&CraneConfig::prototype()).unwrap();
    let st = CraneState::at_rest(p.model(), end[0], end[1]).unwrap();
    let lowest = [1, -1].map(|dir| one_step_from_rest(&pp, &st, Axis::X, dir).unwrap().1[point.cable]);
    assert!(lowest[0].min(lowest[1]) < p.model().tension_min_n, "{lowest:?} at {end:?}");
}
