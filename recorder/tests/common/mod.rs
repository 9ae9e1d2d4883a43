//! Helpers of the recorder's end-to-end tests: unique instance names, the recorder child
//! with a kill-and-reap guard, a publishing node, and checks that nothing of an instance
//! remains in shared memory.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use cbrc_recorder::open_topic;
use cbrc_recorder::topics::recorded_topics;
use cbrc_recorder::wire::Recordable;
use iceoryx2::node::{Node, NodeBuilder, NodeView};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::port_factory::PortFactory as _;

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// A unique instance name for this test: `t<pid>x<counter>`.
pub fn unique_instance() -> String {
    format!("t{}x{}", std::process::id(), COUNTER.fetch_add(1, Ordering::SeqCst))
}

/// `CLOCK_MONOTONIC` ns.
pub fn now_ns() -> u64 {
    cbrc_recorder::recorder::monotonic_ns()
}

/// The recorder child process; killed and reaped on drop.
pub struct RecorderChild {
    child: Option<Child>,
    pub stderr_path: PathBuf,
}

impl RecorderChild {
    /// Starts `cbrc-recorder --instance <instance> --out <out> --flush-ms <flush_ms>`.
    pub fn start(instance: &str, out: &Path, flush_ms: u64, dir: &Path) -> Self {
        let stderr_path = dir.join("recorder.stderr");
        let stderr = std::fs::File::create(&stderr_path).expect("stderr file");
        let child = Command::new(env!("CARGO_BIN_EXE_cbrc-recorder"))
            .args(["--instance", instance, "--out"])
            .arg(out)
            .args(["--flush-ms", &flush_ms.to_string()])
            .current_dir(dir)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .expect("start cbrc-recorder");
        Self { child: Some(child), stderr_path }
    }

    /// The child's pid.
    pub fn pid(&self) -> i32 {
        self.child.as_ref().map(|c| c.id() as i32).unwrap_or(0)
    }

    /// Sends a signal.
    pub fn signal(&self, signal: i32) {
        if let Some(c) = &self.child {
            // SAFETY: plain kill(2) on our own child's pid.
            let rc = unsafe { libc::kill(c.id() as i32, signal) };
            assert_eq!(rc, 0, "kill({}, {signal})", c.id());
        }
    }

    /// Waits for the child to exit (and reaps it), at most `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let deadline = Instant::now() + timeout;
        let child = self.child.as_mut().expect("child");
        loop {
            if let Some(status) = child.try_wait().expect("try_wait") {
                self.child = None;
                return status;
            }
            assert!(Instant::now() < deadline, "cbrc-recorder did not exit within {timeout:?}: {}", self.stderr());
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Whether the child has exited (it is then reaped).
    pub fn exited(&mut self) -> Option<ExitStatus> {
        let status = self.child.as_mut()?.try_wait().expect("try_wait");
        if status.is_some() {
            self.child = None;
        }
        status
    }

    /// What the child wrote to stderr so far.
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }
}

impl Drop for RecorderChild {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The test's own node.
pub fn test_node() -> Node<ipc::Service> {
    iceoryx2::prelude::set_log_level(LogLevel::Error);
    NodeBuilder::new()
        .name(&NodeName::new("cbrc-recorder-test").expect("node name"))
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("test node")
}

/// A service and a publisher of one topic.
pub struct Pub<T: Recordable + ZeroCopySend> {
    pub publisher: Publisher<ipc::Service, T, ()>,
    pub service: PortFactory<ipc::Service, T, ()>,
    pub seq: u64,
    pub sent: Vec<T>,
}

impl<T: Recordable + ZeroCopySend> Pub<T> {
    /// Opens the topic (with the recorder's QoS) and creates a publisher.
    pub fn new(node: &Node<ipc::Service>, instance: &str, topic: &str) -> Self {
        let service = open_topic::<T, ipc::Service>(node, instance, topic).expect("open topic");
        let publisher = service.publisher_builder().create().expect("publisher");
        Self { publisher, service, seq: 0, sent: Vec::new() }
    }

    /// Number of subscribers the service has now.
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Sends `value` and keeps a copy.
    pub fn send(&mut self, value: T) {
        self.publisher.send_copy(value).expect("send");
        self.sent.push(value);
    }
}

/// Waits until `connected()` holds, at most 20 s.
pub fn wait_until(what: &str, mut connected: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !connected() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Asserts that no service of `instance` exists any more, that no node of process `pid` is
/// listed, and that no file of the shared-memory and iceoryx2 directories names the instance.
pub fn assert_instance_gone(instance: &str, pid: i32) {
    let config = Config::global_config();
    for spec in recorded_topics() {
        let name = cbrc_shm_schema::service_name(instance, spec.topic).unwrap();
        let sn = ServiceName::new(&name).unwrap();
        let exists = ipc::Service::does_exist(&sn, config, MessagingPattern::PublishSubscribe).expect("does_exist");
        assert!(!exists, "service {name} still exists");
    }
    let mut stale = Vec::new();
    Node::<ipc::Service>::list(config, |state| {
        let details = match &state {
            NodeState::Alive(v) => v.details().clone(),
            NodeState::Dead(v) => v.details().clone(),
            _ => None,
        };
        if let Some(d) = details {
            if d.process_id().value() == pid {
                stale.push(format!("{:?}", state.node_id()));
            }
        }
        CallbackProgression::Continue
    })
    .expect("node list");
    assert!(stale.is_empty(), "nodes of the recorder (pid {pid}) remain: {stale:?}");
    for dir in ["/dev/shm", "/tmp/iceoryx2"] {
        let hits = find_names(Path::new(dir), instance);
        assert!(hits.is_empty(), "files naming {instance} remain: {hits:?}");
    }
}

fn find_names(dir: &Path, needle: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else { return out };
    for e in entries.flatten() {
        let p = e.path();
        if p.file_name().is_some_and(|n| n.to_string_lossy().contains(needle)) {
            out.push(p.clone());
        }
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            out.extend(find_names(&p, needle));
        }
    }
    out
}
