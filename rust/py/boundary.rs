//! Python bindings of the boundary counts (`segconsist/compat/davis.py` is the caller).
//! The wrapper has validated shapes and brought the label images to one unsigned
//! dtype; this layer borrows the frames, releases the GIL for the whole count and
//! returns one flat int64 array. Whatever still goes wrong is a Python exception.

use std::path::PathBuf;

use numpy::{Element, PyArray1, PyArrayMethods, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use super::error::{Error, Result};
use super::{slice, threads_arg};
use crate::boundary::{
    boundary_counts, png_largest_labels, png_pair_counts, Frame, PngPair, StructuringElement,
};
use crate::decode::DEFAULT_MAX_PIXELS;
use crate::table::Label;

fn slices<'a, T: Element>(
    items: &'a [PyReadonlyArrayDyn<'_, T>],
    what: &str,
) -> Result<Vec<&'a [T]>> {
    items
        .iter()
        .enumerate()
        .map(|(f, x)| slice(x, &format!("{what} frame {f}")))
        .collect()
}

fn labels<T: TryFrom<u64>>(values: &[u64], what: &str) -> Result<Vec<T>> {
    values
        .iter()
        .map(|&v| {
            T::try_from(v).map_err(|_| {
                Error::Value(format!("{what}: label {v} does not fit the image dtype"))
            })
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn run<'py, T>(
    py: Python<'py>,
    a: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    void: Option<&Bound<'py, PyAny>>,
    shape: (usize, usize),
    pairs: (Vec<u64>, Vec<u64>),
    element: &StructuringElement,
    threads: usize,
) -> Result<Bound<'py, PyArray1<i64>>>
where
    T: Element + Label + TryFrom<u64>,
{
    let a: Vec<PyReadonlyArrayDyn<'py, T>> = a.extract()?;
    let b: Vec<PyReadonlyArrayDyn<'py, T>> = b.extract()?;
    let void: Option<Vec<PyReadonlyArrayDyn<'py, bool>>> = void.map(|v| v.extract()).transpose()?;
    let (sa, sb) = (slices(&a, "a")?, slices(&b, "b")?);
    let sv = void.as_ref().map(|v| slices(v, "void")).transpose()?;
    if sa.len() != sb.len() || sv.as_ref().is_some_and(|v| v.len() != sa.len()) {
        return Err(Error::Value(format!(
            "{} frames of a, {} of b and {} void masks: the counts must match",
            sa.len(),
            sb.len(),
            sv.as_ref().map_or(sa.len(), |v| v.len())
        )));
    }
    let frames: Vec<Frame<'_, T>> = (0..sa.len())
        .map(|f| Frame {
            a: sa[f],
            b: sb[f],
            void: sv.as_ref().map(|v| v[f]),
        })
        .collect();
    let pairs_a: Vec<T> = labels(&pairs.0, "pairs_a")?;
    let pairs_b: Vec<T> = labels(&pairs.1, "pairs_b")?;
    let counts = py.detach(|| {
        boundary_counts(
            &frames, shape.0, shape.1, &pairs_a, &pairs_b, element, threads,
        )
    })?;
    let flat: Vec<i64> = counts
        .iter()
        .flatten()
        .flat_map(|c| [c.n_a, c.n_b, c.matched_a, c.matched_b])
        .map(|v| v as i64)
        .collect();
    Ok(PyArray1::from_vec(py, flat))
}

/// boundary_counts(dtype, a, b, void, height, width, pairs_a, pairs_b, rows, threads)
///
/// For every frame (lists `a`, `b` of C-contiguous H×W label images of the unsigned
/// dtype named by `dtype`, `void` None or a list of bool masks) and every pair
/// `(pairs_a[i], pairs_b[i])`: boundary pixels of A's mask, of B's mask, those of A
/// with a B boundary pixel at one of the element's offsets, and the reverse. The
/// element is a list of rows `(dy, lo, hi)`. Returns int64 of length T * P * 4.
#[pyfunction]
#[pyo3(name = "boundary_counts")]
#[allow(clippy::too_many_arguments)]
fn py_boundary_counts<'py>(
    py: Python<'py>,
    dtype: &str,
    a: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    void: Option<&Bound<'py, PyAny>>,
    height: usize,
    width: usize,
    pairs_a: Vec<u64>,
    pairs_b: Vec<u64>,
    rows: Vec<(i64, i64, i64)>,
    threads: usize,
) -> Result<Bound<'py, PyArray1<i64>>> {
    let threads = threads_arg(threads)?;
    let element = StructuringElement::new(rows).map_err(Error::Value)?;
    let shape = (height, width);
    let pairs = (pairs_a, pairs_b);
    match dtype {
        "u8" => run::<u8>(py, a, b, void, shape, pairs, &element, threads),
        "u16" => run::<u16>(py, a, b, void, shape, pairs, &element, threads),
        "u32" => run::<u32>(py, a, b, void, shape, pairs, &element, threads),
        "u64" => run::<u64>(py, a, b, void, shape, pairs, &element, threads),
        other => Err(Error::Type(format!(
            "unsupported label dtype code {other:?} (u8, u16, u32 or u64)"
        ))),
    }
}

/// png_pair_counts(paths_a, paths_b, wheres_a, wheres_b, height, width, pairs_a, pairs_b,
///                 rows, threads, max_pixels=DEFAULT_MAX_PIXELS) -> (counts, largest_a)
///
/// Frame t is the PNGs `paths_a[t]` and `paths_b[t]` (named `wheres_a[t]`, `wheres_b[t]` in
/// messages), each decoded and counted by one worker, the GIL released: for every pair, the
/// four boundary counts of `boundary_counts` then the pixels in both masks, in A's and in
/// B's, as int64 of length T * P * 7, and the largest label of each A frame (int64, T).
/// A file that cannot be read, is not an 8- or 16-bit label PNG of height × width, or a
/// label that no pixel can hold, is an error (`ValueError` or `NotImplementedError`).
#[pyfunction]
#[pyo3(name = "png_pair_counts")]
#[pyo3(signature = (
    paths_a, paths_b, wheres_a, wheres_b, height, width, pairs_a, pairs_b, rows, threads,
    max_pixels=DEFAULT_MAX_PIXELS
))]
#[allow(clippy::too_many_arguments)]
fn py_png_pair_counts<'py>(
    py: Python<'py>,
    paths_a: Vec<PathBuf>,
    paths_b: Vec<PathBuf>,
    wheres_a: Vec<String>,
    wheres_b: Vec<String>,
    height: usize,
    width: usize,
    pairs_a: Vec<u64>,
    pairs_b: Vec<u64>,
    rows: Vec<(i64, i64, i64)>,
    threads: usize,
    max_pixels: usize,
) -> Result<Bound<'py, PyTuple>> {
    let n = paths_a.len();
    if [paths_b.len(), wheres_a.len(), wheres_b.len()] != [n; 3] {
        return Err(Error::Value(format!(
            "{n} paths of A, {} of B and {} and {} names: one each per frame",
            paths_b.len(),
            wheres_a.len(),
            wheres_b.len()
        )));
    }
    let threads = threads_arg(threads)?;
    let element = StructuringElement::new(rows).map_err(Error::Value)?;
    let frames: Vec<PngPair<'_>> = (0..n)
        .map(|t| PngPair {
            a: &paths_a[t],
            b: &paths_b[t],
            at_a: &wheres_a[t],
            at_b: &wheres_b[t],
        })
        .collect();
    let counted = py.detach(|| {
        png_pair_counts(
            &frames,
            (height, width),
            &pairs_a,
            &pairs_b,
            &element,
            threads,
            max_pixels,
        )
    })?;
    let flat: Vec<i64> = counted
        .iter()
        .flat_map(|fc| fc.boundary.iter().zip(&fc.region))
        .flat_map(|(c, r)| {
            [
                c.n_a,
                c.n_b,
                c.matched_a,
                c.matched_b,
                r.both,
                r.area_a,
                r.area_b,
            ]
        })
        .map(|v| v as i64)
        .collect();
    let largest: Vec<i64> = counted.iter().map(|fc| fc.largest_a as i64).collect();
    Ok(PyTuple::new(
        py,
        [
            PyArray1::from_vec(py, flat).into_any(),
            PyArray1::from_vec(py, largest).into_any(),
        ],
    )?)
}

/// png_largest_labels(paths, wheres, skip, threads, max_pixels=DEFAULT_MAX_PIXELS) -> ndarray
///
/// Height, width and largest label other than `skip` (0 when none) of each PNG, as int64
/// (N, 3), with the checks and errors of `png_pair_counts`.
#[pyfunction]
#[pyo3(name = "png_largest_labels")]
#[pyo3(signature = (paths, wheres, skip, threads, max_pixels=DEFAULT_MAX_PIXELS))]
fn py_png_largest_labels<'py>(
    py: Python<'py>,
    paths: Vec<PathBuf>,
    wheres: Vec<String>,
    skip: u64,
    threads: usize,
    max_pixels: usize,
) -> Result<Bound<'py, PyAny>> {
    if paths.len() != wheres.len() {
        return Err(Error::Value(format!(
            "{} paths and {} names: one name per path",
            paths.len(),
            wheres.len()
        )));
    }
    let threads = threads_arg(threads)?;
    let files: Vec<(&std::path::Path, &str)> = paths
        .iter()
        .zip(&wheres)
        .map(|(p, w)| (p.as_path(), w.as_str()))
        .collect();
    let found = py.detach(|| png_largest_labels(&files, skip, threads, max_pixels))?;
    let flat: Vec<i64> = found
        .iter()
        .flat_map(|l| [l.height as i64, l.width as i64, l.largest as i64])
        .collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([found.len(), 3])?
        .into_any())
}

/// Adds this file's functions to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(py_boundary_counts, m)?)?;
    m.add_function(wrap_pyfunction!(py_png_pair_counts, m)?)?;
    m.add_function(wrap_pyfunction!(py_png_largest_labels, m)?)
}
