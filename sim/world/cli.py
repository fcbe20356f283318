"""``sockd dataset``: generate the paper-shaped synthetic data set (800 images + pairing + piles)."""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

HELP = "generate the synthetic sock data set (100 socks x 8 configurations, pairing set, piles)"

log = logging.getLogger("sockd.dataset")


def _int_at_least(minimum: int):
    """An argparse type: a whole number >= ``minimum``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"needs a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"needs a number >= {minimum}, got {value}")
        return value
    return parse


_positive_int = _int_at_least(1)
_non_negative_int = _int_at_least(0)


def _scale(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"needs a number of pixels per mm, got {text!r}") from None
    if not 0.2 <= value <= 10.0:
        raise argparse.ArgumentTypeError(f"needs a scale between 0.2 and 10 px/mm, got {value}")
    return value


def configure_parser(parser) -> None:
    parser.add_argument("--socks", type=_positive_int, default=100,
                        help="number of socks (in pairs, plus --strays); default 100 -> 800 images")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--seed", type=_non_negative_int, default=0, help="random seed (default 0)")
    parser.add_argument("--px-per-mm", type=_scale, default=3.0,
                        help="image scale of the paper and pairing sets (default 3.0)")
    parser.add_argument("--strays", type=_non_negative_int, default=0,
                        help="socks without a mate (default 0)")
    parser.add_argument("--piles", type=_non_negative_int, default=10,
                        help="images with several pairs each (default 10)")
    parser.add_argument("--workers", type=_positive_int, default=2, help="processes (default 2)")
    parser.add_argument("--looks", default="classic", metavar="PRESET",
                        help="how scenes look (a preset of sim.world.shading): classic (painted shading, scattered piles; the shipped "
                             "models' world) or photo (cloth relief, soft shadows, glare, sheets, "
                             "stone, wood, carpet, column piles); see docs/world.md")


def run(args) -> int:
    import numpy as np  # noqa: F401  (heavy imports inside run, per the CLI contract)
    from tqdm import tqdm

    from sim.world.dataset import make_dataset
    from sim.world.shading import looks_preset

    if (args.socks - args.strays) < 0 or (args.socks - args.strays) % 2:
        log.error("--socks minus --strays must be a non-negative even number (socks come in pairs), "
                  "got %d - %d", args.socks, args.strays)
        return 2
    if args.out.exists() and not args.out.is_dir():
        log.error("--out %s exists and is not a folder", args.out)
        return 2
    try:
        looks = looks_preset(args.looks)
    except ValueError as exc:
        log.error("--looks: %s", exc)
        return 2
    t0 = time.perf_counter()
    bar = tqdm(total=None, unit="img", desc="sockd dataset")

    def progress(done: int, total: int) -> None:
        if bar.total != total:
            bar.total = total
        bar.update(done - bar.n)

    try:
        index = make_dataset(args.out, n_socks=args.socks, seed=args.seed, px_per_mm=args.px_per_mm,
                             n_strays=args.strays, n_piles=args.piles, workers=args.workers,
                             progress=progress, looks=looks)
    except ValueError as exc:
        log.error("%s", exc)
        return 2
    finally:
        bar.close()
    counts = ", ".join(f"{k}: {v}" for k, v in index["counts"].items())
    log.info("wrote %d images (%s) to %s in %.0f s; contact sheet %s", len(index["images"]), counts,
             args.out, time.perf_counter() - t0, args.out / "contact_sheet.png")
    return 0
