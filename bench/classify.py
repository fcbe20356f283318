"""Inside-out and bunched classification on the paper-shaped synthetic set (paper Tables I, III,
Fig. 7), per-sock inside-out, timing per 1280x960 frame, LBP speed against scikit-image.

Data: ``daemon.training.datasets.paper_dataset()`` (synthetic, 100 socks x 8 configurations). Features on the
ground-truth sock masks. Splits: 5 random splits of the PAIRS (a sock and its mate on one side
only) into train / tune / test (``SPLIT_SHARES``); C and gamma by 3-fold cross-validation grouped
by pair inside the training part; the evidence gate's distance and the sock calibration on the
tuning part; every figure on the test part. Textons (MR8) are learned without labels from a
sample of the images. The real photographs (``real_photos``) go through the shipped models on
the daemon's photo path (its segmentation with the ``photo`` preset, its scale estimate), tuning and
check halves apart.

Writes ``bench/out/classify.json`` and ``classify_resolution.png``.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from schemas.vocab import FLAT_MODES

log = logging.getLogger("sockd.bench.classify")

#: the paper's Table I (patch-level inside-out accuracy) and Table III
PAPER_TABLE1 = {"mr8": {"linear": 0.818, "poly": 0.845, "rbf": 0.838, "chi2": 0.852},
                "lbp": {"linear": 0.925, "poly": 0.952, "rbf": 0.946, "chi2": 0.966}}
PAPER_TABLE3 = {"bunched": 0.810, "non_bunched": 0.928}
KERNELS = ("linear", "poly", "rbf", "chi2")
TRAIN_PATCHES_PER_SOCK = 8
TABLE1_GAMMA_GRID = (1.0,)


def load_samples(root: Path, *, params, textons=None, scale: float = 1.0, modes=None, limit=None,
                 scale_errors=(1.0,)):
    from daemon.training.classify import extract_samples
    from sim.world.dataset import load_dataset

    items = load_dataset(root, subset="paper")
    if limit is not None:
        items = (x for i, x in enumerate(items) if i < limit)
    return extract_samples(items, params=params, textons=textons, scale=scale, modes=modes,
                           scale_errors=scale_errors)


def dataset_textons(root: Path, *, params, n_images: int = 120, n_textons: int = 256, seed: int = 0):
    import cv2

    from daemon.training.classify import learn_dataset_textons
    from sim.world.dataset import dataset_index, read_ground_truth

    entries = [e for e in dataset_index(root)["images"] if e["set"] == "paper"]
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(entries), size=min(n_images, len(entries)), replace=False)

    def items():
        for i in sorted(pick):
            gt = read_ground_truth(Path(root) / entries[i]["truth"])
            yield cv2.imread(gt["path"])[:, :, ::-1].copy(), gt

    return learn_dataset_textons(items(), params=params, n_textons=n_textons, seed=seed)


def patch_accuracy(train, test, *, feature: str, kernel: str, seed: int) -> float:
    """Train an SVM on the train socks' patches and score all test patches."""
    from daemon.perception.classify.svm import train_svm
    from daemon.training.classify import patch_arrays

    X, y, g, _ = patch_arrays(train, feature=feature, per_sock=TRAIN_PATCHES_PER_SOCK, seed=seed)
    # C by cross-validation; gamma fixed at the data's own scale (1 / median distance for rbf and
    # chi2, 1 / D for poly) to keep 5 splits x 8 SVMs within the machine's budget
    model, _ = train_svm(X, y, g, kernel=kernel, seed=seed, gamma_grid=TABLE1_GAMMA_GRID)
    Xt, yt, _, _ = patch_arrays(test, feature=feature)
    return float(np.mean(model.predict(Xt) == yt))


def baselines(samples, *, seed: int = 0, n_splits: int = 1, kernels=("linear",),
              features=("mr8", "lbp"), skip=()) -> dict:
    """Mean patch accuracy over ``n_splits`` splits for each feature x kernel (but ``skip``)."""
    from daemon.training.classify import split_by_pair

    out = {f: {k: [] for k in kernels if (f, k) not in skip} for f in features}
    for split in range(n_splits):
        train, _, test = split_by_pair(samples, rng=np.random.default_rng([seed, split]))
        for f in features:
            for k in out[f]:
                t0 = time.perf_counter()
                acc = patch_accuracy(train, test, feature=f, kernel=k, seed=seed + split)
                out[f][k].append(acc)
                log.info("split %d %s + %s: %.3f (%.0f s)", split, f, k, acc, time.perf_counter() - t0)
    return {f: {k: {"mean": float(np.mean(v)), "std": float(np.std(v)), "splits": v}
                for k, v in d.items()} for f, d in out.items()}


def _timing(params, clf, sample_rgb, sample_gt) -> dict:
    import cv2
    from skimage.feature import local_binary_pattern as skimage_lbp

    from daemon.perception.segment.core import segment_socks
    from daemon.perception.segment.options import SegmentOptions
    from daemon.perception.texture.lbp import local_binary_pattern

    rgb = sample_rgb
    ppm = sample_gt["px_per_mm"]
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    ours, theirs = [], []
    for _ in range(5):  # side by side, interleaved
        t0 = time.perf_counter()
        local_binary_pattern(gray)
        ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        skimage_lbp(gray, 8, 1)
        theirs.append(time.perf_counter() - t0)
    seg, feat = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        regions = segment_socks(rgb, px_per_mm=ppm, options=SegmentOptions(background="green"))
        t1 = time.perf_counter()
        for r in regions:
            clf.inside_out(rgb, r, px_per_mm=ppm)
            clf.bunched(rgb, r, px_per_mm=ppm)
        t2 = time.perf_counter()
        seg.append(t1 - t0)
        feat.append(t2 - t1)
    return {"frame_wh": [int(rgb.shape[1]), int(rgb.shape[0])], "n_socks": len(regions),
            "lbp_ms_ours": 1000 * float(np.median(ours)), "lbp_ms_skimage": 1000 * float(np.median(theirs)),
            "lbp_speedup_vs_skimage": float(np.median(theirs) / np.median(ours)),
            "segmentation_ms": 1000 * float(np.median(seg)),
            "features_and_classification_ms": 1000 * float(np.median(feat)),
            "note": "median of 5 on the shared 2-core machine while other work ran"}


def sim_renders(clf, *, n_renders: int = 8, seed: int = 1000, background: str = "auto") -> dict:
    """The classifiers on the simulator's own camera frames (``daemon.training.classify_sim``): seeded
    pybullet scenes of ``sim.world`` socks, segmented by the daemon's segmentation, each matched
    sock classified as the daemon does (bunched at p >= 0.5; inside-out decision with reject).

    Returns accuracies of bunched vs flat, of the inside-out decision on flat socks (accepted
    decisions, reject rate, and on every flat sock with p > 0.5) and segmentation coverage."""
    from daemon.perception.segment.core import region_from_mask
    from daemon.training.classify_sim import sim_render_items

    stats: dict = {}
    rows = []
    t0 = time.perf_counter()
    for rgb, gt in sim_render_items(n_renders=n_renders, seed=seed, background=background, stats=stats):
        for s in gt["socks"]:
            region = region_from_mask(gt["instances"] == s["instance"])
            p_b = clf.bunched(rgb, region, px_per_mm=gt["px_per_mm"])
            io = clf.inside_out(rgb, region, px_per_mm=gt["px_per_mm"])
            rows.append({"bunched": s["mode"] == "bunched", "inside_out": s["inside_out"],
                         "p_bunched": p_b, "p_inside_out": io.p_inside_out, "decision": io.decision})
    bunched = [r for r in rows if r["bunched"]]
    flat = [r for r in rows if not r["bunched"]]
    accepted = [r for r in flat if r["decision"] is not None]

    def frac(xs, pred):
        return float(np.mean([pred(x) for x in xs])) if xs else float("nan")

    return {
        "data": {"kind": "synthetic (simulator renders)", "n_renders": n_renders, "seed": seed,
                 "renderer": "sim.cell.bullet.BulletScene TinyRenderer, sim.cell.looks.world_looks, 2 px/mm",
                 "segmentation": f"daemon segment_socks(background={background!r})",
                 "n_true_socks": stats["n_true"], "n_segmented_matched": stats["n_matched"],
                 "median_iou": float(np.median(stats["iou"])) if stats["iou"] else float("nan")},
        "bunched_accuracy": frac(bunched, lambda r: r["p_bunched"] >= 0.5),
        "flat_accuracy": frac(flat, lambda r: r["p_bunched"] < 0.5),
        "n_bunched": len(bunched), "n_flat": len(flat),
        "inside_out_accuracy_flat": frac(flat, lambda r: (r["p_inside_out"] > 0.5) == r["inside_out"]),
        "inside_out_reject_rate_flat": 1 - len(accepted) / max(len(flat), 1),
        "inside_out_accepted_accuracy_flat": frac(accepted, lambda r: r["decision"] == r["inside_out"]),
        "inside_out_flat_inside": frac([r for r in flat if r["inside_out"]],
                                       lambda r: r["decision"] is True),
        "inside_out_flat_rightside": frac([r for r in flat if not r["inside_out"]],
                                          lambda r: r["decision"] is False),
        "wall_s": time.perf_counter() - t0,
    }


#: scale the daemon assumes without CameraInfo (``config.toml`` ``fallback_px_per_mm``): the real
#: photographs are also classified at it, as the daemon on its defaults would see them
DAEMON_FALLBACK_PX_PER_MM = 2.0


def real_photos(clf, *, out_image: Path | None = None) -> dict:
    """The classifiers on every real photograph (``dev/``, ``extra/``): every sock region the
    daemon's photo segmentation finds (``SegmentOptions.preset("photo")``, at the scale it estimates, on the full
    photograph) classified at that scale and at :data:`DAEMON_FALLBACK_PX_PER_MM`. All real
    socks are right side out and (by eye) flat. Tuning and check halves (by scene) apart; the
    shipped models saw the tuning half's socks as outside-face examples, so only the check half
    is a measurement. ``out_image``: a JPEG contact sheet of the ``dev/`` photographs, each region's
    outline coloured by the answer at the estimated scale (red inside out, green right side
    out, yellow unsure) with its probability."""
    import cv2

    from daemon.perception.segment.core import estimate_px_per_mm, segment_socks
    from daemon.perception.segment.options import SegmentOptions
    from daemon.training.real_data import SPLIT_NAME, load_labels, photos_of, real_socks_dir

    root = real_socks_dir()
    if root is None:
        return {"skipped": "real photographs not found ($SOCKD_REAL_SOCKS, ../shared/real-socks)"}
    rows, sheet = [], []
    tune = {root / name for name in photos_of(load_labels(), "tune")}
    for path in sorted(root.glob("dev/*.jpg")) + sorted(root.glob("extra/*/*.jpg")):
        if path.name.endswith("_processed.jpg"):   # the graveyard's own cut-out of *_original
            continue
        rgb = np.ascontiguousarray(cv2.imread(str(path), cv2.IMREAD_COLOR)[:, :, ::-1])
        ppm = estimate_px_per_mm(rgb, segment_options=SegmentOptions.preset("photo"))
        shown = rgb.copy() if path.parent.name == "dev" else None
        for k, region in enumerate(segment_socks(rgb, px_per_mm=ppm, options=SegmentOptions.preset("photo"))):
            row = {"photo": str(path.relative_to(root)), "half": "tune" if path in tune else "check",
                   "region": k, "area_px": int(region.area_px), "px_per_mm": round(float(ppm), 3)}
            for name, scale in (("estimated", ppm), ("fallback", DAEMON_FALLBACK_PX_PER_MM)):
                r = clf.inside_out(rgb, region, px_per_mm=scale)
                row[name] = {"p_inside_out": round(r.p_inside_out, 4), "inside_out": r.decision,
                             "unsure": r.unsure, "familiar_share": round(r.familiar_share, 3),
                             "n_patches": r.n_patches,
                             "p_bunched": round(clf.bunched(rgb, region, px_per_mm=scale), 4)}
            rows.append(row)
            if shown is not None:
                answer = row["estimated"]["inside_out"]
                colour = (255, 0, 0) if answer is True else (0, 200, 0) if answer is False else (255, 220, 0)
                width = max(3, rgb.shape[0] // 300)
                cv2.polylines(shown, [region.contour_px.astype(np.int32).reshape(-1, 1, 2)], True,
                              colour, width)
                x, y = (int(v) for v in region.contour_px.mean(0))
                cv2.putText(shown, f"{row['estimated']['p_inside_out']:.2f}", (x, y),
                            cv2.FONT_HERSHEY_SIMPLEX, rgb.shape[0] / 1200, colour, width)
        if shown is not None:
            h = 400
            sheet.append(cv2.resize(shown, (int(shown.shape[1] * h / shown.shape[0]), h),
                                    interpolation=cv2.INTER_AREA))
    if out_image is not None and sheet:
        cv2.imwrite(str(out_image), np.hstack(sheet)[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 85])

    def summary(half: str, scale: str) -> dict:
        sel = [r[scale] for r in rows if r["half"] == half]
        return {"socks": len(sel),
                "called_inside_out": sum(r["inside_out"] is True for r in sel),
                "called_right_side_out": sum(r["inside_out"] is False for r in sel),
                "unsure": sum(r["inside_out"] is None for r in sel),
                "unsure_reasons": {k: sum(r["unsure"] == k for r in sel)
                                   for k in sorted({r["unsure"] for r in sel if r["unsure"]})},
                "called_bunched": sum(r["p_bunched"] >= 0.5 for r in sel)}

    return {"data": {"kind": "real photographs", "root": str(root),
                     "truth": "every sock right side out; flat (by eye)",
                     "masks": "the daemon's segmentation (photo preset, estimated scale): "
                              "regions may be part of a sock or several socks",
                     "split": SPLIT_NAME, "tune_half": sorted(str(p.relative_to(root)) for p in tune)},
            "summary": {f"{half}_{scale}": summary(half, scale) for half in ("tune", "check")
                        for scale in ("estimated", "fallback")},
            "socks": rows}


def shipped_pipeline_splits(samples, *, params, n_splits: int) -> tuple[list, list]:
    """The shipped pipeline (LBP + chi2 inside-out with its gate and calibration, bunched) on
    ``n_splits`` splits by pair: trained on the train part, gate and calibration on the tune
    part, scored on the test part. Returns per-split inside-out and bunched results."""
    from daemon.training.classify import evaluate_bunched, evaluate_inside_out, split_by_pair, train_classifiers

    per_sock, bunched = [], []
    errors = sorted({s.scale_error for s in samples})
    for split in range(n_splits):
        train, tune, test = split_by_pair(samples, rng=np.random.default_rng([0, split]))
        clf, info = train_classifiers(train, tune, params=params, seed=split)
        true_scale = [s for s in test if s.scale_error == 1.0]
        per_sock.append({**evaluate_inside_out(clf, true_scale), "cv_best": info["inside_out"]["best"],
                         "gate": info["inside_out"]["gate"],
                         "scale_off": {f"x{e:g}": evaluate_inside_out(clf, [s for s in test if s.scale_error == e])
                                       for e in errors if e != 1.0},
                         "socks": {"train": len(train), "tune": len(tune), "test": len(test),
                                   "scale_errors_in_training": errors}})
        bunched.append(evaluate_bunched(clf, true_scale))
        log.info("split %d shipped pipeline: %s, bunched %s", split, per_sock[-1], bunched[-1])
    return per_sock, bunched


def _mean_of(rows, key):
    return float(np.mean([r[key] for r in rows]))


def per_sock_summary(per_sock: list) -> dict:
    return {"accuracy": _mean_of(per_sock, "sock_accuracy"),
            "reject_rate": _mean_of(per_sock, "reject_rate"),
            "accepted_accuracy": _mean_of(per_sock, "accepted_accuracy"),
            "confident_wrong": int(sum(r["confident_wrong"] for r in per_sock)),
            "n_test_socks": int(sum(r["n_socks"] for r in per_sock)),
            "patch_accuracy_shipped_pipeline": _mean_of(per_sock, "patch_accuracy"),
            "patch_accuracy_std": float(np.std([r["patch_accuracy"] for r in per_sock])),
            "splits": per_sock}


def bunched_summary(bunched: list) -> dict:
    return {"bunched": _mean_of(bunched, "bunched"), "non_bunched": _mean_of(bunched, "non_bunched"),
            "splits": bunched}


def inside_out_by_pair(out_dir: Path, *, n_splits: int = 5) -> dict:
    """The shipped pipeline's part of :func:`main` alone (no MR8 baselines, no resolution
    sweep): Table I LBP + chi2, per sock and bunched on splits by pair, and the real
    photographs through the shipped models. Writes ``classify_inside_out.json``."""
    from daemon.perception.classify.classifiers import SockClassifiers
    from daemon.perception.texture.features import FeatureParams
    from daemon.training.classify import SPLIT_SHARES, TRAIN_SCALE_ERRORS
    from daemon.training.datasets import paper_dataset
    from sim.world.dataset import dataset_index

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    root = paper_dataset(n_socks=100)
    params = FeatureParams()
    samples = load_samples(root, params=params, scale_errors=TRAIN_SCALE_ERRORS)
    per_sock, bunched = shipped_pipeline_splits(samples, params=params, n_splits=n_splits)
    shipped = SockClassifiers.load()
    scale_off = {k: {"accuracy": float(np.mean([r["scale_off"][k]["sock_accuracy"] for r in per_sock])),
                     "reject_rate": float(np.mean([r["scale_off"][k]["reject_rate"] for r in per_sock])),
                     "confident_wrong": int(sum(r["scale_off"][k]["confident_wrong"] for r in per_sock)),
                     "patch_accuracy": float(np.mean([r["scale_off"][k]["patch_accuracy"] for r in per_sock]))}
                 for k in per_sock[0]["scale_off"]}
    result = {"data": {"kind": "synthetic", "root": str(root),
                       "generator": dataset_index(root)["generator_version"],
                       "features_on": "ground-truth sock masks", "splits": n_splits,
                       "split": {"by": "pair (mates on one side)",
                                 "shares_train_tune_test": list(SPLIT_SHARES),
                                 "train": "SVMs; C and gamma by 3-fold CV grouped by pair",
                                 "tune": "evidence gate distance and sock calibration",
                                 "test": "every synthetic figure here (at the true scale; "
                                         "per_sock_inside_out_scale_off: read with the scale off)"},
                       "scale_errors_in_training": list(TRAIN_SCALE_ERRORS)},
              "table1_lbp_chi2": {"mean": _mean_of(per_sock, "patch_accuracy"),
                                  "std": float(np.std([r["patch_accuracy"] for r in per_sock]))},
              "per_sock_inside_out": per_sock_summary(per_sock),
              "per_sock_inside_out_scale_off": scale_off,
              "bunched": bunched_summary(bunched),
              "shipped_models": {k: shipped.info.get(k, {}).get("data") for k in ("inside_out", "bunched")},
              "real_photos": real_photos(shipped, out_image=out_dir / "classify_real.jpg"),
              "wall_s": time.perf_counter() - t0}
    (out_dir / "classify_inside_out.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def _plot_resolution(points, out_png: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mp = [p["megapixels"] for p in points]
    fig, ax = plt.subplots(figsize=(4.5, 3.2), dpi=100)
    ax.plot(mp, [p["patch_accuracy"] for p in points], "o-", label="patches (LBP + chi2)")
    ax.plot(mp, [p["sock_accuracy"] for p in points], "s--", label="socks")
    ax.set_xscale("log")
    ax.set_xlabel("image megapixels")
    ax.set_ylabel("inside-out accuracy")
    ax.set_title("Fig. 7: accuracy vs resolution (synthetic)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_png)
    plt.close(fig)


def main(out_dir: Path, *, quick: bool) -> dict:
    from daemon.perception.texture.features import FeatureParams
    from daemon.training.classify import (
        SPLIT_SHARES,
        TRAIN_SCALE_ERRORS,
        evaluate_inside_out,
        split_by_pair,
        train_classifiers,
    )
    from daemon.training.datasets import paper_dataset
    from sim.world.dataset import dataset_index, load_dataset

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    n_socks = 20 if quick else 100
    root = paper_dataset(n_socks=n_socks)
    params = FeatureParams()
    n_splits = 2 if quick else 5
    textons = dataset_textons(root, params=params, n_images=30 if quick else 120,
                              n_textons=64 if quick else 256)
    log.info("extracting features of %s", root)
    every = load_samples(root, params=params, textons=textons, scale_errors=TRAIN_SCALE_ERRORS)
    samples = [s for s in every if s.scale_error == 1.0]
    log.info("%d socks' features in %.0f s", len(samples), time.perf_counter() - t_start)

    # LBP + chi2 is the shipped inside-out classifier: its Table I entry comes from the same
    # training as the per-sock and bunched results (same splits, same seeds)
    table1 = baselines(samples, n_splits=n_splits, kernels=KERNELS,
                       skip=(("lbp", "chi2"),))
    per_sock, bunched = shipped_pipeline_splits(every, params=params, n_splits=n_splits)
    lbp_chi2 = [r["patch_accuracy"] for r in per_sock]
    table1["lbp"]["chi2"] = {"mean": float(np.mean(lbp_chi2)), "std": float(np.std(lbp_chi2)),
                             "splits": lbp_chi2}

    # Fig. 7: train and test at each resolution on split 0
    scales = (1.0, 0.5, 0.25) if not quick else (1.0, 0.5)
    resolution = []
    for scale in scales:
        s_samples = samples if scale == 1.0 else load_samples(root, params=params, scale=scale,
                                                              modes=FLAT_MODES)
        train, tune, test = split_by_pair(s_samples, rng=np.random.default_rng([0, 0]))
        clf, _ = train_classifiers(train, tune, params=params, seed=0, train_bunched=False)
        ev = evaluate_inside_out(clf, test)
        info = dataset_index(root)["params"]["size_wh"]
        resolution.append({"scale": scale, "megapixels": info[0] * info[1] * scale ** 2 / 1e6,
                           "px_per_mm": 3.0 * scale, "patch_accuracy": ev["patch_accuracy"],
                           "sock_accuracy": ev["sock_accuracy"]})
        log.info("resolution %.2f: %s", scale, resolution[-1])
    _plot_resolution(resolution, out_dir / "classify_resolution.png")

    # timing with the classifiers trained on split 0, on a 1280x960 one-sock frame
    clf, _ = train_classifiers(*split_by_pair(samples, rng=np.random.default_rng([0, 0]))[:2],
                               params=params, seed=0)
    rgb, gt = next(iter(load_dataset(root, subset="paper")))
    timing = _timing(params, clf, rgb, gt)
    lbp_speedup = timing["lbp_speedup_vs_skimage"]
    lbp_speed = None
    try:
        from bench.lbp_speed import measure as lbp_speed_measure
    except ImportError:     # the daemon engineer's side-by-side measure is not there yet
        lbp_speed_measure = None
    if lbp_speed_measure is not None:
        lbp_speed = lbp_speed_measure(repeats=5 if quick else 21)
        lbp_speedup = lbp_speed["speedup_median"]

    # the simulator's frames (the closed loop's domain): the data-set-only classifiers of split 0
    # and the shipped models (trained with simulator frames added, `sockd train`)
    from daemon.perception.classify.classifiers import SockClassifiers

    n_sim = 3 if quick else 8
    sim = {"dataset_only_split0": sim_renders(clf, n_renders=n_sim)}
    try:
        shipped = SockClassifiers.load()
    except (FileNotFoundError, ValueError) as err:
        sim["shipped"] = {"skipped": f"shipped models do not load: {err}"}
    else:
        sim["shipped"] = sim_renders(shipped, n_renders=n_sim)
        sim["shipped"]["models"] = {k: shipped.info.get(k, {}).get("data") for k in ("inside_out", "bunched")}
    real = (real_photos(shipped, out_image=out_dir / "classify_real.jpg") if "skipped" not in sim["shipped"]
            else {"skipped": "shipped models do not load"})

    result = {
        "data": {"kind": "synthetic", "root": str(root), "n_socks": n_socks,
                 "n_images": len({s.image for s in samples}),
                 "generator": dataset_index(root)["generator_version"],
                 "features_on": "ground-truth sock masks", "splits": n_splits,
                 "split": {"by": "pair (mates on one side)", "shares_train_tune_test": list(SPLIT_SHARES),
                           "train": "SVMs; C and gamma by 3-fold CV grouped by pair",
                           "tune": "evidence gate distance and sock calibration",
                           "test": "every figure reported here"}, "quick": quick},
        "feature_params": params.to_json(),
        "table1_cv": {"C": "grouped 3-fold CV over (0.1, 1, 10) on the training half",
                      "gamma": "x1 the data scale (rbf, chi2: 1 / median distance; poly: 1 / D); "
                               "the shipped LBP + chi2 row also searches gamma x(0.5, 2)",
                      "train_patches_per_image": TRAIN_PATCHES_PER_SOCK},
        "table1": {f: {k: {"mean": v["mean"], "std": v["std"]} for k, v in d.items()}
                   for f, d in table1.items()},
        "table1_splits": {f: {k: v["splits"] for k, v in d.items()} for f, d in table1.items()},
        "paper_table1": PAPER_TABLE1,
        "per_sock_inside_out": per_sock_summary(per_sock),
        "bunched": bunched_summary(bunched),
        "paper_table3": PAPER_TABLE3,
        "resolution": resolution,
        "timing": timing,
        "lbp_speed": lbp_speed,
        "lbp_speedup_vs_skimage": lbp_speedup,
        "sim_renders": sim,
        "real_photos": real,
        "wall_s": time.perf_counter() - t_start,
    }
    (out_dir / "classify.json").write_text(json.dumps(result, indent=2) + "\n")
    if not quick:
        # the full set with the world's current defaults is the calibration's check
        from sim.world.difficulty import DEFAULT_DIFFICULTY
        record_calibration(out_dir, {
            "knobs_changed": {}, "note": "bench/classify.py on the full paper set with the "
            "world's defaults at that time (Table I, 5 splits)",
            "defaults": DEFAULT_DIFFICULTY.to_json(),
            "data": {**result["data"], "flat_images": int(sum(s.flat for s in samples))},
            "baselines": {f"{f}.{k}": v["mean"] for f, d in result["table1"].items()
                          for k, v in d.items()}})
    return result


CALIBRATION_JSON = "calibration_inside_out.json"
CALIBRATION_TARGETS = {"mr8.linear": 0.85, "lbp.linear": 0.94}


def record_calibration(out_dir: Path, entry: dict) -> dict:
    """Append one calibration measurement (knobs tried, baselines) to the calibration file."""
    path = Path(out_dir) / CALIBRATION_JSON
    doc = json.loads(path.read_text()) if path.exists() else {
        "what": "inside-out calibration of the synthetic world: patch-level baselines of MR8 + "
                "linear SVM and LBP + linear SVM (targets from the paper's set-up) for world "
                "difficulty knobs tried; data = synthetic sets made with those knobs",
        "targets": CALIBRATION_TARGETS, "entries": []}
    doc["entries"].append(entry)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2) + "\n")
    return doc


def calibration_probe(knobs: dict, *, out_dir: Path, n_socks: int = 30, seed: int = 5,
                      data_root: Path = Path("data"), n_splits: int = 2) -> dict:
    """Make a small paper-shaped set with ``knobs`` changed from the defaults, measure the
    baselines on its flat socks, and record the result."""
    from dataclasses import replace

    from daemon.perception.texture.features import FeatureParams
    from sim.world.dataset import GENERATOR_VERSION, make_dataset
    from sim.world.difficulty import DEFAULT_DIFFICULTY

    knobs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in knobs.items()}
    difficulty = replace(DEFAULT_DIFFICULTY, **knobs)
    tag = difficulty.digest()[:10]
    root = Path(data_root) / f"calibration_{n_socks}_{seed}_{tag}"
    if not (root / "manifest.json").exists():
        make_dataset(root, n_socks=n_socks, seed=seed, difficulty=difficulty, pairing_set=False,
                     n_piles=0, workers=2)
    params = FeatureParams()
    textons = dataset_textons(root, params=params, n_images=40)
    samples = load_samples(root, params=params, textons=textons)
    flat = [s for s in samples if s.flat]
    res = baselines(flat, n_splits=n_splits, kernels=("linear", "chi2"))
    entry = {"knobs_changed": {k: list(v) if isinstance(v, tuple) else v for k, v in knobs.items()},
             "data": {"kind": "synthetic", "root": str(root), "n_socks": n_socks, "seed": seed,
                      "generator": GENERATOR_VERSION, "flat_images": len(flat), "splits": n_splits},
             "baselines": {f"{f}.{k}": v["mean"] for f, d in res.items() for k, v in d.items()}}
    if len(samples) > len(flat):   # Table III with the shipped pipeline on the same splits
        from daemon.training.classify import evaluate_bunched, split_by_pair, train_classifiers

        rows = []
        for split in range(n_splits):
            train, tune, test = split_by_pair(samples, rng=np.random.default_rng([0, split]))
            clf, _ = train_classifiers(train, tune, params=params, seed=split)
            rows.append(evaluate_bunched(clf, test))
        entry["bunched"] = {k: float(np.mean([r[k] for r in rows])) for k in ("bunched", "non_bunched")}
    record_calibration(out_dir, entry)
    return entry


def linear_probe(knobs: dict, *, out_dir: Path, n_socks: int = 100, seed: int = 0,
                 data_root: Path = Path("data"), n_splits: int = 5, note: str = "") -> dict:
    """The calibration's check on the full set: the paper set of ``n_socks`` socks (the default
    800-image set's own images: same seeds) with ``knobs`` changed, its flat socks only (the ones
    Table I measures), MR8 and LBP with the linear kernel only, ``n_splits`` splits as Table I;
    recorded in the calibration file. About 10 min of one core for 100 socks."""
    from dataclasses import replace

    from daemon.perception.texture.features import FeatureParams
    from sim.world.dataset import GENERATOR_VERSION, make_dataset
    from sim.world.difficulty import DEFAULT_DIFFICULTY

    knobs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in knobs.items()}
    difficulty = replace(DEFAULT_DIFFICULTY, **knobs)
    tag = difficulty.digest()[:10]
    root = Path(data_root) / f"probe_flat_{n_socks}_{seed}_{tag}"
    manifest = root / "manifest.json"
    if not (manifest.exists() and json.loads(manifest.read_text())["generator_version"] == GENERATOR_VERSION):
        make_dataset(root, n_socks=n_socks, seed=seed, difficulty=difficulty, pairing_set=False,
                     n_piles=0, workers=1, paper_modes=FLAT_MODES)
    t0, c0 = time.perf_counter(), time.process_time()
    params = FeatureParams()
    textons = dataset_textons(root, params=params, n_images=120)
    samples = load_samples(root, params=params, textons=textons)
    res = baselines(samples, n_splits=n_splits, kernels=("linear",))
    entry = {"knobs_changed": {k: list(v) if isinstance(v, tuple) else v for k, v in knobs.items()},
             "note": note or "linear_probe: the full set's flat images, linear kernels only",
             "data": {"kind": "synthetic", "root": str(root), "n_socks": n_socks, "seed": seed,
                      "generator": GENERATOR_VERSION, "flat_images": len(samples),
                      "splits": n_splits, "same_images_as_full_set": True},
             "baselines": {f"{f}.{k}": v["mean"] for f, d in res.items() for k, v in d.items()},
             "baselines_std": {f"{f}.{k}": v["std"] for f, d in res.items() for k, v in d.items()},
             "features_and_svm_wall_s": time.perf_counter() - t0,
             "features_and_svm_cpu_s": time.process_time() - c0}
    record_calibration(out_dir, entry)
    return entry


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="inside-out calibration probe of the world's knobs")
    parser.add_argument("--knobs", help="JSON dict of WorldDifficulty knobs to change")
    parser.add_argument("--inside-out", action="store_true",
                        help="only the shipped pipeline on splits by pair and the real photographs "
                             "(classify_inside_out.json)")
    parser.add_argument("--splits", type=int, default=5, help="splits by pair for --inside-out")
    parser.add_argument("--socks", type=int, default=None,
                        help="socks in the probe set (default 30; 100 with --only-linear)")
    parser.add_argument("--only-linear", action="store_true",
                        help="the full set's flat images, MR8 and LBP with linear kernels, 5 splits")
    parser.add_argument("--note", default="")
    parser.add_argument("--out", type=Path, default=Path("bench/out"))
    a = parser.parse_args()
    logging.basicConfig(level=logging.INFO)
    if a.inside_out:
        result = inside_out_by_pair(a.out, n_splits=a.splits)
        result = {k: v for k, v in result.items() if k != "real_photos"} | {
            "real_photos": result["real_photos"].get("summary", result["real_photos"])}
    elif a.knobs is None:
        parser.error("--knobs is required (or --inside-out)")
    elif a.only_linear:
        result = linear_probe(json.loads(a.knobs), out_dir=a.out, n_socks=a.socks or 100, note=a.note)
    else:
        result = calibration_probe(json.loads(a.knobs), out_dir=a.out, n_socks=a.socks or 30)
    print(json.dumps(result, indent=2))
