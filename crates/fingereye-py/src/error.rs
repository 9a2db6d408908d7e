//! The one Python exception the bindings raise, and the conversion of library errors into it.

use pyo3::exceptions::{PyException, PyValueError};
use pyo3::PyErr;

pyo3::create_exception!(
    fingereye,
    FingerEyeError,
    PyException,
    "A FingerEye library error (bad input file, image of the wrong size, unknown array key, ...); the message carries the whole cause chain."
);

/// The error with its whole `source()` chain, outermost first, as Python shows one message.
pub(crate) fn to_py(err: &(dyn std::error::Error + 'static)) -> PyErr {
    let mut text = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    FingerEyeError::new_err(text)
}

/// A bad argument (an array of the wrong shape, a negative index), raised as Python's `ValueError`.
pub(crate) fn invalid(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}
