use std::fmt;
use std::path::{Path, PathBuf};

/// A configuration problem, always tied to a file and (when known) a field path such as
/// `vehicle.max_speed` or `agents[2].neighbors[0].a`.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    pub file: PathBuf,
    pub field: Option<String>,
    pub message: String,
}

impl ConfigError {
    pub fn new(file: &Path, field: Option<&str>, message: impl Into<String>) -> Self {
        ConfigError {
            file: file.to_path_buf(),
            field: field.map(str::to_owned),
            message: message.into(),
        }
    }

    pub(crate) fn io(file: &Path, err: std::io::Error) -> Self {
        ConfigError::new(file, None, format!("cannot read file: {err}"))
    }

    /// Wrap a serde error that came through `serde_path_to_error`.
    pub(crate) fn from_path_error<E: fmt::Display>(file: &Path, err: serde_path_to_error::Error<E>) -> Self {
        let path = err.path().to_string();
        // serde's messages can span lines (toml adds a source excerpt); keep the first.
        let msg = err.inner().to_string();
        let msg = one_line(&msg);
        let field = if path.is_empty() || path == "." {
            None
        } else {
            Some(printable(&path))
        };
        ConfigError {
            file: file.to_path_buf(),
            field,
            message: printable(&msg),
        }
    }
}

/// Field names and messages can quote the user's text (a key spelled with a newline, for
/// example: found by the parse_gains fuzz target); escape control characters so an error
/// stays on one line.
fn printable(s: &str) -> String {
    if !s.chars().any(char::is_control) {
        return s.to_owned();
    }
    s.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

/// Collapse a multi-line parser message into one line.
fn one_line(msg: &str) -> String {
    let lines: Vec<&str> = msg.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    // toml's format is "TOML parse error at line L, column C\n | \nL | src\n | ^^^\nmessage".
    if lines.len() > 1 && lines[0].starts_with("TOML parse error") {
        let last = lines.last().copied().unwrap_or_default();
        return format!(
            "{last} ({})",
            lines[0].trim_start_matches("TOML parse error ").trim()
        );
    }
    lines.join(" ")
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.field {
            Some(field) => write!(f, "{}: field `{}`: {}", self.file.display(), field, self.message),
            None => write!(f, "{}: {}", self.file.display(), self.message),
        }
    }
}

impl std::error::Error for ConfigError {}

/// Parse TOML text into `T`, reporting the field path of any failure.
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(file: &Path, text: &str) -> Result<T, ConfigError> {
    let de = toml::Deserializer::new(text);
    serde_path_to_error::deserialize(de).map_err(|e| ConfigError::from_path_error(file, e))
}

/// Parse JSON text into `T`, reporting the field path of any failure.
pub(crate) fn parse_json<T: serde::de::DeserializeOwned>(file: &Path, text: &str) -> Result<T, ConfigError> {
    let mut de = serde_json::Deserializer::from_str(text);
    let value =
        serde_path_to_error::deserialize(&mut de).map_err(|e| ConfigError::from_path_error(file, e))?;
    de.end()
        .map_err(|e| ConfigError::new(file, None, e.to_string()))?;
    Ok(value)
}

pub(crate) fn read(file: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(file).map_err(|e| ConfigError::io(file, e))
}

/// Check that a number is finite, naming the field if not.
pub(crate) fn finite(file: &Path, field: &str, v: f64) -> Result<f64, ConfigError> {
    finite_at(file, v, || field.to_owned())
}

/// [`finite`] for entries of a list, whose field name (`points[17][2]`) is formatted only
/// for an error: a 100-agent gains file has 10,000 neighbour entries of five numbers each.
pub(crate) fn finite_at(file: &Path, v: f64, field: impl FnOnce() -> String) -> Result<f64, ConfigError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ConfigError::new(
            file,
            Some(&field()),
            format!("must be a finite number, got {v}"),
        ))
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn errors_quoting_user_text_stay_on_one_line() {
        // From the parse_gains fuzz target: an unknown key spelled with a newline.
        let text = "{\"version\": 1, \"formatio\\n\": 2}";
        let e = crate::GainsFile::parse(std::path::Path::new("g.json"), text).unwrap_err();
        let shown = e.to_string();
        assert!(!shown.contains('\n'), "{shown}");
        assert!(shown.contains("formatio\\n"), "{shown}");
    }
}
