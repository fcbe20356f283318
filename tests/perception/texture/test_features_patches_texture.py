"""Patches, HOG, MR8 textons, shape features: orientation, shapes, invariances, bad input."""

import cv2
import numpy as np
import pytest

from daemon.perception.segment.core import region_from_mask
from daemon.perception.texture.features import FeatureParams, patch_lbp_features, shape_features, sock_view
from daemon.perception.texture.hog import hog_descriptor
from daemon.perception.texture.mr8 import N_RESPONSES, learn_textons, mr8_responses, texton_histogram, texton_map
from daemon.perception.texture.patches import PatchSpec, extract_patches, principal_angle_rad, sock_patches


def _ellipse(angle_deg=20.0, shape=(240, 360), axes=(140, 45)):
    m = np.zeros(shape, np.uint8)
    cv2.ellipse(m, (shape[1] // 2, shape[0] // 2), axes, angle_deg, 0, 360, 1, -1)
    return m.astype(bool)


def test_principal_angle_follows_the_y_up_convention():
    # cv2 turns the ellipse clockwise on screen (y down): -30 degrees with y up
    assert np.degrees(principal_angle_rad(_ellipse(30.0))) == pytest.approx(-30.0, abs=0.5)
    assert np.degrees(principal_angle_rad(_ellipse(-60.0))) == pytest.approx(60.0, abs=0.5)


def test_extract_patches_rotation():
    img = np.zeros((50, 50), np.uint8)
    img[10:40, 24:26] = 255  # a vertical bar
    up = extract_patches(img, np.array([[24.5, 24.5]]), np.array([np.pi / 2]), size_px=20)[0]
    # turning the patch frame by 90 degrees makes the bar horizontal
    assert up[9:11].mean() > 200 and up[:, 9:11].mean() < 150


def test_contour_patches_have_the_outside_at_the_top():
    mask = _ellipse()
    region = region_from_mask(mask)
    gray = (mask * 200).astype(np.uint8)
    g, m, c, a, is_contour = sock_patches(gray, mask, region.contour_px, px_per_mm=2.0)
    assert is_contour.sum() > 10 and (~is_contour).sum() > 3
    assert g.shape[1:] == (42, 42) and m.shape[1:] == (40, 40)
    top, bottom = m[is_contour, :4].mean(), m[is_contour, -4:].mean()
    assert bottom == 1.0 and top < bottom
    assert m.reshape(len(m), -1).mean(1).min() >= PatchSpec().min_coverage


def test_patch_lbp_features_invariant_to_sock_rotation():
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.integers(0, 256, (600, 600)).astype(np.uint8), (0, 0), 1.0)
    mask = np.zeros((600, 600), bool)
    mask[200:400, 100:500] = True
    rgb = np.dstack([tex] * 3)
    params = FeatureParams()
    X0, _ = patch_lbp_features(sock_view(rgb, mask, px_per_mm=2.0, params=params), params)
    X1, _ = patch_lbp_features(sock_view(np.ascontiguousarray(np.rot90(rgb)), np.rot90(mask).copy(),
                                         px_per_mm=2.0, params=params), params)
    assert X0.shape[1] == 256 and np.allclose(X0.sum(1), 1)
    # rotation-normalised patches: the mean histograms agree closely
    assert np.abs(X0.mean(0) - X1.mean(0)).sum() < 0.1


def test_hog_golden_and_errors():
    patch = np.zeros((20, 20))
    patch[:, 10:] = 1.0  # a vertical edge: gradient along x -> orientation 0 -> bin 0
    h = hog_descriptor(patch)
    assert h.shape == (18,) and h.sum() == pytest.approx(1.0)
    assert h[0] + h[9] == pytest.approx(1.0)
    assert hog_descriptor(np.zeros((5, 5))).sum() == 0
    with pytest.raises(ValueError, match="3x3"):
        hog_descriptor(np.zeros((2, 8)))


def test_mr8_textons_histograms():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (80, 90)).astype(np.uint8)
    r = mr8_responses(img)
    assert r.shape == (80, 90, N_RESPONSES) and r.dtype == np.float32
    # the oriented responses are maxima over orientation: a 90 degree turn of an isotropic
    # texture changes them little
    r90 = mr8_responses(np.ascontiguousarray(np.rot90(img)))
    assert abs(float(r[..., :6].mean()) - float(r90[..., :6].mean())) < 0.05
    textons = learn_textons(r.reshape(-1, N_RESPONSES), n_textons=16, seed=0)
    labels = texton_map(r, textons)
    assert labels.shape == (80, 90) and labels.max() < 16
    h = texton_histogram(labels, 16)
    assert h.shape == (16,) and h.sum() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="at least 16"):
        learn_textons(r.reshape(-1, 8)[:10], n_textons=16)
    with pytest.raises(ValueError, match="grey"):
        mr8_responses(np.zeros((4, 4, 3)))


def test_shape_features_separate_long_and_compact_masks():
    long = _ellipse(axes=(150, 40), shape=(400, 400))
    compact = _ellipse(axes=(70, 55), shape=(400, 400))
    f_long = shape_features(sock_view(np.zeros((400, 400, 3), np.uint8), long, px_per_mm=2.0))
    f_compact = shape_features(sock_view(np.zeros((400, 400, 3), np.uint8), compact, px_per_mm=2.0))
    assert f_long.shape == f_compact.shape and np.all(f_long >= 0)
    assert np.abs(f_long - f_compact).sum() > 0.05


@pytest.mark.parametrize("rgb, mask, message", [
    (np.zeros((10, 10), np.uint8), np.ones((10, 10), bool), r"\(H, W, 3\)"),
    (np.zeros((10, 10, 3), np.float32), np.ones((10, 10), bool), "uint8"),
    (np.zeros((10, 10, 3), np.uint8), np.ones((9, 10), bool), "shape"),
    (np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10), bool), "empty"),
])
def test_sock_view_bad_inputs(rgb, mask, message):
    with pytest.raises(ValueError, match=message):
        sock_view(rgb, mask, px_per_mm=2.0)


def test_macro_lbp_adds_a_half_scale_histogram():
    rng = np.random.default_rng(2)
    tex = cv2.GaussianBlur(rng.integers(0, 256, (400, 400)).astype(np.uint8), (0, 0), 1.0)
    mask = np.zeros((400, 400), bool)
    mask[100:300, 80:320] = True
    view = sock_view(np.dstack([tex] * 3), mask, px_per_mm=2.0)
    plain, _ = patch_lbp_features(view, FeatureParams())
    both, _ = patch_lbp_features(view, FeatureParams(macro_lbp=True))
    assert both.shape == (plain.shape[0], 512)
    np.testing.assert_allclose(both[:, :256] * 2, plain)
    np.testing.assert_allclose(both.sum(1), 1.0)


def _random_masks(rng, n: int):
    """Blobs with holes, several components, one-pixel speckle."""
    for _ in range(n):
        h, w = rng.integers(5, 120, 2)
        if rng.random() < 0.3:
            yield rng.random((h, w)) > 0.7
        else:
            yield cv2.GaussianBlur(rng.random((h, w)), (0, 0), rng.uniform(0.5, 4)) > 0.5


def test_outer_border_points_keep_every_extreme_of_the_mask():
    """The minimum-area rectangle (up to float32 rounding) and the bounding box from the outer
    borders equal those of all the mask's pixels (pairing's canonical_sock relies on it)."""
    from daemon.perception.texture.patches import outer_border_points

    assert outer_border_points(np.zeros((4, 5), bool)) is None
    square = np.zeros((6, 6), bool)
    square[1:4, 2:5] = True  # 3 x 3: every pixel but the centre is on the border
    assert sorted(map(tuple, outer_border_points(square))) == sorted(
        (x, y) for y in range(1, 4) for x in range(2, 5) if (x, y) != (3, 2))
    rng = np.random.default_rng(1)
    for mask in _random_masks(rng, 60):
        if np.count_nonzero(mask) < 3:
            continue
        every = cv2.findNonZero(mask.view(np.uint8))
        border = outer_border_points(mask)
        (c_b, s_b, a_b), (c_e, s_e, a_e) = cv2.minAreaRect(border), cv2.minAreaRect(every)
        # the same hull; OpenCV's float32 calipers may round differently from another start
        np.testing.assert_allclose([*c_b, *s_b, a_b], [*c_e, *s_e, a_e], rtol=0, atol=1e-3)
        assert cv2.boundingRect(border) == cv2.boundingRect(every)


def test_size_mm_golden_and_equal_to_all_pixel_extents():
    from daemon.perception.texture.features import size_mm

    rect = np.zeros((20, 30), bool)
    rect[5:9, 3:13] = True  # 10 x 4 px, long axis horizontal
    assert size_mm(rect, px_per_mm=2.0) == (5.0, 2.0)

    def all_pixels(mask, px_per_mm):
        ys, xs = np.nonzero(mask)
        theta = principal_angle_rad(mask)
        u = np.array([np.cos(theta), -np.sin(theta)])
        v = np.array([-u[1], u[0]])
        pts = np.stack([xs, ys], 1).astype(np.float64)
        a, b = pts @ u, pts @ v
        return (a.max() - a.min() + 1) / px_per_mm, (b.max() - b.min() + 1) / px_per_mm

    rng = np.random.default_rng(0)
    for mask in _random_masks(rng, 60):
        if mask.any():
            np.testing.assert_allclose(size_mm(mask, px_per_mm=1.5), all_pixels(mask, 1.5),
                                       rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="non-empty"):
        size_mm(np.zeros((4, 4), bool), px_per_mm=1.0)


def test_upright_mask_equals_the_all_pixel_reference():
    from daemon.perception.texture.features import upright_mask

    def reference(mask, size_px):
        theta = principal_angle_rad(mask)
        ys, xs = np.nonzero(mask)
        half = int(np.ceil(np.hypot(mask.shape[0], mask.shape[1]) / 2)) + 2
        big = extract_patches(mask.view(np.uint8), np.array([[xs.mean(), ys.mean()]]),
                              np.array([theta]), size_px=2 * half,
                              interpolation=cv2.INTER_NEAREST)[0]
        ys, xs = np.nonzero(big)
        crop = big[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
        return cv2.resize(crop * 255, tuple(size_px), interpolation=cv2.INTER_AREA)

    rng = np.random.default_rng(1)
    for _ in range(40):
        h, w = rng.integers(8, 150, 2)
        mask = cv2.GaussianBlur(rng.random((h, w)), (0, 0), rng.uniform(0.5, 4)) > 0.5
        if mask.any():
            np.testing.assert_array_equal(upright_mask(mask, size_px=(128, 64)),
                                          reference(mask, (128, 64)))


@pytest.mark.parametrize("interpolation", [cv2.INTER_LINEAR, cv2.INTER_NEAREST])
@pytest.mark.parametrize("kind", ["uint8", "float32", "rgb"])
def test_batched_patches_equal_one_warp_per_patch(interpolation, kind):
    from daemon.perception.texture.patches import _warp_patches

    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (90, 120, 3) if kind == "rgb" else (90, 120)).astype(np.uint8)
    image = cv2.GaussianBlur(image, (0, 0), 1.5)
    if kind == "float32":
        image = image.astype(np.float32) / 7.0
    for trial in range(8):
        n = int(rng.integers(2, 40))
        centres = rng.uniform(-15, 135, (n, 2))  # some patches leave the image
        angles = rng.uniform(-np.pi, np.pi, n)
        if trial % 3 == 0:
            angles = np.round(angles / (np.pi / 2)) * (np.pi / 2)  # exact right angles
        size = int(rng.integers(3, 30))
        got = extract_patches(image, centres, angles, size_px=size, interpolation=interpolation)
        c0 = (size - 1) / 2.0
        cos, sin = np.cos(angles), np.sin(angles)
        mats = np.stack([np.stack([cos, sin, centres[:, 0] - (cos + sin) * c0], 1),
                         np.stack([-sin, cos, centres[:, 1] - (cos - sin) * c0], 1)], 1)
        expected = _warp_patches(image, mats, size_px=size, interpolation=interpolation)
        assert got.dtype == image.dtype and got.shape == expected.shape
        np.testing.assert_array_equal(got, expected)
