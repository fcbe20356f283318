"""Honest scoring in the benchmarks: multipacks interchangeable, splits by product, loop seeds."""

import dataclasses

import numpy as np
import pytest

from bench import loop
from bench.pairing import learning_subset, pair_accuracy, pool_composition, split_by_product
from daemon.perception.pairing.learn import precision_recall, right_pairs_possible
from daemon.perception.pairing.matching import Matching, Pair
from sim.world import DEFAULT_DIFFICULTY, pairing_key, sample_sock_specs


def _matching(pairs, n):
    return Matching(pairs=tuple(Pair(i=i, j=j, cost=1.0, confidence=0.9) for i, j in pairs),
                    strays=tuple(k for k in range(n) if all(k not in p for p in pairs)),
                    total_cost=float(len(pairs)), method="optimal")


def test_multipack_socks_of_two_pairs_are_a_right_pair():
    # socks 0-3: one multipack (two pairs, key 7); 4, 5 a pair (key 8); 6 a stray
    keys = [7, 7, 7, 7, 8, 8, None]
    assert right_pairs_possible(keys) == 3
    crossed = _matching([(0, 2), (1, 3), (4, 5)], 7)
    assert pair_accuracy(crossed, keys) == 1.0
    assert precision_recall(crossed, keys) == (1.0, 1.0)
    wrong = _matching([(0, 4), (1, 5), (2, 3), (6, 0)], 7)
    prec, rec = precision_recall(wrong, keys)
    assert prec == pytest.approx(1 / 4) and rec == pytest.approx(1 / 3)
    # plain pair ids (two socks each) score as before
    assert right_pairs_possible([0, 0, 1, 1, None, 2]) == 2


def test_learning_subset_keeps_one_pair_per_product_and_the_strays():
    ids = [0, 0, 1, 1, 2, 2, None, 3, 3]
    keys = [5, 5, 5, 5, 6, 6, None, 5, 5]
    assert learning_subset(ids, keys).tolist() == [0, 1, 4, 5, 6]


def test_split_by_product_keeps_mates_and_multipack_siblings_together():
    specs = sample_sock_specs(120, rng=3, n_strays=20,
                              difficulty=dataclasses.replace(DEFAULT_DIFFICULTY,
                                                             multipack_share=0.5))
    ids = [s.pair_id for s in specs]
    keys = [pairing_key(s) for s in specs]
    a, b = split_by_product(ids, keys, rng=np.random.default_rng(0))
    assert sorted(np.concatenate([a, b]).tolist()) == list(range(len(specs)))
    side_a = {keys[i] for i in a if keys[i] is not None}
    side_b = {keys[i] for i in b if keys[i] is not None}
    assert side_a and side_b and not side_a & side_b
    comp = pool_composition(ids, keys)
    assert comp["pairs"] == 50 and comp["strays"] == 20 and comp["right_pairs_possible"] == 50
    assert comp["pairs_in_multipacks"] > 0 and comp["products"] < 50


def test_loop_reports_seeds_never_used_for_tuning():
    tuning, report = set(loop.SEED_SETS["tuning"]), set(loop.SEED_SETS["report"])
    assert len(report) == loop.N_SCENARIOS and not tuning & report
    assert loop.scenario_seeds("report", quick=True) == tuple(sorted(report))[:loop.N_QUICK]
    with pytest.raises(ValueError, match="seed_set"):
        loop.scenario_seeds("test", quick=False)


def test_tuning_chooses_on_held_out_halves_of_the_tuning_pool(monkeypatch):
    from bench import pairing
    from daemon.perception.pairing.signature import default_layout

    monkeypatch.setattr(pairing, "TUNING_SPLITS", 1)
    rng = np.random.default_rng(4)
    x = pairing._timing_instance(40, rng)            # 20 designs, mates consecutive
    x = np.vstack([x, pairing._timing_instance(6, rng)[::2]])     # 3 strays
    ids = [i // 2 for i in range(40)] + [None] * 3
    keys = [k // 4 for k in range(40)] + [None] * 3   # multipacks of two pairs
    layout = default_layout()
    raw = x[:, layout.slices["color"]]
    out = pairing.tuning(x, ids, keys, raw, layout=layout)
    for what in ("cost_power", "hue_kernel"):
        cands = out[what]["candidates"]
        assert out[what]["chosen"] in {float(k) if what == "cost_power" else k for k in cands}
        assert out[what]["shipped_agrees"] == (out[what]["chosen"] == out[what]["shipped"])
        for scores in cands.values():
            assert 0.0 <= scores["perfect_matching_accuracy"] <= 1.0
    assert out["hue_kernel"]["shipped"] == "quarter_half_quarter"


def test_simulator_scores_two_socks_of_one_multipack_as_a_right_pair():
    from sim.cell.rules import SockState

    packs = dataclasses.replace(DEFAULT_DIFFICULTY, multipack_share=1.0, lookalike_share=0.0)
    specs = sample_sock_specs(8, rng=2, difficulty=packs)
    states = [SockState(index=i, spec=s, pair_id=s.pair_id, mode="sideways", inside_out=False,
                        xy_m=np.zeros(2), yaw_rad=0.0) for i, s in enumerate(specs)]
    same = [b for b in states[2:] if pairing_key(b.spec) == pairing_key(states[0].spec)]
    other = [b for b in states if pairing_key(b.spec) != pairing_key(states[0].spec)]
    assert same and other
    assert states[0].pairs_with(states[1]) and states[0].pairs_with(same[0])
    assert same[0].pair_id != states[0].pair_id and not states[0].pairs_with(other[0])
