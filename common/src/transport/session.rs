//! Joining the Zenoh network.

use serde::{Deserialize, Serialize};

use super::error::{TransportError, ctx};

/// Zenoh's node kinds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Meshes with other peers (the default: no router needed).
    #[default]
    Peer,
    /// Connects to one router.
    Client,
    /// Forwards for clients.
    Router,
}

/// Where a process listens and what it connects to.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Endpoints {
    /// Node kind.
    pub mode: Mode,
    /// Endpoints to connect to, e.g. `tcp/10.0.0.5:7447`.
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447` (`:0` picks a free port).
    pub listen: Vec<String>,
    /// Discover peers by UDP multicast (off for tests and most clusters: explicit endpoints).
    pub multicast_scouting: bool,
}

impl Endpoints {
    /// A peer listening on an ephemeral loopback port, scouting off: for tests and local runs.
    pub fn loopback_listener() -> Self {
        Endpoints { listen: vec!["tcp/127.0.0.1:0".into()], ..Endpoints::default() }
    }

    /// A peer connecting to `locators`, listening nowhere, scouting off.
    pub fn connecting_to(locators: &[String]) -> Self {
        Endpoints { connect: locators.to_vec(), ..Endpoints::default() }
    }

    /// A peer connecting to `locators` and listening on an ephemeral loopback port: peers do
    /// not route for each other, so each one others must reach listens, and gossip passes its
    /// address on.
    pub fn loopback_peer_of(locators: &[String]) -> Self {
        Endpoints { listen: vec!["tcp/127.0.0.1:0".into()], connect: locators.to_vec(), ..Endpoints::default() }
    }
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).expect("strings serialise")
}

/// Opens a session as `ep` says.
pub async fn open(ep: &Endpoints) -> Result<zenoh::Session, TransportError> {
    let mut c = zenoh::Config::default();
    let mode = match ep.mode {
        Mode::Peer => "\"peer\"",
        Mode::Client => "\"client\"",
        Mode::Router => "\"router\"",
    };
    c.insert_json5("mode", mode).map_err(ctx("setting the mode"))?;
    c.insert_json5("connect/endpoints", &json_list(&ep.connect)).map_err(ctx("setting connect endpoints"))?;
    c.insert_json5("listen/endpoints", &json_list(&ep.listen)).map_err(ctx("setting listen endpoints"))?;
    c.insert_json5("scouting/multicast/enabled", if ep.multicast_scouting { "true" } else { "false" })
        .map_err(ctx("setting multicast scouting"))?;
    zenoh::open(c).await.map_err(ctx("opening a session"))
}

/// The locators a session actually listens on (ports resolved), to hand to connectors.
pub async fn listening_locators(session: &zenoh::Session) -> Vec<String> {
    session.info().locators().await.into_iter().map(|l| l.to_string()).collect()
}
