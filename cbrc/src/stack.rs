//! The stack as a user runs it: `cbrc up` starts and supervises the processes,
//! `cbrc down`, `cbrc status`, `cbrc move`, `cbrc stop`, `cbrc estop`, `cbrc reset`
//! talk to a running stack through iceoryx2 and the supervisor's state file, or, for a stack no
//! supervisor runs (systemd units, processes started by hand), through what [`locate`] finds of
//! the instance: its processes in `/proc`, servers on its command services.
//!
//! The supervisor (`cbrc up`) spawns each process as a child (binaries found next to
//! the `cbrc` executable), reaps them, restarts one that died with exponential backoff
//! (0.5 s doubling to 10 s, reset after 30 s of uptime), kills one that is alive but not
//! responding (silent for [`crate::hang::HANG_KILL_AFTER`], see `crate::hang` and [`watch_hang`])
//! so that the same path restarts it, cleans up the iceoryx2
//! resources of dead nodes, and prints one status line a second (through the non-blocking
//! `cbrc_ipc::stderr_log`, so a stderr nobody reads does not stop it). On SIGINT/SIGTERM
//! it stops the HAL first (which brings the axes to rest), then the planner and the
//! estimator, and the recorder last, so the log holds the whole shutdown.
//! Its state file, `<runtime dir>/cbrc-<instance>.json`, names the supervisor's and
//! the children's pids for `down` and `status`. Beside it, per instance and for one run:
//! `cbrc-<instance>.lock` (the supervisor's hold), `cbrc-<instance>.recorder-ready` (the
//! recorder's sign that it subscribed) and `cbrc-<instance>.planner.json` (the planner's live
//! parameters, last plan id and last plan, which a restarted planner resumes). A `cbrc up` that
//! fails at start stops the processes it started and removes these files and its state file. `cbrc up` removes stale
//! ones at a fresh start and all of them at its end; `cbrc down` after a killed supervisor.
//!
//! A killed supervisor's children get SIGTERM at once (`PR_SET_PDEATHSIG`): the HAL brakes and
//! exits, the recorder records on until the HAL has exited (see `cbrc-recorder`). Until they
//! have, they still run on the instance's services: a new `cbrc up` waits for the ones its state
//! file names ([`ORPHAN_EXIT_WAIT`]; a pid is theirs only if `/proc` shows the same binary and
//! instance, see [`orphan_of`]) and refuses while one is left; `cbrc down` stops them in the
//! supervisor's order (SIGTERM, a HAL killed only after [`ORPHAN_HAL_KILL_AFTER`]).

use crate::hang::{Action, SignOfLife, Watch};
use anyhow::{anyhow, bail, Context, Result};
use cbrc_hal::timing::monotonic_ns;
use cbrc_ipc::say;
use cbrc_shm_schema::{
    command, get_text, topic, Command, CommandReply, EstimatorState, HalState, HalStatus, HalSteps, PlannerStatus,
    Trajectory,
};
use clap::Args;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Options naming the instance.
#[derive(Debug, Args, Clone)]
pub struct InstanceArgs {
    /// Instance name (services cbrc/<instance>/...); default $CBRC_INSTANCE or crane0.
    #[arg(long)]
    pub instance: Option<String>,
}

/// Arguments of `cbrc up`.
#[derive(Debug, Args, Clone)]
pub struct UpArgs {
    #[command(flatten)]
    pub inst: InstanceArgs,
    /// Crane configuration (TOML); default: the embedded prototype.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// HAL backend: sim (the simulated crane), serial (the crane's MCU on --port, the OpenScale
    /// boards on --load-cell) or serial-emu (the serial backend over a pty to cbrc-mcu-emu, whose
    /// motors drive the simulated crane).
    #[arg(long, default_value = "sim")]
    pub backend: String,
    #[command(flatten)]
    pub serial: SerialArgs,
    /// Record every topic to this MCAP file (starts cbrc-recorder).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// No live status line.
    #[arg(long)]
    pub quiet: bool,
}

/// The HAL's serial-backend options (`cbrc-hal --help`), for `cbrc up --backend serial` and
/// `cbrc services install --backend serial`: checked here, then passed to `cbrc-hal` as given
/// (an option not given keeps the HAL's default).
#[derive(Debug, Args, Clone, Default)]
pub struct SerialArgs {
    /// --backend serial: the MCU's port (e.g. /dev/ttyACM0; `cbrc ports` lists them).
    #[arg(long, value_name = "PATH")]
    pub port: Option<PathBuf>,
    /// --backend serial: the MCU's baud rate (the HAL's default: 250000).
    #[arg(long)]
    pub baud: Option<u32>,
    /// --backend serial: wait after opening the MCU port, ms (the HAL's default: 1500, the UNO
    /// resets on open; a pty needs 0).
    #[arg(long, value_name = "MS")]
    pub open_delay_ms: Option<u64>,
    /// --backend serial: an OpenScale board's port, one per configured load cell, in order.
    #[arg(long = "load-cell", value_name = "PATH")]
    pub load_cells: Vec<PathBuf>,
    /// --backend serial: the OpenScale boards' baud rate (the HAL's default: 9600).
    #[arg(long)]
    pub load_cell_baud: Option<u32>,
    /// --backend serial: the OpenScale reading with the cable unloaded (board units), for every
    /// cell; default: each cell's `tare` in the configuration.
    #[arg(long, allow_hyphen_values = true)]
    pub load_cell_tare: Option<f64>,
    /// --backend serial: newtons per board unit, for every cell; default: each cell's
    /// `scale_n_per_unit` in the configuration (else the unit's weight).
    #[arg(long, allow_hyphen_values = true)]
    pub load_cell_scale: Option<f64>,
}

impl SerialArgs {
    /// The options given, by name.
    fn given(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        for (given, name) in [
            (self.port.is_some(), "--port"),
            (self.baud.is_some(), "--baud"),
            (self.open_delay_ms.is_some(), "--open-delay-ms"),
            (!self.load_cells.is_empty(), "--load-cell"),
            (self.load_cell_baud.is_some(), "--load-cell-baud"),
            (self.load_cell_tare.is_some(), "--load-cell-tare"),
            (self.load_cell_scale.is_some(), "--load-cell-scale"),
        ] {
            if given {
                v.push(name);
            }
        }
        v
    }

    /// Checks the options against `backend` (`sim`, `serial` or `serial-emu`) and the
    /// configuration's load cells, before anything starts: a HAL that refuses its arguments would
    /// be restarted for ever. With `ports_present`, each port must exist and be a character
    /// device (`cbrc up`; `cbrc services install` writes units for a board that may not be
    /// plugged in yet).
    pub fn check(&self, backend: &str, configured_cells: usize, ports_present: bool) -> Result<()> {
        let given = self.given();
        if backend != "serial" {
            if !given.is_empty() {
                let why = if backend == "serial-emu" {
                    "--backend serial-emu starts cbrc-mcu-emu and uses its ports"
                } else {
                    "the sim backend has no serial ports"
                };
                bail!(
                    "{} {} only for --backend serial ({why})",
                    given.join(", "),
                    if given.len() == 1 { "is" } else { "are" }
                );
            }
            return Ok(());
        }
        let Some(port) = &self.port else {
            bail!("--backend serial needs --port PATH, the MCU's serial port (e.g. /dev/ttyACM0; `cbrc ports` lists them)");
        };
        for (flag, baud) in [("--baud", self.baud), ("--load-cell-baud", self.load_cell_baud)] {
            if let Some(b) = baud {
                if cbrc_hal::serial_backend::check_baud("", b).is_err() {
                    bail!(
                        "{flag} {b} is out of range: allowed {} to {}",
                        cbrc_hal::serial_backend::BAUD_MIN,
                        cbrc_hal::serial_backend::BAUD_MAX
                    );
                }
            }
        }
        if !self.load_cells.is_empty() && self.load_cells.len() != configured_cells {
            bail!(
                "--load-cell given {}: the configuration has {} (one OpenScale port per configured load cell, in order)",
                cbrc_model::num::count(self.load_cells.len(), "time"),
                cbrc_model::num::count(configured_cells, "load cell")
            );
        }
        let cal = cbrc_hal::openscale::Calibration {
            tare: self.load_cell_tare.unwrap_or(0.0),
            scale_n_per_unit: self.load_cell_scale,
        };
        cal.validate().map_err(|e| anyhow!("--load-cell-tare/--load-cell-scale: {e}"))?;
        if ports_present {
            cbrc_hal::serial_backend::check_port_path("MCU", port)?;
            for p in &self.load_cells {
                cbrc_hal::serial_backend::check_port_path("load-cell", p)?;
            }
        }
        Ok(())
    }

    /// The `cbrc-hal` arguments of `--backend serial` with these options.
    pub fn hal_args(&self) -> Vec<String> {
        let mut v = vec!["--backend".to_string(), "serial".to_string()];
        let mut opt = |name: &str, value: String| v.extend([name.to_string(), value]);
        if let Some(p) = &self.port {
            opt("--port", p.display().to_string());
        }
        if let Some(b) = self.baud {
            opt("--baud", b.to_string());
        }
        if let Some(d) = self.open_delay_ms {
            opt("--open-delay-ms", d.to_string());
        }
        for p in &self.load_cells {
            opt("--load-cell", p.display().to_string());
        }
        if let Some(b) = self.load_cell_baud {
            opt("--load-cell-baud", b.to_string());
        }
        if let Some(t) = self.load_cell_tare {
            opt("--load-cell-tare", t.to_string());
        }
        if let Some(s) = self.load_cell_scale {
            opt("--load-cell-scale", s.to_string());
        }
        v
    }
}

/// The supervisor's state file.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StateFile {
    /// Supervisor pid.
    pub supervisor_pid: u32,
    /// Instance.
    pub instance: String,
    /// Children: name and pid (a new `cbrc up` and `cbrc down` look for them when this
    /// supervisor has died).
    pub processes: Vec<ProcEntry>,
    /// Recording file, if any.
    pub record: Option<String>,
}

/// One supervised process.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProcEntry {
    /// Binary name (the file name of its executable, e.g. `cbrc-hal`).
    pub name: String,
    /// Current pid; 0 while the process is down (waiting for its restart).
    pub pid: u32,
    /// Restarts so far.
    pub restarts: u32,
    /// Set while the supervisor finds the process alive but not responding (`crate::hang`): the
    /// CLOCK_MONOTONIC time (ns) its silence began (its last sample, or the start of a stop), so
    /// `cbrc status` gives its length. Absent otherwise, and in state files of earlier runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub not_responding_since_ns: Option<u64>,
}

/// Where the state file of an instance lives.
pub fn state_path(instance: &str) -> PathBuf {
    let dir = std::env::var_os("XDG_RUNTIME_DIR").map(PathBuf::from).unwrap_or_else(std::env::temp_dir);
    dir.join(format!("cbrc-{instance}.json"))
}

/// The supervisor's hold on its instance: an exclusive `flock` on `cbrc-<instance>.lock` next
/// to the state file, for as long as `cbrc up` runs (the kernel releases it when the process
/// ends, however it ends). Two `cbrc up` of one instance started together both passed the
/// state-file check and ran two HALs on the same topics; the second now stops at the lock.
struct InstanceLock {
    path: PathBuf,
    _file: std::fs::File,
}

impl InstanceLock {
    fn take(instance: &str) -> Result<InstanceLock> {
        use std::os::unix::fs::MetadataExt;
        use std::os::unix::io::AsRawFd;
        let path = state_path(instance).with_extension("lock");
        loop {
            let file = std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .read(true)
                .write(true)
                .open(&path)
                .with_context(|| format!("cannot open the instance lock {}", path.display()))?;
            // SAFETY: flock on a descriptor this function owns.
            if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::WouldBlock {
                    bail!(
                        "a stack is already running or starting for instance {instance} (another cbrc up holds {})",
                        path.display()
                    );
                }
                return Err(crate::SystemError(format!("cannot lock {}: {e}", path.display())).into());
            }
            // The previous holder removes the file as it ends: locked but unlinked, try again.
            let same = match (file.metadata(), std::fs::metadata(&path)) {
                (Ok(a), Ok(b)) => a.ino() == b.ino() && a.dev() == b.dev(),
                _ => false,
            };
            if same {
                return Ok(InstanceLock { path, _file: file });
            }
        }
    }
}

impl Drop for InstanceLock {
    fn drop(&mut self) {
        // Removed while still locked (the descriptor closes after this), so nobody else can
        // have locked this file meanwhile.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The file the recorder creates once it subscribes to every topic (see [`up`]).
fn recorder_ready_path(instance: &str) -> PathBuf {
    state_path(instance).with_extension("recorder-ready")
}

/// The planner's state of the current run (its `--state-file`): the live parameters and the
/// last plan id, which a planner the supervisor restarts resumes.
pub fn planner_state_path(instance: &str) -> PathBuf {
    state_path(instance).with_extension("planner.json")
}

/// Removes the files of one run of an instance other than the state file and the lock: the
/// recorder's ready file and the planner's state (and its temporary file).
fn remove_run_files(instance: &str) {
    let planner = planner_state_path(instance);
    let mut tmp = planner.clone().into_os_string();
    tmp.push(".tmp");
    for p in [recorder_ready_path(instance), planner, PathBuf::from(tmp)] {
        let _ = std::fs::remove_file(p);
    }
}

/// Whether process `pid` runs: it exists and has not exited (a zombie, `Z` in `/proc`, has
/// exited and waits only for its parent to reap it: a supervisor killed under a parent that
/// does not reap is gone, not running). 0, the pid of a process waiting for its restart, never
/// runs (`kill(0, 0)` would ask about the caller's process group).
fn alive(pid: u32) -> bool {
    // SAFETY: signal 0 only checks for the process's existence.
    pid != 0 && unsafe { libc::kill(pid as libc::pid_t, 0) == 0 } && !matches!(proc_state(pid), Some('Z' | 'X'))
}

/// The state of an instance whose supervisor is gone (a state file left by a killed `cbrc
/// up`), if that is what there is.
fn dead_supervisor(instance: &str) -> Option<StateFile> {
    let text = std::fs::read_to_string(state_path(instance)).ok()?;
    let st: StateFile = serde_json::from_str(&text).ok()?;
    (!alive(st.supervisor_pid)).then_some(st)
}

/// How long a new `cbrc up` waits for the processes of a killed supervisor to exit before it
/// refuses: 15 s. They got SIGTERM when the supervisor died: the HAL brakes to rest (a few
/// seconds at most) and exits, the recorder then finishes its file (it waits for the HAL at
/// most its own 10 s grace period, `cbrc-recorder`'s `ORPHAN_GRACE`), the others exit at once.
pub const ORPHAN_EXIT_WAIT: Duration = Duration::from_secs(15);

/// How long `cbrc down` waits for an orphaned HAL to stop after its SIGTERM before it kills it
/// (SIGKILL): 30 s, ten times the longest braking, so that a HAL still bringing the axes to
/// rest is never killed mid-brake; only one that cannot stop (hung) is.
pub const ORPHAN_HAL_KILL_AFTER: Duration = Duration::from_secs(30);

/// How long `cbrc down` waits for an orphaned estimator, planner or emulator after its SIGTERM,
/// and for an orphaned recorder after the HAL is gone, before it kills it: 15 s, as the
/// supervisor's own shutdown.
const ORPHAN_KILL_AFTER: Duration = Duration::from_secs(15);

/// The one-letter state of process `pid` (`/proc/<pid>/stat`: `R`, `S`, `T`, `Z`, ...).
fn proc_state(pid: u32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // "pid (comm) S ...": the comm may hold spaces and parentheses; the state follows the last ')'.
    stat.rsplit_once(')').and_then(|(_, rest)| rest.trim_start().chars().next())
}

/// Whether process `pid` is still `entry` of `instance` as a dead supervisor's state file
/// recorded it: alive and not a zombie, its executable's file name `entry.name`
/// (`/proc/<pid>/exe`, whose " (deleted)" suffix a rebuilt binary gets is dropped; where the
/// link cannot be read, `/proc/<pid>/comm`, which holds the first 15 bytes of the name), and
/// `--instance <instance>` in its command line (every supervised process gets it). So a pid the
/// kernel has given to another process since, another instance's process among them, is not
/// taken for the orphan.
fn orphan_of(entry: &ProcEntry, instance: &str) -> bool {
    if !alive(entry.pid) {
        return false;
    }
    let pid = entry.pid;
    let same_binary = match std::fs::read_link(format!("/proc/{pid}/exe")) {
        Ok(exe) => {
            let name = exe.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            name.strip_suffix(" (deleted)").unwrap_or(&name) == entry.name
        }
        Err(_) => std::fs::read_to_string(format!("/proc/{pid}/comm")).is_ok_and(|comm| {
            let comm = comm.trim_end_matches('\n');
            !comm.is_empty() && entry.name.as_bytes().starts_with(comm.as_bytes())
        }),
    };
    if !same_binary {
        return false;
    }
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
    let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
    args.windows(2).any(|w| w[0] == b"--instance" && w[1] == instance.as_bytes())
}

/// The processes of a dead supervisor's state file `st` that still run (see [`orphan_of`]).
fn orphans(st: &StateFile) -> Vec<ProcEntry> {
    st.processes.iter().filter(|p| orphan_of(p, &st.instance)).cloned().collect()
}

/// The binaries of a stack, in the supervisor's start order (the emulator first).
const STACK_BINARIES: [&str; 5] = ["cbrc-mcu-emu", "cbrc-recorder", "cbrc-hal", "cbrc-estimator", "cbrc-planner"];

/// The file name of process `pid`'s executable (`/proc/<pid>/exe`, its " (deleted)" suffix
/// dropped), else its `/proc/<pid>/comm` (another user's process: the link needs ptrace rights).
fn binary_name(pid: u32) -> Option<String> {
    match std::fs::read_link(format!("/proc/{pid}/exe")) {
        Ok(exe) => {
            let name = exe.file_name()?.to_string_lossy().into_owned();
            Some(name.strip_suffix(" (deleted)").unwrap_or(&name).to_string())
        }
        Err(_) => {
            std::fs::read_to_string(format!("/proc/{pid}/comm")).ok().map(|c| c.trim_end_matches('\n').to_string())
        }
    }
}

/// The instance process `pid` runs for, as it resolves it: `--instance NAME` (or
/// `--instance=NAME`) in its command line, else `CBRC_INSTANCE` in its environment (readable for
/// one's own processes), else the default instance; with `explicit`, only the command line's
/// (`cbrc-mcu-emu` publishes on an instance only when given one).
fn instance_of_pid(pid: u32, explicit: bool) -> Option<String> {
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
    if let Some(w) = args.windows(2).find(|w| w[0] == b"--instance") {
        return Some(String::from_utf8_lossy(w[1]).into_owned());
    }
    if let Some(v) = args.iter().find_map(|a| a.strip_prefix(b"--instance=")) {
        return Some(String::from_utf8_lossy(v).into_owned());
    }
    if explicit {
        return None;
    }
    let env = std::fs::read(format!("/proc/{pid}/environ")).unwrap_or_default();
    let key = format!("{}=", cbrc_ipc::INSTANCE_ENV);
    let from_env = env.split(|b| *b == 0).find_map(|e| e.strip_prefix(key.as_bytes()));
    Some(from_env.map_or(cbrc_shm_schema::DEFAULT_INSTANCE.to_string(), |v| String::from_utf8_lossy(v).into_owned()))
}

/// Every process of `instance` that runs now, whoever started it (`cbrc up`, systemd, a shell):
/// a stack binary ([`STACK_BINARIES`], by [`binary_name`]) whose instance ([`instance_of_pid`])
/// is `instance`, alive and not a zombie; in start order, then by pid.
pub fn instance_processes(instance: &str) -> Vec<ProcEntry> {
    let me = std::process::id();
    let mut found: Vec<(usize, ProcEntry)> = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else { return Vec::new() };
    for entry in dir.flatten() {
        let Some(pid) = entry.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else { continue };
        if pid == me {
            continue;
        }
        let Some(name) = binary_name(pid) else { continue };
        let Some(rank) = STACK_BINARIES.iter().position(|b| *b == name) else { continue };
        if instance_of_pid(pid, name == "cbrc-mcu-emu").as_deref() == Some(instance) && alive(pid) {
            let p = ProcEntry { name, pid, restarts: 0, not_responding_since_ns: None };
            found.push((rank, p));
        }
    }
    found.sort_by_key(|(rank, p)| (*rank, p.pid));
    found.into_iter().map(|(_, p)| p).collect()
}

/// The systemd unit process `pid` runs in, and whether it is a user unit: the last component
/// of its cgroup (`/proc/<pid>/cgroup`) when that is a `.service` (`/user@` in the path: a user
/// manager's).
fn systemd_unit(pid: u32) -> Option<(String, bool)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/cgroup")).ok()?;
    text.lines().find_map(|l| {
        let path = l.splitn(3, ':').nth(2)?;
        let unit = path.rsplit('/').next()?;
        unit.ends_with(".service").then(|| (unit.to_string(), path.contains("/user@")))
    })
}

/// Whether `cbrc/<instance>/<topic>`, a command service, exists with a server now (the servers
/// of dead processes cleaned up first). Opens the service only if it exists: never creates it.
fn has_command_server(instance: &str, topic_name: &str) -> bool {
    use iceoryx2::prelude::PortFactory as _;
    let Ok(node) = cbrc_ipc::node(&format!("cbrc-probe-{}", std::process::id())) else { return false };
    cbrc_ipc::cleanup_dead_nodes(&node);
    let Ok(name) = cbrc_shm_schema::service_name(instance, topic_name) else { return false };
    let sn: iceoryx2::prelude::ServiceName = match name.as_str().try_into() {
        Ok(sn) => sn,
        Err(_) => return false,
    };
    match node.service_builder(&sn).request_response::<Command, CommandReply>().open() {
        Ok(service) => service.dynamic_config().number_of_servers() > 0,
        Err(_) => false,
    }
}

/// The stack of an instance as the commands find it.
pub enum Located {
    /// Run by a live supervisor (`cbrc up`): its state file.
    Supervised(StateFile),
    /// Run without one: started by the units of `cbrc services install`, by hand, or left by a
    /// killed supervisor.
    Unsupervised(Unsupervised),
}

/// An instance whose processes run without a live `cbrc up`.
pub struct Unsupervised {
    /// Why there is no supervisor: no state file, or its supervisor gone.
    pub why: String,
    /// Its processes found in `/proc` (none when they run where this process cannot see them,
    /// yet a command service of the instance has a server).
    pub procs: Vec<ProcEntry>,
}

impl Unsupervised {
    /// The units of its processes: (unit, user unit) of each process in one, in its order.
    fn units(&self) -> Vec<(String, bool)> {
        self.procs.iter().filter_map(|p| systemd_unit(p.pid)).collect()
    }

    /// How to stop it: the target of the units of `cbrc services install`, or by hand.
    fn how_to_stop(&self, instance: &str) -> String {
        let units = self.units();
        let user = if units.iter().any(|(_, u)| *u) { " --user" } else { "" };
        let by_hand = format!(
            "stop them with SIGTERM in this order: the HAL first (it brings the axes to rest: kill -TERM {}), then \
             the estimator and the planner, the recorder last; `cbrc estop --instance {instance}` stops the motors at once",
            self.procs.iter().find(|p| p.name == "cbrc-hal").map_or("<pid of cbrc-hal>".to_string(), |p| p.pid.to_string())
        );
        if units.is_empty() {
            format!(
                "if they are the units of `cbrc services install`: systemctl stop cbrc-{instance}.target (systemctl \
                 --user for user units), which stops them in order; if they were started by hand, {by_hand}"
            )
        } else {
            let names: Vec<&str> = units.iter().map(|(u, _)| u.as_str()).collect();
            format!(
                "they run as systemd units ({}): systemctl{user} stop cbrc-{instance}.target stops them in order (a unit \
                 stopped alone with systemctl{user} stop is not restarted)",
                names.join(", ")
            )
        }
    }
}

/// The stack of `instance`: the supervisor's if one runs ([`running`]), else the instance's
/// processes found in `/proc` ([`instance_processes`]) or, if none is seen, a server on one of
/// `servers` (command services: `cmd/hal`, `cmd/planner`). With none of these nothing of the
/// instance runs, and the error is [`running`]'s.
pub fn locate(instance: &str, servers: &[&str]) -> Result<Located> {
    let err = match running(instance) {
        Ok(st) => return Ok(Located::Supervised(st)),
        Err(e) => e,
    };
    let procs = instance_processes(instance);
    if procs.is_empty() && !servers.iter().any(|t| has_command_server(instance, t)) {
        return Err(err);
    }
    let path = state_path(instance);
    let why = match std::fs::read_to_string(&path).ok().and_then(|t| serde_json::from_str::<StateFile>(&t).ok()) {
        Some(st) => format!("its supervisor (pid {}) is gone", st.supervisor_pid),
        None => format!("no {}", path.display()),
    };
    Ok(Located::Unsupervised(Unsupervised { why, procs }))
}

/// "cbrc-hal (pid 123), cbrc-recorder (pid 124)".
fn named_pids(procs: &[ProcEntry]) -> String {
    procs.iter().map(|p| format!("{} (pid {})", p.name, p.pid)).collect::<Vec<_>>().join(", ")
}

/// Before a new `cbrc up` of `instance` starts anything: waits up to [`ORPHAN_EXIT_WAIT`] for the
/// processes a killed supervisor left (its state file `st`) to exit, and refuses, naming them,
/// if any is left: a second HAL would drive the same services as the one still running.
fn wait_for_orphans(instance: &str, st: &StateFile) -> Result<()> {
    let mut left = orphans(st);
    if left.is_empty() {
        return Ok(());
    }
    say!(
        "cbrc up: instance {instance}: the supervisor (pid {}) was killed and its processes got SIGTERM; \
         waiting up to {} s for {} to exit",
        st.supervisor_pid,
        ORPHAN_EXIT_WAIT.as_secs(),
        named_pids(&left)
    );
    let t0 = Instant::now();
    while !left.is_empty() && t0.elapsed() < ORPHAN_EXIT_WAIT {
        std::thread::sleep(Duration::from_millis(50));
        left = orphans(st);
    }
    if left.is_empty() {
        return Ok(());
    }
    bail!(
        "instance {instance}: {} of the killed supervisor (pid {}) still {} {} s after its SIGTERM; \
         a new stack would run beside it on the same services. `cbrc down --instance {instance}` stops it \
         (SIGTERM; a HAL is killed only if it has not stopped after {} s), then start again",
        named_pids(&left),
        st.supervisor_pid,
        if left.len() == 1 { "runs" } else { "run" },
        ORPHAN_EXIT_WAIT.as_secs(),
        ORPHAN_HAL_KILL_AFTER.as_secs()
    )
}

/// What `cbrc down` did to one process a killed supervisor left.
#[derive(Debug, Clone, Serialize)]
struct OrphanStop {
    /// Binary name.
    name: String,
    /// Its pid.
    pid: u32,
    /// `stopped` (it exited), `killed` (SIGKILL after its timeout), `left` (still there).
    outcome: &'static str,
    /// From `cbrc down`'s first signal to it to its end, in s (to the give-up when `left`).
    after_s: f64,
}

/// Waits up to `timeout` for `entry`'s process to be gone; true when it is.
fn orphan_gone_within(entry: &ProcEntry, instance: &str, timeout: Duration) -> bool {
    let t0 = Instant::now();
    while orphan_of(entry, instance) {
        if t0.elapsed() >= timeout {
            return false;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    true
}

fn signal_pid(pid: u32, sig: libc::c_int) {
    // SAFETY: signalling a pid `orphan_of` has just identified as a process of this instance.
    unsafe { libc::kill(pid as libc::pid_t, sig) };
}

/// `cbrc down` after a killed supervisor: stops what its state file `st` names and still runs,
/// in the supervisor's order (HAL, estimator and planner, emulator, recorder last). Each gets
/// SIGTERM and SIGCONT (a stopped process could not act on the SIGTERM; it already got one when
/// the supervisor died, and a second is harmless to all but the recorder), and SIGKILL only if
/// it has not stopped in time: a HAL after [`ORPHAN_HAL_KILL_AFTER`], the others after
/// [`ORPHAN_KILL_AFTER`]. The recorder is not sent a second SIGTERM (which ends it at once,
/// unfinished): it finishes its file once the HAL is gone, so it gets SIGCONT, and SIGTERM only
/// if it has not ended [`ORPHAN_KILL_AFTER`] later.
fn stop_orphans(st: &StateFile) -> Vec<OrphanStop> {
    let order: [&[&str]; 4] =
        [&["cbrc-hal"], &["cbrc-estimator", "cbrc-planner"], &["cbrc-mcu-emu"], &["cbrc-recorder"]];
    let left = orphans(st);
    let mut done = Vec::new();
    for group in order {
        let procs: Vec<&ProcEntry> = left.iter().filter(|p| group.contains(&p.name.as_str())).collect();
        let t0 = Instant::now();
        for p in &procs {
            if p.name != "cbrc-recorder" {
                signal_pid(p.pid, libc::SIGTERM);
            }
            signal_pid(p.pid, libc::SIGCONT);
        }
        for p in procs {
            let timeout = if p.name == "cbrc-hal" { ORPHAN_HAL_KILL_AFTER } else { ORPHAN_KILL_AFTER };
            let gone = |timeout| orphan_gone_within(p, &st.instance, timeout);
            let outcome = if gone(timeout)
                || (p.name == "cbrc-recorder" && {
                    signal_pid(p.pid, libc::SIGTERM);
                    gone(Duration::from_secs(5))
                }) {
                "stopped"
            } else {
                say!(
                    "cbrc down: {} (pid {}) did not stop {:.0} s after SIGTERM; killing it (SIGKILL)",
                    p.name,
                    p.pid,
                    t0.elapsed().as_secs_f64()
                );
                signal_pid(p.pid, libc::SIGKILL);
                if gone(Duration::from_secs(2)) {
                    "killed"
                } else {
                    "left"
                }
            };
            done.push(OrphanStop { name: p.name.clone(), pid: p.pid, outcome, after_s: t0.elapsed().as_secs_f64() });
        }
    }
    done
}

/// The running supervised stack of an instance, or an input error saying none runs ([`locate`]
/// also finds a stack without a supervisor).
pub fn running(instance: &str) -> Result<StateFile> {
    let path = state_path(instance);
    let text = std::fs::read_to_string(&path).map_err(|_| {
        anyhow!("no stack is running for instance {instance} (no {}): start one with cbrc up", path.display())
    })?;
    let st: StateFile =
        serde_json::from_str(&text).map_err(|e| anyhow!("state file {} is not readable: {e}", path.display()))?;
    if !alive(st.supervisor_pid) {
        bail!(
            "no stack is running for instance {instance}: its supervisor (pid {}) is gone; `cbrc down` removes {} \
             and stops any of its processes still running",
            st.supervisor_pid,
            path.display()
        );
    }
    Ok(st)
}

/// The path of a sibling binary of the running `cbrc`.
pub fn sibling_binary(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate the cbrc executable")?;
    let p = exe.parent().map(|d| d.join(name)).unwrap_or_else(|| PathBuf::from(name));
    if p.exists() {
        Ok(p)
    } else {
        Err(crate::SystemError(format!(
            "cannot find {name} next to {}: build the workspace (cargo build --release)",
            exe.display()
        ))
        .into())
    }
}

/// A command for a process the supervisor runs: in a process group of its own, so that a
/// terminal's Ctrl-C (SIGINT to the foreground group) reaches the supervisor alone, which
/// then stops the processes in order (the HAL brings the axes to rest first, the emulator
/// and the recorder stop last: the log holds the braking). Signalled together, the recorder
/// finished before the HAL had braked and the emulated MCU stopped mid-move. Each child also
/// gets SIGTERM should the supervisor die without stopping it (`PR_SET_PDEATHSIG`), so a
/// killed supervisor no longer leaves its processes running.
pub(crate) fn supervised_command(bin: &Path) -> std::process::Command {
    use std::os::unix::process::CommandExt;
    let mut cmd = std::process::Command::new(bin);
    cmd.process_group(0);
    // SAFETY: prctl is async-signal-safe and touches no memory of the parent.
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    cmd
}

struct Supervised {
    name: &'static str,
    args: Vec<String>,
    /// Appended to `args` at a restart (the HAL's `--restarted --last-steps X,Y`).
    restart_args: Vec<String>,
    child: Option<Child>,
    restarts: u32,
    started: Instant,
    restart_at: Option<Instant>,
    backoff: Duration,
    /// Its liveness: the samples it publishes, its `/proc` state (`crate::hang`).
    watch: Watch,
    /// Killed by the supervisor because it did not respond (said at its exit).
    hang_killed: bool,
}

impl Supervised {
    fn spawn(&mut self, quiet: bool) -> Result<()> {
        let bin = sibling_binary(self.name)?;
        // A ready file left by a recorder that was killed is stale: only the one starting now
        // may say it is subscribed.
        if let Some(i) = self.args.iter().position(|a| a == "--ready-file") {
            if let Some(f) = self.args.get(i + 1) {
                let _ = std::fs::remove_file(f);
            }
        }
        let mut cmd = supervised_command(&bin);
        cmd.args(&self.args).args(&self.restart_args).stdin(Stdio::null());
        if quiet {
            cmd.stdout(Stdio::null());
        }
        let child = cmd.spawn().map_err(|e| crate::SystemError(format!("cannot start {}: {e}", bin.display())))?;
        self.child = Some(child);
        self.started = Instant::now();
        self.restart_at = None;
        self.watch.start(monotonic_ns());
        self.hang_killed = false;
        Ok(())
    }

    fn pid(&self) -> u32 {
        self.child.as_ref().map(|c| c.id()).unwrap_or(0)
    }

    /// Before a recorder restarts: its `--out` file exists (the recorder never replaces a
    /// log), so the restart records into the next free `STEM-restartN.mcap` beside it.
    /// Returns that path; `None` for other processes.
    fn continue_recording(&mut self) -> Option<PathBuf> {
        if self.name != "cbrc-recorder" {
            return None;
        }
        let i = self.args.iter().position(|a| a == "--out")? + 1;
        let current = PathBuf::from(self.args.get(i)?);
        let next = next_recording_path(&current);
        self.args[i] = next.display().to_string();
        Some(next)
    }

    fn signal(&self, sig: libc::c_int) {
        if let Some(c) = &self.child {
            // SAFETY: sending a signal to our own child.
            unsafe { libc::kill(c.id() as libc::pid_t, sig) };
        }
    }

    /// Reaps the child if it exited.
    fn reap(&mut self) -> Option<ExitStatus> {
        let c = self.child.as_mut()?;
        match c.try_wait() {
            Ok(Some(status)) => {
                self.child = None;
                self.watch.end();
                Some(status)
            }
            _ => None,
        }
    }

    fn wait_exit(&mut self, timeout: Duration) -> bool {
        let t0 = Instant::now();
        while self.child.is_some() && t0.elapsed() < timeout {
            if self.reap().is_some() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.child.is_none()
    }
}

/// The first free `STEM-restartN.EXT` (N from 1) beside `log`, where `STEM` is `log`'s stem
/// without an earlier `-restartN`.
fn next_recording_path(log: &Path) -> PathBuf {
    let stem = log.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let base = match stem.rsplit_once("-restart") {
        Some((b, n)) if !n.is_empty() && n.bytes().all(|c| c.is_ascii_digit()) => b.to_string(),
        _ => stem,
    };
    let ext = log.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
    (1u32..)
        .map(|n| log.with_file_name(format!("{base}-restart{n}{ext}")))
        .find(|p| !p.exists())
        .unwrap_or_else(|| log.with_file_name(format!("{base}-restart{ext}")))
}

fn write_state(path: &Path, instance: &str, procs: &[Supervised], emu: Option<&EmuPorts>, record: Option<&Path>) {
    let emu = emu.map(|e| ProcEntry {
        name: "cbrc-mcu-emu".into(),
        pid: e.child.id(),
        restarts: 0,
        not_responding_since_ns: None,
    });
    let now_ns = monotonic_ns();
    let st = StateFile {
        supervisor_pid: std::process::id(),
        instance: instance.to_string(),
        processes: emu
            .into_iter()
            .chain(procs.iter().map(|p| ProcEntry {
                name: p.name.to_string(),
                pid: p.pid(),
                restarts: p.restarts,
                not_responding_since_ns: p.watch.not_responding_since_ns(now_ns),
            }))
            .collect(),
        record: record.map(|r| r.display().to_string()),
    };
    let tmp = path.with_extension("json.tmp");
    if std::fs::write(&tmp, serde_json::to_string_pretty(&st).unwrap_or_default()).is_ok() {
        let _ = std::fs::rename(&tmp, path);
    }
}

/// What a restarted HAL is told: that it is a restart (it comes up in fault
/// POSITION_UNVERIFIED), and the last step counts the previous HAL published when the
/// supervisor read them (else it assumes `--start` and says so).
fn hal_restart_args(last_steps: Option<[i64; 2]>) -> Vec<String> {
    let mut v = vec!["--restarted".to_string()];
    if let Some([x, y]) = last_steps {
        v.extend(["--last-steps".to_string(), format!("{x},{y}")]);
    }
    v
}

/// The processes of a stack, in start order.
fn process_table(a: &UpArgs, instance: &str, emu: Option<&EmuPorts>) -> Vec<Supervised> {
    let mut common = vec!["--instance".to_string(), instance.to_string()];
    if let Some(c) = &a.config {
        common.push("--config".into());
        common.push(c.display().to_string());
    }
    let mk = |name: &'static str, extra: Vec<String>| Supervised {
        name,
        args: extra,
        restart_args: Vec::new(),
        child: None,
        restarts: 0,
        started: Instant::now(),
        restart_at: None,
        backoff: Duration::from_millis(500),
        watch: Watch::new(SignOfLife::of(name)),
        hang_killed: false,
    };
    let mut v = Vec::new();
    if let Some(r) = &a.record {
        let mut args = vec!["--instance".into(), instance.to_string(), "--out".into(), r.display().to_string()];
        args.extend(["--ready-file".to_string(), recorder_ready_path(instance).display().to_string()]);
        if let Some(c) = &a.config {
            args.extend(["--config".to_string(), c.display().to_string()]);
        }
        v.push(mk("cbrc-recorder", args));
    }
    let mut hal = common.clone();
    match emu {
        None if a.backend == "serial" => hal.extend(a.serial.hal_args()),
        None => hal.extend(["--backend".to_string(), a.backend.clone()]),
        Some(e) => {
            hal.extend(["--backend", "serial", "--open-delay-ms", "0", "--port"].map(String::from));
            hal.push(e.mcu.clone());
            for s in &e.scales {
                hal.push("--load-cell".into());
                hal.push(s.clone());
            }
        }
    }
    v.push(mk("cbrc-hal", hal));
    v.push(mk("cbrc-estimator", common.clone()));
    let mut planner = common;
    planner.extend(["--state-file".to_string(), planner_state_path(instance).display().to_string()]);
    v.push(mk("cbrc-planner", planner));
    v
}

/// The ports of a running `cbrc-mcu-emu`, which is killed and reaped on drop.
struct EmuPorts {
    child: Child,
    mcu: String,
    scales: Vec<String>,
}

impl Drop for EmuPorts {
    fn drop(&mut self) {
        // SAFETY: signalling our own child.
        unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(3) {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `cbrc-mcu-emu` for `instance` and reads its pseudo-terminals.
fn start_emulator(a: &UpArgs, instance: &str) -> Result<EmuPorts> {
    use std::io::BufRead;
    let bin = sibling_binary("cbrc-mcu-emu")?;
    let mut cmd = supervised_command(&bin);
    // The emulator stands in for a microcontroller, which never waits for a CPU: SCHED_FIFO
    // below the HAL's control loop (80) where permitted (it says so and runs on otherwise).
    cmd.args(["--instance", instance, "--rt-priority", "70"]).stdin(Stdio::null()).stdout(Stdio::piped());
    if let Some(c) = &a.config {
        cmd.arg("--config").arg(c);
    }
    let mut child = cmd.spawn().map_err(|e| crate::SystemError(format!("cannot start {}: {e}", bin.display())))?;
    let out = child.stdout.take().context("emulator stdout")?;
    let mut ports = EmuPorts { child, mcu: String::new(), scales: Vec::new() };
    for line in std::io::BufReader::new(out).lines() {
        let line = line.context("reading the emulator's ports")?;
        if let Some(p) = line.strip_prefix("MCU ") {
            ports.mcu = p.trim().to_string();
        } else if let Some(rest) = line.strip_prefix("SCALE ") {
            ports.scales.push(rest.split_whitespace().nth(1).unwrap_or_default().to_string());
        } else if line.trim() == "READY" {
            break;
        }
    }
    if ports.mcu.is_empty() {
        bail!("cbrc-mcu-emu did not report its MCU port");
    }
    Ok(ports)
}

/// `cbrc up`: runs the supervisor in the foreground until SIGINT/SIGTERM.
pub fn up(a: &UpArgs) -> Result<()> {
    let instance = cbrc_ipc::instance(a.inst.instance.as_deref())?;
    if !["sim", "serial", "serial-emu"].contains(&a.backend.as_str()) {
        bail!("--backend {:?} is not available: allowed sim, serial or serial-emu", a.backend);
    }
    // Every process must be able to run the configuration (else it would be restarted forever).
    let cfg = crate::design::load_config(a.config.as_deref())?;
    a.serial.check(&a.backend, cfg.load_cells.len(), true)?;
    crate::preflight::check_stack_config(&cfg)?;
    if let Some(r) = &a.record {
        // Checked here, in `cbrc up`'s words (the recorder's own say `--out`, `--overwrite`).
        crate::outputs::check_output_path("--record", r)?;
        if r.symlink_metadata().is_ok() {
            bail!("--record {} exists: give a new file name (a log is never replaced)", r.display());
        }
    }
    let path = state_path(&instance);
    if let Ok(st) = running(&instance) {
        bail!("a stack is already running for instance {instance} (supervisor pid {})", st.supervisor_pid);
    }
    let _lock = InstanceLock::take(&instance)?;
    // Held now: no other `cbrc up` of this instance runs or starts. A killed one's processes
    // may still (the HAL braking, or one that cannot exit): none may run beside the new ones.
    if let Some(st) = dead_supervisor(&instance) {
        wait_for_orphans(&instance, &st)?;
    }
    // Nor may a stack started without a supervisor (the units of `cbrc services install`, by hand).
    // An emulator started by hand is the crane `--backend serial --port` drives, not a stack.
    let others: Vec<ProcEntry> =
        instance_processes(&instance).into_iter().filter(|p| p.name != "cbrc-mcu-emu").collect();
    if !others.is_empty() {
        let u = Unsupervised { why: format!("no {}", path.display()), procs: others };
        bail!(
            "instance {instance}: {} already {} without a supervisor; a new stack would run beside {} on the \
             same services. {}",
            named_pids(&u.procs),
            if u.procs.len() == 1 { "runs" } else { "run" },
            if u.procs.len() == 1 { "it" } else { "them" },
            u.how_to_stop(&instance)
        );
    }
    let terminating = cbrc_ipc::install_termination_flag();
    let node = cbrc_ipc::node("cbrc-supervisor")?;
    cbrc_ipc::cleanup_dead_nodes(&node);
    let sub_hal = cbrc_ipc::subscriber::<HalStatus>(&node, &instance, topic::HAL_STATUS)?;
    // The HAL's step counts, the newest kept: a restarted HAL is told where the previous one
    // left the crane (it still comes up in fault POSITION_UNVERIFIED).
    let sub_steps = cbrc_ipc::subscriber::<HalSteps>(&node, &instance, topic::HAL_STEPS)?;
    let mut last_steps: Option<[i64; 2]> = None;
    // The estimator's and the planner's signs of life (`crate::hang`; the HAL's is `hal/status`),
    // opened once, before any process starts, and drained without waiting as the two above.
    let sub_est = cbrc_ipc::subscriber::<EstimatorState>(&node, &instance, topic::ESTIMATOR_STATE)?;
    let sub_plan = cbrc_ipc::subscriber::<PlannerStatus>(&node, &instance, topic::PLANNER_STATUS)?;
    let mut emu = if a.backend == "serial-emu" { Some(start_emulator(a, &instance)?) } else { None };
    let mut procs = process_table(a, &instance, emu.as_ref());
    let ready = recorder_ready_path(&instance);
    // A fresh start: what an earlier run left (a killed supervisor) is stale; the planner
    // starts from the configuration's parameters.
    remove_run_files(&instance);
    let started = (|| -> Result<()> {
        for i in 0..procs.len() {
            procs[i].spawn(a.quiet)?;
            // Written as each process starts: a supervisor killed while starting the others
            // leaves the pids of those already running for the next `cbrc up` and `cbrc down`.
            write_state(&path, &instance, &procs, emu.as_ref(), a.record.as_deref());
            let p = &mut procs[i];
            if p.name == "cbrc-recorder" {
                // The log must hold every message from the first one: the others start only
                // once the recorder subscribes to every topic (a late subscriber gets one sample
                // of history, and a replay could not start where the online estimator did).
                wait_for_file(&ready, Duration::from_secs(20), p)?;
            }
        }
        Ok(())
    })();
    if let Err(e) = started {
        // A supervisor that fails to start leaves nothing: what it started is stopped in the
        // usual order (the emulator, if any, as `emu` drops), and its state file and run files
        // are removed (left, they made `status` and `down` report a supervisor that had died).
        tear_down(&mut procs, &node, &instance, &path);
        return Err(e);
    }
    write_state(&path, &instance, &procs, emu.as_ref(), a.record.as_deref());
    if !a.quiet {
        let names: Vec<String> = procs.iter().map(|p| format!("{} (pid {})", p.name, p.pid())).collect();
        say!("cbrc up: instance {instance}: {}", names.join(", "));
    }
    let t0 = Instant::now();
    let mut last_line = Instant::now();
    let mut hal_status: Option<HalStatus> = None;
    let mut emulator_gone = None;
    // When the supervisor's last turn began, and when a `hal/steps` message last arrived (ns).
    let mut last_turn = Instant::now();
    let mut steps_arrived_ns = 0u64;
    while !terminating() {
        std::thread::sleep(Duration::from_millis(50));
        // The emulated MCU stands for hardware, which a supervisor cannot restart (and the
        // HAL is bound to its pseudo-terminals): its end is the end of the stack.
        if let Some(Ok(Some(status))) = emu.as_mut().map(|e| e.child.try_wait()) {
            say!("cbrc up: cbrc-mcu-emu exited ({status}): the emulated MCU is gone; stopping the stack");
            emulator_gone = Some(status);
            break;
        }
        let now_ns = monotonic_ns();
        // A turn that came this late: the supervisor did not run (the machine stalled, or it was
        // stopped), and cannot tell which of the others did. Their silences start again.
        let stalled = last_turn.elapsed() > crate::hang::SUPERVISOR_STALL;
        last_turn = Instant::now();
        // Which processes showed a sign of life since the last turn: the HAL by its pid, the
        // estimator and the planner by a sample stamped after their start (older ones are their
        // predecessors').
        let started = |name: &str| procs.iter().find(|p| p.name == name).map_or(0, |p| p.watch.started_ns());
        let (hal_pid, est_start, plan_start) = (
            procs.iter().find(|p| p.name == "cbrc-hal").map_or(0, |p| p.pid()),
            started("cbrc-estimator"),
            started("cbrc-planner"),
        );
        let (mut heard_hal, mut heard_est, mut heard_plan) = (false, false, false);
        while let Ok(Some(s)) = sub_hal.receive() {
            heard_hal |= hal_pid != 0 && s.pid == u64::from(hal_pid);
            hal_status = Some(*s);
        }
        while let Ok(Some(s)) = sub_steps.receive() {
            last_steps = Some(s.steps);
            steps_arrived_ns = now_ns;
        }
        while let Ok(Some(s)) = sub_est.receive() {
            heard_est |= s.t_ns >= est_start;
        }
        while let Ok(Some(s)) = sub_plan.receive() {
            heard_plan |= s.t_ns >= plan_start;
        }
        // The estimator publishes one estimate per step message: while none arrives, its
        // silence is the HAL's.
        let hal_silent = now_ns.saturating_sub(steps_arrived_ns) > crate::hang::INPUT_GAP.as_nanos() as u64;
        let mut changed = false;
        for p in &mut procs {
            let heard = match SignOfLife::of(p.name) {
                SignOfLife::HalStatus => heard_hal,
                SignOfLife::EstimatorState => {
                    if hal_silent {
                        p.watch.excuse(now_ns);
                    }
                    heard_est
                }
                SignOfLife::PlannerStatus => heard_plan,
                SignOfLife::ProcState => false,
            };
            if stalled {
                p.watch.excuse(now_ns);
            }
            if heard {
                p.watch.heard(now_ns);
            }
            changed |= watch_hang(p, now_ns);
            if let Some(status) = p.reap() {
                cbrc_ipc::cleanup_dead_nodes(&node);
                if terminating() {
                    // Ctrl-C reaches the whole process group: the children stop with us.
                    say!("cbrc up: {} exited ({status})", p.name);
                    continue;
                }
                if p.started.elapsed() > Duration::from_secs(30) {
                    p.backoff = Duration::from_millis(500);
                }
                say!(
                    "cbrc up: {} exited ({status}{}); restarting in {:.1} s",
                    p.name,
                    if p.hang_killed { ", killed as not responding" } else { "" },
                    p.backoff.as_secs_f64()
                );
                p.restart_at = Some(Instant::now() + p.backoff);
                p.backoff = (p.backoff * 2).min(Duration::from_secs(10));
            }
            if p.child.is_none() && p.restart_at.is_some_and(|t| Instant::now() >= t) {
                p.restarts += 1;
                if p.name == "cbrc-hal" {
                    p.restart_args = hal_restart_args(last_steps);
                }
                if let Some(next) = p.continue_recording() {
                    say!(
                        "cbrc up: cbrc-recorder continues the log in {} (the previous file ends where it stopped; \
                         `cbrc log recover` finishes it if it is unfinished)",
                        next.display()
                    );
                }
                if let Err(e) = p.spawn(a.quiet) {
                    say!("cbrc up: {e:#}");
                    p.restart_at = Some(Instant::now() + p.backoff);
                }
                changed = true;
            }
        }
        if changed {
            write_state(&path, &instance, &procs, emu.as_ref(), a.record.as_deref());
        }
        if !a.quiet && last_line.elapsed() >= Duration::from_secs(1) {
            last_line = Instant::now();
            let hal = match &hal_status {
                Some(s) => format!(
                    "hal {}{} period {:.3} ms jitter {:.0} µs overruns {}",
                    HalState::from_code(s.state).map(|x| x.name()).unwrap_or("?"),
                    if s.plan_id != 0 { format!(" running plan {}", s.plan_id) } else { String::new() },
                    s.period_p50_ns as f64 * 1e-6,
                    s.jitter_max_ns as f64 * 1e-3,
                    s.overruns
                ),
                None => "hal: no status yet".into(),
            };
            let down: Vec<&str> = procs.iter().filter(|p| p.child.is_none()).map(|p| p.name).collect();
            let hung: Vec<&str> =
                procs.iter().filter(|p| p.watch.not_responding_since_ns(now_ns).is_some()).map(|p| p.name).collect();
            let mut procs_s =
                if down.is_empty() { "all processes up".to_string() } else { format!("down: {}", down.join(", ")) };
            if !hung.is_empty() {
                procs_s = format!("{procs_s}; not responding: {}", hung.join(", "));
            }
            say!("[{:>5.0} s] {hal} | {procs_s}", t0.elapsed().as_secs_f64());
        }
    }
    tear_down(&mut procs, &node, &instance, &path);
    if !a.quiet {
        say!("cbrc up: stopped");
    }
    match emulator_gone {
        Some(status) => Err(crate::SystemError(format!("cbrc-mcu-emu exited ({status}) while the stack ran")).into()),
        None => Ok(()),
    }
}

/// One turn of the hang detection of `p` at `now_ns` (its signs of life of this turn already
/// given to its watch; the rule is `crate::hang`'s): says once that it is not responding, kills it
/// (SIGKILL) when it is still silent at [`crate::hang::HANG_KILL_AFTER`], and says when it responds
/// again before that. Returns whether the state file is to be written again.
///
/// Why kill and restart rather than wait: a process that publishes nothing for seconds does no
/// part of its work, and nothing else replaces it; its restart is the same path as a death's
/// (backoff, counted in `restarts`), which each process is built to come back from saying what it
/// does not know. A SIGKILL, not a SIGTERM, because a stopped or deadlocked process cannot act
/// on a SIGTERM.
/// - The HAL: by then it has not run its control loop for 5 s, so it cannot brake either. On the
///   serial backend the MCU stopped when its queue (110 ms ahead) ran dry, and its watchdog
///   de-energizes the motors 250 ms after the last frame: at once for a stopped HAL, at the kill
///   for one whose MCU I/O thread still polls (the kill closes the port). The sim backend's crane
///   is inside the hung process. Restarted with `--restarted --last-steps` (the last counts it
///   published), it comes up in `Fault` with `POSITION_UNVERIFIED` and refuses motion until an
///   operator's `reset`: the safe outcome. Waiting instead leaves the crane with no controller.
/// - The estimator: a restarted one starts from the HAL's commanded state and says
///   `SWING_UNRESOLVED` after a start in motion; the planner refuses moves from stale or
///   unresolved estimates meanwhile.
/// - The planner: while it is silent the HAL brakes a move (lost heartbeat, 500 ms); a restarted
///   one resumes its parameters and plan ids from its state file.
/// - The recorder: a stopped one records nothing (its buffers overwrite their oldest samples); a
///   restarted one continues in `STEM-restartN.mcap`, and `cbrc log recover` finishes the file
///   the killed one left.
fn watch_hang(p: &mut Supervised, now_ns: u64) -> bool {
    let pid = p.pid();
    if p.child.is_none() {
        return false;
    }
    let state = proc_state(pid);
    if matches!(state, None | Some('Z' | 'X')) {
        // It has exited: the reap says so, not a silence.
        return false;
    }
    p.watch.proc_state(state, now_ns);
    let stopped = match state {
        Some(c @ ('T' | 't')) => format!("; stopped: /proc state {c}"),
        _ => String::new(),
    };
    match p.watch.judge(now_ns) {
        Action::None => false,
        Action::NotResponding(d) => {
            say!(
                "cbrc up: {} not responding for {:.1} s (pid {pid}){stopped}; killed and restarted if still silent \
                 after {:.0} s",
                p.name,
                d.as_secs_f64(),
                crate::hang::HANG_KILL_AFTER.as_secs_f64()
            );
            true
        }
        Action::Kill(d) => {
            say!(
                "cbrc up: killing {} (pid {pid}, silent for {:.1} s{stopped}) with SIGKILL; it is restarted as \
                 after a death",
                p.name,
                d.as_secs_f64()
            );
            p.signal(libc::SIGKILL);
            p.hang_killed = true;
            false
        }
        Action::NotExiting(d) => {
            say!(
                "cbrc up: {} (pid {pid}) has not exited {:.0} s after its SIGKILL (/proc state {}: in the kernel, \
                 blocked or frozen, where the signal waits); it is restarted once it exits",
                p.name,
                (d - crate::hang::HANG_KILL_AFTER).as_secs_f64(),
                state.unwrap_or('?')
            );
            false
        }
        Action::Responding(d) => {
            say!("cbrc up: {} responds again (pid {pid}) after {:.1} s silent", p.name, d.as_secs_f64());
            true
        }
    }
}

/// Waits until `path` exists, failing if `p` exits first or `timeout` passes.
fn wait_for_file(path: &Path, timeout: Duration, p: &mut Supervised) -> Result<()> {
    let t0 = Instant::now();
    while !path.exists() {
        if let Some(status) = p.reap() {
            bail!("{} exited before it was ready ({status})", p.name);
        }
        if t0.elapsed() > timeout {
            p.signal(libc::SIGTERM);
            return Err(crate::SystemError(format!("{} was not ready within {timeout:?}", p.name)).into());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = std::fs::remove_file(path);
    Ok(())
}

/// Stops the processes in order: HAL (axes to rest), estimator and planner, recorder last.
fn shutdown(procs: &mut [Supervised]) {
    let order: [&[&str]; 3] = [&["cbrc-hal"], &["cbrc-estimator", "cbrc-planner"], &["cbrc-recorder"]];
    for group in order {
        for p in procs.iter_mut().filter(|p| group.contains(&p.name)) {
            p.restart_at = None;
            p.signal(libc::SIGTERM);
        }
        for p in procs.iter_mut().filter(|p| group.contains(&p.name)) {
            if !p.wait_exit(Duration::from_secs(15)) {
                say!("cbrc up: {} did not stop in 15 s; killing it", p.name);
                p.signal(libc::SIGKILL);
                p.wait_exit(Duration::from_secs(2));
            }
        }
    }
}

/// The end of a supervisor, at its stop or after a failed start: its processes stopped in order
/// ([`shutdown`]), their iceoryx2 resources cleaned up, its run files and state file `path`
/// removed.
fn tear_down(procs: &mut [Supervised], node: &cbrc_ipc::CbrcNode, instance: &str, path: &Path) {
    shutdown(procs);
    cbrc_ipc::cleanup_dead_nodes(node);
    remove_run_files(instance);
    let _ = std::fs::remove_file(path);
}

/// `cbrc down`: stops the stack of an instance and waits until it is gone.
pub fn down(a: &InstanceArgs, json_out: bool) -> Result<()> {
    let instance = cbrc_ipc::instance(a.instance.as_deref())?;
    if let Some(st) = dead_supervisor(&instance) {
        // Killed (SIGKILL): its processes got SIGTERM (PR_SET_PDEATHSIG) and end on their own,
        // unless one cannot (a HAL still braking is waited for): stopped here in order. Then its
        // state file is cleared rather than left for the user to remove.
        let stops = stop_orphans(&st);
        let path = state_path(&instance);
        let _ = std::fs::remove_file(&path);
        remove_run_files(&instance);
        // Its lock file too, unless a new `cbrc up` holds it already: taken and released, it is
        // removed while locked, as a supervisor removes it at its end.
        drop(InstanceLock::take(&instance));
        let still_procs = orphans(&st);
        let still: Vec<String> = still_procs.iter().map(|p| format!("{} (pid {})", p.name, p.pid)).collect();
        // Processes of the instance its state file did not name (units, started by hand): not
        // this `down`'s to stop.
        let others: Vec<ProcEntry> =
            instance_processes(&instance).into_iter().filter(|p| !still_procs.iter().any(|o| o.pid == p.pid)).collect();
        let left = cbrc_ipc::services_of(&instance);
        if json_out {
            println!(
                "{}",
                json!({ "instance": instance, "stopped": still.is_empty() && others.is_empty(), "supervisor_had_died": true,
                        "orphans": stops, "processes_left": still, "services_left": left,
                        "unsupervised_left": others.iter().map(|p| json!({ "name": p.name, "pid": p.pid })).collect::<Vec<_>>() })
            );
        } else {
            let what: Vec<String> = stops
                .iter()
                .map(|o| match o.outcome {
                    "stopped" => format!("stopped {} (pid {}) in {:.1} s", o.name, o.pid, o.after_s),
                    "killed" => format!("killed {} (pid {}) after {:.0} s without stopping", o.name, o.pid, o.after_s),
                    _ => format!("could not stop {} (pid {})", o.name, o.pid),
                })
                .collect();
            println!(
                "instance {instance}: its supervisor (pid {}) had died; {}removed {}{}",
                st.supervisor_pid,
                if what.is_empty() { String::new() } else { format!("{}; ", what.join(", ")) },
                path.display(),
                if still.is_empty() { String::new() } else { format!("; still running: {}", still.join(", ")) }
            );
        }
        if !still.is_empty() {
            return Err(crate::SystemError(format!(
                "instance {instance}: {} still running after SIGKILL",
                still.join(", ")
            ))
            .into());
        }
        if !others.is_empty() {
            let u = Unsupervised { why: "its supervisor had died".into(), procs: others };
            bail!("{}", unsupervised_down(&instance, &u));
        }
        return Ok(());
    }
    let st = match running(&instance) {
        Ok(st) => st,
        Err(e) => {
            let procs = instance_processes(&instance);
            if procs.is_empty() {
                return Err(e);
            }
            let u = Unsupervised { why: format!("no {}", state_path(&instance).display()), procs };
            if json_out {
                println!(
                    "{}",
                    json!({ "instance": instance, "stopped": false, "supervised": false,
                            "processes": u.procs.iter().map(|p| json!({ "name": p.name, "pid": p.pid })).collect::<Vec<_>>(),
                            "stop_with": u.how_to_stop(&instance) })
                );
            }
            bail!("{}", unsupervised_down(&instance, &u));
        }
    };
    // SAFETY: asking the supervisor to stop.
    unsafe { libc::kill(st.supervisor_pid as libc::pid_t, libc::SIGTERM) };
    let t0 = Instant::now();
    while alive(st.supervisor_pid) && t0.elapsed() < Duration::from_secs(40) {
        std::thread::sleep(Duration::from_millis(50));
    }
    if alive(st.supervisor_pid) {
        return Err(
            crate::SystemError(format!("the supervisor (pid {}) did not stop within 40 s", st.supervisor_pid)).into()
        );
    }
    // The supervisor removes them as it ends; a supervisor killed meanwhile did not.
    remove_run_files(&instance);
    let left = cbrc_ipc::services_of(&instance);
    if json_out {
        println!("{}", json!({ "instance": instance, "stopped": true, "services_left": left }));
    } else if left.is_empty() {
        println!("instance {instance} stopped; no services left");
    } else {
        println!("instance {instance} stopped; services still present: {}", left.join(", "));
    }
    Ok(())
}

/// What `cbrc down` says of an instance whose processes run without a supervisor: it does not
/// stop them (systemd would restart a unit's process it killed, and a process started by hand is
/// its starter's), and how to.
fn unsupervised_down(instance: &str, u: &Unsupervised) -> String {
    format!(
        "instance {instance} is not supervised by `cbrc up` ({}): {} {} without a supervisor, and `cbrc down` \
         stops only what `cbrc up` started; {}",
        u.why,
        named_pids(&u.procs),
        if u.procs.len() == 1 { "runs" } else { "run" },
        u.how_to_stop(instance)
    )
}

/// The drum angles the HAL commands now and the last knot's of plan `plan_id`, when they differ
/// by more than a motor step's worth (0.02 rad): the plan did not reach its goal.
fn short_of_goal(
    sub_traj: &cbrc_ipc::Sub<Trajectory>,
    sub_steps: &cbrc_ipc::Sub<HalSteps>,
    plan_id: u64,
) -> Option<([f64; 2], [f64; 2])> {
    let mut goal = None;
    while let Ok(Some(t)) = sub_traj.receive() {
        if t.plan_id == plan_id && t.n_knots > 0 {
            goal = t.knots.get(t.n_knots as usize - 1).map(|k| k.alpha_rad);
        }
    }
    let goal = goal?;
    let end = latest(sub_steps, Duration::from_millis(300))?.commanded_alpha_rad;
    let off = (end[0] - goal[0]).abs().max((end[1] - goal[1]).abs());
    (off > 0.02).then_some((end, goal))
}

/// How long [`request`] waits for a server of a command service to appear (a process the
/// supervisor is restarting: 0.5 s after its first death, the backoff doubling to 10 s) before it
/// says that none runs.
const NO_SERVER_WAIT: Duration = Duration::from_secs(5);

/// Sends one command and waits for its reply, at most `timeout`. A command is delivered only to
/// a server that exists when it is sent: sent while none does (the planner or the HAL being
/// restarted), or to servers that are all gone before they replied (killed with it in their
/// queue; the supervisor removes a dead process's ports), it would never be answered, so it is
/// sent again, every 20 ms, until a server takes it. With no server for [`NO_SERVER_WAIT`] (or
/// `timeout`, if shorter) it fails, saying that the process is not running. (It waited its
/// whole timeout, 20 s for a move, for a planner back after 0.5 s.)
pub fn request(instance: &str, topic_name: &str, cmd: Command, timeout: Duration) -> Result<CommandReply> {
    use iceoryx2::prelude::PortFactory as _;
    let node = cbrc_ipc::node(&format!("cbrc-cli-{}", std::process::id()))?;
    let client = cbrc_ipc::command_client(&node, instance, topic_name)?;
    // The same service, opened to see its servers (the client created it if it did not exist).
    let name = cbrc_shm_schema::service_name(instance, topic_name)?;
    let sn: iceoryx2::prelude::ServiceName =
        name.as_str().try_into().map_err(|e| anyhow!("service name {name}: {e:?}"))?;
    let service = node
        .service_builder(&sn)
        .request_response::<Command, CommandReply>()
        .open()
        .map_err(|e| anyhow!("cannot open {name}: {e:?}"))?;
    let servers = || {
        let mut ids = Vec::new();
        service.dynamic_config().list_servers(|d| {
            ids.push(d.server_id);
            iceoryx2::prelude::CallbackProgression::Continue
        });
        ids
    };
    let process = if topic_name == topic::CMD_HAL { "cbrc-hal" } else { "cbrc-planner" };
    let t0 = Instant::now();
    // The request a server took and the servers there were when it was sent.
    let mut pending = None;
    let mut last_send: Option<Instant> = None;
    let mut no_server_since: Option<Instant> = None;
    loop {
        if pending.is_none() && last_send.is_none_or(|t| t.elapsed() >= Duration::from_millis(20)) {
            last_send = Some(Instant::now());
            let p = client.send_copy(cmd).map_err(|e| anyhow!("cannot send the command: {e:?}"))?;
            if p.number_of_server_connections() > 0 {
                pending = Some((p, servers()));
                no_server_since = None;
            } else {
                no_server_since.get_or_insert_with(Instant::now);
            }
        }
        if let Some((p, to)) = &pending {
            if let Ok(Some(r)) = p.receive() {
                return Ok(*r);
            }
            let now = servers();
            if !to.iter().any(|id| now.contains(id)) {
                // Every server it reached is gone without a reply: sent again to the next one.
                pending = None;
                last_send = None;
            }
        }
        let elapsed = t0.elapsed();
        if let Some(since) = no_server_since {
            if since.elapsed() >= NO_SERVER_WAIT.min(timeout) || elapsed >= timeout {
                return Err(crate::SystemError(format!(
                    "{process} is not running (being restarted?): nothing serves {topic_name} of instance \
                     {instance}, so the command was not delivered (waited {:.1} s); `cbrc status` shows the \
                     processes and their restarts",
                    elapsed.as_secs_f64()
                ))
                .into());
            }
        }
        if elapsed > timeout {
            return Err(crate::SystemError(format!(
                "no reply from {topic_name} within {:.1} s ({process} took the command and did not answer)",
                timeout.as_secs_f64()
            ))
            .into());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Which HAL command.
#[derive(Debug, Clone, Copy)]
pub enum HalCommand {
    /// Bring the axes to rest.
    Stop,
    /// Emergency stop.
    EStop,
    /// Clear fault, e-stop or disabled.
    Reset,
}

/// `cbrc stop | estop | reset`.
pub fn hal_command(a: &InstanceArgs, which: HalCommand, json_out: bool) -> Result<()> {
    let instance = cbrc_ipc::instance(a.instance.as_deref())?;
    // Any stack of the instance, supervised or not: an e-stop is sent whenever a HAL serves
    // `cmd/hal` (and `request` says so when none answers).
    locate(&instance, &[topic::CMD_HAL])?;
    let kind = match which {
        HalCommand::Stop => command::STOP,
        HalCommand::EStop => command::ESTOP,
        HalCommand::Reset => command::RESET,
    };
    let r = request(
        &instance,
        topic::CMD_HAL,
        Command { kind, request_id: 1, ..Default::default() },
        Duration::from_secs(2),
    )?;
    let text = get_text(&r.text);
    if json_out {
        println!("{}", json!({ "accepted": r.accepted == 1, "message": text }));
    }
    if r.accepted != 1 {
        // Said once, on stderr (the reply names what refused: "reset refused: ...").
        bail!("{text}");
    }
    if !json_out {
        println!("{text}");
    }
    Ok(())
}

/// Arguments of `cbrc move`.
#[derive(Debug, Args, Clone)]
pub struct MoveArgs {
    #[command(flatten)]
    pub inst: InstanceArgs,
    /// Goal x of the load (m, crane frame).
    #[arg(long, allow_hyphen_values = true)]
    pub x: f64,
    /// Goal y of the load (m, crane frame).
    #[arg(long, allow_hyphen_values = true)]
    pub y: f64,
    /// Planner mode: swing-free, robust, time-optimal, zv or zvd.
    #[arg(long, default_value = "swing-free")]
    pub mode: String,
    /// Wait until the move is done (the HAL idle again).
    #[arg(long)]
    pub wait: bool,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

const MODES: [&str; 5] = ["swing-free", "robust", "time-optimal", "zv", "zvd"];

/// Latest message of a subscriber within `timeout`.
fn latest<T: Copy + core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + cbrc_shm_schema::Message>(
    sub: &cbrc_ipc::Sub<T>,
    timeout: Duration,
) -> Option<T> {
    let t0 = Instant::now();
    let mut last = None;
    loop {
        while let Ok(Some(s)) = sub.receive() {
            last = Some(*s);
        }
        if last.is_some() || t0.elapsed() > timeout {
            return last;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// `cbrc move`.
pub fn move_to(a: &MoveArgs) -> Result<()> {
    let instance = cbrc_ipc::instance(a.inst.instance.as_deref())?;
    let mode = MODES
        .iter()
        .position(|&m| m == a.mode)
        .ok_or_else(|| anyhow!("--mode {:?} is not a planner mode: allowed {}", a.mode, MODES.join(", ")))?;
    if !(a.x.is_finite() && a.y.is_finite()) {
        bail!("--x and --y must be finite numbers (m)");
    }
    locate(&instance, &[topic::CMD_PLANNER, topic::CMD_HAL])?;
    let node = cbrc_ipc::node(&format!("cbrc-move-{}", std::process::id()))?;
    let sub = cbrc_ipc::subscriber::<HalStatus>(&node, &instance, topic::HAL_STATUS)?;
    let cmd =
        Command { kind: command::MOVE, request_id: 1, x_m: a.x, y_m: a.y, mode: mode as u64, ..Default::default() };
    // The HAL's count of refused trajectories before this one (10 Hz status), to tell a plan
    // the HAL refused from one too short to show in a status.
    let before = if a.wait { latest(&sub, Duration::from_millis(300)) } else { None };
    let rejected_before = before.map(|s| s.rejected_plans);
    // The plan's last knot and the HAL's commanded angles at the end tell a plan that reached
    // its goal from one brought to rest before it (a stop, a lost planner heartbeat).
    let sub_traj = cbrc_ipc::subscriber::<Trajectory>(&node, &instance, topic::PLANNER_TRAJECTORY)?;
    let sub_steps = cbrc_ipc::live_subscriber::<HalSteps>(&node, &instance, topic::HAL_STEPS)?;
    let r = request(&instance, topic::CMD_PLANNER, cmd, Duration::from_secs(20))?;
    let text = get_text(&r.text);
    if r.accepted != 1 {
        if a.json {
            println!("{}", json!({ "accepted": false, "message": text }));
        }
        bail!("move refused: {text}");
    }
    let plan_id = r.code;
    let mut final_state = None;
    // The HAL's last status while waiting: its pid (a new one: the HAL was restarted) and faults.
    let mut last_status: Option<HalStatus> = None;
    if a.wait {
        let deadline = Instant::now() + Duration::from_secs_f64(r.value + 15.0);
        let (mut started, mut refused) = (false, false);
        'wait: while Instant::now() < deadline {
            // Every status (10 Hz and on each change), so a brief Stopping is not missed.
            let mut got = false;
            while let Ok(Some(s)) = sub.receive() {
                got = true;
                last_status = Some(*s);
                let state = HalState::from_code(s.state);
                if s.plan_id == plan_id {
                    started = true;
                }
                // A refusal counted in the status that shows the plan running was another
                // trajectory's (a tester saw plan 4 run to its goal and reported "never ran").
                refused |= rejected_before.is_some_and(|n| s.rejected_plans > n) && !started;
                // Done when the plan has run (or never showed up) and the HAL has settled.
                if (started || Instant::now() + Duration::from_secs(14) > deadline) && s.plan_id != plan_id {
                    final_state = state;
                    if !matches!(state, Some(HalState::Moving | HalState::Stopping)) {
                        break 'wait;
                    }
                }
            }
            if !got {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        // A move that did not reach its goal is a failure of the run (exit 1), not bad input.
        let short = match final_state {
            Some(HalState::Idle) => short_of_goal(&sub_traj, &sub_steps, plan_id),
            _ => None,
        };
        match final_state {
            Some(HalState::Idle) if short.is_some() => {
                let (end, goal) = short.unwrap_or_default();
                return Err(crate::SystemError(format!(
                    "plan {plan_id} was stopped before its goal: the HAL brought the axes to rest at drum angles \
                     ({:.3}, {:.3}) rad, the plan ends at ({:.3}, {:.3}) rad (a stop, a lost planner heartbeat or the \
                     HAL stopping)",
                    end[0], end[1], goal[0], goal[1]
                ))
                .into());
            }
            Some(HalState::Idle) if refused && !started => {
                return Err(crate::SystemError(format!(
                    "plan {plan_id} never ran: the HAL refused it (see its stderr; cbrc status counts refused plans)"
                ))
                .into())
            }
            Some(HalState::Idle) => {}
            Some(s) => return Err(crate::SystemError(hal_end_of_plan(plan_id, s, before, last_status)).into()),
            None => return Err(crate::SystemError(format!("plan {plan_id} did not finish in time")).into()),
        }
    }
    if a.json {
        println!(
            "{}",
            json!({ "accepted": true, "plan_id": plan_id, "duration_s": r.value, "message": text,
                    "final_state": final_state.map(|s| s.name()) })
        );
    } else {
        println!("{text}{}", if a.wait { "; done" } else { "" });
    }
    Ok(())
}

/// What ended plan `plan_id` with the HAL in `state` (not idle), from its status before the move
/// (`before`) and its last one (`last`): a HAL restarted meanwhile (another pid) is said to have
/// died, with the faults it restarted in; otherwise the state and its faults by name.
fn hal_end_of_plan(plan_id: u64, state: HalState, before: Option<HalStatus>, last: Option<HalStatus>) -> String {
    let faults = last.map_or(0, |s| s.faults);
    let names = cbrc_hal::fault_names::hal_fault_names(faults);
    let in_state = match state {
        HalState::Fault => format!("in fault {names}"),
        HalState::EStop => "e-stopped".to_string(),
        s => s.name().to_string(),
    };
    let unverified = faults & cbrc_shm_schema::fault::POSITION_UNVERIFIED != 0;
    let todo = if unverified {
        " (its position is not verified: `cbrc reset` accepts the last step counts, then move again)"
    } else if matches!(state, HalState::Fault | HalState::EStop | HalState::Disabled) {
        "; `cbrc reset` clears it"
    } else {
        ""
    };
    match (before, last) {
        (Some(b), Some(l)) if b.pid != l.pid => format!(
            "plan {plan_id} did not finish: the HAL (pid {}) died during it and was restarted (pid {}), {in_state}{todo}",
            b.pid, l.pid
        ),
        _ => format!("plan {plan_id} did not finish: the HAL is {in_state}{todo}"),
    }
}

/// How `cbrc status` finds one process of the state file.
struct Liveness {
    /// It exists and has not exited.
    alive: bool,
    /// Its `/proc` state is `T` (stopped by a signal) or `t` (by a tracer).
    stopped: Option<char>,
    /// The supervisor finds it not responding (`crate::hang`): silent this long (s).
    silent_s: Option<f64>,
}

impl Liveness {
    fn of(p: &ProcEntry, now_ns: u64) -> Liveness {
        let alive = alive(p.pid);
        let stopped = if alive { proc_state(p.pid).filter(|c| matches!(c, 'T' | 't')) } else { None };
        let silent_s = p.not_responding_since_ns.filter(|_| alive).map(|t| now_ns.saturating_sub(t) as f64 * 1e-9);
        Liveness { alive, stopped, silent_s }
    }

    /// `running`, `stopped` (`/proc` says so, whatever the supervisor found yet),
    /// `not_responding` (alive, silent past the supervisor's timeout) or `not_running`.
    fn state(&self) -> &'static str {
        match (self.alive, self.stopped, self.silent_s) {
            (false, _, _) => "not_running",
            (true, Some(_), _) => "stopped",
            (true, None, Some(_)) => "not_responding",
            (true, None, None) => "running",
        }
    }

    /// The state as `cbrc status` prints it: "running", "not running", "stopped (/proc state
    /// T)", "not responding for 2.4 s", or both of the last two.
    fn text(&self) -> String {
        let silent = self.silent_s.map(|s| format!("not responding for {s:.1} s"));
        match (self.alive, self.stopped, silent) {
            (false, _, _) => "not running".to_string(),
            (true, Some(c), Some(s)) => format!("stopped (/proc state {c}), {s}"),
            (true, Some(c), None) => format!("stopped (/proc state {c})"),
            (true, None, Some(s)) => s,
            (true, None, None) => "running".to_string(),
        }
    }
}

/// `cbrc status`.
pub fn status(a: &InstanceArgs, json_out: bool) -> Result<()> {
    let instance = cbrc_ipc::instance(a.instance.as_deref())?;
    let located = locate(&instance, &[topic::CMD_HAL, topic::CMD_PLANNER])?;
    let (supervisor_pid, processes, unsupervised) = match &located {
        Located::Supervised(st) => (Some(st.supervisor_pid), st.processes.clone(), None),
        Located::Unsupervised(u) => (None, u.procs.clone(), Some(u)),
    };
    let node = cbrc_ipc::node(&format!("cbrc-status-{}", std::process::id()))?;
    let sub_hal = cbrc_ipc::subscriber::<HalStatus>(&node, &instance, topic::HAL_STATUS)?;
    let sub_plan = cbrc_ipc::subscriber::<PlannerStatus>(&node, &instance, topic::PLANNER_STATUS)?;
    let hal = latest(&sub_hal, Duration::from_millis(400));
    let plan = latest(&sub_plan, Duration::from_millis(300));
    let now_ns = monotonic_ns();
    let liveness: Vec<Liveness> = processes.iter().map(|p| Liveness::of(p, now_ns)).collect();
    // Unsupervised: the restarts are not known here, and a process may run in a systemd unit.
    let units: Vec<Option<(String, bool)>> =
        processes.iter().map(|p| unsupervised.and_then(|_| systemd_unit(p.pid))).collect();
    let procs: Vec<_> = processes
        .iter()
        .zip(&liveness)
        .zip(&units)
        .map(|((p, l), u)| {
            let mut j = json!({ "name": p.name, "pid": p.pid, "alive": l.alive, "state": l.state(),
                    "restarts": unsupervised.is_none().then_some(p.restarts),
                    "not_responding": l.silent_s.is_some(), "silent_s": l.silent_s });
            if unsupervised.is_some() {
                j["unit"] = json!(u.as_ref().map(|(n, _)| n));
            }
            j
        })
        .collect();
    let hal_j = hal.map(|s| {
        json!({
            "state": HalState::from_code(s.state).map(|x| x.name()), "faults": s.faults, "fault_names": cbrc_hal::fault_names::hal_fault_names(s.faults).to_string(),
            // The plan the HAL is executing now, 0 when none (idle after a plan: 0); the last plan
            // made is `last_plan.plan_id`.
            "running_plan_id": s.plan_id,
            "cycles": s.cycles, "overruns": s.overruns, "period_p50_ms": s.period_p50_ns as f64 * 1e-6,
            "jitter_max_us": s.jitter_max_ns as f64 * 1e-3, "rejected_plans": s.rejected_plans,
        })
    });
    // The last plan made (plan 0, infeasible: none yet this run), kept through refusals and
    // planner restarts; `last_request_refused` says whether the planner refused a move or damp
    // request after it.
    let plan_j = plan.map(|p| {
        json!({ "plan_id": p.plan_id, "feasible": p.feasible == 1, "duration_s": p.duration_s, "solve_ms": p.solve_ms,
                "min_tension_n": p.min_tension_n, "max_tension_n": p.max_tension_n,
                "params_hash": format!("{:016x}", p.params_hash), "last_request_refused": p.error_code != 0 })
    });
    if json_out {
        let mut v = json!({ "instance": instance, "supervised": unsupervised.is_none(), "supervisor_pid": supervisor_pid,
                            "processes": procs, "hal": hal_j, "last_plan": plan_j });
        if let Some(u) = unsupervised {
            v["not_supervised"] = json!({ "why": u.why, "stop_with": u.how_to_stop(&instance) });
        }
        println!("{v}");
    } else {
        match (supervisor_pid, unsupervised) {
            (Some(pid), _) => println!("instance {instance}, supervisor pid {pid}"),
            (None, Some(u)) => {
                println!(
                    "instance {instance}: not supervised by `cbrc up` ({}): cbrc watches no hang and restarts nothing \
                     here (systemd restarts a unit's process that fails)",
                    u.why
                );
                if processes.is_empty() {
                    println!(
                        "  processes: none seen in /proc, but a server answers on the instance's command services"
                    );
                }
            }
            (None, None) => {}
        }
        for ((p, l), u) in processes.iter().zip(&liveness).zip(&units) {
            println!(
                "  {:<15} pid {:<8} {}{}{}",
                p.name,
                p.pid,
                l.text(),
                if p.restarts > 0 {
                    format!(", {}", cbrc_model::num::count(p.restarts, "restart"))
                } else {
                    String::new()
                },
                u.as_ref().map_or(String::new(), |(n, user)| format!(
                    " (systemd{} unit {n})",
                    if *user { " user" } else { "" }
                ))
            );
        }
        match hal {
            Some(s) => println!(
                "  hal: {}, faults {:#x} ({}), period {:.3} ms, jitter max {:.0} µs, {} in {}",
                HalState::from_code(s.state).map(|x| x.name()).unwrap_or("?"),
                s.faults,
                cbrc_hal::fault_names::hal_fault_names(s.faults),
                s.period_p50_ns as f64 * 1e-6,
                s.jitter_max_ns as f64 * 1e-3,
                cbrc_model::num::count(s.overruns, "overrun"),
                cbrc_model::num::count(s.cycles, "cycle")
            ),
            None => println!("  hal: no status"),
        }
        if let Some(p) = plan {
            if p.feasible == 1 && p.plan_id != 0 {
                println!(
                    "  last plan {}: {:.3} s, solved in {:.1} ms, tensions {:.2} to {:.2} N",
                    p.plan_id, p.duration_s, p.solve_ms, p.min_tension_n, p.max_tension_n
                );
            }
            if p.error_code != 0 {
                println!(
                    "  last move request: refused by the planner (no plan made{})",
                    if p.plan_id != 0 { format!("; plan {} is the last one", p.plan_id) } else { String::new() }
                );
            }
        }
    }
    Ok(())
}

/// `cbrc param` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum ParamCommand {
    /// Every live planner parameter with its value (names carry the unit: _rad, _n, _m, _s).
    List {
        #[command(flatten)]
        inst: InstanceArgs,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// One parameter's value.
    Get {
        /// Parameter name.
        name: String,
        #[command(flatten)]
        inst: InstanceArgs,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Set a parameter; validated, refused values name the allowed range; takes effect with the next plan.
    Set {
        /// Parameter name.
        name: String,
        /// New value.
        #[arg(allow_negative_numbers = true)]
        value: f64,
        #[command(flatten)]
        inst: InstanceArgs,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

fn param_request(instance: &str, kind: u64, name: &str, value: f64, index: u64) -> Result<CommandReply> {
    if name.len() > cbrc_shm_schema::PARAM_NAME_BYTES {
        bail!("parameter name {name:?} is longer than {} bytes", cbrc_shm_schema::PARAM_NAME_BYTES);
    }
    let cmd = Command {
        kind,
        request_id: 1,
        value,
        index,
        param_name: cbrc_shm_schema::put_text(name),
        ..Default::default()
    };
    request(instance, topic::CMD_PLANNER, cmd, Duration::from_secs(5))
}

/// `cbrc param list | get | set`.
pub fn param(cmd: &ParamCommand) -> Result<()> {
    match cmd {
        ParamCommand::List { inst, json: j } => {
            let instance = cbrc_ipc::instance(inst.instance.as_deref())?;
            locate(&instance, &[topic::CMD_PLANNER])?;
            let mut out = Vec::new();
            let mut index = 0u64;
            loop {
                let r = param_request(&instance, command::PARAM_LIST, "", 0.0, index)?;
                if r.accepted != 1 {
                    break;
                }
                out.push((get_text(&r.text), r.value));
                index += 1;
                if index >= r.code {
                    break;
                }
            }
            if *j {
                let m: serde_json::Map<String, serde_json::Value> =
                    out.iter().map(|(n, v)| (n.clone(), json!(v))).collect();
                println!("{}", json!({ "planner": m }));
            } else {
                for (n, v) in &out {
                    println!("planner.{n} = {v}");
                }
            }
            Ok(())
        }
        ParamCommand::Get { name, inst, json: j } => {
            let instance = cbrc_ipc::instance(inst.instance.as_deref())?;
            locate(&instance, &[topic::CMD_PLANNER])?;
            let name = name.strip_prefix("planner.").unwrap_or(name);
            let r = param_request(&instance, command::PARAM_GET, name, 0.0, 0)?;
            if r.accepted != 1 {
                bail!("{}", get_text(&r.text));
            }
            if *j {
                println!("{}", json!({ "name": name, "value": r.value }));
            } else {
                println!("planner.{name} = {}", r.value);
            }
            Ok(())
        }
        ParamCommand::Set { name, value, inst, json: j } => {
            let instance = cbrc_ipc::instance(inst.instance.as_deref())?;
            locate(&instance, &[topic::CMD_PLANNER])?;
            let name = name.strip_prefix("planner.").unwrap_or(name);
            let r = param_request(&instance, command::PARAM_SET, name, *value, 0)?;
            let text = get_text(&r.text);
            if r.accepted != 1 {
                bail!("refused: {text}");
            }
            if *j {
                println!("{}", json!({ "name": name, "value": value, "message": text }));
            } else {
                println!("{text}");
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A process that has exited but is not yet reaped (a zombie) does not run: `cbrc status`
    /// must not call a killed supervisor whose parent has not reaped it "running".
    #[test]
    fn a_zombie_is_not_alive() {
        let mut child = std::process::Command::new("true").spawn().expect("start true");
        let pid = child.id();
        let t0 = Instant::now();
        while proc_state(pid) != Some('Z') && t0.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(proc_state(pid), Some('Z'), "the child exited and is not reaped yet");
        assert!(unsafe { libc::kill(pid as libc::pid_t, 0) } == 0, "a zombie still answers signal 0");
        assert!(!alive(pid));
        let _ = child.wait();
        assert!(!alive(pid));
        assert!(alive(std::process::id()));
    }

    /// A process is taken for a dead supervisor's child only with that binary and that instance
    /// in `/proc`: not a pid 0, not another binary or instance, not once it has exited.
    #[test]
    fn an_orphan_is_the_binary_and_instance_the_state_file_names() {
        let mut child = std::process::Command::new("sh")
            // A shell waiting in its builtin `read` on a pipe: no child of its own to leave behind
            // when it is killed, and nothing it could exec in place of itself (`sh -c "sleep 30"`
            // may become `sleep`, without the `--instance` argument, at a moment that depends on
            // the machine's load).
            .args(["-c", "read line", "--instance", "orphantest"])
            .stdin(std::process::Stdio::piped())
            .spawn()
            .expect("start sh");
        let pid = child.id();
        // `spawn` returns once the exec has closed the pipe it watches, which the kernel does
        // before it has set up the new program's arguments: `/proc/<pid>/cmdline` is empty for
        // a moment after (measured: about 1 run in 10 of the whole test binary).
        let t0 = Instant::now();
        while std::fs::read(format!("/proc/{pid}/cmdline")).map_or(true, |c| c.is_empty())
            && t0.elapsed() < Duration::from_secs(10)
        {
            std::thread::sleep(Duration::from_millis(2));
        }
        let exe = std::fs::read_link(format!("/proc/{pid}/exe")).unwrap();
        let name = exe.file_name().unwrap().to_string_lossy().into_owned();
        let entry = |name: &str, pid: u32| ProcEntry {
            name: name.to_string(),
            pid,
            restarts: 0,
            not_responding_since_ns: None,
        };
        let seen = |pid: u32| {
            let exe = std::fs::read_link(format!("/proc/{pid}/exe"));
            let cmdline =
                std::fs::read(format!("/proc/{pid}/cmdline")).map(|c| String::from_utf8_lossy(&c).into_owned());
            format!("exe {exe:?}, state {:?}, cmdline {cmdline:?}, alive {}", proc_state(pid), alive(pid))
        };
        assert!(orphan_of(&entry(&name, pid), "orphantest"), "{name}: {}", seen(pid));
        assert!(!orphan_of(&entry(&name, pid), "other"), "another instance");
        assert!(!orphan_of(&entry("cbrc-hal", pid), "orphantest"), "another binary");
        assert!(!orphan_of(&entry(&name, 0), "orphantest"), "pid 0");
        assert_eq!(proc_state(pid).map(|c| c != 'Z'), Some(true));
        let _ = child.kill();
        let _ = child.wait();
        assert!(!orphan_of(&entry(&name, pid), "orphantest"), "exited");
        let st = StateFile {
            supervisor_pid: 1,
            instance: "orphantest".into(),
            processes: vec![entry(&name, pid)],
            record: None,
        };
        assert!(orphans(&st).is_empty());
    }

    /// The state file's format is that of earlier runs (the children's pids were in it already):
    /// a file an earlier `cbrc up` left parses, for the checks after a killed supervisor.
    #[test]
    fn an_older_state_file_parses() {
        let text = r#"{"supervisor_pid": 12, "instance": "crane0",
            "processes": [{"name": "cbrc-hal", "pid": 13, "restarts": 0}], "record": null}"#;
        let st: StateFile = serde_json::from_str(text).unwrap();
        assert_eq!((st.processes[0].name.as_str(), st.processes[0].pid), ("cbrc-hal", 13));
    }
}
