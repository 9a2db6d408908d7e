//! `PAIRS.csv` wrench–deformation pairs for `calibrate fit`.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(pairs) = fingereye_sense::wrench::read_pairs_csv(data) {
        for p in &pairs {
            let _ = p;
        }
    }
});
