//! Charts, drawn with plotters in an embedded font (DejaVu Sans), so the
//! same analysis gives the same pixels on any machine. Everything renders
//! into memory and is written atomically.

use std::io;
use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::output::{write_atomic, write_png};
use crate::spacetime::Image;

const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font is valid TrueType; failing here would be a
        // packaging bug, and plotters would then fail each text draw with
        // an error that is reported.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

fn err(e: impl std::fmt::Display) -> io::Error {
    io::Error::other(format!("plot: {e}"))
}

/// Lays a chart's title out on `root` in `size` points, for a chart of
/// margins `(top, left, right)`: when it fits on one line between the side
/// margins, `root` itself and the title, for the chart's caption (as
/// always); otherwise the title is drawn here in lines that fit (broken
/// after its `: ` first, then between words), centred as the caption
/// would be, and the area below them comes back with no caption, for a
/// chart without a top margin. A single long caption would run off both
/// sides of the image.
fn title_area<'t, DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &'t str,
    size: f64,
    (margin, left, right): (u32, u32, u32),
) -> io::Result<(DrawingArea<DB, Shift>, Option<&'t str>)> {
    let style = TextStyle::from((FONT, size).into_font());
    let extent = |s: &str| root.estimate_text_size(s, &style).map_err(err);
    let room = root.dim_in_pixel().0.saturating_sub(left + right);
    if extent(title)?.0 <= room {
        return Ok((root.clone(), Some(title)));
    }
    let mut lines: Vec<String> = Vec::new();
    for part in title.split_inclusive(": ") {
        let mut line = String::new();
        for word in part.split_whitespace() {
            let longer = if line.is_empty() {
                word.to_string()
            } else {
                format!("{line} {word}")
            };
            if !line.is_empty() && extent(&longer)?.0 > room {
                lines.push(std::mem::replace(&mut line, word.to_string()));
            } else {
                line = longer;
            }
        }
        if !line.is_empty() {
            lines.push(line);
        }
    }
    // As plotters pads a caption: 5 pixels above and below.
    let pad = 5;
    let line_height = extent("Ag")?.1 as i32 + 2;
    let centre = (left + room / 2) as i32;
    let top = margin as i32 + pad;
    let centred = style.pos(plotters::style::text_anchor::Pos::new(
        plotters::style::text_anchor::HPos::Center,
        plotters::style::text_anchor::VPos::Top,
    ));
    for (i, line) in lines.iter().enumerate() {
        root.draw(&Text::new(
            line.clone(),
            (centre, top + i as i32 * line_height),
            centred.clone(),
        ))
        .map_err(err)?;
    }
    let below = top + lines.len() as i32 * line_height + pad;
    Ok((root.split_vertically(below).1, None))
}

/// Draws a chart with `draw` on `root`, in the embedded font, and finishes it.
fn render<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    draw: impl FnOnce(&DrawingArea<DB, Shift>) -> io::Result<()>,
) -> io::Result<()> {
    register_font();
    draw(&root)?;
    root.present().map_err(err)
}

/// Renders into an RGB buffer of `size`, then writes it as PNG.
fn png_chart(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> io::Result<()>,
) -> io::Result<()> {
    let mut buf = vec![255u8; size.0 as usize * size.1 as usize * 3];
    render(
        BitMapBackend::with_buffer(&mut buf, size).into_drawing_area(),
        draw,
    )?;
    write_png(path, size.0, size.1, &buf)
}

/// Renders an SVG document of `size`, then writes it.
fn svg_chart(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> io::Result<()>,
) -> io::Result<()> {
    let mut text = String::new();
    render(
        SVGBackend::with_string(&mut text, size).into_drawing_area(),
        draw,
    )?;
    write_atomic(path, text.as_bytes())
}

/// One histogram: class probabilities, optionally with a +infinity class.
#[derive(Debug, Clone)]
pub struct Bars {
    /// Chart title.
    pub title: String,
    /// X axis label, with unit.
    pub x_label: String,
    /// Lower edge of the first class.
    pub origin: f64,
    /// Lower edge of class j is `origin + j * width` (width 1 for integer classes).
    pub width: f64,
    /// Probability of each finite class.
    pub probabilities: Vec<f64>,
    /// Probability of the +infinity class, drawn last, if the quantity has one.
    pub infinite: Option<f64>,
    /// Whether the last finite class is open (`>= value`).
    pub open_last: bool,
}

/// Draws a histogram as a bar chart PNG.
pub fn histogram_png(path: &Path, bars: &Bars) -> io::Result<()> {
    let shown = shorten(bars, MAX_BARS);
    png_chart(path, (900, 500), |root| draw_histogram(root, &shown))
}

/// Most bars drawn; a long sparse tail (huge rings at low density) is
/// merged into one open class so the bulk stays readable.
const MAX_BARS: usize = 120;

/// Cuts the finite classes after 99.9 % of their probability (at most
/// `max` classes) and merges the rest into an open last class.
fn shorten(b: &Bars, max: usize) -> Bars {
    let n = b.probabilities.len();
    if n <= max {
        return b.clone();
    }
    let total: f64 = b.probabilities.iter().sum();
    let mut acc = 0.0;
    let mut keep = n;
    for (j, p) in b.probabilities.iter().enumerate() {
        acc += p;
        if acc >= 0.999 * total {
            keep = j + 1;
            break;
        }
    }
    let keep = keep.clamp(2, max);
    let mut probabilities = b.probabilities[..keep].to_vec();
    probabilities[keep - 1] += b.probabilities[keep..].iter().sum::<f64>();
    Bars {
        probabilities,
        open_last: true,
        ..b.clone()
    }
}

/// A chart on `area` captioned `caption` in `font` points (none: the
/// title is already drawn above `area`, by [`title_area`]), `margin`
/// pixels on every side, and label areas of `(x, y)` pixels below and
/// left.
fn titled<'a, 'b, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: Option<&str>,
    font: f64,
    margin: u32,
    (x, y): (u32, u32),
) -> ChartBuilder<'a, 'b, DB> {
    let mut chart = ChartBuilder::on(area);
    chart
        .margin(margin)
        .x_label_area_size(x)
        .y_label_area_size(y);
    match caption {
        Some(title) => chart.caption(title, (FONT, font)),
        None => chart.margin_top(0),
    };
    chart
}

/// The top of an axis showing values up to `max`: `max` times `factor`,
/// so the largest value does not touch the frame; 1 when nothing is
/// above 0.
fn headroom(max: f64, factor: f64) -> f64 {
    if max > 0.0 { max * factor } else { 1.0 }
}

fn draw_histogram<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, b: &Bars) -> io::Result<()> {
    root.fill(&WHITE).map_err(err)?;
    let n = b.probabilities.len();
    let slots = n + usize::from(b.infinite.is_some());
    let top = b
        .probabilities
        .iter()
        .copied()
        .chain(b.infinite)
        .fold(0.0f64, f64::max);
    let (area, caption) = title_area(root, &b.title, 22.0, (12, 12, 12))?;
    let mut chart = titled(&area, caption, 22.0, 12, (48, 70))
        .build_cartesian_2d(
            -0.5f64..(slots.max(1) as f64 - 0.5),
            0f64..headroom(top, 1.1),
        )
        .map_err(err)?;
    let (origin, width, open_last, has_inf) =
        (b.origin, b.width, b.open_last, b.infinite.is_some());
    let label = move |x: &f64| {
        let j = x.round();
        if (x - j).abs() > 1e-6 || j < 0.0 {
            return String::new();
        }
        let j = j as usize;
        if has_inf && j == n {
            "+inf".to_string()
        } else if open_last && j + 1 == n {
            format!(">={}", trim(origin + j as f64 * width))
        } else {
            trim(origin + j as f64 * width)
        }
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_desc(&b.x_label)
        .y_desc("Class probability")
        .x_labels(slots.clamp(2, 24))
        .x_label_formatter(&label)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(err)?;
    let colour = RGBColor(70, 90, 150);
    let all = b
        .probabilities
        .iter()
        .copied()
        .chain(b.infinite)
        .enumerate();
    chart
        .draw_series(all.map(|(j, p)| {
            let x = j as f64;
            let c = if has_inf && j == n {
                RGBColor(180, 40, 40)
            } else {
                colour
            };
            Rectangle::new([(x - 0.4, 0.0), (x + 0.4, p)], c.filled())
        }))
        .map_err(err)?;
    if has_inf {
        // The key sits in the bottom margin, never over a bar.
        let (w, h) = root.dim_in_pixel();
        let (x, y) = (w as i32 - 250, h as i32 - 14);
        root.draw(&Rectangle::new(
            [(x, y - 6), (x + 14, y + 6)],
            RGBColor(180, 40, 40).filled(),
        ))
        .map_err(err)?;
        root.draw(&Text::new(
            "+inf: stopped vehicles (v = 0)",
            (x + 20, y - 7),
            (FONT, 13),
        ))
        .map_err(err)?;
    }
    Ok(())
}

/// A short decimal: `2`, `0.5`, `1.25`.
fn trim(x: f64) -> String {
    trim_to(x, 3)
}

/// Decimals of a colour grid's cell values, the grid's largest being
/// `max`: three, or, below 0.1, enough for three significant digits of it
/// (lane-change rates of about 10^-3 would otherwise all read 0.001 or
/// 0.002), at most eight.
fn cell_decimals(max: f64) -> usize {
    if !(max.is_finite() && max > 0.0) || max >= 0.1 {
        3
    } else {
        ((-max.log10()).floor() as usize + 3).min(8)
    }
}

/// `x` in `decimals` decimals at most, without trailing zeros.
fn trim_to(x: f64, decimals: usize) -> String {
    let s = format!("{x:.decimals$}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// The space-time diagram inside axes: space [cells] across, time [s]
/// downwards, each diagram pixel drawn as an integer block of screen pixels.
pub fn spacetime_png(
    path: &Path,
    img: &Image,
    cells: (u32, u32),
    steps: (u64, u64),
    title: &str,
    key: &[(String, [u8; 3])],
) -> io::Result<()> {
    let (w, h) = (img.width.max(1), img.height.max(1));
    // Small diagrams (the paper's 300 x 580) are enlarged for reading.
    let scale = (900 / w).clamp(1, 4).min((1600 / h).max(1));
    let (pw, ph) = (w * scale, h * scale);
    // The right margin holds the colour key.
    let (left, bottom, top, right) = (80u32, 60u32, 40u32, 190u32);
    let size_extra = 12;
    let size = (pw + left + right + size_extra, ph + top + bottom);
    register_font();
    let mut buf = vec![255u8; size.0 as usize * size.1 as usize * 3];
    let area;
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (c0, c1) = (f64::from(cells.0), f64::from(cells.0) + f64::from(cells.1));
        let (t0, t1) = (steps.0 as f64, steps.1 as f64 + 1.0);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 18))
            .margin_top(4)
            .margin_left(12)
            .margin_right(right)
            .x_label_area_size(bottom)
            .y_label_area_size(left)
            // Time grows downwards, as in the paper.
            .build_cartesian_2d(c0..c1, t1..t0)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("Space [cells]")
            .y_desc("Time [s]")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.0}"))
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .draw()
            .map_err(err)?;
        area = chart.plotting_area().get_pixel_range();
        let x = area.0.end + 16;
        let mut y = area.1.start + 8;
        for (label, rgb) in key {
            root.draw(&Rectangle::new(
                [(x, y - 6), (x + 14, y + 6)],
                RGBColor(rgb[0], rgb[1], rgb[2]).filled(),
            ))
            .map_err(err)?;
            root.draw(&Rectangle::new([(x, y - 6), (x + 14, y + 6)], BLACK))
                .map_err(err)?;
            root.draw(&Text::new(label.clone(), (x + 20, y - 7), (FONT, 13)))
                .map_err(err)?;
            y += 20;
        }
        root.present().map_err(err)?;
    }
    // Blit the diagram into the plotting area, block by block.
    let (ax, ay) = (area.0.start.max(0) as u32, area.1.start.max(0) as u32);
    let aw = (area.0.end - area.0.start).max(1) as u32;
    let ah = (area.1.end - area.1.start).max(1) as u32;
    for py in 0..ah.min(size.1 - ay) {
        let sy = (u64::from(py) * u64::from(h) / u64::from(ah)) as usize;
        for px in 0..aw.min(size.0 - ax) {
            let sx = (u64::from(px) * u64::from(w) / u64::from(aw)) as usize;
            let s = (sy * w as usize + sx) * 3;
            let d = ((ay + py) as usize * size.0 as usize + (ax + px) as usize) * 3;
            if s + 3 <= img.rgb.len() {
                buf[d..d + 3].copy_from_slice(&img.rgb[s..s + 3]);
            }
        }
    }
    write_png(path, size.0, size.1, &buf)
}

/// One curve of a line chart.
#[derive(Debug, Clone)]
pub struct Curve {
    /// Legend entry.
    pub label: String,
    /// Points, drawn in the given order.
    pub points: Vec<(f64, f64)>,
    /// Half-widths of the error bars of the points (empty: none; NaN or 0:
    /// none at that point).
    pub errors: Vec<f64>,
}

/// A line chart with markers and a legend.
#[derive(Debug, Clone)]
pub struct Lines {
    /// Title.
    pub title: String,
    /// X axis label with unit.
    pub x_label: String,
    /// Y axis label with unit.
    pub y_label: String,
    /// Curves.
    pub curves: Vec<Curve>,
}

/// One point of a multi-lane study (a sweep point or an analysed
/// recording), as its lane diagrams draw it.
#[derive(Debug, Clone)]
pub struct LanePoint {
    /// Legend label of the point's parameter set.
    pub set: String,
    /// Density k per cell of the whole road.
    pub density: f64,
    /// Each road lane's share N_l / N of the vehicles, rightmost first.
    pub usage: Vec<f64>,
    /// Lane changes per vehicle and step.
    pub per_vehicle: f64,
    /// Lane changes per kilometre of road and hour.
    pub per_km_h: f64,
}

/// The lane diagrams of multi-lane points, by file stem: `lane_usage`
/// (each road lane's share against the density, one curve per set and
/// road lane), `lane_changes` (per vehicle and step) and
/// `lane_changes_km_h` (per kilometre and hour), one curve per set; each
/// curve's points in order of density. Sweeps and batch analyses draw the
/// same diagrams from this one place.
pub fn lane_diagrams(points: impl IntoIterator<Item = LanePoint>) -> Vec<(&'static str, Lines)> {
    let mut usage: Vec<Curve> = Vec::new();
    let mut per_vehicle: Vec<Curve> = Vec::new();
    let mut per_km: Vec<Curve> = Vec::new();
    fn add(curves: &mut Vec<Curve>, label: String, point: (f64, f64)) {
        match curves.iter_mut().find(|c| c.label == label) {
            Some(c) => c.points.push(point),
            None => curves.push(Curve {
                label,
                points: vec![point],
                errors: Vec::new(),
            }),
        }
    }
    for p in points {
        let count = p.usage.len();
        for (l, &share) in p.usage.iter().enumerate() {
            let name = match l {
                0 => "right lane".to_string(),
                l if l + 1 == count => "left lane".to_string(),
                l => format!("lane {}", l + 1),
            };
            add(&mut usage, format!("{}, {name}", p.set), (p.density, share));
        }
        add(&mut per_vehicle, p.set.clone(), (p.density, p.per_vehicle));
        add(&mut per_km, p.set, (p.density, p.per_km_h));
    }
    // Stable: points of one density keep their order.
    for c in usage.iter_mut().chain(&mut per_vehicle).chain(&mut per_km) {
        c.points.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    let density = "Density k [vehicles/cell, per road lane]".to_string();
    vec![
        (
            "lane_usage",
            Lines {
                title: "Lane usage".into(),
                x_label: density.clone(),
                y_label: "Share of the vehicles N_l / N".into(),
                curves: usage,
            },
        ),
        (
            "lane_changes",
            Lines {
                title: "Lane changes per vehicle and step".into(),
                x_label: density.clone(),
                y_label: "Lane changes [1/(vehicle s)]".into(),
                curves: per_vehicle,
            },
        ),
        (
            "lane_changes_km_h",
            Lines {
                title: "Lane changes per kilometre and hour".into(),
                x_label: density,
                y_label: "Lane changes [1/(km h)]".into(),
                curves: per_km,
            },
        ),
    ]
}

/// Distinguishable colours for curves.
fn palette(i: usize) -> RGBColor {
    const P: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(23, 190, 207),
        RGBColor(140, 86, 75),
        RGBColor(127, 127, 127),
    ];
    P[i % P.len()]
}

/// Writes a line chart as PNG and SVG (`stem.png`, `stem.svg`).
pub fn lines_png_svg(dir: &Path, stem: &str, lines: &Lines) -> io::Result<()> {
    png_svg(dir, stem, (900, 600), lines)
}

/// A chart drawn the same way on any backend, for those written both as
/// PNG and as SVG.
trait Draw {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> io::Result<()>;
}

impl Draw for Lines {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> io::Result<()> {
        draw_lines(root, self)
    }
}

impl Draw for ColourGrid {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> io::Result<()> {
        draw_colour_grid(root, self)
    }
}

/// Writes `chart`, `size` pixels, as `stem.png` and `stem.svg` in `dir`.
fn png_svg(dir: &Path, stem: &str, size: (u32, u32), chart: &impl Draw) -> io::Result<()> {
    png_chart(&dir.join(format!("{stem}.png")), size, |r| chart.draw(r))?;
    svg_chart(&dir.join(format!("{stem}.svg")), size, |r| chart.draw(r))
}

fn draw_lines<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, l: &Lines) -> io::Result<()> {
    root.fill(&WHITE).map_err(err)?;
    let pts = l.curves.iter().flat_map(|c| c.points.iter());
    let (mut x1, mut y1) = (0f64, 0f64);
    for &(x, y) in pts {
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    let (area, caption) = title_area(root, &l.title, 22.0, (14, 14, 14))?;
    let mut chart = titled(&area, caption, 22.0, 14, (50, 80))
        .build_cartesian_2d(0f64..headroom(x1, 1.05), 0f64..headroom(y1, 1.1))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(&l.x_label)
        .y_desc(&l.y_label)
        .x_label_formatter(&|x| trim(*x))
        .y_label_formatter(&|y| trim(*y))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(err)?;
    for (i, c) in l.curves.iter().enumerate() {
        let colour = palette(i);
        chart
            .draw_series(LineSeries::new(
                c.points.iter().copied(),
                colour.stroke_width(2),
            ))
            .map_err(err)?
            .label(&c.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        chart
            .draw_series(c.points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
            .map_err(err)?;
        let bars = c
            .points
            .iter()
            .zip(&c.errors)
            .filter(|(_, e)| e.is_finite() && **e > 0.0)
            .map(|(&(x, y), &e)| {
                ErrorBar::new_vertical(x, (y - e).max(0.0), y, y + e, colour.stroke_width(1), 6)
            });
        chart.draw_series(bars).map_err(err)?;
    }
    if !l.curves.is_empty() {
        chart
            .configure_series_labels()
            .label_font((FONT, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// A density-resolved histogram: class probabilities over (k, class), as
/// in the paper's contour figures, with a thick centre line (mean, or
/// median for g_t) and a thin standard-deviation line.
#[derive(Debug, Clone)]
pub struct HeatMap {
    /// Title.
    pub title: String,
    /// Y axis label with unit.
    pub y_label: String,
    /// Number of class rows; row j covers y in `[j - 0.5, j + 0.5)`.
    pub rows: usize,
    /// Label of row j.
    pub row_labels: Vec<String>,
    /// Columns: global density k and the probability of each row.
    pub columns: Vec<(f64, Vec<f64>)>,
    /// The thick line (mean or median), in row units, per column.
    pub centre: Vec<f64>,
    /// Legend of the thick line.
    pub centre_label: String,
    /// The thin line (standard deviation), in row units, per column.
    pub spread: Option<Vec<f64>>,
    /// Rows are intervals of a continuous value (time gaps): the labels of
    /// all rows but the two on top mark their lower edges, y = j - 0.5, where
    /// the centre line puts that value; otherwise labels mark row centres.
    pub edge_labels: bool,
}

/// Writes a heat map PNG.
pub fn heatmap_png(path: &Path, hm: &HeatMap) -> io::Result<()> {
    // Taller with many rows (0.1 s time-gap classes), so each stays visible.
    let height = (300 + 5 * hm.rows as u32).clamp(600, 2400);
    png_chart(path, (960, height), |r| draw_heatmap(r, hm))
}

/// The grey level of class probability `p`: darker is more probable; the
/// square root keeps small probabilities visible, like the paper's grey
/// regions.
fn grey(p: f64) -> u8 {
    (255.0 * (1.0 - p.clamp(0.0, 1.0).sqrt())).round() as u8
}

fn draw_heatmap<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, hm: &HeatMap) -> io::Result<()> {
    root.fill(&WHITE).map_err(err)?;
    let top = hm.rows.max(1) as f64 - 0.5;
    let (area, caption) = title_area(root, &hm.title, 20.0, (14, 14, 110))?;
    let mut chart = titled(&area, caption, 20.0, 14, (74, 80))
        // Right: the grey-scale key; bottom: the axis and the line legend,
        // so neither ever covers a row, the legend in a row of its own
        // below the axis description.
        .margin_right(110)
        .margin_bottom(30)
        .build_cartesian_2d(0f64..1f64, -0.5f64..top)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("Global density k [vehicles/cell]")
        .y_desc(&hm.y_label)
        // Row labels are drawn below, one per class row, so that the open
        // and +infinity classes on top are always labelled.
        .y_labels(0)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(err)?;
    // A round number of rows between labels (1, 2, 4, 5, 8, 10, 20, ...:
    // with quarter- or half-second classes, 4 and 2 rows are whole
    // seconds), at most about 20 labels; the top rows (the open class and
    // +infinity) first, and no label closer than 14 pixels to one drawn.
    let step = [1usize, 2, 4, 5, 8]
        .iter()
        .flat_map(|&m| (0..7).map(move |e| m * 10usize.pow(e)))
        .filter(|&s| hm.rows.div_ceil(s) <= 20)
        .min()
        .unwrap_or(1);
    let style =
        TextStyle::from((FONT, 13).into_font()).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Right,
            plotters::style::text_anchor::VPos::Center,
        ));
    let mut drawn: Vec<i32> = Vec::new();
    for (j, label) in hm.row_labels.iter().enumerate().rev() {
        let top_two = j + 2 >= hm.rows;
        if j % step != 0 && !top_two {
            continue;
        }
        let y = if hm.edge_labels && !top_two {
            j as f64 - 0.5
        } else {
            j as f64
        };
        let (px, py) = chart.backend_coord(&(0.0, y));
        if drawn.iter().any(|&d| (d - py).abs() < 14) {
            continue;
        }
        drawn.push(py);
        root.draw(&Text::new(label.clone(), (px - 6, py), style.clone()))
            .map_err(err)?;
        root.draw(&PathElement::new(vec![(px - 4, py), (px, py)], BLACK))
            .map_err(err)?;
    }
    // Each column spans half-way to its neighbours.
    let ks: Vec<f64> = hm.columns.iter().map(|c| c.0).collect();
    let edge = |i: usize, side: i32| -> f64 {
        let k = ks[i];
        let other = if side < 0 {
            i.checked_sub(1).map(|j| ks[j])
        } else {
            ks.get(i + 1).copied()
        };
        match other {
            Some(o) => (k + o) / 2.0,
            None if ks.len() > 1 => {
                let d = if side < 0 {
                    ks[1] - ks[0]
                } else {
                    ks[ks.len() - 1] - ks[ks.len() - 2]
                };
                (k + f64::from(side) * d / 2.0).clamp(0.0, 1.0)
            }
            None => (k + f64::from(side) * 0.01).clamp(0.0, 1.0),
        }
    };
    let mut cells = Vec::new();
    for (i, (_, probs)) in hm.columns.iter().enumerate() {
        let (x0, x1) = (edge(i, -1), edge(i, 1));
        for (j, &p) in probs.iter().enumerate().take(hm.rows) {
            if p <= 0.0 {
                continue;
            }
            let g = grey(p);
            let y = j as f64;
            cells.push(Rectangle::new(
                [(x0, y - 0.5), (x1, y + 0.5)],
                RGBColor(g, g, g).filled(),
            ));
        }
    }
    chart.draw_series(cells).map_err(err)?;
    let clamp = |y: f64| y.clamp(-0.5, top);
    let centre: Vec<(f64, f64)> = ks
        .iter()
        .zip(&hm.centre)
        .map(|(&k, &y)| (k, clamp(y)))
        .collect();
    let red = RGBColor(210, 30, 30);
    let blue = RGBColor(30, 80, 220);
    chart
        .draw_series(LineSeries::new(centre, red.stroke_width(3)))
        .map_err(err)?;
    let mut legend = vec![(hm.centre_label.clone(), red, 3)];
    if let Some(spread) = &hm.spread {
        let pts: Vec<(f64, f64)> = ks
            .iter()
            .zip(spread)
            .map(|(&k, &y)| (k, clamp(y)))
            .collect();
        chart
            .draw_series(LineSeries::new(pts, blue.stroke_width(1)))
            .map_err(err)?;
        legend.push(("standard deviation".into(), blue, 1));
    }
    let (x_px, y_px) = chart.plotting_area().get_pixel_range();
    // Line legend under the axis description.
    let (w, h) = root.dim_in_pixel();
    let mut lx = x_px.start;
    for (label, colour, width) in legend {
        let y = h as i32 - 14;
        root.draw(&PathElement::new(
            vec![(lx, y), (lx + 24, y)],
            colour.stroke_width(width),
        ))
        .map_err(err)?;
        root.draw(&Text::new(label.clone(), (lx + 30, y - 7), (FONT, 13)))
            .map_err(err)?;
        lx += 60 + 8 * label.len() as i32;
    }
    // Grey-scale key: class probability, on the same square-root scale.
    let (bx, bw) = (x_px.end + 24, 18);
    let (b0, b1) = (y_px.start + 20, y_px.end);
    let span = (b1 - b0).max(1);
    for py in b0..b1 {
        // Top is probability 1; position is linear in the grey level.
        let r = f64::from(py - b0) / f64::from(span);
        let p = (1.0 - r).powi(2);
        let g = grey(p);
        root.draw(&PathElement::new(
            vec![(bx, py), (bx + bw, py)],
            RGBColor(g, g, g),
        ))
        .map_err(err)?;
    }
    root.draw(&Rectangle::new([(bx, b0), (bx + bw, b1)], BLACK))
        .map_err(err)?;
    root.draw(&Text::new("probability", (bx - 20, b0 - 18), (FONT, 13)))
        .map_err(err)?;
    for p in [1.0, 0.5, 0.2, 0.1, 0.05, 0.01, 0.0] {
        let py = b0 + ((1.0 - f64::sqrt(p)) * f64::from(span)).round() as i32;
        key_tick(root, bx + bw, py, trim(p))?;
    }
    let _ = w;
    Ok(())
}

/// Values over a grid of two parameters, drawn as coloured cells with a
/// colour key: an open road's outflow over (alpha, beta).
#[derive(Debug, Clone)]
pub struct ColourGrid {
    /// Title.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// The x values, ascending or not (each cell spans half-way to its
    /// neighbours in sorted order).
    pub xs: Vec<f64>,
    /// The y values.
    pub ys: Vec<f64>,
    /// `values[i][j]` at (`xs[i]`, `ys[j]`); NaN: no value (left white).
    pub values: Vec<Vec<f64>>,
    /// The colour key's label, with unit.
    pub key_label: String,
}

/// Most cells along either axis that still get their value written in them.
const MAX_ANNOTATED: usize = 12;

/// Viridis, from the dark low end to the bright high end, by linear
/// interpolation between nine of its colours: perceptually even, readable
/// in grey and by most colour-blind readers.
/// One tick of a colour key whose right edge is at `x`: a short mark at
/// height `py` and the value's label beside it.
fn key_tick<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    x: i32,
    py: i32,
    label: String,
) -> io::Result<()> {
    root.draw(&PathElement::new(vec![(x, py), (x + 4, py)], BLACK))
        .map_err(err)?;
    root.draw(&Text::new(label, (x + 7, py - 7), (FONT, 12)))
        .map_err(err)?;
    Ok(())
}

/// The ticks of a linear colour key from `k0` to `k1`: at most about
/// eight round values, each with its label, in as many decimals as the
/// spacing needs (three at least, as every label has had), so that two
/// ticks never read the same (0.0005 apart, both would read 0.001 in
/// three).
fn key_ticks(k0: f64, k1: f64) -> Vec<(f64, String)> {
    let step = round_step((k1 - k0) / 8.0);
    let decimals = (-step.log10() - 1e-9).ceil().max(3.0) as usize;
    let first = (k0 / step).ceil() as i64;
    let last = (k1 / step + 1e-9).floor() as i64;
    (first..=last)
        .map(|n| {
            let v = n as f64 * step;
            (v, trim_to(v, decimals))
        })
        .collect()
}

fn viridis(t: f64) -> RGBColor {
    const V: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (V.len() - 1) as f64;
    let i = (x.floor() as usize).min(V.len() - 2);
    let f = x - i as f64;
    let mix = |a: u8, b: u8| (f64::from(a) + f * (f64::from(b) - f64::from(a))).round() as u8;
    let (a, b) = (V[i], V[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The edges of the cells around sorted values: half-way to each
/// neighbour, and as far again at both ends (a single value spans 0.1).
fn cell_edges(values: &[f64]) -> Vec<(f64, f64)> {
    let mut sorted: Vec<f64> = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    values
        .iter()
        .map(|&v| {
            let i = sorted.iter().position(|&s| s == v).unwrap_or(0);
            let below = i.checked_sub(1).map(|j| sorted[j]);
            let above = sorted.get(i + 1).copied();
            let lo = match (below, above) {
                (Some(b), _) => (v + b) / 2.0,
                (None, Some(a)) => v - (a - v) / 2.0,
                (None, None) => v - 0.05,
            };
            let hi = match (below, above) {
                (_, Some(a)) => (v + a) / 2.0,
                (Some(b), None) => v + (v - b) / 2.0,
                (None, None) => v + 0.05,
            };
            (lo, hi)
        })
        .collect()
}

/// The smallest of 1, 2 and 5 times a power of ten that is at least `raw`:
/// the spacing of a key's ticks, so that they fall on round values.
fn round_step(raw: f64) -> f64 {
    if !raw.is_finite() || raw <= 0.0 {
        return 1.0;
    }
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|&s| s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * mag)
}

/// Label every how many values of an axis of `n` (at most about 20 labels).
fn label_every(n: usize) -> usize {
    n.div_ceil(20).max(1)
}

/// Writes a colour grid as PNG and SVG (`stem.png`, `stem.svg`).
pub fn colour_grid_png_svg(dir: &Path, stem: &str, grid: &ColourGrid) -> io::Result<()> {
    png_svg(dir, stem, (900, 720), grid)
}

fn draw_colour_grid<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    g: &ColourGrid,
) -> io::Result<()> {
    root.fill(&WHITE).map_err(err)?;
    let (xe, ye) = (cell_edges(&g.xs), cell_edges(&g.ys));
    let span = |e: &[(f64, f64)]| {
        let lo = e.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
        let hi = e.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        if lo.is_finite() && hi > lo {
            lo..hi
        } else {
            0.0..1.0
        }
    };
    let finite = || g.values.iter().flatten().copied().filter(|v| v.is_finite());
    let vmin = finite().fold(f64::INFINITY, f64::min);
    let vmax = finite().fold(f64::NEG_INFINITY, f64::max);
    // The key runs from 0 (a road nothing crosses) unless values are
    // negative, so colours compare across diagrams of one scale.
    let (k0, k1) = if vmin.is_finite() {
        let lo = vmin.min(0.0);
        (lo, if vmax > lo { vmax } else { lo + 1.0 })
    } else {
        (0.0, 1.0)
    };
    let scale = |v: f64| (v - k0) / (k1 - k0);
    // Long parameter lists (TOCA's) in a smaller font, to fit the width.
    let size = if g.title.len() > 90 { 14.0 } else { 17.0 };
    let (area, caption) = title_area(root, &g.title, size, (14, 14, 130))?;
    let mut chart = titled(&area, caption, size, 14, (56, 70))
        .margin_right(130)
        .build_cartesian_2d(span(&xe), span(&ye))
        .map_err(err)?;
    // The axes are labelled at the grid's own values (below), the centres
    // of the cells, not at round numbers that may fall on their edges.
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(&g.x_label)
        .y_desc(&g.y_label)
        .x_labels(0)
        .y_labels(0)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(err)?;
    let anchored = |h, v| {
        TextStyle::from((FONT, 14).into_font()).pos(plotters::style::text_anchor::Pos::new(h, v))
    };
    use plotters::style::text_anchor::{HPos, VPos};
    let (x_base, y_base) = (span(&ye).start, span(&xe).start);
    for (k, &x) in g.xs.iter().enumerate() {
        if k % label_every(g.xs.len()) != 0 {
            continue;
        }
        let (px, py) = chart.backend_coord(&(x, x_base));
        root.draw(&PathElement::new(vec![(px, py), (px, py + 5)], BLACK))
            .map_err(err)?;
        root.draw(&Text::new(
            trim(x),
            (px, py + 8),
            anchored(HPos::Center, VPos::Top),
        ))
        .map_err(err)?;
    }
    for (k, &y) in g.ys.iter().enumerate() {
        if k % label_every(g.ys.len()) != 0 {
            continue;
        }
        let (px, py) = chart.backend_coord(&(y_base, y));
        root.draw(&PathElement::new(vec![(px - 5, py), (px, py)], BLACK))
            .map_err(err)?;
        root.draw(&Text::new(
            trim(y),
            (px - 8, py),
            anchored(HPos::Right, VPos::Center),
        ))
        .map_err(err)?;
    }
    let mut cells = Vec::new();
    for (i, col) in g.values.iter().enumerate().take(g.xs.len()) {
        for (j, &v) in col.iter().enumerate().take(g.ys.len()) {
            if !v.is_finite() {
                continue;
            }
            cells.push(Rectangle::new(
                [(xe[i].0, ye[j].0), (xe[i].1, ye[j].1)],
                viridis(scale(v)).filled(),
            ));
        }
    }
    chart.draw_series(cells).map_err(err)?;
    if g.xs.len() <= MAX_ANNOTATED && g.ys.len() <= MAX_ANNOTATED {
        let centred = |colour: &'static RGBColor| {
            TextStyle::from((FONT, 13).into_font()).color(colour).pos(
                plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Center,
                    plotters::style::text_anchor::VPos::Center,
                ),
            )
        };
        let largest = g
            .values
            .iter()
            .flatten()
            .filter(|v| v.is_finite())
            .fold(0.0f64, |m, v| m.max(v.abs()));
        let decimals = cell_decimals(largest);
        for (i, col) in g.values.iter().enumerate().take(g.xs.len()) {
            for (j, &v) in col.iter().enumerate().take(g.ys.len()) {
                if !v.is_finite() {
                    continue;
                }
                // Dark text on the bright end of the scale, white elsewhere.
                let ink = if scale(v) > 0.6 { &BLACK } else { &WHITE };
                let at = chart.backend_coord(&(g.xs[i], g.ys[j]));
                root.draw(&Text::new(format!("{v:.decimals$}"), at, centred(ink)))
                    .map_err(err)?;
            }
        }
    }
    // The colour key, right of the plot, on the same linear scale.
    let (x_px, y_px) = chart.plotting_area().get_pixel_range();
    let (bx, bw) = (x_px.end + 30, 20);
    let (b0, b1) = (y_px.start + 24, y_px.end);
    let height = (b1 - b0).max(1);
    for py in b0..b1 {
        let t = 1.0 - f64::from(py - b0) / f64::from(height);
        root.draw(&PathElement::new(vec![(bx, py), (bx + bw, py)], viridis(t)))
            .map_err(err)?;
    }
    root.draw(&Rectangle::new([(bx, b0), (bx + bw, b1)], BLACK))
        .map_err(err)?;
    for (v, label) in key_ticks(k0, k1) {
        let t = (v - k0) / (k1 - k0);
        let py = b1 - (t * f64::from(height)).round() as i32;
        key_tick(root, bx + bw, py, label)?;
    }
    let key_style = TextStyle::from((FONT, 13).into_font())
        .transform(plotters::style::FontTransform::Rotate270)
        .pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Top,
        ));
    root.draw(&Text::new(
        g.key_label.clone(),
        (bx - 22, (b0 + b1) / 2),
        key_style,
    ))
    .map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_grids_of_small_values_keep_three_significant_digits() {
        // TASEP currents up to 0.25: three decimals, as always.
        assert_eq!(cell_decimals(0.256), 3);
        assert_eq!(cell_decimals(1795.6), 3);
        assert_eq!(cell_decimals(0.0), 3);
        assert_eq!(cell_decimals(f64::NAN), 3);
        // Lane-change rates: 0.0032 -> 0.00320, so 0.0017 and 0.0021 differ.
        assert_eq!(cell_decimals(0.0032), 5);
        assert_eq!(cell_decimals(0.05), 4);
        assert_eq!(cell_decimals(1e-12), 8);
    }

    /// The RGB pixels of a chart drawn by `draw` on an image of `size`.
    fn pixels(
        size: (u32, u32),
        draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> io::Result<()>,
    ) -> Vec<u8> {
        let mut buf = vec![255u8; size.0 as usize * size.1 as usize * 3];
        render(
            BitMapBackend::with_buffer(&mut buf, size).into_drawing_area(),
            draw,
        )
        .unwrap();
        buf
    }

    /// Whether pixel (x, y) of an image `width` wide is not white.
    fn ink(buf: &[u8], width: u32, (x, y): (u32, u32)) -> bool {
        let i = (y as usize * width as usize + x as usize) * 3;
        buf[i..i + 3] != [255, 255, 255]
    }

    /// A title too long for one line (an open-road sweep's of TOCA on three
    /// road lanes) is drawn whole: nothing touches the image's sides in the
    /// title's rows, where a caption wider than the image was cut off.
    #[test]
    fn long_titles_are_wrapped_not_cut_off() {
        let title = "Share of the vehicles in the right lane (road lane 0) over (alpha, beta): \
                     toca K=200 vmax=5 p0=0 p=0 lanes=3 asymmetric pac=0.9 pdc=0.9 H=1.12 \
                     N0=0 random/zero W=20 T=50";
        let grid = ColourGrid {
            title: title.into(),
            x_label: "alpha".into(),
            y_label: "beta".into(),
            xs: vec![0.1, 0.5],
            ys: vec![0.5, 0.9],
            values: vec![vec![0.6, 0.5], vec![0.4, 0.3]],
            key_label: "N_l / N".into(),
        };
        let lines = Lines {
            title: title.into(),
            x_label: "k".into(),
            y_label: "q".into(),
            curves: vec![Curve {
                label: "a".into(),
                points: vec![(0.1, 0.2), (0.2, 0.3)],
                errors: Vec::new(),
            }],
        };
        let bars = Bars {
            title: title.into(),
            x_label: "Speed v [cells/s]".into(),
            origin: 0.0,
            width: 1.0,
            probabilities: vec![0.2, 0.8],
            infinite: None,
            open_last: false,
        };
        let heat = HeatMap {
            title: title.into(),
            y_label: "Speed v [cells/s]".into(),
            rows: 2,
            row_labels: vec!["0".into(), "1".into()],
            columns: vec![(0.1, vec![0.5, 0.5])],
            centre: vec![0.5],
            centre_label: "space-mean speed".into(),
            spread: None,
            edge_labels: false,
        };
        // Each chart's width and pixels.
        fn shot(
            size: (u32, u32),
            draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> io::Result<()>,
        ) -> (u32, Vec<u8>) {
            (size.0, pixels(size, draw))
        }
        let charts = [
            (
                "colour grid",
                shot((900, 720), |r| draw_colour_grid(r, &grid)),
            ),
            ("lines", shot((900, 600), |r| draw_lines(r, &lines))),
            ("histogram", shot((900, 500), |r| draw_histogram(r, &bars))),
            ("heat map", shot((960, 600), |r| draw_heatmap(r, &heat))),
        ];
        for (name, (w, buf)) in charts {
            let title_rows = 0..40;
            assert!(
                title_rows
                    .clone()
                    .any(|y| (0..w).any(|x| ink(&buf, w, (x, y)))),
                "{name}: no title"
            );
            for y in title_rows {
                for x in (0..4).chain(w - 4..w) {
                    assert!(
                        !ink(&buf, w, (x, y)),
                        "{name}: the title reaches ({x}, {y})"
                    );
                }
            }
        }
    }

    /// The ticks of a colour key read as different values, however small
    /// the spacing (an open road's lane changes per vehicle and step reach
    /// 0.002, ticks 0.0005 apart), and round values keep their labels.
    #[test]
    fn colour_key_ticks_read_as_different_values() {
        for (k1, some) in [
            (0.0023, "0.0015"),
            (0.6, "0.3"),
            (1800.0, "1000"),
            (2e-5, "0.00001"),
        ] {
            let ticks = key_ticks(0.0, k1);
            let labels: Vec<&str> = ticks.iter().map(|t| t.1.as_str()).collect();
            let mut distinct = labels.clone();
            distinct.dedup();
            assert_eq!(distinct, labels, "0..{k1}");
            assert!(labels.contains(&some), "0..{k1}: {labels:?}");
            assert_eq!(labels[0], "0", "0..{k1}");
        }
    }

    /// A heat map's line legend, under the plot, has a row of its own: the
    /// axis description above it and the legend are two bands of ink with
    /// white between, where the legend's second entry ran into the
    /// description.
    #[test]
    fn heat_map_legend_keeps_clear_of_the_axis_description() {
        let heat = HeatMap {
            title: "Speed distribution vs density".into(),
            y_label: "Speed v [cells/s]".into(),
            rows: 6,
            row_labels: (0..6).map(|v| v.to_string()).collect(),
            columns: vec![(0.1, vec![0.0, 0.0, 0.0, 0.0, 0.0, 1.0])],
            centre: vec![5.0],
            centre_label: "space-mean speed".into(),
            spread: Some(vec![0.0]),
            edge_labels: false,
        };
        let (w, h) = (960, 600);
        let buf = pixels((w, h), |r| draw_heatmap(r, &heat));
        let inked: Vec<bool> = (h - 60..h)
            .map(|y| (0..w).any(|x| ink(&buf, w, (x, y))))
            .collect();
        let bands = inked
            .iter()
            .zip(std::iter::once(&false).chain(&inked))
            .filter(|&(&now, &before)| now && !before)
            .count();
        assert_eq!(bands, 2, "{inked:?}");
    }

    #[test]
    fn charts_render_to_files() {
        let dir = tempfile::tempdir().unwrap();
        let bars = Bars {
            title: "t".into(),
            x_label: "Time gap g_t [s]".into(),
            origin: 0.0,
            width: 0.5,
            probabilities: vec![0.2, 0.3],
            infinite: Some(0.5),
            open_last: false,
        };
        histogram_png(&dir.path().join("h.png"), &bars).unwrap();
        let lines = Lines {
            title: "q".into(),
            x_label: "k".into(),
            y_label: "q".into(),
            curves: vec![Curve {
                label: "a".into(),
                points: vec![(0.1, 0.2), (0.2, 0.3)],
                errors: vec![0.01, f64::NAN],
            }],
        };
        lines_png_svg(dir.path(), "fd", &lines).unwrap();
        let svg = std::fs::read_to_string(dir.path().join("fd.svg")).unwrap();
        assert!(svg.contains("<svg"));
        let img = Image {
            width: 3,
            height: 2,
            rgb: vec![0; 18],
        };
        spacetime_png(
            &dir.path().join("st.png"),
            &img,
            (0, 3),
            (0, 1),
            "x",
            &[("a".into(), [1, 2, 3])],
        )
        .unwrap();
        let grid = ColourGrid {
            title: "J".into(),
            x_label: "alpha".into(),
            y_label: "beta".into(),
            xs: vec![0.1, 0.5],
            ys: vec![0.9],
            values: vec![vec![0.09], vec![f64::NAN]],
            key_label: "J".into(),
        };
        colour_grid_png_svg(dir.path(), "cg", &grid).unwrap();
        assert_eq!(
            cell_edges(&[0.5, 0.25]),
            vec![(0.375, 0.625), (0.125, 0.375)]
        );
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
        for (raw, step) in [(0.0512, 0.1), (0.03, 0.05), (0.2, 0.2), (3.0, 5.0)] {
            assert!((round_step(raw) - step).abs() < 1e-12, "{raw}");
        }
        assert_eq!(viridis(1.0), RGBColor(253, 231, 37));
        for f in ["h.png", "fd.png", "st.png", "cg.png"] {
            let bytes = std::fs::read(dir.path().join(f)).unwrap();
            assert_eq!(&bytes[1..4], b"PNG", "{f}");
        }
        let long = Bars {
            probabilities: vec![0.001; 1000],
            infinite: None,
            ..bars.clone()
        };
        let cut = shorten(&long, 120);
        assert_eq!(cut.probabilities.len(), 120);
        assert!(cut.open_last);
        assert!((cut.probabilities.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        assert_eq!(shorten(&bars, 120).probabilities, bars.probabilities);
        assert_eq!(trim(1.25), "1.25");
        assert_eq!(trim(2.0), "2");
        assert_eq!(trim(0.0), "0");
    }
}
