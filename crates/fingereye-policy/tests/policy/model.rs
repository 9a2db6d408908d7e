//! Shapes and behaviour of every encoder × decoder variant; GroupDec(one group) = FlatDec; parameter counts.

use crate::common;

use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Device, Tensor, TensorData};
use fingereye_policy::config::{DecoderKind, EncoderKind, NormPlacement, PolicyConfig};
use fingereye_policy::data::{make_batch, synthetic_samples};
use fingereye_policy::Policy;

fn outputs(model: &Policy, config: &PolicyConfig, n: usize) -> Vec<f32> {
    let device = Device::flex();
    let samples = synthetic_samples(config, 0, n, 3);
    let batch = make_batch(config, &samples, &device).expect("batch");
    let out = model.forward(batch.tokens).expect("forward");
    let [b, t, d] = out.dims();
    assert_eq!(
        [b, t, d],
        [n, config.model.horizon, config.model.action_dim]
    );
    out.into_data().try_to_vec::<f32>().expect("f32")
}

#[test]
fn every_variant_for_1_to_7_groups_and_1_to_8_views() {
    let device = Device::flex();
    for (enc, dec) in common::variants() {
        for n_groups in 1..=7 {
            for views in 1..=8 {
                for norm in [NormPlacement::Post, NormPlacement::Pre] {
                    if norm == NormPlacement::Pre && views != 3 {
                        continue; // pre-norm once per group count is enough
                    }
                    let mut c = common::tiny(common::groups(n_groups, views), enc, dec);
                    c.model.norm = norm;
                    let model = Policy::new(&c, 1, &device).expect("model");
                    assert_eq!(
                        model.num_params(),
                        c.param_count(),
                        "{} with {n_groups} groups, {views} views: analytic parameter count",
                        c.model.variant_name()
                    );
                    let y = outputs(&model, &c, 2);
                    assert!(
                        y.iter().all(|v| v.is_finite()),
                        "{enc:?}/{dec:?}/{n_groups}/{views}"
                    );
                }
            }
        }
    }
}

#[test]
fn wrong_inputs_are_rejected_with_the_token_named() {
    let device = Device::flex();
    let c = common::tiny(
        common::groups(3, 2),
        EncoderKind::GroupEnc,
        DecoderKind::GroupDec,
    );
    let model = Policy::new(&c, 1, &device).expect("model");
    let x = |d: usize| Tensor::<2>::from_data(TensorData::new(vec![0.0f32; d], [1, d]), &device);
    let err = model
        .forward(vec![x(8), x(8), x(8), x(5)])
        .expect_err("proprio has width 4");
    assert!(err.to_string().contains("token 3"), "{err}");
    assert!(model.forward(vec![x(8)]).is_err());
}

#[test]
fn group_dec_with_one_group_equals_flat_dec() {
    let device = Device::flex();
    for enc in [
        EncoderKind::NoEnc,
        EncoderKind::FlatEnc,
        EncoderKind::GroupEnc,
    ] {
        let flat_c = common::tiny(common::groups(1, 3), enc, DecoderKind::FlatDec);
        let group_c = common::tiny(common::groups(1, 3), enc, DecoderKind::GroupDec);
        let flat = Policy::new(&flat_c, 7, &device).expect("flat");
        let mut group = Policy::new(&group_c, 99, &device).expect("group");
        let mut store = SafetensorsStore::from_bytes(None);
        flat.save_into(&mut store).expect("save");
        let bytes = store.get_bytes().expect("bytes");
        let mut store = SafetensorsStore::from_bytes(Some(bytes));
        let r = group.load_from(&mut store).expect("load");
        assert!(r.missing.is_empty() && r.errors.is_empty(), "{r:?}");
        let a = outputs(&flat, &flat_c, 4);
        let b = outputs(&group, &group_c, 4);
        assert_eq!(
            a, b,
            "{enc:?}: GroupDec with one group must equal FlatDec bit for bit"
        );
    }
}

#[test]
fn group_dec_differs_from_flat_dec_with_several_groups() {
    let device = Device::flex();
    let fc = common::tiny(
        common::groups(3, 2),
        EncoderKind::NoEnc,
        DecoderKind::FlatDec,
    );
    let gc = common::tiny(
        common::groups(3, 2),
        EncoderKind::NoEnc,
        DecoderKind::GroupDec,
    );
    assert!(gc.param_count() > fc.param_count());
    let f = Policy::new(&fc, 7, &device).expect("flat");
    let g = Policy::new(&gc, 7, &device).expect("group");
    assert_ne!(outputs(&f, &fc, 2), outputs(&g, &gc, 2));
}

#[test]
fn paper_size_parameter_counts() {
    let mut gdec_radio = 0;
    for (d, label) in [
        (1280usize, "EfficientNet-Lite0 D=1280"),
        (2304, "RADIO D=2304"),
    ] {
        println!("{label}:");
        for (enc, dec) in common::variants() {
            let mut c = PolicyConfig::paper();
            c.model.summary_dim = d;
            c.model.encoder = enc;
            c.model.decoder = dec;
            let n = c.param_count();
            println!("  {:<10} {:>11} parameters", c.model.variant_name(), n);
            if d == 2304 && enc == EncoderKind::GroupEnc && dec == DecoderKind::GroupDec {
                gdec_radio = n;
            }
        }
    }
    // The authors' GEnc+GDec with RADIO inputs: ≈ 52.7 M (reference-impl.md §5.5).
    let rel = (gdec_radio as f64 - 52.7e6).abs() / 52.7e6;
    assert!(rel < 0.002, "GEnc+GDec (RADIO) has {gdec_radio} parameters");
    // One real build at paper size agrees with the analytic count.
    let c = PolicyConfig::paper();
    let model = Policy::new(&c, 0, &Device::flex()).expect("paper model");
    assert_eq!(model.num_params(), c.param_count());
    println!(
        "GEnc+GDec (D=1280) built: {} parameters",
        model.num_params()
    );
}

#[test]
fn match_params_reaches_two_percent_of_the_reference() {
    // Every variant, matched to GEnc+GDec at paper size, for both backbones' summary widths, through the
    // configuration's `match_params` field as `fingereye train --match-params` sets it.
    for d in [1280usize, 2304] {
        let mut reference = PolicyConfig::paper();
        reference.model.summary_dim = d;
        let target = reference.param_count() as f64;
        for (enc, dec) in common::variants() {
            let mut c = reference.clone();
            c.model.encoder = enc;
            c.model.decoder = dec;
            let unmatched = c.param_count() as f64;
            c.match_params = Some("GEnc+GDec".into());
            c.validate().expect("valid");
            let m = c.resolve_match_params().expect("matchable");
            assert_eq!(m.match_params, None);
            assert_eq!((m.model.encoder, m.model.decoder), (enc, dec));
            assert_eq!(m.model.enc_ffn_dim, m.model.dec_ffn_dim);
            let rel = (m.param_count() as f64 - target).abs() / target;
            println!(
                "D={d} {:<10} {:>11} parameters unmatched ({:+6.1} %), FFN {:>5}: {:>11} ({:+.3} %)",
                m.model.variant_name(),
                unmatched,
                100.0 * (unmatched - target) / target,
                m.model.dec_ffn_dim,
                m.param_count(),
                100.0 * rel
            );
            assert!(rel <= fingereye_policy::config::MATCH_TOLERANCE, "{rel}");
            if (enc, dec) == (EncoderKind::GroupEnc, DecoderKind::GroupDec) {
                // Matching the reference to itself keeps its widths.
                assert_eq!(m.model.dec_ffn_dim, 2048);
            }
        }
    }
    // The smallest variant grows its FFN to match; the TOML field parses and a wrong name is refused.
    let mut c = PolicyConfig::paper();
    c.model.encoder = EncoderKind::NoEnc;
    c.model.decoder = DecoderKind::FlatDec;
    c.match_params = Some("GEnc+GDec".into());
    let back = PolicyConfig::from_toml(&c.to_toml().expect("toml")).expect("parse");
    assert_eq!(back.match_params.as_deref(), Some("GEnc+GDec"));
    let m = back.resolve_match_params().expect("match");
    assert!(m.model.dec_ffn_dim > 2048);
    // The analytic count is the built model's.
    let model = Policy::new(&m, 0, &Device::flex()).expect("matched model");
    assert_eq!(model.num_params(), m.param_count());
    c.match_params = Some("GEnc+XDec".into());
    let e = c.validate().expect_err("bad name").to_string();
    assert!(e.contains("match_params") && e.contains("GEnc+XDec"), "{e}");
}

#[test]
fn config_validation_names_the_problem() {
    let mut c = PolicyConfig::quick();
    c.groups[2].dims = vec![];
    let e = c.validate().expect_err("dims missing").to_string();
    assert!(e.contains("\"proprio\"") && e.contains("obs/qpos"), "{e}");
    let mut c = PolicyConfig::quick();
    c.model.n_heads = 5;
    assert!(c
        .validate()
        .expect_err("heads")
        .to_string()
        .contains("n_heads"));
    let mut c = PolicyConfig::quick();
    c.groups[1].name = "fe".into();
    assert!(c.validate().expect_err("dup").to_string().contains("twice"));
    let mut c = PolicyConfig::quick();
    c.model.n_action_steps = 17;
    assert!(c.validate().expect_err("T_a").to_string().contains("T_a"));
    // TOML round trip of both presets.
    for p in ["paper", "quick"] {
        let c = PolicyConfig::preset(p).expect("preset");
        let back = PolicyConfig::from_toml(&c.to_toml().expect("toml")).expect("parse");
        assert_eq!(c, back);
    }
    assert!(PolicyConfig::from_toml("groups = []").is_err());
}
