"""The pybullet PR2 stand-in: table with a green cloth, two PR2 grippers, a dowel, the paired bin,
textured sock meshes and the overhead camera (TinyRenderer).

One pybullet DIRECT client per :class:`BulletScene`; every call passes ``physicsClientId``.
Socks are static textured meshes (cloth physics is not modelled): after an outcome the ground
truth (:mod:`sim.cell.rules`) says where a sock lies in which state and the scene re-meshes it.
The grippers are real multibodies moved by fixed constraints along straight lines at a set speed,
their finger joints driven by position motors, so a plan's motion takes simulated time.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from primitives import DEFAULT_WORKSPACE, Plan, Workspace
from schemas import camera as camera_defaults
from sim.cell.mesh import triangulate_polygon
from sim.cell.rules import SockLook, SockState, Table, frame_to_table

#: PR2 gripper: distance from the URDF base origin to between the fingertips, along its x axis
GRIPPER_TIP_OFFSET_M = 0.30
FINGER_OPEN_RAD = 0.50
FINGER_CLOSED_RAD = 0.0
FINGER_JOINTS = (0, 2)
TABLE_HALF_EXTENTS_M = (0.90, 0.65)
CLOTH_GREEN_RGB = (52, 122, 64)
PHYSICS_DT_S = 1.0 / 240.0


@dataclass(frozen=True)
class CameraSpec:
    """An overhead pinhole camera looking straight down from ``height_m`` over the table origin."""

    width_px: int = camera_defaults.TOP_WIDTH_PX
    height_px: int = camera_defaults.TOP_HEIGHT_PX
    focal_px: float = camera_defaults.TOP_FOCAL_PX
    height_m: float = camera_defaults.TOP_HEIGHT_M
    #: std of the additive sensor noise (grey levels)
    noise_sigma: float = 2.0

    def __post_init__(self) -> None:
        if self.width_px < 16 or self.height_px < 16:
            raise ValueError(f"camera needs at least 16x16 px, got {self.width_px}x{self.height_px}")
        if not (self.focal_px > 0 and self.height_m > 0.2):
            raise ValueError(f"camera needs focal_px > 0 and height_m > 0.2, got {self.focal_px}, "
                             f"{self.height_m}")

    @property
    def k(self) -> np.ndarray:
        return camera_defaults.top_intrinsics(width_px=self.width_px, height_px=self.height_px,
                                              focal_px=self.focal_px)

    @property
    def px_per_mm(self) -> float:
        return self.focal_px / (1000.0 * self.height_m)

    def view_half_extents_m(self) -> tuple[float, float]:
        """Half width and half height of the table area the camera sees (at z = 0)."""
        return (self.width_px / 2 / self.focal_px * self.height_m,
                self.height_px / 2 / self.focal_px * self.height_m)


def _cloth_texture(rng: np.random.Generator, *, texel_mm: float = 1.0) -> np.ndarray:
    """A green tablecloth over the whole table top: weave noise and low-frequency mottling, one
    texel per ``texel_mm`` (finer than the camera's 0.5 mm pixels would need, coarser is blocky)."""
    w = int(round(2 * TABLE_HALF_EXTENTS_M[0] * 1000 / texel_mm))
    h = int(round(2 * TABLE_HALF_EXTENTS_M[1] * 1000 / texel_mm))
    fine = rng.normal(0, 5, (h, w, 1)).astype(np.float32)
    coarse = cv2.resize(rng.normal(0, 5, (13, 18)).astype(np.float32), (w, h),
                        interpolation=cv2.INTER_CUBIC)[..., None]
    weave = (3 * np.sin(np.arange(w) * math.pi / 2)[None, :] * np.sin(np.arange(h) * math.pi / 2)[:, None])
    rgb = np.asarray(CLOTH_GREEN_RGB, np.float32) + fine + coarse + weave[..., None]
    return np.clip(rgb, 0, 255).astype(np.uint8)


class BulletScene:
    """The simulated work cell.

    Parameters
    ----------
    camera : the overhead camera
    workspace : fixtures (dowel, bin) and heights shared with the planner
    seed : randomness of the cloth texture and the sensor noise
    arm_speed_m_s : gripper speed along each straight segment
    """

    def __init__(self, *, camera: CameraSpec = CameraSpec(), workspace: Workspace = DEFAULT_WORKSPACE,
                 seed: int = 0, arm_speed_m_s: float = 0.5):
        import pybullet
        import pybullet_data

        self.p = pybullet
        self.camera = camera
        self.workspace = workspace
        self.arm_speed_m_s = float(arm_speed_m_s)
        self.rng = np.random.default_rng(seed)
        self._tmp = tempfile.TemporaryDirectory(prefix="sockd-sim-")
        self.cid = pybullet.connect(pybullet.DIRECT)
        self.sim_time_s = 0.0
        self._sock_bodies: dict[int, tuple[int, int, tuple]] = {}  # index -> (body, version, box)
        self._textures: dict[tuple, int] = {}
        self._clean: np.ndarray | None = None   # last noise-free frame
        self._dirty: list[tuple[int, int, int, int]] = []  # pixel boxes changed since then
        try:
            self._build(pybullet_data.getDataPath())
        except Exception:
            self.close()
            raise

    # ---- construction ---------------------------------------------------------------------
    def _call(self, fn, *args, **kwargs):
        return fn(*args, physicsClientId=self.cid, **kwargs)

    def _texture_id(self, key, rgb_or_rgba: np.ndarray) -> int:
        if key not in self._textures:
            path = Path(self._tmp.name) / f"tex_{len(self._textures)}.png"
            img = rgb_or_rgba[..., :3][..., ::-1]
            if not cv2.imwrite(str(path), np.ascontiguousarray(img)):
                raise OSError(f"cannot write the texture {path}")
            self._textures[key] = self._call(self.p.loadTexture, str(path))
        return self._textures[key]

    def _build(self, data_path: str) -> None:
        p = self.p
        self._call(p.setGravity, 0, 0, -9.81)
        self._call(p.setTimeStep, PHYSICS_DT_S)
        hx, hy = TABLE_HALF_EXTENTS_M
        table_vs = self._call(p.createVisualShape, p.GEOM_BOX, halfExtents=[hx, hy, 0.02],
                              rgbaColor=[1, 1, 1, 1])
        self.table = self._call(p.createMultiBody, 0, -1, table_vs, [0, 0, -0.02])
        cloth = self._texture_id("cloth", _cloth_texture(self.rng))
        self._call(p.changeVisualShape, self.table, -1, textureUniqueId=cloth)
        dx, dy, dz = self.workspace.dowel_top_xyz_m
        dowel_vs = self._call(p.createVisualShape, p.GEOM_CYLINDER, radius=0.02, length=dz,
                              rgbaColor=[0.7, 0.55, 0.35, 1])
        self.dowel = self._call(p.createMultiBody, 0, -1, dowel_vs, [dx, dy, dz / 2])
        bx, by, bz = self.workspace.paired_bin_xyz_m
        self.bin_parts = []
        for ox, oy, sx, sy in ((0, 0, 0.08, 0.10), (-0.08, 0, 0.004, 0.10), (0.08, 0, 0.004, 0.10),
                               (0, -0.10, 0.08, 0.004), (0, 0.10, 0.08, 0.004)):
            h = 0.003 if (ox, oy) == (0, 0) else 0.05
            vs = self._call(p.createVisualShape, p.GEOM_BOX, halfExtents=[sx, sy, h],
                            rgbaColor=[0.35, 0.35, 0.4, 1])
            self.bin_parts.append(self._call(p.createMultiBody, 0, -1, vs, [bx + ox, by + oy, bz + h]))
        urdf = os.path.join(data_path, "pr2_gripper.urdf")
        self.grippers, self.constraints, self.targets = {}, {}, {}
        for arm, side in (("left", -1.0), ("right", 1.0)):
            home = self.home_xyz_m(arm)
            pos, orn = self._base_pose(home, 0.0)
            body = self._call(p.loadURDF, urdf, pos, orn)
            self.grippers[arm] = body
            self.constraints[arm] = self._call(p.createConstraint, body, -1, -1, -1, p.JOINT_FIXED,
                                               [0, 0, 0], [0, 0, 0], pos, childFrameOrientation=orn)
            self.targets[arm] = (np.asarray(home, dtype=np.float64), 0.0, "open")
            self._fingers(arm, "open")
        # the two arms never touch: a real PR2 plans around its other arm, and a gripper knocked
        # off its path by the other one would grasp somewhere the plan never said
        left, right = self.grippers["left"], self.grippers["right"]
        n_left = self._call(p.getNumJoints, left)
        n_right = self._call(p.getNumJoints, right)
        for a in range(-1, n_left):
            for b in range(-1, n_right):
                self._call(p.setCollisionFilterPair, left, right, a, b, 0)

    def home_xyz_m(self, arm: str) -> tuple[float, float, float]:
        """Where an arm waits, outside the camera's view."""
        side = -1.0 if arm == "left" else 1.0
        return (side * 0.85, -0.60, 0.45)

    def _base_pose(self, tip_xyz, yaw_rad):
        """URDF base pose that puts the fingertips at ``tip_xyz`` pointing down, heading ``yaw``."""
        orn = self.p.getQuaternionFromEuler([0.0, math.pi / 2, yaw_rad])
        pos = [float(tip_xyz[0]), float(tip_xyz[1]), float(tip_xyz[2]) + GRIPPER_TIP_OFFSET_M]
        return pos, orn

    def _fingers(self, arm: str, state: str) -> None:
        target = FINGER_OPEN_RAD if state == "open" else FINGER_CLOSED_RAD
        for j in FINGER_JOINTS:
            self._call(self.p.setJointMotorControl2, self.grippers[arm], j, self.p.POSITION_CONTROL,
                       targetPosition=target, force=5.0)

    # ---- socks ----------------------------------------------------------------------------
    def sync(self, table: Table) -> int:
        """Re-mesh the socks whose state changed; remove binned socks from the table. Returns the
        number of meshes rebuilt."""
        rebuilt = 0
        for sock in table.socks:
            have = self._sock_bodies.get(sock.index)
            if sock.place != "table":
                if have is not None:
                    self._call(self.p.removeBody, have[0])
                    self._dirty.append(have[2])
                    del self._sock_bodies[sock.index]
                continue
            if have is not None and have[1] == sock.version:
                continue
            if have is not None:
                self._call(self.p.removeBody, have[0])
                self._dirty.append(have[2])
            look = table.look(sock)
            body = self._sock_mesh(sock, look, layer=len(self._sock_bodies))
            box = self.pixel_box(frame_to_table(look.outline_mm, sock.xy_m, sock.yaw_rad))
            self._sock_bodies[sock.index] = (body, sock.version, box)
            self._dirty.append(box)
            rebuilt += 1
        return rebuilt

    def table_to_pixel(self, points_m: np.ndarray) -> np.ndarray:
        """Image pixels ``(N, 2)`` of table points ``(N, 2)`` (z = 0) seen by the camera."""
        k = self.camera.k
        pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
        return np.column_stack([k[0, 0] * pts[:, 0] / self.camera.height_m + k[0, 2],
                                -k[1, 1] * pts[:, 1] / self.camera.height_m + k[1, 2]])

    def pixel_box(self, points_m: np.ndarray, *, margin_px: int = 6) -> tuple[int, int, int, int]:
        """``(x0, y0, x1, y1)`` (x1, y1 exclusive) around table points, clipped to the image."""
        px = self.table_to_pixel(points_m)
        w, h = self.camera.width_px, self.camera.height_px
        x0, y0 = np.floor(px.min(axis=0)).astype(int) - margin_px
        x1, y1 = np.ceil(px.max(axis=0)).astype(int) + margin_px + 1
        return (int(np.clip(x0, 0, w)), int(np.clip(y0, 0, h)), int(np.clip(x1, 0, w)),
                int(np.clip(y1, 0, h)))

    def _sock_mesh(self, sock: SockState, look: SockLook, *, layer: int) -> int:
        if look.rgba is None:
            raise ValueError(f"sock {sock.index} has no texture to render")
        outline_m = frame_to_table(look.outline_mm, sock.xy_m, sock.yaw_rad)
        tris = triangulate_polygon(outline_m)
        # later socks lie a little higher, so overlaps render the top one (no z-fighting)
        z = 0.0008 + 0.0003 * (sock.version % 20) + 0.00002 * layer
        vertices = np.column_stack([outline_m, np.full(len(outline_m), z)])
        h, w = look.rgba.shape[:2]
        px = (look.outline_mm - np.asarray(look.origin_mm)) * look.px_per_mm
        # TinyRenderer samples row 0 of the image at v = 1 (bottom-up textures)
        uvs = np.column_stack([(px[:, 0] + 0.5) / w, 1.0 - (px[:, 1] + 0.5) / h])
        vs = self._call(self.p.createVisualShape, self.p.GEOM_MESH,
                        vertices=vertices.tolist(), indices=tris.reshape(-1).tolist(),
                        uvs=uvs.tolist(), normals=[[0.0, 0.0, 1.0]] * len(vertices))
        body = self._call(self.p.createMultiBody, 0, -1, vs, [0, 0, 0])
        tex = self._texture_id((sock.index, sock.mode, sock.inside_out), _bleed(look.rgba))
        self._call(self.p.changeVisualShape, body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1])
        return body

    # ---- camera ---------------------------------------------------------------------------
    def render_window(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """Render only the pixels ``box = (x0, y0, x1, y1)`` of the full camera image.

        An off-centre frustum through exactly that window gives the same pixels as the full
        render, at a fraction of TinyRenderer's cost (it pays per pixel).
        """
        cam = self.camera
        x0, y0, x1, y1 = box
        if not (0 <= x0 < x1 <= cam.width_px and 0 <= y0 < y1 <= cam.height_px):
            raise ValueError(f"window {box} is not inside the {cam.width_px}x{cam.height_px} image")
        near, far = 0.05, cam.height_m + 1.0
        f = cam.focal_px
        # frustum edges at the near plane, pixel edges at integers (pixel i spans [i, i + 1))
        left, right = near * (x0 - cam.width_px / 2) / f, near * (x1 - cam.width_px / 2) / f
        top, bottom = near * (cam.height_px / 2 - y0) / f, near * (cam.height_px / 2 - y1) / f
        proj = self._call(self.p.computeProjectionMatrix, left, right, bottom, top, near, far)
        view = self._call(self.p.computeViewMatrix, [0, 0, cam.height_m], [0, 0, 0], [0, 1, 0])
        w, h = x1 - x0, y1 - y0
        _, _, rgba, _, _ = self._call(self.p.getCameraImage, w, h, view, proj,
                                      renderer=self.p.ER_TINY_RENDERER, shadow=0,
                                      flags=self.p.ER_NO_SEGMENTATION_MASK,
                                      lightAmbientCoeff=1.0, lightDiffuseCoeff=0.0,
                                      lightSpecularCoeff=0.0)
        return np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[..., :3]

    def render(self, *, full: bool = False) -> np.ndarray:
        """The overhead camera's image, ``(H, W, 3) uint8`` RGB, intrinsics :attr:`CameraSpec.k`.

        Only the windows around socks that changed since the last call are re-rendered (the arms
        are parked out of view whenever the executive looks); ``full=True`` renders everything.
        """
        cam = self.camera
        if full or self._clean is None:
            self._clean = self.render_window((0, 0, cam.width_px, cam.height_px)).copy()
        else:
            for x0, y0, x1, y1 in _merge_boxes(self._dirty):
                if x1 > x0 and y1 > y0:
                    self._clean[y0:y1, x0:x1] = self.render_window((x0, y0, x1, y1))
        self._dirty.clear()
        rgb = self._clean
        if cam.noise_sigma > 0:
            # one noise field drawn once, shifted by a random offset each frame (drawing 15 M
            # normals per frame costs ~1 s here)
            pad = 64
            h, w = rgb.shape[:2]
            if getattr(self, "_noise", None) is None or self._noise.shape != (h + pad, w + pad, 3):
                self._noise = np.round(self.rng.normal(0.0, cam.noise_sigma, (h + pad, w + pad, 3))
                                       ).astype(np.int16)
            dy, dx = (int(v) for v in self.rng.integers(0, pad, size=2))
            noisy = rgb.astype(np.int16)
            noisy += self._noise[dy:dy + h, dx:dx + w]
            rgb = np.clip(noisy, 0, 255).astype(np.uint8)
        return np.ascontiguousarray(rgb)

    # ---- arms -----------------------------------------------------------------------------
    def gripper_tip_xyz_m(self, arm: str) -> np.ndarray:
        pos, orn = self._call(self.p.getBasePositionAndOrientation, self.grippers[arm])
        rot = np.asarray(self.p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        return np.asarray(pos) + rot @ np.array([GRIPPER_TIP_OFFSET_M, 0.0, 0.0])

    def finger_angle_rad(self, arm: str) -> float:
        return float(self._call(self.p.getJointState, self.grippers[arm], FINGER_JOINTS[0])[0])

    def _move(self, arm: str, xyz, yaw_rad: float) -> None:
        start, start_yaw, _ = self.targets[arm]
        goal = np.asarray(xyz, dtype=np.float64)
        dist = float(np.linalg.norm(goal - start))
        dyaw = math.atan2(math.sin(yaw_rad - start_yaw), math.cos(yaw_rad - start_yaw))
        n = max(4, int(math.ceil(max(dist / self.arm_speed_m_s, abs(dyaw) / 2.0) / PHYSICS_DT_S)))
        for i in range(1, n + 1):
            f = i / n
            pos, orn = self._base_pose(start + f * (goal - start), start_yaw + f * dyaw)
            self._call(self.p.changeConstraint, self.constraints[arm], pos, orn, maxForce=2000)
            self._call(self.p.stepSimulation)
        self.sim_time_s += n * PHYSICS_DT_S
        self.targets[arm] = (goal, start_yaw + dyaw, self.targets[arm][2])

    def _settle(self, steps: int) -> None:
        for _ in range(steps):
            self._call(self.p.stepSimulation)
        self.sim_time_s += steps * PHYSICS_DT_S

    def execute(self, plan: Plan) -> dict:
        """Move the grippers through the plan's waypoints, then send both arms home.

        Returns
        -------
        dict with ``points`` (label -> fingertip xy reached there, for the outcome rules; the first
        waypoint of each label), ``max_tracking_error_m`` and ``sim_s`` (simulated seconds).
        """
        t0 = self.sim_time_s
        points: dict[str, list[float]] = {}
        worst = 0.0
        for w in plan.waypoints:
            goal, _, state = self.targets[w.arm]
            self._move(w.arm, w.xyz_m, w.yaw_rad)
            if w.gripper != state:
                self._fingers(w.arm, w.gripper)
                self._settle(60)   # 0.25 s to open or close
                self.targets[w.arm] = (self.targets[w.arm][0], self.targets[w.arm][1], w.gripper)
            else:
                self._settle(4)
            tip = self.gripper_tip_xyz_m(w.arm)
            worst = max(worst, float(np.linalg.norm(tip - np.asarray(w.xyz_m))))
            points.setdefault(w.label, tip[:2].tolist())
        for arm in self.grippers:
            self._move(arm, self.home_xyz_m(arm), 0.0)
        self._settle(20)
        return {"points": points, "max_tracking_error_m": worst, "sim_s": self.sim_time_s - t0}

    def close(self) -> None:
        if getattr(self, "cid", None) is not None and self.p.isConnected(physicsClientId=self.cid):
            self.p.disconnect(physicsClientId=self.cid)
        self.cid = None
        self._tmp.cleanup()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _merge_boxes(boxes) -> list[tuple[int, int, int, int]]:
    """Merge overlapping pixel boxes (so no pixel is rendered twice)."""
    out: list[list[int]] = []
    for box in boxes:
        box = list(box)
        merged = True
        while merged:
            merged = False
            for other in out:
                if box[0] < other[2] and other[0] < box[2] and box[1] < other[3] and other[1] < box[3]:
                    box = [min(box[0], other[0]), min(box[1], other[1]), max(box[2], other[2]),
                           max(box[3], other[3])]
                    out.remove(other)
                    merged = True
                    break
        out.append(box)
    return [tuple(b) for b in out]


def _bleed(rgba: np.ndarray) -> np.ndarray:
    """Fill the transparent texels with the sock's mean colour, so the mesh edge never samples the
    (black) background of the texture."""
    out = rgba.copy()
    on = rgba[..., 3] > 0
    if on.any():
        out[~on, :3] = rgba[on, :3].mean(axis=0).astype(np.uint8)
    return out
