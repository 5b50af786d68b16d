//! Trajectories into the learner (actors publish them through an [`super::Outbox`], with
//! `CongestionControl::Block`: a slow learner slows actors instead of losing data). The
//! learner's callback checks the size and
//! `try_send`s the payload (a cheap, reference-counted handle) into a bounded queue, never
//! blocking Zenoh. The trainer thread decodes and checks each one.

use std::sync::{
    Arc,
    mpsc::{Receiver, TrySendError, sync_channel},
};

use zenoh::{Session, bytes::ZBytes, pubsub::Subscriber, sample::Sample};

use super::{
    error::{TransportError, ctx},
    inbox::decode_payload,
    refusals::Refusals,
};
use crate::{
    keys::{Keys, last_chunk},
    msg::{Message, MsgError, Trajectory},
};

/// A trajectory as it arrived: its sender and its still-encoded payload.
pub struct Arrival {
    /// The publishing actor's id (the key's last chunk).
    pub sender: String,
    payload: ZBytes,
}

impl Arrival {
    /// An arrival of `bytes` from `sender` (what the intake makes of a sample; tests and
    /// in-process drivers make their own).
    pub fn new(sender: &str, bytes: Vec<u8>) -> Self {
        Arrival { sender: sender.to_string(), payload: bytes.into() }
    }

    /// Decodes the trajectory (bounded).
    pub fn decode(&self) -> Result<Trajectory, MsgError> {
        decode_payload(&self.payload)
    }
}

/// The learner's side: the subscription and the queue it fills.
pub struct TrajectoryIntake {
    _sub: Subscriber<()>,
    /// Arrivals, in order, for the trainer thread.
    pub queue: Receiver<Arrival>,
}

/// Subscribes to every actor's trajectories into a queue of `capacity`; a full queue drops
/// the arrival and calls `on_full` with its sender; oversized payloads are refused into
/// `refusals` without being copied.
pub async fn trajectory_intake(
    session: &Session,
    keys: &Keys,
    capacity: usize,
    refusals: Arc<Refusals>,
    on_full: impl Fn(&str) + Send + Sync + 'static,
) -> Result<TrajectoryIntake, TransportError> {
    let (tx, queue) = sync_channel::<Arrival>(capacity.max(1));
    let sub = session
        .declare_subscriber(keys.trajectories_any())
        .callback(move |s: Sample| {
            let sender = last_chunk(s.key_expr().as_str()).to_string();
            let len = s.payload().len();
            if len > Trajectory::MAX_BYTES {
                refusals.refuse(&sender, Trajectory::NAME, &format!("{len} bytes, over the limit"));
                return;
            }
            // After training ends the trainer is gone (Disconnected): nothing to count.
            if let Err(TrySendError::Full(a)) = tx.try_send(Arrival { sender, payload: s.payload().clone() }) {
                on_full(&a.sender);
            }
        })
        .await
        .map_err(ctx("declaring the trajectory intake"))?;
    Ok(TrajectoryIntake { _sub: sub, queue })
}
