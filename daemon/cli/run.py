"""``sockd run`` (what ``make run`` calls): the daemon and the simulator as two processes over Zenoh.

Starts ``sockd daemon`` (Rerun serving the live view; its URL is printed) and ``sockd sim`` on
loopback, waits for the scenario to finish, prints the summary, and stops both by their process
ids (SIGINT, then SIGTERM, then SIGKILL), also on Ctrl-C. With ``--router`` a Zenoh router process
sits between them and both run in client mode, as a fleet on several machines would.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

HELP = "run the whole loop: daemon + simulator over Zenoh on loopback, live Rerun view, summary"

READY_MARK = "ready ("


def configure_parser(parser) -> None:
    parser.add_argument("--scenario", metavar="FILE.toml", help="scenario for the simulator")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument("--max-actions", type=int, help="override executive.max_actions")
    parser.add_argument("--rerun", choices=("serve", "save", "off"), default="serve",
                        help="the daemon's Rerun mode (default serve: live web viewer on localhost)")
    parser.add_argument("--web-port", type=int, help="Rerun web viewer port, 0: a free one (default: "
                        "the daemon's, 9090)")
    parser.add_argument("--grpc-port", type=int, help="Rerun gRPC port, 0: a free one (default: the "
                        "daemon's, 9876)")
    parser.add_argument("--port", type=int, default=0,
                        help="Zenoh port on 127.0.0.1 (default 0: a free one)")
    parser.add_argument("--router", action="store_true",
                        help="put a Zenoh router between daemon and simulator (both in client mode)")
    parser.add_argument("--run-dir", type=Path, help="folder for the summary, inventory and logs "
                        "(default runs/run-<time>)")
    parser.add_argument("--ready-timeout", type=float, default=120.0,
                        help="seconds to wait for the daemon to come up")
    parser.add_argument("--timeout", type=float, default=1800.0,
                        help="seconds after which the scenario is stopped")
    parser.add_argument("--record", action="store_true",
                        help="also record the camera streams into <run-dir>/camera.mcap (a ROS 2 "
                             "bag: `sockd replay` puts any closed-loop failure back into a daemon)")
    parser.add_argument("--linger", type=float, default=0.0, metavar="SECONDS",
                        help="keep the daemon (and its live view) up this long after the scenario; "
                             "-1: until Ctrl-C")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def router_main(endpoint: str) -> int:
    """A Zenoh router on ``endpoint`` until SIGINT/SIGTERM (a Python session in router mode)."""
    import zenoh

    from schemas import net

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with zenoh.open(net.zenoh_config(mode="router", listen=[endpoint])):
        print(f"sockd: zenoh router {READY_MARK}{endpoint})", flush=True)
        stop.wait()
    return 0


class Child:
    """A child process in its own session, its output relayed line by line with a prefix."""

    def __init__(self, name: str, argv: list[str], *, log_path: Path):
        self.name = name
        self.ready = threading.Event()
        self.lines: list[str] = []
        self._log = open(log_path, "w")
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1, start_new_session=True,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self._relay = threading.Thread(target=self._pump, daemon=True)
        self._relay.start()
        print(f"sockd run: {name} started, pid {self.proc.pid}", flush=True)

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self._log.write(line)
            self._log.flush()
            line = line.rstrip("\n")
            self.lines.append(line)
            if READY_MARK in line:
                self.ready.set()
            if ("Rerun live view" in line or READY_MARK in line or " action " in line
                    or "ERROR" in line or "Traceback" in line):
                print(f"[{self.name}] {line}", flush=True)

    def why_not_ready(self, timeout_s: float) -> str:
        """What the child said before it exited (its own error lines), or that it timed out."""
        if self.proc.poll() is not None:
            self._relay.join(timeout=2.0)  # its last lines
        said = [line.strip() for line in self.lines if line.strip()]
        errors = [line for line in said if line.startswith("sockd ") or "ERROR" in line or "Error" in line]
        if self.proc.poll() is None:
            return f"no ready line within {timeout_s:g} s" + (f"; last said: {said[-1]}" if said else "")
        return f"it exited with status {self.proc.returncode}: " + (" / ".join((errors or said)[-3:]) or "no output")

    def stop(self, *, grace_s: float = 5.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL, each after ``grace_s``; returns the exit status."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.proc.poll() is not None:
                break
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                continue
        self._relay.join(timeout=2.0)
        self._log.close()
        return self.proc.poll()


def _sockd(*args: str) -> list[str]:
    return [sys.executable, "-m", "daemon.cli", *args]


def run(args) -> int:
    run_dir = args.run_dir or Path("runs") / time.strftime("run-%Y%m%d-%H%M%S")
    run_dir.mkdir(parents=True, exist_ok=True)
    port = args.port or free_port()
    children: list[Child] = []
    summary_path = run_dir / "summary.json"

    def on_term(signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    try:
        if args.router:
            router_ep = f"tcp/127.0.0.1:{port}"
            router = Child("router", [sys.executable, "-c", "import sys; from daemon.cli.run import "
                                      f"router_main; sys.exit(router_main({router_ep!r}))"],
                           log_path=run_dir / "router.log")
            children.append(router)
            if not router.ready.wait(30.0):
                print("sockd run: the Zenoh router did not come up", file=sys.stderr)
                return 1
            daemon_net = ["--mode", "client", "--connect", router_ep]
            sim_net = ["--mode", "client", "--connect", router_ep]
        else:
            endpoint = f"tcp/127.0.0.1:{port}"
            daemon_net = ["--listen", endpoint]
            sim_net = ["--connect", endpoint]
        daemon_argv = _sockd("daemon", *daemon_net, "--rerun", args.rerun,
                             "--inventory", str(run_dir / "inventory.sqlite"))
        if args.rerun == "save":
            daemon_argv += ["--rrd", str(run_dir / "run.rrd")]
        if args.web_port is not None:
            daemon_argv += ["--web-port", str(args.web_port)]
        if args.grpc_port is not None:
            daemon_argv += ["--grpc-port", str(args.grpc_port)]
        daemon = Child("daemon", daemon_argv, log_path=run_dir / "daemon.log")
        children.append(daemon)
        deadline = time.monotonic() + args.ready_timeout
        while not daemon.ready.wait(0.2):
            if daemon.proc.poll() is not None or time.monotonic() > deadline:
                print(f"sockd run: the daemon did not come up: {daemon.why_not_ready(args.ready_timeout)} "
                      f"(log: {run_dir / 'daemon.log'})", file=sys.stderr)
                return 1
        if args.record:
            zenoh_mode = ["--zenoh-mode", "client"] if args.router else []
            recorder = Child("record", _sockd("record", "--out", str(run_dir / "camera.mcap"),
                                              "--connect", sim_net[-1], *zenoh_mode),
                             log_path=run_dir / "record.log")
            children.append(recorder)
            deadline = time.monotonic() + 30.0
            while not any("recording into" in line for line in recorder.lines):
                if recorder.proc.poll() is not None or time.monotonic() > deadline:
                    print(f"sockd run: the recorder did not start (see {run_dir / 'record.log'})",
                          file=sys.stderr)
                    return 1
                time.sleep(0.1)
        sim_argv = _sockd("sim", *sim_net, "--summary-json", str(summary_path))
        if args.scenario:
            sim_argv += ["--scenario", str(args.scenario)]
        if args.seed is not None:
            sim_argv += ["--seed", str(args.seed)]
        if args.max_actions is not None:
            sim_argv += ["--max-actions", str(args.max_actions)]
        sim = Child("sim", sim_argv, log_path=run_dir / "sim.log")
        children.append(sim)
        try:
            sim.proc.wait(timeout=args.timeout)
        except subprocess.TimeoutExpired:
            print(f"sockd run: the scenario ran past {args.timeout:g} s; stopping", file=sys.stderr)
        if args.linger and summary_path.exists():
            _print_summary(summary_path, router=args.router, run_dir=run_dir)
            print("sockd run: the daemon stays up " + ("until Ctrl-C" if args.linger < 0 else
                  f"for {args.linger:g} s") + " (live view above)", flush=True)
            try:
                daemon.proc.wait(timeout=None if args.linger < 0 else args.linger)
            except subprocess.TimeoutExpired:
                pass  # lingered as long as asked
    except KeyboardInterrupt:
        print("sockd run: interrupted; stopping the daemon and the simulator", file=sys.stderr)
        for child in reversed(children):
            child.stop()
        return 130
    finally:
        statuses = {c.name: c.stop() for c in reversed(children)}
    if not summary_path.exists():
        print(f"sockd run: the simulator wrote no summary (exit statuses {statuses}; logs in {run_dir})",
              file=sys.stderr)
        return 1
    report = _print_summary(summary_path, router=args.router, run_dir=run_dir)
    return 0 if report["complete"] else 1


def _print_summary(summary_path: Path, *, router: bool, run_dir: Path) -> dict:
    from sim.cli import summary_lines

    report = json.loads(summary_path.read_text())
    print(f"sockd run: summary ({'router, client mode' if router else 'peer to peer'}; "
          f"logs and summary.json in {run_dir})")
    for line in summary_lines(report):
        print(line, flush=True)
    return report
