"""``sockd dataset`` and ``daemon.training.datasets.paper_dataset``: arguments, files, reuse."""

import json

import pytest

from daemon.cli import main


def test_dataset_cli_writes_a_small_set(tmp_path):
    out = tmp_path / "set"
    rc = main(["dataset", "--socks", "2", "--out", str(out), "--px-per-mm", "1.0", "--piles", "0",
               "--workers", "1", "--seed", "3"])
    assert rc == 0
    index = json.loads((out / "index.json").read_text())
    assert index["counts"] == {"paper": 16, "pairing": 2, "piles": 0}
    assert index["params"]["seed"] == 3 and index["params"]["px_per_mm"] == 1.0
    assert (out / "contact_sheet.png").stat().st_size > 0
    assert (out / "manifest.json").exists()


@pytest.mark.parametrize("argv, message", [
    (["--socks", "0"], "needs a number >= 1"),
    (["--socks", "two"], "needs a whole number"),
    (["--px-per-mm", "-3"], "between 0.2 and 10"),
    (["--seed", "-1"], "needs a number >= 0"),
])
def test_dataset_cli_rejects_bad_arguments(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        main(["dataset", "--out", str(tmp_path / "x"), *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_dataset_cli_odd_socks_is_a_clear_error(tmp_path, caplog):
    rc = main(["dataset", "--socks", "3", "--out", str(tmp_path / "x")])
    assert rc == 2
    assert "even" in caplog.text
    assert not (tmp_path / "x" / "index.json").exists()


def test_paper_dataset_builds_once_and_reuses(tmp_path, monkeypatch):
    from daemon.training.datasets import paper_dataset
    from sim.world import dataset
    kw = dict(n_socks=2, seed=1, root=tmp_path, px_per_mm=0.6, size_wh=(480, 360), n_piles=0,
              pairing_set=False, workers=1)
    first = paper_dataset(**kw)
    manifest = first / "manifest.json"
    stamp = manifest.stat().st_mtime_ns
    assert paper_dataset(**kw) == first and manifest.stat().st_mtime_ns == stamp   # reused
    monkeypatch.setattr(dataset, "GENERATOR_VERSION", "sockd-world-test")
    again = paper_dataset(**kw)                                                    # stale: rebuilt
    assert again == first and json.loads(manifest.read_text())["generator_version"] == "sockd-world-test"
    with pytest.raises(ValueError, match="unknown make_dataset options"):
        paper_dataset(n_socks=2, root=tmp_path, colour="red")
    assert [p.name for p in tmp_path.iterdir()] == [first.name]     # swapped in whole, nothing left


def test_paper_dataset_refuses_to_overwrite_a_newer_world(tmp_path, monkeypatch):
    from daemon.training.datasets import paper_dataset
    from sim.world import dataset
    kw = dict(n_socks=2, seed=1, root=tmp_path, px_per_mm=0.6, size_wh=(480, 360), n_piles=0,
              pairing_set=False, workers=1)
    monkeypatch.setattr(dataset, "GENERATOR_VERSION", "sockd-world-9.1")
    made = paper_dataset(**kw)
    stamp = (made / "manifest.json").stat().st_mtime_ns
    monkeypatch.setattr(dataset, "GENERATOR_VERSION", "sockd-world-9.0")    # an older checkout
    with pytest.raises(RuntimeError, match="newer generator sockd-world-9.1"):
        paper_dataset(**kw)
    assert (made / "manifest.json").stat().st_mtime_ns == stamp
    monkeypatch.setattr(dataset, "GENERATOR_VERSION", "sockd-world-9.10")   # 9.10 > 9.1
    paper_dataset(**kw)
    assert json.loads((made / "manifest.json").read_text())["generator_version"] == "sockd-world-9.10"


def test_a_sock_that_fits_only_rigid_is_rendered_rigid_at_the_base_margin(monkeypatch):
    """Deformation can grow a large sock past the frame; the last, rigid try must not inherit the
    margin grown for the deformed tries (it made make_dataset refuse large socks at 3 px/mm)."""
    import numpy as np

    from sim.world import dataset
    from sim.world.specs import sample_sock_specs

    spec = sample_sock_specs(2, rng=np.random.default_rng(0))[0]
    margins = []

    def fake_rotation(outline, *, px_per_mm, size_wh, rng, rotation_range_rad, margin_px):
        margins.append(margin_px)
        if margin_px > 40.0:
            raise ValueError("does not fit")
        return 0.0

    class Rendered:
        def __init__(self, rigid):
            self.alpha = np.zeros((100, 100) if rigid else (2000, 2000), bool)

    monkeypatch.setattr(dataset, "rotation_that_fits", fake_rotation)
    monkeypatch.setattr(dataset, "render_sock", lambda spec, *, deform, **kw: Rendered(deform is None))
    sock = dataset._render_fitting(spec, mode="sideways", inside_out=False, px_per_mm=3.0,
                                   size_wh=(1280, 960), rng=np.random.default_rng(1),
                                   difficulty=dataset.DEFAULT_DIFFICULTY, rotation_range=(0.0, 0.0))
    assert sock.alpha.shape == (100, 100)
    assert margins[-1] == 30.0 and max(margins) > 40.0


def test_dataset_cli_unknown_looks_is_a_clear_error(tmp_path, caplog):
    rc = main(["dataset", "--socks", "2", "--out", str(tmp_path / "x"), "--looks", "glossy"])
    assert rc == 2
    assert "unknown looks preset" in caplog.text and "photo" in caplog.text
    assert not (tmp_path / "x" / "index.json").exists()


def test_paper_dataset_keeps_each_looks_in_its_own_folder(tmp_path):
    from daemon.training.datasets import paper_dataset
    from sim.world.shading import PHOTO_LOOKS
    kw = dict(n_socks=2, seed=1, root=tmp_path, px_per_mm=0.6, size_wh=(480, 360), n_piles=0,
              pairing_set=False, workers=1)
    classic = paper_dataset(**kw)
    photo = paper_dataset(looks=PHOTO_LOOKS, **kw)
    assert photo != classic and photo.name.endswith("_looks-photo")
    assert "looks" not in json.loads((classic / "manifest.json").read_text())["params"]
    assert json.loads((photo / "manifest.json").read_text())["params"]["looks"]["name"] == "photo"
