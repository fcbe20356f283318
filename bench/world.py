"""The sock world's own benchmark: texture realism against real knit, inside/outside separation,
the distance between synthetic and real sock and background patches (transfer statistics, for
each look of the world), render time per image for each look, and the cost of generating the
paper-shaped data set.

Data: synthetic (our sock generator) and real (the knit close-ups in ``../shared/real-socks/knit/``
and the labelled photographs, ``daemon/training/real_labels.json``, split tune / check by scene; skipped with
a note where absent). LBP: ``skimage.feature.local_binary_pattern`` P=8, R=1, "uniform" (10 bins),
chi-squared distance ``0.5 * sum((a - b)^2 / (a + b))``.
Writes ``bench/out/world.json``, ``bench/out/world.png``, ``bench/out/world_transfer.png`` and
``bench/out/world_looks.png`` (the looks' contact sheet, copied to ``docs/img/world_looks.png``).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from pathlib import Path

import numpy as np

from daemon.training.real_data import real_socks_path

log = logging.getLogger("sockd.bench.world")

REAL_KNIT = real_socks_path("knit")
#: the real close-ups show stitches of ~1.5 mm at roughly this magnification
CLOSEUP_PX_PER_MM = 10.0


def _lbp_hist(gray: np.ndarray) -> np.ndarray:
    from skimage.feature import local_binary_pattern
    codes = local_binary_pattern(gray, 8, 1, method="uniform").astype(np.int64)
    h = np.bincount(codes.ravel(), minlength=10).astype(np.float64)
    return h / h.sum()


def _chi2(a: np.ndarray, b: np.ndarray) -> float:
    return 0.5 * float(np.sum((a - b) ** 2 / (a + b + 1e-12)))


def _body_patches(spec, *, inside: bool, px_per_mm: float, size_mm: float):
    """Colour and grey close-ups of a sock's leg and foot (flat, heel up)."""
    import cv2

    from sim.world.appearance import body_patches
    rgb = body_patches(spec, inside=inside, px_per_mm=px_per_mm, size_mm=size_mm)
    return rgb, [cv2.cvtColor(p, cv2.COLOR_RGB2GRAY) for p in rgb]


def texture_statistics(*, n_socks: int) -> tuple[dict, list]:
    """LBP chi-squared distances: synthetic outside / inside vs each other and vs real knit."""
    import cv2

    from sim.world import sample_sock_specs
    specs = sample_sock_specs(n_socks, rng=np.random.default_rng([2026, 1]))[::2]
    real_files = sorted(REAL_KNIT.glob("knit-*.png"))
    real = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in real_files]
    real_h = [_lbp_hist(g) for g in real]
    rows = {"same_side_outside": [], "same_side_inside": [], "outside_vs_inside": []}
    to_real = {"outside": [], "inside": []}
    by_scale = {}
    examples = []
    for ppm in (3.0, CLOSEUP_PX_PER_MM):
        stats = {k: [] for k in rows}
        for spec in specs:
            rgb_o, out = _body_patches(spec, inside=False, px_per_mm=ppm, size_mm=25.6 if ppm > 5 else 24.0)
            rgb_i, ins = _body_patches(spec, inside=True, px_per_mm=ppm, size_mm=25.6 if ppm > 5 else 24.0)
            ho = [_lbp_hist(g) for g in out]
            hi = [_lbp_hist(g) for g in ins]
            stats["same_side_outside"].append(_chi2(ho[0], ho[1]))
            stats["same_side_inside"].append(_chi2(hi[0], hi[1]))
            stats["outside_vs_inside"].append(_chi2(ho[0], hi[0]))
            if ppm == CLOSEUP_PX_PER_MM and real_h:
                to_real["outside"].append(float(np.mean([_chi2(ho[0], r) for r in real_h])))
                to_real["inside"].append(float(np.mean([_chi2(hi[0], r) for r in real_h])))
                if len(examples) < 5:
                    examples.append((rgb_o[0], rgb_i[0]))
        by_scale[f"{ppm:g}_px_per_mm"] = {k: {"median": float(np.median(v)), "max": float(np.max(v)),
                                               "min": float(np.min(v))} for k, v in stats.items()}
        sep = np.array(stats["outside_vs_inside"]) / np.maximum(
            np.maximum(stats["same_side_outside"], stats["same_side_inside"]), 1e-9)
        by_scale[f"{ppm:g}_px_per_mm"]["separation_ratio_min"] = float(sep.min())
        by_scale[f"{ppm:g}_px_per_mm"]["separation_ratio_median"] = float(np.median(sep))
    result = {"n_socks": len(specs), "by_scale": by_scale}
    if real_h:
        pairs = [_chi2(a, b) for i, a in enumerate(real_h) for b in real_h[i + 1:]]
        result["real_knit"] = {
            "data": "real: ../shared/real-socks/knit/*.png (5 close-ups of real sock outsides)",
            "real_vs_real_mean": float(np.mean(pairs)),
            "synthetic_outside_vs_real_mean": float(np.mean(to_real["outside"])),
            "synthetic_inside_vs_real_mean": float(np.mean(to_real["inside"])),
            "px_per_mm": CLOSEUP_PX_PER_MM}
    else:
        result["real_knit"] = {"skipped": f"real knit close-ups not found in {REAL_KNIT}"}
    return result, list(zip(real, examples)) if real else examples


def population(*, n_socks: int, seed: int = 2026) -> dict:
    """What the world's sampler makes of ``n_socks`` socks (specs only, no rendering): products,
    multipacks, look-alikes, left / right designs, wear, and how far mates lie apart next to the
    look-alikes (the hard negatives)."""
    from sim.world import pairing_key, sample_sock_specs

    specs = sample_sock_specs(n_socks, rng=np.random.default_rng([seed, 3]))
    mates = list(zip(specs[::2], specs[1::2]))
    keys = [pairing_key(s) for s in specs]
    per_key: dict = {}
    for k in keys:
        per_key[k] = per_key.get(k, 0) + 1
    firsts = [a for a, _ in mates]
    by_id = {s.design.design_id: s for s in firsts}
    alike = [(s, by_id[s.design.family_id]) for s in firsts
             if s.design.family_id is not None and s.design.family_id in by_id]

    def med(v):
        return round(float(np.median(v)), 4) if len(v) else None

    return {
        "data": f"synthetic specs (sample_sock_specs, default knobs), {n_socks} socks, seed {seed}",
        "pairs": len(mates), "products": len(per_key),
        "pairs_in_multipacks": sum(n // 2 for n in per_key.values() if n > 2),
        "lookalike_pairs": sum(1 for s in firsts if s.design.family_id is not None),
        "left_right_pairs": sum(1 for _, b in mates if b.design.mirrored),
        "worn_socks": sum(1 for s in specs if s.wear.fade > 0),
        "median_abs_difference": {
            "mates_fade": med([abs(a.wear.fade - b.wear.fade) for a, b in mates]),
            "mates_leg_mm": med([abs(a.shape.leg_length_mm - b.shape.leg_length_mm)
                                 for a, b in mates]),
            "mates_width_mm": med([abs(a.shape.width_mm - b.shape.width_mm) for a, b in mates]),
            "mates_base_rgb": med([float(np.abs(np.subtract(a.design.base_rgb,
                                                            b.design.base_rgb)).max())
                                   for a, b in mates]),
            "lookalike_vs_source_base_rgb": med([float(np.abs(np.subtract(
                a.design.base_rgb, b.design.base_rgb)).max()) for a, b in alike]),
            "lookalike_vs_source_width_mm": med([abs(a.shape.width_mm - b.shape.width_mm)
                                                 for a, b in alike])},
    }


def render_time(*, n_socks: int = 8, px_per_mm: float = 3.0, looks=None) -> dict:
    """Wall and CPU seconds to render and compose one single-sock 1280 x 960 image (this
    process, one thread), median over ``n_socks`` socks in a flat mode, with ``looks`` (None: the
    classic looks; grounds in turn)."""
    from sim.world import compose_scene, render_sock, sample_sock_specs
    from sim.world.shading import CLASSIC_LOOKS

    looks = CLASSIC_LOOKS if looks is None else looks
    specs = sample_sock_specs(n_socks, rng=np.random.default_rng([2026, 5]))
    walls, cpus = [], []
    for k, spec in enumerate(specs):
        ground = "green_cloth" if looks == CLASSIC_LOOKS else looks.backgrounds[k % len(looks.backgrounds)]
        t0, c0 = time.perf_counter(), time.process_time()
        sock = render_sock(spec, mode="heel_up", inside_out=False, px_per_mm=px_per_mm, rng=k, looks=looks)
        compose_scene([sock], rng=k, size_wh=(1280, 960), background=ground, looks=looks)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return {"images": n_socks, "px_per_mm": px_per_mm,
            "wall_s_median": round(float(np.median(walls)), 3),
            "cpu_s_median": round(float(np.median(cpus)), 3),
            "load_average_1min": round(os.getloadavg()[0], 2)}


#: transfer patches: this many mm square, compared at this scale
PATCH_MM = 20.0
PATCH_PX_PER_MM = 3.0
#: a real photograph's scale is taken from its labelled socks' length along the tube (opening,
#: heel, toe), against this nominal length; socks here run from children's to adult sizes, so the
#: scale is rough (within about 30 %), which the 20 mm patches tolerate
NOMINAL_TUBE_LENGTH_MM = 220.0
#: background patches lie at least this far from every labelled sock point or segment
BACKGROUND_CLEARANCE_MM = 60.0


def _colour_hist(rgb: np.ndarray) -> np.ndarray:
    """Joint RGB histogram, 4 x 4 x 4 bins, L1-normalised."""
    q = (rgb.reshape(-1, 3).astype(np.int64) * 4) // 256
    h = np.bincount(q[:, 0] * 16 + q[:, 1] * 4 + q[:, 2], minlength=64).astype(np.float64)
    return h / h.sum()


def _patch(rgb: np.ndarray, centre_xy, px_per_mm: float):
    """The PATCH_MM square around a point, resampled to PATCH_PX_PER_MM; None off the image."""
    import cv2
    half = PATCH_MM * px_per_mm / 2
    x, y = centre_xy
    x0, y0, x1, y1 = int(round(x - half)), int(round(y - half)), int(round(x + half)), int(round(y + half))
    if x0 < 0 or y0 < 0 or x1 > rgb.shape[1] or y1 > rgb.shape[0] or x1 - x0 < 4:
        return None
    n = int(round(PATCH_MM * PATCH_PX_PER_MM))
    interp = cv2.INTER_AREA if x1 - x0 > n else cv2.INTER_LINEAR
    return cv2.resize(rgb[y0:y1, x0:x1], (n, n), interpolation=interp)


def _features(patches: list) -> dict:
    import cv2
    return {"colour": np.array([_colour_hist(p) for p in patches]),
            "lbp": np.array([_lbp_hist(cv2.cvtColor(p, cv2.COLOR_RGB2GRAY)) for p in patches])}


def _sock_polyline(sock: dict) -> np.ndarray:
    pts = [sock[k] for k in ("opening_px", "heel_px", "point_px", "toe_px") if sock.get(k) is not None]
    return np.asarray(pts, dtype=np.float64)


def _distance_to_polylines(points: np.ndarray, lines: list) -> np.ndarray:
    best = np.full(len(points), np.inf)
    for line in lines:
        segs = [(line[i], line[i + 1]) for i in range(len(line) - 1)] or [(line[0], line[0])]
        for a, b in segs:
            ab = b - a
            t = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-9), 0.0, 1.0)
            best = np.minimum(best, np.linalg.norm(points - (a + t[:, None] * ab), axis=1))
    return best


def real_patches(*, max_background: int = 8) -> dict | None:
    """Sock and background patches of the labelled photographs, by split; None where absent.

    Sock patches: around each sock's labelled inner point and 40 % of the way from it towards its
    opening, heel and toe. Background patches: a grid, kept where at least
    ``BACKGROUND_CLEARANCE_MM`` from every labelled sock (not on software-removed white cut-outs).
    """
    import cv2

    from daemon.training.real_data import load_labels, real_socks_dir
    root = real_socks_dir()
    if root is None:
        return None
    out = {split: {"sock": [], "background": []} for split in ("tune", "check")}
    rng = np.random.default_rng(16)
    for name, photo in sorted(load_labels().items()):
        if photo.get("same_image_as"):
            continue
        bgr = cv2.imread(str(root / name), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"labelled photograph {root / name} cannot be read")
        rgb = bgr[:, :, ::-1]
        lines = [_sock_polyline(s) for s in photo["socks"]]
        lengths = [float(np.sum(np.linalg.norm(np.diff(l, axis=0), axis=1))) for l in lines if len(l) > 2]
        ppm = (float(np.median(lengths)) if lengths else max(rgb.shape[:2]) * 0.8) / NOMINAL_TUBE_LENGTH_MM
        bucket = out[photo["split"]]
        for sock, line in zip(photo["socks"], lines):
            centre = np.asarray(sock["point_px"], dtype=np.float64)
            for c in [centre] + [centre + 0.4 * (np.asarray(sock[k]) - centre)
                                 for k in ("opening_px", "heel_px", "toe_px") if sock.get(k) is not None]:
                p = _patch(rgb, c, ppm)
                if p is not None:
                    bucket["sock"].append(p)
        if photo["background"] == "white_cutout":
            continue
        h, w = rgb.shape[:2]
        gx, gy = np.meshgrid(np.linspace(0, w, 14)[1:-1], np.linspace(0, h, 14)[1:-1])
        grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
        far = _distance_to_polylines(grid, lines) >= BACKGROUND_CLEARANCE_MM * ppm
        keep = grid[far]
        if len(keep) > max_background:
            keep = keep[rng.choice(len(keep), max_background, replace=False)]
        for c in keep:
            p = _patch(rgb, c, ppm)
            if p is not None:
                bucket["background"].append(p)
    return out


def synthetic_patches(looks, *, n_scenes: int, seed: int = 0) -> dict:
    """Sock and background patches of the world's scenes with ``looks``: one rightside-out sock
    (flat or bunched, as in the photographs) per scene on the looks' grounds in turn, at the patches'
    own scale (``PATCH_PX_PER_MM``), as the paper set is rendered."""
    import cv2

    from sim.world import render_sock, sample_sock_specs
    from sim.world.scene import compose_scene
    ppm, size_wh = PATCH_PX_PER_MM, (1280, 960)
    rng = np.random.default_rng([seed, 5])
    specs = sample_sock_specs(2 * n_scenes, rng=np.random.default_rng([seed, 6]))[::2]
    out = {"sock": [], "background": []}
    for k in range(n_scenes):
        socks = [render_sock(s, mode=str(rng.choice(["sideways", "heel_up", "heel_down", "bunched"],
                                                     p=[0.4, 0.25, 0.2, 0.15])),
                             inside_out=False, px_per_mm=ppm,
                             rotation_rad=float(rng.uniform(-0.4, 0.4) + np.pi * (rng.random() < 0.5)),
                             reflect=bool(rng.random() < 0.5), rng=rng, looks=looks)
                 for s in specs[k:k + 1]]
        scene = compose_scene(socks, rng=rng, background=looks.backgrounds[k % len(looks.backgrounds)],
                              size_wh=size_wh, looks=looks)
        inside = cv2.distanceTransform((scene.instances > 0).astype(np.uint8), cv2.DIST_L2, 5) / ppm
        outside = cv2.distanceTransform((scene.instances == 0).astype(np.uint8), cv2.DIST_L2, 5) / ppm
        for mask, n, key in ((inside >= 12.0, 8, "sock"), (outside >= BACKGROUND_CLEARANCE_MM, 8, "background")):
            ys, xs = np.nonzero(mask)
            for i in rng.choice(len(xs), min(n, len(xs)), replace=False) if len(xs) else []:
                p = _patch(scene.rgb, (xs[i], ys[i]), ppm)
                if p is not None:
                    out[key].append(p)
    return out


def _distances(real: np.ndarray, synthetic: np.ndarray) -> dict:
    """Pooled: chi2 of the mean histograms; nearest: median over real patches of the chi2 to the
    nearest synthetic patch (is every real patch like something the world makes?)."""
    pooled = _chi2(real.mean(axis=0), synthetic.mean(axis=0))
    d = 0.5 * np.sum((real[:, None, :] - synthetic[None, :, :]) ** 2
                     / (real[:, None, :] + synthetic[None, :, :] + 1e-12), axis=2)
    return {"pooled_chi2": round(pooled, 4), "nearest_chi2_median": round(float(np.median(d.min(axis=1))), 4)}


def transfer_statistics(*, n_scenes: int) -> tuple[dict, list]:
    """Distance between synthetic and real patch statistics (colour and LBP histograms), for the
    world's looks before (classic) and after (photo); real patches by split."""
    from sim.world.shading import CLASSIC_LOOKS, PHOTO_LOOKS
    real = real_patches()
    if real is None:
        from daemon.training.real_data import where_looked
        return {"skipped": f"real photographs not found ({where_looked()})"}, []
    worlds = {"classic (before)": CLASSIC_LOOKS, "photo (after)": PHOTO_LOOKS}
    synth = {name: synthetic_patches(looks, n_scenes=n_scenes) for name, looks in worlds.items()}
    result = {
        "data": "real: labelled photographs (daemon/training/real_labels.json; patches around labelled sock points "
                "and on the ground far from every sock); synthetic: our sock world, one rightside-out sock "
                "per scene at 3 px/mm on each look's grounds in turn",
        "split": "tune and check reported apart (daemon.training.real_data.SPLIT_NAME); the looks' constants were "
                 "set by eye against the tune photographs; no constant was chosen on these distances",
        "patch": f"{PATCH_MM:g} mm squares at {PATCH_PX_PER_MM:g} px/mm; real scale from the labelled "
                 f"socks' tube length / {NOMINAL_TUBE_LENGTH_MM:g} mm (rough)",
        "features": {"colour": "joint RGB histogram 4x4x4", "lbp": "skimage uniform P=8 R=1, 10 bins"},
        "distances": "pooled_chi2: chi2 of the mean histograms; nearest_chi2_median: median over real "
                     "patches of the chi2 to the nearest synthetic patch",
        "n_scenes_per_look": n_scenes,
        "counts": {"real": {sp: {k: len(v) for k, v in d.items()} for sp, d in real.items()},
                   "synthetic": {w: {k: len(v) for k, v in d.items()} for w, d in synth.items()}},
        "by_split": {},
    }
    real_f = {sp: {k: _features(v) for k, v in d.items() if v} for sp, d in real.items()}
    synth_f = {w: {k: _features(v) for k, v in d.items() if v} for w, d in synth.items()}
    for sp, cats in real_f.items():
        entry = {}
        for cat, feats in cats.items():
            entry[cat] = {f: {w: _distances(feats[f], synth_f[w][cat][f]) for w in synth_f if cat in synth_f[w]}
                          for f in feats}
        result["by_split"][sp] = entry
    if "tune" in real_f and "check" in real_f:
        result["real_tune_vs_check_pooled_chi2"] = {
            cat: {f: round(_chi2(real_f["tune"][cat][f].mean(axis=0), real_f["check"][cat][f].mean(axis=0)), 4)
                  for f in real_f["tune"][cat]} for cat in real_f["tune"] if cat in real_f["check"]}
    examples = [("real", real["tune"]), ("real check", real["check"])] + list(synth.items())
    return result, examples


def _plot_transfer(path: Path, examples) -> None:
    """Rows: real tune, real check, each look's synthetic; sock patches then background patches."""
    import cv2
    rows = []
    for name, d in examples:
        tiles = (d["sock"][:8] + [np.zeros((60, 60, 3), np.uint8)] * 8)[:8] + \
                (d["background"][:6] + [np.zeros((60, 60, 3), np.uint8)] * 6)[:6]
        row = np.hstack([cv2.resize(t, (60, 60)) for t in tiles])
        label = np.zeros((60, 130, 3), np.uint8)
        cv2.putText(label, name[:16], (3, 34), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        rows.append(np.hstack([label, row]))
    if rows:
        cv2.imwrite(str(path), np.vstack(rows)[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])


def looks_sheet(path: Path, *, thumb_wh: tuple[int, int] = (320, 240)) -> None:
    """A contact sheet of the world's looks (synthetic): the first row the classic world (a sock on
    the green cloth, scattered piles on its other grounds), then the photo looks on each of its
    grounds, single socks, pairs and column piles in turn."""
    import cv2

    from sim.world import render_sock, sample_sock_specs
    from sim.world.scene import column_positions, compose_scene
    from sim.world.shading import CLASSIC_BACKGROUNDS, CLASSIC_LOOKS, PHOTO_LOOKS
    specs = sample_sock_specs(10, rng=np.random.default_rng([2026, 16]))
    jobs = [(CLASSIC_LOOKS, bg, kind) for bg, kind in zip(CLASSIC_BACKGROUNDS, ("single", "pile", "pile"))]
    jobs += [(PHOTO_LOOKS, bg, ("pile", "single", "pair")[k % 3]) for k, bg in enumerate(PHOTO_LOOKS.backgrounds)]
    thumbs = []
    for k, (looks, bg, kind) in enumerate(jobs):
        rng = np.random.default_rng([16, k])
        ppm = {"single": 3.0, "pair": 1.6, "pile": 1.0}[kind]
        chosen = {"single": specs[k % 10:k % 10 + 1], "pair": specs[2 * (k % 5):2 * (k % 5) + 2], "pile": specs}[kind]
        column = kind == "pile" and looks.pile_layout == "column"
        socks = []
        for s in chosen:
            theta = float(rng.normal(0, 0.08) + np.pi * (rng.random() < 0.5)) if column or kind == "single" \
                else float(rng.uniform(-np.pi, np.pi))
            mode = str(rng.choice(["sideways", "heel_up", "heel_down", "bunched"], p=[0.4, 0.3, 0.2, 0.1]))
            socks.append(render_sock(s, mode=mode, inside_out=False, px_per_mm=ppm, rotation_rad=theta,
                                     reflect=bool(rng.random() < 0.5), rng=rng, looks=looks))
        pos = column_positions(socks, size_wh=(1280, 960), rng=rng, overlap_mm=looks.overlap_mm,
                               end_to_end_share=looks.end_to_end_share) if column else None
        scene = compose_scene(socks, rng=rng, background=bg, size_wh=(1280, 960), positions=pos, looks=looks)
        t = cv2.resize(scene.rgb, thumb_wh, interpolation=cv2.INTER_AREA)
        text = f"{looks.name}: {bg}"
        cv2.putText(t, text, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(t, text, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        thumbs.append(t)
    blank = np.zeros_like(thumbs[0])
    rows = [thumbs[:3] + [blank]] + [thumbs[i:i + 4] for i in range(3, len(thumbs), 4)]
    rows = [r + [blank] * (4 - len(r)) for r in rows]
    cv2.imwrite(str(path), np.vstack([np.hstack(r) for r in rows])[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])


def generation_cost(*, n_socks: int, out_dir: Path) -> dict:
    """Generate a data set of ``n_socks`` (2 workers) and time it (wall, and CPU of all processes)."""
    from sim.world import make_dataset
    if out_dir.exists():
        shutil.rmtree(out_dir)
    t0 = time.perf_counter()
    c0 = os.times()
    index = make_dataset(out_dir, n_socks=n_socks, seed=0, workers=2)
    c1 = os.times()
    wall = time.perf_counter() - t0
    cpu = (c1.user - c0.user) + (c1.system - c0.system) + (c1.children_user - c0.children_user) \
        + (c1.children_system - c0.children_system)
    n = len(index["images"])
    size = sum(p.stat().st_size for p in out_dir.rglob("*") if p.is_file())
    load = os.getloadavg()
    shutil.rmtree(out_dir)
    return {"data": "synthetic (our sock generator), default difficulty, seed 0",
            "n_socks": n_socks, "images": n, "counts": index["counts"], "wall_s": round(wall, 1),
            "cpu_s_all_processes": round(cpu, 1), "cpu_s_per_image": round(cpu / n, 3),
            "wall_s_on_2_idle_cores_estimate": round(cpu / 2, 1), "bytes": size,
            "load_average_1_5_15_at_end": [round(v, 2) for v in load]}


def _plot(path: Path, examples) -> None:
    import cv2
    tiles = []
    for item in examples[:5]:
        if len(item) == 2 and isinstance(item[1], tuple):
            real, (out, ins) = item
            real_rgb = cv2.cvtColor(cv2.resize(real, (96, 96), interpolation=cv2.INTER_AREA), cv2.COLOR_GRAY2RGB)
        else:
            out, ins = item
            real_rgb = np.zeros((96, 96, 3), np.uint8)
        column = [real_rgb] + [cv2.resize(p, (96, 96), interpolation=cv2.INTER_AREA) for p in (out, ins)]
        tiles.append(np.vstack(column))
    if tiles:
        sheet = np.hstack(tiles)
        cv2.imwrite(str(path), sheet[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])


def main(out_dir: Path, *, quick: bool) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    texture, examples = texture_statistics(n_socks=12 if quick else 40)
    transfer, transfer_examples = transfer_statistics(n_scenes=8 if quick else 32)
    cost = generation_cost(n_socks=4 if quick else 100, out_dir=out_dir / "cache" / "world_timing")
    from sim.world import GENERATOR_VERSION
    from sim.world.shading import PHOTO_LOOKS
    result = {"benchmark": "world", "quick": quick, "generator_version": GENERATOR_VERSION,
              "lbp": "skimage uniform P=8 R=1, 10 bins; chi2 = 0.5 sum (a-b)^2/(a+b)",
              "texture": texture, "transfer": transfer, "generation": cost,
              "population": population(n_socks=40 if quick else 400),
              "render_one_image": render_time(n_socks=4 if quick else 8),
              "render_one_image_photo_looks": render_time(n_socks=4 if quick else 8, looks=PHOTO_LOOKS),
              "plot": "world.png: rows real knit close-up (grey) / synthetic outside / synthetic "
                      f"inside at {CLOSEUP_PX_PER_MM:g} px/mm"}
    (out_dir / "world.json").write_text(json.dumps(result, indent=2))
    _plot(out_dir / "world.png", examples)
    _plot_transfer(out_dir / "world_transfer.png", transfer_examples)
    looks_sheet(out_dir / "world_looks.png")
    return result
