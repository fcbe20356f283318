"""The pairing benchmark's learning (bench/pairing.py): the stray threshold on held-out halves."""

import numpy as np
import pytest

from bench import pairing
from daemon.perception.pairing.signature import make_layout

#: two 8-bin histogram cues and a 2-value size (as tests/perception/pairing use)
SMALL = make_layout(8, 8)


def _by_mode(rng, *, n_pairs=24, n_strays=8):
    """The same socks' signatures in each flat mode: cue micro_lbp identifies mates, the mode
    adds noise of its own; pair ids double as pairing keys."""
    n = 2 * n_pairs + n_strays
    ids = [k // 2 for k in range(2 * n_pairs)] + [None] * n_strays
    by_mode = {}
    for m, mode in enumerate(pairing.FLAT_MODES):
        parts = []
        for c, (cue, noise) in enumerate((("micro_lbp", 0.1), ("macro_lbp", 3.0), ("color", 0.5))):
            dim = SMALL.slices[cue].stop - SMALL.slices[cue].start
            base = np.random.default_rng([7, c]).dirichlet(np.full(dim, 0.7), size=n_pairs + n_strays)
            proto = np.vstack([np.repeat(base[:n_pairs], 2, axis=0), base[n_pairs:]])
            x = proto * np.exp(noise * (1 + 0.3 * m) * rng.normal(size=(n, dim)))
            parts.append(x / x.sum(axis=1, keepdims=True))
        parts.append(rng.uniform(1.0, 3.0, (n, 2)))
        by_mode[mode] = np.hstack(parts)
    return by_mode, ids


def test_stray_threshold_is_learned_on_held_out_halves():
    by_mode, ids = _by_mode(np.random.default_rng(0))
    held = pairing.held_out_stray_threshold(by_mode, ids, ids, layout=SMALL, precision_target=0.98, seed=0)
    assert len(held["folds"]) == 2 and held["precision_target"] == 0.98
    assert held["stray_cost"] == pytest.approx(np.mean([f["stray_cost"] for f in held["folds"]]))
    # each fold is scored on its own half only: the two halves cover the pool once
    assert sum(f["n_socks"] for f in held["folds"]) == len(ids)
    model = pairing.learn_mode_model(by_mode, ids, ids, layout=SMALL, precision_target=0.98, seed=0)
    assert model["stray_cost"] == held["stray_cost"]
    with pytest.raises(ValueError, match="folds"):
        pairing.held_out_stray_threshold(by_mode, ids, ids, layout=SMALL, precision_target=0.98, seed=0, folds=3)
