//! Which states a load-cell placement can observe (DESIGN.md §3.8): the linearized
//! observability Gramian of the filter's own model at representative operating points.
//!
//! For a placement, each operating point (the crane at rest at the centre, at rest off-centre,
//! and moving back and forth on both axes) is linearized along its nominal trajectory with the
//! filter's dynamics ([`crate::model::Physics::propagate`]) and measurement rows (the cells'
//! tension gradients at their sample rate, the step counts at the control rate), and the
//! information `W = Σ Φₖᵀ Hₖᵀ R⁻¹ Hₖ Φₖ` over a horizon is accumulated for the 11 mechanical
//! states (the window integrals are measurement bookkeeping). Each state gets the
//! Cramér–Rao standard deviation `σᵢ = √[(W + P₀⁻¹)⁻¹]ᵢᵢ` with a very weak prior `P₀` (1000
//! times the state's "useful accuracy" `aᵢ`); a state is *observable* when `σᵢ ≤ aᵢ`,
//! *weakly observable* when the data reduce it but not to `aᵢ` within the horizon, and
//! *unobservable* when `σᵢ` stays within a factor 10 of the prior. The rank and condition of
//! `W` scaled by the accuracies are reported too. A state is reported observable for the
//! placement if it is observable at some operating point, since the filter keeps what it learnt
//! while the crane moves on (the offsets, for example, are only seen from the static tension).

use crate::dual::NG;
use crate::model::{idx, Command, EstimatorParams, LoadCellSpec, ParamError, Physics, STATE_NAMES};
use cbrc_model::hmcm::ArcModel;
use nalgebra::{SMatrix, SVector};

type M = SMatrix<f64, NG, NG>;
type V = SVector<f64, NG>;

/// How well one state is observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Observability {
    /// Resolved to its useful accuracy within the horizon.
    Observable,
    /// Informed, but not to its useful accuracy within the horizon.
    Weak,
    /// No information beyond the prior (to first order).
    Unobservable,
}

/// One state's result.
#[derive(Debug, Clone, PartialEq)]
pub struct StateObservability {
    /// The state's name ([`STATE_NAMES`]).
    pub name: &'static str,
    /// Useful accuracy `aᵢ` (state units).
    pub accuracy: f64,
    /// Best Cramér–Rao σ over the operating points (state units).
    pub best_sigma: f64,
    /// The σ at each operating point, in [`OPERATING_POINTS`] order.
    pub sigma_per_point: Vec<f64>,
    /// The verdict.
    pub verdict: Observability,
}

/// The report for one placement.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservabilityReport {
    /// The cells' cables, e.g. `["hmcm1.cable1", "hmcm3.cable1"]`.
    pub cables: Vec<String>,
    /// Horizon of each operating point (s).
    pub horizon_s: f64,
    /// Per state.
    pub states: Vec<StateObservability>,
    /// Rank of the accuracy-scaled Gramian (eigenvalues ≥ 1) at each operating point.
    pub rank_per_point: Vec<usize>,
    /// Condition number of the accuracy-scaled Gramian at each operating point.
    pub condition_per_point: Vec<f64>,
}

impl ObservabilityReport {
    /// The names of the states the placement cannot observe (to first order).
    pub fn unobservable(&self) -> Vec<&'static str> {
        self.states.iter().filter(|s| s.verdict == Observability::Unobservable).map(|s| s.name).collect()
    }

    /// The names of the weakly observable states.
    pub fn weak(&self) -> Vec<&'static str> {
        self.states.iter().filter(|s| s.verdict == Observability::Weak).map(|s| s.name).collect()
    }

    /// A text report, one line per state.
    pub fn text(&self) -> String {
        let mut out = format!(
            "load cells on {}: horizon {} s per operating point ({}); scaled-Gramian rank {:?} of {NG}, condition {:?}\n",
            if self.cables.is_empty() { "none".to_string() } else { self.cables.join(" and ") },
            self.horizon_s,
            OPERATING_POINTS.join(", "),
            self.rank_per_point,
            self.condition_per_point.iter().map(|c| format!("{c:.1e}")).collect::<Vec<_>>(),
        );
        for s in &self.states {
            out.push_str(&format!(
                "  {:<18} {:<13} best σ {:.3e} (useful {:.1e}); per point {}\n",
                s.name,
                format!("{:?}", s.verdict),
                s.best_sigma,
                s.accuracy,
                s.sigma_per_point.iter().map(|v| format!("{v:.2e}")).collect::<Vec<_>>().join(" ")
            ));
        }
        let un = self.unobservable();
        out.push_str(&format!(
            "  unobservable: {}\n  weakly observable: {}\n",
            if un.is_empty() { "none".to_string() } else { un.join(", ") },
            if self.weak().is_empty() { "none".to_string() } else { self.weak().join(", ") }
        ));
        out
    }
}

/// The operating points, in report order.
pub const OPERATING_POINTS: [&str; 3] =
    ["rest at the centre", "rest off centre (x = 0.6 c_d, y = -0.4 c_d of the modules)", "moving on both axes"];

/// Useful accuracies per mechanical state (state units): a quarter step, 0.1 rad/s, a quarter
/// electrical cycle (filled in per axis), 0.5°, 0.5°·ω, 5 % of the mass (filled in).
fn accuracies(p: &EstimatorParams) -> [f64; NG] {
    let swing = 0.5f64.to_radians();
    let w = (p.gravity_m_s2 / p.hmcm3.d_l_m).sqrt();
    let mut a = [0.0; NG];
    for ax in 0..2 {
        let [ia, iv, io, is, isr] = idx::AXIS[ax];
        a[ia] = 0.25 * p.rad_per_step[ax];
        a[iv] = 0.1;
        a[io] = 0.25 * p.rad_per_step[ax] * f64::from(p.steps_per_cycle[ax]);
        a[is] = swing;
        a[isr] = swing * w;
    }
    a[idx::MASS] = 0.05 * p.load_mass_kg;
    a
}

/// The observability report for load cells on `cables` of the crane `params` (its own cells are
/// replaced; each new cell samples at 80 Hz with the noise of the first configured cell, or
/// 0.02 N), over `horizon_s` per operating point.
pub fn report(
    params: &EstimatorParams,
    cables: &[cbrc_model::plant::CableId],
    horizon_s: f64,
) -> Result<ObservabilityReport, ParamError> {
    let mut p = params.clone();
    let noise = params.cells.first().map_or(0.02, |c| c.noise_sigma_n);
    p.cells = cables.iter().map(|&cable| LoadCellSpec { cable, window_s: 0.0125, noise_sigma_n: noise }).collect();
    let ph = Physics::new(p.clone())?;
    let acc = accuracies(&p);
    let horizon_s = if horizon_s.is_finite() { horizon_s.clamp(0.1, 60.0) } else { 10.0 };
    let ik = |h: &cbrc_model::hmcm::Hmcm, x: f64| h.inverse_kinematics(x, ArcModel::Exact).map(|j| j.v).unwrap_or(0.0);
    let centre = [ik(&p.hmcm3, 0.0), ik(&p.hmcm12, 0.0)];
    // Off centre on either axis, the same fractions of any crane's spans ((0.3, -0.2) m on the prototype).
    let off = [ik(&p.hmcm3, 0.6 * p.hmcm3.c_d_m), ik(&p.hmcm12, -0.4 * p.hmcm12.c_d_m)];
    let mut sig = vec![[0.0; NG]; 3];
    let mut ranks = Vec::new();
    let mut conds = Vec::new();
    for (k, sigma) in sig.iter_mut().enumerate() {
        let w = gramian(&ph, k, if k == 1 { off } else { centre }, horizon_s);
        // Scaled: W̃ = D W D (D = accuracies): eigenvalue ≥ 1 resolves a direction to its accuracy.
        let d = M::from_diagonal(&V::from_iterator(acc.iter().copied()));
        let ws = d * w * d;
        let eig = ws.symmetric_eigen();
        let max = eig.eigenvalues.max().max(1e-300);
        let min = eig.eigenvalues.min().max(1e-300);
        ranks.push(eig.eigenvalues.iter().filter(|&&e| e >= 1.0).count());
        conds.push(max / min);
        let mut info = w;
        for i in 0..NG {
            info[(i, i)] += 1.0 / (1000.0 * acc[i]).powi(2);
        }
        let cov = info.try_inverse().unwrap_or_else(|| M::from_diagonal_element(f64::INFINITY));
        for i in 0..NG {
            sigma[i] = cov[(i, i)].max(0.0).sqrt();
        }
    }
    let states = (0..NG)
        .map(|i| {
            let per: Vec<f64> = sig.iter().map(|s| s[i]).collect();
            let best = per.iter().copied().fold(f64::INFINITY, f64::min);
            let verdict = if best <= acc[i] {
                Observability::Observable
            } else if best < 100.0 * acc[i] {
                Observability::Weak
            } else {
                Observability::Unobservable
            };
            StateObservability {
                name: STATE_NAMES[i],
                accuracy: acc[i],
                best_sigma: best,
                sigma_per_point: per,
                verdict,
            }
        })
        .collect();
    Ok(ObservabilityReport {
        cables: cables.iter().map(|c| c.to_string()).collect(),
        horizon_s,
        states,
        rank_per_point: ranks,
        condition_per_point: conds,
    })
}

/// The information matrix over the horizon at operating point `k` around the drum angles `alpha0`.
fn gramian(ph: &Physics, k: usize, alpha0: [f64; 2], horizon_s: f64) -> M {
    let p = &ph.p;
    let h = 1e-3;
    let n = (horizon_s / h).round() as usize;
    let cmd_at = |t: f64| -> Command {
        if k == 2 {
            // ±3 rad at 2 rad/s on both axes: about ±4 cm, up to 0.1 m/s.
            let (a, w) = (3.0, 2.0);
            let mut c = Command::hold(alpha0);
            for ax in 0..2 {
                let ph0 = ax as f64;
                c.alpha_rad[ax] = alpha0[ax] + a * (w * t + ph0).sin();
                c.rate_rad_s[ax] = a * w * (w * t + ph0).cos();
                c.accel_rad_s2[ax] = -a * w * w * (w * t + ph0).sin();
            }
            c
        } else {
            Command::hold(alpha0)
        }
    };
    let c0 = cmd_at(0.0);
    let mut x = [0.0; NG];
    x[idx::ALPHA_X] = c0.alpha_rad[0];
    x[idx::ALPHA_Y] = c0.alpha_rad[1];
    x[idx::RATE_X] = c0.rate_rad_s[0];
    x[idx::RATE_Y] = c0.rate_rad_s[1];
    x[idx::MASS] = p.load_mass_kg;
    let mut phi = M::identity();
    let mut w = M::zeros();
    let r_count: [f64; 2] = std::array::from_fn(|a| (p.tuning.count_sigma_steps * p.rad_per_step[a]).powi(2));
    let every = 12; // tension rows every 12 ms (the 80 Hz cells)
    for step in 0..n {
        let t = step as f64 * h;
        let cmd = cmd_at(t);
        // Measurement rows at this step.
        let e = ph.eval(&x, &cmd);
        let mut info = M::zeros();
        for a in 0..2 {
            let [ia, _, io, _, _] = idx::AXIS[a];
            let mut row = V::zeros();
            row[ia] = 1.0;
            row[io] = 1.0;
            info += row * row.transpose() / r_count[a];
        }
        if step % every == 0 {
            for c in &p.cells {
                let g = e.tensions[c.cable.index()].state_gradient();
                let row = V::from_iterator(g.iter().copied());
                let r = c.noise_sigma_n.powi(2) + p.tuning.model_sigma_n.powi(2);
                info += row * row.transpose() / r;
            }
        }
        w += phi.transpose() * info * phi;
        // Propagate Φ with the finite-difference Jacobian of one step.
        let f = jacobian(ph, &x, &cmd, h);
        phi = f * phi;
        x = ph.propagate(&x, &cmd, h);
    }
    w
}

fn jacobian(ph: &Physics, x: &[f64; NG], cmd: &Command, h: f64) -> M {
    let mut f = M::zeros();
    for j in 0..NG {
        let d = 1e-6 * (1.0 + x[j].abs());
        let mut a = *x;
        let mut b = *x;
        a[j] += d;
        b[j] -= d;
        let (fa, fb) = (ph.propagate(&a, cmd, h), ph.propagate(&b, cmd, h));
        for i in 0..NG {
            f[(i, j)] = (fa[i] - fb[i]) / (2.0 * d);
        }
    }
    f
}
