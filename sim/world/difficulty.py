"""Every variation knob of the synthetic sock world, in one frozen dataclass.

Two calibration tasks tune these values (the inside-out classifier baselines and the pairing
baselines), so each knob is used by the generator and documented with its unit and effect.
Make a harder or easier world with ``dataclasses.replace(DEFAULT_DIFFICULTY, knob=value)``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields


@dataclass(frozen=True)
class WorldDifficulty:
    """Variation knobs of the sock world.

    Ranges are ``(low, high)`` tuples sampled uniformly; spreads are standard deviations.

    Attributes
    ----------
    stitch_wale_mm : mean width of one stitch column (wale), mm. Real sock knits: ~1.0-2.0 mm.
    stitch_scale_spread : relative standard deviation of the stitch size between designs.
    course_to_wale : stitch height (course) over stitch width (wale).
    texture_contrast : amplitude of the knit micro-texture's brightness modulation (0 = flat colour).
    inside_outside_contrast : how different the inside micro-texture is from the outside one, in
        [0, 1]: 1 = purl bumps, floats and terry as on real socks; 0 = the inside shows the outside's
        knit stitches (no texture cue at all).
    inside_dullness : how much duller (desaturated and darker) the design looks from the inside, in
        [0, 1].
    inside_fuzz_mm : blur radius of the design seen from the inside (yarns mix through), mm.
    fuzz_strength : amplitude of fibre fuzz noise on the outside; the inside gets
        ``inside_fuzz_factor`` times more.
    inside_fuzz_factor : multiplier of ``fuzz_strength`` on the inside face.
    float_share : share of stitch rows' segments on the inside showing floats of the pattern's other
        yarns (patterned designs only).
    terry_strength : visibility of terry loops in the sole and heel on the inside, in [0, 1].
    edge_shading : darkening at the sock's edges (it is a flattened tube), in [0, 1].
    wrinkle_shading : amplitude of low-frequency shading from creases, relative.
    deform_mm : amplitude of the smooth non-rigid deformation of flat socks, mm.
    bunched_deform_mm : the same for bunched socks, mm.
    deform_wavelength_mm : ``(low, high)`` wavelength of the deformation waves, mm.
    bunched_inside_share : share of a bunched sock's visible length that shows the other face
        (the paper: about half).
    bunched_share_spread : each bunched sock's share is drawn (from its texture seed, so one sock
        bunches the same way everywhere) uniformly within ``bunched_inside_share`` +- this; a small
        share leaves a nearly full-length, sock-like outline.
    bunched_looseness : ``(low, high)`` per bunched sock, in [0, 1]: 0 a tight, thick roll with a
        deep crease and rim shadow; 1 a loose fold lying almost flat (little widening or shading).
    lighting_gradient : maximum relative brightness change across the image from the light's
        direction (0 = uniform).
    vignette : relative darkening of the image corners.
    white_balance_sd : per-channel standard deviation of the camera's colour gains (one white
        balance error per image), relative; the colour baseline's main knob (docs/world.md).
    exposure_range : ``(low, high)`` global brightness gain.
    shadow_strength : ``(low, high)`` darkening of the background by a sock's cast shadow.
    shadow_offset_mm : ``(low, high)`` offset of the cast shadow from the sock, mm.
    shadow_blur_mm : blur of the cast shadow's edge, mm.
    noise_sigma : ``(low, high)`` standard deviation of additive sensor noise, in 8-bit units.
    shot_noise : scale of signal-dependent (photon) noise, in 8-bit units at full white.
    blur_sigma_px : ``(low, high)`` Gaussian blur of the whole image (defocus), px.
    jpeg_quality : ``(low, high)`` JPEG quality of the stored image.
    rotation_range_rad : ``(low, high)`` in-plane rotation of single socks, radians.
    reflect_share : share of socks shown mirrored (left / right socks).
    mate_length_sd_mm : standard deviation of a mate's leg and foot length difference, mm.
    mate_colour_sd : standard deviation of a mate's colour difference, per channel in [0, 1] units.
    mate_pattern_shift_mm : standard deviation of the shift of a mate's pattern, mm.
    worn_share : share of pairs that have been worn and washed (the rest are new: no wear at all).
    fade_max : colour lost by the most worn socks, in [0, 1]: dye washed out towards a duller,
        mid-light tone (dark colours lighten, saturated ones grey, whites dull).
    pilling_max : density of pills (bobbles of loose fibre, about 1 mm) on the most worn socks'
        outside, in [0, 1] (1: a pill in every 2.5 mm cell of the sole and heel).
    thinning_max : wear of the most worn socks' heel, toe and sole, in [0, 1]: flattened, lighter,
        greyer stitches where the foot rubs.
    mate_wear_sd : standard deviation of each sock's own wear about its pair's (washed together,
        worn apart), in units of full wear.
    mate_stretch_sd : relative standard deviation of how much each sock has stretched (width and
        leg length), on top of ``mate_length_sd_mm``.
    mirrored_print_share : share of designs knitted as a left and a right sock: the mate's print
        (pattern, logo) is the mirror image across the sock's centre line.
    multipack_share : share of designs sold as multipacks: several identical pairs of one design in
        the drawer, any two of whose socks form a right pair (the benchmarks score them as
        interchangeable; they carry one ``design_id``).
    multipack_pairs : ``(low, high)`` number of pairs of one multipack in a pool (integers).
    lookalike_share : share of designs that are another colourway or another size of a design
        already drawn (hard negatives: same pattern, stitch and logo; own ``design_id``, and the
        source's ``family_id``).
    lookalike_size_share : of the look-alikes, the share that differ in size (the rest in colour).
    lookalike_size_step : ``(low, high)`` relative size change of a size look-alike (one size up
        or down: length and width scaled by ``1 +- step``).
    plain_share : share of designs that are plain (one colour, no pattern).
    plain_hard_share : share of plain designs that are white or black near-duplicates of each other.
    plain_colour_sd : colour spread between different plain white (or black) designs, [0, 1] units.
    contrast_parts_share : share of designs with a contrasting cuff, heel and toe.
    palette_jitter : standard deviation of a design's yarn colours about the palette's 16 yarns,
        per channel in [0, 1] units (real dyes are not 16 colours).
    heather_share : share of plain designs knitted from a melange (heathered) yarn.
    logo_share : share of plain designs with a small logo (the detail that tells plain socks apart).
    stitch_irregularity : relative brightness spread from stitch to stitch (uneven yarn tension).
    """

    stitch_wale_mm: float = 1.9
    stitch_scale_spread: float = 0.15
    course_to_wale: float = 0.75
    texture_contrast: float = 1.0
    inside_outside_contrast: float = 1.0
    inside_dullness: float = 0.5
    inside_fuzz_mm: float = 1.2
    fuzz_strength: float = 0.05
    inside_fuzz_factor: float = 4.5
    float_share: float = 0.15
    terry_strength: float = 1.0
    edge_shading: float = 0.3
    wrinkle_shading: float = 0.06
    deform_mm: float = 5.0
    bunched_deform_mm: float = 10.0
    deform_wavelength_mm: tuple[float, float] = (180.0, 400.0)
    bunched_inside_share: float = 0.5
    bunched_share_spread: float = 0.3
    bunched_looseness: tuple[float, float] = (0.0, 1.0)
    lighting_gradient: float = 0.25
    vignette: float = 0.15
    white_balance_sd: float = 0.02
    exposure_range: tuple[float, float] = (0.85, 1.1)
    shadow_strength: tuple[float, float] = (0.15, 0.4)
    shadow_offset_mm: tuple[float, float] = (1.0, 5.0)
    shadow_blur_mm: float = 4.0
    noise_sigma: tuple[float, float] = (0.3, 1.5)
    shot_noise: float = 3.0
    blur_sigma_px: tuple[float, float] = (0.15, 0.45)
    jpeg_quality: tuple[int, int] = (85, 95)
    rotation_range_rad: tuple[float, float] = (-3.14159265, 3.14159265)
    reflect_share: float = 0.5
    mate_length_sd_mm: float = 3.6
    mate_colour_sd: float = 0.008
    mate_pattern_shift_mm: float = 2.0
    worn_share: float = 0.7
    fade_max: float = 0.3
    pilling_max: float = 0.5
    thinning_max: float = 0.5
    mate_wear_sd: float = 0.15
    mate_stretch_sd: float = 0.02
    mirrored_print_share: float = 0.3
    multipack_share: float = 0.1
    multipack_pairs: tuple[int, int] = (2, 3)
    lookalike_share: float = 0.15
    lookalike_size_share: float = 0.4
    lookalike_size_step: tuple[float, float] = (0.06, 0.12)
    plain_share: float = 0.1
    plain_hard_share: float = 0.3
    plain_colour_sd: float = 0.02
    contrast_parts_share: float = 0.8
    palette_jitter: float = 0.04
    heather_share: float = 0.3
    logo_share: float = 0.5
    stitch_irregularity: float = 0.08

    def __post_init__(self) -> None:
        unit_knobs = ("inside_outside_contrast", "inside_dullness", "float_share", "terry_strength",
                      "edge_shading", "bunched_inside_share", "reflect_share", "plain_share",
                      "plain_hard_share", "contrast_parts_share", "heather_share", "logo_share",
                      "worn_share", "fade_max", "pilling_max", "thinning_max",
                      "mirrored_print_share", "multipack_share", "lookalike_share",
                      "lookalike_size_share")
        for name in unit_knobs:
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"WorldDifficulty.{name} must be in [0, 1], got {value}")
        non_negative = ("stitch_scale_spread", "texture_contrast", "inside_fuzz_mm", "fuzz_strength",
                        "inside_fuzz_factor", "wrinkle_shading", "deform_mm", "bunched_deform_mm",
                        "lighting_gradient", "vignette", "white_balance_sd", "shadow_blur_mm",
                        "shot_noise", "mate_length_sd_mm", "mate_colour_sd", "palette_jitter",
                        "mate_pattern_shift_mm", "plain_colour_sd", "stitch_irregularity",
                        "bunched_share_spread", "mate_wear_sd", "mate_stretch_sd")
        for name in non_negative:
            value = getattr(self, name)
            if value < 0:
                raise ValueError(f"WorldDifficulty.{name} must be >= 0, got {value}")
        if not 0.0 < self.bunched_inside_share < 1.0:
            raise ValueError("WorldDifficulty.bunched_inside_share must be in (0, 1) (some of a bunched "
                             f"sock shows each face), got {self.bunched_inside_share}")
        lo, hi = self.bunched_inside_share - self.bunched_share_spread, \
            self.bunched_inside_share + self.bunched_share_spread
        if not (0.0 < lo and hi < 1.0):
            raise ValueError("WorldDifficulty.bunched_inside_share +- bunched_share_spread must stay in "
                             f"(0, 1), got [{lo}, {hi}]")
        if not (0.0 <= self.bunched_looseness[0] and self.bunched_looseness[1] <= 1.0):
            raise ValueError(f"WorldDifficulty.bunched_looseness must lie in [0, 1], got "
                             f"{self.bunched_looseness}")
        if self.stitch_wale_mm <= 0 or self.course_to_wale <= 0:
            raise ValueError("WorldDifficulty.stitch_wale_mm and course_to_wale must be > 0, got "
                             f"{self.stitch_wale_mm} and {self.course_to_wale}")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple):
                if len(value) != 2 or value[0] > value[1]:
                    raise ValueError(f"WorldDifficulty.{f.name} must be a (low, high) pair with "
                                     f"low <= high, got {value}")
        lo, hi = self.jpeg_quality
        if not (1 <= lo <= hi <= 100):
            raise ValueError(f"WorldDifficulty.jpeg_quality must lie in [1, 100], got {self.jpeg_quality}")
        lo, hi = self.multipack_pairs
        if not (isinstance(lo, int) and isinstance(hi, int) and lo >= 2):
            raise ValueError("WorldDifficulty.multipack_pairs must be whole numbers of pairs >= 2 "
                             f"(a multipack holds several pairs), got {self.multipack_pairs}")
        if not 0.0 < self.lookalike_size_step[0] <= self.lookalike_size_step[1] < 0.5:
            raise ValueError("WorldDifficulty.lookalike_size_step must lie in (0, 0.5) (a relative "
                             f"size step), got {self.lookalike_size_step}")
        if self.deform_wavelength_mm[0] <= 0:
            raise ValueError("WorldDifficulty.deform_wavelength_mm must be > 0, got "
                             f"{self.deform_wavelength_mm}")

    def to_json(self) -> dict:
        """The knobs as a JSON-ready dict (tuples become lists)."""
        return options_to_json(self)

    def digest(self) -> str:
        """SHA-256 (hex) of the knobs: names a world, its data sets and the models made from it."""
        import hashlib
        import json

        return hashlib.sha256(json.dumps(self.to_json(), sort_keys=True).encode()).hexdigest()

    @classmethod
    def from_json(cls, data: dict) -> "WorldDifficulty":
        """Inverse of :meth:`to_json`; unknown keys raise ``ValueError``."""
        return options_from_json(cls, data, what="knobs")


def options_to_json(options) -> dict:
    """A frozen options dataclass as a JSON-ready dict (tuples become lists)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(options).items()}


def options_from_json(cls, data: dict, *, what: str = "fields"):
    """Inverse of :func:`options_to_json` for the dataclass ``cls``; unknown keys raise
    ``ValueError`` naming them and the known ones."""
    names = {f.name for f in fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"unknown {cls.__name__} {what} {sorted(unknown)}; known: {sorted(names)}")
    return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items()})


#: the calibrated default world
DEFAULT_DIFFICULTY = WorldDifficulty()
