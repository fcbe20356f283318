"""Cost of a sock model against one observed sock, and its fit by coordinate descent (pure).

The cost of a candidate is ``C = beta * C_S / shape_scale + (1 - beta) * C_A`` with the shape cost
``C_S = alpha * d(model -> contour) + (1 - alpha) * d(contour -> model)`` (mean nearest-neighbour
distances in millimetres; model -> contour read from a distance transform of the observed contour,
contour -> model as exact point-to-segment distances) and the appearance cost ``C_A`` a weighted
sum of ``1 - response`` of the landmark detectors at the predicted landmarks, read from response
grids by bilinear interpolation. Everything is vectorised over a batch of candidates, and the
coordinate descent runs all initialisations of a model in lockstep, so one numpy evaluation scores
every move of every initialisation at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np

from daemon.perception.sockmodel import geometry as geo

# ---------------------------------------------------------------------------------------------
# grids read by bilinear interpolation


@dataclass(frozen=True)
class Grid:
    """Values on a regular grid over the image: cell (i, j) sits at ``origin + (j, i) * cell_px``.

    Attributes
    ----------
    values : (GH, GW) float32 or float64
    origin_px : (x0, y0) of cell (0, 0)
    cell_px : grid spacing in pixels
    outside : value of the points beyond the grid: "edge" repeats the border, "distance" adds
        the distance beyond the border (for distance transforms)
    """

    values: np.ndarray
    origin_px: tuple[float, float]
    cell_px: float
    outside: str = "edge"

    def sample(self, points_px: np.ndarray) -> np.ndarray:
        """Bilinear read at points ``(..., 2)`` (x, y) -> ``(...)`` float64."""
        gh, gw = self.values.shape
        pts = np.asarray(points_px, dtype=np.float64)
        flat = pts.reshape(-1, 2)
        gx = (flat[:, 0] - self.origin_px[0]) * (1.0 / self.cell_px)
        gy = (flat[:, 1] - self.origin_px[1]) * (1.0 / self.cell_px)
        cx, cy = _clamp(gx, gw), _clamp(gy, gh)
        out = _bilinear(self.values.reshape(-1), gh, gw, cx, cy, None)
        if self.outside == "distance":
            ex, ey = gx - cx, gy - cy
            # the fit's grids hold its candidates with a margin: mostly nothing to add
            if ex.any() or ey.any():
                out = out + self.cell_px * np.sqrt(ex * ex + ey * ey)
        return out.reshape(pts.shape[:-1])


def _clamp(g: np.ndarray, size: int) -> np.ndarray:
    """Grid coordinates clamped to [0, size - 1] (np.clip, without its wrapper's cost)."""
    return np.minimum(np.maximum(g, 0.0), size - 1.0)


def _bilinear(flat: np.ndarray, gh: int, gw: int, gx: np.ndarray, gy: np.ndarray,
              channel: np.ndarray | None) -> np.ndarray:
    """Bilinear reads of grids stacked as ``flat`` ((C,) GH, GW raveled) at grid coordinates
    (gx, gy) (N,) already clamped to the border (:func:`_clamp`: scipy's ``mode="nearest"``);
    ``channel`` (N,) or None."""
    x0 = np.minimum(gx.astype(np.intp), max(gw - 2, 0))
    y0 = np.minimum(gy.astype(np.intp), max(gh - 2, 0))
    fx, fy = gx - x0, gy - y0
    i00 = y0 * gw + x0 if channel is None else (channel * gh + y0) * gw + x0
    dx = 1 if gw > 1 else 0
    dy = gw if gh > 1 else 0
    # the four corners as takes from shifted views (no index arithmetic per corner)
    wx = 1.0 - fx
    top = np.take(flat, i00) * wx
    top += np.take(flat[dx:], i00) * fx
    bottom = np.take(flat[dy:], i00) * wx
    bottom += np.take(flat[dy + dx:], i00) * fx
    top *= 1.0 - fy
    bottom *= fy
    top += bottom
    return top


@dataclass(frozen=True)
class GridStack:
    """Several grids of one geometry read together: one bilinear gather for many reads.

    Attributes
    ----------
    values : (C, GH, GW) float64, channel c is grid ``names[c]``
    names : the channel names; origin_px, cell_px : as :class:`Grid` (``outside`` is "edge")
    """

    values: np.ndarray
    names: tuple[str, ...]
    origin_px: tuple[float, float]
    cell_px: float

    @classmethod
    def from_grids(cls, grids: dict[str, Grid]) -> dict[tuple, "GridStack"]:
        """Stack the "edge" grids that share origin, cell and shape: key -> GridStack."""
        groups: dict[tuple, list[str]] = {}
        for name, g in grids.items():
            if g.outside == "edge":
                groups.setdefault((g.origin_px, g.cell_px, g.values.shape), []).append(name)
        return {key: cls(np.stack([grids[n].values for n in names]), tuple(names), key[0], key[1])
                for key, names in groups.items()}

    def sample(self, reads: list[tuple[str, np.ndarray]]) -> list[np.ndarray]:
        """Bilinear reads of named channels at points ``(..., 2)``; same values as
        ``Grid.sample`` (beyond the border the edge repeats)."""
        pts = np.concatenate([p.reshape(-1, 2) for _, p in reads])
        chan = np.concatenate([np.full(p.size // 2, self.names.index(n), np.intp)
                               for n, p in reads])
        out = self.sample_channels(pts, chan)
        split = np.cumsum([p.size // 2 for _, p in reads])[:-1]
        return [v.reshape(p.shape[:-1]) for v, (_, p) in zip(np.split(out, split), reads)]

    def sample_channels(self, points_px: np.ndarray, channels: np.ndarray) -> np.ndarray:
        """Bilinear reads at points (N, 2), each of its own channel (N,) int -> (N,)."""
        _, gh, gw = self.values.shape
        gx = (points_px[:, 0] - self.origin_px[0]) * (1.0 / self.cell_px)
        gy = (points_px[:, 1] - self.origin_px[1]) * (1.0 / self.cell_px)
        return _bilinear(self.values.reshape(-1), gh, gw, _clamp(gx, gw), _clamp(gy, gh), channels)


def contour_distance_grid(contour_px: np.ndarray, *, margin_px: float,
                          cell_px: float = 1.0) -> Grid:
    """Distance (px) from every cell of the padded bounding box to the observed closed contour.

    Parameters
    ----------
    contour_px : (N, 2) float64, N >= 3
    margin_px : padding around the contour's bounding box
    cell_px : grid spacing (the contour is drawn at this resolution; 0.5 mm cells are plenty for
        a shape cost read by bilinear interpolation and 2-3x cheaper than pixel cells)
    """
    contour_px = np.asarray(contour_px, dtype=np.float64)
    if contour_px.ndim != 2 or contour_px.shape[1] != 2 or len(contour_px) < 3:
        raise ValueError(f"contour_px needs shape (N>=3, 2), got {contour_px.shape}")
    if not cell_px > 0:
        raise ValueError(f"cell_px must be positive, got {cell_px}")
    x0, y0 = np.floor(contour_px.min(axis=0) - margin_px)
    x1, y1 = np.ceil(contour_px.max(axis=0) + margin_px)
    w, h = int((x1 - x0) / cell_px) + 2, int((y1 - y0) / cell_px) + 2
    canvas = np.full((h, w), 255, np.uint8)
    pts = np.round((contour_px - (x0, y0)) / cell_px).astype(np.int32)
    cv2.polylines(canvas, [pts], isClosed=True, color=0, thickness=1)
    dist = cv2.distanceTransform(canvas, cv2.DIST_L2, 5)
    dist *= np.float32(cell_px)          # float32 (read by bilinear interpolation in float64)
    return Grid(dist, (float(x0), float(y0)), float(cell_px), outside="distance")


def resample_closed(contour_px: np.ndarray, *, n_points: int) -> np.ndarray:
    """``n_points`` points evenly spaced by arc length along a closed contour (N, 2) -> (n, 2)."""
    c = np.asarray(contour_px, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2 or len(c) < 3:
        raise ValueError(f"contour needs shape (N>=3, 2), got {c.shape}")
    if n_points < 3:
        raise ValueError(f"n_points needs at least 3, got {n_points}")
    closed = np.vstack([c, c[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], n_points, endpoint=False)
    return np.stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])], axis=1)


def points_to_polygon_distance(points: np.ndarray, polygons: np.ndarray, *,
                               segments: np.ndarray | None = None) -> np.ndarray:
    """Distance from each point to the nearest edge of each closed polygon.

    Parameters
    ----------
    points : (N, 2) float64
    polygons : (K, M, 2) float64; edge m runs from vertex m to vertex m + 1 (mod M)
    segments : optional (K, N, J) int, the only edges to consider for each point (the J edges
        nearest to it on a nearby polygon: fast, an upper bound of the exact distance)

    Returns
    -------
    (K, N) float64
    """
    d2 = _squared_edge_distances(points, polygons, segments=segments)
    if d2.shape[2] > 4:
        return np.sqrt(d2.min(axis=2))
    # a reduction over a short last axis costs per row (K * N rows): a few elementwise minima
    # of its slices are ~10x cheaper, with the same values
    out = d2[..., 0].copy()
    for j in range(1, d2.shape[2]):
        np.minimum(out, d2[..., j], out=out)
    return np.sqrt(out, out=out)


def _squared_edge_distances(points: np.ndarray, polygons: np.ndarray, *,
                            segments: np.ndarray | None = None) -> np.ndarray:
    """Squared distance of each point to each edge: (K, N, M), or (K, N, J) with ``segments``."""
    px, py = points[:, 0], points[:, 1]
    k, m = polygons.shape[:2]
    edges = np.empty((5, k, m))                              # [ax, ay, ex, ey, 1/|e|^2] (K, M)
    edges[0] = polygons[..., 0]
    edges[1] = polygons[..., 1]
    for c in (0, 1):
        np.subtract(polygons[:, 1:, c], polygons[:, :-1, c], out=edges[2 + c, :, :-1])
        np.subtract(polygons[:, 0, c], polygons[:, -1, c], out=edges[2 + c, :, -1])
    ex2 = edges[2] * edges[2]
    ex2 += edges[3] * edges[3]
    np.divide(1.0, np.maximum(ex2, 1e-12, out=ex2), out=edges[4])
    if segments is None:
        ax, ay, ex, ey, inv = (e[:, None, :] for e in edges)                # (K, 1, M)
    else:
        # one flat take of the five channels: much faster than a broadcast (K, N, J) fancy
        # index, and each channel comes out contiguous
        flat = (segments + (np.arange(k) * m)[:, None, None]).ravel()
        ax, ay, ex, ey, inv = np.take(edges.reshape(5, -1), flat, axis=1).reshape(
            (5,) + segments.shape)                                           # (K, N, J) each
    # in place where possible: these (K, N, M) arrays are the fit's largest temporaries
    rx = px[None, :, None] - ax
    ry = py[None, :, None] - ay
    t = rx * ex
    tmp = ry * ey
    t += tmp
    t *= inv
    np.maximum(t, 0.0, out=t)
    np.minimum(t, 1.0, out=t)
    np.multiply(t, ex, out=tmp)
    rx -= tmp
    np.multiply(t, ey, out=tmp)
    ry -= tmp
    rx *= rx
    ry *= ry
    rx += ry
    return rx


def polygon_distances(points: np.ndarray, polygons: np.ndarray, *,
                      n_nearest: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact point -> polygon distances and each point's nearest edges, in one pass.

    Parameters
    ----------
    points : (N, 2) float64; polygons : (K, M, 2) float64; n_nearest : edges to keep, 1 <= J <= M

    Returns
    -------
    distance : (K, N) float64 (as :func:`points_to_polygon_distance`)
    segments : (K, N, J) int, the J edges nearest each point (for ``segments=`` later)
    """
    distance, nearest = _polygon_distances_lazy(points, polygons, n_nearest=n_nearest)
    return distance, np.asarray(nearest)


class NearestEdges:
    """Each point's ``n_nearest`` nearest edges of each polygon, (K, N, J) int, worked out only
    for the rows read: ``nearest[rows]`` gives those rows' edges (an array), ``np.asarray``
    all of them. The descent reads the rows of its accepted moves only, about a quarter of the
    exactly scored proposals, and the selection is most of an exact evaluation's extra cost."""

    def __init__(self, squared_distances: np.ndarray, n_nearest: int):
        self._d2 = squared_distances                    # (K, N, M)
        self.n_nearest = int(n_nearest)

    def __len__(self) -> int:
        return len(self._d2)

    def __getitem__(self, rows) -> np.ndarray:
        d2 = self._d2[rows]
        return np.argpartition(d2, self.n_nearest - 1, axis=-1)[..., :self.n_nearest]

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        out = self[:]
        return out if dtype is None else out.astype(dtype)


def _polygon_distances_lazy(points: np.ndarray, polygons: np.ndarray, *,
                            n_nearest: int) -> tuple[np.ndarray, NearestEdges]:
    """:func:`polygon_distances` with the nearest edges as a :class:`NearestEdges`."""
    if not 1 <= n_nearest <= polygons.shape[1]:
        raise ValueError(f"n_nearest must be in [1, {polygons.shape[1]}], got {n_nearest}")
    d2 = _squared_edge_distances(points, polygons)
    return np.sqrt(d2.min(axis=2)), NearestEdges(d2, n_nearest)


def nearest_segments(points: np.ndarray, polygons: np.ndarray, *, n_nearest: int) -> np.ndarray:
    """Indices (K, N, n_nearest) of the edges of each polygon nearest to each point."""
    return polygon_distances(points, polygons, n_nearest=n_nearest)[1]


# ---------------------------------------------------------------------------------------------
# cost


@dataclass(frozen=True)
class CostWeights:
    """Weights of the cost. ``beta`` trades shape against appearance, ``alpha`` the two directions
    of the shape distance, ``shape_scale_mm`` is the shape distance that costs as much as a
    detector that does not respond at all.

    ``beta = 0.9``: chosen among 0.5 / 0.8 / 0.9 on 8 development socks (world socks 30-37, the
    detectors trained on socks 0-29): our synthetic outlines are informative (a rounded toe, a
    square opening, a convex heel) and the heel / toe detectors weak, so appearance is the tie
    breaker (at 0.5 it flipped a quarter of the sideways socks end for end)."""

    beta: float = 0.9
    alpha: float = 0.5
    shape_scale_mm: float = 4.0
    #: the bunched model's beta: its outline says little (a lumpy straight tube), the inside /
    #: outside split and the rim detector say where the opening is, so appearance leads
    bunched_beta: float = 0.3


# paper weights (opening, heel, toe, generic)
SIDE_APPEARANCE_WEIGHTS = {"opening": 0.4, "heel": 0.35, "toe": 0.2, "generic": 0.05}
HEEL_APPEARANCE_WEIGHTS = {"opening": 0.5, "heel": 0.0, "toe": 0.4, "generic": 0.1}
# bunched: inside-out on the rolled side, rightside-out on the other, and the low-weighted term
BUNCHED_APPEARANCE_WEIGHTS = {"inside": 0.45, "outside": 0.45, "opening": 0.1}


@dataclass
class SockObservation:
    """What the fit needs of one sock: its contour and the detector response grids.

    Attributes
    ----------
    contour_px : (N, 2) float64 contour resampled evenly (for contour -> model)
    distance : Grid, distance (px) to the observed contour (for model -> contour)
    px_per_mm : image scale
    responses : "<configuration>.<detector>" -> Grid of detector responses in [0, 1]
        ("sideways.opening|heel|toe|generic", "heel.opening|toe|generic" on the contour,
        "bunched.inside|opening" on the interior); a missing grid contributes nothing to the
        appearance cost (its weight is dropped and the rest renormalised)
    crop : the detectors' ``SockCrop`` of this sock (None without detectors)
    patches : the raw patch responses behind ``responses``: name -> (centres (P, 2), (P,))
    crop_scale, crop_offset_px : where ``crop`` was cut from a resampled copy of the image,
        crop pixels are ``(image pixel - crop_offset_px) * crop_scale`` (1 and (0, 0): the image)
    """

    contour_px: np.ndarray
    distance: Grid
    px_per_mm: float
    responses: dict[str, Grid] = field(default_factory=dict)
    crop: object = None          # the detectors' LBP crop, reused after the fit
    patches: dict = field(default_factory=dict)   # raw responses: name -> (centres, values)
    crop_scale: float = 1.0
    crop_offset_px: tuple[float, float] = (0.0, 0.0)
    _stacks: tuple = field(default=(), repr=False, compare=False)
    _tube_plan: tuple = field(default=(), repr=False, compare=False)
    _tube_layouts: dict = field(default_factory=dict, repr=False, compare=False)

    def to_crop(self, points_px: np.ndarray) -> np.ndarray:
        """Image points (..., 2) in the pixels of ``crop`` (see ``crop_scale``)."""
        return (np.asarray(points_px, dtype=np.float64) - self.crop_offset_px) * self.crop_scale

    def stacks(self) -> dict[tuple, GridStack]:
        """The response grids stacked by geometry (rebuilt when the set of grids changes)."""
        names = tuple(self.responses)
        if not self._stacks or self._stacks[0] != names:
            self._stacks = (names, GridStack.from_grids(self.responses))
        return self._stacks[1]

    def read_responses(self, reads: list[tuple[str, np.ndarray]]) -> list[np.ndarray | None]:
        """Bilinear reads of response grids, ``[(name, points (..., 2))] -> [values (...)]``
        (None where the grid is missing); the grids of one geometry are read in one gather."""
        out: list[np.ndarray | None] = [None] * len(reads)
        for stack in self.stacks().values():
            idx = [i for i, (n, _) in enumerate(reads) if n in stack.names]
            if idx:
                for i, v in zip(idx, stack.sample([reads[i] for i in idx])):
                    out[i] = v
        for i, (n, pts) in enumerate(reads):
            if out[i] is None and n in self.responses:
                out[i] = self.responses[n].sample(pts)
        return out


def shape_cost_mm(obs: SockObservation, polygons: np.ndarray, weights: np.ndarray, *,
                  alpha: float, segments: np.ndarray | None = None,
                  n_nearest: int = 0,
                  edge_polygons: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Symmetric mean nearest-neighbour distance (mm) of candidate polygons to the contour.

    ``segments`` (K, N, J): restrict contour -> model to these edges (see
    :func:`points_to_polygon_distance`); ``n_nearest`` > 0 (exact distances only): also return
    each contour point's ``n_nearest`` nearest model edges, for later restricted reads.
    ``edge_polygons`` (K, A, 2): the same outlines with fewer vertices (the corners only) for
    contour -> model; ``segments`` and the edges returned then index their edges.

    Returns
    -------
    cost_mm : (K,) alpha * d(model -> contour) + (1 - alpha) * d(contour -> model)
    contour_to_model_mm : (K, N) the per-contour-point distances (for confidences)
    nearest : (K, N, n_nearest) int edge indices as a :class:`NearestEdges` (rows worked out
        when read), or None when ``n_nearest`` is 0
    """
    model_to_contour = np.sum(obs.distance.sample(polygons) * weights, axis=1)
    nearest = None
    edges = polygons if edge_polygons is None else edge_polygons
    if n_nearest > 0:
        if segments is not None:
            raise ValueError("n_nearest needs exact distances (segments=None)")
        c2m, nearest = _polygon_distances_lazy(obs.contour_px, edges, n_nearest=n_nearest)
    else:
        c2m = points_to_polygon_distance(obs.contour_px, edges, segments=segments)
    cost = alpha * model_to_contour + (1.0 - alpha) * c2m.mean(axis=1)
    return cost / obs.px_per_mm, c2m / obs.px_per_mm, nearest


def _weighted_appearance(terms: dict[str, np.ndarray], weights: dict[str, np.ndarray | float],
                         k: int) -> np.ndarray:
    total = np.zeros(k)
    norm = np.zeros(k)
    for name, value in terms.items():
        w = np.broadcast_to(np.asarray(weights[name], dtype=np.float64), (k,))
        total += w * value
        norm += w
    return np.where(norm > 0, total / np.maximum(norm, 1e-12), 0.0)


def tube_appearance_cost(obs: SockObservation, polygons: np.ndarray,
                         landmarks: dict[str, np.ndarray], heel_signs: np.ndarray) -> np.ndarray:
    """Appearance cost of side (heel_sign +-1) / heel (0) candidates: (K,) in [0, 1].

    Side candidates read the ``sideways.*`` detector grids, heel candidates the ``heel.*`` ones.
    """
    fast = _tube_appearance_one_stack(obs, polygons, landmarks, heel_signs)
    if fast is not None:
        return fast
    k = len(polygons)
    is_side = heel_signs != 0.0
    out = np.zeros(k)
    groups, reads = [], []
    for config, table, rows in (("sideways", SIDE_APPEARANCE_WEIGHTS, is_side),
                                ("heel", HEEL_APPEARANCE_WEIGHTS, ~is_side)):
        if not np.any(rows):
            continue
        names = [n for n in ("opening", "heel", "toe") if table[n] > 0]
        all_rows = bool(np.all(rows))
        groups.append((table, rows, names, len(reads)))
        reads += [(f"{config}.{n}", landmarks[n] if all_rows else landmarks[n][rows])
                  for n in names]
        reads.append((f"{config}.generic", polygons[:, ::3] if all_rows else polygons[rows, ::3]))
    values = obs.read_responses(reads)          # both configurations in one gather
    for table, rows, names, first in groups:
        v = values[first:first + len(names) + 1]
        terms = {n: 1.0 - x for n, x in zip(names, v[:-1]) if x is not None}
        if v[-1] is not None:
            terms["generic"] = 1.0 - v[-1].mean(axis=1)
        out[rows] = _weighted_appearance(terms, table, int(rows.sum()))
    return out


_TUBE_CONFIGS = (("heel", HEEL_APPEARANCE_WEIGHTS), ("sideways", SIDE_APPEARANCE_WEIGHTS))
_TUBE_TERMS = ("opening", "heel", "toe", "generic")


def _tube_read_plan(obs: SockObservation):
    """(stack, channel (2, 4), weight (2, 4)) of the tube appearance terms per configuration
    (rows of ``_TUBE_CONFIGS``), or None when their grids are not in one stack; worked out once
    per set of grids."""
    names = tuple(obs.responses)
    if obs._tube_plan and obs._tube_plan[0] == names:
        return obs._tube_plan[1]
    needed = [f"{c}.{n}" for c, table in _TUBE_CONFIGS for n in _TUBE_TERMS if table[n] > 0]
    stack = next((st for st in obs.stacks().values() if all(n in st.names for n in needed)), None)
    plan = None
    if stack is not None:
        # a term of weight 0 (the heel model's heel) reads any channel and counts nothing
        chan = np.array([[stack.names.index(f"{c}.{n}") if table[n] > 0 else 0
                          for n in _TUBE_TERMS] for c, table in _TUBE_CONFIGS])
        weight = np.array([[table[n] for n in _TUBE_TERMS] for _, table in _TUBE_CONFIGS])
        plan = (stack, chan, weight)
    obs._tube_plan = (names, plan)
    obs._tube_layouts.clear()                    # the read layouts of the old plan
    return plan


def _tube_appearance_one_stack(obs: SockObservation, polygons: np.ndarray,
                               landmarks: dict[str, np.ndarray],
                               heel_signs: np.ndarray) -> np.ndarray | None:
    """:func:`tube_appearance_cost` when every grid it reads sits in one stack: one gather and
    one weighted sum for all candidates (None otherwise: the general path handles it)."""
    plan = _tube_read_plan(obs)
    if plan is None:
        return None
    stack, chan, weight = plan
    k = len(polygons)
    is_side = heel_signs != 0.0
    generic = polygons[:, ::3]
    n_gen = generic.shape[1]
    pts = np.concatenate([landmarks["opening"], landmarks["heel"], landmarks["toe"],
                          generic.reshape(-1, 2)])
    # the read layout depends only on the batch's kinds, which a descent repeats sweep after
    # sweep: kept per observation for the last few kind patterns
    key = (k, n_gen, is_side.tobytes())
    layout = obs._tube_layouts.get(key)
    if layout is None:
        cfg = is_side.astype(np.intp)                    # 0 heel, 1 side (row of _TUBE_CONFIGS)
        layout = (np.concatenate([chan[cfg, 0], chan[cfg, 1], chan[cfg, 2],
                                  np.repeat(chan[cfg, 3], n_gen)]),
                  np.concatenate([weight[cfg, 0], weight[cfg, 1], weight[cfg, 2],
                                  np.repeat(weight[cfg, 3] / n_gen, n_gen)]),
                  np.concatenate([np.arange(k)] * 3 + [np.repeat(np.arange(k), n_gen)]))
        if len(obs._tube_layouts) >= 64:
            obs._tube_layouts.clear()
        obs._tube_layouts[key] = layout
    chans, w, rows = layout
    values = stack.sample_channels(pts, chans)
    # the weights of each configuration sum to 1: cost = sum of w * (1 - response)
    return np.bincount(rows, weights=w * (1.0 - values), minlength=k)


def bunched_region_points(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample points inside the two halves of bunched candidates: (K, S, 2) each (A side, B side)."""
    a, b = params[:, 0:2], params[:, 2:4]
    ha, hb, d = params[:, 6], params[:, 7], params[:, 8]
    diff = b - a
    length = np.maximum(np.linalg.norm(diff, axis=1), 1e-9)
    u = diff / length[:, None]
    n = np.stack([-u[:, 1], u[:, 0]], axis=1)
    along = np.array([0.15, 0.4, 0.65, 0.9])
    across = np.array([-0.6, -0.2, 0.2, 0.6])
    ta, tc = np.meshgrid(along, across, indexing="ij")
    ta, tc = ta.ravel(), tc.ravel()
    pa = (a[:, None, :] + (ta[None, :] * d[:, None])[..., None] * u[:, None, :]
          + (tc[None, :] * ha[:, None])[..., None] * n[:, None, :])
    pb = (a[:, None, :] + (d[:, None] + ta[None, :] * (length - d)[:, None])[..., None] * u[:, None, :]
          + (tc[None, :] * hb[:, None])[..., None] * n[:, None, :])
    return pa, pb


def bunched_appearance_cost(obs: SockObservation, params: np.ndarray,
                            landmarks: dict[str, np.ndarray]) -> np.ndarray:
    """Appearance cost of bunched candidates: (K,) in [0, 1].

    The inside / outside term is the mean inside-out response on one side of the predicted opening
    and rightside-out on the other (whichever way round fits better: a rightside-out sock's rolled
    part shows its inside, an inside-out sock's its outside); the low-weighted opening term is the
    rim detector just on A's (the rolled) side of the opening line, which says which end is rolled.
    """
    k = len(params)
    terms = {}
    pa, pb = bunched_region_points(params)
    a, b = params[:, 0:2], params[:, 2:4]
    u = (b - a) / np.maximum(np.linalg.norm(b - a, axis=1, keepdims=True), 1e-9)
    rim = landmarks["opening"] - 0.4 * np.minimum(params[:, 8], params[:, 6])[:, None] * u
    line = np.stack([rim, 0.5 * (rim + landmarks["opening_a"]),
                     0.5 * (rim + landmarks["opening_b"])], axis=1)
    in_a, in_b, rim_response = obs.read_responses(
        [("bunched.inside", pa), ("bunched.inside", pb), ("bunched.opening", line)])
    if in_a is not None:
        in_a, in_b = in_a.mean(axis=1), in_b.mean(axis=1)
        split = 0.5 * np.minimum((1.0 - in_a) + in_b, in_a + (1.0 - in_b))
        terms["inside"] = split
        terms["outside"] = split
    if rim_response is not None:
        terms["opening"] = 1.0 - rim_response.mean(axis=1)
    return _weighted_appearance(terms, BUNCHED_APPEARANCE_WEIGHTS, k)


@dataclass(frozen=True)
class CandidateCost:
    total: np.ndarray          # (K,) inf where illegal
    shape_mm: np.ndarray       # (K,)
    appearance: np.ndarray     # (K,)
    legal: np.ndarray          # (K,) bool
    nearest: NearestEdges | None = None   # (K, N, J) nearest model edges (with n_nearest)


def tube_cost(obs: SockObservation, params: np.ndarray, heel_signs: np.ndarray, *,
              weights: CostWeights, bounds: geo.ModelBounds = geo.DEFAULT_BOUNDS,
              segments: np.ndarray | None = None, n_nearest: int = 0,
              checked: bool = False) -> CandidateCost:
    """Cost of side / heel candidates ``(K, 8)`` with per-candidate heel signs ``(K,)``
    (``segments`` / ``n_nearest``: see :func:`shape_cost_mm`; ``checked``: the inputs come
    from ``geometry.check_tube_batch``, as the descent's moves of checked starts do)."""
    if not checked:
        params, heel_signs = geo.check_tube_batch(params, heel_signs)
    frames = geo.tube_frames(params)
    legal = geo.tube_legal(params, heel_sign=heel_signs, px_per_mm=obs.px_per_mm, bounds=bounds,
                           frames=frames, checked=True)
    anchors, lms = geo.tube_anchors(params, heel_sign=heel_signs, frames=frames, checked=True)
    polys = geo.outline_from_anchors(anchors)
    shape, _, nearest = shape_cost_mm(obs, polys, geo.outline_weights(anchors), alpha=weights.alpha,
                                      segments=segments, n_nearest=n_nearest,
                                      edge_polygons=anchors)
    app = tube_appearance_cost(obs, polys, lms, heel_signs)
    total = weights.beta * shape / weights.shape_scale_mm + (1.0 - weights.beta) * app
    return CandidateCost(np.where(legal, total, np.inf), shape, app, legal, nearest)


def bunched_cost(obs: SockObservation, params: np.ndarray, kinds: np.ndarray, *,
                 weights: CostWeights, bounds: geo.ModelBounds = geo.DEFAULT_BOUNDS,
                 segments: np.ndarray | None = None, n_nearest: int = 0) -> CandidateCost:
    """Cost of bunched candidates ``(K, 9)`` (``kinds`` is unused, for a common signature)."""
    legal = geo.bunched_legal(params, px_per_mm=obs.px_per_mm, bounds=bounds)
    polys, pw, lms = geo.bunched_polygon(params)
    # contour -> model on the corners only (the same curve, half the edges)
    shape, _, nearest = shape_cost_mm(obs, polys, pw, alpha=weights.alpha, segments=segments,
                                      n_nearest=n_nearest,
                                      edge_polygons=polys[:, geo.BUNCHED_CORNERS])
    app = bunched_appearance_cost(obs, params, lms)
    beta = weights.bunched_beta
    total = beta * shape / weights.shape_scale_mm + (1.0 - beta) * app
    return CandidateCost(np.where(legal, total, np.inf), shape, app, legal, nearest)


# ---------------------------------------------------------------------------------------------
# coordinate descent


@dataclass(frozen=True)
class Coordinate:
    """One search direction: a global pose move or one parameter.

    ``kind`` is "tx", "ty" (translate every point), "rot" (rotate the points about their centroid,
    radians), "scale" (log scale of points and lengths about the centroid) or "param" (``index``).
    ``phase`` is the first phase that frees it; ``step`` its initial step; ``min_step`` the
    resolution at which it stops.
    """

    kind: str
    index: int
    phase: int
    step: float
    min_step: float


@dataclass(frozen=True)
class ModelLayout:
    """Which parameters are points (x, y index pairs) and which are lengths (scale with size)."""

    point_pairs: tuple[tuple[int, int], ...]
    length_indices: tuple[int, ...]


TUBE_LAYOUT = ModelLayout(((0, 1), (2, 3), (4, 5)), (6, 7))
BUNCHED_LAYOUT = ModelLayout(((0, 1), (2, 3)), (4, 5, 6, 7, 8))


def apply_move(x: np.ndarray, coord: Coordinate, delta: np.ndarray,
               layout: ModelLayout) -> np.ndarray:
    """Move candidates ``x`` (I, P) by ``delta`` (I,) along ``coord`` -> (I, P)."""
    return apply_moves(x, [coord], np.asarray(delta, dtype=np.float64)[:, None], layout)


_POSE_KINDS = ("tx", "ty", "rot", "scale")


def _as_index(indices: list[int]) -> slice | list[int]:
    """Column indices as a slice where they are evenly spaced and increasing (a view, not a
    fancy-index copy; the same elements), else as they are."""
    if len(indices) >= 1:
        step = indices[1] - indices[0] if len(indices) > 1 else 1
        if step > 0 and all(b - a == step for a, b in zip(indices, indices[1:])):
            return slice(indices[0], indices[-1] + 1, step)
    return indices


def apply_moves(x: np.ndarray, coords: list[Coordinate], deltas: np.ndarray,
                layout: ModelLayout) -> np.ndarray:
    """Move candidates ``x`` (I, P) by ``deltas`` (I, C) along each of ``coords`` -> (I, P).

    The pose moves (translation, rotation and log scale about the points' centroid, which
    commute) are applied first, then the single-parameter moves, as listed.
    """
    for c in coords:
        if c.kind not in _POSE_KINDS and c.kind != "param":
            raise ValueError(f"unknown coordinate kind {c.kind!r}")
    out = x.copy()
    pose = {c.kind: deltas[:, i] for i, c in enumerate(coords) if c.kind in _POSE_KINDS}
    if pose:
        n_points = len(layout.point_pairs)
        xs = _as_index([q[0] for q in layout.point_pairs])
        ys = _as_index([q[1] for q in layout.point_pairs])
        px, py = x[:, xs], x[:, ys]
        # the centroid as column sums: the same values as .mean(axis=1), without a reduction's
        # cost per row (a trial batch has hundreds of rows of two or three points)
        cx, cy = px[:, :1].copy(), py[:, :1].copy()
        for i in range(1, n_points):
            cx += px[:, i:i + 1]
            cy += py[:, i:i + 1]
        cx /= n_points
        cy /= n_points
        dx, dy = px - cx, py - cy
        zero = np.zeros(len(x))
        rot = pose.get("rot", zero)[:, None]
        f = np.exp(pose.get("scale", zero))[:, None]
        c, s = f * np.cos(rot), f * np.sin(rot)
        out[:, xs] = cx + pose.get("tx", zero)[:, None] + c * dx - s * dy
        out[:, ys] = cy + pose.get("ty", zero)[:, None] + s * dx + c * dy
        if "scale" in pose:
            out[:, _as_index(list(layout.length_indices))] *= f
    cols = [i for i, c in enumerate(coords) if c.kind == "param"]
    index = [coords[i].index for i in cols]
    if len(set(index)) == len(index):
        # each parameter once: one add (on views where the indices are evenly spaced)
        out[:, _as_index(index)] += deltas[:, _as_index(cols)]
    else:
        for i, j in zip(cols, index):
            out[:, j] += deltas[:, i]
    return out


def coordinates_for(layout: ModelLayout, *, size_px: float, width_px: float,
                    free_points: tuple[int, ...], free_lengths: tuple[int, ...],
                    late_lengths: tuple[int, ...]) -> list[Coordinate]:
    """Coordinates in three phases: pose; then single points and ``free_lengths``; then the rest."""
    coords = [Coordinate("tx", -1, 0, 0.05 * size_px, 2.0),
              Coordinate("ty", -1, 0, 0.05 * size_px, 2.0),
              Coordinate("rot", -1, 0, 0.15, 0.006),
              Coordinate("scale", -1, 0, 0.08, 0.005)]
    for i in free_points:
        for j in layout.point_pairs[i]:
            coords.append(Coordinate("param", j, 1, 0.04 * size_px, 1.5))
    for j in free_lengths:
        coords.append(Coordinate("param", j, 1, 0.08 * width_px, 1.5))
    for j in late_lengths:
        coords.append(Coordinate("param", j, 2, 0.1 * width_px, 1.5))
    return coords


@dataclass
class DescentResult:
    params: np.ndarray              # (I, P) final parameters per initialisation
    cost: np.ndarray                # (I,)
    history: list[np.ndarray]       # cost (I,) after each sweep (first entry: the start)
    n_evaluations: int
    phase_ends: list[int] = field(default_factory=list)   # len(history) at the end of each phase


CostFn = Callable[..., np.ndarray]            # (K, P), (K,), segments=(K, N, J) | None -> (K,)
#: (S, P), (S,) -> exact costs (S,) and nearest model edges (S, N, J) for the next sweep (an
#: array or anything indexable by rows like one, e.g. a :class:`NearestEdges`)
ExactFn = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, "np.ndarray | NearestEdges"]]


def coordinate_descent(cost_fn: CostFn, x0: np.ndarray, kinds: np.ndarray,
                       coords: list[Coordinate], layout: ModelLayout, *,
                       exact_fn: ExactFn | None = None, n_phases: int = 3,
                       max_sweeps_per_phase: int | tuple[int, ...] = 30,
                       prune_margin: float | None = None,
                       early_prune: tuple[int, float] | None = None,
                       min_improvement: float = 1e-12,
                       stretch: tuple[float, ...] = (1.0,)) -> DescentResult:
    """Minimise ``cost_fn`` from several starts at once by coordinate descent in phases.

    Each sweep tries every free coordinate of every start at +-step in one batched evaluation,
    and proposes the best improving move per start and the union of all improving moves (each
    coordinate with its better sign). The better proposal whose exact cost is lower than the
    current one is taken. A coordinate whose moves do not improve halves its step; a phase ends
    when every free coordinate is below its resolution (or after ``max_sweeps_per_phase``).
    Illegal configurations cost inf and are never taken, so a legal start stays legal, and the
    exact cost of each start never increases from one sweep to the next.

    With ``prune_margin``, a start whose cost after a phase exceeds the best start's by more than
    the margin stops there (it keeps its result; only the hopeless starts are cut short).
    With ``early_prune = (n, margin)`` the same cut is made once already after the first ``n``
    sweeps of the first phase, with its own (wider) margin: starts far behind after the first
    few pose moves (a side model with its heel on the wrong side, a tube the wrong way round on
    a bent sock) stop before the rest of the pose phase.
    With ``stretch`` factors beyond 1, both proposals are also tried stretched by them (in the
    same exact evaluation): on a long slope a sweep then goes several steps at once.
    A trial move counts as improving when it lowers the cost by more than ``min_improvement``
    (gains far below the fit's resolution then halve the step instead of holding it).

    With ``exact_fn`` (exact costs plus each contour point's nearest model edges) the trial moves
    are scored with the contour -> model distance restricted to the model edges nearest each
    contour point at the sweep's starting point (fast, an upper bound); the move taken is always
    checked with the exact cost, whose evaluation also gives the next sweep's nearest edges.

    Parameters
    ----------
    cost_fn : (K, P) params, (K,) kinds, segments=None | (K, N, J) -> (K,) costs (inf illegal)
    x0 : (I, P) starting parameters; kinds : (I,) per-start model kind passed to ``cost_fn``
    coords : the coordinates (their ``phase`` says when each is freed)
    max_sweeps_per_phase : sweeps per phase at most, one number or one per phase
    """
    stretch = tuple(float(f) for f in stretch)
    if not stretch or any(not f > 0 for f in stretch):
        raise ValueError(f"stretch needs one or more positive factors, got {stretch}")
    x = np.array(x0, dtype=np.float64, copy=True)
    kinds = np.asarray(kinds)
    n_starts = len(x)
    if exact_fn is None:
        cost, nearest = cost_fn(x, kinds, segments=None), None
    else:
        cost, nearest = exact_fn(x, kinds)
        nearest = np.array(nearest)              # every start's, updated as moves are taken
    history = [cost.copy()]
    n_eval = n_starts
    alive = np.isfinite(cost)
    phase_ends: list[int] = []
    for phase in range(n_phases):
        active = [c for c in coords if c.phase <= phase]
        if not active:
            phase_ends.append(len(history))
            continue
        if prune_margin is not None and phase > 0 and np.any(alive):
            alive &= cost <= np.min(cost[alive]) + prune_margin
        shrink = 0.5 ** (phase - np.array([c.phase for c in active]))
        steps = np.tile(np.array([c.step for c in active]) * shrink, (n_starts, 1))
        min_steps = np.array([c.min_step for c in active])
        n_c = len(active)
        # trial move (ci, sign) of every start as a row of deltas over the coordinates
        trial_deltas = np.zeros((n_c, 2, n_c))
        trial_deltas[np.arange(n_c), 0, np.arange(n_c)] = 1.0
        trial_deltas[np.arange(n_c), 1, np.arange(n_c)] = -1.0
        sweeps = (max_sweeps_per_phase if np.isscalar(max_sweeps_per_phase)
                  else max_sweeps_per_phase[min(phase, len(max_sweeps_per_phase) - 1)])
        for sweep in range(int(sweeps)):
            if early_prune is not None and phase == 0 and sweep == early_prune[0] and np.any(alive):
                alive &= cost <= np.min(cost[alive]) + early_prune[1]
            running = np.any(steps >= min_steps[None, :], axis=1) & alive
            if not np.any(running):
                break
            starts = np.flatnonzero(running)
            n_s = len(starts)
            xs = x[starts]
            st = steps[starts]
            # every start's +-step along every coordinate, in one vectorised move
            cands = apply_moves(np.repeat(xs, 2 * n_c, axis=0), active,
                                (trial_deltas[None] * st[:, None, None, :]).reshape(-1, n_c),
                                layout).reshape(n_s, n_c, 2, x.shape[1])
            # coordinates already at their resolution are not tried again in this phase
            live = st >= min_steps[None, :]                                 # (S, C)
            which = np.repeat(np.nonzero(live)[0], 2)                       # start of each trial
            batch = cands[live].reshape(-1, x.shape[1])                     # (2L, P)
            segs = None if nearest is None else nearest[starts[which]]
            c_batch = np.full((n_s, n_c, 2), np.inf)
            c_batch[live] = cost_fn(batch, kinds[starts[which]], segments=segs).reshape(-1, 2)
            n_eval += len(batch)
            best_sign = np.argmin(c_batch, axis=2)                      # (S, C)
            best_c = np.take_along_axis(c_batch, best_sign[..., None], axis=2)[..., 0]
            improving = best_c < cost[starts, None] - min_improvement
            signs = np.where(best_sign == 0, 1.0, -1.0)
            best_single = np.argmin(best_c, axis=1)
            combo_delta = np.where(improving, signs * st, 0.0)              # (S, C)
            take = (best_single[:, None] == np.arange(n_c)[None, :]) & improving
            single_delta = np.where(take, signs * st, 0.0)
            # proposals: the best single move and the union of the improving moves, each also
            # stretched by the factors of ``stretch`` (one exact evaluation for all of them)
            n_improving = improving.sum(axis=1)
            deltas, valid = [], []
            for f in stretch:
                deltas += [f * single_delta, f * combo_delta]
                valid += [n_improving >= 1, n_improving >= 2]
            n_prop = len(deltas)
            valid = np.stack(valid, axis=1)                                # (S, n_prop)
            moved = apply_moves(np.tile(xs, (n_prop, 1)), active, np.concatenate(deltas),
                                layout).reshape(n_prop, n_s, -1).transpose(1, 0, 2)
            proposals = moved[valid]
            owner = np.nonzero(valid)[0]
            c_prop = np.full((n_s, n_prop), np.inf)
            prop_nearest = None
            if len(proposals):
                if exact_fn is None:
                    exact = cost_fn(proposals, kinds[starts[owner]], segments=None)
                else:
                    exact, prop_nearest = exact_fn(proposals, kinds[starts[owner]])
                c_prop[valid] = exact
                n_eval += len(proposals)
            pick = np.argmin(c_prop, axis=1)
            new_c = c_prop[np.arange(n_s), pick]
            new_x = moved[np.arange(n_s), pick]
            accept = new_c < cost[starts]
            x[starts[accept]] = new_x[accept]
            cost[starts[accept]] = new_c[accept]
            if prop_nearest is not None:
                row = np.full((n_s, n_prop), -1)
                row[valid] = np.arange(len(proposals))
                nearest[starts[accept]] = prop_nearest[row[np.arange(n_s), pick][accept]]
            stalled = ~improving | ~accept[:, None]
            steps[starts] = np.where(stalled, steps[starts] * 0.5, steps[starts])
            history.append(cost.copy())
        phase_ends.append(len(history))
    return DescentResult(x, cost, history, n_eval, phase_ends)


# ---------------------------------------------------------------------------------------------
# which end is the toe: the corners of the two ends


def tube_end_corner_fills(mask: np.ndarray, params: np.ndarray, *, depth: float = 0.35,
                          lateral: float = 0.35, n_samples: int = 7) -> np.ndarray:
    """How much of the two corners at each end of side / heel tubes the sock mask fills.

    At each end the corners are the squares reaching ``depth`` half widths back from the tip
    and ``lateral`` half widths in from either side, read on an ``n_samples`` x ``n_samples``
    grid each (nearest pixel; points off the image count empty). A sock's opening is cut square,
    so the mask fills its corners; its toe is rounded with a corner radius of more than half
    the half width, which leaves most of the corner squares empty (a toe of radius 0.6 half
    widths fills about half of them, a round one about a tenth).

    Parameters
    ----------
    mask : (H, W) bool, the sock
    params : (K, 8) float64 side / heel parameters (pixels, ``SIDE_PARAMS``)

    Returns
    -------
    (K, 2) float64 in [0, 1]: the fill at the opening end, at the toe end
    """
    mask = np.asarray(mask)
    if mask.ndim != 2 or mask.dtype != np.bool_:
        raise ValueError(f"mask needs shape (H, W) and dtype bool, got {mask.shape} {mask.dtype}")
    params = np.asarray(params, dtype=np.float64)
    if params.ndim != 2 or params.shape[1] != len(geo.SIDE_PARAMS):
        raise ValueError(f"params need shape (K, {len(geo.SIDE_PARAMS)}), got {params.shape}")
    if n_samples < 2:
        raise ValueError(f"n_samples needs at least 2, got {n_samples}")
    fr = geo.tube_frames(params)
    half = 0.5 * params[:, 7]
    back = np.linspace(0.0, depth, n_samples)
    side = np.linspace(1.0 - lateral, 1.0, n_samples)
    b, t = (v.ravel() for v in np.meshgrid(back, side))
    t = np.concatenate([t, -t])                                  # both corners
    b = np.concatenate([b, b])
    h, w = mask.shape
    out = np.empty((len(params), 2))
    # the opening end points out along -u_leg, the toe end along +u_foot
    for col, (tip, out_dir) in enumerate(((params[:, 4:6], -fr["u_leg"]),
                                          (params[:, 0:2], fr["u_foot"]))):
        normal = np.stack([-out_dir[:, 1], out_dir[:, 0]], axis=1)
        pts = (tip[:, None, :] - (b[None, :, None] * half[:, None, None]) * out_dir[:, None, :]
               + (t[None, :, None] * half[:, None, None]) * normal[:, None, :])
        ix = np.round(pts[..., 0]).astype(np.intp)
        iy = np.round(pts[..., 1]).astype(np.intp)
        on = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        filled = np.where(on, mask[np.clip(iy, 0, h - 1), np.clip(ix, 0, w - 1)], False)
        out[:, col] = filled.mean(axis=1)
    return out


# ---------------------------------------------------------------------------------------------
# initialisation from the principal axes of the contour


@dataclass(frozen=True)
class PrincipalFrame:
    """Principal axes of a closed contour and the shape facts the initialisations use.

    Attributes
    ----------
    centre, major, minor : (2,) centroid and unit axes; major_extent / minor_extent : (lo, hi) px
    area_px, perimeter_px : of the contour
    tube_width_px : the width of the strip with this area and perimeter (exact for a rectangle)
    inner_corner : (2,) deepest concave point of the contour (a bent tube's inner corner) or None
    inner_normal : (2,) unit direction from that corner into the sock (toward the heel)
    """

    centre: np.ndarray
    major: np.ndarray
    minor: np.ndarray
    major_extent: tuple[float, float]
    minor_extent: tuple[float, float]
    area_px: float
    perimeter_px: float
    tube_width_px: float
    inner_corner: np.ndarray | None
    inner_normal: np.ndarray | None

    @property
    def length_px(self) -> float:
        return self.major_extent[1] - self.major_extent[0]


def _deepest_concavity(contour_px: np.ndarray, *, min_depth_px: float):
    pts = np.round(contour_px).astype(np.int32)
    hull = cv2.convexHull(pts, returnPoints=False)
    if hull is None or len(hull) < 3:
        return None, None
    try:
        defects = cv2.convexityDefects(pts, np.sort(hull[:, 0])[:, None])
    except cv2.error:
        return None, None
    if defects is None:
        return None, None
    start, end, far, depth = defects[np.argmax(defects[:, 0, 3]), 0]
    if depth / 256.0 < min_depth_px:
        return None, None
    a, b, p = pts[start].astype(float), pts[end].astype(float), pts[far].astype(float)
    chord = b - a
    t = np.clip(np.dot(p - a, chord) / max(np.dot(chord, chord), 1e-9), 0.0, 1.0)
    n = p - (a + t * chord)
    return p, n / max(np.linalg.norm(n), 1e-9)


def principal_frame(contour_px: np.ndarray) -> PrincipalFrame:
    """PCA of an evenly resampled closed contour (N, 2) -> :class:`PrincipalFrame`."""
    c = resample_closed(contour_px, n_points=256)
    centre = c.mean(axis=0)
    cov = np.cov((c - centre).T)
    evals, evecs = np.linalg.eigh(cov)
    major = evecs[:, 1]
    minor = np.array([-major[1], major[0]])
    a = (c - centre) @ major
    b = (c - centre) @ minor
    x, y = contour_px[:, 0], contour_px[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    perimeter = float(np.sum(np.linalg.norm(np.roll(contour_px, -1, axis=0) - contour_px, axis=1)))
    # strip of width w and centre length l: P = 2 (l + w), A = l w  ->  w = (P/2 - sqrt(P^2/4 - 4A)) / 2
    disc = max(perimeter ** 2 / 4 - 4 * area, 0.0)
    width = (perimeter / 2 - np.sqrt(disc)) / 2
    corner, normal = _deepest_concavity(contour_px, min_depth_px=0.2 * width)
    return PrincipalFrame(centre, major, minor, (float(a.min()), float(a.max())),
                          (float(b.min()), float(b.max())), float(area), perimeter, float(width),
                          corner, normal)


def tube_initialisations(frame: PrincipalFrame, *, heel_signs: tuple[float, ...],
                         px_per_mm: float,
                         bounds: geo.ModelBounds = geo.DEFAULT_BOUNDS) -> tuple[np.ndarray, np.ndarray]:
    """Tubes along the major axis, toe at either end, for each heel sign.

    When the contour has a clear inner corner (a bent sock) the joint starts just outside it, on
    the heel's side, for the heel signs that make this legal; otherwise the tube starts nearly
    straight with a small legal bend.

    Returns
    -------
    params : (2 * len(heel_signs), 8) float64; kinds : the matching heel signs
    """
    lo, hi = frame.major_extent
    length = hi - lo
    width = float(np.clip(frame.tube_width_px, bounds.width_mm[0] * px_per_mm * 1.05,
                          bounds.width_mm[1] * px_per_mm * 0.95))
    params, kinds = [], []
    for toe_end in (1.0, -1.0):
        toe = frame.centre + (hi if toe_end > 0 else lo) * frame.major
        opening = frame.centre + (lo if toe_end > 0 else hi) * frame.major
        axis = (toe - opening) / max(length, 1e-9)
        left = np.array([-axis[1], axis[0]])
        for s in heel_signs:
            cand = []
            if frame.inner_corner is not None:
                joint = frame.inner_corner + 0.6 * width * frame.inner_normal
                for end_in in (0.0, 0.5 * width):
                    cand.append(np.concatenate([toe - end_in * axis, joint,
                                                opening + end_in * axis,
                                                [0.8 * width / 2, width]]))
            # push the joint toward the heel side: a legal bend of ~30 deg (the heel corner
            # convex); from a nearly straight start (~18 deg) the side model also fitted
            # straight heel up/down tubes and won a third of them (dev socks 80-91)
            joint = opening + 0.45 * (toe - opening) + s * 0.15 * length * left
            cand.append(np.concatenate([toe, joint, opening, [0.8 * width / 2, width]]))
            cand = np.array(cand)
            ok = geo.tube_legal(cand, heel_sign=s, px_per_mm=px_per_mm, bounds=bounds)
            params.append(cand[int(np.argmax(ok))])
            kinds.append(s)
    return np.array(params), np.array(kinds, dtype=np.float64)


def bunched_initialisations(frame: PrincipalFrame, *, px_per_mm: float,
                            bounds: geo.ModelBounds = geo.DEFAULT_BOUNDS,
                            opening_fractions: tuple[float, ...] = (0.5,)) -> np.ndarray:
    """Straight bunched models along the major axis, end A at either end, the opening at each of
    ``opening_fractions`` of the length from A: (2 * len(opening_fractions), 9) float64."""
    lo, hi = frame.major_extent
    length = hi - lo
    half = float(np.clip(0.5 * frame.tube_width_px, bounds.width_mm[0] * px_per_mm * 0.55,
                         bounds.width_mm[1] * px_per_mm * 0.45))
    e0 = frame.centre + lo * frame.major
    e1 = frame.centre + hi * frame.major
    out = []
    for a, b in ((e0, e1), (e1, e0)):
        for f in opening_fractions:
            out.append(np.concatenate([a, b, [0.8 * half, 0.8 * half, half, half, f * length]]))
    return np.array(out)
