"""Real photographs through the daemon's own segmentation path: the scale estimated from the
frame (no CameraInfo), then ``segment_socks`` with the daemon's preset, on the full frame as a
robot would send it. Tuning and check photos of the lead's split (by scene) are both here.

Skipped, with a message, only where the photographs' folder is absent (``SOCKD_REAL_SOCKS``, else
``<repo>/../shared/real-socks``, else ``/work/shared/real-socks``). The photos the path does not
yet get right are strict xfails: they fail the suite once they pass, so the list stays true.
"""

from pathlib import Path

import cv2
import pytest

from bench.segmentation import REAL_PHOTOS, daemon_path_regions, one_per_band, real_socks_dir

pytestmark = pytest.mark.slow

REAL = real_socks_dir()
#: the config's fallback scale (config.toml cameras.top.fallback_px_per_mm)
FALLBACK_PX_PER_MM = 2.0

#: not yet right on the default path (see bench/out/segmentation.json, real_daemon_path)
KNOWN_WRONG = {
    "dev/piles-straight_line-20260101_091152.jpg": "white socks on the light sheet: found in part, scale 1.9 (about 3.5)",
    "dev/piles-straight_line-20260101_091201.jpg": "white socks on the light sheet: found in part",
    "dev/piles-straight_line-20260101_090737.jpg": "mates lying close are merged, others cut",
    "dev/piles-straight_line-20260101_090807.jpg": "mates lying close are merged, others cut",
}


@pytest.mark.skipif(REAL is None, reason="real photographs not found (set SOCKD_REAL_SOCKS or put them at ../shared/real-socks)")
@pytest.mark.parametrize("name, split, n_socks", [
    pytest.param(n, s, k, id=f"{s}-{Path(n).stem}",
                 marks=[pytest.mark.xfail(strict=True, reason=KNOWN_WRONG[n])] if n in KNOWN_WRONG else [])
    for n, s, k in REAL_PHOTOS])
def test_real_photo_gives_one_region_per_sock(name, split, n_socks):
    bgr = cv2.imread(str(REAL / name), cv2.IMREAD_COLOR)
    assert bgr is not None, f"cannot read {REAL / name}"
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    regions, scale, _ = daemon_path_regions(rgb, fallback_px_per_mm=FALLBACK_PX_PER_MM)
    assert len(regions) == n_socks, (len(regions), scale)
    if n_socks > 1:
        # scoring only: the piles' socks lie in one column, one region per sock keeps their
        # centroids half a sock's width apart (a merge plus a split keeps the count)
        assert one_per_band(regions, scale.px_per_mm)
    if name.startswith("dev/socks-") or "graveyard" in name and "original" in name:
        # the phone close-ups (roughly 6-12 px/mm, README of the photos): the scale comes
        # from the sock itself, and the sock is one region not flagged as several
        assert scale.source == "sock_width" and 6.0 <= scale.px_per_mm <= 15.0, scale
        assert not regions[0].touching_others
