"""``sockd record``: write the daemon's camera streams from Zenoh into a ROS 2 bag (MCAP).

Subscribes the image, compressed image and camera-info keys of the named cameras and writes every
message, as the raw CDR it arrived in, with its receive time as the bag's log time. SIGINT or
SIGTERM (or ``--duration``) stops it; the bag is always closed, so rosbags and ``ros2 bag`` read it.
"""

from __future__ import annotations

import logging
import queue
import shutil
import sys
import threading
import time
from pathlib import Path

HELP = "record the camera streams from Zenoh into a ROS 2 bag (rosbag2, MCAP storage)"

log = logging.getLogger("sockd.record")


#: say so when nothing has arrived after this long
SILENT_WARN_S = 3.0


def configure_parser(parser) -> None:
    from daemon.cli.zenoh_args import add_zenoh_arguments, positive_seconds

    parser.add_argument("--out", required=True, type=Path, metavar="RUN.mcap",
                        help="bag folder to create (must not exist); it holds metadata.yaml and the .mcap file")
    parser.add_argument("--camera", action="append", default=None, metavar="NAME",
                        help="camera to record, repeatable (default: every configured camera)")
    parser.add_argument("--duration", type=positive_seconds, default=None, metavar="S",
                        help="stop after S seconds (default: until SIGINT/SIGTERM)")
    parser.add_argument("--queue-mb", type=float, default=512.0, metavar="MB",
                        help="megabytes of messages buffered between Zenoh and the disk before new ones "
                             "are dropped (default: 512, about 140 raw 1280x960 frames)")
    add_zenoh_arguments(parser)


class _Recording:
    """Zenoh subscribers feeding a queue bounded in bytes; one thread writes it into the bag."""

    def __init__(self, recorder, *, queue_bytes: int):
        self.recorder = recorder
        self.queue: queue.Queue = queue.Queue()  # bounded by _queued_bytes, so put never blocks
        self.queue_bytes = queue_bytes
        self._queued_bytes = 0
        self._lock = threading.Lock()
        self.received = 0
        self.dropped = 0
        self.written = 0
        self.write_error: BaseException | None = None
        self._thread = threading.Thread(target=self._drain, name="bag-writer", daemon=True)
        self._thread.start()

    def on_sample(self, sample) -> None:
        # runs in a Zenoh thread: copy the bytes and hand them over, never touch the disk here
        t_ns = time.time_ns()
        data = sample.payload.to_bytes()
        with self._lock:
            self.received += 1
            if self.write_error is not None or self._queued_bytes + len(data) > self.queue_bytes:
                self.dropped += 1
                return
            self._queued_bytes += len(data)
            self.queue.put_nowait((str(sample.key_expr), data, t_ns))

    def _drain(self) -> None:
        while True:
            item = self.queue.get()
            if item is None:
                return
            key, cdr, t_ns = item
            with self._lock:
                self._queued_bytes -= len(cdr)
            try:
                self.recorder.write_key(key, cdr, t_ns=t_ns)
            except (OSError, RuntimeError, KeyError, ValueError) as exc:
                self.write_error = exc
                log.error("cannot write to bag %s: %s", self.recorder.path, exc)
                return
            self.written += 1

    def finish(self, *, timeout_s: float = 30.0) -> None:
        """Write what is queued, then stop the writer thread."""
        self.queue.put(None)
        self._thread.join(timeout=timeout_s)
        if self._thread.is_alive():
            log.error("bag writer did not finish within %.0f s", timeout_s)


def run(args) -> int:
    import zenoh

    from schemas.bag import BagError, BagRecorder, camera_streams, config_camera_keys
    from daemon.cli.zenoh_args import SignalStop, connect_endpoints, load_daemon_config, zenoh_config_from_args

    if args.queue_mb <= 0:
        print(f"sockd record: error: --queue-mb must be > 0, got {args.queue_mb}", file=sys.stderr)
        return 2
    try:
        config = load_daemon_config(args)
        cameras = args.camera or [c.name for c in config.cameras]
        conf = zenoh_config_from_args(args, network=config.network)
        recorder = BagRecorder(args.out, camera_streams(cameras, camera_keys=config_camera_keys(config)))
    except (BagError, ValueError) as exc:
        print(f"sockd record: error: {exc}", file=sys.stderr)
        return 2

    recording = _Recording(recorder, queue_bytes=int(args.queue_mb * 1e6))
    subscribers = []
    try:
        with SignalStop() as stop, zenoh.open(conf) as session:
            try:
                for key in recorder.keys:
                    subscribers.append(session.declare_subscriber(key, recording.on_sample))
                log.info("recording %s from %s into %s", ", ".join(cameras),
                         ", ".join(recorder.keys), args.out)
                print(f"sockd record: recording into {args.out} (Ctrl-C to stop)", file=sys.stderr,
                      flush=True)
                t0 = time.monotonic()
                deadline = None if args.duration is None else t0 + args.duration
                warned = False
                while not stop.is_set() and recording.write_error is None:
                    if not warned and recording.received == 0 and time.monotonic() - t0 > SILENT_WARN_S:
                        warned = True
                        print(f"sockd record: no messages yet on {', '.join(recorder.keys)} after "
                              f"{SILENT_WARN_S:g} s (connected to "
                              f"{', '.join(connect_endpoints(args, network=config.network))}); is a camera "
                              "or `sockd sim` publishing? Still waiting", file=sys.stderr, flush=True)
                    remaining = None if deadline is None else deadline - time.monotonic()
                    if remaining is not None and remaining <= 0:
                        break
                    stop.wait(0.2 if remaining is None else min(0.2, remaining))
            finally:
                for sub in subscribers:
                    sub.undeclare()
    finally:
        recording.finish()
        recorder.close()
    if recording.received == 0 and recording.write_error is None:
        shutil.rmtree(args.out)  # created above; an empty bag would replay nothing
        print(f"sockd record: no message arrived on {', '.join(recorder.keys)}; no bag written",
              file=sys.stderr, flush=True)
        return 1
    counts = ", ".join(f"{topic}: {n}" for topic, n in recorder.counts.items())
    print(f"sockd record: wrote {recording.written} messages to {args.out} ({counts}); "
          f"dropped {recording.dropped}", file=sys.stderr, flush=True)
    return 1 if recording.write_error is not None else 0
