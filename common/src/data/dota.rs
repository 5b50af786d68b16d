//! DOTA: `labelTxt/NAME.txt` beside `images/NAME.png` (or `.jpg`).
//!
//! A label file has optional header lines `imagesource:…` and `gsd:…`, then one object per line:
//! `x1 y1 x2 y2 x3 y3 x4 y4 category difficult` (pixel corners, clockwise; `difficult` optional:
//! 0, 1, or 2 where the devkit's `ImgSplit` cut the object).

use std::path::{Path, PathBuf};

use super::{DataError, read_image, read_text};
use crate::{
    category::{Category, DOTA_CATEGORIES, is_dota_category},
    geometry::Point,
    scene::{LabeledObject, Scene},
};

const IMAGE_EXTENSIONS: [&str; 5] = ["png", "jpg", "jpeg", "tif", "tiff"];

/// Parses a DOTA label file's text; `path` only names the file in errors.
pub fn parse_dota_labels(text: &str, path: &Path) -> Result<Vec<LabeledObject>, DataError> {
    // Editors on Windows start a UTF-8 file with a byte-order mark: not part of the first line.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut objects = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        let lower = line.to_ascii_lowercase();
        if line.is_empty() || lower.starts_with("imagesource:") || lower.starts_with("gsd:") {
            continue;
        }
        let parse_err = |msg: String| DataError::Parse { path: path.to_path_buf(), line: i + 1, msg };
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() < 9 {
            return Err(parse_err(format!(
                "expected `x1 y1 … x4 y4 category [difficult]`, found {} fields",
                fields.len()
            )));
        }
        let mut coords = [0f32; 8];
        for (k, f) in fields[..8].iter().enumerate() {
            coords[k] = f
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| parse_err(format!("coordinate {} is {f:?}, not a number", k + 1)))?;
        }
        // A trailing integer is the difficult flag; the words between are the category, so a
        // hand-written `small vehicle` reads as `small-vehicle`.
        let (name_fields, flag) = match fields[8..].split_last() {
            Some((last, rest)) if !rest.is_empty() && last.parse::<i64>().is_ok() => (rest, Some(*last)),
            _ => (&fields[8..], None),
        };
        let name = name_fields.join(" ");
        let category = Category::new(&name);
        if !is_dota_category(&category) {
            return Err(DataError::UnknownCategory {
                path: path.to_path_buf(),
                line: i + 1,
                name,
                known: DOTA_CATEGORIES.join(", "),
            });
        }
        let (difficult, truncated) = match flag {
            None | Some("0") => (false, false),
            Some("1") => (true, false),
            Some("2") => (false, true),
            Some(other) => {
                return Err(parse_err(format!(
                    "difficult flag is {other:?}, not 0, 1 or 2 (2: cut by the devkit's image split)"
                )));
            }
        };
        let polygon = coords.chunks(2).map(|xy| Point::new(xy[0], xy[1])).collect();
        objects.push(LabeledObject { category, polygon, difficult, truncated });
    }
    Ok(objects)
}

/// The readable part of a DOTA directory.
#[derive(Debug)]
pub struct DotaDir {
    /// Every image whose label file and image could be read, sorted by name.
    pub scenes: Vec<Scene>,
    /// What could not be read, one error naming its file per skipped image (a corrupt image,
    /// a malformed label file, a label file without its image).
    pub skipped: Vec<DataError>,
}

/// Loads every labelled image of a DOTA directory (`images/` with `labelTxt/` or `labels/`),
/// skipping the images whose files cannot be read (each reported in `skipped`). A directory
/// with none readable is an error naming the first problem.
pub fn load_dota_dir(dir: &Path) -> Result<DotaDir, DataError> {
    let label_files = label_files(dir)?;
    let (mut scenes, mut skipped) = (Vec::new(), Vec::new());
    for label_path in &label_files {
        match load_labelled_image(dir, label_path) {
            Ok(scene) => scenes.push(scene),
            Err(e) => skipped.push(e),
        }
    }
    if scenes.is_empty() {
        return Err(none_usable(dir, label_files.len(), &skipped[0].to_string()));
    }
    Ok(DotaDir { scenes, skipped })
}

/// The label files of a DOTA directory, sorted by name.
pub(super) fn label_files(dir: &Path) -> Result<Vec<PathBuf>, DataError> {
    let labels_dir =
        ["labelTxt", "labels"].iter().map(|d| dir.join(d)).find(|d| d.is_dir()).ok_or_else(|| DataError::Empty {
            path: dir.to_path_buf(),
            hint: "expected a labelTxt/ or labels/ directory beside images/".into(),
        })?;
    let entries =
        std::fs::read_dir(&labels_dir).map_err(|source| DataError::Io { path: labels_dir.clone(), source })?;
    let mut label_files: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "txt"))
        .collect();
    label_files.sort();
    if label_files.is_empty() {
        return Err(DataError::Empty { path: labels_dir, hint: "no .txt label files".into() });
    }
    Ok(label_files)
}

/// The error of a directory none of whose `files` label files could be used.
pub(super) fn none_usable(dir: &Path, files: usize, first: &str) -> DataError {
    DataError::Empty {
        path: dir.to_path_buf(),
        hint: format!("none of the {files} label files could be used; the first: {first}"),
    }
}

/// One label file and its image.
pub(super) fn load_labelled_image(dir: &Path, label_path: &Path) -> Result<Scene, DataError> {
    let stem = label_path.file_stem().unwrap_or_default().to_string_lossy().into_owned();
    let objects = parse_dota_labels(&read_text(label_path)?, label_path)?;
    let image_path = IMAGE_EXTENSIONS
        .iter()
        .map(|ext| dir.join("images").join(format!("{stem}.{ext}")))
        .find(|p| p.is_file())
        .ok_or_else(|| DataError::Image {
            path: dir.join("images").join(format!("{stem}.png")),
            msg: format!("no image for {} (tried .{})", label_path.display(), IMAGE_EXTENSIONS.join(", .")),
        })?;
    Ok(Scene { name: stem, image: read_image(&image_path)?, objects, terrain: None })
}
