//! `studies show --plot FILE.png|svg`: a study's convergence (its best objective at each
//! improving evaluation, drawn as the step curve it is), in the style of `crate::plot`: the
//! same embedded font (registered by `crate::plot`), palette, margins and sizes.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use swarmgear_store::ConvergencePoint;

use crate::plot::{Drawing, FONT, Format, PlotError};

/// Draws `points` into `path` (PNG or SVG by the extension).
pub(super) fn convergence(path: &Path, points: &[ConvergencePoint], title: &str) -> Result<(), PlotError> {
    Format::of(path)?;
    if points.is_empty() {
        return Err(PlotError::Empty { path: path.to_owned(), what: "the convergence (no finite trial)" });
    }
    crate::plot::render(path, (900, 520), &Convergence { points, title })
}

struct Convergence<'a> {
    points: &'a [ConvergencePoint],
    title: &'a str,
}

impl Drawing for Convergence<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        draw(root, self.points, self.title)
    }
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    points: &[ConvergencePoint],
    title: &str,
) -> Result<(), String> {
    let line = crate::plot::colour(0);
    let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(s)?;
    let last = points.last().map_or(1, |p| p.evaluation);
    let x_max = (last as f64 * 1.05).max(last as f64 + 1.0);
    let (lo, hi) = points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
        (lo.min(p.best_objective), hi.max(p.best_objective))
    });
    let pad = ((hi - lo) * 0.08).max(hi.abs().max(1e-9) * 0.01);
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FONT, 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max, (lo - pad)..(hi + pad))
        .map_err(s)?;
    chart
        .configure_mesh()
        .x_desc("evaluation")
        .y_desc("best objective")
        .label_style((FONT, 12))
        .draw()
        .map_err(s)?;
    // Steps: the best holds from one improvement to the next.
    let mut steps = Vec::with_capacity(points.len() * 2);
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            steps.push((p.evaluation as f64, points[i - 1].best_objective));
        }
        steps.push((p.evaluation as f64, p.best_objective));
    }
    steps.push((last as f64, points[points.len() - 1].best_objective));
    chart.draw_series(LineSeries::new(steps, line.stroke_width(2))).map_err(s)?;
    chart
        .draw_series(
            points.iter().map(|p| Circle::new((p.evaluation as f64, p.best_objective), 3, line.filled())),
        )
        .map_err(s)?;
    Ok(())
}
