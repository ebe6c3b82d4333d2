//! Parsing an agent id out of a key expression: never panics, and an id it returns is
//! written canonically in the key (no sign, no leading zero, so "03" cannot alias 3).
#![no_main]

use libfuzzer_sys::fuzz_target;
use skein_protocol::Keys;

fuzz_target!(|data: &[u8]| {
    let Ok(key) = std::str::from_utf8(data) else { return };
    let keys = Keys::new("fuzz").unwrap();
    if let Some(id) = keys.agent_id_of(key) {
        let rest = key.strip_prefix("skein/v1/fuzz/").unwrap();
        let rest = rest.strip_prefix("alive/").unwrap_or(rest);
        let seg = rest.strip_prefix("agent/").unwrap().split('/').next().unwrap();
        assert_eq!(seg, id.to_string());
    }
});
