"""LBP speed: ``daemon.perception.texture.lbp.local_binary_pattern`` against
``skimage.feature.local_binary_pattern(P=8, R=1)`` on the same 1280x960 grey frames.

Both run on the same image, interleaved (ours, theirs, ours, theirs, ...) so that a change in the
machine's load hits both alike; each run is timed by the wall clock and by this process's CPU time.
Reported for every method: min and median of each, and the speed-up (skimage / ours) of the min,
the median and the CPU time. Before timing, the codes are checked equal (every method). OpenCV
runs on one thread while timing (scikit-image's loop has one), so the ratio is per core.

Frames: a synthetic sock-world scene (``bench.daemon_bench.synthetic_frame``: flat socks on the
green cloth after JPEG, the daemon's input) and, where ``../shared/real-socks/dev`` exists, a real
photograph resized to 1280x960. ``measure()`` is what ``bench/classify.py`` calls for its
``lbp_speedup_vs_skimage`` field.

Writes ``bench/out/lbp_speed.json``.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from bench.common import REAL_PHOTOS_DIR as REAL_DIR

REPO = Path(__file__).resolve().parents[1]
WIDTH, HEIGHT = 1280, 960
#: the issue's requirement: ours at least this many times faster than scikit-image
GOAL_SPEEDUP = 10.0
#: the default method's target with a margin for a noisy shared machine
MARGIN_SPEEDUP_DEFAULT = 12.0


def synthetic_gray(*, seed: int = 2) -> np.ndarray:
    """The grey version of a one-sock synthetic daemon frame, (960, 1280) uint8."""
    import cv2

    from bench.daemon_bench import synthetic_frame

    rgb, _ = synthetic_frame(1, seed=seed)
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


def real_gray() -> tuple[np.ndarray, str] | None:
    """The first real photograph, grey and resized to 1280x960, and its name; None when absent."""
    import cv2

    photos = sorted(REAL_DIR.glob("*.jpg")) if REAL_DIR.is_dir() else []
    if not photos:
        return None
    bgr = cv2.imread(str(photos[0]))
    if bgr is None:
        raise ValueError(f"cannot read {photos[0]}")
    small = cv2.resize(bgr, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(small, cv2.COLOR_BGR2GRAY), photos[0].name


def _stats_ms(seconds: list[float]) -> dict:
    a = np.asarray(seconds) * 1e3
    return {"min": round(float(a.min()), 3), "median": round(float(np.median(a)), 3),
            "max": round(float(a.max()), 3)}


def _time_pair(gray: np.ndarray, method: str, repeats: int) -> dict:
    """Ours and scikit-image's ``method`` on ``gray``, interleaved, ``repeats`` runs each."""
    from skimage.feature import local_binary_pattern as skimage_lbp

    from daemon.perception.texture.lbp import local_binary_pattern

    wall = {"ours": [], "skimage": []}
    cpu = {"ours": [], "skimage": []}
    runs = {"ours": lambda: local_binary_pattern(gray, method=method),
            "skimage": lambda: skimage_lbp(gray, 8, 1, method=method)}
    for _ in range(repeats):
        for name, run in runs.items():
            c0, t0 = time.process_time(), time.perf_counter()
            run()
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    ours, theirs = _stats_ms(wall["ours"]), _stats_ms(wall["skimage"])
    ours_cpu = 1e3 * float(np.median(cpu["ours"]))
    theirs_cpu = 1e3 * float(np.median(cpu["skimage"]))
    return {
        "ours_ms": ours,
        "skimage_ms": theirs,
        "ours_cpu_ms": round(ours_cpu, 3),
        "skimage_cpu_ms": round(theirs_cpu, 3),
        "speedup_min": round(theirs["min"] / ours["min"], 2),
        "speedup_median": round(theirs["median"] / ours["median"], 2),
        "speedup_cpu": round(theirs_cpu / max(ours_cpu, 1e-9), 2),
    }


def measure(*, repeats: int = 21, gray: np.ndarray | None = None,
            methods: tuple[str, ...] = ("default",)) -> dict:
    """Time our LBP and scikit-image's side by side on one grey image, OpenCV on one thread
    (scikit-image's Cython loop is single-threaded: the ratio compares one core with one core).

    Parameters
    ----------
    repeats : int >= 1, runs of each (interleaved)
    gray : (H, W) uint8, optional; the synthetic 1280x960 frame when None
    methods : methods to time (``daemon.perception.texture.lbp.METHODS``); "default" always first

    Returns
    -------
    dict with, for the default method, ``ours_ms`` / ``skimage_ms`` (wall min / median / max),
    ``ours_cpu_ms`` / ``skimage_cpu_ms`` (process CPU time, median), ``speedup_min``,
    ``speedup_median``, ``speedup_cpu`` (skimage / ours); ``methods``: the same per timed method;
    ``equal`` (codes identical for every method), ``shape``, ``repeats``, ``loadavg_1min``
    before and after, ``opencv_threads``.
    """
    import cv2
    from skimage.feature import local_binary_pattern as skimage_lbp

    from daemon.perception.texture.lbp import METHODS, local_binary_pattern

    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; use some of {', '.join(METHODS)}")
    gray = synthetic_gray() if gray is None else np.asarray(gray)
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"measure needs a (H, W) uint8 image, got {gray.dtype} {gray.shape}")
    equal = all(np.array_equal(local_binary_pattern(gray, method=m),
                               skimage_lbp(gray, 8, 1, method=m)) for m in METHODS)
    load_before = os.getloadavg()[0]
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        per_method = {m: _time_pair(gray, m, repeats)
                      for m in ("default", *[m for m in methods if m != "default"])}
    finally:
        cv2.setNumThreads(threads)
    return {
        "shape": [int(gray.shape[0]), int(gray.shape[1])],
        "repeats": repeats,
        "equal": bool(equal),
        **per_method["default"],
        "methods": per_method,
        "opencv_threads": 1,
        "loadavg_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
    }


def _goals_met(frame: dict) -> dict:
    """Per method: whether min and median speed-ups reach the issue's goal (and, for the
    default method, the margin goal)."""
    met = {}
    for method, stats in frame["methods"].items():
        worst = min(stats["speedup_min"], stats["speedup_median"])
        met[method] = {"goal_10x": worst >= GOAL_SPEEDUP}
        if method == "default":
            met[method]["margin_12x"] = worst >= MARGIN_SPEEDUP_DEFAULT
    return met


def main(out_dir: Path, *, quick: bool) -> dict:
    from daemon.perception.texture.lbp import METHODS

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    repeats = 7 if quick else 41
    load_start = [round(v, 2) for v in os.getloadavg()]
    cpu_start, wall_start = time.process_time(), time.perf_counter()
    frames = {"synthetic": {"source": "synthetic (sock world: one flat sock on the green cloth, "
                                      "JPEG, 1280x960, bench.daemon_bench.synthetic_frame seed 2)",
                            **measure(repeats=repeats, methods=METHODS)}}
    real = real_gray()
    if real is None:
        frames["real"] = {"skipped": f"no photographs in {REAL_DIR}"}
    else:
        gray, name = real
        frames["real"] = {"source": f"real photograph {name} (../shared/real-socks/dev), "
                                    "resized to 1280x960",
                          **measure(repeats=repeats, gray=gray, methods=METHODS)}
    for frame in frames.values():
        if "methods" in frame:
            frame["goals_met"] = _goals_met(frame)
    from sim.world.dataset import GENERATOR_VERSION

    result = {
        "what": "local_binary_pattern(P=8, R=1) on a 1280x960 grey frame, every method: ours vs "
                "skimage.feature.local_binary_pattern, interleaved runs, one thread each "
                "(cv2.setNumThreads(1) while timing); top-level speedups are the default method's",
        "goal_speedup": GOAL_SPEEDUP,
        "margin_goal_speedup_default": MARGIN_SPEEDUP_DEFAULT,
        "quick": quick,
        "generator_version": GENERATOR_VERSION,
        "machine": {"cpus": os.cpu_count(), "loadavg_start": load_start,
                    "loadavg": [round(v, 2) for v in os.getloadavg()],
                    "bench_wall_s": round(time.perf_counter() - wall_start, 1),
                    "bench_cpu_s": round(time.process_time() - cpu_start, 1),
                    "note": "shared machine: other work may run; min is the least disturbed run; "
                            "both sides are timed interleaved, so the ratio is steadier than the ms"},
        "frames": frames,
    }
    (out_dir / "lbp_speed.json").write_text(json.dumps(result, indent=2))
    return result
