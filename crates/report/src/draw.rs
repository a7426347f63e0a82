//! Drawing a [`Figure`] with plotters, on a bitmap or into SVG.

use crate::{Figure, HeatmapPanel, IntervalPanel, LinePanel, Panel, ReportError};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        // The embedded file is a valid TrueType font; a failure here is a build defect.
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .map_err(|_| ())
            .expect("the embedded DejaVu Sans parses");
    });
}

/// Line colours, distinguishable for the common colour-vision deficiencies (Okabe–Ito).
const COLORS: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
];

fn err(fig: &Figure, e: impl std::fmt::Display) -> ReportError {
    ReportError::Draw {
        figure: fig.name.clone(),
        message: e.to_string(),
    }
}

pub fn png(fig: &Figure) -> Result<Vec<u8>, ReportError> {
    use image::ImageEncoder;
    register_font();
    let (w, h) = fig.size();
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw_figure(fig, &root)?;
        root.present().map_err(|e| err(fig, e))?;
    }
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(&buf, w, h, image::ColorType::Rgb8)
        .map_err(|e| err(fig, e))?;
    Ok(out)
}

pub fn svg(fig: &Figure) -> Result<String, ReportError> {
    register_font();
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, fig.size()).into_drawing_area();
        draw_figure(fig, &root)?;
        root.present().map_err(|e| err(fig, e))?;
    }
    Ok(out)
}

fn draw_figure<DB: DrawingBackend>(
    fig: &Figure,
    root: &DrawingArea<DB, Shift>,
) -> Result<(), ReportError> {
    if fig.panels.is_empty() {
        return Err(ReportError::Empty {
            figure: fig.name.clone(),
        });
    }
    root.fill(&WHITE).map_err(|e| err(fig, e))?;
    let cols = fig.columns.clamp(1, fig.panels.len());
    let rows = fig.panels.len().div_ceil(cols);
    let areas = root.split_evenly((rows, cols));
    for (panel, area) in fig.panels.iter().zip(areas.iter()) {
        match panel {
            Panel::Lines(p) => lines(fig, p, area)?,
            Panel::Intervals(p) => intervals(fig, p, area)?,
            Panel::Heatmap(p) => heatmap(fig, p, area)?,
        }
    }
    Ok(())
}

/// The range of finite values, widened when empty or flat so that an axis can be drawn.
fn range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo <= 1e-12 * hi.abs().max(1.0) {
        let d = hi.abs().max(1.0) * 0.05;
        return (lo - d, hi + d);
    }
    let d = (hi - lo) * pad;
    (lo - d, hi + d)
}

fn tick_label(v: f64, log10: bool) -> String {
    let v = if log10 { 10f64.powf(v) } else { v };
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.0e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.2}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .into()
    } else {
        format!("{v:.3}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .into()
    }
}

fn lines<DB: DrawingBackend>(
    fig: &Figure,
    p: &LinePanel,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), ReportError> {
    let (x0, x1) = range(p.series.iter().flat_map(|s| s.x.iter().copied()), 0.0);
    let (y0, y1) = match p.y_range {
        Some((a, b)) if a.is_finite() && b.is_finite() && b > a => (a, b),
        _ => range(p.series.iter().flat_map(|s| s.y.iter().copied()), 0.05),
    };
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(38)
        .y_label_area_size(62)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(fig, e))?;
    let log = p.log10_x;
    let fx = move |v: &f64| tick_label(*v, log);
    let fy = |v: &f64| tick_label(*v, false);
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .x_labels(6)
        .y_labels(6)
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| err(fig, e))?;
    if let Some((a, b)) = p.band {
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(a.max(x0), y0), (b.min(x1), y1)],
                RGBColor(0, 0, 0).mix(0.08).filled(),
            )))
            .map_err(|e| err(fig, e))?;
    }
    for &(a, b) in &p.masked {
        // At least a pixel's worth wide, so that one masked sample shows.
        let w = (x1 - x0) / 600.0;
        let (a, b) = (a.max(x0), b.min(x1).max(a + w));
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(a, y0), (b, y1)],
                RGBColor(220, 40, 40).mix(0.25).filled(),
            )))
            .map_err(|e| err(fig, e))?;
    }
    let columns = chart.plotting_area().dim_in_pixel().0 as usize;
    for (i, s) in p.series.iter().enumerate() {
        let color = COLORS[s.color.unwrap_or(i) % COLORS.len()];
        let pts: Vec<(f64, f64)> =
            s.x.iter()
                .zip(&s.y)
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|(x, y)| (*x, *y))
                .collect();
        let dense = pts.len() > 2 * columns;
        let pts = decimate(&pts, (x0, x1), columns);
        // A dense trace is drawn one pixel wide: wider strokes put miter spikes at every
        // reversal of a zig-zag, far beyond the data.
        let style = color.stroke_width(if s.dashed || dense { 1 } else { 2 });
        let drawn = if s.dashed {
            chart.draw_series(DashedLineSeries::new(pts, 6, 4, style))
        } else {
            chart.draw_series(LineSeries::new(pts, style))
        }
        .map_err(|e| err(fig, e))?;
        // A dashed series' legend entry is two short strokes, one pixel wide, like its line.
        let dashed = s.dashed;
        drawn.label(&s.name).legend(move |(x, y)| {
            let (gap, width) = if dashed { (4, 1) } else { (0, 2) };
            let style = color.stroke_width(width);
            EmptyElement::at((x, y))
                + PathElement::new(vec![(0, 0), (9 - gap / 2, 0)], style)
                + PathElement::new(vec![(9 + gap / 2, 0), (18, 0)], style)
        });
    }
    for (x, label) in &p.markers {
        let style = BLACK.mix(0.6).stroke_width(1);
        chart
            .draw_series(DashedLineSeries::new(vec![(*x, y0), (*x, y1)], 4, 4, style))
            .map_err(|e| err(fig, e))?;
        chart
            .draw_series(std::iter::once(Text::new(
                label.clone(),
                (*x, y0 + 0.06 * (y1 - y0)),
                ("sans-serif", 12),
            )))
            .map_err(|e| err(fig, e))?;
    }
    if !p.series.is_empty() {
        legend(fig, &mut chart)?;
    }
    Ok(())
}

/// Min/max decimation per pixel column: of the points that fall into one of `columns`
/// columns over `x0..x1`, the first, the lowest, the highest and the last, in the order they
/// occur. Drawn as one line, the trace keeps every extreme and is continuous from column to
/// column (no gaps, no vertical strokes standing alone), with at most four points per
/// column whatever the sample count. Series whose x is not ascending, or that are not
/// denser than two points per column, are returned as they are.
pub(crate) fn decimate(
    pts: &[(f64, f64)],
    (x0, x1): (f64, f64),
    columns: usize,
) -> Vec<(f64, f64)> {
    if columns == 0
        || pts.len() <= 2 * columns
        || x1 <= x0
        || !pts.windows(2).all(|w| w[1].0 >= w[0].0)
    {
        return pts.to_vec();
    }
    let scale = columns as f64 / (x1 - x0);
    let column = |x: f64| ((x - x0) * scale).floor();
    let mut out = Vec::with_capacity(4 * columns + 4);
    let mut i = 0;
    while i < pts.len() {
        let (start, col) = (i, column(pts[i].0));
        let (mut lo, mut hi) = (i, i);
        while i < pts.len() && column(pts[i].0) == col {
            if pts[i].1 < pts[lo].1 {
                lo = i;
            }
            if pts[i].1 > pts[hi].1 {
                hi = i;
            }
            i += 1;
        }
        let mut idx = [start, lo, hi, i - 1];
        idx.sort_unstable();
        let mut last = usize::MAX;
        for k in idx {
            if k != last {
                out.push(pts[k]);
                last = k;
            }
        }
    }
    out
}

/// The legend box, the same on every panel.
fn legend<'a, DB: DrawingBackend + 'a>(
    fig: &Figure,
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
) -> Result<(), ReportError> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 12))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .draw()
        .map_err(|e| err(fig, e))
}

/// The y range of an interval panel: every bound, estimate, other mark and the band.
fn interval_range(p: &IntervalPanel) -> (f64, f64) {
    let mut all: Vec<f64> = p
        .low
        .iter()
        .chain(&p.high)
        .chain(&p.estimate)
        .copied()
        .collect();
    if let Some((_, o)) = &p.other {
        all.extend(o);
    }
    if let Some((_, a, b)) = &p.band {
        all.extend([*a, *b]);
    }
    range(all.into_iter().filter(|v| v.is_finite()), 0.08)
}

fn intervals<DB: DrawingBackend>(
    fig: &Figure,
    p: &IntervalPanel,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), ReportError> {
    let n = p.names.len();
    let (y0, y1) = interval_range(p);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(38)
        .y_label_area_size(62)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), y0..y1)
        .map_err(|e| err(fig, e))?;
    let names = p.names.clone();
    let fx = move |v: &f64| {
        let i = v.round();
        if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
            names[i as usize].clone()
        } else {
            String::new()
        }
    };
    let fy = |v: &f64| tick_label(*v, false);
    chart
        .configure_mesh()
        .y_desc(&p.y_label)
        .x_labels(n.max(1) * 2 + 1)
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| err(fig, e))?;
    if let Some((label, a, b)) = &p.band {
        let shade = RGBColor(0, 0, 0).mix(0.08);
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(-0.5, a.max(y0)), (n as f64 - 0.5, b.min(y1))],
                shade.filled(),
            )))
            .map_err(|e| err(fig, e))?
            .label(label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], shade.filled()));
    }
    let flagged = |i: usize| p.flagged.get(i).copied().unwrap_or(false);
    let c = COLORS[0];
    let bar = |i: usize, color: RGBColor| {
        ErrorBar::new_vertical(
            i as f64,
            p.low[i],
            p.estimate[i],
            p.high[i],
            color.filled().stroke_width(2),
            12,
        )
    };
    chart
        .draw_series((0..n).filter(|&i| !flagged(i)).map(|i| bar(i, c)))
        .map_err(|e| err(fig, e))?
        .label("estimate, 95 % interval")
        .legend(move |(x, y)| PathElement::new(vec![(x, y - 5), (x, y + 5)], c.stroke_width(2)));
    if (0..n).any(flagged) {
        let red = RGBColor(178, 24, 43);
        chart
            .draw_series((0..n).filter(|&i| flagged(i)).map(|i| bar(i, red)))
            .map_err(|e| err(fig, e))?
            .label(&p.flag_label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y - 5), (x, y + 5)], red.stroke_width(2))
            });
    }
    if let Some((label, other)) = &p.other {
        let c2 = COLORS[1];
        chart
            .draw_series(
                other
                    .iter()
                    .enumerate()
                    .map(|(i, v)| Cross::new((i as f64, *v), 5, c2.stroke_width(2))),
            )
            .map_err(|e| err(fig, e))?
            .label(label)
            .legend(move |(x, y)| Cross::new((x + 6, y), 4, c2.stroke_width(2)));
    }
    legend(fig, &mut chart)
}

/// Blue (−1) through white (0) to red (+1).
fn diverging(v: f64) -> RGBColor {
    let v = if v.is_finite() {
        v.clamp(-1.0, 1.0)
    } else {
        0.0
    };
    let mix = |a: u8, b: u8, t: f64| (a as f64 + (b as f64 - a as f64) * t).round() as u8;
    if v < 0.0 {
        let t = -v;
        RGBColor(mix(255, 33, t), mix(255, 102, t), mix(255, 172, t))
    } else {
        RGBColor(mix(255, 178, v), mix(255, 24, v), mix(255, 43, v))
    }
}

fn heatmap<DB: DrawingBackend>(
    fig: &Figure,
    p: &HeatmapPanel,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), ReportError> {
    let n = p.names.len();
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(38)
        .y_label_area_size(62)
        .build_cartesian_2d(0.0..n as f64, 0.0..n as f64)
        .map_err(|e| err(fig, e))?;
    let names = p.names.clone();
    let label = move |v: &f64| {
        let i = (v - 0.5).round();
        if (v - 0.5 - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
            names[i as usize].clone()
        } else {
            String::new()
        }
    };
    let names_y = p.names.clone();
    let label_y = move |v: &f64| {
        let i = (v - 0.5).round();
        if (v - 0.5 - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names_y.len() {
            // Row 0 at the top, as a matrix is read.
            names_y[names_y.len() - 1 - i as usize].clone()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(2 * n + 1)
        .y_labels(2 * n + 1)
        .x_label_formatter(&label)
        .y_label_formatter(&label_y)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| err(fig, e))?;
    for (i, row) in p.matrix.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            let (x, y) = (j as f64, (n - 1 - i) as f64);
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x, y), (x + 1.0, y + 1.0)],
                    diverging(*v).filled(),
                )))
                .map_err(|e| err(fig, e))?;
            let text = if v.is_finite() {
                format!("{v:+.2}")
            } else {
                "–".into()
            };
            chart
                .draw_series(std::iter::once(Text::new(
                    text,
                    (x + 0.22, y + 0.6),
                    ("sans-serif", 12),
                )))
                .map_err(|e| err(fig, e))?;
        }
    }
    Ok(())
}
