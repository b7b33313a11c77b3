//! The drawing itself, generic over the plotters backend (PNG bitmap or SVG).

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{FONT, Figure};
use swarmgear_model::Vec3;

/// Longest series drawn: longer traces are decimated evenly (the figure cannot show more).
const MAX_POINTS: usize = 2000;

type Res = Result<(), String>;

pub(crate) fn figure<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, figure: &Figure<'_>) -> Res {
    root.fill(&WHITE).map_err(s)?;
    match figure {
        Figure::Swarm { run, title } => swarm(root, run, title),
        Figure::Walk { walk, cfg, title } => walk_fig(root, walk, cfg, title),
    }
}

fn s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// The palette's `i`-th colour (cycling), shared by every plot of the CLI.
pub(crate) fn colour(i: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(23, 190, 207),
    ];
    C[i % C.len()]
}

fn decimate<T: Copy>(v: &[T]) -> impl Iterator<Item = T> + Clone + '_ {
    let step = v.len().div_ceil(MAX_POINTS).max(1);
    v.iter().copied().step_by(step)
}

fn range(values: impl Iterator<Item = f64>, pad_frac: f64) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * pad_frac).max(0.05);
    (lo - pad)..(hi + pad)
}

fn swarm<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &swarmgear_model::swarm::SwarmRun,
    title: &str,
) -> Res {
    let root = root.titled(title, (FONT, 22)).map_err(s)?;
    let panels = root.split_evenly((1, 3));
    let n = run.positions.len();
    let all = || run.leader.iter().chain(run.positions.iter().flatten()).chain(run.anchors.iter().flatten());

    // XY trajectories against anchors.
    let mut xy = ChartBuilder::on(&panels[0])
        .caption("XY trajectories", (FONT, 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(range(all().map(|p| p.x), 0.08), range(all().map(|p| p.y), 0.08))
        .map_err(s)?;
    xy.configure_mesh().x_desc("x [m]").y_desc("y [m]").label_style((FONT, 12)).draw().map_err(s)?;
    xy.draw_series(LineSeries::new(decimate(&run.leader).map(|p| (p.x, p.y)), BLACK.stroke_width(2)))
        .map_err(s)?
        .label("leader")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(2)));
    for i in 0..n {
        let c = colour(i);
        xy.draw_series(DashedLineSeries::new(
            decimate(&run.anchors[i]).map(|p| (p.x, p.y)),
            4,
            3,
            c.mix(0.6).stroke_width(1),
        ))
        .map_err(s)?
        .label(format!("anchor {}", i + 1))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.mix(0.6)));
        xy.draw_series(LineSeries::new(decimate(&run.positions[i]).map(|p| (p.x, p.y)), c.stroke_width(2)))
            .map_err(s)?
            .label(format!("follower {}", i + 1))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    if n <= 6 {
        xy.configure_series_labels()
            .label_font((FONT, 11))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(s)?;
    }

    // Tracking error (against the anchor) over time.
    let errors: Vec<Vec<(f64, f64)>> = (0..n)
        .map(|i| {
            run.times
                .iter()
                .zip(run.positions[i].iter().zip(&run.anchors[i]))
                .map(|(&t, (p, a))| (t, (p - a).norm()))
                .collect()
        })
        .collect();
    let t_range = range(run.times.iter().copied(), 0.0);
    let e_max = errors.iter().flatten().map(|e| e.1).fold(0.0, f64::max).max(0.01) * 1.1;
    let mut err = ChartBuilder::on(&panels[1])
        .caption("error to anchor over time", (FONT, 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(t_range.clone(), 0.0..e_max)
        .map_err(s)?;
    err.configure_mesh().x_desc("t [s]").y_desc("|error| [m]").label_style((FONT, 12)).draw().map_err(s)?;
    for (i, e) in errors.iter().enumerate() {
        let c = colour(i);
        err.draw_series(LineSeries::new(decimate(e), c.stroke_width(1)))
            .map_err(s)?
            .label(format!("error follower {}", i + 1))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c));
    }
    if n <= 6 {
        err.configure_series_labels()
            .label_font((FONT, 11))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(s)?;
    }

    // Speeds: the leader's against the followers' mean (the paper's velocity figure).
    let leader_speed = speeds(&run.times, &run.leader);
    let mean_speed: Vec<(f64, f64)> = run
        .times
        .iter()
        .enumerate()
        .map(|(k, &t)| (t, run.velocities.iter().map(|v| v[k].xy().norm()).sum::<f64>() / n as f64))
        .collect();
    let v_max = leader_speed.iter().chain(&mean_speed).map(|p| p.1).fold(0.0, f64::max).max(0.05) * 1.1;
    let mut sp = ChartBuilder::on(&panels[2])
        .caption("horizontal speed over time", (FONT, 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(t_range, 0.0..v_max)
        .map_err(s)?;
    sp.configure_mesh().x_desc("t [s]").y_desc("speed [m/s]").label_style((FONT, 12)).draw().map_err(s)?;
    sp.draw_series(LineSeries::new(decimate(&leader_speed), BLACK.stroke_width(2)))
        .map_err(s)?
        .label("leader speed")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(2)));
    let c = colour(3);
    sp.draw_series(LineSeries::new(decimate(&mean_speed), c.stroke_width(2)))
        .map_err(s)?
        .label("mean follower speed")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    sp.configure_series_labels()
        .label_font((FONT, 11))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(s)?;
    Ok(())
}

fn speeds(times: &[f64], p: &[Vec3]) -> Vec<(f64, f64)> {
    (0..times.len())
        .map(|k| {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(times.len() - 1));
            let dt = times[b] - times[a];
            (times[k], if dt > 0.0 { (p[b] - p[a]).xy().norm() / dt } else { 0.0 })
        })
        .collect()
}

fn walk_fig<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    walk: &swarmgear_model::walker::WalkResult,
    cfg: &swarmgear_model::walker::WalkerConfig,
    title: &str,
) -> Res {
    let root = root.titled(title, (FONT, 22)).map_err(s)?;
    let (top, strip) = root.split_vertically(root.dim_in_pixel().1.saturating_sub(150));
    let panels = top.split_evenly((1, 2));
    contact_phases(&strip, walk)?;
    // Feet in the body frame from the realised joint angles: the loops the gait draws.
    let feet: Vec<Vec<(f64, f64)>> = (0..4)
        .map(|leg| {
            walk.joints
                .iter()
                .filter_map(|q| cfg.robot.foot_position(leg, &q[leg]).ok())
                .map(|p| (p.x, p.z))
                .collect()
        })
        .collect();
    let mut ft = ChartBuilder::on(&panels[0])
        .caption("foot trajectories (body frame, side view)", (FONT, 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(
            range(feet.iter().flatten().map(|p| p.0), 0.08),
            range(feet.iter().flatten().map(|p| p.1), 0.15),
        )
        .map_err(s)?;
    ft.configure_mesh().x_desc("x [m]").y_desc("z [m]").label_style((FONT, 12)).draw().map_err(s)?;
    for (leg, f) in feet.iter().enumerate() {
        let c = colour(leg);
        ft.draw_series(LineSeries::new(decimate(f), c.stroke_width(2)))
            .map_err(s)?
            .label(format!("foot leg {leg}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    ft.configure_series_labels()
        .label_font((FONT, 11))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(s)?;

    let body: Vec<(f64, f64)> = walk.body.iter().map(|b| (b.position.x, b.position.y)).collect();
    let x_end = body.iter().map(|p| p.0).fold(0.0, f64::max);
    let mut bp = ChartBuilder::on(&panels[1])
        .caption("body path against the commanded line", (FONT, 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(
            range(body.iter().map(|p| p.0), 0.05),
            range(body.iter().map(|p| p.1).chain([0.0]), 0.5),
        )
        .map_err(s)?;
    bp.configure_mesh().x_desc("x [m]").y_desc("y [m]").label_style((FONT, 12)).draw().map_err(s)?;
    bp.draw_series(DashedLineSeries::new([(0.0, 0.0), (x_end, 0.0)], 5, 4, BLACK.stroke_width(1)))
        .map_err(s)?
        .label("commanded line")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK));
    let c = colour(0);
    bp.draw_series(LineSeries::new(decimate(&body), c.stroke_width(2)))
        .map_err(s)?
        .label("body path")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    bp.configure_series_labels()
        .label_font((FONT, 11))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(s)?;
    Ok(())
}

/// The gait diagram: one bar per leg over the time its foot is on the ground (the schedule's
/// stance for the kinematic walker, the measured contact for the physics walker).
fn contact_phases<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    walk: &swarmgear_model::walker::WalkResult,
) -> Res {
    let t_end = walk.body.last().map_or(1.0, |b| b.t).max(1e-9);
    let mut ch = ChartBuilder::on(area)
        .caption("contact phases (foot on the ground)", (FONT, 14))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_end, -0.5..3.5)
        .map_err(s)?;
    ch.configure_mesh()
        .x_desc("t [s]")
        .y_desc("leg")
        .y_labels(4)
        .disable_y_mesh()
        .label_style((FONT, 11))
        .draw()
        .map_err(s)?;
    for leg in 0..4 {
        let c = colour(leg);
        // Runs of consecutive contact samples as bars.
        let mut bars = Vec::new();
        let mut start: Option<f64> = None;
        for (b, st) in walk.body.iter().zip(&walk.stance) {
            match (st[leg], start) {
                (true, None) => start = Some(b.t),
                (false, Some(t0)) => {
                    bars.push((t0, b.t));
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(t0) = start {
            bars.push((t0, t_end));
        }
        let y = leg as f64;
        ch.draw_series(
            bars.into_iter().map(|(a, b)| Rectangle::new([(a, y - 0.3), (b, y + 0.3)], c.filled())),
        )
        .map_err(s)?;
    }
    Ok(())
}
