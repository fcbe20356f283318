"""The closed loop over seeded scenarios: the real daemon (a separate process, Zenoh on loopback)
and the pybullet simulator with its task executive (this process).

Data: synthetic, the default scenario of ``sim/scenario.py`` (six pairs and a stray from the sock
world, some inside-out, some bunched) drawn with the REPORT seeds (:data:`SEED_SETS`): the
executive's thresholds were tuned on the tuning seeds 0..19, so the figures come from seeds no
choice has looked at (``--seeds tuning`` runs the tuning seeds). Outcomes from the simulator's
ground truth. Each seed runs against the ground-truth responder (``sim.oracle``: perfect
perception, the loop's upper bound; ``oracle_baseline``) and against the real daemon (the
top-level numbers). Writes ``bench/out/loop.json`` and ``bench/out/loop.png``.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

log = logging.getLogger("sockd.bench.loop")

N_SCENARIOS = 20
N_QUICK = 3
#: scenario seeds: ``tuning`` for choosing the executive's and the daemon's constants (seeds
#: 0..19, on which MIN_PAIR_CONFIDENCE, SURE_BUNCHED_P and BUNCH_REGRASP_SHARES were chosen),
#: ``report`` for the figures (never used for a choice; keep them so)
SEED_SETS = {"tuning": tuple(range(0, N_SCENARIOS)), "report": tuple(range(100, 100 + N_SCENARIOS))}


def scenario_seeds(seed_set: str, *, quick: bool) -> tuple[int, ...]:
    """The seeds a run uses: the named set (``tuning`` or ``report``), its first
    :data:`N_QUICK` when ``quick``."""
    if seed_set not in SEED_SETS:
        raise ValueError(f"seed_set must be one of {sorted(SEED_SETS)}, got {seed_set!r}")
    seeds = SEED_SETS[seed_set]
    return seeds[:N_QUICK] if quick else seeds
#: a scenario stops after this many primitives (13 socks, up to 4 tries each at one place)
MAX_ACTIONS = 40


def _start_daemon(run_dir: Path, port: int):
    from daemon.cli.run import Child

    child = Child("daemon", [sys.executable, "-m", "daemon.cli", "daemon", "--listen",
                             f"tcp/127.0.0.1:{port}", "--rerun", "off", "--no-inventory"],
                  log_path=run_dir / "daemon.log")
    deadline = time.monotonic() + 180.0
    while not child.ready.wait(0.2):
        if child.proc.poll() is not None or time.monotonic() > deadline:
            child.stop()
            raise RuntimeError(f"the daemon did not come up; see {run_dir / 'daemon.log'}")
    return child


ROW_KEYS = ("complete", "stop_reason", "actions", "attempts", "successes", "wrong_flips",
            "wrong_flattens", "wrong_pairs", "refused_plans", "attempts_per_sock", "sim_s", "wall_s",
            "looks", "max_tracking_error_m", "phase_s", "daemon_ms", "problems", "perception_errors")


def process_cpu_s(pid: int) -> float | None:
    """CPU seconds (user + system) a process has used so far, from ``/proc``; None where that
    cannot be read (not Linux, the process gone)."""
    try:
        fields = Path(f"/proc/{int(pid)}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    # after the command name: state is field 3, utime and stime fields 14 and 15 (1-based)
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _row(seed: int, report: dict) -> dict:
    """One scenario's line in loop.json: its report, the perception errors summed over its looks
    and the wrong or unsure decisions one by one (``perception_wrong``)."""
    from sim.diagnosis import wrong_decisions

    return {"seed": seed, **{k: report[k] for k in ROW_KEYS},
            "perception_wrong": wrong_decisions(report["perception_looks"]),
            "pair_records": report["pair_records"], "refusals": report["refusals"]}


def _oracle_row(seed: int, responder_session, session, looks: list) -> dict:
    """One seed against the ground-truth responder (both Zenoh sessions in this process)."""
    from sim.cell.bullet import BulletScene
    from sim.cell.looks import world_looks
    from sim.executive.link import DaemonLink
    from sim.executive.loop import Executive
    from sim.oracle import OracleResponder
    from sim.scenario import build_table, load_scenario

    scenario = load_scenario(None, seed=seed, max_actions=MAX_ACTIONS)
    cam = scenario.camera_spec()
    table = build_table(scenario, looks=world_looks(px_per_mm=cam.px_per_mm))
    oracle = OracleResponder(responder_session, table)
    try:
        with BulletScene(camera=cam, seed=scenario.seed) as scene:
            report = Executive(DaemonLink(session), scene=scene, table=table, rate_hz=scenario.rate_hz,
                               max_actions=scenario.max_actions).run().to_json()
    finally:
        oracle.close()
    looks.extend(report["perception_looks"])
    log.info("oracle scenario %d: %s in %.0f s", seed,
             "complete" if report["complete"] else "INCOMPLETE", report["wall_s"])
    return _row(seed, report)


def _plot(path: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = [r["seed"] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), dpi=90)
    colours = ["tab:green" if r["complete"] else "tab:red" for r in rows]
    axes[0].bar(seeds, [r["wall_s"] for r in rows], color=colours)
    axes[0].axhline(120, color="k", lw=0.8, ls="--")
    axes[0].set(xlabel="scenario seed", ylabel="wall s", title="wall time (green: complete)")
    axes[1].bar(seeds, [r["attempts_per_sock"] or 0 for r in rows], color=colours)
    axes[1].set(xlabel="scenario seed", ylabel="attempts / sock", title="primitive attempts per sock")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _aggregate(rows: list[dict], *, n_planned: int, quick: bool, degraded: list[str],
               looks: list[dict] | None = None, seed_set: str = "report") -> dict:
    from sim.diagnosis import summarize
    from sim.world.dataset import GENERATOR_VERSION

    walls = [r["wall_s"] for r in rows] or [float("nan")]
    return {
        "benchmark": "loop",
        "world": GENERATOR_VERSION,
        "models": _model_record(),
        "commit": _commit(),
        "data": "synthetic: default scenario (6 pairs + 1 stray, sim.world socks), the "
                f"{seed_set} seeds {list(scenario_seeds(seed_set, quick=quick))[:n_planned]}; "
                "outcomes from the simulator's ground truth; real daemon over Zenoh",
        "seeds": {"used": seed_set, "tuning": list(SEED_SETS["tuning"]),
                  "report": list(SEED_SETS["report"]),
                  "rule": "constants are chosen on the tuning seeds; figures come from the "
                          "report seeds, which no choice has looked at"},
        "quick": quick,
        "n_scenarios": len(rows),
        "n_scenarios_planned": n_planned,
        "max_actions": MAX_ACTIONS,
        "completion_rate": float(np.mean([r["complete"] for r in rows])) if rows else None,
        "wrong_flips": int(sum(r["wrong_flips"] for r in rows)),
        "wrong_flattens": int(sum(r["wrong_flattens"] for r in rows)),
        "wrong_pairs": int(sum(r["wrong_pairs"] for r in rows)),
        "attempts_per_sock": float(np.mean([r["attempts_per_sock"] or 0.0 for r in rows])) if rows else None,
        "wall_s_per_scenario": float(np.mean(walls)),
        "wall_s_per_scenario_max": float(np.max(walls)),
        "sim_s_per_scenario": float(np.mean([r["sim_s"] for r in rows])) if rows else None,
        # CPU seconds per scenario of the simulator (this process) and of the daemon, and the
        # 1-minute load average after each scenario (real-daemon rows only)
        "cpu_s_per_scenario": {side: float(np.mean([r["cpu_s"][side] for r in rows]))
                               for side in ("simulator", "daemon")
                               if rows and all(r.get("cpu_s", {}).get(side) is not None for r in rows)},
        "load_avg_1min": {"min": min(r["load_avg"][0] for r in rows), "max": max(r["load_avg"][0] for r in rows)}
        if rows and all("load_avg" in r for r in rows) else None,
        "goals": {"completion_rate": ">= 0.95", "wrong_pairs": 0, "wall_s_per_scenario": "< 120"},
        "daemon_degraded": degraded,
        # every look of every scenario judged against the ground truth (sim/diagnosis.py)
        "perception_errors": summarize(looks or [], [p for r in rows for p in r["pair_records"]],
                                       [x for r in rows for x in r["refusals"]]),
        "machine": "2 cores shared with other work (see wall_s)",
        "scenarios": rows,
    }


def _simulator_key() -> str:
    """What the oracle baseline depends on: the world generator and the simulator's, the
    primitives' and this benchmark's code (not the daemon's models or perception)."""
    import hashlib

    from sim.world.dataset import GENERATOR_VERSION

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256(GENERATOR_VERSION.encode())
    for path in sorted([*root.glob("sim/**/*.py"), *root.glob("primitives/*.py"), Path(__file__)]):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _oracle_cache_path(run_dir: Path, *, quick: bool) -> Path:
    return run_dir / f"oracle_{'quick' if quick else 'full'}.json"


def _load_oracle_cache(run_dir: Path, *, quick: bool) -> dict:
    """Oracle rows (and their looks) of an earlier run on the same simulator (``_simulator_key``):
    perfect perception does not depend on the daemon, so they are reused, not rerun."""
    path = _oracle_cache_path(run_dir, quick=quick)
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except ValueError:
        return {}
    if data.get("key") != _simulator_key():
        return {}
    log.info("oracle baseline reused from %s for seeds %s", path, sorted(data["seeds"]))
    return {int(k): v for k, v in data["seeds"].items()}


def _save_oracle_cache(run_dir: Path, cached: dict, *, quick: bool) -> None:
    _oracle_cache_path(run_dir, quick=quick).write_text(json.dumps(
        {"key": _simulator_key(), "seeds": {str(k): v for k, v in cached.items()}}))


def _commit() -> str | None:
    """The checkout's HEAD (the daemon and simulator ran from its working tree)."""
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parents[1], timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None


def _model_record() -> dict:
    """The shipped model files the daemon loaded (name -> first 12 hex of their sha256)."""
    import hashlib

    models = Path(__file__).resolve().parents[1] / "daemon" / "models"
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()[:12]
            for p in sorted(models.glob("*")) if p.is_file()}


ORACLE_KEYS = ("n_scenarios", "perception_errors", "completion_rate", "wrong_flips", "wrong_flattens", "wrong_pairs",
               "attempts_per_sock", "wall_s_per_scenario", "wall_s_per_scenario_max",
               "sim_s_per_scenario", "scenarios")


def fill_oracle_cache(out_dir: Path, *, quick: bool, seed_set: str = "report") -> int:
    """Run the oracle baseline alone for the seeds the cache lacks (no daemon needed); returns
    how many it ran. ``main`` then reuses them."""
    import zenoh

    from daemon.cli.run import free_port
    from schemas import net

    run_dir = Path(out_dir) / "cache" / "loop"
    run_dir.mkdir(parents=True, exist_ok=True)
    cached = _load_oracle_cache(run_dir, quick=quick)
    port, ran = free_port(), 0
    with zenoh.open(net.zenoh_config(listen=[f"tcp/127.0.0.1:{port}"])) as responder, \
            zenoh.open(net.zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as session:
        for seed in scenario_seeds(seed_set, quick=quick):
            if seed not in cached:
                looks: list[dict] = []
                cached[seed] = {"row": _oracle_row(seed, responder, session, looks), "looks": looks}
                _save_oracle_cache(run_dir, cached, quick=quick)
                ran += 1
    return ran


def main(out_dir: Path, *, quick: bool, seed_set: str = "report") -> dict:
    """Each seed runs first against the ground-truth responder, then against the real daemon;
    ``loop.json`` is rewritten after each seed, so a run cut short still leaves honest numbers for
    the seeds it finished (``n_scenarios`` of ``n_scenarios_planned``). The oracle rows are kept in
    ``cache/loop/`` and reused while the simulator, primitives, world generator and this file are
    unchanged (perfect perception does not depend on the daemon)."""
    import zenoh

    from daemon.cli.run import free_port
    from schemas import net
    from sim.cli import run_scenario
    from sim.scenario import load_scenario

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    run_dir = out_dir / "cache" / "loop"
    run_dir.mkdir(parents=True, exist_ok=True)
    seeds = scenario_seeds(seed_set, quick=quick)
    n = len(seeds)
    port, oracle_port = free_port(), free_port()
    commit_at_start, models_at_start = _commit(), _model_record()
    daemon = _start_daemon(run_dir, port)
    rows: list[dict] = []
    looks: list[dict] = []
    oracle_looks: list[dict] = []
    oracle_rows: list[dict] = []

    def degraded() -> list[str]:
        return sorted({line.split("degraded: ", 1)[1][:160] for line in list(daemon.lines)
                       if "degraded: " in line})

    def summary() -> dict:
        result = _aggregate(rows, n_planned=n, quick=quick, degraded=degraded(), looks=looks,
                            seed_set=seed_set)
        # the daemon and simulator loaded the code of the start; others may commit meanwhile
        result["commit"], result["models"] = commit_at_start, models_at_start
        commit_now = _commit()
        result["changed_during_run"] = {
            "commit": None if commit_now == commit_at_start else commit_now,
            "models": sorted(k for k, v in _model_record().items() if models_at_start.get(k) != v)}
        oracle = {k: v for k, v in _aggregate(oracle_rows, n_planned=n, quick=quick, degraded=[],
                                              looks=oracle_looks, seed_set=seed_set).items()
                  if k in ORACLE_KEYS}
        oracle["data"] = "same seeds, perception from the simulator's ground truth (sim.oracle)"
        result["oracle_baseline"] = oracle
        return result

    try:
        with zenoh.open(net.zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as session, \
                zenoh.open(net.zenoh_config(listen=[f"tcp/127.0.0.1:{oracle_port}"])) as responder, \
                zenoh.open(net.zenoh_config(connect=[f"tcp/127.0.0.1:{oracle_port}"])) as oracle_session:
            cached = _load_oracle_cache(run_dir, quick=quick)
            for seed in seeds:
                if seed in cached:
                    oracle_rows.append(cached[seed]["row"])
                    oracle_looks.extend(cached[seed]["looks"])
                else:
                    before = len(oracle_looks)
                    oracle_rows.append(_oracle_row(seed, responder, oracle_session, oracle_looks))
                    cached[seed] = {"row": oracle_rows[-1], "looks": oracle_looks[before:]}
                    _save_oracle_cache(run_dir, cached, quick=quick)
                scenario = load_scenario(None, seed=seed, max_actions=MAX_ACTIONS)
                sim_cpu0, daemon_cpu0 = time.process_time(), process_cpu_s(daemon.proc.pid)
                report = run_scenario(scenario, session).to_json()
                daemon_cpu1 = process_cpu_s(daemon.proc.pid)
                looks.extend(report["perception_looks"])
                row = _row(seed, report)
                # the machine is shared: CPU seconds beside the wall seconds, and the load
                row["cpu_s"] = {"simulator": round(time.process_time() - sim_cpu0, 2),
                                "daemon": None if None in (daemon_cpu0, daemon_cpu1)
                                else round(daemon_cpu1 - daemon_cpu0, 2)}
                row["load_avg"] = [round(x, 2) for x in os.getloadavg()]
                rows.append(row)
                log.info("scenario %d: %s in %.0f s wall (%d actions; %s)", seed,
                         "complete" if row["complete"] else "INCOMPLETE", row["wall_s"],
                         row["actions"], row["stop_reason"])
                (out_dir / "loop.json").write_text(json.dumps(summary(), indent=2))
                _plot(out_dir / "loop.png", rows)
    finally:
        daemon.stop()
    return summary()
