//! `diffvas bench system`: many simulated actors against real diffusion workers over real Zenoh,
//! in this process. A simulated actor is a task that searches a real scene with a random policy:
//! each step sends one real reconstruction request (the patches revealed so far, 4 samples, and
//! with `--decode` the decoded image R^GR needs, which the default reward does not), and each finished episode is published as a real-sized
//! [`Trajectory`] to a trajectory intake that decodes and counts it (the learner's receiving
//! side; PPO's own cost is what `diffvas bench train` measures). No policy network runs, so what
//! limits the system is the workers or the bus, and the report says which: the CPU of the
//! workers' model threads next to the whole process's.

use std::{
    path::Path,
    sync::{
        Arc, Mutex,
        atomic::{AtomicU64, Ordering},
    },
    time::{Duration, Instant},
};

use anyhow::{Context, Result};
use diffvas_common::{
    GridSpec,
    keys::Keys,
    msg::{ObservedPatch, ReconRequest, Trajectory, TrajectoryStep, validate::TrajectoryShape},
    nn::{device::DeviceChoice, tcpm::feature_width},
    scene::GriddedScene,
    transport::{Endpoints, Outbox, ReconClient, Refusals, listening_locators, open, trajectory_intake},
    world::{World, WorldConfig},
};
use diffvas_diffusion_worker::{
    batch_size,
    cgm::{Cgm, Sampler, autoencoder::PatchAutoencoderConfig, denoiser::DenoiserConfig},
    service::{WorkerConfig, run},
};
use rand::{Rng, SeedableRng, seq::IndexedRandom};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::{cpu_time::cpu_seconds, json::write_json};

/// Budget of every simulated episode.
const BUDGET: usize = 7;
/// Samples per request (the default `recon_samples`).
const SAMPLES: u8 = 4;
/// The shapes of the simulated actors' trajectories: the CGM's latent width, MiniLM's.
const LATENT_DIM: usize = 12;
const TEXT_DIM: usize = 384;
/// Client sessions the simulated actors share (many actors per process, as a real deployment
/// runs several actor processes per machine).
const CLIENT_SESSIONS: usize = 4;

/// One row: N simulated actors.
#[derive(Serialize)]
struct Row {
    actors: usize,
    workers: usize,
    /// Requests asked for decoded images.
    decode: bool,
    seconds: f64,
    episodes_per_s: f64,
    recons_per_s: f64,
    latency_p50_ms: f64,
    latency_p99_ms: f64,
    /// Requests that failed (no worker answered within the client's attempts).
    failed_requests: u64,
    /// Queries the workers' full queues dropped.
    dropped_queries: u64,
    /// Trajectories the intake's full queue dropped, or it could not decode.
    dropped_trajectories: u64,
    /// Trajectories published but not arrived when counting stopped (in flight).
    trajectories_in_flight: i64,
    /// CPU cores used by the workers' model threads.
    model_cores: f64,
    /// CPU cores used by everything else in the process (Zenoh, tasks, encoding).
    bus_cores: f64,
}

pub fn run_bench(
    actor_counts: &[usize],
    workers: usize,
    seconds: u64,
    decode: bool,
    device: DeviceChoice,
    json: Option<&Path>,
) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    let mut rows = Vec::new();
    println!(
        "{:>6} {:>7} {:>10} {:>10} {:>8} {:>8} {:>7} {:>7} {:>7} {:>6} {:>6}",
        "actors",
        "workers",
        "episodes/s",
        "recons/s",
        "p50 ms",
        "p99 ms",
        "failed",
        "dropped",
        "traj.dr",
        "model",
        "bus"
    );
    for &n in actor_counts {
        let row = rt.block_on(one_row(n, workers.max(1), seconds, decode, device))?;
        println!(
            "{:>6} {:>7} {:>10.1} {:>10.1} {:>8.1} {:>8.1} {:>7} {:>7} {:>7} {:>6.2} {:>6.2}",
            row.actors,
            row.workers,
            row.episodes_per_s,
            row.recons_per_s,
            row.latency_p50_ms,
            row.latency_p99_ms,
            row.failed_requests,
            row.dropped_queries,
            row.dropped_trajectories,
            row.model_cores,
            row.bus_cores
        );
        rows.push(row);
    }
    println!("model / bus: CPU cores of the workers' model threads / of the rest of this process");
    if let Some(path) = json {
        write_json(path, &rows)?;
    }
    Ok(())
}

/// What the simulated actors count together.
#[derive(Default)]
struct Tally {
    episodes: AtomicU64,
    recons: AtomicU64,
    failed: AtomicU64,
    published: AtomicU64,
    latencies_us: Mutex<Vec<u64>>,
}

async fn one_row(n: usize, workers: usize, seconds: u64, decode: bool, device: DeviceChoice) -> Result<Row> {
    let keys = Keys::new(&format!("bench-system-{n}"))?;
    let hub = open(&Endpoints::loopback_listener()).await?;
    let hub_at = listening_locators(&hub).await;
    let grid = GridSpec::new(5, 5);
    let mut stops = Vec::new();
    let mut served = Vec::new();
    for w in 0..workers {
        let session = open(&Endpoints::loopback_peer_of(&hub_at)).await?;
        let cgm = bench_cgm(grid, device)?;
        // The CPU's knee is known (32); an accelerator's is measured, as the worker does.
        let max_batch = if device.is_accelerator() { batch_size::calibrate(&cgm, device) } else { 32 };
        let cfg = WorkerConfig {
            id: format!("w{w}"),
            keys: keys.clone(),
            max_batch,
            max_wait: Duration::from_millis(5),
            queue: 4096,
            checkpoint: "untrained".into(),
        };
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        stops.push(stop);
        served.push(tokio::spawn(async move {
            run(session, cfg, cgm, async {
                let _ = stopped.await;
            })
            .await
            .map_err(anyhow::Error::from)
        }));
    }
    // The learner's receiving side: decode, check as the learner does, and count.
    let refusals = Arc::new(Refusals::default());
    let full = Arc::new(AtomicU64::new(0));
    let on_full = full.clone();
    let intake = trajectory_intake(&hub, &keys, 1024, refusals.clone(), Arc::default(), move |_| {
        on_full.fetch_add(1, Ordering::Relaxed);
    })
    .await?;
    let arrived = Arc::new(AtomicU64::new(0));
    let refused = Arc::new(AtomicU64::new(0));
    let (a, u) = (arrived.clone(), refused.clone());
    let shape = TrajectoryShape { cells: grid.cells(), features: feature_width(LATENT_DIM, false), text_dim: TEXT_DIM };
    let sink = std::thread::spawn(move || {
        while let Some(arrival) = intake.queue.recv() {
            match arrival.accept(shape, 0..=0) {
                Ok(_) => a.fetch_add(1, Ordering::Relaxed),
                Err(_) => u.fetch_add(1, Ordering::Relaxed),
            };
        }
    });

    let world = World::new(WorldConfig { grid, ..WorldConfig::default() });
    let scenes: Arc<Vec<GriddedScene>> = Arc::new((0..64).map(|i| world.gridded_train(i)).collect());
    let tally = Arc::new(Tally::default());
    let (stop_actors, actors_stop) = tokio::sync::watch::channel(false);
    let mut sessions = Vec::new();
    let mut clients = Vec::new();
    for _ in 0..CLIENT_SESSIONS {
        let s = open(&Endpoints::loopback_peer_of(&hub_at)).await?;
        let c = ReconClient::new(&s, &keys, Duration::from_secs(30)).await?;
        anyhow::ensure!(
            c.wait_for_workers(workers, Duration::from_secs(30)).await == workers,
            "workers did not come up"
        );
        sessions.push(s);
        clients.push(Arc::new(c));
    }
    let mut tasks = Vec::new();
    for i in 0..n {
        let (session, client) = (sessions[i % CLIENT_SESSIONS].clone(), clients[i % CLIENT_SESSIONS].clone());
        let out = Outbox::<Trajectory>::declare(&session, &keys, keys.trajectories(&format!("sim-{i}"))?).await?;
        let (scenes, tally, stop) = (scenes.clone(), tally.clone(), actors_stop.clone());
        tasks.push(tokio::spawn(simulated_actor(i, decode, client, out, scenes, tally, stop)));
    }
    // Warm up, then count over a fixed window (a measurement, not a synchronisation).
    tokio::time::sleep(Duration::from_secs(2)).await;
    let start = (Instant::now(), counts(&tally), cpu(), arrived.load(Ordering::Relaxed));
    tokio::time::sleep(Duration::from_secs(seconds)).await;
    let end = (Instant::now(), counts(&tally), cpu(), arrived.load(Ordering::Relaxed));
    let dt = (end.0 - start.0).as_secs_f64();
    let _ = stop_actors.send(true);
    for t in tasks {
        let _ = tokio::time::timeout(Duration::from_secs(60), t).await;
    }
    let mut dropped_queries = 0.0;
    for (stop, done) in stops.into_iter().zip(served) {
        let _ = stop.send(());
        let stats = tokio::time::timeout(Duration::from_secs(60), done).await.context("a worker did not stop")???;
        dropped_queries += stats.get("recon/dropped");
    }
    let mut lat = std::mem::take(&mut *tally.latencies_us.lock().expect("latency lock"));
    lat.sort_unstable();
    let pct =
        |p: f64| if lat.is_empty() { 0.0 } else { lat[((lat.len() - 1) as f64 * p).round() as usize] as f64 / 1e3 };
    for s in sessions {
        let _ = s.close().await;
    }
    let published = tally.published.load(Ordering::Relaxed);
    let arrived_all = arrived.load(Ordering::Relaxed);
    drop(hub.close().await);
    let _ = sink.join();
    let model = end.2.model - start.2.model;
    Ok(Row {
        actors: n,
        workers,
        decode,
        seconds: dt,
        episodes_per_s: (end.1.0 - start.1.0) as f64 / dt,
        recons_per_s: (end.1.1 - start.1.1) as f64 / dt,
        latency_p50_ms: pct(0.5),
        latency_p99_ms: pct(0.99),
        failed_requests: tally.failed.load(Ordering::Relaxed),
        dropped_queries: dropped_queries as u64,
        dropped_trajectories: full.load(Ordering::Relaxed) + refused.load(Ordering::Relaxed) + refusals.total(),
        trajectories_in_flight: published as i64 - arrived_all as i64,
        model_cores: model / dt,
        bus_cores: (end.2.total - start.2.total - model) / dt,
    })
}

/// A freshly initialised CGM of the default architecture, sampling by the distilled student
/// (weights do not change timing).
fn bench_cgm(grid: GridSpec, device: DeviceChoice) -> Result<Cgm> {
    let ae = PatchAutoencoderConfig::new();
    let dn = DenoiserConfig::new(grid.cells(), ae.latent_dim);
    let mut cgm = Cgm::untrained(grid, &ae, &dn, &device.open()?);
    cgm.set_sampler(Sampler::Distilled)?;
    Ok(cgm)
}

/// Random-policy episodes until told to stop.
async fn simulated_actor(
    i: usize,
    decode: bool,
    client: Arc<ReconClient>,
    out: Outbox<Trajectory>,
    scenes: Arc<Vec<GriddedScene>>,
    tally: Arc<Tally>,
    mut stop: tokio::sync::watch::Receiver<bool>,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(i as u64);
    let mut request_id = 0u64;
    while !*stop.borrow() {
        let scene = scenes.choose(&mut rng).expect("scenes");
        let n = scene.grid.cells();
        let mut observed: Vec<ObservedPatch> = Vec::new();
        let mut steps = Vec::new();
        for step in 0..BUDGET {
            request_id += 1;
            let req = ReconRequest {
                request_id,
                grid: scene.grid,
                cell_px: scene.cell_px as u16,
                observed: observed.clone(),
                samples: SAMPLES,
                decode,
                return_samples: false,
                latent_dim: PatchAutoencoderConfig::new().latent_dim as u16,
                seed: request_id,
            };
            let sent = Instant::now();
            let reply = tokio::select! {
                r = client.reconstruct(&req) => r,
                _ = stop.changed() => return,
            };
            match reply {
                Ok(_) => {
                    tally.recons.fetch_add(1, Ordering::Relaxed);
                    tally.latencies_us.lock().expect("latency lock").push(sent.elapsed().as_micros() as u64);
                }
                Err(_) => {
                    tally.failed.fetch_add(1, Ordering::Relaxed);
                }
            }
            let legal: Vec<bool> = (0..n).map(|c| observed.iter().all(|o| o.cell as usize != c)).collect();
            let free: Vec<usize> = (0..n).filter(|&c| legal[c]).collect();
            let cell = *free.choose(&mut rng).expect("a free cell");
            observed.push(ObservedPatch { cell: cell as u16, rgb: scene.patch(cell) });
            steps.push(TrajectoryStep {
                inputs: vec![rng.random(); n * feature_width(LATENT_DIM, false)],
                legal,
                action: cell as u16,
                log_prob: -(free.len() as f32).ln(),
                value: 0.0,
                reward: 0.0,
                done: step + 1 == BUDGET,
                routed: None,
            });
        }
        tally.episodes.fetch_add(1, Ordering::Relaxed);
        let traj = Trajectory {
            actor: format!("sim-{i}"),
            policy_version: 0,
            targets: vec!["ship".into()],
            target_embedding: vec![0.0; TEXT_DIM],
            budget: BUDGET as u32,
            found: 0,
            target_cells: vec![false; n],
            steps,
        };
        if out.put(&traj).await.is_ok() {
            tally.published.fetch_add(1, Ordering::Relaxed);
        }
    }
}

fn counts(t: &Tally) -> (u64, u64) {
    (t.episodes.load(Ordering::Relaxed), t.recons.load(Ordering::Relaxed))
}

/// CPU seconds of this process, and of the model's threads: the workers' batchers (named
/// `<id>-batcher`) and the compute pool the backend runs matrix products on (unnamed threads,
/// which carry the process's name; the main thread, which only waits here, is left out).
struct Cpu {
    total: f64,
    model: f64,
}

fn cpu() -> Cpu {
    let read = |p: &Path| std::fs::read_to_string(p).unwrap_or_default().trim().to_string();
    let total = cpu_seconds(Path::new("/proc/self/stat")).unwrap_or(0.0);
    let own_name = read(Path::new("/proc/self/comm"));
    let pid = std::process::id().to_string();
    let mut model = 0.0;
    for task in std::fs::read_dir("/proc/self/task").into_iter().flatten().flatten() {
        let name = read(&task.path().join("comm"));
        let pool = name == own_name && task.file_name().to_string_lossy() != pid;
        if (name.ends_with("-batcher") || pool)
            && let Some(t) = cpu_seconds(&task.path().join("stat"))
        {
            model += t;
        }
    }
    Cpu { total, model }
}
