"""Hue histogram and chi-squared distance/kernel."""

import numpy as np
import pytest

from daemon.perception.texture.color import N_BINS, hue_histogram
from daemon.perception.texture.distance import chi2_distance, chi2_distances, chi2_kernel


def test_hue_histogram_golden():
    rgb = np.zeros((2, 2, 3), np.uint8)
    rgb[0, 0] = (255, 0, 0)      # red: hue 0 -> bin 0
    rgb[0, 1] = (0, 255, 0)      # green: hue 120 deg (cv2 60) -> bin 60*19//180 = 6
    rgb[1, 0] = (0, 0, 255)      # blue: hue 240 deg (cv2 120) -> bin 12
    rgb[1, 1] = (128, 128, 128)  # grey: no hue -> last bin
    hist = hue_histogram(rgb)
    assert hist.shape == (N_BINS,) == (20,)
    expected = np.zeros(20)
    expected[[0, 6, 12, 19]] = 0.25
    np.testing.assert_allclose(hist, expected)
    mask = np.array([[True, False], [False, False]])
    assert hue_histogram(rgb, mask=mask)[0] == 1.0
    dark = np.full((3, 3, 3), (20, 0, 0), np.uint8)  # saturated but too dark
    assert hue_histogram(dark)[19] == 1.0


@pytest.mark.parametrize("bad, message", [
    (np.zeros((4, 4), np.uint8), r"\(H, W, 3\)"),
    (np.zeros((4, 4, 4), np.uint8), r"\(H, W, 3\)"),
    (np.zeros((0, 4, 3), np.uint8), "empty"),
    (np.zeros((4, 4, 3), np.float32), "uint8"),
])
def test_hue_histogram_bad_images(bad, message):
    with pytest.raises(ValueError, match=message):
        hue_histogram(bad)


def test_hue_histogram_bad_mask():
    with pytest.raises(ValueError, match="bool"):
        hue_histogram(np.zeros((2, 2, 3), np.uint8), mask=np.ones((2, 2), np.uint8))
    with pytest.raises(ValueError, match="selects none"):
        hue_histogram(np.zeros((2, 2, 3), np.uint8), mask=np.zeros((2, 2), bool))


def test_chi2_distance_golden():
    # (1-0)^2/1 + (0-1)^2/1 + 0 (empty bin) = 2
    assert chi2_distance([1, 0, 0], [0, 1, 0]) == 2.0
    # (0.5-0.25)^2/0.75 + (0.5-0.75)^2/1.25
    assert chi2_distance([0.5, 0.5], [0.25, 0.75]) == pytest.approx(0.0625 / 0.75 + 0.0625 / 1.25)
    assert chi2_distance([0.3, 0.7], [0.3, 0.7]) == 0.0


def test_chi2_kernel_matches_definition_symmetric_psd():
    rng = np.random.default_rng(0)
    X = rng.random((30, 16))
    X /= X.sum(1, keepdims=True)
    X[:5, :3] = 0  # empty bins must be handled (0/0 counts 0)
    X /= X.sum(1, keepdims=True)
    K = chi2_kernel(X, gamma=0.7)
    for i, j in [(0, 1), (3, 17), (29, 4)]:
        assert K[i, j] == pytest.approx(np.exp(-0.7 * chi2_distance(X[i], X[j])))
    np.testing.assert_allclose(K, K.T)
    np.testing.assert_allclose(np.diag(K), 1.0)
    assert np.linalg.eigvalsh(K).min() > -1e-10
    Y = rng.random((7, 16))
    assert chi2_kernel(X, Y, gamma=1.0).shape == (30, 7)
    assert chi2_distances(X, Y).min() >= 0


def test_chi2_bad_inputs():
    with pytest.raises(ValueError, match="gamma"):
        chi2_kernel(np.ones((2, 3)), gamma=0)
    with pytest.raises(ValueError, match="negative"):
        chi2_kernel(-np.ones((2, 3)), gamma=1)
    with pytest.raises(ValueError, match="same number of bins"):
        chi2_kernel(np.ones((2, 3)), np.ones((2, 4)), gamma=1)
    with pytest.raises(ValueError, match="equal length"):
        chi2_distance([1, 2], [1, 2, 3])
