//! The QP of one axis at a fixed horizon, solved with clarabel.
//!
//! # Variables (per axis, grid `t_k = k h`, `k = 0..=N`)
//! Drum angle `α_k`, speed `v_k`, acceleration `a_k`, each swing model's `φ_k`, `φ̇_k`, and
//! the jerk `j_k` held over step `k` (`k < N`). Internally every variable is divided by a
//! scale (its limit) so that the solver sees numbers of order one. The kinematic acceleration
//! `u_k` that drives the swing (`ẍ` on axis x, `ÿ` on axis y) is affine in `(α_k, v_k, a_k)`
//! (below) and substituted where it appears, not a variable: a trial's KKT system is then a
//! tenth smaller.
//!
//! # Constraints
//! - exact triple integrator: `α_{k+1} = α_k + h v_k + h²/2 a_k + h³/6 j_k`, `v_{k+1} = v_k + h a_k
//!   + h²/2 j_k`, `a_{k+1} = a_k + h j_k`;
//! - `u_k`, linearized about the reference `(α̂, v̂, â)`:
//!   `u_k = x'(α̂) a_k + x''(α̂) v̂ (2 v_k − v̂) + (x''(α̂) â + x'''(α̂) v̂²)(α_k − α̂_k)`;
//! - each swing model exactly discretized with a first-order hold on `u`
//!   ([`crate::discretize`]), plus a defect `e_k` that makes the step reproduce the nonlinear
//!   model along the reference (so at convergence the QP's swing is the nonlinear swing);
//! - start state fixed; at the block's end knot `K ≤ N` the axis at rest at the goal and every
//!   `Terminal::Zero` model's `φ_K = φ̇_K = 0`, every `Terminal::Amplitude` model's
//!   `ℓ ‖(φ_K, φ̇_K/ω)‖ ≤ A` (a second-order cone); with `K < N` the jerk is zero from `K` on,
//!   so the axis holds still at the goal (`α_k` at the goal, `v_k = a_k = 0` for `k > K`) while
//!   the other axis finishes. Past `K` nothing drives its swing models (only the defects move
//!   them), so their terminal conditions stand at `K` alone: repeated at `N` they would ask an
//!   undriven model to cancel its own defects. The nonlinear check measures the swing at `N`;
//! - boxes on `α`, `v`, `a`, `j` (the axis limits) and `|φ_k| ≤ φ_max` for every model;
//! - tension rows `T_min ≤ T̂ + Σ_axes ∂T/∂(α, u, φ, φ̇) · (· − ·̂) ≤ T_max`, with `T̂` and the
//!   Jacobians from the nonlinear model ([`crate::dynamics::cable_tensions`], numerical
//!   derivatives); with both axes in one QP (the final plan) they couple the axes.
//!
//! With `soft_terminal` the terminal equalities become L1 penalties (slack `σ ≥ 0`), so the
//! problem is always feasible and the total slack measures how far the horizon is from
//! feasible: this is the test of the minimum-time search.

use crate::discretize::discretize;
use crate::model::{AxisLimits, SwingMode};
use crate::trajectory::AxisSample;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT, SupportedConeT::NonnegativeConeT,
    SupportedConeT::SecondOrderConeT, SupportedConeT::ZeroConeT,
};

/// What the end of the horizon demands of a swing model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Terminal {
    /// `φ_N = φ̇_N = 0`.
    Zero,
    /// Free-swing amplitude `ℓ ‖(φ_N, φ̇_N/ω)‖ ≤ max_m` (m).
    Amplitude { max_m: f64 },
}

/// One swing model of the axis (nominal or a robust variant).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ModelSpec {
    /// The linear mode.
    pub mode: SwingMode,
    /// Start `(φ, φ̇)`.
    pub start: [f64; 2],
    /// End condition.
    pub terminal: Terminal,
    /// Defects `e_k` (N of them), added to each step.
    pub defects: Vec<[f64; 2]>,
}

/// One linearized tension constraint at knot `k`: `lo ≤ T̂ + Σ_axes J·(z − ẑ) ≤ hi` with
/// `z = (α, u, φ, φ̇)` of each axis' nominal swing model.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TensionRow {
    /// Knot.
    pub k: usize,
    /// Tension at the reference (N), from the nonlinear model.
    pub t_hat: f64,
    /// `(block, [∂T/∂α (N/rad), ∂T/∂u (N per m/s²), ∂T/∂φ (N/rad), ∂T/∂φ̇ (N s/rad)])` per axis block.
    pub terms: Vec<(usize, [f64; 4])>,
    /// Lower bound (N), or −∞.
    pub lo_n: f64,
    /// Upper bound (N), or +∞.
    pub hi_n: f64,
}

/// Reference (linearization point) of one axis.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Linearization {
    /// `α̂_k` (rad).
    pub alpha: Vec<f64>,
    /// `u_k = c[0] α_k + c[1] v_k + c[2] a_k + c[3]`.
    pub u_coef: Vec<[f64; 4]>,
    /// `û_k` (m/s²).
    pub u_hat: Vec<f64>,
    /// `φ̂_k` of each model.
    pub phi_hat: Vec<Vec<f64>>,
    /// `φ̂̇_k` of each model.
    pub dphi_hat: Vec<Vec<f64>>,
}

/// The objective.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Objective {
    /// Minimum terminal slack (with `soft_terminal`), tiny regularization.
    Feasibility,
    /// Smoothness: `∫ (j/j_max)² + w_a (a/a_max)² + w_φ (φ/φ_max)²`, normalized by the horizon.
    Smooth,
}

/// One axis block of a QP.
pub(crate) struct AxisBlock<'a> {
    pub limits: AxisLimits,
    pub start: AxisSample,
    pub goal_alpha_rad: f64,
    /// The knot `K` (`1 ≤ K ≤ N`) where the axis must be at rest at the goal with its terminal
    /// swing conditions met; from there on it holds still (`N`: the end of the horizon).
    pub end_knot: usize,
    pub models: &'a [ModelSpec],
    pub lin: &'a Linearization,
    /// The axis never turns against its move's direction (no reversal), at the knots and half
    /// way between them; the planner sets it for moves from rest with the step ripple planned
    /// for (`AxisTask::monotone` in [`crate::planner`]).
    pub monotone: bool,
}

/// A QP over one or more axis blocks that share the grid and the tension rows.
pub(crate) struct Qp<'a> {
    pub n: usize,
    pub h_s: f64,
    pub swing_max_rad: f64,
    pub blocks: Vec<AxisBlock<'a>>,
    pub tension: &'a [TensionRow],
    pub objective: Objective,
    pub soft_terminal: bool,
    /// Proximal weight on `(α − α̂)` (a soft trust region).
    pub prox_weight: f64,
    /// Looser solver tolerances (the search's trials).
    pub fast: bool,
}

/// The solution of one axis block, in physical units.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct AxisSolution {
    pub alpha: Vec<f64>,
    pub v: Vec<f64>,
    pub a: Vec<f64>,
    /// Total terminal slack (normalized units: rad, rad/s, rad/s², rad), 0 with hard terminal.
    pub slack: f64,
    /// The largest single slack and its name.
    pub worst_slack: (f64, &'static str),
    /// Largest `|φ_k|` of any swing model over knots `1..=N` (rad).
    pub max_swing_rad: f64,
}

/// How a solve ended.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum QpOutcome {
    Solved(Vec<AxisSolution>),
    Infeasible,
    Failed(String),
}

#[derive(Default)]
struct Section {
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    b: Vec<f64>,
}

impl Section {
    /// Appends a row. Zero coefficients are stored too: the sparsity then depends on the
    /// structure of the problem alone, and a kept solver can take the next trial's data
    /// ([`SolverCache`]).
    fn row(&mut self, entries: &[(usize, f64)], rhs: f64) {
        let r = self.b.len();
        for &(c, val) in entries {
            self.i.push(r);
            self.j.push(c);
            self.v.push(val);
        }
        self.b.push(rhs);
    }
}

/// The `m × n` CSC matrix of triplets `(rows[i], cols[i], vals[i])` given in nondecreasing row
/// order, each `(row, column)` at most once (as [`Section::row`] appends them): a counting
/// sort by column, which keeps each column's rows in increasing order, in O(nnz) (clarabel's
/// `new_from_triplets` sorts, 2–3 % of a plan's instructions).
fn csc_from_row_ordered(m: usize, n: usize, rows: &[usize], cols: &[usize], vals: &[f64]) -> CscMatrix<f64> {
    debug_assert!(rows.windows(2).all(|w| w[0] <= w[1]), "triplets not in row order");
    let mut colptr = vec![0usize; n + 1];
    for &c in cols {
        colptr[c + 1] += 1;
    }
    for c in 0..n {
        colptr[c + 1] += colptr[c];
    }
    let mut next = colptr.clone();
    let mut rowval = vec![0usize; vals.len()];
    let mut nzval = vec![0.0; vals.len()];
    for ((&r, &c), &v) in rows.iter().zip(cols).zip(vals) {
        let at = next[c];
        debug_assert!(at == colptr[c] || rowval[at - 1] < r, "entry ({r}, {c}) given twice");
        rowval[at] = r;
        nzval[at] = v;
        next[c] += 1;
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

/// A clarabel solver kept from one solve for the next of the same structure.
///
/// The trials of one axis' minimum-time search differ in the horizon and the reference, not
/// in the structure of their QP (grid, models, the tension rows kept, the cones), so a solver
/// set up for one trial can take the next one's data in place (`update_data`): no new
/// ordering, symbolic factorization, equilibration or allocation. The data are scaled by the
/// first problem's equilibration, so the bits can differ from a fresh solve's; the sequence
/// of solves of one search is fixed, so a plan is still the same every time. One cache per
/// search thread and plan: nothing is shared between plans.
#[derive(Default)]
pub(crate) struct SolverCache {
    /// At most [`KEPT_SOLVERS`], the most recently used last.
    kept: Vec<Kept>,
    /// Solves that reused a kept solver.
    pub reused: usize,
    /// Fast solves whose solution without the angle boxes left them, solved again with them.
    pub rechecked: usize,
}

/// Solvers a cache keeps: the relaxed problem's and, when a solution left a box, the whole one's.
const KEPT_SOLVERS: usize = 2;

struct Kept {
    shape: Shape,
    solver: DefaultSolver<f64>,
}

/// What must be equal, besides the sparsity of `P` and `A` (which clarabel's `update_data`
/// checks itself, refusing a mismatch), for a solver to take new data: the cones and the
/// tolerance of its settings.
#[derive(PartialEq)]
struct Shape {
    cones: (usize, usize, Vec<usize>),
    tol_bits: u64,
}

/// Variable layout of one block (columns from `base`).
struct Layout {
    base: usize,
    n: usize,
    models: usize,
    slacks: usize,
}

impl Layout {
    fn alpha(&self, k: usize) -> usize {
        self.base + k
    }
    fn v(&self, k: usize) -> usize {
        self.base + (self.n + 1) + k
    }
    fn a(&self, k: usize) -> usize {
        self.base + 2 * (self.n + 1) + k
    }
    fn phi(&self, m: usize, k: usize) -> usize {
        self.base + (3 + 2 * m) * (self.n + 1) + k
    }
    fn dphi(&self, m: usize, k: usize) -> usize {
        self.base + (4 + 2 * m) * (self.n + 1) + k
    }
    fn jerk(&self, k: usize) -> usize {
        self.base + (3 + 2 * self.models) * (self.n + 1) + k
    }
    fn slack(&self, i: usize) -> usize {
        self.base + (3 + 2 * self.models) * (self.n + 1) + self.n + i
    }
}

/// Weight of the normalized terminal slack in the feasibility objective.
const SLACK_WEIGHT: f64 = 1e3;

/// Solver tolerance (gap and feasibility, clarabel's `tol_*`) of the minimum-time search's
/// trials: they only ask whether the terminal slack vanishes (`SLACK_TOL` 1e-5 in the planner,
/// on slacks of order one when it does not). Measured on the 24 benchmark moves: the same
/// horizon on every move as at 1e-6, 4 % fewer instructions.
const TRIAL_TOL: f64 = 1e-5;
/// Solver tolerance of the other fast solves (the final SCP steps, which the nonlinear check
/// follows).
const FAST_TOL: f64 = 1e-6;
/// Solver tolerance of a repeated solve (with iterative refinement) after a fast one failed.
const REFINED_TOL: f64 = 1e-7;
/// Ruiz equilibration passes of clarabel's setup (its default is 10). The variables are
/// already scaled by their limits (order one); measured on the benchmark moves, 3 passes give
/// the same horizons as 10 with 4 % fewer instructions; without equilibration some changed.
const EQUILIBRATE_ITERATIONS: u32 = 3;

impl Qp<'_> {
    fn layout(&self, block: &AxisBlock, base: usize, scale: &mut Vec<f64>) -> Layout {
        let zero_models = block.models.iter().filter(|m| m.terminal == Terminal::Zero).count();
        let amp_models = block.models.len() - zero_models;
        let slacks = if self.soft_terminal { 3 + 2 * zero_models + amp_models } else { 0 };
        let l = &block.limits;
        let n = self.n;
        let alpha_s = Self::alpha_scale(l);
        scale.extend(std::iter::repeat_n(alpha_s, n + 1));
        scale.extend(std::iter::repeat_n(l.dalpha_max_rad_s, n + 1));
        scale.extend(std::iter::repeat_n(l.ddalpha_max_rad_s2, n + 1));
        for m in block.models {
            scale.extend(std::iter::repeat_n(self.swing_max_rad, n + 1));
            scale.extend(std::iter::repeat_n(self.swing_max_rad * m.mode.omega_rad_s(), n + 1));
        }
        scale.extend(std::iter::repeat_n(l.jerk_max_rad_s3, n));
        scale.extend(std::iter::repeat_n(1.0, slacks));
        Layout { base, n, models: block.models.len(), slacks }
    }

    /// Scale of a block's drum angle (rad): its working range, at least 1 rad.
    fn alpha_scale(l: &AxisLimits) -> f64 {
        (l.alpha_max_rad - l.alpha_min_rad).abs().max(1.0)
    }

    /// Scale of the exciting acceleration of a block (m/s²): `max |x'| · α̈_max`.
    fn u_scale(block: &AxisBlock) -> f64 {
        let u_s = block.lin.u_coef.iter().map(|c| c[2].abs()).fold(0.0, f64::max) * block.limits.ddalpha_max_rad_s2;
        if u_s.is_finite() && u_s > 0.0 {
            u_s
        } else {
            1.0
        }
    }

    /// How far a tension row can move from `T̂` within the boxes (N): rows whose bounds are
    /// farther are left out of the QP (the nonlinear check covers them).
    fn reach(&self, row: &TensionRow) -> f64 {
        let mut reach = 0.0;
        for &(bi, d) in &row.terms {
            let Some(block) = self.blocks.get(bi) else { continue };
            let l = &block.limits;
            let w = block.models.first().map(|m| m.mode.omega_rad_s()).unwrap_or(1.0);
            reach += d[1].abs() * 2.0 * Self::u_scale(block)
                + d[2].abs() * 2.0 * self.swing_max_rad
                + d[3].abs() * 2.0 * self.swing_max_rad * w
                + d[0].abs() * 0.3 * (l.alpha_max_rad - l.alpha_min_rad).abs();
        }
        reach
    }

    /// Builds and solves the QP with a fresh solver.
    pub fn solve(&self) -> QpOutcome {
        self.solve_with(&mut SolverCache::default())
    }

    /// Builds and solves the QP, reusing a solver of `cache` kept from an earlier solve when
    /// this problem has the same structure (see [`SolverCache`]).
    ///
    /// A fast solve (a search trial or a final SCP step) is made first without the drum-angle
    /// and swing-angle boxes, which seldom bind: if its solution keeps within them it is the
    /// solution of the whole problem (a relaxation's optimum that is feasible for the original
    /// is optimal for it), otherwise the whole problem is solved. A coarse trial then has a
    /// sixth fewer rows; on the benchmark moves no solve needed the whole problem
    /// (`a_solve_that_leaves_a_box_is_solved_again_with_it` covers that case).
    pub fn solve_with(&self, cache: &mut SolverCache) -> QpOutcome {
        if !self.fast {
            return self.solve_rows(cache, true);
        }
        let relaxed = self.solve_rows(cache, false);
        match &relaxed {
            QpOutcome::Solved(sols) if sols.iter().zip(&self.blocks).all(|(s, b)| self.within_angle_boxes(s, b)) => {
                relaxed
            }
            // The relaxation infeasible: so is the whole problem.
            QpOutcome::Infeasible => relaxed,
            _ => {
                cache.rechecked += 1;
                self.solve_rows(cache, true)
            }
        }
    }

    /// Whether a solution keeps its drum angles within the block's limits and its swing within
    /// `swing_max_rad`, to the trial's solver accuracy.
    fn within_angle_boxes(&self, sol: &AxisSolution, block: &AxisBlock) -> bool {
        let l = &block.limits;
        let tol_rad = TRIAL_TOL * Self::alpha_scale(l);
        sol.alpha.iter().skip(1).all(|&a| a >= l.alpha_min_rad - tol_rad && a <= l.alpha_max_rad + tol_rad)
            && sol.max_swing_rad <= self.swing_max_rad * (1.0 + TRIAL_TOL)
    }

    /// Builds and solves the QP, with or without the boxes on `α` and `φ`.
    fn solve_rows(&self, cache: &mut SolverCache, with_angle_boxes: bool) -> QpOutcome {
        let t_build = std::time::Instant::now();
        let n = self.n;
        let consistent = n > 0
            && self.h_s.is_finite()
            && self.h_s > 0.0
            && self.blocks.iter().all(|b| {
                b.lin.alpha.len() == n + 1
                    && b.lin.u_coef.len() == n + 1
                    && b.lin.u_hat.len() == n + 1
                    && b.lin.phi_hat.len() >= b.models.len().min(1)
                    && b.lin.phi_hat.iter().chain(&b.lin.dphi_hat).all(|v| v.len() == n + 1)
                    && b.lin.dphi_hat.len() == b.lin.phi_hat.len()
                    && (1..=n).contains(&b.end_knot)
            });
        if !consistent {
            return QpOutcome::Failed("inconsistent problem data (grid, linearization lengths or end knot)".into());
        }
        let h = self.h_s;
        let mut sc = Vec::new();
        let mut lays = Vec::with_capacity(self.blocks.len());
        for b in &self.blocks {
            let base = sc.len();
            let lay = self.layout(b, base, &mut sc);
            lays.push(lay);
        }
        let nv = sc.len();
        let e = |c: usize, coef: f64| (c, coef * sc[c]);
        // `coef · u_k` of a block, with `u_k = c₀ α_k + c₁ v_k + c₂ a_k + c₃` substituted:
        // the entries on `α_k, v_k, a_k` and the constant `coef · c₃`.
        let u_terms = |lay: &Layout, lin: &Linearization, k: usize, coef: f64| {
            let c = lin.u_coef[k];
            ([e(lay.alpha(k), coef * c[0]), e(lay.v(k), coef * c[1]), e(lay.a(k), coef * c[2])], coef * c[3])
        };
        let mut eq = Section::default();
        let mut ineq = Section::default();
        let mut soc = Section::default();
        let mut soc_dims = Vec::new();
        let mut p_diag = vec![0.0; nv];
        let mut q = vec![0.0; nv];
        let mut slack_names: Vec<Vec<&'static str>> = Vec::new();
        let soft = self.soft_terminal;
        let horizon = h * n as f64;
        let norm = 1.0 / horizon.max(1e-6);

        for (block, lay) in self.blocks.iter().zip(&lays) {
            // Start state.
            eq.row(&[e(lay.alpha(0), 1.0)], block.start.alpha_rad);
            eq.row(&[e(lay.v(0), 1.0)], block.start.dalpha_rad_s);
            eq.row(&[e(lay.a(0), 1.0)], block.start.ddalpha_rad_s2);
            for (m, spec) in block.models.iter().enumerate() {
                eq.row(&[e(lay.phi(m, 0), 1.0)], spec.start[0]);
                eq.row(&[e(lay.dphi(m, 0), 1.0)], spec.start[1]);
            }
            // Triple integrator.
            for k in 0..n {
                let (a0, v0, c0, j0) = (lay.alpha(k), lay.v(k), lay.a(k), lay.jerk(k));
                eq.row(
                    &[e(lay.alpha(k + 1), 1.0), e(a0, -1.0), e(v0, -h), e(c0, -0.5 * h * h), e(j0, -h * h * h / 6.0)],
                    0.0,
                );
                eq.row(&[e(lay.v(k + 1), 1.0), e(v0, -1.0), e(c0, -h), e(j0, -0.5 * h * h)], 0.0);
                eq.row(&[e(lay.a(k + 1), 1.0), e(c0, -1.0), e(j0, -h)], 0.0);
            }
            // Swing models, driven by the linearized exciting acceleration (substituted).
            for (m, spec) in block.models.iter().enumerate() {
                let d = discretize(&spec.mode, h);
                for k in 0..n {
                    let def = spec.defects.get(k).copied().unwrap_or([0.0; 2]);
                    for (r, &def_r) in def.iter().enumerate() {
                        let next = if r == 0 { lay.phi(m, k + 1) } else { lay.dphi(m, k + 1) };
                        let (u0, c0) = u_terms(lay, block.lin, k, -d.gamma0[r]);
                        let (u1, c1) = u_terms(lay, block.lin, k + 1, -d.gamma1[r]);
                        eq.row(
                            &[
                                e(next, 1.0),
                                e(lay.phi(m, k), -d.phi[r][0]),
                                e(lay.dphi(m, k), -d.phi[r][1]),
                                u0[0],
                                u0[1],
                                u0[2],
                                u1[0],
                                u1[1],
                                u1[2],
                            ],
                            def_r - c0 - c1,
                        );
                    }
                }
            }
            // Terminal conditions.
            let mut names: Vec<&'static str> = Vec::new();
            let term = |eq: &mut Section,
                        ineq: &mut Section,
                        names: &mut Vec<&'static str>,
                        var: usize,
                        coef: f64,
                        target: f64,
                        name: &'static str| {
                if soft {
                    let s = lay.slack(names.len());
                    names.push(name);
                    // coef·x − target ≤ σ and −(coef·x − target) ≤ σ.
                    ineq.row(&[e(var, coef), e(s, -1.0)], target);
                    ineq.row(&[e(var, -coef), e(s, -1.0)], -target);
                } else {
                    eq.row(&[e(var, coef)], target);
                }
            };
            // At the end knot; past it the jerk is zero, which with the rest there holds the axis
            // at the goal (the equalities `α_k = goal, v_k = a_k = 0` for `k > K` would repeat
            // what the integrator rows already imply).
            let ke = block.end_knot;
            term(&mut eq, &mut ineq, &mut names, lay.alpha(ke), 1.0, block.goal_alpha_rad, "goal angle");
            term(&mut eq, &mut ineq, &mut names, lay.v(ke), 1.0, 0.0, "rest speed");
            term(&mut eq, &mut ineq, &mut names, lay.a(ke), 1.0, 0.0, "rest acceleration");
            for k in ke..n {
                eq.row(&[e(lay.jerk(k), 1.0)], 0.0);
            }
            for (m, spec) in block.models.iter().enumerate() {
                let w = spec.mode.omega_rad_s();
                match spec.terminal {
                    Terminal::Zero => {
                        term(&mut eq, &mut ineq, &mut names, lay.phi(m, ke), 1.0, 0.0, "residual swing angle");
                        term(&mut eq, &mut ineq, &mut names, lay.dphi(m, ke), 1.0 / w, 0.0, "residual swing rate");
                    }
                    Terminal::Amplitude { max_m } => {
                        // (max/ℓ + σ, φ_N, φ̇_N/ω) in the second-order cone; s = b − A x.
                        let mut first = vec![];
                        if soft {
                            let s = lay.slack(names.len());
                            names.push("robust residual swing");
                            first.push(e(s, -1.0));
                            // σ ≥ 0 (the L1 slacks get it from their two rows).
                            ineq.row(&[e(s, -1.0)], 0.0);
                        }
                        soc.row(&first, max_m / spec.mode.length_m);
                        soc.row(&[e(lay.phi(m, ke), -1.0)], 0.0);
                        soc.row(&[e(lay.dphi(m, ke), -1.0 / w)], 0.0);
                        soc_dims.push(3);
                    }
                }
            }
            slack_names.push(names);
            // Boxes: x ≤ hi and −x ≤ −lo.
            let l = &block.limits;
            let boxed = |ineq: &mut Section, var: usize, lo: f64, hi: f64| {
                ineq.row(&[e(var, 1.0)], hi);
                ineq.row(&[e(var, -1.0)], -lo);
            };
            // Monotone: the speed never against the move's direction, `−sign(Δα) · v ≤ 0`, at the
            // knots and half way between them (`v_k + a_k h/2 + j_k h²/8`: the speed is quadratic
            // in between, and the knots alone let it dip a few hundredths of a step back).
            let direction = (block.goal_alpha_rad - block.start.alpha_rad).signum();
            let monotone = block.monotone && block.goal_alpha_rad != block.start.alpha_rad;
            if monotone {
                for k in 0..n {
                    ineq.row(
                        &[
                            e(lay.v(k), -direction),
                            e(lay.a(k), -direction * 0.5 * h),
                            e(lay.jerk(k), -direction * h * h / 8.0),
                        ],
                        0.0,
                    );
                }
            }
            for k in 1..=n {
                if monotone {
                    ineq.row(&[e(lay.v(k), -direction)], 0.0);
                }
                if with_angle_boxes {
                    boxed(&mut ineq, lay.alpha(k), l.alpha_min_rad, l.alpha_max_rad);
                }
                boxed(&mut ineq, lay.v(k), -l.dalpha_max_rad_s, l.dalpha_max_rad_s);
                boxed(&mut ineq, lay.a(k), -l.ddalpha_max_rad_s2, l.ddalpha_max_rad_s2);
                if with_angle_boxes {
                    for m in 0..block.models.len() {
                        boxed(&mut ineq, lay.phi(m, k), -self.swing_max_rad, self.swing_max_rad);
                    }
                }
            }
            for k in 0..n {
                boxed(&mut ineq, lay.jerk(k), -l.jerk_max_rad_s3, l.jerk_max_rad_s3);
                // The speed between knots k and k+1 is quadratic in time (constant jerk), with
                // Bernstein coefficients v_k, v_k + a_k h/2, v_{k+1}; it lies within their hull.
                // With the knots' boxes, bounding the middle one keeps |α̇| ≤ dalpha_max over the
                // whole interval (the knots alone let it bulge 0.2 % over between them), and costs
                // nothing where the speed peaks at a knot (there the middle one equals it).
                let mid = [e(lay.v(k), 1.0), e(lay.a(k), 0.5 * h)];
                ineq.row(&mid, l.dalpha_max_rad_s);
                ineq.row(&mid.map(|(c, v)| (c, -v)), l.dalpha_max_rad_s);
            }
            // Objective in scaled variables.
            let jerk_w = match self.objective {
                Objective::Smooth => 1.0,
                Objective::Feasibility => 1e-4,
            };
            for k in 0..n {
                p_diag[lay.jerk(k)] += 2.0 * jerk_w * h * norm;
            }
            if self.objective == Objective::Smooth {
                for k in 0..=n {
                    p_diag[lay.a(k)] += 2.0 * 0.05 * h * norm;
                    for m in 0..block.models.len() {
                        p_diag[lay.phi(m, k)] += 2.0 * 0.05 * h * norm;
                    }
                }
            }
            if self.prox_weight > 0.0 {
                for k in 0..=n {
                    // w (α − α̂)² in scaled units: w (x̃ − α̂/s)².
                    let c = lay.alpha(k);
                    let w = self.prox_weight / (n + 1) as f64;
                    p_diag[c] += 2.0 * w;
                    q[c] += -2.0 * w * block.lin.alpha[k] / sc[c];
                }
            }
            for i in 0..lay.slacks {
                q[lay.slack(i)] += SLACK_WEIGHT;
            }
        }
        // Tensions: rows whose bound is out of reach of every move the boxes allow (within a
        // trust band of the reference angle) are left out; the nonlinear check covers them.
        for row in self.tension {
            if row.k > n {
                continue;
            }
            let k = row.k;
            let mut base = row.t_hat;
            let mut ent = Vec::with_capacity(4 * row.terms.len());
            let reach = self.reach(row);
            for &(bi, d) in &row.terms {
                let (Some(block), Some(lay)) = (self.blocks.get(bi), lays.get(bi)) else { continue };
                if block.models.is_empty() {
                    continue;
                }
                let lin = block.lin;
                base -=
                    d[0] * lin.alpha[k] + d[1] * lin.u_hat[k] + d[2] * lin.phi_hat[0][k] + d[3] * lin.dphi_hat[0][k];
                // ∂T/∂u · u_k, substituted: its α_k entry joins ∂T/∂α's.
                let (u, c) = u_terms(lay, lin, k, d[1]);
                base += c;
                ent.extend_from_slice(&[
                    (u[0].0, u[0].1 + e(lay.alpha(k), d[0]).1),
                    u[1],
                    u[2],
                    e(lay.phi(0, k), d[2]),
                    e(lay.dphi(0, k), d[3]),
                ]);
            }
            if row.hi_n.is_finite() && row.t_hat + reach > row.hi_n {
                ineq.row(&ent, row.hi_n - base);
            }
            if row.lo_n.is_finite() && row.t_hat - reach < row.lo_n {
                let neg: Vec<(usize, f64)> = ent.iter().map(|&(c, v)| (c, -v)).collect();
                ineq.row(&neg, base - row.lo_n);
            }
        }

        // Assemble A = [eq; ineq; soc].
        let (m_eq, m_in, m_soc) = (eq.b.len(), ineq.b.len(), soc.b.len());
        let nnz = eq.i.len() + ineq.i.len() + soc.i.len();
        let (mut ai, mut aj, mut av) = (Vec::with_capacity(nnz), Vec::with_capacity(nnz), Vec::with_capacity(nnz));
        let mut b = Vec::with_capacity(m_eq + m_in + m_soc);
        for (sec, off) in [(&eq, 0), (&ineq, m_eq), (&soc, m_eq + m_in)] {
            ai.extend(sec.i.iter().map(|r| r + off));
            aj.extend_from_slice(&sec.j);
            av.extend_from_slice(&sec.v);
            b.extend_from_slice(&sec.b);
        }
        if !(av.iter().all(|v| v.is_finite()) && b.iter().all(|v| v.is_finite()) && q.iter().all(|v| v.is_finite())) {
            return QpOutcome::Failed("non-finite problem data".into());
        }
        let m_total = b.len();
        let a_mat = csc_from_row_ordered(m_total, nv, &ai, &aj, &av);
        let idx: Vec<usize> = (0..nv).filter(|&i| p_diag[i] != 0.0).collect();
        let p_mat =
            CscMatrix::new_from_triplets(nv, nv, idx.clone(), idx.clone(), idx.iter().map(|&i| p_diag[i]).collect());
        let mut cones: Vec<SupportedConeT<f64>> = vec![ZeroConeT(m_eq), NonnegativeConeT(m_in)];
        cones.extend(soc_dims.iter().map(|&d| SecondOrderConeT(d)));
        // Fast solves (the search's trials, the final SCP steps: the nonlinear check follows)
        // run without iterative refinement, at TRIAL_TOL (trials) or FAST_TOL; a fast solve
        // that ends in any failure status is repeated with refinement at REFINED_TOL before
        // giving up.
        let debug = std::env::var_os("CBRC_PLANNER_DEBUG").is_some();
        let mut attempt = if self.fast { 0 } else { 1 };
        let (status, x) = loop {
            let fast = attempt == 0;
            let tol = match (fast, soft) {
                (true, true) => TRIAL_TOL,
                (true, false) => FAST_TOL,
                (false, _) => REFINED_TOL,
            };
            let settings = DefaultSettings::<f64> {
                equilibrate_max_iter: EQUILIBRATE_ITERATIONS,
                verbose: std::env::var_os("CBRC_PLANNER_VERBOSE").is_some(),
                max_iter: 100,
                presolve_enable: false,
                tol_gap_abs: tol,
                tol_gap_rel: tol,
                tol_feas: tol,
                iterative_refinement_enable: !fast,
                iterative_refinement_max_iter: 3,
                ..DefaultSettings::default()
            };
            // Only the first (fast) attempt keeps or reuses a solver: a repeated one starts afresh.
            let shape = fast.then(|| Shape { cones: (m_eq, m_in, soc_dims.clone()), tol_bits: tol.to_bits() });
            let kept = shape
                .as_ref()
                .and_then(|sh| cache.kept.iter().position(|k| k.shape == *sh))
                .map(|i| cache.kept.remove(i));
            let solved = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                let t0 = std::time::Instant::now();
                // A kept solver that refuses the data (another sparsity) is replaced by a fresh one.
                let updated = kept.and_then(|k| {
                    let mut solver = k.solver;
                    solver.update_data(&p_mat, &q, &a_mat, &b).is_ok().then_some(solver)
                });
                let reused = updated.is_some();
                let mut solver = match updated {
                    Some(solver) => solver,
                    None => DefaultSolver::new(&p_mat, &q, &a_mat, &b, &cones, settings).map_err(|e| e.to_string())?,
                };
                solver.solve();
                if debug {
                    eprintln!(
                        "qp: {:.2} ms (build {:.2} ms), n={nv} m={m_total} status={:?} iters={} fast={fast} reused={reused} angle_boxes={with_angle_boxes}",
                        t0.elapsed().as_secs_f64() * 1e3,
                        t_build.elapsed().as_secs_f64() * 1e3 - t0.elapsed().as_secs_f64() * 1e3,
                        solver.solution.status,
                        solver.solution.iterations
                    );
                }
                let out = (solver.solution.status, solver.solution.x.clone());
                Ok::<_, String>((out, solver, reused))
            }));
            let (status, x) = match solved {
                Ok(Ok((v, solver, reused))) => {
                    if let Some(shape) = shape {
                        if cache.kept.len() >= KEPT_SOLVERS {
                            cache.kept.remove(0);
                        }
                        cache.kept.push(Kept { shape, solver });
                        cache.reused += usize::from(reused);
                    }
                    v
                }
                Ok(Err(e)) => return QpOutcome::Failed(format!("setup: {e}")),
                Err(_) => return QpOutcome::Failed("solver failed internally".into()),
            };
            let usable = matches!(
                status,
                SolverStatus::Solved
                    | SolverStatus::AlmostSolved
                    | SolverStatus::PrimalInfeasible
                    | SolverStatus::AlmostPrimalInfeasible
            );
            if usable || attempt == 1 {
                break (status, x);
            }
            attempt = 1;
        };
        match status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => return QpOutcome::Infeasible,
            // DualInfeasible (unbounded), MaxIterations, MaxTime, NumericalError,
            // InsufficientProgress, CallbackTerminated, Unsolved: no usable answer.
            other => return QpOutcome::Failed(format!("{other:?}")),
        }
        if x.len() != nv || !x.iter().all(|v| v.is_finite()) {
            return QpOutcome::Failed("non-finite solution".into());
        }
        let phys = |c: usize| x[c] * sc[c];
        let sols = lays
            .iter()
            .zip(&slack_names)
            .map(|(lay, names)| {
                let mut worst = (0.0, "none");
                let mut slack = 0.0;
                for (i, name) in names.iter().enumerate() {
                    let s = phys(lay.slack(i)).max(0.0);
                    slack += s;
                    if s > worst.0 {
                        worst = (s, *name);
                    }
                }
                let max_swing_rad = (0..lay.models)
                    .flat_map(|m| (1..=n).map(move |k| (m, k)))
                    .map(|(m, k)| phys(lay.phi(m, k)).abs())
                    .fold(0.0, f64::max);
                AxisSolution {
                    max_swing_rad,
                    alpha: (0..=n).map(|k| phys(lay.alpha(k))).collect(),
                    v: (0..=n).map(|k| phys(lay.v(k))).collect(),
                    a: (0..=n).map(|k| phys(lay.a(k))).collect(),
                    slack,
                    worst_slack: worst,
                }
            })
            .collect();
        QpOutcome::Solved(sols)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discretize::rk4_step;

    /// The limits of the tests' axis.
    pub(super) fn test_limits() -> AxisLimits {
        AxisLimits {
            alpha_min_rad: 0.0,
            alpha_max_rad: 40.0,
            dalpha_max_rad_s: 30.0,
            ddalpha_max_rad_s2: 150.0,
            jerk_max_rad_s3: 1500.0,
        }
    }

    /// Linear kinematics (`u = c·α̈`, `c` in m/rad) on `n` steps, at rest at α = 5 rad.
    fn linear_kinematics(n: usize, c: f64) -> Linearization {
        Linearization {
            alpha: vec![5.0; n + 1],
            u_coef: vec![[0.0, 0.0, c, 0.0]; n + 1],
            u_hat: vec![0.0; n + 1],
            phi_hat: vec![vec![0.0; n + 1]],
            dphi_hat: vec![vec![0.0; n + 1]],
        }
    }

    /// One undamped pendulum of 0.5 m, starting still and to end still.
    fn half_metre_pendulum() -> Vec<ModelSpec> {
        let mode = SwingMode { length_m: 0.5, gain: 1.0, damping_ratio: 0.0 };
        vec![ModelSpec { mode, start: [0.0, 0.0], terminal: Terminal::Zero, defects: vec![] }]
    }

    /// The smooth QP of one axis of [`test_limits`] from rest at 5 rad to rest at 35 rad on `n`
    /// steps of `h` seconds, ending at `end_knot`, swing within 0.2 rad.
    fn smooth_move_to_35<'a>(
        n: usize,
        h: f64,
        end_knot: usize,
        models: &'a [ModelSpec],
        lin: &'a Linearization,
    ) -> Qp<'a> {
        Qp {
            n,
            h_s: h,
            swing_max_rad: 0.2,
            blocks: vec![AxisBlock {
                limits: test_limits(),
                start: AxisSample::rest(5.0),
                goal_alpha_rad: 35.0,
                end_knot,
                models,
                lin,
                monotone: false,
            }],
            tension: &[],
            objective: Objective::Smooth,
            soft_terminal: false,
            prox_weight: 0.0,
            fast: false,
        }
    }

    /// A fast solve first leaves the drum-angle and swing-angle boxes out; when its solution
    /// leaves one, the whole problem is solved again and the answer is the whole problem's.
    /// Here a smooth 2.6 s move is given 0.8 of the swing its relaxed optimum has.
    #[test]
    fn a_solve_that_leaves_a_box_is_solved_again_with_it() {
        let (n, c) = (30, 0.02);
        let lin = linear_kinematics(n, c);
        let models = half_metre_pendulum();
        let problem = |fast: bool, swing_max_rad: f64| Qp {
            fast,
            swing_max_rad,
            ..smooth_move_to_35(n, 2.6 / n as f64, n, &models, &lin)
        };
        let mut cache = SolverCache::default();
        let QpOutcome::Solved(free) = problem(true, 1.0).solve_with(&mut cache) else {
            panic!("the loose move is not solved")
        };
        assert_eq!(cache.rechecked, 0, "a loose swing bound binds");
        let bound = 0.8 * free[0].max_swing_rad;
        assert!(bound > 1e-3, "the move hardly swings: {bound} rad");
        let QpOutcome::Solved(kept) = problem(true, bound).solve_with(&mut cache) else {
            panic!("the tight move is not solved")
        };
        assert_eq!(cache.rechecked, 1, "the relaxed solution was not checked against the bound");
        assert!(kept[0].max_swing_rad <= bound * (1.0 + 1e-4), "{} rad above {bound} rad", kept[0].max_swing_rad);
        let QpOutcome::Solved(full) = problem(false, bound).solve() else { panic!("the whole problem is not solved") };
        for k in 0..=n {
            assert!(
                (kept[0].alpha[k] - full[0].alpha[k]).abs() <= 1e-3,
                "knot {k}: {} vs {}",
                kept[0].alpha[k],
                full[0].alpha[k]
            );
        }
    }

    /// A kept solver takes the data of the next problem of the same structure. The search's
    /// soft-terminal trials at three horizons, solved in one cache, reuse it and give the
    /// fresh solvers' terminal slack (so the same verdict: the shortest misses the goal);
    /// smooth plans at two horizons (a unique optimum) give the fresh solvers' angles; a
    /// problem of another structure (another grid) is set up afresh.
    #[test]
    fn a_kept_solver_solves_the_next_problem_as_a_fresh_one() {
        let (n, c) = (30, 0.02);
        let lin = linear_kinematics(n, c);
        let models = half_metre_pendulum();
        let problem = |horizon: f64, soft: bool| Qp {
            soft_terminal: soft,
            objective: if soft { Objective::Feasibility } else { Objective::Smooth },
            prox_weight: if soft { 1e-3 } else { 0.0 },
            fast: true,
            ..smooth_move_to_35(n, horizon / n as f64, n, &models, &lin)
        };
        let both = |cache: &mut SolverCache, horizon: f64, soft: bool| match (
            problem(horizon, soft).solve_with(cache),
            problem(horizon, soft).solve(),
        ) {
            (QpOutcome::Solved(mut k), QpOutcome::Solved(mut f)) => (k.swap_remove(0), f.swap_remove(0)),
            other => panic!("{horizon} s not solved: {other:?}"),
        };
        let mut cache = SolverCache::default();
        for (i, horizon) in [2.6, 1.3, 2.2].into_iter().enumerate() {
            let (k, f) = both(&mut cache, horizon, true);
            assert_eq!(cache.reused, i, "trial {i}");
            assert!((k.slack - f.slack).abs() <= 1e-4 * (1.0 + f.slack), "{horizon} s: {} vs {}", k.slack, f.slack);
            assert_eq!(k.slack > 1e-3, horizon < 1.5, "{horizon} s: slack {}", k.slack);
        }
        let mut cache = SolverCache::default();
        for horizon in [2.6, 2.4] {
            let (k, f) = both(&mut cache, horizon, false);
            for j in 0..=n {
                assert!(
                    (k.alpha[j] - f.alpha[j]).abs() <= 1e-4,
                    "{horizon} s, knot {j}: {} vs {}",
                    k.alpha[j],
                    f.alpha[j]
                );
            }
        }
        assert_eq!(cache.reused, 1);
        let lin_other = linear_kinematics(n + 1, c);
        let other = Qp { fast: true, ..smooth_move_to_35(n + 1, 2.6 / (n + 1) as f64, n + 1, &models, &lin_other) };
        assert!(matches!(other.solve_with(&mut cache), QpOutcome::Solved(_)));
        assert_eq!(cache.reused, 1, "a different grid must not reuse the kept solver");
    }

    /// Runge–Kutta substeps per knot interval in [`pendulum_under`].
    const RK_SUBSTEPS: usize = 40;

    /// The continuous 0.5 m pendulum φ̈ = −(g/ℓ) φ − c α̈(t)/ℓ, driven by the solution's
    /// acceleration (linear between knots `h` seconds apart) from rest, integrated by
    /// Runge–Kutta over all its knots; `observe(i, z)` sees the state after `i` substeps.
    /// Returns the final state (φ, φ̇).
    fn pendulum_under(s: &AxisSolution, h: f64, c: f64, mut observe: impl FnMut(usize, [f64; 2])) -> [f64; 2] {
        let n = s.a.len() - 1;
        let w2 = crate::model::G_M_S2 / 0.5;
        let acc = |t: f64| {
            let k = ((t / h).floor() as usize).min(n - 1);
            let tau = (t - k as f64 * h) / h;
            s.a[k] + (s.a[k + 1] - s.a[k]) * tau
        };
        let f = |t: f64, z: [f64; 2]| [z[1], -w2 * z[0] - c * acc(t) / 0.5];
        let (mut z, dt) = ([0.0f64, 0.0f64], h / RK_SUBSTEPS as f64);
        for i in 0..(n * RK_SUBSTEPS) {
            observe(i, z);
            z = rk4_step(&f, i as f64 * dt, z, dt);
        }
        z
    }

    /// The swing amplitude (m) of the 0.5 m pendulum in state `z`.
    fn amplitude_m(z: [f64; 2]) -> f64 {
        let w2 = crate::model::G_M_S2 / 0.5;
        0.5 * z[0].hypot(z[1] / w2.sqrt())
    }

    /// With linear kinematics (`u = c·α̈`), the QP's rest-to-rest solution, replayed through
    /// an independent Runge–Kutta integration of the continuous pendulum driven by the
    /// solution's piecewise-linear acceleration, ends without swing and within the limits.
    #[test]
    fn rest_to_rest_solution_is_swing_free_in_continuous_time() {
        let n = 50;
        let c = 0.02; // m/rad
        let lin = linear_kinematics(n, c);
        let models = half_metre_pendulum();
        let horizon = 2.2;
        let h = horizon / n as f64;
        let qp = smooth_move_to_35(n, h, n, &models, &lin);
        let QpOutcome::Solved(sol) = qp.solve() else { panic!("not solved") };
        let s = &sol[0];
        assert!((s.alpha[n] - 35.0).abs() < 1e-6 && s.v[n].abs() < 1e-6 && s.a[n].abs() < 1e-6);
        for k in 0..=n {
            assert!(s.v[k].abs() <= 30.0 + 1e-6 && s.a[k].abs() <= 150.0 + 1e-6);
            if k < n {
                assert!(((s.a[k + 1] - s.a[k]) / h).abs() <= 1500.0 * (1.0 + 1e-6));
            }
        }
        // Continuous pendulum φ̈ = −(g/ℓ) φ − c α̈(t)/ℓ, α̈ linear between knots.
        let mut peak: f64 = 0.0;
        let z = pendulum_under(s, h, c, |_, z| peak = peak.max(z[0].abs()));
        assert!(peak > 0.01, "the move swings on the way: {peak}");
        assert!(peak <= 0.2 * 1.01, "swing bound: {peak}");
        let amp = amplitude_m(z);
        assert!(amp < 1e-6, "residual amplitude {amp} m");
    }

    /// With an end knot `K < N` the axis is at rest at the goal from `K` on (to solver accuracy),
    /// and the pendulum, driven by the solution's piecewise-linear acceleration in an independent
    /// Runge–Kutta integration, is still at `K` and stays so to `N`.
    #[test]
    fn end_knot_holds_the_axis_still_and_swing_free() {
        let (n, ke) = (50, 30);
        let c = 0.02; // m/rad
        let lin = linear_kinematics(n, c);
        let models = half_metre_pendulum();
        // The move took 2.2 s on 50 steps above; here it has 30 steps of the same 0.044 s.
        let h = 2.2 / ke as f64;
        let qp = |end_knot: usize| smooth_move_to_35(n, h, end_knot, &models, &lin);
        let QpOutcome::Solved(sol) = qp(ke).solve() else { panic!("not solved") };
        let s = &sol[0];
        for k in ke..=n {
            assert!((s.alpha[k] - 35.0).abs() < 1e-6 && s.v[k].abs() < 1e-6 && s.a[k].abs() < 1e-6, "knot {k}");
        }
        assert!((s.alpha[ke - 3] - 35.0).abs() > 1e-3, "the axis still moves before its end knot");
        let mut amp_at_end_knot = f64::NAN;
        let z = pendulum_under(s, h, c, |i, z| {
            if i == ke * RK_SUBSTEPS {
                amp_at_end_knot = amplitude_m(z);
            }
        });
        let amp = amplitude_m(z);
        assert!(amp_at_end_knot < 1e-6 && amp < 1e-6, "amplitude {amp_at_end_knot} m at K, {amp} m at N");
        // Too early an end knot (the same move in 10 steps of 0.044 s) is infeasible; an end
        // knot outside 1..=N is refused as inconsistent data.
        assert!(matches!(qp(10).solve(), QpOutcome::Infeasible | QpOutcome::Failed(_)));
        assert!(matches!(qp(0).solve(), QpOutcome::Failed(s) if s.contains("end knot")));
        assert!(matches!(qp(n + 1).solve(), QpOutcome::Failed(s) if s.contains("end knot")));
    }

    /// Too short a horizon: the hard problem is infeasible, the soft one reports the slack.
    #[test]
    fn infeasible_and_soft_terminal() {
        let n = 20;
        let limits = test_limits();
        let lin = linear_kinematics(n, 0.02);
        let models = half_metre_pendulum();
        let mk = |soft| Qp {
            n,
            h_s: 0.3 / n as f64,
            swing_max_rad: 0.2,
            blocks: vec![AxisBlock {
                limits,
                start: AxisSample::rest(5.0),
                goal_alpha_rad: 35.0,
                end_knot: n,
                models: &models,
                lin: &lin,
                monotone: false,
            }],
            tension: &[],
            objective: Objective::Feasibility,
            soft_terminal: soft,
            prox_weight: 0.0,
            fast: true,
        };
        assert!(matches!(mk(false).solve(), QpOutcome::Infeasible | QpOutcome::Failed(_)));
        let QpOutcome::Solved(s) = mk(true).solve() else { panic!("soft problem not solved") };
        assert!(s[0].slack > 1.0 && s[0].worst_slack.1 == "goal angle", "{:?}", s[0].worst_slack);
    }
}

#[cfg(test)]
mod robust_tests {
    use super::*;
    use tests::test_limits;

    fn solve_with(models: &[ModelSpec], horizon: f64) -> f64 {
        let n = 20;
        let limits = test_limits();
        let lin = Linearization {
            alpha: vec![20.0; n + 1],
            u_coef: vec![[0.0, 0.0, 0.02, 0.0]; n + 1],
            u_hat: vec![0.0; n + 1],
            phi_hat: vec![vec![0.0; n + 1]; models.len()],
            dphi_hat: vec![vec![0.0; n + 1]; models.len()],
        };
        let qp = Qp {
            n,
            h_s: horizon / n as f64,
            swing_max_rad: 0.2,
            blocks: vec![AxisBlock {
                limits,
                start: AxisSample::rest(20.0),
                goal_alpha_rad: 21.0,
                end_knot: n,
                models,
                lin: &lin,
                monotone: false,
            }],
            tension: &[],
            objective: Objective::Feasibility,
            soft_terminal: true,
            prox_weight: 1e-3,
            fast: true,
        };
        match qp.solve() {
            QpOutcome::Solved(s) => s[0].slack,
            other => panic!("{other:?}"),
        }
    }

    /// Loose amplitude models next to the nominal one do not change what is feasible.
    #[test]
    fn loose_robust_models_do_not_constrain() {
        let mode = |l: f64| SwingMode { length_m: l, gain: 1.0, damping_ratio: 0.0 };
        let nominal = ModelSpec { mode: mode(0.5), start: [0.0; 2], terminal: Terminal::Zero, defects: vec![] };
        let loose = |l: f64| ModelSpec {
            mode: mode(l),
            start: [0.0; 2],
            terminal: Terminal::Amplitude { max_m: 1.0 },
            defects: vec![],
        };
        let one = solve_with(std::slice::from_ref(&nominal), 1.2);
        let three = solve_with(&[nominal.clone(), loose(0.425), loose(0.575)], 1.2);
        assert!(one < 1e-6, "{one}");
        assert!(three < 1e-6, "{three}");
    }
}

#[cfg(test)]
mod soc_slack_tests {
    use super::*;
    use tests::test_limits;

    /// The slack of a soft amplitude condition is never negative (it would tighten the cone).
    #[test]
    fn soft_amplitude_slack_is_nonnegative() {
        let n = 20;
        let limits = test_limits();
        let mode = |l: f64| SwingMode { length_m: l, gain: 1.0, damping_ratio: 0.0 };
        let models = vec![
            ModelSpec { mode: mode(0.5), start: [0.0; 2], terminal: Terminal::Zero, defects: vec![] },
            ModelSpec {
                mode: mode(0.6),
                start: [0.0; 2],
                terminal: Terminal::Amplitude { max_m: 0.01 },
                defects: vec![],
            },
        ];
        let lin = Linearization {
            alpha: vec![20.0; n + 1],
            u_coef: vec![[0.0, 0.0, 0.02, 0.0]; n + 1],
            u_hat: vec![0.0; n + 1],
            phi_hat: vec![vec![0.0; n + 1]; 2],
            dphi_hat: vec![vec![0.0; n + 1]; 2],
        };
        let qp = Qp {
            n,
            h_s: 1.5 / n as f64,
            swing_max_rad: 0.2,
            blocks: vec![AxisBlock {
                limits,
                start: AxisSample::rest(20.0),
                goal_alpha_rad: 21.0,
                end_knot: n,
                models: &models,
                lin: &lin,
                monotone: false,
            }],
            tension: &[],
            objective: Objective::Feasibility,
            soft_terminal: true,
            prox_weight: 1e-3,
            fast: true,
        };
        let QpOutcome::Solved(s) = qp.solve() else { panic!("not solved") };
        assert!(s[0].slack < 1e-6 && s[0].slack >= 0.0, "{}", s[0].slack);
    }
}
