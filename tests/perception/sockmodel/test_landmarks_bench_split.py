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


def test_repeated_fit_cpu_ms_times_fit_and_observe_on_the_same_socks(monkeypatch):
    from types import SimpleNamespace

    import bench.landmarks as bl
    from daemon.perception.sockmodel.model import FitSettings, UNKNOWN_MODE_CONFIGURATIONS

    mask = np.zeros((40, 40), bool)
    mask[10:30, 12:28] = True
    samples = [SimpleNamespace(mode=m, mask=mask, px_per_mm=ppm)
               for m, ppm in (("bunched", 3.0), ("sideways", 3.0), ("heel_up", 6.0),
                              ("heel_down", 3.0), ("sideways", 2.0))]
    monkeypatch.setattr(bl, "iter_socks",
                        lambda root, keep: ((np.zeros((40, 40, 3), np.uint8), s, {}) for s in samples))

    class Fitter:
        settings = FitSettings(max_work_px_per_mm=3.0)
        calls: list = []

        def fit(self, rgb, region, *, px_per_mm, mode):
            self.calls.append(("fit", px_per_mm, mode))

        def observe(self, rgb, region, *, px_per_mm, configurations):
            self.calls.append(("observe", px_per_mm, configurations))

    fitter = Fitter()
    fit_ms, observe_ms = bl.repeated_fit_cpu_ms(fitter, None, keep=lambda i: True,
                                                n_images=2, repeats=2)
    assert len(fit_ms) == len(observe_ms) == 2
    assert all(v >= 0 for v in fit_ms + observe_ms)
    # bunched and finer than the working scale are skipped; it stops after n_images socks
    assert fitter.calls == [("fit", 3.0, None), ("observe", 3.0, UNKNOWN_MODE_CONFIGURATIONS)] * 4
