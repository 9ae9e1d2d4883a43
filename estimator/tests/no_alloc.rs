//! No allocation per update: a counting global allocator around the filter's step and tension
//! calls, and around the estimator process's per-message path (`StreamEstimator` and the
//! `estimator/state` message, through a gap in the step messages that restarts the filter).

use cbrc_estimator::eval::{plant_params, run_scenario, scenario, Placement};
use cbrc_estimator::filter::Estimator;
use cbrc_estimator::model::EstimatorParams;
use cbrc_estimator::stream::StreamEstimator;
use cbrc_model::config::CraneConfig;
use cbrc_shm_schema::{HalSteps, HalTension};
use cbrc_tests::{allocations, assert_counting, ThreadCounting};

#[global_allocator]
static GLOBAL: ThreadCounting = ThreadCounting;

#[test]
fn updates_do_not_allocate() {
    let cfg = CraneConfig::prototype();
    let (_, _, rec) = run_scenario(&cfg, &scenario("late_out_of_order").unwrap(), false).unwrap();
    let mut pp = plant_params(&cfg, Placement::Recommended, 1.0).unwrap();
    pp.load_mass_kg = cfg.load.mass_kg;
    let mut est = Estimator::new(EstimatorParams::from_plant(&pp).unwrap(), 0, rec.start_counts).unwrap();
    assert_counting();
    let before = allocations();
    let mut n = 0u64;
    for (t, counts, cmd, samples) in &rec.periods {
        for s in samples {
            let _ = est.tension(s.t_ns, s.cell, s.value_n);
            n += 1;
        }
        let _ = est.step(*t, *counts, *cmd);
        n += 1;
        let _ = est.estimate();
    }
    let after = allocations();
    eprintln!("{n} updates (with {} rollbacks), {} allocations", est.counters().rollbacks, after - before);
    assert_eq!(after, before);
}

#[test]
fn stream_messages_do_not_allocate() {
    let cfg = CraneConfig::prototype();
    let (_, _, rec) = run_scenario(&cfg, &scenario("workspace").unwrap(), false).unwrap();
    let mut pp = plant_params(&cfg, Placement::Recommended, 1.0).unwrap();
    pp.load_mass_kg = cfg.load.mass_kg;
    let mut stream = StreamEstimator::new(EstimatorParams::from_plant(&pp).unwrap()).unwrap();
    let steps_msg = |seq: u64, t_ns: u64, counts: [i64; 2], cmd: &cbrc_estimator::model::Command| HalSteps {
        t_ns,
        seq,
        steps: counts,
        commanded_alpha_rad: cmd.alpha_rad,
        commanded_dalpha_rad_s: cmd.rate_rad_s,
        commanded_ddalpha_rad_s2: cmd.accel_rad_s2,
        ..HalSteps::default()
    };
    // The first step message starts the filter (set-up, allowed to allocate).
    let (t0, c0, cmd0, _) = &rec.periods[0];
    assert!(stream.on_steps(&steps_msg(1, *t0, *c0, cmd0)).is_some());
    assert_counting();
    let before = allocations();
    let (mut published, mut samples, mut sum) = (0u64, 0u64, 0.0f64);
    // 1.504 s of periods never published (a HAL stopped for 2.5 s): the filter starts again
    // after them, in place.
    let gap = 3000..4504;
    let mut fed = 0usize;
    for (k, (t, counts, cmd, cells)) in rec.periods.iter().enumerate().skip(1) {
        if gap.contains(&k) {
            continue;
        }
        fed += 1;
        for s in cells {
            samples += 1;
            stream.on_tension(&HalTension {
                t_ns: *t,
                seq: samples,
                sample_t_ns: s.t_ns,
                cell_index: s.cell as u64,
                cable_code: cbrc_estimator::stream::cable_code(s.cable),
                tension_n: s.value_n,
                ..HalTension::default()
            });
        }
        if let Some(state) = stream.on_steps(&steps_msg(k as u64 + 1, *t, *counts, cmd)) {
            published += 1;
            sum += state.load_pos_m[0];
        }
    }
    let after = allocations();
    eprintln!("{published} states from {samples} samples, {} allocations", after - before);
    assert!(sum.is_finite());
    assert_eq!(published as usize, fed, "every step message gave a state");
    assert_eq!(stream.filter().unwrap().counters().gap_resets, 1, "the gap restarted the filter");
    assert!(samples > 1000, "{samples} samples");
    assert_eq!(after, before, "the message path allocated");
}
