//! Sequence numbers per sender: every publication carries a [`Stamp`] as its Zenoh
//! attachment ([`Stamper`]); every subscription checks it ([`Sequences`]). A gap (what Zenoh
//! lost, e.g. a `Block` put that gave up) is counted, a restarted sender is noticed, and a
//! replayed or unstamped message is refused: nothing is trusted just because it arrived.

use std::{
    collections::BTreeMap,
    sync::{
        Mutex,
        atomic::{AtomicU64, Ordering},
    },
};

use zenoh::bytes::ZBytes;

use crate::msg::{Stamp, decode, encode};

/// The sender's side: one incarnation per process start, one counter per publisher.
#[derive(Debug)]
pub(crate) struct Stamper {
    incarnation: u64,
    next: AtomicU64,
}

impl Stamper {
    /// A new incarnation (random, so a restarted sender is told apart from its old self).
    pub(crate) fn new() -> Self {
        Stamper { incarnation: rand::random(), next: AtomicU64::new(0) }
    }

    /// The encoded stamp of the next publication.
    pub(crate) fn next(&self) -> Vec<u8> {
        encode(&Stamp { incarnation: self.incarnation, seq: self.next.fetch_add(1, Ordering::Relaxed) })
    }
}

/// What one sender's stream looked like so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SenderSequence {
    /// Publications never received (sequence numbers skipped).
    pub gaps: u64,
    /// Times the sender came back as a new incarnation.
    pub restarts: u64,
    incarnation: u64,
    next: u64,
}

/// Senders tracked at most: a flood of invented sender names cannot grow the table without
/// bound (a real run has a few hundred actors at most).
const MAX_SENDERS: usize = 4096;

/// The receiver's side: per sender, its incarnation and the next sequence number expected.
#[derive(Debug, Default)]
pub struct Sequences {
    per_sender: Mutex<BTreeMap<String, SenderSequence>>,
}

impl Sequences {
    /// Checks the stamp (`attachment`) of an arrival from `sender`: `Err` says why it is
    /// refused (no stamp, an undecodable one, or a sequence number already seen).
    pub fn observe(&self, sender: &str, attachment: Option<&ZBytes>) -> Result<(), String> {
        let Some(bytes) = attachment else { return Err("no sequence stamp".into()) };
        let stamp: Stamp = decode(&bytes.to_bytes()).map_err(|e| e.to_string())?;
        let mut all = self.per_sender.lock().expect("sequences lock");
        let Some(s) = all.get_mut(sender) else {
            if all.len() >= MAX_SENDERS {
                return Err(format!("over {MAX_SENDERS} senders already tracked"));
            }
            // The first arrival seen from this sender: a late subscriber has missed nothing.
            all.insert(
                sender.to_string(),
                SenderSequence { incarnation: stamp.incarnation, next: stamp.seq + 1, ..Default::default() },
            );
            return Ok(());
        };
        if stamp.incarnation != s.incarnation {
            s.restarts += 1;
            tracing::info!(%sender, restarts = s.restarts, "sender restarted: its sequence starts over");
            (s.incarnation, s.next) = (stamp.incarnation, stamp.seq.saturating_add(1));
            return Ok(());
        }
        if stamp.seq < s.next {
            return Err(format!("sequence number {} replayed (next expected {})", stamp.seq, s.next));
        }
        let missed = stamp.seq - s.next;
        if missed > 0 {
            s.gaps += missed;
            tracing::warn!(%sender, missed, gaps = s.gaps, "publications lost on the way");
        }
        s.next = stamp.seq.saturating_add(1);
        Ok(())
    }

    /// Publications lost, all senders.
    pub fn gaps(&self) -> u64 {
        self.per_sender.lock().expect("sequences lock").values().map(|s| s.gaps).sum()
    }

    /// Restarts noticed, all senders.
    pub fn restarts(&self) -> u64 {
        self.per_sender.lock().expect("sequences lock").values().map(|s| s.restarts).sum()
    }

    /// Per sender.
    pub fn per_sender(&self) -> BTreeMap<String, SenderSequence> {
        self.per_sender.lock().expect("sequences lock").clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stamp(incarnation: u64, seq: u64) -> ZBytes {
        encode(&Stamp { incarnation, seq }).into()
    }

    #[test]
    fn gaps_restarts_and_replays_per_sender() {
        let s = Sequences::default();
        let ok = |who: &str, inc, seq| s.observe(who, Some(&stamp(inc, seq)));
        // A late subscriber starts anywhere in the stream.
        assert!(ok("actor-0", 7, 40).is_ok());
        assert!(ok("actor-0", 7, 41).is_ok());
        assert!(ok("actor-0", 7, 45).is_ok(), "three lost");
        assert!(ok("actor-0", 7, 44).unwrap_err().contains("replayed"));
        assert!(ok("actor-0", 7, 45).is_err(), "a duplicate");
        assert!(ok("actor-1", 3, 0).is_ok(), "other senders are their own streams");
        assert!(ok("actor-0", 8, 0).is_ok(), "a restart starts over");
        assert!(ok("actor-0", 8, 1).is_ok());
        assert!(s.observe("actor-0", None).unwrap_err().contains("no sequence stamp"));
        assert!(s.observe("actor-0", Some(&ZBytes::from(vec![1u8, 2, 3]))).is_err());
        assert_eq!((s.gaps(), s.restarts()), (3, 1));
        assert_eq!(s.per_sender()["actor-0"].gaps, 3);
        assert_eq!(s.per_sender()["actor-1"], SenderSequence { incarnation: 3, next: 1, ..Default::default() });
    }

    #[test]
    fn a_stamper_counts_from_zero_in_one_incarnation() {
        let (a, b) = (Stamper::new(), Stamper::new());
        let read = |v: Vec<u8>| decode::<Stamp>(&v).unwrap();
        let (a0, a1, b0) = (read(a.next()), read(a.next()), read(b.next()));
        assert_eq!((a0.seq, a1.seq, b0.seq), (0, 1, 0));
        assert_eq!(a0.incarnation, a1.incarnation);
        assert_ne!(a0.incarnation, b0.incarnation);
    }
}
