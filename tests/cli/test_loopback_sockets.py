"""Every socket the project's processes listen on is bound to loopback (issue 17).

Samples /proc/net/{tcp,tcp6,udp,udp6} for the sockets of each process tree while it runs:
``sockd run --record`` with the live view (daemon, Rerun gRPC server and web viewer, recorder and
simulator as Zenoh peers), ``sockd replay`` into a daemon, and a daemon in client mode behind a
router (which must listen nowhere). Every process is started and stopped by its PID.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from tests.proc_helpers import (
    REPO,
    SocketWatch,
    finish,
    free_port,
    late_viewer_entities,
    listening_sockets,
    parse_proc_net,
    process_tree,
    sockd,
    stop,
)

pytestmark = pytest.mark.network

SCENARIO = REPO / "tests" / "data" / "sim_one_pair.toml"

PROC_NET_TCP = """  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode
   0: 0100007F:2694 00000000:0000 0A 00000000:00000000 00:00000000 00000000     0        0 11 1 0 100 0 0 10 0
   1: 00000000:1F90 00000000:0000 0A 00000000:00000000 00:00000000 00000000     0        0 12 1 0 100 0 0 10 0
"""
PROC_NET_TCP6 = """  sl  local_address                         remote_address                        st tx_queue
   0: 00000000000000000000000000000000:91D3 00000000000000000000000000000000:0000 0A 00000000:00000000 00:00000000 00000000     0        0 13 1 0 100 0 0 10 0
   1: 00000000000000000000000001000000:1D27 00000000000000000000000000000000:0000 0A 00000000:00000000 00:00000000 00000000     0        0 14 1 0 100 0 0 10 0
"""


def test_proc_net_rows_give_address_port_and_state():
    assert parse_proc_net(PROC_NET_TCP) == [("11", "127.0.0.1", 9876, "0A"), ("12", "0.0.0.0", 8080, "0A")]
    assert parse_proc_net(PROC_NET_TCP6) == [("13", "::", 37331, "0A"), ("14", "::1", 7463, "0A")]
    rows = {(ip, port) for _, ip, port, _ in parse_proc_net(PROC_NET_TCP) + parse_proc_net(PROC_NET_TCP6)}
    assert SocketWatch.not_loopback({("p", "tcp", ip, port) for ip, port in rows}) == [
        ("p", "tcp", "0.0.0.0", 8080), ("p", "tcp", "::", 37331)]


def test_the_watch_sees_a_listener_on_every_interface():
    """The check itself fails where it should: a socket on 0.0.0.0 is reported."""
    import socket

    with socket.socket() as s:
        s.bind(("0.0.0.0", 0))
        s.listen()
        port = s.getsockname()[1]
        seen = listening_sockets(process_tree(os.getpid()))
    assert any(p == port and ip == "0.0.0.0" for _, _, ip, p in SocketWatch.not_loopback(seen))


def _late_entities(run_log: str, path) -> set[str]:
    """Entities a viewer connecting now gets from the daemon whose live-view URL the log shows."""
    import re
    from urllib.parse import unquote

    return late_viewer_entities(unquote(re.search(r"\?url=(\S+)", run_log).group(1)), path, wait_s=3.0)


def _names(seen, word):
    return {(proto, ip, port) for name, proto, ip, port in seen if word in name}


@pytest.mark.slow
def test_run_record_sim_and_replay_listen_on_loopback_only(tmp_path):
    log_path = tmp_path / "run.out"
    with log_path.open("w") as log_file:
        proc = sockd("run", "--record", "--rerun", "serve", "--web-port", "0", "--grpc-port", "0",
                     "--linger", "6", "--scenario", str(SCENARIO), "--run-dir", str(tmp_path), stdout=log_file)
    watch = SocketWatch(proc.pid)
    try:
        deadline = time.monotonic() + 300
        while "the daemon stays up" not in log_path.read_text():
            assert proc.poll() is None and time.monotonic() < deadline, log_path.read_text()[-3000:]
            time.sleep(0.5)
        # lingering after the scenario, the live view serves a viewer that only connects now
        late = _late_entities(log_path.read_text(), tmp_path / "late.rrd")
        rc, err = finish(proc, timeout_s=60)
    finally:
        seen = watch.stop()
    assert rc == 0, log_path.read_text()[-2000:] + err[-2000:]
    assert {"/cameras/top/image", "/cameras/top/classification", "/world/table", "/world/socks"} <= late, late
    assert SocketWatch.not_loopback(seen) == [], sorted(seen)
    tcp_listeners = {name.split(" -m daemon.cli ")[-1].split()[0] if " -m daemon.cli " in name else name.split()[0]
                     for name, proto, _, _ in seen if proto.startswith("tcp")}
    # the daemon (Zenoh + Rerun gRPC), the web viewer, the recorder and the simulator all listen
    assert {"daemon", "record", "sim"} <= tcp_listeners, sorted(seen)
    assert any("rerun" in name and "--serve-web" in name for name, *_ in seen), sorted(seen)

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    daemon = subprocess.Popen([sys.executable, "tests/daemon_proc.py", "--listen", endpoint, "--no-inventory"],
                              cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # a slow replay, watched often: a replay of a few frames is over in a moment
        replay = sockd("replay", str(tmp_path / "camera.mcap"), "--rate", "4", "--connect", endpoint)
        watch = SocketWatch(replay.pid, every_s=0.05)
        try:
            rc, err = finish(replay, timeout_s=120)
        finally:
            seen = watch.stop() | listening_sockets(process_tree(daemon.pid))
        assert rc == 0, err[-2000:]
    finally:
        stop(daemon)
    assert SocketWatch.not_loopback(seen) == [], sorted(seen)
    assert _names(seen, "replay"), "the replay peer held no socket at all: nothing was checked"


def test_a_client_daemon_listens_nowhere_and_its_router_on_loopback():
    router_ep = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([sys.executable, "-c", "import sys; from daemon.cli.run import router_main; "
                               f"sys.exit(router_main({router_ep!r}))"], cwd=REPO,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    daemon = subprocess.Popen([sys.executable, "tests/daemon_proc.py", "--mode", "client", "--connect", router_ep,
                               "--no-inventory", "--id", "clientsock"], cwd=REPO,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        line = ""
        while "ready" not in line:  # the daemon prints its ready line once its session is open
            assert daemon.poll() is None and time.monotonic() < deadline, daemon.stderr.read()
            line = daemon.stdout.readline()
        assert "listening on nothing" in line, line
        time.sleep(0.5)
        client = listening_sockets(process_tree(daemon.pid))
        routed = listening_sockets(process_tree(router.pid))
    finally:
        stop(daemon)
        stop(router)
    assert not {s for s in client if s[1].startswith("tcp")}, sorted(client)
    assert SocketWatch.not_loopback(client | routed) == []
    assert any(port == int(router_ep.rsplit(":", 1)[1]) for *_, port in routed), sorted(routed)
