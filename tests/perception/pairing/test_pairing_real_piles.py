"""Real white socks paired in one view: the two white pile photographs (tune split).

``dev/piles-straight_line-20260101_091152.jpg`` and ``..._091201.jpg`` each show ten white socks
in a column that differ only in small details (a logo, a grey heel, a cuff band). The daemon's segmentation still merges them (issue 15, another branch's
work), so this test cuts the socks out itself from one labelled point per sock
(``daemon/training/real_labels.json``, which also names each sock's mate group) by the documented,
deterministic procedure of ``bench.pairing.point_seeded_masks`` (GrabCut in a window between
the neighbours' points): masks imperfect the way a segmentation's are (a dark logo or grey heel
on the outline lost, a shadow taken in). The scale is estimated from the socks' own lengths
(``bench.pairing.own_length_scale``). Then the daemon's own pairing (``handlers.pair_socks``:
the shipped model, its stray threshold, flat modes unknown) must propose every true pair and
nothing else. No position reaches the pairing: the socks are shuffled first.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bench.common import load_real_photo
from bench.pairing import REAL_WHITE_PILES, labelled_pile, own_length_scale, point_seeded_masks
from daemon.node.handlers import pair_socks
from daemon.perception.pairing.signature import sock_signature
from daemon.training.real_data import real_socks_dir, where_looked


def test_point_seeded_masks_golden():
    # two bright blobs on a darker textured cloth, one point in each
    rng = np.random.default_rng(0)
    rgb = np.clip(rng.normal(120, 8, (400, 400, 3)), 0, 255).astype(np.uint8)
    cv2.ellipse(rgb, (200, 100), (120, 40), 0, 0, 360, (235, 235, 235), -1)
    cv2.ellipse(rgb, (200, 260), (120, 40), 0, 0, 360, (230, 230, 240), -1)
    masks = point_seeded_masks(rgb, [(200, 100), (200, 260)])
    for m, (cx, cy) in zip(masks, [(200, 100), (200, 260)]):
        truth = np.zeros((400, 400), np.uint8)
        cv2.ellipse(truth, (cx, cy), (120, 40), 0, 0, 360, 1, -1)
        iou = (m & truth.astype(bool)).sum() / (m | truth.astype(bool)).sum()
        assert iou > 0.9, iou
    assert not (masks[0] & masks[1]).any()


@pytest.mark.parametrize("photo", REAL_WHITE_PILES)
def test_real_white_pile_pairs_through_the_daemons_pairing(photo):
    root = real_socks_dir()
    if root is None:
        pytest.skip(f"real sock photographs not found (looked at {where_looked()})")
    rgb, scale = load_real_photo(root / "dev" / photo)
    points, groups = labelled_pile(photo, scale)
    masks = point_seeded_masks(rgb, points)
    px_per_mm = own_length_scale(masks)
    order = np.random.default_rng(7).permutation(len(masks))
    ids = [f"sock{int(k)}" for k in order]
    signatures = [sock_signature(rgb, masks[k], px_per_mm=px_per_mm) for k in order]
    pairs, strays = pair_socks(ids, signatures, modes=None)
    named = sorted(tuple(sorted(groups[int(s[4:])] for s in p["sock_ids"])) for p in pairs)
    assert named == sorted((g, g) for g in set(groups)), (named, strays)
