//! Python bindings of FingerEye (the `fingereye` Python package): the plate sensor, the wrench model and
//! dataset reading, with NumPy arrays in and out.
//!
//! Every number comes from the same library code the `fingereye` CLI runs: its `PlateSensor` is
//! `fingereye_sense::PlateSensor` built from the same TOML files, so `process` on an image gives exactly
//! what `fingereye sense --json` prints for it (the package's pytest suite compares the two). Units are
//! SI throughout (metres, radians, newtons); images are 8-bit grey `(H, W)` or RGB `(H, W, 3)` arrays.

use pyo3::prelude::*;

mod dataset;
mod error;
mod sensor;
mod wrench;

/// The extension module, imported as `fingereye._native` and re-exported by `fingereye/__init__.py`.
#[pymodule(name = "_native")]
fn native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("FingerEyeError", m.py().get_type::<error::FingerEyeError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<sensor::PyPlateSensor>()?;
    m.add_class::<sensor::PyReading>()?;
    m.add_class::<wrench::PyWrenchModel>()?;
    m.add_class::<dataset::PyDataset>()?;
    m.add_function(wrap_pyfunction!(sensor::load_gray, m)?)?;
    Ok(())
}
