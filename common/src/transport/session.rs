//! Joining the Zenoh network.

use std::path::PathBuf;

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

/// Where a process listens and what it connects to: a Zenoh config file (json5) if given,
/// with the fields set here on top of it.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Endpoints {
    /// A Zenoh configuration file (json5: TLS, access control, timeouts, …) to start from.
    pub config_file: Option<PathBuf>,
    /// Node kind (`None`: the file's, else peer).
    pub mode: Option<Mode>,
    /// Endpoints to connect to, e.g. `tcp/10.0.0.5:7447` (empty: the file's, else none).
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447` (`:0` picks a free port; empty: the
    /// file's, else none).
    pub listen: Vec<String>,
    /// Discover peers by UDP multicast (off for tests and most clusters: explicit endpoints;
    /// with a file and this unset, the file decides).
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

/// The Zenoh configuration `ep` describes.
pub fn zenoh_config(ep: &Endpoints) -> Result<zenoh::Config, TransportError> {
    let mut c = match &ep.config_file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| TransportError::new(format!("reading the Zenoh config {}", path.display()), e))?,
        None => zenoh::Config::default(),
    };
    let from_file = ep.config_file.is_some();
    if let Some(mode) = ep.mode {
        let mode = match mode {
            Mode::Peer => "\"peer\"",
            Mode::Client => "\"client\"",
            Mode::Router => "\"router\"",
        };
        c.insert_json5("mode", mode).map_err(ctx("setting the mode"))?;
    }
    if !from_file || !ep.connect.is_empty() {
        c.insert_json5("connect/endpoints", &json_list(&ep.connect)).map_err(ctx("setting connect endpoints"))?;
    }
    if !from_file || !ep.listen.is_empty() {
        c.insert_json5("listen/endpoints", &json_list(&ep.listen)).map_err(ctx("setting listen endpoints"))?;
    }
    if !from_file || ep.multicast_scouting {
        c.insert_json5("scouting/multicast/enabled", if ep.multicast_scouting { "true" } else { "false" })
            .map_err(ctx("setting multicast scouting"))?;
    }
    Ok(c)
}

/// Opens a session as `ep` says.
pub async fn open(ep: &Endpoints) -> Result<zenoh::Session, TransportError> {
    zenoh::open(zenoh_config(ep)?).await.map_err(ctx("opening a session"))
}

/// The locators a session actually listens on (ports resolved), to hand to connectors.
pub async fn listening_locators(session: &zenoh::Session) -> Vec<String> {
    session.info().locators().await.into_iter().map(|l| l.to_string()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped `deploy/zenoh/{,secure/}*.json5` files load, and flags override what they set.
    #[test]
    fn the_deploy_configs_load_and_flags_override_them() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/zenoh");
        let mut files: Vec<PathBuf> = [dir.to_string(), format!("{dir}/secure")]
            .iter()
            .flat_map(|d| std::fs::read_dir(d).unwrap().map(|e| e.unwrap().path()))
            .filter(|p| p.extension().is_some_and(|x| x == "json5"))
            .collect();
        files.sort();
        assert!(files.len() >= 4, "{files:?}");
        for f in &files {
            let ep = Endpoints { config_file: Some(f.clone()), ..Endpoints::default() };
            zenoh_config(&ep).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        }
        let client = Endpoints {
            config_file: Some(PathBuf::from(dir).join("client.json5")),
            connect: vec!["tcp/10.1.2.3:7447".into()],
            ..Endpoints::default()
        };
        let c = zenoh_config(&client).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"", "the file's mode stays");
        assert_eq!(c.get_json("connect/endpoints").unwrap(), "[\"tcp/10.1.2.3:7447\"]", "the flag wins");
        let missing = Endpoints { config_file: Some("/nonexistent/z.json5".into()), ..Endpoints::default() };
        assert!(zenoh_config(&missing).unwrap_err().to_string().contains("/nonexistent/z.json5"));
    }
}
