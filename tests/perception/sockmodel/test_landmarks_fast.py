"""The fast paths of the sock model fit (issue 4): fused grid reads, fused distances, batched moves,
coarse distance grids, response grids, and the heel up / down features and classifier."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.perception.sockmodel import detect as det
from daemon.perception.sockmodel import fit as sf
from daemon.perception.sockmodel import geometry as geo
from daemon.perception.sockmodel.model import FitSettings


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 6), st.integers(1, 6), st.floats(0.5, 3.0), st.integers(0, 10_000))
def test_grid_stack_reads_equal_single_grid_reads(gh, gw, cell, seed):
    rng = np.random.default_rng(seed)
    origin = (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)))
    grids = {n: sf.Grid(rng.random((gh, gw)), origin, cell) for n in ("a", "b", "c")}
    stack = next(iter(sf.GridStack.from_grids(grids).values()))
    # points inside, on the border and beyond it (the edge repeats)
    span = np.array([gw, gh]) * cell
    reads = [(n, np.array(origin) + rng.uniform(-0.5, 1.5, (4, 3, 2)) * span) for n in ("b", "a")]
    for (name, pts), value in zip(reads, stack.sample(reads)):
        assert value.shape == (4, 3)
        assert np.allclose(value, grids[name].sample(pts), atol=1e-12)


def test_observation_reads_missing_and_unstacked_grids():
    g = sf.Grid(np.arange(6.0).reshape(2, 3), (0.0, 0.0), 1.0)
    other = sf.Grid(np.ones((4, 4)), (10.0, 10.0), 2.0)
    obs = sf.SockObservation(np.zeros((3, 2)), g, 1.0, responses={"x": g, "y": other})
    pts = np.array([[0.5, 0.5], [2.0, 1.0]])
    x, missing, y = obs.read_responses([("x", pts), ("nope", pts), ("y", pts)])
    assert np.allclose(x, [2.0, 5.0]) and missing is None and np.allclose(y, 1.0)


def test_fused_distances_and_nearest_edges_match_the_exact_ones():
    rng = np.random.default_rng(0)
    polys = rng.uniform(0, 50, (5, 12, 2))
    pts = rng.uniform(-10, 60, (20, 2))
    d, nearest = sf.polygon_distances(pts, polys, n_nearest=3)
    assert np.allclose(d, sf.points_to_polygon_distance(pts, polys))
    assert nearest.shape == (5, 20, 3)
    # restricted to its own nearest edges the distance is exact; to other edges, an upper bound
    assert np.allclose(sf.points_to_polygon_distance(pts, polys, segments=nearest), d)
    far = (nearest + 6) % 12
    assert np.all(sf.points_to_polygon_distance(pts, polys, segments=far) >= d - 1e-12)
    with pytest.raises(ValueError, match="n_nearest"):
        sf.polygon_distances(pts, polys, n_nearest=13)


def test_batched_moves_equal_the_moves_one_after_another():
    rng = np.random.default_rng(1)
    x = np.hstack([rng.uniform(0, 500, (7, 6)), rng.uniform(20, 60, (7, 2))])
    coords = sf.coordinates_for(sf.TUBE_LAYOUT, size_px=400.0, width_px=80.0,
                                free_points=(0, 1, 2), free_lengths=(7,), late_lengths=(6,))
    deltas = rng.normal(0, 1, (7, len(coords))) * np.array([c.step for c in coords])
    together = sf.apply_moves(x, coords, deltas, sf.TUBE_LAYOUT)
    one_by_one = x
    for i, c in enumerate(coords):
        one_by_one = sf.apply_move(one_by_one, c, deltas[:, i], sf.TUBE_LAYOUT)
    assert np.allclose(together, one_by_one)
    # pure pose moves keep the shape: pairwise point distances scale by exp(scale) only
    pose = [c for c in coords if c.kind != "param"]
    moved = sf.apply_moves(x, pose, np.tile([3.0, -2.0, 0.3, 0.1], (7, 1)), sf.TUBE_LAYOUT)
    span = np.linalg.norm(x[:, 0:2] - x[:, 4:6], axis=1)
    assert np.allclose(np.linalg.norm(moved[:, 0:2] - moved[:, 4:6], axis=1), span * np.exp(0.1))
    assert np.allclose(moved[:, 6:], x[:, 6:] * np.exp(0.1))


def test_descent_costs_are_the_exact_costs_of_its_parameters():
    square = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 60.0], [0.0, 60.0]])
    contour = sf.resample_closed(square, n_points=40)
    obs = sf.SockObservation(contour, sf.contour_distance_grid(square, margin_px=20.0), 1.0)
    w = sf.CostWeights(beta=1.0)
    bounds = geo.ModelBounds(width_mm=(20.0, 200.0), length_mm=(20.0, 400.0))
    x0 = np.array([[90.0, 35.0, 50.0, 30.0, 10.0, 28.0, 20.0, 50.0]])
    kinds = np.array([0.0])

    def cost_fn(p, k, segments=None):
        return sf.tube_cost(obs, p, k, weights=w, bounds=bounds, segments=segments).total

    def exact_fn(p, k):
        c = sf.tube_cost(obs, p, k, weights=w, bounds=bounds, n_nearest=3)
        return c.total, c.nearest

    coords = sf.coordinates_for(sf.TUBE_LAYOUT, size_px=100.0, width_px=50.0, free_points=(0, 1, 2),
                                free_lengths=(7,), late_lengths=(6,))
    res = sf.coordinate_descent(cost_fn, x0, kinds, coords, sf.TUBE_LAYOUT, exact_fn=exact_fn,
                                max_sweeps_per_phase=10)
    assert np.allclose(res.cost, cost_fn(res.params, kinds))
    assert res.cost[0] < cost_fn(x0, kinds)[0]
    assert res.phase_ends == sorted(res.phase_ends) and res.phase_ends[-1] == len(res.history)
    assert np.all(np.diff(np.array(res.history), axis=0) <= 0)


@pytest.mark.parametrize("cell_px", [1.0, 1.5, 2.0])
def test_coarse_distance_grid_is_within_a_cell_of_the_exact_distance(cell_px):
    square = np.array([[10.0, 10.0], [110.0, 10.0], [110.0, 70.0], [10.0, 70.0]])
    grid = sf.contour_distance_grid(square, margin_px=15.0, cell_px=cell_px)
    rng = np.random.default_rng(2)
    pts = rng.uniform(0, 120, (200, 2))
    exact = sf.points_to_polygon_distance(pts, square[None])[0]
    assert np.max(np.abs(grid.sample(pts) - exact)) <= 1.5 * cell_px
    with pytest.raises(ValueError, match="cell_px"):
        sf.contour_distance_grid(square, margin_px=1.0, cell_px=0.0)


def test_response_grids_take_the_nearest_centre_and_fade():
    centres = np.array([[20.0, 20.0], [80.0, 20.0]])
    grids = det.response_grids_at(centres, {"r": np.array([1.0, 0.5])}, bbox_px=(0, 0, 100, 40),
                                  cell_px=2.0, falloff_px=8.0, pad_px=16.0)
    g = grids["r"]
    assert np.allclose(g.sample(centres), [1.0, 0.5])
    assert np.isclose(g.sample(np.array([[24.0, 20.0]]))[0], np.exp(-0.5 * (4 / 8) ** 2))
    assert g.sample(np.array([[50.0, 60.0]]))[0] < 1e-3          # far from both patches
    with pytest.raises(ValueError, match="centres_px"):
        det.response_grids_at(np.zeros((0, 2)), {}, bbox_px=(0, 0, 1, 1), cell_px=1.0,
                              falloff_px=1.0, pad_px=1.0)


def _striped_tube(rng):
    """A 3 px/mm crop of a straight sock along x: a darker, finer 'heel' band in the middle."""
    h, w = 150, 600
    gray = (120 + 40 * rng.random((h, w))).astype(np.uint8)
    heel = slice(220, 300)
    gray[:, heel] = (gray[:, heel] * 0.8).astype(np.uint8)
    mask = np.zeros((h, w), bool)
    mask[20:130, 10:590] = True
    from daemon.perception.texture.lbp import local_binary_pattern

    hue = np.full((h, w), det.N_COLOUR_BINS - 1, np.uint8)
    sock_hue = np.eye(det.N_COLOUR_BINS)[-1]
    return det.SockCrop(local_binary_pattern(gray, method=det.LBP_METHOD), hue, gray, mask,
                        (0, 0), sock_hue, float(gray[mask].mean()))


def test_heel_side_features_see_a_darker_middle_and_are_rotation_invariant():
    crop = _striped_tube(np.random.default_rng(3))
    o, t = np.array([30.0, 75.0]), np.array([570.0, 75.0])
    f = det.heel_side_features(crop, o, t, px_per_mm=3.0)
    assert f.shape == (len(det.HEEL_SIDE_FEATURES),) and np.all(np.isfinite(f))
    darker = f[det.HEEL_SIDE_FEATURES.index("middle_darker")]
    assert darker > 0.1                                      # the band is 20 % darker
    plain = det.SockCrop(crop.codes, crop.hue, np.full_like(crop.gray, 140), crop.mask,
                         crop.origin_px, crop.sock_hue, 140.0)
    assert abs(det.heel_side_features(plain, o, t, px_per_mm=3.0)[2]) < 1e-9
    # a quarter turn of the image (and the landmarks) gives the same features
    turned = det.SockCrop(np.rot90(crop.codes).copy(), np.rot90(crop.hue).copy(),
                          np.rot90(crop.gray).copy(), np.rot90(crop.mask).copy(), (0, 0),
                          crop.sock_hue, crop.sock_gray)
    w = crop.mask.shape[1]

    def rot(p):                  # np.rot90: (x, y) -> (y, w - 1 - x)
        return np.array([p[1], w - 1 - p[0]])

    f_turned = det.heel_side_features(turned, rot(o), rot(t), px_per_mm=3.0)
    assert np.allclose(f, f_turned, atol=1e-9)
    with pytest.raises(ValueError, match="apart"):
        det.heel_side_features(crop, o, o, px_per_mm=3.0)


def test_heel_side_classifier_trains_saves_and_loads(tmp_path):
    from daemon.perception.classify.svm import SvmModel
    from daemon.training.sockmodel import train_heel_side

    rng = np.random.default_rng(4)
    n_f = len(det.HEEL_SIDE_FEATURES)
    parts = []
    for sock in range(12):
        for up in (True, False):
            x = rng.normal(0, 1, (4, n_f))
            x[:, 2] += 1.5 if up else -1.5           # heel up: a darker middle
            parts.append((x, {"heel_up": np.full(4, up)}, np.full(4, sock)))
    model, info = train_heel_side(parts, rng=np.random.default_rng(0))
    assert info["cv_accuracy"] > 0.85 and info["n_socks"] == 12
    x_up, x_down = np.zeros((1, n_f)), np.zeros((1, n_f))
    x_up[0, 2], x_down[0, 2] = 2.0, -2.0
    assert model.predict_proba(x_up)[0] > 0.8 > 0.2 > model.predict_proba(x_down)[0]
    # too few socks: no classifier (the fitter then falls back to the heel detector)
    none, why = train_heel_side(parts[:6], rng=np.random.default_rng(0))
    assert none is None and "skipped" in why
    # stored beside the detectors, loaded back, and refused with the wrong feature count
    svm = SvmModel(kernel="chi2", support_vectors=np.ones((2, 3)), dual_coef=np.array([1.0, -1.0]),
                   intercept=0.0, gamma=1.0, C=1.0, platt_a=1.0, platt_b=0.0)
    detectors = det.LandmarkDetectors({"heel.opening": svm}, heel_side=model)
    detectors.save(tmp_path)
    back = det.LandmarkDetectors.load(tmp_path)
    assert np.allclose(back.heel_side.predict_proba(x_up), model.predict_proba(x_up))
    with pytest.raises(ValueError, match="heel_side"):
        det.LandmarkDetectors({}, heel_side=svm)


def test_bunched_starts_put_the_opening_at_each_fraction_from_either_end():
    square = np.array([[0.0, 0.0], [300.0, 0.0], [300.0, 90.0], [0.0, 90.0]])
    frame = sf.principal_frame(square)
    x0 = sf.bunched_initialisations(frame, px_per_mm=1.0, opening_fractions=(0.25, 0.5))
    assert x0.shape == (4, 9)
    length = np.linalg.norm(x0[:, 2:4] - x0[:, 0:2], axis=1)
    assert np.allclose(x0[:, 8] / length, [0.25, 0.5, 0.25, 0.5])
    assert np.allclose(x0[0, 0:2], x0[2, 2:4])                 # end A of one is end B of the other
    assert geo.bunched_legal(x0, px_per_mm=1.0).all()


def test_early_prune_stops_only_the_starts_far_behind():
    # a bowl per start, minimum 0 at the origin of the point coordinates; start 2 is far off
    target = np.zeros(8)

    def cost_fn(p, k, segments=None):
        return 1e-4 * np.sum((p - target) ** 2, axis=1)

    x0 = np.array([[5.0] * 6 + [20.0, 40.0], [-8.0] * 6 + [20.0, 40.0],
                   [400.0] * 6 + [20.0, 40.0]])
    kinds = np.zeros(3)
    coords = sf.coordinates_for(sf.TUBE_LAYOUT, size_px=100.0, width_px=40.0,
                                free_points=(0, 1, 2), free_lengths=(7,), late_lengths=(6,))
    plain = sf.coordinate_descent(cost_fn, x0, kinds, coords, sf.TUBE_LAYOUT, max_sweeps_per_phase=8)
    pruned = sf.coordinate_descent(cost_fn, x0, kinds, coords, sf.TUBE_LAYOUT,
                                   max_sweeps_per_phase=8, early_prune=(2, 1.0))
    history = np.array(pruned.history)
    assert history[2, 2] > history[2, :2].min() + 1.0        # far behind after 2 sweeps ...
    assert np.all(history[3:, 2] == history[2, 2])           # ... so it stops there
    np.testing.assert_array_equal(pruned.params[:2], plain.params[:2])   # the others run on
    assert pruned.n_evaluations < plain.n_evaluations
    assert np.all(np.diff(history, axis=0) <= 0)


def test_tube_anchors_trace_the_same_outline_as_the_polygon():
    rng = np.random.default_rng(5)
    k = 40
    params = np.column_stack([rng.uniform(0, 600, (k, 6)), rng.uniform(10, 30, k),
                              rng.uniform(60, 100, k)])
    signs = rng.choice([-1.0, 0.0, 1.0], k)
    anchors, lms = geo.tube_anchors(params, heel_sign=signs, inset_px=6.0)
    poly, weights, lms2 = geo.tube_polygon(params, heel_sign=signs, inset_px=6.0)
    assert anchors.shape == (k, 18, 2)
    np.testing.assert_allclose(geo.outline_from_anchors(anchors), poly)
    points = rng.uniform(-50, 650, (64, 2))
    np.testing.assert_allclose(sf.points_to_polygon_distance(points, anchors),
                               sf.points_to_polygon_distance(points, poly), atol=1e-9)
    for name in lms:
        np.testing.assert_array_equal(lms[name], lms2[name])


def test_bunched_corners_trace_the_same_outline_as_the_polygon():
    rng = np.random.default_rng(6)
    k = 40
    half = rng.uniform(15, 40, (k, 2))
    params = np.column_stack([rng.uniform(0, 200, (k, 2)), rng.uniform(300, 600, (k, 2)),
                              0.6 * half, half, rng.uniform(80, 200, k)])
    poly, _, _ = geo.bunched_polygon(params)
    corners = poly[:, geo.BUNCHED_CORNERS]
    assert corners.shape == (k, 24, 2)
    points = rng.uniform(-50, 650, (64, 2))
    np.testing.assert_allclose(sf.points_to_polygon_distance(points, corners),
                               sf.points_to_polygon_distance(points, poly), atol=1e-9)


def _blob_image(h=300, w=400):
    import cv2

    mask = np.zeros((h, w), np.uint8)
    cv2.ellipse(mask, (230, 140), (110, 45), 25, 0, 360, 1, -1)
    cv2.circle(mask, (150, 120), 30, 1, -1)
    rgb = np.random.default_rng(3).integers(0, 256, (h, w, 3), dtype=np.uint8)
    return rgb, mask.astype(bool)


def test_crop_and_interior_centres_from_the_region_box_equal_the_full_image_ones():
    from daemon.perception.checks import mask_box
    from daemon.perception.segment.core import region_from_mask

    rgb, mask = _blob_image()
    region = region_from_mask(mask)
    assert mask_box(mask, within_px=region.bbox_px) == mask_box(mask)
    full = det.sock_crop(rgb, mask, pad_px=1)
    boxed = det.sock_crop(rgb, mask, pad_px=1, within_px=region.bbox_px)
    assert full.origin_px == boxed.origin_px
    for a, b in ((full.codes, boxed.codes), (full.mask, boxed.mask), (full.hue, boxed.hue)):
        np.testing.assert_array_equal(a, b)
    on_full = det.interior_centres(mask, px_per_mm=2.0)
    on_crop = det.interior_centres(boxed.mask, px_per_mm=2.0, origin_px=boxed.origin_px)
    assert len(on_full) > 10
    np.testing.assert_array_equal(on_full, on_crop)


def test_default_min_improvement_follows_a_slow_real_slope():
    # the cost falls 2e-3 per first step of the x translation (5 px; every point moves), real
    # gains a threshold of 3e-3 would read as none, halving the step until the descent stalls
    # (a side sock's right way round stalled so and lost to the end-for-end flip)
    target_x = 60.0
    slope = 2e-3 / 5.0                                          # cost per px of mean x

    def cost_fn(p, k, segments=None):
        return slope * np.abs(p[:, [0, 2, 4]].mean(axis=1) - target_x)

    x0 = np.array([[0.0, 0.0, 20.0, 0.0, 40.0, 0.0, 10.0, 30.0]])
    x0[0, [0, 2, 4]] -= x0[0, [0, 2, 4]].mean()                # mean x 0: 60 px off the target
    coords = sf.coordinates_for(sf.TUBE_LAYOUT, size_px=100.0, width_px=30.0,
                                free_points=(0, 1, 2), free_lengths=(7,), late_lengths=(6,))
    kinds = np.zeros(1)

    def final_offset(min_improvement):
        res = sf.coordinate_descent(cost_fn, x0, kinds, coords, sf.TUBE_LAYOUT,
                                    max_sweeps_per_phase=(12, 12, 6),
                                    min_improvement=min_improvement)
        assert np.all(np.diff(np.array(res.history), axis=0) <= 0)
        return abs(res.params[0, [0, 2, 4]].mean() - target_x)

    assert final_offset(3e-3) == pytest.approx(60.0)             # stalls at the start
    assert final_offset(FitSettings().min_improvement) < 5.0       # follows the slope


def test_stretched_proposals_go_down_a_long_slope_in_fewer_sweeps():
    # a bowl far from the start along one coordinate: each sweep may take one step (or two)
    layout = sf.ModelLayout(((0, 1),), ())
    coords = [sf.Coordinate("param", 0, 0, 1.0, 0.01), sf.Coordinate("param", 1, 0, 1.0, 0.01)]
    target = np.array([12.0, -3.0])

    def cost_fn(p, k, segments=None):
        return np.sum((p - target) ** 2, axis=1)

    x0 = np.zeros((2, 2))
    plain = sf.coordinate_descent(cost_fn, x0, np.zeros(2), coords, layout, n_phases=1,
                                  max_sweeps_per_phase=8)
    fast = sf.coordinate_descent(cost_fn, x0, np.zeros(2), coords, layout, n_phases=1,
                                 max_sweeps_per_phase=8, stretch=(1.0, 2.0))
    assert np.all(fast.cost < plain.cost)
    assert np.allclose(fast.cost, cost_fn(fast.params, None))
    assert np.all(np.diff(np.array(fast.history), axis=0) <= 0)
    with pytest.raises(ValueError, match="stretch"):
        sf.coordinate_descent(cost_fn, x0, np.zeros(2), coords, layout, stretch=(0.0,))
