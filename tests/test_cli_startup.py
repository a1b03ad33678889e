"""Building the ``crowdtrack`` parser (``--help``) imports no heavy module.

The command modules import numpy, scipy, OpenCV, zenoh and pydantic inside the
functions that use them; what their parsers need lives in light modules
(``crowdtrack.tracking.names``, ``crowdtrack.scenes.names``, ``crowdtrack.encodings``,
``crowdtrack.net.flags``). No timing is asserted, only what gets imported.
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys

HEAVY = ("numpy", "scipy", "cv2", "zenoh", "pydantic")

_IMPORT_LINE = re.compile(r"^import time:\s*\d+\s*\|\s*\d+\s*\|\s*(\S+)\s*$")


def test_building_the_parser_imports_no_heavy_module():
    code = ("import sys; import crowdtrack.cli as c; c.build_parser(); "
            "print('\\n'.join(sorted(sys.modules)))")
    proc = subprocess.run([sys.executable, "-X", "importtime", "-c", code],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    imported = [m.group(1) for line in proc.stderr.splitlines()
                if (m := _IMPORT_LINE.match(line))]
    assert "crowdtrack.cli" in imported  # the lines were parsed
    # importlib.import_module (how cli loads the command modules) bypasses -X importtime's
    # report for the module itself, so sys.modules is checked as well
    loaded = proc.stdout.split()
    assert "crowdtrack.tracking.command" in loaded
    for names in (imported, loaded):
        heavy = sorted({n for n in names if n.split(".")[0] in HEAVY})
        assert not heavy, f"building the parser imported {', '.join(heavy)}"


def test_light_names_agree_with_the_modules_that_use_them():
    from crowdtrack import encodings
    from crowdtrack.scenes import names as scene_names
    from crowdtrack.scenes.crowd import PRESETS
    from crowdtrack.tracking import config, names
    from crowdtrack.wire import image

    assert names.TERMS == config.TERMS
    assert names.NO_DETECT_HELP == config.NO_DETECT_HELP
    assert tuple(PRESETS) == scene_names.PRESET_NAMES
    assert image.ENCODINGS is encodings.ENCODINGS
    for package in ("crowdtrack.eval", "crowdtrack.net", "crowdtrack.scenes"):
        module = importlib.import_module(package)  # names loaded on first use
        for name in module.__all__:
            assert getattr(module, name) is not None, f"{package}.{name}"
