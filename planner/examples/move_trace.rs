//! One benchmark move on the plant, traced: the commanded motor steps of both axes and the six
//! cable tensions every control period around the lowest tension, and each axis' step times. A
//! diagnostic for work on the planner.
//!
//! `cargo run --release -p cbrc-planner --example move_trace -- (MOVE | --move X0,Y0,X1,Y1) [--factor F] [--window S] [--robust]`

use cbrc_model::config::CraneConfig;
use cbrc_model::plant::{self, Plant, Start};
use cbrc_planner::bench::{move_positions_for, MOVES};
use cbrc_planner::plant_eval::{plant_params, snap_to_steps};
use cbrc_planner::{CraneState, PlanMode, PlanRequest, Planner, PlannerParams};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut factor = 1.0;
    let mut window = 0.05;
    let mut index = None;
    let mut custom: Option<([f64; 2], [f64; 2])> = None;
    let mut mode = PlanMode::SwingFree;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--factor" => factor = args.next().ok_or("--factor needs a value")?.parse()?,
            "--window" => window = args.next().ok_or("--window needs a value")?.parse()?,
            "--robust" => mode = PlanMode::Robust,
            "--move" => {
                let v: Vec<f64> = args
                    .next()
                    .ok_or("--move needs x0,y0,x1,y1")?
                    .split(',')
                    .map(str::parse)
                    .collect::<Result<_, _>>()?;
                if v.len() != 4 {
                    return Err("--move needs x0,y0,x1,y1".into());
                }
                custom = Some(([v[0], v[1]], [v[2], v[3]]));
            }
            other => index = Some(other.parse::<usize>()?),
        }
    }
    let cfg = CraneConfig::prototype();
    let planner = Planner::new(&cfg, PlannerParams { step_ripple_factor: factor, ..PlannerParams::default() })?;
    let pp = plant_params(&cfg)?;
    let (from, to) = match custom {
        Some(m) => m,
        None => move_positions_for(&planner, MOVES.get(index.ok_or("which move?")?).ok_or("no such move")?, mode),
    };
    let start = snap_to_steps(&pp, &CraneState::at_rest(planner.model(), from[0], from[1])?);
    let plan = planner.plan(&PlanRequest { start, goal_m: to, mode })?;
    println!("{from:?} -> {to:?}: {:.3} s, model min tension {:.3} N", plan.duration_s, plan.evaluation.min_tension_n);
    let spr = [pp.steps_per_rad(plant::Axis::X), pp.steps_per_rad(plant::Axis::Y)];
    let steps_at = |t: f64| {
        let s = plan.trajectory.sample(t);
        [(s.x.alpha_rad * spr[0]).round() as i64, (s.y.alpha_rad * spr[1]).round() as i64]
    };
    let s0 = steps_at(0.0);
    let mut p = Plant::new(&pp, 0, Start::at_rest(s0))?;
    let dt = 1e-3;
    let n = ((plan.duration_s + 1.0) / dt).ceil() as usize;
    let mut rows = Vec::with_capacity(n);
    let mut last = s0;
    let mut changes = [Vec::new(), Vec::new()];
    for k in 1..=n {
        let t = k as f64 * dt;
        let st = steps_at(t);
        for a in 0..2 {
            if st[a] != last[a] {
                changes[a].push(t);
            }
        }
        last = st;
        p.step(dt, st)?;
        rows.push((t, st, p.truth().tensions_n));
    }
    for (a, name) in ["x", "y"].iter().enumerate() {
        let c = &changes[a];
        println!(
            "{name}: {} step changes, first {:?} last {:?}",
            c.len(),
            c.first().map(|t| format!("{t:.3}")),
            c.last().map(|t| format!("{t:.3}"))
        );
    }
    let (kmin, tmin) = rows
        .iter()
        .enumerate()
        .map(|(k, r)| (k, r.2.iter().copied().fold(f64::INFINITY, f64::min)))
        .fold((0, f64::INFINITY), |b, v| if v.1 < b.1 { v } else { b });
    println!("lowest {tmin:.3} N at {:.3} s", rows[kmin].0);
    for (t, st, tn) in &rows {
        if (t - rows[kmin].0).abs() <= window {
            let tn: Vec<String> = tn.iter().map(|v| format!("{v:6.3}")).collect();
            println!("{t:.3}  {:>6} {:>6}  {}", st[0], st[1], tn.join(" "));
        }
    }
    Ok(())
}
