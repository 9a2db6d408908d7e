//! How to feed an ONNX image model: input size, tensor layout, channel order, normalisation, output.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::BackboneError;

/// Memory layout of the model's input tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// `[batch, channels, height, width]` (PyTorch exports).
    Nchw,
    /// `[batch, height, width, channels]` (TensorFlow exports).
    Nhwc,
}

/// Channel order the model expects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ChannelOrder {
    /// Red, green, blue.
    Rgb,
    /// Blue, green, red (Caffe / OpenCV models).
    Bgr,
}

/// The inference engine that runs the ONNX model; summaries are the same to 1e-4 whichever runs them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Runtime {
    /// ONNX Runtime when its library is found (see [`Runtime::Onnxruntime`]), else tract.
    #[default]
    Auto,
    /// tract (pure Rust, always available). Any inner tensor or node can be the summary.
    Tract,
    /// ONNX Runtime through its C library, loaded at run time from `$ORT_DYLIB_PATH` or the source tree's
    /// `third_party/onnxruntime/lib/` (put there by `scripts/setup.sh`). About twice tract's speed here;
    /// the summary must be one of the graph's outputs.
    Onnxruntime,
}

impl Runtime {
    /// The engine this choice means where ONNX Runtime's library is (`library_found`) or is not there:
    /// `auto` becomes one of the two, an explicit choice stays (a missing library is then an error).
    pub fn resolve(self, library_found: bool) -> Runtime {
        match self {
            Runtime::Auto if library_found => Runtime::Onnxruntime,
            Runtime::Auto => Runtime::Tract,
            explicit => explicit,
        }
    }
}

/// A backbone description, usually a TOML file next to the model:
///
/// ```toml
/// model = "efficientnet_lite0_256x192.onnx"   # relative to this file
/// width = 256                                 # input size, px (images are resized to it)
/// height = 192
/// layout = "nchw"                             # or "nhwc"
/// channels = "rgb"                            # or "bgr"
/// scale = 0.00392156862745098                 # x = (pixel * scale - mean[c]) / std[c]
/// mean = [0.5, 0.5, 0.5]
/// std = [0.5, 0.5, 0.5]
/// summary_output = "summary"                  # output (or inner tensor / node) name; default: first output
/// runtime = "auto"                            # or "tract", "onnxruntime"; auto: ONNX Runtime if found
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackboneConfig {
    /// The ONNX file (a relative path is relative to the config file).
    pub model: PathBuf,
    /// Input width (px).
    pub width: u32,
    /// Input height (px).
    pub height: u32,
    /// Input tensor layout.
    pub layout: Layout,
    /// Input channel order.
    pub channels: ChannelOrder,
    /// Factor applied to the 0–255 pixel values before `mean`/`std`.
    pub scale: f32,
    /// Per-channel mean subtracted after scaling (in the model's channel order).
    pub mean: [f32; 3],
    /// Per-channel standard deviation divided by after the mean (in the model's channel order).
    pub std: [f32; 3],
    /// The tensor whose values are the summary: a graph output's name, an inner tensor's name, or a node's
    /// name (its first output). `None`: the model's first output.
    #[serde(default)]
    pub summary_output: Option<String>,
    /// The engine that runs the model.
    #[serde(default)]
    pub runtime: Runtime,
}

impl BackboneConfig {
    /// Reads a TOML config; a relative `model` path is resolved against the file's directory.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, BackboneError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| BackboneError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut cfg: BackboneConfig = toml::from_str(&text).map_err(|e| BackboneError::Config {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        if cfg.model.is_relative() {
            if let Some(dir) = path.parent() {
                cfg.model = dir.join(&cfg.model);
            }
        }
        cfg.validate().map_err(|reason| BackboneError::Config {
            path: path.to_path_buf(),
            reason,
        })?;
        Ok(cfg)
    }

    /// The default backbone's config (ImageNet EfficientNet-Lite0), from the source tree's
    /// `assets/backbone/`; [`BackboneError::DefaultMissing`] when that is not found.
    pub fn default_model() -> Result<Self, BackboneError> {
        let path = crate::default_config_path();
        if !path.exists() {
            return Err(BackboneError::DefaultMissing { path });
        }
        Self::from_file(path)
    }

    /// The config for a model given by path: `<stem>.toml` beside it when that exists, otherwise the
    /// default model's preprocessing ([`BackboneConfig::lite0`]) with `model` replaced.
    pub fn for_model(model: impl AsRef<Path>) -> Result<Self, BackboneError> {
        let model = model.as_ref();
        if model.extension().is_some_and(|e| e == "toml") {
            return Self::from_file(model);
        }
        let sibling = model.with_extension("toml");
        if sibling.is_file() {
            let mut cfg = Self::from_file(&sibling)?;
            cfg.model = model.to_path_buf();
            return Ok(cfg);
        }
        Ok(Self {
            model: model.to_path_buf(),
            ..Self::lite0()
        })
    }

    /// The default backbone's preprocessing: 256×192 NCHW RGB, x/255 then (x − 0.5)/0.5, output
    /// `summary` (the model path is [`crate::default_model_path`]).
    pub fn lite0() -> Self {
        Self {
            model: crate::default_model_path(),
            width: 256,
            height: 192,
            layout: Layout::Nchw,
            channels: ChannelOrder::Rgb,
            scale: 1.0 / 255.0,
            mean: [0.5; 3],
            std: [0.5; 3],
            summary_output: Some("summary".into()),
            runtime: Runtime::Auto,
        }
    }

    /// Checks sizes and normalisation constants; the reason names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!(
                "input size {}x{} must be positive",
                self.width, self.height
            ));
        }
        if !(self.scale.is_finite() && self.scale != 0.0) {
            return Err(format!("scale {} must be finite and non-zero", self.scale));
        }
        if let Some(s) = self.std.iter().find(|s| !(s.is_finite() && **s != 0.0)) {
            return Err(format!("std {s} must be finite and non-zero"));
        }
        if let Some(m) = self.mean.iter().find(|m| !m.is_finite()) {
            return Err(format!("mean {m} must be finite"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_takes_onnxruntime_only_where_its_library_is() {
        assert_eq!(Runtime::Auto.resolve(true), Runtime::Onnxruntime);
        assert_eq!(Runtime::Auto.resolve(false), Runtime::Tract);
        for found in [true, false] {
            assert_eq!(Runtime::Tract.resolve(found), Runtime::Tract);
            assert_eq!(Runtime::Onnxruntime.resolve(found), Runtime::Onnxruntime);
        }
    }

    #[test]
    fn parses_and_rejects() {
        let cfg: BackboneConfig = toml::from_str(
            r#"model = "m.onnx"
width = 224
height = 224
layout = "nhwc"
channels = "bgr"
scale = 1.0
mean = [103.9, 116.8, 123.7]
std = [1.0, 1.0, 1.0]
"#,
        )
        .expect("parses");
        assert_eq!(cfg.layout, Layout::Nhwc);
        assert_eq!(cfg.channels, ChannelOrder::Bgr);
        assert_eq!(cfg.summary_output, None);
        assert_eq!(
            cfg.runtime,
            Runtime::Auto,
            "auto unless the file says otherwise"
        );
        assert!(cfg.validate().is_ok());
        let bad = BackboneConfig {
            std: [1.0, 0.0, 1.0],
            ..cfg.clone()
        };
        assert!(bad.validate().is_err_and(|e| e.contains("std")));
        let bad = BackboneConfig { width: 0, ..cfg };
        assert!(bad.validate().is_err_and(|e| e.contains("size")));
        assert!(toml::from_str::<BackboneConfig>("model = \"x\"\nwidth = 1\nbogus = 2").is_err());
        let ort: BackboneConfig = toml::from_str(
            "model = \"m.onnx\"\nwidth = 1\nheight = 1\nlayout = \"nchw\"\nchannels = \"rgb\"\n\
             scale = 1.0\nmean = [0.0, 0.0, 0.0]\nstd = [1.0, 1.0, 1.0]\nruntime = \"onnxruntime\"",
        )
        .expect("parses");
        assert_eq!(ort.runtime, Runtime::Onnxruntime);
        assert!(toml::from_str::<BackboneConfig>(
            "model = \"m.onnx\"\nwidth = 1\nheight = 1\nlayout = \"nchw\"\nchannels = \"rgb\"\n\
             scale = 1.0\nmean = [0.0, 0.0, 0.0]\nstd = [1.0, 1.0, 1.0]\nruntime = \"tensorrt\"",
        )
        .is_err_and(|e| e.to_string().contains("tensorrt")));
    }
}
