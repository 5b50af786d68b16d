//! The diffusion worker: a Zenoh queryable whose requests are merged into batches.
//!
//! The queryable's callback only timestamps each query and `try_send`s it into a bounded queue
//! (a full queue drops the query: its requester times out and retries another worker, which
//! beats stalling Zenoh's receive path). A dedicated thread owns the CGM: it takes the first
//! waiting query, gathers more until `max_batch` or `max_wait`, runs one batched
//! reconstruction (one denoiser forward per DDIM step) and answers every query, malformed ones
//! with an error reply.

use std::{
    collections::{BTreeMap, VecDeque},
    future::Future,
    sync::{
        Arc, Mutex,
        atomic::{AtomicBool, AtomicU64, Ordering},
        mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel},
    },
    time::{Duration, Instant},
};

use diffvas_common::{
    keys::{Keys, Role},
    model::cgm::{Cgm, ReconInput},
    msg::{ReconReply, ReconRequest, Reconstruction, decode, encode},
    transport::announce,
};
use serde::Serialize;
use zenoh::{Session, Wait, query::Query};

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
    /// DDIM steps per reconstruction.
    pub steps: usize,
    /// Identifier of the loaded checkpoint, echoed in replies.
    pub checkpoint: String,
}

/// Counters served as JSON on the stats queryable.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct WorkerStats {
    /// `diffusion-worker`.
    pub role: String,
    /// Instance id.
    pub id: String,
    /// Loaded checkpoint.
    pub checkpoint: String,
    /// Requests answered with a reconstruction.
    pub requests_served: u64,
    /// Requests answered with an error.
    pub requests_rejected: u64,
    /// Requests dropped because the queue was full.
    pub requests_dropped: u64,
    /// Batches run.
    pub batches: u64,
    /// Mean requests per batch.
    pub mean_batch_size: f64,
    /// Requests waiting now.
    pub queue_depth: u64,
    /// Median time from arrival to reply, ms.
    pub latency_ms_p50: f64,
    /// 99th percentile of the same, ms.
    pub latency_ms_p99: f64,
    /// Seconds since start.
    pub uptime_s: f64,
}

/// A query and when it arrived (for the latency statistics).
type Queued = (Instant, Query);

/// Shared counters: the batcher writes, the stats queryable reads.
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
    fn snapshot(&self, cfg: &WorkerConfig, started: Instant) -> WorkerStats {
        let served = self.served.load(Ordering::Relaxed);
        let rejected = self.rejected.load(Ordering::Relaxed);
        let batches = self.batches.load(Ordering::Relaxed);
        let mut lat: Vec<f64> = self.latencies.lock().expect("latency lock").iter().copied().collect();
        lat.sort_by(f64::total_cmp);
        let pct = |p: f64| if lat.is_empty() { 0.0 } else { lat[((lat.len() - 1) as f64 * p).round() as usize] };
        WorkerStats {
            role: Role::DiffusionWorker.to_string(),
            id: cfg.id.clone(),
            checkpoint: cfg.checkpoint.clone(),
            requests_served: served,
            requests_rejected: rejected,
            requests_dropped: self.dropped.load(Ordering::Relaxed),
            batches,
            mean_batch_size: if batches > 0 { (served + rejected) as f64 / batches as f64 } else { 0.0 },
            queue_depth: self.queued.load(Ordering::Relaxed),
            latency_ms_p50: pct(0.5),
            latency_ms_p99: pct(0.99),
            uptime_s: started.elapsed().as_secs_f64(),
        }
    }

    fn record_latency(&self, ms: f64) {
        let mut l = self.latencies.lock().expect("latency lock");
        if l.len() == LATENCY_WINDOW {
            l.pop_front();
        }
        l.push_back(ms);
    }
}

/// Why the worker could not start.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// A declaration failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// A key could not be built.
    #[error(transparent)]
    Key(#[from] diffvas_common::keys::KeyError),
}

fn zerr(e: impl std::fmt::Display) -> WorkerError {
    WorkerError::Zenoh(e.to_string())
}

/// Serves `cgm` on `session` until `shutdown` resolves; returns the final stats.
pub async fn run(
    session: Session,
    cfg: WorkerConfig,
    cgm: Cgm,
    shutdown: impl Future<Output = ()>,
) -> Result<WorkerStats, WorkerError> {
    let started = Instant::now();
    let counters = Arc::new(Counters::default());
    let (tx, rx): (SyncSender<Queued>, Receiver<Queued>) = sync_channel(cfg.queue.max(1));
    let c = counters.clone();
    let queryable = session
        .declare_queryable(cfg.keys.recon(&cfg.id)?)
        .callback(move |q: Query| match tx.try_send((Instant::now(), q)) {
            Ok(()) => {
                c.queued.fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                c.dropped.fetch_add(1, Ordering::Relaxed);
            }
        })
        .await
        .map_err(zerr)?;
    let stop = Arc::new(AtomicBool::new(false));
    let batcher = {
        let (cfg, counters, stop) = (cfg.clone(), counters.clone(), stop.clone());
        std::thread::Builder::new()
            .name(format!("{}-batcher", cfg.id))
            .spawn(move || batch_loop(&rx, &cgm, &cfg, &counters, &stop))
            .expect("spawn batcher thread")
    };
    let stats_queryable =
        session.declare_queryable(cfg.keys.stats(Role::DiffusionWorker, &cfg.id)?).await.map_err(zerr)?;
    let token = announce(&session, &cfg.keys, Role::DiffusionWorker, &cfg.id).await.map_err(zerr)?;
    tracing::info!(id = %cfg.id, checkpoint = %cfg.checkpoint, max_batch = cfg.max_batch, "diffusion worker serving");
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            q = stats_queryable.recv_async() => {
                let Ok(q) = q else { break };
                let json = serde_json::to_vec(&counters.snapshot(&cfg, started)).expect("stats serialise");
                if let Err(e) = q.reply(q.key_expr().clone(), json).await {
                    tracing::warn!(error = %e, "stats reply failed");
                }
            }
        }
    }
    // Leave the network first (so requesters move on), then let the batcher finish its batch.
    drop(token);
    queryable.undeclare().await.map_err(zerr)?;
    stop.store(true, Ordering::Relaxed);
    let _ = tokio::task::spawn_blocking(move || batcher.join()).await;
    let stats = counters.snapshot(&cfg, started);
    tracing::info!(served = stats.requests_served, batches = stats.batches, "diffusion worker stopped");
    Ok(stats)
}

fn batch_loop(rx: &Receiver<Queued>, cgm: &Cgm, cfg: &WorkerConfig, counters: &Counters, stop: &AtomicBool) {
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

/// Decodes and checks every query, runs the valid ones together (grouped by sample count) and
/// answers all of them.
fn serve_batch(batch: Vec<Queued>, cgm: &Cgm, cfg: &WorkerConfig, counters: &Counters) {
    let mut groups: BTreeMap<u8, Vec<(Instant, Query, ReconRequest)>> = BTreeMap::new();
    for (arrived, q) in batch {
        let bytes = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
        match decode::<ReconRequest>(&bytes).map_err(|e| e.to_string()).and_then(|r| validate(&r, cgm).map(|()| r)) {
            Ok(req) => groups.entry(req.samples).or_default().push((arrived, q, req)),
            Err(why) => {
                tracing::warn!(id = %cfg.id, %why, "rejected a reconstruction request");
                counters.rejected.fetch_add(1, Ordering::Relaxed);
                if let Err(e) = q.reply_err(why).wait() {
                    tracing::warn!(error = %e, "error reply failed");
                }
            }
        }
    }
    for (samples, group) in groups {
        let inputs: Vec<ReconInput> = group
            .iter()
            .map(|(_, _, r)| ReconInput {
                observed: r.observed.iter().map(|o| (o.cell as usize, o.rgb.clone())).collect(),
            })
            .collect();
        let outputs = cgm.reconstruct(&inputs, samples as usize, cfg.steps);
        for ((arrived, q, req), out) in group.into_iter().zip(outputs) {
            let rgb = req.decode.then(|| cgm.decode_grid(&out.latents).into_raw());
            let reply = ReconReply {
                request_id: req.request_id,
                result: Ok(Reconstruction {
                    latent_dim: cgm.latent_dim as u16,
                    latents: out.latents,
                    uncertainty: out.uncertainty,
                    rgb,
                }),
                checkpoint: cfg.checkpoint.clone(),
            };
            match q.reply(q.key_expr().clone(), encode(&reply)).wait() {
                Ok(()) => {
                    counters.served.fetch_add(1, Ordering::Relaxed);
                    counters.record_latency(arrived.elapsed().as_secs_f64() * 1e3);
                }
                Err(e) => tracing::warn!(error = %e, "reply failed"),
            }
        }
    }
}

/// Checks a request against the loaded model.
fn validate(r: &ReconRequest, cgm: &Cgm) -> Result<(), String> {
    let n = cgm.grid.cells();
    let patch_bytes = cgm.patch_px * cgm.patch_px * 3;
    if r.grid != cgm.grid {
        return Err(format!("grid {} but this worker's CGM models {}", r.grid, cgm.grid));
    }
    if r.cell_px as usize != cgm.patch_px {
        return Err(format!("cell_px {} but this worker's CGM uses {}", r.cell_px, cgm.patch_px));
    }
    if !(1..=64).contains(&r.samples) {
        return Err(format!("samples {} outside 1..=64", r.samples));
    }
    let mut seen = vec![false; n];
    for o in &r.observed {
        let c = o.cell as usize;
        if c >= n {
            return Err(format!("observed cell {c} outside the {} grid", r.grid));
        }
        if std::mem::replace(&mut seen[c], true) {
            return Err(format!("cell {c} observed twice"));
        }
        if o.rgb.len() != patch_bytes {
            return Err(format!("cell {c}: patch of {} bytes, expected {patch_bytes}", o.rgb.len()));
        }
    }
    Ok(())
}
