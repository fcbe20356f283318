"""The simulator's camera: what it renders sits where its published intrinsics say, a windowed
re-render matches the full frame, and the grippers follow a plan."""

import cv2
import numpy as np
import pytest

from primitives import Plan, Waypoint
from schemas import rosmsg
from sim.cell.bullet import BulletScene, CameraSpec
from sim.cell.rules import Rules, SockState, Table
from tests.sim.test_sim_rules import Spec, rect_looks

CAM = CameraSpec(width_px=640, height_px=480, focal_px=1000.0, height_m=1.0, noise_sigma=0.0)


def textured_rect_looks(spec, mode, inside_out):
    look = rect_looks(spec, mode, inside_out)
    rgba = np.zeros((100, 260, 4), np.uint8)
    rgba[..., 0], rgba[..., 2], rgba[..., 3] = 230, 40, 255   # a red-magenta sock, opaque
    return type(look)(outline_mm=look.outline_mm, landmarks_mm=look.landmarks_mm, rgba=rgba,
                      origin_mm=(-5.0, -50.0), px_per_mm=1.0)


@pytest.fixture
def scene_and_table():
    sock = SockState(index=0, spec=Spec(0), pair_id=0, mode="sideways", inside_out=False,
                     xy_m=np.array([-0.05, 0.03]), yaw_rad=0.4)
    table = Table([sock], looks=textured_rect_looks, view_x_m=(-0.3, 0.3), view_y_m=(-0.22, 0.22),
                  rules=Rules(), rng=np.random.default_rng(0))
    with BulletScene(camera=CAM) as scene:
        scene.sync(table)
        yield scene, table


def _sock_mask(rgb):
    return (rgb[..., 0] > 150) & (rgb[..., 1] < 100)


def test_rendered_sock_lies_where_the_published_intrinsics_project_it(scene_and_table):
    scene, table = scene_and_table
    rgb = scene.render()
    info = rosmsg.decode_camera_info(rosmsg.encode_camera_info(width_px=CAM.width_px,
                                                               height_px=CAM.height_px, k=CAM.k))
    k = info.k
    outline = table.outline_m(table.socks[0])
    # straight-down camera at height h: u = fx x / h + cx, v = -fy y / h + cy
    px = np.column_stack([k[0, 0] * outline[:, 0] / CAM.height_m + k[0, 2],
                          -k[1, 1] * outline[:, 1] / CAM.height_m + k[1, 2]])
    expected = np.zeros(rgb.shape[:2], np.uint8)
    cv2.fillPoly(expected, [np.round(px * 16).astype(np.int32)], 1, shift=4)
    got = _sock_mask(rgb)
    iou = (got & expected.astype(bool)).sum() / (got | expected.astype(bool)).sum()
    assert iou > 0.97, iou


def test_frames_round_trip_through_the_daemon_codec(scene_and_table):
    scene, _ = scene_and_table
    rgb = scene.render()
    frame = rosmsg.decode_image(rosmsg.encode_image(rgb, stamp_ns=5, frame_id="top"))
    assert frame.rgb.shape == (CAM.height_px, CAM.width_px, 3)
    np.testing.assert_array_equal(frame.rgb, rgb)


def test_windowed_rerender_matches_a_full_render(scene_and_table):
    scene, table = scene_and_table
    scene.render()
    table.socks[0].xy_m = table.socks[0].xy_m + np.array([0.06, -0.02])
    table.socks[0].version += 1
    scene.sync(table)
    partial = scene.render()
    full = scene.render(full=True)
    # same geometry: the sock masks agree; texel rounding may differ elsewhere
    a, b = _sock_mask(partial), _sock_mask(full)
    assert (a ^ b).sum() <= 0.01 * b.sum()


def test_grippers_follow_the_waypoints(scene_and_table):
    scene, _ = scene_and_table
    wps = (Waypoint("left", (-0.1, 0.0, 0.10), 0.0, "open", "pre_grasp"),
           Waypoint("left", (-0.1, 0.0, 0.01), 0.0, "open", "descend"),
           Waypoint("left", (-0.1, 0.0, 0.01), 0.0, "closed", "grasp"),
           Waypoint("left", (0.1, 0.1, 0.20), 1.0, "closed", "lift"),
           Waypoint("left", (0.1, 0.1, 0.20), 1.0, "open", "release"))
    motion = scene.execute(Plan("flip", (0,), wps))
    np.testing.assert_allclose(motion["points"]["grasp"], (-0.1, 0.0), atol=0.01)
    np.testing.assert_allclose(motion["points"]["lift"], (0.1, 0.1), atol=0.01)
    assert motion["max_tracking_error_m"] < 0.02
    assert motion["sim_s"] > 0.5
    # back home and out of the camera's view afterwards
    tip = scene.gripper_tip_xyz_m("left")
    np.testing.assert_allclose(tip, scene.home_xyz_m("left"), atol=0.02)
