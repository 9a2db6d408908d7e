//! `WrenchModel`: F = K·ΔL + b (+ the quadratic term) from a model file `fingereye calibrate fit` wrote.

use std::path::PathBuf;

use fingereye_sense::wrench::WrenchModel;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;

use crate::error::{invalid, to_py};

/// A calibrated wrench model: `wrench(delta_l)` gives F = [fx, fy, fz, τx, τy, τz] (N, N·m) in the
/// plate frame for ΔL = [δx, δy, δz, δθx, δθy, δθz] (m, rad).
#[pyclass(name = "WrenchModel", module = "fingereye", frozen)]
pub struct PyWrenchModel {
    model: WrenchModel,
}

#[pymethods]
impl PyWrenchModel {
    /// Loads and validates a wrench-model TOML file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let model = WrenchModel::load(&path).map_err(|e| to_py(&e))?;
        Ok(Self { model })
    }

    /// The built-in reference plate (the twin's and simulated calibration's ground truth).
    #[staticmethod]
    fn reference() -> Self {
        Self {
            model: WrenchModel::reference(),
        }
    }

    /// The wrench of one deformation: six numbers (m, rad; an array or a sequence) in, a length-6 array
    /// (N, N·m) out.
    fn wrench<'py>(
        &self,
        py: Python<'py>,
        delta_l: Vec<f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let dl: [f64; 6] = delta_l.as_slice().try_into().map_err(|_| {
            invalid(format!(
                "delta_l has {} elements, not 6: it is [δx, δy, δz, δθx, δθy, δθz] (m, rad)",
                delta_l.len()
            ))
        })?;
        Ok(Array1::from(self.model.predict(&dl).to_vec()).into_pyarray(py))
    }

    /// Stiffness K (rows fx … τz, columns δx … δθz; N/m, N/rad, N·m/m, N·m/rad by block), 6×6.
    #[getter]
    fn k<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let k = &self.model.k;
        Array2::from_shape_fn((6, 6), |(i, j)| k[(i, j)]).into_pyarray(py)
    }

    /// Offset b (N, N·m): the wrench read at zero deformation.
    #[getter]
    fn b<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from(self.model.b.iter().copied().collect::<Vec<_>>()).into_pyarray(py)
    }

    /// Whether the model has the quadratic term.
    #[getter]
    fn is_quadratic(&self) -> bool {
        self.model.q.is_some()
    }

    /// The model as the TOML text `load` reads.
    fn to_toml(&self) -> PyResult<String> {
        self.model.to_toml_string().map_err(|e| to_py(&e))
    }
}
