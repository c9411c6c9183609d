//! Arbitrary bytes as a config file: parsed, or refused with one message
//! that names the file; an accepted config survives a round trip.
#![no_main]

use hde_config::Config;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    match Config::parse(&text, "fuzz.toml") {
        Ok(cfg) => {
            let again = Config::parse(&cfg.to_toml(), "again.toml")
                .unwrap_or_else(|e| panic!("accepted config does not round-trip: {e}"));
            assert_eq!(again, cfg);
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.starts_with("fuzz.toml"), "{msg}");
            assert!(!msg.contains('\n'), "not one line: {msg}");
        }
    }
});
