"""Labelled simulator frames for the classifiers (daemon.training.classify_sim)."""

import numpy as np
import pytest

from daemon.perception.segment.core import region_from_mask
from daemon.training.classify_sim import match_regions


def _box(shape, x0, y0, x1, y1):
    m = np.zeros(shape, bool)
    m[y0:y1, x0:x1] = True
    return m


def test_match_regions_pairs_by_iou_and_drops_poor_or_duplicate_matches():
    shape = (60, 80)
    truth = [_box(shape, 0, 0, 20, 20), _box(shape, 40, 0, 60, 20), _box(shape, 0, 40, 20, 60)]
    regions = [region_from_mask(_box(shape, 0, 0, 20, 18)),      # IoU 0.9 with truth 0
               region_from_mask(_box(shape, 40, 0, 50, 20)),     # IoU 0.5 with truth 1
               region_from_mask(_box(shape, 0, 0, 20, 10)),      # truth 0 again, worse: dropped
               region_from_mask(_box(shape, 60, 40, 80, 60))]    # nothing: dropped
    out = match_regions(regions, truth, min_iou=0.5)
    got = sorted((k, round(iou, 3)) for _, k, iou in out)
    assert got == [(0, 0.9), (1, 0.5)]
    assert match_regions(regions, truth, min_iou=0.6) and all(
        k == 0 for _, k, _ in match_regions(regions, truth, min_iou=0.6))


@pytest.mark.slow
def test_sim_frames_are_segmented_and_labelled():
    from daemon.training.classify_sim import sim_render_items

    stats = {}
    items = list(sim_render_items(n_renders=1, seed=3, socks_per_render=4, stats=stats))
    assert len(items) == 1
    rgb, gt = items[0]
    assert rgb.shape == (1920, 2560, 3) and gt["px_per_mm"] == pytest.approx(2.0)
    assert stats["n_true"] == 4 and stats["n_matched"] >= 3
    modes = {s["mode"] == "bunched" for s in gt["socks"]}
    assert modes == {True, False}           # every state is shown
    for s in gt["socks"]:
        assert np.count_nonzero(gt["instances"] == s["instance"]) > 5000
        assert s["iou"] >= 0.5


def test_sim_render_items_rejects_no_frames():
    from daemon.training.classify_sim import sim_render_items

    with pytest.raises(ValueError, match="n_renders"):
        next(sim_render_items(n_renders=0, seed=0))


def test_train_cli_selects_models_and_sim_frames():
    import argparse

    from daemon.cli.train import DEFAULT_SIM_RENDERS, configure_parser, train

    parser = argparse.ArgumentParser()
    configure_parser(parser)
    args = parser.parse_args(["--only", "inside_out", "bunched", "--sim-renders", "3"])
    assert args.only == ["inside_out", "bunched"] and args.sim_renders == 3
    assert parser.parse_args([]).sim_renders == DEFAULT_SIM_RENDERS
    with pytest.raises(SystemExit):
        parser.parse_args(["--only", "pairing"])
    with pytest.raises(ValueError, match="sim-renders"):
        train(out=None, seed=0, n_socks=10, sim_renders=-1, progress=False)
