"""LBP: golden codes, exact equality with scikit-image, rotation behaviour, speed, bad input."""

import time
import warnings

import numpy as np
import pytest
from skimage.feature import local_binary_pattern as skimage_lbp

from daemon.perception.texture.lbp import METHODS, N_BINS, lbp_histogram, local_binary_pattern
from daemon.training.real_data import real_socks_path

REAL = real_socks_path("dev")


def test_golden_bright_centre():
    img = np.zeros((3, 3), np.uint8)
    img[1, 1] = 5
    codes = local_binary_pattern(img)
    # every zero pixel has all neighbours (and the zero border) >= 0: 255; the centre sees only
    # smaller samples: 0
    expected = np.full((3, 3), 255, np.uint8)
    expected[1, 1] = 0
    np.testing.assert_array_equal(codes, expected)


def test_golden_dark_centre():
    img = np.full((3, 3), 5, np.uint8)
    img[1, 1] = 0
    codes = local_binary_pattern(img)
    assert codes[1, 1] == 255
    # top-middle pixel (value 5): right (5) and left (5) neighbours set bits 0 and 4; up is the
    # zero border, down the dark centre, and each diagonal sample mixes in a 0 (e.g. down-right:
    # 0.70711^2 weight on the centre -> 2.5 < 5)
    assert codes[0, 1] == 1 + 16
    # turned 90 degrees (same pixel now at row 1, col 0): its set neighbours are up and down
    assert local_binary_pattern(np.rot90(img))[1, 0] == 4 + 64


def _images():
    rng = np.random.default_rng(7)
    yield "noise", rng.integers(0, 256, (120, 160)).astype(np.uint8)
    yield "flat", np.full((20, 30), 9, np.uint8)
    yield "few_levels", rng.integers(0, 3, (90, 70)).astype(np.uint8)
    yield "uint16", rng.integers(0, 65536, (50, 40)).astype(np.uint16)
    yield "int32", rng.integers(-3, 4, (40, 50)).astype(np.int32)
    yy, xx = np.mgrid[0:80, 0:100]
    yield "ramps", ((xx * 3 + yy * 2) % 256).astype(np.uint8)


@pytest.mark.parametrize("method", METHODS)
def test_equals_skimage_on_integer_images(method):
    for name, img in _images():
        expected = skimage_lbp(img, 8, 1, method=method)
        got = local_binary_pattern(img, method=method)
        assert got.shape == img.shape
        mismatches = int(np.count_nonzero(expected != got))
        assert mismatches == 0, f"{name}: {mismatches} codes differ from skimage ({method})"


def test_equals_skimage_on_full_frame_and_real_photo():
    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 256, (960, 1280)).astype(np.uint8)]
    photo = REAL / "socks-colorful-sock12-20260102_201237.jpg"
    if photo.exists():
        import cv2
        bgr = cv2.imread(str(photo))
        frames.append(cv2.cvtColor(cv2.resize(bgr, (1280, 960), interpolation=cv2.INTER_AREA),
                                   cv2.COLOR_BGR2GRAY))
    for frame in frames:
        for method in METHODS:
            assert np.array_equal(skimage_lbp(frame, 8, 1, method=method),
                                  local_binary_pattern(frame, method=method)), method


def test_equals_skimage_on_smooth_full_frame_with_many_ties():
    # a blurred, quantised frame: ties (flat areas and ramps) at every row and column binade,
    # where scikit-image's result depends on the float rounding at that position
    import cv2

    rng = np.random.default_rng(11)
    noise = rng.random((960, 1280)).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), 6)
    frame = cv2.normalize(smooth, None, 0, 40, cv2.NORM_MINMAX).astype(np.uint8)
    expected = skimage_lbp(frame, 8, 1)
    got = local_binary_pattern(frame)
    assert int(np.count_nonzero(expected != got)) == 0


@pytest.mark.parametrize("shape", [(37, 53), (700, 2200), (1030, 517)])
def test_ruled_ties_and_near_ties_equal_skimage(shape):
    # smooth quantised content (more than 2 % ties: the ties are decided by their rule with
    # full-image comparisons) at row and column binades other than a 1280x960 frame's, plus
    # planted near-ties (far corner 29 below the centre, sides 35 above: |diff| ~ 0.003)
    import cv2

    rng = np.random.default_rng(shape[0])
    smooth = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 4)
    frame = cv2.normalize(smooth, None, 0, 30, cv2.NORM_MINMAX).astype(np.uint8) + 100
    for r, c in rng.integers(1, np.array(shape) - 2, size=(40, 2)):
        frame[r, c] = 100                         # centre
        frame[r - 1, c + 1] = 71                  # far corner of diagonal bit 1
        frame[r - 1, c] = frame[r, c + 1] = 135   # its side corners
    for method in ("default", "uniform"):
        assert np.array_equal(skimage_lbp(frame, 8, 1, method=method),
                              local_binary_pattern(frame, method=method)), method


def test_lbp_speed_measure_reports_equal_codes():
    from bench.lbp_speed import measure

    frame = np.random.default_rng(2).integers(0, 4, (60, 80)).astype(np.uint8)
    result = measure(repeats=2, gray=frame)
    assert result["equal"] is True and result["shape"] == [60, 80]
    assert result["ours_ms"]["min"] > 0 and result["skimage_ms"]["min"] > 0
    assert result["speedup_min"] == round(result["skimage_ms"]["min"] / result["ours_ms"]["min"], 2)
    with pytest.raises(ValueError, match="uint8"):
        measure(repeats=1, gray=frame.astype(np.float32))


def test_float_images_take_exact_path():
    img = np.random.default_rng(1).random((30, 25))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        expected = skimage_lbp(img, 8, 1, method="default")
    np.testing.assert_array_equal(local_binary_pattern(img), expected)


def _distinct_image(size=40, seed=0):
    # distinct values: no exact ties, so rotation acts exactly on the bit ring
    rng = np.random.default_rng(seed)
    return rng.permutation(size * size).reshape(size, size).astype(np.uint16)


def test_rotation_variant_code_rotates_by_two_bits():
    img = _distinct_image()
    codes = local_binary_pattern(img).astype(np.int64)
    rotated = local_binary_pattern(np.rot90(img)).astype(np.int64)
    # a 90 degree counter-clockwise turn moves neighbour i to i + 2
    expected = ((codes << 2) | (codes >> 6)) & 0xFF
    np.testing.assert_array_equal(rotated, np.rot90(expected))


@pytest.mark.parametrize("method", ["ror", "uniform"])
def test_invariant_methods_do_not_change_under_rotation(method):
    img = _distinct_image(seed=2)
    codes = local_binary_pattern(img, method=method)
    for k in (1, 2, 3):
        np.testing.assert_array_equal(local_binary_pattern(np.rot90(img, k), method=method),
                                      np.rot90(codes, k))


def test_nri_uniform_changes_under_rotation():
    img = _distinct_image(seed=4)
    codes = local_binary_pattern(img, method="nri_uniform")
    assert not np.array_equal(local_binary_pattern(np.rot90(img), method="nri_uniform"),
                              np.rot90(codes))


def test_faster_than_skimage():
    frame = np.random.default_rng(5).integers(0, 256, (960, 1280)).astype(np.uint8)
    local_binary_pattern(frame)
    t0 = time.perf_counter()
    skimage_lbp(frame, 8, 1)
    t_skimage = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(3):
        local_binary_pattern(frame)
    t_ours = (time.perf_counter() - t0) / 3
    # the benchmark reports the real ratio (>= 10x on an idle machine); a loaded shared machine
    # makes timings noisy, so the test only guards against a gross regression
    assert t_skimage / t_ours > 3, (t_skimage, t_ours)


def test_histogram_normalised_and_masked():
    codes = np.array([[0, 1], [1, 255]], np.uint8)
    hist = lbp_histogram(codes)
    assert hist.shape == (256,) and hist.dtype == np.float64
    assert hist[0] == 0.25 and hist[1] == 0.5 and hist[255] == 0.25
    mask = np.array([[False, True], [True, False]])
    masked = lbp_histogram(codes, mask=mask)
    assert masked[1] == 1.0 and masked.sum() == 1.0
    uniform = lbp_histogram(local_binary_pattern(_distinct_image(), method="uniform"),
                            method="uniform")
    assert uniform.shape == (N_BINS["uniform"],)
    assert abs(uniform.sum() - 1) < 1e-12


@pytest.mark.parametrize("bad, message", [
    (np.zeros((0, 5), np.uint8), "non-empty"),
    (np.zeros((4, 4, 3), np.uint8), "2-D"),
    (np.zeros((4, 4), bool), "bool"),
    (np.array([["a"]]), "integer or float"),
])
def test_bad_images(bad, message):
    with pytest.raises(ValueError, match=message):
        local_binary_pattern(bad)


def test_bad_method_and_histogram_inputs():
    with pytest.raises(ValueError, match="unknown LBP method"):
        local_binary_pattern(np.zeros((3, 3), np.uint8), method="var")
    codes = np.zeros((3, 3), np.uint8)
    with pytest.raises(ValueError, match="selects none"):
        lbp_histogram(codes, mask=np.zeros((3, 3), bool))
    with pytest.raises(ValueError, match="shape"):
        lbp_histogram(codes, mask=np.zeros((2, 3), bool))
    with pytest.raises(ValueError, match="another method"):
        lbp_histogram(np.full((2, 2), 200, np.uint8), method="uniform")
