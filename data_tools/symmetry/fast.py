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
   and the fixed points, a fixed point priced at ``fixed_weight`` (0.5) of its cost: a vertex
   the auction leaves fixed is re-paired in step 4 with another such one, which costs about
   the sum of their half fixed costs (a vertex on one side paired with one on the same side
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
#: re-paired with another such one at about the sum of their half costs (docs/symmetry.md)
FAST_FIXED_WEIGHT = 0.5

_KERNELS = None


def _kernels():
    """The compiled kernels (numba, cached on disk next to this module)."""
    global _KERNELS
    if _KERNELS is not None:
        return _KERNELS
    import numba

    @numba.njit(cache=True, nogil=True)
    def heap_push(hk, hv, hs, key, val):
        i = hs
        while i > 0:
            p = (i - 1) // 2
            if hk[p] > key:
                hk[i] = hk[p]
                hv[i] = hv[p]
                i = p
            else:
                break
        hk[i] = key
        hv[i] = val

    @numba.njit(cache=True, nogil=True)
    def heap_pop(hk, hv, hs):
        """Removes the top of a heap of hs > 0 entries (the caller read it first)."""
        hs -= 1
        if hs > 0:
            kk = hk[hs]
            vv = hv[hs]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= hs:
                    break
                if c + 1 < hs and hk[c + 1] < hk[c]:
                    c += 1
                if hk[c] < kk:
                    hk[i] = hk[c]
                    hv[i] = hv[c]
                    i = c
                else:
                    break
            hk[i] = kk
            hv[i] = vv

    @numba.njit(cache=True, nogil=True)
    def balls(indptr, indices, w, sources, limit, stop):
        """Dijkstra from each source, up to ``limit``, or (stop[s] >= 0) until vertex stop[s]
        is settled. Returns (ptr, verts, dists): source s reaches verts[ptr[s]:ptr[s+1]]."""
        n = len(indptr) - 1
        dist = np.full(n, np.inf)
        done = np.zeros(n, np.bool_)
        touched = np.empty(n, np.int64)
        cap = 1 << 16
        out_v = np.empty(cap, np.int64)
        out_d = np.empty(cap)
        ptr = np.zeros(len(sources) + 1, np.int64)
        hk = np.empty(len(indices) + 16)
        hv = np.empty(len(indices) + 16, np.int64)
        pos = 0
        for s in range(len(sources)):
            src = sources[s]
            if pos + n + 1 > cap:  # room for a whole component
                while pos + n + 1 > cap:
                    cap *= 2
                nv = np.empty(cap, np.int64)
                nv[:pos] = out_v[:pos]
                out_v = nv
                nd = np.empty(cap)
                nd[:pos] = out_d[:pos]
                out_d = nd
            nt = 1
            touched[0] = src
            dist[src] = 0.0
            hk[0] = 0.0
            hv[0] = src
            hs = 1
            found = False
            while hs > 0:
                d = hk[0]
                v = hv[0]
                heap_pop(hk, hv, hs)
                hs -= 1
                if done[v]:
                    continue
                done[v] = True
                if stop[s] < 0 or v == stop[s]:
                    out_v[pos] = v
                    out_d[pos] = d
                    pos += 1
                    if v == stop[s]:
                        found = True
                        break
                for e in range(indptr[v], indptr[v + 1]):
                    u = indices[e]
                    du = d + w[e]
                    if du < dist[u] and (stop[s] >= 0 or du <= limit):
                        if dist[u] == np.inf:
                            touched[nt] = u
                            nt += 1
                        dist[u] = du
                        if hs >= len(hk):
                            nk = np.empty(2 * len(hk))
                            nk[:hs] = hk[:hs]
                            hk = nk
                            nv2 = np.empty(2 * len(hv), np.int64)
                            nv2[:hs] = hv[:hs]
                            hv = nv2
                        heap_push(hk, hv, hs, du, u)
                        hs += 1
            if stop[s] >= 0 and not found:  # another connected component
                out_v[pos] = stop[s]
                out_d[pos] = np.inf
                pos += 1
            for t in range(nt):
                dist[touched[t]] = np.inf
                done[touched[t]] = False
            ptr[s + 1] = pos
        return ptr, out_v[:pos], out_d[:pos]

    @numba.njit(cache=True, nogil=True)
    def directed(m, col, rptr, rtgt, bptr, bv, bd):
        """Row a's known directed costs: for every b (an index into ok) within the radius of
        all of a's targets, a[a, b] = sum of those distances. rptr/rtgt: a's target balls
        (indices into the ball lists). Returns CSR (ptr, cols, vals), columns sorted."""
        cnt = np.zeros(m, np.int64)
        acc = np.zeros(m)
        seen = np.empty(m, np.int64)
        cap = 1 << 16
        oc = np.empty(cap, np.int64)
        ov = np.empty(cap)
        ptr = np.zeros(m + 1, np.int64)
        pos = 0
        for a in range(m):
            k = rptr[a + 1] - rptr[a]
            ns = 0
            for q in range(rptr[a], rptr[a + 1]):
                t = rtgt[q]
                for e in range(bptr[t], bptr[t + 1]):
                    b = col[bv[e]]
                    if b < 0:
                        continue
                    if cnt[b] == 0:
                        seen[ns] = b
                        ns += 1
                    cnt[b] += 1
                    acc[b] += bd[e]
            if pos + ns > cap:
                while pos + ns > cap:
                    cap *= 2
                nc = np.empty(cap, np.int64)
                nc[:pos] = oc[:pos]
                oc = nc
                nv = np.empty(cap)
                nv[:pos] = ov[:pos]
                ov = nv
            sel = np.sort(seen[:ns])
            for b in sel:
                if cnt[b] == k:
                    oc[pos] = b
                    ov[pos] = acc[b]
                    pos += 1
                cnt[b] = 0
                acc[b] = 0.0
            ptr[a + 1] = pos
        return ptr, oc[:pos], ov[:pos]

    @numba.njit(cache=True, nogil=True)
    def pairs(m, ptr, cols, vals, fixed_bound):
        """Symmetric pair costs over the candidates: {a, b} where a[a, b] and a[b, a] are
        both known costs a[a, b] + a[b, a]; the diagonal 2 a[a, a] where known, else
        fixed_bound[a] (flagged in the returned ``estimated``). CSR, columns sorted."""
        # transpose: tptr/tcols/tvals (row b holds a[a, b] for every a)
        tcount = np.zeros(m + 1, np.int64)
        for e in range(len(cols)):
            tcount[cols[e] + 1] += 1
        tptr = np.cumsum(tcount)
        fill = tptr[:-1].copy()
        trows = np.empty(len(cols), np.int64)
        tvals = np.empty(len(cols))
        for a in range(m):
            for e in range(ptr[a], ptr[a + 1]):
                b = cols[e]
                trows[fill[b]] = a
                tvals[fill[b]] = vals[e]
                fill[b] += 1
        mark = np.full(m, -1, np.int64)
        back = np.zeros(m)
        optr = np.zeros(m + 1, np.int64)
        oc = np.empty(len(cols) + m, np.int64)
        ov = np.empty(len(cols) + m)
        estimated = np.zeros(m, np.bool_)
        pos = 0
        for a in range(m):
            for e in range(tptr[a], tptr[a + 1]):
                mark[trows[e]] = a
                back[trows[e]] = tvals[e]
            has_diag = False
            for e in range(ptr[a], ptr[a + 1]):
                b = cols[e]
                if b == a:
                    has_diag = True
                if mark[b] == a:
                    if b > a and not has_diag:
                        oc[pos] = a
                        ov[pos] = fixed_bound[a]
                        estimated[a] = True
                        pos += 1
                        has_diag = True
                    oc[pos] = b
                    ov[pos] = vals[e] + back[b]
                    pos += 1
            if not has_diag:
                oc[pos] = a
                ov[pos] = fixed_bound[a]
                estimated[a] = True
                pos += 1
            optr[a + 1] = pos
        return optr, oc[:pos], ov[:pos], estimated

    @numba.njit(cache=True, nogil=True)
    def cut_cycles(perm, row_cost):
        """:func:`data_tools.symmetry.involution._cut_cycles` with pair_cost(a, b) =
        row_cost[a] (the cost of a's entry, a -> perm[a]): 2-cycles kept, each longer cycle
        cut into consecutive pairs the cheaper of the two ways, an odd one leaving its last
        vertex fixed."""
        m = len(perm)
        out = np.full(m, -1, np.int64)
        seen = np.zeros(m, np.bool_)
        cyc = np.empty(m, np.int64)
        for s0 in range(m):
            if seen[s0]:
                continue
            L = 0
            j = s0
            while not seen[j]:
                seen[j] = True
                cyc[L] = j
                L += 1
                j = perm[j]
            if L == 1:
                out[s0] = s0
                continue
            best_off = 0
            if L > 2:
                t0 = 0.0
                t1 = 0.0
                for q in range(0, L - 1, 2):
                    t0 += row_cost[cyc[q]]
                    t1 += row_cost[cyc[(q + 1) % L]]
                if t1 < t0:
                    best_off = 1
            for q in range(0, L - 1, 2):
                x = cyc[(q + best_off) % L]
                y = cyc[(q + 1 + best_off) % L]
                out[x] = y
                out[y] = x
            if L % 2 == 1:
                z = cyc[(L - 1 + best_off) % L]
                out[z] = z
        return out

    _KERNELS = {"balls": balls, "directed": directed, "pairs": pairs, "auction": _auction_kernel(),
                "cut_cycles": cut_cycles}
    return _KERNELS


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
    from scipy.optimize import linear_sum_assignment
    from scipy.sparse.csgraph import dijkstra

    import time

    times = {}
    clock = [time.process_time()]

    def tick(name):
        now = time.process_time()
        times[name] = times.get(name, 0.0) + now - clock[0]
        clock[0] = now

    K = _kernels()
    graph = sp.csr_matrix(graph)
    n, m = graph.shape[0], len(ok)
    ok = np.asarray(ok, np.int64)
    rows = np.asarray(rows, np.int64)
    tv = np.asarray(tv, np.int64)
    if m == 0:
        return np.zeros(0, np.int64)
    if len(rows) != len(tv) or rows.min() < 0 or rows.max() >= m or \
            len(np.unique(rows)) != m:
        raise ValueError("rows must name every vertex of ok at least once, with one target "
                         "each entry")
    ip = graph.indptr.astype(np.int64)
    ix = graph.indices.astype(np.int64)
    w = graph.data.astype(np.float64)
    edge = float(w.mean()) if len(w) else 1.0
    limit = radius * edge
    targets, tinv = np.unique(tv, return_inverse=True)
    bptr, bv, bd = K["balls"](ip, ix, w, targets, limit, np.full(len(targets), -1, np.int64))
    tick("balls")
    order = np.argsort(rows, kind="stable")
    rptr = np.zeros(m + 1, np.int64)
    rptr[1:] = np.cumsum(np.bincount(rows, minlength=m))
    rtgt = tinv[order].astype(np.int64)
    col = np.full(n, -1, np.int64)
    col[ok] = np.arange(m)
    dptr, dcols, dvals = K["directed"](m, col, rptr, rtgt, bptr, bv, bd)
    P = np.asarray(points, np.float64)
    eu = np.linalg.norm(P[ok[rows]] - P[tv], axis=1)
    lower = np.zeros(m)  # a[a, a] >= sum max(Euclidean, radius) where not within the radius
    np.add.at(lower, rows, np.maximum(eu, limit))
    cptr, ccols, cvals, est = K["pairs"](m, dptr, dcols, dvals, 2.0 * lower)
    tick("candidates")
    r_of = np.repeat(np.arange(m), np.diff(cptr))
    diag_pos = np.empty(m, np.int64)  # where row a's diagonal entry sits
    d_e = np.flatnonzero(ccols == r_of)
    diag_pos[r_of[d_e]] = d_e
    # a fixed point's cost beyond the radius, estimated through the midline M (vertices
    # within 2 edges of their own targets): g(a, t) ~ d(a, M) + d(t, M); the estimates below
    # ``exact_below`` radii are replaced by exact distances (Dijkstra stopped at the vertex)
    cnt = np.diff(rptr)
    known = ~est
    M = ok[known & (cvals[diag_pos] <= 4.0 * edge * cnt)]
    if len(M):
        dM = dijkstra(graph, indices=M, min_only=True)
        guess = np.zeros(m)
        np.add.at(guess, rows, np.maximum(dM[ok[rows]] + dM[tv], np.maximum(eu, limit)))
        guess *= 2.0
    else:
        guess = 2.0 * lower
    near = est & (guess <= 2.0 * exact_below * limit * cnt)
    fx_exact = np.flatnonzero(near)
    fixed_cost = np.where(est, guess, cvals[diag_pos])
    if len(fx_exact):
        fixed_cost[fx_exact] = _exact_fixed(K, ip, ix, w, ok, rows, tv, fx_exact, m)
        est[fx_exact] = False
    cvals[diag_pos] = fixed_cost
    tick("fixed points")
    cvals = cvals + 1e-12 * edge  # no zeros
    big = 4.0 * float(cvals[np.isfinite(cvals)].max())  # a fixed point off its targets' piece
    cvals[~np.isfinite(cvals)] = big
    # the auction prices a fixed point at ``fixed_weight`` of its cost: a vertex it leaves
    # fixed is re-paired below with another such one, at about the sum of their halves
    cvals[diag_pos] *= fixed_weight
    price = np.zeros(m)
    cap = float(cvals.max())
    eps_end = eps * edge
    eps_start = min(cap / 4, eps_first * edge)
    rounds = 0
    while True:
        perm = K["auction"](cptr, ccols, cvals, price, eps_start, eps_end, 6.0, cap)
        rounds += 1
        fx = np.flatnonzero((perm == np.arange(m)) & est)
        if len(fx) == 0 or rounds >= max_rounds:
            break
        cvals[diag_pos[fx]] = fixed_weight * np.minimum(
            _exact_fixed(K, ip, ix, w, ok, rows, tv, fx, m), big)
        est[fx] = False
        cap = max(cap, float(cvals.max()))
        eps_start = 36.0 * eps_end  # warm: the prices are nearly right
    tick("auction")
    row_cost = cvals[_entry_positions(cptr, ccols, perm)]  # the cost of each row's entry
    out = K["cut_cycles"](perm, row_cost)
    # 4. the fixed points, paired again among themselves with exact costs
    S = np.flatnonzero(out == np.arange(m))
    if len(S) > 1:
        sel = np.isin(rows, S)
        ut, ui = np.unique(tv[sel], return_inverse=True)
        D = dijkstra(graph, indices=ut)[:, ok[S]]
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
    if stats is not None:
        tick("surplus")
        stats.update(times=times, rounds=rounds, candidates=int(len(ccols)),
                     fixed_before=int(len(S)),
                     fixed=int((out == np.arange(m)).sum()))
    return out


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

