"""The daemon's event loop, independent of the network.

:class:`Daemon` receives three kinds of events: camera frames (raw or compressed CDR bytes),
camera infos and requests. A transport feeds them in and carries the outputs away; the real one is
:class:`daemon.node.zenoh_io.ZenohTransport`; tests record the outputs (``tests/daemon_fakes.py``)
and drive the loop with :meth:`Daemon.feed`. Requests go to the handlers of
:mod:`daemon.node.handlers`; the messages are typed in :mod:`daemon.node.messages`.

Frames never do work where they arrive: :meth:`Daemon.offer_frame` only swaps the camera's one-slot
inbox (latest frame wins; a frame replaced before the worker took it is counted as dropped) and
wakes the worker. The worker (:meth:`Daemon.run_worker`, or :meth:`Daemon.process_pending` in
tests) decodes, runs the :class:`~daemon.node.pipeline.Perceiver` and publishes the perception and
grasp messages. Bad inputs are counted per reason and logged at most once per interval per reason;
an unexpected exception is logged with its traceback and the loop goes on.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

from daemon.node.config import Config
from daemon.node.geometry import TableProjector
from daemon.node.handlers import HANDLERS
from daemon.node.messages import (
    MALFORMED_REQUEST_CODES,
    REPLY_SCHEMA,
    STATUS_SCHEMA,
    Reply,
    RequestError,
    dumps,
    grasp_message,
)
from daemon.node.pipeline import PERCEPTION_SCHEMA, CameraContext, FrameCancelled, FrameResult, Perceiver
from schemas import net, rosmsg

log = logging.getLogger("sockd.daemon")

FRAME_RAW = "image"
FRAME_COMPRESSED = "compressed"
#: perception sock entries kept per camera for ``sockd/inventory/gone`` (a few minutes of looks)
RECENT_SOCKS = 2000


def daemon_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("sockd")
    except PackageNotFoundError:
        return "unknown"


class Transport(Protocol):
    """Where the daemon's outputs go."""

    def publish(self, key: str, payload: bytes) -> None:
        """Publish a result (JSON bytes) on ``key`` (reliable, high priority)."""






class RateLimitedLog:
    """Logs each reason at most once per ``interval_s`` (with how many were suppressed)."""

    def __init__(self, logger: logging.Logger, *, interval_s: float, clock: Callable[[], float]):
        self._log = logger
        self._interval_s = interval_s
        self._clock = clock
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warning(self, reason: str, message: str) -> None:
        now = self._clock()
        last = self._last.get(reason)
        if last is not None and now - last < self._interval_s:
            self._suppressed[reason] = self._suppressed.get(reason, 0) + 1
            return
        more = self._suppressed.pop(reason, 0)
        self._last[reason] = now
        suffix = f" ({more} more of this kind since the last report)" if more else ""
        self._log.warning("bad input %s: %s%s", reason, message, suffix)


@dataclass
class _Inbox:
    """One camera's one-slot inbox: the latest frame not yet taken by the worker."""

    frame: tuple[str, Any, int] | None = None  # (kind, payload, received_ns)
    received: int = 0
    dropped: int = 0


@dataclass
class CameraState:
    name: str
    info: rosmsg.CameraInfo | None = None
    projector: TableProjector | None = None
    processed: int = 0
    bad: int = 0
    seq: int = 0
    last_frame_monotonic_s: float | None = None
    last_processed_monotonic_s: float | None = None
    last_latency_ms: float | None = None
    last_result: FrameResult | None = None
    last_message: dict | None = None
    last_image_size: tuple[int, int] | None = None
    last_inventory_s: float | None = None
    #: perception sock entries of recent frames by id (bounded), to place the socks a robot
    #: reports gone (``handlers.request_inventory_gone``)
    recent_socks: OrderedDict = field(default_factory=OrderedDict)
    #: perception sock id -> the inventory entry its sighting went to (bounded like recent_socks)
    entry_of: OrderedDict = field(default_factory=OrderedDict)
    #: inventory id -> (table xy where a flip plan lays the sock, plan time): its next sighting
    #: there is that sock, though it lies elsewhere and shows its other face now
    moving: dict = field(default_factory=dict)


class Daemon:
    """The sockd event loop.

    Parameters
    ----------
    config : Config
    perceiver : Perceiver (real or with fake stages)
    transport : where results go (:class:`Transport`)
    inventory : optional ``daemon.node.inventory.Inventory``
    viz : optional ``daemon.node.viz.Viz`` (``submit`` never blocks)
    clock : monotonic seconds (injectable for tests)
    """

    def __init__(self, config: Config, perceiver: Perceiver, transport: Transport, *,
                 inventory=None, viz=None, clock: Callable[[], float] = time.monotonic):
        self.config = config
        self.perceiver = perceiver
        self.transport = transport
        self.inventory = inventory
        self.viz = viz
        self.clock = clock
        self.started_s = clock()
        self.version = daemon_version()
        self._lock = threading.Lock()
        self._wake = threading.Event()
        #: set by :meth:`request_stop`: the frame in progress is abandoned at its next stage
        self._stopping = threading.Event()
        self._inbox = {cam.name: _Inbox() for cam in config.cameras}
        self.cameras = {cam.name: CameraState(cam.name) for cam in config.cameras}
        self.bad_inputs: dict[str, int] = {}
        self.internal_errors = 0
        #: the inventory's sightings go to :meth:`run_inventory_worker` (True) or are recorded on
        #: the frame worker right after the frame is published (False: tests, :meth:`feed`)
        self.inventory_threaded = False
        self._sightings: dict[str, tuple[FrameResult, dict] | None] = {}
        self._sightings_wake = threading.Event()
        self.sightings_recorded = 0
        self.sightings_replaced = 0
        self.last_sightings_ms: float | None = None
        self.requests_handled = 0
        self.request_errors = 0
        self._bad_log = RateLimitedLog(log, interval_s=config.limits.bad_input_log_interval_s, clock=clock)
        self.handlers: dict[str, Callable[[dict], dict]] = {
            key: functools.partial(handler, self) for key, handler in HANDLERS.items()}
        # camera keys -> (camera, kind) for transports that subscribe by key
        self.frame_keys: dict[str, tuple[str, str]] = {}
        self.info_keys: dict[str, str] = {}
        for cam in config.cameras:
            self.frame_keys[cam.image_key] = (cam.name, FRAME_RAW)
            self.frame_keys[cam.compressed_key] = (cam.name, FRAME_COMPRESSED)
            self.info_keys[cam.info_key] = cam.name

    # ---------------------------------------------------------------------------------------
    # Inputs (cheap: safe to call from a transport's callback thread)

    def offer_frame(self, camera: str, kind: str, payload: Any, *, received_ns: int | None = None) -> None:
        """Put a frame in the camera's inbox (replacing, and counting as dropped, an untaken one).

        ``payload`` is bytes, or any object with ``to_bytes()`` (a Zenoh ZBytes: copied in the
        worker, not here).
        """
        received_ns = time.time_ns() if received_ns is None else received_ns
        with self._lock:
            box = self._inbox[camera]
            if box.frame is not None:
                box.dropped += 1
            box.frame = (kind, payload, received_ns)
            box.received += 1
        self._wake.set()

    def bad_input(self, camera: str | None, code: str, message: str, *, frame_refused: bool = False) -> None:
        """Count and (rate-limited) log a bad input; ``camera`` None for requests.

        ``frame_refused``: the input was a frame that is not processed (counted in the camera's
        ``bad`` frames, so that received = processed + dropped + bad).
        """
        with self._lock:
            self.bad_inputs[code] = self.bad_inputs.get(code, 0) + 1
            if camera is not None and frame_refused:
                self.cameras[camera].bad += 1
        self._bad_log.warning(code, f"{camera or 'request'}: {message}")

    def handle_camera_info(self, camera: str, payload: Any) -> None:
        """Decode a CameraInfo and (re)build that camera's table projection. Cheap."""
        data = payload.to_bytes() if hasattr(payload, "to_bytes") else payload
        try:
            info = rosmsg.decode_camera_info(data)
        except rosmsg.BadMessage as exc:
            self.bad_input(camera, exc.code, f"camera_info: {exc}")
            return
        pose = self.config.camera(camera).pose
        projector = TableProjector.from_pose(info.k, xyz_m=pose.xyz_m, rpy_rad=pose.rpy_rad, d=info.d)
        state = self.cameras[camera]
        if state.info is None:
            log.info("camera %s: camera info %dx%d, fx=%.1f px, %.3f px/mm at the table", camera,
                     info.width_px, info.height_px, info.fx_px, projector.px_per_mm())
        state.info, state.projector = info, projector

    # ---------------------------------------------------------------------------------------
    # The worker

    def _take(self) -> list[tuple[str, str, Any, int]]:
        taken = []
        now = self.clock()
        min_period_s = 1.0 / self.config.limits.max_frame_rate_hz if self.config.limits.max_frame_rate_hz else 0.0
        with self._lock:
            for name, box in self._inbox.items():
                if box.frame is None:
                    continue
                last = self.cameras[name].last_processed_monotonic_s
                if min_period_s and last is not None and now - last < min_period_s:
                    continue  # rate limit: the frame waits (and may be replaced)
                kind, payload, received_ns = box.frame
                box.frame = None
                taken.append((name, kind, payload, received_ns))
            self._wake.clear()
        return taken

    def process_pending(self) -> int:
        """Process the frame waiting in each camera's inbox; returns how many were processed."""
        n = 0
        for camera, kind, payload, received_ns in self._take():
            if self._process_frame(camera, kind, payload, received_ns):
                n += 1
        return n

    def request_stop(self) -> None:
        """Abandon the frame in progress at its next stage and wake the worker (shutdown)."""
        self._stopping.set()
        self._wake.set()

    def run_worker(self, stop: threading.Event, *, idle_wait_s: float = 0.05) -> None:
        """Process frames until ``stop`` is set (run this on its own thread)."""
        while not stop.is_set():
            try:
                n = self.process_pending()
            except Exception:
                # _process_frame guards the pipeline; this catches the rest so the worker never dies
                self.internal_errors += 1
                log.exception("the frame worker failed; it goes on")
                n = 0
            if n == 0:
                self._wake.wait(idle_wait_s)

    def _process_frame(self, camera: str, kind: str, payload: Any, received_ns: int) -> bool:
        state = self.cameras[camera]
        t_start, c_start = time.perf_counter(), time.thread_time()
        start_ns = time.time_ns()
        try:
            data = payload.to_bytes() if hasattr(payload, "to_bytes") else payload
            frame = (rosmsg.decode_image(data) if kind == FRAME_RAW else rosmsg.decode_compressed_image(data))
        except rosmsg.BadMessage as exc:
            self.bad_input(camera, exc.code, str(exc), frame_refused=True)
            return False
        decode_ms = (time.perf_counter() - t_start) * 1e3
        decode_cpu_ms = (time.thread_time() - c_start) * 1e3
        height, width = frame.rgb.shape[:2]
        if state.info is not None and (state.info.width_px, state.info.height_px) != (width, height):
            self.bad_input(camera, "E_INFO_MISMATCH",
                           f"frame is {width}x{height} but camera_info says "
                           f"{state.info.width_px}x{state.info.height_px}; table positions are null")
            projector = None
        else:
            projector = state.projector
        px_per_mm = self.config.camera(camera).fallback_px_per_mm
        if projector is not None:
            try:
                px_per_mm = projector.px_per_mm()
            except ValueError:
                projector = None
        ctx = CameraContext(name=camera, px_per_mm=px_per_mm, projector=projector)
        seq = state.seq
        state.seq += 1
        try:
            result = self.perceiver.process(frame.rgb, camera=ctx, seq=seq, cancelled=self._stopping.is_set)
            t_message, c_message = time.perf_counter(), time.thread_time()
            message = {
                "schema": PERCEPTION_SCHEMA,
                "camera": camera,
                "seq": seq,
                "stamp_ns": frame.stamp_ns,
                "received_ns": received_ns,
                "frame_id": frame.frame_id,
                "image_size": [width, height],
                "px_per_mm": result.px_per_mm,
                "px_per_mm_sd": result.scale.sd_px_per_mm,
                "scale_source": result.scale.source,
                "calibrated": projector is not None,
                "socks": result.socks,
                "timings_ms": {"queue": round(max(0.0, (start_ns - received_ns) / 1e6), 3),
                               "decode": round(decode_ms, 3), **result.timings_ms},
                "cpu_ms": {"decode": round(decode_cpu_ms, 3), **result.cpu_ms},
            }
            grasps = grasp_message(message)
            # building the two messages (the JSON encoding and the put count as transport)
            message["timings_ms"]["message"] = round((time.perf_counter() - t_message) * 1e3, 3)
            message["cpu_ms"]["message"] = round((time.thread_time() - c_message) * 1e3, 3)
            # the request handlers see this frame before anyone is told about it, so a request
            # sent on receipt of the perception message is answered from this frame
            with self._lock:
                state.processed += 1
                state.last_result = result
                state.last_message = message
                for s in message["socks"]:
                    state.recent_socks[s["id"]] = s
                while len(state.recent_socks) > RECENT_SOCKS:
                    state.recent_socks.popitem(last=False)
                state.last_image_size = (width, height)
                state.last_frame_monotonic_s = self.clock()
                state.last_processed_monotonic_s = state.last_frame_monotonic_s
                state.last_latency_ms = round((time.time_ns() - received_ns) / 1e6, 3)
            self.transport.publish(net.perception_key(camera), dumps(message))
            self.transport.publish(net.grasp_key(camera), dumps(grasps))
        except FrameCancelled:
            log.info("camera %s frame %d abandoned: shutting down", camera, seq)
            return False
        except Exception:
            self.internal_errors += 1
            log.exception("camera %s frame %d: the pipeline failed; the daemon goes on", camera, seq)
            return False
        if self.viz is not None:
            self.viz.submit(camera=camera, seq=seq, rgb=frame.rgb, result=result, message=message,
                            grasps=grasps)
        if self.inventory is not None:
            self._offer_sightings(state, result, message)
        return True

    # ---------------------------------------------------------------------------------------
    # The inventory (its signatures cost ~0.1 s a sock: off the frame worker when threaded)

    def _offer_sightings(self, state: CameraState, result: FrameResult, message: dict) -> None:
        """Hand a frame's socks to the inventory, at most once per ``inventory.add_interval_s``.

        With :attr:`inventory_threaded` (set by the Zenoh runner, which runs
        :meth:`run_inventory_worker`) the frame goes into a one-slot box per camera and the
        frame worker moves on; a frame still waiting there when the next one comes is replaced
        (latest wins, counted in ``status.inventory.sightings_replaced``). Otherwise (tests,
        :meth:`feed`) it is recorded here, at once.
        """
        now = self.clock()
        if state.last_inventory_s is not None and now - state.last_inventory_s < self.config.inventory.add_interval_s:
            return
        state.last_inventory_s = now
        if not self.inventory_threaded:
            self._record_sightings(state.name, result, message)
            return
        with self._lock:
            if self._sightings.get(state.name) is not None:
                self.sightings_replaced += 1
            self._sightings[state.name] = (result, message)
        self._sightings_wake.set()

    def record_pending_sightings(self) -> int:
        """Record the frames waiting for the inventory; returns how many frames were recorded."""
        with self._lock:
            pending = [(name, item) for name, item in self._sightings.items() if item is not None]
            for name, _ in pending:
                self._sightings[name] = None
            self._sightings_wake.clear()
        for name, (result, message) in pending:
            self._record_sightings(name, result, message)
        return len(pending)

    def run_inventory_worker(self, stop: threading.Event, *, idle_wait_s: float = 0.05) -> None:
        """Record sightings handed over by the frame worker until ``stop`` is set (own thread)."""
        while not stop.is_set():
            try:
                n = self.record_pending_sightings()
            except Exception:
                with self._lock:
                    self.internal_errors += 1
                log.exception("the inventory worker failed; it goes on")
                n = 0
            if n == 0:
                self._sightings_wake.wait(idle_wait_s)

    def _record_sightings(self, camera: str, result: FrameResult, message: dict) -> None:
        """Add one frame's socks (with their pairing signatures) to the inventory."""
        t0 = time.perf_counter()
        socks = {s["id"]: s for s in message["socks"]}
        for a in result.analyses:
            if self._stopping.is_set():
                # shutting down: the inventory closes next (the rest of the frame is not stored)
                log.info("camera %s: inventory sightings of frame %s abandoned: shutting down",
                         camera, message["seq"])
                return
            self.perceiver.ensure_signatures(result, only=lambda x, a=a: x is a)
            if a.signature is None:
                continue
            s = socks[a.id]
            table = s["centroid_table_m"]
            try:
                # seen when the frame arrived, however long the inventory thread took to get here
                moved = self.moved_entry(camera, table) if self.cameras[camera].moving else None
                sighting = self.inventory.add(a.signature, camera=camera, px=s["centroid_px"],
                                   table_m=None if table is None else table[:2],
                                   inside_out=s["inside_out"], bunched=s["mode"] == "bunched" if s["mode"] else None,
                                   flat=None if s["mode"] is None else s["mode"] != "bunched",
                                   seen_s=message["received_ns"] / 1e9, mode=s["mode"],
                                   scale_calibrated=bool(message["calibrated"]),
                                   **({} if moved is None else {"sock_id": moved}))
                with self._lock:
                    entries = self.cameras[camera].entry_of
                    entries[a.id] = sighting.sock_id
                    while len(entries) > RECENT_SOCKS:
                        entries.popitem(last=False)
            except ValueError as exc:
                # e.g. a signature of another length than the inventory's: say so, keep going
                self.bad_input(camera, "E_INVENTORY", f"sock {a.id} not stored: {exc}")
        with self._lock:
            self.sightings_recorded += 1
            self.last_sightings_ms = round((time.perf_counter() - t0) * 1e3, 3)

    # ---------------------------------------------------------------------------------------
    # Requests

    def handle_request(self, key: str, payload: bytes | None) -> Reply:
        """Answer one request; never raises. Invalid requests get an error reply."""
        try:
            handler = self.handlers.get(key)
            if handler is None:
                raise RequestError("E_UNKNOWN_REQUEST", f"no request {key!r}; known: {sorted(self.handlers)}")
            data = b"" if payload is None else bytes(payload)
            if len(data) > self.config.limits.max_request_bytes:
                raise RequestError("E_TOO_LARGE", f"request has {len(data)} bytes, at most "
                                   f"{self.config.limits.max_request_bytes} are accepted")
            if data.strip():
                try:
                    body = json.loads(data)
                except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                    raise RequestError("E_BAD_JSON", f"request is not valid JSON ({exc})") from None
            else:
                body = {}
            if not isinstance(body, dict):
                raise RequestError("E_BAD_REQUEST", f"request must be a JSON object, got {type(body).__name__}")
            reply = handler(body)
            self.requests_handled += 1
            return Reply(True, dumps({"schema": REPLY_SCHEMA, **reply}))
        except RequestError as exc:
            self.request_errors += 1
            if exc.code in MALFORMED_REQUEST_CODES:
                self.bad_input(None, exc.code, f"{key}: {exc.message}")
            else:
                log.info("request %s refused: %s %s", key, exc.code, exc.message)
            return Reply(False, dumps({"code": exc.code, "message": exc.message}))
        except Exception as exc:
            self.internal_errors += 1
            self.request_errors += 1
            log.exception("request %s failed; the daemon goes on", key)
            return Reply(False, dumps({"code": "E_INTERNAL", "message": f"{type(exc).__name__}: {exc}"}))



    def camera_name(self, body: dict) -> str:
        """The camera a request names (the first configured one by default)."""
        name = body.get("camera", self.config.cameras[0].name)
        if name not in self.cameras:
            raise RequestError("E_UNKNOWN_CAMERA", f"no camera {name!r}; configured: {sorted(self.cameras)}")
        return name

    def recent_sock(self, camera: str, sock_id: str) -> tuple[dict | None, int | None]:
        """A perception sock entry of one of the camera's recent frames, by id, and the inventory
        entry its sighting went to (None when that frame was not recorded)."""
        with self._lock:
            state = self.cameras[camera]
            return state.recent_socks.get(sock_id), state.entry_of.get(sock_id)

    def expect_move(self, camera: str, sock: dict, plan) -> None:
        """Remember where a flip lays the sock's inventory entry (between where its opening and
        its toe land), so that its next sighting there is not a new sock."""
        if self.inventory is None or sock["centroid_table_m"] is None:
            return
        entry = self.inventory.find(camera=camera, table_m=sock["centroid_table_m"][:2], px=sock["centroid_px"])
        if entry is None:
            return
        ends = [plan.find(label).xyz_m[:2] for label in ("lay_start", "lay_end")]
        dest = (float((ends[0][0] + ends[1][0]) / 2), float((ends[0][1] + ends[1][1]) / 2))
        log.info("inventory: sock %d (%s) is being flipped; expected next at (%.3f, %.3f) m",
                 entry, sock["id"], *dest)
        with self._lock:
            self.cameras[camera].moving[entry] = (dest, self.clock())

    def moved_entry(self, camera: str, table_m) -> int | None:
        """The inventory entry a flip was laying at ``table_m`` (within the resight radius), taken."""
        if table_m is None:
            return None
        radius_m = self.inventory.resight.radius_m
        with self._lock:
            moving = self.cameras[camera].moving
            near = sorted((math.dist(xy, table_m[:2]), entry) for entry, (xy, _) in moving.items()
                          if math.dist(xy, table_m[:2]) <= radius_m)
            if not near:
                return None
            del moving[near[0][1]]
            return near[0][1]

    def latest(self, camera: str) -> tuple[dict, FrameResult]:
        """The last perception message of ``camera`` and its frame result."""
        with self._lock:
            state = self.cameras[camera]
            message, result = state.last_message, state.last_result
        if message is None or result is None:
            raise RequestError("E_NO_FRAME", f"camera {camera!r} has no processed frame yet")
        return message, result

    # ---------------------------------------------------------------------------------------
    # Status

    def status(self) -> dict:
        now = self.clock()
        # outside self._lock: the inventory may be inside a transaction of the inventory worker
        inventory_socks = None if self.inventory is None else len(self.inventory)
        with self._lock:
            cams = {}
            for name, st in self.cameras.items():
                box = self._inbox[name]
                age = None if st.last_frame_monotonic_s is None else round(now - st.last_frame_monotonic_s, 3)
                cams[name] = {
                    "received": box.received, "processed": st.processed, "dropped": box.dropped,
                    "bad": st.bad, "last_frame_age_s": age,
                    "stale": age is None or age > self.config.limits.stale_after_s,
                    "camera_info": st.info is not None,
                    "last_latency_ms": st.last_latency_ms,
                    "last_seq": None if st.last_message is None else st.last_message["seq"],
                }
            totals = {k: sum(c[k] for c in cams.values()) for k in ("received", "processed", "dropped", "bad")}
            return {
                "schema": STATUS_SCHEMA,
                "daemon_id": self.config.daemon_id,
                "version": self.version,
                "uptime_s": round(now - self.started_s, 3),
                "frames": totals,
                "bad_inputs": dict(self.bad_inputs),
                "cameras": cams,
                "requests": {"handled": self.requests_handled, "errors": self.request_errors},
                "internal_errors": self.internal_errors,
                "degraded": dict(self.perceiver.degraded),
                "viz": None if self.viz is None else self.viz.stats(),
                "inventory": {"enabled": self.inventory is not None,
                              "socks": inventory_socks,
                              "session_id": None if self.inventory is None else self.inventory.session_id,
                              "path": None if self.inventory is None else str(self.inventory.path),
                              "threaded": self.inventory_threaded,
                              "sightings_recorded": self.sightings_recorded,
                              "sightings_replaced": self.sightings_replaced,
                              "sightings_waiting": sum(v is not None for v in self._sightings.values()),
                              "last_sightings_ms": self.last_sightings_ms},
            }

    # ---------------------------------------------------------------------------------------
    # Test driver

    def feed(self, events: Iterable[tuple]) -> list[Reply]:
        """Run a list of events synchronously (dora-rs style), for tests.

        Events: ``("frame", camera, kind, bytes)`` (offered to the inbox), ``("info", camera,
        bytes)``, ``("request", key, bytes|None)``, ``("tick",)`` (process what is pending).
        Frames are processed at the next tick or request, so several frames before a tick
        exercise latest-frame-wins. Returns the replies in order.
        """
        replies = []
        for ev in events:
            kind = ev[0]
            if kind == "frame":
                self.offer_frame(ev[1], ev[2], ev[3])
            elif kind == "info":
                self.handle_camera_info(ev[1], ev[2])
            elif kind == "request":
                self.process_pending()
                replies.append(self.handle_request(ev[1], ev[2]))
            elif kind == "tick":
                self.process_pending()
            else:
                raise ValueError(f"unknown event kind {kind!r}; use frame, info, request or tick")
        self.process_pending()
        return replies
