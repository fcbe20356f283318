"""Segmentation: synthetic multi-sock scenes (green cloth and a grey sheet), touching socks,
the real photographs (skipped when ../shared/real-socks is absent), bad inputs."""


import cv2
import numpy as np
import pytest

from daemon.perception.segment.core import region_from_mask, segment_socks, split_touching
from daemon.perception.segment.options import SegmentOptions
from daemon.training.real_data import real_socks_path

REAL = real_socks_path("dev")


@pytest.fixture(scope="module")
def rendered_socks():
    from sim.world import render_sock, sample_sock_specs

    specs = sample_sock_specs(6, rng=np.random.default_rng(3))[:5]
    modes = ["sideways", "heel_up", "bunched", "heel_down", "sideways"]
    return [render_sock(s, mode=m, inside_out=False, px_per_mm=1.5, rng=i)
            for i, (s, m) in enumerate(zip(specs, modes))]


def _best_iou(regions, truth):
    return max(((r.mask & truth).sum() / (r.mask | truth).sum() for r in regions), default=0.0)


@pytest.mark.parametrize("background", ["green_cloth", "grey_sheet"])
def test_finds_each_sock_of_a_synthetic_scene(rendered_socks, background):
    from sim.world import compose_scene

    scene = compose_scene(rendered_socks, rng=1, background=background, size_wh=(1280, 960))
    regions = segment_socks(scene.rgb, px_per_mm=1.5)
    ious = [_best_iou(regions, scene.instances == k) for k in range(1, 6)]
    assert len(regions) == 5, (len(regions), ious)
    assert min(ious) > (0.8 if background == "green_cloth" else 0.45), ious
    assert np.median(ious) > 0.8, ious
    for r in regions:
        assert r.mask.shape == scene.rgb.shape[:2] and r.mask.dtype == bool
        assert r.area_px == int(r.mask.sum())
        x0, y0, x1, y1 = r.bbox_px
        assert r.mask[y0:y1, x0:x1].sum() == r.area_px


def test_touching_socks_are_split_and_flagged():
    mask = np.zeros((200, 400), np.uint8)
    cv2.ellipse(mask, (120, 100), (100, 40), 0, 0, 360, 1, -1)
    cv2.ellipse(mask, (300, 100), (100, 40), 0, 0, 360, 1, -1)  # the two touch end to end
    labels, n, split = split_touching(mask.astype(bool), min_width_px=30)
    assert n == 2 and split == {1, 2}
    one = np.zeros((200, 400), np.uint8)
    cv2.ellipse(one, (200, 100), (180, 40), 0, 0, 360, 1, -1)  # one long sock stays whole
    labels, n, split = split_touching(one.astype(bool), min_width_px=30)
    assert n == 1 and not split


def test_specks_are_dropped():
    rgb = np.full((300, 400, 3), (40, 120, 60), np.uint8)
    cv2.rectangle(rgb, (50, 50), (250, 130), (230, 230, 230), -1)   # 200 x 80 px = 8000 mm^2
    cv2.rectangle(rgb, (320, 200), (330, 210), (230, 230, 230), -1)  # 100 mm^2: a speck
    regions = segment_socks(rgb, px_per_mm=1.0, options=SegmentOptions(background="green"))
    assert len(regions) == 1
    # the colour model (smoothed 1.5 px) grows masks by about a pixel all round
    assert abs(regions[0].area_px - 201 * 81) < 0.15 * 201 * 81


def test_region_from_mask_contour_is_counter_clockwise():
    mask = np.zeros((50, 60), bool)
    mask[10:40, 5:50] = True
    r = region_from_mask(mask)
    x, y = r.contour_px[:, 0], -r.contour_px[:, 1]
    assert np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    assert r.bbox_px == (5, 10, 50, 40)


@pytest.mark.parametrize("bad, message", [
    (np.zeros((10, 10), np.uint8), r"\(H, W, 3\)"),
    (np.zeros((10, 10, 4), np.uint8), r"\(H, W, 3\)"),
    (np.zeros((0, 10, 3), np.uint8), "empty"),
    (np.zeros((10, 10, 3), np.float64), "uint8"),
])
def test_bad_images(bad, message):
    with pytest.raises(ValueError, match=message):
        segment_socks(bad, px_per_mm=1.0)


def test_bad_options():
    rgb = np.zeros((10, 10, 3), np.uint8)
    with pytest.raises(ValueError, match="px_per_mm"):
        segment_socks(rgb, px_per_mm=0)
    with pytest.raises(ValueError, match="background"):
        segment_socks(rgb, px_per_mm=1.0, options=SegmentOptions(background="wood"))


def _real(name):
    path = REAL / name
    if not path.exists():
        pytest.skip(f"real photographs not found at {REAL}")
    bgr = cv2.imread(str(path))
    s = 1000 / max(bgr.shape[:2])
    return cv2.cvtColor(cv2.resize(bgr, None, fx=s, fy=s, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB), s


@pytest.mark.parametrize("name", ["socks-colorful-sock12-20260102_201237.jpg",
                                  "socks-colorful-sock14-20260102_201351.jpg"])
def test_real_single_sock_on_marble(name):
    rgb, s = _real(name)
    regions = segment_socks(rgb, px_per_mm=6.5 * s, options=SegmentOptions(background="uniform", threshold=3.0))
    # the sock is the largest region and covers a sensible share of the photo
    assert regions and 0.1 < regions[0].area_px / rgb[..., 0].size < 0.5
