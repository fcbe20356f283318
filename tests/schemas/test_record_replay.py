"""sockd record / sockd replay over Zenoh on loopback (real processes, stopped by their PID)."""

from __future__ import annotations

import json
import signal
import threading
import time

import numpy as np
import pytest

from schemas import bag, net, rosmsg
from tests.proc_helpers import finish, free_port, sockd, stop, wait_matching

pytestmark = pytest.mark.network


@pytest.fixture
def hub():
    """A Zenoh peer listening on a free loopback port: stands where the daemon would."""
    import zenoh

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(net.zenoh_config(listen=[endpoint]))
    try:
        yield session, endpoint
    finally:
        session.close()


@pytest.fixture
def spawned():
    """Processes a test starts; whatever still runs at the end is stopped by its PID."""
    procs: list = []
    yield procs
    for proc in procs:
        if proc.poll() is None:
            stop(proc)


def _frames(n, *, h=30, w=40, t0_ns=1_700_000_000_000_000_000):
    rng = np.random.default_rng(3)
    out = []
    for i in range(n):
        stamp = t0_ns + i * 50_000_000
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        out.append((stamp, rgb))
    return out


def test_record_then_replay_round_trips_every_message(hub, tmp_path):
    session, endpoint = hub
    out = tmp_path / "run.mcap"
    recorder = sockd("record", "--out", str(out), "--camera", "top", "--connect", endpoint)
    try:
        image_pub = session.declare_publisher(net.camera_image_key("top"))
        comp_pub = session.declare_publisher(net.camera_compressed_key("top"))
        info_pub = session.declare_publisher(net.camera_info_key("top"))
        for pub in (image_pub, comp_pub, info_pub):
            wait_matching(pub)
        sent = []
        info = rosmsg.encode_camera_info(width_px=40, height_px=30, k=np.eye(3) * 50 + np.diag([0, 0, -49]))
        info_pub.put(info)
        sent.append(("sockd/camera/top/camera_info", info))
        for stamp, rgb in _frames(5):
            cdr = rosmsg.encode_image(rgb, stamp_ns=stamp)
            image_pub.put(cdr)
            sent.append(("sockd/camera/top/image", cdr))
            comp = rosmsg.encode_compressed_image(rgb, stamp_ns=stamp)
            comp_pub.put(comp)
            sent.append(("sockd/camera/top/image/compressed", comp))
            time.sleep(0.02)
        time.sleep(0.5)  # let the last messages reach the recorder before it stops
    finally:
        recorder.send_signal(signal.SIGTERM)
        rc, err = finish(recorder)
    assert rc == 0, err
    assert "wrote 11 messages" in err and "dropped 0" in err
    recorded = list(bag.read_bag(out))
    topic_of = {k: t for k, (t, _) in bag.camera_streams(["top"]).items()}
    assert sorted((m.topic, m.cdr) for m in recorded) == sorted((topic_of[k], c) for k, c in sent)
    assert [m.t_ns for m in recorded] == sorted(m.t_ns for m in recorded)

    # replay it back onto the keys and compare the bytes, in order
    received = []
    subs = [session.declare_subscriber(f"sockd/camera/top/{s}",
                                       lambda sample: received.append((str(sample.key_expr),
                                                                       sample.payload.to_bytes())))
            for s in ("image", "image/compressed", "camera_info")]
    replay = sockd("replay", str(out), "--rate", "20", "--connect", endpoint)
    rc, err = finish(replay)
    time.sleep(0.3)
    for sub in subs:
        sub.undeclare()
    assert rc == 0, err
    assert "sent 11 messages" in err
    expected = [(bag.default_key_for_topic(m.topic, m.msgtype), m.cdr) for m in recorded]
    assert len(received) == len(expected)
    for key in {k for k, _ in expected}:  # Zenoh keeps the order per key, not across keys
        assert [c for k, c in received if k == key] == [c for k, c in expected if k == key], key


def test_record_stops_on_sigint_and_duration_and_writes_no_empty_bag(hub, tmp_path, spawned):
    """Nothing published: it stops cleanly either way, says so, and leaves no bag (issue 17: an
    empty bag replays nothing)."""
    _, endpoint = hub
    proc = sockd("record", "--out", str(tmp_path / "a"), "--connect", endpoint, "--duration", "1")
    rc, err = finish(proc)
    assert rc == 1 and "no bag written" in err, err
    assert not (tmp_path / "a").exists()
    proc = sockd("record", "--out", str(tmp_path / "b"), "--connect", endpoint)
    spawned.append(proc)
    deadline = time.monotonic() + 15
    while "recording into" not in (proc.stderr.readline() or ""):
        assert time.monotonic() < deadline and proc.poll() is None, "record did not start"
    proc.send_signal(signal.SIGINT)
    rc, err = finish(proc)
    assert rc == 1 and "no message arrived on sockd/camera/top/image" in err, err
    assert "Traceback" not in err and not (tmp_path / "b").exists()


def _robot_bag(path, n=4):
    """A bag as a ROS 2 robot writes it: /camera/* topics, standard types, written by rosbags."""
    k = np.array([[60.0, 0, 20], [0, 60.0, 15], [0, 0, 1]])
    frames = _frames(n)
    t0 = frames[0][0] - 10_000_000
    msgs = [("/camera/camera_info", rosmsg.CAMERA_INFO_TYPE, t0,
             rosmsg.encode_camera_info(width_px=40, height_px=30, k=k, stamp_ns=t0))]
    for stamp, rgb in frames:
        msgs.append(("/camera/image_raw", rosmsg.IMAGE_TYPE, stamp, rosmsg.encode_image(rgb, stamp_ns=stamp)))
    bag.write_bag(path, msgs)
    return msgs


def test_replay_as_fast_as_consumed_waits_for_each_answer(hub, tmp_path):
    session, endpoint = hub
    msgs = _robot_bag(tmp_path / "robot")
    events = []
    lock = threading.Lock()
    answer_pub = session.declare_publisher(net.perception_key("top"))

    def consume(sample):
        frame = rosmsg.decode_image(sample.payload.to_bytes())
        with lock:
            events.append(("frame", frame.stamp_ns))
        time.sleep(0.2)  # a slow consumer: replay must wait rather than send the next frame
        with lock:
            events.append(("answer", frame.stamp_ns))
        answer_pub.put(json.dumps({"camera": "top", "stamp_ns": frame.stamp_ns, "socks": []}))

    sub = session.declare_subscriber(net.camera_image_key("top"), consume)
    replay = sockd("replay", str(tmp_path / "robot"), "--as-fast-as-consumed", "--wait-for-subscriber-s", "0.5",
                   "--connect", endpoint)  # nobody subscribes camera_info here: do not wait for it
    rc, err = finish(replay, timeout_s=30)
    sub.undeclare()
    assert rc == 0, err
    stamps = [bag.header_stamp_ns(cdr) for topic, _, _, cdr in msgs if topic == "/camera/image_raw"]
    assert events == [e for s in stamps for e in (("frame", s), ("answer", s))]
    assert "0 image(s) got no perception message" in err


def test_replay_without_answers_reports_unanswered_frames(hub, tmp_path):
    _, endpoint = hub
    _robot_bag(tmp_path / "robot", n=2)
    replay = sockd("replay", str(tmp_path / "robot"), "--as-fast-as-consumed", "--consume-timeout-s",
                   "0.3", "--wait-for-subscriber-s", "0.2", "--connect", endpoint)
    rc, err = finish(replay)
    assert rc == 1
    assert "2 image(s) got no perception message" in err
    assert "no subscriber on sockd/camera/top/camera_info" in err


@pytest.mark.parametrize("args, match", [
    (["missing.mcap"], "does not exist"),
    (["{bag}", "--map", "/nope=a/b"], "no topic /nope"),
    (["{bag}", "--topic", "/tf"], "has type tf2_msgs/msg/TFMessage"),
    (["{bag}", "--map", "no-equals"], "--map needs TOPIC=KEY"),
    (["{bag}", "--rate", "0"], "--rate must be > 0"),
])
def test_replay_refuses_bad_input_with_a_clear_error(tmp_path, capsys, args, match):
    from daemon.cli import main

    msgs = [("/camera/image_raw", rosmsg.IMAGE_TYPE, 5, rosmsg.encode_image(np.zeros((2, 2, 3), np.uint8))),
            ("/tf", "tf2_msgs/msg/TFMessage", 5, rosmsg.typestore().serialize_cdr(
                rosmsg.typestore().types["tf2_msgs/msg/TFMessage"](transforms=[]), "tf2_msgs/msg/TFMessage"))]
    bag.write_bag(tmp_path / "b", msgs)
    argv = ["replay", *[a.replace("{bag}", str(tmp_path / "b")) for a in args]]
    assert main(argv) == 2
    assert match in capsys.readouterr().err


def test_record_and_replay_use_the_daemon_config_keys_and_network(hub, tmp_path):
    session, endpoint = hub
    config = tmp_path / "config.toml"
    config.write_text(f'[network]\nlisten = ["{endpoint}"]\n'
                      '[cameras.head]\nimage_key = "head_camera/image_raw"\n')
    recorder = sockd("record", "--out", str(tmp_path / "head"), "--config", str(config))
    try:
        pub = session.declare_publisher("head_camera/image_raw")
        wait_matching(pub)
        stamp, rgb = _frames(1)[0]
        cdr = rosmsg.encode_image(rgb, stamp_ns=stamp)
        pub.put(cdr)
        time.sleep(0.5)
    finally:
        recorder.send_signal(signal.SIGINT)
        rc, err = finish(recorder)
    assert rc == 0, err
    assert [tuple(m)[::3] for m in bag.read_bag(tmp_path / "head")] == [("/sockd/head/image_raw", cdr)]

    answers = session.declare_publisher(net.perception_key("head"))
    seen = []

    def consume(sample):
        seen.append(sample.payload.to_bytes())
        answers.put(json.dumps({"stamp_ns": rosmsg.decode_image(seen[-1]).stamp_ns}))

    sub = session.declare_subscriber("head_camera/image_raw", consume)
    replay = sockd("replay", str(tmp_path / "head"), "--config", str(config), "--as-fast-as-consumed")
    rc, err = finish(replay)
    sub.undeclare()
    assert rc == 0, err
    assert seen == [cdr]
    bad = tmp_path / "bad.toml"
    bad.write_text('[cameras.top]\nimage_kee = "x"\n')
    rc, err = finish(sockd("replay", str(tmp_path / "head"), "--config", str(bad)))
    assert rc == 2 and "image_kee" in err


def test_consumed_replay_waits_once_for_camera_info_the_daemon_never_confirms(hub, tmp_path):
    session, endpoint = hub
    msgs = []
    k = np.array([[60.0, 0, 20], [0, 60.0, 15], [0, 0, 1]])
    for stamp, rgb in _frames(3):  # a CameraInfo with every image, as ROS 2 camera drivers send
        msgs.append(("/camera/camera_info", rosmsg.CAMERA_INFO_TYPE, stamp,
                     rosmsg.encode_camera_info(width_px=40, height_px=30, k=k, stamp_ns=stamp)))
        msgs.append(("/camera/image_raw", rosmsg.IMAGE_TYPE, stamp + 1, rosmsg.encode_image(rgb, stamp_ns=stamp)))
    bag.write_bag(tmp_path / "robot", msgs)
    asked = []

    def status(query):
        asked.append(time.monotonic())
        query.reply(net.REQUEST_STATUS_KEY, json.dumps({"cameras": {"top": {"camera_info": False}}}))

    queryable = session.declare_queryable(net.REQUEST_STATUS_KEY, status)
    answers = session.declare_publisher(net.perception_key("top"))
    sub = session.declare_subscriber(net.camera_image_key("top"), lambda s: answers.put(json.dumps(
        {"stamp_ns": rosmsg.decode_image(s.payload.to_bytes()).stamp_ns})))
    rc, err = finish(sockd("replay", str(tmp_path / "robot"), "--as-fast-as-consumed", "--consume-timeout-s",
                           "1", "--wait-for-subscriber-s", "0.5", "--connect", endpoint))
    sub.undeclare()
    queryable.undeclare()
    assert rc == 0, err
    assert err.count("did not report camera info for top within 1.0 s") == 1
    assert asked and asked[-1] - asked[0] < 1.5  # asked during the first CameraInfo only
    assert "0 image(s) got no perception message" in err


def test_replay_loops_until_interrupted(hub, tmp_path, spawned):
    session, endpoint = hub
    _robot_bag(tmp_path / "robot", n=3)
    seen = []
    sub = session.declare_subscriber(net.camera_image_key("top"), lambda s: seen.append(
        bag.header_stamp_ns(s.payload.to_bytes())))
    replay = sockd("replay", str(tmp_path / "robot"), "--loop", "--rate", "20", "--wait-for-subscriber-s", "0.5",
                   "--connect", endpoint)
    spawned.append(replay)
    deadline = time.monotonic() + 20
    while len(seen) < 7:
        assert time.monotonic() < deadline and replay.poll() is None, f"only {len(seen)} frames arrived"
        time.sleep(0.05)
    replay.send_signal(signal.SIGINT)
    rc, err = finish(replay)
    sub.undeclare()
    assert rc == 0, err
    passes = int(err.split(" in ")[-1].split(" pass")[0])
    assert passes >= 3
    stamps = sorted(set(seen))
    assert len(stamps) == 3 and seen[:6] == stamps + stamps  # each pass sends the bag in order
