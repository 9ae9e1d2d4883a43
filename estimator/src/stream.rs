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
//! restart: a new HAL); samples stamped up to that time are dropped, because whether they were
//! delivered depends on when the subscription began. Every sample stamped after the start must
//! reach the process, so it subscribes `hal/tension` before `hal/steps`, both without the
//! services' history (`cbrc_ipc::live_subscriber`): an iceoryx2 publisher delivers to the
//! subscribers that exist when it sends, so every step message received, and every sample
//! stamped after it, was sent after the tension subscriber existed.
//!
//! Nothing here allocates after [`StreamEstimator::new`] except the filter's own start
//! ([`crate::filter::Estimator::new`], once per start).

use cbrc_shm_schema::{EstimatorState, HalSteps, HalTension, ESTIMATOR_STATES};

use crate::filter::{EstimateInputs, Estimator, Reporter, StateEstimate};
use crate::model::{Command, EstimatorParams, ParamError};

/// Tension samples held for a later cycle before the oldest is applied early (and counted):
/// as many as the `hal/tension` subscriber buffers, so an estimator that fell behind (a
/// backlog of step messages) still applies every sample in its own cycle.
pub const PENDING_SAMPLES: usize = 1024;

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
}

impl StreamEstimator {
    /// An estimator waiting for its first step message. Checks `params` at once.
    pub fn new(params: EstimatorParams) -> Result<Self, ParamError> {
        // Building a filter validates the parameters; the real start happens on the first steps.
        Estimator::new(params.clone(), 0, [0, 0])?;
        Ok(Self {
            params,
            filter: None,
            last_steps_seq: 0,
            state_seq: 0,
            pending: [HalTension::default(); PENDING_SAMPLES],
            pending_len: 0,
            counters: StreamCounters::default(),
        })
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
        match self.filter.as_mut() {
            Some(f) => {
                let _ = f.tension(s.sample_t_ns, s.cell_index as usize, s.tension_n);
            }
            None => self.counters.samples_before_start += 1,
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
                if let Some(f) = self.filter.as_mut() {
                    let _ = f.tension(s.sample_t_ns, s.cell_index as usize, s.tension_n);
                }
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
        if filter.step(steps.t_ns, steps.steps, cmd).is_err() {
            self.counters.steps_rejected += 1;
            return None;
        }
        self.state_seq += 1;
        let c = filter.counters();
        Some(DueState {
            inputs: filter.estimate_inputs(),
            seq: self.state_seq,
            outliers: c.samples_gated + c.samples_invalid,
        })
    }

    fn start(&mut self, steps: &HalSteps) {
        match Estimator::new(self.params.clone(), steps.t_ns, steps.steps) {
            Ok(f) => self.filter = Some(f),
            // `new` checked the parameters; they do not change.
            Err(_) => self.filter = None,
        }
        self.counters.starts += 1;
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

/// The `estimator/state` message of an estimate (`outliers`: samples rejected so far).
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
    }
    for (i, &m) in f.cell_missing.iter().enumerate() {
        flags |= (m as u64) * (flag::CELL_MISSING_0 << i);
    }
    flags |= (f.open_loop as u64) * flag::OPEN_LOOP;
    flags |= (f.out_of_range as u64) * flag::OUT_OF_RANGE;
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
