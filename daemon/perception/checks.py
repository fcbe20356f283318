"""Input validation shared by the perception core: clear messages on what was wrong; and the
bounding box of a mask, which every per-sock stage starts from."""

from __future__ import annotations

import cv2
import numpy as np


def check_rgb(rgb, *, name: str = "rgb") -> np.ndarray:
    """Return ``rgb`` as an array after checking it is a non-empty (H, W, 3) uint8 image."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"{name} must be an RGB image of shape (H, W, 3), got shape {rgb.shape}")
    if rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise ValueError(f"{name} is empty (shape {rgb.shape}); need at least one pixel")
    if rgb.dtype != np.uint8:
        raise ValueError(f"{name} must have dtype uint8, got {rgb.dtype}")
    return rgb


def check_mask(mask, shape: tuple[int, int], *, name: str = "mask") -> np.ndarray:
    """Return ``mask`` after checking it is a bool array of the image's (H, W) shape."""
    mask = np.asarray(mask)
    if mask.dtype != np.bool_:
        raise ValueError(f"{name} must be a bool array, got dtype {mask.dtype}")
    if mask.shape != tuple(shape):
        raise ValueError(f"{name} must have the image's shape {tuple(shape)}, got {mask.shape}")
    return mask


def check_positive(value, name: str) -> float:
    """Return ``value`` as float after checking it is finite and > 0."""
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return value


def mask_box(mask: np.ndarray, *,
             within_px: tuple[int, int, int, int] | None = None) -> tuple[int, int, int, int]:
    """Bounding box ``(x, y, w, h)`` of a bool mask (H, W), as ``cv2.boundingRect``.

    ``within_px``: a box ``(x0, y0, x1, y1)`` (x1, y1 exclusive) known to hold every pixel of
    the mask, e.g. its region's ``bbox_px``: only it is searched (a phone photo's full mask is
    12 Mpx for a sock of a few hundred thousand)."""
    if within_px is None:
        return cv2.boundingRect(mask.view(np.uint8))
    x0, y0 = max(0, int(within_px[0])), max(0, int(within_px[1]))
    x, y, w, h = cv2.boundingRect(
        np.ascontiguousarray(mask[y0:int(within_px[3]), x0:int(within_px[2])]).view(np.uint8))
    return x + x0, y + y0, w, h
