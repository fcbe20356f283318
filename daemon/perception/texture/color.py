"""Colour cue: a hue histogram with a separate bin for colourless pixels."""

from __future__ import annotations

import cv2
import numpy as np

from daemon.perception.checks import check_mask, check_rgb

N_HUE_BINS = 19
N_BINS = N_HUE_BINS + 1  # + one bin for pixels too dark or too grey to have a hue


def hue_histogram(rgb, *, mask=None, min_saturation: float = 0.15,
                  min_value: float = 0.15) -> np.ndarray:
    """L1-normalised histogram of hue (19 bins) plus one non-colour bin.

    A pixel whose HSV saturation or value is below ``min_saturation`` / ``min_value`` (fractions of
    full scale) has no reliable hue (white, grey, black socks): it counts in the last bin.

    Parameters
    ----------
    rgb : (H, W, 3) uint8
    mask : (H, W) bool, optional; pixels to count (all when None), at least one
    min_saturation, min_value : float in [0, 1]

    Returns
    -------
    hist : (20,) float64, sums to 1; bins 0..18 cover hue 0..360 degrees, bin 19 is non-colour
    """
    rgb = check_rgb(rgb)
    for name, v in (("min_saturation", min_saturation), ("min_value", min_value)):
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {v}")
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)  # H in [0, 180), S and V in [0, 255]
    if mask is not None:
        mask = check_mask(mask, rgb.shape[:2])
        hsv = hsv[mask]
    else:
        hsv = hsv.reshape(-1, 3)
    if hsv.shape[0] == 0:
        raise ValueError("hue_histogram needs at least one pixel; the mask selects none")
    hue = hsv[:, 0].astype(np.intp)
    bins = np.minimum(hue * N_HUE_BINS // 180, N_HUE_BINS - 1)
    colourless = (hsv[:, 1] < min_saturation * 255) | (hsv[:, 2] < min_value * 255)
    bins[colourless] = N_HUE_BINS
    hist = np.bincount(bins, minlength=N_BINS).astype(np.float64)
    return hist / hist.sum()
