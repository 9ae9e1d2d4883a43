//! Evaluation of the estimator against the plant simulator in lockstep (`cbrc eval estimator`).
//!
//! Each [`Scenario`] builds a plant ([`cbrc_model::plant::Plant`]) with its load cells, a
//! commanded trajectory (jerk-limited S-curve moves and holds, with their exact derivatives as
//! the filter's input), disturbances and sensor faults, then runs plant and filter together at
//! 1 kHz: every period the plant steps to the commanded targets, its load-cell samples go to
//! [`Estimator::tension`], its step counts and the command to [`Estimator::step`], and the
//! estimate is compared with the plant's truth.
//!
//! # Metrics
//! - `pos_rmse_m`: RMS over time of the error of the load's crane-frame position `(x, y)` after
//!   the first [`SETTLE_S`] seconds. As DESIGN.md §2 defines it and the [planner] issue uses it
//!   (`cbrc plan --from X,Y`, the CSV's `x, y`: "each in its module frame, swing not included"):
//!   `x` is the load's position along HMCM 3 in that module's frame (`R_x`, the load relative
//!   to the frame), `y` the frame's along HMCMs 1/2 in theirs (`F_y`). The swings are not in it;
//!   they are `swing_rmse_rad`. This is what the drum angles, the step-loss offsets and the
//!   cables' in-plane stretch decide.
//! - `pos_3d_rmse_m`: RMS over the same time of the 3-D distance between the estimated and true
//!   load position in space, both swings included (`ℓ_f Δψ` along x, `ℓ_l Δφ` along y). Stricter:
//!   at the prototype's 0.5 m pendulums 1 mm of it allows 0.11° of swing error, against the
//!   0.5° the swing target allows. The estimator's `load_pos_m` is this position.
//! - `swing_rmse_rad`: the larger of the RMS errors of the two swing angles (frame `ψ`, load `φ`).
//! - `mass_err_rel`: `|m̂ − m| / m` at the end.
//! - `step_loss_detect_ms`: from the slip to the first step-loss flag of that axis (`None` when no
//!   slip happened).
//! - `slips_missed`: slips injected and never flagged; `slips_not_injected`: slips of the
//!   scenario that could not be injected (the axis never turned fast enough after their time,
//!   [`SLIP_RATE_FRACTION`]), which are not the estimator's misses.
//!
//! # Step loss
//! The plant has no way to force a single lost cycle (its overload slips cascade and depend on
//! chaotic details), so the scenario emulates one: the stepper's field is held for as long as
//! the trajectory takes to advance one electrical cycle, then follows the trajectory one cycle
//! behind, while the step counts report the commanded steps. The rotor really hesitates and ends
//! one cycle behind, exactly what a slip does to the mechanics.

use crate::filter::{Estimator, StateEstimate};
use crate::model::{Command, EstimatorParams, ParamError};
use cbrc_model::config::CraneConfig;
use cbrc_model::hmcm::ArcModel;
use cbrc_model::plant::{
    AveragingMode, Axis, Body, CableId, Hx711Rate, LoadCellParams, LoadCellSample, NaiveMoveLimits, Plant, PlantError,
    PlantParams, Push, SCurve, Start, Truth,
};
use thiserror::Error;

/// Seconds at the start excluded from the RMS errors (the filter's first samples).
pub const SETTLE_S: f64 = 1.0;
/// Control period of the evaluation (s).
pub const CONTROL_DT_S: f64 = 1e-3;

/// Errors of an evaluation.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum EvalError {
    /// From the plant.
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// From the estimator's parameters.
    #[error(transparent)]
    Params(#[from] ParamError),
    /// A scenario name that does not exist.
    #[error("unknown scenario {0:?}; known: {1}")]
    UnknownScenario(String, String),
    /// A position outside the span.
    #[error("scenario position {0} m is outside the span")]
    Position(f64),
}

/// Where the load cells are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// DESIGN.md §3.8: `hmcm1.cable1` and `hmcm3.cable1`.
    Recommended,
    /// One cell on `hmcm1.cable1` (the paper's prototype had one).
    SingleHmcm1,
    /// One cell on `hmcm3.cable1`.
    SingleHmcm3,
}

impl Placement {
    /// The cables of the cells.
    pub fn cables(self) -> Vec<CableId> {
        let c = |module, cable| CableId { module, cable };
        match self {
            Placement::Recommended => vec![c(1, 1), c(3, 1)],
            Placement::SingleHmcm1 => vec![c(1, 1)],
            Placement::SingleHmcm3 => vec![c(3, 1)],
        }
    }
}

/// How samples reach the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Delivery {
    /// In time, with the period that produced them.
    InTime,
    /// Each sample delayed by a pseudo-random 0..`max_delay_s`, so they arrive late and out of order.
    Late {
        /// Largest delay (s).
        max_delay_s: f64,
    },
}

/// A sensor fault injected between plant and filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// None.
    None,
    /// Cell `cell` delivers nothing from `from_s` on.
    CellLost {
        /// The cell.
        cell: usize,
        /// From (s).
        from_s: f64,
    },
    /// Every `every`-th sample is replaced: alternately by a spike of `spike_n` added, NaN, and 1e9 N.
    Outliers {
        /// Period in samples.
        every: usize,
        /// Spike (N).
        spike_n: f64,
    },
}

/// One evaluation scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name.
    pub name: &'static str,
    /// Load-cell placement.
    pub placement: Placement,
    /// Waypoints `(x, y)` (m) visited by S-curve moves, with `hold_s` between moves.
    pub waypoints: Vec<[f64; 2]>,
    /// Hold at each waypoint (s).
    pub hold_s: f64,
    /// Move limits (drum angle).
    pub limits: NaiveMoveLimits,
    /// Pushes on the plant (start times since the run's start).
    pub pushes: Vec<Push>,
    /// Pushes in the holds: `(hold index, push)` with the push's start relative to the hold's
    /// start (hold 0 is before the first move).
    pub pushes_in_holds: Vec<(usize, Push)>,
    /// Emulated slips: `(axis, time s)`, one electrical cycle each, while the axis moves.
    pub slips: Vec<(Axis, f64)>,
    /// Load-cell noise factor (× the default).
    pub noise_factor: f64,
    /// True load mass relative to the configured one.
    pub mass_factor: f64,
    /// Initial swings `[frame ψ, load φ]` (rad) unknown to the filter.
    pub initial_swing_rad: [f64; 2],
    /// How samples arrive.
    pub delivery: Delivery,
    /// A sensor fault.
    pub fault: Fault,
    /// An emergency stop in a move: the command halts at once, as the HAL's does.
    pub estop: Option<EStopAt>,
    /// Seed of the plant's noise.
    pub seed: u64,
}

/// An emergency stop during a move of a [`Scenario`]: the commanded drum angles stop where they
/// are within one period (the HAL's e-stop: no braking ramp), the crane holds for `hold_s` (the
/// operator's reset) and the move then resumes from there to its waypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EStopAt {
    /// The move stopped (0 = the move to the second waypoint).
    pub move_index: usize,
    /// When, as a fraction of that move's duration, in (0, 1).
    pub at_fraction: f64,
    /// Hold after the stop before the move resumes (s).
    pub hold_s: f64,
}

/// What a scenario measured.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioResult {
    /// Scenario name.
    pub name: String,
    /// RMS error of the load's crane-frame position `(x, y)` (m): see the module documentation.
    pub pos_rmse_m: f64,
    /// Largest crane-frame position error over the run after the settling time (m).
    pub pos_max_err_m: f64,
    /// RMS 3-D load position error in space, swings included (m).
    pub pos_3d_rmse_m: f64,
    /// Largest of the swing angles' RMS errors (rad).
    pub swing_rmse_rad: f64,
    /// RMS error of the frame swing ψ (rad).
    pub frame_swing_rmse_rad: f64,
    /// RMS error of the load swing φ (rad).
    pub load_swing_rmse_rad: f64,
    /// Relative load-mass error at the end.
    pub mass_err_rel: f64,
    /// Slip to first flag (ms), `None` without a slip (or when never flagged: see `slips_missed`).
    pub step_loss_detect_ms: Option<f64>,
    /// Time from the slip to the offset snapped to the right whole cycle (ms).
    pub step_loss_resolve_ms: Option<f64>,
    /// Slips injected and never flagged.
    pub slips_missed: usize,
    /// Slips of the scenario never injected: the axis did not turn faster than
    /// [`SLIP_RATE_FRACTION`] of the scenario's rate limit after the slip's time (a crane whose
    /// drums are slower than the scenario assumes). Not the estimator's miss: nothing slipped.
    pub slips_not_injected: usize,
    /// Step-loss suspicions raised with no slip within the preceding second.
    pub false_alarms: u64,
    /// Largest 3-D position error over the run after the settling time (m).
    pub pos_3d_max_err_m: f64,
    /// Mean normalized estimation error squared over [`NEES_STATES`] (one sample per 0.5 s), and
    /// its 95 % bounds for the number of samples (chi-square, per-sample dof).
    pub nees: NeesStats,
    /// The filter's counters at the end.
    pub counters: crate::filter::Counters,
    /// Whether the filter ran open loop at the end.
    pub open_loop_at_end: bool,
    /// Simulated time (s).
    pub simulated_s: f64,
}

/// NEES statistics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NeesStats {
    /// Degrees of freedom per sample.
    pub dof: usize,
    /// Mean NEES.
    pub mean: f64,
    /// Lower 95 % bound of the mean.
    pub lower_95: f64,
    /// Upper 95 % bound of the mean.
    pub upper_95: f64,
    /// Independent samples used (one per 0.5 s).
    pub samples: usize,
}

/// An emulated slip is injected at the first period after its time in which its axis turns
/// faster than this fraction of the scenario's rate limit ([`fitted_to`] the crane: the
/// scenarios' 10 rad/s, or the configured `dalpha_max_rad_s` where lower), as a slip happens
/// under load, in a move. For the prototype that is 5 rad/s (which it was, fixed, before: a
/// crane with drums limited to 2 rad/s then never reached it and got no slip at all).
pub const SLIP_RATE_FRACTION: f64 = 0.5;

/// Move limits of the scenarios (drum angle): 10 rad/s, 15 rad/s², 150 rad/s³ (about
/// 0.16 m/s and 0.23 m/s² mid-span). Unshaped, these leave swings of a few degrees. The plant's
/// default naive-move limits (12, 30, 300) swing the load by up to 30° over these distances;
/// the `workspace_aggressive` scenario runs them.
pub fn scenario_limits() -> NaiveMoveLimits {
    NaiveMoveLimits { v_max_rad_s: 10.0, a_max_rad_s2: 15.0, j_max_rad_s3: 150.0 }
}

fn base(name: &'static str) -> Scenario {
    Scenario {
        name,
        placement: Placement::Recommended,
        waypoints: vec![[-0.3, -0.3], [0.3, 0.3], [0.3, -0.3], [-0.3, 0.3], [0.0, 0.0]],
        hold_s: 2.5,
        limits: scenario_limits(),
        pushes: Vec::new(),
        pushes_in_holds: Vec::new(),
        slips: Vec::new(),
        noise_factor: 1.0,
        mass_factor: 1.0,
        initial_swing_rad: [0.0; 2],
        delivery: Delivery::InTime,
        fault: Fault::None,
        estop: None,
        seed: 1,
    }
}

/// The five scenarios of `cbrc eval estimator`, with the recommended placement.
pub fn standard_scenarios() -> Vec<Scenario> {
    let mut v = Vec::new();
    v.push(base("workspace"));
    let mut s = base("push");
    let push = |body, start_s, force_n| Push { body, start_s, duration_s: 0.1, force_n };
    s.pushes_in_holds = vec![
        (1, push(Body::Load, 0.3, [0.0, 0.6, 0.0])),
        (2, push(Body::Load, 0.3, [0.6, 0.0, 0.0])),
        (3, push(Body::Frame, 0.3, [1.0, -1.0, 0.0])),
    ];
    v.push(s);
    let mut s = base("step_loss");
    s.slips = vec![(Axis::Y, 3.0), (Axis::X, 17.0)];
    v.push(s);
    let mut s = base("noise_x3");
    s.noise_factor = 3.0;
    v.push(s);
    let mut s = base("mass_off");
    s.mass_factor = 1.3;
    v.push(s);
    v
}

/// Robustness scenarios (tests and `--scenario`): late and out-of-order samples, a cell lost,
/// outliers, an unknown initial swing, and the single-cell placements.
pub fn robustness_scenarios() -> Vec<Scenario> {
    let mut v = Vec::new();
    let mut s = base("late_out_of_order");
    s.delivery = Delivery::Late { max_delay_s: 0.06 };
    v.push(s);
    let mut s = base("cell_lost");
    s.fault = Fault::CellLost { cell: 1, from_s: 6.0 };
    v.push(s);
    let mut s = base("all_cells_lost");
    s.fault = Fault::CellLost { cell: usize::MAX, from_s: 6.0 };
    v.push(s);
    let mut s = base("outliers");
    s.fault = Fault::Outliers { every: 17, spike_n: 3.0 };
    v.push(s);
    let mut s = base("unknown_swing");
    s.initial_swing_rad = [0.03, -0.05];
    s.waypoints = vec![[0.1, -0.1], [0.1, -0.1]];
    s.hold_s = 12.0;
    v.push(s);
    let mut s = base("push_during_move");
    s.pushes = vec![Push { body: Body::Load, start_s: 4.0, duration_s: 0.1, force_n: [0.0, 0.6, 0.0] }];
    v.push(s);
    let mut s = base("workspace_aggressive");
    s.limits = NaiveMoveLimits::default();
    v.push(s);
    let mut s = base("mass_light");
    s.mass_factor = 0.7;
    v.push(s);
    let mut s = base("single_hmcm1");
    s.placement = Placement::SingleHmcm1;
    v.push(s);
    let mut s = base("single_hmcm3");
    s.placement = Placement::SingleHmcm3;
    v.push(s);
    let mut s = base("estop_in_move");
    s.estop = Some(EStopAt { move_index: 0, at_fraction: 0.5, hold_s: 3.0 });
    v.push(s);
    // The planner's drum speed (20 rad/s): the halt overshoots and HMCM 1/2's rotors land three
    // cycles ahead (23 steps; the live stack's e-stop lost 24).
    let mut s = base("estop_at_speed");
    s.limits = NaiveMoveLimits { v_max_rad_s: 20.0, a_max_rad_s2: 15.0, j_max_rad_s3: 150.0 };
    s.estop = Some(EStopAt { move_index: 0, at_fraction: 0.5, hold_s: 3.0 });
    v.push(s);
    v
}

/// Every scenario by name: the standard ones first.
pub fn all_scenarios() -> Vec<Scenario> {
    let mut v = standard_scenarios();
    v.extend(robustness_scenarios());
    v
}

/// The scenario called `name`.
pub fn scenario(name: &str) -> Result<Scenario, EvalError> {
    all_scenarios().into_iter().find(|s| s.name == name).ok_or_else(|| {
        EvalError::UnknownScenario(
            name.to_string(),
            all_scenarios().iter().map(|s| s.name).collect::<Vec<_>>().join(", "),
        )
    })
}

/// The plant's parameters for a crane configuration: [`PlantParams::from_config`] (geometry,
/// masses, steps, gear ratio and EA from `cfg`, everything the configuration does not have the
/// plant's documented defaults; a configuration the simulator cannot represent is an error), with
/// the evaluation's load cells on top: at 80 SPS without averaging (OpenScale with the rate
/// jumper, averaging 1; the 2.5 outputs per second of the default 10 SPS × 4 cannot show a slip
/// within 200 ms), the noise `noise_factor` times the default.
pub fn plant_params(cfg: &CraneConfig, placement: Placement, noise_factor: f64) -> Result<PlantParams, EvalError> {
    let mut p = PlantParams::from_config(cfg)?;
    p.load_cells = placement
        .cables()
        .into_iter()
        .enumerate()
        .map(|(i, cable)| {
            let mut c = LoadCellParams::on(cable);
            c.rate = Hx711Rate::Sps80;
            c.averaging_n = 1;
            c.averaging = AveragingMode::Block;
            c.noise_sigma_n *= noise_factor;
            c.phase_s = 0.003 * i as f64;
            c
        })
        .collect();
    Ok(p)
}

/// One piece of the commanded trajectory.
#[derive(Debug, Clone, Copy)]
#[allow(clippy::large_enum_variant)]
enum Piece {
    Move([SCurve; 2]),
    Hold([f64; 2]),
}

/// A trajectory of S-curve moves and holds with exact derivatives.
#[derive(Debug, Clone)]
struct Plan {
    pieces: Vec<(f64, Piece)>,
    end_s: f64,
}

impl Plan {
    fn new(p: &PlantParams, s: &Scenario) -> Result<Self, EvalError> {
        let ik = |axis: Axis, x: f64| -> Result<f64, EvalError> {
            p.hmcm(axis).inverse_kinematics(x, ArcModel::Exact).map(|j| j.v).map_err(|_| EvalError::Position(x))
        };
        let al = |w: [f64; 2]| -> Result<[f64; 2], EvalError> { Ok([ik(Axis::X, w[0])?, ik(Axis::Y, w[1])?]) };
        let mut pieces = Vec::new();
        let mut t = 0.0;
        let first = al(s.waypoints[0])?;
        pieces.push((t, Piece::Hold(first)));
        t += 1.5;
        let mut here = first;
        let spr = [p.steps_per_rad(Axis::X), p.steps_per_rad(Axis::Y)];
        let curves = |from: [f64; 2], to: [f64; 2], w: [f64; 2]| -> Result<([SCurve; 2], f64), EvalError> {
            let cx = SCurve::new(from[0], to[0], &s.limits).map_err(|_| EvalError::Position(w[0]))?;
            let cy = SCurve::new(from[1], to[1], &s.limits).map_err(|_| EvalError::Position(w[1]))?;
            let d = cx.duration_s().max(cy.duration_s());
            Ok(([cx.stretched(d), cy.stretched(d)], d))
        };
        for (i, w) in s.waypoints[1..].iter().enumerate() {
            let to = al(*w)?;
            let (mut c, mut d) = curves(here, to, *w)?;
            if let Some(e) = s.estop.filter(|e| e.move_index == i) {
                // The e-stop: the move runs to `at`, the command then holds the drum angles of
                // the last step sent, and after the hold the move starts again from there.
                let at = e.at_fraction * d;
                pieces.push((t, Piece::Move(c)));
                t += at;
                let stopped = [c[0].eval(at)[0], c[1].eval(at)[0]];
                let stopped = [(stopped[0] * spr[0]).round() / spr[0], (stopped[1] * spr[1]).round() / spr[1]];
                pieces.push((t, Piece::Hold(stopped)));
                t += e.hold_s;
                (c, d) = curves(stopped, to, *w)?;
            }
            pieces.push((t, Piece::Move(c)));
            t += d;
            pieces.push((t, Piece::Hold(to)));
            t += s.hold_s;
            here = to;
        }
        Ok(Self { pieces, end_s: t })
    }

    fn command(&self, t_s: f64) -> Command {
        let i = self.pieces.partition_point(|(t0, _)| *t0 <= t_s).saturating_sub(1);
        let (t0, piece) = self.pieces[i];
        match piece {
            Piece::Hold(a) => Command::hold(a),
            Piece::Move(c) => {
                let (ex, ey) = (c[0].eval(t_s - t0), c[1].eval(t_s - t0));
                Command { alpha_rad: [ex[0], ey[0]], rate_rad_s: [ex[1], ey[1]], accel_rad_s2: [ex[2], ey[2]] }
            }
        }
    }
}

/// A minimal deterministic generator for the delivery delays.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The recorded inputs of a run (for the replay benchmark).
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Per period: time (ns), counts, command, and the samples delivered before it.
    pub periods: Vec<RecordedPeriod>,
    /// The initial counts.
    pub start_counts: [i64; 2],
}

/// One period of a [`Recording`]: time (ns), counts, command, and the samples delivered
/// before it.
pub type RecordedPeriod = (u64, [i64; 2], Command, Vec<LoadCellSample>);

/// Per period: truth and estimate (for tests that look inside a run).
#[derive(Debug, Clone, Copy)]
pub struct TraceRow {
    /// Time (s).
    pub t_s: f64,
    /// The truth.
    pub truth: Truth,
    /// The estimate.
    pub est: StateEstimate,
    /// The true step-loss offsets `counts·rad_per_step − α` (rad).
    pub true_offset_rad: [f64; 2],
    /// The last innovation of each cell `(ν, S, predicted)`.
    pub innovation: [(f64, f64, f64); 2],
}

/// The working range the scenarios' waypoints are written for (the prototype's, ±0.35 m).
const SCENARIO_HALF_RANGE_M: f64 = 0.35;

/// A scenario fitted to the crane `cfg`: its waypoints, written for the prototype's working
/// range (±0.35 m), mapped onto each axis' configured range (the same fractions of it), and its
/// drum limits no higher than the configuration's `[axes]` (the tighter axis). The prototype's
/// scenarios come out unchanged; pushes keep their forces.
pub fn fitted_to(cfg: &CraneConfig, s: &Scenario) -> Scenario {
    let map = |axis: cbrc_model::config::Axis, v: f64| {
        let m = cfg.modules.get(axis);
        let (mid, half) = (0.5 * (m.working_min_m + m.working_max_m), 0.5 * (m.working_max_m - m.working_min_m));
        mid + v * (half / SCENARIO_HALF_RANGE_M)
    };
    use cbrc_model::config::Axis as A;
    let (ax, ay) = (&cfg.axes.x, &cfg.axes.y);
    let limits = NaiveMoveLimits {
        v_max_rad_s: s.limits.v_max_rad_s.min(ax.dalpha_max_rad_s).min(ay.dalpha_max_rad_s),
        a_max_rad_s2: s.limits.a_max_rad_s2.min(ax.ddalpha_max_rad_s2).min(ay.ddalpha_max_rad_s2),
        j_max_rad_s3: s.limits.j_max_rad_s3.min(ax.jerk_max_rad_s3).min(ay.jerk_max_rad_s3),
    };
    Scenario {
        waypoints: s.waypoints.iter().map(|w| [map(A::X, w[0]), map(A::Y, w[1])]).collect(),
        limits,
        ..s.clone()
    }
}

/// Runs one scenario on the crane `cfg` ([`fitted_to`] it); returns the result, and the trace
/// and inputs if asked.
pub fn run_scenario(
    cfg: &CraneConfig,
    s: &Scenario,
    keep_trace: bool,
) -> Result<(ScenarioResult, Vec<TraceRow>, Recording), EvalError> {
    run_scenario_with(cfg, s, keep_trace, |_| {})
}

/// [`run_scenario`] with the estimator's parameters adjusted by `adjust` before the filter is
/// built (tuning studies; the parameters are validated after the adjustment).
pub fn run_scenario_with(
    cfg: &CraneConfig,
    s: &Scenario,
    keep_trace: bool,
    adjust: impl FnOnce(&mut EstimatorParams),
) -> Result<(ScenarioResult, Vec<TraceRow>, Recording), EvalError> {
    let fitted = fitted_to(cfg, s);
    let s = &fitted;
    let mut pp = plant_params(cfg, s.placement, s.noise_factor)?;
    let configured = pp.clone();
    pp.load_mass_kg *= s.mass_factor;
    let mut ep = EstimatorParams::from_plant(&configured)?;
    ep.load_mass_kg = cfg.load.mass_kg;
    adjust(&mut ep);
    let plan = Plan::new(&pp, s)?;
    let spr = [pp.steps_per_rad(Axis::X), pp.steps_per_rad(Axis::Y)];
    let steps = |a: [f64; 2]| [(a[0] * spr[0]).round() as i64, (a[1] * spr[1]).round() as i64];
    let c0 = plan.command(0.0);
    let start_counts = steps(c0.alpha_rad);
    let mut start = Start::at_rest(start_counts);
    start.frame_swing_rad = s.initial_swing_rad[0];
    start.load_swing_rad = s.initial_swing_rad[1];
    let mut plant = Plant::new(&pp, s.seed, start)?;
    for p in &s.pushes {
        plant.schedule_push(*p)?;
    }
    for (k, p) in &s.pushes_in_holds {
        let holds: Vec<f64> =
            plan.pieces.iter().filter(|(_, pc)| matches!(pc, Piece::Hold(_))).map(|(t0, _)| *t0).collect();
        if let Some(t0) = holds.get(*k) {
            plant.schedule_push(Push { start_s: t0 + p.start_s, ..*p })?;
        }
    }
    let mut est = Estimator::new(ep, 0, start_counts)?;
    let dt_ns = (CONTROL_DT_S * 1e9).round() as u64;
    let n = (plan.end_s / CONTROL_DT_S).ceil() as u64;
    let cycle = 4 * pp.stepper.step_mode.steps_per_full_step() as i64;
    // Slip emulation state per axis: the field held at `held` until the command is a cycle beyond.
    let mut shift = [0i64; 2];
    let mut held: [Option<i64>; 2] = [None; 2];
    let mut slip_times: Vec<(usize, f64)> = Vec::new();
    let mut pending_slips: Vec<(usize, f64)> = s.slips.iter().map(|(a, t)| (*a as usize, *t)).collect();
    let slip_rate_rad_s = SLIP_RATE_FRACTION * s.limits.v_max_rad_s;
    let mut rng = Lcg(s.seed ^ 0x9E37_79B9_7F4A_7C15);
    let mut delayed: Vec<(u64, LoadCellSample)> = Vec::new();
    let mut sample_count = 0usize;
    let mut rec = Recording { periods: Vec::new(), start_counts };
    let mut trace = Vec::new();
    let (mut se_pos, mut se_psi, mut se_phi, mut n_err) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let (mut se_crane, mut crane_max, mut pos_max) = (0.0f64, 0.0f64, 0.0f64);
    let mut detect: Vec<Option<f64>> = Vec::new();
    let mut resolve: Vec<Option<f64>> = Vec::new();
    let mut prev_susp = [false; 2];
    let mut false_alarms = 0u64;
    let mut nees_acc = Vec::new();
    for k in 1..=n {
        let t_ns = k * dt_ns;
        let t = t_ns as f64 * 1e-9;
        let cmd = plan.command(t);
        let counts = steps(cmd.alpha_rad);
        let mut targets = counts;
        for a in 0..2 {
            if let Some(pos) = pending_slips.iter().position(|(ax, ts)| *ax == a && t >= *ts) {
                if cmd.rate_rad_s[a].abs() > slip_rate_rad_s {
                    pending_slips.remove(pos);
                    held[a] = Some(counts[a] - shift[a]);
                    slip_times.push((a, t));
                }
            }
            if let Some(h) = held[a] {
                if (counts[a] - shift[a] - h).abs() >= cycle {
                    shift[a] += (counts[a] - shift[a] - h).signum() * cycle;
                    held[a] = None;
                } else {
                    targets[a] = h;
                    continue;
                }
            }
            targets[a] = counts[a] - shift[a];
        }
        plant.step(CONTROL_DT_S, targets)?;
        let truth = plant.truth();
        // Sensor faults and delivery.
        let mut now: Vec<LoadCellSample> = Vec::new();
        for smp in plant.load_cell_samples() {
            let mut smp = *smp;
            match s.fault {
                Fault::CellLost { cell, from_s } if t >= from_s && (cell == usize::MAX || cell == smp.cell) => continue,
                Fault::Outliers { every, spike_n } => {
                    sample_count += 1;
                    if sample_count.is_multiple_of(every) {
                        smp.value_n = match (sample_count / every.max(1)) % 3 {
                            0 => smp.value_n + spike_n,
                            1 => f64::NAN,
                            _ => 1e9,
                        };
                    }
                }
                _ => {}
            }
            match s.delivery {
                Delivery::InTime => now.push(smp),
                Delivery::Late { max_delay_s } => {
                    let d = (rng.next() * max_delay_s * 1e9) as u64;
                    delayed.push((smp.t_ns + d, smp));
                }
            }
        }
        if let Delivery::Late { .. } = s.delivery {
            // Deliver what is due, in arrival order (which is not timestamp order).
            delayed.sort_by_key(|(arr, _)| *arr);
            while let Some(&(arr, smp)) = delayed.first() {
                if arr > t_ns {
                    break;
                }
                now.push(smp);
                delayed.remove(0);
            }
        }
        for smp in &now {
            let _ = est.tension(smp.t_ns, smp.cell, smp.value_n);
        }
        let _ = est.step(t_ns, counts, cmd);
        rec.periods.push((t_ns, counts, cmd, now.clone()));
        let e = est.estimate();
        let true_off = [counts[0] as f64 / spr[0] - truth.alpha_rad[0], counts[1] as f64 / spr[1] - truth.alpha_rad[1]];
        // Step-loss bookkeeping.
        for a in 0..2 {
            // A suspicion raised (its rising edge, whatever the axis's earlier confirmed losses)
            // with no slip of that axis within the second before it.
            let suspected = e.flags.step_loss_suspected[a];
            if suspected && !prev_susp[a] {
                let recent = slip_times.iter().any(|(ax, ts)| *ax == a && t - ts < 1.0 && t >= *ts);
                if !recent {
                    false_alarms += 1;
                }
            }
            prev_susp[a] = suspected;
        }
        while detect.len() < slip_times.len() {
            detect.push(None);
            resolve.push(None);
        }
        for (i, (a, ts)) in slip_times.iter().enumerate() {
            if detect[i].is_none() && (e.flags.step_loss_suspected[*a] || e.flags.step_loss[*a]) && t >= *ts {
                detect[i] = Some((t - ts) * 1e3);
            }
            let cyc = cycle as f64 / spr[*a];
            if resolve[i].is_none()
                && (e.step_offset_rad[*a] - true_off[*a]).abs() < 0.25 * cyc
                && !e.flags.step_loss_suspected[*a]
                && e.flags.step_loss[*a]
            {
                resolve[i] = Some((t - ts) * 1e3);
            }
        }
        if t >= SETTLE_S {
            let d: f64 = (0..3).map(|i| (e.load_pos_m[i] - truth.load_pos_m[i]).powi(2)).sum();
            se_pos += d;
            pos_max = pos_max.max(d.sqrt());
            let c = crane_frame_error_m(&e, &truth);
            let dc = c[0] * c[0] + c[1] * c[1];
            se_crane += dc;
            crane_max = crane_max.max(dc.sqrt());
            se_psi += (e.swing_rad[0] - truth.frame_swing_rad).powi(2);
            se_phi += (e.swing_rad[1] - truth.load_swing_rad).powi(2);
            n_err += 1.0;
            if k % 500 == 0 {
                nees_acc.push(nees_of(&est, &truth, &true_off, pp.load_mass_kg));
            }
        }
        if keep_trace {
            trace.push(TraceRow {
                t_s: t,
                truth,
                est: e,
                true_offset_rad: true_off,
                innovation: [est.last_innovation(0), est.last_innovation(1)],
            });
        }
    }
    let e = est.estimate();
    let truth = plant.truth();
    let mass_true = pp.load_mass_kg;
    let nees = nees_summary(&nees_acc);
    let result = ScenarioResult {
        name: s.name.to_string(),
        pos_rmse_m: (se_crane / n_err.max(1.0)).sqrt(),
        pos_max_err_m: crane_max,
        pos_3d_rmse_m: (se_pos / n_err.max(1.0)).sqrt(),
        swing_rmse_rad: (se_psi / n_err.max(1.0)).sqrt().max((se_phi / n_err.max(1.0)).sqrt()),
        frame_swing_rmse_rad: (se_psi / n_err.max(1.0)).sqrt(),
        load_swing_rmse_rad: (se_phi / n_err.max(1.0)).sqrt(),
        mass_err_rel: (e.load_mass_kg - mass_true).abs() / mass_true,
        step_loss_detect_ms: detect
            .iter()
            .flatten()
            .copied()
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v)))),
        step_loss_resolve_ms: resolve
            .iter()
            .flatten()
            .copied()
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v)))),
        slips_missed: detect.iter().filter(|d| d.is_none()).count(),
        slips_not_injected: pending_slips.len(),
        false_alarms,
        pos_3d_max_err_m: pos_max,
        nees,
        counters: est.counters(),
        open_loop_at_end: e.flags.open_loop,
        simulated_s: truth.t_ns as f64 * 1e-9,
    };
    Ok((result, trace, rec))
}

/// The states whose NEES is checked: the drum angles, offsets, swings and mass (the rates are
/// dominated by the unmodelled rotor ripple and are excluded).
pub const NEES_STATES: [usize; 7] = [
    crate::model::idx::ALPHA_X,
    crate::model::idx::PSI,
    crate::model::idx::ALPHA_Y,
    crate::model::idx::PHI,
    crate::model::idx::PHI_RATE,
    crate::model::idx::PSI_RATE,
    crate::model::idx::MASS,
];

/// Error of the estimated crane-frame position `(x, y)` ([`StateEstimate::crane_pos_m`]) against
/// the truth (m): `x` the load's along HMCM 3 relative to the frame (`R_x = L_x − F_x`), `y` the
/// frame's along HMCMs 1/2 (`F_y`), as the plant's modules see them (their cable lengths depend
/// on these and on the distances from the pulley lines, not on the swing angles).
pub fn crane_frame_error_m(e: &StateEstimate, truth: &Truth) -> [f64; 2] {
    let est = e.crane_pos_m();
    [est[0] - (truth.load_pos_m[0] - truth.frame_pos_m[0]), est[1] - truth.frame_pos_m[1]]
}

fn nees_of(est: &Estimator, truth: &Truth, true_off: &[f64; 2], mass_kg: f64) -> f64 {
    nees_on(est, truth, true_off, mass_kg, &NEES_STATES)
}

/// NEES of the estimate on the states `which` against the truth.
pub fn nees_on(est: &Estimator, truth: &Truth, true_off: &[f64; 2], mass_kg: f64, which: &[usize]) -> f64 {
    use crate::model::idx;
    let x = est.state();
    let tv = |i: usize| -> f64 {
        match i {
            idx::ALPHA_X => truth.alpha_rad[0],
            idx::RATE_X => truth.omega_rad_s[0],
            idx::OFF_X => true_off[0],
            idx::PSI => truth.frame_swing_rad,
            idx::PSI_RATE => truth.frame_swing_rate_rad_s,
            idx::ALPHA_Y => truth.alpha_rad[1],
            idx::RATE_Y => truth.omega_rad_s[1],
            idx::OFF_Y => true_off[1],
            idx::PHI => truth.load_swing_rad,
            idx::PHI_RATE => truth.load_swing_rate_rad_s,
            idx::MASS => mass_kg,
            _ => f64::NAN,
        }
    };
    let k = which.len();
    let mut err = nalgebra::DVector::zeros(k);
    let mut cov = nalgebra::DMatrix::zeros(k, k);
    for (a, &i) in which.iter().enumerate() {
        err[a] = x[i] - tv(i);
        for (b, &j) in which.iter().enumerate() {
            cov[(a, b)] = est.covariance()[(i, j)];
        }
    }
    match cov.clone().cholesky() {
        Some(ch) => {
            let s = ch.solve(&err);
            err.dot(&s)
        }
        None => f64::INFINITY,
    }
}

fn nees_summary(v: &[f64]) -> NeesStats {
    let dof = NEES_STATES.len();
    let n = v.len().max(1);
    let mean = v.iter().sum::<f64>() / n as f64;
    // Mean of n chi²(dof)/ n: normal approximation with variance 2 dof / n.
    let sd = (2.0 * dof as f64 / n as f64).sqrt();
    NeesStats { dof, mean, lower_95: dof as f64 - 1.96 * sd, upper_95: dof as f64 + 1.96 * sd, samples: v.len() }
}

/// The input of the update benchmarks: the estimator's parameters and the recorded inputs of
/// the `workspace` scenario (1 kHz step updates plus the 160 samples per second of two cells).
pub fn updates_bench_input() -> Result<(EstimatorParams, Recording), EvalError> {
    let cfg = CraneConfig::prototype();
    let s = scenario("workspace")?;
    let (_, _, rec) = run_scenario(&cfg, &s, false)?;
    let mut pp = plant_params(&cfg, s.placement, s.noise_factor)?;
    pp.load_mass_kg = cfg.load.mass_kg;
    Ok((EstimatorParams::from_plant(&pp)?, rec))
}

/// Feeds `rec`'s inputs to `est` in their order, calling `after_step` after each step update;
/// returns the number of updates (calls of [`Estimator::step`] or [`Estimator::tension`]).
pub fn feed_recording(est: &mut Estimator, rec: &Recording, mut after_step: impl FnMut(&Estimator)) -> u64 {
    let mut updates = 0u64;
    for (t_ns, counts, cmd, samples) in &rec.periods {
        for smp in samples {
            std::hint::black_box(est.tension(smp.t_ns, smp.cell, smp.value_n));
            updates += 1;
        }
        let _ = std::hint::black_box(est.step(*t_ns, *counts, *cmd));
        updates += 1;
        after_step(est);
    }
    updates
}

/// Passes of [`bench_updates_per_s`] (about 25 ms each on the prototype's scenario).
pub const BENCH_PASSES: usize = 15;

/// The updates per second of the estimator on one core, measured by replaying
/// [`updates_bench_input`] through a fresh filter, the fastest of [`BENCH_PASSES`] passes (on a
/// shared machine, the pass least disturbed by other work).
pub fn bench_updates_per_s() -> Result<f64, EvalError> {
    let (ep, rec) = updates_bench_input()?;
    let mut best = 0.0f64;
    for _ in 0..BENCH_PASSES {
        let mut est = Estimator::new(ep.clone(), 0, rec.start_counts)?;
        let t0 = std::time::Instant::now();
        let updates = feed_recording(&mut est, &rec, |_| {});
        let wall = t0.elapsed().as_secs_f64();
        std::hint::black_box(est.estimate());
        best = best.max(updates as f64 / wall.max(1e-9));
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scenarios fit the configured crane: the prototype's unchanged, a crane with a
    /// narrower, off-centre working range and lower drum limits gets waypoints inside its range
    /// and limits within its own (they were the prototype's ±0.3 m and 10 rad/s for any crane).
    #[test]
    fn scenarios_are_fitted_to_the_configured_crane() {
        let proto = CraneConfig::prototype();
        for s in all_scenarios() {
            assert_eq!(fitted_to(&proto, &s), s, "{}", s.name);
        }
        let mut cfg = CraneConfig::prototype();
        (cfg.modules.x.working_min_m, cfg.modules.x.working_max_m) = (-0.1, 0.3);
        (cfg.modules.y.working_min_m, cfg.modules.y.working_max_m) = (-0.2, 0.2);
        cfg.axes.y.dalpha_max_rad_s = 5.0;
        cfg.axes.x.jerk_max_rad_s3 = 100.0;
        let f = fitted_to(&cfg, &base("workspace"));
        assert!(f.waypoints.iter().all(|w| (-0.1..=0.3).contains(&w[0]) && (-0.2..=0.2).contains(&w[1])), "{f:?}");
        assert!((f.waypoints[1][0] - (0.1 + 0.3 / 0.35 * 0.2)).abs() < 1e-12, "{:?}", f.waypoints[1]);
        assert_eq!((f.limits.v_max_rad_s, f.limits.a_max_rad_s2, f.limits.j_max_rad_s3), (5.0, 15.0, 100.0));
    }
}
