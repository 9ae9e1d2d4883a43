//! No allocation per update: a counting global allocator around step and tension calls.

use cbrc_estimator::eval::{plant_params, run_scenario, scenario, Placement};
use cbrc_estimator::filter::Estimator;
use cbrc_estimator::model::EstimatorParams;
use cbrc_model::config::CraneConfig;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        System.realloc(p, l, n)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn updates_do_not_allocate() {
    let cfg = CraneConfig::prototype();
    let (_, _, rec) = run_scenario(&cfg, &scenario("late_out_of_order").unwrap(), false).unwrap();
    let mut pp = plant_params(&cfg, Placement::Recommended, 1.0).unwrap();
    pp.load_mass_kg = cfg.load.mass_kg;
    let mut est = Estimator::new(EstimatorParams::from_plant(&pp).unwrap(), 0, rec.start_counts).unwrap();
    let before = ALLOCS.load(Ordering::Relaxed);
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
    let after = ALLOCS.load(Ordering::Relaxed);
    eprintln!("{n} updates (with {} rollbacks), {} allocations", est.counters().rollbacks, after - before);
    assert_eq!(after, before);
}
