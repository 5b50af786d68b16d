//! Stats: every process answers queries on its own key `diffvas/<run>/stats/<role>/<id>`
//! with its [`RoleStats`] as JSON. Replies carry that key (not the query's wildcard), so a
//! `get` of `diffvas/<run>/stats/**` returns one reply per process instead of one merged.

use std::{sync::Arc, time::Duration};

use zenoh::{
    Session,
    query::{ConsolidationMode, QueryTarget},
};

use super::{
    error::{TransportError, ctx},
    tasks::AbortOnDrop,
};
use crate::msg::{MAX_STATS_BYTES, RoleStats};

/// The task answering stats queries; dropping it stops answering.
pub struct StatsServer {
    _task: AbortOnDrop,
}

/// Answers queries on `key` with `snapshot()`, from a task (the queryable's channel only
/// holds the queries).
pub async fn serve_stats(
    session: &Session,
    key: String,
    snapshot: impl Fn() -> RoleStats + Send + Sync + 'static,
) -> Result<StatsServer, TransportError> {
    let queryable = session.declare_queryable(key.clone()).await.map_err(ctx("declaring the stats queryable"))?;
    let snapshot = Arc::new(snapshot);
    let task = tokio::spawn(async move {
        while let Ok(q) = queryable.recv_async().await {
            let json = serde_json::to_vec(&snapshot()).expect("stats serialise");
            if let Err(e) = q.reply(key.clone(), json).await {
                tracing::debug!(error = %e, "stats reply failed");
            }
        }
    });
    Ok(StatsServer { _task: AbortOnDrop(vec![task]) })
}

/// Every process's stats under `selector` (e.g. `Keys::stats_any()`), replies gathered for at
/// most `timeout`; unreadable replies are skipped.
pub async fn query_stats(
    session: &Session,
    selector: &str,
    timeout: Duration,
) -> Result<Vec<RoleStats>, TransportError> {
    let replies = session
        .get(selector)
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(timeout)
        .await
        .map_err(ctx("querying stats"))?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        if sample.payload().len() > MAX_STATS_BYTES {
            continue;
        }
        if let Ok(s) = serde_json::from_slice::<RoleStats>(&sample.payload().to_bytes()) {
            out.push(s);
        }
    }
    out.sort_by(|a, b| (&a.role, &a.id).cmp(&(&b.role, &b.id)));
    Ok(out)
}
