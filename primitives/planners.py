"""Plan the three sock primitives of the Berkeley PR2 demo from the daemon's perception.

A ``sock`` is one entry of the perception message (``sockd/perception/<camera>``): ``id``,
``mode``, ``inside_out``, ``landmarks`` with ``opening`` / ``heel`` / ``toe`` each
``{px, theta_rad, confidence, table_m}`` or null, and ``size_mm``. Only ``table_m`` points are
used (the plan lives in the table frame). ``yaw_table_rad`` (or, without it, ``theta_rad``) at
the opening is the approach direction in the table's xy plane, pointing from outside the sock into it (the smoothed-mask gradient of the
Berkeley code; the image-plane angle with y up equals the table-frame angle for the default
straight-down camera).
"""

from __future__ import annotations

import math

import numpy as np

from primitives.plan import DEFAULT_WORKSPACE, Plan, PlanError, Waypoint, Workspace, validate_plan

#: how far (m) a flattening pull moves the opening, as a share of the sock's length
FLATTEN_PULL_SHARE = 0.5
#: how far (m) smoothing draws a flat sock's opening along the table
SMOOTH_PULL_M = 0.06
#: how far below the dowel's top the rim is pulled down over it (m)
DOWEL_PULL_DOWN_M = 0.08
#: how high above the dowel the second gripper pulls the sock off it (m)
DOWEL_PULL_OFF_M = 0.30
#: pair drop height above the bin floor (m)
BIN_DROP_M = 0.08


def _landmark_xy(sock: dict, name: str):
    """``(xy (2,) float64, theta_rad)`` of a landmark with a table point, else None."""
    lm = (sock.get("landmarks") or {}).get(name)
    if not isinstance(lm, dict) or lm.get("table_m") is None:
        return None
    xy = np.asarray(lm["table_m"], dtype=np.float64).reshape(-1)[:2]
    # the daemon's table-frame yaw when it gives one (exact for any camera pose), else the
    # image angle, which equals it for the default straight-down camera
    theta = lm.get("yaw_table_rad", lm.get("theta_rad"))
    theta = lm.get("theta_rad") if theta is None else theta
    if xy.size != 2 or not np.all(np.isfinite(xy)):
        return None
    return xy, (float(theta) if theta is not None and math.isfinite(float(theta)) else None)


def _opening(sock: dict):
    """Opening point and unit approach direction (into the sock) of ``sock``."""
    if not isinstance(sock, dict) or "id" not in sock:
        raise PlanError("E_BAD_VALUE", f"a sock is a perception entry with an 'id', got {sock!r:.80}")
    found = _landmark_xy(sock, "opening")
    if found is None:
        raise PlanError("E_NO_LANDMARK", f"sock {sock['id']} has no opening landmark with a table_m "
                        "point (camera info and pose needed)")
    xy, theta = found
    toe = _landmark_xy(sock, "toe")
    if theta is None and toe is not None and np.linalg.norm(toe[0] - xy) > 1e-3:
        direction = (toe[0] - xy) / np.linalg.norm(toe[0] - xy)
    elif theta is None:
        raise PlanError("E_NO_LANDMARK", f"sock {sock['id']}: opening has no approach angle and no toe")
    else:
        direction = np.array([math.cos(theta), math.sin(theta)])
    return xy, direction


def _axis(sock: dict, opening_xy, approach, workspace: Workspace):
    """Where the flat sock's toe end lies: the toe landmark, else along the approach by its length."""
    toe = _landmark_xy(sock, "toe")
    if toe is not None and np.linalg.norm(toe[0] - opening_xy) > 0.03:
        return toe[0]
    return opening_xy + approach * _length_m(sock, workspace)


def _length_m(sock: dict, workspace: Workspace) -> float:
    size = sock.get("size_mm")
    if isinstance(size, dict):
        size = size.get("length") or size.get("length_mm")
    if isinstance(size, (list, tuple)) and size:
        size = max(float(s) for s in size if s is not None)
    if isinstance(size, (int, float)) and math.isfinite(size) and 80.0 <= size <= 450.0:
        return float(size) / 1000.0
    return workspace.sock_length_m


def _arm_for(xy) -> str:
    """The arm on the point's side of the table (x to the robot's right is the right arm)."""
    return "left" if float(xy[0]) < 0.0 else "right"


def _other(arm: str) -> str:
    return "right" if arm == "left" else "left"


def _yaw(direction) -> float:
    return float(math.atan2(direction[1], direction[0]))


def _wp(arm, xy, z, yaw, gripper, label) -> Waypoint:
    return Waypoint(arm=arm, xyz_m=(float(xy[0]), float(xy[1]), float(z)), yaw_rad=float(yaw),
                    gripper=gripper, label=label)


def _grasp(arm: str, xy, approach, workspace: Workspace, *, suffix: str = "") -> list[Waypoint]:
    """Approach from outside along ``approach``, descend, close, lift: four waypoints."""
    yaw = _yaw(approach)
    back = xy - approach * workspace.approach_back_m
    return [_wp(arm, back, workspace.approach_z_m, yaw, "open", "pre_grasp" + suffix),
            _wp(arm, xy, workspace.grasp_z_m, yaw, "open", "descend" + suffix),
            _wp(arm, xy, workspace.grasp_z_m, yaw, "closed", "grasp" + suffix),
            _wp(arm, xy, workspace.lift_z_m, yaw, "closed", "lift" + suffix)]


def _lay(arm: str, start_xy, end_xy, workspace: Workspace, *, gripper_after="open") -> list[Waypoint]:
    """Touch the held sock down at ``start_xy``, draw it to ``end_xy``, release, retreat."""
    yaw = _yaw(np.subtract(end_xy, start_xy))
    return [_wp(arm, start_xy, workspace.approach_z_m, yaw, "closed", "lay_above"),
            _wp(arm, start_xy, workspace.lay_z_m, yaw, "closed", "lay_start"),
            _wp(arm, end_xy, workspace.lay_z_m, yaw, "closed", "lay_end"),
            _wp(arm, end_xy, workspace.lay_z_m, yaw, gripper_after, "release"),
            _wp(arm, end_xy, workspace.approach_z_m, yaw, gripper_after, "retreat")]


def _mode(sock: dict) -> str | None:
    return sock.get("mode")


def _precondition(code: str, sock_id, text: str) -> dict:
    return {"code": code, "sock_id": sock_id, "text": text}


def plan_flip(sock: dict, *, workspace: Workspace = DEFAULT_WORKSPACE) -> Plan:
    """Turn an inside-out flat sock rightside-out over the dowel and lay it back where it was.

    One arm grasps the opening's rim, pulls it down over the dowel and lets go; the other grasps
    the sock on the dowel's top, pulls it off upwards (the sock comes off rightside-out) and lays
    it flat with its opening and toe back where they were.

    Raises
    ------
    PlanError
        ``E_NO_LANDMARK`` (no opening with a table point), ``E_PRECONDITION`` (the sock is
        bunched, or not known to be inside-out), or any code of :func:`validate_plan`.
    """
    opening_xy, approach = _opening(sock)
    sid = sock["id"]
    if _mode(sock) == "bunched":
        raise PlanError("E_PRECONDITION", f"sock {sid} is bunched; flatten it before flipping")
    if sock.get("inside_out") is not True:
        raise PlanError("E_PRECONDITION", f"sock {sid} is not known to be inside-out "
                        f"(inside_out={sock.get('inside_out')!r}); nothing to flip")
    toe_xy = _axis(sock, opening_xy, approach, workspace)
    dowel = np.asarray(workspace.dowel_top_xyz_m, dtype=np.float64)
    holder = _arm_for(opening_xy)
    puller = _other(holder)
    yaw = _yaw(approach)
    side = -1.0 if holder == "left" else 1.0
    retreat_xy = dowel[:2] + np.array([side * 0.15, -0.10])
    waypoints = _grasp(holder, opening_xy, approach, workspace)
    waypoints += [
        _wp(holder, dowel[:2], dowel[2] + 0.10, yaw, "closed", "over_dowel"),
        _wp(holder, dowel[:2], dowel[2] - DOWEL_PULL_DOWN_M, yaw, "closed", "on_dowel"),
        _wp(holder, dowel[:2], dowel[2] - DOWEL_PULL_DOWN_M, yaw, "open", "release_on_dowel"),
        _wp(holder, retreat_xy, dowel[2] + 0.15, yaw, "open", "clear_dowel"),
        _wp(puller, dowel[:2], dowel[2] + 0.10, yaw, "open", "above_dowel"),
        _wp(puller, dowel[:2], dowel[2] + 0.01, yaw, "open", "at_dowel_top"),
        _wp(puller, dowel[:2], dowel[2] + 0.01, yaw, "closed", "grasp_on_dowel"),
        _wp(puller, dowel[:2], dowel[2] + DOWEL_PULL_OFF_M, yaw, "closed", "pull_off"),
    ]
    waypoints += _lay(puller, opening_xy, toe_xy, workspace)
    plan = Plan(primitive="flip", sock_ids=(sid,), waypoints=tuple(waypoints), preconditions=(
        _precondition("FLAT", sid, "the sock lies flat (not bunched)"),
        _precondition("INSIDE_OUT", sid, "the sock is inside-out"),
        _precondition("OPENING_VISIBLE", sid, "the opening's rim can be grasped at the landmark")))
    return validate_plan(plan, workspace=workspace)


def _outside_m(workspace: Workspace, xy) -> float:
    """How far (m) a point lies outside the lay area (0 inside)."""
    x, y = float(xy[0]), float(xy[1])
    dx = max(workspace.lay_area_x_m[0] - x, 0.0, x - workspace.lay_area_x_m[1])
    dy = max(workspace.lay_area_y_m[0] - y, 0.0, y - workspace.lay_area_y_m[1])
    return math.hypot(dx, dy)


#: pull directions tried, in turns of this step (radians) either side of straight away
PULL_TURN_STEP_RAD = math.pi / 12


def _flatten_direction(grasp_xy, approach, length_m: float, workspace: Workspace):
    """A pull direction (unit, table xy) that keeps the drawn-out sock inside the lay area.

    The first choice pulls straight away from the bunch (against the approach); others turn it in
    15-degree steps, nearest first. Near a corner no direction may keep the whole sock in (it
    stretches back past the grasp point): then the release stays in the lay area and the sock's
    far end overshoots it least (the cloth slides back onto the table).
    """
    base = _yaw(-approach)
    pull_m = FLATTEN_PULL_SHARE * length_m
    n_steps = int(round(math.pi / PULL_TURN_STEP_RAD))
    best, best_overshoot = (None, None), math.inf
    for k in [0] + [j * sign for j in range(1, n_steps) for sign in (1, -1)] + [n_steps]:
        angle = base + k * PULL_TURN_STEP_RAD
        direction = np.array([math.cos(angle), math.sin(angle)])
        end_xy = grasp_xy + direction * pull_m
        if not workspace.in_lay_area(end_xy):
            continue
        overshoot = _outside_m(workspace, end_xy - direction * length_m)
        if overshoot == 0.0:
            return direction, end_xy
        if overshoot < best_overshoot - 1e-9:
            best, best_overshoot = (direction, end_xy), overshoot
    return best


def _draw_out(sid, grasp_xy, approach, length_m: float, workspace: Workspace) -> list[Waypoint]:
    """Grasp the opening, raise it a little and draw it ``FLATTEN_PULL_SHARE * length_m`` along
    the table in a direction that keeps a sock of ``length_m`` in the lay area, then let go."""
    direction, end_xy = _flatten_direction(grasp_xy, approach, length_m, workspace)
    if direction is None:
        raise PlanError("E_NO_ROOM", f"sock {sid}: no pull direction from {grasp_xy.round(3)} keeps "
                        "the sock inside the lay area")
    arm = _arm_for(grasp_xy)
    yaw = _yaw(direction)
    return _grasp(arm, grasp_xy, approach, workspace)[:3] + [
        _wp(arm, grasp_xy, workspace.lay_z_m + 0.04, yaw, "closed", "raise_opening"),
        _wp(arm, end_xy, workspace.lay_z_m, yaw, "closed", "draw_out"),
        _wp(arm, end_xy, workspace.lay_z_m, yaw, "open", "release"),
        _wp(arm, end_xy, workspace.approach_z_m, yaw, "open", "retreat"),
    ]


def plan_flatten(sock: dict, *, workspace: Workspace = DEFAULT_WORKSPACE) -> Plan:
    """Draw a bunched sock out flat: grasp its opening and pull it along the table, then release.

    The opening ends half a sock length from where it was grasped, in a direction that keeps the
    flat sock inside the lay area (away from the bunch where possible).

    Raises
    ------
    PlanError
        ``E_NO_LANDMARK``, ``E_PRECONDITION`` (the sock is not bunched), ``E_NO_ROOM`` (no pull
        direction keeps the sock in the lay area), or any code of :func:`validate_plan`.
    """
    grasp_xy, approach = _opening(sock)
    sid = sock["id"]
    if _mode(sock) != "bunched":
        raise PlanError("E_PRECONDITION", f"sock {sid} is {_mode(sock)!r}, not bunched; "
                        "nothing to flatten")
    waypoints = _draw_out(sid, grasp_xy, approach, workspace.sock_length_m, workspace)
    plan = Plan(primitive="flatten", sock_ids=(sid,), waypoints=tuple(waypoints), preconditions=(
        _precondition("BUNCHED", sid, "the sock is bunched"),
        _precondition("OPENING_VISIBLE", sid, "the opening can be grasped at the landmark")))
    return validate_plan(plan, workspace=workspace)


def plan_pair(sock_a: dict, sock_b: dict, *, workspace: Workspace = DEFAULT_WORKSPACE) -> Plan:
    """Lay ``sock_a`` onto its mate ``sock_b`` (ankles aligned), then move the pair to the bin.

    One arm takes ``sock_a`` at the ankle (its opening), touches it down on ``sock_b``'s opening
    and draws it along ``sock_b`` towards the toe; then the arm on ``sock_b``'s side grasps both
    openings together and drops the pair into the paired bin.

    Raises
    ------
    PlanError
        ``E_NO_LANDMARK``, ``E_SAME_SOCK``, ``E_PRECONDITION`` (a sock is bunched or inside-out),
        or any code of :func:`validate_plan`.
    """
    a_xy, a_dir = _opening(sock_a)
    b_xy, b_dir = _opening(sock_b)
    ida, idb = sock_a["id"], sock_b["id"]
    if ida == idb:
        raise PlanError("E_SAME_SOCK", f"cannot pair sock {ida} with itself")
    for s in (sock_a, sock_b):
        if _mode(s) == "bunched":
            raise PlanError("E_PRECONDITION", f"sock {s['id']} is bunched; flatten it before pairing")
        if s.get("inside_out") is True:
            raise PlanError("E_PRECONDITION", f"sock {s['id']} is inside-out; flip it before pairing")
    b_toe = _axis(sock_b, b_xy, b_dir, workspace)
    carrier = _arm_for(a_xy)
    waypoints = _grasp(carrier, a_xy, a_dir, workspace)
    lay = _lay(carrier, b_xy, b_toe, workspace)
    lay[1] = _wp(carrier, b_xy, workspace.lay_z_m, lay[1].yaw_rad, "closed", "place_on_mate")
    waypoints += lay
    bagger = _arm_for(b_xy)
    waypoints += _grasp(bagger, b_xy, b_dir, workspace, suffix="_pair")
    bin_xyz = np.asarray(workspace.paired_bin_xyz_m, dtype=np.float64)
    yaw = _yaw(b_dir)
    waypoints += [
        _wp(bagger, bin_xyz[:2], bin_xyz[2] + workspace.lift_z_m, yaw, "closed", "over_bin"),
        _wp(bagger, bin_xyz[:2], bin_xyz[2] + BIN_DROP_M, yaw, "closed", "in_bin"),
        _wp(bagger, bin_xyz[:2], bin_xyz[2] + BIN_DROP_M, yaw, "open", "drop_in_bin"),
        _wp(bagger, bin_xyz[:2], bin_xyz[2] + workspace.lift_z_m, yaw, "open", "leave_bin"),
    ]
    plan = Plan(primitive="pair", sock_ids=(ida, idb), waypoints=tuple(waypoints), preconditions=(
        _precondition("FLAT", ida, "flat"), _precondition("FLAT", idb, "flat"),
        _precondition("RIGHTSIDE_OUT", ida, "rightside-out"),
        _precondition("RIGHTSIDE_OUT", idb, "rightside-out"),
        _precondition("MATES", ida, f"socks {ida} and {idb} are mates")))
    return validate_plan(plan, workspace=workspace)


def plan_relay(sock: dict, *, grasp_xy_m, turn_rad: float = math.pi / 2,
               workspace: Workspace = DEFAULT_WORKSPACE) -> Plan:
    """Pick a sock up at ``grasp_xy_m``, turn it by ``turn_rad`` about that point and lay it back.

    For a second look from a different pose when a decision was unsure (the Berkeley executive
    re-took a picture; on a table the robot moves the sock instead). The grasp point should lie
    well inside the sock (e.g. the deepest point of its region), since no landmark is needed.

    Parameters
    ----------
    sock : perception entry (only ``id`` is used)
    grasp_xy_m : (2,) table point to pick the sock at (m)
    turn_rad : in-plane turn about the grasp point (radians, counter-clockwise seen from above)

    Raises
    ------
    PlanError
        ``E_BAD_VALUE`` (no id, a non-finite point or turn), ``E_UNREACHABLE`` (the point is outside
        the lay area) or any code of :func:`validate_plan`.
    """
    if not isinstance(sock, dict) or "id" not in sock:
        raise PlanError("E_BAD_VALUE", f"a sock is a perception entry with an 'id', got {sock!r:.80}")
    xy = np.asarray(grasp_xy_m, dtype=np.float64).reshape(-1)
    if xy.size != 2 or not np.all(np.isfinite(xy)) or not math.isfinite(float(turn_rad)):
        raise PlanError("E_BAD_VALUE", f"relay needs a finite grasp point (x, y) and turn, got "
                        f"{grasp_xy_m!r}, {turn_rad!r}")
    if not workspace.in_lay_area(xy):
        raise PlanError("E_UNREACHABLE", f"sock {sock['id']}: grasp point {xy.round(3)} is outside the "
                        "lay area")
    sid = sock["id"]
    arm = _arm_for(xy)
    yaw0 = 0.0
    yaw1 = math.atan2(math.sin(float(turn_rad)), math.cos(float(turn_rad)))
    waypoints = [
        _wp(arm, xy, workspace.approach_z_m, yaw0, "open", "pre_grasp"),
        _wp(arm, xy, workspace.grasp_z_m, yaw0, "open", "descend"),
        _wp(arm, xy, workspace.grasp_z_m, yaw0, "closed", "grasp"),
        _wp(arm, xy, workspace.lift_z_m, yaw0, "closed", "lift"),
        _wp(arm, xy, workspace.lift_z_m, yaw1, "closed", "turn"),
        _wp(arm, xy, workspace.grasp_z_m, yaw1, "closed", "lay_start"),
        _wp(arm, xy, workspace.grasp_z_m, yaw1, "open", "release"),
        _wp(arm, xy, workspace.approach_z_m, yaw1, "open", "retreat"),
    ]
    plan = Plan(primitive="relay", sock_ids=(sid,), waypoints=tuple(waypoints), preconditions=(
        _precondition("GRASPABLE", sid, "the grasp point lies on the sock"),))
    return validate_plan(plan, workspace=workspace)


def plan_smooth(sock: dict, *, workspace: Workspace = DEFAULT_WORKSPACE) -> Plan:
    """Lay a flat sock out again by its opening: grasp the opening's rim and draw it a short way
    along the table, so the sock comes to lie sideways (heel to the side), its natural flat state,
    as the Berkeley executive smoothed socks before pairing them.

    Raises
    ------
    PlanError
        ``E_NO_LANDMARK``, ``E_PRECONDITION`` (the sock is bunched), ``E_NO_ROOM`` or any code of
        :func:`validate_plan`.
    """
    grasp_xy, approach = _opening(sock)
    sid = sock["id"]
    if _mode(sock) == "bunched":
        raise PlanError("E_PRECONDITION", f"sock {sid} is bunched; flatten it instead")
    waypoints = _draw_out(sid, grasp_xy, approach, SMOOTH_PULL_M / FLATTEN_PULL_SHARE, workspace)
    plan = Plan(primitive="smooth", sock_ids=(sid,), waypoints=tuple(waypoints), preconditions=(
        _precondition("FLAT", sid, "the sock lies flat"),
        _precondition("OPENING_VISIBLE", sid, "the opening can be grasped at the landmark")))
    return validate_plan(plan, workspace=workspace)
