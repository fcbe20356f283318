"""Sock segmentation: one mask per sock, on the paper's green cloth or on a uniform floor/sheet.

Backgrounds
-----------
``green``: the paper's set-up. The cloth's colour is modelled in chroma only (CIE a*, b*), so
shadows on it (darker, same chroma) stay background while green socks and green stripes, whose
chroma differs from the cloth's, are kept (a hue test alone would cut them out).

``uniform``: a plain sheet or floor (grey, white, marble...), possibly with a lighting gradient.
The background colour is modelled as a smooth (quadratic) function of image position in CIE Lab,
fitted robustly (iteratively re-weighted least squares, started from the image border, then on the
pixels that agree with it, which are the majority); a pixel is sock when its colour distance to
that surface, in units of the background's own robust spread, exceeds ``threshold``. Local texture
contrast (the socks' knit against a smooth sheet) is added to the score so that white socks on a
light sheet still separate.

``auto``: green when most of the image border is green cloth, else uniform.

Resolution
----------
The masks are found on a working copy at about ``work_px_per_mm`` (1 px/mm; at most
``work_max_px`` on the long side): a sock is then ~90 px wide, plenty for the morphology and the
splitting, and a 1280x960 frame costs a few milliseconds. Each sock's outline is then refined at
the input resolution: inside a band of one working pixel around the working-resolution outline,
the background score is interpolated (bilinearly) to the full-resolution pixels and thresholded
again, so contours keep sub-working-pixel accuracy.

Clean-up (all sizes in mm)
--------------------------
Closing then opening with a disk of ``2 mm`` (gaps in the knit, thin background texture such as
veins or wrinkles), holes filled, specks under ``min_area_mm2`` dropped, and objects lying along the
image border for more than ``max_border_contact_mm`` (the edge of the sheet, a floor strip, a
blanket) dropped: a sock cut by the image border touches it for at most about its width.

Touching socks
--------------
Each connected foreground component is split by a marker-controlled watershed on its distance
transform (:func:`split_touching`): markers are the "cores" where the distance is at least
``1 - split_h`` of the component's largest inscribed radius (and at least ``min_sock_width_mm / 2``).
Two socks touching through a neck narrower than their bodies give two cores; then pieces whose
shared boundary is wider than ``neck_ratio`` of the smaller piece's own radius are merged back (one
sock whose width varies along its length is not cut), unless the merged piece would be wider than
a sock can be (``max_sock_width_mm``) and much fatter than either piece.

Socks lying side by side along their length have no neck. A region bigger (``max_sock_area_mm2``)
or wider (``max_sock_width_mm``) than one sock is cut by the straight line between two notches of
its outline that leaves two thinner, sock-sized pieces (:func:`split_side_by_side`); optionally
(``edge_splits``) a region is also cut along its strong edges (:func:`split_at_edges`). Pieces
cut across one sock are joined again when their shared boundary is as wide as they are and the
union is not too big or fat for one sock (:func:`rejoin_pieces`). Regions that come from any split are flagged ``touching_others=True``.
Socks lying on top of one another are not separated (documented limitation).

White socks on a light sheet
----------------------------
Their colour is the sheet's; on uniform backgrounds they are found by their lightness above the
sheet around them (a morphological opening wider than a sock estimates the sheet), cut at strong
edges into bodies that must be compact and outlined (:func:`bright_sock_cores`). This finds many
but not all of them on the real photographs (see ``bench/out/segmentation.json``). The preset
``sheet`` finds them as instances instead
(:func:`daemon.perception.segment.instances.sheet_watershed`): each sock grown from its own
core, lighter than the sheet or unlike it, to the strongest edges around it, neighbours kept
apart where a shadow, a crease or a gap of sheet lies between them. Its sizes are in mm, so it
needs the scale about right (within some 20%): a camera with CameraInfo.

Photographs (preset ``photo``)
------------------------------
A phone photograph of a pile has no latency budget but close-lying socks: the gaps between mates
are a few mm, lost on a 640 px working copy. With ``SegmentOptions.preset("photo")`` the photo is worked at
its own resolution (1600 px), the sheet is modelled locally
(:func:`daemon.perception.segment.sheet.local_sheet_score`: its folds and light fall-off are
followed, white socks stand out by being lighter than the sheet around them, on a copy smoothed
over 5 mm where the sheet's mottle averages out), white socks found as outlines only are filled
(:func:`~daemon.perception.segment.sheet.complete_outlines`) and grown into the lighter areas that
touch them (:func:`~daemon.perception.segment.sheet.grow_into_light`), and a region is cut side
by side only when its medial ridge (:func:`sock_width_px`) is wider than one sock (a long
striped sock is bigger than ``max_sock_area_mm2`` but only one sock wide). The scale comes from
the socks' medial width (:func:`estimate_px_per_mm`), which does not depend on the split. On
the two coloured real piles this gives 10 regions, one sock each; the all-white piles are not
solved (their socks' bodies are found in part, so the scale estimate comes out low).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage as ndi
from skimage.segmentation import watershed

from daemon.perception.checks import check_positive, check_rgb
from daemon.perception.segment.sheet import (  # noqa: F401  (fill_holes: public here too)
    complete_outlines,
    fill_holes,
    grow_into_light,
    local_sheet_score,
)
from daemon.perception.segment.instances import cut_apart, sheet_watershed, touching_labels
from daemon.perception.segment.instances import disk_kernel as _disk
from daemon.perception.segment.options import BACKGROUNDS, PRESETS, SegmentOptions  # noqa: F401
from daemon.perception.types import SockRegion

#: nominal length of a sock lying flat (opening to toe), for :func:`estimate_px_per_mm` (mm)
NOMINAL_SOCK_LENGTH_MM = 240.0
#: a border whose larger colour group is under this share is mixed (a sock across a close-up)
MIXED_BORDER_SHARE = 0.7
#: nominal width of a sock lying flat (its tube, pressed flat), for :func:`estimate_px_per_mm` (mm)
NOMINAL_SOCK_WIDTH_MM = 90.0
#: the least median gradient (Sobel of the 8-bit Lab) the instance watershed measures edges in:
#: a phone photo's sheet or floor has about 10-20 from its texture and noise
GRADIENT_FLOOR = 8.0


def green_cloth_mask(rgb: np.ndarray, *, hue_range_deg=(70.0, 170.0),
                     min_saturation: float = 0.25, min_value: float = 0.12) -> np.ndarray:
    """Pixels of a green cloth: (H, W) bool, True where the hue is green and saturated enough."""
    hsv = cv2.cvtColor(check_rgb(rgb), cv2.COLOR_RGB2HSV)
    hue_deg = hsv[..., 0].astype(np.float32) * 2.0
    return ((hue_deg >= hue_range_deg[0]) & (hue_deg <= hue_range_deg[1])
            & (hsv[..., 1] >= min_saturation * 255) & (hsv[..., 2] >= min_value * 255))


def _border_values(image: np.ndarray, frac: float = 0.04) -> np.ndarray:
    """The pixels of a strip of ``frac`` of the short side along the four image borders."""
    h, w = image.shape[:2]
    b = max(1, int(round(min(h, w) * frac)))
    rest = image.shape[2:]
    return np.concatenate([image[:b].reshape(-1, *rest), image[-b:].reshape(-1, *rest),
                           image[:, :b].reshape(-1, *rest), image[:, -b:].reshape(-1, *rest)])


def _two_groups(samples: np.ndarray, *, iterations: int = 10) -> np.ndarray:
    """Two-means of (N, 3) colours, started from the darkest and lightest tenth (deterministic:
    the same frame gives the same groups): (N,) int labels 0/1."""
    light = samples[:, 0]
    lo, hi = np.percentile(light, (10, 90))
    centres = np.stack([samples[light <= lo].mean(axis=0), samples[light >= hi].mean(axis=0)])
    groups = np.zeros(samples.shape[0], np.int64)
    for _ in range(iterations):
        d = ((samples[:, None, :] - centres[None]) ** 2).sum(axis=2)
        groups = np.argmin(d, axis=1)
        for g in (0, 1):
            if np.any(groups == g):
                centres[g] = samples[groups == g].mean(axis=0)
    return groups


def _quadratic_design(h: int, w: int, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    y = ys / max(h - 1, 1) * 2 - 1
    x = xs / max(w - 1, 1) * 2 - 1
    return np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)


def _background_score(lab: np.ndarray, *, iterations: int, texture_weight: float,
                      use_lightness: bool, n_samples: int = 6000, return_spread: bool = False):
    """:func:`uniform_background_score` on a smoothed float32 Lab image."""
    h, w = lab.shape[:2]
    step = max(1, int(np.sqrt(h * w / n_samples)))
    grid = lab[step // 2::step, step // 2::step]
    samples = grid.reshape(-1, 3).astype(np.float64)
    ys, xs = np.mgrid[step // 2:h:step, step // 2:w:step].astype(np.float64)
    ys, xs = ys.ravel(), xs.ravel()
    design = _quadratic_design(h, w, ys, xs)
    # start from the image border (mostly floor), so that a column of socks in the middle cannot
    # pull the first fit towards itself; later rounds keep every pixel that agrees with the fit
    bw = max(1.0, 0.06 * min(h, w))
    weights = ((ys < bw) | (ys > h - 1 - bw) | (xs < bw) | (xs > w - 1 - bw)).astype(np.float64)
    # of the border, only the majority colour: a floor strip or a blanket along one edge is not
    # the sheet
    border = samples[weights > 0.5]
    if border.shape[0] >= 12:
        # a sock filling much of a close-up's frame covers a good share of the border too: the
        # border's colours are then two groups, and the larger is the floor's
        groups = _two_groups(border)
        larger = border[groups == np.argmax(np.bincount(groups, minlength=2))]
        # only where the border is that mixed: a border mostly of one colour keeps its median
        if 12 <= larger.shape[0] < MIXED_BORDER_SHARE * border.shape[0]:
            border = larger
        centre = np.median(border, axis=0)
        mad = 1.4826 * np.median(np.abs(border - centre), axis=0) + 0.5
        weights *= np.sqrt(np.sum(((samples - centre) / mad) ** 2, axis=1)) < 6.0
    for _ in range(iterations):
        # weighted least squares by the normal equations: a 6x6 solve, no threaded LAPACK call
        wd = design * (weights + 1e-6)[:, None]
        coef = np.linalg.solve(wd.T @ design + 1e-9 * np.eye(6), wd.T @ samples)
        resid = samples - design @ coef
        inl = resid[weights > 0.5] if np.count_nonzero(weights > 0.5) >= 12 else resid
        spread = 1.4826 * np.median(np.abs(inl - np.median(inl, axis=0)), axis=0) + 0.5
        dist = np.sqrt(np.sum((resid / spread) ** 2, axis=1))
        weights = (dist < 2.5).astype(np.float64)
    # the surface is smooth: evaluate it on a coarse grid and enlarge
    gh, gw = max(2, h // 8), max(2, w // 8)
    gy, gx = np.mgrid[0:gh, 0:gw].astype(np.float64)
    coarse = _quadratic_design(h, w, (gy * (h - 1) / (gh - 1)).ravel(), (gx * (w - 1) / (gw - 1)).ravel())
    surface = (coarse @ coef).reshape(gh, gw, 3).astype(np.float32)
    channels = (0, 1, 2) if use_lightness else (1, 2)
    sq = None
    for c in channels:
        # one channel at a time with OpenCV (no full-size temporaries of all three; only the
        # channels scored are taken out and enlarged, each as the 3-channel resize would)
        surface_c = cv2.resize(np.ascontiguousarray(surface[..., c]), (w, h), interpolation=cv2.INTER_LINEAR)
        d = cv2.subtract(cv2.extractChannel(lab, c), surface_c)
        d = cv2.multiply(d, d, scale=float(1.0 / spread[c] ** 2))
        sq = d if sq is None else cv2.add(sq, d)
    score = cv2.sqrt(sq)
    if texture_weight > 0 and use_lightness:
        gray = cv2.extractChannel(lab, 0)
        mean = cv2.blur(gray, (7, 7))
        local_sd = np.sqrt(np.maximum(cv2.blur(gray * gray, (7, 7)) - mean * mean, 0))
        bg_sd = float(np.median(local_sd[::2, ::2]))  # the background is the majority of pixels
        score += (texture_weight / (bg_sd + 1.0)) * np.maximum(local_sd - bg_sd, 0)
    if return_spread:
        return score.astype(np.float32, copy=False), spread
    return score.astype(np.float32, copy=False)


def _smoothed_lab(rgb: np.ndarray, sigma_px: float) -> np.ndarray:
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    return cv2.GaussianBlur(lab, (0, 0), sigma_px) if sigma_px > 0 else lab


def uniform_background_score(rgb: np.ndarray, *, iterations: int = 4, texture_weight: float = 1.0,
                             use_lightness: bool = True, smooth_px: float = 1.5) -> np.ndarray:
    """How unlike a smooth uniform background each pixel is: (H, W) float32, in robust sigmas.

    Parameters
    ----------
    rgb : (H, W, 3) uint8
    iterations : rounds of the robust (re-weighted) fit of the background surface
    texture_weight : weight of the local-contrast term (0: colour only)
    use_lightness : False scores chroma only (a*, b*), so shadows on a coloured cloth, which
        are darker but of the same chroma, stay background.
    smooth_px : Gaussian smoothing (sigma, px) of the Lab image before scoring
    """
    rgb = check_rgb(rgb)
    return _background_score(_smoothed_lab(rgb, smooth_px), iterations=iterations,
                             texture_weight=texture_weight, use_lightness=use_lightness)


def edge_strength(lab: np.ndarray, *, min_median: float = 1e-3) -> np.ndarray:
    """Colour gradient magnitude of a Lab image in units of its median: (H, W) float32.

    Chroma counts twice (a sock's outline is often a change of hue more than of lightness).
    ``min_median`` (Sobel units of the 8-bit Lab) keeps a flat, noiseless background (a studio
    photo's white) from making every faint gradient a strong edge.
    """
    total = None
    for c, weight in ((0, 1.0), (1, 2.0), (2, 2.0)):
        channel = np.ascontiguousarray(lab[..., c])
        gx = cv2.Sobel(channel, cv2.CV_32F, 1, 0)
        gy = cv2.Sobel(channel, cv2.CV_32F, 0, 1)
        sq = cv2.multiply(cv2.add(cv2.multiply(gx, gx), cv2.multiply(gy, gy)), weight * weight)
        total = sq if total is None else cv2.add(total, sq)
    magnitude = cv2.sqrt(total)
    return magnitude / max(float(np.median(magnitude)), min_median)


def bright_sock_cores(lab: np.ndarray, *, px_per_mm: float, exclude: np.ndarray,
                      background_disk_mm: float = 120.0, min_sigma: float = 2.5,
                      edge_sigma: float = 4.0, min_area_mm2: float = 5000.0,
                      max_area_mm2: float = 40000.0, min_solidity: float = 0.7,
                      min_outline_share: float = 0.12,
                      min_spread: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """White socks on a light sheet: bodies brighter than the sheet around them, cut at edges.

    The sheet's own lightness is estimated by a morphological opening with a disk of
    ``background_disk_mm`` (wider than a sock, so socks vanish from it; the sheet's folds and
    light fall-off stay), smoothed. A pixel is bright when it is ``min_sigma`` robust sigmas
    above that; strong edges (``edge_sigma`` times the median gradient, see
    :func:`edge_strength`: the socks' outlines and the shadow lines between neighbours) and the
    pixels of ``exclude`` (socks the colour model already found) are removed, and an opening of
    10 mm drops the sheet's own bright speckle, so each remaining piece is the body of one sock;
    pieces outside ``min_area_mm2``..``max_area_mm2`` or less solid than ``min_solidity`` (area
    over convex hull area: a lit stretch of sheet winding between socks) are dropped, and so are
    pieces whose surrounding ring is less than ``min_outline_share`` strong edges (a lit patch of
    sheet fades out; a sock's body ends at its outline, where the piece was cut).

    Returns
    -------
    cores : (H, W) bool, bodies of bright socks (areas of at least ``min_area_mm2``)
    bright_sigma : (H, W) float32, the lightness above the sheet in robust sigmas
    """
    light = cv2.GaussianBlur(np.ascontiguousarray(lab[..., 0]), (0, 0), max(1.0, 0.9 * px_per_mm))
    # socks already found (dark or coloured) must not pull the sheet's estimate down around
    # them (a bright halo): they take the sheet's upper level, then the estimate is capped there
    free = light[~exclude] if np.count_nonzero(~exclude) > 16 else light.ravel()
    upper = float(np.percentile(free, 90))
    # the opening and the blur run on a copy where the disk is about 31 px wide: the sheet's
    # estimate is smoothed over a quarter of the disk anyway, and a 120 px disk is slow
    disk_px = background_disk_mm * px_per_mm
    f = min(1.0, 31.0 / disk_px)
    h, w = light.shape
    size = (max(1, round(w * f)), max(1, round(h * f)))
    seed = np.where(exclude, np.float32(upper), light).astype(np.float32)
    coarse = cv2.resize(seed, size, interpolation=cv2.INTER_AREA) if f < 1.0 else seed
    coarse = cv2.morphologyEx(coarse, cv2.MORPH_OPEN, _disk(disk_px * f))
    coarse = np.minimum(coarse, np.float32(upper))
    coarse = cv2.GaussianBlur(coarse, (0, 0), disk_px * f / 4)
    sheet = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_LINEAR) if f < 1.0 else coarse
    above = light - sheet
    # at least ``min_spread`` Lab units: on a very smooth sheet, a few units of light fall-off
    # are not a sock
    spread = max(1.4826 * float(np.median(np.abs(above - np.median(above)))), min_spread)
    bright_sigma = (above / spread).astype(np.float32)
    edges = cv2.dilate((edge_strength(lab) > edge_sigma).view(np.uint8), np.ones((3, 3), np.uint8))
    cores = ((bright_sigma > min_sigma) & (edges == 0) & ~exclude).view(np.uint8)
    cores = cv2.morphologyEx(cores, cv2.MORPH_OPEN, _disk(10.0 * px_per_mm))
    n, comp, stats, _ = cv2.connectedComponentsWithStats(cores, connectivity=8)
    area = stats[:, cv2.CC_STAT_AREA]
    keep = (area >= min_area_mm2 * px_per_mm ** 2) & (area <= max_area_mm2 * px_per_mm ** 2)
    keep[0] = False
    # a sock's body ends at its outline (the cores were cut there); a lit patch of sheet fades out
    ring_labels = cv2.dilate(comp.astype(np.float32), np.ones((5, 5), np.uint8)).astype(np.int32)
    ring = (comp == 0) & (ring_labels > 0)
    ring_total = np.bincount(ring_labels[ring], minlength=n)
    ring_edges = np.bincount(ring_labels[ring & (edges > 0)], minlength=n)
    keep &= ring_edges >= min_outline_share * np.maximum(ring_total, 1)
    for c in np.nonzero(keep)[0]:
        # a sock's body is compact; a lit stretch of sheet between socks is not
        x, y, w, h = stats[c, :4]
        piece = (comp[y:y + h, x:x + w] == c).view(np.uint8)
        points = cv2.findNonZero(piece)
        hull_area = cv2.contourArea(cv2.convexHull(points))
        keep[c] = hull_area > 0 and area[c] / hull_area >= min_solidity
    return keep[comp], bright_sigma


def glare_components(lab: np.ndarray, comp: np.ndarray, stats: np.ndarray, candidates: np.ndarray, *,
                     px_per_mm: float, max_sharpness: float, max_chroma: float = 3.3,
                     ring_mm: float = 3.0, core_mm: float = 12.0) -> np.ndarray:
    """Which foreground components are glare: (n,) bool, for the components of ``comp``.

    Glare on a polished floor is a bright, colourless blob that fades out; a sock, even a white
    one on a white sheet, ends at an outline. A component is glare when it is lighter inside
    (its core, ``core_mm`` in from its outline) than in a ring of ``ring_mm`` around it, its
    chroma is under ``max_chroma`` (CIE a*, b* distance from grey) and its outline is soft: the
    median, over its outline, of the steepest lightness gradient (per pixel) within
    ``ring_mm``, over half the core-to-ring step, is below ``max_sharpness`` (a sharp outline
    takes the whole step within a pixel or two: about 1).

    Parameters
    ----------
    lab : (H, W, 3) float32 CIE Lab (OpenCV's 8-bit scaling), smoothed
    comp : (H, W) int32 component labels 0..n-1 (0 background), ``stats`` their OpenCV stats
    candidates : (n,) bool, the components to test
    """
    n = stats.shape[0]
    out = np.zeros(n, bool)
    h, w = comp.shape
    m = int(np.ceil((ring_mm + 1) * px_per_mm)) + 2
    for c in np.nonzero(candidates)[0]:
        x, y, bw, bh = stats[c, :4]
        sl = (slice(max(y - m, 0), min(y + bh + m, h)), slice(max(x - m, 0), min(x + bw + m, w)))
        piece = (comp[sl] == c).view(np.uint8)
        crop = lab[sl]
        # a colourful object is no glare: the cheap test first
        chroma = cv2.magnitude(crop[..., 1] - 128.0, crop[..., 2] - 128.0)
        if np.median(chroma[piece.view(bool)]) >= max_chroma:
            continue
        core = cv2.erode(piece, _disk(2 * core_mm * px_per_mm)).view(bool)
        grown = cv2.dilate(piece, _disk(2 * ring_mm * px_per_mm)).view(bool)
        ring = grown & (comp[sl] == 0)
        if not core.any() or not ring.any():
            continue
        light = np.ascontiguousarray(crop[..., 0])
        step = float(np.median(light[core]) - np.median(light[ring]))
        if step <= 0:
            continue
        grad = cv2.magnitude(cv2.Sobel(light, cv2.CV_32F, 1, 0, ksize=3, scale=0.125),
                             cv2.Sobel(light, cv2.CV_32F, 0, 1, ksize=3, scale=0.125))
        outline = cv2.morphologyEx(piece, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)).view(bool)
        # the steepest gradient within ``ring_mm`` of each outline pixel: the mask's outline
        # may lie a few mm off the object's edge
        steepest = cv2.dilate(grad, _disk(2 * ring_mm * px_per_mm))
        out[c] = float(np.median(steepest[outline])) < max_sharpness * step / 2.0
    return out


def _sock_sized(comp: np.ndarray, stats: np.ndarray, candidates: np.ndarray, *, min_width_px: float,
                max_width_px: float, max_area_px: float) -> np.ndarray:
    """Which candidate components are no bigger than one sock and as wide as one (medial width
    in ``min_width_px``..``max_width_px``, the image border not counted as an edge): (n,) bool."""
    out = np.zeros(stats.shape[0], bool)
    for c in np.nonzero(candidates & (stats[:, cv2.CC_STAT_AREA] <= max_area_px))[0]:
        x, y, w, h = stats[c, :4]
        piece = comp[y:y + h, x:x + w] == c
        # the ridge of the piece as it lies in the frame: the image border cuts the sock, it is
        # no edge of it (the piece runs on there), the other sides of its box are background
        padded = np.pad(piece, 1, mode="edge")
        rows, cols = comp.shape
        if y > 0:
            padded[0] = False
        if y + h < rows:
            padded[-1] = False
        if x > 0:
            padded[:, 0] = False
        if x + w < cols:
            padded[:, -1] = False
        dist = cv2.distanceTransform(padded.view(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
        ridge = (dist >= cv2.dilate(dist, np.ones((3, 3), np.uint8))) & piece
        out[c] = ridge.any() and min_width_px <= 2.0 * float(np.median(dist[ridge])) <= max_width_px
    return out


def _auto_background(rgb: np.ndarray) -> str:
    # the cloth test is per pixel: run it on the border strips only (the same values)
    green = green_cloth_mask(np.ascontiguousarray(_border_values(rgb))[:, None, :])
    return "green" if green.mean() > 0.5 else "uniform"


def region_from_mask(mask: np.ndarray, *, touching_others: bool = False) -> SockRegion:
    """Build a :class:`SockRegion` (largest outer contour, counter-clockwise, bbox, area)."""
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"region_from_mask needs a 2-D (H, W) mask, got shape {mask.shape}")
    x, y, w, h = cv2.boundingRect(mask.view(np.uint8))
    if w == 0 or h == 0:
        raise ValueError("region_from_mask needs a mask with at least one pixel")
    return _region_in_box(mask, x, y, w, h, touching_others=touching_others)


def _region_in_box(mask: np.ndarray, x: int, y: int, w: int, h: int, *,
                   touching_others: bool) -> SockRegion:
    """:func:`region_from_mask` when the mask's pixels all lie in the box (x, y, w, h)."""
    crop = np.ascontiguousarray(mask[y:y + h, x:x + w]).view(np.uint8)
    contours, _ = cv2.findContours(crop, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE, offset=(x, y))
    contour = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    # counter-clockwise as seen in the image (y down): positive signed area in (x, -y)
    cx, cy = contour[:, 0], -contour[:, 1]
    if np.sum(cx * np.roll(cy, -1) - np.roll(cx, -1) * cy) < 0:
        contour = contour[::-1].copy()
    bx, by, bw, bh = cv2.boundingRect(crop)
    bbox = (x + bx, y + by, x + bx + bw, y + by + bh)
    at_border = bbox[0] == 0 or bbox[1] == 0 or bbox[2] == mask.shape[1] or bbox[3] == mask.shape[0]
    return SockRegion(mask=mask, contour_px=contour, bbox_px=bbox, area_px=int(np.count_nonzero(crop)),
                      touching_others=touching_others, at_image_border=bool(at_border))


# --------------------------------------------------------------------------------------------
# Splitting touching socks
# --------------------------------------------------------------------------------------------


def _boundary_necks(ws: np.ndarray, dist: np.ndarray, n: int) -> np.ndarray:
    """(n + 1, n + 1) float: half the widest width of the shared boundary of each pair of pieces
    (the largest distance-transform value on it), 0 where two pieces do not touch."""
    neck = np.zeros((n + 1, n + 1), np.float32)
    for a, b, da, db in ((ws[:, :-1], ws[:, 1:], dist[:, :-1], dist[:, 1:]),
                         (ws[:-1], ws[1:], dist[:-1], dist[1:])):
        t = (a != b) & (a > 0) & (b > 0)
        if t.any():
            d = np.maximum(da[t], db[t])
            np.maximum.at(neck, (a[t], b[t]), d)
            np.maximum.at(neck, (b[t], a[t]), d)
    return neck


def _inscribed_radius(mask: np.ndarray) -> float:
    """Radius (px) of the largest disk inside a bool mask."""
    return float(cv2.distanceTransform(np.pad(mask, 1).view(np.uint8), cv2.DIST_L2, 5).max())


def _merge_wide_necks(ws: np.ndarray, dist: np.ndarray, n: int, *, neck_ratio: float,
                      max_radius_px: float | None = None, max_area_px: float | None = None) -> np.ndarray:
    """Merge watershed pieces whose shared boundary is not a real neck.

    Two pieces stay apart only when the widest point of the boundary between them (the largest
    distance-transform value on it, i.e. half the neck width) is below ``neck_ratio`` times the
    smaller of the two pieces' own largest inscribed radius, or when their union would have an
    inscribed radius above ``max_radius_px`` (wider than one sock: two socks side by side) or,
    with ``max_area_px`` (checked together with ``max_radius_px``), an area above it.
    """
    ws = ws.copy()
    labels = np.arange(n + 1)
    peaks = np.zeros(n + 1, np.float32)
    np.maximum.at(peaks, ws.ravel(), dist.ravel())
    peaks[0] = 0
    neck = _boundary_necks(ws, dist, n)
    refused: set[tuple[int, int]] = set()
    while True:
        smaller = np.minimum(peaks[:, None], peaks[None, :])
        ratio = np.where(neck > 0, neck / np.maximum(smaller, 1e-6), 0)
        for i, j in refused:
            ratio[i, j] = ratio[j, i] = 0
        i, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        if ratio[i, j] < neck_ratio:
            return labels[ws]
        if max_radius_px is not None:
            current = labels[ws]
            radius_i, radius_j, radius = (_inscribed_radius(m) for m in
                                          (current == i, current == j, (current == i) | (current == j)))
            # two socks side by side: the union is much fatter than either piece, and fatter
            # than a sock can be (a sock bent at a neck is not: its union is as thick as its body)
            too_big = max_area_px is not None and np.count_nonzero((current == i) | (current == j)) > max_area_px
            if too_big or (radius > max_radius_px and radius > 1.25 * max(radius_i, radius_j)):
                refused.add((min(i, j), max(i, j)))
                continue
        labels[labels == j] = i
        neck[i] = np.maximum(neck[i], neck[j])
        neck[:, i] = neck[i]
        neck[i, i] = 0
        neck[j] = 0
        neck[:, j] = 0
        peaks[i] = max(peaks[i], peaks[j])
        peaks[j] = 0


def _split_component(part: np.ndarray, *, min_width_px: float, split_h: float, neck_ratio: float,
                     max_radius_px: float | None) -> tuple[np.ndarray, int]:
    """Split one connected component (a bool crop): (labels 0..n, n)."""
    dist = cv2.distanceTransform(np.pad(part, 1).view(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    peak = float(dist.max())
    # cores: where the component is thicker than (1 - split_h) of its thickest point; a neck
    # thinner than that separates two cores
    core = (dist >= max((1.0 - split_h) * peak, min_width_px / 2)).view(np.uint8)
    n_markers, markers = cv2.connectedComponents(core, connectivity=8)
    n_markers -= 1
    if n_markers <= 1:
        return part.astype(np.int32), 1
    ws = watershed(-dist, markers, mask=part)
    ws = _merge_wide_necks(ws, dist, n_markers, neck_ratio=neck_ratio, max_radius_px=max_radius_px)
    pieces = np.unique(ws[ws > 0])
    relabel = np.zeros(int(ws.max()) + 1, np.int32)
    relabel[pieces] = np.arange(1, pieces.size + 1)
    return relabel[ws], int(pieces.size)


def split_touching(mask: np.ndarray, *, min_width_px: float, split_h: float = 0.35,
                   neck_ratio: float = 0.6, max_radius_px: float | None = None):
    """Split a foreground mask into sock components (watershed on the distance transform).

    Parameters
    ----------
    mask : (H, W) bool
    min_width_px : a split piece must be at least this wide
    split_h : relative depth of a distance-transform saddle that splits two cores
    neck_ratio : pieces whose shared boundary is wider than this fraction of the smaller piece's
        inscribed radius are merged back
    max_radius_px : pieces are not merged back when their union would have a larger inscribed
        radius (None: no limit)

    Returns
    -------
    labels : (H, W) int32, 0 background, 1..n components
    n : int
    split : set of labels that came out of a split component
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"split_touching needs a 2-D (H, W) mask, got shape {mask.shape}")
    n_comp, comp, stats, _ = cv2.connectedComponentsWithStats(mask.view(np.uint8), connectivity=8)
    labels = np.zeros(mask.shape, np.int32)
    next_label = 1
    split = set()
    for c in range(1, n_comp):
        x, y, w, h = stats[c, :4]
        sl = (slice(y, y + h), slice(x, x + w))
        part = comp[sl] == c
        pieces, n = _split_component(part, min_width_px=min_width_px, split_h=split_h,
                                     neck_ratio=neck_ratio, max_radius_px=max_radius_px)
        view = labels[sl]
        view[part] = pieces[part] + (next_label - 1)
        if n > 1:
            split.update(range(next_label, next_label + n))
        next_label += n
    return labels, next_label - 1, split


def _shared_boundary(pieces: np.ndarray, n: int) -> np.ndarray:
    """(n + 1, n + 1) int: how many 4-neighbour pixel pairs two labels share."""
    shared = np.zeros((n + 1, n + 1), np.int64)
    for a, b in ((pieces[:, :-1], pieces[:, 1:]), (pieces[:-1], pieces[1:])):
        t = (a != b) & (a > 0) & (b > 0)
        np.add.at(shared, (a[t], b[t]), 1)
        np.add.at(shared, (b[t], a[t]), 1)
    return shared


def _absorb_small_pieces(pieces: np.ndarray, n: int, min_area_px: float) -> np.ndarray:
    """Merge each piece under ``min_area_px`` into the neighbour it shares most boundary with."""
    pieces = pieces.copy()
    while True:
        area = np.bincount(pieces.ravel(), minlength=n + 1)
        area[0] = 0
        alive = np.nonzero(area)[0]
        if alive.size <= 1:
            return pieces
        small = alive[area[alive] < min_area_px]
        if small.size == 0:
            return pieces
        k = int(small[np.argmin(area[small])])
        shared = _shared_boundary(pieces, n)[k]
        if shared.max() == 0:
            return pieces  # an isolated piece: nothing to merge into
        pieces[pieces == k] = int(np.argmax(shared))


def split_at_edges(labels: np.ndarray, n: int, split: set, edges: np.ndarray, *, px_per_mm: float,
                   max_area_mm2: float, max_radius_px: float, edge_sigma: float = 4.0,
                   min_core_mm2: float = 3000.0, min_piece_mm2: float = 9000.0,
                   side_by_side_ratio: float = 1.25) -> tuple[np.ndarray, int, set]:
    """Cut regions that are several socks lying side by side along their strong edges.

    Socks lying side by side touch along their length, with no neck for the distance transform;
    what separates them is the line where one sock's outline meets the other's (an edge, often a
    shadow). In each region, the pixels away from strong edges (``edge_sigma`` times the median
    gradient) form cores; an opening of 10 mm and a minimum area of ``min_core_mm2`` keep the
    sock bodies (stripes and logos make only thin pieces), and a watershed on the edge strength
    from those cores gives every pixel of the region to one of them. Pieces under
    ``min_piece_mm2`` (a toe or heel of another colour cut off at its edge) are merged into the
    neighbour they share most boundary with. The cut is kept when at least two pieces remain
    and either the region is too big or too wide for one sock (``max_area_mm2``,
    ``max_radius_px``) or it is side by side: its inscribed radius is more than
    ``side_by_side_ratio`` times every piece's (a sock cut across, leg from foot, is not: both
    parts are as thick as the whole). Returns (labels, n, split) like :func:`split_touching`.
    """
    area_px = np.bincount(labels.ravel(), minlength=n + 1)
    max_area_px = max_area_mm2 * px_per_mm ** 2
    boxes = ndi.find_objects(labels)
    out = labels.copy()
    next_label = n + 1
    split = set(split)
    strong = (edges > edge_sigma).view(np.uint8)
    for lab_id, box in enumerate(boxes, start=1):
        if box is None or area_px[lab_id] < 2 * min_piece_mm2 * px_per_mm ** 2:
            continue
        part = labels[box] == lab_id
        cores = (part & (cv2.dilate(strong[box], np.ones((3, 3), np.uint8)) == 0)).view(np.uint8)
        cores = cv2.morphologyEx(cores, cv2.MORPH_OPEN, _disk(10.0 * px_per_mm))
        n_cores, markers, stats, _ = cv2.connectedComponentsWithStats(cores, connectivity=8)
        big = np.nonzero(stats[1:, cv2.CC_STAT_AREA] >= min_core_mm2 * px_per_mm ** 2)[0] + 1
        if big.size < 2:
            continue
        relabel = np.zeros(n_cores, np.int32)
        relabel[big] = np.arange(1, big.size + 1)
        pieces = watershed(edges[box], relabel[markers], mask=part)
        pieces = _absorb_small_pieces(pieces, big.size, min_piece_mm2 * px_per_mm ** 2)
        kept = np.unique(pieces[pieces > 0])
        if kept.size < 2:
            continue
        radius = _inscribed_radius(part)
        oversized = area_px[lab_id] > max_area_px or radius > max_radius_px
        side_by_side = radius > side_by_side_ratio * max(_inscribed_radius(pieces == k) for k in kept)
        # the smallest piece must be one sock at most (one sock seen at too small a px_per_mm is
        # far bigger than that in "mm", and is not cut)
        one_sock = np.bincount(pieces.ravel())[kept].min() <= max_area_px
        if not ((oversized or side_by_side) and one_sock):
            continue
        view = out[box]
        ids = [lab_id] + list(range(next_label, next_label + kept.size - 1))
        for k, new_id in zip(kept, ids):
            view[pieces == k] = new_id
        split.update(ids)
        next_label += kept.size - 1
    return out, next_label - 1, split


def _best_concavity_cut(part: np.ndarray, *, min_depth_px: float, min_piece_px: float,
                        max_radius_px: float, max_piece_px: float):
    """The straight cut between two concavities of a region that best splits it into two
    thinner pieces: (piece_a, piece_b) bool masks, or None when no cut qualifies.

    Candidates join two convexity defects deeper than ``min_depth_px``; a cut must lie inside
    the region (it runs along the seam of two socks), leave exactly two pieces of at least
    ``min_piece_px``, and the thicker piece's inscribed radius must be at most
    ``max_radius_px``; the smaller piece must be at most ``max_piece_px`` (one sock). Among those, the one with the thinnest thicker piece wins (then the
    shorter cut).
    """
    padded = np.pad(part, 1).view(np.uint8)
    contours, _ = cv2.findContours(padded, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea)
    if len(contour) < 8:
        return None
    hull = cv2.convexHull(contour, returnPoints=False)
    try:
        defects = cv2.convexityDefects(contour, np.sort(hull.ravel()).reshape(-1, 1))
    except cv2.error:  # a self-intersecting contour: no defects to use
        return None
    if defects is None:
        return None
    deep = defects[defects[:, 0, 3] / 256.0 >= min_depth_px, 0, 2]
    points = contour[deep, 0]
    if len(points) > 12:  # the deepest dozen is plenty
        order = np.argsort(-defects[defects[:, 0, 3] / 256.0 >= min_depth_px, 0, 3])[:12]
        points = points[order]
    best, best_key = None, None
    for a in range(len(points)):
        for b in range(a + 1, len(points)):
            line = np.zeros_like(padded)
            cv2.line(line, tuple(map(int, points[a])), tuple(map(int, points[b])), 1, 2)
            on_line = line.view(bool)
            if np.count_nonzero(padded.view(bool) & on_line) < 0.9 * np.count_nonzero(on_line):
                continue  # the cut leaves the region: not a seam
            rest = (padded.view(bool) & ~on_line).view(np.uint8)
            n, comp, stats, _ = cv2.connectedComponentsWithStats(rest, connectivity=4)
            big = np.nonzero(stats[1:, cv2.CC_STAT_AREA] >= min_piece_px)[0] + 1
            if n - 1 < 2 or big.size != 2:
                continue
            radii = [_inscribed_radius(comp == k) for k in big]
            # the piece cut off must be one sock (a single sock seen at too small a px_per_mm
            # is far bigger than that in "mm", and is not cut)
            if max(radii) > max_radius_px or stats[big, cv2.CC_STAT_AREA].min() > max_piece_px:
                continue
            key = (max(radii), float(np.hypot(*(points[a] - points[b]))))
            if best_key is None or key < best_key:
                best_key = key
                # the cut's own pixels go to the nearer piece
                first, second = comp == big[0], comp == big[1]
                d1 = cv2.distanceTransform((~first).view(np.uint8), cv2.DIST_L2, 3)
                d2 = cv2.distanceTransform((~second).view(np.uint8), cv2.DIST_L2, 3)
                leftover = padded.view(bool) & ~first & ~second
                first = first | (leftover & (d1 <= d2))
                second = second | (leftover & (d1 > d2))
                best = (first[1:-1, 1:-1], second[1:-1, 1:-1])
    return best


def split_side_by_side(labels: np.ndarray, n: int, split: set, *, px_per_mm: float,
                       max_area_mm2: float, max_radius_px: float, min_piece_mm2: float = 9000.0,
                       min_depth_mm: float = 8.0, max_rounds: int = 3,
                       max_ridge_width_px: float | None = None) -> tuple[np.ndarray, int, set]:
    """Split regions too big or too wide for one sock by straight concavity cuts.

    Two socks lying side by side along their length meet in a seam that ends in a notch of the
    outline at each end; the cut between two such notches (see :func:`_best_concavity_cut`)
    separates them. Regions still too big or too wide are cut again, up to ``max_rounds``
    times. Returns (labels, n, split) like :func:`split_touching`.
    """
    out = labels.copy()
    split = set(split)
    next_label = n + 1
    min_piece_px = min_piece_mm2 * px_per_mm ** 2
    max_area_px = max_area_mm2 * px_per_mm ** 2
    pending = list(range(1, n + 1))
    for _ in range(max_rounds):
        boxes = ndi.find_objects(out)
        again = []
        for lab_id in pending:
            if lab_id > len(boxes) or boxes[lab_id - 1] is None:
                continue
            box = boxes[lab_id - 1]
            part = out[box] == lab_id
            area = np.count_nonzero(part)
            if area <= max_area_px and _inscribed_radius(part) <= max_radius_px:
                continue
            # two socks side by side are twice as wide along their whole length; one long sock
            # (or one with a wide heel) is not: its medial ridge keeps a sock's width
            if (max_ridge_width_px is not None and area <= 2 * max_area_px
                    and sock_width_px(part) <= max_ridge_width_px):
                continue
            cut = _best_concavity_cut(part, min_depth_px=min_depth_mm * px_per_mm,
                                      min_piece_px=min_piece_px, max_radius_px=max_radius_px * 1.5,
                                      max_piece_px=max_area_px)
            if cut is None:
                continue
            view = out[box]
            view[cut[1]] = next_label
            split.update((lab_id, next_label))
            again += [lab_id, next_label]
            next_label += 1
        pending = again
        if not pending:
            break
    return out, next_label - 1, split


def merge_fragments(labels: np.ndarray, n: int, *, px_per_mm: float, max_area_mm2: float,
                    max_radius_px: float, max_fragment_mm2: float = 12000.0,
                    max_gap_mm: float = 40.0) -> tuple[np.ndarray, int]:
    """Join the fragments of one sock that the colour model broke apart.

    A sock striped in the background's own colour (a green sock on the green cloth) is seen as
    its stripes, heel and toe only (:func:`segment_socks` joins fragments on the green cloth
    only). A region under ``max_fragment_mm2`` (smaller than any whole
    sock) is joined to a region less than ``max_gap_mm`` away when the two, with the gap between
    them closed, are still no bigger (``max_area_mm2``) or wider (``max_radius_px``) than one sock;
    nearest pairs first. The joined region is the two with the gap closed (a closing of
    ``max_gap_mm``), minus other regions' pixels. Returns (labels, n) with labels renumbered.
    """
    area = np.bincount(labels.ravel(), minlength=n + 1).astype(np.int64)
    small = max_fragment_mm2 * px_per_mm ** 2
    if not np.any((area[1:] > 0) & (area[1:] < small)):
        return labels, n  # no fragments (the usual case)
    gap_px = max_gap_mm * px_per_mm
    kernel = _disk(gap_px)
    m = int(np.ceil(gap_px)) + 1
    # every read and write below lies within m pixels of a region's box: work in the box of all
    # the regions grown by m (the same result; a fraction of the image for a few socks)
    rows, cols = np.flatnonzero(labels.any(axis=1)), np.flatnonzero(labels.any(axis=0))
    window = (slice(max(int(rows[0]) - m, 0), int(rows[-1]) + 1 + m),
              slice(max(int(cols[0]) - m, 0), int(cols[-1]) + 1 + m))
    out = labels[window].copy()
    changed = True
    while changed:
        changed = False
        boxes = ndi.find_objects(out, max_label=n)
        for k in sorted((k for k in range(1, len(boxes) + 1) if boxes[k - 1] is not None
                         and area[k] < small), key=lambda k: area[k]):
            by, bx = boxes[k - 1]
            sl = (slice(max(by.start - m, 0), by.stop + m), slice(max(bx.start - m, 0), bx.stop + m))
            crop = out[sl]
            dist = cv2.distanceTransform((crop != k).view(np.uint8), cv2.DIST_L2, 3)
            near = (crop > 0) & (crop != k) & (dist <= gap_px)
            if not near.any():
                continue
            candidates = np.unique(crop[near])
            order = sorted(candidates, key=lambda j: float(dist[crop == j].min()))
            for j in order:
                # both pieces' box with room for the closing
                jy, jx = boxes[j - 1]
                uy = slice(max(min(by.start, jy.start) - m, 0), max(by.stop, jy.stop) + m)
                ux = slice(max(min(bx.start, jx.start) - m, 0), max(bx.stop, jx.stop) + m)
                sub = out[uy, ux]
                both = (sub == k) | (sub == j)
                union = cv2.morphologyEx(both.view(np.uint8), cv2.MORPH_CLOSE, kernel).view(bool)
                union &= both | (sub == 0)
                if (np.count_nonzero(union) > max_area_mm2 * px_per_mm ** 2
                        or _inscribed_radius(union) > max_radius_px):
                    continue
                sub[union] = j
                area[j] = np.count_nonzero(union)
                area[k] = 0
                changed = True
                break
            if changed:
                break
    present = np.unique(out[out > 0])
    relabel = np.zeros(n + 1, np.int32)
    relabel[present] = np.arange(1, present.size + 1)
    merged = np.zeros(labels.shape, np.int32)
    merged[window] = relabel[out]
    return merged, int(present.size)


def rejoin_pieces(labels: np.ndarray, n: int, split: set, mask: np.ndarray, *, max_radius_px: float,
                  max_area_px: float, neck_ratio: float = 0.6) -> tuple[np.ndarray, int, set]:
    """Join again split pieces whose shared boundary is as wide as they are (one sock cut across
    by a later split), unless their union is too fat or too big (``max_area_px``) for one sock (see :func:`_merge_wide_necks`,
    here on the distance transform of the whole foreground ``mask``). Labels are renumbered;
    ``split`` becomes the labels that still touch another label."""
    # only the split pieces can rejoin: work in their box (the distance transform of the whole
    # foreground, cropped, so that the box's edge is no boundary)
    is_split = np.zeros(n + 1, bool)
    is_split[list(split)] = True
    # the foreground's box grown by one pixel and padded with background (as the image's edge
    # counts as background): the distance transform there equals the whole padded mask's, whose
    # nearest background pixel to any foreground pixel lies in that ring or inside (clamping a
    # point to the box brings it nearer); labels only lie on the foreground
    rows = np.flatnonzero(mask.any(axis=1) | labels.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0) | labels.any(axis=0))
    fy = slice(max(int(rows[0]) - 1, 0), min(int(rows[-1]) + 2, mask.shape[0]))
    fx = slice(max(int(cols[0]) - 1, 0), min(int(cols[-1]) + 2, mask.shape[1]))
    dist = cv2.distanceTransform(np.pad(mask[fy, fx], 1).view(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    win = labels[fy, fx]
    ys, xs = np.nonzero(is_split[win])
    box = (slice(max(ys.min() - 1, 0), ys.max() + 2), slice(max(xs.min() - 1, 0), xs.max() + 2))
    inside = np.where(is_split[win[box]], win[box], 0)
    joined = _merge_wide_necks(inside, dist[box], n, neck_ratio=neck_ratio,
                               max_radius_px=max_radius_px, max_area_px=max_area_px)
    merged_win = win.copy()
    merged_win[box] = np.where(inside > 0, joined, win[box])
    present = np.unique(merged_win[merged_win > 0])
    relabel = np.zeros(n + 1, np.int32)
    relabel[present] = np.arange(1, present.size + 1)
    merged_win = relabel[merged_win]
    merged = np.zeros(labels.shape, np.int32)
    merged[fy, fx] = merged_win
    shared = _shared_boundary(merged_win, int(present.size))
    touching = {int(k) for k in np.nonzero(shared.sum(axis=1))[0] if k > 0}
    return merged, int(present.size), touching


# --------------------------------------------------------------------------------------------
# From the working resolution back to the input
# --------------------------------------------------------------------------------------------


def _label_medians(values: np.ndarray, labels: np.ndarray, n: int, *, bin_width: float = 0.25,
                   n_bins: int = 512) -> np.ndarray:
    """Median of ``values`` (>= 0) per label 1..n from a histogram (``bin_width`` resolution, values
    above the last bin counted in it): (n + 1,) float32, 0 for labels without pixels."""
    inside = labels > 0
    bins = np.minimum((values[inside] / bin_width).astype(np.int64), n_bins - 1)
    hist = np.bincount(labels[inside].astype(np.int64) * n_bins + bins,
                       minlength=(n + 1) * n_bins).reshape(n + 1, n_bins)
    cum = np.cumsum(hist, axis=1)
    half = cum[:, -1:] / 2.0
    median_bin = np.argmax(cum >= np.maximum(half, 1e-9), axis=1)
    medians = ((median_bin + 0.5) * bin_width).astype(np.float32)
    medians[cum[:, -1] == 0] = 0.0
    return medians


def _refine_labels(labels: np.ndarray, score: np.ndarray, threshold: float, *, crop_work,
                   crop_full, edge_level: float, band_px: int = 2) -> np.ndarray:
    """Labels at the input resolution inside ``crop_full``, each outline re-thresholded on the
    bilinearly interpolated score in a band of ``band_px`` working pixels around it.

    A sock's edge is blurred over a pixel or two; the threshold in the band is ``edge_level`` of
    the way from the background (score 0) to the sock's own median score (at least
    ``threshold``), so the outline sits where the edge is, not where the background's noise ends.
    """
    wy, wx = crop_work
    lab = np.ascontiguousarray(labels[wy, wx])
    labf = lab.astype(np.float32)
    kernel = np.ones((2 * band_px + 1, 2 * band_px + 1), np.uint8)
    # inner: the whole neighbourhood carries the same label; grown: background next to a label
    lo = cv2.erode(labf, kernel)
    hi = cv2.dilate(labf, np.ones((3, 3), np.uint8))
    inner = np.where((lo == cv2.dilate(labf, kernel)) & (lab > 0), labf, 0).astype(np.uint16)
    grown = np.where(lab > 0, labf, hi).astype(np.uint16)
    n = int(lab.max())
    crop_score = np.ascontiguousarray(score[wy, wx])
    level = _label_medians(crop_score[::2, ::2], inner[::2, ::2].astype(np.int32), n)
    per_label = np.maximum(threshold, edge_level * level)
    per_label[0] = np.inf
    normalised = (crop_score / per_label[grown]).astype(np.float32)
    fy, fx = crop_full
    size = (fx.stop - fx.start, fy.stop - fy.start)
    inner_up = cv2.resize(inner, size, interpolation=cv2.INTER_NEAREST_EXACT)
    grown_up = cv2.resize(grown, size, interpolation=cv2.INTER_NEAREST_EXACT)
    score_up = cv2.resize(normalised, size, interpolation=cv2.INTER_LINEAR)
    # inside: the inner label; in the band: the label where the score passes its threshold
    # (grown equals inner wherever inner is set, so a maximum combines the two)
    grown_up[score_up <= 1.0] = 0
    return np.maximum(inner_up, grown_up)


def _work_scale(shape, px_per_mm: float, work_px_per_mm: float, work_max_px: int,
                work_max_pixels: int | None = None) -> float:
    scale = min(1.0, work_px_per_mm / px_per_mm, work_max_px / max(shape[:2]))
    if work_max_pixels is not None:
        scale = min(scale, float(np.sqrt(work_max_pixels / (shape[0] * shape[1]))))
    return scale


def segment_socks(rgb, *, px_per_mm: float, options: SegmentOptions | None = None) -> list[SockRegion]:
    """Segment the socks of an image, one :class:`SockRegion` per sock.

    Parameters
    ----------
    rgb : (H, W, 3) uint8
    px_per_mm : float > 0, image scale (decides the speck and width limits)
    options : SegmentOptions, None: ``SegmentOptions()`` (the daemon's; see
        :data:`~daemon.perception.segment.options.PRESETS` for the others)

    Returns
    -------
    list of SockRegion, masks at the input resolution, largest first
    """
    rgb = check_rgb(rgb)
    px_per_mm = check_positive(px_per_mm, "px_per_mm")
    o = SegmentOptions() if options is None else options
    if not isinstance(o, SegmentOptions):
        raise TypeError(f"options must be a SegmentOptions (e.g. SegmentOptions.preset('photo')), got {type(o).__name__}")
    h, w = rgb.shape[:2]
    scale = _work_scale(rgb.shape, px_per_mm, o.work_px_per_mm, int(o.work_max_px),
                        None if o.work_max_pixels is None else int(o.work_max_pixels))
    if scale < 1.0:
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        small = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
    else:
        small = rgb
    sh, sw = small.shape[:2]
    ppm = px_per_mm * sw / w  # the working copy's scale
    kind = _auto_background(small) if o.background == "auto" else o.background
    lab = _smoothed_lab(small, max(0.7, 0.75 * ppm))
    score, spread = _background_score(lab, iterations=4, texture_weight=1.0,
                                      use_lightness=kind != "green", return_spread=True)
    cut_lines = False
    if kind == "uniform" and o.sheet_watershed:
        instances, lighter = sheet_watershed(lab, score, edge_strength(lab, min_median=GRADIENT_FLOOR), px_per_mm=ppm,
                                             threshold=o.threshold, max_area_mm2=o.max_sock_area_mm2)
        fg = cut_apart(instances).view(np.uint8)
        # the outline refinement sees white socks through their lightness
        score = np.maximum(score, np.where(instances > 0, np.maximum(lighter, 0) * (o.threshold / 2.5), 0)
                           ).astype(np.float32)
        cut_lines = True
    elif kind == "uniform" and o.local_sheet:
        score, _ = local_sheet_score(lab, score < 2.0, px_per_mm=ppm, min_spread=spread)
        fg = score > o.threshold
        # white socks on a light sheet: lighter than the sheet around them (in the sheet's own
        # local spread, smaller than the whole photo's) over a body wider than the sheet's
        # bright speckle and thin veins
        # on a copy smoothed over a few mm, where the sheet's mottle averages out and a sock's
        # body does not
        blurred = cv2.GaussianBlur(lab, (0, 0), o.bright_smooth_mm * ppm)
        _, lighter = local_sheet_score(blurred, ~fg, px_per_mm=ppm, texture_weight=0.0)
        body = cv2.morphologyEx((lighter > o.bright_sigma).view(np.uint8), cv2.MORPH_OPEN,
                                _disk(o.bright_body_mm * ppm)).view(bool)
        if o.grow_sigma is not None:
            # the rest of a white sock's body: lighter areas that touch what was found, no bigger
            # than a sock
            body |= grow_into_light(fg | body, lighter > o.grow_sigma, open_px=o.bright_body_mm * ppm,
                                    max_area_px=o.max_sock_area_mm2 * ppm ** 2)
        fg = (fg | body).view(np.uint8)
        score = np.maximum(score, np.where(body, np.maximum(lighter, o.bright_sigma) * (o.threshold / o.bright_sigma),
                                           0)).astype(np.float32)
    else:
        fg = (score > o.threshold).view(np.uint8)
    if kind == "uniform" and o.bright_socks and not o.sheet_watershed:
        # white socks on a light sheet: their colour is the sheet's, their lightness above the
        # sheet around them and their outlines are not; their bodies join the colour model's
        # socks, grown back over the edge band the cores were cut at
        found = cv2.dilate(fg, _disk(6.0 * ppm)).view(bool)
        cores, bright = bright_sock_cores(lab, px_per_mm=ppm, exclude=found)
        if cores.any():
            grown = cv2.dilate(cores.view(np.uint8), _disk(7.0 * ppm)).view(bool)
            fg = (fg.view(bool) | (grown & (bright > 0.5 * 2.5))).view(np.uint8)
            # the outline refinement sees these socks through their lightness
            score = np.maximum(score, np.where(grown, bright * (o.threshold / 2.5), 0)).astype(np.float32)
    # clean-up: close small gaps in the knit, remove thin background texture (veins, wrinkles)
    k = max(3, int(round(2.0 * ppm)) | 1)
    if k <= o.max_cleanup_mm * ppm:
        # below ~1.5 px/mm a 3 px disk would be wider than the gaps between socks lying close
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        if not cut_lines:  # a closing would join the instances again across their lines
            fg = cv2.morphologyEx(fg, cv2.MORPH_CLOSE, kernel)
        fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, kernel)
    fg = fill_holes(fg.view(bool))
    if kind == "uniform" and o.local_sheet:
        fg = complete_outlines(fg, lighter, min_area_px=0.2 * o.min_area_mm2 * ppm ** 2)
    n, comp, stats, _ = cv2.connectedComponentsWithStats(fg.view(np.uint8), connectivity=8)
    if n <= 1:
        return []
    on_border = np.bincount(np.concatenate([comp[0], comp[-1], comp[1:-1, 0], comp[1:-1, -1]]),
                            minlength=n)
    # an object along the border (the sheet's edge, a floor strip): long contact that is a good
    # share of its outline; a sock cut by the border touches it for about its width only
    outline = 2 * (stats[:, cv2.CC_STAT_WIDTH] + stats[:, cv2.CC_STAT_HEIGHT])
    along_border = (on_border > o.max_border_contact_mm * ppm) & (on_border > 0.25 * outline)
    if o.keep_sock_sized_at_border:
        # a sock filling a close-up's frame touches it along its length; it stays sock-sized
        # (no wider than a sock, no bigger than one), a sheet's edge or a floor strip does not
        # (and it crosses the border at most twice, each time for at most its length)
        sock_like = along_border & (on_border <= 2 * NOMINAL_SOCK_LENGTH_MM * ppm)
        along_border &= ~_sock_sized(comp, stats, sock_like, min_width_px=o.min_sock_width_mm * ppm,
                                     max_width_px=o.max_sock_width_mm * ppm,
                                     max_area_px=o.max_sock_area_mm2 * ppm ** 2)
    keep = (stats[:, cv2.CC_STAT_AREA] >= o.min_area_mm2 * ppm ** 2) & ~along_border
    keep[0] = False
    # glare is a polished floor's: on the green cloth a white sock is as colourless as glare and,
    # rendered, about as soft-edged (0.45-0.55 where the floor's glare measured 0.25-0.3)
    if kind == "uniform" and o.glare_sharpness is not None and keep.any():
        keep &= ~glare_components(lab, comp, stats, keep, px_per_mm=ppm, max_sharpness=o.glare_sharpness)
    fg = keep[comp]
    if o.split_socks:
        if cut_lines:
            # the instances are apart already; a neck split would cut a crew sock at its ankle
            n, labels = cv2.connectedComponents(fg.view(np.uint8), connectivity=8)
            labels, n = labels.astype(np.int32), n - 1
            split = touching_labels(labels)
        else:
            labels, n, split = split_touching(fg, min_width_px=o.min_sock_width_mm * ppm, split_h=o.split_h,
                                              max_radius_px=o.max_sock_width_mm * ppm / 2)
        if n:
            labels, n, split = split_side_by_side(labels, n, split, px_per_mm=ppm,
                                                  max_area_mm2=o.max_sock_area_mm2,
                                                  max_radius_px=o.max_sock_width_mm * ppm / 2,
                                                  max_ridge_width_px=(o.ridge_width_share * o.max_sock_width_mm * ppm
                                                                      if o.ridge_width_share else None))
        if kind == "uniform" and o.edge_splits and n:
            labels, n, split = split_at_edges(labels, n, split, edge_strength(lab), px_per_mm=ppm,
                                              max_area_mm2=o.max_sock_area_mm2,
                                              max_radius_px=o.max_sock_width_mm * ppm / 2)
        if len(split) > 1 and not cut_lines:  # instances were never split: nothing to rejoin
            labels, n, split = rejoin_pieces(labels, n, split, fg, max_radius_px=o.max_sock_width_mm * ppm / 2,
                                             max_area_px=o.max_sock_area_mm2 * ppm ** 2)
        if kind == "green" and n:
            # on the cloth, a sock in the cloth's colour shows as fragments (its stripes, heel, toe);
            # on a sheet, fragments are more often parts of different white socks, left apart
            # merging renumbers; split flags follow the pixels of the regions they were set on
            flagged = np.isin(labels, list(split)) if split else np.zeros(labels.shape, bool)
            labels, n = merge_fragments(labels, n, px_per_mm=ppm, max_area_mm2=o.max_sock_area_mm2,
                                        max_radius_px=o.max_sock_width_mm * ppm / 2)
            split = set(np.unique(labels[flagged & (labels > 0)]).tolist()) if split else set()
    else:
        n, labels = cv2.connectedComponents(fg.view(np.uint8), connectivity=8)
        labels, n, split = labels.astype(np.int32), n - 1, set()
    if n == 0:
        return []
    if n >= np.iinfo(np.uint16).max:
        raise ValueError(f"segment_socks found {n} regions; at most {np.iinfo(np.uint16).max - 1} are supported")
    # one crop (working and input resolution) around all socks, a working pixel of margin
    ys, xs = np.nonzero(labels.any(axis=1))[0], np.nonzero(labels.any(axis=0))[0]
    y0, y1 = max(int(ys[0]) - 2, 0), min(int(ys[-1]) + 3, sh)
    x0, x1 = max(int(xs[0]) - 2, 0), min(int(xs[-1]) + 3, sw)
    # the input-resolution crop that maps back onto the working crop
    fy = slice(round(y0 * h / sh), round(y1 * h / sh))
    fx = slice(round(x0 * w / sw), round(x1 * w / sw))
    if scale < 1.0:
        full = _refine_labels(labels, score, o.threshold, crop_work=(slice(y0, y1), slice(x0, x1)),
                              crop_full=(fy, fx), edge_level=o.edge_level)
    else:
        full = np.where(labels[y0:y1, x0:x1] > 0, labels[y0:y1, x0:x1], 0)
    regions = []
    min_area_px = o.min_area_mm2 * px_per_mm ** 2
    # each label's box inside the input-resolution crop, from its working-resolution box
    boxes = ndi.find_objects(labels[y0:y1, x0:x1])
    ry, rx = full.shape[0] / (y1 - y0), full.shape[1] / (x1 - x0)
    for lab_id, box in enumerate(boxes, start=1):
        if box is None:
            continue
        by = slice(max(int((box[0].start - 1) * ry), 0), min(int(np.ceil((box[0].stop + 1) * ry)), full.shape[0]))
        bx = slice(max(int((box[1].start - 1) * rx), 0), min(int(np.ceil((box[1].stop + 1) * rx)), full.shape[1]))
        piece = full[by, bx] == lab_id
        if np.count_nonzero(piece) < min_area_px:
            continue
        mask = np.zeros((h, w), bool)
        oy, ox = fy.start + by.start, fx.start + bx.start
        mask[oy:oy + piece.shape[0], ox:ox + piece.shape[1]] = piece
        regions.append(_region_in_box(mask, ox, oy, piece.shape[1], piece.shape[0],
                                      touching_others=lab_id in split))
    return sorted(regions, key=lambda r: -r.area_px)


def sock_width_px(mask: np.ndarray, *, min_width_px: float = 4.0) -> float:
    """Typical width (px) of the socks of a foreground mask: twice the median distance-transform
    value on the mask's medial ridge (the pixels that are a local maximum of the distance to the
    background), or NaN for an empty mask.

    A sock is a flat tube: along its medial axis the distance to its outline is half its width,
    nearly everywhere (the heel and toe are a small share of the ridge). Socks that touch at a
    point, or are split wrongly, keep their ridges, so this does not depend on how a pile is cut
    into socks; socks lying side by side along their length widen it (the median is robust to a
    few). ``min_width_px`` drops the ridges of thin specks.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"sock_width_px needs a 2-D (H, W) mask, got shape {mask.shape}")
    dist = cv2.distanceTransform(np.pad(mask, 1).view(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    ridge = (dist >= cv2.dilate(dist, np.ones((3, 3), np.uint8))) & (dist >= min_width_px / 2)
    if not ridge.any():
        return float("nan")
    return 2.0 * float(np.median(dist[ridge]))


def _hull_area(contour_px: np.ndarray) -> float:
    return float(cv2.contourArea(cv2.convexHull(contour_px.astype(np.float32))))


def estimate_px_per_mm(rgb, *, segment=None, sock_length_mm: float = NOMINAL_SOCK_LENGTH_MM,
                       rough_px_per_mm: float | None = None,
                       min_sock_area_mm2: float = 9000.0, rounds: int = 2,
                       length_percentile: float = 75.0, method: str = "width",
                       sock_width_mm: float = NOMINAL_SOCK_WIDTH_MM,
                       segment_options: SegmentOptions | None = None, min_solidity: float = 0.6) -> float:
    """Estimate the scale of a photograph of flat socks from the socks' own widths (or lengths).

    The image is segmented at a rough scale (``rough_px_per_mm``; default: the long side is taken
    to span 1.6 m, a bed or a stretch of floor). With ``method="width"`` (default) the socks'
    typical width in pixels (:func:`sock_width_px` of the union of the regions: the medial
    ridge of the foreground, which does not depend on how touching socks were split or merged)
    is taken to be ``sock_width_mm``; only regions at least ``min_solidity`` of their convex
    hull count (a white sock found as its outline only is a thin ring). With ``method="length"``, the ``length_percentile``
    percentile of the long sides of the regions' minimum-area rectangles (of the regions of at
    least ``min_sock_area_mm2``, when there are any) is taken to be ``sock_length_mm`` (a count
    of merged or split regions moves it: the width is the steadier cue). This is repeated
    ``rounds`` times, each segmenting at the previous estimate (the segmentation's size limits
    depend on the scale). ``segment_options`` go to :func:`segment_socks` (e.g.
    ``SegmentOptions.preset("photo")``). For photographs without a ruler (the real piles); a camera with
    calibration knows its scale instead.

    Returns
    -------
    float, px per mm; the rough scale when no sock is found
    """
    rgb = check_rgb(rgb)
    check_positive(sock_length_mm, "sock_length_mm")
    check_positive(sock_width_mm, "sock_width_mm")
    if method not in ("width", "length"):
        raise ValueError(f"method must be 'width' or 'length', got {method!r}")
    if int(rounds) < 1:
        raise ValueError(f"rounds must be at least 1, got {rounds}")
    rough = (max(rgb.shape[:2]) / 1600.0 if rough_px_per_mm is None
             else check_positive(rough_px_per_mm, "rough_px_per_mm"))
    if segment is None:
        # the width needs the foreground only, not how it is cut into socks
        options = (SegmentOptions() if segment_options is None else segment_options).replace(
            split_socks=method != "width")

        def segment(image, *, px_per_mm):
            return segment_socks(image, px_per_mm=px_per_mm, options=options)
    elif segment_options is not None:
        raise ValueError("segment_options go to segment_socks; pass them inside a custom segment")
    scale = rough
    for _ in range(int(rounds)):
        regions = segment(rgb, px_per_mm=scale)
        if not regions:
            return scale
        if method == "width":
            # solid regions only: a white sock seen as its outline only is a thin ring
            solid = [r for r in regions if r.area_px >= min_solidity * _hull_area(r.contour_px)] or regions
            union = np.zeros(rgb.shape[:2], bool)
            for r in solid:
                union |= r.mask
            width_px = sock_width_px(union, min_width_px=0.3 * sock_width_mm * scale)
            if not np.isfinite(width_px):
                return scale
            scale = width_px / sock_width_mm
            continue
        # fragments (a heel, a shadow) would pull the median down: prefer sock-sized regions
        sized = [r for r in regions if r.area_px >= min_sock_area_mm2 * scale ** 2] or regions
        longs = [max(cv2.minAreaRect(r.contour_px.astype(np.float32))[1]) for r in sized]
        scale = float(np.percentile(longs, length_percentile)) / sock_length_mm
    return scale
