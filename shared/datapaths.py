"""Where the real public data of ``../shared/data`` is found at run time.

Looked up in order: ``$CROWDTRACK_DATA``, then ``../shared/data`` beside the
checkout, then ``../shared/data`` from the working directory. The data is never
copied into the repository.
"""

from __future__ import annotations

import os
from pathlib import Path

from crowdtrack.errors import InputError

__all__ = ["candidate_roots", "data_path"]

_CHECKOUT = Path(__file__).resolve().parents[1]


def candidate_roots() -> list[Path]:
    """The folders searched for the data, in order."""
    roots = []
    env = os.environ.get("CROWDTRACK_DATA")
    if env:
        roots.append(Path(env).expanduser())
    roots.append(_CHECKOUT.parent / "shared" / "data")
    roots.append(Path.cwd().parent / "shared" / "data")
    seen: list[Path] = []
    for r in roots:
        if r not in seen:
            seen.append(r)
    return seen


def data_path(*parts: str, what: str) -> Path:
    """Return the first existing ``root/parts...`` or raise :class:`InputError`.

    ``what`` names the data in the message, e.g. ``"the Grand Central trajectories"``.
    """
    tried = []
    for root in candidate_roots():
        p = root.joinpath(*parts)
        if p.exists():
            return p
        tried.append(str(p))
    raise InputError(
        f"{what} not found (looked in {', '.join(tried)}); set CROWDTRACK_DATA to the folder "
        f"that holds {parts[0]}/ (the project's shared data, see shared/data/README.md)"
    )
