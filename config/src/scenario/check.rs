//! The number checks every section uses, so that all of them word their errors alike.

use std::path::Path;

use crate::error::{finite, ConfigError};

/// A finite number > 0.
pub(super) fn positive(path: &Path, field: &str, v: f64) -> Result<f64, ConfigError> {
    let v = finite(path, field, v)?;
    if v <= 0.0 {
        return Err(ConfigError::new(
            path,
            Some(field),
            format!("must be positive, got {v}"),
        ));
    }
    Ok(v)
}

/// A finite number >= 0.
pub(super) fn nonneg(path: &Path, field: &str, v: f64) -> Result<f64, ConfigError> {
    let v = finite(path, field, v)?;
    if v < 0.0 {
        return Err(ConfigError::new(
            path,
            Some(field),
            format!("must be >= 0, got {v}"),
        ));
    }
    Ok(v)
}

/// [`positive`] for an optional setting; absent stays absent.
pub(super) fn opt_positive(path: &Path, field: &str, v: Option<f64>) -> Result<Option<f64>, ConfigError> {
    v.map(|v| positive(path, field, v)).transpose()
}

/// A probability in [0, 1].
pub(super) fn probability(path: &Path, field: &str, v: f64) -> Result<f64, ConfigError> {
    let v = finite(path, field, v)?;
    if !(0.0..=1.0).contains(&v) {
        return Err(ConfigError::new(
            path,
            Some(field),
            format!("must be a probability in [0, 1], got {v}"),
        ));
    }
    Ok(v)
}

/// An error about `field`, as a `Result` so a check can `return fail(..)`.
pub(super) fn fail<T>(path: &Path, field: &str, message: impl Into<String>) -> Result<T, ConfigError> {
    Err(ConfigError::new(path, Some(field), message))
}
