"""Perceiver with ``overlap``: classifiers on their own thread while the fits run; same results as
the sequential pipeline, the fit still sees the bunched decision, errors and cancels propagate."""

import threading
import time

import numpy as np
import pytest

from daemon.node.pipeline import CameraContext, FrameCancelled, Perceiver, Stages
from tests.daemon_fakes import fake_bunched, fake_fit, fake_inside_out, fake_perceiver, fake_segment, scene

CAMERA = CameraContext(name="top", px_per_mm=1.0)
COLOURS = ((200, 40, 40), (40, 200, 40), (40, 40, 200), (200, 200, 40))


def test_overlap_gives_the_sequential_result():
    rgb = scene(COLOURS, width=480)
    sequential = fake_perceiver().process(rgb, camera=CAMERA, seq=3)
    overlapped_perceiver = fake_perceiver(overlap=True)
    try:
        for _ in range(2):  # the thread is reused across frames
            overlapped = overlapped_perceiver.process(rgb, camera=CAMERA, seq=3)
            assert overlapped.socks == sequential.socks
    finally:
        overlapped_perceiver.close()
    modes = [s["mode"] for s in sequential.socks]
    assert "bunched" in modes and len(modes) == 4  # the green sock: the fit got mode="bunched"
    assert set(overlapped.timings_ms) == set(sequential.timings_ms)


def test_classifiers_run_on_another_thread_beside_the_fits():
    threads = {"classify": set(), "fit": set()}
    in_fit, classified_during_fit = threading.Event(), threading.Event()

    def bunched(rgb, region, *, px_per_mm):
        threads["classify"].add(threading.get_ident())
        return fake_bunched(rgb, region, px_per_mm=px_per_mm)

    def inside_out(rgb, region, *, px_per_mm):
        threads["classify"].add(threading.get_ident())
        # a handshake with the first fit: it waits for this, so both run at the same time
        if in_fit.wait(5.0):
            classified_during_fit.set()
        return fake_inside_out(rgb, region, px_per_mm=px_per_mm)

    def fit(rgb, region, *, px_per_mm, mode):
        threads["fit"].add(threading.get_ident())
        in_fit.set()
        assert classified_during_fit.wait(5.0), "no classifier ran while the fit did"
        time.sleep(0.01)
        return fake_fit(rgb, region, px_per_mm=px_per_mm, mode=mode)

    p = Perceiver(Stages(segment=fake_segment, bunched=bunched, inside_out=inside_out, fit=fit),
                  overlap=True)
    try:
        result = p.process(scene(COLOURS, width=480), camera=CAMERA)
    finally:
        p.close()
    assert len(result.socks) == 4 and classified_during_fit.is_set()
    assert threads["fit"] == {threading.get_ident()}
    assert len(threads["classify"]) == 1 and threads["classify"] != threads["fit"]
    # stage times are summed per stage; overlapped, their sum may exceed the frame's total
    assert result.timings_ms["fit"] >= 4 * 10 * 0.9


def test_overlap_errors_and_cancels_propagate_and_the_next_frame_works():
    calls = {"n": 0}

    def failing_inside_out(rgb, region, *, px_per_mm):
        calls["n"] += 1
        raise RuntimeError("classifier broke")

    rgb = scene(COLOURS, width=480)
    p = Perceiver(Stages(segment=fake_segment, bunched=fake_bunched, inside_out=failing_inside_out,
                         fit=fake_fit), overlap=True)
    try:
        with pytest.raises(RuntimeError, match="classifier broke"):
            p.process(rgb, camera=CAMERA)
    finally:
        p.close()

    p = fake_perceiver(overlap=True)
    stop = {"after": 3}

    def cancelled():
        stop["after"] -= 1
        return stop["after"] < 0

    try:
        with pytest.raises(FrameCancelled):
            p.process(rgb, camera=CAMERA, cancelled=cancelled)
        again = p.process(rgb, camera=CAMERA, seq=1)
        assert len(again.socks) == 4 and all(s["inside_out_p"] is not None for s in again.socks)
    finally:
        p.close()
    p.close()  # idempotent


def test_overlap_without_classifiers_or_fit_is_sequential():
    rgb = scene(COLOURS, width=480)
    only_fit = Perceiver(Stages(segment=fake_segment, fit=fake_fit), overlap=True)
    no_fit = Perceiver(Stages(segment=fake_segment, bunched=fake_bunched,
                              inside_out=fake_inside_out), overlap=True)
    for p in (only_fit, no_fit):
        result = p.process(rgb, camera=CAMERA)
        assert len(result.socks) == 4
        assert p._classify_pool is None  # nothing to overlap: no thread made
    assert all(s["inside_out_p"] is None for s in only_fit.process(rgb, camera=CAMERA).socks)
    assert all(np.isfinite(s["inside_out_p"]) for s in no_fit.process(rgb, camera=CAMERA).socks)
