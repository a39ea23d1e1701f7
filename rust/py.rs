//! Python bindings. The Python wrapper (`segconsist/overlap.py`) has already
//! validated shapes, dtypes and thread counts and brought both images to one
//! C-contiguous, native-order label dtype; this layer borrows the arrays, releases
//! the GIL for the whole computation and builds numpy arrays from the results.
//! Whatever still goes wrong becomes a Python exception, never a panic.

use numpy::{Element, PyArray1, PyReadonlyArrayDyn};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::parallel::{contingency_frames, FramePair};
use crate::table::{Contingency, Label};

/// Everything that can go wrong at the boundary, mapped to Python once.
enum Error {
    Value(String),
    Type(String),
}

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        match e {
            Error::Value(m) => PyValueError::new_err(m),
            Error::Type(m) => PyTypeError::new_err(m),
        }
    }
}

fn slice<'a, T: Element>(arr: &'a PyReadonlyArrayDyn<'_, T>, what: &str) -> Result<&'a [T], Error> {
    arr.as_slice()
        .map_err(|_| Error::Value(format!("{what} must be C-contiguous")))
}

/// Cut the listed arrays into frames of `frame_len` pixels; item `i` holds
/// `frames_per_item[i]` frames.
fn cut<'a, T: Element>(
    items: &'a [PyReadonlyArrayDyn<'_, T>],
    frames_per_item: &[usize],
    frame_len: usize,
    what: &str,
) -> Result<Vec<&'a [T]>, Error> {
    if items.len() != frames_per_item.len() {
        return Err(Error::Value(format!(
            "{what}: {} arrays for {} frame counts",
            items.len(),
            frames_per_item.len()
        )));
    }
    let mut out = Vec::new();
    for (k, (item, &nf)) in items.iter().zip(frames_per_item).enumerate() {
        let s = slice(item, what)?;
        if nf.checked_mul(frame_len) != Some(s.len()) {
            return Err(Error::Value(format!(
                "{what} item {k} holds {} pixels, expected {nf} frames of {frame_len}",
                s.len()
            )));
        }
        for f in 0..nf {
            out.push(&s[f * frame_len..(f + 1) * frame_len]);
        }
    }
    Ok(out)
}

#[allow(clippy::too_many_arguments)]
fn run<'py, T: Label + Element + for<'a> FromPyObject<'a, 'py>>(
    py: Python<'py>,
    a: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    frames_per_item: Vec<usize>,
    frame_len: usize,
    masks: Option<&Bound<'py, PyAny>>,
    ignore_a: Vec<T>,
    ignore_b: Vec<T>,
    threads: usize,
) -> PyResult<Bound<'py, PyTuple>> {
    let a: Vec<PyReadonlyArrayDyn<'py, T>> = a.extract()?;
    let b: Vec<PyReadonlyArrayDyn<'py, T>> = b.extract()?;
    let masks: Option<Vec<PyReadonlyArrayDyn<'py, bool>>> =
        masks.map(|m| m.extract()).transpose()?;
    let a_frames = cut(&a, &frames_per_item, frame_len, "a")?;
    let b_frames = cut(&b, &frames_per_item, frame_len, "b")?;
    let n = a_frames.len();
    // A mask is either one frame shared by all frames or laid out like the labels.
    let mask_frames: Vec<Option<&[bool]>> = match &masks {
        None => vec![None; n],
        Some(m) if m.len() == 1 && slice(&m[0], "mask")?.len() == frame_len => {
            vec![Some(slice(&m[0], "mask")?); n]
        }
        Some(m) => cut(m, &frames_per_item, frame_len, "mask")?
            .into_iter()
            .map(Some)
            .collect(),
    };
    let pairs: Vec<FramePair<'_, T>> = (0..n)
        .map(|f| FramePair {
            a: a_frames[f],
            b: b_frames[f],
            mask: mask_frames[f],
        })
        .collect();
    let (mut ignore_a, mut ignore_b) = (ignore_a, ignore_b);
    ignore_a.sort_unstable();
    ignore_b.sort_unstable();
    let tables = py.detach(|| contingency_frames(&pairs, &ignore_a, &ignore_b, threads));
    to_python(py, tables)
}

/// Concatenate per-frame tables into flat arrays with offsets, indices global.
pub(crate) fn to_python<'py, T: Label + Element>(
    py: Python<'py>,
    tables: Vec<Contingency<T>>,
) -> PyResult<Bound<'py, PyTuple>> {
    let n_pairs: usize = tables.iter().map(|t| t.counts.len()).sum();
    let n_a: usize = tables.iter().map(|t| t.labels_a.len()).sum();
    let n_b: usize = tables.iter().map(|t| t.labels_b.len()).sum();
    let mut pairs_a = Vec::with_capacity(n_pairs);
    let mut pairs_b = Vec::with_capacity(n_pairs);
    let mut counts: Vec<i64> = Vec::with_capacity(n_pairs);
    let mut index_a: Vec<i64> = Vec::with_capacity(n_pairs);
    let mut index_b: Vec<i64> = Vec::with_capacity(n_pairs);
    let mut labels_a = Vec::with_capacity(n_a);
    let mut areas_a: Vec<i64> = Vec::with_capacity(n_a);
    let mut labels_b = Vec::with_capacity(n_b);
    let mut areas_b: Vec<i64> = Vec::with_capacity(n_b);
    let mut pair_offsets: Vec<i64> = vec![0];
    let mut off_a: Vec<i64> = vec![0];
    let mut off_b: Vec<i64> = vec![0];
    for t in tables {
        let (base_a, base_b) = (labels_a.len() as i64, labels_b.len() as i64);
        pairs_a.extend_from_slice(&t.pairs_a);
        pairs_b.extend_from_slice(&t.pairs_b);
        counts.extend(t.counts.iter().map(|&c| c as i64));
        index_a.extend(t.index_a.iter().map(|&i| base_a + i as i64));
        index_b.extend(t.index_b.iter().map(|&i| base_b + i as i64));
        labels_a.extend_from_slice(&t.labels_a);
        areas_a.extend(t.areas_a.iter().map(|&c| c as i64));
        labels_b.extend_from_slice(&t.labels_b);
        areas_b.extend(t.areas_b.iter().map(|&c| c as i64));
        pair_offsets.push(pairs_a.len() as i64);
        off_a.push(labels_a.len() as i64);
        off_b.push(labels_b.len() as i64);
    }
    PyTuple::new(
        py,
        [
            PyArray1::from_vec(py, pairs_a).into_any(),
            PyArray1::from_vec(py, pairs_b).into_any(),
            PyArray1::from_vec(py, counts).into_any(),
            PyArray1::from_vec(py, index_a).into_any(),
            PyArray1::from_vec(py, index_b).into_any(),
            PyArray1::from_vec(py, pair_offsets).into_any(),
            PyArray1::from_vec(py, labels_a).into_any(),
            PyArray1::from_vec(py, areas_a).into_any(),
            PyArray1::from_vec(py, off_a).into_any(),
            PyArray1::from_vec(py, labels_b).into_any(),
            PyArray1::from_vec(py, areas_b).into_any(),
            PyArray1::from_vec(py, off_b).into_any(),
        ],
    )
}

/// contingency_frames(dtype, a, b, frames_per_item, frame_len, masks, ignore_a, ignore_b, threads)
///
/// Tables of every frame pair. `a` and `b` are lists of C-contiguous arrays of the
/// label dtype named by `dtype` ("u8", "i16", ...); item i holds frames_per_item[i]
/// frames of frame_len pixels. Returns a 12-tuple of flat arrays (see overlap.py).
#[pyfunction]
#[pyo3(name = "contingency_frames")]
#[allow(clippy::too_many_arguments)]
fn py_contingency_frames<'py>(
    py: Python<'py>,
    dtype: &str,
    a: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    frames_per_item: Vec<usize>,
    frame_len: usize,
    masks: Option<&Bound<'py, PyAny>>,
    ignore_a: &Bound<'py, PyAny>,
    ignore_b: &Bound<'py, PyAny>,
    threads: usize,
) -> PyResult<Bound<'py, PyTuple>> {
    if threads == 0 {
        return Err(Error::Value("threads must be at least 1".into()).into());
    }
    macro_rules! dispatch {
        ($($name:literal => $t:ty),*) => {
            match dtype {
                $($name => run::<$t>(py, a, b, frames_per_item, frame_len, masks,
                                     ignore_a.extract()?, ignore_b.extract()?, threads),)*
                other => Err(Error::Type(format!("unsupported label dtype code {other:?}")).into()),
            }
        };
    }
    dispatch!("u8" => u8, "i8" => i8, "u16" => u16, "i16" => i16,
              "u32" => u32, "i32" => i32, "u64" => u64, "i64" => i64)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(py_contingency_frames, m)?)?;
    crate::py_decode::register(m)?;
    crate::py_boundary::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
