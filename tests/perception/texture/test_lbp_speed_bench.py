"""bench.lbp_speed: per-method timing side by side, OpenCV on one thread while timing."""

import cv2
import numpy as np
import pytest

from bench.lbp_speed import _goals_met, measure
from daemon.perception.texture.lbp import METHODS


def test_measure_times_every_method_and_restores_opencv_threads():
    frame = np.random.default_rng(4).integers(0, 3, (40, 50)).astype(np.uint8)
    threads = cv2.getNumThreads()
    result = measure(repeats=2, gray=frame, methods=METHODS)
    assert cv2.getNumThreads() == threads
    assert result["equal"] is True and result["opencv_threads"] == 1
    assert list(result["methods"]) == list(METHODS)
    for stats in result["methods"].values():
        assert stats["speedup_median"] == round(stats["skimage_ms"]["median"]
                                                / stats["ours_ms"]["median"], 2)
    # the top level stays the default method's (bench/classify.py reads it)
    assert result["speedup_min"] == result["methods"]["default"]["speedup_min"]
    goals = _goals_met(result)
    assert set(goals) == set(METHODS) and "margin_12x" in goals["default"]


def test_measure_refuses_unknown_methods():
    with pytest.raises(ValueError, match="unknown methods"):
        measure(repeats=1, gray=np.zeros((4, 4), np.uint8), methods=("default", "var"))
