//! The estimator on message streams: the one place that turns the HAL's `hal/steps` and
//! `hal/tension` messages into filter calls and the filter's estimate into `estimator/state`.
//! The `cbrc-estimator` process and `cbrc replay` both run [`StreamEstimator`], so a replay of
//! a log reproduces the online estimates bit for bit.
//!
//! # The processing order, and why it is deterministic
//!
//! Online, tension samples and step messages reach the estimator through two subscribers, and
//! how they interleave depends on scheduling. The filter's result depends on the order of its
//! calls, so the order is fixed here by the messages' contents, not by their arrival:
//!
//! - the HAL publishes a cycle's tension samples *before* that cycle's step message, both
//!   stamped with the cycle's time `t_ns`;
//! - [`StreamEstimator::on_tension`] only queues a sample (in publish order);
//! - [`StreamEstimator::on_steps`] for the cycle at `t_k` first applies, in publish order, the
//!   queued samples with `t_ns ≤ t_k` — exactly those the HAL published before this step
//!   message, which the subscriber therefore already delivered — and then the step update.
//!
//! A sample of a later cycle that was already received stays queued for its own cycle. A
//! replay that feeds each topic in its recorded order (and each step message after the
//! samples stamped up to its time) makes the same calls in the same order.
//!
//! The filter starts at the first step message (and restarts when the HAL's sequence numbers
//! restart: a new HAL; after a step message more than [`crate::filter::MAX_GAP_S`] after the
//! last, a stalled HAL, the filter itself starts again in place, counted in
//! [`StreamCounters::gap_resets`]: online and in replay alike); samples stamped up to that time are dropped, because whether they were
//! delivered depends on when the subscription began. Every sample stamped after the start must
//! reach the process, so it subscribes `hal/tension` before `hal/steps`, both without the
//! services' history (`cbrc_ipc::live_subscriber`): an iceoryx2 publisher delivers to the
//! subscribers that exist when it sends, so every step message received, and every sample
//! stamped after it, was sent after the tension subscriber existed.
//!
//! # Which cell a sample belongs to
//!
//! A sample is the filter's by its cable (`cable_code`, `10 × module + cable`), never by its
//! `cell_index`: the HAL numbers its load cells in its own configuration's order, which need
//! not be the estimator's (a replay with `--estimator-config`). A sample of a cable the
//! estimator has no cell for is not fed to the filter; it is counted
//! ([`StreamCounters::samples_unknown_cable`]) and, like the samples the filter rejects, in the
//! published state's `outliers`.
//!
//! Nothing here allocates after [`StreamEstimator::new`] except the filter's own start
//! ([`crate::filter::Estimator::new`], once per start).

use cbrc_shm_schema::{EstimatorState, HalSteps, HalTension, ESTIMATOR_STATES};

use crate::filter::{EstimateInputs, Estimator, Reporter, StateEstimate};
use crate::model::{Command, EstimatorParams, ParamError};
use cbrc_model::plant::CableId;

/// Tension samples held for a later cycle before the oldest is applied early (and counted):
/// as many as the `hal/tension` subscriber buffers, so an estimator that fell behind (a
/// backlog of step messages) still applies every sample in its own cycle.
pub const PENDING_SAMPLES: usize = 1024;

/// Cable codes the lookup from cable to cell covers: `0..CABLE_CODES` (the largest real code is
/// 32, HMCM 3 cable 2).
const CABLE_CODES: usize = 33;

/// The `hal/tension` cable code of a cable: `10 × module + cable` (e.g. 31 = HMCM 3 cable 1).
pub fn cable_code(cable: CableId) -> u64 {
    cbrc_shm_schema::cable_code(cable.module, cable.cable)
}

/// The cable of a `hal/tension` cable code, if it names one of the six cables.
pub fn cable_of_code(code: u64) -> Option<CableId> {
    let module = u8::try_from(code / 10).ok()?;
    let cable = CableId { module, cable: (code % 10) as u8 };
    CableId::ALL.contains(&cable).then_some(cable)
}

/// Bits of [`EstimatorState::flags`].
pub mod flag {
    /// Step loss suspected on axis x (bit 0) / y (bit 1).
    pub const STEP_LOSS_SUSPECTED_X: u64 = 1 << 0;
    /// Step loss confirmed on axis x (bit 2) / y (bit 3).
    pub const STEP_LOSS_X: u64 = 1 << 2;
    /// Load cell `i` missing: bit `4 + i`.
    pub const CELL_MISSING_0: u64 = 1 << 4;
    /// No load cell delivers: open loop.
    pub const OPEN_LOOP: u64 = 1 << 12;
    /// The estimated position left the modelled range.
    pub const OUT_OF_RANGE: u64 = 1 << 13;
    /// The swing is not known well enough to plan from (`Flags::swing_unresolved`: after a
    /// start in motion, until the tensions resolve it).
    pub const SWING_UNRESOLVED: u64 = 1 << 14;
    /// The last step-loss suspicion on axis x (bit 15) / y (bit 16) ended unresolved
    /// (`Flags::step_loss_unresolved`): the offset is the tensions' estimate, with its σ.
    pub const STEP_LOSS_UNRESOLVED_X: u64 = 1 << 15;
}

/// What the stream adapter did besides filtering (the filter counts its own rejections).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamCounters {
    /// Filter starts (the first step message, and each new HAL).
    pub starts: u64,
    /// Samples dropped because they were stamped before the filter's start.
    pub samples_before_start: u64,
    /// Samples applied before their cycle because the queue was full.
    pub samples_applied_early: u64,
    /// Step messages the filter refused (bad counts or command).
    pub steps_rejected: u64,
    /// Samples not fed to the filter because their cable (`cable_code`) has no load cell in
    /// the estimator's parameters: a HAL configured with other cells than the estimator.
    pub samples_unknown_cable: u64,
    /// Filter restarts after a step message more than [`crate::filter::MAX_GAP_S`] after the
    /// last (a stalled HAL), over all the filter's starts (the filter's own
    /// [`crate::filter::Counters::gap_resets`] counts those since its start).
    pub gap_resets: u64,
}

/// The estimator fed by `hal/steps` and `hal/tension` messages.
pub struct StreamEstimator {
    params: EstimatorParams,
    filter: Option<Estimator>,
    last_steps_seq: u64,
    state_seq: u64,
    pending: [HalTension; PENDING_SAMPLES],
    pending_len: usize,
    counters: StreamCounters,
    /// The filter's cell of each cable code (`None`: no cell on that cable).
    cell_of_code: [Option<u8>; CABLE_CODES],
    /// Samples of unknown cables since the filter's start (part of the states' `outliers`).
    unknown_since_start: u64,
}

impl StreamEstimator {
    /// An estimator waiting for its first step message. Checks `params` at once.
    pub fn new(params: EstimatorParams) -> Result<Self, ParamError> {
        // Building a filter validates the parameters; the real start happens on the first steps.
        Estimator::new(params.clone(), 0, [0, 0])?;
        let mut cell_of_code = [None; CABLE_CODES];
        for (i, c) in params.cells.iter().enumerate() {
            let code = cable_code(c.cable) as usize;
            // The parameters' check allows only real cables and a few cells; the first cell on a
            // cable takes its samples.
            if let (Some(slot @ None), Ok(i)) = (cell_of_code.get_mut(code), u8::try_from(i)) {
                *slot = Some(i);
            }
        }
        Ok(Self {
            params,
            filter: None,
            last_steps_seq: 0,
            state_seq: 0,
            pending: [HalTension::default(); PENDING_SAMPLES],
            pending_len: 0,
            counters: StreamCounters::default(),
            cell_of_code,
            unknown_since_start: 0,
        })
    }

    /// The filter's cell (index into the parameters' cells) of a `hal/tension` cable code.
    pub fn cell_of_cable_code(&self, code: u64) -> Option<usize> {
        let i = usize::try_from(code).ok()?;
        self.cell_of_code.get(i).copied().flatten().map(usize::from)
    }

    /// Feeds one sample to the running filter, by its cable; counts it if no cell has its cable.
    fn feed(&mut self, s: &HalTension) {
        let cell = self.cell_of_cable_code(s.cable_code);
        let Some(f) = self.filter.as_mut() else { return };
        match cell {
            Some(cell) => {
                let _ = f.tension(s.sample_t_ns, cell, s.tension_n);
            }
            None => {
                self.counters.samples_unknown_cable += 1;
                self.unknown_since_start += 1;
            }
        }
    }

    /// Forgets the filter and the queue, as a freshly started process would; the sequence of
    /// published states restarts at 1.
    pub fn restart(&mut self) {
        self.filter = None;
        self.last_steps_seq = 0;
        self.state_seq = 0;
        self.pending_len = 0;
    }

    /// Queues one load-cell sample for the step message of its cycle.
    pub fn on_tension(&mut self, sample: &HalTension) {
        if self.pending_len == PENDING_SAMPLES {
            self.apply_oldest();
            self.counters.samples_applied_early += 1;
        }
        self.pending[self.pending_len] = *sample;
        self.pending_len += 1;
    }

    fn apply_oldest(&mut self) {
        let s = self.pending[0];
        self.pending.copy_within(1..self.pending_len, 0);
        self.pending_len -= 1;
        if self.filter.is_some() {
            self.feed(&s);
        } else {
            self.counters.samples_before_start += 1;
        }
    }

    /// Applies the queued samples of cycles up to `steps.t_ns`, then the step update; returns
    /// the `estimator/state` message to publish, or `None` when the filter refused the step.
    /// The first message (and the first of a new HAL) starts the filter and returns its
    /// initial estimate, so the first published state marks where the filter started.
    pub fn on_steps(&mut self, steps: &HalSteps) -> Option<EstimatorState> {
        let due = self.on_steps_deferred(steps)?;
        let filter = self.filter.as_ref()?;
        Some(due.message_with(|i| filter.reporter_estimate(i)))
    }

    /// [`Self::on_steps`] without making the message: what it is made of, for a [`Reporter`]
    /// of the same parameters to finish ([`DueState::message`]), here or on another thread,
    /// with the same bits.
    pub fn on_steps_deferred(&mut self, steps: &HalSteps) -> Option<DueState> {
        let starting = self.filter.is_none() || steps.seq <= self.last_steps_seq;
        self.last_steps_seq = steps.seq;
        if starting {
            // The filter starts at this message's time and counts: its first estimate is the
            // start itself (there is no period to integrate yet).
            self.start(steps);
            let filter = self.filter.as_ref()?;
            self.state_seq += 1;
            return Some(DueState { inputs: filter.estimate_inputs(), seq: self.state_seq, outliers: 0 });
        }
        let mut kept = 0;
        for i in 0..self.pending_len {
            let s = self.pending[i];
            if s.t_ns <= steps.t_ns {
                self.feed(&s);
            } else {
                self.pending[kept] = s;
                kept += 1;
            }
        }
        self.pending_len = kept;
        let filter = self.filter.as_mut()?;
        let cmd = Command {
            alpha_rad: steps.commanded_alpha_rad,
            rate_rad_s: steps.commanded_dalpha_rad_s,
            accel_rad_s2: steps.commanded_ddalpha_rad_s2,
        };
        let gap_resets = filter.counters().gap_resets;
        if filter.step(steps.t_ns, steps.steps, cmd).is_err() {
            self.counters.steps_rejected += 1;
            return None;
        }
        self.state_seq += 1;
        let c = filter.counters();
        self.counters.gap_resets += c.gap_resets - gap_resets;
        Some(DueState {
            inputs: filter.estimate_inputs(),
            seq: self.state_seq,
            outliers: c.samples_gated + c.samples_invalid + self.unknown_since_start,
        })
    }

    fn start(&mut self, steps: &HalSteps) {
        // A start in a move (a restarted estimator process): the HAL's command says so.
        let cmd = Command {
            alpha_rad: steps.commanded_alpha_rad,
            rate_rad_s: steps.commanded_dalpha_rad_s,
            accel_rad_s2: steps.commanded_ddalpha_rad_s2,
        };
        match Estimator::new_in_motion(self.params.clone(), steps.t_ns, steps.steps, cmd) {
            Ok(f) => self.filter = Some(f),
            // `new` checked the parameters; they do not change.
            Err(_) => self.filter = None,
        }
        self.counters.starts += 1;
        self.unknown_since_start = 0;
        let before = self.pending_len;
        let mut kept = 0;
        for i in 0..self.pending_len {
            if self.pending[i].t_ns > steps.t_ns {
                self.pending[kept] = self.pending[i];
                kept += 1;
            }
        }
        self.pending_len = kept;
        self.counters.samples_before_start += (before - kept) as u64;
    }

    /// The running filter, if started.
    pub fn filter(&self) -> Option<&Estimator> {
        self.filter.as_ref()
    }

    /// The adapter's counters.
    pub fn counters(&self) -> StreamCounters {
        self.counters
    }

    /// Samples queued for a later cycle.
    pub fn pending_samples(&self) -> usize {
        self.pending_len
    }
}

/// An `estimator/state` message due, not yet made ([`StreamEstimator::on_steps_deferred`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DueState {
    inputs: EstimateInputs,
    seq: u64,
    outliers: u64,
}

impl DueState {
    /// Time of the estimate (ns).
    pub fn t_ns(&self) -> u64 {
        self.inputs.t_ns()
    }

    /// The message, made by `reporter` (of the estimator's parameters).
    pub fn message(&self, reporter: &Reporter) -> EstimatorState {
        self.message_with(|i| reporter.estimate(i))
    }

    fn message_with(&self, estimate: impl FnOnce(&EstimateInputs) -> StateEstimate) -> EstimatorState {
        state_message(&estimate(&self.inputs), self.seq, self.outliers)
    }
}

/// The `estimator/state` message of an estimate (`outliers`: samples rejected so far, by the
/// filter or for a cable without a cell).
pub fn state_message(e: &StateEstimate, seq: u64, outliers: u64) -> EstimatorState {
    let mut cov = [0.0; ESTIMATOR_STATES];
    for (c, s) in cov.iter_mut().zip(e.sigma.iter()) {
        *c = s * s;
    }
    let f = &e.flags;
    let mut flags = 0u64;
    for i in 0..2 {
        flags |= (f.step_loss_suspected[i] as u64) * (flag::STEP_LOSS_SUSPECTED_X << i);
        flags |= (f.step_loss[i] as u64) * (flag::STEP_LOSS_X << i);
        flags |= (f.step_loss_unresolved[i] as u64) * (flag::STEP_LOSS_UNRESOLVED_X << i);
    }
    for (i, &m) in f.cell_missing.iter().enumerate() {
        flags |= (m as u64) * (flag::CELL_MISSING_0 << i);
    }
    flags |= (f.open_loop as u64) * flag::OPEN_LOOP;
    flags |= (f.out_of_range as u64) * flag::OUT_OF_RANGE;
    flags |= (f.swing_unresolved as u64) * flag::SWING_UNRESOLVED;
    EstimatorState {
        t_ns: e.t_ns,
        seq,
        alpha_rad: e.alpha_rad,
        dalpha_rad_s: e.alpha_rate_rad_s,
        load_pos_m: [e.load_pos_m[0], e.load_pos_m[1]],
        load_vel_m_s: [e.load_vel_m_s[0], e.load_vel_m_s[1]],
        frame_pos_m: [e.frame_pos_m[0], e.frame_pos_m[1]],
        frame_vel_m_s: [e.frame_vel_m_s[0], e.frame_vel_m_s[1]],
        swing_rad: e.swing_rad,
        swing_rate_rad_s: e.swing_rate_rad_s,
        step_loss_steps: e.step_offset_steps,
        load_mass_kg: e.load_mass_kg,
        cov_diag: cov,
        flags,
        outliers,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::{plant_params, run_scenario, scenario, Placement, RecordedPeriod, Recording, TraceRow};
    use cbrc_model::config::CraneConfig;

    /// The first `periods` of the `workspace` scenario (both axes moving, the recommended cells
    /// on `hmcm1.cable1` and `hmcm3.cable1`), and the estimator's parameters for it.
    fn recording(n: usize) -> (Vec<RecordedPeriod>, EstimatorParams) {
        let cfg = CraneConfig::prototype();
        let (_, _, rec) = run_scenario(&cfg, &scenario("workspace").unwrap(), false).unwrap();
        let mut pp = plant_params(&cfg, Placement::Recommended, 1.0).unwrap();
        pp.load_mass_kg = cfg.load.mass_kg;
        let params = EstimatorParams::from_plant(&pp).unwrap();
        assert_eq!(params.cells.iter().map(|c| cable_code(c.cable)).collect::<Vec<_>>(), [11, 31]);
        let mut periods = rec.periods;
        periods.truncate(n);
        (periods, params)
    }

    /// The HAL's messages of each period; `cell_index` as a HAL numbering its cells by
    /// `hal_cell` would give them.
    /// The prototype's workspace scenario recorded with its truth, the estimator's parameters for
    /// it, and a control period 50 ms after the x drum first passes 5 rad/s (in the first move).
    fn workspace_in_motion() -> (Vec<TraceRow>, Recording, EstimatorParams, usize) {
        let cfg = CraneConfig::prototype();
        let (_, trace, rec) = run_scenario(&cfg, &scenario("workspace").unwrap(), true).unwrap();
        let mut pp = plant_params(&cfg, Placement::Recommended, 1.0).unwrap();
        pp.load_mass_kg = cfg.load.mass_kg;
        let params = EstimatorParams::from_plant(&pp).unwrap();
        let k0 = rec.periods.iter().position(|p| p.2.rate_rad_s[0].abs() > 5.0).unwrap() + 50;
        (trace, rec, params, k0)
    }

    fn messages(periods: &[RecordedPeriod], hal_cell: impl Fn(usize) -> usize) -> Vec<(Vec<HalTension>, HalSteps)> {
        let mut seq = 0;
        periods
            .iter()
            .enumerate()
            .map(|(k, (t_ns, counts, cmd, samples))| {
                let tension = samples
                    .iter()
                    .map(|s| {
                        seq += 1;
                        HalTension {
                            t_ns: *t_ns,
                            seq,
                            sample_t_ns: s.t_ns,
                            cell_index: hal_cell(s.cell) as u64,
                            cable_code: cable_code(s.cable),
                            tension_n: s.value_n,
                            raw: s.raw_counts as f64,
                        }
                    })
                    .collect();
                let steps = HalSteps {
                    t_ns: *t_ns,
                    seq: k as u64 + 1,
                    steps: *counts,
                    commanded_alpha_rad: cmd.alpha_rad,
                    commanded_dalpha_rad_s: cmd.rate_rad_s,
                    commanded_ddalpha_rad_s2: cmd.accel_rad_s2,
                    ..HalSteps::default()
                };
                (tension, steps)
            })
            .collect()
    }

    /// A filter started in a move (a restarted estimator process, 1.5 s into the workspace
    /// scenario's first move, both drums near 10 rad/s) flags the swing unresolved until the
    /// tensions have it (about 5 s, most of them in motion, where the swing shows little); its
    /// error from 6 s on is less than half that of one started as at rest (as it was), whose
    /// first seconds were as wrong (12-13 mm here, 77 mm in a tester's restart) with no flag.
    #[test]
    fn a_filter_started_in_a_move_flags_the_swing_until_it_has_it() {
        let (trace, rec, params, k0) = workspace_in_motion();
        assert!(rec.periods[k0].2.rate_rad_s.iter().all(|r| r.abs() > 5.0), "both drums move at the restart");
        let msgs = messages(&rec.periods[k0..k0 + 8000], |c| c);
        let truth_at =
            |t_ns: u64| trace.iter().min_by_key(|r| ((r.t_s * 1e9) as i64 - t_ns as i64).abs()).unwrap().truth;
        let err_mm = |s: &EstimatorState| {
            let t = truth_at(s.t_ns);
            1e3 * (s.load_pos_m[0] - t.load_pos_m[0]).hypot(s.load_pos_m[1] - t.load_pos_m[1])
        };
        let unresolved = |s: &EstimatorState| s.flags & flag::SWING_UNRESOLVED != 0;
        let (states, _) = run(&params, &msgs);
        assert!(unresolved(&states[0]), "flagged at the restart: {:#x}", states[0].flags);
        assert!(states[6000..].iter().all(|s| !unresolved(s)), "resolved 6 s after the restart");
        let worst = |v: &[EstimatorState]| v.iter().map(err_mm).fold(0.0, f64::max);
        // The same start taken as at rest (what a restart did): the command's rates hidden.
        let mut at_rest = msgs.clone();
        at_rest[0].1.commanded_dalpha_rad_s = [0.0; 2];
        at_rest[0].1.commanded_ddalpha_rad_s2 = [0.0; 2];
        let (old, _) = run(&params, &at_rest);
        let (new_max, old_max) = (worst(&states), worst(&old));
        let (new_late, old_late) = (worst(&states[6000..]), worst(&old[6000..]));
        eprintln!("largest error {new_max:.1} mm (as at rest {old_max:.1}); from 6 s on {new_late:.2} ({old_late:.2})");
        assert!(new_late < 0.5 * old_late && new_late < 3.0, "from 6 s on {new_late} vs {old_late} mm");
        assert!(old.iter().all(|s| !unresolved(s)) || old_max < 5.0, "the at-rest start said nothing");
        // A filter running all along never flags in the same stretch.
        let (all, _) = run(&params, &messages(&rec.periods[..k0 + 8000], |c| c));
        assert!(all.iter().all(|s| !unresolved(s)), "a filter running all along never flags");
    }

    /// A HAL stopped for 2.5 s in a move (SIGSTOP; a tester's stack): its step messages jump
    /// 1.504 s, more than the filter integrates. The estimator must not stop for good (it
    /// refused that step and, its time left before the gap, every later one: no state was
    /// published again): it starts again at the new counts and commanded rates, one state per
    /// step message, the swing flagged unresolved until the tensions have it, counted; and the
    /// estimate converges again as after a restart in a move.
    #[test]
    fn a_gap_in_the_steps_restarts_the_filter_instead_of_stopping_it() {
        let (trace, rec, params, k0) = workspace_in_motion();
        let dt_ns = rec.periods[k0 + 1].0 - rec.periods[k0].0;
        let gap = (1_504_000_000 / dt_ns) as usize;
        let mut periods = rec.periods[..k0].to_vec();
        periods.extend_from_slice(&rec.periods[k0 + gap..k0 + gap + 9000]);
        let msgs = messages(&periods, |c| c);
        assert!(periods[k0].2.rate_rad_s.iter().any(|r| r.abs() > 5.0), "the gap ends in a move");
        let (states, counters) = run(&params, &msgs);
        assert_eq!(states.len(), msgs.len(), "one state per step message, after the gap too");
        assert_eq!((counters.steps_rejected, counters.gap_resets), (0, 1));
        let after = &states[k0..];
        assert_eq!(after[0].t_ns, periods[k0].0);
        let unresolved = |s: &EstimatorState| s.flags & flag::SWING_UNRESOLVED != 0;
        assert!(!unresolved(&states[k0 - 1]), "resolved before the gap");
        assert!(unresolved(&after[0]), "the swing is unknown after the gap: {:#x}", after[0].flags);
        assert!(after[7000..].iter().all(|s| !unresolved(s)), "resolved 7 s after the gap");
        let mut est = StreamEstimator::new(params.clone()).unwrap();
        for (tension, steps) in &msgs {
            for t in tension {
                est.on_tension(t);
            }
            let _ = est.on_steps(steps);
        }
        let c = est.filter().unwrap().counters();
        assert_eq!((c.gap_resets, c.divergence_resets, c.steps_rejected), (1, 0, 0));
        let truth_at =
            |t_ns: u64| trace.iter().min_by_key(|r| ((r.t_s * 1e9) as i64 - t_ns as i64).abs()).unwrap().truth;
        let err_mm = |s: &EstimatorState| {
            let t = truth_at(s.t_ns);
            1e3 * (s.load_pos_m[0] - t.load_pos_m[0]).hypot(s.load_pos_m[1] - t.load_pos_m[1])
        };
        let worst = |v: &[EstimatorState]| v.iter().map(err_mm).fold(0.0, f64::max);
        let (first, late) = (worst(&after[..1000]), worst(&after[7000..]));
        eprintln!("after the gap: largest error {first:.2} mm in its first second, {late:.2} mm from 7 s on");
        assert!(late < 3.0, "from 7 s after the gap: {late} mm");
    }

    fn run(params: &EstimatorParams, msgs: &[(Vec<HalTension>, HalSteps)]) -> (Vec<EstimatorState>, StreamCounters) {
        let mut est = StreamEstimator::new(params.clone()).unwrap();
        let mut states = Vec::new();
        for (tension, steps) in msgs {
            for t in tension {
                est.on_tension(t);
            }
            states.extend(est.on_steps(steps));
        }
        (states, est.counters())
    }

    fn bytes(states: &[EstimatorState]) -> Vec<Vec<u8>> {
        states
            .iter()
            .map(|s| {
                let mut b = Vec::new();
                for v in s.load_pos_m.iter().chain(&s.swing_rad).chain(&s.cov_diag) {
                    b.extend(v.to_bits().to_le_bytes());
                }
                b.extend(s.outliers.to_le_bytes());
                b.extend(s.flags.to_le_bytes());
                b
            })
            .collect()
    }

    /// A sample is the cell's of its cable: the HAL numbering its cells in the other order, or
    /// the estimator listing them in the other order, changes nothing.
    #[test]
    fn samples_are_matched_to_cells_by_cable_code() {
        let (periods, params) = recording(6000);
        let in_order = messages(&periods, |c| c);
        let hal_swapped = messages(&periods, |c| 1 - c);
        let (a, ca) = run(&params, &in_order);
        let (b, cb) = run(&params, &hal_swapped);
        assert!(a.len() > 5000, "{} states", a.len());
        assert_eq!(ca.samples_unknown_cable, 0);
        assert_eq!(ca, cb);
        assert!(bytes(&a) == bytes(&b), "the HAL's cell numbering changed the estimates");

        let mut swapped = params.clone();
        swapped.cells.swap(0, 1);
        let (c, cc) = run(&swapped, &in_order);
        assert_eq!(cc, ca);
        assert_eq!(c.len(), a.len());
        let mut max_d: f64 = 0.0;
        for (x, y) in a.iter().zip(&c) {
            assert_eq!(x.t_ns, y.t_ns);
            assert_eq!(x.outliers, y.outliers);
            for i in 0..2 {
                max_d = max_d.max((x.load_pos_m[i] - y.load_pos_m[i]).abs());
                max_d = max_d.max((x.swing_rad[i] - y.swing_rad[i]).abs());
            }
        }
        // The cells' states are the same states in another order: rounding only.
        assert!(max_d < 1e-9, "estimates differ by {max_d:e} with the cells listed in the other order");
    }

    /// A sample of a cable without a cell is not fed to the filter (the estimates are those of
    /// a stream that never received it) and is counted, also in the states' `outliers`.
    #[test]
    fn samples_of_a_cable_without_a_cell_are_counted_not_fed() {
        let (periods, params) = recording(3000);
        let mut one = params.clone();
        one.cells.truncate(1);
        let all = messages(&periods, |c| c);
        let mut hmcm1_only = all.clone();
        for (t, _) in &mut hmcm1_only {
            t.retain(|m| m.cable_code == 11);
        }
        let (a, ca) = run(&one, &all);
        let (b, cb) = run(&one, &hmcm1_only);
        assert_eq!(a.len(), b.len());
        let first_t = a[0].t_ns;
        let unknown = all.iter().flat_map(|(t, _)| t).filter(|m| m.cable_code == 31 && m.t_ns > first_t).count() as u64;
        assert!(unknown > 100, "{unknown} samples of hmcm3.cable1");
        assert_eq!(ca.samples_unknown_cable, unknown);
        assert_eq!(cb.samples_unknown_cable, 0);
        assert_eq!(a.last().unwrap().outliers, b.last().unwrap().outliers + unknown);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!((x.t_ns, x.load_pos_m.map(f64::to_bits)), (y.t_ns, y.load_pos_m.map(f64::to_bits)));
            assert_eq!(x.swing_rad.map(f64::to_bits), y.swing_rad.map(f64::to_bits));
        }
        // Neither the HAL's `cell_index` nor a code outside the six cables reaches the filter.
        let est = StreamEstimator::new(params).unwrap();
        assert_eq!((est.cell_of_cable_code(11), est.cell_of_cable_code(31)), (Some(0), Some(1)));
        for code in [0, 1, 12, 21, 32, 33, 99, u64::MAX] {
            assert_eq!(est.cell_of_cable_code(code), None, "code {code}");
        }
        assert_eq!(cable_of_code(31), Some(CableId { module: 3, cable: 1 }));
        assert_eq!(cable_of_code(13), None);
        assert_eq!(cable_of_code(40), None);
    }
}
