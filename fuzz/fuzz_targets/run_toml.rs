//! The TOML files that describe a run rather than a device: a rig file, an experiment spec (parsed, then
//! expanded into its jobs) and a policy's `config.toml` (the first byte picks the parser).
#![no_main]
use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else { return };
    let Ok(text) = std::str::from_utf8(rest) else { return };
    match which % 3 {
        0 => drop(fingereye_hw::rig::RigConfig::from_toml_str(text, Path::new("/fuzz/rig.toml"))),
        1 => {
            if let Ok(spec) = fingereye_experiment::Spec::from_toml(text) {
                if let Ok(plan) = fingereye_experiment::Plan::new(&spec) {
                    drop(plan.local_order());
                }
            }
        }
        _ => {
            if let Ok(c) = fingereye_policy::PolicyConfig::from_toml(text) {
                let _ = c.param_count();
                drop(c.to_toml());
            }
        }
    }
});
