"""Shared-memory image publisher: frames arrive intact on loopback; an exhausted pool falls back
to a plain put (counted)."""

import socket
import threading
import time

import pytest
import zenoh

from daemon.node.zenoh_io import ShmImagePublisher, shm_image_publisher  # noqa: E402
from schemas import net  # noqa: E402


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture()
def two_sessions():
    endpoint = _free_endpoint()
    a = zenoh.open(net.zenoh_config(listen=[endpoint]))
    try:
        b = zenoh.open(net.zenoh_config(connect=[endpoint]))
        try:
            yield a, b
        finally:
            b.close()
    finally:
        a.close()


def _receive(sub_session, key, n):
    got, done = [], threading.Event()

    def on_sample(sample):
        got.append(sample.payload.to_bytes())
        if len(got) >= n:
            done.set()

    return sub_session.declare_subscriber(key, on_sample), got, done


def _wait_matching(pub, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not pub.matching_status.matching:
        assert time.monotonic() < deadline, "the subscriber never matched"
        time.sleep(0.02)


# a pool smaller than a frame: every put falls back
@pytest.mark.parametrize("pool_bytes, expect_fallbacks", [(16 * 1024 * 1024, 0), (256 * 1024, 3)])
def test_shm_publisher_delivers_frames(two_sessions, pool_bytes, expect_fallbacks):
    a, b = two_sessions
    key = "sockd/test/shm/image"
    sub, got, done = _receive(a, key, 3)
    pub = ShmImagePublisher(b, key, pool_bytes=pool_bytes)
    try:
        _wait_matching(pub)
        frames = [bytes([i]) * 1_000_000 + b"end" for i in range(3)]
        for i, frame in enumerate(frames):
            pub.put(bytearray(frame) if i == 1 else frame)  # bytes-like of either kind
            time.sleep(0.05)
        assert done.wait(10.0), f"got {len(got)} of 3 frames"
        assert got == frames
        assert pub.fallbacks == expect_fallbacks
    finally:
        pub.undeclare()
        sub.undeclare()


def test_shm_image_publisher_factory_and_bad_pool(two_sessions):
    _, b = two_sessions
    pub = shm_image_publisher(b, "sockd/test/shm/other")
    try:
        assert isinstance(pub, ShmImagePublisher)
    finally:
        pub.undeclare()
    with pytest.raises(ValueError, match="pool_bytes"):
        ShmImagePublisher(b, "sockd/test/shm/bad", pool_bytes=0)
