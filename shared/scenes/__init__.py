"""Crowd scenes with ground truth: simulated crowds and real trajectories, rendered to video.

- :mod:`crowdtrack.scenes.crowd` — the social-force crowd simulator and its presets;
- :mod:`crowdtrack.scenes.realdata` — real trajectories (Grand Central, UCY) as motion;
- :mod:`crowdtrack.scenes.pets` — the real PETS 2009 S2.L1 video as a scene directory;
- :mod:`crowdtrack.scenes.render` — top-down rendering that is hard the way real crowds are;
- :mod:`crowdtrack.scenes.scene` — scene directories (video, gt.csv, seeds.csv, scene.json).
"""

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
