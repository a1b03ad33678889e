"""``crowdtrack bench scale``: the pipeline on emulated hosts, 1 to N tracker workers.

For each people count a stadium scene is generated and tracked once by ``crowdtrack
track`` in this process (the reference), then by the pipeline on emulated hosts
(:mod:`crowdtrack.bench.hosts`): a zenoh router, ingest, the merger and K tracker
workers, each on a host of its own, the workers capped at ``--cpu`` cores each and the
others at ``--service-cpu`` (default: no cap) and given ``--service-weight`` times a
worker's CPU weight (default 10: on a cluster they are hosts of their own, so here their
work must not queue behind the workers' for the machine's cores), every link shaped
(``--delay-ms``, ``--rate-mbit``). The services join the router in client mode (explicit endpoint,
no scouting). Reported per run:

- frames/s (the merger's, from its first to its last frame) and the efficiency
  ``fps(K) / (K * fps(1))``;
- latency from ingest publishing a frame to the merger publishing its tracks, p50
  and p99, also in frame intervals at the rate reached. Unpaced, ingest keeps its
  credit window (4 frames) full, so a frame waits behind the others; so each count is
  run a second time with ingest paced at ``--paced`` (default 0.9) of the rate reached
  (the sustained rate), and that run's p50 is reported too. A paced run whose latency
  grows (its last third of frames half a frame interval or more above its first third:
  the machine slowed since, frames queue) did not sustain the pace, so it is run again
  at ``--paced`` of what it reached, 3 runs at most;
- each host's CPU use from the first frame's tracks to the end (start-up left out), in
  cores and as a share of its quota (the merger and ingest must not be the bottleneck),
  and the workers' CPU time in all against one worker's (what tiling adds);
- bytes per frame through each link (received + sent), workers' mean and the
  merger's, ingest's and the router's;
- equivalence with the reference: share of points within 0.5 px (same id, same
  frame), ids only one side has, acc@15 of both.

Root is needed; everything made is removed at the end, also on Ctrl-C or SIGTERM.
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

import numpy as np

from crowdtrack.bench.table import format_table, write_json
from crowdtrack.errors import CrowdtrackError, InputError

__all__ = ["balanced_tiles", "run_scale"]

_PORT = 7447


def balanced_tiles(workers: int, per_worker: int = 1) -> str:
    """A tiling that gives every worker the same number of tiles: one tile for one
    worker, else the squarest grid of exactly ``per_worker`` tiles a worker (one: ``1x2``
    for 2, ``2x2`` for 4, ``2x4`` for 8; two: ``2x2``, ``2x4``, ``4x4``). Fewer tiles mean
    fewer replicas at the borders; two a worker let the merger move tiles between
    workers one at a time."""
    if workers <= 1:
        return "1x1"
    n = per_worker * workers
    rows = max(r for r in range(1, int(n ** 0.5) + 1) if n % r == 0)
    return f"{rows}x{n // rows}"


def _quota(text: str | None, what: str) -> float | None:
    if text is None or text == "none":
        return None
    try:
        q = float(text)
    except ValueError:
        raise InputError(f"--{what} {text}: give cores (e.g. 0.2) or none") from None
    if not 0.01 <= q <= 64:
        raise InputError(f"--{what} {text}: give 0.01-64 cores, or none")
    return q


SUSTAINED = 0.5  # frame intervals of the pace the latency may grow by in a sustained run
PACED_TRIES = 3  # paced runs per count at most


def _sustained(run: dict, rate: float) -> bool:
    """Whether a run paced at ``rate`` frames/s kept up: the median latency of its last
    third of frames at most :data:`SUSTAINED` frame intervals above its first third's.
    One that does not keep up queues frames (up to ingest's credit window), and their
    latency grows; its frames/s is no test, as it falls short of the pace by the start-up
    of a short run too."""
    first, last = run.get("latency_first_ms"), run.get("latency_last_ms")
    if first is None or last is None:
        return False
    return last <= first + SUSTAINED * 1e3 / rate


def _paced(link, scene, ref, gt_cut, k: int, args: argparse.Namespace, tmp: Path,
           rate: float) -> list[dict]:
    """The paced runs of ``k`` worker hosts, for the latency at the sustained rate: ingest
    paced at ``rate`` frames/s, and again at ``args.paced`` of the rate a run reached
    while it does not keep up (:func:`_sustained`: this machine slowed since the unpaced
    rounds, so frames queued and its latency is a queue's, not the pipeline's), at most
    :data:`PACED_TRIES` runs. Each run's summary, the last one standing for ``k``."""
    out = []
    for _ in range(PACED_TRIES):
        p = _one_run(link, scene, ref, gt_cut, k, args, tmp, rate=rate)
        got = {k2: p[k2] for k2 in ("fps", "latency_p50_ms", "latency_p99_ms",
                                    "latency_p50_frames", "latency_first_ms",
                                    "latency_last_ms", "cpu_cores", "equivalence")}
        got.update(rate=rate, sustained=_sustained(p, rate))
        out.append(got)
        print(f"scale: {k} worker hosts paced at {rate:.2f} frames/s: {p['fps']:.2f} "
              + ("(sustained)" if got["sustained"] else "(not sustained)"),
              file=sys.stderr, flush=True)
        if got["sustained"] or p["fps"] <= 0:
            break
        rate = args.paced * p["fps"]
    return out


def _paced_cell(paced: dict | None):
    """The table's paced p50: frame intervals, ``*`` marking a rate not sustained."""
    if not paced or paced["latency_p50_frames"] is None:
        return "-"
    value = float(paced["latency_p50_frames"])
    return value if paced["sustained"] else f"{value:.3g}*"


def _one_run(link, scene, ref, gt, workers: int, args, tmp: Path,
             rate: float | None = None) -> dict:
    """The pipeline on ``workers`` worker hosts (ingest paced at ``rate`` frames/s, if
    given); the row of numbers for it."""
    from crowdtrack.bench.hosts import EmulatedHosts
    from crowdtrack.bench.pipeline import compare_tracks
    from crowdtrack.bench.procs import log_tail, wait_for_line
    from crowdtrack.eval import evaluate
    from crowdtrack.io.tables import read_tracks
    from crowdtrack.run import service_argv
    from crowdtrack.tiling import balanced_tiling, parse_tiles
    from crowdtrack.tracking.config import TrackerConfig
    from crowdtrack.tracking.tiled import crop_margin, halo_width, stream_size

    tiles = balanced_tiles(workers, args.tiles_per_worker)
    cfg = TrackerConfig()
    size = stream_size(scene["seeds"])
    if not args.even:  # cut where each tile has about as much work
        rows, cols = parse_tiles(tiles)
        tiles = str(balanced_tiling(scene["seeds"].xy, rows, cols, *scene["size"],
                                    halo=halo_width(cfg, size)))
    margin = crop_margin(cfg, size)
    tag = f"{workers}{'p' if rate else ''}"
    out, stats = tmp / f"tracks-{tag}.csv", tmp / f"merger-{tag}.json"
    stream = f"scale{os.getpid()}w{workers}"
    argv = service_argv(str(scene["video"]), str(scene["seeds_path"]), str(out), stream=stream,
                        tiles=tiles, workers=workers, margin=margin, stats=stats,
                        frames=args.frames, rate=rate)
    argv["ingest"] += ["--wait-timeout", "600", "--stall-timeout", "600"]
    names = ["router", "ingest", "merger", *[f"worker{w}" for w in range(workers)]]
    cpu = {n: (args.cpu if n.startswith("worker") else args.service_cpu) for n in names}
    # zenoh moves large payloads between processes of one machine through shared memory
    # (transport/shared_memory, on by default): emulated hosts must not share it
    zconf = tmp / "zenoh-host.json5"
    zconf.write_text('{ transport: { shared_memory: { enabled: false } }, '
                     'scouting: { multicast: { enabled: false } } }\n')
    weight = {n: (1.0 if n.startswith("worker") else args.service_weight) for n in names}
    slices = {n: (args.worker_slice_ms or None) if n.startswith("worker") else None
              for n in names}
    realtime = [n for n in names if not n.startswith("worker")] if args.services_realtime else []
    batch = [n for n in names if n not in realtime] if args.batch else []
    with EmulatedHosts(names, cpu=cpu, link=link, period_ms=args.cpu_period_ms,
                       weight=weight, slice_ms=slices, realtime=realtime,
                       batch=batch, awake=args.keep_awake) as hosts:
        router = f"tcp/{hosts.address('router')}:{_PORT}"
        py = [sys.executable, "-P", "-m", "crowdtrack"]
        logs = {n: (tmp / f"{n}-{tag}.log").open("w") for n in names}
        procs = {}
        try:
            procs["router"] = hosts.popen("router", [*py, "router", "--listen", router,
                                                    "--zenoh-config", str(zconf)],
                                          stdout=logs["router"], stderr=subprocess.STDOUT)
            wait_for_line(tmp / f"router-{tag}.log", "listening on", procs["router"], 120.0)
            client = ["--mode", "client", "--connect", router, "--zenoh-config", str(zconf)]
            for name in names[1:]:
                service = f"tracker{name[6:]}" if name.startswith("worker") else name
                procs[name] = hosts.popen(name, [*py, *argv[service], *client],
                                          stdout=logs[name], stderr=subprocess.STDOUT)
            # CPU, bytes and time from the first frame's tracks on: start-up (imports,
            # discovery, seeds) is not the pipeline's per-frame work
            wait_for_line(tmp / f"merger-{tag}.log", "tracks of frame 0 published",
                          procs["merger"], args.timeout,
                          {n: (p, tmp / f"{n}-{tag}.log") for n, p in procs.items()})
            cpu0 = {n: hosts.cpu_seconds(n) for n in names}
            net0 = {n: hosts.traffic(n) for n in names}
            t0 = time.monotonic()
            deadline = t0 + args.timeout
            while procs["ingest"].poll() is None:
                for n, p in procs.items():
                    if p.poll() is not None and n != "ingest":
                        raise CrowdtrackError(f"{n} exited with {p.returncode}: "
                                              f"{log_tail(tmp / f'{n}-{tag}.log')}")
                if time.monotonic() > deadline:
                    raise CrowdtrackError(f"{workers} worker hosts: not done after "
                                          f"{args.timeout:g} s (--timeout)")
                time.sleep(0.1)
            wall = time.monotonic() - t0
            if procs["ingest"].returncode != 0:
                raise CrowdtrackError(f"ingest exited with {procs['ingest'].returncode}: "
                                      f"{log_tail(tmp / f'ingest-{tag}.log')}")
            used = {n: hosts.cpu_seconds(n) - cpu0[n] for n in names}
            moved = {n: sum(hosts.traffic(n)) - sum(net0[n]) for n in names}
            for n in ["merger", *[x for x in names if x.startswith("worker")], "router"]:
                procs[n].terminate()
            for n in names:
                try:
                    procs[n].wait(300.0 if n == "merger" else 60.0)
                except subprocess.TimeoutExpired:  # killed with the hosts on the way out
                    print(f"scale: {n} did not stop in time; killed", file=sys.stderr)
        finally:
            for f in logs.values():
                f.close()
        shaping, scheduling = hosts.shaping, dict(hosts.scheduling)

    s = json.loads(stats.read_text()) if stats.is_file() else {}
    tracks = read_tracks(out)
    eq = compare_tracks(ref, tracks)
    frames = int(s.get("frames", 0)) + 1
    fps = float(s.get("fps", 0.0))
    p50 = s.get("latency_p50_ms")
    worker_names = [n for n in names if n.startswith("worker")]
    return {
        "workers": workers, "tiles": tiles, "frames": frames, "fps": fps,
        "latency_p50_ms": p50, "latency_p99_ms": s.get("latency_p99_ms"),
        "latency_first_ms": s.get("latency_first_ms"),
        "latency_last_ms": s.get("latency_last_ms"),
        "latency_p50_frames": (p50 * fps / 1e3) if p50 is not None else None,
        "cpu_cores": {n: used[n] / wall for n in names},
        "cpu_share_of_quota": {n: (used[n] / wall / cpu[n]) if cpu[n] else None
                               for n in names},
        # measured after frame 0 (the seeds' frame): frames 1.. on
        "bytes_per_frame": {n: moved[n] / max(frames - 1, 1) for n in names},
        "worker_bytes_per_frame": float(np.mean([moved[n] for n in worker_names]))
        / max(frames - 1, 1),
        "worker_cpu_seconds": float(sum(used[n] for n in worker_names)),
        "equivalence": eq, "acc15": evaluate(gt, tracks).accuracy[15],
        "wall_seconds": wall, "shaping": shaping, "scheduling": scheduling,
    }


def run_scale(args: argparse.Namespace) -> int:
    from crowdtrack.bench.hosts import Link, unavailable
    from crowdtrack.bench.pipeline import stadium_reference
    from crowdtrack.io.video import open_video

    why = unavailable()
    if why:
        raise CrowdtrackError(f"bench scale: {why}")
    people, hosts = args.people, args.hosts
    args.cpu = _quota(args.cpu, "cpu")
    args.service_cpu = _quota(args.service_cpu, "service-cpu")
    if not 0.01 <= args.service_weight <= 100.0:
        raise InputError(f"--service-weight {args.service_weight}: give 0.01-100 (a worker "
                         "host's weight is 1)")
    if args.worker_slice_ms and not 0.1 <= args.worker_slice_ms <= 100.0:
        raise InputError(f"--worker-slice-ms {args.worker_slice_ms}: give 0.1-100 ms (0: the "
                         "kernel's slice)")
    if not 0.0 <= args.paced <= 1.0:
        raise InputError(f"--paced {args.paced}: give a share of the rate reached, 0-1 "
                         "(0: no paced run)")
    link = Link(delay_ms=args.delay_ms, rate_mbit=args.rate_mbit)
    runs, rows = [], []
    with tempfile.TemporaryDirectory(prefix="crowdtrack-bench-scale-") as tmp_name:
        tmp = Path(tmp_name)
        for n in people:
            _, files, seeds, ref, _, gt_cut, acc_ref = stadium_reference(
                tmp / f"stadium-{n}", n, args.frames, args.seed, args.size)
            info, _ = open_video(str(files.video))
            scene = {"video": files.video, "seeds_path": files.seeds, "seeds": seeds,
                     "size": (info.width, info.height)}
            tries: dict[int, list[dict]] = {k: [] for k in hosts}
            for rnd in range(args.repeat):  # rounds interleaved: slow spells hit every count
                for k in hosts:
                    r = _one_run(link, scene, ref, gt_cut, k, args, tmp)
                    r["round"] = rnd
                    tries[k].append(r)
                    print(f"scale: {len(seeds.ids)} people, {k} worker hosts"
                          + (f", round {rnd + 1} of {args.repeat}" if args.repeat > 1 else "")
                          + f": {r['fps']:.2f} frames/s", file=sys.stderr, flush=True)
            base = None
            for k in hosts:
                # the run of median frames/s stands for the count; all are in the JSON
                by_fps = sorted(tries[k], key=lambda t: t["fps"])
                r = dict(by_fps[(len(by_fps) - 1) // 2])
                r["rounds_fps"] = [t["fps"] for t in tries[k]]
                r["rounds_worker_cpu_seconds"] = [t["worker_cpu_seconds"] for t in tries[k]]
                if args.paced > 0 and r["fps"] > 0:
                    r["paced_tries"] = _paced(link, scene, ref, gt_cut, k, args, tmp,
                                              args.paced * r["fps"])
                    r["paced"] = r["paced_tries"][-1]
                if k == 1:
                    base = (r["fps"], float(np.median(r["rounds_worker_cpu_seconds"])))
                r["efficiency"] = (r["fps"] / (k * base[0])) if base else None
                r["worker_cpu_vs_one"] = (float(np.median(r["rounds_worker_cpu_seconds"]))
                                          / base[1]) if base else None
                r.update(people=len(seeds.ids), acc15_track=acc_ref)
                runs.append(r)
                eq = r["equivalence"]
                rows.append([
                    len(seeds.ids), k, r["tiles"], r["frames"], r["fps"],
                    "-" if r["efficiency"] is None else r["efficiency"],
                    "-" if r["latency_p50_frames"] is None else r["latency_p50_frames"],
                    _paced_cell(r.get("paced")),
                    r["cpu_cores"]["merger"], r["cpu_cores"]["ingest"],
                    float(np.mean([v for h, v in r["cpu_cores"].items()
                                   if h.startswith("worker")])),
                    "-" if r["worker_cpu_vs_one"] is None else r["worker_cpu_vs_one"],
                    r["worker_bytes_per_frame"] / 1e6, r["bytes_per_frame"]["merger"] / 1e6,
                    "-" if eq["within_half_px"] is None else 100 * eq["within_half_px"],
                    r["acc15"] - acc_ref])
    headers = ["people", "worker hosts", "tiles", "frames", "frames/s", "efficiency",
               "p50 (frames)", "paced p50 (frames)", "merger cores", "ingest cores",
               "worker cores", "worker CPU vs 1 host",
               "MB/frame/worker link", "MB/frame merger link", "% within 0.5 px",
               "acc@15 - track"]
    print(format_table(headers, rows))
    shaping = runs[0]["shaping"] if runs else "-"
    if args.paced > 0:
        print(f"paced p50: ingest paced at {args.paced:g} of the frames/s reached, again at "
              f"{args.paced:g} of the paced run's own rate while its latency grows (the "
              f"last third of its frames' over {SUSTAINED:g} frame intervals above the "
              f"first third's: the machine slowed, frames queue), at most {PACED_TRIES} "
              "runs; latency in frame intervals of the rate reached"
              + ("" if all(r["paced"]["sustained"] for r in runs if r.get("paced"))
                 else "; * not sustained in the last run either"))
    if args.repeat > 1:
        print(f"each count run {args.repeat} times, rounds interleaved: the row is the run of "
              "median frames/s; worker CPU vs 1 host compares medians")
    print(f"hosts: workers capped at {args.cpu or 'no cap'} cores each, merger/ingest/router "
          f"at {args.service_cpu or 'no cap'} with {args.service_weight:g}x a worker's CPU "
          f"weight (quota period {args.cpu_period_ms:g} ms); "
          f"links {link.rate_mbit:g} Mbit/s"
          + (f", {link.delay_ms:g} ms each way (netem)" if shaping == "netem"
             else " (tbf; this kernel has no netem, so no delay)")
          + f"; {os.cpu_count()} real cores"
          + (", kept awake by idle busy loops" if args.keep_awake else ""))
    taken = sorted({v for r in runs for v in r.get("scheduling", {}).values()})
    if taken:
        print("scheduling: " + "; ".join(taken))
    if args.json:
        write_json(Path(args.json), {
            "benchmark": "scale", "frames": args.frames, "cpu": args.cpu,
            "service_cpu": args.service_cpu, "service_weight": args.service_weight,
            "cpu_period_ms": args.cpu_period_ms, "worker_slice_ms": args.worker_slice_ms,
            "services_realtime": args.services_realtime, "batch": args.batch,
            "keep_awake": args.keep_awake,
            "delay_ms": link.delay_ms,
            "rate_mbit": link.rate_mbit, "shaping": shaping, "paced": args.paced,
            "tiles_per_worker": args.tiles_per_worker, "even": args.even,
            "repeat": args.repeat,
            "runs": runs})
    if args.plot and runs:
        _plot(runs, Path(args.plot))
    return 0


def _plot(runs: list[dict], path: Path) -> None:
    from crowdtrack.bench.plot import Series, draw_line_plot, save_png, side_by_side

    by = {}
    for r in runs:
        by.setdefault(r["people"], []).append(r)
    fps = [Series(f"{p} people", np.array([r["workers"] for r in rs], float),
                  np.array([r["fps"] for r in rs], float)) for p, rs in by.items()]
    eff = [Series(f"{p} people", np.array([r["workers"] for r in rs], float),
                  np.array([r["efficiency"] or 0.0 for r in rs], float)) for p, rs in by.items()]
    save_png(path, side_by_side([
        draw_line_plot(fps, title="throughput on emulated hosts", xlabel="worker hosts",
                       ylabel="frames/s"),
        draw_line_plot(eff, title="efficiency fps(K) / (K fps(1))", xlabel="worker hosts",
                       ylabel="efficiency", ylim=(0.0, 1.1)),
    ]))
