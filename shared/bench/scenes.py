"""``crowdtrack bench scenes``: generate every scene at its defaults and tabulate it."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from crowdtrack.bench.table import format_table, write_json

__all__ = ["run_scenes"]

_COLUMNS = [
    ("scene", "scene"), ("size", None), ("frames", "frames"), ("people", "people"),
    ("seeded", "seeded"), ("per frame", "present_mean"), ("max", "present_max"),
    ("per Mpx", "density_per_mpx"), ("px", "target_size_px"), ("look-alike", "lookalike_share"),
    ("PSNR dB", "codec_psnr_db"), ("seconds", "seconds"),
]


def run_scenes(args: argparse.Namespace) -> int:
    """Generate each scene into ``args.out`` (a temporary folder by default) and report."""
    from crowdtrack.scenes.command import REAL_SCENES, synthesize
    from crowdtrack.scenes.crowd import PRESETS

    names = args.scenes or [*PRESETS, *REAL_SCENES]
    with tempfile.TemporaryDirectory(prefix="crowdtrack-bench-") as tmp:
        root = Path(args.out) if args.out else Path(tmp)
        results = []
        for name in names:
            ns = argparse.Namespace(scene=name, out=root / name, people=None, frames=args.frames,
                                    size=None, target_size=None, fps=None, seed=args.seed)
            results.append(synthesize(ns))
    rows = [
        [f"{r['width']}x{r['height']}" if key is None else r[key] for _, key in _COLUMNS]
        for r in results
    ]
    print(format_table([h for h, _ in _COLUMNS], rows))
    if args.json:
        write_json(Path(args.json), {"benchmark": "scenes", "scenes": results})
    return 0
