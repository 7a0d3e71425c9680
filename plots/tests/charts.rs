//! Rendering charts and histograms to SVG and PNG files.
#![allow(clippy::disallowed_methods)] // expected values in std maths: tolerances, not seeded results

use std::path::Path;
use std::process::Command;

use plots::{
    font_status, write_chart, write_chart_sized, write_histogram, Chart, FontStatus, Histogram,
    PlotError, Series, Span,
};

const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";

fn sample_chart() -> Chart {
    let mut c = Chart::new("pitch tracking error", "time [s]", "error [mrad]");
    c.series.push(Series::new(
        "pitch-axis",
        (0..500)
            .map(|i| {
                let t = f64::from(i) * 0.02;
                (t, (t * 3.0).sin())
            })
            .collect(),
    ));
    c.series.push(Series::new(
        "yaw-axis",
        (0..500)
            .map(|i| {
                let t = f64::from(i) * 0.02;
                (t, 0.5 * (t * 2.0).cos())
            })
            .collect(),
    ));
    c.spans.push(Span::new(2.0, 3.5, "encoder-dropout"));
    c.spans.push(Span::new(6.0, 6.5, "bus-off"));
    c.hlines.push((0.9, "tracking-bound".to_owned()));
    c
}

/// Read an SVG and check it is plausibly well-formed and contains `needles`.
fn check_svg(path: &Path, needles: &[&str]) -> String {
    let svg = std::fs::read_to_string(path).expect("svg written");
    assert!(
        svg.trim_start().starts_with("<svg"),
        "not an svg: {svg:.200}"
    );
    assert!(svg.trim_end().ends_with("</svg>"), "svg not closed");
    assert_eq!(
        svg.matches("<text").count(),
        svg.matches("</text>").count(),
        "unbalanced <text>"
    );
    for n in needles {
        assert!(svg.contains(n), "svg lacks {n:?}");
    }
    svg
}

#[test]
fn svg_normal_data_has_names_spans_and_lines() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("chart.svg");
    write_chart(&path, &sample_chart()).unwrap();
    let svg = check_svg(
        &path,
        &[
            "pitch tracking error",
            "pitch-axis",
            "yaw-axis",
            "encoder-dropout",
            "bus-off",
            "tracking-bound",
            "time [s]",
            "error [mrad]",
        ],
    );
    assert!(svg.contains("width=\"900\"") && svg.contains("height=\"400\""));
    assert!(!svg.contains("no data"));
    // Translucent span fill.
    assert!(svg.contains("opacity=\"0.18\""), "span shading missing");
}

#[test]
fn svg_custom_size() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("chart.svg");
    write_chart_sized(&path, &sample_chart(), (1200, 600)).unwrap();
    let svg = check_svg(&path, &["pitch-axis"]);
    assert!(svg.contains("width=\"1200\""));
}

#[test]
fn svg_empty_data_says_no_data() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.svg");
    let mut c = Chart::new("empty run", "t", "v");
    c.series.push(Series::new("nothing-here", vec![]));
    c.spans.push(Span::new(1.0, 2.0, "fault-a"));
    write_chart(&path, &c).unwrap();
    check_svg(&path, &["no data", "nothing-here", "fault-a", "empty run"]);

    // No series at all, no spans.
    let path = dir.path().join("bare.svg");
    write_chart(&path, &Chart::new("bare", "t", "v")).unwrap();
    check_svg(&path, &["no data", "bare"]);
}

#[test]
fn svg_single_point_does_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("one.svg");
    let mut c = Chart::new("one point", "t", "v");
    c.series.push(Series::new("lonely", vec![(3.0, 7.0)]));
    c.spans.push(Span::new(3.0, 3.0, "instant-fault"));
    write_chart(&path, &c).unwrap();
    let svg = check_svg(&path, &["lonely", "instant-fault"]);
    assert!(svg.contains("<circle"), "single point drawn as a marker");

    // Same with x = y = 0 and log y.
    let path = dir.path().join("one_log.svg");
    c.series[0].points = vec![(0.0, 0.0)];
    c.log_y = true;
    write_chart(&path, &c).unwrap();
    check_svg(&path, &["lonely", "no data"]);
}

#[test]
fn svg_nan_values_are_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nan.svg");
    let mut c = Chart::new("nan run", "t", "v");
    c.series.push(Series::new(
        "partly-nan",
        vec![
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, 2.0),
            (f64::INFINITY, 3.0),
        ],
    ));
    c.series.push(Series::new(
        "all-nan",
        vec![(0.0, f64::NAN), (1.0, f64::NAN)],
    ));
    c.spans.push(Span::new(0.5, 1.5, "nan-fault"));
    c.hlines.push((f64::NAN, "nan-line".to_owned()));
    write_chart(&path, &c).unwrap();
    check_svg(
        &path,
        &[
            "partly-nan",
            "all-nan (no data)",
            "nan-fault",
            "4 non-finite",
        ],
    );

    let path = dir.path().join("allnan.svg");
    c.series.remove(0);
    write_chart(&path, &c).unwrap();
    check_svg(&path, &["no data", "all-nan"]);
}

#[test]
fn svg_log_y_with_zeros_clamps_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.svg");
    let mut c = Chart::new("latency", "t", "latency [us]");
    c.log_y = true;
    c.series.push(Series::new(
        "loop-latency",
        vec![
            (0.0, 0.0),
            (1.0, 10.0),
            (2.0, 1000.0),
            (3.0, -5.0),
            (4.0, 50.0),
        ],
    ));
    c.spans.push(Span::new(1.5, 2.5, "cpu-hog"));
    c.hlines.push((0.0, "zero-line".to_owned()));
    c.hlines.push((500.0, "deadline".to_owned()));
    write_chart(&path, &c).unwrap();
    let svg = check_svg(
        &path,
        &["loop-latency", "cpu-hog", "deadline", "clamped to 10"],
    );
    assert!(
        !svg.contains("zero-line"),
        "line at 0 cannot be on a log axis"
    );
}

#[test]
fn svg_extreme_values_do_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("extreme.svg");
    let mut c = Chart::new("extreme", "t", "v");
    c.series.push(Series::new(
        "huge",
        vec![(0.0, f64::MAX), (1.0, -f64::MAX), (1e-300, 1e-300)],
    ));
    c.series.push(Series::new(
        "tiny-range",
        vec![(1e9, 1.0), (1e9 + 1e-7, 1.0)],
    ));
    write_chart(&path, &c).unwrap();
    check_svg(&path, &["huge", "tiny-range"]);
}

#[test]
fn histogram_svg_variants() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = Histogram {
        title: "loop jitter".to_owned(),
        x_label: "jitter [us]".to_owned(),
        buckets: (0..20)
            .map(|i| {
                let lo = f64::from(i) * 5.0;
                (lo, lo + 5.0, (1000 >> (i / 2)) as u64)
            })
            .collect(),
        log_y: false,
    };
    let path = dir.path().join("hist.svg");
    write_histogram(&path, &h).unwrap();
    let svg = check_svg(&path, &["loop jitter", "jitter [us]", "count"]);
    assert!(!svg.contains("no data"));

    h.log_y = true;
    h.buckets[3].2 = 0;
    let path = dir.path().join("hist_log.svg");
    write_histogram(&path, &h).unwrap();
    check_svg(&path, &["loop jitter"]);

    h.buckets = vec![(1.0, 1.0, 5)];
    let path = dir.path().join("hist_one.svg");
    write_histogram(&path, &h).unwrap();
    check_svg(&path, &["loop jitter"]);

    h.buckets.clear();
    let path = dir.path().join("hist_empty.svg");
    write_histogram(&path, &h).unwrap();
    check_svg(&path, &["no data"]);
}

#[test]
fn unsupported_extension_and_bad_dir_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("chart.jpg");
    let e = write_chart(&path, &sample_chart()).unwrap_err();
    assert!(matches!(e, PlotError::UnsupportedFormat { .. }), "{e}");
    assert!(e.to_string().contains("chart.jpg"), "{e}");

    let path = dir.path().join("missing-dir").join("chart.svg");
    let e = write_chart(&path, &sample_chart()).unwrap_err();
    assert!(matches!(e, PlotError::Io { .. }), "{e}");
    assert_eq!(e.path(), path);
    assert!(e.to_string().contains("missing-dir"), "{e}");
}

/// PNG needs a font. Without one this fails loudly, unless PLOTS_NO_FONT_OK=1,
/// in which case the clear error is checked instead.
#[test]
fn png_has_signature_or_clear_font_error() {
    let dir = tempfile::tempdir().unwrap();
    let chart_path = dir.path().join("chart.png");
    let hist_path = dir.path().join("hist.png");
    let hist = Histogram {
        title: "h".to_owned(),
        x_label: "x".to_owned(),
        buckets: vec![(0.0, 1.0, 3), (1.0, 2.0, 5)],
        log_y: true,
    };
    match font_status() {
        FontStatus::Loaded(font) => {
            write_chart(&chart_path, &sample_chart()).unwrap();
            write_histogram(&hist_path, &hist).unwrap();
            for p in [&chart_path, &hist_path] {
                let bytes = std::fs::read(p).unwrap();
                assert!(
                    bytes.starts_with(PNG_SIGNATURE),
                    "{} is not a PNG (font {})",
                    p.display(),
                    font.display()
                );
                assert!(bytes.len() > 1000, "suspiciously small PNG");
            }
        }
        FontStatus::Missing(tried) => {
            let e = write_chart(&chart_path, &sample_chart()).unwrap_err();
            assert!(matches!(e, PlotError::FontNotFound { .. }), "{e}");
            assert!(e.to_string().contains("chart.png"), "{e}");
            if let Some(first) = tried.first() {
                assert!(e.to_string().contains(&first.display().to_string()), "{e}");
            }
            assert!(
                std::env::var("PLOTS_NO_FONT_OK").as_deref() == Ok("1"),
                "no font found for PNG rendering (tried: {tried:?}); install DejaVu \
                 (fonts-dejavu-core), set PLOTS_FONT=/path/to/font.ttf, or set \
                 PLOTS_NO_FONT_OK=1 to accept SVG-only output. Error was: {e}"
            );
        }
    }
}

/// Child half of `svg_without_font_still_written`: only does work when asked to.
#[test]
fn no_font_child() {
    let Ok(dir) = std::env::var("PLOTS_TEST_CHILD_DIR") else {
        return;
    };
    assert!(
        !font_status().is_loaded(),
        "child must run with PLOTS_FONT=none"
    );
    let dir = Path::new(&dir);
    write_chart(&dir.join("nofont.svg"), &sample_chart()).unwrap();
    let e = write_chart(&dir.join("nofont.png"), &sample_chart()).unwrap_err();
    assert!(matches!(e, PlotError::FontNotFound { .. }), "{e}");
    assert!(e.to_string().contains("nofont.png"), "{e}");
    let h = Histogram {
        title: "nofont-hist".to_owned(),
        x_label: "x".to_owned(),
        buckets: vec![(0.0, 1.0, 3)],
        log_y: false,
    };
    write_histogram(&dir.join("nofont_hist.svg"), &h).unwrap();
}

/// Without any font (fonts are found once per process, so a child process runs
/// with PLOTS_FONT=none), SVG is still written and PNG fails with a clear error.
#[test]
fn svg_without_font_still_written() {
    let dir = tempfile::tempdir().unwrap();
    // Output captured so the child's own test summary does not mix with ours.
    let out = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "no_font_child",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("PLOTS_FONT", "none")
        .env("PLOTS_TEST_CHILD_DIR", dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "child test failed: {}\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("1 passed"),
        "child test did not run"
    );
    check_svg(
        &dir.path().join("nofont.svg"),
        &[
            "pitch-axis",
            "yaw-axis",
            "encoder-dropout",
            "tracking-bound",
        ],
    );
    check_svg(&dir.path().join("nofont_hist.svg"), &["nofont-hist"]);
    assert!(!dir.path().join("nofont.png").exists());
}

#[test]
fn svg_text_is_xml_escaped() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("esc.svg");
    let mut c = Chart::new("a <b> & c", "t", "v");
    c.series
        .push(Series::new("x<y>&z", vec![(0.0, 1.0), (1.0, 2.0)]));
    c.spans.push(Span::new(0.2, 0.4, "<fault&>"));
    write_chart(&path, &c).unwrap();
    let svg = check_svg(
        &path,
        &[
            "a &lt;b&gt; &amp; c",
            "x&lt;y&gt;&amp;z",
            "&lt;fault&amp;&gt;",
        ],
    );
    assert!(!svg.contains("x<y>") && !svg.contains("<fault"));
}
