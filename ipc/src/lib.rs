//! The iceoryx2 plumbing every cbrc process shares: nodes, typed ports opened with
//! the project's quality-of-service settings, instance names and cleanup.
//!
//! iceoryx2 lets a process open an existing service only with settings that do not
//! exceed the creator's, so every process takes them from [`qos`], the one table.
//! Service names are `cbrc/<instance>/<topic>` (`cbrc_shm_schema::service_name`).
//! Nodes are created with iceoryx2's signal handling disabled: each process installs
//! its own SIGINT/SIGTERM handling ([`install_termination_flag`]) so that it can shut
//! down in its own order (the HAL brings the axes to rest first). The processes read their
//! configuration file's text through [`read_config_text`] (the size cap, the encoding), and
//! write their stderr lines through [`stderr_log`] (queued to a thread, so that a stderr nobody
//! reads cannot stop a loop).

mod config_text;
pub mod stderr_log;
pub use config_text::{read_config_text, ConfigTextError, MAX_CONFIG_BYTES};

use cbrc_shm_schema::{service_name, Command, CommandReply, Message};
use core::fmt::Debug;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use thiserror::Error;

/// The iceoryx2 service flavour of cbrc: inter-process, ports not `Send`.
pub type Svc = ipc::Service;
/// A node of a cbrc process.
pub type CbrcNode = Node<Svc>;
/// A publisher of message `T`.
pub type Pub<T> = iceoryx2::port::publisher::Publisher<Svc, T, ()>;
/// A subscriber of message `T`.
pub type Sub<T> = iceoryx2::port::subscriber::Subscriber<Svc, T, ()>;
/// A command server.
pub type CmdServer = iceoryx2::port::server::Server<Svc, Command, (), CommandReply, ()>;
/// A command client.
pub type CmdClient = iceoryx2::port::client::Client<Svc, Command, (), CommandReply, ()>;

/// Environment variable naming the instance (`cbrc/<instance>/<topic>`).
pub const INSTANCE_ENV: &str = "CBRC_INSTANCE";

/// Errors of the plumbing; each names the service or node concerned.
#[derive(Debug, Error)]
pub enum IpcError {
    /// Bad instance name.
    #[error(transparent)]
    Instance(#[from] cbrc_shm_schema::BadInstance),
    /// iceoryx2 refused something.
    #[error("iceoryx2: {what} {name}: {detail}")]
    Iceoryx {
        /// What was being done.
        what: &'static str,
        /// Service or node name.
        name: String,
        /// iceoryx2's error.
        detail: String,
    },
}

fn iox(what: &'static str, name: &str, e: impl Debug) -> IpcError {
    IpcError::Iceoryx { what, name: name.to_string(), detail: format!("{e:?}") }
}

/// Quality of service of one topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Publishers at once (2: a restarted process may meet its dead predecessor until cleanup).
    pub max_publishers: usize,
    /// Subscribers at once.
    pub max_subscribers: usize,
    /// Samples a late subscriber receives on connecting.
    pub history_size: usize,
    /// Samples a subscriber buffers before the oldest are overwritten.
    pub subscriber_buffer: usize,
}

/// The QoS of every pub-sub topic: the contract all processes open services with.
pub fn qos(topic: &str) -> Qos {
    use cbrc_shm_schema::topic::*;
    let (history_size, subscriber_buffer) = match topic {
        t if t == HAL_STEPS || t == SIM_TRUTH || t == ESTIMATOR_STATE => (1, 4096),
        t if t == HAL_TENSION => (1, 1024),
        t if t == PLANNER_TRAJECTORY => (1, 4),
        // A late subscriber still gets every parameter's value (there are fewer than 64).
        t if t == PLANNER_PARAMS => (64, 256),
        _ => (1, 64),
    };
    Qos { max_publishers: 2, max_subscribers: 8, history_size, subscriber_buffer }
}

/// The instance: the argument if given, else `CBRC_INSTANCE`, else `crane0`; validated.
pub fn instance(arg: Option<&str>) -> Result<String, IpcError> {
    let name = match arg {
        Some(a) => a.to_string(),
        None => std::env::var(INSTANCE_ENV).unwrap_or_else(|_| cbrc_shm_schema::DEFAULT_INSTANCE.to_string()),
    };
    cbrc_shm_schema::check_instance(&name)?;
    Ok(name)
}

/// Silences iceoryx2's warnings (a missing config file is expected: the defaults are used).
fn quiet() {
    iceoryx2::prelude::set_log_level(LogLevel::Error);
}

/// A node named `name` (e.g. `cbrc-hal`), iceoryx2's signal handling disabled.
pub fn node(name: &str) -> Result<CbrcNode, IpcError> {
    quiet();
    let node_name: NodeName = name.try_into().map_err(|e| iox("node name", name, e))?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| iox("create node", name, e))
}

fn service_of<T: Debug + ZeroCopySend + Message>(
    node: &CbrcNode,
    instance: &str,
    topic: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>, IpcError> {
    let name = service_name(instance, topic)?;
    let q = qos(topic);
    let sn: ServiceName = name.as_str().try_into().map_err(|e| iox("service name", &name, e))?;
    node.service_builder(&sn)
        .publish_subscribe::<T>()
        .max_publishers(q.max_publishers)
        .max_subscribers(q.max_subscribers)
        .history_size(q.history_size)
        .subscriber_max_buffer_size(q.subscriber_buffer)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| iox("open service", &name, e))
}

/// A publisher of `T` on `cbrc/<instance>/<topic>`.
pub fn publisher<T: Debug + ZeroCopySend + Message>(
    node: &CbrcNode,
    instance: &str,
    topic: &str,
) -> Result<Pub<T>, IpcError> {
    let svc = service_of::<T>(node, instance, topic)?;
    svc.publisher_builder().create().map_err(|e| iox("create publisher", topic, e))
}

/// How many subscribers `cbrc/<instance>/<topic>` has now (those of dead processes cleaned
/// up first): 0 says nothing would receive what is published there.
pub fn subscriber_count<T: Debug + ZeroCopySend + Message>(
    node: &CbrcNode,
    instance: &str,
    topic: &str,
) -> Result<usize, IpcError> {
    cleanup_dead_nodes(node);
    Ok(service_of::<T>(node, instance, topic)?.dynamic_config().number_of_subscribers())
}

/// How many publishers `cbrc/<instance>/<topic>` has now (those of dead processes cleaned up
/// first), the caller's own included: on `hal/steps`, one says a HAL runs there.
pub fn publisher_count<T: Debug + ZeroCopySend + Message>(
    node: &CbrcNode,
    instance: &str,
    topic: &str,
) -> Result<usize, IpcError> {
    cleanup_dead_nodes(node);
    Ok(service_of::<T>(node, instance, topic)?.dynamic_config().number_of_publishers())
}

/// A subscriber of `T` on `cbrc/<instance>/<topic>`.
pub fn subscriber<T: Debug + ZeroCopySend + Message>(
    node: &CbrcNode,
    instance: &str,
    topic: &str,
) -> Result<Sub<T>, IpcError> {
    subscriber_with::<T>(node, instance, topic, None)
}

/// A subscriber of `T` on `cbrc/<instance>/<topic>` that takes none of the service's history:
/// every message it receives was sent after it existed (a publisher delivers to the
/// subscribers that exist when it sends). Two of them created one after the other order what
/// they can miss: nothing the second receives was sent before the first existed.
pub fn live_subscriber<T: Debug + ZeroCopySend + Message>(
    node: &CbrcNode,
    instance: &str,
    topic: &str,
) -> Result<Sub<T>, IpcError> {
    subscriber_with::<T>(node, instance, topic, Some(0))
}

/// A subscriber taking `history` samples of the service's history (`None`: the service's).
fn subscriber_with<T: Debug + ZeroCopySend + Message>(
    node: &CbrcNode,
    instance: &str,
    topic: &str,
    history: Option<usize>,
) -> Result<Sub<T>, IpcError> {
    let svc = service_of::<T>(node, instance, topic)?;
    let builder = svc.subscriber_builder();
    let builder = match history {
        Some(h) => builder.history_request(h),
        None => builder,
    };
    builder.create().map_err(|e| iox("create subscriber", topic, e))
}

fn command_service(
    node: &CbrcNode,
    instance: &str,
    topic: &str,
) -> Result<iceoryx2::service::port_factory::request_response::PortFactory<Svc, Command, (), CommandReply, ()>, IpcError>
{
    let name = service_name(instance, topic)?;
    let sn: ServiceName = name.as_str().try_into().map_err(|e| iox("service name", &name, e))?;
    node.service_builder(&sn)
        .request_response::<Command, CommandReply>()
        .max_servers(2)
        .max_clients(8)
        .max_active_requests_per_client(4)
        .max_response_buffer_size(4)
        // A reply never waits for a slow client: the HAL answers inside its control loop.
        // (iceoryx2's default, stated here so that a configuration file cannot change it.)
        .enable_safe_overflow_for_responses(true)
        .open_or_create()
        .map_err(|e| iox("open command service", &name, e))
}

/// The command server of `cbrc/<instance>/<topic>` (`cmd/hal` or `cmd/planner`).
pub fn command_server(node: &CbrcNode, instance: &str, topic: &str) -> Result<CmdServer, IpcError> {
    command_service(node, instance, topic)?
        .server_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| iox("create server", topic, e))
}

/// A command client of `cbrc/<instance>/<topic>`.
pub fn command_client(node: &CbrcNode, instance: &str, topic: &str) -> Result<CmdClient, IpcError> {
    command_service(node, instance, topic)?.client_builder().create().map_err(|e| iox("create client", topic, e))
}

/// Removes the resources of nodes whose processes died (a supervisor must have reaped them).
pub fn cleanup_dead_nodes(node: &CbrcNode) {
    let _ = node.try_cleanup_dead_nodes();
}

/// Names of the live services of an instance (`cbrc/<instance>/...`).
pub fn services_of(instance: &str) -> Vec<String> {
    quiet();
    let prefix = format!("cbrc/{instance}/");
    let mut out = Vec::new();
    let _ = Svc::list(Config::global_config(), |s| {
        let name = s.static_details.name().to_string();
        if name.starts_with(&prefix) {
            out.push(name);
        }
        CallbackProgression::Continue
    });
    out
}

static TERMINATE: AtomicBool = AtomicBool::new(false);

extern "C" fn on_termination(_sig: libc::c_int) {
    TERMINATE.store(true, Ordering::SeqCst);
}

/// Installs SIGINT, SIGTERM and SIGHUP handlers that only set a flag; returns the flag's reader.
///
/// SIGHUP is a stop like the others: it comes when the terminal a supervisor runs on closes, and
/// to a process group left orphaned with a stopped member when its supervisor dies (with
/// SIGCONT). Its default action ends a process at once, which for the HAL meant axes left at
/// speed (steps lost, the MCU's watchdog latching) instead of brought to rest.
pub fn install_termination_flag() -> fn() -> bool {
    let handler = on_termination as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
        libc::signal(libc::SIGHUP, handler);
    }
    || TERMINATE.load(Ordering::SeqCst)
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbrc_shm_schema::{topic, HalSteps};

    fn unique_instance(tag: &str) -> String {
        format!("t{}{tag}", std::process::id())
    }

    #[test]
    fn publish_and_receive_in_one_process_and_clean_up() {
        let inst = unique_instance("pr");
        {
            let node = node("cbrc-ipc-test").unwrap();
            let p = publisher::<HalSteps>(&node, &inst, topic::HAL_STEPS).unwrap();
            let s = subscriber::<HalSteps>(&node, &inst, topic::HAL_STEPS).unwrap();
            let msg = HalSteps { seq: 42, steps: [1, -2], ..Default::default() };
            p.send_copy(msg).unwrap();
            let got = s.receive().unwrap().expect("a sample");
            assert_eq!(*got, msg);
            assert_eq!(services_of(&inst), vec![format!("cbrc/{inst}/hal/steps")]);
        }
        assert!(services_of(&inst).is_empty(), "services removed with their last port");
    }

    /// A late subscriber gets the service's history (the last message); a live one only what
    /// is sent after it exists.
    #[test]
    fn a_live_subscriber_takes_no_history() {
        let inst = unique_instance("live");
        let node = node("cbrc-ipc-test-live").unwrap();
        let p = publisher::<HalSteps>(&node, &inst, topic::HAL_STEPS).unwrap();
        p.send_copy(HalSteps { seq: 1, ..Default::default() }).unwrap();
        let late = subscriber::<HalSteps>(&node, &inst, topic::HAL_STEPS).unwrap();
        let live = live_subscriber::<HalSteps>(&node, &inst, topic::HAL_STEPS).unwrap();
        p.send_copy(HalSteps { seq: 2, ..Default::default() }).unwrap();
        let drain = |s: &Sub<HalSteps>| std::iter::from_fn(|| s.receive().unwrap().map(|m| m.seq)).collect::<Vec<_>>();
        assert_eq!(drain(&late), [1, 2]);
        assert_eq!(drain(&live), [2]);
    }

    #[test]
    fn commands_round_trip() {
        let inst = unique_instance("cmd");
        let node = node("cbrc-ipc-test-cmd").unwrap();
        let server = command_server(&node, &inst, topic::CMD_HAL).unwrap();
        let client = command_client(&node, &inst, topic::CMD_HAL).unwrap();
        let pending = client.send_copy(Command { kind: 4, request_id: 9, ..Default::default() }).unwrap();
        let req = server.receive().unwrap().expect("a request");
        assert_eq!(req.request_id, 9);
        req.send_copy(CommandReply { request_id: 9, accepted: 1, ..Default::default() }).unwrap();
        drop(req);
        let reply = pending.receive().unwrap().expect("a reply");
        assert_eq!(reply.accepted, 1);
    }

    #[test]
    fn instance_names_are_checked() {
        assert!(instance(Some("ok_1")).is_ok());
        assert!(instance(Some("no/slash")).is_err());
    }
}
