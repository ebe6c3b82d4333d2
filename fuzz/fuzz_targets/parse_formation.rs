//! Formation files: arbitrary text never panics the parser; errors are one line.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use skein_config::Formation;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    match Formation::parse(Path::new("fuzz.toml"), text) {
        Ok(f) => assert!(f.points.iter().flatten().all(|x| x.is_finite())),
        Err(e) => assert!(!e.to_string().contains('\n'), "{e}"),
    }
});
