//! The whole system as processes: `diffvas train` with a tiny config starts the learner, one
//! diffusion worker, two actors and an evaluator over loopback Zenoh; the policy version
//! advances, both actors' trajectories arrive and both act with a trained version, the
//! evaluations reach the checkpoint, and the checkpoint resumes at its version.
// Process-level: built and run with `--features process-tests` (`.ci/run` runs them all).
#![cfg(feature = "process-tests")]

use std::{
    path::Path,
    process::{Command, Output, Stdio},
    sync::{
        Arc,
        atomic::{AtomicBool, Ordering},
    },
    time::{Duration, Instant},
};

use diffvas_learner::checkpoint::read_meta;

/// Longest one `diffvas train` of these tests may take before it is killed and the test fails.
const DEADLINE: Duration = Duration::from_secs(600);

/// Runs `cmd` to completion, or kills it and panics after [`DEADLINE`].
fn output_within_deadline(cmd: &mut Command) -> Output {
    let mut child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > DEADLINE {
            let _ = child.kill();
            panic!("diffvas train did not finish within {DEADLINE:?}");
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    child.wait_with_output().unwrap()
}

fn cgm() -> String {
    format!("{}/../models/cgm", env!("CARGO_MANIFEST_DIR"))
}

fn tiny_config(dir: &Path, total: u64) -> std::path::PathBuf {
    let path = dir.join(format!("tiny-{total}.toml"));
    let text = format!(
        "[episodes]\nconcurrent = 4\nrecon_samples = 2\n\
         [ppo]\nsteps_per_update = 48\nminibatch = 24\nepochs = 1\n\
         [schedule]\ntotal_episodes = {total}\neval_every = 2\neval_episodes = 2\ncheckpoint_every = 1\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// `diffvas train` with its output piped (as under `nohup` or a service manager); returns its stderr.
fn train(out: &Path, config: &Path, resume: bool) -> String {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_diffvas"));
    cmd.args(["train", "--actors", "2", "--workers", "1", "--eval-episodes", "0", "--cgm", &cgm()]);
    cmd.args(["--progress-every", "1"]);
    cmd.arg("--config").arg(config).arg("--out").arg(out);
    if resume {
        cmd.arg("--resume");
    }
    let result = output_within_deadline(&mut cmd);
    let log = std::fs::read_to_string(out.join("logs/learner-0.log")).unwrap_or_default();
    assert!(
        result.status.success(),
        "diffvas train failed\nstderr:\n{}\nlearner log tail:\n{}",
        String::from_utf8_lossy(&result.stderr),
        log.lines().rev().take(20).collect::<Vec<_>>().join("\n")
    );
    String::from_utf8_lossy(&result.stderr).into_owned()
}

/// Each role prints its final stats as one JSON line.
fn final_stats(out: &Path, id: &str) -> serde_json::Value {
    let log = std::fs::read_to_string(out.join(format!("logs/{id}.log"))).unwrap();
    let line = log.lines().rev().find(|l| l.starts_with('{')).unwrap_or_else(|| panic!("no final stats of {id}"));
    serde_json::from_str(line).unwrap()
}

#[test]
fn two_actor_processes_train_the_policy_and_the_checkpoint_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let stderr = train(&out, &tiny_config(dir.path(), 24), false);
    // Off a terminal, progress comes as log lines.
    let lines: Vec<&str> = stderr.lines().filter(|l| l.contains("progress: ")).collect();
    assert!(lines.iter().any(|l| l.contains("/24 episodes") && l.contains("episodes/s")), "{stderr}");
    let meta = read_meta(&out.join("policy")).unwrap();
    assert!(meta.version >= 2, "policy version only reached {}", meta.version);
    assert!(meta.episodes >= 24 && meta.steps >= 96, "{} episodes, {} steps", meta.episodes, meta.steps);
    let learner = final_stats(&out, "learner-0");
    let metrics = &learner["metrics"];
    for actor in ["actor-0", "actor-1"] {
        let key = format!("intake/episodes/{actor}");
        assert!(metrics[&key].as_f64().unwrap_or(0.0) > 0.0, "no trajectories from {actor}: {learner}");
        // Each actor followed the learner: it ended on a trained version, not the initial one.
        let stats = final_stats(&out, actor);
        assert!(stats["version"].as_u64().unwrap() >= 1, "{actor} never adopted new weights: {stats}");
        assert_eq!(stats["metrics"]["weights/refused"], 0.0);
    }
    assert_eq!(metrics["intake/refused"], 0.0);
    assert_eq!(learner["version"].as_u64(), Some(meta.version));
    // The evaluator's results reached the checkpoint, the last version's among them.
    let evaluated: Vec<u64> = meta.history.iter().map(|p| p.version).collect();
    assert!(evaluated.last() == Some(&meta.version), "evaluated {evaluated:?}");
    // Half the episodes supervised, then PPO; the best validated version is kept beside the last.
    let log = std::fs::read_to_string(out.join("logs/learner-0.log")).unwrap();
    assert!(log.contains("the supervised phase is over"), "{log}");
    let best = read_meta(&out.join("policy/best")).unwrap();
    let score = |v: u64| diffvas_learner::best::score(meta.history.iter().find(|p| p.version == v).unwrap());
    assert!(
        score(best.version) >= score(meta.version),
        "best v{} vs last v{}: {:?}",
        best.version,
        meta.version,
        meta.history
    );

    // Same target: the resumed learner has nothing to do and keeps its version.
    train(&out, &tiny_config(dir.path(), 24), true);
    let again = read_meta(&out.join("policy")).unwrap();
    assert_eq!((again.version, again.episodes), (meta.version, meta.episodes));

    // A higher target: training continues, at versions past any the stopped learner could
    // have published (it checkpointed every update, so up to one beyond its checkpoint).
    train(&out, &tiny_config(dir.path(), meta.episodes + 12), true);
    let more = read_meta(&out.join("policy")).unwrap();
    assert!(more.version > meta.version + 2, "version {} after resuming from {}", more.version, meta.version);
    assert!(more.episodes >= meta.episodes + 12);
}

#[test]
fn a_fresh_run_refuses_to_overwrite_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    std::fs::create_dir_all(out.join("policy")).unwrap();
    std::fs::write(out.join("policy/learner.json"), "{}").unwrap();
    let result = output_within_deadline(
        Command::new(env!("CARGO_BIN_EXE_diffvas"))
            .args(["train", "--eval-episodes", "0", "--cgm", &cgm()])
            .arg("--config")
            .arg(tiny_config(dir.path(), 8))
            .arg("--out")
            .arg(&out),
    );
    assert!(!result.status.success());
    let log = std::fs::read_to_string(out.join("logs/learner-0.log")).unwrap();
    assert!(log.contains("pass --resume"), "{log}");
    assert_eq!(std::fs::read_to_string(out.join("policy/learner.json")).unwrap(), "{}", "nothing overwritten");
}

/// `diffvas train ARGS --config CONFIG --out DIR/run`, which must fail without writing its
/// output: its error output.
fn refused_before_start(dir: &Path, args: &[&str], config: &Path) -> String {
    let out = dir.join("run");
    let result = output_within_deadline(
        Command::new(env!("CARGO_BIN_EXE_diffvas"))
            .arg("train")
            .args(args)
            .arg("--config")
            .arg(config)
            .arg("--out")
            .arg(&out),
    );
    assert!(!result.status.success());
    assert!(!out.exists(), "nothing written for a run that cannot start");
    String::from_utf8_lossy(&result.stderr).into_owned()
}

#[test]
fn a_grid_the_cgm_does_not_model_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let args = ["--grid", "8x8", "--eval-episodes", "0", "--cgm", &cgm()];
    let stderr = refused_before_start(dir.path(), &args, &tiny_config(dir.path(), 8));
    assert!(stderr.contains("models a 5x5 grid but the planner trains on 8x8"), "{stderr}");
}

#[test]
fn a_cgm_of_another_resolution_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    // The shipped CGM's files, its record saying 32-px cells: refused on the record alone.
    let cgm = dir.path().join("cgm32");
    std::fs::create_dir(&cgm).unwrap();
    for entry in std::fs::read_dir(self::cgm()).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, cgm.join(path.file_name().unwrap())).unwrap();
    }
    let meta = std::fs::read_to_string(cgm.join("cgm.json")).unwrap();
    std::fs::write(cgm.join("cgm.json"), meta.replacen("\"patch_px\": 16", "\"patch_px\": 32", 1)).unwrap();
    let args = ["--eval-episodes", "0", "--cgm", cgm.to_str().unwrap()];
    let stderr = refused_before_start(dir.path(), &args, &tiny_config(dir.path(), 5));
    assert!(stderr.contains("encodes cells of 32 px but the planner's scenes are gridded at 16 px"), "{stderr}");
    // And the other way: the shipped 16-px CGM for a run gridded at 32 px.
    let args = ["--eval-episodes", "0", "--cell-px", "32", "--cgm", &self::cgm()];
    let stderr = refused_before_start(dir.path(), &args, &tiny_config(dir.path(), 5));
    assert!(stderr.contains("encodes cells of 16 px but the planner's scenes are gridded at 32 px"), "{stderr}");
}

/// `diffvas monitor --once --json` against the run `line` (train's "watch it" log line) names.
fn monitor(line: &str) -> Vec<serde_json::Value> {
    let after = |flag: &str| line.split(flag).nth(1).and_then(|r| r.split_whitespace().next()).unwrap().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_diffvas"))
        .args(["monitor", "--once", "--json", "--run", &after("--run "), "--connect", &after("--connect ")])
        .output()
        .unwrap();
    assert!(out.status.success(), "monitor: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn the_monitor_lists_every_process_of_a_running_train_and_sigterm_stops_them_all() {
    use std::io::{BufRead, BufReader};
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_diffvas"))
        .args(["train", "--actors", "2", "--workers", "1", "--eval-episodes", "0", "--cgm", &cgm()])
        .arg("--config")
        .arg(tiny_config(dir.path(), 1_000_000))
        .arg("--out")
        .arg(dir.path().join("run"))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut log = BufReader::new(child.stderr.take().unwrap()).lines().map(Result::unwrap);
    let line = log.find(|l| l.contains("diffvas monitor --run")).expect("train says how to monitor it");
    std::thread::spawn(move || log.for_each(drop)); // keeps train's stderr from filling up

    let expected = [
        "learner/learner-0",
        "diffusion-worker/diffusion-worker-0",
        "actor/actor-0",
        "actor/actor-1",
        "evaluator/evaluator-0",
    ];
    let answering = |all: &[serde_json::Value], name: &str| {
        all.iter()
            .any(|p| p["name"] == name && p["alive"] == true && p["state"] == "answering" && !p["stats"].is_null())
    };
    let started = Instant::now();
    loop {
        let all = monitor(&line);
        let learner = all.iter().find(|p| p["name"] == expected[0]);
        if learner.is_some_and(|l| l["stats"]["version"].as_u64().unwrap_or(0) >= 1) {
            break;
        }
        assert!(started.elapsed() < DEADLINE, "the learner never trained: {all:?}");
    }
    // Under load (every core busy beside the run), each snapshot still finds everyone.
    let stop = Arc::new(AtomicBool::new(false));
    let busy: Vec<_> = (0..std::thread::available_parallelism().map_or(2, |n| n.get()))
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            })
        })
        .collect();
    let snapshots: Vec<Vec<serde_json::Value>> = (0..10).map(|_| monitor(&line)).collect();
    stop.store(true, Ordering::Relaxed);
    busy.into_iter().for_each(|t| t.join().unwrap());
    for (k, all) in snapshots.iter().enumerate() {
        let missing: Vec<&str> = expected.iter().copied().filter(|n| !answering(all, n)).collect();
        assert!(missing.is_empty(), "snapshot {} of 10 under load lacks {missing:?}: {all:?}", k + 1);
    }
    let listed = snapshots.last().unwrap();
    let pids: Vec<u32> = listed
        .iter()
        .filter(|p| expected.contains(&p["name"].as_str().unwrap()))
        .map(|p| p["stats"]["labels"]["pid"].as_str().unwrap().parse().unwrap())
        .collect();
    assert_eq!(pids.len(), expected.len(), "{listed:?}");
    // Batch size and episodes in flight are measured, within their bounds (1..=64 each).
    let metric = |name: &str, m: &str| {
        let p = listed.iter().find(|p| p["name"] == name).unwrap();
        p["stats"]["metrics"][m].as_f64().unwrap_or_else(|| panic!("{name} has no {m}: {p}"))
    };
    assert!((1.0..=64.0).contains(&metric(expected[1], "recon/max_batch")));
    assert!((1.0..=64.0).contains(&metric(expected[2], "actor/concurrent")));

    // SIGTERM to `train` alone (as a service manager sends it): every process of the run stops.
    assert!(Command::new("kill").arg("-TERM").arg(child.id().to_string()).status().unwrap().success());
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(started.elapsed() < DEADLINE, "train did not stop on SIGTERM");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(!child.wait().unwrap().success(), "a stopped run says it was stopped");
    let running = |pid: &u32| std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| !s.contains(") Z "));
    assert!(pids.iter().all(|p| !running(p)), "processes of the run still running: {pids:?}");
}

#[test]
fn sigterm_stops_the_final_evaluation_and_leaves_the_trained_policy() {
    use std::io::{BufRead, BufReader};
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    // A final table far longer than the test: it has to be stopped.
    let mut child = Command::new(env!("CARGO_BIN_EXE_diffvas"))
        .args(["train", "--actors", "1", "--workers", "1", "--eval-episodes", "1000000", "--cgm", &cgm()])
        .arg("--config")
        .arg(tiny_config(dir.path(), 48))
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap()).lines().map(Result::unwrap);
    stdout.find(|l| l.starts_with("tested: ")).expect("train says which version its final table tests");
    std::thread::spawn(move || stdout.for_each(drop));
    assert!(Command::new("kill").arg("-TERM").arg(child.id().to_string()).status().unwrap().success());
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(started.elapsed() < DEADLINE, "the final evaluation did not stop on SIGTERM");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(child.wait().unwrap().code(), Some(143));
    assert!(!out.join("results.md").exists(), "no half-written table");
    assert!(read_meta(&out.join("policy")).unwrap().episodes >= 48, "the trained policy is kept");
}
