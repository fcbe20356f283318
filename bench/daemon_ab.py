"""Paired before / after of the daemon's latency: two ``sockd daemon`` subprocesses, one from
another checkout (e.g. the branch point) and one from this one, fed the same frames alternately
(``bench.daemon_bench.latency_runs``: the order flips every round, so the machine's load hits
both alike). Rows: ten socks and one sock at 1280x960 (synthetic world scenes, CameraInfo sent)
and the real pile photographs (``../shared/real-socks/dev``, the JPEG files as sent, no
CameraInfo).

``python -m bench.daemon_ab BASE_REPO OUT.json [--quick]`` (from this repo's root; BASE_REPO is
a checkout of the code to compare with, e.g. ``git worktree add /tmp/base main``).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import bench.daemon_bench as db

STAGES = ("decode", "scale", "segment", "bunched", "inside_out", "fit", "total")


def _daemon(repo: Path, tag: str, *, camera_info: bool) -> db.DaemonUnderTest:
    return db.DaemonUnderTest(key_tag=tag, camera_info=camera_info, repo=repo)


def run(base_repo: Path, *, quick: bool) -> dict:
    """The paired rows, ``{row: {"base": ..., "this": ...}}`` as ``latency_runs`` gives them."""
    out = {"what": f"paired A/B of sockd daemon subprocesses: base = {base_repo}, this = {db.REPO}",
           "loadavg_start": os.getloadavg()}
    tens, _ = db.scene_set(10, first_seed=100, n_scenes=6)
    ones, _ = db.scene_set(1, first_seed=1, n_scenes=12)
    duts = {"base": _daemon(base_repo, "base", camera_info=True),
            "this": _daemon(db.REPO, "this", camera_info=True)}
    try:
        out["ten_socks_1280x960"] = db.latency_runs(duts, tens, n_frames=6 if quick else 18)
        out["one_sock_1280x960"] = db.latency_runs(duts, ones, n_frames=12 if quick else 40)
    finally:
        for d in duts.values():
            d.close()
    jpegs, _ = db.real_pile_jpegs()
    if jpegs:
        duts = {"base": _daemon(base_repo, "base", camera_info=False),
                "this": _daemon(db.REPO, "this", camera_info=False)}
        try:
            out["real_pile_photos"] = db.latency_runs(duts, None, jpeg_files=jpegs,
                                                      n_frames=len(jpegs) * (1 if quick else 3))
        finally:
            for d in duts.values():
                d.close()
    out["loadavg_end"] = os.getloadavg()
    return out


def main(argv: list[str]) -> int:
    args = [a for a in argv if a != "--quick"]
    if len(args) != 2:
        print(__doc__)
        return 2
    base_repo, out_path = Path(args[0]).resolve(), Path(args[1])
    if not (base_repo / "daemon" / "cli").is_dir():
        raise SystemExit(f"{base_repo} is not a sockd checkout (no daemon/cli)")
    result = run(base_repo, quick="--quick" in argv)
    out_path.write_text(json.dumps(result, indent=1))
    for row, pair in result.items():
        if not isinstance(pair, dict) or "base" not in pair:
            continue
        for name in ("base", "this"):
            r = pair[name]
            stages = {k: round(v) for k, v in r["stages_ms_p50"].items() if k in STAGES}
            e2e = r["end_to_end_ms"]
            print(f"{row:20s} {name:4s} e2e p50 {e2e['p50']:.0f} p99 {e2e['p99']:.0f} ms, "
                  f"stages p50 {stages}, load {r['loadavg_1min']}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
