"""Optimal one-to-one matching restricted to the pairs that overlap.

The matching scorers of stardist and cellpose solve ``linear_sum_assignment`` on a dense
(n_true x n_pred) cost matrix whose entries are zero for every pair that does not
overlap. Zero-cost entries only decide which leftover objects are paired with which;
the optimum itself lives on the overlapping pairs. So the same optimum is found by
solving each connected component of the overlap graph on its own: components of a
single pair are matched outright, small ones go to ``linear_sum_assignment`` on their
own (rows x cols) block, and large ones to scipy's sparse LAPJVsp solver. Where only
the true positives are wanted, most components need no solving at all
(:class:`ThresholdMatching`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SparseAssignment", "ThresholdMatching", "assign_sparse", "fill_leftovers"]

#: A component whose dense block would exceed this many cells is solved sparsely.
DENSE_BLOCK_CELLS = 1 << 22


class SparseAssignment:
    """The component structure of a set of edges, to solve for several cost vectors.

    Parameters
    ----------
    rows, cols : ndarray of intp
        Row and column index of every edge (pairs that overlap), at most one edge per
        (row, col).
    """

    def __init__(self, rows, cols):
        self.rows = rows = np.asarray(rows, dtype=np.intp)
        self.cols = cols = np.asarray(cols, dtype=np.intp)
        n_edges = len(rows)
        self.single = np.zeros(0, np.intp)
        self.groups = []
        if n_edges == 0:
            return
        local_rows, local_cols, edge_component = _components(rows, cols)
        single = np.bincount(edge_component)[edge_component] == 1
        self.single = np.flatnonzero(single)
        multi = np.flatnonzero(~single)
        if len(multi):
            # Order the other edges by component and give every edge its row's and
            # column's rank inside its component, in a few vectorised passes.
            order = multi[np.argsort(edge_component[multi], kind="stable")]
            comp = edge_component[order]
            starts = np.flatnonzero(np.r_[True, comp[1:] != comp[:-1]])
            bounds = np.r_[starts, len(order)]
            local_r = _rank_within(comp, local_rows[order], starts)
            local_c = _rank_within(comp, local_cols[order], starts)
            n_rs = np.maximum.reduceat(local_r, starts) + 1
            n_cs = np.maximum.reduceat(local_c, starts) + 1
            for lo, hi, n_r_k, n_c_k in zip(bounds[:-1], bounds[1:], n_rs.tolist(), n_cs.tolist()):
                edges, r_idx, c_idx = order[lo:hi], local_r[lo:hi], local_c[lo:hi]
                if n_r_k * n_c_k > DENSE_BLOCK_CELLS:
                    self.groups.append((edges, r_idx, c_idx, n_r_k, n_c_k, None))
                    continue
                # Which edge sits in each cell of the block: fixed, whatever the costs.
                edge_at = np.full((n_r_k, n_c_k), -1, np.intp)
                edge_at[r_idx, c_idx] = edges
                self.groups.append((edges, r_idx, c_idx, n_r_k, n_c_k, edge_at))

    def solve(self, costs):
        """Minimum-cost matching for these edge costs (all strictly negative), the
        other pairs costing 0. Returns the matched edges' positions, ordered by row."""
        if not len(self.rows):
            return np.zeros(0, np.intp)
        from scipy.optimize import linear_sum_assignment

        costs = np.asarray(costs, dtype=np.float64)
        chosen = [self.single]
        for edges, r_idx, c_idx, n_r, n_c, edge_at in self.groups:
            if edge_at is None:
                chosen.append(edges[_solve_sparse(r_idx, c_idx, costs[edges], n_r, n_c)])
                continue
            block = np.zeros((n_r, n_c), np.float64)
            block[r_idx, c_idx] = costs[edges]
            hit = edge_at[linear_sum_assignment(block)]
            chosen.append(hit[hit >= 0])
        matched = np.concatenate(chosen)
        return matched[np.lexsort((self.cols[matched], self.rows[matched]))]


class ThresholdMatching:
    """The pairs at or above a threshold that an optimal assignment takes, solving an
    assignment only where the answer is not forced.

    With stardist's cost ``-(s >= t) - s / (2 n)`` the assignment first maximises the
    number of passing pairs (the score terms add up to less than one pair). Where the
    passing pairs of a connected component of the overlap graph share no object, they
    are a matching already, so every optimum takes all of them, whatever else it
    assigns. That is always so for IoU above 0.5 (an object's pairs above 0.5 would
    each cover more than half of it) and usually so at 0.5; only the components with
    an object that has two passing pairs go to the assignment.

    Parameters
    ----------
    rows, cols : ndarray of intp
        Row and column index of every edge, at most one edge per (row, col), sorted by
        (row, col).
    """

    def __init__(self, rows, cols):
        self.rows = np.asarray(rows, dtype=np.intp)
        self.cols = np.asarray(cols, dtype=np.intp)
        self._edge_component = None

    def passing(self, passes, costs):
        """Positions of the passing edges an optimal assignment (for `costs`, stardist's)
        takes, in (row, col) order: what ``SparseAssignment.solve`` gives, passing only."""
        passes = np.asarray(passes, dtype=bool)
        shared = passes & ~_alone(self.rows, self.cols, passes)  # objects with two passing
        if not shared.any():
            return np.flatnonzero(passes)
        if self._edge_component is None:
            self._edge_component = _components(self.rows, self.cols)[2]
        component = self._edge_component
        solve = np.isin(component, np.unique(component[shared]))
        edges = np.flatnonzero(solve)
        chosen = edges[SparseAssignment(self.rows[edges], self.cols[edges]).solve(costs[edges])]
        taken = np.zeros(len(passes), bool)
        taken[chosen] = True
        return np.flatnonzero(passes & (taken | ~solve))


def _alone(rows, cols, passes):
    """Which edges pass and are the only passing edge of their row and of their column."""
    alone = passes.copy()
    for nodes in (rows, cols):
        _, inverse, counts = np.unique(nodes[passes], return_inverse=True, return_counts=True)
        alone[passes] &= counts[inverse.reshape(-1)] == 1
    return alone


def _components(rows, cols):
    """Rows and columns renumbered 0, 1, ... over those with an edge, and the connected
    component of every edge of the bipartite graph."""
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import connected_components

    _, local_rows = np.unique(rows, return_inverse=True)
    _, local_cols = np.unique(cols, return_inverse=True)
    local_rows, local_cols = local_rows.reshape(-1), local_cols.reshape(-1)
    n_r, n_c = int(local_rows.max()) + 1, int(local_cols.max()) + 1
    graph = coo_array(
        (np.ones(len(rows), np.int8), (local_rows, n_r + local_cols)),
        shape=(n_r + n_c, n_r + n_c),
    )
    _, node_component = connected_components(graph, directed=False)
    return local_rows, local_cols, node_component[local_rows]


def assign_sparse(rows, cols, costs, n_rows=None, n_cols=None):
    """Minimum-cost matching on the given edges, the others costing 0.

    Equivalent to ``linear_sum_assignment`` on the dense (n_rows x n_cols) matrix that
    holds ``costs`` at the edges and 0 elsewhere, keeping only the assigned edges.

    Parameters
    ----------
    rows, cols : ndarray of intp
        Row and column index of every edge, at most one edge per (row, col).
    costs : ndarray of float64
        Cost of every edge, all strictly negative.
    n_rows, n_cols : int, optional
        Size of the dense problem (it does not change the answer).

    Returns
    -------
    ndarray of intp
        Positions (into ``rows``/``cols``) of the matched edges, ordered by row.
    """
    return SparseAssignment(rows, cols).solve(costs)


def _rank_within(comp, node, starts):
    """Dense rank (0, 1, ...) of `node` among the distinct nodes of its component.

    `comp` is sorted and `starts` are the positions where each component begins.
    """
    key = comp.astype(np.int64) * (np.int64(node.max()) + 1) + node
    _, dense = np.unique(key, return_inverse=True)
    dense = dense.reshape(-1)
    lowest = np.minimum.reduceat(dense, starts)
    return dense - np.repeat(lowest, np.diff(np.r_[starts, len(comp)]))


def _solve_sparse(r_idx, c_idx, edge_costs, n_r, n_c):
    """Matching that may leave nodes unmatched, as a full matching on a padded graph.

    Every row i gets a private dummy column and every column j a private dummy row;
    a dummy row j and dummy column i are joined wherever edge (i, j) exists, so that
    both can be absorbed when that edge is used. All weights are shifted by the same
    positive constant (a full matching always has n_r + n_c edges), keeping them > 0.
    """
    from scipy.sparse import csr_array
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    n_e = len(r_idx)
    shift = 1.0 + float(np.max(np.abs(edge_costs)))
    left = np.concatenate([r_idx, np.arange(n_r), n_r + np.arange(n_c), n_r + c_idx])
    right = np.concatenate([c_idx, n_c + np.arange(n_r), np.arange(n_c), n_c + r_idx])
    weight = np.concatenate([edge_costs + shift, np.full(n_r + n_c + n_e, shift)])
    graph = csr_array((weight, (left, right)), shape=(n_r + n_c, n_c + n_r))
    left_ind, right_ind = min_weight_full_bipartite_matching(graph)
    real = (left_ind < n_r) & (right_ind < n_c)
    # position of each matched (row, col) among the edges, which are unique pairs
    edge_key = r_idx.astype(np.int64) * n_c + c_idx
    order = np.argsort(edge_key)
    wanted = left_ind[real].astype(np.int64) * n_c + right_ind[real]
    return order[np.searchsorted(edge_key[order], wanted)].astype(np.intp)


def fill_leftovers(matched_rows, matched_cols, n_rows, n_cols):
    """Pair the unmatched rows with the unmatched columns, in increasing order.

    The dense solvers always return ``min(n_rows, n_cols)`` pairs; the ones beyond the
    overlapping matches have cost 0 and which leftover goes with which is an artefact of
    the solver. This completes a sparse matching to that size deterministically.

    Returns
    -------
    rows, cols : ndarray of intp
        All pairs, sorted by row.
    """
    n_fill = min(n_rows, n_cols) - len(matched_rows)
    free_rows = np.setdiff1d(np.arange(n_rows), matched_rows)[:n_fill]
    free_cols = np.setdiff1d(np.arange(n_cols), matched_cols)[:n_fill]
    rows = np.concatenate([np.asarray(matched_rows, np.intp), free_rows.astype(np.intp)])
    cols = np.concatenate([np.asarray(matched_cols, np.intp), free_cols.astype(np.intp)])
    order = np.argsort(rows, kind="stable")
    return rows[order], cols[order]
