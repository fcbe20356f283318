"""``sockd train``: train the shipped models from the synthetic data set: the inside-out and bunched
classifiers and the sock model's landmark detectors."""

from __future__ import annotations

from pathlib import Path

HELP = "train the inside-out / bunched classifiers and landmark detectors (daemon/models/*.npz + .json)"

#: what ``--only`` can select; inside_out and bunched are saved together (one SockClassifiers)
PARTS = ("inside_out", "bunched", "landmarks")
#: simulator frames added to the classifiers' training set by default (13 socks each)
DEFAULT_SIM_RENDERS = 32
SIM_RENDER_SEED = 500
#: shares of the pairs for the shipped classifiers: train (the SVMs), tune (the evidence gate's
#: distance and the sock calibration)
SHIPPED_SPLIT = (0.85, 0.15)


def configure_parser(parser) -> None:
    parser.add_argument("--out", type=Path, default=None,
                        help="models folder (default: the shipped daemon/models)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the data set and training")
    parser.add_argument("--socks", type=int, default=100,
                        help="socks in the synthetic training set (default 100: 800 images)")
    parser.add_argument("--data", type=Path, default=None,
                        help="an existing data set folder (default: daemon.training.datasets.paper_dataset)")
    parser.add_argument("--only", nargs="+", choices=PARTS, default=None,
                        help="train only these models (inside_out and bunched always together)")
    parser.add_argument("--sim-renders", type=int, default=DEFAULT_SIM_RENDERS,
                        help="simulator camera frames (pybullet, 13 socks each, segmented by the "
                             "daemon) added to the classifiers' training set; 0: data set only")
    parser.add_argument("--no-real", action="store_true",
                        help="leave out the real outside-face examples (the real photographs' "
                             "tuning half and knit/ close-ups, read from $SOCKD_REAL_SOCKS or "
                             "../shared/real-socks when there)")


def train(*, out: Path | None, seed: int, n_socks: int, data: Path | None = None,
          progress: bool = True, only=None, sim_renders: int = DEFAULT_SIM_RENDERS,
          real: bool = True) -> dict:
    """Train and save the models (``only``: a subset of ``PARTS``, None = all); return the
    training info (accuracies on the training CV)."""
    from daemon.perception.classify.classifiers import MODELS_DIR
    from daemon.training.datasets import paper_dataset

    if n_socks < 4:
        raise ValueError(f"--socks must be at least 4 (two of each label to cross-validate), got {n_socks}")
    if sim_renders < 0:
        raise ValueError(f"--sim-renders must be >= 0, got {sim_renders}")
    parts = set(PARTS if only is None else only)
    unknown = parts - set(PARTS)
    if unknown:
        raise ValueError(f"unknown model(s) {sorted(unknown)}; choose from {PARTS}")
    root = Path(data) if data is not None else paper_dataset(n_socks=n_socks, seed=seed)
    out = MODELS_DIR if out is None else Path(out)
    info = {}
    if parts & {"inside_out", "bunched"}:
        info.update(train_sock_classifiers(root, out=out, seed=seed, n_socks=n_socks,
                                           sim_renders=sim_renders, real=real, progress=progress))
    if "landmarks" in parts:
        info["landmarks"] = train_landmarks(root, out=out, seed=seed, progress=progress)
    return info


def train_sock_classifiers(root: Path, *, out: Path, seed: int, n_socks: int, sim_renders: int,
                           real: bool = True, progress: bool = True) -> dict:
    """Inside-out and bunched classifiers from the data set's socks (ground-truth masks) plus
    ``sim_renders`` simulator frames (segmented masks: the daemon's view in the closed loop),
    split by pair into :data:`SHIPPED_SPLIT` (train, tune), plus with ``real`` the real
    outside-face examples of the photographs' tuning half (training side only)."""
    from tqdm import tqdm

    from daemon.perception.classify.classifiers import GATE_RULES
    from daemon.perception.texture.features import FeatureParams
    from daemon.training.classify import (
        TRAIN_SCALE_ERRORS,
        extract_samples,
        real_outside_samples,
        small_set_check,
        split_by_pair,
        train_classifiers,
    )
    from sim.world.dataset import dataset_index, load_dataset

    index = dataset_index(root)
    n_images = sum(e["set"] == "paper" for e in index["images"])
    params = FeatureParams()
    with tqdm(total=n_images, desc="features", unit="img", disable=not progress) as bar:
        samples = extract_samples(load_dataset(root, subset="paper"), params=params,
                                  scale_errors=TRAIN_SCALE_ERRORS, progress=bar.update)
    n_sim = 0
    if sim_renders:
        from daemon.training.classify_sim import sim_render_items

        with tqdm(total=sim_renders, desc="sim frames", unit="frame", disable=not progress) as bar:
            def frames():
                for item in sim_render_items(n_renders=sim_renders, seed=SIM_RENDER_SEED + seed):
                    yield item
                    bar.update(1)
            sim_samples = extract_samples(frames(), params=params, scale_errors=TRAIN_SCALE_ERRORS)
        n_sim = len(sim_samples)
        samples = samples + sim_samples
    import numpy as np

    train, tune = split_by_pair(samples, rng=np.random.default_rng([seed, 11]), shares=SHIPPED_SPLIT)
    from daemon.training.real_data import real_socks_dir

    real_root = real_socks_dir() if real else None
    real_samples = [] if real_root is None else real_outside_samples(
        real_root, params=params, min_px_per_mm=GATE_RULES["min_source_px_per_mm"],
        min_patches=GATE_RULES["min_patches"], scale_errors=TRAIN_SCALE_ERRORS)
    steps = tqdm(total=2, desc="training", unit="svm", disable=not progress)

    def step(msg: str) -> None:
        steps.set_postfix_str(msg)
        steps.update(0 if steps.n == 0 and msg.startswith("inside") else 1)

    clf, info = train_classifiers(train + real_samples, tune, params=params, seed=seed, progress=step)
    steps.update(steps.total - steps.n)
    steps.close()
    check = small_set_check(seed=seed, params=params)  # the tests repeat this and compare
    for part in info.values():
        part["data"] = {"root": str(root), "generator": index["generator_version"],
                        "n_socks": n_socks, "seed": seed,
                        "sim_renders": {"frames": sim_renders, "seed": SIM_RENDER_SEED + seed,
                                        "socks": n_sim},
                        "scale_errors": list(TRAIN_SCALE_ERRORS),
                        "split": {"by": "pair", "shares_train_tune": list(SHIPPED_SPLIT),
                                  "train_socks": len(train), "tune_socks": len(tune)},
                        "real_outside": {"root": None if real_root is None else str(real_root),
                                         "examples": sorted({r.image for r in real_samples}),
                                         "n": len(real_samples),
                                         "note": "tuning half of the real photographs (split by "
                                                 "scene) and knit/ close-ups, all right side out"}}
        part["small_set_check"] = check
    clf.save(out)
    return info


def train_landmarks(root: Path, *, out: Path, seed: int, progress: bool = True) -> dict:
    """Train the sock model's landmark detectors on every sock of the data set and save them."""
    from daemon.training.sockmodel import samples_from_ground_truth, train_landmark_detectors
    from sim.world.dataset import dataset_index, load_dataset

    samples = (sample for rgb, truth in load_dataset(root, subset="paper")
               for sample in samples_from_ground_truth(rgb, truth))
    detectors = train_landmark_detectors(samples, rng=seed, progress=progress)
    paths = detectors.save(out)
    return {"files": [str(path) for path in paths], "seed": seed,
            "data": {"root": str(root), "generator": dataset_index(root)["generator_version"]}}


def run(args) -> int:
    import json

    info = train(out=args.out, seed=args.seed, n_socks=args.socks, data=args.data, only=args.only,
                 sim_renders=args.sim_renders, real=not args.no_real)
    print(json.dumps(info, indent=2))
    return 0
