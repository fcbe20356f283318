"""The simulator's ground truth: where each sock lies, in which state, and what a plan does to it.

Pure (numpy and cv2, no pybullet, no I/O). Outcomes come from this ground truth only, never from
the daemon's perception:

* a grasp meant for a sock's opening succeeds when it lies within ``opening_tolerance_m`` of the
  true opening rim (the segment across the sock through the opening landmark, a few mm inside
  the cloth; for a bunched sock the rolled-back rim);
* **flip**: a flat sock grasped at its opening is pulled over the dowel and comes off turned the
  other way (inside-out becomes rightside-out; a rightside-out sock becomes inside-out, a wrong
  flip) and is laid flat with its opening at the plan's ``lay_start`` and its toe towards
  ``lay_end``; any other grasp leaves it as it was;
* **flatten**: a bunched sock grasped at its opening is drawn out flat, the opening let go at the
  plan's ``release`` point, the sock stretching back towards where it was grasped; a bunched sock
  grasped elsewhere stays bunched and is dragged half way (left bunched elsewhere); a flat sock
  grasped at the opening is drawn out as a smooth draws it and lies sideways after (a wrong
  flatten all the same);
* **relay**: a sock picked up anywhere on its cloth is laid back turned about the grasp point
  (for a second look from another pose); never wrong, it changes only the pose;
* **smooth**: a flat sock grasped at its opening and drawn along the table lies sideways after;
* **pair**: sock A grasped at its opening and laid onto sock B's opening, then both grasped at B's
  opening, go to the paired bin; correct only when A and B are true mates. Any failed grasp or
  placement leaves both where they were.

A sock laid down where it would overlap another or leave the camera's view slides to the nearest
free spot (a simulator simplification: cloth physics is not modelled).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import cv2
import numpy as np

from schemas.vocab import FLAT_MODES
from sim.world.specs import SockSpec, right_pair

#: table cell size for overlap tests (m)
OCCUPANCY_CELL_M = 0.004


@dataclass(frozen=True)
class SockLook:
    """A sock's shape in one state, in its own frame (mm, y down like an image; origin and axes of
    ``sim.world``'s sock frame), and its texture for the renderer.

    Attributes
    ----------
    outline_mm : (N, 2) float64, the outline in the sock frame
    landmarks_mm : name -> (2,) float64 (``opening``, ``heel``, ``toe``)
    rgba : (H, W, 4) uint8 texture or None; pixel ``(col, row)`` shows the sock-frame point
        ``origin_mm + (col, row) / px_per_mm``
    """

    outline_mm: np.ndarray
    landmarks_mm: dict
    rgba: np.ndarray | None = None
    origin_mm: tuple[float, float] = (0.0, 0.0)
    px_per_mm: float = 1.0


LookProvider = Callable[[Any, str, bool], SockLook]


@dataclass
class SockState:
    """One simulated sock: identity, true state, and its placement on the table (or in the bin)."""

    index: int
    spec: Any
    pair_id: int | None
    mode: str
    inside_out: bool
    xy_m: np.ndarray
    yaw_rad: float
    place: str = "table"
    binned_with: int | None = None
    version: int = 0                  # bumped at every change (the renderer re-meshes)

    def pairs_with(self, other: "SockState") -> bool:
        """A right pair: mates, or two socks of one multipack (``sim.world.right_pair``)."""
        if isinstance(self.spec, SockSpec) and isinstance(other.spec, SockSpec):
            return right_pair(self.spec, other.spec)
        return self.pair_id is not None and self.pair_id == other.pair_id

    @property
    def flat(self) -> bool:
        return self.mode in FLAT_MODES


@dataclass(frozen=True)
class Rules:
    """Tolerances of the outcome rules (metres)."""

    opening_tolerance_m: float = 0.035
    place_tolerance_m: float = 0.05
    #: a grasp point within this of a sock's outline counts as touching it
    touch_margin_m: float = 0.01
    #: a laid-down sock keeps this clearance from the others and from the view's edge
    clearance_m: float = 0.01

    def __post_init__(self) -> None:
        for name in ("opening_tolerance_m", "place_tolerance_m", "touch_margin_m", "clearance_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"Rules.{name} must be >= 0, got {getattr(self, name)}")


def pair_misaligned_reason(place_error_m: float, grasp_error_m: float, rules: Rules) -> str:
    """Why a pair attempt failed: each distance to the mate's opening against its tolerance, the
    one that was over first."""
    checks = [("laid", place_error_m, rules.place_tolerance_m),
              ("pair grasp", grasp_error_m, rules.opening_tolerance_m)]
    checks.sort(key=lambda c: c[1] <= c[2])  # failed checks first; sort is stable
    parts = [f"{what} {err * 1000:.0f} mm from the mate's opening "
             f"({'over' if err > tol else 'within'} the {tol * 1000:.0f} mm tolerance)"
             for what, err, tol in checks]
    return f"ankles not aligned: {'; '.join(parts)}; put back"


@dataclass
class Outcome:
    """What one executed plan did, judged from the ground truth."""

    primitive: str
    success: bool
    reason: str
    socks: tuple[int, ...] = ()
    wrong: bool = False               # a flip of a rightside-out / flatten of a flat / non-mate pair
    grasp_error_m: float | None = None

    def to_json(self) -> dict:
        return {"primitive": self.primitive, "success": self.success, "reason": self.reason,
                "socks": list(self.socks), "wrong": self.wrong,
                "grasp_error_m": None if self.grasp_error_m is None else round(self.grasp_error_m, 4)}


def _rot(yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s], [s, c]])


def frame_to_table(points_mm, xy_m, yaw_rad) -> np.ndarray:
    """Sock-frame points (mm, y down) to the table frame (m): flip y, scale, rotate, translate.

    Seen from the straight-down camera (image +x = table +x, image +y = table -y) the sock then
    looks exactly like its texture, rotated by ``yaw_rad`` counter-clockwise.
    """
    p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 2) * np.array([1e-3, -1e-3])
    return p @ _rot(yaw_rad).T + np.asarray(xy_m, dtype=np.float64)


def pose_aligning(look: SockLook, opening_xy_m, toward_xy_m) -> tuple[np.ndarray, float]:
    """Placement that puts the opening landmark at ``opening_xy_m`` with the toe towards a point."""
    local = frame_to_table(np.stack([look.landmarks_mm["opening"], look.landmarks_mm["toe"]]),
                           (0.0, 0.0), 0.0)
    axis_local = local[1] - local[0]
    target = np.asarray(toward_xy_m, dtype=np.float64) - np.asarray(opening_xy_m, dtype=np.float64)
    if np.linalg.norm(target) < 1e-6:
        target = axis_local
    yaw = math.atan2(target[1], target[0]) - math.atan2(axis_local[1], axis_local[0])
    yaw = math.atan2(math.sin(yaw), math.cos(yaw))
    xy = np.asarray(opening_xy_m, dtype=np.float64) - _rot(yaw) @ local[0]
    return xy, yaw


#: the opening rim ends this far inside the sock's side edges (as the landmarks lie inside the edge)
RIM_INSET_MM = 6.0


def opening_rim_mm(outline_mm, opening_mm) -> np.ndarray:
    """The opening rim in the sock frame: ``(2, 2)`` end points (mm) of the cut through the
    outline along the sock frame's y at the opening landmark's x, on the stretch that holds the
    landmark, ``RIM_INSET_MM`` short of the edges (the landmark itself when the cut is narrower).

    Parameters
    ----------
    outline_mm : (N, 2) float64 sock outline (sock frame: the leg along +x from the opening)
    opening_mm : (2,) the opening landmark
    """
    poly = np.asarray(outline_mm, dtype=np.float64).reshape(-1, 2)
    o = np.asarray(opening_mm, dtype=np.float64).reshape(2)
    if len(poly) < 3:
        raise ValueError(f"outline needs at least 3 points, got {len(poly)}")
    x = o[0]
    p, q = poly, np.roll(poly, -1, axis=0)
    crosses = (p[:, 0] - x) * (q[:, 0] - x) < 0
    crosses |= (p[:, 0] == x) & (q[:, 0] != x)
    t = (x - p[crosses, 0]) / (q[crosses, 0] - p[crosses, 0])
    ys = np.sort(p[crosses, 1] + t * (q[crosses, 1] - p[crosses, 1]))
    lo, hi = o[1], o[1]
    for y0, y1 in zip(ys[0::2], ys[1::2]):
        if y0 - RIM_INSET_MM <= o[1] <= y1 + RIM_INSET_MM:
            lo, hi = min(o[1], y0 + RIM_INSET_MM), max(o[1], y1 - RIM_INSET_MM)
            break
    return np.array([[x, lo], [x, hi]])


def _point_segment_distance(point, a, b) -> float:
    ab = b - a
    denom = float(ab @ ab)
    t = 0.0 if denom == 0.0 else float(np.clip((point - a) @ ab / denom, 0.0, 1.0))
    return float(np.linalg.norm(point - (a + t * ab)))


def _point_polygon_distance(point, polygon) -> float:
    """Distance from a point to a polygon (0 inside)."""
    contour = np.asarray(polygon, dtype=np.float32).reshape(-1, 1, 2)
    d = cv2.pointPolygonTest(contour, (float(point[0]), float(point[1])), True)
    return max(0.0, -float(d))


class Table:
    """The socks on the table and in the bin, with the outcome rules.

    Parameters
    ----------
    socks : the sock states (indices 0..n-1)
    looks : ``looks(spec, mode, inside_out) -> SockLook`` (cached here)
    view_x_m, view_y_m : the area socks must stay in (the camera's view, less a margin)
    rules : tolerances
    rng : randomness for the flat mode a flattened sock ends in
    """

    def __init__(self, socks: list[SockState], *, looks: LookProvider, view_x_m, view_y_m,
                 rules: Rules = Rules(), rng: np.random.Generator):
        self.socks = list(socks)
        self._looks = looks
        self._cache: dict = {}
        self.view_x_m = (float(view_x_m[0]), float(view_x_m[1]))
        self.view_y_m = (float(view_y_m[0]), float(view_y_m[1]))
        if not (self.view_x_m[0] < self.view_x_m[1] and self.view_y_m[0] < self.view_y_m[1]):
            raise ValueError(f"view bounds must be increasing, got {view_x_m}, {view_y_m}")
        self.rules = rules
        self.rng = rng

    # ---- geometry -------------------------------------------------------------------------
    def look(self, sock: SockState) -> SockLook:
        key = (sock.index, sock.mode, sock.inside_out)
        if key not in self._cache:
            self._cache[key] = self._looks(sock.spec, sock.mode, sock.inside_out)
        return self._cache[key]

    def outline_m(self, sock: SockState, *, mode=None, xy_m=None, yaw_rad=None) -> np.ndarray:
        look = self.look(sock) if mode is None else self._look_for(sock, mode)
        return frame_to_table(look.outline_mm, sock.xy_m if xy_m is None else xy_m,
                              sock.yaw_rad if yaw_rad is None else yaw_rad)

    def _look_for(self, sock: SockState, mode: str, inside_out: bool | None = None) -> SockLook:
        key = (sock.index, mode, sock.inside_out if inside_out is None else inside_out)
        if key not in self._cache:
            self._cache[key] = self._looks(sock.spec, key[1], key[2])
        return self._cache[key]

    def landmark_m(self, sock: SockState, name: str) -> np.ndarray:
        return frame_to_table(self.look(sock).landmarks_mm[name], sock.xy_m, sock.yaw_rad)[0]

    def on_table(self) -> list[SockState]:
        return [s for s in self.socks if s.place == "table"]

    # ---- free space -----------------------------------------------------------------------
    def _grid_shape(self):
        w = int(math.ceil((self.view_x_m[1] - self.view_x_m[0]) / OCCUPANCY_CELL_M))
        h = int(math.ceil((self.view_y_m[1] - self.view_y_m[0]) / OCCUPANCY_CELL_M))
        return h, w

    def _cells(self, outline_m: np.ndarray) -> np.ndarray:
        cx = (outline_m[:, 0] - self.view_x_m[0]) / OCCUPANCY_CELL_M
        cy = (outline_m[:, 1] - self.view_y_m[0]) / OCCUPANCY_CELL_M
        return np.round(np.column_stack([cx, cy])).astype(np.int32)

    def occupancy(self, *, exclude: tuple[int, ...] = ()) -> np.ndarray:
        """(H, W) bool cells covered by the socks on the table (with clearance), except ``exclude``."""
        grid = np.zeros(self._grid_shape(), dtype=np.uint8)
        for s in self.on_table():
            if s.index not in exclude:
                cv2.fillPoly(grid, [self._cells(self.outline_m(s))], 1)
        margin = int(math.ceil(self.rules.clearance_m / OCCUPANCY_CELL_M))
        if margin:
            grid = cv2.dilate(grid, np.ones((2 * margin + 1, 2 * margin + 1), np.uint8))
        return grid.astype(bool)

    def fits(self, outline_m: np.ndarray, occupied: np.ndarray) -> bool:
        """Whether an outline lies inside the view and on no occupied cell."""
        m = self.rules.clearance_m
        if (outline_m[:, 0].min() < self.view_x_m[0] + m or outline_m[:, 0].max() > self.view_x_m[1] - m
                or outline_m[:, 1].min() < self.view_y_m[0] + m
                or outline_m[:, 1].max() > self.view_y_m[1] - m):
            return False
        mask = np.zeros(occupied.shape, dtype=np.uint8)
        cv2.fillPoly(mask, [self._cells(outline_m)], 1)
        return not np.any(occupied & mask.astype(bool))

    def free_pose(self, sock: SockState, mode: str, xy_m, yaw_rad: float, *,
                  exclude: tuple[int, ...] = ()) -> tuple[np.ndarray, float]:
        """The nearest placement to ``(xy_m, yaw_rad)`` where ``sock`` in ``mode`` fits.

        Searches shifts in growing rings (2 cm steps up to 60 cm) and then turns; falls back to the
        asked pose when nothing fits (the sock then overlaps another).
        """
        occupied = self.occupancy(exclude=(sock.index, *exclude))
        look = self._look_for(sock, mode)
        base = np.asarray(xy_m, dtype=np.float64)
        for turn in (0.0, math.pi / 4, -math.pi / 4, math.pi / 2, -math.pi / 2, math.pi):
            yaw = yaw_rad + turn
            for r in np.arange(0.0, 0.61, 0.02):
                n_dir = 1 if r == 0 else max(8, int(2 * math.pi * r / 0.02))
                for k in range(n_dir):
                    a = 2 * math.pi * k / n_dir
                    xy = base + r * np.array([math.cos(a), math.sin(a)])
                    if self.fits(frame_to_table(look.outline_mm, xy, yaw), occupied):
                        return xy, yaw
        return base, yaw_rad

    def scan_free_pose(self, sock: SockState, mode: str, *, rng: np.random.Generator,
                       occupied: np.ndarray | None = None, step_m: float = 0.02,
                       n_turns: int = 12) -> tuple[np.ndarray, float] | None:
        """Any placement of ``sock`` in ``mode`` that fits: every point of a ``step_m`` grid over
        the view at ``n_turns`` turns, tried in random order; None when the view is full."""
        occupied = self.occupancy(exclude=(sock.index,)) if occupied is None else occupied
        outline = self._look_for(sock, mode).outline_mm
        xs = np.arange(self.view_x_m[0], self.view_x_m[1], step_m)
        ys = np.arange(self.view_y_m[0], self.view_y_m[1], step_m)
        yaws = np.arange(n_turns) * (2 * math.pi / n_turns) - math.pi
        grid = np.array(np.meshgrid(np.arange(len(xs)), np.arange(len(ys)), np.arange(n_turns))).reshape(3, -1).T
        for i, j, k in grid[rng.permutation(len(grid))]:
            xy = np.array([xs[i], ys[j]])
            if self.fits(frame_to_table(outline, xy, yaws[k]), occupied):
                return xy, float(yaws[k])
        return None

    def place(self, sock: SockState, *, mode: str, inside_out: bool, xy_m, yaw_rad: float) -> None:
        """Set a sock's new state and lay it at the nearest free spot to the asked pose."""
        sock.inside_out = bool(inside_out)
        xy, yaw = self.free_pose(sock, mode, xy_m, yaw_rad) if sock.place == "table" else (xy_m, yaw_rad)
        sock.mode = mode
        sock.xy_m = np.asarray(xy, dtype=np.float64)
        sock.yaw_rad = float(yaw)
        sock.version += 1

    # ---- judging grasps -------------------------------------------------------------------
    def touched(self, xy_m, *, exclude: tuple[int, ...] = ()) -> SockState | None:
        """The sock on the table a gripper closing at ``xy_m`` takes hold of (or a held sock laid
        down there lands on), or None: a sock under the fingers before one merely within
        ``touch_margin_m`` of them, then the one laid down last (on top when several overlap).
        Socks in ``exclude`` (indices) are skipped."""
        best, best_key = None, None
        for s in self.on_table():
            if s.index in exclude:
                continue
            d = _point_polygon_distance(xy_m, self.outline_m(s))
            if d <= self.rules.touch_margin_m:
                key = (d == 0.0, s.version)
                if best_key is None or key >= best_key:
                    best, best_key = s, key
        return best

    def opening_rim_m(self, sock: SockState) -> np.ndarray:
        """The true opening rim, ``(2, 2)`` table points (m): the segment across the sock through
        the opening landmark (the middle of the rim, a few mm inside the cloth), ending
        ``RIM_INSET_MM`` inside the sock's side edges (for a bunched sock, across the rolled-back
        rim)."""
        look = self.look(sock)
        rim = opening_rim_mm(look.outline_mm, look.landmarks_mm["opening"])
        return frame_to_table(rim, sock.xy_m, sock.yaw_rad)

    def opening_error_m(self, sock: SockState, xy_m) -> float:
        """Distance (m) from a grasp point to the sock's true opening rim."""
        return _point_segment_distance(np.asarray(xy_m, dtype=np.float64)[:2], *self.opening_rim_m(sock))

    # ---- primitives -----------------------------------------------------------------------
    def apply(self, primitive: str, points: dict, *, turn_rad: float = 0.0) -> Outcome:
        """Apply an executed plan. ``points`` maps plan labels to table xy (see module docstring):
        flip needs ``grasp``, ``lay_start``, ``lay_end``; flatten ``grasp``, ``release``; pair
        ``grasp``, ``place_on_mate``, ``grasp_pair``; relay ``grasp``, ``release`` (and the
        gripper's turn between them, ``turn_rad``)."""
        pts = {k: np.asarray(v, dtype=np.float64)[:2] for k, v in points.items()}
        if primitive == "relay":
            return self._relay(pts, float(turn_rad))
        if primitive == "smooth":
            return self._smooth(pts)
        if primitive == "flip":
            return self._flip(pts)
        if primitive == "flatten":
            return self._flatten(pts)
        if primitive == "pair":
            return self._pair(pts)
        raise ValueError(f"unknown primitive {primitive!r}; use flip, flatten, pair, relay or smooth")

    def _smooth(self, pts) -> Outcome:
        """A flat sock grasped at its opening and drawn along the table comes to lie sideways
        (its natural flat state), the opening where it is let go; else it is left as it was."""
        sock = self.touched(pts["grasp"])
        if sock is None:
            return Outcome("smooth", False, "the grasp closed on no sock")
        err = self.opening_error_m(sock, pts["grasp"])
        if not sock.flat:
            return Outcome("smooth", False, "the sock is bunched: drawing it out needs a flatten",
                           (sock.index,), grasp_error_m=err)
        if err > self.rules.opening_tolerance_m:
            return Outcome("smooth", False, f"grasp {err * 1000:.0f} mm from the opening: it slipped, "
                           "left as it was", (sock.index,), grasp_error_m=err)
        pull = pts["release"] - pts["grasp"]
        new_look = self._look_for(sock, "sideways")
        xy, yaw = pose_aligning(new_look, pts["release"], pts["release"] - pull)
        self.place(sock, mode="sideways", inside_out=sock.inside_out, xy_m=xy, yaw_rad=yaw)
        return Outcome("smooth", True, "drawn out, lies sideways", (sock.index,), grasp_error_m=err)

    def _relay(self, pts, turn_rad: float) -> Outcome:
        """A sock picked up anywhere on its cloth moves rigidly with the gripper: turned by
        ``turn_rad`` about the grasp point and laid at ``release`` (then slides to free space)."""
        sock = self.touched(pts["grasp"])
        if sock is None:
            return Outcome("relay", False, "the grasp closed on no sock")
        grasp = pts["grasp"]
        xy = pts["release"] + _rot(turn_rad) @ (sock.xy_m - grasp)
        self.place(sock, mode=sock.mode, inside_out=sock.inside_out, xy_m=xy,
                   yaw_rad=math.atan2(math.sin(sock.yaw_rad + turn_rad), math.cos(sock.yaw_rad + turn_rad)))
        return Outcome("relay", True, f"turned {math.degrees(turn_rad):.0f} deg and laid back",
                       (sock.index,))

    def _flip(self, pts) -> Outcome:
        sock = self.touched(pts["grasp"])
        if sock is None:
            return Outcome("flip", False, "the grasp closed on no sock")
        err = self.opening_error_m(sock, pts["grasp"])
        wrong = not sock.inside_out
        if not sock.flat:
            return Outcome("flip", False, "the sock is bunched; it does not go over the dowel",
                           (sock.index,), wrong=wrong, grasp_error_m=err)
        if err > self.rules.opening_tolerance_m:
            return Outcome("flip", False, f"grasp {err * 1000:.0f} mm from the opening: the rim "
                           "was missed, the sock is left as it was", (sock.index,), wrong=wrong,
                           grasp_error_m=err)
        new_look = self._look_for(sock, sock.mode, not sock.inside_out)
        xy, yaw = pose_aligning(new_look, pts["lay_start"], pts["lay_end"])
        self.place(sock, mode=sock.mode, inside_out=not sock.inside_out, xy_m=xy, yaw_rad=yaw)
        reason = ("turned rightside-out and laid flat" if not wrong
                  else "was rightside-out: turned inside-out (wrong flip)")
        return Outcome("flip", True, reason, (sock.index,), wrong=wrong, grasp_error_m=err)

    def _flatten(self, pts) -> Outcome:
        sock = self.touched(pts["grasp"])
        if sock is None:
            return Outcome("flatten", False, "the grasp closed on no sock")
        err = self.opening_error_m(sock, pts["grasp"])
        wrong = sock.flat
        pull = pts["release"] - pts["grasp"]
        if err > self.rules.opening_tolerance_m:
            if sock.flat:
                return Outcome("flatten", False, f"grasp {err * 1000:.0f} mm from the opening of a "
                               "flat sock: it slipped, left as it was", (sock.index,), wrong=True,
                               grasp_error_m=err)
            self.place(sock, mode=sock.mode, inside_out=sock.inside_out,
                       xy_m=sock.xy_m + 0.5 * pull, yaw_rad=sock.yaw_rad)
            return Outcome("flatten", False, f"grasp {err * 1000:.0f} mm from the opening: dragged, "
                           "still bunched", (sock.index,), grasp_error_m=err)
        if sock.flat:
            # drawn along the table by its opening, as a smooth does: it comes to lie sideways
            mode = "sideways"
        else:
            mode = str(self.rng.choice(FLAT_MODES, p=[0.6, 0.2, 0.2]))
        new_look = self._look_for(sock, mode)
        xy, yaw = pose_aligning(new_look, pts["release"], pts["release"] - pull)
        self.place(sock, mode=mode, inside_out=sock.inside_out, xy_m=xy, yaw_rad=yaw)
        reason = "drawn out flat" if not wrong else "was already flat: dragged (wrong flatten)"
        return Outcome("flatten", True, reason, (sock.index,), wrong=wrong, grasp_error_m=err)

    def _pair(self, pts) -> Outcome:
        a = self.touched(pts["grasp"])
        if a is None:
            return Outcome("pair", False, "the first grasp closed on no sock")
        err_a = self.opening_error_m(a, pts["grasp"])
        if err_a > self.rules.opening_tolerance_m:
            return Outcome("pair", False, f"first grasp {err_a * 1000:.0f} mm from the opening",
                           (a.index,), grasp_error_m=err_a)
        # the sock A is laid onto: the one under the point before a neighbour at the margin (a
        # neighbour laid down later once stole the placement from the mate under the fingers)
        b = self.touched(pts["place_on_mate"], exclude=(a.index,))
        if b is None:
            return Outcome("pair", False, "sock laid onto no other sock; put back", (a.index,),
                           grasp_error_m=err_a)
        err_place = self.opening_error_m(b, pts["place_on_mate"])
        err_b = self.opening_error_m(b, pts["grasp_pair"])
        if err_place > self.rules.place_tolerance_m or err_b > self.rules.opening_tolerance_m:
            return Outcome("pair", False, pair_misaligned_reason(err_place, err_b, self.rules),
                           (a.index, b.index), grasp_error_m=err_a)
        correct = a.pairs_with(b)
        for s, other in ((a, b), (b, a)):
            s.place = "bin"
            s.binned_with = other.index
            s.version += 1
        return Outcome("pair", True, "true mates, in the bin" if correct else
                       "NOT mates, in the bin (wrong pair)", (a.index, b.index), wrong=not correct,
                       grasp_error_m=err_a)

    # ---- completion -----------------------------------------------------------------------
    def status(self) -> dict:
        """Ground-truth completion: every sock flat and rightside-out, mates binned together,
        strays left on the table."""
        problems = []
        for s in self.socks:
            if s.inside_out:
                problems.append(f"sock {s.index} inside-out")
            if not s.flat:
                problems.append(f"sock {s.index} bunched")
            if s.pair_id is None and s.place != "table":
                problems.append(f"stray {s.index} was binned")
            if s.pair_id is not None:
                if s.place != "bin":
                    problems.append(f"sock {s.index} not paired")
                elif not s.pairs_with(self.socks[s.binned_with]):
                    problems.append(f"sock {s.index} binned with a non-mate")
        return {"complete": not problems, "problems": problems,
                "on_table": sum(s.place == "table" for s in self.socks),
                "in_bin": sum(s.place == "bin" for s in self.socks)}


def make_layout(specs: list, *, modes: list[str], inside_out: list[bool], looks: LookProvider,
                view_x_m, view_y_m, rng: np.random.Generator, rules: Rules = Rules(),
                poses: list | None = None) -> Table:
    """Scatter socks (non-overlapping, with ``rules.clearance_m`` between them) in the view:
    random poses unless ``poses`` gives ``(xy_m, yaw_rad)`` (or None) per sock. A crowded table
    is scattered afresh (up to ``LAYOUT_ATTEMPTS`` times) rather than letting socks overlap."""
    if not (len(specs) == len(modes) == len(inside_out)):
        raise ValueError(f"specs, modes and inside_out need the same length, got {len(specs)}, "
                         f"{len(modes)}, {len(inside_out)}")
    for i, mode in enumerate(modes):
        if mode not in (*FLAT_MODES, "bunched"):
            raise ValueError(f"sock {i}: unknown mode {mode!r}")
    table = Table([], looks=looks, view_x_m=view_x_m, view_y_m=view_y_m, rules=rules, rng=rng)
    for attempt in range(LAYOUT_ATTEMPTS):
        last = attempt == LAYOUT_ATTEMPTS - 1
        if _scatter(table, specs, modes, inside_out, poses, rng=rng, last_attempt=last):
            break
    return table


#: a crowded table is scattered afresh this many times before socks are squeezed in
LAYOUT_ATTEMPTS = 8


def _scatter(table: Table, specs, modes, inside_out, poses, *, rng: np.random.Generator,
             last_attempt: bool) -> bool:
    """One try at scattering the socks onto ``table`` (its sock list is replaced). A sock without
    a given pose that finds no free spot in 300 random draws fails the try, except on the last
    one, where the whole view is scanned and, failing that, the nearest free spot to the centre
    (or an overlap) is taken."""
    table.socks = []
    for i, (spec, mode, inv) in enumerate(zip(specs, modes, inside_out)):
        sock = SockState(index=i, spec=spec, pair_id=getattr(spec, "pair_id", None), mode=mode,
                         inside_out=bool(inv), xy_m=np.zeros(2), yaw_rad=0.0, place="limbo")
        table.socks.append(sock)
        given = poses[i] if poses is not None else None
        occupied = table.occupancy(exclude=(i,))
        look = table.look(sock)
        placed = False
        for _ in range(300 if given is None else 0):
            xy = np.array([rng.uniform(*table.view_x_m), rng.uniform(*table.view_y_m)])
            yaw = float(rng.uniform(-math.pi, math.pi))
            if table.fits(frame_to_table(look.outline_mm, xy, yaw), occupied):
                sock.xy_m, sock.yaw_rad, placed = xy, yaw, True
                break
        sock.place = "table"
        if not placed and given is None:
            if not last_attempt:
                return False
            # a crowded table: scan the whole view (2 cm grid, 12 turns) in random order
            found = table.scan_free_pose(sock, mode, rng=rng, occupied=occupied)
            if found is not None:
                (sock.xy_m, sock.yaw_rad), placed = found, True
        if not placed:
            xy0, yaw0 = (given if given is not None else ((0.0, 0.0), 0.0))
            sock.xy_m, sock.yaw_rad = table.free_pose(sock, mode, xy0, float(yaw0))
            sock.xy_m = np.asarray(sock.xy_m, dtype=np.float64)
    return True
