//! `diffvas experiment NAME`: each table of the paper (and the questions its reviewers asked)
//! as one command — a markdown table on stdout, `<out>/<name>.json` and `<name>.png` beside.
//!
//! | name | what it measures |
//! |---|---|
//! | `single` | the ladder per category, budget, grid and cost model, with path length |
//! | `multi` | multi-target search (product of distributions) on category pairs |
//! | `zero-shot` | categories left out of training, searched through their text embedding; synonyms |
//! | `ablation` | reward terms and the CGM's inputs, at one training budget |
//! | `noise` | ANT as the detector errs more; a planner trained with noise vs without |
//! | `tta` | MPS-VAS-style test-time adaptation, with and without the CGM |
//! | `sim-to-real` | the embedded-world models on a real folder, each representation at every rung |
//!
//! `--quick` is a size that finishes in minutes (what the tests run); without it the size the
//! README reports. Planners an experiment trains are cached by their configuration's hash
//! (`cache`): a rerun only evaluates.
//!
//! # Layout
//! - `table`: results as sections of rows, their markdown, JSON and figure.
//! - `cache`: training by configuration hash.
//! - `lineup`: the policies of a comparison and how each is evaluated.
//! - one module per experiment.

mod ablation;
mod cache;
mod lineup;
mod multi;
mod noise;
mod sim_to_real;
mod single;
mod table;
mod tta;
mod zero_shot;

use std::{path::PathBuf, time::Instant};

use anyhow::{Context as _, Result};
use clap::{Args, ValueEnum};
use diffvas_actor::eval::EvalConfig;
use diffvas_common::{
    Category, GridSpec,
    config::TrainConfig,
    env::{CostModel, EnvOptions},
};
use serde::{Deserialize, Serialize};

pub use crate::models::ModelSet;
use crate::{
    cgm::SamplerArgs,
    source::{RealDataArgs, SourceArgs},
};
pub use table::{Row, Section, markdown_table};

/// Flags of `diffvas experiment`.
#[derive(Args, Debug)]
pub struct ExperimentArgs {
    /// Which experiment.
    #[arg(value_enum)]
    name: Name,
    /// The small size: minutes here, what the tests run.
    #[arg(long)]
    quick: bool,
    /// Run nothing: redraw the table and figure from the JSON an earlier run wrote to <out>
    /// (after a change to how they are drawn).
    #[arg(long)]
    replot: bool,
    /// Results go to <out>/<name>.{json,png,md} (`-quick` added with --quick).
    #[arg(long, default_value = "experiments")]
    out: PathBuf,
    /// Planners trained for an experiment, one directory per configuration hash.
    #[arg(long, default_value = "experiments/cache")]
    cache: PathBuf,
    /// Where the 5 × 5 planners are, <models>/<rung> (default: the shipped models/planner).
    #[arg(long)]
    models: Option<PathBuf>,
    /// The CGM every 5 × 5 planner plans with and training workers serve (default: the shipped
    /// models/cgm).
    #[arg(long)]
    cgm: Option<PathBuf>,
    /// The 8 × 8 grid's CGM and planners (`<dir>/cgm`, `<dir>/planner/<rung>`; default: the
    /// shipped models/8x8), for `single`'s 8 × 8 section; without them it runs the baselines
    /// only there.
    #[arg(long)]
    models_8x8: Option<PathBuf>,
    #[command(flatten)]
    sampler: SamplerArgs,
    /// Test episodes per budget and row (default: 40 with --quick, else 500).
    #[arg(long)]
    episodes: Option<usize>,
    /// `single` only: run this grid's sections alone (5x5 or 8x8); results go to
    /// <out>/single-<grid>.{json,png,md}.
    #[arg(long)]
    grid: Option<GridSpec>,
    /// Actor processes of a training.
    #[arg(long, default_value_t = 2)]
    actors: usize,
    /// Evaluate on a real dataset's test images (single, multi, noise, tta, sim-to-real; the
    /// learned rungs are the embedded world's planners).
    #[command(flatten)]
    real: RealDataArgs,
    /// `sim-to-real` only: another representation's models beside the shipped ones, as
    /// NAME=DIR (`DIR/cgm`, `DIR/planner/<rung>`); repeatable.
    #[arg(long = "representation")]
    representations: Vec<sim_to_real::Representation>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
enum Name {
    Single,
    Multi,
    ZeroShot,
    Ablation,
    Noise,
    Tta,
    SimToReal,
}

/// What every experiment reads: sizes, where models and results are.
pub struct Context {
    /// The small size.
    pub quick: bool,
    /// Test episodes per budget and row.
    pub episodes: usize,
    /// The shipped models of the 5 × 5 grid; the CGM is also the one trainings' workers serve.
    pub models: ModelSet,
    /// The shipped models of the 8 × 8 grid.
    pub models_8x8: ModelSet,
    /// Its sampler.
    pub sampler: SamplerArgs,
    /// Training cache.
    pub cache: PathBuf,
    /// Actors per training.
    pub actors: usize,
    /// Evaluation scenes (the world's test split, or a real dataset's).
    pub source: SourceArgs,
    /// The one grid `single` runs, if not all of its grids.
    pub grid: Option<GridSpec>,
}

impl Context {
    /// The shipped models of `grid`: the 8 × 8 set for 8 × 8, the 5 × 5 one for any other
    /// (whose planners then do not fit the grid's cells).
    pub fn models_for(&self, grid: GridSpec) -> &ModelSet {
        if grid == GridSpec::new(8, 8) { &self.models_8x8 } else { &self.models }
    }

    /// The training preset experiments derive their variants from: the default preset, or a
    /// tiny one with `--quick` (a few hundred episodes: it shows the machinery, not a result).
    pub fn preset(&self) -> TrainConfig {
        let mut cfg = TrainConfig::default();
        if self.quick {
            cfg.episodes.concurrent = 4;
            cfg.episodes.recon_samples = 2;
            cfg.ppo.steps_per_update = 64;
            cfg.ppo.minibatch = 32;
            cfg.ppo.epochs = 1;
            cfg.schedule.total_episodes = 200;
            cfg.schedule.eval_every = 0;
            cfg.schedule.checkpoint_every = 2;
        }
        cfg
    }
}

impl Context {
    /// The test episodes of one comparison: `targets` searched for together at `budgets`,
    /// uniform cost, an exact detector.
    pub fn eval_config(&self, targets: &[&str], budgets: &[u32]) -> EvalConfig {
        EvalConfig {
            targets: targets.iter().map(|t| Category::new(t)).collect(),
            budgets: budgets.to_vec(),
            episodes: self.episodes,
            cost: CostModel::Uniform,
            options: EnvOptions::default(),
            seed: 0,
        }
    }
}

/// What an experiment found.
#[derive(Debug, Serialize, Deserialize)]
pub struct Findings {
    /// Its tables.
    pub sections: Vec<Section>,
    /// What the tables cannot say by themselves (what was skipped and why).
    pub notes: Vec<String>,
}

/// The JSON written beside the table.
#[derive(Serialize)]
struct Record<'a> {
    experiment: Name,
    quick: bool,
    episodes: usize,
    command: String,
    seconds: f64,
    #[serde(flatten)]
    findings: &'a Findings,
}

pub fn run(args: ExperimentArgs) -> Result<()> {
    let started = Instant::now();
    let stem = format!(
        "{}{}{}",
        args.name.to_possible_value().expect("every name has a value").get_name(),
        args.grid.map(|g| format!("-{g}")).unwrap_or_default(),
        if args.quick { "-quick" } else { "" }
    );
    anyhow::ensure!(args.grid.is_none() || args.name == Name::Single, "--grid picks one of single's grids");
    anyhow::ensure!(
        args.representations.is_empty() || args.name == Name::SimToReal,
        "--representation adds models to sim-to-real"
    );
    if args.replot {
        let json = args.out.join(format!("{stem}.json"));
        let text = std::fs::read_to_string(&json).with_context(|| format!("reading {}", json.display()))?;
        // The record's other fields (command, wall time) are left as they are.
        let findings: Findings =
            serde_json::from_str(&text).with_context(|| format!("{}: not an experiment's record", json.display()))?;
        return write_findings(&findings, &args.out, &stem);
    }
    let episodes = args.episodes.unwrap_or(if args.quick { 40 } else { 500 });
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    let source = SourceArgs { real: args.real.clone(), ..SourceArgs::default() };
    let shipped = ModelSet::shipped(GridSpec::new(5, 5));
    let ctx = Context {
        quick: args.quick,
        episodes,
        models: ModelSet {
            planners: args.models.clone().unwrap_or(shipped.planners),
            cgm: args.cgm.clone().unwrap_or(shipped.cgm),
        },
        models_8x8: args.models_8x8.as_deref().map_or_else(|| ModelSet::shipped(GridSpec::new(8, 8)), ModelSet::under),
        sampler: args.sampler.clone(),
        cache: args.cache.clone(),
        actors: args.actors,
        source,
        grid: args.grid,
    };
    if ctx.source.real.data().is_some() {
        anyhow::ensure!(
            matches!(args.name, Name::Single | Name::Multi | Name::Noise | Name::Tta | Name::SimToReal),
            "--dota/--xview evaluate on real images; {:?} trains on the embedded world",
            args.name
        );
    }
    let findings = match args.name {
        Name::Single => single::run(&ctx)?,
        Name::Multi => multi::run(&ctx)?,
        Name::ZeroShot => zero_shot::run(&ctx)?,
        Name::Ablation => ablation::run(&ctx)?,
        Name::Noise => noise::run(&ctx)?,
        Name::Tta => tta::run(&ctx)?,
        Name::SimToReal => sim_to_real::run(&ctx, &args.representations)?,
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let seconds = started.elapsed().as_secs_f64();
    let record = Record { experiment: args.name, quick: args.quick, episodes, command, seconds, findings: &findings };
    crate::json::write_json(&args.out.join(format!("{stem}.json")), &record)?;
    write_findings(&findings, &args.out, &stem)?;
    println!("\n{:.1} min; JSON in {}", seconds / 60.0, args.out.join(format!("{stem}.json")).display());
    Ok(())
}

/// Prints the markdown tables and writes them and the figure to `<out>/<stem>.{md,png}`.
fn write_findings(findings: &Findings, out: &std::path::Path, stem: &str) -> Result<()> {
    let markdown = table::markdown(findings);
    print!("{markdown}");
    let md = out.join(format!("{stem}.md"));
    diffvas_common::record::write_atomic(&md, markdown.as_bytes())
        .with_context(|| format!("writing {}", md.display()))?;
    let png = out.join(format!("{stem}.png"));
    table::figure(findings, &png)?;
    println!("\n{} and {} written", md.display(), png.display());
    Ok(())
}
