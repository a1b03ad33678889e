"""Names of the tracker's configuration that command-line parsers need, without pydantic.

:mod:`crowdtrack.tracking.config` uses the same values; parsers import them from
here so that building ``crowdtrack --help`` does not load the configuration models.
"""

from __future__ import annotations

__all__ = ["NO_DETECT_HELP", "TERMS"]

#: The objective's terms, as named on the command line (``--terms``).
TERMS = ("appearance", "motion", "neighbourhood", "proximity", "group")

NO_DETECT_HELP = ("do not detect people entering the image (track only seeded and born "
                  "targets; the same as [detector] enabled = false)")
