"""Socks on a plain sheet or floor as instances: a marker-controlled watershed on the colour gradient.

White and grey socks on a light sheet differ from it mostly in lightness, by less than the
sheet's folds and light fall-off do across a photograph, and socks lying in a row touch. A
threshold then finds parts of socks and joins neighbours. Here instead:

1. **Lightness above the sheet** (:func:`lightness_above_sheet`): the sheet's lightness is
   estimated around every pixel, with the socks left out, and each pixel's excess is measured in
   the sheet's own robust spread. A median over ``speckle_mm`` first removes the sheet's fine
   mottle, which a sock's smooth knit does not have.
2. **Markers**: sock cores are pixels clearly lighter than the sheet or clearly unlike its
   colour, opened (specks and thin veins go) and cut at strong edges (the outlines and the shadow
   lines between neighbours), each core at least ``min_core_mm2``; the sheet's marker is what is
   neither lighter nor unlike it and lies more than ``sheet_gap_mm`` from every core.
3. **Watershed** on the colour gradient (:func:`~daemon.perception.segment.core.edge_strength`):
   each sock grows from its core until it meets the sheet or a neighbour at the strongest edge
   between them, which is where an outline or a shadow line is.
4. **Region adjacency merge**: two neighbouring regions are one sock cut by its own print, heel
   or cuff unless the line between them is a shadow or crease (darker than both) or a gap
   (sheet); a piece smaller than a sock joins its neighbour whatever the line;
   their union must stay within one sock's area.

All sizes are in mm at the working copy's scale.
"""

from __future__ import annotations

import cv2
import numpy as np
from skimage.segmentation import watershed

from daemon.perception.checks import check_positive


def disk_kernel(diameter_px: float) -> np.ndarray:
    """An elliptic structuring element about ``diameter_px`` wide (odd, at least 3)."""
    k = max(3, int(round(diameter_px)) | 1)
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))


def lightness_above_sheet(lab: np.ndarray, *, px_per_mm: float, exclude: np.ndarray | None = None,
                          background_disk_mm: float = 120.0, speckle_mm: float = 2.0,
                          sigma_mm: float = 40.0, rounds: int = 4, inlier_sigma: float = 2.0,
                          min_spread: float = 1.0) -> np.ndarray:
    """How much lighter than the sheet around it each pixel is, in the sheet's robust sigmas.

    The first estimate of the sheet is a morphological opening with a disk of
    ``background_disk_mm`` (wider than a sock: socks vanish from it, folds and light fall-off
    stay); it sits at the sheet's dark end and a row of socks lifts it between them, so
    ``rounds`` refits follow, each a normalised convolution (Gaussian ``sigma_mm``) over the
    pixels within ``inlier_sigma`` robust sigmas of the last estimate (and outside ``exclude``).

    Parameters
    ----------
    lab : (H, W, 3) float32, CIE Lab in OpenCV's 8-bit scaling (L in 0..255)
    px_per_mm : float > 0, scale of ``lab``
    exclude : (H, W) bool or None, pixels that are never sheet (socks found otherwise)

    Returns
    -------
    (H, W) float32, signed: white socks positive, shadows and dark socks negative
    """
    lab = np.asarray(lab, dtype=np.float32)
    if lab.ndim != 3 or lab.shape[2] != 3:
        raise ValueError(f"lab must be an (H, W, 3) image, got shape {lab.shape}")
    px_per_mm = check_positive(px_per_mm, "px_per_mm")
    h, w = lab.shape[:2]
    exclude = np.zeros((h, w), bool) if exclude is None else np.asarray(exclude, dtype=bool)
    if exclude.shape != (h, w):
        raise ValueError(f"exclude must be {(h, w)}, got {exclude.shape}")
    light8 = np.clip(lab[..., 0], 0, 255).astype(np.uint8)
    k = int(round(speckle_mm * px_per_mm)) | 1
    light = (cv2.medianBlur(light8, min(k, 255)) if k >= 3 else light8).astype(np.float32)
    # the opening and the averages run on a copy where the disk is about 31 px wide: the sheet's
    # estimate is smooth over a third of the disk anyway, and a 120 px disk is slow
    disk_px = background_disk_mm * px_per_mm
    f = min(1.0, 31.0 / disk_px)
    size = (max(1, round(w * f)), max(1, round(h * f)))

    def shrink(a):
        return cv2.resize(a, size, interpolation=cv2.INTER_AREA) if f < 1.0 else a

    def grow(a):
        return cv2.resize(a, (w, h), interpolation=cv2.INTER_LINEAR) if f < 1.0 else a

    small = shrink(light)
    free = light[~exclude] if np.count_nonzero(~exclude) > 16 else light.ravel()
    upper = np.float32(np.percentile(free, 90))
    seed = shrink(np.where(exclude, upper, light).astype(np.float32))
    opened = np.minimum(cv2.morphologyEx(seed, cv2.MORPH_OPEN, disk_kernel(disk_px * f)), upper)
    sheet_small = cv2.GaussianBlur(opened, (0, 0), max(0.5, disk_px * f / 4))
    sigma_px = max(0.5, sigma_mm * px_per_mm * f)
    weight = shrink((~exclude).astype(np.float32))

    def measured(sheet_small, weight):
        """Lightness above the sheet in the robust sigmas of the pixels ``weight`` holds."""
        above = light - grow(sheet_small)
        values = above[grow(weight) > 0.5]
        if values.size < 16:
            values = above.ravel()
        centre = float(np.median(values))
        spread = max(1.4826 * float(np.median(np.abs(values - centre))), min_spread)
        return ((above - centre) / spread).astype(np.float32)

    for _ in range(rounds):
        z = measured(sheet_small, weight)
        inliers = (np.abs(z) < inlier_sigma) & ~exclude
        weight = cv2.erode(shrink(inliers.astype(np.float32)), np.ones((3, 3), np.uint8))
        num = cv2.GaussianBlur(small * weight, (0, 0), sigma_px)
        den = cv2.GaussianBlur(weight, (0, 0), sigma_px)
        sheet_small = np.where(den > 1e-3, num / np.maximum(den, 1e-3), sheet_small).astype(np.float32)
    return measured(sheet_small, weight)


#: what :func:`_labels_around` gives where no label >= 1 is near: above any label (float32
#: holds every integer up to it exactly)
_NO_LABEL = 2 ** 24


def _labels_around(labels: np.ndarray, reach_px: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The largest label and the smallest label >= 1 within ``reach_px`` of each pixel
    (itself included): two (H, W) int64 arrays, the second :data:`_NO_LABEL` where there is none."""
    kernel = np.ones((2 * reach_px + 1, 2 * reach_px + 1), np.uint8)
    lab = labels.astype(np.float32)
    largest = cv2.dilate(lab, kernel)
    smallest = cv2.erode(np.where(labels > 0, lab, np.float32(_NO_LABEL)).astype(np.float32), kernel)
    return largest.astype(np.int64), smallest.astype(np.int64)


def _merge_unless_separated(labels: np.ndarray, lighter: np.ndarray, sheet_like: np.ndarray, *,
                            min_line_px: float, valley_sigma: float, max_area_px: float,
                            min_piece_px: float, reach_px: int = 1) -> np.ndarray:
    """Merge neighbouring regions (labels >= 1; 0 on the watershed lines and the sheet) unless the
    line between them separates two socks: a shadow or crease (its lightness ``valley_sigma``
    below both regions' means) or a gap (mostly ``sheet_like`` pixels). Any other line is an edge
    inside one sock (its print, heel or cuff); merges are weakest line first, while the union
    stays within ``max_area_px``."""
    n = int(labels.max())
    if n < 2:
        return labels
    line = labels == 0
    # the labels on both sides of each line pixel: the largest and the smallest within
    # ``reach_px`` (the sheet may have flooded a stripe between two pieces of one sock)
    hi, lo = _labels_around(labels, reach_px)
    between = line & (lo >= 1) & (lo <= n) & (hi > lo)
    a, b = lo[between], hi[between]
    key = a * (n + 1) + b
    size = (n + 1) ** 2
    total = np.bincount(key, minlength=size)
    line_light = np.bincount(key, weights=lighter[between].astype(np.float64), minlength=size)
    line_sheet = np.bincount(key, weights=sheet_like[between].astype(np.float64), minlength=size)
    pairs = np.nonzero(total >= min_line_px)[0]
    if pairs.size == 0:
        return labels
    area = np.bincount(labels.ravel(), minlength=n + 1).astype(np.float64)
    mean_light = np.bincount(labels.ravel(), weights=lighter.ravel().astype(np.float64),
                             minlength=n + 1) / np.maximum(area, 1)
    ia, ib = pairs // (n + 1), pairs % (n + 1)
    on_line = line_light[pairs] / total[pairs]
    valley = np.minimum(mean_light[ia], mean_light[ib]) - on_line
    gap = line_sheet[pairs] / total[pairs]
    # a piece too small to be a sock by itself (a cuff or a toe behind a dark band) joins the
    # neighbour it shares the most line with, whatever the line looks like
    small = area < min_piece_px
    longest = np.zeros(n + 1, np.int64)
    np.maximum.at(longest, ia, total[pairs])
    np.maximum.at(longest, ib, total[pairs])
    own = (small[ia] & (total[pairs] == longest[ia])) | (small[ib] & (total[pairs] == longest[ib]))
    joined = ((valley < valley_sigma) & (gap < 0.5)) | own
    parent = np.arange(n + 1)

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = int(parent[i])
        return i

    for k in np.argsort(np.where(own, -np.inf, valley + 10.0 * gap), kind="stable"):
        if not joined[k]:
            continue
        ra, rb = find(int(ia[k])), find(int(ib[k]))
        if ra == rb or area[ra] + area[rb] > max_area_px:
            continue
        parent[rb] = ra
        area[ra] += area[rb]
    roots = np.array([find(i) for i in range(n + 1)])
    merged = roots[labels]
    merged[line] = 0
    # the line between two merged regions belongs to them
    inside = between & (roots[np.clip(lo, 0, n)] == roots[np.clip(hi, 0, n)])
    merged[inside] = roots[np.clip(lo[inside], 0, n)]
    return merged


def sheet_watershed(lab: np.ndarray, score: np.ndarray, gradient: np.ndarray, *, px_per_mm: float, threshold: float,
                    max_area_mm2: float, core_sigma: float = 4.0, core_score_factor: float = 1.5,
                    candidate_sigma: float = 1.0, candidate_score_factor: float = 0.75,
                    core_open_mm: float = 8.0, edge_sigma: float = 4.0, min_core_mm2: float = 1500.0,
                    sheet_gap_mm: float = 25.0, min_line_mm: float = 8.0,
                    valley_sigma: float = 2.0, exclude_score_factor: float = 3.0,
                    min_piece_mm2: float = 8000.0, line_reach_mm: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Socks on a plain sheet, one label each (see the module docstring).

    Parameters
    ----------
    lab : (H, W, 3) float32, the smoothed Lab working copy (OpenCV's 8-bit scaling)
    score : (H, W) float32, the background model's distance in robust sigmas
    gradient : (H, W) float32, colour gradient in units of its median
        (:func:`~daemon.perception.segment.core.edge_strength`)
    px_per_mm : float > 0, scale of ``lab``
    threshold : float, the score a sock pixel passes (cores pass ``core_score_factor`` times
        it, candidates ``candidate_score_factor`` times it)
    max_area_mm2 : float, merged regions stay within one sock's area

    Other parameters
    ----------------
    core_sigma, candidate_sigma : float, lightness above the sheet (its robust sigmas) of a core
        and of a pixel that may be sock (never the sheet's marker)
    core_open_mm, min_core_mm2 : float, the opening that cleans the cores and the least core
    edge_sigma : float, gradient (in its median) of a strong edge, where cores are cut
    sheet_gap_mm : float, the sheet's marker lies at least this far from every core
    min_line_mm, line_reach_mm, valley_sigma, min_piece_mm2 : float, the merge's shortest shared
        line, how far across a line it looks, the depth of a shadow line, the least sock piece
        (:func:`_merge_unless_separated`)
    exclude_score_factor : float, pixels this many thresholds unlike the sheet are never sheet

    Returns
    -------
    labels : (H, W) int32, 0 sheet (and the lines between socks), 1..n socks (not renumbered:
        some numbers may be absent)
    lighter : (H, W) float32, :func:`lightness_above_sheet`
    """
    px_per_mm = check_positive(px_per_mm, "px_per_mm")
    score = np.asarray(score, dtype=np.float32)
    gradient = np.asarray(gradient, dtype=np.float32)
    for name, a in (("score", score), ("gradient", gradient)):
        if a.shape != lab.shape[:2]:
            raise ValueError(f"{name} must be {lab.shape[:2]}, got {a.shape}")
    # what the colour model is sure is sock (``exclude_score_factor`` times the threshold) is
    # never sheet: a dark sock filling much of a close-up would otherwise become the sheet's
    # own estimate
    lighter = lightness_above_sheet(lab, px_per_mm=px_per_mm, exclude=score > exclude_score_factor * threshold)
    strong = gradient > edge_sigma
    core = ((lighter > core_sigma) | (score > core_score_factor * threshold)).view(np.uint8)
    core = cv2.morphologyEx(core, cv2.MORPH_OPEN, disk_kernel(core_open_mm * px_per_mm))
    core[strong] = 0
    _, comp, stats, _ = cv2.connectedComponentsWithStats(core, connectivity=8)
    keep = stats[:, cv2.CC_STAT_AREA] >= min_core_mm2 * px_per_mm ** 2
    keep[0] = False
    markers = np.where(keep[comp], comp + 1, 0).astype(np.int32)
    if not keep.any():
        return np.zeros(score.shape, np.int32), lighter
    candidate = (lighter > candidate_sigma) | (score > candidate_score_factor * threshold)
    far = cv2.distanceTransform((markers == 0).view(np.uint8), cv2.DIST_L2, 3) > sheet_gap_mm * px_per_mm
    markers[~candidate & far] = 1
    flooded = watershed(gradient, markers, watershed_line=True)
    labels = np.where(flooded > 1, flooded - 1, 0).astype(np.int32)
    labels = _merge_unless_separated(labels, lighter, ~candidate, min_line_px=min_line_mm * px_per_mm,
                                     valley_sigma=valley_sigma, max_area_px=max_area_mm2 * px_per_mm ** 2,
                                     min_piece_px=min_piece_mm2 * px_per_mm ** 2,
                                     reach_px=max(1, int(round(line_reach_mm * px_per_mm))))
    return labels, lighter


def cut_apart(labels: np.ndarray) -> np.ndarray:
    """The foreground of ``labels`` with a line of at least one pixel between different labels
    (8-connected components of the result never join two labels): (H, W) bool."""
    hi, lo = _labels_around(labels)
    return (labels > 0) & (hi <= labels) & (lo >= labels)


def touching_labels(labels: np.ndarray, *, gap_px: int = 2) -> set[int]:
    """The labels (>= 1) that come within ``gap_px`` pixels of another label: socks that touch
    one another (the lines :func:`cut_apart` draws are a pixel or two wide)."""
    if gap_px < 1:
        raise ValueError(f"gap_px must be >= 1, got {gap_px}")
    hi, lo = _labels_around(labels, gap_px)
    near = (labels > 0) & ((hi > labels) | (lo < labels))
    return {int(v) for v in np.unique(labels[near])}
