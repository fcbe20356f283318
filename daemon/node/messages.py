"""The daemon's typed messages: request replies, request errors, and the JSON it publishes.

Schemas of every message are in ``schemas/*.schema.json``; these are the Python side.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

GRASP_SCHEMA = "sockd.grasp/1"
STATUS_SCHEMA = "sockd.status/1"
REPLY_SCHEMA = "sockd.reply/1"
#: error codes of requests that are malformed (counted as bad inputs), as opposed to valid
#: requests the daemon cannot serve now (no frame yet, no suitable sock, ...)
MALFORMED_REQUEST_CODES = frozenset({"E_BAD_JSON", "E_BAD_REQUEST", "E_TOO_LARGE", "E_UNKNOWN_REQUEST"})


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


def num(v) -> float | None:
    """``v`` as a float, or None where it is not finite (the wire carries null for unknowns)."""
    v = float(v)
    return v if math.isfinite(v) else None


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
