"""``sockd bench``: run the benchmarks and write JSON + PNG results under bench/out/.

Each benchmark is a module ``bench.<name>`` with ``main(out_dir: Path, *, quick: bool) -> dict``
that writes ``<out_dir>/<name>.json`` (and its plots) itself and returns the same dict.
"""

from __future__ import annotations

import importlib
import json
import logging
import time
from pathlib import Path

HELP = "run the benchmarks (results as JSON and PNG under bench/out/)"

#: in run order: later ones may reuse the data sets earlier ones made
BENCHMARKS = ("world", "lbp_speed", "classify", "landmarks", "segmentation", "pairing", "daemon_bench", "loop",
              "record_replay", "real")

log = logging.getLogger("sockd.bench")


def configure_parser(parser) -> None:
    parser.add_argument("--out", type=Path, default=Path("bench/out"), help="output folder")
    parser.add_argument("--only", nargs="+", choices=BENCHMARKS, metavar="NAME",
                        help=f"run only these ({', '.join(BENCHMARKS)})")
    parser.add_argument("--quick", action="store_true",
                        help="smaller sizes, for a smoke run (numbers not comparable)")


def run(args) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    names = args.only or BENCHMARKS
    failed = []
    summary = {}
    for name in names:
        module = importlib.import_module(f"bench.{name}")
        log.info("benchmark %s ...", name)
        t0 = time.perf_counter()
        try:
            module.main(args.out, quick=args.quick)
        except Exception:
            log.exception("benchmark %s failed", name)
            failed.append(name)
            continue
        summary[name] = {"wall_s": round(time.perf_counter() - t0, 1)}
        log.info("benchmark %s done in %.1f s", name, summary[name]["wall_s"])
    # merge with earlier runs, so `--only` refreshes its own entries and keeps the others
    summary_path = args.out / "summary.json"
    previous = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    ran = {**previous.get("ran", {}), **summary}
    still_failed = sorted((set(previous.get("failed", [])) - set(summary)) | set(failed))
    summary_path.write_text(json.dumps({"ran": ran, "failed": still_failed}, indent=2))
    return 1 if failed else 0
