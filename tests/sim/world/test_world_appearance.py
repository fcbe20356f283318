"""Sock world appearance: inside and outside micro-textures differ measurably (LBP), same side stays
close; design layer golden values; the outside texture is plausible against real knit close-ups."""


import cv2
import numpy as np
import pytest
from skimage.feature import local_binary_pattern

from daemon.training.real_data import real_socks_path
from sim.world import Design, render_sock, sample_sock_specs
from sim.world.appearance import body_patches, design_colour, hash01, knit_stitches, purl_bumps, soft_clip
from sim.world.specs import SockShape

REAL_KNIT = real_socks_path("knit")
SHAPE = SockShape(leg_length_mm=120.0, foot_length_mm=160.0, width_mm=90.0,
                  heel_angle_rad=np.deg2rad(115.0), heel_size_mm=45.0, toe_radius_mm=35.0,
                  cuff_length_mm=30.0, toe_length_mm=40.0)


def lbp_hist(gray):
    codes = local_binary_pattern(gray, 8, 1, method="uniform").astype(int)
    h = np.bincount(codes.ravel(), minlength=10).astype(float)
    return h / h.sum()


def chi2(a, b):
    return 0.5 * float(np.sum((a - b) ** 2 / (a + b + 1e-12)))


def patches(spec, *, inside_out, px_per_mm, size_mm=24.0):
    """Two grey close-ups of one sock's body: mid-leg and mid-foot (flat, heel up)."""
    return [cv2.cvtColor(p, cv2.COLOR_RGB2GRAY)
            for p in body_patches(spec, inside=inside_out, px_per_mm=px_per_mm, size_mm=size_mm)]


def test_rendered_sock_inside_and_outside_differ_in_the_full_render():
    spec = sample_sock_specs(2, rng=7)[0]
    hists = {}
    for inside_out in (False, True):
        sock = render_sock(spec, mode="heel_up", inside_out=inside_out, px_per_mm=3.0, deform=None, rng=0)
        gray = cv2.cvtColor(sock.rgb, cv2.COLOR_RGB2GRAY)
        sh = spec.shape
        got = []
        for x_mm in ((sh.cuff_length_mm + sh.leg_length_mm) / 2,
                     sh.leg_length_mm + sh.heel_size_mm + 0.4 * sh.foot_length_mm):
            cx, cy = sock.pose.to_image(np.array([[x_mm, 0.0]]))[0].astype(int)
            got.append(lbp_hist(gray[cy - 36:cy + 36, cx - 36:cx + 36]))
        hists[inside_out] = got
    assert chi2(hists[False][0], hists[True][0]) > 3 * chi2(hists[False][0], hists[False][1])


def test_design_colour_golden_stripes():
    d = Design(design_id=0, kind="stripes", base_rgb=(0.1, 0.2, 0.3), accent_rgb=((0.9, 0.0, 0.0),),
               period_mm=10.0, size_mm=4.0)
    s = np.array([0.0, 3.9, 4.1, 9.9, 10.5])
    rgb, slot = design_colour(d, SHAPE, s, np.zeros(5))
    assert slot.tolist() == [1, 1, 0, 0, 1]
    np.testing.assert_allclose(rgb[2], [0.1, 0.2, 0.3], atol=1e-6)
    np.testing.assert_allclose(rgb[0], [0.9, 0.0, 0.0], atol=1e-6)


def test_design_contrasting_parts_override():
    d = Design(design_id=0, kind="plain", base_rgb=(0.5, 0.5, 0.5), cuff_rgb=(0.0, 0.0, 1.0))
    rgb, slot = design_colour(d, SHAPE, np.array([5.0, 50.0]), np.zeros(2), part=np.array([2, 1], np.uint8))
    np.testing.assert_allclose(rgb, [[0, 0, 1], [0.5, 0.5, 0.5]], atol=1e-6)
    assert slot.tolist() == [-1, 0]


def test_design_logo_golden():
    d = Design(design_id=0, kind="plain", base_rgb=(0.9, 0.9, 0.9), logo_rgb=(0.0, 0.0, 0.5),
               logo_s_mm=40.0, logo_t_mm=10.0, logo_size_mm=8.0, offset_s_mm=2.0)
    rgb, slot = design_colour(d, SHAPE, np.array([38.0, 42.0, 38.0]), np.array([10.0, 10.0, 14.5]))
    assert slot.tolist() == [1, 0, 0]     # the offset moves the logo to s = 38 mm on the sock
    np.testing.assert_allclose(rgb[0], [0.0, 0.0, 0.5], atol=1e-6)


def test_bad_design_raises():
    with pytest.raises(ValueError, match="kind"):
        Design(design_id=0, kind="tartan", base_rgb=(0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="accent"):
        Design(design_id=0, kind="stripes", base_rgb=(0.5, 0.5, 0.5))


def test_knit_and_purl_are_periodic_per_stitch():
    u = np.linspace(0, 1, 37)[:, None] + np.zeros((1, 29))
    v = np.linspace(0, 1, 29)[None, :] + np.zeros((37, 1))
    np.testing.assert_allclose(knit_stitches(u + 3, v + 5), knit_stitches(u, v), atol=1e-4)
    # purl bumps are staggered: shifted by one row they move half a stitch across
    np.testing.assert_allclose(purl_bumps(u + 0.5, v + 1), purl_bumps(u, v), atol=1e-4)
    # a knit stitch is a V: its legs are near the centre at the foot and near the sides at the top
    foot = knit_stitches(np.array([0.5, 0.1]), np.array([0.05, 0.05]))
    top = knit_stitches(np.array([0.5, 0.1]), np.array([0.95, 0.95]))
    assert foot[0] > foot[1] and top[1] > top[0]


def test_hash_and_soft_clip():
    a = np.arange(1000)
    h = hash01(a, 3, 7)
    assert h.min() >= 0 and h.max() < 1 and abs(h.mean() - 0.5) < 0.05
    np.testing.assert_array_equal(h, hash01(a, 3, 7))
    assert not np.array_equal(h, hash01(a, 3, 8))
    y = soft_clip(np.array([-0.2, 0.5, 0.8, 1.0, 3.0]))
    assert y[0] == 0 and y[1] == 0.5 and np.all(np.diff(y[1:]) > 0) and y[-1] <= 1.0


@pytest.mark.parametrize("px_per_mm", [3.0, 8.0])
def test_inside_and_outside_lbp_differ_while_same_side_stays_close(px_per_mm):
    specs = sample_sock_specs(8, rng=11)
    for spec in specs[::2]:
        out_a, out_b = (lbp_hist(p) for p in patches(spec, inside_out=False, px_per_mm=px_per_mm))
        in_a, in_b = (lbp_hist(p) for p in patches(spec, inside_out=True, px_per_mm=px_per_mm))
        same_out = chi2(out_a, out_b)
        same_in = chi2(in_a, in_b)
        across = chi2(out_a, in_a)
        assert across > 3 * same_out, (spec.design.kind, across, same_out)
        assert across > 2 * same_in, (spec.design.kind, across, same_in)
        assert across > 0.01


def test_contrast_knob_zero_removes_the_texture_cue():
    import dataclasses

    from sim.world import DEFAULT_DIFFICULTY
    spec = sample_sock_specs(2, rng=3)[0]
    flat = dataclasses.replace(DEFAULT_DIFFICULTY, inside_outside_contrast=0.0, inside_dullness=0.0,
                               inside_fuzz_mm=0.0, inside_fuzz_factor=1.0)
    a = render_sock(spec, mode="heel_up", inside_out=False, px_per_mm=4.0, deform=None, rng=0,
                    difficulty=flat)
    b = render_sock(spec, mode="heel_up", inside_out=True, px_per_mm=4.0, deform=None, rng=0,
                    difficulty=flat)
    body = (a.labels == 1)
    ga = cv2.cvtColor(a.rgb, cv2.COLOR_RGB2GRAY)
    gb = cv2.cvtColor(b.rgb, cv2.COLOR_RGB2GRAY)
    assert np.abs(ga[body].astype(float) - gb[body]).mean() < 6.0


def test_outside_texture_is_plausible_against_real_knit():
    files = sorted(REAL_KNIT.glob("knit-*.png"))
    if not files:
        pytest.skip(f"real knit close-ups not found in {REAL_KNIT}")
    real = [lbp_hist(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)) for f in files]
    real_spread = np.mean([chi2(a, b) for i, a in enumerate(real) for b in real[i + 1:]])
    specs = sample_sock_specs(6, rng=2)
    # the close-ups show ~1.5 mm stitches at roughly 10 px/mm
    to_real_out, to_real_in = [], []
    for spec in specs[::2]:
        out = lbp_hist(patches(spec, inside_out=False, px_per_mm=10.0)[0])
        ins = lbp_hist(patches(spec, inside_out=True, px_per_mm=10.0)[0])
        to_real_out.append(np.mean([chi2(out, r) for r in real]))
        to_real_in.append(np.mean([chi2(ins, r) for r in real]))
    assert np.mean(to_real_out) < 2.0 * real_spread
    assert np.mean(to_real_out) < np.mean(to_real_in)


def test_wear_fades_thins_and_pills_only_the_outside():
    from sim.world.appearance import apply_wear
    from sim.world.specs import NO_WEAR, SockWear
    n = 4000
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 200, n).astype(np.float32)
    t = rng.uniform(-40, 40, n).astype(np.float32)
    rgb = np.tile(np.array([[0.1, 0.15, 0.6]], np.float32), (n, 1))      # a saturated dark blue
    tex = (1.0 + 0.3 * np.sin(s * 7)).astype(np.float32)
    inside = np.zeros(n, bool)
    inside[: n // 2] = True
    rubbed = np.ones(n, np.float32)
    same = apply_wear(NO_WEAR, rgb, tex, s_mm=s, t_mm=t, rubbed=rubbed, inside=inside, texture_seed=1)
    assert np.array_equal(same[0], rgb) and np.array_equal(same[1], tex)
    faded, _ = apply_wear(SockWear(fade=0.5), rgb, tex, s_mm=s, t_mm=t, rubbed=rubbed,
                          inside=inside, texture_seed=1)
    assert faded[:, 2].max() < 0.6 and faded[:, 0].min() > 0.1          # duller and lighter
    assert np.ptp(faded[0]) < np.ptp(rgb[0])                             # less saturated
    _, thin_tex = apply_wear(SockWear(thinning=1.0), rgb, tex, s_mm=s, t_mm=t, rubbed=rubbed,
                             inside=inside, texture_seed=1)
    assert thin_tex.std() < 0.5 * tex.std()                              # flattened stitches
    pilled, pill_tex = apply_wear(SockWear(pilling=1.0), rgb, tex, s_mm=s, t_mm=t, rubbed=rubbed,
                                  inside=inside, texture_seed=1)
    changed = np.abs(pilled - rgb).max(axis=1) > 1e-6
    assert not changed[inside].any() and 0.05 < changed[~inside].mean() < 0.6
    again = apply_wear(SockWear(pilling=1.0), rgb, tex, s_mm=s, t_mm=t, rubbed=rubbed,
                       inside=inside, texture_seed=1)[0]
    assert np.array_equal(again, pilled)                                 # pills sit still
    other = apply_wear(SockWear(pilling=1.0), rgb, tex, s_mm=s, t_mm=t, rubbed=rubbed,
                       inside=inside, texture_seed=2)[0]
    assert not np.array_equal(other, pilled)                             # each sock its own
