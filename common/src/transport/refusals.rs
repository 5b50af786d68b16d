//! Counting refused messages without flooding the log: the first refusal from each peer is
//! logged with its reason, then only when that peer's count reaches a power of two. Peers
//! beyond [`MAX_PEERS`] share one entry, so invented sender names cannot grow the table.

use std::{collections::BTreeMap, fmt::Display, sync::Mutex};

/// Peers counted one by one; the rest are counted together under [`OTHER_PEERS`].
pub const MAX_PEERS: usize = 4096;
/// The entry that counts every peer beyond [`MAX_PEERS`].
pub const OTHER_PEERS: &str = "(other peers)";

/// Refused messages per peer.
#[derive(Debug, Default)]
pub struct Refusals {
    per_peer: Mutex<BTreeMap<String, u64>>,
}

impl Refusals {
    /// Counts one refusal of `what` from `peer` for `why`, logging it if it is the peer's
    /// first or its count reached a power of two.
    pub fn refuse(&self, peer: &str, what: &str, why: &dyn Display) {
        let count = {
            let mut m = self.per_peer.lock().expect("refusals lock");
            let peer = if m.len() < MAX_PEERS || m.contains_key(peer) { peer } else { OTHER_PEERS };
            let n = m.entry(peer.to_string()).or_default();
            *n += 1;
            *n
        };
        if count.is_power_of_two() {
            tracing::warn!(%peer, what, count, %why, "refused a message");
        }
    }

    /// Refusals so far, all peers.
    pub fn total(&self) -> u64 {
        self.per_peer.lock().expect("refusals lock").values().sum()
    }

    /// Refusals so far, per peer.
    pub fn per_peer(&self) -> BTreeMap<String, u64> {
        self.per_peer.lock().expect("refusals lock").clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_per_peer() {
        let r = Refusals::default();
        for _ in 0..5 {
            r.refuse("actor-1", "Trajectory", &"no steps");
        }
        r.refuse("actor-2", "Trajectory", &"no steps");
        assert_eq!(r.total(), 6);
        assert_eq!(r.per_peer()["actor-1"], 5);
    }

    #[test]
    fn invented_peers_share_one_entry_beyond_the_bound() {
        let r = Refusals::default();
        for i in 0..MAX_PEERS + 10 {
            r.refuse(&format!("rogue-{i}"), "Trajectory", &"no steps");
        }
        assert_eq!(r.per_peer().len(), MAX_PEERS + 1);
        assert_eq!(r.per_peer()[OTHER_PEERS], 10);
        assert_eq!(r.total(), (MAX_PEERS + 10) as u64);
    }
}
