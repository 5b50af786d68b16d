//! `diffvas render`: a scene with its grid and target cells, as PNG; with `--checkpoint`, one
//! greedy episode of a trained planner on it (revealed cells bright, hits green, misses red).

use std::path::PathBuf;

use anyhow::{Context, Result, ensure};
use clap::Args;
use diffvas_common::{Category, category::WORLD_CATEGORIES, scene::GriddedScene};

use diffvas_viz::scene::{draw_episode, draw_scene};

use crate::{cgm::PlanningCgmArgs, eval::LearnedPolicies, source::SourceArgs};

/// Flags of `diffvas render`.
#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Scene index in the embedded world (any split), or in the --dota/--xview dataset's --split.
    #[arg(long, default_value_t = 0)]
    seed: usize,
    /// Categories whose target cells to outline (default: ship, plane, large-vehicle).
    #[arg(long = "target")]
    targets: Vec<String>,
    /// Enlargement factor.
    #[arg(long, default_value_t = 4)]
    zoom: u32,
    /// Output PNG.
    #[arg(long, default_value = "scene.png")]
    out: PathBuf,
    /// Draw an episode of this trained policy searching for the first --target.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// The episode's budget.
    #[arg(long, default_value_t = 7)]
    budget: u32,
    #[command(flatten)]
    cgm: PlanningCgmArgs,
    #[command(flatten)]
    source: SourceArgs,
}

/// Scene `seed` of the embedded world (any split) or of the real dataset's split.
pub fn scene(source: &SourceArgs, seed: usize) -> Result<GriddedScene> {
    if source.real.data().is_some() {
        let mut scenes = source.scenes()?;
        ensure!(seed < scenes.len(), "--seed {seed} but the dataset's split has {} scenes", scenes.len());
        Ok(scenes.swap_remove(seed))
    } else {
        ensure!(seed < source.world_scenes, "--seed {seed} is beyond --world-scenes {}", source.world_scenes);
        Ok(source.world().gridded(seed))
    }
}

pub fn run(args: RenderArgs) -> Result<()> {
    let scene = scene(&args.source, args.seed)?;
    let names = if args.targets.is_empty() {
        vec!["ship".into(), "plane".into(), "large-vehicle".into()]
    } else {
        args.targets
    };
    let targets: Vec<Category> = names.iter().map(|t| Category::new(t)).collect();
    let picture =
        match &args.checkpoint {
            None => draw_scene(&scene, &targets, args.zoom.max(1)),
            Some(dir) => {
                let episode = LearnedPolicies::load(std::slice::from_ref(dir), args.cgm.load(args.source.grid)?)?
                    .episode(&scene, &targets[..1], args.budget, args.seed as u64)?;
                let queries: Vec<(usize, bool)> = episode.trace.iter().map(|t| (t.query, t.hit)).collect();
                println!("queries (cell, hit): {queries:?}");
                let mut revealed = vec![false; scene.grid.cells()];
                queries.iter().for_each(|&(c, _)| revealed[c] = true);
                draw_episode(&scene, &targets[..1], &revealed, &queries, args.zoom.max(1))
            }
        };
    picture.save(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    println!("{}: {}", args.out.display(), scene.name);
    for t in &targets {
        println!("  {t}: {} target cells", scene.target_count(t));
    }
    let others: Vec<String> = WORLD_CATEGORIES
        .iter()
        .map(|n| Category::new(n))
        .filter(|c| !targets.contains(c) && scene.target_count(c) > 0)
        .map(|c| format!("{c} {}", scene.target_count(&c)))
        .collect();
    if !others.is_empty() {
        println!("  also: {}", others.join(", "));
    }
    Ok(())
}
