"""The executive's loop over Zenoh against the ground-truth responder (``sim.oracle``).

The responder stands in for the daemon's wire behaviour only (perception messages, plan and pair
replies). With perfect perception every scenario must complete, so the test checks that the
executive, the planner and the outcome rules agree; the frames it receives must decode with
``schemas.rosmsg`` and carry the intrinsics the simulator renders with.
"""

from __future__ import annotations

import socket

import numpy as np
import pytest
import zenoh

from schemas import net
from sim.cell.bullet import BulletScene
from sim.cell.looks import world_looks
from sim.executive.link import DaemonLink
from sim.executive.loop import Executive
from sim.executive.policy import swapped_ends
from sim.oracle import OracleResponder
from sim.scenario import build_table, load_scenario

pytestmark = pytest.mark.network


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def small_scenario(**kw):
    # 1 px/mm keeps the test's frames cheap (1280 x 960 renders in about a second here)
    base = dict(pairs=2, strays=1, width_px=1280, height_px=960, focal_px=1000.0, height_m=1.0,
                rate_hz=4.0, perception_timeout_s=30.0, request_timeout_s=10.0, max_actions=20)
    base.update(kw)
    return load_scenario(None, **base)


@pytest.fixture
def sessions():
    port = free_port()
    a = zenoh.open(net.zenoh_config(listen=[f"tcp/127.0.0.1:{port}"]))
    b = zenoh.open(net.zenoh_config(connect=[f"tcp/127.0.0.1:{port}"]))
    try:
        yield a, b
    finally:
        b.close()
        a.close()


def run_loop(sessions, scenario, **oracle_kw):
    responder_session, sim_session = sessions
    cam = scenario.camera_spec()
    table = build_table(scenario, looks=world_looks(px_per_mm=cam.px_per_mm))
    oracle = OracleResponder(responder_session, table, **oracle_kw)
    try:
        with BulletScene(camera=cam, seed=scenario.seed) as scene:
            exe = Executive(DaemonLink(sim_session), scene=scene, table=table, rate_hz=scenario.rate_hz,
                            max_actions=scenario.max_actions,
                            perception_timeout_s=scenario.perception_timeout_s,
                            request_timeout_s=scenario.request_timeout_s)
            report = exe.run()
    finally:
        oracle.close()
    return report, oracle, cam


def test_loop_with_perfect_perception_completes_and_frames_match_intrinsics(sessions):
    scenario = small_scenario(seed=3, inside_out_share=0.4, bunched_share=0.4)
    report, oracle, cam = run_loop(sessions, scenario)
    data = report.to_json()
    assert report.complete, data
    assert data["wrong_flips"] == data["wrong_pairs"] == data["wrong_flattens"] == 0
    assert report.attempts["pair"] == 2 and report.attempts["flip"] >= 1
    assert report.attempts["flatten"] >= 1
    assert data["stop_reason"] == "nothing left to do in view"
    assert report.sim_s > 0
    assert data["max_tracking_error_m"] < 0.02  # the grippers went where the plans said
    # the diagnosis finds no perception error in perfect perception
    errors = data["perception_errors"]
    assert errors["looks"] == report.looks and errors["sock_looks"] > 0
    assert errors["bunched"]["fp"] == errors["bunched"]["fn"] == 0
    assert errors["inside_out"]["fp"] == errors["inside_out"]["fn"] == 0
    assert errors["inside_out"]["unsure_when_inside_out"] == 0
    assert errors["landmarks_mm"]["opening"]["within_35mm"] == 1.0
    assert errors["pairs"]["right"] == 2 and errors["pairs"]["wrong"] == 0
    # frames decode with the daemon's codec and the camera info carries the render intrinsics
    assert oracle.frames and oracle.frames[0] == (cam.height_px, cam.width_px, 3)
    assert oracle.infos
    np.testing.assert_allclose(oracle.infos[0].k, cam.k)
    assert (oracle.infos[0].width_px, oracle.infos[0].height_px) == (cam.width_px, cam.height_px)


def test_loop_bins_a_wrong_pair_and_reports_it(sessions):
    scenario = small_scenario(seed=5, inside_out_share=0.0, bunched_share=0.0, max_actions=3)
    report, _, _ = run_loop(sessions, scenario, wrong_pairs=True)
    assert report.wrong["pair"] >= 1
    assert not report.complete
    assert any("non-mate" in p for p in report.problems)


def test_executive_stops_with_a_clear_reason_when_no_daemon_answers(sessions):
    _, sim_session = sessions
    scenario = small_scenario(perception_timeout_s=1.0)
    cam = scenario.camera_spec()
    table = build_table(scenario, looks=world_looks(px_per_mm=cam.px_per_mm))
    with BulletScene(camera=cam) as scene:
        report = Executive(DaemonLink(sim_session), scene=scene, table=table, perception_timeout_s=1.0).run()
    assert report.stop_reason.startswith("error: no perception message")
    assert not report.complete


def test_swapped_ends_exchanges_opening_and_toe():
    sock = {"id": "a", "landmarks": {"opening": {"table_m": [0, 0, 0], "theta_rad": 0.0},
                                     "toe": {"table_m": [0.2, 0, 0], "theta_rad": 3.1}, "heel": None}}
    other = swapped_ends(sock)
    assert other["landmarks"]["opening"]["table_m"] == [0.2, 0, 0]
    assert other["landmarks"]["toe"]["table_m"] == [0, 0, 0]
    assert sock["landmarks"]["opening"]["table_m"] == [0, 0, 0]  # the input is not changed
    assert swapped_ends({"id": "b", "landmarks": {"opening": {"table_m": [0, 0, 0]}, "toe": None}}) is None


class _Payload:
    def __init__(self, data: bytes):
        self._data = data

    def to_bytes(self):
        return self._data


class _Reply:
    def __init__(self, raw: bytes, *, ok: bool = True):
        sample = type("Sample", (), {"payload": _Payload(raw)})()
        self.ok, self.err = (sample, None) if ok else (None, sample)


class _Session:
    def __init__(self, replies):
        self.replies, self.asked = list(replies), []

    def get(self, key, payload=None, timeout=None):
        self.asked.append((key, payload, timeout))
        return self.replies


def test_daemon_link_request_reads_the_first_reply():
    """The link's request: the first reply's JSON with ok/err, a non-JSON body named, None when silent."""
    session = _Session([_Reply(b'{"frame_seq": 3}'), _Reply(b'{"other": 1}')])
    assert DaemonLink(session).request("k", {"a": 1}, timeout_s=2.0) == (True, {"frame_seq": 3})
    assert session.asked == [("k", b'{"a": 1}', 2.0)]
    assert DaemonLink(_Session([_Reply(b'{"code": "E_NO_SOCK"}', ok=False)])).request(
        "k", {}, timeout_s=1.0) == (False, {"code": "E_NO_SOCK"})
    ok, body = DaemonLink(_Session([_Reply(b"oops")])).request("k", {}, timeout_s=1.0)
    assert ok and body["code"] == "E_NOT_JSON" and body["message"] == "oops"
    assert DaemonLink(_Session([])).request("k", {}, timeout_s=1.0) is None


class _ScriptedLink:
    """Answers the executive's requests from a list of reply bodies, in order (no network)."""

    def __init__(self, bodies):
        self.bodies = list(bodies)
        self.asked = 0

    def request(self, key, body, *, timeout_s):
        self.asked += 1
        return True, self.bodies.pop(0)


def test_pair_reply_about_an_older_frame_is_asked_again():
    from tests.primitives.test_primitives_plans import make_sock

    socks = [make_sock("n-0", opening=(-0.3, 0.1), toe=(-0.1, 0.1)),
             make_sock("n-1", opening=(0.2, -0.1), toe=(0.4, -0.1))]
    for s, c in zip(socks, ([-0.2, 0.1, 0.0], [0.3, -0.1, 0.0])):
        s["centroid_table_m"] = c
    msg = {"seq": 7, "socks": socks}
    session = _ScriptedLink([
        {"frame_seq": 6, "pairs": [{"sock_ids": ["o-0", "o-1"], "cost": 0.1}]},   # stale
        {"frame_seq": 7, "pairs": [{"sock_ids": ["n-0", "n-1"], "cost": 0.1}]}])
    exe = Executive(session, scene=None, table=type("T", (), {"socks": []})())
    exe._inbox = type("Inbox", (), {"by_seq": lambda self, seq: msg if seq == 7 else None})()
    batch = exe._pairs(msg)
    assert session.asked == 2
    assert [plan.sock_ids for _, plan, _ in batch] == [("n-0", "n-1")]


def test_an_unsure_inside_out_decision_gets_a_second_look_from_another_pose():
    """Unsure: turn the sock in place and look again; still unsure: the mean of the two looks."""
    from tests.primitives.test_primitives_plans import make_sock

    def look(p):
        sock = make_sock("u", opening=(-0.3, 0.1), toe=(-0.1, 0.1))
        sock.update(inside_out=None, inside_out_p=p, centroid_table_m=[-0.2, 0.1, 0.0])
        return {"seq": 1, "socks": [sock]}

    def executive():
        session = _ScriptedLink([{"frame_seq": 1, "pairs": [], "strays": ["u"]}] * 3)
        exe = Executive(session, scene=None, table=type("T", (), {"socks": [0]})())
        exe._inbox = type("Inbox", (), {"by_seq": lambda self, seq: None})()
        return exe

    for second_p, flipped in ((0.62, True), (0.30, False)):
        exe = executive()
        first = look(0.66)
        exe._io_seen.append((np.array([-0.2, 0.1]), 0.66))
        batch = exe.next_actions(first)
        assert [primitive for primitive, _, _ in batch] == ["relay"]
        _, plan, places = batch[0]
        np.testing.assert_allclose(plan.find("grasp").xyz_m[:2], (-0.2, 0.1))
        exe._attempts += [("relay", np.asarray(p)) for p in places]  # as execute() records it
        exe._io_seen.append((np.array([-0.2, 0.1]), second_p))
        batch = exe.next_actions(look(second_p))
        # mean 0.64 > 0.5: flipped at the perceived opening; mean 0.48: rightside-out, not flipped
        assert [primitive for primitive, _, _ in batch] == (["flip"] if flipped else [])
        if flipped:
            np.testing.assert_allclose(batch[0][1].find("grasp").xyz_m[:2], (-0.3, 0.1))


def test_pair_retries_walk_through_the_end_choices_whatever_order_the_daemon_names_the_socks():
    from tests.primitives.test_primitives_plans import make_sock

    def looks(b_flipped):
        a = make_sock("a", opening=(-0.3, 0.1), toe=(-0.1, 0.1))
        # the daemon's opening of B flips to its toe between looks (seed 0 of the benchmark)
        b = make_sock("b", opening=(0.4, -0.1), toe=(0.2, -0.1)) if b_flipped else \
            make_sock("b", opening=(0.2, -0.1), toe=(0.4, -0.1))
        a["centroid_table_m"], b["centroid_table_m"] = [-0.2, 0.1, 0.0], [0.3, -0.1, 0.0]
        return {"seq": 3, "socks": [a, b]}

    replies = [{"frame_seq": 3, "pairs": [{"sock_ids": ids, "cost": 0.1}]}
               for ids in (["a", "b"], ["b", "a"], ["a", "b"], ["b", "a"])]
    exe = Executive(_ScriptedLink(replies), scene=None, table=type("T", (), {"socks": []})())
    tried = set()
    for n, b_flipped in enumerate((True, False, True, True)):
        msg = looks(b_flipped)
        exe._inbox = type("Inbox", (), {"by_seq": lambda self, seq, m=msg: m})()
        (_, plan, places), = exe._pairs(msg)
        assert plan.sock_ids == ("a", "b")                  # A: the sock further left
        choice = (tuple(plan.find("grasp").xyz_m[:2]), tuple(plan.find("place_on_mate").xyz_m[:2]))
        assert choice not in tried, (n, choice)
        tried.add(choice)
        # the try failed (as execute records it): the socks are still there
        exe._attempts += [("pair", np.asarray(p)) for p in places]
        exe._pair_tries.append(tuple(np.asarray(c) for c in choice))
    assert {g for g, _ in tried} == {(-0.3, 0.1), (-0.1, 0.1)}
    assert {q for _, q in tried} == {(0.2, -0.1), (0.4, -0.1)}


def _scene_k():
    from tests.sim.test_sim_diagnosis import K

    return type("Scene", (), {"camera": type("Cam", (), {"k": K, "height_m": 1.0})()})()


def _bunch(sid="k", *, opening=(-0.2, 0.1), outline=((-0.3, 0.08), (-0.1, 0.08), (-0.1, 0.12), (-0.3, 0.12))):
    from tests.primitives.test_primitives_plans import make_sock
    from tests.sim.test_sim_diagnosis import to_px

    sock = make_sock(sid, opening=opening, toe=None, mode="bunched")
    outline = np.asarray(outline, dtype=np.float64)
    sock.update(centroid_table_m=[*outline.mean(axis=0), 0.0], contour_px=to_px(outline).tolist())
    return sock


def test_a_bunched_sock_a_flatten_left_in_place_is_relayed_then_regrasped_where_no_try_held():
    import primitives

    sock = _bunch(opening=(-0.285, 0.1))
    sock["centroid_table_m"] = [-0.2, 0.1, 0.0]
    plan = primitives.plan_flatten(sock).to_json()
    for tried_at, expected in (((-0.2, 0.1), "relay"), ((-0.2, 0.05), "flatten")):
        session = _ScriptedLink([{"plan": plan, "frame_seq": 1}])
        exe = Executive(session, scene=_scene_k(), table=type("T", (), {"socks": [0]})())
        exe._attempts.append(("flatten", np.asarray(tried_at)))
        batch = exe.next_actions({"seq": 1, "socks": [sock]})
        assert [primitive for primitive, _, _ in batch] == [expected]
    # relayed where it was stuck and still called bunched: flattened again, at the end the first
    # try did not hold (that point turned with the sock, to the far end from the opening now seen)
    exe = Executive(None, scene=_scene_k(), table=type("T", (), {"socks": [0]})())
    exe._attempts += [("flatten", np.array([-0.2, 0.1])), ("relay", np.array([-0.2, 0.1]))]
    exe._flatten_grasps.append((np.array([-0.2, 0.1]), np.array([0.085, 0.0])))  # at x = -0.115
    (primitive, plan, _), = exe.next_actions({"seq": 1, "socks": [sock]})
    assert primitive == "flatten"
    np.testing.assert_allclose(plan.find("grasp").xyz_m[:2], (-0.29, 0.1), atol=1e-6)  # 1 cm in


def test_a_sock_called_bunched_with_a_low_probability_gets_a_second_look_before_a_flatten():
    import primitives

    sock = _bunch(opening=(-0.28, 0.1))
    plan = primitives.plan_flatten(sock).to_json()
    for p, expected in ((0.7, "relay"), (0.995, "flatten")):
        exe = Executive(_ScriptedLink([{"plan": plan, "frame_seq": 1}]), scene=_scene_k(),
                        table=type("T", (), {"socks": [0]})())
        (primitive, _, places), = exe.next_actions({"seq": 1, "socks": [{**sock, "bunched_p": p}]})
        assert primitive == expected, p
    # turned and still called bunched as unsure: flattened now (one second look per sock)
    exe = Executive(_ScriptedLink([{"plan": plan, "frame_seq": 1}]), scene=_scene_k(),
                    table=type("T", (), {"socks": [0]})())
    exe._attempts.append(("relay", np.array([-0.2, 0.1])))
    (primitive, _, _), = exe.next_actions({"seq": 1, "socks": [{**sock, "bunched_p": 0.7}]})
    assert primitive == "flatten"


def test_a_bunch_a_flatten_left_in_place_is_regrasped_at_its_far_end_first():
    # a flatten slipped off it (it did not move), it was relayed and still looks bunched: most
    # likely a flat sock whose opening the daemon saw at its toe; the far end is tried next
    sock = _bunch(opening=(-0.28, 0.1))
    exe = Executive(None, scene=_scene_k(), table=type("T", (), {"socks": [0]})())
    exe._attempts += [("flatten", np.array([-0.2, 0.1])), ("relay", np.array([-0.2, 0.1]))]
    exe._flatten_grasps.append((np.array([-0.2, 0.1]), np.array([-0.08, 0.0])))
    (primitive, plan, _), = exe.next_actions({"seq": 1, "socks": [sock]})
    assert primitive == "flatten"
    grasp = np.asarray(plan.find("grasp").xyz_m[:2])
    # the bunch is 4 cm wide: its ends are taken half its depth (1 cm) inside
    np.testing.assert_allclose(grasp, (-0.11, 0.1), atol=0.003)
    # that slipped too: the near end is 2 cm from the first try, so across the bunch next
    exe._attempts.append(("flatten", np.array([-0.2, 0.1])))
    exe._flatten_grasps.append((np.array([-0.2, 0.1]), grasp - (-0.2, 0.1)))
    (_, plan, _), = exe.next_actions({"seq": 1, "socks": [sock]})
    np.testing.assert_allclose(plan.find("grasp").xyz_m[:2], (-0.24, 0.1), atol=1e-6)


def test_bunch_regrasp_points_lie_across_the_bunch_at_shares_of_its_length():
    from sim.executive.policy import bunch_regrasp_points, polygon_centroid, principal_axis

    outline = np.array([[-0.3, 0.08], [-0.1, 0.08], [-0.1, 0.12], [-0.3, 0.12]])
    np.testing.assert_allclose(np.abs(principal_axis(outline)), (1.0, 0.0), atol=1e-9)
    np.testing.assert_allclose(polygon_centroid(outline), (-0.2, 0.1), atol=1e-12)
    (near, a_near), (mid, a_mid), (far, a_far) = bunch_regrasp_points(outline, (-0.28, 0.1))
    np.testing.assert_allclose(near, (-0.24, 0.1), atol=1e-9)   # 0.3 of 0.2 m from the near end
    np.testing.assert_allclose(mid, (-0.2, 0.1), atol=1e-9)
    np.testing.assert_allclose(far, (-0.16, 0.1), atol=1e-9)
    for a in (a_near, a_mid, a_far):
        np.testing.assert_allclose(a, (1.0, 0.0), atol=1e-9)   # from the near end to the far one
    # the opening seen at the other end: the same points, from that end
    got = [p for p, _ in bunch_regrasp_points(outline, (-0.11, 0.1))]
    np.testing.assert_allclose(got, [(-0.16, 0.1), (-0.2, 0.1), (-0.24, 0.1)], atol=1e-9)
    # the same bunch turned and moved: the points turn and move with it
    c, s_ = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s_], [s_, c]])
    moved = outline @ rot.T + (0.3, -0.2)
    got = bunch_regrasp_points(moved, rot @ (-0.28, 0.1) + (0.3, -0.2))
    for (p, _), q in zip(got, (near, mid, far)):
        np.testing.assert_allclose(p, rot @ q + (0.3, -0.2), atol=1e-9)
    # an L-shaped bunch: its middle on the axis falls outside, and is moved inside
    ell = np.array([[0.0, 0.0], [0.2, 0.0], [0.2, 0.2], [0.17, 0.2], [0.17, 0.03], [0.0, 0.03]])
    contour = ell.astype(np.float32).reshape(-1, 1, 2)
    import cv2
    for p, _ in bunch_regrasp_points(ell, (0.01, 0.015)):
        assert cv2.pointPolygonTest(contour, (float(p[0]), float(p[1])), True) > 0
    with pytest.raises(ValueError, match="at least 3 points"):
        bunch_regrasp_points(outline[:2], (0.0, 0.0))


def test_failed_flattens_of_a_dragged_bunch_walk_through_points_not_tried_yet():
    sock = _bunch(opening=(-0.28, 0.1))
    grasps = []
    exe = Executive(None, scene=_scene_k(), table=type("T", (), {"socks": [0]})())
    for n_tries in range(1, 4):
        # each try dragged the sock (so it is not stuck); its tries came along to this place
        exe._attempts.append(("flatten", np.array([0.3, -0.3 + 0.1 * n_tries])))   # far away
        exe._carried.append((len(exe._attempts) - 1, np.array([-0.2, 0.1])))
        held = np.asarray(grasps[-1] if grasps else (-0.28, 0.1))
        exe._flatten_grasps.append((np.array([-0.2, 0.1]), held - (-0.2, 0.1)))
        (primitive, plan, _), = exe.next_actions({"seq": 1, "socks": [sock]})
        assert primitive == "flatten"
        grasps.append(plan.find("grasp").xyz_m[:2])
    # across the bunch at 0.3, 0.5 and 0.7 of its length from the end nearer the opening
    np.testing.assert_allclose(grasps, [(-0.24, 0.1), (-0.2, 0.1), (-0.16, 0.1)], atol=1e-6)


def test_flatten_grasps_turn_with_a_relayed_sock_and_follow_a_dragged_one():
    exe = Executive(None, scene=None, table=type("T", (), {"socks": [0]})())
    exe._flatten_grasps.append((np.array([0.1, 0.0]), np.array([0.05, 0.0])))
    exe._track({"seq": 1, "socks": [{"id": "a", "centroid_table_m": [0.1, 0.0, 0.0]}]})
    exe._track({"seq": 2, "socks": [{"id": "a", "centroid_table_m": [0.18, 0.0, 0.0]}]})  # dragged
    (at, off), = exe._flatten_grasps
    np.testing.assert_allclose(at, (0.18, 0.0))
    np.testing.assert_allclose(off, (0.05, 0.0))
    # a relay turns the sock half round about its centroid: the point tried turns with it

    class Scene:
        def execute(self, plan):
            return {"points": {w.label: w.xyz_m for w in plan.waypoints}, "max_tracking_error_m": 0.0}

    class Table:
        socks = [0]

        def apply(self, primitive, points, *, turn_rad):
            from sim.cell.rules import Outcome
            return Outcome(primitive, True, "turned")

    exe.scene, exe.table = Scene(), Table()
    import primitives
    plan = primitives.plan_relay({"id": "a"}, grasp_xy_m=(0.18, 0.0), turn_rad=np.pi)
    exe.execute("relay", plan, [np.array([0.18, 0.0]), np.array([0.18, 0.0])])
    (at, off), = exe._flatten_grasps
    np.testing.assert_allclose(at, (0.18, 0.0))
    np.testing.assert_allclose(off, (-0.05, 0.0), atol=1e-9)


def test_tries_follow_a_sock_that_was_moved_to_its_new_place():
    def msg(*xys):
        return {"seq": 1, "socks": [{"id": str(i), "centroid_table_m": [x, y, 0.0]}
                                    for i, (x, y) in enumerate(xys)]}

    exe = Executive(None, scene=None, table=type("T", (), {"socks": [0]})())
    exe._track(msg((0.0, 0.0), (0.4, 0.2)))
    exe._attempts += [("flatten", np.array([0.0, 0.0])), ("flatten", np.array([0.4, 0.2]))]
    exe._track(msg((0.08, 0.0), (0.4, 0.2)))          # the first sock was dragged 8 cm
    assert exe._tries_near("flatten", np.array([0.08, 0.0])) == 1   # its try came along
    exe._track(msg((0.08, 0.0), (0.4, 0.2)))          # nothing moved: nothing carried again
    assert exe._tries_near("flatten", np.array([0.08, 0.0])) == 1
    # it moved, so it is not stuck; the other sock still lies where it was tried
    assert exe._stuck(np.array([0.08, 0.0])) == 0 and exe._stuck(np.array([0.4, 0.2])) == 1


def test_a_try_is_counted_once_when_the_perceived_centroid_jitters():
    # the perceived centroid of a sock that did not move wanders by a few cm between looks
    exe = Executive(None, scene=None, table=type("T", (), {"socks": [0]})())
    exe._track({"seq": 1, "socks": [{"id": "a", "centroid_table_m": [0.0, 0.0, 0.0]}]})
    exe._attempts.append(("pair", np.array([0.0, 0.0])))
    for x in (0.03, 0.0, 0.03, 0.055, 0.03):
        exe._track({"seq": 2, "socks": [{"id": "a", "centroid_table_m": [x, 0.0, 0.0]}]})
        assert exe._tries_near("pair", np.array([x, 0.0])) == 1, x
    # dragged 10 cm, 10 cm more, and back near where it was tried: the one try goes along, once
    for x in (0.13, 0.23, 0.13, 0.04):
        exe._track({"seq": 3, "socks": [{"id": "a", "centroid_table_m": [x, 0.0, 0.0]}]})
        assert exe._tries_near("pair", np.array([x, 0.0])) == 1, x


def test_pairs_the_daemon_rates_near_zero_are_not_binned():
    from tests.primitives.test_primitives_plans import make_sock

    socks = [make_sock(f"s{i}", opening=(x, y), toe=(x + 0.2, y)) for i, (x, y) in
             enumerate(((-0.4, 0.2), (-0.4, -0.2), (0.1, 0.2), (0.1, -0.2)))]
    for s in socks:
        s["centroid_table_m"] = [s["landmarks"]["opening"]["table_m"][0] + 0.1,
                                 s["landmarks"]["opening"]["table_m"][1], 0.0]
    msg = {"seq": 2, "socks": socks}
    session = _ScriptedLink([{"frame_seq": 2, "pairs": [
        {"sock_ids": ["s0", "s1"], "cost": 0.5, "confidence": 0.8},
        {"sock_ids": ["s2", "s3"], "cost": 4.9, "confidence": 0.0}]}])
    exe = Executive(session, scene=None, table=type("T", (), {"socks": []})())
    exe._inbox = type("Inbox", (), {"by_seq": lambda self, seq: msg})()
    assert [plan.sock_ids for _, plan, _ in exe._pairs(msg)] == [("s1", "s0")]


def test_refused_socks_are_smoothed_sideways_heel_up_first_then_sideways_ones_when_several_wait():
    from tests.primitives.test_primitives_plans import make_sock

    up = make_sock("u", opening=(-0.3, 0.1), toe=(-0.1, 0.1), mode="heel_up")
    side = make_sock("s", opening=(0.2, -0.1), toe=(0.4, -0.1), mode="sideways")
    up["centroid_table_m"], side["centroid_table_m"] = [-0.2, 0.1, 0.0], [0.3, -0.1, 0.0]
    msg = {"seq": 4, "socks": [up, side]}
    session = _ScriptedLink([{"frame_seq": 4, "pairs": [], "strays": ["u", "s"]}] * 2)
    exe = Executive(session, scene=None, table=type("T", (), {"socks": []})())
    exe._inbox = type("Inbox", (), {"by_seq": lambda self, seq: msg})()
    (primitive, plan, places), = exe._pairs(msg)
    assert primitive == "smooth" and plan.sock_ids == ("u",)     # the heel-up one first
    np.testing.assert_allclose(plan.find("grasp").xyz_m[:2], (-0.3, 0.1))
    # it slipped (the sock still lies there): once more, at the other end
    exe._attempts += [("smooth", np.asarray(p)) for p in places]
    session.bodies.append({"frame_seq": 4, "pairs": [], "strays": ["u", "s"]})
    (primitive, plan, places), = exe._pairs(msg)
    assert plan.sock_ids == ("u",)
    np.testing.assert_allclose(plan.find("grasp").xyz_m[:2], (-0.1, 0.1))
    # slipped twice: no heel-up sock is left to smooth, and two socks wait: the sideways one
    exe._attempts += [("smooth", np.asarray(p)) for p in places]
    session.bodies.append({"frame_seq": 4, "pairs": [], "strays": ["u", "s"]})
    (primitive, plan, places), = exe._pairs(msg)
    assert primitive == "smooth" and plan.sock_ids == ("s",)
    # smoothed and moved (its try carried to where it lies): never again; a lone stray is left alone
    exe._attempts.append(("smooth", np.array([0.5, 0.4])))                    # where it was
    exe._carried += [(len(exe._attempts) - 1, np.asarray(p)) for p in places]
    session.bodies.append({"frame_seq": 4, "pairs": [], "strays": ["u", "s"]})
    assert exe._pairs(msg) == []
    lone = Executive(_ScriptedLink([{"frame_seq": 4, "pairs": [], "strays": ["s"]}]), scene=None,
                     table=type("T", (), {"socks": []})())
    lone._inbox = exe._inbox
    assert lone._pairs(msg) == []


def test_a_region_without_a_model_fit_is_turned_once_when_nothing_else_is_left():
    """Socks lying against each other are seen as one region the daemon fits no model to (mode
    null): with nothing else to do, the executive turns it about its deepest point for another
    look, once per place; a lone stray is still left alone."""
    from tests.primitives.test_primitives_plans import make_sock

    stray = make_sock("s", opening=(0.2, -0.1), toe=(0.4, -0.1), mode="sideways")
    stray["centroid_table_m"] = [0.3, -0.1, 0.0]
    merged = {"id": "m", "mode": None, "landmarks": None, "inside_out": None, "bunched_p": 0.2,
              "contour_px": [[100, 100], [300, 100], [300, 200], [100, 200]],
              "centroid_table_m": [-0.2, 0.1, 0.0]}
    msg = {"seq": 3, "socks": [stray, merged]}
    session = _ScriptedLink([{"frame_seq": 3, "pairs": [], "strays": ["s"]}] * 2)
    exe = Executive(session, scene=None, table=type("T", (), {"socks": [0, 1, 2]})())
    exe._inbox = type("Inbox", (), {"by_seq": lambda self, seq: msg})()
    (primitive, plan, places), = exe.next_actions(msg)
    assert primitive == "relay" and plan.sock_ids == ("m",)
    np.testing.assert_allclose(plan.find("grasp").xyz_m[:2], (-0.2, 0.1))
    exe._attempts += [("relay", np.asarray(p)) for p in places]   # as execute() records it
    assert exe.next_actions(msg) == []                             # turned once: left alone now

