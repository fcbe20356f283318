"""The inventory with the version-2 signature layout: old (version-1) files are refused clearly,
version-2 files (no signature modes) are migrated, new signatures round-trip with their flat mode
and pair with the learned model's calibrated confidence, across modes too."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from daemon.node.inventory import APPLICATION_ID, SCHEMA_VERSION, Inventory, InventoryError
from daemon.perception.pairing.learn import mate_probability
from daemon.perception.pairing.modelfile import load_pairing_model
from daemon.perception.pairing.signature import default_layout


def test_version_1_inventory_is_refused_with_the_reason(tmp_path):
    assert SCHEMA_VERSION == 5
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


def _version_2_file(path, sig):
    """An inventory written by the version-2 schema (no signature_mode and scale_calibrated
    columns), one sock."""
    with Inventory(path) as inv:
        inv.add(sig, camera="top", table_m=(0.0, 0.0), flat=True, seen_s=1.0)
    con = sqlite3.connect(path)
    for column in ("gone_reason", "gone_s", "session_id", "scale_calibrated", "signature_mode"):
        con.execute(f"ALTER TABLE socks DROP COLUMN {column}")  # added by versions 5, 4 and 3
    con.execute("PRAGMA user_version = 2")
    con.commit()
    con.close()


def test_version_2_inventory_is_migrated_not_emptied(tmp_path):
    path = tmp_path / "v2.sqlite"
    sig = np.full(default_layout().length, 1.0 / default_layout().length)
    _version_2_file(path, sig)
    with pytest.raises(InventoryError, match="schema version 2.*open it once for writing"):
        Inventory(path, read_only=True)
    with Inventory(path) as inv:
        (rec,) = inv.list_socks()
        assert rec.mode is None and rec.scale_calibrated is None
        assert np.allclose(rec.signature, sig)
    con = sqlite3.connect(path)
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    con.close()
    with Inventory(path, read_only=True) as reader:
        assert len(reader.list_socks()) == 1


def test_modes_are_stored_and_checked(tmp_path):
    sig = np.full(default_layout().length, 1.0 / default_layout().length)
    with Inventory(tmp_path / "inv.sqlite") as inv:
        a = inv.add(sig, camera="top", table_m=(0.0, 0.0), seen_s=1.0, mode="heel_up")
        assert inv.get(a.sock_id).mode == "heel_up"
        # a re-sighting in another flat mode replaces the signature and its mode
        inv.add(sig, camera="top", sock_id=a.sock_id, seen_s=2.0, mode="sideways")
        assert inv.get(a.sock_id).mode == "sideways"
        # bunched: not pairable, the flat signature and its mode stay
        inv.add(sig * 0.5, camera="top", sock_id=a.sock_id, seen_s=3.0, mode="bunched")
        rec = inv.get(a.sock_id)
        assert rec.mode == "sideways" and np.allclose(rec.signature, sig)
        with pytest.raises(ValueError, match="mode must be one of"):
            inv.add(sig, camera="top", mode="upside_down")


def test_match_uses_the_cross_mode_weights_for_socks_in_different_modes(tmp_path):
    # two pairs whose mates differ only in cue A (as a mode change would make them); the
    # cross-mode weights ignore cue A, the same-mode ones weigh it
    layout = default_layout()
    rng = np.random.default_rng(1)
    base = rng.dirichlet(np.ones(layout.length), size=2)
    sigs = np.repeat(base, 2, axis=0)
    micro = layout.slices["micro_lbp"]
    sigs[1, micro] = np.roll(sigs[1, micro], 7)   # mate 1 "seen in another mode"
    sigs[3, micro] = np.roll(sigs[3, micro], 7)
    same = {c: 1.0 for c in layout.slices}
    cross = dict(same, micro_lbp=0.0)
    modes = ["sideways", "heel_up", "sideways", "heel_down"]
    with Inventory(tmp_path / "inv.sqlite") as inv:
        for k, (s, m) in enumerate(zip(sigs, modes)):
            inv.add(s, camera="top", table_m=(0.5 * k, 0.0), seen_s=1.0, mode=m)
        d_same = float(np.sum((sigs[0, micro] - sigs[1, micro]) ** 2
                              / (sigs[0, micro] + sigs[1, micro])))
        pairs = inv.match(stray_cost=0.5 * d_same ** 0.5, cue_weights=same,
                          cross_mode_weights=cross)
        assert sorted((p.sock_a, p.sock_b) for p in pairs) == [(1, 2), (3, 4)]
        assert all(p.cost < 1e-6 for p in pairs)
    with Inventory(tmp_path / "inv2.sqlite") as inv:
        for k, (s, m) in enumerate(zip(sigs, modes)):
            inv.add(s, camera="top", table_m=(0.5 * k, 0.0), seen_s=1.0, mode=m)
        # without cross-mode weights the mode change costs the pairs their acceptance
        assert inv.match(stray_cost=0.5 * d_same ** 0.5, cue_weights=same) == []
