//! The estimator's speed: at least 1,000,000 updates per second on one core in an optimized
//! build (`cargo test --release`); a debug-profile run only checks that it runs.

#[test]
fn updates_per_second() {
    let u = cbrc_estimator::eval::bench_updates_per_s().unwrap();
    let optimized = !cfg!(debug_assertions);
    eprintln!("{u:.0} updates/s on one core ({} build)", if optimized { "optimized" } else { "debug" });
    if optimized {
        assert!(u >= 1e6, "{u} updates/s");
    } else {
        assert!(u >= 1e4, "{u} updates/s");
    }
}
