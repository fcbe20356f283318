"""The event loop with a fake transport: events in, outputs asserted, schemas checked."""

import json
import logging

import numpy as np
import pytest

from daemon.node.config import parse_config
from daemon.node.handlers import suitability
from daemon.node.inventory import Sighting
from daemon.node.messages import grasp_message
from daemon.node.service import Daemon
from schemas import net, rosmsg, wire
from tests.daemon_fakes import FakeTransport, fake_perceiver, scene

WIDTH, HEIGHT = 320, 240
K = np.array([[600.0, 0.0, (WIDTH - 1) / 2], [0.0, 600.0, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]])
PERCEPTION = net.perception_key("top")
GRASP = net.grasp_key("top")


class FakeInventory:
    """The Inventory methods the daemon calls, in memory."""

    session_id = "test-session"
    path = "in memory"

    def __init__(self):
        self.added = []
        self.closed = False

    def add(self, signature, *, camera, table_m=None, px=None, inside_out=None, bunched=None, flat=None,
            seen_s=None, mode=None, scale_calibrated=None):
        self.added.append({"camera": camera, "table_m": table_m, "inside_out": inside_out, "bunched": bunched,
                           "seen_s": seen_s, "mode": mode, "scale_calibrated": scale_calibrated})
        return Sighting(len(self.added), True, "new")

    def list_socks(self, *, waiting_only=False):
        return []

    def clear(self):
        n = len(self.added)
        self.added.clear()
        return n

    def __len__(self):
        return len(self.added)


def make(config=None, **kw):
    transport = FakeTransport()
    daemon = Daemon(parse_config(config or {}), fake_perceiver(), transport, **kw)
    return daemon, transport


def info():
    return ("info", "top", rosmsg.encode_camera_info(width_px=WIDTH, height_px=HEIGHT, k=K))


def frame(img=None, *, stamp_ns=5, kind="image"):
    img = scene(width=WIDTH, height=HEIGHT) if img is None else img
    data = (rosmsg.encode_image(img, stamp_ns=stamp_ns) if kind == "image"
            else rosmsg.encode_compressed_image(img, stamp_ns=stamp_ns, fmt="png"))
    return ("frame", "top", kind, data)


def request(key, body=None):
    return ("request", key, None if body is None else (body if isinstance(body, bytes) else json.dumps(body).encode()))


def test_frame_becomes_perception_and_grasp_messages_that_follow_the_schemas():
    daemon, t = make()
    daemon.feed([info(), frame(stamp_ns=1234)])
    (msg,) = t.on(PERCEPTION)
    wire.validate("perception", msg)
    assert msg["camera"] == "top" and msg["seq"] == 0 and msg["stamp_ns"] == 1234
    assert msg["image_size"] == [WIDTH, HEIGHT]
    assert msg["calibrated"] is True
    assert msg["px_per_mm"] == pytest.approx(0.6)
    assert len(msg["socks"]) == 3
    assert {"queue", "decode", "segment", "fit", "total"} <= set(msg["timings_ms"])
    ids = [s["id"] for s in msg["socks"]]
    assert len(set(ids)) == 3
    # the blue sock (rightmost) is inside out in the fake classifier
    blue = max(msg["socks"], key=lambda s: s["centroid_px"][0])
    assert blue["inside_out"] is True
    opening = blue["landmarks"]["opening"]
    # the table point of the opening pixel: (x - cx) / f metres to the right, (y - cy) / f towards -y
    x, y = opening["px"]
    np.testing.assert_allclose(opening["table_m"], [(x - K[0, 2]) / 600, -(y - K[1, 2]) / 600, 0.0], atol=1e-9)
    (grasp,) = t.on(GRASP)
    wire.validate("grasp", grasp)
    prims = {g["sock_id"]: g["primitive"] for g in grasp["targets"]}
    assert prims[blue["id"]] == "flip"


def test_without_camera_info_table_positions_are_null_and_fallback_scale_is_used():
    daemon, t = make({"cameras": {"top": {"fallback_px_per_mm": 1.5}}})
    daemon.feed([frame()])
    (msg,) = t.on(PERCEPTION)
    wire.validate("perception", msg)
    assert msg["calibrated"] is False and msg["px_per_mm"] == 1.5
    assert all(lm["table_m"] is None for s in msg["socks"] for lm in s["landmarks"].values() if lm)
    assert t.on(GRASP)[0]["targets"] == []


def test_latest_frame_wins_and_replaced_frames_are_dropped():
    daemon, t = make()
    daemon.feed([frame(stamp_ns=1), frame(stamp_ns=2), frame(stamp_ns=3), ("tick",), frame(stamp_ns=4)])
    assert [m["stamp_ns"] for m in t.on(PERCEPTION)] == [3, 4]
    status = daemon.status()
    assert status["frames"] == {"received": 4, "processed": 2, "dropped": 2, "bad": 0}
    wire.validate("status", {"request": "status", **status})


def test_compressed_frames_are_processed():
    daemon, t = make()
    daemon.feed([frame(kind="compressed")])
    assert len(t.on(PERCEPTION)[0]["socks"]) == 3


def _bad_frames():
    img = scene(width=WIDTH, height=HEIGHT)
    good = rosmsg.encode_image(img)
    ts = rosmsg.typestore()
    Image = ts.types[rosmsg.IMAGE_TYPE]
    header = rosmsg._header(0, "x")

    def image(h, w, enc, data, step=None):
        msg = Image(header=header, height=h, width=w, encoding=enc, is_bigendian=0,
                    step=w * 3 if step is None else step, data=np.asarray(data, np.uint8).reshape(-1))
        return bytes(ts.serialize_cdr(msg, rosmsg.IMAGE_TYPE))

    rng = np.random.default_rng(3)
    return {
        "truncated": ("image", good[: len(good) // 2], {"E_BAD_CDR", "E_SIZE"}),
        "tiny": ("image", good[:2], {"E_TRUNCATED"}),
        "random": ("image", rng.integers(0, 256, 4000, dtype=np.uint8).tobytes(), {"E_BAD_CDR", "E_SIZE", "E_ENCODING"}),
        "encoding": ("image", image(4, 4, "yuv422", np.zeros(48)), {"E_ENCODING"}),
        "size_mismatch": ("image", image(10, 10, "rgb8", np.zeros(50)), {"E_SIZE"}),
        "zero": ("image", image(0, 0, "rgb8", np.zeros(0)), {"E_SIZE"}),
        "huge": ("image", image(100_000, 2, "rgb8", np.zeros(6)), {"E_SIZE"}),
        "bad_jpeg": ("compressed", bytes(ts.serialize_cdr(
            ts.types[rosmsg.COMPRESSED_IMAGE_TYPE](header=header, format="jpeg",
                                                   data=np.frombuffer(b"not a jpeg", np.uint8)),
            rosmsg.COMPRESSED_IMAGE_TYPE)), {"E_DECODE"}),
    }


@pytest.mark.parametrize("name", list(_bad_frames()))
def test_bad_frame_is_counted_and_the_next_good_frame_is_processed(name):
    kind, data, codes = _bad_frames()[name]
    daemon, t = make()
    daemon.feed([("frame", "top", kind, data), ("tick",), frame(stamp_ns=77)])
    status = daemon.status()
    assert status["frames"]["bad"] == 1, status
    assert set(status["bad_inputs"]) <= codes and sum(status["bad_inputs"].values()) == 1, status["bad_inputs"]
    assert [m["stamp_ns"] for m in t.on(PERCEPTION)] == [77]


def test_bad_camera_info_and_mismatched_frame_size_are_counted():
    daemon, t = make()
    bad_info = rosmsg.encode_camera_info(width_px=640, height_px=480, k=K)
    daemon.feed([("info", "top", b"\x00\x01\x00\x00garbage"), ("info", "top", bad_info), frame()])
    status = daemon.status()
    assert status["bad_inputs"].get("E_INFO_MISMATCH") == 1
    assert sum(status["bad_inputs"].values()) == 2
    # the frame itself was processed: it is not a bad frame
    assert status["frames"] == {"received": 1, "processed": 1, "dropped": 0, "bad": 0}
    (msg,) = t.on(PERCEPTION)
    assert msg["calibrated"] is False  # 640x480 info does not describe a 320x240 frame


def test_same_reason_is_logged_once_per_interval_but_always_counted(caplog):
    daemon, _ = make({"limits": {"bad_input_log_interval_s": 3600.0}})
    with caplog.at_level(logging.WARNING, logger="sockd.daemon"):
        daemon.feed([("frame", "top", "image", b"ab"), ("tick",)] * 5)
    assert daemon.status()["bad_inputs"] == {"E_TRUNCATED": 5}
    assert sum("E_TRUNCATED" in r.getMessage() for r in caplog.records) == 1


def test_pipeline_exception_is_logged_and_the_loop_goes_on(caplog):
    daemon, t = make()
    calls = {"n": 0}
    real = daemon.perceiver.stages.segment

    def flaky(rgb, *, px_per_mm):
        calls["n"] += 1
        if calls["n"] == 1:
            raise RuntimeError("boom")
        return real(rgb, px_per_mm=px_per_mm)

    daemon.perceiver.stages = type(daemon.perceiver.stages)(**{**daemon.perceiver.stages.__dict__, "segment": flaky})
    with caplog.at_level(logging.ERROR, logger="sockd.daemon"):
        daemon.feed([frame(stamp_ns=1), ("tick",), frame(stamp_ns=2)])
    assert [m["stamp_ns"] for m in t.on(PERCEPTION)] == [2]
    assert daemon.status()["internal_errors"] == 1
    assert any(r.exc_info for r in caplog.records), "traceback not logged"


# ------------------------------------------------------------------------------------------
# Requests


@pytest.mark.parametrize("key, payload, code", [
    (net.REQUEST_PAIR_KEY, b"{not json", "E_BAD_JSON"),
    (net.REQUEST_PAIR_KEY, b"\xff\xfe", "E_BAD_JSON"),
    (net.REQUEST_PAIR_KEY, b"[1, 2]", "E_BAD_REQUEST"),
    (net.REQUEST_PAIR_KEY, {"scope": "everything"}, "E_BAD_REQUEST"),
    (net.REQUEST_PAIR_KEY, {"camera": 3}, "E_BAD_REQUEST"),
    (net.REQUEST_PAIR_KEY, {"colour": "red"}, "E_BAD_REQUEST"),
    (net.REQUEST_FLIP_KEY, {"camera": "side"}, "E_UNKNOWN_CAMERA"),
    (net.REQUEST_FLIP_KEY, {"sock_id": 5}, "E_BAD_REQUEST"),
    (net.REQUEST_STATUS_KEY, {"verbose": True}, "E_BAD_REQUEST"),
    ("sockd/request/dance", {}, "E_UNKNOWN_REQUEST"),
    (net.REQUEST_PAIR_KEY, b" " * 70000, "E_TOO_LARGE"),
])
def test_invalid_requests_get_error_replies(key, payload, code):
    daemon, _ = make()
    (reply,) = daemon.feed([request(key, payload)])
    assert not reply.ok
    body = reply.json()
    wire.validate("error", body)
    assert body["code"] == code, body


def test_requests_before_any_frame_say_so():
    daemon, _ = make()
    replies = daemon.feed([request(net.REQUEST_FLIP_KEY), request(net.REQUEST_PAIR_KEY, {"camera": "top"})])
    assert [r.json()["code"] for r in replies] == ["E_NO_FRAME", "E_NO_FRAME"]
    assert daemon.status()["bad_inputs"] == {}  # valid requests the daemon cannot serve yet


def test_status_reply():
    daemon, _ = make()
    (reply,) = daemon.feed([info(), frame(), request(net.REQUEST_STATUS_KEY)])
    body = reply.json()
    wire.validate("status", body)
    assert body["frames"]["processed"] == 1
    assert body["cameras"]["top"]["camera_info"] is True
    assert body["cameras"]["top"]["stale"] is False


def test_flip_and_flatten_plans_come_from_primitives():
    daemon, _ = make()
    red_bunched = scene(colors=((200, 40, 40), (40, 200, 40), (40, 40, 200)), width=WIDTH, height=HEIGHT)
    flip, flatten = daemon.feed([info(), frame(red_bunched), request(net.REQUEST_FLIP_KEY),
                                 request(net.REQUEST_FLATTEN_KEY)])
    msg = daemon.cameras["top"].last_message
    by_id = {s["id"]: s for s in msg["socks"]}
    blue = next(i for i, s in by_id.items() if s["inside_out"] is True)
    red = next(i for i, s in by_id.items() if s["inside_out"] is False and s["mode"] != "bunched")
    chosen, refused = daemon.feed([request(net.REQUEST_FLIP_KEY, {"sock_id": blue}),
                                   request(net.REQUEST_FLIP_KEY, {"sock_id": red})])
    for reply in (flip, flatten, chosen):
        assert reply.ok, reply.json()
        wire.validate("reply_plan", reply.json())
    assert flip.json()["sock_id"] == blue
    assert by_id[flatten.json()["sock_id"]]["mode"] == "bunched"
    assert flip.json()["plan"]["primitive"] == "flip"
    assert flatten.json()["plan"]["primitive"] == "flatten"
    assert chosen.json()["sock_id"] == blue
    # a rightside-out sock has nothing to flip: the primitives' refusal comes back as the error
    assert not refused.ok and refused.json()["code"] == "E_PRECONDITION"


def test_plan_request_for_unknown_sock_and_uncalibrated_camera():
    daemon, _ = make()
    unknown, uncal = daemon.feed([frame(), request(net.REQUEST_FLIP_KEY, {"sock_id": "top-9-9"}),
                                  request(net.REQUEST_FLIP_KEY)])
    assert unknown.json()["code"] == "E_NO_SOCK"
    assert uncal.json()["code"] == "E_NO_LANDMARK"  # no camera info: no table positions


def test_pair_view_pairs_the_two_red_socks():
    daemon, _ = make()
    (reply,) = daemon.feed([info(), frame(), request(net.REQUEST_PAIR_KEY, {"scope": "view", "method": "greedy"})])
    body = reply.json()
    assert reply.ok, body
    wire.validate("reply_pair", body)
    msg = daemon.cameras["top"].last_message
    red = sorted(s["id"] for s in msg["socks"] if s["inside_out"] is not True)
    blue = [s["id"] for s in msg["socks"] if s["inside_out"] is True]
    assert [sorted(p["sock_ids"]) for p in body["pairs"]] == [red]
    assert body["unpairable"] == blue


def test_inventory_requests_and_sightings():
    inv = FakeInventory()
    daemon, _ = make(inventory=inv)
    lst, clear = daemon.feed([info(), frame(), request(net.INVENTORY_LIST_KEY), request(net.INVENTORY_CLEAR_KEY)])
    assert lst.ok and clear.ok
    wire.validate("reply_inventory_list", lst.json())
    wire.validate("reply_inventory_clear", clear.json())
    assert clear.json()["removed"] == 3  # one frame's three socks were added
    assert len(inv.added) == 0


def test_inventory_sightings_are_rate_limited():
    inv = FakeInventory()
    clock = {"t": 0.0}
    transport = FakeTransport()
    daemon = Daemon(parse_config({"inventory": {"add_interval_s": 1.0}}), fake_perceiver(), transport,
                    inventory=inv, clock=lambda: clock["t"])
    daemon.feed([frame(), ("tick",), frame()])
    assert len(inv.added) == 3
    clock["t"] = 1.5
    daemon.feed([frame()])
    assert len(inv.added) == 6


def test_inventory_requests_without_inventory_are_unavailable():
    daemon, _ = make()
    replies = daemon.feed([request(net.INVENTORY_LIST_KEY), request(net.REQUEST_PAIR_KEY, {"scope": "inventory"})])
    assert [r.json()["code"] for r in replies] == ["E_UNAVAILABLE", "E_UNAVAILABLE"]


def test_real_inventory_round_trip(tmp_path):
    from daemon.node.inventory import Inventory

    with Inventory(tmp_path / "inv.sqlite") as inv:
        daemon, _ = make(inventory=inv)
        (lst,) = daemon.feed([info(), frame(), request(net.INVENTORY_LIST_KEY)])
        body = lst.json()
        wire.validate("reply_inventory_list", body)
        assert len(body["socks"]) == 3
        assert sum(s["inside_out"] is True for s in body["socks"]) == 1


def test_rate_limit_keeps_the_frame_waiting():
    clock = {"t": 0.0}
    transport = FakeTransport()
    daemon = Daemon(parse_config({"limits": {"max_frame_rate_hz": 2.0}}), fake_perceiver(), transport,
                    clock=lambda: clock["t"])
    daemon.feed([frame(stamp_ns=1), ("tick",), frame(stamp_ns=2), ("tick",)])
    assert [m["stamp_ns"] for m in transport.on(PERCEPTION)] == [1]
    clock["t"] = 0.6
    daemon.process_pending()
    assert [m["stamp_ns"] for m in transport.on(PERCEPTION)] == [1, 2]


def test_suitability_prefers_inside_out_socks_with_a_target():
    a = {"id": "a", "inside_out": False, "inside_out_p": 0.1, "landmarks": {"opening": {"table_m": [0, 0, 0]}}}
    b = {"id": "b", "inside_out": True, "inside_out_p": 0.9, "landmarks": {"opening": None}}
    c = {"id": "c", "inside_out": True, "inside_out_p": 0.7, "landmarks": {"opening": {"table_m": [0, 0, 0]}}}
    assert [s["id"] for s in sorted([a, b, c], key=lambda s: suitability(s, "flip"))] == ["c", "b", "a"]


def test_grasp_message_skips_socks_without_table_points():
    msg = {"camera": "top", "seq": 1, "stamp_ns": 0, "socks": [
        {"id": "x", "mode": None, "inside_out": None, "landmarks": {"opening": None, "heel": None, "toe": None}}]}
    assert grasp_message(msg)["targets"] == []


def test_worker_thread_survives_an_unexpected_error_and_keeps_processing():
    import threading
    import time

    daemon, t = make()
    real_take = daemon._take
    calls = {"n": 0}

    def flaky_take():
        calls["n"] += 1
        if calls["n"] == 1:
            raise RuntimeError("boom outside the pipeline")
        return real_take()

    daemon._take = flaky_take
    stop = threading.Event()
    worker = threading.Thread(target=daemon.run_worker, args=(stop,), kwargs={"idle_wait_s": 0.01})
    worker.start()
    try:
        daemon.offer_frame("top", "image", frame(stamp_ns=9)[3])
        deadline = time.monotonic() + 10
        while not t.on(PERCEPTION) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        stop.set()
        worker.join(5)
    assert [m["stamp_ns"] for m in t.on(PERCEPTION)] == [9]
    assert daemon.status()["internal_errors"] == 1


def test_request_stop_abandons_the_frame_at_its_next_stage():
    daemon, t = make()
    seen = []
    real = daemon.perceiver.stages

    def segment_then_stop(rgb, *, px_per_mm):
        seen.append("segment")
        daemon.request_stop()  # shutdown arrives while segmenting
        return real.segment(rgb, px_per_mm=px_per_mm)

    def fit(*args, **kwargs):
        seen.append("fit")
        return real.fit(*args, **kwargs)

    daemon.perceiver.stages = type(real)(**{**real.__dict__, "segment": segment_then_stop, "fit": fit})
    daemon.feed([frame()])
    assert seen == ["segment"]
    assert t.on(PERCEPTION) == []
    assert daemon.status()["internal_errors"] == 0


def test_lazy_signatures_stay_out_of_the_frame_and_come_when_needed():
    inv = FakeInventory()
    transport = FakeTransport()
    calls = []
    perceiver = fake_perceiver(lazy_signatures=True)
    real = perceiver.stages.signature

    def counting(rgb, mask, *, px_per_mm):
        calls.append(1)
        return real(rgb, mask, px_per_mm=px_per_mm)

    perceiver.stages = type(perceiver.stages)(**{**perceiver.stages.__dict__, "signature": counting})
    daemon = Daemon(parse_config({"inventory": {"add_interval_s": 1000.0}}), perceiver, transport,
                    inventory=inv)
    (pair,) = daemon.feed([info(), frame(), ("tick",), frame(), request(net.REQUEST_PAIR_KEY, {"method": "greedy"})])
    msgs = transport.on(PERCEPTION)
    assert all("signature" not in m["timings_ms"] for m in msgs)
    assert len(inv.added) == 3            # the first frame's socks went to the inventory, with signatures
    assert pair.ok and len(pair.json()["pairs"]) == 1
    # 3 for the inventory (first frame), 2 pairable socks for the pair request (second frame)
    assert len(calls) == 5


def test_requests_see_a_frame_before_its_perception_message_is_published():
    """A robot that asks for a plan as soon as it receives a perception message gets an answer
    about that frame, not the one before."""
    seen_at_publish = []

    class Watching(FakeTransport):
        def publish(self, key, payload):
            if key == PERCEPTION:
                msg = json.loads(payload)
                seen_at_publish.append((msg["seq"], daemon.status()["frames"]["processed"]))
            super().publish(key, payload)

    transport = Watching()
    daemon = Daemon(parse_config({}), fake_perceiver(), transport)
    daemon.feed([info(), frame(stamp_ns=1), ("tick",), frame(stamp_ns=2)])
    assert seen_at_publish == [(0, 1), (1, 2)]
