//! `diffvas`: one command, a subcommand per job (seed_rl style: every flag shared in one place).
//! This crate is the wiring: the subcommands, logging, and the roles launched as processes.
//!
//! # Layout
//! - `roles`: the actor, evaluator, learner and diffusion-worker processes.
//! - `monitor`: every process of a run, live, through Zenoh queries.
//! - `zenoh_args`: network flags shared by the role commands and the monitor.
//!
//! What the other subcommands do lives in [`diffvas_lab`] (training on one machine, evaluation,
//! experiments, benchmarks, the CGM's commands) and [`diffvas_viz`] (pictures).

mod monitor;
mod roles;
mod zenoh_args;

use std::process::ExitCode;

/// mimalloc keeps freed blocks for reuse: the allocation behind every tensor op no longer
/// page-faults (what the `GLIBC_TUNABLES` malloc settings did by hand), in every role.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use clap::{Parser, Subcommand};
use diffvas_lab::{bench, cgm, docs_table, episode, eval, experiment, render, text, train, world};

/// Target-conditioned visual active search (DiffVAS) on aerial scenes.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train the planner: learner, diffusion workers and actors as processes over loopback
    /// Zenoh, then evaluate on the test split.
    Train(train::TrainArgs),
    /// Evaluate search policies: ANT with 95% CI per budget.
    Eval(eval::EvalArgs),
    /// Run one of the paper's experiments: a markdown table, JSON and a PNG.
    Experiment(experiment::ExperimentArgs),
    /// Draw a scene with its grid and target cells as PNG.
    Render(render::RenderArgs),
    /// Draw one search step by step: revealed, reconstruction, uncertainty, scores, hits.
    Episode(episode::EpisodeArgs),
    /// Run a benchmark.
    Bench(bench::BenchArgs),
    /// A markdown table picked from recorded results, printed or written into a block of a
    /// document (how every table of docs/ is made).
    Table(docs_table::TableArgs),
    /// Build or query the target text-embedding table.
    Text(text::TextArgs),
    /// The embedded world as files: `world export` writes a DOTA-format folder.
    World(world::WorldArgs),
    /// Train the CGM (patch autoencoder, then latent denoiser) on the embedded world.
    TrainCgm(cgm::TrainCgmArgs),
    /// Measure reconstruction quality against simple references.
    EvalCgm(cgm::EvalCgmArgs),
    /// Draw observed | samples | uncertainty | truth for one scene.
    Reconstruct(cgm::ReconstructArgs),
    /// Serve batched reconstructions over Zenoh.
    DiffusionWorker(roles::WorkerArgs),
    /// The learner role: PPO from the actors' trajectories, weights out, checkpoints.
    Learner(roles::LearnerArgs),
    /// The actor role: rolls out training episodes against the diffusion workers.
    Actor(roles::ActorArgs),
    /// The evaluator role: val-split ANT of each policy version, published for the learner.
    Evaluator(roles::ActorArgs),
    /// Every process of a run, live, through Zenoh queries (`--once --json` for scripts).
    Monitor(monitor::MonitorArgs),
}

/// A panic anywhere (any thread, any tokio task) is a bug: it is logged, and the process
/// exits non-zero at once so that its supervisor restarts it, rather than running on with a
/// dead task (tokio would otherwise swallow a task's panic). Checkpoints are written
/// atomically, so exiting mid-write loses nothing saved.
fn exit_on_panic() {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        tracing::error!(%info, "panicked: exiting so that a supervisor can restart this process");
        report(info);
        std::process::exit(101);
    }));
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        // Colour only on a terminal: role logs usually go to files and journald.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    exit_on_panic();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Experiment(a) => experiment::run(a),
        Command::Render(a) => render::run(a),
        Command::Episode(a) => episode::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Table(a) => docs_table::run(a),
        Command::Text(a) => text::run(a),
        Command::World(a) => world::run(a),
        Command::TrainCgm(a) => cgm::train(a),
        Command::EvalCgm(a) => cgm::eval(a),
        Command::Reconstruct(a) => cgm::reconstruct(a),
        Command::DiffusionWorker(a) => roles::worker(a),
        Command::Learner(a) => roles::learner(a),
        Command::Actor(a) => roles::actor(a),
        Command::Evaluator(a) => roles::evaluator(a),
        Command::Monitor(a) => monitor::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
