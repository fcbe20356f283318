"""The inside-out evidence gate: unsure on evidence unlike training, sure on the world's own
socks; splits by pair."""

import glob
from pathlib import Path

import cv2
import numpy as np
import pytest

from daemon.perception.classify.classifiers import GATE_RULES, UNSURE_REASONS, EvidenceGate, SockClassifiers
from daemon.perception.classify.svm import SvmModel
from daemon.training.classify import SockSample, split_by_pair
from daemon.training.real_data import real_socks_dir


def _toy_classifiers(*, max_patch_distance=0.5, **rules):
    """A 4-bin 'SVM' that calls a patch inside out when bin 0 outweighs bin 1; reference
    patches near (0.5, 0.5, 0, 0)."""
    sv = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    svm = SvmModel(kernel="linear", support_vectors=sv, dual_coef=np.array([4.0, -4.0]),
                   intercept=0.0, gamma=1.0, C=1.0, platt_a=1.0, platt_b=0.0)
    reference = np.array([[0.5, 0.5, 0.0, 0.0], [0.7, 0.3, 0.0, 0.0], [0.3, 0.7, 0.0, 0.0]])
    gate = EvidenceGate(max_patch_distance=max_patch_distance, **{**GATE_RULES, **rules})
    from daemon.perception.texture.features import FeatureParams
    return SockClassifiers(params=FeatureParams(), inside_out_svm=svm, sock_platt=(2.0, 0.0),
                           gate=gate, reference_patches=reference, bunched_svm=None, info={})


def _patches(n, first, rng):
    x = np.zeros((n, 4))
    x[:, 0] = np.clip(first + rng.normal(0, 0.02, n), 0, 1)
    x[:, 1] = 1 - x[:, 0]
    return x


def test_gate_answers_on_familiar_evidence_and_says_why_it_does_not():
    rng = np.random.default_rng(0)
    clf = _toy_classifiers()
    inside = clf.inside_out_from_patches(_patches(20, 0.7, rng), source_px_per_mm=3.0)
    outside = clf.inside_out_from_patches(_patches(20, 0.3, rng), source_px_per_mm=3.0)
    assert inside.decision is True and inside.p_inside_out > 0.8 and inside.unsure is None
    assert outside.decision is False and outside.p_inside_out < 0.2
    assert inside.familiar_share == 1.0
    few = clf.inside_out_from_patches(_patches(5, 0.7, rng), source_px_per_mm=3.0)
    assert (few.decision, few.unsure) == (None, "few_patches")
    coarse = clf.inside_out_from_patches(_patches(20, 0.7, rng), source_px_per_mm=1.0)
    assert (coarse.decision, coarse.unsure) == (None, "coarse_image")
    # patches far from every reference patch (mass in bins 2, 3) count as no evidence
    odd = np.tile([0.6, 0.0, 0.4, 0.0], (20, 1))
    strange = clf.inside_out_from_patches(odd, source_px_per_mm=3.0)
    assert (strange.decision, strange.unsure, strange.familiar_share) == (None, "unfamiliar", 0.0)
    assert strange.p_inside_out == 0.5
    # a third unfamiliar: an answer, its probability pulled towards 0.5 by that share
    mixed = clf.inside_out_from_patches(np.vstack([_patches(20, 0.7, rng), odd[:10]]),
                                        source_px_per_mm=3.0)
    assert mixed.familiar_share == pytest.approx(2 / 3)
    assert 0.5 < mixed.p_inside_out < inside.p_inside_out and mixed.decision is True
    weak = clf.inside_out_from_patches(_patches(20, 0.53, rng), source_px_per_mm=3.0)
    assert (weak.decision, weak.unsure) == (None, "margin")
    assert {few.unsure, coarse.unsure, strange.unsure, weak.unsure} == set(UNSURE_REASONS)
    empty = clf.inside_out_from_patches(np.zeros((0, 4)), source_px_per_mm=3.0)
    assert (empty.p_inside_out, empty.decision) == (0.5, None)


def test_gate_rejects_bad_rules():
    with pytest.raises(ValueError, match="max_patch_distance"):
        EvidenceGate(max_patch_distance=0.0)
    with pytest.raises(ValueError, match="reject_margin"):
        EvidenceGate(max_patch_distance=1.0, reject_margin=0.5)
    with pytest.raises(ValueError, match="min_familiar_share"):
        EvidenceGate(max_patch_distance=1.0, min_familiar_share=1.5)


def _sample(sock_id, pair_id):
    return SockSample(image=f"s{sock_id}", sock_id=sock_id, pair_id=pair_id, mode="sideways",
                      inside_out=bool(sock_id % 2), lbp=np.zeros((0, 4)), bunched_x=None)


def test_split_by_pair_keeps_mates_together():
    samples = [_sample(s, s // 2) for s in range(40) for _ in range(3)] + [_sample(99, -100)]
    train, tune, test = split_by_pair(samples, rng=np.random.default_rng(3))
    pairs = [{s.pair_id for s in part} for part in (train, tune, test)]
    assert not (pairs[0] & pairs[1] or pairs[0] & pairs[2] or pairs[1] & pairs[2])
    assert sum(len(p) for p in pairs) == 21
    # cuts at the rounded cumulative shares of 21 pairs: 0.5 -> 10 (10.5 to even), 0.65 -> 14
    assert [len(p) for p in pairs] == [10, 4, 7]
    assert len(train) + len(tune) + len(test) == len(samples)
    with pytest.raises(ValueError, match="cannot fill"):
        split_by_pair(samples[:3], rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="positive"):
        split_by_pair(samples, rng=np.random.default_rng(0), shares=(1.0, 0.0))


@pytest.fixture(scope="module")
def shipped():
    return SockClassifiers.load()


def _knit_dir() -> Path:
    root = real_socks_dir()
    if root is None or not (root / "knit").is_dir():
        pytest.skip("real knit close-ups not found ($SOCKD_REAL_SOCKS or ../shared/real-socks/knit)")
    return root / "knit"


# the close-ups are about 10 px/mm; the classifiers are trained for scales off by x0.75-x1.33
# (read as 2 px/mm, five times off, knit-hole's big loops pass for purl bumps: not covered)
@pytest.mark.parametrize("px_per_mm", [7.0, 10.0, 13.0])
def test_a_real_knit_patch_is_not_called_inside_out(shipped, px_per_mm):
    from daemon.perception.segment.core import region_from_mask

    paths = sorted(glob.glob(str(_knit_dir() / "*.png")))
    assert len(paths) == 5
    for path in paths:
        rgb = np.ascontiguousarray(cv2.imread(path, cv2.IMREAD_COLOR)[:, :, ::-1])
        mask = np.zeros(rgb.shape[:2], bool)
        mask[3:-3, 3:-3] = True
        r = shipped.inside_out(rgb, region_from_mask(mask), px_per_mm=px_per_mm)
        assert r.decision is not True, (path, px_per_mm, r)


def test_a_synthetic_inside_out_sock_is_called_inside_out(shipped):
    from daemon.perception.segment.core import region_from_mask
    from daemon.training.classify import render_small_set

    items = render_small_set(n_socks=2, seed=23, modes=("sideways",))
    for item in items:
        r = shipped.inside_out(item["rgb"], region_from_mask(item["mask"]), px_per_mm=item["px_per_mm"])
        assert r.unsure is None and r.decision is item["inside_out"], (item["inside_out"], r)
        assert r.familiar_share > 0.9


def test_pair_group_keeps_a_multipack_together_and_strays_apart():
    from daemon.training.classify import pair_group

    # two pairs of one multipack share the design: one group; a stray is its own
    a = pair_group({"sock_id": 0, "pair_id": 0, "design_id": 7})
    b = pair_group({"sock_id": 3, "pair_id": 1, "design_id": 7})
    other = pair_group({"sock_id": 4, "pair_id": 2, "design_id": 8})
    stray = pair_group({"sock_id": 9, "pair_id": None, "design_id": 9})
    assert a == b != other and stray < 0 and stray != pair_group({"sock_id": 10, "pair_id": None})
    assert pair_group({"sock_id": 5, "pair_id": 3}) == 3
