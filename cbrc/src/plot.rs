//! Line plots as SVG (plotters), labelled axes with units.

use anyhow::{Context, Result};
use plotters::prelude::*;
use std::path::Path;

/// One named curve.
pub struct Series {
    /// Legend label.
    pub name: String,
    /// Points `(x, y)`.
    pub points: Vec<(f64, f64)>,
}

/// A line plot: title, axis labels (with units) and curves.
pub struct LinePlot<'a> {
    /// Title above the plot.
    pub title: &'a str,
    /// X-axis label, with unit.
    pub x_label: &'a str,
    /// Y-axis label, with unit.
    pub y_label: &'a str,
    /// The curves.
    pub series: Vec<Series>,
}

fn bounds(series: &[Series], pick: impl Fn(&(f64, f64)) -> f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in series.iter().flat_map(|s| s.points.iter()).map(pick).filter(|v| v.is_finite()) {
        lo = lo.min(p);
        hi = hi.max(p);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 * (1.0 + hi.abs()) {
        return (lo - 0.5 - lo.abs() * 0.05, hi + 0.5 + hi.abs() * 0.05);
    }
    let pad = 0.04 * (hi - lo);
    (lo - pad, hi + pad)
}

impl LinePlot<'_> {
    /// Renders the plot to the SVG file `path` as an output of a command: the file whole or as
    /// it was ([`crate::outputs::write_output`]).
    pub fn write_svg_output(&self, path: &Path) -> Result<()> {
        crate::outputs::write_output(path, || self.write_svg(path))
    }

    /// Renders the plot to an SVG file.
    pub fn write_svg(&self, path: &Path) -> Result<()> {
        let root = SVGBackend::new(path, (900, 560)).into_drawing_area();
        self.draw(&root)
            .map_err(|e| crate::SystemError(format!("cannot draw {}: {}", path.display(), plot_error(&e))))?;
        root.present()
            .map_err(|e| crate::SystemError(format!("cannot write {}: {}", path.display(), plot_error(&e))))?;
        drop(root);
        std::fs::metadata(path).with_context(|| format!("plot {} was not written", path.display()))?;
        Ok(())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, plotters::coord::Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let (x0, x1) = bounds(&self.series, |p| p.0);
        let (y0, y1) = bounds(&self.series, |p| p.1);
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, ("sans-serif", 22))
            .margin(14)
            .x_label_area_size(48)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc(self.x_label)
            .y_desc(self.y_label)
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, s) in self.series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(s.points.iter().copied(), color.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(s.name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
        if self.series.len() > 1 || self.series.iter().any(|s| !s.name.is_empty()) {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

/// A plotters error without its two layers of "backend error: Drawing backend error: ".
fn plot_error(e: &impl std::fmt::Display) -> String {
    let text = e.to_string();
    let mut rest = text.as_str();
    for prefix in ["backend error: ", "Drawing backend error: "] {
        rest = rest.strip_prefix(prefix).unwrap_or(rest);
    }
    rest.to_string()
}
