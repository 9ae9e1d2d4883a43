//! The estimator: an extended Kalman filter on the state of [`crate::model`], with
//! integrated (window-averaged) tension measurements, late and out-of-order samples, gating,
//! a missing-cell fallback and the step-loss detector.
//!
//! # Use (the same code online and in replay)
//! Each control period call [`Estimator::step`] with the period's end time, the step counts
//! and the commanded trajectory there; give every load-cell sample to [`Estimator::tension`]
//! as it arrives, before or after the step that covers its timestamp. [`Estimator::estimate`]
//! is the output. Everything is deterministic: no clock, no I/O, and nothing allocates after
//! [`Estimator::new`] (fixed-size nalgebra types, fixed-capacity rings).
//!
//! # Window-averaged tension
//! A load-cell sample is the mean tension over its conversion window (block averaging of the
//! HX711's conversions), not a point value. The filter keeps, per cell, the integral of the
//! modelled tension since the window began as a state (`ACC0 + c`), propagated with its
//! covariance; a sample at `t` is then the linear measurement `I(t) / (t − t_start)`, and the
//! integral restarts. This is exact for a linearized model and keeps the correlation between the
//! window's mean and the present state (which a "point sample at mid-window" would not).
//!
//! # Late and out-of-order samples
//! A ring keeps the inputs of the last [`HISTORY`] (and a few more) control periods, and another
//! the filter's whole state and covariance after every [`SNAPSHOT_EVERY`]-th period. A sample
//! older than the present is applied by rolling back to the newest snapshot before it, applying
//! it (and any later samples already applied, in timestamp order) and re-running the periods
//! since from their inputs. Re-running a period from the state before it gives the state after
//! it bit for bit, so the rollback's result does not depend on how far back the snapshot lies.
//! A sample older than the oldest snapshot is dropped and counted.
//!
//! # Step loss
//! The step counts do not see a slip, the tension does: a slip during a move is a violent
//! hesitation of the drum that rings the cables (several newtons against a model error of about
//! 0.2 N during moves). When the innovation of a cell exceeds the step-loss threshold while the
//! axis it watches turns faster than its watch rate (a fraction of the crane's drum speed limit,
//! within a step-rate floor and a cap: [`crate::model::EstimatorParams::slip_watch_rate_rad_s`]),
//! and a later sample of that cell confirms the ringing (an outlier is one sample), the filter
//! flags a suspected step loss on that axis and adds the uncertainty of lost electrical cycles
//! along the slip's signature (the rotor behind the field in the direction of motion, the
//! pendulum kicked by the pivot's jump), with its mean
//! [`crate::model::Tuning::slip_mean_cycles`] behind. The tensions that follow (static level and
//! swing) then estimate the offset; once it is resolved within a quarter cycle it snaps to whole
//! cycles. A slip rings the cables of every module: a slip-sized innovation goes to the axis whose
//! cell rings more, and one shortly after a suspicion on the other axis is that slip's ringing.
//!
//! # Pushes
//! A push changes the swing rates within a tenth of a second, far faster than the swing's
//! process noise lets the filter follow, and the cells see it only through the swing it leaves
//! (a horizontal force on a pendulum's bob does not reach its pivot). The swing-jump test (a
//! generalized likelihood ratio test on the innovations, [`Estimator`]'s `jump_check`) finds the
//! coherent signature such a swing error leaves and corrects the swing states by the jump it
//! estimates; the NIS disturbance detector re-opens the swing covariance on larger, persistent
//! innovations.

use crate::dual::{grad_entry, GRAD_STATES, NGRAD};
use crate::model::{idx, Command, EstimatorParams, ModelEval, ParamError, Physics, MAX_CELLS, N};
use nalgebra::{SMatrix, SVector};

/// State vector.
pub type StateVec = SVector<f64, N>;
/// Covariance matrix.
pub type CovMat = SMatrix<f64, N, N>;

/// Control periods kept for late samples (at least; a sample this many periods old can still
/// be rolled back to).
pub const HISTORY: usize = 256;
/// A whole snapshot of the filter is kept after every this many periods (copying one is most
/// of a period's bookkeeping; late samples are rare, and a rollback re-runs at most this many
/// periods more).
pub const SNAPSHOT_EVERY: usize = 4;

/// Samples kept for replay after a rollback.
const EVENT_LOG: usize = 64;
/// Samples waiting for their time.
const PENDING: usize = 32;
/// Largest gap between two control periods the filter integrates (s); after a longer one (the
/// HAL stalled, `hal/steps` lost) the filter starts again at the new period's counts
/// ([`Counters::gap_resets`]).
pub const MAX_GAP_S: f64 = 1.0;
/// Integration sub-step (s).
const MAX_SUBSTEP_S: f64 = 1.0e-3;
/// Prediction steps one evaluation of the model's Jacobian serves (the first evaluates it with
/// the values, the others evaluate the values alone and reuse it). At the 1 kHz control rate
/// that is 8 ms, against the swing's 1.4 s period and the 0.1 s over which a move's kinematics
/// change: the covariance's propagation sees a Jacobian at most 7 ms old, the state's always
/// the exact values. Seven eighths of the model's evaluations then skip their gradients, the
/// largest single cost of an update. Measured: 4 → 8 steps took 5.5 % of the update's
/// instructions and moved every eval scenario's position RMSE by under 0.4 %.
pub const JACOBIAN_HOLD_STEPS: u32 = 8;
/// Rows of the dynamics' Jacobian that are not zero: two velocity rows per axis (`2a`, `2a + 1`)
/// and the accumulators (`4 + c`).
const JAC_ROWS: usize = 4 + MAX_CELLS;

/// What happened to a tension sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleOutcome {
    /// Queued: its timestamp is after the filter's time; it is applied when a step reaches it.
    Queued,
    /// Applied now (if it was late, after a rollback and replay).
    Applied,
    /// Outside the innovation gate: rejected and counted.
    Gated,
    /// Not finite, negative beyond noise or absurdly large, or for a cell that is not configured.
    Invalid,
    /// Older than the history ring or than the last reset: dropped and counted.
    TooOld,
    /// Its window overlaps a gap (a sample was lost before it): used only to restart the window.
    WindowRestart,
}

/// Errors of a step input; the filter's state is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepRejection {
    /// The time does not increase.
    TimeNotIncreasing,
    /// The command is not finite or absurd.
    BadCommand,
    /// The step counts jump implausibly within the period.
    BadCounts,
}

/// Counters of everything the filter rejected or did (never reset except by [`Estimator::new`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    /// Control periods processed (including replays).
    pub steps: u64,
    /// Tension samples applied.
    pub samples_applied: u64,
    /// Tension samples rejected by the innovation gate.
    pub samples_gated: u64,
    /// Tension samples not finite, absurd, or for an unknown cell.
    pub samples_invalid: u64,
    /// Tension samples older than the history.
    pub samples_too_old: u64,
    /// Samples whose window spanned a lost sample (used only to restart the window).
    pub window_restarts: u64,
    /// Rollbacks for late samples.
    pub rollbacks: u64,
    /// Step inputs rejected.
    pub steps_rejected: u64,
    /// Step-loss suspicions raised.
    pub step_loss_suspicions: u64,
    /// Offsets snapped to a new whole number of cycles (confirmed step losses).
    pub step_loss_confirmed: u64,
    /// Suspicions that ended unresolved ([`Flags::step_loss_unresolved`]).
    pub step_loss_unresolved: u64,
    /// Disturbances (persistent innovations) that re-opened the swing uncertainty.
    pub disturbances: u64,
    /// Swing jumps (pushes) detected and corrected by the swing-jump test.
    pub swing_jumps: u64,
    /// Commanded rate jumps (an e-stop's halt) applied to the swing as impulses.
    pub command_jumps: u64,
    /// Re-initialisations of a diverged estimate (a non-finite or impossible state).
    pub divergence_resets: u64,
    /// Re-initialisations after a step more than [`MAX_GAP_S`] after the last (the HAL stalled:
    /// the periods between were never seen), at the new counts and command, the swing unknown.
    pub gap_resets: u64,
}

/// Flags of the estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Flags {
    /// Per axis `[x, y]`: a step loss is suspected (a slip-like transient while moving), not yet resolved.
    pub step_loss_suspected: [bool; 2],
    /// Per axis: the offset is a non-zero whole number of electrical cycles (steps were lost).
    pub step_loss: [bool; 2],
    /// Per axis: the last suspicion ended unresolved after
    /// [`crate::model::Tuning::suspicion_max_s`]: the offset is the tensions' estimate, not a
    /// confirmed whole number of cycles (its σ says how well it is known). Cleared when a later
    /// suspicion resolves or the offset snaps.
    pub step_loss_unresolved: [bool; 2],
    /// Per configured cell: no valid sample for longer than its timeout.
    pub cell_missing: [bool; MAX_CELLS],
    /// No load cell delivers: the filter runs open loop on the step counts, its covariance growing.
    pub open_loop: bool,
    /// The estimated drum angle left the modelled range (the estimate is clamped there).
    pub out_of_range: bool,
    /// A swing angle's σ exceeds [`crate::model::Tuning::swing_unresolved_sigma_rad`]: the
    /// swing is not known well enough to plan from (after a start in motion, until the tensions
    /// resolve it; in a long open-loop run).
    pub swing_unresolved: bool,
}

/// The filter's output (SI units; crane frame as in DESIGN.md §2 and the plant).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateEstimate {
    /// Time of the estimate (ns).
    pub t_ns: u64,
    /// Drum angles `[α_x, α_y]` (rad).
    pub alpha_rad: [f64; 2],
    /// Drum rates (rad/s).
    pub alpha_rate_rad_s: [f64; 2],
    /// Step-loss offsets `counts·rad_per_step − α` (rad).
    pub step_offset_rad: [f64; 2],
    /// The offsets in motor steps.
    pub step_offset_steps: [f64; 2],
    /// Frame swing `ψ` about HMCM 1/2's pulley line and load swing `φ` about HMCM 3's `[ψ, φ]` (rad).
    pub swing_rad: [f64; 2],
    /// Their rates (rad/s).
    pub swing_rate_rad_s: [f64; 2],
    /// Load mass (kg).
    pub load_mass_kg: f64,
    /// Load position `(x, y, z)` (m).
    pub load_pos_m: [f64; 3],
    /// Load velocity (m/s).
    pub load_vel_m_s: [f64; 3],
    /// Frame centre position (m).
    pub frame_pos_m: [f64; 3],
    /// Frame velocity (m/s).
    pub frame_vel_m_s: [f64; 3],
    /// Standard deviations of the state (same order as [`crate::model::STATE_NAMES`]).
    pub sigma: [f64; N],
    /// Standard deviation of the load's horizontal position `(x, y)` (m).
    pub load_pos_sigma_m: [f64; 2],
    /// Flags.
    pub flags: Flags,
}

impl StateEstimate {
    /// The load's crane-frame position `(x, y)` (m), as DESIGN.md §2 defines the crane frame and
    /// `cbrc plan`/`cbrc move` take positions: `x` the load's along HMCM 3 in that module's frame
    /// (relative to the frame, `R_x`), `y` the frame's along HMCMs 1/2 in theirs (`F_y`). The
    /// swings are not in it ([`Self::swing_rad`]); [`Self::load_pos_m`] is the position in space.
    pub fn crane_pos_m(&self) -> [f64; 2] {
        [self.load_pos_m[0] - self.frame_pos_m[0], self.frame_pos_m[1]]
    }

    /// The rate of [`Self::crane_pos_m`] (m/s).
    pub fn crane_vel_m_s(&self) -> [f64; 2] {
        [self.load_vel_m_s[0] - self.frame_vel_m_s[0], self.frame_vel_m_s[1]]
    }
}

#[derive(Debug, Clone, Copy)]
struct CellState {
    /// Configured.
    active: bool,
    /// Start of the running window (ns); `None` until the first sample.
    window_start_ns: Option<u64>,
    /// Time of the last valid sample (ns).
    last_sample_ns: Option<u64>,
    /// Consecutive gated samples.
    gated_run: u32,
    /// Recent normalized innovations squared (decaying sum) for the step-loss detector.
    nis_recent: f64,
    /// Consecutive slip-sized innovations while moving.
    slip_run: u32,
    /// A slip-sized innovation waiting for the ringing that confirms it (its time, ns).
    slip_candidate_ns: Option<u64>,
    /// A longer decaying NIS sum (factor 0.9, mean 10 when consistent) for the disturbance detector.
    nis_long: f64,
}

/// Whether the covariance's loops run in their AVX build (x86-64 CPUs that have it; the
/// answer is detected once and cached). The two builds compute the same numbers bit for bit:
/// AVX only executes four of the same element-wise IEEE multiplications and additions at once
/// where SSE2 executes two, in the same order, and nothing is fused (no FMA), so a log recorded
/// on one machine replays identically on another.
#[cfg(target_arch = "x86_64")]
#[inline]
fn wide_vectors() -> bool {
    std::arch::is_x86_feature_detected!("avx")
}

/// The swing states `[ψ, ψ̇, φ, φ̇]` in the order of the swing-jump detector.
const SWING: [usize; 4] = [idx::PSI, idx::PSI_RATE, idx::PHI, idx::PHI_RATE];

/// The swing-jump detector's accumulators (see [`Estimator::jump_check`]), for an unknown error
/// `δ` of the swing states [`SWING`] at the time `t_ns`: `b = Σ w Gᵀ ν / S` and `M = Σ w Gᵀ G / S`
/// over the applied samples, `G` the row a swing error at `t_ns` gives the sample's innovation
/// (the cable's tension Jacobian times the free pendulums' transition from `t_ns` back to the
/// sample), `w` the exponential window.
#[derive(Debug, Clone, Copy)]
struct JumpState {
    t_ns: u64,
    /// When the accumulators started afresh (ns).
    since_ns: u64,
    b: [f64; 4],
    m: [[f64; 4]; 4],
}

impl JumpState {
    /// Empty accumulators from `t_ns` on.
    fn fresh(t_ns: u64) -> Self {
        Self { t_ns, since_ns: t_ns, b: [0.0; 4], m: [[0.0; 4]; 4] }
    }
}

/// The model's gradients of the last Jacobian evaluation (see [`JACOBIAN_HOLD_STEPS`]).
#[derive(Debug, Clone, Copy)]
struct JacobianCache {
    /// `ψ̈`, `φ̈` with respect to [`GRAD_STATES`].
    swing_acc: [[f64; NGRAD]; 2],
    /// Each configured cell's cable tension with respect to [`GRAD_STATES`].
    cells: [[f64; NGRAD]; MAX_CELLS],
    /// Prediction steps until the next evaluation (0: the next step evaluates it).
    steps_left: u32,
}

impl JacobianCache {
    /// Empty: the next prediction step evaluates the Jacobian.
    const STALE: Self = Self { swing_acc: [[0.0; NGRAD]; 2], cells: [[0.0; NGRAD]; MAX_CELLS], steps_left: 0 };
}

#[derive(Debug, Clone, Copy)]
struct Snapshot {
    t_ns: u64,
    x: StateVec,
    p: CovMat,
    cells: [CellState; MAX_CELLS],
    last_cmd: Command,
    last_counts: [i64; 2],
    ring_var: [f64; 2],
    jump: JumpState,
    jac: JacobianCache,
    /// The index of the period that ended at `t_ns` (0: the start).
    period: u64,
}

/// The inputs of the period that ended at `t_ns`.
#[derive(Debug, Clone, Copy)]
struct PeriodInputs {
    t_ns: u64,
    cmd: Command,
    counts: [i64; 2],
}

#[derive(Debug, Clone, Copy, Default)]
struct Sample {
    t_ns: u64,
    cell: usize,
    value_n: f64,
}

/// One non-zero row of the dynamics' Jacobian: a drum's tracking law (its three entries in
/// the order the sums take them) or a gradient of the model (its non-zero entries in column
/// order; the states it leaves out have zero derivatives).
#[derive(Clone, Copy)]
enum JacRow<'a> {
    Drum(usize, [(usize, f64); 3]),
    Grad(usize, &'a [f64; NGRAD]),
}

impl JacRow<'_> {
    fn index(&self) -> usize {
        match *self {
            JacRow::Drum(r, _) | JacRow::Grad(r, _) => r,
        }
    }

    /// Calls `f(column, value)` for the non-zero entries, in order.
    #[inline(always)]
    fn for_each(&self, mut f: impl FnMut(usize, f64)) {
        match self {
            JacRow::Drum(_, e) => {
                for &(c, v) in e {
                    if v != 0.0 {
                        f(c, v);
                    }
                }
            }
            JacRow::Grad(_, g) => {
                for (&c, &v) in GRAD_STATES.iter().zip(g.iter()) {
                    if v != 0.0 {
                        f(c, v);
                    }
                }
            }
        }
    }

    /// `Σ (h·v) M[:, c]` over the entries `(c, v)` in order, from zero, of the columns `cols`
    /// of a matrix `M` (column-major).
    #[inline(always)]
    fn combine_columns(&self, h: f64, cols: &[[f64; N]; N]) -> [f64; N] {
        let mut acc = [0.0f64; N];
        self.for_each(|c, v| {
            let s = h * v;
            for (a, m) in acc.iter_mut().zip(&cols[c]) {
                *a += s * m;
            }
        });
        acc
    }

    /// `Σ (h·v) M[c, :]` over the entries `(c, v)` in order, from zero (the rows of `M`).
    #[inline(always)]
    fn combine_rows(&self, h: f64, cols: &[[f64; N]; N]) -> [f64; N] {
        let mut acc = [0.0f64; N];
        self.for_each(|c, v| {
            let s = h * v;
            for (a, col) in acc.iter_mut().zip(cols) {
                *a += s * col[c];
            }
        });
        acc
    }
}

/// Per-axis step-loss bookkeeping.
#[derive(Debug, Clone, Copy, Default)]
struct SlipState {
    suspected: bool,
    suspected_since_ns: u64,
    /// The last suspicion ended unresolved ([`Flags::step_loss_unresolved`]).
    unresolved: bool,
    /// The last suspicion raised on this axis (ns), for the cross-axis attribution.
    last_suspicion_ns: Option<u64>,
    /// Offset in whole cycles after the last snap.
    cycles: i64,
}

/// The state estimator. See the module documentation.
#[derive(Debug, Clone)]
pub struct Estimator {
    phys: Physics,
    x: StateVec,
    p: CovMat,
    t_ns: u64,
    started: bool,
    last_cmd: Command,
    last_counts: [i64; 2],
    cells: [CellState; MAX_CELLS],
    cell_cfg: [Option<crate::model::LoadCellSpec>; MAX_CELLS],
    history: Box<[Snapshot]>,
    hist_len: usize,
    hist_head: usize,
    inputs: Box<[PeriodInputs]>,
    in_len: usize,
    in_head: usize,
    /// The index the next period pushed to the history gets.
    period: u64,
    /// A snapshot every this many periods ([`SNAPSHOT_EVERY`]; tests compare others).
    snapshot_every: usize,
    events: [Sample; EVENT_LOG],
    ev_len: usize,
    ev_head: usize,
    pending: [Sample; PENDING],
    pend_len: usize,
    slip: [SlipState; 2],
    counters: Counters,
    flags: Flags,
    replaying: bool,
    /// Cycle size per axis (rad).
    cycle_rad: [f64; 2],
    /// The commanded rate above which the step-loss detector watches each axis (rad/s,
    /// [`EstimatorParams::slip_watch_rate_rad_s`]).
    slip_watch_rad_s: [f64; 2],
    /// No disturbance inflation before this time (ns).
    disturbance_until_ns: u64,
    /// Variance of the unmodelled in-plane ringing per axis (N²).
    ring_var: [f64; 2],
    /// Last innovation and its variance per cell `(ν (N), S (N²), predicted (N))`.
    last_innovation: [(f64, f64, f64); MAX_CELLS],
    /// The swing-jump detector.
    jump: JumpState,
    /// The Jacobian the prediction steps use (part of the state a rollback restores, so that a
    /// replayed period evaluates it at the same steps as the first pass).
    jac: JacobianCache,
    /// `p` equals its transpose bit for bit (as after [`Self::housekeeping`]): a row may then be
    /// read as the column it equals, in storage order.
    p_symmetric: bool,
}

/// The covariance a filter starts with: the counts' and the offsets' σ, the drums' rates nearly
/// known (a start at rest, or the commanded rates of one in motion), the swings of
/// [`crate::model::Tuning::initial_swing_sigma_rad`] at rest or of
/// [`crate::model::Tuning::restart_swing_sigma_rad`] in motion (the rates that times each mode's
/// ω), the mass of [`crate::model::Tuning::initial_mass_sigma_rel`].
fn initial_covariance(phys: &Physics, in_motion: bool) -> CovMat {
    let p = &phys.p;
    let t = p.tuning;
    let om = phys.swing_omega_rad_s();
    let mut cov = CovMat::zeros();
    for a in 0..2 {
        let [ia, iv, io, is, isr] = idx::AXIS[a];
        let step = p.rad_per_step[a];
        cov[(ia, ia)] = (t.count_sigma_steps * step).powi(2);
        cov[(iv, iv)] = 1e-4;
        cov[(io, io)] = (t.initial_offset_sigma_steps * step).powi(2);
        if in_motion {
            cov[(is, is)] = t.restart_swing_sigma_rad.powi(2);
            cov[(isr, isr)] = (t.restart_swing_sigma_rad * om[a]).powi(2);
        } else {
            cov[(is, is)] = t.initial_swing_sigma_rad.powi(2);
            cov[(isr, isr)] = t.initial_swing_rate_sigma_rad_s.powi(2);
        }
    }
    cov[(idx::MASS, idx::MASS)] = (t.initial_mass_sigma_rel * p.load_mass_kg).powi(2);
    cov
}

impl Estimator {
    /// A filter for `params`, starting at `t0_ns` with the step counts `counts` and the drum at
    /// rest there (offsets zero: the axes are homed), the swing unknown (zero mean, the initial
    /// covariance of the tuning), the load mass the configured one (with its initial uncertainty).
    pub fn new(params: EstimatorParams, t0_ns: u64, counts: [i64; 2]) -> Result<Self, ParamError> {
        Self::new_with(params, t0_ns, counts, None)
    }

    /// A filter started while the crane may be moving (a restarted estimator process): as
    /// [`Self::new`] if `cmd` is at rest; else the drums at the commanded rates and the swings
    /// unknown ([`crate::model::Tuning::restart_swing_sigma_rad`], the rates that times each
    /// mode's ω), which the tensions then resolve ([`Flags::swing_unresolved`] until they have).
    pub fn new_in_motion(
        params: EstimatorParams,
        t0_ns: u64,
        counts: [i64; 2],
        cmd: Command,
    ) -> Result<Self, ParamError> {
        let moving = cmd.rate_rad_s.iter().chain(&cmd.accel_rad_s2).any(|v| *v != 0.0);
        Self::new_with(params, t0_ns, counts, moving.then_some(cmd))
    }

    fn new_with(
        params: EstimatorParams,
        t0_ns: u64,
        counts: [i64; 2],
        motion: Option<Command>,
    ) -> Result<Self, ParamError> {
        let phys = Physics::new(params)?;
        let p = &phys.p;
        let mut x = StateVec::zeros();
        let alpha = [counts[0] as f64 * p.rad_per_step[0], counts[1] as f64 * p.rad_per_step[1]];
        x[idx::ALPHA_X] = alpha[0];
        x[idx::ALPHA_Y] = alpha[1];
        x[idx::MASS] = p.load_mass_kg;
        let motion = motion.filter(|c| c.is_plausible());
        let cov = initial_covariance(&phys, motion.is_some());
        if let Some(c) = motion {
            for a in 0..2 {
                x[idx::AXIS[a][1]] = c.rate_rad_s[a];
            }
        }
        let mut cell_cfg = [None; MAX_CELLS];
        let mut cells = [CellState {
            active: false,
            window_start_ns: None,
            last_sample_ns: None,
            gated_run: 0,
            nis_recent: 0.0,
            nis_long: 0.0,
            slip_run: 0,
            slip_candidate_ns: None,
        }; MAX_CELLS];
        for (i, c) in p.cells.iter().enumerate().take(MAX_CELLS) {
            cell_cfg[i] = Some(*c);
            cells[i].active = true;
        }
        let cmd = motion.unwrap_or(Command::hold(alpha));
        let snap = Snapshot {
            t_ns: t0_ns,
            x,
            p: cov,
            cells,
            last_cmd: cmd,
            last_counts: counts,
            ring_var: [0.0; 2],
            jump: JumpState::fresh(t0_ns),
            jac: JacobianCache::STALE,
            period: 0,
        };
        let cycle_rad =
            [p.rad_per_step[0] * f64::from(p.steps_per_cycle[0]), p.rad_per_step[1] * f64::from(p.steps_per_cycle[1])];
        let slip_watch_rad_s = p.slip_watch_rate_rad_s();
        let mut e = Self {
            phys,
            x,
            p: cov,
            t_ns: t0_ns,
            started: true,
            last_cmd: cmd,
            last_counts: counts,
            cells,
            cell_cfg,
            // The snapshots reach `HISTORY` periods back, the inputs back to the oldest snapshot.
            history: vec![snap; HISTORY / SNAPSHOT_EVERY + 1].into_boxed_slice(),
            hist_len: 0,
            hist_head: 0,
            inputs: vec![PeriodInputs { t_ns: t0_ns, cmd, counts }; HISTORY + SNAPSHOT_EVERY].into_boxed_slice(),
            in_len: 0,
            in_head: 0,
            period: 0,
            snapshot_every: SNAPSHOT_EVERY,
            events: [Sample::default(); EVENT_LOG],
            ev_len: 0,
            ev_head: 0,
            pending: [Sample::default(); PENDING],
            pend_len: 0,
            slip: [SlipState::default(); 2],
            counters: Counters::default(),
            flags: Flags::default(),
            replaying: false,
            cycle_rad,
            slip_watch_rad_s,
            last_innovation: [(0.0, 0.0, 0.0); MAX_CELLS],
            jump: JumpState::fresh(t0_ns),
            jac: JacobianCache::STALE,
            ring_var: [0.0; 2],
            disturbance_until_ns: 0,
            p_symmetric: true,
        };
        e.push_history(cmd, counts);
        Ok(e)
    }

    /// The same filter keeping a snapshot every `k` periods (at most [`SNAPSHOT_EVERY`]), for
    /// tests that compare spacings.
    #[cfg(test)]
    fn with_snapshot_every(mut self, k: usize) -> Self {
        assert!((1..=SNAPSHOT_EVERY).contains(&k) && self.period == 1);
        self.history = vec![self.history[0]; HISTORY / k + 1].into_boxed_slice();
        self.inputs = vec![self.inputs[0]; HISTORY + k].into_boxed_slice();
        self.snapshot_every = k;
        self
    }

    /// The model the filter runs on.
    pub fn physics(&self) -> &Physics {
        &self.phys
    }

    /// The state vector (see [`crate::model::idx`]).
    pub fn state(&self) -> &StateVec {
        &self.x
    }

    /// The covariance.
    pub fn covariance(&self) -> &CovMat {
        &self.p
    }

    /// The filter's time (ns).
    pub fn time_ns(&self) -> u64 {
        self.t_ns
    }

    /// The last tension innovation of cell `c`: `(ν, S, predicted)` (N, N², N).
    pub fn last_innovation(&self, c: usize) -> (f64, f64, f64) {
        self.last_innovation.get(c).copied().unwrap_or((0.0, 0.0, 0.0))
    }

    /// Counters of what was processed and rejected.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// One control period ending at `t_ns`: the step counts `[x, y]` at its end and the commanded
    /// trajectory there. Samples queued for times within the period are applied at their times.
    /// A period longer than [`MAX_GAP_S`] is not integrated: the filter starts again at its end
    /// (`restart_after_gap`, counted in [`Counters::gap_resets`]) and the swing is unresolved.
    pub fn step(&mut self, t_ns: u64, counts: [i64; 2], cmd: Command) -> Result<(), StepRejection> {
        let rej = |s: &mut Self, r| {
            s.counters.steps_rejected += 1;
            Err(r)
        };
        if !self.started || t_ns <= self.t_ns {
            return rej(self, StepRejection::TimeNotIncreasing);
        }
        let dt = (t_ns - self.t_ns) as f64 * 1e-9;
        if !cmd.is_plausible() {
            return rej(self, StepRejection::BadCommand);
        }
        for a in 0..2 {
            let jump = counts[a].abs_diff(self.last_counts[a]) as f64 * self.phys.p.rad_per_step[a];
            if jump.is_nan() || jump > 200.0 * dt + 1.0 {
                return rej(self, StepRejection::BadCounts);
            }
        }
        if dt > MAX_GAP_S {
            // Not integrated (what happened in the gap is not known), nor refused: a refusal
            // left the filter's time before the gap, so every later step was a gap too and the
            // estimator published nothing again (a HAL stopped for 2.5 s; tester).
            self.restart_after_gap(t_ns, counts, cmd);
            return Ok(());
        }
        self.run_period(t_ns, counts, cmd);
        self.push_history(cmd, counts);
        Ok(())
    }

    /// A load-cell sample of cell `cell` (index into the configured cells) with timestamp `t_ns`
    /// (the end of its averaging window) and value `value_n` (N).
    pub fn tension(&mut self, t_ns: u64, cell: usize, value_n: f64) -> SampleOutcome {
        let ok_cell = cell < MAX_CELLS && self.cells[cell].active;
        let max_n = 1e5;
        if !ok_cell || !value_n.is_finite() || value_n.abs() > max_n {
            self.counters.samples_invalid += 1;
            return SampleOutcome::Invalid;
        }
        let s = Sample { t_ns, cell, value_n };
        if t_ns > self.t_ns {
            return self.enqueue(s);
        }
        // Late: roll back to the newest snapshot before t_ns.
        let oldest = if self.hist_len == 0 { self.t_ns } else { self.hist_at(self.hist_len - 1).t_ns };
        if t_ns < oldest || self.in_len < 2 {
            self.counters.samples_too_old += 1;
            return SampleOutcome::TooOld;
        }
        // Find the newest snapshot with time < t_ns (the start of the period containing it).
        let mut back = 0;
        while back + 1 < self.hist_len && self.hist_at(back).t_ns >= t_ns {
            back += 1;
        }
        self.counters.rollbacks += 1;
        // Re-queue the applied samples newer than the restore point, then this one.
        let restore_t = self.hist_at(back).t_ns;
        let mut i = 0;
        while i < self.ev_len {
            let e = self.ev_at(i);
            if e.t_ns > restore_t {
                let _ = self.enqueue(e);
            }
            i += 1;
        }
        self.drop_events_after(restore_t);
        let _ = self.enqueue(s);
        // Restore and replay the periods after it.
        let snap = *self.hist_at(back);
        let mut newer = 0;
        while newer < self.in_len && self.in_at(newer).t_ns > restore_t {
            newer += 1;
        }
        let replay: [Option<PeriodInputs>; HISTORY + SNAPSHOT_EVERY] =
            std::array::from_fn(|k| (k < newer).then(|| *self.in_at(newer - 1 - k)));
        // Drop the replayed periods and the snapshots after them; the replay pushes them again.
        let (snapshots, inputs) = (self.history.len(), self.inputs.len());
        self.hist_head = (self.hist_head + snapshots - back) % snapshots;
        self.hist_len -= back;
        self.in_head = (self.in_head + inputs - newer) % inputs;
        self.in_len -= newer;
        self.restore(&snap);
        self.replaying = true;
        let before = self.counters;
        for inp in replay.iter().flatten() {
            // A period that ended before the sample's time runs as it first ran: what it counts
            // is counted already.
            let counted = self.counters;
            self.run_period(inp.t_ns, inp.counts, inp.cmd);
            self.push_history(inp.cmd, inp.counts);
            if inp.t_ns < t_ns {
                self.counters = counted;
            }
        }
        self.replaying = false;
        // Report how this sample fared.
        let after = self.counters;
        if after.samples_gated > before.samples_gated {
            SampleOutcome::Gated
        } else if after.window_restarts > before.window_restarts {
            SampleOutcome::WindowRestart
        } else {
            SampleOutcome::Applied
        }
    }

    fn enqueue(&mut self, s: Sample) -> SampleOutcome {
        if self.pend_len == PENDING {
            // Full: drop the oldest pending one.
            self.counters.samples_too_old += 1;
            for i in 1..PENDING {
                self.pending[i - 1] = self.pending[i];
            }
            self.pend_len -= 1;
        }
        // Insert sorted by time.
        let mut i = self.pend_len;
        while i > 0 && self.pending[i - 1].t_ns > s.t_ns {
            self.pending[i] = self.pending[i - 1];
            i -= 1;
        }
        self.pending[i] = s;
        self.pend_len += 1;
        SampleOutcome::Queued
    }

    fn restore(&mut self, s: &Snapshot) {
        self.t_ns = s.t_ns;
        self.x = s.x;
        self.p = s.p;
        // Every snapshot holds a symmetrized covariance (pushed after housekeeping, or the first).
        self.p_symmetric = true;
        self.cells = s.cells;
        self.last_cmd = s.last_cmd;
        self.last_counts = s.last_counts;
        self.ring_var = s.ring_var;
        self.jump = s.jump;
        self.jac = s.jac;
        self.period = s.period + 1;
    }

    /// The snapshot `back` places before the newest.
    fn hist_at(&self, back: usize) -> &Snapshot {
        let n = self.history.len();
        &self.history[(self.hist_head + n - 1 - back) % n]
    }

    /// The inputs of the period `back` places before the newest.
    fn in_at(&self, back: usize) -> &PeriodInputs {
        let n = self.inputs.len();
        &self.inputs[(self.in_head + n - 1 - back) % n]
    }

    /// Records the period just run (its inputs; the whole state every [`SNAPSHOT_EVERY`]-th).
    fn push_history(&mut self, cmd: Command, counts: [i64; 2]) {
        let (snapshots, inputs) = (self.history.len(), self.inputs.len());
        self.inputs[self.in_head] = PeriodInputs { t_ns: self.t_ns, cmd, counts };
        self.in_head = (self.in_head + 1) % inputs;
        self.in_len = (self.in_len + 1).min(inputs);
        if self.period.is_multiple_of(self.snapshot_every as u64) {
            self.history[self.hist_head] = Snapshot {
                t_ns: self.t_ns,
                x: self.x,
                p: self.p,
                cells: self.cells,
                last_cmd: self.last_cmd,
                last_counts: self.last_counts,
                ring_var: self.ring_var,
                jump: self.jump,
                jac: self.jac,
                period: self.period,
            };
            self.hist_head = (self.hist_head + 1) % snapshots;
            self.hist_len = (self.hist_len + 1).min(snapshots);
        }
        self.period += 1;
    }

    fn ev_at(&self, i: usize) -> Sample {
        self.events[(self.ev_head + EVENT_LOG - self.ev_len + i) % EVENT_LOG]
    }

    fn drop_events_after(&mut self, t: u64) {
        // Events are in time order of application; keep those at or before t.
        let mut keep = 0;
        while keep < self.ev_len && self.ev_at(keep).t_ns <= t {
            keep += 1;
        }
        let drop = self.ev_len - keep;
        self.ev_head = (self.ev_head + EVENT_LOG - drop) % EVENT_LOG;
        self.ev_len = keep;
    }

    fn log_event(&mut self, s: Sample) {
        self.events[self.ev_head] = s;
        self.ev_head = (self.ev_head + 1) % EVENT_LOG;
        self.ev_len = (self.ev_len + 1).min(EVENT_LOG);
    }

    /// Runs one period to `t_ns`, applying the pending samples inside it at their times.
    fn run_period(&mut self, t_ns: u64, counts: [i64; 2], cmd: Command) {
        let t0 = self.t_ns;
        let c0 = self.last_cmd;
        let span = (t_ns - t0) as f64;
        self.command_jump(&c0, &cmd, span * 1e-9);
        let interp = |t: u64| -> Command {
            let f = (t - t0) as f64 / span;
            let mut c = cmd;
            for a in 0..2 {
                c.alpha_rad[a] = c0.alpha_rad[a] + f * (cmd.alpha_rad[a] - c0.alpha_rad[a]);
                c.rate_rad_s[a] = c0.rate_rad_s[a] + f * (cmd.rate_rad_s[a] - c0.rate_rad_s[a]);
                c.accel_rad_s2[a] = c0.accel_rad_s2[a] + f * (cmd.accel_rad_s2[a] - c0.accel_rad_s2[a]);
            }
            c
        };
        while self.pend_len > 0 && self.pending[0].t_ns <= t_ns {
            let s = self.pending[0];
            for i in 1..self.pend_len {
                self.pending[i - 1] = self.pending[i];
            }
            self.pend_len -= 1;
            if s.t_ns < self.t_ns {
                // Older than the filter after a replay that could not reach it.
                self.counters.samples_too_old += 1;
                continue;
            }
            self.predict_to(s.t_ns, &interp(s.t_ns));
            self.apply_sample(s);
        }
        self.predict_to(t_ns, &cmd);
        self.update_ringing(counts, (t_ns - t0) as f64 * 1e-9);
        self.count_update(counts, &cmd);
        self.last_cmd = cmd;
        self.last_counts = counts;
        self.counters.steps += 1;
        self.housekeeping();
    }

    /// A commanded rate that jumps between two periods (`c0` then `c1`, `dt_s` apart) by more than
    /// their accelerations explain is an impulse of the drums' acceleration (the HAL's e-stop
    /// halts the command within a period and reports rate and acceleration 0): the swing it
    /// starts is added to the swing rates at the period's start, with its uncertainty
    /// ([`crate::model::Tuning::command_jump_min_rad_s`]). The prediction alone would miss it:
    /// the pivots' acceleration there is the commanded one, which says nothing of the halt.
    fn command_jump(&mut self, c0: &Command, c1: &Command, dt_s: f64) {
        let t = self.phys.p.tuning;
        let d_rate: [f64; 2] = std::array::from_fn(|a| {
            let unexplained =
                (c1.rate_rad_s[a] - c0.rate_rad_s[a]) - 0.5 * (c1.accel_rad_s2[a] + c0.accel_rad_s2[a]) * dt_s;
            if unexplained.abs() > t.command_jump_min_rad_s {
                unexplained
            } else {
                0.0
            }
        });
        if d_rate == [0.0; 2] {
            return;
        }
        let jump = self.phys.swing_rate_jump(self.x.as_slice(), d_rate);
        for (a, dj) in jump.iter().enumerate() {
            let isr = idx::AXIS[a][4];
            self.x[isr] += dj;
            // A diagonal entry: P stays symmetric.
            self.p[(isr, isr)] += (t.command_jump_rel_sigma * dj).powi(2);
            // The halt's ringing, as the steps' (`update_ringing`), and the swing-jump test
            // starts afresh: the innovations before the halt no longer describe the swing.
            let dv_m_s = self.phys.kin[a].eval(self.x[idx::AXIS[a][0]]).d1_m_per_rad * d_rate[a];
            self.ring_var[a] += (t.command_jump_ring_n_per_m_s * dv_m_s).powi(2);
        }
        self.jump = JumpState::fresh(self.t_ns);
        self.counters.command_jumps += 1;
        // A halt at speed: the rotor overshoots the held field and may land cycles ahead (the
        // live stack's e-stop at 20 rad/s lost 24 steps, three cycles). The step-loss detector
        // does not watch an axis at rest, so the halt itself raises the suspicion, its offset
        // prior as wide as the speed makes likely; the tensions at rest resolve it.
        for a in 0..2 {
            let (before, after) = (c0.rate_rad_s[a], c1.rate_rad_s[a]);
            if d_rate[a] != 0.0 && before.abs() > t.halt_min_rate_rad_s && after.abs() < before.abs() {
                let sigma = t.halt_sigma_cycles_per_rad_s * (before - after).abs() * self.cycle_rad[a];
                if sigma > 0.0 {
                    self.suspect_step_loss(a, 0.0, sigma);
                }
            }
        }
    }

    /// Integrates from the filter's time to `t_ns` with the command `cmd`.
    fn predict_to(&mut self, t_ns: u64, cmd: &Command) {
        if t_ns <= self.t_ns {
            return;
        }
        let total = (t_ns - self.t_ns) as f64 * 1e-9;
        let n = (total / MAX_SUBSTEP_S).ceil().max(1.0) as usize;
        let h = total / n as f64;
        for _ in 0..n {
            self.predict(h, cmd);
        }
        self.t_ns = t_ns;
    }

    /// One Euler–Cromer step of `h` seconds with its exact discrete covariance propagation
    /// ([`Self::predict_body`], compiled twice: see [`wide_vectors`]).
    fn predict(&mut self, h: f64, cmd: &Command) {
        #[cfg(target_arch = "x86_64")]
        if wide_vectors() {
            // SAFETY: `wide_vectors` checked that this CPU executes AVX instructions.
            unsafe { self.predict_avx(h, cmd) };
            return;
        }
        self.predict_body(h, cmd);
    }

    /// [`Self::predict_body`] compiled for AVX.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    unsafe fn predict_avx(&mut self, h: f64, cmd: &Command) {
        self.predict_body(h, cmd);
    }

    #[inline(always)]
    fn predict_body(&mut self, h: f64, cmd: &Command) {
        let ph = &self.phys;
        // The model's values (rates of the state), and its Jacobian every JACOBIAN_HOLD_STEPS.
        let mut acc = [0.0; N];
        let (axis_acc, swing_acc, tensions) = if self.jac.steps_left == 0 {
            let e: ModelEval = ph.eval(self.x.as_slice(), cmd);
            self.jac.swing_acc = e.swing_acc.map(|d| d.g);
            for c in 0..MAX_CELLS {
                if let Some(cfg) = self.cell_cfg[c] {
                    self.jac.cells[c] = e.tensions[cfg.cable.index()].g;
                }
            }
            self.jac.steps_left = JACOBIAN_HOLD_STEPS - 1;
            e.rates()
        } else {
            self.jac.steps_left -= 1;
            ph.eval_values(self.x.as_slice(), cmd).rates()
        };
        let kp = ph.kp;
        let kd = ph.kd;
        let cache = &self.jac;
        // The sparse Jacobian A of the continuous dynamics: its rows (the velocity rows and the
        // accumulators) and, per row, its non-zero entries (column, value) in column order.
        let mut jac: [Option<JacRow<'_>>; JAC_ROWS] = [None; JAC_ROWS];
        for a in 0..2 {
            let [ia, iv, io, _, isr] = idx::AXIS[a];
            acc[iv] = axis_acc[a];
            jac[2 * a] = Some(JacRow::Drum(iv, [(ia, -kp), (io, -kp), (iv, -kd)]));
            acc[isr] = swing_acc[a];
            jac[2 * a + 1] = Some(JacRow::Grad(isr, &cache.swing_acc[a]));
        }
        // Tension integrals.
        for c in 0..MAX_CELLS {
            if let Some(cfg) = self.cell_cfg[c] {
                acc[idx::ACC0 + c] = tensions[cfg.cable.index()];
                jac[4 + c] = Some(JacRow::Grad(idx::ACC0 + c, &cache.cells[c]));
            }
        }
        // State: velocities first (v += h a), then positions with the new velocities (Euler–Cromer).
        // Discrete map: v' = v + h a(x); p' = p + h v'. Linearized: F = I + h A_v + h E (I + h A_v),
        // built as the composition of two sparse maps: G1 = I + h A_v (velocity rows), G2 = I + h E.
        let x = &mut self.x;
        for a in 0..2 {
            let [ia, iv, _, is, isr] = idx::AXIS[a];
            x[iv] += h * acc[iv];
            x[isr] += h * acc[isr];
            x[ia] += h * x[iv];
            x[is] += h * x[isr];
        }
        for c in 0..MAX_CELLS {
            x[idx::ACC0 + c] += h * acc[idx::ACC0 + c];
        }
        // P ← G1 P G1ᵀ: B = G1 P = P + (h A) P (only A's rows change), then P' = B G1ᵀ =
        // B + B (h A)ᵀ (only A's rows' columns change). Each sum runs over A's entries in order
        // from zero, and all of one product is formed before it is added.
        let symmetric = self.p_symmetric;
        self.p_symmetric = false;
        // The covariance's columns (column-major storage): `pc[j][i]` is `P[(i, j)]`.
        let pc = &mut self.p.data.0;
        let mut sums = [[0.0f64; N]; JAC_ROWS];
        for (sum, row) in sums.iter_mut().zip(&jac) {
            if let Some(row) = row {
                // Row c of a symmetric P is read as column c (the same values), in storage order.
                *sum = if symmetric { row.combine_columns(h, pc) } else { row.combine_rows(h, pc) };
            }
        }
        for (sum, row) in sums.iter().zip(&jac) {
            if let Some(row) = row {
                let r = row.index();
                for (col, sj) in pc.iter_mut().zip(sum) {
                    col[r] += sj;
                }
            }
        }
        let mut sums = [[0.0f64; N]; JAC_ROWS];
        for (sum, row) in sums.iter_mut().zip(&jac) {
            if let Some(row) = row {
                *sum = row.combine_columns(h, pc);
            }
        }
        for (sum, row) in sums.iter().zip(&jac) {
            if let Some(row) = row {
                for (pi, si) in pc[row.index()].iter_mut().zip(sum) {
                    *pi += si;
                }
            }
        }
        // G2: position rows p += h v (α += h α̇, swing += h rate), then their columns.
        for a in 0..2 {
            let [ia, iv, _, is, isr] = idx::AXIS[a];
            for (pi, vi) in [(ia, iv), (is, isr)] {
                for col in pc.iter_mut() {
                    let add = h * col[vi];
                    col[pi] += add;
                }
                let from = pc[vi];
                for (to, f) in pc[pi].iter_mut().zip(from) {
                    *to += h * f;
                }
            }
        }
        let p = &mut self.p;
        // Process noise.
        let t = &self.phys.p.tuning;
        for a in 0..2 {
            let [_, iv, io, _, isr] = idx::AXIS[a];
            p[(iv, iv)] += t.q_drum_accel * h;
            p[(isr, isr)] += t.q_swing_accel * h;
            p[(io, io)] += t.q_offset * h;
        }
        p[(idx::MASS, idx::MASS)] += t.q_mass * h;
    }

    /// The step counts as a measurement of `α + off + τ α̇_c` (the counts are the commanded
    /// steps; the rotor trails them by the tracking lag), one scalar update per axis.
    fn count_update(&mut self, counts: [i64; 2], cmd: &Command) {
        for a in 0..2 {
            let [ia, _, io, _, _] = idx::AXIS[a];
            let step = self.phys.p.rad_per_step[a];
            let z = counts[a] as f64 * step;
            let r = (self.phys.p.tuning.count_sigma_steps * step).powi(2);
            let lead = self.phys.p.tuning.tracking_lag_s * cmd.rate_rad_s[a];
            let nu = z - self.x[ia] - self.x[io] - lead;
            let cols = &self.p.data.0;
            let ph: [f64; N] = std::array::from_fn(|i| cols[ia][i] + cols[io][i]);
            let s = ph[ia] + ph[io] + r;
            self.scalar_update(&ph, s, nu);
        }
    }

    /// `x += K ν`, `P −= K (PH)ᵀ` with `K = PH / S` ([`Self::scalar_update_body`], compiled
    /// twice: see [`wide_vectors`]).
    fn scalar_update(&mut self, ph: &[f64; N], s: f64, nu: f64) {
        #[cfg(target_arch = "x86_64")]
        if wide_vectors() {
            // SAFETY: `wide_vectors` checked that this CPU executes AVX instructions.
            unsafe { self.scalar_update_avx(ph, s, nu) };
            return;
        }
        self.scalar_update_body(ph, s, nu);
    }

    /// [`Self::scalar_update_body`] compiled for AVX.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    unsafe fn scalar_update_avx(&mut self, ph: &[f64; N], s: f64, nu: f64) {
        self.scalar_update_body(ph, s, nu);
    }

    #[inline(always)]
    fn scalar_update_body(&mut self, ph: &[f64; N], s: f64, nu: f64) {
        if !(s > 0.0 && s.is_finite() && nu.is_finite()) {
            return;
        }
        let inv = 1.0 / s;
        self.p_symmetric = false;
        for i in 0..N {
            self.x[i] += ph[i] * inv * nu;
        }
        let k: [f64; N] = std::array::from_fn(|i| ph[i] * inv);
        // Column by column (the storage order); each element as `p_ij −= k_i · ph_j`.
        for (col, &phj) in self.p.data.0.iter_mut().zip(ph) {
            for (pij, &ki) in col.iter_mut().zip(&k) {
                *pij -= ki * phj;
            }
        }
    }

    /// Applies one tension sample at the filter's present time (= its timestamp).
    fn apply_sample(&mut self, s: Sample) {
        let c = s.cell;
        let Some(cfg) = self.cell_cfg[c] else {
            return;
        };
        self.log_event(s);
        let ia = idx::ACC0 + c;
        let start = self.cells[c].window_start_ns;
        let restart = |e: &mut Self| {
            e.cells[c].window_start_ns = Some(s.t_ns);
            e.x[ia] = 0.0;
            for j in 0..N {
                e.p[(ia, j)] = 0.0;
                e.p[(j, ia)] = 0.0;
            }
        };
        let Some(t0) = start else {
            restart(self);
            self.cells[c].last_sample_ns = Some(s.t_ns);
            return;
        };
        let dur = s.t_ns.saturating_sub(t0) as f64 * 1e-9;
        if !(dur > 0.5 * cfg.window_s && dur < 1.5 * cfg.window_s) {
            self.counters.window_restarts += 1;
            restart(self);
            self.cells[c].last_sample_ns = Some(s.t_ns);
            return;
        }
        let inv = 1.0 / dur;
        let pred = self.x[ia] * inv;
        let nu = s.value_n - pred;
        let r = cfg.noise_sigma_n.powi(2) + self.model_var(c, &self.last_cmd);
        let t = self.phys.p.tuning;
        let sv = self.p[(ia, ia)] * inv * inv + r;
        let nis = nu * nu / sv;
        self.last_innovation[c] = (nu, sv, pred);
        self.cells[c].last_sample_ns = Some(s.t_ns);
        self.cells[c].nis_recent = 0.6 * self.cells[c].nis_recent + nis;
        // Each term capped: one spike (an outlier) cannot pass the disturbance threshold alone, a
        // push's run of large innovations does within a few samples.
        self.cells[c].nis_long = 0.9 * self.cells[c].nis_long + nis.min(t.disturbance_nis_cap);
        self.step_loss_check(c, nu, sv);
        self.disturbance_check(c, s.t_ns);
        // The covariance may have been re-opened: the innovation's variance from the present one.
        let mut ph = [0.0; N];
        for (i, v) in ph.iter_mut().enumerate() {
            *v = self.p[(i, ia)] * inv;
        }
        let sv = ph[ia] * inv + r;
        let nis = nu * nu / sv;
        let gate = t.gate_sigma;
        let recent_slip =
            self.slip.iter().any(|sl| sl.suspected && self.t_ns.saturating_sub(sl.suspected_since_ns) < 500_000_000);
        let outside = nis > gate * gate;
        let jump_ok = nis <= t.jump_sample_sigma.powi(2);
        if !jump_ok {
            // Whatever made it (an outlier, a push's force, the first steps of a move) is not a
            // swing error's small coherent signature: the swing-jump test starts afresh after it.
            self.jump = JumpState::fresh(s.t_ns);
        }
        if outside && (self.cells[c].gated_run < 5 || recent_slip) {
            self.cells[c].gated_run += 1;
            self.counters.samples_gated += 1;
            restart(self);
            return;
        }
        self.cells[c].gated_run = 0;
        self.scalar_update(&ph, sv, nu);
        self.counters.samples_applied += 1;
        if jump_ok {
            self.jump_check(c, nu, sv, s.t_ns);
        }
        restart(self);
    }

    /// The swing-jump test: a generalized likelihood ratio test for an error `δ` of the swing
    /// states [`SWING`] that the filter does not know of (a push changes the swing rates within
    /// a tenth of a second, far faster than the swing process noise lets the filter follow).
    /// Such an error leaves a coherent signature in the innovations, `ν_k ≈ h_k Φ(t_k − t) δ`
    /// (`h_k` the cable's tension Jacobian on the swings, `Φ` the free pendulums' transition),
    /// which the accumulators [`JumpState`] collect, carried to the present time, over an
    /// exponential window of [`crate::model::Tuning::jump_window_s`]. With the prior
    /// `Λ₀ = diag(1/σ₀²)` of a jump's size ([`crate::model::Tuning::jump_swing_sigma_rad`] and
    /// its rate), `δ̂ = (M + Λ₀)⁻¹ b` is the jump's
    /// estimate and `bᵀ δ̂` the test statistic (on white innovations at most χ²(4) on average,
    /// the window's weights making it conservative). Above
    /// [`crate::model::Tuning::jump_threshold`] the jump is applied to the state, its uncertainty
    /// `(M + Λ₀)⁻¹` added to the swing covariance, and the accumulators restart.
    fn jump_check(&mut self, c: usize, nu: f64, s_var: f64, t_ns: u64) {
        if !(s_var > 0.0 && s_var.is_finite() && nu.is_finite()) {
            return;
        }
        let t = self.phys.p.tuning;
        let dt = t_ns.saturating_sub(self.jump.t_ns) as f64 * 1e-9;
        // Carry the accumulators to t_ns: rows G Φ(−dt) (a swing error at t_ns was Φ(−dt) δ at
        // the accumulators' time), with the window's decay.
        let z = self.phys.p.swing_damping_ratio;
        let om = self.phys.swing_omega_rad_s();
        let back = [oscillator_transition(om[0], z, -dt), oscillator_transition(om[1], z, -dt)];
        let w = (-dt / t.jump_window_s).exp();
        let jb = self.jump;
        // b ← w Gᵀ b, M ← w Gᵀ M G, with G = diag(Φ_f(−dt), Φ_l(−dt)) block-diagonal: entry
        // (k, j) is non-zero only within a mode's 2×2 block (`k / 2 == j / 2`).
        let g = |k: usize, j: usize| back[j / 2][k % 2][j % 2];
        let blk = |j: usize| 2 * (j / 2);
        let mut b = [0.0; 4];
        let mut mg = [[0.0; 4]; 4];
        for i in 0..4 {
            let bi = blk(i);
            b[i] = w * (g(bi, i) * jb.b[bi] + g(bi + 1, i) * jb.b[bi + 1]);
            for j in 0..4 {
                let bj = blk(j);
                mg[i][j] = jb.m[i][bj] * g(bj, j) + jb.m[i][bj + 1] * g(bj + 1, j);
            }
        }
        let mut m = [[0.0; 4]; 4];
        for i in 0..4 {
            let bi = blk(i);
            for j in 0..4 {
                m[i][j] = w * (g(bi, i) * mg[bi][j] + g(bi + 1, i) * mg[bi + 1][j]);
            }
        }
        // The cell's tension with respect to the swing states, from the Jacobian the last
        // prediction step used (N/rad, N·s/rad).
        let h = SWING.map(|i| grad_entry(&self.jac.cells[c], i));
        for i in 0..4 {
            b[i] += h[i] * nu / s_var;
            for j in 0..4 {
                m[i][j] += h[i] * h[j] / s_var;
            }
        }
        self.jump = JumpState { b, m, t_ns, ..self.jump };
        if (t_ns.saturating_sub(self.jump.since_ns) as f64) < t.jump_min_age_s * 1e9 {
            return;
        }
        let prior = t.jump_prior();
        let reg = nalgebra::Matrix4::from_fn(|i, j| m[i][j] + if i == j { prior[i].powi(-2) } else { 0.0 });
        let Some(ch) = reg.cholesky() else {
            return;
        };
        let bv = nalgebra::Vector4::from(b);
        let d = ch.solve(&bv);
        let stat = bv.dot(&d);
        if stat.is_nan() || stat <= t.jump_threshold {
            return;
        }
        let cov = ch.inverse();
        self.p_symmetric = false;
        for i in 0..4 {
            self.x[SWING[i]] += d[i];
            for j in 0..4 {
                self.p[(SWING[i], SWING[j])] += cov[(i, j)];
            }
        }
        self.counters.swing_jumps += 1;
        self.jump = JumpState::fresh(t_ns);
    }

    /// Tension model error (N, standard deviation) at the command: the unmodelled in-plane
    /// elastic ringing grows with the drum rates and accelerations.
    fn model_var(&self, c: usize, cmd: &Command) -> f64 {
        let t = &self.phys.p.tuning;
        let own = self.cell_axis(c);
        let mut v = t.model_sigma_n.powi(2);
        for a in 0..2 {
            let coupling = if a == own { 1.0 } else { t.ring_cross_coupling };
            v += coupling * self.ring_var[a]
                + (t.model_sigma_per_accel_n * cmd.accel_rad_s2[a]).powi(2)
                + coupling * (t.model_sigma_per_rate_n * cmd.rate_rad_s[a]).powi(2);
        }
        v
    }

    /// The in-plane ringing left by the steps of the period just run (see [`crate::model::Tuning::ring_n_per_m`]
    /// and, per axis, its step mode's [`crate::model::RingScale`]).
    fn update_ringing(&mut self, counts: [i64; 2], dt_s: f64) {
        let t = &self.phys.p.tuning;
        for a in 0..2 {
            // The step mode's ringing (`RingScale`: factors 1 for half steps, the calibration).
            let scale = self.phys.p.ring_scale[a];
            let decay = (-2.0 * dt_s / (t.ring_time_s * scale.time)).exp();
            let steps = counts[a].abs_diff(self.last_counts[a]) as f64;
            let rate = steps / dt_s.max(1e-9);
            let k = self.phys.kin[a].eval(self.x[idx::AXIS[a][0]]);
            let amp = t.ring_n_per_m * scale.amplitude * k.d1_m_per_rad.abs() * self.phys.p.rad_per_step[a];
            let w = 1.0 / (1.0 + (rate / t.ring_corner_hz).powi(2));
            self.ring_var[a] = self.ring_var[a] * decay + steps * 0.5 * amp * amp * w;
        }
    }

    /// Which axis a cell watches for slips (HMCM 3 → x; HMCMs 1/2 → y).
    fn cell_axis(&self, c: usize) -> usize {
        match self.cell_cfg[c] {
            Some(cfg) if cfg.cable.module == 3 => 0,
            _ => 1,
        }
    }

    /// The step-loss detector on cell `c`'s innovation `nu` (N) of variance `s_var` (N²): see the
    /// module documentation, and [`crate::model::Tuning::slip_attribution_s`] for which axis a
    /// slip-sized innovation is attributed to.
    fn step_loss_check(&mut self, c: usize, nu: f64, s_var: f64) {
        let own = self.cell_axis(c);
        let t = self.phys.p.tuning;
        let moving = |e: &Self, a: usize| e.last_cmd.rate_rad_s[a].abs() > e.slip_watch_rad_s[a];
        let big = nu.abs() > t.slip_innovation_n || self.cells[c].nis_recent > t.slip_nis_threshold;
        self.cells[c].slip_run = if big && moving(self, own) { self.cells[c].slip_run + 1 } else { 0 };
        // A slip rings on; an outlier is one sample: a candidate is confirmed by a later sample of
        // the same cell with an innovation of at least `slip_confirm_n` within `slip_confirm_s`.
        let now = self.t_ns;
        let confirmed = match self.cells[c].slip_candidate_ns {
            Some(tc) if (now.saturating_sub(tc) as f64) <= t.slip_confirm_s * 1e9 => {
                now > tc && nu.abs() >= t.slip_confirm_n
            }
            _ => {
                self.cells[c].slip_candidate_ns = None;
                false
            }
        };
        if !confirmed {
            if self.cells[c].slip_run >= t.slip_run_samples && self.cells[c].slip_candidate_ns.is_none() {
                self.cells[c].slip_candidate_ns = Some(now);
            }
            return;
        }
        self.cells[c].slip_candidate_ns = None;
        // Attribution: the axis whose cell rings more (normalized), of the axes that move; a cell
        // counts if its last sample is recent (two of its windows).
        let mut a = own;
        let z_own = nu.abs() / s_var.max(1e-30).sqrt();
        for c2 in 0..MAX_CELLS {
            let (Some(cfg), Some(last)) = (self.cell_cfg[c2], self.cells[c2].last_sample_ns) else {
                continue;
            };
            let b = self.cell_axis(c2);
            let recent = (self.t_ns.saturating_sub(last) as f64) < 2.0 * cfg.window_s * 1e9;
            let (nu2, s2, _) = self.last_innovation[c2];
            if c2 != c && b != own && recent && moving(self, b) && nu2.abs() / s2.max(1e-30).sqrt() > z_own {
                a = b;
            }
        }
        let other = 1 - a;
        let window_ns = t.slip_attribution_s * 1e9;
        if let Some(ts) = self.slip[other].last_suspicion_ns {
            if (self.t_ns.saturating_sub(ts) as f64) < window_ns {
                // The ringing of the other axis's slip.
                return;
            }
        }
        if self.slip[a].suspected {
            return;
        }
        let rate = self.last_cmd.rate_rad_s[a];
        // Suspect a slip: `slip_mean_cycles` electrical cycles behind in the direction of motion.
        let cyc = self.cycle_rad[a];
        self.suspect_step_loss(a, rate.signum() * cyc * t.slip_mean_cycles, t.slip_sigma_cycles * cyc);
    }

    /// Raises a step-loss suspicion on axis `a`: the offset's prior is `mean_rad` (positive: the
    /// rotor behind the field in +α) with `sigma_rad`, applied along the signature of an offset
    /// (the drum angle moves with it, the swing relative to the load the other way); the
    /// tensions then resolve it, and it snaps to whole cycles ([`Self::housekeeping`]).
    fn suspect_step_loss(&mut self, a: usize, mean_rad: f64, sigma_rad: f64) {
        self.slip[a].suspected = true;
        self.slip[a].unresolved = false;
        self.slip[a].suspected_since_ns = self.t_ns;
        self.slip[a].last_suspicion_ns = Some(self.t_ns);
        self.counters.step_loss_suspicions += 1;
        let ph = &self.phys;
        let [ia, iv, io, is, _] = idx::AXIS[a];
        let k = ph.kin[a].eval(self.x[ia]);
        let (gain, ell) = if a == 0 {
            let m = self.x[idx::MASS];
            (m / (m + ph.p.frame_mass_kg), ph.ell_m[0])
        } else {
            (1.0, ph.ell_m[1])
        };
        // Signature of +1 cycle of offset (rotor one more cycle behind the field in +α).
        let mut g = [0.0; N];
        g[io] = 1.0;
        g[ia] = -1.0;
        g[is] = gain * k.d1_m_per_rad / ell;
        let _ = iv;
        for i in 0..N {
            self.x[i] += g[i] * mean_rad;
        }
        let var = sigma_rad.powi(2);
        self.p_symmetric = false;
        for i in 0..N {
            for j in 0..N {
                self.p[(i, j)] += var * g[i] * g[j];
            }
        }
    }

    /// A disturbance (a push) shows as innovations persistently larger than their variance: the
    /// decaying sum of NIS passes its threshold. The swing the cell sees then gets its initial
    /// uncertainty back (scaled by [`crate::model::Tuning::disturbance_reopen_rel`], at most every
    /// [`crate::model::Tuning::disturbance_holdoff_s`]), so the filter re-acquires it from the tensions.
    fn disturbance_check(&mut self, c: usize, t_ns: u64) {
        let t = self.phys.p.tuning;
        // While the drums step, the ringing (colored, only roughly modelled) dominates: only a
        // larger excess counts then ([`crate::model::Tuning::disturbance_ringing_factor`]).
        let ringing = self.ring_var[0] + self.ring_var[1] > (2.0 * t.model_sigma_n).powi(2);
        let thresh = if ringing {
            t.disturbance_ringing_factor * t.disturbance_nis_threshold
        } else {
            t.disturbance_nis_threshold
        };
        if self.cells[c].nis_long < thresh || t_ns < self.disturbance_until_ns {
            return;
        }
        self.disturbance_until_ns = t_ns.saturating_add((t.disturbance_holdoff_s * 1e9) as u64);
        self.counters.disturbances += 1;
        let module = self.cell_cfg[c].map_or(0, |cfg| cfg.cable.module);
        // HMCM 1/2 cells see both swings; HMCM 3 cells the frame's.
        let swings: &[usize] = if module == 3 { &[0] } else { &[0, 1] };
        for &a in swings {
            let [_, _, _, is, isr] = idx::AXIS[a];
            self.p[(is, is)] += (t.disturbance_reopen_rel * t.jump_swing_sigma_rad).powi(2);
            self.p[(isr, isr)] += (t.disturbance_reopen_rel * t.jump_swing_rate_sigma_rad_s).powi(2);
        }
        self.cells[c].nis_long = 0.0;
    }

    fn housekeeping(&mut self) {
        // Cells: missing if no sample for 3 windows + 0.5 s.
        let mut any = false;
        let mut all_missing = true;
        for c in 0..MAX_CELLS {
            let Some(cfg) = self.cell_cfg[c] else {
                continue;
            };
            any = true;
            let timeout = (3.0 * cfg.window_s + 0.5) * 1e9;
            let last = self.cells[c].last_sample_ns;
            let missing = match last {
                Some(t) => (self.t_ns.saturating_sub(t)) as f64 > timeout,
                None => (self.t_ns.saturating_sub(self.history_start())) as f64 > timeout,
            };
            self.flags.cell_missing[c] = missing;
            if !missing {
                all_missing = false;
            }
            // A window running far too long: restart its integral (it can no longer be used).
            if let Some(t0) = self.cells[c].window_start_ns {
                if (self.t_ns - t0.min(self.t_ns)) as f64 * 1e-9 > 3.0 * cfg.window_s {
                    let ia = idx::ACC0 + c;
                    self.cells[c].window_start_ns = None;
                    self.x[ia] = 0.0;
                    for j in 0..N {
                        self.p[(ia, j)] = 0.0;
                        self.p[(j, ia)] = 0.0;
                    }
                }
            }
        }
        self.flags.open_loop = !any || all_missing;
        // Step loss: resolve suspicions and snap offsets to whole cycles.
        let max_ns = (self.phys.p.tuning.suspicion_max_s * 1e9) as u64;
        for a in 0..2 {
            let [ia, _, io, _, _] = idx::AXIS[a];
            let cyc = self.cycle_rad[a];
            let off = self.x[io];
            let sd = self.p[(io, io)].max(0.0).sqrt();
            let k = (off / cyc).round();
            if sd < 0.25 * cyc && (off - k * cyc).abs() < 0.3 * cyc {
                let ki = k as i64;
                if self.slip[a].suspected || self.slip[a].unresolved || ki != self.slip[a].cycles {
                    if ki != self.slip[a].cycles {
                        self.counters.step_loss_confirmed += 1;
                    }
                    self.slip[a].cycles = ki;
                    self.slip[a].suspected = false;
                    self.slip[a].unresolved = false;
                    // Snap along the offset/angle pair (counts fix α + off).
                    let d = k * cyc - off;
                    self.x[io] += d;
                    self.x[ia] -= d;
                }
            }
            if self.slip[a].suspected && self.t_ns.saturating_sub(self.slip[a].suspected_since_ns) > max_ns {
                // As resolved as the tensions can: keep their estimate and its σ.
                self.slip[a].suspected = false;
                self.slip[a].unresolved = true;
                self.counters.step_loss_unresolved += 1;
            }
            self.flags.step_loss_unresolved[a] = self.slip[a].unresolved;
            self.flags.step_loss[a] = self.slip[a].cycles != 0;
            self.flags.step_loss_suspected[a] = self.slip[a].suspected;
        }
        self.flags.out_of_range = !self.in_modelled_range();
        // Keep P symmetric and its diagonal non-negative.
        let pc = &mut self.p.data.0;
        for i in 0..N {
            for j in 0..i {
                let v = 0.5 * (pc[j][i] + pc[i][j]);
                pc[j][i] = v;
                pc[i][j] = v;
            }
            if pc[i][i].is_nan() || pc[i][i] < 0.0 {
                pc[i][i] = 0.0;
            }
        }
        self.p_symmetric = true;
        if self.diverged() {
            self.reinitialise();
        }
    }

    /// A state no crane has: non-finite, a swing past 1.2 rad or turning faster than 20 rad/s
    /// (a pendulum of the crane's lengths swings at most a few rad/s), or a non-finite variance.
    fn diverged(&self) -> bool {
        let finite = self.x.iter().all(|v| v.is_finite()) && (0..N).all(|i| self.p[(i, i)].is_finite());
        let swing = [idx::PSI, idx::PHI].iter().all(|&i| self.x[i].abs() <= 1.2)
            && [idx::PSI_RATE, idx::PHI_RATE].iter().all(|&i| self.x[i].abs() <= 20.0);
        !(finite && swing)
    }

    /// A diverged estimate (the model driven far outside what it holds: a drum angle past the
    /// modelled range after a large step loss, say) started again rather than published as NaN:
    /// the drums at their counts less the offsets (at the counts where those are not finite)
    /// and the commanded rates, the swings unknown as in a start in motion (so the estimate
    /// flags them unresolved until the tensions have them), the mass kept if finite; counted.
    fn reinitialise(&mut self) {
        self.counters.divergence_resets += 1;
        self.reset_state();
    }

    /// A step at `t_ns` more than [`MAX_GAP_S`] after the filter's time: the filter starts again
    /// there, as [`Self::reinitialise`] starts a diverged one (the drums at the new counts less
    /// the offsets and at the commanded rates, as [`Self::new_in_motion`] seeds them; the swings
    /// unknown as in a start in motion, so flagged unresolved until the tensions have them; the
    /// mass and the offsets kept), and with nothing from before the gap to roll back to: the
    /// history, the sample windows and the detectors' accumulators start afresh, and samples
    /// queued up to `t_ns` (in the gap) are dropped as too old. Counted
    /// ([`Counters::gap_resets`]); allocates nothing.
    fn restart_after_gap(&mut self, t_ns: u64, counts: [i64; 2], cmd: Command) {
        self.counters.gap_resets += 1;
        let mut kept = 0;
        for i in 0..self.pend_len {
            if self.pending[i].t_ns > t_ns {
                self.pending[kept] = self.pending[i];
                kept += 1;
            } else {
                self.counters.samples_too_old += 1;
            }
        }
        self.pend_len = kept;
        self.t_ns = t_ns;
        self.last_counts = counts;
        self.last_cmd = cmd;
        self.reset_state();
        for c in &mut self.cells {
            c.gated_run = 0;
            c.nis_recent = 0.0;
            c.nis_long = 0.0;
            c.slip_run = 0;
            c.slip_candidate_ns = None;
        }
        self.ring_var = [0.0; 2];
        self.jump = JumpState::fresh(t_ns);
        self.last_innovation = [(0.0, 0.0, 0.0); MAX_CELLS];
        self.ev_len = 0;
        self.ev_head = 0;
        self.hist_len = 0;
        self.hist_head = 0;
        self.in_len = 0;
        self.in_head = 0;
        self.period = 0;
        self.push_history(cmd, counts);
    }

    /// The state part of a re-initialisation (see [`Self::reinitialise`]), at `last_counts` and
    /// `last_cmd`.
    fn reset_state(&mut self) {
        let p = &self.phys.p;
        for a in 0..2 {
            let [ia, iv, io, is, isr] = idx::AXIS[a];
            let counted = self.last_counts[a] as f64 * p.rad_per_step[a];
            if !(self.x[io].is_finite() && self.x[ia].is_finite()) {
                self.x[io] = 0.0;
            }
            self.x[ia] = counted - self.x[io];
            self.x[iv] = if self.last_cmd.is_plausible() { self.last_cmd.rate_rad_s[a] } else { 0.0 };
            self.x[is] = 0.0;
            self.x[isr] = 0.0;
        }
        if !(self.x[idx::MASS].is_finite() && self.x[idx::MASS] > 0.0) {
            self.x[idx::MASS] = p.load_mass_kg;
        }
        for c in 0..MAX_CELLS {
            self.x[idx::ACC0 + c] = 0.0;
            self.cells[c].window_start_ns = None;
        }
        self.p = initial_covariance(&self.phys, true);
        self.p_symmetric = true;
        self.jac = JacobianCache::STALE;
        self.flags.out_of_range = !self.in_modelled_range();
    }

    /// Both drum angles inside the kinematics tables.
    fn in_modelled_range(&self) -> bool {
        self.phys.kin[0].contains(self.x[idx::ALPHA_X]) && self.phys.kin[1].contains(self.x[idx::ALPHA_Y])
    }

    fn history_start(&self) -> u64 {
        if self.in_len == 0 {
            self.t_ns
        } else {
            self.in_at(self.in_len.min(HISTORY) - 1).t_ns
        }
    }

    /// The present estimate.
    pub fn estimate(&self) -> StateEstimate {
        self.estimate_inputs().estimate(&self.phys)
    }

    /// What [`Self::estimate`] reads of the filter, copied out: the estimate made of it later
    /// (on another thread, say, with a [`Reporter`]) has the same bits.
    pub fn estimate_inputs(&self) -> EstimateInputs {
        let block = |a: usize, b: usize| [[self.p[(a, a)], self.p[(a, b)]], [self.p[(b, a)], self.p[(b, b)]]];
        EstimateInputs {
            t_ns: self.t_ns,
            x: self.x.into(),
            p_diag: std::array::from_fn(|i| self.p[(i, i)]),
            p_pos_x: block(idx::PSI, idx::ALPHA_X),
            p_pos_y: block(idx::ALPHA_Y, idx::PHI),
            flags: Flags {
                swing_unresolved: self.p[(idx::PSI, idx::PSI)].max(self.p[(idx::PHI, idx::PHI)]).sqrt()
                    > self.phys.p.tuning.swing_unresolved_sigma_rad,
                ..self.flags
            },
        }
    }

    /// The estimate of `inputs` with this filter's model (as a [`Reporter`] of its
    /// parameters makes it).
    pub fn reporter_estimate(&self, inputs: &EstimateInputs) -> StateEstimate {
        inputs.estimate(&self.phys)
    }
}

/// The part of the filter an estimate is made of ([`Estimator::estimate_inputs`]): the state,
/// the covariance's diagonal and its blocks of the horizontal load position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateInputs {
    t_ns: u64,
    x: [f64; N],
    p_diag: [f64; N],
    /// `P` over `(ψ, α_x)`, row by row.
    p_pos_x: [[f64; 2]; 2],
    /// `P` over `(α_y, φ)`, row by row.
    p_pos_y: [[f64; 2]; 2],
    flags: Flags,
}

impl EstimateInputs {
    /// Time of the estimate (ns).
    pub fn t_ns(&self) -> u64 {
        self.t_ns
    }

    fn estimate(&self, ph: &Physics) -> StateEstimate {
        let x = &self.x;
        let m = x[idx::MASS];
        let al = [x[idx::ALPHA_X], x[idx::ALPHA_Y]];
        let rate = [x[idx::RATE_X], x[idx::RATE_Y]];
        let k = [ph.kin[0].eval(al[0]), ph.kin[1].eval(al[1])];
        let pos = ph.module_positions_with(&k, al, m);
        let [ell_f, ell_l] = ph.ell_m;
        let (psi, dpsi, phi, dphi) = (x[idx::PSI], x[idx::PSI_RATE], x[idx::PHI], x[idx::PHI_RATE]);
        let (sp, cp) = psi.sin_cos();
        let (sf, cf) = phi.sin_cos();
        let frame_pos = [ell_f * sp, pos[1], -ell_f * cp];
        let frame_vel = [ell_f * cp * dpsi, k[1].d1_m_per_rad * rate[1], ell_f * sp * dpsi];
        let load_pos = [frame_pos[0] + pos[0], frame_pos[1] + ell_l * sf, frame_pos[2] - ell_l * cf];
        let load_vel = [
            frame_vel[0] + k[0].d1_m_per_rad * rate[0],
            frame_vel[1] + ell_l * cf * dphi,
            frame_vel[2] + ell_l * sf * dphi,
        ];
        // σ of the horizontal load position: x = ℓ_f sin ψ + R_x(α_x), y = F_y(α_y) + ℓ_l sin φ.
        let jx = [ell_f * cp, k[0].d1_m_per_rad];
        let jy = [k[1].d1_m_per_rad, ell_l * cf];
        let sigma = |j: &[f64; 2], block: &[[f64; 2]; 2]| {
            let mut v = 0.0;
            for (ga, row) in j.iter().zip(block) {
                for (gb, p) in j.iter().zip(row) {
                    v += ga * gb * p;
                }
            }
            v.max(0.0).sqrt()
        };
        let p = &ph.p;
        StateEstimate {
            t_ns: self.t_ns,
            alpha_rad: al,
            alpha_rate_rad_s: rate,
            step_offset_rad: [x[idx::OFF_X], x[idx::OFF_Y]],
            step_offset_steps: [x[idx::OFF_X] / p.rad_per_step[0], x[idx::OFF_Y] / p.rad_per_step[1]],
            swing_rad: [psi, phi],
            swing_rate_rad_s: [dpsi, dphi],
            load_mass_kg: m,
            load_pos_m: load_pos,
            load_vel_m_s: load_vel,
            frame_pos_m: frame_pos,
            frame_vel_m_s: frame_vel,
            sigma: self.p_diag.map(|d| d.max(0.0).sqrt()),
            load_pos_sigma_m: [sigma(&jx, &self.p_pos_x), sigma(&jy, &self.p_pos_y)],
            flags: self.flags,
        }
    }
}

/// Makes estimates of [`EstimateInputs`] with the model of one set of parameters (a clone of
/// the filter's, so it can run on another thread).
#[derive(Debug, Clone)]
pub struct Reporter {
    phys: Physics,
}

impl Reporter {
    /// A reporter for `params` (the model a filter of them builds).
    pub fn new(params: EstimatorParams) -> Result<Self, ParamError> {
        Ok(Self { phys: Physics::new(params)? })
    }

    /// The estimate of `inputs`, as [`Estimator::estimate`] gives it.
    pub fn estimate(&self, inputs: &EstimateInputs) -> StateEstimate {
        inputs.estimate(&self.phys)
    }
}

/// The transition matrix of the damped oscillator `ẍ + 2ζω ẋ + ω² x = 0` over `t` seconds (any
/// sign; `ζ < 1`): `[x, ẋ](t) = Φ [x, ẋ](0)`.
pub fn oscillator_transition(omega: f64, zeta: f64, t: f64) -> [[f64; 2]; 2] {
    let sig = zeta * omega;
    let wd = omega * (1.0 - zeta * zeta).max(0.0).sqrt();
    let (s, c) = (wd * t).sin_cos();
    let e = (-sig * t).exp();
    let r = sig / wd;
    [[e * (c + r * s), e * s / wd], [-e * omega * omega / wd * s, e * (c - r * s)]]
}

#[cfg(test)]
mod tests {
    use super::{oscillator_transition, Estimator, GRAD_STATES, SNAPSHOT_EVERY, SWING};
    use crate::model::{EstimatorParams, LoadCellSpec};
    use cbrc_model::config::CraneConfig;
    use cbrc_model::plant::{CableId, PlantParams};

    /// A diverged estimate is started again, not published as NaN (a tester's live stack, a
    /// drum angle driven 368 steps past the modelled range: swing rates of 1e34 rad/s, then NaN
    /// positions for every later estimate): finite, the drums at their counts, the swings
    /// flagged unresolved, counted; and the filter then runs on.
    #[test]
    fn a_diverged_estimate_is_started_again() {
        use crate::model::{idx, Command};
        let params =
            EstimatorParams::from_plant(&PlantParams::from_config(&CraneConfig::prototype()).unwrap()).unwrap();
        let counts = [1000, -800];
        let mut e = Estimator::new(params, 0, counts).unwrap();
        let cmd =
            Command::hold([counts[0] as f64 * e.phys.p.rad_per_step[0], counts[1] as f64 * e.phys.p.rad_per_step[1]]);
        e.step(1_000_000, counts, cmd).unwrap();
        for (i, bad) in [(idx::PHI_RATE, 1e34), (idx::PSI, f64::NAN), (idx::ALPHA_Y, f64::INFINITY)] {
            e.x[i] = bad;
            e.housekeeping();
            let est = e.estimate();
            assert!(est.load_pos_m.iter().chain(&est.swing_rad).chain(&est.sigma).all(|v| v.is_finite()), "{est:?}");
            assert!(est.flags.swing_unresolved, "the swing is unknown again");
            assert!((est.alpha_rad[1] - counts[1] as f64 * e.phys.p.rad_per_step[1]).abs() < 1e-9);
        }
        assert_eq!(e.counters.divergence_resets, 3);
        for k in 2..2000u64 {
            e.step(k * 1_000_000, counts, cmd).unwrap();
        }
        assert!(e.estimate().load_pos_m.iter().all(|v| v.is_finite()) && e.counters.divergence_resets == 3);
    }

    /// A snapshot after every period (what the filter kept before they became sparse) and one
    /// after every `SNAPSHOT_EVERY`-th give the same estimates, sample outcomes and counters,
    /// bit for bit, through a run whose samples arrive late and out of order.
    #[test]
    fn sparse_snapshots_roll_back_to_the_same_bits() {
        use crate::eval::{run_scenario, scenario};
        let cfg = CraneConfig::prototype();
        let (_, _, rec) = run_scenario(&cfg, &scenario("late_out_of_order").unwrap(), false).unwrap();
        let params = EstimatorParams::from_plant(&PlantParams::from_config(&cfg).unwrap()).unwrap();
        let mut every = Estimator::new(params.clone(), 0, rec.start_counts).unwrap().with_snapshot_every(1);
        let mut sparse = Estimator::new(params, 0, rec.start_counts).unwrap();
        assert_eq!(sparse.snapshot_every, SNAPSHOT_EVERY);
        for (k, (t_ns, counts, cmd, samples)) in rec.periods.iter().enumerate() {
            for smp in samples {
                let a = every.tension(smp.t_ns, smp.cell, smp.value_n);
                let b = sparse.tension(smp.t_ns, smp.cell, smp.value_n);
                assert_eq!(a, b, "period {k}");
            }
            assert_eq!(every.step(*t_ns, *counts, *cmd), sparse.step(*t_ns, *counts, *cmd), "period {k}");
            let (a, b) = (every.estimate(), sparse.estimate());
            let bits = |e: &super::StateEstimate| {
                let mut v: Vec<u64> = e.sigma.iter().map(|x| x.to_bits()).collect();
                v.extend(e.load_pos_m.iter().chain(&e.swing_rad).chain(&e.alpha_rad).map(|x| x.to_bits()));
                v.push(e.load_mass_kg.to_bits());
                v
            };
            assert_eq!(bits(&a), bits(&b), "period {k}");
            assert_eq!(a, b, "period {k}");
        }
        assert_eq!(every.counters(), sparse.counters());
        let rollbacks = sparse.counters().rollbacks;
        assert!(rollbacks > 1000, "only {rollbacks} rollbacks");
    }

    /// The swing-jump accumulators recover a known swing error from the innovations it makes:
    /// noise-free innovations `ν_k = h_k · δ(t_k)` of a swing error whose value at the last
    /// sample is `δ`, propagated independently (RK4 of the damped pendulums, not the closed form
    /// transition the filter uses), give back `δ` from `M⁻¹ b` (and, shrunk by the prior, from
    /// `(M + Λ₀)⁻¹ b`), and the statistic `bᵀ (M + Λ₀)⁻¹ b` is the innovations' weighted energy.
    #[test]
    fn swing_jump_accumulators_recover_a_known_swing_error() {
        let cells = vec![
            LoadCellSpec { cable: CableId { module: 1, cable: 1 }, window_s: 0.0125, noise_sigma_n: 0.02 },
            LoadCellSpec { cable: CableId { module: 3, cable: 1 }, window_s: 0.0125, noise_sigma_n: 0.02 },
        ];
        let mut p = EstimatorParams::from_config(&CraneConfig::prototype(), cells);
        p.swing_damping_ratio = 0.05;
        p.tuning.jump_threshold = 1e12;
        let mut e = Estimator::new(p, 0, [0, 0]).unwrap();
        let om = e.phys.swing_omega_rad_s();
        let z = e.phys.p.swing_damping_ratio;
        // The error at t = 0 and its evolution (RK4, 125 steps per sample interval).
        let d0 = [0.02, -0.05, -0.03, 0.08];
        let f = |x: [f64; 4]| {
            [x[1], -2.0 * z * om[0] * x[1] - om[0] * om[0] * x[0], x[3], -2.0 * z * om[1] * x[3] - om[1] * om[1] * x[2]]
        };
        let h_cells = [[1.0, 0.02, 1.1, 0.03], [5.0, 0.05, 0.08, 0.0]];
        let s_var = 0.037f64.powi(2);
        let mut x = d0;
        let (n, step_ns) = (80usize, 6_250_000u64);
        let hh = 5e-5;
        // The innovations' energy over the same window, Σ w_k ν_k² / S.
        let decay = (-(step_ns as f64) * 1e-9 / e.phys.p.tuning.jump_window_s).exp();
        let mut energy = 0.0;
        for k in 1..=n {
            for _ in 0..(step_ns as f64 * 1e-9 / hh).round() as usize {
                let k1 = f(x);
                let k2 = f(std::array::from_fn(|i| x[i] + 0.5 * hh * k1[i]));
                let k3 = f(std::array::from_fn(|i| x[i] + 0.5 * hh * k2[i]));
                let k4 = f(std::array::from_fn(|i| x[i] + hh * k3[i]));
                x = std::array::from_fn(|i| x[i] + hh / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
            }
            let c = k % 2;
            for (k, state) in SWING.iter().enumerate() {
                let slot = GRAD_STATES.iter().position(|s| s == state).unwrap();
                e.jac.cells[c][slot] = h_cells[c][k];
            }
            let nu: f64 = (0..4).map(|i| h_cells[c][i] * x[i]).sum();
            e.jump_check(c, nu, s_var, k as u64 * step_ns);
            energy = energy * decay + nu * nu / s_var;
        }
        let t = e.phys.p.tuning;
        let prior = t.jump_prior();
        let b = nalgebra::Vector4::from(e.jump.b);
        // Least squares alone (M⁻¹ b): exact for noise-free innovations, up to the integration.
        let m_ls = nalgebra::Matrix4::from_fn(|i, j| e.jump.m[i][j]);
        let d_ls = m_ls.cholesky().unwrap().solve(&b);
        for i in 0..4 {
            assert!(
                (d_ls[i] - x[i]).abs() < 1e-6 * (1.0 + x[i].abs()),
                "LS, state {}: {} vs {}",
                SWING[i],
                d_ls[i],
                x[i]
            );
        }
        // With the prior (what the filter applies): shrunk towards zero, by less than 10 % after
        // these 0.5 s of samples.
        let m = nalgebra::Matrix4::from_fn(|i, j| e.jump.m[i][j] + if i == j { prior[i].powi(-2) } else { 0.0 });
        let d = m.cholesky().unwrap().solve(&b);
        for i in 0..4 {
            let r = d[i] / x[i];
            assert!(r > 0.9 && r < 1.0 + 1e-6, "state {}: {} vs {}", SWING[i], d[i], x[i]);
        }
        // The statistic: all of the energy for least squares (the innovations lie in the span of
        // the signatures), a little less with the prior.
        assert!((b.dot(&d_ls) / energy - 1.0).abs() < 1e-6, "{} vs {energy}", b.dot(&d_ls));
        let stat = b.dot(&d);
        assert!(stat > 0.9 * energy && stat < energy, "{stat} vs {energy}");
        assert_eq!(e.counters.swing_jumps, 0);
    }

    /// The transition against a fine RK4 integration of the oscillator, and its inverse.
    #[test]
    fn oscillator_transition_matches_integration() {
        let (w, z) = (4.43, 0.05);
        for &t in &[0.013, 0.7, 2.9] {
            let phi = oscillator_transition(w, z, t);
            for x0 in [[1.0, 0.0], [0.0, 1.0]] {
                let f = |x: [f64; 2]| [x[1], -2.0 * z * w * x[1] - w * w * x[0]];
                let n = 20000;
                let h = t / n as f64;
                let mut x = x0;
                for _ in 0..n {
                    let k1 = f(x);
                    let k2 = f([x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]]);
                    let k3 = f([x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]]);
                    let k4 = f([x[0] + h * k3[0], x[1] + h * k3[1]]);
                    for i in 0..2 {
                        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                    }
                }
                for i in 0..2 {
                    let an = phi[i][0] * x0[0] + phi[i][1] * x0[1];
                    assert!((an - x[i]).abs() < 1e-9 * (1.0 + x[i].abs()), "t {t} x0 {x0:?} row {i}: {an} vs {}", x[i]);
                }
            }
            let back = oscillator_transition(w, z, -t);
            for i in 0..2 {
                for j in 0..2 {
                    let p: f64 = (0..2).map(|k| phi[i][k] * back[k][j]).sum();
                    assert!((p - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12, "{p}");
                }
            }
        }
    }
}
