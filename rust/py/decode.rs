//! Python bindings of the decoders (`decode.rs`). The Python side (`segconsist/io.py`) names
//! every frame for messages and turns the errors into `FrameReadError`: a `ValueError` here is
//! a file that cannot be read as labels, a `NotImplementedError` one that the Python readers
//! (Pillow, tifffile) may still read. The GIL is released while frames are decoded.

use std::fs::File;
use std::io::BufReader;
use std::path::PathBuf;
use std::sync::Mutex;

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::{PyString, PyTuple};

use super::error::{Error, Result};
use super::kernel::to_python;
use super::{slice, threads_arg};
use crate::decode::{
    count_files, read_stack, CountOptions, Item, Pixels, Tiff, DEFAULT_MAX_PIXELS,
};

fn items(paths: Vec<PathBuf>, pages: Vec<Option<usize>>, wheres: Vec<String>) -> Result<Vec<Item>> {
    if paths.len() != pages.len() || paths.len() != wheres.len() {
        return Err(Error::Value(format!(
            "{} paths, {} pages and {} names",
            paths.len(),
            pages.len(),
            wheres.len()
        )));
    }
    Ok(paths
        .into_iter()
        .zip(pages)
        .zip(wheres)
        .map(|((path, page), at)| Item { path, page, at })
        .collect())
}

/// decode_frames(paths, pages, wheres, threads, max_pixels=DEFAULT_MAX_PIXELS) -> ndarray (T, H, W)
///
/// Decode frame files (page None) or pages of TIFF stacks into one stack, in the dtype that
/// holds every frame's; `wheres[k]` names frame k in messages. A frame of more than
/// `max_pixels` pixels is refused before anything is allocated for it.
#[pyfunction]
#[pyo3(signature = (paths, pages, wheres, threads, max_pixels=DEFAULT_MAX_PIXELS))]
fn decode_frames<'py>(
    py: Python<'py>,
    paths: Vec<PathBuf>,
    pages: Vec<Option<usize>>,
    wheres: Vec<String>,
    threads: usize,
    max_pixels: usize,
) -> Result<Bound<'py, PyAny>> {
    let items = items(paths, pages, wheres)?;
    let threads = threads_arg(threads)?;
    let stack = py.detach(|| read_stack(&items, threads, max_pixels))?;
    to_numpy(py, stack.pixels, &[stack.frames, stack.height, stack.width])
}

fn to_numpy<'py>(py: Python<'py>, pixels: Pixels, dims: &[usize]) -> Result<Bound<'py, PyAny>> {
    macro_rules! array {
        ($v:expr) => {
            PyArray1::from_vec(py, $v).reshape(dims)?.into_any()
        };
    }
    Ok(match pixels {
        Pixels::U8(v) => array!(v),
        Pixels::I8(v) => array!(v),
        Pixels::U16(v) => array!(v),
        Pixels::I16(v) => array!(v),
        Pixels::U32(v) => array!(v),
        Pixels::I32(v) => array!(v),
        Pixels::I64(v) => array!(v),
    })
}

/// decode_count(paths_a, pages_a, wheres_a, paths_b, pages_b, wheres_b, ignore_a, ignore_b,
///              mask, threads, shape=None, edge=None, max_pixels=DEFAULT_MAX_PIXELS)
///
/// Decode frame files (page None) or pages of TIFF stacks pair by pair and count each pair's
/// contingency table; no frame reaches Python. Every frame must have `shape` (height, width)
/// if given. Returns (the kernel's FrameTables with labels as int64, dtype code of A, of B,
/// touching): with `edge` (flat pixel indices), `touching` is a bool array along the
/// concatenated labels of A, true where the label is at an edge pixel of its frame; else None.
#[pyfunction]
#[pyo3(signature = (
    paths_a, pages_a, wheres_a, paths_b, pages_b, wheres_b, ignore_a, ignore_b, mask, threads,
    shape=None, edge=None, max_pixels=DEFAULT_MAX_PIXELS
))]
#[allow(clippy::too_many_arguments)]
fn decode_count<'py>(
    py: Python<'py>,
    paths_a: Vec<PathBuf>,
    pages_a: Vec<Option<usize>>,
    wheres_a: Vec<String>,
    paths_b: Vec<PathBuf>,
    pages_b: Vec<Option<usize>>,
    wheres_b: Vec<String>,
    ignore_a: Vec<i64>,
    ignore_b: Vec<i64>,
    mask: Option<PyReadonlyArrayDyn<'py, bool>>,
    threads: usize,
    shape: Option<(usize, usize)>,
    edge: Option<Vec<usize>>,
    max_pixels: usize,
) -> Result<Bound<'py, PyTuple>> {
    let a = items(paths_a, pages_a, wheres_a)?;
    let b = items(paths_b, pages_b, wheres_b)?;
    let threads = threads_arg(threads)?;
    let mask = mask.as_ref().map(|m| slice(m, "mask")).transpose()?;
    let options = CountOptions {
        ignore_a: &ignore_a,
        ignore_b: &ignore_b,
        mask,
        threads,
        shape,
        edge: edge.as_deref(),
        max_pixels: Some(max_pixels),
    };
    let counted = py.detach(|| count_files(&a, &b, &options))?;
    let touching = match edge {
        Some(_) => {
            let flat: Vec<bool> = counted.touching.into_iter().flatten().collect();
            PyArray1::from_vec(py, flat).into_any()
        }
        None => py.None().into_bound(py),
    };
    let tables = Bound::new(py, to_python(py, counted.tables))?;
    Ok(PyTuple::new(
        py,
        [
            tables.into_any(),
            PyString::new(py, &counted.kind_a.code()).into_any(),
            PyString::new(py, &counted.kind_b.code()).into_any(),
            touching,
        ],
    )?)
}

/// TiffPages(path, where, max_pixels=DEFAULT_MAX_PIXELS): an open TIFF whose pages are decoded
/// one at a time, in any order; the chain of pages is walked once, not once per page.
#[pyclass(frozen)]
struct TiffPages {
    tiff: Mutex<Tiff<BufReader<File>>>,
}

#[pymethods]
impl TiffPages {
    #[new]
    #[pyo3(signature = (path, at, max_pixels=DEFAULT_MAX_PIXELS))]
    fn new(path: PathBuf, at: &str, max_pixels: usize) -> Result<Self> {
        let tiff = Tiff::open(&path, max_pixels).map_err(|p| p.at(at, false))?;
        Ok(TiffPages {
            tiff: Mutex::new(tiff),
        })
    }

    /// read(page, where) -> ndarray (H, W)
    fn read<'py>(&self, py: Python<'py>, page: usize, at: &str) -> Result<Bound<'py, PyAny>> {
        let frame = py.detach(|| {
            let mut tiff = self.tiff.lock().unwrap_or_else(|e| e.into_inner());
            tiff.page(page).map_err(|p| p.at(at, true))
        });
        let frame = frame?;
        to_numpy(py, frame.pixels, &[frame.height, frame.width])
    }
}

/// Adds the decoders to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<TiffPages>()?;
    m.add_function(wrap_pyfunction!(decode_frames, m)?)?;
    m.add_function(wrap_pyfunction!(decode_count, m)?)?;
    m.add("DEFAULT_MAX_PIXELS", DEFAULT_MAX_PIXELS)?;
    Ok(())
}
