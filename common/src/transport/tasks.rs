//! Endpoint tasks that must end with their endpoint.

use tokio::task::JoinHandle;

/// Aborts its tasks when dropped: an endpoint's answering or decoding tasks never outlive it.
#[derive(Debug)]
pub(crate) struct AbortOnDrop(pub Vec<JoinHandle<()>>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.iter().for_each(JoinHandle::abort);
    }
}
