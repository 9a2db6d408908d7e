//! `fingereye dataset info | validate` on a recorded dataset, and on one with a missing array.

use fingereye_data::{ArraySpec, Dataset, DatasetSpec, Dtype, Frame, FORMAT_VERSION};

use crate::cli::{run, scratch, stdout};

/// A two-episode dataset of proprioception and actions at 10 Hz.
fn record(dir: &std::path::Path) {
    let spec = DatasetSpec {
        format_version: FORMAT_VERSION,
        task: "coin".into(),
        robot: "leap_hand (twin)".into(),
        record_rate_hz: 10.0,
        control_rate_hz: 10.0,
        software_version: "fingereye test".into(),
        cameras: Vec::new(),
        arrays: vec![
            ArraySpec::vector("obs/proprio", Dtype::F32, &["a", "b"], "rad"),
            ArraySpec::vector("action", Dtype::F32, &["a", "b"], "rad"),
        ],
    };
    let mut ds = Dataset::create(dir, &spec).expect("create");
    for ep in 0..2i64 {
        let mut w = ds.begin_episode().expect("begin");
        for i in 0..5i64 {
            let v = vec![(ep * 10 + i) as f32, -1.0];
            let f = Frame::new(ep * 1_000_000_000 + i * 100_000_000)
                .with("obs/proprio", v.clone())
                .with("action", v);
            w.append(&f).expect("append");
        }
        w.commit().expect("commit");
    }
}

#[test]
fn info_and_validate_a_recorded_dataset() {
    let dir = scratch("dataset").join("ds");
    record(&dir);
    let o = run(&["dataset", "info", dir.to_str().expect("utf-8")]);
    assert!(o.status.success(), "{}", stdout(&o));
    let text = stdout(&o);
    assert!(
        text.contains("coin") && text.contains("obs/proprio"),
        "{text}"
    );
    let o = run(&["dataset", "validate", dir.to_str().expect("utf-8")]);
    assert!(o.status.success(), "{}", stdout(&o));

    std::fs::remove_dir_all(dir.join("data").join("action")).expect("remove an array");
    let o = run(&["dataset", "validate", dir.to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stdout(&o).contains("action"), "{}", stdout(&o));
}
