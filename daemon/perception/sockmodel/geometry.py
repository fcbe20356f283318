"""Parametrized sock models: contour generators and legal sets (pure, vectorised over candidates).

Three models, as in Wang et al. 2011 (Sec. IV-C):

* **side** (sideways socks): the sock is a bent tube opening -> joint -> toe of one width, with a
  rounded toe. Parameters (image pixels): ``toe_x, toe_y, joint_x, joint_y, opening_x, opening_y,
  toe_radius, width``. The heel is the outer corner at the joint; its side of the tube is fixed
  by ``heel_sign`` (+1: the left normal of the opening->joint direction, -1: the right one), and
  the legal set keeps the heel convex (the tube may only bend away from the heel side).
* **heel** (heel up / heel down): the same tube without a visible heel corner; the joint may bend
  a little either way.
* **bunched**: a straight tube between two end points, with a toe radius and a half width on each
  side of the rolled-over opening, which lies ``opening_distance`` from end A (the rolled, inside
  out part is A's side). Parameters: ``a_x, a_y, b_x, b_y, radius_a, radius_b, half_width_a,
  half_width_b, opening_distance``.

Every generator works on a batch ``params`` of shape ``(K, P)`` and returns polygons of shape
``(K, M, 2)`` with a fixed vertex count ``M`` per model (closed implicitly), plus per-vertex
length weights for the mean distance from the model to the observed contour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SIDE_PARAMS = ("toe_x", "toe_y", "joint_x", "joint_y", "opening_x", "opening_y",
               "toe_radius", "width")
BUNCHED_PARAMS = ("a_x", "a_y", "b_x", "b_y", "radius_a", "radius_b", "half_width_a",
                  "half_width_b", "opening_distance")

# vertices per part: enough that the polygon is within ~1 mm of the ideal curve at 3 px/mm
_N_STRAIGHT = 5      # interior points on each straight side
_N_ARC = 5           # points on a quarter circle (ends included)
_N_EDGE = 3          # interior points on the opening edge / toe front


@dataclass(frozen=True)
class ModelBounds:
    """Physical limits of a legal sock model, in millimetres and radians.

    Attributes
    ----------
    width_mm : (min, max) tube width (side / heel models) or 2x half width (bunched)
    length_mm : (min, max) overall length from opening to toe (or end to end)
    max_bend_rad : largest bend at the joint (side: away from the heel only; heel: either way)
    min_toe_fraction : smallest toe radius as a fraction of the half width
    """

    width_mm: tuple[float, float] = (25.0, 160.0)
    length_mm: tuple[float, float] = (50.0, 600.0)
    max_bend_rad: float = np.deg2rad(120.0)
    heel_max_bend_rad: float = np.deg2rad(40.0)
    min_toe_fraction: float = 0.3


DEFAULT_BOUNDS = ModelBounds()


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norm = np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])
    return v / np.maximum(norm, 1e-9)[..., None], norm


def _perp(u: np.ndarray) -> np.ndarray:
    """Left normal (-u_y, u_x) of direction vectors (..., 2)."""
    return np.stack([-u[..., 1], u[..., 0]], axis=-1)


_LERP_T = {n: (np.arange(1, n + 1) / (n + 1))[None, :, None] for n in (_N_STRAIGHT, _N_EDGE)}
_ARC_PHI = np.linspace(0.0, np.pi / 2, _N_ARC)
_ARC_COS = np.cos(_ARC_PHI)[None, :, None]
_ARC_SIN = np.sin(_ARC_PHI)[None, :, None]
_ARC_T = np.linspace(0.0, 1.0, _N_ARC)[None, :]


def _lerp_interior(p: np.ndarray, q: np.ndarray, n: int) -> np.ndarray:
    """n points strictly between p and q, (K, 2) each -> (K, n, 2)."""
    t = _LERP_T[n] if n in _LERP_T else (np.arange(1, n + 1) / (n + 1))[None, :, None]
    return p[:, None, :] + (q - p)[:, None, :] * t


def _quarter_arc(centre: np.ndarray, start_dir: np.ndarray, end_dir: np.ndarray,
                 radius: np.ndarray) -> np.ndarray:
    """Quarter circle from centre + r*start_dir to centre + r*end_dir (orthonormal dirs)."""
    r = radius[:, None, None]
    return centre[:, None, :] + (r * start_dir[:, None, :]) * _ARC_COS + \
        (r * end_dir[:, None, :]) * _ARC_SIN


def _rounded_end(tip: np.ndarray, axis: np.ndarray, side: np.ndarray, half_width: np.ndarray,
                 radius: np.ndarray) -> np.ndarray:
    """End cap of a tube whose extreme point is ``tip``, from the ``+side`` edge to ``-side``.

    axis: unit direction pointing out of the tube at the tip; side: unit normal.
    """
    r = radius
    inset = tip - r[:, None] * axis
    c_plus = inset + (half_width - r)[:, None] * side
    c_minus = inset - (half_width - r)[:, None] * side
    arc_plus = _quarter_arc(c_plus, side, axis, r)
    front = _lerp_interior(c_plus + r[:, None] * axis, c_minus + r[:, None] * axis, _N_EDGE)
    arc_minus = _quarter_arc(c_minus, axis, -side, r)
    return np.concatenate([arc_plus, front, arc_minus], axis=1)


def polygon_weights(poly: np.ndarray) -> np.ndarray:
    """Length each vertex stands for (half of each adjacent edge), normalised to sum 1."""
    d = np.empty_like(poly)
    d[:, :-1] = poly[:, 1:] - poly[:, :-1]
    d[:, -1] = poly[:, 0] - poly[:, -1]
    edge = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])    # edge m: vertex m -> m + 1
    w = np.empty_like(edge)
    w[:, 1:] = edge[:, 1:] + edge[:, :-1]
    w[:, 0] = edge[:, 0] + edge[:, -1]
    return w / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)


def _check_batch(params: np.ndarray, n_params: int, name: str) -> np.ndarray:
    params = np.asarray(params, dtype=np.float64)
    if params.ndim == 1:
        params = params[None, :]
    if params.ndim != 2 or params.shape[1] != n_params:
        raise ValueError(f"{name} parameters need shape (K, {n_params}), got {params.shape}")
    if not np.all(np.isfinite(params)):
        raise ValueError(f"{name} parameters must be finite")
    return params


def tube_frames(params: np.ndarray) -> dict[str, np.ndarray]:
    """Directions and bend of the side / heel tube for a batch ``(K, 8)``.

    Returns
    -------
    dict with ``u_leg``, ``u_foot`` (K, 2) unit directions opening->joint and joint->toe,
    ``leg_len``, ``foot_len`` (K,), ``bend_rad`` (K,) signed turn from leg to foot (positive
    turns toward the left normal of the leg).
    """
    toe, joint, opening = params[:, 0:2], params[:, 2:4], params[:, 4:6]
    u_leg, leg_len = _unit(joint - opening)
    u_foot, foot_len = _unit(toe - joint)
    cross = u_leg[:, 0] * u_foot[:, 1] - u_leg[:, 1] * u_foot[:, 0]
    dot = np.sum(u_leg * u_foot, axis=1)
    return {"u_leg": u_leg, "u_foot": u_foot, "leg_len": leg_len, "foot_len": foot_len,
            "bend_rad": np.arctan2(cross, dot)}


def _heel_signs(heel_sign, k: int) -> np.ndarray:
    s = np.broadcast_to(np.asarray(heel_sign, dtype=np.float64), (k,))
    if not np.all((s == -1.0) | (s == 0.0) | (s == 1.0)):
        raise ValueError(f"heel_sign must be +1 / -1 (side model) or 0 (heel model), got {heel_sign}")
    return s


def tube_polygon(params: np.ndarray, *, heel_sign, inset_px: float = 0.0,
                 frames: dict | None = None) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Outline of the side / heel model (see :func:`tube_anchors`).

    Returns
    -------
    polygon : (K, M, 2) float64 vertices (x, y), closed implicitly
    weights : (K, M) float64 length weights summing to 1 per polygon
    landmarks : dict ``opening``, ``heel``, ``toe`` -> (K, 2) float64
    """
    anchors, landmarks = tube_anchors(params, heel_sign=heel_sign, inset_px=inset_px,
                                      frames=frames)
    return outline_from_anchors(anchors), outline_weights(anchors), landmarks


def outline_from_anchors(anchors: np.ndarray) -> np.ndarray:
    """The side / heel outline (K, M, 2) from its anchors (K, 18, 2): the straight runs
    between them filled in at once."""
    return np.matmul(_TUBE_OUTLINE, anchors)


def outline_weights(anchors: np.ndarray) -> np.ndarray:
    """:func:`polygon_weights` of the side / heel outline, from its anchors (K, 18, 2) -> (K, M).

    Each outline edge is a fixed share of one anchor edge (the straight runs are cut evenly),
    so the 18 anchor edge lengths give all M outline edge lengths in one product."""
    d = np.empty_like(anchors)
    np.subtract(anchors[:, 1:], anchors[:, :-1], out=d[:, :-1])
    np.subtract(anchors[:, 0], anchors[:, -1], out=d[:, -1])
    edge = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) @ _TUBE_EDGE_SHARE.T  # (K, M)
    w = edge.copy()                                      # vertex m: edges m - 1 and m
    w[:, 1:] += edge[:, :-1]
    w[:, 0] += edge[:, -1]
    return w / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)


def check_tube_batch(params, heel_sign) -> tuple[np.ndarray, np.ndarray]:
    """Validated side / heel parameters ``(K, 8)`` float64 and heel signs ``(K,)`` (raises
    ValueError): pass them on with ``checked=True`` to skip the checks in the cost loop."""
    params = _check_batch(params, len(SIDE_PARAMS), "tube")
    return params, _heel_signs(heel_sign, len(params))


def tube_anchors(params: np.ndarray, *, heel_sign, inset_px: float = 0.0,
                 frames: dict | None = None,
                 checked: bool = False) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Corners and arc points of the side / heel model's outline.

    The outline (:func:`tube_polygon`) adds evenly spaced points on the straight runs between
    consecutive anchors, so the anchors alone, as a closed polygon, are the same curve: a
    point's distance to the outline needs only them (18 edges instead of 44).

    The tube bends about its inner corner at the joint (the pivot), so the outer side runs round
    the pivot on a circular arc of radius ``width``: the rounded heel of a sideways sock.

    Parameters
    ----------
    params : (K, 8) float64, see ``SIDE_PARAMS`` (pixels)
    heel_sign : scalar or (K,) of +1 / -1 (side model: which side of the tube holds the heel)
        or 0 (heel up/down model: the outer side of whichever way it bends is rounded, and its
        "heel" point carries no meaning)
    inset_px : landmarks are moved this far inside the outline (toward the sock's inside)
    frames : ``tube_frames(params)`` when already computed (e.g. for :func:`tube_legal`)
    checked : ``params`` and ``heel_sign`` come from :func:`check_tube_batch`

    Returns
    -------
    anchors : (K, 18, 2) float64 (outer opening corner, heel arc, toe arcs, pivot, inner
        opening corner), closed implicitly
    landmarks : dict ``opening``, ``heel``, ``toe`` -> (K, 2) float64
    """
    params, signs = (params, heel_sign) if checked else check_tube_batch(params, heel_sign)
    k = len(params)
    toe, joint, opening = params[:, 0:2], params[:, 2:4], params[:, 4:6]
    r = params[:, 6:7]
    w = params[:, 7:8]
    h = 0.5 * w
    fr = tube_frames(params) if frames is None else frames
    u_leg, u_foot, bend = fr["u_leg"], fr["u_foot"], fr["bend_rad"]
    # heel model: the rounded side is the outside of the bend
    s = np.where(signs == 0.0, np.where(bend > 0, -1.0, 1.0), signs)[:, None]
    n_leg = _perp(u_leg)
    n_foot = _perp(u_foot)
    # (one preallocated array filled in place: this runs for every candidate of the descent)
    out = np.empty((k, 18, 2))
    sh_leg = (s * h) * n_leg
    np.add(opening, sh_leg, out=out[:, 0])                          # outer opening corner
    np.subtract(opening, sh_leg, out=out[:, 17])                    # inner opening corner
    # miter at the joint: (n1 + n2) / (1 + n1.n2) has length 1 / cos(bend / 2)
    dot = n_leg[:, 0] * n_foot[:, 0] + n_leg[:, 1] * n_foot[:, 1]
    miter = (n_leg + n_foot) / np.maximum(1.0 + dot, 1e-6)[:, None]
    pivot = np.subtract(joint, (s * h) * miter, out=out[:, 16])
    # heel arc about the pivot, radius w, from the leg's outer normal to the foot's (the
    # normals turn by the bend, as the directions do)
    phi = np.arctan2(s[:, 0] * n_leg[:, 1], s[:, 0] * n_leg[:, 0])[:, None] + bend[:, None] * _ARC_T
    heel_arc = out[:, 1:1 + _N_ARC]
    np.multiply(w, np.cos(phi), out=heel_arc[..., 0])
    np.multiply(w, np.sin(phi), out=heel_arc[..., 1])
    heel_arc += pivot[:, None, :]
    bis = heel_arc[:, _N_ARC // 2] - pivot
    bis = bis / np.maximum(np.sqrt(bis[:, 0] * bis[:, 0] + bis[:, 1] * bis[:, 1]), 1e-9)[:, None]
    heel = pivot + (w - inset_px) * bis
    side = s * n_foot
    # toe cap (as _rounded_end): quarter arcs about two centres set back from the tip
    inset_c = toe - r * u_foot
    off = (h - r) * side
    rs, ru = (r * side)[:, None, :], (r * u_foot)[:, None, :]
    np.add((inset_c + off)[:, None], rs * _ARC_COS + ru * _ARC_SIN, out=out[:, 6:11])
    np.add((inset_c - off)[:, None], ru * _ARC_COS - rs * _ARC_SIN, out=out[:, 11:16])
    return out, {"opening": opening + inset_px * u_leg, "heel": heel,
                 "toe": toe - inset_px * u_foot}


def _outline_matrix(sequence: list[tuple], n_anchors: int) -> np.ndarray:
    """Constant (M, n_anchors) matrix whose rows place each outline vertex: ("p", i) anchor i,
    ("l", i, j, n) n points strictly between anchors i and j (as ``_lerp_interior``)."""
    rows = []
    for item in sequence:
        if item[0] == "p":
            rows.append(np.eye(n_anchors)[item[1]])
        else:
            _, i, j, n = item
            for t in np.arange(1, n + 1) / (n + 1):
                row = np.zeros(n_anchors)
                row[i], row[j] = 1.0 - t, t
                rows.append(row)
    return np.array(rows)


# side / heel outline from 18 anchors: outer opening corner, heel arc (5), toe arc on the heel
# side (5), toe arc on the other side (5), pivot, inner opening corner
_TUBE_OUTLINE = _outline_matrix(
    [("p", 0), ("l", 0, 1, _N_STRAIGHT)] + [("p", i) for i in range(1, 6)]
    + [("l", 5, 6, _N_STRAIGHT)] + [("p", i) for i in range(6, 11)] + [("l", 10, 11, _N_EDGE)]
    + [("p", i) for i in range(11, 16)] + [("l", 15, 16, _N_STRAIGHT), ("p", 16),
                                           ("l", 16, 17, _N_STRAIGHT), ("p", 17),
                                           ("l", 17, 0, _N_EDGE)], 18)



def _edge_shares(outline: np.ndarray) -> np.ndarray:
    """(M, A) matrix: outline edge m (vertex m -> m + 1) is ``share`` of anchor edge a (anchor a
    -> a + 1), for an ``outline`` matrix whose consecutive rows step along one anchor edge."""
    n_anchors = outline.shape[1]
    step = np.roll(outline, -1, axis=0) - outline
    shares = np.zeros_like(outline)
    for m, row in enumerate(step):
        i, j = np.flatnonzero(np.abs(row) > 1e-12)
        a = i if (i + 1) % n_anchors == j else j
        shares[m, a] = abs(row[a])
    return shares


_TUBE_EDGE_SHARE = _edge_shares(_TUBE_OUTLINE)


def _bunched_corner_indices() -> np.ndarray:
    """Vertices of :func:`bunched_polygon` that are not inside a straight run: as a closed
    polygon they trace the same curve (cf. :func:`tube_anchors`), with 24 edges instead of 50."""
    cap = [*range(_N_ARC), *range(_N_ARC + _N_EDGE, 2 * _N_ARC + _N_EDGE)]     # the two arcs
    n_cap = 2 * _N_ARC + _N_EDGE
    cap_b = 2 + _N_STRAIGHT
    qb_minus = cap_b + n_cap + _N_STRAIGHT
    cap_a = qb_minus + 2 + _N_STRAIGHT
    return np.array([0, 1, *(cap_b + i for i in cap), qb_minus, qb_minus + 1,
                     *(cap_a + i for i in cap)])


#: see :func:`_bunched_corner_indices`
BUNCHED_CORNERS = _bunched_corner_indices()


def bunched_polygon(params: np.ndarray, *,
                    inset_px: float = 0.0) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Outline of the bunched model.

    Parameters
    ----------
    params : (K, 9) float64, see ``BUNCHED_PARAMS`` (pixels)

    Returns
    -------
    polygon : (K, M, 2) float64, closed implicitly
    weights : (K, M) float64
    landmarks : dict ``opening`` (K, 2): centre of the opening line moved ``inset_px`` onto the
        rolled (A) side; ``toe`` (K, 2): end B's tip moved ``inset_px`` inside; ``opening_a`` /
        ``opening_b`` (K, 2): the opening line's ends on the outline
    """
    params = _check_batch(params, len(BUNCHED_PARAMS), "bunched")
    a, b = params[:, 0:2], params[:, 2:4]
    ra, rb, ha, hb, d = (params[:, i] for i in range(4, 9))
    u, _ = _unit(b - a)
    n = _perp(u)
    q = a + d[:, None] * u
    cap_b = _rounded_end(b, u, n, hb, rb)                 # from +n side to -n side at B
    cap_a = _rounded_end(a, -u, -n, ha, ra)               # from -n side to +n side at A
    qa_plus, qb_plus = q + ha[:, None] * n, q + hb[:, None] * n
    qa_minus, qb_minus = q - ha[:, None] * n, q - hb[:, None] * n
    parts = [qa_plus[:, None], qb_plus[:, None], _lerp_interior(qb_plus, cap_b[:, 0], _N_STRAIGHT),
             cap_b, _lerp_interior(cap_b[:, -1], qb_minus, _N_STRAIGHT), qb_minus[:, None],
             qa_minus[:, None], _lerp_interior(qa_minus, cap_a[:, 0], _N_STRAIGHT), cap_a,
             _lerp_interior(cap_a[:, -1], qa_plus, _N_STRAIGHT)]
    poly = np.concatenate(parts, axis=1)
    mid_plus = 0.5 * (qa_plus + qb_plus)
    mid_minus = 0.5 * (qa_minus + qb_minus)
    return poly, polygon_weights(poly), {"opening": q - inset_px * u, "toe": b - inset_px * u,
                                          "opening_a": mid_plus, "opening_b": mid_minus}


def tube_legal(params: np.ndarray, *, heel_sign, px_per_mm: float,
               bounds: ModelBounds = DEFAULT_BOUNDS, frames: dict | None = None,
               checked: bool = False) -> np.ndarray:
    """Which candidates of the side (``heel_sign`` +-1) or heel (``heel_sign`` 0) model are legal.

    ``heel_sign`` is a scalar or a (K,) array, and ``frames`` and ``checked`` optional, as in
    :func:`tube_anchors`.

    Legal: width and length within ``bounds``; toe radius between ``min_toe_fraction`` and 1 of
    the half width; the bend within the limit (side: only away from the heel, so the heel corner is
    convex; heel model: a small bend either way); both tube segments long enough that the inner
    miter and the toe cap do not fold over (so the outline is a simple polygon).

    Returns
    -------
    (K,) bool
    """
    params, s = (params, heel_sign) if checked else check_tube_batch(params, heel_sign)
    fr = tube_frames(params) if frames is None else frames
    r, w = params[:, 6], params[:, 7]
    h = 0.5 * w
    wmin, wmax = (x * px_per_mm for x in bounds.width_mm)
    lmin, lmax = (x * px_per_mm for x in bounds.length_mm)
    bend = fr["bend_rad"]
    # turning toward +n puts the outer (convex) corner on -n: the heel side must be the outside
    turn_away = -s * bend
    bend_ok = np.where(s == 0.0, np.abs(bend) <= bounds.heel_max_bend_rad,
                       (turn_away >= 0.0) & (turn_away <= bounds.max_bend_rad))
    inner_reach = h * np.tan(np.minimum(np.abs(bend), 3.0) / 2)
    total = fr["leg_len"] + fr["foot_len"]
    return ((w >= wmin) & (w <= wmax) & (r >= bounds.min_toe_fraction * h) & (r <= h)
            & bend_ok & (total >= lmin) & (total <= lmax)
            & (fr["leg_len"] >= inner_reach + 0.25 * h)
            & (fr["foot_len"] >= inner_reach + r + 0.1 * h))


def bunched_legal(params: np.ndarray, *, px_per_mm: float,
                  bounds: ModelBounds = DEFAULT_BOUNDS) -> np.ndarray:
    """Which bunched candidates are legal: (K,) bool.

    Half widths within half the width bounds, radii between ``min_toe_fraction`` and 1 of their
    half width, the opening clear of both rounded ends, the length within bounds.
    """
    params = _check_batch(params, len(BUNCHED_PARAMS), "bunched")
    length = np.linalg.norm(params[:, 2:4] - params[:, 0:2], axis=1)
    ra, rb, ha, hb, d = (params[:, i] for i in range(4, 9))
    hmin, hmax = (0.5 * x * px_per_mm for x in bounds.width_mm)
    lmin, lmax = (x * px_per_mm for x in bounds.length_mm)
    f = bounds.min_toe_fraction
    return ((ha >= hmin) & (ha <= hmax) & (hb >= hmin) & (hb <= hmax)
            & (ra >= f * ha) & (ra <= ha) & (rb >= f * hb) & (rb <= hb)
            & (d >= ra + 0.1 * ha) & (d <= length - rb - 0.1 * hb)
            & (length >= lmin) & (length <= lmax))


def polygon_is_simple(polygon: np.ndarray) -> bool:
    """True when a closed polygon (M, 2) has no two non-adjacent edges that cross (O(M^2))."""
    p = np.asarray(polygon, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
        raise ValueError(f"polygon needs shape (M>=3, 2), got {p.shape}")
    q = np.roll(p, -1, axis=0)
    m = len(p)

    def orient(a, b, c):
        return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - \
            (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])

    a1, a2 = p[:, None, :], q[:, None, :]
    b1, b2 = p[None, :, :], q[None, :, :]
    d1, d2 = orient(a1, a2, b1), orient(a1, a2, b2)
    d3, d4 = orient(b1, b2, a1), orient(b1, b2, a2)
    cross = (d1 * d2 < 0) & (d3 * d4 < 0)
    i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    adjacent = (np.abs(i - j) <= 1) | (np.abs(i - j) == m - 1)
    return not bool(np.any(cross & ~adjacent))
