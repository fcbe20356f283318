"""The executive's pure policy pieces: its limits, and the geometry it plans retries with.

Functions of perception messages (JSON dicts as the daemon sends them) and table points in metres;
no I/O, no simulator state.
"""

from __future__ import annotations

import math

import numpy as np

from sim.cell.mesh import nearest_inside

#: two attempts closer than this (m) are counted as attempts on the same sock
SAME_SOCK_RADIUS_M = 0.06
#: a sock whose centroid moved less than this (m) since a try at it has not moved
STUCK_RADIUS_M = 0.02
#: a failed flatten is regrasped across the bunch at these shares of its length, from the end
#: nearer the perceived opening: a bunch's rolled-back rim lies 0.2-0.5 of its length from one
#: end and the perceived opening is often a few centimetres off it, so with the primitive's 35 mm
#: tolerance the three points cover the rim wherever it lies in that range
BUNCH_REGRASP_SHARES = (0.3, 0.5, 0.7)
#: regrasp points lie at least this far (m) inside the perceived region
BUNCH_INSET_M = 0.015
#: a regrasp point is new when it lies this far (m) from every point tried on the same sock
REGRASP_CLEARANCE_M = 0.03
#: pairs the daemon gives a lower confidence than this are not binned: a wrong pair cannot be
#: undone, and true mates come with clearly higher confidences than non-mates
MIN_PAIR_CONFIDENCE = 0.1
#: a sock gone from one place and seen at another this near (m) is taken to have moved there
TRACK_RADIUS_M = 0.30
#: how long to keep asking when the daemon answers about an older frame than the one looked at
STALE_REPLY_WAIT_S = 5.0
#: a sock called bunched with a lower probability gets a second look before its first flatten:
#: true bunches come with probabilities near 1, flat socks mistaken for bunches mostly well below
SURE_BUNCHED_P = 0.9
#: a sock the daemon is unsure about is turned this far in place for a second look (half round:
#: another pose for the camera, nearly the same footprint, so it rarely has to slide aside)
RELAY_TURN_RAD = math.pi
#: a relay grasps the sock's centroid when it lies this far inside the perceived region (m)
RELAY_GRASP_DEPTH_M = 0.02


PRIMITIVE_NAMES = ("flip", "flatten", "pair", "relay", "smooth")



def sock_xy(sock: dict):
    """Where a sock is (its centroid on the table, else its opening): the key for counting tries."""
    lm = (sock.get("landmarks") or {}).get("opening") or {}
    for point in (sock.get("centroid_table_m"), lm.get("table_m")):
        if point is not None:
            return np.asarray(point, dtype=np.float64)[:2]
    return None


def swapped_ends(sock: dict) -> dict | None:
    """The sock with its opening and toe landmarks exchanged, or None without a toe table point.

    Telling the opening from the toe is the perception's most common confusion on a flat sock;
    when a grasp at the perceived opening did not work, the robot tries the other end.
    """
    lms = dict(sock.get("landmarks") or {})
    toe, opening = lms.get("toe"), lms.get("opening")
    if not toe or toe.get("table_m") is None:
        return None
    lms["opening"], lms["toe"] = toe, opening
    return {**sock, "landmarks": lms}


def with_opening(sock: dict, xy_m, approach) -> dict:
    """The sock with its opening landmark moved to the table point ``xy_m`` and its approach
    direction (unit ``(2,)``, pointing into the sock) set to ``approach``; the input is unchanged.

    For a regrasp the robot plans itself (a point it has not tried on the same bunch)."""
    lms = dict(sock.get("landmarks") or {})
    opening = dict(lms.get("opening") or {})
    z = 0.0
    if opening.get("table_m") is not None and len(opening["table_m"]) > 2:
        z = float(opening["table_m"][2])
    yaw = float(math.atan2(float(approach[1]), float(approach[0])))
    opening.update(table_m=[float(xy_m[0]), float(xy_m[1]), z], yaw_table_rad=yaw, theta_rad=yaw)
    lms["opening"] = opening
    return {**sock, "landmarks": lms}


def polygon_centroid(points) -> np.ndarray:
    """Area centroid ``(2,)`` of a closed polygon ``(N, 2)`` (the vertex mean when degenerate)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    q = np.roll(p, -1, axis=0)
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    area = cross.sum() / 2.0
    if abs(area) < 1e-12:
        return p.mean(axis=0)
    return ((p + q) * cross[:, None]).sum(axis=0) / (6.0 * area)


def bunch_regrasp_points(region_m, opening_xy, *, shares=BUNCH_REGRASP_SHARES,
                         inset_m: float = BUNCH_INSET_M) -> list:
    """Where to regrasp a bunch whose flatten failed: points on its principal axis at ``shares``
    of its length from the end nearer the perceived opening, each at least ``inset_m`` inside
    the outline (a point of the axis off the cloth moves to the nearest place on it).

    Parameters
    ----------
    region_m : (N, 2) float64, the perceived outline on the table (m), N >= 3
    opening_xy : (2,) the perceived opening (m)
    shares : fractions of the length, in the order to try
    inset_m : how far inside the outline a point must lie (m)

    Returns
    -------
    list of ``(xy (2,) float64, approach (2,) float64 unit)``, one per share; the approach points
    along the bunch, from the near end towards the far one (a pull draws the cloth back over the
    near end).
    """
    region = np.asarray(region_m, dtype=np.float64).reshape(-1, 2)
    if len(region) < 3:
        raise ValueError(f"region_m needs at least 3 points, got {len(region)}")
    axis = principal_axis(region)
    centre = polygon_centroid(region)
    t = (region - centre) @ axis
    t_open = float((np.asarray(opening_xy, dtype=np.float64).reshape(2) - centre) @ axis)
    t_min, t_max = float(t.min()), float(t.max())
    near, far = (t_min, t_max) if abs(t_open - t_min) <= abs(t_open - t_max) else (t_max, t_min)
    along = axis if far > near else -axis          # from the near end to the far end
    on_axis = np.array([centre + (near + share * (far - near)) * axis for share in shares])
    inside = nearest_inside(region, on_axis, depth=inset_m, cell=0.002)
    return [(xy, along.copy()) for xy in inside]


def principal_axis(points) -> np.ndarray | None:
    """Unit direction ``(2,)`` of the longest extent of ``(N, 2)`` points, or None (< 3 points)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 3:
        return None
    _, _, vt = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)
    return vt[0]


def is_flat(sock: dict) -> bool:
    return sock.get("mode") not in ("bunched", None)

