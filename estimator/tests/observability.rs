//! The observability report for the recommended placement and for one cell (the prototype's).

use cbrc_estimator::model::EstimatorParams;
use cbrc_estimator::observability::{report, Observability};
use cbrc_model::config::CraneConfig;
use cbrc_model::plant::CableId;

fn params() -> EstimatorParams {
    EstimatorParams::from_config(&CraneConfig::prototype(), Vec::new())
}

const H1: CableId = CableId { module: 1, cable: 1 };
const H3: CableId = CableId { module: 3, cable: 1 };

#[test]
fn recommended_placement_observes_swings_and_mass() {
    let r = report(&params(), &[H1, H3], 10.0).unwrap();
    eprintln!("{}", r.text());
    assert!(r.unobservable().is_empty(), "{:?}", r.unobservable());
    for name in ["frame_swing_psi", "frame_swing_rate", "load_swing_phi", "load_swing_rate", "load_mass"] {
        let s = r.states.iter().find(|s| s.name == name).unwrap();
        assert_eq!(s.verdict, Observability::Observable, "{name}");
    }
}

#[test]
fn one_cell_on_hmcm3_cannot_see_the_y_axis() {
    let r = report(&params(), &[H3], 10.0).unwrap();
    eprintln!("{}", r.text());
    let un = r.unobservable();
    assert!(un.contains(&"alpha_y") && un.contains(&"step_offset_y"), "{un:?}");
    let phi = r.states.iter().find(|s| s.name == "load_swing_phi").unwrap();
    assert_ne!(phi.verdict, Observability::Observable, "the load's y swing is second order on HMCM 3");
    // At rest it is not seen at all (linearized): the prior stays.
    assert!(phi.sigma_per_point[0] > 100.0 * phi.accuracy);
}

#[test]
fn one_cell_on_hmcm1_mixes_the_two_swings() {
    let r = report(&params(), &[H1], 10.0).unwrap();
    eprintln!("{}", r.text());
    assert!(r.unobservable().contains(&"alpha_x"), "{:?}", r.unobservable());
    for name in ["frame_swing_psi", "load_swing_phi"] {
        let s = r.states.iter().find(|s| s.name == name).unwrap();
        // Both pendulums are 0.5 m long: at rest one cell sees one signal at one frequency.
        assert!(s.sigma_per_point[0] > 10.0 * s.accuracy, "{name}: {:?}", s.sigma_per_point);
    }
    let m = r.states.iter().find(|s| s.name == "load_mass").unwrap();
    assert_eq!(m.verdict, Observability::Observable);
}

#[test]
fn no_cell_observes_nothing_but_counts() {
    let r = report(&params(), &[], 5.0).unwrap();
    let un = r.unobservable();
    assert!(un.contains(&"load_mass") && un.contains(&"load_swing_phi") && un.contains(&"frame_swing_psi"));
}
