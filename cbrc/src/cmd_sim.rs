//! `cbrc sim`: runs a commanded trajectory on the plant simulator (`cbrc_model::plant`) and
//! reports swing, tensions, slack and lost steps.
//!
//! Input: a trajectory CSV (header with `t` in s and `alpha_x`, `alpha_y` in rad; with
//! `dalpha_x, dalpha_y` (and `ddalpha_x, ddalpha_y`) interpolated by cubic (quintic) Hermite, as
//! `cbrc plan --trajectory-out` writes them, else linearly; other columns ignored; see
//! `cbrc_model::plant::trajectory`) or `--from X,Y --to X,Y` (metres,
//! crane frame) for the naive jerk-limited move (limits from the configuration's
//! `naive_move_limits`, overridden by `--v-max/--a-max/--j-max` in drum rad/s, rad/s², rad/s³).
//! The motion is followed by an observation window (`--observe-s`, default 5 s, in (0, 3600] s)
//! whose first 5 s (all of it when shorter; the text output names the window) give the residual
//! swing (`cbrc_model::plant::residual_swing_m`, the one definition). The motion (a file's first
//! to last knot, or the naive move) lasts at most [`MAX_SIMULATED_S`]; pushes last more than 0 s
//! and start before the run ends (motion + observation).
//!
//! Output: `--json` prints exactly one JSON object on stdout:
//! `{"duration_s", "max_swing_rad", "residual_swing_m", "min_tension_n", "max_tension_n",
//! "slack_events", "steps_lost": {"x", "y"}, "realtime_factor"}`; `duration_s` is the commanded
//! motion's duration (s), `steps_lost` are signed motor steps (positive: rotor behind), and
//! `realtime_factor` is simulated seconds per wall second of this run (trace recording
//! included). Without `--json`, a short human summary. `--trace FILE.csv` writes one row per
//! control period (columns in `RunOutput::trace_csv`); `--plot FILE.svg` draws the swing
//! (rad) and the six tensions (N) against time (s). Before the run their directories are
//! checked, and neither may be the trajectory file, the configuration file or the other
//! ([`crate::outputs::check_outputs`], shared by the commands that write files); a write that fails still leaves
//! the results printed (then exit 1) and no partial file it created ([`crate::outputs::write_output`]).

use crate::outputs::{check_outputs, write_output};
use anyhow::{anyhow, bail, Context, Result};
use cbrc_model::hmcm::ArcModel;
use cbrc_model::num::Num;
use cbrc_model::plant::{
    naive_move, run_trajectory, Axis, Body, CableId, NaiveMoveLimits, PlantError, Push, RunError, RunOptions,
    RunOutput, SCurve, Trajectory, RESIDUAL_WINDOW_S,
};
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Longest trajectory, observation window and push (s of simulated time): the run's one cap.
pub const MAX_SIMULATED_S: f64 = RunOptions::MAX_SIMULATED_S;

/// Largest push force per component (N), as the plant accepts.
const MAX_PUSH_FORCE_N: f64 = 1e4;

/// A point `X,Y` in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Xy(pub [f64; 2]);

fn parse_xy(s: &str) -> Result<Xy, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        return Err(format!("{s:?} is not X,Y (two numbers in metres separated by a comma)"));
    }
    let mut v = [0.0f64; 2];
    for (k, p) in parts.iter().enumerate() {
        v[k] = p.parse().map_err(|_| format!("{p:?} in {s:?} is not a number"))?;
        if !v[k].is_finite() {
            return Err(format!("{p:?} in {s:?} is not finite"));
        }
    }
    Ok(Xy(v))
}

fn parse_push(s: &str) -> Result<Push, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 6 {
        return Err(format!("{s:?} is not BODY,T,DURATION,FX,FY,FZ (body load or frame; s, s, N, N, N)"));
    }
    let body = match parts[0] {
        "load" => Body::Load,
        "frame" => Body::Frame,
        other => return Err(format!("body {other:?} in {s:?} is neither load nor frame")),
    };
    let mut v = [0.0f64; 5];
    for (k, p) in parts[1..].iter().enumerate() {
        v[k] = p.parse().map_err(|_| format!("{p:?} in {s:?} is not a number"))?;
    }
    let (start_s, duration_s) = (v[0], v[1]);
    if !(start_s.is_finite() && start_s >= 0.0) {
        return Err(format!(
            "start T = {} s in {s:?}: allowed 0 s or later (s since the start of the run)",
            Num(start_s)
        ));
    }
    if !(duration_s.is_finite() && duration_s > 0.0 && duration_s <= MAX_SIMULATED_S) {
        return Err(format!("duration {} s in {s:?}: allowed (0, {MAX_SIMULATED_S}] s", Num(duration_s)));
    }
    for f in &v[2..] {
        if !(f.is_finite() && f.abs() <= MAX_PUSH_FORCE_N) {
            return Err(format!(
                "force {} N in {s:?}: allowed [-{MAX_PUSH_FORCE_N}, {MAX_PUSH_FORCE_N}] N per component",
                Num(*f)
            ));
        }
    }
    Ok(Push { body, start_s, duration_s, force_n: [v[2], v[3], v[4]] })
}

fn format_push(p: &Push) -> String {
    let body = match p.body {
        Body::Load => "load",
        Body::Frame => "frame",
    };
    let f = p.force_n;
    format!("{body},{},{},{},{},{}", Num(p.start_s), Num(p.duration_s), Num(f[0]), Num(f[1]), Num(f[2]))
}

/// Arguments of `cbrc sim`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["trajectory", "from"])))]
pub struct SimArgs {
    /// Trajectory CSV: header with t (s), alpha_x and alpha_y (drum angles, rad); with dalpha_x, dalpha_y
    /// (rad/s) and ddalpha_x, ddalpha_y (rad/s²), as `cbrc plan --trajectory-out` writes them, interpolated
    /// by Hermite between rows, else linearly; other columns ignored. At most 3600 s long. Or give --from and --to instead.
    #[arg(value_name = "TRAJECTORY.csv", conflicts_with_all = ["from", "to"])]
    pub trajectory: Option<PathBuf>,
    /// Start of a naive (unshaped) jerk-limited move: X,Y in metres (crane frame), instead of a trajectory file.
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, requires = "to", allow_hyphen_values = true)]
    pub from: Option<Xy>,
    /// End of the naive move: X,Y in metres.
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, requires = "from", allow_hyphen_values = true)]
    pub to: Option<Xy>,
    /// Naive move (--from/--to): largest drum speed (rad/s); default from the configuration.
    #[arg(
        long,
        value_name = "RAD_PER_S",
        requires = "from",
        conflicts_with = "trajectory",
        allow_hyphen_values = true
    )]
    pub v_max: Option<f64>,
    /// Naive move (--from/--to): largest drum acceleration (rad/s²); default from the configuration.
    #[arg(
        long,
        value_name = "RAD_PER_S2",
        requires = "from",
        conflicts_with = "trajectory",
        allow_hyphen_values = true
    )]
    pub a_max: Option<f64>,
    /// Naive move (--from/--to): largest drum jerk (rad/s³); default from the configuration.
    #[arg(
        long,
        value_name = "RAD_PER_S3",
        requires = "from",
        conflicts_with = "trajectory",
        allow_hyphen_values = true
    )]
    pub j_max: Option<f64>,
    /// Control rate (Hz): step targets are given this often. Range 10 to 100000.
    #[arg(long, value_name = "HZ", default_value_t = 1000.0, allow_hyphen_values = true)]
    pub control_rate_hz: f64,
    /// Observation after the motion (s), in (0, 3600]; the residual swing is measured over its first 5 s
    /// (all of it when shorter).
    #[arg(long, value_name = "S", default_value_t = RESIDUAL_WINDOW_S, allow_hyphen_values = true)]
    pub observe_s: f64,
    /// Seed of the load cells' noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A push on a body, repeatable: BODY,T,DURATION,FX,FY,FZ (load|frame, s, s, N, N, N); T from the start
    /// of the run and before its end (motion + --observe-s), DURATION in (0, 3600] s.
    #[arg(long = "push", value_name = "BODY,T,DUR,FX,FY,FZ", value_parser = parse_push, allow_hyphen_values = true)]
    pub pushes: Vec<Push>,
    /// Print exactly one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write the full time series (one row per control period) to this CSV file.
    #[arg(long, value_name = "FILE.csv")]
    pub trace: Option<PathBuf>,
    /// Plot swing and tensions over time to this SVG file.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
}

/// A number of seconds as `{:.1}` when that is exact, else in full (so 5 reads 5.0, 0.25 reads 0.25).
fn format_s(v: f64) -> String {
    let one = format!("{v:.1}");
    if one.parse::<f64>() == Ok(v) {
        one
    } else {
        format!("{v}")
    }
}

/// The configured naive-move limits with `--v-max/--a-max/--j-max` applied, each option checked
/// against the range the plant accepts (one definition: `NaiveMoveLimits::validate`).
fn naive_limits(args: &SimArgs, params: &cbrc_model::plant::PlantParams) -> Result<NaiveMoveLimits> {
    let mut lim = params.naive_move_limits;
    type Set = fn(&mut NaiveMoveLimits, f64);
    let options: [(&str, &str, Option<f64>, Set); 3] = [
        ("--v-max", "speed (rad/s)", args.v_max, |l, v| l.v_max_rad_s = v),
        ("--a-max", "acceleration (rad/s²)", args.a_max, |l, v| l.a_max_rad_s2 = v),
        ("--j-max", "jerk (rad/s³)", args.j_max, |l, v| l.j_max_rad_s3 = v),
    ];
    for (opt, what, value, set) in options {
        let Some(v) = value else { continue };
        let mut probe = NaiveMoveLimits::default();
        set(&mut probe, v);
        match probe.validate("") {
            Ok(()) => set(&mut lim, v),
            Err(PlantError::InvalidParam { allowed, .. }) => {
                bail!("{opt} {}: the naive move's largest drum {what} must lie in {allowed}", Num(v))
            }
            Err(e) => bail!("{opt} {}: {e}", Num(v)),
        }
    }
    lim.validate("naive_move_limits")?;
    Ok(lim)
}

/// The naive move from `--from` to `--to`, refused when longer than [`MAX_SIMULATED_S`].
fn naive_trajectory(args: &SimArgs, params: &cbrc_model::plant::PlantParams, from: Xy, to: Xy) -> Result<Trajectory> {
    let lim = naive_limits(args, params)?;
    let alpha = |p: Xy, what: &str| -> Result<[f64; 2]> {
        let mut a = [0.0; 2];
        for axis in Axis::BOTH {
            let v = p.0[axis as usize];
            let limit = params.position_limit_m;
            if v.abs() > limit {
                bail!(
                    "{what} {}: {} = {} m is outside the simulator's span [-{}, {}] m (position_limit_m, \
                     the largest commanded position in each module frame); moves for the stack must also lie in \
                     the configuration's working range (modules.<x|y>.working_min_m / working_max_m, as cbrc plan checks)",
                    format_xy(p),
                    axis.name(),
                    Num(v),
                    Num(limit),
                    Num(limit)
                );
            }
            a[axis as usize] = params.hmcm(axis).inverse_kinematics(v, ArcModel::Exact)?.v;
        }
        Ok(a)
    };
    let (a, b) = (alpha(from, "--from")?, alpha(to, "--to")?);
    let mut dur: f64 = 0.0;
    for k in 0..2 {
        dur = dur.max(SCurve::new(a[k], b[k], &lim)?.duration_s());
    }
    if dur > MAX_SIMULATED_S {
        bail!(
            "--from {} --to {}: the naive move would last {dur:.0} s at {} rad/s, {} rad/s², {} rad/s³; allowed at \
             most {MAX_SIMULATED_S} s: raise --v-max/--a-max/--j-max",
            format_xy(from),
            format_xy(to),
            Num(lim.v_max_rad_s),
            Num(lim.a_max_rad_s2),
            Num(lim.j_max_rad_s3)
        );
    }
    Ok(naive_move(a, b, &lim, 1.0 / args.control_rate_hz)?.0)
}

/// The outputs given (`--trace`, `--plot`) with their options.
fn outputs(args: &SimArgs) -> Vec<(&'static str, &Path)> {
    [("--trace", &args.trace), ("--plot", &args.plot)]
        .into_iter()
        .filter_map(|(opt, p)| p.as_deref().map(|p| (opt, p)))
        .collect()
}

/// Runs `cbrc sim` with the plant `params` loaded from `config` (`None`: the embedded
/// prototype); no output may replace the trajectory file or `config`.
pub fn run(args: &SimArgs, params: &cbrc_model::plant::PlantParams, config: Option<&Path>) -> Result<()> {
    params.validate()?;
    let rate = args.control_rate_hz;
    if !(rate.is_finite() && (10.0..=100_000.0).contains(&rate)) {
        bail!("--control-rate-hz {} is out of range (10 to 100000 Hz)", Num(rate));
    }
    let observe = args.observe_s;
    if !(observe.is_finite() && observe > 0.0 && observe <= MAX_SIMULATED_S) {
        bail!(
            "--observe-s {}: allowed (0, {MAX_SIMULATED_S}] s (the observation after the motion, whose \
             first {RESIDUAL_WINDOW_S} s give the residual swing: it needs a window longer than 0 s)",
            Num(observe)
        );
    }
    let inputs: Vec<(&str, &Path)> =
        [("the trajectory file", args.trajectory.as_deref()), ("the --config file", config)]
            .into_iter()
            .filter_map(|(name, p)| p.map(|p| (name, p)))
            .collect();
    check_outputs(&outputs(args), &inputs)?;
    if let Some(p) = &args.plot {
        crate::outputs::check_svg_name("--plot", p)?;
    }
    let traj = match (&args.trajectory, args.from, args.to) {
        (Some(path), _, _) => {
            let text = crate::inputs::read_text(path, "trajectory", "a CSV file", crate::inputs::MAX_TRAJECTORY_BYTES)?;
            let traj = Trajectory::from_csv(&text).map_err(|e| anyhow!("trajectory {}: {e}", path.display()))?;
            let d = traj.duration_s();
            if d > MAX_SIMULATED_S {
                bail!(
                    "trajectory {}: lasts {} s (first to last knot); allowed at most {MAX_SIMULATED_S} s",
                    path.display(),
                    Num(d)
                );
            }
            traj
        }
        (None, Some(from), Some(to)) => naive_trajectory(args, params, from, to)?,
        _ => bail!("give a trajectory file, or both --from X,Y and --to X,Y"),
    };
    let run_end = traj.duration_s() + observe;
    for p in &args.pushes {
        if p.start_s >= run_end {
            bail!(
                "--push {}: starts at T = {} s, at or after the end of the run at {run_end:.3} s (motion {:.3} s + \
                 --observe-s {} s): allowed T from 0 s to before {run_end:.3} s",
                format_push(p),
                Num(p.start_s),
                traj.duration_s(),
                Num(observe),
            );
        }
    }
    let opts = RunOptions {
        control_dt_s: 1.0 / rate,
        observe_s: observe,
        seed: args.seed,
        record_trace: args.trace.is_some() || args.plot.is_some(),
        pushes: args.pushes.clone(),
    };
    let started = Instant::now();
    let out = run_trajectory(params, &traj, &opts).map_err(|e| match (&e, &args.trajectory) {
        (RunError::Trajectory(_), Some(path)) => anyhow!("trajectory {}: {e}", path.display()),
        _ => anyhow::Error::new(e),
    })?;
    let wall = started.elapsed().as_secs_f64();
    // Said once the trajectory has run (a refused one gets its one error line only).
    if let Some(path) = &args.trajectory {
        for w in trajectory_warnings(&traj, params) {
            eprintln!("warning: trajectory {}: {w}", path.display());
        }
    }
    let m = &out.metrics;
    let realtime = m.simulated_s / wall.max(1e-9);
    // Write the files, then print the results whatever happened to them, then report a failure.
    let mut written = Vec::new();
    let mut failure = None;
    if let Some(path) = &args.trace {
        let write =
            || std::fs::write(path, out.trace_csv()).with_context(|| format!("cannot write {}", path.display()));
        match write_output(path, write) {
            Ok(()) => written.push(("trace", path)),
            Err(e) => failure = Some(e.context("--trace not written (the results are printed on stdout)")),
        }
    }
    if let Some(path) = &args.plot {
        match write_output(path, || write_plot(&out, path)) {
            Ok(()) => written.push(("plot", path)),
            Err(e) => failure = failure.or(Some(e.context("--plot not written (the results are printed on stdout)"))),
        }
    }
    if args.json {
        let v = serde_json::json!({
            "duration_s": m.duration_s,
            "max_swing_rad": m.max_swing_rad,
            "residual_swing_m": m.residual_swing_m,
            "min_tension_n": m.min_tension_n,
            "max_tension_n": m.max_tension_n,
            "slack_events": m.slack_events,
            "steps_lost": {"x": m.steps_lost[0], "y": m.steps_lost[1]},
            "realtime_factor": realtime,
        });
        println!("{v}");
    } else {
        println!("motion {:.3} s, then {} s observed ({:.0}× real time)", m.duration_s, format_s(observe), realtime);
        // The window `run_trajectory` measures in: the first RESIDUAL_WINDOW_S of the observation.
        let window = observe.min(RESIDUAL_WINDOW_S);
        println!(
            "swing: peak {:.4} rad ({:.2}°), residual {:.1} mm in the {window} s after the motion",
            m.max_swing_rad,
            m.max_swing_rad.to_degrees(),
            1000.0 * m.residual_swing_m
        );
        println!(
            "tension: {:.3} to {:.3} N, {} slack event{}",
            m.min_tension_n,
            m.max_tension_n,
            m.slack_events,
            if m.slack_events == 1 { "" } else { "s" }
        );
        println!("steps lost: x {}, y {}", m.steps_lost[0], m.steps_lost[1]);
        for (what, p) in &written {
            println!("{what}: {}", p.display());
        }
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// Knot intervals longer than this are too coarse for a faithful replay (s): `cbrc plan --dt`
/// up to it gives the plan's own residual swing back on the plant (the tester's 1 s CSV: 15.4 mm
/// against the plan's 0.17 mm).
const COARSE_KNOTS_S: f64 = 0.05;

/// What a trajectory file asks that the simulated crane will not do as written: drum speeds
/// above the configured limit (the motors lose steps), knots too far apart.
fn trajectory_warnings(traj: &Trajectory, params: &cbrc_model::plant::PlantParams) -> Vec<String> {
    let (peak, longest) = traj.peak_chord_rates();
    let limit = params.naive_move_limits.v_max_rad_s;
    let mut out = Vec::new();
    for (axis, p) in ["x", "y"].into_iter().zip(peak) {
        if p > limit * 1.001 {
            out.push(format!(
                "drum speed up to {} rad/s on axis {axis}, above the configured limit {} rad/s ([axes] \
                 dalpha_max_rad_s): the simulated motors may not follow it",
                Num(p),
                Num(limit)
            ));
        }
    }
    if longest > COARSE_KNOTS_S {
        out.push(format!(
            "knots up to {} s apart: the simulator interpolates between them, which is not the motion a \
             plan at a fine step describes (cbrc plan --dt {COARSE_KNOTS_S} or less replays faithfully)",
            Num(longest)
        ));
    }
    out
}

fn format_xy(p: Xy) -> String {
    format!("{},{}", Num(p.0[0]), Num(p.0[1]))
}

/// Value range of `ys` with a margin, never empty.
fn range(ys: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for y in ys.filter(|y| y.is_finite()) {
        lo = lo.min(y);
        hi = hi.max(y);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi - lo < 1e-12 { 0.5 + 0.05 * hi.abs() } else { 0.05 * (hi - lo) };
    (lo - pad, hi + pad)
}

/// Two panels, swing (rad) over tensions (N), against time (s), with the motion's end marked.
fn write_plot(out: &RunOutput, path: &Path) -> Result<()> {
    let sys = |e: String| std::io::Error::other(format!("cannot plot {}: {e}", path.display()));
    draw(out, path).map_err(sys)?;
    std::fs::metadata(path).with_context(|| format!("plot {} was not written", path.display()))?;
    Ok(())
}

/// One panel of the plot: area, title, y-axis label, named curves.
type Panel<'a, 'b> =
    (&'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>, &'a str, &'a str, Vec<(String, &'a Vec<f64>)>);

fn draw(out: &RunOutput, path: &Path) -> Result<(), String> {
    let root = SVGBackend::new(path, (1000, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (top, bottom) = root.split_vertically(360);
    let t: Vec<f64> = out.trace.iter().map(|r| r.t_s).collect();
    let t_end = t.last().copied().unwrap_or(1.0).max(1e-3);
    let motion_end = out.metrics.duration_s;
    let swing: [(&str, Vec<f64>); 2] = [
        ("load swing φ (about HMCM 3's pulley line)", out.trace.iter().map(|r| r.truth.load_swing_rad).collect()),
        ("frame swing ψ (about HMCM 1/2's pulley line)", out.trace.iter().map(|r| r.truth.frame_swing_rad).collect()),
    ];
    let tensions: Vec<(String, Vec<f64>)> = CableId::ALL
        .iter()
        .map(|c| (c.to_string(), out.trace.iter().map(|r| r.truth.tensions_n[c.index()]).collect()))
        .collect();
    let panels: [Panel; 2] = [
        (&top, "Swing", "swing angle (rad)", swing.iter().map(|(n, v)| (n.to_string(), v)).collect()),
        (&bottom, "Cable tensions", "tension (N)", tensions.iter().map(|(n, v)| (n.clone(), v)).collect()),
    ];
    for (area, title, y_label, series) in panels {
        let (y0, y1) = range(series.iter().flat_map(|(_, v)| v.iter().copied()));
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(0.0..t_end, y0..y1)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(y_label)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, (name, v)) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            // At most about 4000 points a curve.
            let stride = (v.len() / 4000).max(1);
            let pts = t.iter().zip(v.iter()).step_by(stride).map(|(&a, &b)| (a, b));
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(1)))
                .map_err(|e| e.to_string())?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(motion_end, y0), (motion_end, y1)],
                BLACK.mix(0.5).stroke_width(1),
            )))
            .map_err(|e| e.to_string())?
            .label("end of commanded motion")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.5)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_points_and_pushes() {
        assert_eq!(parse_xy("0.1,-0.2").unwrap(), Xy([0.1, -0.2]));
        assert!(parse_xy("0.1").is_err());
        assert!(parse_xy("a,1").is_err());
        assert!(parse_xy("inf,1").is_err());
        let p = parse_push("frame, 1.5, 0.1, 2, 0, -1").unwrap();
        assert_eq!(p.body, Body::Frame);
        assert_eq!(p.force_n, [2.0, 0.0, -1.0]);
        assert!(parse_push("cart,1,1,0,0,0").is_err());
        assert!(parse_push("load,1,1,0,0").is_err());
        assert!(parse_push("load,1,0,1,0,0").unwrap_err().contains("(0, 3600] s"));
        assert!(parse_push("load,-1,1,1,0,0").unwrap_err().contains("0 s or later"));
        assert!(parse_push("load,1,1,1e5,0,0").unwrap_err().contains("[-10000, 10000] N"));
        assert_eq!(format_push(&p), "frame,1.5,0.1,2,0,-1");
        assert_eq!((format_s(5.0), format_s(0.25), format_s(3600.0)), ("5.0".into(), "0.25".into(), "3600.0".into()));
    }
}
