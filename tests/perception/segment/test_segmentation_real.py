"""Real photographs through the daemon's own segmentation path: the scale estimated from the
frame (no CameraInfo), then ``segment_socks`` with the daemon's preset, on the full frame as a
robot would send it. Every labelled photograph (``daemon/training/real_labels.json``), tuning and check
halves alike: as many regions as socks, each labelled sock's point in a region of its own.

Skipped, with a message, only where the photographs' folder is absent. The photos the path does
not yet get right are strict xfails: they fail the suite once they pass, so the list stays true.
"""

from pathlib import Path

import cv2
import pytest

from daemon.training.real_data import load_labels, real_socks_dir, where_looked
from bench.segmentation import daemon_path_regions, sock_owners

pytestmark = pytest.mark.slow

REAL = real_socks_dir()
LABELS = load_labels()
#: the config's fallback scale (config.toml cameras.top.fallback_px_per_mm)
FALLBACK_PX_PER_MM = 2.0
#: not yet right on the default path (bench/out/segmentation.json, real_daemon_path)
KNOWN_WRONG = {
    "dev/piles-straight_line-20260101_091152.jpg": "white socks on the light sheet: found in part, scale 1.8 (about 3.5)",
    "dev/piles-straight_line-20260101_091201.jpg": "white socks on the light sheet: found in part, scale 2.0",
    "dev/piles-straight_line-20260101_090737.jpg": "mates lying close are merged, others cut",
    "dev/piles-straight_line-20260101_090807.jpg": "mates lying close are merged, others cut",
}
PHOTOS = sorted(name for name, label in LABELS.items()
                if not label.get("same_image_as") and "processed" not in name)


@pytest.mark.skipif(REAL is None, reason=f"real photographs not found ({where_looked()})")
@pytest.mark.parametrize("name", [
    pytest.param(n, id=f"{LABELS[n]['split']}-{Path(n).stem}",
                 marks=[pytest.mark.xfail(strict=True, reason=KNOWN_WRONG[n])] if n in KNOWN_WRONG else [])
    for n in PHOTOS])
def test_real_photo_gives_one_region_per_sock(name):
    label = LABELS[name]
    bgr = cv2.imread(str(REAL / name), cv2.IMREAD_COLOR)
    assert bgr is not None, f"cannot read {REAL / name}"
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    regions, scale, _ = daemon_path_regions(rgb, fallback_px_per_mm=FALLBACK_PX_PER_MM)
    assert len(regions) == label["n_socks"], (len(regions), scale)
    owners = sock_owners(regions, [s["point_px"] for s in label["socks"]])
    assert sorted(owners) == list(range(len(regions))), owners  # each sock alone in its region
    for owner, sock in zip(owners, label["socks"]):
        if sock["truncated"]:
            assert regions[owner].at_image_border  # a sock running off the image is flagged
    if label["background"] == "stone_floor" or name.endswith("_original.jpg"):
        # the phone close-ups (roughly 6-12 px/mm, README of the photos): the scale comes
        # from the sock itself, and the sock is one region not flagged as several
        assert scale.source == "sock_width" and 6.0 <= scale.px_per_mm <= 15.0, scale
        assert not regions[0].touching_others
