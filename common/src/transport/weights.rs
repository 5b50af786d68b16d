//! Policy weights. The learner's [`WeightsOut`] publishes every new version (from a task:
//! `Block` puts can wait) and answers queries with the newest, for actors that start late.
//! [`WeightsIn`] follows them: samples land in a bounded ring, a task decodes each and hands
//! every arrival, in order, to the actor's feed; the actor decides whether each fits and is
//! newer (`msg::validate`, `msg::weights`). Checking every arrival rather than keeping the
//! highest version seen means one message with an absurd version, or a hostile one arriving
//! after the learner's, cannot hide the real weights.

use std::{
    sync::{
        Arc,
        atomic::{AtomicU64, Ordering},
    },
    time::Duration,
};

use tokio::sync::{mpsc, watch};
use zenoh::{Session, qos::CongestionControl, query::ConsolidationMode};

use super::{
    error::{TransportError, ctx},
    inbox::{Inbox, Refusal, open},
    refusals::Refusals,
    sequence::{Sequences, Stamper},
    tasks::AbortOnDrop,
};
use crate::{
    auth::RunSecret,
    keys::Keys,
    msg::{Message, PolicyWeights, decode},
};

/// Learner side: the encoded newest version, published and served.
pub struct WeightsOut {
    _tasks: AbortOnDrop,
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
        let stamper = Stamper::new(keys);
        let publishing = tokio::spawn(async move {
            loop {
                let bytes = rx.borrow_and_update().clone();
                let stamp = stamper.next(publisher.key_expr().as_str(), &bytes);
                if let Err(e) = publisher.put(bytes.as_ref().clone()).attachment(stamp).await {
                    tracing::warn!(error = %e, "publishing weights failed");
                }
                if rx.changed().await.is_err() {
                    break;
                }
            }
        });
        let key = keys.weights();
        // Replies are stamped (and signed) too, on a sequence of their own.
        let replies = Stamper::new(keys);
        let serving = tokio::spawn(async move {
            while let Ok(q) = queryable.recv_async().await {
                let bytes = newest.borrow().as_ref().clone();
                let stamp = replies.next(&key, &bytes);
                if let Err(e) = q.reply(key.clone(), bytes).attachment(stamp).await {
                    tracing::debug!(error = %e, "weights reply failed");
                }
            }
        });
        Ok(WeightsOut { _tasks: AbortOnDrop(vec![publishing, serving]) })
    }
}

/// Decoded weights in arrival order, for the one policy that follows them: only the policy
/// knows the version it holds, so it checks each ([`crate::msg::validate::weights`]) before a
/// network can be built from it.
pub type WeightsFeed = mpsc::Receiver<Arc<PolicyWeights>>;

/// Arrivals the feed holds before the newest waits beside it.
const FEED_CAPACITY: usize = 16;

/// Actor side: the subscription and the task that decodes arrivals into the feed.
pub struct WeightsIn {
    /// Undecodable, unstamped or replayed weights messages, per sender.
    pub refusals: Arc<Refusals>,
    /// Arrivals passed over because the feed was full and a newer one came (the policy was
    /// busy: an evaluator's round); the newest always waits for room, so the learner's last
    /// version, which nothing follows, is never the one passed over.
    pub skipped: Arc<AtomicU64>,
    /// The publications' sequence: gaps are weights Zenoh lost on the way.
    pub sequences: Arc<Sequences>,
    /// Arrivals overwritten in the subscription's ring before they were read.
    pub unread: Arc<AtomicU64>,
    _task: AbortOnDrop,
}

impl WeightsIn {
    /// Follows the run's weights: the subscription, plus queries to the learner every `retry`
    /// until its queryable answers. Every decoded arrival goes to the feed in order, so the
    /// receiver checks each one (a hostile arrival cannot hide the learner's by coming later).
    pub async fn follow(
        session: &Session,
        keys: &Keys,
        retry: Duration,
    ) -> Result<(Self, WeightsFeed), TransportError> {
        let inbox = Inbox::<PolicyWeights>::subscribe(session, keys, keys.weights(), FEED_CAPACITY).await?;
        let (sequences, unread) = (inbox.sequences.clone(), inbox.dropped());
        let (tx, feed) = mpsc::channel(FEED_CAPACITY);
        let refusals = Arc::new(Refusals::default());
        let skipped = Arc::new(AtomicU64::new(0));
        let mut handoff =
            Handoff { feed: tx.clone(), newest: None, refusals: refusals.clone(), skipped: skipped.clone() };
        let (session, key) = (session.clone(), keys.weights());
        let secret = keys.secret().cloned();
        let task = tokio::spawn(async move {
            // Until the learner's queryable has answered once, ask it every `retry` (an actor
            // that starts late misses earlier publications); arrivals on the subscription are
            // passed on meanwhile, but do not end the asking: they may not be the learner's.
            let mut answered = false;
            while !answered {
                let ask = ask_learner(&session, secret.as_deref(), &key, retry);
                tokio::pin!(ask);
                let replies = loop {
                    tokio::select! {
                        (peer, w) = inbox.recv(Ok) => handoff.offer(&peer, w),
                        Ok(room) = tx.reserve(), if handoff.newest.is_some() => handoff.send(room),
                        replies = &mut ask => break replies,
                    }
                };
                answered = !replies.is_empty();
                replies.into_iter().for_each(|w| handoff.offer("learner", w));
                if !answered {
                    tokio::time::sleep(retry).await;
                }
            }
            loop {
                tokio::select! {
                    (peer, w) = inbox.recv(Ok) => handoff.offer(&peer, w),
                    Ok(room) = tx.reserve(), if handoff.newest.is_some() => handoff.send(room),
                }
            }
        });
        Ok((WeightsIn { refusals, skipped, sequences, unread, _task: AbortOnDrop(vec![task]) }, feed))
    }
}

/// Hands decoded arrivals to the feed in order; when it is full the newest waits beside it
/// (replacing, and counting as skipped, an older one waiting) until the policy makes room.
struct Handoff {
    feed: mpsc::Sender<Arc<PolicyWeights>>,
    newest: Option<Arc<PolicyWeights>>,
    refusals: Arc<Refusals>,
    skipped: Arc<AtomicU64>,
}

impl Handoff {
    fn offer(&mut self, peer: &str, w: Result<PolicyWeights, Refusal>) {
        let w = match w {
            Ok(w) => Arc::new(w),
            Err(e) => return self.refusals.refuse(peer, PolicyWeights::NAME, &e),
        };
        if self.newest.is_none() {
            match self.feed.try_send(w) {
                Err(mpsc::error::TrySendError::Full(w)) => self.newest = Some(w),
                // Sent, or nobody follows any more.
                Ok(()) | Err(mpsc::error::TrySendError::Closed(_)) => {}
            }
        } else {
            self.newest = Some(w);
            self.skipped.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn send(&mut self, room: mpsc::Permit<'_, Arc<PolicyWeights>>) {
        if let Some(w) = self.newest.take() {
            room.send(w);
        }
    }
}

/// One query of the learner's weights queryable: its replies, verified with the run's secret
/// and decoded (none when it is not up).
async fn ask_learner(
    session: &Session,
    secret: Option<&RunSecret>,
    key: &str,
    timeout: Duration,
) -> Vec<Result<PolicyWeights, Refusal>> {
    let Ok(replies) = session.get(key).consolidation(ConsolidationMode::None).timeout(timeout).await else {
        return Vec::new();
    };
    let mut got = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(s) = reply.result() {
            got.push(open::<PolicyWeights>(secret, s).and_then(|(_, payload)| Ok(decode(&payload)?)));
        }
    }
    got
}
