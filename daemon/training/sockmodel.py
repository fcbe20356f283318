"""Training of the landmark patch detectors (called by ``sockd train``; pure apart from tqdm).

``train_landmark_detectors(samples, *, rng) -> LandmarkDetectors``: patches of every sample are
labelled from the world's ground truth (micro-texture labels 1 other / 2 opening / 3 heel / 4 toe,
side map 1 outside / 2 inside), class-balanced, and each detector is a chi-squared SVM whose
probability is calibrated by a Platt sigmoid on held-out socks.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Iterable

import numpy as np

from daemon.perception.classify.svm import SvmModel
from daemon.perception.segment.core import region_from_mask
from daemon.perception.sockmodel import detect as det
from daemon.perception.texture.distance import chi2_distances

OTHER, OPENING, HEEL, TOE = 1, 2, 3, 4
#: pool of the heel up / down classifier: one row of ``heel_side_features`` per heel sample
HEEL_SIDE_POOL = "sock:heel_side"
HEEL_SIDE_JITTERS = 3
HEEL_SIDE_JITTER_MM = 4.0
SIDE_INSIDE = 2
_CONTOUR_CLASS = {"opening": OPENING, "heel": HEEL, "toe": TOE, "generic": OTHER}


@dataclass(frozen=True)
class LandmarkSample:
    """One sock with its ground truth, in image pixels.

    Attributes
    ----------
    rgb : (H, W, 3) uint8; mask : (H, W) bool; labels, side : (H, W) uint8 (world label maps)
    mode : "sideways" | "heel_up" | "heel_down" | "bunched"; px_per_mm : float; sock_id : int
    landmarks_px : the annotated landmarks, name -> (2,) float64 (None: unknown; the heel up /
        down classifier then skips the sample)
    """

    rgb: np.ndarray
    mask: np.ndarray
    labels: np.ndarray
    side: np.ndarray
    mode: str
    px_per_mm: float
    sock_id: int
    landmarks_px: dict[str, np.ndarray] | None = None


def configuration_of(mode: str) -> str:
    """Detector configuration of a world mode: sideways / heel / bunched."""
    return {"sideways": "sideways", "heel_up": "heel", "heel_down": "heel",
            "bunched": "bunched"}[mode]


def _majority_label(labels: np.ndarray, mask: np.ndarray, centres: np.ndarray,
                    radius_px: float) -> np.ndarray:
    off = det._disk_offsets(radius_px)
    h, w = mask.shape
    x = np.clip(np.round(centres[:, 0]).astype(int)[:, None] + off[None, :, 0], 0, w - 1)
    y = np.clip(np.round(centres[:, 1]).astype(int)[:, None] + off[None, :, 1], 0, h - 1)
    lab = np.where(mask[y, x], labels[y, x], 0).astype(np.intp)
    counts = np.stack([(lab == v).sum(axis=1) for v in range(5)], axis=1)
    counts[:, 0] = 0
    return np.argmax(counts, axis=1)


def sample_patches(sample: LandmarkSample, *, patches: det.PatchSettings = det.DEFAULT_PATCHES
                   ) -> dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]:
    """Features and binary targets of one sample's patches, per detector configuration.

    Returns
    -------
    "contour:<config>" / "interior:<config>" -> (features (P, D), {detector: (P,) bool})
    """
    ppm = sample.px_per_mm
    config = configuration_of(sample.mode)
    crop = det.patch_crop(sample.rgb, sample.mask, px_per_mm=ppm, patches=patches)
    out = {}
    if config in det.CONTOUR_DETECTORS:
        centres = det.contour_centres(region_from_mask(sample.mask).contour_px, px_per_mm=ppm, patches=patches)
        feats = det.contour_features(crop, centres, px_per_mm=ppm, patches=patches)
        lab = _majority_label(sample.labels, sample.mask, centres, 3.0 * ppm)
        out[f"contour:{config}"] = (feats, {d: lab == _CONTOUR_CLASS[d]
                                            for d in det.CONTOUR_DETECTORS[config]})
    if config in det.INTERIOR_DETECTORS:
        centres = det.interior_centres(sample.mask, px_per_mm=ppm, patches=patches)
        if len(centres):
            feats = det.interior_features(crop, centres, px_per_mm=ppm, patches=patches)
            ix, iy = np.round(centres[:, 0]).astype(int), np.round(centres[:, 1]).astype(int)
            lab, side = sample.labels[iy, ix], sample.side[iy, ix]
            if config == "bunched":
                targets = {"inside": side == SIDE_INSIDE, "opening": lab == OPENING}
            else:
                targets = {"heel_visible": lab == HEEL}
            out[f"interior:{config}"] = (feats, targets)
    if config == "heel" and sample.landmarks_px is not None:
        out[HEEL_SIDE_POOL] = (heel_side_rows(sample, crop, patches=patches),
                               {"heel_up": np.full(1 + HEEL_SIDE_JITTERS, sample.mode == "heel_up")})
    return out


def heel_side_rows(sample: LandmarkSample, crop: det.SockCrop, *,
                   patches: det.PatchSettings = det.DEFAULT_PATCHES) -> np.ndarray:
    """Heel up / down features of a heel sample at its annotated opening and toe, and at
    ``HEEL_SIDE_JITTERS`` copies moved by ``HEEL_SIDE_JITTER_MM`` (a fitted model's landmarks
    are a few millimetres off; fixed seed per sock, so the rows are reproducible)."""
    rng = np.random.default_rng([sample.sock_id, len(sample.mode)])
    o, t = sample.landmarks_px["opening"], sample.landmarks_px["toe"]
    sd = HEEL_SIDE_JITTER_MM * sample.px_per_mm
    rows = [det.heel_side_features(crop, o, t, px_per_mm=sample.px_per_mm, patches=patches)]
    for _ in range(HEEL_SIDE_JITTERS):
        rows.append(det.heel_side_features(crop, o + rng.normal(0, sd, 2), t + rng.normal(0, sd, 2),
                                           px_per_mm=sample.px_per_mm, patches=patches))
    return np.array(rows)


def fit_probability_svm(features: np.ndarray, targets: np.ndarray, groups: np.ndarray, *,
                        rng: np.random.Generator, c: float = 10.0,
                        calibration_share: float = 0.25) -> SvmModel:
    """Chi-squared SVM on 1 - calibration_share of the groups, Platt sigmoid on the rest.

    Parameters
    ----------
    features : (N, D) non-negative; targets : (N,) bool, both classes present
    groups : (N,) int sock ids (calibration socks are held out whole)
    """
    from sklearn.linear_model import LogisticRegression
    from sklearn.svm import SVC

    targets = np.asarray(targets, dtype=bool)
    if targets.all() or not targets.any():
        raise ValueError(f"a detector needs positive and negative patches, got {int(targets.sum())} "
                         f"positive of {len(targets)}")
    ids = np.unique(groups)
    cal_ids = rng.choice(ids, size=max(1, int(round(calibration_share * len(ids)))), replace=False)
    cal = np.isin(groups, cal_ids)
    if targets[~cal].all() or not targets[~cal].any():
        cal = np.zeros(len(targets), bool)
        cal[rng.random(len(targets)) < calibration_share] = True
    tr = ~cal
    pairs = rng.integers(0, tr.sum(), size=(400, 2))
    xt = features[tr]
    mean_d = float(np.mean(chi2_distances(xt[pairs[:, 0]], xt[pairs[:, 1]]).diagonal()))
    gamma = 1.0 / max(mean_d, 1e-6)
    kernel = np.exp(-gamma * chi2_distances(xt))
    svc = SVC(kernel="precomputed", C=c, class_weight="balanced")
    svc.fit(kernel, targets[tr].astype(int))
    raw = SvmModel(kernel="chi2", support_vectors=xt[svc.support_],
                   dual_coef=svc.dual_coef_[0].astype(np.float64),
                   intercept=float(svc.intercept_[0]), gamma=gamma, C=c, platt_a=1.0, platt_b=0.0)
    f_cal = raw.decision_function(features[cal] if cal.any() else xt)
    y_cal = targets[cal] if cal.any() else targets[tr]
    a, b = 0.0, 0.0
    if not (y_cal.all() or not y_cal.any()):
        lr = LogisticRegression(C=100.0).fit(f_cal[:, None], y_cal.astype(int))
        a, b = float(lr.coef_[0, 0]), float(lr.intercept_[0])
    if a <= 0.0:
        # too few calibration socks to say which way the decision runs (a falling sigmoid is
        # never right): calibrate on the training patches' decisions instead
        f_tr = raw.decision_function(xt)
        lr = LogisticRegression(C=100.0).fit(f_tr[:, None], targets[tr].astype(int))
        a, b = max(float(lr.coef_[0, 0]), 1e-3), float(lr.intercept_[0])
    return replace(raw, platt_a=a, platt_b=b)


PatchPools = dict[str, list[tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]]]


def collect_patches(samples: Iterable[LandmarkSample], *,
                    patches: det.PatchSettings = det.DEFAULT_PATCHES,
                    progress: bool = False) -> PatchPools:
    """Labelled patch features of every sample, grouped by detector family.

    Returns
    -------
    "contour:<config>" / "interior:<config>" -> list of (features (P, D), {detector: (P,) bool},
    sock ids (P,)), one entry per sample
    """
    pools: PatchPools = {}
    it = samples
    if progress:
        from tqdm import tqdm
        it = tqdm(samples, desc="landmark patches", unit="sock")
    for sample in it:
        for key, (feats, targets) in sample_patches(sample, patches=patches).items():
            pools.setdefault(key, []).append((feats, targets, np.full(len(feats), sample.sock_id)))
    return pools


def train_from_patches(pools: PatchPools, *, rng: np.random.Generator | int,
                       max_positives: int = 400, max_negatives: int = 800,
                       patches: det.PatchSettings = det.DEFAULT_PATCHES) -> det.LandmarkDetectors:
    """Train every detector from :func:`collect_patches` pools (class-balanced subsamples)."""
    rng = np.random.default_rng(rng)
    if not pools:
        raise ValueError("no training patches: need at least one sample")
    svms, meta = {}, {"detectors": {}}
    heel_side = None
    for key, parts in sorted(pools.items()):
        if key == HEEL_SIDE_POOL:
            heel_side, meta["heel_side"] = train_heel_side(parts, rng=rng)
            continue
        _, config = key.split(":")
        feats = np.vstack([p[0] for p in parts])
        groups = np.concatenate([p[2] for p in parts])
        for name in parts[0][1]:
            y = np.concatenate([p[1][name] for p in parts])
            pos, neg = np.flatnonzero(y), np.flatnonzero(~y)
            if len(pos) < 5 or len(neg) < 5:
                raise ValueError(f"detector {config}.{name}: need >= 5 positive and negative "
                                 f"patches, got {len(pos)} / {len(neg)}")
            pos = rng.choice(pos, size=min(len(pos), max_positives), replace=False)
            neg = rng.choice(neg, size=min(len(neg), max_negatives), replace=False)
            idx = np.concatenate([pos, neg])
            svm = fit_probability_svm(feats[idx], y[idx], groups[idx], rng=rng)
            svms[f"{config}.{name}"] = svm
            meta["detectors"][f"{config}.{name}"] = {"n_positive": int(len(pos)),
                                                     "n_negative": int(len(neg)),
                                                     "n_support": int(len(svm.dual_coef))}
    meta["n_socks"] = int(len(np.unique(np.concatenate(
        [p[2] for parts in pools.values() for p in parts]))))
    return det.LandmarkDetectors(svms, patches=patches, meta=meta, heel_side=heel_side)


def train_heel_side(parts: list, *, rng: np.random.Generator):
    """The heel up / down classifier: a linear SVM (grouped CV for C, Platt probabilities) on
    :func:`sockmodel_detect.heel_side_features` of the training heel samples, True = heel up.

    Returns (SvmModel or None when a class is missing or too few socks, training info).
    """
    from daemon.perception.classify.svm import train_svm

    X = np.vstack([p[0] for p in parts])
    y = np.concatenate([p[1]["heel_up"] for p in parts]).astype(bool)
    groups = np.concatenate([p[2] for p in parts])
    n_socks = len(np.unique(groups))
    info = {"n_samples": int(len(y)), "n_heel_up": int(y.sum()), "n_socks": int(n_socks),
            "features": list(det.HEEL_SIDE_FEATURES)}
    if y.all() or not y.any() or n_socks < 6:
        info["skipped"] = "needs heel up and heel down samples of at least 6 socks"
        return None, info
    model, cv = train_svm(X, y, groups, kernel="linear", C_grid=(0.1, 1.0, 10.0),
                          n_folds=3, seed=int(rng.integers(1 << 31)), balanced=True)
    info.update(cv_accuracy=round(float(cv["cv_accuracy"]), 4), C=float(cv["best"]["C"]))
    return model, info


def train_landmark_detectors(samples: Iterable[LandmarkSample], *, rng: np.random.Generator | int,
                             max_positives: int = 400, max_negatives: int = 800,
                             patches: det.PatchSettings = det.DEFAULT_PATCHES,
                             progress: bool = False) -> det.LandmarkDetectors:
    """Train every landmark detector from ground-truth samples (what ``sockd train`` calls).

    Parameters
    ----------
    samples : LandmarkSample of all modes (socks of the training split only); any iterable, read
        once (a generator keeps memory small)
    rng : numpy Generator or seed (subsampling, calibration split)
    max_positives / max_negatives : class-balanced subsample per detector (SVM training is
        quadratic in the patches)
    progress : show a tqdm bar over the samples

    Returns
    -------
    LandmarkDetectors with the detectors of every configuration seen in the samples; save them
    with ``.save(models_dir)``
    """
    pools = collect_patches(samples, patches=patches, progress=progress)
    return train_from_patches(pools, rng=rng, max_positives=max_positives,
                              max_negatives=max_negatives, patches=patches)


def samples_from_ground_truth(rgb: np.ndarray, truth: dict) -> list[LandmarkSample]:
    """The socks of one world image as samples (``truth`` from ``sim.world.read_ground_truth``
    with its maps: ``instances``, ``labels``, ``side``; and its ``socks`` list)."""
    for key in ("instances", "labels", "side", "socks", "px_per_mm"):
        if key not in truth:
            raise ValueError(f"ground truth needs {key!r} (load it with its maps), has {sorted(truth)}")
    out = []
    for sock in truth["socks"]:
        mask = truth["instances"] == sock["instance"]
        if not mask.any():
            continue
        marks = {name: np.asarray(lm["px"], dtype=np.float64)
                 for name, lm in sock.get("landmarks", {}).items()}
        out.append(LandmarkSample(rgb, mask, truth["labels"], truth["side"], sock["mode"],
                                  float(truth["px_per_mm"]), int(sock["sock_id"]),
                                  marks if {"opening", "toe"} <= set(marks) else None))
    return out
