"""Chi-squared distance and kernel between histograms.

``chi2_distance(x, y) = sum_i (x_i - y_i)^2 / (x_i + y_i)`` (terms with ``x_i + y_i = 0`` count 0),
``chi2_kernel(X, Y, gamma) = exp(-gamma * chi2_distance)``, the kernel of the paper's best SVM.
The kernel is positive semi-definite for non-negative inputs.
"""

from __future__ import annotations

import numpy as np
from sklearn.metrics.pairwise import additive_chi2_kernel


def _check_histograms(a, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array (n_samples, n_bins), got shape {a.shape}")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"{name} is empty (shape {a.shape}); need at least one row and bin")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has non-finite values")
    if np.any(a < 0):
        raise ValueError(f"{name} has negative entries (min {a.min():.3g}); chi-squared needs "
                         "non-negative histograms")
    return a


def chi2_distance(x, y) -> float:
    """Chi-squared distance between two histograms.

    Parameters
    ----------
    x, y : (D,) array_like, non-negative

    Returns
    -------
    float
    """
    x = _check_histograms(np.atleast_2d(x), "x")
    y = _check_histograms(np.atleast_2d(y), "y")
    if x.shape != y.shape or x.shape[0] != 1:
        raise ValueError(f"x and y must be 1-D of equal length, got {x.shape[1:]} and {y.shape[1:]}")
    total = x[0] + y[0]
    diff = x[0] - y[0]
    nonzero = total > 0
    return float(np.sum(diff[nonzero] ** 2 / total[nonzero]))


def chi2_distances(X, Y=None) -> np.ndarray:
    """Pairwise chi-squared distances.

    Parameters
    ----------
    X : (N, D) non-negative; Y : (M, D) non-negative, X when None

    Returns
    -------
    (N, M) float64
    """
    X = _check_histograms(X, "X")
    Y = X if Y is None else _check_histograms(Y, "Y")
    if X.shape[1] != Y.shape[1]:
        raise ValueError(f"X and Y need the same number of bins, got {X.shape[1]} and {Y.shape[1]}")
    # scikit-learn's compiled loop returns -sum (x-y)^2/(x+y), skipping x+y == 0
    return np.maximum(-additive_chi2_kernel(X, Y), 0.0)


def chi2_kernel(X, Y=None, *, gamma: float) -> np.ndarray:
    """Exponential chi-squared kernel ``exp(-gamma * chi2_distance(x, y))``.

    Parameters
    ----------
    X : (N, D) non-negative; Y : (M, D) non-negative, X when None
    gamma : float > 0

    Returns
    -------
    (N, M) float64 in (0, 1]
    """
    gamma = float(gamma)
    if not np.isfinite(gamma) or gamma <= 0:
        raise ValueError(f"gamma must be a finite number > 0, got {gamma}")
    return np.exp(-gamma * chi2_distances(X, Y))


class ReferenceHistograms:
    """Fixed histograms (e.g. an SVM's support vectors) prepared for fast chi-squared distances
    from many query histograms.

    For a query ``x``, only its non-zero bins ``S`` need work:
    ``chi2(x, y) = sum_i x_i + sum_i y_i - 4 sum_{i in S} 1 / (1 / x_i + 1 / y_i)`` (each term
    ``(x - y)^2 / (x + y) = x + y - 4 x y / (x + y)``, the last part 0 where ``x_i = 0``, and
    ``1 / y_i = inf`` makes it 0 where ``y_i = 0``), so each query row costs one take, one add and
    one reciprocal over ``|S| * M`` reference entries (stored as reciprocals) instead of the dense
    ``D * M`` loop. Patch LBP histograms fill about 40 % of their 256 bins: ~10x faster in float32.

    Parameters
    ----------
    Y : (M, D) array_like, non-negative, finite
    dtype : numpy float dtype of the arithmetic and the result; float32 (about 1e-6 absolute
        error on histograms summing to 1) or float64 (rounding only, ~1e-15)
    """

    def __init__(self, Y, *, dtype=np.float32):
        Y = _check_histograms(Y, "Y")
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.dtype(np.float32), np.dtype(np.float64)):
            raise ValueError(f"dtype must be float32 or float64, got {self.dtype}")
        self.n_rows, self.n_bins = Y.shape
        #: (D, M): 1 / y per bin (inf where y = 0), so a query's bins are a contiguous take
        with np.errstate(divide="ignore"):
            self._inverse_by_bin = np.ascontiguousarray(1.0 / Y.T, dtype=self.dtype)
        self._totals = Y.sum(axis=1).astype(self.dtype)

    def chi2_distances(self, X) -> np.ndarray:
        """Chi-squared distances from each row of ``X`` (N, D) to each reference row: (N, M)
        of ``dtype``; the same as :func:`chi2_distances` ``(X, Y)`` within the dtype's rounding."""
        X = _check_histograms(X, "X")
        if X.shape[1] != self.n_bins:
            raise ValueError(f"X needs {self.n_bins} bins (the reference's), got {X.shape[1]}")
        X = X.astype(self.dtype, copy=False)
        out = np.empty((len(X), self.n_rows), dtype=self.dtype)
        for n, x in enumerate(X):
            bins = np.flatnonzero(x)
            harmonic = self._inverse_by_bin.take(bins, axis=0)  # (|S|, M), a copy, in place:
            harmonic += (1 / x.take(bins))[:, None]             # 1/x + 1/y
            np.reciprocal(harmonic, out=harmonic)                # x y / (x + y)
            out[n] = harmonic.sum(axis=0)
            out[n] *= -4
            out[n] += self._totals + x.sum()
        # identical histograms cancel to a tiny negative in float32
        return np.maximum(out, 0, out=out)
