//! The CGM commands: `train-cgm`, `eval-cgm` and `reconstruct`, and how every command that
//! reconstructs loads and samples the CGM ([`SamplerArgs`]).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, ensure};
use clap::{Args, ValueEnum};
use diffvas_common::{
    GridSpec,
    data::RealData,
    world::{Split, World, WorldConfig},
};
use diffvas_diffusion_worker::{
    cgm::{Cgm, CgmMeta, Sampler, load_cgm},
    picture::reconstruction_panel,
    quality::{TerrainProbe, evaluate_quality, format_quality},
    training::{CgmTrainingConfig, train_cgm},
};

use crate::{device::DeviceArgs, models::ModelSet, source::RealDataArgs};

/// Which sampler reconstructs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SamplerChoice {
    /// The distilled student where the checkpoint has one, DDIM otherwise.
    Auto,
    /// DDIM with the denoiser, --steps network evaluations per sample.
    Ddim,
    /// The distilled one-step student.
    Distilled,
    /// The student's samples for the spread, the denoiser's one-step posterior mean as the grid.
    DistilledMean,
}

/// How and where the CGM samples: the flags of every command that reconstructs.
#[derive(Args, Clone, Debug)]
pub struct SamplerArgs {
    /// Sampler of the CGM.
    #[arg(long, value_enum, default_value_t = SamplerChoice::Auto)]
    pub sampler: SamplerChoice,
    /// DDIM steps (with the ddim sampler, or auto without a student).
    #[arg(long, default_value_t = 10)]
    pub steps: usize,
    #[command(flatten)]
    pub device: DeviceArgs,
}

impl Default for SamplerArgs {
    fn default() -> Self {
        SamplerArgs { sampler: SamplerChoice::Auto, steps: 10, device: DeviceArgs::default() }
    }
}

impl SamplerArgs {
    /// Loads the CGM in `dir`, sampling as asked.
    pub fn load(&self, dir: &Path) -> Result<(Cgm, CgmMeta)> {
        let (mut cgm, meta) = load_cgm(dir, &self.device.device.open()?)?;
        let ddim = Sampler::Ddim { steps: self.steps.max(1) };
        let sampler = match self.sampler {
            SamplerChoice::Auto if cgm.student.is_some() => Sampler::Distilled,
            SamplerChoice::Auto | SamplerChoice::Ddim => ddim,
            SamplerChoice::Distilled => Sampler::Distilled,
            SamplerChoice::DistilledMean => Sampler::DistilledMean,
        };
        cgm.set_sampler(sampler).with_context(|| format!("{}", dir.display()))?;
        tracing::info!(checkpoint = %meta.id, sampler = %cgm.sampling(), device = %self.device.device, "CGM loaded");
        Ok((cgm, meta))
    }

    /// Loads the CGM in `dir` as [`Self::load`] does, refusing one that reconstructs nothing
    /// unseen (an autoencoder only).
    pub fn load_reconstructing(&self, dir: &Path) -> Result<(Cgm, CgmMeta)> {
        let (cgm, meta) = self.load(dir)?;
        ensure!(!cgm.autoencoder_only(), "{}", serves_no_reconstruction(dir, "a reconstruction of unseen cells"));
        Ok((cgm, meta))
    }

    /// The same flags, for a child process.
    pub fn to_args(&self) -> Vec<String> {
        let name = self.sampler.to_possible_value().expect("no skipped variants").get_name().to_string();
        let (steps, device) = (self.steps.to_string(), self.device.device.to_string());
        vec!["--sampler".into(), name, "--steps".into(), steps, "--device".into(), device]
    }
}

/// The CGM a command's planners plan with: the flags of `eval`, `episode` and `render`.
#[derive(Args, Clone, Debug)]
pub struct PlanningCgmArgs {
    /// CGM checkpoint the learned policies plan with, run in this process (default: the shipped
    /// one of the --grid: models/cgm, on 8x8 models/8x8/cgm).
    #[arg(long)]
    pub cgm: Option<PathBuf>,
    #[command(flatten)]
    pub sampler: SamplerArgs,
}

impl PlanningCgmArgs {
    /// The CGM asked for, or the shipped one of `grid`, sampling as asked.
    pub fn load(&self, grid: GridSpec) -> Result<Cgm> {
        let dir = self.cgm.clone().unwrap_or_else(|| ModelSet::shipped(grid).cgm);
        Ok(self.sampler.load(&dir)?.0)
    }
}

/// Flags of `diffvas train-cgm`.
#[derive(Args, Debug)]
pub struct TrainCgmArgs {
    /// Checkpoint directory.
    #[arg(long, default_value = "checkpoints/cgm")]
    out: PathBuf,
    /// Continue the checkpoint in --out (its saved configuration wins, except step targets).
    #[arg(long)]
    resume: bool,
    /// Training configuration (JSON; unknown keys are errors). Defaults: the built-in preset.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override: autoencoder steps.
    #[arg(long)]
    ae_steps: Option<usize>,
    /// Override: denoiser steps.
    #[arg(long)]
    dn_steps: Option<usize>,
    /// Override: steps distilling the one-step student (0: none).
    #[arg(long)]
    distill_steps: Option<usize>,
    /// Train on a real dataset's train images (the first half by name) instead of the world.
    #[command(flatten)]
    real: RealDataArgs,
    #[command(flatten)]
    device: DeviceArgs,
}

pub fn train(args: TrainCgmArgs) -> Result<()> {
    let mut cfg = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("{}: invalid CGM training config", p.display()))?
        }
        None => CgmTrainingConfig::default(),
    };
    cfg.ae_steps = args.ae_steps.unwrap_or(cfg.ae_steps);
    cfg.dn_steps = args.dn_steps.unwrap_or(cfg.dn_steps);
    cfg.distill_steps = args.distill_steps.unwrap_or(cfg.distill_steps);
    if let Some(data) = args.real.data() {
        // Absolute: the checkpoint records where its data came from, for a resume elsewhere.
        let dir = std::path::absolute(data.dir()).with_context(|| format!("resolving {}", data.dir().display()))?;
        (cfg.dota, cfg.xview) = match data {
            RealData::Dota(_) => (Some(dir), None),
            RealData::Xview(_) => (None, Some(dir)),
        };
        cfg.tile = args.real.tile;
    }
    let started = std::time::Instant::now();
    let dev = args.device.device.open_autodiff()?;
    tracing::info!(device = %args.device.device, "training the CGM");
    let report = train_cgm(&cfg, &args.out, args.resume, &dev)?;
    println!(
        "{}: {} in {:.1} min (losses, first → last 10% of steps: autoencoder {:?}, denoiser {:?}, student {:?})",
        args.out.display(),
        report.checkpoint,
        started.elapsed().as_secs_f64() / 60.0,
        report.ae_loss,
        report.dn_loss,
        report.distill_loss
    );
    Ok(())
}

/// Flags of `diffvas eval-cgm`.
#[derive(Args, Debug)]
pub struct EvalCgmArgs {
    /// Checkpoint directory.
    #[arg(long, default_value = "models/cgm")]
    checkpoint: PathBuf,
    /// Observed-cell counts, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,3,5,10")]
    observed: Vec<usize>,
    /// Test scenes to use.
    #[arg(long, default_value_t = 300)]
    scenes: usize,
    /// Samples per reconstruction.
    #[arg(long, default_value_t = 4)]
    samples: usize,
    #[command(flatten)]
    sampler: SamplerArgs,
    /// Also write the table as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn world_of(meta: &CgmMeta) -> Result<World> {
    let cfg: CgmTrainingConfig =
        serde_json::from_value(meta.training.clone()).context("checkpoint's training config")?;
    Ok(World::new(WorldConfig {
        seed: cfg.world_seed,
        scenes: cfg.world_scenes,
        grid: cfg.grid(),
        cell_px: cfg.cell_px as u32,
        appearance: cfg.appearance,
    }))
}

/// Why the autoencoder-only CGM in `dir` (no denoiser trained) cannot give `needs`: what it
/// serves instead, and the command that trains its denoiser.
pub fn serves_no_reconstruction(dir: &Path, needs: &str) -> String {
    format!(
        "the CGM at {0} is an autoencoder only (no denoiser trained): it serves the full view and no-cgm, not {needs} \
         (train its denoiser: `diffvas train-cgm --resume --out {0} --dn-steps 8000`)",
        dir.display()
    )
}

pub fn eval(args: EvalCgmArgs) -> Result<()> {
    let (cgm, meta) = args.sampler.load_reconstructing(&args.checkpoint)?;
    let world = world_of(&meta)?;
    let train: Vec<_> = world.split(Split::Train).take(300).map(|i| world.gridded(i)).collect();
    let test: Vec<_> = world.split(Split::Test).take(args.scenes).map(|i| world.gridded(i)).collect();
    let probe = TerrainProbe::fit(&cgm, &train);
    let rows = evaluate_quality(&cgm, &probe, &test, &args.observed, args.samples, 0);
    println!(
        "checkpoint {}, sampler {} — unobserved cells of {} test scenes (MSE in whitened latent units)",
        meta.id,
        cgm.sampler(),
        test.len()
    );
    print!("{}", format_quality(&rows));
    if let Some(p) = &args.json {
        crate::json::write_json(p, &rows)?;
    }
    Ok(())
}

/// Flags of `diffvas reconstruct`.
#[derive(Args, Debug)]
pub struct ReconstructArgs {
    /// Checkpoint directory.
    #[arg(long, default_value = "models/cgm")]
    checkpoint: PathBuf,
    /// Scene index in the checkpoint's world.
    #[arg(long, default_value_t = 0)]
    seed: usize,
    /// Observed cells, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0,12,24")]
    observed: Vec<usize>,
    /// Samples to draw.
    #[arg(long, default_value_t = 4)]
    samples: usize,
    #[command(flatten)]
    sampler: SamplerArgs,
    /// Output PNG.
    #[arg(long, default_value = "recon.png")]
    out: PathBuf,
}

pub fn reconstruct(args: ReconstructArgs) -> Result<()> {
    let (cgm, meta) = args.sampler.load_reconstructing(&args.checkpoint)?;
    let world = world_of(&meta)?;
    ensure!(args.seed < world.config.scenes, "--seed {} beyond the world's {} scenes", args.seed, world.config.scenes);
    let n = cgm.grid.cells();
    ensure!(args.observed.iter().all(|&c| c < n), "observed cells must be below {n}");
    let scene = world.gridded(args.seed);
    let img = reconstruction_panel(&cgm, &scene, &args.observed, args.samples, 4);
    img.save(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    println!("{}: observed | {} samples | uncertainty | truth ({})", args.out.display(), args.samples, scene.name);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffvas_common::nn::device::DeviceChoice;

    /// The golden check of the shipped CGM: on 100 test scenes with 5 cells seen, its samples'
    /// latent MSE on the unseen cells stays well below the mean reconstruction's (0.58 vs 1.05 in
    /// `docs/cgm-quality.json`): a change that loses what the CGM learnt fails here.
    #[test]
    fn golden_the_shipped_cgm_reconstructs_better_than_the_mean() {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/cgm");
        let (cgm, meta) = SamplerArgs::default().load(&shipped).unwrap();
        let world = world_of(&meta).unwrap();
        let train: Vec<_> = world.split(Split::Train).take(100).map(|i| world.gridded(i)).collect();
        let test: Vec<_> = world.split(Split::Test).take(100).map(|i| world.gridded(i)).collect();
        let rows = evaluate_quality(&cgm, &TerrainProbe::fit(&cgm, &train), &test, &[5], 2, 0);
        let (ours, mean) = (rows[0].cgm.latent_mse, rows[0].mean.latent_mse);
        println!("5 cells seen, 100 test scenes: latent MSE {ours:.3}, the mean reconstruction {mean:.3}");
        assert!(ours < 0.8 * mean, "latent MSE {ours:.3} vs the mean's {mean:.3}");
    }

    #[test]
    fn auto_picks_the_shipped_student_and_the_flags_pass_to_a_child_unchanged() {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/cgm");
        let (cgm, _) = SamplerArgs::default().load(&shipped).unwrap();
        assert_eq!(cgm.sampler(), Sampler::Distilled);
        let ddim = SamplerArgs { sampler: SamplerChoice::Ddim, steps: 3, ..SamplerArgs::default() };
        assert_eq!(ddim.load(&shipped).unwrap().0.sampler(), Sampler::Ddim { steps: 3 });
        assert_eq!(ddim.to_args(), ["--sampler", "ddim", "--steps", "3", "--device", "cpu"]);
        let mean = SamplerArgs { sampler: SamplerChoice::DistilledMean, ..SamplerArgs::default() };
        assert_eq!(mean.to_args()[1], "distilled-mean");
        let on_gpu = SamplerArgs { device: DeviceArgs { device: DeviceChoice::Cuda(1) }, ..SamplerArgs::default() };
        assert_eq!(on_gpu.to_args()[4..], ["--device", "cuda:1"]);
    }
}
