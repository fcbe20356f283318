"""The daemon on Zenoh: subscribers feed :class:`daemon.node.service.Daemon`, publishers carry results.

- Frames: a callback subscriber per image key that only swaps the camera's one-slot inbox
  (:meth:`Daemon.offer_frame`: O(1), no copy, no decoding), so the latest frame wins and the ones
  it replaced are counted as dropped; the worker thread does all the work. (A Zenoh
  ``RingChannel(1)`` keeps the latest frame the same way but cannot count what it replaced.)
- Camera infos: decoded in their callback (a few hundred bytes; microseconds).
- Requests: queryables whose callbacks put the query on a queue; a request thread answers them
  (replies with ``reply``; error replies ``{"code", "message"}`` with ``reply_err``).
- Results (perception and grasp JSON): publishers with congestion control BLOCK, priority
  DATA_HIGH, express. Image publishers (the simulator's camera, the benchmark) use DROP,
  DATA_LOW; :func:`shm_image_publisher` writes each frame into Zenoh shared memory.
- Received frames: Zenoh 1.10's implicit shared-memory transport already carries large
  payloads on loopback, but its Python ``ZBytes`` / ``ZShm`` expose no buffer, so the worker
  copies the frame once (``to_bytes``, ~0.5 ms for 3.7 MB, in the ``decode`` timing).
- Inventory sightings (pairing signatures, ~0.1 s a sock, once per ``inventory.add_interval_s``)
  are recorded on their own thread (:meth:`Daemon.run_inventory_worker`), latest frame wins.
- A liveliness token ``sockd/daemon/<id>/alive``.
- The C heap keeps what a frame freed for the next frame (:func:`retain_freed_memory`, glibc):
  without it each frame's large temporaries came back as fresh pages, ~3,500 page faults and
  5-8 ms of system CPU per one-sock frame.
"""

from __future__ import annotations

import logging
import queue
import threading
import time

from daemon.node.service import Daemon
from schemas import net
from schemas.net import image_publisher

log = logging.getLogger("sockd.zenoh")

#: glibc ``mallopt`` parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def retain_freed_memory(*, mmap_threshold_bytes: int = 32 * 1024 * 1024,
                        trim_threshold_bytes: int = 256 * 1024 * 1024) -> bool:
    """Let the C heap keep freed memory for reuse instead of handing it back to the kernel.

    glibc serves every allocation above its (adaptive, 128 KB at first) mmap threshold with a
    fresh ``mmap`` and returns the heap's free top above its trim threshold at once, so each
    frame's large temporaries (masks, Lab copies, score maps: a few MB each) came back as new
    zero-filled pages: about 3,500 minor page faults and 5-8 ms of system CPU per one-sock
    frame on this machine, measured with ``getrusage``. With arrays up to
    ``mmap_threshold_bytes`` (glibc's maximum, 32 MB) served from the heap and at most
    ``trim_threshold_bytes`` of free heap kept, a frame reuses the previous frame's pages
    (~50 faults a frame). Resident memory then stays at the peak of one frame's temporaries
    (tens of MB), which is what a steady stream of frames needs anyway.

    Process-wide; returns False (and changes nothing) where the C library has no ``mallopt``
    (not glibc).
    """
    import ctypes
    import ctypes.util

    if mmap_threshold_bytes <= 0 or trim_threshold_bytes <= 0:
        raise ValueError(f"thresholds must be > 0, got mmap {mmap_threshold_bytes}, "
                         f"trim {trim_threshold_bytes}")
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold_bytes)) == 1
    ok = mallopt(_M_TRIM_THRESHOLD, int(trim_threshold_bytes)) == 1 and ok
    return ok


def result_publisher(session, key: str):
    """A publisher for small results: BLOCK, high priority, express."""
    import zenoh

    return session.declare_publisher(key, encoding=zenoh.Encoding.APPLICATION_JSON,
                                     congestion_control=zenoh.CongestionControl.BLOCK,
                                     priority=zenoh.Priority.DATA_HIGH, express=True)


class ShmImagePublisher:
    """An image publisher that writes each frame into a Zenoh shared-memory buffer.

    On loopback the subscriber then maps that buffer: one copy in the publisher and none in
    transit (a plain ``put`` of bytes copies the frame into Zenoh and again into its implicit
    shared memory). Measured on the shared 2-core machine at load ~18, 3.7 MB frames: publish ->
    subscriber callback p50 0.95 ms against 1.9-4.5 ms, p95 1-3 ms against 9-14 ms. Remote
    links receive the bytes as usual. When the pool is exhausted (subscribers still hold old
    frames) the frame goes as a plain put (counted in ``fallbacks``). Same DROP / DATA_LOW
    settings as :func:`image_publisher`.
    """

    def __init__(self, session, key: str, *, pool_bytes: int = 64 * 1024 * 1024):
        from zenoh import shm

        if pool_bytes < 1:
            raise ValueError(f"pool_bytes must be >= 1, got {pool_bytes}")
        self.publisher = image_publisher(session, key)
        self._provider = shm.ShmProvider.default_backend(pool_bytes)
        self.fallbacks = 0

    @property
    def matching_status(self):
        return self.publisher.matching_status

    def put(self, payload) -> None:
        """Publish ``payload`` (bytes-like) through a shared-memory buffer."""
        import zenoh

        try:
            self._provider.garbage_collect()  # buffers every subscriber has dropped
            buffer = self._provider.alloc(len(payload))
        except zenoh.ZError:
            self.fallbacks += 1
            self.publisher.put(bytes(payload))
            return
        buffer[:] = payload
        self.publisher.put(buffer)

    def undeclare(self) -> None:
        self.publisher.undeclare()


def shm_image_publisher(session, key: str, *, pool_bytes: int = 64 * 1024 * 1024):
    """:class:`ShmImagePublisher`, or the plain :func:`image_publisher` where this Zenoh build or
    system offers no shared memory (logged once)."""
    import zenoh

    try:
        return ShmImagePublisher(session, key, pool_bytes=pool_bytes)
    except (ImportError, AttributeError, zenoh.ZError) as exc:
        log.warning("no Zenoh shared memory here (%s); images go as plain puts", exc)
        return image_publisher(session, key)


class ZenohTransport:
    """:class:`daemon.node.service.Transport` over a Zenoh session (one publisher per key, made lazily)."""

    def __init__(self, session):
        self.session = session
        self._publishers: dict[str, object] = {}
        self._lock = threading.Lock()

    def publish(self, key: str, payload: bytes) -> None:
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._publishers[key] = result_publisher(self.session, key)
        pub.put(payload)

    def close(self) -> None:
        with self._lock:
            for pub in self._publishers.values():
                pub.undeclare()
            self._publishers.clear()


class ZenohRunner:
    """Runs a :class:`Daemon` on an open Zenoh session until :meth:`stop`.

    ``start`` declares everything and starts the worker and request threads; ``stop`` joins them
    (bounded waits) and undeclares; the caller closes the session.
    """

    def __init__(self, daemon: Daemon, session):
        self.daemon = daemon
        self.session = session
        self.stop_event = threading.Event()
        self._requests: queue.Queue = queue.Queue(maxsize=256)
        self._declared: list = []
        self._threads: list[threading.Thread] = []
        self.token = None

    def start(self) -> "ZenohRunner":
        d = self.daemon
        if not retain_freed_memory():
            log.info("mallopt unavailable: freed frame memory goes back to the kernel (slower)")
        for key, (camera, kind) in d.frame_keys.items():
            def on_frame(sample, camera=camera, kind=kind):
                d.offer_frame(camera, kind, sample.payload)

            self._declared.append(self.session.declare_subscriber(key, on_frame))
        for key, camera in d.info_keys.items():
            def on_info(sample, camera=camera):
                d.handle_camera_info(camera, sample.payload)

            self._declared.append(self.session.declare_subscriber(key, on_info))
        for key in d.handlers:
            def on_query(query, key=key):
                try:
                    self._requests.put_nowait((key, query))
                except queue.Full:
                    query.reply_err(b'{"code":"E_BUSY","message":"too many requests waiting"}')
                    d.bad_input(None, "E_BUSY", f"{key}: request queue full")

            self._declared.append(self.session.declare_queryable(key, on_query))
        self.token = self.session.liveliness().declare_token(net.liveliness_key(d.config.daemon_id))
        self._threads = [threading.Thread(target=d.run_worker, args=(self.stop_event,), name="sockd-worker",
                                          daemon=True),
                         threading.Thread(target=self._serve_requests, name="sockd-requests", daemon=True)]
        if d.inventory is not None:
            # the signatures of a frame's socks (~0.1 s each) must not delay the next frame
            d.inventory_threaded = True
            self._threads.append(threading.Thread(target=d.run_inventory_worker, args=(self.stop_event,),
                                                  name="sockd-inventory", daemon=True))
        for t in self._threads:
            t.start()
        log.info("daemon %s up: %d camera(s), requests on %s", d.config.daemon_id, len(d.cameras),
                 ", ".join(sorted(d.handlers)))
        return self

    def _serve_requests(self) -> None:
        while not self.stop_event.is_set():
            try:
                key, query = self._requests.get(timeout=0.1)
            except queue.Empty:
                continue
            payload = query.payload.to_bytes() if query.payload is not None else None
            reply = self.daemon.handle_request(key, payload)
            try:
                if reply.ok:
                    query.reply(key, reply.payload)
                else:
                    query.reply_err(reply.payload)
            except Exception:
                log.exception("could not send the reply to %s", key)
            finally:
                query.drop()

    def stop(self, *, timeout_s: float = 1.0) -> None:
        self.daemon.request_stop()
        self.stop_event.set()
        deadline = time.monotonic() + timeout_s
        for t in self._threads:
            t.join(max(0.0, deadline - time.monotonic()))
            if t.is_alive():
                log.warning("thread %s still busy at shutdown; leaving it", t.name)
        if self.token is not None:
            self.token.undeclare()
        for entity in self._declared:
            entity.undeclare()
        self._declared.clear()
