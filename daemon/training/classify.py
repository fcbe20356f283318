"""Training and evaluation of the sock classifiers on a labelled data set (shared by
``sockd train`` and ``bench/classify.py``).

Data: the synthetic world's images with ground truth (``sim.world.load_dataset``). Features are
computed on the ground-truth sock mask, so the texture classifiers are measured apart from
segmentation (segmentation has its own tests). Splits are always by pair: a sock's images and
its mate's are never on both sides (mates share design and stitch size, so a mate in training
would flatter the test), and cross-validation folds group by pair too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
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
    #: the sock's split group, :func:`pair_group`: its pair or multipack (its mate has the
    #: same); a stray's own group
    pair_id: int
    mode: str
    inside_out: bool
    lbp: np.ndarray                       # (N, 256) patch histograms
    bunched_x: np.ndarray | None          # (D,) bunched-classifier features (None: not a whole sock)
    px_per_mm: float = float("nan")       # scale the sock was read at (the image's, times scale_error)
    scale_error: float = 1.0              # px_per_mm / the image's true scale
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


def pair_group(sock_gt: dict) -> int:
    """The split group of a ground-truth sock: its product (``design_id``: the pair, or every
    pair of a multipack, whose socks are interchangeable) when it has a mate (``pair_id`` set),
    else ``-1 - sock_id`` (a stray, its own group). Without ``design_id``, the ``pair_id``."""
    if sock_gt.get("pair_id") is None:
        return -1 - int(sock_gt["sock_id"])
    return int(sock_gt["design_id"] if sock_gt.get("design_id") is not None else sock_gt["pair_id"])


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


#: errors of the scale the shipped classifiers are trained to tolerate: each training sock is
#: also read as if the scale were off by these factors (the daemon's scale may be an estimate)
TRAIN_SCALE_ERRORS = (0.75, 1.0, 1.33)


def extract_samples(items: Iterable, *, params: FeatureParams, scale: float = 1.0,
                    textons: np.ndarray | None = None, modes=None,
                    scale_errors: tuple[float, ...] = (1.0,),
                    progress: Callable[[int], None] | None = None) -> list[SockSample]:
    """Features of every sock (optionally with the image downscaled by ``scale``), once for each
    of ``scale_errors``: the sock read with its scale taken as the true one times that factor
    (``SockSample.scale_error``); MR8 features only at the true scale."""
    out = []
    for rgb, mask, gt, s in iter_socks(items, modes=modes):
        rgb_s, mask_s = _scaled(rgb, mask, scale)
        for error in scale_errors:
            ppm = float(gt["px_per_mm"]) * scale * error
            view = sock_view(rgb_s, mask_s, px_per_mm=ppm, params=params)
            lbp, _ = patch_lbp_features(view, params)
            mr8 = None
            if textons is not None and s["mode"] in FLAT_MODES and error == 1.0:
                mr8, _ = patch_texton_features(view, textons, params)
            out.append(SockSample(image=gt["image"], sock_id=int(s["sock_id"]), pair_id=pair_group(s),
                                  mode=s["mode"], px_per_mm=ppm, scale_error=error,
                                  inside_out=bool(s["inside_out"]), lbp=lbp,
                                  bunched_x=bunched_features(view, params, patch_lbp=lbp), mr8=mr8))
        if progress:
            progress(1)
    return out


def patch_arrays(samples: list[SockSample], *, feature: str = "lbp", per_sock: int | None = None,
                 seed: int = 0):
    """Stack the patches of flat socks: X (N, D), y (N,) inside-out, groups (N,) pair id,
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
        gs.append(np.full(len(X), s.pair_id))
        owner.append(np.full(len(X), i))
    return np.vstack(Xs), np.concatenate(ys), np.concatenate(gs), np.concatenate(owner)


#: reference patches the evidence gate keeps (a random sample of the training patches)
N_REFERENCE_PATCHES = 1000
#: quantile of the tuning socks' patch distances that a familiar patch may reach
GATE_PATCH_QUANTILE = 0.99


def sock_platt(z: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Logistic fit of socks' labels ``y`` (bool) on their mean patch decisions ``z``: (a, b)."""
    from sklearn.linear_model import LogisticRegression

    if y.all() or not y.any():
        raise ValueError("the sock calibration needs socks of both labels")
    lr = LogisticRegression(C=1.0)
    lr.fit(np.asarray(z, dtype=np.float64)[:, None], y)
    return float(lr.coef_[0, 0]), float(lr.intercept_[0])


def train_classifiers(samples: list[SockSample], tune: list[SockSample], *, params: FeatureParams,
                      seed: int = 0, per_sock: int = 8, train_bunched: bool = True,
                      progress: Callable[[str], None] | None = None) -> tuple[SockClassifiers, dict]:
    """Train the shipped classifiers (inside-out: LBP + chi2; bunched: LBP + shape, chi2).

    ``samples`` train the SVMs (C and gamma by cross-validation grouped by pair; ``per_sock``
    random patches of each sock image, split among its reads at other scales); the flat
    socks of ``tune`` (other pairs) set what the gate calls familiar (the
    :data:`GATE_PATCH_QUANTILE` of their patches' distances to the reference) and the sock
    calibration (a logistic fit on their familiar patches' mean decisions). Samples with
    ``bunched_x`` None (texture close-ups, not whole socks) train the inside-out SVM only.
    ``train_bunched=False`` leaves the bunched SVM out (inside-out experiments on flat socks)."""
    from daemon.perception.classify.classifiers import GATE_RULES, EvidenceGate

    # ``per_sock`` patches per sock image, shared among its reads at other scales
    per_read = max(1, round(per_sock / len({s.scale_error for s in samples})))
    X, y, g, _ = patch_arrays(samples, per_sock=per_read, seed=seed)
    if progress:
        progress(f"inside-out SVM on {len(X)} patches")
    io_svm, io_cv = train_svm(X, y, g, kernel="chi2", seed=seed)
    every, _, _, _ = patch_arrays(samples)
    rng = np.random.default_rng([seed, 3])
    reference = every[np.sort(rng.choice(len(every), min(N_REFERENCE_PATCHES, len(every)),
                                         replace=False))]
    tune_flat = [s for s in tune if s.flat and len(s.lbp)]
    if not tune_flat:
        raise ValueError("the tuning split has no flat sock with patches")
    # a provisional gate (no distance limit) gives the calibration's inputs
    clf = SockClassifiers(params=params, inside_out_svm=io_svm, sock_platt=(1.0, 0.0),
                          gate=EvidenceGate(max_patch_distance=np.inf, **GATE_RULES),
                          reference_patches=reference, bunched_svm=None, info={})
    distances = [clf.patch_distances(s.lbp) for s in tune_flat]
    limit = float(np.quantile(np.concatenate(distances), GATE_PATCH_QUANTILE))
    z = np.array([io_svm.decision_function(s.lbp)[dist <= limit].mean() if np.any(dist <= limit)
                  else 0.0 for s, dist in zip(tune_flat, distances)])
    a, b = sock_platt(z, np.array([s.inside_out for s in tune_flat]))
    gate = EvidenceGate(max_patch_distance=limit, **GATE_RULES)
    info = {"inside_out": {"seed": seed, "n_patches": int(len(X)), "cv_accuracy": io_cv["cv_accuracy"],
                           "best": io_cv["best"], "n_support": int(len(io_svm.dual_coef)),
                           "cv": "3 folds grouped by pair on the training socks",
                           "gate": {**gate.to_json(), "n_reference": int(len(reference)),
                                    "distance_quantile": GATE_PATCH_QUANTILE,
                                    "learned_on": f"{len(tune_flat)} flat tuning socks"},
                           "sock_platt": {"a": a, "b": b, "learned_on": "the same tuning socks"}}}
    b_svm = None
    if train_bunched:
        whole = [s for s in samples if s.bunched_x is not None]
        Xb = np.stack([s.bunched_x for s in whole])
        yb = np.array([s.mode == "bunched" for s in whole])
        gb = np.array([s.pair_id for s in whole])
        if progress:
            progress(f"bunched SVM on {len(Xb)} socks")
        b_svm, b_cv = train_svm(Xb, yb, gb, kernel="chi2", seed=seed, balanced=True)
        info["bunched"] = {"seed": seed, "n_socks": int(len(Xb)),
                           "cv_balanced_accuracy": b_cv["cv_accuracy"], "best": b_cv["best"],
                           "n_support": int(len(b_svm.dual_coef))}
    clf = SockClassifiers(params=params, inside_out_svm=io_svm, sock_platt=(a, b), gate=gate,
                          reference_patches=reference, bunched_svm=b_svm, info=info)
    return clf, info


def evaluate_inside_out(clf: SockClassifiers, samples: list[SockSample]) -> dict:
    """Patch accuracy (the SVM alone) and per-sock answers through the gate: accuracy of
    ``p > 0.5``, the unsure rate (and its reasons), accuracy of the answers given."""
    patch_correct, patch_total = 0, 0
    socks = []
    for s in samples:
        if not s.flat or len(s.lbp) == 0:
            continue
        d = clf.inside_out_svm.decision_function(s.lbp)
        patch_correct += int(np.sum((d > 0) == s.inside_out))
        patch_total += len(d)
        r = clf.inside_out_from_patches(s.lbp, source_px_per_mm=s.px_per_mm, decisions=d)
        socks.append((r, s.inside_out))
    ps = np.array([r.p_inside_out for r, _ in socks])
    truth = np.array([t for _, t in socks])
    accepted = [(r.decision, t) for r, t in socks if r.decision is not None]
    reasons = {k: sum(r.unsure == k for r, _ in socks) for k in ("few_patches", "coarse_image",
                                                                  "unfamiliar", "margin")}
    return {"patch_accuracy": patch_correct / max(patch_total, 1), "n_patches": patch_total,
            "sock_accuracy": float(np.mean((ps > 0.5) == truth)) if len(socks) else float("nan"),
            "n_socks": len(socks),
            "reject_rate": 1 - len(accepted) / max(len(socks), 1), "unsure_reasons": reasons,
            "accepted_accuracy": float(np.mean([d == t for d, t in accepted])) if accepted else float("nan"),
            "confident_wrong": int(sum(d != t for d, t in accepted))}


def evaluate_bunched(clf: SockClassifiers, samples: list[SockSample]) -> dict:
    """Accuracy on bunched and on non-bunched socks (the paper's Table III)."""
    Xb = np.stack([s.bunched_x for s in samples])
    yb = np.array([s.mode == "bunched" for s in samples])
    pred = clf.bunched_svm.predict(Xb)
    return {"bunched": float(np.mean(pred[yb])) if yb.any() else float("nan"),
            "non_bunched": float(np.mean(~pred[~yb])) if (~yb).any() else float("nan"),
            "n_bunched": int(yb.sum()), "n_non_bunched": int((~yb).sum())}


#: shares of the pairs in the benchmark's splits: train (SVM; C and gamma by grouped CV inside
#: it), tune (sock calibration, the evidence gate), test (reported; nothing is chosen on it)
SPLIT_SHARES = (0.5, 0.15, 0.35)


def split_by_pair(samples: list[SockSample], *, rng: np.random.Generator,
                  shares: tuple[float, ...] = SPLIT_SHARES) -> tuple[list[SockSample], ...]:
    """Random split of the pairs (a sock and its mate always on one side) into ``len(shares)``
    lists of samples, of about those shares of the pairs (each list gets at least one pair)."""
    shares = np.asarray(shares, dtype=np.float64)
    if shares.ndim != 1 or len(shares) < 2 or np.any(shares <= 0):
        raise ValueError(f"shares must be two or more positive numbers, got {shares.tolist()}")
    groups = rng.permutation(np.unique([s.pair_id for s in samples]))
    if len(groups) < len(shares):
        raise ValueError(f"{len(groups)} pairs cannot fill {len(shares)} splits")
    cuts = np.round(np.cumsum(shares / shares.sum())[:-1] * len(groups)).astype(int)
    cuts = np.clip(cuts, np.arange(1, len(shares)), len(groups) - np.arange(len(shares) - 1, 0, -1))
    where = {int(g): k for k, part in enumerate(np.split(groups, cuts)) for g in part}
    return tuple([s for s in samples if where[s.pair_id] == k] for k in range(len(shares)))


def render_small_set(*, n_socks: int = 8, seed: int = 0, px_per_mm: float = 2.0,
                     modes=("sideways", "bunched")) -> list[dict]:
    """A tiny labelled set rendered in memory (no files): list of dicts with ``rgb`` (H, W, 3)
    uint8, ``mask`` (H, W) bool, ``sock_id``, ``pair_id``, ``mode``, ``inside_out``,
    ``px_per_mm``. The sock is pasted on a flat green cloth colour."""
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
                out.append({"rgb": np.ascontiguousarray(rgb, dtype=np.uint8), "mask": sock.alpha,
                            "sock_id": int(spec.sock_id),
                            "pair_id": pair_group({"sock_id": spec.sock_id, "pair_id": spec.pair_id,
                                                   "design_id": spec.design.design_id}),
                            "mode": mode, "inside_out": inside_out, "px_per_mm": px_per_mm})
    return out


def small_set_samples(small_set, *, params: FeatureParams) -> list[SockSample]:
    """Features of :func:`render_small_set` items."""
    out = []
    for k, item in enumerate(small_set):
        view = sock_view(item["rgb"], item["mask"], px_per_mm=item["px_per_mm"], params=params)
        lbp, _ = patch_lbp_features(view, params)
        out.append(SockSample(image=f"small{k}", sock_id=item["sock_id"], pair_id=item["pair_id"],
                              mode=item["mode"], inside_out=item["inside_out"], lbp=lbp,
                              px_per_mm=item["px_per_mm"],
                              bunched_x=bunched_features(view, params, patch_lbp=lbp)))
    return out


def small_set_check(*, seed: int = 0, params: FeatureParams | None = None) -> dict:
    """Train on 2 rendered pairs, tune on a third, test on the fourth (mates on one side): the
    reproducibility check recorded with the shipped models and repeated by the tests (same
    seed, same numbers)."""
    params = FeatureParams() if params is None else params
    samples = small_set_samples(render_small_set(seed=seed), params=params)
    pairs = sorted({s.pair_id for s in samples})
    train = [s for s in samples if s.pair_id in pairs[:2]]
    tune = [s for s in samples if s.pair_id == pairs[2]]
    test = [s for s in samples if s.pair_id == pairs[3]]
    clf, _ = train_classifiers(train, tune, params=params, seed=seed)
    io = evaluate_inside_out(clf, test)
    return {"seed": seed, "patch_accuracy": io["patch_accuracy"], "sock_accuracy": io["sock_accuracy"],
            "n_test_patches": io["n_patches"], "split": "pairs: 2 train, 1 tune, 1 test",
            "world": world_fingerprint()}


def world_fingerprint() -> str:
    """Generator version + hash of the default difficulty: which world the socks come from."""
    from sim.world.dataset import GENERATOR_VERSION
    from sim.world.difficulty import DEFAULT_DIFFICULTY

    return f"{GENERATOR_VERSION}:{DEFAULT_DIFFICULTY.digest()[:12]}"


#: scales at which the knit close-ups (about 10 px/mm, scale unknown) are read
KNIT_PX_PER_MM = (5.0, 10.0, 15.0)


def real_outside_samples(root: Path, *, params: FeatureParams, min_px_per_mm: float,
                         min_patches: int, scale_errors: tuple[float, ...] = (1.0,)) -> list[SockSample]:
    """Outside-face examples from real photographs: the labelled socks of the photographs in the
    tuning half of the real split (:mod:`daemon.training.real_data`; the check half is never read
    here; a region counts when a labelled sock's point lies in it), segmented by the daemon with
    ``SegmentOptions.preset("photo")`` at the scale it estimates, at full
    resolution; socks seen coarser than ``min_px_per_mm`` or with fewer
    than ``min_patches`` patches are left out, as the gate would leave them) and the knit
    close-ups (``knit/``, whole image, at :data:`KNIT_PX_PER_MM`; no ``bunched_x``), each photo
    sock read at its estimate times each of ``scale_errors``. Each sock or close-up is its own
    group."""
    from daemon.perception.segment.core import estimate_px_per_mm, segment_socks
    from daemon.perception.segment.options import SegmentOptions
    from daemon.training.real_data import load_labels, photos_of

    photo = SegmentOptions.preset("photo")
    labels = load_labels()
    root = Path(root)
    out: list[SockSample] = []

    def add(name, group, view, source_px_per_mm, whole, error=1.0):
        lbp, _ = patch_lbp_features(view, params)
        if len(lbp) < min_patches or source_px_per_mm < min_px_per_mm:
            return
        out.append(SockSample(image=name, sock_id=-1 - group, pair_id=-1 - group, mode="sideways",
                              inside_out=False, lbp=lbp, px_per_mm=source_px_per_mm,
                              scale_error=error,
                              bunched_x=bunched_features(view, params, patch_lbp=lbp) if whole else None))

    for name in photos_of(labels, "tune"):
        if labels[name].get("same_image_as"):
            continue  # a copy of another tuning photograph
        path = root / name
        points = [s["point_px"] for s in labels[name]["socks"]]
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"cannot read {path}")
        rgb = np.ascontiguousarray(bgr[:, :, ::-1])
        ppm = estimate_px_per_mm(rgb, segment_options=photo)
        if ppm < min_px_per_mm:
            continue
        for region in segment_socks(rgb, px_per_mm=ppm, options=photo):
            if not any(region.mask[int(y), int(x)] for x, y in points):
                continue  # glare, a fold of the sheet: no labelled sock
            group = len(out)
            for error in scale_errors:
                add(str(path.relative_to(root)), group,
                    sock_view(rgb, region.mask, px_per_mm=ppm * error, params=params), ppm * error,
                    whole=True, error=error)
    for path in sorted(root.glob("knit/*.png")):
        rgb = np.ascontiguousarray(cv2.imread(str(path), cv2.IMREAD_COLOR)[:, :, ::-1])
        mask = np.zeros(rgb.shape[:2], bool)
        mask[3:-3, 3:-3] = True   # a border, so the view has a contour
        group = len(out)
        for ppm in KNIT_PX_PER_MM:
            view = sock_view(rgb, mask, px_per_mm=ppm, params=params)
            add(f"{path.relative_to(root)}@{ppm:g}px/mm", group, view, ppm, whole=False)
    return out
