//! A policy checkpoint as another machine, a crash or a hand edit may leave it: the bytes replace one of
//! `meta.json`, `config.toml`, `model.safetensors` or `ema.safetensors` of a tiny valid checkpoint, which is
//! then loaded for evaluation and for resuming; a checkpoint that loads must also run a forward pass.
//!
//! With `FINGEREYE_FUZZ_SEEDS=DIR` set, the template's files are written there as seeds first
//! (how `fuzz/seeds/checkpoint/` was made).
#![no_main]
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use fingereye_policy::burn::tensor::Device;
use fingereye_policy::data::{make_batch, synthetic_samples};
use fingereye_policy::train::{load_eval_model, CheckpointMeta, Trainer};
use fingereye_policy::PolicyConfig;
use libfuzzer_sys::fuzz_target;

const FILES: [&str; 4] = [
    "meta.json",
    "config.toml",
    "model.safetensors",
    "ema.safetensors",
];

/// A wrist camera and 4-D proprioception into a one-layer model of width 16.
const CONFIG: &str = r#"
action_key = "action"

[[groups]]
name = "wrist"
kind = "camera"
members = ["wrist"]
dims = []
per_member = false

[[groups]]
name = "proprio"
kind = "vector"
members = ["obs/joint_pos"]
dims = [4]
per_member = false

[model]
summary_dim = 8
d_model = 16
n_heads = 2
enc_ffn_dim = 24
dec_ffn_dim = 24
enc_layers = 1
dec_layers = 1
horizon = 3
n_action_steps = 2
action_dim = 2
camera_hidden = 12
vector_hidden = 12
head_hidden = 8
tokenizer_layer_norm = true
norm = "post"
encoder = "GroupEnc"
decoder = "GroupDec"

[train]
lr = 0.001
beta1 = 0.95
beta2 = 0.999
eps = 0.00000001
weight_decay = 0.000001
warmup_steps = 2
batch_size = 4
steps = 4
checkpoint_every = 2
eval_every = 2
seed = 1
ema = true
ema_power = 0.75
ema_max_decay = 0.9999
val_fraction = 0.0
split_seed = 0
"#;

fn template() -> &'static PathBuf {
    static T: OnceLock<PathBuf> = OnceLock::new();
    T.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("fe-fuzz-ckpt-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let config = PolicyConfig::from_toml(CONFIG).expect("valid config");
        let device = Device::flex();
        let mut trainer = Trainer::new(&config, &device).expect("trainer");
        let data = synthetic_samples(&config, 0, 8, 1);
        trainer
            .run_until(1, &data, None, None, &mut |_| {})
            .expect("one step");
        let meta = CheckpointMeta {
            step: trainer.step(),
            config: config.clone(),
            normalizers: None,
            backbone_sha256: Default::default(),
            history: trainer.history().to_vec(),
            num_params: config.param_count(),
        };
        trainer.save_to(&dir, &meta).expect("save");
        if let Some(seeds) = std::env::var_os("FINGEREYE_FUZZ_SEEDS") {
            let seeds = Path::new(&seeds);
            std::fs::create_dir_all(seeds).expect("seed folder");
            for (i, name) in FILES.iter().enumerate() {
                let mut bytes = vec![i as u8];
                bytes.extend(std::fs::read(dir.join(name)).expect("template file"));
                std::fs::write(seeds.join(name), bytes).expect("seed");
            }
        }
        dir
    })
}

fuzz_target!(|data: &[u8]| {
    let template = template();
    let Some((&which, rest)) = data.split_first() else { return };
    let dir = std::env::temp_dir().join(format!("fe-fuzz-ckpt-case-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("case folder");
    for name in FILES.iter().chain(&["adam.safetensors"]) {
        let from = template.join(name);
        if from.exists() {
            std::fs::copy(&from, dir.join(name)).expect("copy");
        }
    }
    std::fs::write(dir.join(FILES[usize::from(which) % FILES.len()]), rest).expect("write");
    let device = Device::flex();
    if let Ok((policy, meta)) = load_eval_model(&dir, &device) {
        let samples = synthetic_samples(&meta.config, 0, 1, 2);
        if let Ok(batch) = make_batch(&meta.config, &samples, &device) {
            let _ = policy.forward(batch.tokens);
        }
    }
    let _ = Trainer::load(&dir, &device);
});
