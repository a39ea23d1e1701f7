"""Drop-in for ``sklearn.metrics.cluster.contingency_matrix``.

Same arguments and numbers as scikit-learn 1.9 (``sklearn/metrics/cluster/_supervised.py``),
computed from :func:`segconsist.overlap` for integer labels.

Conventions of the original that are kept:

* rows are the sorted distinct values of ``labels_true``, columns those of
  ``labels_pred``: the matrix is dense only over the labels present, whatever their
  values (so ids >= 2**31 or sparse huge ids cost nothing extra);
* the counts are accumulated in ``dtype``, one sample at a time, as scipy does: a
  narrow integer dtype wraps around, float32 stops at 2**24 (``16777216 + 1`` rounds
  back to ``16777216``), bool says whether a pair occurs;
* ``eps`` is added to every cell (float result) and cannot be combined with
  ``sparse=True``; ``sparse=True`` returns CSR in scikit-learn's configured sparse
  interface (``csr_matrix`` unless ``sklearn.set_config(sparse_interface="sparray")``).

Beyond the original: label images of any shape are accepted (they are flattened; the
original accepts 1-D arrays only), and labels that are not integers (strings, floats)
are factorised first, as the original does for all labels.
"""

from __future__ import annotations

import sys

import numpy as np

from .. import overlap as _overlap

__all__ = ["contingency_matrix"]


def _codes(labels):
    """Integer labels as they are; anything else replaced by its rank among the values."""
    labels = np.asarray(labels).reshape(-1)
    if labels.dtype.kind in "biu":
        return labels
    _, codes = np.unique(labels, return_inverse=True)
    return codes.reshape(-1).astype(np.int64)


def _accumulate(counts, dtype):
    """The value scipy reaches by adding 1 in `dtype` `count` times."""
    dtype = np.dtype(dtype)
    if dtype.kind == "b":
        return counts > 0
    if dtype.kind in "fc":
        # Adding 1 is exact up to 2**(mantissa bits + 1); there it rounds back (ties to even).
        real = np.dtype(dtype.char.lower()) if dtype.kind == "c" else dtype
        limit = 2 ** (np.finfo(real).nmant + 1)
        return np.minimum(counts, limit).astype(dtype)
    return counts.astype(dtype)  # integers wrap around, as the accumulation does


def _sparse_interface():
    sklearn = sys.modules.get("sklearn")
    if sklearn is None:
        return "spmatrix"
    try:
        return sklearn.get_config().get("sparse_interface", "spmatrix")
    except Exception:  # pragma: no cover - a partially imported or very old sklearn
        return "spmatrix"


def contingency_matrix(labels_true, labels_pred, *, eps=None, sparse=False, dtype=np.int64):
    """Build a contingency matrix describing the relationship between labels.

    A drop-in for ``sklearn.metrics.cluster.contingency_matrix`` (scikit-learn 1.9).

    Parameters
    ----------
    labels_true : array-like
        Ground-truth class labels (any shape; flattened).
    labels_pred : array-like
        Cluster labels, as many as ``labels_true``.
    eps : float, optional
        Added to every cell (the result is then float); must be >= 0.
    sparse : bool, optional
        Return a sparse CSR matrix. Cannot be combined with ``eps``.
    dtype : numeric type, optional
        The dtype counts are accumulated in (default int64). Ignored with ``eps``
        beyond the addition's own type promotion, as in the original.

    Returns
    -------
    contingency : ndarray or scipy sparse CSR, shape (n_classes_true, n_classes_pred)
        ``C[i, j]`` is the number of samples in the i-th true class and j-th
        predicted class (classes in sorted order).

    Raises
    ------
    ValueError
        If ``eps`` is negative, ``eps`` is combined with ``sparse``, the label counts
        differ, or scipy does not support ``dtype`` (e.g. float16).

    References
    ----------
    .. [1] scikit-learn 1.9, ``sklearn.metrics.cluster.contingency_matrix``.

    Examples
    --------
    >>> contingency_matrix([0, 0, 1, 1, 2, 2], [1, 0, 2, 1, 0, 2])
    array([[1, 1, 0],
           [0, 1, 1],
           [1, 0, 1]])
    """
    if eps is not None and (isinstance(eps, bool) or not np.isreal(eps) or eps < 0):
        raise ValueError(
            "The 'eps' parameter of contingency_matrix must be a float in the range [0.0, inf) "
            f"or None. Got {eps!r} instead."
        )
    if not isinstance(sparse, (bool, np.bool_)):
        raise ValueError(
            "The 'sparse' parameter of contingency_matrix must be an instance of 'bool'. Got "
            f"{sparse!r} instead."
        )
    if eps is not None and sparse:
        raise ValueError("Cannot set 'eps' when sparse=True")
    import scipy.sparse as sp

    dtype = np.dtype(dtype)
    if dtype.kind not in "biufc" or dtype in (np.dtype(np.float16),):
        raise ValueError(f"scipy.sparse does not support dtype {dtype}.")
    true = _codes(labels_true)
    pred = _codes(labels_pred)
    if true.shape != pred.shape:
        raise ValueError(f"labels_true has {true.size} samples and labels_pred {pred.size}")
    table = _overlap(true, pred)
    shape = (len(table.labels_a), len(table.labels_b))
    values = _accumulate(table.intersections, dtype)
    if sparse:
        # Pairs come sorted by (row, col): the canonical CSR layout already.
        # scipy picks the index dtype from the shape; ask it on an empty probe.
        matrix = _sparse_interface() == "spmatrix"
        probe = sp.coo_array(
            (np.ones(0), (np.zeros(0, np.intp), np.zeros(0, np.intp))), shape=shape
        )
        index_dtype = (sp.coo_matrix(probe) if matrix else probe).tocsr().indices.dtype
        indptr = np.searchsorted(table.index_a, np.arange(shape[0] + 1), side="left").astype(
            index_dtype
        )
        out = sp.csr_array((values, table.index_b.astype(index_dtype), indptr), shape=shape)
        out.has_canonical_format = True
        return sp.csr_matrix(out) if matrix else out
    contingency = np.zeros(shape, dtype)
    contingency[table.index_a, table.index_b] = values
    if eps is not None:
        contingency = contingency + eps
    return contingency
