"""The daemon's configuration: embedded defaults, validation, TOML loading, overrides.

``parse_config(mapping)`` is pure: it merges a nested mapping (as read from TOML) over the embedded
defaults and validates every key, refusing unknown keys, wrong types and out-of-range values with a
message that names the key (``cameras.top.pose.xyz_m: expected 3 numbers, got 2``).
``load_config(path, overrides)`` reads ``config.toml`` (or nothing: the defaults alone are a
working configuration) and applies dotted-key overrides from the command line.

``config.toml`` at the repository root documents every key with its default value.
"""

from __future__ import annotations

import copy
import ipaddress
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from daemon.perception.segment.options import BACKGROUND_PRESETS
from schemas import camera as camera_defaults
from schemas import net


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message starts with the dotted key."""


# --------------------------------------------------------------------------------------------
# Dataclasses (frozen): what the rest of the daemon reads


@dataclass(frozen=True)
class NetworkConfig:
    mode: str  # "peer" | "client"
    listen: tuple[str, ...]
    connect: tuple[str, ...]
    #: passed to the Zenoh config untouched, ``{"path/in/zenoh/config": value}``: TLS, access control
    zenoh: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CameraPose:
    """Camera optical frame in the table frame: position and roll/pitch/yaw (ROS, fixed axes)."""

    xyz_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float]


@dataclass(frozen=True)
class CameraConfig:
    name: str
    image_key: str
    compressed_key: str
    info_key: str
    pose: CameraPose
    #: used when no CameraInfo has arrived (the image scale at the table)
    fallback_px_per_mm: float


@dataclass(frozen=True)
class PerceptionConfig:
    background: str
    max_socks: int
    bunched_threshold: float
    inside_out: bool
    fit_model: bool
    signatures: bool
    #: run the classifiers on a second thread beside the sock-model fits (Perceiver overlap)
    overlap: bool = False


@dataclass(frozen=True)
class ModelsConfig:
    #: folder with the trained models; ``""`` means the models shipped in ``daemon/models``
    dir: str


@dataclass(frozen=True)
class RerunConfig:
    mode: str  # "serve" | "connect" | "save" | "off"
    #: address the gRPC server and the web viewer listen on (serve mode)
    bind_ip: str
    grpc_port: int
    web_port: int
    #: history the gRPC server keeps for viewers that connect late (oldest dropped first)
    server_memory_limit: str
    connect_url: str
    rrd_path: str
    queue_size: int
    max_rate_hz: float
    jpeg_quality: int


@dataclass(frozen=True)
class InventoryConfig:
    enabled: bool
    #: "" = runs/<session id>/inventory.sqlite, a new file for each daemon run
    path: str
    #: forget every sock of the file at start (a path shared between runs)
    fresh: bool
    #: each camera's socks are added to the inventory at most this often
    add_interval_s: float


@dataclass(frozen=True)
class LimitsConfig:
    #: process at most this many frames per second per camera (0: as fast as possible)
    max_frame_rate_hz: float
    #: the same bad-input reason is logged at most once per this many seconds
    bad_input_log_interval_s: float
    #: largest request payload accepted
    max_request_bytes: int
    #: a camera with no frame for this long is reported stale in status
    stale_after_s: float


@dataclass(frozen=True)
class Config:
    daemon_id: str
    network: NetworkConfig
    cameras: tuple[CameraConfig, ...]
    perception: PerceptionConfig
    models: ModelsConfig
    rerun: RerunConfig
    inventory: InventoryConfig
    limits: LimitsConfig

    def camera(self, name: str) -> CameraConfig:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise KeyError(f"no camera named {name!r}; configured: {[c.name for c in self.cameras]}")


# --------------------------------------------------------------------------------------------
# Embedded defaults (config.toml repeats them, and a test checks the two agree)

#: ``network.listen`` default: a peer listens on :data:`schemas.net.DEFAULT_LISTEN`, a client nowhere
LISTEN_AUTO = "auto"

DEFAULTS: dict[str, Any] = {
    "daemon": {"id": "sockd"},
    "network": {
        "mode": "peer",
        "listen": LISTEN_AUTO,
        "connect": [],
        "zenoh": {},
    },
    "cameras": {
        "top": {
            "image_key": "",  # "" = sockd/camera/<name>/image
            "compressed_key": "",
            "info_key": "",
            # the one default overhead camera, shared with the simulator (schemas/camera.py)
            "fallback_px_per_mm": camera_defaults.TOP_PX_PER_MM,
            "pose": {"xyz_m": list(camera_defaults.TOP_POSE_XYZ_M),
                     "rpy_rad": list(camera_defaults.TOP_POSE_RPY_RAD)},
        }
    },
    "perception": {
        "background": "auto",
        "max_socks": 20,
        "bunched_threshold": 0.5,
        "inside_out": True,
        "fit_model": True,
        "signatures": True,
        "overlap": False,
    },
    "models": {"dir": ""},
    "rerun": {
        "mode": "off",
        "bind_ip": "127.0.0.1",
        "grpc_port": 9876,
        "web_port": 9090,
        "server_memory_limit": "256MiB",
        "connect_url": "rerun+http://127.0.0.1:9876/proxy",
        "rrd_path": "runs/sockd.rrd",
        "queue_size": 4,
        "max_rate_hz": 10.0,
        "jpeg_quality": 80,
    },
    "inventory": {"enabled": True, "path": "", "fresh": False, "add_interval_s": 1.0},
    "limits": {
        "max_frame_rate_hz": 0.0,
        "bad_input_log_interval_s": 10.0,
        "max_request_bytes": 65536,
        "stale_after_s": 2.0,
    },
}

_NAME_RE = re.compile(r"^[A-Za-z0-9_\-]+$")
#: a size the Rerun SDK accepts: bytes with a decimal or binary unit, or a percentage of the RAM
_MEMORY_RE = re.compile(r"^\d+(\.\d+)?\s*(B|[KMGT]i?B|%)$")
_ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/\S+$")


# --------------------------------------------------------------------------------------------
# Validation helpers: each takes the dotted key for its message


def _fail(key: str, message: str):
    raise ConfigError(f"{key}: {message}")


def _check_keys(key: str, mapping: Any, allowed: set[str]) -> Mapping:
    if not isinstance(mapping, Mapping):
        _fail(key, f"expected a table, got {type(mapping).__name__}")
    unknown = sorted(set(mapping) - allowed)
    if unknown:
        where = f"{key}." if key else ""
        raise ConfigError(f"{where}{unknown[0]}: unknown key (allowed here: {', '.join(sorted(allowed))})")
    return mapping


def _str(key: str, value: Any, *, choices: tuple[str, ...] | None = None) -> str:
    if not isinstance(value, str):
        _fail(key, f"expected a string, got {type(value).__name__} {value!r}")
    if choices is not None and value not in choices:
        _fail(key, f"expected one of {', '.join(choices)}, got {value!r}")
    return value


def _bool(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        _fail(key, f"expected true or false, got {type(value).__name__} {value!r}")
    return value


def _number(key: str, value: Any, *, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(key, f"expected a finite number, got {type(value).__name__} {value!r}")
    if lo is not None and (value < lo or (lo_open and value == lo)):
        _fail(key, f"must be {'>' if lo_open else '>='} {lo}, got {value}")
    if hi is not None and value > hi:
        _fail(key, f"must be <= {hi}, got {value}")
    return float(value)


def _int(key: str, value: Any, *, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        _fail(key, f"expected an integer, got {type(value).__name__} {value!r}")
    if lo is not None and value < lo:
        _fail(key, f"must be >= {lo}, got {value}")
    if hi is not None and value > hi:
        _fail(key, f"must be <= {hi}, got {value}")
    return int(value)


def _vec3(key: str, value: Any) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)):
        _fail(key, f"expected 3 numbers, got {type(value).__name__}")
    if len(value) != 3:
        _fail(key, f"expected 3 numbers, got {len(value)}")
    return tuple(_number(f"{key}[{i}]", v) for i, v in enumerate(value))  # type: ignore[return-value]


def _endpoints(key: str, value: Any) -> tuple[str, ...]:
    if not isinstance(value, (list, tuple)):
        _fail(key, f"expected a list of endpoint strings, got {type(value).__name__}")
    out = []
    for i, ep in enumerate(value):
        _str(f"{key}[{i}]", ep)
        if not _ENDPOINT_RE.match(ep):
            _fail(f"{key}[{i}]", f"expected an endpoint like tcp/127.0.0.1:7447, got {ep!r}")
        out.append(ep)
    return tuple(out)


def _key_expr(key: str, value: str) -> str:
    if value.startswith("/") or value.endswith("/") or "//" in value or any(c in value for c in "#?$ "):
        _fail(key, f"not a valid Zenoh key expression (no leading/trailing '/', '//', '#', '?', '$', "
                   f"spaces): {value!r}")
    return value


def _deep_merge(base: dict, over: Mapping) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict) and k != "zenoh":
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


# --------------------------------------------------------------------------------------------
# Sections


def _network(m: Mapping) -> NetworkConfig:
    _check_keys("network", m, set(DEFAULTS["network"]))
    mode = _str("network.mode", m["mode"], choices=("peer", "client"))
    if m["listen"] == LISTEN_AUTO:
        # a client talks through its router: it listens only where told to
        listen = tuple(net.DEFAULT_LISTEN) if mode == "peer" else ()
    else:
        listen = _endpoints("network.listen", m["listen"])
    connect = _endpoints("network.connect", m["connect"])
    if mode == "client" and not connect:
        _fail("network.connect", "client mode needs at least one router endpoint")
    zenoh_extra = m["zenoh"]
    if not isinstance(zenoh_extra, Mapping):
        _fail("network.zenoh", f"expected a table of zenoh config paths, got {type(zenoh_extra).__name__}")
    for path in zenoh_extra:
        if str(path).strip("/").startswith("scouting/multicast"):
            _fail(f"network.zenoh.{path}", "multicast scouting must stay off")
        if str(path).strip("/") in ("mode", "listen/endpoints", "connect/endpoints"):
            _fail(f"network.zenoh.{path}", "set this with network.mode / listen / connect instead")
    return NetworkConfig(mode=mode, listen=listen, connect=connect, zenoh=dict(zenoh_extra))


def _camera(name: str, m: Mapping) -> CameraConfig:
    base = f"cameras.{name}"
    if not _NAME_RE.match(name):
        _fail(base, "camera names may use letters, digits, '_' and '-' only")
    m = _deep_merge(DEFAULTS["cameras"]["top"], _check_keys(base, m, set(DEFAULTS["cameras"]["top"])))
    pose = _check_keys(f"{base}.pose", m["pose"], {"xyz_m", "rpy_rad"})
    keys = {}
    for kname, default in (("image_key", net.camera_image_key(name)),
                           ("compressed_key", net.camera_compressed_key(name)),
                           ("info_key", net.camera_info_key(name))):
        value = _str(f"{base}.{kname}", m[kname]) or default
        keys[kname] = _key_expr(f"{base}.{kname}", value)
    return CameraConfig(
        name=name, **keys,
        pose=CameraPose(xyz_m=_vec3(f"{base}.pose.xyz_m", pose["xyz_m"]),
                        rpy_rad=_vec3(f"{base}.pose.rpy_rad", pose["rpy_rad"])),
        fallback_px_per_mm=_number(f"{base}.fallback_px_per_mm", m["fallback_px_per_mm"],
                                   lo=0.0, hi=100.0, lo_open=True),
    )


def _cameras(m: Any) -> tuple[CameraConfig, ...]:
    if not isinstance(m, Mapping):
        _fail("cameras", f"expected a table of cameras, got {type(m).__name__}")
    if not m:
        _fail("cameras", "at least one camera is needed")
    cams = tuple(_camera(str(name), cam) for name, cam in m.items())
    seen: dict[str, str] = {}
    for cam in cams:
        for k in (cam.image_key, cam.compressed_key, cam.info_key):
            if k in seen:
                _fail(f"cameras.{cam.name}", f"key {k!r} is already used by camera {seen[k]}")
            seen[k] = cam.name
    return cams


def _perception(m: Mapping) -> PerceptionConfig:
    _check_keys("perception", m, set(DEFAULTS["perception"]))
    return PerceptionConfig(
        background=_str("perception.background", m["background"], choices=tuple(BACKGROUND_PRESETS)),
        max_socks=_int("perception.max_socks", m["max_socks"], lo=1, hi=200),
        bunched_threshold=_number("perception.bunched_threshold", m["bunched_threshold"], lo=0.0, hi=1.0),
        inside_out=_bool("perception.inside_out", m["inside_out"]),
        fit_model=_bool("perception.fit_model", m["fit_model"]),
        signatures=_bool("perception.signatures", m["signatures"]),
        overlap=_bool("perception.overlap", m["overlap"]),
    )


def _rerun(m: Mapping) -> RerunConfig:
    _check_keys("rerun", m, set(DEFAULTS["rerun"]))
    mode = _str("rerun.mode", m["mode"], choices=("serve", "connect", "save", "off"))
    rrd_path = _str("rerun.rrd_path", m["rrd_path"])
    if mode == "save" and not rrd_path:
        _fail("rerun.rrd_path", "save mode needs a file path")
    connect_url = _str("rerun.connect_url", m["connect_url"])
    if mode == "connect" and not connect_url.startswith(("rerun+http://", "rerun+https://", "rerun://")):
        _fail("rerun.connect_url", f"expected a rerun+http://host:port/proxy URL, got {connect_url!r}")
    grpc_port = _int("rerun.grpc_port", m["grpc_port"], lo=0, hi=65535)
    web_port = _int("rerun.web_port", m["web_port"], lo=0, hi=65535)
    if grpc_port and grpc_port == web_port:
        _fail("rerun.web_port", f"must differ from rerun.grpc_port ({grpc_port})")
    bind_ip = _str("rerun.bind_ip", m["bind_ip"])
    try:
        ipaddress.ip_address(bind_ip)
    except ValueError:
        _fail("rerun.bind_ip", f"expected an IP address such as 127.0.0.1, got {bind_ip!r}")
    memory = _str("rerun.server_memory_limit", m["server_memory_limit"])
    if not _MEMORY_RE.match(memory):
        _fail("rerun.server_memory_limit", f"expected a size such as \"256MiB\", \"2GB\" or \"10%\", got {memory!r}")
    return RerunConfig(
        mode=mode, bind_ip=bind_ip, grpc_port=grpc_port, web_port=web_port, server_memory_limit=memory,
        connect_url=connect_url, rrd_path=rrd_path,
        queue_size=_int("rerun.queue_size", m["queue_size"], lo=1, hi=1000),
        max_rate_hz=_number("rerun.max_rate_hz", m["max_rate_hz"], lo=0.0, hi=1000.0, lo_open=True),
        jpeg_quality=_int("rerun.jpeg_quality", m["jpeg_quality"], lo=10, hi=100),
    )


def _limits(m: Mapping) -> LimitsConfig:
    _check_keys("limits", m, set(DEFAULTS["limits"]))
    return LimitsConfig(
        max_frame_rate_hz=_number("limits.max_frame_rate_hz", m["max_frame_rate_hz"], lo=0.0, hi=1000.0),
        bad_input_log_interval_s=_number("limits.bad_input_log_interval_s", m["bad_input_log_interval_s"],
                                         lo=0.0, hi=3600.0),
        max_request_bytes=_int("limits.max_request_bytes", m["max_request_bytes"], lo=64, hi=64 * 2**20),
        stale_after_s=_number("limits.stale_after_s", m["stale_after_s"], lo=0.0, hi=3600.0, lo_open=True),
    )


def parse_config(mapping: Mapping[str, Any] | None = None) -> Config:
    """Validate a nested mapping (as read from TOML) merged over :data:`DEFAULTS`.

    Parameters
    ----------
    mapping : nested tables; missing keys take their defaults. A ``cameras`` table replaces the
        default camera set (each camera's missing keys take the defaults of ``cameras.top``).

    Returns
    -------
    Config

    Raises
    ------
    ConfigError
        naming the first offending key: unknown keys, wrong types, out-of-range values.
    """
    mapping = {} if mapping is None else mapping
    _check_keys("", mapping, set(DEFAULTS))
    cameras_in = mapping.get("cameras", DEFAULTS["cameras"])
    merged = _deep_merge(DEFAULTS, {k: v for k, v in mapping.items() if k != "cameras"})
    daemon = _check_keys("daemon", merged["daemon"], set(DEFAULTS["daemon"]))
    daemon_id = _str("daemon.id", daemon["id"])
    if not _NAME_RE.match(daemon_id):
        _fail("daemon.id", f"may use letters, digits, '_' and '-' only, got {daemon_id!r}")
    models = _check_keys("models", merged["models"], set(DEFAULTS["models"]))
    inventory = _check_keys("inventory", merged["inventory"], set(DEFAULTS["inventory"]))
    return Config(
        daemon_id=daemon_id,
        network=_network(merged["network"]),
        cameras=_cameras(cameras_in),
        perception=_perception(merged["perception"]),
        models=ModelsConfig(dir=_str("models.dir", models["dir"])),
        rerun=_rerun(merged["rerun"]),
        inventory=InventoryConfig(enabled=_bool("inventory.enabled", inventory["enabled"]),
                                  path=_str("inventory.path", inventory["path"]),
                                  fresh=_bool("inventory.fresh", inventory["fresh"]),
                                  add_interval_s=_number("inventory.add_interval_s", inventory["add_interval_s"],
                                                         lo=0.0, hi=3600.0)),
        limits=_limits(merged["limits"]),
    )


def apply_overrides(mapping: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict:
    """Set dotted keys (``{"rerun.mode": "save"}``) in a copy of a nested mapping."""
    out = copy.deepcopy(dict(mapping))
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            nxt = node.get(part)
            if nxt is None:
                # the defaults are the starting point for a table the file did not mention
                default = DEFAULTS
                for p in parts[: i + 1]:
                    default = default.get(p, {}) if isinstance(default, Mapping) else {}
                nxt = node[part] = copy.deepcopy(default) if isinstance(default, dict) else {}
            if not isinstance(nxt, dict):
                raise ConfigError(f"{'.'.join(parts[: i + 1])}: is not a table, cannot set {dotted}")
            node = nxt
        node[parts[-1]] = value
    return out


def load_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> Config:
    """Read a TOML file (or none: the embedded defaults) and apply dotted-key overrides."""
    mapping: dict = {}
    if path is not None:
        path = Path(path)
        try:
            mapping = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise ConfigError(f"config file {path} does not exist") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    if overrides:
        mapping = apply_overrides(mapping, overrides)
    return parse_config(mapping)
