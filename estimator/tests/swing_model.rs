//! The filter's swing model against the plant simulator (an independent model: the two bodies'
//! full 3-D Newtonian motion on elastic cables): the free swings' periods, at a small amplitude
//! and at 0.1 rad on both swings, where the swings' coupling lengthens the plant's period.

use cbrc_estimator::eval::{plant_params, Placement};
use cbrc_estimator::model::{idx, Command, EstimatorParams, Physics, N};
use cbrc_model::config::CraneConfig;
use cbrc_model::hmcm::ArcModel;
use cbrc_model::plant::{Axis, Plant, PlantParams, Start};

const DT_S: f64 = 1e-3;
const RUN_S: f64 = 20.0;

/// Mean period (s) between the upward zero crossings of a sampled signal.
fn period_s(samples: &[f64]) -> f64 {
    let crossings: Vec<f64> = samples
        .windows(2)
        .enumerate()
        .filter(|(_, w)| w[0] < 0.0 && w[1] >= 0.0)
        .map(|(k, w)| (k as f64 + w[0] / (w[0] - w[1])) * DT_S)
        .collect();
    assert!(crossings.len() > 5, "the swing swings");
    (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64
}

/// Drum angles of a position (m) and the nearest step counts.
fn hold_at(pp: &PlantParams, x_m: f64, y_m: f64) -> ([f64; 2], [i64; 2]) {
    let a = [
        pp.hmcm(Axis::X).inverse_kinematics(x_m, ArcModel::Exact).unwrap().v,
        pp.hmcm(Axis::Y).inverse_kinematics(y_m, ArcModel::Exact).unwrap().v,
    ];
    let c = [(a[0] * pp.steps_per_rad(Axis::X)).round() as i64, (a[1] * pp.steps_per_rad(Axis::Y)).round() as i64];
    (a, c)
}

/// The free swings' periods `[ψ, φ]` (s) of the plant, held at (0.1, −0.1) m, both swings
/// started at `amp_rad`.
fn plant_periods(pp: &PlantParams, amp_rad: f64) -> [f64; 2] {
    let (_, counts) = hold_at(pp, 0.1, -0.1);
    let mut start = Start::at_rest(counts);
    start.frame_swing_rad = amp_rad;
    start.load_swing_rad = amp_rad;
    let mut plant = Plant::new(pp, 1, start).unwrap();
    let (mut psi, mut phi) = (Vec::new(), Vec::new());
    for _ in 0..(RUN_S / DT_S) as usize {
        plant.step(DT_S, counts).unwrap();
        let t = plant.truth();
        psi.push(t.frame_swing_rad);
        phi.push(t.load_swing_rad);
    }
    [period_s(&psi), period_s(&phi)]
}

/// The same for the filter's model: its swing accelerations (`Physics::eval_values`) at rest
/// there, integrated by RK4.
fn model_periods(pp: &PlantParams, ph: &Physics, amp_rad: f64) -> [f64; 2] {
    let (alpha, _) = hold_at(pp, 0.1, -0.1);
    let cmd = Command::hold(alpha);
    let mut x = [0.0; N];
    x[idx::ALPHA_X] = alpha[0];
    x[idx::ALPHA_Y] = alpha[1];
    x[idx::MASS] = ph.p.load_mass_kg;
    // s = [ψ, ψ̇, φ, φ̇]
    let rates = |s: [f64; 4]| {
        let mut xs = x;
        (xs[idx::PSI], xs[idx::PSI_RATE], xs[idx::PHI], xs[idx::PHI_RATE]) = (s[0], s[1], s[2], s[3]);
        let a = ph.eval_values(&xs, &cmd).swing_acc.map(|d| d.v);
        [s[1], a[0], s[3], a[1]]
    };
    let add = |s: [f64; 4], k: [f64; 4], h: f64| std::array::from_fn::<f64, 4, _>(|i| s[i] + h * k[i]);
    let mut s = [amp_rad, 0.0, amp_rad, 0.0];
    let (mut psi, mut phi) = (Vec::new(), Vec::new());
    for _ in 0..(RUN_S / DT_S) as usize {
        let k1 = rates(s);
        let k2 = rates(add(s, k1, 0.5 * DT_S));
        let k3 = rates(add(s, k2, 0.5 * DT_S));
        let k4 = rates(add(s, k3, DT_S));
        s = std::array::from_fn(|i| s[i] + DT_S / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        psi.push(s[0]);
        phi.push(s[2]);
    }
    [period_s(&psi), period_s(&phi)]
}

/// Both swings at 0.1 rad lengthen the plant's periods by more than one pendulum's amplitude
/// effect (0.06 %): the load's and the frame's vertical accelerations couple the swings. The
/// model follows the plant's lengthening within 2e-5; its periods stay within 4e-4 of the
/// plant's (the suspension's compliance, which the rigid model leaves out, 2.3e-4 and 3.3e-4).
#[test]
fn swing_periods_follow_the_plant_with_both_swings_large() {
    let cfg = CraneConfig::prototype();
    let pp = plant_params(&cfg, Placement::Recommended, 1.0).unwrap();
    let ph = Physics::new(EstimatorParams::from_plant(&pp).unwrap()).unwrap();
    let (plant_small, plant_large) = (plant_periods(&pp, 0.01), plant_periods(&pp, 0.1));
    let (model_small, model_large) = (model_periods(&pp, &ph, 0.01), model_periods(&pp, &ph, 0.1));
    for (i, name) in ["frame ψ", "load φ"].iter().enumerate() {
        let plant_growth = plant_large[i] / plant_small[i] - 1.0;
        let model_growth = model_large[i] / model_small[i] - 1.0;
        eprintln!(
            "{name}: plant {:.6} -> {:.6} s (+{:.2e}), model {:.6} -> {:.6} s (+{:.2e})",
            plant_small[i], plant_large[i], plant_growth, model_small[i], model_large[i], model_growth
        );
        // Measured: plant +1.27e-3 (ψ) and +2.58e-3 (φ); the uncoupled pendulums gave +5.1e-4 and +5.2e-4.
        assert!(plant_growth > 1e-3, "{name}: the coupling shows on the plant");
        assert!((model_growth - plant_growth).abs() < 2e-5, "{name}: {model_growth:.3e} vs {plant_growth:.3e}");
        for (m, p) in [(model_small[i], plant_small[i]), (model_large[i], plant_large[i])] {
            assert!((m / p - 1.0).abs() < 4e-4, "{name}: {m} vs {p}");
        }
    }
}

/// A calibrated crane (`[swing.x]`, `[swing.y]`, 12 % off the ropes' predictions): the plant
/// swings at the measured frequencies with the configured geometry, and the filter's model
/// with it, small swings and large.
#[test]
fn calibrated_swing_periods_follow_the_plant() {
    let text = format!(
        "{}\n[swing.x]\nfrequency_hz = 0.62\n[swing.y]\nfrequency_hz = 0.80\n",
        cbrc_model::config::PROTOTYPE_TOML
    );
    let cfg = CraneConfig::from_toml(&text, "calibrated").unwrap();
    let pp = plant_params(&cfg, Placement::Recommended, 1.0).unwrap();
    assert_eq!(pp.swing_frequency_hz, [Some(0.62), Some(0.80)]);
    let ph = Physics::new(EstimatorParams::from_plant(&pp).unwrap()).unwrap();
    for amp in [0.01, 0.1] {
        let (plant, model) = (plant_periods(&pp, amp), model_periods(&pp, &ph, amp));
        for (i, (name, f)) in [("frame ψ", 0.62), ("load φ", 0.80)].into_iter().enumerate() {
            eprintln!("{name} at {amp} rad: plant {:.6} s, model {:.6} s, 1/f {:.6} s", plant[i], model[i], 1.0 / f);
            assert!((model[i] / plant[i] - 1.0).abs() < 6e-4, "{name} at {amp} rad: {} vs {}", model[i], plant[i]);
            if amp < 0.05 {
                assert!((plant[i] * f - 1.0).abs() < 1e-3, "{name}: the plant swings as measured");
            }
        }
    }
}
