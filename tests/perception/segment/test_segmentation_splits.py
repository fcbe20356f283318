"""Segmentation: side-by-side and edge splits, white socks on a light sheet, border objects,
outline accuracy, the scale estimate, speed, the real pile photographs (skipped when
../shared/real-socks is absent) and bad options."""

import time

import cv2
import numpy as np
import pytest

from daemon.perception.segment.core import (
    bright_sock_cores,
    estimate_px_per_mm,
    fill_holes,
    region_from_mask,
    segment_socks,
    split_side_by_side,
)
from daemon.perception.segment.options import SegmentOptions
from daemon.training.real_data import real_socks_path

REAL = real_socks_path("dev")


def _sock_mask(shape, centre, *, length_px, width_px, angle_deg=0.0):
    """A flat sock stand-in: a stadium (rectangle with round ends), (H, W) bool."""
    mask = np.zeros(shape, np.uint8)
    c, s = np.cos(np.deg2rad(angle_deg)), np.sin(np.deg2rad(angle_deg))
    half = (length_px - width_px) / 2
    p0 = (int(round(centre[0] - c * half)), int(round(centre[1] - s * half)))
    p1 = (int(round(centre[0] + c * half)), int(round(centre[1] + s * half)))
    cv2.line(mask, p0, p1, 1, int(width_px))
    cv2.circle(mask, p0, int(width_px // 2), 1, -1)
    cv2.circle(mask, p1, int(width_px // 2), 1, -1)
    return mask.astype(bool)


def _scene(masks_colours, *, shape=(480, 640), sheet=(150, 150, 155), noise=3.0, seed=0):
    rng = np.random.default_rng(seed)
    img = np.empty((*shape, 3), np.float32)
    img[:] = sheet
    for mask, colour in masks_colours:
        img[mask] = colour
    img += rng.normal(0, noise, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


def test_fill_holes_golden():
    mask = np.zeros((7, 7), bool)
    mask[1:6, 1:6] = True
    mask[3, 3] = False  # a hole
    filled = fill_holes(mask)
    expected = mask.copy()
    expected[3, 3] = True
    assert np.array_equal(filled, expected)
    channel = mask.copy()
    channel[3, 1:4] = False  # the hole now opens to the outside through row 3
    assert np.array_equal(fill_holes(channel), channel)


def test_socks_side_by_side_are_split_and_flagged():
    # two 240 x 90 mm socks touching along their length (1 px/mm): no neck for the distance
    # transform; the notches at the seam's ends give the cut
    shape = (400, 500)
    a = _sock_mask(shape, (250, 155), length_px=240, width_px=90)
    b = _sock_mask(shape, (250, 245), length_px=240, width_px=90)
    rgb = _scene([(a, (200, 60, 50)), (b, (60, 70, 190))], shape=shape)
    regions = segment_socks(rgb, px_per_mm=1.0, options=SegmentOptions(background="uniform"))
    assert len(regions) == 2, [r.area_px for r in regions]
    ious = sorted(max(_iou(r.mask, t) for r in regions) for t in (a, b))
    assert ious[0] > 0.85, ious
    assert all(r.touching_others for r in regions)


def test_same_colour_side_by_side_split_by_shape():
    shape = (400, 500)
    a = _sock_mask(shape, (250, 155), length_px=240, width_px=90)
    b = _sock_mask(shape, (250, 245), length_px=240, width_px=90)
    labels = (a | b).astype(np.int32)
    out, n, split = split_side_by_side(labels, 1, set(), px_per_mm=1.0, max_area_mm2=40000.0,
                                       max_radius_px=65.0)
    assert n == 2 and split == {1, 2}
    pieces = [out == k for k in (1, 2)]
    assert sorted(max(_iou(p, t) for p in pieces) for t in (a, b))[0] > 0.9


def test_one_wide_sock_is_not_cut():
    # a single bunched sock, round and 120 mm across: too wide for the side-by-side rule's
    # radius but without two notches, so it stays whole
    shape = (300, 300)
    blob = np.zeros(shape, np.uint8)
    cv2.circle(blob, (150, 150), 60, 1, -1)
    blob = blob.astype(bool)
    out, n, split = split_side_by_side(blob.astype(np.int32), 1, set(), px_per_mm=1.0,
                                       max_area_mm2=40000.0, max_radius_px=55.0)
    assert n == 1 and not split


def test_white_socks_on_a_light_sheet():
    # light-grey sheet with light fall-off across it and mottled low-frequency patches; two white
    # socks only ~25 Lab units lighter than the sheet near them, with a soft shadow outline
    rng = np.random.default_rng(4)
    shape = (420, 560)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
    mottle = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), 12)
    sheet = 150 + 35 * (xx / shape[1]) + 200 * mottle
    a = _sock_mask(shape, (170, 120), length_px=220, width_px=85, angle_deg=10)
    b = _sock_mask(shape, (390, 290), length_px=220, width_px=85, angle_deg=-20)
    img = np.repeat(sheet[..., None], 3, axis=2)
    img[..., 2] += 6  # a bluish sheet
    for m in (a, b):
        outline = cv2.dilate(m.view(np.uint8), np.ones((5, 5), np.uint8)).view(bool) & ~m
        img[outline] -= 35
        img[m] = sheet[m, None] + 28
    img += rng.normal(0, 2.0, img.shape)
    rgb = np.clip(img, 0, 255).astype(np.uint8)
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    cores, lighter = bright_sock_cores(lab, px_per_mm=1.0, exclude=np.zeros(shape, bool))
    # each sock body has a core, the sheet none
    assert (cores & a).sum() > 0.3 * a.sum() and (cores & b).sum() > 0.3 * b.sum()
    assert (cores & ~cv2.dilate((a | b).view(np.uint8), np.ones((15, 15), np.uint8)).view(bool)).sum() == 0
    regions = segment_socks(rgb, px_per_mm=1.0, options=SegmentOptions(background="uniform"))
    ious = [max((_iou(r.mask, t) for r in regions), default=0) for t in (a, b)]
    assert min(ious) > 0.7, (ious, len(regions))
    # the plain colour model alone sees the same image no better
    plain = segment_socks(rgb, px_per_mm=1.0, options=SegmentOptions(background="uniform", bright_socks=False))
    plain_ious = [max((_iou(r.mask, t) for r in plain), default=0) for t in (a, b)]
    assert min(ious) >= min(plain_ious) - 0.02


def test_objects_along_the_border_are_dropped():
    shape = (400, 600)
    sock = _sock_mask(shape, (300, 200), length_px=240, width_px=90)
    strip = np.zeros(shape, bool)
    strip[370:, :] = True  # a floor strip along the bottom edge, 600 mm long
    rgb = _scene([(sock, (200, 60, 50)), (strip, (90, 60, 30))], shape=shape)
    regions = segment_socks(rgb, px_per_mm=1.0, options=SegmentOptions(background="uniform"))
    assert len(regions) == 1 and _iou(regions[0].mask, sock) > 0.9


def test_outline_accuracy_at_full_resolution():
    # a 3 px/mm frame is worked at 1 px/mm; the refined outline must still be within a pixel
    shape = (960, 1280)
    sock = _sock_mask(shape, (640, 480), length_px=720, width_px=270, angle_deg=17)
    rgb = _scene([(sock, (190, 70, 60))], shape=shape, sheet=(40, 120, 60), noise=2.0)
    rgb = cv2.GaussianBlur(rgb, (0, 0), 0.6)
    (region,) = segment_socks(rgb, px_per_mm=3.0, options=SegmentOptions(background="green"))
    area_error_px = abs(region.area_px - int(sock.sum()))
    perimeter_px = cv2.arcLength(region.contour_px.astype(np.float32).reshape(-1, 1, 2), True)
    assert area_error_px / perimeter_px < 1.0  # mean outline offset under a pixel (1/3 mm)
    assert _iou(region.mask, sock) > 0.99


def test_estimate_px_per_mm_from_sock_lengths():
    shape = (600, 800)
    ppm = 1.5
    masks = [_sock_mask(shape, (400, y), length_px=240 * ppm, width_px=85 * ppm) for y in (120, 300, 480)]
    rgb = _scene([(m, c) for m, c in zip(masks, [(200, 60, 50), (60, 70, 190), (220, 200, 40)])],
                 shape=shape)
    estimate = estimate_px_per_mm(rgb, sock_length_mm=240.0, rough_px_per_mm=1.0)
    assert estimate == pytest.approx(ppm, rel=0.08)
    with pytest.raises(ValueError, match="sock_length_mm"):
        estimate_px_per_mm(rgb, sock_length_mm=0.0)


def test_speed_on_a_1280x960_frame():
    from bench.daemon_bench import synthetic_frame

    rgb, _ = synthetic_frame(1, seed=1)
    segment_socks(rgb, px_per_mm=1.0)
    cpu = []
    for _ in range(5):
        c0 = time.process_time()
        segment_socks(rgb, px_per_mm=1.0)
        cpu.append(time.process_time() - c0)
    # the benchmark measures ~15-20 ms; a loose bound that a return to full-resolution work
    # (~60-70 ms before) would still trip on a busy machine
    assert np.median(cpu) < 0.05, cpu


@pytest.mark.parametrize("kwargs, message", [
    (dict(threshold=0.0), "threshold"),
    (dict(split_h=1.5), "split_h"),
    (dict(work_max_px=4), "work_max_px"),
    (dict(work_px_per_mm=-1.0), "work_px_per_mm"),
])
def test_bad_options(kwargs, message):
    rgb = np.zeros((20, 20, 3), np.uint8)
    with pytest.raises(ValueError, match=message):
        segment_socks(rgb, px_per_mm=1.0, options=SegmentOptions(**kwargs))


def test_region_from_mask_bad_masks():
    with pytest.raises(ValueError, match="2-D"):
        region_from_mask(np.zeros((4, 4, 3), bool))
    with pytest.raises(ValueError, match="at least one pixel"):
        region_from_mask(np.zeros((4, 4), bool))


#: pile photographs that are not all white (README of the photographs): the goal is 10 of 10
COLOURED_PILES = ("piles-straight_line-20260101_090737.jpg", "piles-straight_line-20260101_090807.jpg")


def _real_piles():
    from bench.common import load_real_photo

    files = sorted(REAL.glob("piles-*.jpg"))
    if not files:
        pytest.skip(f"real pile photographs not found at {REAL}")
    out = {}
    for path in files:
        rgb, _ = load_real_photo(path)
        ppm = estimate_px_per_mm(rgb, segment_options=SegmentOptions.preset("photo"))
        out[path.name] = (rgb, segment_socks(rgb, px_per_mm=ppm, options=SegmentOptions.preset("photo")), ppm)
    return out


@pytest.fixture(scope="module")
def real_piles():
    return _real_piles()


@pytest.mark.slow
@pytest.mark.parametrize("name", COLOURED_PILES)
def test_real_coloured_piles_give_ten_socks_one_each(real_piles, name):
    # 10 socks in 5 pairs, mates touching; each region must be one sock: 10 regions whose
    # centroids, top to bottom, fall one in each sock's band of rows (the socks lie in one
    # column, so a merge or a split shows as two regions in one band or a band left empty;
    # the method itself knows nothing of the arrangement)
    if name not in real_piles:
        pytest.skip(f"{name} not found at {REAL}")
    rgb, regions, ppm = real_piles[name]
    assert 0.85 < ppm < 1.15, ppm  # the socks' ~90 mm width at 1600 px (stable, see the bench)
    assert len(regions) == 10, sorted(round(r.area_px / ppm ** 2) for r in regions)
    areas_mm2 = [r.area_px / ppm ** 2 for r in regions]
    # a sock is 15,000-55,000 mm² (ankle to long striped); two merged are more, a fragment less
    assert min(areas_mm2) > 12000 and max(areas_mm2) < 65000, sorted(round(a) for a in areas_mm2)
    rows = sorted(float(np.mean(np.nonzero(r.mask)[0])) for r in regions)
    gaps = np.diff(rows)
    # one sock per band: consecutive centroids at least half a sock's width apart
    assert gaps.min() > 0.5 * 90 * ppm, np.round(gaps)


@pytest.mark.slow
def test_real_piles_scale_does_not_depend_on_the_rough_guess(real_piles):
    for name in COLOURED_PILES:
        if name not in real_piles:
            pytest.skip(f"{name} not found at {REAL}")
        rgb, _, ppm = real_piles[name]  # from the default rough guess, 1.0 px/mm at 1600 px
        estimates = [ppm, estimate_px_per_mm(rgb, rough_px_per_mm=1.3, segment_options=SegmentOptions.preset("photo"))]
        # (the length-based estimate moved 0.97-1.57 px/mm with the split; the width stays within 10%)
        assert max(estimates) / min(estimates) < 1.10, (name, estimates)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="not reached yet: on the two all-white piles the white socks "
                                       "are found partly (their outlines), the scale estimate is "
                                       "low and mates merge or split (bench/out/segmentation.json)")
def test_real_white_piles_give_ten_socks(real_piles):
    white = [name for name in real_piles if name not in COLOURED_PILES]
    if not white:
        pytest.skip(f"white pile photographs not found at {REAL}")
    assert [len(real_piles[name][1]) for name in white] == [10] * len(white)


def test_green_striped_sock_on_the_green_cloth_is_one_region():
    # the sock world's scene that the daemon benchmark used to skip: a sock whose body is the
    # cloth's green shows as stripes, heel and toe; the fragments are joined by size priors
    from bench.daemon_bench import synthetic_frame

    rgb, _ = synthetic_frame(1, seed=1)
    regions = segment_socks(rgb, px_per_mm=1.0)
    assert len(regions) == 1, [r.area_px for r in regions]


def test_fragments_far_apart_or_too_big_together_stay_apart():
    from daemon.perception.segment.core import merge_fragments

    labels = np.zeros((200, 600), np.int32)
    labels[50:110, 20:110] = 1     # 5400 px: a fragment
    labels[50:110, 125:215] = 2    # 15 px away: joined with 1
    labels[50:110, 400:490] = 3    # 185 px away from 2: left alone
    out, n = merge_fragments(labels, 3, px_per_mm=1.0, max_area_mm2=40000.0, max_radius_px=65.0)
    assert n == 2
    assert out[80, 60] == out[80, 170] == out[80, 117] and out[80, 450] != out[80, 60]
    out, n = merge_fragments(labels, 3, px_per_mm=1.0, max_area_mm2=9000.0, max_radius_px=65.0)
    assert n == 3  # together they would be bigger than a sock
