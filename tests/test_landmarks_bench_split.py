"""The landmark benchmark's splits (issue 16 item 3): by pair, tuning pairs apart from report pairs."""

from __future__ import annotations

import numpy as np
import pytest

from bench.landmarks import REPORT_PAIRS, pair_split


@pytest.mark.parametrize("score_on", ["report", "tuning"])
def test_pair_split_keeps_report_pairs_out_of_training(score_on):
    pairs = range(50)
    for seed in range(5):
        train, scored = pair_split(pairs, rng=np.random.default_rng(seed), score_on=score_on)
        assert not train & set(REPORT_PAIRS)
        assert not train & scored
        if score_on == "report":
            assert scored == set(REPORT_PAIRS)
        else:
            assert not scored & set(REPORT_PAIRS) and len(scored) >= len(train)
        assert len(train) == (50 - len(REPORT_PAIRS)) // 2


def test_pair_split_of_a_small_set_scores_only_its_report_pairs():
    train, scored = pair_split(range(10), rng=np.random.default_rng(0))
    assert scored == {p for p in REPORT_PAIRS if p < 10}
    assert len(train) == 3 and not train & scored


def test_pair_split_refuses_bad_arguments():
    with pytest.raises(ValueError, match="score_on"):
        pair_split(range(10), rng=np.random.default_rng(0), score_on="test")
    with pytest.raises(ValueError, match="tuning pairs"):
        pair_split(REPORT_PAIRS, rng=np.random.default_rng(0))


def test_toe_end_right_compares_the_two_labelled_ends():
    from bench.landmarks import toe_end_right

    label = {"toe_px": [100, 50], "opening_px": [10, 50], "truncated": False}
    assert toe_end_right([90, 60], label) is True
    assert toe_end_right([20, 40], label) is False
    assert toe_end_right([90, 60], {**label, "truncated": True}) is None
    assert toe_end_right([90, 60], {**label, "opening_px": None}) is None
