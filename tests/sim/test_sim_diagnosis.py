"""The perception diagnosis (sim/diagnosis.py): each perceived sock is matched to the true sock
its contour covers, and its outputs are judged against the ground truth."""

import numpy as np
import pytest

from sim import diagnosis
from sim.cell.rules import frame_to_table
from tests.sim.test_sim_rules import table_of

K = np.array([[1000.0, 0.0, 639.5], [0.0, 1000.0, 479.5], [0.0, 0.0, 1.0]])


def to_px(points_m):
    p = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([K[0, 0] * p[:, 0] + K[0, 2], -K[1, 1] * p[:, 1] + K[1, 2]])


def perceived(sid, table, index, *, mode=None, inside_out=False, offsets_m=None, contour_m=None):
    s = table.socks[index]
    contour = table.outline_m(s) if contour_m is None else contour_m
    lms = {}
    for name in ("opening", "heel", "toe"):
        xy = table.landmark_m(s, name) + np.asarray((offsets_m or {}).get(name, (0.0, 0.0)))
        lms[name] = {"table_m": [float(xy[0]), float(xy[1]), 0.0], "theta_rad": 0.0}
    return {"id": sid, "contour_px": to_px(contour).tolist(), "mode": mode or s.mode,
            "inside_out": inside_out, "inside_out_p": 0.9 if inside_out else 0.1,
            "bunched_p": 0.9 if (mode or s.mode) == "bunched" else 0.1, "landmarks": lms}


@pytest.fixture
def table():
    # four 250 x 90 mm flat socks (pairs 0 and 1) and a stray, well apart
    return table_of([(0, "sideways", True), (0, "sideways", False), (1, "heel_up", False),
                     (1, "sideways", False), (None, "sideways", False)],
                    [((-0.45, 0.25), 0.0), ((0.05, 0.25), 0.0), ((-0.45, -0.25), 0.0),
                     ((0.05, -0.25), 0.0), ((0.25, 0.0), 0.0)])


def test_pixel_to_table_inverts_the_camera():
    pts = np.array([[0.1, -0.2], [-0.3, 0.05]])
    np.testing.assert_allclose(diagnosis.pixel_to_table(to_px(pts), k=K, height_m=1.0), pts, atol=1e-12)
    with pytest.raises(ValueError, match="3x3"):
        diagnosis.pixel_to_table(pts, k=np.eye(2), height_m=1.0)


def test_look_record_judges_each_output_against_the_truth(table):
    msg = {"seq": 4, "socks": [
        perceived("a", table, 0, inside_out=None),                       # unsure on an inside-out sock
        perceived("b", table, 1, mode="bunched"),                        # flat called bunched
        perceived("c", table, 2, mode="sideways", offsets_m={"opening": (0.03, 0.04)}),
        perceived("d", table, 3, inside_out=True),                       # rightside-out called inside-out
    ]}
    rec = diagnosis.look_record(msg, table, k=K, height_m=1.0)
    by_id = {r["id"]: r for r in rec["socks"]}
    assert rec["ids"] == {"a": 0, "b": 1, "c": 2, "d": 3}
    assert rec["missed"] == [4] and rec["phantom"] == [] and rec["merged"] == [] and rec["split"] == []
    assert by_id["a"]["inside_out"] == "unsure" and by_id["a"]["bunched"] == "tn"
    assert by_id["b"]["bunched"] == "fp" and "mode" not in by_id["b"]
    assert by_id["c"]["mode"] == "wrong"                                 # heel_up called sideways
    assert by_id["c"]["lm_err_mm"]["opening"] == pytest.approx(50.0, abs=0.1)
    assert by_id["c"]["lm_err_mm"]["toe"] == pytest.approx(0.0, abs=0.1)
    assert by_id["c"]["opening_near_toe"] is False
    assert by_id["d"]["inside_out"] == "fp" and by_id["d"]["mode"] == "right"

    summary = diagnosis.summarize([rec], [], [{"primitive": "flip", "code": "E_NO_LANDMARK"}])
    assert summary["sock_looks"] == 4
    assert summary["bunched"] == {"tp": 0, "fp": 1, "fn": 0, "tn": 3}
    assert summary["inside_out"]["unsure_when_inside_out"] == 1 and summary["inside_out"]["fp"] == 1
    assert summary["inside_out"]["tn"] == 2   # b and c: judged on every truly flat sock
    assert summary["landmarks_mm"]["opening"]["within_35mm"] == pytest.approx(0.75)
    assert summary["segmentation"]["missed"] == 1
    assert summary["refusals"] == {"flip: E_NO_LANDMARK": 1}
    wrong = diagnosis.wrong_decisions([rec, rec])
    assert {w["id"] for w in wrong} == {"a", "b", "c", "d"}
    c = next(w for w in wrong if w["id"] == "c")
    assert c["wrong"] == ["opening > 35 mm off"] and c["looks"] == [0, 1]
    assert c["opening_err_mm"] == pytest.approx([50.0, 50.0], abs=0.1)


def test_swapped_ends_merges_and_phantoms_are_found(table):
    s0, s1 = table.socks[0], table.socks[1]
    both = np.concatenate([table.outline_m(s0), table.outline_m(s1)])
    hull = both[[np.argmin(both[:, 0] + both[:, 1]), np.argmax(both[:, 0] - both[:, 1]),
                 np.argmax(both[:, 0] + both[:, 1]), np.argmin(both[:, 0] - both[:, 1])]]
    # a region spanning socks 0 and 1; sock 2 seen with opening and toe swapped; a region on bare cloth
    swap = table.landmark_m(table.socks[2], "toe") - table.landmark_m(table.socks[2], "opening")
    empty = frame_to_table(np.array([[0, 0], [40, 0], [40, 40], [0, 40]]), (0.5, 0.4), 0.0)
    msg = {"seq": 1, "socks": [
        perceived("m", table, 0, contour_m=hull),
        perceived("s", table, 2, offsets_m={"opening": tuple(swap)}),
        {**perceived("p", table, 3, contour_m=empty), "landmarks": {}},
    ]}
    rec = diagnosis.look_record(msg, table, k=K, height_m=1.0)
    assert rec["merged"] == ["m"]
    assert rec["phantom"] == ["p"]
    assert rec["missed"] == [3, 4]
    s = next(r for r in rec["socks"] if r["id"] == "s")
    assert s["opening_near_toe"] is True


def test_pair_record_counts_right_wrong_and_refused_mates(table):
    msg = {"seq": 2, "socks": [perceived(str(i), table, i) for i in range(5)]}
    look = diagnosis.look_record(msg, table, k=K, height_m=1.0)
    reply = {"frame_seq": 2, "pairs": [{"sock_ids": ["2", "3"]}, {"sock_ids": ["1", "4"]}],
             "strays": ["0"]}
    rec = diagnosis.pair_record(reply, look, table)
    assert (rec["proposed"], rec["right"], rec["wrong"]) == (2, 1, 1)
    assert rec["true_strays_paired"] == 1
    assert rec["strays_with_mate"] == 1        # sock 0 refused while its mate 1 was offered
    assert rec["pairable_true_pairs"] == 1     # sock 0 is inside-out in truth: only pair 1 is
    refused = diagnosis.pair_record({"frame_seq": 2, "pairs": [], "strays": ["2", "3", "4"]}, look, table)
    assert refused["refused_mates"] == [{"true": [2, 3], "modes": ["heel_up", "sideways"]}]
