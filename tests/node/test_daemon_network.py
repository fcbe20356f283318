"""Two processes on loopback: a publisher sends CDR frames, the daemon answers on every key.

The daemon subprocess runs ``sockd daemon``'s own serve loop (tests/daemon_proc.py, fake stages);
a further test starts the real ``sockd daemon`` and drives it with ``sockd request``. Every
process is started and stopped by its PID.
"""

import json
import signal
import subprocess
import sys
import time

import pytest

from schemas import net, wire
from tests.proc_helpers import REPO, finish, free_port, sockd, stop

pytestmark = pytest.mark.network


def _python(*args):
    return subprocess.Popen([sys.executable, *args], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={"OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1", "PATH": "/usr/bin:/bin"})


def _wait_alive(session, daemon_id, proc, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"daemon exited early ({proc.returncode}): {proc.stderr.read()}")
        if list(session.liveliness().get(net.liveliness_key(daemon_id), timeout=0.5)):
            return
        time.sleep(0.1)
    pytest.fail(f"no liveliness token from daemon {daemon_id} within {timeout_s} s")


def _ask(session, key, body=None):
    payload = b"" if body is None else (body if isinstance(body, bytes) else json.dumps(body).encode())
    replies = list(session.get(key, payload=payload, timeout=10.0))
    assert len(replies) == 1, f"{key}: {len(replies)} replies"
    r = replies[0]
    if r.ok is not None:
        return True, json.loads(r.ok.payload.to_bytes())
    return False, json.loads(r.err.payload.to_bytes())


@pytest.fixture
def daemon_proc(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    rrd = tmp_path / "run.rrd"
    proc = _python("tests/daemon_proc.py", "--listen", endpoint, "--id", "nettest", "--rerun", "save",
                   "--rrd", str(rrd), "--inventory", str(tmp_path / "inv.sqlite"),
                   "--set", "rerun.max_rate_hz=100.0", "--set", "limits.bad_input_log_interval_s=0.0")
    try:
        yield proc, endpoint, rrd
    finally:
        stop(proc)


def test_publisher_and_daemon_processes_on_loopback(daemon_proc):
    import zenoh

    proc, endpoint, rrd = daemon_proc
    n_good = 3
    perception, grasps, alive = [], [], []
    with zenoh.open(net.zenoh_config(connect=[endpoint])) as session:
        _wait_alive(session, "nettest", proc)
        subs = [session.declare_subscriber(net.perception_key("top"),
                                           lambda s: perception.append(json.loads(s.payload.to_bytes()))),
                session.declare_subscriber(net.grasp_key("top"),
                                           lambda s: grasps.append(json.loads(s.payload.to_bytes()))),
                session.liveliness().declare_subscriber(net.liveliness_key("nettest"),
                                                        lambda s: alive.append(s.kind))]
        publisher = _python("tests/daemon_publisher.py", endpoint, str(n_good), "--bad")
        rc, err = finish(publisher, timeout_s=60)
        assert rc == 0, err
        deadline = time.monotonic() + 20
        while len(perception) < n_good and time.monotonic() < deadline:
            time.sleep(0.05)
        # malformed frames of every kind came before each good one: all good frames still processed
        assert [m["stamp_ns"] for m in perception] == list(range(1, n_good + 1))
        for m in perception:
            wire.validate("perception", m)
            assert m["calibrated"] and len(m["socks"]) == 3
        assert len(grasps) == n_good
        for g in grasps:
            wire.validate("grasp", g)

        ok, status = _ask(session, net.REQUEST_STATUS_KEY)
        assert ok
        wire.validate("status", status)
        assert status["frames"]["processed"] == n_good
        frames = status["frames"]
        # each malformed frame was either decoded and refused, or replaced before the worker got
        # to it (latest frame wins): none was lost or let through
        assert frames["received"] == 8 * n_good, frames
        assert frames["bad"] + frames["dropped"] == 7 * n_good, (frames, status["bad_inputs"])
        assert frames["bad"] >= 3 * n_good, status["bad_inputs"]
        assert {"E_SIZE", "E_ENCODING"} <= set(status["bad_inputs"])

        ok, pair = _ask(session, net.REQUEST_PAIR_KEY, {"camera": "top", "scope": "view", "method": "greedy"})
        assert ok, pair
        wire.validate("reply_pair", pair)
        assert len(pair["pairs"]) == 1
        ok, flip = _ask(session, net.REQUEST_FLIP_KEY, {"camera": "top"})
        assert ok, flip
        wire.validate("reply_plan", flip)
        ok, flatten = _ask(session, net.REQUEST_FLATTEN_KEY, {})
        wire.validate("reply_plan" if ok else "error", flatten)
        # the sightings are recorded on the daemon's inventory thread, off the frame worker
        assert status["inventory"]["threaded"] is True
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            ok, status = _ask(session, net.REQUEST_STATUS_KEY)
            if status["inventory"]["sightings_recorded"] >= 1 and status["inventory"]["sightings_waiting"] == 0:
                break
            time.sleep(0.05)
        ok, inv = _ask(session, net.INVENTORY_LIST_KEY)
        assert ok, inv
        wire.validate("reply_inventory_list", inv)
        assert len(inv["socks"]) >= 3
        ok, inv_pair = _ask(session, net.REQUEST_PAIR_KEY, {"scope": "inventory"})
        wire.validate("reply_pair" if ok else "error", inv_pair)
        ok, cleared = _ask(session, net.INVENTORY_CLEAR_KEY, b"{}")
        assert ok
        wire.validate("reply_inventory_clear", cleared)
        ok, err = _ask(session, net.REQUEST_PAIR_KEY, b"{oops")
        assert not ok and err["code"] == "E_BAD_JSON"
        wire.validate("error", err)

        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc, err_text = finish(proc, timeout_s=10)
        elapsed = time.monotonic() - t0
        assert rc == 0, err_text
        assert elapsed < 2.0, f"SIGTERM took {elapsed:.2f} s"
        deadline = time.monotonic() + 5
        while zenoh.SampleKind.DELETE not in alive and time.monotonic() < deadline:
            time.sleep(0.05)
        assert zenoh.SampleKind.DELETE in alive, "liveliness token not withdrawn"
        for s in subs:
            s.undeclare()
    # the .rrd was finished on shutdown and reads back
    from rerun.chunk import RrdReader

    entities = {str(c.entity_path) for c in RrdReader(rrd).stream()}
    assert "/cameras/top/image" in entities and "/cameras/top/image/contours" in entities


def test_real_daemon_cli_with_sockd_request(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = sockd("daemon", "--listen", endpoint, "--no-inventory", "--id", "clitest")
    try:
        deadline = time.monotonic() + 60
        while True:
            r = subprocess.run([sys.executable, "-m", "daemon.cli", "request", "status", "--connect", endpoint,
                                "--timeout", "2"], cwd=REPO, capture_output=True, text=True)
            if r.returncode == 0:
                break
            assert proc.poll() is None, proc.stderr.read()
            assert r.returncode == 3, r.stderr  # no daemon yet
            assert time.monotonic() < deadline, "daemon did not answer status within 60 s"
            time.sleep(0.5)
        status = json.loads(r.stdout)
        wire.validate("status", status)
        assert status["daemon_id"] == "clitest"
        r = subprocess.run([sys.executable, "-m", "daemon.cli", "request", "flip", "--connect", endpoint],
                           cwd=REPO, capture_output=True, text=True)
        assert r.returncode == 1 and json.loads(r.stdout)["code"] == "E_NO_FRAME"
        # a sock-world frame, so that the real pipeline is busy when the signal comes
        import zenoh

        from bench.daemon_bench import synthetic_frame
        from schemas import rosmsg

        rgb, _ = synthetic_frame(4, seed=5, size_wh=(960, 720))
        with zenoh.open(net.zenoh_config(connect=[endpoint])) as session:
            session.put(net.camera_image_key("top"), rosmsg.encode_image(rgb))
            time.sleep(0.3)
            ok, busy = _ask(session, net.REQUEST_STATUS_KEY)
            assert ok and busy["frames"]["received"] == 1, busy["frames"]
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        rc, err = finish(proc, timeout_s=10)
        assert rc == 0, err
        assert time.monotonic() - t0 < 2.0
    finally:
        stop(proc)
    # nobody listening now: exit 3
    r = subprocess.run([sys.executable, "-m", "daemon.cli", "request", "status", "--connect", endpoint,
                        "--timeout", "1"], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 3, (r.returncode, r.stdout, r.stderr)


def test_bad_config_exits_with_a_message_naming_the_key(tmp_path):
    bad = tmp_path / "c.toml"
    bad.write_text("[cameras.top.pose]\nxyz_m = [0, 1]\n")
    proc = sockd("daemon", "--config", str(bad))
    rc, err = finish(proc, timeout_s=30)
    assert rc == 2
    assert "cameras.top.pose.xyz_m: expected 3 numbers, got 2" in err


def test_client_mode_waits_for_its_router_and_then_answers():
    import zenoh

    port = free_port()
    router_ep = f"tcp/127.0.0.1:{port}"
    proc = _python("tests/daemon_proc.py", "--mode", "client", "--connect", router_ep, "--no-inventory",
                   "--id", "clienttest")
    try:
        time.sleep(1.5)  # the daemon starts while no router is up: it must keep trying, not exit
        assert proc.poll() is None, proc.stderr.read()
        # a Python session in router mode is a router (field notes); the test talks to it as a client
        with zenoh.open(net.zenoh_config(mode="router", listen=[router_ep])) as router:
            _wait_alive(router, "clienttest", proc)
            ok, status = _ask(router, net.REQUEST_STATUS_KEY)
            assert ok and status["daemon_id"] == "clienttest"
    finally:
        rc, err = stop(proc)
    assert rc == 0, err


def test_client_mode_reconnects_when_its_router_restarts():
    """The router goes away for a few seconds and comes back on the same endpoint: the daemon
    (client mode) reconnects by itself, answers requests and processes frames again."""
    import zenoh

    port = free_port()
    router_ep = f"tcp/127.0.0.1:{port}"
    proc = _python("tests/daemon_proc.py", "--mode", "client", "--connect", router_ep, "--no-inventory",
                   "--id", "reconnecttest")
    try:
        with zenoh.open(net.zenoh_config(mode="router", listen=[router_ep])) as router:
            _wait_alive(router, "reconnecttest", proc)
        time.sleep(3.0)                       # no router at all for a while
        assert proc.poll() is None, proc.stderr.read()
        with zenoh.open(net.zenoh_config(mode="router", listen=[router_ep])) as router:
            _wait_alive(router, "reconnecttest", proc)
            ok, status = _ask(router, net.REQUEST_STATUS_KEY)
            assert ok and status["daemon_id"] == "reconnecttest"
            perception = []
            sub = router.declare_subscriber(net.perception_key("top"),
                                            lambda s: perception.append(json.loads(s.payload.to_bytes())))
            # three frames: camera images go with DROP congestion control, so one may be lost
            # while the new routes settle
            publisher = _python("tests/daemon_publisher.py", router_ep, "3")
            rc, err = finish(publisher, timeout_s=60)
            assert rc == 0, err
            deadline = time.monotonic() + 20
            while not perception and time.monotonic() < deadline:
                time.sleep(0.05)
            sub.undeclare()
            assert perception and {m["stamp_ns"] for m in perception} <= {1, 2, 3}
    finally:
        rc, err = stop(proc)
    assert rc == 0, err


def test_busy_listen_port_is_a_clear_error():
    import socket

    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        port = blocker.getsockname()[1]
        proc = _python("tests/daemon_proc.py", "--listen", f"tcp/127.0.0.1:{port}", "--no-inventory")
        rc, err = finish(proc, timeout_s=30)
    assert rc == 1
    assert "cannot open the Zenoh session" in err and "Address already in use" in err


def test_corrupt_inventory_file_degrades_instead_of_crashing(tmp_path):
    from daemon.cli import daemon as service_cli
    from daemon.node.config import parse_config

    bad = tmp_path / "inv.sqlite"
    bad.write_bytes(b"this is not a database" * 100)
    cfg = parse_config({"inventory": {"path": str(bad)}})
    assert service_cli.open_inventory(cfg) is None
