"""Which end of a heel up / down tube is the toe: corner fills and the fit chooser (issue 4)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from daemon.perception.sockmodel import fit as sf
from daemon.perception.sockmodel.model import FitSettings, ModelFit, SockModelFitter, approach_angles, region_from_mask

HALF = 50.0                       # half width of the test tube, px


def tube_mask(*, toe_radius_px: float, shape=(400, 600)) -> np.ndarray:
    """A horizontal tube from x = 100 (square opening) to x = 400 (toe with corners of
    ``toe_radius_px``), y from 200 to 300."""
    m = np.zeros(shape, np.uint8)
    r = int(toe_radius_px)
    cv2.rectangle(m, (100, 200), (400 - r, 300), 1, -1)
    cv2.rectangle(m, (400 - r, 200 + r), (400, 300 - r), 1, -1)
    for cy in (200 + r, 300 - r):
        cv2.circle(m, (400 - r, cy), r, 1, -1)
    return m.astype(bool)


def tube_params(*, toe_at_right: bool = True, toe_radius_px: float = HALF) -> np.ndarray:
    toe, opening = ((400.0, 250.0), (100.0, 250.0)) if toe_at_right else ((100.0, 250.0),
                                                                          (400.0, 250.0))
    return np.array([[*toe, 250.0, 250.0, *opening, toe_radius_px, 2 * HALF]])


def expected_round_toe_fill(radius_px: float, *, depth=0.35, lateral=0.35, n=7) -> float:
    """The share of the corner grid inside a toe with corner circles of this radius (exact
    geometry, no pixels): a point b back from the tip and t from the axis is inside when it is
    off the corner or within the circle about (radius back, HALF - radius across)."""
    b, t = np.meshgrid(np.linspace(0, depth, n) * HALF, np.linspace(1 - lateral, 1, n) * HALF)
    corner = (b < radius_px) & (t > HALF - radius_px)
    inside = (radius_px - b) ** 2 + (t - (HALF - radius_px)) ** 2 <= radius_px ** 2
    return float(np.mean(~corner | inside))


@pytest.mark.parametrize("radius", [30.0, 40.0, 50.0])
def test_corner_fills_of_a_square_opening_and_a_rounded_toe(radius):
    mask = tube_mask(toe_radius_px=radius)
    fills = sf.tube_end_corner_fills(mask, tube_params(toe_radius_px=radius))
    assert fills.shape == (1, 2)
    assert fills[0, 0] == pytest.approx(1.0)                       # square opening: full
    assert fills[0, 1] == pytest.approx(expected_round_toe_fill(radius), abs=0.08)
    assert fills[0, 1] < 0.6


def test_corner_fills_follow_the_ends_and_turn_with_the_sock():
    mask = tube_mask(toe_radius_px=40.0)
    right = sf.tube_end_corner_fills(mask, tube_params(toe_at_right=True))
    left = sf.tube_end_corner_fills(mask, tube_params(toe_at_right=False))
    np.testing.assert_allclose(right[0], left[0, ::-1])            # ends swapped, fills swapped
    # the same sock a quarter turn round (image and parameters): the same fills
    turned = np.rot90(mask).copy()                                  # (x, y) -> (y, W - 1 - x)
    p = tube_params(toe_at_right=True)[0]
    w = mask.shape[1]
    q = p.copy()
    for i in (0, 2, 4):
        q[i], q[i + 1] = p[i + 1], w - 1 - p[i]
    np.testing.assert_allclose(sf.tube_end_corner_fills(turned, q[None]), right, atol=0.03)


def test_corner_fills_refuse_bad_inputs():
    mask = tube_mask(toe_radius_px=40.0)
    with pytest.raises(ValueError, match="dtype bool"):
        sf.tube_end_corner_fills(mask.astype(np.uint8), tube_params())
    with pytest.raises(ValueError, match=r"shape \(K, 8\)"):
        sf.tube_end_corner_fills(mask, np.zeros((1, 5)))
    # a tube off the image reads empty corners, not an error
    off = tube_params() + np.array([5000.0, 0, 5000, 0, 5000, 0, 0, 0])
    np.testing.assert_array_equal(sf.tube_end_corner_fills(mask, off), [[0.0, 0.0]])


def _fit(params: np.ndarray, cost: float, model: str = "heel") -> ModelFit:
    return ModelFit(model, params, 0.0 if model == "heel" else 1.0, cost, 1.0, 0.5,
                    np.zeros((4, 2)), {}, [], 0)


def test_chooser_takes_the_heel_start_whose_ends_agree_with_the_mask():
    mask = tube_mask(toe_radius_px=40.0)
    region = region_from_mask(mask)
    right = _fit(tube_params(toe_at_right=True)[0], 0.50)
    flipped = _fit(tube_params(toe_at_right=False)[0], 0.45)        # cheaper, ends reversed
    fitter = SockModelFitter(None)
    assert fitter.choose_fit([flipped, right], region) is right
    assert fitter.choose_fit([flipped, right], region, model="heel") is right
    # without the check, or when no start agrees, the least cost wins
    plain = SockModelFitter(None, settings=FitSettings(check_ends=False))
    assert plain.choose_fit([flipped, right], region) is flipped
    assert fitter.choose_fit([flipped], region) is flipped
    # illegal starts never win; families compare by cost; unknown family names are refused
    illegal = _fit(tube_params(toe_at_right=True)[0], np.inf)
    assert fitter.choose_fit([illegal], region) is None
    side = _fit(tube_params(toe_at_right=False)[0], 0.40, model="side")
    assert fitter.choose_fit([flipped, right, side], region) is side
    assert fitter.choose_fit([flipped, right, side], region, model="bunched") is None
    with pytest.raises(ValueError, match="model must be"):
        fitter.choose_fit([right], region, model="sideways")


def test_shape_fit_of_a_heel_tube_puts_the_toe_at_the_rounded_end():
    rgb = np.full((400, 600, 3), 90, np.uint8)
    mask = tube_mask(toe_radius_px=40.0)
    rgb[mask] = (200, 60, 60)
    fit = SockModelFitter(None).fit(rgb, region_from_mask(mask), px_per_mm=1.0, mode="heel_up")
    assert fit.ok, fit.reason
    assert fit.landmarks["toe"].px[0] > 330 and fit.landmarks["opening"].px[0] < 170


def test_approach_angles_equal_the_gradient_of_the_whole_smoothed_mask():
    rng = np.random.default_rng(3)
    for _ in range(20):
        m = np.zeros((240, 320), np.uint8)
        cv2.fillPoly(m, [cv2.convexHull(rng.uniform(-20, 340, (6, 2)).astype(np.int32))], 1)
        if m.sum() < 100:
            continue
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        contour = contours[0][:, 0].astype(np.float64)
        points = rng.uniform(0, 320, (3, 2))
        blur = cv2.GaussianBlur(m.astype(np.float32), (11, 11), 0)
        dx, dy = cv2.Scharr(blur, cv2.CV_32F, 1, 0), cv2.Scharr(blur, cv2.CV_32F, 0, 1)
        edge = contour[np.argmin(np.linalg.norm(contour[None] - points[:, None], axis=2), axis=1)]
        ix, iy = np.round(edge[:, 0]).astype(int), np.round(edge[:, 1]).astype(int)
        np.testing.assert_allclose(approach_angles(m.astype(bool), points, contour),
                                   np.arctan2(-dy[iy, ix], dx[iy, ix]), atol=1e-6)
