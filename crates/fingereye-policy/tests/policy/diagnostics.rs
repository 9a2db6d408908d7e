//! Attention diagnostics: group masses and win rates of flat decoders, update norms of group decoders.

use crate::common;

use burn::tensor::Device;
use fingereye_policy::config::{DecoderKind, EncoderKind};
use fingereye_policy::data::synthetic_samples;
use fingereye_policy::diagnostics::diagnose;
use fingereye_policy::Policy;

#[test]
fn flat_decoder_masses_and_win_rates_are_distributions() {
    let device = Device::flex();
    for enc in [EncoderKind::NoEnc, EncoderKind::FlatEnc] {
        let c = common::tiny(common::groups(3, 4), enc, DecoderKind::FlatDec);
        let model = Policy::new(&c, 2, &device).expect("model");
        let data = synthetic_samples(&c, 0, 20, 4);
        let d = diagnose(&model, &c, &data, 1000, &device).expect("diagnose");
        let f = d.flat.as_ref().expect("flat");
        assert_eq!(d.groups, vec!["fe", "wrist", "proprio"]);
        assert_eq!(d.samples, 20);
        assert!(
            (f.mass.iter().sum::<f64>() - 1.0).abs() < 1e-4,
            "{:?}",
            f.mass
        );
        assert!((f.win_rate.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        assert_eq!(f.uniform_mass, vec![4.0 / 6.0, 1.0 / 6.0, 1.0 / 6.0]);
        assert_eq!(d.proprio_win_rate, Some(f.win_rate[2]));
        assert!(d.group.is_none());
        let json = serde_json::to_string(&d).expect("json");
        assert!(json.contains("\"win_rate\""));
        println!("{}", d.table());
    }
}

#[test]
fn group_decoder_reports_update_norms() {
    let device = Device::flex();
    let c = common::tiny(
        common::groups(4, 2),
        EncoderKind::GroupEnc,
        DecoderKind::GroupDec,
    );
    let model = Policy::new(&c, 2, &device).expect("model");
    let data = synthetic_samples(&c, 0, 10, 4);
    let d = diagnose(&model, &c, &data, 7, &device).expect("diagnose");
    assert_eq!(d.samples, 7);
    let g = d.group.as_ref().expect("group");
    assert_eq!(g.update_norm.len(), 4);
    assert!(g.update_norm.iter().all(|&n| n > 0.0 && n.is_finite()));
    assert!((g.share.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    assert!(d.flat.is_none() && d.proprio_win_rate.is_none());
    println!("{}", d.table());
}
