//! A bounded ring between a Zenoh callback and the task that reads it: the callback only
//! pushes (the oldest unread item makes room for the newest), and every item so dropped is
//! counted, so that nothing goes unexamined silently (Zenoh's own ring handler drops without
//! a count).

use std::{
    collections::VecDeque,
    sync::{
        Arc, Mutex,
        atomic::{AtomicU64, Ordering},
    },
};

use tokio::sync::Notify;

/// At most `capacity` unread items.
#[derive(Debug)]
pub(crate) struct Ring<T> {
    items: Mutex<VecDeque<T>>,
    capacity: usize,
    ready: Notify,
    dropped: Arc<AtomicU64>,
}

impl<T> Ring<T> {
    pub(crate) fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Ring {
            items: Mutex::new(VecDeque::with_capacity(capacity)),
            capacity,
            ready: Notify::new(),
            dropped: Arc::default(),
        }
    }

    /// Adds `item`, dropping (and counting) the oldest unread one when full; never blocks.
    pub(crate) fn push(&self, item: T) {
        let mut items = self.items.lock().expect("ring lock");
        if items.len() == self.capacity {
            items.pop_front();
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        items.push_back(item);
        drop(items);
        self.ready.notify_one();
    }

    /// The oldest unread item, waiting for one.
    pub(crate) async fn pop(&self) -> T {
        loop {
            if let Some(item) = self.items.lock().expect("ring lock").pop_front() {
                return item;
            }
            // A push between the check and here leaves a permit: nothing is missed.
            self.ready.notified().await;
        }
    }

    /// The count of items dropped unread, to read where the ring itself is not.
    pub(crate) fn dropped_counter(&self) -> Arc<AtomicU64> {
        self.dropped.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn the_newest_are_kept_and_every_dropped_one_is_counted() {
        let ring = Ring::new(3);
        for i in 0..10 {
            ring.push(i);
        }
        assert_eq!(ring.dropped_counter().load(Ordering::Relaxed), 7);
        assert_eq!([ring.pop().await, ring.pop().await, ring.pop().await], [7, 8, 9]);
        let ring = std::sync::Arc::new(Ring::new(2));
        let reader = tokio::spawn({
            let ring = ring.clone();
            async move { ring.pop().await }
        });
        tokio::task::yield_now().await;
        ring.push(42);
        let got = tokio::time::timeout(std::time::Duration::from_secs(5), reader).await.unwrap().unwrap();
        assert_eq!(got, 42, "a waiting reader is woken");
    }
}
