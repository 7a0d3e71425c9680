//! The run's summary page, as self-contained HTML or GitHub-flavoured Markdown.

use std::fmt::Write as _;
use std::path::Path;

use crate::PlotError;

/// A summary page: a title, a verdict banner and content blocks.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Page {
    /// Page title (HTML `<title>` and top heading).
    pub title: String,
    /// The run's verdict, `"pass"` or `"fail"` (anything else is shown neutral).
    pub verdict: String,
    /// The content, in order.
    pub blocks: Vec<Block>,
}

/// One piece of page content.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Block {
    /// A section heading.
    Heading(String),
    /// A paragraph of plain text (escaped, not interpreted as markup).
    Text(String),
    /// A table; rows shorter than the header are padded with empty cells.
    Table {
        /// Column titles.
        header: Vec<String>,
        /// Rows of cells.
        rows: Vec<Vec<String>>,
    },
    /// An image file (e.g. a chart written by [`write_chart`](crate::write_chart)).
    Image {
        /// Path relative to the page (absolute paths and URLs are rejected).
        path: String,
        /// Caption below the image, also its alt text.
        caption: String,
    },
    /// Preformatted text (logs, command lines), shown verbatim.
    Pre(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    Pass,
    Fail,
    Other,
}

fn verdict_of(s: &str) -> Verdict {
    match s.trim().to_ascii_lowercase().as_str() {
        "pass" | "passed" | "ok" => Verdict::Pass,
        "fail" | "failed" => Verdict::Fail,
        _ => Verdict::Other,
    }
}

/// Text shown in the banner: the verdict upper-cased, or "UNKNOWN" when empty.
fn verdict_text(s: &str) -> String {
    let t = s.trim();
    if t.is_empty() {
        "UNKNOWN".to_owned()
    } else {
        t.to_uppercase()
    }
}

/// Escape text for HTML element content and (double- or single-quoted) attributes.
pub(crate) fn escape_html(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// Reject image paths that are not relative to the page.
fn check_image_path(page_path: &Path, image: &str) -> Result<(), PlotError> {
    let bad = image.is_empty()
        || image.starts_with('/')
        || image.starts_with('\\')
        || image.contains(':')
        || Path::new(image).is_absolute();
    if bad {
        Err(PlotError::InvalidImagePath {
            path: page_path.to_owned(),
            image: image.to_owned(),
        })
    } else {
        Ok(())
    }
}

/// Percent-encode a relative path for use as a URL (keeps `/`, `.` and other
/// unreserved characters; backslashes become `/`).
fn encode_url_path(path: &str) -> String {
    let mut out = String::with_capacity(path.len());
    for b in path.bytes() {
        match b {
            b'\\' => out.push('/'),
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'.' | b'_' | b'~' | b'/' => {
                out.push(char::from(b));
            }
            _ => {
                let _ = write!(out, "%{b:02X}");
            }
        }
    }
    out
}

fn padded(row: &[String], width: usize) -> impl Iterator<Item = &str> {
    row.iter()
        .map(String::as_str)
        .chain(std::iter::repeat(""))
        .take(width.max(row.len()))
}

fn table_width(header: &[String], rows: &[Vec<String>]) -> usize {
    rows.iter()
        .map(Vec::len)
        .chain(std::iter::once(header.len()))
        .max()
        .unwrap_or(0)
}

const CSS: &str = "\
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:2em auto;max-width:1000px;padding:0 1em;color:#222}
.verdict{padding:.8em 1.2em;border-radius:6px;font-size:1.6em;font-weight:bold;color:#fff;margin:1em 0}
.verdict.pass{background:#1e8e3e}.verdict.fail{background:#c62828}.verdict.other{background:#757575}
table{border-collapse:collapse;margin:1em 0}
th,td{border:1px solid #bbb;padding:.3em .7em;text-align:left;vertical-align:top}
th{background:#eee}tr:nth-child(even) td{background:#fafafa}
figure{margin:1em 0}img{max-width:100%;border:1px solid #ddd}figcaption{color:#555;font-size:.9em}
pre{background:#f4f4f4;padding:.8em;overflow-x:auto;border-radius:4px}
";

/// Render `page` as a self-contained HTML document (inline CSS, no JavaScript,
/// no network; images referenced by relative `<img src>`).
fn render_html(path: &Path, page: &Page) -> Result<String, PlotError> {
    let mut h = String::new();
    let title = escape_html(&page.title);
    let class = match verdict_of(&page.verdict) {
        Verdict::Pass => "pass",
        Verdict::Fail => "fail",
        Verdict::Other => "other",
    };
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    h.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n");
    let _ = writeln!(h, "<title>{title}</title>");
    let _ = writeln!(h, "<style>\n{CSS}</style>\n</head>\n<body>");
    let _ = writeln!(h, "<h1>{title}</h1>");
    let _ = writeln!(
        h,
        "<div class=\"verdict {class}\" role=\"status\">Verdict: {}</div>",
        escape_html(&verdict_text(&page.verdict))
    );
    for block in &page.blocks {
        match block {
            Block::Heading(s) => {
                let _ = writeln!(h, "<h2>{}</h2>", escape_html(s));
            }
            Block::Text(s) => {
                let _ = writeln!(h, "<p>{}</p>", escape_html(s).replace('\n', "<br>\n"));
            }
            Block::Table { header, rows } => {
                let width = table_width(header, rows);
                h.push_str("<table>\n");
                if !header.is_empty() {
                    h.push_str("<thead><tr>");
                    for cell in padded(header, width) {
                        let _ = write!(h, "<th>{}</th>", escape_html(cell));
                    }
                    h.push_str("</tr></thead>\n");
                }
                h.push_str("<tbody>\n");
                for row in rows {
                    h.push_str("<tr>");
                    for cell in padded(row, width) {
                        let _ = write!(h, "<td>{}</td>", escape_html(cell).replace('\n', "<br>"));
                    }
                    h.push_str("</tr>\n");
                }
                h.push_str("</tbody>\n</table>\n");
            }
            Block::Image { path: img, caption } => {
                check_image_path(path, img)?;
                let caption = escape_html(caption);
                let _ = writeln!(
                    h,
                    "<figure><img src=\"{}\" alt=\"{caption}\"><figcaption>{caption}</figcaption></figure>",
                    escape_html(&encode_url_path(img))
                );
            }
            Block::Pre(s) => {
                let _ = writeln!(h, "<pre>{}</pre>", escape_html(s));
            }
        }
    }
    h.push_str("</body>\n</html>\n");
    Ok(h)
}

/// Write `page` to `path` as a self-contained HTML document: inline CSS, no
/// JavaScript, no network access, images by relative `<img src>`, every string
/// escaped. The verdict is a coloured banner (green pass, red fail).
pub fn write_html(path: &Path, page: &Page) -> Result<(), PlotError> {
    let html = render_html(path, page)?;
    std::fs::write(path, html).map_err(|e| PlotError::io(path, e))
}

/// Escape inline Markdown so text shows literally (including `|` for tables).
pub(crate) fn escape_markdown(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '\\' | '`' | '*' | '_' | '[' | ']' | '<' | '>' | '|' | '#' | '~' => {
                out.push('\\');
                out.push(c);
            }
            '&' => out.push_str("&amp;"),
            c => out.push(c),
        }
    }
    out
}

/// A table cell: escaped, on one line (newlines become `<br>`), never empty-looking.
fn markdown_cell(s: &str) -> String {
    let lines: Vec<String> = s.lines().map(|l| escape_markdown(l.trim())).collect();
    lines.join("<br>")
}

/// A fence longer than any backtick run in `s`.
fn fence_for(s: &str) -> String {
    let mut longest = 0;
    let mut run = 0;
    for c in s.chars() {
        if c == '`' {
            run += 1;
            longest = longest.max(run);
        } else {
            run = 0;
        }
    }
    "`".repeat((longest + 1).max(3))
}

fn render_markdown(path: &Path, page: &Page) -> Result<String, PlotError> {
    let mut m = String::new();
    let _ = writeln!(m, "# {}\n", escape_markdown(&page.title));
    let mark = match verdict_of(&page.verdict) {
        Verdict::Pass => "✅",
        Verdict::Fail => "❌",
        Verdict::Other => "❔",
    };
    let _ = writeln!(
        m,
        "> {mark} **Verdict: {}**\n",
        escape_markdown(&verdict_text(&page.verdict))
    );
    for block in &page.blocks {
        match block {
            Block::Heading(s) => {
                let _ = writeln!(m, "## {}\n", escape_markdown(s));
            }
            Block::Text(s) => {
                // Keep line breaks as hard breaks; escape everything else.
                let lines: Vec<String> = s.lines().map(escape_markdown).collect();
                let _ = writeln!(m, "{}\n", lines.join("  \n"));
            }
            Block::Table { header, rows } => {
                let width = table_width(header, rows);
                if width == 0 {
                    continue;
                }
                let row_line = |cells: &[String]| {
                    let cells: Vec<String> = padded(cells, width).map(markdown_cell).collect();
                    format!("| {} |", cells.join(" | "))
                };
                let _ = writeln!(m, "{}", row_line(header));
                let _ = writeln!(m, "|{}", " --- |".repeat(width));
                for row in rows {
                    let _ = writeln!(m, "{}", row_line(row));
                }
                m.push('\n');
            }
            Block::Image { path: img, caption } => {
                check_image_path(path, img)?;
                let caption = escape_markdown(caption);
                let _ = writeln!(m, "![{caption}]({})\n", encode_url_path(img));
                if !caption.is_empty() {
                    let _ = writeln!(m, "*{caption}*\n");
                }
            }
            Block::Pre(s) => {
                let fence = fence_for(s);
                let body = s.strip_suffix('\n').unwrap_or(s);
                let _ = writeln!(m, "{fence}text\n{body}\n{fence}\n");
            }
        }
    }
    Ok(m)
}

/// Write `page` to `path` as GitHub-flavoured Markdown: the verdict as a bold
/// quote line, tables as pipe tables (`|` in cells escaped), images relative.
pub fn write_markdown(path: &Path, page: &Page) -> Result<(), PlotError> {
    let md = render_markdown(path, page)?;
    std::fs::write(path, md).map_err(|e| PlotError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn html_escape_all_specials() {
        assert_eq!(
            escape_html(r#"<a href="x" t='y'>&</a>"#),
            "&lt;a href=&quot;x&quot; t=&#39;y&#39;&gt;&amp;&lt;/a&gt;"
        );
    }

    #[test]
    fn markdown_escape_pipe_and_specials() {
        assert_eq!(escape_markdown("a|b"), r"a\|b");
        assert_eq!(escape_markdown("*x*_y_"), r"\*x\*\_y\_");
        assert_eq!(markdown_cell("one\ntwo|"), r"one<br>two\|");
    }

    #[test]
    fn url_encoding() {
        assert_eq!(encode_url_path("plots/a b#1.svg"), "plots/a%20b%231.svg");
        assert_eq!(encode_url_path("x\\y.png"), "x/y.png");
    }

    #[test]
    fn fences_outgrow_backticks() {
        assert_eq!(fence_for("plain"), "```");
        assert_eq!(fence_for("a ```` b"), "`````");
    }

    #[test]
    fn image_paths_must_be_relative() {
        let p = Path::new("page.html");
        assert!(check_image_path(p, "plots/a.svg").is_ok());
        for bad in [
            "/etc/a.png",
            "http://x/a.png",
            "C:\\a.png",
            "//host/a.png",
            "",
        ] {
            assert!(check_image_path(p, bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn verdicts() {
        assert_eq!(verdict_of(" PASS "), Verdict::Pass);
        assert_eq!(verdict_of("fail"), Verdict::Fail);
        assert_eq!(verdict_of("?"), Verdict::Other);
        assert_eq!(verdict_text(""), "UNKNOWN");
    }
}
