"""Crowd scenes with ground truth: simulated crowds and real trajectories, rendered to video.

- :mod:`crowdtrack.scenes.crowd` — the social-force crowd simulator and its presets;
- :mod:`crowdtrack.scenes.realdata` — real trajectories (Grand Central, UCY) as motion;
- :mod:`crowdtrack.scenes.pets` — the real PETS 2009 S2.L1 video as a scene directory;
- :mod:`crowdtrack.scenes.render` — top-down rendering that is hard the way real crowds are;
- :mod:`crowdtrack.scenes.scene` — scene directories (video, gt.csv, seeds.csv, scene.json).

The names below are loaded on first use (they need numpy, scipy and OpenCV);
:mod:`crowdtrack.scenes.names` has the scene names without them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from crowdtrack._lazy import lazy_exports

if TYPE_CHECKING:
    from crowdtrack.scenes.crowd import PRESETS, layout, simulate
    from crowdtrack.scenes.motion import Motion
    from crowdtrack.scenes.pets import pets2009_ground_truth, pets2009_scene
    from crowdtrack.scenes.presets import Layout, Preset
    from crowdtrack.scenes.realdata import (
        UCY_SCENES,
        grand_central_background,
        grand_central_motion,
        ucy_background,
        ucy_motion,
    )
    from crowdtrack.scenes.render import Renderer, RenderStyle
    from crowdtrack.scenes.scene import SceneFiles, find_scene, write_scene

_EXPORTS = {
    "crowdtrack.scenes.crowd": ("PRESETS", "layout", "simulate"),
    "crowdtrack.scenes.motion": ("Motion",),
    "crowdtrack.scenes.pets": ("pets2009_ground_truth", "pets2009_scene"),
    "crowdtrack.scenes.presets": ("Layout", "Preset"),
    "crowdtrack.scenes.realdata": (
        "UCY_SCENES", "grand_central_background", "grand_central_motion", "ucy_background",
        "ucy_motion",
    ),
    "crowdtrack.scenes.render": ("Renderer", "RenderStyle"),
    "crowdtrack.scenes.scene": ("SceneFiles", "find_scene", "write_scene"),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
# what the package imported eagerly before
_SUBMODULES = ("crowd", "motion", "pets", "presets", "realdata", "render", "scene")

__all__ = [
    "PRESETS",
    "UCY_SCENES",
    "Layout",
    "Motion",
    "Preset",
    "RenderStyle",
    "Renderer",
    "SceneFiles",
    "find_scene",
    "grand_central_background",
    "grand_central_motion",
    "layout",
    "pets2009_ground_truth",
    "pets2009_scene",
    "simulate",
    "ucy_background",
    "ucy_motion",
    "write_scene",
]


__getattr__, __dir__ = lazy_exports(__name__, _WHERE, _SUBMODULES, __all__)
