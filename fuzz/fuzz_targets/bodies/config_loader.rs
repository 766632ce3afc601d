// The body of the `config_loader` fuzz target, shared with tests/fuzz_seeds.rs (which runs it
// over fuzz/seeds/config_loader on the stable toolchain).

use urcan::config::Config;

pub fn config_loader(data: &[u8]) {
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
            let b = urcan::bridge::budget::compute(&cfg, false);
            assert!(b.load_max.is_finite());
        }
        Err(e) => {
            // Every error names its origin.
            assert!(e.to_string().starts_with("fuzz"), "{e}");
        }
    }
}
