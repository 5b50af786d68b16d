//! A typed subscription: Zenoh's ring handler keeps the newest `capacity` samples (the
//! callback only stores them), and [`Inbox::recv`] size-checks and decodes each on the
//! receiving task.

use std::marker::PhantomData;

use zenoh::{Session, handlers::RingChannel, handlers::RingChannelHandler, pubsub::Subscriber, sample::Sample};

use super::error::{TransportError, ctx};
use crate::{
    keys::last_chunk,
    msg::{Message, MsgError, decode},
};

/// Messages of type `M` arriving on one key expression, newest kept when the reader lags.
pub struct Inbox<M> {
    sub: Subscriber<RingChannelHandler<Sample>>,
    _m: PhantomData<fn() -> M>,
}

impl<M: Message> Inbox<M> {
    /// Subscribes to `key`, keeping at most `capacity` unread samples.
    pub async fn subscribe(session: &Session, key: String, capacity: usize) -> Result<Self, TransportError> {
        let sub = session
            .declare_subscriber(key)
            .with(RingChannel::new(capacity.max(1)))
            .await
            .map_err(ctx("declaring a subscriber"))?;
        Ok(Inbox { sub, _m: PhantomData })
    }

    /// The next message and the last chunk of its key (its sender's id); `None` once the
    /// subscription has closed.
    pub async fn recv(&self) -> Option<(String, Result<M, MsgError>)> {
        let s = self.sub.recv_async().await.ok()?;
        Some((last_chunk(s.key_expr().as_str()).to_string(), decode_sample(&s)))
    }
}

/// Decodes a sample's payload, refusing an oversized one before copying it.
pub(crate) fn decode_sample<M: Message>(s: &Sample) -> Result<M, MsgError> {
    decode_payload(s.payload())
}

/// Decodes `payload`, refusing an oversized one before copying it.
pub(crate) fn decode_payload<M: Message>(payload: &zenoh::bytes::ZBytes) -> Result<M, MsgError> {
    let len = payload.len();
    if len > M::MAX_BYTES {
        return Err(MsgError::TooLarge { name: M::NAME, len, max: M::MAX_BYTES });
    }
    decode(&payload.to_bytes())
}
