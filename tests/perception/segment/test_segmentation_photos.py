"""Segmentation of photographs: the local sheet model, white socks seen by their outlines, the
width-based scale estimate and the photo preset on synthetic scenes."""

import cv2
import numpy as np
import pytest

from daemon.perception.segment.core import (
    estimate_px_per_mm,
    segment_socks,
    sock_width_px,
)
from daemon.perception.segment.options import SegmentOptions
from daemon.perception.segment.sheet import complete_outlines, grow_into_light, local_sheet_score
from tests.perception.segment.test_segmentation_splits import _scene, _sock_mask


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


def test_sock_width_px_of_a_stadium():
    mask = _sock_mask((300, 500), (250, 150), length_px=360, width_px=60, angle_deg=20)
    assert sock_width_px(mask) == pytest.approx(60, abs=3)
    # two touching end to end keep their width (the median of the ridge); side by side, they
    # are one twice as wide
    a = _sock_mask((300, 800), (200, 150), length_px=360, width_px=60)
    b = _sock_mask((300, 800), (560, 150), length_px=360, width_px=60)
    assert sock_width_px(a | b) == pytest.approx(60, abs=4)
    c = _sock_mask((300, 800), (200, 210), length_px=360, width_px=60)
    assert sock_width_px(a | c) == pytest.approx(120, abs=6)
    assert np.isnan(sock_width_px(np.zeros((10, 10), bool)))
    with pytest.raises(ValueError, match="2-D"):
        sock_width_px(np.zeros((4, 4, 3), bool))


def _light_sheet(shape, *, seed=0):
    """Lab image of a light-grey sheet: light fall-off across it and low-frequency mottle."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
    mottle = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), 8)
    light = 150 + 50 * xx / shape[1] + 15 * np.sin(yy / 90.0) + 120 * mottle
    lab = np.empty((*shape, 3), np.float32)
    lab[..., 0] = light + rng.normal(0, 2, shape)
    lab[..., 1] = 128
    lab[..., 2] = 133
    return lab


def test_local_sheet_score_finds_a_white_body_under_shading():
    shape = (300, 400)
    lab = _light_sheet(shape)
    sock = _sock_mask(shape, (200, 150), length_px=220, width_px=80)
    lab[sock, 0] += 22  # a white sock: lighter than the sheet by less than the fall-off across it
    score, lighter = local_sheet_score(lab, np.ones(shape, bool), px_per_mm=1.0, texture_weight=0.0)
    far = ~cv2.dilate(sock.view(np.uint8), np.ones((25, 25), np.uint8)).view(bool)
    assert np.median(lighter[sock]) > 3.0
    assert np.percentile(score[far], 95) < 3.0
    # a global threshold on lightness cannot separate them (the fall-off is larger)
    assert np.percentile(lab[sock, 0], 10) < np.percentile(lab[far, 0], 90)
    # the same image a bit lighter everywhere: the same score
    score2, _ = local_sheet_score(lab + np.float32([10, 0, 0]), np.ones(shape, bool), px_per_mm=1.0,
                                  texture_weight=0.0)
    assert np.allclose(score, score2, atol=1e-2)


def test_local_sheet_score_bad_input():
    lab = np.zeros((20, 20, 3), np.float32)
    with pytest.raises(ValueError, match="shape"):
        local_sheet_score(lab[..., 0], np.ones((20, 20), bool), px_per_mm=1.0)
    with pytest.raises(ValueError, match="sheet must be a mask"):
        local_sheet_score(lab, np.ones((10, 20), bool), px_per_mm=1.0)
    with pytest.raises(ValueError, match="iterations"):
        local_sheet_score(lab, np.ones((20, 20), bool), px_per_mm=1.0, iterations=0)


def test_complete_outlines_fills_a_c_shaped_outline_only():
    shape = (200, 300)
    sock = np.zeros(shape, bool)
    sock[50:150, 40:260] = True
    ring = sock & ~cv2.erode(sock.view(np.uint8), np.ones((9, 9), np.uint8)).view(bool)
    ring[60:140, 40:60] = False  # open on the left: a "C"
    lighter = np.where(sock, 2.0, -0.5).astype(np.float32)
    solid = np.zeros(shape, bool)
    solid[160:195, 20:120] = True  # a sock found whole
    out = complete_outlines(ring | solid, lighter, min_area_px=100)
    assert _iou(out & ~solid, sock) > 0.9
    assert np.array_equal(out & ~cv2.dilate(sock.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool), solid)
    with pytest.raises(ValueError, match="shape"):
        complete_outlines(ring, lighter[:10], min_area_px=100)


def test_grow_into_light_takes_only_touching_sock_sized_pieces():
    shape = (200, 400)
    found = np.zeros(shape, bool)
    found[50:60, 20:120] = True
    light = np.zeros(shape, bool)
    light[60:110, 20:120] = True      # under what was found: grown
    light[50:110, 200:260] = True     # apart: not
    grown = grow_into_light(found, light, open_px=5, max_area_px=10000)
    assert grown[80, 70] and not grown[80, 230]
    huge = np.zeros(shape, bool)
    huge[60:, :] = True               # a lit stretch of sheet larger than a sock
    assert not grow_into_light(found, huge, open_px=5, max_area_px=10000).any()


def test_estimate_px_per_mm_methods():
    shape = (600, 800)
    ppm = 1.5
    masks = [_sock_mask(shape, (400, y), length_px=240 * ppm, width_px=90 * ppm) for y in (120, 300, 480)]
    rgb = _scene([(m, c) for m, c in zip(masks, [(200, 60, 50), (60, 70, 190), (220, 200, 40)])],
                 shape=shape)
    for rough in (0.8, 1.0, 2.0):
        assert estimate_px_per_mm(rgb, rough_px_per_mm=rough) == pytest.approx(ppm, rel=0.06)
    assert estimate_px_per_mm(rgb, method="length", rough_px_per_mm=1.0) == pytest.approx(ppm, rel=0.08)
    with pytest.raises(ValueError, match="method"):
        estimate_px_per_mm(rgb, method="area")
    with pytest.raises(ValueError, match="segment_options"):
        estimate_px_per_mm(rgb, segment=segment_socks, segment_options=SegmentOptions(local_sheet=True))


def test_photo_options_cut_side_by_side_mates_but_not_one_long_sock():
    shape = (420, 520)
    a = _sock_mask(shape, (260, 165), length_px=300, width_px=90)
    b = _sock_mask(shape, (260, 255), length_px=300, width_px=90)
    rgb = _scene([(a, (200, 60, 50)), (b, (200, 60, 50))], shape=shape)  # same colour: shape only
    regions = segment_socks(rgb, px_per_mm=1.0, options=SegmentOptions.preset("photo"))
    assert len(regions) == 2, [r.area_px for r in regions]
    assert min(max(_iou(r.mask, t) for r in regions) for t in (a, b)) > 0.85
    # one long striped sock, 340 x 110 mm (bigger than the default 40,000 mm² limit): one region
    long_sock = _sock_mask(shape, (260, 210), length_px=340, width_px=110)
    stripes = long_sock & ((np.arange(shape[1])[None, :] // 30) % 2 == 0)
    rgb = _scene([(long_sock, (230, 220, 200)), (stripes, (170, 60, 50))], shape=shape)
    regions = segment_socks(rgb, px_per_mm=1.0, options=SegmentOptions.preset("photo"))
    assert len(regions) == 1 and _iou(regions[0].mask, long_sock) > 0.8


def test_photo_options_find_white_socks_on_a_light_sheet():
    shape = (420, 560)
    lab = _light_sheet(shape, seed=3)
    socks = [_sock_mask(shape, (170, 120), length_px=220, width_px=85, angle_deg=10),
             _sock_mask(shape, (390, 290), length_px=220, width_px=85, angle_deg=-20)]
    for m in socks:
        outline = cv2.dilate(m.view(np.uint8), np.ones((5, 5), np.uint8)).view(bool) & ~m
        lab[outline, 0] -= 30  # a soft shadow on one side is typical; all round is the easy case
        lab[m, 0] += 22
    rgb = cv2.cvtColor(np.clip(lab, 0, 255).astype(np.uint8), cv2.COLOR_LAB2RGB)
    regions = segment_socks(rgb, px_per_mm=1.0, options=SegmentOptions.preset("photo").replace(background="uniform"))
    ious = [max((_iou(r.mask, t) for r in regions), default=0) for t in socks]
    assert min(ious) > 0.75, (ious, len(regions))
