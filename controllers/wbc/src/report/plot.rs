//! The figures: a balancing run's six panels (what the thesis's figures show) and the
//! time-series panel every figure of `wbc` is made of.

use std::path::Path;

use anyhow::Result;
use controllers::contact::ContactPatch;

use super::log::Log;

/// The run's figure (SVG): CoM tracking, the CoPs inside the feet, the momentum error, the
/// joint-error norm, the torques and the contact forces; the caption names the run, its
/// commit and its seed.
pub fn plot_svg(path: &Path, log: &Log, patches: &[ContactPatch], caption: &str) -> Result<()> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (1500, 1000)).into_drawing_area();
    root.fill(&WHITE)?;
    let (title, body) = root.split_vertically(40);
    title.draw(&Text::new(caption.to_string(), (10, 12), ("sans-serif", 16).into_font()))?;
    let panels = body.split_evenly((2, 3));
    let s = &log.samples;
    let t_max = s.last().map_or(1.0, |x| x.t).max(1e-3);
    let t0 = s.first().map_or(0.0, |x| x.t);
    let colors = [RED, BLUE, GREEN, MAGENTA, CYAN, BLACK];
    let series = |area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
                  title: &str,
                  ylabel: &str,
                  lines: Vec<(String, Vec<(f64, f64)>)>|
     -> Result<()> { time_series_panel(area, title, ylabel, (t0, t_max), lines, &colors, true) };
    // 1. CoM tracking (the axis that moves most).
    let axis = (0..3)
        .max_by(|&a, &b| {
            let span = |k: usize| {
                s.iter().map(|x| x.com_ref[k]).fold(f64::NEG_INFINITY, f64::max)
                    - s.iter().map(|x| x.com_ref[k]).fold(f64::INFINITY, f64::min)
            };
            span(a).total_cmp(&span(b))
        })
        .unwrap_or(1);
    let name = ["x", "y", "z"][axis];
    series(
        &panels[0],
        &format!("CoM {name}: tracking"),
        "m",
        vec![
            (format!("CoM {name}"), s.iter().map(|x| (x.t, x.com[axis])).collect()),
            (format!("reference {name}"), s.iter().map(|x| (x.t, x.com_ref[axis])).collect()),
        ],
    )?;
    // 2. The CoPs in each foot's contact frame, inside the foot's rectangle.
    {
        let area = &panels[1];
        let (mut x0, mut x1, mut y0, mut y1) = (-0.06, 0.11, -0.045, 0.045);
        for p in patches {
            x0 = f64::min(x0, -p.x.0 - 0.005);
            x1 = f64::max(x1, p.x.1 + 0.005);
            y0 = f64::min(y0, -p.y.0 - 0.005);
            y1 = f64::max(y1, p.y.1 + 0.005);
        }
        let mut chart = ChartBuilder::on(area)
            .caption("CoPs in the feet (contact frames)", ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").draw()?;
        for (k, p) in patches.iter().enumerate() {
            let c = colors[k % colors.len()];
            let rect = vec![(-p.x.0, -p.y.0), (p.x.1, -p.y.0), (p.x.1, p.y.1), (-p.x.0, p.y.1), (-p.x.0, -p.y.0)];
            chart.draw_series(std::iter::once(PathElement::new(rect, BLACK.stroke_width(2))))?;
            let foot = log.feet.get(k).cloned().unwrap_or_default();
            chart
                .draw_series(
                    s.iter().filter_map(|x| x.feet.get(k)?.cop).map(|(a, b)| Circle::new((a, b), 1, c.filled())),
                )?
                .label(format!("{foot} desired"))
                .legend(move |(x, y)| Circle::new((x, y), 3, c.filled()));
            let c2 = colors[(k + 2) % colors.len()];
            chart
                .draw_series(
                    s.iter()
                        .filter_map(|x| {
                            let f = x.feet.get(k)?;
                            f.cop_true.filter(|_| f.fz_true.unwrap_or(0.0) > 20.0)
                        })
                        .map(|(a, b)| Circle::new((a, b), 1, c2.filled())),
                )?
                .label(format!("{foot} true"))
                .legend(move |(x, y)| Circle::new((x, y), 3, c2.filled()));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    }
    series(
        &panels[2],
        "momentum error ‖H − H_r‖",
        "kg m/s",
        vec![("‖H − H_r‖".into(), s.iter().map(|x| (x.t, x.momentum_error)).collect())],
    )?;
    series(
        &panels[3],
        "joint error ‖q − q_r‖",
        "rad",
        vec![("‖q − q_r‖".into(), s.iter().map(|x| (x.t, x.posture_error)).collect())],
    )?;
    series(
        &panels[4],
        "torques",
        "N m",
        vec![
            ("‖τ‖".into(), s.iter().map(|x| (x.t, x.torque_norm)).collect()),
            ("max |τ_i|".into(), s.iter().map(|x| (x.t, x.torque_max)).collect()),
        ],
    )?;
    let mut forces = Vec::new();
    for (k, foot) in log.feet.iter().enumerate() {
        forces.push((format!("{foot} f_z desired"), s.iter().filter_map(|x| Some((x.t, x.feet.get(k)?.fz))).collect()));
        let truth: Vec<(f64, f64)> = s.iter().filter_map(|x| Some((x.t, x.feet.get(k)?.fz_true?))).collect();
        if truth.is_empty() {
            forces.push((
                format!("{foot} f_z measured"),
                s.iter().filter_map(|x| Some((x.t, x.feet.get(k)?.fz_measured))).collect(),
            ));
        } else {
            forces.push((format!("{foot} f_z true"), truth));
        }
    }
    series(&panels[5], "contact forces (normal)", "N", forces)?;
    root.present()?;
    Ok(())
}

/// One panel of lines against time on `area`, its y range from the finite values (5 %
/// margin), each line in `colors` in turn, with a legend if `legend`.
pub fn time_series_panel(
    area: &plotters::drawing::DrawingArea<plotters::prelude::SVGBackend, plotters::coord::Shift>,
    title: &str,
    ylabel: &str,
    t_range: (f64, f64),
    lines: Vec<(String, Vec<(f64, f64)>)>,
    colors: &[plotters::style::RGBColor],
    legend: bool,
) -> Result<()> {
    use plotters::prelude::*;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, l) in &lines {
        for &(_, y) in l {
            if y.is_finite() {
                lo = lo.min(y);
                hi = hi.max(y);
            }
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(t_range.0..t_range.1, (lo - pad)..(hi + pad))?;
    chart.configure_mesh().x_desc("t (s)").y_desc(ylabel).draw()?;
    for (i, (name, l)) in lines.into_iter().enumerate() {
        let c = colors[i % colors.len()];
        let drawn = chart.draw_series(LineSeries::new(l, c.stroke_width(1)))?;
        if legend {
            drawn.label(name).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], c));
        }
    }
    if legend {
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    }
    Ok(())
}
