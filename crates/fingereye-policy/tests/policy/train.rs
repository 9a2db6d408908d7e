//! Training: masking, schedules, checkpoint round trip, resume = uninterrupted, and that learning works.

use crate::common;

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};
use fingereye_policy::config::{DecoderKind, EncoderKind, GroupKind, PolicyConfig};
use fingereye_policy::data::{make_batch, synthetic_samples, Sample};
use fingereye_policy::runtime::PolicyRuntime;
use fingereye_policy::train::{
    ema_decay, learning_rate, load_eval_model, masked_l1, scalar, CheckpointMeta, CheckpointPlan,
    Trainer,
};
use fingereye_policy::Policy;

struct Dump(Vec<Vec<f32>>);
impl ModuleVisitor for Dump {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        self.0
            .push(p.val().into_data().try_to_vec::<f32>().expect("f32"));
    }
}
fn weights(m: &Policy) -> Vec<Vec<f32>> {
    let mut d = Dump(Vec::new());
    m.visit(&mut d);
    d.0
}

fn tmp(name: &str) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("fingereye-policy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

#[test]
fn masking_ignores_padding_targets() {
    let device = Device::flex();
    let c = common::tiny(
        common::groups(3, 2),
        EncoderKind::GroupEnc,
        DecoderKind::GroupDec,
    );
    let model = Policy::new(&c, 1, &device).expect("model");
    let mut samples = synthetic_samples(&c, 0, 8, 5);
    for s in samples.iter_mut() {
        s.mask = vec![true, true, false];
    }
    let loss_of = |s: &[Sample]| {
        let b = make_batch(&c, s, &device).expect("batch");
        let pred = model.forward(b.tokens.clone()).expect("fwd");
        scalar(&masked_l1(pred, &b)).expect("scalar")
    };
    let base = loss_of(&samples);
    let mut changed = samples.clone();
    for s in changed.iter_mut() {
        let da = c.model.action_dim;
        for v in &mut s.actions[2 * da..] {
            *v += 100.0;
        }
    }
    assert_eq!(
        base,
        loss_of(&changed),
        "padding targets must not change the loss"
    );
    // And the loss is the mean over in-episode steps only.
    let b = make_batch(&c, &samples, &device).expect("batch");
    let pred = model
        .forward(b.tokens)
        .expect("fwd")
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32");
    let (t, da) = (c.model.horizon, c.model.action_dim);
    let mut sum = 0.0f64;
    let mut n = 0;
    for (i, s) in samples.iter().enumerate() {
        for k in 0..2 {
            for j in 0..da {
                let idx = (i * t + k) * da + j;
                sum += (pred[idx] - s.actions[k * da + j]).abs() as f64;
                n += 1;
            }
        }
    }
    assert!(((sum / n as f64) as f32 - base).abs() < 1e-5);
    // Changing an in-episode target does change it.
    let mut inside = samples.clone();
    inside[0].actions[0] += 1.0;
    assert_ne!(base, loss_of(&inside));
}

#[test]
fn schedules() {
    let t = PolicyConfig::paper().train;
    assert!((learning_rate(&t, 0) - 1e-4 / 500.0).abs() < 1e-12);
    assert!((learning_rate(&t, 499) - 1e-4).abs() < 1e-12);
    assert!(learning_rate(&t, t.steps) < 1e-12);
    assert_eq!(ema_decay(&t, 0), 0.0);
    assert!((ema_decay(&t, 9) - (1.0 - 10f64.powf(-0.75))).abs() < 1e-12);
    assert_eq!(ema_decay(&t, 10_000_000), 0.9999);
}

#[test]
fn checkpoint_round_trip_is_bit_exact() {
    let device = Device::flex();
    let c = common::tiny(
        common::groups(3, 2),
        EncoderKind::GroupEnc,
        DecoderKind::GroupDec,
    );
    let data = synthetic_samples(&c, 0, 32, 1);
    let mut tr = Trainer::new(&c, &device).expect("trainer");
    tr.run_until(3, &data, None, None, &mut |_| {})
        .expect("train");
    let dir = tmp("roundtrip");
    let meta = CheckpointMeta {
        step: tr.step(),
        config: c.clone(),
        normalizers: None,
        backbone_sha256: Default::default(),
        element_names: Default::default(),
        history: tr.history().to_vec(),
        num_params: c.param_count(),
    };
    tr.save_to(&dir, &meta).expect("save");
    let (loaded, meta2) = load_eval_model(&dir, &device).expect("load");
    assert_eq!(meta, meta2);
    let b = make_batch(&c, &data[..5], &device).expect("batch");
    let a = tr
        .eval_model()
        .forward(b.tokens.clone())
        .expect("a")
        .into_data()
        .try_to_vec::<f32>();
    let l = loaded
        .forward(b.tokens)
        .expect("b")
        .into_data()
        .try_to_vec::<f32>();
    assert_eq!(a.expect("a"), l.expect("b"));
    // The runtime reproduces it too, and executes T_a of every T_p.
    let mut rt = PolicyRuntime::load(&dir, &device).expect("runtime");
    let mut obs = std::collections::BTreeMap::new();
    let mut tok = 0;
    for g in &c.groups {
        match g.kind {
            GroupKind::Camera => {
                for i in 0..g.members.len() {
                    obs.insert(g.member_key(i).expect("key"), data[0].tokens[tok].clone());
                    tok += 1;
                }
            }
            GroupKind::Vector => {
                let mut flat = Vec::new();
                for _ in 0..g.num_tokens() {
                    flat.extend(data[0].tokens[tok].clone());
                    tok += 1;
                }
                let mut off = 0;
                for (i, &d) in g.dims.iter().enumerate() {
                    obs.insert(g.member_key(i).expect("key"), flat[off..off + d].to_vec());
                    off += d;
                }
            }
            other => panic!("the test's configuration has no {other:?} group"),
        }
    }
    let chunk = rt.predict(&obs).expect("predict");
    assert_eq!(chunk.len(), c.model.horizon);
    let single = make_batch(&c, &data[..1], &device).expect("one");
    let expect = loaded
        .forward(single.tokens)
        .expect("fwd")
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32");
    assert_eq!(chunk.concat(), expect);
    rt.reset();
    let a0 = rt.act(&obs).expect("act");
    let _a1 = rt.act(&obs).expect("act");
    let _a2 = rt.act(&obs).expect("act"); // T_a = 2: this one re-plans
    assert_eq!(a0, chunk[0]);
    assert_eq!(rt.latency().count, 3);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resume_equals_uninterrupted() {
    let device = Device::flex();
    let c = common::tiny(
        common::groups(3, 2),
        EncoderKind::FlatEnc,
        DecoderKind::GroupDec,
    );
    let data = synthetic_samples(&c, 0, 20, 2);
    let val = synthetic_samples(&c, 0, 6, 9);
    // Straight through.
    let mut straight = Trainer::new(&c, &device).expect("trainer");
    straight
        .run(&data, Some(&val), None, &mut |_| {})
        .expect("train");
    // Half, checkpoint (as the run loop does), "kill", reload, the rest.
    let run = tmp("resume");
    let plan = CheckpointPlan {
        run_dir: run.clone(),
        normalizers: None,
        backbone_sha256: Default::default(),
        element_names: Default::default(),
    };
    let mut first = Trainer::new(&c, &device).expect("trainer");
    first
        .run_until(
            c.train.steps / 2,
            &data,
            Some(&val),
            Some(&plan),
            &mut |_| {},
        )
        .expect("half");
    drop(first);
    let (mut second, meta) = Trainer::load(&run, &device).expect("resume");
    assert_eq!(meta.step, c.train.steps / 2);
    second
        .run(&data, Some(&val), Some(&plan), &mut |_| {})
        .expect("rest");
    assert_eq!(second.step(), straight.step());
    assert_eq!(
        weights(straight.model()),
        weights(second.model()),
        "weights"
    );
    assert_eq!(
        weights(&straight.eval_model()),
        weights(&second.eval_model()),
        "EMA"
    );
    assert_eq!(straight.history(), second.history(), "loss history");
    assert!(run
        .join("checkpoints")
        .join(format!("step_{:08}", c.train.steps))
        .exists());
    let _ = std::fs::remove_dir_all(&run);
}

/// The action depends only on fingertip camera 0: GEnc+GDec learns it, a proprio-only model cannot.
#[test]
fn learns_from_the_fingertip_token_and_proprio_alone_cannot() {
    let device = Device::flex();
    let mut c = common::tiny(
        common::groups(3, 2),
        EncoderKind::GroupEnc,
        DecoderKind::GroupDec,
    );
    c.model.d_model = 32;
    c.model.n_heads = 4;
    c.model.enc_ffn_dim = 64;
    c.model.dec_ffn_dim = 64;
    c.model.camera_hidden = 32;
    c.model.vector_hidden = 32;
    c.model.head_hidden = 32;
    c.train.batch_size = 32;
    c.train.steps = 400;
    c.train.warmup_steps = 20;
    c.train.lr = 3e-3;
    c.train.eval_every = 400;
    let train = synthetic_samples(&c, 0, 512, 11);
    let val = synthetic_samples(&c, 0, 128, 12);
    let mut tr = Trainer::new(&c, &device).expect("trainer");
    tr.run(&train, Some(&val), None, &mut |_| {})
        .expect("train");
    let full = tr.validation_loss(&val).expect("val");

    // The same data seen through proprio only (token 3 of the full layout).
    let mut p = c.clone();
    p.groups.retain(|g| g.name == "proprio");
    let proprio_only = |s: &[Sample]| -> Vec<Sample> {
        s.iter()
            .map(|x| Sample {
                tokens: vec![x.tokens[3].clone()],
                actions: x.actions.clone(),
                mask: x.mask.clone(),
            })
            .collect()
    };
    let (ptrain, pval) = (proprio_only(&train), proprio_only(&val));
    let mut tp = Trainer::new(&p, &device).expect("trainer");
    tp.run(&ptrain, Some(&pval), None, &mut |_| {})
        .expect("train");
    let blind = tp.validation_loss(&pval).expect("val");
    // The best any model without the fingertip token can do: the per-component median (L1-optimal constant).
    let (t, da) = (c.model.horizon, c.model.action_dim);
    let (mut sum, mut n) = (0.0f64, 0usize);
    for k in 0..t * da {
        let mut col: Vec<f32> = val
            .iter()
            .filter(|s| s.mask[k / da])
            .map(|s| s.actions[k])
            .collect();
        col.sort_by(f32::total_cmp);
        let med = col[col.len() / 2];
        sum += col.iter().map(|&x| (x - med).abs() as f64).sum::<f64>();
        n += col.len();
    }
    let constant = (sum / n as f64) as f32;
    println!(
        "validation L1: GEnc+GDec {full:.4}, proprio only {blind:.4}, best constant {constant:.4}"
    );
    assert!(
        full < 0.2 * constant,
        "GEnc+GDec should reach near-zero validation loss, got {full} (constant predictor {constant})"
    );
    assert!(
        blind > 0.9 * constant,
        "proprio alone should do no better than a constant, got {blind} (constant {constant})"
    );
    assert!(blind > 4.0 * full);
}

/// A GPU backend trains the same model as the CPU: a small GEnc+GDec policy from the same host-seeded
/// weights and batches, for 200 steps. The two agree to f32 rounding at first and separate as training
/// amplifies the different summation orders (wgpu on lavapipe against flex: 3e-8 at step 2, 4e-6 at
/// step 10, 2e-4 at step 50, 2e-3 from step 100 on), so each of the first 20 steps' losses must be
/// within 2e-5 of the CPU's, and the 200th within 2 % of it. Built only with a GPU backend
/// (`--features wgpu` or `cuda`; `scripts/gpu-parity.sh`); Mesa's lavapipe is a Vulkan device, so the
/// wgpu path runs on a CPU-only machine too.
#[cfg(any(feature = "wgpu", feature = "cuda"))]
#[test]
fn a_gpu_backend_trains_like_the_cpu_for_200_steps() {
    let mut c = common::tiny(
        common::groups(3, 2),
        EncoderKind::GroupEnc,
        DecoderKind::GroupDec,
    );
    c.train.steps = 200;
    c.train.warmup_steps = 20;
    c.train.checkpoint_every = 1000;
    c.train.eval_every = 1000;
    let data = synthetic_samples(&c, 0, 64, 5);
    let losses = |device: &Device| -> Vec<f32> {
        let mut t = Trainer::new(&c, device).expect("trainer");
        t.run(&data, None, None, &mut |_| {}).expect("train");
        t.history().iter().map(|p| p.train).collect()
    };
    let cpu = losses(&Device::flex());
    let name = if cfg!(feature = "cuda") {
        "cuda"
    } else {
        "wgpu"
    };
    let device =
        fingereye_policy::device::by_name(name).expect("the GPU backend this test was built with");
    let gpu = losses(&device);
    assert_eq!(cpu.len(), 200);
    assert_eq!(gpu.len(), cpu.len());
    let early = (0..20)
        .map(|i| (i, (cpu[i] - gpu[i]).abs()))
        .fold((0, 0.0f32), |w, x| if x.1 > w.1 { x } else { w });
    for step in [1usize, 2, 5, 10, 20, 50, 100, 150, 200] {
        println!(
            "step {step}: CPU {} {name} {} difference {:.2e}",
            cpu[step - 1],
            gpu[step - 1],
            (cpu[step - 1] - gpu[step - 1]).abs()
        );
    }
    // Training moved (0.37 → 0.30 here): the check compares a descent, not 200 copies of one loss.
    assert!(
        cpu[199] < 0.9 * cpu[0],
        "CPU loss {} → {}",
        cpu[0],
        cpu[199]
    );
    assert!(
        early.1 <= 2e-5,
        "{name}: step {} loss {} vs CPU {} (difference {:.2e})",
        early.0 + 1,
        gpu[early.0],
        cpu[early.0],
        early.1
    );
    let last = (cpu[199] - gpu[199]).abs() / cpu[199];
    assert!(
        last <= 0.02,
        "{name}: loss after 200 steps {} vs CPU {} ({:.2} %)",
        gpu[199],
        cpu[199],
        100.0 * last
    );
}
