//! Reconstructions over Zenoh. [`ReconClient`] (actors) spreads requests over the live
//! workers (liveliness tokens), bounds each attempt by a timeout, checks every reply against
//! its request and moves on to another worker after a silent, failed or misfitting one, or
//! at once when the worker it waits on leaves (a killed worker's token vanishes with its
//! link, long before a timeout).
//! [`serve_recon`] (workers) hands each query to the batcher through a bounded queue.

use std::{
    collections::{BTreeMap, BTreeSet},
    sync::{
        Arc, Mutex,
        atomic::{AtomicU64, AtomicUsize, Ordering},
        mpsc::{Receiver, TrySendError, sync_channel},
    },
    time::{Duration, Instant},
};

use tokio::{sync::watch, task::JoinSet};
use zenoh::{
    Session, Wait,
    pubsub::Subscriber,
    query::{ConsolidationMode, Query, Queryable},
    sample::{Sample, SampleKind},
};

use super::{
    error::{TransportError, ctx},
    inbox::{Refusal, decode_payload, open},
    refusals::Refusals,
    sequence::seal,
};
use crate::{
    auth::RunSecret,
    keys::{Keys, Role, last_chunk},
    msg::{
        Message, MsgError, ReconReply, ReconRequest, Reconstruction, Stamp, decode, encode,
        validate::{self, ReconShape, Validated},
    },
    reconstruct::{ReconError, Reconstruct},
};

/// A client of the diffusion workers of one run.
pub struct ReconClient {
    session: Session,
    keys: Keys,
    /// The live workers, as their liveliness tokens say.
    live: watch::Receiver<BTreeSet<String>>,
    next: AtomicUsize,
    attempt_timeout: Duration,
    /// Replies that did not fit their request, and refusals by workers, per worker.
    pub refusals: Refusals,
    /// Workers that let an attempt go unanswered or answered it wrongly, and until when they
    /// are passed over.
    suspects: Mutex<BTreeMap<String, Suspect>>,
    /// Times a worker was passed over for not answering or answering wrongly.
    pub suspected: AtomicU64,
    _watch: Subscriber<()>,
}

/// A worker whose liveliness token says it is there but that did not answer, or answered with
/// what no real worker sends (a reply that fails its stamp, does not decode, answers another
/// request or is implausible): liveliness is presence, not health. It is passed over until
/// `until` (a circuit breaker), then probed with one request; each further failure doubles the
/// wait, up to [`MAX_SUSPECT`]. A worker that refuses a request (another CGM, say) is not
/// suspected: it is only not asked again for that request.
#[derive(Clone, Copy, Debug)]
struct Suspect {
    until: Instant,
    wait: Duration,
}

/// First wait before a silent worker is probed again, and the longest.
const FIRST_SUSPECT: Duration = Duration::from_secs(5);
const MAX_SUSPECT: Duration = Duration::from_secs(80);

impl ReconClient {
    /// Starts watching the run's workers. Each attempt waits at most `attempt_timeout` before
    /// the next worker is tried.
    pub async fn new(session: &Session, keys: &Keys, attempt_timeout: Duration) -> Result<Self, TransportError> {
        let (tx, live) = watch::channel(BTreeSet::new());
        // The callback only updates a set: it never blocks Zenoh's receive path.
        let watch = session
            .liveliness()
            .declare_subscriber(keys.alive_role(Role::DiffusionWorker))
            .history(true)
            .callback(move |s: Sample| {
                let id = last_chunk(s.key_expr().as_str()).to_string();
                tx.send_modify(|set| {
                    match s.kind() {
                        SampleKind::Put => set.insert(id),
                        SampleKind::Delete => set.remove(&id),
                    };
                });
            })
            .await
            .map_err(ctx("watching diffusion workers"))?;
        Ok(ReconClient {
            session: session.clone(),
            keys: keys.clone(),
            live,
            next: AtomicUsize::new(0),
            attempt_timeout,
            refusals: Refusals::default(),
            suspects: Mutex::default(),
            suspected: AtomicU64::new(0),
            _watch: watch,
        })
    }

    /// Live workers, sorted.
    pub fn workers(&self) -> Vec<String> {
        self.live.borrow().iter().cloned().collect()
    }

    /// Waits until at least `n` workers are alive, or `timeout` passes; returns how many are.
    pub async fn wait_for_workers(&self, n: usize, timeout: Duration) -> usize {
        let mut rx = self.live.clone();
        let _ = tokio::time::timeout(timeout, rx.wait_for(|set| set.len() >= n)).await;
        rx.borrow().len()
    }

    /// The workers to try next: those not passed over for silence, or, when every one is, all
    /// of them (a probe).
    fn candidates(&self, refused_by: &BTreeSet<String>) -> Vec<String> {
        let live: Vec<String> = self.workers().into_iter().filter(|w| !refused_by.contains(w)).collect();
        let now = Instant::now();
        let suspects = self.suspects.lock().expect("suspects lock");
        let healthy: Vec<String> =
            live.iter().filter(|w| suspects.get(*w).is_none_or(|s| s.until <= now)).cloned().collect();
        if healthy.is_empty() { live } else { healthy }
    }

    /// Passes `worker` over for a while: it let an attempt go unanswered.
    fn suspect(&self, worker: &str) {
        let mut suspects = self.suspects.lock().expect("suspects lock");
        let wait = suspects.get(worker).map_or(FIRST_SUSPECT, |s| (s.wait * 2).min(MAX_SUSPECT));
        suspects.insert(worker.to_string(), Suspect { until: Instant::now() + wait, wait });
        self.suspected.fetch_add(1, Ordering::Relaxed);
        tracing::info!(%worker, ?wait, "a worker did not answer: passed over until it is probed again");
    }

    /// Reconstructs `req` on some live worker, moving on to the next after a timeout, a
    /// vanished worker or a reply that does not fit; each live worker is tried at most twice,
    /// one that refused the request (or answered it wrongly) not again, and one that let an
    /// attempt go unanswered is passed over by later requests while others answer.
    pub async fn reconstruct(&self, req: &ReconRequest) -> Result<(Validated<Reconstruction>, String), ReconError> {
        let payload = encode(req);
        let mut tried = Vec::new();
        let mut refused_by = BTreeSet::new();
        let mut last = String::new();
        let max_attempts = 2 * self.workers().len().max(1);
        for _ in 0..max_attempts {
            let workers = self.candidates(&refused_by);
            if workers.is_empty() {
                break;
            }
            let worker = workers[self.next.fetch_add(1, Ordering::Relaxed) % workers.len()].clone();
            tried.push(worker.clone());
            match self.attempt(&worker, &payload, req).await {
                Attempt::Done(r) => {
                    if r.is_ok() {
                        self.suspects.lock().expect("suspects lock").remove(&worker);
                    }
                    return r;
                }
                Attempt::Retry(why) => {
                    tracing::debug!(%worker, %why, "reconstruction attempt failed, trying another worker");
                    self.suspect(&worker);
                    last = why;
                }
                Attempt::Refused(why) => {
                    refused_by.insert(worker);
                    last = why;
                }
            }
        }
        if tried.is_empty() {
            Err(ReconError::NoWorker)
        } else {
            Err(ReconError::Exhausted { attempts: tried.len(), tried, last })
        }
    }

    async fn attempt(&self, worker: &str, payload: &[u8], req: &ReconRequest) -> Attempt {
        let key = match self.keys.recon(worker) {
            Ok(k) => k,
            Err(e) => return Attempt::Retry(e.to_string()),
        };
        let replies = match self
            .session
            .get(key)
            .payload(payload.to_vec())
            .consolidation(ConsolidationMode::None)
            // Past our own timeout: Zenoh's would arrive as an error reply, which reads like
            // a refusal by the worker.
            .timeout(self.attempt_timeout + Duration::from_secs(1))
            .await
        {
            Ok(r) => r,
            Err(e) => {
                return Attempt::Done(Err(ReconError::Transport(
                    TransportError::new("sending a reconstruction query", e).to_string(),
                )));
            }
        };
        let mut live = self.live.clone();
        let reply = tokio::select! {
            r = tokio::time::timeout(self.attempt_timeout, replies.recv_async()) => match r {
                Err(_) => return Attempt::Retry(format!("no reply within {:?}", self.attempt_timeout)),
                Ok(Err(_)) => return Attempt::Retry("query ended without a reply".into()),
                Ok(Ok(reply)) => reply,
            },
            _ = live.wait_for(|set| !set.contains(worker)) => return Attempt::Retry("the worker left".into()),
        };
        let refused = |why: String| {
            self.refusals.refuse(worker, ReconReply::NAME, &why);
            Attempt::Refused(format!("{worker}: {why}"))
        };
        // What no real worker sends: passed over by later requests too.
        let wrong = |why: String| {
            self.suspect(worker);
            refused(why)
        };
        let sample = match reply.result() {
            Err(e) => return refused(format!("error reply: {}", String::from_utf8_lossy(&e.payload().to_bytes()))),
            Ok(sample) => sample,
        };
        let reply = open::<ReconReply>(self.keys.secret().map(|s| s.as_ref()), sample)
            .and_then(|(_, payload)| Ok(decode::<ReconReply>(&payload)?));
        match reply {
            Err(e) => wrong(format!("unusable reply: {e}")),
            Ok(r) if r.request_id != req.request_id => wrong(format!("reply to request {} instead", r.request_id)),
            Ok(ReconReply { result: Err(reason), .. }) => refused(format!("refused the request: {reason}")),
            Ok(ReconReply { result: Ok(rec), checkpoint, .. }) => match validate::reconstruction(req, rec) {
                Ok(rec) => Attempt::Done(Ok((rec, checkpoint))),
                Err(e) => wrong(e.to_string()),
            },
        }
    }
}

enum Attempt {
    Done(Result<(Validated<Reconstruction>, String), ReconError>),
    /// The worker was silent or gone: worth another try.
    Retry(String),
    /// The worker refused the request or answered it wrongly: not asked again for it.
    Refused(String),
}

impl Reconstruct for Arc<ReconClient> {
    /// Every request goes out at once, so that workers can batch them.
    async fn reconstruct_all(&self, requests: Vec<ReconRequest>) -> Result<Vec<Validated<Reconstruction>>, ReconError> {
        let mut set = JoinSet::new();
        let n = requests.len();
        for (i, req) in requests.into_iter().enumerate() {
            let client = self.clone();
            set.spawn(async move { (i, client.reconstruct(&req).await) });
        }
        let mut out: Vec<Option<Validated<Reconstruction>>> = vec![None; n];
        while let Some(done) = set.join_next().await {
            let (i, r) = done.map_err(|e| ReconError::Cancelled(e.to_string()))?;
            out[i] = Some(r?.0);
        }
        Ok(out.into_iter().map(|r| r.expect("every request task reported")).collect())
    }
}

/// A reconstruction query waiting for the batcher.
pub struct PendingRecon {
    /// When it arrived (for latency statistics).
    pub arrived: Instant,
    query: Query,
    /// The run's secret, to sign the reply with.
    secret: Option<Arc<RunSecret>>,
}

impl PendingRecon {
    /// The request it carries (size-checked, bounded decode), checked against the model the
    /// worker serves.
    pub fn request(&self, shape: &ReconShape) -> Result<Validated<ReconRequest>, Refusal> {
        let r = match self.query.payload() {
            Some(p) => decode_payload(p)?,
            None => return Err(MsgError::Frame { name: ReconRequest::NAME, why: "empty query".into() }.into()),
        };
        Ok(validate::recon_request(r, shape)?)
    }

    /// Answers with `reply` (from the batcher thread: blocking is fine there), signed with the
    /// run's secret where it has one (the stamp's sequence number is the request's id).
    pub fn answer(self, reply: &ReconReply) -> Result<(), TransportError> {
        let (key, payload) = (self.query.key_expr().clone(), encode(reply));
        let stamp = seal(
            self.secret.as_deref(),
            key.as_str(),
            Stamp { incarnation: 0, seq: reply.request_id, tag: None },
            &payload,
        );
        self.query.reply(key, payload).attachment(stamp).wait().map_err(ctx("replying"))
    }

    /// Answers with an error saying `why`.
    pub fn refuse(self, why: &str) -> Result<(), TransportError> {
        self.query.reply_err(why.to_string()).wait().map_err(ctx("replying with an error"))
    }
}

/// Declares worker `id`'s reconstruction queryable; queries go into the returned queue of
/// `capacity` (a full queue drops the query and calls `on_drop`: its requester times out and
/// tries another worker, which beats stalling Zenoh's receive path).
pub async fn serve_recon(
    session: &Session,
    keys: &Keys,
    id: &str,
    capacity: usize,
    on_queued: impl Fn() + Send + Sync + 'static,
    on_drop: impl Fn() + Send + Sync + 'static,
) -> Result<(Queryable<()>, Receiver<PendingRecon>), TransportError> {
    let key = keys.recon(id).map_err(|e| TransportError::new("reconstruction key", e.into()))?;
    let (tx, rx) = sync_channel(capacity.max(1));
    let secret = keys.secret().cloned();
    let queryable = session
        .declare_queryable(key)
        .callback(move |query: Query| {
            match tx.try_send(PendingRecon { arrived: Instant::now(), query, secret: secret.clone() }) {
                Ok(()) => on_queued(),
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => on_drop(),
            }
        })
        .await
        .map_err(ctx("declaring the reconstruction queryable"))?;
    Ok((queryable, rx))
}
