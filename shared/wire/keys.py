"""Zenoh key expressions of a stream; every key lives under ``crowdtrack/<stream>/``.

- ``crowdtrack/<s>/frames/<tile>``: Frame, one tile's crop (ingest with ``--tiles``)
- ``crowdtrack/<s>/frames/all``: Frame, the whole image (ingest without tiles)
- ``crowdtrack/<s>/seeds``: Seeds, put before frame 0 and served by a queryable (ingest)
- ``crowdtrack/<s>/tracks``: Tracks, one message per frame (merger)
- ``crowdtrack/<s>/proposals/<tile>``: reserved, Proposals (tracker worker -> merger)
- ``crowdtrack/<s>/status/<service>/<id>``: reserved, Status (every service)
- ``crowdtrack/<s>/alive/<service>/<id>``: liveliness token (every service, while it serves)
- ``crowdtrack/<s>/state``, ``handoff/<tile>``, ``checkpoint/<tile>``, ``assign``,
  ``ready/<tile>``, ``alive/tile/<tile>/<worker>``: the pipeline's own (docs/PROTOCOL.md)

A stream name (and a service name or id) is one key chunk: non-empty, none of
``/ * $ # ?``, no whitespace, and not starting with ``@`` (zenoh's verbatim chunks).
"""

from __future__ import annotations

from crowdtrack.errors import InputError

__all__ = [
    "ROOT",
    "alive",
    "alive_any",
    "check_chunk",
    "check_stream",
    "chunk_problem",
    "frames",
    "frames_any",
    "proposals",
    "proposals_any",
    "seeds",
    "status",
    "status_any",
    "tracks",
]

ROOT = "crowdtrack"
_FORBIDDEN = set("/*$#?")


def chunk_problem(name: object) -> str | None:
    """Why ``name`` cannot be a key chunk (a stream, service or id), or None if it can."""
    if not isinstance(name, str):
        return f"is {type(name).__name__}, expected a string"
    if not name:
        return "is empty"
    bad = sorted({c for c in name if c in _FORBIDDEN or c.isspace() or not c.isprintable()})
    if bad:
        return f"contains {' '.join(repr(c) for c in bad)}"
    if name.startswith("@"):
        return "starts with '@' (reserved by zenoh)"
    return None


def check_chunk(name: str, what: str = "stream name") -> str:
    """``name`` if it can be a key chunk; else :class:`InputError` naming ``what``."""
    problem = chunk_problem(name)
    if problem:
        raise InputError(f"{what} {name!r} {problem}; use letters, digits, '-', '_' or '.' "
                         "(no / * $ # ? or spaces)")
    return name


def check_stream(stream: str) -> str:
    """``stream`` if it is a valid stream name, else :class:`InputError`."""
    return check_chunk(stream, "stream name")


def _tile(tile: int | None) -> str:
    if tile is None:
        return "all"
    if isinstance(tile, bool) or not isinstance(tile, int) or tile < 0:
        raise ValueError(f"tile index {tile!r} must be an int >= 0 (None: the whole frame)")
    return str(tile)


def frames(stream: str, tile: int | None = None) -> str:
    """Frames of ``tile`` (its crop with margin), or of the whole image when ``tile`` is None."""
    return f"{ROOT}/{check_stream(stream)}/frames/{_tile(tile)}"


def frames_any(stream: str) -> str:
    """Every frames key of ``stream`` (each tile, and ``all``)."""
    return f"{ROOT}/{check_stream(stream)}/frames/*"


def seeds(stream: str) -> str:
    """Seeds: put once before frame 0 and served by a queryable for late joiners."""
    return f"{ROOT}/{check_stream(stream)}/seeds"


def tracks(stream: str) -> str:
    """The global track stream (one Tracks message per frame, from the merger)."""
    return f"{ROOT}/{check_stream(stream)}/tracks"


def proposals(stream: str, tile: int) -> str:
    """A tracker worker's per-frame answer for ``tile``, to the merger."""
    return f"{ROOT}/{check_stream(stream)}/proposals/{_tile(tile)}"


def proposals_any(stream: str) -> str:
    """Every tile's proposals."""
    return f"{ROOT}/{check_stream(stream)}/proposals/*"


def tile_state(stream: str, tile: int) -> str:
    """The part of the merger's state after each frame that ``tile``'s worker needs
    (its region's targets), to that worker."""
    return f"{ROOT}/{check_stream(stream)}/state/{_tile(tile)}"


def handoff(stream: str, tile: int) -> str:
    """A tile's appearance-model hand-offs after each frame, to the other workers."""
    return f"{ROOT}/{check_stream(stream)}/handoff/{_tile(tile)}"


def handoff_any(stream: str) -> str:
    """Every tile's hand-offs."""
    return f"{ROOT}/{check_stream(stream)}/handoff/*"


def counts(stream: str) -> str:
    """The counts per zone and line (one Counts message per frame, from the merger)."""
    return f"{ROOT}/{check_stream(stream)}/counts"


def ghosts(stream: str, tile: int) -> str:
    """A tile's candidates of its targets in other tiles' regions, each frame, to the
    workers of those tiles."""
    return f"{ROOT}/{check_stream(stream)}/ghosts/{_tile(tile)}"


def ghosts_any(stream: str) -> str:
    """Every tile's ghosts."""
    return f"{ROOT}/{check_stream(stream)}/ghosts/*"


def checkpoint(stream: str, tile: int) -> str:
    """A tile's periodic checkpoint of its region's appearance models, to the merger."""
    return f"{ROOT}/{check_stream(stream)}/checkpoint/{_tile(tile)}"


def checkpoint_any(stream: str) -> str:
    """Every tile's checkpoints."""
    return f"{ROOT}/{check_stream(stream)}/checkpoint/*"


def assign(stream: str) -> str:
    """The merger's tile assignments (a tile whose worker died, to a live worker; or a tile
    moved to a worker that joined)."""
    return f"{ROOT}/{check_stream(stream)}/assign"


def ready(stream: str, tile: int) -> str:
    """A worker taking over ``tile`` (a move) tells the merger from which frame on it holds
    the tile's crops."""
    return f"{ROOT}/{check_stream(stream)}/ready/{_tile(tile)}"


def ready_any(stream: str) -> str:
    """Every tile's ready messages."""
    return f"{ROOT}/{check_stream(stream)}/ready/*"


def tile_alive(stream: str, tile: int, worker: str) -> str:
    """Liveliness of a worker serving ``tile``; the merger is ready (and declares its own
    token) once every tile has one."""
    return (f"{ROOT}/{check_stream(stream)}/alive/tile/{_tile(tile)}/"
            f"{check_chunk(worker, 'worker id')}")


def tile_alive_any(stream: str) -> str:
    """Every tile's liveliness tokens."""
    return f"{ROOT}/{check_stream(stream)}/alive/tile/*/*"


def status(stream: str, service: str, ident: str) -> str:
    """Reserved: status reports of one service instance (``service`` = ingest, tracker, ...)."""
    return (f"{ROOT}/{check_stream(stream)}/status/{check_chunk(service, 'service name')}/"
            f"{check_chunk(ident, 'service id')}")


def status_any(stream: str, service: str | None = None) -> str:
    """Reserved: status of every instance of ``service`` (None: of every service)."""
    svc = "*" if service is None else check_chunk(service, "service name")
    return f"{ROOT}/{check_stream(stream)}/status/{svc}/*"


def alive(stream: str, service: str, ident: str) -> str:
    """The liveliness token of one service instance (declared while it serves)."""
    return (f"{ROOT}/{check_stream(stream)}/alive/{check_chunk(service, 'service name')}/"
            f"{check_chunk(ident, 'service id')}")


def alive_any(stream: str, service: str) -> str:
    """Liveliness tokens of every instance of ``service``."""
    return f"{ROOT}/{check_stream(stream)}/alive/{check_chunk(service, 'service name')}/*"
