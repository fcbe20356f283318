"""Pairing signature of one flat, rightside-out sock, and its layout.

The signature of a flat, rightside-out sock stacks four cues, each normalised on its own
(paper Sec. V-D): micro texture (LBP histogram of the sock), macro texture (LBP histogram of the
image downscaled by two), colour (19 hue bins + 1 non-colour bin) and size (length and width of
the sock's minimum-area rectangle, in millimetres divided by :data:`SIZE_SCALE_MM`), then the
design cues of :mod:`daemon.perception.pairing.design` (colour bands, stripe and pattern
spectra, pattern-scale LBP, shape, stitch spectrum, colour presence). :func:`default_layout`
says where each cue lies in the stacked vector; distances and matching are in
:mod:`daemon.perception.pairing.matching`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from daemon.perception.checks import check_mask, check_positive, check_rgb
from daemon.perception.pairing.design import DESIGN_CUE_LENGTHS, DESIGN_CUES, design_cues
from daemon.perception.texture.color import N_BINS as N_COLOR_BINS
from daemon.perception.texture.color import hue_histogram
from daemon.perception.texture.lbp import N_BINS as LBP_BINS
from daemon.perception.texture.lbp import lbp_histogram, local_binary_pattern
from daemon.perception.texture.patches import outer_border_points

#: the paper's four cues (Table IV), first in the signature
PAPER_CUES = ("micro_lbp", "macro_lbp", "color", "size")


#: cue names in signature order: the paper's, then the design cues of
#: :mod:`daemon.perception.pairing.design` (colour bands, stripe and pattern spectra, pattern-scale
#: LBP, shape)
CUES = PAPER_CUES + DESIGN_CUES


#: version of the signature layout (stored by the inventory; bump when the layout changes)
SIGNATURE_VERSION = 2


#: cues measured in millimetres at the image scale the caller passes (the minimum-area
#: rectangle's sides; geodesic length, area and mean width): they compare only signatures taken
#: at one scale, a calibrated camera's or one frame's estimate. With scales estimated frame by
#: frame (a photograph without CameraInfo) their error swamps every other cue: real single
#: socks photographed twice differ in the shape term alone by 0.6 chi2 (x 190 as learned).
SCALE_CUES = ("size", "shape")


#: the cues a change of the sock's state (turned rightside out, flattened) leaves: its colours,
#: where they sit along the sock, and small areas of another colour
COLOUR_CUES = ("color", "color_bands", "color_presence")


#: size cue unit: millimetres per signature unit (a 250 mm sock becomes 2.5)
SIZE_SCALE_MM = 100.0


#: socks are resampled to this scale before the texture cues (pose- and zoom-stable LBP)
CANONICAL_PX_PER_MM = 2.0


#: LBP method of the texture cues (scikit-image's 8-bit operator, radius 1, 256 bins)
LBP_METHOD = "default"


#: fewest mask pixels (after resampling and erosion) a signature accepts
MIN_SIGNATURE_PIXELS = 50


@dataclass(frozen=True)
class SignatureLayout:
    """Where each cue lies in a stacked signature: ``slices[cue] -> slice``."""

    slices: dict

    @property
    def length(self) -> int:
        return max(s.stop for s in self.slices.values())

    def weight_vector(self, cue_weights: dict | None) -> np.ndarray:
        """(D,) float64 per-element weights from per-cue weights (missing cues weigh 1)."""
        w = np.ones(self.length, dtype=np.float64)
        for cue, weight in (cue_weights or {}).items():
            if cue not in self.slices:
                raise ValueError(f"unknown cue {cue!r}; known cues are {list(self.slices)}")
            if not np.isfinite(weight) or weight < 0:
                raise ValueError(f"cue weight for {cue!r} must be finite and >= 0, got {weight}")
            w[self.slices[cue]] = weight
        return w

    def only(self, cue: str) -> dict:
        """Cue weights that keep one cue and zero the others (pairing by a single cue)."""
        if cue not in self.slices:
            raise ValueError(f"unknown cue {cue!r}; known cues are {list(self.slices)}")
        return {c: (1.0 if c == cue else 0.0) for c in self.slices}


def make_layout(n_lbp_bins: int, n_color_bins: int = 20, *,
                design_lengths: dict | None = None) -> SignatureLayout:
    """Signature layout: the paper's cues for LBP histograms of ``n_lbp_bins`` bins and a colour
    histogram of ``n_color_bins``, then the design cues ``{cue: length}`` in order (None: none,
    the paper's layout alone)."""
    if n_lbp_bins < 1 or n_color_bins < 1:
        raise ValueError(f"bin counts must be >= 1, got lbp={n_lbp_bins}, color={n_color_bins}")
    a = n_lbp_bins
    b = 2 * n_lbp_bins
    c = b + n_color_bins
    slices = {"micro_lbp": slice(0, a), "macro_lbp": slice(a, b),
              "color": slice(b, c), "size": slice(c, c + 2)}
    start = c + 2
    for cue, length in (design_lengths or {}).items():
        if cue in slices or length < 1:
            raise ValueError(f"design cue {cue!r} needs a new name and length >= 1, got {length}")
        slices[cue] = slice(start, start + int(length))
        start += int(length)
    return SignatureLayout(slices)


def default_layout() -> SignatureLayout:
    """Layout of :func:`sock_signature`: the paper's cues (256-bin LBP histograms, 20-bin colour,
    2 sizes), then the design cues (:data:`DESIGN_CUES`)."""
    return make_layout(LBP_BINS[LBP_METHOD], N_COLOR_BINS, design_lengths=DESIGN_CUE_LENGTHS)


def validate_signatures(signatures, *, length: int | None = None) -> np.ndarray:
    """Check an (n, D) array of signatures; return it as C-contiguous float64.

    Raises ValueError on a wrong shape or length, non-finite or negative values.
    """
    x = np.asarray(signatures, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"signatures must be a 2-D (n_socks, D) array, got shape {x.shape}")
    if length is not None and x.shape[1] != length:
        raise ValueError(f"signatures must have length {length}, got {x.shape[1]}")
    if x.shape[1] == 0:
        raise ValueError("signatures must have at least one element each, got length 0")
    bad = ~np.isfinite(x).all(axis=1)
    if bad.any():
        raise ValueError(f"signatures must be finite; rows {np.flatnonzero(bad)[:10].tolist()} "
                         "hold NaN or inf")
    neg = (x < 0).any(axis=1)
    if neg.any():
        raise ValueError(f"signatures must be non-negative (histograms, sizes); rows "
                         f"{np.flatnonzero(neg)[:10].tolist()} hold negative values")
    return np.ascontiguousarray(x)


def without_scale_cues(cue_weights: dict) -> dict:
    """``cue_weights`` with the :data:`SCALE_CUES` weighing 0 (signatures whose image scales
    differ or were estimated apart)."""
    return {**cue_weights, **{c: 0.0 for c in SCALE_CUES}}


def only_cues(cue_weights: dict, cues) -> dict:
    """``cue_weights`` keeping ``cues`` and weighing every other cue 0."""
    unknown = set(cues) - set(CUES)
    if unknown:
        raise ValueError(f"unknown cues {sorted(unknown)}; known cues are {list(CUES)}")
    return {c: (float(cue_weights.get(c, 0.0)) if c in cues else 0.0) for c in CUES}


def weighted_signatures(signatures, *, layout: SignatureLayout | None = None,
                        cue_weights: dict | None = None) -> np.ndarray:
    """Signatures with each cue block scaled by its weight (chi2 then equals the weighted sum)."""
    x = validate_signatures(signatures, length=None if layout is None else layout.length)
    if layout is None or not cue_weights:
        return x
    return x * layout.weight_vector(cue_weights)[None, :]


def _code_permutation(bit_map) -> np.ndarray:
    """(256,) code table moving bit i to bit_map(i): the LBP code of a mirrored/rotated image."""
    codes = np.arange(256)
    out = np.zeros(256, dtype=np.intp)
    for i in range(8):
        out |= ((codes >> i) & 1) << bit_map(i)
    return out


# bit i samples the neighbour at angle 2 pi i / 8 (x right, y up): mirroring x maps the angle
# t to pi - t, mirroring y maps it to -t, a half turn to t + pi
_SYMMETRIES = (_code_permutation(lambda i: (4 - i) % 8), _code_permutation(lambda i: (-i) % 8),
               _code_permutation(lambda i: (i + 4) % 8))


def _symmetrised(hist: np.ndarray) -> np.ndarray:
    """Average a 256-bin default-LBP histogram over the symmetries of a rectangle (both mirrors
    and the half turn): the same for a sock, its mirror image (the other foot) and its turn."""
    return (hist + sum(hist[p] for p in _SYMMETRIES)) / 4.0


def canonical_sock(rgb, mask, *, px_per_mm: float):
    """Cut the sock out, scaled to :data:`CANONICAL_PX_PER_MM` and turned so that its long axis
    (of the minimum-area rectangle) runs along x.

    Returns
    -------
    rgb_c : (h, w, 3) uint8
    mask_c : (h, w) bool, eroded by one pixel so no background enters the texture statistics
    size_mm : (2,) float64, (long side, short side) of the minimum-area rectangle, mm
    """
    rgb = check_rgb(rgb)
    mask = check_mask(mask, rgb.shape[:2])
    px_per_mm = check_positive(px_per_mm, "px_per_mm")
    m8 = mask.view(np.uint8)
    n_pixels = int(np.count_nonzero(m8))
    if n_pixels < 3:
        raise ValueError(f"sock mask needs at least 3 pixels, got {n_pixels}")
    # the rectangle and the box depend only on the extremes, which lie on the outer borders
    pts = outer_border_points(mask)
    (cx, cy), (w, h), angle = cv2.minAreaRect(pts)
    size_mm = np.array([max(w, h), min(w, h)], dtype=np.float64) / px_per_mm
    if w < h:
        angle += 90.0
    # crop with a margin, downscale (area averaging: no aliasing), then rotate at the new scale
    x0, y0, bw, bh = cv2.boundingRect(pts)
    pad = 4
    x0, y0 = max(0, x0 - pad), max(0, y0 - pad)
    x1, y1 = min(rgb.shape[1], x0 + bw + 2 * pad), min(rgb.shape[0], y0 + bh + 2 * pad)
    crop = rgb[y0:y1, x0:x1]
    cmask = m8[y0:y1, x0:x1]
    scale = CANONICAL_PX_PER_MM / px_per_mm
    nw, nh = max(1, round(crop.shape[1] * scale)), max(1, round(crop.shape[0] * scale))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    crop = cv2.resize(crop, (nw, nh), interpolation=interp)
    cmask = cv2.resize(cmask * np.uint8(255), (nw, nh), interpolation=interp) >= 128
    sx, sy = nw / (x1 - x0), nh / (y1 - y0)
    centre = ((cx - x0) * sx, (cy - y0) * sy)
    long_px = size_mm[0] * CANONICAL_PX_PER_MM + 2 * pad
    short_px = size_mm[1] * CANONICAL_PX_PER_MM + 2 * pad
    out_w, out_h = int(np.ceil(long_px)), int(np.ceil(short_px))
    rot = cv2.getRotationMatrix2D(centre, angle, 1.0)
    rot[0, 2] += out_w / 2.0 - centre[0]
    rot[1, 2] += out_h / 2.0 - centre[1]
    rgb_c = cv2.warpAffine(crop, rot, (out_w, out_h), flags=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
    mask_c = cv2.warpAffine(cmask.view(np.uint8) * np.uint8(255), rot, (out_w, out_h),
                            flags=cv2.INTER_LINEAR, borderValue=0) >= 128
    mask_c = cv2.erode(mask_c.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    return rgb_c, mask_c, size_mm


def sock_signature(rgb, mask, *, px_per_mm: float) -> np.ndarray:
    """Pairing signature of one flat, rightside-out sock.

    Parameters
    ----------
    rgb : (H, W, 3) uint8 image
    mask : (H, W) bool, the sock's pixels
    px_per_mm : float > 0, image scale at the sock

    Returns
    -------
    signature : (D,) float64, D = ``default_layout().length``. The paper's cues: micro LBP (256,
        sums to 1), macro LBP on the image downscaled by two (256, sums to 1), colour (20, sums
        to 1; the 19 hue bins smoothed circularly with [1/4, 1/2, 1/4], the non-colour bin as
        is), size (long, short side in units of :data:`SIZE_SCALE_MM`); then the design cues of
        :func:`daemon.perception.pairing.design.design_cues` (colour bands along the sock, stripe
        and pattern spectra, pattern-scale LBP, shape), see that module.

    Notes
    -----
    Pose: the sock is resampled to :data:`CANONICAL_PX_PER_MM` and turned so its long axis runs
    along x; the LBP histograms are averaged over both mirrors and the half turn, so a sock, its
    turned copy and its mirror image (left and right socks of a pair) give the same texture cues.
    """
    rgb_c, mask_c, size_mm = canonical_sock(rgb, mask, px_per_mm=px_per_mm)
    if int(mask_c.sum()) < MIN_SIGNATURE_PIXELS:
        raise ValueError(f"sock too small for a signature: {int(mask_c.sum())} pixels at "
                         f"{CANONICAL_PX_PER_MM} px/mm, need {MIN_SIGNATURE_PIXELS}")
    gray = cv2.cvtColor(rgb_c, cv2.COLOR_RGB2GRAY)
    micro = _symmetrised(lbp_histogram(local_binary_pattern(gray, method=LBP_METHOD),
                                       mask=mask_c, method=LBP_METHOD))
    half = (max(1, gray.shape[1] // 2), max(1, gray.shape[0] // 2))
    gray2 = cv2.resize(gray, half, interpolation=cv2.INTER_AREA)
    mask2 = cv2.resize(mask_c.view(np.uint8) * np.uint8(255), half,
                       interpolation=cv2.INTER_AREA) == 255
    if not mask2.any():
        raise ValueError("sock too small for the macro texture cue at half resolution")
    macro = _symmetrised(lbp_histogram(local_binary_pattern(gray2, method=LBP_METHOD),
                                       mask=mask2, method=LBP_METHOD))
    color = soft_hue(hue_histogram(rgb_c, mask=mask_c))
    design = design_cues(rgb_c, mask_c, px_per_mm=CANONICAL_PX_PER_MM, symmetrise=_symmetrised)
    return np.concatenate([micro, macro, color, size_mm / SIZE_SCALE_MM]
                          + [design[c] for c in DESIGN_CUES])


#: circular smoothing of the 19 hue bins: a hue near a bin edge (lighting, white balance, dye
#: lot) then counts in both neighbours, which makes mates' chi2 far less noisy; chosen on the
#: pairing benchmark's tuning pool among no smoothing and wider kernels (``bench/pairing.py``
#: ``tuning``, which reports whether the tuning pool still prefers it)
HUE_KERNEL = (0.25, 0.5, 0.25)


def soft_hue(hist: np.ndarray, *, kernel=HUE_KERNEL) -> np.ndarray:
    """(20,) hue histogram with its 19 hue bins smoothed circularly by the 3-tap ``kernel``
    (previous, own, next bin); the non-colour bin kept."""
    k = np.asarray(kernel, dtype=np.float64)
    if k.shape != (3,) or (k < 0).any() or not np.isclose(k.sum(), 1.0):
        raise ValueError(f"kernel must be 3 non-negative weights summing to 1, got {kernel}")
    hue = hist[:-1]
    out = hist.copy()
    out[:-1] = k[0] * np.roll(hue, 1) + k[1] * hue + k[2] * np.roll(hue, -1)
    return out
