"""Landmark patch detectors: training on rendered socks, storage, and a fit with appearance."""

from __future__ import annotations

import json

import numpy as np
import pytest

from daemon.perception.modelio import ModelFormatError
from daemon.perception.sockmodel import detect as det
from daemon.perception.sockmodel.model import SockModelFitter, region_from_mask
from daemon.training.sockmodel import LandmarkSample, sample_patches, train_landmark_detectors

PPM = 3.0
MODES = ("sideways", "heel_up", "heel_down", "bunched")


def _place(rendered, *, pad=40, background=(40, 110, 50), seed=0):
    """A rendered sock on a noisy cloth, as a LandmarkSample (+ its landmarks in px)."""
    h, w = rendered.alpha.shape
    rng = np.random.default_rng(seed)
    rgb = np.clip(np.array(background)[None, None, :] +
                  rng.normal(0, 6, (h + 2 * pad, w + 2 * pad, 3)), 0, 255).astype(np.uint8)
    mask = np.zeros(rgb.shape[:2], bool)
    labels = np.zeros(rgb.shape[:2], np.uint8)
    side = np.zeros(rgb.shape[:2], np.uint8)
    sl = (slice(pad, pad + h), slice(pad, pad + w))
    rgb[sl][rendered.alpha] = rendered.rgb[rendered.alpha]
    mask[sl], labels[sl], side[sl] = rendered.alpha, rendered.labels, rendered.side
    marks = {k: v + pad for k, v in rendered.landmarks_px.items()}
    return LandmarkSample(rgb, mask, labels, side, rendered.mode, PPM, rendered.spec.sock_id), marks


@pytest.fixture(scope="module")
def world():
    """Four socks in every mode (rigid, rotated), rendered once for the module (~20 s)."""
    import sim.world.render as world_mod
    from sim.world.specs import sample_sock_specs

    specs = sample_sock_specs(4, rng=7)
    rng = np.random.default_rng(7)
    out = []
    for spec in specs:
        for mode in MODES:
            r = world_mod.render_sock(spec, mode=mode, inside_out=bool(rng.random() < 0.5),
                                      px_per_mm=PPM, rotation_rad=float(rng.uniform(-np.pi, np.pi)),
                                      deform=None, rng=int(rng.integers(1 << 30)))
            out.append(_place(r, seed=int(rng.integers(1 << 30))))
    return out


@pytest.fixture(scope="module")
def detectors(world):
    train = [s for s, _ in world if s.sock_id != world[-1][0].sock_id]
    return train_landmark_detectors(train, rng=0, max_positives=300, max_negatives=600)


@pytest.mark.slow
def test_detectors_beat_chance_on_a_held_out_sock(world, detectors):
    held_out = [s for s, _ in world if s.sock_id == world[-1][0].sock_id]
    aucs = {}
    for sample in held_out:
        for key, (feats, targets) in sample_patches(sample).items():
            config = key.split(":")[1]
            for name, y in targets.items():
                if y.sum() < 2 or (~y).sum() < 2:
                    continue
                p = detectors.svms[f"{config}.{name}"].predict_proba(feats)
                # AUC: chance that a positive patch outranks a negative one
                aucs[f"{config}.{name}"] = float(np.mean(p[y][:, None] > p[~y][None, :]))
    for name in ("sideways.opening", "sideways.toe", "heel.opening", "bunched.inside"):
        assert aucs[name] > 0.75, (name, aucs)


@pytest.mark.slow
def test_fit_with_appearance_finds_the_landmarks(world, detectors):
    fitter = SockModelFitter(detectors)
    errors = []
    for sample, marks in world:
        if sample.sock_id != world[-1][0].sock_id or sample.mode == "bunched":
            continue
        fit = fitter.fit(sample.rgb, region_from_mask(sample.mask), px_per_mm=PPM,
                         mode=sample.mode)
        assert fit.ok, fit.reason
        for name, lm in fit.landmarks.items():
            errors.append(np.linalg.norm(np.array(lm.px) - marks[name]) / PPM)
    assert np.median(errors) < 15.0, errors


def test_detectors_round_trip_and_refuse_other_settings(tmp_path, world):
    small = train_landmark_detectors([s for s, _ in world[:8]], rng=1, max_positives=60,
                                     max_negatives=120)
    small.save(tmp_path)
    back = det.LandmarkDetectors.load(tmp_path)
    assert set(back.svms) == set(small.svms)
    sample = world[0][0]
    feats, _ = next(iter(sample_patches(sample).values()))
    name = next(n for n in small.svms if n.startswith("sideways."))
    assert np.allclose(back.svms[name].predict_proba(feats), small.svms[name].predict_proba(feats))
    meta_path = tmp_path / "landmarks.json"
    meta = json.loads(meta_path.read_text())
    meta["params"]["features"]["lbp_method"] = "default"
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(ModelFormatError, match="lbp_method"):
        det.LandmarkDetectors.load(tmp_path)
    with pytest.raises(FileNotFoundError, match="sockd train"):
        det.LandmarkDetectors.load(tmp_path / "missing")


def test_patch_histograms_hand_example():
    codes = np.zeros((9, 9), np.uint8)
    codes[4, 4] = 3
    mask = np.ones((9, 9), bool)
    mask[:, :4] = False
    crop = det.SockCrop(codes, np.zeros((9, 9), np.uint8), np.full((9, 9), 100, np.float32), mask,
                        (10, 20), np.eye(det.N_COLOUR_BINS)[0], 100.0)
    hist, fill = det.patch_histograms(crop, np.array([[14.0, 24.0]]), radius_px=1.0)
    # the disc of radius 1 holds 5 pixels; the one left of the centre is off the sock
    assert np.isclose(fill[0], 4 / 5)
    assert np.isclose(hist[0, 3], 1 / 4) and np.isclose(hist[0, 0], 3 / 4)
    rel = det.relative_appearance(crop, np.array([[14.0, 24.0]]), radius_px=1.0)
    assert np.allclose(rel, [[0.5, 0.0]])
