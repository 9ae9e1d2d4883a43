//! `cbrc-planner`: the planner process (it lives in the `cbrc` crate, next to the
//! supervisor that starts it; the planning itself is `cbrc_planner`). Serves `cmd/planner` (move, damp), plans from
//! the HAL's commanded drum state and the estimator's swing state, publishes
//! `planner/trajectory` and `planner/status` (also every 100 ms as the heartbeat the
//! HAL watches). Planning runs here, never in the control loop.
//!
//! A move or damp is refused, with the reason, while the estimate cannot be trusted (a value
//! not finite, `OUT_OF_RANGE`, a step loss being resolved: `plan_link::estimate_refusal` says
//! which flags and why); the planner library refuses a start state that is not finite, naming
//! the field.
//!
//! A plan starts at a time a little in the future (`start_t_ns`): the swing state is
//! propagated to that instant (free linear pendulum), so a damping plan meets the
//! swing where it will be, not where it was when the request came.
//!
//! With `--state-file` (`cbrc up` gives `<runtime dir>/cbrc-<instance>.planner.json`) the live
//! parameters, their revision, the last plan id and that plan's outcome are written to that file,
//! atomically (a temporary file renamed over it), after each accepted change and before each plan
//! is published, and read at start: a planner the supervisor restarts plans with the limits the
//! operator set, its plan ids continue where its predecessor's stopped, and its `planner/status`
//! reports its predecessor's last plan until it makes one. `planner/status` is the last plan made;
//! a request the planner library refuses sets its `error_code` (1) and keeps the plan's fields. The start-up line
//! says when saved parameters were resumed. `planner/params` carries every parameter at start,
//! each accepted change, and every parameter again when a new subscriber appears (a recorder
//! restarted later), checked with the heartbeat.

use anyhow::{anyhow, Result};
use cbrc_ipc::say;
use cbrc_model::config::{Axis, PerAxis};
use cbrc_planner::dynamics::SwingState;
use cbrc_planner::trajectory::AxisSample;
use cbrc_planner::{CraneState, PlanMode, PlanRequest, Planner, PlannerParams};
use cbrc_shm_schema::{
    command, get_text, put_text, topic, CommandRecord, CommandReply, EstimatorState, HalState, HalSteps, ParamRecord,
    PlannerStatus, Trajectory,
};
use clap::Parser;
use iceoryx2::prelude::{CallbackProgression, PortFactory as _, ServiceName};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

#[path = "../config_file.rs"]
mod config_file;
#[path = "../plan_link.rs"]
#[allow(dead_code)]
mod plan_link;
use plan_link::{estimate_refusal, significant_swing, to_message};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The cbrc planner process.
#[derive(Debug, Parser)]
#[command(name = "cbrc-planner", version)]
struct Args {
    /// Instance name; default $CBRC_INSTANCE or crane0.
    #[arg(long)]
    instance: Option<String>,
    /// Crane configuration (TOML); default: the embedded prototype.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Estimates older than this (ms) refuse new moves, 1 to 60000.
    #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    estimate_timeout_ms: u64,
    /// Lead time between the end of planning and the plan's start (ms), 0 to 10000.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u64).range(0..=10_000))]
    lead_ms: u64,
    /// Keep the live parameters and the last plan id in this file (written after each accepted
    /// change and before each plan, read at start): a restarted planner resumes them.
    #[arg(long, value_name = "FILE")]
    state_file: Option<PathBuf>,
}

/// What a restarted planner resumes (the `--state-file`): the live parameters, their revision,
/// the last plan id handed out and that plan's outcome (so `planner/status`, and `cbrc status`,
/// still show the last plan made after a restart). Values are kept as text (Rust's shortest
/// round-trip form), so a resumed parameter set has exactly the bits, and the hash, of the one
/// saved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SavedState {
    /// The instance whose planner wrote it.
    instance: String,
    /// Revision of the parameter set (`planner/params`): 0 at the run's start, +1 per change.
    revision: u64,
    /// The last plan id handed out (0: none yet).
    last_plan_id: u64,
    /// Every parameter's value.
    params: BTreeMap<String, String>,
    /// The last plan made (`None` before the first, and in the state files of earlier versions).
    #[serde(default)]
    last_plan: Option<SavedPlan>,
}

/// The outcome of the last plan made, as `planner/status` reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SavedPlan {
    plan_id: u64,
    mode: u64,
    qp_solves: u64,
    solve_ms: f64,
    duration_s: f64,
    min_tension_n: f64,
    max_tension_n: f64,
    max_swing_rad: f64,
    params_hash: u64,
}

impl SavedPlan {
    /// The plan fields of a status (`None` when it holds no plan).
    fn of(s: &PlannerStatus) -> Option<SavedPlan> {
        (s.plan_id != 0 && s.feasible == 1).then_some(SavedPlan {
            plan_id: s.plan_id,
            mode: s.mode,
            qp_solves: s.qp_solves,
            solve_ms: s.solve_ms,
            duration_s: s.duration_s,
            min_tension_n: s.min_tension_n,
            max_tension_n: s.max_tension_n,
            max_swing_rad: s.max_swing_rad,
            params_hash: s.params_hash,
        })
    }

    /// The status that reports this plan as the last request's outcome.
    fn status(&self) -> PlannerStatus {
        PlannerStatus {
            plan_id: self.plan_id,
            feasible: 1,
            mode: self.mode,
            qp_solves: self.qp_solves,
            solve_ms: self.solve_ms,
            duration_s: self.duration_s,
            min_tension_n: self.min_tension_n,
            max_tension_n: self.max_tension_n,
            max_swing_rad: self.max_swing_rad,
            error_code: 0,
            params_hash: self.params_hash,
            ..PlannerStatus::default()
        }
    }
}

impl SavedState {
    fn of(
        instance: &str,
        params: &PlannerParams,
        revision: u64,
        last_plan_id: u64,
        last_plan: Option<SavedPlan>,
    ) -> SavedState {
        let params = PlannerParams::NAMES
            .iter()
            .map(|n| (n.to_string(), params.get(n).unwrap_or(f64::NAN).to_string()))
            .collect();
        SavedState { instance: instance.to_string(), revision, last_plan_id, params, last_plan }
    }

    /// The saved state at `path` for `instance`, its parameters applied over `base` and
    /// validated; `Ok(None)` when there is no file. The error says what is wrong with it.
    fn load(path: &Path, instance: &str, base: &PlannerParams) -> Result<Option<(SavedState, PlannerParams)>, String> {
        // The capped UTF-8 read every configuration file gets (a state is a few hundred bytes).
        let text = match cbrc_ipc::read_config_text(path) {
            Ok(t) => t,
            Err(cbrc_ipc::ConfigTextError::Read { error, .. }) if error.kind() == std::io::ErrorKind::NotFound => {
                return Ok(None)
            }
            Err(e) => return Err(format!("cannot read it: {e}")),
        };
        let st: SavedState = serde_json::from_str(&text).map_err(|e| format!("not a planner state file: {e}"))?;
        if st.instance != instance {
            return Err(format!("it is the state of instance {:?}, not of {instance:?}", st.instance));
        }
        let mut p = base.clone();
        for (name, value) in &st.params {
            let v: f64 = value.parse().map_err(|_| format!("{name} = {value:?} is not a number"))?;
            p.set(name, v).map_err(|e| format!("{name} = {value}: {e}"))?;
        }
        p.validate().map_err(|e| format!("its parameters are not valid together: {e}"))?;
        Ok(Some((st, p)))
    }

    /// Writes the state to `path` atomically: a temporary file beside it, renamed over it.
    fn save(&self, path: &Path) -> Result<(), String> {
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        let text = serde_json::to_string_pretty(self).map_err(|e| e.to_string())?;
        std::fs::write(&tmp, text).map_err(|e| format!("cannot write {}: {e}", tmp.display()))?;
        std::fs::rename(&tmp, path).map_err(|e| format!("cannot rename {} to {}: {e}", tmp.display(), path.display()))
    }
}

/// The parameters in `p` that differ from `base`, as `name = value`.
fn changed_params(p: &PlannerParams, base: &PlannerParams) -> Vec<String> {
    PlannerParams::NAMES
        .iter()
        .filter_map(|n| match (p.get(n), base.get(n)) {
            (Some(a), Some(b)) if a.to_bits() != b.to_bits() => Some(format!("{n} = {a}")),
            _ => None,
        })
        .collect()
}

/// The subscribers of `planner/params`, to see a new one (a recorder restarted later) and
/// publish every parameter for it. `None` when the service cannot be opened (it was said).
struct ParamSubscribers {
    service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<cbrc_ipc::Svc, ParamRecord, ()>,
    known: Vec<iceoryx2::identifiers::UniqueSubscriberId>,
    now: Vec<iceoryx2::identifiers::UniqueSubscriberId>,
}

impl ParamSubscribers {
    fn open(node: &cbrc_ipc::CbrcNode, instance: &str) -> Result<ParamSubscribers> {
        let name = cbrc_shm_schema::service_name(instance, topic::PLANNER_PARAMS)?;
        let sn: ServiceName = name.as_str().try_into().map_err(|e| anyhow!("service name {name}: {e:?}"))?;
        // Open only: the publisher created it with the QoS table's settings, which this checks none of.
        let service = node
            .service_builder(&sn)
            .publish_subscribe::<ParamRecord>()
            .open()
            .map_err(|e| anyhow!("cannot open {name}: {e:?}"))?;
        let mut s = ParamSubscribers { service, known: Vec::new(), now: Vec::new() };
        s.appeared();
        Ok(s)
    }

    /// Whether a subscriber appeared since the last call.
    fn appeared(&mut self) -> bool {
        self.now.clear();
        let now = &mut self.now;
        self.service.dynamic_config().list_subscribers(|d| {
            now.push(d.subscriber_id);
            CallbackProgression::Continue
        });
        let new = self.now.iter().any(|id| !self.known.contains(id));
        std::mem::swap(&mut self.known, &mut self.now);
        new
    }
}

fn mode_code(m: PlanMode) -> u64 {
    PlanMode::ALL.iter().position(|&x| x == m).unwrap_or(0) as u64
}

fn mode_of(code: u64) -> Option<PlanMode> {
    PlanMode::ALL.get(code as usize).copied()
}

fn reply(request_id: u64, accepted: bool, code: u64, value: f64, text: &str) -> CommandReply {
    CommandReply { request_id, accepted: accepted as u64, code, value, text: put_text(text) }
}

/// Free linear pendulum: the swing state after `dt_s`.
fn propagate(s: SwingState, omega: [f64; 2], dt_s: f64) -> SwingState {
    let go = |phi: f64, dphi: f64, w: f64| {
        let (sn, cs) = (w * dt_s).sin_cos();
        (phi * cs + dphi / w * sn, -phi * w * sn + dphi * cs)
    };
    let (px, dpx) = go(s.phi_x_rad, s.dphi_x_rad_s, omega[0]);
    let (py, dpy) = go(s.phi_y_rad, s.dphi_y_rad_s, omega[1]);
    SwingState { phi_x_rad: px, dphi_x_rad_s: dpx, phi_y_rad: py, dphi_y_rad_s: dpy }
}

/// `p` with `name` set to `value` (integers stay integers) and validated; the error names the
/// parameter and its allowed range.
fn with_param(p: &PlannerParams, name: &str, value: f64) -> Result<PlannerParams, String> {
    let mut p = p.clone();
    p.set(name, value).map_err(|e| match e {
        cbrc_planner::PlannerError::Config(m) => m,
        e => e.to_string(),
    })?;
    p.validate().map_err(|e| e.to_string())?;
    Ok(p)
}

fn main() -> std::process::ExitCode {
    // Its lines go through a logger thread: a stderr nobody reads does not stop the process.
    cbrc_ipc::stderr_log::with_logger("cbrc-planner", || match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            say!("cbrc-planner: error: {e:#}");
            std::process::ExitCode::from(2)
        }
    })
}

fn monotonic_ns() -> u64 {
    cbrc_hal::timing::monotonic_ns()
}

fn run() -> Result<()> {
    let args = Args::parse();
    let terminating = cbrc_ipc::install_termination_flag();
    let cfg = config_file::load(args.config.as_deref())?;
    let configured = PlannerParams::from_config(&cfg).map_err(|e| anyhow!("{e}"))?;
    let instance = cbrc_ipc::instance(args.instance.as_deref())?;
    // The state a planner of this run left (`cbrc up` removes it at a fresh start): its live
    // parameters, revision and last plan id. A file that cannot be used is said and ignored.
    let (mut params, mut param_revision, mut next_plan_id, mut start_note) = (configured.clone(), 0u64, 1u64, None);
    // The last plan made: what `planner/status` reports until the next plan (a refusal says
    // so in `error_code` and keeps it).
    let mut status = PlannerStatus::default();
    if let Some(path) = &args.state_file {
        match SavedState::load(path, &instance, &configured) {
            Ok(None) => {}
            Ok(Some((st, p))) => {
                // The planner must be buildable with them, as for a live change.
                if let Err(e) = Planner::new(&cfg, p.clone()) {
                    say!(
                        "cbrc-planner: ignoring the saved state {}: its parameters do not make a planner ({e}); \
                         starting from the configuration's parameters",
                        path.display()
                    );
                } else {
                    let changed = changed_params(&p, &configured);
                    let changed =
                        if changed.is_empty() { "the configuration's values".to_string() } else { changed.join(", ") };
                    start_note = Some(format!(
                        "resumed the saved parameters of this run from {} (revision {}: {changed}); plan ids continue \
                         after {}",
                        path.display(),
                        st.revision,
                        st.last_plan_id
                    ));
                    params = p;
                    param_revision = st.revision;
                    next_plan_id = st.last_plan_id + 1;
                    if let Some(plan) = st.last_plan {
                        status = plan.status();
                    }
                }
            }
            Err(e) => say!(
                "cbrc-planner: ignoring the saved state {}: {e}; starting from the configuration's parameters",
                path.display()
            ),
        }
    }
    let mut planner = Planner::new(&cfg, params.clone()).map_err(|e| anyhow!("{e}"))?;
    // Saves the state (when there is a state file); the error says why it could not be.
    let save =
        |params: &PlannerParams, revision: u64, last_plan_id: u64, status: &PlannerStatus| -> Result<(), String> {
            match &args.state_file {
                Some(path) => {
                    SavedState::of(&instance, params, revision, last_plan_id, SavedPlan::of(status)).save(path)
                }
                None => Ok(()),
            }
        };
    // The swing modes' angular frequencies: measured ([swing.x|y]) or the rope-length prediction.
    let omega = [Axis::X, Axis::Y].map(|m| std::f64::consts::TAU * cfg.swing_hz(m));
    let node = cbrc_ipc::node("cbrc-planner")?;
    let sub_steps = cbrc_ipc::subscriber::<HalSteps>(&node, &instance, topic::HAL_STEPS)?;
    let sub_est = cbrc_ipc::subscriber::<EstimatorState>(&node, &instance, topic::ESTIMATOR_STATE)?;
    let pub_traj = cbrc_ipc::publisher::<Trajectory>(&node, &instance, topic::PLANNER_TRAJECTORY)?;
    let pub_status = cbrc_ipc::publisher::<PlannerStatus>(&node, &instance, topic::PLANNER_STATUS)?;
    let server = cbrc_ipc::command_server(&node, &instance, topic::CMD_PLANNER)?;
    let pub_commands = cbrc_ipc::publisher::<CommandRecord>(&node, &instance, topic::PLANNER_COMMANDS)?;
    let pub_params = cbrc_ipc::publisher::<ParamRecord>(&node, &instance, topic::PLANNER_PARAMS)?;
    let (mut seq_commands, mut seq_params) = (0u64, 0u64);
    let mut publish_params = |params: &PlannerParams, revision: u64, only: Option<&str>| {
        for name in PlannerParams::NAMES {
            if only.is_some_and(|o| o != name) {
                continue;
            }
            seq_params += 1;
            let _ = pub_params.send_copy(ParamRecord {
                t_ns: monotonic_ns(),
                seq: seq_params,
                revision,
                name: put_text(name),
                value: params.get(name).unwrap_or(f64::NAN),
            });
        }
    };
    // The subscribers there are now get the first publication; one that appears later, every
    // parameter again.
    let mut param_subscribers = match ParamSubscribers::open(&node, &instance) {
        Ok(s) => Some(s),
        Err(e) => {
            say!("cbrc-planner: {e:#}: a subscriber of planner/params that starts later gets only its history");
            None
        }
    };
    // The log starts with every parameter's value.
    publish_params(&params, param_revision, None);
    match &start_note {
        Some(note) => say!("cbrc-planner: instance {instance}, ready; {note}"),
        None => say!("cbrc-planner: instance {instance}, ready"),
    }

    let mut last_steps: Option<HalSteps> = None;
    let mut last_est: Option<(EstimatorState, u64)> = None;
    let (mut seq_status, mut seq_traj) = (0u64, 0u64);
    let mut last_beat = Instant::now() - Duration::from_secs(1);
    // The plan sent last, until the HAL shows it (its id in hal/steps) or its start is a second
    // past: (id, start time in ns). Two moves sent together were both accepted and the HAL ran
    // only the second; a move is refused while the one before it has not started.
    let mut pending_plan: Option<(u64, u64)> = None;
    // What the HAL and the estimator have said: the newest of each; the HAL has taken the
    // pending plan once a step message carries its id.
    let drain = |last_steps: &mut Option<HalSteps>,
                 last_est: &mut Option<(EstimatorState, u64)>,
                 pending: &mut Option<(u64, u64)>| {
        while let Ok(Some(s)) = sub_steps.receive() {
            if pending.is_some_and(|(id, _)| s.plan_id == id) {
                *pending = None;
            }
            *last_steps = Some(*s);
        }
        while let Ok(Some(e)) = sub_est.receive() {
            *last_est = Some((*e, monotonic_ns()));
        }
    };
    while !terminating() {
        drain(&mut last_steps, &mut last_est, &mut pending_plan);
        while let Ok(Some(req)) = server.receive() {
            // A plan just made took time: the next request sees the state after it.
            drain(&mut last_steps, &mut last_est, &mut pending_plan);
            let now = monotonic_ns();
            // A plan the HAL never showed (it refused it) stops being pending a second after
            // its start.
            if pending_plan.is_some_and(|(_, start_ns)| now > start_ns + 1_000_000_000) {
                pending_plan = None;
            }
            let c = *req;
            let r = match c.kind {
                command::MOVE | command::DAMP if pending_plan.is_some() => {
                    let id = pending_plan.map_or(0, |p| p.0);
                    reply(
                        c.request_id,
                        false,
                        0,
                        0.0,
                        &format!("plan {id} has not started yet: moves are accepted when the HAL is idle"),
                    )
                }
                command::MOVE | command::DAMP => {
                    let est_age_ms = last_est.map(|(_, t)| now.saturating_sub(t) / 1_000_000);
                    match (last_steps, last_est, est_age_ms) {
                        (None, _, _) => reply(c.request_id, false, 0, 0.0, "no HAL steps received: is cbrc-hal running?"),
                        (_, None, _) => reply(c.request_id, false, 0, 0.0, "no state estimate received: moves are refused until estimates arrive"),
                        (_, _, Some(age)) if age > args.estimate_timeout_ms => reply(
                            c.request_id,
                            false,
                            0,
                            0.0,
                            &format!("state estimate is {age} ms old (limit {} ms): moves are refused until estimates return", args.estimate_timeout_ms),
                        ),
                        (Some(steps), Some(_), _) if steps.hal_state != HalState::Idle as u64 => {
                            let name = HalState::from_code(steps.hal_state).map(|s| s.name()).unwrap_or("unknown");
                            reply(c.request_id, false, 0, 0.0, &format!("the HAL is in state {name}: moves are accepted when it is idle"))
                        }
                        (Some(_), Some((est, _)), _) if estimate_refusal(&est).is_some() => {
                            reply(c.request_id, false, 0, 0.0, &estimate_refusal(&est).unwrap_or_default())
                        }
                        (Some(steps), Some((est, _)), _) => {
                            let mode = if c.kind == command::DAMP { Some(PlanMode::SwingFree) } else { mode_of(c.mode) };
                            match mode {
                                None => reply(c.request_id, false, 0, 0.0, "unknown planner mode code"),
                                Some(mode) => {
                                    let alpha = PerAxis {
                                        x: AxisSample::rest(steps.commanded_alpha_rad[0]),
                                        y: AxisSample::rest(steps.commanded_alpha_rad[1]),
                                    };
                                    let swing_now = significant_swing(&est, c.kind == command::DAMP);
                                    let goal = if c.kind == command::DAMP {
                                        let m = planner.model();
                                        let at = |axis: Axis, a: f64| m.axis(axis).position_of(a).unwrap_or(f64::NAN);
                                        [at(Axis::X, alpha.x.alpha_rad), at(Axis::Y, alpha.y.alpha_rad)]
                                    } else {
                                        [c.x_m, c.y_m]
                                    };
                                    // Plan for a start a little ahead: the swing as it will be then.
                                    let mut lead_s = 0.06 + args.lead_ms as f64 * 1e-3;
                                    let mut result = None;
                                    for _ in 0..2 {
                                        let start = CraneState { alpha, swing: propagate(swing_now, omega, lead_s) };
                                        let req = PlanRequest { start, goal_m: goal, mode };
                                        let t_req = Instant::now();
                                        let r = planner.plan(&req);
                                        let took = t_req.elapsed().as_secs_f64();
                                        if took + args.lead_ms as f64 * 1e-3 <= lead_s || r.is_err() {
                                            result = Some(r);
                                            break;
                                        }
                                        lead_s = took * 1.5 + args.lead_ms as f64 * 1e-3;
                                        result = Some(r);
                                    }
                                    let t_start = now + (lead_s * 1e9) as u64;
                                    match result.expect("planned at least once") {
                                        Err(e) => {
                                            // The last request was refused: said by `error_code`, the last plan made
                                            // kept in the other fields (a refusal that reported plan 0, infeasible,
                                            // made `cbrc status` lose the last plan).
                                            status.error_code = 1;
                                            reply(c.request_id, false, 0, 0.0, &e.to_string())
                                        }
                                        Ok(plan) => {
                                            let id = next_plan_id;
                                            next_plan_id += 1;
                                            let ev = &plan.evaluation;
                                            status = PlannerStatus {
                                                plan_id: id,
                                                feasible: 1,
                                                mode: mode_code(mode),
                                                qp_solves: plan.qp_solves as u64,
                                                solve_ms: plan.solve_ms,
                                                duration_s: plan.duration_s,
                                                min_tension_n: ev.min_tension_n,
                                                max_tension_n: ev.max_tension_n,
                                                max_swing_rad: ev.max_swing_rad(),
                                                error_code: 0,
                                                params_hash: planner.params().revision(),
                                                ..status
                                            };
                                            // Saved before the plan exists for anyone: a planner
                                            // restarted after it never hands out its id again, and
                                            // reports this plan as the last one made.
                                            if let Err(e) = save(&params, param_revision, id, &status) {
                                                say!("cbrc-planner: plan {id}: the state was not saved: {e}");
                                            }
                                            seq_traj += 1;
                                            let msg = to_message(&plan, id, t_start, monotonic_ns(), seq_traj);
                                            let _ = pub_traj.send_copy(*msg);
                                            pending_plan = Some((id, t_start));
                                            let mut text = format!("plan {id}: {:.3} s, {:.1} ms", plan.duration_s, plan.solve_ms);
                                            // Below step_ripple_factor 1 a goal where one step can slacken a cable plans; say so.
                                            if let Ok(Some(w)) = planner.goal_step_warning(goal) {
                                                text = format!("{text}; warning: {w}");
                                            }
                                            reply(c.request_id, true, id, plan.duration_s, &text)
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
                command::PARAM_LIST => {
                    let names = PlannerParams::NAMES;
                    match names.get(c.index as usize) {
                        Some(n) => reply(c.request_id, true, names.len() as u64, params.get(n).unwrap_or(f64::NAN), n),
                        None => reply(c.request_id, false, names.len() as u64, 0.0, "index past the last parameter"),
                    }
                }
                command::PARAM_GET => {
                    let name = get_text(&c.param_name);
                    match params.get(&name) {
                        Some(v) => reply(c.request_id, true, 0, v, &name),
                        None => reply(
                            c.request_id,
                            false,
                            0,
                            0.0,
                            &format!("unknown planner parameter {name:?}: see cbrc param list"),
                        ),
                    }
                }
                command::PARAM_SET => {
                    let name = get_text(&c.param_name);
                    match with_param(&params, &name, c.value)
                        .and_then(|p| Planner::new(&cfg, p.clone()).map(|pl| (p, pl)).map_err(|e| e.to_string()))
                    {
                        Ok((p, pl)) => {
                            params = p;
                            planner = pl;
                            param_revision += 1;
                            publish_params(&params, param_revision, Some(&name));
                            let saved = match save(&params, param_revision, next_plan_id - 1, &status) {
                                Ok(()) => String::new(),
                                Err(e) => {
                                    say!(
                                        "cbrc-planner: {name} = {}: the state was not saved: {e}",
                                        cbrc_model::num::Num(c.value)
                                    );
                                    "; not saved: a restarted planner would not keep it".to_string()
                                }
                            };
                            reply(
                                c.request_id,
                                true,
                                0,
                                c.value,
                                &format!("{name} = {}: takes effect with the next plan{saved}", c.value),
                            )
                        }
                        Err(e) => reply(c.request_id, false, 0, c.value, &e),
                    }
                }
                _ => reply(
                    c.request_id,
                    false,
                    0,
                    0.0,
                    "unknown command for the planner: allowed move, damp, param list/get/set",
                ),
            };
            let _ = req.send_copy(r);
            seq_commands += 1;
            let _ =
                pub_commands.send_copy(CommandRecord { t_ns: monotonic_ns(), seq: seq_commands, request: c, reply: r });
            last_beat = Instant::now() - Duration::from_secs(1);
        }
        if last_beat.elapsed() >= Duration::from_millis(100) {
            if param_subscribers.as_mut().is_some_and(ParamSubscribers::appeared) {
                publish_params(&params, param_revision, None);
            }
            seq_status += 1;
            status.t_ns = monotonic_ns();
            status.seq = seq_status;
            let _ = pub_status.send_copy(status);
            last_beat = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    say!("cbrc-planner: exiting");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reply of `cbrc param set` to a huge value: short, naming the value and the range.
    #[test]
    fn a_huge_parameter_value_is_refused_in_a_short_reply() {
        let base = PlannerParams::default();
        let e = with_param(&base, "swing_max_rad", 1e300).unwrap_err();
        assert_eq!(e, "planner parameter swing_max_rad = 1e300 is out of range: (0, 0.6]");
        let e = with_param(&base, "grid_steps", 1e300).unwrap_err();
        assert_eq!(e, "planner parameter grid_steps = 1e300 is out of range: [10, 1000]");
        let e = with_param(&base, "grid_steps", 40.5).unwrap_err();
        assert_eq!(e, "grid_steps = 40.5 is not allowed: grid_steps is a whole number");
    }

    #[test]
    fn a_saved_state_resumes_the_same_bits_and_a_bad_one_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cbrc-x.planner.json");
        let base = PlannerParams::default();
        assert_eq!(SavedState::load(&path, "x", &base), Ok(None));
        let p = with_param(&with_param(&base, "swing_max_rad", 0.1).unwrap(), "tension_margin_n", 1.0 / 3.0).unwrap();
        SavedState::of("x", &p, 2, 17, None).save(&path).unwrap();
        assert!(!dir.path().join("cbrc-x.planner.json.tmp").exists(), "renamed, not copied");
        let (st, q) = SavedState::load(&path, "x", &base).unwrap().unwrap();
        assert_eq!((st.revision, st.last_plan_id), (2, 17));
        assert_eq!(q.revision(), p.revision(), "the same parameter set, bit for bit");
        assert_eq!(changed_params(&q, &base), ["swing_max_rad = 0.1", &format!("tension_margin_n = {}", 1.0 / 3.0)]);
        // Saved again over it: replaced.
        SavedState::of("x", &base, 3, 18, None).save(&path).unwrap();
        assert_eq!(SavedState::load(&path, "x", &base).unwrap().unwrap().0.last_plan_id, 18);

        let err = |text: &str| {
            std::fs::write(&path, text).unwrap();
            SavedState::load(&path, "x", &base).unwrap_err()
        };
        let state = |params: &str| format!(r#"{{"instance":"x","revision":1,"last_plan_id":0,"params":{{{params}}}}}"#);
        assert!(err("{").contains("not a planner state file"));
        let e = err(&state(r#""swing_max_rad":"0.1""#).replace("\"x\"", "\"y\""));
        assert!(e.contains("instance \"y\", not of \"x\""), "{e}");
        let e = err(&state(r#""swing_max_rad":"5""#));
        assert!(e.contains("swing_max_rad") && e.contains("(0, 0.6]"), "{e}");
        let e = err(&state(r#""swing_max_rad":"fast""#));
        assert!(e.contains("swing_max_rad = \"fast\" is not a number"), "{e}");
        let e = err(&state(r#""no_such_param":"1""#));
        assert!(e.contains("no_such_param"), "{e}");
    }
}
