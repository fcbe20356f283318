"""Rerun live view of the daemon, on its own thread behind a bounded queue that drops.

The daemon's worker calls :meth:`Viz.submit` after each frame; it returns at once. Frames beyond
``rerun.max_rate_hz`` or arriving while the queue is full are dropped (counted), so a slow viewer
never slows perception. Modes (``rerun.mode``):

- ``serve``: a gRPC server on ``bind_ip:grpc_port`` (127.0.0.1 by default) that keeps the recent
  history (``server_memory_limit``) for viewers that connect late, plus the web viewer on
  ``bind_ip:web_port`` (the viewer's own binary, a child process); the viewer URL is printed.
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
import socket
import subprocess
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


#: seconds the web viewer process gets to start listening
WEB_VIEWER_START_S = 30.0


class VizError(RuntimeError):
    """The live view could not start (a port in use, the viewer missing); the message says why."""


def port_taken(host: str, port: int) -> bool:
    """Whether a TCP server could not bind ``host:port`` now (someone else holds it).

    Binds with ``SO_REUSEADDR``, as the Rerun servers do, so a port in TIME_WAIT counts as free.
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return True
    return False


def _free_port(host: str) -> int:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _local_host(bind_ip: str) -> str:
    """The address a browser on this machine opens for a server bound to ``bind_ip``."""
    return "127.0.0.1" if bind_ip in ("0.0.0.0", "::") else bind_ip


def _rerun_executable() -> Path:
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    exe = None if spec is None or spec.origin is None else Path(spec.origin).parent / "rerun"
    if exe is None or not exe.is_file():
        raise VizError("the rerun viewer binary (package rerun-sdk, rerun_cli/rerun) is missing; "
                       "reinstall with `make venv`, or run with --rerun save / off")
    return exe


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the daemon dies, so no viewer outlives it (Linux)."""
    import ctypes
    import signal

    try:
        ctypes.CDLL(None).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: Viz.close still stops it


def start_web_viewer(*, bind_ip: str, web_port: int, grpc_url: str,
                     timeout_s: float = WEB_VIEWER_START_S) -> subprocess.Popen:
    """Serve the Rerun web viewer on ``bind_ip:web_port``, opening ``grpc_url``.

    ``rerun.serve_web_viewer`` always listens on every interface, so the viewer's own binary serves
    the page instead, as a child process bound to ``bind_ip``; stop it with :func:`stop_process`.
    Returns once the port accepts connections. Raises :class:`VizError` if it does not.
    """
    argv = [str(_rerun_executable()), "--serve-web", "--bind", bind_ip, "--web-viewer-port", str(web_port),
            grpc_url]
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=_die_with_parent)
    deadline = time.monotonic() + timeout_s
    host = _local_host(bind_ip)
    while True:
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
            if s.connect_ex((host, web_port)) == 0:
                break
        if proc.poll() is not None or time.monotonic() > deadline:
            stop_process(proc)
            err = proc.stderr.read().decode(errors="replace").strip().splitlines()[-3:]
            raise VizError(f"the Rerun web viewer did not start on {bind_ip}:{web_port} "
                           f"({' / '.join(err) or 'no output'})")
        time.sleep(0.05)
    # drain its log so a full pipe never stalls it
    threading.Thread(target=_drain, args=(proc.stderr,), name="rerun-web-log", daemon=True).start()
    return proc


def _drain(stream) -> None:
    for line in stream:
        log.debug("rerun web viewer: %s", line.decode(errors="replace").rstrip())


def stop_process(proc, *, grace_s: float = 2.0) -> None:
    """SIGTERM, then SIGKILL after ``grace_s``, by the child's pid."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=grace_s)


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
        self._web_viewer: subprocess.Popen | None = None
        self._lock = threading.Lock()

    # -------------------------------------------------------------------------------------
    def start(self) -> "Viz":
        """Open the sink(s) and start the logging thread. Raises :class:`VizError` (serve mode: a
        port in use, the viewer missing) with a message for the user."""
        if self.config.mode == "off":
            return self
        import rerun as rr

        cfg = self.config
        self._rec = rr.RecordingStream("sockd", recording_id=self._recording_id)
        if cfg.mode == "serve":
            grpc_port, web_port = self._serve_ports()
            # the server keeps a bounded history, so a viewer that connects late still sees frames
            sink = rr.GrpcServerSink(bind_ip=cfg.bind_ip, port=grpc_port,
                                     server_memory_limit=cfg.server_memory_limit)
        elif cfg.mode == "connect":
            sink = rr.GrpcSink(cfg.connect_url)
        else:
            path = Path(cfg.rrd_path)
            path.parent.mkdir(parents=True, exist_ok=True)
            sink = rr.FileSink(str(path))
        self._rec.set_sinks(sink, default_blueprint=blueprint(self.cameras))
        if cfg.mode == "serve":
            host = _local_host(cfg.bind_ip)
            try:
                self._rec.flush(timeout_sec=2.0)
            except RuntimeError as exc:  # the server thread could not bind its port after all
                self._rec = None
                raise VizError(f"the Rerun gRPC server could not start on {cfg.bind_ip}:{grpc_port} "
                               f"({exc})") from None
            try:
                self._web_viewer = start_web_viewer(bind_ip=cfg.bind_ip, web_port=web_port,
                                                    grpc_url=f"rerun+http://{host}:{grpc_port}/proxy")
            except VizError:
                self._rec.disconnect()
                self._rec = None
                raise
            self.url = viewer_url(web_port=web_port, grpc_port=grpc_port, host=host)
            print(f"sockd: Rerun live view at {self.url}", flush=True)
            log.info("Rerun web viewer: %s (history kept: %s)", self.url, cfg.server_memory_limit)
        elif cfg.mode == "connect":
            log.info("Rerun: streaming to %s", cfg.connect_url)
        else:
            log.info("Rerun: saving to %s", cfg.rrd_path)
        self._thread = threading.Thread(target=self._run, name="sockd-viz", daemon=True)
        self._thread.start()
        return self

    def _serve_ports(self) -> tuple[int, int]:
        """The gRPC and web ports (0: a free one), refused with a clear message when taken."""
        cfg = self.config
        ports = []
        for what, port, flag in (("gRPC", cfg.grpc_port, "--grpc-port / rerun.grpc_port"),
                                 ("web viewer", cfg.web_port, "--web-port / rerun.web_port")):
            if port == 0:
                port = _free_port(cfg.bind_ip)
            elif port_taken(cfg.bind_ip, port):
                raise VizError(f"the Rerun {what} port {cfg.bind_ip}:{port} is in use (another sockd "
                               f"daemon or Rerun viewer?); choose another with {flag}, or --rerun off")
            ports.append(port)
        return ports[0], ports[1]

    def submit(self, *, camera: str, seq: int, rgb: np.ndarray, result, message: dict, grasps: dict) -> bool:
        """Queue a frame for logging; never blocks. Returns False when it was not queued: over
        ``max_rate_hz`` or queue full (both counted as dropped)."""
        if self._thread is None:
            return False
        now = time.monotonic()
        with self._lock:
            if now - self._last_submit_s < 1.0 / self.config.max_rate_hz:
                self.dropped += 1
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
                "errors": self.errors, "url": self.url}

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
        if self._web_viewer is not None:
            stop_process(self._web_viewer)
            self._web_viewer = None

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

