"""Learning the pairing model: non-negative logistic cue weights, calibrated confidence, strays."""

from __future__ import annotations

import numpy as np
import pytest

from daemon.perception.pairing.learn import (
    cue_distances,
    fit_nonnegative_logistic,
    learn_cue_weights_logistic,
    learn_stray_threshold,
    mate_probability,
    precision_recall,
    training_pairs,
)
from daemon.perception.pairing.matching import match_socks
from daemon.perception.pairing.modelfile import load_pairing_model, save_pairing_model
from daemon.perception.pairing.signature import SIGNATURE_VERSION, default_layout, make_layout

#: a small layout: two 8-bin "histogram" cues and a 2-value size
SMALL = make_layout(8, 8)


def _pool(rng, *, n_pairs: int, n_strays: int, good_noise=0.05, bad_noise=3.0):
    """Signatures where cue ``micro_lbp`` identifies mates, ``macro_lbp`` is noise, ``color``
    weakly identifies them, ``size`` is noise. Returns (x, ids)."""
    n = 2 * n_pairs + n_strays
    ids = [k // 2 for k in range(2 * n_pairs)] + [None] * n_strays
    parts = []
    for cue, noise in (("micro_lbp", good_noise), ("macro_lbp", bad_noise), ("color", 0.6)):
        dim = SMALL.slices[cue].stop - SMALL.slices[cue].start
        base = rng.dirichlet(np.full(dim, 0.7), size=n_pairs + n_strays)
        proto = np.vstack([np.repeat(base[:n_pairs], 2, axis=0), base[n_pairs:]])
        x = proto * np.exp(noise * rng.normal(size=(n, dim)))
        parts.append(x / x.sum(axis=1, keepdims=True))
    parts.append(rng.uniform(1.0, 3.0, (n, 2)))
    return np.hstack(parts), ids


def test_logistic_golden_separable_and_non_negative():
    rng = np.random.default_rng(0)
    # feature 0: mates small, non-mates large; feature 1: anti-informative (mates LARGE)
    mates = np.column_stack([rng.uniform(0, 1, 200), rng.uniform(2, 3, 200)])
    non = np.column_stack([rng.uniform(2, 3, 800), rng.uniform(0, 1, 800)])
    f = np.vstack([mates, non])
    y = np.r_[np.ones(200, bool), np.zeros(800, bool)]
    w, b = fit_nonnegative_logistic(f, y)
    assert w[0] > 1.0
    assert w[1] == 0.0            # would be negative without the bound
    p = mate_probability(f @ w, b)
    assert np.mean((p > 0.5) == y) == 1.0


def test_logistic_validation():
    with pytest.raises(ValueError, match="both"):
        fit_nonnegative_logistic(np.ones((4, 2)), np.ones(4, bool))
    with pytest.raises(ValueError, match=r"\(E, C\)"):
        fit_nonnegative_logistic(np.ones(4), np.ones(4, bool))


def test_mate_probability_golden():
    np.testing.assert_allclose(mate_probability([0.0, 2.0, 4.0], 2.0),
                               [1 / (1 + np.exp(-2)), 0.5, 1 / (1 + np.exp(2))])


def test_learned_weights_prefer_the_informative_cue():
    rng = np.random.default_rng(1)
    x, ids = _pool(rng, n_pairs=40, n_strays=10)
    fit = learn_cue_weights_logistic(x, ids, layout=SMALL, rng=np.random.default_rng(0))
    w = fit["cue_weights"]
    assert set(w) == set(SMALL.slices)
    assert all(v >= 0 for v in w.values())
    assert w["micro_lbp"] > 5 * max(w["macro_lbp"], 1e-9)
    # the learned weights pair the test socks better than the noisy cue alone
    xt, idt = _pool(np.random.default_rng(2), n_pairs=40, n_strays=0)
    learned = precision_recall(match_socks(xt, cue_weights=w, layout=SMALL), idt)[1]
    noisy = precision_recall(match_socks(xt, cue_weights=SMALL.only("macro_lbp"),
                                         layout=SMALL), idt)[1]
    assert learned >= 0.95 > noisy


def test_training_pairs_are_mates_and_rivals():
    rng = np.random.default_rng(3)
    x, ids = _pool(rng, n_pairs=10, n_strays=4)
    rows, cols, y = training_pairs(x, ids, layout=SMALL, rng=np.random.default_rng(0))
    assert (rows < cols).all()
    assert y.sum() == 10
    assert all((ids[i] == ids[j] and ids[i] is not None) == m for i, j, m in zip(rows, cols, y))
    d = cue_distances(x, rows, cols, layout=SMALL)
    assert d.shape == (len(rows), len(SMALL.slices)) and (d >= 0).all()


def test_stray_threshold_reaches_its_precision_on_training():
    rng = np.random.default_rng(4)
    x, ids = _pool(rng, n_pairs=30, n_strays=15, good_noise=0.15)
    w = learn_cue_weights_logistic(x, ids, layout=SMALL, rng=np.random.default_rng(0))["cue_weights"]
    st = learn_stray_threshold(x, ids, cue_weights=w, layout=SMALL, precision_target=0.95)
    m = match_socks(x, cue_weights=w, layout=SMALL, stray_cost=st["stray_cost"])
    prec, rec = precision_recall(m, ids)
    assert prec >= 0.95 and prec == pytest.approx(st["train_precision"])
    assert rec == pytest.approx(st["train_recall"]) and rec > 0.5
    with pytest.raises(ValueError, match="precision_target"):
        learn_stray_threshold(x, ids, cue_weights=w, layout=SMALL, precision_target=0.0)


def test_confidence_is_the_mate_probability():
    rng = np.random.default_rng(5)
    x, ids = _pool(rng, n_pairs=6, n_strays=0)
    w = {"micro_lbp": 3.0, "macro_lbp": 0.0, "color": 1.0, "size": 0.0}
    m = match_socks(x, cue_weights=w, layout=SMALL, confidence_intercept=1.5)
    for p in m.pairs:
        assert p.confidence == pytest.approx(float(mate_probability(p.cost, 1.5)))
    with pytest.raises(ValueError, match="confidence_intercept"):
        match_socks(x, cue_weights=w, layout=SMALL, confidence_intercept=float("nan"))


def test_shipped_model_matches_the_signature(tmp_path):
    model = load_pairing_model()
    assert model["signature_version"] == SIGNATURE_VERSION
    assert set(model["cue_weights"]) == set(default_layout().slices)
    assert np.isfinite(model["confidence_intercept"]) and model["stray_cost"] > 0
    old = dict(model, signature_version=1)
    path = tmp_path / "old.json"
    save_pairing_model(path, old)
    with pytest.raises(ValueError, match="signature version 1"):
        load_pairing_model(path)


def test_mode_weights_drop_a_cue_that_a_mode_change_scrambles():
    # two renders of one pool: in the second, cue micro_lbp of every sock is redrawn (what a
    # change of flat mode does to an orientation-bound cue); colour keeps identifying mates
    from daemon.perception.pairing.learn import learn_mode_cue_weights

    rng = np.random.default_rng(4)
    x, ids = _pool(rng, n_pairs=40, n_strays=10)
    other = x.copy()
    s = SMALL.slices["micro_lbp"]
    other[:, s] = rng.dirichlet(np.full(s.stop - s.start, 0.7), size=len(x))
    # cross pool: the first sock of each pair as it was, the second in the "other mode"
    cross = x.copy()
    cross[1::2][: 40] = other[1::2][: 40]
    modes_cross = ["sideways" if k % 2 == 0 or k >= 80 else "heel_up" for k in range(len(x))]
    fit = learn_mode_cue_weights([(x, ids, ["sideways"] * len(x)), (cross, ids, modes_cross)],
                                 layout=SMALL, rng=np.random.default_rng(0))
    same, across = fit["cue_weights"], fit["cross_mode_cue_weights"]
    assert same["micro_lbp"] > 5 * max(same["macro_lbp"], 1e-9)
    assert across["micro_lbp"] < 0.2 * same["micro_lbp"]
    assert across["color"] > 0
    assert fit["train_pairs"]["mates_cross_mode"] == 40
    assert fit["train_pairs"]["mates_same_mode"] == 40
    # with the modes known the cross-mode pool pairs better than with the same-mode weights
    m = match_socks(cross, cue_weights=same, layout=SMALL, modes=modes_cross,
                    cross_mode_weights=across, confidence_intercept=fit["confidence_intercept"])
    blind = match_socks(cross, cue_weights=same, layout=SMALL)
    assert precision_recall(m, ids)[1] >= precision_recall(blind, ids)[1] + 0.2
    with pytest.raises(ValueError, match="same mode and in different modes"):
        learn_mode_cue_weights([(x, ids, ["sideways"] * len(x))], layout=SMALL,
                               rng=np.random.default_rng(0))
