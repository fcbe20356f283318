"""Plans from known perception are valid and reach the right points; bad ones are refused by code."""

import dataclasses
import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from primitives import DEFAULT_WORKSPACE, Plan, PlanError, Waypoint, plan_flatten, plan_flip, plan_pair, validate_plan

SCHEMA = json.loads((Path(__file__).parents[2] / "schemas" / "plan.schema.json").read_text())


def _lm(x, y, theta=0.0):
    return {"px": [0.0, 0.0], "theta_rad": theta, "confidence": 0.9, "table_m": [x, y, 0.0]}


def make_sock(sid, *, opening=(0.10, 0.05), theta=0.0, toe=(0.32, 0.05), mode="sideways",
              inside_out=False):
    return {"id": sid, "mode": mode, "inside_out": inside_out, "inside_out_p": 0.5, "bunched_p": 0.1,
            "contour_px": [], "bbox_px": [0, 0, 1, 1], "size_mm": None,
            "landmarks": {"opening": _lm(*opening, theta), "heel": None,
                          "toe": None if toe is None else _lm(*toe)}}


def _by_label(plan, label):
    return plan.find(label)


def test_flip_grasps_the_rim_uses_the_dowel_and_lays_the_sock_back():
    sock = make_sock(7, opening=(-0.20, 0.10), theta=0.0, toe=(0.02, 0.10), inside_out=True)
    plan = plan_flip(sock)
    jsonschema.validate(plan.to_json(), SCHEMA)
    grasp = _by_label(plan, "grasp")
    assert grasp.gripper == "closed" and grasp.arm == "left"  # opening on the robot's left
    np.testing.assert_allclose(grasp.xyz_m, (-0.20, 0.10, DEFAULT_WORKSPACE.grasp_z_m))
    pre = _by_label(plan, "pre_grasp")
    assert pre.xyz_m[0] < grasp.xyz_m[0]  # approaches from outside the sock (theta points in)
    dowel = np.asarray(DEFAULT_WORKSPACE.dowel_top_xyz_m)
    on = _by_label(plan, "on_dowel")
    np.testing.assert_allclose(on.xyz_m[:2], dowel[:2])
    assert on.xyz_m[2] < dowel[2]  # the rim is pulled down over the dowel
    pull = _by_label(plan, "grasp_on_dowel")
    assert pull.arm == "right" and pull.gripper == "closed"
    np.testing.assert_allclose(_by_label(plan, "lay_start").xyz_m[:2], (-0.20, 0.10))
    np.testing.assert_allclose(_by_label(plan, "lay_end").xyz_m[:2], (0.02, 0.10))
    assert plan.waypoints[-1].gripper == "open"
    assert plan.sock_ids == (7,)
    assert {p["code"] for p in plan.preconditions} >= {"INSIDE_OUT", "FLAT"}


def test_flip_plan_moves_with_the_sock():
    a = plan_flip(make_sock(1, opening=(0.05, 0.0), toe=(0.25, 0.0), inside_out=True))
    b = plan_flip(make_sock(1, opening=(0.15, -0.1), toe=(0.35, -0.1), inside_out=True))
    for label in ("grasp", "lay_start", "lay_end"):
        np.testing.assert_allclose(np.subtract(b.find(label).xyz_m, a.find(label).xyz_m),
                                   (0.10, -0.10, 0.0), atol=1e-12)


def test_flatten_draws_the_opening_out_away_from_the_bunch():
    theta = math.pi / 2  # approach points +y into the sock, so the pull goes -y
    sock = make_sock(3, opening=(0.0, 0.05), theta=theta, toe=None, mode="bunched")
    plan = plan_flatten(sock)
    jsonschema.validate(plan.to_json(), SCHEMA)
    np.testing.assert_allclose(plan.find("grasp").xyz_m[:2], (0.0, 0.05))
    release = np.asarray(plan.find("release").xyz_m[:2])
    pull = 0.5 * DEFAULT_WORKSPACE.sock_length_m
    np.testing.assert_allclose(release, (0.0, 0.05 - pull), atol=1e-9)


def test_flatten_near_the_edge_turns_to_stay_in_the_lay_area():
    ws = DEFAULT_WORKSPACE
    sock = make_sock(3, opening=(0.0, ws.lay_area_y_m[0] + 0.02), theta=math.pi / 2, toe=None,
                     mode="bunched")
    plan = plan_flatten(sock)
    release = plan.find("release").xyz_m[:2]
    assert ws.in_lay_area(release)
    assert release[1] > ws.lay_area_y_m[0]


def test_flatten_in_a_corner_keeps_the_release_in_the_lay_area():
    # on the loop benchmark (seed 13) a bunch at (-0.503, -0.368) had no pull direction in
    # 30-degree steps that kept the whole drawn-out sock in the lay area: it was never flattened
    ws = DEFAULT_WORKSPACE
    for opening in ((-0.503, -0.368), (ws.lay_area_x_m[0] + 0.01, ws.lay_area_y_m[1] - 0.01)):
        for theta in np.linspace(-math.pi, math.pi, 13):
            sock = make_sock(3, opening=opening, theta=float(theta), toe=None, mode="bunched")
            release = plan_flatten(sock).find("release").xyz_m[:2]
            assert ws.in_lay_area(release), (opening, theta, release)


def test_flatten_from_outside_the_lay_area_has_no_room():
    ws = DEFAULT_WORKSPACE
    sock = make_sock(3, opening=(ws.lay_area_x_m[1] + 0.2, 0.0), theta=0.0, toe=None, mode="bunched")
    with pytest.raises(PlanError) as err:
        plan_flatten(sock)
    assert err.value.code in ("E_NO_ROOM", "E_UNREACHABLE")


def test_pair_lays_a_on_b_ankles_aligned_and_bins_the_pair():
    a = make_sock("a", opening=(-0.30, 0.20), toe=(-0.30, 0.0), theta=-math.pi / 2)
    b = make_sock("b", opening=(0.20, -0.10), toe=(0.40, -0.10), theta=0.0)
    plan = plan_pair(a, b)
    jsonschema.validate(plan.to_json(), SCHEMA)
    assert plan.sock_ids == ("a", "b")
    np.testing.assert_allclose(plan.find("grasp").xyz_m[:2], (-0.30, 0.20))
    np.testing.assert_allclose(plan.find("place_on_mate").xyz_m[:2], (0.20, -0.10))
    np.testing.assert_allclose(plan.find("lay_end").xyz_m[:2], (0.40, -0.10))
    np.testing.assert_allclose(plan.find("grasp_pair").xyz_m[:2], (0.20, -0.10))
    np.testing.assert_allclose(plan.find("drop_in_bin").xyz_m[:2],
                               DEFAULT_WORKSPACE.paired_bin_xyz_m[:2])


def test_plan_json_round_trip():
    plan = plan_flip(make_sock(2, inside_out=True))
    back = Plan.from_json(json.loads(json.dumps(plan.to_json())))
    assert back == plan


@pytest.mark.parametrize("make, code", [
    (lambda: plan_flip({**make_sock(1, inside_out=True), "landmarks": {"opening": None}}),
     "E_NO_LANDMARK"),
    (lambda: plan_flip({**make_sock(1, inside_out=True), "landmarks": {
        "opening": {"px": [1, 2], "theta_rad": 0.0, "confidence": 1.0, "table_m": None}}}),
     "E_NO_LANDMARK"),
    (lambda: plan_flip(make_sock(1, mode="bunched", inside_out=True)), "E_PRECONDITION"),
    (lambda: plan_flip(make_sock(1, inside_out=False)), "E_PRECONDITION"),
    (lambda: plan_flip(make_sock(1, inside_out=None)), "E_PRECONDITION"),
    (lambda: plan_flatten(make_sock(1, mode="sideways")), "E_PRECONDITION"),
    (lambda: plan_pair(make_sock(1), make_sock(1)), "E_SAME_SOCK"),
    (lambda: plan_pair(make_sock(1), make_sock(2, inside_out=True)), "E_PRECONDITION"),
    (lambda: plan_pair(make_sock(1, mode="bunched"), make_sock(2)), "E_PRECONDITION"),
    (lambda: plan_flip(make_sock(1, opening=(2.0, 0.0), toe=(2.2, 0.0), inside_out=True)),
     "E_UNREACHABLE"),
])
def test_unusable_socks_are_refused_with_a_code(make, code):
    with pytest.raises(PlanError) as err:
        make()
    assert err.value.code == code


def _edit(plan, i, **changes):
    wps = list(plan.waypoints)
    wps[i] = dataclasses.replace(wps[i], **changes)
    return dataclasses.replace(plan, waypoints=tuple(wps))


@pytest.fixture
def good_plan():
    return plan_flip(make_sock(1, inside_out=True))


def test_validate_refuses_a_waypoint_below_the_table(good_plan):
    x, y, _ = good_plan.waypoints[1].xyz_m
    with pytest.raises(PlanError, match="below the table") as err:
        validate_plan(_edit(good_plan, 1, xyz_m=(x, y, -0.01)))
    assert err.value.code == "E_BELOW_TABLE"


@pytest.mark.parametrize("index, changes, code", [
    (0, {"gripper": "closed"}, "E_GRIPPER_SEQUENCE"),     # starts closed
    (2, {"xyz_m": (0.3, 0.3, 0.05)}, "E_GRIPPER_MOVING"),  # closes while moving
    (-1, {"gripper": "closed"}, "E_GRIPPER_MOVING"),       # ends closed (the last one moves)
    (3, {"arm": "middle"}, "E_UNKNOWN_ARM"),
    (3, {"yaw_rad": float("nan")}, "E_BAD_VALUE"),
    (3, {"gripper": "ajar"}, "E_BAD_VALUE"),
    (3, {"xyz_m": (0.0, 0.0, 2.0)}, "E_UNREACHABLE"),
])
def test_validate_refuses_bad_sequences(good_plan, index, changes, code):
    with pytest.raises(PlanError) as err:
        validate_plan(_edit(good_plan, index, **changes))
    assert err.value.code == code


def test_validate_refuses_a_plan_that_ends_closed_or_never_grasps():
    wp = lambda g, label: Waypoint("left", (0.0, 0.0, 0.01), 0.0, g, label)
    with pytest.raises(PlanError) as err:
        validate_plan(Plan("flip", (1,), (wp("open", "a"), wp("closed", "b"))))
    assert err.value.code == "E_GRIPPER_SEQUENCE"
    with pytest.raises(PlanError) as err:
        validate_plan(Plan("flip", (1,), (wp("open", "a"), wp("open", "b"))))
    assert err.value.code == "E_GRIPPER_SEQUENCE"
    with pytest.raises(PlanError) as err:
        validate_plan(Plan("flip", (1,), ()))
    assert err.value.code == "E_EMPTY"


def test_from_json_refuses_malformed_plans():
    with pytest.raises(PlanError) as err:
        Plan.from_json({"primitive": "flip", "sock_ids": [1], "waypoints": [{"arm": "left"}]})
    assert err.value.code == "E_BAD_VALUE"
    with pytest.raises(PlanError):
        Plan.from_json([1, 2])


def test_relay_picks_the_sock_up_turns_it_and_lays_it_back_at_the_point():
    from primitives import plan_relay

    plan = plan_relay(make_sock("r"), grasp_xy_m=(0.25, -0.1), turn_rad=math.pi)
    assert plan.primitive == "relay" and plan.sock_ids == ("r",)
    grasp, release = plan.find("grasp"), plan.find("release")
    assert grasp.gripper == "closed" and release.gripper == "open" and grasp.arm == "right"
    np.testing.assert_allclose(grasp.xyz_m[:2], (0.25, -0.1))
    np.testing.assert_allclose(release.xyz_m[:2], (0.25, -0.1))
    assert abs(abs(release.yaw_rad - grasp.yaw_rad) - math.pi) < 1e-9
    assert min(w.xyz_m[2] for w in plan.waypoints) >= 0.0
    with pytest.raises(PlanError, match="E_UNREACHABLE"):
        plan_relay(make_sock("r"), grasp_xy_m=(2.0, 0.0))
    with pytest.raises(PlanError, match="E_BAD_VALUE"):
        plan_relay(make_sock("r"), grasp_xy_m=(float("nan"), 0.0))


def test_smooth_draws_a_flat_sock_out_by_its_opening():
    from primitives import plan_smooth

    plan = plan_smooth(make_sock("m", opening=(0.1, 0.05), toe=(0.32, 0.05), mode="heel_up"))
    grasp, release = plan.find("grasp"), plan.find("release")
    np.testing.assert_allclose(grasp.xyz_m[:2], (0.1, 0.05))
    assert 0.05 < np.linalg.norm(np.subtract(release.xyz_m[:2], grasp.xyz_m[:2])) < 0.07
    with pytest.raises(PlanError, match="E_PRECONDITION"):
        plan_smooth(make_sock("b", mode="bunched"))
