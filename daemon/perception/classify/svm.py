"""Support vector machines with linear, cubic polynomial, RBF and chi-squared kernels.

Training uses scikit-learn's ``SVC`` on a precomputed kernel matrix (so that all four kernels share
one code path and the chi-squared kernel is the paper's), with C and gamma chosen by grouped
cross-validation on the training data only (a sock's patches never sit on both sides of a fold).
The fitted model is plain arrays -- support vectors, dual coefficients, intercept, kernel
parameters, feature scaling and Platt coefficients -- and predicts in numpy, so it is stored
without pickle (:func:`save_svm` / :func:`load_svm`).

Probabilities: Platt scaling ``p = 1 / (1 + exp(-(a f + b)))`` of the decision value ``f``, fitted on
the out-of-fold decision values of the chosen hyper-parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from daemon.perception.modelio import load_model, save_model
from daemon.perception.texture.distance import chi2_distances

KERNELS = ("linear", "poly", "rbf", "chi2")
POLY_DEGREE = 3
POLY_COEF0 = 1.0
DEFAULT_C_GRID = (0.1, 1.0, 10.0)
#: gamma grid, relative to the data's own scale (1 / median distance for rbf and chi2, 1 / D for poly)
DEFAULT_GAMMA_GRID = (0.5, 2.0)


@dataclass(frozen=True)
class SvmModel:
    """A trained binary SVM: ``decision(x) = sum_i dual_coef_i K(sv_i, x) + intercept``.

    ``decision > 0`` means the positive class (True). Features are standardised with
    ``scale_mean`` / ``scale_sd`` first for the linear, poly and rbf kernels (empty for chi2).
    """

    kernel: str
    support_vectors: np.ndarray
    dual_coef: np.ndarray
    intercept: float
    gamma: float
    C: float
    platt_a: float
    platt_b: float
    scale_mean: np.ndarray = field(default_factory=lambda: np.zeros(0))
    scale_sd: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n_features(self) -> int:
        return int(self.support_vectors.shape[1])

    def _prepare(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim == 1:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise ValueError(f"SVM expects (N, {self.n_features}) features, got shape {X.shape}")
        if self.scale_mean.size:
            X = (X - self.scale_mean) / self.scale_sd
        return X

    def decision_function(self, X) -> np.ndarray:
        """Signed decision values, (N,) float64."""
        X = self._prepare(X)
        K = kernel_matrix(X, self.support_vectors, kernel=self.kernel, gamma=self.gamma)
        return K @ self.dual_coef + self.intercept

    def probability(self, decision) -> np.ndarray:
        """Platt probability of the positive class for decision values."""
        z = self.platt_a * np.asarray(decision, dtype=np.float64) + self.platt_b
        return 1.0 / (1.0 + np.exp(-np.clip(z, -50, 50)))

    def predict_proba(self, X) -> np.ndarray:
        """Probability of the positive class, (N,) float64."""
        return self.probability(self.decision_function(X))

    def predict(self, X) -> np.ndarray:
        """(N,) bool, True for the positive class."""
        return self.decision_function(X) > 0


def kernel_matrix(X: np.ndarray, Y: np.ndarray, *, kernel: str, gamma: float) -> np.ndarray:
    """Kernel between rows of X (N, D) and Y (M, D): (N, M) float64."""
    if kernel == "linear":
        return X @ Y.T
    if kernel == "poly":
        return (gamma * (X @ Y.T) + POLY_COEF0) ** POLY_DEGREE
    if kernel == "rbf":
        return np.exp(-gamma * _sq_distances(X, Y))
    if kernel == "chi2":
        return np.exp(-gamma * chi2_distances(X, Y))
    raise ValueError(f"unknown kernel {kernel!r}; use one of {KERNELS}")


def _sq_distances(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    d = (X * X).sum(1)[:, None] + (Y * Y).sum(1)[None, :] - 2 * X @ Y.T
    return np.maximum(d, 0)


def _group_folds(groups: np.ndarray, n_folds: int, rng: np.random.Generator) -> list[np.ndarray]:
    unique = rng.permutation(np.unique(groups))
    fold_of_group = {g: i % n_folds for i, g in enumerate(unique)}
    fold = np.array([fold_of_group[g] for g in groups])
    return [np.nonzero(fold == k)[0] for k in range(n_folds)]


def _accuracy(pred: np.ndarray, y: np.ndarray, *, balanced: bool) -> float:
    if not balanced:
        return float(np.mean(pred == y))
    return float(0.5 * (np.mean(pred[y]) + np.mean(~pred[~y])))


def _fit_platt(decision: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Logistic fit of y on the decision value (Platt's targets to avoid overconfidence)."""
    from sklearn.linear_model import LogisticRegression
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return 1.0, 0.0
    lr = LogisticRegression(C=1e4)
    lr.fit(decision[:, None], y)
    return float(lr.coef_[0, 0]), float(lr.intercept_[0])


def _check_training(X, y, groups):
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=bool)
    groups = np.asarray(groups)
    if X.ndim != 2 or X.shape[0] < 4:
        raise ValueError(f"training needs (N, D) features with N >= 4, got shape {X.shape}")
    if y.shape != (X.shape[0],) or groups.shape != (X.shape[0],):
        raise ValueError(f"labels {y.shape} and groups {groups.shape} must have one entry per row "
                         f"of X ({X.shape[0]})")
    if y.all() or not y.any():
        raise ValueError("training needs examples of both classes")
    if not np.all(np.isfinite(X)):
        raise ValueError("training features contain non-finite values")
    return X, y, groups


def train_svm(X, y, groups, **kwargs) -> tuple[SvmModel, dict]:
    """Train an SVM, choosing C (and gamma) by grouped cross-validation on this data only.

    Parameters
    ----------
    X : (N, D) float features; y : (N,) bool labels; groups : (N,) ids (e.g. sock id)
    kernel : one of :data:`KERNELS`
    C_grid, gamma_grid : candidate values (gamma relative to the data's scale; unused for linear)
    n_folds : cross-validation folds over groups
    seed : int, fold assignment
    balanced : weight the classes by their inverse frequency and select by balanced accuracy

    Returns
    -------
    model : SvmModel
    cv : dict with ``best`` params, ``cv_accuracy``, the whole ``grid``, ``oof_decision`` (out-of-fold
        decision values at the best params) and ``unconverged`` (fits stopped at the iteration limit)
    """
    import warnings

    from sklearn.exceptions import ConvergenceWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        model, cv = _train_svm(X, y, groups, **kwargs)
    cv["unconverged"] = sum(issubclass(w.category, ConvergenceWarning) for w in caught)
    return model, cv


def _train_svm(X, y, groups, *, kernel: str, C_grid=DEFAULT_C_GRID, gamma_grid=DEFAULT_GAMMA_GRID,
              n_folds: int = 3, seed: int = 0, balanced: bool = False) -> tuple[SvmModel, dict]:
    from sklearn.svm import SVC

    if kernel not in KERNELS:
        raise ValueError(f"unknown kernel {kernel!r}; use one of {KERNELS}")
    X, y, groups = _check_training(X, y, groups)
    rng = np.random.default_rng(seed)
    n_folds = max(2, min(n_folds, len(np.unique(groups))))
    folds = _group_folds(groups, n_folds, rng)

    if kernel == "chi2":
        if np.any(X < 0):
            raise ValueError("the chi2 kernel needs non-negative features (histograms)")
        mean, sd = np.zeros(0), np.zeros(0)
        Z = X
        base = chi2_distances(Z)
    else:
        mean = X.mean(0)
        sd = X.std(0) + 1e-8
        Z = (X - mean) / sd
        base = _sq_distances(Z, Z) if kernel == "rbf" else Z @ Z.T
    if kernel in ("rbf", "chi2"):
        off = base[np.triu_indices_from(base, 1)]
        scale = 1.0 / max(float(np.median(off)), 1e-12)
    else:
        scale = 1.0 / Z.shape[1]
    gammas = [1.0] if kernel == "linear" else [g * scale for g in gamma_grid]

    def gram(gamma):
        if kernel == "linear":
            return base
        if kernel == "poly":
            return (gamma * base + POLY_COEF0) ** POLY_DEGREE
        return np.exp(-gamma * base)

    weight = "balanced" if balanced else None
    grid = []
    best = None
    for gamma in gammas:
        K = gram(gamma)
        for C in C_grid:
            oof = np.zeros(len(y))
            for k, test in enumerate(folds):
                train = np.concatenate([f for j, f in enumerate(folds) if j != k])
                if y[train].all() or not y[train].any():
                    oof[test] = 0.0
                    continue
                svc = SVC(kernel="precomputed", C=C, max_iter=200_000, class_weight=weight)
                svc.fit(K[np.ix_(train, train)], y[train])
                oof[test] = svc.decision_function(K[np.ix_(test, train)])
            acc = _accuracy(oof > 0, y, balanced=balanced)
            grid.append({"C": C, "gamma": gamma, "cv_accuracy": acc})
            if best is None or acc > best[0]:
                best = (acc, C, gamma, oof.copy())
    acc, C, gamma, oof = best
    K = gram(gamma)
    svc = SVC(kernel="precomputed", C=C, max_iter=200_000, class_weight=weight)
    svc.fit(K, y)
    sv = svc.support_
    # sklearn: decision = dual_coef @ K(sv, x) + intercept, positive for classes_[1] (True)
    sign = 1.0 if bool(svc.classes_[1]) else -1.0
    a, b = _fit_platt(oof, y)
    model = SvmModel(kernel=kernel, support_vectors=Z[sv],
                     dual_coef=sign * svc.dual_coef_[0].astype(np.float64),
                     intercept=sign * float(svc.intercept_[0]), gamma=float(gamma), C=float(C),
                     platt_a=a, platt_b=b, scale_mean=mean, scale_sd=sd)
    return model, {"best": {"C": C, "gamma": gamma}, "cv_accuracy": acc, "grid": grid,
                   "oof_decision": oof}


def svm_arrays(model: SvmModel, prefix: str = "") -> tuple[dict, dict]:
    """The model as (arrays, params) for :func:`daemon.perception.modelio.save_model`."""
    arrays = {f"{prefix}support_vectors": model.support_vectors,
              f"{prefix}dual_coef": model.dual_coef,
              f"{prefix}scale_mean": model.scale_mean,
              f"{prefix}scale_sd": model.scale_sd}
    params = {"kernel": model.kernel, "intercept": model.intercept, "gamma": model.gamma,
              "C": model.C, "platt_a": model.platt_a, "platt_b": model.platt_b,
              "poly_degree": POLY_DEGREE, "poly_coef0": POLY_COEF0}
    return arrays, params


def svm_from_arrays(arrays: dict, params: dict, prefix: str = "") -> SvmModel:
    """Inverse of :func:`svm_arrays`."""
    if params.get("poly_degree") != POLY_DEGREE or params.get("poly_coef0") != POLY_COEF0:
        raise ValueError(f"SVM stored with poly degree/coef0 {params.get('poly_degree')}/"
                         f"{params.get('poly_coef0')}, this code uses {POLY_DEGREE}/{POLY_COEF0}")
    return SvmModel(kernel=params["kernel"], support_vectors=arrays[f"{prefix}support_vectors"],
                    dual_coef=arrays[f"{prefix}dual_coef"], intercept=float(params["intercept"]),
                    gamma=float(params["gamma"]), C=float(params["C"]),
                    platt_a=float(params["platt_a"]), platt_b=float(params["platt_b"]),
                    scale_mean=arrays[f"{prefix}scale_mean"], scale_sd=arrays[f"{prefix}scale_sd"])


def save_svm(stem, model: SvmModel, *, kind: str, feature_params: dict, info: dict | None = None):
    """Save one SVM with the feature parameters it was trained on."""
    arrays, svm_params = svm_arrays(model)
    return save_model(stem, kind=kind, arrays=arrays,
                      params={"features": feature_params, "svm": svm_params}, info=info)


def load_svm(stem, *, kind: str, feature_params: dict) -> tuple[SvmModel, dict]:
    """Load an SVM, refusing one trained with other feature parameters."""
    arrays, meta = load_model(stem, kind=kind, expect_params={"features": feature_params})
    return svm_from_arrays(arrays, meta["params"]["svm"]), meta
