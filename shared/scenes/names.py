"""Scene names that command-line parsers need, importable without numpy.

:data:`PRESET_NAMES` are the keys of :data:`crowdtrack.scenes.presets.PRESETS`, in
its order (tests/test_cli_startup.py checks they agree).
"""

from __future__ import annotations

__all__ = ["FAMILY_NAMES", "PRESET_NAMES", "REAL_SCENES"]

#: The simulated presets (``crowdtrack.scenes.crowd.simulate``), by name.
PRESET_NAMES = ("marathon", "crossing", "concourse", "stadium")

#: Real-motion scenes: name -> (native width, native height, default target size px).
REAL_SCENES = {
    "grand-central": (1920, 1080, 16.0),
    "ucy-students03": (720, 576, 20.0),
    "ucy-zara01": (720, 576, 22.0),
}

#: Scene families (``crowdtrack.scenes.families.FAMILIES``): name -> split.
FAMILY_NAMES = {
    "slant-concourse": "tune",
    "blur-marathon": "tune",
    "uniform-stadium": "tune",
    "shake-crossing": "tune",
    "pillars-concourse": "tune",
    "stopgo-crossing": "tune",
    "small-marathon": "tune",
    "slant-marathon": "tune",
    "slant-stadium": "report",
    "counterflow-pillars": "report",
    "stopgo-marathon": "report",
    "tiny-concourse": "report",
    "uniform-blur-crossing": "report",
}
