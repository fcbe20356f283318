"""The real photographs (``../shared/real-socks/``), their labels and the tuning / check split.

Where the photographs are
-------------------------
:func:`real_socks_dir`: the folder named by the environment variable ``SOCKD_REAL_SOCKS`` if it is
set, else ``<repo>/../shared/real-socks`` if that exists, else None (tests skip with a message
saying which paths were tried; the photographs are never copied into the repository).

The labels file (``daemon/training/real_labels.json``, format ``sockd.real_labels/1``)
---------------------------------------------------------------------------
Written by looking at every photograph under ``dev/`` and ``extra/`` (the ``knit/`` close-ups are
texture references, not scenes). ``{"format": "sockd.real_labels/1", "photos": {PATH: PHOTO}}``,
PATH relative to the photo folder (``"dev/piles-straight_line-20260101_090737.jpg"``). PHOTO:

- ``split``: ``"tune"`` or ``"check"`` (below);
- ``scene``: the physical scene; photographs of one scene (the same socks laid out once, or the
  same design) are always in one half;
- ``background``: ``grey_sheet``, ``white_sheet``, ``stone_floor``, ``wood``, ``white_surface``
  or ``white_cutout`` (a background removed by software, pure white);
- ``size_wh``: [width, height] of the image as ``cv2.imdecode(..., cv2.IMREAD_COLOR)`` gives it,
  i.e. with the EXIF orientation applied, which is what the daemon decodes from a JPEG
  ``CompressedImage``. Every pixel coordinate below is in this frame (x right, y down, full
  resolution);
- ``n_socks``: how many socks the photograph shows (``len(socks)``);
- ``socks``: one entry per sock:
  ``point_px`` [x, y] a point well inside the sock;
  ``mate_group`` a name shared by the two socks of one pair; photographs of the same design share it
  too (a design folder or ``sockNN`` is one pair: a photograph may show the mate or the same sock
  again), so across photographs a group means "this pair";
  ``toe_px``, ``opening_px``, ``heel_px``: a point at the toe end, at the opening (cuff) end and
  on the heel, or null where unclear, hidden or off the image;
  ``pose``: ``"flat"`` or ``"bunched"`` (crumpled or folded over on itself);
  ``side``: ``"outside"`` (right side out; every sock here) or ``"inside"``;
  ``truncated``: true where the sock runs off the image;
- optional ``note`` (free text) and ``same_image_as`` (PATH of a byte-identical photograph).

The split (fixed for the whole team, by scene)
----------------------------------------------
tune: the white pile scene, colorful sock12 and sock14, socksort confluent / databricks / github,
the sock-graveyard original with its processed copy and ``test_proc_1`` (byte for byte that copy);
check: the mixed pile scene, colorful sock15, socksort google / mongo / streamset, sock-graveyard
``test_proc_2``. Constants and thresholds are
chosen on ``tune`` only; results are reported on both.
"""

from __future__ import annotations

import json
import os
from functools import lru_cache
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
#: where the photographs are when ``$SOCKD_REAL_SOCKS`` is not set
DEFAULT_REAL_SOCKS_DIR = REPO.parent / "shared" / "real-socks"
LABELS_PATH = Path(__file__).resolve().parent / "real_labels.json"
LABELS_FORMAT = "sockd.real_labels/1"
ENV_VAR = "SOCKD_REAL_SOCKS"
SPLITS = ("tune", "check")
#: how bench results name the split
SPLIT_NAME = "sockd real-photo split by scene (daemon/training/real_labels.json 'split')"
BACKGROUNDS = ("grey_sheet", "white_sheet", "stone_floor", "wood", "white_surface", "white_cutout")
POSES = ("flat", "bunched")
SIDES = ("outside", "inside")
#: the folders of the photo folder that hold labelled scenes
SCENE_FOLDERS = ("dev", "extra")
PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png")


def real_socks_dir() -> Path | None:
    """The real-photo folder: ``$SOCKD_REAL_SOCKS``, else ``<repo>/../shared/real-socks``, else None.

    A set but missing ``$SOCKD_REAL_SOCKS`` is an error (a typo must not turn tests into skips).
    """
    env = os.environ.get(ENV_VAR)
    if env:
        path = Path(env)
        if not path.is_dir():
            raise FileNotFoundError(f"${ENV_VAR} is set to {env!r}, which is not a folder")
        return path
    return DEFAULT_REAL_SOCKS_DIR if DEFAULT_REAL_SOCKS_DIR.is_dir() else None


def real_socks_path(*parts: str) -> Path:
    """``real_socks_dir() / parts``; where the folder is absent, the default place (which does not
    exist, so a caller's ``exists()`` check skips with :func:`where_looked` in its message)."""
    return (real_socks_dir() or DEFAULT_REAL_SOCKS_DIR).joinpath(*parts)


def where_looked() -> str:
    """The places :func:`real_socks_dir` tries, for skip messages."""
    return f"${ENV_VAR} (unset) and {DEFAULT_REAL_SOCKS_DIR}"


def scene_photos(root: Path) -> list[str]:
    """Every photograph under ``root/dev`` and ``root/extra``, as sorted relative paths."""
    return sorted(p.relative_to(root).as_posix() for folder in SCENE_FOLDERS for p in (root / folder).rglob("*")
                  if p.is_file() and p.suffix.lower() in PHOTO_SUFFIXES)


@lru_cache(maxsize=4)
def _load(path: Path) -> dict:
    return json.loads(path.read_text())


def load_labels(path: Path = LABELS_PATH) -> dict[str, dict]:
    """The labelled photographs, ``{relative path: photo dict}`` (format in the module docstring).

    Raises ``ValueError`` naming the photo and field when the file does not follow the format
    (see :func:`label_errors`; image sizes are not checked here, that needs the photographs).
    """
    doc = _load(Path(path))
    errors = label_errors(doc)
    if errors:
        raise ValueError(f"{path}: {len(errors)} problems, first: {'; '.join(errors[:3])}")
    return doc["photos"]


def photos_of(labels: dict[str, dict], split: str) -> list[str]:
    """The photographs of one half of the split, sorted."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return sorted(k for k, v in labels.items() if v["split"] == split)


def _point_error(where: str, value, size_wh, *, nullable: bool) -> str | None:
    if value is None:
        return None if nullable else f"{where}: missing"
    if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value)):
        return f"{where}: expected [x, y], got {value!r}"
    if size_wh is not None and not (0 <= value[0] < size_wh[0] and 0 <= value[1] < size_wh[1]):
        return f"{where}: {value} lies outside the {size_wh[0]}x{size_wh[1]} image"
    return None


def label_errors(doc: dict, *, sizes_wh: dict[str, tuple[int, int]] | None = None) -> list[str]:
    """Everything wrong with a labels document (empty list: it follows the format).

    ``sizes_wh``: the decoded size of each photograph, to check ``size_wh`` and that every
    point lies in the image; without it points are checked against the stated ``size_wh``.
    """
    if doc.get("format") != LABELS_FORMAT:
        return [f"format must be {LABELS_FORMAT!r}, got {doc.get('format')!r}"]
    photos = doc.get("photos")
    if not isinstance(photos, dict) or not photos:
        return ["'photos' must be a non-empty object"]
    errors = []
    scene_split: dict[str, str] = {}
    for name, p in photos.items():
        size = p.get("size_wh")
        if sizes_wh is not None:
            if name not in sizes_wh:
                errors.append(f"{name}: labelled but not in the photo folder")
            elif list(sizes_wh[name]) != size:
                errors.append(f"{name}: size_wh {size} but the image decodes to {list(sizes_wh[name])}")
        if p.get("split") not in SPLITS:
            errors.append(f"{name}: split must be one of {SPLITS}, got {p.get('split')!r}")
        if p.get("background") not in BACKGROUNDS:
            errors.append(f"{name}: background must be one of {BACKGROUNDS}, got {p.get('background')!r}")
        scene = p.get("scene")
        if not isinstance(scene, str) or not scene:
            errors.append(f"{name}: scene must be a non-empty string")
        elif scene_split.setdefault(scene, p.get("split")) != p.get("split"):
            errors.append(f"{name}: scene {scene!r} lies in both halves of the split")
        socks = p.get("socks")
        if not isinstance(socks, list) or not socks:
            errors.append(f"{name}: socks must be a non-empty list")
            continue
        if p.get("n_socks") != len(socks):
            errors.append(f"{name}: n_socks {p.get('n_socks')} but {len(socks)} socks listed")
        for i, s in enumerate(socks):
            where = f"{name} sock {i + 1}"
            for key, nullable in (("point_px", False), ("toe_px", True), ("opening_px", True), ("heel_px", True)):
                e = _point_error(f"{where} {key}", s.get(key), size, nullable=nullable)
                if e:
                    errors.append(e)
            if not isinstance(s.get("mate_group"), str) or not s.get("mate_group"):
                errors.append(f"{where}: mate_group must be a non-empty string")
            if s.get("pose") not in POSES:
                errors.append(f"{where}: pose must be one of {POSES}, got {s.get('pose')!r}")
            if s.get("side") not in SIDES:
                errors.append(f"{where}: side must be one of {SIDES}, got {s.get('side')!r}")
            if not isinstance(s.get("truncated"), bool):
                errors.append(f"{where}: truncated must be true or false")
        same = p.get("same_image_as")
        if same is not None and same not in photos:
            errors.append(f"{name}: same_image_as {same!r} is not a labelled photo")
    return errors
