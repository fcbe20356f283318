"""Outcome rules from ground truth: grasps off the opening fail, wrong mates are flagged,
laid-down socks never overlap; the outline triangulation covers the polygon exactly."""

import math

import numpy as np
import pytest

from sim.cell.mesh import polygon_area, triangulate_polygon
from sim.cell.rules import Rules, SockLook, SockState, Table, frame_to_table, make_layout, pose_aligning


class Spec:
    def __init__(self, pair_id):
        self.pair_id = pair_id


def rect_looks(spec, mode, inside_out):
    """A 250 x 90 mm flat sock (bunched: 150 x 100 mm) with the opening at x = 6 mm."""
    length = 150.0 if mode == "bunched" else 250.0
    half = 50.0 if mode == "bunched" else 45.0
    outline = np.array([[0, -half], [length, -half], [length, half], [0, half]], dtype=np.float64)
    return SockLook(outline_mm=outline, landmarks_mm={
        "opening": np.array([6.0, 0.0]), "heel": np.array([length * 0.6, 0.0]),
        "toe": np.array([length - 6.0, 0.0])})


def table_of(states, poses):
    """``states``: (pair_id, mode, inside_out) per sock; ``poses``: (xy, yaw)."""
    socks = [SockState(index=i, spec=Spec(pid), pair_id=pid, mode=mode, inside_out=inv,
                       xy_m=np.asarray(xy, dtype=np.float64), yaw_rad=yaw)
             for i, ((pid, mode, inv), (xy, yaw)) in enumerate(zip(states, poses))]
    return Table(socks, looks=rect_looks, view_x_m=(-0.6, 0.6), view_y_m=(-0.45, 0.45),
                 rules=Rules(), rng=np.random.default_rng(0))


def test_frame_to_table_flips_image_y_and_rotates():
    p = frame_to_table([[100.0, 20.0]], (0.1, 0.2), math.pi / 2)
    # (0.1, -0.02) rotated by 90 degrees: (0.02, 0.1), then shifted
    np.testing.assert_allclose(p[0], (0.12, 0.3), atol=1e-12)


def test_flip_succeeds_only_at_the_opening():
    t = table_of([(0, "sideways", True)], [((0.0, 0.0), 0.0)])
    opening = t.landmark_m(t.socks[0], "opening")
    toe = t.landmark_m(t.socks[0], "toe")
    lay = {"lay_start": opening, "lay_end": toe}
    # 5 cm into the sock (also 3 cm along the rim), 5 cm beyond the rim, 5 cm past the rim's end
    for offset in ((0.05, 0.0), (0.05, 0.03), (-0.05, 0.0), (0.0, 0.039 + 0.05)):
        out = t.apply("flip", {"grasp": opening + np.array(offset), **lay})
        assert not out.success, offset
        assert t.socks[0].inside_out  # left as it was
    # the rim is the whole opening edge: 36 mm from its middle but on it is a grasp of the rim
    assert t.opening_error_m(t.socks[0], opening + np.array([0.005, 0.036])) == pytest.approx(0.005)
    out = t.apply("flip", {"grasp": opening + np.array([0.01, 0.01]), **lay})
    assert out.success and not out.wrong
    assert not t.socks[0].inside_out
    np.testing.assert_allclose(t.landmark_m(t.socks[0], "opening"), opening, atol=1e-9)


def test_flipping_a_rightside_out_sock_is_a_wrong_flip():
    t = table_of([(0, "heel_up", False)], [((0.0, 0.0), 0.3)])
    s = t.socks[0]
    o, toe = t.landmark_m(s, "opening"), t.landmark_m(s, "toe")
    out = t.apply("flip", {"grasp": o, "lay_start": o, "lay_end": toe})
    assert out.success and out.wrong and s.inside_out


def test_grasp_on_empty_table_touches_nothing():
    t = table_of([(0, "sideways", True)], [((0.0, 0.0), 0.0)])
    out = t.apply("flip", {"grasp": (0.5, 0.4), "lay_start": (0, 0), "lay_end": (0.2, 0)})
    assert not out.success and out.socks == ()


def test_flatten_at_the_opening_lays_the_sock_flat_along_the_pull():
    t = table_of([(0, "bunched", False)], [((0.0, 0.0), 0.0)])
    s = t.socks[0]
    o = t.landmark_m(s, "opening")
    release = o + np.array([-0.12, 0.0])
    out = t.apply("flatten", {"grasp": o, "release": release})
    assert out.success and s.flat
    np.testing.assert_allclose(t.landmark_m(s, "opening"), release, atol=1e-6)
    toe = t.landmark_m(s, "toe")
    assert toe[0] > release[0] + 0.2  # the sock stretches back towards where it was grasped


def test_flattening_a_flat_sock_is_wrong_and_draws_it_out_sideways_as_a_smooth_does():
    t = table_of([(0, "heel_up", False)], [((0.0, 0.0), 0.0)])
    s = t.socks[0]
    o = t.landmark_m(s, "opening")
    out = t.apply("flatten", {"grasp": o, "release": o + np.array([-0.12, 0.0])})
    assert out.success and out.wrong
    assert s.mode == "sideways" and not s.inside_out
    slipped = table_of([(0, "heel_up", False)], [((0.0, 0.0), 0.0)])
    s = slipped.socks[0]
    toe = slipped.landmark_m(s, "toe")
    out = slipped.apply("flatten", {"grasp": toe, "release": toe + np.array([0.12, 0.0])})
    assert not out.success and out.wrong and s.mode == "heel_up"


def test_flatten_off_the_opening_leaves_it_bunched_elsewhere():
    t = table_of([(0, "bunched", False)], [((0.0, 0.0), 0.0)])
    s = t.socks[0]
    o = t.landmark_m(s, "opening")
    out = t.apply("flatten", {"grasp": o + np.array([0.06, 0.0]), "release": o + np.array([-0.1, 0])})
    assert not out.success and s.mode == "bunched"
    assert s.xy_m[0] < 0.0  # dragged half way


def _pair_points(t, a, b):
    sa, sb = t.socks[a], t.socks[b]
    return {"grasp": t.landmark_m(sa, "opening"), "place_on_mate": t.landmark_m(sb, "opening"),
            "grasp_pair": t.landmark_m(sb, "opening")}


def test_pairing_true_mates_bins_them_and_completes():
    t = table_of([(0, "sideways", False), (0, "heel_up", False), (None, "sideways", False)],
                 [((-0.3, 0.2), 0.0), ((0.2, -0.2), 1.0), ((0.0, 0.3), 0.0)])
    out = t.apply("pair", _pair_points(t, 0, 1))
    assert out.success and not out.wrong
    assert t.status()["complete"], t.status()


def test_pairing_non_mates_is_a_wrong_pair_and_incomplete():
    t = table_of([(0, "sideways", False), (0, "heel_up", False), (1, "sideways", False),
                  (1, "sideways", False)],
                 [((-0.3, 0.2), 0.0), ((0.2, -0.2), 1.0), ((0.0, 0.3), 0.0), ((-0.3, -0.3), 0.0)])
    out = t.apply("pair", _pair_points(t, 0, 2))
    assert out.success and out.wrong
    st = t.status()
    assert not st["complete"]
    assert any("non-mate" in p for p in st["problems"])


def test_a_sock_laid_onto_its_mate_lands_on_the_mate_not_on_a_neighbour_at_the_margin():
    # sock 2 lies 2 mm beyond the mate's opening edge and was laid down later (on top when
    # socks overlap): the mate's opening landmark is within the touch margin of it, but on the mate
    t = table_of([(0, "sideways", False), (0, "sideways", False), (None, "sideways", False)],
                 [((-0.3, 0.2), 0.0), ((0.2, -0.2), 0.0), ((-0.052, -0.2), 0.0)])
    t.socks[2].version = 5
    out = t.apply("pair", _pair_points(t, 0, 1))
    assert out.success and not out.wrong, out
    assert t.status()["complete"], t.status()


def test_pairing_with_a_missed_grasp_changes_nothing():
    t = table_of([(0, "sideways", False), (0, "heel_up", False)], [((-0.3, 0.2), 0.0), ((0.2, -0.2), 1.0)])
    pts = _pair_points(t, 0, 1)
    pts["grasp"] = pts["grasp"] + np.array([0.05, 0.0])
    out = t.apply("pair", pts)
    assert not out.success
    assert all(s.place == "table" for s in t.socks)


def test_laid_socks_slide_to_free_space():
    t = table_of([(0, "sideways", True), (0, "sideways", False)], [((0.0, 0.0), 0.0), ((0.3, 0.0), 0.0)])
    s0, s1 = t.socks
    o = t.landmark_m(s0, "opening")
    # lay sock 0 right on top of sock 1: it must end elsewhere, not overlapping
    target_o, target_toe = t.landmark_m(s1, "opening"), t.landmark_m(s1, "toe")
    assert t.apply("flip", {"grasp": o, "lay_start": target_o, "lay_end": target_toe}).success
    assert t.fits(t.outline_m(s0), t.occupancy(exclude=(0,)))


def test_layout_scatters_without_overlap_and_inside_the_view():
    specs = [Spec(i // 2) for i in range(9)]
    t = make_layout(specs, modes=["sideways"] * 9, inside_out=[False] * 9, looks=rect_looks,
                    view_x_m=(-0.6, 0.6), view_y_m=(-0.45, 0.45), rng=np.random.default_rng(1))
    for s in t.socks:
        assert t.fits(t.outline_m(s), t.occupancy(exclude=(s.index,)))


def test_pose_aligning_puts_opening_and_toe_on_the_line():
    look = rect_looks(None, "sideways", False)
    xy, yaw = pose_aligning(look, (0.1, 0.1), (0.1, 0.5))
    o, toe = frame_to_table(np.stack([look.landmarks_mm["opening"], look.landmarks_mm["toe"]]), xy, yaw)
    np.testing.assert_allclose(o, (0.1, 0.1), atol=1e-12)
    assert abs(toe[0] - 0.1) < 1e-9 and toe[1] > 0.1


def test_rules_refuse_negative_tolerances():
    with pytest.raises(ValueError, match="opening_tolerance_m"):
        Rules(opening_tolerance_m=-1.0)


@pytest.mark.parametrize("n", [3, 4, 17, 120])
def test_triangulation_covers_the_polygon(n):
    rng = np.random.default_rng(n)
    t = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = rng.uniform(0.5, 1.0, n)
    poly = np.column_stack([r * np.cos(t), r * np.sin(t)])
    tris = triangulate_polygon(poly)
    assert len(tris) == n - 2
    assert sum(polygon_area(poly[tri]) for tri in tris) == pytest.approx(polygon_area(poly), rel=1e-9)
    # counter-clockwise triangles (positive area in a y-up frame), either input winding
    tris_cw = triangulate_polygon(poly[::-1])
    for tri in tris_cw:
        a, b, c = poly[::-1][tri]
        assert (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) > 0


def test_triangulation_refuses_bad_input():
    with pytest.raises(ValueError, match="at least 3"):
        triangulate_polygon(np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        triangulate_polygon(np.zeros((5, 3)))


def test_triangulation_skips_collinear_vertices():
    square = np.array([[0, 0], [1, 0], [2, 0], [2, 1], [0, 1]], dtype=np.float64)
    tris = triangulate_polygon(square)
    assert 1 not in tris  # the vertex on the bottom edge adds no triangle
    assert sum(polygon_area(square[t]) for t in tris) == pytest.approx(2.0)


def test_a_grasp_takes_the_sock_under_the_fingers_before_a_neighbour_at_the_margin():
    # sock 1 lies 2 mm beyond sock 0's opening edge; a grasp at sock 0's opening landmark (6 mm
    # inside its edge) is within the touch margin of sock 1 but on sock 0
    t = table_of([(0, "sideways", True), (1, "sideways", False)],
                 [((0.0, 0.0), 0.0), ((-0.252, 0.0), 0.0)])
    s0 = t.socks[0]
    assert t.touched(t.landmark_m(s0, "opening")) is s0


def test_relay_turns_the_sock_about_the_grasp_point_and_keeps_its_state():
    t = table_of([(0, "sideways", True)], [((0.0, 0.0), 0.0)])
    s = t.socks[0]
    opening, toe = t.landmark_m(s, "opening"), t.landmark_m(s, "toe")
    grasp = (opening + toe) / 2
    out = t.apply("relay", {"grasp": grasp, "release": grasp}, turn_rad=math.pi)
    assert out.success and not out.wrong and out.socks == (0,)
    assert s.inside_out and s.mode == "sideways"
    # half round about the grasp point: opening and toe change places
    np.testing.assert_allclose(t.landmark_m(s, "opening"), toe, atol=1e-9)
    np.testing.assert_allclose(t.landmark_m(s, "toe"), opening, atol=1e-9)
    assert not t.apply("relay", {"grasp": np.array([0.5, 0.4]), "release": grasp}).success


def test_deepest_point_of_an_l_shape_lies_in_its_wider_arm():
    from sim.cell.mesh import deepest_point

    np.testing.assert_allclose(deepest_point([[0, 0], [10, 0], [10, 4], [0, 4]], cell=0.1), (5, 2), atol=0.15)
    # an L: a 10 x 2 bar and a 4 x 8 foot; the centroid-free answer sits in the foot
    ell = [[0, 0], [10, 0], [10, 8], [6, 8], [6, 2], [0, 2]]
    x, y = deepest_point(ell, cell=0.05)
    assert 6.0 < x < 10.0 and 2.0 < y < 8.0
    with pytest.raises(ValueError, match="at least 3"):
        deepest_point([[0, 0], [1, 1]], cell=0.1)


def test_opening_rim_spans_the_cut_through_the_opening_landmark():
    from sim.cell.rules import opening_rim_mm

    outline = np.array([[0, -45], [250, -45], [250, 45], [0, 45]], dtype=np.float64)
    np.testing.assert_allclose(opening_rim_mm(outline, (6.0, 0.0)), [[6, -39], [6, 39]])
    # a bunched tube seen from x = 90 with its rim (and landmark) at x = 174: the cut there
    tube = np.array([[90, -40], [260, -40], [260, 40], [90, 40]], dtype=np.float64)
    np.testing.assert_allclose(opening_rim_mm(tube, (174.0, 0.0)), [[174, -34], [174, 34]])
    # a cut narrower than the insets leaves the landmark itself
    sliver = np.array([[0, -4], [50, -4], [50, 4], [0, 4]], dtype=np.float64)
    np.testing.assert_allclose(opening_rim_mm(sliver, (6.0, 1.0)), [[6, 1], [6, 1]])


def test_a_crowded_table_is_scattered_again_rather_than_overlapping():
    from sim.cell import rules as rules_mod

    n = 8
    calls = []
    real = rules_mod._scatter

    def counting(*args, **kw):
        calls.append(kw["last_attempt"])
        return real(*args, **kw)

    rules_mod._scatter, saved = counting, rules_mod._scatter
    try:
        t = make_layout([Spec(i // 2) for i in range(n)], modes=["sideways"] * n, inside_out=[False] * n,
                        looks=rect_looks, view_x_m=(-0.4, 0.4), view_y_m=(-0.3, 0.3),
                        rng=np.random.default_rng(5))
    finally:
        rules_mod._scatter = saved
    assert len(calls) > 1  # the first scatter got stuck and was drawn again
    for s in t.socks:
        others = t.occupancy(exclude=(s.index,))
        assert t.fits(t.outline_m(s), others), s.index


def test_smooth_lays_a_flat_sock_sideways_only_when_grasped_at_the_opening():
    t = table_of([(0, "heel_up", False)], [((0.0, 0.0), 0.0)])
    s = t.socks[0]
    opening = t.landmark_m(s, "opening")
    release = opening + np.array([-0.06, 0.0])
    assert not t.apply("smooth", {"grasp": opening + np.array([0.06, 0.0]), "release": release}).success
    assert s.mode == "heel_up"
    out = t.apply("smooth", {"grasp": opening, "release": release})
    assert out.success and not out.wrong and s.mode == "sideways" and not s.inside_out
    np.testing.assert_allclose(t.landmark_m(s, "opening"), release, atol=1e-9)
