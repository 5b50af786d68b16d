//! Sequence numbers per sender: every publication carries a [`Stamp`] as its Zenoh
//! attachment ([`Stamper`]); every subscription checks it ([`Sequences`]). A gap (what Zenoh
//! lost, e.g. a `Block` put that gave up) is counted, a restarted sender is noticed, and a
//! replayed or unstamped message is refused: nothing is trusted just because it arrived.
//!
//! A stamp proves nothing by itself (anyone on the network can write one), so no single stamp
//! may stall a sender: one that jumps absurdly far ahead is refused without touching the
//! sender's state, and a sender whose next [`RESYNC_AFTER`] stamps in a row come in order but
//! below what a forged stamp made the receiver expect is taken back at its own numbers.

use std::{
    collections::BTreeMap,
    sync::{
        Arc, Mutex,
        atomic::{AtomicU64, Ordering},
    },
};

use zenoh::bytes::ZBytes;

use crate::{
    auth::RunSecret,
    keys::Keys,
    msg::{Stamp, decode, encode},
};

/// The sender's side: one incarnation per process start, one counter per publisher, and the
/// run's secret to sign with, if it has one.
#[derive(Debug)]
pub(crate) struct Stamper {
    incarnation: u64,
    next: AtomicU64,
    secret: Option<Arc<RunSecret>>,
}

impl Stamper {
    /// A new incarnation (random, so a restarted sender is told apart from its old self),
    /// signing with `keys`' secret.
    pub(crate) fn new(keys: &Keys) -> Self {
        Stamper { incarnation: rand::random(), next: AtomicU64::new(0), secret: keys.secret().cloned() }
    }

    /// The encoded stamp of the next publication: `payload` on `key`.
    pub(crate) fn next(&self, key: &str, payload: &[u8]) -> Vec<u8> {
        seal(
            self.secret.as_deref(),
            key,
            Stamp { incarnation: self.incarnation, seq: self.next.fetch_add(1, Ordering::Relaxed), tag: None },
            payload,
        )
    }
}

/// `stamp`, tagged with `secret` (if any) for `payload` on `key`, encoded.
pub(crate) fn seal(secret: Option<&RunSecret>, key: &str, stamp: Stamp, payload: &[u8]) -> Vec<u8> {
    encode(&Stamp { tag: secret.map(|s| s.tag(key, &stamp, payload)), ..stamp })
}

/// The stamp of an arrival of `payload` on `key`: decoded and, where the receiver holds the
/// run's secret, verified, before anything else looks at it; `Err` says why it is refused.
pub(crate) fn open_stamp(
    secret: Option<&RunSecret>,
    key: &str,
    payload: &[u8],
    attachment: Option<&ZBytes>,
) -> Result<Stamp, String> {
    let Some(bytes) = attachment else { return Err("no sequence stamp".into()) };
    let stamp: Stamp = decode(&bytes.to_bytes()).map_err(|e| e.to_string())?;
    match secret {
        Some(s) if !s.verify(key, &stamp, payload) => Err("not signed with the run's secret".into()),
        _ => Ok(stamp),
    }
}

/// What one sender's stream looked like so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SenderSequence {
    /// Publications never received (sequence numbers skipped).
    pub gaps: u64,
    /// Times the sender came back as a new incarnation.
    pub restarts: u64,
    /// Times its stream was taken back after stamps in order were refused as replays.
    pub resyncs: u64,
    incarnation: u64,
    next: u64,
    /// Stamps in a row refused as replays that followed each other (`seq` of the last one).
    behind: Option<(u64, u32)>,
}

/// Furthest a sequence number may jump past the next expected: a million publications lost in
/// a row is not loss on the way but a forged stamp.
pub const MAX_SEQ_JUMP: u64 = 1 << 20;

/// Consecutive in-order stamps refused as replays after which the sender's own numbering is
/// taken back (what a forged stamp far ahead costs it at most).
pub const RESYNC_AFTER: u32 = 3;

/// Senders tracked at most: a flood of invented sender names cannot grow the table without
/// bound (a real run has a few hundred actors at most).
const MAX_SENDERS: usize = 4096;

/// The receiver's side: per sender, its incarnation and the next sequence number expected.
#[derive(Debug, Default)]
pub struct Sequences {
    per_sender: Mutex<BTreeMap<String, SenderSequence>>,
}

impl Sequences {
    /// Checks the stamp of an arrival from `sender` (opened, and verified where the run has a
    /// secret, by [`open_stamp`]): `Err` says why it is refused (a sequence number already
    /// seen, or one jumping absurdly far).
    pub fn observe(&self, sender: &str, stamp: &Stamp) -> Result<(), String> {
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
            let run = match s.behind {
                Some((last, n)) if stamp.seq == last.wrapping_add(1) => n + 1,
                _ => 1,
            };
            if run < RESYNC_AFTER {
                s.behind = Some((stamp.seq, run));
                return Err(format!("sequence number {} replayed (next expected {})", stamp.seq, s.next));
            }
            s.resyncs += 1;
            tracing::warn!(%sender, resyncs = s.resyncs, "stamps in order refused as replays: the sender's numbering taken back");
            (s.next, s.behind) = (stamp.seq.saturating_add(1), None);
            return Ok(());
        }
        s.behind = None;
        if stamp.seq - s.next > MAX_SEQ_JUMP {
            return Err(format!(
                "sequence number {} jumps past {} (next expected {})",
                stamp.seq, MAX_SEQ_JUMP, s.next
            ));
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

    /// Streams taken back after a forged stamp, all senders.
    pub fn resyncs(&self) -> u64 {
        self.per_sender.lock().expect("sequences lock").values().map(|s| s.resyncs).sum()
    }

    /// Per sender.
    pub fn per_sender(&self) -> BTreeMap<String, SenderSequence> {
        self.per_sender.lock().expect("sequences lock").clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stamp(incarnation: u64, seq: u64) -> Stamp {
        Stamp { incarnation, seq, tag: None }
    }

    #[test]
    fn gaps_restarts_and_replays_per_sender() {
        let s = Sequences::default();
        let ok = |who: &str, inc, seq| s.observe(who, &stamp(inc, seq));
        // A late subscriber starts anywhere in the stream.
        assert!(ok("actor-0", 7, 40).is_ok());
        assert!(ok("actor-0", 7, 41).is_ok());
        assert!(ok("actor-0", 7, 45).is_ok(), "three lost");
        assert!(ok("actor-0", 7, 44).unwrap_err().contains("replayed"));
        assert!(ok("actor-0", 7, 45).is_err(), "a duplicate");
        assert!(ok("actor-1", 3, 0).is_ok(), "other senders are their own streams");
        assert!(ok("actor-0", 8, 0).is_ok(), "a restart starts over");
        assert!(ok("actor-0", 8, 1).is_ok());
        assert!(open_stamp(None, "k", b"", None).unwrap_err().contains("no sequence stamp"));
        assert!(open_stamp(None, "k", b"", Some(&ZBytes::from(vec![1u8, 2, 3]))).is_err());
        assert_eq!((s.gaps(), s.restarts()), (3, 1));
        assert_eq!(s.per_sender()["actor-0"].gaps, 3);
        assert_eq!(s.per_sender()["actor-1"], SenderSequence { incarnation: 3, next: 1, ..Default::default() });
    }

    /// A forged stamp of a real sender's incarnation: 2^64 − 1 is refused outright (the state
    /// untouched, no absurd gap counted); one just inside the jump bound is taken, and then
    /// costs the real sender its next [`RESYNC_AFTER`] − 1 publications, not all of them.
    #[test]
    fn a_forged_sequence_number_cannot_stall_the_real_sender() {
        let s = Sequences::default();
        let ok = |seq| s.observe("actor-0", &stamp(7, seq));
        assert!(ok(10).is_ok());
        assert!(ok(u64::MAX).unwrap_err().contains("jumps past"));
        assert!(ok(11).is_ok(), "the real sender goes on");
        assert_eq!(s.gaps(), 0);
        assert!(ok(11 + MAX_SEQ_JUMP).is_ok(), "a forgery inside the bound looks like loss");
        let refused = (12..22).filter(|&q| ok(q).is_err()).count();
        assert_eq!(refused, RESYNC_AFTER as usize - 1, "the real sender is taken back");
        assert_eq!(s.per_sender()["actor-0"].resyncs, 1);
        // Replays out of order are still refused: a resync needs consecutive numbers.
        let s = Sequences::default();
        let ok = |seq| s.observe("actor-0", &stamp(7, seq));
        assert!(ok(50).is_ok());
        assert!([40, 45, 41, 47, 42, 49].iter().all(|&q| ok(q).is_err()));
    }

    /// With the run's secret, an unsigned or foreign-signed arrival is refused before it
    /// touches the sender's state: the forger's sequence number does not count.
    #[test]
    fn only_signed_stamps_touch_the_state() {
        let secret = Arc::new(RunSecret::generate());
        let keys = Keys::new("r").unwrap().with_secret(secret.clone());
        let real = Stamper::new(&keys);
        let s = Sequences::default();
        let arrive = |att: Vec<u8>, payload: &[u8]| {
            let stamp = open_stamp(Some(&secret), "k", payload, Some(&ZBytes::from(att)))?;
            s.observe("actor-0", &stamp)
        };
        assert!(arrive(real.next("k", b"t0"), b"t0").is_ok());
        let forged = encode(&Stamp {
            incarnation: decode::<Stamp>(&real.next("k", b"x")).unwrap().incarnation,
            // Far enough ahead to make every real stamp a replay, were it let near the state.
            seq: 1000,
            tag: None,
        });
        assert_eq!(arrive(forged, b"t1").unwrap_err(), "not signed with the run's secret");
        let other = Stamper::new(&Keys::new("r").unwrap().with_secret(Arc::new(RunSecret::generate())));
        assert!(arrive(other.next("k", b"t1"), b"t1").is_err(), "another run's secret");
        assert!(arrive(real.next("k", b"t2"), b"tampered").is_err(), "the payload is covered");
        assert!(
            arrive(real.next("k", b"t3"), b"t3").is_ok(),
            "the real sender goes on: no replay, no gap from the forgery"
        );
        assert_eq!(s.per_sender()["actor-0"].gaps, 2, "the two real stamps it never verified (the tampered and the x)");
    }

    #[test]
    fn a_stamper_counts_from_zero_in_one_incarnation() {
        let keys = Keys::new("r").unwrap();
        let (a, b) = (Stamper::new(&keys), Stamper::new(&keys));
        let read = |v: Vec<u8>| decode::<Stamp>(&v).unwrap();
        let (a0, a1, b0) = (read(a.next("k", b"")), read(a.next("k", b"")), read(b.next("k", b"")));
        assert_eq!((a0.seq, a1.seq, b0.seq), (0, 1, 0));
        assert_eq!(a0.incarnation, a1.incarnation);
        assert_ne!(a0.incarnation, b0.incarnation);
    }
}
