//! The actor, evaluator and learner roles as commands (`diffvas actor`, `diffvas evaluator`,
//! `diffvas learner`), for runs spread over several machines; `diffvas train` starts them for
//! one machine.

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
use diffvas_common::transport::Session;
use diffvas_common::{config::TrainConfig, keys::Keys};
use diffvas_diffusion_worker::cgm::read_meta;
use diffvas_learner::service::{LearnerConfig, run as run_learner};
use serde::Serialize;

use crate::{cgm::shutdown_signal, zenoh_args::ZenohArgs};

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
        keys: Keys::new(&args.zenoh.run)?,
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
        keys: Keys::new(&args.zenoh.run)?,
        train: load_config(args.config.as_deref())?,
        dir: args.out.clone(),
        resume: args.resume,
        latent_dim: meta.autoencoder.latent_dim,
        queue: 4096,
        final_eval_timeout: Duration::from_secs(600),
    };
    run_role(&args.zenoh, |session| run_learner(session, cfg, shutdown_signal()))
}
