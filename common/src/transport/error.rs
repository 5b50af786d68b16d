//! The transport's one error type.

/// A Zenoh operation failed; `context` says which.
#[derive(Debug, thiserror::Error)]
#[error("zenoh: {context}: {source}")]
pub struct TransportError {
    /// What was being done.
    pub context: String,
    /// Zenoh's error.
    #[source]
    pub source: zenoh::Error,
}

impl TransportError {
    /// Wraps `source`, saying what failed.
    pub fn new(context: impl Into<String>, source: zenoh::Error) -> Self {
        TransportError { context: context.into(), source }
    }
}

/// `map_err` helper: `.map_err(ctx("declaring the weights publisher"))`.
pub(crate) fn ctx(context: &str) -> impl FnOnce(zenoh::Error) -> TransportError + '_ {
    move |source| TransportError::new(context, source)
}
