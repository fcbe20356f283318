"""The sock world's own benchmark: texture realism against real knit, inside/outside separation,
and the cost of generating the paper-shaped data set.

Data: synthetic (our sock generator) and real (the knit close-ups in ``../shared/real-socks/knit/``,
skipped with a note where absent). LBP: ``skimage.feature.local_binary_pattern`` P=8, R=1,
"uniform" (10 bins), chi-squared distance ``0.5 * sum((a - b)^2 / (a + b))``.
Writes ``bench/out/world.json`` and ``bench/out/world.png``.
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


def render_time(*, n_socks: int = 8, px_per_mm: float = 3.0) -> dict:
    """Wall and CPU seconds to render and compose one single-sock 1280 x 960 image (this
    process, one thread), median over ``n_socks`` socks in a flat mode."""
    from sim.world import compose_scene, render_sock, sample_sock_specs

    specs = sample_sock_specs(n_socks, rng=np.random.default_rng([2026, 5]))
    walls, cpus = [], []
    for k, spec in enumerate(specs):
        t0, c0 = time.perf_counter(), time.process_time()
        sock = render_sock(spec, mode="heel_up", inside_out=False, px_per_mm=px_per_mm, rng=k)
        compose_scene([sock], rng=k, size_wh=(1280, 960))
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return {"images": n_socks, "px_per_mm": px_per_mm,
            "wall_s_median": round(float(np.median(walls)), 3),
            "cpu_s_median": round(float(np.median(cpus)), 3),
            "load_average_1min": round(os.getloadavg()[0], 2)}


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
    cost = generation_cost(n_socks=4 if quick else 100, out_dir=out_dir / "cache" / "world_timing")
    from sim.world import GENERATOR_VERSION
    result = {"benchmark": "world", "quick": quick, "generator_version": GENERATOR_VERSION,
              "lbp": "skimage uniform P=8 R=1, 10 bins; chi2 = 0.5 sum (a-b)^2/(a+b)",
              "texture": texture, "generation": cost,
              "population": population(n_socks=40 if quick else 400),
              "render_one_image": render_time(n_socks=4 if quick else 8),
              "plot": "world.png: rows real knit close-up (grey) / synthetic outside / synthetic "
                      f"inside at {CLOSEUP_PX_PER_MM:g} px/mm"}
    (out_dir / "world.json").write_text(json.dumps(result, indent=2))
    _plot(out_dir / "world.png", examples)
    return result
