//! A bounded queue shared fairly by its senders: items leave round-robin across senders, and
//! when it is full the sender holding the most queued items loses one (its oldest, the
//! stalest), so a flooding sender fills only its own share and cannot starve the others.
//! Pushing never blocks (it runs in Zenoh callbacks); the consumer waits with a timeout.

use std::{
    collections::{BTreeMap, VecDeque},
    sync::{Arc, Condvar, Mutex, mpsc::RecvTimeoutError},
    time::{Duration, Instant},
};

struct State<T> {
    per_sender: BTreeMap<String, VecDeque<T>>,
    /// Senders with queued items, in serving order.
    turns: VecDeque<String>,
    len: usize,
    capacity: usize,
    closed: bool,
}

struct Shared<T> {
    state: Mutex<State<T>>,
    ready: Condvar,
}

/// The producing end (one: dropping it closes the queue once it is drained).
pub struct FairSender<T> {
    shared: Arc<Shared<T>>,
}

/// The consuming end.
pub struct FairReceiver<T> {
    shared: Arc<Shared<T>>,
}

/// A queue of at most `capacity` items in all.
pub fn fair_queue<T>(capacity: usize) -> (FairSender<T>, FairReceiver<T>) {
    let state =
        State { per_sender: BTreeMap::new(), turns: VecDeque::new(), len: 0, capacity: capacity.max(1), closed: false };
    let shared = Arc::new(Shared { state: Mutex::new(state), ready: Condvar::new() });
    (FairSender { shared: shared.clone() }, FairReceiver { shared })
}

impl<T> FairSender<T> {
    /// Queues `item` from `sender`. On a full queue, returns the sender that lost its oldest
    /// item to make room: the one with the most queued (the arriving one on a tie).
    pub fn push(&self, sender: &str, item: T) -> Result<(), String> {
        let mut st = self.shared.state.lock().expect("fair queue lock");
        let mut dropped = None;
        if st.len >= st.capacity {
            let own = st.per_sender.get(sender).map_or(0, VecDeque::len);
            let (longest, most) = st
                .per_sender
                .iter()
                .map(|(s, q)| (s.as_str(), q.len()))
                .max_by_key(|(_, n)| *n)
                .expect("a full queue has senders");
            let victim = if own >= most { sender } else { longest }.to_string();
            st.per_sender.get_mut(&victim).expect("the victim's queue").pop_front();
            st.len -= 1;
            dropped = Some(victim);
        }
        let q = st.per_sender.entry(sender.to_string()).or_default();
        q.push_back(item);
        if q.len() == 1 {
            st.turns.push_back(sender.to_string());
        }
        st.len += 1;
        drop(st);
        self.shared.ready.notify_one();
        dropped.map_or(Ok(()), Err)
    }
}

impl<T> Drop for FairSender<T> {
    fn drop(&mut self) {
        self.shared.state.lock().expect("fair queue lock").closed = true;
        self.shared.ready.notify_all();
    }
}

impl<T> FairReceiver<T> {
    /// The next item, in turn across senders; waits at most `timeout`. `Disconnected` once
    /// the sender is gone and the queue is empty.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<T, RecvTimeoutError> {
        let deadline = Instant::now() + timeout;
        let mut st = self.shared.state.lock().expect("fair queue lock");
        loop {
            if let Some(item) = pop_in_turn(&mut st) {
                return Ok(item);
            }
            if st.closed {
                return Err(RecvTimeoutError::Disconnected);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(RecvTimeoutError::Timeout);
            }
            st = self.shared.ready.wait_timeout(st, left).expect("fair queue lock").0;
        }
    }

    /// The next item, waiting as long as it takes; `None` once the sender is gone and the
    /// queue is empty.
    pub fn recv(&self) -> Option<T> {
        loop {
            match self.recv_timeout(Duration::from_secs(3600)) {
                Ok(item) => return Some(item),
                Err(RecvTimeoutError::Disconnected) => return None,
                Err(RecvTimeoutError::Timeout) => {}
            }
        }
    }

    /// Items queued now.
    pub fn len(&self) -> usize {
        self.shared.state.lock().expect("fair queue lock").len
    }

    /// Whether nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The next sender's oldest item; senders whose queue empties leave the table.
fn pop_in_turn<T>(st: &mut State<T>) -> Option<T> {
    while let Some(sender) = st.turns.pop_front() {
        let Some(q) = st.per_sender.get_mut(&sender) else { continue };
        // A sender whose items were all evicted still has a turn queued: skip it.
        let Some(item) = q.pop_front() else {
            st.per_sender.remove(&sender);
            continue;
        };
        if q.is_empty() {
            st.per_sender.remove(&sender);
        } else {
            st.turns.push_back(sender);
        }
        st.len -= 1;
        return Some(item);
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const NOW: Duration = Duration::ZERO;

    #[test]
    fn senders_take_turns() {
        let (tx, rx) = fair_queue(16);
        for i in 0..3 {
            tx.push("flood", format!("f{i}")).unwrap();
        }
        tx.push("quiet", "q0".to_string()).unwrap();
        let order: Vec<String> = (0..4).map(|_| rx.recv_timeout(NOW).unwrap()).collect();
        assert_eq!(order, ["f0", "q0", "f1", "f2"]);
        assert_eq!(rx.recv_timeout(NOW), Err(RecvTimeoutError::Timeout));
    }

    #[test]
    fn a_flooder_loses_its_own_items_and_cannot_starve_the_others() {
        let (tx, rx) = fair_queue(4);
        let mut lost = BTreeMap::<String, u64>::new();
        let mut push = |who: &str, item: u32| {
            if let Err(victim) = tx.push(who, item) {
                *lost.entry(victim).or_default() += 1;
            }
        };
        for i in 0..100 {
            push("flood", i);
        }
        push("a", 1000);
        push("b", 2000);
        assert_eq!(lost["flood"], 98, "the flooder lost its own oldest, then two slots to a and b");
        assert!(!lost.contains_key("a") && !lost.contains_key("b"));
        let mut got: Vec<u32> = (0..4).map(|_| rx.recv_timeout(NOW).unwrap()).collect();
        got.sort_unstable();
        // The flooder kept its newest; its oldest were evicted first.
        assert_eq!(got, [98, 99, 1000, 2000]);
    }

    #[test]
    fn a_closed_queue_drains_then_disconnects() {
        let (tx, rx) = fair_queue(4);
        tx.push("a", 1).unwrap();
        drop(tx);
        assert_eq!(rx.recv_timeout(NOW), Ok(1));
        assert_eq!(rx.recv_timeout(Duration::from_secs(5)), Err(RecvTimeoutError::Disconnected));
    }

    #[test]
    fn the_consumer_wakes_for_a_push_from_another_thread() {
        let (tx, rx) = fair_queue(4);
        let pusher = std::thread::spawn(move || tx.push("a", 7).unwrap());
        assert_eq!(rx.recv_timeout(Duration::from_secs(30)), Ok(7));
        pusher.join().unwrap();
    }
}
