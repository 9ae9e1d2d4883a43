//! `cbrc log`: tools on recorded MCAP logs — `info` (topics, counts, rates, time range,
//! schemas, damaged parts), `plot` (fields against time, SVG), `export` (one topic to CSV),
//! `recover` (rewrite an unfinished or damaged file with its summary and index, of every intact
//! chunk). Every message type is handled through its field layout (`cbrc_recorder::fields`),
//! not per-type code.
//!
//! A damaged log (a chunk whose CRC fails, bytes that are not records; see
//! `cbrc_recorder::Damage`) is reported by `info` and `recover`; `plot`, `export` (and
//! `cbrc replay`) refuse it, naming the damaged parts and `cbrc log recover`, rather than use
//! part of it. An unfinished log (the recorder was killed) is read up to its last chunk, with a
//! warning on stderr.
//!
//! No `-o` may be the input log (checked before anything is read or written, as the other
//! commands' outputs are: [`crate::outputs::check_outputs`]); `recover` also refuses an `-o`
//! that exists. A write that fails leaves no partial output file it created.

use std::io::{BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use cbrc_recorder::fields::{read, Layout, Value};
use cbrc_recorder::{for_each_message, read_log, recover, Damage, DamageKind, LogEnd, LogSummary, TopicSummary};
use clap::Subcommand;

/// `cbrc log …`.
#[derive(Debug, Subcommand)]
pub enum LogCommand {
    /// Topics, message counts, rates, time range, schema names and encodings of a log.
    Info {
        /// The MCAP log.
        log: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Plot fields of one topic against time, as SVG.
    Plot {
        /// The MCAP log.
        log: PathBuf,
        /// Topic, e.g. `estimator/state` (the `cbrc/<instance>/` prefix may be left out).
        #[arg(long)]
        topic: String,
        /// Field to plot, e.g. `load_pos_m[0]` (or `load_pos_m.0`), or an array (`load_pos_m`)
        /// for all its elements; repeat for more curves.
        #[arg(long = "field", required = true)]
        fields: Vec<String>,
        /// Output SVG file.
        #[arg(short = 'o', long = "out", value_name = "FILE.svg")]
        out: PathBuf,
    },
    /// Export one topic to CSV: one row per message (a trajectory: one row per knot).
    Export {
        /// The MCAP log.
        log: PathBuf,
        /// Topic, e.g. `hal/steps`.
        #[arg(long)]
        topic: String,
        /// Output CSV file.
        #[arg(short = 'o', long = "out", value_name = "FILE.csv")]
        out: PathBuf,
        /// Print a JSON summary instead of the text line (and no progress bar).
        #[arg(long)]
        json: bool,
    },
    /// Rewrite an unfinished log (killed recorder, power loss) or a damaged one with its
    /// summary and index, keeping every intact chunk and saying what was dropped.
    Recover {
        /// The unfinished or damaged MCAP log.
        input: PathBuf,
        /// The finished file to write (must not exist).
        #[arg(short = 'o', long = "out", value_name = "OUT.mcap")]
        out: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// Runs a `cbrc log` command.
pub fn run(cmd: &LogCommand) -> Result<()> {
    match cmd {
        LogCommand::Info { log, json } => info(log, *json),
        LogCommand::Plot { log, topic, fields, out } => plot(log, topic, fields, out),
        LogCommand::Export { log, topic, out, json } => export(log, topic, out, *json),
        LogCommand::Recover { input, out, json } => recover_cmd(input, out, *json),
    }
}

/// A progress bar on stderr over `total` items, hidden when stderr is not a terminal or
/// `quiet` (JSON output).
pub fn progress(total: u64, what: &str, quiet: bool) -> indicatif::ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total);
    let style = indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({eta} left)")
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> ");
    bar.set_style(style);
    bar.set_message(what.to_string());
    bar
}

/// The shortest span of a topic's messages (s) over which `info` gives a rate.
const RATE_MIN_SPAN_S: f64 = 1.0;

/// A topic's message rate (Hz): `None` (`-` in the text, null in the JSON) for fewer than two
/// messages or messages within less than [`RATE_MIN_SPAN_S`], where a rate means nothing
/// (`planner/params`' 11 messages sent within microseconds at start-up read 1.46 MHz).
/// Over the receive times ([`TopicSummary::received`]; `stamp`: the log's log times are stamps).
fn rate_hz(t: &TopicSummary, stamp: bool) -> Option<f64> {
    match t.received(stamp) {
        Some((a, b)) if b > a && t.count > 1 => {
            let span_s = (b - a) as f64 * 1e-9;
            (span_s >= RATE_MIN_SPAN_S).then(|| (t.count - 1) as f64 / span_s)
        }
        _ => None,
    }
}

/// The log's time range `(first, last)` in ns over all topics: from the first message received
/// to the last, the span of the recording (in a cbrc-recorder log the log times; in one written
/// until 2026-12-24, whose log times are the messages' stamps, the publish times:
/// [`LogSummary::log_time_is_stamp`]). A message a restarted recorder received again from a
/// publisher's history is counted when it was received, not at its old stamp.
pub fn time_range(s: &LogSummary) -> Option<(u64, u64)> {
    let stamp = s.log_time_is_stamp();
    let first = s.topics.values().filter_map(|t| t.received(stamp)).map(|r| r.0).min()?;
    let last = s.topics.values().filter_map(|t| t.received(stamp)).map(|r| r.1).max()?;
    Some((first, last))
}

/// The range `(first, last)` in ns of the messages' own stamps (`t_ns`) over all topics.
fn stamp_range(s: &LogSummary) -> Option<(u64, u64)> {
    let stamp = s.log_time_is_stamp();
    let first = s.topics.values().filter_map(|t| t.stamped(stamp)).map(|r| r.0).min()?;
    let last = s.topics.values().filter_map(|t| t.stamped(stamp)).map(|r| r.1).max()?;
    Some((first, last))
}

/// How much earlier than the recording's start a topic's first stamp must be for `info` to name
/// it (s): less is a message's way from its publisher to the recorder.
const STAMPED_BEFORE_MIN_S: f64 = 0.1;

/// When the recording began (ns): the recorder's start (its start record's `start_monotonic_ns`,
/// taken once it has subscribed), else the first receive time.
fn recording_start(s: &LogSummary) -> Option<u64> {
    let started = s.metadata.get(cbrc_recorder::META_START).and_then(|m| m.get("start_monotonic_ns")?.parse().ok());
    started.or(time_range(s).map(|r| r.0))
}

/// The topics with messages stamped more than [`STAMPED_BEFORE_MIN_S`] before the recording began
/// ([`recording_start`]): received from a publisher's history (a restarted recorder receives
/// `planner/params` again, stamped at the planner's start): `(topic, first stamp, seconds
/// before)`.
fn stamped_before(s: &LogSummary) -> Vec<(&str, u64, f64)> {
    let (Some(start), stamp) = (recording_start(s), s.log_time_is_stamp()) else { return Vec::new() };
    s.topics
        .values()
        .filter_map(|t| {
            let first = t.stamped(stamp)?.0;
            let before_s = start.saturating_sub(first) as f64 * 1e-9;
            (before_s > STAMPED_BEFORE_MIN_S).then_some((t.topic.as_str(), first, before_s))
        })
        .collect()
}

/// The hint of every message about a damaged or unfinished `path`.
fn recover_hint(path: &Path) -> String {
    format!("`cbrc log recover {} -o OUT.mcap` writes a finished log of every intact chunk", path.display())
}

/// `Ok` for a log without damage, else the error that names its damaged parts and
/// `cbrc log recover`: a command that uses the messages does not use part of them.
pub fn refuse_damaged(s: &LogSummary) -> Result<()> {
    match s.check_intact() {
        Ok(()) => Ok(()),
        Err(e) => bail!("{e}; {}", recover_hint(&s.path)),
    }
}

/// Says on stderr (one line) that `s` is unfinished, what was read of it, and how to
/// recover it; nothing for a finished log.
pub fn warn_unfinished(s: &LogSummary) {
    if s.end == LogEnd::Complete {
        return;
    }
    let read = match time_range(s) {
        Some((a, b)) => {
            format!(
                "read {} up to t = {:.3} s (received at {b} ns)",
                cbrc_model::num::count(s.message_count(), "message"),
                (b - a) as f64 * 1e-9
            )
        }
        None => "read no messages".to_string(),
    };
    eprintln!("warning: {} is unfinished (no summary/footer): {read}; {}", s.path.display(), recover_hint(&s.path));
}

fn damage_json(d: &Damage) -> serde_json::Value {
    let kind = match d.kind {
        DamageKind::Summary => "summary",
        DamageKind::Chunk => "chunk",
        DamageKind::Bytes => "bytes",
        DamageKind::Channel => "channel",
        DamageKind::Metadata => "metadata",
        DamageKind::Message => "message",
    };
    serde_json::json!({
        "kind": kind, "offset": d.offset, "len": d.len, "reason": d.reason, "chunks": d.chunks,
        "start_ns": d.log_time.map(|t| t.0), "end_ns": d.log_time.map(|t| t.1), "messages": d.messages,
        "text": d.to_string(),
    })
}

/// The text lines about a damaged log: what was lost, each damaged part, the hint.
fn damage_lines(s: &LogSummary) -> Vec<String> {
    let lost = match (s.lost_messages(), s.summary_message_count) {
        (Some(n), Some(total)) => format!("{} lost (the summary counts {total})", cbrc_model::num::count(n, "message")),
        (Some(n), None) => format!("{} lost", cbrc_model::num::count(n, "message")),
        (None, _) => "an unknown number of messages lost (no intact summary)".to_string(),
    };
    let mut lines = vec![format!("DAMAGED: {} part(s) could not be read; {lost}:", s.damage.len())];
    lines.extend(s.damage.iter().map(|d| format!("  {d}")));
    lines
}

/// The line about the metadata records `s` lost (`None` when none): the configuration's loss
/// said as such.
pub fn lost_metadata_line(s: &LogSummary) -> Option<String> {
    if s.lost_metadata.is_empty() {
        return None;
    }
    let config = if s.metadata_lost(cbrc_recorder::META_CONFIG) {
        format!(
            ": the configuration the stack ran with ({}) is unknown, `cbrc replay` needs --estimator-config",
            cbrc_recorder::META_CONFIG
        )
    } else {
        String::new()
    };
    Some(format!("metadata records lost: {}{config}", s.lost_metadata.join(", ")))
}

/// What to say of a log without a single channel (`None` when it has one): every topic is
/// declared by a channel record, which the recorder writes in its first chunk, so a file cut
/// before that chunk was whole has none, and nothing of it can be read, or recovered.
pub fn no_channels(s: &LogSummary) -> Option<String> {
    if !s.topics.is_empty() {
        return None;
    }
    Some(match &s.end {
        // Where the read stopped is said by `info` and the unfinished log's warning.
        LogEnd::Unfinished { .. } => format!(
            "the log has no channels (no topics) at all: it is unfinished, cut before its first chunk, which \
             declares the channels, was complete: a truncated file? `cbrc log recover {} -o OUT.mcap` keeps every \
             intact chunk, but cannot restore channels the file no longer holds",
            s.path.display()
        ),
        LogEnd::Complete => "the log has no channels (no topics) at all: nothing was recorded in it".to_string(),
    })
}

/// The topic of `s` named `name` (full or without the `cbrc/<instance>/` prefix), or an error
/// listing the topics there are (or saying there are none, [`no_channels`]).
pub fn find_topic<'a>(s: &'a LogSummary, name: &str) -> Result<&'a TopicSummary> {
    match s.topic(name.trim_matches('/')) {
        Some(t) => Ok(t),
        None => match no_channels(s) {
            Some(why) => bail!("{}: no topic {name:?}: {why}", s.path.display()),
            None => {
                let names: Vec<&str> = s.topics.values().map(|t| t.topic.as_str()).collect();
                bail!("{}: no topic {name:?}: the log has {}", s.path.display(), names.join(", "))
            }
        },
    }
}

fn info(path: &Path, json: bool) -> Result<()> {
    let s = read_log(path)?;
    let range = time_range(&s);
    let stamps = stamp_range(&s);
    let stamp = s.log_time_is_stamp();
    let before = stamped_before(&s);
    let (complete, end_reason) = match &s.end {
        LogEnd::Complete => (true, None),
        LogEnd::Unfinished { reason } => (false, Some(reason.clone())),
    };
    let config = s.metadata.get(cbrc_recorder::META_CONFIG).map(|m| {
        m.get("path").cloned().unwrap_or_else(|| m.get("source").cloned().unwrap_or_else(|| "unknown".into()))
    });
    if json {
        let topics: Vec<serde_json::Value> = s
            .topics
            .values()
            .map(|t| {
                serde_json::json!({
                    "topic": t.topic, "schema": t.schema_name, "schema_encoding": t.schema_encoding,
                    "message_encoding": t.message_encoding, "count": t.count, "rate_hz": rate_hz(t, stamp),
                    "first_ns": t.received(stamp).map(|r| r.0), "last_ns": t.received(stamp).map(|r| r.1),
                    "first_stamp_ns": t.stamped(stamp).map(|r| r.0), "last_stamp_ns": t.stamped(stamp).map(|r| r.1),
                    "log_time_regressions": t.log_time_regressions,
                })
            })
            .collect();
        let out = serde_json::json!({
            "path": s.path.display().to_string(),
            "complete": complete,
            "end_reason": end_reason,
            "library": s.library,
            "profile": s.profile,
            "indexed_chunks": s.indexed_chunks,
            "summary_message_count": s.summary_message_count,
            "messages": s.message_count(),
            "damaged": s.is_damaged(),
            "damage": s.damage.iter().map(damage_json).collect::<Vec<_>>(),
            "messages_lost": s.lost_messages(),
            "start_ns": range.map(|r| r.0),
            "end_ns": range.map(|r| r.1),
            "duration_s": range.map(|r| (r.1 - r.0) as f64 * 1e-9),
            "log_time": if stamp { "stamp" } else { "received" },
            "stamp_start_ns": stamps.map(|r| r.0),
            "stamp_end_ns": stamps.map(|r| r.1),
            "recording_start_ns": recording_start(&s),
            "stamped_before_start": before.iter().map(|(t, first, s_before)| serde_json::json!({
                "topic": t, "first_stamp_ns": first, "s_before": s_before,
            })).collect::<Vec<_>>(),
            "no_channels": no_channels(&s),
            "topics": topics,
            "metadata": s.metadata.keys().collect::<Vec<_>>(),
            "config": config,
            "config_lost": s.metadata_lost(cbrc_recorder::META_CONFIG),
            "lost_metadata": s.lost_metadata,
            "recorder_stats": s.metadata.get(cbrc_recorder::META_STATS),
        });
        println!("{out}");
        return Ok(());
    }
    println!("{}", s.path.display());
    match &s.end {
        LogEnd::Complete if s.is_damaged() => {
            println!("  complete but DAMAGED, {} indexed chunks, written by {}", s.indexed_chunks, s.library)
        }
        LogEnd::Complete => println!("  complete, {} indexed chunks, written by {}", s.indexed_chunks, s.library),
        LogEnd::Unfinished { reason } => {
            println!("  UNFINISHED ({reason}): read up to the last complete chunk; `cbrc log recover` rewrites it")
        }
    }
    if s.is_damaged() {
        for line in damage_lines(&s) {
            println!("  {line}");
        }
        println!("  {}", recover_hint(path));
    }
    if let Some((a, b)) = range {
        let times = if stamp {
            "received: this older log's publish times; its log times are the messages' stamps"
        } else {
            "log time, received"
        };
        println!(
            "  {} over {:.3} s ({times}: {a} .. {b} ns)",
            cbrc_model::num::count(s.message_count(), "message"),
            (b - a) as f64 * 1e-9
        );
    }
    if !before.is_empty() {
        let named: Vec<String> =
            before.iter().map(|(t, _, s_before)| format!("{t} from {s_before:.3} s before")).collect();
        println!(
            "  stamped before the recording began (received from a publisher's history, with their stamps): {}",
            named.join(", ")
        );
    }
    if let Some(why) = no_channels(&s) {
        println!("  {why}");
    }
    if let Some(c) = &config {
        println!("  configuration: {c}");
    } else if s.metadata_lost(cbrc_recorder::META_CONFIG) {
        println!("  configuration: LOST");
    }
    if let Some(line) = lost_metadata_line(&s) {
        println!("  {line}");
    }
    println!("  {:<34} {:<22} {:>9} {:>10}  encoding", "topic", "schema", "messages", "rate Hz");
    for t in s.topics.values() {
        let rate = rate_hz(t, stamp).map_or("-".to_string(), |r| format!("{r:.1}"));
        println!(
            "  {:<34} {:<22} {:>9} {:>10}  {}/{}",
            t.topic, t.schema_name, t.count, rate, t.schema_encoding, t.message_encoding
        );
    }
    if let Some(stats) = s.metadata.get(cbrc_recorder::META_STATS) {
        let lost: Vec<String> = stats
            .iter()
            .filter(|(k, v)| k.contains("dropped") && v.as_str() != "0")
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        if !lost.is_empty() {
            println!("  recorder: {}", lost.join(" "));
        }
    }
    Ok(())
}

fn layout_of(s: &LogSummary, t: &TopicSummary) -> Result<Layout> {
    Layout::of(&t.schema_name).with_context(|| format!("{}: topic {}", s.path.display(), t.topic))
}

fn csv_field(v: &Value) -> String {
    let text = v.to_string();
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text
    }
}

/// The checks of `-o out` before a command on the log `path` reads it.
fn check_out(path: &Path, out: &Path) -> Result<()> {
    crate::outputs::check_outputs(&[("-o", out)], &[("the input log", path)])
}

fn export(path: &Path, topic: &str, out: &Path, json: bool) -> Result<()> {
    check_out(path, out)?;
    let s = read_log(path)?;
    refuse_damaged(&s)?;
    warn_unfinished(&s);
    let t = find_topic(&s, topic)?.clone();
    let layout = layout_of(&s, &t)?;
    let (messages, rows, columns) = crate::outputs::write_output(out, || write_csv(path, &t, &layout, out, json))?;
    if json {
        println!(
            "{}",
            serde_json::json!({"topic": t.topic, "messages": messages, "rows": rows, "columns": columns,
                               "out": out.display().to_string(), "complete": s.end == LogEnd::Complete})
        );
    } else {
        println!(
            "{}: {}, {}, {} -> {}",
            t.topic,
            cbrc_model::num::count(messages, "message"),
            cbrc_model::num::count(rows, "row"),
            cbrc_model::num::count(columns, "column"),
            out.display()
        );
    }
    Ok(())
}

/// Writes topic `t` of the log `path` to the CSV file `out` (a progress bar unless `quiet`);
/// returns the messages, rows and columns written.
fn write_csv(path: &Path, t: &TopicSummary, layout: &Layout, out: &Path, quiet: bool) -> Result<(u64, u64, usize)> {
    let file = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let mut w = BufWriter::new(file);
    let mut header: Vec<&str> = layout.columns.iter().map(|c| c.name.as_str()).collect();
    if let Some(r) = &layout.repeated {
        header.extend(r.columns.iter().map(|c| c.name.as_str()));
    }
    writeln!(w, "{}", header.join(",")).with_context(|| format!("writing {}", out.display()))?;
    let bar = progress(t.count, &format!("export {}", t.topic), quiet);
    let (mut messages, mut rows) = (0u64, 0u64);
    let mut write_err: Option<std::io::Error> = None;
    let mut line = String::new();
    for_each_message(path, |m| {
        if m.topic != t.topic {
            return Ok(());
        }
        let body = layout.body(m.data).map_err(|e| {
            format!("{}: {} message {} (log time {} ns): {e}", path.display(), m.topic, m.sequence, m.log_time)
        })?;
        line.clear();
        for (i, c) in layout.columns.iter().enumerate() {
            if i > 0 {
                line.push(',');
            }
            line.push_str(&csv_field(&read(c, body, 0)));
        }
        let result = match &layout.repeated {
            None => {
                rows += 1;
                writeln!(w, "{line}")
            }
            Some(r) => (0..layout.repeated_rows(body)).try_for_each(|k| {
                rows += 1;
                let elem: Vec<String> =
                    r.columns.iter().map(|c| csv_field(&read(c, body, r.offset + k * r.stride))).collect();
                writeln!(w, "{line},{}", elem.join(","))
            }),
        };
        if let Err(e) = result {
            write_err = Some(e);
            return Err(format!("writing {}", out.display()));
        }
        messages += 1;
        bar.inc(1);
        Ok(())
    })
    .map_err(|e| match write_err.take() {
        Some(io) => anyhow::Error::new(io).context(format!("writing {}", out.display())),
        None => anyhow::Error::new(e),
    })?;
    w.flush().with_context(|| format!("writing {}", out.display()))?;
    bar.finish_and_clear();
    Ok((messages, rows, header.len()))
}

fn plot(path: &Path, topic: &str, fields: &[String], out: &Path) -> Result<()> {
    check_out(path, out)?;
    crate::outputs::check_svg_name("-o", out)?;
    let s = read_log(path)?;
    refuse_damaged(&s)?;
    warn_unfinished(&s);
    let t = find_topic(&s, topic)?.clone();
    let layout = layout_of(&s, &t)?;
    let mut picked = Vec::new();
    for f in fields {
        let idx = layout.select(f);
        if idx.is_empty() {
            let names: Vec<&str> = layout
                .columns
                .iter()
                .filter(|c| !matches!(c.scalar, cbrc_recorder::fields::Scalar::Text(_)))
                .map(|c| c.name.as_str())
                .collect();
            bail!("topic {} has no numeric field {f:?}: allowed {}", t.topic, names.join(", "));
        }
        for i in idx {
            if matches!(layout.columns[i].scalar, cbrc_recorder::fields::Scalar::Text(_)) {
                bail!("field {} of {} is text and cannot be plotted", layout.columns[i].name, t.topic);
            }
            picked.push(i);
        }
    }
    // The messages' own stamps, whatever the log's log times are (receive times).
    let t0 = t.stamped(s.log_time_is_stamp()).map_or(0, |r| r.0);
    let mut series: Vec<crate::plot::Series> = picked
        .iter()
        .map(|&i| crate::plot::Series { name: layout.columns[i].name.clone(), points: Vec::new() })
        .collect();
    for_each_message(path, |m| {
        if m.topic != t.topic {
            return Ok(());
        }
        let body = layout.body(m.data).map_err(|e| e.to_string())?;
        let Some(t_ns) = m.t_ns() else { return Ok(()) };
        let x = t_ns.saturating_sub(t0) as f64 * 1e-9;
        for (s, &i) in series.iter_mut().zip(&picked) {
            if let Some(y) = read(&layout.columns[i], body, 0).as_f64() {
                s.points.push((x, y));
            }
        }
        Ok(())
    })?;
    if series.iter().all(|s| s.points.is_empty()) {
        bail!("topic {} has no messages in {}", t.topic, path.display());
    }
    let names: Vec<&str> = series.iter().map(|s| s.name.as_str()).collect();
    let title = format!("{}: {}", t.topic, names.join(", "));
    let y_label = names.join(", ");
    let plot = crate::plot::LinePlot {
        title: &title,
        x_label: "time since the topic's first message (s)",
        y_label: &y_label,
        series,
    };
    plot.write_svg_output(out)?;
    println!("{} -> {}", title, out.display());
    Ok(())
}

fn recover_cmd(input: &Path, out: &Path, json: bool) -> Result<()> {
    check_out(input, out)?;
    if out.symlink_metadata().is_ok() {
        bail!("-o {} exists: choose another output file (recover never overwrites a file)", out.display());
    }
    let before = crate::outputs::write_output(out, || Ok(recover(input, out)?))?;
    let after = read_log(out)?;
    if json {
        println!(
            "{}",
            serde_json::json!({
                "input": input.display().to_string(), "out": out.display().to_string(),
                "input_complete": before.end == LogEnd::Complete, "messages": after.message_count(),
                "indexed_chunks": after.indexed_chunks, "complete": after.end == LogEnd::Complete,
                "input_damaged": before.is_damaged(), "messages_lost": before.lost_messages(),
                "lost_metadata": before.lost_metadata,
                "config_lost": before.metadata_lost(cbrc_recorder::META_CONFIG),
                "dropped": before.damage.iter().map(damage_json).collect::<Vec<_>>(),
            })
        );
    } else {
        let how = match (&before.end, before.is_damaged()) {
            (LogEnd::Complete, false) => "was already complete".to_string(),
            (LogEnd::Complete, true) => "was complete but damaged".to_string(),
            (LogEnd::Unfinished { reason }, false) => format!("was unfinished ({reason})"),
            (LogEnd::Unfinished { reason }, true) => format!("was unfinished ({reason}) and damaged"),
        };
        println!(
            "{} {how}: {} rewritten to {} ({})",
            input.display(),
            cbrc_model::num::count(after.message_count(), "message"),
            out.display(),
            cbrc_model::num::count(after.indexed_chunks, "indexed chunk")
        );
        if before.is_damaged() {
            for line in damage_lines(&before) {
                println!("  {}", line.replacen("DAMAGED: ", "dropped: ", 1));
            }
        }
        if let Some(line) = lost_metadata_line(&before) {
            println!("  {line}");
        }
    }
    Ok(())
}
