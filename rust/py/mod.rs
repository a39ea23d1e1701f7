//! The Python bindings, built only with the `python` feature (which maturin enables);
//! `lib.rs` registers each module's functions and classes in `segconsist._core`.
//!
//! - `kernel`: the contingency tables of frame pairs, and `FrameTables`, the tables as
//!   numpy arrays (which `decode` returns too);
//! - `decode`: PNG and TIFF frames decoded, or decoded and counted;
//! - `boundary`: the boundary counts behind the DAVIS F measure;
//! - `error`: the one error type and its conversion to a Python exception.
//!
//! The Python wrappers have validated shapes, dtypes and thread counts; this layer borrows
//! the arrays, releases the GIL while the kernels run and builds numpy arrays from the
//! results. Whatever still goes wrong becomes a Python exception, never a panic.

pub mod boundary;
pub mod decode;
pub mod error;
pub mod kernel;

use numpy::{Element, PyReadonlyArrayDyn};

use crate::parallel::check_threads;
use error::{Error, Result};

/// `threads` checked against the crate's one bound (a `ValueError` outside it).
fn threads_arg(threads: usize) -> Result<usize> {
    Ok(check_threads(threads)?)
}

/// The pixels of a C-contiguous array; `what` names it in the error.
fn slice<'a, T: Element>(arr: &'a PyReadonlyArrayDyn<'_, T>, what: &str) -> Result<&'a [T]> {
    arr.as_slice()
        .map_err(|_| Error::Value(format!("{what} must be C-contiguous")))
}
