"""The inventory's lifetime is explicit (issue 17): a session id on every sock, a new file per
daemon run by default, ``--fresh-inventory``, socks that left the table marked gone (the robot
says so on ``sockd/inventory/gone``), and a flipped sock re-sighted where the flip laid it."""

from __future__ import annotations

import argparse
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from daemon.cli import daemon as daemon_cli
from daemon.node.config import load_config, parse_config
from daemon.node.inventory import SCHEMA_VERSION, Inventory
from schemas import net, wire
from tests.node.test_daemon_loop import PERCEPTION, frame, info, make, request


def _sig(i: int, d: int = 8) -> np.ndarray:
    v = np.full(d, 1.0)
    v[i % d] = 5.0
    return v / v.sum()


def test_default_path_is_a_new_file_per_run_under_its_session():
    cfg = parse_config({})
    assert cfg.inventory.path == "" and cfg.inventory.fresh is False
    assert daemon_cli.inventory_path(cfg, "20260101-091500-42") == Path("runs/20260101-091500-42/inventory.sqlite")
    given = parse_config({"inventory": {"path": "kept/inv.sqlite"}})
    assert daemon_cli.inventory_path(given, "x") == Path("kept/inv.sqlite")
    a, b = daemon_cli.new_session_id(), daemon_cli.new_session_id()
    assert a == b or a < b  # they sort by time


def test_each_sock_records_the_session_that_last_saw_it(tmp_path):
    path = tmp_path / "inv.sqlite"
    with Inventory(path, session_id="monday") as inv:
        inv.add(_sig(0), camera="top", table_m=(0.0, 0.0), seen_s=1.0)
        inv.add(_sig(1), camera="top", table_m=(0.5, 0.0), seen_s=1.0)
    with Inventory(path, session_id="tuesday") as inv:
        inv.add(_sig(0), camera="top", table_m=(0.0, 0.0), seen_s=2.0)  # the same sock again
        assert [(r.id, r.session_id) for r in inv.list_socks()] == [(1, "tuesday"), (2, "monday")]


def test_fresh_inventory_forgets_the_socks_of_earlier_runs(tmp_path):
    path = tmp_path / "inv.sqlite"
    with Inventory(path) as inv:
        inv.add(_sig(0), camera="top", table_m=(0.0, 0.0))
    parser = argparse.ArgumentParser()
    daemon_cli.configure_parser(parser)
    args = parser.parse_args(["--inventory", str(path), "--fresh-inventory"])
    cfg = load_config(None, daemon_cli.overrides_from_args(args))
    assert cfg.inventory.fresh
    kept = daemon_cli.open_inventory(parse_config({"inventory": {"path": str(path)}}), session_id="s1")
    assert len(kept) == 1
    kept.close()
    fresh = daemon_cli.open_inventory(cfg, session_id="s2")
    try:
        assert len(fresh) == 0 and fresh.session_id == "s2"
    finally:
        fresh.close()


def test_a_version_4_file_is_migrated_with_its_socks(tmp_path):
    path = tmp_path / "v4.sqlite"
    with Inventory(path) as inv:
        inv.add(_sig(0), camera="top", table_m=(0.0, 0.0), seen_s=1.0)
    con = sqlite3.connect(path)
    for column in ("session_id", "gone_s", "gone_reason"):
        con.execute(f"ALTER TABLE socks DROP COLUMN {column}")
    con.execute("PRAGMA user_version = 4")
    con.commit()
    con.close()
    with Inventory(path, session_id="after") as inv:
        (rec,) = inv.list_socks()
        assert rec.session_id is None and rec.gone_s is None
        inv.mark_gone([rec.id], reason="binned", gone_s=5.0)
    con = sqlite3.connect(path)
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION == 5
    con.close()


def test_binned_mates_are_gone_but_kept_and_a_lone_one_frees_its_mate(tmp_path):
    with Inventory(tmp_path / "inv.sqlite") as inv:
        for k in range(4):  # two pairs: 1 + 2, 3 + 4
            inv.add(_sig(k // 2), camera="top", table_m=(0.3 * k, 0.0), flat=True, inside_out=False,
                    bunched=False, seen_s=1.0)
        assert sorted((p.sock_a, p.sock_b) for p in inv.match(stray_cost=None)) == [(1, 2), (3, 4)]
        inv.mark_gone([1, 2], reason="binned", gone_s=9.0)
        assert [r.id for r in inv.list_socks()] == [3, 4]
        gone = {r.id: r for r in inv.list_socks(include_gone=True) if r.gone_s is not None}
        assert {k: (r.gone_reason, r.mate_id) for k, r in gone.items()} == {1: ("binned", 2), 2: ("binned", 1)}
        # a look taken before they left (a late frame) does not bring them back; a later one does
        assert inv.add(_sig(0), camera="top", table_m=(0.0, 0.0), seen_s=8.0).rule == "gone"
        assert inv.add(_sig(0), camera="top", table_m=(0.0, 0.0), seen_s=10.0).new
        inv.remove(5)
        inv.remove(3)  # left unpaired: its mate waits again
        assert [(r.id, r.mate_id) for r in inv.list_socks()] == [(4, None)]
        with pytest.raises(KeyError, match="sock 1 is not in the inventory"):
            inv.mark_gone([1], reason="binned")


def test_the_robot_reports_a_binned_pair_and_the_inventory_marks_it_gone(tmp_path):
    with Inventory(tmp_path / "inv.sqlite", session_id="run") as inv:
        daemon, transport = make(inventory=inv)
        daemon.feed([info(), frame()])
        (msg,) = transport.on(PERCEPTION)
        ids = [s["id"] for s in msg["socks"]]
        assert len(inv) == 3
        (reply,) = daemon.feed([request(net.INVENTORY_GONE_KEY, {"sock_ids": ids[:2] + ["top-99-0"]})])
        body = reply.json()
        wire.validate("reply_inventory_gone", body)
        # the entries their own sightings went to, not merely the nearest ones
        assert body["gone"] == [daemon.recent_sock("top", i)[1] for i in ids[:2]]
        assert body["not_found"] == ["top-99-0"]
        (again,) = daemon.feed([request(net.INVENTORY_GONE_KEY, {"sock_ids": ids[:1]})])
        assert again.json()["gone"] == [] and again.json()["not_found"] == ids[:1]  # already gone
        assert len(inv) == 1 and len(inv.list_socks(include_gone=True)) == 3
        assert {r.gone_reason for r in inv.list_socks(include_gone=True) if r.gone_s} == {"binned"}
        (status,) = daemon.feed([request(net.REQUEST_STATUS_KEY)])
        wire.validate("status", status.json())
        assert status.json()["inventory"]["session_id"] == "run"
        (bad,) = daemon.feed([request(net.INVENTORY_GONE_KEY, {"sock_ids": []})])
        assert bad.json()["code"] == "E_BAD_REQUEST"


def test_a_flipped_sock_is_resighted_where_the_flip_laid_it(tmp_path):
    """The flip plan lays the sock elsewhere, showing its other face: still one entry."""
    with Inventory(tmp_path / "inv.sqlite") as inv:
        daemon, transport = make(inventory=inv)
        daemon.feed([info(), frame()])
        (msg,) = transport.on(PERCEPTION)
        flipped = next(s for s in msg["socks"] if s["inside_out"])
        (reply,) = daemon.feed([request(net.REQUEST_FLIP_KEY, {"sock_id": flipped["id"]})])
        assert reply.ok, reply.json()
        moving = daemon.cameras["top"].moving
        ((entry, (xy, _)),) = moving.items()
        assert entry == inv.find(camera="top", table_m=flipped["centroid_table_m"][:2])
        # the next sighting at the flip's destination is that entry (the fake frame has no sock
        # there, so record one directly, as the inventory worker does)
        assert daemon.moved_entry("top", [xy[0] + 0.01, xy[1], 0.0]) == entry and not moving
        assert daemon.moved_entry("top", [xy[0], xy[1], 0.0]) is None  # taken once
