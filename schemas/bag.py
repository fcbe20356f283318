"""ROS 2 bags (rosbag2, MCAP storage) for recording and replaying camera streams.

A rosbag2 bag is a folder holding ``metadata.yaml`` and the storage file(s). sockd writes MCAP
storage through rosbags with the standard ``sensor_msgs`` types, keeping each message as the raw
CDR bytes that travelled on Zenoh, so ROS 2 tools (``ros2 bag info/play``) and rosbags read it.

Topic names follow ROS conventions, one group per camera::

    /sockd/<camera>/image_raw              sensor_msgs/msg/Image
    /sockd/<camera>/image_raw/compressed   sensor_msgs/msg/CompressedImage
    /sockd/<camera>/camera_info            sensor_msgs/msg/CameraInfo

:func:`default_key_for_topic` maps these, and the usual topics of a real ROS 2 camera driver
(``/camera/image_raw``, ``/camera/image_raw/compressed``, ``/camera/camera_info``), onto the
daemon's camera keys (:mod:`schemas.net`).
"""

from __future__ import annotations

import threading
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from schemas import net
from schemas.rosmsg import CAMERA_INFO_TYPE, COMPRESSED_IMAGE_TYPE, IMAGE_TYPE

#: namespace of the topics ``sockd record`` and the simulator write
TOPIC_NAMESPACE = "sockd"
#: message types sockd records and replays; every other type in a bag is ignored by replay
CAMERA_MSGTYPES = (IMAGE_TYPE, COMPRESSED_IMAGE_TYPE, CAMERA_INFO_TYPE)
#: stream kind of each camera message type: it picks the daemon key (see :func:`camera_key`)
KIND_OF_MSGTYPE = {IMAGE_TYPE: "image", COMPRESSED_IMAGE_TYPE: "compressed", CAMERA_INFO_TYPE: "camera_info"}
MSGTYPE_OF_KIND = {kind: msgtype for msgtype, kind in KIND_OF_MSGTYPE.items()}
_TOPIC_SUFFIX_OF_KIND = {"image": "image_raw", "compressed": "image_raw/compressed",
                         "camera_info": "camera_info"}
# trailing topic segments that name the stream, not the camera (image_transport conventions)
_STREAM_SEGMENTS = {"image_raw", "image", "image_rect", "image_rect_color", "image_color",
                    "compressed", "camera_info", "rgb"}


class BagError(ValueError):
    """A bag that sockd cannot read or write; ``code`` names the reason (``E_...``)."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class BagMessage:
    """One message of a bag: topic, ROS type name, log time in ns, raw CDR bytes."""

    topic: str
    msgtype: str
    t_ns: int
    cdr: bytes

    def __iter__(self):  # unpacks as (topic, msgtype, t_ns, cdr_bytes)
        return iter((self.topic, self.msgtype, self.t_ns, self.cdr))


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag: its ROS type name, message count and serialisation format."""

    topic: str
    msgtype: str
    count: int
    serialization_format: str


# --------------------------------------------------------------------------------------------
# names


def camera_key(camera: str, kind: str) -> str:
    """The daemon's Zenoh key for one stream of a camera (``kind``: image, compressed, camera_info)."""
    if kind == "image":
        return net.camera_image_key(camera)
    if kind == "compressed":
        return net.camera_compressed_key(camera)
    if kind == "camera_info":
        return net.camera_info_key(camera)
    raise ValueError(f"kind must be one of {sorted(MSGTYPE_OF_KIND)}, got {kind!r}")


def camera_topic(camera: str, kind: str, *, namespace: str = TOPIC_NAMESPACE) -> str:
    """The bag topic sockd writes for one stream of a camera, e.g. ``/sockd/top/image_raw``."""
    if kind not in _TOPIC_SUFFIX_OF_KIND:
        raise ValueError(f"kind must be one of {sorted(_TOPIC_SUFFIX_OF_KIND)}, got {kind!r}")
    if not camera or "/" in camera:
        raise ValueError(f"camera name must be one non-empty topic segment, got {camera!r}")
    prefix = f"/{namespace.strip('/')}" if namespace.strip("/") else ""
    return f"{prefix}/{camera}/{_TOPIC_SUFFIX_OF_KIND[kind]}"


def camera_streams(cameras: Iterable[str], *,
                   camera_keys: Mapping[str, Mapping[str, str]] | None = None) -> dict[str, tuple[str, str]]:
    """Zenoh key -> (bag topic, msgtype) for every stream of the given cameras.

    ``camera_keys`` gives a camera's own keys, ``{camera: {kind: key}}`` (see
    :func:`config_camera_keys`); cameras not in it use the default ``sockd/camera/<cam>/...``.
    """
    streams: dict[str, tuple[str, str]] = {}
    for camera in cameras:
        own = (camera_keys or {}).get(camera, {})
        for kind, msgtype in MSGTYPE_OF_KIND.items():
            streams[own.get(kind) or camera_key(camera, kind)] = (camera_topic(camera, kind), msgtype)
    return streams


def config_camera_keys(config) -> dict[str, dict[str, str]]:
    """``{camera: {kind: key}}`` of the cameras of a :class:`daemon.node.config.Config`."""
    return {cam.name: {"image": cam.image_key, "compressed": cam.compressed_key, "camera_info": cam.info_key}
            for cam in config.cameras}


def topic_camera_prefix(topic: str) -> str:
    """The camera part of a topic: ``/camera/image_raw/compressed`` -> ``/camera``.

    Trailing segments that name the stream (``image_raw``, ``compressed``, ``camera_info``, ...)
    are stripped; what is left names the camera.
    """
    segments = [s for s in topic.split("/") if s]
    while segments and segments[-1] in _STREAM_SEGMENTS:
        segments.pop()
    return "/" + "/".join(segments)


def default_key_for_topic(topic: str, msgtype: str, *, camera: str | None = None) -> str:
    """The daemon key a bag topic is replayed onto by default.

    Parameters
    ----------
    topic : bag topic, e.g. ``/sockd/top/image_raw`` or ``/camera/image_raw``
    msgtype : its ROS type; it picks the stream (image, compressed, camera_info)
    camera : camera name to use; None takes it from the topic: ``/sockd/<camera>/...`` as written
        by ``sockd record``, else the last segment of the camera prefix (``/camera/image_raw`` ->
        ``camera``).
    """
    if msgtype not in KIND_OF_MSGTYPE:
        raise BagError("E_MSGTYPE", f"topic {topic} has type {msgtype}; sockd replays only "
                       f"{', '.join(CAMERA_MSGTYPES)}")
    if camera is None:
        prefix = topic_camera_prefix(topic).strip("/")
        if not prefix:
            raise BagError("E_TOPIC", f"topic {topic} names no camera; map it with --map {topic}=KEY")
        camera = prefix.split("/")[-1]
    return camera_key(camera, KIND_OF_MSGTYPE[msgtype])


# --------------------------------------------------------------------------------------------
# writing


class BagRecorder:
    """Writes camera messages (raw CDR) into a new rosbag2 bag with MCAP storage.

    Thread-safe: Zenoh callbacks of several subscribers may call :meth:`write` at once.

    Parameters
    ----------
    path : the bag folder to create (it must not exist; e.g. ``runs/sim.mcap``)
    streams : Zenoh key -> (bag topic, ROS msgtype); :func:`camera_streams` gives the sockd
        layout for a list of cameras.

    Examples
    --------
    >>> with BagRecorder("run.mcap", camera_streams(["top"])) as rec:       # doctest: +SKIP
    ...     rec.write_key("sockd/camera/top/image", cdr_bytes, t_ns=time.time_ns())
    """

    def __init__(self, path: str | Path, streams: Mapping[str, tuple[str, str]]):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.rosbag2.errors import WriterError

        from schemas.rosmsg import typestore

        if not streams:
            raise ValueError("BagRecorder needs at least one stream (key -> (topic, msgtype))")
        topics = [topic for topic, _ in streams.values()]
        if len(set(topics)) != len(topics):
            raise ValueError(f"two keys map to the same topic: {sorted(topics)}")
        for key, (topic, msgtype) in streams.items():
            if msgtype not in typestore().types:
                raise ValueError(f"stream {key}: {msgtype} is not a standard ROS 2 type")
            if not topic.startswith("/"):
                raise ValueError(f"stream {key}: topic must start with '/', got {topic!r}")
        self.path = Path(path)
        self._lock = threading.Lock()
        try:
            self._writer = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except WriterError as exc:
            raise BagError("E_EXISTS", str(exc)) from exc
        self._connections = {}
        self._key_topic = {}
        for key, (topic, msgtype) in streams.items():
            self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=typestore())
            self._key_topic[key] = topic
        self.counts: dict[str, int] = {topic: 0 for topic in topics}
        self._closed = False

    @property
    def keys(self) -> list[str]:
        """The Zenoh keys this recorder has streams for."""
        return list(self._key_topic)

    def write(self, topic: str, cdr: bytes | memoryview, *, t_ns: int) -> None:
        """Append one message (raw CDR) to ``topic`` with log time ``t_ns`` (ns since the epoch)."""
        if topic not in self._connections:
            raise KeyError(f"topic {topic} is not in this bag; it has {sorted(self._connections)}")
        if t_ns < 0:
            raise ValueError(f"t_ns must be >= 0, got {t_ns}")
        with self._lock:
            if self._closed:
                raise RuntimeError(f"bag {self.path} is closed")
            self._writer.write(self._connections[topic], int(t_ns), bytes(cdr))
            self.counts[topic] += 1

    def write_key(self, key: str, cdr: bytes | memoryview, *, t_ns: int) -> None:
        """Append one message that arrived on Zenoh key ``key``."""
        if key not in self._key_topic:
            raise KeyError(f"key {key} is not recorded; the recorder has {sorted(self._key_topic)}")
        self.write(self._key_topic[key], cdr, t_ns=t_ns)

    def close(self) -> None:
        """Finish the storage file and write ``metadata.yaml`` (idempotent)."""
        with self._lock:
            if not self._closed:
                self._closed = True
                self._writer.close()
                _name_storage_file(self.path)

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def _name_storage_file(bag: Path) -> None:
    """rosbags names the storage file ``<folder name>.mcap``: a folder named ``RUN.mcap`` would
    hold ``RUN.mcap.mcap``. Rename it to ``RUN.mcap`` (and say so in metadata.yaml)."""
    doubled = bag / f"{bag.name}.mcap"
    if bag.suffix != ".mcap" or not doubled.is_file():
        return
    meta = bag / "metadata.yaml"
    doubled.rename(bag / bag.name)
    meta.write_text(meta.read_text().replace(doubled.name, bag.name))


def write_bag(path: str | Path, messages: Iterable[tuple[str, str, int, bytes]]) -> dict[str, int]:
    """Write ``(topic, msgtype, t_ns, cdr_bytes)`` tuples into a new MCAP bag; returns counts per topic."""
    messages = list(messages)
    streams: dict[str, tuple[str, str]] = {}
    for topic, msgtype, _, _ in messages:
        if streams.setdefault(topic, (topic, msgtype)) != (topic, msgtype):
            raise ValueError(f"topic {topic} appears with two types: {streams[topic][1]} and {msgtype}")
    with BagRecorder(path, streams) as rec:
        for topic, _, t_ns, cdr in messages:
            rec.write(topic, cdr, t_ns=t_ns)
        return dict(rec.counts)


# --------------------------------------------------------------------------------------------
# reading


def _open_reader(path: Path):
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    if not path.exists():
        raise BagError("E_NOT_FOUND", f"bag {path} does not exist")
    if path.is_file() and path.suffix == ".bag":
        raise BagError("E_STORAGE", f"{path} looks like a ROS 1 bag; sockd replays ROS 2 bags "
                       "(convert it with `rosbags-convert --src IN.bag --dst OUT`)")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        raise BagError("E_STORAGE", f"{path} is a folder without metadata.yaml, not a rosbag2 bag")
    if path.is_file() and path.suffix not in (".mcap", ".db3"):
        raise BagError("E_STORAGE", f"unknown bag storage {path.suffix!r} ({path}); sockd reads "
                       "rosbag2 folders, .mcap and .db3 files")
    try:
        reader = Reader(path)
        reader.open()
    except ReaderError as exc:
        raise BagError("E_STORAGE", f"cannot open bag {path}: {exc}") from exc
    return reader


def bag_topics(path: str | Path) -> dict[str, TopicInfo]:
    """Topics of a bag with their type, message count and serialisation format."""
    reader = _open_reader(Path(path))
    try:
        return _topics_of(reader)
    finally:
        reader.close()


def _topics_of(reader) -> dict[str, TopicInfo]:
    infos: dict[str, TopicInfo] = {}
    for conn in reader.connections:
        old = infos.get(conn.topic)
        count = conn.msgcount + (old.count if old else 0)
        fmt = getattr(conn.ext, "serialization_format", "cdr")
        infos[conn.topic] = TopicInfo(conn.topic, conn.msgtype, count, fmt)
    return infos


def read_bag(path: str | Path, *, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Yield the messages of a ROS 2 bag in log-time order as :class:`BagMessage`.

    Each unpacks as ``(topic, msgtype, t_ns, cdr_bytes)``.

    Parameters
    ----------
    path : a rosbag2 folder (MCAP or SQLite storage), or a single ``.mcap`` / ``.db3`` file
    topics : only these topics (all when None); a topic not in the bag raises ``BagError``
        ``E_TOPIC`` naming the topics it has.

    Raises
    ------
    BagError
        ``E_NOT_FOUND``, ``E_STORAGE`` (unknown or unreadable storage), ``E_TOPIC``,
        ``E_SERIALIZATION`` (a selected topic not in CDR).
    """
    reader = _open_reader(Path(path))
    try:
        infos = _topics_of(reader)
        wanted = set(infos) if topics is None else set(topics)
        missing = sorted(wanted - set(infos))
        if missing:
            raise BagError("E_TOPIC", f"bag {path} has no topic {', '.join(missing)}; "
                           f"it has {', '.join(sorted(infos)) or 'none'}")
        for topic in sorted(wanted):
            if infos[topic].serialization_format != "cdr":
                raise BagError("E_SERIALIZATION", f"topic {topic} is serialised as "
                               f"{infos[topic].serialization_format!r}; sockd needs cdr")
        connections = [c for c in reader.connections if c.topic in wanted]
        if not connections:
            return
        for conn, t_ns, raw in reader.messages(connections=connections):
            yield BagMessage(conn.topic, conn.msgtype, int(t_ns), bytes(raw))
    finally:
        reader.close()


# --------------------------------------------------------------------------------------------
# replay helpers


def header_stamp_ns(cdr: bytes | memoryview) -> int:
    """The ``header.stamp`` (ns) of a CDR message whose first field is a ``std_msgs/Header``.

    Image, CompressedImage and CameraInfo all start with one; reading the 12 bytes after the CDR
    encapsulation header avoids decoding the pixels.
    """
    import struct

    if len(cdr) < 12:
        raise BagError("E_TRUNCATED", f"{len(cdr)} bytes is too short for a CDR message with a header")
    if cdr[0] != 0 or cdr[1] not in (0, 1):
        raise BagError("E_BAD_CDR", f"unknown CDR encapsulation {bytes(cdr[:2]).hex()}")
    order = "<" if cdr[1] == 1 else ">"
    sec, nanosec = struct.unpack_from(f"{order}iI", cdr, 4)
    return sec * 1_000_000_000 + nanosec


def _check_key(key: str) -> str:
    if (not key or key.startswith("/") or key.endswith("/") or "//" in key
            or any(c in key for c in "*#?$")):
        raise BagError("E_KEY", f"{key!r} is not a Zenoh key to publish on (no leading or trailing "
                       "'/', no '//', no wildcards)")
    return key


def replay_mapping(topics: Mapping[str, TopicInfo], *, overrides: Mapping[str, str] | None = None,
                   camera: str | None = None, only: Iterable[str] | None = None,
                   camera_keys: Mapping[str, Mapping[str, str]] | None = None) -> dict[str, str]:
    """Bag topic -> Zenoh key for ``sockd replay``.

    Parameters
    ----------
    topics : the bag's topics (:func:`bag_topics`)
    overrides : topic -> key given by the user (``--map``); they win over the defaults
    camera : camera name for the camera topics that are not ``/sockd/<camera>/...``; None: the
        daemon's default camera ``top`` when the bag holds one such camera, else the last segment
        of each camera prefix (``/left/image_raw`` -> ``left``).
    only : replay only these topics (when None: every camera topic that holds messages)
    camera_keys : the daemon's own keys of some cameras, ``{camera: {kind: key}}``
        (:func:`config_camera_keys`); other cameras use ``sockd/camera/<camera>/...``

    Raises
    ------
    BagError
        ``E_TOPIC`` for a named topic the bag lacks, ``E_MSGTYPE`` for a named topic of a type
        sockd cannot replay, ``E_NO_CAMERA`` when nothing is left to replay.
    """
    overrides = dict(overrides or {})
    named = set(overrides) | set(only or ())
    missing = sorted(named - set(topics))
    if missing:
        raise BagError("E_TOPIC", f"the bag has no topic {', '.join(missing)}; it has "
                       f"{', '.join(sorted(topics)) or 'none'}")
    for topic in sorted(named):
        if topics[topic].msgtype not in KIND_OF_MSGTYPE:
            raise BagError("E_MSGTYPE", f"topic {topic} has type {topics[topic].msgtype}; sockd "
                           f"replays only {', '.join(CAMERA_MSGTYPES)}")
    # by default, topics with no messages (a stream sockd record found silent) are left out
    selected = sorted(only) if only is not None else sorted(
        t for t, info in topics.items() if info.msgtype in KIND_OF_MSGTYPE and info.count > 0)
    if not selected:
        empty = sorted(t for t, info in topics.items() if info.msgtype in KIND_OF_MSGTYPE)
        if empty:
            raise BagError("E_NO_CAMERA", f"the bag's camera topics hold no messages ({', '.join(empty)}: "
                           "0 each); nothing to replay")
        raise BagError("E_NO_CAMERA", "the bag has no Image, CompressedImage or CameraInfo topic; "
                       f"its topics: {', '.join(f'{t} ({i.msgtype})' for t, i in sorted(topics.items())) or 'none'}")
    own_prefix = f"/{TOPIC_NAMESPACE}/"
    foreign_prefixes = {topic_camera_prefix(t) for t in selected
                        if t not in overrides and not t.startswith(own_prefix)}
    mapping: dict[str, str] = {}
    for topic in selected:
        msgtype = topics[topic].msgtype
        if topic in overrides:
            mapping[topic] = _check_key(overrides[topic])
        elif topic.startswith(own_prefix) and topic_camera_prefix(topic).count("/") == 2:
            mapping[topic] = default_key_for_topic(topic, msgtype)
        elif camera is not None or len(foreign_prefixes) == 1:
            mapping[topic] = default_key_for_topic(topic, msgtype, camera=camera or "top")
        else:
            mapping[topic] = default_key_for_topic(topic, msgtype)
    own_keys = {camera_key(cam, kind): key for cam, kinds in (camera_keys or {}).items()
                for kind, key in kinds.items()}
    mapping = {topic: key if topic in overrides else own_keys.get(key, key) for topic, key in mapping.items()}
    keys = list(mapping.values())
    clashes = sorted({k for k in keys if keys.count(k) > 1})
    if clashes:
        raise BagError("E_KEY", "several topics map to the same key "
                       + "; ".join(f"{k} <- {', '.join(t for t, kk in mapping.items() if kk == k)}"
                                   for k in clashes) + "; use --map TOPIC=KEY")
    return mapping
