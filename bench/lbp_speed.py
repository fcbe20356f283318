"""LBP speed: ``daemon.perception.lbp.local_binary_pattern`` against
``skimage.feature.local_binary_pattern(P=8, R=1)`` on the same 1280x960 grey frames.

Both run on the same image, interleaved (ours, theirs, ours, theirs, ...) so that a change in the
machine's load hits both alike; each run is timed by the wall clock and by this process's CPU time.
Reported: min and median of each, and the speed-up (skimage / ours) of the min, the median and the
CPU time. Before timing, the codes are checked equal (every method).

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


def measure(*, repeats: int = 21, gray: np.ndarray | None = None) -> dict:
    """Time our LBP and scikit-image's side by side on one grey image.

    Parameters
    ----------
    repeats : int >= 1, runs of each (interleaved)
    gray : (H, W) uint8, optional; the synthetic 1280x960 frame when None

    Returns
    -------
    dict with ``ours_ms`` / ``skimage_ms`` (wall min / median / max), ``ours_cpu_ms`` /
    ``skimage_cpu_ms`` (process CPU time, median), ``speedup_min``, ``speedup_median``,
    ``speedup_cpu`` (skimage / ours), ``equal`` (codes identical for every method), ``shape``,
    ``repeats``, ``loadavg_1min`` before and after.
    """
    from skimage.feature import local_binary_pattern as skimage_lbp

    from daemon.perception.lbp import METHODS, local_binary_pattern

    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    gray = synthetic_gray() if gray is None else np.asarray(gray)
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"measure needs a (H, W) uint8 image, got {gray.dtype} {gray.shape}")
    equal = all(np.array_equal(local_binary_pattern(gray, method=m),
                               skimage_lbp(gray, 8, 1, method=m)) for m in METHODS)
    load_before = os.getloadavg()[0]
    wall = {"ours": [], "skimage": []}
    cpu = {"ours": [], "skimage": []}
    runs = {"ours": lambda: local_binary_pattern(gray), "skimage": lambda: skimage_lbp(gray, 8, 1)}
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
        "shape": [int(gray.shape[0]), int(gray.shape[1])],
        "repeats": repeats,
        "equal": bool(equal),
        "ours_ms": ours,
        "skimage_ms": theirs,
        "ours_cpu_ms": round(ours_cpu, 3),
        "skimage_cpu_ms": round(theirs_cpu, 3),
        "speedup_min": round(theirs["min"] / ours["min"], 2),
        "speedup_median": round(theirs["median"] / ours["median"], 2),
        "speedup_cpu": round(theirs_cpu / max(ours_cpu, 1e-9), 2),
        "loadavg_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
    }


def main(out_dir: Path, *, quick: bool) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    repeats = 7 if quick else 41
    frames = {"synthetic": {"source": "synthetic (sock world: one flat sock on the green cloth, "
                                      "JPEG, 1280x960, bench.daemon_bench.synthetic_frame seed 2)",
                            **measure(repeats=repeats)}}
    real = real_gray()
    if real is None:
        frames["real"] = {"skipped": f"no photographs in {REAL_DIR}"}
    else:
        gray, name = real
        frames["real"] = {"source": f"real photograph {name} (../shared/real-socks/dev), "
                                    "resized to 1280x960", **measure(repeats=repeats, gray=gray)}
    from sim.world.dataset import GENERATOR_VERSION

    result = {
        "what": "local_binary_pattern(P=8, R=1, default codes) on a 1280x960 grey frame: ours vs "
                "skimage.feature.local_binary_pattern, interleaved runs, one thread each",
        "goal_speedup": GOAL_SPEEDUP,
        "quick": quick,
        "generator_version": GENERATOR_VERSION,
        "machine": {"cpus": os.cpu_count(), "loadavg": [round(v, 2) for v in os.getloadavg()],
                    "note": "shared machine: other work may run; min is the least disturbed run"},
        "frames": frames,
    }
    (out_dir / "lbp_speed.json").write_text(json.dumps(result, indent=2))
    return result
