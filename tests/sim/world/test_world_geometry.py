"""Sock world geometry: validation, modes, landmarks inside the mask, deformation, texture frame."""

import dataclasses

import numpy as np
import pytest

from sim.world import (
    MODES,
    SmoothDeformation,
    SockPose,
    SockShape,
    layout_mode,
    plane_to_material,
    render_sock,
    sample_sock_specs,
    sock_texture,
)
from sim.world.geometry import frame_extent_mm, landmarks_mm
from sim.world.render import frame_outline_mm

SHAPE = SockShape(leg_length_mm=120.0, foot_length_mm=160.0, width_mm=90.0,
                  heel_angle_rad=np.deg2rad(115.0), heel_size_mm=45.0, toe_radius_mm=35.0,
                  cuff_length_mm=30.0, toe_length_mm=40.0)


@pytest.mark.parametrize("field, value", [("leg_length_mm", -10.0), ("width_mm", 0.0),
                                          ("heel_size_mm", -1.0), ("toe_radius_mm", -5.0),
                                          ("foot_length_mm", float("nan"))])
def test_negative_or_zero_sizes_raise(field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(SHAPE, **{field: value})


def test_inconsistent_sizes_raise():
    with pytest.raises(ValueError, match="toe_radius_mm"):
        dataclasses.replace(SHAPE, toe_radius_mm=50.0)      # more than half the width
    with pytest.raises(ValueError, match="heel_angle_rad"):
        dataclasses.replace(SHAPE, heel_angle_rad=1.0)
    with pytest.raises(ValueError, match="cuff_length_mm"):
        dataclasses.replace(SHAPE, cuff_length_mm=130.0)


def test_unknown_mode_raises():
    with pytest.raises(ValueError, match="unknown sock mode 'upside_down'"):
        layout_mode(SHAPE, "upside_down")
    spec = sample_sock_specs(2, rng=0)[0]
    with pytest.raises(ValueError, match="unknown sock mode"):
        render_sock(spec, mode="folded", inside_out=False, px_per_mm=2.0, rng=0)
    with pytest.raises(ValueError, match="px_per_mm"):
        render_sock(spec, mode="sideways", inside_out=False, px_per_mm=-1.0, rng=0)


def test_straight_tube_golden_points():
    lay = layout_mode(SHAPE, "heel_up")
    # on the axis: inside along the whole length; beyond the toe tip and before the opening: not
    x = np.array([0.5, 100.0, 324.5, 325.5, -0.5, 100.0, 50.0])
    y = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 45.5, 44.5])
    m = plane_to_material(lay, x, y)
    assert m.valid.tolist() == [True, True, True, False, False, False, True]
    np.testing.assert_allclose(m.s, x)
    # the toe's corner is rounded: (total - 1 mm, width/2 - 1 mm) lies off the sock
    total = SHAPE.total_length_mm
    assert not plane_to_material(lay, np.array([total - 1.0]), np.array([44.0])).valid[0]


def test_sideways_heel_sector_is_continuous_with_leg_and_foot():
    lay = layout_mode(SHAPE, "sideways")
    # points just either side of the leg's end edge and the foot's start edge map to nearby s
    pivot = lay.pivot_mm
    eps = 1e-3
    leg_side = plane_to_material(lay, np.array([pivot[0] - eps]), np.array([pivot[1] - 30.0]))
    heel_side = plane_to_material(lay, np.array([pivot[0] + eps]), np.array([pivot[1] - 30.0]))
    assert leg_side.valid[0] and heel_side.valid[0]
    assert abs(leg_side.s[0] - heel_side.s[0]) < 0.01
    assert abs(leg_side.t[0] - heel_side.t[0]) < 0.01


@pytest.mark.parametrize("mode", MODES)
def test_landmarks_lie_on_the_sock_in_the_frame(mode):
    lay = layout_mode(SHAPE, mode)
    for name, mark in landmarks_mm(lay).items():
        x, y = mark["mm"]
        assert plane_to_material(lay, np.array([x]), np.array([y])).valid[0], (mode, name)
    x0, y0, x1, y1 = frame_extent_mm(lay)
    outline = frame_outline_mm(lay)
    assert outline[:, 0].min() >= x0 and outline[:, 0].max() <= x1
    assert outline[:, 1].min() >= y0 and outline[:, 1].max() <= y1


def test_bunched_shows_about_half_its_other_face():
    lay = layout_mode(SHAPE, "bunched", bunched_inside_share=0.5)
    x0, y0, x1, y1 = frame_extent_mm(lay)
    gx, gy = np.meshgrid(np.arange(x0, x1, 1.0), np.arange(y0, y1, 1.0))
    m = plane_to_material(lay, gx, gy)
    share = m.flipped[m.valid].mean()
    # a third of the tube is rolled back over the next third: half of what shows is the other face
    assert 0.42 < share < 0.6


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("inside_out", [False, True])
def test_rendered_landmarks_inside_mask(mode, inside_out):
    specs = sample_sock_specs(4, rng=5)
    rng = np.random.default_rng(3)
    for spec in specs:
        sock = render_sock(spec, mode=mode, inside_out=inside_out, px_per_mm=1.5,
                           rotation_rad=float(rng.uniform(-np.pi, np.pi)),
                           reflect=bool(rng.random() < 0.5), rng=rng)
        for name, p in sock.landmarks_px.items():
            i, j = int(round(p[1])), int(round(p[0]))
            assert sock.alpha[i, j], (spec.sock_id, mode, name)
        assert set(np.unique(sock.labels[sock.alpha])) <= {1, 2, 3, 4}
        assert (sock.labels[~sock.alpha] == 0).all() and (sock.side[~sock.alpha] == 0).all()


def test_side_map_follows_inside_out_and_bunching():
    spec = sample_sock_specs(2, rng=1)[0]
    flat_out = render_sock(spec, mode="heel_up", inside_out=False, px_per_mm=1.0, rng=0)
    flat_in = render_sock(spec, mode="heel_up", inside_out=True, px_per_mm=1.0, rng=0)
    assert set(np.unique(flat_out.side[flat_out.alpha])) == {1}
    assert set(np.unique(flat_in.side[flat_in.alpha])) == {2}
    bunched = render_sock(spec, mode="bunched", inside_out=False, px_per_mm=1.0, rng=0)
    sides, counts = np.unique(bunched.side[bunched.alpha], return_counts=True)
    assert sides.tolist() == [1, 2] and counts.min() > 0.2 * counts.sum()


def test_deformation_inverse_and_pose_round_trip():
    rng = np.random.default_rng(0)
    d = SmoothDeformation.random(rng=rng, amplitude_mm=8.0)
    pose = SockPose(px_per_mm=2.5, rotation_rad=0.8, reflect=True, deformation=d, origin_px=(300.0, 200.0))
    pts = rng.uniform(-100, 300, (50, 2))
    img = pose.to_image(pts)
    back = np.stack(pose.to_frame(img[:, 0], img[:, 1]), axis=1)
    np.testing.assert_allclose(back, pts, atol=0.05)
    # rotation is counter-clockwise as seen: +x of the frame turns towards the image's top
    up = SockPose(px_per_mm=1.0, rotation_rad=np.pi / 2).to_image(np.array([[10.0, 0.0]]))[0]
    np.testing.assert_allclose(up, [0.0, -10.0], atol=1e-9)


def test_reflection_and_rotation_preserve_area():
    spec = sample_sock_specs(2, rng=4)[0]
    base = render_sock(spec, mode="sideways", inside_out=False, px_per_mm=2.0, deform=None, rng=0)
    turned = render_sock(spec, mode="sideways", inside_out=False, px_per_mm=2.0, deform=None, rng=0,
                         rotation_rad=1.1, reflect=True)
    assert abs(int(turned.alpha.sum()) - int(base.alpha.sum())) < 0.01 * base.alpha.sum()


def test_sock_texture_frame_matches_outline_and_landmarks():
    spec = sample_sock_specs(2, rng=2)[0]
    tex = sock_texture(spec, mode="sideways", inside_out=False, px_per_mm=2.0)
    assert tex.rgba.dtype == np.uint8 and tex.rgba.shape[2] == 4
    h, w = tex.rgba.shape[:2]
    for name, p in tex.landmarks_mm.items():
        uv = tex.uv_of(p[None])[0]
        j, i = int(uv[0] * w), int(uv[1] * h)
        assert tex.rgba[i, j, 3] == 255, name
    # the outline polygon's vertices sit on the texture's alpha edge (within 2 px)
    uv = tex.uv_of(tex.outline_mm)
    ij = np.stack([uv[:, 1] * h, uv[:, 0] * w], axis=1).astype(int)
    alpha = tex.rgba[:, :, 3] > 0
    near = [alpha[max(i - 2, 0):i + 3, max(j - 2, 0):j + 3].any() for i, j in ij]
    assert all(near)
