"""Histogram of oriented gradients of a (mask) patch that has been rotated upright.

Local shape for the paper's contour-segment descriptors: the patch is split into ``n_cells``
vertical strips (2 by default: left and right half), each strip gets a 9-bin histogram of unsigned
gradient orientation (0..pi) weighted by gradient magnitude; the whole vector is L2-normalised
(then L1-rescaled so it can feed a chi-squared kernel).
"""

from __future__ import annotations

import cv2
import numpy as np


def hog_descriptor(patch, *, n_cells: int = 2, n_bins: int = 9) -> np.ndarray:
    """HOG of one upright patch.

    Parameters
    ----------
    patch : (H, W) bool, uint8 or float image (e.g. a contour-segment mask)
    n_cells : vertical strips; n_bins : orientation bins over [0, pi)

    Returns
    -------
    (n_cells * n_bins,) float64, non-negative, sums to 1 (all zeros for a flat patch)
    """
    patch = np.asarray(patch)
    if patch.ndim != 2 or min(patch.shape) < 3:
        raise ValueError(f"HOG needs a (H, W) patch of at least 3x3, got shape {patch.shape}")
    if n_cells < 1 or n_bins < 1:
        raise ValueError(f"n_cells and n_bins must be >= 1, got {n_cells} and {n_bins}")
    img = patch.astype(np.float32)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.hypot(gx, gy)
    ang = np.mod(np.arctan2(-gy, gx), np.pi)
    bins = np.minimum((ang / np.pi * n_bins).astype(np.intp), n_bins - 1)
    edges = np.linspace(0, patch.shape[1], n_cells + 1).round().astype(int)
    out = np.zeros((n_cells, n_bins))
    for c in range(n_cells):
        sl = np.s_[:, edges[c]:edges[c + 1]]
        out[c] = np.bincount(bins[sl].ravel(), weights=mag[sl].ravel(), minlength=n_bins)
    out = out.ravel()
    norm = np.linalg.norm(out)
    if norm == 0:
        return out
    out = out / norm
    return out / out.sum()
