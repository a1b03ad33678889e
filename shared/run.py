"""``crowdtrack run VIDEO --seeds SEEDS.csv --out TRACKS.csv --workers N``: the pipeline, locally.

Starts ``crowdtrack merger``, N ``crowdtrack tracker`` workers and ``crowdtrack
ingest`` as child processes on the embedded default: zenoh peer mode on
loopback, each process listening on its own free port and connecting to every
other's (explicit endpoints, multicast scouting off). When ingest has published
the last frame and seen its tracks, the others are asked to stop (SIGTERM); the
merger writes the tracks file. Ctrl-C stops everything cleanly too.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from crowdtrack.errors import CrowdtrackError, InputError
from crowdtrack.tracking.names import NO_DETECT_HELP

__all__ = ["add_parser", "default_tiles", "run_pipeline", "service_argv"]


def default_tiles(workers: int) -> str:
    """The tiling ``run`` uses unless told: one tile for one worker (its threads use every
    core of the host; on one host more tiles only add halo work, docs/SPEED.md), else
    the squarest grid with at least two tiles a worker (room to rebalance)."""
    if workers <= 1:
        return "1x1"
    rows = math.ceil(math.sqrt(2 * workers))
    return f"{rows}x{math.ceil(2 * workers / rows)}"


_RESTARTS = 3  # a worker slot restarted this often in one run means something is wrong


def _without_tiles(argv: list[str]) -> list[str]:
    """A tracker's arguments without its ``--tile T`` pairs (a spare)."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--tile":
            skip = True
        else:
            out.append(a)
    return out


class _Child:
    def __init__(self, name: str, argv: list[str], log_dir: Path, verbose: bool) -> None:
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "w")  # noqa: SIM115 - closed in close()
        self.argv = argv
        self.proc = subprocess.Popen(
            # -P: a "crowdtrack" folder in the working directory does not shadow the package
            [sys.executable, "-P", "-m", "crowdtrack", *argv],
            stdout=self._log, stderr=subprocess.STDOUT if not verbose else None,
            start_new_session=True)  # Ctrl-C reaches run only; run stops the children

    def tail(self, lines: int = 3) -> str:
        self._log.flush()
        text = self.log_path.read_text(errors="replace").strip().splitlines()
        return " | ".join(text[-lines:]) if text else "(no output)"

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)

    def wait(self, timeout: float) -> int | None:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return None

    def close(self) -> None:
        self._log.close()


def service_argv(video: str, seeds: str, out: str, *, stream: str, tiles: str, workers: int,
                 margin: int, stats: Path, config: str | None = None, no_detect: bool = False,
                 frames: int | None = None, rate: float | None = None,
                 births: str | None = None, counts: str | None = None
                 ) -> dict[str, list[str]]:
    """The ``crowdtrack`` arguments of each service of one pipeline, zenoh flags left out:
    ``merger``, ``tracker0``..``tracker{workers-1}`` (tiles shared round robin) and
    ``ingest``. Also what ``crowdtrack bench scale`` starts on its emulated hosts."""
    from crowdtrack.tiling import parse_tiles, round_robin

    rows, cols = parse_tiles(tiles)
    conf = (["--config", config] if config else []) + (["--no-detect"] if no_detect else [])
    argv = {"merger": ["merger", "--stream", stream, "--tiles", tiles, "--out", str(out),
                       "--stats", str(stats), *conf,
                       *(["--counts", str(counts)] if counts else [])]}
    for w, ts in enumerate(round_robin(workers, rows * cols)):
        argv[f"tracker{w}"] = ["tracker", "--stream", stream, "--tiles", tiles, *conf,
                               *[a for t in ts for a in ("--tile", str(t))]]
    argv["ingest"] = ["ingest", video, "--stream", stream, "--seeds", str(seeds),
                      "--tiles", tiles, "--margin", str(margin),
                      *(["--frames", str(frames)] if frames else []),
                      *(["--rate", f"{rate:g}"] if rate else []),
                      *(["--births", str(births)] if births else [])]
    return argv


def run_pipeline(video: str, seeds: str, out: str, *, workers: int = 1,
                 tiles: str | None = None,
                 config: str | None = None, frames: int | None = None,
                 births: str | None = None, stats: str | None = None,
                 verbose: bool = False, no_detect: bool = False, rate: float | None = None,
                 balance: bool = False, log=None, progress=None,
                 counts: str | None = None) -> dict:
    """Run the distributed pipeline on ``video``; returns the merger's stats. ``balance``:
    cut the tiles at the quantiles of the seeds' positions (:func:`~crowdtrack.tiling.
    balanced_tiling`). ``log``: where its lines go (default: stdout, flushed at once — a
    pipe reading them sees each line when it is said, e.g. the children's pids).
    ``progress``: a :class:`~crowdtrack.progress.Progress` told the frames the merger
    has published (from its Status reports, about once a second)."""
    if log is None:
        log = functools.partial(print, flush=True)
    from crowdtrack.io.tables import read_seeds
    from crowdtrack.io.video import open_video
    from crowdtrack.net.session import free_ports
    from crowdtrack.tiling import balanced_tiling, parse_tiling
    from crowdtrack.tracking.command import check_seeds
    from crowdtrack.tracking.config import load_config
    from crowdtrack.tracking.tiled import crop_margin, halo_width, stream_size

    if workers < 1:
        raise InputError(f"--workers {workers}: need at least one worker")
    if frames is not None and frames < 1:
        raise InputError(f"--frames {frames}: need at least one frame")
    tiles = tiles or default_tiles(workers)
    tiling = parse_tiling(tiles)
    rows, cols = tiling.rows, tiling.cols
    cfg = load_config(config, no_detect=no_detect)
    if counts is not None:
        if not cfg.counting.enabled:
            raise InputError(f"--counts {counts}: the configuration has no [counting] zones "
                             "or lines to count (docs/COUNTING.md)")
        from crowdtrack.analytics.counting import CrowdCounter

        CrowdCounter(cfg.counting, 25.0)  # a bad homography fails here, not in the merger
    seed_table = read_seeds(seeds)
    from crowdtrack.tracking.entries import user_id_problem

    checks = [("--seeds", seed_table.ids)]
    if births:
        from crowdtrack.io.tables import read_births

        checks.append(("--births", read_births(births).ids))  # a bad file fails here
    for what, ids in checks:
        problem = user_id_problem(cfg.detector, ids)
        if problem:
            raise InputError(f"{what}: {problem}")
    info, _ = open_video(video)
    check_seeds(seed_table, info.width, info.height, Path(seeds),
                max_targets=cfg.pipeline.max_targets)
    if balance:
        if tiling.xs or tiling.ys:
            raise InputError(f"--balance with --tiles {tiles}: give either the cuts or "
                             "--balance, not both")
        tiling = balanced_tiling(seed_table.xy, rows, cols, info.width, info.height,
                                 halo=halo_width(cfg, stream_size(seed_table)))
        tiles = str(tiling)
    tiling.grid(info.width, info.height)  # the tiles fit the image
    size = stream_size(seed_table)
    margin = crop_margin(cfg, size)
    n_tiles = rows * cols
    if workers > n_tiles:
        log(f"run: {workers} workers for {n_tiles} tiles; {workers - n_tiles} would be idle, "
            f"starting {n_tiles}")
        workers = n_tiles
    stream = f"run{os.getpid()}"
    names = ["merger", *[f"tracker{w}" for w in range(workers)], "ingest"]
    ports = dict(zip(names, free_ports(len(names)), strict=True))

    def zenoh_args(name: str) -> list[str]:
        args = ["--mode", "peer", "--listen", f"tcp/127.0.0.1:{ports[name]}"]
        for other in names:
            if other != name:
                args += ["--connect", f"tcp/127.0.0.1:{ports[other]}"]
        return args

    with tempfile.TemporaryDirectory(prefix="crowdtrack-run-") as tmp:
        stats_path = Path(stats) if stats else Path(tmp) / "merger.json"
        argv = service_argv(video, seeds, out, stream=stream, tiles=tiles, workers=workers,
                            margin=margin, stats=stats_path, config=config,
                            no_detect=no_detect, frames=frames, rate=rate, births=births,
                            counts=counts)
        children: list[_Child] = []
        t0 = time.monotonic()
        interrupted = False
        watch = None
        try:
            for name in names:
                children.append(_Child(name, [*argv[name], *zenoh_args(name)], Path(tmp),
                                       verbose))
            log(f"run: stream {stream}, {tiles} tiles on {workers} worker"
                f"{'s' if workers > 1 else ''} (margin {margin} px), "
                + ", ".join(f"{c.name} pid {c.proc.pid} (tcp/127.0.0.1:{ports[c.name]})"
                            for c in children))
            ingest = children[-1]
            restarts: dict[str, int] = {}
            total = frames if info.frames is None else min(frames or info.frames, info.frames)
            if progress is not None and progress.enabled:
                watch = _MergerProgress(stream, ports["merger"], progress, total)
            while ingest.proc.poll() is None:
                if watch is not None:
                    watch.poll()
                for k, c in enumerate(children[:-1]):
                    if c.proc.poll() is None:
                        continue
                    base = c.name.split("+")[0]
                    if c.name == "merger" or restarts.get(base, 0) >= _RESTARTS:
                        raise CrowdtrackError(f"{c.name} exited with code {c.proc.returncode} "
                                              f"before the end of the stream: {c.tail()}")
                    # a dead worker: a new one on its port, as a spare; the merger gives it
                    # the dead one's tiles (with their checkpoints) and the stream goes on
                    restarts[base] = restarts.get(base, 0) + 1
                    name = f"{base}+{restarts[base]}"
                    why = f"{c.name} exited with code {c.proc.returncode} ({c.tail(1)})"
                    c.close()
                    children[k] = _Child(name, [*_without_tiles(argv[base]), *zenoh_args(base)],
                                         Path(tmp), verbose)
                    log(f"run: {why}; started {name} (pid {children[k].proc.pid}) to take its "
                        "tiles over")
                time.sleep(0.05)
            if ingest.proc.returncode != 0:
                raise CrowdtrackError(f"ingest exited with code {ingest.proc.returncode}: "
                                      f"{ingest.tail()}")
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if watch is not None:  # the progress session
                watch.close()
            for c in children:
                c.stop()
            # the merger writes the tracks file on its way out: give it time
            codes = {c.name: c.wait(600.0 if c.name == "merger" else 30.0) for c in children}
            for c in children:
                c.close()
        if interrupted:
            log("run: interrupted; every process stopped")
            raise KeyboardInterrupt
        bad = {n: rc for n, rc in codes.items() if rc not in (0, -signal.SIGTERM)}
        if bad:
            raise CrowdtrackError(f"processes did not stop cleanly: {bad}")
        summary = json.loads(stats_path.read_text()) if stats_path.is_file() else {}
        summary["wall_seconds"] = time.monotonic() - t0
        summary["workers"], summary["tiles"] = workers, tiles
        # what ingest says it published (a container's frame count may be an estimate)
        said = re.findall(r"(\d+) frames published", ingest.log_path.read_text(errors="replace"))
        want = int(said[-1]) if said else None
        got = summary.get("frames", 0) + summary.get("skipped_frames", 0) + 1
        if progress is not None:
            progress.close(got, want if want is not None else got)
        if want is not None and got < want:
            raise CrowdtrackError(f"the merger published tracks for {got} of the {want} "
                                  f"frames; {out} is incomplete (run again with --verbose "
                                  "to see the services' logs)")
        return summary


class _MergerProgress:
    """The merger's Status reports (``crowdtrack/<stream>/status/merger/*``) through a
    session of this process's own, told to ``progress`` as frames published."""

    def __init__(self, stream: str, merger_port: int, progress, total: int | None) -> None:
        self.stream, self.port, self.progress, self.total = stream, merger_port, progress, total
        self.done = 0
        self.sub = None  # subscribed once the merger listens
        self._stack = contextlib.ExitStack()

    def close(self) -> None:
        self._stack.close()

    def _open(self) -> bool:
        """Subscribe once the merger listens (a session connecting to a port nobody
        listens on yet would not try again soon)."""
        import socket

        from crowdtrack.net.options import ZenohOptions
        from crowdtrack.net.qos import declare_subscriber
        from crowdtrack.net.session import open_session
        from crowdtrack.wire import keys

        try:
            socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
        except OSError:
            return False
        session = self._stack.enter_context(open_session(ZenohOptions(
            mode="peer", connect=(f"tcp/127.0.0.1:{self.port}",))))
        self.sub = self._stack.enter_context(declare_subscriber(
            session, keys.status_any(self.stream, "merger"), capacity=16, keep_latest=True))
        return True

    def poll(self) -> None:
        """Take what came; tell the progress."""
        from crowdtrack.wire.codec import WireError
        from crowdtrack.wire.messages import parse
        from crowdtrack.wire.status import Status

        if self.sub is None and not self._open():
            return
        while (sample := self.sub.try_recv()) is not None:
            try:
                msg = parse(sample.payload.to_bytes(), expect=Status)
            except WireError:  # a bad report only misses its place in the progress line
                continue
            self.done = max(self.done, msg.frame + 1)
        self.progress(self.done, self.total)


def _run(args: argparse.Namespace) -> int:
    from crowdtrack.progress import Progress

    s = run_pipeline(args.video, args.seeds, args.out, workers=args.workers, tiles=args.tiles,
                     config=args.config, frames=args.frames, births=args.births,
                     no_detect=args.no_detect, rate=args.rate, balance=args.balance,
                     stats=args.stats, verbose=args.verbose, counts=args.counts,
                     progress=Progress("run", lines=True))
    lat = s.get("latency_p50_ms")
    print(f"{args.out}: {s.get('frames', 0) + 1} frames through {s['workers']} worker"
          f"{'s' if s['workers'] > 1 else ''} on {s['tiles']} tiles, "
          f"{s.get('fps', 0):.1f} frames/s"
          + (f", latency p50 {lat:.0f} ms p99 {s['latency_p99_ms']:.0f} ms" if lat else "")
          + f"; {s.get('conflicts_resolved', 0)} border conflicts re-solved")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``run``."""
    p = sub.add_parser(
        "run",
        help="track VIDEO through ingest -> tiled workers -> merger over zenoh, locally",
        description="The job of `crowdtrack track`, distributed: starts the merger, N tracker "
        "workers (tiles shared round robin) and ingest as local processes talking zenoh on "
        "loopback (peer mode, explicit endpoints on free ports, multicast scouting off), "
        "writes the tracks file, and stops everything. Same output format as track.",
    )
    p.add_argument("video", help="video file, image folder or URL")
    p.add_argument("--seeds", required=True, help="seeds CSV (id,x,y,w,h at frame 0)")
    p.add_argument("--out", required=True, help="tracks CSV to write")
    p.add_argument("--workers", type=int, default=1, help="tracker worker processes "
                   "(default 1: on one host one worker's threads use every core)")
    p.add_argument("--tiles", metavar="RxC", help="tiling (default: 1x1 for one worker, "
                   "else the squarest grid with two tiles a worker, e.g. 2x2 for 2); cuts "
                   "may be given in px: 2x4@x=540,1036,1358@y=648")
    p.add_argument("--balance", action="store_true", help="cut the tiles where each has "
                   "about as much work (its seeded people, and at 0.3 of the weight "
                   "those it holds as replicas) rather than evenly: the busiest tile sets "
                   "the pace")
    p.add_argument("--config", help="tracker configuration (TOML, as for crowdtrack track)")
    p.add_argument("--no-detect", action="store_true", help=NO_DETECT_HELP)
    p.add_argument("--frames", type=int, help="stop after this many frames")
    p.add_argument("--births", help="targets appearing later: CSV frame,id,x,y,w,h (as for "
                   "crowdtrack track --births)")
    p.add_argument("--rate", type=float, metavar="FPS", help="feed at most FPS frames a "
                   "second (as ingest --rate: paced, nothing dropped; default as fast as the "
                   "pipeline goes)")
    p.add_argument("--stats", help="also write the merger's counters and latency as JSON")
    p.add_argument("--counts", metavar="CSV", help="write the counts of the configuration's "
                   "[counting] zones and lines, every frame, to this CSV (docs/COUNTING.md)")
    p.add_argument("--verbose", action="store_true", help="show the processes' logs")
    p.set_defaults(run=_run)
