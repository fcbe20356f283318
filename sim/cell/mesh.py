"""Triangulate a sock outline into a flat textured mesh; the deepest point of a polygon (pure: numpy, cv2)."""

from __future__ import annotations

import numpy as np


def _signed_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _drop_degenerate(points: np.ndarray, order: np.ndarray, *, eps: float) -> list[int]:
    """Indices of ``order`` without repeated or collinear vertices (they make zero-area ears)."""
    idx = [int(i) for i in order]
    while len(idx) > 3:
        p = points[idx]
        prev, nxt = np.roll(p, 1, axis=0), np.roll(p, -1, axis=0)
        cross = ((p[:, 0] - prev[:, 0]) * (nxt[:, 1] - p[:, 1])
                 - (p[:, 1] - prev[:, 1]) * (nxt[:, 0] - p[:, 0]))
        bad = np.flatnonzero(np.abs(cross) <= eps)
        if not len(bad):
            break
        del idx[int(bad[0])]
    return idx


def triangulate_polygon(points: np.ndarray) -> np.ndarray:
    """Ear-clipping triangulation of a simple polygon.

    Parameters
    ----------
    points : (N, 2) float64, N >= 3, the polygon's vertices in order (either winding), closed
        implicitly (last != first), not self-intersecting.

    Returns
    -------
    (N - 2, 3) int64
        Vertex indices into ``points`` of each triangle, counter-clockwise (positive area in a
        y-up frame). Degenerate (collinear) vertices may be left out of every triangle, so fewer
        than ``N - 2`` rows can come back.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"polygon needs an (N, 2) array, got shape {pts.shape}")
    if len(pts) < 3:
        raise ValueError(f"polygon needs at least 3 vertices, got {len(pts)}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("polygon has non-finite coordinates")
    scale = float(np.ptp(pts, axis=0).max()) or 1.0
    ccw = _signed_area(pts) > 0
    order = np.arange(len(pts)) if ccw else np.arange(len(pts))[::-1]
    remaining = _drop_degenerate(pts, order, eps=1e-12 * scale * scale)
    triangles: list[tuple[int, int, int]] = []
    guard = 0
    while len(remaining) > 3:
        n = len(remaining)
        clipped = False
        poly = pts[remaining]
        for k in range(n):
            a, b, c = poly[k - 1], poly[k], poly[(k + 1) % n]
            cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
            if cross <= 0:  # reflex or flat: not an ear
                continue
            others = np.delete(poly, [(k - 1) % n, k, (k + 1) % n], axis=0)
            if len(others) and _any_inside_triangle(others, a, b, c):
                continue
            triangles.append((remaining[k - 1], remaining[k], remaining[(k + 1) % n]))
            del remaining[k]
            clipped = True
            break
        if not clipped:
            guard += 1
            # numerically stuck (nearly self-touching outline): clip the most convex vertex
            crosses = [((poly[k][0] - poly[k - 1][0]) * (poly[(k + 1) % n][1] - poly[k][1])
                        - (poly[k][1] - poly[k - 1][1]) * (poly[(k + 1) % n][0] - poly[k][0]))
                       for k in range(n)]
            k = int(np.argmax(crosses))
            triangles.append((remaining[k - 1], remaining[k], remaining[(k + 1) % n]))
            del remaining[k]
            if guard > len(pts):
                raise ValueError("polygon could not be triangulated (self-intersecting?)")
    triangles.append(tuple(remaining))
    return np.asarray(triangles, dtype=np.int64)


def _any_inside_triangle(points: np.ndarray, a, b, c) -> bool:
    """Whether any of ``points`` (M, 2) lies inside or on the counter-clockwise triangle abc."""
    def side(p0, p1):
        return (p1[0] - p0[0]) * (points[:, 1] - p0[1]) - (p1[1] - p0[1]) * (points[:, 0] - p0[0])
    inside = (side(a, b) >= 0) & (side(b, c) >= 0) & (side(c, a) >= 0)
    # vertices identical to a corner (touching outlines) do not block the ear
    same = (np.all(points == a, axis=1) | np.all(points == b, axis=1) | np.all(points == c, axis=1))
    return bool(np.any(inside & ~same))


def polygon_area(points: np.ndarray) -> float:
    """Unsigned area of a simple polygon ``(N, 2)``."""
    return abs(_signed_area(np.asarray(points, dtype=np.float64)))


def _depth_raster(polygon, cell: float):
    """``(points (N, 2), origin (2,), mask (H, W) uint8, depth (H, W) float32 in cells)`` of a
    polygon rasterised on a grid of ``cell`` (cell (r, c) centred at ``origin + (c, r) * cell``)."""
    import cv2

    pts = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 3:
        raise ValueError(f"polygon needs at least 3 points, got {len(pts)}")
    if not cell > 0:
        raise ValueError(f"cell must be > 0, got {cell}")
    origin = pts.min(axis=0) - 2 * cell
    size = np.ceil((pts.max(axis=0) - origin) / cell).astype(int) + 3
    mask = np.zeros((int(size[1]), int(size[0])), dtype=np.uint8)
    cv2.fillPoly(mask, [np.round((pts - origin) / cell).astype(np.int32).reshape(-1, 1, 2)], 1)
    depth = cv2.distanceTransform(mask, cv2.DIST_L2, 5)
    return pts, origin, mask, depth


def nearest_inside(polygon, points, *, depth: float, cell: float) -> np.ndarray:
    """Each point moved to the nearest place at least ``depth`` inside the polygon (or, in a
    polygon thinner than that, half its greatest depth); points already that deep stay.

    Parameters
    ----------
    polygon : (N, 2) float64, N >= 3, any units
    points : (M, 2) float64, same units
    depth, cell : minimum depth and raster cell size (polygon units; the answer is within
        about one cell)

    Returns
    -------
    (M, 2) float64
    """
    pts, origin, mask, dist = _depth_raster(polygon, cell)
    query = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not mask.any():
        return query.copy()
    need = min(depth / cell, 0.5 * float(dist.max()))
    rows, cols = np.nonzero(dist >= need)
    centres = origin + np.column_stack([cols, rows]) * cell
    out = query.copy()
    for i, q in enumerate(query):
        c = np.round((q - origin) / cell).astype(int)
        if 0 <= c[1] < dist.shape[0] and 0 <= c[0] < dist.shape[1] and dist[c[1], c[0]] >= need:
            continue
        out[i] = centres[int(np.argmin(((centres - q) ** 2).sum(axis=1)))]
    return out


def deepest_point(polygon, *, cell: float) -> np.ndarray:
    """The point inside a polygon farthest from its edge (the safest place to pick cloth up).

    Parameters
    ----------
    polygon : (N, 2) float64, N >= 3, any units
    cell : raster cell size in the polygon's units (the answer is within about one cell)

    Returns
    -------
    (2,) float64
    """
    pts, origin, mask, depth = _depth_raster(polygon, cell)
    if not mask.any():
        return pts.mean(axis=0)
    # of the (near-)deepest cells, the one nearest the region's centroid (a bar has a ridge of them)
    rows, cols = np.nonzero(depth >= depth.max() - 1.0)
    mr, mc = np.nonzero(mask)
    d2 = (rows - mr.mean()) ** 2 + (cols - mc.mean()) ** 2
    k = int(np.argmin(d2))
    return origin + np.array([cols[k], rows[k]], dtype=np.float64) * cell
