//! `diffvas bench`: throughput measurements, printed as tables.

use std::{path::PathBuf, time::Instant};

use anyhow::Result;
use clap::{Args, ValueEnum};

use crate::device::DeviceArgs;
use diffvas_common::{
    GridSpec,
    world::{World, WorldConfig},
};

/// Flags of `diffvas bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// What to measure.
    #[arg(value_enum)]
    what: BenchKind,
    /// Scenes per measurement.
    #[arg(long, default_value_t = 2000)]
    scenes: usize,
    /// Also write the figures as JSON here (recon, train, soak).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Seconds each phase (train, soak) or row (system) is counted for [default: 120 for train,
    /// 60 for soak, 20 for system].
    #[arg(long)]
    seconds: Option<u64>,
    /// Simulated actors per row (system).
    #[arg(long, value_delimiter = ',', default_value = "1,16,64,256")]
    actors: Vec<usize>,
    /// Diffusion workers (system).
    #[arg(long, default_value_t = 1)]
    workers: usize,
    /// What the default training system is compared with (train).
    #[arg(long, value_enum, default_value = "ddim-10")]
    before: crate::bench_train::Before,
    /// Simulated requests ask for decoded images, as a reward with w_gr ≠ 0 does (system).
    #[arg(long)]
    decode: bool,
    /// Largest batch timed, never below 32 (recon) [default: 32 on the CPU, 2048 on a GPU; a
    /// software device such as lavapipe wants 32].
    #[arg(long)]
    largest_batch: Option<usize>,
    /// Where the CGM runs (recon, system) and the workers and the learner (train).
    #[command(flatten)]
    device: DeviceArgs,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum BenchKind {
    /// Embedded-world scene generation (one core), at several grid and cell sizes.
    World,
    /// CGM reconstruction latency and throughput, GEMM speed, Zenoh overhead, per sampler.
    Recon,
    /// Episodes/s and reconstructions/s of `diffvas train` with the defaults against the system
    /// before a change (`--before`).
    Train,
    /// Simulated actors (random policy, real messages, real Zenoh) against in-process workers.
    System,
    /// Episodes/s of the training system undisturbed and under every known attack plus random
    /// `kill -9`s of actors and workers; fails if training stops, a version goes backwards or a
    /// checkpoint is not finite.
    Soak,
}

pub fn run(args: BenchArgs) -> Result<()> {
    match args.what {
        BenchKind::World => bench_world(args.scenes),
        BenchKind::Recon => {
            let device = args.device.device;
            return crate::bench_recon::run_bench(args.json.as_deref(), device, args.largest_batch);
        }
        BenchKind::Train => {
            return crate::bench_train::run_bench(
                args.seconds.unwrap_or(120),
                args.before,
                args.device.device,
                args.json.as_deref(),
            );
        }
        BenchKind::Soak => return crate::bench_soak::run_bench(args.seconds.unwrap_or(60), args.json.as_deref()),
        BenchKind::System => {
            let seconds = args.seconds.unwrap_or(20);
            return crate::bench_system::run_bench(
                &args.actors,
                args.workers,
                seconds,
                args.decode,
                args.device.device,
                args.json.as_deref(),
            );
        }
    }
    Ok(())
}

/// Scenes per second for generation + rendering, and for that plus gridding (labels and
/// terrain fractions), side by side in one run.
fn bench_world(n: usize) {
    println!("{:<8} {:>8} {:>10} {:>14} {:>16}", "grid", "cell px", "image", "scenes/s", "gridded/s");
    for (grid, cell_px) in [(GridSpec::new(5, 5), 16), (GridSpec::new(8, 8), 16), (GridSpec::new(5, 5), 32)] {
        let world = World::new(WorldConfig { seed: 1, scenes: n, grid, cell_px, ..WorldConfig::default() });
        let t = Instant::now();
        let objects: usize = (0..n).map(|i| world.scene(i).objects.len()).sum();
        let raw = n as f64 / t.elapsed().as_secs_f64();
        let t = Instant::now();
        let cells: usize = (0..n).map(|i| world.gridded(i).labels.len()).sum();
        let gridded = n as f64 / t.elapsed().as_secs_f64();
        let side = grid.cols as u32 * cell_px;
        println!(
            "{:<8} {:>8} {:>10} {:>14.0} {:>16.0}",
            grid.to_string(),
            cell_px,
            format!("{side}x{side}"),
            raw,
            gridded
        );
        // Keep the work observable so it is not optimised away.
        std::hint::black_box((objects, cells));
    }
}
