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
from tests.proc_helpers import late_viewer_entities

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


def _late_viewer_entities(viz, path) -> set[str]:
    return late_viewer_entities(viz.grpc_url, path)


def test_serve_mode_keeps_history_for_a_viewer_that_connects_late(tmp_path):
    cfg = parse_config({"rerun": {"mode": "serve", "grpc_port": 0, "web_port": 0, "max_rate_hz": 1000.0,
                                  "server_memory_limit": "64MiB"}})
    viz = Viz(cfg.rerun, cameras=["top"]).start()
    try:
        assert viz.url.startswith("http://127.0.0.1:")
        daemon = Daemon(cfg, fake_perceiver(), FakeTransport(), viz=viz)
        daemon.feed([("frame", "top", "image", rosmsg.encode_image(scene(width=320, height=240)))])
        deadline = time.monotonic() + 10
        while viz.stats()["logged"] < 1:  # logged with no viewer connected
            assert time.monotonic() < deadline, viz.stats()
            time.sleep(0.02)
        entities = _late_viewer_entities(viz, tmp_path / "late.rrd")
        assert {"/cameras/top/image", "/cameras/top/image/contours", "/cameras/top/classification"} <= entities
    finally:
        viz.close()


def test_a_rerun_port_in_use_is_a_clear_error():
    import socket

    from daemon.node.viz import VizError

    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        port = blocker.getsockname()[1]
        for key, words in (("grpc_port", "gRPC port"), ("web_port", "web viewer port")):
            cfg = parse_config({"rerun": {"mode": "serve", "grpc_port": 0, "web_port": 0, key: port}})
            with pytest.raises(VizError, match=f"Rerun {words} 127.0.0.1:{port} is in use.*--rerun off"):
                Viz(cfg.rerun, cameras=["top"]).start()


def test_the_robot_logs_its_work_cell_into_the_daemons_recording(tmp_path):
    """The simulator's CellView joins the daemon's live recording (the ids its status gives), as a
    real robot would; a late viewer gets the camera frames and the 3-D cell in one recording."""
    from rerun.chunk import RrdReader

    from daemon.node import viz as viz_module
    from primitives import DEFAULT_WORKSPACE
    from sim.cell import view as cell_view
    from sim.cell.bullet import TABLE_HALF_EXTENTS_M, CameraSpec

    assert cell_view.APPLICATION_ID == viz_module.APPLICATION_ID
    cfg = parse_config({"rerun": {"mode": "serve", "grpc_port": 0, "web_port": 0, "max_rate_hz": 1000.0}})
    viz = Viz(cfg.rerun, cameras=["top"]).start()
    try:
        stats = viz.stats()
        assert stats["grpc_url"].startswith("rerun+http://127.0.0.1:") and stats["recording_id"]
        daemon = Daemon(cfg, fake_perceiver(), FakeTransport(), viz=viz)
        daemon.feed([("frame", "top", "image", rosmsg.encode_image(scene(width=320, height=240)))])
        cell = cell_view.CellView(grpc_url=stats["grpc_url"], recording_id=stats["recording_id"])
        cell.fixtures(table_half_extents_m=TABLE_HALF_EXTENTS_M, workspace=DEFAULT_WORKSPACE, camera_spec=CameraSpec())
        cell.grippers({"left": (0.1, 0.2, 0.3)}, paths_m={"left": [(0, 0, 0.3), (0.1, 0.2, 0.3)]})
        cell.close()
        deadline = time.monotonic() + 10
        while viz.stats()["logged"] < 1:
            assert time.monotonic() < deadline, viz.stats()
            time.sleep(0.02)
        entities = _late_viewer_entities(viz, tmp_path / "late.rrd")
        assert {"/world/table", "/world/dowel", "/world/bin", "/world/cameras/top", "/world/grippers/left",
                "/world/grippers/left/path", "/cameras/top/image", "/legend"} <= entities, sorted(entities)
        assert len(list(RrdReader(tmp_path / "late.rrd").recordings())) == 1
    finally:
        viz.close()


def test_classification_text_and_short_labels():
    from daemon.node.viz import short_label, sock_class, socks_markdown

    base = {"landmarks": {"opening": {"confidence": 0.91}, "toe": None}, "inside_out_p": 0.9, "bunched_p": 0.1,
            "size_mm": 241.0}
    socks = [{**base, "id": "top-7-0", "inside_out": True, "mode": "sideways"},
             {**base, "id": "top-7-1", "inside_out": False, "mode": "bunched"},
             {**base, "id": "top-7-2", "inside_out": False, "mode": "heel_up"},
             {**base, "id": "top-7-3", "inside_out": None, "mode": None}]
    assert [sock_class(s) for s in socks] == ["inside out", "bunched", "flat", "unsure"]
    assert short_label(socks[0]) == "0 inside out"
    text = socks_markdown(7, socks)
    assert text.startswith("**frame 7: 4 socks** — 1 inside out, 1 bunched, 1 flat, 1 unsure")
    assert "| 2 | flat | heel_up | 0.90 | 0.10 | 241 | opening 0.91 |" in text
