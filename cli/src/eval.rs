//! `diffvas eval`: ANT tables of the search policies.

use std::{
    path::{Path, PathBuf},
    sync::Arc,
};

use anyhow::{Context, Result};
use clap::Args;
use diffvas_actor::{
    baselines::{Baseline, OraclePolicy, PriorPolicy, RandomPolicy, SearchPolicy, TerrainPolicy},
    current_policy::CurrentPolicy,
    eval::{EvalConfig, EvalReport, LearnedEvalConfig, evaluate, evaluate_learned, format_table},
    lockstep::{EpisodeSpec, Lockstep, LockstepConfig},
    planner::Mode,
};
use diffvas_common::{
    Category,
    config::RewardWeights,
    env::{CostModel, DetectorNoise, EnvOptions},
    nn::device,
    scene::GriddedScene,
    text::TargetEncoder,
};
use diffvas_diffusion_worker::{cgm::load_cgm, local::LocalCgm};
use diffvas_learner::checkpoint::load_policy;
use indicatif::{ProgressBar, ProgressStyle};

use crate::source::SourceArgs;

/// Flags of `diffvas eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Baselines to evaluate, comma-separated: random, prior, terrain, oracle, `all` or `none`.
    #[arg(long, default_value = "all")]
    policy: String,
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
    /// A trained policy checkpoint to evaluate too (repeatable); named `diffvas`, or `no-cgm`
    /// for a policy trained without the CGM.
    #[arg(long = "checkpoint")]
    checkpoints: Vec<PathBuf>,
    /// CGM checkpoint whose reconstructions the learned policies use (run in this process).
    #[arg(long, default_value = "models/cgm")]
    cgm: PathBuf,
    /// Episodes a learned policy runs at once (one reconstruction batch).
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Learned policies draw their queries instead of taking the most likely cell.
    #[arg(long)]
    sample: bool,
    #[command(flatten)]
    source: SourceArgs,
}

pub fn run(args: EvalArgs) -> Result<()> {
    let baselines: Vec<Baseline> = if args.policy == "all" {
        Baseline::ALL.to_vec()
    } else if args.policy == "none" {
        Vec::new()
    } else {
        args.policy
            .split(',')
            .map(|p| p.trim().parse::<Baseline>())
            .collect::<Result<_, _>>()
            .map_err(anyhow::Error::msg)?
    };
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
    let scenes = args.source.scenes()?;
    let fit = if baselines.iter().any(|b| b.needs_fit()) { args.source.fit_scenes()? } else { Vec::new() };
    let runs = baselines.len() + args.checkpoints.len();
    let bar = ProgressBar::new((runs * args.budgets.len() * args.episodes) as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:>8} [{bar:40}] {pos}/{len} episodes ({eta})").expect("valid template"),
    );
    let mut reports: Vec<EvalReport> = Vec::new();
    for b in baselines {
        let mut policy: Box<dyn SearchPolicy> = match b {
            Baseline::Random => Box::new(RandomPolicy),
            Baseline::Prior => Box::new(PriorPolicy::fit(&fit, &targets)),
            Baseline::Terrain => Box::new(TerrainPolicy::fit(&fit, &targets)),
            Baseline::Oracle => Box::new(OraclePolicy),
        };
        bar.set_message(b.to_string());
        reports.push(evaluate(policy.as_mut(), &scenes, &cfg, &bar)?);
    }
    if !args.checkpoints.is_empty() {
        let learned = LearnedPolicies::load(&args.checkpoints, &args.cgm)?;
        let mode = if args.sample { Mode::Sample } else { Mode::Greedy };
        reports.extend(learned.evaluate(&scenes, &cfg, args.batch, mode, &bar)?);
    }
    bar.finish_and_clear();
    print!("{}", format_table(&reports));
    if let Some(path) = &args.json {
        write_json(path, &reports)?;
    }
    Ok(())
}

/// Writes evaluation reports as JSON, atomically.
pub fn write_json(path: &Path, reports: &[EvalReport]) -> Result<()> {
    let text = serde_json::to_string_pretty(reports)?;
    diffvas_common::record::write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    tracing::info!(path = %path.display(), "wrote JSON results");
    Ok(())
}

/// Trained policies and the CGM they plan with.
pub struct LearnedPolicies {
    policies: Vec<(String, CurrentPolicy, u8)>,
    recon: LocalCgm,
}

impl LearnedPolicies {
    /// Loads every checkpoint and the CGM.
    pub fn load(checkpoints: &[PathBuf], cgm: &Path) -> Result<Self> {
        let dev = device::cpu();
        let mut policies: Vec<(String, CurrentPolicy, u8)> = Vec::new();
        for dir in checkpoints {
            let (model, meta) = load_policy(dir, &dev)?;
            let mut name = meta.model.view.policy_name().to_string();
            if policies.iter().any(|(n, ..)| *n == name) {
                name = format!("{name}:{}", dir.display());
            }
            tracing::info!(%name, version = meta.version, episodes = meta.episodes, "loaded policy");
            let samples = meta.train.recon_samples();
            policies.push((name, CurrentPolicy::fixed(model, meta.model, meta.version, &dev), samples));
        }
        let (cgm, _) = load_cgm(cgm, &dev).with_context(|| format!("loading the CGM from {}", cgm.display()))?;
        Ok(LearnedPolicies { policies, recon: LocalCgm { cgm, steps: CGM_STEPS } })
    }

    /// One report per policy, on the same episodes as the baselines.
    pub fn evaluate(
        &self,
        scenes: &[GriddedScene],
        cfg: &EvalConfig,
        batch: usize,
        mode: Mode,
        bar: &ProgressBar,
    ) -> Result<Vec<EvalReport>> {
        let text = TargetEncoder::new()?.embed_categories(&cfg.targets)?;
        let rt = tokio::runtime::Builder::new_current_thread().build()?;
        let mut reports = Vec::new();
        for (name, policy, samples) in &self.policies {
            bar.set_message(name.clone());
            let run = LearnedEvalConfig { name: name.clone(), mode, samples: *samples, concurrent: batch.max(1) };
            reports.push(rt.block_on(evaluate_learned(policy, &self.recon, scenes, &text, cfg, &run, bar))?);
        }
        Ok(reports)
    }

    /// One greedy episode of the first policy on `scene`: each query and whether it hit.
    pub fn episode(&self, scene: &GriddedScene, targets: &[Category], budget: u32) -> Result<Vec<(usize, bool)>> {
        let (_, policy, samples) = self.policies.first().context("no policy loaded")?;
        let text = TargetEncoder::new()?.embed_categories(targets)?;
        let cfg = LockstepConfig {
            mode: Mode::Greedy,
            reward: RewardWeights::ACTIVE_SEARCH,
            cost: CostModel::Uniform,
            options: EnvOptions::default(),
            samples: *samples,
            concurrent: 1,
            seed: 0,
        };
        let mut lockstep = Lockstep::new(&text, cfg);
        let mut spec =
            Some(EpisodeSpec { id: 0, scene: Arc::new(scene.clone()), targets: targets.to_vec(), budget, seed: 0 });
        let rt = tokio::runtime::Builder::new_current_thread().build()?;
        let truth = scene.targets(&targets[0]);
        loop {
            let done = rt.block_on(lockstep.round(policy, &self.recon, &mut || spec.take()))?;
            if let Some(f) = done.into_iter().next() {
                return Ok(f.queries.iter().map(|&c| (c, truth[c])).collect());
            }
        }
    }
}

/// DDIM steps of in-process reconstructions (the worker's default).
const CGM_STEPS: usize = 10;
