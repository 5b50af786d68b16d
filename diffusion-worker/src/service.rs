//! The diffusion worker process: a reconstruction queryable whose requests are merged into
//! batches. The transport hands each query to a bounded queue (a full queue drops it: its
//! requester times out and tries another worker). A dedicated thread owns the CGM: it takes
//! the first waiting query, gathers more until `max_batch` or `max_wait`, answers them all
//! through [`crate::serve::answer`] (misfitting requests get an error reply naming why).
//!
//! If the batcher thread dies, the worker withdraws its liveliness token and stops: a worker
//! is never announced while nothing answers.

use std::{
    collections::VecDeque,
    future::Future,
    sync::{
        Arc, Mutex,
        atomic::{AtomicBool, AtomicU64, Ordering},
        mpsc::{Receiver, RecvTimeoutError},
    },
    time::{Duration, Instant},
};

use diffvas_common::{
    keys::{Keys, Role},
    msg::{ReconReply, RoleStats},
    transport::{PendingRecon, Session, TransportError, announce, serve_recon, serve_stats},
};

use crate::{
    cgm::Cgm,
    serve::{answer, shape},
};

/// How a worker batches and samples.
#[derive(Clone, Debug)]
pub struct WorkerConfig {
    /// Instance id, e.g. `diffusion-worker-0`.
    pub id: String,
    /// Run keys.
    pub keys: Keys,
    /// Largest batch, in requests.
    pub max_batch: usize,
    /// Longest a batch waits for more requests after its first.
    pub max_wait: Duration,
    /// Queued requests beyond which new ones are dropped.
    pub queue: usize,
    /// Identifier of the loaded checkpoint, echoed in replies.
    pub checkpoint: String,
}

/// Shared counters: the batcher writes, the stats task reads.
#[derive(Default)]
struct Counters {
    served: AtomicU64,
    rejected: AtomicU64,
    dropped: AtomicU64,
    batches: AtomicU64,
    queued: AtomicU64,
    /// Most recent latencies, ms (bounded).
    latencies: Mutex<VecDeque<f64>>,
}

const LATENCY_WINDOW: usize = 4096;

impl Counters {
    fn snapshot(&self, cfg: &WorkerConfig, sampler: &str, started: Instant) -> RoleStats {
        let served = self.served.load(Ordering::Relaxed);
        let rejected = self.rejected.load(Ordering::Relaxed);
        let batches = self.batches.load(Ordering::Relaxed);
        let mut lat: Vec<f64> = self.latencies.lock().expect("latency lock").iter().copied().collect();
        lat.sort_by(f64::total_cmp);
        let pct = |p: f64| if lat.is_empty() { 0.0 } else { lat[((lat.len() - 1) as f64 * p).round() as usize] };
        let mean_batch = if batches > 0 { (served + rejected) as f64 / batches as f64 } else { 0.0 };
        let mut s = RoleStats::new(Role::DiffusionWorker, &cfg.id, started)
            .metric("recon/served", served as f64)
            .metric("recon/rejected", rejected as f64)
            .metric("recon/dropped", self.dropped.load(Ordering::Relaxed) as f64)
            .metric("recon/batches", batches as f64)
            .metric("recon/max_batch", cfg.max_batch as f64)
            .metric("recon/mean_batch", mean_batch)
            .metric("recon/queue_depth", self.queued.load(Ordering::Relaxed) as f64)
            .metric("recon/latency_p50_ms", pct(0.5))
            .metric("recon/latency_p99_ms", pct(0.99));
        s.labels.insert("checkpoint".into(), cfg.checkpoint.clone());
        s.labels.insert("sampler".into(), sampler.to_string());
        s
    }

    fn record_latency(&self, ms: f64) {
        let mut l = self.latencies.lock().expect("latency lock");
        if l.len() == LATENCY_WINDOW {
            l.pop_front();
        }
        l.push_back(ms);
    }
}

/// Why the worker stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// The network failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A key could not be built.
    #[error(transparent)]
    Key(#[from] diffvas_common::keys::KeyError),
    /// The batcher thread died; the worker withdrew from the run.
    #[error("the batcher thread failed: {0}")]
    Batcher(String),
}

/// Serves `cgm` on `session` until `shutdown` resolves; returns the final stats.
pub async fn run(
    session: Session,
    cfg: WorkerConfig,
    cgm: Cgm,
    shutdown: impl Future<Output = ()>,
) -> Result<RoleStats, WorkerError> {
    let started = Instant::now();
    let sampler = cgm.sampling();
    let counters = Arc::new(Counters::default());
    let (queued, dropped) = (counters.clone(), counters.clone());
    let (queryable, rx) = serve_recon(
        &session,
        &cfg.keys,
        &cfg.id,
        cfg.queue,
        move || {
            queued.queued.fetch_add(1, Ordering::Relaxed);
        },
        move || {
            dropped.dropped.fetch_add(1, Ordering::Relaxed);
        },
    )
    .await?;
    let stop = Arc::new(AtomicBool::new(false));
    let batcher = {
        let (cfg, counters, stop) = (cfg.clone(), counters.clone(), stop.clone());
        std::thread::Builder::new()
            .name(format!("{}-batcher", cfg.id))
            .spawn(move || batch_loop(&rx, &cgm, &cfg, &counters, &stop))
            .expect("spawn batcher thread")
    };
    let batcher = tokio::task::spawn_blocking(move || batcher.join());
    let _stats = {
        let (counters, cfg, sampler) = (counters.clone(), cfg.clone(), sampler.clone());
        serve_stats(&session, cfg.keys.stats(Role::DiffusionWorker, &cfg.id)?, move || {
            counters.snapshot(&cfg, &sampler, started)
        })
        .await?
    };
    let token = announce(&session, &cfg.keys, Role::DiffusionWorker, &cfg.id).await?;
    tracing::info!(id = %cfg.id, checkpoint = %cfg.checkpoint, %sampler, max_batch = cfg.max_batch, "diffusion worker serving");
    tokio::pin!(shutdown);
    tokio::pin!(batcher);
    let died = tokio::select! {
        _ = &mut shutdown => None,
        joined = &mut batcher => Some(match joined {
            Ok(Err(panic)) => panic.downcast_ref::<String>().cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "panicked".into()),
            _ => "stopped".into(),
        }),
    };
    // Leave the network first (so requesters move on), then let the batcher finish its batch.
    drop(token);
    drop(queryable);
    stop.store(true, Ordering::Relaxed);
    if let Some(why) = died {
        tracing::error!(id = %cfg.id, %why, "batcher thread died; withdrew from the run");
        return Err(WorkerError::Batcher(why));
    }
    let _ = batcher.await;
    let stats = counters.snapshot(&cfg, &sampler, started);
    tracing::info!(
        served = stats.get("recon/served"),
        batches = stats.get("recon/batches"),
        "diffusion worker stopped"
    );
    Ok(stats)
}

fn batch_loop(rx: &Receiver<PendingRecon>, cgm: &Cgm, cfg: &WorkerConfig, counters: &Counters, stop: &AtomicBool) {
    loop {
        let first = match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(item) => item,
            Err(RecvTimeoutError::Timeout) if !stop.load(Ordering::Relaxed) => continue,
            Err(_) => return,
        };
        let mut batch = vec![first];
        let deadline = Instant::now() + cfg.max_wait;
        while batch.len() < cfg.max_batch {
            let left = deadline.saturating_duration_since(Instant::now());
            match rx.recv_timeout(left) {
                Ok(item) => batch.push(item),
                Err(_) => break,
            }
        }
        counters.queued.fetch_sub(batch.len() as u64, Ordering::Relaxed);
        counters.batches.fetch_add(1, Ordering::Relaxed);
        serve_batch(batch, cgm, cfg, counters);
    }
}

/// Decodes and checks every query, answers the valid ones together and refuses the rest.
fn serve_batch(batch: Vec<PendingRecon>, cgm: &Cgm, cfg: &WorkerConfig, counters: &Counters) {
    let shape = shape(cgm);
    let mut pending = Vec::new();
    let mut requests = Vec::new();
    for p in batch {
        match p.request(&shape) {
            Ok(r) => {
                requests.push(r);
                pending.push(p);
            }
            Err(e) => refuse(p, &e.to_string(), cfg, counters),
        }
    }
    for ((p, req), rec) in pending.into_iter().zip(&requests).zip(answer(cgm, &requests)) {
        // Counted before the reply leaves, so that whoever holds the reply sees it counted.
        counters.served.fetch_add(1, Ordering::Relaxed);
        counters.record_latency(p.arrived.elapsed().as_secs_f64() * 1e3);
        let reply = ReconReply { request_id: req.request_id, result: Ok(rec), checkpoint: cfg.checkpoint.clone() };
        if let Err(e) = p.answer(&reply) {
            tracing::debug!(error = %e, "reply failed");
        }
    }
}

fn refuse(p: PendingRecon, why: &str, cfg: &WorkerConfig, counters: &Counters) {
    // Counted before the reply leaves, as for served requests.
    let n = counters.rejected.fetch_add(1, Ordering::Relaxed) + 1;
    if n.is_power_of_two() {
        tracing::warn!(id = %cfg.id, %why, rejected = n, "rejected a reconstruction request");
    }
    if let Err(e) = p.refuse(why) {
        tracing::debug!(error = %e, "error reply failed");
    }
}
