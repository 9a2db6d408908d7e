//! ONNX Runtime as the engine behind [`crate::OnnxBackbone`]: its C library loaded at run time, one
//! single-threaded session per concurrent caller, so that images spread over the rayon pool exactly as
//! they do with tract (two one-thread sessions on two cores ran as fast here as one two-thread session
//! fed batches of 4 or 16).

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};

use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::{HasSelectedOutputs, OutputSelector, RunOptions, Session};
use ort::value::TensorRef;

use crate::BackboneError;

/// Environment variable naming the ONNX Runtime shared library to load (ort's own convention).
pub const LIBRARY_ENV: &str = "ORT_DYLIB_PATH";

/// The ONNX Runtime library this process loads: `$ORT_DYLIB_PATH` when set, else the source tree's
/// `third_party/onnxruntime/lib/libonnxruntime.so` (which `scripts/setup.sh` takes from the PyPI wheel).
pub fn library_path() -> PathBuf {
    match std::env::var_os(LIBRARY_ENV).filter(|p| !p.is_empty()) {
        Some(p) => PathBuf::from(p),
        None => fingereye_data::source_tree::locate(
            "third_party/onnxruntime/lib/libonnxruntime.so",
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."),
        ),
    }
}

/// ONNX Runtime allows one environment per process; the first backbone that needs it loads the library.
static ENVIRONMENT: Mutex<Option<Environment>> = Mutex::new(None);

fn environment() -> Result<Environment, BackboneError> {
    let mut slot = ENVIRONMENT.lock().unwrap_or_else(PoisonError::into_inner);
    if let Some(env) = slot.as_ref() {
        return Ok(env.clone());
    }
    let path = library_path();
    if !path.exists() {
        return Err(BackboneError::OnnxruntimeMissing { path });
    }
    let env = ort::init_from(&path)
        .map_err(|source| BackboneError::OnnxruntimeLoad {
            path: path.clone(),
            source,
        })?
        .with_name("fingereye")
        .build()
        .map_err(ort_err("creating its environment"))?;
    *slot = Some(env.clone());
    Ok(env)
}

fn ort_err<E: Into<ort::Error>>(what: &'static str) -> impl Fn(E) -> BackboneError {
    move |e| BackboneError::Onnxruntime {
        what,
        source: e.into(),
    }
}

/// A session with the run options that fetch only the summary output.
struct Worker {
    session: Session,
    options: RunOptions<HasSelectedOutputs>,
}

/// The model's bytes and the sessions not in use; a caller with none free opens another.
pub(crate) struct OrtEngine {
    env: Environment,
    model: Arc<[u8]>,
    output: String,
    input_shape: [usize; 4],
    idle: Mutex<Vec<Worker>>,
}

impl OrtEngine {
    /// Opens the model, checks that `summary_output` (default: the first) is one of its graph outputs and
    /// runs it once on a blank image; returns the engine, the output's name and its length for one image.
    pub(crate) fn new(
        path: &Path,
        model: Arc<[u8]>,
        summary_output: Option<&str>,
        input_shape: [usize; 4],
    ) -> Result<(Self, String, usize), BackboneError> {
        let env = environment()?;
        let session = open_session(&env, &model)?;
        let outputs: Vec<String> = session
            .outputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        let output = match summary_output {
            None => outputs
                .first()
                .cloned()
                .ok_or_else(|| BackboneError::Model {
                    path: path.to_path_buf(),
                    message: "the model has no outputs".into(),
                })?,
            Some(name) if outputs.iter().any(|o| o == name) => name.to_string(),
            Some(name) => {
                return Err(BackboneError::NoSuchOutput {
                    path: path.to_path_buf(),
                    name: name.to_string(),
                    outputs,
                })
            }
        };
        let engine = Self {
            env,
            model,
            output: output.clone(),
            input_shape,
            idle: Mutex::new(Vec::new()),
        };
        let worker = engine.worker(session)?;
        engine.give_back(worker);
        let dim = engine.run(&vec![0f32; input_shape.iter().product()])?.len();
        if dim == 0 {
            return Err(BackboneError::Model {
                path: path.to_path_buf(),
                message: format!("output {output:?} is empty for one image"),
            });
        }
        Ok((engine, output, dim))
    }

    fn worker(&self, session: Session) -> Result<Worker, BackboneError> {
        let options = RunOptions::new()
            .map_err(ort_err("creating run options"))?
            .with_outputs(OutputSelector::no_default().with(self.output.as_str()));
        Ok(Worker { session, options })
    }

    fn take(&self) -> Result<Worker, BackboneError> {
        let free = self
            .idle
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .pop();
        match free {
            Some(w) => Ok(w),
            None => self.worker(open_session(&self.env, &self.model)?),
        }
    }

    fn give_back(&self, worker: Worker) {
        self.idle
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(worker);
    }

    /// Runs one preprocessed image (laid out as `input_shape`); the summary output's values.
    pub(crate) fn run(&self, input: &[f32]) -> Result<Vec<f32>, BackboneError> {
        let mut worker = self.take()?;
        let result = run_one(&mut worker, &self.output, self.input_shape, input);
        self.give_back(worker);
        result
    }
}

fn run_one(
    worker: &mut Worker,
    output: &str,
    shape: [usize; 4],
    input: &[f32],
) -> Result<Vec<f32>, BackboneError> {
    let tensor = TensorRef::from_array_view((shape, input)).map_err(ort_err("input"))?;
    let outputs = worker
        .session
        .run_with_options(ort::inputs![tensor], &worker.options)
        .map_err(ort_err("run"))?;
    let value = outputs
        .get(output)
        .ok_or_else(|| BackboneError::Run(format!("the model returned no {output:?}")))?;
    let (_, values) = value
        .try_extract_tensor::<f32>()
        .map_err(ort_err("output is not f32"))?;
    Ok(values.to_vec())
}

fn open_session(env: &Environment, model: &[u8]) -> Result<Session, BackboneError> {
    Session::builder(env)
        .map_err(ort_err("creating a session"))?
        .with_optimization_level(GraphOptimizationLevel::All)
        .map_err(ort_err("setting the optimisation level"))?
        .with_intra_threads(1)
        .map_err(ort_err("setting its threads"))?
        .with_inter_threads(1)
        .map_err(ort_err("setting its threads"))?
        .commit_from_memory(model)
        .map_err(ort_err("loading the model"))
}
