"""Zenoh configuration and key names shared by every sockd process.

Multicast scouting is switched off in every config built here: peers find each other through
explicit ``listen``/``connect`` endpoints on loopback (or whatever the config names). Nothing
listens beyond loopback unless an endpoint says so: a peer given no ``listen`` endpoint listens on
a free loopback port (:data:`PEER_LISTEN_DEFAULT`; Zenoh's own default is every interface), a
client listens nowhere.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

DEFAULT_LISTEN = ("tcp/127.0.0.1:7447",)
#: where a peer listens when given no endpoint: other peers it learns of (gossip) connect here
PEER_LISTEN_DEFAULT = ("tcp/127.0.0.1:0",)
KEY_PREFIX = "sockd"


def zenoh_config(*, mode: str = "peer", listen: Sequence[str] = (), connect: Sequence[str] = (),
                 extra: dict | None = None):
    """Build a ``zenoh.Config`` with multicast scouting disabled.

    Parameters
    ----------
    mode : "peer", "client" or "router"
    listen, connect : endpoint strings such as ``"tcp/127.0.0.1:7447"``; no ``listen`` means
        :data:`PEER_LISTEN_DEFAULT` for a peer and no listener at all for a client (a router needs one)
    extra : further config entries, ``{"path/in/config": json_value}`` (e.g. TLS, access control);
        ``scouting/multicast/enabled`` cannot be switched back on through it.
    """
    import zenoh

    if mode not in ("peer", "client", "router"):
        raise ValueError(f"zenoh mode must be peer, client or router, got {mode!r}")
    if mode == "client" and not connect:
        raise ValueError("zenoh client mode needs at least one connect endpoint (a router)")
    if mode == "router" and not listen:
        raise ValueError("zenoh router mode needs a listen endpoint")
    if not listen and mode == "peer":
        listen = PEER_LISTEN_DEFAULT
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # always written: Zenoh's defaults listen on every interface
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    for path, value in (extra or {}).items():
        if path.strip("/").startswith("scouting/multicast"):
            raise ValueError("multicast scouting must stay off (scouting/multicast/*)")
        conf.insert_json5(path, json.dumps(value))
    return conf


def camera_image_key(camera: str) -> str:
    return f"{KEY_PREFIX}/camera/{camera}/image"


def camera_compressed_key(camera: str) -> str:
    return f"{KEY_PREFIX}/camera/{camera}/image/compressed"


def camera_info_key(camera: str) -> str:
    return f"{KEY_PREFIX}/camera/{camera}/camera_info"


def perception_key(camera: str) -> str:
    return f"{KEY_PREFIX}/perception/{camera}"


def grasp_key(camera: str) -> str:
    return f"{KEY_PREFIX}/grasp/{camera}"


REQUEST_PAIR_KEY = f"{KEY_PREFIX}/request/pair"
REQUEST_FLIP_KEY = f"{KEY_PREFIX}/request/flip"
REQUEST_FLATTEN_KEY = f"{KEY_PREFIX}/request/flatten"
REQUEST_STATUS_KEY = f"{KEY_PREFIX}/request/status"
INVENTORY_LIST_KEY = f"{KEY_PREFIX}/inventory/list"
INVENTORY_CLEAR_KEY = f"{KEY_PREFIX}/inventory/clear"
INVENTORY_GONE_KEY = f"{KEY_PREFIX}/inventory/gone"


def liveliness_key(daemon_id: str) -> str:
    return f"{KEY_PREFIX}/daemon/{daemon_id}/alive"


def image_publisher(session, key: str):
    """A publisher for camera images: DROP under congestion, low priority."""
    import zenoh

    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP,
                                     priority=zenoh.Priority.DATA_LOW)
