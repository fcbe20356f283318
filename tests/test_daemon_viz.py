"""Rerun logging: the .rrd written in save mode holds every documented entity; drops never block."""

import time

import numpy as np
import pytest

from daemon.node.config import parse_config
from daemon.node.pipeline import SockAnalysis
from daemon.node.service import Daemon
from daemon.node.viz import Viz, frame_heat, response_heat, viewer_url
from daemon.perception.types import SockFit
from schemas import rosmsg
from tests.daemon_fakes import FakeGrid, FakeTransport, fake_perceiver, scene

K = np.array([[600.0, 0.0, 159.5], [0.0, 600.0, 119.5], [0.0, 0.0, 1.0]])


def _entities(path):
    from rerun.chunk import RrdReader

    return {str(chunk.entity_path) for chunk in RrdReader(path).stream()}


def test_save_mode_writes_every_entity_to_the_rrd(tmp_path):
    path = tmp_path / "run" / "sockd.rrd"
    cfg = parse_config({"rerun": {"mode": "save", "rrd_path": str(path), "max_rate_hz": 1000.0}})
    viz = Viz(cfg.rerun, cameras=["top"]).start()
    daemon = Daemon(cfg, fake_perceiver(), FakeTransport(), viz=viz)
    img = scene(width=320, height=240)
    daemon.feed([("info", "top", rosmsg.encode_camera_info(width_px=320, height_px=240, k=K)),
                 ("frame", "top", "image", rosmsg.encode_image(img, stamp_ns=1_000_000_000))])
    deadline = time.monotonic() + 10
    while viz.stats()["logged"] < 1:
        assert time.monotonic() < deadline, viz.stats()
        time.sleep(0.02)
    daemon.feed([("request", "sockd/request/pair", b'{"method": "greedy"}')])
    viz.close()
    assert viz.stats()["errors"] == 0
    entities = _entities(path)
    base = "/cameras/top/image"
    expected = {base, f"{base}/contours", f"{base}/model", f"{base}/landmarks", f"{base}/approach",
                f"{base}/grasps", f"{base}/pairs", f"{base}/masks", f"{base}/responses",
                "/cameras/top/classification", "/timings/top/total", "/timings/top/segment"}
    assert expected <= entities, sorted(expected - entities)
    from rerun.chunk import RrdReader

    assert len(list(RrdReader(path).blueprints())) >= 1, "no blueprint in the recording"


def test_submit_never_blocks_and_counts_drops():
    cfg = parse_config({"rerun": {"mode": "save", "rrd_path": "unused.rrd", "queue_size": 1,
                                  "max_rate_hz": 1000.0}})
    viz = Viz(cfg.rerun, cameras=["top"])
    viz._thread = object()  # pretend started, with no consumer: the queue fills at once
    kw = dict(camera="top", seq=0, rgb=np.zeros((4, 4, 3), np.uint8), result=None, message={}, grasps={})
    t0 = time.perf_counter()
    accepted = [viz.submit(**kw) for _ in range(50)]
    assert time.perf_counter() - t0 < 0.1
    assert accepted[0] and not any(accepted[1:])
    assert viz.stats()["dropped"] == 49


def test_rate_limit_drops_frames_over_max_rate():
    cfg = parse_config({"rerun": {"mode": "save", "rrd_path": "unused.rrd", "queue_size": 100,
                                  "max_rate_hz": 1.0}})
    viz = Viz(cfg.rerun, cameras=["top"])
    viz._thread = object()
    kw = dict(camera="top", seq=0, rgb=np.zeros((4, 4, 3), np.uint8), result=None, message={}, grasps={})
    assert [viz.submit(**kw) for _ in range(3)] == [True, False, False]


def test_off_mode_starts_nothing():
    viz = Viz(parse_config({}).rerun, cameras=["top"]).start()
    assert viz._thread is None and viz._rec is None
    assert viz.submit(camera="top", seq=0, rgb=None, result=None, message={}, grasps={}) is False
    viz.close()


@pytest.mark.parametrize("web, grpc, expected", [
    (9090, 9876, "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy")])
def test_viewer_url_form(web, grpc, expected):
    assert viewer_url(web_port=web, grpc_port=grpc) == expected


def test_response_heat_takes_the_fitted_configurations_cellwise_maximum():
    a = np.array([[0.1, 0.9], [0.2, 0.0]])
    b = np.array([[0.5, 0.1], [0.3, 1.4]])
    other = np.array([[1.0, 1.0], [1.0, 1.0]])
    analysis = SockAnalysis(id="s", region=None, fit=SockFit(ok=True, mode="sideways"),
                            responses={"sideways.opening": FakeGrid(a, (10.0, 20.0), 4.0),
                                       "sideways.toe": FakeGrid(b, (10.0, 20.0), 4.0),
                                       "heel.opening": FakeGrid(other, (10.0, 20.0), 4.0)})
    values, origin, cell = response_heat(analysis)
    np.testing.assert_allclose(values, [[0.5, 0.9], [0.3, 1.0]])  # clipped to [0, 1]
    assert origin == (10.0, 20.0) and cell == 4.0
    assert response_heat(SockAnalysis(id="s", region=None)) is None


def test_frame_heat_pastes_each_sock_grid_at_its_place():
    a = SockAnalysis(id="a", region=None, fit=SockFit(ok=True, mode="sideways"),
                     responses={"sideways.opening": FakeGrid(np.array([[0.2, 0.8]]), (12.0, 4.0), 8.0)})
    b = SockAnalysis(id="b", region=None, fit=SockFit(ok=True, mode="sideways"),
                     responses={"sideways.toe": FakeGrid(np.array([[0.6], [0.3]]), (20.0, 4.0), 8.0)})
    values, cell = frame_heat([a, b], shape_hw=(20, 30))
    assert cell == 8.0 and values.shape == (3, 4)
    expected = np.zeros((3, 4))
    expected[0, 1] = 0.2          # centre (12, 4) -> cell (0, 1)
    expected[0, 2] = 0.8          # (20, 4) -> (0, 2): max(0.8, b's 0.6)
    expected[1, 2] = 0.3          # (20, 12) -> (1, 2)
    np.testing.assert_allclose(values, expected)
    assert frame_heat([SockAnalysis(id="c", region=None)], shape_hw=(20, 30)) is None


PROC_NET_TCP = """  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode
   0: 0100007F:2694 00000000:0000 0A 00000000:00000000 00:00000000 00000000     0        0 1 1 0 100 0 0 10 0
   1: 0100007F:2694 0100007F:C350 01 00000000:00000000 00:00000000 00000000     0        0 2 1 0 20 4 30 10 -1
   2: 0100007F:C350 0100007F:2694 01 00000000:00000000 00:00000000 00000000     0        0 3 1 0 20 4 30 10 -1
   3: 0100007F:2694 0100007F:C351 06 00000000:00000000 00:00000000 00000000     0        0 4 1 0 20 4 30 10 -1
"""


def test_established_connections_counts_only_established_ones_on_the_local_port():
    # 0x2694 = 9876: one listening socket (0A), one established (01), one in TIME_WAIT (06);
    # line 2 is the client side of the connection (local port 0xC350)
    from daemon.node.viz import established_connections

    assert established_connections(PROC_NET_TCP, local_port=9876) == 1
    assert established_connections(PROC_NET_TCP, local_port=50000) == 1
    assert established_connections(PROC_NET_TCP, local_port=1234) == 0


def test_serve_mode_logs_only_while_a_viewer_is_connected():
    import socket

    from tests.proc_helpers import free_port

    grpc, web = free_port(), free_port()
    cfg = parse_config({"rerun": {"mode": "serve", "grpc_port": grpc, "web_port": web, "max_rate_hz": 1000.0}})
    viz = Viz(cfg.rerun, cameras=["top"]).start()
    try:
        daemon = Daemon(cfg, fake_perceiver(), FakeTransport(), viz=viz)
        img = rosmsg.encode_image(scene(width=320, height=240))
        daemon.feed([("frame", "top", "image", img)])
        assert viz.stats()["skipped_no_viewer"] == 1 and viz.stats()["logged"] == 0
        with socket.create_connection(("127.0.0.1", grpc), timeout=5):  # a viewer's connection
            time.sleep(VIEWER_WAIT_S)
            daemon.feed([("frame", "top", "image", img)])
            deadline = time.monotonic() + 10
            while viz.stats()["logged"] < 1:
                assert time.monotonic() < deadline, viz.stats()
                time.sleep(0.02)
        assert viz.stats()["skipped_no_viewer"] == 1
    finally:
        viz.close()


VIEWER_WAIT_S = 0.6  # > daemon.node.viz.VIEWER_CHECK_S
