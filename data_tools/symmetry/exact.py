"""The given symmetry's involution step solved exactly without the dense (n, n) problem.

:func:`data_tools.symmetry.given._given_assignment_involution` builds every cost of sending a
vertex to another (graph geodesics from every target: one full Dijkstra each) and solves one
dense minimum-cost assignment (``linear_sum_assignment``). :func:`exact_given_involution`
finds the same optimum by column generation:

1. bounded Dijkstra (``radius`` mean edge lengths) from every target gives the exact cost of
   every pair whose distances all lie within the radius (the candidates);
2. a sparse shortest-augmenting-path assignment (Jonker-Volgenant style, numba) solves the
   problem on the candidates and returns dual potentials (u, v) with
   ``c_ij - u_i - v_j >= 0`` on every candidate and ``= 0`` on the chosen ones;
3. pricing: over ALL (i, j), tile by tile, a lower bound of ``c_ij`` (each unknown geodesic
   bounded below by ``max(Euclidean distance, radius)``) is checked against ``u_i + v_j``; a
   pair that may violate gets its unknown distances exactly (full Dijkstra from its targets)
   and, if it still violates, joins the candidates; the assignment is re-solved warm;
4. when no pair violates, (u, v) is dual feasible for the full problem and the assignment is
   complementary to it: it is a minimum-cost permutation of the dense problem (the same total
   as ``linear_sum_assignment``; where several permutations tie, possibly another of them:
   with symmetric costs a permutation and its inverse tie, and the optimum has long cycles, so
   the involution cut from it can differ from the dense step's; docs/symmetry.md).

Opt-in (``symmetry_from_samples(..., method="exact")``): measured 1.2-2x faster than the dense
step on FAUST_r at load 5-6 on 2 cores, not yet the speed prepare needs (docs/symmetry.md).
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

import numba




@numba.njit(cache=True, nogil=True)
def heap_push(hk, hv, size, key, val):
    i = size
    hk[i] = key
    hv[i] = val
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= hk[i]:
            break
        hk[p], hk[i] = hk[i], hk[p]
        hv[p], hv[i] = hv[i], hv[p]
        i = p
    return size + 1

@numba.njit(cache=True, nogil=True)
def heap_pop(hk, hv, size):
    key = hk[0]
    val = hv[0]
    size -= 1
    hk[0] = hk[size]
    hv[0] = hv[size]
    i = 0
    while True:
        l = 2 * i + 1
        if l >= size:
            break
        c = l
        if l + 1 < size and hk[l + 1] < hk[l]:
            c = l + 1
        if hk[i] <= hk[c]:
            break
        hk[c], hk[i] = hk[i], hk[c]
        hv[c], hv[i] = hv[i], hv[c]
        i = c
    return key, val, size

@numba.njit(cache=True, nogil=True)
def bounded_dijkstra(indptr, indices, w, sources, limit, col, out):
    """out[s, col[v]] = g(sources[s], v) for every v within ``limit`` with col[v] >= 0
    (out is pre-filled by the caller); returns nothing."""
    n = len(indptr) - 1
    dist = np.full(n, np.inf)
    done = np.zeros(n, np.bool_)
    touched = np.empty(n, np.int64)
    cap = len(indices) + n + 1
    hk = np.empty(cap)
    hv = np.empty(cap, np.int64)
    for s in range(len(sources)):
        nt = 0
        size = 0
        src = sources[s]
        dist[src] = 0.0
        touched[nt] = src
        nt += 1
        size = heap_push(hk, hv, size, 0.0, src)
        while size > 0:
            d, x, size = heap_pop(hk, hv, size)
            if done[x]:
                continue
            done[x] = True
            if col[x] >= 0:
                out[s, col[x]] = d
            for e in range(indptr[x], indptr[x + 1]):
                y = indices[e]
                nd = d + w[e]
                if nd <= limit and nd < dist[y]:
                    if dist[y] == np.inf:
                        touched[nt] = y
                        nt += 1
                    dist[y] = nd
                    size = heap_push(hk, hv, size, nd, y)
        for k in range(nt):
            dist[touched[k]] = np.inf
            done[touched[k]] = False

@numba.njit(cache=True, nogil=True)
def augment(indptr, indices, cost, x, y, v):
    """Shortest augmenting paths (Dijkstra on reduced costs) for every free row of the
    sparse assignment (m, m) csr; x: row -> column, y: column -> row (-1 free), v: column
    potentials, all updated in place. Rows already assigned must be dual feasible:
    ``cost[k, l] - v[l] >= cost[k, x[k]] - v[x[k]]`` on their entries. Returns False
    when some row cannot be assigned."""
    m = len(indptr) - 1
    d = np.full(m, np.inf)
    final = np.zeros(m, np.bool_)
    pred = np.full(m, -1, np.int64)
    touched = np.empty(m, np.int64)
    cap = len(indices) + m + 1
    hk = np.empty(cap)
    hv = np.empty(cap, np.int64)
    fin_list = np.empty(m, np.int64)
    for i0 in range(m):
        if x[i0] >= 0:
            continue
        # u of the free row: its smallest cost less potential
        ui = np.inf
        for e in range(indptr[i0], indptr[i0 + 1]):
            r = cost[e] - v[indices[e]]
            if r < ui:
                ui = r
        if ui == np.inf:
            return False
        nt = 0
        nf = 0
        size = 0
        for e in range(indptr[i0], indptr[i0 + 1]):
            j = indices[e]
            r = cost[e] - v[j] - ui
            if r < d[j]:
                if d[j] == np.inf:
                    touched[nt] = j
                    nt += 1
                d[j] = r
                pred[j] = i0
                size = heap_push(hk, hv, size, r, j)
        sink = -1
        delta = 0.0
        while size > 0:
            dj, j, size = heap_pop(hk, hv, size)
            if final[j] or dj > d[j]:
                continue
            if y[j] < 0:
                sink = j
                delta = dj
                break
            final[j] = True
            fin_list[nf] = j
            nf += 1
            k = y[j]
            uk = cost_of(indptr, indices, cost, k, x[k]) - v[x[k]]
            for e in range(indptr[k], indptr[k + 1]):
                l = indices[e]
                if final[l]:
                    continue
                nd = dj + cost[e] - v[l] - uk
                if nd < d[l]:
                    if d[l] == np.inf:
                        touched[nt] = l
                        nt += 1
                    d[l] = nd
                    pred[l] = k
                    size = heap_push(hk, hv, size, nd, l)
        if sink < 0:
            return False
        for t in range(nf):
            j = fin_list[t]
            v[j] -= delta - d[j]
        j = sink
        while True:
            i = pred[j]
            y[j] = i
            nxt = x[i]
            x[i] = j
            if i == i0:
                break
            j = nxt
        for t in range(nt):
            d[touched[t]] = np.inf
            final[touched[t]] = False
            pred[touched[t]] = -1
    return True

@numba.njit(cache=True, nogil=True)
def row_reduction(indptr, indices, cost, x, y, v, passes):
    """Jonker-Volgenant's augmenting row reduction: each free row takes its cheapest column
    (reduced by v), lowering that column's potential to the row's second-best so the row stays
    dual feasible; the row it displaces becomes free. Keeps every assigned row dual feasible."""
    m = len(indptr) - 1
    free = np.empty(5 * m + 1, np.int64)
    for p in range(passes):
        nf = 0
        for i in range(m):
            if x[i] < 0:
                free[nf] = i
                nf += 1
        if nf == 0:
            return
        k = 0
        steps = 0
        while k < nf and steps < 4 * m:
            i = free[k]
            k += 1
            steps += 1
            u1 = np.inf
            u2 = np.inf
            j1 = -1
            j2 = -1
            for e in range(indptr[i], indptr[i + 1]):
                r = cost[e] - v[indices[e]]
                if r < u2:
                    if r < u1:
                        u2 = u1
                        j2 = j1
                        u1 = r
                        j1 = indices[e]
                    else:
                        u2 = r
                        j2 = indices[e]
            if j1 < 0:
                continue
            i0 = y[j1]
            if u1 < u2:
                if u2 < np.inf:
                    v[j1] -= u2 - u1
            elif i0 >= 0 and j2 >= 0:
                j1 = j2
                i0 = y[j1]
            if i0 >= 0:
                if u1 < u2:
                    k -= 1
                    free[k] = i0
                else:
                    free[nf] = i0  # (nf <= 5 m: at most 4 m steps)
                    nf += 1
                x[i0] = -1
            x[i] = j1
            y[j1] = i


@numba.njit(cache=True, nogil=True)
def cost_of(indptr, indices, cost, i, j):
    lo = indptr[i]
    hi = indptr[i + 1]
    while lo < hi:  # indices sorted within a row
        mid = (lo + hi) >> 1
        if indices[mid] < j:
            lo = mid + 1
        else:
            hi = mid
    return cost[lo]

@numba.njit(cache=True, nogil=True)
def price(tptr, tidx, L, known, u, v, tol, tile, out_i, out_j):
    """Every pair (i, j), i <= j, whose bound ``b_ij + b_ji`` (b_ij = sum over the
    targets t of i of L[t, j]) lies below ``u_i + v_j - tol`` or ``u_j + v_i - tol``.
    Writes them to out_i, out_j (as many as fit) and returns how many there are; a pair
    is written as (i, j) when all its terms are known (exact), as (-1 - i, j) else."""
    m = len(u)
    cnt = 0
    B1 = np.empty((tile, tile))
    B2 = np.empty((tile, tile))
    for i0 in range(0, m, tile):
        i1 = min(i0 + tile, m)
        for j0 in range(i0, m, tile):
            j1 = min(j0 + tile, m)
            for a in range(i0, i1):
                for b in range(j0, j1):
                    B1[a - i0, b - j0] = 0.0
                for e in range(tptr[a], tptr[a + 1]):
                    t = tidx[e]
                    for b in range(j0, j1):
                        B1[a - i0, b - j0] += L[t, b]
            for b in range(j0, j1):
                for a in range(i0, i1):
                    B2[b - j0, a - i0] = 0.0
                for e in range(tptr[b], tptr[b + 1]):
                    t = tidx[e]
                    for a in range(i0, i1):
                        B2[b - j0, a - i0] += L[t, a]
            for a in range(i0, i1):
                for b in range(max(j0, a), j1):
                    c = B1[a - i0, b - j0] + B2[b - j0, a - i0]
                    if c < u[a] + v[b] - tol or c < u[b] + v[a] - tol:
                        exact = True
                        for e in range(tptr[a], tptr[a + 1]):
                            if not known[tidx[e], b]:
                                exact = False
                        for e in range(tptr[b], tptr[b + 1]):
                            if not known[tidx[e], a]:
                                exact = False
                        if cnt < len(out_i):
                            out_i[cnt] = a if exact else -1 - a
                            out_j[cnt] = b
                        cnt += 1
    return cnt



@numba.njit(cache=True, nogil=True)
def initial_pairs(tptr, tidx, known):
    """Every pair (a, b), a <= b, all of whose terms are known (a's targets to b, b's to a)."""
    m = len(tptr) - 1
    cap = 1 << 16
    oi = np.empty(cap, np.int64)
    oj = np.empty(cap, np.int64)
    cnt = 0
    for a in range(m):
        t0 = tidx[tptr[a]]
        for b in range(a, m):
            if not known[t0, b]:
                continue
            ok = True
            for e in range(tptr[a] + 1, tptr[a + 1]):
                if not known[tidx[e], b]:
                    ok = False
                    break
            if ok:
                for e in range(tptr[b], tptr[b + 1]):
                    if not known[tidx[e], a]:
                        ok = False
                        break
            if ok:
                if cnt == len(oi):
                    oi2 = np.empty(2 * cnt, np.int64)
                    oj2 = np.empty(2 * cnt, np.int64)
                    oi2[:cnt] = oi
                    oj2[:cnt] = oj
                    oi, oj = oi2, oj2
                oi[cnt] = a
                oj[cnt] = b
                cnt += 1
    return oi[:cnt], oj[:cnt]


@numba.njit(cache=True, nogil=True)
def pair_costs(tptr, tidx, L, I, J):
    """a_IJ + a_JI, a_ab = sum over the targets t of a of L[t, b]."""
    out = np.zeros(len(I))
    for k in range(len(I)):
        a = I[k]
        b = J[k]
        s = 0.0
        for e in range(tptr[a], tptr[a + 1]):
            s += L[tidx[e], b]
        for e in range(tptr[b], tptr[b + 1]):
            s += L[tidx[e], a]
        out[k] = s
    return out


def exact_given_involution(graph: sp.csr_matrix, points: np.ndarray, ok: np.ndarray,
                           rows: np.ndarray, tv: np.ndarray, radius: float = 6.0,
                           tile: int = 64, max_rounds: int = 100, k_start: int = 0, n_landmarks: int = 16,
                           stats: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The minimum-cost permutation of the given symmetry's involution step, exactly.

    graph: (n, n) edge graph; points: (n, 3) its positions (Euclidean lower bounds); ok: (m,)
    the vertices paired; rows, tv: one entry (a, t) per target t of ok[a], every a in
    range(m) at least once (:func:`data_tools.symmetry.given._directed_targets`). Sending ok[a]
    to ok[b] costs ``a_ab = sum over a's targets t of g(t, ok[b])``; the pair {a, b} costs
    ``a_ab + a_ba``. Returns (perm, row_cost): (m,) int64, a permutation of minimum total pair
    cost over all m^2 pairs (certified by dual feasibility), and (m,) the cost of each row's
    pair. Raises RuntimeError when no certificate is reached within ``max_rounds``. ``stats``
    (a dict) receives the rounds, pricing passes, full Dijkstras, candidates, the total, and
    per round (free rows before the augmenting paths, solver entries, their seconds).
    """
    from scipy.sparse.csgraph import dijkstra

    n, m = graph.shape[0], len(ok)
    P = np.asarray(points, np.float64)
    targets, tinv = np.unique(tv, return_inverse=True)
    nt = len(targets)
    order = np.argsort(rows, kind="stable")
    tidx = tinv.ravel()[order].astype(np.int64)
    tptr = np.zeros(m + 1, np.int64)
    np.add.at(tptr, np.asarray(rows) + 1, 1)
    tptr = np.cumsum(tptr)
    if np.any(np.diff(tptr) == 0):
        raise ValueError("every vertex needs at least one target")
    G = sp.csr_matrix(graph, dtype=np.float64)
    G.sort_indices()
    gi, gx = G.indptr.astype(np.int64), G.indices.astype(np.int64)
    edge = float(G.data.mean())
    limit = radius * edge
    col = np.full(n, -1, np.int64)
    col[ok] = np.arange(m)
    # L[t, b] = g(targets[t], ok[b]) where known (within the radius: bounded Dijkstra), else
    # the lower bound max(|P_t - P_b|, limit)
    Pt, Po = P[targets], P[ok]
    L = np.sqrt(np.maximum((Pt * Pt).sum(1)[:, None] + (Po * Po).sum(1)[None, :]
                           - 2.0 * Pt @ Po.T, 0.0))
    np.maximum(L, limit, out=L)
    L_in = np.full((nt, m), np.inf)
    bounded_dijkstra(gi, gx, G.data, targets.astype(np.int64), limit, col, L_in)
    known = np.isfinite(L_in)
    L[known] = L_in[known]
    del L_in
    full = np.zeros(nt, bool)  # targets whose row of L is exact everywhere

    def expand(ts):
        ts = np.unique(ts)
        ts = ts[~full[ts]]
        if len(ts):
            L[ts] = dijkstra(G, indices=targets[ts])[:, ok]
            known[ts] = True
            full[ts] = True
        return len(ts)

    def targets_of(a):
        a = np.unique(a)
        cnt = tptr[a + 1] - tptr[a]
        start = np.repeat(tptr[a], cnt)
        off = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        return tidx[start + off]

    I, J = initial_pairs(tptr, tidx, known)
    W = pair_costs(tptr, tidx, L, I, J)
    fin = np.isfinite(W)
    I, J, W = I[fin], J[fin], W[fin]
    if k_start:  # only each row's k_start cheapest pairs (and its fixed point) to start
        R = np.concatenate([I, J])
        Cc = np.concatenate([J, I])
        Wc = np.concatenate([W, W])
        o = np.lexsort((Wc, R))
        R, Cc = R[o], Cc[o]
        first = np.searchsorted(R, np.arange(m))
        rank = np.arange(len(R)) - first[R]
        sel = (rank < k_start) | (R == Cc)
        a_, b_ = np.minimum(R[sel], Cc[sel]), np.maximum(R[sel], Cc[sel])
        key = np.unique(a_ * m + b_)
        I, J = key // m, key % m
        W = pair_costs(tptr, tidx, L, I, J)
    have_diag = np.zeros(m, bool)
    have_diag[I[I == J]] = True
    ar = np.arange(m)
    big = 4.0 * (float(W.max()) if len(W) else 1.0) + 1.0
    # placeholder fixed-point costs: 2 sum_t g(t, a) bounded above through landmarks
    # (g(t, a) <= g(t, l) + g(l, a)); any value keeps the result exact (a chosen placeholder
    # gets its exact cost, and the pricing tests the exact bound), a close one saves rounds
    lm = [int(ok[0])]
    Dl = []
    dmin = np.full(n, np.inf)
    for _ in range(n_landmarks):
        Dl.append(dijkstra(G, indices=[lm[-1]])[0])
        dmin = np.minimum(dmin, Dl[-1])
        far = np.where(np.isfinite(dmin), dmin, -1.0)
        lm.append(int(np.argmax(far)))
    Dl = np.asarray(Dl)
    ub_t = (Dl[:, targets][:, tidx] + Dl[:, ok][:, np.repeat(ar, np.diff(tptr))]).min(0)
    ph_cost = 2.0 * np.add.reduceat(ub_t, tptr[:-1])
    ph_cost = np.where(np.isfinite(ph_cost), ph_cost, big)
    x = np.full(m, -1, np.int64)
    y = np.full(m, -1, np.int64)
    v = np.zeros(m)
    cap = 1 << 20
    out_i = np.empty(cap, np.int64)
    out_j = np.empty(cap, np.int64)
    rounds = expanded = priced = 0
    log = []
    while True:
        rounds += 1
        if rounds > max_rounds:
            raise RuntimeError(f"no optimality certificate after {max_rounds} rounds")
        ph = np.flatnonzero(~have_diag)
        off = I != J
        C = sp.csr_matrix((np.concatenate([W, W[off], ph_cost[ph]]),
                           (np.concatenate([I, J[off], ph]), np.concatenate([J, I[off], ph]))),
                          shape=(m, m))
        C.sum_duplicates()
        C.sort_indices()
        ci, cx, cw = C.indptr.astype(np.int64), C.indices.astype(np.int64), C.data
        rid = np.repeat(ar, np.diff(ci))
        if rounds == 1:  # column reduction: v_j = min_i c_ij, column j to its argmin row
            Cc = C.tocsc()
            Cc.sort_indices()
            v = np.minimum.reduceat(Cc.data, Cc.indptr[:-1]).astype(np.float64)
            cid = np.repeat(ar, np.diff(Cc.indptr))
            at_min = Cc.data == v[cid]
            first = np.full(m, -1, np.int64)
            first[cid[at_min][::-1]] = Cc.indices[at_min][::-1]  # one row per column
            for j in range(m):
                r = first[j]
                if x[r] < 0:
                    x[r] = j
                    y[j] = r
            row_reduction(ci, cx, cw, x, y, v, 2)
        else:  # warm start: unassign the rows that new entries make dual infeasible
            asg = x >= 0
            u = np.full(m, -np.inf)
            u[asg] = cw[_entry(ci, cx, ar[asg], x[asg])] - v[x[asg]]
            red = cw - v[cx] - u[rid]
            bad = np.unique(rid[red < -1e-12 * big])
            y[x[bad]] = -1
            x[bad] = -1
        _t = time.perf_counter()
        nfree = int((x < 0).sum())
        if not augment(ci, cx, cw, x, y, v):
            raise RuntimeError("no perfect matching on the candidates")
        log.append((nfree, len(cw), round(time.perf_counter() - _t, 3)))
        u = cw[_entry(ci, cx, ar, x)] - v[x]
        add_i, add_j = [], []
        used_ph = np.flatnonzero((x == ar) & ~have_diag)
        if len(used_ph):  # a placeholder fixed point was chosen: its exact cost enters
            expanded += expand(targets_of(used_ph))
            add_i.append(used_ph)
            add_j.append(used_ph)
        tol = 1e-9 * big
        priced += 1
        # symmetric duals: with (u, v) optimal on the candidates so is (v, u) (the costs are
        # symmetric), hence their mean (w, w); it is complementary to x and violates on no
        # more pairs than (u, v)
        w_ = 0.5 * (u + v[ar] + 0.0)
        u, v_p = w_, w_
        c = price(tptr, tidx, L, known, u, v_p, tol, tile, out_i, out_j)
        k = min(c, cap)
        pi, pj = out_i[:k].copy(), out_j[:k].copy()
        unk = pi < 0
        pi[unk] = -1 - pi[unk]
        if unk.any():  # bounds that may violate: their distances exactly, then the test again
            expanded += expand(targets_of(np.concatenate([pi[unk], pj[unk]])))
            w = pair_costs(tptr, tidx, L, pi[unk], pj[unk])
            viol = w < u[pi[unk]] + u[pj[unk]] - tol
            unk[unk] = ~viol
        add_i.append(pi[~unk])
        add_j.append(pj[~unk])
        pi, pj = np.concatenate(add_i), np.concatenate(add_j)
        key = np.unique(pi * m + pj)
        pi, pj = key // m, key % m
        new = ~_has(I, J, pi, pj, m)
        pi, pj = pi[new], pj[new]
        w = pair_costs(tptr, tidx, L, pi, pj)
        fin = np.isfinite(w)
        pi, pj, w = pi[fin], pj[fin], w[fin]
        if len(pi) == 0:
            if len(used_ph):
                raise RuntimeError("a fixed point with no finite cost was chosen")
            break
        I, J, W = np.concatenate([I, pi]), np.concatenate([J, pj]), np.concatenate([W, w])
        have_diag[pi[pi == pj]] = True
    row_cost = cw[_entry(ci, cx, ar, x)]
    if stats is not None:
        stats.update(rounds=rounds, priced=priced, expanded=expanded, full_dijkstra=int(full.sum()), targets=nt,
                     candidates=len(I), log=log, total=float(row_cost.sum()))
    return x, row_cost


@numba.njit(cache=True, nogil=True)
def _entry(indptr, indices, rows, cols):
    """Positions of the entries (rows, cols) of a csr matrix with sorted indices."""
    out = np.empty(len(rows), np.int64)
    for k in range(len(rows)):
        lo = indptr[rows[k]]
        hi = indptr[rows[k] + 1]
        c = cols[k]
        while lo < hi:
            mid = (lo + hi) >> 1
            if indices[mid] < c:
                lo = mid + 1
            else:
                hi = mid
        out[k] = lo
    return out


def _has(I, J, pi, pj, m):
    """Whether each pair (pi, pj) is already among the candidates (I, J)."""
    if len(I) == 0:
        return np.zeros(len(pi), bool)
    key = np.sort(I * m + J)
    q = pi * m + pj
    pos = np.minimum(np.searchsorted(key, q), len(key) - 1)
    return key[pos] == q
