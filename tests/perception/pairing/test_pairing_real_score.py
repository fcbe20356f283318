"""Scoring of the real pile photographs (bench/pairing.py): regions named by marked points."""

from __future__ import annotations

import numpy as np
import pytest

from bench.pairing import ImageNoise, regions_of_points, score_pile, spoil
from daemon.perception.pairing.matching import Matching, Pair


def _matching(pairs):
    return Matching(pairs=tuple(Pair(i, j, 1.0, 0.5) for i, j in pairs), strays=(),
                    total_cost=float(len(pairs)), method="optimal")


def test_regions_of_points_inside_near_and_missing():
    a = np.zeros((20, 30), bool)
    a[2:8, 2:8] = True
    b = np.zeros((20, 30), bool)
    b[2:8, 20:28] = True
    # inside a, 2 px right of a's edge (x = 9), inside b, far from both
    got = regions_of_points([a, b], [(4, 4), (9, 5), (22, 3), (15, 15)], tolerance_px=3.0)
    assert got == [0, 0, 1, None]


def test_score_pile_golden():
    # socks 1..6 (pairs (1,2), (3,4), (5,6)); regions: 0 = sock 1, 1 = sock 2, 2 = socks 3 and 4
    # merged, 3 = sock 5, sock 6 missed, 4 = a fragment without any sock
    sock_regions = [0, 1, 2, 2, None, 3]
    m = _matching([(0, 1), (2, 3)])
    sc = score_pile(m, sock_regions)
    assert sc == {"socks_found": 4, "pairs_correct": 1, "pairs_wrong": 1,
                  "regions_with_two_socks": 1}
    # the fragment paired with sock 5's region is wrong; sock 1 with sock 2 right
    sc = score_pile(_matching([(1, 0), (4, 3)]), sock_regions)
    assert sc["pairs_correct"] == 1 and sc["pairs_wrong"] == 1
    # a pair of mates in one merged region is not a found pair
    assert score_pile(_matching([(2, 3)]), sock_regions)["pairs_correct"] == 0


def test_spoil_moves_the_outline_bites_and_relights_deterministically():
    rgb = np.full((200, 300, 3), 100, np.uint8)
    mask = np.zeros((200, 300), bool)
    mask[50:150, 50:250] = True                       # 100 x 200 px at 2 px/mm
    only_out = ImageNoise(boundary_mm=3.0, bite_share=0.0, gain=(1.0, 1.0), channel_sd=0.0)
    areas = set()
    for seed in range(6):
        img, m = spoil(rgb, mask, px_per_mm=2.0, noise=only_out, rng=np.random.default_rng(seed))
        assert (img == rgb).all()
        # the outline moves by at most 3 mm = 6 px: the area stays within that band
        assert 88 * 188 <= m.sum() <= 112 * 212
        areas.add(int(m.sum()))
    assert len(areas) > 1
    bite = ImageNoise(boundary_mm=0.0, bite_share=1.0, bite_radius_mm=(10.0, 10.0),
                      gain=(0.5, 0.5), channel_sd=0.0)
    img, m = spoil(rgb, mask, px_per_mm=2.0, noise=bite, rng=np.random.default_rng(0))
    lost = int(mask.sum() - m.sum())
    assert 0 < lost < np.pi * 20 ** 2 and not (m & ~mask).any()
    assert (img == 50).all()
    again = spoil(rgb, mask, px_per_mm=2.0, noise=bite, rng=np.random.default_rng(0))
    assert (again[1] == m).all()
    with pytest.raises(ValueError, match="preset"):
        ImageNoise.preset("studio")
    assert ImageNoise.preset("exact") is None
