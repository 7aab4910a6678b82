//! PNG plots drawn with plotters. Text uses DejaVu Sans embedded in the binary, so no
//! system font or library is needed.

use anyhow::{Result, anyhow};
use plotters::coord::combinators::BindKeyPoints;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
const FAMILY: &str = "pmp-sans";
static REGISTER: Once = Once::new();

fn font() -> &'static str {
    REGISTER.call_once(|| {
        // The font is a compile-time constant; a failure here is a build defect.
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT)
            .map_err(|_| ())
            .expect("the embedded font is valid");
    });
    FAMILY
}

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plotting failed: {e}")
}

/// The palette, in series order.
pub const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];

/// A line with an optional ± band.
#[derive(Clone, Debug)]
pub struct Band {
    /// Legend label.
    pub label: String,
    /// x values.
    pub x: Vec<f64>,
    /// y values (the band's centre).
    pub y: Vec<f64>,
    /// Half-width of the band (none: a plain line). On a log axis the band's lower edge
    /// is drawn at `y / (1 + s / y)`, the mirror of its upper edge `y + s` in log space
    /// (about `y - s` where `s` is small against `y`), so that a band whose `y - s` falls
    /// to or below zero never runs to the bottom edge.
    pub spread: Option<Vec<f64>>,
    /// A reference level (an optimum) rather than data: drawn first, thin and dashed in
    /// grey, so that the curves that reach it stay visible on top of it.
    pub reference: bool,
}

impl Band {
    /// A task's optimum as a reference line; with noise it is an expected cost, which the
    /// best so far of noisy costs falls below (the README's "Best so far under noise").
    pub fn optimum(o: f64, noisy: bool, x0: f64, x1: f64) -> Self {
        let label = if noisy {
            format!("optimum's expected cost {o:.1} (a best so far of noisy costs falls below it)")
        } else {
            format!("optimum {o:.1}")
        };
        Self::level(label, x0, x1, o)
    }

    /// A horizontal reference line at `y` from `x0` to `x1` (see [`Band::reference`]).
    pub fn level(label: String, x0: f64, x1: f64, y: f64) -> Self {
        Self {
            label,
            x: vec![x0, x1],
            y: vec![y, y],
            spread: None,
            reference: true,
        }
    }
}

/// The lower edge of a band of centre `y` and half-width `s` (see [`Band::spread`]).
pub fn band_lower_edge(y: f64, s: f64, log: bool) -> f64 {
    if log { y / (1.0 + s / y) } else { y - s }
}

/// A marked point (a via-point, a target).
#[derive(Clone, Debug)]
pub struct Marker {
    /// Legend label.
    pub label: String,
    /// Position.
    pub x: f64,
    /// Position.
    pub y: f64,
}

/// Axes and title of a plot.
#[derive(Clone, Debug)]
pub struct Axes {
    /// Title.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Log-scale y axis.
    pub log_y: bool,
    /// Log-scale x axis.
    pub log_x: bool,
    /// The y axis's range; `None`: the data's (panels to compare share one).
    pub y_range: Option<(f64, f64)>,
}

impl Axes {
    /// A learning curve's axes: the cost on a log scale over episodes.
    pub fn learning(title: String) -> Self {
        Self {
            title,
            x_label: "episode".into(),
            y_label: "cost (log scale)".into(),
            log_y: true,
            log_x: false,
            y_range: None,
        }
    }
}

/// Tick positions on a log axis over `[lo, hi]`: the decades, with 2 and 5 times them
/// where the axis spans fewer than three decades (so that a narrow range still has
/// labelled ticks).
pub fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    if !(lo > 0.0 && hi > lo && lo.is_finite() && hi.is_finite()) {
        return vec![];
    }
    let steps: &[f64] = if hi / lo < 1e3 {
        &[1.0, 2.0, 5.0]
    } else {
        &[1.0]
    };
    let mut ticks = vec![];
    let mut decade = 10f64.powi(lo.log10().floor() as i32);
    while decade <= hi {
        for m in steps {
            let t = decade * m;
            if t >= lo && t <= hi {
                ticks.push(t);
            }
        }
        decade *= 10.0;
    }
    // Thin a dense axis to at most 12 labels, keeping every n-th.
    let n = ticks.len().div_ceil(12).max(1);
    ticks.into_iter().step_by(n).collect()
}

/// A tick label: plain for moderate values (`200`, `0.5`, `0.0035`), powers of ten for
/// large and small ones (`2e5`, `2.5e-5`), to four significant digits so that ticks a
/// half-step apart keep apart; never "200.0" or "-0.0".
pub fn tick_label(v: f64) -> String {
    let a = v.abs();
    // A linear axis's key points land a rounding error off zero (-2e-16).
    if a < 1e-12 {
        return "0".into();
    }
    let trim = |s: &str| s.trim_end_matches('0').trim_end_matches('.').to_string();
    if !(1e-4..1e4).contains(&a) {
        let s = format!("{v:.3e}");
        let (mantissa, exponent) = s.split_once('e').unwrap_or((&s, "0"));
        return format!("{}e{exponent}", trim(mantissa));
    }
    let decimals = (3 - a.log10().floor() as i32).max(1) as usize;
    let s = trim(&format!("{v:.decimals$}"));
    if s == "-0" { "0".into() } else { s }
}

fn range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if log {
        let (l, h) = (lo.log10(), hi.log10().max(lo.log10() + 0.1));
        let pad = 0.05 * (h - l);
        (10f64.powf(l - pad), 10f64.powf(h + pad))
    } else {
        let pad = 0.05 * (hi - lo).max(1e-9);
        (lo - pad, hi + pad)
    }
}

/// Lines with ± bands (learning curves, variances), plus thin background lines
/// (individual roll-outs) and markers.
pub fn lines(
    path: &Path,
    axes: &Axes,
    bands: &[Band],
    background: &[(Vec<f64>, Vec<f64>)],
    markers: &[Marker],
) -> Result<()> {
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    draw_panel(&root, axes, bands, background, markers)?;
    root.present().map_err(err)?;
    Ok(())
}

/// One panel of a [`grid`].
#[derive(Clone, Debug)]
pub struct Panel {
    /// Axes and title.
    pub axes: Axes,
    /// Lines with bands.
    pub bands: Vec<Band>,
    /// Thin grey background lines.
    pub background: Vec<(Vec<f64>, Vec<f64>)>,
    /// Marked points.
    pub markers: Vec<Marker>,
}

/// The y range that holds every panel's data: give it to panels that are to be compared.
pub fn shared_y_range(panels: &[&Panel]) -> (f64, f64) {
    let log = panels.iter().any(|p| p.axes.log_y);
    range(
        panels.iter().flat_map(|p| {
            p.bands
                .iter()
                .flat_map(|b| {
                    let s = b.spread.clone().unwrap_or_else(|| vec![0.0; b.y.len()]);
                    b.y.iter()
                        .zip(s)
                        .flat_map(|(y, s)| [y - s, *y, y + s])
                        .collect::<Vec<_>>()
                })
                .chain(p.background.iter().flat_map(|b| b.1.iter().copied()))
                .chain(p.markers.iter().map(|m| m.y))
                .collect::<Vec<_>>()
        }),
        log,
    )
}

/// Several panels side by side, `cols` to a row (paper-figure style).
pub fn grid(path: &Path, cols: usize, panels: &[Panel]) -> Result<()> {
    let cols = cols.max(1);
    let rows = panels.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(path, (700 * cols as u32, 460 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    for (area, p) in root.split_evenly((rows, cols)).iter().zip(panels) {
        draw_panel(area, &p.axes, &p.bands, &p.background, &p.markers)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    axes: &Axes,
    bands: &[Band],
    background: &[(Vec<f64>, Vec<f64>)],
    markers: &[Marker],
) -> Result<()> {
    let f = font();
    let xs = bands
        .iter()
        .flat_map(|b| b.x.iter().copied())
        .chain(background.iter().flat_map(|b| b.0.iter().copied()))
        .chain(markers.iter().map(|m| m.x));
    let (x0, x1) = range(xs, axes.log_x);
    let ys = bands
        .iter()
        .flat_map(|b| {
            let s = b.spread.clone().unwrap_or_else(|| vec![0.0; b.y.len()]);
            let lo: Vec<f64> = b.y.iter().zip(&s).map(|(y, s)| y - s).collect();
            let hi: Vec<f64> = b.y.iter().zip(&s).map(|(y, s)| y + s).collect();
            if axes.log_y {
                b.y.iter().copied().chain(hi).collect::<Vec<_>>()
            } else {
                lo.into_iter().chain(hi).collect()
            }
        })
        .chain(background.iter().flat_map(|b| b.1.iter().copied()))
        .chain(markers.iter().map(|m| m.y));
    let (y0, y1) = axes.y_range.unwrap_or_else(|| range(ys, axes.log_y));
    let mut builder = ChartBuilder::on(root);
    builder
        .caption(&axes.title, (f, 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(85);

    macro_rules! draw {
        ($chart:expr, $clamp:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_label_formatter(&|v: &f64| tick_label(*v))
                .y_label_formatter(&|v: &f64| tick_label(*v))
                .x_desc(axes.x_label.as_str())
                .y_desc(axes.y_label.as_str())
                .label_style((f, 14))
                .axis_desc_style((f, 16))
                .draw()
                .map_err(err)?;
            for (bx, by) in background {
                chart
                    .draw_series(LineSeries::new(
                        bx.iter()
                            .zip(by)
                            .filter(|(x, y)| x.is_finite() && y.is_finite())
                            .map(|(x, y)| (*x, $clamp(*y))),
                        RGBColor(120, 120, 120).mix(0.25),
                    ))
                    .map_err(err)?;
            }
            for b in bands.iter().filter(|b| b.reference) {
                let c = RGBColor(60, 60, 60);
                chart
                    .draw_series(DashedLineSeries::new(
                        b.x.iter().zip(&b.y).map(|(x, y)| (*x, $clamp(*y))),
                        8,
                        5,
                        c.stroke_width(1),
                    ))
                    .map_err(err)?
                    .label(b.label.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(1))
                    });
            }
            for (i, b) in bands.iter().filter(|b| !b.reference).enumerate() {
                let c = COLORS[i % COLORS.len()];
                if let Some(s) = &b.spread {
                    let upper: Vec<(f64, f64)> =
                        b.x.iter()
                            .zip(&b.y)
                            .zip(s)
                            .map(|((x, y), s)| (*x, $clamp(y + s)))
                            .collect();
                    let lower: Vec<(f64, f64)> =
                        b.x.iter()
                            .zip(&b.y)
                            .zip(s)
                            .map(|((x, y), s)| (*x, $clamp(band_lower_edge(*y, *s, axes.log_y))))
                            .collect();
                    let poly: Vec<(f64, f64)> = upper
                        .iter()
                        .copied()
                        .chain(lower.iter().rev().copied())
                        .collect();
                    chart
                        .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2))))
                        .map_err(err)?;
                }
                chart
                    .draw_series(LineSeries::new(
                        // A missing value (NaN: no roll-out left to average) is left out.
                        b.x.iter()
                            .zip(&b.y)
                            .filter(|(x, y)| x.is_finite() && y.is_finite())
                            .map(|(x, y)| (*x, $clamp(*y))),
                        c.stroke_width(2),
                    ))
                    .map_err(err)?
                    .label(b.label.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                    });
            }
            for (i, m) in markers.iter().enumerate() {
                let c = if i == 0 {
                    BLACK
                } else {
                    COLORS[(i + 1) % COLORS.len()]
                };
                let shape = move |p: (f64, f64)| Cross::new(p, 8, c.stroke_width(3));
                chart
                    .draw_series(std::iter::once(shape((m.x, $clamp(m.y)))))
                    .map_err(err)?
                    .label(m.label.as_str())
                    .legend(move |(x, y)| Cross::new((x + 10, y), 6, c.stroke_width(3)));
            }
            if !bands.is_empty() || !markers.is_empty() {
                chart
                    .configure_series_labels()
                    .label_font((f, 14))
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .position(if markers.is_empty() {
                        SeriesLabelPosition::UpperRight
                    } else {
                        SeriesLabelPosition::LowerRight
                    })
                    .draw()
                    .map_err(err)?;
            }
        }};
    }
    match (axes.log_x, axes.log_y) {
        (false, true) => {
            let chart = builder
                .build_cartesian_2d(
                    x0..x1,
                    (y0..y1).log_scale().with_key_points(log_ticks(y0, y1)),
                )
                .map_err(err)?;
            draw!(chart, |y: f64| y.max(y0));
        }
        (true, true) => {
            let (lx0, lx1) = (x0.max(1.0), x1.max(2.0));
            let chart = builder
                .build_cartesian_2d(
                    (lx0..lx1).log_scale().with_key_points(log_ticks(lx0, lx1)),
                    (y0..y1).log_scale().with_key_points(log_ticks(y0, y1)),
                )
                .map_err(err)?;
            draw!(chart, |y: f64| y.max(y0));
        }
        (true, false) => {
            let (lx0, lx1) = (x0.max(1.0), x1.max(2.0));
            let chart = builder
                .build_cartesian_2d(
                    (lx0..lx1).log_scale().with_key_points(log_ticks(lx0, lx1)),
                    y0..y1,
                )
                .map_err(err)?;
            draw!(chart, |y: f64| y);
        }
        (false, false) => {
            let chart = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(err)?;
            draw!(chart, |y: f64| y);
        }
    }
    Ok(())
}

/// One frame of the robot as a stick figure: the joints from the foot up (ankle, knee,
/// hip, shoulder) and the arm's tip.
pub type Stick = [(f64, f64); 5];

fn draw_stick<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    frames: &[(Stick, f64)],
) -> Result<()> {
    let f = font();
    let mut chart = ChartBuilder::on(area)
        .caption(title, (f, 16))
        .margin(6)
        .x_label_area_size(25)
        .y_label_area_size(35)
        .build_cartesian_2d(-1.4f64..1.4f64, -0.3f64..2.4f64)
        .map_err(err)?;
    chart
        .configure_mesh()
        .label_style((f, 11))
        .disable_mesh()
        .draw()
        .map_err(err)?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(-0.3, 0.0), (0.3, 0.0)],
            BLACK.stroke_width(3),
        )))
        .map_err(err)?;
    for (stick, alpha) in frames {
        let body = COLORS[0].mix(*alpha);
        let arm = COLORS[1].mix(*alpha);
        chart
            .draw_series(std::iter::once(PathElement::new(
                stick[..4].to_vec(),
                body.stroke_width(4),
            )))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![stick[3], stick[4]],
                arm.stroke_width(4),
            )))
            .map_err(err)?;
        chart
            .draw_series(
                stick[..4]
                    .iter()
                    .map(|p| Circle::new(*p, 3, BLACK.mix(*alpha).filled())),
            )
            .map_err(err)?;
    }
    Ok(())
}

/// Snapshots of a movement as stick figures, one panel per snapshot (paper Figure 14).
pub fn stick_figures(path: &Path, cols: usize, snapshots: &[(String, Stick)]) -> Result<()> {
    let cols = cols.max(1);
    let rows = snapshots.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(path, (260 * cols as u32, 260 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    for (area, (label, stick)) in root.split_evenly((rows, cols)).iter().zip(snapshots) {
        draw_stick(area, label, &[(*stick, 1.0)])?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// An animated GIF of a movement, one frame per stick figure, `delay_ms` apart.
pub fn animation(path: &Path, frames: &[(String, Stick)], delay_ms: u32) -> Result<()> {
    let root = BitMapBackend::gif(path, (360, 360), delay_ms)
        .map_err(err)?
        .into_drawing_area();
    for (label, stick) in frames {
        root.fill(&WHITE).map_err(err)?;
        draw_stick(&root, label, &[(*stick, 1.0)])?;
        root.present().map_err(err)?;
    }
    Ok(())
}

#[cfg(test)]
mod band_tests {
    use super::band_lower_edge;

    /// On a log axis the lower edge stays above zero however wide the band, mirrors the
    /// upper edge in log space, and is close to `y - s` for a narrow band.
    #[test]
    fn log_axes_have_labelled_ticks_even_within_one_decade() {
        use super::{log_ticks, tick_label};
        // The balance learning curve of a short run spans 1.5e5 .. 5e6.
        let t = log_ticks(1.5e5, 5e6);
        assert_eq!(t, vec![2e5, 5e5, 1e6, 2e6, 5e6]);
        assert_eq!(log_ticks(1.0, 2000.0), vec![1.0, 10.0, 100.0, 1000.0]);
        assert!(log_ticks(1e-3, 1e30).len() <= 12);
        let labels: Vec<String> = t.iter().map(|v| tick_label(*v)).collect();
        assert_eq!(labels, ["2e5", "5e5", "1e6", "2e6", "5e6"]);
        assert_eq!(tick_label(200.0), "200");
        assert_eq!(tick_label(-0.0), "0");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(-1e-9), "-1e-9");
        assert_eq!(tick_label(-2.2e-16), "0");
        // Ticks half a step apart stay apart (a variance axis in steps of 5e-4).
        let half_steps: Vec<String> = [0.0025, 0.003, 0.0035, 0.0005 * 8.0]
            .iter()
            .map(|v| tick_label(*v))
            .collect();
        assert_eq!(half_steps, ["0.0025", "0.003", "0.0035", "0.004"]);
        assert_eq!(tick_label(5e-4), "0.0005");
        assert_eq!(tick_label(2.5e-5), "2.5e-5");
        assert_eq!(tick_label(1.5e5), "1.5e5");
        assert_eq!(tick_label(2000.0), "2000");
        assert_eq!(tick_label(0.30000000000000004), "0.3");
    }

    #[test]
    fn a_band_on_a_log_axis_never_reaches_zero() {
        for (y, s) in [(10.0, 30.0), (1e5, 2e6), (3.0, 0.0)] {
            let lo = band_lower_edge(y, s, true);
            assert!(lo > 0.0);
            assert!(((y + s) / y - y / lo).abs() < 1e-9 * (y + s) / y);
        }
        assert!((band_lower_edge(100.0, 1.0, true) - 99.0).abs() < 0.011);
        assert_eq!(band_lower_edge(10.0, 30.0, false), -20.0);
    }
}
