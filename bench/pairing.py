"""Pairing benchmark: paper Table IV, Fig. 10 (strays), real piles, scale timing, calibration.

Data
----
- synthetic: socks from the sock world (``sim.world``), each rendered flat, sideways and
  rightside-out at :data:`PX_PER_MM` with a random in-plane rotation and mirror, composed on the
  green cloth with the world's lighting, shadow, noise, blur and JPEG (``compose_scene``), and
  described by ``sock_signature`` on its ground-truth mask. Three independent pools (seeds):
  ``train`` (learns the cue weights and the stray threshold), ``test`` (Table IV subsets),
  ``strays`` (socks without mates, added to 50 test pairs for Fig. 10).
- real: the photographs in ``../shared/real-socks/dev/`` (piles of 10 socks; single socks
  photographed twice), segmented with ``daemon.perception.segment.core.segment_socks``.
- spoiled: the test pool again with every sock's mask and light spoiled (``ImageNoise``: outline
  moved, a bite out of it, another exposure and white balance), the imperfect masks of a real
  segmentation; the white piles cut out from marked points (``point_seeded_masks``), as cut,
  spoiled and at a wrong scale estimate.
- timing: histogram signatures of the same layout drawn from a random model (Dirichlet designs,
  multiplicative mate noise), because rendering 10,000 socks would take hours; said so in the JSON.

Signatures are cached in ``data/pairing_cache/`` (ignored by git), keyed by the generator version,
the world's knobs and the pool parameters.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from bench.common import REAL_LONG_SIDE_PX, REAL_PHOTOS_DIR, load_real_photo
from daemon.perception.pairing.learn import (
    cue_distances,
    learn_cue_weights_logistic,
    learn_mode_cue_weights,
    learn_stray_threshold,
    precision_recall,
    right_pairs_possible,
)
from daemon.perception.pairing.matching import (
    COST_POWER,
    FLAT_MODES,
    exact_perfect_matching_networkx,
    match_socks,
    pairwise_chi2,
)
from daemon.perception.pairing.modelfile import save_pairing_model
from daemon.perception.pairing.signature import (
    CUES,
    HUE_KERNEL,
    PAPER_CUES,
    SIGNATURE_VERSION,
    canonical_sock,
    default_layout,
    sock_signature,
    soft_hue,
    weighted_signatures,
)

log = logging.getLogger("sockd.bench.pairing")

REPO = Path(__file__).resolve().parent.parent
CACHE = REPO / "data" / "pairing_cache"
MODEL_PATH = REPO / "daemon" / "models" / "pairing.json"

#: scale of the rendered pairing socks (the signature resamples to 2 px/mm anyway)
PX_PER_MM = 2.0
#: nominal long side of a real sock, used to set the scale of the real photographs (mm)
REAL_SOCK_LENGTH_MM = 240.0

SIZES = (10, 20, 30, 40, 50, 60, 70, 80, 90, 100)
N_SUBSETS = 5
#: paper figures quoted by issues 2 and 5 (Table IV at n = 100; Fig. 10); others not available here
PAPER = {"table4_n100": {"all": 1.0, "size": "0.13-0.15", "color": "0.89-0.91"},
         "all_cues_every_n": 1.0, "strays_recall_at_precision_0.98": 0.961}
CALIBRATION_TARGET = {"size": (0.13, 0.15), "color": (0.89, 0.91)}


# --------------------------------------------------------------------------------------------
# Synthetic pools
# --------------------------------------------------------------------------------------------


def _render_scene(task: dict) -> tuple[np.ndarray, np.ndarray]:
    """Worker: render one sock flat on the green cloth; its scene as (JPEG bytes, mask PNG bytes)."""
    from sim.world import SockSpec, WorldDifficulty, compose_scene, render_sock

    spec = SockSpec.from_json(task["spec"])
    difficulty = WorldDifficulty.from_json(task["difficulty"])
    rng = np.random.default_rng(task["seed"])
    sock = render_sock(spec, mode=task.get("mode", "sideways"), inside_out=False,
                       px_per_mm=PX_PER_MM,
                       rotation_rad=float(rng.uniform(-np.pi, np.pi)),
                       reflect=bool(rng.random() < difficulty.reflect_share), rng=rng,
                       difficulty=difficulty)
    h, w = sock.alpha.shape
    margin = 40
    scene = compose_scene([sock], rng=rng, background="green_cloth",
                          size_wh=(w + 2 * margin, h + 2 * margin), positions=[(margin, margin)],
                          difficulty=difficulty)
    ok, mask_png = cv2.imencode(".png", (scene.instances == 1).astype(np.uint8))
    if not ok:
        raise RuntimeError("OpenCV could not encode a mask as PNG")
    return np.frombuffer(scene.jpeg, np.uint8), mask_png.ravel()


def decode_scene(jpeg: np.ndarray, mask_png: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rgb (H, W, 3) uint8, mask (H, W) bool) of a cached pool scene (the JPEG as stored)."""
    rgb = cv2.cvtColor(cv2.imdecode(jpeg, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return rgb, cv2.imdecode(mask_png, cv2.IMREAD_UNCHANGED) > 0


@dataclass(frozen=True)
class ImageNoise:
    """How a training sock's image and mask are spoiled before its signature, so the learned
    weights and stray threshold expect what a segmentation of a real photograph gives, not the
    renderer's exact mask and light.

    The outline moves in or out by up to ``boundary_mm`` (a uniform draw; in: the sock's edge
    lost, out: background taken in); with probability ``bite_share`` a disk of radius drawn
    from ``bite_radius_mm`` centred on the outline is cut away (a heel or toe the segmentation
    lost); the image is scaled by a gain drawn from ``gain`` and each channel by a further
    ``1 + N(0, channel_sd)`` (another exposure and white balance).
    """

    boundary_mm: float = 3.0
    bite_share: float = 0.5
    bite_radius_mm: tuple[float, float] = (5.0, 20.0)
    gain: tuple[float, float] = (0.8, 1.15)
    channel_sd: float = 0.04

    @classmethod
    def preset(cls, name: str) -> "ImageNoise | None":
        """``"exact"``: none (ground-truth masks, the renderer's light: what the shipped model
        is learned from); ``"photo"``: the defaults, what a segmentation of a photograph and
        another exposure give (the robustness figures)."""
        presets = {"exact": None, "photo": cls()}
        if name not in presets:
            raise ValueError(f"image noise preset must be one of {sorted(presets)}, got {name!r}")
        return presets[name]

    def key(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


def spoil(rgb: np.ndarray, mask: np.ndarray, *, px_per_mm: float, noise: ImageNoise,
          rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``(rgb, mask)`` spoiled as ``noise`` says (see :class:`ImageNoise`); a mask that would
    keep less than half of its pixels is left as it was."""
    m8 = mask.astype(np.uint8)
    shift_px = int(round(rng.uniform(-noise.boundary_mm, noise.boundary_mm) * px_per_mm))
    if shift_px:
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * abs(shift_px) + 1,) * 2)
        m8 = (cv2.dilate if shift_px > 0 else cv2.erode)(m8, disk)
    if rng.random() < noise.bite_share:
        outline = cv2.findContours(m8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0]
        if outline:
            pts = np.vstack([c[:, 0] for c in outline])
            x, y = pts[rng.integers(len(pts))]
            radius_px = int(round(rng.uniform(*noise.bite_radius_mm) * px_per_mm))
            cv2.circle(m8, (int(x), int(y)), radius_px, 0, -1)
    out_mask = m8.astype(bool)
    if 2 * int(out_mask.sum()) < int(mask.sum()):
        out_mask = mask
    gain = rng.uniform(*noise.gain) * (1.0 + rng.normal(0.0, noise.channel_sd, 3))
    out_rgb = np.clip(rgb.astype(np.float32) * gain.astype(np.float32), 0, 255).astype(np.uint8)
    return out_rgb, out_mask


def _signature_of_scene(task) -> np.ndarray:
    item, noise, seed = task
    rgb, mask = decode_scene(*item)
    if noise is not None:
        rgb, mask = spoil(rgb, mask, px_per_mm=PX_PER_MM, noise=noise,
                          rng=np.random.default_rng(seed))
    return sock_signature(rgb, mask, px_per_mm=PX_PER_MM)


def synthetic_images(name: str, *, n_pairs: int, n_strays: int, seed: int, difficulty=None,
                     workers: int = 2, mode: str = "sideways") -> tuple[list, list, list]:
    """Rendered pool scenes ``[(jpeg, mask_png)]``, pair ids (the physical pairs: subsets and
    splits are drawn by these) and pairing keys (``sim.world.pairing_key``: what scoring counts
    as a right pair, any two socks of one multipack included), None for strays; cached on disk
    (keyed by the generator version, the world's knobs and the pool parameters, not by the
    signature, so a signature change does not re-render). ``mode``: the flat mode every sock of
    the pool is rendered in ("sideways", "heel_up", "heel_down"; the same socks, rotations and
    mirrors in each, so pools of one seed in two modes show each sock twice)."""
    from sim.world import DEFAULT_DIFFICULTY, GENERATOR_VERSION, pairing_key, sample_sock_specs

    difficulty = DEFAULT_DIFFICULTY if difficulty is None else difficulty
    dj = difficulty.to_json()
    params = {"v": GENERATOR_VERSION, "d": dj, "pairs": n_pairs, "strays": n_strays,
              "seed": seed, "ppm": PX_PER_MM, "images": 1}
    if mode != "sideways":
        params["mode"] = mode
    key = json.dumps(params, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    path = CACHE / f"{name}{'' if mode == 'sideways' else '_' + mode}_images_{digest}.npz"
    if path.exists():
        with np.load(path, allow_pickle=False) as z:
            ids = [None if p < 0 else int(p) for p in z["pair_ids"]]
            keys = [None if k < 0 else int(k) for k in z["pairing_keys"]]
            n = len(ids)
            return [(z[f"jpeg_{i}"], z[f"mask_{i}"]) for i in range(n)], ids, keys
    specs = sample_sock_specs(2 * n_pairs + n_strays, rng=np.random.default_rng([seed, 7]),
                              n_strays=n_strays, difficulty=difficulty)
    tasks = [{"spec": s.to_json(), "difficulty": dj, "seed": [seed, 11, i], "mode": mode}
             for i, s in enumerate(specs)]
    t0 = time.perf_counter()
    items = _map(_render_scene, tasks, workers=workers)
    log.info("pool %s: %d socks rendered in %.0f s", name, len(tasks), time.perf_counter() - t0)
    ids = [s.pair_id for s in specs]
    keys = [pairing_key(s) for s in specs]
    CACHE.mkdir(parents=True, exist_ok=True)
    arrays = {f"jpeg_{i}": j for i, (j, _) in enumerate(items)}
    arrays.update({f"mask_{i}": m for i, (_, m) in enumerate(items)})
    np.savez(path, pair_ids=np.array([-1 if p is None else p for p in ids]),
             pairing_keys=np.array([-1 if k is None else k for k in keys]), **arrays)
    return items, ids, keys


def _map(fn, tasks, *, workers: int) -> list:
    if workers > 1 and len(tasks) > 1:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        with ProcessPoolExecutor(max_workers=workers) as pool:
            return list(pool.map(fn, tasks, chunksize=4))
    return [fn(t) for t in tasks]


def _signature_code_digest() -> str:
    """sha256 of the source files the signature is computed by (a cache key part)."""
    root = REPO / "daemon" / "perception"
    h = hashlib.sha256()
    for name in ("pairing/signature.py", "pairing/design.py", "texture/lbp.py", "texture/color.py",
                 "checks.py"):
        h.update((root / name).read_bytes())
    return h.hexdigest()[:16]


def synthetic_pool(name: str, *, n_pairs: int, n_strays: int, seed: int, difficulty=None,
                   workers: int = 2, mode: str = "sideways",
                   noise: ImageNoise | None = None) -> tuple[np.ndarray, list, list]:
    """Signatures (n, D), pair ids and pairing keys (None for strays; see
    :func:`synthetic_images`) of a rendered pool (every sock flat in ``mode``), each sock's
    image and mask spoiled by ``noise`` first (None: as rendered, with its ground-truth mask;
    the draws are seeded by the pool's seed, mode and sock); the signatures are cached beside
    the images, keyed by the images, the noise and the signature's source code."""
    items, ids, keys = synthetic_images(name, n_pairs=n_pairs, n_strays=n_strays, seed=seed,
                                        difficulty=difficulty, workers=workers, mode=mode)
    h = hashlib.sha256(_signature_code_digest().encode())
    if noise is not None:
        h.update(noise.key().encode())
    for jpeg, mask in items:
        h.update(hashlib.sha256(jpeg.tobytes() + mask.tobytes()).digest())
    path = CACHE / f"{name}_signatures_{h.hexdigest()[:16]}.npy"
    if path.exists():
        return np.load(path, allow_pickle=False), ids, keys
    mode_index = FLAT_MODES.index(mode)
    tasks = [(item, noise, [seed, 13, mode_index, i]) for i, item in enumerate(items)]
    x = np.stack(_map(_signature_of_scene, tasks, workers=workers))
    np.save(path, x, allow_pickle=False)
    return x, ids, keys


# --------------------------------------------------------------------------------------------
# Scoring
# --------------------------------------------------------------------------------------------


def pair_accuracy(matching, keys) -> float:
    """Share of the right pairs the socks can form that the matching made (``keys``: pairing
    keys, so any two socks of one multipack count as a right pair)."""
    n_true = right_pairs_possible(keys)
    good = sum(1 for p in matching.pairs if keys[p.i] is not None and keys[p.i] == keys[p.j])
    return good / n_true if n_true else float("nan")


def learning_subset(pair_ids, keys) -> np.ndarray:
    """Indices of a pool's socks that the cue weights learn from: the strays and, of each
    product, the socks of its first pair only (the learner takes every other sock for a
    non-mate, and another pair of the same multipack is no non-mate)."""
    first: dict = {}
    keep = []
    for i, (p, k) in enumerate(zip(pair_ids, keys)):
        if p is None or first.setdefault(k, p) == p:
            keep.append(i)
    return np.array(keep, dtype=np.int64)


def split_by_product(pair_ids, keys, *, rng) -> tuple[np.ndarray, np.ndarray]:
    """Two halves of a pool, split by product (mates and multipack siblings on one side);
    strays split at random."""
    products = sorted({k for k in keys if k is not None})
    side = {k: bool(b) for k, b in zip(rng.permutation(products),
                                       np.arange(len(products)) % 2)}
    a = [i for i, k in enumerate(keys) if (side[k] if k is not None else rng.random() < 0.5)]
    b = sorted(set(range(len(keys))) - set(a))
    return np.array(a, dtype=np.int64), np.array(b, dtype=np.int64)


def _pr_points(x, ids, thresholds) -> list[dict]:
    """Precision and recall of optimal matching with each stray threshold."""
    pts = []
    for s in thresholds:
        m = match_socks(x, method="optimal", stray_cost=float(s))
        prec, rec = precision_recall(m, ids)
        pts.append({"stray_cost": float(s), "precision": prec, "recall": rec,
                    "pairs": len(m.pairs)})
    return pts


def confidence_reliability(x, ids, model, *, layout) -> dict:
    """How well the pairs' confidences are calibrated: the perfect matching's pairs binned by
    confidence, with the share of true pairs in each bin, and the Brier score."""
    m = match_socks(x, method="optimal", cue_weights=model["cue_weights"], layout=layout,
                    confidence_intercept=model["confidence_intercept"])
    conf = np.array([p.confidence for p in m.pairs])
    true = np.array([ids[p.i] is not None and ids[p.i] == ids[p.j] for p in m.pairs])
    edges = np.array([0.0, 0.5, 0.8, 0.9, 0.95, 0.99, 1.0 + 1e-9])
    bins = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (conf >= lo) & (conf < hi)
        if sel.any():
            bins.append({"confidence": [float(lo), float(min(hi, 1.0))], "pairs": int(sel.sum()),
                         "mean_confidence": float(conf[sel].mean()),
                         "true_share": float(true[sel].mean())})
    return {"pairs": len(conf), "brier": float(np.mean((conf - true) ** 2)), "bins": bins}


def _recall_at_precision(points, target) -> float:
    ok = [p["recall"] for p in points if p["precision"] >= target]
    return max(ok) if ok else 0.0


# --------------------------------------------------------------------------------------------
# Real photographs
# --------------------------------------------------------------------------------------------


def _real_regions(rgb, segment_socks):
    """Regions and scale of a real photograph, segmented as ``bench/segmentation.py`` does it:
    ``segment_socks(..., options=SegmentOptions.preset("photo"))`` at the scale ``estimate_px_per_mm`` reads from the
    socks' widths (no ruler in the photographs)."""
    from daemon.perception.segment.core import estimate_px_per_mm
    from daemon.perception.segment.options import SegmentOptions

    ppm = estimate_px_per_mm(rgb, segment_options=SegmentOptions.preset("photo"))
    return segment_socks(rgb, px_per_mm=ppm, options=SegmentOptions.preset("photo")), ppm


def real_single_signatures(files, segment_socks) -> tuple[list[str], list[np.ndarray]]:
    """Signature of the largest segmented sock in each single-sock photograph, with its name."""
    names, sigs = [], []
    for f in files:
        rgb, _ = load_real_photo(f)
        regions, _ = _real_regions(rgb, segment_socks)
        if not regions:
            raise ValueError(f"no sock found in {f.name}")
        r = max(regions, key=lambda q: q.area_px)
        # one sock per photograph, zoom unknown: its own length sets the scale (so the size cue
        # keeps only the sock's aspect ratio here)
        long_px = max(cv2.minAreaRect(cv2.findNonZero(r.mask.view(np.uint8)))[1])
        names.append(f.name.split("-")[2])
        sigs.append(sock_signature(rgb, r.mask, px_per_mm=long_px / REAL_SOCK_LENGTH_MM))
    return names, sigs


def _real_inputs(pattern: str):
    """(files, segment_socks) for real photographs, or (None, reason to skip)."""
    files = sorted(REAL_PHOTOS_DIR.glob(pattern)) if REAL_PHOTOS_DIR.is_dir() else []
    if not files:
        return None, f"no {pattern} photographs at {REAL_PHOTOS_DIR}"
    try:
        from daemon.perception.segment.core import segment_socks
    except ImportError:
        return None, "daemon.perception.segment.core is not built yet"
    return files, segment_socks


#: hand-marked point inside each sock of the pile photographs, socks numbered 1..10 from the top
#: as the README does (its true pairs are (1, 2), (3, 4), ...), in pixels (x, y) of the
#: photograph resized to ``REAL_LONG_SIDE_PX`` on its long side. For SCORING only: the pairing
#: sees the segmented regions' pixels, never these points or any position.
REAL_PILE_SOCK_POINTS_PX = {
    "piles-straight_line-20260101_090737.jpg": [
        (410, 175), (391, 258), (409, 364), (373, 444), (356, 560), (391, 684), (427, 836),
        (409, 996), (373, 1156), (373, 1333)],
    "piles-straight_line-20260101_090807.jpg": [
        (409, 142), (409, 222), (409, 302), (373, 418), (356, 533), (356, 667), (409, 827),
        (373, 1004), (320, 1227), (302, 1422)],
    "piles-straight_line-20260101_091152.jpg": [
        (409, 133), (391, 258), (356, 382), (391, 533), (409, 667), (409, 809), (409, 951),
        (391, 1084), (409, 1244), (409, 1413)],
    "piles-straight_line-20260101_091201.jpg": [
        (391, 160), (373, 267), (391, 373), (391, 471), (356, 604), (356, 738), (356, 889),
        (356, 1031), (356, 1227), (356, 1404)],
}
#: the all-white piles (README)
REAL_WHITE_PILES = ("piles-straight_line-20260101_091152.jpg",
                    "piles-straight_line-20260101_091201.jpg")
#: a sock's marked point may lie this far outside its region and still name it (marks near edges)
REAL_POINT_TOLERANCE_PX = 15.0


def regions_of_points(masks, points_px, *, tolerance_px: float) -> list:
    """For each point (x, y), the index of the region (mask) that contains it, else of the
    nearest region within ``tolerance_px``, else None."""
    out = []
    dists = [cv2.distanceTransform((~m).view(np.uint8), cv2.DIST_L2, 3) for m in masks]
    for x, y in points_px:
        d = [float(t[int(y), int(x)]) for t in dists]
        k = int(np.argmin(d)) if d else -1
        out.append(k if k >= 0 and d[k] <= tolerance_px else None)
    return out


def score_pile(matching, sock_regions: list) -> dict:
    """Score a matching of a pile's regions against the true pairs (1, 2), (3, 4), ...

    ``sock_regions[s]``: the region that sock s + 1 lies in (None: no region). A region holding
    several socks counts as one found sock; a true pair is right when its two socks lie in two
    different regions and the matching paired exactly those two. An accepted pair is wrong when
    its two regions hold socks that are not mates, or when either holds no sock (a fragment of
    the background or of a sock already named).
    """
    found = {r for r in sock_regions if r is not None}
    partner = matching.partner_of()
    correct = 0
    for a in range(0, len(sock_regions) - 1, 2):
        ra, rb = sock_regions[a], sock_regions[a + 1]
        if ra is not None and rb is not None and ra != rb and partner.get(ra) == rb:
            correct += 1
    socks_in = {}
    for s, r in enumerate(sock_regions):
        if r is not None:
            socks_in.setdefault(r, set()).add(s // 2)
    wrong = 0
    for p in matching.pairs:
        pa, pb = socks_in.get(p.i, set()), socks_in.get(p.j, set())
        if not (len(pa) == 1 and pa == pb):
            wrong += 1
    return {"socks_found": len(found), "pairs_correct": correct, "pairs_wrong": wrong,
            "regions_with_two_socks": sum(1 for r in found if sock_regions.count(r) > 1)}


def real_piles(model: dict, layout) -> dict:
    """Segment, pair and score each pile photograph (true pairs (1,2), (3,4)... from the top).

    The socks are segmented with ``segment_socks``; every region gets a signature and the
    perfect matching pairs all regions with the shipped model (no positions). The score maps
    regions to socks by the hand-marked points (:data:`REAL_PILE_SOCK_POINTS_PX`, see
    :func:`score_pile`). Besides the shipped model, the same without the scale cues (the
    photographs have no scale; each one's is set from its socks' median length), and with the
    cross-mode weights (what ``match_socks`` uses when the socks' modes are unknown).
    """
    files, segment_socks = _real_inputs("piles-*.jpg")
    if files is None:
        return {"skipped": segment_socks}
    per = {}
    scale_free = dict(model["cue_weights"], size=0.0, shape=0.0)
    for f in files:
        rgb, _ = load_real_photo(f)
        regions, ppm = _real_regions(rgb, segment_socks)
        points = REAL_PILE_SOCK_POINTS_PX.get(f.name)
        entry = {"regions": len(regions), "all_white": f.name in REAL_WHITE_PILES,
                 "pairs_total": 5, "px_per_mm_estimated": round(ppm, 3)}
        if points is None:
            entry.update(socks_found=0, pairs_correct=0, pairs_wrong=0,
                         note="no hand-marked sock points for this photograph: not scored")
            per[f.name] = entry
            continue
        masks = [r.mask for r in regions]
        sock_regions = regions_of_points(masks, points, tolerance_px=REAL_POINT_TOLERANCE_PX)
        entry["sock_regions"] = sock_regions
        usable = [k for k, r in enumerate(regions) if int(r.mask.sum()) > 0]
        sigs, kept = [], []
        for k in usable:
            try:
                sigs.append(sock_signature(rgb, regions[k].mask, px_per_mm=ppm))
                kept.append(k)
            except ValueError as exc:  # a tiny fragment: no signature, left out of the pairing
                log.info("%s region %d: %s", f.name, k, exc)
        entry["regions_without_signature"] = len(regions) - len(kept)
        local = {k: i for i, k in enumerate(kept)}
        sock_local = [None if r is None or r not in local else local[r] for r in sock_regions]
        for name, weights in (("learned", model["cue_weights"]),
                              ("learned_without_scale_cues", scale_free),
                              ("cross_mode_weights", model["cross_mode_cue_weights"])):
            m = match_socks(np.stack(sigs), method="optimal", cue_weights=weights,
                            layout=layout, confidence_intercept=model["confidence_intercept"])
            sc = score_pile(m, sock_local)
            sc["pairs"] = sorted([int(kept[p.i]), int(kept[p.j])] for p in m.pairs)
            entry[name] = sc
        entry.update({k: entry["learned"][k] for k in ("socks_found", "pairs_correct",
                                                        "pairs_wrong")})
        per[f.name] = entry
    keys = ("socks_found", "pairs_correct", "pairs_wrong", "pairs_total")
    return {"per_photo": per,
            **{k: sum(e[k] for e in per.values()) for k in keys},
            "without_scale_cues": {k: sum(e.get("learned_without_scale_cues", {}).get(k, 0)
                                          for e in per.values()) for k in keys[:3]},
            "cross_mode_weights": {k: sum(e.get("cross_mode_weights", {}).get(k, 0)
                                          for e in per.values()) for k in keys[:3]},
            "non_white": {k: sum(e[k] for e in per.values() if not e["all_white"])
                          for k in keys},
            "scoring": "regions from segment_socks, all paired by the optimal perfect matching "
                       "(no positions); socks 1..10 named by hand-marked points "
                       "(REAL_PILE_SOCK_POINTS_PX, a point within "
                       f"{REAL_POINT_TOLERANCE_PX} px of a region names it); socks_found = "
                       "regions that hold at least one sock (a region with two socks counts "
                       "once); a true pair is correct when its socks lie in two regions paired "
                       "with each other; a pair is wrong unless both regions hold only the same "
                       "one true pair's socks",
            "scale": "px_per_mm from estimate_px_per_mm (the socks' widths), segmented with "
                     f"the photo preset as bench/segmentation.py; photos resized to "
                     f"{REAL_LONG_SIDE_PX} px on the long side"}


#: point-seeded masks (:func:`point_seeded_masks`): a sock's window reaches this far (px, at
#: ``REAL_LONG_SIDE_PX``) past the half-way line to its neighbours' points, and this far either
#: side of its own point; GrabCut's iterations; radii (px) of the surely-sock disk at the sock's
#: point and the surely-background disks at the other socks' points
SEEDED_BAND_PAD_PX = 25
SEEDED_HALF_WIDTH_PX = 175
SEEDED_GRABCUT_ITERATIONS = 6
SEEDED_SOCK_DISK_PX = 15
SEEDED_OTHER_DISK_PX = 20
#: the image scale GrabCut works at: full, because white socks pair by small details of their
#: outlines (at 0.5 two pairs of one white pile swap)
SEEDED_WORK_SCALE = 1.0


def point_seeded_masks(rgb: np.ndarray, points_px) -> list[np.ndarray]:
    """One (H, W) bool mask per marked point (x, y) of a column of socks, deterministically:

    1. each sock's window spans the column half-way to its neighbours' points (plus
       :data:`SEEDED_BAND_PAD_PX`) and :data:`SEEDED_HALF_WIDTH_PX` either side of its point;
    2. GrabCut (OpenCV's, its random generator seeded) in that window, on the image at
       :data:`SEEDED_WORK_SCALE` (for speed): probably sock inside, surely sock a disk at the
       sock's point, surely background the disks at the other socks' points and a margin
       around the window (where GrabCut learns the cloth's colours);
    3. the connected part holding the sock's point, opened by 5 x 5 px; a pixel that two
       windows claim goes to the nearer point; back to full size (nearest neighbour).

    A development stand-in for a segmentation of the white piles (the daemon's still merges
    them): the masks are imperfect the way a segmentation's are (a dark logo or a grey heel on
    the outline lost, a shadow taken in). Only for socks in one column with gaps between them.
    Distances are px at ``REAL_LONG_SIDE_PX``.
    """
    f = SEEDED_WORK_SCALE
    h0, w0 = rgb.shape[:2]
    small = cv2.resize(rgb, (round(w0 * f), round(h0 * f)), interpolation=cv2.INTER_AREA)
    h, w = small.shape[:2]
    bgr = np.ascontiguousarray(small[:, :, ::-1])
    pts = [(int(round(x * f)), int(round(y * f))) for x, y in points_px]
    pad, half, margin = (round(v * f) for v in (SEEDED_BAND_PAD_PX, SEEDED_HALF_WIDTH_PX, 80))
    ys = [y for _, y in pts]
    masks = []
    for k, (x, y) in enumerate(pts):
        y0 = (ys[k - 1] + y) // 2 - pad if k > 0 else y - round(120 * f)
        y1 = (ys[k + 1] + y) // 2 + pad if k < len(ys) - 1 else y + round(120 * f)
        y0, y1 = max(0, y0), min(h, y1)
        x0, x1 = max(0, x - half), min(w, x + half)
        cx0, cy0 = max(0, x0 - margin // 2), max(0, y0 - margin // 2)
        cx1, cy1 = min(w, x1 + margin // 2), min(h, y1 + margin // 2)
        gc = np.full((cy1 - cy0, cx1 - cx0), cv2.GC_BGD, np.uint8)
        gc[y0 - cy0:y1 - cy0, x0 - cx0:x1 - cx0] = cv2.GC_PR_FGD
        for j, (xo, yo) in enumerate(pts):
            if j != k and cy0 <= yo < cy1:
                cv2.circle(gc, (xo - cx0, yo - cy0), round(SEEDED_OTHER_DISK_PX * f),
                           cv2.GC_BGD, -1)
        cv2.circle(gc, (x - cx0, y - cy0), round(SEEDED_SOCK_DISK_PX * f), cv2.GC_FGD, -1)
        cv2.setRNGSeed(0)
        cv2.grabCut(bgr[cy0:cy1, cx0:cx1].copy(), gc, None, np.zeros((1, 65)),
                    np.zeros((1, 65)), SEEDED_GRABCUT_ITERATIONS, cv2.GC_INIT_WITH_MASK)
        fg = ((gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)).astype(np.uint8)
        opening = max(3, round(5 * f) | 1)
        fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, np.ones((opening, opening), np.uint8))
        _, label = cv2.connectedComponents(fg)
        mask = np.zeros((h, w), bool)
        mask[cy0:cy1, cx0:cx1] = (label == label[y - cy0, x - cx0]) & (fg > 0)
        masks.append(mask)
    stack = np.stack(masks)
    yy, xx = np.nonzero(stack.sum(axis=0) > 1)
    if len(yy):
        d = np.stack([np.hypot(xx - px, yy - py) for px, py in pts])
        d[~stack[:, yy, xx]] = np.inf
        stack[:, yy, xx] = False
        stack[np.argmin(d, axis=0), yy, xx] = True
    return [cv2.resize(m.view(np.uint8), (w0, h0), interpolation=cv2.INTER_NEAREST).view(bool)
            for m in stack]


def own_length_scale(masks) -> float:
    """px/mm of a photograph without a scale: its socks' median long side (minimum-area
    rectangle) taken as :data:`REAL_SOCK_LENGTH_MM`."""
    long_px = [max(cv2.minAreaRect(cv2.findNonZero(m.view(np.uint8)))[1]) for m in masks]
    return float(np.median(long_px)) / REAL_SOCK_LENGTH_MM


def daemon_pairing_options(model: dict, layout) -> dict:
    """``match_socks`` options of the daemon's pair request for socks of unknown flat modes
    (``daemon.node.handlers.learned_pairing`` with this model)."""
    return {"stray_cost": float(model["stray_cost"]), "cue_weights": model["cue_weights"],
            "layout": layout, "cross_mode_weights": model["cross_mode_cue_weights"],
            "confidence_intercept": model["confidence_intercept"]}


#: how the white piles' point-seeded masks and photographs are varied (:func:`real_white_piles`)
WHITE_PILE_VARIANTS = ("as_cut", "spoiled", "scale_x0.6", "scale_x1.6")


def labelled_pile(name: str, scale: float) -> tuple[list[tuple[int, int]], list[str]]:
    """A labelled photograph's sock points (x, y) in px of the photo resized by ``scale`` (as
    ``load_real_photo`` returns it) and each sock's mate group (``daemon/training/real_labels.json``)."""
    from daemon.training.real_data import load_labels

    socks = load_labels()[f"dev/{name}"]["socks"]
    return ([(int(round(s["point_px"][0] * scale)), int(round(s["point_px"][1] * scale)))
             for s in socks], [s["mate_group"] for s in socks])


def real_white_piles(model: dict, layout) -> dict:
    """The two white piles cut out by :func:`point_seeded_masks` from their labelled points,
    paired as the daemon's pair request pairs them (:func:`daemon_pairing_options`, modes
    unknown) and by the perfect matching (everybody paired), as cut, spoiled (every sock's mask
    and light by ``ImageNoise.preset("photo")``, seeded per photo and sock) and at a scale
    estimate 0.6 and 1.6 times the photo's own (:func:`own_length_scale`); scored by the
    labels' mate groups."""
    files = [REAL_PHOTOS_DIR / name for name in REAL_WHITE_PILES]
    if not all(f.is_file() for f in files):
        return {"skipped": f"white pile photographs not found at {REAL_PHOTOS_DIR}"}
    options = daemon_pairing_options(model, layout)
    noise = ImageNoise.preset("photo")
    per = {}
    totals = {v: {"daemon_correct": 0, "daemon_wrong": 0, "perfect_correct": 0}
              for v in WHITE_PILE_VARIANTS}
    for f_i, f in enumerate(files):
        rgb, scale = load_real_photo(f)
        points, groups = labelled_pile(f.name, scale)
        masks = point_seeded_masks(rgb, points)
        ppm = own_length_scale(masks)
        entry = {"px_per_mm_estimated": round(ppm, 3)}
        for variant in WHITE_PILE_VARIANTS:
            factor = float(variant.split("_x")[1]) if variant.startswith("scale_x") else 1.0
            sigs = []
            for k, m in enumerate(masks):
                img = rgb
                if variant == "spoiled":
                    img, m = spoil(rgb, m, px_per_mm=ppm, noise=noise,
                                   rng=np.random.default_rng([f_i, k, 17]))
                sigs.append(sock_signature(img, m, px_per_mm=ppm * factor))
            x = np.stack(sigs)
            daemon = match_socks(x, method="optimal", modes=None, **options)
            perfect = match_socks(x, method="optimal", cue_weights=options["cue_weights"],
                                  layout=layout, modes=None,
                                  cross_mode_weights=options["cross_mode_weights"])
            sc = {"daemon_correct": sum(groups[p.i] == groups[p.j] for p in daemon.pairs),
                  "daemon_wrong": sum(groups[p.i] != groups[p.j] for p in daemon.pairs),
                  "daemon_strays": len(daemon.strays),
                  "perfect_correct": sum(groups[p.i] == groups[p.j] for p in perfect.pairs),
                  "mate_costs": [round(float(p.cost), 3) for p in sorted(
                      (p for p in perfect.pairs if groups[p.i] == groups[p.j]),
                      key=lambda p: p.cost)]}
            entry[variant] = sc
            for key in totals[variant]:
                totals[variant][key] += sc[key]
        per[f.name] = entry
    return {"per_photo": per, "totals": totals, "pairs_total": 5 * len(files),
            "stray_cost": options["stray_cost"],
            "masks": "point_seeded_masks from the labelled points (daemon/training/real_labels.json; GrabCut "
                     "from one point per sock): a development stand-in for the daemon's "
                     "segmentation",
            "pairing": "daemon: the pair request's matching (learned model, its stray "
                       "threshold, flat modes unknown: cross-mode weights); perfect: the same "
                       "costs, every sock paired",
            "split": "tune (the white pile scene)"}


def real_singles(model: dict, layout) -> dict:
    """Is each single-sock photograph's nearest neighbour the other photograph of that sock?"""
    files, segment_socks = _real_inputs("socks-colorful-*.jpg")
    if files is None:
        return {"skipped": segment_socks}
    names, sigs = real_single_signatures(files, segment_socks)
    out = {"photos": [f.name for f in files]}
    # the photographs carry no scale (each sock's length is assumed), so besides the shipped
    # model the check is also made without the scale cues
    scale_free = dict(model["cue_weights"], size=0.0, shape=0.0)
    for name, weights in (("learned", model["cue_weights"]), ("learned_without_scale_cues",
                                                              scale_free)):
        x = weighted_signatures(np.stack(sigs), layout=layout, cue_weights=weights)
        d = pairwise_chi2(x)
        np.fill_diagonal(d, np.inf)
        same = np.array([[a == b for b in names] for a in names])
        own = [bool(same[i, int(j)]) for i, j in enumerate(d.argmin(axis=1))]
        out[name] = {"own_nearest_neighbour": own, "share": float(np.mean(own)),
                     "cost_to_self": [round(float(d[i][same[i]].min()), 3)
                                      for i in range(len(names))],
                     "cost_to_nearest_other": [round(float(d[i][~same[i]].min()), 3)
                                               for i in range(len(names))]}
    out["own_nearest_neighbour"] = out["learned"]["own_nearest_neighbour"]
    out["share"] = out["learned"]["share"]
    return out


# --------------------------------------------------------------------------------------------
# Timing
# --------------------------------------------------------------------------------------------


def _timing_instance(n: int, rng) -> np.ndarray:
    layout = default_layout()
    parts = []
    m = (n + 1) // 2
    for cue, s in layout.slices.items():
        dim = s.stop - s.start
        if cue in ("size", "shape"):
            base = rng.uniform(0.75, 3.4, (m, dim))
            x = np.repeat(base, 2, axis=0)[:n] + rng.normal(0, 0.02, (n, dim))
        else:
            base = rng.dirichlet(np.full(dim, 0.3), size=m)
            x = np.repeat(base, 2, axis=0)[:n] * np.exp(0.15 * rng.normal(size=(n, dim)))
            x /= x.sum(axis=1, keepdims=True)
        parts.append(np.abs(x))
    return np.hstack(parts)


def timing(sizes, weights, *, networkx_max: int, confidence_intercept: float | None = None) -> dict:
    """Certified optimal matching time per size against networkx's full graph. With the learned
    ``confidence_intercept`` (as the inventory matches) each pair's confidence is its calibrated
    probability; without it the ratio margin costs one more k-nearest-neighbour pass."""
    layout = default_layout()
    rng = np.random.default_rng(5)
    out = {}
    for n in sizes:
        x = _timing_instance(n, rng)
        t0, c0 = time.perf_counter(), time.process_time()
        m = match_socks(x, method="optimal", cue_weights=weights, layout=layout,
                        confidence_intercept=confidence_intercept)
        t_ours = time.perf_counter() - t0
        row = {"optimal_s": round(t_ours, 3), "cpu_s": round(time.process_time() - c0, 3),
               "certified": m.certified,
               "load_average_1min": round(os.getloadavg()[0], 2),
               "total_cost": m.total_cost, "stats": m.stats}
        if n <= networkx_max:
            xw = weighted_signatures(x, layout=layout, cue_weights=weights)
            t0 = time.perf_counter()
            cost = pairwise_chi2(xw) ** COST_POWER
            _, ref = exact_perfect_matching_networkx(cost)
            row["networkx_full_graph_s"] = round(time.perf_counter() - t0, 3)
            row["networkx_total_cost"] = ref
            row["same_total_cost"] = bool(abs(ref - m.total_cost) <= 1e-9 * max(1.0, ref))
        else:
            row["networkx_full_graph_s"] = None
            row["networkx_note"] = "not run: O(n^3) blossom, ~3.6 s at n=200 already"
        out[str(n)] = row
        log.info("timing n=%d: %.2f s", n, t_ours)
    return out


# --------------------------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------------------------


def single_cue_weights(cue: str) -> dict:
    """Cue weights that keep one cue (pairing by that cue alone, as in Table IV)."""
    return {c: (1.0 if c == cue else 0.0) for c in CUES}


#: the single-cue rows of Table IV and the world's calibration match on the paper's plain sum of
#: chi2 distances (cost power 1, as the world was calibrated); the learned models on their own
#: calibrated cost (``pairing.COST_POWER``)
PAPER_COST_POWER = 1.0


def table4(x, ids, keys, weightings: dict, *, sizes, n_subsets, seed=0,
           cost_powers: dict | None = None, methods=("greedy", "optimal")) -> dict:
    """Share of right pairs found, per weighting ``{name: cue_weights}``, greedy and optimal, on
    ``n_subsets`` random subsets of ``n`` socks (whole pairs, by pair id ``ids``) for each ``n``
    in ``sizes``, scored by pairing ``keys`` (multipacks interchangeable);
    ``cost_powers[name]`` the matching cost's power (default ``pairing.COST_POWER``)."""
    layout = default_layout()
    pair_list = sorted({p for p in ids if p is not None})
    by_pair = {p: [i for i, q in enumerate(ids) if q == p] for p in pair_list}
    rng = np.random.default_rng(seed)
    out = {c: {m: {} for m in methods} for c in weightings}
    for n in sizes:
        subsets = []
        for _ in range(n_subsets):
            chosen = rng.choice(pair_list, size=n // 2, replace=False)
            subsets.append([i for p in chosen for i in by_pair[int(p)]])
        for cue, w in weightings.items():
            for method in methods:
                accs = []
                for idx in subsets:
                    m = match_socks(x[idx], method=method, cue_weights=w, layout=layout,
                                    cost_power=(cost_powers or {}).get(cue))
                    accs.append(pair_accuracy(m, [keys[i] for i in idx]))
                out[cue][method][str(n)] = {"mean": float(np.mean(accs)),
                                            "std": float(np.std(accs))}
    return out


#: subsets of n = 100 socks the calibration averages (the spread between subsets is several
#: points, the target windows two)
CALIBRATION_SUBSETS = 20


def calibration(x, ids, keys, *, n_subsets=CALIBRATION_SUBSETS) -> dict:
    """The world's difficulty baselines (size alone, colour alone at n = 100, optimal matching
    on the plain chi2 sum, multipacks interchangeable) against target."""
    t = table4(x, ids, keys, {c: single_cue_weights(c) for c in ("size", "color")},
               sizes=(100,), n_subsets=n_subsets, seed=1, methods=("optimal",),
               cost_powers={c: PAPER_COST_POWER for c in ("size", "color")})
    res = {cue: t[cue]["optimal"]["100"] for cue in ("size", "color")}
    ok = {cue: CALIBRATION_TARGET[cue][0] <= res[cue]["mean"] <= CALIBRATION_TARGET[cue][1]
          for cue in res}
    return {"n": 100, "subsets": n_subsets, "optimal": res, "target": CALIBRATION_TARGET,
            "within_target": ok}


def _plot_pr(curves: dict, path: Path, *, learned: dict | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4), dpi=90)
    for k, pts in curves.items():
        ax.plot([p["recall"] for p in pts], [p["precision"] for p in pts], marker=".", ms=3,
                label=f"{k} strays")
    if learned is not None:
        ax.plot([learned["recall"]], [learned["precision"]], "k*", ms=9,
                label="learned threshold")
    ax.set_xlabel("recall (true pairs found)")
    ax.set_ylabel("precision (pairs that are true)")
    ax.set_title("Fig. 10: 50 pairs + strays (synthetic)")
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def sim_renders(model: dict, layout, *, n_scenes: int, seed: int = 0,
                random_modes: bool = False, before: dict | None = None) -> dict:
    """Pairing on the simulator's camera: the default scenario's socks (pairs + stray) laid flat,
    sideways and rightside-out on the green cloth, rendered by pybullet at the camera's 2 px/mm
    (``sim.cell.looks`` textures), segmented by the daemon's ``segment_socks`` and paired with the
    learned model (stray threshold included). Scene k uses the scenario seed ``seed + k``.
    ``random_modes``: each sock lies in a random flat mode instead (paired with the true modes
    given, and, when ``before`` is given, also by that model without modes)."""
    from daemon.perception.segment.core import segment_socks
    from sim.cell.bullet import BulletScene, CameraSpec
    from sim.cell.looks import world_looks
    from sim.cell.rules import frame_to_table, make_layout
    from sim.scenario import load_scenario
    from sim.world.specs import pairing_key, sample_sock_specs

    camera = CameraSpec()
    ppm = camera.px_per_mm
    looks = world_looks(px_per_mm=ppm)
    scenes = []
    for k in range(n_scenes):
        scenario = load_scenario(seed=seed + k)
        rng = np.random.default_rng(scenario.seed)
        specs = sample_sock_specs(scenario.n_socks, rng=rng, n_strays=scenario.strays)
        view_x, view_y = scenario.view_bounds_m()
        modes = (["sideways"] * len(specs) if not random_modes else
                 [FLAT_MODES[int(q)] for q in np.random.default_rng([seed + k, 5]).integers(
                     len(FLAT_MODES), size=len(specs))])
        table = make_layout(specs, modes=modes, inside_out=[False] * len(specs),
                            looks=looks, view_x_m=view_x, view_y_m=view_y, rng=rng)
        with BulletScene(camera=camera, seed=int(rng.integers(1 << 30))) as scene:
            scene.sync(table)
            rgb = scene.render(full=True)
            outlines = [scene.table_to_pixel(frame_to_table(table.look(sock).outline_mm,
                                                            sock.xy_m, sock.yaw_rad))
                        for sock in table.socks]
        regions = segment_socks(rgb, px_per_mm=ppm)
        matched = _regions_to_socks(regions, outlines)
        sigs = np.stack([sock_signature(rgb, r.mask, px_per_mm=ppm) for r, _ in matched])
        pid = [pairing_key(table.socks[t].spec) for _, t in matched]
        sock_modes = [modes[t] for _, t in matched]
        mode_opts = dict(modes=sock_modes,
                         cross_mode_weights=model.get("cross_mode_cue_weights"))
        m = match_socks(sigs, method="optimal", cue_weights=model["cue_weights"], layout=layout,
                        stray_cost=model["stray_cost"],
                        confidence_intercept=model["confidence_intercept"], **mode_opts)
        extra = {}
        if before is not None:
            mb = match_socks(sigs, method="optimal", cue_weights=before["cue_weights"],
                             layout=layout, stray_cost=before["stray_cost"])
            extra["before_pairs_correct"] = sum(1 for p in mb.pairs if pid[p.i] is not None
                                                and pid[p.i] == pid[p.j])
            extra["before_pairs_wrong"] = len(mb.pairs) - extra["before_pairs_correct"]
        good = sum(1 for p in m.pairs if pid[p.i] is not None and pid[p.i] == pid[p.j])
        stray_idx = [i for i, q in enumerate(pid) if q is None]
        perfect = match_socks(sigs, method="optimal", cue_weights=model["cue_weights"],
                              layout=layout, **mode_opts)
        scenes.append({
            "scenario_seed": scenario.seed, "socks": len(specs), "regions": len(regions),
            "socks_matched_to_regions": len(matched),
            "true_pairs": scenario.pairs, "pairs": len(m.pairs), "pairs_correct": good,
            "pairs_wrong": len(m.pairs) - good,
            "stray_left_alone": all(i in m.strays for i in stray_idx),
            "perfect_matching_correct": sum(1 for p in perfect.pairs
                                            if pid[p.i] is not None and pid[p.i] == pid[p.j]),
            "pair_costs": [round(p.cost, 2) for p in m.pairs],
            "confidences": [round(p.confidence, 3) for p in m.pairs],
            "modes": sock_modes, **extra})
        log.info("sim scene %d: %d/%d pairs right, %d wrong", k, good, scenario.pairs,
                 len(m.pairs) - good)
    out = {"scenes": scenes,
           "pairs_correct": sum(e["pairs_correct"] for e in scenes),
           "pairs_total": sum(e["true_pairs"] for e in scenes),
           "pairs_wrong": sum(e["pairs_wrong"] for e in scenes),
           "strays_left_alone": sum(e["stray_left_alone"] for e in scenes),
           "data": f"pybullet renders at {ppm} px/mm of the default scenario (seeds {seed}.."
                   f"{seed + n_scenes - 1}), every sock flat "
                   + ("in a random flat mode (true modes given to the matching)" if random_modes
                      else "sideways") + " rightside-out on the green cloth; masks from the "
                   "daemon's segment_socks (auto background)"}
    if before is not None:
        out["before"] = {k: sum(e[f"before_{k}"] for e in scenes)
                         for k in ("pairs_correct", "pairs_wrong")}
        out["before"]["model"] = "sideways-only model, no modes"
    return out


def _regions_to_socks(regions, outlines_px) -> list[tuple]:
    """``[(region, sock index)]``: each segmented region whose centroid lies inside exactly one
    true sock outline ((N, 2) px polygons), that sock claimed by no other region."""
    claims = {}
    for r in regions:
        ys, xs = np.nonzero(r.mask)
        c = (float(xs.mean()), float(ys.mean()))
        inside = [k for k, poly in enumerate(outlines_px)
                  if cv2.pointPolygonTest(poly.astype(np.float32).reshape(-1, 1, 2), c, False) >= 0]
        if len(inside) == 1:
            claims.setdefault(inside[0], []).append(r)
    return [(rs[0], k) for k, rs in sorted(claims.items()) if len(rs) == 1]


def learn_model(x, ids, keys, *, layout, cues, precision_target: float, seed: int,
                cost_power: float | None = None) -> dict:
    """The pairing model from a training pool (pair ids ``ids``, pairing keys ``keys``):
    logistic cue weights and intercept (on :func:`learning_subset`), stray cost (on the whole
    pool, multipacks interchangeable)."""
    sub = learning_subset(ids, keys)
    fit = learn_cue_weights_logistic(x[sub], [ids[i] for i in sub], layout=layout,
                                     rng=np.random.default_rng(seed), cues=cues,
                                     cost_power=cost_power)
    stray = learn_stray_threshold(x, keys, cue_weights=fit["cue_weights"], layout=layout,
                                  precision_target=precision_target, cost_power=cost_power)
    return {"signature_version": SIGNATURE_VERSION, "cost_power": fit["cost_power"],
            "cue_weights": fit["cue_weights"],
            "confidence_intercept": fit["confidence_intercept"],
            "stray_cost": stray["stray_cost"],
            "cue_weight_fit": {k: v for k, v in fit.items()
                               if k not in ("cue_weights", "confidence_intercept")},
            "stray_threshold": stray}


def mode_pool(by_mode: dict, ids: list, *, rng, cross_pairs: bool) -> tuple[np.ndarray, list]:
    """One pool of signatures whose socks lie in different flat modes.

    ``by_mode[mode]``: (n, D) signatures of the same n socks rendered in that mode. With
    ``cross_pairs`` the two socks of each pair take two different modes (strays a random one);
    else every sock takes a random mode of its own. Returns ``(signatures, modes)``.
    """
    modes = [m for m in FLAT_MODES if m in by_mode]
    n = len(ids)
    pick = [modes[int(k)] for k in rng.integers(len(modes), size=n)]
    if cross_pairs:
        first = {}
        for i, p in enumerate(ids):
            if p is None:
                continue
            if p in first:
                a, b = rng.choice(len(modes), size=2, replace=False)
                pick[first[p]], pick[i] = modes[int(a)], modes[int(b)]
            else:
                first[p] = i
    x = np.stack([by_mode[m][i] for i, m in enumerate(pick)])
    return x, pick


def _mode_weights(train_by_mode: dict, ids: list, keys: list, *, layout, rng) -> dict:
    """The mode-aware cue weights (``learn_mode_cue_weights``) from a pool rendered in every
    flat mode: mate / non-mate pairs of the pool all sideways and of the pool with each pair's
    socks in two different modes, on :func:`learning_subset`."""
    sub = learning_subset(ids, keys)
    sub_ids = [ids[i] for i in sub]
    sub_by_mode = {m: x[sub] for m, x in train_by_mode.items()}
    x_cross, m_cross = mode_pool(sub_by_mode, sub_ids, rng=rng, cross_pairs=True)
    return learn_mode_cue_weights([(sub_by_mode["sideways"], sub_ids, ["sideways"] * len(sub)),
                                   (x_cross, sub_ids, m_cross)], layout=layout, rng=rng)


#: folds of the training pool (by product) the stray threshold is learned on, each scored with
#: the weights the other folds learned
STRAY_FOLDS = 2


def held_out_stray_threshold(train_by_mode: dict, ids: list, keys: list, *, layout,
                             precision_target: float, seed: int, folds: int = STRAY_FOLDS) -> dict:
    """The stray cost learned where the costs are like a new pool's: the training pool split by
    product into ``folds`` (two: :func:`split_by_product`); on each fold, with the weights the
    other fold learned, the threshold of :func:`learn_stray_threshold` (every sock in a random
    flat mode of its own, modes known, multipacks interchangeable); the mean of the folds'.
    On the pool its weights were fitted on, mates cost less than on any other, and a threshold
    learned there is too strict for new socks."""
    if folds != 2:
        raise ValueError(f"folds must be 2 (split_by_product halves), got {folds}")
    halves = split_by_product(ids, keys, rng=np.random.default_rng([seed, 29]))
    per_fold = []
    for k, (learn, score) in enumerate((halves, halves[::-1])):
        rng = np.random.default_rng([seed, 31, k])
        fit = _mode_weights({m: x[learn] for m, x in train_by_mode.items()}, [ids[i] for i in learn],
                            [keys[i] for i in learn], layout=layout, rng=rng)
        x_mix, m_mix = mode_pool({m: x[score] for m, x in train_by_mode.items()}, [ids[i] for i in score],
                                 rng=rng, cross_pairs=False)
        per_fold.append(learn_stray_threshold(x_mix, [keys[i] for i in score], cue_weights=fit["cue_weights"],
                                              layout=layout, precision_target=precision_target,
                                              modes=m_mix, cross_mode_weights=fit["cross_mode_cue_weights"]))
    return {"stray_cost": float(np.mean([f["stray_cost"] for f in per_fold])),
            "train_precision": float(np.mean([f["train_precision"] for f in per_fold])),
            "train_recall": float(np.mean([f["train_recall"] for f in per_fold])),
            "precision_target": precision_target, "folds": per_fold,
            "rule": "the training pool split by product into two halves; on each, the stray cost "
                    "of learn_stray_threshold with the weights the other half learned; the mean"}


def learn_mode_model(train_by_mode: dict, ids: list, keys: list, *, layout,
                     precision_target: float, seed: int) -> dict:
    """The mode-aware pairing model from the training pool rendered in every flat mode.

    Weights: :func:`_mode_weights` on the whole pool. Stray threshold:
    :func:`held_out_stray_threshold` (each half of the pool scored with the other half's
    weights)."""
    rng = np.random.default_rng(seed)
    fit = _mode_weights(train_by_mode, ids, keys, layout=layout, rng=rng)
    stray = held_out_stray_threshold(train_by_mode, ids, keys, layout=layout,
                                     precision_target=precision_target, seed=seed)
    return {"signature_version": SIGNATURE_VERSION, "cost_power": fit["cost_power"],
            "cue_weights": fit["cue_weights"],
            "cross_mode_cue_weights": fit["cross_mode_cue_weights"],
            "confidence_intercept": fit["confidence_intercept"],
            "stray_cost": stray["stray_cost"],
            "cue_weight_fit": {k: v for k, v in fit.items()
                               if k not in ("cue_weights", "cross_mode_cue_weights",
                                            "confidence_intercept", "cost_power")},
            "stray_threshold": dict(stray, pool="training pool halves, every sock in a random flat "
                                                "mode of its own, modes known")}


def _matching_scores(x, keys, *, model, modes, use_modes: bool) -> dict:
    """Perfect matching accuracy and, at the model's stray threshold, recall and precision."""
    layout = default_layout()
    opts = dict(cue_weights=model["cue_weights"], layout=layout)
    if use_modes:
        opts.update(modes=modes, cross_mode_weights=model["cross_mode_cue_weights"])
    perfect = match_socks(x, method="optimal", **opts)
    strays = match_socks(x, method="optimal", stray_cost=model["stray_cost"], **opts)
    prec, rec = precision_recall(strays, keys)
    return {"perfect_matching_accuracy": pair_accuracy(perfect, keys),
            "recall_at_stray_threshold": rec, "precision_at_stray_threshold": prec,
            "pairs_accepted": len(strays.pairs),
            "wrong_pairs_accepted": sum(1 for p in strays.pairs
                                        if keys[p.i] is None or keys[p.i] != keys[p.j])}


def _cue_terms(test_by_mode: dict, ids: list, x_cross: np.ndarray, weights: dict) -> dict:
    """Median weighted per-cue chi2 term ``w_c d_c`` (the sideways-only model's weights) of:
    mates both sideways, mates in two different modes (``x_cross``), and each sock sideways
    against itself heel up: which cues a change of flat mode disturbs."""
    layout = default_layout()
    side = test_by_mode["sideways"]
    mates = np.array([(i, j) for i in range(len(ids)) for j in range(i + 1, len(ids))
                      if ids[i] is not None and ids[i] == ids[j]])
    w = np.array([weights[c] for c in layout.slices])
    both = np.vstack([side, test_by_mode["heel_up"]])
    n = len(side)
    groups = {"mates_both_sideways": cue_distances(side, mates[:, 0], mates[:, 1], layout=layout),
              "mates_in_two_modes": cue_distances(x_cross, mates[:, 0], mates[:, 1],
                                                  layout=layout),
              "same_sock_sideways_vs_heel_up": cue_distances(both, np.arange(n), np.arange(n) + n,
                                                             layout=layout)}
    return {g: {c: round(float(np.median(d[:, k] * w[k])), 3)
                for k, c in enumerate(layout.slices)} for g, d in groups.items()}


def cross_mode(test_by_mode: dict, ids: list, keys: list, *, before: dict, after: dict,
               strays_by_mode: dict | None = None, seed: int = 2,
               mode_error_rate: float = 0.105) -> dict:
    """The test pool with each pair's two socks in two different flat modes (world renders of
    the same socks in sideways / heel_up / heel_down): pairing before (the sideways-trained
    model, no modes, as the loop pairs today) and after (the mode-aware model with the modes),
    also with modes unknown and with a share ``mode_error_rate`` of the modes wrong (the
    closed loop's mode error: 137 of 1302 sock looks in bench/out/loop.json).
    ``strays_by_mode``: stray socks rendered in each mode, added to the pool (each in a random
    mode; the sideways pool gets them sideways), so the precision at the threshold means
    something."""
    rng = np.random.default_rng(seed)
    x, modes = mode_pool(test_by_mode, ids, rng=rng, cross_pairs=True)
    same_x = test_by_mode["sideways"]
    x_pairs = x
    pair_ids = list(ids)
    ids = list(keys)      # scored by pairing keys from here on (multipacks interchangeable)
    if strays_by_mode is not None:
        n_st = len(strays_by_mode["sideways"])
        xs, ms = mode_pool(strays_by_mode, [None] * n_st, rng=rng, cross_pairs=False)
        x = np.vstack([x, xs])
        modes = modes + ms
        same_x = np.vstack([same_x, strays_by_mode["sideways"]])
        ids = list(ids) + [None] * n_st
    noisy = list(modes)
    for i in np.flatnonzero(rng.random(len(ids)) < mode_error_rate):
        noisy[i] = str(rng.choice([m for m in FLAT_MODES if m != modes[i]]))
    same_m = ["sideways"] * len(ids)
    out = {
        "n_pairs": len({p for p in ids if p is not None}),
        "before": {"cross_mode": _matching_scores(x, ids, model=before, modes=None,
                                                  use_modes=False),
                   "same_mode_sideways": _matching_scores(same_x, ids, model=before,
                                                          modes=None, use_modes=False)},
        "after": {"cross_mode": _matching_scores(x, ids, model=after, modes=modes,
                                                 use_modes=True),
                  "cross_mode_modes_unknown": _matching_scores(x, ids, model=after, modes=None,
                                                               use_modes=True),
                  f"cross_mode_{mode_error_rate:.1%}_modes_wrong": _matching_scores(
                      x, ids, model=after, modes=noisy, use_modes=True),
                  "same_mode_sideways": _matching_scores(same_x, ids, model=after,
                                                         modes=same_m, use_modes=True),
                  "same_mode_sideways_modes_unknown": _matching_scores(
                      same_x, ids, model=after, modes=None, use_modes=True)},
        "stray_cost": {"before": before["stray_cost"], "after": after["stray_cost"]},
        "cue_terms_median": _cue_terms(test_by_mode, pair_ids, x_pairs, before["cue_weights"]),
        "n_strays": sum(1 for p in ids if p is None),
        "data": "synthetic test pool (seed 2000), each sock rendered by the world in all three "
                "flat modes; each pair's socks in two different random modes "
                f"(seed {seed}); plus the stray pool (seed 3000) rendered in the three modes, "
                "each stray in a random one (sideways in same_mode_sideways)",
    }
    return out


#: training precision target of the stray threshold: the operating point the figures are read
#: at (recall at 98% precision), so the threshold is learned for it, not for a stricter one
STRAY_PRECISION_TARGET = 0.98

#: what the tuning pool chooses among: the matching cost's power and the hue smoothing kernel
COST_POWER_CANDIDATES = (0.5, 0.75, 1.0)
HUE_KERNEL_CANDIDATES = {"none": (0.0, 1.0, 0.0), "quarter_half_quarter": (0.25, 0.5, 0.25),
                         "thirds": (1 / 3, 1 / 3, 1 / 3)}
#: random product splits of the tuning pool each candidate is scored on
TUNING_SPLITS = 3


def _raw_hue(item) -> np.ndarray:
    """The unsmoothed (20,) hue histogram of a cached pool scene, as the signature takes it."""
    from daemon.perception.texture.color import hue_histogram

    rgb, mask = decode_scene(*item)
    rgb_c, mask_c, _ = canonical_sock(rgb, mask, px_per_mm=PX_PER_MM)
    return hue_histogram(rgb_c, mask=mask_c)


def _held_out_scores(x, ids, keys, *, cost_power: float, layout, seed: int) -> dict:
    """Learn on one half of a pool (split by product), score the other, both ways, over
    :data:`TUNING_SPLITS` random splits: perfect-matching accuracy with all cues, and recall and
    precision with strays at the threshold learned on the learning half."""
    acc, rec, prec = [], [], []
    for k in range(TUNING_SPLITS):
        a, b = split_by_product(ids, keys, rng=np.random.default_rng([seed, k]))
        for tr, te in ((a, b), (b, a)):
            model = learn_model(x[tr], [ids[i] for i in tr], [keys[i] for i in tr],
                                layout=layout, cues=None, cost_power=cost_power,
                                precision_target=STRAY_PRECISION_TARGET, seed=seed)
            kte = [keys[i] for i in te]
            opts = dict(method="optimal", cue_weights=model["cue_weights"], layout=layout,
                        cost_power=cost_power)
            acc.append(pair_accuracy(match_socks(x[te], **opts), kte))
            p, r = precision_recall(match_socks(x[te], stray_cost=model["stray_cost"], **opts),
                                    kte)
            rec.append(r)
            prec.append(p)
    return {"perfect_matching_accuracy": float(np.mean(acc)),
            "recall_at_learned_threshold": float(np.mean(rec)),
            "precision_at_learned_threshold": float(np.mean(prec))}


def _pick(scores: dict, shipped):
    """The candidate with the best (accuracy, recall) on the tuning pool; the shipped one wins
    ties."""
    def rank(name):
        s = scores[name]
        return (round(s["perfect_matching_accuracy"], 6), round(s["recall_at_learned_threshold"],
                                                                6), name == shipped)
    return max(scores, key=rank)


def tuning(x, ids, keys, raw_hue, *, layout, seed: int = 0) -> dict:
    """Choose the matching cost's power and the hue smoothing on the TUNING pool alone (the
    training pool, split by product into learning and held-out halves); the test pools never
    enter. Reports the choice and whether the shipped constants (``pairing.COST_POWER``,
    ``pairing.HUE_KERNEL``) agree: the figures on the test pools use the shipped constants,
    since they are what the daemon runs. ``raw_hue``: (n, 20) unsmoothed hue histograms of the
    pool's socks (:func:`_raw_hue`), smoothed by each candidate kernel in turn."""
    powers = {str(p): _held_out_scores(x, ids, keys, cost_power=p, layout=layout, seed=seed)
              for p in COST_POWER_CANDIDATES}
    chosen_power = _pick(powers, str(COST_POWER))
    raw = np.asarray(raw_hue, dtype=np.float64)
    colour = layout.slices["color"]
    kernels = {}
    for name, kernel in HUE_KERNEL_CANDIDATES.items():
        xk = x.copy()
        xk[:, colour] = np.stack([soft_hue(h, kernel=kernel) for h in raw])
        kernels[name] = _held_out_scores(xk, ids, keys, cost_power=COST_POWER, layout=layout,
                                         seed=seed)
        sub = table4(xk, ids, keys, {"color": single_cue_weights("color")},
                     sizes=(min(100, 2 * len({p for p in ids if p is not None})),),
                     n_subsets=5, seed=seed, methods=("optimal",),
                     cost_powers={"color": PAPER_COST_POWER})
        kernels[name]["colour_alone"] = next(iter(sub["color"]["optimal"].values()))["mean"]
    shipped_kernel = next(k for k, v in HUE_KERNEL_CANDIDATES.items()
                          if np.allclose(v, HUE_KERNEL))
    chosen_kernel = _pick(kernels, shipped_kernel)
    return {"pool": "the training pool (seed 1000) only, split by product into halves "
                    f"({TUNING_SPLITS} random splits, each half learning and scoring in turn)",
            "criterion": "held-out perfect-matching accuracy (all cues), then recall at the "
                         "stray threshold learned on the learning half; the shipped value wins "
                         "ties",
            "cost_power": {"candidates": powers, "chosen": float(chosen_power),
                           "shipped": COST_POWER,
                           "shipped_agrees": float(chosen_power) == COST_POWER},
            "hue_kernel": {"candidates": {k: dict(v, kernel=list(HUE_KERNEL_CANDIDATES[k]))
                                          for k, v in kernels.items()},
                           "chosen": chosen_kernel, "shipped": shipped_kernel,
                           "shipped_agrees": chosen_kernel == shipped_kernel}}


#: pool seeds. The training pool is the TUNING pool: it learns the model and makes every choice
#: (``tuning``); the test and stray pools are only reported. The calibration pool tunes the
#: world's knobs (``calibrate``); the test pool is their check.
TRAIN_SEED, TEST_SEED, STRAYS_SEED, CALIBRATION_SEED = 1000, 2000, 3000, 4000
CALIBRATION_PAIRS = 100
CALIBRATION_FILE = "calibration_pairing.json"
#: the knobs the pairing calibration is about (recorded with every probe)
CALIBRATION_KNOBS = ("mate_length_sd_mm", "mate_colour_sd", "mate_pattern_shift_mm",
                     "plain_share", "plain_hard_share", "plain_colour_sd",
                     "contrast_parts_share", "palette_jitter", "worn_share", "fade_max", "pilling_max",
                     "thinning_max", "mate_wear_sd", "mate_stretch_sd", "mirrored_print_share",
                     "multipack_share", "multipack_pairs", "lookalike_share",
                     "lookalike_size_share", "lookalike_size_step", "white_balance_sd")


def pool_composition(ids, keys) -> dict:
    """How many pairs, strays, products and multipack pairs a pool holds."""
    products: dict = {}
    for p, k in zip(ids, keys):
        if p is not None:
            products.setdefault(k, set()).add(p)
    return {"pairs": sum(len(v) for v in products.values()),
            "strays": sum(1 for p in ids if p is None), "products": len(products),
            "pairs_in_multipacks": sum(len(v) for v in products.values() if len(v) > 1),
            "right_pairs_possible": right_pairs_possible(keys)}


def calibrate(knobs: dict | None = None, *, workers: int = 2) -> dict:
    """One probe of the world's pairing difficulty on the calibration (tuning) pool, seed
    :data:`CALIBRATION_SEED`: size alone and colour alone at n = 100 with the default world's
    knobs changed by ``knobs``."""
    import dataclasses

    from sim.world import DEFAULT_DIFFICULTY, GENERATOR_VERSION

    difficulty = dataclasses.replace(DEFAULT_DIFFICULTY, **(knobs or {}))
    x, ids, keys = synthetic_pool("calibration", n_pairs=CALIBRATION_PAIRS, n_strays=0,
                                  seed=CALIBRATION_SEED, difficulty=difficulty, workers=workers)
    res = calibration(x, ids, keys)
    res.update(pool=f"calibration pool, seed {CALIBRATION_SEED} ({CALIBRATION_PAIRS} pairs)",
               composition=pool_composition(ids, keys), generator_version=GENERATOR_VERSION,
               knobs_changed=knobs or {},
               knobs={k: _jsonable(getattr(difficulty, k)) for k in CALIBRATION_KNOBS})
    return res


def _jsonable(v):
    return list(v) if isinstance(v, tuple) else v


def _record_probe(out_dir: Path, probe: dict) -> None:
    path = Path(out_dir) / CALIBRATION_FILE
    data = json.loads(path.read_text()) if path.exists() else {}
    data.setdefault("probes", []).append(probe)
    path.write_text(json.dumps(data, indent=1))


def main(out_dir: Path, *, quick: bool, save_model: bool = True) -> dict:
    """The pairing benchmark; ``save_model`` (full runs only) writes the learned model to
    ``daemon/models/pairing.json``, as ``sockd bench`` does."""
    from sim.world import DEFAULT_DIFFICULTY, GENERATOR_VERSION

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    layout = default_layout()
    workers = 2
    n_train_pairs, n_train_strays = (15, 6) if quick else (100, 40)
    n_test_pairs = 30 if quick else 100
    n_strays = 20 if quick else 50
    t_start = time.perf_counter()
    stage = _Stages()
    pool_args = {"train": dict(n_pairs=n_train_pairs, n_strays=n_train_strays, seed=TRAIN_SEED),
                 "test": dict(n_pairs=n_test_pairs, n_strays=0, seed=TEST_SEED),
                 "strays": dict(n_pairs=0, n_strays=n_strays, seed=STRAYS_SEED)}
    by_mode = {name: {} for name in pool_args}
    labels = {}  # pool name -> (pair ids, pairing keys): the same socks in every mode
    for name, args in pool_args.items():
        for mode in FLAT_MODES:
            x, ids, keys = synthetic_pool(name, workers=workers, mode=mode, **args)
            by_mode[name][mode] = x
            labels[name] = (ids, keys)
    xtr, (idtr, ktr) = by_mode["train"]["sideways"], labels["train"]
    xte, (idte, kte) = by_mode["test"]["sideways"], labels["test"]
    xst = by_mode["strays"]["sideways"]
    stage("pools")

    train_items = synthetic_images("train", n_pairs=n_train_pairs, n_strays=n_train_strays,
                                   seed=TRAIN_SEED, workers=workers)[0]
    tuned = tuning(xtr, idtr, ktr, np.stack(_map(_raw_hue, train_items, workers=workers)),
                   layout=layout)
    for what in ("cost_power", "hue_kernel"):
        if not tuned[what]["shipped_agrees"]:
            log.warning("the tuning pool prefers %s %s over the shipped %s: change the constant in "
                        "daemon/perception/pairing.py", what, tuned[what]["chosen"],
                        tuned[what]["shipped"])
    stage("tuning")

    model = learn_mode_model(by_mode["train"], idtr, ktr, layout=layout,
                             precision_target=STRAY_PRECISION_TARGET, seed=0)
    model["learned_from"] = (f"synthetic train pool ({GENERATOR_VERSION}): {n_train_pairs} pairs + "
                             f"{n_train_strays} strays, seed {TRAIN_SEED} (disjoint from the test "
                             "pools), rendered in each flat mode (sideways, heel_up, heel_down)")
    # the sideways-only model (how the shipped model was learned before the modes): the
    # cross-mode experiment's "before"
    sideways_model = learn_model(xtr, idtr, ktr, layout=layout, cues=None,
                                 precision_target=STRAY_PRECISION_TARGET, seed=0)
    paper_model = learn_model(xtr, idtr, ktr, layout=layout, cues=PAPER_CUES,
                              precision_target=STRAY_PRECISION_TARGET, seed=0)
    if not quick and save_model:
        save_pairing_model(MODEL_PATH, model)
    stage("learning")

    sizes = tuple(s for s in SIZES if s <= 2 * n_test_pairs)
    weightings = {c: single_cue_weights(c) for c in CUES}
    weightings["paper_all"] = paper_model["cue_weights"]
    weightings["all"] = model["cue_weights"]
    weightings["all_cross_mode_weights"] = model["cross_mode_cue_weights"]
    t4 = table4(xte, idte, kte, weightings, sizes=sizes, n_subsets=N_SUBSETS,
                cost_powers={c: PAPER_COST_POWER for c in CUES})
    t4_cost_power = {name: PAPER_COST_POWER if name in CUES else COST_POWER
                     for name in weightings}
    stage("table4")
    if quick:
        calib = {"skipped": "quick"}
    else:
        calib = {"tuning": calibrate(workers=workers),
                 "check": dict(calibration(xte, idte, kte),
                               pool=f"test pool, seed {TEST_SEED} ({n_test_pairs} pairs)",
                               composition=pool_composition(idte, kte))}
    stage("calibration")

    # Fig. 10: 50 test pairs + k strays, threshold swept; the result is read at the LEARNED
    # threshold (the curve's best point is the test pool's own choice: shown, not reported)
    pairs50 = set(sorted({p for p in idte if p is not None})[:50])
    base_idx = [i for i, p in enumerate(idte) if p in pairs50]
    curves = {}
    for k in range(0, n_strays + 1, 10):
        x = np.vstack([xte[base_idx], xst[:k]])
        keys = [kte[i] for i in base_idx] + [None] * k
        xw = weighted_signatures(x, layout=layout, cue_weights=model["cue_weights"])
        mm = match_socks(xw, method="optimal")
        costs = np.array(sorted(p.cost for p in mm.pairs))
        if k != n_strays:
            # the curves of fewer strays only for the figure: at most 40 thresholds each
            costs = costs[np.unique(np.linspace(0, len(costs) - 1, 40).round().astype(int))]
        thresholds = np.unique(np.concatenate([costs * (1 + 1e-9), [model["stray_cost"]]]))
        curves[str(k)] = _pr_points(xw, keys, thresholds)
    full = curves[str(n_strays)]
    learned_pt = [p for p in full if p["stray_cost"] == model["stray_cost"]][0]
    x_all = np.vstack([xte[base_idx], xst])
    keys_all = [kte[i] for i in base_idx] + [None] * n_strays
    strays_out = {"n_pairs": len(pairs50), "n_strays": n_strays,
                  "at_learned_threshold": learned_pt,
                  "threshold": f"learned on the training pool (seed {TRAIN_SEED}) for a training "
                               f"precision of {STRAY_PRECISION_TARGET}; never moved on the test "
                               "curve",
                  "best_threshold_on_the_test_curve": {
                      "recall_at_precision_0.98": _recall_at_precision(full, 0.98),
                      "recall_at_precision_0.99": _recall_at_precision(full, 0.99),
                      "note": "the threshold read off the test curve itself: headroom, not a "
                              "result"},
                  "confidence_reliability": confidence_reliability(x_all, keys_all, model,
                                                                   layout=layout),
                  "points": full, "curves": curves}
    _plot_pr(curves, out_dir / "pairing_strays_pr.png", learned=learned_pt)
    stage("strays")

    xmode = cross_mode(by_mode["test"], idte, kte, before=sideways_model, after=model,
                       strays_by_mode=by_mode["strays"])
    stage("cross_mode")
    noise = ImageNoise.preset("photo")
    x_spoiled, _, _ = synthetic_pool("test", workers=workers, noise=noise,
                                     **{k: v for k, v in pool_args["test"].items()
                                        if k in ("n_pairs", "n_strays", "seed")})
    spoiled = {"noise": asdict(noise),
               "same_mode_sideways": _matching_scores(x_spoiled, kte, model=model,
                                                      modes=["sideways"] * len(kte),
                                                      use_modes=True),
               "modes_unknown": _matching_scores(x_spoiled, kte, model=model, modes=None,
                                                 use_modes=True)}
    stage("spoiled")
    piles = real_piles(model, layout)
    white = real_white_piles(model, layout)
    singles = real_singles(model, layout)
    stage("real")
    sim = sim_renders(model, layout, n_scenes=1 if quick else 3)
    sim_modes = sim_renders(model, layout, n_scenes=1 if quick else 3, seed=10,
                            random_modes=True, before=sideways_model)
    stage("sim")
    tim = timing((100, 1000) if quick else (100, 200, 1000, 10000), model["cue_weights"],
                 networkx_max=200, confidence_intercept=model["confidence_intercept"])
    stage("timing")

    result = {
        "data": {
            "synthetic": f"sock world {GENERATOR_VERSION}, {PX_PER_MM} px/mm, flat sideways "
                         "rightside-out, random rotation and mirror, on green cloth with the "
                         "world's camera effects (compose_scene), ground-truth masks; pools: "
                         f"train seed {TRAIN_SEED} ({n_train_pairs} pairs + {n_train_strays} "
                         f"strays), test seed {TEST_SEED} ({n_test_pairs} pairs), strays seed "
                         f"{STRAYS_SEED} ({n_strays}); train and test also rendered heel_up and "
                         "heel_down (same socks, rotations, mirrors) for the mode-aware model "
                         "and cross_mode",
            "generator_version": GENERATOR_VERSION,
            "pools": {name: pool_composition(ids, keys) for name, (ids, keys) in labels.items()},
            "scoring": "a pair is right when its two socks share a pairing key (sim.world."
                       "pairing_key): mates, or any two socks of one multipack; accuracy = "
                       "right pairs made / right pairs possible (k // 2 per key of k socks)",
            "real": f"{REAL_PHOTOS_DIR} piles-* (4 photos) and socks-colorful-* (6 photos)",
            "sim": sim["data"],
            "timing": "random histogram signatures (Dirichlet designs + mate noise), same layout",
            "quick": quick,
        },
        "splits": {
            "tuning": f"train pool, seed {TRAIN_SEED}: learns the cue weights, the confidence and "
                      "the stray threshold, and chooses the cost power and the hue smoothing "
                      "(`tuning`); weights learn from each product's first pair and the strays",
            "report": f"test pool seed {TEST_SEED} (Table IV, cross-mode, calibration check) and "
                      f"stray pool seed {STRAYS_SEED}: no choice looked at them",
            "by_pair": "every pool is its own draw of socks, so mates and multipack siblings "
                       "never straddle two pools; the tuning halves split by product",
            "calibration": f"world knobs tuned on the calibration pool seed {CALIBRATION_SEED}, "
                           f"checked on the test pool seed {TEST_SEED}",
        },
        "paper": PAPER,
        "tuning": tuned,
        "model": model,
        "paper_cues_model": paper_model,
        "table4": t4,
        "table4_cost_power": t4_cost_power,
        "calibration": calib,
        "strays": strays_out,
        "cross_mode": xmode,
        "spoiled_test_pool": spoiled,
        "sideways_only_model": sideways_model,
        "sim_renders": sim,
        "sim_renders_random_modes": sim_modes,
        "real_piles": piles,
        "real_white_piles_seeded_masks": white,
        "real_singles": singles,
        "timing_s": {n: r["optimal_s"] for n, r in tim.items()},
        "timing": tim,
        "wall_s": round(time.perf_counter() - t_start, 1),
        "cpu_s_this_process": round(time.process_time(), 1),
        "load_average_at_end": [round(v, 2) for v in os.getloadavg()],
        "stage_s": stage.times,
    }
    (out_dir / "pairing.json").write_text(json.dumps(result, indent=1, default=_json_default))
    if not quick:
        path = out_dir / CALIBRATION_FILE
        old = json.loads(path.read_text()) if path.exists() else {}
        probes = [p for p in old.get("probes", [])
                  if p.get("generator_version") == GENERATOR_VERSION]
        cal = dict(calib, probes=probes, data=result["data"]["synthetic"],
                   knobs={k: _jsonable(getattr(DEFAULT_DIFFICULTY, k)) for k in CALIBRATION_KNOBS},
                   rule="knobs chosen on the calibration pool (`tuning`, probes below, "
                        "`python -m bench.pairing --calibrate KNOBS`); `check` is the test pool")
        path.write_text(json.dumps(cal, indent=1, default=_json_default))
    return result


class _Stages:
    """Wall time of each benchmark stage (logged, and kept for the JSON)."""

    def __init__(self):
        self.t = time.perf_counter()
        self.times = {}

    def __call__(self, name):
        now = time.perf_counter()
        self.times[name] = round(now - self.t, 1)
        log.info("stage %s: %.1f s", name, now - self.t)
        self.t = now


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o)}")


if __name__ == "__main__":  # pragma: no cover - manual runs
    import argparse

    logging.basicConfig(level=logging.INFO)
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-save-model", action="store_true",
                    help="do not write daemon/models/pairing.json")
    ap.add_argument("--calibrate", metavar="KNOBS",
                    help="JSON of world knobs to change: one probe on the calibration pool, "
                         f"appended to bench/out/{CALIBRATION_FILE}")
    a = ap.parse_args()
    if a.calibrate is not None:
        knobs = {k: tuple(v) if isinstance(v, list) else v
                 for k, v in json.loads(a.calibrate).items()}
        probe = calibrate(knobs)
        _record_probe(REPO / "bench" / "out", probe)
        print(json.dumps({k: probe[k] for k in ("optimal", "within_target", "knobs_changed")}))
    else:
        main(REPO / "bench" / "out", quick=a.quick, save_model=not a.no_save_model)
