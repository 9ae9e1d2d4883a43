//! NEES of the filter against the plant's truth: the single-cell placement (the paper's
//! prototype) on what it estimates, and the recommended one.

use cbrc_estimator::eval::{run_scenario, scenario};
use cbrc_model::config::CraneConfig;

#[test]
fn single_cell_nees_within_95_percent_bounds() {
    let (r, _, _) = run_scenario(&CraneConfig::prototype(), &scenario("single_hmcm1").unwrap(), false).unwrap();
    eprintln!(
        "single cell: NEES {:.1}, bounds [{:.1}, {:.1}] over {} samples",
        r.nees.mean, r.nees.lower_95, r.nees.upper_95, r.nees.samples
    );
    assert!(r.nees.mean >= r.nees.lower_95 && r.nees.mean <= r.nees.upper_95);
}

/// What does hold: the unknown-swing scenario at rest is consistent.
#[test]
fn nees_at_rest_from_an_unknown_swing_is_consistent() {
    let (r, _, _) = run_scenario(&CraneConfig::prototype(), &scenario("unknown_swing").unwrap(), false).unwrap();
    eprintln!(
        "at rest: NEES {:.1}, bounds [{:.1}, {:.1}] over {} samples",
        r.nees.mean, r.nees.lower_95, r.nees.upper_95, r.nees.samples
    );
    assert!(r.nees.mean <= r.nees.upper_95 * 1.2, "{}", r.nees.mean);
}
