"""The shipped sock classifiers: inside-out (per patch, aggregated per sock) and bunched.

Inside-out: an SVM (chi-squared kernel on 256-bin LBP histograms, the paper's best) scores each
rotation-normalised patch of the sock; the sock's score is the mean patch decision value, turned
into a probability by a logistic (Platt) fit on training socks' out-of-fold scores. When the
probability is within ``reject_margin`` of 0.5 the decision is None (unsure: look again).

Bunched: an SVM (chi-squared kernel) on the sock's mean LBP histogram plus its global shape
(HOG of the upright mask, thickness profile, size, fill, solidity).

Models live in ``daemon/models/`` as ``inside_out.{npz,json}`` and ``bunched.{npz,json}`` (see
:mod:`daemon.perception.modelio`); they are refused if trained with other feature parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from daemon.perception.classify.svm import SvmModel, svm_arrays, svm_from_arrays
from daemon.perception.modelio import load_model, save_model
from daemon.perception.texture.distance import ReferenceHistograms
from daemon.perception.texture.features import FeatureParams, bunched_features, patch_lbp_features, sock_view
from daemon.perception.types import SockRegion

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
INSIDE_OUT_KIND = "sockd.inside_out"
BUNCHED_KIND = "sockd.bunched"


@dataclass(frozen=True)
class InsideOutResult:
    """``p_inside_out`` in [0, 1]; ``decision`` True / False, or None when rejected as unsure."""

    p_inside_out: float
    decision: bool | None
    n_patches: int = 0


def _sigmoid(z: float) -> float:
    return float(1.0 / (1.0 + np.exp(-np.clip(z, -50, 50))))


@dataclass(frozen=True)
class SockClassifiers:
    """Inside-out and bunched classifiers with the feature parameters they were trained on."""

    params: FeatureParams
    inside_out_svm: SvmModel
    sock_platt: tuple[float, float]
    reject_margin: float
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
            view = sock_view(rgb, region.mask, px_per_mm=px_per_mm, params=self.params)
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

    def sock_probability(self, patch_decisions: np.ndarray) -> float:
        """Probability that the sock is inside out from its patches' decision values."""
        a, b = self.sock_platt
        return _sigmoid(a * float(np.mean(patch_decisions)) + b)

    def decide(self, p: float) -> bool | None:
        """True / False, or None when ``p`` is within ``reject_margin`` of 0.5."""
        if abs(p - 0.5) < self.reject_margin:
            return None
        return bool(p > 0.5)

    def inside_out(self, rgb, region: SockRegion, *, px_per_mm: float) -> InsideOutResult:
        """Is this (flat) sock inside out? Probability and decision (None = unsure)."""
        dec = self.inside_out_patches(rgb, region, px_per_mm=px_per_mm)
        if len(dec) == 0:
            return InsideOutResult(0.5, None, 0)
        p = self.sock_probability(dec)
        return InsideOutResult(p, self.decide(p), int(len(dec)))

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
        save_model(models_dir / "inside_out", kind=INSIDE_OUT_KIND, arrays=arrays,
                   params={"features": fp, "svm": svm_params,
                           "sock_platt": list(self.sock_platt), "reject_margin": self.reject_margin},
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
        return cls(params=params, inside_out_svm=svm_from_arrays(io_arrays, p["svm"]),
                   sock_platt=(float(p["sock_platt"][0]), float(p["sock_platt"][1])),
                   reject_margin=float(p["reject_margin"]),
                   bunched_svm=svm_from_arrays(b_arrays, b_meta["params"]["svm"]),
                   info={"inside_out": io_meta.get("info", {}), "bunched": b_meta.get("info", {})})
