//! Run-time font discovery and a text-metrics fallback for the SVG backend.
//!
//! plotters is built with its pure-Rust `ab_glyph` font backend, which only knows
//! fonts registered at run time. [`font_status`] looks for a TrueType file once per
//! process (the `PLOTS_FONT` environment variable first, then well-known system
//! paths) and registers it as the `sans-serif`, `serif` and `monospace` families.
//!
//! An SVG does not need glyphs (the viewer renders `<text>`), only an estimate of
//! text size for layout, so [`TextFallback`] answers size queries itself when no font
//! was found. PNG rendering needs real glyphs and fails with
//! [`PlotError::FontNotFound`](crate::PlotError::FontNotFound) instead.

use std::path::PathBuf;
use std::sync::OnceLock;

use plotters::prelude::DrawingBackend;
use plotters::style::{register_font, FontStyle};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind,
};

/// Environment variable naming a TrueType/OpenType font file to use before the
/// built-in search paths. The value `none` disables fonts altogether (SVG only),
/// which is how the no-font fallback is tested.
pub const FONT_ENV: &str = "PLOTS_FONT";

/// Font files tried, in order, after [`FONT_ENV`].
pub const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
    "/usr/share/fonts/noto/NotoSans-Regular.ttf",
    "/usr/share/fonts/truetype/noto/NotoSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "C:\\Windows\\Fonts\\arial.ttf",
];

/// Outcome of the one-time font search.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FontStatus {
    /// This font file was loaded and registered.
    Loaded(PathBuf),
    /// No usable font was found; these paths were tried, in order.
    Missing(Vec<PathBuf>),
}

impl FontStatus {
    /// `true` when a font was registered and glyphs can be rasterised.
    pub fn is_loaded(&self) -> bool {
        matches!(self, Self::Loaded(_))
    }
}

/// Search for a font (once per process) and register it with plotters.
///
/// The font bytes are leaked deliberately: plotters' registry needs `&'static`
/// data, and this happens at most once per process.
pub fn font_status() -> &'static FontStatus {
    static STATUS: OnceLock<FontStatus> = OnceLock::new();
    STATUS.get_or_init(load_font)
}

fn candidate_paths() -> Vec<PathBuf> {
    let mut paths = Vec::new();
    match std::env::var_os(FONT_ENV) {
        Some(p) if p == "none" => return paths,
        Some(p) if !p.is_empty() => paths.push(PathBuf::from(p)),
        _ => {}
    }
    paths.extend(FONT_CANDIDATES.iter().map(PathBuf::from));
    paths
}

fn load_font() -> FontStatus {
    let tried = candidate_paths();
    for path in &tried {
        let Ok(bytes) = std::fs::read(path) else {
            continue;
        };
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        if register_font("sans-serif", FontStyle::Normal, bytes).is_err() {
            // Not a parseable font: try the next candidate.
            continue;
        }
        for family in ["serif", "monospace"] {
            // Same bytes parsed fine just above, so this cannot fail in practice.
            let _ = register_font(family, FontStyle::Normal, bytes);
        }
        return FontStatus::Loaded(path.clone());
    }
    FontStatus::Missing(tried)
}

/// Rough text extent when no font metrics are available: about 0.6 em per
/// character, one em high. plotters' nominal size is 1.24x the em size.
fn estimate_text_size(text: &str, size: f64) -> (u32, u32) {
    let em = size / 1.24;
    let chars = text.chars().count() as f64;
    ((em * 0.6 * chars).ceil() as u32, em.ceil() as u32)
}

/// A [`DrawingBackend`] wrapper that estimates text extents itself when no font
/// is registered, so text-drawing backends that need no glyphs (SVG) keep working.
#[derive(Debug)]
pub(crate) struct TextFallback<B> {
    inner: B,
    font_metrics: bool,
}

impl<B: DrawingBackend> TextFallback<B> {
    /// Wrap `inner`; `font_metrics` says whether a registered font can be asked.
    pub(crate) fn new(inner: B, font_metrics: bool) -> Self {
        Self {
            inner,
            font_metrics,
        }
    }
}

type BackendResult<E> = Result<(), DrawingErrorKind<E>>;

impl<B: DrawingBackend> DrawingBackend for TextFallback<B> {
    type ErrorType = B::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }

    fn ensure_prepared(&mut self) -> BackendResult<Self::ErrorType> {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> BackendResult<Self::ErrorType> {
        self.inner.present()
    }

    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> BackendResult<Self::ErrorType> {
        self.inner.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> BackendResult<Self::ErrorType> {
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> BackendResult<Self::ErrorType> {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> BackendResult<Self::ErrorType> {
        self.inner.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> BackendResult<Self::ErrorType> {
        self.inner.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> BackendResult<Self::ErrorType> {
        self.inner.fill_polygon(vert, style)
    }

    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> BackendResult<Self::ErrorType> {
        self.inner.draw_text(text, style, pos)
    }

    fn estimate_text_size<S: BackendTextStyle>(
        &self,
        text: &str,
        style: &S,
    ) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
        if self.font_metrics {
            self.inner.estimate_text_size(text, style)
        } else {
            Ok(estimate_text_size(text, style.size()))
        }
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        (iw, ih): (u32, u32),
        src: &[u8],
    ) -> BackendResult<Self::ErrorType> {
        self.inner.blit_bitmap(pos, (iw, ih), src)
    }
}

/// Text width in pixels for our own layout (legend box), with or without a font.
pub(crate) fn text_width<DB: DrawingBackend>(
    area: &plotters::drawing::DrawingArea<DB, plotters::coord::Shift>,
    text: &str,
    style: &plotters::style::TextStyle<'_>,
) -> u32 {
    area.estimate_text_size(text, style)
        .map(|(w, _)| w)
        .unwrap_or_else(|_| estimate_text_size(text, style.font.get_size()).0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimate_grows_with_text() {
        let (w1, h1) = estimate_text_size("ab", 12.0);
        let (w2, h2) = estimate_text_size("abcd", 12.0);
        assert!(w2 > w1);
        assert_eq!(h1, h2);
        assert_eq!(estimate_text_size("", 12.0).0, 0);
    }

    #[test]
    fn candidates_are_listed_when_missing() {
        // Whatever the machine has, the candidate list is never empty and the
        // status reports either the loaded file or every path tried.
        match font_status() {
            FontStatus::Loaded(p) => assert!(p.exists()),
            FontStatus::Missing(tried) => {
                let disabled = std::env::var_os(FONT_ENV).is_some_and(|v| v == "none");
                assert!(disabled || tried.len() >= FONT_CANDIDATES.len());
            }
        }
    }
}
