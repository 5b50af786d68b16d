//! The diffusion worker over loopback Zenoh (explicit endpoints, multicast scouting off):
//! concurrent requests are merged, two workers share load, a dead worker's requests move to
//! another, bad requests get error replies, and stats come one reply per process.

use std::{sync::Arc, time::Duration};

use diffvas_common::{
    GridSpec,
    keys::{Keys, Role},
    msg::{ObservedPatch, ReconReply, ReconRequest, Reconstruction, RoleStats, Stamp, decode, encode},
    nn::device,
    reconstruct::ReconError,
    transport::{Endpoints, ReconClient, announce, listening_locators, open, query_stats},
};
use diffvas_diffusion_worker::{
    cgm::{Cgm, Sampler, autoencoder::PatchAutoencoderConfig, denoiser::DenoiserConfig},
    service::{WorkerConfig, run},
};
use tokio::{sync::oneshot, task::JoinHandle, time::timeout};
use zenoh::{Session, query::ConsolidationMode};

const GRID: GridSpec = GridSpec::new(3, 3);
const PX: usize = 8;
/// Bound on every await, so a broken test fails instead of hanging.
const T: Duration = Duration::from_secs(60);

fn tiny_cgm() -> Cgm {
    let dev = device::cpu();
    dev.seed(5);
    let ae = PatchAutoencoderConfig::new().with_patch_px(PX).with_latent_dim(4).with_channels(8);
    let dn = DenoiserConfig::new(GRID.cells(), 4).with_d_model(16).with_layers(1).with_heads(2);
    let mut cgm = Cgm::untrained(GRID, &ae, &dn, &dev);
    cgm.set_sampler(Sampler::Ddim { steps: 2 }).unwrap();
    cgm
}

struct Worker {
    locators: Vec<String>,
    stop: oneshot::Sender<()>,
    done: JoinHandle<RoleStats>,
}

async fn spawn_worker(id: &str, keys: &Keys, max_batch: usize, max_wait_ms: u64) -> Worker {
    let session = timeout(T, open(&Endpoints::loopback_listener())).await.unwrap().unwrap();
    let locators = listening_locators(&session).await;
    let cfg = WorkerConfig {
        id: id.into(),
        keys: keys.clone(),
        max_batch,
        max_wait: Duration::from_millis(max_wait_ms),
        queue: 256,
        checkpoint: format!("test-{id}"),
    };
    let (stop, stopped) = oneshot::channel::<()>();
    let done = tokio::spawn(async move {
        let stats = run(session.clone(), cfg, tiny_cgm(), async {
            let _ = stopped.await;
        })
        .await
        .unwrap();
        session.close().await.unwrap();
        stats
    });
    Worker { locators, stop, done }
}

async fn client_session(workers: &[&Worker]) -> Session {
    let locators: Vec<String> = workers.iter().flat_map(|w| w.locators.clone()).collect();
    timeout(T, open(&Endpoints::connecting_to(&locators))).await.unwrap().unwrap()
}

fn request(id: u64, observed: &[u16]) -> ReconRequest {
    ReconRequest {
        request_id: id,
        grid: GRID,
        cell_px: PX as u16,
        observed: observed
            .iter()
            .map(|&cell| ObservedPatch { cell, rgb: vec![(cell * 20) as u8; PX * PX * 3] })
            .collect(),
        samples: 3,
        decode: id == 0,
        return_samples: false,
        latent_dim: 4,
        seed: id,
    }
}

async fn stats_of(session: &Session, keys: &Keys, id: &str) -> RoleStats {
    let key = keys.stats(Role::DiffusionWorker, id).unwrap();
    let mut all = timeout(T, query_stats(session, &key, Duration::from_secs(5))).await.unwrap().unwrap();
    assert_eq!(all.len(), 1, "one reply from {id}");
    all.remove(0)
}

async fn stop(w: Worker) -> RoleStats {
    w.stop.send(()).unwrap();
    timeout(T, w.done).await.unwrap().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_requests_are_merged_into_batches() {
    let keys = Keys::new("batching").unwrap();
    let w = spawn_worker("w0", &keys, 16, 200).await;
    let session = client_session(&[&w]).await;
    let client = Arc::new(ReconClient::new(&session, &keys, Duration::from_secs(10)).await.unwrap());
    assert_eq!(client.wait_for_workers(1, T).await, 1);
    let mut tasks = Vec::new();
    for i in 0..16u64 {
        let c = client.clone();
        tasks.push(tokio::spawn(async move { c.reconstruct(&request(i, &[0, (i % 8 + 1) as u16])).await }));
    }
    for (i, t) in tasks.into_iter().enumerate() {
        let (rec, checkpoint) = timeout(T, t).await.unwrap().unwrap().unwrap();
        assert_eq!(checkpoint, "test-w0");
        assert_eq!(rec.latents.len(), 9 * 4);
        assert_eq!(rec.uncertainty.len(), 9);
        // Observed cells are held at their latents: no spread across samples.
        assert!(rec.uncertainty[0] < 1e-5, "observed cell uncertainty {}", rec.uncertainty[0]);
        assert!(rec.uncertainty.iter().enumerate().any(|(c, u)| c != 0 && *u > 1e-3));
        assert_eq!(rec.rgb.as_ref().map(Vec::len), (i == 0).then_some(24 * 24 * 3));
    }
    let stats = stats_of(&session, &keys, "w0").await;
    let (batches, mean) = (stats.get("recon/batches"), stats.get("recon/mean_batch"));
    println!("16 concurrent requests: {batches} batches, mean batch {mean:.1}");
    assert_eq!(stats.get("recon/served"), 16.0);
    assert!(mean > 1.0, "requests were not merged: {stats:?}");
    assert_eq!(stats.labels["checkpoint"], "test-w0");
    session.close().await.unwrap();
    assert_eq!(stop(w).await.get("recon/served"), 16.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_workers_share_the_load() {
    let keys = Keys::new("sharing").unwrap();
    let (a, b) = (spawn_worker("wa", &keys, 4, 5).await, spawn_worker("wb", &keys, 4, 5).await);
    let session = client_session(&[&a, &b]).await;
    let client = ReconClient::new(&session, &keys, Duration::from_secs(10)).await.unwrap();
    assert_eq!(client.wait_for_workers(2, T).await, 2);
    for i in 0..12 {
        timeout(T, client.reconstruct(&request(i, &[4]))).await.unwrap().unwrap();
    }
    let (sa, sb) = (stats_of(&session, &keys, "wa").await, stats_of(&session, &keys, "wb").await);
    let (a_served, b_served) = (sa.get("recon/served"), sb.get("recon/served"));
    assert_eq!(a_served + b_served, 12.0);
    assert!(a_served >= 4.0 && b_served >= 4.0, "unbalanced: {a_served} / {b_served}");
    // A wildcard query gets one reply per process, each on its own key.
    let all = timeout(T, query_stats(&session, &keys.stats_any(), Duration::from_secs(5))).await.unwrap().unwrap();
    let ids: Vec<&str> = all.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(ids, ["wa", "wb"]);
    session.close().await.unwrap();
    stop(a).await;
    stop(b).await;
}

/// A worker "wa" that is there (token, queryable) and never answers.
struct Silent {
    session: Session,
    _queryable: zenoh::query::Queryable<()>,
    _token: diffvas_common::transport::LivelinessToken,
}

/// A [`Silent`] worker handing each query to `on_query`, beside a real worker "wb"; and a
/// client session connected to both, with its client once it sees both workers.
async fn silent_beside_real(
    keys: &Keys,
    attempt_timeout: Duration,
    on_query: impl Fn(zenoh::query::Query) + Send + Sync + 'static,
) -> (Silent, Worker, Session, Arc<ReconClient>) {
    let silent = open(&Endpoints::loopback_listener()).await.unwrap();
    let silent_locators = listening_locators(&silent).await;
    let queryable = silent.declare_queryable(keys.recon("wa").unwrap()).callback(on_query).await.unwrap();
    let token = announce(&silent, keys, Role::DiffusionWorker, "wa").await.unwrap();
    let b = spawn_worker("wb", keys, 4, 5).await;
    let locators: Vec<String> = silent_locators.into_iter().chain(b.locators.clone()).collect();
    let session = open(&Endpoints::connecting_to(&locators)).await.unwrap();
    let client = Arc::new(ReconClient::new(&session, keys, attempt_timeout).await.unwrap());
    assert_eq!(client.wait_for_workers(2, T).await, 2);
    (Silent { session: silent, _queryable: queryable, _token: token }, b, session, client)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_dead_workers_request_is_retried_on_another() {
    let keys = Keys::new("failover").unwrap();
    // "wa" accepts queries and then dies without answering; "wb" is a real worker.
    let (got_query, query_arrived) = tokio::sync::mpsc::unbounded_channel::<()>();
    let held = Arc::new(std::sync::Mutex::new(Vec::new()));
    let h = held.clone();
    let (dying, b, session, client) = silent_beside_real(&keys, Duration::from_millis(1500), move |q| {
        h.lock().unwrap().push(q);
        let _ = got_query.send(());
    })
    .await;
    assert_eq!(client.workers(), vec!["wa".to_string(), "wb".to_string()]);
    // The first attempt goes to "wa" (round robin starts at the first worker).
    let c = client.clone();
    let pending = tokio::spawn(async move { c.reconstruct(&request(7, &[1, 2])).await });
    let mut query_arrived = query_arrived;
    timeout(T, query_arrived.recv()).await.unwrap().unwrap();
    held.lock().unwrap().clear();
    dying.session.close().await.unwrap();
    let (rec, checkpoint) = timeout(T, pending).await.unwrap().unwrap().unwrap();
    assert_eq!(checkpoint, "test-wb", "answered by the surviving worker");
    assert_eq!(rec.uncertainty.len(), 9);
    session.close().await.unwrap();
    stop(b).await;
}

/// A phantom worker: its liveliness token and queryable are there, it never answers. After
/// its first silence the client passes it over (probing it again only after a while), so
/// requests go to the worker that answers instead of every other one waiting out a timeout.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_worker_that_never_answers_is_passed_over() {
    let keys = Keys::new("phantom").unwrap();
    let held = Arc::new(std::sync::Mutex::new(Vec::new()));
    let h = held.clone();
    let (phantom, b, session, client) =
        silent_beside_real(&keys, Duration::from_millis(500), move |q| h.lock().unwrap().push(q)).await;
    for id in 0..20 {
        let (_, checkpoint) = timeout(T, client.reconstruct(&request(id, &[1]))).await.unwrap().unwrap();
        assert_eq!(checkpoint, "test-wb");
    }
    // Round robin alone would have sent it 10 of the 20; the breaker sends it its first and
    // at most the probes of its backoff (5 s, then 10 s, ...).
    let asked = held.lock().unwrap().len();
    assert!((1..=3).contains(&asked), "the phantom was asked {asked} times");
    assert!(client.suspected.load(std::sync::atomic::Ordering::Relaxed) >= 1);
    held.lock().unwrap().clear();
    session.close().await.unwrap();
    phantom.session.close().await.unwrap();
    stop(b).await;
}

/// A worker that answers every request at once, with an all-zero reconstruction of the right
/// shape (what a forger or a broken decoder sends): each reply is refused, and the worker is
/// passed over as a silent one is, not asked again by every other request.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_worker_that_answers_with_zeros_is_passed_over() {
    let keys = Keys::new("zeros").unwrap();
    let (queries, mut to_answer) = tokio::sync::mpsc::unbounded_channel::<zenoh::query::Query>();
    let (forger, b, session, client) =
        silent_beside_real(&keys, Duration::from_millis(500), move |q| _ = queries.send(q)).await;
    let answering = tokio::spawn(async move {
        let mut answered = 0;
        while let Some(q) = to_answer.recv().await {
            let req: ReconRequest = decode(&q.payload().unwrap().to_bytes()).unwrap();
            let cells = req.grid.cells();
            let rec = Reconstruction {
                latent_dim: req.latent_dim,
                latents: vec![0.0; cells * usize::from(req.latent_dim)],
                uncertainty: vec![0.0; cells],
                rgb: None,
                samples: Vec::new(),
            };
            let reply = ReconReply { request_id: req.request_id, result: Ok(rec), checkpoint: "forged".into() };
            let stamp = Stamp { incarnation: 9, seq: answered, tag: None };
            q.reply(q.key_expr().clone(), encode(&reply)).attachment(encode(&stamp)).await.unwrap();
            answered += 1;
        }
        answered
    });
    for id in 0..20 {
        let (_, checkpoint) = timeout(T, client.reconstruct(&request(id, &[1]))).await.unwrap().unwrap();
        assert_eq!(checkpoint, "test-wb");
    }
    let refused = client.refusals.per_peer().get("wa").copied().unwrap_or(0);
    assert!((1..=3).contains(&refused), "the forger was asked {refused} times");
    assert!(client.suspected.load(std::sync::atomic::Ordering::Relaxed) >= 1);
    session.close().await.unwrap();
    forger.session.close().await.unwrap();
    answering.abort();
    stop(b).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn bad_requests_get_error_replies() {
    let keys = Keys::new("bad").unwrap();
    let w = spawn_worker("w0", &keys, 4, 5).await;
    let session = client_session(&[&w]).await;
    let client = ReconClient::new(&session, &keys, Duration::from_secs(10)).await.unwrap();
    client.wait_for_workers(1, T).await;
    let mut wrong_grid = request(1, &[0]);
    wrong_grid.grid = GridSpec::new(5, 5);
    let mut short_patch = request(2, &[0]);
    short_patch.observed[0].rgb.truncate(10);
    let mut twice = request(3, &[4]);
    twice.observed.push(twice.observed[0].clone());
    let mut off_grid = request(4, &[0]);
    off_grid.observed[0].cell = 9;
    let mut other_latent = request(6, &[0]);
    other_latent.latent_dim = 8;
    let cases = [
        (wrong_grid, "grid 5x5"),
        (short_patch, "10 bytes"),
        (twice, "twice"),
        (off_grid, "outside"),
        (other_latent, "latent width 8 asked for"),
    ];
    for (req, needle) in cases {
        match timeout(T, client.reconstruct(&req)).await.unwrap() {
            // A refusing worker is not asked twice for the same request.
            Err(ReconError::Exhausted { attempts: 1, last, .. }) => assert!(last.contains(needle), "{last}"),
            other => panic!("expected one refusal containing {needle:?}, got {other:?}"),
        }
    }
    assert_eq!(client.refusals.total(), 5);
    // Raw garbage, straight to the queryable.
    let replies = session
        .get(keys.recon("w0").unwrap())
        .payload(vec![1u8, 2, 3])
        .consolidation(ConsolidationMode::None)
        .await
        .unwrap();
    let reply = timeout(T, replies.recv_async()).await.unwrap().unwrap();
    let err = reply.result().expect_err("garbage must get an error reply");
    assert!(String::from_utf8_lossy(&err.payload().to_bytes()).contains("ReconRequest"));
    // The worker survived all of it.
    timeout(T, client.reconstruct(&request(5, &[0]))).await.unwrap().unwrap();
    let stats = stats_of(&session, &keys, "w0").await;
    assert_eq!((stats.get("recon/rejected"), stats.get("recon/served")), (6.0, 1.0));
    session.close().await.unwrap();
    stop(w).await;
}
