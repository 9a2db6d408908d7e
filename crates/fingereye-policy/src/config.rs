//! The policy configuration (TOML): observation groups, model sizes, fusion variant and training settings,
//! with validation, the `paper` and `quick` presets, an analytic parameter count and size matching.

use serde::{Deserialize, Serialize};

use crate::error::{PolicyError, Result};

/// How a modality group's members become tokens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GroupKind {
    /// Each member is a camera: its cached summary (`obs/<camera>/summary`, `summary_dim` floats) is projected
    /// by its own MLP and gets a learnable camera-identity embedding; one token per camera.
    Camera,
    /// Members are vector arrays (proprioception, plate deformation ΔL, ...): concatenated (flattened) and
    /// projected by the group's MLP into one token, or one token per member with `per_member = true`.
    Vector,
    /// Each member is a FingerEye module whose W+T tactile map went through the frozen backbone
    /// (`obs/<module>/tactile_summary`, `summary_dim` floats); one token per module, projected like a camera.
    Tactile,
    /// Each member is a FingerEye module whose sensed plate pose ΔL (`obs/<module>/delta_l`, 6 values,
    /// normalised) and its validity (`obs/<module>/delta_l_valid`) make one token of [`PLATE_TOKEN_DIM`]
    /// inputs: the six components (zero when the reading is invalid or not finite) and the validity flag,
    /// so an invalid reading never reaches the network as NaN.
    Plate,
}

/// Inputs of one plate-pose token: ΔL's six components and the validity flag.
pub const PLATE_TOKEN_DIM: usize = 7;

/// One observation group U^m: a name (used by the diagnostics: e.g. `fe`, `wrist`, `proprio`) and its members.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupConfig {
    /// Group name, unique.
    pub name: String,
    /// Camera or vector group.
    pub kind: GroupKind,
    /// Camera names (camera groups) or array keys (vector groups), in token order.
    pub members: Vec<String>,
    /// Elements per frame of each member (vector groups only; same order as `members`).
    #[serde(default)]
    pub dims: Vec<usize>,
    /// Vector groups: one token per member (each with its own MLP) instead of one token for all.
    #[serde(default)]
    pub per_member: bool,
}

impl GroupConfig {
    /// Number of tokens this group contributes.
    pub fn num_tokens(&self) -> usize {
        match self.kind {
            GroupKind::Camera | GroupKind::Tactile | GroupKind::Plate => self.members.len(),
            GroupKind::Vector if self.per_member => self.members.len(),
            GroupKind::Vector => 1,
        }
    }

    /// Input width of each token's projection MLP.
    pub fn token_input_dims(&self, summary_dim: usize) -> Vec<usize> {
        match self.kind {
            GroupKind::Camera | GroupKind::Tactile => vec![summary_dim; self.members.len()],
            GroupKind::Plate => vec![PLATE_TOKEN_DIM; self.members.len()],
            GroupKind::Vector if self.per_member => self.dims.clone(),
            GroupKind::Vector => vec![self.dims.iter().sum()],
        }
    }

    /// The main dataset key of member `i`: `obs/<camera>/summary` for cameras,
    /// `obs/<module>/tactile_summary` for tactile members, `obs/<module>/delta_l` for plate members, the key
    /// itself for vectors.
    pub fn member_key(&self, i: usize) -> Option<String> {
        let m = self.members.get(i)?;
        Some(match self.kind {
            GroupKind::Camera => summary_key(m),
            GroupKind::Tactile => fingereye_data::keys::tactile_summary(m),
            GroupKind::Plate => fingereye_data::keys::delta_l(m),
            GroupKind::Vector => m.clone(),
        })
    }

    /// Every dataset key member `i` reads: [`GroupConfig::member_key`], and for a plate member its
    /// validity `obs/<module>/delta_l_valid` after it.
    pub fn member_keys(&self, i: usize) -> Vec<String> {
        let Some(main) = self.member_key(i) else {
            return Vec::new();
        };
        match (self.kind, self.members.get(i)) {
            (GroupKind::Plate, Some(m)) => vec![main, fingereye_data::keys::delta_l_valid(m)],
            _ => vec![main],
        }
    }

    /// Keys whose values are min–max normalised before they reach the network: the vector members and
    /// the plate members' ΔL (not their validity flags, not the summaries).
    pub fn normalized_keys(&self) -> Vec<String> {
        match self.kind {
            GroupKind::Vector => self.members.clone(),
            GroupKind::Plate => (0..self.members.len())
                .filter_map(|i| self.member_key(i))
                .collect(),
            GroupKind::Camera | GroupKind::Tactile => Vec::new(),
        }
    }

    /// Whether the group's tokens are backbone summaries (projected with `camera_hidden`).
    pub fn is_summary(&self) -> bool {
        matches!(self.kind, GroupKind::Camera | GroupKind::Tactile)
    }
}

/// Dataset key of a camera's cached backbone summaries.
pub fn summary_key(camera: &str) -> String {
    fingereye_data::keys::summary(camera)
}

/// Encoder interface (PD1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum EncoderKind {
    /// Identity: tokens go straight to the decoder.
    NoEnc,
    /// One Transformer encoder over all tokens.
    FlatEnc,
    /// One Transformer encoder per group with at least two tokens; identity for the others.
    GroupEnc,
}

/// Decoder interface (PD2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum DecoderKind {
    /// One cross-attention per layer over all context tokens.
    FlatDec,
    /// One cross-attention per group per layer; the mean of their residual updates is added.
    GroupDec,
}

/// Where the LayerNorms sit in the Transformer layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormPlacement {
    /// `x = LN(x + f(x))`, as the authors' code (`pre_norm = False`).
    Post,
    /// `x = x + f(LN(x))`.
    Pre,
}

/// Model sizes and variant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Camera summary width D (1280 for the EfficientNet-Lite0 backbone, 2304 for RADIO).
    pub summary_dim: usize,
    /// Token width d.
    pub d_model: usize,
    /// Attention heads (must divide `d_model`).
    pub n_heads: usize,
    /// Feed-forward width of the encoder layers.
    pub enc_ffn_dim: usize,
    /// Feed-forward width of the decoder layers.
    pub dec_ffn_dim: usize,
    /// Encoder layers (per encoder stack).
    pub enc_layers: usize,
    /// Decoder layers.
    pub dec_layers: usize,
    /// Prediction horizon T_p (number of action queries).
    pub horizon: usize,
    /// Executed actions per prediction T_a (receding horizon), 1..=T_p.
    pub n_action_steps: usize,
    /// Action width d_a.
    pub action_dim: usize,
    /// Hidden width of the camera projection MLPs (authors: 1024).
    pub camera_hidden: usize,
    /// Hidden width of the vector projection MLPs (authors: 512).
    pub vector_hidden: usize,
    /// Hidden width of the action head (authors: 256).
    pub head_hidden: usize,
    /// LayerNorm after the first layer of every tokenizer MLP (the authors' code has it).
    pub tokenizer_layer_norm: bool,
    /// Post-norm (default) or pre-norm Transformer layers.
    pub norm: NormPlacement,
    /// Encoder interface.
    pub encoder: EncoderKind,
    /// Decoder interface.
    pub decoder: DecoderKind,
}

/// Training settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Peak learning rate.
    pub lr: f64,
    /// AdamW β1.
    pub beta1: f64,
    /// AdamW β2.
    pub beta2: f64,
    /// AdamW ε.
    pub eps: f64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f64,
    /// Linear warm-up steps of the cosine schedule.
    pub warmup_steps: usize,
    /// Batch size (the last incomplete batch of an epoch is dropped, as the authors).
    pub batch_size: usize,
    /// Training steps (optimizer updates) in total.
    pub steps: usize,
    /// Write a checkpoint every this many steps (and always at the end).
    pub checkpoint_every: usize,
    /// Compute the validation loss every this many steps (when a validation split exists).
    pub eval_every: usize,
    /// Seed of the initial weights and of the batch order.
    pub seed: u64,
    /// EMA of the weights (decay 1 − (1+step)^−power, capped at `ema_max_decay`).
    pub ema: bool,
    /// EMA power.
    pub ema_power: f64,
    /// EMA maximum decay.
    pub ema_max_decay: f64,
    /// Fraction of episodes held out for validation.
    pub val_fraction: f64,
    /// Training length in epochs (passes over the training windows): when set, `steps` is derived from
    /// it when training starts (epochs × whole batches per epoch) and written back.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub epochs: Option<usize>,
    /// Seed of the train/validation split, kept apart from `seed` so that training seeds never change
    /// which episodes train (absent in older files: `seed` is used).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split_seed: Option<u64>,
}

/// The whole policy configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// Size matching: a variant name (e.g. `"GEnc+GDec"`) whose parameter count, with these same groups and
    /// sizes, this model should have within [`MATCH_TOLERANCE`]; resolved by
    /// [`PolicyConfig::resolve_match_params`], which adjusts the FFN widths and clears this field.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub match_params: Option<String>,
    /// The observation preset the groups were made from (a label for reports; the groups are what counts).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modality: Option<crate::presets::Modality>,
    /// Observation groups, in token order.
    pub groups: Vec<GroupConfig>,
    /// Dataset key of the actions.
    pub action_key: String,
    /// Model.
    pub model: ModelConfig,
    /// Training.
    pub train: TrainConfig,
}

impl ModelConfig {
    /// The paper's model: 4+4 layers, d 512, 16 heads, FFN 2048, post-norm, GEnc+GDec.
    pub fn paper(
        summary_dim: usize,
        horizon: usize,
        n_action_steps: usize,
        action_dim: usize,
    ) -> Self {
        Self {
            summary_dim,
            d_model: 512,
            n_heads: 16,
            enc_ffn_dim: 2048,
            dec_ffn_dim: 2048,
            enc_layers: 4,
            dec_layers: 4,
            horizon,
            n_action_steps,
            action_dim,
            camera_hidden: 1024,
            vector_hidden: 512,
            head_hidden: 256,
            tokenizer_layer_norm: true,
            norm: NormPlacement::Post,
            encoder: EncoderKind::GroupEnc,
            decoder: DecoderKind::GroupDec,
        }
    }

    /// A small model that trains on a 2-core CPU in minutes.
    pub fn quick(
        summary_dim: usize,
        horizon: usize,
        n_action_steps: usize,
        action_dim: usize,
    ) -> Self {
        Self {
            summary_dim,
            d_model: 64,
            n_heads: 4,
            enc_ffn_dim: 128,
            dec_ffn_dim: 128,
            enc_layers: 2,
            dec_layers: 2,
            horizon,
            n_action_steps,
            action_dim,
            camera_hidden: 128,
            vector_hidden: 64,
            head_hidden: 64,
            tokenizer_layer_norm: true,
            norm: NormPlacement::Post,
            encoder: EncoderKind::GroupEnc,
            decoder: DecoderKind::GroupDec,
        }
    }

    /// Short variant name, e.g. `GEnc+GDec`.
    pub fn variant_name(&self) -> String {
        let e = match self.encoder {
            EncoderKind::NoEnc => "NoEnc",
            EncoderKind::FlatEnc => "FEnc",
            EncoderKind::GroupEnc => "GEnc",
        };
        let d = match self.decoder {
            DecoderKind::FlatDec => "FDec",
            DecoderKind::GroupDec => "GDec",
        };
        format!("{e}+{d}")
    }
}

/// Relative tolerance of size matching (`match_params`): 2 %.
pub const MATCH_TOLERANCE: f64 = 0.02;

/// The six fusion variants, in the paper's order.
pub const VARIANTS: [(EncoderKind, DecoderKind); 6] = [
    (EncoderKind::NoEnc, DecoderKind::FlatDec),
    (EncoderKind::NoEnc, DecoderKind::GroupDec),
    (EncoderKind::FlatEnc, DecoderKind::FlatDec),
    (EncoderKind::FlatEnc, DecoderKind::GroupDec),
    (EncoderKind::GroupEnc, DecoderKind::FlatDec),
    (EncoderKind::GroupEnc, DecoderKind::GroupDec),
];

/// Parses a variant name such as `GEnc+GDec` (as [`ModelConfig::variant_name`] writes it; case-insensitive,
/// `FlatEnc`/`GroupEnc`/`FlatDec`/`GroupDec` accepted too).
pub fn parse_variant(name: &str) -> Result<(EncoderKind, DecoderKind)> {
    let bad = || {
        PolicyError::Config(format!(
            "unknown variant {name:?} (expected ENC+DEC with ENC one of NoEnc, FEnc, GEnc and DEC one of FDec, GDec)"
        ))
    };
    let (e, d) = name.split_once('+').ok_or_else(bad)?;
    let enc = match e.trim().to_ascii_lowercase().as_str() {
        "noenc" => EncoderKind::NoEnc,
        "fenc" | "flatenc" => EncoderKind::FlatEnc,
        "genc" | "groupenc" => EncoderKind::GroupEnc,
        _ => return Err(bad()),
    };
    let dec = match d.trim().to_ascii_lowercase().as_str() {
        "fdec" | "flatdec" => DecoderKind::FlatDec,
        "gdec" | "groupdec" => DecoderKind::GroupDec,
        _ => return Err(bad()),
    };
    Ok((enc, dec))
}

impl TrainConfig {
    /// Seed of the train/validation split (`split_seed`, or `seed` in files that predate it).
    pub fn split_seed(&self) -> u64 {
        self.split_seed.unwrap_or(self.seed)
    }

    /// Optimiser steps for `epochs` over `windows` training windows: whole batches per epoch (the last
    /// incomplete batch is dropped), at least one.
    pub fn steps_for_epochs(&self, epochs: usize, windows: usize) -> usize {
        (epochs * (windows / self.batch_size.max(1))).max(1)
    }

    /// The paper's training settings (the step count is task-specific: epochs × steps per epoch).
    pub fn paper(steps: usize) -> Self {
        Self {
            lr: 1e-4,
            beta1: 0.95,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 1e-6,
            warmup_steps: 500,
            batch_size: 256,
            steps,
            checkpoint_every: 5000,
            eval_every: 1000,
            seed: 42,
            ema: true,
            ema_power: 0.75,
            ema_max_decay: 0.9999,
            val_fraction: 0.1,
            epochs: None,
            split_seed: Some(0),
        }
    }

    /// Short CPU training: batch 32, 1,500 steps, warm-up 100, lr 1e-3.
    pub fn quick() -> Self {
        Self {
            lr: 1e-3,
            warmup_steps: 100,
            batch_size: 32,
            steps: 1500,
            checkpoint_every: 500,
            eval_every: 250,
            ..Self::paper(1500)
        }
    }
}

/// The groups of the paper's coin setting: 4 fingertip cameras, 1 wrist camera, 8-D proprioception.
pub fn paper_groups() -> Vec<GroupConfig> {
    vec![
        GroupConfig {
            name: "fe".into(),
            kind: GroupKind::Camera,
            members: (0..4).map(|i| format!("fe{i}")).collect(),
            dims: vec![],
            per_member: false,
        },
        GroupConfig {
            name: "wrist".into(),
            kind: GroupKind::Camera,
            members: vec!["wrist".into()],
            dims: vec![],
            per_member: false,
        },
        GroupConfig {
            name: "proprio".into(),
            kind: GroupKind::Vector,
            members: vec!["obs/qpos".into()],
            dims: vec![8],
            per_member: false,
        },
    ]
}

impl PolicyConfig {
    /// Preset `paper` (the coin setting: 4 FE + wrist + 8-D proprio, T_p/T_a 16/8, d_a 8, D 1280).
    pub fn paper() -> Self {
        Self {
            match_params: None,
            modality: Some(crate::presets::Modality::WFE),
            groups: paper_groups(),
            action_key: "action".into(),
            model: ModelConfig::paper(1280, 16, 8, 8),
            train: TrainConfig::paper(100_000),
        }
    }

    /// Preset `quick`: the same groups with the small model and short training.
    pub fn quick() -> Self {
        Self {
            match_params: None,
            modality: Some(crate::presets::Modality::WFE),
            groups: paper_groups(),
            action_key: "action".into(),
            model: ModelConfig::quick(1280, 16, 8, 8),
            train: TrainConfig::quick(),
        }
    }

    /// A preset by name (`paper` or `quick`).
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "quick" => Ok(Self::quick()),
            other => Err(PolicyError::Config(format!(
                "unknown preset {other:?} (expected \"paper\" or \"quick\")"
            ))),
        }
    }

    /// Parses and validates TOML. A file may start from a preset with a top-level `preset = "quick"`
    /// line only through [`PolicyConfig::preset`]; here every field is required.
    pub fn from_toml(text: &str) -> Result<Self> {
        let c: Self = toml::from_str(text).map_err(PolicyError::ConfigToml)?;
        c.validate()?;
        Ok(c)
    }

    /// Reads and validates a TOML file.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| PolicyError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text).map_err(|e| PolicyError::Context {
            what: format!("policy config {}", path.display()),
            source: Box::new(e),
        })
    }

    /// The configuration as TOML.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self).map_err(PolicyError::ConfigTomlWrite)
    }

    /// Total number of tokens.
    pub fn num_tokens(&self) -> usize {
        self.groups.iter().map(GroupConfig::num_tokens).sum()
    }

    /// Number of camera tokens (the size of the camera-identity table).
    pub fn num_cameras(&self) -> usize {
        self.groups
            .iter()
            .filter(|g| g.kind == GroupKind::Camera)
            .map(|g| g.members.len())
            .sum()
    }

    /// Every dataset key the policy reads as observation, in group order.
    pub fn obs_keys(&self) -> Vec<String> {
        self.groups
            .iter()
            .flat_map(|g| (0..g.members.len()).flat_map(move |i| g.member_keys(i)))
            .collect()
    }

    /// The keys whose values are min–max normalised (see [`GroupConfig::normalized_keys`]), in group order.
    pub fn normalized_keys(&self) -> Vec<String> {
        self.groups
            .iter()
            .flat_map(GroupConfig::normalized_keys)
            .collect()
    }

    /// Checks every constraint, naming the offending group, member or field.
    pub fn validate(&self) -> Result<()> {
        let err = |m: String| Err(PolicyError::Config(m));
        let m = &self.model;
        let t = &self.train;
        if self.groups.is_empty() {
            return err("no observation groups: at least one [[groups]] is required".into());
        }
        let mut names = std::collections::BTreeSet::new();
        let mut keys = std::collections::BTreeSet::new();
        for g in &self.groups {
            if g.name.is_empty() {
                return err("a group has an empty name".into());
            }
            if !names.insert(g.name.as_str()) {
                return err(format!("group name {:?} is used twice", g.name));
            }
            if g.members.is_empty() {
                return err(format!("group {:?} has no members", g.name));
            }
            for (i, mem) in g.members.iter().enumerate() {
                if mem.is_empty() {
                    return err(format!("group {:?}: member {i} has an empty name", g.name));
                }
                for k in g.member_keys(i) {
                    if !keys.insert(k.clone()) {
                        return err(format!(
                            "group {:?}: member {mem:?} (key {k:?}) appears in more than one place",
                            g.name
                        ));
                    }
                }
            }
            match g.kind {
                GroupKind::Camera | GroupKind::Tactile | GroupKind::Plate => {
                    let kind = match g.kind {
                        GroupKind::Camera => "camera",
                        GroupKind::Tactile => "tactile",
                        _ => "plate",
                    };
                    if !g.dims.is_empty() {
                        return err(format!(
                            "{kind} group {:?} must not set dims (its widths are fixed)",
                            g.name
                        ));
                    }
                    if g.per_member {
                        return err(format!(
                            "{kind} group {:?}: per_member is for vector groups (its members are always one token each)",
                            g.name
                        ));
                    }
                }
                GroupKind::Vector => {
                    if g.dims.len() != g.members.len() {
                        return err(format!(
                            "vector group {:?} has {} members {:?} but {} dims",
                            g.name,
                            g.members.len(),
                            g.members,
                            g.dims.len()
                        ));
                    }
                    if let Some(i) = g.dims.iter().position(|&d| d == 0) {
                        return err(format!(
                            "vector group {:?}: member {:?} has dim 0",
                            g.name, g.members[i]
                        ));
                    }
                }
            }
        }
        if self.action_key.is_empty() {
            return err("action_key is empty".into());
        }
        if let Some(v) = &self.match_params {
            parse_variant(v).map_err(|e| PolicyError::Config(format!("match_params: {e}")))?;
        }
        let positive = [
            ("model.summary_dim", m.summary_dim),
            ("model.d_model", m.d_model),
            ("model.n_heads", m.n_heads),
            ("model.enc_ffn_dim", m.enc_ffn_dim),
            ("model.dec_ffn_dim", m.dec_ffn_dim),
            ("model.dec_layers", m.dec_layers),
            ("model.horizon", m.horizon),
            ("model.n_action_steps", m.n_action_steps),
            ("model.action_dim", m.action_dim),
            ("model.camera_hidden", m.camera_hidden),
            ("model.vector_hidden", m.vector_hidden),
            ("model.head_hidden", m.head_hidden),
            ("train.batch_size", t.batch_size),
            ("train.checkpoint_every", t.checkpoint_every),
            ("train.eval_every", t.eval_every),
        ];
        for (name, v) in positive {
            if v == 0 {
                return err(format!("{name} must be at least 1"));
            }
        }
        if !m.d_model.is_multiple_of(m.n_heads) {
            return err(format!(
                "model.d_model {} is not divisible by model.n_heads {}",
                m.d_model, m.n_heads
            ));
        }
        if m.encoder != EncoderKind::NoEnc && m.enc_layers == 0 {
            return err(format!(
                "model.encoder {:?} needs model.enc_layers ≥ 1 (use NoEnc for none)",
                m.encoder
            ));
        }
        if m.n_action_steps > m.horizon {
            return err(format!(
                "model.n_action_steps (T_a = {}) exceeds model.horizon (T_p = {})",
                m.n_action_steps, m.horizon
            ));
        }
        if !(t.lr > 0.0 && t.lr.is_finite()) {
            return err(format!("train.lr {} must be positive", t.lr));
        }
        for (name, b) in [("train.beta1", t.beta1), ("train.beta2", t.beta2)] {
            if !(0.0..1.0).contains(&b) {
                return err(format!("{name} {b} is not in [0, 1)"));
            }
        }
        if !(t.eps > 0.0) {
            return err(format!("train.eps {} must be positive", t.eps));
        }
        if !(t.weight_decay >= 0.0) {
            return err(format!("train.weight_decay {} must be ≥ 0", t.weight_decay));
        }
        if !(t.ema_power > 0.0) || !(0.0..1.0).contains(&t.ema_max_decay) {
            return err(format!(
                "train.ema_power {} must be > 0 and train.ema_max_decay {} in [0, 1)",
                t.ema_power, t.ema_max_decay
            ));
        }
        if !(0.0..1.0).contains(&t.val_fraction) {
            return err(format!(
                "train.val_fraction {} is not in [0, 1)",
                t.val_fraction
            ));
        }
        Ok(())
    }

    /// Parameter count of the model this configuration builds, computed without building it.
    pub fn param_count(&self) -> usize {
        let m = &self.model;
        let d = m.d_model;
        let lin = |i: usize, o: usize| i * o + o;
        let ln = 2 * d;
        // Tokenizer MLPs: Linear(in→h) [LN(h)] GELU Linear(h→d).
        let mlp = |i: usize, h: usize| {
            lin(i, h) + if m.tokenizer_layer_norm { 2 * h } else { 0 } + lin(h, d)
        };
        let mut n = 0;
        for g in &self.groups {
            let h = if g.is_summary() {
                m.camera_hidden
            } else {
                m.vector_hidden
            };
            for i in g.token_input_dims(m.summary_dim) {
                n += mlp(i, h);
            }
        }
        n += self.num_cameras() * d; // camera-identity embeddings
        let attn = 4 * lin(d, d);
        let enc_layer = attn + lin(d, m.enc_ffn_dim) + lin(m.enc_ffn_dim, d) + 2 * ln;
        let enc_stack =
            m.enc_layers * enc_layer + if m.norm == NormPlacement::Pre { ln } else { 0 };
        n += match m.encoder {
            EncoderKind::NoEnc => 0,
            EncoderKind::FlatEnc => enc_stack,
            EncoderKind::GroupEnc => {
                self.groups.iter().filter(|g| g.num_tokens() >= 2).count() * enc_stack
            }
        };
        let n_cross = match m.decoder {
            DecoderKind::FlatDec => 1,
            DecoderKind::GroupDec => self.groups.len(),
        };
        let dec_layer =
            attn * (1 + n_cross) + lin(d, m.dec_ffn_dim) + lin(m.dec_ffn_dim, d) + 3 * ln;
        n += m.horizon * d; // action queries
        n += m.dec_layers * dec_layer + ln; // + final LayerNorm
        n += lin(d, m.head_hidden) + lin(m.head_hidden, m.action_dim);
        n
    }

    /// Adjusts this variant's feed-forward widths (encoder and decoder FFN together, same width) so that its
    /// parameter count is within `tolerance` (e.g. 0.02) of `reference`'s; returns the new configuration.
    pub fn match_params(&self, reference: &PolicyConfig, tolerance: f64) -> Result<PolicyConfig> {
        let target = reference.param_count() as f64;
        let with_ffn = |f: usize| {
            let mut c = self.clone();
            c.model.enc_ffn_dim = f;
            c.model.dec_ffn_dim = f;
            c
        };
        let count = |f: usize| with_ffn(f).param_count() as f64;
        let (mut lo, mut hi) = (1usize, 1usize << 20);
        if count(lo) > target * (1.0 + tolerance) {
            return Err(PolicyError::Config(format!(
                "{} cannot be shrunk to {} parameters by its FFN width alone (it has {} with FFN 1)",
                self.model.variant_name(),
                target,
                count(lo)
            )));
        }
        if count(hi) < target * (1.0 - tolerance) {
            return Err(PolicyError::Config(format!(
                "{} cannot reach {} parameters by its FFN width",
                self.model.variant_name(),
                target
            )));
        }
        // Smallest width whose count reaches the target, then the closer of it and the one below.
        while lo < hi {
            let mid = (lo + hi) / 2;
            if count(mid) < target {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        let best = if lo > 1 && (count(lo - 1) - target).abs() < (count(lo) - target).abs() {
            lo - 1
        } else {
            lo
        };
        let c = with_ffn(best);
        let rel = (c.param_count() as f64 - target).abs() / target;
        if rel > tolerance {
            return Err(PolicyError::Config(format!(
                "{}: closest FFN width {best} gives {} parameters, {:.2} % from {}",
                self.model.variant_name(),
                c.param_count(),
                rel * 100.0,
                target
            )));
        }
        Ok(c)
    }

    /// The reference of `match_params`: this configuration (groups, sizes, FFN widths as written) with the named
    /// variant's encoder and decoder; None when no matching is asked for.
    pub fn match_reference(&self) -> Result<Option<PolicyConfig>> {
        let Some(name) = &self.match_params else {
            return Ok(None);
        };
        let (encoder, decoder) = parse_variant(name)?;
        let mut r = self.clone();
        r.match_params = None;
        r.model.encoder = encoder;
        r.model.decoder = decoder;
        Ok(Some(r))
    }

    /// The configuration to build: with `match_params` set, the FFN widths adjusted to within
    /// [`MATCH_TOLERANCE`] of the reference's parameter count (see [`PolicyConfig::match_reference`]) and the
    /// field cleared; otherwise this configuration unchanged.
    pub fn resolve_match_params(&self) -> Result<PolicyConfig> {
        match self.match_reference()? {
            None => Ok(self.clone()),
            Some(reference) => {
                let mut plain = self.clone();
                plain.match_params = None;
                plain.match_params(&reference, MATCH_TOLERANCE)
            }
        }
    }
}
