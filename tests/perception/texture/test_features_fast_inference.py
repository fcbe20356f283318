"""Fast inference: sparse chi-squared distances to fixed references and the classifiers' float32
decision path, against the float64 reference implementations."""

import numpy as np
import pytest

from daemon.perception.texture.distance import ReferenceHistograms, chi2_distances


def _sparse_histograms(n, d, *, fill, rng):
    counts = rng.integers(1, 50, (n, d)) * (rng.random((n, d)) < fill)
    counts[counts.sum(1) == 0, 0] = 1
    return counts / counts.sum(1, keepdims=True)


def test_reference_histograms_golden():
    ref = ReferenceHistograms(np.array([[0.0, 1.0], [0.5, 0.5], [1.0, 0.0]]), dtype=np.float64)
    d = ref.chi2_distances(np.array([[1.0, 0.0], [0.5, 0.5]]))
    # [1, 0] vs [0, 1]: 1 + 1; vs [.5, .5]: .25 / 1.5 + .25 / .5; vs itself: 0
    np.testing.assert_allclose(d, [[2.0, 0.25 / 1.5 + 0.5, 0.0],
                                   [0.25 / 1.5 + 0.5, 0.0, 0.25 / 1.5 + 0.5]], atol=1e-15)
    assert d.dtype == np.float64 and d.shape == (2, 3)


@pytest.mark.parametrize("dtype, atol", [(np.float64, 1e-12), (np.float32, 1e-5)])
def test_reference_histograms_equal_dense_chi2(dtype, atol):
    rng = np.random.default_rng(0)
    X = _sparse_histograms(40, 256, fill=0.4, rng=rng)
    Y = _sparse_histograms(300, 256, fill=0.6, rng=rng)
    Y[:3] = X[:3]  # identical rows: distance 0, never negative
    got = ReferenceHistograms(Y, dtype=dtype).chi2_distances(X)
    expected = chi2_distances(X, Y)
    assert got.dtype == dtype
    np.testing.assert_allclose(got, expected, atol=atol, rtol=0)
    assert got.min() >= 0 and np.all(np.diag(got[:3, :3]) <= atol)


def test_reference_histograms_bad_inputs():
    ref = ReferenceHistograms(np.ones((2, 4)) / 4)
    with pytest.raises(ValueError, match="needs 4 bins"):
        ref.chi2_distances(np.ones((1, 3)) / 3)
    with pytest.raises(ValueError, match="negative"):
        ref.chi2_distances(np.array([[0.5, 0.5, -0.1, 0.1]]))
    with pytest.raises(ValueError, match="float32 or float64"):
        ReferenceHistograms(np.ones((2, 4)), dtype=np.int32)
    with pytest.raises(ValueError, match="2-D"):
        ReferenceHistograms(np.ones(4))


@pytest.fixture(scope="module")
def classifiers():
    from daemon.perception.classify.classifiers import SockClassifiers

    try:
        return SockClassifiers.load()
    except (FileNotFoundError, ValueError) as exc:
        pytest.skip(f"shipped classifiers unavailable: {exc}")


def test_classifier_fast_decision_matches_svm(classifiers):
    rng = np.random.default_rng(1)
    svm = classifiers.inside_out_svm
    # patch-like histograms: mixtures of support vectors, and fresh sparse ones
    mix = rng.dirichlet(np.full(5, 0.5), size=60) @ svm.support_vectors[rng.choice(
        len(svm.support_vectors), 5, replace=False)]
    X = np.vstack([mix, _sparse_histograms(30, svm.n_features, fill=0.4, rng=rng)])
    fast = classifiers._decision("inside_out", svm, X)
    reference = svm.decision_function(X)
    assert fast.shape == reference.shape == (90,)
    # float32 distances (~2e-6) through gamma ~6 and the dual coefficients: < 5e-4 here
    np.testing.assert_allclose(fast, reference, atol=5e-4, rtol=0)
    assert reference.std() > 0.01  # the comparison is not of constants
    with pytest.raises(ValueError, match="expects"):
        classifiers._decision("inside_out", svm, X[:, :10])


def test_classifier_outputs_match_float64_reference_on_a_sock(classifiers):
    from bench.daemon_bench import synthetic_frame
    from daemon.perception.segment.core import segment_socks
    from daemon.perception.texture.features import bunched_features

    rgb, _ = synthetic_frame(1, seed=2, size_wh=(640, 480))
    regions = segment_socks(rgb, px_per_mm=1.0)
    assert regions, "the synthetic scene should segment"
    region = max(regions, key=lambda r: r.area_px)
    got = classifiers.inside_out(rgb, region, px_per_mm=1.0)
    got_bunched = classifiers.bunched(rgb, region, px_per_mm=1.0)
    view, X = classifiers._features(rgb, region, 1.0)
    expected = classifiers.inside_out_from_patches(
        X, source_px_per_mm=1.0, decisions=classifiers.inside_out_svm.decision_function(X))
    assert got.n_patches == expected.n_patches > 0
    assert abs(got.p_inside_out - expected.p_inside_out) < 1e-5
    assert (got.decision, got.unsure) == (expected.decision, expected.unsure)
    x = bunched_features(view, classifiers.params, patch_lbp=X)
    assert abs(got_bunched - float(classifiers.bunched_svm.predict_proba(x[None, :])[0])) < 1e-5
