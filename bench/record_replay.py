"""Record / replay benchmark: recording throughput, replay pacing, and a simulated run round-tripped.

1. ``sockd record`` under a 30 Hz stream of 1280x960 rgb8 frames (synthetic noise images, 3.7 MB
   each), then under a burst sent as fast as Zenoh takes it: messages kept and dropped, MB/s.
2. ``sockd replay --rate 1`` of a 30 Hz bag (640x480 sock-world frames): how closely the arrival
   times at a subscriber follow the recorded spacing.
3. A simulated run: ``sockd sim`` (one pair, 1280x960 camera) against ``sockd daemon`` while
   ``sockd record`` records; the bag is then replayed twice with ``--as-fast-as-consumed`` into the
   same daemon. Reports the frames the simulator published and the bag holds, and how many
   perception messages of the replays equal each other and the live run's (timing fields and the
   frame counter left out, :func:`daemon.cli.replay.comparable`).

Results: ``bench/out/record_replay.json`` and ``record_replay.png`` (replay arrival error).
"""

from __future__ import annotations

import json
import logging
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

log = logging.getLogger("sockd.bench.record_replay")

REPO = Path(__file__).resolve().parents[1]
CAMERA = "top"
SIM_SCENARIO = """
[scenario]
name = "record-replay bench"
seed = 3
pairs = 1
strays = 0
inside_out_share = 0.0
bunched_share = 0.0
[camera]
width_px = 1280
height_px = 960
focal_px = 1000.0
rate_hz = 1.0
[executive]
max_actions = {max_actions}
perception_timeout_s = 120.0
"""


def _sockd(*args: str, stdout=subprocess.DEVNULL) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "daemon.cli", *args], cwd=REPO, env=env, stdout=stdout,
                            stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen, *, timeout_s: float, interrupt: bool = False) -> tuple[int, str]:
    if interrupt:
        proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        raise RuntimeError(f"{proc.args[3]} (pid {proc.pid}) overran {timeout_s} s:\n{err[-2000:]}") from None
    return proc.returncode, err


def _start_recorder(out: Path, endpoint: str) -> subprocess.Popen:
    proc = _sockd("record", "--out", str(out), "--connect", endpoint, "--camera", CAMERA)
    deadline = time.monotonic() + 60
    while "recording into" not in (proc.stderr.readline() or ""):
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"sockd record did not start: {_finish(proc, timeout_s=5)[1]}")
    return proc


def _wait_matching(pub, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pub.matching_status.matching:
        if time.monotonic() > deadline:
            raise RuntimeError(f"nobody subscribed within {timeout_s} s")
        time.sleep(0.05)


def _bag_mb(path: Path) -> float:
    return sum(f.stat().st_size for f in path.iterdir()) / 1e6


def _stats_ms(values_s) -> dict:
    v = np.abs(np.asarray(values_s, dtype=float)) * 1e3
    return {"median_ms": round(float(np.median(v)), 2), "p95_ms": round(float(np.percentile(v, 95)), 2),
            "max_ms": round(float(v.max()), 2)}


# --------------------------------------------------------------------------------------------
# 1. recording throughput


def record_throughput(tmp: Path, *, duration_s: float, burst_frames: int) -> dict:
    import zenoh

    from bench.daemon_bench import _free_port
    from schemas import bag, net, rosmsg

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    rgb = np.random.default_rng(0).integers(0, 256, (960, 1280, 3), dtype=np.uint8)
    frame = bytearray(rosmsg.encode_image(rgb, stamp_ns=1))
    out = {"frame_bytes": len(frame)}
    with zenoh.open(net.zenoh_config(listen=[endpoint])) as session:
        pub = session.declare_publisher(net.camera_image_key(CAMERA),
                                        congestion_control=zenoh.CongestionControl.BLOCK)
        for name, rate_hz, n in (("rate_30hz", 30.0, int(duration_s * 30)), ("burst", None, burst_frames)):
            path = tmp / f"throughput_{name}.mcap"
            rec = _start_recorder(path, endpoint)
            _wait_matching(pub)
            t0 = time.monotonic()
            for i in range(n):
                if rate_hz is not None:
                    delay = t0 + i / rate_hz - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                struct.pack_into("<iI", frame, 4, 1 + i, 0)  # header stamp: 1 + i seconds
                pub.put(bytes(frame))
            send_s = time.monotonic() - t0
            time.sleep(1.0)  # let the recorder drain its queue before it is stopped
            rc, err = _finish(rec, timeout_s=120, interrupt=True)
            if rc != 0:
                raise RuntimeError(f"sockd record failed ({rc}): {err[-2000:]}")
            kept = bag.bag_topics(path)[bag.camera_topic(CAMERA, "image")].count
            stamps = [bag.header_stamp_ns(m.cdr) // 1_000_000_000 for m in bag.read_bag(path)]
            missing = sorted(set(range(1, n + 1)) - set(stamps))
            out[name] = {"sent": n, "recorded": kept, "dropped": n - kept, "send_s": round(send_s, 2),
                         "send_mb_per_s": round(n * len(frame) / 1e6 / send_s, 1),
                         "bag_mb": round(_bag_mb(path), 1), "in_order": stamps == sorted(stamps),
                         "out_of_order_pairs": sum(b < a for a, b in zip(stamps, stamps[1:])),
                         "missing_frames_first_10": missing[:10],
                         "recorder_summary": err.strip().splitlines()[-1]}
            log.info("record %s: %s", name, out[name])
    return out


# --------------------------------------------------------------------------------------------
# 2. replay pacing


def replay_pacing(tmp: Path, *, n_frames: int) -> tuple[dict, dict]:
    import zenoh

    from bench.daemon_bench import _free_port, synthetic_frame
    from schemas import bag, net, rosmsg

    rgb, _ = synthetic_frame(2, seed=1, size_wh=(640, 480))
    t0_ns = 1_700_000_000_000_000_000
    period_ns = 33_333_333
    msgs = [(bag.camera_topic(CAMERA, "image"), rosmsg.IMAGE_TYPE, t0_ns + i * period_ns,
             rosmsg.encode_image(rgb, stamp_ns=t0_ns + i * period_ns)) for i in range(n_frames)]
    bag.write_bag(tmp / "pacing.mcap", msgs)
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    results, errors = {}, {}
    with zenoh.open(net.zenoh_config(listen=[endpoint])) as session:
        for rate in (1.0, 2.0):
            arrivals: list[tuple[int, int]] = []

            def on_frame(sample, arrivals=arrivals):
                arrivals.append((time.monotonic_ns(), bag.header_stamp_ns(sample.payload.to_bytes())))

            sub = session.declare_subscriber(net.camera_image_key(CAMERA), on_frame)
            rc, err = _finish(_sockd("replay", str(tmp / "pacing.mcap"), "--rate", str(rate),
                                     "--connect", endpoint), timeout_s=120)
            sub.undeclare()
            if rc != 0:
                raise RuntimeError(f"sockd replay failed ({rc}): {err[-2000:]}")
            t = np.array([a for a, _ in arrivals], dtype=np.int64)
            s = np.array([b for _, b in arrivals], dtype=np.int64)
            expected_s = (s - s[0]) / 1e9 / rate
            actual_s = (t - t[0]) / 1e9
            err_s = actual_s - expected_s
            # the first frame carries the start-up lag; the schedule is kept relative to the start
            lag_s = float(np.median(err_s[1:])) if len(err_s) > 1 else 0.0
            jitter_s = err_s[1:] - lag_s
            gaps = np.diff(actual_s) - np.diff(expected_s)
            results[f"rate_{rate:g}"] = {
                "frames": n_frames, "received": len(arrivals),
                "duration_expected_s": round(float(expected_s[-1]), 3),
                "duration_actual_s": round(float(actual_s[-1]), 3),
                "first_frame_lag_ms": round(-lag_s * 1e3, 2),
                "jitter_around_schedule": _stats_ms(jitter_s), "gap_error": _stats_ms(gaps)}
            errors[f"rate {rate:g}"] = jitter_s * 1e3
            log.info("replay rate %g: %s", rate, results[f"rate_{rate:g}"])
    return results, errors


# --------------------------------------------------------------------------------------------
# 3. a simulated run, recorded and replayed


def sim_round_trip(tmp: Path, *, max_actions: int) -> dict:
    from bench.daemon_bench import DaemonUnderTest
    from daemon.cli.replay import comparable
    from schemas import bag

    (tmp / "scenario.toml").write_text(SIM_SCENARIO.format(max_actions=max_actions))
    dut = DaemonUnderTest()
    try:
        rec = _start_recorder(tmp / "sim.mcap", dut.endpoint)
        t0 = time.monotonic()
        sim = _sockd("sim", "--scenario", str(tmp / "scenario.toml"), "--connect", dut.endpoint,
                     "--summary-json", str(tmp / "sim.json"))
        sim_rc, sim_err = _finish(sim, timeout_s=600)
        sim_s = time.monotonic() - t0
        time.sleep(1.0)
        rec_rc, rec_err = _finish(rec, timeout_s=60, interrupt=True)
        if rec_rc != 0:
            raise RuntimeError(f"sockd record failed ({rec_rc}): {rec_err[-2000:]}")
        report = json.loads((tmp / "sim.json").read_text()) if (tmp / "sim.json").exists() else {}
        topics = {t: i.count for t, i in bag.bag_topics(tmp / "sim.mcap").items()}
        image_stamps = [bag.header_stamp_ns(m.cdr) for m in bag.read_bag(
            tmp / "sim.mcap", topics=[bag.camera_topic(CAMERA, "image")])]
        live = {stamp: msg for stamp, (msg, _) in dut.messages.items()}
        passes = []
        for _ in range(2):
            dut.messages.clear()
            t1 = time.monotonic()
            rc, err = _finish(_sockd("replay", str(tmp / "sim.mcap"), "--as-fast-as-consumed",
                                     "--consume-timeout-s", "120", "--connect", dut.endpoint), timeout_s=900)
            if rc != 0:
                raise RuntimeError(f"sockd replay failed ({rc}): {err[-2000:]}")
            passes.append(({stamp: msg for stamp, (msg, _) in dut.messages.items()}, time.monotonic() - t1))
    finally:
        closed = dut.close()
    (first, first_s), (second, second_s) = passes
    unique_stamps = sorted(set(image_stamps))
    both_live = [s for s in unique_stamps if s in live and s in first]
    return {
        "sim_exit_code": sim_rc, "sim_wall_s": round(sim_s, 1),
        "sim_frames_published": report.get("frames_published"),
        "sim_stop_reason": report.get("stop_reason"),
        "bag_messages": topics,
        "bag_images": len(image_stamps), "bag_distinct_image_stamps": len(unique_stamps),
        "live_perception_messages": len(live),
        "replay_perception_messages": [len(first), len(second)],
        "replay_wall_s": [round(first_s, 1), round(second_s, 1)],
        "replays_identical": sum(comparable(first[s]) == comparable(second[s])
                                 for s in unique_stamps if s in first and s in second),
        "frames_processed_live_and_replayed": len(both_live),
        "replay_identical_to_live": sum(comparable(first[s]) == comparable(live[s]) for s in both_live),
        "daemon_exit": closed,
        "sim_log_tail": sim_err.strip().splitlines()[-8:],
    }


def _plot(path: Path, errors: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=100)
    for label, err_ms in errors.items():
        ax.plot(np.arange(len(err_ms)), err_ms, label=label, lw=1)
    ax.set_xlabel("frame")
    ax.set_ylabel("arrival - schedule - lag (ms)")
    ax.set_title("sockd replay pacing, 30 Hz bag, 640x480")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(out_dir: Path, *, quick: bool) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result: dict = {"machine": f"{os.cpu_count()} cores, shared with other work",
                    "load_average_1min_at_start": round(os.getloadavg()[0], 2), "quick": quick}
    with tempfile.TemporaryDirectory(prefix="sockd-record-replay-") as tmp_name:
        tmp = Path(tmp_name)
        result["record_throughput_1280x960_rgb8"] = record_throughput(
            tmp, duration_s=3.0 if quick else 10.0, burst_frames=30 if quick else 150)
        pacing, errors = replay_pacing(tmp, n_frames=30 if quick else 150)
        result["replay_pacing_640x480"] = pacing
        _plot(out_dir / "record_replay.png", errors)
        result["sim_round_trip"] = sim_round_trip(tmp, max_actions=1 if quick else 3)
    (out_dir / "record_replay.json").write_text(json.dumps(result, indent=2))
    return result
