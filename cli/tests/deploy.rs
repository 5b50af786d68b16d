//! The shipped deployment, as processes: `deploy/make-certs.sh` certificates, the
//! `deploy/zenoh/secure/` configs (TLS with client certificates on every link, access control
//! by certificate name), and a cluster spread over network namespaces.
//!
//! - Access control: the learner hosts the TLS router; a worker, an actor and the test's
//!   monitor join as clients. A process holding an actor's certificate publishes well-formed
//!   weights of a far newer version: the router drops them and the actor never adopts them,
//!   while the same weights from the learner's identity are adopted (so the check can fail). A
//!   client whose certificate another CA signed is not let in at all.
//! - Three hosts: network namespaces joined by veth links — router + learner, a worker, two
//!   actors — train through the router over TLS; the actors' link goes down long enough for
//!   the router to drop them and comes back: they reconnect by themselves and go on. Skips,
//!   saying why, where namespaces cannot be made (they need root).
// Process-level: built and run with `--features process-tests` (`.ci/run` runs them all).
#![cfg(feature = "process-tests")]

mod roles;
#[allow(dead_code)] // the in-process tests' helpers; this file uses one
mod support;

use std::{
    os::unix::fs::symlink,
    path::{Path, PathBuf},
    process::Command,
    sync::{
        Arc,
        atomic::{AtomicU64, Ordering},
    },
};

use diffvas_common::{
    config::TrainConfig,
    keys::{Keys, Role as Kind},
    msg::{PolicyWeights, RoleStats, Stamp, encode, validate::MAX_VERSION_JUMP},
    nn::device,
    text::TargetEncoder,
    transport::{Endpoints, Session, zenoh_config},
};
use diffvas_diffusion_worker::cgm::checkpoint::read_meta;
use roles::{Role, T, free_port, metric, repo, until, until_with, version};
use tokio::time::timeout;

const RUN: &str = "deploy";

/// A test CA, its instances' certificates and the router config naming them, made by
/// `deploy/make-certs.sh`.
struct Pki {
    dir: PathBuf,
}

impl Pki {
    /// Certificates for `instances`, whose router names include `hosts`.
    fn make(dir: &Path, hosts: &[&str], instances: &[&str]) -> Pki {
        let mut command = Command::new(repo("deploy/make-certs.sh"));
        command.arg(dir);
        for host in hosts {
            command.args(["--router-host", host]);
        }
        let out = command.args(instances).output().unwrap();
        assert!(out.status.success(), "make-certs.sh: {}", String::from_utf8_lossy(&out.stderr));
        Pki { dir: dir.to_path_buf() }
    }

    /// The router's config with the access-control policy for these instances.
    fn router_config(&self) -> String {
        self.dir.join("router.json5").display().to_string()
    }

    /// A working directory for `instance`'s process: the shipped configs read `certs/`.
    fn workdir(&self, instance: &str) -> PathBuf {
        let dir = self.dir.join(format!("as-{instance}"));
        if !dir.exists() {
            std::fs::create_dir(&dir).unwrap();
            symlink(self.dir.join(instance), dir.join("certs")).unwrap();
        }
        dir
    }

    /// The shipped client config as `instance`, dialling `router`, for a session of this test
    /// process (whose one working directory cannot be every instance's).
    fn client(&self, instance: &str, router: &str) -> zenoh::Config {
        let mut ep = Endpoints::connecting_to(&[router.to_string()]);
        ep.config_file = Some(repo("deploy/zenoh/secure/client.json5").into());
        let mut c = zenoh_config(&ep).unwrap();
        for (key, file) in
            [("root_ca_certificate", "ca.pem"), ("connect_certificate", "cert.pem"), ("connect_private_key", "key.pem")]
        {
            let path = self.dir.join(instance).join(file).display().to_string();
            c.insert_json5(&format!("transport/link/tls/{key}"), &format!("{path:?}")).unwrap();
        }
        c
    }

    /// A session of this test process as `instance`.
    async fn open(&self, instance: &str, router: &str) -> Session {
        timeout(T, zenoh::open(self.client(instance, router))).await.unwrap().unwrap()
    }
}

/// Where a role stands towards the router.
#[derive(Clone, Copy)]
enum Link<'a> {
    /// Hosts it, listening on this endpoint (`secure/router.json5`).
    Hosts(&'a str),
    /// Dials it at this endpoint (`secure/client.json5`).
    Dials(&'a str),
}

/// `program` run in network namespace `netns` (`ip netns exec`), or here.
fn on_host(netns: Option<&str>, program: impl AsRef<std::ffi::OsStr>) -> Command {
    match netns {
        Some(ns) => {
            let mut c = Command::new("ip");
            c.args(["netns", "exec", ns]).arg(program);
            c
        }
        None => Command::new(program),
    }
}

/// A `diffvas` role as `instance` (its id and its certificate) with the secure configs, in
/// network namespace `netns`.
fn secure_role(pki: &Pki, dir: &Path, netns: Option<&str>, instance: &str, link: Link, args: Vec<String>) -> Role {
    let (config, flag, router) = match link {
        Link::Hosts(at) => (pki.router_config(), "--listen", at),
        Link::Dials(at) => (repo("deploy/zenoh/secure/client.json5"), "--connect", at),
    };
    let mut command = on_host(netns, env!("CARGO_BIN_EXE_diffvas"));
    command.args(args).args(["--run", RUN, flag, router, "--zenoh-config", &config]);
    command.current_dir(pki.workdir(instance));
    Role::spawn(dir, instance, command)
}

/// Weights the actor would adopt if they reached it: the network the learner builds (its grid,
/// `models/cgm`'s latent width, the text table's width), version `version`.
fn forged_weights(config: &Path, version: u64) -> Vec<u8> {
    let train = TrainConfig::load(config).unwrap();
    let latent_dim = read_meta(Path::new(&repo("models/cgm"))).unwrap().autoencoder.latent_dim;
    let net = train.tcpm(train.world().grid.cells(), latent_dim, TargetEncoder::table_only().dim());
    encode(&PolicyWeights::from_model(version, 0, false, &net, &net.init(&device::cpu())))
}

/// Publishes `payload` on the run's weights once someone subscribes (so the put leaves this
/// process and it is the router that decides), five times, stamped as round `round` of
/// `incarnation` (later rounds continue the sequence rather than replay it).
async fn publish_weights(session: &Session, payload: Vec<u8>, incarnation: u64, round: u64) {
    let publisher = support::matched_publisher(session, Keys::new(RUN).unwrap().weights()).await;
    for seq in round * 5..round * 5 + 5 {
        publisher.put(payload.clone()).attachment(encode(&Stamp { incarnation, seq, tag: None })).await.unwrap();
    }
}

/// The instances of the access-control tests: those a run starts, and spares whose
/// certificates a test process uses.
const INSTANCES: &[&str] =
    &["learner-0", "diffusion-worker-0", "diffusion-worker-1", "actor-0", "actor-1", "evaluator-0", "monitor"];

/// A learner hosting the TLS router, a worker and an actor (each as its own instance, with the
/// certificates of [`INSTANCES`] in a directory of its own), once the actor trains the policy
/// through the router; the test watches as `monitor`.
struct SecureRun {
    dir: tempfile::TempDir,
    pki: Pki,
    router: String,
    config: PathBuf,
    watcher: Session,
    roles: Vec<Role>,
}

impl SecureRun {
    async fn start() -> SecureRun {
        let temp = tempfile::tempdir().unwrap();
        let dir = temp.path();
        let certs = Pki::make(&dir.join("certs"), &[], INSTANCES);
        let pki = &certs;
        let config = roles::tiny_config(dir);
        let router = format!("tls/127.0.0.1:{}", free_port());
        let policy = roles::learner_args(&config, &dir.join("policy"));
        let roles = vec![
            secure_role(pki, dir, None, "learner-0", Link::Hosts(&router), policy),
            secure_role(
                pki,
                dir,
                None,
                "diffusion-worker-0",
                Link::Dials(&router),
                roles::worker_args("diffusion-worker-0"),
            ),
            secure_role(pki, dir, None, "actor-0", Link::Dials(&router), roles::actor_args("actor-0", 0, &config)),
        ];
        let watcher = pki.open("monitor", &router).await;
        until(&watcher, "the actor trains the policy through the TLS router", |s| {
            version(s, "learner-0") >= 2
                && metric(s, "learner-0", "intake/episodes/actor-0") > 0.0
                && version(s, "actor-0") >= 1
        })
        .await;
        SecureRun { dir: temp, pki: certs, router, config, watcher, roles }
    }

    async fn stop(self, sessions: Vec<Session>) {
        for s in sessions.into_iter().chain([self.watcher]) {
            timeout(T, s.close()).await.unwrap().unwrap();
        }
        for r in self.roles.into_iter().rev() {
            r.stop();
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_router_lets_only_the_learner_publish_weights_and_only_its_cas_certificates_in() {
    let run = SecureRun::start().await;
    let (pki, router, config, watcher) = (&run.pki, &run.router, &run.config, &run.watcher);

    // An actor's certificate, stolen or misused: the router lets its holder in as an actor
    // (its liveliness reaches the learner) but drops its weights.
    let rogue = pki.open("actor-1", router).await;
    let alive = Keys::new(RUN).unwrap().alive(Kind::Actor, "actor-1").unwrap();
    let _token = rogue.liveliness().declare_token(alive).await.unwrap();
    until(watcher, "the learner sees the rogue join", |s| metric(s, "learner-0", "members/actor/actor-1") == 1.0).await;
    // Far newer, yet within the jump an actor accepts (`MAX_VERSION_JUMP`): only the router
    // stands in the way.
    let forged = MAX_VERSION_JUMP / 2;
    let before = roles::stats(watcher).await;
    // Each publication is repeated on every poll, so that neither the refusal below nor the
    // adoption after it hangs on one delivery (a loaded machine once lost the race).
    let (rounds, watching) = (AtomicU64::new(0), watcher);
    let republish = |session: &Session, version: u64, incarnation: u64| {
        let (payload, round) = (forged_weights(config, version), rounds.fetch_add(1, Ordering::Relaxed));
        let session = session.clone();
        async move {
            timeout(T, publish_weights(&session, payload, incarnation, round)).await.unwrap();
            roles::stats(watching).await
        }
    };
    let forge = || republish(&rogue, forged, 0xbad);
    forge().await;
    // Had the forgery reached the actor, it would hold its version and skip every real one
    // after it: it follows the learner past the forgery instead.
    let published = version(&roles::stats(watcher).await, "learner-0");
    let (after, _) = until_with(forge, "the actor adopts a version the learner published after the forgery", |s| {
        version(s, "actor-0") > published
    })
    .await;
    assert!(version(&after, "actor-0") < forged, "the actor adopted the forged weights");
    let refused = |s: &[RoleStats]| metric(s, "actor-0", "weights/refused");
    assert_eq!(refused(&after), refused(&before), "the forgery never reached the actor to be refused there");

    // The same message from the learner's identity is adopted: the check can fail.
    let stolen_learner = pki.open("learner-0", router).await;
    let control = forged + 1000;
    until_with(
        || republish(&stolen_learner, control, 0x600d),
        "the actor adopts the learner identity's weights",
        |s| version(s, "actor-0") == control,
    )
    .await;

    // A certificate from another CA does not get a session at all.
    let other = Pki::make(&run.dir.path().join("other-ca"), &[], &["actor-0"]);
    let mut stranger = other.client("actor-0", router);
    stranger.insert_json5("connect/timeout_ms", "3000").unwrap();
    stranger.insert_json5("connect/exit_on_failure", "true").unwrap();
    assert!(timeout(T, zenoh::open(stranger)).await.unwrap().is_err(), "a stranger's certificate opens no session");

    run.stop(vec![rogue, stolen_learner]).await;
}

/// A queryable of `session` on `key` that counts the queries it gets and answers none.
async fn counting_queryable(session: &Session, key: String) -> (zenoh::query::Queryable<()>, Arc<AtomicU64>) {
    let asked = Arc::new(AtomicU64::new(0));
    let count = asked.clone();
    let q = session.declare_queryable(key).callback(move |_| _ = count.fetch_add(1, Ordering::Relaxed)).await.unwrap();
    (q, asked)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn each_instance_may_send_only_on_its_own_keys() {
    let run = SecureRun::start().await;
    let (pki, router, watcher, keys) = (&run.pki, &run.router, &run.watcher, Keys::new(RUN).unwrap());
    let learner = |s: &[RoleStats], name: &str| metric(s, "learner-0", name);
    // An actor's certificate used against the others' keys, and a worker's and an evaluator's
    // on their own keys for the control: whatever reaches the learner is counted there.
    let actor = pki.open("actor-1", router).await;
    let worker = pki.open("diffusion-worker-1", router).await;
    let worker_elsewhere = pki.open("diffusion-worker-1", router).await;
    let evaluator = pki.open("evaluator-0", router).await;
    let before = roles::stats(watcher).await;

    // Trajectories and evaluations: each round puts the forgeries first and the controls after
    // them, so once two rounds of controls are counted the first forgeries had their chance.
    let publishers = [
        support::matched_publisher(&actor, keys.trajectories("actor-0").unwrap()).await,
        support::matched_publisher(&actor, keys.trajectories("actor-9").unwrap()).await,
        support::matched_publisher(&actor, keys.evaluations("evaluator-9").unwrap()).await,
    ];
    let own = support::matched_publisher(&actor, keys.trajectories("actor-1").unwrap()).await;
    let evaluation = support::matched_publisher(&evaluator, keys.evaluations("evaluator-0").unwrap()).await;
    let round = || async {
        for p in &publishers {
            p.put(b"forged".to_vec()).await.unwrap();
        }
        own.put(b"own key".to_vec()).await.unwrap();
        evaluation.put(b"own key".to_vec()).await.unwrap();
        roles::stats(watcher).await
    };
    // What reached the learner from `peer`'s key since `before` (each arrival is refused there:
    // none is a stamped message).
    let n = |s: &[RoleStats], peer: &str| {
        let refused = |s: &[RoleStats]| learner(s, &format!("intake/refused/{peer}"));
        refused(s) - refused(&before)
    };
    let (after, _) = until_with(round, "two rounds of the controls reach the learner", |s| {
        n(s, "actor-1") >= 2.0 && n(s, "evaluator-0") >= 2.0
    })
    .await;
    assert_eq!(n(&after, "actor-0"), 0.0, "actor-1 put on actor-0's trajectory key");
    assert_eq!(n(&after, "actor-9"), 0.0, "actor-1 put on another actor's trajectory key");
    assert_eq!(n(&after, "evaluator-9"), 0.0, "an actor put an evaluation");

    // A worker's presence and queryable: only a worker, and only under its own id. The controls
    // are declared last; the actor, seeing the worker's token, asks its queryable.
    let worker_token = |id: &str| keys.alive(Kind::DiffusionWorker, id).unwrap();
    let _tokens = [
        actor.liveliness().declare_token(worker_token("phantom-a")).await.unwrap(),
        worker_elsewhere.liveliness().declare_token(worker_token("phantom-b")).await.unwrap(),
    ];
    let (_q1, intercepted_by_actor) = counting_queryable(&actor, keys.recon("diffusion-worker-0").unwrap()).await;
    let (_q2, intercepted_by_worker) = counting_queryable(&worker_elsewhere, keys.recon_any()).await;
    let (_q3, asked) = counting_queryable(&worker, keys.recon("diffusion-worker-1").unwrap()).await;
    let _control = worker.liveliness().declare_token(worker_token("diffusion-worker-1")).await.unwrap();
    let (seen, _) = until(watcher, "the learner sees the worker's own token and the actor asks its queryable", |s| {
        learner(s, "members/diffusion-worker/diffusion-worker-1") == 1.0 && asked.load(Ordering::Relaxed) > 0
    })
    .await;
    assert_eq!(learner(&seen, "members/diffusion-worker/phantom-a"), 0.0, "an actor holds a worker's token");
    assert_eq!(learner(&seen, "members/diffusion-worker/phantom-b"), 0.0, "a worker holds another worker's token");
    assert_eq!(intercepted_by_actor.load(Ordering::Relaxed), 0, "an actor serves a worker's reconstructions");
    assert_eq!(intercepted_by_worker.load(Ordering::Relaxed), 0, "a worker serves every worker's reconstructions");
    // Training goes on through the real worker.
    let episodes = learner(&seen, "intake/episodes/actor-0");
    until(watcher, "the actor goes on delivering episodes", |s| learner(s, "intake/episodes/actor-0") > episodes).await;

    run.stop(vec![actor, worker, worker_elsewhere, evaluator]).await;
}

/// The instances of deploy/README.md's three-machine example, whose policy the shipped
/// `secure/router.json5` holds.
const EXAMPLE: &[&str] = &[
    "router",
    "learner-0",
    "diffusion-worker-b0",
    "actor-c0",
    "actor-c1",
    "actor-c2",
    "actor-c3",
    "evaluator-0",
    "monitor",
];

/// `deploy/access-policy.sh` on the shipped router config for `instances`.
fn access_policy(instances: &[&str]) -> std::process::Output {
    Command::new(repo("deploy/access-policy.sh"))
        .arg(repo("deploy/zenoh/secure/router.json5"))
        .args(instances)
        .output()
        .unwrap()
}

#[test]
fn the_shipped_router_config_is_what_access_policy_writes_for_the_example() {
    let out = access_policy(EXAMPLE);
    assert!(out.status.success(), "access-policy.sh: {}", String::from_utf8_lossy(&out.stderr));
    let shipped = std::fs::read_to_string(repo("deploy/zenoh/secure/router.json5")).unwrap();
    assert_eq!(String::from_utf8(out.stdout).unwrap(), shipped, "rerun deploy/access-policy.sh for the example");
    // An id that would widen a key expression is refused by name.
    let out = access_policy(&["actor-c0", "actor-*"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("'actor-*' is not an instance id"));
}

/// Network namespaces joined to a hub namespace by veth links, deleted (with their links) on drop.
struct Hosts {
    names: Vec<String>,
}

/// `ip ARGS`, its error output on failure.
fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip").args(args).output().map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
    }
}

impl Hosts {
    /// A hub namespace and `spokes` namespaces, spoke `k` linked to the hub as 10.213.k.2 ↔
    /// 10.213.k.1 (k from 1).
    fn make(tag: &str, spokes: usize) -> Result<Hosts, String> {
        let mut hosts = Hosts { names: Vec::new() };
        let hub = format!("dv{tag}hub");
        hosts.add(&hub)?;
        for k in 1..=spokes {
            let spoke = format!("dv{tag}s{k}");
            hosts.add(&spoke)?;
            let (near, far) = (format!("dv{tag}h{k}"), format!("dv{tag}s{k}"));
            ip(&["link", "add", &near, "netns", &hub, "type", "veth", "peer", "name", &far, "netns", &spoke])?;
            for (ns, dev, addr) in
                [(&hub, &near, format!("10.213.{k}.1/24")), (&spoke, &far, format!("10.213.{k}.2/24"))]
            {
                ip(&["-n", ns, "addr", "add", &addr, "dev", dev])?;
                ip(&["-n", ns, "link", "set", dev, "up"])?;
            }
        }
        Ok(hosts)
    }

    fn add(&mut self, name: &str) -> Result<(), String> {
        ip(&["netns", "add", name])?;
        self.names.push(name.to_string());
        ip(&["-n", name, "link", "set", "lo", "up"])?;
        // As deploy/README.md advises for a router host: give up on a vanished peer's unacked
        // data after ~6 s, not Linux's default ~15 min, in which the router keeps that client
        // (and its liveliness token) because closing its link waits on the full socket.
        ip(&["netns", "exec", name, "sysctl", "-q", "-w", "net.ipv4.tcp_retries2=5"])
    }

    fn hub(&self) -> &str {
        &self.names[0]
    }

    fn spoke(&self, k: usize) -> &str {
        &self.names[k]
    }

    /// Takes spoke `k`'s link to the hub down or up (from the spoke's side).
    fn set_link(&self, k: usize, up: bool) {
        // The spoke's end of the veth pair is named as its namespace.
        ip(&["-n", self.spoke(k), "link", "set", self.spoke(k), if up { "up" } else { "down" }]).unwrap();
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for name in self.names.iter().rev() {
            let _ = ip(&["netns", "del", name]);
        }
    }
}

/// A process as `diffvas monitor --json` lists it.
#[derive(serde::Deserialize)]
struct Listed {
    stats: Option<RoleStats>,
}

/// The router: `zenohd` where it is installed (`.ci/run` installs the version diffvas links,
/// `DIFFVAS_ZENOHD` names another), else none and the learner hosts it.
fn zenohd() -> Option<PathBuf> {
    let named = std::env::var_os("DIFFVAS_ZENOHD").map(PathBuf::from);
    let on_path = std::env::var_os("PATH")
        .and_then(|p| std::env::split_paths(&p).map(|d| d.join("zenohd")).find(|f| f.is_file()));
    named.or(on_path)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
#[ignore = "needs root and iproute2 for its network namespaces; .ci/run runs it where it can"]
async fn three_hosts_train_through_the_router_and_actors_reconnect_after_their_link_comes_back() {
    let tag = format!("{}", std::process::id() % 100_000);
    let hosts = Hosts::make(&tag, 2)
        .unwrap_or_else(|e| panic!("cannot make network namespaces ({e}): this test needs root and iproute2"));
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    // The router answers at 10.213.1.1 (the worker's side) and 10.213.2.1 (the actors').
    let (to_worker, to_actors) = ("tls/10.213.1.1:7447", "tls/10.213.2.1:7447");
    let instances = ["router", "learner-0", "diffusion-worker-0", "actor-0", "actor-1", "monitor"];
    let pki = Pki::make(&dir.join("certs"), &["10.213.1.1", "10.213.2.1"], &instances);
    let config = roles::tiny_config(dir);
    let (hub, workers, actors) = (hosts.hub(), hosts.spoke(1), hosts.spoke(2));
    let role = |ns: &str, instance, link, args| secure_role(&pki, dir, Some(ns), instance, link, args);

    let policy = roles::learner_args(&config, &dir.join("policy"));
    let (router, learner) = match zenohd() {
        Some(zenohd) => {
            let mut command = on_host(Some(hub), &zenohd);
            command.args(["-c", &pki.router_config()]).current_dir(pki.workdir("router"));
            println!("router: {}", zenohd.display());
            let router = Role::spawn(dir, "zenohd", command);
            (Some(router), role(hub, "learner-0", Link::Dials("tls/127.0.0.1:7447"), policy))
        }
        None => {
            println!("router: the learner (no zenohd installed)");
            (None, role(hub, "learner-0", Link::Hosts("tls/0.0.0.0:7447"), policy))
        }
    };
    let worker = role(workers, "diffusion-worker-0", Link::Dials(to_worker), roles::worker_args("diffusion-worker-0"));
    let a0 = role(actors, "actor-0", Link::Dials(to_actors), roles::actor_args("actor-0", 0, &config));
    let a1 = role(actors, "actor-1", Link::Dials(to_actors), roles::actor_args("actor-1", 1, &config));

    // What the test sees, it sees through `diffvas monitor` on the hub host.
    let monitor = || {
        let mut command = on_host(Some(hub), env!("CARGO_BIN_EXE_diffvas"));
        command.args(["monitor", "--once", "--json", "--run", RUN]);
        command.args(["--zenoh-config", &repo("deploy/zenoh/secure/client.json5"), "--connect", "tls/10.213.1.1:7447"]);
        command.current_dir(pki.workdir("monitor"));
        async move {
            let out = tokio::task::spawn_blocking(move || command.output()).await.unwrap().unwrap();
            assert!(out.status.success(), "monitor: {}", String::from_utf8_lossy(&out.stderr));
            let listed: Vec<Listed> = serde_json::from_slice(&out.stdout).unwrap();
            listed.into_iter().filter_map(|p| p.stats).collect::<Vec<RoleStats>>()
        }
    };
    let episodes = |s: &[RoleStats], id| metric(s, "learner-0", &format!("intake/episodes/{id}"));
    let (all, took) = until_with(monitor, "both actors train the policy across the hosts", |s| {
        version(s, "learner-0") >= 2 && episodes(s, "actor-0") > 0.0 && episodes(s, "actor-1") > 0.0
    })
    .await;
    println!("three hosts: version {} after {took:?}", version(&all, "learner-0"));

    // The actors' host loses its link for longer than a Zenoh lease: the router drops them.
    hosts.set_link(2, false);
    let member = |s: &[RoleStats], id: &str| metric(s, "learner-0", &format!("members/actor/{id}"));
    let (gone, took) = until_with(monitor, "the learner sees both actors leave", |s| {
        member(s, "actor-0") == 0.0 && member(s, "actor-1") == 0.0
    })
    .await;
    println!("actors' link down: the learner saw them leave after {took:?}");
    hosts.set_link(2, true);
    let (_, took) = until_with(monitor, "both actors reconnect and deliver episodes again", |s| {
        member(s, "actor-0") == 1.0
            && member(s, "actor-1") == 1.0
            && episodes(s, "actor-0") > episodes(&gone, "actor-0")
            && episodes(s, "actor-1") > episodes(&gone, "actor-1")
    })
    .await;
    println!("actors' link up: both delivering again after {took:?}");
    // And they follow the learner again: a version it made after the outage reaches them.
    let (_, took) = until_with(monitor, "the actors act with a version newer than any before the outage", |s| {
        version(s, "actor-0") > version(&all, "learner-0") && version(s, "actor-1") > version(&all, "learner-0")
    })
    .await;
    println!(
        "actors on a new version {took:?} later (the learner was at {} before the outage)",
        version(&all, "learner-0")
    );

    for r in [a0, a1, worker, learner] {
        r.stop();
    }
    drop(router); // zenohd is killed: its own shutdown is not under test
    drop(hosts);
}

/// The shipped systemd units pass `systemd-analyze verify` (keys, sections, values); only the
/// binaries they start are absent on a test machine.
#[test]
#[ignore = "needs systemd-analyze; .ci/run runs it where it can"]
fn the_systemd_units_verify() {
    let dir = tempfile::tempdir().unwrap();
    let mut units = Vec::new();
    for entry in std::fs::read_dir(repo("deploy/systemd")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|x| x == "service") {
            let copy = dir.path().join(path.file_name().unwrap());
            std::fs::copy(&path, &copy).unwrap();
            units.push(copy);
        }
    }
    assert!(units.len() >= 4, "{units:?}");
    let out = Command::new("systemd-analyze").args(["verify", "--man=no"]).args(&units).output().unwrap();
    let text = String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    let problems: Vec<&str> = text.lines().filter(|l| !l.contains("is not executable: No such file")).collect();
    assert!(problems.is_empty(), "systemd-analyze verify: {problems:?}");
}
