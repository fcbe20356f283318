"""The daemon with the real perception stages on a synthetic sock-world frame."""

import numpy as np
import pytest

from daemon.node.config import parse_config
from daemon.node.pipeline import Perceiver
from daemon.node.service import Daemon
from schemas import net, rosmsg, wire
from tests.daemon_fakes import FakeTransport

W, H = 640, 480
PX_PER_MM = 1.0


@pytest.fixture(scope="module")
def frame():
    from bench.daemon_bench import synthetic_frame

    return synthetic_frame(1, seed=0, size_wh=(W, H), px_per_mm=PX_PER_MM)[0]


def test_real_pipeline_output_follows_the_schema(frame):
    cfg = parse_config({"inventory": {"enabled": False}})
    perceiver = Perceiver.from_config(cfg.perception)
    transport = FakeTransport()
    daemon = Daemon(cfg, perceiver, transport)
    k = np.array([[1000.0 * PX_PER_MM, 0, (W - 1) / 2], [0, 1000.0 * PX_PER_MM, (H - 1) / 2], [0, 0, 1]])
    daemon.feed([("info", "top", rosmsg.encode_camera_info(width_px=W, height_px=H, k=k)),
                 ("frame", "top", "image", rosmsg.encode_image(frame, stamp_ns=42))])
    assert daemon.status()["internal_errors"] == 0
    (msg,) = transport.on(net.perception_key("top"))
    wire.validate("perception", msg)
    assert msg["stamp_ns"] == 42 and msg["calibrated"]
    assert msg["px_per_mm"] == pytest.approx(PX_PER_MM)
    assert len(msg["socks"]) >= 1
    sock = max(msg["socks"], key=lambda s: s["area_px"])
    # a rendered adult sock is 150-400 mm long
    assert 100.0 < sock["size_mm"] < 450.0, sock["size_mm"]
    if "fit" not in perceiver.degraded or perceiver.degraded["fit"].startswith("shape only"):
        assert sock["mode"] is not None
        lm = [v for v in sock["landmarks"].values() if v is not None]
        assert lm, "the fit gave no landmark"
        for v in lm:
            assert 0 <= v["px"][0] < W and 0 <= v["px"][1] < H
            assert v["table_m"] is not None
    wire.validate("grasp", transport.on(net.grasp_key("top"))[0])
