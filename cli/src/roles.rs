//! The roles as commands (`diffvas actor`, `diffvas evaluator`, `diffvas learner`,
//! `diffvas diffusion-worker`), for runs spread over several machines; `diffvas train` starts
//! them for one machine.

use std::{
    future::Future,
    path::{Path, PathBuf},
    time::Duration,
};

use anyhow::{Context, Result};
use clap::Args;
use diffvas_actor::{
    evaluator,
    service::{ActorConfig, run as run_actor},
};
use diffvas_common::config::TrainConfig;
use diffvas_common::transport::Session;
use diffvas_diffusion_worker::{
    batch_size,
    cgm::read_meta,
    service::{self, WorkerConfig},
};
use diffvas_lab::{cgm::SamplerArgs, device::DeviceArgs};
use diffvas_learner::service::{LearnerConfig, run as run_learner};
use serde::Serialize;

use crate::zenoh_args::ZenohArgs;

/// Flags of `diffvas actor` and `diffvas evaluator`.
#[derive(Args, Debug)]
pub struct ActorArgs {
    /// Instance id (unique per run; `actor-N`, or `evaluator-N` for the evaluator).
    #[arg(long)]
    id: Option<String>,
    /// Training configuration (TOML); the run's defaults if absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seed of this actor's episodes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// Flags of `diffvas learner`.
#[derive(Args, Debug)]
pub struct LearnerArgs {
    /// Instance id.
    #[arg(long, default_value = "learner-0")]
    id: String,
    /// Training configuration (TOML); the defaults if absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Checkpoint directory.
    #[arg(long, default_value = "runs/policy")]
    out: PathBuf,
    /// Continue from the checkpoint in --out.
    #[arg(long)]
    resume: bool,
    /// The CGM checkpoint the workers serve (only its cgm.json is read, for the latent width).
    #[arg(long, default_value = "models/cgm")]
    cgm: PathBuf,
    #[command(flatten)]
    device: DeviceArgs,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// The configuration in `path`, or the defaults.
pub fn load_config(path: Option<&Path>) -> Result<TrainConfig> {
    match path {
        Some(p) => Ok(TrainConfig::load(p)?),
        None => Ok(TrainConfig::default()),
    }
}

/// Runs one role process: joins the network as `zenoh` says, runs `role` with the session
/// until it returns (roles stop on SIGINT/SIGTERM), leaves, and prints the final stats as
/// one JSON line.
pub fn run_role<T, E, Fut>(zenoh: &ZenohArgs, role: impl FnOnce(Session) -> Fut) -> Result<()>
where
    T: Serialize,
    E: Into<anyhow::Error>,
    Fut: Future<Output = Result<T, E>>,
{
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    rt.block_on(async {
        let session = diffvas_common::transport::open(&zenoh.into()).await?;
        let stats = role(session.clone()).await.map_err(Into::into)?;
        session.close().await.map_err(|e| anyhow::anyhow!("zenoh close: {e}"))?;
        println!("{}", serde_json::to_string(&stats)?);
        Ok(())
    })
}

fn actor_config(args: &ActorArgs, default_id: &str) -> Result<ActorConfig> {
    Ok(ActorConfig {
        id: args.id.clone().unwrap_or_else(|| default_id.to_string()),
        keys: args.zenoh.keys()?,
        train: load_config(args.config.as_deref())?,
        seed: args.seed,
    })
}

pub fn actor(args: ActorArgs) -> Result<()> {
    let cfg = actor_config(&args, "actor-0")?;
    run_role(&args.zenoh, |session| run_actor(session, cfg, shutdown_signal()))
}

pub fn evaluator(args: ActorArgs) -> Result<()> {
    let cfg = actor_config(&args, "evaluator-0")?;
    run_role(&args.zenoh, |session| evaluator::run(session, cfg, shutdown_signal()))
}

pub fn learner(args: LearnerArgs) -> Result<()> {
    let meta = read_meta(&args.cgm).with_context(|| "the learner needs the CGM's cgm.json (--cgm)".to_string())?;
    let cfg = LearnerConfig {
        id: args.id.clone(),
        keys: args.zenoh.keys()?,
        train: load_config(args.config.as_deref())?,
        dir: args.out.clone(),
        resume: args.resume,
        latent_dim: meta.autoencoder.latent_dim,
        queue: 4096,
        final_eval_timeout: Duration::from_secs(600),
        device: args.device.device,
    };
    run_role(&args.zenoh, |session| run_learner(session, cfg, shutdown_signal()))
}
/// A worker's largest batch: measured, or given.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MaxBatch {
    /// Measured at start ([`batch_size::calibrate`]).
    Auto,
    /// This many requests.
    Fixed(usize),
}

impl std::str::FromStr for MaxBatch {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(MaxBatch::Auto),
            n => match n.parse::<usize>() {
                Ok(n) if n >= 1 => Ok(MaxBatch::Fixed(n)),
                _ => Err(format!("{n:?}: expected `auto` or a batch size >= 1")),
            },
        }
    }
}

/// Flags of `diffvas diffusion-worker`.
#[derive(Args, Debug)]
pub struct WorkerArgs {
    /// Checkpoint directory.
    #[arg(long, default_value = "models/cgm")]
    checkpoint: PathBuf,
    /// Instance id (unique per run).
    #[arg(long, default_value = "diffusion-worker-0")]
    id: String,
    /// Largest batch, in requests: `auto` times the model at batch sizes 1…64 (on a GPU, more
    /// while throughput still grows) before serving and takes the smallest within 90% of the
    /// best throughput.
    #[arg(long, default_value = "auto")]
    max_batch: MaxBatch,
    /// Longest a batch waits for more requests, ms.
    #[arg(long, default_value_t = 5)]
    max_wait_ms: u64,
    #[command(flatten)]
    sampler: SamplerArgs,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

pub fn worker(args: WorkerArgs) -> Result<()> {
    let (cgm, meta) = args.sampler.load(&args.checkpoint)?;
    let keys = args.zenoh.keys()?;
    let max_batch = match args.max_batch {
        MaxBatch::Auto => batch_size::calibrate(&cgm, args.sampler.device.device),
        MaxBatch::Fixed(n) => n,
    };
    let cfg = WorkerConfig {
        id: args.id.clone(),
        keys,
        max_batch,
        max_wait: Duration::from_millis(args.max_wait_ms),
        // Room for a few full batches: a GPU worker's batch can exceed the CPU's whole queue.
        queue: (4 * max_batch).max(1024),
        checkpoint: meta.id,
    };
    run_role(&args.zenoh, |session| service::run(session, cfg, cgm, shutdown_signal()))
}

/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending().await,
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term => {}
    }
    tracing::info!("shutting down");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_batch_is_auto_or_a_positive_count() {
        assert_eq!("auto".parse::<MaxBatch>(), Ok(MaxBatch::Auto));
        assert_eq!("16".parse::<MaxBatch>(), Ok(MaxBatch::Fixed(16)));
        for bad in ["0", "-3", "big", ""] {
            assert!(bad.parse::<MaxBatch>().is_err(), "{bad:?} accepted");
        }
    }
}
