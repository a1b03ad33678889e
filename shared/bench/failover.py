"""``crowdtrack bench failover``: kill -9 a worker, kill -9 and restart the merger, at scale.

A generated scene (default: concourse 1280x720, 300 people at once, 240 frames,
everyone tracked: seeds at frame 0 and a births file of every later arrival at
its first in-image frame) goes through real processes — merger, two tracker
workers, ingest — on a loopback zenoh mesh (:class:`crowdtrack.bench.procs.Pipeline`)
three times:

- ``reference``: uninterrupted;
- ``worker``: the worker of the odd tiles is killed with SIGKILL once the track
  stream has reached frame ``--kill-at``; the merger assigns its tiles to the
  other worker with their last checkpoints;
- ``pause``: the same worker gets SIGSTOP at that point and SIGCONT ``--pause`` seconds
  later (its liveliness lapses, its tiles go to the other worker; woken, it lets them
  go and is a spare the merger may give a tile again);
- ``merger``: the merger (``--checkpoint FILE``) is killed with SIGKILL at the same
  point and started again with the same command;
- ``hostile``: for ``--pause`` seconds from that point a client publishes well-formed
  forged messages on every key of the stream (:func:`_hostile`); nothing may change.

Per scenario: frames until the killed worker's tiles are answered again (the
worker log's ``frame F: took over tile T`` minus the last frame the stream had
reached at the kill), the stream's gap (s), frames missing from the stream,
ids kept (:func:`ids_kept`), acc@15 against the ground truth, and the share of
the uninterrupted run's points (frame, id) that the run has with the same id
within 0.5 / 2 / 15 px (:func:`point_agreement`).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import tempfile
import time
from pathlib import Path

import numpy as np

from crowdtrack.bench.table import format_table, write_json
from crowdtrack.errors import CrowdtrackError

__all__ = ["ids_kept", "ids_lost", "point_agreement", "run_failover_bench", "took_over"]

#: distances (px) of the agreement with the uninterrupted run
RADII = (0.5, 2.0, 15.0)


def _points(tracks) -> dict[tuple[int, int], np.ndarray]:
    return {(int(f), int(i)): xy for f, i, xy in zip(tracks.frame, tracks.ids, tracks.xy,
                                                      strict=True)}


def point_agreement(ref, run, *, after: int = -1, radii=RADII) -> dict:
    """Share of ``ref``'s points (rows of frame > ``after``) that ``run`` has with the same
    (frame, id) within each radius (px), and the largest distance (px) of those matched.

    ``ref`` and ``run`` are :class:`crowdtrack.io.tables.Tracks`; a point ``run`` lacks
    counts as outside every radius."""
    a = {k: v for k, v in _points(ref).items() if k[0] > after}
    b = _points(run)
    d = np.array([np.hypot(*(a[k] - b[k])) if k in b else np.inf for k in a])
    out = {f"within_{r:g}px": float(np.mean(d <= r)) if d.size else None for r in radii}
    finite = d[np.isfinite(d)]
    out.update(points=len(a), missing=int(np.sum(~np.isfinite(d))),
               max_px=float(finite.max()) if finite.size else None)
    return out


def ids_kept(ref, run, at: int, *, radius: float = 15.0) -> dict:
    """Ids of ``ref`` present at frame ``at`` and later: how many ``run`` keeps, i.e. has
    in every later frame ``ref`` has them, with the same id, within ``radius`` px.

    Returns ``{"ids": n, "kept": k, "share": k / n}`` (share None when n = 0)."""
    a, b = _points(ref), _points(run)
    alive = {i for (f, i) in a if f == at}
    later: dict[int, list[int]] = {}
    for f, i in a:
        if f > at and i in alive:
            later.setdefault(i, []).append(f)
    ids = sorted(later)
    kept = sum(all((f, i) in b and np.hypot(*(a[(f, i)] - b[(f, i)])) <= radius
                   for f in later[i]) for i in ids)
    return {"ids": len(ids), "kept": int(kept), "share": kept / len(ids) if ids else None}


def ids_lost(ref, run) -> list[int]:
    """Ids of ``ref`` that never appear in ``run`` (e.g. births the run missed)."""
    return sorted(set(np.unique(ref.ids).tolist()) - set(np.unique(run.ids).tolist()))


def took_over(log: str) -> dict[int, int]:
    """``{tile: frame}`` of a worker log's ``frame F: took over tile T`` lines."""
    return {int(t): int(f) for f, t in re.findall(r"frame (\d+): took over tile (\d+)", log)}


def _make_scene(args: argparse.Namespace, folder: Path) -> dict:
    from crowdtrack.bench.procs import births_rows
    from crowdtrack.io.tables import read_ground_truth
    from crowdtrack.scenes.command import synthesize
    from crowdtrack.scenes.scene import find_scene

    w, h = (int(v) for v in args.size.split("x"))
    info = synthesize(argparse.Namespace(
        scene=args.scene, out=folder, people=args.people, frames=args.frames, size=(w, h),
        target_size=None, fps=None, seed=args.seed))
    files = find_scene(folder)
    gt = read_ground_truth(files.gt)
    rows = births_rows(gt.frame, gt.ids, gt.xy, gt.wh)
    births = folder / "births.csv"
    births.write_text("frame,id,x,y,w,h\n" + "".join(r + "\n" for r in rows))
    return {"info": info, "video": str(files.video), "seeds": str(files.seeds),
            "gt": str(files.gt), "births": str(births) if args.births == "gt" else None,
            "births_count": len(rows)}


def _scenario(kind: str, scene: dict, args: argparse.Namespace, work: Path,
              margin: int) -> dict:
    """One run of the pipeline; ``kind`` is ``reference``, ``worker`` or ``merger``."""
    from crowdtrack.bench.procs import Pipeline, tracks_table
    from crowdtrack.tiling import parse_tiles, round_robin

    rows, cols = parse_tiles(args.tiles)
    served = round_robin(2, rows * cols)
    stream = f"failover-{kind}"
    tiles = ["--stream", stream, "--tiles", args.tiles]
    folder = work / kind
    merger = ["merger", *tiles, "--stats", str(folder / "merger.json")]
    if kind == "merger":
        ckpt = folder / "merger.ckpt"
        ckpt.unlink(missing_ok=True)  # a stale one would make the first merger resume
        merger += ["--checkpoint", str(ckpt)]
    ingest_args = ["ingest", scene["video"], *tiles, "--seeds", scene["seeds"], "--margin",
                   str(margin), "--frames", str(args.frames),
                   *(["--births", scene["births"]] if scene["births"] else [])]
    out: dict = {"scenario": kind}
    t0 = time.monotonic()
    with Pipeline(folder, stream, ["merger", "w0", "w1", "ingest"]) as p:
        p.start("merger", merger)
        for w, ts in enumerate(served):
            p.start(f"w{w}", ["tracker", *tiles, *[a for t in ts for a in ("--tile", str(t))]])
        ingest = p.start("ingest", ingest_args)
        if kind != "reference":
            p.wait_for(lambda: p.last_frame() >= args.kill_at, args.timeout,
                       f"frame {args.kill_at} in the track stream")
            out["kill_frame"] = p.last_frame()
            t_kill = time.monotonic()
            if kind == "worker":
                p.kill("w1")
            elif kind == "pause":  # SIGSTOP: its liveliness lapses, its tiles go over
                os.kill(p.procs["w1"].pid, signal.SIGSTOP)
                time.sleep(args.pause)
                os.kill(p.procs["w1"].pid, signal.SIGCONT)
            elif kind == "hostile":
                out["hostile_sent"] = _hostile(p, stream, args)
            else:
                p.kill("merger")
                p.start("merger", merger)
            out["kill_wall_s"] = t_kill - t0
        p.wait_for(lambda: ingest.poll() is not None, args.timeout, "ingest to finish")
        if ingest.returncode != 0:
            raise CrowdtrackError(f"{kind}: ingest exited with {ingest.returncode}: "
                                  f"{p.log('ingest')[-600:]}")
        got, arrived = dict(p.got), dict(p.arrived)
    out["wall_s"] = time.monotonic() - t0
    logs = {n: (folder / f"{n}.log").read_text(errors="replace")
            for n in ("merger", "w0", "w1", "ingest")}
    frames = sorted(got)
    out["frames_in_stream"] = len(frames)
    out["frames_missing"] = len(set(range(args.frames)) - set(frames))
    if kind != "reference":
        k = out["kill_frame"]
        after = [arrived[f] for f in frames if f > k]
        before = [arrived[f] for f in frames if f <= k]
        out["stream_gap_s"] = (min(after) - max(before)) if after and before else None
        gaps = np.diff(sorted(arrived.values()))
        out["median_frame_interval_s"] = float(np.median(gaps)) if gaps.size else None
    if kind in ("worker", "pause"):
        took = took_over(logs["w0"])
        out["took_over"] = took
        m = re.findall(r"assigned to \S+ after frame (\d+)", logs["merger"])
        out["assigned_after_frame"] = int(m[0]) if m else None
        dead = served[1]
        if took and all(t in took for t in dead):
            out["frames_until_answered"] = max(took[t] for t in dead) - out["kill_frame"]
        else:
            out["frames_until_answered"] = None
    elif kind == "hostile":
        out["frames_until_answered"] = None  # nothing stops: see the agreement
        out["dropped"] = {n: _dropped(logs[n]) for n in ("merger", "w0", "w1", "ingest")}
    elif kind == "merger":
        out["resumed"] = "resuming from" in logs["merger"]
        m = re.findall(r"resuming from \S+ after frame (\d+)", logs["merger"])
        out["resumed_after_frame"] = int(m[-1]) if m else None
        out["frames_until_answered"] = (min(f for f in frames if f > out["kill_frame"])
                                        - out["kill_frame"] if out["stream_gap_s"] is not None
                                        else None)
    stats = folder / "merger.json"
    if stats.is_file():
        import json

        s = json.loads(stats.read_text())
        out["missing_answers"] = s.get("missing_answers")
        out["merger_stats"] = s
    from crowdtrack.io.tables import write_tracks

    out["tracks"] = tracks_table(got)
    write_tracks(folder / "tracks.csv", out["tracks"])
    return out


def _hostile(p, stream: str, args: argparse.Namespace) -> int:
    """For ``args.pause`` seconds, publish well-formed forged messages on every key of the
    running stream (what issue 12 found crashing or fooling the services): points of the
    wrong width, a tile outside the grid, a bare model, states of another shape, tracks,
    answers, births and crops for frame 10^9. Returns how many were sent."""
    import numpy as np

    from crowdtrack.bench.procs import forge as forged
    from crowdtrack.wire.messages import Frame, Seeds, Tracks
    from crowdtrack.wire.pipeline import Handoff, Proposals

    key = f"crowdtrack/{stream}"
    far = 10**9
    prop = Proposals(stream=stream, frame=0, tile=0, ts=0.0, frame_published=0.0, width=8,
                     height=8, grid=(1, 2), worker="x", ids=np.array([0]),
                     pos=np.zeros((1, 2)), score=np.ones(1))
    sent, end = 0, time.monotonic() + args.pause
    while time.monotonic() < end:
        f = p.last_frame() + 1
        for k, payload in (
                ("proposals/0", forged(prop, frame=f, pos=np.zeros((1, 3)))),
                ("proposals/1", forged(prop, frame=far, tile=1)),
                ("handoff/9", forged(Handoff(stream=stream, frame=f, tile=0,
                                             ids=np.array([0])), tile=9,
                                     model={"kind": "kcf"})),
                ("tracks", Tracks(stream=stream, frame=far, ts=0.0, ids=[0], x=[1.0], y=[1.0],
                                  w=[1.0], h=[1.0], score=[1.0], state=[1]).encode()),
                ("seeds", Seeds(stream, far + sent, [10**5 + sent], [1.0], [1.0], [16.0],
                                [16.0]).encode()),
                ("frames/1", Frame.from_image(stream, far, 0.0, np.zeros((4, 4, 3), np.uint8),
                                              width=8, height=8, tile=1, origin=(4, 0),
                                              grid=(1, 2), margin=0).encode())):
            p.put(f"{key}/{k}", payload)
            sent += 1
        time.sleep(0.01)
    return sent


def _dropped(log: str) -> list[str]:
    """The drop categories a service's log names ("further X messages are counted")."""
    return sorted(set(re.findall(r"further (.+?) messages are counted", log)))


def _pct(v: float | None) -> float | str:
    return round(100 * v, 2) if v is not None else "-"


def run_failover_bench(args: argparse.Namespace) -> int:
    """Run the three scenarios, print the table, write ``--json``."""
    from crowdtrack.eval import evaluate
    from crowdtrack.io.tables import GroundTruth, read_births, read_ground_truth, read_seeds
    from crowdtrack.tracking.config import TrackerConfig
    from crowdtrack.tracking.tiled import crop_margin, stream_size

    with tempfile.TemporaryDirectory(prefix="crowdtrack-bench-failover-") as tmp:
        work = Path(args.out) if args.out else Path(tmp)
        scene = _make_scene(args, work / "scene")
        seeds = read_seeds(scene["seeds"])
        cfg = TrackerConfig()
        size = stream_size(seeds)
        margin = crop_margin(cfg, size)
        gt = read_ground_truth(scene["gt"])
        cut = gt.frame < args.frames
        gt = GroundTruth(frame=gt.frame[cut], ids=gt.ids[cut], xy=gt.xy[cut], wh=gt.wh[cut])
        tracked = set(seeds.ids.tolist())
        if scene["births"]:
            tracked |= set(read_births(scene["births"]).ids.tolist())
        tracked &= set(gt.ids.tolist())
        results = {}
        for kind in ("reference", "worker", "pause", "merger", "hostile"):
            print(f"failover: {kind} ...", flush=True)
            results[kind] = _scenario(kind, scene, args, work, margin)
    ref = results["reference"]["tracks"]
    rows, runs = [], []
    for kind, r in results.items():
        acc = evaluate(gt, r["tracks"], seeds_ids=sorted(tracked)).accuracy[15]
        r["acc15"] = acc
        if kind == "reference":
            agree, kept = None, None
        else:
            agree = point_agreement(ref, r["tracks"])
            r["agreement"] = agree
            r["agreement_after_kill"] = point_agreement(ref, r["tracks"], after=r["kill_frame"])
            kept = ids_kept(ref, r["tracks"], r["kill_frame"])
            r["ids_kept"] = kept
            r["ids_lost"] = ids_lost(ref, r["tracks"])
        rows.append([
            kind, r.get("kill_frame", "-"), r.get("frames_until_answered", "-")
            if r.get("frames_until_answered") is not None else "-",
            round(r["stream_gap_s"], 2) if r.get("stream_gap_s") is not None else "-",
            r["frames_missing"],
            f"{kept['kept']}/{kept['ids']}" if kept else "-",
            len(r["ids_lost"]) if kept else "-",
            round(acc, 4),
            *([_pct(agree[f"within_{d:g}px"]) for d in RADII] if agree else ["-"] * 3),
        ])
        runs.append({k: v for k, v in r.items() if k != "tracks"})
    headers = ["scenario", "killed at frame", "frames until answered", "stream gap s",
               "frames missing", "ids kept", "ids lost", "acc@15", "% within 0.5 px",
               "% within 2 px", "% within 15 px"]
    info = scene["info"]
    born = scene["births_count"] if scene["births"] else 0
    print(f"{info['scene']} {info['width']}x{info['height']}, {args.frames} frames, "
          f"{len(seeds.ids)} seeds + {born} births, {args.tiles} tiles on 2 workers (the "
          f"survivor took over: {results['worker'].get('took_over')})")
    print(format_table(headers, rows))
    print("frames until answered: the frame the surviving worker first answers the dead tiles "
          "(merger: the first frame of the restarted merger) minus the last frame in the stream "
          "at the kill; ids kept: reference ids at the kill frame that keep their id within 15 "
          "px in every later frame; ids lost: reference ids never in the run; % within: "
          "reference points (frame, id) matched in the run")
    if args.json:
        write_json(Path(args.json), {
            "benchmark": "failover", "scene": {k: v for k, v in info.items()},
            "frames": args.frames, "tiles": args.tiles, "workers": 2, "kill_at": args.kill_at,
            "births": args.births, "seeds": len(seeds.ids),
            "births_count": scene["births_count"] if scene["births"] else 0,
            "tracked_ids": len(tracked), "margin": margin, "runs": runs})
    return 0
