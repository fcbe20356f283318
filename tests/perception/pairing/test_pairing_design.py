"""Design cues of the pairing signature: geodesic axis, colour words, spectra, invariances."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from daemon.perception.pairing.design import (
    DESIGN_CUE_LENGTHS,
    DESIGN_CUES,
    MAX_PERIOD_MM,
    MIN_PERIOD_MM,
    N_ORIENTATION_BINS,
    N_PERIOD_BINS,
    axis_coordinates,
    colour_words,
    design_cues,
)
from daemon.perception.pairing.matching import chi2_rows
from daemon.perception.pairing.signature import _symmetrised, default_layout, sock_signature

LAYOUT = default_layout()


def _period_bin(period_mm: float) -> int:
    edges = np.linspace(np.log(MIN_PERIOD_MM), np.log(MAX_PERIOD_MM), N_PERIOD_BINS + 1)
    return int(np.digitize(np.log(period_mm), edges) - 1)


def _bent_sock(*, period_px: float, px_per_mm: float = 2.0, across: bool = True,
               colours=((200, 40, 40), (30, 60, 160)), cuff=(240, 220, 40)):
    """A bent tube ('sock' lying sideways) with stripes along it and a contrasting cuff.

    Returns (rgb, mask) at ``px_per_mm``; the stripes run across the tube when ``across``."""
    s = px_per_mm / 2.0
    h, w = int(420 * s), int(700 * s)
    mask = np.zeros((h, w), np.uint8)
    leg = np.array([[60, 120], [330, 120], [330, 300], [60, 300]], np.float64) * s
    foot = np.array([[300, 120], [640, 260], [580, 400], [260, 300]], np.float64) * s
    cv2.fillPoly(mask, [leg.astype(np.int32), foot.astype(np.int32)], 1)
    yy, xx = np.mgrid[0:h, 0:w]
    coord = xx if across else yy
    stripe = (coord // max(1, round(period_px / 2))) % 2
    rgb = np.where(stripe[..., None] == 0, np.array(colours[0]), np.array(colours[1]))
    if cuff is not None:
        rgb[xx < 110 * s] = cuff
    rgb = rgb.astype(np.float64) + np.random.default_rng(0).normal(0, 3, rgb.shape)
    return np.clip(rgb, 0, 255).astype(np.uint8), mask.astype(bool)


def _cues(rgb, mask, px_per_mm):
    sig = sock_signature(rgb, mask, px_per_mm=px_per_mm)
    return {c: sig[LAYOUT.slices[c]] for c in DESIGN_CUES}


def _chi2(a, b):
    return float(chi2_rows(a[None], b[None])[0])


def test_axis_of_a_straight_bar_golden():
    mask = np.zeros((20, 120), bool)
    mask[5:15, 10:110] = True              # 100 x 10 px
    u, d_a, length = axis_coordinates(mask)
    # the two ends are opposite corners; the octile metric (diagonal sqrt 2): 9 sqrt 2 + 90
    assert length == pytest.approx(9 * np.sqrt(2) + 90, abs=1e-6)
    assert np.isnan(u[~mask]).all() and np.isfinite(u[mask]).all()
    assert u[mask].min() >= 0 and u[mask].max() <= 1
    profile = np.nanmean(u[5:15, 10:110], axis=0)
    # monotone along the bar from one end to the other
    assert abs(np.corrcoef(profile, np.arange(100))[0, 1]) > 0.99


def test_axis_follows_a_bent_tube():
    _, mask = _bent_sock(period_px=20)
    _, _, length = axis_coordinates(mask)
    # along the leg (270 px) then the foot (~360 px), well beyond the straight 580 px chord
    # of a straight-line measure and far beyond the tube's width
    chord = 580.0
    assert length > chord


def test_colour_words_golden():
    img = np.array([[[255, 0, 0], [0, 0, 255], [255, 255, 255], [0, 0, 0], [128, 128, 128]]],
                   np.uint8)
    w = colour_words(img)
    assert w.shape == (1, 5, 16)
    np.testing.assert_allclose(w.sum(axis=2), 1.0, atol=1e-6)
    # pure red: hue 0 lies half-way between the first and the last hue word
    assert w[0, 0, 0] == pytest.approx(0.5, abs=0.02) and w[0, 0, 11] == pytest.approx(0.5, abs=0.02)
    assert w[0, 1, :12].sum() == pytest.approx(1.0, abs=1e-6)      # blue: all coloured
    assert w[0, 2, 15] == pytest.approx(1.0)                         # white: lightest value word
    assert w[0, 3, 12] == pytest.approx(1.0)                         # black: darkest value word
    assert w[0, 4, 12:].sum() == pytest.approx(1.0)                  # grey: colourless


def test_lengths_and_normalisation():
    rgb, mask = _bent_sock(period_px=24)
    cues = _cues(rgb, mask, 2.0)
    for cue in DESIGN_CUES:
        assert cues[cue].shape == (DESIGN_CUE_LENGTHS[cue],)
        assert np.isfinite(cues[cue]).all() and (cues[cue] >= 0).all()
    for cue in ("color_bands", "stripe_spectrum", "pattern_spectrum", "pattern_lbp"):
        assert cues[cue].sum() == pytest.approx(1.0)


def test_stripe_period_lands_in_its_band():
    # 24 px at 2 px/mm: 12 mm stripes across the tube (no cuff: its block adds long periods)
    rgb, mask = _bent_sock(period_px=24, cuff=None)
    crop = design_cues(rgb, mask, px_per_mm=2.0, symmetrise=_symmetrised)
    spec = crop["pattern_spectrum"].reshape(N_PERIOD_BINS, N_ORIENTATION_BINS)
    assert spec.sum(axis=1).argmax() == _period_bin(12.0)
    stripes = crop["stripe_spectrum"].reshape(3, N_PERIOD_BINS)
    # the profile along the sock sees the same period (in the luminance channel at least)
    assert abs(int(stripes[0].argmax()) - _period_bin(12.0)) <= 1


def test_mirror_turn_and_zoom_invariance():
    rgb, mask = _bent_sock(period_px=30)
    ref = _cues(rgb, mask, 2.0)
    other_rgb, other_mask = _bent_sock(period_px=30, colours=((40, 160, 60), (230, 230, 230)))
    other = _cues(other_rgb, other_mask, 2.0)
    zoom = 1.5
    big = cv2.resize(rgb, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_LINEAR)
    big_mask = cv2.resize(mask.astype(np.uint8), None, fx=zoom, fy=zoom,
                          interpolation=cv2.INTER_NEAREST).astype(bool)
    variants = {"mirror": (rgb[:, ::-1], mask[:, ::-1], 2.0),
                "turn": (rgb[::-1, ::-1], mask[::-1, ::-1], 2.0),
                "quarter": (np.rot90(rgb).copy(), np.rot90(mask).copy(), 2.0),
                "zoom": (big, big_mask, 2.0 * zoom)}
    for name, (r, m, ppm) in variants.items():
        got = _cues(r, m, ppm)
        for cue in ("color_bands", "shape"):
            assert _chi2(got[cue], ref[cue]) < 0.25 * _chi2(other[cue], ref[cue]) + 1e-3, (name, cue)
        for cue in ("stripe_spectrum", "pattern_spectrum"):
            assert _chi2(got[cue], ref[cue]) < 0.1, (name, cue)


def test_colour_bands_see_where_the_colours_are():
    """Same colours in the same proportions, but a yellow cuff vs yellow stripes all along: the
    global hue histogram cannot tell them apart as well as the bands along the sock can."""
    rgb, mask = _bent_sock(period_px=30)
    spread = rgb.copy()
    yellow = np.all(rgb > [200, 190, 0], axis=2) & (rgb[..., 2] < 90)
    # move the cuff's yellow into thin stripes over the foot (roughly the same area)
    spread[yellow] = rgb[~yellow & mask][0]
    yy, xx = np.nonzero(mask & ~yellow)
    far = xx > np.percentile(xx, 40)
    pick = (yy[far] // 6) % 4 == 0
    spread[yy[far][pick], xx[far][pick]] = (240, 220, 40)
    a, b = _cues(rgb, mask, 2.0), _cues(spread, mask, 2.0)
    sa, sb = (sock_signature(x, mask, px_per_mm=2.0)[LAYOUT.slices["color"]] for x in (rgb, spread))
    assert _chi2(a["color_bands"], b["color_bands"]) > 2 * _chi2(sa, sb)


def test_too_small_rejected():
    rgb = np.zeros((40, 40, 3), np.uint8)
    mask = np.zeros((40, 40), bool)
    mask[10:14, 10:14] = True
    with pytest.raises(ValueError, match="too small"):
        design_cues(rgb, mask, px_per_mm=2.0, symmetrise=_symmetrised)


def _stitch_bin(period_mm: float) -> int:
    from daemon.perception.pairing.design import MAX_STITCH_MM, MIN_STITCH_MM, N_STITCH_BINS

    edges = np.linspace(np.log(MIN_STITCH_MM), np.log(MAX_STITCH_MM), N_STITCH_BINS + 1)
    return int(np.digitize(np.log(period_mm), edges) - 1)


@pytest.mark.parametrize("px_per_mm", [2.0, 3.0])
def test_stitch_period_golden_at_any_scale(px_per_mm):
    """Columns of 1.6 mm stitches (a cosine across the tube) land in the 1.6 mm band whatever
    the camera scale; a coarser knit (2.4 mm) lands in another band."""
    found = []
    for wale_mm in (1.6, 2.4):
        rgb, mask = _bent_sock(period_px=60 * px_per_mm / 2, px_per_mm=px_per_mm, cuff=None)
        yy = np.mgrid[0:rgb.shape[0], 0:rgb.shape[1]][0]
        knit = 1.0 + 0.3 * np.cos(2 * np.pi * yy / (wale_mm * px_per_mm))
        rgb = np.clip(rgb * knit[..., None], 0, 255).astype(np.uint8)
        stitch = _cues(rgb, mask, px_per_mm)["stitch_spectrum"]
        assert stitch.sum() == pytest.approx(1.0)
        found.append(int(stitch.argmax()))
    assert found == [_stitch_bin(1.6), _stitch_bin(2.4)]
