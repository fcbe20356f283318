"""Learning the pairing model: cue weights, a calibrated mate probability, the stray threshold.

All from a *training* pool of socks with known mates (and some strays) that is disjoint from
the socks it is evaluated on (``bench/pairing.py`` renders separate pools with their own seeds).

Cue weights and confidence (:func:`learn_cue_weights_logistic`)
---------------------------------------------------------------
For a pair of socks the features are the per-cue chi-squared distances ``d_c``. A logistic model
``P(mate | d) = sigmoid(b - sum_c w_c d_c)`` with non-negative weights ``w_c`` (so the matching cost
``sum_c w_c d_c`` stays a weighted chi2 of the stacked signature, which the certified matcher needs)
is fitted by L-BFGS-B on: every mate pair (positives) and, per training sock, its
:data:`HARD_NEGATIVES` nearest non-mates under the unweighted, unit-scaled sum of the cues
(the rivals that matter for matching) plus as many random non-mates. The two classes are weighted
to equal total weight, with a small L2 penalty. That gives the cues' relative weights. The
matching cost is the square root of that weighted chi2 (``pairing.matching.COST_POWER``: chi2 is a squared
distance, and summed squared distances let two mediocre wrong pairs beat one true pair), so a
second one-feature logistic model ``sigmoid(b - a * sqrt(sum_c w_c d_c))`` calibrates it on the
same pairs; the weights are scaled by ``a ** 2``. The matching cost is then in logit units and
``sigmoid(b - cost)`` is the pair's mate probability among competitive candidates: the
confidence each accepted pair carries.

Stray threshold (:func:`learn_stray_threshold`)
-----------------------------------------------
A pair costing more than ``s`` is left unpaired. ``s`` is chosen by running the optimal matching
with strays on the training pool itself (its strays included) for candidate values of ``s`` (just
above the pair costs of the perfect matching: a coarse sweep, then every candidate between the
best one and the next coarse one) and taking the one with the most recall whose precision
(accepted pairs that are true mates) reaches the target (default 0.99).
"""

from __future__ import annotations

import numpy as np

from daemon.perception.pairing.matching import (
    COST_POWER,
    check_cost_power,
    chi2_rows,
    match_socks,
    mode_labels,
    pairwise_chi2,
)
from daemon.perception.pairing.signature import (
    SignatureLayout,
    validate_signatures,
    weighted_signatures,
)

#: nearest non-mates per training sock used as hard negatives
HARD_NEGATIVES = 10
#: L2 penalty on the (unit-scaled) weights
L2_PENALTY = 1e-3


def _mate_index(ids: list) -> np.ndarray:
    """(n,) index of each sock's mate (-1: stray or missing mate)."""
    mate = np.full(len(ids), -1, dtype=np.int64)
    first = {}
    for i, p in enumerate(ids):
        if p is None:
            continue
        if p in first:
            j = first[p]
            mate[i], mate[j] = j, i
        else:
            first[p] = i
    return mate


def cue_distances(signatures, rows, cols, *, layout: SignatureLayout,
                  cues: tuple[str, ...] | None = None) -> np.ndarray:
    """Per-cue chi2 distances of the pairs ``(rows[e], cols[e])``: (E, n_cues) float64."""
    x = validate_signatures(signatures, length=layout.length)
    cues = tuple(layout.slices) if cues is None else cues
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    return np.column_stack([chi2_rows(x[rows][:, layout.slices[c]], x[cols][:, layout.slices[c]])
                            for c in cues])


def training_pairs(signatures, pair_ids, *, layout: SignatureLayout, rng,
                   hard_negatives: int = HARD_NEGATIVES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mate pairs and hard + random non-mate pairs of a training pool.

    Returns ``(rows, cols, is_mate)`` with ``rows < cols``.
    """
    x = validate_signatures(signatures, length=layout.length)
    ids = list(pair_ids)
    if len(ids) != len(x):
        raise ValueError(f"pair_ids needs one entry per signature ({len(x)}), got {len(ids)}")
    n = len(x)
    mate = _mate_index(ids)
    if not (mate >= 0).any():
        raise ValueError("training needs at least one pair of mates")
    per_cue = [pairwise_chi2(x[:, s]) for s in layout.slices.values()]
    iu = np.triu_indices(n, 1)
    scaled = np.zeros((n, n))
    for d in per_cue:
        med = float(np.median(d[iu]))
        scaled += d / med if med > 0 else d
    np.fill_diagonal(scaled, np.inf)
    pairs = set()
    for i in range(n):
        if mate[i] > i:
            pairs.add((i, int(mate[i]), True))
        row = scaled[i].copy()
        if mate[i] >= 0:
            row[mate[i]] = np.inf
        k = min(hard_negatives, n - 2)
        if k <= 0:
            continue
        hard = np.argpartition(row, k - 1)[:k]
        others = np.flatnonzero(np.isfinite(row))
        rand = rng.choice(others, size=min(k, len(others)), replace=False)
        for j in np.concatenate([hard, rand]):
            j = int(j)
            pairs.add((min(i, j), max(i, j), False))
    arr = sorted(pairs)
    return (np.array([p[0] for p in arr]), np.array([p[1] for p in arr]),
            np.array([p[2] for p in arr], dtype=bool))


def fit_nonnegative_logistic(features: np.ndarray, is_mate: np.ndarray, *,
                             l2: float = L2_PENALTY) -> tuple[np.ndarray, float]:
    """``P(mate) = sigmoid(b - features @ w)`` with ``w >= 0``, class-balanced, by L-BFGS-B.

    Parameters
    ----------
    features : (E, C) float64, non-negative distances
    is_mate : (E,) bool

    Returns
    -------
    w : (C,) float64 >= 0, in the units of ``features``
    b : float, intercept
    """
    from scipy.optimize import minimize

    f = np.asarray(features, dtype=np.float64)
    y = np.asarray(is_mate, dtype=bool)
    if f.ndim != 2 or len(f) != len(y):
        raise ValueError(f"features must be (E, C) with one label each, got {f.shape} and {y.shape}")
    if y.all() or not y.any():
        raise ValueError("the logistic fit needs both mate and non-mate pairs")
    # per-feature scale: the median non-mate distance (over the pairs where the feature is in
    # use: blocked features, e.g. same-mode / cross-mode, are 0 on the other block's pairs)
    scale = np.array([np.median(col[col > 0]) if (col > 0).any() else 1.0 for col in f[~y].T])
    z = f / scale
    sw = np.where(y, 0.5 / y.sum(), 0.5 / (~y).sum())
    sign = np.where(y, 1.0, -1.0)

    def loss(theta):
        w, b = theta[:-1], theta[-1]
        m = sign * (b - z @ w)                       # margin: > 0 is right
        lo = np.logaddexp(0.0, -m)
        g = -sw * sign * (1.0 - 1.0 / (1.0 + np.exp(-m)))  # d loss / d (b - z w)
        grad_w = -(z * g[:, None]).sum(axis=0) + 2 * l2 * w
        return float((sw * lo).sum() + l2 * (w @ w)), np.append(grad_w, g.sum())

    c = f.shape[1]
    theta0 = np.append(np.full(c, 1.0), 1.0)
    res = minimize(loss, theta0, jac=True, method="L-BFGS-B",
                   bounds=[(0.0, None)] * c + [(None, None)])
    if not res.success and not np.isfinite(res.fun):
        raise RuntimeError(f"logistic fit failed: {res.message}")
    return res.x[:-1] / scale, float(res.x[-1])


def learn_cue_weights_logistic(signatures, pair_ids, *, layout: SignatureLayout, rng,
                               cues: tuple[str, ...] | None = None,
                               cost_power: float | None = None) -> dict:
    """Cue weights (logit units) and the intercept of the mate probability (module docstring).

    Two steps: the relative cue weights ``w`` from the logistic model on the per-cue distances
    (linear in them), then the calibration of the matching cost ``(sum_c w_c d_c) ** p``
    (``p = cost_power``, default :data:`~daemon.perception.pairing.matching.COST_POWER`): a one-feature
    logistic model ``sigmoid(b - a * cost)`` on the same pairs. The returned weights are
    ``a ** (1 / p) * w``, so that ``match_socks(..., cost_power=p)`` gives costs in logit units and
    ``sigmoid(b - cost)`` is the calibrated mate probability.

    Parameters
    ----------
    signatures : (n, D) float64, the training pool
    pair_ids : length-n sequence, mates share an id, strays None
    layout : the signatures' layout
    rng : numpy Generator (random negatives)
    cues : cues to use (default all of the layout); the others get weight 0

    Returns
    -------
    dict: ``cue_weights`` {cue: w}, ``confidence_intercept`` b, and training statistics
    """
    cues = tuple(layout.slices) if cues is None else tuple(cues)
    rows, cols, y = training_pairs(signatures, pair_ids, layout=layout, rng=rng)
    feats = cue_distances(signatures, rows, cols, layout=layout, cues=cues)
    power = check_cost_power(COST_POWER if cost_power is None else cost_power)
    w, _ = fit_nonnegative_logistic(feats, y)
    (a,), b = fit_nonnegative_logistic((feats @ w)[:, None] ** power, y)
    if a <= 0:
        raise RuntimeError("the cost calibration found no relation between cost and mates")
    w = w * a ** (1.0 / power)
    weights = {c: 0.0 for c in layout.slices}
    weights.update({c: float(v) for c, v in zip(cues, w)})
    cost = (feats @ w) ** power
    p = 1.0 / (1.0 + np.exp(-(b - cost)))
    return {"cue_weights": weights, "confidence_intercept": b, "cost_power": power,
            "train_pairs": {"mates": int(y.sum()), "non_mates": int((~y).sum())},
            "train_pair_accuracy": float(np.mean((p > 0.5) == y)),
            "rule": "non-negative class-balanced logistic regression of mate vs non-mate on the "
                    "per-cue chi2 distances (all mate pairs; per sock its "
                    f"{HARD_NEGATIVES} nearest non-mates and {HARD_NEGATIVES} random ones), "
                    f"L2 {L2_PENALTY} on median-scaled weights; then the cost (weighted sum) ** "
                    f"{power} calibrated by a one-feature logistic model on the same pairs"}


def learn_mode_cue_weights(pools, *, layout: SignatureLayout, rng,
                           cost_power: float | None = None) -> dict:
    """Same-mode and cross-mode cue weights with one calibrated mate probability.

    Parameters
    ----------
    pools : list of ``(signatures (n, D), pair_ids, modes)``: training pools (mates share an id,
        strays None; ``modes`` one flat mode per sock, see ``pairing.FLAT_MODES``). The mate and
        non-mate pairs of each pool (:func:`training_pairs`) are costed with the same-mode
        weights when both socks lie in the same mode, else with the cross-mode weights.
    layout, rng, cost_power : as :func:`learn_cue_weights_logistic`

    Returns
    -------
    dict: ``cue_weights`` (same mode), ``cross_mode_cue_weights``, ``confidence_intercept``,
    ``cost_power`` and training statistics. One logistic model on the per-cue distances put in
    the same-mode or the cross-mode block (one intercept), then the cost calibration of
    :func:`learn_cue_weights_logistic`.
    """
    power = check_cost_power(COST_POWER if cost_power is None else cost_power)
    cues = tuple(layout.slices)
    feats, ys, sames = [], [], []
    for x, ids, modes in pools:
        labels = mode_labels(modes, len(x))
        rows, cols, y = training_pairs(x, ids, layout=layout, rng=rng)
        feats.append(cue_distances(x, rows, cols, layout=layout))
        ys.append(y)
        sames.append((labels[rows] == labels[cols]) & (labels[rows] >= 0))
    f, y, same = np.vstack(feats), np.concatenate(ys), np.concatenate(sames)
    if not (same & y).any() or not (~same & y).any():
        raise ValueError("learning mode weights needs mates in the same mode and in different "
                         "modes")
    blocked = np.hstack([f * same[:, None], f * ~same[:, None]])
    w, _ = fit_nonnegative_logistic(blocked, y)
    raw_cost = blocked @ w
    (a,), b = fit_nonnegative_logistic(raw_cost[:, None] ** power, y)
    if a <= 0:
        raise RuntimeError("the cost calibration found no relation between cost and mates")
    w = w * a ** (1.0 / power)
    c = len(cues)
    cost = (blocked @ w) ** power
    p = 1.0 / (1.0 + np.exp(-(b - cost)))
    return {"cue_weights": {cue: float(v) for cue, v in zip(cues, w[:c])},
            "cross_mode_cue_weights": {cue: float(v) for cue, v in zip(cues, w[c:])},
            "confidence_intercept": b, "cost_power": power,
            "train_pairs": {"mates_same_mode": int((y & same).sum()),
                            "mates_cross_mode": int((y & ~same).sum()),
                            "non_mates": int((~y).sum())},
            "train_pair_accuracy": float(np.mean((p > 0.5) == y)),
            "rule": "one non-negative class-balanced logistic regression of mate vs non-mate on "
                    "the per-cue chi2 distances, put in a same-mode or a cross-mode block by the "
                    "two socks' flat modes (shared intercept; per training sock its "
                    f"{HARD_NEGATIVES} nearest non-mates and {HARD_NEGATIVES} random ones), "
                    f"L2 {L2_PENALTY} on median-scaled weights; then the cost ** {power} "
                    "calibrated by a one-feature logistic model on the same pairs"}


def mate_probability(cost, intercept: float) -> np.ndarray:
    """``sigmoid(intercept - cost)``: a pair's mate probability from its (logit-unit) cost."""
    c = np.asarray(cost, dtype=np.float64)
    return 1.0 / (1.0 + np.exp(-(intercept - c)))


def right_pairs_possible(pair_ids) -> int:
    """How many right pairs the socks can form: ``k // 2`` per id shared by ``k`` socks (a pair
    of mates gives one; a multipack of identical pairs, scored as interchangeable under one id,
    as many as it has pairs); strays (None) none."""
    counts: dict = {}
    for p in pair_ids:
        if p is not None:
            counts[p] = counts.get(p, 0) + 1
    return sum(k // 2 for k in counts.values())


def precision_recall(matching, pair_ids) -> tuple[float, float]:
    """(precision, recall) of a matching's pairs against true pair ids (None: stray); socks that
    share an id are interchangeable (any two of them form a right pair)."""
    ids = list(pair_ids)
    n_true = right_pairs_possible(ids)
    good = sum(1 for p in matching.pairs if ids[p.i] is not None and ids[p.i] == ids[p.j])
    prec = good / len(matching.pairs) if matching.pairs else 1.0
    return prec, (good / n_true if n_true else float("nan"))


def learn_stray_threshold(signatures, pair_ids, *, cue_weights: dict, layout: SignatureLayout,
                          precision_target: float = 0.99, max_coarse: int = 30,
                          cost_power: float | None = None, modes=None,
                          cross_mode_weights: dict | None = None) -> dict:
    """The stray cost with the most training recall at a precision of ``precision_target`` or more.

    Returns a dict with ``stray_cost`` and the training precision / recall it gives.
    """
    if not 0.0 < precision_target <= 1.0:
        raise ValueError(f"precision_target must be in (0, 1], got {precision_target}")
    ids = list(pair_ids)
    opts = dict(cue_weights=cue_weights, layout=layout, cost_power=cost_power, modes=modes,
                cross_mode_weights=cross_mode_weights)
    full = match_socks(signatures, method="optimal", **opts)
    costs = np.unique([p.cost for p in full.pairs])
    if len(costs) == 0:
        raise ValueError("learn_stray_threshold needs at least two socks")
    cand = costs * (1 + 1e-9)
    points = {}

    def evaluate(idx):
        for i in idx:
            if int(i) not in points:
                m = match_socks(signatures, method="optimal", stray_cost=float(cand[i]), **opts)
                points[int(i)] = precision_recall(m, ids)

    def best_point():
        ok = [i for i, (prec, _) in points.items() if prec >= precision_target]
        return max(ok, key=lambda i: (points[i][1], i)) if ok else None

    # a coarse sweep (at most ``max_coarse`` thresholds), then every candidate up to the next
    # coarse threshold above the best one (each evaluation is a full optimal matching)
    grid = np.unique(np.linspace(0, len(cand) - 1, min(len(cand), max_coarse)).round().astype(int))
    evaluate(grid)
    b = best_point()
    if b is not None:
        above = grid[grid > b]
        evaluate(range(b + 1, int(above[0]) if len(above) else len(cand)))
        b = best_point()
    if b is None:
        b = 0
        evaluate([0])
    best = (float(cand[b]), *points[b])
    return {"stray_cost": best[0], "train_precision": best[1], "train_recall": best[2],
            "precision_target": precision_target, "n_socks": len(ids),
            "n_strays": sum(1 for p in ids if p is None),
            "thresholds_evaluated": len(points),
            "rule": "optimal matching with strays on the training pool for candidate thresholds "
                    "(just above the perfect matching's pair costs: a coarse sweep, then all "
                    "between the best and the next coarse one); the largest recall whose "
                    "precision reaches the target"}


def learn_stray_cost(signatures, pair_ids, *, cue_weights: dict | None = None,
                     layout: SignatureLayout | None = None,
                     cost_power: float | None = None) -> dict:
    """Learn the stray threshold from training socks with known mates.

    For every training sock with a mate we take two costs: to its mate (``mate``), and to its
    nearest sock that is not its mate (``rival``). A threshold ``s`` accepts a true pair when its
    mate cost is <= s and wrongly accepts a stray when a stray's rival cost is <= s. We choose the
    ``s`` that maximises Youden's J = P(mate <= s) - P(rival <= s) and, among ties, the midpoint of
    the widest gap, so both kinds of error stay rare.

    Parameters
    ----------
    signatures : (n, D) float64
    pair_ids : length-n sequence; mates share an id, strays have None

    Returns
    -------
    dict with ``stray_cost`` and the statistics it came from.
    """
    x = weighted_signatures(signatures, layout=layout, cue_weights=cue_weights)
    ids = list(pair_ids)
    if len(ids) != len(x):
        raise ValueError(f"pair_ids needs one entry per signature ({len(x)}), got {len(ids)}")
    d = pairwise_chi2(x) ** check_cost_power(COST_POWER if cost_power is None else cost_power)
    np.fill_diagonal(d, np.inf)
    mate_c, rival_c = [], []
    for i, pid in enumerate(ids):
        others = [j for j, q in enumerate(ids) if j != i and pid is not None and q == pid]
        not_mate = np.array([q is None or q != pid or pid is None for q in ids])
        not_mate[i] = False
        if others:
            mate_c.append(float(d[i, others[0]]))
        if not_mate.any():
            rival_c.append(float(d[i][not_mate].min()))
    if not mate_c or not rival_c:
        raise ValueError("learn_stray_cost needs at least one pair and one non-mate")
    mate_c = np.sort(mate_c)
    rival_c = np.sort(rival_c)
    cand = np.unique(np.concatenate([mate_c, rival_c]))
    j = (np.searchsorted(mate_c, cand, side="right") / len(mate_c)
         - np.searchsorted(rival_c, cand, side="right") / len(rival_c))
    best = np.flatnonzero(j >= j.max() - 1e-12)
    lo = cand[best[0]]
    nxt = cand[cand > lo]
    hi = nxt[0] if len(nxt) else lo
    # widen the accepted side up to the next larger observed cost: midpoint of the gap
    s = 0.5 * (lo + hi)
    return {"stray_cost": float(s), "youden_j": float(j.max()),
            "mate_cost_quantiles": np.quantile(mate_c, [0.5, 0.9, 0.99, 1.0]).tolist(),
            "rival_cost_quantiles": np.quantile(rival_c, [0.0, 0.01, 0.1, 0.5]).tolist(),
            "n_mates": int(len(mate_c)), "n_rivals": int(len(rival_c))}
