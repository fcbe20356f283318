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
GOALS = {"p50_ms_one_sock": 150.0, "p99_ms_one_sock": 300.0, "memory_growth_mb": 50.0, "transport_ms": 5.0}


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def synthetic_frame(n_socks: int, *, seed: int, size_wh: tuple[int, int] = (WIDTH, HEIGHT),
                    px_per_mm: float = PX_PER_MM) -> tuple[np.ndarray, int]:
    """A scene of ``n_socks`` flat socks from the sock world (default 1280x960 at 1 px/mm);
    returns (rgb, seed used).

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
            scene = compose_scene(socks, rng=rng, size_wh=size_wh)
        except ValueError as exc:
            log.info("sock world refused seed %d (%s); trying the next", s, exc)
            continue
        return scene.rgb, s
    raise RuntimeError(f"the sock world refused seeds {seed}..{seed + 49}")


def scene_that_segments(n_socks: int, *, seed: int, tries: int = 30) -> tuple[np.ndarray, int, list[int]]:
    """A :func:`synthetic_frame` whose socks the shipped segmentation finds as ``n_socks`` regions.

    Some scenes are hard for the segmentation (a green-striped sock on the green cloth splits in
    three): those measure the segmentation, not "one sock", so they are skipped and listed.
    Returns (rgb, seed used, seeds skipped); after ``tries`` scenes the last one is used.
    """
    from daemon.perception.segmentation import segment_socks

    skipped = []
    s = seed
    for _ in range(tries):
        rgb, used = synthetic_frame(n_socks, seed=s)
        if len(segment_socks(rgb, px_per_mm=PX_PER_MM)) == n_socks:
            return rgb, used, skipped
        skipped.append(used)
        s = used + 1
    log.warning("no scene of %d socks segmented into %d regions in %d tries; using seed %d",
                n_socks, n_socks, tries, skipped[-1])
    return rgb, skipped[-1], skipped[:-1]


def camera_info_bytes() -> bytes:
    from daemon import rosmsg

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


class DaemonUnderTest:
    """A ``sockd daemon`` subprocess and a Zenoh session that feeds it and listens to it."""

    def __init__(self, *, rerun: str = "off", extra: tuple[str, ...] = ()):
        import zenoh

        from daemon import net
        from daemon.zenoh_io import image_publisher, shm_image_publisher

        self.endpoint = f"tcp/127.0.0.1:{_free_port()}"
        args = [sys.executable, "-m", "daemon.cli", "--log-level", "WARNING", "daemon", "--listen", self.endpoint,
                "--no-inventory", "--id", "bench", "--rerun", rerun, *extra]
        if rerun == "serve":
            args += ["--grpc-port", str(_free_port()), "--web-port", str(_free_port())]
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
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
        self.pub = image_publisher(self.session, net.camera_image_key(CAMERA))
        self.pub_compressed = image_publisher(self.session, net.camera_compressed_key(CAMERA))
        self.pub_shm = shm_image_publisher(self.session, net.camera_image_key(CAMERA))
        self._wait_ready()
        self.session.put(net.camera_info_key(CAMERA), camera_info_bytes())
        time.sleep(0.2)

    def _wait_ready(self, timeout_s: float = 90.0) -> None:
        from daemon import net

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
        from daemon import net

        for reply in self.session.get(net.REQUEST_STATUS_KEY, payload=b"{}", timeout=10.0):
            return json.loads(reply.ok.payload.to_bytes())
        raise RuntimeError("no status reply")

    def publish(self, frame: bytearray, stamp_ns: int, *, compressed: bool = False,
                shm: bool = False) -> None:
        """Publish a CDR Image (or CompressedImage) with its header stamp set to ``stamp_ns``;
        ``shm``: through a Zenoh shared-memory buffer (one copy) instead of bytes."""
        _set_stamp(frame, stamp_ns)  # both messages start with std_msgs/Header
        if shm:
            self.pub_shm.put(frame)
        else:
            (self.pub_compressed if compressed else self.pub).put(bytes(frame))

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


def latency_run(dut: DaemonUnderTest, rgb: np.ndarray, *, n_frames: int, timeout_s: float = 120.0,
                compressed: bool = False, shm: bool = False) -> dict:
    """One frame in flight at a time: publish, wait for its perception message.

    ``compressed``: send a JPEG CompressedImage (quality 90) instead of the raw rgb8 Image;
    ``shm``: publish through Zenoh shared memory (``daemon.zenoh_io.shm_image_publisher``)."""
    from daemon import rosmsg

    load_before = os.getloadavg()[0]
    frame = bytearray(rosmsg.encode_compressed_image(rgb, fmt="jpeg", quality=90) if compressed
                      else rosmsg.encode_image(rgb, frame_id=CAMERA))
    e2e, t_in, t_out, stages, n_socks = [], [], [], {}, []
    for i in range(n_frames + 1):  # the first frame warms up (lazy imports, caches): not counted
        stamp = time.time_ns()
        dut.publish(frame, stamp, compressed=compressed, shm=shm)
        got = dut.wait_for(stamp, timeout_s)
        if got is None:
            raise RuntimeError(f"no perception message within {timeout_s} s")
        msg, t_recv = got
        if i == 0:
            continue
        tm = msg["timings_ms"]
        e2e.append((t_recv - stamp) / 1e6)
        t_in.append((msg["received_ns"] - stamp) / 1e6)
        done_ns = msg["received_ns"] + (tm["queue"] + tm["decode"] + tm["total"]) * 1e6
        t_out.append(max(0.0, (t_recv - done_ns) / 1e6))
        for k, v in tm.items():
            stages.setdefault(k, []).append(v)
        n_socks.append(len(msg["socks"]))
    transport = np.asarray(t_in) + np.asarray(t_out)
    return {"input": "CompressedImage jpeg q90" if compressed else "Image rgb8", "bytes": len(frame),
            "publisher": "zenoh shared memory" if shm else "bytes put",
            "loadavg_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
            "end_to_end_ms": _summary(e2e), "transport_in_ms": _summary(t_in),
            "transport_out_ms": _summary(t_out), "transport_total_ms": _summary(transport),
            "stages_ms_p50": {k: _pct(v, 50) for k, v in stages.items()},
            "socks_found": {"min": int(min(n_socks)), "max": int(max(n_socks))}}


def rate_run(dut: DaemonUnderTest, rgb: np.ndarray, *, rate_hz: float, duration_s: float,
             sample_rss_every_s: float | None = None) -> dict:
    """Publish at ``rate_hz`` for ``duration_s``; latency over time, drops, optional RSS samples."""
    from daemon import rosmsg

    frame = bytearray(rosmsg.encode_image(rgb, frame_id=CAMERA))
    before = dut.status()["frames"]
    period = 1.0 / rate_hz
    stamps, rss = [], []
    t_start = time.monotonic()
    next_t = t_start
    next_rss = t_start
    while time.monotonic() - t_start < duration_s:
        now = time.monotonic()
        if sample_rss_every_s and now >= next_rss:
            rss.append((round(now - t_start, 2), round(rss_mb(dut.proc.pid), 1)))
            next_rss += sample_rss_every_s
        stamp = time.time_ns()
        dut.publish(frame, stamp)
        stamps.append(stamp)
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
    # the last frame sent is never replaced, so it must come back (latest frame wins)
    last = dut.wait_for(stamps[-1], 60.0)
    after = dut.status()["frames"]
    got = [(s, dut.messages[s]) for s in stamps if s in dut.messages]
    lat = np.array([(t - s) / 1e6 for s, (_, t) in got])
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


def decode_cost(rgb: np.ndarray, *, repeats: int) -> dict:
    from daemon import rosmsg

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

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), dpi=80)
    ax = axes[0]
    labels, p50, p99 = [], [], []
    for key, label in (("one_sock", "1 sock"), ("one_sock_jpeg", "1 sock, JPEG"), ("ten_socks", "10 socks"),
                       ("one_sock_rerun_serve", "1 sock, Rerun serve")):
        if key in result["latency"]:
            s = result["latency"][key]["end_to_end_ms"]
            labels.append(label)
            p50.append(s["p50"])
            p99.append(s["p99"])
    x = np.arange(len(labels))
    ax.bar(x - 0.2, p50, 0.4, label="p50")
    ax.bar(x + 0.2, p99, 0.4, label="p99")
    ax.axhline(GOALS["p50_ms_one_sock"], color="g", ls="--", lw=1, label="p50 goal")
    ax.axhline(GOALS["p99_ms_one_sock"], color="r", ls="--", lw=1, label="p99 goal")
    ax.set_xticks(x, labels, fontsize=8)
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


def main(out_dir: Path, *, quick: bool) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n_one, n_ten, n_serve = (8, 4, 6) if quick else (40, 15, 20)
    sustained_s, soak_s = (15.0, 60.0) if quick else (60.0, 600.0)
    from sim.world.dataset import GENERATOR_VERSION

    t_bench = time.monotonic()
    one, seed_one, skipped_one = scene_that_segments(1, seed=1)
    ten, seed_ten, skipped_ten = scene_that_segments(10, seed=100)
    result: dict = {
        "data": {"source": "synthetic (sim.world: rendered flat sideways socks composed on green cloth)",
                 "image": f"{WIDTH}x{HEIGHT} rgb8 sensor_msgs/Image CDR, {PX_PER_MM} px/mm",
                 "seeds": {"one_sock": seed_one, "ten_socks": seed_ten},
                 "seeds_skipped_segmentation_miscount": {"one_sock": skipped_one, "ten_socks": skipped_ten}},
        "quick": quick, "goals": GOALS,
        "generator_version": GENERATOR_VERSION,
        "machine": {"cpus": os.cpu_count(), "loadavg_at_start": [round(v, 2) for v in os.getloadavg()],
                    "niceness": os.nice(0),
                    "note": "shared 2-core machine; other work ran at the same time (load averages "
                            "per run below)"},
        "decode": decode_cost(one, repeats=10 if quick else 50),
        "latency": {},
    }
    dut = DaemonUnderTest()
    try:
        result["degraded_stages"] = dut.status()["degraded"]
        log.info("latency, one sock ...")
        result["latency"]["one_sock"] = latency_run(dut, one, n_frames=n_one)
        log.info("latency, one sock, published through shared memory ...")
        result["latency"]["one_sock_shm_publisher"] = latency_run(dut, one, n_frames=n_one, shm=True)
        result["shm_publisher_fallbacks"] = getattr(dut.pub_shm, "fallbacks", None)
        log.info("latency, one sock, JPEG CompressedImage input ...")
        result["latency"]["one_sock_jpeg"] = latency_run(dut, one, n_frames=n_one, compressed=True)
        log.info("latency, ten socks ...")
        result["latency"]["ten_socks"] = latency_run(dut, ten, n_frames=n_ten)
        log.info("sustained 30 Hz for %.0f s ...", sustained_s)
        result["sustained"] = rate_run(dut, one, rate_hz=30.0, duration_s=sustained_s)
        log.info("soak 30 Hz for %.0f s ...", soak_s)
        soak = rate_run(dut, one, rate_hz=30.0, duration_s=soak_s, sample_rss_every_s=2.0 if quick else 5.0)
        soak["memory"] = memory_summary(soak.get("rss_mb", []), warmup_s=min(20.0, soak_s / 3))
        result["soak"] = soak
    finally:
        result["shutdown"] = dut.close()
    log.info("latency with Rerun serving and no viewer ...")
    dut = DaemonUnderTest(rerun="serve")
    try:
        result["latency"]["one_sock_rerun_serve"] = latency_run(dut, one, n_frames=n_serve)
    finally:
        result["shutdown_rerun_serve"] = dut.close()
    lat1 = result["latency"]["one_sock"]
    result["verdict"] = {
        "p50_ms_one_sock": lat1["end_to_end_ms"]["p50"], "p99_ms_one_sock": lat1["end_to_end_ms"]["p99"],
        "p50_goal_met": lat1["end_to_end_ms"]["p50"] < GOALS["p50_ms_one_sock"],
        "p99_goal_met": lat1["end_to_end_ms"]["p99"] < GOALS["p99_ms_one_sock"],
        "transport_p50_ms": lat1["transport_total_ms"]["p50"],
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
