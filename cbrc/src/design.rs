//! `cbrc design`: the paper's analyses as commands, for the prototype or a user's
//! own geometry (`--config`). Each prints one JSON object with `--json`, a short
//! human summary otherwise, and draws a plot with `--plot FILE.svg` where a picture helps.

use crate::plot::{LinePlot, Series};
use anyhow::{bail, Context, Result};
use cbrc_model::config::{Axis, CraneConfig};
use cbrc_model::drum_export::{helix_centreline, to_csv, to_dxf, to_svg};
use cbrc_model::elastic::{accuracy_errors_m_per_n, compensated_alpha, stretched_position, ElasticError};
use cbrc_model::hmcm::{ArcModel, Hmcm};
use cbrc_model::jet::Jet;
use cbrc_model::num::Num;
use cbrc_model::statics::{critical_depth_ratio, max_t1, normalized_tensions};
use cbrc_model::vrd::{feasible_range, round_trip, synthesize, DrumGeometry};
use clap::{Args, Subcommand, ValueEnum};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// The design subcommands.
#[derive(Debug, Subcommand)]
pub enum DesignCommand {
    /// Inverse kinematics: the drum angle that puts the load at --x (eq. 15–17).
    Ik(IkArgs),
    /// Forward kinematics: the load position for drum angle --alpha.
    Fk(FkArgs),
    /// Static tensions over the span, normalized as the paper's Fig. 7.
    Tension(TensionArgs),
    /// Maximum of T1 and where it lies, against d (the paper's Fig. 8).
    TensionSweep(TensionSweepArgs),
    /// Synthesize the VRD profile and export the drum's helical centreline. "turns" are the
    /// drum's rotation over the working range, (alpha_max - alpha_min) / 2 pi; the exported
    /// helix advances one groove pitch per turn of the centreline's polar angle, which sweeps a
    /// little more (7.40 against 7.39 turns on the prototype's x drum: the tangent point moves
    /// round the drum as the radius changes).
    Vrd(VrdArgs),
    /// Accuracy errors from cable stretch (Fig. 10), with and without compensation.
    Errors(ErrorsArgs),
    /// Where one motor step cannot slacken a cable: static tension, one step's ripple and the
    /// margin over tension_min_n along each axis, and the planner's taut box.
    Taut(TautArgs),
    /// Step rates that pump the cables' modes: at one position, each motor of the simulated
    /// crane stepping steadily at a sweep of rates, and the lowest cable tension at each.
    Resonance(ResonanceArgs),
    /// Which estimator states a load-cell placement can observe (DESIGN.md §3.8): the
    /// Cramér–Rao σ of each state from the filter's linearized model at rest at the centre, at
    /// rest off-centre and moving, against the accuracy the stack needs.
    Observability(ObservabilityArgs),
}

/// Options every design command takes.
#[derive(Debug, Args)]
pub struct CommonArgs {
    /// Crane configuration (TOML); default: the paper's prototype, embedded.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// A crane axis on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum AxisArg {
    /// HMCM 3: the load along x.
    X,
    /// HMCMs 1 and 2: the frame along y.
    Y,
}

impl From<AxisArg> for Axis {
    fn from(a: AxisArg) -> Axis {
        match a {
            AxisArg::X => Axis::X,
            AxisArg::Y => Axis::Y,
        }
    }
}

/// Arguments of `design ik`.
#[derive(Debug, Args)]
pub struct IkArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Axis (module) to compute.
    #[arg(long, value_enum, default_value = "x")]
    axis: AxisArg,
    /// Load position in the module frame (m, origin at the shaft, within ±c_d).
    #[arg(long, allow_negative_numbers = true)]
    x: f64,
}

/// Arguments of `design fk`.
#[derive(Debug, Args)]
pub struct FkArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Axis (module) to compute.
    #[arg(long, value_enum, default_value = "x")]
    axis: AxisArg,
    /// Drum angle (rad, 0 with the load under the right pulley P_b2).
    #[arg(long, allow_negative_numbers = true)]
    alpha: f64,
}

/// Arguments of `design tension`.
#[derive(Debug, Args)]
pub struct TensionArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Depth ratio d = d_L / (2 c_d), > 0; default: from the configuration's y module.
    #[arg(long, allow_negative_numbers = true)]
    d: Option<f64>,
    /// Number of points along the span (2 to 1000000).
    #[arg(long, default_value_t = 101)]
    points: usize,
    /// Write a plot of T1/mg and T2/mg over s to this SVG file.
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
}

/// Arguments of `design taut`.
#[derive(Debug, Args)]
pub struct TautArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Positions along each axis' working range, the other axis at its centre (2 to 10000).
    #[arg(long, default_value_t = 15)]
    points: usize,
    /// Also step each motor of the simulated crane once each way from rest at every position
    /// (2.5 s of simulation each) and report the lowest tension any cable reached: the ripple
    /// model checked against the plant.
    #[arg(long)]
    plant: bool,
    /// Write a plot of each axis' lowest tension after one step (model, and plant with
    /// --plant) against the position, with tension_min_n, to this SVG file.
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
}

/// Arguments of `design resonance`.
#[derive(Debug, Args)]
pub struct ResonanceArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Load position along x (m, crane frame, within the working range).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    x: f64,
    /// Frame position along y (m, crane frame, within the working range).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    y: f64,
    /// Highest step rate of the sweep (motor steps per second, up to 2000).
    #[arg(long, default_value_t = 120.0)]
    max_rate: f64,
    /// Spacing of the sweep's rates (motor steps per second, > 0; at most 5000 rates).
    #[arg(long, default_value_t = 1.0)]
    rate_step: f64,
    /// Write a plot of each motor's lowest tension against its step rate, with tension_min_n,
    /// to this SVG file.
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
}

/// Arguments of `design tension-sweep`.
#[derive(Debug, Args)]
pub struct TensionSweepArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Smallest depth ratio d (> 0).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.05)]
    d_min: f64,
    /// Largest depth ratio d (> d-min).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1.0)]
    d_max: f64,
    /// Number of d values (2 to 100000).
    #[arg(long, default_value_t = 96)]
    steps: usize,
    /// Write a plot of the maximum and its position against d to this SVG file.
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
}

/// Arguments of `design vrd`.
#[derive(Debug, Args)]
pub struct VrdArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Axis (module) whose drum to synthesize.
    #[arg(long, value_enum, default_value = "x")]
    axis: AxisArg,
    /// Include the cable arcs on the idle pulleys in g(α) (default: neglected, as the paper).
    #[arg(long)]
    exact_arcs: bool,
    /// Number of profile points (100 to 1000000).
    #[arg(long, default_value_t = 4000)]
    points: usize,
    /// Output file: .csv (3-D centreline), .dxf (3-D polyline) or .svg (planar profile).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
}

/// Arguments of `design errors`.
#[derive(Debug, Args)]
pub struct ErrorsArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Axis (module) to compute.
    #[arg(long, value_enum, default_value = "x")]
    axis: AxisArg,
    /// Number of points along the span, s from 0.05 to 0.95 (2 to 100000).
    #[arg(long, default_value_t = 91)]
    points: usize,
    /// Write a plot of Λx and Λy over s to this SVG file.
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
}

/// Arguments of `design observability`.
#[derive(Debug, Args)]
pub struct ObservabilityArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// A cable with a load cell, `hmcm<1..3>.cable<1..2>`; repeat for more cells (at most
    /// 2, as the estimator takes). Default: the configuration's `[[load_cells]]`.
    #[arg(long = "cable", value_name = "CABLE")]
    cables: Vec<String>,
    /// Report the crane with no load cell at all (the step counts alone) instead.
    #[arg(long, conflicts_with = "cables")]
    no_cells: bool,
    /// Seconds of data at each operating point, in [0.1, 60].
    #[arg(long, default_value_t = 10.0)]
    horizon_s: f64,
}

/// Runs one design command.
pub fn run(cmd: DesignCommand) -> Result<()> {
    match cmd {
        DesignCommand::Ik(a) => ik(&a),
        DesignCommand::Fk(a) => fk(&a),
        DesignCommand::Tension(a) => tension(&a),
        DesignCommand::TensionSweep(a) => tension_sweep(&a),
        DesignCommand::Vrd(a) => vrd(&a),
        DesignCommand::Errors(a) => errors(&a),
        DesignCommand::Taut(a) => taut(&a),
        DesignCommand::Resonance(a) => resonance(&a),
        DesignCommand::Observability(a) => observability(&a),
    }
}

/// Loads the configuration named on the command line, or the embedded prototype
/// (see [`crate::config_file::load`]).
pub fn load_config(path: Option<&Path>) -> Result<CraneConfig> {
    crate::config_file::load(path)
}

/// The configuration of a design command that writes `opt out`, after checking that output:
/// its directory, not the `--config` file ([`crate::outputs`]), and a `.svg` name when `svg`.
fn load_config_writing(common: &CommonArgs, opt: &str, out: Option<&Path>, svg: bool) -> Result<CraneConfig> {
    if let Some(out) = out {
        let inputs: Vec<(&str, &Path)> =
            common.config.as_deref().map(|c| ("the --config file", c)).into_iter().collect();
        crate::outputs::check_outputs(&[(opt, out)], &inputs)?;
        if svg {
            crate::outputs::check_svg_name(opt, out)?;
        }
    }
    load_config(common.config.as_deref())
}

/// `v` with 4 decimals, or in exponent form when that would print more than a few digits or
/// none at all (`--d 1e300` printed 300 digits).
fn fixed_or_exp(v: f64) -> String {
    if v == 0.0 || (1e-3..1e6).contains(&v.abs()) {
        format!("{v:.4}")
    } else {
        format!("{v:.4e}")
    }
}

/// Prints `value` as one JSON object, or the human text.
fn emit(json_out: bool, value: Value, human: impl FnOnce() -> String) {
    if json_out {
        println!("{value}");
    } else {
        println!("{}", human());
    }
}

/// The mass each module of an axis carries (kg): HMCM 3 the load; HMCMs 1 and 2
/// half of the frame and load each.
pub fn module_load_kg(cfg: &CraneConfig, axis: Axis) -> f64 {
    match axis {
        Axis::X => cfg.load.mass_kg,
        Axis::Y => 0.5 * (cfg.load.mass_kg + cfg.frame.mass_kg),
    }
}

fn geometry(cfg: &CraneConfig, axis: Axis) -> Result<Hmcm> {
    let g = cfg.modules.get(axis).hmcm();
    g.validate()?;
    Ok(g)
}

fn ik(a: &IkArgs) -> Result<()> {
    let cfg = load_config(a.common.config.as_deref())?;
    let axis: Axis = a.axis.into();
    let g = geometry(&cfg, axis)?;
    let alpha = g.inverse_kinematics(a.x, ArcModel::Exact)?;
    let x = g.forward_kinematics(alpha.v, ArcModel::Exact)?;
    let m = cfg.modules.get(axis);
    let in_working = (m.working_min_m..=m.working_max_m).contains(&a.x);
    let steps = alpha.v / cfg.axes.get(axis).drum_rad_per_step();
    emit(
        a.common.json,
        json!({
            "axis": axis.name(), "x_m": a.x, "s": g.normalized_s(a.x),
            "alpha_rad": alpha.v, "l_l_m": g.c_d_m - a.x,
            "dx_dalpha_m_per_rad": x.d1, "d2x_dalpha2_m_per_rad2": x.d2,
            "motor_steps": steps, "in_working_range": in_working,
        }),
        || {
            format!(
                "axis {}: x = {:.6} m (s = {:.4}{}) -> alpha = {:.6} rad ({:.1} motor steps), l_L = {:.6} m, dx/dalpha = {:.6e} m/rad",
                axis.name(), a.x, g.normalized_s(a.x), if in_working { "" } else { ", outside the working range" },
                alpha.v, steps, g.c_d_m - a.x, x.d1
            )
        },
    );
    Ok(())
}

fn fk(a: &FkArgs) -> Result<()> {
    let cfg = load_config(a.common.config.as_deref())?;
    let axis: Axis = a.axis.into();
    let g = geometry(&cfg, axis)?;
    let x = g.forward_kinematics(a.alpha, ArcModel::Exact)?;
    // As `design ik` says of a position: whether the angle's position is inside the configured
    // working range.
    let m = cfg.modules.get(axis);
    let in_working = (m.working_min_m..=m.working_max_m).contains(&x.v);
    emit(
        a.common.json,
        json!({
            "axis": axis.name(), "alpha_rad": a.alpha, "x_m": x.v, "s": g.normalized_s(x.v),
            "l_l_m": g.c_d_m - x.v, "dx_dalpha_m_per_rad": x.d1, "d2x_dalpha2_m_per_rad2": x.d2,
            "in_working_range": in_working,
        }),
        || {
            format!(
                "axis {}: alpha = {:.6} rad -> x = {:.6} m (s = {:.4}{}), dx/dalpha = {:.6e} m/rad",
                axis.name(),
                a.alpha,
                x.v,
                g.normalized_s(x.v),
                if in_working { "" } else { ", outside the working range" },
                x.d1
            )
        },
    );
    Ok(())
}

fn check_count(name: &str, n: usize, lo: usize, hi: usize) -> Result<()> {
    if n < lo || n > hi {
        bail!("--{name} = {n} is out of range: allowed {lo} to {hi}");
    }
    Ok(())
}

fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    (0..n).map(|i| if i + 1 == n { b } else { a + (b - a) * i as f64 / (n - 1) as f64 }).collect()
}

fn tension(a: &TensionArgs) -> Result<()> {
    let cfg = load_config_writing(&a.common, "--plot", a.plot.as_deref(), true)?;
    check_count("points", a.points, 2, 1_000_000)?;
    let d = match a.d {
        Some(d) => d,
        None => {
            let m = &cfg.modules.y;
            m.d_l_m / (2.0 * m.c_d_m)
        }
    };
    if !(d.is_finite() && d > 0.0) {
        bail!("--d = {} is out of range: d = d_L / (2 c_d) must be > 0", Num(d));
    }
    let s = linspace(0.0, 1.0, a.points);
    let (mut t1, mut t2) = (Vec::with_capacity(s.len()), Vec::with_capacity(s.len()));
    for &si in &s {
        let (a1, a2) = normalized_tensions(si, d)?;
        t1.push(a1);
        t2.push(a2);
    }
    let failure = a.plot.as_ref().and_then(|p| {
        LinePlot {
            title: &format!("Static cable tensions over the span, d = {d:.3} (paper Fig. 7)"),
            x_label: "s = (x + c_d) / (2 c_d)  [-]",
            y_label: "tension / (m g)  [-]",
            series: vec![
                Series {
                    name: "T1 / mg (cable 1, VRD)".into(),
                    points: s.iter().copied().zip(t1.iter().copied()).collect(),
                },
                Series {
                    name: "T2 / mg (cable 2, CRD)".into(),
                    points: s.iter().copied().zip(t2.iter().copied()).collect(),
                },
            ],
        }
        .write_svg_output(p)
        .err()
        .map(|e| crate::outputs::not_written("--plot", e))
    });
    let (mx, smx) = max_t1(d, 2000)?;
    emit(a.common.json, json!({ "d": d, "s": s, "t1": t1, "t2": t2 }), || {
        format!(
            "d = {}: T1/mg from {:.4} (s = 0) to {:.4} (s = 1), maximum {mx:.4} at s = {smx:.4}; mid-span {:.4}",
            fixed_or_exp(d),
            t1[0],
            t1[t1.len() - 1],
            normalized_tensions(0.5, d).map(|t| t.0).unwrap_or(f64::NAN)
        )
    });
    failure.map_or(Ok(()), Err)
}

fn tension_sweep(a: &TensionSweepArgs) -> Result<()> {
    let _cfg = load_config_writing(&a.common, "--plot", a.plot.as_deref(), true)?;
    check_count("steps", a.steps, 2, 100_000)?;
    if !(a.d_min.is_finite() && a.d_min > 0.0) {
        bail!("--d-min = {} is out of range: must be > 0", Num(a.d_min));
    }
    if !(a.d_max.is_finite() && a.d_max > a.d_min) {
        bail!("--d-max = {} is out of range: must be greater than --d-min = {}", Num(a.d_max), Num(a.d_min));
    }
    let ds = linspace(a.d_min, a.d_max, a.steps);
    let mut t1_max = Vec::with_capacity(ds.len());
    let mut s_at = Vec::with_capacity(ds.len());
    for &d in &ds {
        let (m, s) = max_t1(d, 2000)?;
        t1_max.push(m);
        s_at.push(s);
    }
    // Where the maximum's position jumps to the span end.
    let jump = ds.iter().zip(&s_at).find(|(_, &s)| s == 0.0).map(|(&d, _)| d);
    let failure = a.plot.as_ref().and_then(|p| {
        LinePlot {
            title: "Maximum of T1 over the span, and its position (paper Fig. 8)",
            x_label: "d = d_L / (2 c_d)  [-]",
            y_label: "T1max / (m g) and s at the maximum  [-]",
            series: vec![
                Series { name: "T1max / mg".into(), points: ds.iter().copied().zip(t1_max.iter().copied()).collect() },
                Series {
                    name: "s at the maximum".into(),
                    points: ds.iter().copied().zip(s_at.iter().copied()).collect(),
                },
            ],
        }
        .write_svg_output(p)
        .err()
        .map(|e| crate::outputs::not_written("--plot", e))
    });
    let d_star = critical_depth_ratio();
    emit(
        a.common.json,
        json!({ "d": ds, "t1_max": t1_max, "s_at_max": s_at, "jump_d_on_grid": jump, "jump_d": d_star }),
        || {
            let mut out = String::from("       d   T1max/mg   s at max\n");
            for i in 0..ds.len() {
                out.push_str(&format!("{:8.4} {:10.5} {:10.5}\n", ds[i], t1_max[i], s_at[i]));
            }
            match jump {
                Some(d) => out.push_str(&format!(
                    "on this grid the maximum is at the span end (s = 0, T1 = mg) from d = {d:.4} on; "
                )),
                None => out.push_str("on this grid the maximum stays inside the span; "),
            }
            out.push_str(&format!("the jump lies at d = {d_star:.5}"));
            if !(a.d_min..=a.d_max).contains(&d_star) {
                out.push_str(&format!(" (outside the swept range [{}, {}])", Num(a.d_min), Num(a.d_max)));
            }
            out
        },
    );
    failure.map_or(Ok(()), Err)
}

/// The output formats of `design vrd`, by file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum DrumFormat {
    Csv,
    Dxf,
    Svg,
}

fn drum_format(path: &Path) -> Result<DrumFormat> {
    match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("csv") => Ok(DrumFormat::Csv),
        Some("dxf") => Ok(DrumFormat::Dxf),
        Some("svg") => Ok(DrumFormat::Svg),
        _ => bail!("--out {}: unknown extension; allowed .csv, .dxf or .svg", path.display()),
    }
}

/// The wound-cable law of a module as the closure VRD synthesis takes; outside the
/// span it returns NaN, which synthesis reports as infeasible.
fn wound_cable_law(g: Hmcm, arcs: ArcModel) -> impl Fn(f64) -> Jet {
    move |alpha| g.wound_cable(alpha, arcs).unwrap_or(Jet { v: f64::NAN, d1: f64::NAN, d2: f64::NAN })
}

fn vrd(a: &VrdArgs) -> Result<()> {
    let format = drum_format(&a.out)?;
    let cfg = load_config_writing(&a.common, "--out", Some(&a.out), false)?;
    check_count("points", a.points, 100, 1_000_000)?;
    let axis: Axis = a.axis.into();
    let m = cfg.modules.get(axis);
    let g = geometry(&cfg, axis)?;
    let arcs = if a.exact_arcs { ArcModel::Exact } else { ArcModel::Neglected };
    let drum = DrumGeometry {
        c_d_m: g.c_d_m,
        pulley_radius_m: g.pulley_radius_m,
        cable_half_thickness_m: 0.5 * m.cable_diameter_m,
    };
    let law = wound_cable_law(g, arcs);
    // The working range: α grows towards −x, so the working maximum gives the smallest angle.
    let alpha_start = g.inverse_kinematics(m.working_max_m, arcs)?.v;
    let alpha_end = g.inverse_kinematics(m.working_min_m, arcs)?.v;
    let feasible = feasible_range(&drum, &law, 0.0, g.alpha_max_rad(arcs), 20_000)?;
    let covering = feasible.containing(alpha_start, alpha_end);
    let profile = synthesize(&drum, &law, alpha_start, alpha_end, a.points)
        .with_context(|| format!("the VRD of axis {} cannot be built over its working range", axis.name()))?;
    let rt = round_trip(&drum, &law, alpha_start, alpha_end, a.points)?;
    let (r_min, r_max) = profile.radius_range_m();
    let (h_min, h_max) = profile.lever_arm_range_m();
    // How far apart the two wound-cable laws are over the working range, at equal drum angle.
    let other = if a.exact_arcs { ArcModel::Neglected } else { ArcModel::Exact };
    let mut arcs_diff_m: f64 = 0.0;
    for i in 0..=400 {
        let alpha = alpha_start + (alpha_end - alpha_start) * i as f64 / 400.0;
        let d = (g.wound_cable(alpha, arcs)?.v - g.wound_cable(alpha, other)?.v).abs();
        arcs_diff_m = arcs_diff_m.max(d);
    }
    let text = match format {
        DrumFormat::Csv => to_csv(&helix_centreline(&profile, m.groove_pitch_m)?)?,
        DrumFormat::Dxf => to_dxf(&helix_centreline(&profile, m.groove_pitch_m)?)?,
        DrumFormat::Svg => to_svg(&profile, 900)?,
    };
    // Write the file, then print the results whatever happened to it, then report a failure.
    let failure = crate::outputs::write_output(&a.out, || {
        std::fs::write(&a.out, text).with_context(|| format!("cannot write {}", a.out.display()))
    })
    .err()
    .map(|e| crate::outputs::not_written("--out", e));
    let turns = (alpha_end - alpha_start) / std::f64::consts::TAU;
    let (f_lo, f_hi) = covering.or(feasible.largest()).unwrap_or((f64::NAN, f64::NAN));
    emit(
        a.common.json,
        json!({
            "axis": axis.name(), "arcs": if a.exact_arcs { "exact" } else { "neglected" },
            "alpha_min_rad": alpha_start, "alpha_max_rad": alpha_end, "turns": turns,
            "radius_min_m": r_min, "radius_max_m": r_max,
            "lever_arm_min_m": h_min, "lever_arm_max_m": h_max,
            "feasible": covering.is_some(),
            "feasible_alpha_min_rad": f_lo, "feasible_alpha_max_rad": f_hi,
            "round_trip_max_rel_err": rt.max_rel_err, "wound_m": rt.wound_m,
            "arc_models_max_diff_m": arcs_diff_m,
            "groove_pitch_m": m.groove_pitch_m, "points": a.points, "out": a.out.display().to_string(),
        }),
        || {
            format!(
                "axis {} VRD ({} arcs): alpha {:.4} to {:.4} rad ({:.2} turns, feasible {:.4} to {:.4} rad), surface radius {:.2} to {:.2} mm, {:.4} m of cable wound; round trip max rel. error {:.2e}; arcs neglected vs exact differ by up to {:.3} mm; {} {}",
                axis.name(), if a.exact_arcs { "exact" } else { "neglected" }, alpha_start, alpha_end, turns, f_lo, f_hi,
                r_min * 1e3, r_max * 1e3, rt.wound_m, rt.max_rel_err, arcs_diff_m * 1e3,
                if failure.is_some() { "could not write" } else { "wrote" }, a.out.display()
            )
        },
    );
    failure.map_or(Ok(()), Err)
}

fn errors(a: &ErrorsArgs) -> Result<()> {
    let cfg = load_config_writing(&a.common, "--plot", a.plot.as_deref(), true)?;
    check_count("points", a.points, 2, 100_000)?;
    let axis: Axis = a.axis.into();
    let g = geometry(&cfg, axis)?;
    let elastic = cfg.modules.get(axis).elasticity();
    let mass = module_load_kg(&cfg, axis);
    let s = linspace(0.05, 0.95, a.points);
    let mut rows: Vec<[f64; 7]> = Vec::with_capacity(s.len());
    // Points where compensation cannot reach the target: (s, why); their compensated error and
    // sag are NaN in `rows` (null in the JSON), left out of the maxima.
    let mut unreachable: Vec<(f64, String)> = Vec::new();
    for &si in &s {
        let x = g.x_from_s(si);
        let (lx, ly) = accuracy_errors_m_per_n(&g, &elastic, x, mass)?;
        let a_nom = g.inverse_kinematics(x, ArcModel::Exact)?.v;
        let (p_nom, _) = stretched_position(&g, &elastic, a_nom, mass)?;
        let (e_comp, sag) = match compensated_alpha(&g, &elastic, x, mass) {
            Ok((_, p_comp)) => ((p_comp[0] - x).abs(), -(p_comp[1] + g.d_l_m)),
            Err(e @ ElasticError::NotCompensable { .. }) => {
                unreachable.push((si, e.to_string()));
                (f64::NAN, f64::NAN)
            }
            Err(e) => return Err(anyhow::Error::new(e).context(format!("compensating at x = {} m", Num(x)))),
        };
        rows.push([si, x, lx, ly, (p_nom[0] - x).abs(), e_comp, sag]);
    }
    let col = |k: usize| rows.iter().map(|r| r[k]).collect::<Vec<_>>();
    // NaN (not reachable) is left out: f64::max returns the other operand.
    let max_of = |k: usize| rows.iter().map(|r| r[k]).fold(0.0, f64::max);
    let reached = rows.len() - unreachable.len();
    let compensated_text = if unreachable.is_empty() {
        format!("{:.2e} mm compensated", max_of(5) * 1e3)
    } else {
        let at: Vec<String> = unreachable.iter().map(|(si, _)| format!("{si:.3}")).collect();
        let first = &unreachable[0].1;
        if reached == 0 {
            format!("compensation not reachable at any of the {} points (first: {first})", rows.len())
        } else {
            format!(
                "{:.2e} mm compensated where reachable; not reachable at {} of {} points (s = {}; first: {first})",
                max_of(5) * 1e3,
                unreachable.len(),
                rows.len(),
                at.join(", ")
            )
        }
    };
    let sag_text = if reached > 0 {
        format!("vertical sag up to {:.3} mm (one motor cannot correct it)", max_of(6) * 1e3)
    } else {
        "no compensated point, so no compensated sag".to_string()
    };
    let failure = a.plot.as_ref().and_then(|p| {
        LinePlot {
            title: &format!("Accuracy errors from cable stretch, axis {} (paper Fig. 10)", axis.name()),
            x_label: "s = (x + c_d) / (2 c_d)  [-]",
            y_label: "error per newton of load  [mm/N]",
            series: vec![
                Series { name: "Λx (horizontal)".into(), points: rows.iter().map(|r| (r[0], r[2] * 1e3)).collect() },
                Series { name: "Λy (vertical)".into(), points: rows.iter().map(|r| (r[0], r[3] * 1e3)).collect() },
            ],
        }
        .write_svg_output(p)
        .err()
        .map(|e| crate::outputs::not_written("--plot", e))
    });
    emit(
        a.common.json,
        json!({
            "axis": axis.name(), "mass_kg": mass, "ea_n": elastic.ea_n,
            "s": col(0), "x_m": col(1), "lambda_x_m_per_n": col(2), "lambda_y_m_per_n": col(3),
            "error_uncompensated_m": col(4), "error_compensated_m": col(5), "sag_m": col(6),
            "max_error_uncompensated_m": max_of(4),
            "max_error_compensated_m": if reached > 0 { json!(max_of(5)) } else { Value::Null },
            "max_sag_m": if reached > 0 { json!(max_of(6)) } else { Value::Null },
            "compensation_unreachable": unreachable.iter().map(|(si, why)| json!({"s": si, "why": why})).collect::<Vec<_>>(),
        }),
        || {
            format!(
                "axis {}, {mass:.3} kg per module, EA = {} N: max Λx = {:.3e} m/N, max Λy = {:.3e} m/N; horizontal error {:.3} mm uncompensated, {compensated_text}; {sag_text}",
                axis.name(), elastic.ea_n, max_of(2), max_of(3), max_of(4) * 1e3
            )
        },
    );
    failure.map_or(Ok(()), Err)
}

/// `design taut`: where the steppers' single steps leave every cable taut.
fn taut(a: &TautArgs) -> Result<()> {
    use cbrc_planner::plant_eval::{one_step_from_rest, plant_params};
    use cbrc_planner::{CraneState, PlanMode, Planner, PlannerParams};
    let cfg = load_config_writing(&a.common, "--plot", a.plot.as_deref(), true)?;
    check_count("points", a.points, 2, 10_000)?;
    let params = PlannerParams { step_ripple_factor: 1.0, ..PlannerParams::from_config(&cfg)? };
    let planner = Planner::new(&cfg, params)?;
    let m = planner.model();
    let pp = if a.plant { Some(plant_params(&cfg)?) } else { None };
    let mut axes = Vec::new();
    let mut series = Vec::new();
    let mut text = format!(
        "At rest with the configured load ({} kg): each cable's static tension less the tension change of one motor step, against tension_min_n = {:.3} N.\n",
        m.load_mass_kg, m.tension_min_n
    );
    for axis in [Axis::X, Axis::Y] {
        let profile = planner.taut_profile(axis, a.points)?;
        let other = match axis {
            Axis::X => profile[0].y_m,
            Axis::Y => profile[0].x_m,
        };
        let other_name = if axis == Axis::X { "y" } else { "x" };
        text += &format!(
            "axis {} ({}), {other_name} at {other:.3} m\n  {:>7}  {:<13} {:>9} {:>9} {:>9}{}\n",
            axis.name(),
            if axis == Axis::X { "HMCM 3" } else { "HMCMs 1 and 2" },
            format!("{} m", axis.name()),
            "lowest cable",
            "static N",
            "ripple N",
            "margin N",
            if a.plant { "   plant: lowest N after one step of either motor, cable" } else { "" }
        );
        let mut points = Vec::new();
        let (mut model_curve, mut plant_curve) = (Vec::new(), Vec::new());
        for p in &profile {
            let pos = if axis == Axis::X { p.x_m } else { p.y_m };
            model_curve.push((pos, p.static_n - p.ripple_n));
            let mut row = json!({
                "x_m": p.x_m, "y_m": p.y_m, "cable": crate::cmd_plan::cable_name(p.cable),
                "static_n": p.static_n, "ripple_n": p.ripple_n, "margin_n": p.margin_n,
            });
            let mut line = format!(
                "  {pos:>7.3}  {:<13} {:>9.3} {:>9.3} {:>9.3}",
                crate::cmd_plan::cable_name(p.cable),
                p.static_n,
                p.ripple_n,
                p.margin_n
            );
            if let Some(pp) = &pp {
                let state = CraneState::at_rest(m, p.x_m, p.y_m)?;
                let (mut low_cable, mut low) = (0, f64::INFINITY);
                for (stepped, direction) in [(Axis::X, 1), (Axis::X, -1), (Axis::Y, 1), (Axis::Y, -1)] {
                    let (c, t) = lowest_cable(&one_step_from_rest(pp, &state, stepped, direction)?.1);
                    if t < low {
                        (low_cable, low) = (c, t);
                    }
                }
                plant_curve.push((pos, low));
                row["plant_lowest_n"] = json!(low);
                row["plant_lowest_cable"] = json!(crate::cmd_plan::cable_name(low_cable));
                line += &format!(
                    "   {low:>6.3} {}{}",
                    crate::cmd_plan::cable_name(low_cable),
                    if low < m.tension_min_n { "  below tension_min_n" } else { "" }
                );
            }
            text += &line;
            text.push('\n');
            points.push(row);
        }
        axes.push(json!({ "axis": axis.name(), "other_axis_m": other, "points": points }));
        series.push(Series {
            name: format!("{}: model, static less one step's ripple", axis.name()),
            points: model_curve,
        });
        if !plant_curve.is_empty() {
            series.push(Series { name: format!("{}: plant, lowest after one step", axis.name()), points: plant_curve });
        }
    }
    let failure = a.plot.as_ref().and_then(|path| {
        let (lo, hi) = (
            m.axis(Axis::X).working_min_m.min(m.axis(Axis::Y).working_min_m),
            m.axis(Axis::X).working_max_m.max(m.axis(Axis::Y).working_max_m),
        );
        series
            .push(Series { name: "tension_min_n".into(), points: vec![(lo, m.tension_min_n), (hi, m.tension_min_n)] });
        LinePlot {
            title: "The lowest cable tension after one motor step from rest (the other axis at its centre)",
            x_label: "position along the axis  [m]",
            y_label: "tension  [N]",
            series,
        }
        .write_svg_output(path)
        .err()
        .map(|e| crate::outputs::not_written("--plot", e))
    });
    let as_json = |b: Option<[[f64; 2]; 2]>| b.map(|[x, y]| json!({ "x": x, "y": y }));
    let swing_free = planner.taut_box_for_m(PlanMode::SwingFree)?;
    let robust = planner.taut_box_for_m(PlanMode::Robust)?;
    let describe = |b: Option<[[f64; 2]; 2]>| {
        b.map_or_else(
            || "none (not even the centre)".to_string(),
            |[x, y]| format!("x in [{:.3}, {:.3}] m, y in [{:.3}, {:.3}] m", x[0], x[1], y[0], y[1]),
        )
    };
    let (wx, wy) = (m.axis(Axis::X), m.axis(Axis::Y));
    text += &format!(
        "Taut box (every cable at least tension_min_n + tension_margin_n = {:.3} N above its ripple and at most \
         tension_max_n = {:.3} N, over the whole area): {}; \
         robust mode's (load {:.0} % lighter and heavier): {}. The working range is x in [{:.3}, {:.3}] m, y in [{:.3}, {:.3}] m.\n\
         Outside the box a cable at rest is above tension_max_n, or one step from rest can take one below tension_min_n \
         whatever the plan: with step_ripple_factor = 1 \
         the planner refuses goals there; with 0 (the default) it plans them and the cables may slacken for milliseconds.",
        m.tension_min_n + planner.params().tension_margin_n,
        m.tension_max_n,
        describe(swing_free),
        100.0 * planner.params().robust_mass_fraction,
        describe(robust),
        wx.working_min_m,
        wx.working_max_m,
        wy.working_min_m,
        wy.working_max_m,
    );
    emit(
        a.common.json,
        json!({
            "tension_min_n": m.tension_min_n,
            "tension_margin_n": planner.params().tension_margin_n,
            "axes": axes,
            "taut_box_m": { "swing_free": as_json(swing_free), "robust": as_json(robust) },
            "working_range_m": { "x": [wx.working_min_m, wx.working_max_m], "y": [wy.working_min_m, wy.working_max_m] },
        }),
        || text,
    );
    failure.map_or(Ok(()), Err)
}

/// The cable with the lowest of six tensions (plant order) and that tension (the first of equals).
fn lowest_cable(tensions_n: &[f64; 6]) -> (usize, f64) {
    tensions_n.iter().copied().enumerate().fold((0, f64::INFINITY), |b, (c, t)| if t < b.1 { (c, t) } else { b })
}

/// The sweep's rates: `step, 2 step, …` up to `max` (steps/s), validated.
fn sweep_rates(max: f64, step: f64) -> Result<Vec<f64>> {
    if !(max.is_finite() && max > 0.0 && max <= 2000.0) {
        bail!("--max-rate = {} is out of range: allowed (0, 2000] motor steps per second", Num(max));
    }
    if !(step.is_finite() && step > 0.0 && step <= max) {
        bail!(
            "--rate-step = {} is out of range: allowed (0, --max-rate = {}] motor steps per second",
            Num(step),
            Num(max)
        );
    }
    let n = (max / step + 1e-9).floor() as usize;
    if n > 5000 {
        bail!("--max-rate / --rate-step gives {n} rates: allowed at most 5000 (raise --rate-step)");
    }
    Ok((1..=n).map(|i| i as f64 * step).collect())
}

/// The indices of the deepest local minima of `lowest` (at most `count`, deepest first, each at
/// least two places from a deeper one).
fn deepest_minima(lowest: &[f64], count: usize) -> Vec<usize> {
    let n = lowest.len();
    let mut minima: Vec<usize> = (0..n)
        .filter(|&i| (i == 0 || lowest[i] <= lowest[i - 1]) && (i + 1 == n || lowest[i] <= lowest[i + 1]))
        .collect();
    minima.sort_by(|&a, &b| lowest[a].total_cmp(&lowest[b]));
    let mut kept: Vec<usize> = Vec::new();
    for i in minima {
        if kept.len() == count {
            break;
        }
        if kept.iter().all(|&k| k.abs_diff(i) > 2) {
            kept.push(i);
        }
    }
    kept
}

/// Runs of consecutive rates whose lowest tension is below `limit`: `[first, last]` rates.
fn runs_below(rates: &[f64], lowest: &[f64], limit: f64) -> Vec<[f64; 2]> {
    let mut runs: Vec<[f64; 2]> = Vec::new();
    let mut open = false;
    for (&r, &t) in rates.iter().zip(lowest) {
        match (t < limit, open) {
            (true, false) => runs.push([r, r]),
            (true, true) => runs.last_mut().expect("an open run")[1] = r,
            _ => {}
        }
        open = t < limit;
    }
    runs
}

fn resonance(a: &ResonanceArgs) -> Result<()> {
    use cbrc_planner::plant_eval::{
        constant_rate_lowest, one_step_from_rest, plant_axis, plant_params, RATE_SETTLE_S, RATE_WATCH_S,
    };
    use cbrc_planner::{CraneState, Planner, PlannerParams};
    let cfg = load_config_writing(&a.common, "--plot", a.plot.as_deref(), true)?;
    let rates = sweep_rates(a.max_rate, a.rate_step)?;
    let planner = Planner::new(&cfg, PlannerParams::from_config(&cfg)?)?;
    let m = planner.model();
    for (axis, v) in [(Axis::X, a.x), (Axis::Y, a.y)] {
        let ax = m.axis(axis);
        if !(v.is_finite() && v >= ax.working_min_m && v <= ax.working_max_m) {
            bail!(
                "--{} = {} m is outside the working range: allowed [{:.3}, {:.3}] m",
                axis.name(),
                Num(v),
                ax.working_min_m,
                ax.working_max_m
            );
        }
    }
    let pp = plant_params(&cfg)?;
    let state = CraneState::at_rest(m, a.x, a.y)?;
    let tmin = m.tension_min_n;
    let travel_s = RATE_SETTLE_S + RATE_WATCH_S;
    let mut text = format!(
        "At x = {:.3} m, y = {:.3} m with the configured load ({} kg), on the simulated crane: each motor alone stepping \
         steadily at {} to {} steps/s, the lowest tension of any cable over {RATE_WATCH_S} s after {RATE_SETTLE_S} s at \
         the rate, against tension_min_n = {tmin:.3} N.\n",
        a.x,
        a.y,
        m.load_mass_kg,
        rates[0],
        rates[rates.len() - 1],
    );
    let mut axes = Vec::new();
    let mut series = Vec::new();
    for axis in [Axis::X, Axis::Y] {
        let ax = m.axis(axis);
        let alpha = state.alpha.get(axis).alpha_rad;
        let steps_per_rad = pp.steps_per_rad(plant_axis(axis));
        let load_m_per_rad = ax.kin(alpha)?.d1.abs();
        // Step towards the centre of the range, so the run stays in it.
        let travel_rad = rates[rates.len() - 1] * travel_s / steps_per_rad;
        let centre = 0.5 * (ax.working_min_m + ax.working_max_m);
        let end = |d: f64| {
            ax.position_of(alpha + d * travel_rad).ok().filter(|x| (ax.working_min_m..=ax.working_max_m).contains(x))
        };
        let direction = match (end(1.0), end(-1.0)) {
            (Some(p), Some(q)) => if (p - centre).abs() <= (q - centre).abs() { 1 } else { -1 },
            (Some(_), None) => 1,
            (None, Some(_)) => -1,
            (None, None) => bail!(
                "at --max-rate = {} steps/s the {travel_s} s run moves axis {} by {travel_rad:.3} rad, out of its working range \
                 either way: lower --max-rate or start nearer the centre",
                Num(a.max_rate),
                axis.name()
            ),
        };
        let (mut one_cable, mut one_low) = (0, f64::INFINITY);
        for d in [1, -1] {
            let (c, t) = lowest_cable(&one_step_from_rest(&pp, &state, axis, d)?.1);
            if t < one_low {
                (one_cable, one_low) = (c, t);
            }
        }
        let mut lowest = Vec::with_capacity(rates.len());
        let mut rows = Vec::with_capacity(rates.len());
        for &r in &rates {
            let (c, t) = lowest_cable(&constant_rate_lowest(&pp, &state, axis, direction, r)?);
            lowest.push(t);
            rows.push(json!({
                "steps_per_s": r, "drum_rad_s": r / steps_per_rad, "load_m_s": r / steps_per_rad * load_m_per_rad,
                "lowest_n": t, "cable": crate::cmd_plan::cable_name(c),
            }));
        }
        let worst = deepest_minima(&lowest, 5);
        let below = runs_below(&rates, &lowest, tmin);
        text += &format!(
            "axis {} ({}): one step from rest leaves {one_low:.3} N ({}); steady stepping, the deepest rates:\n",
            axis.name(),
            if axis == Axis::X { "HMCM 3" } else { "HMCMs 1 and 2" },
            crate::cmd_plan::cable_name(one_cable)
        );
        for &i in &worst {
            let r = rates[i];
            text += &format!(
                "  {r:>7.1} steps/s  ({:.3} rad/s drum, {:.1} mm/s load)  {:>6.3} N  {}{}\n",
                r / steps_per_rad,
                1e3 * r / steps_per_rad * load_m_per_rad,
                lowest[i],
                rows[i]["cable"].as_str().unwrap_or(""),
                if lowest[i] < tmin { "  below tension_min_n" } else { "" }
            );
        }
        let describe_runs = |runs: &[[f64; 2]]| {
            if runs.is_empty() {
                "none".to_string()
            } else {
                runs.iter()
                    .map(|[lo, hi]| if lo == hi { format!("{lo}") } else { format!("{lo}-{hi}") })
                    .collect::<Vec<_>>()
                    .join(", ")
                    + " steps/s"
            }
        };
        text += &format!("  below tension_min_n at: {}\n", describe_runs(&below));
        series.push(Series {
            name: format!("{}: lowest tension, steady stepping", axis.name()),
            points: rates.iter().copied().zip(lowest.iter().copied()).collect(),
        });
        axes.push(json!({
            "axis": axis.name(),
            "direction": direction,
            "steps_per_rad": steps_per_rad,
            "load_m_per_rad": load_m_per_rad,
            "one_step_lowest_n": one_low,
            "one_step_lowest_cable": crate::cmd_plan::cable_name(one_cable),
            "rates": rows,
            "deepest": worst.iter().map(|&i| rates[i]).collect::<Vec<_>>(),
            "below_tension_min_steps_per_s": below,
        }));
    }
    text += "The cables ring in their in-plane modes; a motor stepping near a mode's frequency (or a simple \
             fraction of it) pumps it step after step (the deepest rates above). A trajectory should pass through \
             those rates, not cruise at them.";
    let failure = a.plot.as_ref().and_then(|path| {
        series.push(Series { name: "tension_min_n".into(), points: vec![(0.0, tmin), (rates[rates.len() - 1], tmin)] });
        LinePlot {
            title: "The lowest cable tension while one motor steps steadily",
            x_label: "step rate  [motor steps/s]",
            y_label: "tension  [N]",
            series,
        }
        .write_svg_output(path)
        .err()
        .map(|e| crate::outputs::not_written("--plot", e))
    });
    emit(
        a.common.json,
        json!({
            "position_m": { "x": a.x, "y": a.y },
            "tension_min_n": tmin,
            "settle_s": RATE_SETTLE_S,
            "watch_s": RATE_WATCH_S,
            "axes": axes,
        }),
        || text,
    );
    failure.map_or(Ok(()), Err)
}

fn observability(a: &ObservabilityArgs) -> Result<()> {
    use cbrc_estimator::model::{EstimatorParams, MAX_CELLS};
    use cbrc_estimator::observability::{report, OPERATING_POINTS};
    use cbrc_model::plant::{CableId, PlantParams};
    let cfg = load_config(a.common.config.as_deref())?;
    if !(a.horizon_s.is_finite() && (0.1..=60.0).contains(&a.horizon_s)) {
        bail!("--horizon-s {}: allowed 0.1 to 60 s", Num(a.horizon_s));
    }
    let plant = PlantParams::from_config(&cfg)?;
    let params = EstimatorParams::from_plant(&plant).map_err(|e| anyhow::anyhow!("estimator parameters: {e}"))?;
    let cables: Vec<CableId> = if a.no_cells {
        Vec::new()
    } else if a.cables.is_empty() {
        params.cells.iter().map(|c| c.cable).collect()
    } else {
        let parsed = a
            .cables
            .iter()
            .map(|c| c.parse::<CableId>().map_err(|e| anyhow::anyhow!("--cable: {e}")))
            .collect::<Result<Vec<_>>>()?;
        if parsed.len() > MAX_CELLS {
            bail!("--cable given {} times: the estimator takes at most {MAX_CELLS} load cells", parsed.len());
        }
        for (i, c) in parsed.iter().enumerate() {
            if parsed[..i].contains(c) {
                bail!("--cable {c} given twice: one load cell per cable");
            }
        }
        parsed
    };
    let r = report(&params, &cables, a.horizon_s).map_err(|e| anyhow::anyhow!("observability: {e}"))?;
    let states: Vec<Value> = r
        .states
        .iter()
        .map(|s| {
            json!({
                "state": s.name,
                "verdict": format!("{:?}", s.verdict).to_lowercase(),
                "best_sigma": s.best_sigma,
                "useful_accuracy": s.accuracy,
                "sigma_per_point": s.sigma_per_point,
            })
        })
        .collect();
    let value = json!({
        "cables": r.cables,
        "horizon_s": r.horizon_s,
        "operating_points": OPERATING_POINTS,
        "rank_per_point": r.rank_per_point,
        "condition_per_point": r.condition_per_point,
        "states": states,
        "unobservable": r.unobservable(),
        "weak": r.weak(),
    });
    // The report's text ends with a newline, as println! adds one.
    emit(a.common.json, value, || r.text().trim_end().to_string());
    Ok(())
}
