//! The summary page as HTML and Markdown.

use plots::{write_html, write_markdown, Block, Page, PlotError};

fn page(verdict: &str) -> Page {
    Page {
        title: "Soak <run> #42".to_owned(),
        verdict: verdict.to_owned(),
        blocks: vec![
            Block::Heading("Tracking & limits".to_owned()),
            Block::Text("Max error was 0.8 mrad; see <below>.".to_owned()),
            Block::Table {
                header: vec!["axis".to_owned(), "max | err".to_owned(), "note".to_owned()],
                rows: vec![
                    vec![
                        "<script>alert(1)</script>".to_owned(),
                        "a|b".to_owned(),
                        "x\"y'z".to_owned(),
                    ],
                    vec!["short-row".to_owned()],
                ],
            },
            Block::Image {
                path: "plots/pitch error.svg".to_owned(),
                caption: "Pitch \"error\" <fig>".to_owned(),
            },
            Block::Pre("cmd --flag <x> && echo ```done```".to_owned()),
        ],
    }
}

#[test]
fn html_is_escaped_and_self_contained() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("summary.html");
    write_html(&path, &page("fail")).unwrap();
    let html = std::fs::read_to_string(&path).unwrap();

    assert!(html.starts_with("<!DOCTYPE html>"));
    // The only <script> text is escaped; no scripts, no network references.
    assert!(!html.to_lowercase().contains("<script"), "{html}");
    assert!(html.contains("&lt;script&gt;alert(1)&lt;/script&gt;"));
    assert!(!html.contains("http://") && !html.contains("https://"));
    assert!(!html.contains("onerror") && !html.contains("javascript:"));
    // Title, attribute and text escaping.
    assert!(html.contains("<title>Soak &lt;run&gt; #42</title>"));
    assert!(html.contains("Tracking &amp; limits"));
    assert!(html.contains("x&quot;y&#39;z"));
    assert!(html.contains("alt=\"Pitch &quot;error&quot; &lt;fig&gt;\""));
    assert!(html.contains("cmd --flag &lt;x&gt; &amp;&amp;"));
    // Relative, URL-encoded image.
    assert!(html.contains("<img src=\"plots/pitch%20error.svg\""));
    // Verdict banner.
    assert!(html.contains("class=\"verdict fail\""));
    assert!(html.contains("Verdict: FAIL"));
    assert!(html.contains(".verdict.fail{background:#c62828}"));
    // Padded short row: 3 cells in each row.
    let short = html.split("short-row").nth(1).unwrap();
    let row_end = short.find("</tr>").unwrap();
    assert_eq!(short[..row_end].matches("<td>").count(), 2);
}

#[test]
fn html_pass_banner() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("summary.html");
    write_html(&path, &page("pass")).unwrap();
    let html = std::fs::read_to_string(&path).unwrap();
    assert!(html.contains("class=\"verdict pass\""));
    assert!(html.contains("Verdict: PASS"));
}

#[test]
fn markdown_tables_escape_pipes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("summary.md");
    write_markdown(&path, &page("pass")).unwrap();
    let md = std::fs::read_to_string(&path).unwrap();

    assert!(md.starts_with("# Soak \\<run\\> \\#42\n"), "{md}");
    assert!(md.contains("**Verdict: PASS**"));
    assert!(
        md.contains("| axis | max \\| err | note |\n| --- | --- | --- |\n"),
        "{md}"
    );
    assert!(
        md.contains("| \\<script\\>alert(1)\\</script\\> | a\\|b | x\"y'z |"),
        "{md}"
    );
    assert!(md.contains("| short-row |  |  |"), "{md}");
    // Every table line has the same number of unescaped pipes.
    let table: Vec<&str> = md.lines().filter(|l| l.starts_with('|')).collect();
    assert_eq!(table.len(), 4);
    let pipes = |l: &str| l.matches('|').count() - l.matches("\\|").count();
    let counts: Vec<usize> = table.iter().map(|l| pipes(l)).collect();
    assert!(counts.iter().all(|&c| c == 4), "{counts:?}\n{md}");
    // Image and fenced block.
    assert!(
        md.contains("![Pitch \"error\" \\<fig\\>](plots/pitch%20error.svg)"),
        "{md}"
    );
    assert!(
        md.contains("````text\ncmd --flag <x> && echo ```done```\n````"),
        "{md}"
    );
}

#[test]
fn absolute_or_remote_images_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    for img in ["/tmp/a.png", "https://example.invalid/a.png"] {
        let p = Page {
            title: "t".to_owned(),
            verdict: "pass".to_owned(),
            blocks: vec![Block::Image {
                path: img.to_owned(),
                caption: String::new(),
            }],
        };
        for (name, res) in [
            ("p.html", write_html(&dir.path().join("p.html"), &p)),
            ("p.md", write_markdown(&dir.path().join("p.md"), &p)),
        ] {
            let e = res.unwrap_err();
            assert!(matches!(e, PlotError::InvalidImagePath { .. }), "{e}");
            assert!(e.to_string().contains(name), "{e}");
        }
    }
}

#[test]
fn write_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no-such-dir").join("summary.html");
    let e = write_html(&path, &page("pass")).unwrap_err();
    assert!(matches!(e, PlotError::Io { .. }));
    assert!(e.to_string().contains("summary.html"), "{e}");
}
