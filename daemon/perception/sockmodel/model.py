"""The global sock model: landmarks (opening, heel, toe) of one sock from its contour and texture.

``SockModelFitter.load(models_dir=None).fit(rgb, region, *, px_per_mm, mode=None) -> SockFit``.

The paper's pipeline (Wang et al. 2011, Sec. IV-C): landmark patch detectors respond along the
contour (sideways: opening / heel / toe / generic; heel up/down: opening / toe / generic) or on the
interior (bunched: inside-out vs rightside-out, and the opening seam); their responses are put on
a grid once per sock and read by bilinear interpolation. A parametrized model per configuration
(``sockmodel_geometry``) is fitted to contour and responses by coordinate descent in phases from the
paper's initialisations (``sockmodel_fit``): side 4 (toe at either end x heel on either side),
heel up/down 2, bunched 2 (here 10: the opening at five places from either end, as world socks
are rolled by their own share). Model unknown fits the side and heel up/down models together and
keeps the lower cost; a heel up/down fit is told heel up from heel down by a small classifier on
the appearance along its axis (``sockmodel_detect.heel_side_features``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from daemon.perception.checks import check_mask, check_positive, check_rgb
from daemon.perception.segment.core import region_from_mask
from daemon.perception.sockmodel import fit as sf
from daemon.perception.sockmodel import geometry as geo
from daemon.perception.types import MODES, Landmark, SockFit, SockRegion

#: the world's and the daemon's landmarks sit this far inside the outline (grasp on cloth)
LANDMARK_INSET_MM = 6.0
FIT_MODES = (None, *MODES)
#: the detector configurations a model-unknown fit observes (side and heel up / down models)
UNKNOWN_MODE_CONFIGURATIONS = ("sideways", "heel")


@dataclass(frozen=True)
class FitSettings:
    """Knobs of the fit (all lengths in mm).

    Attributes
    ----------
    weights : the cost weights (beta, alpha, shape scale)
    n_contour_points : contour points for the contour -> model distance
    min_area_mm2 / max_area_mm2 : a region outside these is refused (speck / merged socks)
    max_shape_residual_mm : a best fit whose mean contour distance exceeds this is refused
    max_sweeps_per_phase : coordinate-descent sweeps per phase at most (one number or per phase)
    move_stretch : each sweep also tries its two proposals stretched by these factors
        (``sockmodel.fit.coordinate_descent``): on a long slope one sweep goes several steps,
        so fewer sweeps (``max_sweeps_per_phase``) reach the same fit, and each sweep's fixed
        numpy overhead is most of a fit's time (both chosen on the landmark benchmark's tuning
        pairs)
    prune_margin : after each phase, starts costlier than the best by this much stop (None: never)
    early_prune : ``(n, margin)``: side / heel starts costlier than the best by ``margin`` after
        the first ``n`` sweeps stop there (None: never). (2, 1.0): on 180 images of the
        development socks the start finally chosen (model unknown, and the true model's) was
        never more than 0.27 behind the best after 2 sweeps, while a margin of 1.0 stops 3.3 of
        the 6 starts there (a side model with its heel on the wrong side, ...): 901 -> 748
        cost evaluations per fit, the same landmarks (36 fits of 6 development socks)
    border_margin_px : a mask within this many pixels of the image border is refused (cut off)
    distance_cell_mm : cell of the distance-to-contour grid (at least one pixel)
    min_improvement : a trial move must lower the cost by more than this to count (1e-3: about
        4e-3 mm of mean contour distance). Coarser steps stall on slow but real gains: on a
        side-view sock with a short leg and a wide heel pocket the two ends' fits cost nearly
        the same, and the right way round, stopped early, loses to the end-for-end flip
    bunched_opening_fractions : where the bunched starts put the opening (fractions of the
        length from end A; world socks are rolled by 0.2-0.8 of their length: the paper's
        one start per end at the middle found 72 of 100 bunched openings, five per end 85)
    bunched_max_sweeps_per_phase / bunched_min_improvement : the same for the bunched model, whose
        flatter, appearance-led cost needs the finer descent
    max_work_px_per_mm : a sock seen at a finer scale is fitted on a copy of its box resampled
        to this scale, and the results are mapped back (None: always at the image's scale).
        3.0 is the scale of the data set the detectors learn from (their LBP codes read
        neighbouring pixels, so texture seen much finer reads as another texture), and the
        fit's cost does not improve with more pixels while its patch statistics grow with them
        (a phone close-up at 10 px/mm holds ~11x the pixels)
    check_ends : report a heel up / down fit only with its ends the right way round when one
        such start exists: the opening's corners (cut square) fuller of sock than the toe's
        (rounded; ``sockmodel_fit.tube_end_corner_fills``). The mean contour distance barely
        tells the ends of a long, deformed straight tube apart: the toe misses of heel up / down
        fits on the development socks were end-for-end flips a hair cheaper than the right way
        round, and the corner fills tell those apart by a wide margin. Side
        fits are left alone: their bend and heel corner already fix the ends (118 of 118 there)
        and the fills misread one whose toe tip was fitted past the sock's
    """

    weights: sf.CostWeights = sf.CostWeights()
    bounds: geo.ModelBounds = geo.DEFAULT_BOUNDS
    n_contour_points: int = 48
    min_area_mm2: float = 1500.0
    max_area_mm2: float = 60000.0
    max_shape_residual_mm: float = 6.0
    border_margin_px: int = 1
    landmark_inset_mm: float = LANDMARK_INSET_MM
    max_sweeps_per_phase: int | tuple[int, ...] = (8, 8, 4)
    move_stretch: tuple[float, ...] = (1.0, 2.0)
    prune_margin: float | None = 0.2
    early_prune: tuple[int, float] | None = (2, 1.0)
    distance_cell_mm: float = 0.5
    min_improvement: float = 1e-3
    bunched_opening_fractions: tuple[float, ...] = (0.2, 0.35, 0.5, 0.65, 0.8)
    bunched_max_sweeps_per_phase: int | tuple[int, ...] = 12
    bunched_min_improvement: float = 1e-12
    check_ends: bool = True
    max_work_px_per_mm: float | None = 3.0


@dataclass(frozen=True)
class ModelFit:
    """Best fit of one model family: its kind per start, parameters, costs and landmarks (px)."""

    model: str                      # "side", "heel" or "bunched"
    params: np.ndarray              # (P,)
    kind: float                     # heel sign (side +-1, heel 0) or 0 for bunched
    cost: float
    shape_mm: float
    appearance: float
    polygon_px: np.ndarray          # (M, 2)
    landmarks_px: dict[str, np.ndarray]
    history: list[np.ndarray]       # per sweep, the cost of every start
    n_evaluations: int


class CannotFit(Exception):
    """The sock cannot be fitted (tiny, cut by the border, several socks merged...)."""


def _check_region(rgb: np.ndarray, region: SockRegion, px_per_mm: float,
                  settings: FitSettings) -> np.ndarray:
    """Validate the inputs; raise CannotFit for degenerate socks. Returns the contour (N, 2)."""
    mask = check_mask(region.mask, rgb.shape[:2], name="region.mask")
    contour = np.asarray(region.contour_px, dtype=np.float64)
    if contour.ndim != 2 or contour.shape[1] != 2:
        raise ValueError(f"region.contour_px needs shape (N, 2), got {contour.shape}")
    x0, y0, x1, y1 = region.bbox_px            # holds every pixel of the mask
    area_mm2 = float(np.count_nonzero(mask[max(0, y0):y1, max(0, x0):x1])) / px_per_mm ** 2
    if area_mm2 < settings.min_area_mm2:
        raise CannotFit(f"region too small to be a sock: {area_mm2:.0f} mm^2 "
                        f"(need at least {settings.min_area_mm2:.0f})")
    if area_mm2 > settings.max_area_mm2:
        raise CannotFit(f"region too large for one sock: {area_mm2:.0f} mm^2 (at most "
                        f"{settings.max_area_mm2:.0f}; several socks merged?)")
    b = settings.border_margin_px
    if (mask[:b].any() or mask[-b:].any() or mask[:, :b].any() or mask[:, -b:].any()):
        raise CannotFit("sock touches the image border (cut off): its outline is incomplete")
    if len(contour) < 8:
        raise CannotFit(f"contour has {len(contour)} points; need at least 8")
    return contour


def approach_angles(mask: np.ndarray, points_px: np.ndarray, contour_px: np.ndarray) -> np.ndarray:
    """Grasp approach angle at each point, the Berkeley way (radians, ``atan2(-dy, dx)``).

    The mask is smoothed with an 11-pixel Gaussian and differentiated with Scharr kernels; the
    gradient (pointing into the sock) is read at the contour point nearest each landmark, since a
    landmark inset from the edge lies where the smoothed mask is flat.

    Parameters
    ----------
    mask : (H, W) bool; points_px : (L, 2) float64; contour_px : (N, 2) float64

    Returns
    -------
    (L,) float64
    """
    d = np.linalg.norm(contour_px[None, :, :] - points_px[:, None, :], axis=2)
    edge = contour_px[np.argmin(d, axis=1)]
    h, w = mask.shape
    out = np.empty(len(edge))
    # a window of 12 px about each edge point: the blur (5 px) and Scharr (1 px) reach 6 px, so
    # the gradient there equals the one on the whole mask, at a few hundred pixels per point
    for i, (ex, ey) in enumerate(edge):
        x0, x1 = int(max(0, np.floor(ex) - 12)), int(min(w, np.ceil(ex) + 13))
        y0, y1 = int(max(0, np.floor(ey) - 12)), int(min(h, np.ceil(ey) + 13))
        crop = cv2.GaussianBlur(mask[y0:y1, x0:x1].astype(np.float32), (11, 11), 0)
        ix = min(max(int(np.round(ex)) - x0, 0), crop.shape[1] - 1)
        iy = min(max(int(np.round(ey)) - y0, 0), crop.shape[0] - 1)
        dx = cv2.Scharr(crop, cv2.CV_32F, 1, 0)[iy, ix]
        dy = cv2.Scharr(crop, cv2.CV_32F, 0, 1)[iy, ix]
        out[i] = np.arctan2(-dy, dx)
    return out


class SockModelFitter:
    """Fits the global sock models to one segmented sock.

    Parameters
    ----------
    detectors : ``sockmodel_detect.LandmarkDetectors`` or None (shape only: no appearance term,
        used for the contour-only benchmark column and in tests)
    settings : FitSettings
    """

    def __init__(self, detectors=None, *, settings: FitSettings = FitSettings()):
        self.detectors = detectors
        self.settings = settings

    @classmethod
    def load(cls, models_dir: str | Path | None = None, *,
             settings: FitSettings = FitSettings()) -> "SockModelFitter":
        """The fitter with the landmark detectors saved in ``models_dir`` (None: the shipped ones)."""
        from daemon.perception.sockmodel.detect import LandmarkDetectors

        return cls(LandmarkDetectors.load(models_dir), settings=settings)

    # -----------------------------------------------------------------------------------------

    def observe(self, rgb: np.ndarray, region: SockRegion, *, px_per_mm: float,
                configurations: tuple[str, ...]) -> sf.SockObservation:
        """Contour, distance grid and (with detectors) the response grids of one sock."""
        contour = np.asarray(region.contour_px, dtype=np.float64)
        margin = 0.15 * float(np.ptp(contour, axis=0).max())
        obs = sf.SockObservation(
            sf.resample_closed(contour, n_points=self.settings.n_contour_points),
            sf.contour_distance_grid(contour, margin_px=margin,
                                     cell_px=max(1.0, self.settings.distance_cell_mm * px_per_mm)),
            px_per_mm)
        if self.detectors is not None:
            obs.crop = self.detectors.crop(rgb, region, px_per_mm=px_per_mm)
            obs.patches = self.detectors.patch_responses(obs.crop, region, px_per_mm=px_per_mm,
                                                         configurations=configurations)
            obs.responses.update(self.detectors.response_grids(
                obs.crop, region, px_per_mm=px_per_mm, configurations=configurations,
                responses=obs.patches))
        return obs

    def _fit_tube(self, obs: sf.SockObservation, frame: sf.PrincipalFrame,
                  heel_signs: tuple[float, ...], weights: sf.CostWeights) -> list[ModelFit]:
        st = self.settings
        inset = st.landmark_inset_mm * obs.px_per_mm
        x0, kinds = sf.tube_initialisations(frame, heel_signs=heel_signs, px_per_mm=obs.px_per_mm,
                                            bounds=st.bounds)

        # the starts are checked once here; the descent's moves of them stay finite floats
        x0, kinds = geo.check_tube_batch(x0, kinds)

        def cost_fn(p, k, segments=None):
            return sf.tube_cost(obs, p, k, weights=weights, bounds=st.bounds,
                                segments=segments, checked=True).total

        def exact_fn(p, k):
            c = sf.tube_cost(obs, p, k, weights=weights, bounds=st.bounds, n_nearest=3,
                             checked=True)
            return c.total, c.nearest

        coords = sf.coordinates_for(sf.TUBE_LAYOUT, size_px=frame.length_px, width_px=x0[0, 7],
                                    free_points=(0, 1, 2), free_lengths=(7,), late_lengths=(6,))
        res = sf.coordinate_descent(cost_fn, x0, kinds, coords, sf.TUBE_LAYOUT,
                                    exact_fn=exact_fn,
                                    max_sweeps_per_phase=st.max_sweeps_per_phase,
                                    prune_margin=st.prune_margin, early_prune=st.early_prune,
                                    min_improvement=st.min_improvement,
                                    stretch=st.move_stretch)
        detail = sf.tube_cost(obs, res.params, kinds, weights=weights, bounds=st.bounds)
        polys, _, lms = geo.tube_polygon(res.params, heel_sign=kinds, inset_px=inset)
        out = []
        for i, k in enumerate(kinds):
            out.append(ModelFit("side" if k != 0 else "heel", res.params[i], float(k),
                                float(res.cost[i]), float(detail.shape_mm[i]),
                                float(detail.appearance[i]), polys[i],
                                {n: v[i] for n, v in lms.items()}, res.history, res.n_evaluations))
        return out

    def _fit_bunched(self, obs: sf.SockObservation, frame: sf.PrincipalFrame,
                     weights: sf.CostWeights) -> list[ModelFit]:
        st = self.settings
        inset = st.landmark_inset_mm * obs.px_per_mm
        x0 = sf.bunched_initialisations(frame, px_per_mm=obs.px_per_mm, bounds=st.bounds,
                                        opening_fractions=st.bunched_opening_fractions)
        kinds = np.zeros(len(x0))

        def cost_fn(p, k, segments=None):
            return sf.bunched_cost(obs, p, k, weights=weights, bounds=st.bounds,
                                   segments=segments).total

        def exact_fn(p, k):
            c = sf.bunched_cost(obs, p, k, weights=weights, bounds=st.bounds, n_nearest=3)
            return c.total, c.nearest

        coords = sf.coordinates_for(sf.BUNCHED_LAYOUT, size_px=frame.length_px,
                                    width_px=2 * x0[0, 6], free_points=(0, 1),
                                    free_lengths=(6, 7, 8), late_lengths=(4, 5))
        res = sf.coordinate_descent(cost_fn, x0, kinds, coords, sf.BUNCHED_LAYOUT,
                                    exact_fn=exact_fn,
                                    max_sweeps_per_phase=st.bunched_max_sweeps_per_phase,
                                    prune_margin=st.prune_margin,
                                    min_improvement=st.bunched_min_improvement,
                                    stretch=st.move_stretch)
        detail = sf.bunched_cost(obs, res.params, kinds, weights=weights, bounds=st.bounds)
        polys, _, lms = geo.bunched_polygon(res.params, inset_px=inset)
        return [ModelFit("bunched", res.params[i], 0.0, float(res.cost[i]),
                         float(detail.shape_mm[i]), float(detail.appearance[i]), polys[i],
                         {n: v[i] for n, v in lms.items()}, res.history, res.n_evaluations)
                for i in range(len(x0))]

    def fit_models(self, rgb: np.ndarray, region: SockRegion, *, px_per_mm: float,
                   mode: str | None = None,
                   weights: sf.CostWeights | None = None) -> tuple[list[ModelFit], sf.SockObservation]:
        """Every start's fit of the models ``mode`` asks for (raises CannotFit when degenerate)."""
        rgb = check_rgb(rgb)
        px_per_mm = check_positive(px_per_mm, "px_per_mm")
        if mode not in FIT_MODES:
            raise ValueError(f"mode must be one of {FIT_MODES}, got {mode!r}")
        contour = _check_region(rgb, region, px_per_mm, self.settings)
        weights = self.settings.weights if weights is None else weights
        limit = self.settings.max_work_px_per_mm
        if limit is not None and px_per_mm > limit:
            scale = limit / px_per_mm
            work_rgb, work_region, offset = resampled_box(rgb, region, scale=scale)
            fits, obs = self._fit_models_at(work_rgb, work_region, px_per_mm=px_per_mm * scale,
                                            mode=mode, weights=weights,
                                            contour=np.asarray(work_region.contour_px,
                                                               dtype=np.float64))
            return ([_fit_in_image(f, scale, offset) for f in fits],
                    _observation_in_image(obs, scale, offset))
        return self._fit_models_at(rgb, region, px_per_mm=px_per_mm, mode=mode,
                                   weights=weights, contour=contour)

    def _fit_models_at(self, rgb, region, *, px_per_mm, mode, weights, contour):
        frame = sf.principal_frame(contour)
        if mode == "bunched":
            obs = self.observe(rgb, region, px_per_mm=px_per_mm, configurations=("bunched",))
            return self._fit_bunched(obs, frame, weights), obs
        if mode == "sideways":
            signs, configs = (1.0, -1.0), ("sideways",)
        elif mode in ("heel_up", "heel_down"):
            signs, configs = (0.0,), ("heel",)
        else:
            signs, configs = (1.0, -1.0, 0.0), UNKNOWN_MODE_CONFIGURATIONS
        obs = self.observe(rgb, region, px_per_mm=px_per_mm, configurations=configs)
        return self._fit_tube(obs, frame, signs, weights), obs

    def fit(self, rgb: np.ndarray, region: SockRegion, *, px_per_mm: float,
            mode: str | None = None, weights: sf.CostWeights | None = None) -> SockFit:
        """Fit the sock model; ``SockFit(ok=False, reason=...)`` when the sock cannot be fitted.

        Parameters
        ----------
        rgb : (H, W, 3) uint8
        region : SockRegion of this sock
        px_per_mm : image scale
        mode : None (unknown among sideways / heel_up / heel_down), or the known mode
        weights : override the cost weights (benchmarks: ``beta=1`` is contour only)
        """
        try:
            fits, obs = self.fit_models(rgb, region, px_per_mm=px_per_mm, mode=mode,
                                        weights=weights)
        except CannotFit as exc:
            return SockFit(ok=False, mode=None, reason=str(exc))
        return self.to_sock_fit(fits, obs, rgb, region, mode=mode)

    def to_sock_fit(self, fits: list[ModelFit], obs: sf.SockObservation, rgb: np.ndarray,
                    region: SockRegion, *, mode: str | None) -> SockFit:
        """Pick the best start and turn it into a :class:`SockFit` with angles and confidences."""
        best = self.choose_fit(fits, region)
        if best is None:
            return SockFit(ok=False, mode=None, reason="no legal configuration of the sock model")
        if best.shape_mm > self.settings.max_shape_residual_mm:
            return SockFit(ok=False, mode=None, cost=best.cost, reason=(
                f"contour does not fit the {best.model} model (mean distance {best.shape_mm:.1f} mm"
                f" > {self.settings.max_shape_residual_mm} mm): several socks merged or not a sock?"))
        if best.model == "side":
            out_mode, names = "sideways", ("opening", "heel", "toe")
        elif best.model == "heel":
            out_mode = mode if mode in ("heel_up", "heel_down") else self.heel_up_or_down(obs, best)
            names = ("opening", "toe")
        else:
            out_mode, names = "bunched", ("opening",)
        pts = np.array([best.landmarks_px[n] for n in names])
        thetas = approach_angles(region.mask, pts, obs.contour_px)
        conf = self._confidences(obs, best, names)
        landmarks = {n: Landmark((float(p[0]), float(p[1])), float(t), float(c))
                     for n, p, t, c in zip(names, pts, thetas, conf)}
        return SockFit(ok=True, mode=out_mode, landmarks=landmarks, polygon_px=best.polygon_px,
                       cost=best.cost)

    def choose_fit(self, fits: list[ModelFit], region: SockRegion, *,
                   model: str | None = None) -> ModelFit | None:
        """The fit to report among every start's ``fits`` (from :meth:`fit_models`), or None
        when none is legal.

        In each model family the least cost wins; with ``settings.check_ends`` a heel up / down
        start whose ends the mask contradicts (the opening's corners emptier than the toe's)
        wins only when every legal heel start does. The family of least cost then
        wins; ``model`` ("side", "heel" or "bunched") picks one family (the model known).
        """
        if model is not None and model not in ("side", "heel", "bunched"):
            raise ValueError(f"model must be 'side', 'heel', 'bunched' or None, got {model!r}")
        chosen = []
        for family in ("side", "heel", "bunched"):
            if model is not None and family != model:
                continue
            legal = [f for f in fits if f.model == family and np.isfinite(f.cost)]
            if not legal:
                continue
            if self.settings.check_ends and family == "heel":
                fills = sf.tube_end_corner_fills(region.mask, np.array([f.params for f in legal]))
                agree = [f for f, (at_opening, at_toe) in zip(legal, fills) if at_opening > at_toe]
                legal = agree or legal
            chosen.append(min(legal, key=lambda f: f.cost))
        return min(chosen, key=lambda f: f.cost) if chosen else None

    def heel_up_or_down(self, obs: sf.SockObservation, fit: ModelFit) -> str:
        """heel_up or heel_down: the heel up / down classifier on the fitted opening and toe
        (``LandmarkDetectors.heel_up_probability``); detectors without one fall back to the
        interior heel detector around the joint."""
        if self.detectors is None:
            return "heel_down"
        crop_ppm = obs.px_per_mm * obs.crop_scale
        p_up = self.detectors.heel_up_probability(obs.crop, obs.to_crop(fit.landmarks_px["opening"]),
                                                  obs.to_crop(fit.landmarks_px["toe"]),
                                                  px_per_mm=crop_ppm)
        if p_up is not None:
            return "heel_up" if p_up >= 0.5 else "heel_down"
        if "heel.heel_visible" not in self.detectors.svms:
            return "heel_down"
        # the heel pocket's cup shows on the upper face somewhere along the middle of the tube
        toe, joint, opening = fit.params[0:2], fit.params[2:4], fit.params[4:6]
        t = np.linspace(0.25, 0.75, 9)[:, None]
        pts = np.where(t < 0.5, opening + (2 * t) * (joint - opening),
                       joint + (2 * t - 1) * (toe - joint))
        p = self.detectors.interior_probability(obs.crop, obs.to_crop(pts), px_per_mm=crop_ppm,
                                                detector="heel.heel_visible")
        p = np.convolve(p, np.ones(3) / 3, mode="valid")
        return "heel_up" if float(p.max()) >= 0.5 else "heel_down"

    def _confidences(self, obs: sf.SockObservation, fit: ModelFit,
                     names: tuple[str, ...]) -> np.ndarray:
        """Detector response at each landmark times how well the outline fits near it."""
        out = []
        _, c2m, _ = sf.shape_cost_mm(obs, fit.polygon_px[None], np.full((1, len(fit.polygon_px)),
                                  1.0 / len(fit.polygon_px)), alpha=0.5)
        for n in names:
            p = fit.landmarks_px[n]
            near = np.linalg.norm(obs.contour_px - p, axis=1) < 25.0 * obs.px_per_mm
            resid = float(c2m[0, near].mean()) if near.any() else float(c2m.mean())
            shape_term = float(np.exp(-resid / 3.0))
            config = {"side": "sideways", "heel": "heel", "bunched": "bunched"}[fit.model]
            grid = obs.responses.get(f"{config}.{n}")
            app = float(grid.sample(p[None])[0]) if grid is not None else 0.5
            out.append(np.clip(shape_term * app, 0.0, 1.0))
        return np.array(out)


def resampled_box(rgb: np.ndarray, region: SockRegion, *,
                  scale: float) -> tuple[np.ndarray, SockRegion, np.ndarray]:
    """The sock's box (padded by a few pixels) resampled by ``scale`` < 1.

    Returns
    -------
    rgb : (h, w, 3) uint8 (area interpolation); region : the sock's SockRegion in it (the mask
    resampled the same way, kept where it covers at least half a pixel); offset : (2,) float64,
    such that image pixel = box pixel / scale + offset
    """
    if not 0.0 < scale < 1.0:
        raise ValueError(f"scale must be in (0, 1), got {scale}")
    x0, y0, x1, y1 = region.bbox_px
    pad = int(np.ceil(4.0 / scale))            # 4 px of background around the small copy
    h, w = region.mask.shape
    x0, y0, x1, y1 = max(0, x0 - pad), max(0, y0 - pad), min(w, x1 + pad), min(h, y1 + pad)
    size = (max(1, int(round((x1 - x0) * scale))), max(1, int(round((y1 - y0) * scale))))
    small = cv2.resize(np.ascontiguousarray(rgb[y0:y1, x0:x1]), size, interpolation=cv2.INTER_AREA)
    cover = cv2.resize(region.mask[y0:y1, x0:x1].view(np.uint8) * np.uint8(255), size,
                       interpolation=cv2.INTER_AREA)
    # pixel centres: box pixel i covers image pixels [i / scale, (i + 1) / scale)
    offset = np.array([x0, y0], dtype=np.float64) + 0.5 / scale - 0.5
    return small, region_from_mask(cover >= 128, touching_others=region.touching_others), offset


def _fit_in_image(fit: ModelFit, scale: float, offset: np.ndarray) -> ModelFit:
    """A fit of a resampled box (:func:`resampled_box`) in image pixels."""
    layout = sf.BUNCHED_LAYOUT if fit.model == "bunched" else sf.TUBE_LAYOUT
    params = fit.params / scale
    for ix, iy in layout.point_pairs:
        params[[ix, iy]] += offset
    return replace(fit, params=params, polygon_px=fit.polygon_px / scale + offset,
                   landmarks_px={n: p / scale + offset for n, p in fit.landmarks_px.items()})


def _grid_in_image(grid: sf.Grid, scale: float, offset: np.ndarray, *,
                   values_px: bool = False) -> sf.Grid:
    values = grid.values / np.float32(scale) if values_px else grid.values
    return sf.Grid(values, tuple(float(v) for v in np.asarray(grid.origin_px) / scale + offset),
                   grid.cell_px / scale, grid.outside)


def _observation_in_image(obs: sf.SockObservation, scale: float,
                          offset: np.ndarray) -> sf.SockObservation:
    """An observation of a resampled box in image pixels (its ``crop`` stays the box's)."""
    return sf.SockObservation(
        obs.contour_px / scale + offset,
        _grid_in_image(obs.distance, scale, offset, values_px=True), obs.px_per_mm / scale,
        responses={n: _grid_in_image(g, scale, offset) for n, g in obs.responses.items()},
        crop=obs.crop,
        patches={n: (c / scale + offset, v) for n, (c, v) in obs.patches.items()},
        crop_scale=scale * obs.crop_scale,
        crop_offset_px=tuple(float(v) for v in offset + np.asarray(obs.crop_offset_px) / scale))


def with_weights(settings: FitSettings, **changes) -> FitSettings:
    """A copy of ``settings`` with some cost weights changed; ``beta=1.0`` alone means contour
    only for every model (the bunched model's beta follows)."""
    if "beta" in changes and "bunched_beta" not in changes and changes["beta"] == 1.0:
        changes["bunched_beta"] = 1.0
    return replace(settings, weights=replace(settings.weights, **changes))

