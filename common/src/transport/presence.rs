//! Liveliness: each process holds a token while it runs; watchers see who joins and leaves.

use std::{
    collections::BTreeMap,
    sync::{Arc, Mutex},
};

use zenoh::{
    Session,
    liveliness::LivelinessToken,
    pubsub::Subscriber,
    sample::{Sample, SampleKind},
};

use super::error::{TransportError, ctx};
use crate::keys::{Keys, Role};

/// Declares the liveliness token of one process; dropping it announces the departure.
pub async fn announce(session: &Session, keys: &Keys, role: Role, id: &str) -> Result<LivelinessToken, TransportError> {
    let key = keys.alive(role, id).map_err(|e| TransportError::new("liveliness key", e.into()))?;
    session.liveliness().declare_token(key).await.map_err(ctx("declaring a liveliness token"))
}

/// Processes of the run joining or leaving while it is held: each change is logged once,
/// whatever the network does in between (Zenoh itself retries links with backoff), and
/// remembered, so that a monitor can show who has left.
pub struct Members {
    seen: Arc<Mutex<BTreeMap<String, bool>>>,
    _subs: Vec<Subscriber<()>>,
}

impl Members {
    /// Every `<role>/<id>` seen so far, and whether it is alive now.
    pub fn seen(&self) -> BTreeMap<String, bool> {
        self.seen.lock().expect("members lock").clone()
    }
}

/// Most members remembered (a flood of invented tokens cannot grow the table without bound).
const MAX_MEMBERS: usize = 4096;

/// Starts following the joins and departures of the processes of `roles`.
pub async fn watch_members(session: &Session, keys: &Keys, roles: &[Role]) -> Result<Members, TransportError> {
    let seen = Arc::new(Mutex::new(BTreeMap::new()));
    let mut subs = Vec::new();
    for role in roles {
        subs.push(watch_role(session, keys, *role, seen.clone()).await?);
    }
    Ok(Members { seen, _subs: subs })
}

async fn watch_role(
    session: &Session,
    keys: &Keys,
    role: Role,
    seen: Arc<Mutex<BTreeMap<String, bool>>>,
) -> Result<Subscriber<()>, TransportError> {
    session
        .liveliness()
        .declare_subscriber(keys.alive_role(role))
        .history(true)
        .callback(move |s: Sample| {
            let who = member_name(s.key_expr().as_str());
            let alive = s.kind() == SampleKind::Put;
            if alive {
                tracing::info!(%who, "joined");
            } else {
                tracing::info!(%who, "left");
            }
            let mut seen = seen.lock().expect("members lock");
            if seen.len() < MAX_MEMBERS || seen.contains_key(&who) {
                seen.insert(who, alive);
            }
        })
        .await
        .map_err(ctx("watching the run's members"))
}

/// `diffvas/<run>/alive/<role>/<id>` → `<role>/<id>`.
fn member_name(key: &str) -> String {
    key.splitn(4, '/').nth(3).unwrap_or_default().to_string()
}

/// Every process of the run alive now, as `<role>/<id>`: one liveliness query for all roles.
pub async fn living(session: &Session, keys: &Keys) -> Result<Vec<String>, TransportError> {
    let replies = session.liveliness().get(keys.alive_any()).await.map_err(ctx("asking who is alive"))?;
    let mut names = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(s) = reply.result() {
            names.push(member_name(s.key_expr().as_str()));
        }
    }
    Ok(names)
}

/// Ids of the processes of `role` alive now.
pub async fn alive(session: &Session, keys: &Keys, role: Role) -> Result<Vec<String>, TransportError> {
    let replies = session.liveliness().get(keys.alive_role(role)).await.map_err(ctx("asking who is alive"))?;
    let mut ids = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(s) = reply.result() {
            ids.push(crate::keys::last_chunk(s.key_expr().as_str()).to_string());
        }
    }
    Ok(ids)
}
