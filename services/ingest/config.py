"""``crowdtrack ingest``'s configuration: a pydantic model, loadable from TOML.

Unknown keys are errors (``extra="forbid"``); the command-line flags override
the file. Sections: the top level (this model) and ``[zenoh]``
(:class:`~crowdtrack.net.options.ZenohOptions`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from crowdtrack.io.configfile import load_model, validate_model
from crowdtrack.net.options import ZenohOptions
from crowdtrack.tiling import parse_tiles

__all__ = ["DEFAULT_ENCODING", "IngestConfig", "load_ingest_config", "validate_config"]

#: Chosen by `crowdtrack bench wire` (docs/PROTOCOL.md): a raw 1080x660 crop goes from
#: encode to decoded pixels in 2.4 ms on loopback, zlib-1 in 75 ms (PNG-1 122 ms) for a
#: 1.7x (2.0x) smaller message; compression pays only on links below ~100 Mbit/s.
DEFAULT_ENCODING = "raw"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class IngestConfig(_Model):
    """How ingest cuts, encodes, paces and hands out the frames."""

    tiles: str | None = Field(None, max_length=1024, description="ROWSxCOLS tiles (e.g. 2x2, "
                              "or with cuts in px: 2x4@x=540,1036,1358@y=648): each tile's "
                              "crop on frames/<tile>; none: whole frames on frames/all")
    margin: int = Field(120, ge=0, le=4096, description="pixels around each tile in its "
                        "crop (what the workers' search windows read: crowdtrack run "
                        "gives tiled.crop_margin)")
    encoding: Literal["raw", "zlib", "png", "jpeg"] = Field(
        DEFAULT_ENCODING, description="frame pixels on the wire: raw, zlib, png (lossless) or "
        "jpeg (lossy: trackers would not see the source's pixels)")
    level: int | None = Field(None, ge=0, le=100, description="zlib/png compression level "
                              "0..9 (default 1) or jpeg quality 0..100 (default 95)")
    realtime: bool = Field(False, description="live mode: pace to the source fps, drop late "
                           "frames and frames the pipeline is too far behind for (counted); "
                           "off: as fast as the slowest consumer, nothing lost")
    rate: float | None = Field(None, gt=0.0, le=1000.0, description="offline: publish at "
                               "most this many frames per second (frame f no earlier than "
                               "f / rate s after frame 0), still dropping nothing; none: as "
                               "fast as the consumers (ignored with realtime)")
    frames: int | None = Field(None, ge=1, description="stop after this many frames (none: "
                               "the whole source)")
    window: int = Field(4, ge=0, le=1000, description="credit window K: frame f goes out only "
                        "once tracks of frame f-K have been seen (0: no window)")
    wait: bool = Field(True, description="before frame 0, wait for a merger (liveliness token "
                       "crowdtrack/<stream>/alive/merger/*) and use the credit window; false "
                       "(--no-wait): only wait for a subscriber of every frames key")
    wait_timeout: float = Field(60.0, gt=0.0, le=86400.0, description="stop waiting for "
                                "consumers before frame 0 after this long, s: offline an "
                                "error, realtime a warning (and the frames go out)")
    stall_timeout: float = Field(60.0, gt=0.0, le=86400.0, description="give up when no "
                                 "tracks arrive for this long while the window is full, s")
    zenoh: ZenohOptions = Field(default_factory=ZenohOptions, description="zenoh session")

    @model_validator(mode="after")
    def _check(self) -> IngestConfig:
        if self.tiles is not None:
            parse_tiles(self.tiles)
        if self.level is not None:
            hi = 100 if self.encoding == "jpeg" else 9
            if self.encoding == "raw":
                raise ValueError(f"level {self.level}: the raw encoding has no level")
            if self.level > hi:
                raise ValueError(f"level {self.level} is outside 0..{hi} for {self.encoding}")
        return self


def load_ingest_config(path: str | Path | None) -> IngestConfig:
    """Read a TOML configuration (None: the defaults); InputError names the bad key."""
    return load_model(IngestConfig, path)


def validate_config(data: dict, where: str | None = None) -> IngestConfig:
    """``data`` as an IngestConfig; InputError ``"<where>: <key>: <problem>"``, or
    ``"--<key>: <problem>"`` without ``where`` (values from the command line)."""
    return validate_model(IngestConfig, data, where)
