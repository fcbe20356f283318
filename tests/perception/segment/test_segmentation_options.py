"""SegmentOptions: one frozen dataclass of the segmentation's options, with named presets."""

import dataclasses

import numpy as np
import pytest

from daemon.perception.segment.core import segment_socks
from daemon.perception.segment.options import BACKGROUNDS, PRESETS, SegmentOptions


def test_presets_are_named_frozen_option_sets():
    assert SegmentOptions.preset("auto") == SegmentOptions()
    assert set(PRESETS) >= {"auto", "green_cloth", "uniform", "photo", "foreground"}
    assert SegmentOptions.preset("green_cloth").background == "green"
    assert SegmentOptions.preset("photo").local_sheet and SegmentOptions.preset("photo").work_max_px == 1600
    assert not SegmentOptions.preset("foreground").split_socks
    assert {p.background for p in PRESETS.values()} <= set(BACKGROUNDS)
    with pytest.raises(dataclasses.FrozenInstanceError):
        PRESETS["auto"].threshold = 1.0
    with pytest.raises(ValueError, match="unknown segmentation preset 'beach'"):
        SegmentOptions.preset("beach")


@pytest.mark.parametrize("changes, message", [
    (dict(background="wood"), "background must be one of"),
    (dict(threshold=0.0), "threshold must be a number > 0"),
    (dict(split_h=1.0), r"split_h must be in \(0, 1\)"),
    (dict(work_max_px=8), "work_max_px must be at least 16"),
    (dict(glare_sharpness=-1.0), "glare_sharpness must be > 0 or None"),
])
def test_bad_options_are_refused_when_made(changes, message):
    with pytest.raises(ValueError, match=message):
        SegmentOptions(**changes)
    with pytest.raises(ValueError, match=message):
        SegmentOptions().replace(**changes)


def test_segment_socks_takes_only_an_options_object():
    rgb = np.zeros((20, 20, 3), np.uint8)
    with pytest.raises(TypeError, match="SegmentOptions"):
        segment_socks(rgb, px_per_mm=1.0, options={"threshold": 3.0})
    with pytest.raises(TypeError):
        segment_socks(rgb, px_per_mm=1.0, threshold=3.0)  # the old keyword flags are gone
