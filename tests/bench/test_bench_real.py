"""The real-photo benchmark (bench/real.py): scoring on hand-made examples, the labels file against
the photo folder, and one photograph end to end through a real daemon."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from bench import real
from daemon.training import real_data


def _square(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


# --------------------------------------------------------------------------------------------
# scoring, golden


def test_match_regions_exact_merge_missed_extra():
    # socks 0..3; region 0 holds sock 0, region 1 holds socks 1 and 2 (a merge), sock 3 lies in
    # no region, region 2 holds nothing (a fragment or a false find)
    regions = [_square(0, 0, 10, 10), _square(20, 0, 40, 10), _square(50, 50, 60, 60)]
    points = [(5, 5), (25, 5), (35, 5), (80, 80)]
    m = real.match_regions(regions, points)
    assert m["points_of_region"] == [[0], [1, 2], []]
    assert m["regions_of_point"] == [[0], [1], [1], []]
    assert m["sock_of_region"] == [0, None, None]
    assert (m["exact"], m["merged"], m["missed"], m["extra"], m["merges"]) == (1, 2, 1, 1, 1)
    assert m["verdict"] == "under"  # 3 regions, 4 socks


@pytest.mark.parametrize("regions, verdict", [
    ([_square(0, 0, 10, 10), _square(20, 0, 30, 10)], "exact"),
    ([_square(0, 0, 30, 10), _square(50, 50, 60, 60)], "wrong"),      # as many, one a merge
    ([_square(0, 0, 10, 10), _square(20, 0, 30, 10), _square(50, 50, 60, 60)], "over"),
    ([_square(0, 0, 30, 10)], "under"),
])
def test_match_regions_verdicts(regions, verdict):
    assert real.match_regions(regions, [(5, 5), (25, 5)])["verdict"] == verdict


def test_point_on_the_contour_counts_and_degenerate_contours_hold_nothing():
    assert real.point_in_contour(_square(0, 0, 10, 10), (10, 5))
    assert not real.point_in_contour(_square(0, 0, 10, 10), (10.5, 5))
    assert not real.point_in_contour(np.array([[0, 0], [5, 5]], float), (2, 2))


def test_view_pairs_right_wrong_and_merged_regions():
    groups = ["a", "a", "b", "b", "c", "c"]
    # regions r0..r4: r0 = sock 0, r1 = sock 1, r2 = socks 2 + 3 merged (None), r3 = sock 4,
    # r4 = nothing; sock 5 not found
    sock_of = {"r0": 0, "r1": 1, "r2": None, "r3": 4, "r4": None}
    sc = real.score_view_pairs([("r1", "r0"), ("r3", "r4")], sock_of, groups)
    assert sc == {"true": 3, "right": 1, "wrong": 1, "proposed": 2}
    # a merged region paired with anything is wrong; the same true pair twice counts once
    sc = real.score_view_pairs([("r2", "r3"), ("r0", "r1"), ("r1", "r0")], sock_of, groups)
    assert sc == {"true": 3, "right": 1, "wrong": 1, "proposed": 3}
    assert real.score_view_pairs([("r0", "r3")], sock_of, groups)["wrong"] == 1


def test_inventory_pairs_by_design_across_photographs():
    # design x shown in photos p1, p2, p3 (mates or the same sock again), y in p4, z in p5 alone
    shown = ["x", "y", "x", "x", "z"]
    entry_of = {1: ("p1", "x"), 2: ("p2", "y"), 3: ("p3", "x"), 4: ("p4", "x"), 5: ("p5", "z"),
                6: ("p1", None), 7: ("p1", "x")}  # 6: a fragment; 7: another region of p1 over the sock
    sc = real.score_inventory_pairs([(3, 1), (4, 2)], entry_of, shown)
    assert sc == {"true": 1, "right": 1, "wrong": 1, "proposed": 2}
    # two pieces of one photograph, a fragment, a stray design: all wrong
    sc = real.score_inventory_pairs([(1, 7), (6, 3), (5, 4)], entry_of, shown)
    assert sc == {"true": 1, "right": 0, "wrong": 3, "proposed": 3}
    # two photographs of the same design, the same sock photographed twice: right
    assert real.score_inventory_pairs([(3, 4)], entry_of, shown)["right"] == 1


def test_end_right():
    assert real.end_right((90, 10), (100, 0), (0, 0))
    assert not real.end_right((40, 0), (100, 0), (0, 0))
    assert not real.end_right((50, 0), (100, 0), (0, 0))  # halfway: not right


def test_one_at_a_time_order_never_repeats_a_design_while_others_wait():
    labels = {n: {"socks": [{"mate_group": n.split("-")[0]}]} for n in ("a-1", "a-2", "a-3", "b-1", "b-2", "c-1")}
    order = real.one_at_a_time_order(list(labels), labels)
    assert order == ["a-1", "b-1", "c-1", "a-2", "b-2", "a-3"]


def _sock_msg(i, contour, *, inside_out=False, mode="sideways", toe=None, touching=False):
    lm = None if toe is None else {"px": list(toe), "theta_rad": 0.0, "confidence": 0.5, "table_m": None,
                                   "yaw_table_rad": None}
    c = np.asarray(contour)
    return {"id": f"top-0-{i}", "contour_px": c.tolist(), "bbox_px": [0, 0, 1, 1], "area_px": 1,
            "centroid_px": c.mean(axis=0).tolist(), "centroid_table_m": None, "touching_others": touching,
            "mode": mode, "inside_out": inside_out, "inside_out_p": 0.5, "bunched_p": 0.1,
            "landmarks": {"opening": None, "heel": None, "toe": lm}, "fit_cost": None, "size_mm": 100.0,
            "width_mm": 30.0}


def test_score_photo_golden():
    # labels at 200 x 100 px, the daemon saw the image at half size (100 x 50)
    label = {"size_wh": [200, 100], "socks": [
        {"point_px": [20, 20], "mate_group": "a", "toe_px": [70, 20], "opening_px": [10, 20], "heel_px": None,
         "pose": "flat", "side": "outside", "truncated": False},
        {"point_px": [20, 70], "mate_group": "a", "toe_px": [70, 70], "opening_px": [10, 70], "heel_px": None,
         "pose": "flat", "side": "outside", "truncated": False},
        {"point_px": [150, 50], "mate_group": "b", "toe_px": None, "opening_px": None, "heel_px": None,
         "pose": "bunched", "side": "outside", "truncated": True}]}
    msg = {"image_size": [100, 50], "px_per_mm": 2.0, "calibrated": False, "socks": [
        _sock_msg(0, _square(0, 0, 40, 20), toe=(34, 10)),                      # toe at the toe end
        _sock_msg(1, _square(0, 30, 40, 45), inside_out=True, toe=(6, 35)),    # wrong end, confident wrong
        _sock_msg(2, _square(60, 10, 90, 40), inside_out=None, mode="bunched", touching=True),
        _sock_msg(3, _square(92, 0, 99, 5), mode=None)]}                        # a fragment
    reply = {"pairs": [{"sock_ids": ["top-0-0", "top-0-1"]}, {"sock_ids": ["top-0-2", "top-0-3"]}],
             "unpairable": ["top-0-1"]}
    row, m = real.score_photo(label, msg, reply)
    assert (row["n_regions"], row["verdict"], row["exact"], row["extra"]) == (4, "over", 3, 1)
    assert row["inside_out"] == {"right": 1, "unsure": 1, "confident_wrong": 1}
    assert row["pose"] == {"bunched_right": 1, "bunched_total": 1, "flat_right": 2, "flat_total": 2,
                           "no_answer": 0}
    assert row["toe_end"] == {"scored": 2, "right": 1, "not_fitted": 0}
    assert row["opening_end"] == {"scored": 2, "right": 0, "not_fitted": 2}
    assert row["inside_out_p_matched"] == [0.5, 0.5, 0.5] and row["bunched_p_matched"] == [0.1, 0.1, 0.1]
    assert row["view_pairs"] == {"true": 1, "right": 1, "wrong": 1, "proposed": 2, "unpairable": 1}
    assert row["touching_flagged"] == 1 and row["merges_flagged"] == 0
    assert row["regions_called_inside_out"] == 1 and row["px_per_mm"] == 2.0 and row["calibrated"] is False
    t = real.total([dict(row, latency_ms=10.0, image_size=[100, 50]), dict(row, latency_ms=30.0, image_size=[100, 50])])
    assert t["exact"] == 6 and t["toe_end"]["right"] == 2
    assert t["latency_ms_p50_by_image_size"] == {"100x50": {"p50": 20.0, "n": 2}}
    assert t["several_socks"] == {"photos": 2, "count_right": 0, "exact": 0}
    assert t["verdicts"] == {"over": 2}


# --------------------------------------------------------------------------------------------
# the labels file


def test_labels_file_follows_its_format_and_the_split():
    doc = json.loads(real_data.LABELS_PATH.read_text())
    assert real_data.label_errors(doc) == []
    labels = real_data.load_labels()
    tune, check = real_data.photos_of(labels, "tune"), real_data.photos_of(labels, "check")
    assert tune and check and not set(tune) & set(check)
    # the lead's split (by scene): the mixed piles and sock15 are checked, the white piles tuned on
    assert "dev/piles-straight_line-20260101_090737.jpg" in check
    assert "dev/piles-straight_line-20260101_091152.jpg" in tune
    assert all(labels[n]["split"] == "check" for n in labels if "sock15" in n or "class-mongo" in n)
    for name, p in labels.items():
        if name.startswith("dev/piles-"):
            groups = [s["mate_group"] for s in p["socks"]]
            # README: pairs (1,2), (3,4), ... from the top
            assert p["n_socks"] == 10 and all(groups[i] == groups[i + 1] for i in range(0, 10, 2))
            assert len(set(groups)) == 5
            assert [s["point_px"][1] for s in p["socks"]] == sorted(s["point_px"][1] for s in p["socks"])


def test_label_errors_name_the_photo_and_field():
    doc = json.loads(real_data.LABELS_PATH.read_text())
    bad = copy.deepcopy(doc)
    name = next(iter(bad["photos"]))
    p = bad["photos"][name]
    p["socks"][0]["point_px"] = [p["size_wh"][0] + 5, 1]
    p["socks"][0]["pose"] = "folded"
    p["n_socks"] += 1
    errors = real_data.label_errors(bad)
    assert any(f"{name} sock 1 point_px" in e and "outside" in e for e in errors)
    assert any(f"{name} sock 1: pose" in e for e in errors)
    assert any(f"{name}: n_socks" in e for e in errors)
    # one scene in both halves
    bad = copy.deepcopy(doc)
    a, b = (n for n in bad["photos"] if "sock12" in n)
    bad["photos"][b]["split"] = "check"
    assert any("lies in both halves" in e for e in real_data.label_errors(bad))
    assert real_data.label_errors({"format": "x"})[0].startswith("format must be")


def test_real_socks_dir_env(monkeypatch, tmp_path):
    monkeypatch.setenv(real_data.ENV_VAR, str(tmp_path))
    assert real_data.real_socks_dir() == tmp_path
    monkeypatch.setenv(real_data.ENV_VAR, str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match="not a folder"):
        real_data.real_socks_dir()


@pytest.fixture(scope="module")
def photo_root():
    root = real_data.real_socks_dir()
    if root is None:
        pytest.skip(f"no real photographs: looked at {real_data.where_looked()}")
    return root


def test_every_photograph_is_labelled_with_its_decoded_size(photo_root):
    import cv2

    names = real_data.scene_photos(photo_root)
    labels = real_data.load_labels()
    assert sorted(labels) == names, "labelled photos differ from the folder's"
    sizes = {}
    for n in names:
        img = cv2.imdecode(np.fromfile(photo_root / n, np.uint8), cv2.IMREAD_COLOR)
        sizes[n] = (img.shape[1], img.shape[0])
    assert real_data.label_errors(json.loads(real_data.LABELS_PATH.read_text()), sizes_wh=sizes) == []
    for n, p in labels.items():
        if p.get("same_image_as"):
            assert (photo_root / n).read_bytes() == (photo_root / p["same_image_as"]).read_bytes()


# --------------------------------------------------------------------------------------------
# end to end


@pytest.mark.network
def test_one_photograph_through_the_daemon(photo_root, tmp_path):
    name = "extra/sock-graveyard/test_proc_2.jpg"
    result = real.main(tmp_path, quick=True, only=[name])
    assert json.loads((tmp_path / "real.json").read_text()) == json.loads(json.dumps(result))
    assert result["data"] == "real" and result["inputs"] == "daemon segmentation"
    assert result["split"]["check"] == [name] and result["split"]["tune"] == []
    row = result["per_photo"][name]
    assert row["image_size"] == [512, 512] and row["n_socks"] == 1
    assert row["exact"] + row["merged"] + row["missed"] == 1
    assert row["verdict"] in ("exact", "over", "under", "wrong")
    assert row["latency_ms"] > 0 and row["calibrated"] is False and row["px_per_mm"] > 0
    assert result["totals"]["check"]["photos"] == 1 and result["totals"]["tune"]["photos"] == 0
    assert result["daemon"]["shutdown"]["exit_code"] == 0
    png = tmp_path / "real_test_proc_2.png"
    assert png.is_file() and 0 < png.stat().st_size < real.OVERLAY_MAX_BYTES
    # the other backgrounds' daemons saw it too (overlays of piles only: none here)
    for background in real.OTHER_BACKGROUNDS:
        other = result["other_backgrounds"][background]
        assert other["totals"]["check"]["photos"] == 1
        assert other["per_photo"][name]["n_socks"] == 1
        assert not (tmp_path / f"real_{background}_test_proc_2.png").exists()
