//! Timelines: faults and stalls on lanes of their own, one per name, the names at the left,
//! so that any number of faults stays legible (a chart's span labels overlap beyond a few).

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::chart::{
    draw_no_data, err, fmt_num, output, text_style, DrawResult, Render, FONT, MARKER_COLOR,
};
use crate::font::text_width;
use crate::{Marker, PlotError, Span, SpanKind, DEFAULT_SIZE};

/// A timeline: one lane per name (a fault, a kind of stall), its spans drawn as bars in the
/// kind's colour, the lane's name at its left, so that any number of faults stay legible.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Timeline {
    /// Caption above the chart.
    pub title: String,
    /// The time axis, s: `[0, duration_s]`.
    pub duration_s: f64,
    /// The lanes, top to bottom.
    pub lanes: Vec<Lane>,
    /// Vertical markers over every lane (gate failures).
    pub markers: Vec<Marker>,
}

/// One lane of a [`Timeline`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Lane {
    /// Its name, drawn at its left.
    pub name: String,
    /// The colour of its bars.
    pub kind: SpanKind,
    /// Its spans, (start, end) s.
    pub spans: Vec<(f64, f64)>,
}

impl Timeline {
    /// The lanes of `spans`: one per distinct (label, kind), in the order of their first
    /// span.
    pub fn lanes_of(spans: &[Span]) -> Vec<Lane> {
        let mut lanes: Vec<Lane> = Vec::new();
        for s in spans {
            match lanes
                .iter_mut()
                .find(|l| l.name == s.label && l.kind == s.kind)
            {
                Some(l) => l.spans.push((s.start_s, s.end_s)),
                None => lanes.push(Lane {
                    name: s.label.clone(),
                    kind: s.kind,
                    spans: vec![(s.start_s, s.end_s)],
                }),
            }
        }
        lanes
    }

    /// The pixel size it is drawn at: [`DEFAULT_SIZE`]'s width, 22 px per lane.
    pub fn size(&self) -> (u32, u32) {
        (DEFAULT_SIZE.0, 110 + 22 * self.lanes.len().max(1) as u32)
    }
}

/// Write `t` to `path`, as SVG or PNG by the extension, at [`Timeline::size`].
pub fn write_timeline(path: &Path, t: &Timeline) -> Result<(), PlotError> {
    output(path, t.size(), t)
}

/// The chart context a timeline draws on: time across, one unit per lane down.
type LaneCtx<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

impl Render for Timeline {
    fn render<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        root.fill(&WHITE).map_err(err)?;
        let n = self.lanes.len().max(1);
        let t1 = if self.duration_s.is_finite() && self.duration_s > 0.0 {
            self.duration_s
        } else {
            1.0
        };
        let mut ctx = self.frame(root, n, t1)?;
        for (i, lane) in self.lanes.iter().enumerate() {
            draw_lane(root, &mut ctx, lane, (i, n), t1)?;
        }
        self.draw_markers(&mut ctx, n, t1)?;
        if self.lanes.is_empty() {
            draw_no_data(
                root,
                ctx.plotting_area().get_pixel_range(),
                "no faults, no stalls",
            )?;
        }
        Ok(())
    }
}

impl Timeline {
    /// The frame: the caption, the time axis `[0, t1]` with its mesh, `n` lanes and room at
    /// the left for the widest lane name.
    fn frame<'a, DB: DrawingBackend>(
        &self,
        root: &'a DrawingArea<DB, Shift>,
        n: usize,
        t1: f64,
    ) -> Result<LaneCtx<'a, DB>, String> {
        let label_style = text_style(12, &BLACK);
        let name_w = self
            .lanes
            .iter()
            .map(|l| text_width(root, &l.name, &label_style))
            .max()
            .unwrap_or(40)
            .clamp(40, 400) as i32;
        let x_coord: RangedCoordf64 = (0.0..t1).into();
        let y_coord: RangedCoordf64 = (0.0..n as f64).into();
        let mut ctx = ChartBuilder::on(root)
            .caption(&self.title, (FONT, 20))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(name_w + 12)
            .build_cartesian_2d(x_coord, y_coord)
            .map_err(err)?;
        ctx.configure_mesh()
            .x_desc("t, s")
            .x_label_formatter(&|v| fmt_num(*v))
            .disable_y_mesh()
            .y_labels(0)
            .label_style((FONT, 12))
            .axis_desc_style((FONT, 14))
            .bold_line_style(BLACK.mix(0.15))
            .light_line_style(BLACK.mix(0.04))
            .draw()
            .map_err(err)?;
        Ok(ctx)
    }

    /// The markers: a solid line each over every lane, the label at the top, staggered.
    fn draw_markers<DB: DrawingBackend>(
        &self,
        ctx: &mut LaneCtx<'_, DB>,
        n: usize,
        t1: f64,
    ) -> DrawResult {
        for (i, m) in self.markers.iter().enumerate() {
            if !(m.x_s.is_finite() && (0.0..=t1).contains(&m.x_s)) {
                continue;
            }
            ctx.draw_series(std::iter::once(PathElement::new(
                vec![(m.x_s, 0.0), (m.x_s, n as f64)],
                MARKER_COLOR.stroke_width(2),
            )))
            .map_err(err)?;
            let label = EmptyElement::at((m.x_s, n as f64))
                + Text::new(
                    m.label.clone(),
                    (4, 3 + 14 * (i % 4) as i32),
                    text_style(12, &MARKER_COLOR),
                );
            ctx.plotting_area().draw(&label).map_err(err)?;
        }
        Ok(())
    }
}

/// Lane `i` of `n` (lane 0 at the top): its shading on every other lane, its spans as
/// bars in its kind's colour, its name at the left.
fn draw_lane<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    ctx: &mut LaneCtx<'_, DB>,
    lane: &Lane,
    (i, n): (usize, usize),
    t1: f64,
) -> DrawResult {
    let row = (n - 1 - i) as f64;
    if i % 2 == 1 {
        ctx.draw_series(std::iter::once(Rectangle::new(
            [(0.0, row), (t1, row + 1.0)],
            BLACK.mix(0.03).filled(),
        )))
        .map_err(err)?;
    }
    let color = lane.kind.color();
    // A bar at least 0.2 % of the axis wide, so a one-period stall shows.
    let min_w = t1 * 0.002;
    ctx.draw_series(
        lane.spans
            .iter()
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .map(|&(a, b)| {
                let (a, b) = (a.min(b).max(0.0), a.max(b).min(t1));
                Rectangle::new(
                    [(a, row + 0.2), (b.max(a + min_w), row + 0.8)],
                    color.mix(0.75).filled(),
                )
            }),
    )
    .map_err(err)?;
    let (px, py) = ctx.backend_coord(&(0.0, row + 0.5));
    root.draw(&Text::new(
        lane.name.clone(),
        (px - 6, py),
        text_style(12, &BLACK).pos(Pos::new(HPos::Right, VPos::Center)),
    ))
    .map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_timeline_has_one_lane_per_name_and_kind_and_renders_every_name() {
        let spans = vec![
            Span::new(1.0, 3.0, "link_drop"),
            Span {
                kind: SpanKind::Machine,
                ..Span::new(2.0, 2.1, "stall: machine")
            },
            Span::new(10.0, 12.0, "link_drop"),
            Span::new(20.0, 22.0, "sensor_dropout"),
        ];
        let t = Timeline {
            title: "faults and stalls".into(),
            duration_s: 30.0,
            lanes: Timeline::lanes_of(&spans),
            markers: vec![Marker {
                x_s: 21.0,
                label: "A tracking error > 2 deg".into(),
            }],
        };
        let names: Vec<&str> = t.lanes.iter().map(|l| l.name.as_str()).collect();
        assert_eq!(names, ["link_drop", "stall: machine", "sensor_dropout"]);
        assert_eq!(t.lanes[0].spans, [(1.0, 3.0), (10.0, 12.0)]);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.svg");
        write_timeline(&path, &t).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        for n in names.iter().chain(["A tracking error &gt; 2 deg"].iter()) {
            assert!(svg.contains(n), "{n} missing from the timeline");
        }
    }
}
