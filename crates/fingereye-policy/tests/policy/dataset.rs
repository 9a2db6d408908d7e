//! The dataset path: windows of a recorded fingereye-data dataset become normalised samples in token order,
//! and a short training run on them works.

use crate::common;

use burn::tensor::Device;
use fingereye_data::{
    ArraySpec, Dataset, DatasetSpec, Dtype, EpisodeSplit, Frame, Normalizers, SplitConfig,
    FORMAT_VERSION,
};
use fingereye_policy::config::{DecoderKind, EncoderKind};
use fingereye_policy::data::{SampleSource, WindowSource};
use fingereye_policy::train::Trainer;

fn vector(key: &str, n: u64) -> ArraySpec {
    let mut a = ArraySpec::vector(key, Dtype::F32, &[], "1");
    a.shape = vec![n];
    a.chunk_frames = 8;
    a
}

#[test]
fn dataset_windows_become_normalised_samples() {
    // Summaries recorded as plain arrays here (the summary cache stores them as derived arrays).
    let mut c = common::tiny(
        common::groups(3, 2),
        EncoderKind::GroupEnc,
        DecoderKind::GroupDec,
    );
    // Long enough to learn the linear map below (0.6 s here).
    c.train.steps = 300;
    c.train.eval_every = 100;
    let dir = std::env::temp_dir().join(format!("fingereye-policy-ds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let spec = DatasetSpec {
        format_version: FORMAT_VERSION,
        task: "test".into(),
        robot: "test".into(),
        record_rate_hz: 10.0,
        control_rate_hz: 10.0,
        software_version: "fingereye-policy test".into(),
        cameras: vec![],
        arrays: vec![
            vector("obs/fe0/summary", 8),
            vector("obs/fe1/summary", 8),
            vector("obs/wrist/summary", 8),
            vector("obs/qpos", 4),
            vector("action", 2),
        ],
    };
    let mut ds = Dataset::create(&dir, &spec).expect("create");
    for ep in 0..4u64 {
        let mut w = ds.begin_episode().expect("episode");
        for i in 0..10u64 {
            let x = (ep * 10 + i) as f32;
            let f = Frame::new((i * 100_000_000) as i64)
                .with("obs/fe0/summary", vec![x; 8])
                .with("obs/fe1/summary", vec![-x; 8])
                .with("obs/wrist/summary", vec![0.5f32; 8])
                .with("obs/qpos", vec![x, 2.0 * x, 0.0, 1.0])
                .with("action", vec![x / 40.0, -x / 20.0]);
            w.append(&f).expect("append");
        }
        w.commit().expect("commit");
    }
    let split = EpisodeSplit::of(
        &ds,
        &SplitConfig {
            val_fraction: 0.25,
            seed: 0,
        },
    )
    .expect("split");
    let norms = Normalizers::fit(&ds, &split, &["obs/qpos"], "action").expect("fit");
    let src = WindowSource::new(&ds, &split.train, &c, &norms).expect("source");
    assert_eq!(src.len(), 30);
    let s = src.sample(0).expect("sample");
    // Tokens: fe0, fe1 (summaries, not normalised), wrist, proprio (min-max to [-1, 1]), plate? no (3 groups).
    assert_eq!(s.tokens.len(), 4);
    let x0 = (split.train[0] * 10) as f32;
    assert_eq!(s.tokens[0], vec![x0; 8]);
    assert_eq!(s.tokens[1], vec![-x0; 8]);
    assert!(s.tokens[3].iter().all(|v| (-1.0..=1.0).contains(v)));
    assert_eq!(s.mask.len(), c.model.horizon);
    // The window at an episode's last frame is padded.
    let last = src.sample(9).expect("last");
    assert_eq!(last.mask, vec![true, false, false]);
    let mut tr = Trainer::new(&c, &Device::flex()).expect("trainer");
    let val = WindowSource::new(&ds, &split.val, &c, &norms).expect("val");
    tr.run(&src, Some(&val), None, &mut |_| {}).expect("train");
    assert_eq!(tr.step(), c.train.steps);
    // The known answer: the actions are linear in the observed frame index, uniformly spaced, so after
    // z-scoring a policy that ignores its observations (predicting the mean, 0) scores
    // E|z| = √12/4 ≈ 0.87 in L1. One that reads them must end far below; 0.4 is under half of that.
    let h = tr.history();
    let tail = &h[h.len() - 20..];
    let train_tail = tail.iter().map(|p| f64::from(p.train)).sum::<f64>() / tail.len() as f64;
    let val_last = h
        .iter()
        .rev()
        .find_map(|p| p.val)
        .expect("a validation loss");
    assert!(
        train_tail < 0.4 && f64::from(val_last) < 0.4,
        "training loss {train_tail:.3} (last 20 steps), validation {val_last:.3}: not learning"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn presets_take_their_groups_from_the_dataset_spec() {
    use fingereye_data::{CameraModel, CameraRole, CameraSpec};
    use fingereye_policy::config::GroupKind;
    use fingereye_policy::summary::dataset_groups;
    let cam = |name: &str, role| CameraSpec {
        name: name.into(),
        role,
        module: None,
        camera: CameraModel {
            width: 256,
            height: 192,
            fx: 76.0,
            fy: 76.0,
            cx: 127.5,
            cy: 95.5,
            distortion: [0.0; 5],
        },
    };
    let spec = DatasetSpec {
        format_version: FORMAT_VERSION,
        task: "test".into(),
        robot: "test".into(),
        record_rate_hz: 10.0,
        control_rate_hz: 10.0,
        software_version: "fingereye-policy test".into(),
        cameras: vec![
            cam("index_tip", CameraRole::FingertipTip),
            cam("wrist", CameraRole::Wrist),
            cam("index_root", CameraRole::FingertipRoot),
            cam("scene", CameraRole::Other),
        ],
        arrays: vec![
            ArraySpec::rgb("obs/index_tip/rgb", 192, 256),
            vector("obs/joint_pos", 8),
            vector("obs/index/delta_l", 6),
            vector("obs/wrist_pos", 3),
            ArraySpec::vector("obs/flag", Dtype::U8, &["f"], "1"),
            vector("action", 8),
        ],
    };
    let g = dataset_groups(&spec);
    let names: Vec<&str> = g.iter().map(|g| g.name.as_str()).collect();
    assert_eq!(names, ["fe", "wrist", "proprio"]);
    assert_eq!(g[0].members, ["index_tip", "index_root"]);
    assert_eq!(g[0].kind, GroupKind::Camera);
    assert_eq!(g[1].members, ["wrist"]);
    // Per-module arrays (plate ΔL) and non-float arrays are not proprioception.
    assert_eq!(g[2].members, ["obs/joint_pos", "obs/wrist_pos"]);
    assert_eq!(g[2].dims, [8, 3]);
}
