//! `diffvas eval`: ANT tables of the search policies.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use diffvas_actor::eval::{EvalConfig, EvalReport, evaluate, format_table};
use diffvas_common::{
    Category,
    env::{CostModel, DetectorNoise, EnvOptions},
    policy::{Baseline, OraclePolicy, PriorPolicy, RandomPolicy, SearchPolicy, TerrainPolicy},
};
use indicatif::{ProgressBar, ProgressStyle};

use crate::source::SourceArgs;

/// Flags of `diffvas eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Policies to evaluate, comma-separated: random, prior, terrain, oracle, or `all`.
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
    #[command(flatten)]
    source: SourceArgs,
}

pub fn run(args: EvalArgs) -> Result<()> {
    let baselines: Vec<Baseline> = if args.policy == "all" {
        Baseline::ALL.to_vec()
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
    let bar = ProgressBar::new((baselines.len() * args.budgets.len() * args.episodes) as u64);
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
    bar.finish_and_clear();
    print!("{}", format_table(&reports));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&reports)?;
        diffvas_common::fsutil::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        tracing::info!(path = %path.display(), "wrote JSON results");
    }
    Ok(())
}
