//! The crate's error type.

use std::path::{Path, PathBuf};

/// Why a plot or page could not be written. Every variant names the output file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// Creating or writing the output file failed.
    #[error("cannot write {}: {source}", .path.display())]
    Io {
        /// The file being written.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The output extension is neither `.svg` nor `.png`.
    #[error(
        "cannot write {}: unsupported file extension (expected .svg or .png)",
        .path.display()
    )]
    UnsupportedFormat {
        /// The file that was asked for.
        path: PathBuf,
    },
    /// PNG output needs a font to rasterise text and none could be loaded.
    #[error(
        "cannot write {}: PNG output needs a TrueType font and none was found \
         (tried: {}); set PLOTS_FONT to a .ttf file or write .svg instead",
        .path.display(),
        join_paths(.tried)
    )]
    FontNotFound {
        /// The file being written.
        path: PathBuf,
        /// The font files that were tried, in order.
        tried: Vec<PathBuf>,
    },
    /// plotters reported an error while drawing or encoding.
    #[error("cannot render {}: {message}", .path.display())]
    Render {
        /// The file being written.
        path: PathBuf,
        /// plotters' description of the failure.
        message: String,
    },
    /// A page image is not a relative path (it would not be self-contained, or
    /// would reach the network).
    #[error(
        "cannot write {}: image path {image:?} must be relative to the page \
         (no absolute paths, no URLs)",
        .path.display()
    )]
    InvalidImagePath {
        /// The page being written.
        path: PathBuf,
        /// The offending image path.
        image: String,
    },
}

impl PlotError {
    /// The file that was being written when the error happened.
    pub fn path(&self) -> &Path {
        match self {
            Self::Io { path, .. }
            | Self::UnsupportedFormat { path }
            | Self::FontNotFound { path, .. }
            | Self::Render { path, .. }
            | Self::InvalidImagePath { path, .. } => path,
        }
    }

    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_owned(),
            source,
        }
    }
}

fn join_paths(paths: &[PathBuf]) -> String {
    if paths.is_empty() {
        return "nothing, fonts disabled by PLOTS_FONT=none".to_owned();
    }
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}
