//! Shared core of diffvas: only what the actor, learner and diffusion-worker roles agree on.
//! # Layout
//! - [`world`], [`data`], [`scene`], [`grid`], [`geometry`], [`category`]: scenes (embedded
//!   world, DOTA, xView), the search grid, the target rule.
//! - [`env`]: the TC-POVAS search environment; [`text`]: target text embeddings.
//! - [`msg`]: versioned wire messages, their bounded codec and their validation.
//! - [`keys`], [`transport`]: every Zenoh key expression; typed endpoints, the only Zenoh code.
//! - [`reconstruct`]: the trait through which the actor gets reconstructions, from anywhere.
//! - [`nn`]: the TCPM policy network that actor and learner both run.
//! - [`record`], [`config`]: checkpoint-file helpers; the one run configuration (TOML).
#![deny(missing_docs)]

pub mod auth;
pub mod category;
pub mod config;
pub mod data;
pub mod env;
pub mod geometry;
pub mod grid;
pub mod keys;
pub mod msg;
pub mod nn;
pub mod reconstruct;
pub mod record;
pub mod rung;
pub mod scene;
pub mod text;
pub mod transport;
pub mod world;

pub use category::Category;
pub use grid::GridSpec;
