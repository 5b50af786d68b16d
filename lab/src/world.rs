//! `diffvas world export`: the embedded world as a DOTA-format folder at real image sizes —
//! each image a mosaic of world scenes of `--scene-px` pixels (so `--tile` of the same size
//! cuts it back into whole scenes), `images/P00000.png` beside `labelTxt/P00000.txt` as the
//! DOTA devkit lays them out. For proving the real-data path at DOTA's scale without DOTA.

use std::{
    fmt::Write as _,
    path::{Path, PathBuf},
    str::FromStr,
    sync::atomic::{AtomicUsize, Ordering},
    time::Instant,
};

use anyhow::{Context, Result, bail, ensure};
use clap::{Args, Subcommand};
use diffvas_common::{
    record::write_atomic,
    world::{World, WorldConfig},
};
use image::{RgbImage, codecs::jpeg::JpegEncoder};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Flags of `diffvas world`.
#[derive(Args, Debug)]
pub struct WorldArgs {
    #[command(subcommand)]
    command: WorldCommand,
}

#[derive(Subcommand, Debug)]
enum WorldCommand {
    /// Write world scenes as a DOTA-format folder (images/ + labelTxt/) of real image sizes.
    Export(ExportArgs),
}

/// Flags of `diffvas world export`.
#[derive(Args, Debug)]
pub struct ExportArgs {
    /// The folder to write (it must not hold images already).
    #[arg(long)]
    dota: PathBuf,
    /// Images to write.
    #[arg(long, default_value_t = 100)]
    images: usize,
    /// Image sides in pixels, MIN-MAX (each image's width and height drawn in that range, in
    /// whole scenes) or one size.
    #[arg(long, default_value = "1024-4000")]
    size: Sides,
    /// Side of each world scene in the mosaic: read the folder with `--tile` of this size.
    #[arg(long, default_value_t = 512)]
    scene_px: u32,
    /// World seed (the shipped models learnt on seed 0's scenes; another seed's they never saw).
    #[arg(long, default_value_t = 1)]
    world_seed: u64,
    /// JPEG (quality 90) instead of PNG: about a tenth of the disk at DOTA's scale.
    #[arg(long)]
    jpeg: bool,
}

/// A range of image sides in pixels.
#[derive(Clone, Copy, Debug)]
pub struct Sides {
    min: u32,
    max: u32,
}

impl FromStr for Sides {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let px = |v: &str| v.trim().parse::<u32>().map_err(|_| format!("{v:?} is not a number of pixels"));
        let (min, max) = match s.split_once('-') {
            Some((a, b)) => (px(a)?, px(b)?),
            None => (px(s)?, px(s)?),
        };
        if min == 0 || min > max {
            return Err(format!("{s:?}: expected MIN-MAX with 0 < MIN ≤ MAX, or one size"));
        }
        Ok(Sides { min, max })
    }
}

pub fn run(args: WorldArgs) -> Result<()> {
    match args.command {
        WorldCommand::Export(a) => export(&a),
    }
}

/// One image of the export: its size in scenes and the index of its first scene.
struct Plan {
    cols: u32,
    rows: u32,
    first_scene: u64,
}

fn export(a: &ExportArgs) -> Result<()> {
    ensure!(a.scene_px >= 16, "--scene-px {} is below one 16-pixel cell a side", a.scene_px);
    // In whole scenes: the sides that fit in the range.
    let (lo, hi) = (a.size.min.div_ceil(a.scene_px).max(1), a.size.max / a.scene_px);
    ensure!(lo <= hi, "no multiple of --scene-px {} lies in --size {}-{}", a.scene_px, a.size.min, a.size.max);
    let (images, labels) = (a.dota.join("images"), a.dota.join("labelTxt"));
    if std::fs::read_dir(&images).is_ok_and(|mut d| d.next().is_some()) {
        bail!("{} already holds images: export into a new folder", images.display());
    }
    for d in [&images, &labels] {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(a.world_seed);
    let mut next = 0u64;
    let plans: Vec<Plan> = (0..a.images)
        .map(|_| {
            let (cols, rows) = (rng.random_range(lo..=hi), rng.random_range(lo..=hi));
            let plan = Plan { cols, rows, first_scene: next };
            next += u64::from(cols * rows);
            plan
        })
        .collect();
    let world = World::new(WorldConfig { seed: a.world_seed, ..WorldConfig::default() });
    let (started, done, objects) = (Instant::now(), AtomicUsize::new(0), AtomicUsize::new(0));
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let results: Vec<Result<()>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let (plans, world, done, objects) = (&plans, &world, &done, &objects);
                let (images, labels) = (&images, &labels);
                scope.spawn(move || -> Result<()> {
                    for j in (t..plans.len()).step_by(threads) {
                        let n = write_image(world, &plans[j], j, a, images, labels)?;
                        objects.fetch_add(n, Ordering::Relaxed);
                        let finished = done.fetch_add(1, Ordering::Relaxed) + 1;
                        if finished % (plans.len() / 20).max(1) == 0 || finished == plans.len() {
                            tracing::info!(
                                images = finished,
                                of = plans.len(),
                                secs = started.elapsed().as_secs(),
                                "exporting"
                            );
                        }
                    }
                    Ok(())
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("an export thread panicked")).collect()
    });
    results.into_iter().collect::<Result<Vec<()>>>()?;
    let pixels: u64 = plans.iter().map(|p| u64::from(p.cols * p.rows) * u64::from(a.scene_px).pow(2)).sum();
    println!(
        "wrote {} images ({}–{} px a side, {next} scenes, {} objects, {:.1} Gpx) to {} in {:.0} s",
        plans.len(),
        lo * a.scene_px,
        hi * a.scene_px,
        objects.load(Ordering::Relaxed),
        pixels as f64 / 1e9,
        a.dota.display(),
        started.elapsed().as_secs_f64()
    );
    println!("read it with --dota {} --tile {}", a.dota.display(), a.scene_px);
    Ok(())
}

/// Image `j`: its scenes drawn into one picture, its objects moved with them; the count of
/// objects written.
fn write_image(world: &World, plan: &Plan, j: usize, a: &ExportArgs, images: &Path, labels: &Path) -> Result<usize> {
    let side = a.scene_px;
    let mut picture = RgbImage::new(plan.cols * side, plan.rows * side);
    let mut text = String::from("imagesource:diffvas-world\ngsd:null\n");
    let mut objects = 0;
    for k in 0..plan.cols * plan.rows {
        let (x0, y0) = ((k % plan.cols) * side, (k / plan.cols) * side);
        let scene = world.train_scene_sized(plan.first_scene + u64::from(k), side);
        image::imageops::replace(&mut picture, &scene.image, i64::from(x0), i64::from(y0));
        for o in &scene.objects {
            // Inside its own scene: an outline reaching past the scene's edge would otherwise
            // label the neighbouring scene's tile, where none of it is drawn.
            for p in &o.polygon {
                let (x, y) = (p.x.clamp(0.0, side as f32) + x0 as f32, p.y.clamp(0.0, side as f32) + y0 as f32);
                write!(text, "{x} {y} ").expect("writing to a string");
            }
            writeln!(text, "{} 0", o.category).expect("writing to a string");
            objects += 1;
        }
    }
    let name = format!("P{j:05}");
    let path = images.join(format!("{name}.{}", if a.jpeg { "jpg" } else { "png" }));
    let mut bytes = Vec::new();
    if a.jpeg {
        JpegEncoder::new_with_quality(&mut bytes, 90).encode_image(&picture)?;
    } else {
        picture.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)?;
    }
    write_atomic(&path, &bytes).with_context(|| format!("writing {}", path.display()))?;
    let label = labels.join(format!("{name}.txt"));
    write_atomic(&label, text.as_bytes()).with_context(|| format!("writing {}", label.display()))?;
    Ok(objects)
}

#[cfg(test)]
mod tests {
    use diffvas_common::{data::load_dota_dir, data::tile, scene::GriddedScene};

    use super::*;

    /// Each exported image, cut with `--tile` of the scene size, gives back the world's scenes:
    /// the same pixels (PNG) and the same target cells.
    #[test]
    fn an_export_tiles_back_into_the_worlds_scenes() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("dota");
        let args = ExportArgs {
            dota: out.clone(),
            images: 3,
            size: "256-512".parse().unwrap(),
            scene_px: 128,
            world_seed: 5,
            jpeg: false,
        };
        export(&args).unwrap();
        let loaded = load_dota_dir(&out).unwrap();
        assert!(loaded.skipped.is_empty(), "{:?}", loaded.skipped);
        assert_eq!(loaded.scenes.len(), 3);
        let world = World::new(WorldConfig { seed: 5, ..WorldConfig::default() });
        let grid = WorldConfig::default().grid;
        let mut next = 0;
        for image in &loaded.scenes {
            let (w, h) = image.image.dimensions();
            assert!([256, 384, 512].contains(&w) && [256, 384, 512].contains(&h), "{w}x{h}");
            for piece in tile(image, 128) {
                let scene = world.train_scene_sized(next, 128);
                assert_eq!(piece.image, scene.image, "tile {next} is the world's scene");
                let (a, b) = (GriddedScene::new(&piece, grid, 16), GriddedScene::new(&scene, grid, 16));
                for (category, cells) in &b.labels {
                    assert_eq!(a.labels.get(category), Some(cells), "{category} in scene {next}");
                }
                next += 1;
            }
        }
        // A folder that already holds images is not written over.
        let again = export(&args).unwrap_err().to_string();
        assert!(again.contains("already holds images"), "{again}");
        assert!("512-256".parse::<Sides>().is_err() && "x".parse::<Sides>().is_err());
    }
}
