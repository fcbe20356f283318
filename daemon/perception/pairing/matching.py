"""Pairing socks: chi-squared distances, greedy and certified-optimal matching, strays.

The distance between two signatures (:mod:`daemon.perception.pairing.signature`) is the sum over
cues of ``w_cue * chi2(x_cue, y_cue)`` with ``chi2(x, y) = sum (x_i - y_i)^2 / (x_i + y_i)``
(0/0 = 0). Because chi2 is homogeneous of degree one, the weighted sum equals plain chi2 on the
stacked signature with each cue block multiplied by its weight: that is how the matching code
evaluates it.

Optimal matching at scale (:func:`min_cost_perfect_matching`)
-------------------------------------------------------------
Exact minimum-cost perfect matching on the complete graph costs O(n^3) (blossom) and needs all
n^2 costs. We instead certify optimality with an LP dual bound and only evaluate the costs that
can matter:

1. *Candidates.* For chi2 costs, the squared Hellinger distance ``h(x, y) = ||sqrt x - sqrt y||^2``
   is a lower bound: ``(a-b)^2/(a+b) = (sqrt a - sqrt b)^2 (sqrt a + sqrt b)^2/(a+b)`` and
   ``(sqrt a + sqrt b)^2 >= a + b``, so ``h <= chi2 <= 2h``. ``h`` is a squared Euclidean distance,
   so it comes from one matrix product. Each sock gets its ``k`` nearest neighbours under ``h`` as
   candidate edges (symmetrised); their exact chi2 costs are computed.
2. *Lower bound.* The assignment problem on the symmetric cost matrix (the bipartite double cover,
   diagonal forbidden) is solved on the candidate edges (``scipy``'s LAPJVsp). Its duals ``u, v``
   come from shortest paths in the residual graph; ``y_i = (u_i + v_i) / 2`` is then a feasible dual
   of the fractional perfect-matching LP on the candidate graph: every edge has reduced cost
   ``r_ij = c_ij - y_i - y_j >= 0``, and ``sum(y)`` is a lower bound on the cost of every perfect
   matching, because ``cost(M) = sum(y) + sum_{e in M} r_e``.
3. *Full-graph feasibility.* All n^2 pairs are swept in blocks with the Hellinger bound: a pruned
   pair with ``h_ij - y_i - y_j >= 0`` has ``r_ij >= 0``. Pairs where the bound cannot show this get
   their exact cost; any with ``r_ij < 0`` join the candidates and step 2 repeats (column
   generation). After this, ``sum(y)`` bounds every perfect matching of the FULL graph.
4. *Gap and relevant edges.* An initial perfect matching ``M0`` is built from the assignment's
   2-cycles plus a matching of the nodes left in longer cycles. ``g = cost(M0) - sum(y)``. If
   ``g = 0`` (the assignment is all 2-cycles), ``M0`` is optimal. Otherwise any matching at least
   as good as ``M0`` uses only edges with ``r_e <= g`` (its reduced costs sum to at most ``g`` and
   all are ``>= 0``). The same sweep as in step 3 collects every such edge (exact costs); ``M0``
   lies in this relevant graph, so each connected component has a perfect matching, and an exact
   solver on each component gives the optimum of the full graph: the 0/1 program (degree = 1 per
   node) solved by HiGHS branch and cut with a zero gap (``scipy.optimize.milp``), several times
   faster than networkx's blossom, which stays the independent reference in tests and benchmark.

The result carries ``certified=True`` with the lower bound it was proved against; floating-point
comparisons use a relative tolerance of 1e-9, so the certified cost is within ``n * 1e-9 * c_max``
of the exact optimum.

Strays
------
``stray_cost=s`` means a sock may stay unpaired at a cost of ``s / 2`` (a pair costing more than
``s`` is worth less than two strays). For the optimal method this is solved exactly by capping
edge costs at ``s`` and declaring capped pairs strays; greedy simply stops at the first pair costing
more than ``s`` (paper: accept pairs best-first until the threshold). The shipped ``s`` is learned
by ``daemon.perception.pairing.learn`` (see there).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from daemon.perception.pairing.signature import (
    SignatureLayout,
    default_layout,
    validate_signatures,
    weighted_signatures,
)
from schemas.vocab import FLAT_MODES

#: relative tolerance used in the optimality certificate
_REL_TOL = 1e-9


#: default number of nearest-neighbour candidates per sock
DEFAULT_K = 8


#: up to this many socks the assignment bound is solved densely (scipy's linear_sum_assignment)
_DENSE_ASSIGNMENT_MAX = 2000


#: the matching cost of a pair is its weighted chi2 raised to this power. chi2 is a *squared*
#: distance (its square root, the triangular discrimination's root, is a metric), and a sum of
#: squared distances trades one true pair of mates that differ a little more than most for two
#: wrong pairs of medium distance (two pairs of look-alike designs costing 2.33 + 3.55 against
#: 3.36 + 2.49 get swapped; their square roots keep them). The learned model is calibrated in
#: these units (``pairing.learn``), so ``stray_cost``, ``Pair.cost`` and the confidence are too.
#: ``bench/pairing.py`` (``tuning``) checks the choice on its tuning pool, never the test pool.
COST_POWER = 0.5


def check_cost_power(power) -> float:
    """``power`` as a float in (0, 1] (a concave increasing transform keeps the lower bounds)."""
    p = float(power)
    if not (0.0 < p <= 1.0):
        raise ValueError(f"cost power must lie in (0, 1] (1: plain chi2, {COST_POWER}: its "
                         f"square root), got {power}")
    return p


@dataclass(frozen=True)
class Pair:
    """One accepted pair of socks.

    ``i < j`` index the input signatures; ``cost`` is their distance; ``confidence`` in [0, 1]:
    with a learned model (``match_socks(confidence_intercept=b)``, cost in logit units) the mate
    probability ``sigmoid(b - cost)`` (see :mod:`daemon.perception.pairing.learn`); without one,
    the ratio margin ``1 - cost / alternative``, where ``alternative`` is the cheapest pairing of
    either sock with any third sock (1: no rival is close; 0: a rival is as close as the mate).
    """

    i: int
    j: int
    cost: float
    confidence: float


@dataclass(frozen=True)
class Matching:
    """Result of :func:`match_socks`.

    Attributes
    ----------
    pairs : tuple of Pair, sorted by cost (best first)
    strays : tuple of int, indices left unpaired, ascending
    total_cost : float, sum of the accepted pairs' costs
    method : "greedy" or "optimal"
    certified : True when the optimal method proved its matching optimal (see module docstring)
    lower_bound : float, the dual bound it was proved against (nan for greedy)
    """

    pairs: tuple[Pair, ...]
    strays: tuple[int, ...]
    total_cost: float
    method: str
    certified: bool = False
    lower_bound: float = float("nan")
    stats: dict = field(default_factory=dict, compare=False)

    def partner_of(self) -> dict[int, int]:
        """Map each paired index to its partner."""
        out = {}
        for p in self.pairs:
            out[p.i] = p.j
            out[p.j] = p.i
        return out


@dataclass(frozen=True)
class PerfectMatching:
    """Result of :func:`min_cost_perfect_matching`: ``mates[i]`` is i's partner (-1: none)."""

    mates: np.ndarray
    total_cost: float
    certified: bool
    lower_bound: float
    stats: dict


def chi2_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Chi-squared distance between matching rows: (E, D), (E, D) -> (E,) float64, 0/0 = 0."""
    s = x + y
    d = x - y
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(s > 0, d * d / np.where(s > 0, s, 1.0), 0.0)
    return q.sum(axis=1)


def _edge_costs(x: np.ndarray, rows: np.ndarray, cols: np.ndarray, *, chunk: int = 20000):
    """Exact chi2 of the pairs (rows[e], cols[e]) of signatures ``x``, in chunks."""
    out = np.empty(len(rows), dtype=np.float64)
    for s in range(0, len(rows), chunk):
        out[s:s + chunk] = chi2_rows(x[rows[s:s + chunk]], x[cols[s:s + chunk]])
    return out


def pairwise_chi2(x: np.ndarray, *, block_rows: int = 64) -> np.ndarray:
    """Dense (n, n) chi2 distance matrix of the rows of ``x`` (n, D), diagonal 0. O(n^2 D)."""
    x = validate_signatures(x)
    n = len(x)
    out = np.zeros((n, n), dtype=np.float64)
    for s in range(0, n, block_rows):
        a = x[s:s + block_rows, None, :]
        ssum = a + x[None, :, :]
        d = a - x[None, :, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            q = np.where(ssum > 0, d * d / np.where(ssum > 0, ssum, 1.0), 0.0)
        out[s:s + block_rows] = q.sum(axis=2)
    np.fill_diagonal(out, 0.0)
    return out


class _Chi2Oracle:
    """Costs ``chi2(x_i, x_j) ** power`` of weighted signatures, capped at ``cap``; their lower
    bound ``h ** power`` from the Hellinger distance by GEMM (valid: ``t -> t ** power`` is
    increasing).

    With ``cross`` = ``(x_cross, labels)``, a pair whose labels differ (or either is negative)
    is costed on ``x_cross`` instead (the same socks under the cross-mode cue weights): two
    weightings, two GEMMs per block, each pair's bound taken from its own weighting.
    """

    def __init__(self, x: np.ndarray, cap: float | None, power: float = 1.0, cross=None):
        self.x = x
        self.n = len(x)
        self.cap = cap
        self.power = float(power)
        self.root = np.sqrt(x)
        self.sq = x.sum(axis=1)  # = ||sqrt x||^2
        self.cross = None
        if cross is not None:
            xc, labels = cross
            self.cross = (xc, np.sqrt(xc), xc.sum(axis=1), np.asarray(labels, dtype=np.int64))

    def _same(self, rows, cols):
        labels = self.cross[3]
        a, b = labels[rows], labels[cols]
        return (a == b) & (a >= 0)

    def exact(self, rows, cols):
        rows = np.asarray(rows)
        cols = np.asarray(cols)
        if self.cross is None:
            c = _edge_costs(self.x, rows, cols)
        else:
            same = self._same(rows, cols)
            c = np.empty(len(rows), dtype=np.float64)
            c[same] = _edge_costs(self.x, rows[same], cols[same])
            c[~same] = _edge_costs(self.cross[0], rows[~same], cols[~same])
        if self.power != 1.0:
            c = c ** self.power
        return c if self.cap is None else np.minimum(c, self.cap)

    def _hellinger_block(self, root, sq, start, stop):
        # ||sqrt a - sqrt b||^2 = sum a + sum b - 2 sqrt(a).sqrt(b)
        g = root[start:stop] @ root.T
        lb = sq[start:stop, None] + sq[None, :] - 2.0 * g
        np.maximum(lb, 0.0, out=lb)
        # the GEMM loses a little precision: shrink so it stays a valid lower bound
        lb *= (1.0 - 1e-9)
        lb -= 1e-12 * (sq[start:stop, None] + sq[None, :])
        return lb

    def lower_bound_block(self, start: int, stop: int) -> np.ndarray:
        lb = self._hellinger_block(self.root, self.sq, start, stop)
        if self.cross is not None:
            labels = self.cross[3]
            a = labels[start:stop, None]
            same = (a == labels[None, :]) & (a >= 0)
            if not same.all():
                lbc = self._hellinger_block(self.cross[1], self.cross[2], start, stop)
                np.copyto(lb, lbc, where=~same)
        if self.power != 1.0:
            np.maximum(lb, 0.0, out=lb)
            lb **= self.power
        if self.cap is not None:
            np.minimum(lb, self.cap, out=lb)
        return lb


class _DenseOracle:
    """Costs from a dense symmetric matrix (tests, small instances); the bound is exact."""

    def __init__(self, cost: np.ndarray):
        self.c = cost
        self.n = len(cost)

    def exact(self, rows, cols):
        return self.c[rows, cols]

    def lower_bound_block(self, start, stop):
        return self.c[start:stop].copy()


def greedy_matching(cost: np.ndarray, *, stray_cost: float | None = None) -> list[tuple[int, int]]:
    """Greedy pairing on a dense symmetric (n, n) cost matrix: best pair first, remove both.

    Stops when no pair is left or the next pair costs more than ``stray_cost``. Ties go to the
    lower index pair (deterministic). Returns ``[(i, j), ...]`` with ``i < j`` in acceptance order.
    """
    c = np.asarray(cost, dtype=np.float64)
    n = len(c)
    iu, ju = np.triu_indices(n, k=1)
    w = c[iu, ju]
    order = np.lexsort((ju, iu, w))
    alive = np.ones(n, dtype=bool)
    out = []
    for e in order:
        i, j = int(iu[e]), int(ju[e])
        if not (alive[i] and alive[j]):
            continue
        if stray_cost is not None and w[e] > stray_cost:
            break
        alive[i] = alive[j] = False
        out.append((i, j))
        if len(out) == n // 2:
            break
    return out


def _blossom_min_cost_perfect(n_nodes: int, rows, cols, costs) -> np.ndarray:
    """Exact min-cost perfect matching with networkx on the given edges: mates (n_nodes,) int.

    Raises ValueError when the graph has no perfect matching.
    """
    import networkx as nx  # imported lazily: only small residual problems need it

    g = nx.Graph()
    g.add_nodes_from(range(n_nodes))
    big = 1.0 + (float(np.max(costs)) if len(costs) else 0.0)
    # maxcardinality + weight (big - c): perfect first, then minimum total cost
    g.add_weighted_edges_from((int(a), int(b), big - float(w)) for a, b, w in zip(rows, cols, costs))
    m = nx.max_weight_matching(g, maxcardinality=True)
    mates = np.full(n_nodes, -1, dtype=np.int64)
    for a, b in m:
        mates[a] = b
        mates[b] = a
    if (mates < 0).any():
        raise ValueError("graph has no perfect matching")
    return mates


def exact_perfect_matching_networkx(cost: np.ndarray) -> tuple[np.ndarray, float]:
    """Reference: exact min-cost perfect matching of the complete graph with networkx blossom.

    ``cost`` is a dense symmetric (n, n) matrix with n even. O(n^3): fine to ~300 nodes.
    Returns ``(mates, total_cost)``.
    """
    c = np.asarray(cost, dtype=np.float64)
    n = len(c)
    if n % 2:
        raise ValueError(f"a perfect matching needs an even node count, got {n}")
    iu, ju = np.triu_indices(n, k=1)
    mates = _blossom_min_cost_perfect(n, iu, ju, c[iu, ju])
    return mates, float(sum(c[i, mates[i]] for i in range(n) if i < mates[i]))


def _knn_candidates(oracle, k: int, block_rows: int):
    """Each node's k nearest neighbours under the oracle's lower bound: (rows, cols), i != j."""
    n = oracle.n
    rows, cols = [], []
    for s in range(0, n, block_rows):
        lb = oracle.lower_bound_block(s, min(n, s + block_rows))
        idx = np.arange(s, min(n, s + block_rows))
        lb[idx - s, idx] = np.inf
        kk = min(k, n - 1)
        nn = np.argpartition(lb, kk - 1, axis=1)[:, :kk]
        rows.append(np.repeat(idx, kk))
        cols.append(nn.ravel())
    return np.concatenate(rows), np.concatenate(cols)


def _assignment_with_duals(n: int, rows, cols, costs):
    """Min-cost assignment on the symmetric sparse graph (both directions) and its duals.

    Returns ``(sigma, y)`` with ``sigma[i]`` the column assigned to row i and ``y`` (n,) the
    symmetrised duals (``c_ij - y_i - y_j >= 0`` on every given edge, up to rounding).
    Raises ValueError when no full assignment exists on these edges.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    r = np.concatenate([rows, cols])
    c = np.concatenate([cols, rows])
    w = np.concatenate([costs, costs])
    # +1 offset: the sparse solver reads explicit zeros as missing edges; every full
    # assignment has n edges, so a constant offset does not change the optimum
    # the edges come as unique pairs i < j, so (r, c) has no duplicates
    order = np.argsort(r * n + c)
    r, c, w = r[order], c[order], w[order]
    uk = r * n + c
    if n <= _DENSE_ASSIGNMENT_MAX:
        # dense LAPJV: scipy's sparse LAPJVsp can loop forever on some sparse candidate graphs;
        # a missing edge costs more than any assignment made of real edges
        from scipy.optimize import linear_sum_assignment

        big = (float(np.max(w)) + 1.0) * (n + 1) if len(w) else 1.0
        dense = np.full((n, n), big)
        dense[r, c] = w
        rows_a, cols_a = linear_sum_assignment(dense)
        sigma = np.asarray(cols_a[np.argsort(rows_a)], dtype=np.int64)
        if (dense[np.arange(n), sigma] >= big).any():
            raise ValueError("the candidate graph has no full assignment")
    else:
        a = csr_matrix((w + 1.0, (r, c)), shape=(n, n))
        _, sigma = min_weight_full_bipartite_matching(a)
        sigma = np.asarray(sigma, dtype=np.int64)
    # duals by shortest paths in the residual graph: forward row i -> col j (c_ij) on every edge,
    # backward col sigma(i) -> row i (-c_i,sigma(i)); all distances start at 0 (super source)
    match_cost = np.empty(n)
    pos = np.searchsorted(uk, np.arange(n) * n + sigma)
    match_cost[:] = w[pos]
    d_row = np.zeros(n)
    d_col = np.zeros(n)
    scale = max(1.0, float(np.max(np.abs(w))) if len(w) else 1.0)
    eps = 1e-13 * scale
    for _ in range(2 * n + 2):
        cand = d_row[r] + w
        new_col = d_col.copy()
        np.minimum.at(new_col, c, cand)
        new_row = np.minimum(d_row, new_col[sigma] - match_cost)
        changed = (new_col < d_col - eps).any() or (new_row < d_row - eps).any()
        d_col, d_row = new_col, new_row
        if not changed:
            break
    else:
        raise RuntimeError("residual graph kept relaxing: assignment not optimal (rounding?)")
    u = -d_row
    v = d_col
    y = 0.5 * (u + v)
    return sigma, y


def _initial_matching(n: int, sigma: np.ndarray, oracle) -> np.ndarray:
    """A perfect matching from the assignment: its 2-cycles, then the rest matched exactly
    (small) or greedily (large) on exact costs."""
    mates = np.full(n, -1, dtype=np.int64)
    idx = np.arange(n)
    two = sigma[sigma] == idx
    mates[two] = sigma[two]
    rest = np.flatnonzero(~two)
    if 0 < len(rest) <= 1500:
        ri, rj = np.triu_indices(len(rest), k=1)
        cw = oracle.exact(rest[ri], rest[rj])
        if len(rest) <= 120:
            sub = _blossom_min_cost_perfect(len(rest), ri, rj, cw)
            mates[rest] = rest[sub]
        else:
            dense = np.zeros((len(rest), len(rest)))
            dense[ri, rj] = cw
            dense[rj, ri] = cw
            for a, b in greedy_matching(dense):
                mates[rest[a]] = rest[b]
                mates[rest[b]] = rest[a]
    elif len(rest):
        # very many: any perfect matching is a valid start (only the gap, hence speed, suffers);
        # keep each cycle's alternate edges where the cycle is even, pair leftovers in order
        for i in rest:
            j = sigma[i]
            if mates[i] < 0 and mates[j] < 0 and i != j:
                mates[i], mates[j] = j, i
        left = np.flatnonzero(mates < 0)
        mates[left[0::2]] = left[1::2]
        mates[left[1::2]] = left[0::2]
    return mates


def _sweep(oracle, y: np.ndarray, threshold: float, known: set | np.ndarray, block_rows: int):
    """Every pair i < j whose lower-bounded reduced cost is below ``threshold`` and whose exact
    cost is not yet known: (rows, cols)."""
    n = oracle.n
    rows, cols = [], []
    for s in range(0, n, block_rows):
        e = min(n, s + block_rows)
        lb = oracle.lower_bound_block(s, e)
        red = lb - y[s:e, None] - y[None, :]
        bi, bj = np.nonzero(red < threshold)
        bi = bi + s
        keep = bi < bj
        bi, bj = bi[keep], bj[keep]
        if len(bi):
            rows.append(bi)
            cols.append(bj)
    if not rows:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    keys = r * n + c
    new = ~np.isin(keys, known)
    return r[new], c[new]


def _perfect_matching_core(oracle, *, k: int = DEFAULT_K, block_rows: int = 1024,
                           max_rounds: int = 20) -> PerfectMatching:
    n = oracle.n
    if n % 2:
        raise ValueError(f"internal: needs an even node count, got {n}")
    stats = {"n": n, "k": k, "rounds": 0, "candidate_edges": 0, "swept_exact": 0,
             "relevant_edges": 0, "largest_component": 2, "assignment_two_cycles": True}
    if n == 0:
        return PerfectMatching(np.empty(0, np.int64), 0.0, True, 0.0, stats)
    r, c = _knn_candidates(oracle, k, block_rows)
    r, c = np.minimum(r, c), np.maximum(r, c)
    keys = np.unique(r * n + c)
    kk = k
    for rnd in range(max_rounds):
        stats["rounds"] = rnd + 1
        er, ec = keys // n, keys % n
        ew = oracle.exact(er, ec)
        try:
            sigma, y = _assignment_with_duals(n, er, ec, ew)
        except ValueError:
            # the candidate graph has no full assignment: widen it
            kk = min(n - 1, 2 * kk)
            r2, c2 = _knn_candidates(oracle, kk, block_rows)
            keys = np.union1d(keys, np.minimum(r2, c2) * n + np.maximum(r2, c2))
            continue
        scale = max(1.0, float(np.max(ew)) if len(ew) else 1.0)
        tol = _REL_TOL * scale
        red_known = ew - y[er] - y[ec]
        if (red_known < -tol).any():
            raise RuntimeError(f"dual infeasible on candidate edges by {-red_known.min():.3g}")
        mates0 = _initial_matching(n, sigma, oracle)
        lower = float(np.sum(y))
        half = np.flatnonzero(np.arange(n) < mates0)
        cost0 = float(np.sum(oracle.exact(half, mates0[half])))
        gap = max(0.0, cost0 - lower)
        # sweep: edges that could violate dual feasibility or lie in the relevant graph
        sr, sc = _sweep(oracle, y, gap + tol, keys, block_rows)
        stats["swept_exact"] += len(sr)
        sw = oracle.exact(sr, sc) if len(sr) else np.empty(0)
        red_s = sw - y[sr] - y[sc]
        if (red_s < -tol).any():
            # dual infeasible on the full graph: add those edges and solve again
            viol = red_s < -tol
            keys = np.union1d(keys, sr[viol] * n + sc[viol])
            continue
        stats["candidate_edges"] = len(keys)
        stats["assignment_two_cycles"] = bool(np.all(sigma[sigma] == np.arange(n)))
        if gap <= tol:
            return PerfectMatching(mates0, cost0, True, lower, stats)
        # relevant graph: exact-cost edges with reduced cost <= gap
        keep_k = red_known <= gap + tol
        keep_s = red_s <= gap + tol
        gr = np.concatenate([er[keep_k], sr[keep_s]])
        gc = np.concatenate([ec[keep_k], sc[keep_s]])
        gw = np.concatenate([ew[keep_k], sw[keep_s]])
        # M0's own edges have reduced cost <= gap; add them explicitly against rounding
        gr = np.concatenate([gr, half])
        gc = np.concatenate([gc, mates0[half]])
        gw = np.concatenate([gw, oracle.exact(half, mates0[half])])
        stats["relevant_edges"] = len(gr)
        mates = _solve_components(n, gr, gc, gw, mates0, stats)
        total = float(np.sum(oracle.exact(half_of(mates), mates[half_of(mates)])))
        return PerfectMatching(mates, total, True, lower, stats)
    raise RuntimeError(f"no certificate after {max_rounds} rounds of column generation")


def half_of(mates: np.ndarray) -> np.ndarray:
    """Indices i with i < mates[i] (one end of each matched pair)."""
    return np.flatnonzero(np.arange(len(mates)) < mates)


def _milp_min_cost_perfect(n_nodes: int, rows, cols, costs) -> np.ndarray:
    """Exact min-cost perfect matching on the given edges as a 0/1 program (HiGHS branch and
    cut, zero optimality gap): mates (n_nodes,) int. Raises ValueError when infeasible."""
    from scipy.optimize import Bounds, LinearConstraint, milp
    from scipy.sparse import csr_matrix

    e = len(rows)
    inc = csr_matrix((np.ones(2 * e), (np.concatenate([rows, cols]),
                                       np.concatenate([np.arange(e), np.arange(e)]))),
                     shape=(n_nodes, e))
    res = milp(np.asarray(costs, dtype=np.float64), constraints=LinearConstraint(inc, 1, 1),
               integrality=np.ones(e), bounds=Bounds(0, 1),
               options={"mip_rel_gap": 0.0, "presolve": True})
    if res.status != 0 or res.x is None:
        raise ValueError(f"no perfect matching found on this graph ({res.message})")
    take = res.x > 0.5
    mates = np.full(n_nodes, -1, dtype=np.int64)
    mates[rows[take]] = cols[take]
    mates[cols[take]] = rows[take]
    if (mates < 0).any() or np.abs(res.x - take).max() > 1e-6:
        raise ValueError("the 0/1 program returned a fractional or imperfect matching")
    return mates


def _solve_components(n, gr, gc, gw, mates0, stats) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    adj = coo_matrix((np.ones(len(gr)), (gr, gc)), shape=(n, n))
    n_comp, label = connected_components(adj, directed=False)
    mates = mates0.copy()
    sizes = np.bincount(label, minlength=n_comp)
    stats["largest_component"] = int(sizes.max())
    big = np.flatnonzero(sizes > 2)
    if len(big) == 0:
        return mates
    # unique edges per component
    a, b = np.minimum(gr, gc), np.maximum(gr, gc)
    key, first = np.unique(a * n + b, return_index=True)
    a, b, w = a[first], b[first], gw[first]
    ecomp = label[a]
    for comp in big:
        nodes = np.flatnonzero(label == comp)
        local = np.full(n, -1, dtype=np.int64)
        local[nodes] = np.arange(len(nodes))
        sel = ecomp == comp
        try:
            sub = _milp_min_cost_perfect(len(nodes), local[a[sel]], local[b[sel]], w[sel])
        except ValueError:
            # HiGHS can stop with a solve error on some degenerate instances: use the blossom
            stats["blossom_fallbacks"] = stats.get("blossom_fallbacks", 0) + 1
            sub = _blossom_min_cost_perfect(len(nodes), local[a[sel]], local[b[sel]], w[sel])
        mates[nodes] = nodes[sub]
    return mates


def min_cost_perfect_matching(signatures=None, *, cost_matrix=None, cap: float | None = None,
                              k: int = DEFAULT_K, block_rows: int = 1024,
                              power: float = 1.0, cross=None) -> PerfectMatching:
    """Certified minimum-cost perfect matching of chi2 signatures (or of a dense cost matrix).

    Parameters
    ----------
    signatures : (n, D) float64, non-negative, already cue-weighted; cost = chi2 between rows,
        raised to ``power`` (0 < power <= 1; :data:`COST_POWER` is the matching cost)
    cost_matrix : (n, n) float64 symmetric, alternative to ``signatures`` (tests, small inputs)
    cap : float or None, cap every cost at this value (stray handling)
    k : candidate neighbours per node (only speed depends on it, not the result)
    block_rows : rows per block in the all-pairs sweeps (memory ~ block_rows * n * 8 bytes)
    cross : None or ``(cross_signatures, labels)``: (n, D) float64 signatures under a second
        weighting and (n,) int labels; a pair whose labels differ, or either label is negative,
        costs chi2 on ``cross_signatures`` (the cross-mode weights of :func:`match_socks`)

    Returns
    -------
    PerfectMatching
        ``mates`` (n,) int64; for odd n one node gets -1 (matched to a "fake sock" that costs
        the same with everybody, so the choice of constant never changes the optimum).
    """
    if (signatures is None) == (cost_matrix is None):
        raise ValueError("give exactly one of signatures or cost_matrix")
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    power = check_cost_power(power)
    if signatures is not None:
        x = validate_signatures(signatures)
        n = len(x)
        if cross is not None:
            xc = validate_signatures(cross[0], length=x.shape[1])
            labels = np.asarray(cross[1], dtype=np.int64)
            if len(xc) != n or labels.shape != (n,):
                raise ValueError(f"cross needs {n} signatures and {n} labels, got {len(xc)} "
                                 f"and {labels.shape}")
            cross = (xc, labels)
        if cap is not None:
            return _capped_matching(_Chi2Oracle(x, None, power, cross), cap,
                                    block_rows=block_rows)
        if n % 2:
            # fake sock: a zero row plus a constant cost to all is handled by the dense wrapper
            # below only for small n; for chi2 we add a zero signature and compensate
            return _odd_with_fake(x, cap=cap, k=k, block_rows=block_rows, power=power,
                                  cross=cross)
        oracle = _Chi2Oracle(x, cap, power, cross)
    else:
        cm = np.asarray(cost_matrix, dtype=np.float64)
        if cm.ndim != 2 or cm.shape[0] != cm.shape[1]:
            raise ValueError(f"cost_matrix must be square (n, n), got shape {cm.shape}")
        if not np.isfinite(cm).all():
            raise ValueError("cost_matrix must be finite")
        if not np.allclose(cm, cm.T):
            raise ValueError("cost_matrix must be symmetric")
        n = len(cm)
        if cap is not None:
            return _capped_matching(_DenseOracle(cm), cap, block_rows=block_rows)
        if n % 2:
            big = np.zeros((n + 1, n + 1))
            big[:n, :n] = cm
            pm = _perfect_matching_core(_DenseOracle(big), k=k, block_rows=block_rows)
            return _drop_fake(pm, n)
        oracle = _DenseOracle(cm)
    return _perfect_matching_core(oracle, k=k, block_rows=block_rows)


def _capped_matching(oracle, cap: float, *, block_rows: int) -> PerfectMatching:
    """Exact minimum of ``sum_{e in M} c_e + cap * floor(unmatched / 2)`` over all matchings M.

    This equals the min-cost perfect matching with costs capped at ``cap`` (a capped pair is two
    strays; odd counts add the free fake sock), and is solved as a maximum-weight matching with
    weights ``cap - c_e`` on the edges cheaper than ``cap`` only: every such edge is found by the
    Hellinger-bounded sweep (pairs whose lower bound reaches ``cap`` cannot be cheaper), so the
    result is exact on the full graph. Components of that sparse graph are solved apart: a single
    edge is taken, larger ones by HiGHS (0/1 program, degree <= 1, zero gap).
    """
    if not np.isfinite(cap) or cap <= 0:
        raise ValueError(f"cap must be a positive finite number, got {cap}")
    n = oracle.n
    zero_y = np.zeros(n)
    r, c = _sweep(oracle, zero_y, cap, np.empty(0, np.int64), block_rows)
    w = oracle.exact(r, c) if len(r) else np.empty(0)
    keep = w < cap
    r, c, w = r[keep], c[keep], w[keep]
    mates = np.full(n, -1, dtype=np.int64)
    stats = {"n": n, "cap": float(cap), "edges_below_cap": int(len(r)), "largest_component": 0}
    if len(r):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        _, label = connected_components(coo_matrix((np.ones(len(r)), (r, c)), shape=(n, n)),
                                        directed=False)
        ecomp = label[r]
        order = np.argsort(ecomp, kind="stable")
        bounds = np.flatnonzero(np.diff(ecomp[order])) + 1
        for sel in np.split(order, bounds):
            if len(sel) == 1:
                e = sel[0]
                mates[r[e]], mates[c[e]] = c[e], r[e]
                continue
            nodes = np.unique(np.concatenate([r[sel], c[sel]]))
            stats["largest_component"] = max(stats["largest_component"], len(nodes))
            local = np.searchsorted(nodes, np.concatenate([r[sel], c[sel]]))
            sub = _milp_max_weight(len(nodes), local[:len(sel)], local[len(sel):], cap - w[sel])
            for a, b in sub:
                mates[nodes[a]], mates[nodes[b]] = nodes[b], nodes[a]
    h = half_of(mates)
    matched = float(np.sum(oracle.exact(h, mates[h]))) if len(h) else 0.0
    unmatched = int(np.sum(mates < 0))
    total = matched + cap * (unmatched // 2)
    return PerfectMatching(mates, total, True, total, stats)


def _milp_max_weight(n_nodes: int, rows, cols, weights) -> list[tuple[int, int]]:
    """Maximum-weight (not necessarily perfect) matching as a 0/1 program (HiGHS, zero gap)."""
    from scipy.optimize import Bounds, LinearConstraint, milp
    from scipy.sparse import csr_matrix

    e = len(rows)
    inc = csr_matrix((np.ones(2 * e), (np.concatenate([rows, cols]),
                                       np.concatenate([np.arange(e), np.arange(e)]))),
                     shape=(n_nodes, e))
    res = milp(-np.asarray(weights, dtype=np.float64), constraints=LinearConstraint(inc, 0, 1),
               integrality=np.ones(e), bounds=Bounds(0, 1), options={"mip_rel_gap": 0.0})
    if res.status == 0 and res.x is not None and np.abs(res.x - (res.x > 0.5)).max() <= 1e-6:
        take = np.flatnonzero(res.x > 0.5)
        return [(int(rows[t]), int(cols[t])) for t in take]
    # HiGHS can stop with a solve error on some degenerate instances: use the blossom
    import networkx as nx

    g = nx.Graph()
    g.add_weighted_edges_from((int(a), int(b), float(w)) for a, b, w in zip(rows, cols, weights))
    return [(int(a), int(b)) for a, b in nx.max_weight_matching(g)]


class _FakeOracle:
    """Wraps an oracle of n nodes with a fake node n whose every edge costs 0."""

    def __init__(self, inner):
        self.inner = inner
        self.n = inner.n + 1

    def exact(self, rows, cols):
        rows = np.asarray(rows)
        cols = np.asarray(cols)
        out = np.zeros(len(rows))
        real = (rows < self.inner.n) & (cols < self.inner.n)
        if real.any():
            out[real] = self.inner.exact(rows[real], cols[real])
        return out

    def lower_bound_block(self, start, stop):
        m = self.inner.n
        out = np.zeros((stop - start, self.n))
        if start < m:
            out[: min(stop, m) - start, :m] = self.inner.lower_bound_block(start, min(stop, m))
        return out


def _odd_with_fake(x, *, cap, k, block_rows, power=1.0, cross=None) -> PerfectMatching:
    n = len(x)
    pm = _perfect_matching_core(_FakeOracle(_Chi2Oracle(x, cap, power, cross)), k=k,
                                block_rows=block_rows)
    return _drop_fake(pm, n)


def _drop_fake(pm: PerfectMatching, n: int) -> PerfectMatching:
    mates = pm.mates[:n].copy()
    mates[mates == n] = -1
    return PerfectMatching(mates, pm.total_cost, pm.certified, pm.lower_bound, pm.stats)


#: the flat modes a sock lies in (the sock model's ``SockFit.mode`` for a flat sock)


def mode_labels(modes, n: int) -> np.ndarray:
    """(n,) int64 index of each sock's flat mode in :data:`FLAT_MODES`, -1 where unknown
    (None, "bunched", or ``modes`` None altogether). Other strings raise ValueError."""
    if modes is None:
        return np.full(n, -1, dtype=np.int64)
    modes = list(modes)
    if len(modes) != n:
        raise ValueError(f"modes needs one entry per signature ({n}), got {len(modes)}")
    out = np.full(n, -1, dtype=np.int64)
    for i, m in enumerate(modes):
        if m in FLAT_MODES:
            out[i] = FLAT_MODES.index(m)
        elif m not in (None, "bunched"):
            raise ValueError(f"mode of sock {i} must be one of {FLAT_MODES}, 'bunched' or None, "
                             f"got {m!r}")
    return out


def signature_costs(signature, others, *, cue_weights: dict | None = None,
                    layout: SignatureLayout | None = None,
                    cost_power: float | None = None) -> np.ndarray:
    """Matching cost of one signature against each of ``others``, in :func:`match_socks`'s units
    (``chi2_w ** cost_power``).

    Parameters
    ----------
    signature : (D,) float64, non-negative
    others : (n, D) float64, non-negative
    cue_weights : {cue: weight} or None (plain chi2); needs ``layout`` (default: the
        :func:`sock_signature` layout)
    cost_power : float in (0, 1] or None (:data:`COST_POWER`)

    Returns
    -------
    (n,) float64
    """
    power = check_cost_power(COST_POWER if cost_power is None else cost_power)
    y = validate_signatures(others)
    x = validate_signatures(np.asarray(signature, dtype=np.float64).reshape(1, -1),
                            length=y.shape[1])
    if cue_weights is not None:
        layout = default_layout() if layout is None else layout
        if y.shape[1] != layout.length:
            raise ValueError(f"cue_weights need signatures of length {layout.length} (the "
                             f"layout's), got {y.shape[1]}")
        w = layout.weight_vector(cue_weights)[None, :]
        x, y = x * w, y * w
    return chi2_rows(np.repeat(x, len(y), axis=0), y) ** power


def _confidences(x: np.ndarray, pairs: list[tuple[int, int, float]], *, k: int = DEFAULT_K,
                 power: float = 1.0, cross=None):
    """Ratio-margin confidence of each pair against each sock's cheapest rival (k candidates)."""
    n = len(x)
    if n < 3 or not pairs:
        return [1.0 for _ in pairs]
    oracle = _Chi2Oracle(x, None, power, cross)
    kk = min(k + 1, n - 1)
    rows, cols = _knn_candidates(oracle, kk, 1024)
    costs = oracle.exact(rows, cols)
    rows = rows.reshape(n, kk)
    cols = cols.reshape(n, kk)
    costs = costs.reshape(n, kk)
    out = []
    for i, j, c in pairs:
        alt = np.inf
        for a, b in ((i, j), (j, i)):
            m = cols[a] != b
            if m.any():
                alt = min(alt, float(costs[a][m].min()))
        if not np.isfinite(alt) or alt <= 0:
            out.append(0.0 if c > 0 or alt <= 0 else 1.0)
        else:
            out.append(float(np.clip(1.0 - c / alt, 0.0, 1.0)))
    return out


def match_socks(signatures, *, method: str = "optimal", stray_cost: float | None = None,
                cue_weights: dict | None = None, layout: SignatureLayout | None = None,
                k: int = DEFAULT_K, confidence_intercept: float | None = None,
                cost_power: float | None = None, modes=None,
                cross_mode_weights: dict | None = None) -> Matching:
    """Pair socks by their signatures.

    The cost of a pair is ``chi2_w(x_i, x_j) ** cost_power``, the weighted chi2 raised to
    :data:`COST_POWER` (see there: why the square root) unless told otherwise.

    Parameters
    ----------
    signatures : (n, D) float64, non-negative, from :func:`sock_signature`
    method : "greedy" (best pair first, remove both, repeat) or "optimal" (certified
        minimum-cost perfect matching; for odd n one sock pairs with a fake sock: the stray)
    stray_cost : float or None. None: pair everybody (perfect matching). A float s: a sock may
        stay unpaired at cost s/2, i.e. no pair costing more than s is accepted (optimal: exact
        under that penalty; greedy: stop at the first pair over s). ``learned_stray_cost()``
        gives the learned value.
    cue_weights : {cue: weight} or None (None: the learned weights when ``layout`` is given,
        else plain chi2 on the whole signature)
    layout : SignatureLayout of the signatures (needed for cue weights); default: the layout of
        :func:`sock_signature` when the length matches it
    k : candidate neighbours per sock for the optimal method (speed only)
    confidence_intercept : float or None: the learned model's intercept ``b``
        (``load_pairing_model()["confidence_intercept"]``, with its cue weights); each pair's
        confidence is then its mate probability ``sigmoid(b - cost)``. None: the ratio margin.
    cost_power : float in (0, 1] or None (None: :data:`COST_POWER`); 1 is the plain chi2 sum.
        ``stray_cost``, ``Pair.cost`` and ``total_cost`` are in these units.
    modes : None or one flat mode per sock (:data:`FLAT_MODES`: "sideways", "heel_up",
        "heel_down"; None for unknown), the perception's ``mode``. With ``cross_mode_weights``,
        two socks of the same known mode are costed with ``cue_weights`` and every other pair
        (different or unknown modes) with ``cross_mode_weights``.
    cross_mode_weights : {cue: weight} or None, the learned model's ``cross_mode_cue_weights``
        (cues that survive a change of silhouette, calibrated with the same intercept). None:
        ``cue_weights`` for every pair, ``modes`` ignored.

    Returns
    -------
    Matching
    """
    if method not in ("greedy", "optimal"):
        raise ValueError(f"method must be 'greedy' or 'optimal', got {method!r}")
    if stray_cost is not None and (not np.isfinite(stray_cost) or stray_cost <= 0):
        raise ValueError(f"stray_cost must be a positive finite number or None, got {stray_cost}")
    power = check_cost_power(COST_POWER if cost_power is None else cost_power)
    raw = validate_signatures(signatures)
    if layout is None and cue_weights is not None:
        layout = default_layout()
        if raw.shape[1] != layout.length:
            raise ValueError(f"cue_weights need signatures of length {layout.length} "
                             f"(the sock_signature layout), got {raw.shape[1]}; pass layout=")
    x = weighted_signatures(raw, layout=layout, cue_weights=cue_weights)
    n = len(x)
    cross = None
    if cross_mode_weights is not None:
        if layout is None:
            layout = default_layout()
        labels = mode_labels(modes, n)
        cross = (weighted_signatures(raw, layout=layout, cue_weights=cross_mode_weights), labels)
    if method == "greedy":
        dense = pairwise_chi2(x)
        if cross is not None:
            lab = cross[1]
            same = (lab[:, None] == lab[None, :]) & (lab[:, None] >= 0)
            dense = np.where(same, dense, pairwise_chi2(cross[0]))
        dense = dense ** power
        ij = greedy_matching(dense, stray_cost=stray_cost)
        trip = [(i, j, float(dense[i, j])) for i, j in ij]
        certified, lower, stats = False, float("nan"), {}
    else:
        pm = min_cost_perfect_matching(x, cap=stray_cost, k=k, power=power, cross=cross)
        h = half_of(pm.mates)
        cst = (_Chi2Oracle(x, None, power, cross).exact(h, pm.mates[h]) if len(h)
               else np.empty(0))
        trip = [(int(i), int(pm.mates[i]), float(c)) for i, c in zip(h, cst)
                if stray_cost is None or c <= stray_cost]
        certified, lower, stats = pm.certified, pm.lower_bound, pm.stats
    trip.sort(key=lambda t: (t[2], t[0], t[1]))
    if confidence_intercept is not None:
        if not np.isfinite(confidence_intercept):
            raise ValueError(f"confidence_intercept must be finite, got {confidence_intercept}")
        conf = [float(1.0 / (1.0 + np.exp(-(confidence_intercept - c)))) for _, _, c in trip]
    else:
        conf = _confidences(x, trip, k=k, power=power, cross=cross)
    pairs = tuple(Pair(i, j, c, f) for (i, j, c), f in zip(trip, conf))
    used = {p.i for p in pairs} | {p.j for p in pairs}
    strays = tuple(i for i in range(n) if i not in used)
    return Matching(pairs=pairs, strays=strays, total_cost=float(sum(p.cost for p in pairs)),
                    method=method, certified=certified, lower_bound=lower,
                    stats=dict(stats, cost_power=power))
