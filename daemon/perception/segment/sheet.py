"""A local model of a plain sheet or floor under socks, and white socks seen by their outlines.

The uniform-background model of :mod:`daemon.perception.segment.core` fits one quadratic surface
to the whole image; a bed sheet's folds and the light falling off across it are not quadratic,
and white socks on a light-grey sheet differ from it by less than the folds do (about 20 Lab
units of lightness against a sheet that varies by 10-15 across the photo). Here the sheet's
colour is estimated locally instead: a normalised convolution (the Gaussian-weighted mean of the
pixels that are sheet, divided by the Gaussian-weighted share of sheet pixels) with a sigma of a
few sock widths, iterated so that each round's sheet pixels are those that agree with the
previous round's estimate. Socks are never averaged into the sheet, however many there are
nearby, as long as some sheet lies within a few sigmas. All the averaging runs on a coarse grid
(cells of a few mm), so the model costs a few milliseconds on a 640 x 480 working copy.
"""

from __future__ import annotations

import cv2
import numpy as np

from daemon.perception.checks import check_positive


def _cell_sums(values: np.ndarray, weights: np.ndarray, cell_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell mean of ``values * weights`` and of ``weights`` on a grid of ``cell_px`` cells."""
    h, w = weights.shape
    size = (max(1, w // cell_px), max(1, h // cell_px))
    share = cv2.resize(weights, size, interpolation=cv2.INTER_AREA)
    total = cv2.resize(values * weights[..., None], size, interpolation=cv2.INTER_AREA)
    return total, share


def local_sheet_score(lab: np.ndarray, sheet: np.ndarray, *, px_per_mm: float,
                      sigma_mm: float = 70.0, cell_mm: float = 8.0, iterations: int = 3,
                      inlier_sigma: float = 2.5, channel_weights=(1.0, 1.0, 1.0),
                      texture_weight: float = 1.0, min_spread=0.0) -> tuple[np.ndarray, np.ndarray]:
    """How unlike the sheet around it each pixel is: (H, W) float32 in robust sigmas.

    Parameters
    ----------
    lab : (H, W, 3) float32, the (smoothed) CIE Lab image, OpenCV's 8-bit scaling
    sheet : (H, W) bool, a first guess of the sheet's pixels (e.g. the global model's inliers)
    px_per_mm : float > 0, scale of ``lab``
    sigma_mm : float, Gaussian sigma of the local average (a few sock widths: the sheet's
        shading is followed, the socks' own colour never is)
    cell_mm : float, size of the grid cells the averages are computed on
    iterations : int >= 1, rounds of re-estimation (each round's sheet: the pixels within
        ``inlier_sigma`` robust sigmas of the previous estimate)
    channel_weights : three floats, weight of L, a, b in the distance
    texture_weight : float, weight of the local contrast term (knit against a smooth sheet)

    Returns
    -------
    score : (H, W) float32, distance to the local sheet colour in robust sigmas (>= 0)
    signed_lightness : (H, W) float32, lightness minus the sheet's, in robust sigmas (signed:
        white socks are positive, shadows negative)
    """
    lab = np.asarray(lab, dtype=np.float32)
    if lab.ndim != 3 or lab.shape[2] != 3:
        raise ValueError(f"lab must be an (H, W, 3) image, got shape {lab.shape}")
    sheet = np.asarray(sheet, dtype=bool)
    if sheet.shape != lab.shape[:2]:
        raise ValueError(f"sheet must be a mask of shape {lab.shape[:2]}, got {sheet.shape}")
    px_per_mm = check_positive(px_per_mm, "px_per_mm")
    if int(iterations) < 1:
        raise ValueError(f"iterations must be at least 1, got {iterations}")
    h, w = sheet.shape
    cell_px = max(1, int(round(cell_mm * px_per_mm)))
    sigma_cells = max(0.5, sigma_mm * px_per_mm / cell_px)
    weights = sheet.astype(np.float32)
    if not weights.any():
        weights[:] = 1.0
    cw = np.asarray(channel_weights, dtype=np.float32)
    sub_sheet = sheet[::3, ::3]
    fallback = (np.median(lab[::3, ::3][sub_sheet], axis=0) if sub_sheet.any()
                else np.median(lab.reshape(-1, 3), axis=0))
    for _ in range(int(iterations)):
        total, share = _cell_sums(lab, weights, cell_px)
        blurred_share = cv2.GaussianBlur(share, (0, 0), sigma_cells)
        blurred_total = cv2.GaussianBlur(total, (0, 0), sigma_cells)
        # far from any sheet pixel, fall back to the sheet's overall colour
        eps = np.float32(1e-3)
        surface = (blurred_total + eps * fallback.astype(np.float32)) / (blurred_share + eps)[..., None]
        surface = cv2.resize(surface.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        resid = lab - surface
        # the spread from every third pixel of every third row (medians of all are slow)
        sub_resid, sub_weights = resid[::3, ::3], weights[::3, ::3]
        inl = sub_resid[sub_weights > 0.5]
        if inl.shape[0] < 12:
            inl = sub_resid.reshape(-1, 3)
        spread = np.maximum(1.4826 * np.median(np.abs(inl - np.median(inl, axis=0)), axis=0) + 0.5,
                            min_spread)
        scaled = resid * (cw / spread).astype(np.float32)
        dist = np.sqrt(np.sum(scaled * scaled, axis=2))
        weights = (dist < inlier_sigma).astype(np.float32)
        sub_lab = lab[::3, ::3]
        sub_weights = weights[::3, ::3]
        fallback = np.median(sub_lab[sub_weights > 0.5], axis=0) if sub_weights.any() else fallback
    score = dist.astype(np.float32)
    if texture_weight > 0:
        gray = np.ascontiguousarray(lab[..., 0])
        mean = cv2.blur(gray, (7, 7))
        local_sd = np.sqrt(np.maximum(cv2.blur(gray * gray, (7, 7)) - mean * mean, 0))
        sub_sd, sub_weights = local_sd[::3, ::3], weights[::3, ::3]
        bg_sd = float(np.median(sub_sd[sub_weights > 0.5] if sub_weights.any() else sub_sd))
        score += (texture_weight / (bg_sd + 1.0)) * np.maximum(local_sd - bg_sd, 0)
    return score, (resid[..., 0] / spread[0]).astype(np.float32)


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool mask with every background area not connected to the image border filled."""
    padded = np.pad(np.asarray(mask, dtype=bool), 1).view(np.uint8)
    flood = padded.copy()
    cv2.floodFill(flood, None, (0, 0), 1)
    return padded[1:-1, 1:-1].astype(bool) | (flood[1:-1, 1:-1] == 0)


def complete_outlines(fg: np.ndarray, lighter: np.ndarray, *, min_area_px: float,
                      max_solidity: float = 0.55, min_lighter: float = 0.0) -> np.ndarray:
    """Fill the bodies of white socks of which only the outline was found: (H, W) bool.

    A white sock on a light sheet is often seen as its shadowed outline only (a "C" or an
    open ring: its body is about as light as the sheet's lighter folds). A component of ``fg``
    of at least ``min_area_px`` whose area is under ``max_solidity`` of its convex hull's is
    grown over the pixels of its hull that are lighter than the sheet (``lighter`` above
    ``min_lighter`` robust sigmas) and belong to no other component; holes are then filled.
    Solid components (a sock found whole) are left as they are.

    Parameters
    ----------
    fg : (H, W) bool, the foreground
    lighter : (H, W) float, lightness above the local sheet in robust sigmas
    min_area_px : float, smaller components (specks) are left alone
    """
    fg = np.asarray(fg, dtype=bool)
    if lighter.shape != fg.shape:
        raise ValueError(f"lighter must have the shape of fg {fg.shape}, got {lighter.shape}")
    n, comp, stats, _ = cv2.connectedComponentsWithStats(fg.view(np.uint8), connectivity=8)
    out = fg.copy()
    light = lighter > min_lighter
    for c in range(1, n):
        x, y, w, h, area = stats[c]
        if area < min_area_px:
            continue
        piece = (comp[y:y + h, x:x + w] == c).view(np.uint8)
        hull = cv2.convexHull(cv2.findNonZero(piece))
        hull_mask = np.zeros_like(piece)
        cv2.fillConvexPoly(hull_mask, hull, 1)
        if area >= max_solidity * np.count_nonzero(hull_mask):
            continue
        others = (comp[y:y + h, x:x + w] > 0) & (piece == 0)
        grown = piece.view(bool) | (hull_mask.view(bool) & light[y:y + h, x:x + w] & ~others)
        # keep the part connected to the outline, holes filled
        grown = cv2.morphologyEx(grown.view(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).view(bool)
        grown = fill_holes(grown)
        out[y:y + h, x:x + w] |= grown & ~others
    return out


def grow_into_light(found: np.ndarray, light: np.ndarray, *, open_px: float,
                    max_area_px: float) -> np.ndarray:
    """The parts of ``light`` (pixels lighter than the sheet) that touch ``found``: (H, W) bool.

    ``light`` is first opened with a disk of ``open_px`` (the sheet's lighter speckle and thin
    bright creases go; a sock's body stays), then each of its connected pieces that touches
    ``found`` (8-neighbours) and covers at most ``max_area_px`` (a lit stretch of sheet is
    larger than a sock) is kept.
    """
    found = np.asarray(found, dtype=bool)
    light = np.asarray(light, dtype=bool)
    if found.shape != light.shape:
        raise ValueError(f"found and light must have one shape, got {found.shape} and {light.shape}")
    k = max(3, int(round(open_px)) | 1)
    opened = cv2.morphologyEx(light.view(np.uint8), cv2.MORPH_OPEN,
                              cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    n, comp, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
    touching = np.zeros(n, bool)
    near = cv2.dilate(found.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    touching[np.unique(comp[near])] = True
    touching &= stats[:, cv2.CC_STAT_AREA] <= max_area_px
    touching[0] = False
    return touching[comp]
