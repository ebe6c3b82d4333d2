//! Scenario files (including `[avoidance]` and `[[faults]]`): arbitrary text never
//! panics the parser; what it accepts is finite and consistent; errors are one line.
//! The formation a scenario names is read from a fixed directory holding `f.toml`.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use skein_config::Scenario;

fn dir() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("skein-fuzz-scenario-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(
            d.join("f.toml"),
            "name='t'\npoints=[[0,0,0],[1,0,0],[0,1,0],[0,0,1]]\ngraph='complete'\n",
        )
        .unwrap();
        d
    })
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    match Scenario::parse(&dir().join("s.toml"), text) {
        Ok(s) => {
            assert!(s.duration_s.is_finite() && s.duration_s > 0.0);
            assert!(s.avoidance.activation >= s.avoidance.radius);
            for f in &s.faults {
                assert!(f.at_s().is_finite() && f.at_s() >= 0.0);
            }
        }
        Err(e) => assert!(!e.to_string().contains('\n'), "{e}"),
    }
});
