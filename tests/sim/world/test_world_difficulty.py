"""Every WorldDifficulty knob is wired: changing it changes the specs or the image."""

import dataclasses

import numpy as np
import pytest

from sim.world import DEFAULT_DIFFICULTY, WorldDifficulty, compose_scene, sample_sock_specs
from sim.world.dataset import _render_fitting

KNOBS = [f.name for f in dataclasses.fields(WorldDifficulty)]
SPEC_KNOBS = {"stitch_wale_mm", "stitch_scale_spread", "course_to_wale", "mate_length_sd_mm",
              "mate_colour_sd", "mate_pattern_shift_mm", "plain_share", "plain_hard_share",
              "plain_colour_sd", "contrast_parts_share", "heather_share", "logo_share", "palette_jitter",
              "worn_share", "fade_max", "pilling_max", "thinning_max", "mate_wear_sd",
              "mate_stretch_sd", "mirrored_print_share", "multipack_share", "multipack_pairs",
              "lookalike_share", "lookalike_size_share", "lookalike_size_step"}


def _changed(name: str):
    value = getattr(DEFAULT_DIFFICULTY, name)
    if name == "jpeg_quality":
        return (50, 60)
    if name == "rotation_range_rad":
        return (-0.5, 0.5)
    if name == "bunched_looseness":
        return (0.5, 0.5) if value != (0.5, 0.5) else (0.0, 0.2)
    if name == "multipack_pairs":
        return (3, 5)
    if name == "lookalike_size_step":
        return (0.15, 0.2)
    if name == "bunched_share_spread":
        return 0.3 if value < 0.2 else 0.05
    if isinstance(value, tuple):
        return tuple(v * 1.3 + 0.1 for v in value)
    if name == "bunched_inside_share":
        return 0.4
    if name in ("deform_mm", "bunched_deform_mm"):
        return value * 0.4     # larger ones can hit the invertibility clamp on both sides
    if name.endswith("_share"):
        return 1.0 if value <= 0.5 else 0.0
    if 0.0 <= value <= 1.0 and name not in ("texture_contrast", "fuzz_strength", "inside_fuzz_mm",
                                             "wrinkle_shading", "lighting_gradient", "vignette",
                                             "white_balance_sd", "mate_colour_sd", "plain_colour_sd",
                                             "stitch_scale_spread", "course_to_wale"):
        return value - 0.2 if value >= 0.5 else value + 0.2
    return value * 1.5 + 0.1


def _specs(difficulty):
    # 200 socks: with the pairing-calibrated plain shares (issue 5) 40 held no hard plain design
    return sample_sock_specs(200, rng=0, difficulty=difficulty)


def _image(difficulty):
    specs = sample_sock_specs(12, rng=0)
    # a fine pattern (blocks have few edges, and the inside fuzz only shows at edges)
    patterned = next(s for s in specs if s.design.kind in ("dots", "argyle", "chevron", "motif"))
    plain = next(s for s in specs if s.design.kind == "plain")
    rng = np.random.default_rng(1)
    socks = [_render_fitting(spec, mode=mode, inside_out=io, px_per_mm=1.2, size_wh=(640, 480),
                             rng=rng, difficulty=difficulty, rotation_range=difficulty.rotation_range_rad)
             for spec, mode, io in ((patterned, "bunched", True), (plain, "heel_up", False))]
    return b"".join(compose_scene([sock], rng=rng, size_wh=(640, 480), difficulty=difficulty).jpeg
                    for sock in socks)


@pytest.mark.parametrize("name", KNOBS)
def test_each_knob_changes_the_world(name):
    changed = dataclasses.replace(DEFAULT_DIFFICULTY, **{name: _changed(name)})
    if name in SPEC_KNOBS:
        assert _specs(changed) != _specs(DEFAULT_DIFFICULTY), name
    else:
        assert _image(changed) != _image(DEFAULT_DIFFICULTY), name


def test_bunched_share_and_looseness_vary_per_sock_and_stay_fixed_for_one_sock():
    from sim.world.render import sock_layout

    d = dataclasses.replace(DEFAULT_DIFFICULTY, bunched_share_spread=0.3, bunched_looseness=(0.0, 1.0))
    specs = sample_sock_specs(20, rng=3, difficulty=d)
    layouts = [sock_layout(s, "bunched", difficulty=d) for s in specs]
    folds = np.array([lay.fold_mm / s.shape.total_length_mm for lay, s in zip(layouts, specs)])
    widen = np.array([lay.roll_widen for lay in layouts])
    assert folds.std() > 0.02 and widen.std() > 0.005
    assert np.all((widen >= 1.0) & (widen <= 1.07 + 1e-9))
    again = sock_layout(specs[0], "bunched", difficulty=d)
    assert again == layouts[0]
    # flat modes ignore the bunched knobs
    assert sock_layout(specs[0], "heel_up", difficulty=d) == sock_layout(specs[0], "heel_up")


def test_bunched_knobs_are_validated():
    with pytest.raises(ValueError, match="bunched_share_spread"):
        WorldDifficulty(bunched_inside_share=0.5, bunched_share_spread=0.6)
    with pytest.raises(ValueError, match="bunched_looseness"):
        WorldDifficulty(bunched_looseness=(0.2, 1.5))


def test_multipack_and_lookalike_knobs_are_validated():
    with pytest.raises(ValueError, match="multipack_pairs"):
        WorldDifficulty(multipack_pairs=(1, 3))
    with pytest.raises(ValueError, match="lookalike_size_step"):
        WorldDifficulty(lookalike_size_step=(0.0, 0.1))
    with pytest.raises(ValueError, match="fade_max"):
        WorldDifficulty(fade_max=1.5)
