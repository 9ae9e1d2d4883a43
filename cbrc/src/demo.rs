//! `cbrc demo`: the README's main job. Starts the stack on the simulated crane
//! (`cbrc up` as a child), runs a pick-and-place sequence across the taut workspace
//! through the planner, measures every move on the simulator's truth (`sim/truth`:
//! duration, residual swing — the one definition of `cbrc_model::plant::residual_swing_m`
//! — lowest and highest cable tension, final position error), writes an SVG plot (and an
//! MCAP log with `--record`), shuts the stack down and exits 0.

use crate::plot::{LinePlot, Series};
use crate::stack::{request, running, sibling_binary};
use anyhow::{bail, Context, Result};
use cbrc_model::config::CraneConfig;
use cbrc_model::num::Num;
use cbrc_model::plant::{residual_swing_m, RESIDUAL_WINDOW_S};
use cbrc_planner::{PlanMode, Planner, PlannerParams};
use cbrc_shm_schema::{command, get_text, topic, Command, HalState, HalStatus, SimTruth};
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use std::process::Stdio;
use std::time::{Duration, Instant};

/// Arguments of `cbrc demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// The MCAP log of every topic (replaced if it exists).
    #[arg(long, value_name = "FILE.mcap", default_value = "cbrc-demo.mcap")]
    record: PathBuf,
    /// HAL backend: sim, or serial-emu (the serial backend over a pty to cbrc-mcu-emu).
    #[arg(long, default_value = "sim")]
    backend: String,
    /// The SVG plot of the load's path and the cable tensions.
    #[arg(long, value_name = "FILE.svg", default_value = "cbrc-demo.svg")]
    plot: PathBuf,
    /// Planner mode of the moves.
    #[arg(long, default_value = "swing-free")]
    mode: String,
}

/// How far the demo's corners lie inside the taut box, as a fraction of each half width.
const CORNER_INSET: f64 = 0.1;

/// The pick-and-place sequence (crane frame, m): the four corners of the prototype's taut box
/// ([`Planner::taut_box_m`] with `step_ripple_factor = 1`: where a single motor step cannot
/// ring a cable below `tension_min_n`), [`CORNER_INSET`] inside it and rounded to whole
/// centimetres towards its centre, then back to the origin. Near the x span ends, outside that
/// box, the simulated steppers ring HMCM 3's cables to 0 N for milliseconds whatever the plan.
/// Robust mode's box covers the lightest and heaviest load it plans for
/// ([`Planner::taut_box_for_m`]). Also the planner's `tension_min_n` (N).
fn sequence(mode: PlanMode) -> Result<([[f64; 2]; 5], f64)> {
    let cfg = CraneConfig::prototype();
    let planner = Planner::new(&cfg, PlannerParams { step_ripple_factor: 1.0, ..PlannerParams::default() })?;
    let [bx, by] = planner.taut_box_for_m(mode)?.context("the prototype's taut box is empty")?;
    let inset = |[lo, hi]: [f64; 2]| {
        let h = CORNER_INSET * 0.5 * (hi - lo);
        [((lo + h) * 100.0).ceil() / 100.0, ((hi - h) * 100.0).floor() / 100.0]
    };
    let ([x0, x1], [y0, y1]) = (inset(bx), inset(by));
    Ok(([[x1, y1], [x0, y1], [x0, y0], [x1, y0], [0.0, 0.0]], planner.model().tension_min_n))
}

struct MoveResult {
    goal: [f64; 2],
    plan_id: u64,
    duration_s: f64,
    residual_swing_m: f64,
    min_tension_n: f64,
    max_tension_n: f64,
    pos_error_m: f64,
}

/// Kills and reaps the stack if the demo fails half way.
struct StackGuard(Option<std::process::Child>);

impl Drop for StackGuard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            // SAFETY: signalling our own child.
            unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(30) {
                if let Ok(Some(_)) = c.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Runs the demo.
pub fn run(a: &DemoArgs) -> Result<()> {
    const MODES: [&str; 5] = ["swing-free", "robust", "time-optimal", "zv", "zvd"];
    let mode = MODES
        .iter()
        .position(|&m| m == a.mode)
        .with_context(|| format!("--mode {:?}: allowed {}", a.mode, MODES.join(", ")))?;
    if a.backend != "sim" && a.backend != "serial-emu" {
        bail!("--backend {:?} is not available: allowed sim or serial-emu", a.backend);
    }
    crate::outputs::check_outputs(&[("--record", &a.record), ("--plot", &a.plot)], &[])?;
    crate::outputs::check_svg_name("--plot", &a.plot)?;
    let box_mode = if a.mode == "robust" { PlanMode::Robust } else { PlanMode::SwingFree };
    let (sequence, tension_min_n) = sequence(box_mode)?;
    let instance = format!("demo{}", std::process::id());
    // Its own process group, and SIGTERM should the demo die: the stack never outlives it.
    let mut cmd = crate::stack::supervised_command(&sibling_binary("cbrc")?);
    cmd.args(["up", "--quiet", "--instance", &instance, "--backend", &a.backend]);
    if a.record.exists() {
        std::fs::remove_file(&a.record).with_context(|| format!("cannot replace {}", a.record.display()))?;
    }
    cmd.arg("--record").arg(&a.record);
    cmd.stdin(Stdio::null()).stdout(Stdio::null());
    let child = cmd.spawn().context("cannot start cbrc up")?;
    let mut guard = StackGuard(Some(child));

    let node = cbrc_ipc::node(&format!("cbrc-demo-{}", std::process::id()))?;
    let sub_truth = cbrc_ipc::subscriber::<SimTruth>(&node, &instance, topic::SIM_TRUTH)?;
    let sub_hal = cbrc_ipc::subscriber::<HalStatus>(&node, &instance, topic::HAL_STATUS)?;
    // Wait for the HAL.
    let t0 = Instant::now();
    let mut hal: Option<HalStatus> = None;
    while hal.is_none() {
        if t0.elapsed() > Duration::from_secs(30) {
            bail!("the stack did not come up within 30 s");
        }
        while let Ok(Some(s)) = sub_hal.receive() {
            hal = Some(*s);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300)); // first estimates
    let r = request(
        &instance,
        topic::CMD_HAL,
        Command { kind: command::RESET, request_id: 1, ..Default::default() },
        Duration::from_secs(2),
    )?;
    if r.accepted != 1 {
        bail!("reset refused: {}", get_text(&r.text));
    }
    let processes = running(&instance)?.processes;

    let mut trace: Vec<(f64, [f64; 2], f64, f64)> = Vec::new(); // t, load xy, min T, max T
    let mut results = Vec::new();
    let t_start = Instant::now();
    let drain = |trace: &mut Vec<(f64, [f64; 2], f64, f64)>, hal: &mut Option<HalStatus>| {
        while let Ok(Some(s)) = sub_truth.receive() {
            let (lo, hi) = s.tensions_n.iter().fold((f64::INFINITY, 0.0f64), |(l, h), &t| (l.min(t), h.max(t)));
            trace.push((t_start.elapsed().as_secs_f64(), [s.load_pos_m[0], s.load_pos_m[1]], lo, hi));
        }
        while let Ok(Some(s)) = sub_hal.receive() {
            *hal = Some(*s);
        }
    };
    for (i, goal) in sequence.iter().enumerate() {
        drain(&mut trace, &mut hal);
        let begin = trace.len();
        let cmd = Command {
            kind: command::MOVE,
            request_id: 10 + i as u64,
            x_m: goal[0],
            y_m: goal[1],
            mode: mode as u64,
            ..Default::default()
        };
        let r = request(&instance, topic::CMD_PLANNER, cmd, Duration::from_secs(20))?;
        if r.accepted != 1 {
            bail!("move {} to ({}, {}) refused: {}", i + 1, Num(goal[0]), Num(goal[1]), get_text(&r.text));
        }
        let plan_id = r.code;
        // Wait for the plan to run and the HAL to be idle again.
        let deadline = Instant::now() + Duration::from_secs_f64(r.value + 10.0);
        let mut seen = false;
        let motion_end = loop {
            drain(&mut trace, &mut hal);
            if let Some(s) = hal {
                seen |= s.plan_id == plan_id;
                if seen && s.plan_id != plan_id {
                    match HalState::from_code(s.state) {
                        Some(HalState::Idle) => break t_start.elapsed().as_secs_f64(),
                        Some(HalState::Moving | HalState::Stopping) => {}
                        other => bail!(
                            "move {} ended with the HAL in state {} (faults {:#x} {})",
                            i + 1,
                            other.map_or(format!("code {}", s.state), |x| x.name().to_string()),
                            s.faults,
                            cbrc_hal::fault_names::hal_fault_names(s.faults)
                        ),
                    }
                }
            }
            if Instant::now() > deadline {
                bail!("move {} did not finish within {:.1} s", i + 1, r.value + 10.0);
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        // Observe the residual window.
        let until = Instant::now() + Duration::from_secs_f64(RESIDUAL_WINDOW_S + 0.05);
        while Instant::now() < until {
            drain(&mut trace, &mut hal);
            std::thread::sleep(Duration::from_millis(5));
        }
        let samples = &trace[begin..];
        let window: Vec<&(f64, [f64; 2], f64, f64)> =
            samples.iter().filter(|s| s.0 > motion_end && s.0 <= motion_end + RESIDUAL_WINDOW_S).collect();
        // Rest point: the centre of the swing over the window (it spans several periods).
        let centre = |k: usize| {
            let (lo, hi) =
                window.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), s| (l.min(s.1[k]), h.max(s.1[k])));
            0.5 * (lo + hi)
        };
        let rest = [centre(0), centre(1)];
        let residual = residual_swing_m(samples.iter().map(|s| (s.0, s.1)), motion_end, rest);
        let (lo, hi) = samples.iter().fold((f64::INFINITY, 0.0f64), |(l, h), s| (l.min(s.2), h.max(s.3)));
        results.push(MoveResult {
            goal: *goal,
            plan_id,
            duration_s: r.value,
            residual_swing_m: residual,
            min_tension_n: lo,
            max_tension_n: hi,
            pos_error_m: (rest[0] - goal[0]).hypot(rest[1] - goal[1]),
        });
    }
    // Shut down: the HAL stops first, the recorder finishes last.
    drop(guard.0.take().map(|c| StackGuard(Some(c))));

    let pts = |k: usize| trace.iter().step_by(10).map(|s| (s.0, s.1[k] * 1e3)).collect::<Vec<_>>();
    LinePlot {
        title: "cbrc demo: load position on the simulated crane (sim/truth)",
        x_label: "time since the first move [s]",
        y_label: "load position [mm]",
        series: vec![Series { name: "x".into(), points: pts(0) }, Series { name: "y".into(), points: pts(1) }],
    }
    .write_svg_output(&a.plot)?;
    let log = a.record.display().to_string();
    if a.json {
        let moves: Vec<_> = results
            .iter()
            .map(|m| {
                json!({ "goal_m": m.goal, "plan_id": m.plan_id, "duration_s": m.duration_s, "residual_swing_m": m.residual_swing_m,
                        "min_tension_n": m.min_tension_n, "max_tension_n": m.max_tension_n, "pos_error_m": m.pos_error_m })
            })
            .collect();
        let procs: Vec<_> = processes.iter().map(|p| json!({ "name": p.name, "pid": p.pid })).collect();
        println!("{}", json!({ "moves": moves, "log": log, "plot": a.plot.display().to_string(), "processes": procs }));
    } else {
        println!(
            "cbrc demo on the simulated crane, {} ({} mode), separate processes:",
            cbrc_model::num::count(results.len(), "move"),
            a.mode
        );
        for p in &processes {
            println!("  {} pid {}", p.name, p.pid);
        }
        println!(
            "{:>4} {:>16} {:>10} {:>14} {:>12} {:>12} {:>12}",
            "move", "goal (m)", "duration", "residual swing", "min tension", "max tension", "pos. error"
        );
        for (i, m) in results.iter().enumerate() {
            println!(
                "{:>4} {:>16} {:>8.3} s {:>11.2} mm {:>10.2} N {:>10.2} N {:>9.3} mm",
                i + 1,
                format!("({:+.2}, {:+.2})", m.goal[0], m.goal[1]),
                m.duration_s,
                m.residual_swing_m * 1e3,
                m.min_tension_n,
                m.max_tension_n,
                m.pos_error_m * 1e3
            );
        }
        let low = results.iter().filter(|m| m.min_tension_n < tension_min_n).count();
        if low > 0 {
            println!(
                "{low} of {} moves had a cable below tension_min_n = {tension_min_n} N on the simulated crane, inside \
                 the taut box where a single motor step cannot ring it that low: the stepping rang it deeper \
                 (README, Planning)",
                results.len()
            );
        }
        println!("plot: {}, log: {log}", a.plot.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbrc_planner::{CraneState, PlanRequest};

    /// Every leg of the demo's sequence, swing-free and robust, is a move the planner accepts
    /// in that mode with the step ripple kept above `tension_min_n` (`step_ripple_factor = 1`
    /// refuses goals where a single step rings a cable below it, robust mode for its lightest
    /// load too), and the corners span most of the working area's taut part.
    #[test]
    fn the_demo_moves_between_taut_goals() {
        let cfg = CraneConfig::prototype();
        let planner =
            Planner::new(&cfg, PlannerParams { step_ripple_factor: 1.0, ..PlannerParams::default() }).unwrap();
        for (mode, x_span) in [(PlanMode::SwingFree, 0.3), (PlanMode::Robust, 0.25)] {
            let (seq, tmin) = sequence(mode).unwrap();
            assert!(tmin > 0.0);
            let mut from = [0.0, 0.0];
            for goal in seq {
                let start = CraneState::at_rest(planner.model(), from[0], from[1]).unwrap();
                let plan = planner.plan(&PlanRequest { start, goal_m: goal, mode });
                assert!(plan.is_ok(), "{mode:?} {from:?} -> {goal:?}: {:?}", plan.err());
                from = goal;
            }
            let span = |k: usize| {
                let (lo, hi) =
                    seq.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), g| (l.min(g[k]), h.max(g[k])));
                hi - lo
            };
            assert!(span(0) > x_span && span(1) > 0.4, "{mode:?} {seq:?}");
        }
    }
}
