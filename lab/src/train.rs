//! `diffvas train`: the whole system on this machine as separate processes over loopback
//! Zenoh (peer mode, explicit endpoints, no multicast). The learner listens on a free port;
//! workers and actors connect to it and listen on their own ports, which Zenoh's gossip
//! passes around so that every pair meshes directly. Progress (a bar on a terminal, log lines
//! elsewhere) comes from querying the learner's stats; at the end the best validated version
//! is evaluated on the test split next to the baselines, and ANT vs training episodes is plotted.

use std::{
    io::IsTerminal,
    path::{Path, PathBuf},
    time::{Duration, Instant},
};

use anyhow::{Context, Result, bail};
use clap::Args;
use diffvas_actor::{
    baselines::{PriorPolicy, RandomPolicy},
    eval::{EvalConfig, evaluate, format_table},
};
use diffvas_common::{
    Category, GridSpec,
    config::TrainConfig,
    data::RealData,
    env::{CostModel, EnvOptions},
    keys::{Keys, Role},
    nn::tcpm::View,
    scene::categories_present,
    transport::{Endpoints, open, query_stats},
    world::{Appearance, Split},
};
use diffvas_learner::{
    best,
    checkpoint::{EvalPoint, LearnerMeta, read_meta},
};
use diffvas_viz::plot::{Panel, Point, Series, plot};
use indicatif::{ProgressBar, ProgressStyle};

use crate::{
    cgm::{SamplerArgs, serves_no_reconstruction},
    eval::LearnedPolicies,
    fleet::{Fleet, FleetSpec, System, start},
    json::write_json,
    models::ModelSet,
    progress::{Progress, episodes_bar},
    source::RealDataArgs,
};

/// Flags of `diffvas train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Actor processes.
    #[arg(long, default_value_t = 2)]
    actors: usize,
    /// Diffusion-worker processes.
    #[arg(long, default_value_t = 1)]
    workers: usize,
    /// Training configuration (TOML); see `diffvas train --print-config`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The longer preset behind the shipped results (ignored with --config).
    #[arg(long)]
    full: bool,
    /// Train the no-CGM baseline: reconstruction features zeroed, active-search reward only
    /// (workers still encode the revealed patches, with one sample); the same as --view revealed.
    #[arg(long)]
    no_cgm: bool,
    /// What the planner sees of unrevealed cells: cgm (DiffVAS), revealed (no-CGM) or full
    /// (their true latents: the ceiling of the planner); overrides the config's [model] view.
    #[arg(long)]
    view: Option<View>,
    /// Search each training episode's category by its name or one of its synonyms
    /// (`[episodes] synonyms = true`): text augmentation for zero-shot search.
    #[arg(long)]
    synonyms: bool,
    /// How the world's train scenes look (`[episodes] appearance`): plain, or randomised — each
    /// its own colour, light, grain, blur and noise; pair it with a CGM trained the same way
    /// (`train-cgm --config` with `"appearance": "randomised"`).
    #[arg(long)]
    appearance: Option<Appearance>,
    /// Pixels per cell side (`[episodes] cell_px`; default 16): the world is rendered, and real
    /// images gridded, at this resolution; the CGM (--cgm) must encode patches of this size.
    #[arg(long)]
    cell_px: Option<u32>,
    /// Train on a real dataset: episodes on its first half of images by name, the val curve
    /// on the next sixth, the final table on the last third. Pair it with a CGM trained on
    /// the same data (`diffvas train-cgm --dota DIR`, then --cgm).
    #[command(flatten)]
    real: RealDataArgs,
    /// Search grid ROWSxCOLS (`[episodes] grid`; default 5x5): the CGM (--cgm) must model the
    /// same grid, and budgets (`budget_max`, --budgets) fit within its cells.
    #[arg(long)]
    grid: Option<GridSpec>,
    /// What a query costs in training, the val curve and the final table (`[episodes] cost`):
    /// uniform, or manhattan — the grid distance flown from the last query; a planner trained
    /// under it is told each cell's cost and the budget it leaves.
    #[arg(long)]
    cost: Option<CostModel>,
    /// Under travel cost, rollouts draw each start by the policy's mass on the route it begins
    /// raised to this (`[episodes] route_sharpness`): the routed searcher evaluation runs, made
    /// stochastic; 0 draws from the policy's distribution itself.
    #[arg(long)]
    route_sharpness: Option<f32>,
    /// Training episodes (`[schedule] total_episodes`; default 20,000, 60,000 with --full).
    #[arg(long)]
    total_episodes: Option<u64>,
    /// Run directory: train.toml, logs/, policy/, results.json, ant-vs-episodes.png.
    #[arg(long, default_value = "runs/default")]
    out: PathBuf,
    /// Continue the checkpoint in <out>/policy.
    #[arg(long)]
    resume: bool,
    /// Start from this policy checkpoint's weights (`[model] init_from`): fine-tuning, e.g. PPO
    /// from the supervised `models/planner/greedy-cgm` (with --supervised-fraction 0).
    #[arg(long)]
    init_from: Option<PathBuf>,
    /// Share of the episodes trained by the presence loss alone before PPO takes over
    /// (`[schedule] supervised_fraction`; 0.5 by default, 0.25 with --full; 0: PPO throughout).
    #[arg(long)]
    supervised_fraction: Option<f64>,
    /// Seconds between progress lines when the output is not a terminal.
    #[arg(long, default_value_t = crate::progress::LINE_EVERY_S)]
    progress_every: f64,
    /// CGM checkpoint the workers serve (default: the shipped one of the run's grid,
    /// models/cgm or models/8x8/cgm).
    #[arg(long)]
    cgm: Option<PathBuf>,
    #[command(flatten)]
    sampler: SamplerArgs,
    /// Test episodes per category and budget of the final evaluation (0: skip it; default 500).
    #[arg(long)]
    eval_episodes: Option<usize>,
    /// Budgets of the final evaluation.
    #[arg(long, value_delimiter = ',', default_value = "5,7,10")]
    budgets: Vec<u32>,
    /// Print the resolved configuration and exit.
    #[arg(long)]
    print_config: bool,
}

pub fn run(args: TrainArgs) -> Result<()> {
    let started = Instant::now();
    // Flags override the file before it is checked (`--dota` changes which categories exist).
    let flags = |cfg: &mut TrainConfig| {
        if let Some(view) = args.view {
            cfg.model.view = view;
        }
        if args.no_cgm {
            cfg.model.view = View::Revealed;
        }
        cfg.episodes.synonyms |= args.synonyms;
        if let Some(appearance) = args.appearance {
            cfg.episodes.appearance = appearance;
        }
        if let Some(px) = args.cell_px {
            cfg.episodes.cell_px = px;
        }
        if let Some(grid) = args.grid {
            cfg.episodes.grid = grid;
        }
        if let Some(cost) = args.cost {
            cfg.episodes.cost = cost;
        }
        if let Some(sharpness) = args.route_sharpness {
            cfg.episodes.route_sharpness = sharpness;
        }
        if let Some(n) = args.total_episodes {
            cfg.schedule.total_episodes = n;
        }
        if let Some(dir) = &args.init_from {
            cfg.model.init_from = Some(dir.clone());
        }
        if let Some(f) = args.supervised_fraction {
            cfg.schedule.supervised_fraction = f;
        }
        if let Some(data) = args.real.data() {
            (cfg.episodes.dota, cfg.episodes.xview) = match data {
                RealData::Dota(d) => (Some(d), None),
                RealData::Xview(x) => (None, Some(x)),
            };
            cfg.episodes.tile = args.real.tile;
        }
    };
    let mut cfg = match (&args.config, args.full) {
        (Some(p), _) => TrainConfig::load_with(p, flags)?,
        (None, full) => {
            let mut cfg = if full { TrainConfig::full() } else { TrainConfig::default() };
            flags(&mut cfg);
            cfg
        }
    };
    // The final table searches for what the val curve was meant to follow, whatever the val
    // split lacks.
    let final_categories = cfg.schedule.eval_categories.clone();
    cfg.validate()?;
    if let Some(dir) = &cfg.model.init_from {
        read_meta(dir).with_context(|| format!("[model] init_from = {}", dir.display()))?;
    }
    // Before anything reads a dataset: printing the configuration decodes no image.
    if args.print_config {
        print!("{}", cfg.to_toml());
        return Ok(());
    }
    if cfg.episodes.real_data().is_some() {
        keep_val_categories_present(&mut cfg)?;
        if args.eval_episodes != Some(0) {
            refuse_an_empty_final_table(&cfg, &final_categories)?;
        }
        cfg.validate()?;
    }
    let cgm = args.cgm.clone().unwrap_or_else(|| ModelSet::shipped(cfg.episodes.grid).cgm);
    let system = TrainSystem {
        actors: args.actors,
        workers: args.workers,
        cgm: &cgm,
        sampler: &args.sampler,
        progress_every: Duration::from_secs_f64(args.progress_every.max(1.0)),
    };
    train_policy(&cfg, &args.out, &system, args.resume)?;
    let policy_dir = args.out.join("policy");
    let meta = read_meta(&policy_dir)?;
    let cats: Vec<String> = cfg.schedule.eval_categories.clone();
    if !meta.history.is_empty() {
        let png = args.out.join("ant-vs-episodes.png");
        plot(&history_panel(&meta.history, &cats, cfg.schedule.eval_budget), &png)?;
        println!("val ANT (B = {}) vs episodes: {}", cfg.schedule.eval_budget, png.display());
        print!("{}", history_table(&meta.history, &cats));
    }
    let episodes = args.eval_episodes.unwrap_or(500);
    if episodes > 0 {
        let (tested, which) = tested_version(&policy_dir, &meta)?;
        stop_on_signal(&policy_dir)?;
        println!("{which}");
        let tables = final_eval(&args, &cfg, &cgm, &final_categories, &tested, episodes)?;
        // What `docs/` quotes of a run: the command, how long it took, which version, the tables.
        let command: Vec<String> = std::env::args().skip(1).collect();
        let minutes = started.elapsed().as_secs_f64() / 60.0;
        let md = format!(
            "`diffvas {}`: {} episodes ({} PPO updates) trained in {:.1} min, {minutes:.1} min for the whole command.\n\n\
             {which}\n\nTest split, {episodes} episodes per category and budget.\n{tables}",
            command.join(" "),
            meta.episodes,
            meta.version,
            meta.train_seconds / 60.0,
        );
        let path = args.out.join("results.md");
        diffvas_common::record::write_atomic(&path, md.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Ends the process on SIGTERM or Ctrl-C from now on. Training's monitor took those signals over
/// (tokio keeps them for the life of the process), so without this the final table ran on through
/// a `kill` or a service stop. The policy is saved by now and the table's files are written only
/// when it is complete, so stopping loses nothing saved.
fn stop_on_signal(policy_dir: &Path) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    // Registered before this returns: a signal sent once the final table has begun is caught.
    let mut terminate = {
        let _in_runtime = rt.enter();
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?
    };
    let dir = policy_dir.display().to_string();
    std::thread::spawn(move || {
        rt.block_on(async {
            tokio::select! {
                _ = terminate.recv() => {}
                _ = tokio::signal::ctrl_c() => {}
            }
        });
        tracing::warn!("stopped during the final evaluation; the trained policy is saved in {dir}");
        std::process::exit(143);
    });
    Ok(())
}

/// The processes a training runs on.
pub struct TrainSystem<'a> {
    /// Actor processes.
    pub actors: usize,
    /// Diffusion-worker processes.
    pub workers: usize,
    /// CGM checkpoint the workers serve.
    pub cgm: &'a Path,
    /// How the workers sample.
    pub sampler: &'a SamplerArgs,
    /// Time between progress lines off a terminal.
    pub progress_every: Duration,
}

/// Trains `cfg` into `<out>/policy` (`train.toml` and `logs/` beside it) on `system`; with
/// `resume`, continues what is there, and a checkpoint that has its episodes already is left
/// as it is.
pub fn train_policy(cfg: &TrainConfig, out: &Path, system: &TrainSystem, resume: bool) -> Result<()> {
    anyhow::ensure!(system.actors > 0 && system.workers > 0, "need at least one actor and one worker");
    let cgm = diffvas_diffusion_worker::cgm::read_meta(system.cgm).with_context(|| {
        format!("no CGM at {} (train one with `diffvas train-cgm --out {0}`)", system.cgm.display())
    })?;
    anyhow::ensure!(
        cgm.grid == cfg.episodes.grid,
        "the CGM at {} models a {} grid but the planner trains on {} (train a CGM on this grid: \
         `diffvas train-cgm --config` with rows and cols set)",
        system.cgm.display(),
        cgm.grid,
        cfg.episodes.grid
    );
    let cell_px = cfg.world().cell_px as usize;
    anyhow::ensure!(
        cgm.autoencoder.patch_px == cell_px,
        "the CGM at {} encodes cells of {} px but the planner's scenes are gridded at {cell_px} px a cell \
         (train a CGM at this resolution)",
        system.cgm.display(),
        cgm.autoencoder.patch_px
    );
    anyhow::ensure!(
        !(cgm.autoencoder_only() && cfg.model.view == View::Cgm),
        "{}",
        serves_no_reconstruction(system.cgm, "a planner that reads reconstructions")
    );
    let cgm_on_real = ["dota", "xview"].iter().any(|k| cgm.training.get(k).is_some_and(|d| !d.is_null()));
    let real = cfg.episodes.real_data().is_some();
    if real != cgm_on_real {
        tracing::warn!(
            cgm = %system.cgm.display(),
            "the CGM was trained on {} but the planner trains on {}: its reconstructions will not fit the scenes",
            if cgm_on_real { "real images" } else { "the embedded world" },
            if real { "real images" } else { "the embedded world" },
        );
    }
    let cgm_appearance: Appearance =
        cgm.training.get("appearance").and_then(|a| serde_json::from_value(a.clone()).ok()).unwrap_or_default();
    if !real && cgm_appearance != cfg.episodes.appearance {
        tracing::warn!(
            cgm = %system.cgm.display(),
            "the CGM was trained on {cgm_appearance} scenes but the planner trains on {} ones: its latents will not \
             fit them",
            cfg.episodes.appearance
        );
    }
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let config_path = out.join("train.toml");
    diffvas_common::record::write_atomic(&config_path, cfg.to_toml().as_bytes())
        .with_context(|| format!("writing {}", config_path.display()))?;
    let policy_dir = out.join("policy");
    let started = Instant::now();
    let done_already = resume && read_meta(&policy_dir).is_ok_and(|m| m.episodes >= cfg.schedule.total_episodes);
    if done_already {
        println!(
            "{} has trained its {} episodes already: nothing to train",
            policy_dir.display(),
            cfg.schedule.total_episodes
        );
    } else {
        train_fleet(system, cfg, resume, &config_path, &policy_dir, &logs)?;
    }
    let minutes = started.elapsed().as_secs_f64() / 60.0;
    let meta = read_meta(&policy_dir)?;
    println!(
        "trained {} episodes ({} PPO updates) in {minutes:.1} min; checkpoint {}",
        meta.episodes,
        meta.version,
        policy_dir.display()
    );
    Ok(())
}

/// The checkpoint the final table tests — `policy/best`, the best validated version, where the
/// run has one, else the last — and a sentence saying which, with both versions' val scores.
fn tested_version(policy_dir: &Path, last: &LearnerMeta) -> Result<(PathBuf, String)> {
    let val = |version: u64| {
        last.history.iter().find(|p| p.version == version).map_or(String::from("not evaluated"), |p| {
            format!("mean val ANT {:.3} ± {:.3}", best::score(p), best::score_ci95(p))
        })
    };
    let dir = best::best_dir(policy_dir);
    let Ok(best) = read_meta(&dir) else {
        return Ok((
            policy_dir.to_path_buf(),
            format!("tested: the last version, v{} ({})", last.version, val(last.version)),
        ));
    };
    let which = format!(
        "tested: {} = the best validated version, v{} at {} episodes ({}); the last, v{}: {}",
        dir.display(),
        best.version,
        best.episodes,
        val(best.version),
        last.version,
        val(last.version)
    );
    Ok((dir, which))
}

/// Leaves out of the val curve the categories no val scene holds (a small real dataset may
/// lack some); without any left, the run has no val curve.
fn keep_val_categories_present(cfg: &mut TrainConfig) -> Result<()> {
    let val = cfg.scenes(Split::Val)?;
    let s = &mut cfg.schedule;
    let (kept, absent): (Vec<String>, Vec<String>) =
        s.eval_categories.iter().cloned().partition(|c| val.iter().any(|v| v.target_count(&Category::new(c)) > 0));
    if !absent.is_empty() {
        tracing::warn!(?absent, "no val scene holds these categories: left out of the val curve");
    }
    s.eval_categories = kept;
    if s.eval_categories.is_empty() {
        s.eval_every = 0;
    }
    Ok(())
}

/// Says before training, not after it, that the test split holds none of the categories the
/// final table searches (and warns of those it lacks).
fn refuse_an_empty_final_table(cfg: &TrainConfig, categories: &[String]) -> Result<()> {
    let test = cfg.scenes(Split::Test)?;
    let present = categories_present(&test);
    let absent: Vec<&String> = categories.iter().filter(|c| !present.contains(&Category::new(c.as_str()))).collect();
    if absent.len() < categories.len() {
        if !absent.is_empty() {
            tracing::warn!(?absent, "no test scene holds these categories: left out of the final table");
        }
        return Ok(());
    }
    let present: Vec<String> = present.iter().map(ToString::to_string).collect();
    bail!(
        "the test split ({} scenes) holds none of {}: the final table would be empty. Search for categories \
         it holds ([schedule] eval_categories: {}), or train without the table (--eval-episodes 0)",
        test.len(),
        categories.join(", "),
        present.join(", ")
    )
}

/// Val ANT against training episodes, a line per category with its CI (the evaluator's greedy
/// episodes at `budget`).
fn history_panel(history: &[EvalPoint], categories: &[String], budget: u32) -> Panel {
    let series = (0..categories.len())
        .map(|k| Series {
            name: categories[k].clone(),
            points: history
                .iter()
                .filter_map(|p| {
                    let ci95 = p.ant_ci95.get(k).copied().unwrap_or(0.0);
                    p.ant.get(k).map(|&y| Point { x: p.episodes as f64, y, ci95 })
                })
                .collect(),
        })
        .collect();
    Panel {
        title: "val ANT while training".into(),
        x_label: "training episodes".into(),
        y_label: format!("val ANT at B = {budget} (greedy)"),
        series,
        categories: Vec::new(),
    }
}

/// The val curve as a table, with each category's last-over-first ratio.
fn history_table(history: &[EvalPoint], categories: &[String]) -> String {
    let mut out = format!("{:>8} {:>9}", "version", "episodes");
    categories.iter().for_each(|c| out.push_str(&format!(" {c:>16}")));
    out.push('\n');
    for p in history {
        out.push_str(&format!("{:>8} {:>9}", p.version, p.episodes));
        for (k, ant) in p.ant.iter().enumerate() {
            let ci = p.ant_ci95.get(k).copied().unwrap_or(f64::NAN);
            out.push_str(&format!(" {:>8.3} ± {ci:<5.3}", ant));
        }
        out.push('\n');
    }
    if let (Some(first), Some(last)) = (history.first(), history.last()) {
        out.push_str(&format!("{:>18}", "last / first"));
        for (a, b) in last.ant.iter().zip(&first.ant) {
            out.push_str(&format!(" {:>15.2}×", a / b.max(1e-9)));
        }
        out.push('\n');
    }
    out
}

/// Starts the system and follows the learner's progress until it finishes.
fn train_fleet(
    system: &TrainSystem,
    cfg: &TrainConfig,
    resume: bool,
    config: &Path,
    policy_dir: &Path,
    logs: &Path,
) -> Result<()> {
    let spec = FleetSpec {
        actors: system.actors,
        workers: system.workers,
        cgm: system.cgm,
        sampler: system.sampler,
        max_batch: None,
        resume,
        evaluator: cfg.schedule.eval_every > 0,
        config,
        policy_dir,
        logs,
    };
    let Some(System { mut fleet, run: run_name, hub }) = start(&spec)? else {
        return Ok(());
    };
    tracing::info!(actors = system.actors, workers = system.workers, logs = %logs.display(), "system started");
    tracing::info!("watch it from another terminal: diffvas monitor --run {run_name} --connect {hub}");

    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    let progress = Progress::new(cfg.schedule.total_episodes, &cfg.schedule.eval_categories);
    rt.block_on(monitor(&mut fleet, &run_name, &hub, progress, system.progress_every))?;
    fleet.stop();
    Ok(())
}

/// Shows progress from the learner's stats until the learner process ends: a bar on a
/// terminal, a log line every `every` elsewhere.
async fn monitor(fleet: &mut Fleet, run: &str, hub: &str, mut progress: Progress, every: Duration) -> Result<()> {
    let session = open(&Endpoints::connecting_to(&[hub.to_string()])).await?;
    let keys = Keys::new(run)?;
    let key = keys.stats(Role::Learner, "learner-0")?;
    let on_terminal = std::io::stderr().is_terminal();
    let bar = if on_terminal { ProgressBar::new(progress.total()) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} episodes  {msg}")
            .expect("valid template"),
    );
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let mut last_line = Instant::now();
    // Stopped from outside, `train` takes its processes down with it (the fleet stops on drop).
    let mut terminate = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = terminate.recv() => bail!("stopped by SIGTERM; the system was shut down (--resume goes on)"),
            _ = tokio::signal::ctrl_c() => bail!("interrupted; the system was shut down (--resume goes on)"),
        }
        if let Ok(mut replies) = query_stats(&session, &key, Duration::from_secs(2)).await
            && let Some(s) = replies.pop()
        {
            progress.observe(s, Instant::now());
            bar.set_position(progress.episodes());
            bar.set_message(progress.summary());
        }
        if !on_terminal && last_line.elapsed() >= every {
            tracing::info!("progress: {}", progress.line());
            last_line = Instant::now();
        }
        if let Some((id, code)) = fleet.exited() {
            if id == "learner-0" {
                bar.finish_and_clear();
                session.close().await.map_err(|e| anyhow::anyhow!("zenoh close: {e}"))?;
                anyhow::ensure!(code.success(), "the learner failed ({code}); see its log");
                return Ok(());
            }
            bail!("{id} exited ({code}) during training; see its log");
        }
    }
}

/// The trained policy next to random and prior on the test split: printed, written to
/// `results.json`, and returned as Markdown.
fn final_eval(
    args: &TrainArgs,
    cfg: &TrainConfig,
    cgm: &Path,
    categories: &[String],
    policy_dir: &Path,
    episodes: usize,
) -> Result<String> {
    let scenes = cfg.scenes(Split::Test)?;
    let fit = cfg.scenes(Split::Train)?;
    let learned = LearnedPolicies::load(&[policy_dir.to_path_buf()], args.sampler.load(cgm)?.0)?;
    let mut all = Vec::new();
    let mut markdown = String::new();
    for cat in categories {
        let targets = vec![Category::new(cat)];
        let eval = EvalConfig {
            targets: targets.clone(),
            budgets: args.budgets.clone(),
            episodes,
            cost: cfg.episodes.cost,
            options: EnvOptions::default(),
            seed: 0,
        };
        let bar = episodes_bar(
            (3 * args.budgets.len() * episodes) as u64,
            "{msg:>8} [{bar:40}] {pos}/{len} test episodes ({eta})",
        );
        let random = match evaluate(&mut RandomPolicy, &scenes, &eval, &bar) {
            Ok(r) => r,
            Err(e) => {
                println!("{cat}: not evaluated ({e})");
                continue;
            }
        };
        let mut reports = vec![random, evaluate(&mut PriorPolicy::fit(&fit, &targets), &scenes, &eval, &bar)?];
        reports.extend(learned.evaluate(&scenes, &eval, 32, false, &bar)?);
        bar.finish_and_clear();
        let table = format_table(&reports);
        print!("{table}");
        markdown.push_str(&format!("\n### {cat}\n\n```\n{table}```\n"));
        all.extend(reports);
    }
    write_json(&args.out.join("results.json"), &all)?;
    Ok(markdown)
}
