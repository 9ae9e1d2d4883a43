//! The planner: checks a request, computes the baselines, and for the QP modes finds the
//! shortest feasible horizon and a smooth plan at it.
//!
//! # Scheme
//! 1. **Checks** (errors naming the constraint): start and goal inside the working range,
//!    start state within the drum and swing limits, static tensions along the path within
//!    `[T_min, T_max]`.
//! 2. **Baselines** ([`crate::baseline`]): time-optimal (rsruckig), ZV, ZVD durations.
//! 3. **Minimum time per axis.** In the linear model the axes are independent except
//!    through the shared horizon (and, weakly, HMCM 1/2's tension split), so each axis is
//!    searched as its own QP, both axes in parallel threads (two cores). The search starts at
//!    the axis' time-optimal duration (a lower bound: the QP keeps the same drum limits and
//!    adds constraints), tries a first horizon a third of a swing period longer (robust: half a
//!    period), widens by ×1.6 steps until feasible, then narrows the bracket: by bisection
//!    until two infeasible trials give the line along which the terminal slack falls to
//!    zero, then at that line's zero. Those trials are QPs on the coarse `search_grid_steps`
//!    grid; in swing-free mode the axes that can set the common horizon then take two or
//!    three trials on the final `grid_steps` grid just below the coarse estimate, guided by
//!    the same line (the final grid reaches 1–1.5 % shorter horizons). Each trial is one QP with the terminal
//!    conditions as L1 penalties (always feasible, no reliance on the solver's infeasibility
//!    detection; feasible ⇔ total slack ≤ 1e-5), linearized about the best plan so far,
//!    time-scaled to the trial horizon (the time-optimal move at first; an infeasible verdict
//!    obtained with that first reference is re-tried with the better one).
//! 4. **Smooth plan at the common horizon** `T = max(T_x, T_y)` on `grid_steps` by
//!    sequential convex programming: linearize along the current trajectory (kinematics,
//!    all six tensions with numerical Jacobians of the nonlinear model, and defects that make
//!    each QP step reproduce the nonlinear swing along it), solve with hard terminal
//!    conditions and the smoothness objective plus a proximal term (a soft trust region),
//!    run the result through the nonlinear model, and stop when it passes: end amplitude
//!    within `residual_tol_m` (robust: off-nominal models within `1.3 × robust_residual_m`),
//!    swing within its bound, every tension in `[T_min, T_max]`. The two axes are solved as
//!    two parallel QPs, each allowed half of the slack of every tension row that involves
//!    both (superposition keeps the linearized row feasible); if that split is infeasible,
//!    as one joint QP. If the horizon is infeasible, it grows by `max(time_tol_s, 1 %)`.
//!    An axis whose own minimum time `T_i` is at least 20 % shorter (and which moves at least a
//!    motor step, or starts moving or swinging) does not creep over `T`: its block ends at knot
//!    `⌈N T_i / T⌉` (rest at the goal and swing conditions there, zero jerk after), its
//!    reference is its own search plan time-scaled to that knot and then held.

use crate::baseline::{shaped_within_limits, time_optimal, Shaper, TimeOptimalMove};
use crate::dynamics::{
    cable_tensions, cable_tensions_with, CableGeometry, KinematicState, SwingParams, SwingState, Tensions,
};
use crate::error::PlannerError;
use crate::evaluate::{evaluate, simulate, Evaluation};
use crate::model::{AxisModel, CraneModel, SwingMode};
use crate::params::{PlanMode, PlannerParams};
use crate::qp::{
    AxisBlock, AxisSolution, Linearization, ModelSpec, Objective, Qp, QpOutcome, SolverCache, TensionRow, Terminal,
};
use crate::trajectory::{AxisSample, Trajectory};
use cbrc_model::config::{Axis, CraneConfig, PerAxis};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The state of the crane at the start of a plan.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CraneState {
    /// Drum states of both axes.
    pub alpha: PerAxis<AxisSample>,
    /// Swing angles and rates.
    #[serde(skip)]
    pub swing: SwingState,
}

impl CraneState {
    /// At rest, not swinging, at crane-frame position `(x_m, y_m)`.
    pub fn at_rest(model: &CraneModel, x_m: f64, y_m: f64) -> Result<Self, PlannerError> {
        let ax = model.axis(Axis::X).alpha_of(x_m, "start")?;
        let ay = model.axis(Axis::Y).alpha_of(y_m, "start")?;
        Ok(Self { alpha: PerAxis { x: AxisSample::rest(ax), y: AxisSample::rest(ay) }, swing: SwingState::default() })
    }
}

/// A request: from a state to rest at a goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanRequest {
    /// Where the crane is.
    pub start: CraneState,
    /// Goal `(x, y)` in the crane frame (m).
    pub goal_m: [f64; 2],
    /// How to plan.
    pub mode: PlanMode,
}

/// Durations of the baselines for the same move and drum limits (s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Baselines {
    /// rsruckig, both axes synchronized, no swing or tension constraints.
    pub time_optimal_s: f64,
    /// That move ZV-shaped.
    pub zv_s: f64,
    /// That move ZVD-shaped.
    pub zvd_s: f64,
}

/// A plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The mode that made it.
    pub mode: PlanMode,
    /// The drum-angle trajectory.
    pub trajectory: Trajectory,
    /// Its duration (s).
    pub duration_s: f64,
    /// QP solves spent.
    pub qp_solves: usize,
    /// SCP iterations of the final horizon.
    pub scp_iterations: usize,
    /// Wall time of planning (ms).
    pub solve_ms: f64,
    /// The plan on the planner's nonlinear model (nominal), with a 5 s tail.
    pub evaluation: Evaluation,
    /// Baseline durations.
    pub baselines: Baselines,
    /// The start state.
    pub start: CraneState,
    /// Goal drum angles (rad).
    pub goal_alpha_rad: PerAxis<f64>,
}

/// The planner of one crane.
#[derive(Debug, Clone)]
pub struct Planner {
    model: CraneModel,
    params: PlannerParams,
}

/// One axis of a QP plan.
#[derive(Debug, Clone)]
struct AxisTask {
    axis: Axis,
    start: AxisSample,
    goal: f64,
    /// One swing model per variant (index 0 nominal).
    modes: Vec<(SwingMode, Terminal)>,
    /// The axis may not reverse: its speed never against `goal − start` (in the search and
    /// the final plan). Set for robust mode's axes that start at rest without swing when the
    /// plan keeps the motor steps' ringing above `tension_min_n` (`step_ripple_factor > 0`);
    /// swing-free mode sets it only for a first try of its final plan (see `plan_qp`). A
    /// reversal passes slowly through standstill, where the steps come one by one and ring the
    /// cables deepest: on the prototype the robust plan of benchmark move 22 (46 and 56 steps)
    /// turned x back twice and y four times and rang a cable slack (0 N). Without reversals
    /// every robust benchmark move stays taut and within the ZVD-shaped duration. Forbidding
    /// them in swing-free mode's search made its short benchmark moves 0.94 × ZV (0.80 with).
    monotone: bool,
}

/// Why a final horizon failed.
enum FinalFail {
    Infeasible(Axis),
    Solver(Axis, String),
    NoConvergence(String),
    /// The evaluation of the checked plan failed: passed on as it is.
    Evaluation(PlannerError),
}

/// Result of one axis' minimum-time search: horizon (s), knots, QP solves.
type SearchResult = Result<(f64, Vec<AxisSample>, usize), PlannerError>;
/// The coarse search of one axis: its bracket, the axis' lower bound (s) and the QP solves.
type CoarseResult = Result<(Bracket, f64, usize), PlannerError>;

fn thread_failed() -> PlannerError {
    PlannerError::Solver {
        status: "search thread failed".into(),
        axis: "x/y",
        horizon_s: 0.0,
        stage: "minimum-time search",
    }
}

/// Largest excursion beyond a drum-angle limit that [`Planner::plan`] snaps back onto it (rad):
/// under a hundredth of a motor step (0.0157 rad on the prototype), above the QP's accuracy on
/// its inequality rows (excursions of 7e-6 rad were seen on plans that start swinging).
pub const LIMIT_SNAP_RAD: f64 = 1e-4;

/// Feasibility threshold of the total normalized terminal slack.
const SLACK_TOL: f64 = 1e-5;

/// One position of [`Planner::taut_profile`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TautPoint {
    /// Load position along x relative to the frame (m).
    pub x_m: f64,
    /// Frame position along y (m).
    pub y_m: f64,
    /// The cable with the least margin (plant order: HMCM 1 cables 1, 2; HMCM 2 cables 1, 2;
    /// HMCM 3 cables 1, 2).
    pub cable: usize,
    /// Its static tension at rest (N).
    pub static_n: f64,
    /// Its tension change from one motor step, `EA/L0 · |du/dα| · Δα` (N).
    pub ripple_n: f64,
    /// `static_n − ripple_n − tension_min_n` (N).
    pub margin_n: f64,
}

/// Grid intervals per axis of [`Planner::taut_box_m`]'s search (1 cm on the prototype).
pub const TAUT_GRID: usize = 70;
/// Resolution of the coarse stage of the minimum-time search, relative to the horizon.
const COARSE_TOL: f64 = 0.015;
/// The fine stage's first trial, this far below the coarse estimate (relative).
const FINE_FIRST: f64 = 0.012;
/// The fine stage's second trial after a feasible first one, this far below it (relative).
const FINE_FIRST_HIT_STEP: f64 = 0.006;
/// Most trials the fine stage steps down by [`FINE_FIRST_HIT_STEP`] after a feasible first one
/// (it stops at the first miss; with the speed bounded between knots, a hit one step below the
/// first was measured to be followed by another on two long diagonals).
const FINE_HIT_STEPS: usize = 3;
/// The fine stage's second trial after an infeasible first one, this far above the slack
/// line's zero (relative).
const FINE_NUDGE: f64 = 0.002;
/// An axis holds still at its goal before the common horizon ends only if its own minimum time
/// is at least this much shorter (relative). Measured on the plant's lowest tension (benchmark
/// moves, `step_ripple_factor` 0 and 1): with the short axis at 0.3–0.8 of the horizon holding
/// raised it on every such move but one (0–3, 10, 15, 17: by 0.3–1.1 N; 14 at factor 1:
/// −0.01 N); between 0.8 and 0.9 it went either way (14, 15, 18: up by 0.06–0.6 N; 8 at 0.9:
/// 0.66 → 0.31 N; the first move of `cbrc`'s closed-loop test at 0.85: down to 0.15 N, below
/// what that test allows).
const HOLD_MIN_GAIN: f64 = 0.2;
/// The slope of the terminal slack against the horizon (1/s) that the narrowing assumes once,
/// when it has one infeasible trial and no measured line: its next trial is where that line
/// through the miss reaches zero (kept inside the bracket), instead of the bracket's middle.
/// The slopes measured on the benchmark moves are 0.05–0.28 per second; the steepest-looking
/// guess puts the trial at or below the zero, so it tends to miss again and give the line.
/// Measured on the 24 benchmark moves: swing-free 359 → 338 QP solves (the most on one move
/// 24 → 18), robust 423 → 392, durations within ±1 % of the bisection's (one robust move 5 %
/// longer, still below ZVD), 22 of 24 within 0.9 × ZV either way.
const GUESSED_SLACK_SLOPE: f64 = 0.3;
/// Most trials of one narrowing stage.
const MAX_NARROW_TRIALS: usize = 8;

/// An infeasible trial of the minimum-time search: why, and its terminal slack (infinite
/// when the solver gave no solution).
#[derive(Debug, Clone)]
struct Miss {
    reason: String,
    slack: f64,
}

impl Miss {
    fn unmeasured(reason: String) -> Self {
        Self { reason, slack: f64::INFINITY }
    }
}

/// The trials of one axis' search: how many QPs it solved, and the solver it keeps between
/// them (one search thread's, for one plan).
#[derive(Default)]
struct Trials {
    solves: usize,
    cache: SolverCache,
}

/// A bracket of the minimum-time search: `hi_s` feasible with `knots`, `lo_s` not known to be,
/// and the slope of the terminal slack against the horizon when measured (1/s).
struct Bracket {
    lo_s: f64,
    hi_s: f64,
    knots: Vec<AxisSample>,
    slope: Option<f64>,
    /// Where the slack line reaches zero, when measured (s).
    estimate_s: Option<f64>,
}

impl Planner {
    /// A planner for a configuration.
    pub fn new(cfg: &CraneConfig, params: PlannerParams) -> Result<Self, PlannerError> {
        Self::from_model(CraneModel::from_config(cfg)?, params)
    }

    /// A planner for a model.
    pub fn from_model(mut model: CraneModel, params: PlannerParams) -> Result<Self, PlannerError> {
        params.validate()?;
        model.step_ripple_factor = params.step_ripple_factor;
        Ok(Self { model, params })
    }

    /// The crane model.
    pub fn model(&self) -> &CraneModel {
        &self.model
    }

    /// The parameters.
    pub fn params(&self) -> &PlannerParams {
        &self.params
    }

    /// Plans a move.
    pub fn plan(&self, req: &PlanRequest) -> Result<Plan, PlannerError> {
        let t0 = Instant::now();
        let goal = self.check_request(req)?;
        let mv = time_optimal(&self.model, &req.start.alpha, &goal)?;
        let baselines = Baselines {
            time_optimal_s: mv.duration_s,
            zv_s: mv.shaped_duration_s(&self.model, Shaper::Zv),
            zvd_s: mv.shaped_duration_s(&self.model, Shaper::Zvd),
        };
        let mut qp_solves = 0;
        let mut scp_iterations = 0;
        let (trajectory, evaluation) = match req.mode {
            PlanMode::TimeOptimal => self.evaluated(mv.trajectory(), req.start.swing)?,
            PlanMode::Zv | PlanMode::Zvd => {
                let at_rest = [Axis::X, Axis::Y].iter().all(|&a| {
                    let s = req.start.alpha.get(a);
                    s.dalpha_rad_s == 0.0 && s.ddalpha_rad_s2 == 0.0
                });
                if !at_rest {
                    return Err(PlannerError::Unsupported {
                        mode: req.mode.name(),
                        detail: "input shaping needs the axes at rest at the start".into(),
                    });
                }
                let shaper = if req.mode == PlanMode::Zv { Shaper::Zv } else { Shaper::Zvd };
                let shaped = shaped_within_limits(&self.model, &req.start.alpha, &goal, shaper)?;
                self.evaluated(shaped, req.start.swing)?
            }
            PlanMode::SwingFree | PlanMode::Robust => {
                let (tr, ev, solves, iters) = self.plan_qp(req, &goal, &mv, req.mode == PlanMode::Robust)?;
                qp_solves = solves;
                scp_iterations = iters;
                (tr, ev)
            }
        };

        Ok(Plan {
            mode: req.mode,
            duration_s: trajectory.duration_s(),
            trajectory,
            qp_solves,
            scp_iterations,
            solve_ms: t0.elapsed().as_secs_f64() * 1e3,
            evaluation,
            baselines,
            start: req.start,
            goal_alpha_rad: goal,
        })
    }

    /// The trajectory with every knot that lies outside an axis' drum-angle limits by less than
    /// [`LIMIT_SNAP_RAD`] moved onto the limit. The QPs meet their terminal conditions to solver
    /// accuracy (1e-8 rad on the terminal conditions, some 1e-6 on the limits), so a move to the
    /// end of the working range would otherwise end or pass a hair beyond it, where the HAL refuses the trajectory and the next move's start check
    /// refuses the start.
    fn snap_into_limits(&self, mut traj: Trajectory) -> Trajectory {
        for axis in [Axis::X, Axis::Y] {
            let l = self.model.axis(axis).limits;
            for k in &mut traj.knots {
                let a = match axis {
                    Axis::X => &mut k.x.alpha_rad,
                    Axis::Y => &mut k.y.alpha_rad,
                };
                if *a < l.alpha_min_rad && *a > l.alpha_min_rad - LIMIT_SNAP_RAD {
                    *a = l.alpha_min_rad;
                } else if *a > l.alpha_max_rad && *a < l.alpha_max_rad + LIMIT_SNAP_RAD {
                    *a = l.alpha_max_rad;
                }
            }
        }
        traj
    }

    /// The trajectory snapped into the limits ([`Self::snap_into_limits`]) and its evaluation
    /// on the nonlinear model from swing state `swing`.
    fn evaluated(&self, traj: Trajectory, swing: SwingState) -> Result<(Trajectory, Evaluation), PlannerError> {
        let traj = self.snap_into_limits(traj);
        let ev = evaluate(&self.model, &traj, swing)?;
        Ok((traj, ev))
    }

    /// The first cable (index, static tension N, step ripple N) whose tension at rest at
    /// `(x, y)` with a load of `mass_kg`, less its step ripple, is below `tension_min_n +
    /// extra_n`, or which is above `tension_max_n`.
    fn static_violation(
        &self,
        x_m: f64,
        y_m: f64,
        mass_kg: f64,
        extra_n: f64,
    ) -> Result<Option<(usize, f64, f64)>, PlannerError> {
        let m = &self.model;
        let t = self.tensions_at_rest(x_m, y_m, mass_kg)?;
        let ripple = m.step_ripple_n(x_m, y_m);
        Ok(t.cables_n
            .iter()
            .zip(ripple)
            .position(|(&t, r)| !(t - r >= m.tension_min_n + extra_n && t <= m.tension_max_n))
            .map(|c| (c, t.cables_n[c], ripple[c])))
    }

    /// The six cables' tensions at rest, not swinging, at `(x, y)` with a load of `mass_kg`.
    fn tensions_at_rest(&self, x_m: f64, y_m: f64, mass_kg: f64) -> Result<Tensions, PlannerError> {
        let m = &self.model;
        let k = KinematicState { x_m, y_m, ..Default::default() };
        cable_tensions(m, &SwingParams::nominal(m), mass_kg, &k, &SwingState::default(), m.frame_half_width_m)
    }

    /// Along `axis`' working range, at `points` evenly spaced positions with the other axis at
    /// its working centre, at rest with the configured load: the cable whose static tension
    /// less one motor step's ripple (the modelled ripple itself, whatever `step_ripple_factor`)
    /// is lowest, and that margin over `tension_min_n`. Where the margin is negative one step
    /// from rest can ring that cable below `tension_min_n` whatever the plan
    /// (`cbrc design taut`).
    pub fn taut_profile(&self, axis: Axis, points: usize) -> Result<Vec<TautPoint>, PlannerError> {
        if !(2..=100_000).contains(&points) {
            return Err(PlannerError::Parameter {
                name: "points",
                value: points as f64,
                allowed: "2 to 100000".into(),
            });
        }
        let m = &self.model;
        let centre = |a: Axis| 0.5 * (m.axis(a).working_min_m + m.axis(a).working_max_m);
        let (lo, hi) = (m.axis(axis).working_min_m, m.axis(axis).working_max_m);
        (0..points)
            .map(|i| {
                let p = lo + (hi - lo) * i as f64 / (points - 1) as f64;
                match axis {
                    Axis::X => self.taut_point(p, centre(Axis::Y)),
                    Axis::Y => self.taut_point(centre(Axis::X), p),
                }
            })
            .collect()
    }

    /// At rest at `(x, y)` with the configured load: the cable whose static tension less one
    /// motor step's modelled ripple (whatever `step_ripple_factor`) is lowest, and its margin
    /// over `tension_min_n` (negative: one step from rest can ring it below, whatever the plan).
    pub fn taut_point(&self, x_m: f64, y_m: f64) -> Result<TautPoint, PlannerError> {
        let m = &self.model;
        let t = self.tensions_at_rest(x_m, y_m, m.load_mass_kg)?;
        let ripple = m.one_step_ripple_n(x_m, y_m);
        let margin = |c: usize| t.cables_n[c] - ripple[c] - m.tension_min_n;
        let cable = (0..6).min_by(|&a, &b| margin(a).total_cmp(&margin(b))).unwrap_or(0);
        Ok(TautPoint { x_m, y_m, cable, static_n: t.cables_n[cable], ripple_n: ripple[cable], margin_n: margin(cable) })
    }

    /// A warning for a goal where one motor step from rest can ring a cable below
    /// `tension_min_n` ([`Self::taut_point`]'s margin negative), `None` elsewhere. With
    /// `step_ripple_factor` ≥ 1 such goals are refused; below it they plan, and the cable may
    /// go slack for milliseconds at every step there.
    pub fn goal_step_warning(&self, goal_m: [f64; 2]) -> Result<Option<String>, PlannerError> {
        let p = self.taut_point(goal_m[0], goal_m[1])?;
        if p.margin_n >= 0.0 {
            return Ok(None);
        }
        let (module, cable) = Tensions::name(p.cable);
        Ok(Some(format!(
            "one motor step can ring {module} cable {cable} {:.2} N below tension_min_n at the goal",
            -p.margin_n
        )))
    }

    /// The largest box `[[x_lo, x_hi], [y_lo, y_hi]]` (m) around the working area's centre
    /// in which, at rest, every cable's tension less its step ripple stays at least
    /// `tension_min_n + tension_margin_n`, and the tension itself at most `tension_max_n`, with
    /// the configured load: where a swing-free plan may
    /// start and end (a grid of [`TAUT_GRID`]² points over the working area, the box grown
    /// side by side while its new edge is all taut). `None` when even the centre is not.
    pub fn taut_box_m(&self) -> Result<Option<[[f64; 2]; 2]>, PlannerError> {
        self.taut_box_for_m(PlanMode::SwingFree)
    }

    /// [`Self::taut_box_m`] for the loads `mode` plans for: in robust mode the lightest and
    /// the heaviest load it covers (`robust_mass_fraction`), whose box is smaller where the
    /// step ripple counts (the ripple does not scale with the load, the static tension does).
    pub fn taut_box_for_m(&self, mode: PlanMode) -> Result<Option<[[f64; 2]; 2]>, PlannerError> {
        let m = &self.model;
        let masses = self.mass_cases(mode == PlanMode::Robust);
        let (ax, ay) = (m.axis(Axis::X), m.axis(Axis::Y));
        let at = |a: &AxisModel, i: usize| {
            a.working_min_m + (a.working_max_m - a.working_min_m) * i as f64 / TAUT_GRID as f64
        };
        let mut ok = vec![[false; TAUT_GRID + 1]; TAUT_GRID + 1];
        for (i, row) in ok.iter_mut().enumerate() {
            for (j, cell) in row.iter_mut().enumerate() {
                let (x, y) = (at(ax, i), at(ay, j));
                *cell = true;
                for &mass in &masses {
                    if self.static_violation(x, y, mass, self.params.tension_margin_n)?.is_some() {
                        *cell = false;
                        break;
                    }
                }
            }
        }
        let c = TAUT_GRID / 2;
        if !ok[c][c] {
            return Ok(None);
        }
        // [i_lo, i_hi, j_lo, j_hi], grown one side at a time while the new edge is all taut.
        let mut b = [c, c, c, c];
        loop {
            let mut grew = false;
            for side in 0..4 {
                let mut nb = b;
                match side {
                    0 if b[0] > 0 => nb[0] -= 1,
                    1 if b[1] < TAUT_GRID => nb[1] += 1,
                    2 if b[2] > 0 => nb[2] -= 1,
                    3 if b[3] < TAUT_GRID => nb[3] += 1,
                    _ => continue,
                }
                if (nb[0]..=nb[1]).all(|i| (nb[2]..=nb[3]).all(|j| ok[i][j])) {
                    b = nb;
                    grew = true;
                }
            }
            if !grew {
                break;
            }
        }
        Ok(Some([[at(ax, b[0]), at(ax, b[1])], [at(ay, b[2]), at(ay, b[3])]]))
    }

    /// Checks the request; returns the goal drum angles.
    fn check_request(&self, req: &PlanRequest) -> Result<PerAxis<f64>, PlannerError> {
        let m = &self.model;
        let goal = PerAxis {
            x: m.axis(Axis::X).alpha_of(req.goal_m[0], "goal")?,
            y: m.axis(Axis::Y).alpha_of(req.goal_m[1], "goal")?,
        };
        // Every start value finite first: the limit checks below compare, and a NaN must be
        // named as what it is, not as a value outside a range.
        for axis in [Axis::X, Axis::Y] {
            let s = req.start.alpha.get(axis);
            let (phi, dphi) = req.start.swing.of(axis);
            for (field, value) in [
                ("alpha (rad)", s.alpha_rad),
                ("dalpha (rad/s)", s.dalpha_rad_s),
                ("ddalpha (rad/s^2)", s.ddalpha_rad_s2),
                ("swing angle (rad)", phi),
                ("swing rate (rad/s)", dphi),
            ] {
                if !value.is_finite() {
                    return Err(PlannerError::StartNotFinite { axis: axis.name(), field, value });
                }
            }
        }
        let mut start_pos = [0.0; 2];
        for (i, axis) in [Axis::X, Axis::Y].into_iter().enumerate() {
            let am = m.axis(axis);
            let s = req.start.alpha.get(axis);
            let l = am.limits;
            let tol = 1e-9;
            if !(s.alpha_rad.is_finite()
                && s.alpha_rad >= l.alpha_min_rad - tol
                && s.alpha_rad <= l.alpha_max_rad + tol)
            {
                let x = am.position_of(s.alpha_rad).unwrap_or(f64::NAN);
                return Err(PlannerError::OutsideWorkspace {
                    which: "start",
                    axis: axis.name(),
                    value_m: x,
                    min_m: am.working_min_m,
                    max_m: am.working_max_m,
                });
            }
            start_pos[i] = am.position_of(s.alpha_rad)?;
            let lim = |q: &'static str, v: f64, lim: f64| {
                if v.is_finite() && v.abs() <= lim * (1.0 + 1e-9) {
                    Ok(())
                } else {
                    Err(PlannerError::StartOutsideLimits { axis: axis.name(), quantity: q, value: v, limit: lim })
                }
            };
            lim("dalpha (rad/s)", s.dalpha_rad_s, l.dalpha_max_rad_s)?;
            lim("ddalpha (rad/s^2)", s.ddalpha_rad_s2, l.ddalpha_max_rad_s2)?;
            let (phi, dphi) = req.start.swing.of(axis);
            lim("swing angle (rad)", phi, self.params.swing_max_rad)?;
            lim("swing rate (rad/s)", dphi, 10.0)?;
            let amplitude_rad = phi.hypot(dphi / am.swing.omega_rad_s());
            if amplitude_rad > self.params.swing_max_rad * (1.0 + 1e-9) {
                return Err(PlannerError::StartSwingAmplitude {
                    axis: axis.name(),
                    amplitude_rad,
                    limit_rad: self.params.swing_max_rad,
                });
            }
        }
        // Static tensions along the straight path, at rest, for every load the mode plans for.
        let masses = self.mass_cases(req.mode == PlanMode::Robust);
        for i in 0..=40 {
            let f = i as f64 / 40.0;
            let x = start_pos[0] + f * (req.goal_m[0] - start_pos[0]);
            let y = start_pos[1] + f * (req.goal_m[1] - start_pos[1]);
            let which = if i == 0 {
                "start"
            } else if i == 40 {
                "goal"
            } else {
                "path"
            };
            for &mass_kg in &masses {
                if let Some((c, tension_n, ripple_n)) = self.static_violation(x, y, mass_kg, 0.0)? {
                    let (module, cable) = Tensions::name(c);
                    let (axis, pos) = if c < 4 { (Axis::Y, y) } else { (Axis::X, x) };
                    return Err(PlannerError::StaticTension {
                        which,
                        module,
                        cable,
                        axis: axis.name(),
                        position_m: pos,
                        tension_n,
                        mass_kg,
                        ripple_n,
                        min_n: m.tension_min_n,
                        max_n: m.tension_max_n,
                    });
                }
            }
        }
        Ok(self.sub_step_goals_held(&req.start, goal))
    }

    /// `goal` with every axis that starts at rest less than half a motor step from its goal
    /// given its start angle instead: the HAL commands whole steps (the drum angle rounded), so
    /// that axis takes no step whatever the plan, and a plan that moves it by a fraction of a
    /// step only makes the rounding flip back and forth at the half step (a move from a point
    /// to itself planned as a 0.27 s move with a reversal; a tester). A swinging load is still
    /// brought to rest: the swing's terminal conditions do not depend on the goal.
    fn sub_step_goals_held(&self, start: &CraneState, mut goal: PerAxis<f64>) -> PerAxis<f64> {
        for axis in [Axis::X, Axis::Y] {
            let s = start.alpha.get(axis);
            let g = goal.get_mut(axis);
            let at_rest = s.dalpha_rad_s == 0.0 && s.ddalpha_rad_s2 == 0.0;
            if at_rest && (*g - s.alpha_rad).abs() < 0.5 * self.model.axis(axis).step_rad {
                *g = s.alpha_rad;
            }
        }
        goal
    }

    /// The swing-model variants: index 0 nominal, then (robust) shorter and longer pendulums.
    fn variants(&self, robust: bool) -> Vec<SwingParams> {
        let nominal = SwingParams::nominal(&self.model);
        let mut v = vec![nominal];
        if robust && self.params.robust_length_fraction > 0.0 {
            let mmax = self.model.load_mass_kg * (1.0 + self.params.robust_mass_fraction);
            let cmax = self.model.x_gain_for_mass(mmax).max(nominal.x.gain);
            for f in [1.0 - self.params.robust_length_fraction, 1.0 + self.params.robust_length_fraction] {
                v.push(SwingParams {
                    x: SwingMode { length_m: nominal.x.length_m * f, gain: cmax, ..nominal.x },
                    y: SwingMode { length_m: nominal.y.length_m * f, ..nominal.y },
                });
            }
        }
        v
    }

    fn mass_cases(&self, robust: bool) -> Vec<f64> {
        let m = self.model.load_mass_kg;
        if robust && self.params.robust_mass_fraction > 0.0 {
            vec![m * (1.0 - self.params.robust_mass_fraction), m * (1.0 + self.params.robust_mass_fraction)]
        } else {
            vec![m]
        }
    }

    fn plan_qp(
        &self,
        req: &PlanRequest,
        goal: &PerAxis<f64>,
        mv: &TimeOptimalMove,
        robust: bool,
    ) -> Result<(Trajectory, Evaluation, usize, usize), PlannerError> {
        let variants = self.variants(robust);
        let tasks: Vec<AxisTask> = [Axis::X, Axis::Y]
            .into_iter()
            .map(|axis| AxisTask {
                axis,
                start: *req.start.alpha.get(axis),
                goal: *goal.get(axis),
                monotone: robust
                    && self.params.step_ripple_factor > 0.0
                    && Self::starts_at_rest(axis, req.start.alpha.get(axis), &req.start.swing),
                modes: variants
                    .iter()
                    .enumerate()
                    .map(|(i, p)| {
                        let mode = match axis {
                            Axis::X => p.x,
                            Axis::Y => p.y,
                        };
                        // Each of the two modes gets 1/√2 of the budget: the residual is their hypot.
                        let term = if i == 0 {
                            Terminal::Zero
                        } else {
                            Terminal::Amplitude {
                                max_m: self.params.robust_residual_m * std::f64::consts::FRAC_1_SQRT_2,
                            }
                        };
                        (mode, term)
                    })
                    .collect(),
            })
            .collect();
        let mut solves = 0usize;
        let n = self.params.grid_steps;
        let period = self.model.axis(Axis::X).swing.period_s().max(self.model.axis(Axis::Y).swing.period_s());
        let mut horizons = [0.0f64; 2];
        let t_search = Instant::now();
        let mut refs: Vec<Option<(f64, Vec<AxisSample>)>> = vec![None, None];
        // An axis at rest, not swinging and less than a motor step from its goal (the start
        // snapped to whole steps, the goal not) while the other axis makes a real move needs
        // no search of its own: it keeps the whole horizon (below) and steps at most once or
        // twice whatever its pace, and its final QP starts from the held start. Its search
        // took 4–8 trials on the other core for a horizon nothing used.
        let creeps: [bool; 2] = std::array::from_fn(|i| self.sub_step_at_rest(&tasks[i], &req.start.swing));
        let skip: [bool; 2] = std::array::from_fn(|i| creeps[i] && !creeps[1 - i]);
        // Phase 1, both axes in parallel: the coarse search.
        let coarse: Vec<Option<CoarseResult>> = std::thread::scope(|scope| {
            let handles: Vec<_> = tasks
                .iter()
                .zip(skip)
                .map(|(task, skip)| {
                    let variants = &variants;
                    scope.spawn(move || {
                        if skip || self.trivial(task, &req.start.swing) {
                            return None;
                        }
                        let lb = *mv.independent_s.get(task.axis);
                        let mut trials = Trials::default();
                        Some(
                            self.search_axis(task, &req.start, lb, mv, variants, robust, period, &mut trials)
                                .map(|b| (b, lb, trials.solves)),
                        )
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Some(Err(thread_failed())))).collect()
        });
        let mut brackets: Vec<Option<(Bracket, f64)>> = Vec::with_capacity(2);
        for r in coarse {
            match r {
                Some(r) => {
                    let (b, lb, s) = r?;
                    solves += s;
                    brackets.push(Some((b, lb)));
                }
                None => brackets.push(None),
            }
        }
        // Phase 2: the fine stage, only for the axes that can set the common horizon (within
        // 3 % of the longer one; refining gains at most about 2 %); the others keep their
        // coarse result, feasible and shorter. Not in robust mode: its several models make
        // the fine trials miss more often (measured: plan p99 ×2–3) for a gain its ZVD target
        // does not need.
        let longest = brackets.iter().flatten().map(|(b, _)| b.hi_s).fold(0.0, f64::max);
        let refine = !robust && self.params.grid_steps > self.params.search_grid_steps;
        let searches: Vec<Option<SearchResult>> = std::thread::scope(|scope| {
            let handles: Vec<_> = tasks
                .iter()
                .zip(brackets)
                .map(|(task, b)| {
                    let variants = &variants;
                    scope.spawn(move || {
                        let (b, lb) = b?;
                        if !refine || b.hi_s < 0.97 * longest {
                            return Some(Ok((b.hi_s, b.knots, 0)));
                        }
                        let mut trials = Trials::default();
                        Some(
                            self.refine_axis(task, &req.start, lb, b, variants, robust, &mut trials)
                                .map(|(t, r)| (t, r, trials.solves)),
                        )
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Some(Err(thread_failed())))).collect()
        });
        for (i, r) in searches.into_iter().enumerate() {
            if let Some(r) = r {
                let (t, knots, s) = r?;
                solves += s;
                horizons[i] = t;
                refs[i] = Some((t, knots));
            }
        }
        let mut horizon = horizons[0].max(horizons[1]);
        let debug = std::env::var_os("CBRC_PLANNER_DEBUG").is_some();
        if debug {
            eprintln!(
                "search: horizons {horizons:?}, {solves} solves, {:.2} ms",
                t_search.elapsed().as_secs_f64() * 1e3
            );
        }
        if horizon <= 0.0 {
            // At rest at the goal, not swinging: the empty plan.
            let knots = vec![req.start.alpha; 2];
            let (traj, ev) = self.evaluated(Trajectory { dt_s: 1e-3, knots }, req.start.swing)?;
            return Ok((traj, ev, solves, 0));
        }
        // An axis whose own minimum time is shorter than the common horizon runs at its own
        // pace and then holds still at its goal (its end knot `⌈N T_i / T⌉`), instead of being
        // slowed down to the common horizon: a short axis that creeps for the whole of a long
        // move steps slowly for long, and at about 25 steps/s that pumps HMCM 3's cables' axial
        // mode (README, "Planning"). If its part fails, its own time grows by a quarter of the
        // horizon (at the horizon it is the plain synchronised plan); otherwise the horizon grows.
        // Not an axis that starts at rest, not swinging, less than a motor step from its goal:
        // it steps at most once or twice whatever its pace, and a quick sub-step move only makes
        // the rounding to whole steps flip back and forth in quick succession (measured: on
        // benchmark move 21 that rang HMCM 3's cable 1 down to 0 N, against 0.78 N creeping).
        let mut own: [Option<f64>; 2] =
            std::array::from_fn(|i| Some(horizons[i]).filter(|_| refs[i].is_some() && !creeps[i]));
        let mut last_err = None;
        // Swing-free with the step ripple planned for: the tasks of the first try of each final
        // plan, without reversals (see below); `None` where no axis starts at rest.
        let prefer_monotone: Option<Vec<AxisTask>> = (!robust && self.params.step_ripple_factor > 0.0)
            .then(|| {
                tasks
                    .iter()
                    .map(|t| AxisTask {
                        monotone: Self::starts_at_rest(t.axis, &t.start, &req.start.swing),
                        ..t.clone()
                    })
                    .collect::<Vec<_>>()
            })
            .filter(|p| p.iter().any(|t| t.monotone));
        for _attempt in 0..8 {
            let h = horizon / n as f64;
            // Nor one within HOLD_MIN_GAIN of the horizon: slowed down that little it does not
            // creep, and holding it was measured to lose there (see the constant).
            for t in &mut own {
                *t = t.filter(|&t| t <= (1.0 - HOLD_MIN_GAIN) * horizon);
            }
            let ends: [usize; 2] = own.map(|t| t.map_or(n, |t| end_knot(n, t, horizon)));
            let start_refs: Vec<Vec<AxisSample>> = tasks
                .iter()
                .zip(&refs)
                .zip(ends)
                .map(|((task, r), ke)| match r {
                    Some((t, knots)) => {
                        let te = ke as f64 * h;
                        let mut knots = resample(&time_scale(knots, *t, te), te, ke);
                        knots.resize(n + 1, AxisSample::rest(task.goal));
                        knots
                    }
                    None => vec![task.start; n + 1],
                })
                .collect();
            if debug {
                eprintln!("final plan: horizon {horizon:.3} s, end knots {ends:?} of {n}");
            }
            // A failed part of a held axis: it gets a quarter of the horizon more.
            let grow_held = |which: &[usize], own: &mut [Option<f64>; 2]| {
                let mut grew = false;
                for &i in which {
                    if let Some(t) = own[i].as_mut() {
                        *t += 0.25 * horizon;
                        grew = true;
                    }
                }
                grew
            };
            // Swing-free, with the step ripple planned for: at the minimum time, a final plan
            // that turns no axis back is preferred where one exists; the smoothness objective
            // alone often picks a reversal mid-move (benchmark move 8: x back at 2.1 rad/s, y at
            // 1.2 rad/s) that a monotone plan of the same duration does without, and reversals
            // pass slowly through the step rates that pump the cables (`cbrc design resonance`).
            // Short moves need their reversals to beat ZV: there the attempt fails (in about
            // three solves) and the plan below keeps them.
            if let Some(prefer) = &prefer_monotone {
                let attempt = self.final_scp(
                    prefer,
                    &req.start,
                    horizon,
                    ends,
                    start_refs.clone(),
                    &variants,
                    robust,
                    &mut solves,
                );
                if let Ok((traj, ev, iters)) = attempt {
                    return Ok((traj, ev, solves, iters));
                }
                if debug {
                    eprintln!("final plan at {horizon:.3} s: no plan without a reversal; keeping them");
                }
            }
            let failed =
                match self.final_scp(&tasks, &req.start, horizon, ends, start_refs, &variants, robust, &mut solves) {
                    Ok((traj, ev, iters)) => return Ok((traj, ev, solves, iters)),
                    Err(FinalFail::Infeasible(axis)) => {
                        last_err = Some(PlannerError::Infeasible {
                            horizon_s: horizon,
                            constraint: "minimum-time search".into(),
                            detail: format!("axis {} infeasible at the final horizon", axis.name()),
                        });
                        vec![axis_index(axis)]
                    }
                    Err(FinalFail::Solver(axis, status)) => {
                        last_err = Some(PlannerError::Solver {
                            status,
                            axis: axis.name(),
                            horizon_s: horizon,
                            stage: "final plan",
                        });
                        vec![axis_index(axis)]
                    }
                    Err(FinalFail::Evaluation(e)) => return Err(e),
                    Err(FinalFail::NoConvergence(detail)) => {
                        last_err = Some(PlannerError::NoConvergence {
                            iterations: self.params.max_scp_iterations,
                            horizon_s: horizon,
                            detail,
                        });
                        vec![0, 1]
                    }
                };
            if !grow_held(&failed, &mut own) {
                horizon += self.params.time_tol_s.max(0.01 * horizon);
            }
        }
        Err(last_err.unwrap_or(PlannerError::Infeasible {
            horizon_s: horizon,
            constraint: "final plan".into(),
            detail: "no attempt succeeded".into(),
        }))
    }

    /// An axis that starts at rest and not swinging.
    fn starts_at_rest(axis: Axis, start: &AxisSample, swing: &SwingState) -> bool {
        let (phi, dphi) = swing.of(axis);
        start.dalpha_rad_s == 0.0 && start.ddalpha_rad_s2 == 0.0 && phi == 0.0 && dphi == 0.0
    }

    /// An axis that starts at rest and not swinging, within `distance_rad` of its goal.
    fn at_rest_within(task: &AxisTask, swing: &SwingState, distance_rad: f64) -> bool {
        Self::starts_at_rest(task.axis, &task.start, swing) && (task.goal - task.start.alpha_rad).abs() < distance_rad
    }

    /// An axis at rest and not swinging, less than a motor step from its goal.
    fn sub_step_at_rest(&self, task: &AxisTask, swing: &SwingState) -> bool {
        Self::at_rest_within(task, swing, self.model.axis(task.axis).step_rad)
    }

    /// An axis at rest at its goal without swing needs no plan.
    fn trivial(&self, task: &AxisTask, swing: &SwingState) -> bool {
        Self::at_rest_within(task, swing, 1e-12)
    }

    /// Minimum feasible horizon of one axis: widen from the lower bound, then bisect.
    #[allow(clippy::too_many_arguments)]
    fn search_axis(
        &self,
        task: &AxisTask,
        start: &CraneState,
        lower_bound_s: f64,
        mv: &TimeOptimalMove,
        variants: &[SwingParams],
        robust: bool,
        period_s: f64,
        trials: &mut Trials,
    ) -> Result<Bracket, PlannerError> {
        let n = self.params.search_grid_steps;
        let init_ref = |t: f64| -> Vec<AxisSample> {
            // The time-optimal move of this axis, time-scaled to the horizon t.
            let topt = mv.duration_s;
            if topt <= 0.0 {
                return vec![task.start; n + 1];
            }
            let knots: Vec<AxisSample> =
                (0..=n).map(|k| *mv.sample(k as f64 * topt / n as f64).get(task.axis)).collect();
            time_scale(&knots, topt, t)
        };
        let first_step = if robust { 0.5 } else { 0.33 } * period_s;
        let cap = lower_bound_s + 4.0 * period_s + 2.0 * lower_bound_s;
        let mut lo = lower_bound_s;
        let mut t = lower_bound_s + first_step;
        let mut step = first_step;
        let mut best: Option<(f64, Vec<AxisSample>)> = None;
        let mut last_fail;
        while best.is_none() {
            let r = init_ref(t);
            match self.try_horizon(task, start, t, &r, variants, robust, trials)? {
                Ok(sol) => best = Some((t, knots_of(&sol))),
                Err(why) => {
                    last_fail = why;
                    lo = t;
                    if t >= cap {
                        return Err(self.diagnose(task, start, t, &r, variants, robust, trials, &last_fail.reason));
                    }
                    step *= 1.6;
                    t = (t + step).min(cap);
                }
            }
        }
        let Some((hi, knots)) = best else {
            return Err(PlannerError::Infeasible {
                horizon_s: t,
                constraint: "minimum-time search".into(),
                detail: format!("no feasible horizon on axis {}", task.axis.name()),
            });
        };
        // The widening trials were linearized about the time-scaled time-optimal move, a
        // poor reference for a swing-free plan: their "infeasible" is not trusted, and the
        // search restarts from the lower bound with the feasible plan as reference.
        let retry = if lo > lower_bound_s { Some(lo) } else { None };
        let refine = !robust && self.params.grid_steps > n;
        let coarse = Bracket { lo_s: lower_bound_s, hi_s: hi, knots, slope: None, estimate_s: None };
        self.narrow(task, start, coarse, retry, COARSE_TOL, refine, variants, robust, trials)
    }

    /// The last steps of the minimum-time search, on the final grid. A coarse grid's
    /// piecewise-constant jerk cannot follow the time-optimal profile closely: on the
    /// prototype's long moves the 40-step grid reaches 1–1.5 % shorter horizons than the
    /// 20-step one (a 160-step grid only 0.3 % more). Two to five trials: FINE_FIRST below
    /// the coarse estimate; then, if that was feasible, FINE_FIRST_HIT_STEP lower while that
    /// hits, up to FINE_HIT_STEPS times (and at the first miss, where the slack line through
    /// the miss reaches zero), and if the first missed,
    /// just above where the coarse slack line through that miss reaches zero. The shortest
    /// feasible one stands; if none is, the coarse search narrows its bracket to the end.
    #[allow(clippy::too_many_arguments)]
    fn refine_axis(
        &self,
        task: &AxisTask,
        start: &CraneState,
        lower_bound_s: f64,
        coarse: Bracket,
        variants: &[SwingParams],
        robust: bool,
        trials: &mut Trials,
    ) -> Result<(f64, Vec<AxisSample>), PlannerError> {
        let hi = coarse.hi_s;
        let base = coarse.estimate_s.unwrap_or(hi).min(hi);
        let first = (base * (1.0 - FINE_FIRST)).max(lower_bound_s);
        let fine_knots = resample(&coarse.knots, hi, self.params.grid_steps);
        // One trial at horizon `t`, linearized about `knots` (of horizon `from_s`) time-scaled to it.
        let mut trial = |t: f64, knots: &[AxisSample], from_s: f64| {
            self.try_horizon(task, start, t, &time_scale(knots, from_s, t), variants, robust, trials)
        };
        // Just above where the slack line through a miss at `at` reaches zero (coarse slope).
        let slope = coarse.slope.filter(|&k| k > 0.0);
        let past_zero = |at: f64, miss: &Miss| {
            slope.filter(|_| miss.slack.is_finite()).map(|k| at + miss.slack / k + FINE_NUDGE * hi)
        };
        match trial(first, &fine_knots, hi)? {
            Ok(sol) => {
                // Step down by FINE_FIRST_HIT_STEP while the trials hit (at most FINE_HIT_STEPS).
                let (mut best_s, mut knots) = (first, knots_of(&sol));
                for _ in 0..FINE_HIT_STEPS {
                    let next = (best_s * (1.0 - FINE_FIRST_HIT_STEP)).max(lower_bound_s);
                    if next >= best_s * (1.0 - 1e-4) {
                        break;
                    }
                    let miss = match trial(next, &knots, best_s)? {
                        Ok(sol) => {
                            (best_s, knots) = (next, knots_of(&sol));
                            continue;
                        }
                        Err(miss) => miss,
                    };
                    // Between a hit and a miss: one more trial on the line, if that gains over 0.1 %.
                    if let Some(third) = past_zero(next, &miss).filter(|&t| t < best_s * (1.0 - 0.001)) {
                        if let Ok(sol) = trial(third, &knots, best_s)? {
                            return Ok((third, knots_of(&sol)));
                        }
                    }
                    break;
                }
                return Ok((best_s, knots));
            }
            Err(miss) => {
                if let Some(second) = past_zero(first, &miss).filter(|&t| t < hi) {
                    if let Ok(sol) = trial(second, &fine_knots, hi)? {
                        return Ok((second, knots_of(&sol)));
                    }
                }
            }
        }
        // Nothing shorter on the final grid: the coarse search, stopped once it had its line,
        // narrows its bracket to the end instead.
        let b = self.narrow(task, start, coarse, None, COARSE_TOL, false, variants, robust, trials)?;
        Ok((b.hi_s, b.knots))
    }

    /// Shrinks `b` (its `hi_s` feasible with `b.knots`, `lo_s` a lower bound or an infeasible
    /// horizon) to a width of `max(time_tol_s, rel_tol · hi)`, trying `first` first when given;
    /// with `until_line`, it stops as soon as the slack line below is measured.
    ///
    /// A trial's terminal slack (the L1 miss of the terminal conditions) falls about linearly
    /// to zero at the shortest feasible horizon (on the prototype's long diagonal: 0.279 and
    /// 0.267 per second over 2.81–2.96 s). So once two infeasible trials (or one and the slope
    /// of an earlier bracket) give that line, the next trial is where it reaches zero, 0.4 of a
    /// tolerance above it after an infeasible trial and below after a feasible one: the
    /// bracket then closes in about two trials. Trials are kept inside the bracket's middle
    /// 80 %; with one miss and no line, once where [`GUESSED_SLACK_SLOPE`] through it reaches
    /// zero; otherwise bisection.
    #[allow(clippy::too_many_arguments)]
    fn narrow(
        &self,
        task: &AxisTask,
        start: &CraneState,
        mut b: Bracket,
        mut first: Option<f64>,
        rel_tol: f64,
        until_line: bool,
        variants: &[SwingParams],
        robust: bool,
        trials: &mut Trials,
    ) -> Result<Bracket, PlannerError> {
        // The two highest infeasible trials (horizon, slack), highest last.
        let mut misses: [Option<(f64, f64)>; 2] = [None, None];
        let mut last_feasible = true;
        let mut guess_left = true;
        for _ in 0..MAX_NARROW_TRIALS {
            let w = b.hi_s - b.lo_s;
            let tol = self.params.time_tol_s.max(rel_tol * b.hi_s);
            if w <= tol {
                break;
            }
            let measured = matches!(misses, [Some((t0, s0)), Some((t1, s1))] if s0 > s1 && t1 > t0);
            let estimate = match misses {
                [Some((t0, s0)), Some((t1, s1))] if measured => {
                    b.slope = Some((s0 - s1) / (t1 - t0));
                    Some(t1 + s1 * (t1 - t0) / (s0 - s1))
                }
                [_, Some((t1, s1))] => b.slope.filter(|&k| k > 0.0).map(|k| t1 + s1 / k).or_else(|| {
                    guess_left.then(|| {
                        guess_left = false;
                        t1 + s1 / GUESSED_SLACK_SLOPE
                    })
                }),
                _ => None,
            };
            b.estimate_s = estimate.or(b.estimate_s);
            if until_line && measured {
                break;
            }
            let target = match (first.take(), estimate) {
                (Some(t), _) => t,
                (None, Some(e)) if last_feasible => e - 0.4 * tol,
                (None, Some(e)) => e + 0.4 * tol,
                (None, None) => 0.5 * (b.lo_s + b.hi_s),
            };
            let mid = target.clamp(b.lo_s + 0.1 * w, b.hi_s - 0.1 * w);
            let r = time_scale(&b.knots, b.hi_s, mid);
            match self.try_horizon(task, start, mid, &r, variants, robust, trials)? {
                Ok(sol) => {
                    b.hi_s = mid;
                    b.knots = knots_of(&sol);
                    last_feasible = true;
                }
                Err(miss) => {
                    b.lo_s = mid;
                    last_feasible = false;
                    if miss.slack.is_finite() && miss.slack > 0.0 {
                        misses = [misses[1], Some((mid, miss.slack))];
                    }
                }
            }
        }
        Ok(b)
    }

    /// One trial of the search: the soft-terminal QP at horizon `t`, linearized about `r`.
    /// `Ok(Ok(solution))` when the terminal slack vanishes, `Ok(Err(reason))` otherwise.
    #[allow(clippy::too_many_arguments)]
    fn try_horizon(
        &self,
        task: &AxisTask,
        start: &CraneState,
        t: f64,
        r: &[AxisSample],
        variants: &[SwingParams],
        robust: bool,
        trials: &mut Trials,
    ) -> Result<Result<AxisSolution, Miss>, PlannerError> {
        self.try_horizon_with(task, start, t, r, variants, robust, trials, true, self.params.swing_max_rad)
    }

    #[allow(clippy::too_many_arguments)]
    fn try_horizon_with(
        &self,
        task: &AxisTask,
        start: &CraneState,
        t: f64,
        r: &[AxisSample],
        variants: &[SwingParams],
        robust: bool,
        trials: &mut Trials,
        with_tension: bool,
        swing_max_rad: f64,
    ) -> Result<Result<AxisSolution, Miss>, PlannerError> {
        let n = r.len().saturating_sub(1).max(1);
        let h = t / n as f64;
        let other = other_axis(task.axis);
        let other_knots = vec![*start.alpha.get(other); n + 1];
        let traj = assemble(task.axis, r, &other_knots, h);
        let sims = self.simulate_variants(&traj, start.swing, variants)?;
        let (lin, models) = self.linearize(task, start, r, &sims, h)?;

        let rows = if with_tension {
            let (rx, ry) = match task.axis {
                Axis::X => (r, &other_knots[..]),
                Axis::Y => (&other_knots[..], r),
            };
            let vars = match task.axis {
                Axis::X => [Some(0), None],
                Axis::Y => [None, Some(0)],
            };
            self.tension_rows(rx, ry, &sims[0], vars, robust)?
        } else {
            Vec::new()
        };
        let qp = Qp {
            n,
            h_s: h,
            swing_max_rad,
            blocks: vec![AxisBlock {
                limits: self.model.axis(task.axis).limits,
                start: task.start,
                goal_alpha_rad: task.goal,
                end_knot: n,
                models: &models,
                lin: &lin,
                monotone: task.monotone,
            }],
            tension: &rows,
            objective: Objective::Feasibility,
            soft_terminal: true,
            prox_weight: 1e-3,
            fast: true,
        };
        trials.solves += 1;
        let outcome = qp.solve_with(&mut trials.cache);
        if std::env::var_os("CBRC_PLANNER_DEBUG").is_some() {
            let what = match &outcome {
                QpOutcome::Solved(s) => {
                    s.first().map(|s| format!("slack {:.2e} ({})", s.slack, s.worst_slack.1)).unwrap_or_default()
                }
                other => format!("{other:?}"),
            };
            eprintln!("trial axis {} at {t:.3} s: {what}", task.axis.name());
        }
        Ok(match outcome {
            QpOutcome::Solved(mut sols) if !sols.is_empty() => {
                let sol = sols.swap_remove(0);
                if sol.slack <= SLACK_TOL {
                    Ok(sol)
                } else {
                    Err(Miss {
                        reason: format!("{} off by {:.2e}", sol.worst_slack.1, sol.worst_slack.0),
                        slack: sol.slack,
                    })
                }
            }
            QpOutcome::Solved(_) => Err(Miss::unmeasured("empty solution".into())),
            QpOutcome::Infeasible => Err(Miss::unmeasured("infeasible".into())),
            QpOutcome::Failed(s) => Err(Miss::unmeasured(format!("solver: {s}"))),
        })
    }

    /// Names the constraint group that makes an axis infeasible at the longest horizon.
    #[allow(clippy::too_many_arguments)]
    fn diagnose(
        &self,
        task: &AxisTask,
        start: &CraneState,
        t: f64,
        r: &[AxisSample],
        variants: &[SwingParams],
        robust: bool,
        trials: &mut Trials,
        last_fail: &str,
    ) -> PlannerError {
        let feasible = |with_tension: bool, swing: f64, trials: &mut Trials| {
            matches!(self.try_horizon_with(task, start, t, r, variants, robust, trials, with_tension, swing), Ok(Ok(_)))
        };
        let axis = task.axis.name();
        let (constraint, detail) = if feasible(false, self.params.swing_max_rad, trials) {
            (
                "tension".to_string(),
                format!(
                    "cable tensions cannot stay within [tension_min_n, tension_max_n] = [{}, {}] N on axis {axis}",
                    self.model.tension_min_n, self.model.tension_max_n
                ),
            )
        } else if feasible(true, 0.6, trials) {
            (
                "swing bound".to_string(),
                format!(
                    "swing_max_rad = {} rad is too small for axis {axis}",
                    cbrc_model::num::Num(self.params.swing_max_rad)
                ),
            )
        } else {
            (
                "drum limits".to_string(),
                format!(
                    "axis {axis} cannot reach rest at the goal without residual swing within the drum limits (dalpha_max, ddalpha_max, jerk_max): {last_fail}"
                ),
            )
        };
        PlannerError::Infeasible { horizon_s: t, constraint, detail }
    }

    /// Simulates the nonlinear model along `traj` for every variant: swing state at each knot.
    fn simulate_variants(
        &self,
        traj: &Trajectory,
        start: SwingState,
        variants: &[SwingParams],
    ) -> Result<Vec<Vec<SwingState>>, PlannerError> {
        let substeps = ((traj.dt_s / 4e-3).ceil() as usize).clamp(2, 16);
        variants
            .iter()
            .map(|p| {
                simulate(&self.model, p, self.model.load_mass_kg, traj, start, substeps, 0.0, false).map(|s| s.knots)
            })
            .collect()
    }

    /// Linearization of one axis about reference `r`: the exciting acceleration and each
    /// swing model with its defects along the nonlinear simulation `sims` (one per variant).
    fn linearize(
        &self,
        task: &AxisTask,
        start: &CraneState,
        r: &[AxisSample],
        sims: &[Vec<SwingState>],
        h_s: f64,
    ) -> Result<(Linearization, Vec<ModelSpec>), PlannerError> {
        let am: &AxisModel = self.model.axis(task.axis);
        if r.len() < 2 || sims.iter().any(|s| s.len() != r.len()) {
            return Err(PlannerError::Kinematics {
                axis: task.axis.name(),
                detail: format!("reference of {} knots does not match its simulation", r.len()),
            });
        }
        let n = r.len() - 1;
        let mut lin = Linearization::default();
        for s in r {
            let k = am.kin(s.alpha_rad)?;
            let (a, v, c) = (s.alpha_rad, s.dalpha_rad_s, s.ddalpha_rad_s2);
            let c_alpha = k.d2 * c + k.d3 * v * v;
            lin.alpha.push(a);
            lin.u_coef.push([c_alpha, 2.0 * k.d2 * v, k.d1, -k.d2 * v * v - c_alpha * a]);
            lin.u_hat.push(k.accel(v, c));
        }
        let mut models = Vec::with_capacity(task.modes.len());
        for (v, &(mode, terminal)) in task.modes.iter().enumerate() {
            let d = crate::discretize::discretize(&mode, h_s);
            let z: Vec<[f64; 2]> = sims[v]
                .iter()
                .map(|s| {
                    let (p, d) = s.of(task.axis);
                    [p, d]
                })
                .collect();
            let defects: Vec<[f64; 2]> = (0..n)
                .map(|k| {
                    let pred = d.step(z[k], lin.u_hat[k], lin.u_hat[k + 1]);
                    [z[k + 1][0] - pred[0], z[k + 1][1] - pred[1]]
                })
                .collect();
            lin.phi_hat.push(z.iter().map(|q| q[0]).collect());
            lin.dphi_hat.push(z.iter().map(|q| q[1]).collect());
            let (p0, d0) = start.swing.of(task.axis);
            models.push(ModelSpec { mode, start: [p0, d0], terminal, defects });
        }
        Ok((lin, models))
    }

    /// Linearized rows of all six cable tensions at knots `1..=N` along references `rx`, `ry`
    /// and the nominal simulation `sim`; `vars[axis]` is the QP block of each axis that is a
    /// variable (`None`: held at its reference). Values from the nonlinear model; Jacobians
    /// by forward differences of it. In robust mode for the lightest and heaviest load.
    fn tension_rows(
        &self,
        rx: &[AxisSample],
        ry: &[AxisSample],
        sim: &[SwingState],
        vars: [Option<usize>; 2],
        robust: bool,
    ) -> Result<Vec<TensionRow>, PlannerError> {
        let m = &self.model;
        let n = rx.len().min(ry.len()).min(sim.len()).saturating_sub(1);
        let lo = m.tension_min_n + self.params.tension_margin_n;
        let hi = m.tension_max_n - self.params.tension_margin_n;
        let c0 = m.axis(Axis::X).swing.gain;
        let nominal = SwingParams::nominal(m);
        let w = m.frame_half_width_m;
        let mut rows = Vec::with_capacity(6 * n);
        for mass in self.mass_cases(robust) {
            let cm = m.x_gain_for_mass(mass);
            let ratio = if c0 > 0.0 { cm / c0 } else { 1.0 };
            let params = SwingParams { x: SwingMode { gain: cm, ..nominal.x }, y: nominal.y };
            for k in 1..=n {
                let kx = m.axis(Axis::X).kin(rx[k].alpha_rad)?;
                let ky = m.axis(Axis::Y).kin(ry[k].alpha_rad)?;
                let ks = KinematicState {
                    x_m: kx.x_m,
                    xdd_m_s2: kx.accel(rx[k].dalpha_rad_s, rx[k].ddalpha_rad_s2),
                    y_m: ky.x_m,
                    ydd_m_s2: ky.accel(ry[k].dalpha_rad_s, ry[k].ddalpha_rad_s2),
                };
                let mut sw = sim[k];
                sw.phi_x_rad *= ratio;
                sw.dphi_x_rad_s *= ratio;
                let ripple = m.step_ripple_n(ks.x_m, ks.y_m);
                let geo = CableGeometry::at(m, ks.x_m, ks.y_m);
                let t0 = cable_tensions_with(&geo, m, &params, mass, &ks, &sw, w)?.cables_n;
                let mut jac: Vec<(usize, [[f64; 4]; 6])> = Vec::new();
                for (axis, bi) in [(Axis::X, vars[0]), (Axis::Y, vars[1])] {
                    let Some(bi) = bi else { continue };
                    let d1 = if axis == Axis::X { kx.d1 } else { ky.d1 };
                    let sc = if axis == Axis::X { ratio } else { 1.0 };
                    let mut j = [[0.0; 4]; 6];
                    let steps = [1e-5, 1e-3, 1e-6, 1e-5];
                    for (q, &dq) in steps.iter().enumerate() {
                        let (mut kp, mut sp) = (ks, sw);
                        match (axis, q) {
                            (Axis::X, 0) => kp.x_m += dq,
                            (Axis::X, 1) => kp.xdd_m_s2 += dq,
                            (Axis::X, 2) => sp.phi_x_rad += dq * sc,
                            (Axis::X, _) => sp.dphi_x_rad_s += dq * sc,
                            (Axis::Y, 0) => kp.y_m += dq,
                            (Axis::Y, 1) => kp.ydd_m_s2 += dq,
                            (Axis::Y, 2) => sp.phi_y_rad += dq,
                            (Axis::Y, _) => sp.dphi_y_rad_s += dq,
                        }
                        let tp = if q == 0 {
                            cable_tensions(m, &params, mass, &kp, &sp, w)?.cables_n
                        } else {
                            cable_tensions_with(&geo, m, &params, mass, &kp, &sp, w)?.cables_n
                        };
                        for c in 0..6 {
                            j[c][q] = (tp[c] - t0[c]) / dq * if q == 0 { d1 } else { 1.0 };
                        }
                    }
                    jac.push((bi, j));
                }
                for c in 0..6 {
                    rows.push(TensionRow {
                        k,
                        t_hat: t0[c],
                        terms: jac.iter().map(|(bi, j)| (*bi, j[c])).collect(),
                        lo_n: lo + ripple[c],
                        hi_n: hi,
                    });
                }
            }
        }
        Ok(rows)
    }

    /// SCP at a fixed horizon with the smoothness objective.
    #[allow(clippy::too_many_arguments)]
    fn final_scp(
        &self,
        tasks: &[AxisTask],
        start: &CraneState,
        horizon: f64,
        ends: [usize; 2],
        mut refs: Vec<Vec<AxisSample>>,
        variants: &[SwingParams],
        robust: bool,
        solves: &mut usize,
    ) -> Result<(Trajectory, Evaluation, usize), FinalFail> {
        let n = self.params.grid_steps;
        let h = horizon / n as f64;
        let mut last = String::new();
        for it in 0..self.params.max_scp_iterations {
            let traj = assemble(Axis::X, &refs[0], &refs[1], h);
            let sims = self
                .simulate_variants(&traj, start.swing, variants)
                .map_err(|e| FinalFail::NoConvergence(e.to_string()))?;
            let mut new_refs = refs.clone();
            let mut lins = Vec::new();
            let mut block_of = [None, None];
            for (i, task) in tasks.iter().enumerate() {
                if self.trivial(task, &start.swing) {
                    continue;
                }
                block_of[i] = Some(lins.len());
                lins.push((
                    i,
                    self.linearize(task, start, &refs[i], &sims, h)
                        .map_err(|e| FinalFail::NoConvergence(e.to_string()))?,
                ));
            }
            let rows = self
                .tension_rows(&refs[0], &refs[1], &sims[0], block_of, robust)
                .map_err(|e| FinalFail::NoConvergence(e.to_string()))?;
            let blocks = || -> Vec<AxisBlock> {
                lins.iter()
                    .map(|(i, (lin, models))| AxisBlock {
                        limits: self.model.axis(tasks[*i].axis).limits,
                        start: tasks[*i].start,
                        goal_alpha_rad: tasks[*i].goal,
                        end_knot: ends[*i],
                        models,
                        lin,
                        monotone: tasks[*i].monotone,
                    })
                    .collect()
            };
            let qp = Qp {
                n,
                h_s: h,
                swing_max_rad: self.params.swing_max_rad,
                blocks: blocks(),
                tension: &rows,
                objective: Objective::Smooth,
                soft_terminal: false,
                prox_weight: 1e-2,
                fast: true,
            };
            // The axes couple only through tension rows with terms of both (HMCMs 1/2 carry
            // the frame and, by the lever rule, feel the load's x). Solve them as two QPs in
            // parallel, each allowed half of every coupled row's slack (`T̂ − T_min` and
            // `T_max − T̂`): by superposition the sum of both changes keeps the linearized row
            // feasible. If that split is infeasible, solve the joint QP.
            let split_rows = |bi: usize| -> Vec<TensionRow> {
                rows.iter()
                    .filter(|r| r.terms.iter().any(|t| t.0 == bi))
                    .map(|r| {
                        let k = r.terms.len() as f64;
                        TensionRow {
                            terms: r.terms.iter().filter(|t| t.0 == bi).map(|t| (0, t.1)).collect(),
                            lo_n: r.t_hat - (r.t_hat - r.lo_n) / k,
                            hi_n: r.t_hat + (r.hi_n - r.t_hat) / k,
                            ..r.clone()
                        }
                    })
                    .collect()
            };
            let mut outcomes: Vec<(usize, QpOutcome)> = Vec::new();
            if lins.len() == 2 {
                *solves += 2;
                let all = blocks();
                outcomes = std::thread::scope(|scope| {
                    let handles: Vec<_> = all
                        .into_iter()
                        .enumerate()
                        .map(|(bi, block)| {
                            let own = split_rows(bi);
                            let task_i = lins[bi].0;
                            scope.spawn(move || {
                                let single = Qp {
                                    n,
                                    h_s: h,
                                    swing_max_rad: self.params.swing_max_rad,
                                    blocks: vec![block],
                                    tension: &own,
                                    objective: Objective::Smooth,
                                    soft_terminal: false,
                                    prox_weight: 1e-2,
                                    fast: true,
                                };
                                (task_i, single.solve())
                            })
                        })
                        .collect();
                    handles
                        .into_iter()
                        .map(|hd| hd.join().unwrap_or((0, QpOutcome::Failed("solve thread failed".into()))))
                        .collect()
                });
            }
            if lins.len() < 2 || outcomes.iter().any(|(_, o)| !matches!(o, QpOutcome::Solved(_))) {
                *solves += 1;
                outcomes = match qp.solve() {
                    QpOutcome::Solved(sols) => {
                        lins.iter().zip(sols).map(|((i, _), s)| (*i, QpOutcome::Solved(vec![s]))).collect()
                    }
                    other => vec![(lins.first().map(|l| l.0).unwrap_or(0), other)],
                };
            }
            for (i, out) in outcomes {
                match out {
                    QpOutcome::Solved(sols) => {
                        if let Some(sol) = sols.first() {
                            new_refs[i] = knots_of(sol);
                        }
                    }
                    QpOutcome::Infeasible => return Err(FinalFail::Infeasible(tasks[i].axis)),
                    QpOutcome::Failed(s) => return Err(FinalFail::Solver(tasks[i].axis, s)),
                }
            }
            refs = new_refs;
            let traj = assemble(Axis::X, &refs[0], &refs[1], h);
            // The plan's own evaluation (snapped into the limits, 5 s tail) runs on the other
            // core while the check decides whether this iterate is the plan: 3 % of a median
            // plan's time, measured; when the check fails it is dropped.
            let (checked, evaluated) = std::thread::scope(|scope| {
                let eval = scope.spawn(|| self.evaluated(traj.clone(), start.swing));
                let checked = self.check(&traj, start, variants, robust);
                (checked, eval.join().unwrap_or_else(|_| Err(thread_failed())))
            });
            match checked {
                Ok(()) => {
                    let (traj, ev) = evaluated.map_err(FinalFail::Evaluation)?;
                    return Ok((traj, ev, it + 1));
                }
                Err(why) => {
                    if std::env::var_os("CBRC_PLANNER_DEBUG").is_some() {
                        eprintln!("scp iteration {it} at {horizon:.3} s: {why}");
                    }
                    last = why
                }
            }
        }
        Err(FinalFail::NoConvergence(last))
    }

    /// The nonlinear check of a candidate plan.
    fn check(
        &self,
        traj: &Trajectory,
        start: &CraneState,
        variants: &[SwingParams],
        robust: bool,
    ) -> Result<(), String> {
        let m = &self.model;
        let substeps = ((traj.dt_s / 2.5e-3).ceil() as usize).clamp(2, 16);
        let masses = self.mass_cases(robust);
        for (v, p) in variants.iter().enumerate() {
            for &mass in if v == 0 { &masses[..] } else { &masses[..0] } {
                let params = SwingParams { x: SwingMode { gain: m.x_gain_for_mass(mass), ..p.x }, y: p.y };
                let ev =
                    simulate(m, &params, mass, traj, start.swing, substeps, 0.0, true).map_err(|e| e.to_string())?.eval;
                let swing_tol = self.params.swing_max_rad * 1.02 + 1e-4;
                if ev.max_swing_rad() > swing_tol {
                    return Err(format!(
                        "swing {:.4} rad above the bound {:.4} rad",
                        ev.max_swing_rad(),
                        self.params.swing_max_rad
                    ));
                }
                if ev.min_rippled_tension_n < m.tension_min_n || ev.max_tension_n > m.tension_max_n {
                    return Err(format!(
                        "tension in [{:.3}, {:.3}] N (less the step ripple {:.3} N), outside [{}, {}] N (mass {mass} kg)",
                        ev.min_tension_n, ev.max_tension_n, ev.min_rippled_tension_n, m.tension_min_n, m.tension_max_n
                    ));
                }
                if ev.end_amplitude_m > self.params.residual_tol_m * (mass / m.load_mass_kg).max(1.0) {
                    return Err(format!("residual swing {:.2e} m", ev.end_amplitude_m));
                }
            }
            if v > 0 {
                let ev = simulate(m, p, m.load_mass_kg, traj, start.swing, substeps, 0.0, false)
                    .map_err(|e| e.to_string())?
                    .eval;
                if ev.end_amplitude_m > self.params.robust_residual_m * 1.3 + 1e-4 {
                    return Err(format!("robust variant {v}: residual swing {:.2e} m", ev.end_amplitude_m));
                }
            }
        }
        Ok(())
    }
}

/// The index of an axis in per-axis arrays (`[x, y]`).
fn axis_index(a: Axis) -> usize {
    match a {
        Axis::X => 0,
        Axis::Y => 1,
    }
}

/// The knot `⌈n t / horizon⌉` in `1..=n` by which an axis of own duration `t_s` is at rest.
fn end_knot(n: usize, t_s: f64, horizon_s: f64) -> usize {
    if !(t_s.is_finite() && horizon_s > 0.0) {
        return n;
    }
    ((n as f64 * t_s / horizon_s - 1e-9).ceil().max(1.0) as usize).min(n)
}

fn other_axis(a: Axis) -> Axis {
    match a {
        Axis::X => Axis::Y,
        Axis::Y => Axis::X,
    }
}

/// Knots of a QP solution.
fn knots_of(sol: &AxisSolution) -> Vec<AxisSample> {
    (0..sol.alpha.len())
        .map(|k| AxisSample { alpha_rad: sol.alpha[k], dalpha_rad_s: sol.v[k], ddalpha_rad_s2: sol.a[k] })
        .collect()
}

/// The knots of a trajectory of horizon `from_s`, time-scaled to horizon `to_s`.
fn time_scale(knots: &[AxisSample], from_s: f64, to_s: f64) -> Vec<AxisSample> {
    let s = if to_s > 0.0 { from_s / to_s } else { 1.0 };
    knots
        .iter()
        .map(|k| AxisSample {
            alpha_rad: k.alpha_rad,
            dalpha_rad_s: k.dalpha_rad_s * s,
            ddalpha_rad_s2: k.ddalpha_rad_s2 * s * s,
        })
        .collect()
}

/// Knots of a constant-jerk trajectory of horizon `horizon_s` resampled onto `n` steps.
fn resample(knots: &[AxisSample], horizon_s: f64, n: usize) -> Vec<AxisSample> {
    let m = knots.len().saturating_sub(1);
    if m == n || m == 0 {
        return knots.to_vec();
    }
    let h = horizon_s / m as f64;
    (0..=n)
        .map(|k| {
            let t = horizon_s * k as f64 / n as f64;
            let i = ((t / h).floor() as usize).min(m - 1);
            let tau = t - i as f64 * h;
            let j = (knots[i + 1].ddalpha_rad_s2 - knots[i].ddalpha_rad_s2) / h;
            knots[i].advance(tau, j)
        })
        .collect()
}

/// A two-axis trajectory from per-axis knots (`a` is axis `first`).
fn assemble(first: Axis, a: &[AxisSample], b: &[AxisSample], h: f64) -> Trajectory {
    let knots = a
        .iter()
        .zip(b)
        .map(|(p, q)| match first {
            Axis::X => PerAxis { x: *p, y: *q },
            Axis::Y => PerAxis { x: *q, y: *p },
        })
        .collect();
    Trajectory { dt_s: h, knots }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planner() -> Planner {
        Planner::new(&CraneConfig::prototype(), PlannerParams::default()).unwrap()
    }

    /// A swing-free plan respects every drum limit, ends at rest at the goal, leaves no swing
    /// on the planner's nonlinear model, and lies between the time-optimal and ZV durations.
    #[test]
    fn swing_free_plan_is_consistent() {
        let p = planner();
        let m = p.model();
        let start = CraneState::at_rest(m, -0.25, 0.2).unwrap();
        let plan = p.plan(&PlanRequest { start, goal_m: [0.2, -0.15], mode: PlanMode::SwingFree }).unwrap();
        for axis in [Axis::X, Axis::Y] {
            let l = m.axis(axis).limits;
            let (v, a, j) = plan.trajectory.peaks(axis);
            assert!(v <= l.dalpha_max_rad_s * (1.0 + 1e-6), "{axis:?} speed {v}");
            assert!(a <= l.ddalpha_max_rad_s2 * (1.0 + 1e-6), "{axis:?} accel {a}");
            assert!(j <= l.jerk_max_rad_s3 * (1.0 + 1e-5), "{axis:?} jerk {j}");
            for k in &plan.trajectory.knots {
                let s = k.get(axis);
                assert!(s.alpha_rad >= l.alpha_min_rad - 1e-6 && s.alpha_rad <= l.alpha_max_rad + 1e-6);
            }
            let last = plan.trajectory.knots.last().unwrap().get(axis);
            assert!((last.alpha_rad - plan.goal_alpha_rad.get(axis)).abs() < 1e-6);
            assert!(last.dalpha_rad_s.abs() < 1e-6 && last.ddalpha_rad_s2.abs() < 1e-5);
        }
        let ev = plan.evaluation;
        assert!(ev.end_amplitude_m <= p.params().residual_tol_m, "{ev:?}");
        assert!(ev.residual_swing_m <= 2.0 * p.params().residual_tol_m, "{ev:?}");
        assert!(ev.max_swing_rad() <= p.params().swing_max_rad * 1.03);
        assert!(ev.min_tension_n >= m.tension_min_n);
        assert!(plan.duration_s >= plan.baselines.time_optimal_s && plan.duration_s <= plan.baselines.zv_s);
        assert!(plan.qp_solves >= 3);
    }

    /// A plan depends on its request alone: the same request planned again, after another
    /// one, gives the same trajectory bit for bit (the searches' kept solvers live within
    /// one plan).
    #[test]
    fn a_plan_is_the_same_after_other_plans() {
        let p = planner();
        let m = p.model();
        let req = |from: [f64; 2], to: [f64; 2]| PlanRequest {
            start: CraneState::at_rest(m, from[0], from[1]).unwrap(),
            goal_m: to,
            mode: PlanMode::SwingFree,
        };
        let first = p.plan(&req([-0.25, 0.2], [0.2, -0.15])).unwrap();
        p.plan(&req([0.1, -0.2], [-0.2, 0.25])).unwrap();
        let again = p.plan(&req([-0.25, 0.2], [0.2, -0.15])).unwrap();
        assert_eq!(first.qp_solves, again.qp_solves);
        assert_eq!(first.trajectory.knots, again.trajectory.knots);
    }

    /// A robust plan's off-nominal models (pendulums 15 % shorter and longer) keep their
    /// residual within the budget on the planner's model.
    #[test]
    fn robust_plan_covers_the_length_range() {
        let p = planner();
        let m = p.model();
        let start = CraneState::at_rest(m, 0.1, -0.2).unwrap();
        let plan = p.plan(&PlanRequest { start, goal_m: [-0.2, 0.2], mode: PlanMode::Robust }).unwrap();
        assert!(plan.duration_s <= plan.baselines.zvd_s);
        let nominal = SwingParams::nominal(m);
        for f in [0.85, 0.925, 1.075, 1.15] {
            let params = SwingParams {
                x: SwingMode { length_m: nominal.x.length_m * f, ..nominal.x },
                y: SwingMode { length_m: nominal.y.length_m * f, ..nominal.y },
            };
            let ev = crate::evaluate::evaluate_with(m, &params, m.load_mass_kg, &plan.trajectory, start.swing).unwrap();
            assert!(ev.residual_swing_m <= 1.3 * p.params().robust_residual_m, "×{f}: {}", ev.residual_swing_m);
        }
    }

    #[test]
    fn modes_parse_and_print() {
        for m in PlanMode::ALL {
            assert_eq!(m.name().parse::<PlanMode>().unwrap(), m);
        }
        assert!("fast".parse::<PlanMode>().is_err());
    }
}
