//! Probe: lowest tension while stepping at a constant rate.
use cbrc_model::config::CraneConfig;
use cbrc_model::plant::{self, Plant, Start};
use cbrc_planner::plant_eval::plant_params;
use cbrc_planner::{CraneState, Planner, PlannerParams};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<f64> = std::env::args().skip(1).map(|s| s.parse().unwrap()).collect();
    let (x, y, rx, ry) = (a[0], a[1], a[2], a[3]);
    let cfg = CraneConfig::prototype();
    let pp = plant_params(&cfg)?;
    let planner = Planner::new(&cfg, PlannerParams::default())?;
    let st = CraneState::at_rest(planner.model(), x, y)?;
    let spr = [pp.steps_per_rad(plant::Axis::X), pp.steps_per_rad(plant::Axis::Y)];
    let c0 = [(st.alpha.x.alpha_rad * spr[0]).round() as i64, (st.alpha.y.alpha_rad * spr[1]).round() as i64];
    let mut p = Plant::new(&pp, 0, Start::at_rest(c0))?;
    for _ in 0..2000 {
        p.step(1e-3, c0)?;
    }
    let settled = p.truth().tensions_n;
    let mut low = [f64::INFINITY; 6];
    for k in 1..=1200 {
        let t = k as f64 * 1e-3;
        let c = [c0[0] + (rx * t).floor() as i64, c0[1] + (ry * t).floor() as i64];
        p.step(1e-3, c)?;
        if k > 700 {
            for (l, v) in low.iter_mut().zip(p.truth().tensions_n) {
                *l = l.min(v);
            }
        }
    }
    let (c, m) = low.iter().enumerate().map(|(i, &v)| (i, v - settled[i])).fold((0, f64::INFINITY), |b, v| {
        if v.1 < b.1 {
            v
        } else {
            b
        }
    });
    println!(
        "{x} {y} rx {rx} ry {ry}: worst drop {m:.3} N on cable {c} (settled {:.3}, low {:.3})",
        settled[c], low[c]
    );
    Ok(())
}
