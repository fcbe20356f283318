"""Sock world pairs: mates share a design and differ by manufacturing and wear; multipacks,
look-alikes (hard negatives), mirrored prints; strays have no mate; hard plain socks."""

import dataclasses

import numpy as np
import pytest

from sim.world import DEFAULT_DIFFICULTY, sample_sock_specs

#: a world of single pairs only (no multipacks, no look-alikes): mates and designs one to one
SINGLES = dataclasses.replace(DEFAULT_DIFFICULTY, multipack_share=0.0, lookalike_share=0.0)


def test_mates_share_design_and_differ_slightly():
    specs = sample_sock_specs(40, rng=0, difficulty=SINGLES)
    by_pair = {}
    for s in specs:
        by_pair.setdefault(s.pair_id, []).append(s)
    assert len(by_pair) == 20 and all(len(v) == 2 for v in by_pair.values())
    for a, b in by_pair.values():
        assert a.design.design_id == b.design.design_id and a.design.kind == b.design.kind
        assert len(a.design.accent_rgb) == len(b.design.accent_rgb)
        assert np.abs(np.subtract(a.design.base_rgb, b.design.base_rgb)).max() < 0.1
        assert abs(a.shape.leg_length_mm - b.shape.leg_length_mm) < 20
        assert a.design.stitch_wale_mm == b.design.stitch_wale_mm
        assert a.texture_seed != b.texture_seed
        # manufacturing variation: not identical
        assert a.shape != b.shape and a.design != b.design
    # different pairs carry different designs
    assert len({v[0].design.design_id for v in by_pair.values()}) == 20


def test_strays_have_no_mate():
    specs = sample_sock_specs(13, rng=1, n_strays=3)
    strays = [s for s in specs if s.pair_id is None]
    assert len(strays) == 3
    paired_designs = {s.design.design_id for s in specs if s.pair_id is not None}
    for s in strays:
        assert s.design.design_id not in paired_designs
        assert sum(o.design.design_id == s.design.design_id for o in specs) == 1


def test_hard_plain_white_grey_and_black_cases_exist():
    hard = dataclasses.replace(SINGLES, plain_share=1.0, plain_hard_share=1.0)
    specs = sample_sock_specs(60, rng=2, difficulty=hard)
    bases = np.array([s.design.base_rgb for s in specs[::2]])
    assert all(s.design.kind == "plain" for s in specs)
    white = bases.mean(axis=1) > 0.8
    black = bases.mean(axis=1) < 0.2
    grey = np.abs(bases.mean(axis=1) - 0.5) < 0.1
    assert white.sum() >= 3 and black.sum() >= 3 and grey.sum() >= 2
    assert (white | black | grey).all()
    # different white designs differ only slightly
    assert np.abs(bases[white][0] - bases[white][1]).max() < 0.15


def test_sampling_is_deterministic_and_validated():
    assert sample_sock_specs(6, rng=4) == sample_sock_specs(6, rng=4)
    assert sample_sock_specs(6, rng=4) != sample_sock_specs(6, rng=5)
    with pytest.raises(ValueError, match="n_socks must be an integer >= 1"):
        sample_sock_specs(0, rng=0)
    with pytest.raises(ValueError, match="even"):
        sample_sock_specs(5, rng=0)
    with pytest.raises(ValueError, match="n_strays"):
        sample_sock_specs(4, rng=0, n_strays=5)
    with pytest.raises(ValueError, match="rng is required"):
        sample_sock_specs(4, rng=None)


def test_difficulty_knobs_validated_and_round_trip():
    from sim.world import WorldDifficulty
    with pytest.raises(ValueError, match="plain_share"):
        WorldDifficulty(plain_share=1.5)
    with pytest.raises(ValueError, match="jpeg_quality"):
        WorldDifficulty(jpeg_quality=(90, 60))
    with pytest.raises(ValueError, match="unknown WorldDifficulty knobs"):
        WorldDifficulty.from_json({"sharpness": 1})
    assert WorldDifficulty.from_json(DEFAULT_DIFFICULTY.to_json()) == DEFAULT_DIFFICULTY


def test_many_draws_never_refuse_a_mate():
    # a mate narrower than its first sock must still get a valid toe radius
    for seed in range(40):
        specs = sample_sock_specs(20, rng=seed)
        assert len(specs) == 20


def test_multipacks_are_interchangeable_pairs_of_one_product():
    from sim.world import pairing_key, right_pair
    packs = dataclasses.replace(SINGLES, multipack_share=1.0, multipack_pairs=(2, 3))
    specs = sample_sock_specs(40, rng=6, difficulty=packs)
    by_key = {}
    for s in specs:
        by_key.setdefault(pairing_key(s), []).append(s)
    sizes = sorted(len(v) for v in by_key.values())
    # packs of 2 or 3 pairs (the last may be cut short by the pool's size)
    assert all(n % 2 == 0 and n <= 6 for n in sizes) and sizes.count(2) <= 1 and max(sizes) >= 4
    for socks in by_key.values():
        assert len({s.pair_id for s in socks}) == len(socks) // 2     # still distinct pairs
        for a in socks:
            assert all(right_pair(a, b) for b in socks)
            assert not a.design.mirrored      # multipacks are never left / right designs
    a, b = next(v for v in by_key.values() if len(v) >= 4)[::2][:2]
    assert a.pair_id != b.pair_id and right_pair(a, b)
    other = next(v for k, v in by_key.items() if k != pairing_key(a))[0]
    assert not right_pair(a, other)


@pytest.mark.parametrize("size_share", [0.0, 1.0])
def test_lookalikes_share_the_pattern_not_the_colour_or_size(size_share):
    from sim.world import pairing_key, right_pair
    alike = dataclasses.replace(SINGLES, lookalike_share=1.0, lookalike_size_share=size_share,
                                plain_share=0.0)
    specs = sample_sock_specs(60, rng=9, difficulty=alike)
    firsts = specs[::2]
    assert firsts[0].design.family_id is None
    origin = {s.design.design_id: s for s in firsts if s.design.family_id is None}
    recoloured = 0
    for s in firsts[1:]:
        fam = s.design.family_id
        assert fam is not None and fam in origin and s.design.design_id != fam
        src = origin[fam]
        assert s.design.kind == src.design.kind and s.design.period_mm == src.design.period_mm
        assert s.design.stitch_wale_mm == src.design.stitch_wale_mm
        assert not right_pair(s, src) and pairing_key(s) != pairing_key(src)
        # the heel pocket's size varies only with the product's size
        ratio = s.shape.heel_size_mm / src.shape.heel_size_mm
        colour_gap = np.abs(np.subtract(s.design.base_rgb, src.design.base_rgb)).max()
        if size_share == 0.0:
            assert ratio == pytest.approx(1.0)
            recoloured += colour_gap > 0.1
        else:
            # one size up or down from an earlier product of its family (lookalike_size_step)
            earlier = [o for o in firsts if o.design.design_id < s.design.design_id
                       and fam in (o.design.family_id, o.design.design_id)]
            steps = [abs(s.shape.heel_size_mm / o.shape.heel_size_mm - 1) for o in earlier]
            assert any(0.06 - 1e-9 <= st <= 0.12 + 1e-9 for st in steps) and colour_gap < 0.06
    if size_share == 0.0:
        assert recoloured >= 0.7 * (len(firsts) - 1)


def test_resized_scales_every_length_and_keeps_the_heel_angle():
    from sim.world.specs import resized, sample_shape
    shape = sample_shape(rng=3)
    big = resized(shape, 1.1)
    assert big.width_mm == pytest.approx(1.1 * shape.width_mm)
    assert big.total_length_mm == pytest.approx(1.1 * shape.total_length_mm)
    assert big.heel_angle_rad == shape.heel_angle_rad
    with pytest.raises(ValueError, match="resize factor"):
        resized(shape, 2.0)


def test_left_right_designs_mirror_the_second_socks_print():
    from sim.world import design_colour
    lr = dataclasses.replace(SINGLES, mirrored_print_share=1.0, plain_share=0.0)
    specs = sample_sock_specs(20, rng=4, difficulty=lr)
    assert all(not a.design.mirrored and b.design.mirrored for a, b in zip(specs[::2], specs[1::2]))
    d = dataclasses.replace(specs[0].design, offset_t_mm=0.0)
    s = np.linspace(20, 200, 50)
    t = np.linspace(-30, 30, 50)
    plain, _ = design_colour(d, specs[0].shape, s, t)
    mirrored, _ = design_colour(dataclasses.replace(d, mirrored=True), specs[0].shape, s, -t)
    assert np.array_equal(plain, mirrored)


def test_wear_new_socks_and_worn_mates_that_differ():
    from sim.world import NO_WEAR
    new = sample_sock_specs(20, rng=1, difficulty=dataclasses.replace(SINGLES, worn_share=0.0))
    assert all(s.wear == NO_WEAR for s in new)
    worn_world = dataclasses.replace(SINGLES, worn_share=1.0, mate_wear_sd=0.1)
    worn = sample_sock_specs(40, rng=1, difficulty=worn_world)
    fades = np.array([[a.wear.fade, b.wear.fade] for a, b in zip(worn[::2], worn[1::2])])
    assert (fades <= worn_world.fade_max).all() and fades.mean() > 0.05
    assert (fades[:, 0] != fades[:, 1]).all()                 # worn on two feet
    # washed together: mates' wear is closer than that of socks of two different pairs
    assert np.abs(fades[:, 0] - fades[:, 1]).mean() < np.abs(fades[:-1, 0] - fades[1:, 0]).mean()
    for s in worn:
        assert s.wear.pilling == pytest.approx(s.wear.fade / worn_world.fade_max
                                               * worn_world.pilling_max)
    # stretch is applied to the shape: a stretched mate is wider on average
    st = np.array([s.wear.stretch for s in worn])
    assert 0 < st.std() < 0.05
