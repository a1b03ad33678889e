"""``crowdtrack bench TARGET``: the benchmarks' command line."""

from __future__ import annotations

import argparse

__all__ = ["add_parser"]


def _scenes(args: argparse.Namespace) -> int:
    from crowdtrack.bench.scenes import run_scenes

    return run_scenes(args)


def _solver(args: argparse.Namespace) -> int:
    from crowdtrack.bench.solver import run_solver

    return run_solver(args)


def _tracker(args: argparse.Namespace) -> int:
    from crowdtrack.bench.tracker import run_tracker_bench

    return run_tracker_bench(args)


def _speed(args: argparse.Namespace) -> int:
    from crowdtrack.bench.speed import run_speed

    return run_speed(args)


def _pipeline(args: argparse.Namespace) -> int:
    from crowdtrack.bench.pipeline import run_pipeline_bench

    return run_pipeline_bench(args)


def _births(args: argparse.Namespace) -> int:
    from crowdtrack.bench.births import run_births_bench

    return run_births_bench(args)


def _failover(args: argparse.Namespace) -> int:
    from crowdtrack.bench.failover import run_failover_bench

    return run_failover_bench(args)


def _soak(args: argparse.Namespace) -> int:
    from crowdtrack.bench.soak import run_soak

    return run_soak(args)


def _capture(args: argparse.Namespace) -> int:
    from crowdtrack.bench.capture import run_capture

    return run_capture(args)


def _scale(args: argparse.Namespace) -> int:
    from crowdtrack.bench.scale import run_scale

    return run_scale(args)


def _view(args: argparse.Namespace) -> int:
    from crowdtrack.bench.view import run_view_bench
    from crowdtrack.errors import InputError

    if not 0.5 <= args.rate <= 60:
        raise InputError(f"--rate {args.rate:g}: give 0.5-60 updates a second")
    if not 1 <= args.seconds <= 600:
        raise InputError(f"--seconds {args.seconds:g}: give 1-600")
    return run_view_bench(args)


def _wire(args: argparse.Namespace) -> int:
    from crowdtrack.bench.wire import run_wire

    return run_wire(args)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``bench`` and its targets."""
    p = sub.add_parser(
        "bench",
        help="benchmarks: print a table, optionally write JSON",
        description="Benchmarks. Each prints a table; --json PATH also writes the numbers.",
    )
    targets = p.add_subparsers(dest="target", metavar="TARGET", required=True)
    s = targets.add_parser(
        "scenes",
        help="generate every scene at its defaults: people, density, time",
        description="Generate every scene (or those named) and tabulate people, density, "
        "look-alikes, codec PSNR and generation time.",
    )
    s.add_argument("scenes", nargs="*", help="scenes to generate (default: all)")
    s.add_argument("--frames", type=int, default=None, help="frames per scene (default: its own)")
    s.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    s.add_argument("--out", help="keep the scenes in this folder (default: a temporary one)")
    s.add_argument("--json", help="also write the results as JSON to this path")
    s.set_defaults(run=_scenes)
    v = targets.add_parser(
        "solver",
        help="the BQP solver: quality vs exact, convergence vs OSQP, objective, scaling",
        description="Benchmark crowdtrack.bqp.solve_bqp: rounded objective against the exact "
        "optimum, time and iterations to duality gaps 1e-2..1e-4 for fw/away/swap and OSQP, "
        "objective of each method and relaxation at scale, and time against targets and "
        "candidates per target (docs/SOLVER.md).",
    )
    v.add_argument("--quick", action="store_true",
                   help="small sizes only (~15 s; the full run takes ~10 minutes)")
    v.add_argument("--json", help="also write the results as JSON to this path")
    v.add_argument("--plot", metavar="PNG", help="also draw the convergence plots into this PNG")
    v.add_argument("--instances", metavar="DIR",
                   help="folder of captured instances (.npz: data, indices, indptr, shape, c, "
                   "blocks) to add to the comparison with exact")
    v.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    v.set_defaults(run=_solver)
    b = targets.add_parser(
        "births",
        help="people entering: share tracked within 10 frames, false births per 1,000 frames",
        description="Generate scenes where people walk in over time, track them from frame "
        "0's people with the detector on and off, and score the births (docs/TRACKER.md).",
    )
    b.add_argument("scenes", nargs="*", help="scenes (default: crossing, concourse, marathon, "
                   "grand-central)")
    b.add_argument("--frames", type=int, default=200, help="frames per scene (default 200)")
    b.add_argument("--seed", type=int, default=11, help="scene seed (default 11)")
    b.add_argument("--split", choices=["tune", "report"],
                   help="also every scene family of this half (docs/SCENES.md, \"Families\")")
    b.add_argument("--out", help="keep the scenes in this folder")
    b.add_argument("--json", help="also write the results as JSON to this path")
    b.set_defaults(run=_births)
    t = targets.add_parser(
        "tracker",
        help="tracker accuracy and speed per scene; --ablation for the paper's Table 3",
        description="Generate each scene (or use a scene directory), track it with the "
        "default configuration (or every ablation configuration), evaluate, tabulate.",
    )
    t.add_argument("scenes", nargs="*", help="scene names (generated) or scene directories")
    t.add_argument("--split", choices=["tune", "report"],
                   help="also every scene family of this half (docs/SCENES.md, \"Families\"): "
                   "tune on 'tune', report on 'report'")
    t.add_argument("--keep", metavar="DIR",
                   help="generate scenes into DIR and reuse those already there")
    t.add_argument("--frames", type=int, default=None, help="frames per scene (default: all)")
    t.add_argument("--ablation", action="store_true",
                   help="B, +Mo, +SP, +Gr, all (NCC), all (KCF), all without the speed-up")
    t.add_argument("--dense-frames", type=int, default=20,
                   help="frames for the configuration without the speed-up, whose dense "
                   "candidate grid is ~100x slower (default 20)")
    t.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    t.add_argument("--json", help="also write the results as JSON to this path")
    t.add_argument("--plot", help="accuracy-vs-threshold PNG of the default configuration")
    t.set_defaults(run=_tracker)
    from crowdtrack.bench.speed import parse_scenes, parse_targets
    from crowdtrack.scenes.command import parse_size

    sp = targets.add_parser(
        "speed",
        help="ms per target-frame and frames/s vs targets, side by side with OpenCV's KCF",
        description="Generate 1920x1080 stadium and crossing scenes with 100, 300, 1,000 and "
        "2,500 seeded 16 px targets, track each with crowdtrack and with one "
        "cv2.legacy.TrackerKCF per target (in its own venv: scripts/baseline-env), evaluate "
        "both (acc@15) and tabulate cost per target-frame, frames/s (tracking only and end to "
        "end) and the speed ratio (docs/SPEED.md). --stages, --scaling and --fft-floor add "
        "measurements (with --fft-floor alone only it runs).",
    )
    sp.add_argument("--scene", type=parse_scenes, action="append", metavar="NAME[,NAME]",
                    help="stadium (queues at gates, ~0.5 px/frame) and/or crossing (two "
                    "streams through each other, ~1.3 m/s, ~2 px/frame); repeatable or a "
                    "comma list (default both)")
    sp.add_argument("--targets", type=parse_targets, metavar="N,N,...",
                    help="seeded targets per scene (default 100,300,1000,2500)")
    sp.add_argument("--frames", type=int, help="frames crowdtrack tracks (default 100)")
    sp.add_argument("--baseline-frames", type=int,
                    help="frames OpenCV's KCF tracks (default 50: at 2,500 targets it takes "
                    "~3 s a frame); accuracy is also compared on the common first frames")
    sp.add_argument("--target-size", type=float, metavar="PX",
                    help="people's size and box size, px (default 16, SPEC's KCF figure)")
    sp.add_argument("--baseline-python", metavar="PATH",
                    help="python of the baseline venv (default .venv-opencv-kcf/bin/python, "
                    "made by scripts/baseline-env); without it only crowdtrack runs")
    sp.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    sp.add_argument("--quick", action="store_true",
                    help="tiny 640x360 scenes with 20 and 40 targets, 4 frames (for tests)")
    sp.add_argument("--stages", action="store_true",
                    help="also profile one crowdtrack run per scene and size: wall ms per "
                    "frame in decode, features, appearance, candidates, pairs, solve, "
                    "detector, dynamics and other")
    sp.add_argument("--scaling", action="store_true",
                    help="also measure crowdtrack's cost per target at a fixed density "
                    "(300..5,000 people, ~480/Mpx, the image growing) and at a fixed count "
                    "(1,000 people at 1x, 2x, 4x density) on the first --scene (default "
                    "crossing); --frames applies (default 30)")
    sp.add_argument("--plot", metavar="PNG",
                    help="with --scaling: draw cost per target against people and density")
    sp.add_argument("--fft-floor", action="store_true",
                    help="also measure this machine's scipy.fft rfft2/irfft2 throughput on "
                    "float32 batches like the tracker's (us per transform, GFLOP/s)")
    sp.add_argument("--out", help="keep the scenes and both trackers' tracks in this folder")
    sp.add_argument("--json", help="also write the results as JSON to this path")
    sp.set_defaults(run=_speed)
    c = targets.add_parser(
        "capture",
        help="save real BQP instances from tracker frames (for bench solver --instances)",
        description="Track VIDEO and save conditioned sub-problems of its frames (a cluster "
        "of coupled targets, the others fixed at the tracker's choice) as .npz files that "
        "`crowdtrack bench solver --instances DIR` compares against the exact optimum.",
    )
    c.add_argument("video", help="video to track")
    c.add_argument("--seeds", required=True, help="seeds CSV of the video")
    c.add_argument("--out", required=True, help="folder for the .npz instances")
    c.add_argument("--config", help="tracker configuration (TOML)")
    c.add_argument("--frames", type=int, default=40, help="frames to track (default 40)")
    c.add_argument("--count", type=int, default=20, help="instances to save (default 20)")
    c.add_argument("--targets", type=int, default=12, help="targets per instance (default 12)")
    c.add_argument("--rate", type=float, default=0.6,
                   help="share of frames an instance is taken from (default 0.6)")
    c.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    c.set_defaults(run=_capture)
    wi = targets.add_parser(
        "wire",
        help="frame encodings on the wire: size, encode/decode time, zenoh latency",
        description="Cut the frames of VIDEO (default: a generated 1920x1080 stadium) into "
        "tile crops and measure each encoding (raw, zlib 1/6, PNG 1/3, JPEG 90/95): bytes, "
        "encode and decode ms, pixel error; then the lossless ones over zenoh on loopback "
        "between two processes (docs/PROTOCOL.md).",
    )
    wi.add_argument("video", nargs="?", help="video, folder or scene video (default: generate "
                    "crowdtrack synth stadium)")
    wi.add_argument("--frames", type=int, default=20, help="frames (default 20)")
    wi.add_argument("--tiles", default="2x2", metavar="RxC", help="tiles (default 2x2)")
    wi.add_argument("--margin", type=int, default=120, metavar="PX",
                    help="halo per tile crop, px (default 120)")
    wi.add_argument("--no-transport", action="store_true",
                    help="codec numbers only (no zenoh measurement)")
    wi.add_argument("--json", help="also write the results as JSON to this path")
    wi.set_defaults(run=_wire)
    pl = targets.add_parser(
        "pipeline",
        help="crowdtrack run vs crowdtrack track: equivalence, frames/s, latency, bytes",
        description="Generate 1080p stadium scenes with the given seeded targets, track each "
        "with crowdtrack track (the reference) and with crowdtrack run on each worker count "
        "(real processes over zenoh on loopback) and tabulate the share of points within "
        "0.5 px of the reference, frames/s, latency p50/p99 (ingest publish -> merger "
        "publish) and bytes per frame per worker (docs/PIPELINE.md).",
    )
    pl.add_argument("--targets", default="1000,2500", help="seeded targets per scene "
                    "(default 1000,2500)")
    pl.add_argument("--workers", default="1,2,4", help="worker counts (default 1,2,4)")
    pl.add_argument("--tiles", metavar="RxC", help="tiling (default: crowdtrack run's for "
                    "each worker count, 1x1 for one worker, 2x2 for two, 3x3 for four)")
    pl.add_argument("--frames", type=int, default=30, help="frames per scene (default 30)")
    pl.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    pl.add_argument("--json", help="also write the results as JSON to this path")
    pl.set_defaults(run=_pipeline)
    vw = targets.add_parser(
        "view",
        help="the live web page under load: updates received and drawn a second, draw time "
        "(headless Chromium)",
        description="Publish Tracks of N people at --rate a second, serve them with "
        "crowdtrack view and load the page in headless Chromium (Debian's chromium): the "
        "updates it received and drew a second, its draw time per update and the bytes a "
        "second (docs/VIEW.md).")
    vw.add_argument("--people", type=parse_targets, default=(2500,),
                    help="people per run (default 2500)")
    vw.add_argument("--rate", type=float, default=10.0, help="updates a second (default 10)")
    vw.add_argument("--seconds", type=float, default=10.0, help="seconds measured, after 2 "
                    "of warm-up (default 10)")
    vw.add_argument("--json", help="also write the results as JSON to this path")
    vw.add_argument("--screenshot", help="save the page of the last run as this PNG")
    vw.set_defaults(run=_view)
    sc = targets.add_parser(
        "scale",
        help="the pipeline on emulated hosts (network namespaces, shaped links, CPU quotas): "
        "throughput, efficiency, CPU and bytes per host (root)",
        description="Generate stadium scenes, track each with crowdtrack track (the reference) "
        "and with the pipeline on emulated hosts: a zenoh router, ingest, the merger and K "
        "tracker workers each in its own network namespace on one bridge, links shaped with "
        "tc (netem where the kernel has it, else tbf: rate only), each worker host capped "
        "by a cgroup CPU quota. Tabulates frames/s, efficiency fps(K)/(K fps(1)), latency "
        "p50 in frame intervals, each host's CPU use, bytes per frame per link and the "
        "share of points within 0.5 px of the reference (docs/PIPELINE.md). Needs root; "
        "removes what it made, also on Ctrl-C.",
    )
    sc.add_argument("--people", type=parse_targets, default=(2500, 5000),
                    help="seeded people per scene (default 2500,5000)")
    sc.add_argument("--hosts", type=parse_targets, default=(1, 2, 4, 8),
                    help="worker host counts (default 1,2,4,8)")
    sc.add_argument("--frames", type=int, default=20, help="frames per scene (default 20)")
    sc.add_argument("--size", type=parse_size, metavar="WxH", help="frame size (default: "
                    "the stadium scene's, 1920x1080)")
    sc.add_argument("--tiles-per-worker", type=int, default=1, choices=range(1, 9),
                    metavar="N", help="tiles of each worker: the squarest grid of N x hosts "
                    "tiles (default 1; 2 is crowdtrack run's choice)")
    sc.add_argument("--repeat", type=int, default=1, choices=range(1, 21), metavar="N",
                    help="run each host count N times, rounds interleaved, and report the "
                    "run of median frames/s (default 1; these machines are noisy)")
    sc.add_argument("--even", action="store_true", help="cut the tiles evenly (default: "
                    "where each has about as much work, as run --balance)")
    sc.add_argument("--cpu", default="0.2", help="CPU quota of each worker host, cores "
                    "(default 0.2; none: no cap)")
    sc.add_argument("--cpu-period-ms", type=float, default=100.0, help="period of the CPU "
                    "quotas, ms (1-1000; default 100, the kernel's): a host capped at q "
                    "cores runs q x this, then waits for the next period")
    sc.add_argument("--service-cpu", default="none", help="CPU quota of the router, ingest "
                    "and merger hosts, cores (default none: no cap, their use is reported)")
    sc.add_argument("--service-weight", type=float, default=10.0, help="CPU weight of the "
                    "router, ingest and merger hosts against a worker host's 1 when they "
                    "compete for this machine's cores (0.01-100; default 10: each is a host "
                    "of its own, whose work does not wait for the workers'; 1: no priority)")
    sc.add_argument("--worker-slice-ms", type=float, default=0.0, help="scheduler time "
                    "slice of the worker hosts' processes, ms (0.1-100; default 0: the "
                    "kernel's, about 1.4 ms on 2 cores): how long a worker host runs before "
                    "this machine's core may go to another worker host (Linux 6.12 or later)")
    sc.add_argument("--services-realtime", action=argparse.BooleanOptionalAction,
                    default=False, help="run the router, ingest and merger hosts at "
                    "real-time priority, so that they take a core the moment they want one, "
                    "as on hosts of their own (default: off, --service-weight alone)")
    sc.add_argument("--batch", action=argparse.BooleanOptionalAction, default=False,
                    help="run the hosts' processes as SCHED_BATCH (the real-time services "
                    "excepted): one woken by a message waits for the core's running process "
                    "to sleep or end its slice instead of preempting it, so hosts sharing "
                    "cores switch less often (default: off)")
    sc.add_argument("--keep-awake", action=argparse.BooleanOptionalAction, default=True,
                    help="keep this machine's cores from sleeping with an idle-priority busy "
                    "loop on each, which yields at once to any host: a real slow host runs "
                    "all the time, while a capped one on an idle virtual machine sleeps most "
                    "of it and pays for waking (one host ran 30-50 %% faster kept awake, 8 "
                    "alike; docs/PIPELINE.md \"Session 25\"; default: on)")
    sc.add_argument("--delay-ms", type=float, default=0.5, help="one-way delay of each link "
                    "end, ms (default 0.5; needs netem in the kernel)")
    sc.add_argument("--rate-mbit", type=float, default=1000.0, help="rate of each link, "
                    "Mbit/s (default 1000)")
    sc.add_argument("--paced", type=float, default=0.9, help="also run each count with "
                    "ingest paced at this share of the frames/s reached, for the latency at "
                    "the sustained rate (default 0.9; 0: no paced run)")
    sc.add_argument("--timeout", type=float, default=3600.0, help="give up on a run after "
                    "this many s (default 3600)")
    sc.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    sc.add_argument("--json", help="also write the results as JSON to this path")
    sc.add_argument("--plot", help="also draw throughput and efficiency against hosts "
                    "into this PNG")
    sc.set_defaults(run=_scale)
    fo = targets.add_parser(
        "failover",
        help="kill -9 or pause a worker, kill -9 and restart the merger, forge messages: "
        "recovery, ids, accuracy",
        description="Generate a scene, run it through merger + 2 tracker workers + ingest "
        "(real processes over zenoh on loopback) uninterrupted, with one worker killed "
        "(SIGKILL) mid-stream, with it paused (SIGSTOP, then SIGCONT), with the merger killed "
        "and restarted from its checkpoint, and with a hostile client forging messages; "
        "tabulate frames until the dead worker's tiles are answered again, the stream's gap, "
        "ids kept, acc@15 against the ground truth and the share of the uninterrupted run's "
        "points within 0.5/2/15 px (docs/LIFECYCLE.md).",
    )
    fo.add_argument("--scene", default="concourse", help="simulated preset (default concourse)")
    fo.add_argument("--size", default="1280x720", metavar="WxH",
                    help="image size, px (default 1280x720)")
    fo.add_argument("--people", type=int, default=300,
                    help="people in the image at once (default 300)")
    fo.add_argument("--frames", type=int, default=240, help="frames (default 240)")
    fo.add_argument("--tiles", default="1x2", metavar="RxC", help="tiling (default 1x2)")
    fo.add_argument("--kill-at", type=int, default=80, metavar="F",
                    help="kill once the track stream has reached frame F (default 80)")
    fo.add_argument("--pause", type=float, default=12.0, metavar="S",
                    help="pause scenario: SIGSTOP the worker for S seconds (past zenoh's "
                    "10 s lease); hostile scenario: forge messages for S seconds (default 12)")
    fo.add_argument("--births", choices=("gt", "none"), default="gt",
                    help="gt: a births file of every person arriving after frame 0, at its "
                    "first in-image frame (default); none: the seeds only")
    fo.add_argument("--timeout", type=float, default=900.0, metavar="S",
                    help="give up on a scenario after S seconds (default 900)")
    fo.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    fo.add_argument("--out", help="keep the scene and every process's log in this folder")
    fo.add_argument("--json", help="also write the results as JSON to this path")
    fo.set_defaults(run=_failover)
    so = targets.add_parser(
        "soak",
        help="an hour of a generated crowd through real processes: memory, alive, ids",
        description="Generate a long scene with steady arrivals and departures (bounded "
        "memory, reused when the parameters match), stream it with ingest --realtime through "
        "tracker workers and a merger on loopback, and report every process's resident memory "
        "(start, every --sample-every s, end), targets alive over time against the people in "
        "the image, ids re-issued (must be 0), ids on more than one person, dropped frames "
        "(docs/LIFECYCLE.md). A benchmark, not a test: --minutes 2 for a smoke run.",
    )
    so.add_argument("--minutes", type=float, default=60.0,
                    help="minutes of scene (= of wall time in realtime mode; default 60)")
    so.add_argument("--frames", type=int, help="frames of scene (overrides --minutes)")
    so.add_argument("--scene", default="crossing", help="simulated preset (default crossing)")
    so.add_argument("--size", default="640x360", metavar="WxH", help="image size (default "
                    "640x360)")
    so.add_argument("--people", type=int, default=80,
                    help="people in the image at once (default 80)")
    so.add_argument("--target-size", type=float, default=14.0, metavar="PX",
                    help="people's size, px (default 14)")
    so.add_argument("--fps", type=float, default=10.0, help="scene frames per second "
                    "(default 10)")
    so.add_argument("--tiles", default="1x2", metavar="RxC", help="tiling (default 1x2)")
    so.add_argument("--workers", type=int, default=2, help="tracker workers (default 2)")
    so.add_argument("--births-from-gt", action="store_true",
                    help="give ingest the scene's births.csv (every arriving person at its "
                    "first in-image frame); default: the system's default births")
    so.add_argument("--offline", action="store_true",
                    help="ingest offline (as fast as the pipeline goes, nothing dropped) "
                    "instead of --realtime")
    so.add_argument("--sample-every", type=float, default=10.0, metavar="S",
                    help="seconds between memory samples (default 10)")
    so.add_argument("--start-timeout", type=float, default=180.0, metavar="S",
                    help="give up when frame 0's tracks have not arrived after S s (default 180)")
    so.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    so.add_argument("--work", help="folder for the scene (reused), the logs, merger.json and "
                    "stream.npz (default: a temporary folder)")
    so.add_argument("--json", help="also write the results as JSON to this path")
    so.set_defaults(run=_soak)
