//! Shared core of diffvas: everything the actor, learner and diffusion-worker roles agree on.
//!
//! # Layout
//! - [`world`]: the embedded procedural aerial world, the default data.
//! - [`data`]: readers for real datasets (DOTA labelTxt, xView GeoJSON).
//! - [`scene`], [`grid`], [`geometry`], [`category`]: scenes, the search grid and the target rule.
//! - [`env`]: the TC-POVAS search environment (costs, masking, rewards).
//! - [`policy`]: the search-policy trait and the baselines.
//! - [`planner`]: the learned planner's inputs, decisions, training configuration and checkpoints.
//! - [`text`]: target text embeddings (`TargetEncoder`, MiniLM in Rust, the embedded table).
//! - [`msg`]: versioned wire messages and their bounded codec.
//! - [`keys`]: every Zenoh key expression, under `diffvas/<run>/…`.
//! - [`viz`]: PNG drawings of scenes and episodes.
#![deny(missing_docs)]

pub mod category;
pub mod data;
pub mod env;
pub mod fsutil;
pub mod geometry;
pub mod grid;
pub mod keys;
pub mod model;
pub mod msg;
pub mod planner;
pub mod policy;
pub mod scene;
pub mod text;
pub mod transport;
pub mod viz;
pub mod world;

pub use category::Category;
pub use grid::GridSpec;
