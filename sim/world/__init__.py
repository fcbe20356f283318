"""The procedural sock world: geometry, appearance, scenes and the data set (numpy + cv2 only).

See ``docs/world.md`` for what it models and the ground-truth format, and ``docs/ARCHITECTURE.md``
("Sock world API") for the contract.
"""

from sim.world import labels
from sim.world.appearance import design_colour, part_labels, shade_sock
from sim.world.dataset import (GENERATOR_VERSION, SETS, dataset_index, load_dataset, make_dataset,
                               read_ground_truth, write_scene)
from sim.world.difficulty import DEFAULT_DIFFICULTY, WorldDifficulty
from sim.world.geometry import (LANDMARK_NAMES, MODES, ModeLayout, SmoothDeformation, SockPose,
                                landmarks_mm, layout_mode, plane_to_material)
from sim.world.render import RenderedSock, SockTexture, frame_outline_mm, render_sock, sock_texture
from sim.world.scene import BACKGROUNDS, Scene, background_image, compose_scene, place_socks
from sim.world.specs import (DESIGN_KINDS, NO_WEAR, Design, SockShape, SockSpec, SockWear,
                             mate_of, pairing_key, right_pair, sample_design, sample_shape,
                             sample_sock_specs, sample_wear)

__all__ = [
    "BACKGROUNDS", "DEFAULT_DIFFICULTY", "DESIGN_KINDS", "Design", "GENERATOR_VERSION", "NO_WEAR",
    "LANDMARK_NAMES", "MODES", "ModeLayout", "RenderedSock", "SETS", "Scene", "SmoothDeformation",
    "SockPose", "SockShape", "SockSpec", "SockTexture", "SockWear", "WorldDifficulty", "background_image",
    "compose_scene", "dataset_index", "design_colour", "frame_outline_mm", "labels", "landmarks_mm",
    "layout_mode", "load_dataset", "make_dataset", "mate_of", "pairing_key", "part_labels",
    "place_socks", "right_pair", "sample_wear",
    "plane_to_material", "read_ground_truth", "render_sock", "sample_design", "sample_shape",
    "sample_sock_specs", "shade_sock", "sock_texture", "write_scene",
]
