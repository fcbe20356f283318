"""Rerun live view of the daemon, on its own thread behind a bounded queue that drops.

The daemon's worker calls :meth:`Viz.submit` after each frame; it returns at once. Frames beyond
``rerun.max_rate_hz`` or arriving while the queue is full are dropped (counted), so a slow viewer
never slows perception; in serve mode nothing is logged while no viewer is connected to the gRPC
port (``skipped_no_viewer``), so an unwatched live view costs the daemon nothing. Modes
(``rerun.mode``):

- ``serve``: a gRPC server on 127.0.0.1:``grpc_port`` plus the bundled web viewer on
  127.0.0.1:``web_port``; the viewer URL is printed.
- ``connect``: streams to a running viewer at ``connect_url``.
- ``save``: writes an .rrd file at ``rrd_path``.
- ``off``: nothing (no thread, no Rerun import).

Entity paths (``<cam>`` is the camera name; the browser test and docs/ARCHITECTURE.md rely on them):

=========================================  =====================================================
``cameras/<cam>/image``                     EncodedImage (JPEG) of the frame
``cameras/<cam>/image/masks``               SegmentationImage, sock ``i`` is class ``i + 1`` (its
                                            AnnotationContext labels classes with sock ids)
``cameras/<cam>/image/contours``            LineStrips2D, one per sock, labelled with its id
``cameras/<cam>/image/model``               LineStrips2D, the fitted sock-model polygons
``cameras/<cam>/image/landmarks``           Points2D opening/heel/toe, labelled
``cameras/<cam>/image/approach``            Arrows2D, the approach direction at each landmark
``cameras/<cam>/image/grasps``              Points2D, the grasp targets, labelled by primitive
``cameras/<cam>/image/pairs``               LineStrips2D between the centroids of paired socks
``cameras/<cam>/image/responses``           RGBA Image (heat map) of the landmark-detector
                                            responses, one cell per grid cell, scaled onto the
                                            frame by a Transform3D (when detectors are loaded)
``cameras/<cam>/classification``            TextLog, one line per sock (mode, inside-out, bunched)
``timings/<cam>/<stage>``                   Scalars, milliseconds per pipeline stage
=========================================  =====================================================

Timelines: ``frame`` (sequence = the perception message's ``seq``) and ``capture`` (the
image's header stamp).
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

import numpy as np

log = logging.getLogger("sockd.viz")

MODE_COLORS = {
    "sideways": (80, 200, 120),
    "heel_up": (80, 160, 255),
    "heel_down": (200, 120, 255),
    "bunched": (255, 170, 40),
    None: (200, 200, 200),
}
LANDMARK_COLORS = {"opening": (255, 60, 60), "heel": (60, 200, 255), "toe": (255, 230, 60)}
PRIMITIVE_COLORS = {"flip": (255, 80, 200), "flatten": (255, 170, 40), "pick": (80, 255, 80)}
#: above the camera image (Rerun's image default is -10); lines and points draw above both
DRAW_ORDER_MASKS = 1.0
DRAW_ORDER_RESPONSES = 2.0


#: how often serve mode looks for a connected viewer
VIEWER_CHECK_S = 0.5
_TCP_ESTABLISHED = "01"


def established_connections(proc_net_tcp_text: str, *, local_port: int) -> int:
    """Count ESTABLISHED TCP connections whose local port is ``local_port`` in the text of
    ``/proc/net/tcp`` or ``/proc/net/tcp6`` (addresses are ``HEXIP:HEXPORT``)."""
    n = 0
    for line in proc_net_tcp_text.splitlines()[1:]:
        fields = line.split()
        if len(fields) < 4 or ":" not in fields[1]:
            continue
        if fields[3] == _TCP_ESTABLISHED and int(fields[1].rsplit(":", 1)[1], 16) == local_port:
            n += 1
    return n


def viewer_connections(grpc_port: int) -> int:
    """Connections of viewers to the daemon's gRPC server (the SDK feeds the server in-process,
    so every TCP connection to the port is a viewer). -1 where /proc/net/tcp is not readable
    (not Linux): the caller then assumes a viewer."""
    total, readable = 0, False
    for path in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            text = Path(path).read_text()
        except OSError:
            continue
        readable = True
        total += established_connections(text, local_port=grpc_port)
    return total if readable else -1


def viewer_url(*, web_port: int, grpc_port: int, host: str = "127.0.0.1") -> str:
    """The web-viewer URL that opens the daemon's live gRPC stream."""
    return f"http://{host}:{web_port}/?url={quote(f'rerun+http://{host}:{grpc_port}/proxy', safe='')}"


def blueprint(cameras: list[str]):
    """Layout: each camera's image with its overlays; timings and classification text beside."""
    import rerun.blueprint as rrb

    views = [rrb.Spatial2DView(origin=f"cameras/{c}/image", name=f"camera {c}") for c in cameras]
    side = [rrb.TimeSeriesView(origin="timings", name="stage timings (ms)")]
    side += [rrb.TextLogView(origin=f"cameras/{c}/classification", name=f"{c} classification")
             for c in cameras]
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*views), rrb.Vertical(*side), column_shares=[3, 1]),
                         collapse_panels=True)


@dataclass
class _Item:
    camera: str
    seq: int
    rgb: np.ndarray
    result: object
    message: dict
    grasps: dict


class Viz:
    """Rerun logging on a background thread.

    Parameters
    ----------
    config : daemon.node.config.RerunConfig
    cameras : camera names (for the blueprint)
    recording_id : optional Rerun recording id
    """

    def __init__(self, config, *, cameras: list[str], recording_id: str | None = None):
        self.config = config
        self.cameras = list(cameras)
        self.url: str | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=config.queue_size)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rec = None
        self._recording_id = recording_id
        self._last_submit_s = -math.inf
        self.logged = 0
        self.dropped = 0
        self.errors = 0
        self.skipped_no_viewer = 0
        self._viewer = False
        self._viewer_checked_s = -math.inf
        self._lock = threading.Lock()

    # -------------------------------------------------------------------------------------
    def start(self) -> "Viz":
        if self.config.mode == "off":
            return self
        import rerun as rr

        cfg = self.config
        self._rec = rr.RecordingStream("sockd", recording_id=self._recording_id)
        sinks = []
        if cfg.mode == "serve":
            sinks.append(rr.GrpcServerSink(bind_ip="127.0.0.1", port=cfg.grpc_port,
                                           server_memory_limit="256MiB"))
        elif cfg.mode == "connect":
            sinks.append(rr.GrpcSink(cfg.connect_url))
        else:
            path = Path(cfg.rrd_path)
            path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(path)))
        self._rec.set_sinks(*sinks, default_blueprint=blueprint(self.cameras))
        if cfg.mode == "serve":
            rr.serve_web_viewer(web_port=cfg.web_port, open_browser=False,
                                connect_to=f"rerun+http://127.0.0.1:{cfg.grpc_port}/proxy")
            self.url = viewer_url(web_port=cfg.web_port, grpc_port=cfg.grpc_port)
            print(f"sockd: Rerun live view at {self.url}", flush=True)
            log.info("Rerun web viewer: %s", self.url)
        elif cfg.mode == "connect":
            log.info("Rerun: streaming to %s", cfg.connect_url)
        else:
            log.info("Rerun: saving to %s", cfg.rrd_path)
        self._thread = threading.Thread(target=self._run, name="sockd-viz", daemon=True)
        self._thread.start()
        return self

    def viewer_connected(self) -> bool:
        """Serve mode: whether a viewer holds a connection to the gRPC port (checked at most
        every :data:`VIEWER_CHECK_S`); other modes always log."""
        if self.config.mode != "serve":
            return True
        now = time.monotonic()
        if now - self._viewer_checked_s >= VIEWER_CHECK_S:
            self._viewer_checked_s = now
            self._viewer = viewer_connections(self.config.grpc_port) != 0
        return self._viewer

    def submit(self, *, camera: str, seq: int, rgb: np.ndarray, result, message: dict, grasps: dict) -> bool:
        """Queue a frame for logging; never blocks. Returns False when it was not queued: over
        ``max_rate_hz``, queue full (both counted as dropped), or no viewer to serve."""
        if self._thread is None:
            return False
        now = time.monotonic()
        with self._lock:
            if now - self._last_submit_s < 1.0 / self.config.max_rate_hz:
                self.dropped += 1
                return False
            if not self.viewer_connected():
                # nobody watches the live view: logging would only cost the daemon CPU
                self.skipped_no_viewer += 1
                return False
            try:
                self._queue.put_nowait(_Item(camera, seq, rgb, result, message, grasps))
            except queue.Full:
                self.dropped += 1
                return False
            self._last_submit_s = now
        return True

    def log_pairs(self, *, camera: str, seq: int, socks: list[dict], pairs: list[dict]) -> None:
        """Draw links between paired socks (called when a pair request is answered)."""
        if self._thread is None or self._rec is None:
            return
        import rerun as rr

        centroid = {s["id"]: s["centroid_px"] for s in socks}
        strips = [[centroid[a], centroid[b]] for p in pairs for a, b in [p["sock_ids"]]
                  if a in centroid and b in centroid]
        self._rec.set_time("frame", sequence=seq)
        self._rec.log(f"cameras/{camera}/image/pairs",
                      rr.LineStrips2D(strips, radii=3.0, colors=(255, 255, 255),
                                      labels=[f"{p['sock_ids'][0]} + {p['sock_ids'][1]}" for p in pairs
                                              if p["sock_ids"][0] in centroid and p["sock_ids"][1] in centroid]))

    def stats(self) -> dict:
        return {"mode": self.config.mode, "logged": self.logged, "dropped": self.dropped,
                "skipped_no_viewer": self.skipped_no_viewer, "errors": self.errors, "url": self.url}

    def close(self, *, timeout_s: float = 1.0) -> None:
        """Stop the thread and flush (finishes the .rrd file)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        if self._rec is not None:
            self._rec.flush(timeout_sec=timeout_s)
            self._rec.disconnect()
            self._rec = None

    # -------------------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                item = self._queue.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                self._log_frame(item)
                self.logged += 1
            except Exception:
                self.errors += 1
                log.exception("Rerun logging of %s frame %d failed; going on", item.camera, item.seq)

    def _log_frame(self, item: _Item) -> None:
        import cv2
        import rerun as rr

        rec, cam, msg = self._rec, item.camera, item.message
        base = f"cameras/{cam}/image"
        rec.set_time("frame", sequence=item.seq)
        rec.set_time("capture", timestamp=msg["stamp_ns"] / 1e9)
        ok, jpeg = cv2.imencode(".jpg", np.ascontiguousarray(item.rgb[..., ::-1]),
                                [cv2.IMWRITE_JPEG_QUALITY, self.config.jpeg_quality])
        if not ok:
            raise RuntimeError("OpenCV could not JPEG-encode the frame")
        rec.log(base, rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"))
        socks = msg["socks"]
        analyses = getattr(item.result, "analyses", [])
        colors = [MODE_COLORS.get(s["mode"], MODE_COLORS[None]) for s in socks]
        rec.log(f"{base}/contours", rr.LineStrips2D([s["contour_px"] + s["contour_px"][:1] for s in socks],
                                                    radii=1.5, colors=colors, labels=[s["id"] for s in socks]))
        # masks: one full-size label image (sock i is class i + 1, 0 transparent); the .rrd and
        # the gRPC stream compress it to a few KB. Explicit draw orders: images of equal draw
        # order z-fight in the viewer
        if analyses:
            h, w = item.rgb.shape[:2]
            labels = np.zeros((h, w), np.uint8)
            for i, a in enumerate(analyses[:254]):
                x0, y0, x1, y1 = (int(v) for v in a.region.bbox_px)
                crop = labels[y0:y1, x0:x1]  # the mask lies inside its bbox: index only there
                crop[a.region.mask[y0:y1, x0:x1]] = i + 1
            rec.log(f"{base}/masks", rr.AnnotationContext(
                [rr.AnnotationInfo(id=0, label="table", color=(0, 0, 0, 0))]
                + [rr.AnnotationInfo(id=i + 1, label=s["id"], color=MODE_COLORS.get(s["mode"], MODE_COLORS[None]))
                   for i, s in enumerate(socks[:254])]))
            rec.log(f"{base}/masks", rr.SegmentationImage(labels, opacity=0.35, draw_order=DRAW_ORDER_MASKS))
        polys = [np.asarray(a.fit.polygon_px).tolist() for a in analyses
                 if a.fit is not None and a.fit.ok and a.fit.polygon_px is not None]
        rec.log(f"{base}/model", rr.LineStrips2D([p + p[:1] for p in polys], radii=1.0, colors=(255, 255, 255)))
        pts, labels, lcolors, vectors = [], [], [], []
        for s in socks:
            for name, lm in (s["landmarks"] or {}).items():
                if lm is None:
                    continue
                pts.append(lm["px"])
                labels.append(f"{name} {lm['confidence']:.2f}")
                lcolors.append(LANDMARK_COLORS.get(name, (255, 255, 255)))
                vectors.append([40.0 * math.cos(lm["theta_rad"]), -40.0 * math.sin(lm["theta_rad"])])
        rec.log(f"{base}/landmarks", rr.Points2D(pts, radii=6.0, colors=lcolors, labels=labels))
        rec.log(f"{base}/approach", rr.Arrows2D(vectors=vectors, origins=pts, colors=lcolors))
        targets = item.grasps["targets"]
        rec.log(f"{base}/grasps", rr.Points2D([t["px"] for t in targets], radii=10.0,
                                              colors=[PRIMITIVE_COLORS[t["primitive"]] for t in targets],
                                              labels=[f"{t['primitive']} {t['sock_id']}" for t in targets]))
        heat = frame_heat(analyses, shape_hw=item.rgb.shape[:2])
        if heat is not None:
            values, cell = heat
            rgba = np.zeros(values.shape + (4,), np.uint8)
            rgba[..., :3] = cv2.applyColorMap(np.round(values * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)[..., ::-1]
            rgba[..., 3] = np.round(values * 200).astype(np.uint8)  # no response: transparent
            # heat pixel (i, j) covers image pixels [j * cell, (j + 1) * cell) x [i * cell, ...);
            # the viewer honours per-pixel alpha only for an opacity below 1 (checked in Chromium)
            rec.log(f"{base}/responses", rr.Image(rgba, opacity=0.8, draw_order=DRAW_ORDER_RESPONSES),
                    rr.Transform3D(scale=[cell, cell, 1.0]))
        lines = []
        for s in socks:
            io = "unknown" if s["inside_out"] is None else ("inside-out" if s["inside_out"] else "right side out")
            lines.append(f"{s['id']}: {s['mode'] or 'unknown mode'}, {io}"
                         f" (p={_fmt(s['inside_out_p'])}), bunched p={_fmt(s['bunched_p'])},"
                         f" size {_fmt(s['size_mm'], '.0f')} mm")
        rec.log(f"cameras/{cam}/classification",
                rr.TextLog(f"frame {item.seq}: {len(socks)} socks\n" + "\n".join(lines), level="INFO"))
        for stage, ms in msg["timings_ms"].items():
            rec.log(f"timings/{cam}/{stage}", rr.Scalars(float(ms)))


#: response grids drawn for each fitted mode (the fitter's configuration names)
RESPONSE_CONFIG = {"sideways": "sideways.", "heel_up": "heel.", "heel_down": "heel.", "bunched": "bunched.",
                   None: "sideways."}


def response_heat(analysis) -> tuple[np.ndarray, tuple[float, float], float] | None:
    """The largest detector response per cell over the grids of the sock's fitted configuration.

    Returns ``(values (GH, GW) float in [0, 1], origin_px, cell_px)`` or None without grids.
    """
    grids = analysis.responses or {}
    mode = analysis.fit.mode if analysis.fit is not None and analysis.fit.ok else None
    prefix = RESPONSE_CONFIG.get(mode, "sideways.")
    chosen = [g for name, g in sorted(grids.items()) if name.startswith(prefix)] or list(grids.values())
    if not chosen:
        return None
    first = chosen[0]
    same = [g for g in chosen if g.values.shape == first.values.shape
            and tuple(g.origin_px) == tuple(first.origin_px) and g.cell_px == first.cell_px]
    values = np.max(np.stack([np.asarray(g.values, dtype=np.float64) for g in same]), axis=0)
    return np.clip(values, 0.0, 1.0), (float(first.origin_px[0]), float(first.origin_px[1])), float(first.cell_px)


def frame_heat(analyses, *, shape_hw: tuple[int, int]) -> tuple[np.ndarray, float] | None:
    """One low-resolution heat map for the whole frame: each sock's :func:`response_heat`
    pasted (cell-wise maximum) into a grid of the first sock's cell size.

    Returns ``(values (ceil(H / cell), ceil(W / cell)) float in [0, 1], cell_px)`` or None.
    """
    heats = [h for h in (response_heat(a) for a in analyses) if h is not None]
    if not heats:
        return None
    cell = heats[0][2]
    h, w = shape_hw
    out = np.zeros((int(np.ceil(h / cell)), int(np.ceil(w / cell))))
    for values, (ox, oy), c in heats:
        gh, gw = values.shape
        # a grid cell centred at (ox + j c, oy + i c) lands in frame cell floor(centre / cell)
        cols = np.floor((ox + np.arange(gw) * c) / cell).astype(int)
        rows = np.floor((oy + np.arange(gh) * c) / cell).astype(int)
        ok_r = (rows >= 0) & (rows < out.shape[0])
        ok_c = (cols >= 0) & (cols < out.shape[1])
        rr_, cc_ = np.meshgrid(rows[ok_r], cols[ok_c], indexing="ij")
        np.maximum.at(out, (rr_, cc_), values[np.ix_(ok_r, ok_c)])
    return out, float(cell)


def _fmt(v, spec: str = ".2f") -> str:
    return "?" if v is None else format(v, spec)

