//! Helpers for the section tests: a minimal valid scenario, and a way to parse a variant
//! of it with its four-agent formation on disk.

use std::path::PathBuf;

use super::Scenario;
use crate::error::ConfigError;

/// A minimal valid scenario over `f.toml`, a formation of four agents.
pub(super) const BASE: &str = "formation='f.toml'\nduration_s=10\nseed=3\n[start]\npositions=[[0,0,0],[1,0,0],[2,0,0],[3,0,0]]\n[vehicle]\nmax_speed=0.5\nradius=0.1\n";

/// Parse `scenario` as `s.toml` in a fresh directory that also holds `f.toml`.
pub(super) fn setup(scenario: &str) -> Result<Scenario, ConfigError> {
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let k = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("skein-scn-{}-{k}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    write(
        &dir,
        "f.toml",
        "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0],[0,0,1]]\ngraph='complete'",
    );
    let p = write(&dir, "s.toml", scenario);
    Scenario::load(&p)
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// `text` with `lines` added at the top of `[section]` (created at the end if `text` has
/// no such table); `""` is the top level.
pub(super) fn with(text: &str, section: &str, lines: &str) -> String {
    if section.is_empty() {
        return format!("{lines}\n{text}");
    }
    let header = format!("\n[{section}]\n");
    match text.find(&header) {
        Some(i) => {
            let at = i + header.len();
            format!("{}{lines}\n{}", &text[..at], &text[at..])
        }
        None => format!("{text}[{section}]\n{lines}\n"),
    }
}

/// [`BASE`] with `lines` added to `[section]`.
pub(super) fn base_with(section: &str, lines: &str) -> String {
    with(BASE, section, lines)
}

/// `text` parses; the scenario.
pub(super) fn parses(text: &str) -> Scenario {
    match setup(text) {
        Ok(s) => s,
        Err(e) => panic!("{e}\nin:\n{text}"),
    }
}

/// `text` fails with an error on one line that names `s.toml` and exactly `field`; the
/// error.
pub(super) fn fails_at(text: &str, field: &str) -> ConfigError {
    let err = match setup(text) {
        Ok(_) => panic!("parsed, but expected an error at `{field}`:\n{text}"),
        Err(e) => e,
    };
    let shown = err.to_string();
    assert!(err.file.ends_with("s.toml"), "{shown}");
    assert!(shown.contains("s.toml"), "{shown}");
    assert_eq!(err.field.as_deref(), Some(field), "{shown}\nin:\n{text}");
    assert!(!shown.contains('\n'), "{shown}");
    err
}

/// [`fails_at`], and the message is exactly `message`.
pub(super) fn fails(text: &str, field: &str, message: &str) {
    let err = fails_at(text, field);
    assert_eq!(err.message, message, "{err}\nin:\n{text}");
}

/// Every `(text, field, message)` case [`fails`].
pub(super) fn all_fail(cases: &[(String, &str, &str)]) {
    for (text, field, message) in cases {
        fails(text, field, message);
    }
}
