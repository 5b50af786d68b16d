//! What the process-level tests share: `diffvas` role processes with their logs, and waiting
//! on the stats every process serves.

// Each test binary uses its own part.
#![allow(dead_code)]

use std::{
    fs::File,
    future::Future,
    net::TcpListener,
    path::{Path, PathBuf},
    process::{Child, Command, Stdio},
    time::{Duration, Instant},
};

use diffvas_common::{
    msg::RoleStats,
    transport::{Session, query_stats},
};
use tokio::time::{sleep, timeout};

/// Bound on every wait for the system to reach a state.
pub const T: Duration = Duration::from_secs(120);
/// How often a test looks at the stats while it waits.
pub const POLL: Duration = Duration::from_millis(100);

/// `path` in this repository.
pub fn repo(path: &str) -> String {
    format!("{}/../{path}", env!("CARGO_MANIFEST_DIR"))
}

pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The `diffvas` binary under test, as a command.
pub fn diffvas() -> Command {
    Command::new(env!("CARGO_BIN_EXE_diffvas"))
}

/// A tiny training configuration in `<dir>/tiny.toml` (the run never ends by itself).
pub fn tiny_config(dir: &Path) -> PathBuf {
    let config = dir.join("tiny.toml");
    std::fs::write(
        &config,
        "[episodes]\nconcurrent = 4\nrecon_samples = 2\n\
         [ppo]\nsteps_per_update = 48\nminibatch = 24\nepochs = 1\n\
         [schedule]\ntotal_episodes = 1000000\neval_every = 0\ncheckpoint_every = 1\n",
    )
    .unwrap();
    config
}

/// `diffvas learner` on `models/cgm`, checkpointing to `out` (network flags to add).
pub fn learner_args(config: &Path, out: &Path) -> Vec<String> {
    let mut a: Vec<String> = vec!["learner".into(), "--cgm".into(), repo("models/cgm")];
    a.extend(["--config".into(), config.display().to_string()]);
    a.extend(["--out".into(), out.display().to_string()]);
    a
}

/// `diffvas diffusion-worker` serving `models/cgm` (network flags to add).
pub fn worker_args(id: &str) -> Vec<String> {
    vec!["diffusion-worker".into(), "--checkpoint".into(), repo("models/cgm"), "--id".into(), id.into()]
}

/// `diffvas actor` (network flags to add).
pub fn actor_args(id: &str, seed: u64, config: &Path) -> Vec<String> {
    let mut a: Vec<String> = vec!["actor".into(), "--id".into(), id.into(), "--seed".into(), seed.to_string()];
    a.extend(["--config".into(), config.display().to_string()]);
    a
}

/// One role process, its stderr in `<dir>/<id>.log`; killed if the test ends without
/// stopping it.
pub struct Role {
    pub id: String,
    child: Child,
    log: PathBuf,
}

impl Role {
    /// `diffvas ARGS`.
    pub fn start(dir: &Path, id: &str, args: &[String]) -> Role {
        let mut command = diffvas();
        command.args(args);
        Role::spawn(dir, id, command)
    }

    /// `command` (a `diffvas` command line, perhaps run through a wrapper or elsewhere).
    pub fn spawn(dir: &Path, id: &str, mut command: Command) -> Role {
        let log = dir.join(format!("{id}.log"));
        let child =
            command.env("RUST_LOG", "info").stdout(Stdio::null()).stderr(File::create(&log).unwrap()).spawn().unwrap();
        Role { id: id.to_string(), child, log }
    }

    pub fn kill_9(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    pub fn log_lines(&self) -> usize {
        self.log().lines().count()
    }

    /// SIGTERM, then waits for a clean exit.
    pub fn stop(mut self) {
        let _ = Command::new("kill").arg("-TERM").arg(self.child.id().to_string()).status();
        let started = Instant::now();
        while self.child.try_wait().unwrap().is_none() {
            if started.elapsed() > T {
                let _ = self.child.kill();
                panic!("{} did not stop on SIGTERM; log:\n{}", self.id, self.log());
            }
            std::thread::sleep(POLL);
        }
    }
}

impl Drop for Role {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Every process's stats now, through `watcher`'s session.
pub async fn stats(watcher: &Session) -> Vec<RoleStats> {
    timeout(T, query_stats(watcher, "diffvas/*/stats/**", Duration::from_secs(1)))
        .await
        .expect("stats answer in time")
        .unwrap()
}

pub fn of<'a>(all: &'a [RoleStats], id: &str) -> Option<&'a RoleStats> {
    all.iter().find(|s| s.id == id)
}

/// Polls `watcher`'s stats until `done` holds; returns them and how long it took.
pub async fn until(watcher: &Session, what: &str, done: impl Fn(&[RoleStats]) -> bool) -> (Vec<RoleStats>, Duration) {
    until_with(|| stats(watcher), what, done).await
}

/// Polls the stats `fetch` gets until `done` holds; returns them and how long it took.
pub async fn until_with<F: Future<Output = Vec<RoleStats>>>(
    mut fetch: impl FnMut() -> F,
    what: &str,
    done: impl Fn(&[RoleStats]) -> bool,
) -> (Vec<RoleStats>, Duration) {
    let started = Instant::now();
    let last = std::sync::Mutex::new(Vec::new());
    let got = timeout(T, async {
        loop {
            let all = fetch().await;
            if done(&all) {
                return all;
            }
            *last.lock().unwrap() = all;
            sleep(POLL).await;
        }
    })
    .await
    .unwrap_or_else(|_| panic!("timed out waiting until {what}; last seen:\n{}", seen(&last.lock().unwrap())));
    (got, started.elapsed())
}

/// Every role's id, version and metrics, a line each: what a timeout shows to tell why.
fn seen(all: &[RoleStats]) -> String {
    let line = |s: &RoleStats| format!("{} v{} {:?}", s.id, s.version, s.metrics);
    all.iter().map(line).collect::<Vec<_>>().join("\n")
}

pub fn metric(all: &[RoleStats], id: &str, name: &str) -> f64 {
    of(all, id).map_or(0.0, |s| s.get(name))
}

pub fn version(all: &[RoleStats], id: &str) -> u64 {
    of(all, id).map_or(0, |s| s.version)
}
