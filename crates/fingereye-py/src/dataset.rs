//! `Dataset`: a FingerEye zarr dataset opened read-only, arrays as NumPy.

use std::path::PathBuf;

use fingereye_data::{ArrayData, Dataset, Values};
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyAny;

use crate::error::{invalid, to_py};

/// A recorded dataset (`fingereye sim collect`, `fingereye record`, an import), read-only: its spec, its
/// committed episodes and every `data/<key>` array as NumPy (frames first).
#[pyclass(name = "Dataset", module = "fingereye", frozen)]
pub struct PyDataset {
    dataset: Dataset,
}

#[pymethods]
impl PyDataset {
    /// Opens the dataset at `path` without writing to it (an interrupted episode is left as it is).
    #[new]
    fn new(path: PathBuf) -> PyResult<Self> {
        let dataset = Dataset::open_read_only(&path).map_err(|e| to_py(&e))?;
        Ok(Self { dataset })
    }

    /// Committed frames over all episodes.
    fn __len__(&self) -> PyResult<usize> {
        usize::try_from(self.dataset.num_frames())
            .map_err(|_| invalid("the dataset has more frames than this platform can index"))
    }

    /// Number of committed episodes.
    #[getter]
    fn num_episodes(&self) -> usize {
        self.dataset.num_episodes()
    }

    /// Each episode's (start, end) global frame range, end exclusive (`meta/episode_ends`).
    #[getter]
    fn episodes(&self) -> Vec<(u64, u64)> {
        self.dataset
            .episodes()
            .into_iter()
            .map(|r| (r.start, r.end))
            .collect()
    }

    /// The array keys below `data/` (including `timestamp_ns`).
    #[getter]
    fn keys(&self) -> Vec<String> {
        self.dataset
            .array_keys()
            .into_iter()
            .map(str::to_owned)
            .collect()
    }

    /// The dataset spec (task, rates, cameras, arrays with dtype, shape, names and unit) as a dict.
    #[getter]
    fn spec<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(self.dataset.spec()).map_err(|e| to_py(&e))?;
        py.import("json")?.call_method1("loads", (text,))
    }

    /// One committed episode's metadata (frames, timing counts, recorder attributes) as a dict.
    fn episode_meta<'py>(&self, py: Python<'py>, episode: usize) -> PyResult<Bound<'py, PyAny>> {
        let meta = self.dataset.episode_meta(episode).ok_or_else(|| {
            invalid(format!(
                "episode {episode} does not exist; the dataset has {}",
                self.dataset.num_episodes()
            ))
        })?;
        let text = serde_json::to_string(meta).map_err(|e| to_py(&e))?;
        py.import("json")?.call_method1("loads", (text,))
    }

    /// Array `key` over one episode (`episode=i`) or over every committed frame (default), shape
    /// `[frames, per-frame shape...]`, in the array's stored dtype.
    #[pyo3(signature = (key, episode = None))]
    fn read<'py>(
        &self,
        py: Python<'py>,
        key: &str,
        episode: Option<usize>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let data = match episode {
            Some(i) => self.dataset.read_episode(key, i),
            None => self.dataset.read_array(key, 0..self.dataset.num_frames()),
        }
        .map_err(|e| to_py(&e))?;
        to_numpy(py, data)
    }
}

/// The frames read back as an array of their dtype and shape.
fn to_numpy(py: Python<'_>, data: ArrayData) -> PyResult<Bound<'_, PyAny>> {
    let shape = data
        .shape
        .iter()
        .map(|&n| usize::try_from(n))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|_| invalid("an array dimension does not fit this platform's index"))?;
    fn shaped<'py, T: numpy::Element>(
        py: Python<'py>,
        shape: &[usize],
        v: Vec<T>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let a = ArrayD::from_shape_vec(IxDyn(shape), v)
            .map_err(|e| invalid(format!("array of shape {shape:?}: {e}")))?;
        Ok(a.into_pyarray(py).into_any())
    }
    match data.values {
        Values::U8(v) => shaped(py, &shape, v),
        Values::U16(v) => shaped(py, &shape, v),
        Values::I64(v) => shaped(py, &shape, v),
        Values::F32(v) => shaped(py, &shape, v),
        Values::F64(v) => shaped(py, &shape, v),
    }
}
