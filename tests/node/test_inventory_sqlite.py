"""Inventory: persistence, re-sighting, matching across loads, killed writer, refusing bad files."""

from __future__ import annotations

import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from daemon.node.inventory import SCHEMA_VERSION, Inventory, InventoryError, ResightRule

D = 12
RULE = ResightRule(window_s=60.0, radius_m=0.05, radius_px=40.0, max_cost=0.02)


def _sig(rng, base=None, noise=0.0):
    x = rng.dirichlet(np.full(D, 0.5)) if base is None else base.copy()
    if noise:
        x = x * np.exp(noise * rng.normal(size=D))
    return x / x.sum()


def test_add_match_and_restart(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "inv.sqlite"
    a, b = _sig(rng), _sig(rng)
    with Inventory(path, resight=RULE) as inv:
        ia = inv.add(a, camera="top", table_m=(0.0, 0.0), seen_s=100.0, flat=True)
        ib = inv.add(b, camera="top", table_m=(0.3, 0.0), seen_s=100.0, flat=True)
        assert ia.new and ib.new
        # b's mate is not here yet: b stays a stray
        assert inv.match(stray_cost=0.2, cue_weights={}) == []
    # restart: a second load brings the mates of a and b
    with Inventory(path, resight=RULE) as inv:
        assert len(inv) == 2 and all(s.waiting for s in inv.list_socks())
        ma = inv.add(_sig(rng, a, 0.02), camera="top", table_m=(0.5, 0.5), seen_s=900.0)
        mb = inv.add(_sig(rng, b, 0.02), camera="top", table_m=(-0.5, 0.5), seen_s=900.0)
        pairs = inv.match(stray_cost=0.2, cue_weights={}, matched_s=901.0)
        got = {(p.sock_a, p.sock_b) for p in pairs}
        assert got == {(ia.sock_id, ma.sock_id), (ib.sock_id, mb.sock_id)}
        assert all(0 <= p.confidence <= 1 and p.cost < 0.2 for p in pairs)
    with Inventory(path, read_only=True) as ro:
        assert {(p.sock_a, p.sock_b) for p in ro.matches()} == got
        assert ro.get(ia.sock_id).mate_id == ma.sock_id
        np.testing.assert_array_equal(ro.get(ia.sock_id).signature, a)


def test_resighting_rules(tmp_path):
    rng = np.random.default_rng(1)
    with Inventory(tmp_path / "inv.sqlite", resight=RULE) as inv:
        s = _sig(rng)
        first = inv.add(s, camera="top", table_m=(0.10, 0.20), seen_s=10.0, flat=True,
                        inside_out=False)
        # next frame, same place, nearly same signature: same entry
        again = inv.add(_sig(rng, s, 0.01), camera="top", table_m=(0.11, 0.20), seen_s=10.1)
        assert (again.sock_id, again.new, again.rule) == (first.sock_id, False, "appearance")
        # same signature far away: another sock of the same design
        other = inv.add(s, camera="top", table_m=(0.40, 0.20), seen_s=10.2)
        assert other.new
        # far later at the same place: a new sock (outside the time window)
        late = inv.add(s, camera="top", table_m=(0.10, 0.20), seen_s=500.0)
        assert late.new
        # pixels only, same camera: recognised; another camera: not
        p1 = inv.add(_sig(rng), camera="side", px=(100.0, 100.0), seen_s=600.0, inside_out=True)
        p2 = inv.add(_sig(rng), camera="side", px=(110.0, 95.0), seen_s=601.0, inside_out=False)
        assert (p2.sock_id, p2.rule) == (p1.sock_id, "state_change")
        rec = inv.get(p1.sock_id)
        assert rec.inside_out is False and rec.n_sightings == 2
        p3 = inv.add(rec.signature, camera="top", px=(110.0, 95.0), seen_s=602.0)
        assert p3.new
        # explicit id
        known = inv.add(_sig(rng), camera="top", seen_s=700.0, sock_id=first.sock_id)
        assert (known.sock_id, known.rule) == (first.sock_id, "sock_id")
        assert inv.get(first.sock_id).n_sightings == 3


def test_inside_out_signature_does_not_replace_a_pairable_one(tmp_path):
    rng = np.random.default_rng(2)
    with Inventory(tmp_path / "inv.sqlite", resight=RULE) as inv:
        good = _sig(rng)
        sid = inv.add(good, camera="top", inside_out=False, flat=True, seen_s=1.0).sock_id
        inv.add(_sig(rng), camera="top", inside_out=True, seen_s=2.0, sock_id=sid)
        np.testing.assert_array_equal(inv.get(sid).signature, good)
        # a sock only ever seen inside out is not offered to matching
        inv.add(good, camera="top", inside_out=True, seen_s=3.0, table_m=(1.0, 1.0))
        assert inv.match(stray_cost=10.0, cue_weights={}) == []


def test_remove_and_clear(tmp_path):
    rng = np.random.default_rng(3)
    with Inventory(tmp_path / "inv.sqlite", resight=RULE) as inv:
        a = _sig(rng)
        ia = inv.add(a, camera="top", table_m=(0, 0), seen_s=1.0).sock_id
        ib = inv.add(_sig(rng, a, 0.01), camera="top", table_m=(0.5, 0), seen_s=1.0).sock_id
        assert len(inv.match(stray_cost=1.0, cue_weights={})) == 1
        inv.remove(ia)
        assert inv.get(ib).waiting and len(inv) == 1
        with pytest.raises(KeyError):
            inv.get(ia)
        with pytest.raises(KeyError):
            inv.remove(ia)
        assert inv.clear() == 2 and len(inv) == 0
        inv.add(np.ones(5) / 5, camera="top")  # clear forgets the signature length too


def test_bad_input_rejected(tmp_path):
    with Inventory(tmp_path / "inv.sqlite") as inv:
        inv.add(np.full(D, 1.0 / D), camera="top")
        with pytest.raises(ValueError, match="length 12"):
            inv.add(np.ones(D + 1), camera="top")
        bad = np.full(D, 1.0 / D)
        bad[3] = np.nan
        with pytest.raises(ValueError, match="finite"):
            inv.add(bad, camera="top")
        with pytest.raises(ValueError, match="camera"):
            inv.add(np.full(D, 1.0 / D), camera="")
        with pytest.raises(ValueError, match="table_m"):
            inv.add(np.full(D, 1.0 / D), camera="top", table_m=(np.inf, 0))
        with pytest.raises(ValueError, match="sock_id"):
            inv.add(np.full(D, 1.0 / D), camera="top", sock_id=999)
        assert len(inv) == 1
    with Inventory(tmp_path / "inv.sqlite", read_only=True) as ro:
        with pytest.raises(InventoryError, match="read-only"):
            ro.add(np.full(D, 1.0 / D), camera="top")


def test_refuses_corrupt_newer_and_foreign_files(tmp_path):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not a database at all" * 100)
    with pytest.raises(InventoryError, match="not an SQLite database"):
        Inventory(junk)
    assert junk.read_bytes().startswith(b"this is not")  # never overwritten

    good = tmp_path / "inv.sqlite"
    Inventory(good).close()
    raw = bytearray(good.read_bytes())
    raw[100:4096] = b"\xff" * (4096 - 100)  # smash the schema page
    broken = tmp_path / "broken.sqlite"
    broken.write_bytes(bytes(raw))
    with pytest.raises(InventoryError):
        Inventory(broken)
    assert broken.read_bytes() == bytes(raw)

    newer = tmp_path / "newer.sqlite"
    Inventory(newer).close()
    con = sqlite3.connect(newer)
    con.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    con.close()
    with pytest.raises(InventoryError, match="newer"):
        Inventory(newer)

    foreign = tmp_path / "foreign.sqlite"
    con = sqlite3.connect(foreign)
    con.execute("CREATE TABLE t (x)")
    con.commit()
    con.close()
    with pytest.raises(InventoryError, match="not a sockd inventory"):
        Inventory(foreign)


_WRITER = textwrap.dedent("""
    import sys, numpy as np
    from daemon.node.inventory import Inventory
    inv = Inventory(sys.argv[1])
    rng = np.random.default_rng(0)
    i = 0
    while True:
        x = rng.dirichlet(np.ones(12))
        inv.add(x, camera="top", table_m=(float(i), 0.0), seen_s=float(i))
        print(i, flush=True)
        i += 1
""")


def test_killed_writer_loses_no_committed_sock_and_readers_run_concurrently(tmp_path):
    path = tmp_path / "inv.sqlite"
    Inventory(path).close()
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE,
                            text=True)
    try:
        committed = -1
        reads = 0
        with Inventory(path, read_only=True) as reader:
            t0 = time.monotonic()
            while committed < 60 and time.monotonic() - t0 < 30:
                committed = int(proc.stdout.readline())
                if committed % 10 == 0:
                    assert len(reader) >= committed + 1  # a reader sees what was committed
                    reads += 1
        assert committed >= 60, "writer too slow"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert reads >= 5
    with Inventory(path) as inv:
        socks = inv.list_socks()
        # every sock reported as committed is there; at most the one in flight is extra
        assert committed + 1 <= len(socks) <= committed + 2
        assert [s.table_m[0] for s in socks] == [float(i) for i in range(len(socks))]
