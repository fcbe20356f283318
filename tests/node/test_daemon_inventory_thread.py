"""The inventory's sightings on their own thread: same records as inline, latest frame wins,
the frame worker never waits for the signatures, per-stage CPU times on the wire."""

import threading
import time

import numpy as np

from daemon.node.config import parse_config
from daemon.node.pipeline import CameraContext, Stages
from daemon.node.service import Daemon
from schemas import wire
from tests.daemon_fakes import FakeTransport, fake_fit, fake_perceiver, scene
from tests.node.test_daemon_loop import PERCEPTION, FakeInventory, frame, info


class RecordingInventory(FakeInventory):
    """Keeps the signatures too, so inline and threaded records can be compared exactly."""

    def add(self, signature, **kw):
        sighting = super().add(signature, **kw)
        self.added[-1]["signature"] = np.asarray(signature).copy()
        self.added[-1]["thread"] = threading.current_thread().name
        return sighting


def daemon_with(inventory, *, signature=None, add_interval_s=0.0, lazy=True):
    perceiver = fake_perceiver(lazy_signatures=lazy)
    if signature is not None:
        perceiver.stages = Stages(**{**perceiver.stages.__dict__, "signature": signature})
    transport = FakeTransport()
    config = parse_config({"inventory": {"add_interval_s": add_interval_s}})
    return Daemon(config, perceiver, transport, inventory=inventory), transport


def test_threaded_sightings_equal_the_inline_ones():
    inline_inv, threaded_inv = RecordingInventory(), RecordingInventory()
    inline, _ = daemon_with(inline_inv)
    inline.feed([info(), frame(stamp_ns=1)])

    threaded, transport = daemon_with(threaded_inv)
    threaded.inventory_threaded = True
    threaded.feed([info(), frame(stamp_ns=1)])
    assert threaded_inv.added == []  # handed over, not recorded by the frame worker
    assert threaded.status()["inventory"]["sightings_waiting"] == 1
    stop = threading.Event()
    worker = threading.Thread(target=threaded.run_inventory_worker, args=(stop,), name="inv-test")
    worker.start()
    try:
        deadline = time.monotonic() + 10
        while len(threaded_inv.added) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        stop.set()
        worker.join(5)
    assert not worker.is_alive()
    assert len(inline_inv.added) == len(threaded_inv.added) == 3
    received_s = transport.on(PERCEPTION)[0]["received_ns"] / 1e9
    for a, b in zip(inline_inv.added, threaded_inv.added):
        # the sighting's time is the frame's arrival, not when the inventory thread got to it
        assert b["seen_s"] == received_s
        assert {k: v for k, v in a.items() if k not in ("signature", "thread", "seen_s")} == \
               {k: v for k, v in b.items() if k not in ("signature", "thread", "seen_s")}
        np.testing.assert_array_equal(a["signature"], b["signature"])
        assert b["thread"] == "inv-test"
    status = threaded.status()
    wire.validate("status", {"request": "status", **status})
    assert status["inventory"]["threaded"] is True
    assert status["inventory"]["sightings_recorded"] == 1
    assert status["inventory"]["sightings_waiting"] == 0
    assert status["inventory"]["last_sightings_ms"] >= 0


def test_a_waiting_sighting_is_replaced_by_the_next_frame():
    inv = RecordingInventory()
    daemon, _ = daemon_with(inv)
    daemon.inventory_threaded = True
    daemon.feed([frame(stamp_ns=1), ("tick",), frame(stamp_ns=2)])
    status = daemon.status()["inventory"]
    assert status["sightings_replaced"] == 1 and status["sightings_waiting"] == 1
    assert daemon.record_pending_sightings() == 1
    assert len(inv.added) == 3  # one frame's three socks: the later frame's
    assert daemon.record_pending_sightings() == 0


def test_the_frame_worker_does_not_wait_for_slow_signatures():
    release = threading.Event()
    started = threading.Event()

    def slow_signature(rgb, mask, *, px_per_mm):
        started.set()
        release.wait(10)
        return np.ones(4) / 4

    inv = RecordingInventory()
    daemon, transport = daemon_with(inv, signature=slow_signature)
    daemon.inventory_threaded = True
    stop = threading.Event()
    worker = threading.Thread(target=daemon.run_inventory_worker, args=(stop,))
    worker.start()
    try:
        daemon.feed([frame(stamp_ns=1)])
        assert started.wait(10)  # the inventory thread is stuck in the first signature ...
        t0 = time.monotonic()
        daemon.feed([frame(stamp_ns=2), ("tick",), frame(stamp_ns=3)])
        # ... while the frame worker publishes the next frames at once
        assert time.monotonic() - t0 < 5
        assert [m["stamp_ns"] for m in transport.on(PERCEPTION)] == [1, 2, 3]
    finally:
        release.set()
        stop.set()
        worker.join(10)
    assert not worker.is_alive()


def test_sightings_stop_between_socks_at_shutdown():
    calls = []

    def counting(rgb, mask, *, px_per_mm):
        calls.append(1)
        daemon.request_stop()  # shutdown arrives while the first sock is being signed
        return np.ones(4) / 4

    inv = RecordingInventory()
    daemon, _ = daemon_with(inv, signature=counting)
    daemon.inventory_threaded = True
    daemon.feed([frame(stamp_ns=1)])
    daemon.record_pending_sightings()
    assert len(calls) == 1 and len(inv.added) == 1


def test_cpu_times_per_stage_are_on_the_wire():
    daemon, transport = daemon_with(None)
    daemon.feed([info(), frame(stamp_ns=7)])
    (msg,) = transport.on(PERCEPTION)
    wire.validate("perception", msg)
    cpu, wall = msg["cpu_ms"], msg["timings_ms"]
    assert set(cpu) == set(wall) - {"queue"}
    assert all(v >= 0 for v in cpu.values())
    stages = [k for k in cpu if k not in ("decode", "total", "message")]
    assert abs(cpu["total"] - sum(cpu[k] for k in stages)) < 0.01


def test_cpu_times_count_the_thread_that_ran_each_stage():
    """A stage that sleeps takes wall time but no CPU; with overlap the classifier thread's CPU
    is counted too (its stages are there, and the total is the sum of the stages)."""
    def sleepy_fit(rgb, region, *, px_per_mm, mode):
        time.sleep(0.05)
        return fake_fit(rgb, region, px_per_mm=px_per_mm, mode=mode)

    for overlap in (False, True):
        p = fake_perceiver(overlap=overlap)
        p.stages = Stages(**{**p.stages.__dict__, "fit": sleepy_fit})
        try:
            r = p.process(scene(), camera=CameraContext(name="top", px_per_mm=1.0))
        finally:
            p.close()
        assert r.timings_ms["fit"] >= 3 * 50 * 0.9
        assert r.cpu_ms["fit"] < r.timings_ms["fit"] / 2
        assert {"segment", "bunched", "inside_out", "fit", "wire", "total"} <= set(r.cpu_ms) == set(r.timings_ms)
        assert abs(r.cpu_ms["total"] - sum(v for k, v in r.cpu_ms.items() if k != "total")) < 0.01
