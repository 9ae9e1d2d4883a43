//! The messages the cbrc processes exchange over iceoryx2 shared memory, their
//! service names, and the schema descriptions the recorder embeds in logs.
//!
//! No logic lives here: only types, names and descriptions. Every message is
//! `#[repr(C)]`, `ZeroCopySend` with an explicit `type_name` (`cbrc::<Name>`), built
//! only from 8-byte fields (`u64`, `i64`, `f64` and arrays of them, or of other
//! messages), so it has no padding — the [`Message::FIELD_BYTES`] of every message
//! equals its size, which a test checks. A struct without padding has a CDR
//! encoding that is its own bytes after the 4-byte encapsulation header
//! (NOTES.md, "mcap"), so the recorder writes the shared-memory bytes as they are and
//! standard tools decode them with the `ros2msg` text of [`Message::ros2msg`].
//!
//! Times are `CLOCK_MONOTONIC` nanoseconds (`t_ns`); every publisher numbers its
//! messages (`seq`). Units are SI and in the field names.

#![warn(missing_docs)]

use iceoryx2::prelude::ZeroCopySend;

/// Version of this schema; bumped on any change of a message's layout.
pub const SCHEMA_VERSION: u64 = 2;

/// Default instance name (the `<instance>` of `cbrc/<instance>/<topic>`).
pub const DEFAULT_INSTANCE: &str = "crane0";

/// Most knots a [`Trajectory`] carries.
pub const MAX_KNOTS: usize = 2048;

/// Number of states in the estimator's covariance diagonal.
pub const ESTIMATOR_STATES: usize = 16;

/// Bytes of a parameter name in [`Command`].
pub const PARAM_NAME_BYTES: usize = 48;

/// Bytes of the text in a [`CommandReply`].
pub const REPLY_TEXT_BYTES: usize = 120;

/// A message type: its schema name, field layout and ros2msg description.
pub trait Message: Copy + core::fmt::Debug + 'static {
    /// Schema name, e.g. `cbrc/HalSteps` (also the recorder's schema name).
    const SCHEMA_NAME: &'static str;
    /// Sum of the sizes of the fields: equal to `size_of::<Self>()` when there is no padding.
    const FIELD_BYTES: usize;
    /// `(name, rust type)` of each field, in order.
    const FIELDS: &'static [(&'static str, &'static str)];
    /// The message's ros2msg text (without dependencies).
    fn ros2msg_own() -> String {
        fields_to_ros2msg(Self::FIELDS)
    }
    /// The full ros2msg schema text, with the definitions of nested messages appended
    /// in the `=====` / `MSG: pkg/Name` form that MCAP readers expect.
    fn ros2msg() -> String;
}

fn fields_to_ros2msg(fields: &[(&str, &str)]) -> String {
    let mut out = String::new();
    for (name, ty) in fields {
        out.push_str(&ros2_type(ty));
        out.push(' ');
        out.push_str(name);
        out.push('\n');
    }
    out
}

/// The ros2msg type of one of our Rust field types.
fn ros2_type(rust: &str) -> String {
    let rust = rust.replace(' ', "");
    if let Some(inner) = rust.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
        let (elem, n) = inner.split_once(';').unwrap_or((inner, "0"));
        let n = array_len_constant(n).map_or_else(|| n.to_string(), |v| v.to_string());
        return format!("{}[{n}]", ros2_type(elem));
    }
    match rust.as_str() {
        "f64" => "float64".into(),
        "u64" => "uint64".into(),
        "i64" => "int64".into(),
        "u8" => "uint8".into(),
        other => format!("cbrc/{other}"),
    }
}

macro_rules! message {
    ($(#[$m:meta])* $name:ident = $type_name:literal { $($(#[$fm:meta])* $f:ident : $t:ty),* $(,)? } $(deps [$($dep:ty),*])?) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
        #[type_name($type_name)]
        #[repr(C)]
        pub struct $name {
            $($(#[$fm])* pub $f: $t,)*
        }

        impl Message for $name {
            const SCHEMA_NAME: &'static str = concat!("cbrc/", stringify!($name));
            const FIELD_BYTES: usize = 0 $(+ core::mem::size_of::<$t>())*;
            const FIELDS: &'static [(&'static str, &'static str)] = &[$((stringify!($f), stringify!($t))),*];
            fn ros2msg() -> String {
                #[allow(unused_mut)]
                let mut text = Self::ros2msg_own();
                $($(
                    text.push_str("================================================================================\n");
                    text.push_str(&format!("MSG: {}\n", <$dep as Message>::SCHEMA_NAME));
                    text.push_str(&<$dep as Message>::ros2msg_own());
                )*)?
                text
            }
        }

        impl Default for $name {
            fn default() -> Self {
                // All fields are plain numbers: zero is a valid value of each.
                // SAFETY: every field is an integer, a float or an array of those (or of
                // messages built the same way), for which the all-zero bit pattern is valid.
                unsafe { core::mem::zeroed() }
            }
        }
    };
}

/// Lifecycle state of the HAL (DESIGN.md §4 "Safety"), as carried in `hal_state` / `state`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u64)]
pub enum HalState {
    /// Motors off; needs `reset` to become `Idle`.
    Disabled = 0,
    /// Motors on, at rest, accepting motion.
    Idle = 1,
    /// Executing a trajectory.
    Moving = 2,
    /// Bringing the axes to rest within the limits.
    Stopping = 3,
    /// A fault stopped the motion; needs `reset`.
    Fault = 4,
    /// Emergency stop; needs `reset`.
    EStop = 5,
}

impl HalState {
    /// From the wire value; `None` for an unknown code.
    pub fn from_code(code: u64) -> Option<Self> {
        Some(match code {
            0 => Self::Disabled,
            1 => Self::Idle,
            2 => Self::Moving,
            3 => Self::Stopping,
            4 => Self::Fault,
            5 => Self::EStop,
            _ => return None,
        })
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Disabled => "disabled",
            Self::Idle => "idle",
            Self::Moving => "moving",
            Self::Stopping => "stopping",
            Self::Fault => "fault",
            Self::EStop => "estop",
        }
    }
}

/// Fault bits of [`HalStatus::faults`].
pub mod fault {
    /// A cable's tension fell below the slack threshold.
    pub const SLACK_CABLE: u64 = 1 << 0;
    /// A cable's tension exceeded the limit.
    pub const OVER_TENSION: u64 = 1 << 1;
    /// The commanded or estimated position left the workspace.
    pub const OUTSIDE_WORKSPACE: u64 = 1 << 2;
    /// Estimated step loss beyond the bound.
    pub const STEP_LOSS: u64 = 1 << 3;
    /// Link to the MCU lost.
    pub const MCU_LINK: u64 = 1 << 4;
    /// Link to the load cell lost.
    pub const LOAD_CELL_LINK: u64 = 1 << 5;
    /// A streak of control-loop overruns.
    pub const OVERRUN_STREAK: u64 = 1 << 6;
    /// The planner's heartbeat stopped during a move.
    pub const PLANNER_LOST: u64 = 1 << 7;
    /// The HAL was restarted (by the supervisor, after the previous one died) and does not know
    /// the position: it assumes the crane is at the last step counts the previous HAL
    /// published (`--last-steps`), or at `--start` when they were not known, and stays in
    /// `Fault` until an operator's `reset`, whose reply says what it assumes.
    pub const POSITION_UNVERIFIED: u64 = 1 << 8;
}

message! {
    /// `hal/steps`, at the control rate: the step position of each axis and what was commanded.
    HalSteps = "cbrc::HalSteps" {
        /// Time of the control cycle (ns, CLOCK_MONOTONIC).
        t_ns: u64,
        /// Sequence number of this publisher.
        seq: u64,
        /// Executed commanded step position per axis `[x, y]` (motor steps).
        steps: [i64; 2],
        /// Commanded drum angle per axis (rad).
        commanded_alpha_rad: [f64; 2],
        /// Commanded drum speed per axis (rad/s).
        commanded_dalpha_rad_s: [f64; 2],
        /// Commanded drum acceleration per axis (rad/s²).
        commanded_ddalpha_rad_s2: [f64; 2],
        /// [`HalState`] code.
        hal_state: u64,
        /// Plan being executed (0: none).
        plan_id: u64,
    }
}

message! {
    /// `hal/tension`: one load-cell sample.
    HalTension = "cbrc::HalTension" {
        /// Time the HAL published it (ns).
        t_ns: u64,
        /// Sequence number of this publisher.
        seq: u64,
        /// Time the sample was taken (ns); may lag `t_ns`.
        sample_t_ns: u64,
        /// Index of the load cell in the configuration.
        cell_index: u64,
        /// Cable: `10 × module + cable` (module 1..3, cable 1..2), e.g. 31 = HMCM 3 cable 1
        /// ([`cable_code`]).
        cable_code: u64,
        /// Calibrated tension (N).
        tension_n: f64,
        /// Raw reading (ADC counts).
        raw: f64,
    }
}

message! {
    /// `hal/status`, at 10 Hz and on change: lifecycle, faults, loop timing.
    HalStatus = "cbrc::HalStatus" {
        /// Time (ns).
        t_ns: u64,
        /// Sequence number of this publisher.
        seq: u64,
        /// [`SCHEMA_VERSION`] of the publisher.
        schema_version: u64,
        /// [`HalState`] code.
        state: u64,
        /// [`fault`] bits.
        faults: u64,
        /// Plan being executed (0: none).
        plan_id: u64,
        /// Knots of the current plan not yet executed.
        queue_knots: u64,
        /// Control periods executed since start (with the sim backend, the periods a late loop
        /// missed are executed when it runs again and counted).
        cycles: u64,
        /// Control cycles that missed their deadline.
        overruns: u64,
        /// Median period of the last status interval (ns).
        period_p50_ns: u64,
        /// Largest deviation of the period from nominal in the last interval (ns).
        jitter_max_ns: u64,
        /// 99th percentile of the deviation of the period from nominal in the last interval (ns).
        jitter_p99_ns: u64,
        /// Process id of the HAL.
        pid: u64,
        /// Trajectories refused since start (malformed, not starting where the axes are, outside the range, wrong state).
        rejected_plans: u64,
        /// Simulated time of the sim backend (ns; 0 with hardware).
        sim_time_ns: u64,
    }
}

message! {
    /// One knot of a trajectory: time from the plan's start and the drum states.
    Knot = "cbrc::Knot" {
        /// Time since the plan's start (s).
        t_s: f64,
        /// Drum angles `[x, y]` (rad).
        alpha_rad: [f64; 2],
        /// Drum speeds (rad/s).
        dalpha_rad_s: [f64; 2],
        /// Drum accelerations (rad/s²).
        ddalpha_rad_s2: [f64; 2],
    }
}

message! {
    /// `planner/trajectory`: a whole planned move.
    Trajectory = "cbrc::Trajectory" {
        /// Time of publication (ns).
        t_ns: u64,
        /// Sequence number of this publisher.
        seq: u64,
        /// Plan id (never 0).
        plan_id: u64,
        /// When the HAL is to start executing it (ns, CLOCK_MONOTONIC); 0 or a past time: at once.
        start_t_ns: u64,
        /// Number of valid knots in `knots`.
        n_knots: u64,
        /// The knots; only the first `n_knots` are valid.
        knots: [Knot; MAX_KNOTS],
    }
    deps [Knot]
}

message! {
    /// `planner/status`: the last plan the planner made, and how its latest request ended.
    PlannerStatus = "cbrc::PlannerStatus" {
        /// Time (ns).
        t_ns: u64,
        /// Sequence number of this publisher.
        seq: u64,
        /// Id of the last plan made (0 before the first); a refused request keeps it, and the
        /// fields below describe that plan.
        plan_id: u64,
        /// 1 when a feasible plan was produced.
        feasible: u64,
        /// Planner mode code.
        mode: u64,
        /// QP solves used.
        qp_solves: u64,
        /// Planning time (ms).
        solve_ms: f64,
        /// Predicted duration (s).
        duration_s: f64,
        /// Predicted lowest cable tension (N).
        min_tension_n: f64,
        /// Predicted highest cable tension (N).
        max_tension_n: f64,
        /// Predicted largest swing angle (rad).
        max_swing_rad: f64,
        /// How the latest request ended: 0, it made plan `plan_id`; 1, it was refused (no plan
        /// made; the reason is in the command's reply).
        error_code: u64,
        /// The planner parameters this plan was made with: `cbrc_planner::PlannerParams::revision`,
        /// a hash of every value (0 before the first plan).
        params_hash: u64,
    }
}

message! {
    /// `estimator/state`, at the control rate.
    EstimatorState = "cbrc::EstimatorState" {
        /// Time of the estimate (ns).
        t_ns: u64,
        /// Sequence number of this publisher.
        seq: u64,
        /// Drum angles `[x, y]` (rad).
        alpha_rad: [f64; 2],
        /// Drum speeds (rad/s).
        dalpha_rad_s: [f64; 2],
        /// Load position in the crane frame `[x, y]` (m).
        load_pos_m: [f64; 2],
        /// Load velocity (m/s).
        load_vel_m_s: [f64; 2],
        /// Frame position `[x, y]` (m).
        frame_pos_m: [f64; 2],
        /// Frame velocity (m/s).
        frame_vel_m_s: [f64; 2],
        /// Swing angles: the frame's along x, the load's along y (rad).
        swing_rad: [f64; 2],
        /// Swing rates (rad/s).
        swing_rate_rad_s: [f64; 2],
        /// Step-loss offsets per axis (motor steps).
        step_loss_steps: [f64; 2],
        /// Estimated load mass (kg).
        load_mass_kg: f64,
        /// Diagonal of the state covariance (state units squared; unused entries 0).
        cov_diag: [f64; ESTIMATOR_STATES],
        /// Flag bits: 0/1 step loss suspected x/y, 2/3 step loss confirmed x/y, 4.. load cell i
        /// missing, 12 open loop (no load cell), 13 position out of range.
        flags: u64,
        /// Tension samples rejected so far: outliers, invalid values, and samples of a cable
        /// the estimator has no load cell on.
        outliers: u64,
    }
}

message! {
    /// `sim/truth`, at the control rate from the sim backend: the simulator's true state.
    SimTruth = "cbrc::SimTruth" {
        /// Time (ns).
        t_ns: u64,
        /// Sequence number of this publisher.
        seq: u64,
        /// True drum angles (rad).
        alpha_rad: [f64; 2],
        /// True drum speeds (rad/s).
        omega_rad_s: [f64; 2],
        /// Load position in the crane frame `[x, y, z]` (m).
        load_pos_m: [f64; 3],
        /// Load velocity (m/s).
        load_vel_m_s: [f64; 3],
        /// Frame position `[x, y, z]` (m).
        frame_pos_m: [f64; 3],
        /// Swing angles: the frame's along x, the load's along y (rad).
        swing_rad: [f64; 2],
        /// Swing rates (rad/s).
        swing_rate_rad_s: [f64; 2],
        /// Tensions of the six cables, HMCM 1 cables 1–2, HMCM 2, HMCM 3 (N).
        tensions_n: [f64; 6],
        /// Lost steps per axis (motor steps).
        lost_steps: [i64; 2],
        /// Bit `i` set: cable `i` (order of `tensions_n`) is slack.
        slack_mask: u64,
    }
}

/// Kinds of [`Command`].
pub mod command {
    /// Move to `(x_m, y_m)` with planner mode `mode`.
    pub const MOVE: u64 = 1;
    /// Bring the axes to rest within the limits.
    pub const STOP: u64 = 2;
    /// Emergency stop: motors off at once.
    pub const ESTOP: u64 = 3;
    /// Clear `Fault`, `EStop` or `Disabled` to `Idle`.
    pub const RESET: u64 = 4;
    /// Read parameter `param_name`.
    pub const PARAM_GET: u64 = 5;
    /// Set parameter `param_name` to `value`.
    pub const PARAM_SET: u64 = 6;
    /// Plan from the current state to rest at the current position (damp a swing).
    pub const DAMP: u64 = 7;
    /// List parameters (reply text carries one entry per request `index`).
    pub const PARAM_LIST: u64 = 8;
}

message! {
    /// `cmd/*` requests (request-response).
    Command = "cbrc::Command" {
        /// A [`command`] kind.
        kind: u64,
        /// Caller's id, echoed in the reply.
        request_id: u64,
        /// Target x (m) for a move.
        x_m: f64,
        /// Target y (m) for a move.
        y_m: f64,
        /// Planner mode code for a move.
        mode: u64,
        /// Parameter value for a set.
        value: f64,
        /// Index for a list.
        index: u64,
        /// Parameter name, UTF-8, zero-padded.
        param_name: [u8; PARAM_NAME_BYTES],
    }
}

message! {
    /// Reply to a [`Command`].
    CommandReply = "cbrc::CommandReply" {
        /// The request's id.
        request_id: u64,
        /// 1 accepted, 0 refused.
        accepted: u64,
        /// Plan id or other numeric result.
        code: u64,
        /// Parameter value (get/set/list).
        value: f64,
        /// Human-readable text, UTF-8, zero-padded (the reason of a refusal names the limit).
        text: [u8; REPLY_TEXT_BYTES],
    }
}

message! {
    /// `hal/commands`, `planner/commands`: every command a server handled, with its reply.
    /// Request-response services cannot be observed by a third process in iceoryx2, so each
    /// server publishes what it did and the recorder logs it.
    CommandRecord = "cbrc::CommandRecord" {
        /// Time the reply was sent (ns).
        t_ns: u64,
        /// Sequence number of this publisher.
        seq: u64,
        /// The request.
        request: Command,
        /// The reply sent.
        reply: CommandReply,
    }
    deps [Command, CommandReply]
}

message! {
    /// `planner/params`: the value of one planner parameter, published for every parameter when
    /// the planner starts, for each accepted change, and again for every parameter when a new
    /// subscriber appears (a recorder started later gets the current set).
    ParamRecord = "cbrc::ParamRecord" {
        /// Time (ns).
        t_ns: u64,
        /// Sequence number of this publisher.
        seq: u64,
        /// Revision of the parameter set: 0 at start, +1 for each accepted change.
        revision: u64,
        /// Parameter name, UTF-8, zero-padded.
        name: [u8; PARAM_NAME_BYTES],
        /// Value (the parameter's unit, see `cbrc param list`).
        value: f64,
    }
}

/// The field table ([`Message::FIELDS`]) of the message with schema name `schema_name`
/// (`cbrc/HalSteps`, ...), for readers that walk a message's bytes by name.
pub fn fields_of(schema_name: &str) -> Option<&'static [(&'static str, &'static str)]> {
    fn f<T: Message>(name: &str) -> Option<&'static [(&'static str, &'static str)]> {
        (name == T::SCHEMA_NAME).then_some(T::FIELDS)
    }
    f::<HalSteps>(schema_name)
        .or_else(|| f::<HalTension>(schema_name))
        .or_else(|| f::<HalStatus>(schema_name))
        .or_else(|| f::<Knot>(schema_name))
        .or_else(|| f::<Trajectory>(schema_name))
        .or_else(|| f::<PlannerStatus>(schema_name))
        .or_else(|| f::<EstimatorState>(schema_name))
        .or_else(|| f::<SimTruth>(schema_name))
        .or_else(|| f::<Command>(schema_name))
        .or_else(|| f::<CommandReply>(schema_name))
        .or_else(|| f::<CommandRecord>(schema_name))
        .or_else(|| f::<ParamRecord>(schema_name))
}

/// The value of an array-length constant used in a field type (`MAX_KNOTS`, ...).
pub fn array_len_constant(name: &str) -> Option<usize> {
    Some(match name {
        "MAX_KNOTS" => MAX_KNOTS,
        "ESTIMATOR_STATES" => ESTIMATOR_STATES,
        "PARAM_NAME_BYTES" => PARAM_NAME_BYTES,
        "REPLY_TEXT_BYTES" => REPLY_TEXT_BYTES,
        _ => return None,
    })
}

/// Topics, each the `<topic>` of `cbrc/<instance>/<topic>`.
pub mod topic {
    /// [`crate::HalSteps`].
    pub const HAL_STEPS: &str = "hal/steps";
    /// [`crate::HalTension`].
    pub const HAL_TENSION: &str = "hal/tension";
    /// [`crate::HalStatus`].
    pub const HAL_STATUS: &str = "hal/status";
    /// [`crate::Trajectory`].
    pub const PLANNER_TRAJECTORY: &str = "planner/trajectory";
    /// [`crate::PlannerStatus`].
    pub const PLANNER_STATUS: &str = "planner/status";
    /// [`crate::EstimatorState`].
    pub const ESTIMATOR_STATE: &str = "estimator/state";
    /// [`crate::SimTruth`].
    pub const SIM_TRUTH: &str = "sim/truth";
    /// Commands to the planner (request-response [`crate::Command`] → [`crate::CommandReply`]).
    pub const CMD_PLANNER: &str = "cmd/planner";
    /// Commands to the HAL (request-response).
    pub const CMD_HAL: &str = "cmd/hal";
    /// [`crate::CommandRecord`]: the commands the HAL handled.
    pub const HAL_COMMANDS: &str = "hal/commands";
    /// [`crate::CommandRecord`]: the commands the planner handled.
    pub const PLANNER_COMMANDS: &str = "planner/commands";
    /// [`crate::ParamRecord`]: the planner's parameter values.
    pub const PLANNER_PARAMS: &str = "planner/params";
}

/// Why an instance name is refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadInstance(pub String);

impl core::fmt::Display for BadInstance {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "instance name {:?} is not allowed: use 1 to 32 of A-Z a-z 0-9 _ -", self.0)
    }
}

impl std::error::Error for BadInstance {}

/// Checks an instance name: 1 to 32 characters of `A-Z a-z 0-9 _ -`.
pub fn check_instance(instance: &str) -> Result<(), BadInstance> {
    let ok = !instance.is_empty()
        && instance.len() <= 32
        && instance.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(BadInstance(instance.to_string()))
    }
}

/// The `hal/tension` code of HMCM `module`'s cable `cable`: `10 × module + cable` (31 = HMCM
/// 3 cable 1).
pub const fn cable_code(module: u8, cable: u8) -> u64 {
    10 * module as u64 + cable as u64
}

/// The service name `cbrc/<instance>/<topic>`.
pub fn service_name(instance: &str, topic: &str) -> Result<String, BadInstance> {
    check_instance(instance)?;
    Ok(format!("cbrc/{instance}/{topic}"))
}

/// The mark [`put_text`] ends a cut text with ("…", 3 bytes of UTF-8).
pub const CUT_MARK: &str = "\u{2026}";

/// Writes `text` into a zero-padded fixed byte field. A text longer than the field is cut at a
/// character boundary and ends with [`CUT_MARK`], so a reader sees that it was cut (a reply's
/// reason no longer stops mid-number as if complete); a field shorter than the mark is only cut.
/// Allocation-free.
pub fn put_text<const N: usize>(text: &str) -> [u8; N] {
    if text.len() > N {
        return put_cut_text(text);
    }
    let mut out = [0u8; N];
    out[..text.len()].copy_from_slice(text.as_bytes());
    out
}

/// The field of a text known to have been cut (`text` is what is left of it, of any length):
/// as much of it as leaves room for [`CUT_MARK`], cut at a character boundary, then the mark
/// (only cut when the field is shorter than the mark). What [`put_text`] does with a text too
/// long; the HAL's allocation-free reply writer calls it when its formatted text did not fit.
pub fn put_cut_text<const N: usize>(text: &str) -> [u8; N] {
    let mut out = [0u8; N];
    let mark = if N >= CUT_MARK.len() { CUT_MARK } else { "" };
    let mut end = text.len().min(N - mark.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&text.as_bytes()[..end]);
    out[end..end + mark.len()].copy_from_slice(mark.as_bytes());
    out
}

/// Reads a zero-padded fixed byte field as text (invalid UTF-8 is replaced).
pub fn get_text(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::size_of;

    fn no_padding<T: Message>() {
        assert_eq!(size_of::<T>(), T::FIELD_BYTES, "{} has padding", T::SCHEMA_NAME);
        assert_eq!(size_of::<T>() % 8, 0);
    }

    #[test]
    fn every_message_is_free_of_padding() {
        no_padding::<HalSteps>();
        no_padding::<HalTension>();
        no_padding::<HalStatus>();
        no_padding::<Knot>();
        no_padding::<Trajectory>();
        no_padding::<PlannerStatus>();
        no_padding::<EstimatorState>();
        no_padding::<SimTruth>();
        no_padding::<Command>();
        no_padding::<CommandReply>();
        no_padding::<CommandRecord>();
        no_padding::<ParamRecord>();
    }

    #[test]
    fn every_message_is_found_by_its_schema_name() {
        assert_eq!(fields_of("cbrc/HalSteps").unwrap()[0], ("t_ns", "u64"));
        assert_eq!(fields_of("cbrc/CommandRecord").unwrap()[2], ("request", "Command"));
        assert!(fields_of("cbrc/Nope").is_none());
        assert_eq!(array_len_constant("MAX_KNOTS"), Some(MAX_KNOTS));
        assert!(CommandRecord::ros2msg().contains("MSG: cbrc/CommandReply\nuint64 request_id"));
    }

    #[test]
    fn a_padded_struct_would_be_caught() {
        message! {
            /// Deliberately padded: a check of the check.
            Padded = "cbrc::Padded" { a: u8, b: u64 }
        }
        assert_ne!(size_of::<Padded>(), Padded::FIELD_BYTES);
    }

    #[test]
    fn ros2msg_names_every_field_with_its_type() {
        let t = Trajectory::ros2msg();
        assert!(
            t.starts_with(
                "uint64 t_ns\nuint64 seq\nuint64 plan_id\nuint64 start_t_ns\nuint64 n_knots\ncbrc/Knot[2048] knots\n"
            ),
            "{t}"
        );
        assert!(t.contains("MSG: cbrc/Knot\nfloat64 t_s\nfloat64[2] alpha_rad\n"), "{t}");
        let s = SimTruth::ros2msg();
        assert!(s.contains("int64[2] lost_steps") && s.contains("float64[6] tensions_n"));
        assert!(CommandReply::ros2msg().contains("uint8[120] text"));
        assert!(EstimatorState::ros2msg().contains("float64[16] cov_diag"));
    }

    #[test]
    fn type_names_are_explicit() {
        use iceoryx2::prelude::ZeroCopySend;
        // SAFETY: reading the type name has no preconditions beyond the derive.
        assert_eq!(unsafe { HalSteps::type_name() }, "cbrc::HalSteps");
        assert_eq!(unsafe { Trajectory::type_name() }, "cbrc::Trajectory");
    }

    #[test]
    fn service_names_and_instances() {
        assert_eq!(service_name("crane0", topic::HAL_STEPS).unwrap(), "cbrc/crane0/hal/steps");
        assert!(service_name("", topic::HAL_STEPS).is_err());
        assert!(service_name("a/b", topic::HAL_STEPS).is_err());
        assert!(service_name(&"x".repeat(33), topic::HAL_STEPS).is_err());
    }

    #[test]
    fn fixed_text_round_trips_and_a_cut_is_marked_at_a_char_boundary() {
        assert_eq!(get_text(&put_text::<16>("ok")), "ok");
        // Exactly full: not cut, no mark.
        assert_eq!(get_text(&put_text::<8>("planner.")), "planner.");
        let b: [u8; 8] = put_text("planner.t_min");
        assert_eq!(get_text(&b), "plann\u{2026}");
        // "aé" + the mark would be 6 bytes: the cut goes back to the boundary before "é".
        let b: [u8; 5] = put_text("aééé");
        assert_eq!(get_text(&b), "a\u{2026}");
        // Too small for the mark: only cut.
        let b: [u8; 2] = put_text("abc");
        assert_eq!(get_text(&b), "ab");
    }

    /// Tester's finding: a refused move's reason was cut at 120 bytes mid-number with nothing
    /// saying so. A reply's text that does not fit now ends with the mark, within the field.
    #[test]
    fn a_reply_text_too_long_for_its_field_ends_with_the_cut_mark() {
        let reason = "goal (0.3, 0.3) m: one motor step there can ring cable 2 of HMCM 3 below tension_min_n \
                      (0.412 N against 0.5 N) with its step ripple 2.37 N: lower step_ripple_factor or move the goal";
        assert!(reason.len() > REPLY_TEXT_BYTES);
        let r = CommandReply { text: put_text(reason), ..Default::default() };
        let text = get_text(&r.text);
        assert!(text.ends_with(CUT_MARK), "{text}");
        assert!(text.len() <= REPLY_TEXT_BYTES && text.len() > REPLY_TEXT_BYTES - 4 - CUT_MARK.len(), "{text}");
        assert!(reason.starts_with(text.trim_end_matches(CUT_MARK)));
        let fits = "plan 3: 2.345 s, 12.0 ms";
        assert_eq!(get_text(&put_text::<REPLY_TEXT_BYTES>(fits)), fits);
    }

    #[test]
    fn hal_state_codes_round_trip() {
        for s in
            [HalState::Disabled, HalState::Idle, HalState::Moving, HalState::Stopping, HalState::Fault, HalState::EStop]
        {
            assert_eq!(HalState::from_code(s as u64), Some(s));
        }
        assert_eq!(HalState::from_code(99), None);
    }
}
