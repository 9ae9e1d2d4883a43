//! Speed of the estimator's updates (criterion): a control-period step at rest and while
//! moving, a tension sample, and the replay of the workspace scenario (1 kHz steps plus two
//! 80 SPS cells). `cargo bench -p cbrc-estimator`.

use cbrc_estimator::eval::{plant_params, run_scenario, scenario, Placement};
use cbrc_estimator::filter::Estimator;
use cbrc_estimator::model::{Command, EstimatorParams};
use cbrc_model::config::CraneConfig;
use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};

fn params() -> EstimatorParams {
    let cfg = CraneConfig::prototype();
    EstimatorParams::from_plant(&plant_params(&cfg, Placement::Recommended, 1.0).unwrap()).unwrap()
}

fn bench(c: &mut Criterion) {
    let p = params();
    let start = [2900i64, 2900];
    let rps = p.rad_per_step;
    let mut g = c.benchmark_group("estimator");
    g.throughput(Throughput::Elements(1));
    g.bench_function("step_at_rest", |b| {
        let mut e = Estimator::new(p.clone(), 0, start).unwrap();
        let cmd = Command::hold([start[0] as f64 * rps[0], start[1] as f64 * rps[1]]);
        let mut t = 0u64;
        b.iter(|| {
            t += 1_000_000;
            black_box(e.step(t, start, cmd))
        })
    });
    g.bench_function("step_moving", |b| {
        let mut e = Estimator::new(p.clone(), 0, start).unwrap();
        let mut t = 0u64;
        let mut k = 0i64;
        b.iter(|| {
            t += 1_000_000;
            k += 1;
            let steps = [start[0] + (k / 2) % 400, start[1] - (k / 2) % 400];
            let cmd = Command {
                alpha_rad: [steps[0] as f64 * rps[0], steps[1] as f64 * rps[1]],
                rate_rad_s: [7.8, -7.8],
                accel_rad_s2: [0.0, 0.0],
            };
            black_box(e.step(t, steps, cmd))
        })
    });
    g.bench_function("tension_sample", |b| {
        let mut e = Estimator::new(p.clone(), 0, start).unwrap();
        let cmd = Command::hold([start[0] as f64 * rps[0], start[1] as f64 * rps[1]]);
        let mut t = 0u64;
        let mut k = 0u64;
        b.iter(|| {
            // One sample per cell every 12 ms of steps would dominate the time with steps; time the
            // sample alone by queueing it at the next period's start and stepping once per 12 samples.
            k += 1;
            if k.is_multiple_of(12) {
                t += 12_500_000;
                let _ = e.step(t, start, cmd);
            }
            black_box(e.tension(t + 1, (k % 2) as usize, 5.0))
        })
    });
    g.finish();
    let cfg = CraneConfig::prototype();
    let (_, _, rec) = run_scenario(&cfg, &scenario("workspace").unwrap(), false).unwrap();
    let updates: u64 = rec.periods.iter().map(|(_, _, _, s)| 1 + s.len() as u64).sum();
    let mut g = c.benchmark_group("replay");
    g.throughput(Throughput::Elements(updates));
    g.sample_size(10);
    g.bench_function("workspace_scenario", |b| {
        b.iter(|| {
            let mut e = Estimator::new(p.clone(), 0, rec.start_counts).unwrap();
            for (t, counts, cmd, samples) in &rec.periods {
                for s in samples {
                    black_box(e.tension(s.t_ns, s.cell, s.value_n));
                }
                let _ = black_box(e.step(*t, *counts, *cmd));
            }
            black_box(e.estimate())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
