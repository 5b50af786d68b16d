//! A real dataset (DOTA or xView) decoded once, at model resolution: every image read (in parallel), cut into
//! tiles and gridded, the full-size pixels dropped as soon as its cells are made, so memory
//! holds only the small gridded scenes (80 × 80 px each at the defaults) however large the
//! dataset. The result is cached on disk, keyed by the directory's files (names, sizes,
//! modification times) and the gridding, so the next run reads it back instead of decoding
//! again; a cache that is missing, stale or damaged is rebuilt, never an error.

use std::{
    collections::BTreeMap,
    path::{Path, PathBuf},
    sync::{
        Mutex,
        atomic::{AtomicUsize, Ordering},
    },
    time::UNIX_EPOCH,
};

use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::{
    DataError,
    dota::{label_files, load_labelled_image, none_usable},
    read_image, read_text, tile,
    xview::parse_xview,
};
use crate::{
    GridSpec,
    category::Category,
    record::write_atomic,
    scene::{GriddedScene, LabeledObject, Scene},
    world::Split,
};

/// A real dataset on disk.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RealData {
    /// A DOTA directory: `images/` + `labelTxt/` (or `labels/`).
    Dota(PathBuf),
    /// An xView directory: one `.geojson` of labels, the images in `images/`, `train_images/`
    /// or beside it.
    Xview(PathBuf),
}

impl RealData {
    /// The dataset a pair of `--dota` / `--xview` settings names (DOTA if both are given;
    /// callers refuse that), if any.
    pub fn from_settings(dota: Option<&Path>, xview: Option<&Path>) -> Option<RealData> {
        match (dota, xview) {
            (Some(d), _) => Some(RealData::Dota(d.to_path_buf())),
            (None, Some(x)) => Some(RealData::Xview(x.to_path_buf())),
            (None, None) => None,
        }
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        match self {
            RealData::Dota(d) | RealData::Xview(d) => d,
        }
    }
}

/// One image to decode.
enum Item {
    /// A DOTA label file (its image beside it in `images/`).
    Dota(PathBuf),
    /// An xView image and its objects.
    Xview { image: PathBuf, objects: Vec<LabeledObject> },
}

impl Item {
    fn load(&self, dir: &Path) -> Result<Scene, DataError> {
        match self {
            Item::Dota(label) => load_labelled_image(dir, label),
            Item::Xview { image, objects } => Ok(Scene {
                name: image.file_stem().unwrap_or_default().to_string_lossy().into_owned(),
                image: read_image(image)?,
                objects: objects.clone(),
                terrain: None,
            }),
        }
    }
}

/// The files the decoded result depends on, found without reading them: label files and
/// images (DOTA), the `.geojson` and the image directory's files (xView).
fn stamped(data: &RealData) -> Result<Vec<PathBuf>, DataError> {
    let listing = |dir: &Path| -> Vec<PathBuf> {
        std::fs::read_dir(dir)
            .map(|entries| entries.filter_map(Result::ok).map(|e| e.path()).collect())
            .unwrap_or_default()
    };
    Ok(match data {
        RealData::Dota(dir) => label_files(dir)?.into_iter().chain(listing(&dir.join("images"))).collect(),
        RealData::Xview(dir) => std::iter::once(only_geojson(dir)?).chain(listing(&xview_images(dir))).collect(),
    })
}

/// Where an xView directory's images are.
fn xview_images(dir: &Path) -> PathBuf {
    ["images", "train_images"].iter().map(|d| dir.join(d)).find(|d| d.is_dir()).unwrap_or(dir.to_path_buf())
}

/// The images of `data` in name order (reading the xView labels).
fn items(data: &RealData) -> Result<Vec<Item>, DataError> {
    match data {
        RealData::Dota(dir) => Ok(label_files(dir)?.into_iter().map(Item::Dota).collect()),
        RealData::Xview(dir) => {
            let geojson = only_geojson(dir)?;
            let images = xview_images(dir);
            let by_image = parse_xview(&read_text(&geojson)?, &geojson)?;
            let labelled = by_image.len();
            let items: Vec<Item> = by_image
                .into_iter()
                .map(|(id, objects)| Item::Xview { image: images.join(id), objects })
                .filter(|item| matches!(item, Item::Xview { image, .. } if image.is_file()))
                .collect();
            if items.len() < labelled {
                tracing::warn!(dir = %images.display(), missing = labelled - items.len(), "labelled xView images not in the image directory");
            }
            if items.is_empty() {
                return Err(DataError::Empty {
                    path: images,
                    hint: format!("none of the {labelled} images {} names is here", geojson.display()),
                });
            }
            Ok(items)
        }
    }
}

/// The one `.geojson` file in `dir`.
fn only_geojson(dir: &Path) -> Result<PathBuf, DataError> {
    let entries = std::fs::read_dir(dir).map_err(|source| DataError::Io { path: dir.to_path_buf(), source })?;
    let mut found: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "geojson"))
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        n => Err(DataError::Empty {
            path: dir.to_path_buf(),
            hint: format!("expected one .geojson label file, found {n}: {found:?}"),
        }),
    }
}

/// Environment variable naming the cache directory (default `$HOME/.cache/diffvas`).
pub const CACHE_DIR_ENV: &str = "DIFFVAS_CACHE_DIR";

/// Bumped when the cache layout changes: older files are then rebuilt.
const FORMAT: u32 = 1;

/// How images become scenes: tiles, then a grid of cells of `cell_px` pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Gridding {
    /// Square tile side in source pixels (0: whole images).
    pub tile: u32,
    /// Search grid.
    pub grid: GridSpec,
    /// Model pixels per cell side.
    pub cell_px: u32,
}

/// One image's scenes (one per tile).
#[derive(Clone, Debug)]
pub struct DecodedImage {
    /// The image's name: its DOTA label file's stem, or its xView image file's.
    pub name: String,
    /// Its tiles, gridded.
    pub scenes: Vec<GriddedScene>,
}

/// A decoded directory.
#[derive(Debug)]
pub struct DecodedData {
    /// The directory.
    pub dir: PathBuf,
    /// Every usable image, in name order.
    pub images: Vec<DecodedImage>,
    /// One line per skipped image, naming its file and the problem.
    pub skipped: Vec<String>,
    /// Whether it was read back from the cache.
    pub from_cache: bool,
}

impl DecodedData {
    /// Split `split` of the source images in name order (50/17/33 by image, as the paper
    /// splits: the tiles of one image never straddle splits), every tile of each. The pieces
    /// the DOTA devkit's `ImgSplit` cut from one image ([`source_image`]) count as that image.
    pub fn split(&self, split: Split) -> Result<Vec<GriddedScene>, DataError> {
        let mut seen = std::collections::BTreeSet::new();
        let sources: Vec<&str> =
            self.images.iter().map(|i| source_image(&i.name)).filter(|s| seen.insert(*s)).collect();
        let chosen = &sources[split.of(sources.len())];
        if chosen.is_empty() {
            return Err(DataError::Empty {
                path: self.dir.clone(),
                hint: format!("its {} readable source images leave none for the {split:?} split", sources.len()),
            });
        }
        let chosen: std::collections::BTreeSet<&str> = chosen.iter().copied().collect();
        let images = self.images.iter().filter(|i| chosen.contains(source_image(&i.name)));
        Ok(images.flat_map(|i| i.scenes.iter().cloned()).collect())
    }
}

/// The image an image of this name was cut from: `P0004` for `P0004__1__0___824`, the name the
/// DOTA devkit's `ImgSplit` gives a piece (`NAME__RATE__LEFT___UP`); the name itself otherwise.
pub fn source_image(name: &str) -> &str {
    let piece = || {
        let (rest, up) = name.rsplit_once("___")?;
        let (rest, left) = rest.rsplit_once("__")?;
        let (source, rate) = rest.rsplit_once("__")?;
        let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
        let rate_ok = !rate.is_empty() && rate.bytes().all(|b| b.is_ascii_digit() || b == b'.');
        (digits(up) && digits(left) && rate_ok && !source.is_empty()).then_some(source)
    };
    piece().unwrap_or(name)
}

/// Decodes `data` as `gridding` says, or reads it from the cache (`cache`, else
/// [`default_cache_dir`]; `None` there: no cache). `progress(done, total)` is called as images
/// finish. Unreadable images are skipped and named; none readable is an error.
pub fn decode(
    data: &RealData,
    gridding: Gridding,
    cache: Option<&Path>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<DecodedData, DataError> {
    let dir = data.dir();
    let key = cache_key(dir, &stamped(data)?, gridding);
    // One file per directory and gridding: a newer decoding replaces the older one.
    let stem = format!("decoded-{:016x}-", fnv1a(&format!("{}|{gridding:?}", canonical(dir).display())));
    let cache_dir = cache.map(Path::to_path_buf).or_else(default_cache_dir);
    let cache_file = cache_dir.as_ref().map(|d| d.join(format!("{stem}{key:016x}.bin")));
    if let Some(path) = &cache_file {
        match read_cache(path, key, gridding) {
            Ok(Some(cached)) => {
                tracing::info!(dir = %dir.display(), cache = %path.display(), images = cached.images.len(), "read decoded images from the cache");
                return Ok(cached.into_decoded(dir));
            }
            Ok(None) => {}
            Err(why) => tracing::warn!(cache = %path.display(), "decoding again: the cache cannot be used ({why})"),
        }
    }
    let files = items(data)?;
    let decoded = decode_all(dir, &files, gridding, progress);
    let (mut images, mut skipped) = (Vec::new(), Vec::new());
    for r in decoded {
        match r {
            Ok(image) => images.push(image),
            Err(e) => skipped.push(e.to_string()),
        }
    }
    if images.is_empty() {
        return Err(none_usable(dir, files.len(), &skipped[0]));
    }
    let result = DecodedData { dir: dir.to_path_buf(), images, skipped, from_cache: false };
    if let Some(path) = &cache_file {
        match write_cache(path, key, &result) {
            Ok(()) => remove_older(path, &stem),
            Err(e) => tracing::warn!(cache = %path.display(), "could not write the decoded-image cache: {e}"),
        }
    }
    Ok(result)
}

/// A progress callback for processes without a terminal: a log line at every tenth.
pub fn log_progress(done: usize, total: usize) {
    if done == total || done * 10 / total.max(1) != (done - 1) * 10 / total.max(1) {
        tracing::info!("decoded {done} of {total} images");
    }
}

/// `$DIFFVAS_CACHE_DIR`, else `$HOME/.cache/diffvas`; `None` when neither is set.
pub fn default_cache_dir() -> Option<PathBuf> {
    std::env::var_os(CACHE_DIR_ENV)
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/diffvas")))
}

/// Every image decoded, tiled and gridded, by as many threads as the machine has cores;
/// results in `files` order.
fn decode_all(
    dir: &Path,
    files: &[Item],
    gridding: Gridding,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Vec<Result<DecodedImage, DataError>> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<DecodedImage, DataError>>>> =
        Mutex::new((0..files.len()).map(|_| None).collect());
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get()).min(files.len()).max(1);
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(item) = files.get(i) else { break };
                    let r = item.load(dir).map(|scene| DecodedImage {
                        name: scene.name.clone(),
                        scenes: tile(&scene, gridding.tile)
                            .iter()
                            .map(|t| GriddedScene::new(t, gridding.grid, gridding.cell_px))
                            .collect(),
                    });
                    results.lock().expect("results lock")[i] = Some(r);
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, files.len());
                }
            });
        }
    });
    results.into_inner().expect("results lock").into_iter().map(|r| r.expect("every file decoded")).collect()
}

/// What the decoded scenes depend on: the directory, each label file and image (name, size,
/// modification time), the gridding and this code's version (a release may grid differently).
fn cache_key(dir: &Path, stamped: &[PathBuf], gridding: Gridding) -> u64 {
    let version = env!("CARGO_PKG_VERSION");
    let mut text = format!("{FORMAT}|{version}|{}|{gridding:?}", canonical(dir).display());
    let mut stamped: Vec<&PathBuf> = stamped.iter().collect();
    stamped.sort();
    for path in stamped {
        let meta = std::fs::metadata(path).ok();
        let size = meta.as_ref().map_or(0, |m| m.len());
        let modified = meta
            .and_then(|m| m.modified().ok())
            .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        text.push_str(&format!("|{}:{size}:{modified}", path.display()));
    }
    fnv1a(&text)
}

fn canonical(dir: &Path) -> PathBuf {
    std::fs::canonicalize(dir).unwrap_or(dir.to_path_buf())
}

/// 64-bit FNV-1a: stable across builds, which std's hasher is not promised to be.
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

/// Removes the other cache files of the same directory and gridding (`stem`) than `kept`.
fn remove_older(kept: &Path, stem: &str) {
    let Some(dir) = kept.parent() else { return };
    for e in std::fs::read_dir(dir).into_iter().flatten().filter_map(Result::ok) {
        let path = e.path();
        let ours = path.file_name().is_some_and(|n| n.to_string_lossy().starts_with(stem));
        if ours && path != kept {
            let _ = std::fs::remove_file(&path);
        }
    }
}

/// The cache file's contents.
#[derive(Serialize, Deserialize)]
struct Cached {
    format: u32,
    key: u64,
    images: Vec<(String, Vec<CachedScene>)>,
    skipped: Vec<String>,
}

#[derive(Serialize, Deserialize)]
struct CachedScene {
    name: String,
    grid: GridSpec,
    cell_px: u32,
    rgb: Vec<u8>,
    labels: BTreeMap<Category, Vec<bool>>,
}

impl Cached {
    fn into_decoded(self, dir: &Path) -> DecodedData {
        let images = self
            .images
            .into_iter()
            .map(|(name, scenes)| DecodedImage {
                name,
                scenes: scenes.into_iter().map(CachedScene::into_scene).collect(),
            })
            .collect();
        DecodedData { dir: dir.to_path_buf(), images, skipped: self.skipped, from_cache: true }
    }
}

impl CachedScene {
    fn into_scene(self) -> GriddedScene {
        let side = |n: usize| n as u32 * self.cell_px;
        let image = RgbImage::from_raw(side(self.grid.cols), side(self.grid.rows), self.rgb)
            .expect("validated when the cache was read");
        GriddedScene {
            name: self.name,
            grid: self.grid,
            cell_px: self.cell_px,
            image,
            labels: self.labels,
            terrain: None,
        }
    }

    /// Whether it is a scene of `gridding` (sizes checked without overflow: they come from disk).
    fn valid(&self, gridding: Gridding) -> bool {
        let px = (self.cell_px as usize)
            .checked_mul(self.cell_px as usize)
            .and_then(|p| p.checked_mul(self.grid.cells()))
            .and_then(|p| p.checked_mul(3));
        self.grid == gridding.grid
            && self.cell_px == gridding.cell_px
            && px == Some(self.rgb.len())
            && self.labels.values().all(|row| row.len() == self.grid.cells())
    }
}

/// The cached directory at `path` if it is there and made under `key`; `Ok(None)` when absent,
/// an error saying why it cannot be used otherwise.
fn read_cache(path: &Path, key: u64, gridding: Gridding) -> Result<Option<Cached>, String> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e.to_string()),
    };
    // A bound on what decoding may allocate, far above any dataset's cells (16 GiB).
    let config = bincode::config::standard().with_limit::<{ 1 << 34 }>();
    let (cached, used): (Cached, usize) =
        bincode::serde::decode_from_slice(&bytes, config).map_err(|e| format!("unreadable: {e}"))?;
    if used != bytes.len() || cached.format != FORMAT || cached.key != key {
        return Err("made by another version or for other files".into());
    }
    if !cached.images.iter().flat_map(|(_, s)| s).all(|s| s.valid(gridding)) {
        return Err("a scene's sizes do not match its grid".into());
    }
    Ok(Some(cached))
}

fn write_cache(path: &Path, key: u64, decoded: &DecodedData) -> std::io::Result<()> {
    let images = decoded
        .images
        .iter()
        .map(|i| {
            let scenes = i
                .scenes
                .iter()
                .map(|s| CachedScene {
                    name: s.name.clone(),
                    grid: s.grid,
                    cell_px: s.cell_px,
                    rgb: s.image.as_raw().clone(),
                    labels: s.labels.clone(),
                })
                .collect();
            (i.name.clone(), scenes)
        })
        .collect();
    let cached = Cached { format: FORMAT, key, images, skipped: decoded.skipped.clone() };
    let bytes = bincode::serde::encode_to_vec(&cached, bincode::config::standard())
        .map_err(|e| std::io::Error::other(e.to_string()))?;
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent)?;
    }
    write_atomic(path, &bytes)
}
