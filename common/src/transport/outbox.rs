//! A typed publisher: messages of one type out on one key, with `CongestionControl::Block`
//! (trajectories and evaluations must not vanish under load, as they would with Zenoh's
//! default `Drop`). Each put carries its [`crate::msg::Stamp`], so receivers see what was lost.

use std::{
    marker::PhantomData,
    sync::atomic::{AtomicU64, Ordering},
};

use zenoh::{Session, pubsub::Publisher, qos::CongestionControl};

use super::{
    error::{TransportError, ctx},
    sequence::Stamper,
};
use crate::{
    keys::Keys,
    msg::{Message, encode},
};

/// Publishes messages of type `M` on one key.
pub struct Outbox<M> {
    publisher: Publisher<'static>,
    stamper: Stamper,
    unmatched: AtomicU64,
    _m: PhantomData<fn(M)>,
}

impl<M: Message> Outbox<M> {
    /// Declares the publisher on `key` (e.g. `Keys::trajectories(id)`), signing with `keys`'
    /// secret where the run has one.
    pub async fn declare(session: &Session, keys: &Keys, key: String) -> Result<Self, TransportError> {
        let publisher = session
            .declare_publisher(key)
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(ctx("declaring a publisher"))?;
        Ok(Outbox { publisher, stamper: Stamper::new(keys), unmatched: AtomicU64::new(0), _m: PhantomData })
    }

    /// Publishes `m`. With nobody subscribed (e.g. the learner restarting) Zenoh drops it at
    /// once, so nothing piles up; such puts are counted ([`Outbox::unmatched`]).
    pub async fn put(&self, m: &M) -> Result<(), TransportError> {
        if !self.publisher.matching_status().await.map_err(ctx("asking for subscribers"))?.matching() {
            self.unmatched.fetch_add(1, Ordering::Relaxed);
        }
        let payload = encode(m);
        let stamp = self.stamper.next(self.publisher.key_expr().as_str(), &payload);
        self.publisher
            .put(payload)
            .attachment(stamp)
            .await
            .map_err(|e| TransportError::new(format!("publishing a {}", M::NAME), e))
    }

    /// Messages published while nobody was subscribed (lost, by design: bounded memory).
    pub fn unmatched(&self) -> u64 {
        self.unmatched.load(Ordering::Relaxed)
    }
}
