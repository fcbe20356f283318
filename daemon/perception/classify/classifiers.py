"""The shipped sock classifiers: inside-out (per patch, aggregated per sock) and bunched.

Inside-out: an SVM (chi-squared kernel on 256-bin LBP histograms, the paper's best) scores each
rotation-normalised patch of the sock; the sock's score is the mean decision value of its
*familiar* patches, turned into a probability by a logistic (Platt) fit on the tuning socks.
The evidence gate (:class:`EvidenceGate`) says when that probability may be believed: a patch is
familiar when its chi-squared distance to the nearest of a sample of training patches
(``reference_patches``) is within what held-out training-world patches reach; the probability is
pulled towards 0.5 by the share of unfamiliar patches (``p = 0.5 + share * (p_svm - 0.5)``: an
unfamiliar patch is no evidence), and the decision is None (unsure: look again) when too few
patches are familiar, when there are too few patches, when the image is coarser than the
features' scale (the stitches the SVM reads are not in it), or when ``p`` is within
``reject_margin`` of 0.5.

Bunched: an SVM (chi-squared kernel) on the sock's mean LBP histogram plus its global shape
(HOG of the upright mask, thickness profile, size, fill, solidity).

Models live in ``daemon/models/`` as ``inside_out.{npz,json}`` and ``bunched.{npz,json}`` (see
:mod:`daemon.perception.modelio`); they are refused if trained with other feature parameters.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from daemon.perception.classify.svm import SvmModel, svm_arrays, svm_from_arrays
from daemon.perception.modelio import ModelFormatError, load_model, save_model
from daemon.perception.texture.distance import ReferenceHistograms
from daemon.perception.texture.features import FeatureParams, bunched_features, patch_lbp_features, sock_view
from daemon.perception.types import SockRegion

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
INSIDE_OUT_KIND = "sockd.inside_out"
BUNCHED_KIND = "sockd.bunched"


#: why an inside-out answer is None (``InsideOutResult.unsure``)
UNSURE_REASONS = ("few_patches", "coarse_image", "unfamiliar", "margin")


@dataclass(frozen=True)
class EvidenceGate:
    """When the inside-out classifier answers, and how far its probability is trusted.

    ``max_patch_distance`` is learned (a high quantile of the tuning socks' patch distances to
    the reference patches, :func:`daemon.classify_training.train_classifiers`); the others are
    fixed rules: :data:`GATE_RULES`.

    Attributes
    ----------
    max_patch_distance : chi-squared distance to the nearest reference patch above which a
        patch is unfamiliar (counts as no evidence).
    min_familiar_share : least share of familiar patches for an answer.
    min_patches : least number of patches for an answer.
    min_source_px_per_mm : least scale of the image the sock comes from; below it the view is
        upsampled and holds no stitch texture.
    reject_margin : the answer is None when ``|p - 0.5| < reject_margin``.
    """

    max_patch_distance: float
    min_familiar_share: float = 0.5
    min_patches: int = 8
    min_source_px_per_mm: float = 1.5
    reject_margin: float = 0.3

    def __post_init__(self):
        if not self.max_patch_distance > 0:
            raise ValueError(f"max_patch_distance must be > 0, got {self.max_patch_distance}")
        if not 0.0 <= self.min_familiar_share <= 1.0:
            raise ValueError(f"min_familiar_share must be in [0, 1], got {self.min_familiar_share}")
        if self.min_patches < 1:
            raise ValueError(f"min_patches must be >= 1, got {self.min_patches}")
        if not 0.0 <= self.reject_margin < 0.5:
            raise ValueError(f"reject_margin must be in [0, 0.5), got {self.reject_margin}")

    def to_json(self) -> dict:
        return asdict(self)


#: the gate's fixed rules (everything but the learned distance): half the patches familiar, at
#: least 8 patches (an eighth of ``FeatureParams.max_patches``), the image at least 3/4 of the
#: features' 2 px/mm, and p outside [0.2, 0.8]
GATE_RULES = {"min_familiar_share": 0.5, "min_patches": 8, "min_source_px_per_mm": 1.5,
              "reject_margin": 0.3}


@dataclass(frozen=True)
class InsideOutResult:
    """``p_inside_out`` in [0, 1]; ``decision`` True / False, or None when unsure, with the
    first reason of :data:`UNSURE_REASONS` that applies in ``unsure``."""

    p_inside_out: float
    decision: bool | None
    n_patches: int = 0
    familiar_share: float = 0.0
    unsure: str | None = None


def _sigmoid(z: float) -> float:
    return float(1.0 / (1.0 + np.exp(-np.clip(z, -50, 50))))


@dataclass(frozen=True)
class SockClassifiers:
    """Inside-out and bunched classifiers with the feature parameters they were trained on."""

    params: FeatureParams
    inside_out_svm: SvmModel
    sock_platt: tuple[float, float]
    gate: EvidenceGate
    #: (M, n_bins) training patch histograms, the gate's reference of what is familiar
    reference_patches: np.ndarray
    bunched_svm: SvmModel | None
    info: dict
    _cache: dict = field(default_factory=dict, repr=False, compare=False)
    #: svm name -> its support vectors prepared for the fast float32 chi2 (built on first use)
    _references: dict = field(default_factory=dict, repr=False, compare=False)

    # -- inference ---------------------------------------------------------------------------
    def _features(self, rgb, region: SockRegion, px_per_mm: float):
        """View and patch LBP of a sock, kept for the next call on the same image and region
        (the daemon asks inside_out and bunched of one sock in turn)."""
        rgb = np.asarray(rgb)
        cache = self._cache
        # the same image and region objects, not the same address: a frame freed and the next
        # one allocated in its place (the daemon's steady state) must not hit the old features
        # (the cache holds both, so neither address can be reused while it does)
        if not (cache.get("rgb") is rgb and cache.get("region") is region
                and cache.get("px_per_mm") == float(px_per_mm)):
            view = sock_view(rgb, region.mask, px_per_mm=px_per_mm, params=self.params,
                             within_px=region.bbox_px)
            X, _ = patch_lbp_features(view, self.params)
            cache.clear()
            cache.update(rgb=rgb, region=region, px_per_mm=float(px_per_mm), view=view, lbp=X)
        return cache["view"], cache["lbp"]

    def _decision(self, name: str, svm: SvmModel, X) -> np.ndarray:
        """``svm.decision_function(X)``, for chi2 SVMs computed with
        :class:`ReferenceHistograms` in float32 (several times faster; decision values within
        5e-4 of the float64 ones, about 2e-5 on real patches; tests check)."""
        if svm.kernel != "chi2" or svm.scale_mean.size:
            return svm.decision_function(X)
        X = np.asarray(X, dtype=np.float64)
        if X.ndim == 1:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != svm.n_features:
            raise ValueError(f"SVM expects (N, {svm.n_features}) features, got shape {X.shape}")
        reference = self._references.get(name)
        if reference is None:
            reference = self._references[name] = ReferenceHistograms(svm.support_vectors)
        kernel = np.exp(-np.float32(svm.gamma) * reference.chi2_distances(X))
        return kernel.astype(np.float64) @ svm.dual_coef + svm.intercept

    def inside_out_patches(self, rgb, region: SockRegion, *, px_per_mm: float) -> np.ndarray:
        """Decision values of the sock's patches, (N,) float64 (> 0: inside-out)."""
        _, X = self._features(rgb, region, px_per_mm)
        if len(X) == 0:
            return np.zeros(0)
        return self._decision("inside_out", self.inside_out_svm, X)

    def patch_distances(self, X) -> np.ndarray:
        """Chi-squared distance of each patch histogram (N, n_bins) to its nearest reference
        patch: (N,) float64."""
        X = np.asarray(X, dtype=np.float64)
        if len(X) == 0:
            return np.zeros(0)
        reference = self._references.get("gate")
        if reference is None:
            reference = self._references["gate"] = ReferenceHistograms(self.reference_patches)
        return reference.chi2_distances(X).min(axis=1).astype(np.float64)

    def sock_probability(self, patch_decisions: np.ndarray) -> float:
        """Probability that the sock is inside out from its (familiar) patches' decision values,
        before the gate's pull towards 0.5."""
        a, b = self.sock_platt
        return _sigmoid(a * float(np.mean(patch_decisions)) + b)

    def decide(self, p: float) -> bool | None:
        """True / False, or None when ``p`` is within the gate's ``reject_margin`` of 0.5."""
        if abs(p - 0.5) < self.gate.reject_margin:
            return None
        return bool(p > 0.5)

    def inside_out_from_patches(self, X, *, source_px_per_mm: float,
                                decisions: np.ndarray | None = None) -> InsideOutResult:
        """The gated inside-out answer for a sock's patch histograms ``X`` (N, n_bins) from an
        image of ``source_px_per_mm`` (``decisions``: their SVM decision values, if known)."""
        n = len(X)
        if n == 0:
            return InsideOutResult(0.5, None, 0, 0.0, "few_patches")
        d = self._decision("inside_out", self.inside_out_svm, X) if decisions is None else decisions
        familiar = self.patch_distances(X) <= self.gate.max_patch_distance
        share = float(familiar.mean())
        p = 0.5 if not familiar.any() else 0.5 + share * (self.sock_probability(d[familiar]) - 0.5)
        gate = self.gate
        unsure = ("few_patches" if n < gate.min_patches else
                  "coarse_image" if source_px_per_mm < gate.min_source_px_per_mm else
                  "unfamiliar" if share < gate.min_familiar_share else
                  "margin" if self.decide(p) is None else None)
        return InsideOutResult(p, None if unsure else bool(p > 0.5), n, share, unsure)

    def inside_out(self, rgb, region: SockRegion, *, px_per_mm: float) -> InsideOutResult:
        """Is this (flat) sock inside out? Probability and decision (None = unsure)."""
        _, X = self._features(rgb, region, px_per_mm)
        return self.inside_out_from_patches(X, source_px_per_mm=float(px_per_mm))

    def bunched(self, rgb, region: SockRegion, *, px_per_mm: float) -> float:
        """Probability that the sock is bunched (opening rolled over)."""
        if self.bunched_svm is None:
            raise ValueError("these classifiers were trained without the bunched SVM")
        view, X = self._features(rgb, region, px_per_mm)
        x = bunched_features(view, self.params, patch_lbp=X)
        decision = self._decision("bunched", self.bunched_svm, x[None, :])
        return float(self.bunched_svm.probability(decision)[0])

    # -- files -------------------------------------------------------------------------------
    def save(self, models_dir: Path | str) -> None:
        """Write ``inside_out`` and ``bunched`` model files into ``models_dir``."""
        models_dir = Path(models_dir)
        fp = self.params.to_json()
        arrays, svm_params = svm_arrays(self.inside_out_svm)
        arrays["reference_patches"] = np.asarray(self.reference_patches, dtype=np.float32)
        save_model(models_dir / "inside_out", kind=INSIDE_OUT_KIND, arrays=arrays,
                   params={"features": fp, "svm": svm_params,
                           "sock_platt": list(self.sock_platt), "gate": self.gate.to_json()},
                   info=self.info.get("inside_out", {}))
        if self.bunched_svm is None:
            raise ValueError("cannot save classifiers trained without the bunched SVM")
        arrays, svm_params = svm_arrays(self.bunched_svm)
        save_model(models_dir / "bunched", kind=BUNCHED_KIND, arrays=arrays,
                   params={"features": fp, "svm": svm_params}, info=self.info.get("bunched", {}))

    @classmethod
    def load(cls, models_dir: Path | str | None = None, *,
             params: FeatureParams = FeatureParams()) -> "SockClassifiers":
        """Load the classifiers (``None``: the shipped models in ``daemon/models``).

        Raises ``ModelFormatError`` when a file was made by another format version or with
        feature parameters other than ``params``; ``FileNotFoundError`` when missing.
        """
        models_dir = MODELS_DIR if models_dir is None else Path(models_dir)
        expect = {"features": params.to_json()}
        io_arrays, io_meta = load_model(models_dir / "inside_out", kind=INSIDE_OUT_KIND,
                                        expect_params=expect)
        b_arrays, b_meta = load_model(models_dir / "bunched", kind=BUNCHED_KIND, expect_params=expect)
        p = io_meta["params"]
        if "gate" not in p or "reference_patches" not in io_arrays:
            raise ModelFormatError(f"{models_dir / 'inside_out'} has no evidence gate (made before "
                                   "it); run `sockd train` to refresh it")
        return cls(params=params, inside_out_svm=svm_from_arrays(io_arrays, p["svm"]),
                   sock_platt=(float(p["sock_platt"][0]), float(p["sock_platt"][1])),
                   gate=EvidenceGate(**p["gate"]),
                   reference_patches=np.asarray(io_arrays["reference_patches"], dtype=np.float64),
                   bunched_svm=svm_from_arrays(b_arrays, b_meta["params"]["svm"]),
                   info={"inside_out": io_meta.get("info", {}), "bunched": b_meta.get("info", {})})
