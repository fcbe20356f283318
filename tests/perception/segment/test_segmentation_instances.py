"""The instance watershed for socks on a plain sheet (``daemon.perception.segment.instances``):
small hand-made images with a known answer, then the real white piles at a known scale."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from daemon.perception.segment.core import _smoothed_lab, edge_strength, segment_socks
from daemon.perception.segment.instances import (
    cut_apart,
    lightness_above_sheet,
    sheet_watershed,
    touching_labels,
)
from daemon.perception.segment.options import BACKGROUND_PRESETS, PRESETS, SegmentOptions
from daemon.training.real_data import load_labels, real_socks_dir, where_looked


def _sheet(h=240, w=320, seed=0):
    """A light-grey sheet (L about 150) with a left-to-right light fall-off and mottle."""
    rng = np.random.default_rng(seed)
    ramp = np.linspace(-12, 12, w)[None, :]
    grey = 150 + ramp + rng.normal(0, 6, (h, w))
    return np.repeat(np.clip(grey, 0, 255)[..., None], 3, axis=2).astype(np.uint8)


def test_lightness_above_sheet_follows_the_sheet_and_finds_the_lighter_sock():
    rgb = _sheet()
    rgb[80:160, 60:260] = 215  # a white sock, lighter than the sheet by far more than its mottle
    lab = _smoothed_lab(rgb, 1.0)
    z = lightness_above_sheet(lab, px_per_mm=1.0)
    assert z.shape == rgb.shape[:2] and z.dtype == np.float32
    assert np.median(z[100:140, 100:220]) > 5
    # the fall-off across the sheet is followed, not taken for socks
    for cols in (slice(0, 40), slice(280, 320)):
        assert abs(np.median(z[:, cols])) < 2.0


def test_lightness_above_sheet_refuses_bad_input():
    with pytest.raises(ValueError, match="lab must be"):
        lightness_above_sheet(np.zeros((4, 4), np.float32), px_per_mm=1.0)
    with pytest.raises(ValueError, match="exclude must be"):
        lightness_above_sheet(np.zeros((4, 4, 3), np.float32), px_per_mm=1.0, exclude=np.zeros((3, 3), bool))


def _white_socks(kind: str):
    """Two white 'socks' (130 x 70 px at 1 px/mm: 9100 mm² each) end to end on the sheet with a
    shadow between them ('shadow'), or one sock (260 x 70 mm) with a dark print on it ('print')."""
    rgb = _sheet()
    rgb[60:130, 30:290] = 212
    if kind == "shadow":
        rgb[60:130, 158:162] = 120  # the crease in shadow where the two touch
    else:
        rgb[80:110, 140:180] = 40  # a logo, darker than everything
    return rgb


@pytest.mark.parametrize("kind, socks", [("shadow", 2), ("print", 1)])
def test_sheet_watershed_cuts_at_a_shadow_not_at_a_print(kind, socks):
    rgb = _white_socks(kind)
    lab = _smoothed_lab(rgb, 0.75)
    score = np.zeros(rgb.shape[:2], np.float32)  # the colour model sees nothing: white on grey
    labels, _ = sheet_watershed(lab, score, edge_strength(lab, min_median=8.0), px_per_mm=1.0,
                                threshold=4.0, max_area_mm2=40000.0)
    found = [v for v in np.unique(labels) if v > 0 and np.count_nonzero(labels == v) > 2000]
    assert len(found) == socks, np.unique(labels, return_counts=True)
    # the socks' bodies are labelled, the sheet far from them is not
    assert labels[95, 80] > 0 and labels[95, 240] > 0 and labels[200, 20] == 0
    assert (labels[95, 80] == labels[95, 240]) == (socks == 1)


def test_cut_apart_and_touching_labels_on_a_hand_made_labelling():
    labels = np.zeros((6, 8), np.int32)
    labels[1:5, 1:4] = 1
    labels[1:5, 4:7] = 2  # touching 1 along a column
    cut = cut_apart(labels)
    # the pixels of either label next to the other are cut; the rest stay
    assert not cut[1:5, 3].any() and not cut[1:5, 4].any()
    assert cut[1:5, 1:3].all() and cut[1:5, 5:7].all()
    n, _ = cv2.connectedComponents(cut.view(np.uint8), connectivity=8)
    assert n - 1 == 2
    assert touching_labels(labels) == {1, 2}
    apart = labels.copy()
    apart[:, 4:6] = 0
    assert touching_labels(apart, gap_px=1) == set()
    with pytest.raises(ValueError, match="gap_px"):
        touching_labels(labels, gap_px=0)


def test_the_sheet_preset_is_the_daemons_sheet_background():
    assert BACKGROUND_PRESETS["sheet"] == "sheet"
    assert PRESETS["sheet"] == SegmentOptions(background="uniform", sheet_watershed=True)
    assert not SegmentOptions().sheet_watershed


REAL = real_socks_dir()
LABELS = load_labels()
#: white piles of the tuning half, at a scale near their own (their ankle socks' toe-to-opening
#: spans about 640 px, some 200 mm): the scale a CameraInfo would give
WHITE_PILES = ["dev/piles-straight_line-20260101_091152.jpg", "dev/piles-straight_line-20260101_091201.jpg"]


@pytest.mark.slow
@pytest.mark.skipif(REAL is None, reason=f"real photographs not found ({where_looked()})")
@pytest.mark.parametrize("name", WHITE_PILES, ids=lambda n: Path(n).stem)
def test_sheet_preset_finds_each_white_sock_of_a_real_pile_at_its_scale(name):
    from bench.real import match_regions

    bgr = cv2.imread(str(REAL / name), cv2.IMREAD_COLOR)
    assert bgr is not None, f"cannot read {REAL / name}"
    regions = segment_socks(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), px_per_mm=3.0,
                            options=SegmentOptions.preset("sheet"))
    points = np.array([s["point_px"] for s in LABELS[name]["socks"]], float)
    m = match_regions([r.contour_px for r in regions], points)
    assert m["verdict"] == "exact", {k: m[k] for k in ("exact", "merges", "extra", "missed")}
    assert sum(r.touching_others for r in regions) >= 2  # they lie in a touching row
