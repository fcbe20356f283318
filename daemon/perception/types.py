"""Data types shared across the perception core."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from daemon.perception.checks import check_positive
from schemas.vocab import LANDMARK_NAMES, MODES, SCALE_SOURCES  # noqa: F401  (re-exported for the core)


@dataclass(frozen=True)
class SockRegion:
    """One segmented sock.

    Attributes
    ----------
    mask : (H, W) bool, the sock's pixels in the full image
    contour_px : (N, 2) float64, outer contour (x, y), counter-clockwise in image coordinates
    bbox_px : (x0, y0, x1, y1) ints, x1/y1 exclusive
    area_px : int
    touching_others : True when the region was split from socks that touched, or may still be
        several socks: it is never to be taken for one sock
    at_image_border : True when the region reaches the image border: the sock may be partly out
        of view (its size and landmarks are then not the whole sock's)
    """

    mask: np.ndarray
    contour_px: np.ndarray
    bbox_px: tuple[int, int, int, int]
    area_px: int
    touching_others: bool = False
    at_image_border: bool = False


@dataclass(frozen=True)
class Landmark:
    """A landmark in image pixels with the approach (grasp) direction and a confidence in [0, 1]."""

    px: tuple[float, float]
    theta_rad: float
    confidence: float


@dataclass(frozen=True)
class SockFit:
    """Result of fitting the global sock model to one sock.

    ``ok`` is False (with ``reason``) when the sock cannot be fitted; then ``landmarks`` is empty.
    """

    ok: bool
    mode: str | None
    landmarks: dict[str, Landmark] = field(default_factory=dict)
    polygon_px: np.ndarray | None = None
    cost: float = float("inf")
    reason: str = ""


@dataclass(frozen=True)
class ScaleEstimate:
    """The scale of one frame.

    Attributes
    ----------
    px_per_mm : float > 0
    sd_px_per_mm : float >= 0, one-sigma uncertainty (0 for a calibrated camera)
    calibrated : bool, True when it comes from the camera's intrinsics and pose
    source : one of :data:`SCALE_SOURCES`
    """

    px_per_mm: float
    sd_px_per_mm: float
    calibrated: bool
    source: str

    def __post_init__(self):
        check_positive(self.px_per_mm, "px_per_mm")
        if not (self.sd_px_per_mm >= 0):
            raise ValueError(f"sd_px_per_mm must be >= 0, got {self.sd_px_per_mm}")
        if self.source not in SCALE_SOURCES:
            raise ValueError(f"source must be one of {SCALE_SOURCES}, got {self.source!r}")

    @classmethod
    def from_camera(cls, px_per_mm: float) -> "ScaleEstimate":
        """The scale of a calibrated camera (intrinsics and pose)."""
        return cls(px_per_mm=float(px_per_mm), sd_px_per_mm=0.0, calibrated=True, source="camera_info")
