//! `diffvas render`: a scene with its grid and target cells, as PNG; with `--checkpoint`, one
//! greedy episode of a trained planner on it (revealed cells bright, hits green, misses red).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, ensure};
use clap::Args;
use diffvas_actor::{
    current_policy::CurrentPolicy,
    lockstep::{EpisodeSpec, Lockstep, LockstepConfig},
    recon::Reconstructor,
};
use diffvas_common::{
    Category,
    category::WORLD_CATEGORIES,
    env::{CostModel, EnvOptions},
    model::{checkpoint::load_cgm, device},
    planner::{Mode, RewardWeights, checkpoint::load_policy},
    scene::GriddedScene,
    text::TargetEncoder,
    viz,
};

use crate::source::SourceArgs;

/// Flags of `diffvas render`.
#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Scene index in the embedded world (any split), or in the --dota directory.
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
    /// CGM checkpoint the policy plans with.
    #[arg(long, default_value = "models/cgm")]
    cgm: PathBuf,
    #[command(flatten)]
    source: SourceArgs,
}

pub fn run(args: RenderArgs) -> Result<()> {
    let scene = if args.source.dota.is_some() {
        let mut scenes = args.source.scenes()?;
        ensure!(args.seed < scenes.len(), "--seed {} but the DOTA directory has {} scenes", args.seed, scenes.len());
        scenes.swap_remove(args.seed)
    } else {
        ensure!(
            args.seed < args.source.world_scenes,
            "--seed {} is beyond --world-scenes {}",
            args.seed,
            args.source.world_scenes
        );
        args.source.world().gridded(args.seed)
    };
    let names = if args.targets.is_empty() {
        vec!["ship".into(), "plane".into(), "large-vehicle".into()]
    } else {
        args.targets
    };
    let targets: Vec<Category> = names.iter().map(|t| Category::new(t)).collect();
    let picture = match &args.checkpoint {
        None => viz::draw_scene(&scene, &targets, args.zoom.max(1)),
        Some(dir) => {
            let queries = learned_episode(&scene, &targets[..1], args.budget, dir, &args.cgm)?;
            println!("queries (cell, hit): {queries:?}");
            let mut revealed = vec![false; scene.grid.cells()];
            queries.iter().for_each(|&(c, _)| revealed[c] = true);
            viz::draw_episode(&scene, &targets[..1], &revealed, &queries, args.zoom.max(1))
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

/// One greedy episode of the policy in `checkpoint` on `scene`: each query and whether it hit.
fn learned_episode(
    scene: &GriddedScene,
    targets: &[Category],
    budget: u32,
    checkpoint: &Path,
    cgm: &Path,
) -> Result<Vec<(usize, bool)>> {
    let dev = device::cpu();
    let (model, meta) = load_policy(checkpoint, &dev)?;
    let policy = CurrentPolicy::fixed(model, meta.model, meta.version, &dev);
    let (cgm, _) = load_cgm(cgm, &dev).with_context(|| format!("loading the CGM from {}", cgm.display()))?;
    let recon = Reconstructor::Local(Box::new(cgm), 10);
    let text = TargetEncoder::new()?.embed_categories(targets)?;
    let cfg = LockstepConfig {
        mode: Mode::Greedy,
        reward: RewardWeights { w_as: 1.0, w_gr: 0.0, w_lu: 0.0 },
        cost: CostModel::Uniform,
        options: EnvOptions::default(),
        samples: meta.train.recon_samples(),
        concurrent: 1,
        seed: 0,
    };
    let scenes = std::slice::from_ref(scene);
    let mut lockstep = Lockstep::new(scenes, &text, cfg);
    let mut spec = Some(EpisodeSpec { id: 0, scene: 0, targets: targets.to_vec(), budget, seed: 0 });
    let rt = tokio::runtime::Builder::new_current_thread().build()?;
    let truth = scene.targets(&targets[0]);
    loop {
        let done = rt.block_on(lockstep.round(&policy, &recon, &mut || spec.take()))?;
        if let Some(f) = done.into_iter().next() {
            return Ok(f.queries.iter().map(|&c| (c, truth[c])).collect());
        }
    }
}
