//! Tiny configurations shared by the integration tests.
#![allow(dead_code)]

use fingereye_policy::config::{
    DecoderKind, EncoderKind, GroupConfig, GroupKind, ModelConfig, NormPlacement, PolicyConfig,
    TrainConfig,
};

/// `n_groups` groups: fingertip cameras (`views` of them), then a wrist camera, proprio (4-D), a per-member
/// plate group (two 6-D members), then extra 3-D vector groups.
pub fn groups(n_groups: usize, views: usize) -> Vec<GroupConfig> {
    let mut g = vec![GroupConfig {
        name: "fe".into(),
        kind: GroupKind::Camera,
        members: (0..views).map(|i| format!("fe{i}")).collect(),
        dims: vec![],
        per_member: false,
    }];
    for k in 1..n_groups {
        g.push(match k {
            1 => GroupConfig {
                name: "wrist".into(),
                kind: GroupKind::Camera,
                members: vec!["wrist".into()],
                dims: vec![],
                per_member: false,
            },
            2 => GroupConfig {
                name: "proprio".into(),
                kind: GroupKind::Vector,
                members: vec!["obs/qpos".into()],
                dims: vec![4],
                per_member: false,
            },
            3 => GroupConfig {
                name: "plate".into(),
                kind: GroupKind::Vector,
                members: vec!["obs/plate0".into(), "obs/plate1".into()],
                dims: vec![6, 6],
                per_member: true,
            },
            _ => GroupConfig {
                name: format!("extra{k}"),
                kind: GroupKind::Vector,
                members: vec![format!("obs/extra{k}")],
                dims: vec![3],
                per_member: false,
            },
        });
    }
    g
}

/// A tiny model over `groups`.
pub fn tiny(groups: Vec<GroupConfig>, enc: EncoderKind, dec: DecoderKind) -> PolicyConfig {
    PolicyConfig {
        match_params: None,
        modality: None,
        groups,
        action_key: "action".into(),
        model: ModelConfig {
            summary_dim: 8,
            d_model: 16,
            n_heads: 2,
            enc_ffn_dim: 24,
            dec_ffn_dim: 24,
            enc_layers: 1,
            dec_layers: 2,
            horizon: 3,
            n_action_steps: 2,
            action_dim: 2,
            camera_hidden: 12,
            vector_hidden: 12,
            head_hidden: 8,
            tokenizer_layer_norm: true,
            norm: NormPlacement::Post,
            encoder: enc,
            decoder: dec,
        },
        train: TrainConfig {
            batch_size: 8,
            steps: 6,
            warmup_steps: 2,
            checkpoint_every: 3,
            eval_every: 3,
            lr: 1e-3,
            ..TrainConfig::paper(6)
        },
    }
}

/// Every encoder × decoder pair.
pub fn variants() -> Vec<(EncoderKind, DecoderKind)> {
    let mut v = Vec::new();
    for e in [
        EncoderKind::NoEnc,
        EncoderKind::FlatEnc,
        EncoderKind::GroupEnc,
    ] {
        for d in [DecoderKind::FlatDec, DecoderKind::GroupDec] {
            v.push((e, d));
        }
    }
    v
}
