"""The real loop: ``sockd run`` starts the real daemon and the simulator as two processes over
Zenoh on loopback (and through a router), and a short scenario completes; Ctrl-C stops both."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "tests" / "data" / "sim_one_pair.toml"

pytestmark = [pytest.mark.network, pytest.mark.slow]


def _run(tmp_path, *extra, timeout_s=240):
    cmd = [sys.executable, "-m", "daemon.cli", "run", "--rerun", "off", "--scenario", str(SCENARIO),
           "--run-dir", str(tmp_path), *extra]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout_s,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    return proc


def _pids(text: str) -> list[int]:
    return [int(m) for m in re.findall(r"started, pid (\d+)", text)]


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # a zombie of a process we did not start is not ours to reap; check its state
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split()[2] == "Z"


@pytest.mark.parametrize("extra", [(), ("--router",), ("--router", "--record")],
                         ids=["peer", "router", "router-recorded"])
def test_short_scenario_completes_across_processes(tmp_path, extra):
    proc = _run(tmp_path, *extra)
    summary = tmp_path / "summary.json"
    assert summary.exists(), proc.stdout[-3000:] + proc.stderr[-3000:]
    report = json.loads(summary.read_text())
    assert report["complete"], (report, proc.stdout[-3000:])
    assert proc.returncode == 0
    assert report["wrong_pairs"] == 0 and report["attempts"]["pair"] >= 1
    assert "COMPLETE" in proc.stdout
    pids = _pids(proc.stdout)
    assert len(pids) == 2 + len(extra)
    assert all(_gone(pid) for pid in pids)
    if "--record" in extra:
        from schemas.bag import read_bag
        from schemas.rosmsg import decode_image

        images = [decode_image(cdr) for t, _, _, cdr in read_bag(tmp_path / "camera.mcap")
                  if t.endswith("/image_raw")]
        # the simulator's frames, in a bag `sockd replay` reads. Camera images go with Zenoh's
        # DROP congestion control (latest frame wins, as from a robot's camera), so a recorder
        # starved of CPU may miss one: the full test suite on 2 cores lost 1 of 4 now and then
        assert 0 < len(images) <= report["frames_published"]
        assert all(im.rgb.ndim == 3 and im.rgb.shape[2] == 3 for im in images)
        stamps = [im.stamp_ns for im in images]
        assert stamps == sorted(stamps)   # in the order they were published


def test_ctrl_c_stops_daemon_and_simulator(tmp_path):
    cmd = [sys.executable, "-m", "daemon.cli", "run", "--rerun", "off", "--run-dir", str(tmp_path)]
    # as from a terminal: a suite started in the background (CI, `nohup ... &`) hands its
    # children SIGINT ignored, and Python then never raises KeyboardInterrupt
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    out = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            out.append(line)
            if "sim started" in line:
                break
        assert any("sim started" in line for line in out), "".join(out)
        time.sleep(2.0)
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=40)
        out.append(rest)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = "".join(out)
    assert proc.returncode == 130, text
    pids = _pids(text)
    assert len(pids) == 2
    assert all(_gone(pid) for pid in pids), text
