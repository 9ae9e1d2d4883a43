//! The recorded topics: every publish-subscribe topic of `shm-schema`, in a fixed order, with
//! the schema the recorder embeds for it.
//!
//! The `cmd/*` topics are request-response services: iceoryx2 delivers a request to the
//! servers only and a response to its client only, so a third process cannot observe them.
//! The servers publish each handled command with its reply on `hal/commands` and
//! `planner/commands`, and the planner its parameters on `planner/params`: those are recorded.

use cbrc_shm_schema::{
    topic, CommandRecord, EstimatorState, HalStatus, HalSteps, HalTension, Message, ParamRecord, PlannerStatus,
    SimTruth, Trajectory,
};

use crate::wire::Recordable;

/// The schema encoding of every recorded schema.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// The message encoding of every recorded channel.
pub const MESSAGE_ENCODING: &str = "cdr";

/// One recorded topic.
#[derive(Debug, Clone, Copy)]
pub struct TopicSpec {
    /// The `<topic>` of `cbrc/<instance>/<topic>`, e.g. `hal/steps`.
    pub topic: &'static str,
    /// The schema name (`Message::SCHEMA_NAME`), e.g. `cbrc/HalSteps`.
    pub schema_name: &'static str,
    /// The message's full ros2msg text.
    pub ros2msg: fn() -> String,
    /// Size of the struct in bytes (the record is 4 bytes longer).
    pub size: usize,
}

impl TopicSpec {
    /// The spec of topic `topic` carrying messages `T`.
    pub fn of<T: Recordable>(topic: &'static str) -> Self {
        Self { topic, schema_name: T::SCHEMA_NAME, ros2msg: T::ros2msg, size: T::SIZE }
    }
}

/// Whether the first two fields of `T` are `t_ns: u64` and `seq: u64`, as the recorder
/// requires to take the log time and the sequence number from the bytes.
pub fn starts_with_time_and_seq<T: Message>() -> bool {
    matches!(T::FIELDS, [("t_ns", "u64"), ("seq", "u64"), ..])
}

/// The recorded topics, in the order of their index (the recorder's channel order).
pub fn recorded_topics() -> [TopicSpec; 10] {
    [
        TopicSpec::of::<HalSteps>(topic::HAL_STEPS),
        TopicSpec::of::<HalTension>(topic::HAL_TENSION),
        TopicSpec::of::<HalStatus>(topic::HAL_STATUS),
        TopicSpec::of::<Trajectory>(topic::PLANNER_TRAJECTORY),
        TopicSpec::of::<PlannerStatus>(topic::PLANNER_STATUS),
        TopicSpec::of::<EstimatorState>(topic::ESTIMATOR_STATE),
        TopicSpec::of::<SimTruth>(topic::SIM_TRUTH),
        TopicSpec::of::<CommandRecord>(topic::HAL_COMMANDS),
        TopicSpec::of::<CommandRecord>(topic::PLANNER_COMMANDS),
        TopicSpec::of::<ParamRecord>(topic::PLANNER_PARAMS),
    ]
}

/// The recorded topic `topic`, if it is one.
pub fn topic_spec(topic: &str) -> Option<TopicSpec> {
    recorded_topics().into_iter().find(|s| s.topic == topic)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_recorded_message_starts_with_time_and_seq() {
        assert!(starts_with_time_and_seq::<HalSteps>());
        assert!(starts_with_time_and_seq::<HalTension>());
        assert!(starts_with_time_and_seq::<HalStatus>());
        assert!(starts_with_time_and_seq::<Trajectory>());
        assert!(starts_with_time_and_seq::<PlannerStatus>());
        assert!(starts_with_time_and_seq::<EstimatorState>());
        assert!(starts_with_time_and_seq::<SimTruth>());
        assert!(starts_with_time_and_seq::<CommandRecord>());
        assert!(starts_with_time_and_seq::<ParamRecord>());
        assert!(!starts_with_time_and_seq::<cbrc_shm_schema::CommandReply>());
    }

    #[test]
    fn topics_are_unique_and_known() {
        let t = recorded_topics();
        for (i, a) in t.iter().enumerate() {
            assert!(t[i + 1..].iter().all(|b| b.topic != a.topic));
            assert!(crate::qos_for(a.topic).is_some());
        }
        assert_eq!(topic_spec("sim/truth").unwrap().schema_name, "cbrc/SimTruth");
        assert!(topic_spec(topic::CMD_HAL).is_none());
    }
}
