"""Square patches of a sock, rotation-normalised: along the contour and on an interior grid.

A patch is a centre ``(x, y)`` in pixels, an angle and a side length. Contour patches sit just
inside the outline, turned so that the contour's tangent is horizontal in the patch (the outside of
the sock up); interior patches lie on a grid aligned with the sock's principal axis and are turned
so that axis is horizontal. Sizes and strides are in millimetres and become pixels through
``px_per_mm``.

Angles follow the project convention ``theta = atan2(-dy, dx)`` (y up is positive).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from daemon.perception.checks import check_positive


@dataclass(frozen=True)
class PatchSpec:
    """Patch layout: side length and strides in mm, minimum share of sock pixels in a patch."""

    size_mm: float = 20.0
    contour_stride_mm: float = 12.0
    grid_stride_mm: float = 14.0
    min_coverage: float = 0.6

    def __post_init__(self):
        for name in ("size_mm", "contour_stride_mm", "grid_stride_mm"):
            check_positive(getattr(self, name), name)
        if not 0.0 < self.min_coverage <= 1.0:
            raise ValueError(f"min_coverage must be in (0, 1], got {self.min_coverage}")


def outer_border_points(mask: np.ndarray) -> np.ndarray | None:
    """The pixels on the outer borders of a mask's components, ``(N, 2) int32`` (x, y), or None
    for an empty mask.

    Every extreme of the mask's pixel set (its convex hull, the extents along any direction, its
    bounding box and minimum-area rectangle) lies on these borders: past an extreme pixel the
    whole ray is background. So they stand in for all the mask's pixels at ~20x fewer points.
    """
    contours, _ = cv2.findContours(np.ascontiguousarray(mask).view(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    return np.vstack([c.reshape(-1, 2) for c in contours])


def mask_moments(mask: np.ndarray) -> dict:
    """``cv2.moments`` of a binary mask (bool or uint8), for reuse by the functions below."""
    mask = np.asarray(mask)
    return cv2.moments(np.ascontiguousarray(mask).view(np.uint8) if mask.dtype == np.bool_ else mask,
                       binaryImage=True)


def principal_angle_rad(mask: np.ndarray, *, moments: dict | None = None) -> float:
    """Angle of the mask's long axis, ``atan2(-dy, dx)`` convention, in (-pi/2, pi/2].

    ``moments``: the mask's :func:`mask_moments` when already computed."""
    m = mask_moments(mask) if moments is None else moments
    if m["m00"] < 2:
        return 0.0
    # orientation of the second central moments (image y down), turned to the y-up convention
    phi = 0.5 * np.arctan2(2 * m["mu11"], m["mu20"] - m["mu02"])
    theta = float(-phi)
    if theta <= -np.pi / 2:
        theta += np.pi
    elif theta > np.pi / 2:
        theta -= np.pi
    return theta


def _resample_closed(contour: np.ndarray, step_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``step_px`` along a closed contour and their unit tangents."""
    closed = np.vstack([contour, contour[:1]])
    seg = np.diff(closed, axis=0)
    seglen = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seglen)])
    total = cum[-1]
    if total <= 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    n = max(int(total // step_px), 1)
    s = (np.arange(n) + 0.5) * (total / n)
    x = np.interp(s, cum, closed[:, 0])
    y = np.interp(s, cum, closed[:, 1])
    # tangent from a smoothed neighbourhood (a few mm either side)
    ds = min(step_px, total / 4)
    xf, yf = np.interp((s + ds) % total, cum, closed[:, 0]), np.interp((s + ds) % total, cum, closed[:, 1])
    xb, yb = np.interp((s - ds) % total, cum, closed[:, 0]), np.interp((s - ds) % total, cum, closed[:, 1])
    t = np.stack([xf - xb, yf - yb], axis=1)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
    return np.stack([x, y], axis=1), t


def contour_patch_centres(mask: np.ndarray, contour_px: np.ndarray, *, px_per_mm: float,
                          spec: PatchSpec = PatchSpec()) -> tuple[np.ndarray, np.ndarray]:
    """Centres (N, 2) float64 and angles (N,) rad of patches just inside the contour.

    The patch centre is half a patch inside the contour along the inward normal; the angle is the
    contour tangent's, flipped so that the sock's outside (the contour) is at the top of the patch.
    """
    px_per_mm = check_positive(px_per_mm, "px_per_mm")
    contour_px = np.asarray(contour_px, dtype=np.float64)
    if contour_px.ndim != 2 or contour_px.shape[1] != 2 or len(contour_px) < 3:
        raise ValueError(f"contour_px must be (N, 2) with N >= 3, got shape {contour_px.shape}")
    pts, tangents = _resample_closed(contour_px, spec.contour_stride_mm * px_per_mm)
    half = spec.size_mm * px_per_mm / 2
    normal = np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)  # one of the two normals
    h, w = mask.shape
    probe = np.round(pts + normal * min(half, 3.0)).astype(int)
    ok = (probe[:, 0] >= 0) & (probe[:, 0] < w) & (probe[:, 1] >= 0) & (probe[:, 1] < h)
    inside = np.zeros(len(pts), bool)
    inside[ok] = mask[probe[ok, 1], probe[ok, 0]]
    normal[~inside] *= -1  # point the normal into the sock
    centres = pts + normal * half
    # the patch's "up" (towards row 0) must be the outward normal. In extract_patches the patch's
    # down axis in the image is (sin th, cos th), so (sin th, cos th) = -out = normal
    angles = np.arctan2(normal[:, 0], normal[:, 1])
    return centres, angles


def grid_patch_centres(mask: np.ndarray, *, px_per_mm: float,
                       spec: PatchSpec = PatchSpec()) -> tuple[np.ndarray, np.ndarray]:
    """Centres (N, 2) and angles (N,) of interior patches on a grid along the principal axis."""
    px_per_mm = check_positive(px_per_mm, "px_per_mm")
    m = mask_moments(mask)
    if m["m00"] == 0:
        return np.zeros((0, 2)), np.zeros(0)
    theta = principal_angle_rad(mask, moments=m)
    cx, cy = m["m10"] / m["m00"], m["m01"] / m["m00"]
    u = np.array([np.cos(theta), -np.sin(theta)])  # axis direction in image (x, y)
    v = np.array([-u[1], u[0]])
    contours, _ = cv2.findContours(mask.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    rel = np.vstack([c.reshape(-1, 2) for c in contours]).astype(np.float64) - (cx, cy)
    a, b = rel @ u, rel @ v
    step = spec.grid_stride_mm * px_per_mm
    ga = np.arange(np.floor(a.min() / step), np.ceil(a.max() / step) + 1) * step
    gb = np.arange(np.floor(b.min() / step), np.ceil(b.max() / step) + 1) * step
    A, B = np.meshgrid(ga, gb)
    pts = np.stack([cx + A.ravel() * u[0] + B.ravel() * v[0], cy + A.ravel() * u[1] + B.ravel() * v[1]], 1)
    # keep centres deep enough inside that the patch is mostly sock
    dist = cv2.distanceTransform(np.pad(mask, 1).view(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    p = np.round(pts).astype(int)
    h, w = mask.shape
    ok = (p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)
    keep = np.zeros(len(pts), bool)
    keep[ok] = dist[p[ok, 1], p[ok, 0]] >= 0.35 * spec.size_mm * px_per_mm
    return pts[keep], np.full(int(keep.sum()), theta)


def extract_patches(image: np.ndarray, centres: np.ndarray, angles: np.ndarray, *,
                    size_px: int, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Rotated square crops, upright in the patch frame.

    Parameters
    ----------
    image : (H, W) or (H, W, C) array (uint8, bool as uint8, or float32)
    centres : (N, 2) float (x, y); angles : (N,) rad, the patch's x axis in the image
    size_px : int, side of each patch

    Returns
    -------
    (N, size_px, size_px[, C]) array of the image's dtype
    """
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    angles = np.asarray(angles, dtype=np.float64).reshape(-1)
    if len(centres) != len(angles):
        raise ValueError(f"{len(centres)} centres but {len(angles)} angles")
    size_px = int(size_px)
    if size_px < 2:
        raise ValueError(f"size_px must be >= 2, got {size_px}")
    c0 = (size_px - 1) / 2.0
    cos, sin = np.cos(angles), np.sin(angles)
    # patch x axis in the image (y down): (cos th, -sin th); patch y (down) axis: (sin th, cos th)
    mats = np.empty((len(centres), 2, 3))
    mats[:, 0, 0], mats[:, 0, 1] = cos, sin
    mats[:, 1, 0], mats[:, 1, 1] = -sin, cos
    mats[:, 0, 2] = centres[:, 0] - (cos + sin) * c0
    mats[:, 1, 2] = centres[:, 1] - (cos - sin) * c0
    if len(centres) >= 2 and interpolation in (cv2.INTER_LINEAR, cv2.INTER_NEAREST):
        return _remap_patches(image, mats, size_px=size_px, interpolation=interpolation)
    return _warp_patches(image, mats, size_px=size_px, interpolation=interpolation)


def _warp_patches(image: np.ndarray, mats: np.ndarray, *, size_px: int,
                  interpolation: int) -> np.ndarray:
    """One ``cv2.warpAffine`` per patch (``mats``: (N, 2, 3) inverse maps, patch -> image)."""
    out = np.zeros((len(mats), size_px, size_px) + image.shape[2:], dtype=image.dtype)
    flags = interpolation | cv2.WARP_INVERSE_MAP
    for i in range(len(mats)):
        cv2.warpAffine(image, mats[i], (size_px, size_px), dst=out[i], flags=flags,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out


#: OpenCV's fixed-point warp: coordinates in 1/1024 px, interpolation table of 32 x 32 steps
_AB_BITS, _INTER_BITS = 10, 5
_INTER_TAB = 1 << _INTER_BITS


def _remap_patches(image: np.ndarray, mats: np.ndarray, *, size_px: int,
                   interpolation: int) -> np.ndarray:
    """All patches in one ``cv2.remap``, bit for bit what :func:`_warp_patches` gives.

    ``cv2.warpAffine`` computes each destination pixel's source position in fixed point
    (``round(M * AB_SCALE)`` per row and per column, summed, shifted) and then remaps with
    those integer positions and interpolation indices; this builds the same maps for every
    patch at once (tests check equality), saving the per-call overhead of ~150 small warps.
    """
    n = len(mats)
    scale = 1 << _AB_BITS
    nearest = interpolation == cv2.INTER_NEAREST
    round_delta = scale // 2 if nearest else scale // _INTER_TAB // 2
    s = np.arange(size_px, dtype=np.float64)
    m = mats.reshape(n, 6)
    # per column x: M0 x, M3 x; per row y: M1 y + M2, M4 y + M5 (OpenCV's order, rounded to
    # nearest even as its saturate_cast<int>)
    col_x = np.rint(np.outer(m[:, 0], s) * scale).astype(np.int32)
    col_y = np.rint(np.outer(m[:, 3], s) * scale).astype(np.int32)
    row_x = np.rint((np.outer(m[:, 1], s) + m[:, 2:3]) * scale).astype(np.int32) + round_delta
    row_y = np.rint((np.outer(m[:, 4], s) + m[:, 5:6]) * scale).astype(np.int32) + round_delta
    x = row_x[:, :, None] + col_x[:, None, :]  # (n, rows, cols)
    y = row_y[:, :, None] + col_y[:, None, :]
    shift = _AB_BITS if nearest else _AB_BITS - _INTER_BITS
    np.right_shift(x, shift, out=x)
    np.right_shift(y, shift, out=y)
    xy = np.empty((n, size_px, size_px, 2), np.int16)
    limits = np.iinfo(np.int16)
    if nearest:
        xy[..., 0], xy[..., 1] = (np.clip(v, limits.min, limits.max) for v in (x, y))
        alpha = None
    else:
        xy[..., 0], xy[..., 1] = (np.clip(v >> _INTER_BITS, limits.min, limits.max) for v in (x, y))
        y &= _INTER_TAB - 1
        y <<= _INTER_BITS
        x &= _INTER_TAB - 1
        y |= x
        alpha = y.astype(np.uint16).reshape(n * size_px, size_px)
    out = cv2.remap(image, xy.reshape(n * size_px, size_px, 2), alpha, interpolation,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.reshape((n, size_px, size_px) + image.shape[2:])


def sock_patches(gray: np.ndarray, mask: np.ndarray, contour_px: np.ndarray, *, px_per_mm: float,
                 spec: PatchSpec = PatchSpec(), margin_px: int = 1, max_patches: int | None = None):
    """Contour and grid patches of one sock with their masks.

    At most ``max_patches`` are returned, spread evenly over the contour and grid candidates.

    Returns
    -------
    gray_patches : (N, S + 2m, S + 2m) uint8, S = size in px, m = ``margin_px`` (for LBP borders)
    mask_patches : (N, S, S) bool, sock pixels of each patch (without margin)
    centres : (N, 2) float64; angles : (N,) float64; is_contour : (N,) bool
    """
    c1, a1 = contour_patch_centres(mask, contour_px, px_per_mm=px_per_mm, spec=spec)
    c2, a2 = grid_patch_centres(mask, px_per_mm=px_per_mm, spec=spec)
    centres = np.vstack([c1, c2])
    angles = np.concatenate([a1, a2])
    is_contour = np.concatenate([np.ones(len(c1), bool), np.zeros(len(c2), bool)])
    if max_patches is not None:
        # a few spare candidates for the ones the coverage test drops
        pick = _spread(len(centres), int(np.ceil(max_patches * 1.25)))
        centres, angles, is_contour = centres[pick], angles[pick], is_contour[pick]
    size = max(4, int(round(spec.size_mm * px_per_mm)))
    m = extract_patches(mask.view(np.uint8), centres, angles, size_px=size,
                        interpolation=cv2.INTER_NEAREST).astype(bool)
    cover = m.reshape(len(m), -1).mean(1) if len(m) else np.zeros(0)
    keep = np.nonzero(cover >= spec.min_coverage)[0]
    if max_patches is not None:
        keep = keep[_spread(len(keep), max_patches)]
    g = extract_patches(gray, centres[keep], angles[keep], size_px=size + 2 * margin_px)
    return g, m[keep], centres[keep], angles[keep], is_contour[keep]


def _spread(n: int, k: int) -> np.ndarray:
    """Up to ``k`` indices spread evenly over ``range(n)``."""
    if n <= k:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, k).round().astype(int))
