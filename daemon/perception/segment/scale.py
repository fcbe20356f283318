"""The image scale (px/mm) of a frame without camera calibration, from the socks' own widths.

A sock lying flat is a pressed tube: along its medial axis its width is nearly constant, and
nearly the same for every sock (adults' 85-100 mm, children's 60-80 mm). The foreground's medial
width in pixels (:func:`daemon.perception.segment.core.sock_width_px`) over the nominal width
gives the scale. The segmentation's size limits are in mm, so the foreground is found at a
guessed scale first; the guesses cover an overhead camera (1 px/mm) to a phone close-up
(15 px/mm); from each, a second round at the scale it gave, and the scale that reproduces
itself best is kept (the first within 5% ends the search; the width does not depend on how
touching socks are cut).

The uncertainty is honest about the prior: one sigma of ``width_sd_share`` of the scale (the
spread of real sock widths around the nominal one), combined with how much the two rounds
disagree.
"""

from __future__ import annotations

import math
import cv2
import numpy as np

from daemon.perception.checks import check_positive, check_rgb
from daemon.perception.segment.core import NOMINAL_SOCK_WIDTH_MM, _hull_area, segment_socks, sock_width_px
from daemon.perception.segment.options import PRESETS, SegmentOptions
from daemon.perception.types import ScaleEstimate

#: one-sigma spread of flat sock widths around :data:`NOMINAL_SOCK_WIDTH_MM`, as a share of it
#: (children's socks are 60-80 mm wide, adults' 85-100 mm)
WIDTH_SD_SHARE = 0.18
#: the scales tried first, px/mm: a phone photo of a pile, an overhead camera, a close-up
START_PX_PER_MM = (3.0, 1.0, 9.0)
#: widths implying a scale outside this range (px/mm) are not taken for socks
SCALE_RANGE_PX_PER_MM = (0.5, 20.0)
#: the long side of a frame spans this much of the table at least and at most (mm)
VIEW_SPAN_MM = (100.0, 3000.0)
#: the scale is measured on a copy at most this long (px): widths of 20 px or more suffice
SCALE_WORK_MAX_PX = 640
#: a start whose two rounds agree within this log ratio (5%, well inside the prior's 18%)
#: settles the estimate
SETTLED_LOG_RATIO = 0.05


def _width_scale(small: np.ndarray, px_per_mm_small: float, *, width_mm: float,
                 foreground: SegmentOptions) -> float | None:
    """The scale (of ``small``) that its foreground's medial width implies, or None."""
    regions = segment_socks(small, px_per_mm=px_per_mm_small, options=foreground)
    # solid regions only: a white sock seen as its outline only is a thin ring; and whole ones
    # where there are any (along the border lie the sheet's edge and a floor strip too)
    solid = [r for r in regions if r.area_px >= 0.6 * _hull_area(r.contour_px)] or regions
    solid = [r for r in solid if not r.at_image_border] or solid
    if not solid:
        return None
    union = np.zeros(small.shape[:2], bool)
    for r in solid:
        union |= r.mask
    width_px = sock_width_px(union, min_width_px=0.3 * width_mm * px_per_mm_small)
    return width_px / width_mm if np.isfinite(width_px) else None


def estimate_scale(rgb: np.ndarray, *, fallback_px_per_mm: float, width_mm: float | None = None,
                   width_sd_share: float = WIDTH_SD_SHARE,
                   segment_options: SegmentOptions | None = None) -> ScaleEstimate:
    """Estimate the scale of an uncalibrated frame of flat socks from their widths.

    Parameters
    ----------
    rgb : (H, W, 3) uint8, the frame
    fallback_px_per_mm : float > 0, returned (``source="fallback"``) when no sock is found
    width_mm : float > 0, the nominal flat sock width (None: ``NOMINAL_SOCK_WIDTH_MM``)
    width_sd_share : float >= 0, one-sigma spread of real sock widths as a share of it
    segment_options : SegmentOptions, the segmentation whose foreground (unsplit) is measured
        (None: the daemon's default, ``PRESETS["foreground"]``)

    Returns
    -------
    ScaleEstimate with ``calibrated=False``
    """
    rgb = check_rgb(rgb)
    fallback_px_per_mm = check_positive(fallback_px_per_mm, "fallback_px_per_mm")
    width_mm = NOMINAL_SOCK_WIDTH_MM if width_mm is None else check_positive(width_mm, "width_mm")
    if not width_sd_share >= 0:
        raise ValueError(f"width_sd_share must be >= 0, got {width_sd_share}")
    foreground = (PRESETS["foreground"] if segment_options is None
                  else segment_options.replace(split_socks=False))
    k = min(1.0, SCALE_WORK_MAX_PX / max(rgb.shape[:2]))
    small = (cv2.resize(rgb, (max(1, round(rgb.shape[1] * k)), max(1, round(rgb.shape[0] * k))),
                        interpolation=cv2.INTER_AREA) if k < 1.0 else rgb)
    k = small.shape[1] / rgb.shape[1]
    # and the frame must span what a camera over socks sees: from a close-up of part of one
    # sock to a bed or a table
    long_px = max(rgb.shape[:2])
    lo = max(SCALE_RANGE_PX_PER_MM[0], long_px / VIEW_SPAN_MM[1])
    hi = min(SCALE_RANGE_PX_PER_MM[1], long_px / VIEW_SPAN_MM[0])
    # every start, then a second round from what it gave: the scale that reproduces itself
    # (the segmentation at a wrong scale smooths away or keeps the wrong things)
    best = None
    for start in START_PX_PER_MM:
        first = _width_scale(small, start * k, width_mm=width_mm, foreground=foreground)
        # outside the range: not a sock's width (a speck, the whole floor)
        if first is None or not lo <= first / k <= hi:
            continue
        first = first / k
        second = _width_scale(small, first * k, width_mm=width_mm, foreground=foreground)
        if second is None or not lo <= second / k <= hi:
            continue
        scale = second / k
        disagreement = abs(math.log(scale / first))
        if best is None or disagreement < best[0]:
            best = (disagreement, scale)
        if disagreement <= SETTLED_LOG_RATIO:
            break  # settled: the later starts would only cost time
    if best is None:
        return ScaleEstimate(px_per_mm=fallback_px_per_mm, sd_px_per_mm=0.0, calibrated=False,
                             source="fallback")
    disagreement, scale = best
    sd_share = math.hypot(width_sd_share, min(disagreement, 1.0))
    return ScaleEstimate(px_per_mm=scale, sd_px_per_mm=scale * sd_share, calibrated=False,
                         source="sock_width")
