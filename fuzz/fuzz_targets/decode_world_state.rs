//! `decode::<WorldState>` on arbitrary bytes: never panics; whatever it accepts is valid,
//! and survives a round trip through the encoder unchanged.
#![no_main]

use libfuzzer_sys::fuzz_target;
use skein_protocol::{decode, encode, WorldState, Validate};

fuzz_target!(|data: &[u8]| {
    if let Ok(m) = decode::<WorldState>(data) {
        assert!(m.validate().is_ok());
        assert_eq!(decode::<WorldState>(&encode(&m)).as_ref(), Ok(&m));
    }
});
