"""The given symmetry's involution step in about a second (``method="fast"``).

The problem is :func:`data_tools.symmetry.given._given_assignment_involution`'s: pair the
vertices ``ok`` (m) into an involution, sending vertex a to b costing ``a[a, b] = sum of the
graph geodesic distances from b to a's targets`` (its samples' given counterparts, or its
extended counterpart), the pair {a, b} ``a[a, b] + a[b, a]``, a fixed point ``2 a[a, a]``.
The dense step solves the (m, m) assignment; this one solves it on what matters:

1. bounded Dijkstra (numba) from every distinct target up to ``radius`` mean edge lengths;
   a pair {a, b} is a candidate when every distance it needs is within that radius (exact
   costs);
2. a fixed point costs ``2 a[a, a]``, exact where a lies within the radius of its targets;
   beyond the radius it is estimated through the "midline" M (the vertices within 2 edges of
   their own targets): g(a, t) ~ d(a, M) + d(t, M) (one multi-source Dijkstra), never below
   ``max(radius, |P_a - P_t|)`` (Euclidean distance <= geodesic);
3. an epsilon-scaling auction (numba) finds the minimum-cost permutation over the candidates
   and the fixed points, a fixed point priced at ``fixed_weight`` (default
   :data:`FAST_FIXED_WEIGHT`, 0.75) of its cost: a vertex the auction leaves fixed is
   re-paired in step 4 with another such one, which costs about the sum of their half fixed
   costs (a vertex on one side paired with one on the same side
   pays about the distance to its mirror twice over, through the midline, once each way);
   ``max_rounds`` > 1 reruns the auction after giving the chosen fixed points with estimated
   costs their exact ones (Dijkstra from the targets, stopped at the vertex);
4. the vertices left fixed are where the surplus of an asymmetrically sampled mesh ends up;
   the dense step pairs many of them with each other across long distances (cheaper than a
   fixed point, and than shifting chains of vertices by a whole edge each). Their pairing is
   solved again, densely, with exact costs among them (full Dijkstra from their targets,
   ``linear_sum_assignment``, a few hundred vertices): never costlier than leaving them fixed;
5. the long cycles of both permutations are cut into pairs (as
   :func:`data_tools.symmetry.involution._cut_cycles`, in numba).

docs/symmetry.md has the measurements against the dense step.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .involution import _auction_kernel

#: candidate radius in mean edge lengths, and the auction's last epsilon in mean edge lengths
FAST_RADIUS = 8.0
FAST_EPS = 1e-2
#: the auction's price of a fixed point, as a share of its cost: a vertex it leaves fixed is
#: re-paired with another such one at about the sum of their half costs. 0.75, measured on all
#: FAUST_r / TOSCA_r shapes (docs/symmetry.md): samples 1.858 / 1.116 (0.5: 1.845 / 1.131),
#: the other vertices 4.80 / 2.79 (0.5: 5.00 / 2.86); a change here changes prepared maps:
#: bump data_tools.sources.vts.SYM_EXTENSION
FAST_FIXED_WEIGHT = 0.75

_KERNELS = None


def _kernels():
    """The compiled kernels (:mod:`data_tools.symmetry.fast_kernels`; numba, cached on disk)."""
    global _KERNELS
    if _KERNELS is not None:
        return _KERNELS
    from . import fast_kernels as k

    _KERNELS = {"balls": k.balls, "directed": k.directed, "pairs": k.pairs,
                "auction": _auction_kernel(), "cut_cycles": k.cut_cycles}
    return _KERNELS


class _Clock:
    """Process time per named stage, summed: ``times`` {stage: seconds}."""

    def __init__(self):
        import time

        self._now = time.process_time
        self.times = {}
        self.last = self._now()

    def tick(self, name):
        now = self._now()
        self.times[name] = self.times.get(name, 0.0) + now - self.last
        self.last = now


class _Problem:
    """The fast step's inputs as the kernels take them: graph (n, n) csr with ip (n + 1,),
    ix (e,) int64 and w (e,) float64 its arrays; ok (m,) the vertices paired; rows, tv (r,)
    int64 one (row, target vertex) per entry; edge the mean edge length, limit the candidate
    radius in lengths."""

    def __init__(self, graph, ok, rows, tv, radius):
        self.graph, self.ok, self.rows, self.tv, self.m = graph, ok, rows, tv, len(ok)
        self.ip = graph.indptr.astype(np.int64)
        self.ix = graph.indices.astype(np.int64)
        self.w = graph.data.astype(np.float64)
        self.edge = float(self.w.mean()) if len(self.w) else 1.0
        self.limit = radius * self.edge

    def exact_fixed(self, K, which):
        """(len(which),) 2 a[a, a] of the rows ``which``, exactly (:func:`_exact_fixed`)."""
        return _exact_fixed(K, self.ip, self.ix, self.w, self.ok, self.rows, self.tv, which,
                            self.m)


def fast_given_involution(graph: sp.csr_matrix, points: np.ndarray, ok: np.ndarray,
                          rows: np.ndarray, tv: np.ndarray, radius: float = FAST_RADIUS,
                          eps: float = FAST_EPS,
                          exact_below: float = 0.0, max_rounds: int = 1,
                          eps_first: float = 4.0, fixed_weight: float = FAST_FIXED_WEIGHT,
                          stats: dict | None = None) -> np.ndarray:
    """The involution step of the given symmetry, fast (module docstring).

    graph: (n, n) mesh edge graph (edge lengths); points: (n, 3); ok: (m,) the vertices to
    pair; rows, tv: (e,) one entry per (vertex ok[rows[e]], target vertex tv[e]), every row
    0..m-1 at least once (:func:`data_tools.symmetry.given._directed_targets`). radius:
    candidate radius, eps: the auction's last epsilon, both in mean edge lengths. Returns
    (m,) int64, indices into ``ok``: an involution. ``stats`` (a dict) gets counts.
    """
    clock = _Clock()
    K = _kernels()
    graph = sp.csr_matrix(graph)
    m = len(ok)
    ok = np.asarray(ok, np.int64)
    rows = np.asarray(rows, np.int64)
    tv = np.asarray(tv, np.int64)
    if m == 0:
        return np.zeros(0, np.int64)
    if len(rows) != len(tv) or rows.min() < 0 or rows.max() >= m or \
            len(np.unique(rows)) != m:
        raise ValueError("rows must name every vertex of ok at least once, with one target "
                         "each entry")
    pb = _Problem(graph, ok, rows, tv, radius)
    cptr, ccols, cvals, est, eu, lower = _candidates(K, pb, np.asarray(points, np.float64),
                                                     clock)
    diag_pos = _diagonal_positions(cptr, ccols, m)
    _fixed_point_costs(K, pb, cvals, est, diag_pos, eu, lower, exact_below)
    clock.tick("fixed points")
    cvals = cvals + 1e-12 * pb.edge  # no zeros
    big = 4.0 * float(cvals[np.isfinite(cvals)].max())  # a fixed point off its targets' piece
    cvals[~np.isfinite(cvals)] = big
    # the auction prices a fixed point at ``fixed_weight`` of its cost: a vertex it leaves
    # fixed is re-paired below with another such one, at about the sum of their halves
    cvals[diag_pos] *= fixed_weight
    perm, rounds = _auction(K, pb, cptr, ccols, cvals, est, diag_pos, big, eps, eps_first,
                            fixed_weight, max_rounds)
    clock.tick("auction")
    row_cost = cvals[_entry_positions(cptr, ccols, perm)]  # the cost of each row's entry
    out = K["cut_cycles"](perm, row_cost)
    S = _repair_surplus(K, pb, out)
    if stats is not None:
        clock.tick("surplus")
        stats.update(times=clock.times, rounds=rounds, candidates=int(len(ccols)),
                     fixed_before=int(len(S)),
                     fixed=int((out == np.arange(m)).sum()))
    return out


def _candidates(K, pb: _Problem, P: np.ndarray, clock: _Clock):
    """The candidate pairs, every distance within the radius: a CSR over rows (cptr (m + 1,),
    ccols, cvals (c,) the pair costs, the diagonal a fixed point's, estimated where ``est``
    (m,)), with eu (r,) each entry's Euclidean distance to its target (P (n, 3)) and lower
    (m,) the bound ``sum max(Euclidean, radius)`` of a[a, a] where not within the radius."""
    ok, rows, tv, m = pb.ok, pb.rows, pb.tv, pb.m
    targets, tinv = np.unique(tv, return_inverse=True)
    bptr, bv, bd = K["balls"](pb.ip, pb.ix, pb.w, targets, pb.limit,
                              np.full(len(targets), -1, np.int64))
    clock.tick("balls")
    order = np.argsort(rows, kind="stable")
    rptr = np.zeros(m + 1, np.int64)
    rptr[1:] = np.cumsum(np.bincount(rows, minlength=m))
    rtgt = tinv[order].astype(np.int64)
    col = np.full(pb.graph.shape[0], -1, np.int64)
    col[ok] = np.arange(m)
    dptr, dcols, dvals = K["directed"](m, col, rptr, rtgt, bptr, bv, bd)
    eu = np.linalg.norm(P[ok[rows]] - P[tv], axis=1)
    lower = np.zeros(m)  # a[a, a] >= sum max(Euclidean, radius) where not within the radius
    np.add.at(lower, rows, np.maximum(eu, pb.limit))
    cptr, ccols, cvals, est = K["pairs"](m, dptr, dcols, dvals, 2.0 * lower)
    clock.tick("candidates")
    return cptr, ccols, cvals, est, eu, lower


def _diagonal_positions(cptr, ccols, m):
    """(m,) int64: where row a's diagonal entry (a, a) sits in the candidates' CSR."""
    r_of = np.repeat(np.arange(m), np.diff(cptr))
    diag_pos = np.empty(m, np.int64)
    d_e = np.flatnonzero(ccols == r_of)
    diag_pos[r_of[d_e]] = d_e
    return diag_pos


def _fixed_point_costs(K, pb: _Problem, cvals, est, diag_pos, eu, lower, exact_below):
    """Writes each fixed point's cost (m,) into cvals[diag_pos], in place: exact within the
    radius, beyond it estimated through the midline M (vertices within 2 edges of their own
    targets): g(a, t) ~ d(a, M) + d(t, M); the estimates below ``exact_below`` radii are
    replaced by exact distances (Dijkstra stopped at the vertex) and cleared in est (m,)."""
    from scipy.sparse.csgraph import dijkstra

    ok, rows, tv, m = pb.ok, pb.rows, pb.tv, pb.m
    cnt = np.bincount(rows, minlength=m)
    known = ~est
    M = ok[known & (cvals[diag_pos] <= 4.0 * pb.edge * cnt)]
    if len(M):
        dM = dijkstra(pb.graph, indices=M, min_only=True)
        guess = np.zeros(m)
        np.add.at(guess, rows, np.maximum(dM[ok[rows]] + dM[tv], np.maximum(eu, pb.limit)))
        guess *= 2.0
    else:
        guess = 2.0 * lower
    near = est & (guess <= 2.0 * exact_below * pb.limit * cnt)
    fx_exact = np.flatnonzero(near)
    fixed_cost = np.where(est, guess, cvals[diag_pos])
    if len(fx_exact):
        fixed_cost[fx_exact] = pb.exact_fixed(K, fx_exact)
        est[fx_exact] = False
    cvals[diag_pos] = fixed_cost


def _auction(K, pb: _Problem, cptr, ccols, cvals, est, diag_pos, big, eps, eps_first,
             fixed_weight, max_rounds):
    """The epsilon-scaling auction over the candidates, rerun (up to ``max_rounds``) after the
    chosen fixed points with estimated costs get their exact ones (in cvals and est, in
    place). Returns (perm (m,) int64, row a -> column perm[a], the number of rounds)."""
    m = pb.m
    price = np.zeros(m)
    cap = float(cvals.max())
    eps_end = eps * pb.edge
    eps_start = min(cap / 4, eps_first * pb.edge)
    rounds = 0
    while True:
        perm = K["auction"](cptr, ccols, cvals, price, eps_start, eps_end, 6.0, cap)
        rounds += 1
        fx = np.flatnonzero((perm == np.arange(m)) & est)
        if len(fx) == 0 or rounds >= max_rounds:
            break
        cvals[diag_pos[fx]] = fixed_weight * np.minimum(pb.exact_fixed(K, fx), big)
        est[fx] = False
        cap = max(cap, float(cvals.max()))
        eps_start = 36.0 * eps_end  # warm: the prices are nearly right
    return perm, rounds


def _repair_surplus(K, pb: _Problem, out):
    """Step 4: the fixed points S of the involution out (m,) paired again among themselves
    with exact costs (full Dijkstra from their targets, ``linear_sum_assignment``), out
    updated in place. Returns S (the fixed points before)."""
    from scipy.optimize import linear_sum_assignment
    from scipy.sparse.csgraph import dijkstra

    ok, rows, tv, m = pb.ok, pb.rows, pb.tv, pb.m
    S = np.flatnonzero(out == np.arange(m))
    if len(S) > 1:
        sel = np.isin(rows, S)
        ut, ui = np.unique(tv[sel], return_inverse=True)
        D = dijkstra(pb.graph, indices=ut)[:, ok[S]]
        at = np.full(m, -1, np.int64)
        at[S] = np.arange(len(S))
        a = np.zeros((len(S), len(S)))
        np.add.at(a, at[rows[sel]], D[ui])
        c = a + a.T
        c[~np.isfinite(c)] = 1e30  # other components: never paired
        r_, c_ = linear_sum_assignment(c)
        pS = np.empty(len(S), np.int64)
        pS[r_] = c_
        oS = K["cut_cycles"](pS, c[np.arange(len(S)), pS])
        out[S] = S[oS]
    return S


def _entry_positions(ptr, cols, perm):
    """For each row a, the position of entry (a, perm[a]) in a CSR with sorted columns."""
    m = len(perm)
    key = np.repeat(np.arange(m, dtype=np.int64), np.diff(ptr)) * m + cols
    return np.searchsorted(key, np.arange(m, dtype=np.int64) * m + perm)


def _exact_fixed(K, ip, ix, w, ok, rows, tv, which, m):
    """2 a[a, a] for the rows ``which``: Dijkstra from each target, stopped at the vertex."""
    sel = np.flatnonzero(np.isin(rows, which))
    _, v2, d2 = K["balls"](ip, ix, w, tv[sel], np.inf, ok[rows[sel]])
    out = np.zeros(m)
    np.add.at(out, rows[sel], d2)  # one distance a search (inf: another component)
    return 2.0 * out[which]

