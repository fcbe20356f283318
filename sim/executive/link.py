"""The executive's Zenoh I/O: the camera it publishes, the perception it reads, the requests it sends.

Everything the executive says to or hears from the daemon passes through :class:`DaemonLink`; the
policy (:mod:`sim.executive.loop`) is given a link and never touches a session, so it can be
driven by a scripted link in tests.
"""

from __future__ import annotations

import json
import logging
import threading
import time

import numpy as np

from schemas import net, rosmsg

log = logging.getLogger("sockd.sim")


class CameraStream:
    """Publishes the current frame (CDR Image) and its CameraInfo on a thread: once as soon as it is
    shown, then again every ``1 / rate_hz`` seconds until :meth:`pause` (the executive pauses the
    camera once the daemon has perceived the frame, and shows the next one when it looks again;
    every duplicate costs the daemon a full pass on a machine it shares with the simulator)."""

    def __init__(self, session, *, camera: str, k: np.ndarray, rate_hz: float):
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self._image_pub = net.image_publisher(session, net.camera_image_key(camera))
        self._info_pub = session.declare_publisher(net.camera_info_key(camera))
        self.camera = camera
        self.k = np.asarray(k, dtype=np.float64)
        self.period_s = 1.0 / float(rate_hz)
        self._lock = threading.Lock()
        self._frame: tuple[bytes, bytes] | None = None
        self._paused = True
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.published = 0
        self._thread = threading.Thread(target=self._loop, name="sockd-sim-camera", daemon=True)
        self._thread.start()

    def show(self, rgb: np.ndarray, *, stamp_ns: int) -> None:
        """Make ``rgb`` the frame being published (sent at once, then at the rate)."""
        h, w = rgb.shape[:2]
        image = rosmsg.encode_image(rgb, stamp_ns=stamp_ns, frame_id=self.camera)
        info = rosmsg.encode_camera_info(width_px=w, height_px=h, k=self.k, stamp_ns=stamp_ns,
                                         frame_id=self.camera)
        with self._lock:
            self._frame = (image, info)
            self._paused = False
        self._wake.set()

    def pause(self) -> None:
        with self._lock:
            self._paused = True

    def _loop(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                frame = None if self._paused else self._frame
            if frame is not None:
                self._info_pub.put(frame[1])
                self._image_pub.put(frame[0])
                self.published += 1
            self._wake.wait(self.period_s)
            self._wake.clear()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=2.0)
        self._image_pub.undeclare()
        self._info_pub.undeclare()


class PerceptionInbox:
    """Keeps the daemon's recent perception messages, by seq, and wakes waiters."""

    def __init__(self, session, *, camera: str, keep: int = 32):
        self._cond = threading.Condition()
        self._by_seq: dict[int, dict] = {}
        self.latest: dict | None = None
        self._keep = keep
        self._sub = session.declare_subscriber(net.perception_key(camera), self._on_sample)

    def _on_sample(self, sample) -> None:
        try:
            msg = json.loads(sample.payload.to_bytes())
        except ValueError as exc:
            log.warning("perception message is not JSON (%s); ignored", exc)
            return
        with self._cond:
            self._by_seq[int(msg.get("seq", -1))] = msg
            if len(self._by_seq) > self._keep:
                del self._by_seq[min(self._by_seq)]
            self.latest = msg
            self._cond.notify_all()

    def wait_newer(self, stamp_ns: int, *, timeout_s: float) -> dict | None:
        """The first message about a frame stamped ``stamp_ns`` or later, or None on timeout.

        A message the daemon marks ``"calibrated": false`` (it saw the image before its camera
        info, so no table points) is skipped: the camera re-sends the frame.
        """
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                if (self.latest is not None and int(self.latest.get("stamp_ns", -1)) >= stamp_ns
                        and self.latest.get("calibrated") is not False):
                    return self.latest
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def by_seq(self, seq) -> dict | None:
        with self._cond:
            return self._by_seq.get(seq)

    def close(self) -> None:
        self._sub.undeclare()


class DaemonLink:
    """The daemon as the executive reaches it over one open Zenoh session."""

    def __init__(self, session):
        self.session = session

    def camera_stream(self, *, camera: str, k: np.ndarray, rate_hz: float) -> CameraStream:
        return CameraStream(self.session, camera=camera, k=k, rate_hz=rate_hz)

    def perception_inbox(self, *, camera: str) -> PerceptionInbox:
        return PerceptionInbox(self.session, camera=camera)

    def request(self, key: str, body: dict, *, timeout_s: float) -> tuple[bool, dict] | None:
        """One query; ``(ok, reply JSON)`` of the first reply, None when nobody answered."""
        return _first_reply(self.session, key, body, timeout_s=timeout_s)


def _first_reply(session, key: str, body: dict, *, timeout_s: float) -> tuple[bool, dict] | None:
    for reply in session.get(key, payload=json.dumps(body).encode(), timeout=timeout_s):
        if reply.ok is not None:
            raw, ok = reply.ok.payload.to_bytes(), True
        else:
            raw, ok = reply.err.payload.to_bytes(), False
        try:
            return ok, json.loads(raw)
        except ValueError:
            return ok, {"code": "E_NOT_JSON", "message": raw.decode(errors="replace")[:200]}
    return None

