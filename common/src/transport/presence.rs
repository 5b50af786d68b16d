//! Liveliness: each process holds a token while it runs; watchers see who joins and leaves.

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

/// Logs processes of the run joining or leaving while it is held: one line per process per
/// change, whatever the network does in between (Zenoh itself retries links with backoff).
pub struct Members {
    _subs: Vec<Subscriber<()>>,
}

/// Starts logging the joins and departures of the processes of `roles`.
pub async fn watch_members(session: &Session, keys: &Keys, roles: &[Role]) -> Result<Members, TransportError> {
    let mut subs = Vec::new();
    for role in roles {
        subs.push(watch_role(session, keys, *role).await?);
    }
    Ok(Members { _subs: subs })
}

async fn watch_role(session: &Session, keys: &Keys, role: Role) -> Result<Subscriber<()>, TransportError> {
    session
        .liveliness()
        .declare_subscriber(keys.alive_role(role))
        .history(true)
        .callback(|s: Sample| {
            // `diffvas/<run>/alive/<role>/<id>` → `<role>/<id>`.
            let who = s.key_expr().as_str().splitn(4, '/').nth(3).unwrap_or_default().to_string();
            match s.kind() {
                SampleKind::Put => tracing::info!(%who, "joined"),
                SampleKind::Delete => tracing::info!(%who, "left"),
            }
        })
        .await
        .map_err(ctx("watching the run's members"))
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
