//! Export of a synthesized VRD for CAD/CAM: the helical cable centreline and the planar
//! profile, as strings (no file I/O).
//!
//! The real drum winds about ten turns, which cannot lie in one plane: it is a helical
//! cone (paper §VIII). [`helix_centreline`] lifts the planar cable centreline `Q` of a
//! [`VrdProfile`] (drum frame, see [`crate::vrd`]) along the drum axis `z` by the groove
//! pitch per turn of its polar angle. The lift itself is not in the planar synthesis: the
//! small out-of-plane offset between drum groove and idle pulley it creates is the paper's
//! error source 3, neglected here as in the paper.
//!
//! Formats:
//! - [`to_csv`]: header `x_m,y_m,z_m`, one point a line, metres, shortest round-trip
//!   decimal representation.
//! - [`to_dxf`]: ASCII DXF R12 (`AC1009`), `HEADER` and `ENTITIES` sections, one 3-D
//!   `POLYLINE` with `VERTEX` entities and `SEQEND`. **Coordinates in millimetres**
//!   (R12 has no unit field; millimetres is what CAD/CAM tools assume), stated in a
//!   `999` comment.
//! - [`to_svg`]: the planar profile (drum surface and cable centreline as `<path>`s, the
//!   axis marked, a scale bar in mm); user units of the `viewBox` are millimetres, `y` up
//!   in the drum frame is drawn up.

#![warn(missing_docs)]

use crate::vrd::VrdProfile;
use std::f64::consts::TAU;
use std::fmt::Write as _;

/// Errors of the drum export.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExportError {
    /// The groove pitch is not finite, not positive, or smaller than the cable diameter
    /// `2f` (adjacent turns would overlap).
    #[error(
        "groove pitch {} m is invalid: must be finite, > 0 and >= the cable diameter {} m",
        crate::num::Num(*.pitch_m),
        crate::num::Num(*.cable_diameter_m)
    )]
    InvalidPitch {
        /// The pitch given (m per turn).
        pitch_m: f64,
        /// The cable diameter `2f` of the profile's geometry (m).
        cable_diameter_m: f64,
    },
    /// A point has a non-finite coordinate.
    #[error("point {index} has a non-finite coordinate: {point:?} m")]
    NonFinitePoint {
        /// Index of the point.
        index: usize,
        /// The point (m).
        point: [f64; 3],
    },
    /// There are no points to write (DXF needs at least two vertices).
    #[error("{points} points given, at least {min} needed")]
    TooFewPoints {
        /// Points given.
        points: usize,
        /// Minimum.
        min: usize,
    },
    /// The SVG width is zero.
    #[error("SVG width {width_px} px is invalid (must be > 0)")]
    InvalidWidth {
        /// The width given (px).
        width_px: u32,
    },
}

/// The cable centreline `Q` of `profile` in drum coordinates (m) as a helix: `x`, `y`
/// from the planar synthesis, `z = groove_pitch_m · (θ − θ_0)/(2π)` with `θ` the
/// unwrapped polar angle of `Q` (rad) and `θ_0` its first value. `groove_pitch_m` is the
/// axial advance per turn (m); it must be finite, positive and at least the cable
/// diameter `2f`. The helix is right-handed about `+z` (the polar angle grows with `α`).
pub fn helix_centreline(profile: &VrdProfile, groove_pitch_m: f64) -> Result<Vec<[f64; 3]>, ExportError> {
    let cable_diameter_m = 2.0 * profile.geometry().cable_half_thickness_m;
    if !(groove_pitch_m.is_finite() && groove_pitch_m > 0.0 && groove_pitch_m >= cable_diameter_m) {
        return Err(ExportError::InvalidPitch { pitch_m: groove_pitch_m, cable_diameter_m });
    }
    let samples = profile.samples();
    let theta0 = samples.first().map_or(0.0, |s| s.centreline_polar_angle_rad);
    let points: Vec<[f64; 3]> = samples
        .iter()
        .map(|s| {
            let [x, y] = s.centreline_m;
            [x, y, groove_pitch_m * (s.centreline_polar_angle_rad - theta0) / TAU]
        })
        .collect();
    check_finite(&points)?;
    Ok(points)
}

fn check_finite(points: &[[f64; 3]]) -> Result<(), ExportError> {
    match points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        Some(index) => Err(ExportError::NonFinitePoint { index, point: points[index] }),
        None => Ok(()),
    }
}

/// CSV text of `points` (m): header `x_m,y_m,z_m`, then one `x,y,z` line per point, each
/// number in Rust's shortest representation that parses back to the same `f64`.
pub fn to_csv(points: &[[f64; 3]]) -> Result<String, ExportError> {
    check_finite(points)?;
    let mut out = String::with_capacity(24 * (points.len() + 1));
    out.push_str("x_m,y_m,z_m\n");
    for [x, y, z] in points {
        // Writing to a String cannot fail.
        let _ = writeln!(out, "{x},{y},{z}");
    }
    Ok(out)
}

/// Appends a DXF group (code line, value line).
fn group(out: &mut String, code: u16, value: impl std::fmt::Display) {
    let _ = write!(out, "{code:>3}\n{value}\n");
}

/// Appends a DXF point as groups 10/20/30 (+ `offset`) in millimetres, given metres.
fn dxf_point(out: &mut String, offset: u16, p: [f64; 3]) {
    for (k, v) in p.iter().enumerate() {
        group(out, 10 * (k as u16 + 1) + offset, format_args!("{:.6}", v * 1000.0));
    }
}

/// Minimal ASCII DXF R12 of `points` (given in m, **written in mm**): a `HEADER` section
/// (`$ACADVER` = `AC1009`, `$EXTMIN`, `$EXTMAX`), an `ENTITIES` section with one 3-D
/// `POLYLINE` (flag 8) on layer `VRD_CENTRELINE`, one `VERTEX` (flag 32) per point and
/// `SEQEND`, then `EOF`. At least two points.
pub fn to_dxf(points: &[[f64; 3]]) -> Result<String, ExportError> {
    if points.len() < 2 {
        return Err(ExportError::TooFewPoints { points: points.len(), min: 2 });
    }
    check_finite(points)?;
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let layer = "VRD_CENTRELINE";
    let mut out = String::with_capacity(120 * (points.len() + 10));
    group(&mut out, 999, "cbrc VRD cable centreline (helix); units: millimetres");
    group(&mut out, 0, "SECTION");
    group(&mut out, 2, "HEADER");
    group(&mut out, 9, "$ACADVER");
    group(&mut out, 1, "AC1009");
    group(&mut out, 9, "$EXTMIN");
    dxf_point(&mut out, 0, lo);
    group(&mut out, 9, "$EXTMAX");
    dxf_point(&mut out, 0, hi);
    group(&mut out, 0, "ENDSEC");
    group(&mut out, 0, "SECTION");
    group(&mut out, 2, "ENTITIES");
    group(&mut out, 0, "POLYLINE");
    group(&mut out, 8, layer);
    group(&mut out, 66, 1);
    dxf_point(&mut out, 0, [0.0; 3]);
    group(&mut out, 70, 8);
    for &p in points {
        group(&mut out, 0, "VERTEX");
        group(&mut out, 8, layer);
        dxf_point(&mut out, 0, p);
        group(&mut out, 70, 32);
    }
    group(&mut out, 0, "SEQEND");
    group(&mut out, 8, layer);
    group(&mut out, 0, "ENDSEC");
    group(&mut out, 0, "EOF");
    Ok(out)
}

/// A "nice" length (1, 2 or 5 × 10ᵏ) not above `x` (> 0).
fn nice_below(x: f64) -> f64 {
    let e = 10f64.powf(x.log10().floor());
    [5.0, 2.0, 1.0].into_iter().map(|m| m * e).find(|&v| v <= x).unwrap_or(e)
}

/// Appends an SVG path through `pts` (drum frame, m), drawn in mm with `y` flipped.
fn svg_path(out: &mut String, pts: impl Iterator<Item = [f64; 2]>, style: &str) {
    out.push_str("<path d=\"");
    for (i, [x, y]) in pts.enumerate() {
        let _ = write!(out, "{}{:.4} {:.4} ", if i == 0 { "M" } else { "L" }, x * 1000.0, -y * 1000.0);
    }
    let _ = writeln!(out, "\" {style}/>");
}

/// SVG of the planar profile of `profile`, `width_px` pixels wide (height from the aspect
/// ratio): the drum surface `S` (solid) and the cable centreline `Q` (dashed) as
/// `<path>`s, the drum axis marked with a cross, and a scale bar labelled in mm. The
/// `viewBox` is fitted to the curves, the axis and the bar, in millimetres, with `y` up.
pub fn to_svg(profile: &VrdProfile, width_px: u32) -> Result<String, ExportError> {
    if width_px == 0 {
        return Err(ExportError::InvalidWidth { width_px });
    }
    let samples = profile.samples();
    // Bounding box in mm, SVG orientation (y down), including the axis at the origin.
    let (mut x0, mut y0, mut x1, mut y1) = (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
    for (index, s) in samples.iter().enumerate() {
        for [x, y] in [s.surface_m, s.centreline_m] {
            if !(x.is_finite() && y.is_finite()) {
                return Err(ExportError::NonFinitePoint { index, point: [x, y, 0.0] });
            }
            let (u, v) = (x * 1000.0, -y * 1000.0);
            x0 = x0.min(u);
            x1 = x1.max(u);
            y0 = y0.min(v);
            y1 = y1.max(v);
        }
    }
    let span = (x1 - x0).max(y1 - y0).max(1e-3);
    let margin = 0.08 * span;
    let stroke = span / 400.0;
    let font = span / 25.0;
    let bar = nice_below(0.3 * span);
    let bar_label = format!("{:.*}", (-bar.log10().floor()).max(0.0) as usize, bar);
    // Room for the scale bar and its label below the drawing.
    let (vx, vy) = (x0 - margin, y0 - margin);
    let (vw, vh) = (x1 - x0 + 2.0 * margin, y1 - y0 + 3.0 * margin + font);
    let height_px = ((f64::from(width_px) * vh / vw).round() as u32).max(1);
    let mut out = String::with_capacity(64 * samples.len() + 1024);
    let _ = writeln!(
        out,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width_px}\" height=\"{height_px}\" \
         viewBox=\"{vx:.4} {vy:.4} {vw:.4} {vh:.4}\">"
    );
    out.push_str("<title>VRD profile (drum frame, mm): surface solid, cable centreline dashed</title>\n");
    let _ = writeln!(out, "<rect x=\"{vx:.4}\" y=\"{vy:.4}\" width=\"{vw:.4}\" height=\"{vh:.4}\" fill=\"white\"/>");
    svg_path(
        &mut out,
        samples.iter().map(|s| s.surface_m),
        &format!("fill=\"none\" stroke=\"black\" stroke-width=\"{stroke:.5}\""),
    );
    svg_path(
        &mut out,
        samples.iter().map(|s| s.centreline_m),
        &format!(
            "fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"{:.5}\" stroke-dasharray=\"{:.5} {:.5}\"",
            0.7 * stroke,
            6.0 * stroke,
            3.0 * stroke
        ),
    );
    // The drum axis: a cross at the origin.
    let a = 0.03 * span;
    let _ = writeln!(
        out,
        "<path d=\"M{:.4} 0 L{a:.4} 0 M0 {:.4} L0 {a:.4}\" stroke=\"red\" stroke-width=\"{stroke:.5}\"/>",
        -a, -a
    );
    // Scale bar with end ticks and label.
    let (bx, by) = (x0, y1 + 1.5 * margin);
    let tick = 0.3 * margin;
    let _ = writeln!(
        out,
        "<path d=\"M{bx:.4} {by:.4} L{:.4} {by:.4} M{bx:.4} {:.4} L{bx:.4} {:.4} M{:.4} {:.4} L{:.4} {:.4}\" \
         stroke=\"black\" stroke-width=\"{:.5}\"/>",
        bx + bar,
        by - tick,
        by + tick,
        bx + bar,
        by - tick,
        bx + bar,
        by + tick,
        1.5 * stroke
    );
    let _ = writeln!(
        out,
        "<text x=\"{:.4}\" y=\"{:.4}\" font-size=\"{font:.4}\" font-family=\"sans-serif\" text-anchor=\"middle\">{bar_label} mm</text>",
        bx + 0.5 * bar,
        by + tick + font
    );
    out.push_str("</svg>");
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jet::Jet;
    use crate::vrd::{synthesize, DrumGeometry};

    fn profile() -> VrdProfile {
        let g = DrumGeometry { c_d_m: 0.5, pulley_radius_m: 0.015, cable_half_thickness_m: 0.0005 };
        let law = |a: f64| {
            let x = Jet::variable(a);
            x * 0.01 + x.sq() * 0.0005
        };
        synthesize(&g, law, 0.0, 20.0, 300).unwrap()
    }

    #[test]
    fn helix_rises_one_pitch_per_turn() {
        let p = profile();
        let h = helix_centreline(&p, 0.002).unwrap();
        assert_eq!(h.len(), p.samples().len());
        assert_eq!(h[0][2], 0.0);
        for (pt, s) in h.iter().zip(p.samples()) {
            assert_eq!([pt[0], pt[1]], s.centreline_m);
        }
        let turns =
            (p.samples().last().unwrap().centreline_polar_angle_rad - p.samples()[0].centreline_polar_angle_rad) / TAU;
        assert!((h.last().unwrap()[2] - 0.002 * turns).abs() < 1e-15);
        assert!(h.windows(2).all(|w| w[1][2] > w[0][2]));
        assert!(matches!(helix_centreline(&p, 0.0005), Err(ExportError::InvalidPitch { .. })));
        assert!(matches!(helix_centreline(&p, f64::NAN), Err(ExportError::InvalidPitch { .. })));
    }

    #[test]
    fn csv_round_trips_numbers() {
        let h = helix_centreline(&profile(), 0.002).unwrap();
        let csv = to_csv(&h).unwrap();
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some("x_m,y_m,z_m"));
        let parsed: Vec<[f64; 3]> = lines
            .map(|l| {
                let v: Vec<f64> = l.split(',').map(|t| t.parse().unwrap()).collect();
                [v[0], v[1], v[2]]
            })
            .collect();
        assert_eq!(parsed, h);
        assert!(matches!(to_csv(&[[0.0, f64::INFINITY, 0.0]]), Err(ExportError::NonFinitePoint { index: 0, .. })));
    }

    #[test]
    fn dxf_has_one_vertex_per_point_and_balanced_sections() {
        let h = helix_centreline(&profile(), 0.002).unwrap();
        let dxf = to_dxf(&h).unwrap();
        let lines: Vec<&str> = dxf.lines().map(str::trim).collect();
        // Group code / value pairs.
        assert_eq!(lines.len() % 2, 0);
        let pairs: Vec<(&str, &str)> = lines.chunks(2).map(|c| (c[0], c[1])).collect();
        let count = |v: &str| pairs.iter().filter(|&&(c, x)| c == "0" && x == v).count();
        assert_eq!(count("VERTEX"), h.len());
        assert_eq!(count("SECTION"), 2);
        assert_eq!(count("ENDSEC"), 2);
        assert_eq!(count("POLYLINE"), 1);
        assert_eq!(count("SEQEND"), 1);
        assert_eq!(pairs.last(), Some(&("0", "EOF")));
        // Every group code is an integer; the first vertex's coordinates are in mm.
        assert!(pairs.iter().all(|(c, _)| c.parse::<u16>().is_ok()));
        let i = pairs.iter().position(|&p| p == ("0", "VERTEX")).unwrap();
        let x: f64 = pairs[i + 2].1.parse().unwrap();
        assert_eq!(pairs[i + 2].0, "10");
        assert!((x - h[0][0] * 1000.0).abs() < 1e-6);
        assert!(matches!(to_dxf(&h[..1]), Err(ExportError::TooFewPoints { .. })));
    }

    #[test]
    fn svg_is_well_formed_enough() {
        let svg = to_svg(&profile(), 800).unwrap();
        assert!(svg.starts_with("<svg"));
        assert!(svg.ends_with("</svg>"));
        assert!(svg.contains("viewBox=\""));
        assert_eq!(svg.matches("<path").count(), 4);
        assert!(svg.contains(" mm</text>"));
        assert_eq!(svg.matches('<').count(), svg.matches('>').count());
        assert_eq!(svg.matches("<svg").count(), 1);
        assert!(matches!(to_svg(&profile(), 0), Err(ExportError::InvalidWidth { .. })));
    }

    #[test]
    fn nice_lengths() {
        for (x, want) in [(7.3, 5.0), (3.0, 2.0), (1.5, 1.0), (0.06, 0.05), (25.0, 20.0)] {
            assert!((nice_below(x) - want).abs() < 1e-12 * want, "{x}");
        }
    }
}
