//! Episode split, normalisers fitted on the training split, and (observation, action chunk) windows.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeSet;

use crate::common::*;
use fingereye_data::{
    validate, DataError, Dataset, EpisodeSplit, Normalizer, Normalizers, SplitConfig, Values,
    WindowSampler, NORMALIZERS_FILE,
};

const PROPRIO: &str = "obs/proprio";
const ACTION: &str = "action";

#[test]
fn split_is_seeded_disjoint_and_complete() {
    for n in [1usize, 2, 3, 10, 37] {
        for seed in [0u64, 1, 42] {
            let cfg = SplitConfig {
                seed,
                ..SplitConfig::default()
            };
            let a = cfg.split(n).unwrap();
            assert_eq!(a, cfg.split(n).unwrap(), "not reproducible");
            let train: BTreeSet<_> = a.train.iter().copied().collect();
            let val: BTreeSet<_> = a.val.iter().copied().collect();
            assert_eq!(train.len(), a.train.len());
            assert_eq!(val.len(), a.val.len());
            assert!(train.is_disjoint(&val));
            let all: BTreeSet<_> = train.union(&val).copied().collect();
            assert_eq!(all, (0..n).collect::<BTreeSet<_>>());
            if n >= 2 {
                assert!(!a.val.is_empty() && !a.train.is_empty());
            } else {
                assert!(a.val.is_empty());
            }
        }
    }
    assert_eq!(SplitConfig::default().split(10).unwrap().val.len(), 1);
    assert_eq!(SplitConfig::default().split(37).unwrap().val.len(), 4);
    // A fraction of 0 trains on every episode (the paper's setting); any positive one holds out one.
    let all = SplitConfig {
        val_fraction: 0.0,
        seed: 3,
    };
    assert_eq!(all.split(50).unwrap().train, (0..50).collect::<Vec<_>>());
    let tiny = SplitConfig {
        val_fraction: 0.001,
        seed: 3,
    };
    assert_eq!(tiny.split(50).unwrap().val.len(), 1);
    let splits: BTreeSet<Vec<usize>> = (0..8)
        .map(|seed| {
            SplitConfig {
                val_fraction: 0.2,
                seed,
            }
            .split(37)
            .unwrap()
            .val
        })
        .collect();
    assert!(splits.len() > 1, "the seed does not change the split");
    assert!(matches!(
        SplitConfig::default().split(0),
        Err(DataError::Sampling(_))
    ));
    for bad in [-0.1, 1.0, f64::NAN] {
        let cfg = SplitConfig {
            val_fraction: bad,
            seed: 0,
        };
        assert!(cfg.split(5).is_err());
    }
}

/// Clean proprioception of frame `i` of episode `ep` (component 3 constant), scaled by `scale`.
fn proprio(ep: u64, i: u64, scale: f32) -> Vec<f32> {
    vec![
        ((ep * 7 + i * 3) % 17) as f32 * 0.1 - 0.5,
        i as f32 * 0.25 - ep as f32,
        -(ep as f32) * 0.5 + (i % 3) as f32,
        0.7,
    ]
    .into_iter()
    .map(|x| x * scale)
    .collect()
}

/// Clean action of frame `i` of episode `ep`, scaled by `scale`.
fn action(ep: u64, i: u64, scale: f32) -> Vec<f32> {
    vec![
        ((ep * 5 + i * 11) % 13) as f32 * 0.05 - 0.3,
        (i as f32 * 0.37).sin() + ep as f32 * 0.1,
        3.0 + ((i * i + ep) % 7) as f32,
    ]
    .into_iter()
    .map(|x| x * scale)
    .collect()
}

const LENS: [u64; 6] = [9, 14, 5, 11, 8, 12];

/// Six episodes of clean proprio/action; episodes in `extreme` get values ×1000.
fn clean_dataset(name: &str, extreme: &[usize]) -> Dataset {
    let dir = scratch(name);
    let mut ds = Dataset::create(&dir, &spec()).unwrap();
    let s = ds.spec().clone();
    for (ep, &len) in LENS.iter().enumerate() {
        let scale = if extreme.contains(&ep) { 1000.0 } else { 1.0 };
        let mut w = ds.begin_episode().unwrap();
        for i in 0..len {
            let mut f = frame(&s, ep as u64, i);
            f.insert(PROPRIO, proprio(ep as u64, i, scale));
            f.insert(ACTION, action(ep as u64, i, scale));
            w.append(&f).unwrap();
        }
        w.commit().unwrap();
    }
    ds
}

fn split6() -> EpisodeSplit {
    let s = SplitConfig {
        val_fraction: 0.34,
        seed: 7,
    }
    .split(LENS.len())
    .unwrap();
    assert_eq!(s.val.len(), 2);
    s
}

/// Rows of `f` over the episodes `eps`, flattened.
fn rows(eps: &[usize], f: fn(u64, u64, f32) -> Vec<f32>) -> Vec<f32> {
    eps.iter()
        .flat_map(|&e| (0..LENS[e]).flat_map(move |i| f(e as u64, i, 1.0)))
        .collect()
}

#[test]
fn normalisers_use_only_the_training_episodes() {
    let split = split6();
    let ds = clean_dataset("norm-extreme", &split.val);
    let n = Normalizers::fit(&ds, &split, &[PROPRIO], ACTION).unwrap();
    assert_eq!(n.fitted_on_episodes, split.train);
    assert_eq!(n.by_key.len(), 2);

    // Identical to a fit on a dataset whose validation episodes are ordinary.
    let plain = clean_dataset("norm-plain", &[]);
    assert_eq!(
        n,
        Normalizers::fit(&plain, &split, &[PROPRIO], ACTION).unwrap()
    );
    // ... while including the extreme episodes would change it.
    let everything = EpisodeSplit {
        train: (0..LENS.len()).collect(),
        val: vec![],
    };
    let all = Normalizers::fit(&ds, &everything, &[PROPRIO], ACTION).unwrap();
    assert_ne!(n.by_key, all.by_key);

    // Min–max: the training min/max map to exactly −1 / 1, the constant component to 0.
    let Some(Normalizer::MinMax { min, max }) = n.get(PROPRIO) else {
        panic!("proprio is not min–max: {:?}", n.get(PROPRIO));
    };
    let train_p = rows(&split.train, proprio);
    for k in 0..4 {
        let col: Vec<f64> = train_p
            .iter()
            .skip(k)
            .step_by(4)
            .map(|&x| x as f64)
            .collect();
        assert_eq!(min[k], col.iter().copied().fold(f64::INFINITY, f64::min));
        assert_eq!(
            max[k],
            col.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        );
    }
    assert!(
        max.iter().all(|&m| m < 100.0),
        "extreme episodes leaked: {max:?}"
    );
    let mut np = train_p.clone();
    n.get(PROPRIO).unwrap().apply(&mut np).unwrap();
    for k in 0..3 {
        let col: Vec<f32> = np.iter().skip(k).step_by(4).copied().collect();
        assert_eq!(col.iter().copied().fold(f32::INFINITY, f32::min), -1.0);
        assert_eq!(col.iter().copied().fold(f32::NEG_INFINITY, f32::max), 1.0);
    }
    assert!(np.iter().skip(3).step_by(4).all(|&x| x == 0.0));
    assert!(np.iter().all(|x| x.is_finite() && (-1.0..=1.0).contains(x)));

    // Z-score: the normalised training actions have mean ≈ 0, std ≈ 1.
    let mut na = rows(&split.train, action);
    n.get(ACTION).unwrap().apply(&mut na).unwrap();
    for k in 0..3 {
        let col: Vec<f64> = na.iter().skip(k).step_by(3).map(|&x| x as f64).collect();
        let mean = col.iter().sum::<f64>() / col.len() as f64;
        let std = (col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / col.len() as f64).sqrt();
        assert!(mean.abs() < 1e-5, "component {k}: mean {mean}");
        assert!((std - 1.0).abs() < 1e-5, "component {k}: std {std}");
    }
}

#[test]
fn apply_then_invert_is_the_identity() {
    let split = split6();
    let ds = clean_dataset("norm-roundtrip", &[]);
    let n = Normalizers::fit(&ds, &split, &[PROPRIO], ACTION).unwrap();
    for (key, f) in [
        (PROPRIO, proprio as fn(u64, u64, f32) -> Vec<f32>),
        (ACTION, action),
    ] {
        let norm = n.get(key).unwrap();
        // Training and validation rows, plus values outside the fitted range.
        let mut x = rows(&(0..LENS.len()).collect::<Vec<_>>(), f);
        let d = norm.dim();
        x.extend((0..d * 5).map(|k| (k as f32 - 7.0) * 1.3));
        let orig = x.clone();
        norm.apply(&mut x).unwrap();
        norm.invert(&mut x).unwrap();
        let constant =
            |k: usize| matches!(norm, Normalizer::MinMax { min, max } if min[k] == max[k]);
        for (j, (a, b)) in orig.iter().zip(&x).enumerate() {
            if constant(j % d) {
                // A constant component carries no information: everything maps back to the constant.
                assert_eq!(*b, 0.7, "{key}");
                continue;
            }
            assert!(
                (a - b).abs() <= 1e-5 * a.abs().max(1.0),
                "{key}: {a} -> {b}"
            );
        }
    }
    // A constant component comes back as its value; a zero-variance z-score does not divide by ~0.
    let c = Normalizer::fit_min_max(&[2.5, 2.5, 2.5], 1).unwrap();
    let mut x = [2.5f32];
    c.apply(&mut x).unwrap();
    assert_eq!(x, [0.0]);
    c.invert(&mut x).unwrap();
    assert_eq!(x, [2.5]);
    let z = Normalizer::fit_z_score(&[4.0, 4.0], 1).unwrap();
    let mut x = [4.0f32, 4.0 + 1e-7];
    z.apply(&mut x).unwrap();
    assert!(x.iter().all(|v| v.is_finite() && v.abs() < 1.0), "{x:?}");
    // Rows must match the component count.
    assert!(matches!(
        c.apply(&mut []).and(z.apply(&mut [1.0; 3]).map(|_| ())),
        Ok(())
    ));
    let two = Normalizer::fit_min_max(&[0.0, 1.0, 2.0, 3.0], 2).unwrap();
    assert!(matches!(
        two.apply(&mut [1.0; 3]),
        Err(DataError::Sampling(_))
    ));
    assert!(Normalizer::fit_z_score(&[1.0; 3], 2).is_err());
}

#[test]
fn normalisers_round_trip_through_json_in_the_dataset() {
    let split = split6();
    let ds = clean_dataset("norm-json", &[]);
    let n = Normalizers::fit(&ds, &split, &[PROPRIO, "obs/plate/index/delta_l"], ACTION).unwrap();
    n.save_to_dataset(&ds).unwrap();
    let path = ds.path().join(NORMALIZERS_FILE);
    assert_eq!(Normalizers::default_path(&ds), path);
    assert!(path.is_file());
    assert!(!ds.path().join(format!("{NORMALIZERS_FILE}.tmp")).exists());
    assert_eq!(Normalizers::load(&path).unwrap(), n);
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(
        text.contains("\"min_max\"") && text.contains("\"z_score\""),
        "{text}"
    );

    // Survives reopening, and the dataset stays valid.
    let dir = ds.path().to_path_buf();
    drop(ds);
    let ds = Dataset::open(&dir).unwrap();
    assert_eq!(Normalizers::load_from_dataset(&ds).unwrap(), n);
    assert!(validate(&dir).is_ok());

    // Elsewhere (e.g. beside a checkpoint), replacing an existing file.
    let other = scratch("norm-json-other").join("ckpt/normalizers.json");
    n.save(&other).unwrap();
    n.save(&other).unwrap();
    assert_eq!(Normalizers::load(&other).unwrap(), n);
    assert!(matches!(
        Normalizers::load(other.with_extension("missing")),
        Err(DataError::Io { .. })
    ));
    std::fs::write(&other, b"{ not json").unwrap();
    assert!(matches!(
        Normalizers::load(&other),
        Err(DataError::Corrupt(_))
    ));
}

/// Bit patterns of values as the sampler returns them (f32; others converted by value).
fn as_f32_bits(v: &Values) -> Vec<u32> {
    match v {
        Values::U8(x) => x.iter().map(|&e| (e as f32).to_bits()).collect(),
        Values::U16(x) => x.iter().map(|&e| (e as f32).to_bits()).collect(),
        Values::I64(x) => x.iter().map(|&e| (e as f32).to_bits()).collect(),
        Values::F32(x) => x.iter().map(|e| e.to_bits()).collect(),
        Values::F64(x) => x.iter().map(|&e| (e as f32).to_bits()).collect(),
    }
}

/// Values as f64 (the sampler's inputs before its f32 conversion).
fn as_f64(v: &Values) -> Vec<f64> {
    match v {
        Values::U8(x) => x.iter().map(|&e| f64::from(e)).collect(),
        Values::U16(x) => x.iter().map(|&e| f64::from(e)).collect(),
        Values::I64(x) => x.iter().map(|&e| e as f64).collect(),
        Values::F32(x) => x.iter().map(|&e| f64::from(e)).collect(),
        Values::F64(x) => x.clone(),
    }
}

fn bits(x: &[f32]) -> Vec<u32> {
    x.iter().map(|e| e.to_bits()).collect()
}

#[test]
fn windows_match_recorded_frames_and_pad_the_end() {
    let dir = scratch("windows");
    let mut ds = Dataset::create(&dir, &spec()).unwrap();
    let lens = [7u64, 3, 12];
    for (ep, &len) in lens.iter().enumerate() {
        record(&mut ds, ep as u64, len);
    }
    let s = ds.spec().clone();
    let arr = |k: &str| s.arrays.iter().find(|a| a.key == k).unwrap().clone();
    let obs_keys = [
        PROPRIO,
        "obs/plate/index/delta_l",
        "obs/wrist/rgb",
        "obs/depth",
    ];
    let horizon = 5;
    let episodes = [2usize, 1, 0];
    let sampler = WindowSampler::new(&ds, &episodes, &obs_keys, ACTION, horizon).unwrap();
    assert_eq!(sampler.len(), 22);
    assert_eq!(sampler.horizon(), horizon);
    assert_eq!(sampler.action_dim(), 3);
    assert!(sampler.get(sampler.len()).is_none());

    let mut i = 0;
    for &ep in &episodes {
        let len = lens[ep];
        for t in 0..len {
            let w = sampler.get(i).unwrap();
            i += 1;
            assert_eq!((w.episode, w.t), (ep, t as usize));
            assert_eq!(w.obs.len(), obs_keys.len());
            for k in obs_keys {
                assert_eq!(
                    bits(&w.obs[k]),
                    as_f32_bits(&values(&arr(k), ep as u64, t)),
                    "episode {ep} t {t} {k}"
                );
            }
            assert_eq!(w.actions.len(), horizon * 3);
            assert_eq!(w.mask.len(), horizon);
            for (s, row) in w.actions.chunks(3).enumerate() {
                let f = t + s as u64;
                assert_eq!(w.mask[s], f < len);
                let want = values(&arr(ACTION), ep as u64, f.min(len - 1));
                assert_eq!(bits(row), as_f32_bits(&want), "episode {ep} t {t} step {s}");
            }
        }
    }
    assert_eq!(i, sampler.len());

    // The last window of an episode: its action, then repeats of it, masked.
    let last = sampler.get(11).unwrap();
    assert_eq!((last.episode, last.t), (2, 11));
    assert_eq!(last.mask, [true, false, false, false, false]);
    let first_row = &last.actions[..3];
    assert!(last.actions.chunks(3).all(|r| bits(r) == bits(first_row)));
    // A 3-frame episode shorter than the horizon.
    let short = sampler.get(12).unwrap();
    assert_eq!((short.episode, short.t), (1, 0));
    assert_eq!(short.mask, [true, true, true, false, false]);

    // Normalising a window touches the keys that have normalisers and the actions.
    let n = Normalizers::fit(
        &ds,
        &EpisodeSplit {
            train: vec![0, 2],
            val: vec![1],
        },
        &["obs/plate/index/delta_l"],
        ACTION,
    )
    .unwrap();
    let mut w = sampler.get(3).unwrap();
    let before = w.clone();
    n.apply_window(&mut w, ACTION).unwrap();
    assert_eq!(w.obs[PROPRIO], before.obs[PROPRIO]);
    // ΔL is normalised with statistics of the training episodes (0 and 2) computed here from the
    // recorded frames, not taken from the normaliser.
    const DL: &str = "obs/plate/index/delta_l";
    let mut train_rows = Vec::new();
    for ep in [0, 2] {
        train_rows.extend(as_f64(&ds.read_episode(DL, ep).unwrap().values));
    }
    let expect = |x: f32, k: usize| -> f64 {
        let col: Vec<f64> = train_rows
            .iter()
            .skip(k)
            .step_by(6)
            .copied()
            .filter(|v| v.is_finite())
            .collect();
        match n.get(DL).unwrap() {
            Normalizer::MinMax { .. } => {
                let (lo, hi) = col
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                        (a.min(v), b.max(v))
                    });
                2.0 * (f64::from(x) - lo) / (hi - lo) - 1.0
            }
            Normalizer::ZScore { .. } => {
                let m = col.iter().sum::<f64>() / col.len() as f64;
                let sd =
                    (col.iter().map(|v| (v - m).powi(2)).sum::<f64>() / col.len() as f64).sqrt();
                (f64::from(x) - m) / sd
            }
        }
    };
    assert_eq!(w.obs[DL].len(), before.obs[DL].len());
    assert_ne!(
        bits(&w.obs[DL]),
        bits(&before.obs[DL]),
        "ΔL left as recorded"
    );
    for (i, (&got, &raw)) in w.obs[DL].iter().zip(&before.obs[DL]).enumerate() {
        if raw.is_nan() {
            assert!(got.is_nan(), "ΔL element {i}: NaN normalised to {got}");
            continue;
        }
        let want = expect(raw, i % 6);
        assert!(
            (f64::from(got) - want).abs() < 1e-5 * want.abs().max(1.0),
            "ΔL element {i}: {got} normalised, {want} expected from {raw}"
        );
    }
    let mut want = before.actions.clone();
    n.get(ACTION).unwrap().apply(&mut want).unwrap();
    assert_eq!(bits(&w.actions), bits(&want));

    // Bad requests.
    assert!(matches!(
        WindowSampler::new(&ds, &[0], &obs_keys, ACTION, 0),
        Err(DataError::Sampling(_))
    ));
    assert!(matches!(
        WindowSampler::new(&ds, &[0], &["obs/nope"], ACTION, 2),
        Err(DataError::NoSuchArray(_))
    ));
    assert!(matches!(
        WindowSampler::new(&ds, &[3], &obs_keys, ACTION, 2),
        Err(DataError::NoSuchEpisode(3))
    ));
    let empty = WindowSampler::new(&ds, &[], &obs_keys, ACTION, 2).unwrap();
    assert!(empty.is_empty() && empty.get(0).is_none());
    assert!(matches!(
        Normalizers::fit(
            &ds,
            &EpisodeSplit {
                train: vec![],
                val: vec![0]
            },
            &[PROPRIO],
            ACTION
        ),
        Err(DataError::Sampling(_))
    ));
}
