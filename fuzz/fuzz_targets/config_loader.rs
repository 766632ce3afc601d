//! Arbitrary text through the config loader: no panic; whatever loads is a valid configuration
//! (six joints and links, distinct node ids, a bus budget that can be computed).
#![no_main]

use libfuzzer_sys::fuzz_target;
use urcan::config::Config;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Config::from_toml_str(text, "fuzz") {
        Ok(cfg) => {
            assert_eq!(cfg.joints.len(), 6);
            assert_eq!(cfg.links.len(), 6);
            let mut ids: Vec<u8> = cfg.joints.iter().map(|j| j.node_id).collect();
            ids.sort_unstable();
            ids.dedup();
            assert_eq!(ids.len(), 6);
            assert!(cfg.gravity.iter().all(|g| g.is_finite()));
            let b = urcan::bridge::budget::compute(&cfg, None);
            assert!(b.load_max.is_finite());
        }
        Err(e) => {
            // Every error names its origin.
            assert!(e.to_string().starts_with("fuzz"), "{e}");
        }
    }
});
