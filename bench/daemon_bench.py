"""End-to-end daemon benchmark: 1280x960 CDR frame published over Zenoh -> perception message.

A real ``sockd daemon`` subprocess (the shipped pipeline, Rerun off unless stated, no inventory)
on loopback; this process publishes synthetic sock frames (``sim.world``: rendered socks composed
on the green cloth) and subscribes to the perception key. Measured:

- latency, one frame in flight at a time: p50 / p95 / p99 with one sock and with ten, with the
  per-stage breakdown the daemon reports and the Zenoh transport share (publish -> daemon
  callback, plus result publish -> our callback);
- the same with Rerun in serve mode and no viewer connected (what "costs nothing" costs);
- sustained input at 30 Hz: processed rate, dropped share, and whether latency grows (backlog);
- decode cost of the CDR codec in this process (raw rgb8 and JPEG CompressedImage);
- resident memory of the daemon over a soak at 30 Hz (10 minutes; about 1 minute with quick).

Writes ``bench/out/daemon.json`` and ``bench/out/daemon.png``.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

log = logging.getLogger("sockd.bench.daemon")

REPO = Path(__file__).resolve().parents[1]
WIDTH, HEIGHT = 1280, 960
#: socks are rendered at this scale; the camera info says the same (f = 1000 px at 1 m)
PX_PER_MM = 1.0
CAMERA = "top"
GOALS = {"p50_ms_one_sock": 100.0, "p99_ms_one_sock": 200.0, "p50_ms_ten_socks": 300.0,
         "p50_ms_phone_photo_ten_socks": 1500.0, "memory_growth_mb": 50.0, "transport_ms": 5.0}


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def synthetic_frame(n_socks: int, *, seed: int, size_wh: tuple[int, int] = (WIDTH, HEIGHT),
                    px_per_mm: float = PX_PER_MM, background: str = "green_cloth") -> tuple[np.ndarray, int]:
    """A scene of ``n_socks`` flat socks from the sock world (default 1280x960 at 1 px/mm on the
    green cloth); returns (rgb, seed used).

    Some seeds make the world's spec sampler refuse a mate (ValueError); the next seed is tried.
    """
    from sim.world.render import render_sock
    from sim.world.scene import compose_scene
    from sim.world.specs import sample_sock_specs

    for s in range(seed, seed + 50):
        rng = np.random.default_rng(s)
        try:
            specs = sample_sock_specs(n_socks, rng=rng, n_strays=n_socks % 2)
            socks = [render_sock(sp, mode="sideways", inside_out=False, px_per_mm=px_per_mm, rng=rng)
                     for sp in specs]
            scene = compose_scene(socks, rng=rng, size_wh=size_wh, background=background)
        except ValueError as exc:
            log.info("sock world refused seed %d (%s); trying the next", s, exc)
            continue
        return scene.rgb, s
    raise RuntimeError(f"the sock world refused seeds {seed}..{seed + 49}")


def scene_set(n_socks: int, *, first_seed: int, n_scenes: int) -> tuple[list[np.ndarray], list[dict]]:
    """``n_scenes`` different :func:`synthetic_frame` scenes of ``n_socks`` socks, the world's
    backgrounds in turn; returns the images and, per scene, its seed and background.

    Every scene counts, also those the segmentation gets wrong: the latency is measured over what
    a camera shows, and each row records how many socks the daemon found.
    """
    from sim.world.scene import BACKGROUNDS

    scenes, about = [], []
    seed = first_seed
    for k in range(n_scenes):
        background = BACKGROUNDS[k % len(BACKGROUNDS)]
        rgb, used = synthetic_frame(n_socks, seed=seed, background=background)
        scenes.append(rgb)
        about.append({"seed": used, "background": background})
        seed = used + 1
    return scenes, about


def real_pile_jpegs() -> tuple[list[bytes], list[str]]:
    """The real pile photographs' JPEG files, unchanged (``../shared/real-socks/dev``), or none."""
    from bench.common import REAL_PHOTOS_DIR

    paths = sorted(REAL_PHOTOS_DIR.glob("piles-*.jpg")) if REAL_PHOTOS_DIR.is_dir() else []
    return [p.read_bytes() for p in paths], [p.name for p in paths]


def camera_info_bytes() -> bytes:
    from schemas import rosmsg

    f = PX_PER_MM * 1000.0  # camera 1 m above the table
    k = np.array([[f, 0.0, (WIDTH - 1) / 2], [0.0, f, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]])
    return rosmsg.encode_camera_info(width_px=WIDTH, height_px=HEIGHT, k=k)


def _set_stamp(buf: bytearray, stamp_ns: int) -> None:
    # CDR: 4-byte encapsulation header, then header.stamp (int32 sec, uint32 nanosec)
    struct.pack_into("<iI", buf, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for pid {pid}")


def _proc_stat(pid: int) -> list[str]:
    """The fields of /proc/PID/stat after the command name (field 3 of proc(5) first)."""
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (all its threads)."""
    fields = _proc_stat(pid)
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def proc_cpu_split_s(pid: int) -> tuple[float, float]:
    """(user, system) CPU seconds of a process so far (all its threads)."""
    fields = _proc_stat(pid)
    tick = os.sysconf("SC_CLK_TCK")
    return int(fields[11]) / tick, int(fields[12]) / tick


def proc_minor_faults(pid: int) -> int:
    """Minor page faults of a process so far (all its threads)."""
    return int(_proc_stat(pid)[7])


class DaemonUnderTest:
    """A ``sockd daemon`` subprocess and a Zenoh session that feeds it and listens to it.

    ``key_tag``: the daemon reads its camera on ``bench/<tag>/...`` instead of the default keys,
    so several daemons can run side by side without seeing each other's frames.
    ``inventory_path``: run with the SQLite inventory there (default: ``--no-inventory``).
    ``camera_info``: send the synthetic camera's CameraInfo once (False: the daemon must estimate
    the scale from each frame, as with a phone photograph).
    """

    def __init__(self, *, rerun: str = "off", extra: tuple[str, ...] = (), key_tag: str | None = None,
                 inventory_path: Path | None = None, camera_info: bool = True, repo: Path = REPO):
        import zenoh

        from daemon.node.zenoh_io import shm_image_publisher
        from schemas import net
        from schemas.net import image_publisher

        self.endpoint = f"tcp/127.0.0.1:{_free_port()}"
        if key_tag is None:
            self.image_key, self.compressed_key, self.info_key = (
                net.camera_image_key(CAMERA), net.camera_compressed_key(CAMERA), net.camera_info_key(CAMERA))
            keys = []
        else:
            self.image_key, self.compressed_key, self.info_key = (
                f"bench/{key_tag}/image", f"bench/{key_tag}/image/compressed", f"bench/{key_tag}/camera_info")
            keys = ["--set", f'cameras.{CAMERA}.image_key="{self.image_key}"',
                    "--set", f'cameras.{CAMERA}.compressed_key="{self.compressed_key}"',
                    "--set", f'cameras.{CAMERA}.info_key="{self.info_key}"']
        inventory = ["--no-inventory"] if inventory_path is None else ["--inventory", str(inventory_path)]
        args = [sys.executable, "-m", "daemon.cli", "--log-level", "WARNING", "daemon", "--listen", self.endpoint,
                *inventory, "--id", "bench", "--rerun", rerun, *keys, *extra]
        if rerun == "serve":
            args += ["--grpc-port", str(_free_port()), "--web-port", str(_free_port())]
        self.args = args[3:]
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
        # ``repo``: the checkout the daemon runs from and imports (another one for an A/B)
        self.proc = subprocess.Popen(args, cwd=repo, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     text=True)
        self.session = zenoh.open(net.zenoh_config(connect=[self.endpoint]))
        self.messages: dict[int, tuple[dict, int]] = {}
        self._cv = threading.Condition()

        def on_result(sample):
            t = time.time_ns()
            msg = json.loads(sample.payload.to_bytes())
            with self._cv:
                self.messages[msg["stamp_ns"]] = (msg, t)
                self._cv.notify_all()

        self.sub = self.session.declare_subscriber(net.perception_key(CAMERA), on_result)
        self.pub = image_publisher(self.session, self.image_key)
        self.pub_compressed = image_publisher(self.session, self.compressed_key)
        self.pub_shm = shm_image_publisher(self.session, self.image_key)
        self._wait_ready()
        if camera_info:
            self.session.put(self.info_key, camera_info_bytes())
            time.sleep(0.2)

    def _wait_ready(self, timeout_s: float = 90.0) -> None:
        from schemas import net

        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"daemon exited ({self.proc.returncode}): {self.proc.stderr.read()}")
            if self.pub.matching_status.matching and list(
                    self.session.liveliness().get(net.liveliness_key("bench"), timeout=0.5)):
                return
            time.sleep(0.1)
        raise RuntimeError(f"daemon not ready within {timeout_s} s")

    def status(self) -> dict:
        from schemas import net

        for reply in self.session.get(net.REQUEST_STATUS_KEY, payload=b"{}", timeout=10.0):
            return json.loads(reply.ok.payload.to_bytes())
        raise RuntimeError("no status reply")

    def publish(self, frame: bytearray, stamp_ns: int, *, compressed: bool = False,
                shm: bool = False) -> int:
        """Publish a CDR Image (or CompressedImage) with its header stamp set to ``stamp_ns``;
        ``shm``: through a Zenoh shared-memory buffer (one copy) instead of bytes.

        Returns ``time.time_ns()`` just before the put: a camera driver hands Zenoh bytes it
        already has, so the bench's own stamping and bytes conversion are not transport."""
        _set_stamp(frame, stamp_ns)  # both messages start with std_msgs/Header
        if shm:
            t_put = time.time_ns()
            self.pub_shm.put(frame)
        else:
            data = bytes(frame)
            t_put = time.time_ns()
            (self.pub_compressed if compressed else self.pub).put(data)
        return t_put

    def wait_for(self, stamp_ns: int, timeout_s: float) -> tuple[dict, int] | None:
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while stamp_ns not in self.messages:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(left)
            return self.messages[stamp_ns]

    def close(self) -> dict:
        t0 = time.monotonic()
        self.proc.send_signal(signal.SIGTERM)
        try:
            rc = self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        stop_s = time.monotonic() - t0
        self.sub.undeclare()
        self.pub.undeclare()
        self.pub_compressed.undeclare()
        self.pub_shm.undeclare()
        self.session.close()
        return {"exit_code": rc, "stop_s": round(stop_s, 3)}


def _pct(values, q) -> float | None:
    return None if not len(values) else round(float(np.percentile(values, q)), 2)


def _summary(values) -> dict:
    v = np.asarray(values, dtype=np.float64)
    return {"n": int(v.size), "p50": _pct(v, 50), "p95": _pct(v, 95), "p99": _pct(v, 99),
            "mean": None if not v.size else round(float(v.mean()), 2), "max": None if not v.size else round(float(v.max()), 2)}


#: frames sent (and not counted) before each latency run: lazy imports, caches, the allocator
WARMUP_FRAMES = 5


def latency_runs(duts: dict[str, DaemonUnderTest], scenes, *, n_frames: int,
                 warmup: int = WARMUP_FRAMES, timeout_s: float = 120.0, compressed: bool = False,
                 shm: bool = False, jpeg_files: list[bytes] | None = None) -> dict[str, dict]:
    """One frame in flight at a time: publish, wait for its perception message.

    ``scenes``: one RGB image or a list of them; frame ``i`` shows scene ``i mod len(scenes)``, so
    the figures hold over many different scenes, not one repeated. ``jpeg_files``: publish these
    JPEG files' own bytes as CompressedImage instead (a phone or camera driver's output, not
    re-encoded); ``scenes`` is then ignored.

    With several daemons (each on its own keys) the frames alternate between them, the order
    flipping every round, so a change of the machine's load hits every row alike (paired
    comparison). ``compressed``: a JPEG CompressedImage (quality 90) instead of the raw rgb8
    Image; ``shm``: published through Zenoh shared memory
    (``daemon.node.zenoh_io.shm_image_publisher``).

    Per row: end-to-end (put -> our callback), transport in (put -> the daemon's callback) and
    out (the end of the daemon's work on the frame -> our callback: JSON encoding, put, delivery),
    per-stage wall and CPU time as the daemon reports them, and the daemon process's CPU time
    per frame (all its threads: Zenoh's too).
    """
    from schemas import rosmsg

    if jpeg_files is not None:
        frames = [bytearray(rosmsg.encode_compressed_bytes(data, frame_id=CAMERA)) for data in jpeg_files]
        compressed = True
    else:
        scenes = [scenes] if isinstance(scenes, np.ndarray) else list(scenes)
        frames = [bytearray(rosmsg.encode_compressed_image(rgb, fmt="jpeg", quality=90) if compressed
                            else rosmsg.encode_image(rgb, frame_id=CAMERA)) for rgb in scenes]
    rows = {name: {"e2e": [], "in": [], "out": [], "stages": {}, "cpu": {}, "socks": []} for name in duts}
    load_before = os.getloadavg()[0]
    cpu_start: dict[str, tuple[float, float]] = {}
    faults_start: dict[str, int] = {}
    names = list(duts)
    for i in range(warmup + n_frames):
        if i == warmup:
            cpu_start = {name: proc_cpu_split_s(dut.proc.pid) for name, dut in duts.items()}
            faults_start = {name: proc_minor_faults(dut.proc.pid) for name, dut in duts.items()}
        frame = frames[i % len(frames)]
        for name in (names if i % 2 == 0 else names[::-1]):
            dut = duts[name]
            stamp = time.time_ns()
            t_put = dut.publish(frame, stamp, compressed=compressed, shm=shm)
            got = dut.wait_for(stamp, timeout_s)
            if got is None:
                raise RuntimeError(f"{name}: no perception message within {timeout_s} s")
            if i < warmup:
                continue
            msg, t_recv = got
            row, tm = rows[name], msg["timings_ms"]
            row["e2e"].append((t_recv - t_put) / 1e6)
            row["in"].append((msg["received_ns"] - t_put) / 1e6)
            worked_ms = tm["queue"] + tm["decode"] + tm["total"] + tm.get("message", 0.0)
            row["out"].append(max(0.0, (t_recv - msg["received_ns"]) / 1e6 - worked_ms))
            for k, v in tm.items():
                row["stages"].setdefault(k, []).append(v)
            for k, v in (msg.get("cpu_ms") or {}).items():
                row["cpu"].setdefault(k, []).append(v)
            row["socks"].append(len(msg["socks"]))
    load_after = os.getloadavg()[0]
    out = {}
    for name, dut in duts.items():
        row = rows[name]
        user_s, system_s = proc_cpu_split_s(dut.proc.pid)
        user_ms = (user_s - cpu_start[name][0]) * 1e3 / n_frames
        system_ms = (system_s - cpu_start[name][1]) * 1e3 / n_frames
        cpu_per_frame_ms = user_ms + system_ms
        faults_per_frame = (proc_minor_faults(dut.proc.pid) - faults_start[name]) / n_frames
        out[name] = {
            "input": ("CompressedImage of the JPEG files" if jpeg_files is not None
                      else "CompressedImage jpeg q90" if compressed else "Image rgb8"),
            "scenes": len(frames), "bytes_mean": round(float(np.mean([len(f) for f in frames]))),
            "publisher": "zenoh shared memory" if shm else "bytes put",
            "daemon_args": dut.args, "frames": n_frames, "warmup_frames": warmup,
            "interleaved_with": [n for n in names if n != name],
            "loadavg_1min": [round(load_before, 2), round(load_after, 2)],
            "end_to_end_ms": _summary(row["e2e"]), "transport_in_ms": _summary(row["in"]),
            "transport_out_ms": _summary(row["out"]),
            "transport_total_ms": _summary(np.asarray(row["in"]) + np.asarray(row["out"])),
            "stages_ms_p50": {k: _pct(v, 50) for k, v in row["stages"].items()},
            "stages_ms_p99": {k: _pct(v, 99) for k, v in row["stages"].items()},
            "stages_cpu_ms_p50": {k: _pct(v, 50) for k, v in row["cpu"].items()},
            "daemon_process_cpu_ms_per_frame": round(cpu_per_frame_ms, 2),
            # system CPU and page faults: freed frame memory handed back to the kernel and
            # faulted in again shows here (daemon.node.zenoh_io.retain_freed_memory)
            "daemon_process_system_cpu_ms_per_frame": round(system_ms, 2),
            "daemon_minor_faults_per_frame": round(faults_per_frame, 1),
            # one frame in flight: how many a second this daemon answers back to back
            "one_in_flight_hz": round(1e3 / float(np.mean(row["e2e"])), 2),
            "socks_found": {"min": int(min(row["socks"])), "max": int(max(row["socks"]))},
        }
    return out


def latency_run(dut: DaemonUnderTest, scenes, *, n_frames: int, **options) -> dict:
    """:func:`latency_runs` with one daemon."""
    return latency_runs({"dut": dut}, scenes, n_frames=n_frames, **options)["dut"]


def rate_run(dut: DaemonUnderTest, rgb: np.ndarray, *, rate_hz: float, duration_s: float,
             sample_rss_every_s: float | None = None) -> dict:
    """Publish at ``rate_hz`` for ``duration_s``; latency over time, drops, optional RSS samples."""
    from schemas import rosmsg

    frame = bytearray(rosmsg.encode_image(rgb, frame_id=CAMERA))
    before = dut.status()["frames"]
    cpu_before = proc_cpu_s(dut.proc.pid)
    period = 1.0 / rate_hz
    stamps, rss, put_ns = [], [], {}
    t_start = time.monotonic()
    next_t = t_start
    next_rss = t_start
    while time.monotonic() - t_start < duration_s:
        now = time.monotonic()
        if sample_rss_every_s and now >= next_rss:
            rss.append((round(now - t_start, 2), round(rss_mb(dut.proc.pid), 1)))
            next_rss += sample_rss_every_s
        stamp = time.time_ns()
        put_ns[stamp] = dut.publish(frame, stamp)
        stamps.append(stamp)
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
    # the last frame sent is never replaced, so it must come back (latest frame wins)
    last = dut.wait_for(stamps[-1], 60.0)
    daemon_cpu_s = proc_cpu_s(dut.proc.pid) - cpu_before
    after = dut.status()["frames"]
    got = [(s, dut.messages[s]) for s in stamps if s in dut.messages]
    lat = np.array([(t - put_ns[s]) / 1e6 for s, (_, t) in got])
    times_s = np.array([(s - stamps[0]) / 1e9 for s, _ in got])
    third = max(1, len(lat) // 3)
    sent = len(stamps)
    received = after["received"] - before["received"]
    processed = after["processed"] - before["processed"]
    dropped = after["dropped"] - before["dropped"]
    out = {
        "rate_hz": rate_hz, "duration_s": duration_s, "sent": sent, "received_by_daemon": received,
        "processed": processed, "dropped": dropped,
        "processed_hz": round(processed / duration_s, 2),
        "loadavg_1min_at_end": round(os.getloadavg()[0], 2),
        "daemon_cpu_cores": round(daemon_cpu_s / duration_s, 2),
        "daemon_cpu_ms_per_processed_frame": round(daemon_cpu_s * 1e3 / max(1, processed), 1),
        "dropped_share": round(dropped / max(1, received), 3),
        "latency_ms": _summary(lat),
        "latency_first_third_p50_ms": _pct(lat[:third], 50),
        "latency_last_third_p50_ms": _pct(lat[-third:], 50),
        "latency_slope_ms_per_s": None if len(lat) < 3 else round(float(np.polyfit(times_s, lat, 1)[0]), 3),
        "last_frame_answered": last is not None,
    }
    if rss:
        out["rss_mb"] = rss
    return out


def in_process_run(rgb: np.ndarray, *, n_frames: int, warmup: int = 3, profile_frames: int = 5) -> dict:
    """The daemon's per-frame path without Zenoh: :class:`daemon.node.service.Daemon` with the real
    pipeline fed CDR frames in this process, as the worker runs it (decode, pipeline, messages,
    JSON encoding); wall and CPU time per stage, the messages' sizes, and a cProfile of a few
    frames (what takes the time outside the named stages)."""
    import cProfile
    import pstats
    import resource

    from daemon.node.config import parse_config
    from daemon.node.pipeline import Perceiver
    from daemon.node.service import Daemon
    from daemon.node.zenoh_io import retain_freed_memory
    from schemas import rosmsg

    # the heap as ZenohRunner.start sets it in the daemon (process-wide: this bench process)
    heap_retained = retain_freed_memory()
    load_start = os.getloadavg()[0]
    config = parse_config({"inventory": {"enabled": False}})
    perceiver = Perceiver.from_config(config.perception)

    class Encoded:
        """Keeps the last message of each key as JSON bytes (the encoding is timed)."""

        def __init__(self):
            self.sizes: dict[str, list[int]] = {}

        def publish(self, key, payload):
            self.sizes.setdefault(key, []).append(len(payload))

    transport = Encoded()
    daemon = Daemon(config, perceiver, transport)
    daemon.handle_camera_info(CAMERA, camera_info_bytes())
    data = rosmsg.encode_image(rgb, frame_id=CAMERA)
    walls, cpus, stages, stage_cpu = [], [], {}, {}
    from daemon.node.messages import dumps

    encode_ms = []
    faults = 0
    try:
        for i in range(warmup + n_frames):
            if i == warmup:
                faults = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
            t0, c0 = time.perf_counter(), time.thread_time()
            daemon.offer_frame(CAMERA, "image", data)
            daemon.process_pending()
            wall, cpu = (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3
            if i < warmup:
                continue
            walls.append(wall)
            cpus.append(cpu)
            msg = daemon.cameras[CAMERA].last_message
            for k, v in msg["timings_ms"].items():
                stages.setdefault(k, []).append(v)
            for k, v in msg["cpu_ms"].items():
                stage_cpu.setdefault(k, []).append(v)
            t1 = time.perf_counter()
            dumps(msg)
            encode_ms.append((time.perf_counter() - t1) * 1e3)
        faults = (resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - faults) / n_frames
        profiler = cProfile.Profile()
        profiler.enable()
        for _ in range(profile_frames):
            daemon.offer_frame(CAMERA, "image", data)
            daemon.process_pending()
        profiler.disable()
    finally:
        perceiver.close()
    stats = pstats.Stats(profiler)
    top = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:20]  # by own (tot) time
    return {
        "frames": n_frames, "loadavg_1min": [round(load_start, 2), round(os.getloadavg()[0], 2)],
        "heap_retains_freed_memory": heap_retained,
        "minor_faults_per_frame": round(faults, 1),
        "frame_ms": _summary(walls), "frame_cpu_ms": _summary(cpus),
        "stages_ms_p50": {k: _pct(v, 50) for k, v in stages.items()},
        "stages_cpu_ms_p50": {k: _pct(v, 50) for k, v in stage_cpu.items()},
        "stages_cpu_ms_min": {k: round(float(np.min(v)), 2) for k, v in stage_cpu.items()},
        "perception_json_bytes": transport.sizes[f"sockd/perception/{CAMERA}"][-1],
        "grasp_json_bytes": transport.sizes[f"sockd/grasp/{CAMERA}"][-1],
        "perception_json_encode_ms_p50": _pct(encode_ms, 50),
        "profile_top_own_time": [
            {"function": f"{Path(fn).name}:{line}({name})", "own_ms_per_frame": round(tt * 1e3 / profile_frames, 2),
             "cumulative_ms_per_frame": round(ct * 1e3 / profile_frames, 2), "calls_per_frame": nc // profile_frames}
            for (fn, line, name), (_, nc, tt, ct, _) in top],
    }


def decode_cost(rgb: np.ndarray, *, repeats: int) -> dict:
    from schemas import rosmsg

    raw = rosmsg.encode_image(rgb)
    jpeg = rosmsg.encode_compressed_image(rgb, fmt="jpeg", quality=90)
    out = {}
    for name, fn, data in (("rgb8_1280x960", rosmsg.decode_image, raw),
                           ("jpeg_1280x960", rosmsg.decode_compressed_image, jpeg)):
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn(data)
            ts.append((time.perf_counter() - t0) * 1e3)
        out[name] = {"bytes": len(data), **_summary(ts)}
    return out


def memory_summary(rss: list[tuple[float, float]], *, warmup_s: float) -> dict:
    after = [(t, m) for t, m in rss if t >= warmup_s]
    if len(after) < 2:
        return {"warmup_s": warmup_s, "samples": len(rss)}
    base = after[0][1]
    tail = [m for _, m in after[-max(1, len(after) // 10):]]
    return {"warmup_s": warmup_s, "samples": len(rss), "rss_at_warmup_mb": base,
            "rss_end_mb": round(float(np.mean(tail)), 1), "rss_max_mb": max(m for _, m in after),
            "growth_end_mb": round(float(np.mean(tail)) - base, 1),
            "growth_max_mb": round(max(m for _, m in after) - base, 1)}


def _plot(out_dir: Path, result: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.4), dpi=80, gridspec_kw={"width_ratios": [2, 1]})
    ax = axes[0]
    labels, p50, p99 = [], [], []
    rows = [(result["latency"].get(key), label) for key, label in (
        ("one_sock", "1 sock"), ("one_sock_shm_publisher", "shm"), ("one_sock_jpeg", "JPEG"),
        ("one_sock_rerun_serve", "Rerun\nserve"), ("ten_socks", "10 socks"))]
    rows += [(result.get("overlap", {}).get("one_sock", {}).get(key), label)
             for key, label in (("overlap_off", "overlap\noff"), ("overlap_on", "overlap\non"))]
    rows += [(result.get("inventory", {}).get(key), label)
             for key, label in (("no_inventory", "no\ninventory"), ("inventory", "inventory"))]
    for row, label in rows:
        if row is not None:
            labels.append(label)
            p50.append(row["end_to_end_ms"]["p50"])
            p99.append(row["end_to_end_ms"]["p99"])
    x = np.arange(len(labels))
    ax.bar(x - 0.2, p50, 0.4, label="p50")
    ax.bar(x + 0.2, p99, 0.4, label="p99")
    ax.axhline(GOALS["p50_ms_one_sock"], color="g", ls="--", lw=1, label="p50 goal")
    ax.axhline(GOALS["p99_ms_one_sock"], color="r", ls="--", lw=1, label="p99 goal")
    ax.set_xticks(x, labels, fontsize=7)
    ax.set_ylabel("publish -> perception (ms)")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax = axes[1]
    rss = result["soak"].get("rss_mb", [])
    if rss:
        t, m = zip(*rss)
        ax.plot(t, m)
        ax.axvline(result["soak"]["memory"]["warmup_s"], color="k", ls=":", lw=1)
    ax.set_xlabel("soak time (s), 30 Hz input")
    ax.set_ylabel("daemon RSS (MB)")
    fig.tight_layout()
    fig.savefig(out_dir / "daemon.png")
    plt.close(fig)


def _git_head() -> dict | None:
    """The commit the benchmark ran on and the daemon / world files that differed from it."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "daemon", "sim/world",
                                "bench/daemon_bench.py"],
                               cwd=REPO, capture_output=True, text=True, timeout=10, check=True).stdout.split("\n")
    except (OSError, subprocess.SubprocessError):
        return None
    return {"head": head, "modified": sorted(line[3:] for line in dirty if line.strip())}


def main(out_dir: Path, *, quick: bool) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # one sock: 200 frames, so p99 is the 2nd-largest sample, not the largest
    n_one, n_side, n_ten, n_pair, n_pair_ten, n_serve = (
        (20, 10, 4, 10, 3, 10) if quick else (200, 60, 30, 100, 20, 60))
    sustained_s, soak_s, overlap_rate_s = (15.0, 60.0, 10.0) if quick else (60.0, 600.0, 30.0)
    from sim.world.dataset import GENERATOR_VERSION

    t_bench = time.monotonic()
    ones, about_one = scene_set(1, first_seed=1, n_scenes=6 if quick else 24)
    tens, about_ten = scene_set(10, first_seed=100, n_scenes=3 if quick else 12)
    one = ones[0]  # the single-scene rows (decode cost, in-process profile, sustained rate, soak)
    real_jpegs, real_names = real_pile_jpegs()
    result: dict = {
        "data": {"source": "synthetic (sim.world: rendered flat sideways socks on the world's backgrounds, "
                           "many scenes per row); real: the pile photographs of ../shared/real-socks/dev "
                           "as their own JPEG files, no CameraInfo",
                 "image": f"{WIDTH}x{HEIGHT} rgb8 sensor_msgs/Image CDR, {PX_PER_MM} px/mm",
                 "scenes": {"one_sock": about_one, "ten_socks": about_ten, "real_piles": real_names}},
        "quick": quick, "goals": GOALS,
        "generator_version": GENERATOR_VERSION,
        "code": _git_head(),
        "machine": {"cpus": os.cpu_count(), "loadavg_at_start": [round(v, 2) for v in os.getloadavg()],
                    "niceness": os.nice(0),
                    "note": "latency rows: one frame in flight; e2e = put -> our callback; transport in = "
                            "put -> the daemon's callback, out = end of the daemon's work -> our callback "
                            "(JSON encoding, put, delivery); CPU = thread CPU of each stage; the load "
                            "average of each run is in its row"},
        "decode": decode_cost(one, repeats=10 if quick else 50),
        "latency": {},
    }
    log.info("in-process frame path and profile ...")
    result["in_process_one_sock"] = in_process_run(one, n_frames=5 if quick else 30)
    dut = DaemonUnderTest()
    try:
        result["degraded_stages"] = dut.status()["degraded"]
        log.info("latency, one sock (the default path: CDR Image bytes over Zenoh) ...")
        result["latency"]["one_sock"] = latency_run(dut, ones, n_frames=n_one)
        log.info("latency, one sock, published through shared memory ...")
        result["latency"]["one_sock_shm_publisher"] = latency_run(dut, ones, n_frames=n_side, shm=True)
        result["shm_publisher_fallbacks"] = getattr(dut.pub_shm, "fallbacks", None)
        log.info("latency, one sock, JPEG CompressedImage input ...")
        result["latency"]["one_sock_jpeg"] = latency_run(dut, ones, n_frames=n_side, compressed=True)
        log.info("latency, ten socks ...")
        result["latency"]["ten_socks"] = latency_run(dut, tens, n_frames=n_ten)
        log.info("sustained 30 Hz for %.0f s ...", sustained_s)
        result["sustained"] = rate_run(dut, one, rate_hz=30.0, duration_s=sustained_s)
        log.info("soak 30 Hz for %.0f s ...", soak_s)
        soak = rate_run(dut, one, rate_hz=30.0, duration_s=soak_s, sample_rss_every_s=2.0 if quick else 5.0)
        soak["memory"] = memory_summary(soak.get("rss_mb", []), warmup_s=min(20.0, soak_s / 3))
        result["soak"] = soak
    finally:
        result["shutdown"] = dut.close()

    if real_jpegs:
        log.info("latency, real phone photographs of piles (JPEG files as sent, no CameraInfo) ...")
        dut = DaemonUnderTest(camera_info=False)
        try:
            result["latency"]["real_pile_photos"] = latency_run(
                dut, None, jpeg_files=real_jpegs, n_frames=2 * len(real_jpegs) if quick else 6 * len(real_jpegs),
                warmup=1)
        finally:
            result["shutdown_real"] = dut.close()
    else:
        result["latency"]["real_pile_photos"] = {"skipped": "../shared/real-socks/dev is absent"}

    log.info("overlap off / on, frames interleaved ...")
    duts = {"overlap_off": DaemonUnderTest(key_tag="off", extra=("--set", "perception.overlap=false")),
            "overlap_on": DaemonUnderTest(key_tag="on", extra=("--set", "perception.overlap=true"))}
    try:
        overlap = {"one_sock": latency_runs(duts, ones, n_frames=n_pair),
                   "ten_socks": latency_runs(duts, tens, n_frames=n_pair_ten)}
        # throughput: each alone at 30 Hz (latest wins), one after the other
        overlap["sustained_30hz"] = {name: rate_run(d, one, rate_hz=30.0, duration_s=overlap_rate_s)
                                     for name, d in duts.items()}
        overlap["frames_received"] = {name: d.status()["frames"]["received"] for name, d in duts.items()}
    finally:
        overlap["shutdown"] = {name: d.close() for name, d in duts.items()}
    result["overlap"] = overlap

    log.info("inventory on / off, frames interleaved ...")
    import tempfile

    with tempfile.TemporaryDirectory(prefix="sockd-bench-") as tmp:
        duts = {"no_inventory": DaemonUnderTest(key_tag="noinv"),
                "inventory": DaemonUnderTest(key_tag="inv", inventory_path=Path(tmp) / "inventory.sqlite")}
        try:
            inv = latency_runs(duts, ones, n_frames=n_pair)
            inv["inventory_status"] = duts["inventory"].status()["inventory"]
        finally:
            inv["shutdown"] = {name: d.close() for name, d in duts.items()}
    result["inventory"] = inv

    log.info("latency with Rerun serving and no viewer ...")
    dut = DaemonUnderTest(rerun="serve")
    try:
        result["latency"]["one_sock_rerun_serve"] = latency_run(dut, ones, n_frames=n_serve)
    finally:
        result["shutdown_rerun_serve"] = dut.close()
    lat1, lat10 = result["latency"]["one_sock"], result["latency"]["ten_socks"]
    phone = result["latency"]["real_pile_photos"].get("end_to_end_ms", {}).get("p50")
    result["verdict"] = {
        "p50_ms_one_sock": lat1["end_to_end_ms"]["p50"], "p99_ms_one_sock": lat1["end_to_end_ms"]["p99"],
        "p50_goal_met": lat1["end_to_end_ms"]["p50"] < GOALS["p50_ms_one_sock"],
        "p99_goal_met": lat1["end_to_end_ms"]["p99"] < GOALS["p99_ms_one_sock"],
        "p50_ms_ten_socks": lat10["end_to_end_ms"]["p50"],
        "p50_ten_socks_goal_met": lat10["end_to_end_ms"]["p50"] < GOALS["p50_ms_ten_socks"],
        "p50_ms_phone_photo_ten_socks": phone,
        "p50_phone_photo_goal_met": None if phone is None else phone < GOALS["p50_ms_phone_photo_ten_socks"],
        "loadavg_1min_during_one_sock": lat1["loadavg_1min"],
        "transport_p50_ms": lat1["transport_total_ms"]["p50"],
        "transport_p50_ms_in_out": [lat1["transport_in_ms"]["p50"], lat1["transport_out_ms"]["p50"]],
        "transport_goal_met": lat1["transport_total_ms"]["p50"] < GOALS["transport_ms"],
        "transport_p50_ms_shm_publisher":
            result["latency"]["one_sock_shm_publisher"]["transport_total_ms"]["p50"],
        "memory_growth_mb": result["soak"]["memory"].get("growth_max_mb"),
        "memory_goal_met": (result["soak"]["memory"].get("growth_max_mb") is not None
                            and result["soak"]["memory"]["growth_max_mb"] < GOALS["memory_growth_mb"]),
        "backlog_grows": bool(result["soak"]["latency_slope_ms_per_s"] is not None
                              and result["soak"]["latency_slope_ms_per_s"] > 1.0),
    }
    result["machine"]["loadavg_at_end"] = [round(v, 2) for v in os.getloadavg()]
    result["wall_s"] = round(time.monotonic() - t_bench, 1)
    (out_dir / "daemon.json").write_text(json.dumps(result, indent=2) + "\n")
    _plot(out_dir, result)
    return result


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO)
    main(REPO / "bench" / "out", quick="--quick" in sys.argv)
