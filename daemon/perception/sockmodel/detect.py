"""Landmark patch detectors of the sock model (pure; models in ``daemon/models/landmarks.*``).

Patches, as in the Berkeley code, are the sock pixels within a radius of a centre:

* **contour patches** (sideways, heel up/down): centres every ``contour_step_mm`` along the
  outline; feature = the LBP histogram (8 neighbours, radius 1, the 10 rotation-invariant uniform
  codes: the patches are not turned to the contour normal, and socks lie at any angle) of the
  patch, how much of five squares about the centre the sock fills (the local shape: a toe or a
  heel is convex, the opening has square corners), and its grey level and colour relative to the
  whole sock (reinforced heel / toe yarn is darker; cuff, heel and toe may have their own colour);
* **interior patches** (bunched; heel up vs down): centres on a grid inside the mask; feature = the
  LBP histogram and the relative grey level and colour.

Each detector is a binary SVM with the exponential chi-squared kernel and a Platt-calibrated
probability (the paper's libsvm probability outputs): a ``daemon.perception.classify.svm.SvmModel`` stored
with ``daemon.perception.modelio`` (arrays only, no pickle). Detectors per configuration:
``sideways``: opening, heel, toe, generic; ``heel``: opening, toe, generic, heel_visible
(interior); ``bunched``: inside (inside-out face, interior), opening (the rolled rim, interior).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from daemon.perception.checks import mask_box
from daemon.perception.classify.svm import SvmModel, svm_arrays, svm_from_arrays
from daemon.perception.modelio import load_model, save_model
from daemon.perception.sockmodel.fit import Grid, resample_closed
from daemon.perception.texture.color import N_BINS as N_COLOUR_BINS
from daemon.perception.texture.color import N_HUE_BINS
from daemon.perception.texture.distance import ReferenceHistograms, chi2_distances
from daemon.perception.texture.lbp import N_BINS, local_binary_pattern
from daemon.perception.types import SockRegion

FORMAT_VERSION = 4   # 4: patch statistics read every 2nd pixel of large patches; uint8 grey
LBP_METHOD = "uniform"
MODEL_STEM = "landmarks"
MODEL_KIND = "sock landmark detectors"
HEEL_SIDE_STEM = "heel_side"

CONTOUR_DETECTORS = {"sideways": ("opening", "heel", "toe", "generic"),
                     "heel": ("opening", "toe", "generic")}
INTERIOR_DETECTORS = {"bunched": ("inside", "opening"), "heel": ("heel_visible",)}


@dataclass(frozen=True)
class PatchSettings:
    """Patch geometry in millimetres (converted with the image's px_per_mm)."""

    contour_step_mm: float = 6.0
    contour_radius_mm: float = 10.0
    interior_step_mm: float = 10.0
    interior_radius_mm: float = 7.0
    shape_radii: tuple[float, ...] = (0.6, 1.0, 1.6, 2.4, 3.5)   # x contour_radius_mm
    grid_cell_mm: float = 2.0
    falloff_mm: float = 8.0

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


DEFAULT_PATCHES = PatchSettings()


def _disk_offsets(radius_px: float, *, stride: int = 1) -> np.ndarray:
    """Integer offsets (n, 2) within ``radius_px`` of the origin, every ``stride``-th pixel."""
    r = int(np.ceil(radius_px))
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    keep = (xx * xx + yy * yy <= radius_px * radius_px) & (xx % stride == 0) & (yy % stride == 0)
    return np.stack([xx[keep], yy[keep]], axis=1)


def patch_stride(radius_px: float) -> int:
    """Pixel stride of the patch statistics: every pixel of small patches, every 2nd row and
    column of patches over 12 px in radius (still ~100+ pixels per histogram, 4x fewer reads)."""
    return 2 if radius_px > 12.0 else 1


@dataclass(frozen=True)
class SockCrop:
    """One sock's padded bounding box: LBP codes, hue bins, grey levels and mask.

    ``hue`` holds the 20 bins of ``daemon.perception.texture.color`` (19 hues + 1 colourless); ``sock_hue``
    and ``sock_gray`` are the whole sock's hue histogram and mean grey level (patch features are
    relative to them, so they carry "darker / another colour than the rest of this sock").
    """

    codes: np.ndarray        # (h, w) uint8
    hue: np.ndarray          # (h, w) uint8 in [0, 20)
    gray: np.ndarray         # (h, w) uint8
    mask: np.ndarray         # (h, w) bool
    origin_px: tuple[int, int]
    sock_hue: np.ndarray     # (20,) float64
    sock_gray: float


#: OpenCV hue (0..179) -> bin of ``color.hue_histogram``, as a lookup table
_HUE_LUT = np.minimum(np.arange(256) * N_HUE_BINS // 180, N_HUE_BINS - 1).astype(np.uint8)


def _hue_bins(rgb: np.ndarray, *, min_saturation: float = 0.15, min_value: float = 0.15) -> np.ndarray:
    """Per-pixel bins of ``color.hue_histogram`` (same rule): (h, w) uint8 in [0, 20)."""
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)
    bins = cv2.LUT(np.ascontiguousarray(hsv[..., 0]), _HUE_LUT)
    # saturation or value below the thresholds (same strict "<" as hue_histogram)
    colourless = (cv2.compare(np.ascontiguousarray(hsv[..., 1]), min_saturation * 255, cv2.CMP_LT)
                  | cv2.compare(np.ascontiguousarray(hsv[..., 2]), min_value * 255, cv2.CMP_LT))
    bins[colourless.astype(bool)] = N_HUE_BINS
    return bins


def sock_crop(rgb: np.ndarray, mask: np.ndarray, *, pad_px: int,
              within_px: tuple[int, int, int, int] | None = None) -> SockCrop:
    """Codes and maps of the sock's bounding box padded by ``pad_px`` (clipped to the image);
    ``within_px``: a box known to hold the mask (``checks.mask_box``)."""
    bx, by, bw, bh = mask_box(mask, within_px=within_px)
    if bw == 0 or bh == 0:
        raise ValueError("the sock mask is empty; need at least one pixel")
    h, w = mask.shape
    x0, x1 = max(0, bx - pad_px), min(w, bx + bw + pad_px)
    y0, y1 = max(0, by - pad_px), min(h, by + bh + pad_px)
    sub = np.ascontiguousarray(rgb[y0:y1, x0:x1])
    gray = cv2.cvtColor(sub, cv2.COLOR_RGB2GRAY)          # 0.299 R + 0.587 G + 0.114 B, rounded
    m = mask[y0:y1, x0:x1]
    hue = _hue_bins(sub)
    # counts of the sock's pixels per bin (exact integers in float32 up to 2^24 pixels)
    sock_hue = cv2.calcHist([hue], [0], m.view(np.uint8), [N_COLOUR_BINS],
                            [0, N_COLOUR_BINS])[:, 0].astype(np.float64)
    return SockCrop(local_binary_pattern(gray, method=LBP_METHOD), hue, gray, m,
                    (int(x0), int(y0)), sock_hue / sock_hue.sum(), float(gray[m].mean()))


def patch_crop(rgb: np.ndarray, mask: np.ndarray, *, px_per_mm: float,
               patches: PatchSettings = DEFAULT_PATCHES,
               within_px: tuple[int, int, int, int] | None = None) -> SockCrop:
    """The crop every patch statistic of this sock reads from.

    Patch statistics count sock pixels only, so the crop is the mask's bounding box padded by
    one pixel (the LBP neighbours of its edge pixels): the same features as a crop padded by the
    patch radius, with a fifth to a third fewer pixels for the LBP, hue and grey passes.
    ``px_per_mm`` and ``patches`` are kept for the callers' signature; ``within_px`` as in
    :func:`sock_crop`.
    """
    return sock_crop(rgb, mask, pad_px=1, within_px=within_px)


def _gather(crop: SockCrop, centres_px: np.ndarray, radius_px: float):
    off = _disk_offsets(radius_px, stride=patch_stride(radius_px))
    h, w = crop.mask.shape
    c = np.round(centres_px - np.array(crop.origin_px)).astype(np.intp)
    x = c[:, None, 0] + off[None, :, 0]
    y = c[:, None, 1] + off[None, :, 1]
    inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    # flat indices into the crop's raveled maps: one take per map instead of a 2-D fancy index
    flat = np.clip(y, 0, h - 1) * w + np.clip(x, 0, w - 1)
    return flat, inside & np.take(crop.mask.reshape(-1), flat), off.shape[0]


def _binned(values: np.ndarray, valid: np.ndarray, n_bins: int) -> np.ndarray:
    idx = np.arange(len(values))[:, None] * n_bins + values.astype(np.intp)
    hist = np.bincount(idx[valid], minlength=len(values) * n_bins).reshape(len(values), n_bins)
    hist = hist.astype(np.float64)
    return hist / np.maximum(valid.sum(axis=1), 1)[:, None]


def _patch_means(crop: SockCrop, centres_px: np.ndarray, *, radius_px: float):
    """LBP histograms (P, n_bins), disc fills (P,), grey level / the sock's (P,) and hue
    chi-squared distance to the sock's (P,), in one pass over the patch pixels."""
    flat, valid, n_off = _gather(crop, centres_px, radius_px)
    hist = _binned(np.take(crop.codes.reshape(-1), flat), valid, N_BINS[LBP_METHOD])
    n = np.maximum(valid.sum(axis=1), 1)
    mean_gray = np.where(valid, np.take(crop.gray.reshape(-1), flat), 0.0).sum(axis=1) / n
    hue = _binned(np.take(crop.hue.reshape(-1), flat), valid, N_COLOUR_BINS)
    num = (hue - crop.sock_hue) ** 2
    den = hue + crop.sock_hue
    chi = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0).sum(axis=1)
    return hist, valid.sum(axis=1) / n_off, mean_gray / max(crop.sock_gray, 1.0), chi


def _patch_stats(crop: SockCrop, centres_px: np.ndarray, *, radius_px: float):
    """LBP histograms (P, n_bins), disc fills (P,) and relative grey / colour (P, 2) in one pass."""
    hist, fill, grey, chi = _patch_means(crop, centres_px, radius_px=radius_px)
    rel = np.clip(0.5 + 4.0 * (grey - 1.0), 0.0, 1.0)
    return hist, fill, np.stack([rel, np.clip(chi / 2.0, 0.0, 1.0)], axis=1)


def patch_histograms(crop: SockCrop, centres_px: np.ndarray, *, radius_px: float) -> tuple[np.ndarray, np.ndarray]:
    """LBP histograms of the sock pixels within ``radius_px`` of each centre.

    Returns
    -------
    hist : (P, n_bins) float64, L1-normalised (zeros where a patch holds no sock pixel)
    fill : (P,) float64, the share of the disc the sock covers
    """
    hist, fill, _ = _patch_stats(crop, centres_px, radius_px=radius_px)
    return hist, fill


def relative_appearance(crop: SockCrop, centres_px: np.ndarray, *, radius_px: float) -> np.ndarray:
    """(P, 2) in [0, 1]: the patch's grey level relative to the sock's (0.5 = the same; 7%
    darker -> ~0.22), and the chi-squared distance of its hue histogram to the sock's (/ 2)."""
    return _patch_stats(crop, centres_px, radius_px=radius_px)[2]


def contour_centres(contour_px: np.ndarray, *, px_per_mm: float,
                    patches: PatchSettings = DEFAULT_PATCHES) -> np.ndarray:
    """Patch centres every ``contour_step_mm`` along a closed contour: (P, 2) float64."""
    c = np.asarray(contour_px, dtype=np.float64)
    perimeter = float(np.sum(np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)))
    n = max(8, int(round(perimeter / (patches.contour_step_mm * px_per_mm))))
    return resample_closed(c, n_points=n)


def interior_centres(mask: np.ndarray, *, px_per_mm: float,
                     patches: PatchSettings = DEFAULT_PATCHES,
                     origin_px: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Patch centres on a square grid inside the mask (at least half a radius from the edge).

    ``mask`` may be a crop whose pixel (0, 0) is image pixel ``origin_px`` (a :class:`SockCrop`'s
    ``mask`` and ``origin_px``: the same centres as on the full mask, at a crop's cost; a crop
    cut at least one pixel beyond the sock, or at the image border, keeps every distance to the
    background); the centres are in image pixels."""
    step = patches.interior_step_mm * px_per_mm
    ox, oy = int(origin_px[0]), int(origin_px[1])
    ys, xs = np.nonzero(mask)
    gx = np.arange(xs.min() + ox + step / 2, xs.max() + ox, step)
    gy = np.arange(ys.min() + oy + step / 2, ys.max() + oy, step)
    px, py = np.meshgrid(gx, gy)
    pts = np.stack([px.ravel(), py.ravel()], axis=1)
    dist = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 3)
    ix = np.round(pts[:, 0]).astype(int) - ox
    iy = np.round(pts[:, 1]).astype(int) - oy
    keep = dist[iy, ix] >= 0.5 * patches.interior_radius_mm * px_per_mm
    return pts[keep]


def box_fill(mask: np.ndarray, centres_px: np.ndarray, *, radius_px: float,
             origin_px: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Share of the sock in the square of a disc's area about each centre (P,), via an integral
    image (pixels beyond the crop count as background)."""
    return box_fills(mask, centres_px, radii_px=(radius_px,), origin_px=origin_px)[:, 0]


def box_fills(mask: np.ndarray, centres_px: np.ndarray, *, radii_px,
              origin_px: tuple[int, int] = (0, 0)) -> np.ndarray:
    """:func:`box_fill` at several radii from one integral image: (P, len(radii_px))."""
    halves = [max(1, int(round(r * np.sqrt(np.pi) / 2))) for r in radii_px]
    pad = max(halves) + 1
    integral = cv2.integral(np.pad(mask.astype(np.uint8), pad))
    c = np.round(centres_px - np.array(origin_px)).astype(np.intp) + pad
    h, w = integral.shape[0] - 1, integral.shape[1] - 1
    out = np.empty((len(c), len(halves)))
    for i, half in enumerate(halves):
        x0 = np.clip(c[:, 0] - half, 0, w)
        x1 = np.clip(c[:, 0] + half + 1, 0, w)
        y0 = np.clip(c[:, 1] - half, 0, h)
        y1 = np.clip(c[:, 1] + half + 1, 0, h)
        total = integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]
        out[:, i] = total / float((2 * half + 1) ** 2)
    return out


def contour_features(crop: SockCrop, centres_px: np.ndarray, *, px_per_mm: float,
                     patches: PatchSettings = DEFAULT_PATCHES) -> np.ndarray:
    """Contour patch features (P, n_bins + len(shape_radii) + 2): LBP histogram, local fills of the
    sock at several radii (the outline's shape there), relative grey level and colour."""
    radius = patches.contour_radius_mm * px_per_mm
    hist, _, rel = _patch_stats(crop, centres_px, radius_px=radius)
    fills = box_fills(crop.mask, centres_px, radii_px=[f * radius for f in patches.shape_radii],
                      origin_px=crop.origin_px)
    return np.hstack([hist, fills, rel])


def interior_features(crop: SockCrop, centres_px: np.ndarray, *, px_per_mm: float,
                      patches: PatchSettings = DEFAULT_PATCHES) -> np.ndarray:
    """Interior patch features (P, n_bins + 2): LBP histogram, relative grey level and colour."""
    radius = patches.interior_radius_mm * px_per_mm
    hist, _, rel = _patch_stats(crop, centres_px, radius_px=radius)
    return np.hstack([hist, rel])


# ---------------------------------------------------------------------------------------------
# response grids


def response_grids_at(centres_px: np.ndarray, values: dict[str, np.ndarray], *,
                      bbox_px: tuple[int, int, int, int], cell_px: float, falloff_px: float,
                      pad_px: float) -> dict[str, Grid]:
    """Put patch responses on a regular grid: each cell takes its nearest centre's response,
    fading with a Gaussian of the distance to it (so points far from every patch read ~0).

    The nearest centre comes from a distance transform with labels of the centres' cells (a
    cell on a tie or near one may take a neighbouring centre, whose patch overlaps); the fade
    uses the exact distance to the centre taken.

    Parameters
    ----------
    centres_px : (P, 2) patch centres; values : name -> (P,) responses at those centres
    bbox_px : (x0, y0, x1, y1) the area to cover, padded by ``pad_px``
    """
    centres_px = np.asarray(centres_px, dtype=np.float64)
    if centres_px.ndim != 2 or centres_px.shape[1] != 2 or len(centres_px) == 0:
        raise ValueError(f"centres_px needs shape (P>=1, 2), got {centres_px.shape}")
    x0, y0, x1, y1 = bbox_px
    gx = np.arange(x0 - pad_px, x1 + pad_px + cell_px, cell_px)
    gy = np.arange(y0 - pad_px, y1 + pad_px + cell_px, cell_px)
    cx = np.clip(np.round((centres_px[:, 0] - gx[0]) / cell_px).astype(np.intp), 0, len(gx) - 1)
    cy = np.clip(np.round((centres_px[:, 1] - gy[0]) / cell_px).astype(np.intp), 0, len(gy) - 1)
    seeds = np.full((len(gy), len(gx)), 255, np.uint8)
    seeds[cy, cx] = 0
    _, labels = cv2.distanceTransformWithLabels(seeds, cv2.DIST_L2, cv2.DIST_MASK_5,
                                                labelType=cv2.DIST_LABEL_PIXEL)
    # label of each seed cell -> a centre in it (centres sharing a cell: the last one)
    centre_of = np.zeros(int(labels.max()) + 1, np.intp)
    centre_of[labels[cy, cx]] = np.arange(len(centres_px))
    i = centre_of[labels]
    dx = gx[None, :] - centres_px[i, 0]
    dy = gy[:, None] - centres_px[i, 1]
    fade = np.exp(-0.5 * (dx * dx + dy * dy) / falloff_px ** 2)
    return {name: Grid(np.asarray(v, dtype=np.float64)[i] * fade, (float(gx[0]), float(gy[0])),
                       float(cell_px)) for name, v in values.items()}


class LandmarkDetectors:
    """The landmark detectors of every configuration.

    Parameters
    ----------
    svms : "<configuration>.<detector>" -> SvmModel (chi2 kernel, Platt probabilities)
    patches : PatchSettings the detectors were trained with
    meta : free metadata (training set, accuracies), saved in the JSON
    heel_side : optional linear SvmModel on :func:`heel_side_features` (True = heel up), the
        heel up / down decision of a fitted heel model
    """

    def __init__(self, svms: dict[str, SvmModel], *, patches: PatchSettings = DEFAULT_PATCHES,
                 meta: dict | None = None, heel_side: SvmModel | None = None):
        for name, svm in svms.items():
            if svm.kernel != "chi2":
                raise ValueError(f"detector {name} must use the chi2 kernel, got {svm.kernel!r}")
        if heel_side is not None and heel_side.n_features != len(HEEL_SIDE_FEATURES):
            raise ValueError(f"heel_side needs {len(HEEL_SIDE_FEATURES)} features, "
                             f"got {heel_side.n_features}")
        self.svms = dict(svms)
        self.patches = patches
        self.meta = dict(meta or {})
        self.heel_side = heel_side
        #: names -> the support vectors of those detectors, prepared once for fast distances
        self._references: dict[tuple[str, ...], ReferenceHistograms] = {}

    def feature_params(self) -> dict:
        """The feature settings a stored model must have been trained with."""
        return {"format": FORMAT_VERSION, "lbp_method": LBP_METHOD, "patches": self.patches.to_json(),
                "heel_side_features": list(HEEL_SIDE_FEATURES)}

    def heel_up_probability(self, crop: SockCrop, opening_px, toe_px, *,
                            px_per_mm: float) -> float | None:
        """Probability that a flat tube with these opening / toe landmarks lies heel up (None
        without a trained heel up / down classifier)."""
        if self.heel_side is None:
            return None
        f = heel_side_features(crop, opening_px, toe_px, px_per_mm=px_per_mm, patches=self.patches)
        return float(self.heel_side.predict_proba(f[None, :])[0])

    # --- storage (daemon.perception.modelio: arrays in .npz, no pickle; checked on load) --------

    def save(self, models_dir: str | Path) -> tuple[Path, Path]:
        """Write ``landmarks.npz`` and ``landmarks.json`` into ``models_dir``."""
        arrays, svm_params = {}, {}
        for name, svm in self.svms.items():
            a, prm = svm_arrays(svm, prefix=f"{name}.")
            arrays.update(a)
            svm_params[name] = prm
        params = {"features": self.feature_params(), "detectors": svm_params}
        if self.heel_side is not None:
            a, params["heel_side"] = svm_arrays(self.heel_side, prefix=f"{HEEL_SIDE_STEM}.")
            arrays.update(a)
        return save_model(Path(models_dir) / MODEL_STEM, kind=MODEL_KIND,
                          arrays=arrays, params=params, info=self.meta)

    @classmethod
    def load(cls, models_dir: str | Path | None = None) -> "LandmarkDetectors":
        """Read the detectors from ``models_dir`` (None: the shipped ``daemon/models``).

        Raises FileNotFoundError (saying how to make them) when the files are missing and
        ``modelio.ModelFormatError`` when they are damaged, of another kind, or were trained with
        other feature settings than this build computes.
        """
        if models_dir is None:
            models_dir = Path(__file__).resolve().parents[2] / "models"
        expected = cls({}).feature_params()
        arrays, meta = load_model(Path(models_dir) / MODEL_STEM, kind=MODEL_KIND,
                                  expect_params={"features": expected})
        svms = {name: svm_from_arrays(arrays, prm, prefix=f"{name}.")
                for name, prm in meta["params"]["detectors"].items()}
        heel_side = None
        if "heel_side" in meta["params"]:
            heel_side = svm_from_arrays(arrays, meta["params"]["heel_side"],
                                        prefix=f"{HEEL_SIDE_STEM}.")
        return cls(svms, patches=DEFAULT_PATCHES, meta=meta.get("info", {}), heel_side=heel_side)

    # --- responses ----------------------------------------------------------------------------

    def crop(self, rgb: np.ndarray, region: SockRegion, *, px_per_mm: float) -> SockCrop:
        """LBP codes of the sock's padded box, shared by every detector of one fit."""
        return patch_crop(rgb, region.mask, px_per_mm=px_per_mm, patches=self.patches,
                          within_px=region.bbox_px)

    def _probabilities(self, names: list[str], features: np.ndarray) -> list[np.ndarray]:
        """Platt probabilities of several chi2 detectors on the same features, with one
        chi-squared distance pass over all their support vectors (``ReferenceHistograms`` in
        float32, prepared once per set of detectors: decision values within ~1e-5 of
        ``SvmModel.predict_proba``'s float64 ones, about twice as fast)."""
        key = tuple(names)
        svms = [self.svms[n] for n in names]
        reference = self._references.get(key)
        if reference is None:
            reference = self._references[key] = ReferenceHistograms(
                np.vstack([m.support_vectors for m in svms]))
        dist = reference.chi2_distances(features)
        out, start = [], 0
        for m in svms:
            stop = start + len(m.dual_coef)
            kernel = np.exp(-np.float32(m.gamma) * dist[:, start:stop])
            decision = kernel @ m.dual_coef.astype(np.float32) + m.intercept
            out.append(m.probability(decision.astype(np.float64)))
            start = stop
        return out

    def patch_responses(self, crop: SockCrop, region: SockRegion, *, px_per_mm: float,
                        configurations: tuple[str, ...]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Responses of the detectors of ``configurations`` at their patch centres.

        Returns
        -------
        "<configuration>.<detector>" -> (centres (P, 2) float64, probabilities (P,) float64)
        """
        p = self.patches
        out = {}
        need_contour = [c for c in configurations if c in CONTOUR_DETECTORS]
        if need_contour:
            centres = contour_centres(region.contour_px, px_per_mm=px_per_mm, patches=p)
            feats = contour_features(crop, centres, px_per_mm=px_per_mm, patches=p)
            names = [f"{c}.{d}" for c in need_contour for d in CONTOUR_DETECTORS[c]]
            for name, prob in zip(names, self._probabilities(names, feats)):
                out[name] = (centres, prob)
        need_interior = [c for c in configurations if c == "bunched"]
        if need_interior:
            centres = interior_centres(crop.mask, px_per_mm=px_per_mm, patches=p,
                                       origin_px=crop.origin_px)
            if len(centres) == 0:
                return out
            feats = interior_features(crop, centres, px_per_mm=px_per_mm, patches=p)
            names = [f"bunched.{d}" for d in INTERIOR_DETECTORS["bunched"]]
            for name, prob in zip(names, self._probabilities(names, feats)):
                out[name] = (centres, prob)
        return out

    def response_grids(self, crop: SockCrop, region: SockRegion, *, px_per_mm: float,
                       configurations: tuple[str, ...], responses: dict | None = None
                       ) -> dict[str, Grid]:
        """The patch responses on grids (for bilinear reads during the fit); ``responses``: the
        output of :meth:`patch_responses` when already computed."""
        p = self.patches
        lo = np.floor(np.asarray(region.contour_px).min(axis=0)).astype(int)
        hi = np.ceil(np.asarray(region.contour_px).max(axis=0)).astype(int)
        bbox = (int(lo[0]), int(lo[1]), int(hi[0]) + 1, int(hi[1]) + 1)
        by_centres: dict[int, tuple[np.ndarray, dict[str, np.ndarray], bool]] = {}
        if responses is None:
            responses = self.patch_responses(crop, region, px_per_mm=px_per_mm,
                                             configurations=configurations)
        for name, (centres, values) in responses.items():
            entry = by_centres.setdefault(id(centres), (centres, {}, name.startswith("bunched.")))
            entry[1][name] = values
        grids = {}
        for centres, values, interior in by_centres.values():
            falloff = (p.interior_step_mm if interior else p.falloff_mm) * px_per_mm
            grids.update(response_grids_at(centres, values, bbox_px=bbox,
                                           cell_px=p.grid_cell_mm * px_per_mm, falloff_px=falloff,
                                           pad_px=2 * falloff))
        return grids

    def interior_probability(self, crop: SockCrop, points_px: np.ndarray, *, px_per_mm: float,
                             detector: str) -> np.ndarray:
        """Probability of an interior detector (e.g. "heel.heel_visible") at given points (L,)."""
        p = self.patches
        feats = interior_features(crop, np.asarray(points_px, dtype=np.float64),
                                  px_per_mm=px_per_mm, patches=p)
        return self.svms[detector].predict_proba(feats)


# ---------------------------------------------------------------------------------------------
# heel up or heel down: which face of a flat tube shows


#: positions along opening -> toe (fractions) of the heel up / down profile, and its parts: the
#: leg just past the cuff, the middle where the heel pocket lies (its centre sits at 0.35-0.55
#: of the length on world socks), the foot, and the toe
HEEL_PROFILE_T = np.linspace(0.08, 0.94, 16)
HEEL_PARTS_T = {"leg": (0.1, 0.22), "middle": (0.26, 0.66), "foot": (0.6, 0.86),
                "toe": (0.86, 0.95)}
#: patches across the tube at each position, as fractions of the opening -> toe distance
HEEL_ACROSS = (-0.05, 0.0, 0.05)
HEEL_SIDE_FEATURES = ("middle_to_toe", "middle_toe_minus_leg", "middle_darker", "middle_colour",
                      "middle_to_leg", "foot_to_leg", "toe_darker", "toe_to_leg")


def heel_side_features(crop: SockCrop, opening_px, toe_px, *, px_per_mm: float,
                       patches: PatchSettings = DEFAULT_PATCHES) -> np.ndarray:
    """Appearance cues that say whether a flat tube lies heel up, from its opening and toe.

    Heel up shows the heel pocket's cup in the middle of the tube: reinforced yarn like the toe's
    (denser stitches, darker, maybe the toe's colour) and, on an inside-out sock, the terry of the
    whole sole. Heel down shows the plain instep there. Interior patches on a 16 x 3 grid along the
    line opening -> toe (averaged across) are compared with the leg (past the cuff) and the toe;
    the middle's cues are the mean of its 3 most heel-like positions (robust to where exactly the
    heel lies and to a few millimetres of error in the landmarks).

    Parameters
    ----------
    crop : the sock's :class:`SockCrop`; opening_px, toe_px : (2,) the opening and toe landmarks
    px_per_mm : image scale

    Returns
    -------
    (len(HEEL_SIDE_FEATURES),) float64: middle -> toe texture distance (chi-squared of LBP
    histograms), middle (toe - leg) distance, how much darker and how much more off-colour the
    middle is than the leg, middle -> leg and foot -> leg texture distances, how much darker the
    toe is than the leg, toe -> leg texture distance
    """
    o = np.asarray(opening_px, dtype=np.float64).reshape(-1)
    t = np.asarray(toe_px, dtype=np.float64).reshape(-1)
    if o.shape != (2,) or t.shape != (2,) or not (np.all(np.isfinite(o)) and np.all(np.isfinite(t))):
        raise ValueError(f"opening_px and toe_px must be finite (x, y) points, got {o} and {t}")
    axis = t - o
    if np.linalg.norm(axis) < 1.0:
        raise ValueError("opening_px and toe_px must be at least a pixel apart")
    normal = np.array([-axis[1], axis[0]])
    ts = HEEL_PROFILE_T
    across = np.array(HEEL_ACROSS)
    pts = (o[None, None, :] + ts[:, None, None] * axis[None, None, :]
           + across[None, :, None] * normal[None, None, :]).reshape(-1, 2)
    hist, fill, grey, chi = _patch_means(crop, pts, radius_px=patches.interior_radius_mm * px_per_mm)
    w = (fill > 0.2).reshape(len(ts), len(across)).astype(np.float64)   # patches on the sock
    wsum = np.maximum(w.sum(axis=1), 1e-9)
    hist = (hist.reshape(len(ts), len(across), -1) * w[..., None]).sum(axis=1) / wsum[:, None]
    grey = (grey.reshape(len(ts), -1) * w).sum(axis=1) / wsum
    chi = (chi.reshape(len(ts), -1) * w).sum(axis=1) / wsum
    hist = hist + 1e-12                          # chi-squared needs no all-zero row issue

    def part(name):
        lo, hi = HEEL_PARTS_T[name]
        return (ts >= lo) & (ts <= hi)

    leg, mid, foot, toe = (part(n) for n in ("leg", "middle", "foot", "toe"))
    h_leg = hist[leg].mean(axis=0, keepdims=True)
    h_toe = hist[toe].mean(axis=0, keepdims=True)
    to_toe = chi2_distances(hist, h_toe)[:, 0]
    to_leg = chi2_distances(hist, h_leg)[:, 0]

    def lowest3(v):
        return float(np.sort(v)[:3].mean())

    g_leg = float(grey[leg].mean())
    return np.array([lowest3(to_toe[mid]), lowest3(to_toe[mid] - to_leg[mid]),
                     g_leg - lowest3(grey[mid]), -lowest3(-(chi[mid] - chi[leg].mean())),
                     -lowest3(-to_leg[mid]), float(to_leg[foot].mean()),
                     g_leg - float(grey[toe].mean()), float(chi2_distances(h_toe, h_leg)[0, 0])])
