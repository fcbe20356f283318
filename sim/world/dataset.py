"""The paper-shaped data set: 100 socks x 8 configurations, a pairing set, piles, a contact sheet.

Files (see ``docs/world.md``)::

    OUT/index.json                 every image with its labels
    OUT/manifest.json              generator version and parameters (written last: complete)
    OUT/specs.json                 every sock's specification
    OUT/contact_sheet.png
    OUT/paper/sockNNN_<mode>_<out|in>.jpg   + .json ground truth + _mask.png _labels.png _side.png
    OUT/pairing/sockNNN.jpg        each sock rightside-out and flat (sideways), for pairing
    OUT/piles/pileNN.jpg           several pairs per image on the three backgrounds
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from sim.world.difficulty import DEFAULT_DIFFICULTY, WorldDifficulty
from sim.world.geometry import MODES
from sim.world.render import frame_outline_mm, render_sock, sock_layout
from sim.world.scene import Scene, column_positions, compose_scene, rotation_that_fits
from sim.world.shading import CLASSIC_LOOKS, WorldLooks
from sim.world.specs import SockSpec, sample_sock_specs
from schemas.vocab import FLAT_MODES

#: bump whenever a change to the generator changes its images
GENERATOR_VERSION = "sockd-world-1.7"
SETS = ("paper", "pairing", "piles")
_SET_CODES = {name: k for k, name in enumerate(SETS)}
_THUMB_WH = (160, 120)
_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 1]


def write_scene(scene: Scene, out_dir: Path, stem: str) -> dict:
    """Write a scene's JPEG, ground-truth JSON and mask / labels / side PNGs; return its truth."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    gt = dict(scene.ground_truth)
    gt.update(generator_version=GENERATOR_VERSION, image=f"{stem}.jpg", mask=f"{stem}_mask.png",
              labels=f"{stem}_labels.png", side=f"{stem}_side.png")
    (out_dir / gt["image"]).write_bytes(scene.jpeg)
    for key, array in (("mask", scene.instances), ("labels", scene.labels), ("side", scene.side)):
        if not cv2.imwrite(str(out_dir / gt[key]), array, _PNG):
            raise OSError(f"could not write {out_dir / gt[key]}")
    (out_dir / f"{stem}.json").write_text(json.dumps(gt, indent=1))
    return gt


def _render_fitting(spec: SockSpec, *, mode: str, inside_out: bool, px_per_mm: float,
                    size_wh: tuple[int, int], rng: np.random.Generator,
                    difficulty: WorldDifficulty, rotation_range: tuple[float, float],
                    looks: WorldLooks = CLASSIC_LOOKS):
    """Render a sock at a rotation where it fits the image (deformation can grow it a little)."""
    layout = sock_layout(spec, mode, difficulty=difficulty)
    outline = frame_outline_mm(layout, grid_mm=1.0)
    base_margin = 10.0 * px_per_mm
    # deformed tries with growing margins (deformation can grow a sock a little), then a rigid
    # one, whose extent is the outline's, at the base margin
    tries = [*((True, base_margin * 1.5 ** k) for k in range(5)), (False, base_margin)]
    for deform, margin in tries:
        try:
            theta = rotation_that_fits(outline, px_per_mm=px_per_mm, size_wh=size_wh, rng=rng,
                                       rotation_range_rad=rotation_range, margin_px=margin)
        except ValueError:
            if not deform:
                raise
            continue  # no room for a deformed sock with this margin
        reflect = bool(rng.random() < difficulty.reflect_share)
        sock = render_sock(spec, mode=mode, inside_out=inside_out, px_per_mm=px_per_mm,
                           rotation_rad=theta, reflect=reflect,
                           deform="random" if deform else None, rng=rng, difficulty=difficulty,
                           looks=looks)
        ph, pw = sock.alpha.shape
        if pw + 8 <= size_wh[0] and ph + 8 <= size_wh[1]:
            return sock
    # last, the rotations above are fitted to the unmirrored outline, and a mirrored (left / right)
    # sock's extent at that rotation differs: fit the rotation to the mirror image it will be
    reflect = bool(rng.random() < difficulty.reflect_share)
    theta = rotation_that_fits(outline * np.array([1.0, -1.0]) if reflect else outline,
                               px_per_mm=px_per_mm, size_wh=size_wh, rng=rng,
                               rotation_range_rad=rotation_range, margin_px=base_margin)
    sock = render_sock(spec, mode=mode, inside_out=inside_out, px_per_mm=px_per_mm, rotation_rad=theta,
                       reflect=reflect, deform=None, rng=rng, difficulty=difficulty, looks=looks)
    ph, pw = sock.alpha.shape
    if pw + 8 <= size_wh[0] and ph + 8 <= size_wh[1]:
        return sock
    raise ValueError(f"sock {spec.sock_id} in mode {mode} does not fit a {size_wh} image")


def _make_image(task: dict) -> tuple[dict, np.ndarray]:
    """Worker: render, compose and write one image; return its index entry and a thumbnail."""
    difficulty = WorldDifficulty.from_json(task["difficulty"])
    looks = WorldLooks.from_json(task["looks"]) if "looks" in task else CLASSIC_LOOKS
    specs = [SockSpec.from_json(s) for s in task["specs"]]
    rng = np.random.default_rng(task["seed"])
    size_wh = tuple(task["size_wh"])
    ppm = task["px_per_mm"]
    column = len(specs) > 1 and looks.pile_layout == "column"
    rot_range = difficulty.rotation_range_rad if len(specs) == 1 else (-0.35, 0.35)
    for attempt in range(5):
        if column:       # lying across the column, toe left or right
            ranges = [(-0.12, 0.12) if rng.random() < 0.5 else (np.pi - 0.12, np.pi + 0.12) for _ in specs]
        else:
            ranges = [rot_range] * len(specs)
        socks = [_render_fitting(spec, mode=mode, inside_out=io, px_per_mm=ppm, size_wh=size_wh,
                                 rng=rng, difficulty=difficulty, rotation_range=rr, looks=looks)
                 for spec, mode, io, rr in zip(specs, task["modes"], task["inside_out"], ranges)]
        try:
            positions = column_positions(socks, size_wh=size_wh, rng=rng,
                                         overlap_mm=looks.overlap_mm,
                                         end_to_end_share=looks.end_to_end_share) if column else None
            scene = compose_scene(socks, rng=rng, background=task["background"], size_wh=size_wh,
                                  positions=positions, difficulty=difficulty, looks=looks)
            break
        except ValueError:
            if attempt == 4:
                raise
    out_dir = Path(task["out_dir"]) / task["set"]
    gt = write_scene(scene, out_dir, task["stem"])
    entry = {"image": f"{task['set']}/{gt['image']}", "truth": f"{task['set']}/{task['stem']}.json",
             "set": task["set"], "background": task["background"], "n_socks": len(specs),
             "socks": [{k: s[k] for k in ("sock_id", "pair_id", "design_id", "pairing_key", "mode", "inside_out")}
                       for s in gt["socks"]]}
    thumb = cv2.resize(scene.rgb, _THUMB_WH, interpolation=cv2.INTER_AREA)
    return entry, thumb


def _tasks(specs: list[SockSpec], *, out_dir: Path, seed: int, px_per_mm: float,
           size_wh: tuple[int, int], difficulty: WorldDifficulty, pairing_set: bool,
           n_piles: int, piles_px_per_mm: float, pile_socks: int,
           paper_modes: tuple[str, ...] = MODES, looks: WorldLooks = CLASSIC_LOOKS) -> list[dict]:
    dj = difficulty.to_json()
    spec_json = [s.to_json() for s in specs]
    base = dict(out_dir=str(out_dir), size_wh=list(size_wh), difficulty=dj)
    if looks != CLASSIC_LOOKS:
        base["looks"] = looks.to_json()
    tasks = []
    idx = -1
    for spec in specs:
        for mode in MODES:
            for io in (False, True):
                idx += 1     # an image's seed is its place in the full set, also when modes are left out
                if mode not in paper_modes:
                    continue
                tasks.append(dict(base, set="paper", seed=[seed, 0, idx], px_per_mm=px_per_mm,
                                  stem=f"sock{spec.sock_id:03d}_{mode}_{'in' if io else 'out'}",
                                  specs=[spec_json[spec.sock_id]], modes=[mode], inside_out=[io],
                                  background=_single_background(looks, idx)))
    if pairing_set:
        for spec in specs:
            tasks.append(dict(base, set="pairing", seed=[seed, 1, spec.sock_id], px_per_mm=px_per_mm,
                              stem=f"sock{spec.sock_id:03d}", specs=[spec_json[spec.sock_id]],
                              modes=["sideways"], inside_out=[False],
                              background=_single_background(looks, spec.sock_id + 1)))
    pairs = sorted({s.pair_id for s in specs if s.pair_id is not None})
    pile_rng = np.random.default_rng([seed, 2])
    n_pairs = min(len(pairs), pile_socks // 2)
    for k in range(n_piles if n_pairs else 0):
        chosen = pile_rng.choice(pairs, size=n_pairs, replace=False)
        ids = [s.sock_id for s in specs if s.pair_id in set(int(c) for c in chosen)]
        ids = [int(i) for i in pile_rng.permutation(ids)]
        if looks.pile_layout == "column":
            ids = _mates_together(ids, specs)
        tasks.append(dict(base, set="piles", seed=[seed, 2, k], px_per_mm=piles_px_per_mm,
                          stem=f"pile{k:02d}", specs=[spec_json[i] for i in ids],
                          modes=[str(pile_rng.choice(FLAT_MODES)) for _ in ids],
                          inside_out=[False] * len(ids),
                          background=looks.backgrounds[k % len(looks.backgrounds)]))
    return tasks


def _single_background(looks: WorldLooks, k: int) -> str:
    """The ground of the k-th single-sock image: the paper's green cloth in the classic world,
    one of the looks' grounds drawn from ``k`` otherwise (not in turn: the paper set's images come in
    a fixed order of modes, and the ground must not tell the mode)."""
    if looks == CLASSIC_LOOKS:
        return "green_cloth"
    return looks.backgrounds[int(np.random.default_rng([k, 7]).integers(len(looks.backgrounds)))]


def _mates_together(ids: list[int], specs: list[SockSpec]) -> list[int]:
    """The socks in the order of their pairs' first appearance, mates next to each other (as
    people lay out a pile they have paired)."""
    order: list[int] = []
    for i in ids:
        if i in order:
            continue
        order.append(i)
        order += [j for j in ids if j != i and j not in order and specs[j].pair_id is not None
                  and specs[j].pair_id == specs[i].pair_id]
    return order


def make_dataset(out_dir: Path | str, *, n_socks: int = 100, seed: int = 0, px_per_mm: float = 3.0,
                 n_strays: int = 0, size_wh: tuple[int, int] = (1280, 960),
                 difficulty: WorldDifficulty = DEFAULT_DIFFICULTY, pairing_set: bool = True,
                 n_piles: int = 10, piles_px_per_mm: float = 1.0, pile_socks: int = 10,
                 workers: int = 2, progress: Callable[[int, int], None] | None = None,
                 paper_modes: tuple[str, ...] = MODES, looks: WorldLooks = CLASSIC_LOOKS) -> dict:
    """Generate the data set into ``out_dir`` (see the module docstring for the files).

    Parameters
    ----------
    out_dir : folder (created; existing files of the same names are overwritten).
    n_socks : int >= 2, socks in the paper set (``n_socks - n_strays`` in pairs).
    seed : int, the whole set is a deterministic function of it.
    px_per_mm : float > 0, scale of the paper and pairing images.
    n_strays : socks without a mate.
    size_wh : image (width, height) px.
    difficulty : the world's knobs.
    pairing_set : also write every sock rightside-out and flat (``pairing/``).
    n_piles, piles_px_per_mm, pile_socks : images with ``pile_socks`` socks (whole pairs) each.
    workers : processes (1 = in this process).
    progress : called as ``progress(done, total)`` after each image.
    paper_modes : the modes of the paper set to write (default all four); the images written are
        the same as in the full set (calibration probes on the flat socks only).
    looks : how the scenes look (``sim.world.shading``: ``CLASSIC_LOOKS``, ``PHOTO_LOOKS``); the
        piles cycle over ``looks.backgrounds`` and are laid out by ``looks.pile_layout``.

    Returns
    -------
    dict, the index (also written to ``index.json``).
    """
    if not isinstance(n_socks, (int, np.integer)) or n_socks < 1:
        raise ValueError(f"n_socks must be an integer >= 1, got {n_socks!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not np.isfinite(px_per_mm) or px_per_mm <= 0:
        raise ValueError(f"px_per_mm must be a positive number, got {px_per_mm}")
    if not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    unknown_modes = set(paper_modes) - set(MODES)
    if not paper_modes or unknown_modes:
        raise ValueError(f"paper_modes must be a non-empty subset of {MODES}, got {paper_modes!r}")
    if n_piles < 0 or pile_socks < 2:
        raise ValueError(f"n_piles must be >= 0 and pile_socks >= 2, got {n_piles} and {pile_socks}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest_path = out_dir / "manifest.json"
    if manifest_path.exists():
        manifest_path.unlink()       # an interrupted run must not look complete
    specs = sample_sock_specs(int(n_socks), rng=np.random.default_rng([seed, 99]), n_strays=n_strays,
                              difficulty=difficulty)
    (out_dir / "specs.json").write_text(json.dumps([s.to_json() for s in specs], indent=1))
    tasks = _tasks(specs, out_dir=out_dir, seed=int(seed), px_per_mm=float(px_per_mm),
                   size_wh=tuple(size_wh), difficulty=difficulty, pairing_set=pairing_set,
                   n_piles=int(n_piles), piles_px_per_mm=float(piles_px_per_mm),
                   pile_socks=int(pile_socks), paper_modes=tuple(paper_modes), looks=looks)
    results: list[tuple[dict, np.ndarray]] = []
    if workers == 1:
        for k, task in enumerate(tasks):
            results.append(_make_image(task))
            if progress:
                progress(k + 1, len(tasks))
    else:
        env_threads = os.environ.get("OMP_NUM_THREADS")
        os.environ["OMP_NUM_THREADS"] = "1"
        try:
            with ProcessPoolExecutor(max_workers=int(workers)) as pool:
                for k, result in enumerate(pool.map(_make_image, tasks, chunksize=4)):
                    results.append(result)
                    if progress:
                        progress(k + 1, len(tasks))
        finally:
            if env_threads is None:
                os.environ.pop("OMP_NUM_THREADS", None)
            else:
                os.environ["OMP_NUM_THREADS"] = env_threads
    entries = [r[0] for r in results]
    params = dataset_params(n_socks=n_socks, seed=seed, px_per_mm=px_per_mm, n_strays=n_strays,
                            size_wh=size_wh, difficulty=difficulty, pairing_set=pairing_set,
                            n_piles=n_piles, piles_px_per_mm=piles_px_per_mm, pile_socks=pile_socks,
                            looks=looks)
    if tuple(paper_modes) != MODES:
        params["paper_modes"] = list(paper_modes)
    index = {"generator_version": GENERATOR_VERSION, "params": params,
             "counts": {name: sum(e["set"] == name for e in entries) for name in SETS},
             "images": entries}
    (out_dir / "index.json").write_text(json.dumps(index, indent=1))
    sheet = contact_sheet(results)
    cv2.imwrite(str(out_dir / "contact_sheet.png"), sheet[:, :, ::-1])
    manifest_path.write_text(json.dumps({"generator_version": GENERATOR_VERSION, "params": params,
                                         "n_images": len(entries)}, indent=1))
    return index


def dataset_params(*, n_socks, seed, px_per_mm, n_strays, size_wh, difficulty, pairing_set,
                   n_piles, piles_px_per_mm, pile_socks, looks: WorldLooks = CLASSIC_LOOKS) -> dict:
    """The parameters that define a data set (compared by ``daemon.training.datasets.paper_dataset``);
    ``looks`` is recorded where it is not the classic world's."""
    params = {"n_socks": int(n_socks), "seed": int(seed), "px_per_mm": float(px_per_mm),
            "n_strays": int(n_strays), "size_wh": [int(v) for v in size_wh],
            "difficulty": difficulty.to_json(), "pairing_set": bool(pairing_set),
            "n_piles": int(n_piles), "piles_px_per_mm": float(piles_px_per_mm),
            "pile_socks": int(pile_socks)}
    if looks != CLASSIC_LOOKS:
        params["looks"] = looks.to_json()
    return params


def contact_sheet(results: list[tuple[dict, np.ndarray]], *, max_socks: int = 6) -> np.ndarray:
    """A grid of thumbnails: the first socks' 8 configurations (one row each), then piles and
    pairing images. (H, W, 3) uint8."""
    tw, th = _THUMB_WH
    rows = []
    paper = [(e, t) for e, t in results if e["set"] == "paper"]
    by_sock: dict[int, list] = {}
    for e, t in paper:
        by_sock.setdefault(e["socks"][0]["sock_id"], []).append((e, t))
    for sock_id in sorted(by_sock)[:max_socks]:
        rows.append([_labelled(t, f"{e['socks'][0]['mode']} {'in' if e['socks'][0]['inside_out'] else 'out'}")
                     for e, t in by_sock[sock_id]])
    others = [(e, t) for e, t in results if e["set"] == "piles"][:4] + \
             [(e, t) for e, t in results if e["set"] == "pairing"][:4]
    if others:
        rows.append([_labelled(t, e["set"]) for e, t in others])
    if not rows:
        return np.zeros((th, tw, 3), np.uint8)
    n_cols = max(len(r) for r in rows)
    blank = np.zeros((th, tw, 3), np.uint8)
    return np.vstack([np.hstack(r + [blank] * (n_cols - len(r))) for r in rows])


def _labelled(thumb: np.ndarray, text: str) -> np.ndarray:
    out = thumb.copy()
    cv2.putText(out, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def dataset_index(root: Path | str) -> dict:
    """The ``index.json`` of a data set folder."""
    path = Path(root) / "index.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: is {root} a data set made by `sockd dataset`?")
    return json.loads(path.read_text())


def read_ground_truth(truth_path: Path | str, *, load_maps: bool = True) -> dict:
    """One image's ground truth; with ``load_maps`` also ``instances`` / ``labels`` / ``side``
    (H, W) uint8 arrays and ``mask`` (H, W) bool (any sock)."""
    truth_path = Path(truth_path)
    gt = json.loads(truth_path.read_text())
    if load_maps:
        for key, name in (("instances", "mask"), ("labels", "labels"), ("side", "side")):
            array = cv2.imread(str(truth_path.parent / gt[name]), cv2.IMREAD_UNCHANGED)
            if array is None:
                raise FileNotFoundError(f"missing {truth_path.parent / gt[name]}")
            gt[key] = array
        gt["mask"] = gt["instances"] > 0
    gt["path"] = str(truth_path.parent / gt["image"])
    return gt


def load_dataset(root: Path | str, *, subset: str | None = "paper",
                 load_maps: bool = True) -> Iterator[tuple[np.ndarray, dict]]:
    """Iterate ``(rgb, ground_truth)`` over a data set folder, in index order.

    Parameters
    ----------
    root : the folder ``make_dataset`` wrote.
    subset : "paper" (default), "pairing", "piles", or None for all images.
    load_maps : also load the mask / label / side maps into the ground truth (see
        :func:`read_ground_truth`).

    Yields
    ------
    rgb : (H, W, 3) uint8; ground_truth : dict (``docs/world.md``).
    """
    if subset is not None and subset not in SETS:
        raise ValueError(f"unknown subset {subset!r}; use one of {SETS} or None")
    root = Path(root)
    for entry in dataset_index(root)["images"]:
        if subset is not None and entry["set"] != subset:
            continue
        gt = read_ground_truth(root / entry["truth"], load_maps=load_maps)
        bgr = cv2.imread(gt["path"], cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"missing image {gt['path']}")
        yield bgr[:, :, ::-1].copy(), gt
