"""Feature extraction for the sock classifiers: patch LBP / MR8 histograms, sock shape, size.

Every sock is first cut out and resampled to one canonical scale (``FeatureParams.px_per_mm``), so
that features mean the same at any camera resolution (a low-resolution image is upsampled and
loses texture, which is what the resolution experiment measures). Patches (see
:mod:`daemon.perception.texture.patches`) are rotation-normalised; their LBP is computed after the
rotation, on all patches at once (tiled into one image with a one-pixel margin each).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from daemon.perception.checks import check_mask, check_positive, check_rgb, mask_box
from daemon.perception.texture.hog import hog_descriptor
from daemon.perception.texture.lbp import N_BINS, local_binary_pattern
from daemon.perception.texture.patches import (
    PatchSpec,
    extract_patches,
    mask_moments,
    outer_border_points,
    principal_angle_rad,
    sock_patches,
)

#: version of the feature code: bump when a change alters feature values (models are refused)
FEATURE_VERSION = 1


@dataclass(frozen=True)
class FeatureParams:
    """Parameters that define the features (stored with every model and checked on load)."""

    px_per_mm: float = 2.0
    patch_size_mm: float = 20.0
    contour_stride_mm: float = 12.0
    grid_stride_mm: float = 14.0
    min_coverage: float = 0.6
    lbp_method: str = "default"
    max_patches: int = 64
    shape_size_px: tuple[int, int] = (128, 64)
    macro_lbp: bool = False
    version: int = FEATURE_VERSION

    def __post_init__(self):
        check_positive(self.px_per_mm, "px_per_mm")
        if self.lbp_method not in N_BINS:
            raise ValueError(f"unknown lbp_method {self.lbp_method!r}")
        if self.max_patches < 1:
            raise ValueError(f"max_patches must be >= 1, got {self.max_patches}")

    @property
    def patch_spec(self) -> PatchSpec:
        return PatchSpec(size_mm=self.patch_size_mm, contour_stride_mm=self.contour_stride_mm,
                         grid_stride_mm=self.grid_stride_mm, min_coverage=self.min_coverage)

    def to_json(self) -> dict:
        d = asdict(self)
        d["shape_size_px"] = list(self.shape_size_px)
        return d


@dataclass(frozen=True)
class SockView:
    """One sock cut out and resampled to the canonical scale."""

    gray: np.ndarray       # (h, w) uint8
    mask: np.ndarray       # (h, w) bool
    contour_px: np.ndarray  # (N, 2) float64 in the view
    px_per_mm: float


def sock_view(rgb, mask, *, px_per_mm: float, params: FeatureParams = FeatureParams(),
              within_px: tuple[int, int, int, int] | None = None) -> SockView:
    """Cut the sock out of the image (bbox + margin) and resample it to ``params.px_per_mm``.

    Parameters
    ----------
    rgb : (H, W, 3) uint8; mask : (H, W) bool, the sock's pixels; px_per_mm : image scale
    within_px : a box known to hold the mask (``checks.mask_box``), e.g. its region's bbox_px
    """
    rgb = check_rgb(rgb)
    mask = check_mask(mask, rgb.shape[:2])
    px_per_mm = check_positive(px_per_mm, "px_per_mm")
    bx, by, bw, bh = mask_box(mask, within_px=within_px)
    if bw == 0 or bh == 0:
        raise ValueError("the sock mask is empty")
    margin = int(np.ceil(params.patch_size_mm * px_per_mm / 2)) + 2
    h, w = mask.shape
    x0, x1 = max(bx - margin, 0), min(bx + bw + margin, w)
    y0, y1 = max(by - margin, 0), min(by + bh + margin, h)
    gray = cv2.cvtColor(np.ascontiguousarray(rgb[y0:y1, x0:x1]), cv2.COLOR_RGB2GRAY)
    cmask = mask[y0:y1, x0:x1]
    f = params.px_per_mm / px_per_mm
    if abs(f - 1.0) > 1e-6:
        size = (max(1, int(round(gray.shape[1] * f))), max(1, int(round(gray.shape[0] * f))))
        gray = cv2.resize(gray, size, interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)
        cmask = cv2.resize(np.ascontiguousarray(cmask).view(np.uint8), size,
                           interpolation=cv2.INTER_NEAREST).astype(bool)
    if not cmask.any():
        raise ValueError("the sock mask vanished after resampling (sock too small)")
    contours, _ = cv2.findContours(cmask.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    return SockView(gray=gray, mask=np.ascontiguousarray(cmask), contour_px=contour,
                    px_per_mm=params.px_per_mm)


def view_patches(view: SockView, params: FeatureParams, *, max_patches: int | None = None):
    """Rotation-normalised patches of a view, at most ``max_patches`` (evenly spread).

    Returns gray patches with a 1-px margin (N, S+2, S+2) uint8, masks (N, S, S) bool, centres,
    angles, is_contour.
    """
    k = params.max_patches if max_patches is None else max_patches
    return sock_patches(view.gray, view.mask, view.contour_px, px_per_mm=view.px_per_mm,
                        spec=params.patch_spec, margin_px=1, max_patches=k)


def tiled_lbp(gray_patches: np.ndarray, *, method: str) -> np.ndarray:
    """LBP codes of many patches at once: (N, S+2, S+2) uint8 -> (N, S, S) codes (margin cut)."""
    n, hp, wp = gray_patches.shape
    if n == 0:
        return np.zeros((0, hp - 2, wp - 2), np.uint8)
    tile = gray_patches.reshape(n * hp, wp)  # patches stacked vertically, margins keep them apart
    codes = local_binary_pattern(tile, method=method).reshape(n, hp, wp)
    return codes[:, 1:-1, 1:-1]


def masked_histograms(codes: np.ndarray, masks: np.ndarray, n_bins: int) -> np.ndarray:
    """Per-patch L1-normalised histograms of ``codes`` (N, S, S) within ``masks``: (N, n_bins)."""
    n = codes.shape[0]
    idx = (np.arange(n)[:, None, None] * n_bins + codes.astype(np.intp))[masks]
    hist = np.bincount(idx, minlength=n * n_bins).reshape(n, n_bins).astype(np.float64)
    return hist / np.maximum(hist.sum(1, keepdims=True), 1)


def patch_lbp_features(view: SockView, params: FeatureParams = FeatureParams(), *,
                       max_patches: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """LBP histograms of a sock's patches.

    Returns
    -------
    X : (N, n_bins) float64, rows sum to 1; is_contour : (N,) bool
    """
    g, m, c, a, ic = view_patches(view, params, max_patches=max_patches)
    codes = tiled_lbp(g, method=params.lbp_method)
    X = masked_histograms(codes, m, N_BINS[params.lbp_method])
    if params.macro_lbp:
        X = np.hstack([X, _macro_lbp(view, params, c, a)]) / 2.0
    return X, ic


def _macro_lbp(view: SockView, params: FeatureParams, centres: np.ndarray,
               angles: np.ndarray) -> np.ndarray:
    """LBP histograms of the same patches at half scale (macro texture: stitch pattern rather
    than the yarn): (N, n_bins)."""
    n_bins = N_BINS[params.lbp_method]
    if len(centres) == 0:
        return np.zeros((0, n_bins))
    half_gray = cv2.pyrDown(view.gray)
    half_mask = cv2.resize(view.mask.view(np.uint8), (half_gray.shape[1], half_gray.shape[0]),
                           interpolation=cv2.INTER_NEAREST)
    size = max(4, int(round(params.patch_size_mm * params.px_per_mm / 2)))
    # pyrDown maps pixel centre x to (x - 0.5) / 2 + 0.5 - 0.5 = x / 2 in the half image grid
    half_c = centres / 2.0
    g = extract_patches(half_gray, half_c, angles, size_px=size + 2)
    m = extract_patches(half_mask, half_c, angles, size_px=size, interpolation=cv2.INTER_NEAREST)
    codes = tiled_lbp(g, method=params.lbp_method)
    hist = masked_histograms(codes, m.astype(bool), n_bins)
    return hist


def patch_texton_features(view: SockView, textons: np.ndarray, params: FeatureParams = FeatureParams(),
                          *, max_patches: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """MR8 texton histograms of a sock's patches (MR8 is rotation-invariant: computed once on the
    view, then the texton label map is cut into the same patches).

    Returns
    -------
    X : (N, n_textons) float64; is_contour : (N,) bool
    """
    from daemon.perception.texture.mr8 import mr8_responses, texton_map

    n_textons = len(textons)
    if n_textons > 256:
        raise ValueError(f"at most 256 textons are supported, got {n_textons}")
    labels = np.zeros(view.mask.shape, np.uint8)  # only sock pixels are ever counted
    labels[view.mask] = texton_map(mr8_responses(view.gray)[view.mask][:, None, :], textons)[:, 0]
    _, m, c, a, ic = view_patches(view, params, max_patches=max_patches)
    size = m.shape[1] if len(m) else 2
    lab_patches = extract_patches(labels, c, a, size_px=size, interpolation=cv2.INTER_NEAREST)
    return masked_histograms(lab_patches, m, n_textons), ic


def view_mr8_samples(view: SockView, *, n: int, rng: np.random.Generator) -> np.ndarray:
    """Random MR8 vectors from a sock's pixels (texton training): (n, 8) float32."""
    from daemon.perception.texture.mr8 import mr8_responses

    resp = mr8_responses(view.gray)[view.mask]
    if len(resp) == 0:
        return np.zeros((0, resp.shape[-1]), np.float32)
    return resp[rng.choice(len(resp), size=min(n, len(resp)), replace=False)]


def upright_mask(mask: np.ndarray, *, size_px: tuple[int, int], moments: dict | None = None) -> np.ndarray:
    """The mask turned so its long axis is horizontal, cropped and resized to ``size_px`` (w, h).

    ``moments``: the mask's ``patches.mask_moments`` when already computed."""
    # centroid from the moments: exact integer sums over the pixels, as a mean of their indices
    m = mask_moments(mask) if moments is None else moments
    if m["m00"] == 0:
        raise ValueError("upright_mask needs a non-empty mask")
    theta = principal_angle_rad(mask, moments=m)
    cx, cy = m["m10"] / m["m00"], m["m01"] / m["m00"]
    half = int(np.ceil(np.hypot(mask.shape[0], mask.shape[1]) / 2)) + 2
    big = extract_patches(mask.view(np.uint8), np.array([[cx, cy]]), np.array([theta]),
                          size_px=2 * half, interpolation=cv2.INTER_NEAREST)[0]
    x0, y0, w, h = cv2.boundingRect(big)
    crop = big[y0:y0 + h, x0:x0 + w]
    return cv2.resize(crop * 255, tuple(size_px), interpolation=cv2.INTER_AREA)


def shape_features(view: SockView, params: FeatureParams = FeatureParams()) -> np.ndarray:
    """Global shape of a sock, non-negative, for the bunched classifier: (32,) float64.

    HOG of the upright mask (2 cells x 9 bins), the thickness profile along the long axis (8
    bins, relative to the largest), and length / width in mm, fill ratio, solidity, each scaled to
    about [0, 1].
    """
    mask = view.mask
    moments = mask_moments(mask)  # one pass for the upright mask and the size
    up = upright_mask(mask, size_px=params.shape_size_px, moments=moments)
    hog = hog_descriptor(up, n_cells=2, n_bins=9)
    thickness = (up > 127).sum(0).astype(np.float64)
    prof = np.array([seg.mean() for seg in np.array_split(thickness, 8)])
    prof = prof / max(prof.max(), 1e-9)
    w_mm, h_mm = size_mm(mask, px_per_mm=view.px_per_mm, moments=moments)
    area = float(mask.sum())
    fill = area / max(w_mm * h_mm * view.px_per_mm ** 2, 1.0)
    hull = cv2.convexHull(view.contour_px.astype(np.float32))
    solidity = area / max(cv2.contourArea(hull), 1.0)
    extras = np.array([w_mm / 400.0, h_mm / 400.0, min(fill, 1.0), min(solidity, 1.0),
                       h_mm / max(w_mm, 1e-9)])
    return np.concatenate([hog, prof / 8.0, extras / 5.0])


def size_mm(mask: np.ndarray, *, px_per_mm: float, moments: dict | None = None) -> tuple[float, float]:
    """Length and width of the mask along its principal axes, mm (length >= width).

    ``moments``: the mask's ``patches.mask_moments`` when already computed."""
    theta = principal_angle_rad(mask, moments=moments)
    u = np.array([np.cos(theta), -np.sin(theta)])
    v = np.array([-u[1], u[0]])
    # a linear function's extremes over the mask's pixels lie on its outer borders
    border = outer_border_points(mask)
    if border is None:
        raise ValueError("size_mm needs a non-empty mask")
    pts = border.astype(np.float64)
    a, b = pts @ u, pts @ v
    return float((a.max() - a.min() + 1) / px_per_mm), float((b.max() - b.min() + 1) / px_per_mm)


def bunched_features(view: SockView, params: FeatureParams = FeatureParams(), *,
                     patch_lbp: np.ndarray | None = None) -> np.ndarray:
    """LBP (mean patch histogram) + shape, each block summing to about 1: for the chi2 SVM.

    ``patch_lbp``: the view's patch histograms when already computed."""
    X = patch_lbp_features(view, params)[0] if patch_lbp is None else patch_lbp
    n = N_BINS[params.lbp_method]
    lbp = X[:, :n].mean(0) if len(X) else np.full(n, 1.0 / n)
    lbp = lbp / max(lbp.sum(), 1e-12)
    shape = shape_features(view, params)
    return np.concatenate([lbp, shape / max(shape.sum(), 1e-9)])
