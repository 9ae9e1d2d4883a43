//! One control cycle of the HAL, without I/O: the lifecycle, the trajectory being
//! executed, braking, and the step targets that go to the backend.
//!
//! The `cbrc-hal` process calls [`Controller::cycle`] once per control period with
//! the time; everything it needs was set up before (the trajectory buffer is
//! allocated once, at construction), so a cycle allocates nothing and blocks on
//! nothing. Commands ([`Controller::command`], [`Controller::load_trajectory`]) are
//! applied between cycles, so they take effect at a cycle boundary.

use crate::interp::{validate, AxisState, Interpolator, TrajectoryError};
use crate::lifecycle::{Event, Lifecycle, Refusal};
use crate::stop::{brake_step, BrakeLimits};
use cbrc_shm_schema::{HalState, Trajectory};
use thiserror::Error;

/// Fixed parameters of the control loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlParams {
    /// Control period (s).
    pub period_s: f64,
    /// Drum angle of one motor step per axis `[x, y]` (rad).
    pub rad_per_step: [f64; 2],
    /// Braking limits per axis.
    pub brake: [BrakeLimits; 2],
    /// Allowed drum angles per axis `(min, max)` (rad): the working range.
    pub alpha_range_rad: [(f64, f64); 2],
    /// Largest mismatch between a new trajectory's first knot and the commanded state (rad).
    pub start_tolerance_rad: f64,
}

/// Why a trajectory was not accepted.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum LoadError {
    /// The lifecycle refuses motion.
    #[error(transparent)]
    Refused(#[from] Refusal),
    /// The message is malformed.
    #[error(transparent)]
    Malformed(#[from] TrajectoryError),
    /// The first knot is not where the axes are.
    #[error("trajectory starts at alpha {axis} = {start_rad} rad but the axis is commanded at {at_rad} rad (tolerance {tol_rad} rad)")]
    StartMismatch {
        /// Axis name.
        axis: &'static str,
        /// First knot's angle (rad).
        start_rad: f64,
        /// Present commanded angle (rad).
        at_rad: f64,
        /// Tolerance (rad).
        tol_rad: f64,
    },
    /// A knot leaves the working range.
    #[error("trajectory knot {index} puts alpha {axis} = {alpha_rad} rad outside the working range [{min_rad}, {max_rad}] rad")]
    OutsideRange {
        /// Knot index.
        index: usize,
        /// Axis name.
        axis: &'static str,
        /// Its angle (rad).
        alpha_rad: f64,
        /// Lowest allowed (rad).
        min_rad: f64,
        /// Highest allowed (rad).
        max_rad: f64,
    },
}

const AXIS: [&str; 2] = ["x", "y"];

/// The HAL's control state.
pub struct Controller {
    params: ControlParams,
    lifecycle: Lifecycle,
    traj: Box<Trajectory>,
    plan_id: u64,
    plan_start_ns: u64,
    interp: Interpolator,
    cmd: [AxisState; 2],
}

impl Controller {
    /// A controller at the step positions `steps`, `Disabled`.
    pub fn new(params: ControlParams, steps: [i64; 2]) -> Self {
        let cmd =
            [0, 1].map(|i| AxisState { alpha_rad: steps[i] as f64 * params.rad_per_step[i], ..Default::default() });
        Self {
            params,
            lifecycle: Lifecycle::default(),
            traj: Box::default(),
            plan_id: 0,
            plan_start_ns: 0,
            interp: Interpolator::default(),
            cmd,
        }
    }

    /// Lifecycle state.
    pub fn state(&self) -> HalState {
        self.lifecycle.state()
    }

    /// Latched fault bits.
    pub fn faults(&self) -> u64 {
        self.lifecycle.faults()
    }

    /// The plan being executed (0: none).
    pub fn plan_id(&self) -> u64 {
        if self.state() == HalState::Moving {
            self.plan_id
        } else {
            0
        }
    }

    /// Commanded drum states `[x, y]`.
    pub fn commanded(&self) -> [AxisState; 2] {
        self.cmd
    }

    /// The axes are at the step positions `steps` (the backend rebased its schedule on the MCU's
    /// read-back counters, or on its estimate after an MCU reset): the commanded state holds
    /// there, at rest, instead of at what was commanded before (the serial backend would
    /// otherwise step the difference in one window). The lifecycle is not changed; a plan in
    /// progress (never the case: the backend rebases only while it refuses motion) would go on
    /// from its own knots.
    pub fn rebase(&mut self, steps: [i64; 2]) {
        for (i, a) in self.cmd.iter_mut().enumerate() {
            *a = AxisState { alpha_rad: steps[i] as f64 * self.params.rad_per_step[i], ..Default::default() };
        }
    }

    /// Knots of the plan not yet passed at `now_ns`.
    pub fn remaining_knots(&self, now_ns: u64) -> u64 {
        if self.state() != HalState::Moving {
            return 0;
        }
        let t = now_ns.saturating_sub(self.plan_start_ns) as f64 * 1e-9;
        let n = self.traj.n_knots as usize;
        self.traj.knots[..n].iter().filter(|k| k.t_s > t).count() as u64
    }

    /// Applies a command event (reset, stop, e-stop, fault).
    pub fn command(&mut self, event: Event) -> Result<HalState, Refusal> {
        self.lifecycle.apply(event)
    }

    /// Accepts a new trajectory starting at `start_ns` (until then the axes hold the
    /// trajectory's first knot, which is where they are), or says why not.
    pub fn load_trajectory(&mut self, traj: &Trajectory, start_ns: u64) -> Result<(), LoadError> {
        if !matches!(self.state(), HalState::Idle | HalState::Moving) {
            return Err(Refusal::MotionNotAllowed(self.state().name()).into());
        }
        validate(traj)?;
        let n = traj.n_knots as usize;
        let tol = self.params.start_tolerance_rad;
        for (i, axis) in AXIS.iter().copied().enumerate() {
            let start = traj.knots[0].alpha_rad[i];
            if (start - self.cmd[i].alpha_rad).abs() > tol {
                return Err(LoadError::StartMismatch {
                    axis,
                    start_rad: start,
                    at_rad: self.cmd[i].alpha_rad,
                    tol_rad: tol,
                });
            }
            let (lo, hi) = self.params.alpha_range_rad[i];
            if let Some((index, k)) =
                traj.knots[..n].iter().enumerate().find(|(_, k)| !(lo..=hi).contains(&k.alpha_rad[i]))
            {
                return Err(LoadError::OutsideRange {
                    index,
                    axis,
                    alpha_rad: k.alpha_rad[i],
                    min_rad: lo,
                    max_rad: hi,
                });
            }
        }
        self.lifecycle.apply(Event::Motion)?;
        *self.traj = *traj;
        self.plan_id = traj.plan_id;
        self.plan_start_ns = start_ns;
        self.interp = Interpolator::default();
        Ok(())
    }

    /// One control cycle at `now_ns`: advances the commanded state and returns the step
    /// targets `[x, y]` for the backend. Allocation-free.
    pub fn cycle(&mut self, now_ns: u64) -> [i64; 2] {
        match self.state() {
            HalState::Moving => {
                let t = now_ns.saturating_sub(self.plan_start_ns) as f64 * 1e-9;
                let (s, done) = self.interp.sample(&self.traj, t);
                self.cmd = s;
                if done {
                    // A plan ends at rest; rounding in the planner leaves residues far below a step.
                    let at_rest = s.iter().all(|a| a.dalpha_rad_s.abs() < 1e-6 && a.ddalpha_rad_s2.abs() < 1e-4);
                    if at_rest {
                        for a in &mut self.cmd {
                            a.dalpha_rad_s = 0.0;
                            a.ddalpha_rad_s2 = 0.0;
                        }
                    }
                    let event = if at_rest { Event::Finished } else { Event::Stop };
                    let _ = self.lifecycle.apply(event);
                }
            }
            HalState::Stopping => {
                let dt = self.params.period_s;
                for i in 0..2 {
                    self.cmd[i] = brake_step(self.cmd[i], self.params.brake[i], dt);
                }
                if self.cmd.iter().all(|a| a.dalpha_rad_s == 0.0 && a.ddalpha_rad_s2 == 0.0) {
                    let _ = self.lifecycle.apply(Event::AtRest);
                }
            }
            HalState::Fault => {
                // A fault brakes like a stop (never an instant stop of a swinging load)
                // and stays latched until reset.
                let dt = self.params.period_s;
                for i in 0..2 {
                    self.cmd[i] = brake_step(self.cmd[i], self.params.brake[i], dt);
                }
            }
            HalState::EStop | HalState::Disabled | HalState::Idle => {
                // Motors off (e-stop, disabled) or holding: the commanded state is at rest.
                for a in &mut self.cmd {
                    a.dalpha_rad_s = 0.0;
                    a.ddalpha_rad_s2 = 0.0;
                }
            }
        }
        [0, 1].map(|i| (self.cmd[i].alpha_rad / self.params.rad_per_step[i]).round() as i64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbrc_shm_schema::Knot;

    fn params() -> ControlParams {
        let b = BrakeLimits { jerk_max_rad_s3: 1500.0, accel_max_rad_s2: 150.0 };
        ControlParams {
            period_s: 1e-3,
            rad_per_step: [0.0157, 0.0157],
            brake: [b, b],
            alpha_range_rad: [(0.0, 60.0), (0.0, 60.0)],
            start_tolerance_rad: 0.02,
        }
    }

    /// A constant-speed ramp from `a0` with speed `v` for `dur` s (not at rest at the end
    /// when `end_at_rest` is false).
    fn ramp(a0: f64, v: f64, dur: f64, end_at_rest: bool) -> Trajectory {
        let mut t = Trajectory { plan_id: 7, n_knots: 3, ..Default::default() };
        t.knots[0] = Knot { t_s: 0.0, alpha_rad: [a0, a0], ..Default::default() };
        t.knots[1] =
            Knot { t_s: dur / 2.0, alpha_rad: [a0 + v * dur / 4.0; 2], dalpha_rad_s: [v; 2], ..Default::default() };
        let end_v = if end_at_rest { 0.0 } else { v };
        t.knots[2] =
            Knot { t_s: dur, alpha_rad: [a0 + v * dur / 2.0; 2], dalpha_rad_s: [end_v; 2], ..Default::default() };
        t
    }

    #[test]
    fn executes_a_plan_and_finishes_idle() {
        let mut c = Controller::new(params(), [1000, 1000]);
        let a0 = 1000.0 * 0.0157;
        assert!(c.load_trajectory(&ramp(a0, 2.0, 1.0, true), 0).is_err(), "disabled refuses");
        c.command(Event::Reset).unwrap();
        c.load_trajectory(&ramp(a0, 2.0, 1.0, true), 0).unwrap();
        assert_eq!(c.plan_id(), 7);
        let mut last = [0; 2];
        for k in 0..=1100u64 {
            last = c.cycle(k * 1_000_000);
        }
        assert_eq!(c.state(), HalState::Idle);
        assert_eq!(last[0], ((a0 + 1.0) / 0.0157).round() as i64);
    }

    #[test]
    fn a_plan_that_runs_out_moving_brakes_within_limits() {
        let mut c = Controller::new(params(), [1000, 1000]);
        c.command(Event::Reset).unwrap();
        c.load_trajectory(&ramp(15.7, 10.0, 0.5, false), 0).unwrap();
        let mut prev = c.commanded()[0];
        let mut k = 0u64;
        while c.state() != HalState::Idle && k < 5000 {
            c.cycle(k * 1_000_000);
            let now = c.commanded()[0];
            if k > 500 {
                assert!(now.ddalpha_rad_s2.abs() <= 150.0 + 1e-6);
                assert!(((now.ddalpha_rad_s2 - prev.ddalpha_rad_s2) / 1e-3).abs() <= 1500.0 * (1.0 + 1e-6) + 1e-6);
            }
            prev = now;
            k += 1;
        }
        assert_eq!(c.state(), HalState::Idle, "came to rest");
        assert!(k > 500 && k < 1000, "braking took {} ms", k - 500);
    }

    #[test]
    fn trajectories_must_start_where_the_axes_are_and_stay_in_range() {
        let mut c = Controller::new(params(), [1000, 1000]);
        c.command(Event::Reset).unwrap();
        assert!(matches!(c.load_trajectory(&ramp(20.0, 1.0, 1.0, true), 0), Err(LoadError::StartMismatch { .. })));
        assert!(matches!(c.load_trajectory(&ramp(15.7, 200.0, 1.0, true), 0), Err(LoadError::OutsideRange { .. })));
        let mut bad = ramp(15.7, 1.0, 1.0, true);
        bad.n_knots = 1;
        assert!(matches!(c.load_trajectory(&bad, 0), Err(LoadError::Malformed(_))));
        assert_eq!(c.state(), HalState::Idle);
    }

    #[test]
    fn a_rebase_holds_the_new_position_at_rest() {
        let mut c = Controller::new(params(), [1000, 1000]);
        c.command(Event::Reset).unwrap();
        c.rebase([948, 1001]);
        assert_eq!(c.cycle(0), [948, 1001]);
        assert!(c.commanded().iter().all(|a| a.dalpha_rad_s == 0.0 && a.ddalpha_rad_s2 == 0.0));
        assert_eq!(c.state(), HalState::Idle);
    }

    #[test]
    fn estop_holds_at_once() {
        let mut c = Controller::new(params(), [1000, 1000]);
        c.command(Event::Reset).unwrap();
        c.load_trajectory(&ramp(15.7, 10.0, 2.0, true), 0).unwrap();
        for k in 0..300u64 {
            c.cycle(k * 1_000_000);
        }
        c.command(Event::EStop).unwrap();
        let a = c.cycle(300_000_000);
        let b = c.cycle(301_000_000);
        assert_eq!(a, b, "no motion after an e-stop");
        assert!(c.load_trajectory(&ramp(c.commanded()[0].alpha_rad, 1.0, 1.0, true), 0).is_err());
    }
}
