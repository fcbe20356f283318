"""Matching: greedy, certified optimal (pruned) vs exact networkx, strays, validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.perception.pairing.learn import learn_stray_cost
from daemon.perception.pairing.matching import (
    COST_POWER,
    chi2_rows,
    exact_perfect_matching_networkx,
    greedy_matching,
    half_of,
    match_socks,
    min_cost_perfect_matching,
    pairwise_chi2,
)
from daemon.perception.pairing.signature import validate_signatures


def _pairs_instance(n_socks: int, *, dim: int, noise: float, rng) -> np.ndarray:
    """Histogram signatures where socks 2m and 2m+1 are mates (a shared base + noise)."""
    base = rng.dirichlet(np.full(dim, 0.5), size=(n_socks + 1) // 2)
    x = np.repeat(base, 2, axis=0)[:n_socks] * np.exp(noise * rng.normal(size=(n_socks, dim)))
    return x / x.sum(axis=1, keepdims=True)


def _reference_cost(cost: np.ndarray) -> float:
    n = len(cost)
    if n % 2:
        padded = np.zeros((n + 1, n + 1))
        padded[:n, :n] = cost
        cost = padded
    return exact_perfect_matching_networkx(cost)[1]


def _matched_cost(cost: np.ndarray, mates: np.ndarray) -> float:
    h = half_of(mates)
    return float(cost[h, mates[h]].sum())


# ---- chi2 golden values ------------------------------------------------------------------


def test_chi2_golden():
    x = np.array([[0.5, 0.5, 0.0], [1.0, 0.0, 0.0]])
    y = np.array([[0.5, 0.0, 0.5], [1.0, 0.0, 0.0]])
    # (0 + 0.25/0.5 + 0.25/0.5) = 1.0 ; identical rows 0 (0/0 counted as 0)
    np.testing.assert_allclose(chi2_rows(x, y), [1.0, 0.0])
    d = pairwise_chi2(np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]]))
    np.testing.assert_allclose(d, [[0, 2, 2 / 3], [2, 0, 2 / 3], [2 / 3, 2 / 3, 0]])


def test_greedy_golden():
    # 0-1 cheapest (1), then 2-3 (5) although 0-2 + 1-3 would be cheaper in total (2 + 2)
    c = np.array([[0, 1, 2, 9], [1, 0, 9, 2], [2, 9, 0, 5], [9, 2, 5, 0]], dtype=float)
    assert greedy_matching(c) == [(0, 1), (2, 3)]
    mates, total = exact_perfect_matching_networkx(c)
    assert total == 4.0 and mates.tolist() == [2, 3, 0, 1]
    pm = min_cost_perfect_matching(cost_matrix=c, k=1)
    assert pm.certified and pm.total_cost == pytest.approx(4.0)
    assert pm.mates.tolist() == [2, 3, 0, 1]


# ---- greedy vs optimal ---------------------------------------------------------------------


def test_greedy_and_optimal_agree_on_easy_sets():
    rng = np.random.default_rng(3)
    x = _pairs_instance(40, dim=32, noise=0.02, rng=rng)
    g = match_socks(x, method="greedy")
    o = match_socks(x, method="optimal")
    pairs_g = {(p.i, p.j) for p in g.pairs}
    pairs_o = {(p.i, p.j) for p in o.pairs}
    assert pairs_g == pairs_o == {(2 * m, 2 * m + 1) for m in range(20)}
    assert o.certified and o.stats["assignment_two_cycles"]
    assert all(0.5 < p.confidence <= 1.0 for p in o.pairs)


@pytest.mark.parametrize("seed", range(6))
def test_optimal_never_costs_more_than_greedy(seed):
    rng = np.random.default_rng(seed)
    x = _pairs_instance(int(rng.integers(4, 50)), dim=8, noise=1.5, rng=rng)
    g = match_socks(x, method="greedy")
    o = match_socks(x, method="optimal")
    assert o.total_cost <= g.total_cost + 1e-12
    assert len(o.pairs) == len(g.pairs) == len(x) // 2


@pytest.mark.parametrize("n", [1, 3, 7, 21])
def test_odd_counts_leave_exactly_one_stray(n):
    rng = np.random.default_rng(n)
    x = _pairs_instance(n, dim=10, noise=0.3, rng=rng)
    for method in ("greedy", "optimal"):
        m = match_socks(x, method=method)
        assert len(m.strays) == 1
        assert len(m.pairs) == n // 2
        seen = sorted([p.i for p in m.pairs] + [p.j for p in m.pairs] + list(m.strays))
        assert seen == list(range(n))


def test_empty_and_single():
    assert match_socks(np.zeros((0, 4))).pairs == ()
    m = match_socks(np.ones((1, 4)))
    assert m.pairs == () and m.strays == (0,)


# ---- the pruned, certified matching equals the exact full-graph matching -------------------


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 36), dim=st.integers(1, 12), k=st.integers(1, 6),
       noise=st.sampled_from([0.05, 0.5, 3.0]), seed=st.integers(0, 2**32 - 1),
       cap_quantile=st.sampled_from([None, 0.2, 0.6]), power=st.sampled_from([1.0, 0.5, 0.3]))
def test_pruned_equals_exact_full_graph(n, dim, k, noise, seed, cap_quantile, power):
    rng = np.random.default_rng(seed)
    x = _pairs_instance(n, dim=dim, noise=noise, rng=rng)
    cost = pairwise_chi2(x) ** power
    cap = None
    if cap_quantile is not None and n > 1:
        cap = float(np.quantile(cost[np.triu_indices(n, 1)], cap_quantile)) + 1e-6
        cost = np.minimum(cost, cap)
    pm = min_cost_perfect_matching(x, k=k, cap=cap, power=power)
    ref = _reference_cost(cost)
    assert pm.certified
    assert pm.lower_bound <= ref + 1e-9
    valid = pm.mates >= 0
    assert np.all(pm.mates[pm.mates[valid]] == np.flatnonzero(valid))
    if cap is None:
        assert _matched_cost(cost, pm.mates) == pytest.approx(ref, rel=1e-9, abs=1e-12)
        assert (pm.mates < 0).sum() == n % 2
    else:
        # capped: pairs over the cap become two strays; the objective is the capped optimum
        assert pm.total_cost == pytest.approx(ref, rel=1e-9, abs=1e-12)
        h = half_of(pm.mates)
        assert np.all(cost[h, pm.mates[h]] < cap)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 24), seed=st.integers(0, 2**32 - 1), k=st.integers(1, 4))
def test_pruned_equals_exact_on_arbitrary_cost_matrices(n, seed, k):
    rng = np.random.default_rng(seed)
    a = rng.random((n, n)) ** 3
    cost = a + a.T
    np.fill_diagonal(cost, 0)
    pm = min_cost_perfect_matching(cost_matrix=cost, k=k)
    assert _matched_cost(cost, pm.mates) == pytest.approx(_reference_cost(cost), rel=1e-9,
                                                          abs=1e-12)


def test_scale_1000_is_certified_and_fast():
    import time

    rng = np.random.default_rng(11)
    x = _pairs_instance(1000, dim=128, noise=0.2, rng=rng)
    t0 = time.perf_counter()
    m = match_socks(x)
    elapsed = time.perf_counter() - t0
    assert m.certified
    assert {(p.i, p.j) for p in m.pairs} == {(2 * i, 2 * i + 1) for i in range(500)}
    assert elapsed < 10.0  # the benchmark holds the real timing goal; this catches blow-ups


def test_match_socks_costs_are_chi2_to_the_cost_power():
    rng = np.random.default_rng(3)
    x = _pairs_instance(12, dim=6, noise=0.3, rng=rng)
    d = pairwise_chi2(x)
    for power in (1.0, COST_POWER, 0.25):
        for method in ("greedy", "optimal"):
            m = match_socks(x, method=method, cost_power=power)
            assert m.stats["cost_power"] == power
            for p in m.pairs:
                assert p.cost == pytest.approx(d[p.i, p.j] ** power, rel=1e-12)
    assert match_socks(x).stats["cost_power"] == COST_POWER
    for bad in (0.0, -1.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="cost power"):
            match_socks(x, cost_power=bad)


def test_square_root_cost_keeps_one_dissimilar_true_pair():
    # the world 1.5 case: mates (0, 1) at 2.33 and (2, 3) at 3.55; the wrong pairs (0, 3) and
    # (1, 2) at 2.49 + 3.36 cost less in summed chi2, more in summed root chi2
    c = np.array([[0.0, 2.33, 3.80, 2.49], [2.33, 0.0, 3.36, 3.78],
                  [3.80, 3.36, 0.0, 3.55], [2.49, 3.78, 3.55, 0.0]])
    chi2_mates, _ = exact_perfect_matching_networkx(c)
    root_mates, _ = exact_perfect_matching_networkx(np.sqrt(c))
    assert chi2_mates.tolist() == [3, 2, 1, 0]
    assert root_mates.tolist() == [1, 0, 3, 2]
    assert greedy_matching(c) == [(0, 1), (2, 3)]


# ---- strays -----------------------------------------------------------------------------


def test_stray_cost_leaves_strays_unpaired():
    rng = np.random.default_rng(5)
    pairs = _pairs_instance(20, dim=40, noise=0.05, rng=rng)
    strays = rng.dirichlet(np.full(40, 0.5), size=5)
    x = np.vstack([pairs, strays])
    ids = [i // 2 for i in range(20)] + [None] * 5
    learned = learn_stray_cost(x, ids)
    s = learned["stray_cost"]
    assert learned["mate_cost_quantiles"][-1] < s < learned["rival_cost_quantiles"][0]
    for method in ("greedy", "optimal"):
        m = match_socks(x, method=method, stray_cost=s)
        assert {(p.i, p.j) for p in m.pairs} == {(2 * i, 2 * i + 1) for i in range(10)}
        assert m.strays == tuple(range(20, 25))
        assert all(p.cost <= s for p in m.pairs)


# ---- validation -------------------------------------------------------------------------


def test_bad_signatures_rejected():
    good = np.full((4, 3), 0.25)
    bad = good.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        match_socks(bad)
    with pytest.raises(ValueError, match="non-negative"):
        match_socks(-good)
    with pytest.raises(ValueError, match="2-D"):
        match_socks(np.ones(5))
    with pytest.raises(ValueError, match="length 7"):
        validate_signatures(good, length=7)
    with pytest.raises(ValueError, match="method"):
        match_socks(good, method="hungarian")
    with pytest.raises(ValueError, match="stray_cost"):
        match_socks(good, stray_cost=-1.0)
    with pytest.raises(ValueError, match="symmetric"):
        min_cost_perfect_matching(cost_matrix=np.array([[0, 1], [2, 0]], dtype=float))


def test_solver_failure_falls_back_to_blossom(monkeypatch):
    import daemon.perception.pairing.matching as pairing

    def broken(*args, **kwargs):
        raise ValueError("simulated HiGHS solve error")

    monkeypatch.setattr(pairing, "_milp_min_cost_perfect", broken)
    rng = np.random.default_rng(10)  # an instance whose relevant graph has a 10-node component
    a = rng.random((14, 14)) ** 3
    cost = a + a.T
    np.fill_diagonal(cost, 0)
    pm = min_cost_perfect_matching(cost_matrix=cost, k=1)
    assert pm.stats.get("blossom_fallbacks", 0) >= 1
    assert _matched_cost(cost, pm.mates) == pytest.approx(_reference_cost(cost), rel=1e-9)


# ---- modes: same-mode and cross-mode weightings ---------------------------------------------


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 30), seed=st.integers(0, 2**32 - 1), k=st.integers(1, 5),
       cap_quantile=st.sampled_from([None, 0.3]), method=st.sampled_from(["optimal", "greedy"]))
def test_cross_mode_matching_equals_exact_on_the_mixed_cost(n, seed, k, cap_quantile, method):
    from daemon.perception.pairing.matching import FLAT_MODES, mode_labels

    rng = np.random.default_rng(seed)
    x = _pairs_instance(n, dim=8, noise=0.4, rng=rng)
    xc = x * rng.uniform(0.2, 2.0, size=8)[None, :]   # another weighting of the same socks
    modes = [FLAT_MODES[int(q)] if q < 3 else None for q in rng.integers(0, 4, size=n)]
    lab = mode_labels(modes, n)
    same = (lab[:, None] == lab[None, :]) & (lab[:, None] >= 0)
    cost = np.where(same, pairwise_chi2(x), pairwise_chi2(xc)) ** COST_POWER
    cap = None
    if cap_quantile is not None and n > 1:
        cap = float(np.quantile(cost[np.triu_indices(n, 1)], cap_quantile)) + 1e-6
    wx = {f"c{i}": 1.0 for i in range(8)}
    if method == "optimal":
        pm = min_cost_perfect_matching(x, k=k, cap=cap, power=COST_POWER, cross=(xc, lab))
        capped = cost if cap is None else np.minimum(cost, cap)
        ref = _reference_cost(capped)
        assert pm.certified
        if cap is None:
            assert _matched_cost(cost, pm.mates) == pytest.approx(ref, rel=1e-9, abs=1e-12)
        else:
            assert pm.total_cost == pytest.approx(ref, rel=1e-9, abs=1e-12)
    else:
        from daemon.perception.pairing.signature import SignatureLayout

        layout = SignatureLayout({f"c{i}": slice(i, i + 1) for i in range(8)})
        ratio = {f"c{i}": float(xc[0, i] / x[0, i]) for i in range(8)}
        m = match_socks(x, method="greedy", cue_weights=wx, layout=layout, modes=modes,
                        cross_mode_weights=ratio, stray_cost=cap)
        assert [(p.i, p.j) for p in sorted(m.pairs, key=lambda p: (p.cost, p.i, p.j))] == [
            tuple(ij) for ij in greedy_matching(cost, stray_cost=cap)]


def test_mode_labels_validation():
    from daemon.perception.pairing.matching import mode_labels

    assert mode_labels(["sideways", "heel_up", "heel_down", None, "bunched"], 5).tolist() == [
        0, 1, 2, -1, -1]
    assert mode_labels(None, 3).tolist() == [-1, -1, -1]
    with pytest.raises(ValueError, match="one entry per signature"):
        mode_labels(["sideways"], 2)
    with pytest.raises(ValueError, match="mode of sock 0"):
        mode_labels(["flat"], 1)
