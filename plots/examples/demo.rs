//! Writes demo charts, a histogram and a summary page into a directory
//! (default `target/plots-demo`), for looking at the output by eye.
#![allow(clippy::disallowed_methods)] // expected values in std maths: tolerances, not seeded results

use std::path::PathBuf;

use plots::{
    write_chart, write_histogram, write_html, write_markdown, Block, Chart, Decimator, Histogram,
    Page, Series, Span,
};

fn main() -> Result<(), plots::PlotError> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "target/plots-demo".to_owned()),
    );
    std::fs::create_dir_all(&dir).map_err(|e| plots::PlotError::Io {
        path: dir.clone(),
        source: e,
    })?;

    let mut pitch = Decimator::new(0.0, 60.0, 600);
    let mut yaw = Decimator::new(0.0, 60.0, 600);
    for i in 0..600_000u32 {
        let t = f64::from(i) * 1e-4;
        let fault = if (20.0..25.0).contains(&t) { 0.6 } else { 0.0 };
        pitch.push(t, 0.3 * (t * 0.7).sin() + fault + 0.05 * (t * 900.0).sin());
        yaw.push(t, 0.2 * (t * 0.3).cos() - 0.03 * (t * 1300.0).sin());
    }
    let mut chart = Chart::new("Tracking error", "time [s]", "error [mrad]");
    chart.series.push(Series::new("pitch", pitch.points()));
    chart.series.push(Series::new("yaw", yaw.points()));
    chart.spans.push(Span::new(20.0, 25.0, "encoder dropout"));
    chart.spans.push(Span::new(40.0, 41.0, "CAN bus-off"));
    chart.hlines.push((0.8, "bound 0.8 mrad".to_owned()));
    chart.hlines.push((-0.8, "bound -0.8 mrad".to_owned()));

    let mut log = Chart::new("Loop latency", "time [s]", "latency [us]");
    log.log_y = true;
    log.series.push(Series::new(
        "latency",
        (0..600)
            .map(|i| {
                let t = f64::from(i) * 0.1;
                (
                    t,
                    if i % 50 == 0 {
                        0.0
                    } else {
                        50.0 + 40.0 * (t * 3.0).sin().abs() * t
                    },
                )
            })
            .collect(),
    ));
    log.hlines.push((1000.0, "deadline".to_owned()));

    let hist = Histogram {
        title: "Loop jitter".to_owned(),
        x_label: "jitter [us]".to_owned(),
        buckets: (0..30)
            .map(|i| {
                let lo = f64::from(i) * 2.0;
                (lo, lo + 2.0, 100_000u64 >> (i / 2))
            })
            .collect(),
        log_y: true,
    };

    for ext in ["svg", "png"] {
        write_chart(&dir.join(format!("tracking.{ext}")), &chart)?;
        write_chart(&dir.join(format!("latency.{ext}")), &log)?;
        write_chart(
            &dir.join(format!("empty.{ext}")),
            &Chart::new("Empty", "t", "v"),
        )?;
        write_histogram(&dir.join(format!("jitter.{ext}")), &hist)?;
    }

    let page = Page {
        title: "Soak run demo".to_owned(),
        verdict: "fail".to_owned(),
        blocks: vec![
            Block::Heading("Summary".to_owned()),
            Block::Text("Pitch exceeded its bound during the encoder dropout.".to_owned()),
            Block::Table {
                header: vec!["axis".into(), "max error [mrad]".into(), "verdict".into()],
                rows: vec![
                    vec!["pitch".into(), "0.95".into(), "fail".into()],
                    vec!["yaw".into(), "0.23".into(), "pass".into()],
                ],
            },
            Block::Image {
                path: "tracking.svg".to_owned(),
                caption: "Tracking error with injected faults".to_owned(),
            },
            Block::Image {
                path: "jitter.png".to_owned(),
                caption: "Loop jitter".to_owned(),
            },
            Block::Pre("gimbal-hil soak --hours 1".to_owned()),
        ],
    };
    write_html(&dir.join("summary.html"), &page)?;
    write_markdown(&dir.join("summary.md"), &page)?;
    println!("wrote {}", dir.display());
    Ok(())
}
