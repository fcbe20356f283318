"""The daemon's wire messages: Python types and validation against ``schemas/*.schema.json``.

The JSON Schema files are the contract; these TypedDicts mirror them for readers of the code.
:func:`validate` checks a message with jsonschema (2020-12), resolving ``$ref`` between the files
(``reply_plan`` refers to ``plan.schema.json``).
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Literal, NotRequired, TypedDict

SCHEMA_DIR = Path(__file__).resolve().parent

#: request key -> (payload schema, reply schema)
REQUEST_SCHEMAS = {
    "sockd/request/pair": ("request_pair", "reply_pair"),
    "sockd/request/flip": ("request_plan", "reply_plan"),
    "sockd/request/flatten": ("request_plan", "reply_plan"),
    "sockd/request/status": ("request_empty", "status"),
    "sockd/inventory/list": ("request_empty", "reply_inventory_list"),
    "sockd/inventory/clear": ("request_empty", "reply_inventory_clear"),
    "sockd/inventory/gone": ("request_inventory_gone", "reply_inventory_gone"),
}

Mode = Literal["sideways", "heel_up", "heel_down", "bunched"]  # schemas.vocab.MODES (a test checks)


class LandmarkMsg(TypedDict):
    px: list[float]
    theta_rad: float
    confidence: float
    table_m: list[float] | None
    yaw_table_rad: float | None


class SockMsg(TypedDict):
    id: str
    contour_px: list[list[float]]
    bbox_px: list[int]
    area_px: int
    centroid_px: list[float]
    centroid_table_m: list[float] | None
    touching_others: bool
    mode: Mode | None
    inside_out: bool | None
    inside_out_p: float | None
    bunched_p: float | None
    landmarks: dict[str, LandmarkMsg | None]
    fit_cost: float | None
    size_mm: float | None
    width_mm: float | None


class PerceptionMsg(TypedDict):
    schema: Literal["sockd.perception/1"]
    camera: str
    seq: int
    stamp_ns: int
    received_ns: int
    frame_id: str
    image_size: list[int]
    px_per_mm: float
    calibrated: bool
    socks: list[SockMsg]
    timings_ms: dict[str, float]
    cpu_ms: NotRequired[dict[str, float]]


class GraspTarget(TypedDict):
    sock_id: str
    primitive: Literal["flip", "flatten", "pick"]
    landmark: Literal["opening", "toe", "heel"]
    px: list[float]
    pose_in_table: dict  # {"xyz_m": [x, y, z], "yaw_rad": float | None}
    approach_theta_rad: float
    confidence: float


class GraspMsg(TypedDict):
    schema: Literal["sockd.grasp/1"]
    camera: str
    seq: int
    stamp_ns: int
    targets: list[GraspTarget]


class ErrorReply(TypedDict):
    code: str
    message: str


class PairRequest(TypedDict, total=False):
    camera: str
    scope: Literal["view", "inventory"]
    method: Literal["optimal", "greedy"]


class PlanRequest(TypedDict, total=False):
    camera: str
    sock_id: str


@lru_cache(maxsize=None)
def load_schema(name: str) -> dict:
    """A schema by file stem (``"perception"`` -> ``schemas/perception.schema.json``)."""
    path = SCHEMA_DIR / f"{name}.schema.json"
    if not path.is_file():
        raise FileNotFoundError(f"no schema {name!r} (looked for {path})")
    return json.loads(path.read_text())


@lru_cache(maxsize=None)
def _validator(name: str):
    import jsonschema
    from referencing import Registry, Resource

    resources = [(s["$id"], Resource.from_contents(s))
                 for s in (json.loads(p.read_text()) for p in sorted(SCHEMA_DIR.glob("*.schema.json")))]
    registry = Registry().with_resources(resources)
    schema = load_schema(name)
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema, registry=registry)


def validate(name: str, message) -> None:
    """Raise ``jsonschema.ValidationError`` when ``message`` does not follow schema ``name``."""
    _validator(name).validate(message)
