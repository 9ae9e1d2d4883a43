//! The benchmark set move by move: each plan once, on the plant, with its duration against ZV,
//! the plant's lowest tension (when, which cable), residual swing and each axis' peak step
//! rate and time spent in the 20–28 steps/s band (where slow stepping pumps HMCM 3's axial
//! mode). A diagnostic for work on the planner, not a benchmark (`cbrc bench planner` is).
//!
//! `cargo run --release -p cbrc-planner --example bench_moves -- [--factor F] [--box F] [--set KEY=VALUE]... [--robust] [MOVE...]`

use cbrc_model::config::{Axis, CraneConfig};
use cbrc_model::plant;
use cbrc_planner::bench::{move_positions_for, MOVES};
use cbrc_planner::plant_eval::{plant_params, run_on_plant, snap_to_steps};
use cbrc_planner::{CraneState, PlanMode, PlanRequest, Planner, PlannerParams};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut factor = 0.0;
    let mut box_factor = None;
    let mut mode = PlanMode::SwingFree;
    let mut only = Vec::new();
    let mut table = toml::Table::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--factor" => factor = args.next().ok_or("--factor needs a value")?.parse()?,
            "--robust" => mode = PlanMode::Robust,
            "--set" => {
                let kv = args.next().ok_or("--set needs key=value")?;
                let (k, v) = kv.split_once('=').ok_or("--set needs key=value")?;
                let value = format!("v = {v}").parse::<toml::Table>()?.remove("v").ok_or("--set: no value")?;
                table.insert(k.to_string(), value);
            }
            "--box" => box_factor = Some(args.next().ok_or("--box needs a value")?.parse::<f64>()?),
            other => only.push(other.parse::<usize>()?),
        }
    }
    let cfg = CraneConfig::prototype();
    table.insert("step_ripple_factor".into(), toml::Value::Float(factor));
    let planner = Planner::new(&cfg, PlannerParams::from_table(&table)?)?;
    let pp = plant_params(&cfg)?;
    // The moves are mapped into the taut box of `--box` (default: the planner's own factor).
    let boxed = Planner::new(
        &cfg,
        PlannerParams { step_ripple_factor: box_factor.unwrap_or(factor), ..PlannerParams::default() },
    )?;
    let spr = [pp.steps_per_rad(plant::Axis::X), pp.steps_per_rad(plant::Axis::Y)];
    let tmin = planner.model().tension_min_n;
    let mut within = 0;
    let mut planned = 0;
    println!(
        "move   dur s  ZV s  ratio  ZVD s   ms  solves  plant Tmin (t s, cable)  slack  resid mm  \
         peak steps/s x,y  band s x,y"
    );
    for (i, mv) in MOVES.iter().enumerate() {
        if !only.is_empty() && !only.contains(&i) {
            continue;
        }
        let (from, to) = move_positions_for(&boxed, mv, mode);
        let start = snap_to_steps(&pp, &CraneState::at_rest(planner.model(), from[0], from[1])?);
        let plan = match planner.plan(&PlanRequest { start, goal_m: to, mode }) {
            Ok(p) => p,
            Err(e) => {
                println!("{i:>4}  error: {e}");
                continue;
            }
        };
        planned += 1;
        let r = run_on_plant(&pp, &plan.trajectory, &start, 5.0, None)?;
        let ratio = plan.duration_s / plan.baselines.zv_s;
        if plan.duration_s <= 0.9 * plan.baselines.zv_s + 1e-9 {
            within += 1;
        }
        let mut peak = [0.0f64; 2];
        let mut band = [0.0f64; 2];
        let dt = 1e-3;
        let steps = (plan.duration_s / dt).ceil() as usize;
        for k in 0..=steps {
            let s = plan.trajectory.sample(k as f64 * dt);
            for (a, axis) in [Axis::X, Axis::Y].into_iter().enumerate() {
                let rate = s.get(axis).dalpha_rad_s.abs() * spr[a];
                peak[a] = peak[a].max(rate);
                if (20.0..=28.0).contains(&rate) {
                    band[a] += dt;
                }
            }
        }
        if std::env::var_os("BENCH_MOVES_WHERE").is_some() {
            println!(
                "      from ({:.4}, {:.4}) to ({:.4}, {:.4}) m, time-optimal {:.3} s",
                from[0], from[1], to[0], to[1], plan.baselines.time_optimal_s
            );
        }
        println!(
            "{i:>4}  {:.3} {:.3}  {:.3} {:.3} {:>5.1} {:>4}   {:>6.3} N ({:.3}, {}){}  {:>4}  {:>6.3}   {:>6.0} {:>6.0}   {:.3} {:.3}",
            plan.duration_s,
            plan.baselines.zv_s,
            ratio,
            plan.baselines.zvd_s,
            plan.solve_ms,
            plan.qp_solves,
            r.min_tension_n,
            r.min_tension_at.0,
            r.min_tension_at.1,
            if r.min_tension_n < tmin { " LOW" } else { "    " },
            r.slack_events,
            r.residual_swing_m * 1e3,
            peak[0],
            peak[1],
            band[0],
            band[1],
        );
    }
    println!("{within} of {planned} planned within 0.9 x ZV (factor {factor}, {mode})");
    Ok(())
}
