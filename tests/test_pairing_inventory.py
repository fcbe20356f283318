"""The inventory with the version-2 signature layout: old (version-1) files are refused clearly,
new signatures round-trip and pair with the learned model's calibrated confidence."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from daemon.inventory import APPLICATION_ID, SCHEMA_VERSION, Inventory, InventoryError
from daemon.perception.pairing import default_layout, load_pairing_model
from daemon.perception.pairing_learn import mate_probability


def test_version_1_inventory_is_refused_with_the_reason(tmp_path):
    assert SCHEMA_VERSION == 2
    path = tmp_path / "v1.sqlite"
    Inventory(path).close()
    con = sqlite3.connect(path)
    con.execute("PRAGMA user_version = 1")
    con.close()
    before = path.read_bytes()
    with pytest.raises(InventoryError, match="schema version 1.*paper-only layout"):
        Inventory(path)
    assert path.read_bytes() == before        # never overwritten
    con = sqlite3.connect(path)
    assert con.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
    con.close()


def test_full_length_signatures_pair_with_learned_confidence(tmp_path):
    layout = default_layout()
    rng = np.random.default_rng(0)
    base = rng.dirichlet(np.ones(layout.length), size=3)
    sigs = np.repeat(base, 2, axis=0) * np.exp(0.01 * rng.normal(size=(6, layout.length)))
    model = load_pairing_model()
    with Inventory(tmp_path / "inv.sqlite") as inv:
        for k, s in enumerate(sigs):
            inv.add(s, camera="top", table_m=(0.3 * k, 0.0), flat=True, inside_out=False,
                    bunched=False, seen_s=100.0 + k)
        pairs = inv.match()
    assert sorted((p.sock_a, p.sock_b) for p in pairs) == [(1, 2), (3, 4), (5, 6)]
    for p in pairs:
        assert p.confidence == pytest.approx(
            float(mate_probability(p.cost, model["confidence_intercept"])))
