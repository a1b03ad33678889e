"""``crowdtrack bench view``: does the live page keep up? A session of this process
publishes Tracks of N people walking (random directions, 1 px a frame) at a given rate;
``crowdtrack view`` serves them; headless Chromium (Debian's package) shows the page.
Over the measured seconds the page's own counters give the updates it received and
drew a second, its draw time per update (every person's dot and trail, ids above 300
people off, heatmap and flow arrows on) and the bytes a second it received."""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["run_view_bench"]


def _one(people: int, rate: float, seconds: float, tmp: Path,
         screenshot: str | None = None) -> dict:
    import numpy as np
    import zenoh

    from crowdtrack.bench.browser import Browser
    from crowdtrack.bench.procs import Mesh
    from crowdtrack.net import qos
    from crowdtrack.net.session import free_port, poll_until
    from crowdtrack.wire import keys
    from crowdtrack.wire.messages import Tracks

    stream = f"viewbench{people}"
    mesh = Mesh("view", "bench")
    port = free_port()
    log = tmp / f"view-{people}.log"
    proc = subprocess.Popen([sys.executable, "-P", "-m", "crowdtrack", "view", stream,
                             "--port", str(port), "--fps", f"{rate:g}", *mesh.args("view")],
                            stdout=log.open("w"), stderr=subprocess.STDOUT)
    rng = np.random.default_rng(people)
    w, h = 1920, 1080
    xy = rng.uniform([0, 0], [w, h], (people, 2))
    step = rng.normal(0, 1, (people, 2))
    step /= np.linalg.norm(step, axis=1, keepdims=True)
    ids = np.arange(1, people + 1)
    try:
        assert poll_until(lambda: f":{port}/" in log.read_text(), 60), log.read_text()
        with zenoh.open(mesh.config("bench")) as session, \
                qos.declare_publisher(session, keys.tracks(stream), qos.TRACKS_LIVE) as pub, \
                Browser(tmp) as b:
            b.goto(f"http://127.0.0.1:{port}/")
            b.wait("document.getElementById('heat') !== null && window.viewState !== undefined")
            b.js("document.getElementById('heat').checked = true")
            frame, t_next = 0, time.monotonic()
            measured = None
            t_end_warm = time.monotonic() + 2.0
            while True:
                now = time.monotonic()
                if measured is None and now >= t_end_warm:
                    measured = (now, b.js("[window.viewState.updates, window.viewState.draws,"
                                          " window.viewState.bytes]"), frame)
                if measured is not None and now >= measured[0] + seconds:
                    break
                if now >= t_next:
                    xy += step
                    out = (xy < 0) | (xy > [w, h])  # walls: they turn back
                    step[out] *= -1
                    xy = np.clip(xy, 0, [w, h])
                    pub.put(Tracks(stream=stream, frame=frame, ts=frame / rate, ids=ids,
                                   x=xy[:, 0], y=xy[:, 1], w=np.full(people, 12.0),
                                   h=np.full(people, 12.0), score=np.ones(people),
                                   state=np.ones(people, np.uint8)).encode())
                    frame += 1
                    t_next += 1.0 / rate
                time.sleep(max(0.0, min(t_next - time.monotonic(), 0.01)))
            t1 = time.monotonic()
            end = b.js("[window.viewState.updates, window.viewState.draws, "
                       "window.viewState.bytes, window.viewState.drawMs]")
            shown = b.js("window.viewState.people")
            if screenshot:
                b.screenshot(Path(screenshot))
    finally:
        proc.terminate()
        proc.wait(30)
    t0, start, f0 = measured
    dt = t1 - t0
    ms = np.asarray(end[3] or [0.0])
    return {"people": people, "rate_sent": (frame - f0) / dt,
            "updates_per_s": (end[0] - start[0]) / dt, "draws_per_s": (end[1] - start[1]) / dt,
            "draw_ms_mean": float(ms.mean()), "draw_ms_p95": float(np.percentile(ms, 95)),
            "kB_per_s": (end[2] - start[2]) / dt / 1e3, "bytes_per_update": 40 + 17 * people,
            "people_shown": shown}


def run_view_bench(args: argparse.Namespace) -> int:
    """Run ``crowdtrack bench view``; prints the table (and writes JSON)."""
    from crowdtrack.bench.table import format_table, machine, write_json

    rows, runs = [], []
    with tempfile.TemporaryDirectory(prefix="crowdtrack-bench-view-") as tmp:
        for n in args.people:
            r = _one(n, args.rate, args.seconds, Path(tmp),
                     args.screenshot if n == args.people[-1] else None)
            runs.append(r)
            rows.append([n, f"{r['rate_sent']:.1f}", f"{r['updates_per_s']:.1f}",
                         f"{r['draws_per_s']:.1f}", f"{r['draw_ms_mean']:.1f}",
                         f"{r['draw_ms_p95']:.1f}", f"{r['kB_per_s']:.0f}", r["people_shown"]])
    print(format_table(["people", "sent/s", "received/s", "drawn/s", "draw ms", "draw ms p95",
                        "kB/s", "shown"], rows))
    print("headless Chromium, software rendering; heatmap, flow and trails on")
    if args.json:
        write_json(Path(args.json), {"machine": machine(), "benchmark": "view",
                                     "rate": args.rate, "seconds": args.seconds, "runs": runs})
    return 0
