//! The HAL's lifecycle: `Disabled → Idle → Moving → Stopping → Idle`, plus `Fault`
//! and `EStop`, which need an explicit reset (DESIGN.md §4 "Safety").
//!
//! A pure state machine: events in, the new state or a refusal out. The control loop
//! owns one and asks it before acting; refusals name the state that refused.

use cbrc_shm_schema::HalState;
use thiserror::Error;

/// What can happen to the HAL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Operator reset: clears `Disabled`, `Fault` and `EStop` to `Idle` (refused while moving).
    Reset,
    /// A new trajectory to execute.
    Motion,
    /// The trajectory's end was reached with the axes at rest.
    Finished,
    /// Stop request, or the trajectory or the planner's heartbeat ran out: brake within the limits.
    Stop,
    /// The braking brought the axes to rest.
    AtRest,
    /// A fault (bits of `cbrc_shm_schema::fault`).
    Fault(u64),
    /// Emergency stop: motors off at once.
    EStop,
}

/// Why an event was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum Refusal {
    /// Motion is accepted only in `Idle` and `Moving`.
    #[error("motion refused: the HAL is {0}, motion is accepted only when idle or moving (reset first if disabled, fault or estop)")]
    MotionNotAllowed(&'static str),
    /// Reset while the axes follow a trajectory.
    #[error("reset refused: the HAL is {0}; stop first")]
    ResetWhileMoving(&'static str),
    /// Reset while the axes brake to rest (a stop is already under way).
    #[error(
        "reset refused: the HAL is stopping (braking the axes to rest); wait until they are at rest (idle), then reset"
    )]
    ResetWhileStopping,
}

/// The lifecycle state and the latched fault bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lifecycle {
    state: HalState,
    faults: u64,
}

impl Default for Lifecycle {
    fn default() -> Self {
        Self { state: HalState::Disabled, faults: 0 }
    }
}

impl Lifecycle {
    /// The current state.
    pub fn state(&self) -> HalState {
        self.state
    }

    /// Latched fault bits (cleared by a reset).
    pub fn faults(&self) -> u64 {
        self.faults
    }

    /// Whether the motors follow commands (`Idle`, `Moving`, `Stopping`).
    pub fn motors_enabled(&self) -> bool {
        matches!(self.state, HalState::Idle | HalState::Moving | HalState::Stopping)
    }

    /// Applies an event; returns the new state, or a refusal leaving the state unchanged.
    pub fn apply(&mut self, event: Event) -> Result<HalState, Refusal> {
        use HalState::*;
        let next = match (self.state, event) {
            (_, Event::EStop) => EStop,
            (Idle | Moving, Event::Motion) => Moving,
            (s, Event::Motion) => return Err(Refusal::MotionNotAllowed(s.name())),
            (Moving, Event::Reset) => return Err(Refusal::ResetWhileMoving(self.state.name())),
            (Stopping, Event::Reset) => return Err(Refusal::ResetWhileStopping),
            (_, Event::Reset) => {
                self.faults = 0;
                Idle
            }
            (EStop, _) => EStop,
            (_, Event::Fault(bits)) => {
                self.faults |= bits;
                Fault
            }
            (Moving, Event::Finished) => Idle,
            (Moving, Event::Stop) => Stopping,
            (Stopping, Event::AtRest) => Idle,
            (s, _) => s,
        };
        self.state = next;
        Ok(next)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use HalState::*;

    #[test]
    fn starts_disabled_and_needs_reset() {
        let mut l = Lifecycle::default();
        assert_eq!(l.state(), Disabled);
        assert!(l.apply(Event::Motion).is_err());
        assert_eq!(l.apply(Event::Reset), Ok(Idle));
        assert_eq!(l.apply(Event::Motion), Ok(Moving));
        assert_eq!(l.apply(Event::Motion), Ok(Moving), "a new plan while moving replaces the old one");
        assert_eq!(l.apply(Event::Finished), Ok(Idle));
    }

    #[test]
    fn stop_brakes_then_idles() {
        let mut l = Lifecycle::default();
        l.apply(Event::Reset).unwrap();
        l.apply(Event::Motion).unwrap();
        assert_eq!(l.apply(Event::Stop), Ok(Stopping));
        assert!(l.apply(Event::Motion).is_err(), "no motion while stopping");
        assert!(l.apply(Event::Reset).is_err());
        assert_eq!(l.apply(Event::AtRest), Ok(Idle));
    }

    /// Tester's finding: a reset during the braking after a stop said "stop first", to an
    /// operator who had just stopped. While stopping it says to wait for the axes to be at rest.
    #[test]
    fn a_reset_while_braking_says_to_wait_for_rest_not_to_stop() {
        let mut l = Lifecycle::default();
        l.apply(Event::Reset).unwrap();
        l.apply(Event::Motion).unwrap();
        let moving = l.apply(Event::Reset).unwrap_err().to_string();
        assert!(moving.contains("moving") && moving.contains("stop first"), "{moving}");
        l.apply(Event::Stop).unwrap();
        let stopping = l.apply(Event::Reset).unwrap_err().to_string();
        assert!(stopping.contains("stopping") && stopping.contains("wait until"), "{stopping}");
        assert!(!stopping.contains("stop first"), "{stopping}");
        assert_eq!(l.state(), Stopping, "a refusal leaves the state");
    }

    #[test]
    fn fault_and_estop_latch_until_reset() {
        let mut l = Lifecycle::default();
        l.apply(Event::Reset).unwrap();
        l.apply(Event::Motion).unwrap();
        assert_eq!(l.apply(Event::Fault(cbrc_shm_schema::fault::SLACK_CABLE)), Ok(Fault));
        assert_eq!(l.faults(), cbrc_shm_schema::fault::SLACK_CABLE);
        assert!(!l.motors_enabled());
        assert!(l.apply(Event::Motion).is_err());
        assert_eq!(l.apply(Event::EStop), Ok(EStop));
        assert_eq!(l.apply(Event::Finished), Ok(EStop));
        assert_eq!(l.apply(Event::Fault(1)), Ok(EStop), "estop dominates faults");
        assert_eq!(l.apply(Event::Reset), Ok(Idle));
        assert_eq!(l.faults(), 0);
    }

    #[test]
    fn every_event_from_every_state_is_defined() {
        let events =
            [Event::Reset, Event::Motion, Event::Finished, Event::Stop, Event::AtRest, Event::Fault(4), Event::EStop];
        for start in [Disabled, Idle, Moving, Stopping, Fault, EStop] {
            for e in events {
                let mut l = Lifecycle { state: start, faults: 0 };
                let r = l.apply(e);
                if r.is_err() {
                    assert_eq!(l.state(), start, "a refusal leaves the state");
                }
                if e == Event::EStop {
                    assert_eq!(l.state(), EStop);
                }
                if e == Event::Motion && r.is_ok() {
                    assert!(matches!(start, Idle | Moving));
                }
            }
        }
    }
}
