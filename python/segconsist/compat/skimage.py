"""Drop-ins for ``skimage.metrics``: ``contingency_table``, ``variation_of_information``,
``adapted_rand_error``.

Same arguments and numbers as scikit-image 0.26 (``skimage/metrics/_contingency_table.py``,
``_variation_of_information.py``, ``_adapted_rand_error.py``), computed from
:func:`segconsist.overlap`.

Conventions of the original that are kept:

* ``ignore_labels`` applies to the *true* (first) image only;
* the contingency table is a float64 scipy CSR matrix of shape
  ``(im_true.max() + 1, im_test.max() + 1)`` (ignored pixels included in the shape),
  holding an explicit 0 for every pair whose true label is ignored; with
  ``normalize=True`` each cell is the float sum of its pixels' ``1 / n`` (bit for bit),
  and all-ignored images give nan cells;
* ``variation_of_information`` returns ``[H(image1 | image0), H(image0 | image1)]``
  in bits; ``adapted_rand_error`` returns ``(are, prec, rec)`` with the original's
  naming of precision and recall (see below), nan when a denominator is 0.

Where scikit-image fails, these do not:

* ``variation_of_information(table=...)`` without images raises in scikit-image 0.26
  (it checks the shapes of the absent images); here it works;
* ``adapted_rand_error(table=...)`` with a ``csr_matrix`` table (what
  ``contingency_table`` returns by default) raises in scikit-image 0.26; here it works;
* label images with huge sparse ids (the table's CSR index arrays are as long as the
  largest label): ``variation_of_information`` and ``adapted_rand_error`` never build
  the table, and ``contingency_table(..., sparse_type="coo")`` returns a COO array of
  the same shape without allocating by label value;
* ``adapted_rand_error`` counts pixel pairs in exact int64 arithmetic, so it stays exact
  past the 2**53 limit of the original's float64 sums.

Quirk kept, with its correction: scikit-image's ``adapted_rand_error`` divides by the
sum over the *true* image's segments for what it calls precision and by the *test*
image's for recall, the reverse of its own docstring ("pairs ... divided by the number
in the test image") and of the SNEMI3D definition (scikit-image issue #6485, open).
``swap_precision_recall=False`` (the default) keeps scikit-image's numbers; ``True`` returns
them the documented way round. ``are`` is the same either way when ``alpha=0.5``.
"""

from __future__ import annotations

import math

import numpy as np

from .. import overlap as _overlap
from ._sizes import check_by_id

__all__ = ["contingency_table", "variation_of_information", "adapted_rand_error"]


def _check_shape_equality(a, b):
    if a.shape != b.shape:
        raise ValueError("Input images must have the same dimensions.")


def _ignored(ignore_labels):
    """The labels to ignore as a tuple (None, a scalar or any sequence, as np.isin takes)."""
    if ignore_labels is None:
        return ()
    return tuple(np.atleast_1d(np.asarray(ignore_labels)).ravel().tolist())


def _repeated_sums(step, counts):
    """``step + step + ... + step`` (k terms, added left to right) for each k in counts.

    scipy sums a CSR cell's duplicate entries one after the other; all entries of a cell
    are equal, so the cell is this repeated sum, which is not ``k * step`` in floating
    point. While the running sum stays in one binade its spacing ``u`` is fixed and each
    addition adds ``step`` rounded to a multiple of ``u``: the sums form an exact
    arithmetic progression there. So the sum is followed binade by binade (a few dozen
    steps, not k), one addition at a time only where a binade is crossed or ``step``
    lies half-way between multiples of ``u`` (where rounding to even alternates).
    """
    counts = np.asarray(counts, dtype=np.int64)
    out = np.empty(len(counts), np.float64)
    if not len(counts):
        return out
    step = float(step)
    if not math.isfinite(step) or step <= 0.0:
        return np.where(counts > 0, np.float64(step), np.float64(0.0))
    order = np.argsort(counts, kind="stable")
    wanted = counts[order]
    wanted_list = wanted.tolist()
    top = wanted_list[-1]
    k, total = 0, 0.0  # the running sum of k terms
    position = 0  # wanted[:position] are done

    def emit(k_last, base, k_base, spacing):
        """out for the wanted k in (k_base - 1, k_last], as base + (k - k_base) * spacing."""
        nonlocal position
        if position == len(wanted) or wanted_list[position] > k_last:
            return
        upto = int(np.searchsorted(wanted, k_last, side="right"))
        ks = wanted[position:upto]
        out[order[position:upto]] = base + (ks - k_base).astype(np.float64) * spacing
        position = upto

    emit(0, 0.0, 0, 0.0)
    while k < top:
        if total == 0.0:
            k, total = k + 1, step
            emit(k, total, k, 0.0)
            continue
        exponent = math.frexp(total)[1]  # total in [2**(exponent-1), 2**exponent)
        u = math.ldexp(1.0, exponent - 53)
        # in units of u (scaling by a power of two is exact): step = whole + frac
        q = step / u
        whole = math.floor(q)
        frac = q - whole
        if frac == 0.5:
            k, total = k + 1, total + step  # a tie: one addition as the machine does it
            emit(k, total, k, 0.0)
            continue
        d_units = whole + (1 if frac > 0.5 else 0)
        if d_units == 0:  # step is below half a unit: the sum no longer moves
            emit(top, total, k, 0.0)
            break
        # additions j = 0, 1, ... whose exact result stays below the binade's top 2**53 u:
        # total/u + j d + whole + frac < 2**53, i.e. j d <= 2**53 - total/u - whole - 1
        margin = 2**53 - int(total / u) - whole - 1
        n = margin // d_units + 1 if margin >= 0 else 0
        if n == 0:
            k, total = k + 1, total + step  # crossing into the next binade
            emit(k, total, k, 0.0)
            continue
        n = min(n, top - k)
        d = d_units * u
        emit(k + n, total, k, d)
        k, total = k + n, total + n * d
    return out


def contingency_table(
    im_true, im_test, *, ignore_labels=None, normalize=False, sparse_type="matrix"
):
    """The contingency table of two label images, as a scipy sparse matrix.

    A drop-in for ``skimage.metrics.contingency_table`` (scikit-image 0.26).

    Parameters
    ----------
    im_true : ndarray of int
        Ground-truth label image, same shape as ``im_test``.
    im_test : ndarray of int
        Test label image.
    ignore_labels : sequence of int, optional
        Labels of ``im_true`` whose pixels are not counted (their cells are kept as
        explicit zeros, as in scikit-image).
    normalize : bool, optional
        Divide by the number of counted pixels.
    sparse_type : {"matrix", "array", "coo"}, optional
        ``scipy.sparse.csr_matrix`` (default), ``csr_array``, or (an addition)
        ``coo_array``, which does not allocate an index entry per row and so copes with
        huge label values.

    Returns
    -------
    cont : scipy.sparse.csr_matrix, csr_array or coo_array
        ``cont[i, j]`` is the number (or fraction) of pixels labelled ``i`` in
        ``im_true`` and ``j`` in ``im_test``; shape ``(max_true + 1, max_test + 1)``.

    Raises
    ------
    ValueError
        For a negative label, empty images, an unknown ``sparse_type``, or labels so
        large that the CSR row index (one entry per true id up to the largest) would not
        fit in memory; ``sparse_type="coo"`` or :func:`segconsist.overlap` then work.

    References
    ----------
    .. [1] scikit-image 0.26, ``skimage.metrics.contingency_table``.

    Examples
    --------
    >>> a = np.array([[1, 1, 2], [0, 3, 3]]); b = np.array([[5, 5, 5], [0, 0, 7]])
    >>> contingency_table(a, b).toarray()[1:, 5:]
    array([[2., 0., 0.],
           [1., 0., 0.],
           [0., 0., 1.]])
    """
    import scipy.sparse as sparse

    if sparse_type not in ("matrix", "array", "coo"):
        raise ValueError(f"`sparse_type` must be 'array' or 'matrix', got {sparse_type}")
    im_true = np.asarray(im_true)
    im_test = np.asarray(im_test)
    if im_true.size != im_test.size:
        raise ValueError(f"im_true has {im_true.size} pixels and im_test {im_test.size}")
    table = _overlap(im_true.reshape(-1), im_test.reshape(-1))
    if table.n_pixels == 0:
        raise ValueError("cannot infer dimensions from zero sized index arrays")
    if table.labels_a[0] < 0:
        raise ValueError(f"negative axis 0 index: {table.labels_a[0]}")
    if table.labels_b[0] < 0:
        raise ValueError(f"negative axis 1 index: {table.labels_b[0]}")
    shape = (int(table.labels_a[-1]) + 1, int(table.labels_b[-1]) + 1)

    if sparse_type != "coo":
        check_by_id(
            shape[0] + 1,
            8,
            "the CSR contingency table's row index (indptr)",
            'Use sparse_type="coo", or segconsist.overlap, whose table holds the '
            "overlapping pairs only.",
        )
    counts = table.intersections
    ignore = _ignored(ignore_labels)
    counted = ~np.isin(table.pairs_a, np.array(ignore)) if ignore else np.ones(len(counts), bool)
    if normalize:
        n_counted = np.int64(counts[counted].sum())
        with np.errstate(invalid="warn", divide="warn"):
            step = np.float64(1.0) / n_counted if n_counted else np.float64(0.0) / n_counted
        data = np.where(counted, _repeated_sums(step, counts), np.float64(0.0) * step)
    else:
        data = np.where(counted, counts, 0).astype(np.float64)

    rows = table.pairs_a.astype(np.int64)
    cols = table.pairs_b.astype(np.int64)
    if sparse_type == "coo":
        return sparse.coo_array((data, (rows, cols)), shape=shape)
    # scipy picks the index dtype from the label dtypes and the shape; ask it on a
    # one-entry probe built the way scikit-image builds the table.
    # (bool images make scikit-image fail; they are read as 0/1 here)
    dtype_true = np.uint8 if im_true.dtype == bool else im_true.dtype
    dtype_test = np.uint8 if im_test.dtype == bool else im_test.dtype
    probe = sparse.csr_array(
        (np.zeros(1), (np.array([shape[0] - 1], dtype_true), np.array([shape[1] - 1], dtype_test)))
    )
    index_dtype = probe.indices.dtype
    # Pairs come sorted by (row, col): they are already the canonical CSR layout.
    indptr = np.searchsorted(rows, np.arange(shape[0] + 1), side="left").astype(index_dtype)
    cont = sparse.csr_array((data, cols.astype(index_dtype), indptr), shape=shape)
    cont.has_canonical_format = True
    if sparse_type == "matrix":
        cont = sparse.csr_matrix(cont)
    return cont


def _table_arrays(table):
    """(data, rows, cols) of any scipy sparse table, duplicates summed."""
    coo = table.tocoo()
    coo.sum_duplicates()
    return np.asarray(coo.data, np.float64), np.asarray(coo.row), np.asarray(coo.col)


def _conditional_entropies(p, rows, cols):
    """H(X|Y), H(Y|X) in bits from the joint probabilities p of (row x, col y).

    With scikit-image's arithmetic, step by step: marginals summed in table order,
    ``p * (1 / px)`` rather than ``p / px``, then ``q log2 q`` summed per row and dotted
    with the marginal. Its normalised cells are running sums of ``1 / n`` that are off
    the exact fractions by up to about ``count * 2**-53``; fed the same cells, the same
    steps agree with it to a few units in the last place, where the exact entropy can
    differ from it by more than 1e-12.
    """
    _, r = np.unique(rows, return_inverse=True)
    _, c = np.unique(cols, return_inverse=True)
    r, c = r.reshape(-1), c.reshape(-1)
    px = np.bincount(r, weights=p)
    py = np.bincount(c, weights=p)

    def xlogx(q):
        out = q.copy()
        nz = out != 0
        out[nz] *= np.log2(out[nz])
        return out

    with np.errstate(divide="ignore"):
        inv_px = np.where(px != 0, 1 / px, 0.0)
        inv_py = np.where(py != 0, 1 / py, 0.0)
    h_y_given_x = -px @ np.bincount(r, weights=xlogx(p * inv_px[r]), minlength=len(px))
    h_x_given_y = -np.bincount(c, weights=xlogx(p * inv_py[c]), minlength=len(py)) @ py
    return h_x_given_y, h_y_given_x


def variation_of_information(image0=None, image1=None, *, table=None, ignore_labels=()):
    """The two conditional entropies whose sum is the variation of information.

    A drop-in for ``skimage.metrics.variation_of_information`` (scikit-image 0.26).
    ``VI(X, Y) = H(X|Y) + H(Y|X)``; with ``image0`` the ground truth, ``H(image1|image0)``
    measures over-segmentation (false splits) and ``H(image0|image1)``
    under-segmentation (false merges).

    Parameters
    ----------
    image0, image1 : ndarray of int
        Label images of the same shape.
    table : scipy sparse array or matrix, optional
        A normalised contingency table (e.g. from :func:`contingency_table` with
        ``normalize=True``); if given, the images are ignored. Unlike scikit-image 0.26,
        the images may then be omitted.
    ignore_labels : sequence of int, optional
        Labels of ``image0`` whose pixels are not counted.

    Returns
    -------
    vi : ndarray of float64, shape (2,)
        ``[H(image1 | image0), H(image0 | image1)]`` in bits; nan if every pixel is
        ignored.

    References
    ----------
    .. [1] scikit-image 0.26, ``skimage.metrics.variation_of_information``.
    .. [2] M. Meilă, "Comparing clusterings—an information based distance", Journal of
       Multivariate Analysis 98(5), 873-895 (2007). :DOI:`10.1016/j.jmva.2006.11.013`

    Examples
    --------
    >>> variation_of_information(np.array([1, 1, 2, 2]), np.array([1, 1, 1, 1]))
    array([0., 1.])
    """
    if table is not None:
        p, rows, cols = _table_arrays(table)
        if np.isnan(p).any():
            return np.array([np.nan, np.nan])
    else:
        image0, image1 = np.asarray(image0), np.asarray(image1)
        _check_shape_equality(image0, image1)
        t = _overlap(image0, image1, ignore_a=_ignored(ignore_labels))
        if image0.size == 0:
            raise ValueError("cannot infer dimensions from zero sized index arrays")
        if t.n_pixels == 0:
            return np.array([np.nan, np.nan])
        # scikit-image's normalised cells, bit for bit (see _conditional_entropies)
        p = _repeated_sums(np.float64(1.0) / np.float64(t.n_pixels), t.intersections)
        rows, cols = t.index_a, t.index_b
    h_x_given_y, h_y_given_x = _conditional_entropies(p, rows, cols)
    return np.array([h_y_given_x, h_x_given_y]) + 0.0  # -0.0 reads oddly; the original gives 0.0


def adapted_rand_error(
    image_true=None,
    image_test=None,
    *,
    table=None,
    ignore_labels=(0,),
    alpha=0.5,
    swap_precision_recall=False,
):
    r"""The adapted Rand error of the SNEMI3D contest, with its precision and recall.

    A drop-in for ``skimage.metrics.adapted_rand_error`` (scikit-image 0.26).

    Parameters
    ----------
    image_true : ndarray of int
        Ground-truth label image, same shape as ``image_test``.
    image_test : ndarray of int
        Test label image.
    table : scipy sparse array or matrix, optional
        An unnormalised contingency table (e.g. from :func:`contingency_table`); if
        given, the images are ignored. Unlike scikit-image 0.26, a ``csr_matrix`` works.
    ignore_labels : sequence of int, optional
        Labels of ``image_true`` whose pixels are not counted (default: 0).
    alpha : float, optional
        Weight of the first sum in the F-score's denominator, in [0, 1].
    swap_precision_recall : bool, optional
        scikit-image returns as ``prec`` the pair count divided by the *true* image's
        pairs, and as ``rec`` the one divided by the *test* image's (the reverse of its
        docstring). ``False`` (default) keeps that; ``True`` returns them the documented
        way round (and weights ``alpha`` on the test image's sum).

    Returns
    -------
    are : float
        The adapted Rand error, ``1 - sum p_ij^2 / (alpha sum a_i^2 + (1 - alpha) sum b_j^2)``
        with pair counts (``n (n - 1)`` for a segment of n pixels) and ``a`` the true,
        ``b`` the test segment sizes.
    prec, rec : float
        As described for ``swap_precision_recall``. nan where a denominator is 0.

    Raises
    ------
    ValueError
        If ``alpha`` is outside [0, 1] or the shapes differ.

    References
    ----------
    .. [1] scikit-image 0.26, ``skimage.metrics.adapted_rand_error``.
    .. [2] I. Arganda-Carreras et al., "Crowdsourcing the creation of image segmentation
       algorithms for connectomics", Front. Neuroanat. 9:142 (2015).
       :DOI:`10.3389/fnana.2015.00142`

    Examples
    --------
    >>> a = np.array([[1, 1, 2], [0, 3, 3]]); b = np.array([[5, 5, 5], [0, 0, 7]])
    >>> [round(float(x), 4) for x in adapted_rand_error(a, b)]
    [0.6, 0.5, 0.3333]
    """
    if image_true is not None and image_test is not None:
        _check_shape_equality(np.asarray(image_true), np.asarray(image_test))
    if table is None:
        t = _overlap(
            np.asarray(image_true), np.asarray(image_test), ignore_a=_ignored(ignore_labels)
        )
        if t.n_pixels == 0 and np.asarray(image_true).size == 0:
            raise ValueError("cannot infer dimensions from zero sized index arrays")
        n = np.int64(t.n_pixels)
        sum_p_ij2 = np.float64(np.dot(t.intersections, t.intersections) - n)
        sum_a2 = np.float64(np.dot(t.areas_a, t.areas_a) - n)
        sum_b2 = np.float64(np.dot(t.areas_b, t.areas_b) - n)
    else:
        data, rows, cols = _table_arrays(table)
        total = data.sum()
        # by position among the ids present: a COO table may have ids near 2**64
        a_i = np.bincount(np.unique(rows, return_inverse=True)[1].reshape(-1), weights=data)
        b_j = np.bincount(np.unique(cols, return_inverse=True)[1].reshape(-1), weights=data)
        sum_p_ij2 = data @ data - total
        sum_a2 = a_i @ a_i - total
        sum_b2 = b_j @ b_j - total
    if alpha < 0.0 or alpha > 1.0:
        raise ValueError("alpha must be between 0 and 1")
    if swap_precision_recall:
        sum_a2, sum_b2 = sum_b2, sum_a2
    precision = sum_p_ij2 / sum_a2
    recall = sum_p_ij2 / sum_b2
    fscore = sum_p_ij2 / (alpha * sum_a2 + (1 - alpha) * sum_b2)
    are = 1.0 - fscore
    return are, precision, recall
