//! `bench --plot FILE.png|svg`: the five curves side by side on log–log axes — the swarm
//! simulator's time per follower-step, the safety filter's time per step (decomposed, and the
//! all-in-one QP where it was measured, dashed), slot placement's time per solve (working set,
//! and the full QP dashed), a candidate's (or fleet's) time in lanes for the paper square, a ring
//! of ten and the robust tuning's fleets (one at a time dashed), and a multi-start tuning's time
//! per evaluation with its starts in lock-step (each evaluation alone dashed) — drawn by
//! `crate::plot::render` in its font and palette, each panel's legend above its data.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::BenchReport;
use crate::plot::{Drawing, FONT, Format, PlotError, colour};

/// One line of a panel.
struct Line {
    label: String,
    points: Vec<(f64, f64)>,
    dashed: bool,
}

/// Draws the report's curves into `path` (PNG or SVG by the extension).
pub(super) fn curves(path: &Path, report: &BenchReport) -> Result<(), PlotError> {
    Format::of(path)?;
    let panels = panels(report);
    if panels.iter().all(|(_, _, _, lines)| lines.iter().all(|l| l.points.is_empty())) {
        return Err(PlotError::Empty { path: path.to_owned(), what: "every curve" });
    }
    crate::plot::render(path, (2500, 500), &Curves(panels))
}

/// (title, x label, y label, lines) of each panel.
type Panel = (&'static str, &'static str, &'static str, Vec<Line>);

struct Curves([Panel; 5]);

impl Drawing for Curves {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        draw(root, &self.0)
    }
}

/// The panels of `report`.
fn panels(report: &BenchReport) -> [Panel; 5] {
    let mut swarm: Vec<Line> = Vec::new();
    for p in &report.swarm_curve {
        let label = format!("{} {}", p.shape, p.links);
        match swarm.iter_mut().find(|l| l.label == label) {
            Some(l) => l.points.push((p.followers as f64, p.ns_per_follower_step)),
            None => swarm.push(Line {
                label,
                points: vec![(p.followers as f64, p.ns_per_follower_step)],
                dashed: false,
            }),
        }
    }
    let mut filter: Vec<Line> = Vec::new();
    for p in &report.safety_filter_curve {
        for (label, value, dashed) in [
            (p.scenario.to_owned(), Some(p.us_per_step), false),
            (format!("{} decentralised", p.scenario), Some(p.decentralized_us_per_step), false),
            (format!("{} all-in-one", p.scenario), p.all_in_one_us_per_step, true),
        ] {
            let Some(v) = value else { continue };
            match filter.iter_mut().find(|l| l.label == label) {
                Some(l) => l.points.push((p.followers as f64, v)),
                None => filter.push(Line { label, points: vec![(p.followers as f64, v)], dashed }),
            }
        }
    }
    let slot_line = |label: &str, value: fn(&super::SlotPoint) -> f64, dashed| Line {
        label: label.into(),
        points: report.slot_placement_curve.iter().map(|p| (p.followers as f64, value(p))).collect(),
        dashed,
    };
    let slots = vec![
        slot_line("working set", |p| p.seconds, false),
        slot_line("full QP", |p| p.full_qp_seconds, true),
    ];
    type Batch = [super::batch_curve::BatchPoint];
    let batch_line =
        |label: &str, curve: &Batch, per_s: fn(&super::batch_curve::BatchPoint) -> f64, dashed| Line {
            label: label.into(),
            points: curve.iter().map(|p| (p.candidates as f64, 1e6 / per_s(p))).collect(),
            dashed,
        };
    let (square, ring) = (&report.candidate_batch_curve[..], &report.coupled_batch_curve[..]);
    let mut batch = vec![
        batch_line("paper square in lanes", square, |p| p.lanes_per_s, false),
        batch_line("paper square one at a time", square, |p| p.one_at_a_time_per_s, true),
        batch_line("ring of 10 in lanes", ring, |p| p.lanes_per_s, false),
        batch_line("ring of 10 one at a time", ring, |p| p.one_at_a_time_per_s, true),
        batch_line("noisy square in lanes", &report.noisy_batch_curve, |p| p.lanes_per_s, false),
        batch_line("noisy square one at a time", &report.noisy_batch_curve, |p| p.one_at_a_time_per_s, true),
    ];
    // A robust tuning's fleets at one candidate: fleets per batch on the same axes.
    for p in &report.fleet_batch_curve {
        for (way, per_s, dashed) in
            [("in lanes", p.lanes_per_s, false), ("alone", p.one_at_a_time_per_s, true)]
        {
            let label = format!("{} {way}", p.scenario);
            match batch.iter_mut().find(|l| l.label == label) {
                Some(l) => l.points.push((p.fleets as f64, 1e6 / per_s)),
                None => batch.push(Line { label, points: vec![(p.fleets as f64, 1e6 / per_s)], dashed }),
            }
        }
    }
    // Whole multi-start tunings: x the starts (one point per start per round), µs per evaluation.
    let mut starts: Vec<Line> = Vec::new();
    for p in &report.multistart_curve {
        for (way, per_s, dashed) in
            [("in lock-step", p.lanes_per_s, false), ("alone", p.one_at_a_time_per_s, true)]
        {
            let label = format!("{} {way}, {} thread(s)", p.scenario, p.threads);
            match starts.iter_mut().find(|l| l.label == label) {
                Some(l) => l.points.push((p.starts as f64, 1e6 / per_s)),
                None => starts.push(Line { label, points: vec![(p.starts as f64, 1e6 / per_s)], dashed }),
            }
        }
    }
    [
        ("swarm simulator", "followers", "ns per follower-step", swarm),
        ("safety filter", "followers", "µs per control step", filter),
        ("slot placement", "followers", "s per solve", slots),
        ("candidates at once", "candidates (fleets) per batch", "µs per candidate (fleet)", batch),
        ("multi-start Nelder–Mead", "starts", "µs per evaluation", starts),
    ]
}

/// Height of the plotting area the legends share, px (the panel's 500 less caption and labels),
/// and of one legend row.
const PLOT_PX: f64 = 400.0;
const LEGEND_ROW_PX: f64 = 16.0;

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, panels: &[Panel; 5]) -> Result<(), String> {
    let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(s)?;
    for (area, (title, x_label, y_label, lines)) in root.split_evenly((1, 5)).iter().zip(panels) {
        let all: Vec<(f64, f64)> =
            lines.iter().flat_map(|l| l.points.iter().copied()).filter(|&(_, y)| y > 0.0).collect();
        if all.is_empty() {
            continue;
        }
        let (x_lo, x_hi) = all.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), p| (lo.min(p.0), hi.max(p.0)));
        let (y_lo, y_hi) = all.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
        // Room above the data for the legend (the upper fraction `f` of a log axis).
        let (y_lo, y_hi) = (y_lo / 2.0, y_hi * 2.0);
        let f = (lines.len() as f64 * LEGEND_ROW_PX / PLOT_PX).min(0.6);
        let y_hi = y_hi * (y_hi / y_lo).powf(f / (1.0 - f));
        let mut chart = ChartBuilder::on(area)
            .caption(*title, (FONT, 18))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d((x_lo / 1.5..x_hi * 1.5).log_scale(), (y_lo..y_hi).log_scale())
            .map_err(s)?;
        chart
            .configure_mesh()
            .x_desc(*x_label)
            .y_desc(*y_label)
            .x_labels(5)
            .y_labels(10)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style((FONT, 12))
            .draw()
            .map_err(s)?;
        for (k, line) in lines.iter().enumerate() {
            let color = colour(k);
            let points: Vec<(f64, f64)> = line.points.iter().copied().filter(|&(_, y)| y > 0.0).collect();
            let style = color.stroke_width(2);
            let series = if line.dashed {
                chart.draw_series(DashedLineSeries::new(points.clone(), 6, 4, style)).map_err(s)?
            } else {
                chart.draw_series(LineSeries::new(points.clone(), style)).map_err(s)?
            };
            series
                .label(line.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, color.filled()))).map_err(s)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK.mix(0.3))
            .label_font((FONT, 11))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(s)?;
    }
    Ok(())
}

/// A log axis' tick: whole numbers without decimals, small ones with three significant digits.
fn tick(v: &f64) -> String {
    if *v >= 10.0 {
        format!("{v:.0}")
    } else {
        format!("{}", format!("{v:.3e}").parse::<f64>().unwrap_or(*v))
    }
}
