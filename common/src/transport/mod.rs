//! The only code that touches Zenoh: opening sessions, and the reconstruction client.
//! Role crates build on these; message bytes come from [`crate::msg`], keys from [`crate::keys`].
//!
//! # Layout
//! - `session`: [`Endpoints`] and [`open`], the one way every process joins the network.
//! - `recon_client`: [`ReconClient`], requests to diffusion workers with timeout and retry.

mod recon_client;
mod session;

pub use recon_client::{ClientError, ReconClient, announce};
pub use session::{Endpoints, Mode, TransportError, listening_locators, open};
