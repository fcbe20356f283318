"""``sockd replay``: publish a ROS 2 bag's camera topics onto the daemon's camera keys.

Works with bags from ``sockd record`` or the simulator (topics ``/sockd/<camera>/...``) and with
bags from a real ROS 2 robot (``/camera/image_raw``, ``.../compressed``, ``.../camera_info``):
see :func:`schemas.bag.replay_mapping` for the default topic-to-key mapping, ``--map`` to change it.
The raw CDR bytes are published unchanged, exactly as zenoh-bridge-ros2dds would forward them.

Pacing: ``--rate R`` keeps the bag's log-time spacing divided by R; ``--as-fast-as-consumed``
sends each image once the daemon has answered the previous one on ``sockd/perception/<camera>``
(matched by the image's header stamp), so no frame is dropped and a run is repeatable.
"""

from __future__ import annotations

import json
import logging
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from daemon.cli.zenoh_args import SignalStop

HELP = "publish a ROS 2 bag's image and camera-info topics onto the daemon's camera keys"

log = logging.getLogger("sockd.replay")

_CAMERA_KEY_PREFIX = "sockd/camera/"
#: with --as-fast-as-consumed, pause this long after a CameraInfo so the daemon has applied it
#: before the next image (it arrives on another key, and Zenoh orders messages per key only)
CAMERA_INFO_SETTLE_S = 0.05


def configure_parser(parser) -> None:
    from daemon.cli.zenoh_args import add_zenoh_arguments

    parser.add_argument("bag", type=Path, metavar="RUN.mcap",
                        help="rosbag2 folder (MCAP or SQLite storage) or a single .mcap/.db3 file")
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument("--rate", type=float, default=1.0, metavar="R",
                      help="playback speed relative to the recording (default: %(default)s)")
    pace.add_argument("--as-fast-as-consumed", action="store_true",
                      help="send each image after the daemon's perception message for the previous one")
    parser.add_argument("--loop", action="store_true", help="start again at the end (until Ctrl-C)")
    parser.add_argument("--map", action="append", default=[], metavar="TOPIC=KEY",
                        help="publish TOPIC on Zenoh key KEY, repeatable (overrides the default mapping)")
    parser.add_argument("--camera", default=None, metavar="NAME",
                        help="camera whose keys receive a foreign bag's camera topics (default: top "
                             "when the bag has one camera)")
    parser.add_argument("--topic", action="append", default=None, metavar="TOPIC",
                        help="replay only this topic, repeatable (default: every camera topic)")
    parser.add_argument("--consume-timeout-s", type=float, default=10.0, metavar="S",
                        help="with --as-fast-as-consumed: give up waiting for a frame's answer after S s")
    parser.add_argument("--wait-for-subscriber-s", type=float, default=5.0, metavar="S",
                        help="wait up to S s for the daemon to subscribe before sending (default: 5)")
    add_zenoh_arguments(parser)


#: perception-message fields that differ between two replays of the same frames
VARYING_FIELDS = ("timings_ms", "cpu_ms", "seq", "received_ns")


def comparable(message: dict) -> dict:
    """A perception message without what changes from one replay to the next.

    Drops the timing fields and the daemon's running frame counter (``seq``), which sock ids
    embed (``<camera>-<seq>-<i>``); what is left must be equal for the same frames and models.
    """
    out = {k: v for k, v in message.items() if k not in VARYING_FIELDS}
    prefix = f"{message['camera']}-{message['seq']}-"
    out["socks"] = [{**s, "id": s["id"].replace(prefix, f"{message['camera']}-#-", 1)}
                    for s in message["socks"]]
    return out


def _parse_maps(items: list[str]) -> dict[str, str]:
    from schemas.bag import BagError

    overrides: dict[str, str] = {}
    for item in items:
        topic, sep, key = item.partition("=")
        if not sep or not topic or not key:
            raise BagError("E_USAGE", f"--map needs TOPIC=KEY, got {item!r}")
        overrides[topic] = key
    return overrides


def camera_of_key(camera_key: str, *, camera_of: dict[str, str] | None = None) -> str | None:
    """The camera a key feeds: ``camera_of[key]`` (the configured keys), else
    ``sockd/camera/<cam>/...`` -> ``<cam>``; None for other keys."""
    if camera_of and camera_key in camera_of:
        return camera_of[camera_key]
    if not camera_key.startswith(_CAMERA_KEY_PREFIX):
        return None
    return camera_key[len(_CAMERA_KEY_PREFIX):].split("/")[0] or None


def perception_key_for(camera_key: str, *, camera_of: dict[str, str] | None = None) -> str | None:
    """The perception key that answers frames sent on ``camera_key`` (see :func:`camera_of_key`)."""
    from schemas import net

    camera = camera_of_key(camera_key, camera_of=camera_of)
    return None if camera is None else net.perception_key(camera)


def _confirm_camera_info(session, camera: str, *, timeout_s: float, stop: SignalStop) -> bool:
    """Ask the daemon's status until it reports camera info for ``camera``.

    Returns False (after a short settle) when no sockd daemon answers status requests, e.g. when
    another consumer reads the keys.
    """
    from schemas import net

    deadline = time.monotonic() + timeout_s
    while not stop.is_set() and time.monotonic() < deadline:
        answered = False
        for reply in session.get(net.REQUEST_STATUS_KEY, payload=b"{}", timeout=1.0):
            if reply.ok is None:
                continue
            answered = True
            try:
                status = json.loads(reply.ok.payload.to_bytes())
                if status["cameras"][camera]["camera_info"]:
                    return True
            except (ValueError, KeyError, TypeError):
                log.warning("status reply without cameras.%s.camera_info; not waiting for it", camera)
                return False
        if not answered:
            log.debug("no sockd status answers; camera info for %s is not confirmed", camera)
            stop.wait(CAMERA_INFO_SETTLE_S)
            return False
        stop.wait(0.02)
    if not stop.is_set():
        log.warning("the daemon did not report camera info for %s within %.1f s (refused?); "
                    "sending its frames anyway", camera, timeout_s)
    return False


class _Answers:
    """Perception messages seen per key, to pace ``--as-fast-as-consumed``."""

    def __init__(self):
        self._cond = threading.Condition()
        self._stamps: dict[str, set[int]] = {}
        self.bad = 0

    def expect(self, key: str) -> None:
        with self._cond:
            self._stamps[key] = set()

    def on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            stamp = int(json.loads(sample.payload.to_bytes())["stamp_ns"])
        except (ValueError, KeyError, TypeError):
            self.bad += 1
            return
        with self._cond:
            self._stamps.setdefault(key, set()).add(stamp)
            self._cond.notify_all()

    def wait(self, key: str, stamp_ns: int, *, timeout_s: float, stop: SignalStop) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while stamp_ns not in self._stamps.get(key, ()):
                remaining = deadline - time.monotonic()
                if remaining <= 0 or stop.is_set():
                    return False
                self._cond.wait(min(remaining, 0.1))
            return True


def run(args) -> int:
    from daemon.cli.zenoh_args import SignalStop, load_daemon_config
    from schemas.bag import BagError, bag_topics, config_camera_keys, header_stamp_ns, read_bag, replay_mapping

    try:
        if args.rate <= 0:
            raise BagError("E_USAGE", f"--rate must be > 0, got {args.rate}")
        if args.consume_timeout_s <= 0:
            raise BagError("E_USAGE", f"--consume-timeout-s must be > 0, got {args.consume_timeout_s}")
        config = load_daemon_config(args)
        camera_keys = config_camera_keys(config)
        topics = bag_topics(args.bag)
        mapping = replay_mapping(topics, overrides=_parse_maps(args.map), camera=args.camera,
                                 only=args.topic, camera_keys=camera_keys)
        camera_of = {key: cam for cam, kinds in camera_keys.items() for key in kinds.values()}
        answer_keys: dict[str, str] = {}
        if args.as_fast_as_consumed:
            for topic, key in mapping.items():
                if topics[topic].msgtype.endswith("Image"):
                    answer = perception_key_for(key, camera_of=camera_of)
                    if answer is None:
                        raise BagError("E_KEY", f"--as-fast-as-consumed cannot tell which perception "
                                       f"key answers {key} (topic {topic}); map it to a camera key "
                                       f"of the daemon's config or sockd/camera/<camera>/image")
                    answer_keys[topic] = answer
    except (BagError, ValueError) as exc:  # ValueError: daemon.node.config.ConfigError
        print(f"sockd replay: error: {exc}", file=sys.stderr)
        return 2
    for topic, key in mapping.items():
        log.info("%s (%s, %d msgs) -> %s", topic, topics[topic].msgtype, topics[topic].count, key)
    ignored = sorted(set(topics) - set(mapping))
    if ignored:
        log.info("not replayed: %s", ", ".join(
            f"{t} ({topics[t].msgtype}{', no messages' if topics[t].count == 0 else ''})" for t in ignored))

    try:
        with SignalStop() as stop:
            return _replay(args, mapping, answer_keys, sum(topics[t].count for t in mapping), stop,
                           network=config.network, camera_of=camera_of, read_bag=read_bag,
                           header_stamp_ns=header_stamp_ns)
    except BagError as exc:
        print(f"sockd replay: error: {exc}", file=sys.stderr)
        return 2


def _replay(args, mapping, answer_keys, total, stop, *, network, camera_of, read_bag,
            header_stamp_ns) -> int:
    import zenoh
    from tqdm import tqdm

    from daemon.cli.zenoh_args import zenoh_config_from_args
    from schemas.rosmsg import CAMERA_INFO_TYPE

    congestion = zenoh.CongestionControl.BLOCK if args.as_fast_as_consumed else zenoh.CongestionControl.DROP
    answers = _Answers()
    sent = unanswered = passes = 0
    info_checked: set[str] = set()
    with zenoh.open(zenoh_config_from_args(args, network=network)) as session:
        publishers = {key: session.declare_publisher(key, congestion_control=congestion,
                                                     priority=zenoh.Priority.DATA)
                      for key in sorted(set(mapping.values()))}
        subscribers = [session.declare_subscriber(key, answers.on_sample)
                       for key in sorted(set(answer_keys.values()))]
        try:
            _wait_for_subscribers(publishers, timeout_s=args.wait_for_subscriber_s, stop=stop)
            while not stop.is_set():
                passes += 1
                bar = tqdm(total=total, unit="msg", desc=f"replay {args.bag.name}", disable=None,
                           leave=not args.loop)
                wall_start = time.monotonic()
                bag_start = None
                for msg in read_bag(args.bag, topics=list(mapping)):
                    if stop.is_set():
                        break
                    if not args.as_fast_as_consumed:
                        bag_start = msg.t_ns if bag_start is None else bag_start
                        delay = wall_start + (msg.t_ns - bag_start) / 1e9 / args.rate - time.monotonic()
                        if delay > 0 and stop.wait(delay):
                            break
                    answer = answer_keys.get(msg.topic)
                    if answer is not None:
                        answers.expect(answer)
                    publishers[mapping[msg.topic]].put(msg.cdr)
                    sent += 1
                    bar.update(1)
                    if args.as_fast_as_consumed and msg.msgtype == CAMERA_INFO_TYPE:
                        camera = camera_of_key(mapping[msg.topic], camera_of=camera_of)
                        if camera is not None and camera not in info_checked:
                            # the first CameraInfo of a camera must be in place before its first
                            # image, or the first frame of a pass is processed uncalibrated; asked
                            # once per camera, so a CameraInfo the daemon refuses costs one wait
                            info_checked.add(camera)
                            _confirm_camera_info(session, camera, timeout_s=args.consume_timeout_s, stop=stop)
                        else:
                            stop.wait(CAMERA_INFO_SETTLE_S)
                    if answer is not None:
                        stamp = header_stamp_ns(msg.cdr)
                        if not answers.wait(answer, stamp, timeout_s=args.consume_timeout_s, stop=stop):
                            if stop.is_set():
                                break
                            unanswered += 1
                            log.warning("no perception message on %s for %s stamp %d within %.1f s",
                                        answer, msg.topic, stamp, args.consume_timeout_s)
                bar.close()
                if not args.loop:
                    break
        finally:
            for sub in subscribers:
                sub.undeclare()
            for pub in publishers.values():
                pub.undeclare()
    summary = f"sockd replay: sent {sent} messages from {args.bag} in {passes} pass(es)"
    if args.as_fast_as_consumed:
        summary += f"; {unanswered} image(s) got no perception message"
    print(summary, file=sys.stderr, flush=True)
    return 0 if unanswered == 0 else 1


def _wait_for_subscribers(publishers, *, timeout_s: float, stop: SignalStop) -> None:
    """Wait until every publisher has a subscriber (the daemon joined), or warn after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    waiting = dict(publishers)
    while waiting and not stop.is_set():
        waiting = {k: p for k, p in waiting.items() if not p.matching_status.matching}
        if not waiting or time.monotonic() >= deadline:
            break
        stop.wait(0.05)
    if waiting:
        log.warning("no subscriber on %s after %.1f s (is the daemon running and connected?); "
                    "sending anyway", ", ".join(sorted(waiting)), timeout_s)
