"""The perception pipeline: one RGB frame in, the wire dicts of its socks out.

A :class:`Perceiver` is built from injected stage callables (:class:`Stages`), so the event loop
can be tested with fake stages and each real perception piece plugs into the same place.
:meth:`Perceiver.from_config` wires the real stages from ``daemon.perception``; a stage whose
module or model file is missing is left out with one clear log line and named in
``Perceiver.degraded`` (reported by the status request), and the rest keeps running.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from daemon.node.geometry import TableProjector
from daemon.perception.types import LANDMARK_NAMES, ScaleEstimate, SockFit, SockRegion

log = logging.getLogger("sockd.pipeline")

#: version string of the perception message (``schema`` field)
PERCEPTION_SCHEMA = "sockd.perception/1"
#: at most this many contour points go on the wire per sock
MAX_CONTOUR_POINTS = 256

# Stage signatures (all keyword ``px_per_mm``):
SegmentFn = Callable[..., list]  # (rgb, *, px_per_mm) -> list[SockRegion]
InsideOutFn = Callable[..., tuple]  # (rgb, region, *, px_per_mm) -> (p_inside_out, decision|None)
BunchedFn = Callable[..., float]  # (rgb, region, *, px_per_mm) -> p_bunched
# (rgb, region, *, px_per_mm, mode) -> SockFit, or (SockFit, {name: grid}) where each grid has
# ``values`` (GH, GW) in [0, 1], ``origin_px`` (x, y) of cell (0, 0) and ``cell_px`` (the patch
# responses, drawn as a heat map in the live view)
FitFn = Callable[..., object]
SignatureFn = Callable[..., np.ndarray]  # (rgb, mask, *, px_per_mm) -> (D,) float64
ScaleFn = Callable[..., ScaleEstimate]  # (rgb, *, fallback_px_per_mm) -> ScaleEstimate


class FrameCancelled(Exception):
    """Raised by :meth:`Perceiver.process` when its ``cancelled()`` callback said stop."""


@dataclass(frozen=True)
class Stages:
    """The pipeline's stages; ``None`` leaves a stage out (its outputs are null on the wire)."""

    segment: SegmentFn
    inside_out: InsideOutFn | None = None
    bunched: BunchedFn | None = None
    fit: FitFn | None = None
    signature: SignatureFn | None = None
    #: the scale of a frame whose camera has no calibration (None: the configured fallback)
    scale: ScaleFn | None = None


@dataclass(frozen=True)
class CameraContext:
    """What the pipeline needs to know about the camera a frame came from.

    ``projector`` is None until that camera's CameraInfo has arrived; then ``table_m`` fields are
    null and ``px_per_mm`` is the configured fallback, which the pipeline's ``scale`` stage
    replaces by an estimate from the frame itself where it finds socks.
    """

    name: str
    px_per_mm: float
    projector: TableProjector | None = None


@dataclass
class SockAnalysis:
    """Everything computed for one sock (the wire dict is built from it; the viewer draws it)."""

    id: str
    region: SockRegion
    bunched_p: float | None = None
    inside_out_p: float | None = None
    inside_out: bool | None = None
    fit: SockFit | None = None
    signature: np.ndarray | None = None
    #: detector response grids of the fit, name -> grid (see ``FitFn``); empty when unavailable
    responses: dict = field(default_factory=dict)


@dataclass
class FrameResult:
    """Result of one frame: ``socks`` are the wire dicts, in the order of ``analyses``."""

    socks: list[dict]
    timings_ms: dict[str, float]
    analyses: list[SockAnalysis] = field(default_factory=list)
    #: CPU time per stage (ms of the thread that ran it, summed over socks; ``total`` is the
    #: sum over the stages): with ``timings_ms`` it shows waiting for a core or the GIL
    cpu_ms: dict[str, float] = field(default_factory=dict)
    px_per_mm: float = float("nan")
    #: where ``px_per_mm`` came from, with its uncertainty
    scale: ScaleEstimate | None = None
    #: the frame, kept while signatures are computed on demand (``Perceiver.lazy_signatures``)
    rgb: np.ndarray | None = None
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)


def _finite_or_none(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _table_point(projector: TableProjector | None, point_px) -> list[float] | None:
    if projector is None:
        return None
    p = projector.pixel_to_table(np.asarray(point_px, dtype=np.float64).reshape(1, 2))[0]
    return [float(v) for v in p] if np.all(np.isfinite(p)) else None


def _table_yaw(projector: TableProjector | None, point_px, theta_rad: float) -> float | None:
    """Direction of an image-plane angle (``atan2(-dy, dx)``) as a yaw in the table frame."""
    if projector is None:
        return None
    x, y = (float(v) for v in point_px)
    step_px = 10.0
    tip = (x + step_px * math.cos(theta_rad), y - step_px * math.sin(theta_rad))
    p = projector.pixel_to_table(np.array([[x, y], tip]))
    if not np.all(np.isfinite(p)):
        return None
    return float(math.atan2(p[1, 1] - p[0, 1], p[1, 0] - p[0, 0]))


def sock_size_mm(contour_px: np.ndarray, *, px_per_mm: float) -> tuple[float, float] | None:
    """Length and width (mm) of the sock's minimum-area bounding rectangle.

    Parameters
    ----------
    contour_px : (N, 2) float64
    px_per_mm : float > 0
    """
    import cv2

    if not (px_per_mm > 0):
        raise ValueError(f"px_per_mm must be > 0, got {px_per_mm}")
    pts = np.asarray(contour_px, dtype=np.float32).reshape(-1, 2)
    if len(pts) < 3:
        return None
    (_, _), (w, h), _ = cv2.minAreaRect(pts)
    return float(max(w, h) / px_per_mm), float(min(w, h) / px_per_mm)


def mask_centroid_px(region: SockRegion) -> list[float]:
    """Centroid (x, y) of the region's mask, computed inside its bbox (the full-image mask is big)."""
    x0, y0, x1, y1 = (int(v) for v in region.bbox_px)
    x0, y0 = max(0, x0), max(0, y0)
    # image moments of the crop: no index arrays (a phone photo's sock covers millions of pixels)
    m = cv2.moments(np.ascontiguousarray(region.mask[y0:y1, x0:x1]).view(np.uint8), binaryImage=True)
    if m["m00"] == 0:
        return [float(v) for v in np.asarray(region.contour_px, dtype=np.float64).mean(axis=0)]
    return [m["m10"] / m["m00"] + x0, m["m01"] / m["m00"] + y0]


def _contour_on_wire(contour_px: np.ndarray) -> list[list[float]]:
    pts = np.asarray(contour_px, dtype=np.float64).reshape(-1, 2)
    if len(pts) > MAX_CONTOUR_POINTS:
        pts = pts[np.linspace(0, len(pts), MAX_CONTOUR_POINTS, endpoint=False).astype(int)]
    return np.round(pts, 1).tolist()


def sock_to_wire(a: SockAnalysis, *, camera: CameraContext, bunched_threshold: float,
                 px_per_mm: float | None = None) -> dict:
    """The perception-message entry of one analysed sock (schema ``sock`` in perception.schema.json).

    ``px_per_mm`` is the frame's scale where it was estimated (default: the camera's).
    """
    region = a.region
    fit = a.fit if (a.fit is not None and a.fit.ok) else None
    if a.bunched_p is not None and a.bunched_p >= bunched_threshold:
        mode = "bunched"
    else:
        mode = fit.mode if fit is not None else None
    landmarks: dict[str, dict | None] = {name: None for name in LANDMARK_NAMES}
    if fit is not None:
        for name in LANDMARK_NAMES:
            lm = fit.landmarks.get(name)
            if lm is None:
                continue
            landmarks[name] = {
                "px": [float(lm.px[0]), float(lm.px[1])],
                "theta_rad": float(lm.theta_rad),
                "confidence": float(lm.confidence),
                "table_m": _table_point(camera.projector, lm.px),
                "yaw_table_rad": _table_yaw(camera.projector, lm.px, float(lm.theta_rad)),
            }
    centroid = mask_centroid_px(region)
    px_per_mm = camera.px_per_mm if px_per_mm is None else px_per_mm
    if camera.projector is not None:
        try:
            px_per_mm = camera.projector.px_per_mm_at(centroid)
        except ValueError:
            px_per_mm = camera.px_per_mm
    size = sock_size_mm(region.contour_px, px_per_mm=px_per_mm)
    return {
        "id": a.id,
        "contour_px": _contour_on_wire(region.contour_px),
        "bbox_px": [int(v) for v in region.bbox_px],
        "area_px": int(region.area_px),
        "centroid_px": centroid,
        "centroid_table_m": _table_point(camera.projector, centroid),
        "touching_others": bool(region.touching_others),
        "at_image_border": bool(region.at_image_border),
        "mode": mode,
        "inside_out": a.inside_out,
        "inside_out_p": _finite_or_none(a.inside_out_p),
        "bunched_p": _finite_or_none(a.bunched_p),
        "landmarks": landmarks,
        "fit_cost": _finite_or_none(fit.cost) if fit is not None else None,
        "size_mm": None if size is None else size[0],
        "width_mm": None if size is None else size[1],
        "size_calibrated": camera.projector is not None,
    }


class Perceiver:
    """Runs the stages on one frame.

    Parameters
    ----------
    stages : Stages
    max_socks : analyse at most this many regions (largest first)
    bunched_threshold : bunched probability at which a sock is treated as bunched
    degraded : stage name -> reason, for stages left out (reported in status)
    lazy_signatures : leave the pairing signatures out of :meth:`process` (they are not in the
        perception message); :meth:`ensure_signatures` computes them when a pair request or the
        inventory needs them, after the message is out
    overlap : run the classifiers (bunched, inside-out) of all socks on one extra thread while
        this thread fits (fit i waits for bunched i only). It helps where a core is free; on a
        saturated 2-core machine the two threads only contend for the GIL (measured: no gain
        for one sock, ten socks 15 % slower), so :meth:`from_config` leaves it off. Call
        :meth:`close` to stop the thread.
    """

    def __init__(self, stages: Stages, *, max_socks: int = 20, bunched_threshold: float = 0.5,
                 degraded: dict[str, str] | None = None, lazy_signatures: bool = False,
                 overlap: bool = False):
        if max_socks < 1:
            raise ValueError(f"max_socks must be >= 1, got {max_socks}")
        if not 0.0 <= bunched_threshold <= 1.0:
            raise ValueError(f"bunched_threshold must be in [0, 1], got {bunched_threshold}")
        self.stages = stages
        self.max_socks = max_socks
        self.bunched_threshold = bunched_threshold
        self.degraded: dict[str, str] = dict(degraded or {})
        self.lazy_signatures = lazy_signatures
        self.overlap = overlap
        self._classify_pool = None  # one thread, made on the first overlapped frame
        self._pool_lock = threading.Lock()

    def close(self) -> None:
        """Stop the classifier thread of ``overlap`` (waits for the stage it is in)."""
        with self._pool_lock:
            pool, self._classify_pool = self._classify_pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    def _pool(self):
        from concurrent.futures import ThreadPoolExecutor

        with self._pool_lock:
            if self._classify_pool is None:
                self._classify_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sockd-classify")
            return self._classify_pool

    @classmethod
    def from_config(cls, perception, *, models_dir: str | None = None) -> "Perceiver":
        """The real pipeline (see :func:`build_real_stages`) with the config's parameters."""
        stages, degraded = build_real_stages(perception, models_dir=models_dir or None)
        return cls(stages, max_socks=perception.max_socks,
                   bunched_threshold=perception.bunched_threshold, degraded=degraded,
                   lazy_signatures=True, overlap=perception.overlap)

    def process(self, rgb: np.ndarray, *, camera: CameraContext, seq: int = 0,
                cancelled: Callable[[], bool] | None = None) -> FrameResult:
        """Analyse one RGB frame.

        Parameters
        ----------
        rgb : (H, W, 3) uint8
        camera : CameraContext (name, image scale, projector to the table or None)
        seq : frame number, used in the sock ids (``<camera>-<seq>-<index>``)
        cancelled : checked between stages; when it returns True, :class:`FrameCancelled` is
            raised (the daemon's shutdown does not wait for a whole frame)

        Returns
        -------
        FrameResult with the wire dicts and ``timings_ms`` per stage (summed over socks) and
        ``total``.
        """
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be (H, W, 3) uint8, got {rgb.dtype} {rgb.shape}")
        if not (camera.px_per_mm > 0):
            raise ValueError(f"camera.px_per_mm must be > 0, got {camera.px_per_mm}")
        st = self.stages
        px_per_mm = camera.px_per_mm
        timings: dict[str, float] = {}
        cpu: dict[str, float] = {}
        timings_lock = threading.Lock()

        def timed(name, fn, *args, **kwargs):
            if cancelled is not None and cancelled():
                raise FrameCancelled(f"frame {seq} of {camera.name} cancelled before {name}")
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                dt_ms = (time.perf_counter() - t0) * 1e3
                dc_ms = (time.thread_time() - c0) * 1e3
                with timings_lock:
                    timings[name] = timings.get(name, 0.0) + dt_ms
                    cpu[name] = cpu.get(name, 0.0) + dc_ms

        def bunched(a: SockAnalysis) -> None:
            a.bunched_p = float(timed("bunched", st.bunched, rgb, a.region, px_per_mm=px_per_mm))

        def inside_out(a: SockAnalysis) -> None:
            p, decision = timed("inside_out", st.inside_out, rgb, a.region, px_per_mm=px_per_mm)
            a.inside_out_p = float(p)
            a.inside_out = None if decision is None else bool(decision)

        def fit(a: SockAnalysis) -> None:
            is_bunched = a.bunched_p is not None and a.bunched_p >= self.bunched_threshold
            out = timed("fit", st.fit, rgb, a.region, px_per_mm=px_per_mm,
                        mode="bunched" if is_bunched else None)
            a.fit, a.responses = out if isinstance(out, tuple) else (out, {})

        t_start = time.perf_counter()
        if camera.projector is not None:
            scale = ScaleEstimate.from_camera(px_per_mm)
        elif st.scale is not None:
            scale = timed("scale", st.scale, rgb, fallback_px_per_mm=px_per_mm)
        else:
            scale = ScaleEstimate(px_per_mm=px_per_mm, sd_px_per_mm=0.0, calibrated=False, source="fallback")
        px_per_mm = scale.px_per_mm
        regions = timed("segment", st.segment, rgb, px_per_mm=px_per_mm)
        regions = sorted(regions, key=lambda r: -int(r.area_px))[: self.max_socks]
        analyses = [SockAnalysis(id=f"{camera.name}-{seq}-{i}", region=region)
                    for i, region in enumerate(regions)]
        if self.overlap and st.fit is not None and (st.bunched or st.inside_out) and analyses:
            # the classifiers run on their own thread, in order (bunched_i, inside_out_i,
            # bunched_i+1, ...), while this thread fits: fit i waits only for bunched i (its
            # mode depends on it). numpy / cv2 release the GIL, so the two cores share the work.
            self._process_overlapped(analyses, bunched if st.bunched else None,
                                     inside_out if st.inside_out else None, fit)
        else:
            for a in analyses:
                if st.bunched is not None:
                    bunched(a)
                if st.inside_out is not None:
                    inside_out(a)
                if st.fit is not None:
                    fit(a)
        for a in analyses:
            if st.signature is not None and not self.lazy_signatures:
                a.signature = np.asarray(timed("signature", st.signature, rgb, a.region.mask,
                                               px_per_mm=px_per_mm), dtype=np.float64)
        socks = timed("wire", lambda: [sock_to_wire(a, camera=camera, bunched_threshold=self.bunched_threshold,
                                                    px_per_mm=px_per_mm) for a in analyses])
        timings["total"] = (time.perf_counter() - t_start) * 1e3
        cpu["total"] = sum(cpu.values())
        return FrameResult(socks=socks, timings_ms={k: round(v, 3) for k, v in timings.items()},
                           analyses=analyses, px_per_mm=px_per_mm, scale=scale, rgb=rgb if self.lazy_signatures else None,
                           cpu_ms={k: round(v, 3) for k, v in cpu.items()})

    def _process_overlapped(self, analyses, bunched, inside_out, fit) -> None:
        pool = self._pool()
        bunched_done, classified = [], []
        for a in analyses:
            bunched_done.append(pool.submit(bunched, a) if bunched is not None else None)
            classified.append(pool.submit(inside_out, a) if inside_out is not None else None)
        try:
            for a, b in zip(analyses, bunched_done):
                if b is not None:
                    b.result()
                fit(a)
            for c in classified:
                if c is not None:
                    c.result()
        finally:
            # on an error or a cancel, the classifier thread must not go on with this frame
            for f in bunched_done + classified:
                if f is not None:
                    f.cancel()

    def ensure_signatures(self, result: FrameResult, *, only=None) -> float:
        """Compute the missing pairing signatures of a frame's socks (``only``: a predicate on
        the SockAnalysis); returns the milliseconds it took. Thread-safe per result."""
        if self.stages.signature is None or result.rgb is None:
            return 0.0
        t0 = time.perf_counter()
        with result.lock:
            for a in result.analyses:
                if a.signature is None and (only is None or only(a)):
                    a.signature = np.asarray(self.stages.signature(result.rgb, a.region.mask,
                                                                   px_per_mm=result.px_per_mm),
                                             dtype=np.float64)
        return (time.perf_counter() - t0) * 1e3


# --------------------------------------------------------------------------------------------
# The real stages


def build_real_stages(perception, *, models_dir: str | None = None) -> tuple[Stages, dict[str, str]]:
    """Wire the stages from ``daemon.perception`` as the config asks.

    Returns the stages and ``degraded``: stage name -> why it is left out (switched off in the
    config, or its model file missing or unreadable in ``models_dir``).
    """
    from daemon.perception.classify.classifiers import SockClassifiers
    from daemon.perception.pairing.signature import sock_signature
    from daemon.perception.segment.core import segment_socks
    from daemon.perception.segment.options import BACKGROUND_PRESETS, SegmentOptions
    from daemon.perception.segment.scale import estimate_scale
    from daemon.perception.sockmodel.model import CannotFit, SockModelFitter

    degraded: dict[str, str] = {}
    # the preset of the background the config names
    options = SegmentOptions.preset(BACKGROUND_PRESETS[perception.background])

    def segment(rgb, *, px_per_mm):
        return segment_socks(rgb, px_per_mm=px_per_mm, options=options)

    inside_out = bunched = fit = signature = None
    classifiers = None
    # the bunched classifier lives in the same object as the inside-out one: always load it
    try:
        classifiers = SockClassifiers.load(models_dir)
    except (FileNotFoundError, OSError, ValueError, KeyError) as exc:
        reason = f"classifiers unavailable ({type(exc).__name__}: {exc})"
        degraded["inside_out"] = degraded["bunched"] = reason
        log.warning("degraded: %s; inside-out and bunched outputs will be null", reason)
    if classifiers is not None:
        if perception.inside_out:
            def inside_out(rgb, region, *, px_per_mm):
                r = classifiers.inside_out(rgb, region, px_per_mm=px_per_mm)
                return r.p_inside_out, r.decision
        else:
            degraded["inside_out"] = "switched off in config (perception.inside_out = false)"

        def bunched(rgb, region, *, px_per_mm):
            return classifiers.bunched(rgb, region, px_per_mm=px_per_mm)

    if perception.fit_model:
        try:
            fitter = SockModelFitter.load(models_dir)
        except (FileNotFoundError, OSError, ValueError, KeyError) as exc:
            # the contour-only model still finds the landmarks, less reliably
            fitter = SockModelFitter()
            degraded["fit"] = f"shape only: landmark detectors unavailable ({type(exc).__name__}: {exc})"
            log.warning("degraded: sock model fit is %s", degraded["fit"])

        def fit(rgb, region, *, px_per_mm, mode):
            # SockModelFitter.fit in its two public steps, keeping the response grids
            try:
                fits, obs = fitter.fit_models(rgb, region, px_per_mm=px_per_mm, mode=mode)
            except CannotFit as exc:
                return SockFit(ok=False, mode=None, reason=str(exc)), {}
            return fitter.to_sock_fit(fits, obs, rgb, region, mode=mode), dict(obs.responses)
    else:
        degraded["fit"] = "switched off in config (perception.fit_model = false)"

    if perception.signatures:
        signature = sock_signature
    else:
        degraded["signature"] = "switched off in config (perception.signatures = false)"
    def scale(rgb, *, fallback_px_per_mm):
        # the socks' widths in the foreground of the same background model
        return estimate_scale(rgb, fallback_px_per_mm=fallback_px_per_mm, segment_options=options)

    return Stages(segment=segment, inside_out=inside_out, bunched=bunched, fit=fit,
                  signature=signature, scale=scale), degraded
