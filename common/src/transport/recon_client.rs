//! Requests to diffusion workers: spread over the live ones (liveliness tokens), each attempt
//! bounded by a timeout, and a failed or silent worker is followed by another.

use std::{
    collections::BTreeSet,
    sync::{
        Arc, Mutex,
        atomic::{AtomicUsize, Ordering},
    },
    time::Duration,
};

use tokio::sync::watch;
use zenoh::{
    Session,
    liveliness::LivelinessToken,
    pubsub::Subscriber,
    query::ConsolidationMode,
    sample::{Sample, SampleKind},
};

use crate::{
    keys::{Keys, Role},
    msg::{ReconReply, ReconRequest, Reconstruction, decode, encode},
};

/// Why a reconstruction did not come back.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ClientError {
    /// No diffusion worker is alive.
    #[error("no diffusion worker is alive")]
    NoWorker,
    /// Every attempt timed out or hit a dead worker.
    #[error("no reply after {attempts} attempts (workers tried: {tried:?})")]
    Exhausted {
        /// Attempts made.
        attempts: usize,
        /// Workers tried, in order.
        tried: Vec<String>,
    },
    /// A worker refused the request (the request is at fault; retrying would not help).
    #[error("worker {worker} refused the request: {reason}")]
    Rejected {
        /// The worker.
        worker: String,
        /// Its error message.
        reason: String,
    },
    /// Zenoh failed locally.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// A client of the diffusion workers of one run.
pub struct ReconClient {
    session: Session,
    keys: Keys,
    live: Arc<Mutex<BTreeSet<String>>>,
    count: watch::Receiver<usize>,
    next: AtomicUsize,
    attempt_timeout: Duration,
    _watch: Subscriber<()>,
}

impl ReconClient {
    /// Starts watching the run's workers. Each attempt waits at most `attempt_timeout` before
    /// the next worker is tried.
    pub async fn new(session: &Session, keys: &Keys, attempt_timeout: Duration) -> Result<Self, ClientError> {
        let live = Arc::new(Mutex::new(BTreeSet::new()));
        let (tx, count) = watch::channel(0usize);
        let set = live.clone();
        // The callback only updates a set: it never blocks Zenoh's receive path.
        let watch = session
            .liveliness()
            .declare_subscriber(keys.alive_role(Role::DiffusionWorker))
            .history(true)
            .callback(move |s: Sample| {
                let id = s.key_expr().as_str().rsplit('/').next().unwrap_or_default().to_string();
                let mut set = set.lock().expect("worker set lock");
                match s.kind() {
                    SampleKind::Put => set.insert(id),
                    SampleKind::Delete => set.remove(&id),
                };
                tx.send_replace(set.len());
            })
            .await
            .map_err(|e| ClientError::Zenoh(e.to_string()))?;
        Ok(ReconClient {
            session: session.clone(),
            keys: keys.clone(),
            live,
            count,
            next: AtomicUsize::new(0),
            attempt_timeout,
            _watch: watch,
        })
    }

    /// Live workers, sorted.
    pub fn workers(&self) -> Vec<String> {
        self.live.lock().expect("worker set lock").iter().cloned().collect()
    }

    /// Waits until at least `n` workers are alive, or `timeout` passes; returns how many are.
    pub async fn wait_for_workers(&self, n: usize, timeout: Duration) -> usize {
        let mut rx = self.count.clone();
        let _ = tokio::time::timeout(timeout, rx.wait_for(|&c| c >= n)).await;

        *rx.borrow()
    }

    /// Reconstructs `req` on some live worker, moving on to the next after a timeout or a
    /// vanished worker; each live worker is tried at most twice.
    pub async fn reconstruct(&self, req: &ReconRequest) -> Result<(Reconstruction, String), ClientError> {
        let payload = encode(req);
        let mut tried = Vec::new();
        let max_attempts = 2 * self.workers().len().max(1);
        for _ in 0..max_attempts {
            let workers = self.workers();
            if workers.is_empty() {
                break;
            }
            let worker = workers[self.next.fetch_add(1, Ordering::Relaxed) % workers.len()].clone();
            tried.push(worker.clone());
            match self.attempt(&worker, &payload, req.request_id).await {
                Attempt::Done(r) => return r,
                Attempt::Retry(why) => {
                    tracing::warn!(%worker, %why, "reconstruction attempt failed, trying another worker")
                }
            }
        }
        if tried.is_empty() {
            Err(ClientError::NoWorker)
        } else {
            Err(ClientError::Exhausted { attempts: tried.len(), tried })
        }
    }

    async fn attempt(&self, worker: &str, payload: &[u8], request_id: u64) -> Attempt {
        let key = match self.keys.recon(worker) {
            Ok(k) => k,
            Err(e) => return Attempt::Retry(e.to_string()),
        };
        let replies = match self
            .session
            .get(key)
            .payload(payload.to_vec())
            .consolidation(ConsolidationMode::None)
            .timeout(self.attempt_timeout)
            .await
        {
            Ok(r) => r,
            Err(e) => return Attempt::Done(Err(ClientError::Zenoh(e.to_string()))),
        };
        let reply = match tokio::time::timeout(self.attempt_timeout, replies.recv_async()).await {
            Err(_) => return Attempt::Retry(format!("no reply within {:?}", self.attempt_timeout)),
            Ok(Err(_)) => return Attempt::Retry("query ended without a reply".into()),
            Ok(Ok(reply)) => reply,
        };
        let rejected =
            |reason: String| Attempt::Done(Err(ClientError::Rejected { worker: worker.to_string(), reason }));
        match reply.result() {
            Err(e) => rejected(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
            Ok(sample) => match decode::<ReconReply>(&sample.payload().to_bytes()) {
                Err(e) => Attempt::Retry(format!("undecodable reply: {e}")),
                Ok(r) if r.request_id != request_id => {
                    Attempt::Retry(format!("reply to request {} instead", r.request_id))
                }
                Ok(ReconReply { result: Ok(rec), checkpoint, .. }) => Attempt::Done(Ok((rec, checkpoint))),
                Ok(ReconReply { result: Err(reason), .. }) => rejected(reason),
            },
        }
    }
}

enum Attempt {
    Done(Result<(Reconstruction, String), ClientError>),
    Retry(String),
}

/// Declares the liveliness token of one process; dropping it announces the departure.
pub async fn announce(session: &Session, keys: &Keys, role: Role, id: &str) -> Result<LivelinessToken, ClientError> {
    let key = keys.alive(role, id).map_err(|e| ClientError::Zenoh(e.to_string()))?;
    session.liveliness().declare_token(key).await.map_err(|e| ClientError::Zenoh(e.to_string()))
}
