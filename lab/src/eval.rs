//! `diffvas eval`: ANT tables of the search policies — the diagnostic ladder.
//!
//! | rung | what it is | reads |
//! |---|---|---|
//! | `random`, `prior`, `terrain`, `oracle` | baselines (`diffvas_actor::baselines`) | — |
//! | `posterior`, `lookahead` (by name only) | the exact belief under the world's generator, searched greedily and one query ahead | — |
//! | `no-cgm` | PPO planner, reconstruction features zeroed | `models/planner/no-cgm` |
//! | `diffvas` | PPO planner on the CGM's reconstruction | `models/planner/diffvas` |
//! | `greedy-cgm` | no RL: the presence head of a network trained by supervision alone, greedy | `models/planner/greedy-cgm` |
//! | `fullview` | PPO planner given every cell's true latent (a perfect CGM) | `models/planner/fullview` |
//! | `imagined` | the fullview planner on each CGM sample as if it were the scene, distributions averaged | `models/planner/fullview` |
//!
//! Reading it: fullview → diffvas is what the CGM loses, terrain → fullview what the planner
//! loses, greedy-cgm vs diffvas what RL adds over acting on the belief, imagined vs diffvas
//! whether the CGM's samples serve a planner better than their mean and spread do.

use std::{
    collections::HashMap,
    path::{Path, PathBuf},
    sync::Arc,
};

use anyhow::{Context, Result};
use clap::Args;
use diffvas_actor::{
    baselines::Baseline,
    current_policy::CurrentPolicy,
    eval::{EvalConfig, EvalReport, LearnedEvalConfig, evaluate, evaluate_learned, format_table},
    lockstep::{EpisodeSpec, Finished, Lockstep, LockstepConfig},
    planner::Route,
    rung::RungSearch,
};
use diffvas_common::{
    Category,
    config::{RewardWeights, TrainConfig},
    env::{CostModel, DetectorNoise, EnvOptions},
    nn::device,
    rung::Rung,
    scene::GriddedScene,
    text::TargetEncoder,
};
use diffvas_diffusion_worker::{cgm::Cgm, local::LocalCgm};
use diffvas_learner::checkpoint::{load_policy, read_meta};
use indicatif::ProgressBar;

use crate::{
    cgm::PlanningCgmArgs,
    json::write_json,
    models::{ModelSet, planner_dir},
    progress::episodes_bar,
    source::SourceArgs,
};

/// Flags of `diffvas eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Rungs to evaluate, comma-separated: random, prior, terrain, oracle, no-cgm, diffvas,
    /// greedy-cgm, fullview, imagined, and by name only the exact-belief references posterior
    /// and lookahead; `all` (the learned ones whose model is in --models) or `none`.
    #[arg(long, default_value = "all")]
    policy: String,
    /// Where the shipped planners are: <models>/<rung>/ for each learned rung (default:
    /// models/planner, on an 8x8 --grid models/8x8/planner).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Target category (repeat for multi-target search).
    #[arg(long = "target", required = true)]
    targets: Vec<String>,
    /// Budgets, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "5,7,10")]
    budgets: Vec<u32>,
    /// Episodes per budget.
    #[arg(long, default_value_t = 500)]
    episodes: usize,
    /// Query cost model: uniform or manhattan.
    #[arg(long, default_value = "uniform")]
    cost: CostModel,
    /// Detector false-negative rate (enables detector noise).
    #[arg(long, default_value_t = 0.0)]
    false_negative: f64,
    /// Detector false-positive rate (enables detector noise).
    #[arg(long, default_value_t = 0.0)]
    false_positive: f64,
    /// Reveal the cells flown over between queries.
    #[arg(long)]
    reveal_path: bool,
    /// Seed for policy randomness.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// A trained policy checkpoint (repeatable), named by the rung it trains; it replaces the
    /// shipped model of that rung.
    #[arg(long = "checkpoint")]
    checkpoints: Vec<PathBuf>,
    #[command(flatten)]
    cgm: PlanningCgmArgs,
    /// Episodes a learned policy runs at once (one reconstruction batch).
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Learned policies draw their queries instead of taking the most likely cell.
    #[arg(long)]
    sample: bool,
    /// CGM samples per reconstruction for the rungs that read them (diffvas, greedy-cgm,
    /// imagined); default: what each was trained with.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=64))]
    samples: Option<u8>,
    /// Under travel cost, whether the PPO planners' greedy choice plans a route on their
    /// distribution (always) or takes its likeliest cell (never).
    #[arg(long, default_value = "always")]
    route: Route,
    #[command(flatten)]
    source: SourceArgs,
}

pub fn run(args: EvalArgs) -> Result<()> {
    let shipped = ModelSet::shipped(args.source.grid);
    let models = args.models.clone().unwrap_or(shipped.planners);
    let (mut baselines, mut checkpoints) = rungs(&args.policy, &models, &args.checkpoints, args.cost)?;
    if args.source.real.data().is_some() && baselines.contains(&Baseline::Terrain) {
        // Real labels carry no terrain map: the terrain baseline exists only in the world.
        anyhow::ensure!(
            args.policy == "all",
            "the terrain baseline needs the embedded world's terrain maps; not with --dota"
        );
        tracing::info!("terrain baseline skipped: real data has no terrain maps");
        baselines.retain(|b| *b != Baseline::Terrain);
    }
    let targets: Vec<Category> = args.targets.iter().map(|t| Category::new(t)).collect();
    let noisy = args.false_negative > 0.0 || args.false_positive > 0.0;
    let options = EnvOptions {
        detector_noise: noisy
            .then_some(DetectorNoise { false_negative: args.false_negative, false_positive: args.false_positive }),
        reveal_path: args.reveal_path,
    };
    for rate in [args.false_negative, args.false_positive] {
        anyhow::ensure!((0.0..=1.0).contains(&rate), "detector rates must lie in 0..=1, got {rate}");
    }
    let cfg = EvalConfig {
        targets: targets.clone(),
        budgets: args.budgets.clone(),
        episodes: args.episodes,
        cost: args.cost,
        options,
        seed: args.seed,
    };
    let (scenes, fit) = args.source.scenes_and_fit(baselines.iter().any(|b| b.needs_fit()))?;
    let runs = baselines.len() + checkpoints.len();
    let bar = episodes_bar(
        (runs * args.budgets.len() * args.episodes) as u64,
        "{msg:>8} [{bar:40}] {pos}/{len} episodes ({eta})",
    );
    let mut reports: Vec<EvalReport> = Vec::new();
    let world = args.source.real.data().is_none().then(|| args.source.world());
    for b in baselines {
        let mut policy = b.policy(&fit, world.as_ref(), &targets).map_err(anyhow::Error::msg)?;
        bar.set_message(b.to_string());
        reports.push(evaluate(policy.as_mut(), &scenes, &cfg, &bar)?);
    }
    if !checkpoints.is_empty() {
        let cgm = args.cgm.load(args.source.grid)?;
        if args.policy == "all" {
            // An autoencoder-only CGM reconstructs nothing unseen: `all` is what it can serve.
            for skipped in checkpoints.extract_if(.., |r| !serves(&cgm, r.rung)) {
                tracing::info!(rung = %skipped.rung, "skipped: the CGM is an autoencoder only (no denoiser trained)");
            }
        }
        let mut learned = LearnedPolicies::load_rungs(&checkpoints, cgm)?;
        if let Some(n) = args.samples {
            learned.set_samples(n);
        }
        learned.set_route(args.route);
        reports.extend(learned.evaluate(&scenes, &cfg, args.batch, args.sample, &bar)?);
    }
    bar.finish_and_clear();
    print!("{}", format_table(&reports));
    if let Some(path) = &args.json {
        write_json(path, &reports)?;
    }
    Ok(())
}

/// A learned rung to evaluate: the checkpoint whose network it runs, and the rung (a network
/// trained as `fullview` also runs as `imagined`).
#[derive(Clone, Debug, PartialEq)]
pub struct RungDir {
    /// The checkpoint directory.
    pub dir: PathBuf,
    /// What it runs as.
    pub rung: Rung,
}

impl RungDir {
    /// Each checkpoint as the rung it trained.
    fn each(checkpoints: &[PathBuf]) -> Result<Vec<RungDir>> {
        checkpoints.iter().map(|d| Ok(RungDir { dir: d.clone(), rung: read_meta(d)?.rung })).collect()
    }
}

/// The baselines and the learned rungs `--policy` asks for: a learned rung comes from a
/// `--checkpoint` of its network, else from the shipped one for `cost` ([`planner_dir`]);
/// every `--checkpoint` is evaluated.
fn rungs(
    policy: &str,
    models: &Path,
    checkpoints: &[PathBuf],
    cost: CostModel,
) -> Result<(Vec<Baseline>, Vec<RungDir>)> {
    let shipped = |r: &Rung| planner_dir(models, *r, cost).join("learner.json").exists();
    let (baselines, wanted): (Vec<Baseline>, Vec<Rung>) = match policy {
        "all" => (Baseline::ALL.to_vec(), Rung::LEARNED.into_iter().filter(shipped).collect()),
        "none" => (Vec::new(), Vec::new()),
        list => {
            let (mut baselines, mut wanted) = (Vec::new(), Vec::new());
            for name in list.split(',').map(str::trim) {
                match name.parse::<Rung>() {
                    Ok(rung) if !wanted.contains(&rung) => wanted.push(rung),
                    Ok(_) => {}
                    Err(not_learned) => {
                        let b = name.parse::<Baseline>().map_err(|e| anyhow::anyhow!("{e}; {not_learned}"))?;
                        if !baselines.contains(&b) {
                            baselines.push(b);
                        }
                    }
                }
            }
            (baselines, wanted)
        }
    };
    let mut out = RungDir::each(checkpoints)?;
    for rung in wanted {
        let network = rung.network();
        let dir = match out.iter().take(checkpoints.len()).find(|g| g.rung == network) {
            Some(_) if rung == network => continue,
            Some(given) => given.dir.clone(),
            None => planner_dir(models, network, cost),
        };
        anyhow::ensure!(
            dir.join("learner.json").exists(),
            "no {network} planner in {} (ship one there, or pass --checkpoint DIR)",
            dir.display()
        );
        out.push(RungDir { dir, rung });
    }
    Ok((baselines, out))
}

/// Whether `cgm` serves what `rung` plans with: an autoencoder only serves no rung that reads
/// reconstructions.
fn serves(cgm: &Cgm, rung: Rung) -> bool {
    !(rung.reads_samples() && cgm.autoencoder_only())
}

/// One loaded planner.
struct Learned {
    name: String,
    policy: CurrentPolicy,
    rung: Rung,
    /// How its network was trained (the samples it reads).
    trained: TrainConfig,
    /// Searches by its presence head refitted to each episode's outcomes (test-time adaptation).
    adaptive: bool,
    /// CGM samples per reconstruction, where not what it was trained with.
    samples: Option<u8>,
    /// Whether its greedy choice is routed under travel cost.
    route: Route,
}

/// Trained policies and the CGM they plan with.
pub struct LearnedPolicies {
    policies: Vec<Learned>,
    recon: LocalCgm,
}

impl Learned {
    /// Its rung's search; `sample` draws a PPO planner's queries.
    fn search(&self, sample: bool) -> RungSearch {
        let search = RungSearch::of(self.rung, &self.trained, sample);
        let search = if self.adaptive { search.adapted() } else { search };
        RungSearch { samples: self.samples.unwrap_or(search.samples), route: self.route, ..search }
    }
}

impl LearnedPolicies {
    /// Loads every checkpoint as the rung it trained, to plan with `cgm`.
    pub fn load(checkpoints: &[PathBuf], cgm: Cgm) -> Result<Self> {
        Self::load_as(&RungDir::each(checkpoints)?, cgm, false)
    }

    /// How every policy's greedy choice is made under travel cost.
    pub fn set_route(&mut self, route: Route) {
        for p in &mut self.policies {
            p.route = route;
        }
    }

    /// Draws `n` CGM samples per reconstruction for every policy that reads the CGM's samples.
    pub fn set_samples(&mut self, n: u8) {
        for p in self.policies.iter_mut().filter(|p| p.rung.reads_samples()) {
            p.samples = Some(n);
        }
    }

    /// Loads every rung, to plan with `cgm`.
    pub fn load_rungs(rungs: &[RungDir], cgm: Cgm) -> Result<Self> {
        Self::load_as(rungs, cgm, false)
    }

    /// Loads every checkpoint to search by its presence head refitted online to each episode's
    /// outcomes (MPS-VAS-style test-time adaptation); callers name them (`Planner::adapted`).
    pub fn load_adaptive(checkpoints: &[PathBuf], cgm: Cgm) -> Result<Self> {
        Self::load_as(&RungDir::each(checkpoints)?, cgm, true)
    }

    fn load_as(rungs: &[RungDir], cgm: Cgm, adaptive: bool) -> Result<Self> {
        let dev = device::cpu();
        let mut policies: Vec<Learned> = Vec::new();
        for RungDir { dir, rung } in rungs {
            anyhow::ensure!(
                serves(&cgm, *rung),
                "{}: {rung} plans with the CGM's reconstructions, but this CGM is an autoencoder only (no denoiser \
                 trained): it serves fullview and no-cgm",
                dir.display()
            );
            let (model, meta) = load_policy(dir, &dev)?;
            anyhow::ensure!(
                meta.rung == rung.network(),
                "{}: {rung} runs a {} network (this one is {})",
                dir.display(),
                rung.network(),
                meta.rung
            );
            let mut name = rung.name().to_string();
            if policies.iter().any(|p| p.name == name) {
                name = format!("{name}:{}", dir.display());
            }
            tracing::info!(%name, version = meta.version, episodes = meta.episodes, "loaded policy");
            policies.push(Learned {
                name,
                rung: *rung,
                trained: meta.train,
                adaptive,
                samples: None,
                route: Route::Always,
                policy: CurrentPolicy::fixed(model, meta.model, meta.version, &dev),
            });
        }
        Ok(LearnedPolicies { policies, recon: LocalCgm { cgm } })
    }

    /// One report per policy, on the same episodes as the baselines; `sample` draws PPO
    /// planners' queries instead of taking the most likely cell.
    pub fn evaluate(
        &self,
        scenes: &[GriddedScene],
        cfg: &EvalConfig,
        batch: usize,
        sample: bool,
        bar: &ProgressBar,
    ) -> Result<Vec<EvalReport>> {
        let text = TargetEncoder::new()?.embed_categories(&cfg.targets)?;
        self.evaluate_with_text(scenes, cfg, &text, batch, sample, bar)
    }

    /// [`Self::evaluate`] with the target embeddings given: `text` maps each target category
    /// to the embedding the policies are conditioned on (another name's, for synonyms).
    pub fn evaluate_with_text(
        &self,
        scenes: &[GriddedScene],
        cfg: &EvalConfig,
        text: &HashMap<Category, Vec<f32>>,
        batch: usize,
        sample: bool,
        bar: &ProgressBar,
    ) -> Result<Vec<EvalReport>> {
        let patch_px = self.recon.cgm.patch_px;
        if let Some(scene) = scenes.iter().find(|s| s.cell_px as usize != patch_px) {
            anyhow::bail!(
                "scene {} is gridded at {} px a cell but the planners' CGM encodes {patch_px}-px patches \
                 (pass --cell-px {patch_px})",
                scene.name,
                scene.cell_px
            );
        }
        let rt = tokio::runtime::Builder::new_current_thread().build()?;
        let mut reports = Vec::new();
        for p in &self.policies {
            bar.set_message(p.name.clone());
            let run = LearnedEvalConfig::of(p.name.clone(), p.search(sample), batch.max(1));
            reports.push(rt.block_on(evaluate_learned(&p.policy, &self.recon, scenes, text, cfg, &run, bar))?);
        }
        Ok(reports)
    }

    /// One greedy episode of the first policy on `scene`, traced: the reconstruction and the
    /// scores over the cells before each query ([`Finished::trace`]).
    pub fn episode(&self, scene: &GriddedScene, targets: &[Category], budget: u32, seed: u64) -> Result<Finished> {
        let learned = self.policies.first().context("no policy loaded")?;
        let search = learned.search(false);
        let text = TargetEncoder::new()?.embed_categories(targets)?;
        let cfg = LockstepConfig {
            mode: search.mode,
            reward: RewardWeights::ACTIVE_SEARCH,
            cost: CostModel::Uniform,
            options: EnvOptions::default(),
            samples: search.samples,
            concurrent: 1,
            seed,
            trace: true,
            imagine: search.imagine,
            route: search.route,
            route_sharpness: 0.0,
        };
        let mut lockstep = Lockstep::new(&text, cfg);
        let mut spec =
            Some(EpisodeSpec { id: 0, scene: Arc::new(scene.clone()), targets: targets.to_vec(), budget, seed });
        let rt = tokio::runtime::Builder::new_current_thread().build()?;
        loop {
            let done = rt.block_on(lockstep.round(&learned.policy, &self.recon, &mut || spec.take()))?;
            if let Some(f) = done.into_iter().next() {
                return Ok(f);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use diffvas_actor::baselines::RandomPolicy;
    use diffvas_common::world::{Split, World, WorldConfig};

    use super::*;
    use crate::cgm::SamplerArgs;

    /// The shipped planners load with the shipped CGM and search: a change of the policy's
    /// inputs without retraining them fails here, and fullview (the strongest rung) must beat
    /// random on the same episodes (≈ 2.3 vs 0.7 targets at B = 5 on the README's table).
    #[test]
    fn the_shipped_planners_load_and_fullview_beats_random() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let models = root.join("models/planner");
        let (_, dirs) = rungs("all", &models, &[], CostModel::Uniform).unwrap();
        assert_eq!(dirs.len(), Rung::LEARNED.len(), "every learned rung is shipped");
        let scenes = World::new(WorldConfig::default()).gridded_split(Split::Test);
        let cfg = EvalConfig {
            targets: vec![Category::new("ship")],
            budgets: vec![5],
            episodes: 30,
            cost: CostModel::Uniform,
            options: EnvOptions::default(),
            seed: 0,
        };
        let bar = ProgressBar::hidden();
        let random = evaluate(&mut RandomPolicy, &scenes, &cfg, &bar).unwrap().rows[0].ant;
        let cgm = || SamplerArgs::default().load(&root.join("models/cgm")).unwrap().0;
        let learned = LearnedPolicies::load_rungs(&dirs, cgm()).unwrap();
        let fullview_only = LearnedPolicies::load(&[models.join("fullview")], cgm()).unwrap();
        let names: Vec<&str> = learned.policies.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, Rung::LEARNED.map(Rung::name));
        let fullview = fullview_only.evaluate(&scenes, &cfg, 16, false, &bar).unwrap()[0].rows[0].ant;
        println!("ship, B = 5, 30 test episodes: fullview {fullview}, random {random}");
        assert!(fullview > random + 0.8, "fullview {fullview} vs random {random}");
        // The CGM's noise comes from each request's seed: a learned evaluation reruns exactly.
        let diffvas = LearnedPolicies::load(&[models.join("diffvas")], cgm()).unwrap();
        let run = || format!("{:?}", diffvas.evaluate(&scenes, &cfg, 16, false, &bar).unwrap()[0].rows);
        assert_eq!(run(), run());
        // Scenes of another resolution than the CGM's patches are refused, naming the fix.
        let sharp = World::new(WorldConfig { scenes: 30, cell_px: 32, ..WorldConfig::default() });
        let err = diffvas.evaluate(&sharp.gridded_split(Split::Test), &cfg, 16, false, &bar).unwrap_err().to_string();
        assert!(
            err.contains("gridded at 32 px a cell but the planners' CGM encodes 16-px patches (pass --cell-px 16)")
        );
    }

    /// What the shipped models stand for, on fixed test episodes (150 per category, B = 7):
    /// per category, the planner in `diffvas` over the shipped no-CGM and over random.
    fn golden_ratios(diffvas: &Path) -> Vec<(&'static str, f64, f64)> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let scenes = World::new(WorldConfig::default()).gridded_split(Split::Test);
        let cgm = SamplerArgs::default().load(&root.join("models/cgm")).unwrap().0;
        let dirs = [diffvas.to_path_buf(), root.join("models/planner/no-cgm")];
        let learned = LearnedPolicies::load(&dirs, cgm).unwrap();
        let bar = ProgressBar::hidden();
        ["ship", "plane"]
            .into_iter()
            .map(|c| {
                let cfg = EvalConfig {
                    targets: vec![Category::new(c)],
                    budgets: vec![7],
                    episodes: 150,
                    cost: CostModel::Uniform,
                    options: EnvOptions::default(),
                    seed: 0,
                };
                let random = evaluate(&mut RandomPolicy, &scenes, &cfg, &bar).unwrap().rows[0].ant;
                let r = learned.evaluate(&scenes, &cfg, 32, false, &bar).unwrap();
                let (planner, no_cgm) = (r[0].rows[0].ant, r[1].rows[0].ant);
                println!("{c}, B = 7, 150 test episodes: {planner} vs no-cgm {no_cgm}, random {random}");
                (c, planner / no_cgm, planner / random)
            })
            .collect()
    }

    /// The golden check: the shipped DiffVAS finds ≥ 1.2× what no-CGM and random find (the
    /// table of `docs/experiments/single.md`: 1.6–1.7× and 1.7–2.1×), so a change that loses what the
    /// CGM gives the planner fails here.
    #[test]
    fn golden_the_shipped_diffvas_beats_no_cgm_and_random_by_a_fifth() {
        let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/planner");
        for (c, over_no_cgm, over_random) in golden_ratios(&models.join("diffvas")) {
            assert!(
                over_no_cgm >= 1.2 && over_random >= 1.2,
                "{c}: {over_no_cgm:.2}× no-cgm, {over_random:.2}× random"
            );
        }
    }

    /// The golden check can fail: with no-CGM in DiffVAS's place it does.
    #[test]
    fn golden_the_check_fails_with_no_cgm_in_place_of_diffvas() {
        let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/planner");
        let ratios = golden_ratios(&models.join("no-cgm"));
        assert!(
            ratios.iter().any(|(_, over_no_cgm, over_random)| *over_no_cgm < 1.2 || *over_random < 1.2),
            "{ratios:?}"
        );
    }

    /// The 64-px CGM is an autoencoder only: it serves the full view and refuses, by the
    /// planner's directory, a rung that plans with reconstructions.
    #[test]
    fn an_autoencoder_only_cgm_serves_fullview_and_refuses_the_planners_that_reconstruct() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/px64");
        let cgm = || SamplerArgs::default().load(&root.join("cgm")).unwrap().0;
        assert!(cgm().autoencoder_only());
        let fullview = root.join("planner/fullview");
        assert!(LearnedPolicies::load(std::slice::from_ref(&fullview), cgm()).is_ok());
        let imagined = RungDir { dir: fullview.clone(), rung: Rung::Imagined };
        let err = LearnedPolicies::load_rungs(&[imagined], cgm()).err().unwrap().to_string();
        assert!(err.contains("px64/planner/fullview") && err.contains("autoencoder only"), "{err}");
        // eval-cgm and reconstruct refuse it too, naming it and the command that trains its denoiser.
        let err = SamplerArgs::default().load_reconstructing(&root.join("cgm")).err().unwrap().to_string();
        assert!(err.contains("px64/cgm is an autoencoder only") && err.contains("train-cgm --resume"), "{err}");
    }

    #[test]
    fn rungs_come_from_the_shipped_models_unless_a_checkpoint_is_given() {
        let models = tempfile::tempdir().unwrap();
        // Nothing shipped: `all` is the baselines; asking for a learned rung names where it looked.
        let (baselines, dirs) = rungs("all", models.path(), &[], CostModel::Uniform).unwrap();
        assert_eq!((baselines, dirs), (Baseline::ALL.to_vec(), vec![]));
        let err = rungs("random,diffvas", models.path(), &[], CostModel::Uniform).unwrap_err().to_string();
        assert!(err.contains("no diffvas planner in") && err.contains("--checkpoint"), "{err}");
        let err = rungs("random,greedy", models.path(), &[], CostModel::Uniform).unwrap_err().to_string();
        assert!(err.contains("greedy") && err.contains("greedy-cgm, fullview"), "{err}");
        // A shipped rung is found by `all` and by name.
        let dir = models.path().join("no-cgm");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("learner.json"), "{}").unwrap();
        let shipped = RungDir { dir, rung: Rung::NoCgm };
        assert_eq!(rungs("all", models.path(), &[], CostModel::Uniform).unwrap().1, vec![shipped.clone()]);
        assert_eq!(
            rungs("prior,no-cgm", models.path(), &[], CostModel::Uniform).unwrap(),
            (vec![Baseline::Prior], vec![shipped.clone()])
        );
        // A name given twice runs once, wherever it stands in the list.
        assert_eq!(
            rungs("prior,no-cgm,random,prior,no-cgm", models.path(), &[], CostModel::Uniform).unwrap(),
            (vec![Baseline::Prior, Baseline::Random], vec![shipped.clone()])
        );
        // `imagined` runs the full-view network: a shipped fullview gives both rungs.
        let full = models.path().join("fullview");
        std::fs::create_dir_all(&full).unwrap();
        std::fs::write(full.join("learner.json"), "{}").unwrap();
        let on_samples = RungDir { dir: full.clone(), rung: Rung::Imagined };
        assert_eq!(
            rungs("all", models.path(), &[], CostModel::Uniform).unwrap().1,
            vec![shipped, RungDir { dir: full, rung: Rung::Fullview }, on_samples.clone()]
        );
        assert_eq!(rungs("imagined", models.path(), &[], CostModel::Uniform).unwrap().1, vec![on_samples]);
        // Under Manhattan cost a planner trained under it is taken where one is shipped, the
        // uniform one elsewhere.
        let travel = models.path().join("no-cgm-manhattan");
        std::fs::create_dir_all(&travel).unwrap();
        std::fs::write(travel.join("learner.json"), "{}").unwrap();
        let (_, dirs) = rungs("no-cgm,fullview", models.path(), &[], CostModel::Manhattan).unwrap();
        assert_eq!(dirs.iter().map(|d| d.dir.clone()).collect::<Vec<_>>(), [travel, models.path().join("fullview")]);
        assert_eq!(
            rungs("no-cgm", models.path(), &[], CostModel::Uniform).unwrap().1[0].dir,
            models.path().join("no-cgm")
        );
    }
}
