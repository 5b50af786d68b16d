//! Results as JSON files, for scripts and for `docs/`.

use std::path::Path;

use anyhow::{Context, Result};

/// Writes `value` as pretty JSON, atomically.
pub fn write_json<T: serde::Serialize + ?Sized>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    diffvas_common::record::write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    tracing::info!(path = %path.display(), "wrote JSON results");
    Ok(())
}
