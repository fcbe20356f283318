"""Segmentation benchmark: accuracy on the synthetic world, the real pile photographs, and speed.

Data
----
- synthetic paper set (``daemon.training.datasets.paper_dataset()``, subset ``paper``): one sock per
  1280x960 image at 3 px/mm on the green cloth. Per image: the number of regions found (1
  expected), the IoU of the best region with the true mask, and the boundary error (mean and
  95th percentile distance, in mm, from the found contour to the true one).
- synthetic piles (subset ``piles``): 10 socks per image at 1 px/mm on the green cloth, a grey
  sheet and a light floor, socks placed without overlap. Regions are matched to true socks one
  to one (Hungarian on IoU); count, mean matched IoU, socks found (IoU > 0.5).
- real piles: ``../shared/real-socks/dev/piles-*.jpg`` (10 socks each, a grey bed sheet), scaled
  to 1600 px on the long side, segmented with ``SegmentOptions.preset("photo")``; the scale is estimated from the
  socks' own widths (:func:`daemon.perception.segment.core.estimate_px_per_mm`, also from other
  rough guesses). Count of regions, a one-region-per-sock check (for scoring only: the socks lie
  in one column), the count across scales and with the daemon's default options, and an overlay
  PNG per photo (``bench/out/segmentation_<photo>.png``) to judge the masks by eye.
- real piles at known scales: the labelled pile photographs at 2.5-4 px/mm (as CameraInfo would
  give it) with the daemon's default preset and with ``sheet``
  (:func:`real_piles_at_known_scales`).
- timing: ``segment_socks`` on 1280x960 frames from the sock world (``bench.daemon_bench``'s
  ``synthetic_frame``: one sock and ten socks at 1 px/mm on the green cloth) and on one paper
  image (3 px/mm): wall p50 / p95 and process CPU time per call.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from bench.common import REAL_PHOTOS_DIR, load_real_photo

log = logging.getLogger("sockd.bench.segmentation")

#: socks per real pile photograph (README of the photographs)
REAL_PILE_SOCKS = 10
#: scales at which the real piles are also segmented, to show the count's dependence on the scale
SCALE_SWEEP_PX_PER_MM = (0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5)


def _stats(values) -> dict:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"n": 0}
    return {"n": int(v.size), "mean": round(float(v.mean()), 4), "p5": round(float(np.percentile(v, 5)), 4),
            "p50": round(float(np.median(v)), 4), "p95": round(float(np.percentile(v, 95)), 4),
            "min": round(float(v.min()), 4), "max": round(float(v.max()), 4)}


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 0.0


def boundary_error_px(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Distance (px) from each boundary pixel of ``found`` to the boundary of ``truth``."""
    def edge(m):
        m = m.view(np.uint8)
        return (m - cv2.erode(m, np.ones((3, 3), np.uint8))).astype(bool)

    truth_edge = edge(truth)
    if not truth_edge.any():
        return np.array([np.inf])
    dist = cv2.distanceTransform((~truth_edge).view(np.uint8), cv2.DIST_L2, 5)
    return dist[edge(found)]


def match_regions(regions, instances: np.ndarray, n_true: int) -> tuple[list[float], int]:
    """One-to-one match of regions to true socks by IoU; (IoU per true sock, regions unmatched)."""
    ious = np.zeros((n_true, len(regions)))
    for k in range(1, n_true + 1):
        truth = instances == k
        x0, y0, x1, y1 = cv2.boundingRect(truth.view(np.uint8))
        for j, r in enumerate(regions):
            rx0, ry0, rx1, ry1 = r.bbox_px
            if rx0 < x0 + x1 and x0 < rx1 and ry0 < y0 + y1 and y0 < ry1:
                ious[k - 1, j] = _iou(r.mask, truth)
    rows, cols = linear_sum_assignment(-ious) if len(regions) else ([], [])
    per_sock = [0.0] * n_true
    for i, j in zip(rows, cols):
        per_sock[i] = float(ious[i, j])
    return per_sock, len(regions) - len(rows)


def synthetic_paper(segment, root: Path, *, limit: int | None) -> dict:
    from sim.world import load_dataset

    counts, ious, err_mean_mm, err_p95_mm = [], [], [], []
    for i, (rgb, gt) in enumerate(load_dataset(root, subset="paper")):
        if limit is not None and i >= limit:
            break
        ppm = float(gt["px_per_mm"])
        regions = segment(rgb, px_per_mm=ppm)
        truth = gt["instances"] == 1
        counts.append(len(regions))
        if not regions:
            ious.append(0.0)
            continue
        best = max(regions, key=lambda r: _iou(r.mask, truth))
        ious.append(_iou(best.mask, truth))
        err = boundary_error_px(best.mask, truth) / ppm
        err_mean_mm.append(float(err.mean()))
        err_p95_mm.append(float(np.percentile(err, 95)))
    counts = np.asarray(counts)
    return {"images": int(counts.size), "px_per_mm": 3.0,
            "one_region": round(float(np.mean(counts == 1)), 4),
            "count_histogram": {int(c): int(n) for c, n in zip(*np.unique(counts, return_counts=True))},
            "iou": _stats(ious), "boundary_error_mean_mm": _stats(err_mean_mm),
            "boundary_error_p95_mm": _stats(err_p95_mm)}


def synthetic_piles(segment, root: Path) -> dict:
    from sim.world import load_dataset

    by_bg: dict[str, dict] = {}
    for rgb, gt in load_dataset(root, subset="piles"):
        n_true = len(gt["socks"])
        regions = segment(rgb, px_per_mm=float(gt["px_per_mm"]))
        per_sock, extra = match_regions(regions, gt["instances"], n_true)
        entry = by_bg.setdefault(gt["background"], {"images": 0, "exact_count": 0, "counts": [],
                                                    "socks": 0, "found_iou_0.5": 0, "ious": []})
        entry["images"] += 1
        entry["exact_count"] += int(len(regions) == n_true)
        entry["counts"].append(f"{len(regions)}/{n_true}")
        entry["socks"] += n_true
        entry["found_iou_0.5"] += int(np.sum(np.asarray(per_sock) > 0.5))
        entry["ious"].extend(per_sock)
    for entry in by_bg.values():
        entry["iou"] = _stats(entry.pop("ious"))
    return by_bg


def overlay(rgb: np.ndarray, regions, *, long_side_px: int = 900) -> np.ndarray:
    """BGR picture: each region's mask tinted in its own colour, its contour and its number."""
    s = long_side_px / max(rgb.shape[:2])
    small = cv2.resize(rgb, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    out = small[:, :, ::-1].astype(np.float32)
    rng = np.random.default_rng(0)
    for k, r in enumerate(sorted(regions, key=lambda r: (r.bbox_px[1], r.bbox_px[0]))):
        colour = rng.integers(60, 255, 3).astype(np.float32)
        m = cv2.resize(r.mask.view(np.uint8), (small.shape[1], small.shape[0]),
                       interpolation=cv2.INTER_NEAREST).astype(bool)
        out[m] = 0.55 * out[m] + 0.45 * colour
        pts = np.round(r.contour_px * s).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [pts], True, colour.tolist(), 2, cv2.LINE_AA)
        cy, cx = np.mean(np.nonzero(m), axis=1) if m.any() else (0, 0)
        cv2.putText(out, str(k + 1), (int(cx) - 8, int(cy) + 8), cv2.FONT_HERSHEY_SIMPLEX, 0.8,
                    (0, 0, 255), 2, cv2.LINE_AA)
    return np.clip(out, 0, 255).astype(np.uint8)


def one_per_band(regions, px_per_mm: float) -> bool:
    """Scoring only (the method knows nothing of the arrangement): the socks of a pile photograph
    lie in one column, so with one region per sock consecutive centroids, top to bottom, are at
    least half a sock's width (45 mm) apart; a merge or split breaks that."""
    rows = sorted(float(np.mean(np.nonzero(r.mask)[0])) for r in regions)
    return len(rows) < 2 or float(np.min(np.diff(rows))) > 0.5 * 90.0 * px_per_mm


def real_piles(segment, out_dir: Path, *, write_png: bool = True) -> dict:
    from daemon.perception.segment.core import estimate_px_per_mm
    from daemon.perception.segment.options import SegmentOptions

    photo = SegmentOptions.preset("photo")

    files = sorted(REAL_PHOTOS_DIR.glob("piles-*.jpg"))
    if not files:
        return {"skipped": f"real photographs not found at {REAL_PHOTOS_DIR}"}
    result = {"options": dataclasses.asdict(photo),
              "note": "segment_socks(rgb, px_per_mm=estimate, options=SegmentOptions.preset('photo')) with the scale from "
                      "estimate_px_per_mm (socks' medial width = 90 mm); 'ten_one_per_band': 10 regions "
                      "and, for scoring only (the socks lie in one column), no two region centroids "
                      "closer than 45 mm in rows"}
    for path in files:
        rgb, _ = load_real_photo(path)
        t0, c0 = time.perf_counter(), time.process_time()
        ppm = estimate_px_per_mm(rgb, segment_options=photo)
        t1, c1 = time.perf_counter(), time.process_time()
        regions = segment(rgb, px_per_mm=ppm, options=photo)
        t2, c2 = time.perf_counter(), time.process_time()
        stem = path.stem.replace("piles-straight_line-", "pile_")
        png = out_dir / f"segmentation_{stem}.png"
        if write_png:
            # posterised to 5 bits a channel: a photograph's noise otherwise makes the PNG large
            picture = overlay(rgb, regions, long_side_px=800) & np.uint8(0xF8)
            cv2.imwrite(str(png), picture, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        result[path.name] = {
            "regions": len(regions), "expected": REAL_PILE_SOCKS,
            "ten_one_per_band": len(regions) == REAL_PILE_SOCKS and one_per_band(regions, ppm),
            "px_per_mm_estimated": round(ppm, 3),
            # the estimate from other rough guesses of the scale (no ruler in the photos)
            "px_per_mm_from_rough": {f"{r:.1f}": round(estimate_px_per_mm(rgb, segment_options=photo,
                                                                         rough_px_per_mm=r), 3)
                                     for r in (0.8, 1.3)},
            "image_wh": [rgb.shape[1], rgb.shape[0]],
            "areas_mm2": sorted((round(r.area_px / ppm ** 2) for r in regions), reverse=True),
            "touching_flagged": int(sum(r.touching_others for r in regions)),
            "estimate_wall_s": round(t1 - t0, 3), "estimate_cpu_s": round(c1 - c0, 3),
            "segment_wall_s": round(t2 - t1, 3), "segment_cpu_s": round(c2 - c1, 3),
            "overlay": png.name,
            # how much the count depends on the scale given
            "regions_at_scale": {f"{s:.1f}": len(segment(rgb, px_per_mm=s, options=photo))
                                 for s in SCALE_SWEEP_PX_PER_MM},
        }
        # the daemon's defaults (640 px working copy, global sheet model) at the same scale
        default = segment(rgb, px_per_mm=ppm)
        result[path.name]["default_options"] = {
            "regions": len(default),
            "ten_one_per_band": len(default) == REAL_PILE_SOCKS and one_per_band(default, ppm)}
    return result


def daemon_path_regions(rgb: np.ndarray, *, fallback_px_per_mm: float = 2.0):
    """The daemon's segmentation of an uncalibrated frame: the scale from the frame
    (:func:`~daemon.perception.segment.scale.estimate_scale`), then ``segment_socks`` with the
    daemon's preset (what its pipeline's scale and segment stages run). Returns (regions,
    ScaleEstimate, {"scale": CPU ms, "segment": CPU ms})."""
    from daemon.perception.segment.core import segment_socks
    from daemon.perception.segment.options import SegmentOptions
    from daemon.perception.segment.scale import estimate_scale

    c0 = time.process_time()
    scale = estimate_scale(rgb, fallback_px_per_mm=fallback_px_per_mm)
    c1 = time.process_time()
    regions = segment_socks(rgb, px_per_mm=scale.px_per_mm, options=SegmentOptions.preset("auto"))
    c2 = time.process_time()
    return regions, scale, {"scale": round((c1 - c0) * 1e3, 1), "segment": round((c2 - c1) * 1e3, 1)}


def sock_owners(regions, points_px) -> list[int]:
    """For each labelled point (x, y), the index of the region holding it, or -1."""
    return [next((i for i, r in enumerate(regions) if r.mask[int(y), int(x)]), -1) for x, y in points_px]


def real_daemon_path(out_dir: Path, *, write_png: bool = True) -> dict:
    """Every labelled photograph (``daemon/training/real_labels.json``), full frame, through
    :func:`daemon_path_regions`: regions against socks, each labelled sock's point alone in
    its own region, the border flag against ``truncated``, the scale with its uncertainty."""
    from daemon.training.real_data import SPLIT_NAME, load_labels, real_socks_dir, where_looked

    root = real_socks_dir()
    if root is None:
        return {"skipped": f"real photographs not found ({where_looked()})"}
    labels = load_labels()
    result = {"data": "real photographs, full frames as a phone sends them (no CameraInfo), "
                      "labels daemon/training/real_labels.json (points inside each sock, by eye)",
              "split": SPLIT_NAME,
              "path": "estimate_scale (sock widths, nominal 90 mm) + segment_socks(SegmentOptions.preset('auto'))",
              "one_per_sock": "as many regions as socks and each sock's labelled point in a region of its own",
              "photos": {}}
    for split in ("tune", "check"):
        result[split] = {"photos": 0, "right_count": 0, "one_per_sock": 0, "socks": 0, "socks_alone": 0}
    for name, label in sorted(labels.items()):
        if label.get("same_image_as") or label["background"] == "white_cutout" and "processed" in name:
            continue  # a copy of another photo, or the graveyard's mask
        bgr = cv2.imread(str(root / name), cv2.IMREAD_COLOR)
        if bgr is None:
            result["photos"][name] = {"skipped": "cannot read"}
            continue
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        regions, scale, cpu_ms = daemon_path_regions(rgb)
        owners = sock_owners(regions, [s["point_px"] for s in label["socks"]])
        alone = sum(1 for o in owners if o >= 0 and owners.count(o) == 1)
        n_socks = label["n_socks"]
        border_right = sum(1 for o, sock in zip(owners, label["socks"])
                           if o >= 0 and sock["truncated"] <= regions[o].at_image_border)
        entry = {"split": label["split"], "background": label["background"], "socks": n_socks,
                 "regions": len(regions), "socks_alone": alone,
                 "one_per_sock": len(regions) == n_socks and alone == n_socks,
                 "touching_flagged": int(sum(r.touching_others for r in regions)),
                 "truncated_socks_flagged_at_border": border_right,
                 "px_per_mm": round(scale.px_per_mm, 3), "px_per_mm_sd": round(scale.sd_px_per_mm, 3),
                 "scale_source": scale.source, "image_wh": [rgb.shape[1], rgb.shape[0]], "cpu_ms": cpu_ms}
        if write_png and name.startswith("dev/piles"):
            png = out_dir / f"segmentation_daemon_{Path(name).stem.replace('piles-straight_line-', 'pile_')}.png"
            picture = overlay(rgb, regions, long_side_px=800) & np.uint8(0xF8)
            cv2.imwrite(str(png), picture, [cv2.IMWRITE_PNG_COMPRESSION, 9])
            entry["overlay"] = png.name
        result["photos"][name] = entry
        agg = result[label["split"]]
        agg["photos"] += 1
        agg["right_count"] += int(len(regions) == n_socks)
        agg["one_per_sock"] += int(entry["one_per_sock"])
        agg["socks"] += n_socks
        agg["socks_alone"] += alone
    return result


#: the scales (px/mm) the labelled piles are segmented at when the scale is given (as a camera
#: with CameraInfo gives it): around their own, about 3.2 (ankle socks' toe-to-opening spans of
#: some 640 px for about 200 mm)
KNOWN_SCALES_PX_PER_MM = (2.5, 3.0, 3.5, 4.0)
#: the presets compared at a given scale: the daemon's default and the config's "sheet"
KNOWN_SCALE_PRESETS = ("auto", "sheet")


def real_piles_at_known_scales(out_dir: Path, *, write_png: bool = True) -> dict:
    """The labelled pile photographs (full frames) segmented at each of
    :data:`KNOWN_SCALES_PX_PER_MM` with each of :data:`KNOWN_SCALE_PRESETS`: regions, socks whose
    labelled point lies alone in a region, and whether that is one region per sock. The
    ``sheet`` preset's constants were chosen on the tuning half's (white) piles only."""
    from bench.real import match_regions
    from daemon.perception.segment.core import segment_socks
    from daemon.perception.segment.options import SegmentOptions
    from daemon.training.real_data import SPLIT_NAME, load_labels, real_socks_dir, where_looked

    root = real_socks_dir()
    if root is None:
        return {"skipped": f"real photographs not found ({where_looked()})"}
    labels = load_labels()
    result = {"data": "real pile photographs, full frames, labels daemon/training/real_labels.json",
              "inputs": "segment_socks at a given scale (no scale estimate): what a camera with CameraInfo gives",
              "split": SPLIT_NAME, "scales_px_per_mm": list(KNOWN_SCALES_PX_PER_MM),
              "chosen_on": "tune (the white piles) only", "photos": {}}
    totals = {split: {p: {str(s): 0 for s in KNOWN_SCALES_PX_PER_MM} for p in KNOWN_SCALE_PRESETS}
              for split in ("tune", "check")}
    for name, label in sorted(labels.items()):
        if label["n_socks"] < 2 or label.get("same_image_as"):
            continue
        bgr = cv2.imread(str(root / name), cv2.IMREAD_COLOR)
        if bgr is None:
            result["photos"][name] = {"skipped": "cannot read"}
            continue
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        points = np.array([s["point_px"] for s in label["socks"]], float)
        entry = {"split": label["split"], "socks": label["n_socks"]}
        for preset in KNOWN_SCALE_PRESETS:
            for ppm in KNOWN_SCALES_PX_PER_MM:
                regions = segment_socks(rgb, px_per_mm=ppm, options=SegmentOptions.preset(preset))
                m = match_regions([r.contour_px for r in regions], points)
                entry[f"{preset}@{ppm}"] = {"regions": len(regions), "socks_alone": m["exact"],
                                            "one_per_sock": m["verdict"] == "exact"}
                totals[label["split"]][preset][str(ppm)] += int(m["verdict"] == "exact")
                if write_png and preset == "sheet" and ppm == 3.0:
                    png = out_dir / f"segmentation_sheet_{Path(name).stem.replace('piles-straight_line-', 'pile_')}.png"
                    cv2.imwrite(str(png), overlay(rgb, regions, long_side_px=800) & np.uint8(0xF8),
                                [cv2.IMWRITE_PNG_COMPRESSION, 9])
        result["photos"][name] = entry
    result["piles_one_region_per_sock"] = totals
    return result


def time_segment(segment, rgb, *, px_per_mm: float, repeats: int) -> dict:
    regions = segment(rgb, px_per_mm=px_per_mm)  # warm-up (imports, caches)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        segment(rgb, px_per_mm=px_per_mm)
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return {"regions": len(regions), "image_wh": [rgb.shape[1], rgb.shape[0]], "px_per_mm": px_per_mm,
            "wall_ms": {k: v for k, v in _stats(wall).items() if k in ("n", "p50", "p95", "mean", "max")},
            "cpu_ms": {k: v for k, v in _stats(cpu).items() if k in ("p50", "p95", "mean")}}


def timing(segment, root: Path, *, repeats: int) -> dict:
    """Timings with OpenCV's default threads (as the daemon runs) and with one thread (on a busy
    machine OpenCV's idle workers spin and inflate the process CPU time; one thread shows the
    work itself)."""
    threads = cv2.getNumThreads()
    try:
        default = _timing(segment, root, repeats=repeats)
        cv2.setNumThreads(1)
        single = _timing(segment, root, repeats=repeats)
    finally:
        cv2.setNumThreads(threads)
    return {**default, "opencv_one_thread": single, "opencv_default_threads": threads}


def _timing(segment, root: Path, *, repeats: int) -> dict:
    from bench.daemon_bench import synthetic_frame
    from sim.world import load_dataset

    one, seed_one = synthetic_frame(1, seed=1)
    ten, seed_ten = synthetic_frame(10, seed=100)
    paper_rgb, paper_gt = next(iter(load_dataset(root, subset="paper")))
    return {"one_sock_1280x960_green_1ppm": {**time_segment(segment, one, px_per_mm=1.0, repeats=repeats),
                                             "seed": seed_one},
            "ten_socks_1280x960_green_1ppm": {**time_segment(segment, ten, px_per_mm=1.0, repeats=repeats),
                                              "seed": seed_ten},
            "paper_image_1280x960_3ppm": time_segment(segment, paper_rgb,
                                                      px_per_mm=float(paper_gt["px_per_mm"]),
                                                      repeats=repeats)}


def evaluate(segment, out_dir: Path, *, quick: bool, write_png: bool = True) -> dict:
    """Every measurement above for one segmentation function (``segment(rgb, *, px_per_mm)``)."""
    from daemon.training.datasets import paper_dataset
    from sim.world.dataset import GENERATOR_VERSION

    root = paper_dataset()
    t0 = time.perf_counter()
    load_before = [round(x, 2) for x in os.getloadavg()]
    result = {
        "data": {"synthetic": f"sock world {GENERATOR_VERSION}, data set {root.name} "
                              "(paper subset: 1 sock / image, 3 px/mm, green cloth; piles: 10 socks, "
                              "1 px/mm, green cloth / grey sheet / light floor)",
                 "real": "../shared/real-socks/dev/piles-*.jpg at 1600 px long side (preset photo)",
                 "generator_version": GENERATOR_VERSION},
        "quick": quick,
        "timing": timing(segment, root, repeats=10 if quick else 50),
        "synthetic_paper": synthetic_paper(segment, root, limit=40 if quick else None),
        "synthetic_piles": synthetic_piles(segment, root),
        "real_piles": real_piles(segment, out_dir, write_png=write_png),
        "real_daemon_path": real_daemon_path(out_dir, write_png=write_png),
        "real_piles_known_scale": real_piles_at_known_scales(out_dir, write_png=write_png),
    }
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    result["loadavg_1_5_15"] = {"before": load_before, "after": [round(x, 2) for x in os.getloadavg()]}
    return result


def main(out_dir: Path, *, quick: bool) -> dict:
    from daemon.perception.segment.core import segment_socks

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = evaluate(segment_socks, out_dir, quick=quick)
    result["machine"] = {"cpus": 2, "note": "shared 2-core machine; other work ran at the same time"}
    (out_dir / "segmentation.json").write_text(json.dumps(result, indent=2))
    return result
