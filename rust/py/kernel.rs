//! Python bindings of the kernel (`parallel.rs`). The Python wrapper
//! (`segconsist/overlap.py`) has already validated shapes, dtypes and thread counts and
//! brought both images to one C-contiguous, native-order label dtype; this layer borrows
//! the arrays, releases the GIL for the whole computation and builds numpy arrays from the
//! results.

use numpy::{Element, PyArray1, PyReadonlyArrayDyn};
use pyo3::prelude::*;

use std::time::{Duration, Instant};

use super::error::{Error, Result};
use super::{slice, threads_arg};
use crate::parallel::{contingency_frames_with, Counted, Error as KernelError, FramePair};
use crate::strategy::Strategy;
use crate::table::{huge_vec, Contingency, Label};

/// How often a long call looks at Python's signals.
const SIGNAL_EVERY: Duration = Duration::from_millis(20);

/// Cut the listed arrays into frames of `frame_len` pixels; item `i` holds
/// `frames_per_item[i]` frames.
fn cut<'a, T: Element>(
    items: &'a [PyReadonlyArrayDyn<'_, T>],
    frames_per_item: &[usize],
    frame_len: usize,
    what: &str,
) -> Result<Vec<&'a [T]>> {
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
    strategy: Strategy,
) -> Result<FrameTables> {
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
    // Ctrl-C (or any signal handler that raises) stops the call: the calling worker
    // looks at Python's signals between units, at most every few milliseconds.
    let mut signal: Option<PyErr> = None;
    let mut last_check = Instant::now();
    let mut interrupted = || {
        if last_check.elapsed() < SIGNAL_EVERY {
            return false;
        }
        last_check = Instant::now();
        match Python::attach(|py| py.check_signals()) {
            Ok(()) => false,
            Err(e) => {
                signal = Some(e);
                true
            }
        }
    };
    let tables = py.detach(|| {
        contingency_frames_with(
            &pairs,
            &ignore_a,
            &ignore_b,
            threads,
            strategy,
            &mut interrupted,
        )
    });
    match tables {
        Ok(counted) => Ok(counted_to_python(py, counted)),
        // The signal handler's own exception, if it raised one.
        Err(KernelError::Interrupted) => {
            Err(signal.map_or(KernelError::Interrupted.into(), Error::Python))
        }
        Err(e) => Err(e.into()),
    }
}

/// The tables of every frame of one kernel call, as flat numpy arrays: `P` pairs,
/// `A` labels of A and `B` labels of B over `T` frames. Pairs, labels and indices
/// are frame after frame; indices are global (into the concatenated labels).
#[pyclass(frozen, get_all, module = "segconsist._core")]
pub struct FrameTables {
    /// (P,) label dtype: the A label of each pair, sorted by (a, b) within a frame.
    pairs_a: Py<PyAny>,
    /// (P,) label dtype: the B label of each pair.
    pairs_b: Py<PyAny>,
    /// (P,) int64: pixels of each pair.
    intersections: Py<PyAny>,
    /// (P,) int64: position of each pair's A label in `labels_a`.
    index_a: Py<PyAny>,
    /// (P,) int64: position of each pair's B label in `labels_b`.
    index_b: Py<PyAny>,
    /// (T + 1,) int64: frame t's pairs are `pair_offsets[t]..pair_offsets[t + 1]`.
    pair_offsets: Py<PyAny>,
    /// (A,) label dtype: each frame's sorted labels of A.
    labels_a: Py<PyAny>,
    /// (A,) int64: pixels of each label of A.
    areas_a: Py<PyAny>,
    /// (T + 1,) int64: offsets of each frame's labels in `labels_a`.
    label_offsets_a: Py<PyAny>,
    /// (B,) label dtype: each frame's sorted labels of B.
    labels_b: Py<PyAny>,
    /// (B,) int64: pixels of each label of B.
    areas_b: Py<PyAny>,
    /// (T + 1,) int64: offsets of each frame's labels in `labels_b`.
    label_offsets_b: Py<PyAny>,
    /// T names of the strategy that counted each frame ("runs", "dense", "sort"), or None
    /// where the caller did not say.
    strategies: Py<PyAny>,
}

#[pymethods]
impl FrameTables {
    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let len = |x: &Py<PyAny>| x.bind(py).len();
        Ok(format!(
            "FrameTables({} frames, {} pairs, {} labels of A, {} of B)",
            len(&self.pair_offsets)? - 1,
            len(&self.intersections)?,
            len(&self.labels_a)?,
            len(&self.labels_b)?
        ))
    }
}

/// `to_python` with each frame's strategy named.
fn counted_to_python<T: Label + Element>(py: Python<'_>, counted: Counted<T>) -> FrameTables {
    let names: Vec<&str> = counted.strategies.iter().map(|s| s.name()).collect();
    let mut out = to_python(py, counted.tables);
    out.strategies =
        pyo3::types::PyTuple::new(py, names).map_or_else(|_| py.None(), |t| t.into_any().unbind());
    out
}

/// One table as arrays, moving each vector into its array where the element type allows
/// and freeing each before the next is made: a table of 10^8 pairs does not exist twice.
fn one_to_python<T: Label + Element>(py: Python<'_>, t: Contingency<T>) -> FrameTables {
    fn array<E: Element>(py: Python<'_>, v: Vec<E>) -> Py<PyAny> {
        PyArray1::from_vec(py, v).into_any().unbind()
    }
    fn signed(py: Python<'_>, v: Vec<u64>) -> Py<PyAny> {
        // Counts fit i64 (no frame has 2^63 pixels): the same bits, reused in place.
        array(py, v.into_iter().map(|c| c as i64).collect::<Vec<i64>>())
    }
    let offsets = |n: usize| array(py, vec![0i64, n as i64]);
    let (p, na, nb) = (t.counts.len(), t.labels_a.len(), t.labels_b.len());
    FrameTables {
        pairs_a: array(py, t.pairs_a),
        pairs_b: array(py, t.pairs_b),
        intersections: signed(py, t.counts),
        index_a: array(py, t.index_a),
        index_b: array(py, t.index_b),
        pair_offsets: offsets(p),
        labels_a: array(py, t.labels_a),
        areas_a: signed(py, t.areas_a),
        label_offsets_a: offsets(na),
        labels_b: array(py, t.labels_b),
        areas_b: signed(py, t.areas_b),
        label_offsets_b: offsets(nb),
        strategies: py.None(),
    }
}

/// Concatenate per-frame tables into flat arrays with offsets, indices global.
pub(super) fn to_python<T: Label + Element>(
    py: Python<'_>,
    mut tables: Vec<Contingency<T>>,
) -> FrameTables {
    if tables.len() == 1 {
        return one_to_python(py, tables.pop().unwrap_or_default());
    }
    let n_pairs: usize = tables.iter().map(|t| t.counts.len()).sum();
    let n_a: usize = tables.iter().map(|t| t.labels_a.len()).sum();
    let n_b: usize = tables.iter().map(|t| t.labels_b.len()).sum();
    let mut pairs_a = huge_vec(n_pairs);
    let mut pairs_b = huge_vec(n_pairs);
    let mut counts: Vec<i64> = huge_vec(n_pairs);
    let mut index_a: Vec<i64> = huge_vec(n_pairs);
    let mut index_b: Vec<i64> = huge_vec(n_pairs);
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
        index_a.extend(t.index_a.iter().map(|&i| base_a + i));
        index_b.extend(t.index_b.iter().map(|&i| base_b + i));
        labels_a.extend_from_slice(&t.labels_a);
        areas_a.extend(t.areas_a.iter().map(|&c| c as i64));
        labels_b.extend_from_slice(&t.labels_b);
        areas_b.extend(t.areas_b.iter().map(|&c| c as i64));
        pair_offsets.push(pairs_a.len() as i64);
        off_a.push(labels_a.len() as i64);
        off_b.push(labels_b.len() as i64);
    }
    fn array<E: Element>(py: Python<'_>, v: Vec<E>) -> Py<PyAny> {
        PyArray1::from_vec(py, v).into_any().unbind()
    }
    FrameTables {
        pairs_a: array(py, pairs_a),
        pairs_b: array(py, pairs_b),
        intersections: array(py, counts),
        index_a: array(py, index_a),
        index_b: array(py, index_b),
        pair_offsets: array(py, pair_offsets),
        labels_a: array(py, labels_a),
        areas_a: array(py, areas_a),
        label_offsets_a: array(py, off_a),
        labels_b: array(py, labels_b),
        areas_b: array(py, areas_b),
        label_offsets_b: array(py, off_b),
        strategies: py.None(),
    }
}

/// contingency_frames(dtype, a, b, frames_per_item, frame_len, masks, ignore_a, ignore_b, threads,
///                    strategy="auto")
///
/// Tables of every frame pair. `a` and `b` are lists of C-contiguous arrays of the
/// label dtype named by `dtype` ("u8", "i16", ...); item i holds frames_per_item[i]
/// frames of frame_len pixels. `strategy` is "auto", "runs", "dense" or "sort". Returns the
/// tables of all frames as a `FrameTables`.
#[pyfunction]
#[pyo3(name = "contingency_frames", signature = (dtype, a, b, frames_per_item, frame_len, masks, ignore_a, ignore_b, threads, strategy = "auto"))]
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
    strategy: &str,
) -> Result<FrameTables> {
    let threads = threads_arg(threads)?;
    let strategy = Strategy::from_name(strategy).ok_or_else(|| {
        Error::Value(format!(
            "unknown strategy {strategy:?}: expected \"auto\", \"runs\", \"dense\" or \"sort\""
        ))
    })?;
    macro_rules! dispatch {
        ($($name:literal => $t:ty),*) => {
            match dtype {
                $($name => run::<$t>(py, a, b, frames_per_item, frame_len, masks,
                                     ignore_a.extract()?, ignore_b.extract()?, threads, strategy),)*
                other => Err(Error::Type(format!("unsupported label dtype code {other:?}"))),
            }
        };
    }
    dispatch!("u8" => u8, "i8" => i8, "u16" => u16, "i16" => i16,
              "u32" => u32, "i32" => i32, "u64" => u64, "i64" => i64)
}

/// Adds the kernel's function and its result class to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(py_contingency_frames, m)?)?;
    m.add_class::<FrameTables>()?;
    Ok(())
}
