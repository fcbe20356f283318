"""``sockd sim``: the pybullet PR2 stand-in running its task executive against a sockd daemon."""

from __future__ import annotations

import json
import logging
import signal
import sys
from pathlib import Path

HELP = "run the pybullet simulator and its task executive against a running daemon (Zenoh)"

log = logging.getLogger("sockd.sim")

#: exit status when no daemon showed up within --daemon-timeout (as ``sockd request``)
EXIT_NO_DAEMON = 3
#: say that no daemon is there after this long, then keep waiting
NO_DAEMON_WARN_S = 3.0


def configure_parser(parser) -> None:
    parser.add_argument("--scenario", metavar="FILE.toml", help="scenario file (default: embedded: "
                        "six pairs and a stray, some inside-out, some bunched)")
    parser.add_argument("--seed", type=int, help="override scenario.seed")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="Zenoh endpoint of the daemon or router (default tcp/127.0.0.1:7447)")
    parser.add_argument("--listen", action="append", metavar="ENDPOINT", default=[],
                        help="Zenoh endpoint to listen on as well (peer mode)")
    parser.add_argument("--mode", choices=("peer", "client"), default="peer",
                        help="peer (default) or client of a router given with --connect")
    parser.add_argument("--camera", default="top", help="camera name in the daemon's keys")
    parser.add_argument("--rate", type=float, help="override camera.rate_hz")
    parser.add_argument("--max-actions", type=int, help="override executive.max_actions")
    parser.add_argument("--perception-timeout", type=float, help="override executive.perception_timeout_s")
    parser.add_argument("--daemon-timeout", type=float, default=120.0, metavar="S",
                        help="give up (exit 3) when no daemon has shown up after S seconds "
                             "(default: %(default)s)")
    parser.add_argument("--no-cell-view", action="store_true",
                        help="do not log the 3-D work cell into the daemon's live Rerun view")
    parser.add_argument("--summary-json", type=Path, metavar="FILE", help="write the report here")
    parser.add_argument("--save-frames", type=Path, metavar="DIR",
                        help="save every rendered frame as JPEG (debugging)")


def run_scenario(scenario, session, *, camera: str = "top", save_frames: Path | None = None, cell_view=None):
    """Build the scenario's table and scene and run the executive; returns the LoopReport.
    ``cell_view``: a :class:`sim.cell.view.CellView` to log the work cell into."""
    from sim.cell.bullet import BulletScene
    from sim.executive.link import DaemonLink
    from sim.executive.loop import Executive
    from sim.cell.looks import world_looks
    from sim.scenario import build_table

    cam = scenario.camera_spec()
    table = build_table(scenario, looks=world_looks(px_per_mm=cam.px_per_mm))
    with BulletScene(camera=cam, seed=scenario.seed) as scene:
        if save_frames is not None:
            _save_every_render(scene, save_frames)
        if cell_view is not None:
            from sim.cell.view import attach

            attach(cell_view, scene, table)
        exe = Executive(DaemonLink(session), scene=scene, table=table, camera=camera, rate_hz=scenario.rate_hz,
                        max_actions=scenario.max_actions,
                        max_attempts_per_sock=scenario.max_attempts_per_sock,
                        perception_timeout_s=scenario.perception_timeout_s,
                        request_timeout_s=scenario.request_timeout_s)
        return exe.run()


def _save_every_render(scene, folder: Path) -> None:
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    render = scene.render
    count = [0]

    def saving_render():
        rgb = render()
        cv2.imwrite(str(folder / f"frame_{count[0]:03d}.jpg"), rgb[..., ::-1],
                    [cv2.IMWRITE_JPEG_QUALITY, 85])
        count[0] += 1
        return rgb

    scene.render = saving_render


def wait_for_daemon(session, *, endpoints: list[str], timeout_s: float) -> bool:
    """Wait for a sockd daemon's liveliness token; say so on stderr after
    :data:`NO_DAEMON_WARN_S` while none is there. False when none came within ``timeout_s``."""
    import time

    from schemas import net

    key = net.liveliness_key("*")
    t0 = time.monotonic()
    warned = False
    while True:
        if list(session.liveliness().get(key, timeout=0.5)):
            if warned:
                print("sockd sim: a daemon is up; starting", file=sys.stderr, flush=True)
            return True
        waited = time.monotonic() - t0
        if waited >= timeout_s:
            return False
        if not warned and waited >= NO_DAEMON_WARN_S:
            warned = True
            print(f"sockd sim: no sockd daemon on {', '.join(endpoints)} yet (no {key} token); "
                  f"waiting up to {timeout_s:g} s (start one with `sockd daemon`; Ctrl-C stops)",
                  file=sys.stderr, flush=True)
        time.sleep(0.2)


def open_cell_view(session, *, camera: str):
    """A :class:`sim.cell.view.CellView` into the daemon's live recording, or None when the
    daemon has no live Rerun view (its status names none)."""
    from schemas import net
    from sim.cell.view import CellView

    for reply in session.get(net.REQUEST_STATUS_KEY, payload=b"{}", timeout=5.0):
        if reply.ok is None:
            continue
        try:
            viz = json.loads(reply.ok.payload.to_bytes()).get("viz") or {}
        except ValueError:
            return None
        if viz.get("grpc_url") and viz.get("recording_id"):
            log.info("logging the 3-D work cell into %s (recording %s)", viz["grpc_url"], viz["recording_id"])
            return CellView(grpc_url=viz["grpc_url"], recording_id=viz["recording_id"], camera=camera)
    return None


def summary_lines(report: dict) -> list[str]:
    a, s = report["attempts"], report["successes"]
    return [
        f"scenario {'COMPLETE' if report['complete'] else 'INCOMPLETE'} ({report['stop_reason']})",
        f"  actions {report['actions']}: flatten {s['flatten']}/{a['flatten']}, flip {s['flip']}/"
        f"{a['flip']}, pair {s['pair']}/{a['pair']} succeeded; refused plans {report['refused_plans']}",
        f"  wrong flips {report['wrong_flips']}, wrong flattens {report['wrong_flattens']}, "
        f"wrong pairs {report['wrong_pairs']}; attempts per sock {report['attempts_per_sock']:.2f}",
        f"  simulated {report['sim_s']:.1f} s, wall {report['wall_s']:.1f} s, "
        f"{report['looks']} looks, {report['frames_published']} frames published",
        *(f"  problem: {p}" for p in report["problems"]),
    ]


def run(args) -> int:
    import zenoh

    from schemas import net
    from sim.scenario import load_scenario

    try:
        scenario = load_scenario(args.scenario, seed=args.seed, rate_hz=args.rate,
                                 max_actions=args.max_actions,
                                 perception_timeout_s=args.perception_timeout)
    except (OSError, ValueError) as exc:
        print(f"sockd sim: bad scenario: {exc}", file=sys.stderr)
        return 2
    if not args.daemon_timeout > 0:
        print(f"sockd sim: --daemon-timeout must be > 0 s, got {args.daemon_timeout}", file=sys.stderr)
        return 2
    connect = args.connect or list(net.DEFAULT_LISTEN)
    conf = net.zenoh_config(mode=args.mode, listen=args.listen if args.mode == "peer" else (),
                            connect=connect)

    def on_term(signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    session = zenoh.open(conf)
    try:
        if not wait_for_daemon(session, endpoints=connect, timeout_s=args.daemon_timeout):
            print(f"sockd sim: no sockd daemon showed up on {', '.join(connect)} within "
                  f"{args.daemon_timeout:g} s; giving up", file=sys.stderr)
            return EXIT_NO_DAEMON
        cell_view = None if args.no_cell_view else open_cell_view(session, camera=args.camera)
        try:
            report = run_scenario(scenario, session, camera=args.camera, save_frames=args.save_frames,
                                  cell_view=cell_view)
        finally:
            if cell_view is not None:
                cell_view.close()
    except KeyboardInterrupt:
        print("sockd sim: interrupted", file=sys.stderr)
        return 130
    finally:
        session.close()
    data = {"scenario": scenario.name, "seed": scenario.seed, **report.to_json()}
    if args.summary_json:
        args.summary_json.parent.mkdir(parents=True, exist_ok=True)
        args.summary_json.write_text(json.dumps(data, indent=2))
    for line in summary_lines(data):
        print(line)
    return 0 if report.complete else 1
