//! Trajectories into the learner (actors publish them through an [`super::Outbox`], with
//! `CongestionControl::Block`: a slow learner slows actors instead of losing data). The
//! learner's callback checks the size and the sender's sequence stamp and pushes the payload
//! (a cheap, reference-counted handle) into a bounded [`FairReceiver`] queue, never blocking
//! Zenoh: a flooding sender loses its own oldest arrivals, not the others'. The trainer
//! thread decodes and checks each one ([`Arrival::accept`]).

use std::sync::Arc;

use zenoh::{Session, bytes::ZBytes, pubsub::Subscriber, sample::Sample};

use super::{
    error::{TransportError, ctx},
    fair_queue::{FairReceiver, fair_queue},
    inbox::{decode_payload, open},
    refusals::Refusals,
    sequence::Sequences,
};
use crate::{
    keys::{Keys, last_chunk},
    msg::{
        Message, Trajectory,
        validate::{self, TrajectoryExpected, Validated},
    },
    transport::Refusal,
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

    /// The trajectory, decoded (bounded) and checked against what the learner expects of its
    /// sender ([`TrajectoryExpected::sender`] is this arrival's).
    pub fn accept(
        &self,
        shape: validate::TrajectoryShape,
        published: std::ops::RangeInclusive<u64>,
    ) -> Result<Validated<Trajectory>, Refusal> {
        let t = decode_payload(&self.payload)?;
        Ok(validate::trajectory(t, &TrajectoryExpected { shape, published, sender: &self.sender })?)
    }
}

/// The learner's side: the subscription and the queue it fills.
pub struct TrajectoryIntake {
    _sub: Subscriber<()>,
    /// Arrivals, in turn across senders, for the trainer thread.
    pub queue: FairReceiver<Arrival>,
}

/// Subscribes to every actor's trajectories into a fair queue of `capacity`; when it is full
/// the sender with the most queued loses its oldest and `on_full` is called with that sender;
/// every arrival's stamp goes through `sequences` (gaps counted); oversized, unstamped and
/// replayed payloads are refused into `refusals` without being copied.
pub async fn trajectory_intake(
    session: &Session,
    keys: &Keys,
    capacity: usize,
    refusals: Arc<Refusals>,
    sequences: Arc<Sequences>,
    on_full: impl Fn(&str) + Send + Sync + 'static,
) -> Result<TrajectoryIntake, TransportError> {
    let (tx, queue) = fair_queue::<Arrival>(capacity);
    let secret = keys.secret().cloned();
    let sub = session
        .declare_subscriber(keys.trajectories_any())
        .callback(move |s: Sample| {
            let sender = last_chunk(s.key_expr().as_str()).to_string();
            let opened = open::<Trajectory>(secret.as_deref(), &s)
                .and_then(|(stamp, _)| sequences.observe(&sender, &stamp).map_err(Refusal::Sequence));
            if let Err(why) = opened {
                refusals.refuse(&sender, Trajectory::NAME, &why);
                return;
            }
            let arrival = Arrival { sender: sender.clone(), payload: s.payload().clone() };
            if let Err(victim) = tx.push(&sender, arrival) {
                on_full(&victim);
            }
        })
        .await
        .map_err(ctx("declaring the trajectory intake"))?;
    Ok(TrajectoryIntake { _sub: sub, queue })
}
