//! Criterion benchmark of the plant simulator: one simulated second (1000 control periods at
//! 1 kHz) of naive moves back and forth across the working area, on a plant built once, with
//! the default physics step and with half of it; also prints the real-time factor of
//! [`cbrc_model::plant::bench_realtime_factor`]. Run: `cargo bench -p cbrc-model --bench plant_sim`.

use cbrc_model::hmcm::ArcModel;
use cbrc_model::plant::{bench_realtime_factor, naive_move, Axis, Plant, PlantParams, Start};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

/// Step targets of one back-and-forth cycle of naive moves between (0.3, −0.3) and (−0.3, 0.3) m.
fn cycle(p: &PlantParams) -> Vec<[i64; 2]> {
    let ik = |axis: Axis, x: f64| p.hmcm(axis).inverse_kinematics(x, ArcModel::Exact).map(|j| j.v).unwrap_or(0.0);
    let a = [ik(Axis::X, 0.3), ik(Axis::Y, -0.3)];
    let b = [ik(Axis::X, -0.3), ik(Axis::Y, 0.3)];
    let mut targets = Vec::new();
    for (from, to) in [(a, b), (b, a)] {
        if let Ok((tr, _)) = naive_move(from, to, &p.naive_move_limits, 1e-3) {
            let n = (tr.duration_s() / 1e-3).ceil() as usize + 500;
            for k in 1..=n {
                let al = tr.sample(k as f64 * 1e-3);
                targets.push([p.steps_from_alpha(Axis::X, al[0]), p.steps_from_alpha(Axis::Y, al[1])]);
            }
        }
    }
    targets
}

fn plant(c: &mut Criterion) {
    let p = PlantParams::default();
    let fine = PlantParams { physics_dt_max_s: p.physics_dt_max_s / 2.0, ..p.clone() };
    let mut g = c.benchmark_group("plant");
    g.sample_size(20);
    for (name, params) in [("default physics step", &p), ("half physics step", &fine)] {
        match bench_realtime_factor(params, 30.0) {
            Ok(f) => println!("bench_realtime_factor, {name} ({} s): {f:.0}× real time", params.physics_dt_max_s),
            Err(e) => println!("bench_realtime_factor, {name}: {e}"),
        }
        let targets = cycle(params);
        let Ok(mut plant) = Plant::new(params, 1, Start::at_rest(targets[0])) else {
            println!("cannot build the plant");
            continue;
        };
        let mut k = 0usize;
        g.bench_function(format!("1 s simulated at 1 kHz control, {name}"), |b| {
            b.iter(|| {
                for _ in 0..1000 {
                    k = (k + 1) % targets.len();
                    if plant.step(1e-3, targets[k]).is_err() {
                        break;
                    }
                    black_box(plant.truth().tensions_n[0] + plant.load_cell_samples().len() as f64);
                }
            })
        });
    }
    g.finish();
}

criterion_group!(benches, plant);
criterion_main!(benches);
