//! `cbrc sim`: runs a commanded trajectory on the plant simulator (`cbrc_model::plant`) and
//! reports swing, tensions, slack and lost steps.
//!
//! Input: a trajectory CSV (header with `t` in s and `alpha_x`, `alpha_y` in rad; other
//! columns ignored; see `cbrc_model::plant::trajectory`) or `--from X,Y --to X,Y` (metres,
//! crane frame) for the naive jerk-limited move (limits from the configuration's
//! `naive_move_limits`, overridden by `--v-max/--a-max/--j-max` in drum rad/s, rad/s², rad/s³).
//! The motion is followed by an observation window (`--observe-s`, default 5 s) in which the
//! residual swing is measured (`cbrc_model::plant::residual_swing_m`, the one definition).
//!
//! Output: `--json` prints exactly one JSON object on stdout:
//! `{"duration_s", "max_swing_rad", "residual_swing_m", "min_tension_n", "max_tension_n",
//! "slack_events", "steps_lost": {"x", "y"}, "realtime_factor"}`; `duration_s` is the commanded
//! motion's duration (s), `steps_lost` are signed motor steps (positive: rotor behind), and
//! `realtime_factor` is simulated seconds per wall second of this run (trace recording
//! included). Without `--json`, a short human summary. `--trace FILE.csv` writes one row per
//! control period (columns in `RunOutput::trace_csv`); `--plot FILE.svg` draws the swing
//! (rad) and the six tensions (N) against time (s).

use anyhow::{bail, Context, Result};
use cbrc_model::hmcm::ArcModel;
use cbrc_model::plant::{
    naive_move, run_trajectory, Axis, Body, CableId, Push, RunOptions, RunOutput, Trajectory, RESIDUAL_WINDOW_S,
};
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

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
    Ok(Push { body, start_s: v[0], duration_s: v[1], force_n: [v[2], v[3], v[4]] })
}

/// Arguments of `cbrc sim`.
#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// Trajectory CSV: header with t (s), alpha_x and alpha_y (drum angles, rad); other columns ignored.
    #[arg(value_name = "TRAJECTORY.csv", conflicts_with_all = ["from", "to"], required_unless_present = "from")]
    pub trajectory: Option<PathBuf>,
    /// Start of a naive (unshaped) jerk-limited move: X,Y in metres (crane frame).
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, requires = "to", allow_hyphen_values = true)]
    pub from: Option<Xy>,
    /// End of the naive move: X,Y in metres.
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, requires = "from", allow_hyphen_values = true)]
    pub to: Option<Xy>,
    /// Naive move: largest drum speed (rad/s); default from the configuration.
    #[arg(long, value_name = "RAD_PER_S")]
    pub v_max: Option<f64>,
    /// Naive move: largest drum acceleration (rad/s²); default from the configuration.
    #[arg(long, value_name = "RAD_PER_S2")]
    pub a_max: Option<f64>,
    /// Naive move: largest drum jerk (rad/s³); default from the configuration.
    #[arg(long, value_name = "RAD_PER_S3")]
    pub j_max: Option<f64>,
    /// Control rate (Hz): step targets are given this often.
    #[arg(long, value_name = "HZ", default_value_t = 1000.0)]
    pub control_rate_hz: f64,
    /// Observation after the motion (s); the residual swing uses its first 5 s.
    #[arg(long, value_name = "S", default_value_t = RESIDUAL_WINDOW_S)]
    pub observe_s: f64,
    /// Seed of the load cells' noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A push on a body, repeatable: BODY,T,DURATION,FX,FY,FZ (load|frame, s, s, N, N, N).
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

/// Runs `cbrc sim` with the plant `params` (from the configuration).
pub fn run(args: &SimArgs, params: &cbrc_model::plant::PlantParams) -> Result<()> {
    params.validate()?;
    let rate = args.control_rate_hz;
    if !(rate.is_finite() && (10.0..=100_000.0).contains(&rate)) {
        bail!("--control-rate-hz {rate} is out of range (10 to 100000 Hz)");
    }
    let traj = match (&args.trajectory, args.from, args.to) {
        (Some(path), _, _) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
            Trajectory::from_csv(&text).map_err(|e| anyhow::anyhow!("trajectory {}: {e}", path.display()))?
        }
        (None, Some(from), Some(to)) => {
            let mut lim = params.naive_move_limits;
            lim.v_max_rad_s = args.v_max.unwrap_or(lim.v_max_rad_s);
            lim.a_max_rad_s2 = args.a_max.unwrap_or(lim.a_max_rad_s2);
            lim.j_max_rad_s3 = args.j_max.unwrap_or(lim.j_max_rad_s3);
            lim.validate("--v-max/--a-max/--j-max")?;
            let alpha = |p: Xy, what: &str| -> Result<[f64; 2]> {
                let mut a = [0.0; 2];
                for axis in Axis::BOTH {
                    let v = p.0[axis as usize];
                    let limit = params.position_limit_m;
                    if v.abs() > limit {
                        bail!("{what} {}: {} = {v} m is outside ±{limit} m", format_xy(p), axis.name());
                    }
                    a[axis as usize] = params.hmcm(axis).inverse_kinematics(v, ArcModel::Exact)?.v;
                }
                Ok(a)
            };
            naive_move(alpha(from, "--from")?, alpha(to, "--to")?, &lim, 1.0 / rate)?.0
        }
        _ => bail!("give a trajectory file, or both --from X,Y and --to X,Y"),
    };
    let opts = RunOptions {
        control_dt_s: 1.0 / rate,
        observe_s: args.observe_s,
        seed: args.seed,
        record_trace: args.trace.is_some() || args.plot.is_some(),
        pushes: args.pushes.clone(),
    };
    let started = Instant::now();
    let out = run_trajectory(params, &traj, &opts)?;
    let wall = started.elapsed().as_secs_f64();
    let m = &out.metrics;
    let realtime = m.simulated_s / wall.max(1e-9);
    if let Some(path) = &args.trace {
        std::fs::write(path, out.trace_csv()).with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(path) = &args.plot {
        write_plot(&out, path)?;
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
        println!("motion {:.3} s, then {:.1} s observed ({:.0}× real time)", m.duration_s, args.observe_s, realtime);
        println!(
            "swing: peak {:.4} rad ({:.2}°), residual {:.1} mm in the {RESIDUAL_WINDOW_S} s after the motion",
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
        for (what, path) in [("trace", &args.trace), ("plot", &args.plot)] {
            if let Some(p) = path {
                println!("{what}: {}", p.display());
            }
        }
    }
    Ok(())
}

fn format_xy(p: Xy) -> String {
    format!("{},{}", p.0[0], p.0[1])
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
    }
}
