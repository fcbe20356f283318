"""Design cues of a sock for pairing: what tells two socks of the same stitch apart.

The paper's four cues (micro / macro LBP, a global hue histogram, the size) carry little identity
in a drawer where many socks share a stitch and a few yarn colours: mates are told apart by their
*design*, i.e. where the colours sit along the sock (cuff, heel, toe, colour blocks), the stripe
layout along the leg and the scale of the pattern. These cues measure that, in millimetres, from
the flat rightside-out sock's image and mask (any camera scale: the sock is resampled first).

Coordinates along the sock
--------------------------
A flat sock lies sideways as a bent tube (leg and foot meet at the heel at 105-130 degrees), so a
straight image axis does not follow it. :func:`axis_coordinates` uses the *geodesic* distance
inside the mask instead: from a far point find one end ``A`` (the point of the mask geodesically
farthest from it), from ``A`` the other end ``B``; each pixel's position along the sock is
``u = d_A / (d_A + d_B)`` in [0, 1] and the sock's length is ``d_A(B)``. Which end is the opening
is not known (the sock may lie either way, and be mirrored): every cue below is invariant to
swapping ``A`` and ``B`` and to mirror images.

Cues (all histograms L1-normalised, so chi-squared distances apply)
-----------------------------------------------------------------
- ``color_bands``: colour words (:func:`colour_words`: 12 soft hue bins for coloured pixels, 4
  soft value bins for the colourless ones) in :data:`N_BANDS` bands along ``u``; bands ``b`` and
  ``N-1-b`` are combined as their mean and their half absolute difference (unchanged when the ends
  swap), so a red cuff + toe on a blue sock differs from red stripes all along.
- ``stripe_spectrum``: the power spectrum of the sock's mean Lab colour profile along the sock
  (1 mm bins of ``d_A``), pooled in :data:`N_PERIOD_BINS` log-spaced period bands from
  :data:`MIN_PERIOD_MM` to :data:`MAX_PERIOD_MM`, per channel (L, a, b): stripe and chevron
  periods, colour-block rhythm. A power spectrum is the same for the reversed profile.
- ``pattern_spectrum``: the 2-D power spectrum of the luminance at 1 px/mm, pooled in period bands
  (same range) and 3 orientation bands relative to the sock's principal axis, folded so that a
  mirror image lands in the same bin: dots vs stripes vs argyle, and their scale.
- ``pattern_lbp``: the 256-bin LBP histogram at :data:`PATTERN_PX_PER_MM` (0.5 px/mm: the
  operator then spans the pattern, not the stitch), averaged over the mirror and turn symmetries.
- ``shape``: the geodesic length, the area and the mean width (area / length) of the sock, in
  units of 100 mm, 10^4 mm^2 and 100 mm: steadier than the minimum-area rectangle of a bent sock.
- ``stitch_spectrum``: the radial power spectrum of the high-passed luminance (the design, above
  :data:`STITCH_HIGHPASS_MM`, removed) in :data:`N_STITCH_BINS` log-spaced period bands from
  :data:`MIN_STITCH_MM` to :data:`MAX_STITCH_MM`: the knit's stitch size, which mates share and
  which varies between designs (needs ~2 px/mm: at coarser scales the bands below two pixels stay
  empty, the same for every sock of that camera).
- ``color_presence``: the square root of the sock's colour-word histogram, renormalised: small
  areas of another colour (a logo, a thin stripe, a heel in another yarn) weigh far more than in
  the plain histogram.

The colour cues read the mask eroded by 1 mm, so the edge pixels that blend with the background
do not count.
"""

from __future__ import annotations

import cv2
import numpy as np

from daemon.perception.texture.lbp import lbp_histogram, local_binary_pattern

#: scale (px/mm) of the geodesic coordinates, the colour bands and the 2-D spectrum
DESIGN_PX_PER_MM = 1.0
#: scale of the pattern-scale LBP
PATTERN_PX_PER_MM = 0.5
#: colour bands along the sock (mirror pairs b, N-1-b are folded)
N_BANDS = 6
#: colour words: soft hue bins for coloured pixels, soft value bins for colourless ones
N_HUE_WORDS = 12
N_VALUE_WORDS = 4
#: period bands of both spectra (log-spaced), mm
N_PERIOD_BINS = 10
MIN_PERIOD_MM = 4.0
MAX_PERIOD_MM = 80.0
#: orientation bands of the 2-D spectrum (folded to [0, pi/2] from the principal axis)
N_ORIENTATION_BINS = 3
#: stitch spectrum: period bands (log-spaced) and the high-pass that removes the design, mm
N_STITCH_BINS = 12
MIN_STITCH_MM = 1.0
MAX_STITCH_MM = 4.0
STITCH_HIGHPASS_MM = 2.5
#: units of the shape cue: length and width per 100 mm, area per 10^4 mm^2
SHAPE_LENGTH_SCALE_MM = 100.0
SHAPE_AREA_SCALE_MM2 = 1.0e4

_N_WORDS = N_HUE_WORDS + N_VALUE_WORDS

#: length of each design cue in the signature
DESIGN_CUE_LENGTHS = {
    "color_bands": (N_BANDS // 2 * 2 + N_BANDS % 2) * _N_WORDS,
    "stripe_spectrum": 3 * N_PERIOD_BINS,
    "pattern_spectrum": N_PERIOD_BINS * N_ORIENTATION_BINS,
    "pattern_lbp": 256,
    "shape": 3,
    "stitch_spectrum": N_STITCH_BINS,
    "color_presence": N_HUE_WORDS + N_VALUE_WORDS,
}
DESIGN_CUES = tuple(DESIGN_CUE_LENGTHS)


def colour_words(rgb: np.ndarray, *, min_saturation: float = 0.25,
                 min_value: float = 0.15) -> np.ndarray:
    """Soft colour words of each pixel: (H, W, 16) float32, each pixel's weights sum to 1.

    A pixel's weight is split between "coloured" (12 hue words, linear interpolation between the
    two nearest hue centres, circularly) and "colourless" (4 value words, linear interpolation),
    with a soft ramp around ``min_saturation`` / ``min_value`` so a colour near a threshold does
    not jump between word families (white balance and shading vary between photographs).

    Parameters
    ----------
    rgb : (H, W, 3) uint8
    """
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL).astype(np.float32) * np.float32(1 / 255)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    coloured = (np.clip((s - min_saturation) / 0.15 + 0.5, 0.0, 1.0)
                * np.clip((v - min_value) / 0.10 + 0.5, 0.0, 1.0))
    out = np.zeros(rgb.shape[:2] + (_N_WORDS,), np.float32)
    pos = h * N_HUE_WORDS - 0.5
    lo = np.floor(pos)
    frac = pos - lo
    lo = lo.astype(np.int64) % N_HUE_WORDS
    hi = (lo + 1) % N_HUE_WORDS
    rows, cols = np.indices(rgb.shape[:2])
    # each fancy-indexed update below touches one word per pixel (no repeated index), so plain
    # += is exact; lo != hi, and where vlo == vhi (clipped ends) vfrac is 0
    out[rows, cols, lo] += coloured * (1.0 - frac)
    out[rows, cols, hi] += coloured * frac
    vpos = np.clip(v * N_VALUE_WORDS - 0.5, 0.0, N_VALUE_WORDS - 1.0)
    vlo = np.floor(vpos).astype(np.int64)
    vfrac = vpos - vlo
    vhi = np.minimum(vlo + 1, N_VALUE_WORDS - 1)
    grey = 1.0 - coloured
    out[rows, cols, N_HUE_WORDS + vlo] += grey * (1.0 - vfrac)
    out[rows, cols, N_HUE_WORDS + vhi] += grey * vfrac
    return out


def _largest_component(mask: np.ndarray) -> np.ndarray:
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.view(np.uint8), connectivity=8)
    if n <= 2:
        return mask
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return lab == k


def _geodesic(mask: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Geodesic distance (px, 8-connected, diagonal sqrt 2) from ``start`` inside ``mask``."""
    from skimage.graph import MCP_Geometric

    cost = np.where(mask, 1.0, np.inf)
    dist, _ = MCP_Geometric(cost, fully_connected=True).find_costs([start])
    return np.where(mask, dist, np.inf)


def axis_coordinates(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Geodesic coordinates along a sock (see the module docstring).

    Parameters
    ----------
    mask : (H, W) bool, the sock at :data:`DESIGN_PX_PER_MM` (one connected region is used: the
        largest)

    Returns
    -------
    u : (H, W) float64, position along the sock in [0, 1] (nan outside the region)
    d_a : (H, W) float64, geodesic distance from end ``A`` in px (nan outside)
    length_px : float, geodesic distance between the two ends
    """
    region = _largest_component(mask)
    ys, xs = np.nonzero(region)
    if len(ys) < 3:
        raise ValueError(f"sock mask needs at least 3 pixels for its axis, got {len(ys)}")
    # a start far from the centroid, then the two ends by farthest-point steps
    far = int(np.argmax((ys - ys.mean()) ** 2 + (xs - xs.mean()) ** 2))
    d0 = _geodesic(region, (ys[far], xs[far]))
    a = np.unravel_index(np.argmax(np.where(region, d0, -1.0)), region.shape)
    d_a = _geodesic(region, a)
    b = np.unravel_index(np.argmax(np.where(region, d_a, -1.0)), region.shape)
    d_b = _geodesic(region, b)
    length_px = float(d_a[b])
    total = d_a + d_b
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(region & (total > 0), d_a / np.where(total > 0, total, 1.0), np.nan)
    return u, np.where(region, d_a, np.nan), length_px


def _fold_bands(hists: np.ndarray) -> np.ndarray:
    """(N, k) band histograms -> folded (mean and half |difference| of bands b and N-1-b)."""
    n = len(hists)
    parts = []
    for b in range(n // 2):
        a, c = hists[b], hists[n - 1 - b]
        parts += [(a + c) / 2.0, np.abs(a - c) / 2.0]
    if n % 2:
        parts.append(hists[n // 2])
    return np.concatenate(parts)


def _period_bins(freq_per_mm: np.ndarray) -> np.ndarray:
    """Index of the log-spaced period band of each frequency (-1: outside the range)."""
    with np.errstate(divide="ignore"):
        log_period = -np.log(freq_per_mm)
    edges = np.linspace(np.log(MIN_PERIOD_MM), np.log(MAX_PERIOD_MM), N_PERIOD_BINS + 1)
    idx = np.digitize(log_period, edges) - 1
    return np.where((idx >= 0) & (idx < N_PERIOD_BINS), idx, -1)


def _normalised(h: np.ndarray) -> np.ndarray:
    total = float(h.sum())
    if not np.isfinite(total) or total <= 0:
        return np.full(h.shape, 1.0 / h.size)
    return h / total


def _stripe_spectrum(lab: np.ndarray, region: np.ndarray, d_a: np.ndarray) -> np.ndarray:
    """(3 * N_PERIOD_BINS,) power of the Lab profile along the sock per period band."""
    pos = np.floor(d_a[region] / DESIGN_PX_PER_MM).astype(np.int64)   # 1 mm bins
    n = int(pos.max()) + 1
    count = np.bincount(pos, minlength=n).astype(np.float64)
    ok = count > 0
    size = 1
    while size < 2 * n:
        size *= 2
    freq = np.fft.rfftfreq(size, d=1.0)          # cycles per mm
    bins = _period_bins(freq)
    keep = bins >= 0
    window = np.hanning(n)
    out = []
    for ch in range(3):
        mean = np.bincount(pos, weights=lab[..., ch][region], minlength=n)
        prof = np.interp(np.arange(n), np.flatnonzero(ok), mean[ok] / count[ok])
        prof = (prof - prof.mean()) * window
        power = np.abs(np.fft.rfft(prof, n=size)) ** 2
        out.append(np.bincount(bins[keep], weights=power[keep], minlength=N_PERIOD_BINS))
    return _normalised(np.concatenate(out))


def _pattern_spectrum(gray: np.ndarray, region: np.ndarray) -> np.ndarray:
    """(N_PERIOD_BINS * N_ORIENTATION_BINS,) 2-D luminance power per period and orientation band
    (orientation from the region's principal axis, folded for mirror images)."""
    inner = cv2.erode(region.view(np.uint8), np.ones((3, 3), np.uint8)).astype(np.float32)
    if inner.sum() < 16:
        inner = region.astype(np.float32)
    g = gray.astype(np.float32)
    mean = float((g * inner).sum() / inner.sum())
    win = cv2.GaussianBlur(inner, (0, 0), 2.0)
    z = (g - mean) * win
    ys, xs = np.nonzero(region)
    cov = np.cov(np.vstack([xs, ys]).astype(np.float64))
    evals, evecs = np.linalg.eigh(cov)
    axis_angle = float(np.arctan2(evecs[1, 1], evecs[0, 1]))   # major axis, image frame
    size = 1
    while size < max(z.shape):
        size *= 2
    size = max(size, 64)
    power = np.abs(np.fft.rfft2(z, s=(size, size))) ** 2
    fy = np.fft.fftfreq(size, d=1.0 / DESIGN_PX_PER_MM)[:, None]
    fx = np.fft.rfftfreq(size, d=1.0 / DESIGN_PX_PER_MM)[None, :]
    radial = np.broadcast_to(np.hypot(fx, fy), power.shape)
    pbin = _period_bins(radial)
    # angle of each frequency from the major axis, folded to [0, pi/2] (mirror and turn)
    ang = np.mod(np.arctan2(fy, fx) - axis_angle, np.pi)
    ang = np.minimum(ang, np.pi - ang)
    obin = np.minimum((ang / (np.pi / 2) * N_ORIENTATION_BINS).astype(np.int64),
                      N_ORIENTATION_BINS - 1)
    obin = np.broadcast_to(obin, power.shape)
    keep = pbin >= 0
    hist = np.bincount(pbin[keep] * N_ORIENTATION_BINS + obin[keep], weights=power[keep],
                       minlength=N_PERIOD_BINS * N_ORIENTATION_BINS)
    return _normalised(hist)


def _stitch_spectrum(gray: np.ndarray, mask: np.ndarray, *, px_per_mm: float) -> np.ndarray:
    """(N_STITCH_BINS,) radial power of the high-passed luminance per stitch-period band."""
    g = gray.astype(np.float32)
    inner = cv2.erode(mask.view(np.uint8), np.ones((5, 5), np.uint8)).astype(np.float32)
    if inner.sum() < 16:
        inner = mask.astype(np.float32)
    high = g - cv2.GaussianBlur(g, (0, 0), STITCH_HIGHPASS_MM * px_per_mm)
    z = high * cv2.GaussianBlur(inner, (0, 0), 2.0) * inner
    size = 64
    while size < max(z.shape):
        size *= 2
    power = np.abs(np.fft.rfft2(z, s=(size, size))) ** 2
    fy = np.fft.fftfreq(size, d=1.0 / px_per_mm)[:, None]
    fx = np.fft.rfftfreq(size, d=1.0 / px_per_mm)[None, :]
    radial = np.broadcast_to(np.hypot(fx, fy), power.shape)
    with np.errstate(divide="ignore"):
        log_period = -np.log(radial)
    edges = np.linspace(np.log(MIN_STITCH_MM), np.log(MAX_STITCH_MM), N_STITCH_BINS + 1)
    idx = np.digitize(log_period, edges) - 1
    keep = (idx >= 0) & (idx < N_STITCH_BINS)
    return _normalised(np.bincount(idx[keep], weights=power[keep], minlength=N_STITCH_BINS))


def design_cues(rgb_c: np.ndarray, mask_c: np.ndarray, *, px_per_mm: float,
                symmetrise) -> dict:
    """The design cues of one sock, cut out at a known scale.

    Parameters
    ----------
    rgb_c : (h, w, 3) uint8, the sock's crop (any rotation)
    mask_c : (h, w) bool, its pixels
    px_per_mm : float > 0, scale of the crop
    symmetrise : callable mapping a 256-bin default-LBP histogram to its average over the mirror
        and turn symmetries (``daemon.perception.pairing.signature``'s)

    Returns
    -------
    {cue: (DESIGN_CUE_LENGTHS[cue],) float64} for each cue of :data:`DESIGN_CUES`
    """
    f = DESIGN_PX_PER_MM / px_per_mm
    size = (max(1, round(rgb_c.shape[1] * f)), max(1, round(rgb_c.shape[0] * f)))
    interp = cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
    rgb1 = cv2.resize(rgb_c, size, interpolation=interp)
    m1 = cv2.resize(mask_c.view(np.uint8) * np.uint8(255), size, interpolation=interp) >= 128
    if int(m1.sum()) < 20:
        raise ValueError(f"sock too small for the design cues: {int(m1.sum())} pixels at "
                         f"{DESIGN_PX_PER_MM} px/mm, need 20")
    u, d_a, length_px = axis_coordinates(m1)
    region = np.isfinite(u)
    inner = cv2.erode(region.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    if int(inner.sum()) < 10:
        inner = region

    all_words = colour_words(rgb1)
    presence = np.sqrt(_normalised(all_words[inner].sum(axis=0).astype(np.float64)))
    words = all_words[inner]
    band = np.minimum((u[inner] * N_BANDS).astype(np.int64), N_BANDS - 1)
    hists = np.stack([np.bincount(band, weights=words[:, k], minlength=N_BANDS)
                      for k in range(_N_WORDS)], axis=1)
    hists = hists / np.maximum(hists.sum(axis=1, keepdims=True), 1e-12)
    bands = _normalised(_fold_bands(hists))

    lab = cv2.cvtColor(rgb1, cv2.COLOR_RGB2LAB).astype(np.float64)
    stripes = _stripe_spectrum(lab, region, d_a)
    gray1 = cv2.cvtColor(rgb1, cv2.COLOR_RGB2GRAY)
    pattern = _pattern_spectrum(gray1, region)

    fp = PATTERN_PX_PER_MM / px_per_mm
    psize = (max(1, round(rgb_c.shape[1] * fp)), max(1, round(rgb_c.shape[0] * fp)))
    gray_p = cv2.resize(cv2.cvtColor(rgb_c, cv2.COLOR_RGB2GRAY), psize, interpolation=cv2.INTER_AREA)
    mask_p = cv2.resize(mask_c.view(np.uint8) * np.uint8(255), psize,
                        interpolation=cv2.INTER_AREA) == 255
    if not mask_p.any():
        mask_p = cv2.resize(mask_c.view(np.uint8) * np.uint8(255), psize,
                            interpolation=cv2.INTER_AREA) >= 128
    if not mask_p.any():
        raise ValueError(f"sock too small for the pattern-scale LBP at {PATTERN_PX_PER_MM} px/mm")
    plbp = symmetrise(lbp_histogram(local_binary_pattern(gray_p), mask=mask_p))

    length_mm = length_px / DESIGN_PX_PER_MM
    area_mm2 = float(region.sum()) / DESIGN_PX_PER_MM ** 2
    shape = np.array([length_mm / SHAPE_LENGTH_SCALE_MM, area_mm2 / SHAPE_AREA_SCALE_MM2,
                      area_mm2 / max(length_mm, 1.0) / SHAPE_LENGTH_SCALE_MM])
    stitch = _stitch_spectrum(cv2.cvtColor(rgb_c, cv2.COLOR_RGB2GRAY), mask_c, px_per_mm=px_per_mm)
    return {"color_bands": bands, "stripe_spectrum": stripes, "pattern_spectrum": pattern,
            "pattern_lbp": plbp, "shape": shape, "stitch_spectrum": stitch,
            "color_presence": _normalised(presence)}
