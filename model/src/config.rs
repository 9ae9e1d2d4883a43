//! The crane configuration: typed, documented, validated in one place.
//!
//! One TOML file describes a crane (DESIGN.md §4 "Configuration"). The paper's
//! prototype is `config/prototype.toml`, embedded here as [`PROTOTYPE_TOML`].
//! `config/prototype.toml` documents every key with unit, default and range; the
//! same ranges are enforced by [`CraneConfig::validate`], the one place where
//! values are checked. Unknown keys, missing required keys and out-of-range values
//! are [`ConfigError`]s naming the key, the value and what is allowed.

use crate::elastic::CableElasticity;
use crate::hmcm::Hmcm;
use crate::num::Num;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The prototype's configuration file, embedded in every binary.
pub const PROTOTYPE_TOML: &str = include_str!("../../config/prototype.toml");

/// Configuration errors; the message is one line naming the key and what is allowed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ConfigError {
    /// TOML syntax, unknown key, missing key or wrong type.
    #[error("{source_name}: line {line}: {message}")]
    Parse {
        /// File name or "<prototype>".
        source_name: String,
        /// 1-based line of the problem.
        line: usize,
        /// The parser's message (names the key).
        message: String,
    },
    /// Two load cells on one cable.
    #[error(
        "{source_name}: load_cells[{index}].cable = {cable:?} is also load_cells[{first}]'s: one load cell per cable"
    )]
    DuplicateLoadCell {
        /// File name or "<prototype>".
        source_name: String,
        /// The later cell's index.
        index: usize,
        /// Its cable, as written.
        cable: String,
        /// The index of the earlier cell on the same cable.
        first: usize,
    },
    /// A value outside its range.
    #[error("{source_name}: {key} = {value} is out of range: {allowed}")]
    OutOfRange {
        /// File name or "<prototype>".
        source_name: String,
        /// Dotted key, e.g. `modules.x.c_d_m`.
        key: String,
        /// The offending value.
        value: String,
        /// What is allowed.
        allowed: String,
    },
}

/// The whole crane.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CraneConfig {
    /// The payload.
    pub load: LoadConfig,
    /// The lower frame.
    #[serde(default)]
    pub frame: FrameConfig,
    /// The two module geometries: `x` is HMCM 3, `y` HMCMs 1 and 2.
    pub modules: PerAxis<ModuleConfig>,
    /// The two motors.
    #[serde(default)]
    pub axes: PerAxis<AxisConfig>,
    /// Tension limits.
    #[serde(default)]
    pub limits: LimitsConfig,
    /// The load cells: each on a named cable. Default: DESIGN.md §3.8's recommended placement,
    /// one on cable 1 of HMCM 1 and one on cable 1 of HMCM 3, at 80 samples/s.
    #[serde(default = "d::load_cells")]
    pub load_cells: Vec<LoadCellConfig>,
    /// Measured swing modes (written by `cbrc calibrate swing`). Default: none, the
    /// rope-length prediction is used.
    #[serde(default, skip_serializing_if = "SwingConfig::is_empty")]
    pub swing: SwingConfig,
    /// Planner parameters (`[planner]`, the fields of `cbrc_planner::PlannerParams`, written
    /// by `cbrc tune`). Default: empty, the planner's defaults. Kept as a table here (`model`
    /// does not know the planner); `cbrc_planner::PlannerParams::from_config` parses it with
    /// unknown keys refused and validates every value against its range.
    #[serde(default, skip_serializing_if = "toml::Table::is_empty")]
    pub planner: toml::Table,
}

/// Measured swing modes; each key is optional and overrides the rope-length prediction.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwingConfig {
    /// Mode x: the frame with the load swinging along x about HMCM 1/2's pulley line
    /// (pendulum length `modules.y.d_l_m`).
    #[serde(default, skip_serializing_if = "SwingModeConfig::is_empty")]
    pub x: SwingModeConfig,
    /// Mode y: the load swinging along y about HMCM 3's pulley line (length `modules.x.d_l_m`).
    #[serde(default, skip_serializing_if = "SwingModeConfig::is_empty")]
    pub y: SwingModeConfig,
}

impl SwingConfig {
    /// Whether nothing was measured.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty() && self.y.is_empty()
    }

    /// The mode of one axis.
    pub fn get(&self, axis: Axis) -> &SwingModeConfig {
        match axis {
            Axis::X => &self.x,
            Axis::Y => &self.y,
        }
    }
}

/// One measured swing mode.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwingModeConfig {
    /// Undamped natural frequency `ω₀/2π` (Hz). Default: none (the prediction
    /// `√(g/d_L)/2π` of [`CraneConfig::predicted_swing_hz`]). Range [0.5, 2] × the prediction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency_hz: Option<f64>,
    /// Viscous damping ratio `ζ` (dimensionless). Default: none (0.002 assumed). Range [0, 0.5].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping_ratio: Option<f64>,
}

impl SwingModeConfig {
    /// Whether nothing was measured.
    pub fn is_empty(&self) -> bool {
        self.frequency_hz.is_none() && self.damping_ratio.is_none()
    }
}

/// One load cell (a Phidgets micro load cell on an HX711, read through an OpenScale board).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadCellConfig {
    /// The cable it measures: `hmcm<module>.cable<cable>`, module 1 to 3, cable 1 (to the VRD) or 2 (to the CRD). Required.
    pub cable: String,
    /// HX711 conversions per second: 10 (the OpenScale default) or 80 (RATE jumper). Default 80.
    #[serde(default = "d::rate_sps")]
    pub rate_sps: u32,
    /// Conversions averaged per reported reading (OpenScale's averaging, in blocks). Default 1. Range [1, 64].
    #[serde(default = "d::averaging")]
    pub averaging: u32,
    /// The OpenScale board's reading with the cable unloaded, in the board's units (kg or lbs, as
    /// it prints). Default 0. Any finite value. Used by the serial backend (`tension = (reading −
    /// tare) · scale`).
    #[serde(default)]
    pub tare: f64,
    /// Newtons per board unit. Default: the unit's weight (9.80665 N/kg, 4.4482 N/lb). Range
    /// (0, 1e6] in magnitude (negative: a cell mounted in compression).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_n_per_unit: Option<f64>,
}

impl LoadCellConfig {
    /// `(module, cable)` of a valid cable name.
    pub fn cable_id(&self) -> Option<(u8, u8)> {
        let rest = self.cable.trim().strip_prefix("hmcm")?;
        let (m, c) = rest.split_once(".cable")?;
        let (m, c): (u8, u8) = (m.parse().ok()?, c.parse().ok()?);
        ((1..=3).contains(&m) && (1..=2).contains(&c)).then_some((m, c))
    }
}

/// A pair of values, one per crane axis.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerAxis<T> {
    /// Axis x: HMCM 3 and motor 2.
    pub x: T,
    /// Axis y: HMCMs 1 and 2 and motor 1.
    pub y: T,
}

/// Crane axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// HMCM 3 (load along x), motor 2.
    X,
    /// HMCMs 1 and 2 (frame along y), motor 1.
    Y,
}

impl Axis {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Axis::X => "x",
            Axis::Y => "y",
        }
    }
}

impl<T> PerAxis<T> {
    /// The value of one axis.
    pub fn get(&self, axis: Axis) -> &T {
        match axis {
            Axis::X => &self.x,
            Axis::Y => &self.y,
        }
    }

    /// The value of one axis, to change.
    pub fn get_mut(&mut self, axis: Axis) -> &mut T {
        match axis {
            Axis::X => &mut self.x,
            Axis::Y => &mut self.y,
        }
    }
}

/// The payload.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadConfig {
    /// Payload mass (kg). Required. Range (0, 1000] (the simulator's).
    pub mass_kg: f64,
}

/// The lower frame (carries HMCM 3 and motor 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameConfig {
    /// Frame mass with HMCM 3 and motor 2 (kg). Default 1.0 (assumption). Range (0, 1000] (the simulator's).
    #[serde(default = "d::frame_mass")]
    pub mass_kg: f64,
}

impl Default for FrameConfig {
    fn default() -> Self {
        Self { mass_kg: d::frame_mass() }
    }
}

/// Geometry and cable of one HMCM.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModuleConfig {
    /// Shaft-to-idle-pulley distance `c_d` (m). Required. Range [0.05, 100] (the wound-cable law's
    /// table needs a margin inside the span).
    pub c_d_m: f64,
    /// Depth `d_L` of the load's line below the pulleys (m). Required. Range (pulley_radius_m, 100].
    pub d_l_m: f64,
    /// Idle pulley radius `r`, to the cable centreline (m). Required. Range [0, 1].
    pub pulley_radius_m: f64,
    /// Constant-radius drum radius `r1`, to the cable centreline (m). Required. Range (0, 1].
    pub crd_radius_m: f64,
    /// Cable diameter `2f` (m). Default 0.001 (assumption). Range [0, 0.05].
    #[serde(default = "d::cable_diameter")]
    pub cable_diameter_m: f64,
    /// Cable axial stiffness `EA` (N). Default 13000 (paper). Range [1, 1e9] (the simulator's).
    #[serde(default = "d::cable_ea")]
    pub cable_ea_n: f64,
    /// Inertia of VRD + CRD + shaft (kg·m²). Default 2e-5 (assumption). Range [0, 1] (the simulator's).
    #[serde(default = "d::drum_inertia")]
    pub drum_inertia_kg_m2: f64,
    /// Inertia of one idle pulley (kg·m²). Default 1e-6 (assumption). Range [0, 1] (the simulator's).
    #[serde(default = "d::pulley_inertia")]
    pub pulley_inertia_kg_m2: f64,
    /// Lower end of the working range in the module frame (m). Default −0.35. Inside (−c_d, c_d).
    #[serde(default = "d::working_min")]
    pub working_min_m: f64,
    /// Upper end of the working range (m). Default 0.35. Inside (−c_d, c_d), above `working_min_m`.
    #[serde(default = "d::working_max")]
    pub working_max_m: f64,
    /// Groove pitch of the helical drum per turn (m). Default 0.002 (assumption). Range (0, 0.1].
    #[serde(default = "d::groove_pitch")]
    pub groove_pitch_m: f64,
}

impl ModuleConfig {
    /// The module's kinematic geometry.
    pub fn hmcm(&self) -> Hmcm {
        Hmcm {
            c_d_m: self.c_d_m,
            d_l_m: self.d_l_m,
            pulley_radius_m: self.pulley_radius_m,
            crd_radius_m: self.crd_radius_m,
        }
    }

    /// The cable's elasticity.
    pub fn elasticity(&self) -> CableElasticity {
        CableElasticity { ea_n: self.cable_ea_n }
    }
}

/// Stepping mode of an L293D-driven stepper (no current control: no microsteps).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum StepMode {
    /// Full steps, both phases always on (phase order 1010, 0110, 0101, 1001).
    Full,
    /// Half steps: one and two phases on in turn (twice the resolution; the one-phase
    /// positions have 1/√2 of the torque).
    #[default]
    Half,
}

impl StepMode {
    /// Motor steps per full step: 1 or 2.
    pub fn steps_per_full_step(self) -> u32 {
        match self {
            StepMode::Full => 1,
            StepMode::Half => 2,
        }
    }
}

/// One motor and its drum-angle limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisConfig {
    /// Full steps per motor revolution. Default 200. Range [4, 100000].
    #[serde(default = "d::steps_per_rev")]
    pub steps_per_rev: u32,
    /// Full or half steps. Default half.
    #[serde(default)]
    pub step_mode: StepMode,
    /// Motor revolutions per drum revolution. Default 1.0 (assumption). Range [0.01, 100] on axis x;
    /// exactly 1.0 on axis y (motor 1 drives the shaft of HMCMs 1 and 2 directly).
    #[serde(default = "d::gear_ratio")]
    pub gear_ratio: f64,
    /// Largest drum speed (rad/s). Default 20 (assumption, pull-out torque). Range (0, 1e4].
    #[serde(default = "d::dalpha_max")]
    pub dalpha_max_rad_s: f64,
    /// Largest drum acceleration (rad/s²). Default 50 (assumption, pull-out torque). Range (0, 1e6].
    #[serde(default = "d::ddalpha_max")]
    pub ddalpha_max_rad_s2: f64,
    /// Largest drum jerk (rad/s³). Default 500 (assumption). Range (0, 1e8].
    #[serde(default = "d::jerk_max")]
    pub jerk_max_rad_s3: f64,
}

impl Default for AxisConfig {
    fn default() -> Self {
        Self {
            steps_per_rev: d::steps_per_rev(),
            step_mode: StepMode::default(),
            gear_ratio: d::gear_ratio(),
            dalpha_max_rad_s: d::dalpha_max(),
            ddalpha_max_rad_s2: d::ddalpha_max(),
            jerk_max_rad_s3: d::jerk_max(),
        }
    }
}

impl AxisConfig {
    /// Motor steps (in the configured mode) per motor revolution.
    pub fn steps_per_motor_rev(&self) -> u32 {
        self.steps_per_rev * self.step_mode.steps_per_full_step()
    }

    /// Drum angle of one motor step (rad).
    pub fn drum_rad_per_step(&self) -> f64 {
        std::f64::consts::TAU / (self.steps_per_motor_rev() as f64 * self.gear_ratio)
    }
}

/// Tension limits of every cable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Taut margin: lowest tension in a plan (N). Default 0.5. Range (0, tension_max_n).
    #[serde(default = "d::tension_min")]
    pub tension_min_n: f64,
    /// Highest tension (N). Default 40. Range (tension_min_n, 1e7].
    #[serde(default = "d::tension_max")]
    pub tension_max_n: f64,
}

impl Default for LimitsConfig {
    fn default() -> Self {
        Self { tension_min_n: d::tension_min(), tension_max_n: d::tension_max() }
    }
}

/// Defaults of the optional keys (the prototype's values or documented assumptions).
mod d {
    pub fn frame_mass() -> f64 {
        1.0
    }
    pub fn cable_diameter() -> f64 {
        0.001
    }
    pub fn cable_ea() -> f64 {
        13_000.0
    }
    pub fn drum_inertia() -> f64 {
        2e-5
    }
    pub fn pulley_inertia() -> f64 {
        1e-6
    }
    pub fn working_min() -> f64 {
        -0.35
    }
    pub fn working_max() -> f64 {
        0.35
    }
    pub fn groove_pitch() -> f64 {
        0.002
    }
    pub fn steps_per_rev() -> u32 {
        200
    }
    pub fn gear_ratio() -> f64 {
        1.0
    }
    pub fn dalpha_max() -> f64 {
        20.0
    }
    pub fn ddalpha_max() -> f64 {
        50.0
    }
    pub fn jerk_max() -> f64 {
        500.0
    }
    pub fn tension_min() -> f64 {
        0.5
    }
    pub fn tension_max() -> f64 {
        40.0
    }
    pub fn rate_sps() -> u32 {
        80
    }
    pub fn averaging() -> u32 {
        1
    }
    pub fn load_cells() -> Vec<super::LoadCellConfig> {
        ["hmcm1.cable1", "hmcm3.cable1"]
            .map(|c| super::LoadCellConfig {
                cable: c.to_string(),
                rate_sps: rate_sps(),
                averaging: averaging(),
                tare: 0.0,
                scale_n_per_unit: None,
            })
            .to_vec()
    }
}

/// One end of an allowed range.
#[derive(Clone, Copy)]
enum End {
    /// The end value is allowed.
    Incl(f64),
    /// The end value is not allowed.
    Excl(f64),
}
use End::{Excl, Incl};

/// Range checks that name the configuration source in their errors.
struct Check<'a> {
    source: &'a str,
}

impl Check<'_> {
    fn err(&self, key: &str, value: String, allowed: String) -> ConfigError {
        ConfigError::OutOfRange { source_name: self.source.to_string(), key: key.to_string(), value, allowed }
    }

    fn range(&self, key: &str, v: f64, lo: End, hi: End, unit: &str) -> Result<(), ConfigError> {
        let ok_lo = match lo {
            Incl(l) => v >= l,
            Excl(l) => v > l,
        };
        let ok_hi = match hi {
            Incl(h) => v <= h,
            Excl(h) => v < h,
        };
        if v.is_finite() && ok_lo && ok_hi {
            return Ok(());
        }
        let lo_s = match lo {
            Incl(l) => format!("[{}", Num(l)),
            Excl(l) => format!("({}", Num(l)),
        };
        let hi_s = match hi {
            Incl(h) => format!("{}]", Num(h)),
            Excl(h) => format!("{})", Num(h)),
        };
        Err(ConfigError::OutOfRange {
            source_name: self.source.to_string(),
            key: key.to_string(),
            value: Num(v).to_string(),
            allowed: format!("allowed {lo_s}, {hi_s} {unit}").trim_end().to_string(),
        })
    }
}

/// A TOML parser message on one line: its lines joined with ": ", and a table header that
/// repeats a table ("invalid table header" / "duplicate key `x` in table `load`") said as
/// "duplicate table `load.x`".
fn one_line_message(message: &str) -> String {
    let lines: Vec<&str> = message.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    if let [first, second] = lines.as_slice() {
        if *first == "invalid table header" {
            if let Some((key, place)) = second.strip_prefix("duplicate key `").and_then(|r| r.split_once('`')) {
                return match place.trim().strip_prefix("in table `").and_then(|t| t.strip_suffix('`')) {
                    Some(table) => format!("duplicate table `{table}.{key}`"),
                    None => format!("duplicate table `{key}`"),
                };
            }
        }
    }
    if lines.is_empty() {
        "invalid configuration".to_string()
    } else {
        lines.join(": ")
    }
}

/// A TOML key as written, without blanks around its dots (`axes . x` → `axes.x`).
fn tidy_key(key: &str) -> String {
    key.split('.').map(str::trim).collect::<Vec<_>>().join(".")
}

/// Whether `s` can be a (dotted, possibly quoted) TOML key: no character of a value or of syntax.
fn is_key_text(s: &str) -> bool {
    !s.is_empty() && s.chars().all(|c| c.is_alphanumeric() || " _-.\"'".contains(c))
}

/// The dotted key of the TOML text at byte `offset` of `text` (a deserialize error's span):
/// the last `[table]` or `[[array]]` header up to that line (an array's entries numbered from
/// 0, `load_cells[1]`), then the keys of the line up to `offset`, inline tables included, e.g.
/// `axes.x.step_mode` for the value of `step_mode = "quarter"` under `[axes.x]`; a header line
/// gives its table. `None` when the line has no key there (a value continued from an earlier
/// line, or inside an array).
fn key_at(text: &str, offset: usize) -> Option<String> {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let line_start = text[..offset].rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[offset..].find('\n').map_or(text.len(), |i| offset + i);
    let mut table = String::new();
    let mut arrays: Vec<(String, usize)> = Vec::new();
    let mut on_header = false;
    for line in text[..line_end].split('\n') {
        // A header is a whole line: `[name]` or `[[name]]`, maybe followed by a comment.
        let t = line.split('#').next().unwrap_or("").trim();
        on_header = false;
        if let Some(name) = t.strip_prefix("[[").and_then(|r| r.strip_suffix("]]")) {
            if is_key_text(name) {
                let name = tidy_key(name);
                let i = match arrays.iter_mut().find(|(n, _)| *n == name) {
                    Some((_, count)) => {
                        *count += 1;
                        *count - 1
                    }
                    None => {
                        arrays.push((name.clone(), 1));
                        0
                    }
                };
                table = format!("{name}[{i}]");
                on_header = true;
            }
        } else if let Some(name) = t.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
            if is_key_text(name) {
                table = tidy_key(name);
                on_header = true;
            }
        }
    }
    if on_header {
        return (!table.is_empty()).then_some(table);
    }
    // The keys of the line before `offset`: `a = { b = ` is inside `a`, at the value of `b`.
    let mut path: Vec<String> = Vec::new();
    let mut pending: Option<String> = None;
    let mut token = String::new();
    let mut chars = text[line_start..offset].chars();
    while let Some(c) = chars.next() {
        match c {
            '"' | '\'' => {
                // A quoted key, or a string value skipped whole.
                let mut quoted = String::from(c);
                let mut escaped = false;
                for q in chars.by_ref() {
                    quoted.push(q);
                    if q == c && !escaped {
                        break;
                    }
                    escaped = c == '"' && q == '\\' && !escaped;
                }
                if pending.is_none() {
                    token.push_str(&quoted);
                }
            }
            '=' if pending.is_none() => {
                let key = token.trim();
                if !is_key_text(key) {
                    return None;
                }
                pending = Some(tidy_key(key));
                token.clear();
            }
            '{' => path.push(pending.take()?),
            '}' => {
                path.pop()?;
                pending = None;
            }
            ',' => {
                pending = None;
                token.clear();
            }
            // An array value: its entries have no key of their own.
            '[' if pending.is_some() => break,
            '#' => return None,
            _ if pending.is_none() => token.push(c),
            _ => {}
        }
    }
    let key = match pending {
        Some(key) => key,
        // The offset is at a key (an unknown field): the key is what stands there, up to `=`.
        None => {
            let rest = &text[offset..line_end];
            let end = rest.find('=')?;
            let key = format!("{}{}", token.trim_start(), &rest[..end]);
            let key = key.trim();
            if !is_key_text(key) {
                return None;
            }
            tidy_key(key)
        }
    };
    path.push(key);
    if !table.is_empty() {
        path.insert(0, table);
    }
    Some(path.join("."))
}

/// The 1-based line of byte `offset` in `text` (clamped to its end).
pub fn line_of_offset(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())].iter().filter(|&&b| b == b'\n').count() + 1
}

impl CraneConfig {
    /// The embedded prototype configuration.
    pub fn prototype() -> Self {
        Self::from_toml(PROTOTYPE_TOML, "<prototype>").expect("the embedded prototype configuration is valid")
    }

    /// Parses and validates a configuration; `source_name` names it in errors.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self, ConfigError> {
        let cfg: CraneConfig = toml::from_str(text).map_err(|e| {
            // 1-based: newlines before the error's start, plus one (`lines()` of the text before it
            // missed the line when the error starts one).
            let line = e.span().map(|s| line_of_offset(text, s.start)).unwrap_or(0);
            let mut message = one_line_message(e.message());
            // A deserialize error (the text is valid TOML: unknown variant, wrong type, unknown or
            // missing field) names its dotted key, which the parser's message often lacks; a syntax
            // error's span need not lie on a key, so it is left as the parser says it.
            let key = match e.span() {
                Some(span) if text.parse::<toml::Table>().is_ok() => key_at(text, span.start),
                _ => None,
            };
            if let Some(key) = key {
                if !message.contains(&format!("`{key}`")) {
                    message = format!("{key}: {message}");
                }
            }
            ConfigError::Parse { source_name: source_name.to_string(), line, message }
        })?;
        cfg.validate(source_name)?;
        Ok(cfg)
    }

    /// Serializes to TOML (without the comments of the shipped file).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// The rope-length prediction of a swing mode's undamped natural frequency `√(g/d_L)/2π`
    /// (Hz): mode x swings on the y modules' depth, mode y on the x module's.
    pub fn predicted_swing_hz(&self, mode: Axis) -> f64 {
        let d_l = match mode {
            Axis::X => self.modules.y.d_l_m,
            Axis::Y => self.modules.x.d_l_m,
        };
        (crate::statics::G_M_PER_S2 / d_l).sqrt() / std::f64::consts::TAU
    }

    /// A swing mode's undamped natural frequency (Hz): the measured one when configured,
    /// else the rope-length prediction.
    pub fn swing_hz(&self, mode: Axis) -> f64 {
        self.swing.get(mode).frequency_hz.unwrap_or_else(|| self.predicted_swing_hz(mode))
    }

    /// Checks every value against its documented range: the one place where they are checked.
    pub fn validate(&self, source_name: &str) -> Result<(), ConfigError> {
        let c = Check { source: source_name };
        // Ranges the simulator (`plant::PlantParams`) also accepts: every command that builds it
        // (plan, sim, tune, eval, replay) takes whatever passes here.
        c.range("load.mass_kg", self.load.mass_kg, Excl(0.0), Incl(1000.0), "kg")?;
        c.range("frame.mass_kg", self.frame.mass_kg, Excl(0.0), Incl(1000.0), "kg")?;
        for axis in [Axis::X, Axis::Y] {
            let m = self.modules.get(axis);
            let k = |f: &str| format!("modules.{}.{f}", axis.name());
            c.range(&k("c_d_m"), m.c_d_m, Incl(0.05), Incl(100.0), "m")?;
            c.range(&k("pulley_radius_m"), m.pulley_radius_m, Incl(0.0), Incl(1.0), "m")?;
            c.range(&k("d_l_m"), m.d_l_m, Excl(m.pulley_radius_m), Incl(100.0), "m (above pulley_radius_m)")?;
            c.range(&k("crd_radius_m"), m.crd_radius_m, Excl(0.0), Incl(1.0), "m")?;
            c.range(&k("cable_diameter_m"), m.cable_diameter_m, Incl(0.0), Incl(0.05), "m")?;
            c.range(&k("cable_ea_n"), m.cable_ea_n, Incl(1.0), Incl(1e9), "N")?;
            c.range(&k("drum_inertia_kg_m2"), m.drum_inertia_kg_m2, Incl(0.0), Incl(1.0), "kg m^2")?;
            c.range(&k("pulley_inertia_kg_m2"), m.pulley_inertia_kg_m2, Incl(0.0), Incl(1.0), "kg m^2")?;
            c.range(&k("working_min_m"), m.working_min_m, Excl(-m.c_d_m), Excl(m.c_d_m), "m (inside the span)")?;
            c.range(&k("working_max_m"), m.working_max_m, Excl(-m.c_d_m), Excl(m.c_d_m), "m (inside the span)")?;
            // Both ends inside the span, in the wrong order: either may be the wrong one.
            if m.working_min_m >= m.working_max_m {
                return Err(c.err(
                    &k("working_min_m"),
                    Num(m.working_min_m).to_string(),
                    format!(
                        "allowed below {} = {} m (the working range's lower end)",
                        k("working_max_m"),
                        Num(m.working_max_m)
                    ),
                ));
            }
            c.range(&k("groove_pitch_m"), m.groove_pitch_m, Excl(0.0), Incl(0.1), "m")?;
            let a = self.axes.get(axis);
            let k = |f: &str| format!("axes.{}.{f}", axis.name());
            c.range(&k("steps_per_rev"), a.steps_per_rev as f64, Incl(4.0), Incl(1e5), "steps")?;
            if axis == Axis::Y {
                if a.gear_ratio != 1.0 {
                    return Err(c.err(
                        &k("gear_ratio"),
                        Num(a.gear_ratio).to_string(),
                        "allowed 1.0 only: motor 1 drives the shaft of HMCMs 1 and 2 directly".into(),
                    ));
                }
            } else {
                c.range(&k("gear_ratio"), a.gear_ratio, Incl(0.01), Incl(100.0), "")?;
            }
            c.range(&k("dalpha_max_rad_s"), a.dalpha_max_rad_s, Excl(0.0), Incl(1e4), "rad/s")?;
            c.range(&k("ddalpha_max_rad_s2"), a.ddalpha_max_rad_s2, Excl(0.0), Incl(1e6), "rad/s^2")?;
            c.range(&k("jerk_max_rad_s3"), a.jerk_max_rad_s3, Excl(0.0), Incl(1e8), "rad/s^3")?;
        }
        for (i, cell) in self.load_cells.iter().enumerate() {
            let Some(id) = cell.cable_id() else {
                return Err(c.err(
                    &format!("load_cells[{i}].cable"),
                    format!("{:?}", cell.cable),
                    "allowed hmcm1..3.cable1..2, e.g. \"hmcm1.cable1\"".into(),
                ));
            };
            if let Some(j) = self.load_cells[..i].iter().position(|o| o.cable_id() == Some(id)) {
                return Err(ConfigError::DuplicateLoadCell {
                    source_name: c.source.to_string(),
                    index: i,
                    cable: cell.cable.clone(),
                    first: j,
                });
            }
            if cell.rate_sps != 10 && cell.rate_sps != 80 {
                return Err(c.err(
                    &format!("load_cells[{i}].rate_sps"),
                    cell.rate_sps.to_string(),
                    "allowed 10 or 80".into(),
                ));
            }
            c.range(
                &format!("load_cells[{i}].averaging"),
                cell.averaging as f64,
                Incl(1.0),
                Incl(64.0),
                "conversions",
            )?;
            if !cell.tare.is_finite() {
                return Err(c.err(
                    &format!("load_cells[{i}].tare"),
                    Num(cell.tare).to_string(),
                    "allowed any finite value".into(),
                ));
            }
            if let Some(s) = cell.scale_n_per_unit {
                c.range(
                    &format!("load_cells[{i}].scale_n_per_unit (magnitude)"),
                    s.abs(),
                    Excl(0.0),
                    Incl(1e6),
                    "N/unit",
                )?;
            }
        }
        if self.load_cells.len() > 4 {
            return Err(c.err("load_cells", self.load_cells.len().to_string(), "allowed 0 to 4 load cells".into()));
        }
        for mode in [Axis::X, Axis::Y] {
            let m = self.swing.get(mode);
            let k = |f: &str| format!("swing.{}.{f}", mode.name());
            if let Some(f) = m.frequency_hz {
                let p = self.predicted_swing_hz(mode);
                c.range(
                    &k("frequency_hz"),
                    f,
                    Incl(0.5 * p),
                    Incl(2.0 * p),
                    &format!("Hz (0.5 to 2 x the rope-length prediction {p:.4} Hz)"),
                )?;
            }
            if let Some(z) = m.damping_ratio {
                c.range(&k("damping_ratio"), z, Incl(0.0), Incl(0.5), "")?;
            }
        }
        c.range("limits.tension_max_n", self.limits.tension_max_n, Excl(0.0), Incl(1e7), "N")?;
        c.range(
            "limits.tension_min_n",
            self.limits.tension_min_n,
            Excl(0.0),
            Excl(self.limits.tension_max_n),
            "N (below tension_max_n)",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prototype_parses_with_paper_values() {
        let c = CraneConfig::prototype();
        assert_eq!(c.load.mass_kg, 0.55);
        assert_eq!(c.modules.x.hmcm(), Hmcm::PROTOTYPE);
        assert_eq!(c.modules.y.hmcm(), Hmcm::PROTOTYPE);
        assert_eq!(c.modules.x.cable_ea_n, 13_000.0);
        assert_eq!(c.axes.y.steps_per_motor_rev(), 400);
    }

    #[test]
    fn round_trips_through_toml() {
        let c = CraneConfig::prototype();
        let back = CraneConfig::from_toml(&c.to_toml(), "rt").unwrap();
        assert_eq!(c, back);
    }

    #[test]
    fn defaults_fill_optional_keys() {
        let minimal = "[load]\nmass_kg = 1.0\n[modules.x]\nc_d_m = 0.5\nd_l_m = 0.4\npulley_radius_m = 0.01\ncrd_radius_m = 0.01\n[modules.y]\nc_d_m = 0.6\nd_l_m = 0.5\npulley_radius_m = 0.01\ncrd_radius_m = 0.01\n";
        let c = CraneConfig::from_toml(minimal, "min").unwrap();
        assert_eq!(c.frame.mass_kg, 1.0);
        assert_eq!(c.axes.x.steps_per_rev, 200);
        assert_eq!(c.modules.y.working_max_m, 0.35);
    }

    fn err_of(text: &str) -> String {
        CraneConfig::from_toml(text, "t.toml").unwrap_err().to_string()
    }

    /// The prototype with its first `from` replaced by `to` (which must be there).
    fn with(from: &str, to: &str) -> String {
        assert!(PROTOTYPE_TOML.contains(from), "{from}");
        PROTOTYPE_TOML.replacen(from, to, 1)
    }

    #[test]
    fn a_second_load_cell_on_a_cable_is_refused_naming_both() {
        let text = with("cable = \"hmcm3.cable1\"", "cable = \"hmcm1.cable1\"");
        assert_eq!(
            err_of(&text),
            "t.toml: load_cells[1].cable = \"hmcm1.cable1\" is also load_cells[0]'s: one load cell per cable"
        );
        // The same cable written differently is the same cable.
        let text = with("cable = \"hmcm3.cable1\"", "cable = \" hmcm1.cable1 \"");
        assert!(err_of(&text).contains("is also load_cells[0]'s"), "{}", err_of(&text));
        // A third cell on the first one's cable names the first.
        let third = "\n[[load_cells]]\ncable = \"hmcm1.cable1\"\n";
        let e = err_of(&format!("{PROTOTYPE_TOML}{third}"));
        assert!(e.contains("load_cells[2].cable = \"hmcm1.cable1\" is also load_cells[0]'s"), "{e}");
        // Other cables are fine.
        let text = with("cable = \"hmcm3.cable1\"", "cable = \"hmcm1.cable2\"");
        assert_eq!(CraneConfig::from_toml(&text, "t.toml").unwrap().load_cells.len(), 2);
    }

    /// What the simulator refuses, the configuration refuses, naming the key, the value and the
    /// range; the ends of the ranges are taken by the simulator too.
    #[test]
    fn ranges_are_the_simulators() {
        use crate::plant::PlantParams;
        type Edit = fn(&mut CraneConfig);
        let refused: [(Edit, &str); 7] = [
            (
                |c| c.axes.y.gear_ratio = 100.0,
                "axes.y.gear_ratio = 100 is out of range: allowed 1.0 only: motor 1 drives the shaft of HMCMs 1 and 2 directly",
            ),
            (|c| c.frame.mass_kg = 0.0, "frame.mass_kg = 0 is out of range: allowed (0, 1000] kg"),
            (|c| c.load.mass_kg = 5000.0, "load.mass_kg = 5000 is out of range: allowed (0, 1000] kg"),
            (|c| c.modules.y.c_d_m = 0.01, "modules.y.c_d_m = 0.01 is out of range: allowed [0.05, 100] m"),
            (
                |c| c.modules.x.cable_ea_n = 2e9,
                "modules.x.cable_ea_n = 2e9 is out of range: allowed [1, 1e9] N",
            ),
            (
                |c| c.modules.x.drum_inertia_kg_m2 = 2.0,
                "modules.x.drum_inertia_kg_m2 = 2 is out of range: allowed [0, 1] kg m^2",
            ),
            (
                |c| c.modules.y.pulley_inertia_kg_m2 = 2.0,
                "modules.y.pulley_inertia_kg_m2 = 2 is out of range: allowed [0, 1] kg m^2",
            ),
        ];
        for (edit, want) in refused {
            let mut c = CraneConfig::prototype();
            edit(&mut c);
            assert_eq!(c.validate("t.toml").unwrap_err().to_string(), format!("t.toml: {want}"));
            assert!(PlantParams::from_config(&c).is_err(), "the simulator takes what {want:?} refuses");
        }
        // The ends: valid for both.
        let mut c = CraneConfig::prototype();
        (c.load.mass_kg, c.frame.mass_kg) = (1000.0, 1000.0);
        for m in [&mut c.modules.x, &mut c.modules.y] {
            (m.cable_ea_n, m.drum_inertia_kg_m2, m.pulley_inertia_kg_m2) = (1e9, 1.0, 1.0);
        }
        c.validate("ends").unwrap();
        PlantParams::from_config(&c).unwrap();
        // Just past them: refused by both.
        for f in [
            |c: &mut CraneConfig| c.load.mass_kg = 1000.5,
            |c: &mut CraneConfig| c.frame.mass_kg = 1000.5,
            |c: &mut CraneConfig| c.axes.y.gear_ratio = 2.0,
            |c: &mut CraneConfig| c.modules.x.c_d_m = 0.049,
            |c: &mut CraneConfig| c.modules.y.drum_inertia_kg_m2 = 1.5,
        ] {
            let mut b = CraneConfig::prototype();
            f(&mut b);
            assert!(b.validate("past").is_err(), "{b:?}");
            assert!(PlantParams::from_config(&b).is_err(), "the simulator takes {b:?}");
        }
    }

    #[test]
    fn a_working_range_in_the_wrong_order_names_both_ends() {
        let text = with("working_min_m = -0.35", "working_min_m = 0.4");
        assert_eq!(
            err_of(&text),
            "t.toml: modules.x.working_min_m = 0.4 is out of range: allowed below modules.x.working_max_m = 0.35 m \
             (the working range's lower end)"
        );
        let text = with("working_max_m = 0.35", "working_max_m = -0.35");
        let e = err_of(&text);
        assert!(e.contains("modules.x.working_min_m = -0.35") && e.contains("modules.x.working_max_m = -0.35"), "{e}");
    }

    #[test]
    fn unknown_key_names_it_and_its_line() {
        let text = PROTOTYPE_TOML.replace("mass_kg = 0.55", "mass_kg = 0.55\nmass_lb = 1.2");
        let e = err_of(&text);
        assert!(e.contains("mass_lb") && e.contains("line "), "{e}");
        assert!(!e.contains('\n'), "one line: {e}");
    }

    #[test]
    fn missing_required_key_is_named() {
        let text = PROTOTYPE_TOML.replacen("c_d_m = 0.5\n", "", 1);
        let e = err_of(&text);
        assert!(e.contains("c_d_m"), "{e}");
    }

    #[test]
    fn out_of_range_names_key_value_and_range() {
        let text = PROTOTYPE_TOML.replacen("crd_radius_m = 0.010", "crd_radius_m = -0.01", 1);
        let e = err_of(&text);
        assert!(e.contains("modules.x.crd_radius_m") && e.contains("-0.01") && e.contains("(0, 1]"), "{e}");
        let text = PROTOTYPE_TOML.replacen("working_max_m = 0.35", "working_max_m = 0.6", 1);
        let e = err_of(&text);
        assert!(e.contains("modules.x.working_max_m") && e.contains("0.6"), "{e}");
        let text = PROTOTYPE_TOML.replace("tension_min_n = 0.5", "tension_min_n = 50");
        assert!(err_of(&text).contains("limits.tension_min_n"));
        let text = PROTOTYPE_TOML.replacen("step_mode = \"half\"", "step_mode = \"quarter\"", 1);
        let e = err_of(&text);
        assert!(e.contains("quarter") || e.contains("variant"), "{e}");
        let text = PROTOTYPE_TOML.replace("mass_kg = 0.55", "mass_kg = \"heavy\"");
        assert!(err_of(&text).contains("line 10"), "{}", err_of(&text));
        // An error at the start of a line is on that line (it was reported one line up).
        let e = err_of("[load]\nmass_kg = 0.55\n\n\n\nmass_kg = 0.6\n");
        assert!(e.contains("line 6"), "{e}");
        assert_eq!((line_of_offset("a\nb", 0), line_of_offset("a\nb", 2), line_of_offset("a\n", 99)), (1, 2, 2));
        // The parser's whole message on one line; a repeated table said as one.
        let parse_err = |text: &str| match CraneConfig::from_toml(text, "c.toml").unwrap_err() {
            ConfigError::Parse { line, message, .. } => (line, message),
            e => panic!("not a parse error: {e}"),
        };
        assert_eq!(
            parse_err("[load]\nmass_kg = 0.55\n\n\n\nmass_kg = 0.6\n"),
            (6, "duplicate key `mass_kg` in table `load`".to_string())
        );
        assert_eq!(
            parse_err("[load]\nmass_kg = 0.55\n[load]\nmass_kg = 0.6\n"),
            (3, "duplicate table `load`".to_string())
        );
        assert_eq!(parse_err("[a]\n[a.b]\n[a.b]\n"), (3, "duplicate table `a.b`".to_string()));
        assert_eq!(parse_err("[load]\r\nmass_kg = 0.55\r\nmass_lb = 1\r\n").0, 3);
        let (l, msg) = parse_err("[load]\nmass_kg = = 0.55\n");
        assert_eq!(l, 2);
        assert!(msg.starts_with("invalid string: expected"), "{msg}");
        let text = PROTOTYPE_TOML.replace("cable = \"hmcm3.cable1\"", "cable = \"hmcm4.cable1\"");
        let e = err_of(&text);
        assert!(e.contains("load_cells[1].cable") && e.contains("hmcm4.cable1"), "{e}");
        let text = PROTOTYPE_TOML.replacen("rate_sps = 80", "rate_sps = 40", 1);
        assert!(err_of(&text).contains("load_cells[0].rate_sps"));
    }

    #[test]
    fn a_deserialize_error_names_its_dotted_key() {
        let text = with("step_mode = \"half\"", "step_mode = \"quarter\"");
        assert_eq!(
            err_of(&text),
            "t.toml: line 60: axes.x.step_mode: unknown variant `quarter`, expected `full` or `half`"
        );
        // A wrong type, in an array of tables: the entry's index.
        let text = with("rate_sps = 80", "rate_sps = \"fast\"");
        let e = err_of(&text);
        assert!(e.contains(": load_cells[0].rate_sps: invalid type: string \"fast\""), "{e}");
        let text = PROTOTYPE_TOML.replace("averaging = 1", "averaging = true");
        assert!(err_of(&text).contains("load_cells[0].averaging: "), "{}", err_of(&text));
        // An unknown field: the parser names the key, not its table.
        let text = with("mass_kg = 0.55", "mass_kg = 0.55\nmass_lb = 1.2");
        assert!(err_of(&text).contains(": load.mass_lb: unknown field `mass_lb`"), "{}", err_of(&text));
        // Inline tables, quoted keys, blanks around dots, a top-level key.
        let e = err_of("[load]\nmass_kg = 1\n[axes]\nx = { steps_per_rev = 200, step_mode = \"third\" }\n");
        assert!(e.contains("line 4: axes.x.step_mode: unknown variant `third`"), "{e}");
        let e = err_of("[load]\nmass_kg = 1\n[ axes . \"y\" ]\nstep_mode = 3 # three\n");
        assert!(e.contains("line 4: axes.\"y\".step_mode: wanted string or table"), "{e}");
        let e = err_of("load = 3\n");
        assert!(e.contains("line 1: load: invalid type: integer `3`"), "{e}");
        // A syntax error keeps the parser's words alone.
        let e = err_of("[load]\nmass_kg = = 0.55\n");
        assert!(e.starts_with("t.toml: line 2: invalid string: expected"), "{e}");
        assert_eq!(key_at("[a]\nb = [1, \"x\"]\n", 10), Some("a.b".into()));
        assert_eq!(key_at("[a]\nb = [\n  1,\n]\n", 12), None);
        assert_eq!(key_at("[[c]]\nk = 1\n[[c]]\nk = 2\n", 22), Some("c[1].k".into()));
        assert_eq!(key_at("[[c]]\nk = 1\n[[c]]\n", 13), Some("c[1]".into()));
    }

    #[test]
    fn measured_swing_modes_are_validated_and_override_the_prediction() {
        let c = CraneConfig::prototype();
        let p = c.predicted_swing_hz(Axis::X);
        assert!((p - (G_M_PER_S2_TEST / 0.5).sqrt() / std::f64::consts::TAU).abs() < 1e-12);
        assert_eq!(c.swing_hz(Axis::Y), c.predicted_swing_hz(Axis::Y));
        let text = format!("{PROTOTYPE_TOML}\n[swing.x]\nfrequency_hz = 0.72\ndamping_ratio = 0.01\n");
        let m = CraneConfig::from_toml(&text, "m").unwrap();
        assert_eq!(m.swing_hz(Axis::X), 0.72);
        assert_eq!(m.swing.x.damping_ratio, Some(0.01));
        assert!(m.swing.y.is_empty());
        assert_eq!(CraneConfig::from_toml(&m.to_toml(), "rt").unwrap(), m, "round trip");
        // 4.43 is the angular frequency in rad/s: a unit mistake, refused with the range.
        let e = err_of(&format!("{PROTOTYPE_TOML}\n[swing.y]\nfrequency_hz = 4.43\n"));
        assert!(e.contains("swing.y.frequency_hz") && e.contains("4.43") && e.contains("prediction"), "{e}");
        let e = err_of(&format!("{PROTOTYPE_TOML}\n[swing.x]\ndamping_ratio = 0.9\n"));
        assert!(e.contains("swing.x.damping_ratio") && e.contains("[0, 0.5]"), "{e}");
        let e = err_of(&format!("{PROTOTYPE_TOML}\n[swing.x]\nfreq = 0.7\n"));
        assert!(e.contains("freq"), "{e}");
    }

    const G_M_PER_S2_TEST: f64 = 9.80665;
}
