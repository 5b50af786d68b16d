//! The only code that touches Zenoh: one typed endpoint per flow, so role crates never see a
//! key expression, a payload or a callback. Message bytes come from [`crate::msg`], keys from
//! [`crate::keys`].
//!
//! Every endpoint checks a payload's size before copying it and decodes with a bound;
//! callbacks only hand data off (into bounded channels) and never call back into Zenoh.
//!
//! # Layout
//! - `session`: [`Endpoints`] and [`open`], the one way every process joins the network.
//! - `error`: [`TransportError`], zenoh's error with what was being done.
//! - `inbox`: [`Inbox`], a typed, bounded subscription (weights, evaluations); `ring`: the
//!   bounded queue between its callback and its reader, counting what it drops.
//! - `recon`: [`ReconClient`] (actors: timeout, retry, replies checked) and [`serve_recon`]
//!   (workers: queries handed to the batcher).
//! - `weights`: [`WeightsOut`] (learner: publish and serve the newest) and [`WeightsIn`]
//!   (actors, evaluators: the newest arrival).
//! - `outbox`: [`Outbox`], a typed `Block` publisher (trajectories, evaluations).
//! - `trajectories`: [`trajectory_intake`] (learner), a bounded queue for the trainer thread,
//!   fair across senders (`fair_queue`).
//! - `stats`: [`serve_stats`] (every process, replying on its own key) and [`query_stats`].
//! - `presence`: liveliness tokens and who joined or left.
//! - `refusals`: [`Refusals`], counts of refused messages with rate-limited logs.
//! - `sequence`: every publication's [`crate::msg::Stamp`] and the receivers' [`Sequences`]
//!   (gaps counted, replays refused).

mod error;
mod fair_queue;
mod inbox;
mod outbox;
mod presence;
mod recon;
mod refusals;
mod ring;
mod sequence;
mod session;
mod stats;
mod tasks;
mod trajectories;
mod weights;

pub use error::TransportError;
pub use fair_queue::{FairReceiver, FairSender, fair_queue};
pub use inbox::{Inbox, Refusal};
pub use outbox::Outbox;
pub use presence::{Members, alive, announce, living, watch_members};
pub use recon::{PendingRecon, ReconClient, serve_recon};
pub use refusals::{MAX_PEERS, OTHER_PEERS, Refusals};
pub use sequence::{SenderSequence, Sequences};
pub use session::{Endpoints, Mode, listening_locators, open, zenoh_config};
pub use stats::{StatsServer, query_stats, serve_stats};
pub use trajectories::{Arrival, TrajectoryIntake, trajectory_intake};
pub use weights::{WeightsFeed, WeightsIn, WeightsOut};
pub use zenoh::{Session, liveliness::LivelinessToken};
