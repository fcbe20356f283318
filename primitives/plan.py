"""Plans: gripper waypoints in the table frame, their wire form, and their validation.

A plan is what a robot executes: an ordered list of waypoints, each naming the arm that moves, the
pose it moves its gripper to (table frame, metres, yaw about the table's z axis) and the gripper
state once there. Both arms start open; a gripper opens or closes only while standing still (at
the same pose as its previous waypoint), and every arm ends open.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

PLAN_SCHEMA = "sockd.plan/1"
ARMS = ("left", "right")
GRIPPER_STATES = ("open", "closed")
#: relay (pick a flat sock up and lay it back turned, for a second look) and smooth (draw a flat
#: sock out by its opening so it lies sideways) are planned by the robot itself and never travel
#: on the wire (schemas/plan.schema.json lists the other three)
PRIMITIVES = ("flip", "flatten", "pair", "relay", "smooth")
#: a gripper that changes state may not have moved further than this since its last waypoint
STILL_TOLERANCE_M = 1e-3


class PlanError(ValueError):
    """A plan that cannot be made or must not be executed; ``code`` names the reason (``E_...``)."""

    def __init__(self, code: str, message: str):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


@dataclass(frozen=True)
class ReachBox:
    """An axis-aligned box (table frame, metres) a gripper can reach."""

    x_m: tuple[float, float]
    y_m: tuple[float, float]
    z_m: tuple[float, float]

    def contains(self, xyz_m) -> bool:
        x, y, z = (float(v) for v in xyz_m)
        return (self.x_m[0] <= x <= self.x_m[1] and self.y_m[0] <= y <= self.y_m[1]
                and self.z_m[0] <= z <= self.z_m[1])


@dataclass(frozen=True)
class Workspace:
    """Where the robot can reach and where its fixtures are (table frame, metres).

    The defaults fit the simulator's table (1.8 m x 1.3 m) and its default camera (view 1.28 m x
    0.96 m, ``schemas/camera.py``): the dowel stands behind the view, the paired bin to its
    right, both out of the camera's sight.

    Attributes
    ----------
    reach : arm name -> ReachBox the gripper of that arm can reach
    lay_area_x_m, lay_area_y_m : where a sock may be laid down flat (inside the camera's view)
    dowel_top_xyz_m : top centre of the vertical dowel socks are pulled over to turn them
    paired_bin_xyz_m : centre of the floor of the bin paired socks are dropped into
    grasp_z_m : gripper height when closing on a sock lying on the table
    approach_z_m : height of the approach above a grasp point
    lift_z_m : carrying height
    lay_z_m : height at which a held sock is drawn over the table when laying it down
    approach_back_m : the pre-grasp point lies this far back along the approach direction
    sock_length_m : sock length assumed when the perception gives no toe and no size
    """

    reach: dict = field(default_factory=lambda: {
        arm: ReachBox(x_m=(-0.90, 0.90), y_m=(-0.65, 0.70), z_m=(0.0, 0.75)) for arm in ARMS})
    lay_area_x_m: tuple[float, float] = (-0.60, 0.60)
    lay_area_y_m: tuple[float, float] = (-0.44, 0.44)
    dowel_top_xyz_m: tuple[float, float, float] = (0.0, 0.60, 0.30)
    paired_bin_xyz_m: tuple[float, float, float] = (0.80, -0.10, 0.0)
    grasp_z_m: float = 0.005
    approach_z_m: float = 0.10
    lift_z_m: float = 0.20
    lay_z_m: float = 0.02
    approach_back_m: float = 0.03
    sock_length_m: float = 0.24

    def in_lay_area(self, xy_m) -> bool:
        x, y = float(xy_m[0]), float(xy_m[1])
        return (self.lay_area_x_m[0] <= x <= self.lay_area_x_m[1]
                and self.lay_area_y_m[0] <= y <= self.lay_area_y_m[1])


DEFAULT_WORKSPACE = Workspace()


@dataclass(frozen=True)
class Waypoint:
    """One gripper target: ``arm`` moves to ``xyz_m`` with ``yaw_rad``, then sets ``gripper``."""

    arm: str
    xyz_m: tuple[float, float, float]
    yaw_rad: float
    gripper: str
    label: str

    def to_json(self) -> dict:
        return {"arm": self.arm,
                "pose_in_table": {"xyz_m": [float(v) for v in self.xyz_m],
                                  "yaw_rad": float(self.yaw_rad)},
                "gripper": self.gripper, "label": self.label}

    @classmethod
    def from_json(cls, data: dict) -> "Waypoint":
        try:
            pose = data["pose_in_table"]
            xyz = tuple(float(v) for v in pose["xyz_m"])
            yaw = float(pose["yaw_rad"])
            arm, gripper, label = str(data["arm"]), str(data["gripper"]), str(data["label"])
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanError("E_BAD_VALUE", f"waypoint is malformed ({type(exc).__name__}: {exc}); "
                            "needs arm, pose_in_table {xyz_m: [x, y, z], yaw_rad}, gripper, label")
        if len(xyz) != 3:
            raise PlanError("E_BAD_VALUE", f"waypoint xyz_m needs 3 numbers, got {len(xyz)}")
        return cls(arm=arm, xyz_m=xyz, yaw_rad=yaw, gripper=gripper, label=label)


@dataclass(frozen=True)
class Plan:
    """A primitive's plan: waypoints in execution order plus what it assumes about the socks.

    ``preconditions`` is a list of ``{"code", "sock_id", "text"}`` dicts (e.g. ``INSIDE_OUT``).
    """

    primitive: str
    sock_ids: tuple
    waypoints: tuple[Waypoint, ...]
    preconditions: tuple[dict, ...] = ()

    def to_json(self) -> dict:
        """The wire form (``schemas/plan.schema.json``)."""
        return {"schema": PLAN_SCHEMA, "primitive": self.primitive,
                "sock_ids": list(self.sock_ids),
                "preconditions": [dict(p) for p in self.preconditions],
                "waypoints": [w.to_json() for w in self.waypoints]}

    @classmethod
    def from_json(cls, data: dict) -> "Plan":
        """Parse the wire form; structural problems raise ``PlanError("E_BAD_VALUE")``."""
        if not isinstance(data, dict):
            raise PlanError("E_BAD_VALUE", f"a plan is a JSON object, got {type(data).__name__}")
        missing = [k for k in ("primitive", "sock_ids", "waypoints") if k not in data]
        if missing:
            raise PlanError("E_BAD_VALUE", f"plan lacks {', '.join(missing)}")
        if not isinstance(data["waypoints"], list) or not isinstance(data["sock_ids"], list):
            raise PlanError("E_BAD_VALUE", "plan waypoints and sock_ids must be lists")
        return cls(primitive=str(data["primitive"]), sock_ids=tuple(data["sock_ids"]),
                   waypoints=tuple(Waypoint.from_json(w) for w in data["waypoints"]),
                   preconditions=tuple(dict(p) for p in data.get("preconditions", [])))

    def find(self, label: str) -> Waypoint:
        """The first waypoint with ``label``; ``PlanError("E_BAD_VALUE")`` when there is none."""
        for w in self.waypoints:
            if w.label == label:
                return w
        raise PlanError("E_BAD_VALUE", f"{self.primitive} plan has no {label!r} waypoint")


def validate_plan(plan: Plan, *, workspace: Workspace = DEFAULT_WORKSPACE) -> Plan:
    """Check a plan is safe and sane to execute; return it unchanged or raise :class:`PlanError`.

    Codes: ``E_EMPTY`` (no waypoints), ``E_BAD_VALUE`` (unknown primitive / gripper state,
    non-finite numbers), ``E_UNKNOWN_ARM``, ``E_BELOW_TABLE`` (z < 0), ``E_UNREACHABLE`` (outside
    the arm's reach box), ``E_GRIPPER_MOVING`` (a gripper changes state while moving),
    ``E_GRIPPER_SEQUENCE`` (an arm's first waypoint is not open, an arm ends closed, or the plan
    never closes a gripper).
    """
    if plan.primitive not in PRIMITIVES:
        raise PlanError("E_BAD_VALUE", f"primitive must be one of {PRIMITIVES}, got {plan.primitive!r}")
    if not plan.waypoints:
        raise PlanError("E_EMPTY", "plan has no waypoints")
    last: dict[str, Waypoint] = {}
    closed_any = False
    for i, w in enumerate(plan.waypoints):
        where = f"waypoint {i} ({w.label!r})"
        if w.arm not in ARMS:
            raise PlanError("E_UNKNOWN_ARM", f"{where}: arm must be one of {ARMS}, got {w.arm!r}")
        if w.gripper not in GRIPPER_STATES:
            raise PlanError("E_BAD_VALUE", f"{where}: gripper must be one of {GRIPPER_STATES}, "
                            f"got {w.gripper!r}")
        if not all(math.isfinite(v) for v in (*w.xyz_m, w.yaw_rad)):
            raise PlanError("E_BAD_VALUE", f"{where}: pose has non-finite numbers {w.xyz_m}, {w.yaw_rad}")
        if w.xyz_m[2] < 0.0:
            raise PlanError("E_BELOW_TABLE", f"{where}: z = {w.xyz_m[2]:.3f} m is below the table top")
        box = workspace.reach.get(w.arm)
        if box is None or not box.contains(w.xyz_m):
            raise PlanError("E_UNREACHABLE", f"{where}: {tuple(round(v, 3) for v in w.xyz_m)} m is "
                            f"outside the {w.arm} arm's reach {box}")
        prev = last.get(w.arm)
        if prev is None:
            if w.gripper != "open":
                raise PlanError("E_GRIPPER_SEQUENCE", f"{where}: the {w.arm} arm starts open, so its "
                                "first waypoint must be open (approach before closing)")
        elif prev.gripper != w.gripper:
            moved_m = float(np.linalg.norm(np.subtract(w.xyz_m, prev.xyz_m)))
            if moved_m > STILL_TOLERANCE_M:
                raise PlanError("E_GRIPPER_MOVING", f"{where}: the {w.arm} gripper changes to "
                                f"{w.gripper} while moving {moved_m:.3f} m; open/close in place")
        closed_any |= w.gripper == "closed"
        last[w.arm] = w
    for arm, w in last.items():
        if w.gripper != "open":
            raise PlanError("E_GRIPPER_SEQUENCE", f"the {arm} arm ends closed; a plan must release")
    if not closed_any:
        raise PlanError("E_GRIPPER_SEQUENCE", "the plan never closes a gripper, so it grasps nothing")
    return plan
