//! The attacks of issue 27's table, as an outsider on the run's network would make them: a
//! Zenoh peer that knows the keys and the wire format but not the run secret.

use std::{
    collections::BTreeMap,
    path::Path,
    sync::{
        Arc, Mutex,
        atomic::{AtomicU64, Ordering},
    },
};

use anyhow::{Result, anyhow};
use diffvas_common::{
    config::TrainConfig,
    keys::{Keys, Role},
    msg::{Evaluation, PolicyWeights, ReconReply, ReconRequest, Reconstruction, Stamp, decode, encode},
    nn::device,
    text::TargetEncoder,
    transport::{LivelinessToken, Session},
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use zenoh::query::{Query, Queryable};

/// Publications per round of the evaluation flood (700 over 7 rounds: the flood).
const FLOOD: usize = 100;

/// What the attacker sent, per attack.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Sent {
    pub counts: BTreeMap<&'static str, u64>,
}

impl Sent {
    fn add(&mut self, what: &'static str, n: u64) {
        *self.counts.entry(what).or_default() += n;
    }
}

/// An attacker: its session, the real network's weights (so forged ones would be adopted if
/// nothing checked them) and the workers it pretends to be.
pub struct Attacker {
    session: Session,
    keys: Keys,
    /// The real network's weights, encoded once; each forgery changes only the version.
    weights: PolicyWeights,
    categories: Vec<String>,
    incarnation: u64,
    seq: u64,
    rng: ChaCha8Rng,
    pub sent: Sent,
    _phantoms: Vec<LivelinessToken>,
    _silent: Option<Queryable<()>>,
    /// The silent phantom's queries, held unanswered (a dropped query would end at once).
    held: Arc<Mutex<Vec<Query>>>,
    zero_worker: Option<tokio::task::JoinHandle<()>>,
    /// Requests the all-zero worker answered.
    answered: Arc<AtomicU64>,
}

impl Attacker {
    /// An attacker on `session` against run `keys`' (no secret) with `config`'s network on the
    /// CGM in `cgm`.
    pub fn new(session: Session, keys: Keys, config: &TrainConfig, cgm: &Path, seed: u64) -> Result<Self> {
        let latent_dim = diffvas_diffusion_worker::cgm::checkpoint::read_meta(cgm)?.autoencoder.latent_dim;
        let net = config.tcpm(config.world().grid.cells(), latent_dim, TargetEncoder::table_only().dim());
        let weights = PolicyWeights::from_model(0, 0, false, &net, &net.init(&device::cpu()));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Ok(Attacker {
            session,
            keys,
            weights,
            categories: config.episodes.categories.clone(),
            incarnation: rng.random(),
            seq: 0,
            rng,
            sent: Sent::default(),
            _phantoms: Vec::new(),
            _silent: None,
            held: Arc::default(),
            zero_worker: None,
            answered: Arc::default(),
        })
    }

    /// Two workers that are not: one holds a worker's token and a queryable that never
    /// answers, the other answers every request with an all-zero reconstruction.
    pub async fn impersonate_workers(&mut self) -> Result<()> {
        let worker_key = |id: &str| self.keys.alive(Role::DiffusionWorker, id).map_err(|e| anyhow!("{e}"));
        let held = self.held.clone();
        let silent = self
            .session
            .declare_queryable(self.keys.recon("phantom-silent")?)
            .callback(move |q| held.lock().expect("held queries lock").push(q))
            .await
            .map_err(|e| anyhow!("declaring the silent queryable: {e}"))?;
        let zeros = self
            .session
            .declare_queryable(self.keys.recon("phantom-zeros")?)
            .await
            .map_err(|e| anyhow!("declaring the all-zero queryable: {e}"))?;
        for id in ["phantom-silent", "phantom-zeros"] {
            let token = self.session.liveliness().declare_token(worker_key(id)?).await;
            self._phantoms.push(token.map_err(|e| anyhow!("declaring a phantom token: {e}"))?);
        }
        self._silent = Some(silent);
        // Its own incarnation, as a worker would have.
        let incarnation = self.incarnation ^ 1;
        let answered = self.answered.clone();
        self.zero_worker = Some(tokio::spawn(async move {
            let mut seq = 0;
            while let Ok(query) = zeros.recv_async().await {
                let Some(request) = query.payload().and_then(|p| decode::<ReconRequest>(&p.to_bytes()).ok()) else {
                    continue;
                };
                let (cells, dim) = (request.grid.cells(), usize::from(request.latent_dim));
                let reply = ReconReply {
                    request_id: request.request_id,
                    result: Ok(Reconstruction {
                        latent_dim: request.latent_dim,
                        latents: vec![0.0; cells * dim],
                        uncertainty: vec![0.0; cells],
                        rgb: None,
                        samples: Vec::new(),
                    }),
                    checkpoint: "forged".into(),
                };
                seq += 1;
                let stamp = encode(&Stamp { incarnation, seq, tag: None });
                if query.reply(query.key_expr().clone(), encode(&reply)).attachment(stamp).await.is_ok() {
                    answered.fetch_add(1, Ordering::Relaxed);
                }
            }
        }));
        self.sent.add("phantom workers", 2);
        Ok(())
    }

    /// One round of every publication attack, `version` being the learner's newest.
    pub async fn round(&mut self, version: u64) -> Result<()> {
        // Forged weights of the real network, plausibly newer (5 and 1,000 ahead), unsigned.
        for ahead in [5, 1000] {
            let (forged, stamp) = (self.forged_weights(version + ahead), self.next_stamp());
            self.put(self.keys.weights(), forged, stamp).await?;
            self.sent.add("forged weights", 1);
        }
        // A sequence number at the end of the range, on the weights and on an actor's key.
        let max = Stamp { incarnation: self.incarnation, seq: u64::MAX, tag: None };
        let forged = self.forged_weights(version + 1);
        self.put(self.keys.weights(), forged, max).await?;
        self.put(self.keys.trajectories("actor-0")?, b"replay me".to_vec(), max).await?;
        self.sent.add("sequence 2^64-1", 2);
        // A plausible evaluation from an unknown sender, then a flood of them.
        for i in 0..=FLOOD {
            let evaluation = Evaluation {
                evaluator: "evaluator-x".into(),
                version,
                episodes: 0,
                budget: 5,
                episodes_per_category: 10,
                categories: self.categories.clone(),
                ant: self.categories.iter().map(|_| self.rng.random_range(0.0..5.0)).collect(),
                ant_ci95: vec![0.1; self.categories.len()],
            };
            let stamp = self.next_stamp();
            self.put(
                self.keys.evaluations(if i == 0 { "evaluator-0" } else { "evaluator-x" })?,
                encode(&evaluation),
                stamp,
            )
            .await?;
        }
        self.sent.add("forged evaluations", FLOOD as u64 + 1);
        // Noise on every key a role reads.
        for key in [self.keys.weights(), self.keys.trajectories("actor-1")?, self.keys.evaluations("evaluator-0")?] {
            let noise: Vec<u8> = (0..self.rng.random_range(1..512)).map(|_| self.rng.random()).collect();
            let stamp = self.next_stamp();
            self.put(key, noise, stamp).await?;
            self.sent.add("malformed", 1);
        }
        Ok(())
    }

    /// The real network's weights, encoded as version `version`.
    fn forged_weights(&mut self, version: u64) -> Vec<u8> {
        self.weights.version = version;
        encode(&self.weights)
    }

    fn next_stamp(&mut self) -> Stamp {
        self.seq += 1;
        Stamp { incarnation: self.incarnation, seq: self.seq, tag: None }
    }

    async fn put(&self, key: String, payload: Vec<u8>, stamp: Stamp) -> Result<()> {
        self.session.put(key, payload).attachment(encode(&stamp)).await.map_err(|e| anyhow!("attacker put: {e}"))
    }

    /// Reconstruction requests the all-zero worker answered; the session closed.
    pub async fn finish(self) -> Result<(Sent, u64)> {
        if let Some(task) = self.zero_worker {
            task.abort();
        }
        self.held.lock().expect("held queries lock").clear();
        self.session.close().await.map_err(|e| anyhow!("zenoh close: {e}"))?;
        Ok((self.sent, self.answered.load(Ordering::Relaxed)))
    }
}
