//! The default backbone is the real ImageNet EfficientNet-Lite0: tract and ONNX Runtime both reproduce
//! torch's outputs (the reference dump made by `scripts/make_backbone.py`) and the full head classifies
//! CC0 photographs. ONNX Runtime's library comes from `scripts/setup.sh` (the README's test command runs it).

use std::path::PathBuf;

use fingereye_backbone::{
    Backbone, BackboneConfig, BackboneError, OnnxBackbone, RgbImage, Runtime,
};

fn asset(rel: &str) -> PathBuf {
    PathBuf::from(
        std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
    )
    .join("../../assets/backbone")
    .join(rel)
}

fn load_rgb(rel: &str) -> image::RgbImage {
    image::open(asset(rel))
        .unwrap_or_else(|e| panic!("{rel}: {e}"))
        .to_rgb8()
}

fn view(img: &image::RgbImage) -> RgbImage<'_> {
    RgbImage::new(img.width(), img.height(), img.as_raw())
}

fn model(output: &str, runtime: Runtime) -> OnnxBackbone {
    let cfg = BackboneConfig {
        summary_output: Some(output.into()),
        runtime,
        ..BackboneConfig::from_file(fingereye_backbone::default_config_path()).expect("config")
    };
    OnnxBackbone::load(cfg).unwrap_or_else(|e| panic!("{runtime:?} loads the default model: {e}"))
}

fn logits_model() -> OnnxBackbone {
    model("logits", Runtime::Tract)
}

fn softmax_top(logits: &[f32]) -> (usize, f32) {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let sum: f32 = logits.iter().map(|l| (l - max).exp()).sum();
    let (i, l) = logits
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .expect("non-empty");
    (i, (l - max).exp() / sum)
}

fn max_abs_diff(a: &[f32], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - y).abs())
        .fold(0.0, f64::max)
}

fn torch_reference(key: &str) -> Vec<f64> {
    let reference: serde_json::Value = serde_json::from_slice(
        &std::fs::read(asset("test/reference_chelsea.json")).expect("reference dump"),
    )
    .expect("json");
    reference[key]
        .as_array()
        .expect("array")
        .iter()
        .map(|v| v.as_f64().expect("number"))
        .collect()
}

/// Both outputs of `runtime` on the reference image are torch's to 1e-4.
fn matches_torch(runtime: Runtime) {
    let img = load_rgb("test/chelsea_256x192.png");
    let summary_model = model("summary", runtime);
    assert_eq!(summary_model.runtime(), runtime);
    assert_eq!(summary_model.summary_dim(), 1280);
    assert_eq!(summary_model.id().len(), 64);
    let summary = summary_model.summarize(&[view(&img)]).expect("runs");
    let logits_model = model("logits", runtime);
    assert_eq!(logits_model.summary_dim(), 1000);
    let logits = logits_model.summarize(&[view(&img)]).expect("runs");
    let d_summary = max_abs_diff(&summary, &torch_reference("summary"));
    let d_logits = max_abs_diff(&logits, &torch_reference("logits"));
    eprintln!("{runtime:?} vs torch: max |Δ| summary {d_summary:.3e}, logits {d_logits:.3e}");
    assert!(
        d_summary < 1e-4,
        "{runtime:?}: summary differs by {d_summary}"
    );
    assert!(d_logits < 1e-4, "{runtime:?}: logits differ by {d_logits}");
}

#[test]
fn tract_matches_torch_reference_within_1e4() {
    matches_torch(Runtime::Tract);
}

#[test]
fn onnxruntime_matches_torch_reference_within_1e4() {
    matches_torch(Runtime::Onnxruntime);
}

#[test]
fn the_runtimes_agree_image_by_image_and_share_the_weights_id() {
    // A batch of three on the rayon pool (two of them at once on two cores, so ONNX Runtime opens a
    // second session), one resized: each image's summary from either engine, in order.
    let cat = load_rgb("test/chelsea_256x192.png");
    let coffee = load_rgb("test/coffee_256x192.png");
    let big = image::imageops::resize(&cat, 512, 384, image::imageops::FilterType::Triangle);
    let images = [view(&coffee), view(&big), view(&cat)];
    let tract = model("summary", Runtime::Tract);
    let ort = model("summary", Runtime::Onnxruntime);
    let (a, b) = (
        tract.summarize(&images).expect("tract runs"),
        ort.summarize(&images).expect("onnxruntime runs"),
    );
    assert_eq!(a.len(), 3 * 1280);
    assert_eq!(b.len(), a.len());
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(worst < 1e-4, "the runtimes differ by {worst}");
    // The images differ from each other far more than the runtimes do, so the order is checked too.
    let between: f32 = a[..1280]
        .iter()
        .zip(&a[2560..])
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(
        between > 100.0 * worst.max(1e-6),
        "coffee vs cat: {between}"
    );
    // Summaries are keyed by the weights, not by the engine: a cache made by one is valid for the other.
    assert_eq!(tract.id(), ort.id());
    // The default config says nothing of the engine: with the library there (setup.sh), that is ONNX Runtime.
    let default = OnnxBackbone::default_model().expect("loads");
    assert_eq!(default.config().runtime, Runtime::Auto);
    assert_eq!(
        default.runtime(),
        Runtime::Onnxruntime,
        "scripts/setup.sh puts the library in place"
    );
}

#[test]
fn onnxruntime_takes_only_graph_outputs_and_names_them() {
    // tract can read an inner tensor; ONNX Runtime only graph outputs, and says which there are.
    refuses_a_missing_output(Runtime::Onnxruntime);
    // Not an ONNX file: ONNX Runtime's own error, kept as the source.
    let dir = std::env::temp_dir().join(format!("fingereye-ort-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let junk = dir.join("junk.onnx");
    std::fs::write(&junk, b"not a model").expect("write");
    let cfg = BackboneConfig {
        model: junk,
        runtime: Runtime::Onnxruntime,
        ..BackboneConfig::lite0()
    };
    match OnnxBackbone::load(cfg) {
        Err(e @ BackboneError::Onnxruntime { .. }) => {
            assert!(std::error::Error::source(&e).is_some(), "{e}");
        }
        other => panic!("expected an ONNX Runtime error, got {other:?}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn full_head_classifies_cc0_photographs() {
    let m = logits_model();
    let cat = load_rgb("test/chelsea_256x192.png");
    let coffee = load_rgb("test/coffee_256x192.png");
    // A batch of two, and the resize path: the cat at twice the input size.
    let big = image::imageops::resize(&cat, 512, 384, image::imageops::FilterType::Triangle);
    let out = m
        .summarize(&[view(&cat), view(&coffee), view(&big)])
        .expect("runs");
    let (cat_class, cat_p) = softmax_top(&out[..1000]);
    let (coffee_class, coffee_p) = softmax_top(&out[1000..2000]);
    let (big_class, big_p) = softmax_top(&out[2000..]);
    eprintln!(
        "top-1: chelsea {cat_class} p {cat_p:.3}; coffee {coffee_class} p {coffee_p:.3}; \
         chelsea 512x384 {big_class} p {big_p:.3}"
    );
    // ImageNet-1k: 285 "Egyptian cat" (281–285 are the domestic cats), 967 "espresso".
    assert_eq!(cat_class, 285, "chelsea the cat");
    assert!(cat_p > 0.5);
    assert_eq!(coffee_class, 967, "the coffee cup");
    assert!(coffee_p > 0.5);
    assert!((281..=285).contains(&big_class), "resized cat: {big_class}");
}

/// A summary output the model does not have is refused with the outputs it does have.
fn refuses_a_missing_output(runtime: Runtime) {
    let cfg = BackboneConfig {
        summary_output: Some("no_such_tensor".into()),
        runtime,
        ..BackboneConfig::lite0()
    };
    match OnnxBackbone::load(cfg) {
        Err(BackboneError::NoSuchOutput { name, outputs, .. }) => {
            assert_eq!(name, "no_such_tensor");
            assert_eq!(outputs, vec!["summary".to_string(), "logits".to_string()]);
        }
        other => panic!("{runtime:?}: expected NoSuchOutput, got {other:?}"),
    }
}

#[test]
fn precise_errors() {
    refuses_a_missing_output(Runtime::Tract);
    let missing = BackboneConfig {
        model: "/nonexistent/model.onnx".into(),
        ..BackboneConfig::lite0()
    };
    assert!(matches!(
        OnnxBackbone::load(missing),
        Err(BackboneError::Io { .. })
    ));
    let m = OnnxBackbone::default_model().expect("loads");
    let short = [0u8; 10];
    match m.summarize(&[RgbImage::new(4, 4, &short)]) {
        Err(BackboneError::BadImage {
            len: 10,
            expected: 48,
            ..
        }) => {}
        other => panic!("expected BadImage, got {other:?}"),
    }
    // An .onnx path finds its .toml beside it.
    let opened = OnnxBackbone::open(fingereye_backbone::default_model_path()).expect("opens");
    assert_eq!(opened.output_name(), "summary");
    assert_eq!(opened.id(), m.id());
}
