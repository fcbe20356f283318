"""Table II of the paper: landmark accuracy of the global sock model, and the time to fit a sock.

For each configuration (side, heel up/down, bunched) and landmark (opening, heel, toe):

* qualitative: the prediction's 1 mm neighbourhood contains the right micro-texture label;
* quantitative: the distance (cm) from the prediction to the annotated landmark;

mean and std over 5 random splits by pair (mates always on one side), for four methods: appearance only (the
centre of the maximally responding patch), contour only (beta = 1), model known (the mode given,
orientation and parity not) and model unknown (side and heel up/down models fitted together on
non-bunched socks, the best cost wins). Data: the synthetic 800-image set (our sock generator,
``daemon.training.datasets.paper_dataset()``), ground-truth masks. The pairs are split once into
*tuning* pairs, on which every fit setting is chosen, and *report* pairs (``REPORT_PAIRS``), which
no choice looked at: each split trains the detectors on a random half of the tuning pairs and
scores the report pairs (``score_on="tuning"`` scores the tuning pairs the detectors did not see,
for choosing settings). Also: the fit time per sock, model unknown, all
initialisations (p50 / p95, wall clock on this machine, detector responses included), and on the
real photographs (``../shared/real-socks/dev/socks-*``) the side-view fits as overlay PNGs.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

import cv2
import numpy as np

from bench.common import REAL_PHOTOS_DIR, load_real_photo

log = logging.getLogger("sockd.bench.landmarks")

CONFIGS = {"sideways": "side", "heel_up": "heel_up_down", "heel_down": "heel_up_down",
           "bunched": "bunched"}
TABLE_LANDMARKS = {"side": ("opening", "heel", "toe"), "heel_up_down": ("opening", "toe"),
                   "bunched": ("opening",)}
METHODS = ("appearance", "contour", "model_known", "model_unknown")
#: the paper's Table II, model-known column (qualitative, fractions), as quoted in issue 4
PAPER_MODEL_KNOWN = {"side": {"opening": 0.980, "heel": 0.858, "toe": 1.000},
                     "heel_up_down": {"opening": 0.947, "toe": 0.970},
                     "bunched": {"opening": 0.730}}
LABEL_OF = {"opening": 2, "heel": 3, "toe": 4}
#: pairs of the 100-sock set whose two socks no fit setting was ever tuned on: the settings up
#: to world 1.6 were chosen on the 59 socks that the earlier by-sock splits (seeds 1000-1004,
#: 10 test socks each) never tested, and these are the pairs whose both socks were test socks
#: there. Every other pair is a tuning pair.
REPORT_PAIRS = (6, 7, 9, 24, 29, 31, 49)


def pair_split(pair_ids, *, rng: np.random.Generator, score_on: str = "report"):
    """One split by pair: (training pairs, scored pairs).

    The detectors train on a random half of the tuning pairs; ``score_on="report"`` scores every
    report pair in the set, ``"tuning"`` the tuning pairs left out of training.
    """
    if score_on not in ("report", "tuning"):
        raise ValueError(f"score_on must be 'report' or 'tuning', got {score_on!r}")
    pair_ids = sorted(set(int(p) for p in pair_ids))
    tuning = np.array([p for p in pair_ids if p not in REPORT_PAIRS])
    if len(tuning) < 2:
        raise ValueError(f"need at least 2 tuning pairs to train and score, got {len(tuning)}")
    shuffled = rng.permutation(tuning)
    train = set(shuffled[:len(tuning) // 2].tolist())
    scored = ({p for p in pair_ids if p in REPORT_PAIRS} if score_on == "report"
              else set(shuffled[len(tuning) // 2:].tolist()))
    return train, scored


def qualitative_hit(labels: np.ndarray, mask: np.ndarray, point_px, name: str, *,
                    radius_px: float) -> bool:
    """True when the sock's label map within ``radius_px`` of the point holds ``name``'s label."""
    h, w = labels.shape
    x, y = float(point_px[0]), float(point_px[1])
    r = int(np.ceil(radius_px))
    x0, x1 = max(0, int(np.floor(x)) - r), min(w, int(np.floor(x)) + r + 2)
    y0, y1 = max(0, int(np.floor(y)) - r), min(h, int(np.floor(y)) + r + 2)
    if x0 >= x1 or y0 >= y1:
        return False
    yy, xx = np.mgrid[y0:y1, x0:x1]
    near = (xx - x) ** 2 + (yy - y) ** 2 <= radius_px ** 2
    return bool(np.any((labels[y0:y1, x0:x1] == LABEL_OF[name]) & mask[y0:y1, x0:x1] & near))


def appearance_landmarks(patch_responses: dict, *, mode: str) -> dict:
    """Appearance only: the centre of the maximally responding patch of each landmark detector
    (``patch_responses``: the fit's raw responses, ``SockObservation.patches``)."""
    from daemon.training.sockmodel import configuration_of

    config = configuration_of(mode)
    out = {}
    for name in ("opening", "heel", "toe"):
        key = f"{config}.{name}"
        if key in patch_responses and len(patch_responses[key][1]):
            centres, p = patch_responses[key]
            out[name] = centres[int(np.argmax(p))]
    return out




def _evaluate_image(fitter, shape_fitter, rgb, sample, truth_sock, *, need_contour: bool):
    """Predictions of every method for one sock: method -> {landmark: (x, y) or None}."""
    from daemon.perception.sockmodel.model import CannotFit, region_from_mask

    region = region_from_mask(sample.mask)
    ppm = sample.px_per_mm
    mode = sample.mode
    preds: dict[str, dict] = {m: {} for m in METHODS}
    timing = None
    try:
        if mode == "bunched":
            c0 = time.process_time()
            fits, obs = fitter.fit_models(rgb, region, px_per_mm=ppm, mode="bunched")
            preds["bunched_cpu_ms"] = (time.process_time() - c0) * 1e3
            preds["appearance"] = appearance_landmarks(obs.patches, mode=mode)
            best = fitter.choose_fit(fits, region, model="bunched")
            preds["model_known"] = dict(best.landmarks_px) if best else {}
            preds["model_unknown"] = preds["model_known"]
        else:
            t0, c0 = time.perf_counter(), time.process_time()
            fits, obs = fitter.fit_models(rgb, region, px_per_mm=ppm, mode=None)
            sock_fit = fitter.to_sock_fit(fits, obs, rgb, region, mode=None)
            timing = ((time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3)
            preds["appearance"] = appearance_landmarks(obs.patches, mode=mode)
            known = fitter.choose_fit(fits, region, model="side" if mode == "sideways" else "heel")
            preds["model_known"] = dict(known.landmarks_px) if known else {}
            preds["model_unknown"] = ({n: np.array(l.px) for n, l in sock_fit.landmarks.items()}
                                      if sock_fit.ok else {})
            preds["mode_unknown"] = sock_fit.mode
            if known is not None and mode != "sideways":
                # heel up or down when the model (a flat tube) is known, the face is not
                preds["heel_side"] = fitter.heel_up_or_down(obs, known)
        if need_contour:
            cfits, _ = shape_fitter.fit_models(rgb, region, px_per_mm=ppm,
                                               mode="bunched" if mode == "bunched" else mode)
            best = shape_fitter.choose_fit(cfits, region,
                                           model={"sideways": "side", "bunched": "bunched"}.get(mode, "heel"))
            preds["contour"] = dict(best.landmarks_px) if best else {}
    except CannotFit as exc:
        log.warning("sock %s %s cannot be fitted: %s", sample.sock_id, mode, exc)
    return preds, timing


def _score(preds, sample, truth_sock):
    """(config, landmark, method) -> (hit, cm) for one sock."""
    config = CONFIGS[sample.mode]
    ppm = sample.px_per_mm
    out = {}
    for name in TABLE_LANDMARKS[config]:
        gt = np.array(truth_sock["landmarks"][name]["px"])
        for method in METHODS:
            p = preds.get(method, {}).get(name)
            if p is None:
                out[(config, name, method)] = (False, np.nan)
                continue
            hit = qualitative_hit(sample.labels, sample.mask, p, name, radius_px=1.0 * ppm)
            out[(config, name, method)] = (hit, float(np.linalg.norm(np.asarray(p) - gt)) / ppm / 10)
    return out


def toe_end_right(toe_px, label: dict) -> bool | None:
    """Whether a fitted toe lies nearer the labelled toe than the labelled opening (None when the
    label lacks either end or the sock runs off the photo); all in the label's pixels."""
    if label.get("truncated") or label.get("toe_px") is None or label.get("opening_px") is None:
        return None
    toe = np.asarray(toe_px, dtype=np.float64)
    return bool(np.linalg.norm(toe - label["toe_px"]) < np.linalg.norm(toe - label["opening_px"]))


def _overlay_real(fitter, out_dir: Path, real_dir: Path) -> dict:
    """Fit the side-view real photographs; write small overlay PNGs; say where the toe is and,
    against ``daemon/training/real_labels.json``, whether it is the right end (per half of the split)."""
    from daemon.perception.segment.core import segment_socks
    from daemon.perception.segment.options import SegmentOptions
    from daemon.training.real_data import SPLIT_NAME, load_labels

    labels = load_labels()
    toe_end = {split: {"photos": 0, "fitted": 0, "scored": 0, "right": 0}
               for split in ("tune", "check")}
    results = []
    for path in sorted(real_dir.glob("socks-*.jpg")):
        rgb, scale = load_real_photo(path, long_side_px=1000)
        # assumed scale: these children's socks are ~19 cm long and span ~3300 px of the
        # 4000 px side, ~16 px/mm there (the photographs carry no calibration)
        px_per_mm = 16.0 * scale
        regions = segment_socks(rgb, px_per_mm=px_per_mm, options=SegmentOptions(background="auto"))
        entry = {"image": path.name, "px_per_mm_assumed": round(px_per_mm, 3),
                 "n_regions": len(regions)}
        canvas = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
        if regions:
            region = max(regions, key=lambda r: r.area_px)
            fit = fitter.fit(rgb, region, px_per_mm=px_per_mm, mode="sideways")
            entry.update(ok=fit.ok, reason=fit.reason)
            cv2.drawContours(canvas, [np.round(region.contour_px).astype(np.int32)], -1,
                             (255, 255, 255), 1)
            if fit.ok:
                cv2.polylines(canvas, [np.round(fit.polygon_px).astype(np.int32)], True,
                              (0, 255, 255), 2)
                colours = {"opening": (255, 0, 0), "heel": (0, 200, 0), "toe": (0, 0, 255)}
                for name, lm in fit.landmarks.items():
                    p = tuple(int(round(v)) for v in lm.px)
                    cv2.circle(canvas, p, 9, colours[name], -1)
                    cv2.putText(canvas, name, (p[0] + 10, p[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.7,
                                colours[name], 2)
                toe = np.array(fit.landmarks["toe"].px)
                centre = region.contour_px.mean(axis=0)
                d = toe - centre
                side = ("right" if d[0] > 0 else "left") if abs(d[0]) >= abs(d[1]) else \
                    ("bottom" if d[1] > 0 else "top")
                entry.update(toe_px=[round(float(v), 1) for v in toe], toe_end=side,
                             landmarks={n: [round(float(v), 1) for v in l.px]
                                        for n, l in fit.landmarks.items()})
        label = labels.get(f"{real_dir.name}/{path.name}")
        if label is not None:
            count = toe_end[label["split"]]
            count["photos"] += 1
            right = None
            if entry.get("toe_px") is not None and len(label["socks"]) == 1:
                count["fitted"] += 1
                right = toe_end_right(np.array(entry["toe_px"]) / scale, label["socks"][0])
                count["scored"] += right is not None
                count["right"] += bool(right)
            entry.update(split=label["split"], toe_end_right=right)
        thumb = cv2.resize(canvas, None, fx=0.36, fy=0.36, interpolation=cv2.INTER_AREA)
        png = out_dir / f"landmarks_real_{path.stem.replace('socks-colorful-', '')}.png"
        cv2.imwrite(str(png), thumb, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        entry["png"] = png.name
        results.append(entry)
    return {"photos": results, "toe_end": toe_end, "split": SPLIT_NAME,
            "what": "the side-view close-ups (dev/socks-*), segmented with the default options at "
                    "1000 px at an assumed scale, fitted sideways (mode known); toe end right: "
                    "the fitted toe nearer the labelled toe than the labelled opening"}


def mode_report(pairs: list[tuple[str, str | None]]) -> dict:
    """Accuracy over (true, chosen) mode pairs, per true mode, and the confusion counts."""
    if not pairs:
        return {"accuracy": None, "n": 0}
    per_mode, confusion = {}, {}
    for true in sorted({t for t, _ in pairs}):
        chosen = [c for t, c in pairs if t == true]
        per_mode[true] = {"accuracy": round(float(np.mean([c == true for c in chosen])), 4),
                          "n": len(chosen)}
        confusion[true] = {str(c): chosen.count(c) for c in sorted(set(chosen), key=str)}
    return {"accuracy": round(float(np.mean([t == c for t, c in pairs])), 4), "n": len(pairs),
            "per_true_mode": per_mode, "confusion": confusion}


def repeated_fit_cpu_ms(fitter, root: Path, *, keep, n_images: int,
                        repeats: int) -> tuple[list[float], list[float]]:
    """Least process CPU time (ms) of ``repeats`` model-unknown fits of each of the first
    ``n_images`` non-bunched socks ``keep`` accepts, and the least of as many runs of the part
    before the descent (``SockModelFitter.observe``: distance grid, patch features, detector
    responses, their grids) on the same socks, so the descent's share is the difference."""
    from daemon.perception.sockmodel.model import UNKNOWN_MODE_CONFIGURATIONS, region_from_mask

    fit_ms, observe_ms = [], []
    for rgb, sample, _ in iter_socks(root, keep=keep):
        if sample.mode == "bunched":
            continue
        limit = fitter.settings.max_work_px_per_mm
        if limit is not None and sample.px_per_mm > limit:
            continue                   # fitted on a resampled copy: observe would not match
        region = region_from_mask(sample.mask)
        best, best_observe = np.inf, np.inf
        for _ in range(repeats):
            c0 = time.process_time()
            fitter.fit(rgb, region, px_per_mm=sample.px_per_mm, mode=None)
            best = min(best, (time.process_time() - c0) * 1e3)
            c0 = time.process_time()
            fitter.observe(rgb, region, px_per_mm=sample.px_per_mm,
                           configurations=UNKNOWN_MODE_CONFIGURATIONS)
            best_observe = min(best_observe, (time.process_time() - c0) * 1e3)
        fit_ms.append(best)
        observe_ms.append(best_observe)
        if len(fit_ms) >= n_images:
            break
    return fit_ms, observe_ms


def iter_socks(root: Path, *, keep):
    """Stream ``(rgb, sample, truth_sock)`` of the paper set's socks whose id ``keep`` accepts
    (read from disk on each pass, so 800 full images never sit in memory together)."""
    import cv2 as _cv2

    from daemon.training.sockmodel import samples_from_ground_truth
    from sim.world.dataset import dataset_index, read_ground_truth

    for entry in dataset_index(root)["images"]:
        if entry["set"] != "paper" or not any(keep(s["sock_id"]) for s in entry["socks"]):
            continue
        truth = read_ground_truth(Path(root) / entry["truth"])
        rgb = _cv2.imread(truth["path"], _cv2.IMREAD_COLOR)[:, :, ::-1].copy()
        for sample, sock in zip(samples_from_ground_truth(rgb, truth), truth["socks"]):
            if keep(sample.sock_id):
                yield rgb, sample, sock


def main(out_dir: Path, *, quick: bool, data: Path | None = None,
         score_on: str = "report") -> dict:
    """Run the benchmark; ``data``: an existing paper-set folder instead of ``paper_dataset()``;
    ``score_on``: "report" (the figures to publish) or "tuning" (for choosing settings)."""
    from daemon.perception.sockmodel.model import FitSettings, SockModelFitter, with_weights
    from daemon.training.datasets import paper_dataset
    from daemon.training.sockmodel import collect_patches, train_from_patches
    from sim.world.dataset import dataset_index

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    loadavg_at_start = [round(v, 2) for v in os.getloadavg()]
    n_socks = 20 if quick else 100
    n_splits = 1 if quick else 5
    root = Path(data) if data is not None else paper_dataset(n_socks=n_socks)
    index = dataset_index(root)
    pair_of = {s["sock_id"]: s["pair_id"] for e in index["images"] if e["set"] == "paper"
               for s in e["socks"]}
    sock_ids = np.array(sorted(pair_of))
    n_images = sum(e["set"] == "paper" for e in index["images"])
    log.info("landmarks: %d socks, %d images from %s", len(sock_ids), n_images, root)
    settings = FitSettings()
    shape_fitter = SockModelFitter(None, settings=with_weights(settings, beta=1.0))
    contour_cache: dict[tuple, dict] = {}
    # patch features do not depend on the split: extract them once, train each split from them
    t0 = time.perf_counter()
    pools_by_sock: dict[int, dict] = {}
    for _, sample, _ in iter_socks(root, keep=lambda i: True):
        for key, parts in collect_patches([sample]).items():
            pools_by_sock.setdefault(sample.sock_id, {}).setdefault(key, []).extend(parts)
    log.info("patch features of every sock in %.0f s", time.perf_counter() - t0)
    per_split = []
    fit_ms, fit_cpu_ms = [], []
    mode_pairs: list[tuple[str, str | None]] = []       # (true mode, model-unknown mode)
    heel_side_pairs: list[tuple[str, str]] = []          # (true, chosen) with the heel model known
    bunched_cpu_ms: list[float] = []
    split_pairs = []
    for split in range(n_splits):
        rng = np.random.default_rng(1000 + split)
        train_pairs, scored_pairs = pair_split(set(pair_of.values()), rng=rng, score_on=score_on)
        split_pairs.append({"train": sorted(train_pairs), "scored": sorted(scored_pairs)})
        train_ids = {i for i, p in pair_of.items() if p in train_pairs}
        test_ids = {i for i, p in pair_of.items() if p in scored_pairs}
        t0 = time.perf_counter()
        pools: dict[str, list] = {}
        for sid in train_ids:
            for key, parts in pools_by_sock.get(sid, {}).items():
                pools.setdefault(key, []).extend(parts)
        detectors = train_from_patches(pools, rng=split)
        log.info("split %d: detectors trained in %.0f s", split, time.perf_counter() - t0)
        fitter = SockModelFitter(detectors, settings=settings)
        scores: dict[tuple, list] = {}
        for rgb, sample, sock in iter_socks(root, keep=lambda i: i in test_ids):
            key = (sample.sock_id, sample.mode, bool(sock["inside_out"]))
            preds, ms = _evaluate_image(fitter, shape_fitter, rgb, sample, sock,
                                        need_contour=key not in contour_cache)
            if key in contour_cache:
                preds["contour"] = contour_cache[key]
            else:
                contour_cache[key] = preds.get("contour", {})
            if ms is not None:
                fit_ms.append(ms[0])
                fit_cpu_ms.append(ms[1])
                mode_pairs.append((sample.mode, preds.get("mode_unknown")))
            if "heel_side" in preds:
                heel_side_pairs.append((sample.mode, preds["heel_side"]))
            if "bunched_cpu_ms" in preds:
                bunched_cpu_ms.append(preds["bunched_cpu_ms"])
            for k, val in _score(preds, sample, sock).items():
                scores.setdefault(k, []).append(val)
        per_split.append(scores)
        log.info("split %d done", split)
    # the load of the shared machine swings the per-fit times: the best of a few repeats of the
    # same fits (last split's detectors, its first test socks) is the steadier speed figure
    repeat_ms, observe_ms = repeated_fit_cpu_ms(fitter, root, keep=lambda i: i in test_ids,
                                    n_images=6 if quick else 12, repeats=3)
    table = {}
    for config, names in TABLE_LANDMARKS.items():
        table[config] = {}
        for name in names:
            table[config][name] = {}
            for method in METHODS:
                qual = [np.mean([h for h, _ in s[(config, name, method)]]) for s in per_split
                        if (config, name, method) in s]
                quant = [np.nanmean([c for _, c in s[(config, name, method)]]) for s in per_split
                         if (config, name, method) in s]
                table[config][name][method] = {
                    "qual_mean": round(float(np.mean(qual)), 4),
                    "qual_std": round(float(np.std(qual)), 4),
                    "quant_cm_mean": round(float(np.nanmean(quant)), 3),
                    "quant_cm_std": round(float(np.nanstd(quant)), 3)}
            table[config][name]["paper_model_known_qual"] = PAPER_MODEL_KNOWN[config].get(name)
    real_dir = REAL_PHOTOS_DIR
    if real_dir.is_dir():
        # the daemon's own detectors (daemon/models/landmarks.*): no real photo is in their data
        real = _overlay_real(SockModelFitter.load(settings=settings), out_dir, real_dir)
    else:
        real = {"skipped": f"{real_dir} not found"}
    result = {
        "data": (f"synthetic (generator {index.get('generator_version')}): {n_images} images of "
                 f"{len(sock_ids)} socks from our sock generator ({root}), ground-truth masks; "
                 f"{n_splits} random splits by pair: detectors trained on half of the tuning "
                 f"pairs, fits scored on the {score_on} pairs (8 images per sock); real: the "
                 f"side-view close-ups in ../shared/real-socks/dev (overlays, and the toe end "
                 f"against daemon/training/real_labels.json per half of the real-photo split)"),
        "quick": quick,
        "split": {"by": "pair", "scored": score_on,
                  "report_pairs": [p for p in REPORT_PAIRS if p in set(pair_of.values())],
                  "tuning_pairs": sorted(p for p in set(pair_of.values()) if p not in REPORT_PAIRS),
                  "per_split": split_pairs},
        "notes": ("Fit settings are chosen with score_on='tuning' (tuning pairs the split's "
                  "detectors did not see); report pairs are pairs neither of whose socks any "
                  "setting was tuned on (REPORT_PAIRS: those of the earlier by-sock splits' "
                  "test socks whose mate was a test sock too). model_known is each true "
                  "model's start chosen by SockModelFitter.choose_fit from the model-unknown "
                  "fit, contour the same with beta = 1; the real close-ups are fitted with "
                  "the shipped detectors"),
        "table2": table,
        "fit_ms": {"p50": round(float(np.percentile(fit_ms, 50)), 1),
                   "p95": round(float(np.percentile(fit_ms, 95)), 1),
                   "n": len(fit_ms),
                   "cpu_p50": round(float(np.percentile(fit_cpu_ms, 50)), 1),
                   "cpu_p95": round(float(np.percentile(fit_cpu_ms, 95)), 1),
                   "min_of_3_cpu_p50": round(float(np.percentile(repeat_ms, 50)), 1),
                   "min_of_3_cpu_p95": round(float(np.percentile(repeat_ms, 95)), 1),
                   "min_of_3_n": len(repeat_ms),
                   "min_of_3_observe_cpu_p50": round(float(np.percentile(observe_ms, 50)), 1),
                   "min_of_3_observe_cpu_p95": round(float(np.percentile(observe_ms, 95)), 1),
                   "what": "per non-bunched sock, model unknown (side 4 + heel up/down 2 "
                           "initialisations), detector responses included; p50/p95 wall clock "
                           "and cpu_* process CPU time, on this shared 2-core machine (see "
                           "'machine' for its load: under load the CPU time is the fairer figure); "
                           "min_of_3_cpu_*: the least CPU time of 3 repeats of each of "
                           "min_of_3_n fits of the last split's test socks; min_of_3_observe_cpu_*: "
                           "the same for the part before the descent (detector responses and "
                           "grids; model unknown observes the sideways and heel detectors)"},
        "mode_unknown_accuracy": (round(float(np.mean([t == p for t, p in mode_pairs])), 4)
                                  if mode_pairs else None),
        "fit_ms_bunched": {
            "cpu_p50": round(float(np.percentile(bunched_cpu_ms, 50)), 1) if bunched_cpu_ms else None,
            "cpu_p95": round(float(np.percentile(bunched_cpu_ms, 95)), 1) if bunched_cpu_ms else None,
            "n": len(bunched_cpu_ms),
            "what": "per bunched sock, mode known (bunched model, 10 initialisations), detector "
                    "responses included, process CPU time"},
        "mode_unknown": mode_report(mode_pairs),
        "heel_side_model_known": mode_report(heel_side_pairs),
        "real_photographs": real,
        "machine": {"cpus": os.cpu_count(), "loadavg_at_start": loadavg_at_start,
                    "loadavg_at_end": [round(v, 2) for v in os.getloadavg()]},
    }
    (out_dir / "landmarks.json").write_text(json.dumps(result, indent=2))
    return result
