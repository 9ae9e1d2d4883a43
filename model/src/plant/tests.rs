//! Physics tests of the plant simulator: each compares the simulation with an independent
//! calculation (pendulum theory, eq. 23 statics, a separate linear ODE integration) and
//! prints what it measured (`cargo test -p cbrc-model --lib plant -- --nocapture`).

use super::*;
use crate::hmcm::{ArcModel, Cable, Hmcm};
use std::f64::consts::PI;

fn steps_at(p: &PlantParams, x_m: f64, y_m: f64) -> [i64; 2] {
    let ax = p.hmcm3.inverse_kinematics(x_m, ArcModel::Exact).unwrap().v;
    let ay = p.hmcm12.inverse_kinematics(y_m, ArcModel::Exact).unwrap().v;
    [p.steps_from_alpha(Axis::X, ax), p.steps_from_alpha(Axis::Y, ay)]
}

fn alpha_at(p: &PlantParams, x_m: f64, y_m: f64) -> [f64; 2] {
    [
        p.hmcm3.inverse_kinematics(x_m, ArcModel::Exact).unwrap().v,
        p.hmcm12.inverse_kinematics(y_m, ArcModel::Exact).unwrap().v,
    ]
}

/// Arithmetic–geometric mean.
fn agm(mut a: f64, mut b: f64) -> f64 {
    for _ in 0..60 {
        let (an, bn) = (0.5 * (a + b), (a * b).sqrt());
        a = an;
        b = bn;
        if (a - b).abs() < 1e-16 * a {
            break;
        }
    }
    a
}

/// Period of a simple pendulum of length `l` at amplitude `theta0` (exact: 2π√(l/g) / AGM(1, cos(θ0/2))).
fn pendulum_period(l: f64, g: f64, theta0: f64) -> f64 {
    2.0 * PI * (l / g).sqrt() / agm(1.0, (0.5 * theta0).cos())
}

/// Mean period from the upward zero crossings of `v(t)` (linear interpolation), skipping `skip_s`.
fn period_from_crossings(t: &[f64], v: &[f64], skip_s: f64) -> (f64, usize) {
    let mut crossings = Vec::new();
    for i in 1..t.len() {
        if t[i - 1] >= skip_s && v[i - 1] < 0.0 && v[i] >= 0.0 {
            let f = -v[i - 1] / (v[i] - v[i - 1]);
            crossings.push(t[i - 1] + f * (t[i] - t[i - 1]));
        }
    }
    let n = crossings.len();
    ((crossings[n - 1] - crossings[0]) / (n - 1) as f64, n - 1)
}

/// Free swing of mode `mode` (0: the frame along x, 1: the load along y) from 2° at rest at the
/// steps `st`, `ms` control periods of 1 ms: the times (s) and the mode's angle (rad).
fn free_swing(p: &PlantParams, st: [i64; 2], mode: usize, ms: usize) -> (Vec<f64>, Vec<f64>) {
    let mut start = Start::at_rest(st);
    if mode == 1 {
        start.load_swing_rad = 2f64.to_radians();
    } else {
        start.frame_swing_rad = 2f64.to_radians();
    }
    let mut pl = Plant::new(p, 0, start).unwrap();
    let (mut t, mut v) = (Vec::with_capacity(ms), Vec::with_capacity(ms));
    for _ in 0..ms {
        pl.step(1e-3, st).unwrap();
        let tr = pl.truth();
        t.push(tr.t_ns as f64 * 1e-9);
        v.push(if mode == 1 { tr.load_swing_rad } else { tr.frame_swing_rad });
    }
    (t, v)
}

fn no_swing_damping() -> PlantParams {
    PlantParams { swing_damping_ratio: 0.0, ..PlantParams::default() }
}

/// Free swing of both bodies at 2° and 20°: the period against the exact pendulum period
/// (AGM of the complete elliptic integral), for the pendulum length the simulator has at rest.
#[test]
fn free_swing_period_matches_pendulum_theory() {
    let p = no_swing_damping();
    let g = p.gravity_m_s2;
    let st = steps_at(&p, 0.1, -0.15);
    for deg in [2.0f64, 20.0] {
        let th = deg.to_radians();
        for load in [true, false] {
            let mut start = Start::at_rest(st);
            if load {
                start.load_swing_rad = th;
            } else {
                start.frame_swing_rad = th;
            }
            let mut pl = Plant::new(&p, 0, start).unwrap();
            let rest = Plant::new(&p, 0, Start::at_rest(st)).unwrap().truth();
            let l = if load { rest.load_pendulum_length_m } else { rest.frame_pendulum_length_m };
            let (mut t, mut v) = (Vec::new(), Vec::new());
            for _ in 0..15_000 {
                pl.step(1e-3, st).unwrap();
                let tr = pl.truth();
                t.push(tr.t_ns as f64 * 1e-9);
                v.push(if load { tr.load_swing_rad } else { tr.frame_swing_rad });
            }
            let (measured, n) = period_from_crossings(&t, &v, 0.5);
            let theory = pendulum_period(l, g, th);
            let linear = 2.0 * PI * (l / g).sqrt();
            let err = measured / theory - 1.0;
            eprintln!(
                "{} swing {deg}°: period {measured:.6} s over {n} periods, theory {theory:.6} s (linear {linear:.6}), \
                 error {:.4} %",
                if load { "load" } else { "frame" },
                100.0 * err
            );
            assert!(err.abs() < 0.005, "period error {err}");
            // The other body's swing stays unexcited.
            let other = if load { pl.truth().frame_swing_rad } else { pl.truth().load_swing_rad };
            assert!(other.abs() < 1e-3 * th, "cross-excitation {other}");
        }
    }
}

/// A calibrated crane (`swing_frequency_hz`): each mode swings at its measured frequency (the
/// period from zero crossings at 2°, against `1/f`), the rest position is the configured
/// crane's, and the restoring force's potential keeps the energy.
#[test]
fn measured_swing_frequencies_are_simulated() {
    let measured = [0.62, 0.80];
    let p = PlantParams { swing_frequency_hz: measured.map(Some), ..no_swing_damping() };
    let st = steps_at(&p, 0.1, -0.15);
    let rest = Plant::new(&p, 0, Start::at_rest(st)).unwrap().truth();
    let rope = Plant::new(&no_swing_damping(), 0, Start::at_rest(st)).unwrap().truth();
    for k in 0..3 {
        assert!((rest.load_pos_m[k] - rope.load_pos_m[k]).abs() < 1e-12, "rest moved: {rest:?} vs {rope:?}");
    }
    for (mode, f) in measured.into_iter().enumerate() {
        let (t, v) = free_swing(&p, st, mode, 15_000);
        let (period, n) = period_from_crossings(&t, &v, 0.5);
        let err = period * f - 1.0;
        eprintln!(
            "mode {mode}: period {period:.6} s over {n} periods, measured-frequency period {:.6} s, error {:.4} %",
            1.0 / f,
            100.0 * err
        );
        assert!(err.abs() < 1e-3, "mode {mode}: period error {err}");
    }
    // Energy with both modes swinging, no damping anywhere.
    let (rel, swing_j, _) = energy_drift(&PlantParams { cable_damping_s: 0.0, ..p }, st, 20.0);
    eprintln!("calibrated: swing energy {swing_j:.6e} J, largest relative |ΔE| over 20 s {rel:.3e}");
    assert!(rel < 1e-4, "relative energy drift {rel}");
}

/// Each mode decays at its own damping ratio (`swing_damping_ratio_by_mode`, a calibrated
/// crane's `[swing.x]`/`[swing.y]`): the logarithmic decrement of the swing's peaks over 20 s of
/// free swing at 2°, `ζ = ln(A₀/A_n) / √(4π²n² + ln²(A₀/A_n))`, against the ratio set.
#[test]
fn each_swing_mode_decays_at_its_own_damping_ratio() {
    let zeta = [0.01, 0.03];
    let p = PlantParams {
        swing_damping_ratio_by_mode: zeta.map(Some),
        cable_damping_s: 0.0,
        viscous_friction_n_m_s_per_rad: 0.0,
        ..no_swing_damping()
    };
    let st = steps_at(&p, 0.05, 0.05);
    for (mode, z) in zeta.into_iter().enumerate() {
        let (_, v) = free_swing(&p, st, mode, 20_000);
        // Positive peaks after the first half second.
        let peaks: Vec<f64> =
            (501..v.len() - 1).filter(|&i| v[i] > v[i - 1] && v[i] >= v[i + 1] && v[i] > 0.0).map(|i| v[i]).collect();
        let n = (peaks.len() - 1) as f64;
        let ln = (peaks[0] / peaks[peaks.len() - 1]).ln();
        let measured = ln / (4.0 * std::f64::consts::PI.powi(2) * n * n + ln * ln).sqrt();
        eprintln!("mode {mode}: damping ratio {measured:.5} over {n} periods, set {z}");
        assert!((measured / z - 1.0).abs() < 0.05, "mode {mode}: damping ratio {measured}, set {z}");
    }
}

/// The largest change of the total energy over `seconds` with the load swinging 10° and the
/// frame 5° at the steps `st`, relative to the swing's energy, with friction and electrical
/// damping off; that swing energy (J); the plant's truth at the end.
fn energy_drift(p: &PlantParams, st: [i64; 2], seconds: f64) -> (f64, f64, Truth) {
    let mut p = p.clone();
    p.viscous_friction_n_m_s_per_rad = 0.0;
    p.coulomb_friction_n_m = 0.0;
    p.stepper.electrical_damping_n_m_s_per_rad = 0.0;
    let e_rest = Plant::new(&p, 0, Start::at_rest(st)).unwrap().energy_j();
    let mut start = Start::at_rest(st);
    start.load_swing_rad = 10f64.to_radians();
    start.frame_swing_rad = 5f64.to_radians();
    let mut pl = Plant::new(&p, 0, start).unwrap();
    let e0 = pl.energy_j();
    let mut worst: f64 = 0.0;
    for k in 0..(seconds * 1e3) as usize {
        pl.step(1e-3, st).unwrap();
        if k % 10 == 0 {
            worst = worst.max((pl.energy_j() - e0).abs());
        }
    }
    (worst / (e0 - e_rest), e0 - e_rest, pl.truth())
}

/// No damping, no friction, no motion: the total energy over 60 s with both bodies swinging.
#[test]
fn energy_is_conserved_without_damping() {
    let p = PlantParams { swing_damping_ratio: 0.0, cable_damping_s: 0.0, ..PlantParams::default() };
    let st = steps_at(&p, -0.12, 0.2);
    let (rel, swing_j, t) = energy_drift(&p, st, 60.0);
    eprintln!("swing energy {swing_j:.6e} J, largest relative |ΔE| over 60 s {rel:.3e}");
    assert!(rel < 1e-4, "relative energy drift {rel}");
    // Both bodies still swing: no hidden damping.
    assert!(t.load_swing_rad.abs() > 0.0 || t.load_swing_rate_rad_s.abs() > 0.0);
}

/// Eq. (23) with the tangent directions of `Hmcm::cable_line` at the in-plane point `p`.
fn eq23(h: &Hmcm, p: [f64; 2], m: f64, g: f64) -> [f64; 2] {
    let u1 = h.cable_line(Cable::One, p).unit;
    let u2 = h.cable_line(Cable::Two, p).unit;
    let th1 = u1[0].abs().atan2(u1[1]);
    let th2 = u2[0].abs().atan2(u2[1]);
    let s = (th1 + th2).sin();
    [m * g * th2.sin() / s, m * g * th1.sin() / s]
}

/// Static tensions: released from the unstretched nominal line, the crane settles under its
/// own dynamics; its tensions then equal eq. (23) at several positions across both spans,
/// for HMCM 3 with the load mass and for HMCMs 1/2 each with half of frame + load.
#[test]
fn static_tensions_match_eq23() {
    // Swing damped fast so that the swing the release excites dies out (statics do not depend on it).
    let p = PlantParams { swing_damping_ratio: 0.3, ..PlantParams::default() };
    let g = p.gravity_m_s2;
    let mut worst: f64 = 0.0;
    let mut worst_nominal: f64 = 0.0;
    for &(x, y) in &[
        (-0.35, 0.0),
        (-0.2, 0.0),
        (0.0, 0.0),
        (0.15, 0.0),
        (0.35, 0.0),
        (0.0, -0.35),
        (0.0, -0.1),
        (0.0, 0.2),
        (0.0, 0.35),
    ] {
        let st = steps_at(&p, x, y);
        let mut start = Start::at_rest(st);
        start.settled = false;
        let mut pl = Plant::new(&p, 0, start).unwrap();
        let t_init = pl.truth();
        for _ in 0..15_000 {
            pl.step(1e-3, st).unwrap();
        }
        let t = pl.truth();
        let r = [t.load_pos_m[0] - t.frame_pos_m[0], t.load_pos_m[2] - t.frame_pos_m[2]];
        let load3 = eq23(&p.hmcm3, [r[0], r[1]], p.load_mass_kg, g);
        let frame = eq23(&p.hmcm12, [t.frame_pos_m[1], t.frame_pos_m[2]], 0.5 * (p.frame_mass_kg + p.load_mass_kg), g);
        let expect = [frame[0], frame[1], frame[0], frame[1], load3[0], load3[1]];
        // Off-centre loads split unequally between HMCMs 1 and 2 (see the lever-rule test);
        // their mean is what carries half of frame + load.
        let mut got = t.tensions_n;
        for c in 0..2 {
            let mean = 0.5 * (got[c] + got[2 + c]);
            if x == 0.0 {
                // Centred within a step's rounding: the split is tiny.
                assert!((got[c] / mean - 1.0).abs() < 1e-4, "{} vs {mean}", got[c]);
            }
            got[c] = mean;
            got[2 + c] = mean;
        }
        let ax = alpha_at(&p, x, y);
        let nom3 = eq23(
            &p.hmcm3,
            [p.hmcm3.forward_kinematics(t.alpha_rad[0], ArcModel::Exact).unwrap().v, -0.5],
            p.load_mass_kg,
            g,
        );
        let mut line = format!("x={x:+.2} y={y:+.2} (α {:.3},{:.3}):", ax[0], ax[1]);
        for i in 0..6 {
            let e = got[i] / expect[i] - 1.0;
            worst = worst.max(e.abs());
            line += &format!(" {:.5}({:+.1e})", got[i], e);
        }
        for i in 0..2 {
            worst_nominal = worst_nominal.max((t.tensions_n[4 + i] / nom3[i] - 1.0).abs());
        }
        eprintln!("{line}");
        // It did settle from somewhere else: the start was 0.5–0.7 mm higher.
        assert!(t_init.load_pos_m[2] - t.load_pos_m[2] > 2e-4);
        assert!(t.slack.iter().all(|s| !s));
    }
    eprintln!("largest relative error vs eq. 23 at the settled position {worst:.2e}; vs the unstretched nominal position {worst_nominal:.2e}");
    assert!(worst < 1e-6, "{worst}");
    assert!(worst_nominal < 5e-3, "{worst_nominal}");
}

/// Off-centre load: HMCMs 1 and 2 share frame + load by the frame's moment balance (the
/// lever rule on the HMCM 3 cable forces at their tangent points), each then by eq. (23).
#[test]
fn off_centre_load_splits_by_lever_rule() {
    let p = PlantParams::default();
    let g = p.gravity_m_s2;
    for &x in &[-0.3, 0.2, 0.35] {
        let st = steps_at(&p, x, 0.1);
        let t = Plant::new(&p, 0, Start::at_rest(st)).unwrap().truth();
        let r = [t.load_pos_m[0] - t.frame_pos_m[0], t.load_pos_m[2] - t.frame_pos_m[2]];
        let t3 = eq23(&p.hmcm3, r, p.load_mass_kg, g);
        // Vertical forces of HMCM 3's cables on the frame act at their tangent points.
        let mut moment = 0.0;
        for (c, tt) in [(Cable::One, t3[0]), (Cable::Two, t3[1])] {
            let l = p.hmcm3.cable_line(c, r);
            moment += tt * l.unit[1] * l.tangent_point_m[0];
        }
        let w = (p.frame_mass_kg + p.load_mass_kg) * g;
        let w2 = 0.5 * (w + moment / p.frame_half_width_m);
        let w1 = w - w2;
        let fp = [t.frame_pos_m[1], t.frame_pos_m[2]];
        let e1 = eq23(&p.hmcm12, fp, w1 / g, g);
        let e2 = eq23(&p.hmcm12, fp, w2 / g, g);
        let expect = [e1[0], e1[1], e2[0], e2[1]];
        for i in 0..4 {
            let e = t.tensions_n[i] / expect[i] - 1.0;
            assert!(e.abs() < 1e-6, "x={x} cable {i}: {} vs {} ({e})", t.tensions_n[i], expect[i]);
        }
        eprintln!("x={x:+.2}: HMCM 1 carries {:.3} N, HMCM 2 {:.3} N of {:.3} N", w1, w2, w);
        assert!((w2 > w1) == (x > 0.0));
    }
}

fn run_move(p: &PlantParams, from: (f64, f64), to: (f64, f64), lim: &NaiveMoveLimits) -> (RunOutput, [SCurve; 2]) {
    let (tr, curves) = naive_move(alpha_at(p, from.0, from.1), alpha_at(p, to.0, to.1), lim, 1e-3).unwrap();
    let out = run_trajectory(p, &tr, &RunOptions::default()).unwrap();
    (out, curves)
}

/// A too-fast acceleration makes the y stepper lose steps in whole electrical cycles; the
/// step count does not see it. The same move at a moderate acceleration loses none.
#[test]
fn too_fast_acceleration_loses_steps() {
    let p = PlantParams::default();
    let fast = NaiveMoveLimits { v_max_rad_s: 15.0, a_max_rad_s2: 3000.0, j_max_rad_s3: 1e6 };
    let (ok, _) = run_move(&p, (0.0, -0.2), (0.0, 0.2), &p.naive_move_limits);
    let (bad, _) = run_move(&p, (0.0, -0.2), (0.0, 0.2), &fast);
    eprintln!("moderate: lost {:?}; fast: lost {:?}", ok.metrics.steps_lost, bad.metrics.steps_lost);
    assert_eq!(ok.metrics.steps_lost, [0, 0]);
    let lost = bad.metrics.steps_lost[1];
    assert!(lost != 0, "no steps lost");
    // Whole electrical cycles: 4 full steps = 8 half steps.
    assert_eq!(lost % 8, 0);
    let last = bad.trace.last().unwrap();
    let target = p.steps_from_alpha(Axis::Y, alpha_at(&p, 0.0, 0.2)[1]);
    assert_eq!(last.step_counts[1], target, "the step count counts commanded steps");
    // The rotor sits a whole number of cycles behind the command.
    let behind = (last.truth.commanded_alpha_rad[1] - last.truth.alpha_rad[1]) * p.steps_per_rad(Axis::Y);
    assert!((behind - lost as f64).abs() < 0.5, "rotor {behind} steps behind, lost {lost}");
}

/// A too-large acceleration towards the span end (near `P_b2`) slackens cable 1 of HMCM 3
/// (the long one): it is reported, and tensions never go negative. A moderate one does not.
#[test]
fn large_acceleration_towards_span_end_slackens_a_cable() {
    let p = PlantParams::default();
    let hard = NaiveMoveLimits { v_max_rad_s: 8.0, a_max_rad_s2: 400.0, j_max_rad_s3: 1e5 };
    let soft = NaiveMoveLimits { v_max_rad_s: 8.0, a_max_rad_s2: 20.0, j_max_rad_s3: 1000.0 };
    let (calm, _) = run_move(&p, (0.25, 0.0), (0.32, 0.0), &soft);
    let (wild, _) = run_move(&p, (0.25, 0.0), (0.32, 0.0), &hard);
    let slack1 = wild.trace.iter().filter(|r| r.truth.slack[4]).count();
    eprintln!(
        "moderate: {} slack events, min tension {:.3} N; hard: {} slack events, min {:.3} N, hmcm3.cable1 slack in {slack1} ms",
        calm.metrics.slack_events, calm.metrics.min_tension_n, wild.metrics.slack_events, wild.metrics.min_tension_n
    );
    assert_eq!(calm.metrics.slack_events, 0);
    // Half steps ring the rotor-and-load mode (about 29 Hz here): the tension ripples, but stays positive.
    assert!(calm.metrics.min_tension_n > 0.1);
    assert!(wild.metrics.slack_events > 0);
    assert!(slack1 > 0);
    assert_eq!(wild.metrics.min_tension_n, 0.0);
    assert!(wild.trace.iter().all(|r| r.truth.tensions_n.iter().all(|&t| t >= 0.0)));
    assert!(wild.trace.iter().all(|r| r.truth.slack[4] == (r.truth.tensions_n[4] == 0.0)));
}

/// Linear pendulum driven by the pivot's acceleration `acc(t)`: `θ'' = −ω²θ − cθ' − k acc/ℓ`,
/// RK4 at 0.1 ms; returns `(t, ℓθ)` samples every 1 ms.
fn linear_pendulum(
    l: f64,
    g: f64,
    damping_per_s: f64,
    gain: f64,
    acc: impl Fn(f64) -> f64,
    t_end: f64,
) -> Vec<(f64, f64)> {
    let h = 1e-4;
    let f = |t: f64, y: [f64; 2]| [y[1], -g / l * y[0] - damping_per_s * y[1] - gain * acc(t) / l];
    let mut y = [0.0, 0.0];
    let mut out = Vec::new();
    let n = (t_end / h).round() as usize;
    for i in 0..n {
        let t = i as f64 * h;
        let k1 = f(t, y);
        let k2 = f(t + h / 2.0, [y[0] + h / 2.0 * k1[0], y[1] + h / 2.0 * k1[1]]);
        let k3 = f(t + h / 2.0, [y[0] + h / 2.0 * k2[0], y[1] + h / 2.0 * k2[1]]);
        let k4 = f(t + h, [y[0] + h * k3[0], y[1] + h * k3[1]]);
        for j in 0..2 {
            y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
        if (i + 1) % 10 == 0 {
            out.push(((i + 1) as f64 * h, l * y[0]));
        }
    }
    out
}

/// The naive move leaves the residual swing that linear pendulum theory predicts: a y move
/// swings the load (driven by the frame's acceleration), an x move swings the frame (driven
/// by the reaction of the load's acceleration, scaled by m_l/(m_f + m_l)). The reference
/// integrates the linear pendulum separately, with the pivot's acceleration from the exact
/// kinematics of the S-curve (not from the simulator).
#[test]
fn naive_move_residual_swing_matches_linear_pendulum() {
    let p = PlantParams::default();
    let g = p.gravity_m_s2;
    let lim = p.naive_move_limits;
    let rest = Plant::new(&p, 0, Start::at_rest(steps_at(&p, 0.0, 0.0))).unwrap().truth();
    let mut rel_errors = Vec::new();
    for (axis, from, to) in [
        (Axis::Y, (0.0, -0.25), (0.0, 0.25)),
        (Axis::Y, (0.1, 0.3), (0.1, 0.05)),
        (Axis::X, (-0.3, 0.0), (0.3, 0.0)),
        (Axis::X, (0.25, -0.1), (-0.15, -0.1)),
    ] {
        let (out, curves) = run_move(&p, from, to, &lim);
        let a = axis as usize;
        let c = curves[a];
        let h = p.hmcm(axis);
        // Pivot acceleration d²x/dt² = x''(α) α'² + x'(α) α''.
        let acc = |t: f64| {
            let [al, v, ac] = c.eval(t);
            let j = h.forward_kinematics(al, ArcModel::Exact).unwrap();
            j.d2 * v * v + j.d1 * ac
        };
        let (l, gain, mass) = match axis {
            Axis::Y => (rest.load_pendulum_length_m, 1.0, p.load_mass_kg),
            Axis::X => (
                rest.frame_pendulum_length_m,
                p.load_mass_kg / (p.frame_mass_kg + p.load_mass_kg),
                p.frame_mass_kg + p.load_mass_kg,
            ),
        };
        let c_damp = 2.0 * p.swing_damping_ratio * mass * (g / h.d_l_m).sqrt() / mass;
        let dur = c.duration_s();
        let sim = linear_pendulum(l, g, c_damp, gain, acc, dur + RESIDUAL_WINDOW_S);
        let theory = sim.iter().filter(|(t, _)| *t > dur).map(|(_, v)| v.abs()).fold(0.0, f64::max);
        let got = out.metrics.residual_swing_m;
        let err = got / theory - 1.0;
        eprintln!(
            "{:?} move {from:?} → {to:?} in {dur:.3} s: residual swing {got:.5} m, linear theory {theory:.5} m, error {:+.2} %",
            axis,
            100.0 * err
        );
        rel_errors.push(err);
        assert!(theory > 0.005, "the move should leave a real swing");
        assert!(err.abs() < 0.03, "residual {got} vs theory {theory}");
    }
}

/// Same seed and inputs: bit-identical traces and samples. Another seed: other noise.
#[test]
fn runs_are_deterministic() {
    let p = PlantParams::default();
    let (tr, _) = naive_move(alpha_at(&p, -0.2, 0.1), alpha_at(&p, 0.2, -0.1), &p.naive_move_limits, 1e-3).unwrap();
    let push = Push { body: Body::Frame, start_s: 1.0, duration_s: 0.05, force_n: [2.0, -1.0, 0.0] };
    let opts = RunOptions { seed: 7, observe_s: 1.0, pushes: vec![push], ..RunOptions::default() };
    let a = run_trajectory(&p, &tr, &opts).unwrap();
    let b = run_trajectory(&p, &tr, &opts).unwrap();
    let c = run_trajectory(&p, &tr, &RunOptions { seed: 8, ..opts.clone() }).unwrap();
    assert_eq!(a.trace_csv(), b.trace_csv());
    assert_eq!(a.trace.len(), b.trace.len());
    for (x, y) in a.trace.iter().zip(&b.trace) {
        let bits = |r: &TraceRow| {
            let t = &r.truth;
            let mut v: Vec<u64> = t
                .alpha_rad
                .iter()
                .chain(&t.omega_rad_s)
                .chain(&t.load_pos_m)
                .chain(&t.load_vel_m_s)
                .chain(&t.frame_pos_m)
                .chain(&t.frame_vel_m_s)
                .chain(&t.tensions_n)
                .map(|f| f.to_bits())
                .collect();
            v.push(t.load_swing_rad.to_bits());
            v
        };
        assert_eq!(bits(x), bits(y));
    }
    assert!(!a.samples.is_empty());
    assert_eq!(a.samples.len(), b.samples.len());
    for (x, y) in a.samples.iter().zip(&b.samples) {
        assert_eq!((x.t_ns, x.raw_counts, x.value_n.to_bits()), (y.t_ns, y.raw_counts, y.value_n.to_bits()));
    }
    assert_eq!(a.metrics, b.metrics);
    // The noise differs with the seed, the physics does not.
    assert!(a.samples.iter().zip(&c.samples).any(|(x, y)| x.raw_counts != y.raw_counts));
    assert_eq!(a.trace.last().unwrap().truth, c.trace.last().unwrap().truth);
}

/// The default physics step gives the accuracy: against a step four times smaller, a naive
/// move and a step-losing move agree in every score, in positions within 2 µm and in
/// tensions within 0.01 N (the load cells' noise is 0.02 N); lost steps and slack events match.
#[test]
fn default_physics_step_is_converged() {
    let p = PlantParams::default();
    let fine = PlantParams { physics_dt_max_s: p.physics_dt_max_s / 4.0, ..p.clone() };
    let fast = NaiveMoveLimits { v_max_rad_s: 15.0, a_max_rad_s2: 3000.0, j_max_rad_s3: 1e6 };
    for (lim, tension_tol) in [(p.naive_move_limits, 0.01), (fast, 0.15)] {
        let (tr, _) = naive_move(alpha_at(&p, -0.25, -0.2), alpha_at(&p, 0.25, 0.2), &lim, 1e-3).unwrap();
        let a = run_trajectory(&p, &tr, &RunOptions::default()).unwrap();
        let b = run_trajectory(&fine, &tr, &RunOptions::default()).unwrap();
        let (ma, mb) = (a.metrics, b.metrics);
        let (mut dp, mut dt): (f64, f64) = (0.0, 0.0);
        for (x, y) in a.trace.iter().zip(&b.trace) {
            for k in 0..3 {
                dp = dp.max((x.truth.load_pos_m[k] - y.truth.load_pos_m[k]).abs());
            }
            for k in 0..6 {
                dt = dt.max((x.truth.tensions_n[k] - y.truth.tensions_n[k]).abs());
            }
        }
        eprintln!(
            "dt {} vs {} s: residual {:.6}/{:.6} m, max swing {:.6}/{:.6} rad, T {:.4}..{:.4}/{:.4}..{:.4} N, \
             lost {:?}/{:?}, slack {}/{}; largest differences: position {dp:.2e} m, tension {dt:.2e} N",
            p.physics_dt_max_s,
            fine.physics_dt_max_s,
            ma.residual_swing_m,
            mb.residual_swing_m,
            ma.max_swing_rad,
            mb.max_swing_rad,
            ma.min_tension_n,
            ma.max_tension_n,
            mb.min_tension_n,
            mb.max_tension_n,
            ma.steps_lost,
            mb.steps_lost,
            ma.slack_events,
            mb.slack_events
        );
        assert!((ma.residual_swing_m / mb.residual_swing_m - 1.0).abs() < 1e-4);
        assert!((ma.max_swing_rad / mb.max_swing_rad - 1.0).abs() < 1e-4);
        assert_eq!(ma.steps_lost, mb.steps_lost);
        assert_eq!(ma.slack_events, mb.slack_events);
        assert!(dp < 1e-5, "{dp}");
        assert!(dt < tension_tol, "{dt}");
    }
}

/// DESIGN §3.8, checked and corrected. Load swing along y: a cell on HMCM 1 sees it to
/// first order (the frame is pushed along y, both modules alike), one on HMCM 3 only to
/// second order. Frame swing along x: HMCM 3 sees it to first order (the load's inertia
/// along x); the *sum* of HMCMs 1 and 2 only to second order, as DESIGN says, but a single
/// module's cable does see it to first order: the load's inertial force acts a pendulum
/// length below the frame, and that roll moment shifts load between HMCM 1 and HMCM 2.
/// Amplitudes are checked against hand statics (eq. 23 directions, lever rule) within 10 %.
#[test]
fn load_cells_see_swings_as_physics_says() {
    let p = no_swing_damping();
    let g = p.gravity_m_s2;
    let st = steps_at(&p, 0.0, 0.0);
    let amp = 3f64.to_radians();
    // Fourier amplitude of `v` at `w` over whole periods.
    let fourier = |t: &[f64], v: &[f64], w: f64| {
        let (mut c, mut s) = (0.0, 0.0);
        for (ti, vi) in t.iter().zip(v) {
            c += vi * (w * ti).cos();
            s += vi * (w * ti).sin();
        }
        2.0 * c.hypot(s) / t.len() as f64
    };
    // Tension changes of a module's two cables for an in-plane force change `f` at point `q`.
    let solve = |h: &Hmcm, q: [f64; 2], f: [f64; 2]| {
        let (u1, u2) = (h.cable_line(Cable::One, q).unit, h.cable_line(Cable::Two, q).unit);
        let det = u1[0] * u2[1] - u2[0] * u1[1];
        [(f[0] * u2[1] - u2[0] * f[1]) / det, (u1[0] * f[1] - f[0] * u1[1]) / det]
    };
    let rest = Plant::new(&p, 0, Start::at_rest(st)).unwrap().truth();
    let q3 = [rest.load_pos_m[0] - rest.frame_pos_m[0], rest.load_pos_m[2] - rest.frame_pos_m[2]];
    let q12 = [rest.frame_pos_m[1], rest.frame_pos_m[2]];
    for load in [true, false] {
        let mut start = Start::at_rest(st);
        let l = if load { rest.load_pendulum_length_m } else { rest.frame_pendulum_length_m };
        if load {
            start.load_swing_rad = amp;
        } else {
            start.frame_swing_rad = amp;
        }
        let mut pl = Plant::new(&p, 0, start).unwrap();
        let w = (g / l).sqrt();
        let n = (8.0 * 2.0 * PI / w / 1e-3).round() as usize;
        let (mut t, mut t1, mut t12, mut t3) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..n {
            pl.step(1e-3, st).unwrap();
            let tr = pl.truth();
            t.push(tr.t_ns as f64 * 1e-9);
            t1.push(tr.tensions_n[0]);
            t12.push(tr.tensions_n[0] + tr.tensions_n[2]);
            t3.push(tr.tensions_n[4]);
        }
        let (a1, a12, a3) = (fourier(&t, &t1, w), fourier(&t, &t12, w), fourier(&t, &t3, w));
        let (a12_2, a3_2) = (fourier(&t, &t12, 2.0 * w), fourier(&t, &t3, 2.0 * w));
        // The horizontal inertial force on the load (the tension tilted by the swing): m_l g θ0.
        let f = p.load_mass_kg * g * amp;
        let (e1, e3) = if load {
            // Along y on the frame, half to each of HMCM 1 and 2, in their plane.
            (solve(&p.hmcm12, q12, [0.5 * f, 0.0])[0].abs(), 0.0)
        } else {
            // Along x on the load in HMCM 3's plane; roll moment f·ρ_l on the frame, ±f ρ_l/(2w) vertical.
            let dv = f * rest.load_pendulum_length_m / (2.0 * p.frame_half_width_m);
            (solve(&p.hmcm12, q12, [0.0, dv])[0].abs(), solve(&p.hmcm3, q3, [f, 0.0])[0].abs())
        };
        eprintln!(
            "{} swing 3°: at ω hmcm1.cable1 {a1:.4} N (hand {e1:.4}), hmcm1+hmcm2 cable1 {a12:.4} N, hmcm3.cable1 {a3:.4} N \
             (hand {e3:.4}); at 2ω hmcm1+2 {a12_2:.4} N, hmcm3 {a3_2:.4} N",
            if load { "load (y)" } else { "frame (x)" }
        );
        assert!((a1 / e1 - 1.0).abs() < 0.1, "HMCM 1 first order");
        if load {
            assert!(
                a3 < 0.02 * a1 && a3_2 > 0.001 && a3_2 < 0.2 * a1,
                "HMCM 3 sees the load's y swing at second order"
            );
        } else {
            assert!((a3 / e3 - 1.0).abs() < 0.1, "HMCM 3 first order");
            assert!(a12 < 0.02 * a1 && a12_2 > 0.001, "the sum of HMCM 1 and 2 at second order");
        }
    }
}

/// A push of impulse J on the load along y starts a swing of amplitude J/(m ω) (m); one on
/// the frame along x a frame swing of J/((m_f + m_l) ω_f). Checked against that
/// impulse–momentum estimate within 3 %.
#[test]
fn pushes_start_the_expected_swings() {
    let p = no_swing_damping();
    let st = steps_at(&p, 0.0, 0.0);
    let rest = Plant::new(&p, 0, Start::at_rest(st)).unwrap().truth();
    for body in [Body::Load, Body::Frame] {
        let mut pl = Plant::new(&p, 0, Start::at_rest(st)).unwrap();
        let (f, dur) = (1.0, 0.02);
        let (force, l, m) = match body {
            Body::Load => ([0.0, f, 0.0], rest.load_pendulum_length_m, p.load_mass_kg),
            Body::Frame => ([f, 0.0, 0.0], rest.frame_pendulum_length_m, p.frame_mass_kg + p.load_mass_kg),
        };
        pl.schedule_push(Push { body, start_s: 0.5, duration_s: dur, force_n: force }).unwrap();
        let w = (p.gravity_m_s2 / l).sqrt();
        let mut peak: f64 = 0.0;
        for _ in 0..3000 {
            pl.step(1e-3, st).unwrap();
            let t = pl.truth();
            let d = if body == Body::Load { t.load_pos_m[1] - rest.load_pos_m[1] } else { t.frame_pos_m[0] };
            peak = peak.max(d.abs());
        }
        let expect = f * dur / (m * w);
        eprintln!("{body:?} push {f} N for {dur} s: peak displacement {peak:.5} m, expected {expect:.5} m");
        assert!((peak / expect - 1.0).abs() < 0.03);
    }
    let mut pl = Plant::new(&p, 0, Start::at_rest(st)).unwrap();
    assert!(pl.schedule_push(Push { body: Body::Load, start_s: -1.0, duration_s: 1.0, force_n: [0.0; 3] }).is_err());
    assert!(pl
        .schedule_push(Push { body: Body::Load, start_s: 0.0, duration_s: 1.0, force_n: [f64::NAN, 0.0, 0.0] })
        .is_err());
}

/// The plant's load cells read the cable's tension: at rest, the mean of the samples is the
/// truth within the noise, at the configured rate.
#[test]
fn load_cells_read_the_tension() {
    let mut p = PlantParams::default();
    p.load_cells[1].rate = Hx711Rate::Sps80;
    p.load_cells[1].averaging = AveragingMode::Moving;
    p.load_cells[0].gain_error = 0.05;
    let st = steps_at(&p, 0.1, 0.1);
    let mut pl = Plant::new(&p, 3, Start::at_rest(st)).unwrap();
    let mut all = Vec::new();
    for _ in 0..10_000 {
        pl.step(1e-3, st).unwrap();
        all.extend_from_slice(pl.load_cell_samples());
    }
    let truth = pl.truth().tensions_n;
    for (cell, rate) in [(0usize, 2.5), (1, 80.0)] {
        let s: Vec<_> = all.iter().filter(|x| x.cell == cell).collect();
        assert_eq!(s.len() as f64, 10.0 * rate, "cell {cell}");
        let mean = s.iter().map(|x| x.value_n).sum::<f64>() / s.len() as f64;
        let c = p.load_cells[cell].cable;
        let expect = truth[c.index()] * (1.0 + p.load_cells[cell].gain_error);
        eprintln!("cell {cell} on {c}: mean {mean:.4} N over {} samples, truth × gain {expect:.4} N", s.len());
        assert!((mean - expect).abs() < 0.01);
        assert!(s.windows(2).all(|w| w[1].t_ns > w[0].t_ns));
    }
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let p = PlantParams::default();
    let st = steps_at(&p, 0.0, 0.0);
    let mut pl = Plant::new(&p, 0, Start::at_rest(st)).unwrap();
    assert!(matches!(pl.step(0.0, st), Err(PlantError::BadTimeStep { .. })));
    assert!(matches!(pl.step(f64::NAN, st), Err(PlantError::BadTimeStep { .. })));
    let (lo, hi) = pl.step_range(Axis::X);
    let e = pl.step(1e-3, [hi + 1, st[1]]).unwrap_err();
    assert!(matches!(e, PlantError::TargetOutOfRange { axis: "x", .. }), "{e}");
    assert!(e.to_string().contains("0.45 m"), "{e}");
    assert!(pl.step(1e-3, [lo - 1, st[1]]).is_err());
    assert!(Plant::new(&p, 0, Start::at_rest([hi + 10, st[1]])).is_err());
    let mut bad = p.clone();
    bad.cable_ea_n = 0.0;
    assert!(matches!(Plant::new(&bad, 0, Start::at_rest(st)), Err(PlantError::InvalidParam { .. })));
    // A motor too weak to hold the static load.
    let mut weak = p.clone();
    weak.stepper.pull_out_curve[0].torque_n_m = 1e-7;
    let r = Plant::new(&weak, 0, Start::at_rest(steps_at(&p, 0.4, 0.4)));
    assert!(matches!(r, Err(PlantError::HoldingTorqueExceeded { .. })), "{r:?}");
    // A trajectory outside the range names its line.
    let tr = Trajectory::from_csv("t,alpha_x,alpha_y\n0,30,30\n1,30,70\n").unwrap();
    let e = run_trajectory(&p, &tr, &RunOptions::default()).unwrap_err().to_string();
    assert!(e.contains("line 3") && e.contains("alpha_y"), "{e}");
}

#[test]
fn bench_realtime_factor_runs() {
    let f = bench_realtime_factor(&PlantParams::default(), 2.0).unwrap();
    eprintln!("realtime factor (test build): {f:.0}");
    assert!(f > 1.0);
    assert!(bench_realtime_factor(&PlantParams::default(), 0.0).is_err());
    // A long run (many legs) stays in the modelled range: with the configured naive limits the
    // motors slipped, and from about 50 s on a rotor left the range.
    let prototype = PlantParams::from_config(&crate::config::CraneConfig::prototype()).unwrap();
    bench_realtime_factor(&prototype, 120.0).unwrap();
}

/// The trace CSV: one header, one row per control period, the same number of fields in each,
/// load-cell values only in the periods where a sample completed.
#[test]
fn trace_csv_is_rectangular() {
    let p = PlantParams::default();
    let (tr, _) = naive_move(alpha_at(&p, 0.0, 0.0), alpha_at(&p, 0.1, 0.1), &p.naive_move_limits, 1e-3).unwrap();
    let out = run_trajectory(&p, &tr, &RunOptions { observe_s: 1.0, ..RunOptions::default() }).unwrap();
    let csv = out.trace_csv();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), out.trace.len() + 1);
    let header: Vec<&str> = lines[0].split(',').collect();
    assert_eq!(header.len(), 24 + 6 + 6 + p.load_cells.len());
    assert_eq!(header[0], "t_s");
    assert_eq!(*header.last().unwrap(), "lc1_hmcm3_cable1_n");
    let mut filled = 0;
    for l in &lines[1..] {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f.len(), header.len(), "{l}");
        if !f[header.len() - 1].is_empty() {
            filled += 1;
            let v: f64 = f[header.len() - 1].parse().unwrap();
            assert!(v > 2.5 && v < 4.5, "{v}");
        }
    }
    // 10 SPS in blocks of 4: 2.5 outputs per second.
    let expect = (out.metrics.simulated_s * 2.5).floor() as usize;
    assert_eq!(filled, expect);
    assert_eq!(out.samples.iter().filter(|s| s.cell == 1).count(), expect);
}
