//! The whole system on this machine as child processes of this binary over loopback Zenoh:
//! the learner listens on a free port (the hub), workers, the evaluator and actors connect to
//! it and listen on their own ports, which Zenoh's gossip passes around so that every pair
//! meshes directly. Used by `diffvas train`, `diffvas bench train` and `diffvas bench soak`.

use std::{
    fs::{File, OpenOptions},
    net::{TcpListener, TcpStream},
    path::{Path, PathBuf},
    process::{Child, Command, ExitStatus, Stdio},
    time::{Duration, Instant},
};

use anyhow::{Context, Result, bail};
use diffvas_common::auth::RunSecret;

use crate::cgm::SamplerArgs;

/// What to start.
pub struct FleetSpec<'a> {
    /// Actor processes.
    pub actors: usize,
    /// Diffusion-worker processes.
    pub workers: usize,
    /// CGM checkpoint the workers serve.
    pub cgm: &'a Path,
    /// How and where the workers sample (the learner trains on the same device).
    pub sampler: &'a SamplerArgs,
    /// The workers' largest batch (`None`: each measures its own).
    pub max_batch: Option<usize>,
    /// The learner continues the checkpoint in `policy_dir`.
    pub resume: bool,
    /// Start the evaluator too.
    pub evaluator: bool,
    /// The run's training configuration (TOML).
    pub config: &'a Path,
    /// The learner's checkpoint directory.
    pub policy_dir: &'a Path,
    /// One log file per process goes here.
    pub logs: &'a Path,
}

/// A started system.
pub struct System {
    /// Its processes.
    pub fleet: Fleet,
    /// Run name (key prefix).
    pub run: String,
    /// The learner's listening endpoint.
    pub hub: String,
}

/// One child process of a run.
pub struct Member {
    /// Process id: learner-0, diffusion-worker-0, …
    pub id: String,
    pub child: Child,
    /// Its command line, to start it again.
    args: Vec<String>,
}

/// The child processes of a run; dropping it stops them.
pub struct Fleet {
    /// The learner first.
    pub members: Vec<Member>,
    logs: PathBuf,
}

impl Fleet {
    fn spawn(&mut self, id: &str, args: &[String]) -> Result<()> {
        let log = self.log(id);
        let out = File::create(&log).with_context(|| format!("creating {}", log.display()))?;
        let child = launch(id, args, out)?;
        self.members.push(Member { id: id.to_string(), child, args: args.to_vec() });
        Ok(())
    }

    /// Child `id`'s log file.
    pub fn log(&self, id: &str) -> PathBuf {
        self.logs.join(format!("{id}.log"))
    }

    /// The first child that has exited, with its status.
    pub fn exited(&mut self) -> Option<(String, ExitStatus)> {
        self.members.iter_mut().find_map(|m| Some((m.id.clone(), m.child.try_wait().ok()??)))
    }

    /// `kill -9` of child `id`, then the same command again, as its supervisor would restart
    /// it (its log goes on in the same file).
    pub fn crash_and_restart(&mut self, id: &str) -> Result<()> {
        let log = self.log(id);
        let m =
            self.members.iter_mut().find(|m| m.id == id).with_context(|| format!("no process {id} in the fleet"))?;
        m.child.kill().with_context(|| format!("killing {id}"))?;
        m.child.wait()?;
        let out = OpenOptions::new().append(true).open(&log).with_context(|| format!("opening {}", log.display()))?;
        m.child = launch(id, &m.args, out)?;
        Ok(())
    }

    /// SIGTERM to every child still running, then wait (SIGKILL after 10 s).
    pub fn stop(&mut self) {
        for Member { child: c, .. } in &mut self.members {
            if matches!(c.try_wait(), Ok(None)) {
                let _ = Command::new("kill").arg("-TERM").arg(c.id().to_string()).status();
            }
        }
        let deadline = Instant::now() + Duration::from_secs(10);
        for Member { id, child: c, .. } in &mut self.members {
            while matches!(c.try_wait(), Ok(None)) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(50));
            }
            if matches!(c.try_wait(), Ok(None)) {
                tracing::warn!(%id, "did not stop on SIGTERM; killing");
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

impl Drop for Fleet {
    fn drop(&mut self) {
        self.stop();
    }
}

/// This binary with `args`, its output into `log`.
fn launch(id: &str, args: &[String], log: File) -> Result<Child> {
    Command::new(std::env::current_exe()?)
        .args(args)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("starting {id}"))
}

fn free_port() -> Result<u16> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// Starts the learner (the hub), the workers, the evaluator and the actors; `None` when the
/// learner finished at once (a resumed run with nothing left to do).
pub fn start(spec: &FleetSpec) -> Result<Option<System>> {
    let run_name = format!("train-{}-{}", std::process::id(), free_port()?);
    let port = free_port()?;
    let hub = format!("tcp/127.0.0.1:{port}");
    let (config, cgm) = (spec.config.display().to_string(), spec.cgm.display().to_string());
    // A new secret for each start of the run (all its processes start together): only they
    // can publish into it, whoever else shares the network.
    let secret = spec.logs.join("run.secret");
    let _ = std::fs::remove_file(&secret);
    RunSecret::create(&secret)?;
    let secret = secret.display().to_string();
    let common = |role: &str, id: &str| -> Vec<String> {
        [role, "--id", id, "--run", &run_name, "--run-secret", &secret].iter().map(|s| s.to_string()).collect()
    };
    let mut fleet = Fleet { members: Vec::new(), logs: spec.logs.to_path_buf() };
    let mut learner = common("learner", "learner-0");
    learner.extend(["--config", &config, "--out", &spec.policy_dir.display().to_string()].map(String::from));
    learner.extend(["--cgm", &cgm, "--listen", &hub].map(String::from));
    // The learner trains where the workers sample; actors stay on their CPUs.
    learner.extend(["--device".to_string(), spec.sampler.device.device.to_string()]);
    if spec.resume {
        learner.push("--resume".into());
    }
    fleet.spawn("learner-0", &learner)?;
    // The hub is up when its port accepts connections.
    let deadline = Instant::now() + Duration::from_secs(120);
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        if let Some((_, status)) = fleet.exited() {
            anyhow::ensure!(
                status.success(),
                "the learner exited ({status}) before listening; see {}",
                fleet.log("learner-0").display()
            );
            return Ok(None);
        }
        if Instant::now() > deadline {
            bail!("the learner did not listen on {hub} within 120 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let peer = ["--connect", &hub, "--listen", "tcp/127.0.0.1:0"].map(String::from);
    for i in 0..spec.workers {
        let id = format!("diffusion-worker-{i}");
        let mut a = common("diffusion-worker", &id);
        a.extend(["--checkpoint".to_string(), cgm.clone()]);
        a.extend(spec.sampler.to_args());
        if let Some(n) = spec.max_batch {
            a.extend(["--max-batch".to_string(), n.to_string()]);
        }
        a.extend(peer.clone());
        fleet.spawn(&id, &a)?;
    }
    // The evaluator before the actors, so that it is there when a short run finishes.
    if spec.evaluator {
        let mut a = common("evaluator", "evaluator-0");
        a.extend(["--config".to_string(), config.clone()]);
        a.extend(peer.clone());
        fleet.spawn("evaluator-0", &a)?;
    }
    for i in 0..spec.actors {
        let id = format!("actor-{i}");
        let mut a = common("actor", &id);
        a.extend(["--config", &config, "--seed", &(1000 + i).to_string()].map(String::from));
        a.extend(peer.clone());
        fleet.spawn(&id, &a)?;
    }
    Ok(Some(System { fleet, run: run_name, hub }))
}
