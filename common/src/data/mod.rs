//! Readers for real aerial datasets, for users who have them: DOTA labelTxt and xView GeoJSON.
//!
//! Both produce [`Scene`]s at the source resolution; [`crate::scene::GriddedScene::new`] then
//! resizes them to the model resolution and turns boxes into cell labels, and [`tile`] cuts
//! large images into several scenes first. Bad input — a malformed line, an unknown category,
//! a missing or corrupt image — is a [`DataError`] naming the file (and line), never a panic.
//!
//! # Layout
//! - `dota`: `images/` + `labelTxt/` (or `labels/`) directories.
//! - `xview`: one GeoJSON of `bounds_imcoords` boxes + an image directory.
//! - `tiling`: windows of a large scene.
//! - `decoded`: a DOTA or xView directory decoded once (in parallel, cached on disk) into gridded
//!   scenes, and its train/val/test images.

mod decoded;
mod dota;
mod tiling;
mod xview;

use std::path::{Path, PathBuf};

pub use decoded::{
    CACHE_DIR_ENV, DecodedData, DecodedImage, Gridding, RealData, decode, default_cache_dir, log_progress, source_image,
};
pub use dota::{DotaDir, load_dota_dir, parse_dota_labels};
pub use tiling::tile;
pub use xview::parse_xview;

/// Why a dataset could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DataError {
    /// A file or directory could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A line or record is malformed.
    #[error("{path}:{line}: {msg}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line (DOTA) or feature number (xView).
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// A label names a category the format does not define.
    #[error("{path}:{line}: unknown category {name:?} (known: {known})")]
    UnknownCategory {
        /// The file.
        path: PathBuf,
        /// 1-based line or feature number.
        line: usize,
        /// The name or id found.
        name: String,
        /// The categories the format defines.
        known: String,
    },
    /// An image is missing, unreadable or corrupt.
    #[error("{path}: cannot read image: {msg}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// The decoder's complaint.
        msg: String,
    },
    /// A directory holds no labelled images.
    #[error("{path}: no labelled images found ({hint})")]
    Empty {
        /// The directory.
        path: PathBuf,
        /// What was looked for.
        hint: String,
    },
}

fn read_text(path: &Path) -> Result<String, DataError> {
    std::fs::read_to_string(path).map_err(|source| DataError::Io { path: path.to_path_buf(), source })
}

fn read_image(path: &Path) -> Result<image::RgbImage, DataError> {
    let bytes = std::fs::read(path).map_err(|source| DataError::Io { path: path.to_path_buf(), source })?;
    let bad = |msg: String| DataError::Image { path: path.to_path_buf(), msg };
    if truncated_jpeg(&bytes) {
        return Err(bad(format!("truncated JPEG: no end-of-image marker (FF D9) at its end ({} bytes)", bytes.len())));
    }
    let img = image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| bad(e.to_string()))?
        .decode()
        .map_err(|e| bad(e.to_string()))?;
    Ok(img.to_rgb8())
}

/// A JPEG cut short (a copy that stopped, a full disk) decodes without an error, its missing
/// rows grey: refused, since its labelled cells would show nothing. A complete JPEG ends with
/// the end-of-image marker FF D9 (a few padding bytes may follow it).
fn truncated_jpeg(bytes: &[u8]) -> bool {
    bytes.starts_with(&[0xFF, 0xD8]) && !bytes[bytes.len().saturating_sub(64)..].windows(2).any(|w| w == [0xFF, 0xD9])
}
