//! Time-series charts and histograms, rendered with plotters to SVG or PNG.

use std::path::Path;

use plotters::coord::combinators::LogCoord;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::font::{font_status, text_width, FontStatus, TextFallback};
use crate::PlotError;

/// Default output size in pixels (width, height).
pub const DEFAULT_SIZE: (u32, u32) = (900, 400);

pub(crate) const FONT: &str = "sans-serif";
const SPAN_COLOR: RGBColor = RGBColor(230, 80, 40);
const HLINE_COLOR: RGBColor = RGBColor(90, 90, 90);
pub(crate) const BAR_COLOR: RGBColor = RGBColor(60, 110, 190);
pub(crate) const MARKER_COLOR: RGBColor = RGBColor(180, 0, 0);
/// A chart labels its spans when it has at most this many (see [`Timeline`] for more).
const SPAN_LABELS_MAX: usize = 4;

/// A time series, already reduced to at most a few thousand points
/// (see [`Decimator`](crate::Decimator)).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    /// Legend name.
    pub name: String,
    /// (x, y) points in x order. Non-finite points are skipped when drawing.
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series named `name` with these points.
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
        }
    }
}

/// What a shaded span is: an injected fault, or a window in which something stopped the
/// loop, by who caused it. Each kind has its colour, the same on every chart and on the
/// [`Timeline`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SpanKind {
    /// An injected fault (its window, recovery included).
    #[default]
    Fault,
    /// A window the machine caused (steal, run-queue wait), measured.
    Machine,
    /// A window the harness caused (its own process late).
    Harness,
    /// A window the controller caused (its steps took the time).
    Controller,
}

impl SpanKind {
    /// Every kind, in legend order.
    pub const ALL: [SpanKind; 4] = [
        SpanKind::Fault,
        SpanKind::Machine,
        SpanKind::Harness,
        SpanKind::Controller,
    ];

    /// The legend's name.
    pub fn name(self) -> &'static str {
        match self {
            SpanKind::Fault => "fault",
            SpanKind::Machine => "stall: machine",
            SpanKind::Harness => "stall: harness",
            SpanKind::Controller => "stall: controller",
        }
    }

    pub(crate) fn color(self) -> &'static RGBColor {
        const MACHINE: RGBColor = RGBColor(110, 110, 110);
        const HARNESS: RGBColor = RGBColor(140, 60, 200);
        const CONTROLLER: RGBColor = RGBColor(200, 20, 20);
        match self {
            SpanKind::Fault => &SPAN_COLOR,
            SpanKind::Machine => &MACHINE,
            SpanKind::Harness => &HARNESS,
            SpanKind::Controller => &CONTROLLER,
        }
    }
}

/// A shaded time span on a chart (an injected fault, a stall), with its label.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Span {
    /// Start of the span, in x units (seconds).
    pub start_s: f64,
    /// End of the span, in x units (seconds).
    pub end_s: f64,
    /// What it is: a timeline lane's name (a chart shades the span in its kind's colour and
    /// leaves the names to the [`Timeline`], where they do not overlap).
    pub label: String,
    /// Its kind (colour).
    pub kind: SpanKind,
}

impl Span {
    /// A fault span from `start_s` to `end_s` labelled `label`.
    pub fn new(start_s: f64, end_s: f64, label: impl Into<String>) -> Self {
        Self {
            start_s,
            end_s,
            label: label.into(),
            kind: SpanKind::Fault,
        }
    }
}

/// A vertical line at a time, labelled: where a gate failed.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Marker {
    /// The time, in x units (seconds).
    pub x_s: f64,
    /// What happened there (`A tracking error > 2 deg`).
    pub label: String,
}

/// A line chart: several series over a shared x axis, with fault spans and
/// reference lines.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Chart {
    /// Caption above the chart.
    pub title: String,
    /// x-axis description.
    pub x_label: String,
    /// y-axis description.
    pub y_label: String,
    /// The series, each with its own colour and legend entry.
    pub series: Vec<Series>,
    /// Shaded spans (faults), drawn behind the series, labelled.
    pub spans: Vec<Span>,
    /// Optional horizontal lines (e.g. a bound, the saturation limit): (value, label).
    pub hlines: Vec<(f64, String)>,
    /// Logarithmic y axis. Values <= 0 are clamped to the smallest positive
    /// value, and the title says so.
    pub log_y: bool,
    /// Vertical markers (where a gate failed), labelled at the top.
    pub markers: Vec<Marker>,
}

impl Chart {
    /// An empty linear chart with these labels.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            ..Self::default()
        }
    }
}

/// Write `chart` to `path`, as SVG or PNG by the extension, at [`DEFAULT_SIZE`].
pub fn write_chart(path: &Path, chart: &Chart) -> Result<(), PlotError> {
    write_chart_sized(path, chart, DEFAULT_SIZE)
}

/// Write `chart` to `path` at `size` (width, height) pixels.
pub fn write_chart_sized(path: &Path, chart: &Chart, size: (u32, u32)) -> Result<(), PlotError> {
    output(path, size, &PreparedChart::new(chart))
}

// ---------------------------------------------------------------------------
// Output plumbing

pub(crate) type DrawResult = Result<(), String>;

/// Something that can draw itself on any plotters backend.
pub(crate) trait Render {
    fn render<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult;
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Svg,
    Png,
}

fn format_of(path: &Path) -> Result<Format, PlotError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("svg") => Ok(Format::Svg),
        Some("png") => Ok(Format::Png),
        _ => Err(PlotError::UnsupportedFormat {
            path: path.to_owned(),
        }),
    }
}

pub(crate) fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

pub(crate) fn output<T: Render>(path: &Path, size: (u32, u32), item: &T) -> Result<(), PlotError> {
    let size = (size.0.max(200), size.1.max(150));
    let render_err = |message: String| PlotError::Render {
        path: path.to_owned(),
        message,
    };
    match format_of(path)? {
        Format::Svg => {
            let mut svg = String::new();
            {
                let backend = TextFallback::new(
                    SVGBackend::with_string(&mut svg, size),
                    font_status().is_loaded(),
                );
                let root = backend.into_drawing_area();
                item.render(&root).map_err(render_err)?;
                root.present().map_err(|e| render_err(err(e)))?;
            }
            std::fs::write(path, svg).map_err(|e| PlotError::io(path, e))
        }
        Format::Png => {
            if let FontStatus::Missing(tried) = font_status() {
                return Err(PlotError::FontNotFound {
                    path: path.to_owned(),
                    tried: tried.clone(),
                });
            }
            // Create (truncate) the file first so I/O problems surface as I/O errors.
            std::fs::File::create(path).map_err(|e| PlotError::io(path, e))?;
            let root = BitMapBackend::new(path, size).into_drawing_area();
            item.render(&root).map_err(render_err)?;
            root.present().map_err(|e| render_err(err(e)))
        }
    }
}

// ---------------------------------------------------------------------------
// Ranges and formatting

/// A finite, non-degenerate axis range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct AxisRange {
    pub(crate) lo: f64,
    pub(crate) hi: f64,
}

/// Min and max of the finite values, if any.
pub(crate) fn extent(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

impl AxisRange {
    /// Linear range over `ext` (or `default`), padded when it has (almost) zero
    /// width, and widened by `margin` of its width on each side.
    pub(crate) fn linear(ext: Option<(f64, f64)>, default: (f64, f64), margin: f64) -> Self {
        let (mut lo, mut hi) = ext.unwrap_or(default);
        let mag = lo.abs().max(hi.abs());
        let width = hi - lo;
        if !(width.is_finite() && width > mag * 1e-12 && width > f64::MIN_POSITIVE) {
            let pad = if mag > 0.0 && mag.is_finite() {
                mag * 0.1
            } else {
                1.0
            };
            lo -= pad;
            hi += pad;
        } else {
            lo -= width * margin;
            hi += width * margin;
        }
        if !(lo.is_finite() && hi.is_finite() && hi > lo) {
            // Values near f64::MAX: fall back to something drawable.
            lo = f64::MIN / 4.0;
            hi = f64::MAX / 4.0;
        }
        Self { lo, hi }
    }

    /// Logarithmic range over the positive `ext` (or `default`), padded by a
    /// factor when degenerate and widened a little.
    fn log(ext: Option<(f64, f64)>, default: (f64, f64)) -> Self {
        let (lo, hi) = ext.unwrap_or(default);
        let (mut lo, mut hi) = if hi / lo < 1.0 + 1e-9 {
            (lo / 2.0, hi * 2.0)
        } else {
            (lo / 1.25, hi * 1.25)
        };
        if !(lo > 0.0 && lo.is_finite()) {
            lo = f64::MIN_POSITIVE;
        }
        if !(hi.is_finite() && hi > lo) {
            hi = f64::MAX / 4.0;
        }
        Self { lo, hi }
    }
}

/// Compact tick label: plain decimals for ordinary magnitudes, exponent otherwise.
pub(crate) fn fmt_num(v: f64) -> String {
    if v == 0.0 {
        return "0".to_owned();
    }
    let a = v.abs();
    if !(1e-3..1e6).contains(&a) {
        return format!("{v:.2e}");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_owned()
    } else {
        s.to_owned()
    }
}

/// `v` with about 4 significant digits, for notes in titles.
fn fmt_sig(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || !(1e-3..1e6).contains(&a) {
        return fmt_num(v);
    }
    let decimals = (3 - libm::log10(a).floor() as i32).max(0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    }
}

pub(crate) fn text_style(size: u32, color: &'static RGBColor) -> TextStyle<'static> {
    TextStyle::from((FONT, size).into_font()).color(color)
}

/// A chart's frame: the caption, f64 axes (`x`, `y`) with their descriptions and the mesh
/// (fewer, unlit light lines on a log axis), the same for the line charts and the histograms.
pub(crate) fn xy_chart<'a, DB, Y>(
    root: &'a DrawingArea<DB, Shift>,
    title: &str,
    x: RangedCoordf64,
    y: Y,
    (x_desc, y_desc): (&str, &str),
    log_y: bool,
) -> Result<ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>, String>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut ctx = ChartBuilder::on(root)
        .caption(title, (FONT, 20))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(72)
        .build_cartesian_2d(x, y)
        .map_err(err)?;
    ctx.configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&|v| fmt_num(*v))
        .y_label_formatter(&|v| fmt_num(*v))
        .label_style((FONT, 12))
        .axis_desc_style((FONT, 14))
        .bold_line_style(BLACK.mix(0.15))
        .light_line_style(if log_y {
            BLACK.mix(0.0)
        } else {
            BLACK.mix(0.04)
        })
        .y_labels(if log_y { 6 } else { 10 })
        .draw()
        .map_err(err)?;
    Ok(ctx)
}

/// Draw a centred "no data" notice over the plotting area (pixel coordinates).
pub(crate) fn draw_no_data<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    plot_px: (std::ops::Range<i32>, std::ops::Range<i32>),
    message: &str,
) -> DrawResult {
    let (xs, ys) = plot_px;
    let center = ((xs.start + xs.end) / 2, (ys.start + ys.end) / 2);
    let style = text_style(24, &RGBColor(120, 120, 120)).pos(Pos::new(HPos::Center, VPos::Center));
    root.draw(&Text::new(message.to_owned(), center, style))
        .map_err(err)
}

// ---------------------------------------------------------------------------
// Line charts

#[derive(Debug)]
struct PreparedChart<'a> {
    chart: &'a Chart,
    title: String,
    /// Cleaned points per series (finite; clamped for log y).
    series: Vec<Vec<(f64, f64)>>,
    hlines: Vec<(f64, &'a str)>,
    has_data: bool,
    x: AxisRange,
    y: AxisRange,
}

/// The chart context the line charts draw their parts on.
type LineCtx<'a, DB, Y> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>;

impl<'a> PreparedChart<'a> {
    /// Clean the chart's data (non-finite points dropped, log-y clamping), note what was
    /// done in the title, and fit the axes.
    fn new(chart: &'a Chart) -> Self {
        let (mut series, skipped) = finite_series(chart);
        let mut notes = Vec::new();
        if skipped > 0 {
            notes.push(format!("{skipped} non-finite points skipped"));
        }
        let mut hlines: Vec<(f64, &str)> = chart
            .hlines
            .iter()
            .filter(|(v, _)| v.is_finite())
            .map(|(v, l)| (*v, l.as_str()))
            .collect();
        if chart.log_y {
            clamp_for_log_y(&mut series, &mut hlines, &mut notes);
        }
        let has_data = series.iter().any(|s| !s.is_empty());
        let (x, y) = axis_ranges(chart, &series, &hlines);
        let mut title = chart.title.clone();
        if !notes.is_empty() {
            title = format!("{title} ({})", notes.join("; "));
        }
        Self {
            chart,
            title,
            series,
            hlines,
            has_data,
            x,
            y,
        }
    }

    /// The frame, then spans, markers, reference lines and series in that order (back to
    /// front), the legend and, without data, the notice.
    fn draw<DB, Y>(&self, root: &DrawingArea<DB, Shift>, y_coord: Y) -> DrawResult
    where
        DB: DrawingBackend,
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let c = self.chart;
        let x_coord: RangedCoordf64 = (self.x.lo..self.x.hi).into();
        let labels = (c.x_label.as_str(), c.y_label.as_str());
        let mut ctx = xy_chart(root, &self.title, x_coord, y_coord, labels, c.log_y)?;
        self.draw_spans(&mut ctx)?;
        self.draw_markers(&mut ctx)?;
        self.draw_hlines(&mut ctx)?;
        self.draw_series(&mut ctx)?;
        let plot_px = ctx.plotting_area().get_pixel_range();
        self.draw_legend(root, plot_px.clone())?;
        if !self.has_data {
            draw_no_data(root, plot_px, "no data")?;
        }
        Ok(())
    }

    /// Spans behind everything else, shaded in their kind's colour, the kinds in the
    /// legend. Up to SPAN_LABELS_MAX spans are labelled at the top, staggered; more would
    /// overlap (a soak's eighteen faults did): their names are the timeline's.
    fn draw_spans<DB, Y>(&self, ctx: &mut LineCtx<'_, DB, Y>) -> DrawResult
    where
        DB: DrawingBackend,
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let (x0, x1, y0, y1) = (self.x.lo, self.x.hi, self.y.lo, self.y.hi);
        let spans = &self.chart.spans;
        let label_spans = spans.len() <= SPAN_LABELS_MAX;
        for (i, span) in spans.iter().enumerate() {
            let (a, b) = (span.start_s.min(span.end_s), span.start_s.max(span.end_s));
            if !(a.is_finite() && b.is_finite()) || b < x0 || a > x1 {
                continue;
            }
            let (a, b) = (a.max(x0), b.min(x1));
            ctx.draw_series(std::iter::once(Rectangle::new(
                [(a, y0), (b, y1)],
                span.kind.color().mix(0.18).filled(),
            )))
            .map_err(err)?;
            if label_spans {
                let color = span.kind.color();
                let offset = 3 + 14 * (i % SPAN_LABELS_MAX) as i32;
                let label = EmptyElement::at((a, y1))
                    + Text::new(span.label.clone(), (3, offset), text_style(12, color));
                ctx.plotting_area().draw(&label).map_err(err)?;
            }
        }
        Ok(())
    }

    /// Markers: a solid line each, the label at the bottom (the spans' are at the top),
    /// staggered.
    fn draw_markers<DB, Y>(&self, ctx: &mut LineCtx<'_, DB, Y>) -> DrawResult
    where
        DB: DrawingBackend,
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let (x0, x1, y0, y1) = (self.x.lo, self.x.hi, self.y.lo, self.y.hi);
        for (i, m) in self.chart.markers.iter().enumerate() {
            if !(m.x_s.is_finite() && (x0..=x1).contains(&m.x_s)) {
                continue;
            }
            ctx.draw_series(std::iter::once(PathElement::new(
                vec![(m.x_s, y0), (m.x_s, y1)],
                MARKER_COLOR.stroke_width(2),
            )))
            .map_err(err)?;
            let offset = -16 - 14 * (i % 4) as i32;
            let label = EmptyElement::at((m.x_s, y0))
                + Text::new(m.label.clone(), (4, offset), text_style(12, &MARKER_COLOR));
            ctx.plotting_area().draw(&label).map_err(err)?;
        }
        Ok(())
    }

    /// Reference lines, dashed, labelled above their left end (the legend is top right).
    fn draw_hlines<DB, Y>(&self, ctx: &mut LineCtx<'_, DB, Y>) -> DrawResult
    where
        DB: DrawingBackend,
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let (x0, x1) = (self.x.lo, self.x.hi);
        for (v, label) in &self.hlines {
            ctx.draw_series(DashedLineSeries::new(
                [(x0, *v), (x1, *v)],
                6,
                4,
                HLINE_COLOR.stroke_width(1),
            ))
            .map_err(err)?;
            let style = text_style(12, &HLINE_COLOR).pos(Pos::new(HPos::Left, VPos::Bottom));
            let text = EmptyElement::at((x0, *v)) + Text::new(label.to_string(), (4, -2), style);
            ctx.plotting_area().draw(&text).map_err(err)?;
        }
        Ok(())
    }

    /// The series, each in its palette colour: a line, or a dot for a single point.
    fn draw_series<DB, Y>(&self, ctx: &mut LineCtx<'_, DB, Y>) -> DrawResult
    where
        DB: DrawingBackend,
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        for (i, points) in self.series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            match points.as_slice() {
                [] => {}
                [p] => {
                    ctx.draw_series(std::iter::once(Circle::new(*p, 3, color.filled())))
                        .map_err(err)?;
                }
                _ => {
                    ctx.draw_series(LineSeries::new(
                        points.iter().copied(),
                        color.stroke_width(1),
                    ))
                    .map_err(err)?;
                }
            }
        }
        Ok(())
    }

    /// Our own legend box (plotters' needs font metrics): top right of the plot.
    fn draw_legend<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        (xs, ys): (std::ops::Range<i32>, std::ops::Range<i32>),
    ) -> DrawResult {
        let kinds: Vec<SpanKind> = SpanKind::ALL
            .into_iter()
            .filter(|k| self.chart.spans.iter().any(|s| s.kind == *k))
            .collect();
        if self.chart.series.is_empty() && kinds.is_empty() {
            return Ok(());
        }
        let style = text_style(12, &BLACK);
        let mut names: Vec<String> = self
            .chart
            .series
            .iter()
            .zip(&self.series)
            .map(|(s, pts)| {
                if pts.is_empty() {
                    format!("{} (no data)", s.name)
                } else {
                    s.name.clone()
                }
            })
            .collect();
        let n_series = names.len();
        names.extend(kinds.iter().map(|k| format!("{} (shaded)", k.name())));
        let text_w = names
            .iter()
            .map(|n| text_width(root, n, &style))
            .max()
            .unwrap_or(0) as i32;
        let line_h = 16;
        let w = text_w + 40;
        let h = line_h * names.len() as i32 + 8;
        let (left, top) = ((xs.end - w - 8).max(xs.start), ys.start + 8);
        root.draw(&Rectangle::new(
            [(left, top), (left + w, top + h)],
            WHITE.mix(0.85).filled(),
        ))
        .map_err(err)?;
        root.draw(&Rectangle::new(
            [(left, top), (left + w, top + h)],
            BLACK.mix(0.4).stroke_width(1),
        ))
        .map_err(err)?;
        for (i, name) in names.iter().enumerate() {
            let y = top + 4 + line_h * i as i32 + line_h / 2;
            if let Some(k) = i.checked_sub(n_series).map(|j| kinds[j]) {
                root.draw(&Rectangle::new(
                    [(left + 6, y - 5), (left + 28, y + 5)],
                    k.color().mix(0.35).filled(),
                ))
                .map_err(err)?;
            } else {
                root.draw(&PathElement::new(
                    vec![(left + 6, y), (left + 28, y)],
                    Palette99::pick(i).to_rgba().stroke_width(2),
                ))
                .map_err(err)?;
            }
            root.draw(&Text::new(
                name.clone(),
                (left + 34, y),
                style.pos(Pos::new(HPos::Left, VPos::Center)),
            ))
            .map_err(err)?;
        }
        Ok(())
    }
}

impl Render for PreparedChart<'_> {
    fn render<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        root.fill(&WHITE).map_err(err)?;
        if self.chart.log_y {
            let y: LogCoord<f64> = (self.y.lo..self.y.hi).log_scale().into();
            self.draw(root, y)
        } else {
            let y: RangedCoordf64 = (self.y.lo..self.y.hi).into();
            self.draw(root, y)
        }
    }
}

/// The chart's series without their non-finite points, and how many points were dropped.
fn finite_series(chart: &Chart) -> (Vec<Vec<(f64, f64)>>, usize) {
    let series: Vec<Vec<(f64, f64)>> = chart
        .series
        .iter()
        .map(|s| {
            s.points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect()
        })
        .collect();
    let skipped: usize = chart
        .series
        .iter()
        .zip(&series)
        .map(|(raw, clean)| raw.points.len() - clean.len())
        .sum();
    (series, skipped)
}

/// For a log y axis: values <= 0 clamped to the smallest positive value (the series
/// emptied when there is none), lines at values <= 0 dropped, each noted in `notes`.
fn clamp_for_log_y(
    series: &mut [Vec<(f64, f64)>],
    hlines: &mut Vec<(f64, &str)>,
    notes: &mut Vec<String>,
) {
    let min_pos = series
        .iter()
        .flatten()
        .map(|p| p.1)
        .chain(hlines.iter().map(|h| h.0))
        .filter(|v| *v > 0.0)
        .fold(f64::INFINITY, f64::min);
    let clamped: usize = series.iter().flatten().filter(|p| p.1 <= 0.0).count();
    if min_pos.is_finite() {
        for p in series.iter_mut().flatten() {
            if p.1 <= 0.0 {
                p.1 = min_pos;
            }
        }
        if clamped > 0 {
            notes.push(format!(
                "log y: {clamped} values <= 0 clamped to {}",
                fmt_sig(min_pos)
            ));
        }
    } else {
        // Nothing positive at all: nothing can be drawn on a log axis.
        for s in series.iter_mut() {
            s.clear();
        }
        if clamped > 0 {
            notes.push(format!("log y: all {clamped} values <= 0"));
        }
    }
    let dropped = hlines.len();
    hlines.retain(|h| h.0 > 0.0);
    if hlines.len() < dropped {
        notes.push("log y: lines at values <= 0 not drawn".to_owned());
    }
}

/// The x range over the points and the spans, the y range over the points and the
/// reference lines (logarithmic for a log-y chart).
fn axis_ranges(
    chart: &Chart,
    series: &[Vec<(f64, f64)>],
    hlines: &[(f64, &str)],
) -> (AxisRange, AxisRange) {
    let span_x = chart.spans.iter().flat_map(|s| [s.start_s, s.end_s]);
    let x_ext = extent(series.iter().flatten().map(|p| p.0).chain(span_x));
    let y_ext = extent(
        series
            .iter()
            .flatten()
            .map(|p| p.1)
            .chain(hlines.iter().map(|h| h.0)),
    );
    let x = AxisRange::linear(x_ext, (0.0, 1.0), 0.0);
    let y = if chart.log_y {
        AxisRange::log(y_ext, (1.0, 10.0))
    } else {
        AxisRange::linear(y_ext, (0.0, 1.0), 0.05)
    };
    (x, y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_range_pads_zero_width() {
        let r = AxisRange::linear(Some((5.0, 5.0)), (0.0, 1.0), 0.05);
        assert!(r.lo < 5.0 && r.hi > 5.0);
        let r = AxisRange::linear(Some((0.0, 0.0)), (0.0, 1.0), 0.05);
        assert_eq!((r.lo, r.hi), (-1.0, 1.0));
        let r = AxisRange::linear(None, (0.0, 1.0), 0.0);
        assert_eq!((r.lo, r.hi), (0.0, 1.0));
        let r = AxisRange::linear(Some((f64::MAX, f64::MAX)), (0.0, 1.0), 0.0);
        assert!(r.lo.is_finite() && r.hi.is_finite() && r.hi > r.lo);
    }

    #[test]
    fn log_range_is_positive_and_padded() {
        let r = AxisRange::log(Some((3.0, 3.0)), (1.0, 10.0));
        assert!(r.lo > 0.0 && r.lo < 3.0 && r.hi > 3.0);
    }

    #[test]
    fn number_format() {
        assert_eq!(fmt_num(0.0), "0");
        assert_eq!(fmt_num(1.5), "1.5");
        assert_eq!(fmt_num(2.0), "2");
        assert_eq!(fmt_num(-0.25), "-0.25");
        assert_eq!(fmt_num(1e-6), "1.00e-6");
        assert_eq!(fmt_num(1.0e7), "1.00e7");
        assert_eq!(fmt_sig(51.18213), "51.18");
        assert_eq!(fmt_sig(0.012345), "0.01235");
        assert_eq!(fmt_sig(1234.6), "1235");
        assert_eq!(fmt_sig(10.0), "10");
    }

    #[test]
    fn extension_decides_format() {
        assert_eq!(format_of(Path::new("a.SVG")).ok(), Some(Format::Svg));
        assert_eq!(format_of(Path::new("a/b.png")).ok(), Some(Format::Png));
        assert!(matches!(
            format_of(Path::new("a.jpg")),
            Err(PlotError::UnsupportedFormat { .. })
        ));
        assert!(format_of(Path::new("noext")).is_err());
    }

    #[test]
    fn log_clamp_is_noted_in_title() {
        let mut c = Chart::new("t", "x", "y");
        c.log_y = true;
        c.series
            .push(Series::new("s", vec![(0.0, 0.0), (1.0, 2.0), (2.0, -1.0)]));
        let p = PreparedChart::new(&c);
        assert!(
            p.title.contains("2 values <= 0 clamped to 2"),
            "{}",
            p.title
        );
        assert!(p.series[0].iter().all(|pt| pt.1 == 2.0));
    }
}
