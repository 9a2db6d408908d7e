//! Helpers shared by the rig test binaries.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use fingereye_hw::fake_rig::FakeRig;

/// A fresh, absent folder under the temp dir for `tag`.
pub fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "fingereye-rig-{tag}-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Waits until every module has a tared, valid reading.
pub fn wait_for_tare(rig: &FakeRig) {
    let sensing = rig.sensing().expect("sensing");
    let t0 = Instant::now();
    loop {
        let ready = (0..sensing.module_names().len())
            .all(|i| sensing.reading(i).is_some_and(|r| r.tared && r.valid));
        if ready {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the sensing service never tared: {:?}",
            (0..sensing.module_names().len())
                .map(|i| sensing.last_error(i))
                .collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}
