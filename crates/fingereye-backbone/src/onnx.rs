//! Any ONNX image model through tract or ONNX Runtime.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;
use tract_onnx::prelude::*;

use crate::config::{BackboneConfig, ChannelOrder, Layout, Runtime};
use crate::onnxruntime::OrtEngine;
use crate::{sha256_hex, Backbone, BackboneError, RgbImage};

/// An ONNX model run on the CPU by the config's [`Runtime`] (one image per run, images spread over the
/// rayon pool); clones share the optimised plan or the sessions.
#[derive(Clone)]
pub struct OnnxBackbone {
    config: BackboneConfig,
    engine: Engine,
    dim: usize,
    sha256: String,
    output_name: String,
}

impl std::fmt::Debug for OnnxBackbone {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxBackbone")
            .field("model", &self.config.model)
            .field("runtime", &self.runtime())
            .field("output", &self.output_name)
            .field("dim", &self.dim)
            .field("sha256", &self.sha256)
            .finish()
    }
}

/// What runs the model.
#[derive(Clone)]
enum Engine {
    Tract(Arc<TypedRunnableModel>),
    Onnxruntime(Arc<OrtEngine>),
}

fn model_err(path: &Path) -> impl Fn(TractError) -> BackboneError + '_ {
    move |e| BackboneError::Model {
        path: path.to_path_buf(),
        message: format!("{e:#}"),
    }
}

impl OnnxBackbone {
    /// The default backbone (ImageNet EfficientNet-Lite0, 1280-d summary) from this source tree's
    /// `assets/backbone/`.
    pub fn default_model() -> Result<Self, BackboneError> {
        Self::load(BackboneConfig::default_model()?)
    }

    /// Loads a model given by path: a `.toml` config, or an `.onnx` file (with its `<stem>.toml` beside
    /// it when present; see [`BackboneConfig::for_model`]).
    pub fn open(path: impl AsRef<Path>) -> Result<Self, BackboneError> {
        Self::load(BackboneConfig::for_model(path)?)
    }

    /// Loads the model and readies it for a batch of one image of the configured size, in the engine the
    /// config names (tract: typed and optimised; ONNX Runtime: a session, run once on a blank image;
    /// `auto`: ONNX Runtime when its library is there, else tract).
    pub fn load(config: BackboneConfig) -> Result<Self, BackboneError> {
        let path = config.model.clone();
        config.validate().map_err(|reason| BackboneError::Config {
            path: path.clone(),
            reason,
        })?;
        let bytes = std::fs::read(&path).map_err(|source| BackboneError::Io {
            path: path.clone(),
            source,
        })?;
        let sha256 = sha256_hex(&bytes);
        let shape = input_shape(&config);
        let runtime = config
            .runtime
            .resolve(crate::onnxruntime::library_path().exists());
        let (engine, output_name, dim) = match runtime {
            Runtime::Tract | Runtime::Auto => load_tract(&config, &bytes)?,
            Runtime::Onnxruntime => {
                let (engine, output, dim) =
                    OrtEngine::new(&path, bytes.into(), config.summary_output.as_deref(), shape)?;
                (Engine::Onnxruntime(Arc::new(engine)), output, dim)
            }
        };
        Ok(Self {
            config,
            engine,
            dim,
            sha256,
            output_name,
        })
    }

    /// The config it was loaded with.
    pub fn config(&self) -> &BackboneConfig {
        &self.config
    }

    /// The model file.
    pub fn model_path(&self) -> &PathBuf {
        &self.config.model
    }

    /// Name of the tensor used as the summary.
    pub fn output_name(&self) -> &str {
        &self.output_name
    }

    /// Shape of the model input for one image: `[1, 3, h, w]` (NCHW) or `[1, h, w, 3]` (NHWC).
    pub fn input_shape(&self) -> [usize; 4] {
        input_shape(&self.config)
    }

    /// The engine running the model (for [`Runtime::Auto`], the one it chose).
    pub fn runtime(&self) -> Runtime {
        match self.engine {
            Engine::Tract(_) => Runtime::Tract,
            Engine::Onnxruntime(_) => Runtime::Onnxruntime,
        }
    }

    /// The model input for one image (`index` names it in errors): resized (bilinear) to the configured
    /// size if needed, channels reordered, normalised, laid out as [`input_shape`](Self::input_shape).
    pub fn preprocess(&self, index: usize, img: &RgbImage<'_>) -> Result<Vec<f32>, BackboneError> {
        let expected = img.width as usize * img.height as usize * 3;
        if img.data.len() != expected || img.width == 0 || img.height == 0 {
            return Err(BackboneError::BadImage {
                index,
                width: img.width,
                height: img.height,
                len: img.data.len(),
                expected,
            });
        }
        let c = &self.config;
        let resized;
        let pixels: &[u8] = if (img.width, img.height) == (c.width, c.height) {
            img.data
        } else {
            let src = image::ImageBuffer::<image::Rgb<u8>, &[u8]>::from_raw(
                img.width, img.height, img.data,
            )
            .ok_or(BackboneError::BadImage {
                index,
                width: img.width,
                height: img.height,
                len: img.data.len(),
                expected,
            })?;
            resized = image::imageops::resize(
                &src,
                c.width,
                c.height,
                image::imageops::FilterType::Triangle,
            );
            resized.as_raw()
        };
        let (h, w) = (c.height as usize, c.width as usize);
        let order: [usize; 3] = match c.channels {
            ChannelOrder::Rgb => [0, 1, 2],
            ChannelOrder::Bgr => [2, 1, 0],
        };
        let mut out = vec![0f32; h * w * 3];
        match c.layout {
            Layout::Nchw => {
                for (k, &src_c) in order.iter().enumerate() {
                    let plane = &mut out[k * h * w..(k + 1) * h * w];
                    for (i, v) in plane.iter_mut().enumerate() {
                        let p = f32::from(pixels[i * 3 + src_c]);
                        *v = (p * c.scale - c.mean[k]) / c.std[k];
                    }
                }
            }
            Layout::Nhwc => {
                for i in 0..h * w {
                    for (k, &src_c) in order.iter().enumerate() {
                        let p = f32::from(pixels[i * 3 + src_c]);
                        out[i * 3 + k] = (p * c.scale - c.mean[k]) / c.std[k];
                    }
                }
            }
        }
        Ok(out)
    }

    /// Runs the model on one preprocessed input (as [`preprocess`](Self::preprocess) makes it); the
    /// summary tensor's values.
    pub fn run_preprocessed(&self, input: &[f32]) -> Result<Vec<f32>, BackboneError> {
        let v = match &self.engine {
            Engine::Tract(plan) => run_tract(plan, self.input_shape(), input)?,
            Engine::Onnxruntime(engine) => engine.run(input)?,
        };
        if v.len() != self.dim {
            return Err(BackboneError::Run(format!(
                "output has {} values, expected {}",
                v.len(),
                self.dim
            )));
        }
        Ok(v)
    }
}

/// tract's plan for one image: the summary outlet selected, the input fixed, the graph optimised.
fn load_tract(
    config: &BackboneConfig,
    bytes: &[u8],
) -> Result<(Engine, String, usize), BackboneError> {
    let path = config.model.clone();
    let err = model_err(&path);
    let mut model = tract_onnx::onnx()
        .model_for_read(&mut std::io::Cursor::new(bytes))
        .map_err(&err)?;
    let outputs: Vec<String> = model
        .output_outlets()
        .map_err(&err)?
        .iter()
        .map(|o| outlet_name(&model, *o))
        .collect();
    let (outlet, output_name) = match &config.summary_output {
        None => {
            let o = *model
                .output_outlets()
                .map_err(&err)?
                .first()
                .ok_or_else(|| BackboneError::Model {
                    path: path.clone(),
                    message: "the model has no outputs".into(),
                })?;
            (o, outlet_name(&model, o))
        }
        Some(name) => {
            let o = model
                .find_outlet_label(name)
                .or_else(|| {
                    model
                        .node_by_name(name)
                        .ok()
                        .map(|n| OutletId::new(n.id, 0))
                })
                .ok_or_else(|| BackboneError::NoSuchOutput {
                    path: path.clone(),
                    name: name.clone(),
                    outputs: outputs.clone(),
                })?;
            (o, name.clone())
        }
    };
    model.select_output_outlets(&[outlet]).map_err(&err)?;
    model
        .set_input_fact(0, f32::fact(input_shape(config)).into())
        .map_err(&err)?;
    let typed = model.into_optimized().map_err(&err)?;
    let fact = typed.output_fact(0).map_err(&err)?;
    let dims = fact
        .shape
        .as_concrete()
        .ok_or_else(|| BackboneError::Model {
            path: path.clone(),
            message: format!(
                "output {output_name:?} has a non-constant shape {:?}",
                fact.shape
            ),
        })?
        .to_vec();
    let dim: usize = dims.iter().skip(1).product();
    if dims.first() != Some(&1) || dim == 0 {
        return Err(BackboneError::Model {
            path: path.clone(),
            message: format!(
                "output {output_name:?} has shape {dims:?}; expected [1, ...] for one image"
            ),
        });
    }
    let plan = typed.into_runnable().map_err(&err)?;
    Ok((Engine::Tract(plan), output_name, dim))
}

/// The model input's shape for one image: `[1, 3, h, w]` (NCHW) or `[1, h, w, 3]` (NHWC).
fn input_shape(config: &BackboneConfig) -> [usize; 4] {
    let (h, w) = (config.height as usize, config.width as usize);
    match config.layout {
        Layout::Nchw => [1, 3, h, w],
        Layout::Nhwc => [1, h, w, 3],
    }
}

fn run_tract(
    plan: &Arc<TypedRunnableModel>,
    shape: [usize; 4],
    input: &[f32],
) -> Result<Vec<f32>, BackboneError> {
    let input = Tensor::from_shape(&shape, input).map_err(|e| BackboneError::Tract {
        what: "input",
        source: e.into(),
    })?;
    let out = plan
        .run(tvec!(input.into()))
        .map_err(|e| BackboneError::Tract {
            what: "run",
            source: e.into(),
        })?;
    let t = out
        .first()
        .ok_or_else(|| BackboneError::Run("the model returned no output".into()))?;
    let view = t
        .to_plain_array_view::<f32>()
        .map_err(|e| BackboneError::Tract {
            what: "output is not f32",
            source: e.into(),
        })?;
    Ok(view.iter().copied().collect())
}

fn outlet_name(model: &InferenceModel, o: OutletId) -> String {
    model
        .outlet_label(o)
        .map(str::to_string)
        .unwrap_or_else(|| model.nodes()[o.node].name.clone())
}

impl Backbone for OnnxBackbone {
    fn summary_dim(&self) -> usize {
        self.dim
    }

    fn id(&self) -> &str {
        &self.sha256
    }

    fn summarize(&self, images: &[RgbImage<'_>]) -> Result<Vec<f32>, BackboneError> {
        let per: Vec<Vec<f32>> = images
            .par_iter()
            .enumerate()
            .map(|(i, img)| self.run_preprocessed(&self.preprocess(i, img)?))
            .collect::<Result<_, _>>()?;
        Ok(per.concat())
    }
}
