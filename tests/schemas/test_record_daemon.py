"""A ROS 2 bag replayed into a running ``sockd daemon``: same frames, same perception messages.

The bag is written by rosbags from standard ROS 2 types (``sensor_msgs/msg/Image`` and
``CameraInfo`` on the topics a robot's camera driver uses, ``/camera/...``), replayed twice with
``--as-fast-as-consumed`` through one daemon; the perception messages of both passes must agree
in everything but the timing fields and the daemon's frame counter.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from daemon.cli.replay import comparable
from schemas import bag, net, rosmsg
from schemas.camera import TOP_HEIGHT_M
from tests.proc_helpers import finish, free_port, sock_world_frames, sockd, stop

pytestmark = [pytest.mark.network, pytest.mark.slow]

N_FRAMES = 3
T0_NS = 1_700_000_000_000_000_000


PX_PER_MM = 1.0  # the scale the socks are rendered at; the camera info below gives the daemon the same


def write_robot_bag(path, *, n_frames: int) -> list[int]:
    """Sock-world frames as a ROS 2 robot records them; returns the image stamps."""
    frames, _ = sock_world_frames(n_frames, px_per_mm=PX_PER_MM, seed=11)
    h, w = frames[0].shape[:2]
    fx = PX_PER_MM * 1000.0 * TOP_HEIGHT_M  # px/mm on the table = fx / camera height in mm
    k = np.array([[fx, 0, w / 2], [0, fx, h / 2], [0, 0, 1]])
    msgs = [("/camera/camera_info", rosmsg.CAMERA_INFO_TYPE, T0_NS,
             rosmsg.encode_camera_info(width_px=w, height_px=h, k=k, stamp_ns=T0_NS, frame_id="camera"))]
    stamps = []
    for i, rgb in enumerate(frames):
        stamp = T0_NS + (i + 1) * 100_000_000
        stamps.append(stamp)
        msgs.append(("/camera/image_raw", rosmsg.IMAGE_TYPE, stamp,
                     rosmsg.encode_image(rgb, stamp_ns=stamp, frame_id="camera", encoding="bgr8")))
    bag.write_bag(path, msgs)
    return stamps


@pytest.fixture
def running_daemon(tmp_path):
    if not _daemon_available():
        pytest.skip("sockd daemon is not part of this build (daemon.cli.daemon)")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = sockd("daemon", "--listen", endpoint, "--rerun", "off", "--no-inventory")
    try:
        deadline = time.monotonic() + 60
        while True:
            line = proc.stdout.readline()
            if "ready" in line:
                break
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"sockd daemon did not become ready:\n{line}{stop(proc)[1]}")
        yield endpoint
    finally:
        rc, err = stop(proc)
        assert rc == 0, err


def _daemon_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("daemon.cli.daemon") is not None


def test_replaying_a_robot_bag_twice_gives_the_same_perception(running_daemon, tmp_path):
    import zenoh

    stamps = write_robot_bag(tmp_path / "robot", n_frames=N_FRAMES)
    received: list[dict] = []
    lock = threading.Lock()

    def on_perception(sample):
        with lock:
            received.append(json.loads(sample.payload.to_bytes()))

    passes = []
    with zenoh.open(net.zenoh_config(connect=[running_daemon])) as session:
        sub = session.declare_subscriber(net.perception_key("top"), on_perception)
        try:
            for _ in range(2):
                with lock:
                    received.clear()
                replay = sockd("replay", str(tmp_path / "robot"), "--as-fast-as-consumed",
                               "--consume-timeout-s", "60", "--connect", running_daemon)
                rc, err = finish(replay, timeout_s=120)
                assert rc == 0, err
                time.sleep(0.2)
                with lock:
                    passes.append(list(received))
        finally:
            sub.undeclare()
    first, second = passes
    assert [m["stamp_ns"] for m in first] == stamps, "one perception message per replayed image"
    assert [m["stamp_ns"] for m in second] == stamps
    assert all(m["camera"] == "top" and m["image_size"] == [640, 480] for m in first)
    assert sum(len(m["socks"]) for m in first) >= N_FRAMES, "the daemon found no socks in the frames"
    assert [comparable(m) for m in first] == [comparable(m) for m in second]
