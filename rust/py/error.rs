//! The one error type of the bindings and its one conversion into a Python exception.
//!
//! Every binding returns [`Result`]; the kernels' errors convert into [`Error`] with `?`, and
//! pyo3 raises it through `From<Error> for PyErr`, so each kind of failure is the same
//! Python exception whichever binding met it.

use pyo3::exceptions::{
    PyKeyboardInterrupt, PyNotImplementedError, PyRuntimeError, PyTypeError, PyValueError,
};
use pyo3::PyErr;

use crate::boundary::BoundaryError;
use crate::decode::DecodeError;
use crate::parallel::Error as ParallelError;

/// Whatever can go wrong at the boundary between Python and the kernels.
#[derive(Debug)]
pub enum Error {
    /// A bad argument, or a file that cannot be read as labels: `ValueError`.
    Value(String),
    /// A label dtype the call does not take: `TypeError`.
    Type(String),
    /// A file the Python readers (Pillow, tifffile) may still read: `NotImplementedError`.
    Unsupported(String),
    /// The system refused a worker thread: `RuntimeError`.
    System(String),
    /// An exception Python raised already (a failed conversion, a signal handler's).
    Python(PyErr),
}

/// What every binding returns.
pub type Result<T> = std::result::Result<T, Error>;

impl From<PyErr> for Error {
    fn from(e: PyErr) -> Self {
        Error::Python(e)
    }
}

impl From<ParallelError> for Error {
    fn from(e: ParallelError) -> Self {
        match e {
            ParallelError::Threads(_) => Error::Value(e.to_string()),
            ParallelError::Spawn { .. } => Error::System(e.to_string()),
            // The kernel binding raises the signal handler's own exception; a call
            // stopped without one is a Ctrl-C.
            ParallelError::Interrupted => {
                Error::Python(PyKeyboardInterrupt::new_err("interrupted"))
            }
        }
    }
}

impl From<DecodeError> for Error {
    fn from(e: DecodeError) -> Self {
        if e.unsupported {
            Error::Unsupported(e.message)
        } else {
            Error::Value(e.message)
        }
    }
}

impl From<BoundaryError> for Error {
    fn from(e: BoundaryError) -> Self {
        match e {
            BoundaryError::Parallel(p) => p.into(),
            BoundaryError::Decode(d) => d.into(),
            other => Error::Value(other.to_string()),
        }
    }
}

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        match e {
            Error::Value(m) => PyValueError::new_err(m),
            Error::Type(m) => PyTypeError::new_err(m),
            Error::Unsupported(m) => PyNotImplementedError::new_err(m),
            Error::System(m) => PyRuntimeError::new_err(m),
            Error::Python(e) => e,
        }
    }
}
