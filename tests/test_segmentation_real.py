"""Real photographs through the daemon's own segmentation path: the scale estimated from the
frame (no CameraInfo), then ``segment_socks`` with the daemon's preset, on the full frame as a
robot would send it. Tuning and check photos of the lead's split (by scene) are both here.

Skipped, with a message, only where the photographs' folder is absent (``SOCKD_REAL_SOCKS``, else
``<repo>/../shared/real-socks``, else ``/work/shared/real-socks``). The photos the path does not
yet get right are strict xfails: they fail the suite once they pass, so the list stays true.
"""

import os
from pathlib import Path

import cv2
import pytest

from daemon.perception.segment.core import segment_socks
from daemon.perception.segment.options import SegmentOptions
from daemon.perception.segment.scale import estimate_scale

pytestmark = pytest.mark.slow


def _real_socks_dir() -> Path | None:
    # bench/real_data.py is to hold the one lookup of this folder; until then, this one
    candidates = [os.environ.get("SOCKD_REAL_SOCKS"), Path(__file__).resolve().parents[1].parent / "shared" / "real-socks",
                  "/work/shared/real-socks"]
    for c in candidates:
        if c and Path(c, "dev").is_dir():
            return Path(c)
    return None


REAL = _real_socks_dir()
#: the config's fallback scale (config.toml cameras.top.fallback_px_per_mm)
FALLBACK_PX_PER_MM = 2.0

#: photo (relative to the folder), split, socks in it
PHOTOS = [
    ("dev/piles-straight_line-20260101_091152.jpg", "tune", 10),
    ("dev/piles-straight_line-20260101_091201.jpg", "tune", 10),
    ("dev/socks-colorful-sock12-20260102_201237.jpg", "tune", 1),
    ("dev/socks-colorful-sock12-20260102_201242.jpg", "tune", 1),
    ("dev/socks-colorful-sock14-20260102_201351.jpg", "tune", 1),
    ("dev/socks-colorful-sock14-20260102_201355.jpg", "tune", 1),
    ("extra/sock-graveyard/e249e133-d099-4567-b5c0-9aaa00f61f3f_original.jpg", "tune", 1),
    ("extra/socksort/class-confluent-file_12.jpg", "tune", 1),
    ("extra/socksort/class-confluent-file_16.jpg", "tune", 1),
    ("extra/socksort/class-databricks-file_87.jpg", "tune", 1),
    ("extra/socksort/class-github-file_103.jpg", "tune", 1),
    ("dev/piles-straight_line-20260101_090737.jpg", "check", 10),
    ("dev/piles-straight_line-20260101_090807.jpg", "check", 10),
    ("dev/socks-colorful-sock15-20260102_201335.jpg", "check", 1),
    ("dev/socks-colorful-sock15-20260102_201342.jpg", "check", 1),
    ("extra/sock-graveyard/test_proc_1.jpg", "check", 1),
    ("extra/socksort/class-google-file_118.jpg", "check", 1),
    ("extra/socksort/class-mongo-file_95.jpg", "check", 1),
    ("extra/socksort/class-streamset-file_92.jpg", "check", 1),
]
#: not yet right on the default path (see bench/out/segmentation.json, real_daemon_path)
KNOWN_WRONG = {
    "dev/piles-straight_line-20260101_091152.jpg": "white socks on the light sheet: found in part, scale 0.55",
    "dev/piles-straight_line-20260101_091201.jpg": "white socks on the light sheet: found in part",
    "dev/piles-straight_line-20260101_090737.jpg": "mates lying close are merged, others cut",
    "dev/piles-straight_line-20260101_090807.jpg": "mates lying close are merged, others cut",
    "extra/socksort/class-confluent-file_16.jpg": "the sock fills most of the border",
    "extra/socksort/class-github-file_103.jpg": "the sock fills most of the border",
}


@pytest.mark.skipif(REAL is None, reason="real photographs not found (set SOCKD_REAL_SOCKS or put them at ../shared/real-socks)")
@pytest.mark.parametrize("name, split, n_socks", [
    pytest.param(n, s, k, id=f"{s}-{Path(n).stem}",
                 marks=[pytest.mark.xfail(strict=True, reason=KNOWN_WRONG[n])] if n in KNOWN_WRONG else [])
    for n, s, k in PHOTOS])
def test_real_photo_gives_one_region_per_sock(name, split, n_socks):
    bgr = cv2.imread(str(REAL / name), cv2.IMREAD_COLOR)
    assert bgr is not None, f"cannot read {REAL / name}"
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    scale = estimate_scale(rgb, fallback_px_per_mm=FALLBACK_PX_PER_MM)
    regions = segment_socks(rgb, px_per_mm=scale.px_per_mm, options=SegmentOptions.preset("auto"))
    assert len(regions) == n_socks, (len(regions), scale)
    if name.startswith("dev/socks-") or "graveyard" in name and "original" in name:
        # the phone close-ups (roughly 6-12 px/mm, README of the photos): the scale comes
        # from the sock itself, and the sock is one region not flagged as several
        assert scale.source == "sock_width" and 6.0 <= scale.px_per_mm <= 15.0, scale
        assert not regions[0].touching_others
