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

/// Logs every process of the run joining or leaving while it is held.
pub struct Members {
    _sub: Subscriber<()>,
}

/// Starts logging the run's joins and departures.
pub async fn watch_members(session: &Session, keys: &Keys) -> Result<Members, TransportError> {
    let sub = session
        .liveliness()
        .declare_subscriber(keys.alive_any())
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
        .map_err(ctx("watching the run's members"))?;
    Ok(Members { _sub: sub })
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
