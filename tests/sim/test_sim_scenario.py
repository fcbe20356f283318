"""Scenario files: defaults, overrides, and refusals that name the bad key."""

import numpy as np
import pytest

from sim.scenario import Scenario, load_scenario, parse_scenario, sock_states


def test_default_scenario_is_six_pairs_and_a_stray():
    s = load_scenario(None)
    assert (s.pairs, s.strays, s.n_socks) == (6, 1, 13)
    (x0, x1), (y0, y1) = s.view_bounds_m()
    assert x1 - x0 > 1.1 and y1 - y0 > 0.8  # 2560 x 1920 at 2 px/mm, less the margin


def test_initial_states_have_some_inside_out_and_some_bunched():
    s = load_scenario(None)
    modes, inside = sock_states(s, np.random.default_rng(0))
    assert modes.count("bunched") == round(0.25 * 13)
    assert sum(inside) == round(0.35 * 13)
    assert set(modes) <= {"sideways", "heel_up", "heel_down", "bunched"}


def test_toml_tables_and_socks_parse():
    s = parse_scenario({"scenario": {"seed": 4, "pairs": 1, "strays": 0},
                        "camera": {"rate_hz": 1.5},
                        "socks": [{"mode": "bunched", "inside_out": True, "xy_m": [0.1, 0.2]},
                                  {"mode": "heel_up"}]})
    assert s.seed == 4 and s.rate_hz == 1.5
    assert s.socks[0].mode == "bunched" and s.socks[0].xy_m == (0.1, 0.2)
    assert sock_states(s, np.random.default_rng(0)) == (["bunched", "heel_up"], [True, False])


@pytest.mark.parametrize("mapping, match", [
    ({"scenario": {"pears": 3}}, r"scenario\.pears: unknown key"),
    ({"lights": {}}, r"unknown scenario table \[lights\]"),
    ({"scenario": {"pairs": "six"}}, r"scenario\.pairs: expected an integer"),
    ({"camera": {"rate_hz": 0}}, r"camera\.rate_hz: expected > 0"),
    ({"scenario": {"bunched_share": 1.5}}, r"scenario\.bunched_share"),
    ({"scenario": {"pairs": 1, "strays": 0}, "socks": [{"mode": "rolled"}, {}]}, r"socks\[0\]\.mode"),
    ({"scenario": {"pairs": 1, "strays": 0}, "socks": [{}]}, r"lists 1 socks but"),
    ({"scenario": {"pairs": 1, "strays": 0}, "socks": [{"xy_m": [1]}, {}]}, r"socks\[0\]\.xy_m"),
    ({"executive": {"max_actions": 0}}, r"executive\.max_actions"),
])
def test_bad_scenarios_are_refused_naming_the_key(mapping, match):
    with pytest.raises(ValueError, match=match):
        parse_scenario(mapping)


def test_overrides_are_checked():
    assert load_scenario(None, seed=9).seed == 9
    with pytest.raises(ValueError, match="unknown scenario override"):
        load_scenario(None, colour="red")
    assert isinstance(load_scenario(None, seed=None), Scenario)
