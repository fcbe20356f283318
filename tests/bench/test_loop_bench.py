"""The loop benchmark's bookkeeping: oracle rows are reused only on the same simulator."""

import json

from bench import loop


def test_oracle_cache_round_trips_and_is_dropped_when_the_simulator_changes(tmp_path, monkeypatch):
    rows = {0: {"row": {"seed": 0, "complete": True, "looks": 1}, "looks": [{"seq": 1, "socks": []}]}}
    loop._save_oracle_cache(tmp_path, rows, quick=True)
    assert loop._load_oracle_cache(tmp_path, quick=True) == rows
    assert loop._load_oracle_cache(tmp_path, quick=False) == {}         # the full run has its own
    monkeypatch.setattr(loop, "_simulator_key", lambda: "another simulator")
    assert loop._load_oracle_cache(tmp_path, quick=True) == {}
    (tmp_path / "oracle_quick.json").write_text("not json")
    assert loop._load_oracle_cache(tmp_path, quick=True) == {}


def test_aggregate_sums_perception_errors_over_all_looks():
    row = {"complete": False, "wrong_flips": 0, "wrong_flattens": 1, "wrong_pairs": 0,
           "attempts_per_sock": 1.0, "wall_s": 10.0, "sim_s": 5.0,
           "pair_records": [{"proposed": 1, "right": 1, "wrong": 0}],
           "refusals": [{"primitive": "flip", "code": "E_NO_LANDMARK"}]}
    look = {"seq": 1, "missed": [2], "split": [], "merged": [], "phantom": [], "socks": [
        {"id": "a", "true": 0, "said": {}, "truth": {"mode": "sideways", "inside_out": True},
         "bunched": "fp", "inside_out": "tp", "lm_err_mm": {"opening": 3.0, "heel": None, "toe": 4.0},
         "opening_near_toe": False}]}
    out = loop._aggregate([row, row], n_planned=2, quick=True, degraded=[], looks=[look, look])
    errors = out["perception_errors"]
    assert errors["sock_looks"] == 2 and errors["bunched"]["fp"] == 2
    assert errors["pairs"]["proposed"] == 2 and errors["refusals"] == {"flip: E_NO_LANDMARK": 2}
    assert out["completion_rate"] == 0.0 and out["wrong_flattens"] == 2
    assert out["world"].startswith("sockd-world")
    json.dumps(out)  # serialisable as written to loop.json


def test_process_cpu_seconds_are_read_for_this_process_and_none_for_no_process():
    import os
    import time

    before = loop.process_cpu_s(os.getpid())
    assert before is not None and before >= 0.0
    t_end = time.process_time() + 0.3
    while time.process_time() < t_end:      # burn a little CPU
        pass
    assert loop.process_cpu_s(os.getpid()) >= before + 0.2
    assert loop.process_cpu_s(2 ** 22 + 12345) is None


def test_aggregate_reports_cpu_seconds_and_load_when_the_rows_have_them():
    row = {"complete": True, "wrong_flips": 0, "wrong_flattens": 0, "wrong_pairs": 0,
           "attempts_per_sock": 1.0, "wall_s": 10.0, "sim_s": 5.0, "pair_records": [], "refusals": [],
           "cpu_s": {"simulator": 4.0, "daemon": 8.0}, "load_avg": [3.0, 2.0, 1.0]}
    other = {**row, "cpu_s": {"simulator": 6.0, "daemon": 12.0}, "load_avg": [9.0, 2.0, 1.0]}
    out = loop._aggregate([row, other], n_planned=2, quick=True, degraded=[], looks=[])
    assert out["cpu_s_per_scenario"] == {"simulator": 5.0, "daemon": 10.0}
    assert out["load_avg_1min"] == {"min": 3.0, "max": 9.0}
    bare = {k: v for k, v in row.items() if k not in ("cpu_s", "load_avg")}
    out = loop._aggregate([bare], n_planned=1, quick=True, degraded=[], looks=[])
    assert out["cpu_s_per_scenario"] == {} and out["load_avg_1min"] is None
