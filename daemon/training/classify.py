"""Training and evaluation of the sock classifiers on a labelled data set (shared by
``sockd train`` and ``bench/classify.py``).

Data: the synthetic world's images with ground truth (``sim.world.load_dataset``). Features are
computed on the ground-truth sock mask, so the texture classifiers are measured apart from
segmentation (segmentation has its own tests). Splits are always by sock: a sock's images are
never on both sides.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable

import cv2
import numpy as np

from daemon.perception.classify.classifiers import SockClassifiers
from daemon.perception.classify.svm import train_svm
from daemon.perception.texture.features import (
    FeatureParams,
    bunched_features,
    patch_lbp_features,
    patch_texton_features,
    sock_view,
    view_mr8_samples,
)
from schemas.vocab import FLAT_MODES


@dataclass
class SockSample:
    """Features of one sock in one image."""

    image: str
    sock_id: int
    mode: str
    inside_out: bool
    lbp: np.ndarray                       # (N, 256) patch histograms
    bunched_x: np.ndarray                 # (D,) bunched-classifier features
    mr8: np.ndarray | None = None         # (N, n_textons) patch texton histograms
    extra: dict = field(default_factory=dict)

    @property
    def flat(self) -> bool:
        return self.mode in FLAT_MODES


def _scaled(rgb: np.ndarray, mask: np.ndarray, scale: float):
    if scale == 1.0:
        return rgb, mask
    size = (max(1, round(rgb.shape[1] * scale)), max(1, round(rgb.shape[0] * scale)))
    small = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
    small_mask = cv2.resize(mask.view(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
    return small, small_mask


def iter_socks(items: Iterable, *, modes=None):
    """Yield ``(rgb, mask, gt, sock_gt)`` for every sock of every image."""
    for rgb, gt in items:
        for s in gt["socks"]:
            if modes is not None and s["mode"] not in modes:
                continue
            yield rgb, gt["instances"] == s["instance"], gt, s


def learn_dataset_textons(items: Iterable, *, params: FeatureParams, n_textons: int = 256,
                          per_sock: int = 400, seed: int = 0) -> np.ndarray:
    """Texton dictionary from MR8 vectors of the given (training) socks."""
    from daemon.perception.texture.mr8 import learn_textons

    rng = np.random.default_rng(seed)
    samples = []
    for rgb, mask, gt, _ in iter_socks(items, modes=FLAT_MODES):
        view = sock_view(rgb, mask, px_per_mm=gt["px_per_mm"], params=params)
        samples.append(view_mr8_samples(view, n=per_sock, rng=rng))
    return learn_textons(np.vstack(samples), n_textons=n_textons, seed=seed)


def extract_samples(items: Iterable, *, params: FeatureParams, scale: float = 1.0,
                    textons: np.ndarray | None = None, modes=None,
                    progress: Callable[[int], None] | None = None) -> list[SockSample]:
    """Features of every sock (optionally with the image downscaled by ``scale``)."""
    out = []
    for rgb, mask, gt, s in iter_socks(items, modes=modes):
        rgb_s, mask_s = _scaled(rgb, mask, scale)
        view = sock_view(rgb_s, mask_s, px_per_mm=gt["px_per_mm"] * scale, params=params)
        lbp, _ = patch_lbp_features(view, params)
        mr8 = None
        if textons is not None and s["mode"] in FLAT_MODES:
            mr8, _ = patch_texton_features(view, textons, params)
        out.append(SockSample(image=gt["image"], sock_id=int(s["sock_id"]), mode=s["mode"],
                              inside_out=bool(s["inside_out"]), lbp=lbp,
                              bunched_x=bunched_features(view, params, patch_lbp=lbp), mr8=mr8))
        if progress:
            progress(1)
    return out


def patch_arrays(samples: list[SockSample], *, feature: str = "lbp", per_sock: int | None = None,
                 seed: int = 0):
    """Stack the patches of flat socks: X (N, D), y (N,) inside-out, groups (N,) sock id,
    owner (N,) index of the sample each patch came from."""
    rng = np.random.default_rng(seed)
    Xs, ys, gs, owner = [], [], [], []
    for i, s in enumerate(samples):
        if not s.flat:
            continue
        X = getattr(s, feature)
        if X is None or len(X) == 0:
            continue
        if per_sock is not None and len(X) > per_sock:
            X = X[np.sort(rng.choice(len(X), per_sock, replace=False))]
        Xs.append(X)
        ys.append(np.full(len(X), s.inside_out))
        gs.append(np.full(len(X), s.sock_id))
        owner.append(np.full(len(X), i))
    return np.vstack(Xs), np.concatenate(ys), np.concatenate(gs), np.concatenate(owner)


def sock_platt(oof_decision: np.ndarray, owner: np.ndarray, samples: list[SockSample]):
    """Logistic fit of a sock's label on its patches' mean out-of-fold decision: (a, b)."""
    from sklearn.linear_model import LogisticRegression

    ids = np.unique(owner)
    z = np.array([oof_decision[owner == i].mean() for i in ids])
    y = np.array([samples[i].inside_out for i in ids])
    lr = LogisticRegression(C=1.0)
    lr.fit(z[:, None], y)
    return float(lr.coef_[0, 0]), float(lr.intercept_[0])


def train_classifiers(samples: list[SockSample], *, params: FeatureParams, seed: int = 0,
                      per_sock: int = 8, reject_margin: float = 0.3, train_bunched: bool = True,
                      progress: Callable[[str], None] | None = None) -> tuple[SockClassifiers, dict]:
    """Train the shipped classifiers (inside-out: LBP + chi2; bunched: LBP + shape, chi2).

    ``train_bunched=False`` leaves the bunched SVM out (inside-out experiments on flat socks)."""
    X, y, g, owner = patch_arrays(samples, per_sock=per_sock, seed=seed)
    if progress:
        progress(f"inside-out SVM on {len(X)} patches")
    io_svm, io_cv = train_svm(X, y, g, kernel="chi2", seed=seed)
    a, b = sock_platt(io_cv["oof_decision"], owner, samples)
    info = {"inside_out": {"seed": seed, "n_patches": int(len(X)), "cv_accuracy": io_cv["cv_accuracy"],
                           "best": io_cv["best"], "n_support": int(len(io_svm.dual_coef))}}
    b_svm = None
    if train_bunched:
        Xb = np.stack([s.bunched_x for s in samples])
        yb = np.array([s.mode == "bunched" for s in samples])
        gb = np.array([s.sock_id for s in samples])
        if progress:
            progress(f"bunched SVM on {len(Xb)} socks")
        b_svm, b_cv = train_svm(Xb, yb, gb, kernel="chi2", seed=seed, balanced=True)
        info["bunched"] = {"seed": seed, "n_socks": int(len(Xb)),
                           "cv_balanced_accuracy": b_cv["cv_accuracy"], "best": b_cv["best"],
                           "n_support": int(len(b_svm.dual_coef))}
    clf = SockClassifiers(params=params, inside_out_svm=io_svm, sock_platt=(a, b),
                          reject_margin=reject_margin, bunched_svm=b_svm, info=info)
    return clf, info


def evaluate_inside_out(clf: SockClassifiers, samples: list[SockSample]) -> dict:
    """Patch and per-sock accuracy, reject rate and accuracy of the accepted decisions."""
    patch_correct, patch_total = 0, 0
    socks = []
    for s in samples:
        if not s.flat or len(s.lbp) == 0:
            continue
        d = clf.inside_out_svm.decision_function(s.lbp)
        patch_correct += int(np.sum((d > 0) == s.inside_out))
        patch_total += len(d)
        p = clf.sock_probability(d)
        socks.append((p, clf.decide(p), s.inside_out))
    ps = np.array([p for p, _, _ in socks])
    truth = np.array([t for _, _, t in socks])
    accepted = [(dec, t) for _, dec, t in socks if dec is not None]
    return {"patch_accuracy": patch_correct / max(patch_total, 1), "n_patches": patch_total,
            "sock_accuracy": float(np.mean((ps > 0.5) == truth)) if len(socks) else float("nan"),
            "n_socks": len(socks),
            "reject_rate": 1 - len(accepted) / max(len(socks), 1),
            "accepted_accuracy": float(np.mean([d == t for d, t in accepted])) if accepted else float("nan")}


def evaluate_bunched(clf: SockClassifiers, samples: list[SockSample]) -> dict:
    """Accuracy on bunched and on non-bunched socks (the paper's Table III)."""
    Xb = np.stack([s.bunched_x for s in samples])
    yb = np.array([s.mode == "bunched" for s in samples])
    pred = clf.bunched_svm.predict(Xb)
    return {"bunched": float(np.mean(pred[yb])) if yb.any() else float("nan"),
            "non_bunched": float(np.mean(~pred[~yb])) if (~yb).any() else float("nan"),
            "n_bunched": int(yb.sum()), "n_non_bunched": int((~yb).sum())}


def split_by_sock(samples: list[SockSample], *, rng: np.random.Generator):
    """Random equal split of the socks: (train, test) lists of samples."""
    ids = np.unique([s.sock_id for s in samples])
    ids = rng.permutation(ids)
    train_ids = set(ids[: len(ids) // 2].tolist())
    return ([s for s in samples if s.sock_id in train_ids],
            [s for s in samples if s.sock_id not in train_ids])


def render_small_set(*, n_socks: int = 8, seed: int = 0, px_per_mm: float = 2.0,
                     modes=("sideways", "bunched")):
    """A tiny labelled set rendered in memory (no files): list of (rgb, mask, sock_id, mode,
    inside_out, px_per_mm). The sock is pasted on a flat green cloth colour."""
    from sim.world import render_sock, sample_sock_specs

    rng = np.random.default_rng([seed, 7])
    specs = sample_sock_specs(n_socks, rng=rng)
    out = []
    for spec in specs:
        for mode in modes:
            for inside_out in (False, True):
                sock = render_sock(spec, mode=mode, inside_out=inside_out, px_per_mm=px_per_mm,
                                   rotation_rad=float(rng.uniform(-np.pi, np.pi)), rng=rng)
                rgb = np.where(sock.alpha[..., None], sock.rgb, np.array([40, 120, 60], np.uint8))
                out.append((np.ascontiguousarray(rgb, dtype=np.uint8), sock.alpha, int(spec.sock_id),
                            mode, inside_out, px_per_mm))
    return out


def small_set_samples(small_set, *, params: FeatureParams) -> list[SockSample]:
    """Features of :func:`render_small_set` items."""
    out = []
    for k, (rgb, mask, sock_id, mode, inside_out, ppm) in enumerate(small_set):
        view = sock_view(rgb, mask, px_per_mm=ppm, params=params)
        lbp, _ = patch_lbp_features(view, params)
        out.append(SockSample(image=f"small{k}", sock_id=sock_id, mode=mode, inside_out=inside_out,
                              lbp=lbp, bunched_x=bunched_features(view, params, patch_lbp=lbp)))
    return out


def small_set_check(*, seed: int = 0, params: FeatureParams | None = None) -> dict:
    """Train on 5 rendered socks, test on 3 others: the reproducibility check recorded with the
    shipped models and repeated by the tests (same seed, same numbers)."""
    params = FeatureParams() if params is None else params
    samples = small_set_samples(render_small_set(seed=seed), params=params)
    train = [s for s in samples if s.sock_id < 5]
    test = [s for s in samples if s.sock_id >= 5]
    clf, _ = train_classifiers(train, params=params, seed=seed)
    io = evaluate_inside_out(clf, test)
    return {"seed": seed, "patch_accuracy": io["patch_accuracy"], "sock_accuracy": io["sock_accuracy"],
            "n_test_patches": io["n_patches"], "world": world_fingerprint()}


def world_fingerprint() -> str:
    """Generator version + hash of the default difficulty: which world the socks come from."""
    from sim.world.dataset import GENERATOR_VERSION
    from sim.world.difficulty import DEFAULT_DIFFICULTY

    return f"{GENERATOR_VERSION}:{DEFAULT_DIFFICULTY.digest()[:12]}"
