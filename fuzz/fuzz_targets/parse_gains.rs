//! Gains files: arbitrary text never panics the parser; what it accepts is finite;
//! errors are one line.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use skein_config::GainsFile;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    match GainsFile::parse(Path::new("fuzz.json"), text) {
        Ok(g) => {
            assert!(g.k_d.is_finite() && g.k_v.is_finite());
            for a in &g.agents {
                for n in &a.neighbors {
                    assert!([n.a, n.b, n.c, n.distance, n.dz].iter().all(|x| x.is_finite()));
                }
            }
        }
        Err(e) => assert!(!e.to_string().contains('\n'), "{e}"),
    }
});
