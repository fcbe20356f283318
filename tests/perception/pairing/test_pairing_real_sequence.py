"""Real socks shown one at a time: the daemon's handler, its inventory and a pair request.

A robot puts each sock at the same spot under the camera, the camera sees it, the sock is taken
away and the next one comes. The single-sock photographs (``dev/socks-colorful-sockNN-*``, same
NN = one pair) play those frames, a minute apart, through ``Daemon.feed`` (no Zenoh): the
inventory must keep six socks (never merge a sock with the one before it at the same spot), know
an unmoved sock in the next frame as itself, and a pair request must pair the mates seen minutes
apart. The segmentation is the library's photo path (the ``photo`` preset at the scale
``estimate_px_per_mm`` reads); the classifiers are left out (unknown state: pairable), so what
is tested is the inventory, the handler and the signatures on real photographs.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from daemon.node.config import parse_config
from daemon.node.inventory import Inventory
from daemon.node.pipeline import Perceiver, Stages
from daemon.node.service import Daemon
from daemon.perception.pairing.signature import sock_signature
from daemon.perception.segment.core import estimate_px_per_mm, segment_socks
from daemon.perception.segment.options import SegmentOptions
from daemon.training.real_data import real_socks_dir, where_looked
from schemas import net, rosmsg
from tests.daemon_fakes import FakeTransport


def real_socks_root() -> Path:
    root = real_socks_dir()
    if root is None:
        pytest.skip(f"real sock photographs not found (looked at {where_looked()})")
    return root


#: shown in this order, a minute apart, at about the same spot: every sock follows another
ORDER = ("sock12-20260102_201237", "sock14-20260102_201351", "sock15-20260102_201335",
         "sock12-20260102_201242", "sock14-20260102_201355", "sock15-20260102_201342")
#: working size of the photographs (long side, px): ~1.2-2.6 px/mm
LONG_SIDE_PX = 800
T0_S = 1_700_000_000


def _photo(folder: Path, name: str) -> np.ndarray:
    bgr = cv2.imread(str(folder / "dev" / f"socks-colorful-{name}.jpg"), cv2.IMREAD_COLOR)
    assert bgr is not None, name
    s = LONG_SIDE_PX / max(bgr.shape[:2])
    return np.ascontiguousarray(cv2.resize(bgr, None, fx=s, fy=s,
                                           interpolation=cv2.INTER_AREA)[:, :, ::-1])


def _segment(rgb, *, px_per_mm):
    # no CameraInfo: the photo path reads the scale from the socks themselves
    photo = SegmentOptions.preset("photo")
    ppm = estimate_px_per_mm(rgb, segment_options=photo)
    return segment_socks(rgb, px_per_mm=ppm, options=photo)


def _frame(rgb, t_s):
    return ("frame", "top", "compressed",
            rosmsg.encode_compressed_image(rgb, stamp_ns=int(t_s * 1e9)))


def test_real_socks_one_at_a_time_pair_with_their_mates(tmp_path):
    folder = real_socks_root()
    config = parse_config({"inventory": {"add_interval_s": 0.0}})
    perceiver = Perceiver(Stages(segment=_segment, signature=sock_signature),
                          lazy_signatures=True)
    transport = FakeTransport()
    with Inventory(tmp_path / "inventory.sqlite") as inv:
        daemon = Daemon(config, perceiver, transport, inventory=inv)
        sock_of = {}  # inventory id -> sockNN of the photograph's main region
        for k, name in enumerate(ORDER):
            rgb = _photo(folder, name)
            daemon.feed([_frame(rgb, T0_S + 60.0 * k)])
            if k == 0:
                daemon.feed([_frame(rgb, T0_S + 1.0)])  # the same sock, unmoved, a second later
            msg = transport.on(net.perception_key("top"))[-1]
            main = max(msg["socks"], key=lambda s: s["area_px"])
            rec = min(inv.list_socks(), key=lambda r: np.hypot(r.px[0] - main["centroid_px"][0],
                                                               r.px[1] - main["centroid_px"][1])
                      if r.last_seen_s == msg["received_ns"] / 1e9 else np.inf)
            assert rec.id not in sock_of, f"{name} was merged with {sock_of[rec.id]}"
            sock_of[rec.id] = name.split("-")[0]
        assert daemon.status()["internal_errors"] == 0
        recs = {r.id: r for r in inv.list_socks()}
        first = next(i for i, n in sock_of.items() if n == "sock12")
        assert recs[first].n_sightings == 2, "an unmoved sock was not known as itself"
        assert all(r.scale_calibrated is False for r in recs.values())
        (reply,) = daemon.feed([("request", net.REQUEST_PAIR_KEY,
                                 json.dumps({"scope": "inventory"}).encode())])
    body = json.loads(reply.payload)
    assert reply.ok, body
    pairs = {tuple(p["sock_ids"]) for p in body["pairs"]}
    named = sorted(tuple(sorted((sock_of.get(a), sock_of.get(b)))) for a, b in pairs)
    # every true pair found, and nothing else paired (other regions: floor glare, fragments)
    assert named == [("sock12", "sock12"), ("sock14", "sock14"), ("sock15", "sock15")], named
