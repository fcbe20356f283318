"""The options of :func:`daemon.perception.segment.core.segment_socks`: one frozen dataclass
with named presets.

``SegmentOptions()`` is what the daemon runs (its config's ``perception.background`` picks the
background model); :data:`PRESETS` names the other sets a caller may choose:
``SegmentOptions.preset("photo")``. Sizes are in mm (the image's ``px_per_mm`` converts them).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

#: the background models: decided from the image's border, the paper's green cloth, or a plain
#: sheet or floor
BACKGROUNDS = ("auto", "green", "uniform")


@dataclass(frozen=True)
class SegmentOptions:
    """How :func:`~daemon.perception.segment.core.segment_socks` finds socks.

    Attributes
    ----------
    background : {"auto", "green", "uniform"}
    threshold : float > 0, background-distance score (robust sigmas) above which a pixel is sock
    min_area_mm2 : float, components smaller than this are dropped (a sock in full view, even
        bunched, covers 14,000 mm² or more in the sock world; real heels and shadows cut off
        are smaller)
    min_sock_width_mm : float, a split piece must be at least this wide
    max_sock_width_mm : float, pieces are not merged into something wider than this
    max_sock_area_mm2 : float, a region larger than this (or wider than ``max_sock_width_mm``)
        is several socks lying side by side: it is cut at notches of its outline
    split_h : float in (0, 1), relative depth of a distance-transform saddle that splits socks
    max_border_contact_mm : float, objects lying along the image border for longer than this
        (and for a quarter of their outline) are dropped: a sheet's edge, a floor strip
    edge_level : float in (0, 1), where between background and sock the refined outline sits
    edge_splits : bool, on a uniform background also cut regions along strong edges
        (:func:`~daemon.perception.segment.core.split_at_edges`); off by default: on the real
        piles it adds little to the notch cuts, and at a wrong scale it cuts single socks at
        their coloured parts
    bright_socks : bool, on a uniform background also look for socks lighter than the sheet
        around them (:func:`~daemon.perception.segment.core.bright_sock_cores`)
    local_sheet : bool, model the sheet locally
        (:func:`~daemon.perception.segment.sheet.local_sheet_score`) and find white socks as
        bodies lighter than it (``bright_sigma`` robust sigmas on a copy smoothed over
        ``bright_smooth_mm``, opened with ``bright_body_mm``, grown into areas lighter than
        ``grow_sigma``, None: not grown)
    work_px_per_mm : float > 0, scale of the working copy (never above the input's)
    work_max_px : int >= 16, most pixels on the long side of the working copy
    work_max_pixels : int or None, most pixels of the working copy
    split_socks : bool, False returns the foreground's connected components
    max_cleanup_mm : float, the 2 mm closing and opening are skipped when their disk would be
        wider than this (at coarse scales, wider than the gaps between socks lying close)
    ridge_width_share : float or None, a region is cut side by side only when its medial ridge
        is wider than this share of ``max_sock_width_mm`` (None: whenever it is too big)
    glare_sharpness : float or None, on a uniform background, components that are bright,
        colourless and whose outline is softer than this are glare and dropped
        (:func:`~daemon.perception.segment.core.glare_components`; None: kept)
    keep_sock_sized_at_border : bool, an object along the image border is kept when it is no
        bigger and no wider than one sock (a sock filling a close-up's frame); False: dropped
    sheet_watershed : bool, on a uniform background find the socks as instances, each grown
        from its own core to the strongest edges around it
        (:func:`~daemon.perception.segment.instances.sheet_watershed`: white socks by their
        lightness above the sheet, touching socks apart at the shadow lines between them);
        False: the thresholded foreground (with ``bright_socks`` and ``local_sheet``)
    """

    background: str = "auto"
    threshold: float = 4.0
    min_area_mm2: float = 5000.0
    min_sock_width_mm: float = 40.0
    max_sock_width_mm: float = 130.0
    max_sock_area_mm2: float = 40000.0
    split_h: float = 0.35
    max_border_contact_mm: float = 150.0
    edge_level: float = 0.5
    edge_splits: bool = False
    bright_socks: bool = True
    local_sheet: bool = False
    bright_sigma: float = 3.0
    bright_body_mm: float = 10.0
    bright_smooth_mm: float = 5.0
    grow_sigma: float | None = 2.0
    work_px_per_mm: float = 1.0
    work_max_px: int = 640
    work_max_pixels: int | None = None
    split_socks: bool = True
    max_cleanup_mm: float = 1e9
    ridge_width_share: float | None = None
    glare_sharpness: float | None = 0.4
    keep_sock_sized_at_border: bool = True
    sheet_watershed: bool = False

    def __post_init__(self):
        if self.background not in BACKGROUNDS:
            raise ValueError(f"background must be one of {BACKGROUNDS}, got {self.background!r}")
        for name in ("threshold", "min_area_mm2", "min_sock_width_mm", "max_sock_width_mm",
                     "max_sock_area_mm2", "max_border_contact_mm", "bright_sigma", "bright_body_mm",
                     "bright_smooth_mm", "work_px_per_mm", "max_cleanup_mm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise ValueError(f"SegmentOptions.{name} must be a number > 0, got {value!r}")
        for name in ("split_h", "edge_level"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f"SegmentOptions.{name} must be in (0, 1), got {getattr(self, name)!r}")
        if int(self.work_max_px) < 16:
            raise ValueError(f"SegmentOptions.work_max_px must be at least 16, got {self.work_max_px}")
        for name in ("grow_sigma", "work_max_pixels", "ridge_width_share", "glare_sharpness"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"SegmentOptions.{name} must be > 0 or None, got {value!r}")

    @classmethod
    def preset(cls, name: str) -> "SegmentOptions":
        """The named option set of :data:`PRESETS`."""
        if name not in PRESETS:
            raise ValueError(f"unknown segmentation preset {name!r}; choose one of {sorted(PRESETS)}")
        return PRESETS[name]

    def replace(self, **changes) -> "SegmentOptions":
        """A copy with some options changed (validated again)."""
        return dataclasses.replace(self, **changes)


#: the named option sets: ``auto`` is the daemon's; ``green_cloth`` and ``uniform`` fix the
#: background model; ``photo`` is the older photo path (a phone photograph of a pile worked at
#: its own resolution, up to 1600 px: the gaps between socks lying close are a few mm; the
#: sheet modelled locally; a region cut side by side only when its medial ridge is wider than
#: one sock; kept as it was measured, without the later glare and frame-filling-sock rules, for
#: the benches that compare with it); ``foreground`` returns the foreground's components
#: unsplit (the scale estimate)
PRESETS: dict[str, SegmentOptions] = {
    "auto": SegmentOptions(),
    "green_cloth": SegmentOptions(background="green"),
    "uniform": SegmentOptions(background="uniform"),
    "photo": SegmentOptions(work_max_px=1600, local_sheet=True, ridge_width_share=1.0, bright_socks=False,
                            glare_sharpness=None, keep_sock_sized_at_border=False),
    "foreground": SegmentOptions(split_socks=False),
    "sheet": SegmentOptions(background="uniform", sheet_watershed=True),
}

#: the daemon's ``perception.background`` values and the preset each one runs
BACKGROUND_PRESETS = {"auto": "auto", "green": "green_cloth", "uniform": "uniform", "sheet": "sheet"}
