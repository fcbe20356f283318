"""The one place that holds the default overhead camera shared by the simulator and the daemon.

The simulator renders and publishes with exactly these numbers (its ``CameraInfo`` carries the
intrinsics), and the daemon's embedded config defaults import the pose from here, so the two can
never drift apart.

Why these numbers: the texture classifiers look at the knit micro-texture, which needs about
2 px/mm on the table. A 2560 x 1920 image at 2 px/mm covers 1.28 m x 0.96 m of table: thirteen
scattered socks (six pairs and a stray, each up to ~330 x 110 mm flat) cover about a third of it,
which leaves room to draw a bunched sock out flat. TinyRenderer needs ~1.3 s for such a frame here,
paid only when the scene changes.
The camera sits 1.0 m above the table top looking straight down (pose convention in
docs/ARCHITECTURE.md: position ``(0, 0, height_m)``, ``rpy_rad = (pi, 0, 0)``).
"""

from __future__ import annotations

import math

import numpy as np

TOP_CAMERA_NAME = "top"
TOP_WIDTH_PX = 2560
TOP_HEIGHT_PX = 1920
TOP_HEIGHT_M = 1.0
#: pixels per millimetre on the table plane (z = 0)
TOP_PX_PER_MM = 2.0
#: focal length in pixels: px_per_mm on the table = f_px / (1000 * height_m)
TOP_FOCAL_PX = TOP_PX_PER_MM * 1000.0 * TOP_HEIGHT_M
TOP_POSE_XYZ_M = (0.0, 0.0, TOP_HEIGHT_M)
TOP_POSE_RPY_RAD = (math.pi, 0.0, 0.0)


def top_intrinsics(*, width_px: int = TOP_WIDTH_PX, height_px: int = TOP_HEIGHT_PX,
                   focal_px: float = TOP_FOCAL_PX) -> np.ndarray:
    """The 3x3 pinhole matrix ``K`` of the overhead camera.

    The principal point is the image centre in pixel-index coordinates (pixel ``i`` spans
    ``[i - 0.5, i + 0.5]``), which is what a symmetric OpenGL frustum renders.

    Returns
    -------
    (3, 3) float64
    """
    if width_px <= 0 or height_px <= 0 or focal_px <= 0:
        raise ValueError(f"camera needs positive sizes and focal length, got {width_px}x{height_px}, "
                         f"f={focal_px}")
    return np.array([[focal_px, 0.0, (width_px - 1) / 2.0],
                     [0.0, focal_px, (height_px - 1) / 2.0],
                     [0.0, 0.0, 1.0]])
