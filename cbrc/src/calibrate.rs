//! `cbrc calibrate swing (LOG | --live)`: each swing mode's frequency and damping ratio from
//! a free-swing test, from the load-cell tensions and from the estimator's swing angles,
//! against the rope-length prediction; written into the configuration's `[swing.x]`,
//! `[swing.y]` (which the planner's swing model then uses in place of the prediction).
//!
//! # The test
//! Swing the load (an unshaped move, `cbrc move --mode time-optimal`, or a push) and let it
//! swing freely with the axes at rest for 20 s or more, recording (`cbrc up --record`) or
//! capturing live. Only the part after the last motion is used: from 1 s after the last
//! `hal/steps` message whose commanded rates were not zero.
//!
//! # Signals
//! - A load cell on a cable of HMCM 1 or 2 sees mode y (the load's swing) to first order, one
//!   on HMCM 3 mode x (the frame's); each is fitted with the second harmonic (the centripetal
//!   part of the tension, DESIGN.md §3.8).
//! - The estimator's `ψ` (mode x) and `φ` (mode y) are fitted as plain damped sinusoids.
//!
//! The fit is [`crate::swing_id::fit_damped_sinusoid`]. The value written is the load cell's
//! where one sees the mode, else the estimator's.
//!
//! # The configuration
//! `--config` if given; else, for a LOG, the configuration the stack recorded in it (its
//! `cbrc-config` metadata), or the embedded prototype when the log records none or records
//! that the stack ran the prototype; live, the embedded prototype. The output says which.
//!
//! A tension sample is the load cell's of its cable (the message's `cable_code`), not of its
//! position in a list. When the cables the samples came from are not the configuration's load
//! cells, the command refuses (naming both) rather than fit a cell to another cable's signal.
//!
//! `--out` is the configuration with those two tables edited, so it may be the `--config` file
//! itself (updated in place); it may not be the LOG (checked before the work).

use crate::swing_id::{fit_damped_sinusoid, ModeFit};
use anyhow::{anyhow, bail, Context, Result};
use cbrc_model::config::{Axis, CraneConfig};
use cbrc_shm_schema::{topic, EstimatorState, HalSteps, HalTension};
use serde_json::json;
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Seconds after the last motion that are not used (the transient of the stop).
pub const AFTER_MOTION_S: f64 = 1.0;

/// `cbrc calibrate`.
#[derive(Debug, clap::Subcommand)]
pub enum CalibrateCommand {
    /// Swing modes' frequency and damping from a free-swing test (a log, or live).
    Swing(SwingArgs),
}

/// `cbrc calibrate swing`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["log", "live"])))]
pub struct SwingArgs {
    /// A recorded MCAP log of the free-swing test; or --live.
    #[arg(value_name = "LOG", conflicts_with = "live")]
    pub log: Option<PathBuf>,
    /// Capture from the running stack instead of a log.
    #[arg(long)]
    pub live: bool,
    /// Live capture (--live only): how long (s). Range [5, 600].
    #[arg(long, default_value_t = 30.0, requires = "live", conflicts_with = "log")]
    pub duration: f64,
    /// Live capture (--live only): the stack's instance; default $CBRC_INSTANCE or crane0.
    #[arg(long, requires = "live", conflicts_with = "log")]
    pub instance: Option<String>,
    /// Crane configuration (TOML); default: the one recorded in the LOG, else the embedded prototype.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Write the configuration with the measured [swing.x] and [swing.y] (only those keys edited);
    /// may be the --config file (updated in place), not the LOG.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// A free-swing record: tensions per cable and the estimator's swing angles.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Record {
    /// Per cable (the samples' `cable_code`, `10 × module + cable`): `(t_s, tension_n)`.
    pub tension: BTreeMap<u64, Vec<(f64, f64)>>,
    /// The estimator's `ψ` (mode x) and `φ` (mode y): `(t_s, angle_rad)`.
    pub swing: [Vec<(f64, f64)>; 2],
    /// The last instant with a commanded motion (s; negative infinity when none).
    pub last_motion_s: f64,
}

impl Record {
    /// An empty record.
    pub fn new() -> Self {
        Self { tension: BTreeMap::new(), swing: [Vec::new(), Vec::new()], last_motion_s: f64::NEG_INFINITY }
    }

    /// A `hal/tension` message, filed under its cable at its time since `t0_ns`. A sample taken
    /// before `t0_ns` is dropped: a live capture receives the samples the HAL publishes after it
    /// subscribed, some taken before (filed at 0 they made a time series that does not increase).
    pub fn on_tension(&mut self, t0_ns: u64, m: &HalTension) {
        let Some(dt_ns) = m.sample_t_ns.checked_sub(t0_ns) else {
            return;
        };
        let v = self.tension.entry(m.cable_code).or_default();
        v.push((dt_ns as f64 * 1e-9, m.tension_n));
    }

    /// An `estimator/state` message, at its time since `t0_ns`; one from before `t0_ns` is
    /// dropped, as a tension sample is.
    pub fn on_estimate(&mut self, t0_ns: u64, m: &EstimatorState) {
        let Some(dt_ns) = m.t_ns.checked_sub(t0_ns) else {
            return;
        };
        let t = dt_ns as f64 * 1e-9;
        // 200 Hz is plenty for a swing below 2 Hz.
        if self.swing[0].last().is_none_or(|(tl, _)| t - tl >= 0.005 - 1e-9) {
            self.swing[0].push((t, m.swing_rad[0]));
            self.swing[1].push((t, m.swing_rad[1]));
        }
    }

    /// A `hal/steps` message. A motion before `t0_ns` counts as at `t0_ns` (the samples after
    /// it may still hold the stop's transient).
    pub fn on_steps(&mut self, t0_ns: u64, m: &HalSteps) {
        if m.commanded_dalpha_rad_s.iter().any(|v| *v != 0.0) {
            self.last_motion_s = m.t_ns.saturating_sub(t0_ns) as f64 * 1e-9;
        }
    }
}

/// The identification of one mode.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ModeReport {
    /// `x` or `y`.
    pub mode: &'static str,
    /// Rope-length prediction `√(g/d_L)/2π` (Hz).
    pub predicted_hz: f64,
    /// What the configuration has now (measured or predicted) (Hz).
    pub configured_hz: f64,
    /// Per load cell that sees the mode: `(cell index, cable, fit or error)`.
    pub from_tension: Vec<(usize, String, Result<ModeFit, String>)>,
    /// From the estimator's swing angle.
    pub from_estimator: Result<ModeFit, String>,
    /// The value taken: `(frequency_hz, damping_ratio, source)`.
    pub chosen: Option<(f64, f64, String)>,
}

fn segment(v: &[(f64, f64)], from_s: f64) -> (Vec<f64>, Vec<f64>) {
    v.iter().filter(|(t, _)| *t >= from_s).map(|&(t, y)| (t, y)).unzip()
}

/// The `hal/tension` cable code of a configured load cell (`None`: not a cable name).
fn cell_code(cell: &cbrc_model::config::LoadCellConfig) -> Option<u64> {
    cell.cable_id().map(|(m, c)| 10 * u64::from(m) + u64::from(c))
}

/// A cable code as its name, `hmcm<m>.cable<c>` (`cable code <n>` for one that names none).
fn cable_name(code: u64) -> String {
    match cbrc_estimator::stream::cable_of_code(code) {
        Some(c) => format!("hmcm{}.cable{}", c.module, c.cable),
        None => format!("cable code {code}"),
    }
}

/// Checks that the cables the record's tension samples came from (`origin`: where they were
/// read, for the message) are the load cells of the configuration read from `source`.
/// A record without tension samples matches any configuration (the estimator's swing is fitted).
pub fn check_cells(cfg: &CraneConfig, source: &str, rec: &Record, origin: &str) -> Result<()> {
    if rec.tension.is_empty() {
        return Ok(());
    }
    let configured: Vec<Option<u64>> = cfg.load_cells.iter().map(cell_code).collect();
    let set: BTreeSet<u64> = configured.iter().flatten().copied().collect();
    let logged: BTreeSet<u64> = rec.tension.keys().copied().collect();
    if configured.iter().all(Option::is_some) && set == logged {
        return Ok(());
    }
    let list = |v: Vec<String>| if v.is_empty() { "none".to_string() } else { v.join(", ") };
    bail!(
        "the load cells of {source} ({}) are not the cables of the hal/tension samples of {origin} ({}): \
         give --config with the stack's load cells",
        list(cfg.load_cells.iter().map(|c| c.cable.clone()).collect()),
        list(logged.iter().map(|&c| cable_name(c)).collect()),
    );
}

/// Which mode a load cell on `cable` (`hmcm<m>.cable<c>`) sees to first order.
pub fn mode_seen_by(module: u8) -> Axis {
    if module == 3 {
        Axis::X
    } else {
        Axis::Y
    }
}

/// Identifies both modes from a record.
pub fn analyze(cfg: &CraneConfig, rec: &Record) -> Vec<ModeReport> {
    let from = if rec.last_motion_s.is_finite() { rec.last_motion_s + AFTER_MOTION_S } else { f64::NEG_INFINITY };
    [Axis::X, Axis::Y]
        .into_iter()
        .map(|mode| {
            let predicted_hz = cfg.predicted_swing_hz(mode);
            let guess = cfg.swing_hz(mode);
            let mut from_tension = Vec::new();
            for (i, cell) in cfg.load_cells.iter().enumerate() {
                let (Some((module, _)), Some(code)) = (cell.cable_id(), cell_code(cell)) else { continue };
                if mode_seen_by(module) != mode {
                    continue;
                }
                let (t, y) = segment(rec.tension.get(&code).map(|v| v.as_slice()).unwrap_or(&[]), from);
                let fit = fit_damped_sinusoid(&t, &y, guess, true).map_err(|e| e.to_string());
                from_tension.push((i, cell.cable.clone(), fit));
            }
            let (t, y) = segment(&rec.swing[mode as usize], from);
            let from_estimator = fit_damped_sinusoid(&t, &y, guess, false).map_err(|e| e.to_string());
            let chosen = from_tension
                .iter()
                .find_map(|(_, cable, f)| {
                    f.as_ref().ok().map(|f| (f.frequency_hz, f.damping_ratio, format!("load cell {cable}")))
                })
                .or_else(|| {
                    from_estimator.as_ref().ok().map(|f| (f.frequency_hz, f.damping_ratio, "estimator".to_string()))
                });
            ModeReport { mode: mode.name(), predicted_hz, configured_hz: guess, from_tension, from_estimator, chosen }
        })
        .collect()
}

/// The configuration text with `[swing.<mode>]` set to the chosen values (only those keys edited).
pub fn edit_config(input: &str, reports: &[ModeReport]) -> Result<String> {
    let mut doc: toml_edit::DocumentMut = input.parse().context("the input configuration is not valid TOML")?;
    for r in reports {
        let Some((f, z, _)) = &r.chosen else { continue };
        let mut prefix = None;
        if doc.get("swing").is_none() {
            // After the document's trailing comments, so the input stays a prefix of the output.
            let trailing = doc.trailing().as_str().unwrap_or("").to_string();
            doc.set_trailing("");
            prefix = Some(format!("{trailing}\n# Measured swing modes (written by cbrc calibrate swing).\n"));
            let mut t = toml_edit::Table::new();
            t.set_implicit(true);
            doc.insert("swing", toml_edit::Item::Table(t));
        }
        let swing = doc["swing"].as_table_mut().ok_or_else(|| anyhow!("[swing] is not a table"))?;
        if swing.get(r.mode).is_none() {
            let mut t = toml_edit::Table::new();
            if let Some(p) = prefix {
                t.decor_mut().set_prefix(p);
            }
            swing.insert(r.mode, toml_edit::Item::Table(t));
        }
        let m = swing[r.mode].as_table_like_mut().ok_or_else(|| anyhow!("[swing.{}] is not a table", r.mode))?;
        let round = |v: f64, digits: i32| {
            let e = v.abs().max(1e-12).log10().floor() as i32 - (digits - 1);
            format!("{:.*}", (-e).max(0) as usize, v).parse::<f64>().unwrap_or(v)
        };
        m.insert("frequency_hz", toml_edit::value(round(*f, 5)));
        m.insert("damping_ratio", toml_edit::value(round(z.max(0.0), 3)));
    }
    Ok(doc.to_string())
}

/// The configuration a log records (its [`cbrc_recorder::META_CONFIG`] metadata).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RecordedConfig {
    /// The stack ran this configuration text (read from `path`, when the log says).
    Toml { text: String, path: Option<String> },
    /// The stack ran the embedded prototype.
    Prototype,
}

/// Reads a recorded log into a record, with the configuration it records (`None`: none).
pub fn record_from_log(path: &std::path::Path) -> Result<(Record, Option<RecordedConfig>)> {
    let mut rec = Record::new();
    let mut t0: Option<u64> = None;
    let ends = |t: &str, suffix: &str| t.ends_with(&format!("/{suffix}"));
    let summary = cbrc_recorder::for_each_message(path, |m| {
        // The messages' own stamps (a log's log times are its receive times).
        let t0v = *t0.get_or_insert(m.t_ns().unwrap_or(m.log_time));
        if ends(m.topic, topic::HAL_TENSION) {
            let v: HalTension = cbrc_recorder::decode(m.data).map_err(|e| e.to_string())?;
            rec.on_tension(t0v, &v);
        } else if ends(m.topic, topic::ESTIMATOR_STATE) {
            let v: EstimatorState = cbrc_recorder::decode(m.data).map_err(|e| e.to_string())?;
            rec.on_estimate(t0v, &v);
        } else if ends(m.topic, topic::HAL_STEPS) {
            let v: HalSteps = cbrc_recorder::decode(m.data).map_err(|e| e.to_string())?;
            rec.on_steps(t0v, &v);
        }
        Ok(())
    })
    .map_err(|e| {
        // The reader's errors name the file; a decoding error of a message does not. The error
        // is kept (not only its text): `main` tells a missing or unreadable log (exit 2) from a
        // failure of the machine (exit 1) by it.
        let shown = path.display().to_string();
        if e.to_string().contains(&shown) {
            anyhow::Error::new(e)
        } else {
            anyhow::Error::new(e).context(format!("log {shown}"))
        }
    })?;
    // An unfinished log (the recorder still writing, or killed) is read up to its last flush.
    crate::cmd_log::warn_unfinished(&summary);
    if let Some(why) = crate::cmd_log::no_channels(&summary) {
        bail!("{}: {why}", path.display());
    }
    let recorded = summary.metadata.get(cbrc_recorder::META_CONFIG).map(|m| match m.get("toml") {
        Some(text) => RecordedConfig::Toml { text: text.clone(), path: m.get("path").cloned() },
        None => RecordedConfig::Prototype,
    });
    // The messages' own clocks start at the first message's stamp.
    Ok((rec, recorded))
}

/// Captures a record from a running stack for `duration_s`.
pub fn record_live(instance: Option<&str>, duration_s: f64) -> Result<Record> {
    let instance = cbrc_ipc::instance(instance)?;
    let node = cbrc_ipc::node(&format!("cbrc-calibrate-{}", std::process::id()))?;
    let sub_t = cbrc_ipc::subscriber::<HalTension>(&node, &instance, topic::HAL_TENSION)?;
    let sub_e = cbrc_ipc::subscriber::<EstimatorState>(&node, &instance, topic::ESTIMATOR_STATE)?;
    let sub_s = cbrc_ipc::subscriber::<HalSteps>(&node, &instance, topic::HAL_STEPS)?;
    let mut rec = Record::new();
    let t0 = cbrc_hal::timing::monotonic_ns();
    let start = Instant::now();
    let mut any = false;
    while start.elapsed() < Duration::from_secs_f64(duration_s) {
        while let Ok(Some(m)) = sub_t.receive() {
            rec.on_tension(t0, &m);
            any = true;
        }
        while let Ok(Some(m)) = sub_e.receive() {
            rec.on_estimate(t0, &m);
            any = true;
        }
        while let Ok(Some(m)) = sub_s.receive() {
            rec.on_steps(t0, &m);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    if !any {
        bail!("no hal/tension or estimator/state messages on instance {instance} in {} s: is the stack running (cbrc up)?", cbrc_model::num::Num(duration_s));
    }
    Ok(rec)
}

/// `cbrc calibrate swing`.
pub fn run_swing(a: &SwingArgs) -> Result<()> {
    if let Some(p) = &a.out {
        // `--out` may be the `--config` file: it is that file with two tables edited.
        let log: Vec<(&str, &std::path::Path)> = a.log.as_deref().map(|l| ("the input log", l)).into_iter().collect();
        crate::outputs::check_outputs(&[("--out", p)], &log)?;
    }
    // A `--config` is read (and checked) before the work.
    let given = match &a.config {
        Some(p) => {
            let source = p.display().to_string();
            let text = crate::config_file::read_text(p)?;
            let cfg = CraneConfig::from_toml(&text, &source)?;
            crate::config_file::check_tables(&cfg, &source)?;
            Some((text, cfg, source))
        }
        None => None,
    };
    let (rec, recorded, origin) = if a.live {
        if !(a.duration.is_finite() && (5.0..=600.0).contains(&a.duration)) {
            bail!("--duration {}: allowed [5, 600] s", cbrc_model::num::Num(a.duration));
        }
        (record_live(a.instance.as_deref(), a.duration)?, None, "the running stack".to_string())
    } else {
        let p = a.log.as_ref().ok_or_else(|| anyhow!("give a LOG or --live"))?;
        // A missing log is bad input (exit 2), as for every command that reads one: the reader's
        // error says so, and `main` maps it.
        let (rec, recorded) = record_from_log(p)?;
        (rec, recorded, format!("the log {}", p.display()))
    };
    // The configuration and what the output says of it.
    let prototype = || cbrc_model::config::PROTOTYPE_TOML.to_string();
    let (text, cfg, source, config_said) = match (given, recorded) {
        (Some((text, cfg, source)), _) => {
            let said = format!("{source} (--config)");
            (text, cfg, source, said)
        }
        (None, Some(RecordedConfig::Toml { text, path })) => {
            let source = format!("the configuration recorded in {origin}");
            let cfg = CraneConfig::from_toml(&text, &source)?;
            crate::config_file::check_tables(&cfg, &source)?;
            let from = path.map_or(String::new(), |p| format!(", read from {p} when recorded"));
            let said = format!("{source}{from} (--config overrides it)");
            (text, cfg, source, said)
        }
        (None, Some(RecordedConfig::Prototype)) => {
            let said = format!("the embedded prototype, which {origin} records the stack ran (--config overrides it)");
            (prototype(), CraneConfig::prototype(), "the embedded prototype".to_string(), said)
        }
        (None, None) => {
            let why = if a.live { "no --config" } else { "the log records no configuration; no --config" };
            let said = format!("the embedded prototype ({why})");
            (prototype(), CraneConfig::prototype(), "the embedded prototype".to_string(), said)
        }
    };
    check_cells(&cfg, &source, &rec, &origin)?;
    let reports = analyze(&cfg, &rec);
    if reports.iter().all(|r| r.chosen.is_none()) {
        let why: Vec<String> = reports
            .iter()
            .map(|r| {
                format!("mode {}: estimator: {}", r.mode, r.from_estimator.as_ref().err().cloned().unwrap_or_default())
            })
            .collect();
        bail!("no swing mode could be identified ({})", why.join("; "));
    }
    // Written before the results are printed, which say whether it was; a failure is reported
    // after them, so a live capture's results are not lost.
    let written = match &a.out {
        Some(p) => (|| -> Result<()> {
            let edited = edit_config(&text, &reports)?;
            CraneConfig::from_toml(&edited, &p.display().to_string())
                .map_err(|e| anyhow!("the measured values do not make a valid configuration: {e}"))?;
            crate::outputs::write_output(p, || {
                std::fs::write(p, edited)
                    .map_err(|e| crate::SystemError(format!("cannot write {}: {e}", p.display())))?;
                Ok(())
            })
        })()
        .map(|()| Some(p))
        .map_err(|e| e.context("--out not written (the results are printed on stdout)")),
        None => Ok(None),
    };
    let fit_json = |f: &Result<ModeFit, String>| match f {
        Ok(f) => json!(f),
        Err(e) => json!({ "error": e }),
    };
    if a.json {
        let modes: serde_json::Map<String, serde_json::Value> = reports
            .iter()
            .map(|r| {
                (
                    r.mode.to_string(),
                    json!({
                        "predicted_hz": r.predicted_hz,
                        "configured_hz": r.configured_hz,
                        "from_tension": r.from_tension.iter().map(|(i, c, f)| json!({"cell": i, "cable": c, "fit": fit_json(f)})).collect::<Vec<_>>(),
                        "from_estimator": fit_json(&r.from_estimator),
                        "frequency_hz": r.chosen.as_ref().map(|c| c.0),
                        "damping_ratio": r.chosen.as_ref().map(|c| c.1),
                        "source": r.chosen.as_ref().map(|c| c.2.clone()),
                        "deviation_from_prediction_pct": r.chosen.as_ref().map(|c| 100.0 * (c.0 / r.predicted_hz - 1.0)),
                    }),
                )
            })
            .collect();
        println!(
            "{}",
            json!({ "config": config_said, "modes": modes, "used_from_s": rec.last_motion_s + AFTER_MOTION_S, "written": written.as_ref().ok().and_then(|o| *o).map(|p| p.display().to_string()) })
        );
    } else {
        println!("configuration: {config_said}");
        for r in &reports {
            println!(
                "mode {} (rope-length prediction {:.4} Hz, configured {:.4} Hz):",
                r.mode, r.predicted_hz, r.configured_hz
            );
            let line = |what: &str, f: &Result<ModeFit, String>| {
                match f {
                Ok(f) => println!(
                    "  {what:<26} {:.4} Hz ({:+.2} % from the prediction), damping ratio {:.4}, R^2 {:.3}, {} samples over {:.1} s",
                    f.frequency_hz,
                    100.0 * (f.frequency_hz / r.predicted_hz - 1.0),
                    f.damping_ratio,
                    f.r_squared,
                    f.samples,
                    f.duration_s
                ),
                Err(e) => println!("  {what:<26} not identified: {e}"),
            }
            };
            for (_, cable, f) in &r.from_tension {
                line(&format!("load cell {cable}:"), f);
            }
            if r.from_tension.is_empty() {
                println!(
                    "  no load cell sees mode {} to first order (one on HMCM {} would)",
                    r.mode,
                    if r.mode == "x" { "3" } else { "1 or 2" }
                );
            }
            line("estimator:", &r.from_estimator);
            match &r.chosen {
                Some((f, z, src)) => println!("  -> {f:.4} Hz, damping ratio {z:.4} (from the {src})"),
                None => println!("  -> not identified; the configuration keeps the prediction"),
            }
        }
        if let Ok(Some(p)) = &written {
            println!("wrote {}", p.display());
        }
    }
    written.map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::closed_loop::{Lockstep, LoopOptions, CONTROL_DT_S};
    use crate::swing_id::zero_crossing_estimate;
    use cbrc_model::plant::PlantParams;
    use cbrc_planner::{PlanMode, PlannerParams};

    /// A free-swing test on the simulated crane: an unshaped (time-optimal) diagonal move
    /// excites both modes, then the axes hold for `hold_s`. Returns the record as the topics
    /// carry it, and the truth's `(ψ, φ)` after the motion.
    fn free_swing(cfg: &CraneConfig, plant: &PlantParams, hold_s: f64) -> (Record, [Vec<(f64, f64)>; 2]) {
        let opts = LoopOptions { mode: PlanMode::TimeOptimal, seed: 3, length_scale: 1.0 };
        let mut ls = Lockstep::with_plant(cfg, &PlannerParams::default(), plant, [-0.25, -0.2], &opts).unwrap();
        ls.run_for(0.5, |_| {}).unwrap();
        ls.start_move([0.2, 0.25]).unwrap();
        let mut rec = Record::new();
        let mut truth = [Vec::new(), Vec::new()];
        let mut n = 0u64;
        loop {
            ls.cycle().unwrap();
            n += 1;
            let t_ns = (ls.time_s() * 1e9).round() as u64;
            for s in ls.sim().samples() {
                rec.on_tension(
                    0,
                    &HalTension {
                        sample_t_ns: s.t_ns,
                        cell_index: s.cell as u64,
                        cable_code: cbrc_estimator::stream::cable_code(s.cable),
                        tension_n: s.value_n,
                        ..Default::default()
                    },
                );
            }
            let e = ls.estimator().estimate();
            rec.on_estimate(0, &EstimatorState { t_ns, swing_rad: e.swing_rad, ..Default::default() });
            let tr = ls.sim().plant().truth();
            if !ls.idle() {
                rec.last_motion_s = ls.time_s();
            } else if n.is_multiple_of(5) {
                truth[0].push((ls.time_s(), tr.frame_swing_rad));
                truth[1].push((ls.time_s(), tr.load_swing_rad));
            }
            if ls.idle() && ls.time_s() > rec.last_motion_s + hold_s {
                break;
            }
        }
        assert!(n as f64 * CONTROL_DT_S > hold_s);
        (rec, truth)
    }

    /// Tester's finding (2026-12-25): a live capture subscribes at `t0` and then receives
    /// samples taken before it (published late); filed at 0 they made the cell's series not a
    /// time series ("time of sample 1 does not increase"), and the cell was dropped. They are
    /// dropped instead, as estimates from before `t0` are.
    #[test]
    fn samples_taken_before_the_capture_began_are_dropped() {
        let t0 = 5_000_000_000u64;
        let mut rec = Record::new();
        let ms = 1_000_000u64;
        for k in 0..40u64 {
            // 100 Hz samples from 0.2 s before t0 to 0.2 s after.
            let t = t0 - 200 * ms + 10 * ms * k;
            let s = HalTension { sample_t_ns: t, cable_code: 11, tension_n: 10.0 + k as f64, ..Default::default() };
            rec.on_tension(t0, &s);
            rec.on_estimate(t0, &EstimatorState { t_ns: t, swing_rad: [0.01, 0.02], ..Default::default() });
        }
        let v = &rec.tension[&11];
        assert_eq!(v.len(), 20, "the 20 samples from t0 on: {v:?}");
        assert_eq!(v[0], (0.0, 30.0));
        assert!(v.windows(2).all(|w| w[1].0 > w[0].0), "times increase: {v:?}");
        let (t, y) = segment(v, 0.0);
        let fit = crate::swing_id::fit_damped_sinusoid(&t, &y, 0.5, true);
        assert!(!fit.as_ref().is_err_and(|e| e.to_string().contains("does not increase")), "{fit:?}");
        assert!(rec.swing[0].iter().all(|(t, _)| *t >= 0.0) && rec.swing[0].windows(2).all(|w| w[1].0 > w[0].0));
        assert_eq!(rec.swing[0].len(), 20);
    }

    #[test]
    fn recovers_a_known_simulated_frequency_and_damping() {
        // The plant's pendulums 6 % shorter than configured (the frequencies 3 % higher than the
        // rope-length prediction) and 10 times the default damping.
        let cfg = CraneConfig::prototype();
        let mut plant = cbrc_planner::plant_eval::with_length_scale(&PlantParams::from_config(&cfg).unwrap(), 0.94);
        plant.swing_damping_ratio = 0.02;
        let (rec, truth) = free_swing(&cfg, &plant, 30.0);
        let reports = analyze(&cfg, &rec);
        for (k, r) in reports.iter().enumerate() {
            // The known values: the plant's pendulum (its length at rest, the static stretch
            // included) and the damping set in it.
            let rest =
                Lockstep::with_plant(&cfg, &PlannerParams::default(), &plant, [0.0, 0.0], &LoopOptions::default())
                    .unwrap()
                    .sim()
                    .plant()
                    .truth();
            let len = if k == 0 { rest.frame_pendulum_length_m } else { rest.load_pendulum_length_m };
            let f_known = (plant.gravity_m_s2 / len).sqrt() / std::f64::consts::TAU;
            // Independent check of the known value: zero crossings and log decrement of the truth.
            let (t, y): (Vec<f64>, Vec<f64>) =
                truth[k].iter().filter(|(t, _)| *t > rec.last_motion_s + 1.0).copied().unzip();
            let (fd_zc, z_zc) = zero_crossing_estimate(&t, &y).unwrap();
            let f_zc = fd_zc / (1.0 - z_zc * z_zc).sqrt();
            assert!((f_zc / f_known - 1.0).abs() < 3e-3, "mode {}: truth {f_zc} Hz, pendulum {f_known} Hz", r.mode);
            assert!((z_zc / 0.02 - 1.0).abs() < 0.1, "mode {}: truth damping {z_zc}", r.mode);
            assert!((f_known / r.predicted_hz - 1.0).abs() > 0.02, "the plant differs from the prediction");
            let cell = r.from_tension.first().expect("a load cell sees each mode").2.as_ref().unwrap();
            let est = r.from_estimator.as_ref().unwrap();
            eprintln!(
                "mode {}: known {f_known:.5} Hz zeta 0.02; tension {:.5} Hz ({:+.3} %) zeta {:.4} ({:+.1} %); estimator {:.5} Hz ({:+.3} %) zeta {:.4} ({:+.1} %); prediction {:.5} Hz",
                r.mode,
                cell.frequency_hz,
                100.0 * (cell.frequency_hz / f_known - 1.0),
                cell.damping_ratio,
                100.0 * (cell.damping_ratio / 0.02 - 1.0),
                est.frequency_hz,
                100.0 * (est.frequency_hz / f_known - 1.0),
                est.damping_ratio,
                100.0 * (est.damping_ratio / 0.02 - 1.0),
                r.predicted_hz
            );
            for (what, f) in [("tension", cell), ("estimator", est)] {
                assert!((f.frequency_hz / f_known - 1.0).abs() < 0.01, "mode {} {what}: {f:?} vs {f_known}", r.mode);
                assert!((f.damping_ratio / 0.02 - 1.0).abs() < 0.2, "mode {} {what}: {f:?}", r.mode);
            }
        }
        // Written into the configuration, the measured values are what the planner uses.
        let text = edit_config(cbrc_model::config::PROTOTYPE_TOML, &reports).unwrap();
        assert!(text.starts_with(cbrc_model::config::PROTOTYPE_TOML));
        let cal = CraneConfig::from_toml(&text, "calibrated").unwrap();
        let model = cbrc_planner::model::CraneModel::from_config(&cal).unwrap();
        for (axis, r) in [(Axis::X, &reports[0]), (Axis::Y, &reports[1])] {
            let (f, z, _) = r.chosen.clone().unwrap();
            let sw = model.axis(axis).swing;
            assert!((sw.omega_rad_s() / std::f64::consts::TAU / f - 1.0).abs() < 1e-4, "{axis:?}");
            assert!((sw.damping_ratio - z).abs() < 1e-3);
        }
    }
}
