"""Sock model geometry, legal sets, coordinate descent and degenerate inputs (issue 4)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from daemon.perception.sockmodel import fit as sf
from daemon.perception.sockmodel import geometry as geo
from daemon.perception.sockmodel.model import (
    FitSettings,
    SockModelFitter,
    approach_angles,
    region_from_mask,
    with_weights,
)

PPM = 3.0
IMAGE_HW = (960, 1280)


def legal_tube(opening_xy, heading_rad, leg_mm, foot_mm, bend_rad, width_mm, toe_frac, heel_sign):
    """Side / heel parameters (px) built from physical sizes; the bend turns away from the heel."""
    o = np.asarray(opening_xy, float)
    u1 = np.array([np.cos(heading_rad), np.sin(heading_rad)])
    j = o + leg_mm * PPM * u1
    turn = -heel_sign * bend_rad if heel_sign != 0 else bend_rad
    h2 = heading_rad + turn
    t = j + foot_mm * PPM * np.array([np.cos(h2), np.sin(h2)])
    w = width_mm * PPM
    # centre the three points in the image so every sock lies inside it
    shift = np.array([640.0, 480.0]) - (o + j + t) / 3 + (np.asarray(opening_xy) - (640.0, 480.0)) * 0.1
    o, j, t = o + shift, j + shift, t + shift
    return np.array([t[0], t[1], j[0], j[1], o[0], o[1], toe_frac * w / 2, w])


def mask_of(polygon: np.ndarray, shape=IMAGE_HW) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    cv2.fillPoly(m, [np.round(polygon).astype(np.int32)], 1)
    return m.astype(bool)


tube_params = st.builds(
    legal_tube,
    opening_xy=st.tuples(st.floats(200, 1000), st.floats(200, 700)),
    heading_rad=st.floats(-np.pi, np.pi),
    leg_mm=st.floats(60, 150), foot_mm=st.floats(120, 190),
    bend_rad=st.floats(0.0, np.deg2rad(110)), width_mm=st.floats(60, 110),
    toe_frac=st.floats(0.35, 1.0), heel_sign=st.sampled_from([1.0, -1.0]))


@settings(max_examples=40, deadline=None)
@given(tube_params)
def test_side_generator_gives_legal_simple_closed_polygons(params):
    heel_sign = 1.0 if geo.tube_legal(params, heel_sign=1.0, px_per_mm=PPM)[0] else -1.0
    # a short leg cannot bend far (the inner corner would fold over): those are not legal
    assume(geo.tube_legal(params, heel_sign=heel_sign, px_per_mm=PPM)[0])
    poly, weights, lms = geo.tube_polygon(params, heel_sign=heel_sign, inset_px=6 * PPM)
    assert poly.shape[0] == 1 and poly.shape[2] == 2
    assert np.all(np.isfinite(poly))
    assert not np.allclose(poly[0, 0], poly[0, -1])          # closed implicitly
    assert geo.polygon_is_simple(poly[0])
    assert np.isclose(weights.sum(), 1.0)
    # draw on a canvas that holds the whole outline (long socks can reach past the image)
    shift = 20.0 - poly[0].min(axis=0)
    size = np.ceil(poly[0].max(axis=0) + shift + 20).astype(int)
    inside = mask_of(poly[0] + shift, shape=(size[1], size[0]))
    for name in ("opening", "heel", "toe"):
        x, y = np.round(lms[name][0] + shift).astype(int)
        assert inside[y, x], f"{name} landmark falls outside the outline"


@settings(max_examples=40, deadline=None)
@given(st.floats(-np.deg2rad(38), np.deg2rad(38)), st.floats(-np.pi, np.pi))
def test_heel_model_allows_small_bends_either_way(bend, heading):
    p = legal_tube((600, 450), heading, 100, 150, bend, 80, 0.8, 0.0)
    assert geo.tube_legal(p, heel_sign=0.0, px_per_mm=PPM)[0]
    poly, _, _ = geo.tube_polygon(p, heel_sign=0.0)
    assert geo.polygon_is_simple(poly[0])


@settings(max_examples=60, deadline=None)
@given(st.floats(200, 1000), st.floats(200, 700), st.floats(-np.pi, np.pi), st.floats(120, 300),
       st.floats(0.35, 1.0), st.floats(0.35, 1.0), st.floats(20, 60), st.floats(20, 60),
       st.floats(0.2, 0.8))
def test_bunched_generator_gives_legal_simple_closed_polygons(x, y, heading, length_mm, fa, fb,
                                                              ha_mm, hb_mm, opening_frac):
    u = np.array([np.cos(heading), np.sin(heading)])
    a = np.array([640.0, 480.0]) + 0.2 * (np.array([x, y]) - (640.0, 480.0)) - 0.5 * length_mm * PPM * u
    b = a + length_mm * PPM * u
    ha, hb = ha_mm * PPM, hb_mm * PPM
    ra, rb = fa * ha, fb * hb
    d = opening_frac * length_mm * PPM
    p = np.array([a[0], a[1], b[0], b[1], ra, rb, ha, hb, d])
    # the opening must be clear of both rounded ends
    assume(ra + 0.1 * ha <= d <= length_mm * PPM - rb - 0.1 * hb)
    assert geo.bunched_legal(p, px_per_mm=PPM)[0]
    poly, _, lms = geo.bunched_polygon(p)
    assert geo.polygon_is_simple(poly[0])
    assert mask_of(poly[0])[tuple(np.round(lms["opening"][0][::-1]).astype(int))]


def test_illegal_configurations_are_refused():
    p = legal_tube((300, 300), 0.0, 100, 150, np.deg2rad(60), 80, 0.8, 1.0)
    assert geo.tube_legal(p, heel_sign=1.0, px_per_mm=PPM)[0]
    assert not geo.tube_legal(p, heel_sign=-1.0, px_per_mm=PPM)[0]   # heel would be concave
    assert not geo.tube_legal(p, heel_sign=0.0, px_per_mm=PPM)[0]    # too bent for heel up/down
    too_narrow = p.copy()
    too_narrow[7] = 10 * PPM
    too_narrow[6] = 4 * PPM
    assert not geo.tube_legal(too_narrow, heel_sign=1.0, px_per_mm=PPM)[0]
    flat_toe = p.copy()
    flat_toe[6] = 0.05 * p[7]
    assert not geo.tube_legal(flat_toe, heel_sign=1.0, px_per_mm=PPM)[0]
    with pytest.raises(ValueError, match="shape"):
        geo.tube_polygon(np.zeros(5), heel_sign=1.0)
    with pytest.raises(ValueError, match="heel_sign"):
        geo.tube_polygon(p, heel_sign=2.0)


def synthetic_sock(heel_sign=1.0, heading=0.4, bend=np.deg2rad(65)):
    params = legal_tube((330, 260), heading, 110, 160, bend, 85, 0.9, heel_sign)
    poly, _, lms = geo.tube_polygon(params, heel_sign=heel_sign, inset_px=6 * PPM)
    mask = mask_of(poly[0])
    return mask, {k: v[0] for k, v in lms.items()}


@pytest.fixture(scope="module")
def shape_fitter():
    return SockModelFitter(None, settings=with_weights(FitSettings(), beta=1.0))


def test_each_sweep_never_increases_the_cost(shape_fitter):
    mask, _ = synthetic_sock()
    rgb = np.zeros(mask.shape + (3,), np.uint8)
    fits, _ = shape_fitter.fit_models(rgb, region_from_mask(mask), px_per_mm=PPM, mode=None)
    history = np.array(fits[0].history)
    assert history.shape[0] > 5
    finite = np.isfinite(history[0])
    assert finite.all(), "every initialisation must start legal"
    assert np.all(np.diff(history, axis=0) <= 1e-12)
    assert np.all(history[-1] < history[0])


@pytest.mark.parametrize("heel_sign,heading", [(1.0, 0.4), (-1.0, 2.5), (1.0, -2.0)])
def test_known_pose_is_recovered_within_a_few_mm(shape_fitter, heel_sign, heading):
    mask, truth = synthetic_sock(heel_sign, heading)
    rgb = np.zeros(mask.shape + (3,), np.uint8)
    fit = shape_fitter.fit(rgb, region_from_mask(mask), px_per_mm=PPM, mode="sideways")
    assert fit.ok, fit.reason
    assert fit.mode == "sideways"
    for name in ("opening", "heel", "toe"):
        err_mm = np.linalg.norm(np.array(fit.landmarks[name].px) - truth[name]) / PPM
        assert err_mm < 4.0, f"{name} off by {err_mm:.1f} mm"
        assert 0.0 <= fit.landmarks[name].confidence <= 1.0


def test_returned_configuration_is_always_legal(shape_fitter):
    rng = np.random.default_rng(3)
    rgb = np.zeros(IMAGE_HW + (3,), np.uint8)
    for _ in range(3):
        # blobs that are no sock at all: an ellipse and a rotated rectangle
        m = np.zeros(IMAGE_HW, np.uint8)
        c = (int(rng.integers(400, 800)), int(rng.integers(300, 600)))
        axes = (int(rng.integers(200, 420)), int(rng.integers(90, 150)))
        cv2.ellipse(m, c, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        fits, _ = shape_fitter.fit_models(rgb, region_from_mask(m.astype(bool)), px_per_mm=PPM,
                                          mode=None)
        for f in fits:
            if np.isfinite(f.cost):
                assert geo.tube_legal(f.params, heel_sign=f.kind, px_per_mm=PPM)[0]
        bf, _ = shape_fitter.fit_models(rgb, region_from_mask(m.astype(bool)), px_per_mm=PPM,
                                        mode="bunched")
        for f in bf:
            if np.isfinite(f.cost):
                assert geo.bunched_legal(f.params, px_per_mm=PPM)[0]


def test_tiny_mask_cannot_be_fitted(shape_fitter):
    m = np.zeros(IMAGE_HW, bool)
    m[400:420, 500:530] = True
    fit = shape_fitter.fit(np.zeros(IMAGE_HW + (3,), np.uint8), region_from_mask(m), px_per_mm=PPM)
    assert not fit.ok and fit.landmarks == {} and "too small" in fit.reason


def test_mask_touching_the_border_cannot_be_fitted(shape_fitter):
    mask, _ = synthetic_sock()
    ys, xs = np.nonzero(mask)
    shifted = np.zeros_like(mask)
    shifted[ys, np.clip(xs - xs.min(), 0, None)] = True            # flush with the left edge
    fit = shape_fitter.fit(np.zeros(IMAGE_HW + (3,), np.uint8), region_from_mask(shifted),
                           px_per_mm=PPM)
    assert not fit.ok and "border" in fit.reason


def test_merged_socks_cannot_be_fitted(shape_fitter):
    a, _ = synthetic_sock(1.0, 0.1, np.deg2rad(70))
    b, _ = synthetic_sock(-1.0, 1.6, np.deg2rad(70))
    merged = a | np.roll(b, (120, 150), axis=(0, 1))
    assert cv2.connectedComponents(merged.astype(np.uint8))[0] == 2   # one blob + background
    fit = shape_fitter.fit(np.zeros(IMAGE_HW + (3,), np.uint8), region_from_mask(merged),
                           px_per_mm=PPM)
    assert not fit.ok
    assert "merged" in fit.reason


def test_bad_arguments_give_clear_errors(shape_fitter):
    mask, _ = synthetic_sock()
    region = region_from_mask(mask)
    rgb = np.zeros(IMAGE_HW + (3,), np.uint8)
    with pytest.raises(ValueError, match="mode"):
        shape_fitter.fit(rgb, region, px_per_mm=PPM, mode="upside_down")
    with pytest.raises(ValueError, match="px_per_mm"):
        shape_fitter.fit(rgb, region, px_per_mm=0.0)
    with pytest.raises(ValueError, match="uint8"):
        shape_fitter.fit(rgb.astype(np.float32), region, px_per_mm=PPM)


def test_approach_angle_points_into_the_sock():
    m = np.zeros((200, 200), bool)
    m[50:150, 50:150] = True
    region = region_from_mask(m)
    pts = np.array([[100.0, 56.0], [144.0, 100.0]])            # near the top and right edges
    theta = approach_angles(m, pts, region.contour_px)
    assert np.isclose(theta[0], -np.pi / 2, atol=0.2)           # from the top edge: down the image
    assert np.isclose(abs(theta[1]), np.pi, atol=0.2)           # from the right edge: leftwards


def test_grid_bilinear_reads_match_hand_values():
    g = sf.Grid(np.array([[0.0, 1.0], [2.0, 3.0]]), (10.0, 20.0), 2.0)
    pts = np.array([[10.0, 20.0], [12.0, 22.0], [11.0, 21.0], [11.0, 20.0]])
    assert np.allclose(g.sample(pts), [0.0, 3.0, 1.5, 0.5])
    d = sf.Grid(np.zeros((2, 2)), (0.0, 0.0), 1.0, outside="distance")
    assert np.isclose(d.sample(np.array([[4.0, 1.0]]))[0], 3.0)


def test_contour_to_model_distance_hand_example():
    square = np.array([[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]])
    pts = np.array([[5.0, -3.0], [12.0, 12.0], [5.0, 5.0]])
    d = sf.points_to_polygon_distance(pts, square)
    assert np.allclose(d, [[3.0, np.hypot(2, 2), 5.0]])
    seg = sf.nearest_segments(pts, square, n_nearest=2)
    approx = sf.points_to_polygon_distance(pts, square, segments=seg)
    assert np.allclose(approx, d)

