//! Network flags shared by every role command.

use std::{path::PathBuf, sync::Arc};

use clap::{Args, ValueEnum};
use diffvas_common::{
    auth::RunSecret,
    keys::Keys,
    transport::{Endpoints, Mode},
};

/// How a process joins the Zenoh network.
#[derive(Args, Debug, Clone)]
pub struct ZenohArgs {
    /// Run name: processes of one run share `diffvas/<run>/…` keys.
    #[arg(long, default_value = "default")]
    pub run: String,
    /// A Zenoh configuration file (json5: TLS, access control, …; `deploy/` has one per role);
    /// the flags below override what it sets.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh mode (default: the config file's, else peer).
    #[arg(long, value_enum)]
    pub mode: Option<ZenohMode>,
    /// Endpoint to connect to, e.g. tcp/10.0.0.5:7447 (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Discover peers by UDP multicast instead of explicit endpoints.
    #[arg(long)]
    pub multicast_scouting: bool,
    /// The run's secret: a file of 64 hex digits readable by its owner only (`diffvas train`
    /// makes one per run). What this process publishes is signed with it, and what it receives
    /// must verify; without one nothing is signed or checked (docs/faults.md).
    #[arg(long, value_name = "FILE", env = "DIFFVAS_RUN_SECRET_FILE")]
    pub run_secret: Option<PathBuf>,
}

impl ZenohArgs {
    /// The run's keys, with its secret when one is given.
    pub fn keys(&self) -> anyhow::Result<Keys> {
        let keys = Keys::new(&self.run)?;
        Ok(match &self.run_secret {
            Some(path) => keys.with_secret(Arc::new(RunSecret::read(path)?)),
            None => keys,
        })
    }
}

/// Zenoh node kinds.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ZenohMode {
    /// Mesh with peers.
    Peer,
    /// Connect to a router.
    Client,
    /// Route for clients.
    Router,
}

impl From<&ZenohArgs> for Endpoints {
    fn from(a: &ZenohArgs) -> Self {
        Endpoints {
            config_file: a.zenoh_config.clone(),
            mode: a.mode.map(|m| match m {
                ZenohMode::Peer => Mode::Peer,
                ZenohMode::Client => Mode::Client,
                ZenohMode::Router => Mode::Router,
            }),
            connect: a.connect.clone(),
            listen: a.listen.clone(),
            multicast_scouting: a.multicast_scouting,
        }
    }
}
