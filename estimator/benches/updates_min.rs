//! The estimator's updates per second as the fastest of many passes over the recorded inputs of
//! the `workspace` scenario (the input of [`cbrc_estimator::eval::bench_updates_per_s`]): on a
//! shared, loaded machine the fastest pass is the one least disturbed, so two builds compare
//! by it where a mean or a best of three would not. Also the estimates' checksum, to check that
//! a change left the results bit for bit the same.
//! `cargo bench -p cbrc-estimator --bench updates_min [-- PASSES]`.

use cbrc_estimator::eval::{feed_recording, updates_bench_input};
use cbrc_estimator::filter::Estimator;

fn main() {
    let passes: usize = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(40);
    let (ep, rec) = updates_bench_input().expect("the workspace scenario");
    let run = |check: bool| {
        let mut est = Estimator::new(ep.clone(), 0, rec.start_counts).unwrap();
        let mut checksum = 0u64;
        let updates = feed_recording(&mut est, &rec, |est| {
            if check {
                let e = est.estimate();
                for v in e.alpha_rad.iter().chain(&e.swing_rad).chain(&e.sigma).chain(&e.load_pos_m) {
                    checksum = (checksum ^ v.to_bits()).wrapping_mul(0x0000_0100_0000_01b3);
                }
            }
        });
        (updates, checksum)
    };
    let (updates, checksum) = run(true);
    let mut best = f64::INFINITY;
    let mut walls = Vec::with_capacity(passes);
    for _ in 0..passes {
        let t0 = std::time::Instant::now();
        std::hint::black_box(run(false));
        let wall = t0.elapsed().as_secs_f64();
        walls.push(wall);
        best = best.min(wall);
    }
    walls.sort_by(f64::total_cmp);
    println!(
        "{updates} updates: fastest of {passes} passes {:.0} updates/s ({:.1} ns each), median {:.0} updates/s; \
         checksum {checksum:016x}",
        updates as f64 / best,
        best / updates as f64 * 1e9,
        updates as f64 / walls[passes / 2],
    );
}
