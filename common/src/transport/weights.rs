//! Policy weights. The learner's [`WeightsOut`] publishes every new version (from a task:
//! `Block` puts can wait) and answers queries with the newest, for actors that start late.
//! [`WeightsIn`] follows them: samples land in a ring (newest kept), a task decodes each and
//! offers the newest *arrival* to the actor, which decides whether it fits and is newer
//! (`msg::validate`, `msg::weights`). Keeping arrivals rather than the highest version seen
//! means one message with an absurd version cannot hide every later real one.

use std::{sync::Arc, time::Duration};

use tokio::{sync::watch, task::JoinHandle};
use zenoh::{Session, qos::CongestionControl, query::ConsolidationMode};

use super::{
    error::{TransportError, ctx},
    inbox::{Inbox, decode_payload},
    refusals::Refusals,
};
use crate::{
    keys::Keys,
    msg::{Message, PolicyWeights},
};

/// Learner side: the encoded newest version, published and served.
pub struct WeightsOut {
    tasks: Vec<JoinHandle<()>>,
}

impl Drop for WeightsOut {
    fn drop(&mut self) {
        self.tasks.iter().for_each(JoinHandle::abort);
    }
}

impl WeightsOut {
    /// Publishes every value `newest` takes (encoded [`PolicyWeights`]), and answers weights
    /// queries with the current one.
    pub async fn declare(
        session: &Session,
        keys: &Keys,
        newest: watch::Receiver<Arc<Vec<u8>>>,
    ) -> Result<Self, TransportError> {
        let publisher = session
            .declare_publisher(keys.weights())
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(ctx("declaring the weights publisher"))?;
        let queryable =
            session.declare_queryable(keys.weights()).await.map_err(ctx("declaring the weights queryable"))?;
        let mut rx = newest.clone();
        let publishing = tokio::spawn(async move {
            loop {
                let bytes = rx.borrow_and_update().clone();
                if let Err(e) = publisher.put(bytes.as_ref().clone()).await {
                    tracing::warn!(error = %e, "publishing weights failed");
                }
                if rx.changed().await.is_err() {
                    break;
                }
            }
        });
        let key = keys.weights();
        let serving = tokio::spawn(async move {
            while let Ok(q) = queryable.recv_async().await {
                let bytes = newest.borrow().as_ref().clone();
                if let Err(e) = q.reply(key.clone(), bytes).await {
                    tracing::debug!(error = %e, "weights reply failed");
                }
            }
        });
        Ok(WeightsOut { tasks: vec![publishing, serving] })
    }
}

/// Actor side: the newest weights that arrived and decoded.
pub struct WeightsIn {
    /// Newest decoded arrival (`None` until one arrives).
    pub feed: watch::Receiver<Option<Arc<PolicyWeights>>>,
    /// Undecodable weights messages, per sender.
    pub refusals: Arc<Refusals>,
    task: JoinHandle<()>,
}

impl Drop for WeightsIn {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl WeightsIn {
    /// Follows the run's weights: the subscription, plus queries to the learner every
    /// `retry` until the first weights arrive.
    pub async fn follow(session: &Session, keys: &Keys, retry: Duration) -> Result<Self, TransportError> {
        let inbox = Inbox::<PolicyWeights>::subscribe(session, keys.weights(), 2).await?;
        let (tx, feed) = watch::channel(None::<Arc<PolicyWeights>>);
        let refusals = Arc::new(Refusals::default());
        let (session, key, r) = (session.clone(), keys.weights(), refusals.clone());
        let task = tokio::spawn(async move {
            let offer = |peer: &str, w: Result<PolicyWeights, crate::msg::MsgError>| match w {
                Ok(w) => {
                    tx.send_replace(Some(Arc::new(w)));
                }
                Err(e) => r.refuse(peer, PolicyWeights::NAME, &e),
            };
            while tx.borrow().is_none() {
                tokio::select! {
                    got = inbox.recv() => match got {
                        Some((peer, w)) => offer(&peer, w),
                        None => return,
                    },
                    replies = async { session.get(&key).consolidation(ConsolidationMode::None).timeout(retry).await } => {
                        let Ok(replies) = replies else { tokio::time::sleep(retry).await; continue };
                        while let Ok(reply) = replies.recv_async().await {
                            if let Ok(s) = reply.result() {
                                offer("learner", decode_payload::<PolicyWeights>(s.payload()));
                            }
                        }
                        if tx.borrow().is_none() {
                            tokio::time::sleep(retry).await;
                        }
                    }
                }
            }
            while let Some((peer, w)) = inbox.recv().await {
                offer(&peer, w);
            }
        });
        Ok(WeightsIn { feed, refusals, task })
    }
}
