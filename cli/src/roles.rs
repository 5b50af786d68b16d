//! The actor and learner roles as commands (`diffvas actor`, `diffvas learner`), for runs
//! spread over several machines; `diffvas train` starts them for one machine.

use std::{
    future::Future,
    path::{Path, PathBuf},
};

use anyhow::{Context, Result};
use clap::Args;
use diffvas_actor::service::{ActorConfig, run as run_actor};
use diffvas_common::{keys::Keys, model::checkpoint::read_meta, planner::TrainConfig};
use diffvas_learner::service::{LearnerConfig, run as run_learner};
use serde::Serialize;
use zenoh::Session;

use crate::{cgm::shutdown_signal, zenoh_args::ZenohArgs};

/// Flags of `diffvas actor`.
#[derive(Args, Debug)]
pub struct ActorArgs {
    /// Instance id (unique per run).
    #[arg(long, default_value = "actor-0")]
    id: String,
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

pub fn actor(args: ActorArgs) -> Result<()> {
    let cfg = ActorConfig {
        id: args.id.clone(),
        keys: Keys::new(&args.zenoh.run)?,
        train: load_config(args.config.as_deref())?,
        seed: args.seed,
    };
    run_role(&args.zenoh, |session| run_actor(session, cfg, shutdown_signal()))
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
    };
    run_role(&args.zenoh, |session| run_learner(session, cfg, shutdown_signal()))
}
