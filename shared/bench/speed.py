"""``crowdtrack bench speed``: cost per target and frames/s against OpenCV's KCF (SPEC §5).

For each scene (``--scene``: ``stadium``, people queueing at gates, median ~0.5 px
a frame; ``crossing``, two streams walking through each other at ~1.3 m/s, median
~2.3 px a frame at 1,000 people; default both) and each requested number of targets
(default 100, 300, 1,000, 2,500) a 1920x1080 scene with 16 px people (SPEC's box size
for the KCF figure) is generated, with ``--people`` calibrated so the number of seeded
targets (people in frame 0) comes close to the request. On it, in one run:

- the crowdtrack tracker (:func:`crowdtrack.tracking.command.run_tracker`, default
  :class:`~crowdtrack.tracking.config.TrackerConfig`) on the first ``--frames`` frames;
- the baseline, one ``cv2.legacy.TrackerKCF`` per seed (``shared/bench/opencv_kcf.py``,
  run by the baseline venv's python, since opencv-contrib and the project's
  opencv-python-headless clash) on the first ``--baseline-frames`` frames.

Timing is of the tracking only, decoding excluded for both: the baseline times its
decoding separately; for crowdtrack, whose ``run_tracker`` decodes inside its timed
loop, the decoding of the same frames is timed on its own just before and subtracted.
``ms/target-frame`` = ``1000 x seconds / (frames x targets)`` with frame 0 (the
initialisation) counted as a frame, for both; the JSON also has the process CPU time
of the same sections (``cpu_ms_per_target_frame``: less sensitive to other jobs on a
shared machine, and shows whether OpenCV's thread pool used the second core). The speed
ratio is OpenCV's ms per target-frame over crowdtrack's, so it stays comparable when the
spans differ. ``fps_end_to_end`` (column ``e2e frames/s``) is frames over the wall
seconds of the whole ``run_tracker`` call, decoding included (its own ``seconds``: after
the warm-up run, so without Python start-up and imports, and without opening the video);
for the baseline, frames over its tracking plus its own decoding seconds.
Accuracy (``acc@15``, :func:`crowdtrack.eval.evaluate`) is reported on each tracker's
own span and on the common span (the first ``min(frames, baseline_frames)`` frames;
the tracker is causal, so crowdtrack's first K frames are what a K-frame run gives).

Threads: the command line sets OPENBLAS/OMP/MKL_NUM_THREADS=1 unless the environment
says otherwise; the baseline gets the same environment. OpenCV's own thread pool is
left at its default on both sides; everything is recorded in the JSON.

More measurements, each on request, alone or together (with ``--fft-floor`` alone
nothing else runs; otherwise the comparison above runs too):

- ``--stages``: a separate profiled crowdtrack run per scene and size, wall ms per
  frame in each stage of the tracker (:mod:`crowdtrack.bench.stages`);
- ``--scaling``: cost per target against people at a fixed density and against
  density at a fixed count (:mod:`crowdtrack.bench.scaling`), ``--plot PNG``;
- ``--fft-floor``: this machine's batched FFT throughput (:mod:`crowdtrack.bench.fftfloor`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from crowdtrack.bench.table import format_table, write_json
from crowdtrack.errors import CrowdtrackError, InputError

__all__ = [
    "DEFAULT_BASELINE_PYTHON",
    "DEFAULT_TARGETS",
    "OPENCV_KCF_SCRIPT",
    "QUICK",
    "SCENES",
    "parse_scenes",
    "parse_targets",
    "run_speed",
]

DEFAULT_TARGETS = (100, 300, 1000, 2500)
#: The simulated scenes measured (``--scene``), in the default order.
SCENES = ("stadium", "crossing")
#: The baseline script (run by the baseline venv's python, never imported).
OPENCV_KCF_SCRIPT = Path(__file__).with_name("opencv_kcf.py")
#: Where ``scripts/baseline-env`` puts the baseline venv (the repository root's).
DEFAULT_BASELINE_PYTHON = Path(__file__).resolve().parents[2] / ".venv-opencv-kcf/bin/python"
#: ``--quick``: tiny scenes for tests (targets, frames, baseline frames, size, target px).
QUICK = {"targets": (20, 40), "frames": 4, "baseline_frames": 3, "size": (640, 360),
         "target_size": 8.0}
_FULL = {"size": (1920, 1080), "target_size": 16.0}
_SCALING_FRAMES = 30  # --scaling's default frames per point
_SCALING_SCENE = "crossing"  # --scaling's scene unless --scene names one
_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_SETUP = "scripts/baseline-env"


def parse_targets(text: str) -> tuple[int, ...]:
    """``"100,300,1000"`` -> ``(100, 300, 1000)``; argparse type (1..20000 each)."""
    try:
        vals = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a comma-separated list of integers, e.g. 100,300,1000") from None
    if not vals or any(not 1 <= v <= 20000 for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r}: each number must be in 1..20000")
    return vals


def parse_scenes(text: str) -> tuple[str, ...]:
    """``"stadium,crossing"`` -> ``("stadium", "crossing")``; argparse type (names in
    :data:`SCENES`)."""
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [n for n in names if n not in SCENES]
    if not names or bad:
        raise argparse.ArgumentTypeError(
            f"{text!r}: unknown scene {bad[0] if bad else '(none)'!r}; choose from "
            f"{', '.join(SCENES)} (repeat --scene or give a comma list)")
    return names


# --------------------------------------------------------------------------- scenes


def _synth(out: Path, people: int, frames: int, size: tuple[int, int], target_size: float,
           seed: int, scene: str) -> dict:
    from crowdtrack.scenes.command import synthesize

    return synthesize(argparse.Namespace(scene=scene, out=out, people=people, frames=frames,
                                         size=size, target_size=target_size, fps=None,
                                         seed=seed))


def _scene(out: Path, targets: int, frames: int, size: tuple[int, int], target_size: float,
           seed: int, scene: str = "stadium") -> tuple[dict, int]:
    """Generate ``scene`` (``width x height`` px ``size``, people of ``target_size`` px)
    with ``--people`` tuned so ``seeded`` is close to ``targets``.

    Probes 2-frame scenes (up to 4) and scales ``people`` by ``targets / seeded``
    until within 1 % (or one target); returns the full scene's summary and the
    ``people`` used. The full scene's seeded count may still differ slightly from
    the probe's (camera jitter moves people across the image border)."""
    people, tol = targets, max(1, round(0.01 * targets))
    for _ in range(4):
        got = _synth(out, people, 2, size, target_size, seed, scene)["seeded"]
        if abs(got - targets) <= tol:
            break
        people = max(1, round(people * targets / max(got, 1)))
    return _synth(out, people, frames, size, target_size, seed, scene), people


# --------------------------------------------------------------------------- trackers


def _decode_seconds(video: Path, frames: int) -> float:
    """Wall time to decode the first ``frames`` frames with crowdtrack's reader."""
    from crowdtrack.io.video import open_video

    t = time.perf_counter()
    _, stream = open_video(video)
    for f, _img in enumerate(stream, start=1):
        if f >= frames:
            break
    stream.close()
    return time.perf_counter() - t


def _run_crowdtrack(video: Path, seeds_path: Path, frames: int):
    """Track with the default configuration; returns (tracks, JSON-ready timing dict).

    ``seconds``/``fps``: tracking only (the decoding of the same frames, timed just
    before, subtracted); ``fps_end_to_end`` (= ``fps_with_decode``): frames over
    ``run_tracker``'s own wall seconds, decoding included."""
    import cv2

    from crowdtrack.io.tables import read_seeds
    from crowdtrack.progress import Progress
    from crowdtrack.tracking.command import run_tracker
    from crowdtrack.tracking.config import TrackerConfig

    seeds = read_seeds(seeds_path)
    run_tracker(str(video), seeds, TrackerConfig(), frames=2)  # warm-up: lazy imports, caches
    cpu = time.process_time()
    decode = _decode_seconds(video, frames)
    decode_cpu = time.process_time() - cpu
    load = os.getloadavg()
    cpu = time.process_time()
    tracks, s = run_tracker(str(video), seeds, TrackerConfig(), frames=frames,
                            progress=Progress(f"crowdtrack {len(seeds)} targets"))
    cpu = time.process_time() - cpu - decode_cpu
    tracking = max(s["seconds"] - decode, 1e-9)
    timing = {
        "tracker": "crowdtrack",
        "summary": s,
        "decode_seconds": decode,
        "seconds": tracking,
        "frames": s["frames"],
        "targets": s["targets"],
        "ms_per_target_frame": 1e3 * tracking / max(s["frames"] * s["targets"], 1),
        "fps": s["frames"] / tracking,
        "fps_with_decode": s["fps"],
        "fps_end_to_end": s["frames"] / max(s["seconds"], 1e-9),
        "cpu_seconds": cpu,
        "cpu_ms_per_target_frame": 1e3 * cpu / max(s["frames"] * s["targets"], 1),
        "cv2_threads": cv2.getNumThreads(),
        "threads_env": {v: os.environ.get(v) for v in _THREAD_VARS},
        "load_before": load,
        "load_after": os.getloadavg(),
    }
    return tracks, timing


def _baseline_env() -> dict:
    env = dict(os.environ)
    for v in _THREAD_VARS:
        env.setdefault(v, "1")
    return env


def probe_baseline(python: Path) -> tuple[bool, str]:
    """Whether ``python`` exists and its cv2 has ``legacy.TrackerKCF_create``;
    ``(ok, OpenCV version or the reason it cannot be used)``."""
    if not Path(python).is_file():
        return False, f"{python} does not exist"
    try:
        r = subprocess.run(
            [str(python), "-c", "import cv2; cv2.legacy.TrackerKCF_create; "
             "print(cv2.__version__)"],
            capture_output=True, text=True, timeout=120, env=_baseline_env(),
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"{python} cannot be run ({exc})"
    if r.returncode != 0:
        last = (r.stderr.strip().splitlines() or ["failed"])[-1]
        return False, f"{python}: its cv2 has no legacy.TrackerKCF ({last})"
    return True, r.stdout.strip()


def _run_baseline(python: Path, video: Path, seeds: Path, frames: int, workdir: Path):
    """Run ``opencv_kcf.py``; returns (tracks, its timing dict)."""
    from crowdtrack.io.tables import read_tracks

    out, js = workdir / "opencv_kcf.csv", workdir / "opencv_kcf.json"
    cmd = [str(python), str(OPENCV_KCF_SCRIPT), str(video), "--seeds", str(seeds),
           "--out", str(out), "--frames", str(frames), "--json", str(js)]
    load = os.getloadavg()
    r = subprocess.run(cmd, capture_output=True, text=True, env=_baseline_env())
    if r.returncode != 0:
        last = (r.stderr.strip().splitlines() or [f"exit status {r.returncode}"])[-1]
        raise CrowdtrackError(f"OpenCV KCF baseline failed: {last}")
    timing = json.loads(js.read_text())
    timing.update(load_before=load, load_after=os.getloadavg(), command=cmd)
    timing["fps_end_to_end"] = timing["frames"] / max(
        timing["seconds"] + timing.get("decode_seconds", 0.0), 1e-9)
    return read_tracks(out), timing


# --------------------------------------------------------------------------- scoring


def _first(table, frames: int):
    """Rows of ``table`` (GroundTruth or Tracks) with ``frame < frames``."""
    from dataclasses import fields, replace

    keep = table.frame < frames
    return replace(table, **{f.name: getattr(table, f.name)[keep] for f in fields(table)
                             if getattr(table, f.name) is not None})


def _score(gt, tracks, frames: int) -> dict:
    """evaluate() on the first ``frames`` frames; the JSON dict of the result."""
    from crowdtrack.eval import evaluate

    return evaluate(_first(gt, frames), _first(tracks, frames)).to_dict()


# --------------------------------------------------------------------------- command


def _code() -> dict:
    """The commit measured and the files changed in the work tree (``git``; {} without it)."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=30)
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain"],
                                capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return {}
    if head.returncode != 0:
        return {}
    return {"commit": head.stdout.strip(),
            "changed": [ln[3:] for ln in status.stdout.splitlines() if ln[:2] != "??"]}


def _scene_names(args: argparse.Namespace) -> tuple[str, ...]:
    """``--scene`` (repeatable, each a comma list) flattened, in order, without repeats;
    default :data:`SCENES`."""
    given = [name for group in (getattr(args, "scene", None) or []) for name in group]
    return tuple(dict.fromkeys(given)) or SCENES


def _settings(args: argparse.Namespace) -> dict:
    q = QUICK if args.quick else {}
    scenes = _scene_names(args)
    scaling = bool(getattr(args, "scaling", False))
    return {
        "scene": ",".join(scenes),
        "scenes": scenes,
        "targets": tuple(args.targets or q.get("targets", DEFAULT_TARGETS)),
        "frames": args.frames or q.get("frames", 100),
        "baseline_frames": args.baseline_frames or q.get("baseline_frames", 50),
        "size": q.get("size", _FULL["size"]),
        "target_size": args.target_size or q.get("target_size", _FULL["target_size"]),
        "seed": args.seed,
        "quick": bool(args.quick),
        "stages": bool(getattr(args, "stages", False)),
        "scaling": scaling,
        "scaling_frames": (args.frames or q.get("frames", _SCALING_FRAMES)) if scaling else None,
        "scaling_scene": (scenes[0] if getattr(args, "scene", None) else _SCALING_SCENE)
        if scaling else None,
        "fft_floor": bool(getattr(args, "fft_floor", False)),
    }


def _check(cfg: dict, plot: str | None) -> None:
    """One-line InputErrors for settings that cannot run."""
    for name in ("frames", "baseline_frames"):
        if cfg[name] < 2:
            raise InputError(f"--{name.replace('_', '-')}: {cfg[name]} must be >= 2 "
                             "(frame 0 only initialises)")
    if plot and not cfg["scaling"]:
        raise InputError("--plot: draws the --scaling curves; give --scaling too")
    if plot and not Path(plot).parent.is_dir():
        raise InputError(f"--plot {plot}: folder {Path(plot).parent} does not exist")


def run_speed(args: argparse.Namespace) -> int:
    """Run what the options ask for (the comparison unless only ``--fft-floor``; then
    ``--stages``, ``--scaling``, ``--fft-floor``), print the tables, write JSON."""
    cfg = _settings(args)
    code = _code()  # before the run: the tracker's files may change while it runs
    _check(cfg, getattr(args, "plot", None))
    out = {"benchmark": "speed", "settings": cfg, "code": code,
           "threads_env": {v: os.environ.get(v) for v in _THREAD_VARS}}
    compare = cfg["stages"] or cfg["scaling"] or not cfg["fft_floor"]
    with tempfile.TemporaryDirectory(prefix="crowdtrack-speed-") as tmp:
        root = Path(args.out) if args.out else Path(tmp)
        if compare:
            out.update(_compare(cfg, args, root))
        if cfg["scaling"]:
            from crowdtrack.bench.scaling import run_scaling

            out["scaling"] = run_scaling(
                {"scene": cfg["scaling_scene"], "frames": cfg["scaling_frames"],
                 "target_size": cfg["target_size"], "seed": cfg["seed"], "quick": cfg["quick"]},
                root, plot=getattr(args, "plot", None))
    if cfg["fft_floor"]:
        out["fft_floor"] = _fft_floor(cfg["quick"])
    if args.json:
        write_json(Path(args.json), out)
    return 0


# --------------------------------------------------------------------------- comparison


def _baseline(args: argparse.Namespace) -> dict:
    """Whether the OpenCV KCF baseline can run (the JSON's ``baseline``); prints a note
    to stderr when it cannot."""
    python = Path(args.baseline_python) if args.baseline_python else DEFAULT_BASELINE_PYTHON
    have, info = probe_baseline(python)
    note = None
    if not have:
        note = (f"note: no OpenCV KCF baseline: {info}. Create its venv with `{_SETUP}` "
                f"(or pass --baseline-python PATH); running crowdtrack only.")
        print(note, file=sys.stderr)
    return {"python": str(python), "available": have, "opencv": info if have else None,
            "note": note}


def _measure(scene: str, n: int, cfg: dict, base: dict, root: Path, keep: bool):
    """Both trackers (crowdtrack, and the baseline when available) on one generated
    scene of ``n`` seeded targets; with ``--stages`` also a profiled crowdtrack run.
    Returns (run dict, stage profile dict or None)."""
    from crowdtrack.io.tables import read_ground_truth, read_seeds

    common = min(cfg["frames"], cfg["baseline_frames"])
    d = root / f"{scene}-{n}"
    frames = max(cfg["frames"], cfg["baseline_frames"] if base["available"] else 0)
    summary, people = _scene(d, n, frames, cfg["size"], cfg["target_size"], cfg["seed"], scene)
    gt = read_ground_truth(d / "gt.csv")
    video, seeds = d / "video.mp4", d / "seeds.csv"
    tracks, ct = _run_crowdtrack(video, seeds, cfg["frames"])
    ct["eval"] = _score(gt, tracks, ct["frames"])
    ct["eval_common"] = ct["eval"] if common == ct["frames"] else _score(gt, tracks, common)
    run = {"scene_name": scene, "targets_requested": n, "people": people,
           "seeded": summary["seeded"], "scene": summary, "crowdtrack": ct}
    if keep:
        from crowdtrack.io.tables import write_tracks

        write_tracks(d / "crowdtrack.csv", tracks)
    if base["available"]:
        kcf_tracks, cv = _run_baseline(Path(base["python"]), video, seeds,
                                       cfg["baseline_frames"], d)
        cv["eval"] = _score(gt, kcf_tracks, cv["frames"])
        cv["eval_common"] = cv["eval"] if common == cv["frames"] else \
            _score(gt, kcf_tracks, common)
        run["opencv_kcf"] = cv
        run["speed_ratio"] = cv["ms_per_target_frame"] / ct["ms_per_target_frame"]
    profile = None
    if cfg["stages"]:
        from crowdtrack.bench.stages import profile_run
        from crowdtrack.tracking.config import ComputeConfig, TrackerConfig

        # one thread, stage after stage: each stage's own cost, none hidden behind another
        one = TrackerConfig().model_copy(update={"compute": ComputeConfig(threads=1)})
        profile = {"scene": scene, "targets_requested": n,
                   **profile_run(video, read_seeds(seeds), cfg["frames"], config=one,
                                 decode_seconds=_decode_seconds)}
    return run, profile


def _compare(cfg: dict, args: argparse.Namespace, root: Path) -> dict:
    """The side-by-side comparison over every scene and size; prints its table (and
    the stage table with ``--stages``); returns its part of the JSON."""
    base = _baseline(args)
    common = min(cfg["frames"], cfg["baseline_frames"])
    rows, runs, profiles = [], [], []
    for scene in cfg["scenes"]:
        for n in cfg["targets"]:
            run, profile = _measure(scene, n, cfg, base, root, keep=bool(args.out))
            runs.append(run)
            rows += [_row(run, side) for side in ("crowdtrack", "opencv_kcf") if side in run]
            if profile is not None:
                profiles.append(profile)
    _print_compare(rows, cfg, base, common)
    out = {"common_frames": common, "baseline": base, "rows": rows, "runs": runs}
    if cfg["stages"]:
        _print_stages(profiles)
        out["stages"] = profiles
    return out


def _print_compare(rows: list[dict], cfg: dict, base: dict, common: int) -> None:
    headers = ["scene", "targets", "tracker", "frames", "ms/target-frame", "frames/s",
               "e2e frames/s", "acc@15", f"acc@15 first {common}", "lost", "OpenCV/crowdtrack"]
    table = [["" if r[k] is None else r[k] for k in _ROW_KEYS] for r in rows]
    print(format_table(headers, table))
    print(f"ms/target-frame and frames/s: tracking only (decoding excluded), frame 0's "
          f"initialisation counted as a frame; e2e frames/s: decoding included (after "
          f"start-up; OpenCV KCF: its tracking plus its own decoding); crowdtrack on "
          f"{cfg['frames']} frames"
          + (f", OpenCV KCF on {cfg['baseline_frames']}" if base["available"] else "")
          + f"; acc@15 on each tracker's own frames and on the first {common}; lost = "
          "share of seeded targets lost for good; ratio per target-frame.")
    if base["note"]:
        print(base["note"])


def _print_stages(profiles: list[dict]) -> None:
    from crowdtrack.bench.stages import STAGE_NAMES, table_row

    headers = ["scene", "targets", *STAGE_NAMES, "total"]
    print(format_table(headers, [[p["scene"], p["targets"], *table_row(p)] for p in profiles]))
    print("stages: wall ms per frame of a separate crowdtrack run on one thread "
          "(compute.threads = 1: stage after stage, nothing overlapped) with every stage "
          "timed (exclusive: a stage called inside another is not counted twice); other = "
          "the run's wall time minus the stages; decoding included in total.")
    for p in profiles:
        if p["missing"]:
            print(f"stages ({p['scene']} {p['targets']}): not found, not timed: "
                  + ", ".join(p["missing"]))
        if p["decode_source"] != "in run":
            print(f"stages ({p['scene']} {p['targets']}): decode timed {p['decode_source']}")


def _fft_floor(quick: bool) -> dict:
    """Measure and print the FFT floor (small batches with ``quick``); its JSON dict."""
    from crowdtrack.bench import fftfloor

    params = fftfloor.QUICK if quick else fftfloor.DEFAULT
    rows = fftfloor.fft_floor(**params)
    print(format_table(fftfloor.TABLE_HEADERS, fftfloor.table_rows(rows)))
    print("fft floor: scipy.fft on float32 batches, us per 2-D transform (best of "
          f"{params['repeats']}); GFLOP/s counts 2.5 N log2 N per real N-point transform, "
          "N = W x W.")
    return {"settings": params, "flops_per_transform": "2.5 N log2 N, N = W*W", "rows": rows}


_ROW_KEYS = ("scene", "targets", "tracker", "frames", "ms_per_target_frame", "fps",
             "fps_end_to_end", "acc15", "acc15_common", "lost", "ratio")


def _row(run: dict, side: str) -> dict:
    """One table row (a dict keyed by :data:`_ROW_KEYS`) of ``run``'s ``side``."""
    t = run[side]
    ratio = run.get("speed_ratio")
    return {
        "scene": run["scene_name"],
        "targets": t["targets"],
        "tracker": "crowdtrack" if side == "crowdtrack" else "OpenCV KCF",
        "frames": t["frames"],
        "ms_per_target_frame": t["ms_per_target_frame"],
        "fps": t["fps"],
        "fps_end_to_end": t.get("fps_end_to_end"),
        "acc15": t["eval"]["accuracy"]["acc@15"],
        "acc15_common": t["eval_common"]["accuracy"]["acc@15"],
        "lost": t["eval"]["lost_for_good"]["share"],
        "ratio": ratio if side == "crowdtrack" else None,
    }
