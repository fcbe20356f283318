"""The daemon's event loop, independent of the network.

:class:`Daemon` receives three kinds of events: camera frames (raw or compressed CDR bytes),
camera infos and requests. A transport feeds them in and carries the outputs away; the real one is
:class:`daemon.node.zenoh_io.ZenohTransport`, tests use :class:`FakeTransport` and :meth:`Daemon.feed`.

Frames never do work where they arrive: :meth:`Daemon.offer_frame` only swaps the camera's one-slot
inbox (latest frame wins; a frame replaced before the worker took it is counted as dropped) and
wakes the worker. The worker (:meth:`Daemon.run_worker`, or :meth:`Daemon.process_pending` in
tests) decodes, runs the :class:`~daemon.node.pipeline.Perceiver` and publishes the perception and
grasp messages. Bad inputs are counted per reason and logged at most once per interval per reason;
an unexpected exception is logged with its traceback and the loop goes on.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from daemon.node.config import Config
from daemon.node.geometry import TableProjector
from daemon.node.pipeline import PERCEPTION_SCHEMA, CameraContext, FrameCancelled, FrameResult, Perceiver
from schemas import net, rosmsg

log = logging.getLogger("sockd.daemon")

GRASP_SCHEMA = "sockd.grasp/1"
STATUS_SCHEMA = "sockd.status/1"
REPLY_SCHEMA = "sockd.reply/1"

FRAME_RAW = "image"
#: error codes of requests that are malformed (counted as bad inputs), as opposed to valid
#: requests the daemon cannot serve now (no frame yet, no suitable sock, ...)
MALFORMED_REQUEST_CODES = frozenset({"E_BAD_JSON", "E_BAD_REQUEST", "E_TOO_LARGE", "E_UNKNOWN_REQUEST"})
FRAME_COMPRESSED = "compressed"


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


@dataclass
class FakeTransport:
    """Records everything published, for tests: ``published`` is a list of ``(key, dict)``."""

    published: list[tuple[str, dict]] = field(default_factory=list)

    def publish(self, key: str, payload: bytes) -> None:
        self.published.append((key, json.loads(payload)))

    def on(self, key: str) -> list[dict]:
        return [msg for k, msg in self.published if k == key]


@dataclass(frozen=True)
class Reply:
    """A request's reply: ``ok`` False means an error reply (payload ``{"code", "message"}``)."""

    ok: bool
    payload: bytes

    def json(self) -> dict:
        return json.loads(self.payload)


class RequestError(Exception):
    """Raised by a request handler: becomes the error reply ``{"code", "message"}``."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code
        self.message = message


def dumps(obj: Any) -> bytes:
    """JSON bytes; NaN/inf are refused (the wire carries null for unknown numbers)."""
    return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()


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
            net.REQUEST_PAIR_KEY: self._request_pair,
            net.REQUEST_FLIP_KEY: self._request_flip,
            net.REQUEST_FLATTEN_KEY: self._request_flatten,
            net.REQUEST_STATUS_KEY: self._request_status,
            net.INVENTORY_LIST_KEY: self._request_inventory_list,
            net.INVENTORY_CLEAR_KEY: self._request_inventory_clear,
        }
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
                "px_per_mm": px_per_mm,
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
                self.inventory.add(a.signature, camera=camera, px=s["centroid_px"],
                                   table_m=None if table is None else table[:2],
                                   inside_out=s["inside_out"], bunched=s["mode"] == "bunched" if s["mode"] else None,
                                   flat=None if s["mode"] is None else s["mode"] != "bunched",
                                   seen_s=message["received_ns"] / 1e9, mode=s["mode"],
                                   scale_calibrated=bool(message["calibrated"]))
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

    def _fields(self, body: dict, allowed: dict[str, tuple[type, ...]]) -> dict:
        unknown = sorted(set(body) - set(allowed))
        if unknown:
            raise RequestError("E_BAD_REQUEST", f"unknown field {unknown[0]!r}; allowed: {sorted(allowed)}")
        for name, types in allowed.items():
            if name in body and not isinstance(body[name], types) or (
                    name in body and isinstance(body[name], bool) and bool not in types):
                raise RequestError("E_BAD_REQUEST", f"field {name!r} must be "
                                   f"{' or '.join(t.__name__ for t in types)}, got {type(body[name]).__name__}")
        return body

    def _camera_name(self, body: dict) -> str:
        name = body.get("camera", self.config.cameras[0].name)
        if name not in self.cameras:
            raise RequestError("E_UNKNOWN_CAMERA", f"no camera {name!r}; configured: {sorted(self.cameras)}")
        return name

    def _latest(self, camera: str) -> tuple[dict, FrameResult]:
        with self._lock:
            state = self.cameras[camera]
            message, result = state.last_message, state.last_result
        if message is None or result is None:
            raise RequestError("E_NO_FRAME", f"camera {camera!r} has no processed frame yet")
        return message, result

    def _request_pair(self, body: dict) -> dict:
        body = self._fields(body, {"camera": (str,), "scope": (str,), "method": (str,)})
        scope = body.get("scope", "view")
        if scope not in ("view", "inventory"):
            raise RequestError("E_BAD_REQUEST", f"scope must be 'view' or 'inventory', got {scope!r}")
        method = body.get("method", "optimal")
        if method not in ("optimal", "greedy"):
            raise RequestError("E_BAD_REQUEST", f"method must be 'optimal' or 'greedy', got {method!r}")
        if "signature" in self.perceiver.degraded:
            raise RequestError("E_UNAVAILABLE", f"pairing is unavailable: {self.perceiver.degraded['signature']}")
        if scope == "view":
            camera = self._camera_name(body)
            message, result = self._latest(camera)
            # only flat, rightside-out socks have signatures that pair (paper Sec. V-D)
            socks = {s["id"]: s for s in message["socks"]}
            pairable = [a for a in result.analyses if is_pairable(socks[a.id])]
            self.perceiver.ensure_signatures(result, only=lambda a: is_pairable(socks[a.id]))
            ids = [a.id for a in pairable]
            signatures = [a.signature for a in pairable]
            modes = [socks[i]["mode"] for i in ids]
            origin = {"camera": camera, "frame_seq": message["seq"],
                      "unpairable": [a.id for a in result.analyses if not is_pairable(socks[a.id])]}
        else:
            inv = self._require_inventory()
            try:
                new_pairs = inv.match(method=method)
            except FileNotFoundError as exc:
                raise RequestError("E_UNAVAILABLE", f"inventory pairing needs the learned model: {exc}") from None
            waiting = [e["id"] for e in inventory_entries(inv, waiting_only=True)]
            pairs = [{"sock_ids": [p.sock_a, p.sock_b], "a": p.sock_a, "b": p.sock_b, "cost": _num(p.cost),
                      "confidence": _num(p.confidence)} for p in new_pairs]
            return {"request": "pair", "scope": "inventory", "camera": None, "frame_seq": None,
                    "method": method, "pairs": pairs, "strays": waiting,
                    "all_pairs": [[p.sock_a, p.sock_b] for p in inv.matches()]}
        pairs, strays = pair_socks(ids, signatures, method=method, modes=modes)
        if self.viz is not None:
            self.viz.log_pairs(camera=camera, seq=message["seq"], socks=message["socks"], pairs=pairs)
        return {"request": "pair", "scope": scope, **origin, "method": method, "pairs": pairs, "strays": strays}

    def _plan_request(self, body: dict, primitive: str) -> dict:
        import primitives

        body = self._fields(body, {"camera": (str,), "sock_id": (str,)})
        camera = self._camera_name(body)
        message, _ = self._latest(camera)
        socks = message["socks"]
        planner = primitives.plan_flip if primitive == "flip" else primitives.plan_flatten
        if "sock_id" in body:
            chosen = [s for s in socks if s["id"] == body["sock_id"]]
            if not chosen:
                raise RequestError("E_NO_SOCK", f"no sock {body['sock_id']!r} in camera {camera!r} frame "
                                   f"{message['seq']}; it has {[s['id'] for s in socks]}")
        else:
            chosen = sorted(socks, key=lambda s: suitability(s, primitive))
            if not chosen:
                raise RequestError("E_NO_SOCK", f"camera {camera!r} frame {message['seq']} shows no sock")
        errors = []
        for sock in chosen:
            try:
                plan = planner(sock)
                primitives.validate_plan(plan)
            except primitives.PlanError as exc:
                errors.append((sock["id"], exc))
                continue
            return {"request": primitive, "camera": camera, "frame_seq": message["seq"],
                    "sock_id": sock["id"], "plan": plan.to_json()}
        sock_id, exc = errors[0]
        raise RequestError(getattr(exc, "code", "E_PLAN"),
                           f"no {primitive} plan for {'sock ' + sock_id if 'sock_id' in body else 'any sock'}: "
                           f"{getattr(exc, 'message', str(exc))}")

    def _request_flip(self, body: dict) -> dict:
        return self._plan_request(body, "flip")

    def _request_flatten(self, body: dict) -> dict:
        return self._plan_request(body, "flatten")

    def _request_status(self, body: dict) -> dict:
        self._fields(body, {})
        return {"request": "status", **self.status()}

    def _require_inventory(self):
        if self.inventory is None:
            raise RequestError("E_UNAVAILABLE", "the inventory is switched off (inventory.enabled = false)")
        return self.inventory

    def _request_inventory_list(self, body: dict) -> dict:
        self._fields(body, {})
        inv = self._require_inventory()
        return {"request": "inventory/list", "socks": inventory_entries(inv)}

    def _request_inventory_clear(self, body: dict) -> dict:
        self._fields(body, {})
        inv = self._require_inventory()
        return {"request": "inventory/clear", "removed": int(inv.clear())}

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


# --------------------------------------------------------------------------------------------
# Pure helpers (used by the handlers; tested directly)


def is_pairable(sock: dict) -> bool:
    """A sock that is not known to be inside out or bunched (its signature can pair)."""
    return sock.get("inside_out") is not True and sock.get("mode") != "bunched"


def suitability(sock: dict, primitive: str) -> tuple:
    """Sort key: lower is a better sock for ``primitive`` (flip: inside-out, flatten: bunched)."""
    opening = (sock.get("landmarks") or {}).get("opening")
    has_target = opening is not None and opening.get("table_m") is not None
    if primitive == "flip":
        wanted = sock.get("inside_out") is True
        p = sock.get("inside_out_p")
    else:
        wanted = sock.get("mode") == "bunched"
        p = sock.get("bunched_p")
    return (not wanted, not has_target, -(p if p is not None else 0.0), sock["id"])


def pair_socks(ids: list[str], signatures: list, *, method: str = "optimal",
               modes: list | None = None) -> tuple[list[dict], list[str]]:
    """Match socks by their signatures; returns wire pairs and stray ids.

    Socks without a signature are strays. Fewer than two signatures: no pairs. ``modes``: each
    sock's perception ``mode`` (socks in different or unknown flat modes are costed with the
    learned cross-mode weights).
    """
    usable = [(i, s, m) for i, s, m in zip(ids, signatures, modes or [None] * len(ids))
              if s is not None]
    strays_no_sig = [i for i, s in zip(ids, signatures) if s is None]
    if len(usable) < 2:
        return [], strays_no_sig + [i for i, _, _ in usable]
    from daemon.perception.pairing.matching import match_socks

    options = learned_pairing(len(usable[0][1]))
    if options.get("cross_mode_weights") is not None:
        options["modes"] = [m for _, _, m in usable]
    matching = match_socks(np.stack([s for _, s, _ in usable]), method=method, **options)
    pairs = []
    for pair in matching.pairs:
        a, b = usable[int(pair.i)][0], usable[int(pair.j)][0]
        # "a"/"b" and "sock_ids" both: the simulator reads either form
        pairs.append({"sock_ids": [a, b], "a": a, "b": b, "cost": _num(pair.cost),
                      "confidence": _num(pair.confidence)})
    strays = strays_no_sig + [usable[int(i)][0] for i in matching.strays]
    return pairs, strays


def learned_pairing(signature_length: int) -> dict:
    """``match_socks`` options from the shipped pairing model (stray threshold, same- and
    cross-mode weights, calibrated intercept), or ``{}`` (plain chi2, everybody paired) when
    there is no model (logged once)."""
    from daemon.perception.pairing.modelfile import load_pairing_model
    from daemon.perception.pairing.signature import default_layout

    try:
        model = load_pairing_model()
    except (FileNotFoundError, ValueError) as exc:
        if not _warned.get("pairing_model"):
            log.warning("degraded: %s; pairing uses plain chi2 and pairs every sock", exc)
            _warned["pairing_model"] = True
        return {}
    layout = default_layout()
    if layout.length != signature_length:
        return {"stray_cost": float(model["stray_cost"])}
    return {"stray_cost": float(model["stray_cost"]), "cue_weights": model["cue_weights"],
            "layout": layout, "cross_mode_weights": model.get("cross_mode_cue_weights"),
            "confidence_intercept": model.get("confidence_intercept")}


_warned: dict[str, bool] = {}


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def inventory_entries(inventory, *, waiting_only: bool = False) -> list[dict]:
    """The inventory's socks as JSON (no signatures)."""
    out = []
    for r in inventory.list_socks(waiting_only=waiting_only):
        out.append({
            "id": int(r.id), "camera": r.camera,
            "table_m": None if r.table_m is None else [float(v) for v in r.table_m],
            "px": None if r.px is None else [float(v) for v in r.px],
            "first_seen_s": float(r.first_seen_s), "last_seen_s": float(r.last_seen_s),
            "n_sightings": int(r.n_sightings), "inside_out": r.inside_out, "bunched": r.bunched,
            "flat": r.flat, "mate_id": None if r.mate_id is None else int(r.mate_id),
            "pair_cost": _num(r.pair_cost) if r.pair_cost is not None else None,
            "pair_confidence": _num(r.pair_confidence) if r.pair_confidence is not None else None,
        })
    return out


def grasp_message(perception: dict) -> dict:
    """Grasp targets for the socks of one perception message (schema grasp.schema.json).

    Each sock with a landmark on the table gets one target: ``flip`` at the opening for an
    inside-out sock, ``flatten`` for a bunched one, else ``pick`` at the opening (or the toe,
    then the heel, whichever is known).
    """
    targets = []
    for sock in perception["socks"]:
        if sock.get("mode") == "bunched":
            primitive = "flatten"
        elif sock.get("inside_out") is True:
            primitive = "flip"
        else:
            primitive = "pick"
        for name in ("opening", "toe", "heel"):
            lm = (sock.get("landmarks") or {}).get(name)
            if lm is None or lm.get("table_m") is None:
                continue
            targets.append({
                "sock_id": sock["id"],
                "primitive": primitive,
                "landmark": name,
                "px": lm["px"],
                "pose_in_table": {"xyz_m": lm["table_m"], "yaw_rad": lm.get("yaw_table_rad")},
                "approach_theta_rad": lm["theta_rad"],
                "confidence": lm["confidence"],
            })
            break
    return {"schema": GRASP_SCHEMA, "camera": perception["camera"], "seq": perception["seq"],
            "stamp_ns": perception["stamp_ns"], "targets": targets}
