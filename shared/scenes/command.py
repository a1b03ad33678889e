"""``crowdtrack synth`` (generated scenes) and ``crowdtrack data`` (real data as scenes)."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from crowdtrack.errors import InputError
from crowdtrack.progress import Progress
from crowdtrack.scenes.names import FAMILY_NAMES, PRESET_NAMES, REAL_SCENES

if TYPE_CHECKING:
    import numpy as np

    from crowdtrack.scenes.motion import Motion

__all__ = ["REAL_SCENES", "add_parser", "parse_size", "synthesize"]


def parse_size(text: str) -> tuple[int, int]:
    """``"1280x720"`` -> ``(1280, 720)``; argparse type (each side 64..8192)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not WxH, e.g. 1280x720") from None
    if not (64 <= w <= 8192 and 64 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"{text!r}: width and height must be in 64..8192")
    return w, h


def _scaled(motion: Motion, sx: float, sy: float) -> Motion:
    """``motion`` in an image scaled by ``sx, sy`` (sizes scale by their mean)."""
    import numpy as np

    return replace(
        motion,
        pos=motion.pos * np.array([sx, sy]),
        size=motion.size * (0.5 * (sx + sy)),
    )


def _real_motion(scene: str, args: argparse.Namespace) -> tuple[Motion, np.ndarray, int, int]:
    import cv2

    from crowdtrack.scenes import realdata

    w0, h0, default_size = REAL_SCENES[scene]
    if args.people is not None:
        raise InputError(
            f"--people: {scene} replays real trajectories, so the data sets how many people "
            "there are; drop --people (or use a simulated preset)"
        )
    if args.fps is not None and args.fps != 25:
        raise InputError(f"--fps: {scene} is 25 fps real motion; drop --fps or give 25")
    frames = 300 if args.frames is None else args.frames
    if not 1 <= frames <= 100_000:
        raise InputError(f"--frames: {frames} is outside 1..100000")
    if args.target_size is not None and not 4 <= args.target_size <= 64:
        raise InputError(f"--target-size: {args.target_size:g} px is outside 4..64")
    w, h = args.size or (w0, h0)
    target = (args.target_size or default_size) * (w0 / w + h0 / h) / 2
    if scene == "grand-central":
        motion = realdata.grand_central_motion(frames=frames, target_size=target, seed=args.seed)
        background = realdata.grand_central_background()
    else:
        name = scene.split("-", 1)[1]
        motion = realdata.ucy_motion(name, frames=frames, target_size=target, seed=args.seed)
        background = realdata.ucy_background(name)
    if (w, h) != (w0, h0):
        motion = _scaled(motion, w / w0, h / h0)
        background = cv2.resize(background, (w, h), interpolation=cv2.INTER_AREA)
    return motion, background, w, h


def _family(scene: str, args: argparse.Namespace) -> dict:
    """A scene of the family ``scene`` (a fixed recipe: frames and seed only)."""
    from crowdtrack.scenes.bodies import FamilyRenderer
    from crowdtrack.scenes.families import FAMILIES, family_motion
    from crowdtrack.scenes.scene import write_scene

    fam = FAMILIES[scene]
    for name in ("people", "size", "target_size", "fps"):
        if getattr(args, name) is not None:
            raise InputError(f"--{name.replace('_', '-')}: {scene} is a scene family with a "
                             "fixed recipe (docs/SCENES.md, \"Families\"); give --frames and "
                             "--seed only")
    frames = 300 if args.frames is None else args.frames
    if not 1 <= frames <= 100_000:
        raise InputError(f"--frames: {frames} is outside 1..100000")
    motion, sizes = family_motion(fam, frames, args.seed)
    w, h = fam.size
    renderer = FamilyRenderer(motion, w, h, seed=fam.seed(args.seed), view=fam.view,
                              sizes=sizes, effects=fam.effects)
    meta = {"scene": scene, "kind": "family", "split": fam.split, "about": fam.about,
            "view": fam.view, "codec": fam.codec, "bitrate": fam.bitrate,
            "sizes_px": [round(v, 1) for v in fam.sizes],
            "requested": {"frames": args.frames, "seed": args.seed}}
    return write_scene(motion, args.out, width=w, height=h, seed=fam.seed(args.seed),
                       meta=meta, renderer=renderer, codec=fam.codec, bitrate=fam.bitrate,
                       progress=Progress(f"synth {scene}"))


def synthesize(args: argparse.Namespace) -> dict:
    """Generate the scene ``args.scene`` into ``args.out``; returns its scene.json summary."""
    from crowdtrack.scenes.crowd import PRESETS, layout, simulate
    from crowdtrack.scenes.scene import write_scene

    scene = args.scene
    walls, obstacles = None, None
    if scene in FAMILY_NAMES:
        return _family(scene, args)
    if scene in REAL_SCENES:
        motion, background, w, h = _real_motion(scene, args)
    elif scene in PRESETS:
        w, h = args.size or (None, None)
        motion = simulate(
            scene, people=args.people, frames=args.frames, width=w, height=h,
            target_size=args.target_size, fps=args.fps, seed=args.seed,
        )
        plan = layout(scene, width=w, height=h, target_size=args.target_size)
        walls, obstacles = plan.walls_px(), plan.obstacles_px()
        preset = PRESETS[scene]
        w, h = w or preset.width, h or preset.height
        background = None
    else:
        names = ", ".join(sorted(PRESETS) + sorted(REAL_SCENES) + sorted(FAMILY_NAMES))
        raise InputError(f"unknown scene {scene!r}; choose one of {names}")
    meta = {
        "scene": scene,
        "kind": "real-motion" if scene in REAL_SCENES else "simulated",
        "requested": {k: getattr(args, k) for k in ("people", "frames", "target_size", "fps")},
    }
    return write_scene(
        motion, args.out, width=w, height=h, seed=args.seed, meta=meta, background=background,
        progress=Progress(f"synth {scene}"), walls=walls, obstacles=obstacles,
    )


def _run_synth(args: argparse.Namespace) -> int:
    s = synthesize(args)
    print(
        f"{args.out}: {s['scene']} {s['width']}x{s['height']} {s['frames']} frames "
        f"@ {s['fps']:g} fps; {s['people']} people ({s['seeded']} seeded), "
        f"{s['present_mean']:g} per frame (max {s['present_max']}), "
        f"{s['density_per_mpx']:g}/Mpx, {s['target_size_px']:g} px; {s['seconds']:.1f} s"
    )
    return 0


def _run_data(args: argparse.Namespace) -> int:
    from crowdtrack.scenes.pets import pets2009_scene

    s = pets2009_scene(Path(args.out), target=args.target)
    print(
        f"{args.out}: PETS 2009 S2.L1 {s['width']}x{s['height']} {s['frames']} frames "
        f"@ {s['fps']:g} fps; {s['people']} people ({s['seeded']} seeded), "
        f"tracked by the {'head' if args.target == 'head' else 'body box'}; births.csv for "
        "the others"
    )
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``synth`` and ``data``."""
    names = sorted(PRESET_NAMES) + sorted(REAL_SCENES) + sorted(FAMILY_NAMES)
    tune = sorted(n for n, s in FAMILY_NAMES.items() if s == "tune")
    report = sorted(n for n, s in FAMILY_NAMES.items() if s == "report")
    p = sub.add_parser(
        "synth",
        help="generate a crowd scene: video, ground truth and seeds",
        description=(
            "Generate a crowd scene directory (video.mp4, gt.csv, seeds.csv, scene.json). "
            f"Simulated presets: {', '.join(sorted(PRESET_NAMES))}. Real-motion scenes (real "
            f"trajectories rendered on real backgrounds): {', '.join(sorted(REAL_SCENES))}. "
            f"Scene families (another renderer, cameras, codecs; docs/SCENES.md): tuning "
            f"{', '.join(tune)}; report {', '.join(report)}. "
            "Options left out take the scene's default. Same seed, same bytes."
        ),
    )
    p.add_argument("scene", metavar="SCENE", choices=names, help=f"one of: {', '.join(names)}")
    p.add_argument("--out", required=True, type=Path, help="scene directory to write")
    p.add_argument("--people", type=int, help="people in the scene at once (simulated only)")
    p.add_argument("--frames", type=int, help="number of frames (default: the scene's)")
    p.add_argument("--size", type=parse_size, metavar="WxH", help="video size in pixels")
    p.add_argument("--target-size", type=float, metavar="PX",
                   help="a person's size (shoulder width) in pixels")
    p.add_argument("--fps", type=float, help="frames per second (simulated only)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.set_defaults(run=_run_synth)

    d = sub.add_parser(
        "data",
        help="turn a real dataset into a scene directory",
        description=(
            "Write a real dataset as a scene directory. pets2009: the PETS 2009 S2.L1 video "
            "with a head point per person from its ground truth, seeds from frame 0."
        ),
    )
    d.add_argument("dataset", choices=["pets2009"], help="the dataset")
    d.add_argument("--out", required=True, type=Path, help="scene directory to write")
    d.add_argument("--target", choices=["head", "body"], default="head",
                   help="track people by their head point and box (default) or by the "
                   "annotation's whole-body box")
    d.set_defaults(run=_run_data)
