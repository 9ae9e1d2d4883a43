//! Quality of service of every publish-subscribe topic: the settings each process must give
//! `open_or_create` so that whichever process creates a service first, every other one can
//! open it.
//!
//! iceoryx2 0.10 rules (from `service/builder/publish_subscribe.rs`):
//! - The **creator's** values are the service's for its whole life. An opener's
//!   `max_publishers`, `max_subscribers`, `subscriber_max_buffer_size`, `history_size`,
//!   `subscriber_max_borrowed_samples` and `max_nodes` are *minimums*: opening fails when the
//!   existing service has less. `enable_safe_overflow` must be *equal*. A setting an opener does
//!   not call is not checked, but a creator that does not call it takes the config file's
//!   default (buffer 2, history 0, ...), which then fails every other opener. So every process
//!   applies all of [`qos_for`] — use [`open_topic`] (or [`Qos::apply`]).
//! - The payload type must match (type name `cbrc::X`, size, alignment): [`open_topic`] also
//!   checks that the Rust type is the topic's.
//! - Each publisher preallocates `max_subscribers × (subscriber_max_buffer_size +
//!   subscriber_max_borrowed_samples) + history_size + loans` samples in shared memory, hence
//!   the small buffer of the large [`cbrc_shm_schema::Trajectory`] (115 kB a sample with
//!   2048 knots: 83 samples, 9.5 MB, per publisher).
//! - Safe overflow is on: a full subscriber buffer makes the publisher replace that
//!   subscriber's oldest sample, so a slow subscriber never blocks the control loop. The
//!   subscriber is not told; the recorder detects the loss as a gap in `seq`.
//!
//! The values equal those of `cbrc-ipc`'s `qos` table (a test of this crate compares them
//! topic by topic); `max_nodes` and `subscriber_max_borrowed_samples`, which `cbrc-ipc` leaves
//! at iceoryx2's defaults, are set here to those same defaults. These constants live here
//! until the lead keeps one table (in `shm-schema` or `cbrc-ipc`).

use iceoryx2::node::Node;
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::builder::publish_subscribe::Builder;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::service_name::ServiceName;

use cbrc_shm_schema::topic;

use crate::topics::topic_spec;
use crate::wire::Recordable;

/// Most publishers of one topic (one process publishes each topic; 2 allows a restart to
/// overlap with a dying predecessor and a test injector).
pub const MAX_PUBLISHERS: usize = 2;
/// Most subscribers of one topic (estimator, planner, HAL, recorder, CLI monitors, tests).
pub const MAX_SUBSCRIBERS: usize = 8;
/// Most nodes that may open one service at the same time (iceoryx2's default).
pub const MAX_NODES: usize = 20;
/// Samples one subscriber may hold at once (iceoryx2's default; the recorder holds one).
pub const SUBSCRIBER_MAX_BORROWED_SAMPLES: usize = 2;
/// Safe overflow: publishers never block; a full subscriber loses its oldest sample.
pub const ENABLE_SAFE_OVERFLOW: bool = true;

/// Subscriber buffer of the control-rate topics (`hal/steps`, `estimator/state`,
/// `sim/truth`): 4096 samples, about 4 s at 1 kHz, the slack of a subscriber that stalls.
pub const CONTROL_RATE_BUFFER: usize = 4096;
/// Subscriber buffer of `hal/tension` (10 to 80 Hz): 1024 samples, over 12 s at 80 Hz.
pub const TENSION_BUFFER: usize = 1024;
/// Subscriber buffer of the status topics (`hal/status` at 10 Hz, `planner/status` per plan).
pub const STATUS_BUFFER: usize = 64;
/// Subscriber buffer of `planner/trajectory` (one per plan or replan; 115 kB each, so small:
/// a subscriber that polls every few ms never needs more).
pub const TRAJECTORY_BUFFER: usize = 4;
/// History of every topic: a late subscriber receives the latest sample on the publisher's
/// next send or `update_connections()`. A consumer that must not act on an old sample (the
/// HAL on `planner/trajectory`) opts out with `subscriber_builder().history_request(0)` or
/// checks `t_ns`/`plan_id`. The recorder records the history sample like any other.
pub const HISTORY: usize = 1;
/// Subscriber buffer of `planner/params` (every parameter at the planner's start).
pub const PARAMS_BUFFER: usize = 256;
/// History of `planner/params`: a late subscriber still receives every parameter's value.
pub const PARAMS_HISTORY: usize = 64;

/// The settings of one publish-subscribe service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// `max_publishers`.
    pub max_publishers: usize,
    /// `max_subscribers`.
    pub max_subscribers: usize,
    /// `max_nodes`.
    pub max_nodes: usize,
    /// `subscriber_max_buffer_size` (also the buffer a subscriber gets by default).
    pub subscriber_max_buffer_size: usize,
    /// `subscriber_max_borrowed_samples`.
    pub subscriber_max_borrowed_samples: usize,
    /// `history_size`.
    pub history_size: usize,
    /// `enable_safe_overflow`.
    pub enable_safe_overflow: bool,
}

impl Qos {
    const fn with(buffer: usize, history: usize) -> Self {
        Self {
            max_publishers: MAX_PUBLISHERS,
            max_subscribers: MAX_SUBSCRIBERS,
            max_nodes: MAX_NODES,
            subscriber_max_buffer_size: buffer,
            subscriber_max_borrowed_samples: SUBSCRIBER_MAX_BORROWED_SAMPLES,
            history_size: history,
            enable_safe_overflow: ENABLE_SAFE_OVERFLOW,
        }
    }

    /// Applies every setting to a publish-subscribe service builder.
    pub fn apply<P, S>(&self, builder: Builder<P, (), S>) -> Builder<P, (), S>
    where
        P: core::fmt::Debug + ZeroCopySend,
        S: iceoryx2::service::Service,
    {
        builder
            .max_publishers(self.max_publishers)
            .max_subscribers(self.max_subscribers)
            .max_nodes(self.max_nodes)
            .subscriber_max_buffer_size(self.subscriber_max_buffer_size)
            .subscriber_max_borrowed_samples(self.subscriber_max_borrowed_samples)
            .history_size(self.history_size)
            .enable_safe_overflow(self.enable_safe_overflow)
    }
}

/// The QoS of a publish-subscribe topic of `shm-schema` (`None` for request-response `cmd/*`
/// topics and unknown names).
pub fn qos_for(topic: &str) -> Option<Qos> {
    Some(match topic {
        topic::HAL_STEPS | topic::ESTIMATOR_STATE | topic::SIM_TRUTH => Qos::with(CONTROL_RATE_BUFFER, HISTORY),
        topic::HAL_TENSION => Qos::with(TENSION_BUFFER, HISTORY),
        topic::HAL_STATUS | topic::PLANNER_STATUS | topic::HAL_COMMANDS | topic::PLANNER_COMMANDS => {
            Qos::with(STATUS_BUFFER, HISTORY)
        }
        topic::PLANNER_PARAMS => Qos::with(PARAMS_BUFFER, PARAMS_HISTORY),
        topic::PLANNER_TRAJECTORY => Qos::with(TRAJECTORY_BUFFER, HISTORY),
        _ => return None,
    })
}

/// Why a topic's service could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum QosError {
    /// The topic is not a publish-subscribe topic of `shm-schema`.
    #[error("{0:?} is not a publish-subscribe topic of shm-schema")]
    UnknownTopic(String),
    /// The Rust type is not the topic's message type.
    #[error("topic {topic} carries {expected}, not {got}")]
    WrongType {
        /// The topic.
        topic: String,
        /// Its schema name.
        expected: &'static str,
        /// The requested type's schema name.
        got: &'static str,
    },
    /// The instance name is not allowed.
    #[error(transparent)]
    BadInstance(#[from] cbrc_shm_schema::BadInstance),
    /// iceoryx2 refused the service name.
    #[error("invalid service name {name:?}: {reason}")]
    ServiceName {
        /// The name.
        name: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// iceoryx2 could not open or create the service.
    #[error("cannot open or create service {service}: {reason} (a process that created it with other QoS, another iceoryx2 version or another type?)")]
    Open {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        reason: String,
    },
}

/// Opens (or creates) the service `cbrc/<instance>/<topic>` for messages `T` with the topic's
/// [`qos_for`] settings.
pub fn open_topic<T, S>(node: &Node<S>, instance: &str, topic: &str) -> Result<PortFactory<S, T, ()>, QosError>
where
    T: Recordable + ZeroCopySend,
    S: iceoryx2::service::Service,
{
    let (Some(qos), Some(spec)) = (qos_for(topic), topic_spec(topic)) else {
        return Err(QosError::UnknownTopic(topic.to_string()));
    };
    if spec.schema_name != T::SCHEMA_NAME {
        return Err(QosError::WrongType { topic: topic.to_string(), expected: spec.schema_name, got: T::SCHEMA_NAME });
    }
    let name = cbrc_shm_schema::service_name(instance, topic)?;
    let service_name =
        ServiceName::new(&name).map_err(|e| QosError::ServiceName { name: name.clone(), reason: format!("{e:?}") })?;
    qos.apply(node.service_builder(&service_name).publish_subscribe::<T>())
        .open_or_create()
        .map_err(|e| QosError::Open { service: name, reason: format!("{e:?}") })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_pubsub_topic_has_qos_and_commands_have_none() {
        for t in crate::topics::recorded_topics() {
            let q = qos_for(t.topic).unwrap();
            assert!(q.subscriber_max_buffer_size >= q.history_size);
            assert!(q.enable_safe_overflow);
        }
        assert!(qos_for(topic::CMD_PLANNER).is_none());
        assert!(qos_for("nope").is_none());
        assert_eq!(qos_for(topic::HAL_STEPS).unwrap().subscriber_max_buffer_size, CONTROL_RATE_BUFFER);
        assert_eq!(qos_for(topic::HAL_STATUS).unwrap().history_size, 1);
    }

    #[test]
    fn the_table_equals_cbrc_ipc_and_iceoryx2_defaults() {
        let defaults = iceoryx2::config::Config::default();
        let d = &defaults.defaults.publish_subscribe;
        for t in crate::topics::recorded_topics() {
            let mine = qos_for(t.topic).unwrap();
            let theirs = cbrc_ipc::qos(t.topic);
            assert_eq!(mine.max_publishers, theirs.max_publishers, "{}", t.topic);
            assert_eq!(mine.max_subscribers, theirs.max_subscribers, "{}", t.topic);
            assert_eq!(mine.history_size, theirs.history_size, "{}", t.topic);
            assert_eq!(mine.subscriber_max_buffer_size, theirs.subscriber_buffer, "{}", t.topic);
            // cbrc-ipc does not set these: a service it creates gets iceoryx2's defaults.
            assert_eq!(mine.max_nodes, d.max_nodes);
            assert_eq!(mine.subscriber_max_borrowed_samples, d.subscriber_max_borrowed_samples);
            assert_eq!(mine.enable_safe_overflow, d.enable_safe_overflow);
        }
    }
}
