//! What the `diffvas` command does besides running a role: the whole system trained on one
//! machine, evaluation of the search ladder, the paper's experiments, benchmarks and the CGM's
//! commands. Each module is one command (its flags and its body), so each can be run and tested
//! without the binary.
//!
//! # Layout
//! - `train`: the whole system on one machine (`fleet`: its child processes), then the results
//!   table; `progress`: what long work shows, on a terminal or in a log.
//! - `eval`: ANT tables of search policies on the embedded world or real DOTA data.
//! - `experiment`: the paper's experiments (single, multi, zero-shot, ablation, noise, tta).
//! - `cgm`: CGM training, quality and pictures, and how commands load the CGM.
//! - `bench`: throughput benchmarks (`bench_recon`, `bench_train`, `bench_system`; `cpu_time`).
//! - `render`, `episode`: a scene, and one search step by step, as PNG (drawn by `diffvas_viz`).
//! - `text`: the target text-embedding table; `world`: the embedded world exported as a DOTA
//!   folder.
//! - `docs_table`: a table picked from recorded results, written into a block of a document.
//! - `source`: where scenes come from (`--world-*` or `--dota`); `models`: the shipped models;
//!   `json`: results written as JSON; `device`: the `--device` flag.

pub mod bench;
mod bench_recon;
mod bench_soak;
mod bench_system;
mod bench_train;
pub mod cgm;
mod cpu_time;
pub mod device;
pub mod docs_table;
pub mod episode;
pub mod eval;
pub mod experiment;
mod fleet;
mod json;
pub mod models;
pub mod progress;
pub mod render;
pub mod source;
pub mod text;
pub mod train;
pub mod world;
