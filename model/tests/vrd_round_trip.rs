//! The round trip of DESIGN.md §3.4 on the prototype's own wound-cable law:
//! synthesize the VRD from `g(α)` of the HMCM, run the direct kinematics of eq. (5)
//! on nothing but the synthesized surface points, and get `g(α)` back.

use cbrc_model::hmcm::{ArcModel, Hmcm};
use cbrc_model::jet::Jet;
use cbrc_model::vrd::{feasible_range, round_trip, synthesize, DrumGeometry, VrdError};

fn law(g: Hmcm, arcs: ArcModel) -> impl Fn(f64) -> Jet {
    move |a| g.wound_cable(a, arcs).unwrap_or(Jet { v: f64::NAN, d1: f64::NAN, d2: f64::NAN })
}

fn working_alpha_range(g: &Hmcm, arcs: ArcModel) -> (f64, f64) {
    (g.inverse_kinematics(0.35, arcs).unwrap().v, g.inverse_kinematics(-0.35, arcs).unwrap().v)
}

#[test]
fn round_trip_within_1e_6_with_and_without_pulley_radius_and_thickness() {
    let g = Hmcm::PROTOTYPE;
    for arcs in [ArcModel::Neglected, ArcModel::Exact] {
        let (a0, a1) = working_alpha_range(&g, arcs);
        for (r, f) in [(0.0, 0.0), (0.015, 0.0005)] {
            let drum = DrumGeometry { c_d_m: g.c_d_m, pulley_radius_m: r, cable_half_thickness_m: f };
            let rt = round_trip(&drum, law(g, arcs), a0, a1, 4000).unwrap();
            assert!(rt.max_rel_err <= 1e-6, "{arcs:?} r={r} f={f}: {}", rt.max_rel_err);
            assert!(rt.wound_m > 0.4, "{arcs:?}: wound {}", rt.wound_m);
            // Working-range drum of the prototype: a few mm to about 3 cm radius.
            let (rmin, rmax) = rt.radius_range_m;
            assert!(rmin > 0.002 && rmax < 0.035, "radius {rmin}..{rmax}");
        }
    }
}

#[test]
fn the_feasible_range_covers_the_working_range_and_excludes_the_span_start() {
    let g = Hmcm::PROTOTYPE;
    let drum = DrumGeometry { c_d_m: 0.5, pulley_radius_m: 0.015, cable_half_thickness_m: 0.0005 };
    let (a0, a1) = working_alpha_range(&g, ArcModel::Exact);
    let fr = feasible_range(&drum, law(g, ArcModel::Exact), 0.0, g.alpha_max_rad(ArcModel::Exact), 20_000).unwrap();
    let (lo, hi) = fr.containing(a0, a1).expect("working range feasible");
    // Near α = 0 the lever arm g' exceeds c_d: the radius grows without bound there.
    assert!(lo > 0.0 && lo < a0 && hi > a1);
    assert!(g.wound_cable(lo * 0.5, ArcModel::Exact).unwrap().d1 > 0.1);
}

#[test]
fn a_drum_wider_than_c_d_is_refused() {
    // A large CRD makes the VRD's lever arm g' exceed c_d inside the working range.
    let g = Hmcm { crd_radius_m: 0.2, ..Hmcm::PROTOTYPE };
    let drum = DrumGeometry { c_d_m: 0.5, pulley_radius_m: 0.015, cable_half_thickness_m: 0.0005 };
    let (a0, a1) = working_alpha_range(&g, ArcModel::Exact);
    let err = synthesize(&drum, law(g, ArcModel::Exact), a0, a1, 500).unwrap_err();
    assert!(matches!(err, VrdError::Infeasible { .. }), "{err}");
    assert!(err.to_string().contains("rad"), "{err}");
}
