"""The words of the wire contract that every side uses: sock modes and landmark names.

Plain constants with no imports, so that the pure perception core, the simulator and the
daemon can all share them (docs/ARCHITECTURE.md allows every package to import this module).
"""

#: every way a sock can lie, as the perception message's ``mode`` field names it
MODES = ("sideways", "heel_up", "heel_down", "bunched")
#: the modes of a sock lying flat (every mode but bunched)
FLAT_MODES = MODES[:3]
#: the landmarks of a flat sock, as the perception message names them
LANDMARK_NAMES = ("opening", "heel", "toe")
#: where a frame's image scale came from, as the perception message's ``scale_source`` names it:
#: the camera's intrinsics and pose, the socks' widths in the frame, or the configured fallback
SCALE_SOURCES = ("camera_info", "sock_width", "fallback")
