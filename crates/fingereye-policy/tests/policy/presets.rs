//! The observation presets over a twin-shaped dataset spec (the token counts the paper's Tables 1 and 2
//! imply), the paper's per-task settings, and the plate-pose tokens: an invalid or non-finite ΔL reaches
//! the network as zeros with its flag, never as NaN, also through a training run.

use crate::common;

use std::collections::BTreeMap;

use burn::tensor::Device;
use fingereye_data::keys::specs;
use fingereye_data::{
    ArraySpec, CameraModel, CameraRole, CameraSpec, Dataset, DatasetSpec, Dtype, Frame,
    Normalizers, SplitConfig, FORMAT_VERSION,
};
use fingereye_policy::config::{DecoderKind, EncoderKind, GroupConfig, GroupKind, PLATE_TOKEN_DIM};
use fingereye_policy::data::{tokens_from_obs, SampleSource, WindowSource};
use fingereye_policy::train::Trainer;
use fingereye_policy::{modality_groups, task_preset, task_settings, Modality};

fn camera(name: &str, role: CameraRole, module: Option<&str>) -> CameraSpec {
    CameraSpec {
        name: name.into(),
        role,
        module: module.map(str::to_string),
        camera: CameraModel {
            width: 256,
            height: 192,
            fx: 200.0,
            fy: 200.0,
            cx: 127.5,
            cy: 95.5,
            distortion: [0.0; 5],
        },
    }
}

/// The twin's recording: two modules with tip and root cameras, a wrist camera, joints, wrist position,
/// sensed ΔL with validity, tactile maps, 8-D actions.
fn twin_spec(tactile: bool, sensing: bool) -> DatasetSpec {
    let mut arrays = vec![specs::joint_pos(&["a"; 8]), specs::wrist_pos()];
    for m in ["index", "thumb"] {
        arrays.push(specs::delta_l_true(m));
        if sensing {
            arrays.push(specs::delta_l(m));
            arrays.push(specs::delta_l_valid(m));
        }
        if tactile {
            arrays.push(specs::tactile(m, 64, 96));
        }
    }
    arrays.push(specs::action(&["j"; 8], "rad"));
    DatasetSpec {
        format_version: FORMAT_VERSION,
        task: "coin".into(),
        robot: "test".into(),
        record_rate_hz: 10.0,
        control_rate_hz: 10.0,
        software_version: "test".into(),
        cameras: vec![
            camera("index_tip", CameraRole::FingertipTip, Some("index")),
            camera("index_root", CameraRole::FingertipRoot, Some("index")),
            camera("thumb_tip", CameraRole::FingertipTip, Some("thumb")),
            camera("thumb_root", CameraRole::FingertipRoot, Some("thumb")),
            camera("wrist", CameraRole::Wrist, None),
        ],
        arrays,
    }
}

#[test]
fn presets_give_the_paper_token_groups() {
    let spec = twin_spec(true, true);
    let proprio = task_settings("coin").expect("coin").proprio;
    let tokens = |m: Modality| -> (usize, Vec<String>) {
        let g = modality_groups(m, &spec, proprio).expect("groups");
        (
            g.iter().map(GroupConfig::num_tokens).sum(),
            g.iter().map(|g| g.name.clone()).collect(),
        )
    };
    assert_eq!(
        tokens(Modality::W),
        (2, vec!["wrist".into(), "proprio".into()])
    );
    assert_eq!(tokens(Modality::WM).0, 4);
    assert_eq!(tokens(Modality::WFE).0, 6);
    assert_eq!(tokens(Modality::WT).0, 4);
    assert_eq!(
        tokens(Modality::WFEP).0,
        6 + 2,
        "one plate token per sensed module"
    );
    let wm = modality_groups(Modality::WM, &spec, proprio).expect("W+M");
    assert_eq!(
        wm[0].members,
        ["index_tip", "thumb_tip"],
        "W+M: tip cameras only"
    );
    let wt = modality_groups(Modality::WT, &spec, proprio).expect("W+T");
    assert_eq!(wt[0].kind, GroupKind::Tactile);
    assert_eq!(wt[0].members, ["index", "thumb"]);
    let p = modality_groups(Modality::WFEP, &spec, proprio).expect("W+FE+P");
    let plate = p.last().expect("plate group");
    assert_eq!(
        (plate.kind, plate.members.clone()),
        (
            GroupKind::Plate,
            vec!["index".to_string(), "thumb".to_string()]
        )
    );
    assert_eq!(
        plate.member_keys(0),
        ["obs/index/delta_l", "obs/index/delta_l_valid"]
    );
    // Nut picking commands the wrist too, so its proprioception has it.
    let nut = modality_groups(
        Modality::W,
        &spec,
        task_settings("nut").expect("nut").proprio,
    )
    .expect("nut");
    assert_eq!(nut[1].members, ["obs/joint_pos", "obs/wrist_pos"]);
    assert_eq!(nut[1].dims, [8, 3]);
    // What a dataset lacks is named with the option that records it.
    let plain = twin_spec(false, false);
    let e = modality_groups(Modality::WT, &plain, proprio).expect_err("no tactile");
    assert!(e.to_string().contains("--tactile"), "{e}");
    let e = modality_groups(Modality::WFEP, &plain, proprio).expect_err("no sensing");
    assert!(e.to_string().contains("--sensing"), "{e}");
    for (s, m) in [
        ("w+fe", Modality::WFE),
        ("W-FE-P", Modality::WFEP),
        (" w ", Modality::W),
    ] {
        assert_eq!(s.parse::<Modality>().expect(s), m);
    }
    assert!("W+X".parse::<Modality>().is_err());
}

#[test]
fn task_presets_carry_the_papers_settings() {
    let spec = twin_spec(false, false);
    for (task, tp, ta, epochs, demos) in [
        ("coin", 16, 16, 500, 50),
        ("nut", 16, 8, 500, 50),
        ("peg", 16, 16, 300, 200),
    ] {
        let s = task_settings(task).expect(task);
        assert_eq!(
            (s.horizon, s.n_action_steps, s.epochs, s.demos),
            (tp, ta, epochs, demos)
        );
        let c = task_preset("paper", task, Modality::WFE, &spec).expect("paper preset");
        assert_eq!((c.model.horizon, c.model.n_action_steps), (tp, ta));
        assert_eq!(c.train.epochs, Some(epochs));
        assert_eq!(
            c.train.val_fraction, 0.0,
            "the paper trains on every demonstration"
        );
        assert_eq!(c.modality, Some(Modality::WFE));
        // The training seed never moves the split.
        let mut other = c.clone();
        other.train.seed += 1;
        assert_eq!(other.train.split_seed(), c.train.split_seed());
    }
    let q = task_preset("quick", "coin", Modality::W, &spec).expect("quick");
    assert_eq!((q.train.epochs, q.train.val_fraction), (None, 0.0));
    // 500 epochs over 4,100 windows at batch 256: 16 whole batches an epoch.
    let c = task_preset("paper", "coin", Modality::W, &spec).expect("paper");
    assert_eq!(c.train.steps_for_epochs(500, 4100), 8000);
    assert!(task_settings("cup").is_err());
}

fn plate_config() -> fingereye_policy::PolicyConfig {
    let mut groups = common::groups(3, 2);
    groups.push(GroupConfig {
        name: "plate".into(),
        kind: GroupKind::Plate,
        members: vec!["index".into()],
        dims: vec![],
        per_member: false,
    });
    common::tiny(groups, EncoderKind::GroupEnc, DecoderKind::GroupDec)
}

#[test]
fn plate_tokens_are_zero_with_a_cleared_flag_when_the_reading_is_invalid() {
    let c = plate_config();
    c.validate().expect("valid config");
    let mut obs: BTreeMap<String, Vec<f32>> = BTreeMap::new();
    for k in c.obs_keys() {
        let n = if k.ends_with("/summary") {
            c.model.summary_dim
        } else {
            4
        };
        obs.insert(k, vec![0.25; n]);
    }
    let dl = "obs/index/delta_l".to_string();
    let valid = "obs/index/delta_l_valid".to_string();
    let plate_token = |obs: &BTreeMap<String, Vec<f32>>| {
        tokens_from_obs(&c, obs)
            .expect("tokens")
            .pop()
            .expect("plate token")
    };
    obs.insert(dl.clone(), vec![0.1, -0.2, 0.3, -0.4, 0.5, -0.6]);
    obs.insert(valid.clone(), vec![1.0]);
    assert_eq!(plate_token(&obs), [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 1.0]);
    obs.insert(valid.clone(), vec![0.0]);
    assert_eq!(plate_token(&obs), [0.0; PLATE_TOKEN_DIM]);
    // A reading flagged valid but not finite is invalid too.
    obs.insert(dl.clone(), vec![f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]);
    obs.insert(valid, vec![1.0]);
    assert_eq!(plate_token(&obs), [0.0; PLATE_TOKEN_DIM]);
}

#[test]
fn training_on_readings_with_invalid_frames_stays_finite() {
    let c = plate_config();
    let dir = std::env::temp_dir().join(format!("fingereye-policy-plate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let vector = |key: &str, n: u64| {
        let mut a = ArraySpec::vector(key, Dtype::F32, &[], "1");
        a.shape = vec![n];
        a
    };
    let mut arrays = vec![
        vector("obs/fe0/summary", 8),
        vector("obs/fe1/summary", 8),
        vector("obs/wrist/summary", 8),
        vector("obs/qpos", 4),
        specs::delta_l("index"),
        specs::delta_l_valid("index"),
        vector("action", 2),
    ];
    for a in &mut arrays {
        a.chunk_frames = 8;
    }
    let spec = DatasetSpec {
        format_version: FORMAT_VERSION,
        task: "test".into(),
        robot: "test".into(),
        record_rate_hz: 10.0,
        control_rate_hz: 10.0,
        software_version: "test".into(),
        cameras: vec![],
        arrays,
    };
    let mut ds = Dataset::create(&dir, &spec).expect("create");
    for ep in 0..3u64 {
        let mut w = ds.begin_episode().expect("episode");
        for i in 0..12u64 {
            let x = (ep * 12 + i) as f32 * 0.1;
            // Every third reading is lost: NaN with its flag cleared, as the sensing pipeline records it.
            let ok = i % 3 != 0;
            let d = if ok {
                vec![x * 1e-3; 6]
            } else {
                vec![f32::NAN; 6]
            };
            let f = Frame::new((i * 100_000_000) as i64)
                .with("obs/fe0/summary", vec![x; 8])
                .with("obs/fe1/summary", vec![-x; 8])
                .with("obs/wrist/summary", vec![0.5f32; 8])
                .with("obs/qpos", vec![x, 2.0 * x, 0.0, 1.0])
                .with("obs/index/delta_l", d)
                .with("obs/index/delta_l_valid", vec![u8::from(ok)])
                .with("action", vec![x.sin(), x.cos()]);
            w.append(&f).expect("append");
        }
        w.commit().expect("commit");
    }
    let split = SplitConfig {
        val_fraction: 0.0,
        seed: 0,
    }
    .split(ds.num_episodes())
    .expect("split");
    let keys = c.normalized_keys();
    assert!(keys.contains(&"obs/index/delta_l".to_string()));
    assert!(
        !keys.iter().any(|k| k.ends_with("delta_l_valid")),
        "flags are not normalised"
    );
    let key_refs: Vec<&str> = keys.iter().map(String::as_str).collect();
    let norms = Normalizers::fit(&ds, &split, &key_refs, &c.action_key).expect("normalisers");
    let src = WindowSource::new(&ds, &split.train, &c, &norms).expect("windows");
    for i in 0..src.len() {
        let s = src.sample(i).expect("sample");
        assert!(
            s.tokens.iter().flatten().all(|v| v.is_finite()),
            "sample {i} has a NaN input"
        );
    }
    let device = Device::default();
    let mut t = Trainer::new(&c, &device).expect("trainer");
    t.run(&src, None, None, &mut |_| {}).expect("training");
    assert!(
        t.history().iter().all(|p| p.train.is_finite()),
        "{:?}",
        t.history()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
