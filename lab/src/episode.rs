//! `diffvas episode`: one search by a trained planner, step by step, as a PNG strip (one row
//! per query: revealed, reconstruction, uncertainty, the planner's scores, hits so far) or an
//! animated GIF.

use std::{fs::File, path::PathBuf};

use anyhow::{Context, Result, ensure};
use clap::Args;
use diffvas_common::{Category, rung::Rung};
use image::{Delay, Frame, codecs::gif::GifEncoder};

use diffvas_viz::scene::{draw_episode_strip, episode_frames};

use crate::{cgm::PlanningCgmArgs, eval::LearnedPolicies, models::ModelSet, source::SourceArgs};

/// Flags of `diffvas episode`.
#[derive(Args, Debug)]
pub struct EpisodeArgs {
    /// The planner (a `diffvas train` policy directory, or a shipped one; default: the shipped
    /// diffvas of the --grid, models/planner/diffvas on 5x5).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Scene index in the embedded world (any split), or in the --dota/--xview dataset's --split.
    #[arg(long, default_value_t = 0)]
    seed: usize,
    /// Target category (repeat for multi-target search).
    #[arg(long = "target", required = true)]
    targets: Vec<String>,
    /// The budget.
    #[arg(long, default_value_t = 7)]
    budget: u32,
    /// Enlargement factor.
    #[arg(long, default_value_t = 3)]
    zoom: u32,
    /// Output: a PNG strip, or with --gif an animation.
    #[arg(long, default_value = "episode.png")]
    out: PathBuf,
    /// Write an animated GIF, one frame per query.
    #[arg(long)]
    gif: bool,
    #[command(flatten)]
    cgm: PlanningCgmArgs,
    #[command(flatten)]
    source: SourceArgs,
}

pub fn run(args: EpisodeArgs) -> Result<()> {
    let scene = crate::render::scene(&args.source, args.seed)?;
    let targets: Vec<Category> = args.targets.iter().map(|t| Category::new(t)).collect();
    for t in &targets {
        ensure!(scene.target_count(t) > 0, "scene {} ({}) holds no {t}: pick another --seed", args.seed, scene.name);
    }
    let shipped = ModelSet::shipped(args.source.grid);
    let checkpoint = args.checkpoint.clone().unwrap_or_else(|| shipped.planners.join(Rung::Diffvas.name()));
    let planner = LearnedPolicies::load(&[checkpoint], args.cgm.load(args.source.grid)?)?;
    let episode = planner.episode(&scene, &targets, args.budget, args.seed as u64)?;
    let zoom = args.zoom.max(1);
    if args.gif {
        let file = File::create(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
        let mut gif = GifEncoder::new(file);
        gif.set_repeat(image::codecs::gif::Repeat::Infinite)?;
        for f in episode_frames(&scene, &targets, &episode.trace, zoom) {
            let rgba = image::DynamicImage::ImageRgb8(f).into_rgba8();
            gif.encode_frame(Frame::from_parts(rgba, 0, 0, Delay::from_numer_denom_ms(1200, 1)))
                .with_context(|| format!("writing {}", args.out.display()))?;
        }
    } else {
        draw_episode_strip(&scene, &targets, &episode.trace, zoom)
            .save(&args.out)
            .with_context(|| format!("writing {}", args.out.display()))?;
    }
    let queries: Vec<String> =
        episode.trace.iter().map(|t| format!("{}{}", t.query, if t.hit { "+" } else { "" })).collect();
    println!(
        "{}: {} found {} in {} queries (cell, + hit: {})",
        args.out.display(),
        scene.name,
        episode.found,
        episode.trace.len(),
        queries.join(" ")
    );
    Ok(())
}
