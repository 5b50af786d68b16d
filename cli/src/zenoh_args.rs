//! Network flags shared by every role command.

use clap::{Args, ValueEnum};
use diffvas_common::transport::{Endpoints, Mode};

/// How a process joins the Zenoh network.
#[derive(Args, Debug, Clone)]
pub struct ZenohArgs {
    /// Run name: processes of one run share `diffvas/<run>/…` keys.
    #[arg(long, default_value = "default")]
    pub run: String,
    /// Zenoh mode.
    #[arg(long, value_enum, default_value = "peer")]
    pub mode: ZenohMode,
    /// Endpoint to connect to, e.g. tcp/10.0.0.5:7447 (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Discover peers by UDP multicast instead of explicit endpoints.
    #[arg(long)]
    pub multicast_scouting: bool,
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
            mode: match a.mode {
                ZenohMode::Peer => Mode::Peer,
                ZenohMode::Client => Mode::Client,
                ZenohMode::Router => Mode::Router,
            },
            connect: a.connect.clone(),
            listen: a.listen.clone(),
            multicast_scouting: a.multicast_scouting,
        }
    }
}
