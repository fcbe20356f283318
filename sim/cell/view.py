"""The work cell in 3-D, logged into the daemon's live Rerun recording under ``world/``.

A robot (this simulator, or a real one) joins the daemon's recording: application id ``sockd``,
the recording id and gRPC URL that the daemon's status reports (``status.viz.recording_id``,
``status.viz.grpc_url``), and logs these entities in the table frame (metres, z up; timeline
``capture``, wall-clock time, as the daemon's camera frames):

=============================  =================================================================
``world/table``                Boxes3D: the table top (its surface at z = 0)
``world/dowel``                Cylinders3D: the dowel socks are pulled over to turn them
``world/bin``                  Boxes3D: the bin paired socks go into
``world/cameras/<cam>``        Transform3D (camera pose) + Pinhole (intrinsics): the frustum
``world/socks``                LineStrips3D: each sock's outline on the table, coloured by its
                               state (the simulator's truth; a real robot: what it knows)
``world/grippers/<arm>``       Points3D + LineStrips3D: the fingertips and the arm above them
``world/grippers/<arm>/path``  LineStrips3D: the waypoints of the last plan the arm executed
=============================  =================================================================

The daemon's blueprint shows ``world`` in its "work cell" view. Nothing here is needed for the
loop: a failure to log is reported once and the simulation goes on.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from schemas import camera as camera_defaults
from sim.cell.rules import frame_to_table

log = logging.getLogger("sockd.sim.view")

APPLICATION_ID = "sockd"  # the daemon's recording (daemon.node.viz.APPLICATION_ID; a test checks)
#: truth colours of the socks: the same hues as the daemon's classes
STATE_COLORS = {"inside out": (235, 70, 70), "bunched": (255, 170, 40), "flat": (80, 200, 120)}
TABLE_COLOR = (40, 110, 60)
SOCK_Z_M = 0.004  # outlines drawn just above the cloth


def rotation_from_rpy(rpy_rad) -> np.ndarray:
    """(3, 3) rotation of roll, pitch, yaw about the fixed x, y, z axes (``R = Rz Ry Rx``)."""
    r, p, y = rpy_rad
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def sock_state(sock) -> str:
    if sock.inside_out:
        return "inside out"
    return "flat" if sock.flat else "bunched"


class CellView:
    """Logs the simulator's work cell into the daemon's recording (see the module docstring).

    Parameters
    ----------
    grpc_url : ``rerun+http://HOST:PORT/proxy`` of the daemon's Rerun server
    recording_id : the daemon's recording id
    camera : camera name (``world/cameras/<camera>``)
    """

    def __init__(self, *, grpc_url: str, recording_id: str, camera: str = "top"):
        import rerun as rr

        self.camera = camera
        self._rr = rr
        self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        self._rec.set_sinks(rr.GrpcSink(grpc_url))
        self._failed = False

    def _log(self, path: str, *archetypes, static: bool = False) -> None:
        if self._failed:
            return
        try:
            if not static:
                self._rec.set_time("capture", timestamp=time.time())
            self._rec.log(path, *archetypes, static=static)
        except (RuntimeError, ValueError) as exc:
            self._failed = True
            log.warning("the 3-D work cell is not logged any more (%s)", exc)

    def fixtures(self, *, table_half_extents_m, workspace, camera_spec) -> None:
        """The parts that do not move: table, dowel, bin, camera (static)."""
        rr = self._rr
        hx, hy = table_half_extents_m
        self._log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._log("world/table", rr.Boxes3D(centers=[[0, 0, -0.02]], half_sizes=[[hx, hy, 0.02]],
                                            colors=[TABLE_COLOR], fill_mode="solid"), static=True)
        dx, dy, dz = workspace.dowel_top_xyz_m
        self._log("world/dowel", rr.Cylinders3D(centers=[[dx, dy, dz / 2]], lengths=[dz], radii=[0.02],
                                                colors=[(180, 140, 90)], fill_mode="solid"), static=True)
        bx, by, bz = workspace.paired_bin_xyz_m
        self._log("world/bin", rr.Boxes3D(centers=[[bx, by, bz + 0.05]], half_sizes=[[0.08, 0.10, 0.05]],
                                          colors=[(90, 90, 105)]), static=True)
        k = camera_spec.k
        self._log(f"world/cameras/{self.camera}",
                  rr.Transform3D(translation=[0.0, 0.0, camera_spec.height_m],
                                 mat3x3=rotation_from_rpy(camera_defaults.TOP_POSE_RPY_RAD)),
                  rr.Pinhole(image_from_camera=k, resolution=[camera_spec.width_px, camera_spec.height_px],
                             camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.25),
                  static=True)

    def socks(self, table) -> None:
        """Every sock on the table as its outline, coloured by its true state."""
        strips, colors = [], []
        for sock in table.socks:
            if sock.place != "table":
                continue
            xy = frame_to_table(table.look(sock).outline_mm, sock.xy_m, sock.yaw_rad)
            ring = np.column_stack([xy, np.full(len(xy), SOCK_Z_M)])
            strips.append(np.vstack([ring, ring[:1]]))
            colors.append(STATE_COLORS[sock_state(sock)])
        self._log("world/socks", self._rr.LineStrips3D(strips, colors=colors, radii=0.002))

    def grippers(self, tips_m: dict, *, paths_m: dict | None = None) -> None:
        """Each arm's fingertips (and the arm rising above them); ``paths_m``: the waypoints it
        just went through."""
        rr = self._rr
        for arm, tip in tips_m.items():
            tip = np.asarray(tip, dtype=np.float64)
            self._log(f"world/grippers/{arm}", rr.Points3D([tip], radii=0.015, colors=[(220, 220, 230)]),
                      rr.LineStrips3D([[tip, tip + [0, 0, 0.30]]], radii=0.01, colors=[(150, 150, 160)]))
            if paths_m and arm in paths_m and len(paths_m[arm]) > 1:
                self._log(f"world/grippers/{arm}/path",
                          rr.LineStrips3D([np.asarray(paths_m[arm], dtype=np.float64)], radii=0.003,
                                          colors=[(255, 255, 255)]))

    def close(self) -> None:
        try:
            self._rec.flush(timeout_sec=2.0)
        except RuntimeError as exc:
            log.warning("the 3-D work cell's last entries may be lost (%s)", exc)
        self._rec.disconnect()


def attach(view: CellView, scene, table) -> None:
    """Log the cell at every render (the socks as the camera sees them) and after every plan
    (grippers and their paths), by wrapping the scene's ``render`` and ``execute``."""
    from sim.cell.bullet import TABLE_HALF_EXTENTS_M

    view.fixtures(table_half_extents_m=TABLE_HALF_EXTENTS_M, workspace=scene.workspace, camera_spec=scene.camera)
    render, execute = scene.render, scene.execute

    def tips() -> dict:
        return {arm: scene.gripper_tip_xyz_m(arm) for arm in scene.grippers}

    def rendering(*args, **kwargs):
        rgb = render(*args, **kwargs)
        view.socks(table)
        view.grippers(tips())
        return rgb

    def executing(plan):
        result = execute(plan)
        paths: dict = {}
        for w in plan.waypoints:
            paths.setdefault(w.arm, []).append(list(w.xyz_m))
        view.grippers(tips(), paths_m=paths)
        return result

    scene.render, scene.execute = rendering, executing
    view.grippers(tips())
