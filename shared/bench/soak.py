"""``crowdtrack bench soak``: an hour of a generated crowd through real processes.

A long scene with steady arrivals and departures (default: ``crossing`` at
640x360, 80 people in the image at once, 10 fps, ``--minutes`` 60 = 36,000
frames, ~13,000 distinct people) is generated in bounded memory
(:mod:`crowdtrack.bench.longscene`) into ``WORK/scene`` (kept and reused when the
parameters match), then streamed by ``crowdtrack ingest --realtime`` (paced to
the scene's fps, late frames dropped and counted: an hour of scene takes an
hour) through ``--workers`` tracker workers and a merger on a loopback zenoh
mesh (:class:`crowdtrack.bench.procs.Pipeline`). Births: the system's default
(whatever ingest/tracker/merger do with no births option), or with
``--births-from-gt`` the scene's ``births.csv`` (every person first in the image
after frame 0, at that frame) given to ingest as ``--births``.

Measured: resident memory (VmRSS, :func:`crowdtrack.bench.procs.rss_kib`) of
every process at start (when frame 0's tracks arrive), every ``--sample-every``
seconds and at the end; targets alive in each frame (the track stream, rows not
``ended``) next to the people in the image (ground truth); ids re-issued
(:func:`ids_reissued`: an id that ends or vanishes and later comes back; must be
0); track ids that were on more than one person (:func:`people_per_id`); frames
dropped (ingest's counters) and frames missing from the track stream.

The merger runs without ``--out`` (it would hold every row of the hour in memory
until it exits, which is not what a days-long service does); the benchmark's own
session records the stream into ``WORK/stream.npz``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from crowdtrack.bench.table import format_table, write_json
from crowdtrack.errors import CrowdtrackError

__all__ = ["StreamRecorder", "alive_per_frame", "ids_reissued", "people_per_id", "run_soak",
           "summarise_rss"]


class StreamRecorder:
    """Keeps every Tracks message's rows compactly (frame, id, x, y, state), thread-safe;
    the first arrival time (``time.monotonic()``, s) of every frame."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._parts: list[tuple] = []
        self.arrived: dict[int, float] = {}
        self.last_frame = -1

    def __call__(self, m) -> None:
        now = time.monotonic()
        with self._lock:
            if m.frame in self.arrived:  # a re-sent frame (merger restart): keep the first
                return
            self.arrived[m.frame] = now
            self.last_frame = max(self.last_frame, m.frame)
            self._parts.append((np.full(len(m), m.frame, np.int64), m.ids.copy(),
                                m.x.astype(np.float32), m.y.astype(np.float32),
                                m.state.copy()))

    def arrays(self) -> dict[str, np.ndarray]:
        """``frame, id, x, y, state`` arrays of every row so far, sorted by frame then id."""
        with self._lock:
            parts = list(self._parts)
        if not parts:
            return {"frame": np.zeros(0, np.int64), "id": np.zeros(0, np.int64),
                    "x": np.zeros(0, np.float32), "y": np.zeros(0, np.float32),
                    "state": np.zeros(0, np.uint8)}
        cols = [np.concatenate([p[i] for p in parts]) for i in range(5)]
        order = np.lexsort((cols[1], cols[0]))
        return dict(zip(("frame", "id", "x", "y", "state"), (c[order] for c in cols),
                        strict=True))


def alive_per_frame(frame: np.ndarray, state: np.ndarray, frames: int) -> np.ndarray:
    """``(frames,)`` targets in each frame's tracks that are not ended (state != 3)."""
    live = np.asarray(state) != 3
    return np.bincount(np.asarray(frame)[live], minlength=frames)[:frames]


def ids_reissued(frame: np.ndarray, ids: np.ndarray, state: np.ndarray) -> dict:
    """Ids that come back: after an ``ended`` row (state 3), or after a frame of the
    stream without them (a gap of presence).

    ``frame``, ``ids``, ``state`` are the stream's rows (any order). Frames absent
    from the stream altogether (dropped) are not counted as gaps. Returns
    ``{"after_end": n, "after_gap": n, "examples": [id, ...]}`` (up to 10 ids)."""
    frame, ids, state = np.asarray(frame), np.asarray(ids), np.asarray(state)
    if ids.size == 0:
        return {"after_end": 0, "after_gap": 0, "examples": []}
    present = np.unique(frame)
    rank = np.searchsorted(present, frame)  # index among the stream's frames
    order = np.lexsort((rank, ids))
    i, r, s = ids[order], rank[order], state[order]
    same = i[1:] == i[:-1]
    after_end = same & (s[:-1] == 3)
    after_gap = same & (r[1:] - r[:-1] > 1)
    bad_end = np.unique(i[1:][after_end])
    bad_gap = np.unique(i[1:][after_gap])
    return {"after_end": int(bad_end.size), "after_gap": int(bad_gap.size),
            "examples": sorted(set(bad_end.tolist()) | set(bad_gap.tolist()))[:10]}


def people_per_id(track: dict[str, np.ndarray], gt: dict[str, np.ndarray], *,
                  radius: float = 15.0) -> dict:
    """Match each frame's live tracks to its ground-truth people (one to one, nearest
    first within ``radius`` px, Hungarian) and count track ids matched to more than one
    person over their life, and those whose later person came after the earlier one had
    left the image (the id carried over to somebody else at a different time).

    ``track``: ``frame, id, x, y, state`` arrays; ``gt``: ``frame, id, x, y`` arrays.
    Returns counts plus ``matched_share`` (share of live track rows matched)."""
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    tf, ti = np.asarray(track["frame"]), np.asarray(track["id"])
    live = np.asarray(track["state"]) != 3
    tf, ti = tf[live], ti[live]
    txy = np.column_stack([track["x"], track["y"]])[live].astype(np.float64)
    gf, gi = np.asarray(gt["frame"]), np.asarray(gt["id"])
    gxy = np.column_stack([gt["x"], gt["y"]]).astype(np.float64)
    t_bounds = np.searchsorted(tf, np.arange(int(max(tf.max(initial=-1), gf.max(initial=-1)))
                                             + 2))
    g_bounds = np.searchsorted(gf, np.arange(len(t_bounds)))
    last_seen = {}  # gt id -> last frame in the image
    for f, k in zip(gf, gi, strict=True):
        last_seen[int(k)] = int(f)
    people: dict[int, dict[int, tuple[int, int]]] = {}  # track id -> person -> (first, last)
    matched = 0
    for f in range(len(t_bounds) - 1):
        a0, a1, b0, b1 = t_bounds[f], t_bounds[f + 1], g_bounds[f], g_bounds[f + 1]
        if a0 == a1 or b0 == b1:
            continue
        d = cdist(txy[a0:a1], gxy[b0:b1])
        rows, cols = linear_sum_assignment(np.where(d <= radius, d, 1e6))
        ok = d[rows, cols] <= radius
        matched += int(ok.sum())
        for r, c in zip(rows[ok], cols[ok], strict=True):
            tid, pid = int(ti[a0 + r]), int(gi[b0 + c])
            span = people.setdefault(tid, {}).get(pid)
            people[tid][pid] = (f, f) if span is None else (span[0], f)
    several = [t for t, p in people.items() if len(p) > 1]
    later = 0
    for t in several:
        spans = sorted(people[t].items(), key=lambda kv: kv[1][0])
        if any(spans[j][1][0] > last_seen[spans[j - 1][0]] for j in range(1, len(spans))):
            later += 1
    return {"ids_matched": len(people), "ids_on_several_people": len(several),
            "ids_carried_to_a_later_person": later,
            "matched_share": matched / int(live.sum()) if live.any() else None}


def summarise_rss(samples: list[dict]) -> dict[str, dict]:
    """Per process: RSS (KiB) at the first and last sample it was alive in, its maximum,
    and the growth between the first and last. ``samples``: ``{"t", "rss": {name: KiB}}``."""
    out: dict[str, dict] = {}
    for s in samples:
        for name, kib in s["rss"].items():
            if kib is None:
                continue
            r = out.setdefault(name, {"start_kib": kib, "start_t": s["t"], "max_kib": kib})
            r["end_kib"], r["end_t"] = kib, s["t"]
            r["max_kib"] = max(r["max_kib"], kib)
    for r in out.values():
        r["growth_kib"] = r["end_kib"] - r["start_kib"]
    return out


def _scene(args: argparse.Namespace, folder: Path, frames: int) -> dict:
    from crowdtrack.bench.longscene import write_long_scene

    w, h = (int(v) for v in args.size.split("x"))
    want = {"people": args.people, "frames": frames, "target_size": args.target_size,
            "fps": args.fps}
    meta = folder / "scene.json"
    if meta.is_file() and (folder / "video.mp4").is_file():
        have = json.loads(meta.read_text())
        if (have.get("requested") == want and have.get("scene") == args.scene
                and (have.get("width"), have.get("height")) == (w, h)
                and have.get("seed") == args.seed):
            print(f"soak: reusing the scene in {folder}", flush=True)
            return have
    print(f"soak: generating {args.scene} {args.size}, {frames} frames at {args.fps:g} fps "
          f"into {folder}", flush=True)
    return write_long_scene(args.scene, folder, people=args.people, frames=frames, width=w,
                            height=h, target_size=args.target_size, fps=args.fps,
                            seed=args.seed)


def _ingest_counters(log: str) -> dict:
    m = re.search(r"(\d+) frames published.*?dropped (\d+) \((\d+) late, (\d+) pipeline "
                  r"behind\)", log)
    if not m:
        return {}
    return {"published": int(m[1]), "dropped": int(m[2]), "late": int(m[3]),
            "behind": int(m[4])}


def run_soak(args: argparse.Namespace) -> int:
    """Generate (or reuse) the scene, run it, sample, analyse, print, write ``--json``."""
    from crowdtrack.bench.procs import Pipeline, rss_kib
    from crowdtrack.io.tables import read_seeds
    from crowdtrack.tiling import parse_tiles, round_robin
    from crowdtrack.tracking.config import TrackerConfig
    from crowdtrack.tracking.tiled import crop_margin, stream_size

    frames = args.frames or int(round(args.minutes * 60 * args.fps))
    with tempfile.TemporaryDirectory(prefix="crowdtrack-bench-soak-") as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        scene = _scene(args, work / "scene", frames)
        folder = work / "scene"
        seeds = read_seeds(folder / "seeds.csv")
        cfg = TrackerConfig()
        size = stream_size(seeds)
        margin = crop_margin(cfg, size)
        rows, cols = parse_tiles(args.tiles)
        workers = min(args.workers, rows * cols)
        stream = "soak"
        tiles = ["--stream", stream, "--tiles", args.tiles]
        names = ["merger", *[f"w{w}" for w in range(workers)], "ingest"]
        ingest_args = ["ingest", str(folder / "video.mp4"), *tiles, "--seeds",
                       str(folder / "seeds.csv"), "--margin", str(margin), "--frames",
                       str(frames), *([] if args.offline else ["--realtime"]),
                       *(["--births", str(folder / "births.csv")] if args.births_from_gt
                         else [])]
        rec = StreamRecorder()
        samples: list[dict] = []
        errors: list[str] = []
        t0 = time.monotonic()
        births = "births.csv (--births-from-gt)" if args.births_from_gt else "system default"
        print(f"soak: {frames} frames ({frames / args.fps / 60:.1f} min of scene), "
              f"{'offline' if args.offline else 'realtime'}, {args.tiles} tiles on {workers} "
              f"workers, births: {births}; logs in {work}", flush=True)
        with Pipeline(work, stream, names, on_tracks=rec, stop_timeout=120.0) as p:
            p.start("merger", ["merger", *tiles, "--stats", str(work / "merger.json")])
            for w, ts in enumerate(round_robin(workers, rows * cols)):
                p.start(f"w{w}", ["tracker", *tiles,
                                  *[a for t in ts for a in ("--tile", str(t))]])
            ingest = p.start("ingest", ingest_args)

            def sample(tag: str) -> None:
                s = {"t": round(time.monotonic() - t0, 2), "tag": tag, "frame": rec.last_frame,
                     "rss": {n: rss_kib(pr.pid) for n, pr in p.procs.items()
                             if pr.poll() is None}}
                samples.append(s)

            p.wait_for(lambda: rec.last_frame >= 0, args.start_timeout,
                       "the tracks of frame 0")
            sample("start")
            next_t = time.monotonic() + args.sample_every
            next_print = time.monotonic() + 60.0
            while ingest.poll() is None:
                with contextlib.suppress(subprocess.TimeoutExpired):  # time to sample
                    ingest.wait(max(0.0, next_t - time.monotonic()))
                dead = [n for n, pr in p.procs.items() if n != "ingest" and pr.poll() is not None]
                if dead:  # stop here, but report what was measured up to now
                    errors.append(f"{dead[0]} exited with {p.procs[dead[0]].returncode} during "
                                  f"the soak: {p.log(dead[0])[-600:]}")
                    break
                if time.monotonic() >= next_t:
                    sample("periodic")
                    next_t += args.sample_every
                if time.monotonic() >= next_print:
                    s = samples[-1]
                    print(f"soak: {s['t']:.0f} s, frame {rec.last_frame}/{frames}, rss MiB "
                          + " ".join(f"{n}={v / 1024:.0f}" for n, v in s["rss"].items()
                                     if v is not None), flush=True)
                    next_print += 60.0
            # ingest exits once it has published the last frame: wait for its tracks
            last_pub = frames - 1
            try:
                p.wait_for(lambda: rec.last_frame >= last_pub or
                           time.monotonic() - p.last_tracks > 10.0, 120.0,
                           "the last frame's tracks", watch=False)
            except CrowdtrackError as exc:
                print(f"soak: {exc}", flush=True)
            sample("end")
            status = {f"{k[0]}/{k[1][:8]}": v.counters for k, v in p.status.items()}
            for n, pr in p.procs.items():
                if n != "ingest" and pr.poll() is None:
                    pr.send_signal(signal.SIGTERM)
        wall = time.monotonic() - t0
        ingest_log = (work / "ingest.log").read_text(errors="replace")
        if ingest.poll() not in (0, None):
            errors.append(f"ingest exited with {ingest.returncode}: {ingest_log[-600:]}")
        arrays = rec.arrays()
        np.savez_compressed(work / "stream.npz", **arrays)
        report = _analyse(args, work, scene, frames, workers, arrays, samples, wall,
                          ingest_log, status)
        report["errors"] = errors
    _print(report)
    if args.json:
        write_json(Path(args.json), report)
    if errors:
        raise CrowdtrackError("; ".join(errors))
    return 0


def _analyse(args, work: Path, scene: dict, frames: int, workers: int, arrays: dict,
             samples: list[dict], wall: float, ingest_log: str, status: dict) -> dict:
    raw = np.loadtxt(work / "scene" / "gt.csv", delimiter=",", skiprows=1, ndmin=2)
    gt = {"frame": raw[:, 0].astype(np.int64), "id": raw[:, 1].astype(np.int64),
          "x": raw[:, 2], "y": raw[:, 3]}
    alive = alive_per_frame(arrays["frame"], arrays["state"], frames)
    people = np.bincount(gt["frame"], minlength=frames)[:frames]
    in_stream = np.zeros(frames, bool)
    in_stream[np.unique(arrays["frame"]).astype(np.int64)] = True
    per_min = max(1, int(round(60 * args.fps)))
    minutes = [{"minute": k, "alive_mean": round(float(alive[a:a + per_min][
                    in_stream[a:a + per_min]].mean()), 1) if in_stream[a:a + per_min].any()
                else None,
                "people_mean": round(float(people[a:a + per_min].mean()), 1),
                "frames_in_stream": int(in_stream[a:a + per_min].sum())}
               for k, a in enumerate(range(0, frames, per_min))]
    reissued = ids_reissued(arrays["frame"], arrays["id"], arrays["state"])
    several = people_per_id(arrays, gt)
    births_ids = set()
    births = work / "scene" / "births.csv"
    if args.births_from_gt and births.is_file():
        b = np.loadtxt(births, delimiter=",", skiprows=1, ndmin=2)
        births_ids = set(b[:, 1].astype(np.int64).tolist())
    ids_seen = set(np.unique(arrays["id"]).tolist())
    merger_stats = json.loads((work / "merger.json").read_text()) \
        if (work / "merger.json").is_file() else {}
    live = alive[in_stream]
    return {
        "benchmark": "soak", "scene": scene, "frames": frames, "tiles": args.tiles,
        "workers": workers,
        "mode": "offline" if args.offline else "realtime",
        "births": "births.csv (from ground truth)" if args.births_from_gt else "system default",
        "wall_s": round(wall, 1),
        "ingest": _ingest_counters(ingest_log),
        "frames_in_stream": int(in_stream.sum()),
        "frames_missing_from_stream": int(frames - in_stream.sum()),
        "people_in_scene": int(np.unique(gt["id"]).size),
        "track_ids": len(ids_seen),
        "births_given": len(births_ids),
        "births_never_tracked": len(births_ids - ids_seen),
        "alive": {"mean": round(float(live.mean()), 1) if live.size else None,
                  "min": int(live.min()) if live.size else None,
                  "max": int(live.max()) if live.size else None,
                  "people_mean": round(float(people.mean()), 1)},
        "ids_reissued": reissued, "people_per_id": several,
        "rss": summarise_rss(samples), "rss_samples": samples, "per_minute": minutes,
        "merger_stats": merger_stats, "last_status": status,
        "sample_every_s": args.sample_every,
    }


def _print(r: dict) -> None:
    rows = [[n, round(v["start_kib"] / 1024, 1), round(v["end_kib"] / 1024, 1),
             round(v["max_kib"] / 1024, 1), round(v["growth_kib"] / 1024, 1),
             round(v["end_t"] - v["start_t"])] for n, v in r["rss"].items()]
    print(format_table(["process", "RSS start MiB", "RSS end MiB", "RSS max MiB",
                        "growth MiB", "between s"], rows))
    ing = r["ingest"]
    re_ = r["ids_reissued"]
    pp = r["people_per_id"]
    summary = [
        ["frames", r["frames"]], ["wall s", r["wall_s"]],
        ["frames dropped by ingest (late/behind)",
         f"{ing.get('dropped', '?')} ({ing.get('late', '?')}/{ing.get('behind', '?')})"],
        ["frames missing from the track stream", r["frames_missing_from_stream"]],
        ["people in the scene (GT)", r["people_in_scene"]],
        ["track ids", r["track_ids"]],
        ["births given / never tracked", f"{r['births_given']} / {r['births_never_tracked']}"],
        ["targets alive per frame mean (min-max)",
         f"{r['alive']['mean']} ({r['alive']['min']}-{r['alive']['max']})"],
        ["people in the image per frame (GT mean)", r["alive"]["people_mean"]],
        ["ids re-issued (after end / after gap)", f"{re_['after_end']} / {re_['after_gap']}"],
        ["ids on >1 person / carried to a later person",
         f"{pp['ids_on_several_people']} / {pp['ids_carried_to_a_later_person']}"],
    ]
    print()
    print(format_table(["soak", "value"], summary))
