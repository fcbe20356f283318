"""Sock specifications: physical shape, design, stitch scale; sampling of pairs and strays."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from sim.world.difficulty import DEFAULT_DIFFICULTY, WorldDifficulty

DESIGN_KINDS = ("plain", "stripes", "dots", "argyle", "chevron", "blocks", "motif")

RGB = tuple[float, float, float]


def as_generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    """An explicit ``numpy.random.Generator`` from a Generator or an integer seed."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None:
        raise ValueError("rng is required: pass a numpy.random.Generator or an integer seed")
    if isinstance(rng, (int, np.integer)):
        return np.random.default_rng(int(rng))
    raise ValueError(f"rng must be a numpy.random.Generator or an int seed, got {type(rng).__name__}")


@dataclass(frozen=True)
class SockShape:
    """Physical shape of a flattened sock, all lengths in millimetres.

    The sock is a tube of material coordinates ``s`` (along it, 0 at the opening) and ``t`` (across
    it): the leg ``[0, leg_length_mm]``, the heel pocket ``heel_size_mm`` long, then the foot
    ``foot_length_mm`` long ending in the rounded toe.

    Attributes
    ----------
    leg_length_mm : opening to the top of the heel.
    foot_length_mm : end of the heel pocket to the tip of the toe.
    width_mm : width of the flattened tube.
    heel_angle_rad : angle between leg and foot when the sock lies sideways, in (pi/2, pi).
    heel_size_mm : length of the heel pocket (reinforced heel), also sets the heel's bulge.
    toe_radius_mm : corner radius of the toe, at most ``width_mm / 2``.
    cuff_length_mm : length of the ribbed cuff at the opening, less than the leg.
    toe_length_mm : length of the reinforced toe, less than the foot.
    """

    leg_length_mm: float
    foot_length_mm: float
    width_mm: float
    heel_angle_rad: float
    heel_size_mm: float
    toe_radius_mm: float
    cuff_length_mm: float
    toe_length_mm: float

    def __post_init__(self) -> None:
        for name in ("leg_length_mm", "foot_length_mm", "width_mm", "heel_size_mm",
                     "toe_radius_mm", "cuff_length_mm", "toe_length_mm"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"SockShape.{name} must be a positive size in mm, got {value}")
        if not np.pi / 2 <= self.heel_angle_rad < np.pi:
            raise ValueError("SockShape.heel_angle_rad must be in [pi/2, pi) (angle between leg "
                             f"and foot), got {self.heel_angle_rad}")
        if self.toe_radius_mm > self.width_mm / 2:
            raise ValueError(f"SockShape.toe_radius_mm ({self.toe_radius_mm}) must be at most half "
                             f"the width ({self.width_mm / 2})")
        if self.cuff_length_mm >= self.leg_length_mm:
            raise ValueError(f"SockShape.cuff_length_mm ({self.cuff_length_mm}) must be shorter "
                             f"than the leg ({self.leg_length_mm})")
        if self.toe_length_mm >= self.foot_length_mm:
            raise ValueError(f"SockShape.toe_length_mm ({self.toe_length_mm}) must be shorter "
                             f"than the foot ({self.foot_length_mm})")

    @property
    def total_length_mm(self) -> float:
        """Material length of the tube from the opening to the tip of the toe."""
        return self.leg_length_mm + self.heel_size_mm + self.foot_length_mm


@dataclass(frozen=True)
class Design:
    """The colour design of a sock (shared by the two mates, up to small variation).

    Colours are RGB triples in [0, 1]. ``kind`` is one of ``DESIGN_KINDS``; ``accent_rgb`` holds the
    pattern's other yarn colours (empty for plain). ``cuff_rgb`` / ``heel_rgb`` / ``toe_rgb`` are
    contrasting parts or None (then the base colour). Pattern lengths in mm; ``offset_s_mm`` /
    ``offset_t_mm`` shift the pattern (a mate's manufacturing variation). ``heather`` in [0, 1] is
    the fibre-level light/dark variation of a melange yarn. ``logo_rgb`` (or None) is a small round
    logo of ``logo_size_mm`` at material ``(logo_s_mm, logo_t_mm)``: the detail that tells plain
    socks apart. ``mirrored``: the print is the mirror image across the sock's centre line
    (``t -> -t``; the other foot's sock of a left / right design). ``family_id``: the design this
    one is a colourway or size of (None: its own family). Socks of one ``design_id`` are one
    product and interchangeable (a pair, or the pairs of a multipack).
    """

    design_id: int
    kind: str
    base_rgb: RGB
    accent_rgb: tuple[RGB, ...] = ()
    cuff_rgb: RGB | None = None
    heel_rgb: RGB | None = None
    toe_rgb: RGB | None = None
    period_mm: float = 20.0
    size_mm: float = 8.0
    offset_s_mm: float = 0.0
    offset_t_mm: float = 0.0
    rib_columns: int = 2
    stitch_wale_mm: float = 1.6
    course_to_wale: float = 0.75
    heather: float = 0.0
    logo_rgb: RGB | None = None
    logo_s_mm: float = 50.0
    logo_t_mm: float = 0.0
    logo_size_mm: float = 8.0
    mirrored: bool = False
    family_id: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in DESIGN_KINDS:
            raise ValueError(f"Design.kind must be one of {DESIGN_KINDS}, got {self.kind!r}")
        if self.kind != "plain" and not self.accent_rgb:
            raise ValueError(f"a {self.kind!r} design needs at least one accent colour")
        for name in ("period_mm", "size_mm", "stitch_wale_mm", "course_to_wale", "logo_size_mm"):
            if getattr(self, name) <= 0:
                raise ValueError(f"Design.{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.heather <= 1.0:
            raise ValueError(f"Design.heather (melange yarn) must be in [0, 1], got {self.heather}")
        if self.rib_columns not in (1, 2):
            raise ValueError(f"Design.rib_columns must be 1 or 2 (1x1 or 2x2 rib), got {self.rib_columns}")

    @property
    def colours(self) -> tuple[RGB, ...]:
        """All yarn colours of the design: base first, then accents and contrasting parts."""
        parts = [c for c in (self.cuff_rgb, self.heel_rgb, self.toe_rgb) if c is not None]
        return (self.base_rgb, *self.accent_rgb, *parts)


@dataclass(frozen=True)
class SockWear:
    """What wearing and washing did to one sock (mates differ here: worn on two feet).

    Attributes
    ----------
    fade : dye washed out, in [0, 1] (0: as new); colours move towards a duller mid-light tone.
    pilling : density of pills on the outside, in [0, 1], mostly on the sole and heel.
    thinning : wear of the heel, toe and sole, in [0, 1]: flatter, lighter, greyer stitches.
    stretch : relative stretch of width and leg (already applied to the sock's ``SockShape``;
        recorded as ground truth).
    """

    fade: float = 0.0
    pilling: float = 0.0
    thinning: float = 0.0
    stretch: float = 0.0

    def __post_init__(self) -> None:
        for name in ("fade", "pilling", "thinning"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"SockWear.{name} must be in [0, 1], got {value}")
        if not -0.5 < self.stretch < 0.5:
            raise ValueError(f"SockWear.stretch must be a relative change in (-0.5, 0.5), got "
                             f"{self.stretch}")


#: a sock as new
NO_WEAR = SockWear()


@dataclass(frozen=True)
class SockSpec:
    """One sock: id, its mate's pair id (None for a stray), shape, design, texture seed, wear."""

    sock_id: int
    pair_id: int | None
    shape: SockShape
    design: Design
    texture_seed: int = 0
    wear: SockWear = NO_WEAR

    def to_json(self) -> dict:
        """JSON-ready dict (colours as lists)."""
        return _listify(asdict(self))

    @classmethod
    def from_json(cls, data: dict) -> "SockSpec":
        design = dict(data["design"])
        for key in ("base_rgb", "cuff_rgb", "heel_rgb", "toe_rgb", "logo_rgb"):
            if design.get(key) is not None:
                design[key] = tuple(design[key])
        design["accent_rgb"] = tuple(tuple(c) for c in design.get("accent_rgb", ()))
        return cls(sock_id=int(data["sock_id"]), pair_id=data["pair_id"],
                   shape=SockShape(**data["shape"]), design=Design(**design),
                   texture_seed=int(data.get("texture_seed", 0)),
                   wear=SockWear(**data.get("wear", {})))


def pairing_key(spec: SockSpec) -> int | None:
    """What a right pair shares: the product (``design_id``) of a paired sock, None for a stray.

    Any two socks with one key form a right pair: the two mates, or any two socks of a multipack
    (identical pairs of one design). Look-alikes (another colourway or size) have their own key.
    """
    return None if spec.pair_id is None else spec.design.design_id


def right_pair(a: SockSpec, b: SockSpec) -> bool:
    """True when socks ``a`` and ``b`` form a right pair (see :func:`pairing_key`)."""
    key = pairing_key(a)
    return key is not None and key == pairing_key(b)


def _listify(value):
    if isinstance(value, dict):
        return {k: _listify(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_listify(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


# Yarn palette (sRGB in [0, 1]) for patterned designs: saturated and muted colours.
_PALETTE = np.array([
    (0.80, 0.12, 0.12), (0.10, 0.25, 0.60), (0.95, 0.75, 0.10), (0.15, 0.55, 0.25),
    (0.55, 0.20, 0.55), (0.95, 0.45, 0.10), (0.20, 0.65, 0.75), (0.92, 0.90, 0.85),
    (0.12, 0.12, 0.14), (0.55, 0.55, 0.57), (0.45, 0.30, 0.18), (0.90, 0.55, 0.65),
    (0.10, 0.15, 0.30), (0.60, 0.70, 0.20), (0.35, 0.05, 0.10), (0.75, 0.65, 0.50),
])


#: grey levels of the hard plain socks (white, grey, black) and how often each is drawn
_PLAIN_LEVELS = (0.90, 0.50, 0.11)
_PLAIN_LEVEL_SHARES = (0.5, 0.2, 0.3)


def _colour(rng: np.random.Generator, exclude: list[int] | None = None, *,
            jitter_sd: float = DEFAULT_DIFFICULTY.palette_jitter) -> tuple[int, RGB]:
    choices = [i for i in range(len(_PALETTE)) if not exclude or i not in exclude]
    idx = int(rng.choice(choices))
    jitter = rng.normal(0.0, jitter_sd, 3)
    return idx, tuple(float(v) for v in np.clip(_PALETTE[idx] + jitter, 0.02, 0.98))


def sample_design(design_id: int, *, rng: np.random.Generator | int,
                  difficulty: WorldDifficulty = DEFAULT_DIFFICULTY) -> Design:
    """Draw one design: plain (often hard white/black near-duplicates) or patterned.

    Parameters
    ----------
    design_id : int, the id both mates carry.
    rng : numpy Generator or int seed.
    difficulty : the world's knobs (``plain_share``, ``plain_hard_share``, ``plain_colour_sd``,
        ``contrast_parts_share``, ``palette_jitter``, ``stitch_wale_mm``,
        ``stitch_scale_spread``, ``course_to_wale``).
    """
    rng = as_generator(rng)
    wale = float(difficulty.stitch_wale_mm * np.exp(rng.normal(0.0, difficulty.stitch_scale_spread)))
    wale = max(wale, 0.3)
    ctw = float(difficulty.course_to_wale * np.exp(rng.normal(0.0, 0.05)))
    common = dict(design_id=design_id, stitch_wale_mm=wale, course_to_wale=ctw,
                  rib_columns=int(rng.choice([1, 2])))
    if rng.random() < difficulty.plain_share:
        if rng.random() < difficulty.heather_share:
            common["heather"] = float(rng.uniform(0.2, 0.8))
        if rng.random() < difficulty.logo_share:
            _, logo = _colour(rng, jitter_sd=difficulty.palette_jitter)
            common.update(logo_rgb=logo, logo_s_mm=float(rng.uniform(35.0, 70.0)),
                          logo_t_mm=float(rng.uniform(-25.0, 25.0)),
                          logo_size_mm=float(rng.uniform(5.0, 12.0)))
        if rng.random() < difficulty.plain_hard_share:
            # white, grey or black socks that differ from one another only slightly
            level = float(rng.choice(_PLAIN_LEVELS, p=_PLAIN_LEVEL_SHARES))
            base = np.clip(level + rng.normal(0.0, difficulty.plain_colour_sd, 3)
                           + rng.normal(0.0, difficulty.plain_colour_sd), 0.02, 0.98)
            heel = None
            if rng.random() < 0.3:   # a slightly different reinforced heel/toe yarn
                heel = tuple(float(v) for v in np.clip(base + rng.normal(0, 0.05), 0.02, 0.98))
            return Design(kind="plain", base_rgb=tuple(float(v) for v in base),
                          heel_rgb=heel, toe_rgb=heel, **common)
        _, base = _colour(rng, jitter_sd=difficulty.palette_jitter)
        return Design(kind="plain", base_rgb=base, **common)
    kind = str(rng.choice(DESIGN_KINDS[1:]))
    base_idx, base = _colour(rng, jitter_sd=difficulty.palette_jitter)
    used = [base_idx]
    accents = []
    for _ in range(int(rng.integers(1, 4))):
        idx, col = _colour(rng, used, jitter_sd=difficulty.palette_jitter)
        used.append(idx)
        accents.append(col)
    parts: dict[str, RGB | None] = {"cuff_rgb": None, "heel_rgb": None, "toe_rgb": None}
    if rng.random() < difficulty.contrast_parts_share:
        idx, col = _colour(rng, used, jitter_sd=difficulty.palette_jitter)
        parts = {"cuff_rgb": col if rng.random() < 0.8 else None, "heel_rgb": col, "toe_rgb": col}
    period = float(rng.uniform(12.0, 40.0))
    size = float(rng.uniform(0.25, 0.6) * period)
    return Design(kind=kind, base_rgb=base, accent_rgb=tuple(accents), period_mm=period,
                  size_mm=size, offset_s_mm=float(rng.uniform(0, period)),
                  offset_t_mm=float(rng.uniform(0, period)), **parts, **common)


def sample_shape(*, rng: np.random.Generator | int) -> SockShape:
    """Draw the shape of an ankle or crew sock (sizes of adult socks, mm)."""
    rng = as_generator(rng)
    crew = rng.random() < 0.6
    width = float(rng.uniform(78.0, 98.0))
    leg = float(rng.uniform(110.0, 150.0) if crew else rng.uniform(55.0, 90.0))
    return SockShape(
        leg_length_mm=leg,
        foot_length_mm=float(rng.uniform(140.0, 185.0)),
        width_mm=width,
        heel_angle_rad=float(rng.uniform(np.deg2rad(105.0), np.deg2rad(130.0))),
        heel_size_mm=float(rng.uniform(40.0, 55.0)),
        toe_radius_mm=float(rng.uniform(0.30, 0.5) * width),
        cuff_length_mm=float(rng.uniform(25.0, 45.0) if crew else rng.uniform(12.0, 22.0)),
        toe_length_mm=float(rng.uniform(35.0, 50.0)),
    )


def mate_of(spec: SockSpec, *, sock_id: int, rng: np.random.Generator | int,
            difficulty: WorldDifficulty = DEFAULT_DIFFICULTY, wear: SockWear = NO_WEAR,
            mirrored: bool | None = None) -> SockSpec:
    """Another sock of ``spec``'s product: the same knitting program (design, stitch, heel, cuff
    and toe), small manufacturing variation (leg and foot length, width, dye lot, pattern
    position), and its own ``wear`` (stretch applied to the shape; fade, pilling and thinning
    recorded for the renderer).

    Parameters
    ----------
    spec : the sock it is made like (its ``pair_id`` is kept).
    sock_id : the new sock's id.
    rng : numpy Generator or int seed.
    difficulty : knobs ``mate_length_sd_mm``, ``mate_colour_sd``, ``mate_pattern_shift_mm``.
    wear : this sock's wear (``SockWear``); its ``stretch`` scales width and leg.
    mirrored : whether its print is mirrored (the other foot of a left / right design); None
        keeps ``spec``'s.
    """
    rng = as_generator(rng)
    s = spec.shape
    d_leg, d_foot = rng.normal(0.0, difficulty.mate_length_sd_mm, 2)
    grow = 1.0 + wear.stretch
    width = (s.width_mm + float(rng.normal(0.0, 0.5))) * grow
    leg = max(s.cuff_length_mm + 5.0, (s.leg_length_mm + d_leg) * grow)
    shape = replace(s, leg_length_mm=leg,
                    foot_length_mm=max(s.toe_length_mm + 5.0, s.foot_length_mm + d_foot),
                    width_mm=width, toe_radius_mm=min(s.toe_radius_mm, width / 2))
    shift = rng.normal(0.0, difficulty.mate_colour_sd, 3)

    def jitter(c):
        return None if c is None else tuple(float(v) for v in np.clip(np.asarray(c) + shift, 0.0, 1.0))

    d = spec.design
    design = replace(d, base_rgb=jitter(d.base_rgb),
                     accent_rgb=tuple(jitter(c) for c in d.accent_rgb),
                     cuff_rgb=jitter(d.cuff_rgb), heel_rgb=jitter(d.heel_rgb),
                     toe_rgb=jitter(d.toe_rgb), logo_rgb=jitter(d.logo_rgb),
                     offset_s_mm=d.offset_s_mm + float(rng.normal(0.0, difficulty.mate_pattern_shift_mm)),
                     offset_t_mm=d.offset_t_mm + float(rng.normal(0.0, difficulty.mate_pattern_shift_mm)),
                     mirrored=d.mirrored if mirrored is None else bool(mirrored))
    return SockSpec(sock_id=sock_id, pair_id=spec.pair_id, shape=shape, design=design,
                    texture_seed=int(rng.integers(0, 2**31 - 1)), wear=wear)


def sample_wear(pair_age: float | None, *, rng: np.random.Generator | int,
                difficulty: WorldDifficulty = DEFAULT_DIFFICULTY) -> SockWear:
    """One sock's wear: ``pair_age`` in [0, 1] is how worn its pair is (None: new, no wear); the
    sock's own wear scatters about it by ``mate_wear_sd`` (washed together, worn on two feet).

    Knobs: ``fade_max``, ``pilling_max``, ``thinning_max`` (at full wear), ``mate_wear_sd``,
    ``mate_stretch_sd``.
    """
    rng = as_generator(rng)
    if pair_age is None:
        return NO_WEAR
    d = difficulty
    age = float(np.clip(pair_age + rng.normal(0.0, d.mate_wear_sd), 0.0, 1.0))
    stretch = float(np.clip(rng.normal(0.0, d.mate_stretch_sd), -0.2, 0.2))
    return SockWear(fade=d.fade_max * age, pilling=d.pilling_max * age,
                    thinning=d.thinning_max * age, stretch=stretch)


def colourway_of(design: Design, *, design_id: int, rng: np.random.Generator | int,
                 difficulty: WorldDifficulty = DEFAULT_DIFFICULTY) -> Design:
    """The same design in other colours (a hard negative): pattern, stitch, logo place kept; base,
    accents and contrasting parts redrawn from the palette (plain white / grey / black socks move
    to another of those levels or to a palette colour)."""
    rng = as_generator(rng)
    used: list[int] = []

    def fresh() -> RGB:
        idx, col = _colour(rng, used, jitter_sd=difficulty.palette_jitter)
        used.append(idx)
        return col

    if design.kind == "plain" and (min(design.base_rgb) > 0.75 or max(design.base_rgb) < 0.25):
        level = float(rng.choice(_PLAIN_LEVELS))
        base = tuple(float(v) for v in np.clip(np.asarray(design.base_rgb) - np.mean(design.base_rgb)
                                               + level, 0.02, 0.98))
        if abs(np.mean(base) - np.mean(design.base_rgb)) < 0.2:
            base = fresh()
    else:
        base = fresh()
    accents = tuple(fresh() for _ in design.accent_rgb)
    part = fresh() if design.heel_rgb is not None or design.cuff_rgb is not None else None
    return replace(design, design_id=design_id, base_rgb=base, accent_rgb=accents,
                   cuff_rgb=part if design.cuff_rgb is not None else None,
                   heel_rgb=part if design.heel_rgb is not None else None,
                   toe_rgb=part if design.toe_rgb is not None else None,
                   logo_rgb=None if design.logo_rgb is None else fresh(),
                   family_id=design.design_id if design.family_id is None else design.family_id)


def resized(shape: SockShape, factor: float) -> SockShape:
    """The shape one size up (``factor > 1``) or down: lengths and width scaled by ``factor``,
    heel angle kept (the same design in another size, a hard negative)."""
    if not 0.5 < factor < 1.5:
        raise ValueError(f"resize factor must be in (0.5, 1.5), got {factor}")
    return SockShape(leg_length_mm=shape.leg_length_mm * factor,
                     foot_length_mm=shape.foot_length_mm * factor,
                     width_mm=shape.width_mm * factor, heel_angle_rad=shape.heel_angle_rad,
                     heel_size_mm=shape.heel_size_mm * factor,
                     toe_radius_mm=shape.toe_radius_mm * factor,
                     cuff_length_mm=shape.cuff_length_mm * factor,
                     toe_length_mm=shape.toe_length_mm * factor)


def _new_product(design_id: int, products: list, *, rng: np.random.Generator,
                 difficulty: WorldDifficulty) -> tuple[Design, SockShape]:
    """A design and master shape: a fresh draw, or (``lookalike_share``) another colourway or
    size of an earlier product in ``products`` (``[(design, shape)]``)."""
    d = difficulty
    if products and rng.random() < d.lookalike_share:
        src_design, src_shape = products[int(rng.integers(len(products)))]
        if rng.random() < d.lookalike_size_share:
            step = float(rng.uniform(*d.lookalike_size_step))
            factor = 1.0 + step if rng.random() < 0.5 else 1.0 - step
            family = src_design.design_id if src_design.family_id is None else src_design.family_id
            return (replace(src_design, design_id=design_id, family_id=family),
                    resized(src_shape, factor))
        return colourway_of(src_design, design_id=design_id, rng=rng, difficulty=d), src_shape
    design = sample_design(design_id, rng=rng, difficulty=d)
    return design, sample_shape(rng=rng)


def sample_sock_specs(n_socks: int, *, rng: np.random.Generator | int, n_strays: int = 0,
                      difficulty: WorldDifficulty = DEFAULT_DIFFICULTY) -> list[SockSpec]:
    """Draw ``n_socks`` socks: ``(n_socks - n_strays) / 2`` pairs and ``n_strays`` strays.

    Mates are consecutive (ids ``2k`` and ``2k + 1`` share ``pair_id = k``); strays come last with
    ``pair_id=None``. Each product (``design_id``) is a design and a master shape, drawn fresh or,
    with ``lookalike_share``, as another colourway or size of an earlier product (hard
    negatives). A product is one pair or, with ``multipack_share``, a multipack of
    ``multipack_pairs`` consecutive pairs (interchangeable: see :func:`pairing_key`). Every sock
    is made from its product by :func:`mate_of` (manufacturing variation) with its own wear
    (:func:`sample_wear`; a pair is worn with ``worn_share``, its two socks about equally); in a
    left / right design (``mirrored_print_share``, never a multipack) the second sock of each
    pair carries the mirrored print. Strays are products of their own.

    Parameters
    ----------
    n_socks : int >= 1, total number of socks.
    rng : numpy Generator or int seed.
    n_strays : int in [0, n_socks], socks without a mate; ``n_socks - n_strays`` must be even.
    difficulty : the world's knobs.

    Returns
    -------
    list of SockSpec, length ``n_socks``.
    """
    if not isinstance(n_socks, (int, np.integer)) or n_socks < 1:
        raise ValueError(f"n_socks must be an integer >= 1, got {n_socks!r}")
    if not isinstance(n_strays, (int, np.integer)) or not 0 <= n_strays <= n_socks:
        raise ValueError(f"n_strays must be an integer in [0, {n_socks}], got {n_strays!r}")
    if (n_socks - n_strays) % 2:
        raise ValueError(f"n_socks - n_strays must be even (socks in pairs), got {n_socks} - {n_strays}")
    rng = as_generator(rng)
    d = difficulty
    specs: list[SockSpec] = []
    n_pairs = (n_socks - n_strays) // 2
    products: list[tuple[Design, SockShape]] = []
    pair = 0
    while pair < n_pairs:
        design, shape = _new_product(len(products), products, rng=rng, difficulty=d)
        products.append((design, shape))
        n_in_pack = 1
        if rng.random() < d.multipack_share:
            lo, hi = d.multipack_pairs
            n_in_pack = min(int(rng.integers(lo, hi + 1)), n_pairs - pair)
            design = replace(design, mirrored=False)
        left_right = n_in_pack == 1 and rng.random() < d.mirrored_print_share
        master = SockSpec(sock_id=-1, pair_id=None, shape=shape, design=design)
        for _ in range(n_in_pack):
            age = float(rng.uniform(0.0, 1.0)) if rng.random() < d.worn_share else None
            for k in range(2):
                wear = sample_wear(age, rng=rng, difficulty=d)
                sock = mate_of(replace(master, pair_id=pair), sock_id=2 * pair + k, rng=rng,
                               difficulty=d, wear=wear, mirrored=left_right and k == 1)
                specs.append(sock)
            pair += 1
    for k in range(n_strays):
        design, shape = _new_product(len(products), products, rng=rng, difficulty=d)
        products.append((design, shape))
        age = float(rng.uniform(0.0, 1.0)) if rng.random() < d.worn_share else None
        master = SockSpec(sock_id=-1, pair_id=None, shape=shape, design=design)
        specs.append(mate_of(master, sock_id=2 * n_pairs + k, rng=rng, difficulty=d,
                             wear=sample_wear(age, rng=rng, difficulty=d)))
    return specs
