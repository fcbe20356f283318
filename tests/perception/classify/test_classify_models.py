"""SVMs, model files, the shipped classifiers and a small training run on held-out socks."""

import json
from pathlib import Path

import numpy as np
import pytest

from daemon.perception.classify.svm import KERNELS, load_svm, save_svm, train_svm
from daemon.perception.modelio import FORMAT_VERSION, ModelFormatError, load_model, save_model

MODELS = Path(__file__).resolve().parents[3] / "daemon" / "models"


def _toy(n=240, d=16, seed=0):
    rng = np.random.default_rng(seed)
    y = rng.random(n) < 0.5
    X = rng.random((n, d))
    X[y, :4] += 0.5
    X /= X.sum(1, keepdims=True)
    return X, y, np.arange(n) // 6


@pytest.mark.parametrize("kernel", KERNELS)
def test_svm_learns_and_numpy_decision_matches_sklearn(kernel):
    from sklearn.svm import SVC

    from daemon.perception.classify.svm import kernel_matrix

    X, y, g = _toy()
    model, cv = train_svm(X[:180], y[:180], g[:180], kernel=kernel, C_grid=(1.0,), gamma_grid=(1.0,))
    assert np.mean(model.predict(X[180:]) == y[180:]) > 0.8
    # the same fit done by sklearn on its precomputed kernel gives the same decision values
    Z = model._prepare(X[:180])
    K = kernel_matrix(Z, Z, kernel=kernel, gamma=model.gamma)
    svc = SVC(kernel="precomputed", C=model.C).fit(K, y[:180])
    Kt = kernel_matrix(model._prepare(X[180:]), Z, kernel=kernel, gamma=model.gamma)
    np.testing.assert_allclose(model.decision_function(X[180:]), svc.decision_function(Kt), atol=1e-6)
    p = model.predict_proba(X[180:])
    assert np.all((p > 0) & (p < 1))
    assert np.mean((p > 0.5) == y[180:]) > 0.75


def test_svm_rejects_bad_training_data():
    X, y, g = _toy(40)
    with pytest.raises(ValueError, match="both classes"):
        train_svm(X, np.zeros(40, bool), g, kernel="linear")
    with pytest.raises(ValueError, match="one entry per row"):
        train_svm(X, y[:10], g, kernel="linear")
    with pytest.raises(ValueError, match="non-negative"):
        train_svm(X - 1, y, g, kernel="chi2")
    with pytest.raises(ValueError, match="unknown kernel"):
        train_svm(X, y, g, kernel="sigmoid")


def test_model_files_round_trip_and_refusals(tmp_path):
    X, y, g = _toy(90)
    model, _ = train_svm(X, y, g, kernel="chi2", C_grid=(1.0,), gamma_grid=(1.0,))
    feats = {"px_per_mm": 2.0, "lbp_method": "default"}
    save_svm(tmp_path / "m", model, kind="test.svm", feature_params=feats, info={"seed": 3})
    loaded, meta = load_svm(tmp_path / "m", kind="test.svm", feature_params=feats)
    np.testing.assert_allclose(loaded.decision_function(X), model.decision_function(X))
    assert meta["info"]["seed"] == 3

    with pytest.raises(ModelFormatError, match=r"features\.px_per_mm: model trained with 2\.0, code uses 3\.0"):
        load_svm(tmp_path / "m", kind="test.svm", feature_params={**feats, "px_per_mm": 3.0})
    with pytest.raises(ModelFormatError, match="kind"):
        load_svm(tmp_path / "m", kind="other", feature_params=feats)
    meta_path = tmp_path / "m.json"
    original = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**original, "format_version": FORMAT_VERSION + 1}))
    with pytest.raises(ModelFormatError, match="format version"):
        load_svm(tmp_path / "m", kind="test.svm", feature_params=feats)
    meta_path.write_text(json.dumps(original))
    npz = tmp_path / "m.npz"
    npz.write_bytes(npz.read_bytes()[:-8] + b"12345678")
    with pytest.raises(ModelFormatError, match="checksum"):
        load_svm(tmp_path / "m", kind="test.svm", feature_params=feats)
    with pytest.raises(FileNotFoundError, match="sockd train"):
        load_model(tmp_path / "missing", kind="test.svm")


def test_model_files_hold_no_objects(tmp_path):
    with pytest.raises(ValueError, match="numeric or bool"):
        save_model(tmp_path / "x", kind="k", arrays={"a": np.array([{"x": 1}], dtype=object)}, params={})


@pytest.fixture(scope="module")
def small_run():
    from daemon.training.classify import small_set_check
    return small_set_check(seed=0)


@pytest.mark.slow
def test_small_training_run_beats_chance_on_held_out_socks(small_run):
    # 2 training pairs, 1 tuning pair, 1 unseen test pair, LBP + chi2: chance is 0.5
    assert small_run["patch_accuracy"] > 0.75, small_run
    assert small_run["sock_accuracy"] >= 5 / 6, small_run


@pytest.mark.slow
def test_retraining_from_seed_reproduces_the_recorded_check(small_run):
    meta = json.loads((MODELS / "inside_out.json").read_text())
    recorded = meta["info"]["small_set_check"]
    if recorded.get("world") != small_run["world"]:
        pytest.skip(f"shipped models were trained on world {recorded.get('world')}, the world is now "
                    f"{small_run['world']}: run `sockd train` to refresh them")
    assert recorded["seed"] == small_run["seed"]
    assert abs(recorded["patch_accuracy"] - small_run["patch_accuracy"]) <= 0.02, (recorded, small_run)
    assert recorded["sock_accuracy"] == small_run["sock_accuracy"]


def test_shipped_models_load_and_classify():
    from daemon.perception.classify.classifiers import SockClassifiers
    from daemon.perception.segment.core import region_from_mask
    from daemon.perception.texture.features import FeatureParams
    from daemon.training.classify import render_small_set

    clf = SockClassifiers.load()
    assert clf.params == FeatureParams()
    item = render_small_set(n_socks=2, seed=11, modes=("sideways",))[0]
    rgb, ppm = item["rgb"], item["px_per_mm"]
    region = region_from_mask(item["mask"])
    res = clf.inside_out(rgb, region, px_per_mm=ppm)
    assert 0.0 <= res.p_inside_out <= 1.0 and res.decision in (True, False, None)
    assert res.n_patches > 10
    assert 0.0 <= clf.bunched(rgb, region, px_per_mm=ppm) <= 1.0
    with pytest.raises(ModelFormatError, match="patch_size_mm"):
        SockClassifiers.load(params=FeatureParams(patch_size_mm=30.0))
