"""LBP exactness: the integer sign test behind the uint8 path, and equality with
scikit-image's codes on adversarial integer images (ties, extremes, tiny and odd shapes, other
integer dtypes) for every method."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from skimage.feature import local_binary_pattern as skimage_lbp

from daemon.perception.texture import lbp
from daemon.perception.texture.lbp import METHODS, local_binary_pattern


def _far_minus_centre_and_sides():
    """Every (F - c, S1 + S2 - 2c) a uint8 image can hold: (511, 1) and (1, 1021) int64."""
    a = np.arange(-255, 256, dtype=np.int64)[:, None]
    b = np.arange(-510, 511, dtype=np.int64)[None, :]
    return a, b


def test_integer_weights_have_the_exact_sign_on_the_whole_uint8_box():
    a, b = _far_minus_centre_and_sides()
    exact = 70711 * a + 29289 * b          # 1e5 / 0.70711 x the bilinear difference
    ours = lbp._SIGN_FAR * a + lbp._SIGN_SIDE * b
    np.testing.assert_array_equal(np.sign(ours), np.sign(exact))
    # zero only at the exact ties, and the sums stay far inside float32's exact integers
    assert np.argwhere(ours == 0).tolist() == [[255, 510]]
    assert np.abs(ours).max() + 255 * (lbp._SIGN_FAR + 2 * lbp._SIGN_SIDE) < 2 ** 24
    # the smallest non-tie |difference| is far above float64 rounding of pixel values <= 255
    assert 0.70711e-5 * np.abs(exact[exact != 0]).min() > 5e-4


def test_simpler_integer_weights_would_not_be_exact():
    # the two best approximations of 70711 / 29289 inside the box call a non-tie a tie
    for (far, side), (a, b) in (((169, 70), (70, -169)), ((408, 169), (169, -408))):
        assert far * a + side * b == 0 and 70711 * a + 29289 * b != 0
        assert np.sign(lbp._SIGN_FAR * a + lbp._SIGN_SIDE * b) == np.sign(70711 * a + 29289 * b)


def _exact_sign_sum(gray: np.ndarray, bit: int) -> np.ndarray:
    """577 (F - c) + 239 (S1 + S2 - 2c) in int64 with zero outside the image."""
    h, w = gray.shape
    padded = np.pad(gray.astype(np.int64), 1)
    row_sign = int(np.sign(lbp._ROW_OFFSETS[bit]))
    col_sign = int(np.sign(lbp._COL_OFFSETS[bit]))

    def at(dr, dc):
        return padded[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]

    c = at(0, 0)
    return (lbp._SIGN_FAR * (at(row_sign, col_sign) - c)
            + lbp._SIGN_SIDE * (at(row_sign, 0) + at(0, col_sign) - 2 * c))


def _planted_near_ties(shape=(240, 300), seed=0):
    """Random uint8 image with, for each diagonal, 2x2 corner groups planted at the (F - c,
    S1 + S2 - 2c) pairs whose bilinear difference is closest to zero without being zero, and at
    exact ties (F = c, S1 = c + t, S2 = c - t)."""
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, shape).astype(np.uint8)
    a, b = _far_minus_centre_and_sides()
    exact = np.abs(70711 * a + 29289 * b)
    near = np.argwhere((exact > 0) & (exact < 30000))
    pairs = [(int(i) - 255, int(j) - 510) for i, j in near] + [(0, 0)] * 40
    sites = [(r, c) for r in range(2, shape[0] - 2, 3) for c in range(2, shape[1] - 2, 3)]
    order = rng.permutation(len(sites))
    k = 0
    for bit in lbp._DIAGONALS:
        rs, cs = int(np.sign(lbp._ROW_OFFSETS[bit])), int(np.sign(lbp._COL_OFFSETS[bit]))
        for fa, sb in pairs:
            r, c = sites[order[k % len(sites)]]
            k += 1
            centres = [v for v in range(256)
                       if 0 <= v + fa <= 255 and max(0, 2 * v + sb - 255) <= min(255, 2 * v + sb)]
            if not centres:
                continue
            centre = int(rng.choice(centres))
            side_sum = 2 * centre + sb
            s1 = int(rng.integers(max(0, side_sum - 255), min(255, side_sum) + 1))
            img[r, c] = centre
            img[r + rs, c + cs] = centre + fa
            img[r + rs, c] = s1
            img[r, c + cs] = side_sum - s1
    return img


@pytest.mark.parametrize("bit", lbp._DIAGONALS)
def test_sign_filter_equals_integer_arithmetic(bit):
    rng = np.random.default_rng(bit)
    yy, xx = np.mgrid[0:64, 0:96]
    images = [_planted_near_ties(seed=bit), rng.integers(0, 256, (97, 131)).astype(np.uint8),
              np.full((9, 11), 255, np.uint8), ((xx * 7 + yy * 3) % 256).astype(np.uint8),
              (rng.integers(0, 2, (50, 70)) * 255).astype(np.uint8)]
    for gray in images:
        got = cv2.filter2D(gray, cv2.CV_8U, lbp._SIGN_KERNELS[bit], delta=128.0,
                           borderType=cv2.BORDER_CONSTANT)
        np.testing.assert_array_equal(got, np.clip(128 + _exact_sign_sum(gray, bit), 0, 255))


def _assert_equal_all_methods(img, name):
    for method in METHODS:
        expected = skimage_lbp(img, 8, 1, method=method)
        got = local_binary_pattern(img, method=method)
        assert got.shape == img.shape and got.dtype == np.uint8
        wrong = np.argwhere(expected != got)
        assert len(wrong) == 0, (f"{name} {img.dtype} {img.shape}: {len(wrong)} codes differ "
                                 f"from skimage ({method}), first at {wrong[:3].tolist()}")


def test_planted_near_ties_equal_skimage():
    _assert_equal_all_methods(_planted_near_ties(), "planted near-ties")


def _adversarial_uint8():
    rng = np.random.default_rng(3)
    for value in (0, 1, 127, 128, 200, 254, 255):
        yield f"constant {value}", np.full((23, 31), value, np.uint8)
    yield "checker 0/255", (np.indices((40, 50)).sum(0) % 2 * 255).astype(np.uint8)
    yield "random 0/255", (rng.integers(0, 2, (45, 61)) * 255).astype(np.uint8)
    yield "random 0/1/254/255", rng.choice(np.array([0, 1, 254, 255], np.uint8), (33, 47))
    yy, xx = np.mgrid[0:90, 0:110]
    yield "ramps (exact ties everywhere)", ((xx + 2 * yy) % 256).astype(np.uint8)
    yield "saddles", ((xx - 55) * (yy - 45) // 40 + 128).clip(0, 255).astype(np.uint8)
    flat = np.full((120, 140), 90, np.uint8)
    flat[30:70, 40:100] = 91
    flat[80:, :60] = rng.integers(85, 95, (40, 60))
    yield "large flat areas with steps", flat
    smooth = cv2.GaussianBlur(rng.random((150, 170)).astype(np.float32), (0, 0), 5)
    yield "smooth quantised", cv2.normalize(smooth, None, 0, 12, cv2.NORM_MINMAX).astype(np.uint8)
    for shape in ((1, 1), (1, 2), (2, 1), (2, 2), (3, 3), (1, 17), (17, 1), (2, 9), (9, 2),
                  (7, 13), (13, 7), (31, 1)):
        yield "tiny random", rng.integers(0, 256, shape).astype(np.uint8)
        yield "tiny few levels", rng.integers(0, 3, shape).astype(np.uint8)
        yield "tiny constant", np.full(shape, 77, np.uint8)
    # row and column binades past 1024, 2048 and 4096 (the tie rules change there)
    yield "tall flat", np.full((4200, 5), 60, np.uint8)
    yield "wide flat", np.full((5, 4200), 60, np.uint8)
    yield "tall few levels", rng.integers(40, 43, (2100, 7)).astype(np.uint8)
    yield "wide few levels", rng.integers(40, 43, (7, 2100)).astype(np.uint8)


@pytest.mark.parametrize("name, img", list(_adversarial_uint8()),
                         ids=lambda v: v if isinstance(v, str) else "")
def test_adversarial_uint8_images_equal_skimage(name, img):
    _assert_equal_all_methods(img, name)


def _other_integer_dtypes():
    rng = np.random.default_rng(5)
    yy, xx = np.mgrid[0:40, 0:50]
    ramp = (xx + yy) % 256
    for dtype in (np.uint16, np.int16, np.int32, np.int64, np.uint32, np.uint64, np.int8):
        yield "ramp", ramp.astype(dtype) if dtype != np.int8 else (ramp % 128).astype(dtype)
        yield "few levels", rng.integers(0, 3, (30, 41)).astype(dtype)
        yield "constant", np.full((6, 5), 7, dtype)
        yield "tiny", rng.integers(0, 100, (1, 9)).astype(dtype)
    yield "uint16 full range", rng.integers(0, 65536, (50, 60)).astype(np.uint16)
    yield "uint16 ties above 255", (300 + (xx + 2 * yy) * 3).astype(np.uint16)
    yield "int16 negative", rng.integers(-32768, 32768, (40, 45)).astype(np.int16)
    yield "int16 negative ties", (np.abs(xx - 25) + np.abs(yy - 20) - 30).astype(np.int16)
    yield "int8 extremes", rng.choice(np.array([-128, -1, 0, 1, 127], np.int8), (30, 30))
    yield "int64 large", rng.integers(-2 ** 40, 2 ** 40, (30, 35)).astype(np.int64)
    yield "int64 large ties", ((xx + yy) * 2 ** 30).astype(np.int64)
    yield "int32 constant negative", np.full((8, 9), -5, np.int32)
    # beyond 2**53 neighbours differing by 1 are equal in the float64 image scikit-image reads
    yield "int64 beyond 2**53", (2 ** 60 + rng.integers(0, 3, (20, 25))).astype(np.int64)
    yield "uint64 near the top", (2 ** 64 - 1 - rng.integers(0, 3000, (20, 25)).astype(np.uint64))


@pytest.mark.parametrize("name, img", list(_other_integer_dtypes()),
                         ids=lambda v: v if isinstance(v, str) else "")
def test_other_integer_dtypes_equal_skimage(name, img):
    _assert_equal_all_methods(img, name)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.integers(1, 40), st.integers(1, 256), st.integers(0, 255),
       st.integers(0, 2 ** 32 - 1))
def test_random_small_uint8_images_equal_skimage(h, w, levels, low, seed):
    rng = np.random.default_rng(seed)
    img = np.clip(low + rng.integers(0, levels, (h, w)), 0, 255).astype(np.uint8)
    _assert_equal_all_methods(img, "hypothesis")


def test_uint8_path_does_not_keep_the_returned_array():
    # the work arrays are reused between calls; the codes returned must not be one of them
    img = np.random.default_rng(9).integers(0, 256, (20, 30)).astype(np.uint8)
    first = local_binary_pattern(img)
    kept = first.copy()
    local_binary_pattern(np.full((20, 30), 3, np.uint8))
    np.testing.assert_array_equal(first, kept)


def _rule_map(layout, h, w):
    rules = np.full((h, w), -1, np.int64)
    for rows, cols, rule in layout:
        assert (rules[rows, cols] == -1).all(), "rectangles overlap"
        rules[rows, cols] = rule
    assert (rules >= 0).all(), "rectangles leave pixels uncovered"
    return rules


@pytest.mark.parametrize("h, w", [(1, 1), (3, 700), (129, 1025), (960, 1280)])
def test_tie_layout_cut_from_the_canvas_equals_the_layout_of_the_image_itself(h, w):
    for bit in lbp._DIAGONALS:
        cut = _rule_map(lbp._tie_layout(h, w, bit), h, w)
        own = _rule_map(lbp._canvas_tie_layout(h, w, bit), h, w)
        np.testing.assert_array_equal(cut, own)


def test_images_of_changing_sizes_reuse_work_arrays_correctly():
    # larger, smaller, odd and over-the-cap sizes in turn: the kept work arrays are views cut
    # to each size
    rng = np.random.default_rng(12)
    shapes = [(300, 400), (7, 5), (301, 399), (1, 1), (40, 1000), (300, 400)]
    for shape in shapes:
        img = rng.integers(0, 4, shape).astype(np.uint8)
        assert np.array_equal(local_binary_pattern(img), skimage_lbp(img, 8, 1)), shape
    old_cap = lbp._SCRATCH_MAX_PIXELS
    try:
        lbp._SCRATCH_MAX_PIXELS = 100          # every larger image takes fresh arrays
        for shape in shapes:
            img = rng.integers(0, 4, shape).astype(np.uint8)
            assert np.array_equal(local_binary_pattern(img), skimage_lbp(img, 8, 1)), shape
    finally:
        lbp._SCRATCH_MAX_PIXELS = old_cap


def test_views_equal_skimage():
    img = np.random.default_rng(13).integers(0, 5, (60, 80)).astype(np.uint8)
    for view in (img[::2, 1::3], img.T, img[::-1], img[5:40, 7:70], np.rot90(img, 3)):
        assert np.array_equal(local_binary_pattern(view), skimage_lbp(view, 8, 1))
