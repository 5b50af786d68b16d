//! A typed subscription: the callback keeps the newest `capacity` samples in a [`Ring`] that
//! counts what it drops ([`Inbox::dropped`]), and [`Inbox::recv`] checks each one's stamp, size-checks,
//! decodes it and checks it against what the receiver expects on the receiving task.

use std::{marker::PhantomData, sync::Arc};

use zenoh::{Session, pubsub::Subscriber, sample::Sample};

use super::{
    error::{TransportError, ctx},
    ring::Ring,
    sequence::{Sequences, open_stamp},
};
use crate::{
    auth::RunSecret,
    keys::{Keys, last_chunk},
    msg::{Message, MsgError, Stamp, decode, validate},
};

/// Why an arrival was refused before anything could use it.
#[derive(Debug, thiserror::Error)]
pub enum Refusal {
    /// Not a valid message of the expected type.
    #[error(transparent)]
    Msg(#[from] MsgError),
    /// Its stamp is missing, undecodable, not signed with the run's secret, or replayed.
    #[error("{0}")]
    Sequence(String),
    /// It does not fit what the receiver expects.
    #[error(transparent)]
    Invalid(#[from] validate::Refusal),
}

/// Messages of type `M` arriving on one key expression, newest kept when the reader lags.
pub struct Inbox<M> {
    _sub: Subscriber<()>,
    ring: Arc<Ring<Sample>>,
    /// The senders' sequences (gaps, restarts).
    pub sequences: Arc<Sequences>,
    secret: Option<Arc<RunSecret>>,
    _m: PhantomData<fn() -> M>,
}

impl<M: Message> Inbox<M> {
    /// Subscribes to `key`, keeping at most `capacity` unread samples; arrivals must verify
    /// with `keys`' secret, where the run has one.
    pub async fn subscribe(
        session: &Session,
        keys: &Keys,
        key: String,
        capacity: usize,
    ) -> Result<Self, TransportError> {
        let ring = Arc::new(Ring::new(capacity));
        let into = ring.clone();
        let sub = session
            .declare_subscriber(key)
            .callback(move |s: Sample| into.push(s))
            .await
            .map_err(ctx("declaring a subscriber"))?;
        Ok(Inbox { _sub: sub, ring, sequences: Arc::default(), secret: keys.secret().cloned(), _m: PhantomData })
    }

    /// Arrivals dropped unread because the reader lagged (the oldest make room), a count that
    /// stays readable after the inbox has moved into its reader.
    pub fn dropped(&self) -> Arc<std::sync::atomic::AtomicU64> {
        self.ring.dropped_counter()
    }

    /// The next message as `check` makes it when it arrives (a [`validate`] check against
    /// what the receiver expects: a [`validate::Validated`] message), and the last chunk of its key (its
    /// sender's id). It waits for as long as the subscription lives.
    pub async fn recv<T>(&self, check: impl FnOnce(M) -> Result<T, validate::Refusal>) -> (String, Result<T, Refusal>) {
        let s = self.ring.pop().await;
        let sender = last_chunk(s.key_expr().as_str()).to_string();
        let m = open::<M>(self.secret.as_deref(), &s).and_then(|(stamp, payload)| {
            self.sequences.observe(&sender, &stamp).map_err(Refusal::Sequence)?;
            Ok(check(decode(&payload)?)?)
        });
        (sender, m)
    }
}

/// An arrival's payload, refused if it is over `M::MAX_BYTES` before it is copied or hashed,
/// and its stamp, opened and (where the run has a secret) verified: what every stamped
/// arrival goes through before its sender's sequence or the decoder sees it.
pub(crate) fn open<'a, M: Message>(
    secret: Option<&RunSecret>,
    sample: &'a Sample,
) -> Result<(Stamp, std::borrow::Cow<'a, [u8]>), Refusal> {
    let len = sample.payload().len();
    if len > M::MAX_BYTES {
        return Err(MsgError::TooLarge { name: M::NAME, len, max: M::MAX_BYTES }.into());
    }
    let payload = sample.payload().to_bytes();
    let stamp =
        open_stamp(secret, sample.key_expr().as_str(), &payload, sample.attachment()).map_err(Refusal::Sequence)?;
    Ok((stamp, payload))
}

/// Decodes `payload`, refusing an oversized one before copying it.
pub(crate) fn decode_payload<M: Message>(payload: &zenoh::bytes::ZBytes) -> Result<M, MsgError> {
    let len = payload.len();
    if len > M::MAX_BYTES {
        return Err(MsgError::TooLarge { name: M::NAME, len, max: M::MAX_BYTES });
    }
    decode(&payload.to_bytes())
}
