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
``cameras/<cam>/image/masks``               SegmentationImage, sock ``i`` is class ``i + 1``, coloured
                                            by :func:`sock_class` (inside out / bunched / flat /
                                            unsure), labelled with :func:`short_label`
``cameras/<cam>/image/contours``            LineStrips2D, one per sock in its class colour, with
                                            one short label (index and class)
``cameras/<cam>/image/model``               LineStrips2D, the fitted sock-model polygons
``cameras/<cam>/image/landmarks``           Points2D opening/heel/toe markers (class ids
                                            :data:`LANDMARK_IDS`, no text: see ``legend``)
``cameras/<cam>/image/approach``            Arrows2D, the approach direction at each landmark
``cameras/<cam>/image/grasps``              Points2D, the grasp targets, coloured by primitive
``cameras/<cam>/image/pairs``               LineStrips2D: each pair's two outlines and their link
                                            in the pair's colour (cleared with each new frame)
``cameras/<cam>/image/responses``           RGBA Image (heat map) of the landmark-detector
                                            responses, one cell per grid cell, scaled onto the
                                            frame by a Transform3D (when detectors are loaded)
``cameras/<cam>/classification``            TextDocument (markdown): the frame's summary and one
                                            table row per sock (class, mode, probabilities, size,
                                            landmark confidences)
``cameras/<cam>/pairing``                   TextDocument: the last pair reply, colour by colour
``legend``                                  TextDocument (static): what colours and markers mean
``timings/<cam>/<stage>``                   Scalars, milliseconds per pipeline stage
``world/...``                               the 3-D work cell, sent by the robot (the simulator
                                            or a real one) into the same recording: see
                                            ``docs/daemon.md#the-work-cell-in-3-d``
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

#: Rerun application id of the daemon's recording (a robot logging its work cell uses it too)
APPLICATION_ID = "sockd"

#: what the view colours a sock by: the daemon's verdict (see :func:`sock_class`)
CLASS_COLORS = {
    "inside out": (235, 70, 70),
    "bunched": (255, 170, 40),
    "flat": (80, 200, 120),
    "unsure": (175, 175, 175),
}
LANDMARK_COLORS = {"opening": (255, 60, 200), "heel": (60, 200, 255), "toe": (255, 240, 60)}
#: class ids of the landmark markers (their AnnotationContext names and colours them)
LANDMARK_IDS = {"opening": 1, "heel": 2, "toe": 3}
PRIMITIVE_COLORS = {"flip": (235, 70, 70), "flatten": (255, 170, 40), "pick": (80, 255, 80)}
#: pair k is drawn in PAIR_COLORS[k % len]: both socks' outlines and the link between them
PAIR_COLORS = ((64, 156, 255), (255, 105, 180), (0, 220, 220), (190, 120, 255), (255, 220, 0),
               (120, 255, 120), (255, 140, 60), (255, 255, 255))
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


def sock_class(sock: dict) -> str:
    """The class a sock is shown in: "inside out", "bunched", "flat" (rightside out, lying flat)
    or "unsure" (the classifier abstained or the mode is unknown)."""
    if sock["inside_out"] is True:
        return "inside out"
    if sock["mode"] == "bunched":
        return "bunched"
    if sock["mode"] is not None and sock["inside_out"] is False:
        return "flat"
    return "unsure"


def short_label(sock: dict) -> str:
    """One short label on the image: the sock's index in the frame and its class."""
    return f"{sock['id'].rsplit('-', 1)[-1]} {sock_class(sock)}"


def _hex(rgb) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def legend_markdown() -> str:
    """What the colours and markers of the camera view mean (logged once, static)."""
    rows = ["**Socks** (mask and outline): " + ", ".join(f"{name} `{_hex(c)}`" for name, c in CLASS_COLORS.items()),
            "**Landmarks** (dots, arrow = approach direction): "
            + ", ".join(f"{name} `{_hex(c)}`" for name, c in LANDMARK_COLORS.items()),
            "**Grasp targets** (large dots): " + ", ".join(f"{p} `{_hex(c)}`" for p, c in PRIMITIVE_COLORS.items()),
            "**Pairs**: both socks outlined and linked in the pair's own colour (see *pairs*).",
            "White lines: the fitted sock model. The landmark-detector heat map (`image/responses`) is "
            "hidden; switch it on in the blueprint panel."]
    return "\n\n".join(rows)


def socks_markdown(seq: int, socks: list[dict]) -> str:
    """The frame's classification as text: a summary line and one table row per sock."""
    counts = {name: 0 for name in CLASS_COLORS}
    for s in socks:
        counts[sock_class(s)] += 1
    head = f"**frame {seq}: {len(socks)} socks** — " + ", ".join(f"{n} {name}" for name, n in counts.items() if n)
    if not socks:
        return head
    lines = [head, "", "| # | class | mode | inside-out p | bunched p | size mm | landmarks (confidence) |",
             "|---|---|---|---|---|---|---|"]
    for s in socks:
        marks = ", ".join(f"{name} {lm['confidence']:.2f}" for name, lm in (s["landmarks"] or {}).items()
                          if lm is not None) or "none"
        lines.append(f"| {s['id'].rsplit('-', 1)[-1]} | {sock_class(s)} | {s['mode'] or '?'} | "
                     f"{_fmt(s['inside_out_p'])} | {_fmt(s['bunched_p'])} | {_fmt(s['size_mm'], '.0f')} | {marks} |")
    return "\n".join(lines)


def blueprint(cameras: list[str]):
    """Layout for a person: each camera's image with its overlays (large, left); beside it the
    classification of the latest frame as text, the pairs, the legend, the 3-D work cell (what
    the robot sends under ``world/``) and the stage timings."""
    import rerun.blueprint as rrb

    # the detector heat map glows around every sock: there to switch on when looking into a fit
    views = [rrb.Spatial2DView(origin=f"cameras/{c}/image", name=f"camera {c}",
                               overrides={f"cameras/{c}/image/responses": rrb.EntityBehavior(visible=False)})
             for c in cameras]
    text = [rrb.TextDocumentView(origin=f"cameras/{c}/classification", name=f"{c} socks") for c in cameras]
    text += [rrb.TextDocumentView(origin=f"cameras/{c}/pairing", name=f"{c} pairs") for c in cameras]
    side = rrb.Vertical(rrb.Tabs(*text, rrb.TextDocumentView(origin="legend", name="legend")),
                        rrb.Spatial3DView(origin="world", name="work cell"),
                        rrb.TimeSeriesView(origin="timings", name="stage timings (ms)"),
                        row_shares=[3, 3, 1])
    # the capture timeline: the robot's work cell is logged on it (wall-clock time), not on "frame"
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*views), side, column_shares=[3, 2]),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline="capture"))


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
        #: where other processes (the robot's 3-D work cell) log into this recording
        self.grpc_url: str | None = None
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
        self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=self._recording_id)
        self._recording_id = self._rec.get_recording_id()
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
        self._rec.log("legend", rr.TextDocument(legend_markdown(), media_type=rr.MediaType.MARKDOWN), static=True)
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
            self.grpc_url = f"rerun+http://{host}:{grpc_port}/proxy"
            print(f"sockd: Rerun live view at {self.url}", flush=True)
            log.info("Rerun web viewer: %s (history kept: %s)", self.url, cfg.server_memory_limit)
        elif cfg.mode == "connect":
            self.grpc_url = cfg.connect_url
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

    def log_pairs(self, *, camera: str, seq: int, stamp_ns: int, socks: list[dict], pairs: list[dict]) -> None:
        """Draw each pair in its own colour (both outlines and a link between their centroids)
        and list the pairs as text (called when a pair request is answered)."""
        if self._thread is None or self._rec is None:
            return
        import rerun as rr

        by_id = {s["id"]: s for s in socks}
        shown = [p for p in pairs if all(i in by_id for i in p["sock_ids"])]
        strips, colors, lines = [], [], [f"**frame {seq}: {len(shown)} pairs**", ""]
        for k, p in enumerate(shown):
            color = PAIR_COLORS[k % len(PAIR_COLORS)]
            a, b = (by_id[i] for i in p["sock_ids"])
            strips += [a["contour_px"] + a["contour_px"][:1], b["contour_px"] + b["contour_px"][:1],
                       [a["centroid_px"], b["centroid_px"]]]
            colors += [color] * 3
            conf = "" if p.get("confidence") is None else f", confidence {p['confidence']:.2f}"
            lines.append(f"- pair {k + 1} `{_hex(color)}`: socks {short_label(a)} + {short_label(b)}{conf}")
        # on both timelines of that frame (per thread: the logging thread keeps its own)
        self._rec.set_time("frame", sequence=seq)
        self._rec.set_time("capture", timestamp=stamp_ns / 1e9)
        self._rec.log(f"cameras/{camera}/image/pairs", rr.LineStrips2D(strips, radii=3.0, colors=colors))
        self._rec.log(f"cameras/{camera}/pairing", rr.TextDocument("\n".join(lines),
                                                                   media_type=rr.MediaType.MARKDOWN))

    def stats(self) -> dict:
        return {"mode": self.config.mode, "logged": self.logged, "dropped": self.dropped,
                "errors": self.errors, "url": self.url, "grpc_url": self.grpc_url,
                "recording_id": self._recording_id if self._rec is not None else None}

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
        colors = [CLASS_COLORS[sock_class(s)] for s in socks]
        # one short label per sock, on its outline; the details are in the text panel
        rec.log(f"{base}/contours", rr.LineStrips2D([s["contour_px"] + s["contour_px"][:1] for s in socks],
                                                    radii=1.5, colors=colors, labels=[short_label(s) for s in socks],
                                                    show_labels=True))
        # last frame's pair links belong to other socks' ids: cleared with every new frame
        rec.log(f"{base}/pairs", rr.Clear(recursive=False))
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
                + [rr.AnnotationInfo(id=i + 1, label=short_label(s), color=CLASS_COLORS[sock_class(s)])
                   for i, s in enumerate(socks[:254])]))
            rec.log(f"{base}/masks", rr.SegmentationImage(labels, opacity=0.35, draw_order=DRAW_ORDER_MASKS))
        polys = [np.asarray(a.fit.polygon_px).tolist() for a in analyses
                 if a.fit is not None and a.fit.ok and a.fit.polygon_px is not None]
        rec.log(f"{base}/model", rr.LineStrips2D([p + p[:1] for p in polys], radii=1.0, colors=(255, 255, 255)))
        pts, ids, lcolors, vectors = [], [], [], []
        for s in socks:
            for name, lm in (s["landmarks"] or {}).items():
                if lm is None:
                    continue
                pts.append(lm["px"])
                ids.append(LANDMARK_IDS.get(name, 0))
                lcolors.append(LANDMARK_COLORS.get(name, (255, 255, 255)))
                vectors.append([40.0 * math.cos(lm["theta_rad"]), -40.0 * math.sin(lm["theta_rad"])])
        # markers without text: the annotation context names them (hover) and the legend explains
        rec.log(f"{base}/landmarks", rr.Points2D(pts, radii=6.0, colors=lcolors, class_ids=ids, show_labels=False))
        rec.log(f"{base}/approach", rr.Arrows2D(vectors=vectors, origins=pts, colors=lcolors))
        targets = item.grasps["targets"]
        rec.log(f"{base}/grasps", rr.Points2D([t["px"] for t in targets], radii=10.0,
                                              colors=[PRIMITIVE_COLORS[t["primitive"]] for t in targets],
                                              labels=[f"{t['primitive']} {t['sock_id'].rsplit('-', 1)[-1]}"
                                                      for t in targets], show_labels=False))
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
        rec.log(f"cameras/{cam}/classification", rr.TextDocument(socks_markdown(item.seq, socks),
                                                                 media_type=rr.MediaType.MARKDOWN))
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

