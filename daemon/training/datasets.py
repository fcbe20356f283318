"""Synthetic data sets for training and benchmarks: built once per generator version and reused."""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

log = logging.getLogger("sockd.training")


def paper_dataset(*, n_socks: int = 100, seed: int = 0, root: Path = Path("data"),
                  **options) -> Path:
    """The folder of the synthetic data set for these parameters, generated on first use.

    The set lives in ``root / f"socks{n_socks}_seed{seed}"``; it is reused when its
    ``manifest.json`` names the current generator version and the same parameters, and made again
    otherwise. ``options`` go to ``sim.world.make_dataset`` (e.g. ``px_per_mm``, ``difficulty``,
    ``n_strays``) and are part of the comparison.
    """
    from sim.world.dataset import GENERATOR_VERSION, dataset_params, make_dataset
    from sim.world.difficulty import DEFAULT_DIFFICULTY
    from sim.world.shading import CLASSIC_LOOKS

    defaults = dict(px_per_mm=3.0, n_strays=0, size_wh=(1280, 960), difficulty=DEFAULT_DIFFICULTY,
                    pairing_set=True, n_piles=10, piles_px_per_mm=1.0, pile_socks=10, looks=CLASSIC_LOOKS)
    unknown = set(options) - set(defaults) - {"workers"}
    if unknown:
        raise ValueError(f"unknown make_dataset options {sorted(unknown)}; known: {sorted(defaults)}")
    settings = {**defaults, **{k: v for k, v in options.items() if k != "workers"}}
    wanted = dataset_params(n_socks=n_socks, seed=seed, **settings)
    digest = settings["difficulty"].digest()
    suffix = "" if settings["difficulty"] == DEFAULT_DIFFICULTY else f"_d{digest[:10]}"
    if settings["looks"] != CLASSIC_LOOKS:
        suffix += f"_looks-{settings['looks'].name}"
    out = Path(root) / f"socks{n_socks}_seed{seed}{suffix}"
    manifest = out / "manifest.json"
    if manifest.exists():
        found = json.loads(manifest.read_text())
        found_version = found.get("generator_version")
        if found_version == GENERATOR_VERSION and found.get("params") == wanted:
            return out
        newer, ours = _world_version(found_version), _world_version(GENERATOR_VERSION)
        if newer and ours and newer > ours:
            # an older checkout sharing the data folder must not rewrite a newer world's images
            raise RuntimeError(f"data set {out} was made by the newer generator {found_version}; "
                               f"this code is {GENERATOR_VERSION}: refusing to overwrite it "
                               "(update the code, or give this run its own data root)")
        log.info("data set %s is stale (generator %s, wanted %s); regenerating", out,
                 found_version, GENERATOR_VERSION)
    log.info("generating data set %s (%d socks, seed %d) ...", out, n_socks, seed)
    # generate beside it and swap in whole, so that a reader never sees old and new images mixed
    # (one still reading the old folder then fails loudly on a missing file)
    staging = out.with_name(f".{out.name}.new-{os.getpid()}")
    shutil.rmtree(staging, ignore_errors=True)
    make_dataset(staging, n_socks=n_socks, seed=seed, workers=options.get("workers", 2), **settings)
    retired = out.with_name(f".{out.name}.old-{os.getpid()}")
    if out.exists():
        os.rename(out, retired)
    os.rename(staging, out)
    shutil.rmtree(retired, ignore_errors=True)
    return out


def _world_version(version: str | None) -> tuple[int, ...]:
    """``"sockd-world-1.6"`` -> ``(1, 6)``; ``()`` where the version has no numbers to compare."""
    numbers = str(version or "").rpartition("-")[2].split(".")
    return tuple(int(n) for n in numbers) if all(n.isdigit() for n in numbers) else ()
