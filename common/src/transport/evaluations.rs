//! Evaluations out (the evaluator); readers use an [`super::Inbox`] on
//! [`crate::keys::Keys::evaluations_any`].

use zenoh::{Session, pubsub::Publisher, qos::CongestionControl};

use super::error::{TransportError, ctx};
use crate::{
    keys::Keys,
    msg::{Evaluation, encode},
};

/// Publishes one evaluator's results.
pub struct EvaluationsOut {
    publisher: Publisher<'static>,
}

impl EvaluationsOut {
    /// Declares the publisher of evaluator `id`.
    pub async fn declare(session: &Session, keys: &Keys, id: &str) -> Result<Self, TransportError> {
        let key = keys.evaluations(id).map_err(|e| TransportError::new("evaluation key", e.into()))?;
        let publisher = session
            .declare_publisher(key)
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(ctx("declaring the evaluation publisher"))?;
        Ok(EvaluationsOut { publisher })
    }

    /// Publishes `e`.
    pub async fn put(&self, e: &Evaluation) -> Result<(), TransportError> {
        self.publisher.put(encode(e)).await.map_err(ctx("publishing an evaluation"))
    }
}
