"""schemas.bag: rosbag2/MCAP writing and reading, topic-to-key mapping (no network)."""

from __future__ import annotations

import numpy as np
import pytest

from schemas import bag, rosmsg
from schemas.bag import BagError, TopicInfo


def _frames(n, *, h=24, w=32, t0_ns=1_700_000_000_000_000_000):
    rng = np.random.default_rng(7)
    k = np.array([[100.0, 0, w / 2], [0, 100.0, h / 2], [0, 0, 1]])
    msgs = [("/camera/camera_info", rosmsg.CAMERA_INFO_TYPE, t0_ns,
             rosmsg.encode_camera_info(width_px=w, height_px=h, k=k, stamp_ns=t0_ns))]
    for i in range(n):
        stamp = t0_ns + (i + 1) * 33_000_000
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        msgs.append(("/camera/image_raw", rosmsg.IMAGE_TYPE, stamp, rosmsg.encode_image(rgb, stamp_ns=stamp)))
    return msgs


def test_written_bag_reads_back_in_order_with_raw_cdr(tmp_path):
    msgs = _frames(4)
    counts = bag.write_bag(tmp_path / "run.mcap", msgs)
    assert counts == {"/camera/camera_info": 1, "/camera/image_raw": 4}
    assert (tmp_path / "run.mcap" / "metadata.yaml").exists()
    got = [tuple(m) for m in bag.read_bag(tmp_path / "run.mcap")]
    assert got == [tuple(m) for m in msgs]
    # the single storage file reads the same
    mcap_file = next((tmp_path / "run.mcap").glob("*.mcap"))
    assert [tuple(m) for m in bag.read_bag(mcap_file)] == got
    topics = bag.bag_topics(tmp_path / "run.mcap")
    assert topics["/camera/image_raw"] == TopicInfo("/camera/image_raw", rosmsg.IMAGE_TYPE, 4, "cdr")


def test_bag_is_readable_by_rosbags_with_standard_types(tmp_path):
    from rosbags.rosbag2 import Reader

    msgs = _frames(2, h=12, w=20)
    bag.write_bag(tmp_path / "b", msgs)
    with Reader(tmp_path / "b") as reader:
        assert reader.message_count == 3
        decoded = [rosmsg.typestore().deserialize_cdr(raw, conn.msgtype)
                   for conn, _, raw in reader.messages()]
    assert decoded[0].width == 20 and decoded[0].k[0] == 100.0
    assert decoded[1].encoding == "rgb8" and decoded[1].height == 12
    frame = rosmsg.decode_image(msgs[1][3])
    np.testing.assert_array_equal(np.asarray(decoded[1].data).reshape(12, 20, 3), frame.rgb)


def test_read_bag_selects_topics_and_names_missing_ones(tmp_path):
    bag.write_bag(tmp_path / "b", _frames(2))
    only = list(bag.read_bag(tmp_path / "b", topics=["/camera/image_raw"]))
    assert [m.topic for m in only] == ["/camera/image_raw"] * 2
    assert list(bag.read_bag(tmp_path / "b", topics=[])) == []
    with pytest.raises(BagError, match="no topic /nope.*it has /camera/camera_info") as err:
        list(bag.read_bag(tmp_path / "b", topics=["/nope"]))
    assert err.value.code == "E_TOPIC"


@pytest.mark.parametrize("name, content, match", [
    ("missing.mcap", None, "does not exist"),
    ("old.bag", b"#ROSBAG V2.0\n", "ROS 1 bag"),
    ("notes.txt", b"hello", "unknown bag storage '.txt'"),
    ("garbage.mcap", b"not an mcap file at all, just text" * 3, "cannot open bag"),
])
def test_unreadable_bags_give_clear_errors(tmp_path, name, content, match):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(BagError, match=match):
        list(bag.read_bag(path))


def test_folder_without_metadata_is_not_a_bag(tmp_path):
    with pytest.raises(BagError, match="without metadata.yaml") as err:
        bag.bag_topics(tmp_path)
    assert err.value.code == "E_STORAGE"


def test_recorder_writes_by_key_and_refuses_existing_bag(tmp_path):
    streams = bag.camera_streams(["top", "side"])
    assert streams["sockd/camera/top/image"] == ("/sockd/top/image_raw", rosmsg.IMAGE_TYPE)
    assert streams["sockd/camera/side/image/compressed"] == (
        "/sockd/side/image_raw/compressed", rosmsg.COMPRESSED_IMAGE_TYPE)
    assert streams["sockd/camera/top/camera_info"] == ("/sockd/top/camera_info", rosmsg.CAMERA_INFO_TYPE)
    cdr = rosmsg.encode_compressed_image(np.zeros((8, 8, 3), np.uint8), stamp_ns=5)
    with bag.BagRecorder(tmp_path / "r.mcap", streams) as rec:
        rec.write_key("sockd/camera/side/image/compressed", cdr, t_ns=9)
        with pytest.raises(KeyError, match="not recorded"):
            rec.write_key("sockd/camera/front/image", cdr, t_ns=9)
    assert rec.counts["/sockd/side/image_raw/compressed"] == 1
    assert [tuple(m) for m in bag.read_bag(tmp_path / "r.mcap")] == [
        ("/sockd/side/image_raw/compressed", rosmsg.COMPRESSED_IMAGE_TYPE, 9, cdr)]
    with pytest.raises(BagError, match="exists already") as err:
        bag.BagRecorder(tmp_path / "r.mcap", streams)
    assert err.value.code == "E_EXISTS"
    with pytest.raises(ValueError, match="not a standard ROS 2 type"):
        bag.BagRecorder(tmp_path / "x", {"k": ("/t", "my_pkg/msg/Thing")})


def test_header_stamp_is_read_without_decoding():
    stamp = 1_234_567_890_123_456_789
    rgb = np.zeros((4, 6, 3), np.uint8)
    for cdr in (rosmsg.encode_image(rgb, stamp_ns=stamp),
                rosmsg.encode_compressed_image(rgb, stamp_ns=stamp, fmt="png"),
                rosmsg.encode_camera_info(width_px=6, height_px=4, k=np.eye(3), stamp_ns=stamp)):
        assert bag.header_stamp_ns(cdr) == stamp
    with pytest.raises(BagError, match="too short"):
        bag.header_stamp_ns(b"\x00\x01\x00")


def _infos(**topic_types):
    return {t: TopicInfo(t, m, 1, "cdr") for t, m in topic_types.items()}


IMG, CMP, INFO = rosmsg.IMAGE_TYPE, rosmsg.COMPRESSED_IMAGE_TYPE, rosmsg.CAMERA_INFO_TYPE


def test_replay_mapping_of_sockd_topics_keeps_camera_names():
    topics = {"/sockd/top/image_raw": IMG, "/sockd/side/image_raw/compressed": CMP,
              "/sockd/side/camera_info": INFO, "/rosout": "rcl_interfaces/msg/Log"}
    mapping = bag.replay_mapping({t: TopicInfo(t, m, 1, "cdr") for t, m in topics.items()})
    assert mapping == {"/sockd/top/image_raw": "sockd/camera/top/image",
                       "/sockd/side/image_raw/compressed": "sockd/camera/side/image/compressed",
                       "/sockd/side/camera_info": "sockd/camera/side/camera_info"}


def test_replay_mapping_of_a_robot_bag():
    one_camera = {"/camera/image_raw": IMG, "/camera/image_raw/compressed": CMP,
                  "/camera/camera_info": INFO, "/tf": "tf2_msgs/msg/TFMessage"}
    infos = {t: TopicInfo(t, m, 1, "cdr") for t, m in one_camera.items()}
    assert bag.replay_mapping(infos) == {
        "/camera/camera_info": "sockd/camera/top/camera_info",
        "/camera/image_raw": "sockd/camera/top/image",
        "/camera/image_raw/compressed": "sockd/camera/top/image/compressed"}
    assert bag.replay_mapping(infos, camera="wrist", only=["/camera/image_raw"]) == {
        "/camera/image_raw": "sockd/camera/wrist/image"}
    two = {t: TopicInfo(t, IMG, 1, "cdr") for t in ("/left/image_raw", "/right/image_raw")}
    assert bag.replay_mapping(two) == {"/left/image_raw": "sockd/camera/left/image",
                                       "/right/image_raw": "sockd/camera/right/image"}
    with pytest.raises(BagError, match="same key") as err:
        bag.replay_mapping(two, camera="top")
    assert err.value.code == "E_KEY"
    assert bag.replay_mapping(two, overrides={"/left/image_raw": "robot/cam/a"}) == {
        "/left/image_raw": "robot/cam/a", "/right/image_raw": "sockd/camera/top/image"}


@pytest.mark.parametrize("kwargs, code, match", [
    ({"overrides": {"/missing": "a/b"}}, "E_TOPIC", "no topic /missing"),
    ({"only": ["/tf"]}, "E_MSGTYPE", "tf2_msgs/msg/TFMessage"),
    ({"overrides": {"/camera/image_raw": "/bad/key"}}, "E_KEY", "not a Zenoh key"),
    ({"overrides": {"/camera/image_raw": "sockd/**"}}, "E_KEY", "wildcards"),
])
def test_replay_mapping_errors(kwargs, code, match):
    infos = _infos(**{"/camera/image_raw": IMG, "/tf": "tf2_msgs/msg/TFMessage"})
    with pytest.raises(BagError, match=match) as err:
        bag.replay_mapping(infos, **kwargs)
    assert err.value.code == code


def test_replay_mapping_without_camera_topics():
    with pytest.raises(BagError, match="no Image, CompressedImage or CameraInfo topic.*/tf") as err:
        bag.replay_mapping(_infos(**{"/tf": "tf2_msgs/msg/TFMessage"}))
    assert err.value.code == "E_NO_CAMERA"


def test_topic_camera_prefix_strips_stream_segments():
    assert bag.topic_camera_prefix("/camera/image_raw/compressed") == "/camera"
    assert bag.topic_camera_prefix("/head/rgb/image_rect_color") == "/head"
    assert bag.topic_camera_prefix("/sockd/top/camera_info") == "/sockd/top"
    assert bag.camera_topic("top", "compressed") == "/sockd/top/image_raw/compressed"
    with pytest.raises(ValueError, match="one non-empty topic segment"):
        bag.camera_topic("a/b", "image")


def test_configured_camera_keys_replace_the_defaults():
    own = {"head": {"image": "head_camera/image_raw", "compressed": "head_camera/image_raw/compressed",
                    "camera_info": "head_camera/camera_info"}}
    streams = bag.camera_streams(["head", "top"], camera_keys=own)
    assert streams["head_camera/image_raw"] == ("/sockd/head/image_raw", IMG)
    assert streams["sockd/camera/top/camera_info"] == ("/sockd/top/camera_info", INFO)
    infos = _infos(**{"/sockd/head/image_raw": IMG, "/sockd/top/image_raw": IMG, "/camera/camera_info": INFO})
    assert bag.replay_mapping(infos, camera_keys=own, overrides={"/camera/camera_info": "x/info"}) == {
        "/sockd/head/image_raw": "head_camera/image_raw", "/sockd/top/image_raw": "sockd/camera/top/image",
        "/camera/camera_info": "x/info"}
    robot = _infos(**{"/camera/image_raw": IMG})
    assert bag.replay_mapping(robot, camera="head", camera_keys=own) == {
        "/camera/image_raw": "head_camera/image_raw"}


def test_comparable_drops_only_what_varies_between_replays():
    from daemon.cli.replay import comparable

    msg = {"schema": "s", "camera": "top", "seq": 7, "stamp_ns": 5, "received_ns": 99,
           "timings_ms": {"total": 3.0}, "socks": [{"id": "top-7-0", "mode": "sideways"}]}
    later = {**msg, "seq": 12, "received_ns": 120, "timings_ms": {"total": 4.0},
             "socks": [{"id": "top-12-0", "mode": "sideways"}]}
    assert comparable(msg) == comparable(later) == {
        "schema": "s", "camera": "top", "stamp_ns": 5, "socks": [{"id": "top-#-0", "mode": "sideways"}]}
    assert comparable(msg) != comparable({**later, "stamp_ns": 6})
    assert comparable(msg) != comparable({**later, "socks": [{"id": "top-12-0", "mode": "bunched"}]})


def test_a_humble_style_sqlite3_bag_reads_like_mcap(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    msgs = _frames(2)
    with Writer(tmp_path / "humble", version=8, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = {}
        for topic, msgtype, t_ns, cdr in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=rosmsg.typestore())
            writer.write(conns[topic], t_ns, cdr)
    assert [tuple(m) for m in bag.read_bag(tmp_path / "humble")] == [tuple(m) for m in msgs]
    db3 = next((tmp_path / "humble").glob("*.db3"))
    assert [m.t_ns for m in bag.read_bag(db3)] == [m[2] for m in msgs]
    assert bag.replay_mapping(bag.bag_topics(tmp_path / "humble")) == {
        "/camera/camera_info": "sockd/camera/top/camera_info", "/camera/image_raw": "sockd/camera/top/image"}


def test_replay_mapping_leaves_out_empty_topics_unless_named():
    infos = {"/sockd/top/image_raw": TopicInfo("/sockd/top/image_raw", IMG, 5, "cdr"),
             "/sockd/top/camera_info": TopicInfo("/sockd/top/camera_info", INFO, 0, "cdr")}
    assert bag.replay_mapping(infos) == {"/sockd/top/image_raw": "sockd/camera/top/image"}
    assert bag.replay_mapping(infos, only=["/sockd/top/camera_info"]) == {
        "/sockd/top/camera_info": "sockd/camera/top/camera_info"}


class _Payload:
    def __init__(self, data):
        self._data = data

    def to_bytes(self):
        return self._data


class _Sample:
    def __init__(self, key, data):
        self.key_expr, self.payload = key, _Payload(data)


def test_recording_queue_is_bounded_in_bytes_and_finishes_after_a_disk_error(tmp_path):
    import threading
    import time

    from daemon.cli.record import _Recording

    gate = threading.Event()

    class SlowDisk:
        path = tmp_path / "x"

        def __init__(self):
            self.written = []

        def write_key(self, key, cdr, *, t_ns):
            gate.wait(10)
            if len(self.written) == 2:
                raise OSError("disk full")
            self.written.append(cdr)

    disk = SlowDisk()
    rec = _Recording(disk, queue_bytes=250)
    rec.on_sample(_Sample("k", bytes([0]) * 100))
    deadline = time.monotonic() + 10
    while not rec.queue.empty():  # the writer has taken the first message and waits on the disk
        assert time.monotonic() < deadline
        time.sleep(0.01)
    for i in range(1, 6):  # 250 bytes hold two more messages of 100 bytes: three are dropped
        rec.on_sample(_Sample("k", bytes([i]) * 100))
    assert rec.dropped == 3
    gate.set()
    while rec.write_error is None:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    rec.on_sample(_Sample("k", b"late"))  # after the error everything is dropped, nothing blocks
    assert rec.dropped == 4
    rec.finish(timeout_s=5)
    assert [c[0] for c in disk.written] == [0, 1] and isinstance(rec.write_error, OSError)
