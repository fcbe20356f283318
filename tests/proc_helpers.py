"""Helpers for tests that start sockd processes and Zenoh peers on loopback.

Every process is started here with its own PID and stopped by that PID (never by name).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sockd(*args: str, stdout=subprocess.PIPE, stderr=subprocess.PIPE) -> subprocess.Popen:
    """Start ``sockd ARGS`` (this checkout, this interpreter); text stdout/stderr piped by default."""
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "daemon.cli", *args], cwd=REPO, env=env,
                            stdout=stdout, stderr=stderr, text=True)


def finish(proc: subprocess.Popen, *, timeout_s: float = 20.0) -> tuple[int, str]:
    """Wait for ``proc`` to exit; kill it (by PID) and fail the test if it overruns."""
    try:
        _, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        pytest.fail(f"process {proc.pid} did not finish within {timeout_s} s:\n{err}")
    return proc.returncode, err or ""


def stop(proc: subprocess.Popen, *, timeout_s: float = 10.0) -> tuple[int, str]:
    """SIGTERM ``proc`` if it still runs, then :func:`finish` it."""
    if proc.poll() is None:
        proc.terminate()
    return finish(proc, timeout_s=timeout_s)


def wait_matching(publisher, *, timeout_s: float = 15.0) -> None:
    """Wait until a Zenoh publisher has a subscriber."""
    deadline = time.monotonic() + timeout_s
    while not publisher.matching_status.matching:
        assert time.monotonic() < deadline, f"nobody subscribed {publisher.key_expr} within {timeout_s} s"
        time.sleep(0.05)


def synthetic_sock_frames(n_frames: int, *, width_px: int = 640, height_px: int = 480, seed: int = 0):
    """``n_frames`` RGB frames of dark, textured sock-like shapes on a light table.

    A stand-in until the sock world (``sim.world``) renders scenes: each frame holds two elongated
    L-shaped socks (leg and foot) at slightly different poses, so the daemon has something to
    segment. Returns a list of ``(H, W, 3) uint8`` arrays.
    """
    import cv2
    import numpy as np

    rng = np.random.default_rng(seed)
    table_rgb = np.array([214, 200, 176], np.uint8)
    frames = []
    for i in range(n_frames):
        rgb = np.empty((height_px, width_px, 3), np.uint8)
        rgb[:] = table_rgb
        rgb = np.clip(rgb + rng.normal(0, 3, rgb.shape), 0, 255).astype(np.uint8)
        for j, (cx, cy, colour) in enumerate(((0.3, 0.5, (40, 60, 120)), (0.7, 0.5, (45, 65, 125)))):
            angle = 0.3 * j + 0.05 * i
            leg = np.array([[-30, -120], [30, -120], [30, 40], [-30, 40]], float)
            foot = np.array([[-30, 10], [100, 10], [110, 40], [100, 70], [-30, 70]], float)
            rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
            centre = np.array([cx * width_px, cy * height_px])
            for part in (leg, foot):
                poly = (part @ rot.T + centre).round().astype(np.int32)
                cv2.fillPoly(rgb, [poly], colour)
        texture = rng.integers(-12, 13, rgb.shape[:2], dtype=np.int16)
        dark = rgb.sum(axis=2) < 300
        rgb[dark] = np.clip(rgb[dark].astype(np.int16) + texture[dark, None], 0, 255).astype(np.uint8)
        frames.append(rgb)
    return frames


def sock_world_frames(n_frames: int, *, size_wh: tuple[int, int] = (640, 480), px_per_mm: float = 1.0,
                      n_socks: int = 2, seed: int = 0):
    """``n_frames`` scenes of ``n_socks`` socks from the sock world (``sim.world``), RGB uint8.

    Falls back to :func:`synthetic_sock_frames` where the sock world is not importable; returns
    ``(frames, source)`` with ``source`` naming which generator made them.
    """
    try:
        from sim import world
    except ImportError as exc:
        w, h = size_wh
        return synthetic_sock_frames(n_frames, width_px=w, height_px=h, seed=seed), \
            f"synthetic L shapes (sim.world unavailable: {exc})"
    import numpy as np

    rng = np.random.default_rng(seed)
    specs = world.sample_sock_specs(n_socks, rng=rng)
    frames = []
    while len(frames) < n_frames:
        socks = [world.render_sock(spec, mode="sideways", inside_out=False, px_per_mm=px_per_mm,
                                   rotation_rad=float(rng.uniform(-np.pi, np.pi)), rng=rng)
                 for spec in specs]
        try:
            frames.append(world.compose_scene(socks, rng=rng, size_wh=size_wh).rgb)
        except ValueError as exc:  # these poses do not fit side by side: draw new ones
            if "could not place" not in str(exc):
                raise
    return frames, "sim.world"


_TCP_LISTEN = "0A"


def _proc_net_address(hex_addr: str) -> tuple[str, int]:
    """``HEXIP:HEXPORT`` of /proc/net/{tcp,udp}{,6} -> (ip text, port)."""
    import ipaddress

    ip_hex, port_hex = hex_addr.rsplit(":", 1)
    raw = bytes.fromhex(ip_hex)
    # the kernel prints each 32-bit word in host (little-endian) order
    raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    ip = ipaddress.ip_address(raw)
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return str(ip), int(port_hex, 16)


def parse_proc_net(text: str) -> list[tuple[str, str, int, str]]:
    """Rows of /proc/net/tcp, tcp6, udp or udp6: ``(inode, ip, port, state_hex)``."""
    rows = []
    for line in text.splitlines()[1:]:
        f = line.split()
        if len(f) < 10:
            continue
        ip, port = _proc_net_address(f[1])
        rows.append((f[9], ip, port, f[3]))
    return rows


def process_tree(pid: int) -> list[int]:
    """``pid`` and all its descendants alive now (from /proc/<pid>/task/*/children)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            tasks = os.listdir(f"/proc/{p}/task")
        except OSError:
            continue
        for t in tasks:
            try:
                todo += [int(c) for c in Path(f"/proc/{p}/task/{t}/children").read_text().split()]
            except OSError:
                continue
    return out


def listening_sockets(pids) -> set[tuple[str, str, int, str]]:
    """The TCP listening sockets and the bound UDP sockets that ``pids`` hold now:
    ``(process name, protocol, ip, port)``."""
    owner: dict[str, str] = {}
    for pid in pids:
        try:
            name = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:120]
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:["):
                owner[link[8:-1]] = name
    found = set()
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        try:
            text = Path(f"/proc/net/{proto}").read_text()
        except OSError:
            continue
        for inode, ip, port, state in parse_proc_net(text):
            if inode in owner and (state == _TCP_LISTEN or proto.startswith("udp")):
                found.add((owner[inode], proto, ip, port))
    return found


class SocketWatch:
    """Samples :func:`listening_sockets` of a process tree on a thread until stopped."""

    def __init__(self, pid: int, *, every_s: float = 0.2):
        import threading

        self.pid = pid
        self.every_s = every_s
        self.seen: set[tuple[str, str, int, str]] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.seen |= listening_sockets(process_tree(self.pid))
            self._stop.wait(self.every_s)

    def stop(self) -> set[tuple[str, str, int, str]]:
        self._stop.set()
        self._thread.join(timeout=5)
        return self.seen

    @staticmethod
    def not_loopback(seen) -> list[tuple[str, str, int, str]]:
        import ipaddress

        return sorted(s for s in seen if not ipaddress.ip_address(s[2]).is_loopback)


def late_viewer_entities(grpc_url: str, path: Path, *, wait_s: float = 4.0) -> set[str]:
    """Entity paths a Rerun viewer that connects to ``grpc_url`` now receives within ``wait_s``:
    the rerun binary as a gRPC client, saving to ``path`` (stopped by its pid)."""
    from rerun.chunk import RrdReader

    from daemon.node.viz import _rerun_executable, stop_process

    client = subprocess.Popen([str(_rerun_executable()), grpc_url, "--save", str(path)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(wait_s)
    finally:
        stop_process(client)
    return {str(c.entity_path) for c in RrdReader(path).stream()}
