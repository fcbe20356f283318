"""Sock world scenes and data set: determinism, documented files, ground truth consistency."""

import json

import numpy as np
import pytest

from sim.world import compose_scene, load_dataset, make_dataset, render_sock, sample_sock_specs
from sim.world.dataset import dataset_index


def test_render_and_scene_are_deterministic_for_a_seed():
    spec = sample_sock_specs(2, rng=3)[1]
    a = render_sock(spec, mode="bunched", inside_out=True, px_per_mm=2.0, rotation_rad=0.4, rng=9)
    b = render_sock(spec, mode="bunched", inside_out=True, px_per_mm=2.0, rotation_rad=0.4, rng=9)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.labels, b.labels)
    sa = compose_scene([a], rng=5, size_wh=(640, 480))
    sb = compose_scene([b], rng=5, size_wh=(640, 480))
    assert sa.jpeg == sb.jpeg and sa.ground_truth == sb.ground_truth
    sc = compose_scene([a], rng=6, size_wh=(640, 480))
    assert sc.jpeg != sa.jpeg


def test_scene_ground_truth_is_consistent():
    specs = sample_sock_specs(4, rng=8)
    socks = [render_sock(s, mode=m, inside_out=False, px_per_mm=1.0, rng=k)
             for k, (s, m) in enumerate(zip(specs, ["sideways", "heel_up", "heel_down", "bunched"]))]
    scene = compose_scene(socks, rng=2, background="light_floor", size_wh=(800, 600))
    gt = scene.ground_truth
    assert scene.rgb.shape == (600, 800, 3) and scene.rgb.dtype == np.uint8
    assert [s["instance"] for s in gt["socks"]] == [1, 2, 3, 4]
    for s in gt["socks"]:
        mask = scene.instances == s["instance"]
        assert mask.sum() == s["area_px"]             # no overlap: every pixel kept
        x0, y0, x1, y1 = s["bbox_px"]
        ys, xs = np.nonzero(mask)
        assert (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1) == (x0, y0, x1, y1)
        for name, lm in s["landmarks"].items():
            x, y = lm["px"]
            assert mask[int(round(y)), int(round(x))], name
            np.testing.assert_allclose(lm["mm"], np.array(lm["px"]) / gt["px_per_mm"], atol=0.01)
    assert set(np.unique(scene.labels)) <= {0, 1, 2, 3, 4}
    assert ((scene.labels > 0) == (scene.instances > 0)).all()


def test_scene_bad_arguments():
    spec = sample_sock_specs(2, rng=0)[0]
    sock = render_sock(spec, mode="sideways", inside_out=False, px_per_mm=1.0, rng=0)
    with pytest.raises(ValueError, match="at least one"):
        compose_scene([], rng=0)
    with pytest.raises(ValueError, match="unknown background"):
        compose_scene([sock], rng=0, background="lava")
    big = render_sock(spec, mode="heel_up", inside_out=False, px_per_mm=3.0, rng=0, rotation_rad=0.7)
    with pytest.raises(ValueError, match="does not fit"):
        compose_scene([big], rng=0, size_wh=(320, 240))


def test_make_dataset_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="n_socks must be an integer >= 1"):
        make_dataset(tmp_path, n_socks=0)
    with pytest.raises(ValueError, match="px_per_mm"):
        make_dataset(tmp_path, n_socks=2, px_per_mm=0.0)
    with pytest.raises(ValueError, match="even"):
        make_dataset(tmp_path, n_socks=3)


def _file_bytes(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_small_dataset_writes_documented_files_and_is_deterministic(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    kw = dict(n_socks=2, seed=4, px_per_mm=1.0, size_wh=(640, 480), n_piles=1, pile_socks=2,
              piles_px_per_mm=0.5)
    index = make_dataset(a, workers=1, **kw)
    make_dataset(b, workers=2, **kw)       # a process pool gives the same bytes
    files_a = _file_bytes(a)
    assert files_a == _file_bytes(b)
    assert index["counts"] == {"paper": 16, "pairing": 2, "piles": 1}
    for name in ("index.json", "manifest.json", "specs.json", "contact_sheet.png"):
        assert name in files_a
    assert json.loads(files_a["manifest.json"])["generator_version"] == index["generator_version"]
    stems = [e["truth"][:-5] for e in index["images"]]
    for stem in stems:
        for suffix in (".jpg", ".json", "_mask.png", "_labels.png", "_side.png"):
            assert stem + suffix in files_a, stem + suffix
    # the 8 configurations of each sock are all there
    configs = {(e["socks"][0]["sock_id"], e["socks"][0]["mode"], e["socks"][0]["inside_out"])
               for e in index["images"] if e["set"] == "paper"}
    assert len(configs) == 16
    # loading gives back images and maps that agree with the truth
    n = 0
    for rgb, gt in load_dataset(a, subset=None):
        n += 1
        assert rgb.shape == (gt["height"], gt["width"], 3)
        assert gt["mask"].shape == rgb.shape[:2] and gt["labels"].shape == rgb.shape[:2]
        for s in gt["socks"]:
            for lm in s["landmarks"].values():
                x, y = lm["px"]
                assert gt["instances"][int(round(y)), int(round(x))] == s["instance"]
        if gt["socks"][0]["mode"] == "bunched":
            assert set(np.unique(gt["side"][gt["mask"]])) == {1, 2}
    assert n == len(index["images"]) == len(dataset_index(a)["images"])
    with pytest.raises(ValueError, match="subset"):
        next(load_dataset(a, subset="train"))


def test_paper_modes_subset_writes_the_full_sets_images(tmp_path):
    # calibration probes generate only the flat socks: those images must be the full set's own
    kw = dict(n_socks=2, seed=4, px_per_mm=0.8, size_wh=(320, 240), pairing_set=False, n_piles=0,
              workers=1)
    make_dataset(tmp_path / "full", **kw)
    index = make_dataset(tmp_path / "flat", paper_modes=("heel_up",), **kw)
    assert index["counts"]["paper"] == 4 and index["params"]["paper_modes"] == ["heel_up"]
    for entry in index["images"]:
        assert (tmp_path / "flat" / entry["image"]).read_bytes() == \
            (tmp_path / "full" / entry["image"]).read_bytes(), entry["image"]
    with pytest.raises(ValueError, match="paper_modes"):
        make_dataset(tmp_path / "bad", paper_modes=("upside_down",), **kw)


def test_the_default_sets_long_mirrored_sock_fits(tmp_path):
    """Sock 5 of the default set (100 socks, seed 0) is long; mirrored, its extent at a rotation
    fitted to the unmirrored outline overflowed the frame on every try (make_dataset failed)."""
    from sim.world.dataset import _make_image, _tasks
    from sim.world.difficulty import DEFAULT_DIFFICULTY

    specs = sample_sock_specs(100, rng=np.random.default_rng([0, 99]))
    tasks = _tasks(specs, out_dir=tmp_path, seed=0, px_per_mm=3.0, size_wh=(1280, 960),
                   difficulty=DEFAULT_DIFFICULTY, pairing_set=True, n_piles=0, piles_px_per_mm=1.0,
                   pile_socks=10)
    task = next(t for t in tasks if t["set"] == "pairing" and t["stem"] == "sock005")
    entry, _ = _make_image(task)
    assert entry["image"] == "pairing/sock005.jpg" and (tmp_path / "pairing" / "sock005.jpg").exists()
