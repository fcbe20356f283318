"""Sock images from the simulator's camera, labelled, for the classifiers (not pure: pybullet).

The closed loop shows the daemon pybullet renders of ``sim.world`` textures (``sim.cell.looks``) on
meshes, seen by the overhead camera at 2 px/mm, and the daemon segments them itself: a domain the
data set's images (3 px/mm, ground-truth masks) do not cover. :func:`sim_render_items` builds
seeded scenes with ``sim.cell.rules.make_layout`` and ``sim.cell.bullet.BulletScene`` exactly as the
simulator does, renders them, segments each frame with the daemon's segmentation and keeps the
regions that match one true sock (intersection over union >= ``min_iou``). The items have the form
of ``sim.world.load_dataset``'s, so ``daemon.training.classify.extract_samples`` takes them: the masks
are the *segmented* ones, as the daemon sees them.
"""

from __future__ import annotations

from typing import Iterator

import cv2
import numpy as np

from daemon.perception.segment.core import segment_socks
from daemon.perception.segment.options import SegmentOptions
from schemas.vocab import FLAT_MODES

#: the executive's states: each render shows every sock in one of these (mode class, inside-out)
STATES = (("flat", False), ("flat", True), ("bunched", False), ("bunched", True))


def _truth_masks(scene, table, shape_hw) -> list[np.ndarray]:
    from sim.cell.rules import frame_to_table

    masks = []
    for sock in table.socks:
        look = table.look(sock)
        px = scene.table_to_pixel(frame_to_table(look.outline_mm, sock.xy_m, sock.yaw_rad))
        m = np.zeros(shape_hw, np.uint8)
        cv2.fillPoly(m, [np.round(px).astype(np.int32).reshape(-1, 1, 2)], 1)
        masks.append(m.astype(bool))
    return masks


def match_regions(regions, truth_masks: list[np.ndarray], *, min_iou: float = 0.5) -> list[tuple]:
    """Pair segmented regions with true sock masks by intersection over union.

    Returns ``[(region, truth_index, iou)]`` for the regions whose best true sock overlaps them
    with IoU >= ``min_iou`` (each true sock used at most once, best IoU first)."""
    cands = []
    for r in regions:
        x0, y0, x1, y1 = (int(v) for v in r.bbox_px)
        for k, t in enumerate(truth_masks):
            inter = np.count_nonzero(r.mask[y0:y1, x0:x1] & t[y0:y1, x0:x1])
            if inter == 0:
                continue
            union = np.count_nonzero(r.mask) + np.count_nonzero(t) - inter
            cands.append((inter / union, r, k))
    cands.sort(key=lambda c: -c[0])
    used_r, used_t, out = set(), set(), []
    for iou, r, k in cands:
        if iou < min_iou or id(r) in used_r or k in used_t:
            continue
        used_r.add(id(r))
        used_t.add(k)
        out.append((r, k, float(iou)))
    return out


def sim_render_items(*, n_renders: int, seed: int, socks_per_render: int = 13,
                     background: str = "auto", flat_modes=FLAT_MODES,
                     stats: dict | None = None) -> Iterator[tuple[np.ndarray, dict]]:
    """Seeded simulator frames with every segmented sock labelled.

    Parameters
    ----------
    n_renders : number of frames (each a fresh table of ``socks_per_render`` socks, drawn from
        the world with seed ``[seed, k]``).
    seed : int
    background : the daemon's segmentation background model.
    stats : optional dict, filled with ``n_true``, ``n_matched``, ``iou`` (list).

    Yields
    ------
    ``(rgb, gt)``: ``rgb`` (H, W, 3) uint8 the camera frame; ``gt`` with ``image``, ``px_per_mm``,
    ``instances`` (int32 map of the matched segmented regions, 1..n) and ``socks`` (``instance``,
    ``sock_id``, ``pair_id`` (None for a stray), ``design_id`` (the product), ``mode``,
    ``inside_out``, ``iou``).
    """
    if n_renders < 1:
        raise ValueError(f"n_renders must be >= 1, got {n_renders}")
    from sim.cell.bullet import BulletScene, CameraSpec
    from sim.cell.looks import world_looks
    from sim.cell.rules import make_layout
    from sim.scenario import VIEW_MARGIN_M
    from sim.world.specs import sample_sock_specs

    camera = CameraSpec()
    ppm = camera.px_per_mm
    looks = world_looks(px_per_mm=ppm)
    hx, hy = (v - VIEW_MARGIN_M for v in camera.view_half_extents_m())
    if stats is not None:
        stats.setdefault("n_true", 0)
        stats.setdefault("n_matched", 0)
        stats.setdefault("iou", [])
    for k in range(n_renders):
        rng = np.random.default_rng([seed, k, 31])
        specs = sample_sock_specs(socks_per_render, rng=rng, n_strays=socks_per_render % 2)
        states = [STATES[(i + k) % len(STATES)] for i in range(socks_per_render)]
        order = rng.permutation(socks_per_render)
        states = [states[i] for i in order]
        modes = [("bunched" if m == "bunched" else str(rng.choice(flat_modes))) for m, _ in states]
        inside = [bool(v) for _, v in states]
        table = make_layout(specs, modes=modes, inside_out=inside, looks=looks, view_x_m=(-hx, hx),
                            view_y_m=(-hy, hy), rng=rng)
        with BulletScene(camera=camera, seed=int(rng.integers(1 << 30))) as scene:
            scene.sync(table)
            rgb = scene.render(full=True)
            truth = _truth_masks(scene, table, rgb.shape[:2])
        regions = segment_socks(rgb, px_per_mm=ppm, options=SegmentOptions(background=background))
        matched = match_regions(regions, truth)
        instances = np.zeros(rgb.shape[:2], np.int32)
        socks = []
        for j, (region, t, iou) in enumerate(matched, start=1):
            instances[region.mask] = j
            s = table.socks[t]
            socks.append({"instance": j, "sock_id": int(seed * 100000 + k * 100 + t),
                          "pair_id": None if s.pair_id is None else int(seed * 100000 + k * 100 + s.pair_id),
                          # the product (pair or multipack) as a split group, unique per frame
                          "design_id": int(seed * 100000 + k * 100 + s.spec.design.design_id),
                          "mode": s.mode, "inside_out": bool(s.inside_out), "iou": iou})
        if stats is not None:
            stats["n_true"] += len(table.socks)
            stats["n_matched"] += len(matched)
            stats["iou"].extend(iou for _, _, iou in matched)
        yield rgb, {"image": f"sim_render_{seed}_{k}", "px_per_mm": ppm, "instances": instances,
                    "socks": socks}
