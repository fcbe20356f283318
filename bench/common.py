"""Shared helpers of the benchmarks (the data sets themselves come from daemon.training.datasets)."""

from __future__ import annotations

from pathlib import Path

from daemon.training.real_data import DEFAULT_REAL_SOCKS_DIR, real_socks_dir

#: the real photographs' dev folder (read in place, never copied into the repository); where the
#: photo folder is: daemon.training.real_data.real_socks_dir ($SOCKD_REAL_SOCKS or ../shared/real-socks)
REAL_PHOTOS_DIR = (real_socks_dir() or DEFAULT_REAL_SOCKS_DIR) / "dev"
#: processing size (long side) of the real photographs (they are ~4000 px)
REAL_LONG_SIDE_PX = 1600


def load_real_photo(path: Path, *, long_side_px: int = REAL_LONG_SIDE_PX):
    """A real photograph as RGB ``(H, W, 3) uint8``, area-resized so its long side is
    ``long_side_px``; returns ``(rgb, scale)`` with ``scale`` the resize factor."""
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"cannot read {path}")
    scale = long_side_px / max(bgr.shape[:2])
    bgr = cv2.resize(bgr, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), scale


