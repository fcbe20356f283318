"""Sock signatures: layout, size golden values, pose invariance, validation, real photographs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from daemon.perception.pairing.matching import chi2_rows, match_socks
from daemon.perception.pairing.signature import CUES, SIZE_SCALE_MM, default_layout, sock_signature
from daemon.training.real_data import real_socks_path

LAYOUT = default_layout()
REAL = real_socks_path("dev")


def _knit_like(rng, h, w):
    """A striped, textured test 'sock' image (columns of stitches + colour stripes)."""
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack([120 + 60 * np.sin(xx / 9.0), 80 + 40 * (yy // 25 % 2), 60 + 0 * xx], -1)
    img = base + 25 * np.sin(xx * 1.7)[..., None] * np.cos(yy * 1.1)[..., None]
    img = img + rng.normal(0, 4, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def _sock(rng, h=300, w=500):
    img = _knit_like(rng, h, w)
    mask = np.zeros((h, w), np.uint8)
    cv2.ellipse(mask, (w // 2, h // 2), (200, 70), 15, 0, 360, 1, -1)
    return img, mask.astype(bool)


def _cue_distances(a, b):
    return {c: float(chi2_rows(a[None, s], b[None, s])[0]) for c, s in LAYOUT.slices.items()}


def test_layout_and_normalisation():
    rng = np.random.default_rng(0)
    img, mask = _sock(rng)
    s = sock_signature(img, mask, px_per_mm=2.5)
    assert s.shape == (LAYOUT.length,) and s.dtype == np.float64
    for cue in ("micro_lbp", "macro_lbp", "color", "color_bands", "stripe_spectrum",
                "pattern_spectrum", "pattern_lbp", "stitch_spectrum", "color_presence"):
        assert s[LAYOUT.slices[cue]].sum() == pytest.approx(1.0), cue
    assert list(LAYOUT.slices) == ["micro_lbp", "macro_lbp", "color", "size", "color_bands",
                                   "stripe_spectrum", "pattern_spectrum", "pattern_lbp", "shape",
                                   "stitch_spectrum", "color_presence"]
    assert list(LAYOUT.slices) == list(CUES)


def test_size_golden_rectangle():
    img = np.full((200, 400, 3), 128, np.uint8)
    img[::2] = 90  # some texture
    mask = np.zeros((200, 400), bool)
    mask[50:110, 50:350] = True  # 300 x 60 px
    s = sock_signature(img, mask, px_per_mm=2.0)
    size_mm = s[LAYOUT.slices["size"]] * SIZE_SCALE_MM
    np.testing.assert_allclose(size_mm, [150.0, 30.0], atol=1.0)


def test_pose_invariance_mirror_turn_and_zoom():
    rng = np.random.default_rng(1)
    img, mask = _sock(rng)
    ref = sock_signature(img, mask, px_per_mm=2.5)
    mirror = sock_signature(img[:, ::-1].copy(), mask[:, ::-1].copy(), px_per_mm=2.5)
    turned = sock_signature(np.rot90(img).copy(), np.rot90(mask).copy(), px_per_mm=2.5)
    big = cv2.resize(img, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
    bigm = cv2.resize(mask.view(np.uint8), None, fx=2, fy=2,
                      interpolation=cv2.INTER_NEAREST).astype(bool)
    zoomed = sock_signature(big, bigm, px_per_mm=5.0)
    other_img = _knit_like(np.random.default_rng(9), 300, 500)[:, ::-1] // 2 + 60
    other = sock_signature(other_img.astype(np.uint8), mask, px_per_mm=2.5)
    d_other = _cue_distances(ref, other)
    for variant in (mirror, turned, zoomed):
        d = _cue_distances(ref, variant)
        assert d["size"] < 1e-3
        assert sum(d.values()) < 0.5 * sum(d_other.values())


def test_bad_inputs():
    img = np.zeros((50, 50, 3), np.uint8)
    mask = np.zeros((50, 50), bool)
    with pytest.raises(ValueError, match="at least 3 pixels"):
        sock_signature(img, mask, px_per_mm=2.0)
    mask[20:22, 20:22] = True
    with pytest.raises(ValueError, match="too small"):
        sock_signature(img, mask, px_per_mm=2.0)
    with pytest.raises(ValueError, match="px_per_mm"):
        sock_signature(img, mask, px_per_mm=0.0)
    with pytest.raises(ValueError, match="bool"):
        sock_signature(img, mask.astype(np.uint8), px_per_mm=2.0)
    with pytest.raises(ValueError, match="uint8"):
        sock_signature(img.astype(float), mask, px_per_mm=2.0)


def _real_singles():
    if not REAL.is_dir():
        pytest.skip(f"real sock photographs not found at {REAL}")
    try:
        from daemon.perception.segment.core import segment_socks
    except ImportError:
        pytest.skip("daemon.perception.segment.core is not built yet")
    files = sorted(REAL.glob("socks-colorful-*.jpg"))
    if not files:
        pytest.skip(f"no socks-colorful-*.jpg in {REAL}")
    return files, segment_socks


@pytest.mark.slow
def test_real_single_socks_are_their_own_nearest_neighbours():
    files, segment_socks = _real_singles()
    from bench.pairing import real_single_signatures

    names, sigs = real_single_signatures(files, segment_socks)
    sigs = np.asarray(sigs)
    assert len(names) == len(files)
    m = match_socks(sigs, cue_weights=None)
    d = np.array([[chi2_rows(a[None], b[None])[0] for b in sigs] for a in sigs])
    np.fill_diagonal(d, np.inf)
    nearest = d.argmin(axis=1)
    assert all(names[i] == names[j] for i, j in enumerate(nearest)), (names, nearest)
    assert all(names[p.i] == names[p.j] for p in m.pairs)


def test_soft_hue_golden():
    from daemon.perception.pairing.signature import soft_hue

    h = np.zeros(20)
    h[0] = 0.6
    h[19] = 0.4  # the non-colour bin is left alone
    out = soft_hue(h)
    expected = np.zeros(20)
    expected[[18, 0, 1]] = [0.15, 0.3, 0.15]
    expected[19] = 0.4
    np.testing.assert_allclose(out, expected)
    assert out.sum() == pytest.approx(1.0)
